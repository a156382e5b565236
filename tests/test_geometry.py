"""GLUT-equivalent solids, vertex normals and mesh files (docs/design.md §2)."""

from __future__ import annotations

import numpy as np
import pytest

import localmodel as lm
from localmodel import geometry


def outward(mesh):
    fn = mesh.face_normals
    vn = mesh.normals[mesh.faces].mean(axis=1)
    return np.einsum("ij,ij->i", fn, vn) > 0


@pytest.mark.parametrize("slices, stacks", [(3, 2), (8, 6), (400, 400)])
def test_sphere_matches_freeglut_counts_and_is_counter_clockwise_outside(slices, stacks):
    m = geometry.sphere(1.5, slices, stacks)
    assert len(m.positions) == slices * (stacks - 1) + 2
    assert len(m.faces) == 2 * slices * (stacks - 1)
    assert outward(m).all()
    np.testing.assert_allclose(np.linalg.norm(m.normals, axis=1), 1.0, atol=1e-12)
    np.testing.assert_allclose(m.positions, 1.5 * m.normals, atol=1e-12)   # analytic normals
    assert m.positions[0, 2] == 1.5 and m.positions[-1, 2] == -1.5          # poles on ±z


@pytest.mark.parametrize("sides, rings", [(3, 3), (16, 24), (800, 800)])
def test_torus_matches_freeglut_counts_and_analytic_normals(sides, rings):
    m = geometry.torus(0.3, 0.6, sides, rings)
    assert len(m.positions) == sides * rings and len(m.faces) == 2 * sides * rings
    assert outward(m).all()
    # the normal points from the tube's centre circle to the vertex
    p = m.positions
    centre = 0.6 * p[:, :2] / np.linalg.norm(p[:, :2], axis=1, keepdims=True)
    radial = p - np.column_stack([centre, np.zeros(len(p))])
    np.testing.assert_allclose(radial / 0.3, m.normals, atol=1e-12)


def test_cube_has_face_normals_and_freeglut_quad_split():
    m = geometry.cube(2.0)
    assert len(m.positions) == 24 and len(m.faces) == 12
    assert outward(m).all()
    assert np.abs(m.positions).max() == 1.0
    np.testing.assert_array_equal(m.faces[:2], [[0, 1, 2], [0, 2, 3]])


@pytest.mark.parametrize("divisions", [2, 5])
def test_a_subdivided_cube_is_a_grid_on_each_face_of_the_same_cube(divisions):
    m = geometry.cube(2.0, divisions)
    assert len(m.positions) == 6 * (divisions + 1) ** 2 and len(m.faces) == 12 * divisions ** 2
    assert outward(m).all()
    assert np.abs(m.positions).max() == 1.0
    # every vertex on a face of [-1, 1]³, with that face's normal
    np.testing.assert_allclose((m.positions * m.normals).sum(axis=1), 1.0, atol=1e-12)
    np.testing.assert_allclose(m.face_normals, m.normals[m.faces[:, 2]], atol=1e-12)
    area = 0.5 * np.linalg.norm(np.cross(*(m.positions[m.faces[:, k]] - m.positions[m.faces[:, 0]] for k in (1, 2))), axis=1)
    assert area.sum() == pytest.approx(24.0)


@pytest.mark.parametrize("divisions", [1, 3])
def test_rectangle_is_a_grid_of_quads_in_the_z0_plane_facing_plus_z(divisions):
    m = geometry.rectangle(3.0, 2.0, divisions)
    assert len(m.positions) == (divisions + 1) ** 2 and len(m.faces) == 2 * divisions ** 2
    np.testing.assert_allclose(m.face_normals, np.broadcast_to([0, 0, 1], (len(m.faces), 3)), atol=1e-12)
    np.testing.assert_array_equal(m.normals, np.broadcast_to([0.0, 0.0, 1.0], m.positions.shape))
    assert m.positions[:, 0].min() == -1.5 and m.positions[:, 1].max() == 1.0 and not m.positions[:, 2].any()
    area = 0.5 * np.linalg.norm(np.cross(*(m.positions[m.faces[:, k]] - m.positions[m.faces[:, 0]] for k in (1, 2))), axis=1)
    assert area.sum() == pytest.approx(6.0)


@pytest.mark.parametrize("slices, loops", [(3, 1), (16, 4)])
def test_disk_has_glus_slices_and_loops_inside_the_circle_facing_plus_z(slices, loops):
    m = geometry.disk(0.5, slices, loops)
    assert len(m.positions) == 1 + slices * loops and len(m.faces) == slices * (2 * loops - 1)
    np.testing.assert_allclose(m.face_normals, np.broadcast_to([0, 0, 1], (len(m.faces), 3)), atol=1e-12)
    r = np.linalg.norm(m.positions[:, :2], axis=1)
    np.testing.assert_allclose(np.sort(np.unique(np.round(r, 12))), 0.5 * np.arange(loops + 1) / loops, atol=1e-12)
    # the triangles tile the inscribed polygon: area (n/2)·r²·sin(2π/n)
    area = 0.5 * np.linalg.norm(np.cross(*(m.positions[m.faces[:, k]] - m.positions[m.faces[:, 0]] for k in (1, 2))), axis=1)
    assert area.sum() == pytest.approx(slices / 2 * 0.25 * np.sin(2 * np.pi / slices))


@pytest.mark.parametrize("slices, stacks", [(3, 1), (24, 5)])
def test_cylinder_is_glus_open_tube_with_outward_radial_normals(slices, stacks):
    m = geometry.cylinder(0.4, 2.0, slices, stacks)
    assert len(m.positions) == slices * (stacks + 1) and len(m.faces) == 2 * slices * stacks
    assert outward(m).all()
    np.testing.assert_allclose(np.linalg.norm(m.positions[:, :2], axis=1), 0.4, atol=1e-12)
    np.testing.assert_allclose(m.normals[:, :2] * 0.4, m.positions[:, :2], atol=1e-12)
    assert not m.normals[:, 2].any()
    np.testing.assert_allclose(np.unique(m.positions[:, 2]), 2.0 * np.arange(stacks + 1) / stacks, atol=1e-12)


@pytest.mark.parametrize("shape, keys", [("disk", {"slices": 8, "loops": 3}), ("cylinder", {"stacks": 2}),
                                         ("rectangle", {"divisions": 4}), ("cube", {"divisions": 3})])
def test_the_new_shapes_are_scene_objects_whose_mesh_is_their_geometry(shape, keys):
    s = lm.load_scene({"objects": [{"shape": shape, **keys}]})
    (o,) = s.objects
    want = {"disk": lambda: geometry.disk(1.0, 8, 3), "cylinder": lambda: geometry.cylinder(1.0, 1.0, 16, 2),
            "rectangle": lambda: geometry.rectangle(1.0, 1.0, 4), "cube": lambda: geometry.cube(1.0, 3)}[shape]()
    np.testing.assert_array_equal(o.mesh.positions, want.positions)
    np.testing.assert_array_equal(o.mesh.faces, want.faces)


def test_strip_triangles_keep_the_strip_provoking_vertex_last():
    # freeglut's middle stacks are strips (a, b, c, d, ...): triangle k ends in vertex k + 2
    m = geometry.sphere(1.0, 4, 3)
    strip = [5, 1, 6, 2, 7, 3, 8, 4, 5, 1]
    middle = m.faces[4:12]        # after the top cap's 4 triangles
    np.testing.assert_array_equal(middle[:, 2], strip[2:])


@pytest.mark.parametrize("weighting", ["average", "area", "angle"])
def test_vertex_normals_of_a_closed_mesh_point_outward(weighting):
    s = geometry.sphere(1.0, 12, 8)
    n = geometry.vertex_normals(s.positions, s.faces, weighting)
    assert (np.einsum("ij,ij->i", n, s.normals) > 0.95).all()


def test_vertex_normal_weightings_differ_as_defined():
    # a corner shared by one big and one small face: area weighting leans to the big one
    P = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 0.1]], float)
    F = np.array([[0, 1, 2], [0, 3, 1]])
    avg = geometry.vertex_normals(P, F, "average")[0]
    area = geometry.vertex_normals(P, F, "area")[0]
    np.testing.assert_allclose(avg, np.array([0, 1, 1]) / np.sqrt(2), atol=1e-12)
    assert area[2] > avg[2]


def test_seed_average_formula_normalises_the_sum_of_unit_face_normals():
    P = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [-1, 0, 0], [0, -1, 0]], float) + [0, 0, 0]
    P[0, 2] = 0.5                                       # a pyramid apex, four faces
    F = np.array([[0, 1, 2], [0, 2, 3], [0, 3, 4], [0, 4, 1]])
    fn = geometry.Mesh(P, np.zeros_like(P), F).face_normals
    expected = fn.sum(0) / np.linalg.norm(fn.sum(0))
    np.testing.assert_allclose(geometry.vertex_normals(P, F, "average")[0], expected, atol=1e-12)


def test_mesh_object_from_a_file_renders(tmp_path):
    path = tmp_path / "quad.obj"
    path.write_text("v -1 -1 0\nv 1 -1 0\nv 1 1 0\nv -1 1 0\nf 1 2 3 4\n")
    scene = lm.load_scene({"camera": {"width": 16, "height": 16}, "lights": [{}],
                           "objects": [{"shape": "mesh", "path": str(path),
                                        "transform": [{"translate": [0, 0, -3]}]}]})
    assert scene.objects[0].mesh.faces.tolist() == [[0, 1, 2], [0, 2, 3]]
    img = lm.render(scene, "gouraud")
    # GL_LIGHT0's defaults (white, directional along +z) on the default material: 0.2·0.2 + 0.8 = 0.84
    np.testing.assert_allclose(img[8, 8], 0.84, atol=1e-6)
