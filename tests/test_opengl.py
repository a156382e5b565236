"""compare.opengl: the headless context, the state it issues, OpenGL's own frame times, and
that CI fails instead of skipping where GL or the browser is missing.

The images themselves are checked against localmodel in ``test_conformance_gl.py``; here
GL's own matrices and light positions, read back with ``glGet*``, are compared with
localmodel's float64 camera and lights (two independent computations of the same frames).
"""

from __future__ import annotations

import os
import subprocess
import sys
import threading
from pathlib import Path

import numpy as np
import pytest

import localmodel
from compare import opengl
from compare.opengl import context, state, timing

ROOT = Path(__file__).resolve().parent.parent
HERE = Path(__file__).resolve().parent

_OK, _WHY = opengl.available()
needs_gl = pytest.mark.skipif(not _OK, reason=f"OpenGL NOT CHECKED: {_WHY}")


def _scene(name: str) -> localmodel.Scene:
    sys.path.insert(0, str(HERE))
    import test_conformance_gl as conformance
    return conformance.load(name)


def _hidden_egl_env(tmp_path: Path) -> dict:
    """An environment in which EGL finds no driver: glvnd's libEGL reads its vendor
    libraries (Mesa's 50_mesa.json) from __EGL_VENDOR_LIBRARY_DIRS, here an empty folder.
    (LD_LIBRARY_PATH to an empty folder does not hide it: libEGL is found through ld.so's
    cache.)"""
    empty = tmp_path / "no-egl-vendors"
    empty.mkdir(exist_ok=True)
    env = {k: v for k, v in os.environ.items() if k not in ("CI", "PYTEST_ADDOPTS")}
    env.update(__EGL_VENDOR_LIBRARY_DIRS=str(empty), PYOPENGL_PLATFORM="egl", EGL_PLATFORM="surfaceless")
    return env


def _run(args, env, timeout=300) -> subprocess.CompletedProcess:
    return subprocess.run(args, cwd=ROOT, env=env, capture_output=True, text=True, timeout=timeout)


# ---- Without a context: one line, and CI fails -----------------------------------------------

def test_available_says_why_in_one_line_where_egl_has_no_driver(tmp_path):
    out = _run([sys.executable, "-c", "from compare import opengl; ok, why = opengl.available(); "
                "print(ok); print(why)"], _hidden_egl_env(tmp_path))
    assert out.returncode == 0, out.stderr
    ok, why = out.stdout.rstrip("\n").split("\n")
    assert ok == "False"
    assert why.startswith("no OpenGL context: ") and "EGL" in why and len(why) < 300, why


def test_available_says_why_without_pyopengl():
    code = ("import sys; sys.modules['OpenGL'] = None\n"
            "from compare import opengl; ok, why = opengl.available(); print(ok, why, sep='|')")
    out = _run([sys.executable, "-c", code], dict(os.environ))
    assert out.stdout.strip() == 'False|no OpenGL context: PyOpenGL is not installed (pip install "shadecmp[gl]")'


def test_ci_fails_where_the_gl_conformance_tests_would_skip(tmp_path):
    env = _hidden_egl_env(tmp_path)
    cmd = [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "tests/test_conformance_gl.py"]
    local = _run(cmd, env)
    assert local.returncode in (0, 5) and "CONFORMANCE NOT CHECKED" in local.stdout + local.stderr, local.stdout
    ci = _run(cmd, {**env, "CI": "1"})
    assert ci.returncode == 1, ci.stdout
    assert "NOT CHECKED: tests/test_conformance_gl.py" in ci.stdout, ci.stdout


def test_ci_fails_where_the_browser_tests_would_skip(tmp_path):
    # PATH without /usr/bin: no chromium, so the browser fixture skips.
    env = {k: v for k, v in os.environ.items() if k not in ("CI", "PYTEST_ADDOPTS")}
    env["PATH"] = str(Path(sys.executable).parent)
    cmd = [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "tests/test_report_html.py",
           "-k", "opens_offline"]
    local = _run(cmd, env)
    assert local.returncode == 0 and "1 skipped" in local.stdout, local.stdout
    ci = _run(cmd, {**env, "CI": "1"})
    # a skip in a fixture's setup is reported as an error of that test, one in its body as a failure
    assert ci.returncode == 1 and "1 error" in ci.stdout and "may not skip in CI" in ci.stdout, ci.stdout


# ---- The frames GL builds from the scene file ------------------------------------------------

@needs_gl
@pytest.mark.parametrize("name", ["camera_wide_off_centre", "camera_tall_rolled", "light_frames_off_centre",
                                  "two_sided"])
def test_glu_camera_matches_localmodel_camera(name):
    """gluPerspective(fovy, W/H, near, far) and gluLookAt(eye, center, up), read back with
    glGetDoublev, equal localmodel's float64 projection and view to float32 rounding."""
    from OpenGL import GL
    scene = _scene(name)
    data = state.scene_data(scene)
    with context.current():
        state.set_projection(data["camera"])
        P = np.array(GL.glGetDoublev(GL.GL_PROJECTION_MATRIX)).reshape(4, 4).T
        state.set_view(data["camera"])
        M = np.array(GL.glGetDoublev(GL.GL_MODELVIEW_MATRIX)).reshape(4, 4).T
    np.testing.assert_allclose(P, scene.camera.projection, rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(M, scene.camera.view, rtol=1e-6, atol=1e-6 * (1 + np.abs(scene.camera.eye).max()))


@needs_gl
@pytest.mark.parametrize("name", ["light_frames_off_centre", "light_frames", "seed-light-frames", "eight_lights"])
def test_gl_light_positions_match_localmodel_frames(name):
    """Eye-frame lights set before gluLookAt, world-frame lights after, each with its own
    transforms in a push/pop: GL's eye-space positions and spot directions (glGetLightfv)
    equal localmodel's Light.eye_position / eye_spot_direction."""
    from OpenGL import GL
    scene = _scene(name)
    data = state.scene_data(scene)
    with context.current():
        state.set_view_and_lights(data)
        M = np.array(GL.glGetDoublev(GL.GL_MODELVIEW_MATRIX)).reshape(4, 4).T
        got = [(np.array(GL.glGetLightfv(GL.GL_LIGHT0 + i, GL.GL_POSITION), np.float64),
                np.array(GL.glGetLightfv(GL.GL_LIGHT0 + i, GL.GL_SPOT_DIRECTION), np.float64))
               for i in range(len(scene.lights))]
    np.testing.assert_allclose(M, scene.camera.view, atol=1e-5)    # the modelview is left at the view
    view = scene.camera.view
    for li, (pos, spot) in zip(scene.lights, got):
        np.testing.assert_allclose(pos, li.eye_position(view), rtol=1e-5, atol=1e-5)
        np.testing.assert_allclose(spot, li.eye_spot_direction(view), rtol=1e-5, atol=1e-5)


@needs_gl
def test_gl_reads_the_scene_with_its_parameters_substituted():
    """seed-light-frames' green light turns by $light_angle: GL's position follows the value."""
    from OpenGL import GL
    positions = {}
    for angle in (0.0, 50.0):
        scene = localmodel.load_scene("seed-light-frames", light_angle=angle)
        with context.current():
            state.set_view_and_lights(state.scene_data(scene))
            positions[angle] = np.array(GL.glGetLightfv(GL.GL_LIGHT1, GL.GL_POSITION), np.float64)
        np.testing.assert_allclose(positions[angle], scene.lights[1].eye_position(scene.camera.view), atol=1e-5)
    assert np.abs(positions[0.0] - positions[50.0]).max() > 1.0


@needs_gl
def test_the_context_serves_any_thread():
    scene = _scene("spot_directional")
    here, _ = opengl.render_gl(scene, "gouraud")
    result = {}
    t = threading.Thread(target=lambda: result.update(img=opengl.render_glsl(scene)[0]))
    t.start()
    t.join()
    assert result["img"].shape == here.shape and np.abs(result["img"] - here).max() < 0.1


@needs_gl
def test_more_lights_than_gl_max_lights_are_refused():
    lights = [{"position": [0.0, 0.0, 1.0, 0.0], "diffuse": [0.1, 0.1, 0.1]}] * 9
    scene = localmodel.load_scene({"options": {"extended": True, "max_lights": 9}, "lights": lights,
                                   "objects": [{"shape": "sphere", "transform": [{"translate": [0, 0, -4]}]}]})
    for call in (lambda: opengl.render_gl(scene, "gouraud"), lambda: opengl.render_glsl(scene)):
        with pytest.raises(ValueError, match="GL_MAX_LIGHTS"):
            call()


@needs_gl
def test_info_names_renderer_and_version():
    i = opengl.info()
    assert i["renderer"] and i["version"] and isinstance(i["timer_query"], bool)
    assert opengl.describe() == f"{i['renderer']} / {i['version']}"
    assert opengl.subpixel_bits() >= 4


# ---- OpenGL's own time -----------------------------------------------------------------------

@needs_gl
@pytest.mark.parametrize("mode", ["flat", "gouraud", "phong"])
def test_time_frames_gives_raw_samples_and_says_what_a_frame_is(mode):
    scene = localmodel.load_scene("seed-example-2", slices=24, stacks=24)
    samples, about = opengl.time_frames(scene, mode, frames=4, warmup=2)
    assert len(samples) == 4 and len(about["wall_s"]) == 4          # warm-up frames excluded
    assert all(s > 0 for s in samples)
    expected = "GL_TIME_ELAPSED" if opengl.info()["timer_query"] else "glFinish wall time"
    assert about["method"] == expected
    assert about["readback_included"] is False and "glReadPixels not included" in about["frame"]
    assert about["shader"] == ("GLSL 1.20" if mode == "phong" else "fixed-function")
    assert about["triangles"] == sum(len(o.mesh.faces) for o in scene.objects)
    assert about["renderer"] == opengl.info()["renderer"] and about["version"] == opengl.info()["version"]
    assert (about["width"], about["height"]) == (scene.camera.width, scene.camera.height)


@needs_gl
def test_time_frames_by_wall_clock_returns_the_wall_samples():
    scene = localmodel.load_scene("seed-example-2", slices=12, stacks=12)
    samples, about = opengl.time_frames(scene, "gouraud", frames=3, warmup=0, method="glFinish wall time")
    assert about["method"] == "glFinish wall time" and samples == about["wall_s"] and about["warmup"] == 0
    assert "caveat" not in about
    samples, about = opengl.time_frames(scene, "phong", frames=2, warmup=0, method="glFinish wall time",
                                        readback=True)
    assert about["readback_included"] is True and "glReadPixels (RGBA float)" in about["frame"]


@needs_gl
def test_time_frames_refuses_what_it_cannot_time():
    scene = localmodel.load_scene("seed-example-2", slices=12, stacks=12)
    with pytest.raises(ValueError):
        opengl.time_frames(scene, "gouraud", method="stopwatch")
    with pytest.raises(ValueError):
        opengl.time_frames(scene, "gouraud", frames=0)
    with pytest.raises(ValueError):
        opengl.time_frames(scene.edited({**scene.document, "options": {"specular": "phong"}}), "gouraud")
    assert timing.METHODS == ("auto", "GL_TIME_ELAPSED", "glFinish wall time")


@needs_gl
@pytest.mark.parametrize("mode", ["gouraud", "phong"])
def test_the_reports_opengl_time_is_a_median_with_its_interval(mode):
    """compare.timing.time_opengl: at least GL_FRAMES frames, at most GL_MAX_FRAMES, a
    median inside its 95 % interval, the clock named; None for what GL cannot draw."""
    from compare import timing as ours

    scene = localmodel.load_scene("seed-example-2", slices=12, stacks=12)
    t = ours.time_opengl(scene, mode)
    assert ours.GL_FRAMES <= t["opengl_runs"] <= ours.GL_MAX_FRAMES
    lo, hi = t["opengl_ms_ci"]
    assert 0 < lo <= t["opengl_ms"] <= hi
    software = "llvmpipe" in opengl.info()["renderer"].lower()
    assert t["opengl_clock"] == ("glFinish wall time" if software else
                                 ("GL_TIME_ELAPSED" if opengl.info()["timer_query"] else "glFinish wall time"))
    assert isinstance(t["opengl_capped"], bool)
    lights = [{"position": [0.0, 0.0, 1.0, 0.0], "diffuse": [0.1, 0.1, 0.1]}] * 9     # beyond GL_MAX_LIGHTS
    nine = localmodel.load_scene({"options": {"extended": True, "max_lights": 9}, "lights": lights,
                                  "objects": [{"shape": "sphere", "transform": [{"translate": [0, 0, -4]}]}]})
    assert ours.time_opengl(nine, mode) is None


@needs_gl
def test_opengl_timing_measures_more_only_where_a_tighter_interval_could_change_the_front(monkeypatch):
    """compare.timing.time_opengl_rows: rows whose pairs with the front are settled keep
    their first GL_FIRST_FRAMES frames (the interval honest, only wider); rows tied with the front
    while their medians are apart get more frames, as time_opengl measures them."""
    from compare import timing as ours
    from compare.rows import near_front

    coarse = localmodel.load_scene("seed-example-2", slices=8, stacks=8)
    fine = localmodel.load_scene("seed-example-2", slices=300, stacks=300)       # ~180k triangles: far dearer
    rows = [{"mode": "gouraud", "level": 8, "de2000_mean": 1.0},
            {"mode": "gouraud", "level": 300, "de2000_mean": 5.0}]
    ours.time_opengl_rows(rows, [(coarse, None, "gouraud"), (fine, None, "gouraud")])
    assert rows[1]["opengl_ms"] > 2 * rows[0]["opengl_ms"]                      # not tied: the case is as meant
    assert near_front(rows, "opengl_ms") == [False, False]
    for r in rows:
        assert r["opengl_stop"] == "settled" and r["opengl_runs"] == ours.GL_FIRST_FRAMES and not r["opengl_capped"]
        lo, hi = r["opengl_ms_ci"]
        assert 0 < lo <= r["opengl_ms"] <= hi

    # The same configuration twice, the second less accurate: with no tie margin their
    # overlapping intervals tie them while their medians differ, so both are measured on.
    monkeypatch.setenv("SHADECMP_TIE_MARGIN", "0")
    rows = [{"mode": "gouraud", "level": 8, "de2000_mean": 1.0},
            {"mode": "gouraud", "level": 9, "de2000_mean": 2.0}]
    ours.time_opengl_rows(rows, [(coarse, None, "gouraud"), (coarse, None, "gouraud")])
    if rows[0]["opengl_ms_ci"][1] >= rows[1]["opengl_ms_ci"][0] and rows[1]["opengl_ms_ci"][1] >= \
            rows[0]["opengl_ms_ci"][0]:                                       # (their intervals overlap: tied)
        assert all(r["opengl_stop"] in ("converged", "capped") and r["opengl_runs"] > ours.GL_FIRST_FRAMES for r in rows)
        assert all(r["opengl_capped"] == (r["opengl_stop"] == "capped") for r in rows)
