"""A frame with no host synchronisation until its end (localmodel.raster.capacity).

A rasterization pass launched with the capacities of the previous frame of its structure
reads no count on the host; its end reads them once and, where one exceeded its capacity,
rasterizes again, counting. These tests compare every such frame with a frame counted on
the host from the start, bit for bit: the images of every mode, the covered samples and
the work counts.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import localmodel as lm
from localmodel import raster
from localmodel.raster import capacity


def sphere_scene(z=-4.0, x=0.0, slices=24, size=(96, 72), fovy=45.0):
    """A sphere at (x, 0, z); near enough (z ≥ −1.6 at x = 0) it crosses the view volume's
    side planes and goes through the clipper."""
    return lm.load_scene({
        "camera": {"width": size[0], "height": size[1], "fovy": fovy},
        "lights": [{"position": [1.0, 2.0, 2.0, 1.0], "specular": [0.8, 0.8, 0.8]}],
        "objects": [{"shape": "sphere", "slices": slices, "stacks": slices, "transform": [{"translate": [x, 0.0, z]}],
                     "material": {"specular": [0.6, 0.6, 0.6], "shininess": 30.0}}]})


def frame(scene, mode):
    """A frame as ``render`` draws it: visibility not waited for, its end at shade's end."""
    vis = lm.visibility(scene, wait=False)
    return vis, np.asarray(lm.resolve(vis, lm.shade(scene, vis, mode)))


def counted(scene, mode):
    """The same frame with every count read on the host (no capacities kept)."""
    capacity.forget()
    vis = lm.visibility(scene, wait=False)
    assert vis.stats.counted
    return vis, np.asarray(lm.resolve(vis, lm.shade(scene, vis, mode)))


def key_of(scene):
    geo = lm.eye_geometry(scene)
    return capacity.structure_key(geo, scene.camera, 1, raster.SUBPIXEL_BITS)


def assert_same_pass(a, b):
    """Two visibility buffers hold the same pass: covered samples and work counts."""
    ca, cb = a.covered, b.covered
    assert ca.count == cb.count
    for name in ("index", "prim", "b1", "b2", "object", "front"):
        np.testing.assert_array_equal(np.asarray(getattr(ca, name)), np.asarray(getattr(cb, name)), err_msg=name)
    np.testing.assert_array_equal(np.asarray(a.valid), np.asarray(b.valid))
    np.testing.assert_array_equal(a.stats.fragments_per_triangle, b.stats.fragments_per_triangle)
    assert a.stats.triangles_rasterized == b.stats.triangles_rasterized
    assert a.stats.triangles_clipped == b.stats.triangles_clipped
    assert a.stats.counts == b.stats.counts


@pytest.mark.parametrize("mode", lm.MODES)
@pytest.mark.parametrize("z", [-4.0, -1.2], ids=["whole", "clipped"])
def test_a_frame_launched_with_capacities_is_the_counted_frame(z, mode):
    scene = sphere_scene(z)
    ref_vis, ref = counted(scene, mode)
    vis, img = frame(scene, mode)
    assert not vis.stats.counted and vis.stats.reruns == 0
    assert (vis.stats.triangles_clipped > 0) == (z > -1.6)
    np.testing.assert_array_equal(img, ref)
    assert (img > 0).any()
    assert_same_pass(vis, ref_vis)


def test_a_moved_camera_keeps_the_capacities():
    counted(sphere_scene(-4.0), "gouraud")
    moved = sphere_scene(-4.2, x=0.3)                # another camera-space pose, the same structure
    vis, img = frame(moved, "gouraud")
    assert not vis.stats.counted and vis.stats.reruns == 0
    _, ref = counted(moved, "gouraud")
    np.testing.assert_array_equal(img, ref)


def test_a_nearer_object_overflows_once_and_its_frame_is_the_counted_frame():
    counted(sphere_scene(-8.0), "phong")             # capacities of a small sphere
    near = sphere_scene(-2.5)                         # four times the covered samples and lanes
    ref_vis, ref = counted(near, "phong")
    counted(sphere_scene(-8.0), "phong")
    before = capacity.reruns()
    vis, img = frame(near, "phong")
    assert vis.stats.reruns == 1 and capacity.reruns() == before + 1
    np.testing.assert_array_equal(img, ref)
    assert_same_pass(vis, ref_vis)
    again, img2 = frame(near, "phong")                # the capacities grew: no re-run
    assert not again.stats.counted and again.stats.reruns == 0
    np.testing.assert_array_equal(img2, ref)


@pytest.mark.parametrize("count", ["lanes", "fan_lanes", "covered", "clipped"])
@pytest.mark.parametrize("wait", [False, True], ids=["frame", "waited"])
def test_each_count_over_its_capacity_is_detected_and_rerun_bit_identical(count, wait):
    # A clipped frame reads its triangle counts (to clip), so its lanes cannot overflow:
    # the lanes are tried on a sphere inside the view, the clipper's counts on one through it.
    clipped = count in ("fan_lanes", "clipped")
    scene = sphere_scene(-1.2 if clipped else -3.0, slices=12, size=(160, 120))
    ref_vis, ref = counted(scene, "gouraud")
    need = ref_vis.stats.counts
    assert need["lanes"] > 0 and need["covered"] > 0 and (need["fan_lanes"] > 0) == (need["clipped"] > 0) == clipped
    fits = capacity.Capacity(lanes=need["lanes"], fan_lanes=max(need["fan_lanes"], 1), covered=need["covered"],
                             clipped=clipped)
    short = (dataclasses.replace(fits, clipped=False) if count == "clipped"
             else dataclasses.replace(fits, **{count: need[count] - 1}))
    assert capacity.overflowed(short, need) and not capacity.overflowed(fits, need)
    key = key_of(scene)
    before = capacity.reruns()

    capacity.keep(key, fits)                          # exactly enough: no re-run
    vis = lm.visibility(scene, wait=wait)
    img = np.asarray(lm.resolve(vis, lm.shade(scene, vis, "gouraud")))
    assert vis.stats.capacity == fits and vis.stats.reruns == 0
    np.testing.assert_array_equal(img, ref)

    capacity.keep(key, short)                         # one short: detected at the end, re-run
    vis = lm.visibility(scene, wait=wait)
    img = np.asarray(lm.resolve(vis, lm.shade(scene, vis, "gouraud")))
    assert vis.stats.reruns == 1 and capacity.reruns() == before + 1
    np.testing.assert_array_equal(img, ref)
    assert_same_pass(vis, ref_vis)
    assert not capacity.overflowed(capacity.capacity_of(key), need)   # grown to fit


def test_a_frame_short_of_covered_lanes_would_lose_samples():
    """What the end's check guards against: launched one covered lane short, the pass's
    own lanes miss a covered sample (so a frame without the check would lose a pixel)."""
    scene = sphere_scene(-4.0)
    ref_vis, _ = counted(scene, "flat")
    need = ref_vis.stats.counts
    key = key_of(scene)
    capacity.keep(key, capacity.Capacity(lanes=need["lanes"] + 256, fan_lanes=256, covered=need["covered"] - 1,
                                         clipped=False))
    vis = lm.visibility(scene, wait=False)
    lanes = vis._lanes()
    assert lanes.lanes == need["covered"] - 1 and int(lanes.live[0]) == need["covered"]
    assert vis.stats.reruns == 1 and vis.covered.count == need["covered"]
