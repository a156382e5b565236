"""Levels of detail for meshes (localmodel.lod) and mesh files as scenes."""

from __future__ import annotations

import importlib.metadata
import math

import numpy as np
import pytest

import localmodel as lm
from localmodel import geometry, lod

from meshes import bumpy, icosphere, sheet, write_ply

HERE = lod.available_simplifiers()
# each simplification test runs with every simplifier; one not installed here is skipped
# (meshoptimizer is the lod extra: pip install -e ".[lod]" needs a C++ compiler)
SIMPLIFIER = pytest.mark.parametrize("using", [
    pytest.param(s, marks=pytest.mark.skipif(s not in HERE, reason=f"{s} is not installed")) for s in lod.SIMPLIFIERS])


def mesh_of(P, F, weighting="average"):
    return geometry.from_arrays(P, F, weighting=weighting)


@SIMPLIFIER
@pytest.mark.parametrize("share", [0.01, 0.1, 0.5])
def test_simplify_reaches_the_count_from_below_near_the_original(share, using):
    m = mesh_of(*bumpy(4))                                  # 5,120 triangles, bounding radius about 1.08
    n = int(round(share * len(m.faces)))
    s = lod.simplify(m, n, using=using)
    assert 0.95 * n <= len(s.faces) <= n
    if using == "meshoptimizer":
        # meshoptimizer keeps vertices in place: every simplified vertex is an original one
        orig = {tuple(p) for p in m.positions}
        assert all(tuple(p) in orig for p in s.positions)
    else:
        # fast-simplification moves each kept vertex to its quadric's optimum: near the surface
        # (within a tenth of the radius of an original vertex; the mesh's edges are about 0.05)
        d = np.linalg.norm(s.positions[:, None, :] - m.positions[None, :, :], axis=-1).min(axis=1)
        assert d.max() < 0.1 and not np.isin(s.positions, m.positions).all(axis=1).all()
    assert s.faces.min() >= 0 and s.faces.max() < len(s.positions)
    assert len(np.unique(s.faces.ravel())) == len(s.positions)       # no unused vertex


@SIMPLIFIER
def test_simplify_keeps_the_outside_out_and_recomputes_normals_by_the_rule(using):
    P, F = icosphere(3)
    for weighting in ("average", "area", "angle"):
        s = lod.simplify(mesh_of(P, F, weighting), 200, weighting, using=using)
        centroid = s.positions[s.faces].mean(axis=1)
        assert (np.einsum("ij,ij->i", s.face_normals, centroid) > 0).all()   # counter-clockwise outside
        np.testing.assert_array_equal(s.normals, geometry.vertex_normals(s.positions, s.faces, weighting))


@SIMPLIFIER
def test_simplify_is_deterministic_and_the_full_count_is_the_mesh_itself(using):
    m = mesh_of(*bumpy(3))
    a = lod.simplify(m, 300, using=using)
    lod._CACHE.clear()
    b = lod.simplify(mesh_of(*bumpy(3)), 300, using=using)
    np.testing.assert_array_equal(a.positions, b.positions)
    np.testing.assert_array_equal(a.faces, b.faces)
    assert lod.simplify(m, len(m.faces), using=using) is m and lod.simplify(m, 10 ** 9, using=using) is m
    with pytest.raises(ValueError):
        lod.simplify(m, 3, using=using)


@SIMPLIFIER
def test_simplify_welds_split_corners_first(using):
    # every triangle with its own three vertices (as an STL-like PLY): welded, it simplifies
    P, F = icosphere(3)
    split = geometry.Mesh(P[F].reshape(-1, 3), np.zeros((3 * len(F), 3)), np.arange(3 * len(F)).reshape(-1, 3))
    s = lod.simplify(split, 128, using=using)
    assert len(s.faces) <= 128 and len(s.positions) < 100


def _split_and_nudged(P, F, scale, seed=0):
    """Every corner its own vertex, each moved by about ``scale`` (relative): patches evaluated
    one by one meet like this."""
    rng = np.random.default_rng(seed)
    Q = P[F].reshape(-1, 3) * (1 + scale * rng.standard_normal((3 * len(F), 1)))
    return Q, np.arange(3 * len(F)).reshape(-1, 3)


def test_weld_near_merges_corners_that_differ_in_the_last_bits_only():
    P, F = icosphere(3)                                      # 642 vertices, 1,280 triangles, closed
    Q, G = _split_and_nudged(P, F, 1e-13)
    assert len(lod.weld(Q, G)[0]) > 3000                     # bit-identical weld: still torn apart
    W, H = lod.weld_near(Q, G)
    assert len(W) == len(P)
    edges, uses = np.unique(np.sort(np.concatenate([H[:, [0, 1]], H[:, [1, 2]], H[:, [2, 0]]]), axis=1),
                            axis=0, return_counts=True)
    assert (uses == 2).all()                                 # closed again: every edge has two faces
    assert np.isin(W, Q).all()                               # positions are input positions
    # corners a thousandth of the radius apart are a real gap: kept apart
    assert len(lod.weld_near(*_split_and_nudged(P, F, 1e-3))[0]) == 3 * len(F)


@SIMPLIFIER
def test_simplify_crosses_seams_of_last_bit_differences(using):
    # torn at every edge by last-bit differences, a closed sphere: without weld_near
    # meshoptimizer stops at once (1,280 triangles) and fast-simplification leaves 64 separate
    # triangles; welded, both give a closed mesh at the count
    Q, G = _split_and_nudged(*icosphere(3), 1e-13)
    s = lod.simplify(geometry.Mesh(Q, np.zeros_like(Q), G), 64, using=using)
    assert 60 <= len(s.faces) <= 64
    _, uses = np.unique(np.sort(np.concatenate([s.faces[:, [0, 1]], s.faces[:, [1, 2]], s.faces[:, [2, 0]]]), axis=1),
                        axis=0, return_counts=True)
    assert (uses == 2).all()


@SIMPLIFIER
def test_simplify_an_open_mesh(using):
    s = lod.simplify(mesh_of(*sheet(16)), 64, using=using)
    assert 48 <= len(s.faces) <= 64


def test_the_simplifier_is_meshoptimizer_where_installed_else_fast_simplification(monkeypatch):
    monkeypatch.delenv("SHADECMP_SIMPLIFIER", raising=False)
    assert "fast-simplification" in HERE                     # a dependency: always there
    assert lod.simplifier() == ("meshoptimizer" if "meshoptimizer" in HERE else "fast-simplification")
    name = lod.simplifier()
    assert lod.simplifier_version() == f"{name} {importlib.metadata.version(name)}"
    monkeypatch.setenv("SHADECMP_SIMPLIFIER", "fast-simplification")
    assert lod.simplifier() == "fast-simplification"
    assert lod.simplifier_version().startswith("fast-simplification ")
    monkeypatch.setenv("SHADECMP_SIMPLIFIER", "qslim")
    with pytest.raises(ValueError, match="expected one of meshoptimizer, fast-simplification, found 'qslim'"):
        lod.simplifier()
    assert lod.simplifier_version().startswith("none (SHADECMP_SIMPLIFIER")


@pytest.mark.skipif(len(HERE) < 2, reason="needs both simplifiers")
def test_each_simplifier_has_its_own_cached_levels():
    m = mesh_of(*bumpy(3))
    a, b = (lod.simplify(m, 300, using=s) for s in lod.SIMPLIFIERS)
    assert a is not b and not np.array_equal(a.positions[:10], b.positions[:10])
    assert lod.simplify(m, 300, using=lod.SIMPLIFIERS[0]) is a


def test_default_counts_are_log_spaced_from_one_percent_to_all():
    m = mesh_of(*bumpy(4))
    counts = lod.default_counts(m)
    assert counts[0] == round(0.01 * len(m.faces)) and counts[-1] == len(m.faces)
    ratios = np.diff(np.log(counts))
    assert np.allclose(ratios, ratios.mean(), rtol=0.05)
    small = lod.default_counts(mesh_of(*icosphere(0)))          # 20 triangles: no level below 4
    assert small[0] == lod.MIN_TRIANGLES and small[-1] == 20 and np.all(np.diff(small) > 0)


def scene_doc(P, F, **obj):
    return {"camera": {"eye": [0.0, 0.5, 4.0], "center": [0, 0, 0], "width": 48, "height": 48},
            "lights": [{"position": [1, 1, 1, 0], "specular": [1, 1, 1]}],
            "objects": [{"shape": "mesh", "positions": P, "faces": F,
                         "material": {"specular": [0.5, 0.5, 0.5], "shininess": 20}, **obj}]}


def test_with_detail_simplifies_the_drawn_mesh_and_keeps_the_original():
    P, F = bumpy(3)
    scene = lm.load_scene(scene_doc(P, F))
    coarse = lod.with_detail(scene, 0, 200)
    assert len(coarse.objects[0].mesh.faces) <= 200 and len(coarse.objects[0].mesh_data.faces) == len(F)
    assert lod.detail(coarse, 0) == len(coarse.objects[0].mesh.faces)
    assert lod.detail_objects(scene) == [0]
    full = lod.with_detail(scene, 0, 10 ** 6).objects[0]          # at or above the count: the original
    assert full.mesh is full.mesh_data
    # through a parameter, as a sweep would
    doc = scene_doc(P, F, triangles="$t")
    doc["parameters"] = {"t": float(len(F))}
    ps = lm.load_scene(doc)
    assert len(ps.objects[0].mesh.faces) == len(F)
    assert len(lod.with_detail(ps, None, 300).objects[0].mesh.faces) <= 300
    assert lod.with_detail(ps, None, 300).parameters["t"] == 300
    img = lm.render(coarse, "gouraud")
    assert img.max() > 0.3


def test_triangles_field_is_validated():
    P, F = icosphere(1)
    for value, rule in ((3, "at least"), (81, "at most the mesh's own 80"), (12.5, "integer")):
        with pytest.raises(lm.SceneError) as e:
            lm.load_scene(scene_doc(P, F, triangles=value))
        assert e.value.field == "objects[0].triangles" and (rule in e.value.rule or "integer" in e.value.rule)
    with pytest.raises(lm.SceneError, match="unknown key"):
        lm.load_scene({"objects": [{"shape": "sphere", "triangles": 10}]})


# ---- Mesh files as scenes ---------------------------------------------------------------

def test_a_mesh_file_is_a_scene_with_a_framing_camera(tmp_path):
    P, F = bumpy(3)
    P = P * [2.0, 1.0, 1.0] + [5.0, -1.0, 3.0]            # off-centre, elongated
    path = tmp_path / "bumpy.ply"
    write_ply(path, P, F)
    scene = lm.load_scene(str(path))
    assert scene.name == "bumpy" and scene.parameters["triangles"] == len(F)
    cam = scene.camera
    c = (P.min(0) + P.max(0)) / 2
    r = np.linalg.norm(P - c, axis=1).max()
    np.testing.assert_allclose(cam.center, c, atol=1e-6)
    D = np.linalg.norm(np.subtract(cam.eye, cam.center))
    assert D == pytest.approx(1.1 * r / math.sin(math.radians(15.0)), rel=1e-6)
    assert cam.near < D - r and cam.far > D + r
    # every vertex projects inside the image, and the mesh spans most of it
    vis = lm.visibility(scene)
    cov = vis.coverage > 0
    rows, cols = np.nonzero(cov)
    assert cov.sum() > 0.2 * cov.size and rows.min() > 0 and cols.min() > 0
    assert rows.max() < cam.height - 1 and cols.max() < cam.width - 1
    img = lm.render(scene, "phong")
    assert img[cov].max() > 0.5                              # key light and a specular highlight
    assert len(scene.lights) == 2 and all(li.frame == "eye" for li in scene.lights)
    m = scene.objects[0].material
    assert m.diffuse[:3] == (0.8, 0.8, 0.8) and m.specular[:3] == (0.5, 0.5, 0.5) and m.shininess == 40.0
    assert len(lm.load_scene(str(path), triangles=500).objects[0].mesh.faces) <= 500


def test_an_obj_file_and_bad_mesh_files(tmp_path):
    P, F = icosphere(1)
    obj = tmp_path / "ball.obj"
    obj.write_text("".join(f"v {x} {y} {z}\n" for x, y, z in P) + "".join(f"f {a + 1} {b + 1} {c + 1}\n" for a, b, c in F))
    assert len(lm.load_scene(str(obj)).objects[0].mesh.faces) == 80
    with pytest.raises(lm.SceneError, match="no such scene file"):
        lm.load_scene(str(tmp_path / "missing.ply"))
    bad = tmp_path / "bad.obj"
    bad.write_text("v 0 0 0\nv 0 0 0\nv 0 0 0\nf 1 2 3\n")
    with pytest.raises(lm.SceneError, match="no extent"):
        lm.load_scene(str(bad))


def test_teapot_written_to_ply_reads_back_as_a_user_mesh(tmp_path):
    tp = geometry.teapot(1.0, 8)
    path = tmp_path / "teapot.ply"
    write_ply(path, tp.positions, tp.faces, tp.normals)
    scene = lm.load_scene(str(path))
    m = scene.objects[0].mesh
    np.testing.assert_array_equal(m.faces, tp.faces)
    np.testing.assert_allclose(m.positions, tp.positions, atol=1e-7)
    np.testing.assert_allclose(m.normals, tp.normals, atol=1e-7)
    # the same triangles drawn as a teapot shape and as the user's mesh give the same image
    doc = scene.document
    as_shape = dict(doc)
    as_shape["objects"] = [{"shape": "teapot", "material": doc["objects"][0]["material"]}]
    a = lm.render(scene, "gouraud")
    b = lm.render(lm.load_scene(as_shape), "gouraud")
    assert np.abs(a - b).max() < 1e-5
    counts = lod.default_counts(m)
    assert counts[0] == 31 and counts[-1] == 3136
    assert len(lod.with_detail(scene, 0, counts[3]).objects[0].mesh.faces) <= counts[3]


@pytest.mark.parametrize("text", [False, True])
def test_ply_polygons_other_than_triangles_still_split_into_fans(tmp_path, text):
    # triangles take plyfile's mapped fast path; quads and mixed polygons the general one
    import plyfile

    P = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [-1, 0.5, 0]], float)
    for polys, expected in (([[0, 1, 2, 3]], [[0, 1, 2], [0, 2, 3]]),
                            ([[0, 1, 2, 3], [0, 3, 4]], [[0, 1, 2], [0, 2, 3], [0, 3, 4]]),
                            ([[0, 1, 2], [0, 2, 3]], [[0, 1, 2], [0, 2, 3]])):
        v = np.array([tuple(p) for p in P], dtype=[("x", "f4"), ("y", "f4"), ("z", "f4")])
        f = np.empty(len(polys), dtype=[("vertex_indices", object)])
        f["vertex_indices"] = [np.array(p, np.int32) for p in polys]
        path = tmp_path / f"poly{len(polys)}{len(polys[0])}.ply"
        plyfile.PlyData([plyfile.PlyElement.describe(v, "vertex"), plyfile.PlyElement.describe(f, "face")],
                        text=text).write(str(path))
        np.testing.assert_array_equal(geometry.load_mesh(str(path)).faces, expected)
