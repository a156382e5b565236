"""OBJ files with their MTL materials (localmodel.wavefront, localmodel.scene.obj): one object
per material, the illumination models as GL state, relative indices, small meshes, files
without a camera, materials = "file" in TOML scenes, and malformed files.

Expected values are written here from the files the tests write (the MTL's numbers, the
faces as written in the positive-index form), not computed by the reader's code.
"""

from __future__ import annotations

import json
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

import localmodel as lm
from compare import analysis
from localmodel import SceneError, geometry

# A closed 2×2×2 box whose six walls face into it (a room), each wall its own material,
# the ceiling emissive; written with quads and with 'v' lines after faces (as the Cornell
# box is), so that relative indices count the vertices read so far.
MTL = """# walls
newmtl floor
Ka 0.1 0.1 0.1
Kd 0.6 0.6 0.6
Ks 0.2 0.2 0.2
Ns 30
illum 2
newmtl red
Kd 0.7 0.1 0.1
illum 1
newmtl green
Kd 0.1 0.7 0.1
Ks 0.5 0.5 0.5
Ns 10
illum 1
newmtl lamp
Kd 0 0 0
Ke 2 1.5 1
illum 2
newmtl back
Kd 0.3 0.3 0.9
illum 0
newmtl front
Kd 0.5 0.5 0.5
"""

# (material, four corners counter-clockwise seen from inside the box: the walls face into it)
WALLS = [
    ("floor", [(-1, -1, -1), (-1, -1, 1), (1, -1, 1), (1, -1, -1)]),
    ("lamp", [(-1, 1, -1), (1, 1, -1), (1, 1, 1), (-1, 1, 1)]),
    ("red", [(-1, -1, -1), (-1, 1, -1), (-1, 1, 1), (-1, -1, 1)]),
    ("green", [(1, -1, -1), (1, -1, 1), (1, 1, 1), (1, 1, -1)]),
    ("back", [(-1, -1, -1), (1, -1, -1), (1, 1, -1), (-1, 1, -1)]),
    ("front", [(-1, -1, 1), (-1, 1, 1), (1, 1, 1), (1, -1, 1)]),
]


def write_box(folder: Path, relative: bool = True, mtl: str | None = MTL) -> Path:
    """The box as an OBJ: each wall's vertices, then its face, with relative indices
    (``f -4 -3 -2 -1``) or the same faces with positive ones."""
    lines = ["mtllib box.mtl"] if mtl is not None else []
    for w, (name, corners) in enumerate(WALLS):
        lines += [f"o {name}_wall", f"usemtl {name}"] + [f"v {x} {y} {z}" for x, y, z in corners]
        lines.append("f -4 -3 -2 -1" if relative else "f " + " ".join(str(4 * w + k) for k in (1, 2, 3, 4)))
    (folder / "box.obj").write_text("\n".join(lines) + "\n")
    if mtl is not None:
        (folder / "box.mtl").write_text(mtl)
    return folder / "box.obj"


@pytest.fixture
def box(tmp_path) -> Path:
    return write_box(tmp_path)


# ---- One object per material, the illumination models ---------------------------------------

def test_each_material_is_one_object_with_its_mtl_values(box):
    scene = lm.load_scene(str(box))
    by = {o.mesh_data is not None and scene.document["objects"][k]["usemtl"]: o for k, o in enumerate(scene.objects)}
    assert list(by) == ["floor", "lamp", "red", "green", "back", "front"]          # order of first use
    assert all(len(o.mesh.faces) == 2 for o in scene.objects)                     # one quad each
    f = by["floor"].material
    assert f.ambient[:3] == (0.1, 0.1, 0.1) and f.diffuse[:3] == (0.6, 0.6, 0.6)
    assert f.specular[:3] == (0.2, 0.2, 0.2) and f.shininess == 30.0 and f.emission[:3] == (0.0, 0.0, 0.0)
    # illum 1: colour and ambient, no highlight, even with Ks and Ns written
    g = by["green"].material
    assert g.diffuse[:3] == (0.1, 0.7, 0.1) and g.specular[:3] == (0.0, 0.0, 0.0) and g.shininess == 0.0
    # Ke is the emission
    assert by["lamp"].material.emission[:3] == (2.0, 1.5, 1.0)
    # illum 0: unlit, its colour Kd
    assert by["back"].lit is False and by["back"].color[:3] == (0.3, 0.3, 0.9)
    # statements left out take OpenGL's default material; illum left out is 2
    fr = by["front"].material
    assert fr.ambient[:3] == (0.2, 0.2, 0.2) and fr.specular[:3] == (0.0, 0.0, 0.0)
    rows = {r["element"].split("'")[1]: r for r in scene.origin.mapping if "'" in r["element"]}
    assert set(rows) == {"floor", "lamp", "red", "green", "back", "front"}
    assert all(r["exact"] for r in rows.values())
    assert rows["back"]["rule"].startswith("illum 0") and rows["green"]["rule"].startswith("illum 1")
    assert rows["floor"]["rule"].startswith("illum 2")


def test_the_emissive_wall_shows_its_ke_and_an_unlit_wall_its_kd(tmp_path):
    """No lights and no ambient: a lit surface shows its emission alone (GL's e_m), an unlit
    one its colour; seen from inside the box."""
    box = write_box(tmp_path)
    (tmp_path / "inside.toml").write_text(
        '[camera]\neye = [0.0, 0.0, 0.9]\ncenter = [0.0, 0.0, -1.0]\nfovy = 100.0\nnear = 0.01\nfar = 5.0\n'
        'width = 32\nheight = 32\n[light_model]\nambient = [0.0, 0.0, 0.0]\n'
        '[[objects]]\nshape = "mesh"\npath = "box.obj"\nmaterials = "file"\n')
    scene = lm.load_scene(str(tmp_path / "inside.toml"))
    img = lm.render(scene, "phong")
    assert scene.camera.eye == (0.0, 0.0, 0.9) and box.exists()
    centre = img[16, 16]                         # the back wall (illum 0): Kd
    np.testing.assert_allclose(centre, [0.3, 0.3, 0.9], atol=1e-6)
    top = img[1, 16]                             # the ceiling: Ke, clamped to [0, 1]
    np.testing.assert_allclose(top, [1.0, 1.0, 1.0], atol=1e-6)
    assert np.all(img[30, 16] == 0.0)            # the floor: lit by nothing


def test_ns_above_128_is_clamped_once_with_a_warning_or_kept_when_extended(tmp_path):
    (tmp_path / "m.mtl").write_text("newmtl shiny\nKd 1 1 1\nKs 1 1 1\nNs 500\nillum 2\n")
    (tmp_path / "m.obj").write_text("mtllib m.mtl\nv 0 0 0\nv 1 0 0\nv 0 1 0\nusemtl shiny\nf 1 2 3\n")
    with pytest.warns(UserWarning, match="Ns 500 clamped") as caught:
        scene = lm.load_scene(str(tmp_path / "m.obj"))
    assert len([w for w in caught if "Ns 500" in str(w.message)]) == 1
    assert scene.objects[0].material.shininess == 128.0
    assert any("Ns 500 is above OpenGL's largest shininess 128" in n for n in scene.origin.notes)
    (tmp_path / "s.toml").write_text('[options]\nextended = true\n[[objects]]\nshape = "mesh"\npath = "m.obj"\n'
                                     'materials = "file"\n')
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert lm.load_scene(str(tmp_path / "s.toml")).objects[0].material.shininess == 500.0


@pytest.mark.parametrize("statement, note", [
    ("d 0.5", "dissolve 0.5 is drawn opaque"), ("Tr 0.25", "dissolve 0.75 is drawn opaque"),
    ("illum 5", "illum 5 (reflection: Fresnel on, ray trace on) is drawn as illum 2"),
    ("map_Kd -s 1 1 1 wood.png", "map_Kd 'wood.png' is not drawn"), ("Ni 1.5", "Ni left out"),
    ("Tf 1 1 1", "Tf left out"), ("Pr 0.5", "Pr left out")])
def test_what_gl_cannot_draw_is_noted_and_not_exact(tmp_path, statement, note):
    (tmp_path / "m.mtl").write_text(f"newmtl x\nKd 0.5 0.5 0.5\n{statement}\n")
    (tmp_path / "m.obj").write_text("mtllib m.mtl\nv 0 0 0\nv 1 0 0\nv 0 1 0\nusemtl x\nf 1 2 3\n")
    scene = lm.load_scene(str(tmp_path / "m.obj"))
    assert any(note in n for n in scene.origin.notes), scene.origin.notes
    row = next(r for r in scene.origin.mapping if "'x'" in r["element"])
    assert row["exact"] is (statement.startswith(("Ni", "Tf", "Pr")))
    if statement == "illum 5":
        assert scene.objects[0].material.diffuse[:3] == (0.5, 0.5, 0.5)


def test_a_missing_mtl_falls_back_to_the_default_material_with_a_note(tmp_path):
    (tmp_path / "m.obj").write_text("mtllib gone.mtl\nv 0 0 0\nv 1 0 0\nv 0 1 0\nusemtl x\nf 1 2 3\n")
    scene = lm.load_scene(str(tmp_path / "m.obj"))
    assert any("gone.mtl (mtllib) is not there" in n for n in scene.origin.notes)
    assert scene.origin.chosen == ("camera", "lights", "material")
    assert scene.objects[0].material.specular[:3] == (0.5, 0.5, 0.5)          # shadecmp's default


# ---- Relative indices, normals, polygons -------------------------------------------------------

def test_relative_indices_give_the_faces_of_the_positive_form(tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    a.mkdir(), b.mkdir()
    rel, pos = lm.load_scene(str(write_box(a))), lm.load_scene(str(write_box(b, relative=False)))
    assert len(rel.objects) == len(pos.objects) == 6
    for x, y in zip(rel.objects, pos.objects):
        np.testing.assert_array_equal(x.mesh.faces, y.mesh.faces)
        np.testing.assert_array_equal(x.mesh.positions, y.mesh.positions)
    # and each wall's quad is its own four corners (the fan (v0, v1, v2), (v0, v2, v3))
    for (name, corners), o in zip(WALLS, rel.objects):
        np.testing.assert_array_equal(o.mesh.positions[o.mesh.faces], np.array(corners, float)[[[0, 1, 2], [0, 2, 3]]])


def test_relative_normal_indices_keep_their_own_indices(tmp_path):
    rel = ("v 0 0 0\nv 1 0 0\nv 0 1 0\nv 1 1 0\nvn 0 0 1\nvn 0.6 0 0.8\n"
           "f -4//-2 -3//-2 -2//-1\nv 2 2 0\nvn 0 0.6 0.8\nf -4//-2 -1//-1 -2//-2\n")
    pos = ("v 0 0 0\nv 1 0 0\nv 0 1 0\nv 1 1 0\nvn 0 0 1\nvn 0.6 0 0.8\n"
           "f 1//1 2//1 3//2\nv 2 2 0\nvn 0 0.6 0.8\nf 2//2 5//3 4//2\n")
    (tmp_path / "rel.obj").write_text(rel)
    (tmp_path / "pos.obj").write_text(pos)
    m1 = geometry.load_mesh(str(tmp_path / "rel.obj"))
    m2 = geometry.load_mesh(str(tmp_path / "pos.obj"))
    np.testing.assert_array_equal(m1.faces, m2.faces)
    np.testing.assert_array_equal(m1.positions, m2.positions)
    np.testing.assert_array_equal(m1.normals, m2.normals)
    # corners with the same position and different normals are different vertices
    expected = [[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 0, 0], [2, 2, 0], [1, 1, 0]]
    np.testing.assert_array_equal(m2.positions, expected)
    np.testing.assert_array_equal(m2.normals, [[0, 0, 1], [0, 0, 1], [0.6, 0, 0.8], [0.6, 0, 0.8], [0, 0.6, 0.8],
                                               [0.6, 0, 0.8]])
    np.testing.assert_array_equal(m2.faces, [[0, 1, 2], [3, 4, 5]])


def test_numbers_are_read_in_float64_correctly_rounded(tmp_path):
    (tmp_path / "m.obj").write_text("v 0.1 552.8 0.3\nv 1e-5 .5 -3.\nv 0 1 0\nf 1 2 3\n")
    m = geometry.load_mesh(str(tmp_path / "m.obj"))
    assert m.positions.tolist() == [[0.1, 552.8, 0.3], [1e-5, 0.5, -3.0], [0.0, 1.0, 0.0]]


# ---- Small meshes --------------------------------------------------------------------------------

@pytest.mark.parametrize("n", [1, 2, 3])
def test_a_mesh_of_one_to_three_triangles_renders_with_no_sweep(tmp_path, n):
    v = "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nv 0.5 1.5 0\n"
    faces = ["f 1 2 3", "f 1 3 4", "f 4 3 5"][:n]
    (tmp_path / "t.obj").write_text(v + "\n".join(faces) + "\n")
    scene = lm.load_scene(str(tmp_path / "t.obj"), width=16, height=16)
    assert len(scene.objects[0].mesh.faces) == n
    img = lm.render(scene, "gouraud")
    assert img.shape == (16, 16, 3) and img.max() > 0
    assert analysis.default_levels(scene) == []
    assert analysis.level_limit(scene, [], False) == {"triangles": n, "smallest": 4, "levels": 0, "asked": 9}


def test_a_small_mesh_cannot_be_simplified_below_its_own_count(tmp_path):
    (tmp_path / "t.obj").write_text("v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nf 1 2 3\nf 1 3 4\n")
    with pytest.raises(SceneError) as info:
        lm.load_scene(str(tmp_path / "t.obj"), triangles=1)
    assert info.value.field == "objects[0].triangles" and "at least 4 triangles, or drawn with all of its own 2" \
        in info.value.rule


def test_a_mesh_of_a_few_more_triangles_has_fewer_levels(tmp_path):
    P, F = geometry.cube(1.0).positions, geometry.cube(1.0).faces        # 12 triangles
    (tmp_path / "c.obj").write_text("".join(f"v {x} {y} {z}\n" for x, y, z in P)
                                    + "".join(f"f {a + 1} {b + 1} {c + 1}\n" for a, b, c in F))
    scene = lm.load_scene(str(tmp_path / "c.obj"))
    levels = analysis.default_levels(scene)
    assert levels[-1] == 12 and 1 < len(levels) < 9
    assert analysis.level_limit(scene, levels, False)["levels"] == len(levels)


# ---- No camera: shadecmp chooses, and says so ---------------------------------------------------

def test_a_file_without_camera_keeps_the_default_framing_and_records_the_choice(box):
    scene = lm.load_scene(str(box))
    assert scene.origin.format == "obj" and scene.origin.chosen == ("camera", "lights")
    assert scene.camera.center == (0.0, 0.0, 0.0) and scene.camera.fovy == 30.0
    assert scene.origin.mapping[0]["rule"] == "chosen by shadecmp"


def test_a_room_seen_from_outside_gets_one_sentence(box, tmp_path):
    scene = lm.load_scene(str(box))
    room = [n for n in scene.origin.notes if "faces face inwards" in n]
    assert len(room) == 1 and "looks at it from outside" in room[0]
    # a box whose faces face outwards (a cube) gets none
    P, F = geometry.cube(1.0).positions, geometry.cube(1.0).faces
    (tmp_path / "c.obj").write_text("".join(f"v {x} {y} {z}\n" for x, y, z in P)
                                    + "".join(f"f {a + 1} {b + 1} {c + 1}\n" for a, b, c in F))
    assert not [n for n in lm.load_scene(str(tmp_path / "c.obj")).origin.notes if "inwards" in n]


# ---- TOML scenes: materials = "file" ----------------------------------------------------------

def test_materials_file_in_a_toml_scene_and_the_objects_own_material(tmp_path):
    write_box(tmp_path)
    obj = tmp_path / "box.obj"
    obj.write_text(obj.read_text() + "usemtl nowhere\nv 0 0 0\nv 0.1 0 0\nv 0 0.1 0\nf -3 -2 -1\n")
    (tmp_path / "s.toml").write_text(
        '[camera]\neye = [0.0, 0.0, 0.5]\n[[lights]]\nposition = [0.0, 0.0, 0.0, 1.0]\n'
        '[[objects]]\nshape = "mesh"\npath = "box.obj"\nmaterials = "file"\n'
        'transform = [{ translate = [0.0, 0.0, -2.0] }]\n'
        '[objects.material]\ndiffuse = [0.0, 0.0, 1.0]\n')
    scene = lm.load_scene(str(tmp_path / "s.toml"))
    assert len(scene.objects) == 7 and scene.origin.format == "toml" and scene.origin.chosen == ()
    assert all(o.transform == scene.objects[0].transform for o in scene.objects)
    assert scene.objects[0].material.diffuse[:3] == (0.6, 0.6, 0.6)            # the file's
    assert scene.objects[6].material.diffuse[:3] == (0.0, 0.0, 1.0)            # no MTL material: the TOML's
    assert [d["usemtl"] for d in scene.document["objects"]] == ["floor", "lamp", "red", "green", "back", "front", ""]
    assert len([r for r in scene.origin.mapping if r["element"].startswith("objects[0]")]) == 7
    # the expanded document loads again to the same scene
    assert lm.load_scene(scene.document).to_dict()["objects"] == scene.to_dict()["objects"]


def test_without_materials_file_the_mtl_is_not_used(box, tmp_path):
    (tmp_path / "s.toml").write_text('[[objects]]\nshape = "mesh"\npath = "box.obj"\n')
    scene = lm.load_scene(str(tmp_path / "s.toml"))
    assert len(scene.objects) == 1 and len(scene.objects[0].mesh.faces) == 12
    assert scene.objects[0].material.diffuse[:3] == (0.8, 0.8, 0.8)


@pytest.mark.parametrize("extra, field, rule", [
    ('materials = "mtl"', "objects[0].materials", 'must be "file"'),
    ('materials = "file"\ntriangles = 4', "objects[0].triangles", 'cannot be given with materials = "file"'),
    ('usemtl = "gold"', "objects[0].usemtl", "has no faces of material 'gold'")])
def test_bad_material_fields_are_refused(box, tmp_path, extra, field, rule):
    (tmp_path / "s.toml").write_text(f'[[objects]]\nshape = "mesh"\npath = "box.obj"\n{extra}\n')
    with pytest.raises(SceneError) as info:
        lm.load_scene(str(tmp_path / "s.toml"))
    assert info.value.field == field and rule in info.value.rule, str(info.value)


# ---- Malformed files: one line naming the file, the line and the rule ------------------------

@pytest.mark.parametrize("obj, mtl, where, rule", [
    ("v 0 0 0\nv 1 x 0\nv 0 1 0\nf 1 2 3\n", None, "line 2", "a vertex needs 3 finite numbers"),
    ("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\nf 1 2 4\n", None, "line 5", "no 'v' line defines"),
    ("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 99999999999999\n", None, "line 4", "a face needs 3 or more corners"),
    ("v 0 0 0\nv 1 0 0\nv 0 1 0\nf -1 -2 -4\n", None, "line 4", "relative index before the first vertex"),
    ("mtllib m.mtl\nv 0 0 0\nv 1 0 0\nv 0 1 0\nusemtl a\nf 1 2 3\n", "newmtl a\nKd 1 0\n", "line 2",
     "'Kd' needs 1 or 3 finite numbers"),
    ("mtllib m.mtl\nv 0 0 0\nv 1 0 0\nv 0 1 0\nusemtl a\nf 1 2 3\n", "newmtl a\nillum 12\n", "line 2",
     "'illum' needs one integer in [0, 10]"),
])
def test_malformed_obj_and_mtl_name_the_file_line_and_rule(tmp_path, obj, mtl, where, rule):
    (tmp_path / "m.obj").write_text(obj)
    if mtl is not None:
        (tmp_path / "m.mtl").write_text(mtl)
    with pytest.raises(SceneError) as info:
        lm.load_scene(str(tmp_path / "m.obj"))
    e, name = info.value, ("m.mtl" if mtl is not None else "m.obj")
    assert name in str(e) and where in str(e) and rule in str(e), str(e)
    assert "\n" not in str(e)


def test_cli_refuses_a_malformed_mtl_with_exit_2_and_one_line(tmp_path):
    (tmp_path / "m.obj").write_text("mtllib m.mtl\nv 0 0 0\nv 1 0 0\nv 0 1 0\nusemtl a\nf 1 2 3\n")
    (tmp_path / "m.mtl").write_text("newmtl a\nNs lots\n")
    out = tmp_path / "out.png"
    r = subprocess.run([sys.executable, "-m", "compare.cli", "render", str(tmp_path / "m.obj"), "-o", str(out)],
                       capture_output=True, text=True)
    assert r.returncode == 2 and "Traceback" not in r.stderr and not out.exists()
    lines = [x for x in r.stderr.splitlines() if x.strip()]
    assert len(lines) == 1 and "m.mtl" in lines[0] and "line 2" in lines[0] and "'Ns' needs 1 finite number" in lines[0]


# ---- The report ----------------------------------------------------------------------------------

@pytest.mark.slow
def test_report_of_an_obj_mtl_scene_has_every_part_and_the_mapping_table(tmp_path):
    from cli_in_process import run_main

    from compare.cli import main

    write_box(tmp_path)
    (tmp_path / "box.toml").write_text(
        '[camera]\neye = [0.0, 0.2, 0.9]\ncenter = [0.0, 0.0, -1.0]\nfovy = 90.0\nnear = 0.01\nfar = 5.0\n'
        'width = 16\nheight = 16\n[light_model]\nambient = [0.0, 0.0, 0.0]\n'
        '[[lights]]\nposition = [0.0, 0.5, 0.0, 1.0]\nattenuation = [0.0, 0.0, 1.0]\n'
        '[[objects]]\nshape = "mesh"\npath = "box.obj"\nmaterials = "file"\n')
    r = run_main(main, ["report", tmp_path / "box.toml", "-o", tmp_path / "out", "--quick", "--max-spp", "16",
                        "--no-opengl"])
    assert r.returncode == 0, r.stderr
    folder = tmp_path / "out" / "box"
    results = json.loads((folder / "results.json").read_text())
    assert {m["mode"] for m in results["modes"]} == {"flat", "gouraud", "phong"}
    assert [x["tier"] for x in results["references"]] == ["exact", "physical"]
    assert results["totals"] and results["model_error"] is not None and results["sweep"]
    origin = results["scene"]["origin"]
    assert origin["format"] == "toml" and len(origin["mapping"]) == 6
    page = (folder / "index.html").read_text()
    assert "How the TOML file became OpenGL" in page and "illum 0 (colour on, ambient off)" in page


@pytest.mark.slow
def test_report_of_a_three_triangle_obj_says_it_has_no_sweep_and_who_chose_the_camera(tmp_path):
    from cli_in_process import run_main

    from compare.cli import main

    (tmp_path / "tri.obj").write_text("v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nv 0.5 1.5 0\nf 1 2 3\nf 1 3 4\nf 4 3 5\n")
    r = run_main(main, ["report", tmp_path / "tri.obj", "-o", tmp_path / "out", "--quick", "--max-spp", "16",
                        "--no-opengl", "--set", "width=16", "--set", "height=16"])
    assert r.returncode == 0, r.stderr
    results = json.loads((tmp_path / "out" / "tri" / "results.json").read_text())
    assert results["level_limit"] == {"triangles": 3, "smallest": 4, "levels": 0, "asked": 5}
    assert results["sweep"] == [] and [x["tier"] for x in results["references"]] == ["exact", "physical"]
    page = (tmp_path / "out" / "tri" / "index.html").read_text()
    assert "No level-of-detail sweep: the mesh has 3 triangles" in page
    assert "The camera, lights and material were chosen by shadecmp" in page
