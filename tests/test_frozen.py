"""A frozen frame (``dr.freeze``) gives the traced frame's colours, for any values.

``localmodel.shade`` records a frame's kernels once per structure (mode, precision, sample
counts, lighting terms) and replays them with the scene's numbers uploaded in one array.
These tests compare every replay with ``shade(..., frozen=False)``, which traces the frame
from the scene as it goes, bit for bit: a value baked into the recording instead of read
from the upload would show as a difference after the values change.
"""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest

import localmodel as lm
from localmodel import shading


def scene_of(two_side=False, unlit=False, flat="provoking", materials=1, spot=True, light_colour=(0.8, 0.7, 0.6),
             position=(1.0, 2.0, 1.0, 1.0), shininess=30.0, cutoff=40.0, attenuation=(1.0, 0.2, 0.05)):
    """Two spheres (one clipped open so its back faces show) at 37×23 pixels."""
    light = {"position": list(position), "diffuse": list(light_colour), "specular": [1.0, 0.9, 0.8],
             "ambient": [0.1, 0.05, 0.0], "attenuation": list(attenuation)}
    if spot:
        light |= {"spot_cutoff": cutoff, "spot_exponent": 8.0, "spot_direction": [-0.2, -0.4, -1.0]}
    mats = [{"diffuse": [0.7, 0.5, 0.3], "specular": [0.9, 0.9, 0.9], "shininess": shininess,
             "ambient": [0.2, 0.2, 0.2]},
            {"diffuse": [0.2, 0.6, 0.8], "specular": [0.3, 0.3, 0.3], "shininess": shininess / 2,
             "emission": [0.05, 0.0, 0.02]}]
    objects = [{"shape": "sphere", "slices": 12, "stacks": 8, "transform": [{"translate": [-0.7, 0, -4]}],
                "material": mats[0]},
               {"shape": "sphere", "slices": 9, "stacks": 7, "transform": [{"translate": [0.8, 0.1, -3.5]}],
                "material": mats[1 if materials > 1 else 0]}]
    if two_side:
        objects[0]["back"] = {"diffuse": [0.1, 0.9, 0.1], "specular": [0.0, 0.0, 0.0]}
    if unlit:
        objects[1] = {**objects[1], "lit": False, "color": [0.9, 0.4, 0.1]}
        objects[1].pop("material")
    return lm.load_scene({"camera": {"width": 37, "height": 23, "center": [0, 0, -1], "near": 2.8},
                          "light_model": {"local_viewer": True, "two_side": two_side},
                          "options": {"flat": flat},
                          "lights": [light, {"position": [0.0, 0.0, 1.0, 0.0], "diffuse": [0.2, 0.2, 0.3]}],
                          "objects": objects})


def both(scene, mode, precision="float32"):
    vis = lm.visibility(scene)
    frozen = np.asarray(lm.resolve(vis, lm.shade(scene, vis, mode, precision)))
    traced = np.asarray(lm.resolve(vis, lm.shade(scene, vis, mode, precision, frozen=False)))
    return frozen, traced


CASES = {
    "plain": {},
    "two-sided": {"two_side": True},
    "unlit object": {"unlit": True},
    "centroid flat": {"flat": "centroid"},
    "two materials": {"materials": 2},
}


@pytest.mark.parametrize("mode", lm.MODES)
@pytest.mark.parametrize("case", CASES)
def test_a_replayed_frame_is_the_traced_frame_after_the_values_change(case, mode):
    kwargs = CASES[case]
    first, traced = both(scene_of(**kwargs), mode)                  # records
    np.testing.assert_array_equal(first, traced)
    assert (first > 0).any()
    recorded = len(shading._FROZEN)
    changed = scene_of(**kwargs, light_colour=(0.3, 0.9, 0.2), position=(-1.5, 0.5, 0.5, 1.0), shininess=12.0,
                       cutoff=25.0, attenuation=(0.5, 0.4, 0.1))
    again, traced_again = both(changed, mode)                         # replays the recording
    assert len(shading._FROZEN) == recorded, "a change of values only must not record again"
    np.testing.assert_array_equal(again, traced_again)
    assert np.abs(again - first).max() > 0.05                         # the new values took effect


def test_float64_frames_replay_too():
    a, b = both(scene_of(two_side=True, materials=2), "phong", "float64")
    np.testing.assert_array_equal(a, b)
    c, d = both(scene_of(two_side=True, materials=2, light_colour=(0.1, 0.2, 0.9)), "phong", "float64")
    np.testing.assert_array_equal(c, d)
    assert not np.array_equal(a, c)


def test_a_change_of_structure_records_a_new_frame():
    signature = lambda s: shading._prepared(s, lm.precision_types("float32"), "gouraud", 37 * 23)[2]  # noqa: E731
    base = signature(scene_of())
    assert signature(scene_of(light_colour=(0.1, 0.1, 0.1), shininess=5.0)) == base      # values only
    assert signature(scene_of(spot=False)) != base                                       # no spotlight term
    assert signature(scene_of(attenuation=(1.0, 0.0, 0.0))) != base                      # no attenuation term
    assert signature(scene_of(two_side=True)) != base
    assert signature(scene_of(materials=2)) != base                                      # a material table


def test_the_signature_refuses_what_it_cannot_see():
    setup = lm.LightingSetup(scene_of(), lm.precision_types("float32"), packed=True)
    assert hash(setup.signature(1, 2.0, "x", None, np.float32(3.0))) is not None
    with pytest.raises(TypeError, match="no signature for Float"):
        setup.signature(lm.precision_types("float32").Float(1.0))
    with pytest.raises(ValueError, match="packed=True"):
        lm.LightingSetup(scene_of(), lm.precision_types("float32")).signature()


def test_a_collection_while_a_frame_records_does_not_abort():
    """Python's collector freeing Dr.Jit arrays while a frozen function records can make Dr.Jit
    1.x enqueue a host callback, which it cannot record: it aborts the interpreter; shade pauses the collector around a frozen call. This script
    aborted before it did (after many warm calls under the kernel history)."""
    script = textwrap.dedent("""
        import statistics, time
        import localmodel as lm
        from localmodel._platform import dr
        from compare.analysis import with_level
        scene = lm.load_scene("seed-example-2")
        for mode in lm.MODES:                     # warm calls timed under the kernel history
            for level in (4, 100):
                s = with_level(scene, level)
                vis = lm.visibility(s)
                for _ in range(3):
                    dr.eval(lm.shade(s, vis, mode))
                dr.sync_thread()
                dr.set_flag(dr.JitFlag.KernelHistory, True)
                dr.kernel_history()
                times = []
                for _ in range(20):
                    t = time.perf_counter()
                    dr.eval(lm.shade(s, vis, mode))
                    dr.sync_thread()
                    times.append(time.perf_counter() - t)
                history = dr.kernel_history()
                dr.set_flag(dr.JitFlag.KernelHistory, False)
                print(mode, level, len(history), statistics.median(times))
        print("ok")
    """)
    r = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=600)
    assert r.returncode == 0 and r.stdout.strip().endswith("ok"), r.stderr[-2000:]


def test_frames_shaded_from_several_threads_are_the_traced_frames():
    """A frozen frame is one object for every thread: without shade's lock, two threads
    replaying it at once crashed or hung the interpreter. In a subprocess, so that a crash
    fails this test, not the session."""
    script = textwrap.dedent("""
        import sys, threading
        import numpy as np
        sys.path.insert(0, %r)
        import localmodel as lm
        from test_frozen import scene_of
        scenes = [scene_of(light_colour=(0.1 * k, 0.5, 0.9 - 0.1 * k)) for k in range(4)]
        bufs = [lm.visibility(s) for s in scenes]
        for mode in lm.MODES:                     # recorded here: the threads replay one object
            lm.shade(scenes[0], bufs[0], mode)
        out = {}
        def work(k):
            for mode in lm.MODES:
                out[k, mode] = np.asarray(lm.resolve(bufs[k], lm.shade(scenes[k], bufs[k], mode)))
        threads = [threading.Thread(target=work, args=(k,)) for k in range(4)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        for k, s in enumerate(scenes):
            for mode in lm.MODES:
                traced = np.asarray(lm.resolve(bufs[k], lm.shade(s, bufs[k], mode, frozen=False)))
                assert np.array_equal(out[k, mode], traced), (k, mode)
        print("ok")
    """ % os.path.dirname(os.path.abspath(__file__)))
    for _ in range(3):
        try:
            r = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120)
        except subprocess.TimeoutExpired:
            pytest.fail("threads replaying one frozen frame hung")
        assert r.returncode == 0 and r.stdout.strip().endswith("ok"), r.stderr[-2000:]
