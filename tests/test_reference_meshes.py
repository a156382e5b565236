"""A reference for every mesh: Loop subdivision (reference.subdivision) as the finest mesh,
used by both tiers when a mesh names no finer reference mesh (docs/design.md §4)."""

from __future__ import annotations

import numpy as np

import localmodel as lm
import reference
from localmodel import geometry, lod
from reference.subdivision import levels_for, loop_subdivide

from meshes import bumpy, icosphere, sheet


def test_loop_keeps_planes_creases_and_corners_of_a_cube():
    # glutSolidCube splits its corners by face normal: 12 crease edges, 8 corners
    r = loop_subdivide(geometry.cube(1.0), 3)
    assert r.creases == 12 and len(r.mesh.faces) == 12 * 4 ** 3
    np.testing.assert_allclose(np.abs(r.mesh.positions).max(axis=1), 0.5, atol=1e-15)   # on the cube
    assert r.displacement < 1e-15
    assert len({tuple(p) for p in r.mesh.positions if np.allclose(np.abs(p), 0.5)}) == 8


def test_loop_limit_positions_do_not_depend_on_the_level():
    # the limit point of a vertex is the same whether it is taken now or after one more level
    P, F = bumpy(1)
    m = geometry.from_arrays(P, F)
    for L in (0, 1):
        a = loop_subdivide(m, L).mesh.positions
        b = loop_subdivide(m, L + 1).mesh.positions[:len(a)]
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-14)
    s = geometry.from_arrays(*sheet(6))                       # open: boundary creases and corners
    a, b = loop_subdivide(s, 1).mesh.positions, loop_subdivide(s, 2).mesh.positions
    np.testing.assert_allclose(a, b[:len(a)], rtol=0, atol=1e-14)
    # the sheet's corners 6 and 42 lie on one triangle each: corners, kept; 0 and 48 lie on
    # two (the grid's diagonal): boundary crease vertices, rounded as B-spline curves are
    np.testing.assert_array_equal(b[[6, 42]], s.positions[[6, 42]])
    assert np.abs(b[[0, 48]] - s.positions[[0, 48]]).max() > 0.01


def test_loop_rounds_a_smooth_mesh_inward_and_keeps_its_winding():
    P, F = icosphere(2)                                       # on the unit sphere
    r = loop_subdivide(geometry.from_arrays(P, F), 2)
    rad = np.linalg.norm(r.mesh.positions, axis=1)
    assert 0.97 < rad.min() and rad.max() < 0.99              # approximating: pulled inside the vertices
    assert 0.01 < r.displacement < 0.03 and r.displacement_rms < r.displacement
    assert r.creases == 0 and len(r.mesh.faces) == len(F) * 16
    centroid = r.mesh.positions[r.mesh.faces].mean(axis=1)
    assert (np.einsum("ij,ij->i", r.mesh.face_normals, centroid) > 0).all()
    np.testing.assert_allclose(np.einsum("ij,ij->i", r.mesh.normals, r.mesh.positions / rad[:, None]), 1.0,
                               atol=2e-3)


def test_split_normals_declare_creases_and_equal_ones_do_not():
    # a triangular prism given with per-face corners: its 9 edges are creases; welded copies
    # with equal normals (the same mesh read as split per triangle) are smooth.
    P, F = icosphere(1)
    N = geometry.vertex_normals(P, F)
    split = geometry.Mesh(P[F].reshape(-1, 3), N[F].reshape(-1, 3), np.arange(3 * len(F)).reshape(-1, 3))
    assert loop_subdivide(split, 1).creases == 0
    faceted = geometry.Mesh(P[F].reshape(-1, 3), np.repeat(geometry.Mesh(P, N, F).face_normals, 3, axis=0),
                            np.arange(3 * len(F)).reshape(-1, 3))
    assert loop_subdivide(faceted, 1).creases == 120          # every edge of the 80 triangles


def test_levels_bring_edges_to_a_pixel_within_the_budget():
    m = geometry.from_arrays(*icosphere(1))                   # 80 triangles, edges ≈ 0.62
    longest = 0.62
    assert levels_for(m, pixels_per_unit=1.0 / longest * 0.9) == 1          # already under a pixel: 1
    assert levels_for(m, pixels_per_unit=100.0) == int(np.ceil(np.log2(100 * 0.6181)))
    assert levels_for(m, pixels_per_unit=1e6) == 7            # 80·4^7 = 1.3 M <= 2^21, 4^8 would not fit
    assert levels_for(m, 1e6, max_triangles=79) == 0


def mesh_scene(P, F, **extra):
    return lm.load_scene({
        "camera": {"eye": [0.0, 0.4, 3.2], "center": [0, 0, 0], "width": 64, "height": 64, "fovy": 45.0},
        "lights": [{"position": [1.0, 1.5, 2.0, 0.0], "specular": [1, 1, 1]}],
        "objects": [{"shape": "mesh", "positions": P, "faces": F,
                     "material": {"specular": [0.6, 0.6, 0.6], "shininess": 30.0}, **extra}],
    })


def test_exact_tier_of_a_mesh_is_its_finest_mesh_and_says_so():
    P, F = icosphere(2)
    scene = mesh_scene(P, F)
    ref = reference.render(scene, "exact", cache=False)
    assert ref.defined.all() and np.isfinite(ref.image).all()
    entry = ref.mapping["surfaces"][0]
    assert entry["kind"] == "subdivision" and entry["truth"] == "the finest mesh"
    assert entry["levels"] >= 2 and entry["triangles"] == len(F) * 4 ** entry["levels"]
    assert 0.01 < entry["displacement"] < 0.03 and entry["displacement_px"] > 0.1
    note = next(n for n in ref.notes if "finest mesh" in n)
    assert "not a true surface" in note and "Loop" in note and "px" in note
    # Phong on the mesh is closer to its smooth limit than Gouraud, and both are off
    vis = lm.visibility(scene)
    same = (vis.coverage == 1) & (ref.coverage == 1)
    err = {m: float(np.abs(lm.render(scene, m, precision="float64") - ref.image)[same].mean()) for m in lm.MODES}
    assert err["phong"] < err["gouraud"] < err["flat"], err


def test_the_exact_tier_gives_unit_normals_at_every_mesh_hit(tmp_path):
    """Inside a triangle the interpolated vertex normal is shorter than 1 (down to 0.93 on
    icosphere(1)'s faces, 1 − 7e-5 on its Loop refinement, in this view); the exact tier
    renormalises it, on the finest mesh as on a coarse reference mesh."""
    P, F = icosphere(1)
    coarse = tmp_path / "coarse.obj"
    coarse.write_text("".join(f"v {float(x)!r} {float(y)!r} {float(z)!r}\n" for x, y, z in P)
                      + "".join(f"f {a + 1} {b + 1} {c + 1}\n" for a, b, c in F))
    for scene, kind in ((mesh_scene(P, F), "subdivision"), (mesh_scene(P, F, reference=str(coarse)), "mesh")):
        surfs = reference.surfaces(scene)
        assert surfs[0].kind == kind
        hits = reference.trace(scene, surfs=surfs)
        assert hits.valid.sum() > 500
        np.testing.assert_allclose(np.linalg.norm(hits.N[hits.valid], axis=1), 1.0, rtol=0, atol=1e-6)


def test_every_level_of_detail_has_the_same_reference():
    P, F = bumpy(3)
    scene = mesh_scene(P, F)
    full = reference.render(scene, "exact", cache=False)
    coarse = reference.render(lod.with_detail(scene, 0, 100), "exact", cache=False)
    np.testing.assert_array_equal(full.image, coarse.image)
    assert reference.surfaces(lod.with_detail(scene, 0, 100))[0].proxy.faces.shape == \
        reference.surfaces(scene)[0].proxy.faces.shape


def test_a_reference_mesh_stays_the_truth(tmp_path):
    P, F = icosphere(1)
    fine = tmp_path / "fine.obj"
    Pf, Ff = icosphere(4)
    fine.write_text("".join(f"v {x} {y} {z}\n" for x, y, z in Pf) + "".join(f"f {a + 1} {b + 1} {c + 1}\n" for a, b, c in Ff))
    s = reference.surfaces(mesh_scene(P, F, reference=str(fine)))[0]
    assert s.kind == "mesh" and len(s.proxy.faces) == len(Ff)


def test_physical_tier_uses_the_same_refined_mesh():
    P, F = icosphere(1)
    scene = mesh_scene(P, F)
    ref = reference.render(scene, "physical", spp=4, cache=False)
    entry = ref.mapping["surfaces"][0]
    assert entry["kind"] == "subdivision" and entry["truth"] == "the finest mesh"
    assert any("finest mesh" in n for n in ref.notes)
    assert ref.integrator == "path"                      # a mesh is not known to be convex
    exact = reference.render(scene, "exact", cache=False)
    np.testing.assert_array_equal(ref.coverage, exact.coverage)


def test_the_finest_mesh_keeps_the_side_of_the_meshs_normals():
    # freeglut's teapot winds clockwise outside while its normals point out: the refined
    # normals follow the normals, not the winding (and winding is kept for GL's facing).
    tp = geometry.teapot(1.0, 6)
    r = loop_subdivide(tp, 2)
    P = r.mesh.positions
    rho = np.hypot(P[:, 0], P[:, 2])
    body = (np.abs(P[:, 1]) < 0.3) & (rho > 0.9) & (rho < 1.01)     # the belt: outward is away from the axis
    radial = P[body] * [1.0, 0.0, 1.0]
    assert body.sum() > 500
    assert (np.einsum("ij,ij->i", r.mesh.normals[body], radial) > 0).mean() > 0.9   # handle, spout roots aside
    fn = r.mesh.face_normals
    assert (np.einsum("ij,ij->i", fn, r.mesh.normals[r.mesh.faces].mean(axis=1)) < 0).mean() > 0.98
