"""GLUT's teapot: freeglut's construction, checked by an independent evaluation
(docs/design.md §2; freeglut 3 ``fg_teapot.c``).

The oracle here shares only the data (``CONTROL_POINTS``, ``INPUT_PATCHES``) with
``localmodel.teapot``: it evaluates each input patch by de Casteljau's algorithm, then
copies the *evaluated vertices* as freeglut's ``rotOrReflect`` does (rotations of the
vertex values, the flip by reversing rows of the vertex grid), where localmodel transforms
control points and evaluates Bernstein sums.
"""

from __future__ import annotations

import numpy as np
import pytest

import localmodel as lm
from localmodel import geometry, teapot

from bezier_oracle import oracle_teapot

GRIDS = (2, 8, 13)


@pytest.mark.parametrize("grid", GRIDS)
def test_teapot_is_freeglut_vertex_for_vertex(grid):
    m = geometry.teapot(1.5, grid)
    P, N = oracle_teapot(1.5, grid)
    assert len(m.positions) == 32 * grid * grid and len(m.faces) == 64 * (grid - 1) ** 2
    np.testing.assert_allclose(m.positions, P, rtol=0, atol=1e-14)
    np.testing.assert_allclose(m.normals, N, rtol=0, atol=1e-12)


def test_teapot_triangles_are_freeglut_indices():
    # fghTeaset: per patch p, square (r, c): (row1, row2, row2+1), (row1, row2+1, row1+1)
    n = 8
    expected = []
    for p in range(32):
        for r in range(n - 1):
            for c in range(n - 1):
                row1 = p * n * n + r * n + c
                row2 = row1 + n
                expected += [[row1, row2, row2 + 1], [row1, row2 + 1, row1 + 1]]
    np.testing.assert_array_equal(geometry.teapot(1.0, n).faces, expected)


def test_teapot_orientation_and_scale_are_glutSolidTeapots():
    m = geometry.teapot(1.0)                                  # grid 8 = GLUT_SOLID_N_SUBDIV
    assert len(m.faces) == 3136
    np.testing.assert_allclose(m.positions[0], [0.7, (2.4 - 1.575) / 2, 0.0])   # rim: (1.4, 0, 2.4)/2
    # the lid's apex and the bottom's centre on the y axis, with freeglut's fixed normals
    lid = 12 * 64                                              # first lid patch, row 0
    assert np.allclose(m.positions[lid], [0.0, (3.15 - 1.575) / 2, 0.0])
    np.testing.assert_array_equal(m.normals[lid:lid + 8], [[0.0, 1.0, 0.0]] * 8)
    bottom = 20 * 64
    np.testing.assert_allclose(m.positions[bottom], [0.0, -1.575 / 2, 0.0])
    np.testing.assert_array_equal(m.normals[bottom:bottom + 8], [[0.0, -1.0, 0.0]] * 8)
    # y up, spout to +x (its tip at data x = 3.2..3.525), handle to -x (data x = -3)
    lo, hi = m.positions.min(0), m.positions.max(0)
    assert hi[1] == pytest.approx(0.7875) and lo[1] == pytest.approx(-0.7875)
    assert 1.6 < hi[0] < 1.7625 and lo[0] == pytest.approx(-1.5)
    assert hi[2] == pytest.approx(1.0) and lo[2] == pytest.approx(-1.0)
    # size scales linearly
    np.testing.assert_allclose(geometry.teapot(2.5).positions, 2.5 * m.positions, atol=1e-14)


def test_teapot_winds_clockwise_seen_from_outside_as_freeglut_documents():
    m = geometry.teapot(1.0, 16)
    fn = m.face_normals
    ok = np.linalg.norm(fn, axis=1) > 0
    outward = np.einsum("ij,ij->i", fn, m.normals[m.faces].mean(axis=1))
    assert (outward[ok] < 0).mean() > 0.98           # the winding normal points inward


def test_patch_boundaries_meet():
    # rim row 3 = body row 0 (shared control points 12..15): identical vertices
    m = geometry.teapot(1.0, 9)
    rim_last = m.positions[0 * 81 + 8 * 9: 0 * 81 + 9 * 9]
    body_first = m.positions[4 * 81: 4 * 81 + 9]
    np.testing.assert_array_equal(rim_last, body_first)


def test_analytic_normals_match_the_surfaces_derivatives():
    cp = teapot.patches(1.0)
    rng = np.random.default_rng(3)
    u, v = rng.random(200), rng.random(200)
    for p in range(32):
        n = teapot.normals(cp[p], u, v)
        # independent: central differences of the surface
        h = 1e-6
        S = lambda a, b: teapot.evaluate(cp[p], a, b)[0]  # noqa: E731
        tu = (S(u + h, v) - S(u - h, v)) / (2 * h)
        tv = (S(u, v + h) - S(u, v - h)) / (2 * h)
        ref = np.cross(tv, tu)
        ref /= np.linalg.norm(ref, axis=1, keepdims=True)
        assert np.abs(n - ref).max() < 1e-5, p


def test_degenerate_rows_have_the_limit_normal():
    cp = teapot.patches(1.0)
    v = np.linspace(0.0, 1.0, 11)
    for p in range(20, 24):                                # the bottom: row 0 collapses exactly
        np.testing.assert_allclose(teapot.normals(cp[p], np.zeros(11), v), [[0, -1, 0]] * 11, atol=1e-12)
        np.testing.assert_allclose(teapot.normals(cp[p], np.full(11, 1e-7), v), [[0, -1, 0]] * 11, atol=1e-6)
    patch = np.repeat(np.arange(12, 16), 11)               # the lid's top, folded at its apex
    n = teapot.outward_normals(cp, patch, np.zeros(44), np.tile(v, 4))
    np.testing.assert_allclose(n, [[0, 1, 0]] * 44, atol=1e-9)
    raw = teapot.normals(cp[12], np.full(11, 1e-5), v)
    assert (raw[:, 1] < 0).any()                           # the fold is real in the data


def test_teapot_scene_shape_validates_like_the_others():
    doc = {"lights": [{}], "objects": [{"shape": "teapot", "size": 0.5, "grid": "$g"}], "parameters": {"g": 5}}
    s = lm.load_scene(doc)
    assert len(s.objects[0].mesh.faces) == 64 * 16
    assert len(lm.load_scene(doc, g=9).objects[0].mesh.faces) == 64 * 64
    for bad, rule in (({"grid": 1}, "objects[0].grid"), ({"size": 0.0}, "objects[0].size"),
                      ({"grid": 2.5}, "objects[0].grid"), ({"slices": 4}, "objects[0].slices")):
        with pytest.raises(lm.SceneError) as e:
            lm.load_scene({"lights": [{}], "objects": [{"shape": "teapot", **bad}]})
        assert e.value.field == rule
    with pytest.raises(lm.SceneError, match="did you mean 'teapot'"):
        lm.load_scene({"objects": [{"shape": "teapots"}]})
