"""Visibility by GL 2.1's rasterization rules (docs/design.md §3, localmodel.raster).

One test per rule. Where a rule is implementation-defined, the reference is llvmpipe's
arithmetic as ``numpy_raster.py`` writes it out independently (``test_conformance_gl.py``
checks both against llvmpipe itself); ray casting at the same sample positions is the
reference for what the rules do not change (barycentrics, depth, sample positions).
"""

from __future__ import annotations

import numpy as np
import pytest

import localmodel as lm
from localmodel import raster

import numpy_raster


def sheet(n=8, size=6.0, jitter=0.0, seed=0):
    """An n x n grid of triangles in the xy plane, front (+z) counter-clockwise, its inner
    vertices moved by up to ``jitter`` of a cell (a watertight tiling)."""
    t = np.linspace(-size / 2, size / 2, n + 1)
    x, y = np.meshgrid(t, t, indexing="xy")
    rng = np.random.default_rng(seed)
    inner = (np.abs(x) < size / 2) & (np.abs(y) < size / 2)
    d = jitter * size / n
    x = x + np.where(inner, rng.uniform(-d, d, x.shape), 0.0)
    y = y + np.where(inner, rng.uniform(-d, d, y.shape), 0.0)
    pos = np.stack([x, y, np.zeros_like(x)], -1).reshape(-1, 3)
    i, j = np.meshgrid(np.arange(n), np.arange(n), indexing="xy")
    v00 = (j * (n + 1) + i).ravel()
    v10, v01, v11 = v00 + 1, v00 + n + 1, v00 + n + 2
    faces = np.concatenate([np.stack([v00, v10, v11], 1), np.stack([v00, v11, v01], 1)])
    return {"shape": "mesh", "positions": pos, "normals": np.tile([0.0, 0.0, 1.0], (len(pos), 1)), "faces": faces}


def scene_of(*objects, size=(96, 72), **camera):
    return lm.load_scene({"camera": {"width": size[0], "height": size[1], **camera},
                          "lights": [{"position": [0.0, 0.0, 1.0, 0.0]}], "objects": list(objects)})


def prims(vis):
    h, w, k = vis.height, vis.width, vis.samples
    return np.where(np.asarray(vis.valid), np.asarray(vis.prim).astype(np.int64), -1).reshape(h, w, k * k)


def test_a_sample_on_an_edge_shared_by_two_triangles_belongs_to_exactly_one():
    # A watertight tiling that covers the whole view: every sample is covered by exactly
    # one fragment (no gaps, no sample drawn twice), also with 3x3 samples per pixel.
    for jitter, samples in ((0.0, 1), (0.3, 1), (0.3, 3)):
        scene = scene_of({**sheet(12, 6.0, jitter), "transform": [{"translate": [0.0, 0.0, -2.0]}]},
                         size=(80, 60), fovy=60.0)
        vis = lm.visibility(scene, samples)
        total = 80 * 60 * samples ** 2
        assert vis.covered.count == total
        assert vis.stats.fragments == total, (jitter, samples, vis.stats.fragments, total)


def test_coverage_is_llvmpipes_on_scenes_with_clipping_and_shared_edges():
    # the independent numpy rasterizer (llvmpipe's arithmetic, one triangle at a time)
    scenes = [
        scene_of({**sheet(10, 8.0, 0.25), "transform": [{"translate": [0.3, -0.2, -3.0]}, {"rotate": [50.0, 1, 0.3, 0]}]},
                 {"shape": "sphere", "slices": 12, "stacks": 8, "transform": [{"translate": [0.4, 0.2, -2.5]}]}),
        # the camera inside a torus: triangles through the near plane and the view's sides
        scene_of({"shape": "torus", "inner": 0.4, "outer": 1.5, "sides": 10, "rings": 16,
                  "transform": [{"translate": [-1.5, 0.0, 0.0]}, {"rotate": [90.0, 1, 0, 0]}]}, near=0.2, far=6.0),
        # one triangle larger than the view, behind a cube
        scene_of({"shape": "mesh", "positions": [[-30, -20, 0], [35, -25, 0], [0, 40, 0]], "faces": [[0, 1, 2]],
                  "transform": [{"translate": [0.0, 0.0, -4.0]}]},
                 {"shape": "cube", "size": 1.0, "transform": [{"translate": [0.2, 0.1, -3.0]}, {"rotate": [30, 1, 1, 0]}]}),
    ]
    for scene in scenes:
        ref, ref_front = numpy_raster.rasterize(scene)
        vis = lm.visibility(scene)
        got = prims(vis)[:, :, 0]
        assert (ref >= 0).sum() > 500
        np.testing.assert_array_equal(got, ref)
        front = np.asarray(vis.front).reshape(ref.shape)
        np.testing.assert_array_equal(front[ref >= 0], ref_front[ref >= 0])


def test_a_sample_exactly_on_a_horizontal_or_vertical_edge_goes_by_the_top_left_rule():
    # Diamonds of four triangles meeting at y = 0: with an odd image height their horizontal
    # edges run through the centres of the view's middle row (window y = 22.5), where only the
    # fill rule decides the owner. The large diamond takes the general setup, the small one
    # (within 2x2 pixels) the one for small triangles; the middle sample of 3x3 per pixel is
    # the pixel's centre, so supersampling must give it the same owner.
    P = [[0, 0, 0], [1, 0, 0], [0, 1, 0], [-1, 0, 0], [0, -1, 0]]
    F = [[0, 1, 2], [0, 2, 3], [0, 3, 4], [0, 4, 1]]
    diamond = {"shape": "mesh", "positions": P, "faces": F, "normals": [[0, 0, 1]] * 5}
    scene = scene_of({**diamond, "transform": [{"translate": [0.0, 0.0, -3.0]}]},
                     {**diamond, "transform": [{"translate": [1.5, 0.0, -3.0]}, {"scale": [0.06, 0.06, 1.0]}]},
                     size=(63, 45))
    ref, _ = numpy_raster.rasterize(scene)
    one = prims(lm.visibility(scene))[:, :, 0]
    assert (ref >= 4).sum() >= 1 and (ref[22] >= 0).sum() > 20       # the small diamond; the edge row
    np.testing.assert_array_equal(one, ref)
    np.testing.assert_array_equal(prims(lm.visibility(scene, 3))[:, :, 4], one)


def test_window_coordinates_snap_to_subpixel_bits():
    # Fewer subpixel bits move edges by up to half a coarser step: ownership changes at
    # some edge samples, and the numpy reference with the same bits agrees.
    scene = scene_of({**sheet(14, 6.0, 0.3, seed=2), "transform": [{"translate": [0.0, 0.0, -2.2]}, {"rotate": [20, 1, 0, 0]}]})
    eight = prims(lm.visibility(scene))[:, :, 0]
    two = prims(lm.visibility(scene, subpixel_bits=2))[:, :, 0]
    assert (eight != two).sum() > 10
    np.testing.assert_array_equal(two, numpy_raster.rasterize(scene, subpixel_bits=2)[0])


def test_facing_is_the_sign_of_the_window_area():
    tri = {"shape": "mesh", "positions": [[-1, -1, 0], [1, -1, 0], [0, 1, 0]], "faces": [[0, 1, 2]],
           "transform": [{"translate": [0.0, 0.0, -3.0]}]}
    ccw = lm.visibility(scene_of(tri))
    cw = lm.visibility(scene_of({**tri, "faces": [[0, 2, 1]]}))
    assert ccw.covered.count > 100 and ccw.covered.count == cw.covered.count
    assert np.asarray(ccw.covered.front).all() and not np.asarray(cw.covered.front).any()


def test_a_triangle_through_the_near_plane_is_cut_not_dropped():
    # one corner 1 unit behind the eye: GL clips in homogeneous space and draws the rest
    tri = {"shape": "mesh", "positions": [[-1.0, -0.5, -3.0], [1.0, -0.5, -3.0], [0.0, -0.3, 1.0]],
           "faces": [[0, 1, 2]]}
    scene = scene_of(tri, near=0.5)
    vis = lm.visibility(scene)
    assert vis.stats.triangles_clipped == 1 and vis.stats.triangles_rasterized == 1
    ray = lm.visibility(scene, method="raycast")
    both = np.asarray(vis.valid) & np.asarray(ray.valid)
    assert vis.covered.count > 1000
    assert abs(vis.covered.count - ray.covered.count) < 0.02 * ray.covered.count
    # eye depth: from the near plane on, as the rays see it
    assert np.asarray(vis.depth)[np.asarray(vis.valid)].min() >= 0.5 - 1e-5
    np.testing.assert_allclose(np.asarray(vis.depth)[both], np.asarray(ray.depth)[both], rtol=2e-4)


def test_the_nearer_fragment_wins_and_at_equal_depth_the_first_drawn():
    quad = {**sheet(2, 3.0), "transform": [{"translate": [0.0, 0.0, -3.0]}]}
    near = {**sheet(2, 1.0), "transform": [{"translate": [0.0, 0.0, -2.5]}]}
    vis = lm.visibility(scene_of(quad, near, quad))
    obj = np.asarray(vis.object)[np.asarray(vis.valid)]
    assert set(np.unique(obj)) == {0, 1}                  # the third object (a copy of the first) never wins
    assert (obj == 1).sum() > 200                          # the nearer one wins where it is
    # and the depth test is exact whatever the order the lanes ran in: the same buffer
    # every time
    runs = [prims(lm.visibility(scene_of(near, quad, quad))) for _ in range(3)]
    assert all(np.array_equal(runs[0], r) for r in runs[1:])


def test_the_coarse_depth_test_skips_only_fragments_that_cannot_pass():
    # Big triangles whose back faces cover the view: a front-facing wall and a copy of it
    # drawn after it (ties: the first drawn wins), two back-facing sheets through the wall
    # at opposite slopes (along a row each goes from behind the wall to in front of it), and
    # a coarse sphere cut open by the near plane and the view's sides (its back faces
    # show). Front faces first, then back faces against the cells' largest stored keys:
    # the same buffer and the same fragment counts as the plain test, with 2x2 samples too.
    wall = {**sheet(2, 8.0), "transform": [{"translate": [0.0, 0.0, -3.0]}]}
    backs = [{**sheet(2, 3.0), "transform": [{"translate": [1.2, y, -3.0]}, {"rotate": [180 + a, 0, 1, 0]},
                                             {"translate": [0.4, 0.0, 0.0]}]}      # the crossing inside triangles
             for y, a in ((0.8, 35.0), (-0.8, -35.0))]
    cut = {"shape": "sphere", "slices": 9, "stacks": 7, "transform": [{"translate": [-1.0, -0.3, -0.7]}]}
    scene = scene_of(wall, wall, *backs, cut, size=(97, 71), near=0.4)
    geo = lm.eye_geometry(scene)
    for samples in (1, 2):
        plain = raster.rasterize(geo, scene.camera, samples, coarse_depth=False)
        coarse = raster.rasterize(geo, scene.camera, samples, coarse_depth=True)
        assert coarse["stats"].coarse_depth and not plain["stats"].coarse_depth
        a, b = plain["per_sample"](), coarse["per_sample"]()
        for name in ("valid", "prim", "b1", "b2", "front"):
            np.testing.assert_array_equal(np.asarray(a[name]), np.asarray(b[name]), err_msg=name)
        np.testing.assert_array_equal(plain["stats"].fragments_per_triangle, coarse["stats"].fragments_per_triangle)
        valid = np.asarray(a["valid"])
        obj, front = np.asarray(a["object"])[valid], np.asarray(a["front"])[valid]
        assert set(np.unique(obj)) == {0, 2, 3, 4}               # the copy of the wall never wins
        assert not front[obj == 2].any() and not front[obj == 4].all()   # back faces show
        assert plain["stats"].triangles_clipped > 0


def test_barycentrics_and_depth_are_the_perspective_correct_ones_of_ray_casting():
    scene = scene_of({"shape": "sphere", "slices": 16, "stacks": 12,
                      "transform": [{"translate": [0.2, 0.0, -4.0]}, {"rotate": [60, 1, 0.2, 0]}]}, size=(120, 90))
    for samples in (1, 2):
        vis, ray = lm.visibility(scene, samples), lm.visibility(scene, samples, method="raycast")
        same = np.asarray(vis.valid) & np.asarray(ray.valid) & (np.asarray(vis.prim) == np.asarray(ray.prim))
        assert same.sum() > 0.95 * np.asarray(ray.valid).sum()
        # float32 both (GL's clip coordinates here, Mitsuba's eye-space triangles there);
        # screen-linear barycentrics would be off by ~1e-2 on this sphere
        for f in ("b1", "b2"):
            np.testing.assert_allclose(np.asarray(getattr(vis, f))[same], np.asarray(getattr(ray, f))[same], atol=1e-4)
        np.testing.assert_allclose(np.asarray(vis.depth)[same], np.asarray(ray.depth)[same], rtol=1e-5)


def test_supersampling_keeps_the_sample_positions_of_ray_casting():
    scene = scene_of({"shape": "sphere", "slices": 24, "stacks": 16, "transform": [{"translate": [0, 0, -4.0]}]},
                     size=(48, 40))
    for k in (2, 3, 4):
        vis, ray = lm.visibility(scene, k), lm.visibility(scene, k, method="raycast")
        differ = np.asarray(vis.valid) != np.asarray(ray.valid)
        assert differ.sum() <= 0.01 * np.asarray(ray.valid).sum(), (k, differ.sum())
        np.testing.assert_allclose(vis.coverage, ray.coverage, atol=0.5)


def test_work_counts_are_exposed():
    scene = scene_of({"shape": "sphere", "slices": 12, "stacks": 8, "transform": [{"translate": [0, 0, -4.0]}]},
                     {"shape": "cube", "size": 0.4, "transform": [{"translate": [3.0, 0.0, -4.0]}]},
                     {"shape": "cube", "size": 0.4, "transform": [{"translate": [0.0, 0.0, 5.0]}]})  # behind the eye
    st = lm.visibility(scene).stats
    tris = sum(len(o.mesh.faces) for o in scene.objects)
    assert st.triangles_submitted == tris
    assert st.triangles_covering <= st.triangles_rasterized < tris      # the cube behind the eye is culled
    f = st.fragments_per_triangle
    assert f.shape == (tris,) and f.sum() == st.fragments
    # a closed sphere: about as many fragments behind as in front
    assert st.fragments > 1.6 * lm.visibility(scene).covered.count


def test_ray_casting_remains_selectable():
    scene = scene_of({"shape": "sphere", "transform": [{"translate": [0, 0, -4.0]}]})
    ray = lm.visibility(scene, method="raycast")
    assert ray.method == "raycast" and ray.stats is None and ray.covered.count > 0
    assert lm.visibility(scene).method == "raster"
    with pytest.raises(ValueError, match="method"):
        lm.visibility(scene, method="bvh")


def test_the_mvp_is_mesas_float32_product():
    P = lm.load_scene("seed-example-2").camera.projection
    M = np.eye(4)
    M[:3, 3] = (0.1, 0.2, -5.0)
    got = raster.mvp_float32(P, M)
    assert got.dtype == np.float32
    np.testing.assert_allclose(got, (P @ M).astype(np.float32), rtol=1e-6)
