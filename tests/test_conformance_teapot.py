"""Conformance: GLUT's teapot, a user's mesh and its simplified levels drawn by localmodel
and by real fixed-function OpenGL (Mesa's llvmpipe through ``compare.opengl.render_gl``).

Both draw the same triangles (``scene.objects[k].mesh``: freeglut's teapot with its
clockwise winding and provoking vertices, or the simplifier's output of a level of
detail). The rules are those of ``test_conformance_gl``, with localmodel's visibility
rasterized at the context's ``GL_SUBPIXEL_BITS``: the pixels covered by one renderer only,
and those both cover with a different triangle, are each at most ``TOL_COVERAGE`` of the
pixels GL covers; over the pixels both cover with the same triangle, at least 99.9 % are
within 1/255 (max channel) and none above 2/255. (On the built-in teapot, whose faces
wind clockwise seen from outside, 2 of its 102,084 pixels take the other triangle of a
shared edge: the ownership budget, not the colour, holds them.)

Skipped, loudly, only where no GL context can be created.
"""

from __future__ import annotations

import sys
import warnings

import numpy as np
import pytest

import localmodel
from localmodel import geometry, lod

from compare import opengl
from meshes import bumpy, write_ply

_OK, _WHY = opengl.available()
if not _OK:
    _MSG = (f"CONFORMANCE NOT CHECKED: no OpenGL context could be created ({_WHY}); "
            "the teapot was NOT compared with fixed-function OpenGL")
    print("\n" + "!" * 78 + f"\n!!! {_MSG}\n" + "!" * 78, file=sys.stderr)
    warnings.warn(_MSG)
    pytest.skip(_MSG, allow_module_level=True)

TOL_PIXEL, TOL_SHARE, TOL_MAX = 1.0 / 255.0, 0.999, 2.0 / 255.0
_bits = opengl.subpixel_bits() if _OK else 8
TOL_COVERAGE = 1e-4     # pixels covered by one renderer only, as in test_conformance_gl

MATERIAL = {"ambient": [0.15, 0.07, 0.04], "diffuse": [0.6, 0.28, 0.16], "specular": [0.8, 0.8, 0.8],
            "shininess": 60.0}


def teapot_doc(grid: int, size: int = 160, **obj) -> dict:
    return {
        "camera": {"eye": [0.1, 1.25, 3.5], "center": [0.1, 0.0, 0.0], "width": size, "height": size * 3 // 4,
                   "fovy": 40.0},
        "light_model": {"ambient": [0.2, 0.2, 0.2]},
        "lights": [{"position": [3.0, 2.0, 3.0, 1.0], "diffuse": [0.9, 0.9, 0.85], "specular": [1, 1, 1]},
                   {"position": [-3.0, 2.0, 2.0, 0.0], "diffuse": [0.25, 0.28, 0.35], "specular": [0.7, 0.75, 0.85]},
                   {"position": [0.0, 3.0, 1.0, 1.0], "spot_direction": [0.0, -1.0, -0.3], "spot_cutoff": 35.0,
                    "spot_exponent": 4.0, "attenuation": [1.0, 0.1, 0.02], "diffuse": [0.3, 0.3, 0.2],
                    "specular": [0.4, 0.4, 0.3]}],
        "objects": [{"shape": "teapot", "grid": grid, "material": MATERIAL,
                     "transform": [{"rotate": [-20.0, 0.0, 1.0, 0.0]}], **obj}],
    }


def _teapot_ply(tmp_path_factory):
    path = tmp_path_factory.mktemp("teapot") / "teapot.ply"
    tp = geometry.teapot(1.0, 8)
    write_ply(path, tp.positions, tp.faces, tp.normals)
    return path


def _bumpy_ply(tmp_path_factory):
    path = tmp_path_factory.mktemp("bumpy") / "bumpy.ply"
    write_ply(path, *bumpy(4))
    return path


CASES = {
    "builtin-teapot": lambda f: localmodel.load_scene("teapot"),                  # freeglut's grid 8, 640x480
    "teapot-grid-4": lambda f: localmodel.load_scene(teapot_doc(4)),
    "teapot-grid-20": lambda f: localmodel.load_scene(teapot_doc(20, size=192)),
    "teapot-two-sided": lambda f: localmodel.load_scene({**teapot_doc(12), "light_model": {"two_side": True}}),
    "teapot-ply-as-user-mesh": lambda f: localmodel.load_scene(str(_teapot_ply(f))),
    "bumpy-ply-simplified-2pct": lambda f: lod.with_detail(localmodel.load_scene(str(_bumpy_ply(f))), 0, 102),
    "bumpy-ply-simplified-20pct": lambda f: lod.with_detail(localmodel.load_scene(str(_bumpy_ply(f))), 0, 1024),
    # the default simplifier's level (moved vertices) whichever one with_detail uses here
    "bumpy-fast-simplification-5pct": lambda f: _fast_level(f, 256),
}


def _fast_level(tmp_path_factory, triangles):
    s = lod.simplify(geometry.from_arrays(*bumpy(4)), triangles, using="fast-simplification")
    path = tmp_path_factory.mktemp("fast") / "level.ply"
    write_ply(path, s.positions, s.faces, s.normals)
    return localmodel.load_scene(str(path))


@pytest.fixture(scope="module")
def scenes(tmp_path_factory):
    cache = {}

    def get(name):
        if name not in cache:
            cache[name] = CASES[name](tmp_path_factory)
        return cache[name]
    return get


@pytest.mark.parametrize("mode", ["gouraud", "flat"])
@pytest.mark.parametrize("name", list(CASES))
def test_teapot_and_meshes_match_opengl(scenes, name, mode):
    scene = scenes(name)
    rgb_gl, cov_gl = opengl.render_gl(scene, mode)
    vis = localmodel.visibility(scene, 1, subpixel_bits=_bits)
    img = localmodel.resolve(vis, localmodel.shade(scene, vis, mode))
    cov_lm = vis.coverage > 0
    problems = []
    H, W = scene.camera.height, scene.camera.width
    prim_lm = np.where(cov_lm, np.array(vis.prim).astype(np.int64).reshape(H, W), -1)
    prim_gl = opengl.render_gl_prims(scene)
    both = cov_gl & cov_lm
    other = both & (prim_gl != prim_lm)
    for what, mask in (("covered by one renderer only", cov_gl ^ cov_lm), ("covered by a different triangle", other)):
        if mask.sum() > TOL_COVERAGE * cov_gl.sum():
            r, c = np.argwhere(mask)[0]
            problems.append(f"{int(mask.sum())} pixels {what} (limit {TOL_COVERAGE:.2%} of {int(cov_gl.sum())}; "
                            f"first at row {r}, col {c})")
    same = both & ~other
    assert same.sum() > 0.9 * cov_gl.sum() > 300, f"{name}: too few pixels to compare ({same.sum()})"
    d = np.abs(img.astype(np.float64) - rgb_gl.astype(np.float64)).max(axis=-1)[same]
    share = float(np.mean(d <= TOL_PIXEL))
    if share < TOL_SHARE or d.max() > TOL_MAX:
        problems.append(f"colour: {share:.5f} of {d.size} pixels within 1/255 (need {TOL_SHARE}), "
                        f"max {d.max() * 255:.2f}/255 (limit 2)")
    assert not problems, f"{name} [{mode}] vs {opengl.describe()}:\n  " + "\n  ".join(problems)


def test_the_cases_draw_what_they_say(scenes):
    # (not a GL check) the PLY teapot is freeglut's triangles; the levels are simplified
    np.testing.assert_array_equal(scenes("teapot-ply-as-user-mesh").objects[0].mesh.faces,
                                  geometry.teapot(1.0, 8).faces)
    assert len(scenes("builtin-teapot").objects[0].mesh.faces) == 3136
    for name, count in (("bumpy-ply-simplified-2pct", 102), ("bumpy-ply-simplified-20pct", 1024)):
        obj = scenes(name).objects[0]
        assert 0.95 * count <= len(obj.mesh.faces) <= count and len(obj.mesh_data.faces) == 5120
