"""glTF 2.0 scenes (localmodel.scene.gltf): the camera, KHR_lights_punctual, the PBR
materials, textures replaced by their mean, the three containers, the radiometry shared
with the physical tier, and malformed files.

The files are written by hand (tests/gltf_files.py); the expected values come from the
glTF specification's formulas written out here, not from the reader's code.
"""

from __future__ import annotations

import io
import json
import math
import subprocess
import sys

import gltf_files as gf
import numpy as np
import pytest

import localmodel as lm
from localmodel import SceneError


@pytest.fixture
def scene(tmp_path):
    return lm.load_scene(str(gf.write_gltf(tmp_path / "s.gltf")))


# ---- The camera --------------------------------------------------------------------------------

def test_the_first_perspective_camera_is_glulookat_and_gluperspective(scene):
    c = scene.camera
    s = math.sqrt(0.5)
    np.testing.assert_allclose(c.eye, gf.CAMERA_EYE, atol=1e-12)
    np.testing.assert_allclose(np.subtract(c.center, c.eye), [0.0, -s, -s], atol=1e-12)  # rotated −45° about x
    np.testing.assert_allclose(c.up, [0.0, s, -s], atol=1e-12)
    assert c.fovy == pytest.approx(40.0) and (c.width, c.height) == (768, 512)           # aspectRatio 1.5
    assert (c.near, c.far) == (0.1, 20.0)
    row = next(r for r in scene.origin.mapping if r["element"].startswith("camera 0"))
    assert row["exact"] and "aspectRatio (1.5)" in row["rule"]
    assert "camera" not in scene.origin.chosen


def test_the_image_size_is_a_parameter(tmp_path):
    scene = lm.load_scene(str(gf.write_gltf(tmp_path / "s.gltf")), width=30, height=20)
    assert (scene.camera.width, scene.camera.height) == (30, 20)


def test_an_infinite_zfar_covers_the_scene(tmp_path):
    doc, blob = gf.document()
    del doc["cameras"][0]["perspective"]["zfar"]
    scene = lm.load_scene(str(gf.write_gltf(tmp_path / "s.gltf", doc, blob)))
    # the floor's far corners (±1, 0, −1) seen along (0, −s, −s) from (0, 3, 3)
    s = math.sqrt(0.5)
    depth = max(np.dot(np.subtract(p, gf.CAMERA_EYE), [0, -s, -s]) for p in [(1, 0, -1), (-1, 0, -1), (0, 0.5, -0.25)])
    assert scene.camera.far == pytest.approx(depth * 1.01, rel=1e-9)
    assert any("zfar is infinite" in n for n in scene.origin.notes)


def test_a_file_without_camera_and_lights_gets_shadecmps_and_says_so(tmp_path):
    scene = lm.load_scene(str(gf.write_gltf(tmp_path / "s.gltf", camera=False, lights=False)))
    assert scene.origin.chosen == ("camera", "lights")
    assert scene.camera.fovy == 30.0 and len(scene.lights) == 2 and scene.light_model.ambient[:3] == (0.2, 0.2, 0.2)
    # the framing of a mesh given alone: the world bounding box's centre (0, 0.25, 0), seen from
    # 20° above +z at 1.1 r / sin 15°, r = |(1, −0.25, 1)| (a floor corner)
    D = 1.1 * math.sqrt(2.0625) / math.sin(math.radians(15))
    np.testing.assert_allclose(scene.camera.center, [0.0, 0.25, 0.0], atol=1e-12)
    np.testing.assert_allclose(scene.camera.eye, [0.0, 0.25 + D * math.sin(math.radians(20)),
                                                  D * math.cos(math.radians(20))], rtol=1e-12)
    assert [r["rule"] for r in scene.origin.mapping if r["element"].startswith(("camera", "lights"))] == \
        ["chosen by shadecmp"] * 2


# ---- Lights --------------------------------------------------------------------------------------

def test_a_point_light_is_color_times_intensity_over_pi_with_inverse_square(scene):
    li = scene.lights[0]
    expected = np.array([1.0, 0.9, 0.8]) * gf.POINT_INTENSITY / math.pi
    np.testing.assert_allclose(li.diffuse[:3], expected, rtol=1e-15)
    np.testing.assert_allclose(li.specular[:3], expected, rtol=1e-15)
    assert li.ambient[:3] == (0.0, 0.0, 0.0) and li.attenuation == (0.0, 0.0, 1.0)
    # the physical tier's emitter is the file's own intensity c·I (W/sr), not π times the GL colour
    assert dict(li.physical) == {"type": "point", "intensity": {"type": "rgb", "value": (5.0, 4.5, 4.0)}}
    view = scene.camera.view
    np.testing.assert_allclose(li.eye_position(view), view @ np.array([*gf.POINT_AT, 1.0]), atol=1e-12)
    assert scene.light_model.ambient[:3] == (0.0, 0.0, 0.0)        # the file has no ambient light


def _independent_fit(inner: float, outer: float):
    """The least-squares exponent by scipy's adaptive quadrature and a fine grid, written
    from KHR_lights_punctual's recommended falloff."""
    from scipy.integrate import quad

    def f(t):
        s = min(max((math.cos(t) - math.cos(outer)) / (math.cos(inner) - math.cos(outer)), 0.0), 1.0)
        return s * s

    def loss(e):
        num = quad(lambda t: (math.cos(t) ** e - f(t)) ** 2 * math.sin(t), 0, outer, points=[inner], limit=200)[0]
        return num / (1.0 - math.cos(outer))

    grid = np.arange(0.0, 40.0, 0.01)
    coarse = grid[np.argmin([loss(e) for e in grid[::50]]) * 50]
    fine = np.arange(max(coarse - 1.0, 0.0), coarse + 1.0, 0.001)
    e = fine[np.argmin([loss(x) for x in fine])]
    return e, math.sqrt(loss(e))


def test_the_spot_cone_becomes_a_fitted_exponent_with_its_residual(scene):
    li = scene.lights[1]
    assert li.spot_cutoff == pytest.approx(math.degrees(gf.SPOT_OUTER))
    e, rms = _independent_fit(gf.SPOT_INNER, gf.SPOT_OUTER)
    assert li.spot_exponent == pytest.approx(e, abs=2e-3)
    row = next(r for r in scene.origin.mapping if "'lamp'" in r["element"])
    assert row["residual"] == pytest.approx(rms, rel=1e-3) and not row["exact"]
    assert f"RMS residual {rms:.3g}" in row["rule"]
    view = scene.camera.view
    d = li.eye_spot_direction(view)
    np.testing.assert_allclose(d / np.linalg.norm(d), view[:3, :3] @ [0.0, -1.0, 0.0], atol=1e-12)  # straight down
    # the physical tier's own emitter: Mitsuba's spot, without placement (the GL light places it)
    assert dict(li.physical) == {"type": "spot", "intensity": {"type": "rgb", "value": (8.0, 8.0, 8.0)},
                                 "cutoff_angle": pytest.approx(math.degrees(gf.SPOT_OUTER)),
                                 "beam_width": pytest.approx(math.degrees(gf.SPOT_INNER))}


def test_range_is_noted_with_its_window_at_the_far_side(tmp_path):
    doc, blob = gf.document()
    doc["extensions"]["KHR_lights_punctual"]["lights"][0]["range"] = 3.0
    scene = lm.load_scene(str(gf.write_gltf(tmp_path / "s.gltf", doc, blob)))
    note = next(n for n in scene.origin.notes if "range 3" in n)
    # the scene's far side from the bulb (0, 1, 0): the distance to the world bounding box's
    # centre (0, 0.25, 0), plus the largest distance of a vertex from it, |(1, −0.25, 1)|
    far = 0.75 + math.sqrt(2.0625)
    window = (1 - (far / 3.0) ** 4) ** 2
    assert "left out" in note and f"window (1 − (d/range)⁴)² is {window:.3g} at the scene's far side (d = {far:.4g})" in note
    row = next(r for r in scene.origin.mapping if "'bulb'" in r["element"])
    assert row["exact"] is False                                   # the window is 0.52 there, not 1
    assert scene.lights[0].attenuation == (0.0, 0.0, 1.0)


def test_a_directional_light_is_w0_along_its_nodes_z(tmp_path):
    doc, blob = gf.document()
    doc["extensions"]["KHR_lights_punctual"]["lights"][0] = {"type": "directional", "intensity": 2.0}
    scene = lm.load_scene(str(gf.write_gltf(tmp_path / "s.gltf", doc, blob)))
    li = scene.lights[0]
    assert li.position == (0.0, 0.0, 1.0, 0.0)
    np.testing.assert_allclose(li.diffuse[:3], [2.0 / math.pi] * 3)
    assert dict(li.physical) == {"type": "directional", "irradiance": {"type": "rgb", "value": (2.0, 2.0, 2.0)}}


# ---- Materials -------------------------------------------------------------------------------------

def test_pbr_metallic_roughness_becomes_gl_state_by_the_documented_formulas(scene):
    clay, gold = scene.objects[0], scene.objects[1]
    np.testing.assert_allclose(clay.material.diffuse[:3], [0.8, 0.3, 0.2])       # (1 − 0)·b
    np.testing.assert_allclose(clay.material.specular[:3], [0.04] * 3)           # 0.04·(1 − 0)
    assert clay.material.shininess == pytest.approx(2 / 0.25 ** 2 - 2)           # α = 0.5² = 0.25: 30
    np.testing.assert_allclose(gold.material.diffuse[:3], [0.0] * 3)             # metallic 1
    np.testing.assert_allclose(gold.material.specular[:3], [1.0, 0.8, 0.3])
    assert gold.material.shininess == 128.0                                      # 2/0.09² − 2 = 244.9, clamped
    np.testing.assert_allclose(gold.material.emission[:3], [0.1, 0.0, 0.0])
    assert any("shininess 244.9" in n for n in scene.origin.notes)
    assert dict(clay.physical) == {"type": "principled", "base_color": {"type": "rgb", "value": (0.8, 0.3, 0.2)},
                                   "metallic": 0.0, "roughness": 0.5, "specular": 0.5}


def test_double_sided_materials_turn_on_two_sided_lighting_and_wrap_the_bsdf(tmp_path):
    doc, blob = gf.document()
    doc["materials"][0]["doubleSided"] = True
    scene = lm.load_scene(str(gf.write_gltf(tmp_path / "s.gltf", doc, blob)))
    assert scene.light_model.two_side is True
    assert scene.objects[0].physical["type"] == "twosided" and scene.objects[1].physical["type"] == "principled"
    assert any("two-sided lighting is on for every object" in n for n in scene.origin.notes)


def test_unlit_materials_are_drawn_with_their_base_colour(tmp_path):
    doc, blob = gf.document()
    doc["materials"][0]["extensions"] = {"KHR_materials_unlit": {}}
    scene = lm.load_scene(str(gf.write_gltf(tmp_path / "s.gltf", doc, blob)))
    assert scene.objects[0].lit is False and scene.objects[0].color[:3] == (0.8, 0.3, 0.2)


def _png(texels) -> bytes:
    from PIL import Image

    buf = io.BytesIO()
    Image.fromarray(np.array(texels, dtype=np.uint8)).save(buf, format="PNG")
    return buf.getvalue()


def test_a_base_colour_texture_is_replaced_by_its_linear_mean(tmp_path):
    texels = [[[255, 0, 0], [0, 255, 0]], [[0, 0, 255], [128, 128, 128]]]

    def linear(code):        # IEC 61966-2-1
        c = code / 255.0
        return c / 12.92 if c <= 0.04045 else ((c + 0.055) / 1.055) ** 2.4

    mean = np.array([(linear(255) + 2 * linear(0) + linear(128)) / 4] * 3)
    scene = lm.load_scene(str(gf.write_glb(tmp_path / "t.glb", texture=_png(texels))))
    np.testing.assert_allclose(scene.objects[0].material.diffuse[:3], np.array([0.8, 0.3, 0.2]) * mean, rtol=1e-12)
    assert any("base colour texture is replaced by its mean" in n for n in scene.origin.notes)


# ---- Containers, meshes ---------------------------------------------------------------------------

def test_embedded_external_and_glb_files_give_the_same_scene(tmp_path):
    assert json.loads(gf.write_gltf_external(tmp_path / "x y.gltf").read_text())["buffers"][0]["uri"] == "x%20y.bin"
    scenes = [lm.load_scene(str(w(tmp_path / name))) for w, name in
              ((gf.write_gltf, "a.gltf"), (gf.write_gltf_external, "b c.gltf"), (gf.write_glb, "c.glb"))]
    dicts = [s.to_dict() for s in scenes]
    for key in ("camera", "lights", "objects", "light_model"):
        assert dicts[0][key] == dicts[1][key] == dicts[2][key], key
    box = scenes[0].objects[1]
    assert len(box.mesh.faces) == 12 and box.transform[0]["matrix"][3] == 0.0 and box.transform[0]["matrix"][7] == 0.25


def test_strips_are_drawn_as_opengl_draws_them(tmp_path):
    doc, blob = gf.document()
    prim = doc["meshes"][0]["primitives"][0]
    del prim["indices"]
    prim["mode"] = 5                                      # POSITION's 4 vertices as a strip
    scene = lm.load_scene(str(gf.write_gltf(tmp_path / "s.gltf", doc, blob)))
    np.testing.assert_array_equal(scene.objects[0].mesh.faces, [[0, 1, 2], [2, 1, 3]])


def test_missing_normals_are_computed_by_the_objects_rule(tmp_path):
    doc, blob = gf.document()
    del doc["meshes"][0]["primitives"][0]["attributes"]["NORMAL"]
    scene = lm.load_scene(str(gf.write_gltf(tmp_path / "s.gltf", doc, blob)))
    np.testing.assert_allclose(scene.objects[0].mesh.normals, [[0.0, 1.0, 0.0]] * 4, atol=1e-15)


def test_a_fan_and_points_or_lines_left_out_with_a_note(tmp_path):
    doc, blob = gf.document()
    prims = doc["meshes"][0]["primitives"]
    del prims[0]["indices"]
    prims[0]["mode"] = 6                                  # a fan around vertex 0
    prims += [{"attributes": {"POSITION": 0}, "mode": 0}, {"attributes": {"POSITION": 0}, "mode": 1}]
    scene = lm.load_scene(str(gf.write_gltf(tmp_path / "s.gltf", doc, blob)))
    np.testing.assert_array_equal(scene.objects[0].mesh.faces, [[0, 1, 2], [0, 2, 3]])
    assert len(scene.objects) == 2
    assert "2 primitives of points or lines left out (only triangles are drawn)" in scene.origin.notes


def test_vertex_colours_morph_targets_skins_and_animations_are_noted(tmp_path):
    doc, blob = gf.document()
    prim = doc["meshes"][0]["primitives"][0]
    prim["attributes"]["COLOR_0"] = 1
    prim["targets"] = [{"POSITION": 1}]
    doc["skins"] = [{"joints": [0]}]
    doc["nodes"][1]["skin"] = 0
    doc["animations"] = [{"channels": [], "samplers": []}]
    notes = lm.load_scene(str(gf.write_gltf(tmp_path / "s.gltf", doc, blob))).origin.notes
    for sentence in ("vertex colours (COLOR_0, which multiply the base colour) left out: meshes[0].primitives[0]",
                     "morph targets (drawn at the base mesh) left out: meshes[0].primitives[0]",
                     "skins (drawn in the bind pose) left out: nodes[1]",
                     "1 animation left out: the nodes are drawn as the file places them"):
        assert sentence in notes, sentence


def _rotation(q) -> np.ndarray:
    """The 3×3 matrix of unit quaternion (x, y, z, w), by scipy (not the reader's formula)."""
    from scipy.spatial.transform import Rotation

    return Rotation.from_quat(q).as_matrix()


def test_node_world_matrices_are_the_parents_matrix_times_the_childs_trs(tmp_path):
    doc, blob = gf.document()
    c, s = math.cos(math.radians(30)), math.sin(math.radians(30))
    stand = np.array([[c, -s, 0.0, 0.2], [s, c, 0.0, -0.1], [0.0, 0.0, 1.5, 0.3], [0.0, 0.0, 0.0, 1.0]])
    half = 0.35                                                          # 0.7 rad about (1, 2, 2)/3
    q = [math.sin(half) / 3, 2 * math.sin(half) / 3, 2 * math.sin(half) / 3, math.cos(half)]
    doc["nodes"][1].update(rotation=q, scale=[2.0, 0.5, 1.0])            # translation (0, 0.25, 0) kept
    doc["nodes"].append({"name": "stand", "matrix": stand.T.reshape(-1).tolist(), "children": [1]})  # column-major
    # the camera on a rig turned 90° about +y and moved to x = 1
    doc["nodes"].append({"name": "rig", "rotation": [0.0, math.sqrt(0.5), 0.0, math.sqrt(0.5)],
                         "translation": [1.0, 0.0, 0.0], "children": [2]})
    doc["scenes"][0]["nodes"] = [0, 5, 6, 3, 4]
    scene = lm.load_scene(str(gf.write_gltf(tmp_path / "s.gltf", doc, blob)))
    trs = np.eye(4)
    trs[:3, :3] = _rotation(q) @ np.diag([2.0, 0.5, 1.0])
    trs[:3, 3] = [0.0, 0.25, 0.0]
    box = scene.objects[1]
    np.testing.assert_allclose(np.reshape(box.transform[0]["matrix"], (4, 4)), stand @ trs, atol=1e-12)
    np.testing.assert_allclose(lm.transforms.compose(box.transform), stand @ trs, atol=1e-12)
    # the rig maps x to −z and z to x: the eye (0, 3, 3) goes to (3, 3, 0) + (1, 0, 0)
    h = math.sqrt(0.5)
    cam = scene.camera
    np.testing.assert_allclose(cam.eye, [4.0, 3.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(np.subtract(cam.center, cam.eye), [-h, -h, 0.0], atol=1e-12)
    np.testing.assert_allclose(cam.up, [-h, h, 0.0], atol=1e-12)


def test_a_mirroring_node_reverses_the_winding_and_keeps_the_front_faces(tmp_path):
    def floor(mirror: bool):
        doc, blob = gf.document()
        doc["scenes"][0]["nodes"] = [0, 2, 3]                         # the floor, the camera, the point light
        del doc["meshes"][0]["primitives"][0]["attributes"]["NORMAL"]
        doc["materials"][0]["doubleSided"] = True                      # GL's facing picks the side lit
        if mirror:
            doc["nodes"][0]["scale"] = [-1.0, 1.0, 1.0]
        return lm.load_scene(str(gf.write_gltf(tmp_path / f"{mirror}.gltf", doc, blob)), width=24, height=16)

    plain, mirrored = floor(False), floor(True)
    np.testing.assert_array_equal(mirrored.objects[0].mesh.faces, gf.QUAD_I.reshape(-1, 3)[:, [0, 2, 1]])
    np.testing.assert_allclose(mirrored.objects[0].mesh.normals, [[0.0, 1.0, 0.0]] * 4, atol=1e-15)
    assert any(n.startswith("nodes[0]: a mirroring world matrix") for n in mirrored.origin.notes)
    a, b = lm.render(plain, "phong"), lm.render(mirrored, "phong")
    assert a.max() > 0.1                                               # the floor is lit from above in both
    np.testing.assert_allclose(b, a, rtol=1e-5, atol=1e-6)             # x ↦ −x maps the lit floor onto itself


def test_interleaved_attributes_are_read_with_their_byte_stride(tmp_path):
    doc, blob = gf.document()
    normals = np.array([[0, 1, 0], [0.6, 0.8, 0], [0, 0.8, 0.6], [-0.6, 0.8, 0]], np.float32)
    rows = b"".join(p.tobytes() + n.tobytes() + b"\xff" * 4 for p, n in zip(gf.QUAD_P, normals))   # 28-byte rows
    blob, v = gf.append_view(doc, blob, rows, stride=28)
    doc["accessors"] += [{"bufferView": v, "byteOffset": 0, "componentType": 5126, "count": 4, "type": "VEC3",
                          "min": [-1, 0, -1], "max": [1, 0, 1]},
                         {"bufferView": v, "byteOffset": 12, "componentType": 5126, "count": 4, "type": "VEC3"}]
    n = len(doc["accessors"])
    doc["meshes"][0]["primitives"][0]["attributes"] = {"POSITION": n - 2, "NORMAL": n - 1}
    mesh = lm.load_scene(str(gf.write_gltf(tmp_path / "s.gltf", doc, blob))).objects[0].mesh
    np.testing.assert_array_equal(mesh.positions, gf.QUAD_P)
    np.testing.assert_array_equal(mesh.normals, normals.astype(np.float64))


def test_quantized_normalized_attributes_map_to_minus_one_one(tmp_path):
    """KHR_mesh_quantization: int16 positions and int8 normals, normalized, each element
    padded to 4 bytes (byteStride 8 and 4); uint8 indices. glTF 2.0 §3.11: a signed
    normalized c is max(c / (2^(b−1) − 1), −1)."""
    doc, blob = gf.document()
    P = np.array([[-32768, 0, -32767], [-32767, 0, 32767], [32767, 0, 32767], [32767, 16384, -32768]], "<i2")
    N = np.array([[0, 127, 0], [-90, 90, 0], [0, 127, -128], [90, 90, 0]], "<i1")
    blob, pv = gf.append_view(doc, blob, b"".join(r.tobytes() + b"\0\0" for r in P), stride=8)
    blob, nv = gf.append_view(doc, blob, b"".join(r.tobytes() + b"\0" for r in N), stride=4)
    blob, iv = gf.append_view(doc, blob, np.array([0, 1, 2, 0, 2, 3], np.uint8).tobytes())
    doc["accessors"] += [{"bufferView": pv, "componentType": 5122, "normalized": True, "count": 4, "type": "VEC3",
                          "min": [-32768, 0, -32768], "max": [32767, 16384, 32767]},
                         {"bufferView": nv, "componentType": 5120, "normalized": True, "count": 4, "type": "VEC3"},
                         {"bufferView": iv, "componentType": 5121, "count": 6, "type": "SCALAR"}]
    n = len(doc["accessors"])
    doc["meshes"][0]["primitives"][0].update(attributes={"POSITION": n - 3, "NORMAL": n - 2}, indices=n - 1)
    doc["extensionsUsed"].append("KHR_mesh_quantization")
    doc["extensionsRequired"] = ["KHR_mesh_quantization"]
    mesh = lm.load_scene(str(gf.write_gltf(tmp_path / "s.gltf", doc, blob))).objects[0].mesh
    np.testing.assert_allclose(mesh.positions, [[-1, 0, -1], [-1, 0, 1], [1, 0, 1], [1, 16384 / 32767, -1]],
                               rtol=1e-7)                              # positions are float32
    np.testing.assert_allclose(mesh.normals, [[0, 1, 0], [-90 / 127, 90 / 127, 0], [0, 1, -1], [90 / 127, 90 / 127, 0]],
                               rtol=1e-7)
    np.testing.assert_array_equal(mesh.faces, [[0, 1, 2], [0, 2, 3]])


def test_sparse_accessors_substitute_their_values(tmp_path):
    doc, blob = gf.document()
    # POSITION: vertex 2 of the floor lifted to y = 0.5 (uint16 indices)
    blob, iv = gf.append_view(doc, blob, np.array([2], "<u2").tobytes())
    blob, vv = gf.append_view(doc, blob, np.array([[1.0, 0.5, 1.0]], "<f4").tobytes())
    doc["accessors"][0]["sparse"] = {"count": 1, "indices": {"bufferView": iv, "componentType": 5123},
                                     "values": {"bufferView": vv}}
    # NORMAL: no bufferView (zeros), vertices 3 and 1 given (uint8 indices, byteOffset 1)
    blob, iv = gf.append_view(doc, blob, np.array([255, 3, 1], np.uint8).tobytes())
    blob, vv = gf.append_view(doc, blob, np.array([[0, 0, 1], [1, 0, 0]], "<f4").tobytes())
    doc["accessors"][1] = {"componentType": 5126, "count": 4, "type": "VEC3",
                           "sparse": {"count": 2, "indices": {"bufferView": iv, "byteOffset": 1, "componentType": 5121},
                                      "values": {"bufferView": vv}}}
    mesh = lm.load_scene(str(gf.write_gltf(tmp_path / "s.gltf", doc, blob))).objects[0].mesh
    np.testing.assert_array_equal(mesh.positions, [[-1, 0, -1], [-1, 0, 1], [1, 0.5, 1], [1, 0, -1]])
    np.testing.assert_array_equal(mesh.normals, [[0, 0, 0], [1, 0, 0], [0, 0, 0], [0, 0, 1]])


def test_a_primitive_without_material_gets_gltfs_default_material(tmp_path):
    doc, blob = gf.document()
    del doc["meshes"][0]["primitives"][0]["material"]
    scene = lm.load_scene(str(gf.write_gltf(tmp_path / "s.gltf", doc, blob)))
    m = scene.objects[0].material                  # baseColor 1, metallic 1, roughness 1 (glTF 2.0 §3.9.2)
    assert m.diffuse[:3] == (0.0, 0.0, 0.0) and m.specular[:3] == (1.0, 1.0, 1.0) and m.shininess == 0.0
    assert "material" not in scene.origin.chosen
    assert any(r["element"].startswith("glTF's default material") for r in scene.origin.mapping)


def test_a_room_seen_from_outside_gets_one_sentence_and_a_floor_with_a_box_none(tmp_path):
    scene = lm.load_scene(str(gf.write_gltf(tmp_path / "s.gltf", camera=False, lights=False)))
    assert not [n for n in scene.origin.notes if "inwards" in n]
    doc, blob = gf.document(camera=False, lights=False)
    doc["scenes"][0]["nodes"] = [1]                                   # the box alone, its faces turned inwards
    I = gf.box()[2].reshape(-1, 3)[:, ::-1].astype(np.uint16).tobytes()
    blob, v = gf.append_view(doc, blob, I)
    doc["accessors"][5]["bufferView"] = v
    room = [n for n in lm.load_scene(str(gf.write_gltf(tmp_path / "r.gltf", doc, blob))).origin.notes if "inwards" in n]
    assert len(room) == 1 and room[0].startswith("r.gltf's faces face inwards") and "camera node inside it" in room[0]


# ---- Radiometry: the local model and the physical tier agree on a Lambertian surface ------------

def _diffuse_floor(tmp_path):
    doc, blob = gf.document()
    doc["scenes"][0]["nodes"] = [0, 2, 3]                               # the floor, the camera, the point light
    scene = lm.load_scene(str(gf.write_gltf(tmp_path / "s.gltf", doc, blob)), width=24, height=16)
    d = scene.document
    d["objects"][0]["material"]["specular"] = [0.0, 0.0, 0.0]          # Lambertian: ρ = Kd
    d["objects"][0].pop("physical")                                     # the physical tier maps the GL material
    d["options"] = {"clamp": False}
    return scene.edited(d)


def test_a_lambertian_floor_under_the_point_light_has_rho_i_cos_over_pi_d2(tmp_path):
    scene = _diffuse_floor(tmp_path)
    img = lm.render(scene, "phong")
    c = scene.camera
    # the ray of pixel (i, j) through its centre, from the camera's own frame
    f = np.subtract(c.center, c.eye)
    f /= np.linalg.norm(f)
    r = np.cross(f, c.up)
    r /= np.linalg.norm(r)
    u = np.cross(r, f)
    t = math.tan(math.radians(c.fovy) / 2)
    hits = 0
    for i in range(c.height):
        for j in range(c.width):
            x = (2 * (j + 0.5) / c.width - 1) * t * c.width / c.height
            y = (1 - 2 * (i + 0.5) / c.height) * t
            ray = f + x * r + y * u
            if ray[1] >= 0:
                continue
            p = np.array(c.eye) - ray * c.eye[1] / ray[1]
            if abs(p[0]) > 0.98 or abs(p[2]) > 0.98:
                continue
            L = np.array(gf.POINT_AT) - p
            d2 = L @ L
            expected = np.array([0.8, 0.3, 0.2]) * np.array([1.0, 0.9, 0.8]) * gf.POINT_INTENSITY / math.pi \
                * (L[1] / math.sqrt(d2)) / d2
            np.testing.assert_allclose(img[i, j], expected, rtol=2e-5)
            hits += 1
    assert hits > 50


def test_the_physical_tier_gives_the_same_radiance_on_the_lambertian_floor(tmp_path):
    """Exact and physical agree within noise on the floor lit by the point light. Where the
    physical tier maps the GL light (this branch's reference.physical), this checks that
    mapping; where it takes Light.physical (the file's own emitter of intensity c·I), it
    checks that the reader's GL light c·I/π is the same radiometry as that emitter."""
    from reference import render as render_reference

    scene = _diffuse_floor(tmp_path)
    exact = render_reference(scene, "exact", progress=False)
    phys = render_reference(scene, "physical", spp=16, progress=False)
    lit = (exact.coverage == 1.0) & (phys.coverage == 1.0)
    assert lit.sum() > 50
    sigma = np.sqrt(phys.variance[lit])
    gap = np.abs(phys.image[lit] - exact.image[lit])
    assert np.all(gap <= 4 * sigma + 1e-4 * exact.image[lit]), float(gap.max())


# ---- Malformed files ------------------------------------------------------------------------------

def _fails(tmp_path, change, where: str, rule: str, name="s.gltf"):
    doc, blob = gf.document()
    change(doc)
    p = gf.write_gltf(tmp_path / name, doc, blob)
    with pytest.raises(SceneError) as info:
        lm.load_scene(str(p))
    e = info.value
    assert e.source == str(p) and e.field == where and rule in e.rule, str(e)
    assert "\n" not in str(e)


@pytest.mark.parametrize("change, where, rule", [
    (lambda d: d["nodes"][0].update(mesh=7), "nodes[0].mesh", "must be an index into meshes"),
    (lambda d: d["accessors"][0].update(count=5), "accessors[0]", "reads 60 bytes of bufferView 0, which has 48"),
    (lambda d: d["accessors"][2].update(type="VEC2", count=3), "meshes[0].primitives[0].indices",
     "SCALAR accessor of unsigned integers"),
    (lambda d: d.update(extensionsRequired=["KHR_draco_mesh_compression"]), "extensionsRequired[0]",
     "KHR_draco_mesh_compression is not supported"),
    (lambda d: d["extensions"]["KHR_lights_punctual"]["lights"][1]["spot"].update(innerConeAngle=0.9),
     "extensions.KHR_lights_punctual.lights[1].spot", "innerConeAngle < outerConeAngle"),
    (lambda d: d["cameras"][0]["perspective"].update(yfov=4.0), "cameras[0].perspective.yfov", "(0, π)"),
    (lambda d: d["nodes"][0].update(children=[0]), "nodes[0]", "is reached twice"),
    (lambda d: d["meshes"][0]["primitives"][0].update(mode=9), "meshes[0].primitives[0].mode",
     "must be an integer in 0..6 (got 9)"),
    (lambda d: d["accessors"][0].update(sparse={"count": 1, "indices": {"bufferView": 2, "componentType": 5122},
                                               "values": {"bufferView": 0}}),
     "accessors[0].sparse.indices.componentType", "must be 5121, 5123 or 5125"),
])
def test_malformed_gltf_names_the_json_path_and_the_rule(tmp_path, change, where, rule):
    _fails(tmp_path, change, where, rule)


def test_malformed_json_names_its_line(tmp_path):
    p = tmp_path / "s.gltf"
    p.write_text('{\n "asset": {"version": "2.0"},\n "nodes": [\n')
    with pytest.raises(SceneError) as info:
        lm.load_scene(str(p))
    assert info.value.field.startswith("line ") and "malformed glTF JSON" in info.value.rule


def test_bad_base64_and_truncated_glb_are_refused(tmp_path):
    doc, blob = gf.document()
    p = gf.write_gltf(tmp_path / "s.gltf", doc, blob)
    text = json.loads(p.read_text())
    text["buffers"][0]["uri"] = "data:application/octet-stream;base64,@@@@"
    p.write_text(json.dumps(text))
    with pytest.raises(SceneError) as info:
        lm.load_scene(str(p))
    assert info.value.field == "buffers[0].uri" and "base64" in info.value.rule
    g = gf.write_glb(tmp_path / "t.glb")
    g.write_bytes(g.read_bytes()[:200])
    with pytest.raises(SceneError):
        lm.load_scene(str(g))


def test_cli_refuses_a_malformed_gltf_with_exit_2_and_one_line(tmp_path):
    doc, blob = gf.document()
    doc["nodes"][1]["mesh"] = 9
    p = gf.write_gltf(tmp_path / "s.gltf", doc, blob)
    out = tmp_path / "x.png"
    r = subprocess.run([sys.executable, "-m", "compare.cli", "render", str(p), "-o", str(out)],
                       capture_output=True, text=True)
    assert r.returncode == 2 and "Traceback" not in r.stderr and not out.exists()
    lines = [x for x in r.stderr.splitlines() if x.strip()]
    assert len(lines) == 1 and lines[0].endswith(f"{p}: nodes[1].mesh: must be an index into meshes (0 to 1; got 9)")


# ---- The report -------------------------------------------------------------------------------------

@pytest.mark.slow
def test_report_of_a_gltf_scene_has_every_part_and_the_mapping_table(tmp_path):
    from cli_in_process import run_main

    from compare.cli import main

    p = gf.write_glb(tmp_path / "lamp.glb")
    r = run_main(main, ["report", p, "-o", tmp_path / "out", "--quick", "--max-spp", "16", "--no-opengl",
                        "--set", "width=18", "--set", "height=12"])
    assert r.returncode == 0, r.stderr
    folder = tmp_path / "out" / "lamp"
    results = json.loads((folder / "results.json").read_text())
    assert {m["mode"] for m in results["modes"]} == {"flat", "gouraud", "phong"}
    assert [x["tier"] for x in results["references"]] == ["exact", "physical"]
    assert results["totals"] and results["model_error"] is not None and results["sweep"]
    origin = results["scene"]["origin"]
    assert origin["format"] == "gltf" and origin["chosen"] == []
    assert any("RMS residual" in row["rule"] for row in origin["mapping"])
    page = (folder / "index.html").read_text()
    assert "How the glTF file became OpenGL" in page and "principled" in page
