"""The scene description (docs/design.md §2), one test per rule.

Every bad-input test checks that :func:`localmodel.load_scene` raises
:class:`localmodel.SceneError` whose message names the source (the file path, ``"<dict>"``
or ``"builtin:NAME"``), the field (a dotted path such as ``lights[0].spot_cutoff``) and the
rule (a stable key phrase), and that ``.source`` / ``.field`` say the same.
"""

from __future__ import annotations

import copy
import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import plyfile
import pytest

import localmodel
from localmodel import SceneError, load_scene

# A sphere with the fewest facets GLUT allows: nothing here needs a fine mesh.
SPHERE = {"shape": "sphere", "slices": 3, "stacks": 2}
TRIANGLE = [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]
BUILTINS = ["seed-coefficients", "seed-example-1", "seed-example-2", "seed-light-frames"]


def scene(**top) -> dict:
    """A minimal valid scene dict (one small sphere) with ``top`` keys added or replaced."""
    doc = {"objects": [dict(SPHERE)]}
    doc.update(top)
    return doc


def with_object(**keys) -> dict:
    return scene(objects=[{**SPHERE, **keys}])


def with_light(**keys) -> dict:
    return scene(lights=[keys])


def mesh_object(**keys) -> dict:
    return scene(objects=[{"shape": "mesh", **keys}])


def expect_error(source, field: str, rule: str, *also: str, **parameters) -> SceneError:
    """Load ``source`` and check the SceneError names source, field and rule (and ``also``)."""
    with pytest.raises(SceneError) as info:
        load_scene(source, **parameters)
    err = info.value
    if isinstance(source, dict):
        name = "<dict>"
    elif isinstance(source, str) and source in BUILTINS:
        name = f"builtin:{source}"
    else:
        name = str(source)
    assert err.source == name
    assert err.field == field
    msg = str(err)
    assert msg.startswith(f"{name}: {field}: " if field else f"{name}: "), msg
    assert rule in msg, msg
    assert rule in err.rule, err.rule
    for text in also:
        assert text in msg, msg
    return err


def write(tmp_path: Path, name: str, text: str) -> Path:
    p = tmp_path / name
    p.write_text(text, encoding="utf-8")
    return p


def write_ply(path: Path, positions, faces, normals=None, text: bool = False) -> Path:
    """A PLY file with float vertices (optionally normals) and int face lists, via plyfile."""
    names = ["x", "y", "z"] + (["nx", "ny", "nz"] if normals is not None else [])
    v = np.empty(len(positions), dtype=[(n, "f4") for n in names])
    cols = np.asarray(positions, dtype=np.float32)
    if normals is not None:
        cols = np.concatenate([cols, np.asarray(normals, dtype=np.float32)], axis=1)
    for k, n in enumerate(names):
        v[n] = cols[:, k]
    f = np.empty(len(faces), dtype=[("vertex_indices", "O")])
    f["vertex_indices"] = [np.asarray(face, dtype=np.int32) for face in faces]
    face_el = plyfile.PlyElement.describe(f, "face", len_types={"vertex_indices": "u1"},
                                          val_types={"vertex_indices": "i4"})
    plyfile.PlyData([plyfile.PlyElement.describe(v, "vertex"), face_el], text=text).write(str(path))
    return path


def mesh_scene_file(tmp_path: Path, mesh_name: str) -> Path:
    """A TOML scene with one mesh object whose path is relative to the scene file."""
    return write(tmp_path, "scene.toml", f'[[objects]]\nshape = "mesh"\npath = "{mesh_name}"\n')


# ---- Sources -----------------------------------------------------------------------------

def test_malformed_toml_names_the_file(tmp_path):
    p = write(tmp_path, "broken.toml", "[[objects]\nshape = 'sphere'\n")
    expect_error(p, "", "malformed TOML", "line 1")


def test_non_utf8_file_is_refused(tmp_path):
    p = tmp_path / "latin1.toml"
    p.write_bytes('name = "café"\n[[objects]]\n'.encode("latin-1"))
    expect_error(p, "", "must be UTF-8")


def test_missing_file_lists_the_builtin_scenes(tmp_path):
    p = tmp_path / "nowhere.toml"
    err = expect_error(p, "", "no such scene file or built-in scene")
    for name in BUILTINS:
        assert name in str(err)


def test_unknown_builtin_name_suggests_the_closest():
    expect_error("seed-exampel-2", "", "no such scene file or built-in scene",
                 "did you mean 'seed-example-2'?", "seed-coefficients")


def test_builtin_scenes_include_the_four_of_the_seed():
    names = localmodel.builtin_scenes()
    assert set(BUILTINS) <= set(names) and names == sorted(names)


@pytest.mark.parametrize("name", localmodel.builtin_scenes())
def test_every_builtin_scene_loads(name):
    s = load_scene(name)
    assert isinstance(s, localmodel.Scene)
    assert s.name == name
    assert s.source == f"builtin:{name}"
    assert s.objects
    assert len(s.lights) <= s.options.max_lights


def test_builtin_scene_errors_name_the_builtin():
    err = expect_error("seed-example-2", "parameters.spin", "is not a parameter of this scene", spin=1.0)
    assert err.source == "builtin:seed-example-2"


def test_a_toml_file_and_the_same_dict_give_the_same_scene(tmp_path):
    p = write(tmp_path, "same.toml", """
name = "same"
[camera]
fovy = 30.0
[[lights]]
position = [1.0, 2.0, 3.0]
spot_cutoff = 45.0
[[objects]]
shape = "torus"
inner = 0.2
[objects.material]
shininess = 12.0
""")
    d = {"name": "same", "camera": {"fovy": 30.0},
         "lights": [{"position": [1.0, 2.0, 3.0], "spot_cutoff": 45.0}],
         "objects": [{"shape": "torus", "inner": 0.2, "material": {"shininess": 12.0}}]}
    a, b = load_scene(p), load_scene(d)
    assert a.source == str(p) and b.source == "<dict>"
    da, db = a.to_dict(), b.to_dict()
    da.pop("source"), db.pop("source")
    assert da == db


def test_name_defaults_to_the_file_stem(tmp_path):
    p = write(tmp_path, "my-scene.toml", "[[objects]]\n")
    assert load_scene(p).name == "my-scene"


def test_name_must_be_a_non_empty_string():
    expect_error(scene(name=""), "name", "must be a non-empty string")
    expect_error(scene(name=3), "name", "must be a non-empty string")


# ---- Unknown keys ------------------------------------------------------------------------

@pytest.mark.parametrize("doc, field, closest", [
    (scene(ligths=[]), "ligths", "lights"),
    (scene(camera={"fov": 30.0}), "camera.fov", "fovy"),
    (scene(light_model={"two_sided": True}), "light_model.two_sided", "two_side"),
    (scene(options={"extnded": True}), "options.extnded", "extended"),
    (scene(lights=[{}, {"postion": [0.0, 0.0, 1.0]}]), "lights[1].postion", "position"),
    (scene(objects=[dict(SPHERE), {**SPHERE, "raduis": 2.0}]), "objects[1].raduis", "radius"),
    (with_object(materail={}), "objects[0].materail", "material"),
    (scene(objects=[dict(SPHERE), {**SPHERE, "material": {"shinyness": 5.0}}]),
     "objects[1].material.shinyness", "shininess"),
    (with_object(back={"difuse": [1.0, 0.0, 0.0]}), "objects[0].back.difuse", "diffuse"),
], ids=["top", "camera", "light_model", "options", "lights[i]", "objects[i]", "object-key",
        "material", "back"])
def test_unknown_key_names_the_closest_valid_key(doc, field, closest):
    expect_error(doc, field, "unknown key", f"did you mean '{closest}'?")


@pytest.mark.parametrize("doc, field, closest", [
    (with_light(transform=[{"translate": [0.0, 0.0, -5.0]}, {"rotat": [10.0, 1.0, 0.0, 0.0]}]),
     "lights[0].transform[1].rotat", "rotate"),
    (with_object(transform=[{"translat": [0.0, 0.0, -5.0]}]), "objects[0].transform[0].translat",
     "translate"),
])
def test_unknown_transform_op_names_the_closest_valid_op(doc, field, closest):
    expect_error(doc, field, "unknown transform", f"did you mean '{closest}'?")


def test_unknown_key_without_a_close_match_lists_the_allowed_keys():
    expect_error(scene(camera={"zzzzzz": 1.0}), "camera.zzzzzz", "unknown key", "allowed:", "fovy")


def test_unknown_key_in_a_file_names_the_file(tmp_path):
    p = write(tmp_path, "typo.toml", "[[objects]]\n[objects.material]\ndifuse = [1.0, 0.0, 0.0]\n")
    expect_error(p, "objects[0].material.difuse", "unknown key", "did you mean 'diffuse'?")


def test_shape_parameters_belong_to_their_shape():
    # "size" is the cube's; a sphere has radius, slices, stacks.
    expect_error(with_object(size=1.0), "objects[0].size", "unknown key")
    expect_error(scene(objects=[{"shape": "cube", "radius": 1.0}]), "objects[0].radius", "unknown key")


def test_unknown_shape_names_the_closest_shape():
    expect_error(scene(objects=[{"shape": "sphre"}]), "objects[0].shape", "must be one of",
                 "did you mean 'sphere'?")


def test_shape_must_be_a_string():
    expect_error(scene(objects=[{"shape": ["sphere"]}]), "objects[0].shape", "must be one of")


def test_transform_op_must_have_exactly_one_kind():
    expect_error(with_object(transform=[{"translate": [0.0, 0.0, 1.0], "scale": [1.0, 1.0, 1.0]}]),
                 "objects[0].transform[0]", "must be one of { translate")
    expect_error(with_object(transform=[[0.0, 0.0, 1.0]]), "objects[0].transform[0]",
                 "must be one of { translate")


def test_transform_op_key_must_be_a_known_name_even_if_not_a_string():
    expect_error(with_object(transform=[{1: [0.0, 0.0, 1.0]}]), "objects[0].transform[0].1",
                 "unknown transform")


# ---- Types -------------------------------------------------------------------------------

@pytest.mark.parametrize("doc, field", [
    (scene(camera={"fovy": "wide"}), "camera.fovy"),
    (with_light(spot_cutoff="30"), "lights[0].spot_cutoff"),
    (with_object(material={"shininess": "shiny"}), "objects[0].material.shininess"),
    (with_light(diffuse=[1.0, "half", 1.0]), "lights[0].diffuse[1]"),
], ids=["fovy", "spot_cutoff", "shininess", "vector-element"])
def test_string_where_a_number_is_expected_is_refused(doc, field):
    expect_error(doc, field, "must be a number", "string")


@pytest.mark.parametrize("doc, field", [
    (scene(camera={"width": True}), "camera.width"),
    (with_object(radius=True), "objects[0].radius"),
    (with_object(material={"shininess": False}), "objects[0].material.shininess"),
    (with_light(attenuation=[True, 0.0, 0.0]), "lights[0].attenuation[0]"),
], ids=["width", "radius", "shininess", "vector-element"])
def test_boolean_where_a_number_is_expected_is_refused(doc, field):
    expect_error(doc, field, "must be a number", "boolean")


@pytest.mark.parametrize("doc, field", [
    (scene(light_model={"local_viewer": 1}), "light_model.local_viewer"),
    (scene(options={"extended": 1}), "options.extended"),
    (with_object(lit=0), "objects[0].lit"),
    (scene(options={"clamp": "yes"}), "options.clamp"),
], ids=["local_viewer", "extended", "lit", "string"])
def test_number_where_a_boolean_is_expected_is_refused(doc, field):
    expect_error(doc, field, "must be true or false")


@pytest.mark.parametrize("doc, field, sizes", [
    (scene(camera={"eye": [0.0, 0.0]}), "camera.eye", "3"),
    (with_light(diffuse=[1.0, 1.0]), "lights[0].diffuse", "3 or 4"),
    (with_light(position=[0.0, 0.0, 1.0, 1.0, 1.0]), "lights[0].position", "3 or 4"),
    (with_light(attenuation=[1.0, 0.0]), "lights[0].attenuation", "3"),
    (with_light(spot_direction=[0.0, 0.0, -1.0, 0.0]), "lights[0].spot_direction", "3"),
    (with_object(transform=[{"rotate": [30.0, 1.0, 0.0]}]), "objects[0].transform[0].rotate", "4"),
    (with_object(color=5.0), "objects[0].color", "3 or 4"),
], ids=["eye", "diffuse", "position", "attenuation", "spot_direction", "rotate", "scalar"])
def test_list_of_the_wrong_length_is_refused(doc, field, sizes):
    expect_error(doc, field, f"must be a list of {sizes} numbers")


@pytest.mark.parametrize("doc, field, rule", [
    (scene(lights={"position": [0.0, 0.0, 1.0]}), "lights", "must be an array of tables"),
    ({"objects": {"shape": "sphere"}}, "objects", "must be an array of tables"),
    (with_light(transform={"translate": [0.0, 0.0, 1.0]}), "lights[0].transform", "must be a list"),
    (scene(camera={"eye": {"x": 0.0, "y": 0.0, "z": 0.0}}), "camera.eye", "must be a list of 3 numbers"),
], ids=["lights", "objects", "transform", "vector"])
def test_table_where_a_list_is_expected_is_refused(doc, field, rule):
    expect_error(doc, field, rule, "table")


@pytest.mark.parametrize("doc, field", [
    (scene(camera=5.0), "camera"),
    (scene(lights=[5.0]), "lights[0]"),
    (scene(objects=["sphere"]), "objects[0]"),
    (with_object(material=[0.5, 0.5, 0.5]), "objects[0].material"),
    (scene(parameters=[1.0]), "parameters"),
], ids=["camera", "light", "object", "material", "parameters"])
def test_value_where_a_table_is_expected_is_refused(doc, field):
    expect_error(doc, field, "must be a table")


@pytest.mark.parametrize("doc, field", [
    (scene(options={"specular": "phongg"}), "options.specular"),
    (scene(options={"flat": "first"}), "options.flat"),
    (with_light(frame="object"), "lights[0].frame"),
    (with_object(vertex_normals="weighted"), "objects[0].vertex_normals"),
])
def test_choice_must_be_one_of_its_names(doc, field):
    expect_error(doc, field, "must be one of")


# ---- NaN and Inf -------------------------------------------------------------------------

@pytest.mark.parametrize("text, field", [
    ("[camera]\nfovy = nan\n[[objects]]\n", "camera.fovy"),
    ("[[lights]]\nattenuation = [1.0, inf, 0.0]\n[[objects]]\n", "lights[0].attenuation[1]"),
    ("[[objects]]\n[objects.material]\nshininess = -inf\n", "objects[0].material.shininess"),
    ("[parameters]\nangle = nan\n[[objects]]\n", "parameters.angle"),
], ids=["fovy-nan", "attenuation-inf", "shininess-minus-inf", "parameter-nan"])
def test_toml_nan_and_inf_are_refused(tmp_path, text, field):
    p = write(tmp_path, "nonfinite.toml", text)
    expect_error(p, field, "must be finite")


@pytest.mark.parametrize("doc, field", [
    (with_object(radius=float("nan")), "objects[0].radius"),
    (with_light(position=[0.0, 0.0, float("nan")]), "lights[0].position[2]"),
    (scene(light_model={"ambient": [0.2, float("inf"), 0.2]}), "light_model.ambient[1]"),
    (with_object(transform=[{"scale": [1.0, 1.0, np.float32("inf")]}]), "objects[0].transform[0].scale[2]"),
    (scene(parameters={"a": float("nan")}), "parameters.a"),
], ids=["radius", "position", "ambient", "numpy-inf", "parameter"])
def test_dict_nan_and_inf_are_refused(doc, field):
    expect_error(doc, field, "must be finite")


def test_nan_parameter_override_is_refused():
    expect_error("seed-example-2", "parameters.spin_angle", "must be finite", spin_angle=float("nan"))


# ---- Ranges ------------------------------------------------------------------------------

@pytest.mark.parametrize("cutoff", [95.0, -1.0, 90.5, 179.9, 181.0])
def test_spot_cutoff_must_be_in_0_90_or_180(cutoff):
    doc = scene(lights=[{}, {"spot_cutoff": cutoff}])
    expect_error(doc, "lights[1].spot_cutoff", "must be in [0, 90] or equal 180", repr(cutoff))


@pytest.mark.parametrize("cutoff", [0.0, 20.0, 90.0, 180.0])
def test_spot_cutoff_0_to_90_and_180_are_allowed(cutoff):
    light = load_scene(with_light(spot_cutoff=cutoff)).lights[0]
    assert light.spot_cutoff == cutoff
    assert light.is_spot == (cutoff != 180.0)


def test_spot_exponent_above_128_needs_extended():
    expect_error(with_light(spot_exponent=128.5), "lights[0].spot_exponent", "must be in [0, 128]",
                 "options.extended = true")
    assert load_scene(with_light(spot_exponent=128.0)).lights[0].spot_exponent == 128.0
    s = load_scene({**with_light(spot_exponent=500.0), "options": {"extended": True}})
    assert s.lights[0].spot_exponent == 500.0


def test_shininess_above_128_needs_extended():
    doc = scene(objects=[dict(SPHERE), {**SPHERE, "material": {"shininess": 200.0}}])
    expect_error(doc, "objects[1].material.shininess", "must be in [0, 128]", "options.extended = true")
    expect_error(with_object(back={"shininess": 129.0}), "objects[0].back.shininess", "must be in [0, 128]")
    assert load_scene(with_object(material={"shininess": 128.0})).objects[0].material.shininess == 128.0
    s = load_scene({**doc, "options": {"extended": True}})
    assert s.objects[1].material.shininess == 200.0


@pytest.mark.parametrize("extended, rule", [(False, "must be in [0, 128]"), (True, "must be >= 0")])
def test_negative_spot_exponent_is_refused(extended, rule):
    doc = {**with_light(spot_exponent=-1.0), "options": {"extended": extended}}
    expect_error(doc, "lights[0].spot_exponent", rule, "got -1.0")


@pytest.mark.parametrize("extended, rule", [(False, "must be in [0, 128]"), (True, "must be >= 0")])
def test_negative_shininess_is_refused(extended, rule):
    doc = {**with_object(material={"shininess": -0.5}), "options": {"extended": extended}}
    expect_error(doc, "objects[0].material.shininess", rule, "got -0.5")


def test_negative_attenuation_is_refused():
    expect_error(with_light(attenuation=[1.0, 0.0, -0.1]), "lights[0].attenuation[2]", "must be >= 0")


def test_attenuation_must_not_be_all_zero():
    expect_error(scene(lights=[{}, {"attenuation": [0.0, 0.0, 0.0]}]), "lights[1].attenuation",
                 "must not all be zero")
    assert load_scene(with_light(attenuation=[0.0, 0.0, 0.5])).lights[0].attenuation == (0.0, 0.0, 0.5)


@pytest.mark.parametrize("fovy", [0.0, 180.0, -10.0, 200.0])
def test_fovy_must_be_in_0_180(fovy):
    expect_error(scene(camera={"fovy": fovy}), "camera.fovy", "must be in (0, 180)")


def test_fovy_inside_0_180_is_allowed():
    assert load_scene(scene(camera={"fovy": 179.0})).camera.fovy == 179.0
    assert load_scene(scene(camera={"fovy": 0.5})).camera.fovy == 0.5


@pytest.mark.parametrize("near", [0.0, -1.0])
def test_near_must_be_positive(near):
    expect_error(scene(camera={"near": near}), "camera.near", "must be > 0")


@pytest.mark.parametrize("far", [1.0, 0.5])
def test_far_must_be_greater_than_near(far):
    expect_error(scene(camera={"near": 1.0, "far": far}), "camera.far", "must be greater than near")


@pytest.mark.parametrize("key", ["width", "height"])
@pytest.mark.parametrize("value, rule", [
    (0, "must be an integer in [1, 16384]"),
    (-4, "must be an integer in [1, 16384]"),
    (20000, "must be an integer in [1, 16384]"),
    (64.5, "must be an integer"),
])
def test_width_and_height_must_be_positive_integers(key, value, rule):
    expect_error(scene(camera={key: value}), f"camera.{key}", rule)


def test_width_and_height_accept_integral_floats():
    c = load_scene(scene(camera={"width": 64.0, "height": 32})).camera
    assert (c.width, c.height) == (64, 32)
    assert isinstance(c.width, int)


def test_eye_must_differ_from_center():
    expect_error(scene(camera={"eye": [1.0, 2.0, 3.0], "center": [1.0, 2.0, 3.0]}), "camera.center",
                 "must differ from eye")


@pytest.mark.parametrize("up", [[0.0, 0.0, -2.0], [0.0, 0.0, 1.0], [0.0, 0.0, 0.0]],
                         ids=["parallel", "antiparallel", "zero"])
def test_up_must_not_be_parallel_to_the_view_direction(up):
    expect_error(scene(camera={"up": up}), "camera.up", "must not be zero or parallel")


def test_sphere_slices_at_least_3():
    expect_error(with_object(slices=2), "objects[0].slices", "must be an integer >= 3")


def test_sphere_stacks_at_least_2():
    expect_error(with_object(stacks=1), "objects[0].stacks", "must be an integer >= 2")


def test_tessellation_must_be_integral():
    expect_error(with_object(slices=3.5), "objects[0].slices", "must be an integer")


@pytest.mark.parametrize("key", ["sides", "rings"])
def test_torus_sides_and_rings_at_least_3(key):
    expect_error(scene(objects=[{"shape": "torus", key: 2}]), f"objects[0].{key}", "must be an integer >= 3")


@pytest.mark.parametrize("radius", [0.0, -1.0])
def test_radius_must_be_positive(radius):
    expect_error(with_object(radius=radius), "objects[0].radius", "must be > 0")


@pytest.mark.parametrize("shape, key", [("torus", "inner"), ("torus", "outer"), ("cube", "size")])
def test_other_shape_sizes_must_be_positive(shape, key):
    expect_error(scene(objects=[{"shape": shape, key: 0.0}]), f"objects[0].{key}", "must be > 0")


# ---- Number of lights --------------------------------------------------------------------

def test_more_lights_than_max_lights_is_refused():
    expect_error(scene(lights=[{}] * 9), "lights", "at most options.max_lights = 8", "got 9")
    assert len(load_scene(scene(lights=[{}] * 8)).lights) == 8


def test_max_lights_can_be_lowered():
    expect_error(scene(lights=[{}] * 3, options={"max_lights": 2}), "lights",
                 "at most options.max_lights = 2")


def test_max_lights_above_8_needs_extended():
    expect_error(scene(options={"max_lights": 9}), "options.max_lights", "needs options.extended = true")
    s = load_scene(scene(lights=[{}] * 9, options={"max_lights": 9, "extended": True}))
    assert len(s.lights) == 9 and s.options.max_lights == 9


def test_extended_alone_keeps_max_lights_8():
    expect_error(scene(lights=[{}] * 9, options={"extended": True}), "lights",
                 "at most options.max_lights = 8")


def test_max_lights_at_least_1():
    expect_error(scene(options={"max_lights": 0}), "options.max_lights", "must be an integer >= 1")


# ---- Parameters --------------------------------------------------------------------------

def spin_scene(**parameters) -> dict:
    return scene(parameters=parameters or {"spin_angle": 0.0, "spot": 30.0},
                 lights=[{"position": [0.0, 0.0, 1.5], "spot_cutoff": "$spot",
                          "transform": [{"translate": [0.0, 0.0, -5.0]},
                                        {"rotate": ["$spin_angle", 1.0, 0.0, 0.0]}]}])


def test_override_of_an_undeclared_parameter_suggests_close_names():
    expect_error("seed-example-2", "parameters.spin_angel", "is not a parameter of this scene",
                 "did you mean 'spin_angle'?", "declared:", spin_angel=45.0)


def test_override_when_no_parameters_are_declared_says_so():
    expect_error(scene(), "parameters.x", "is not a parameter of this scene", "declares none", x=1.0)


def test_reference_to_an_undeclared_parameter_is_refused():
    doc = spin_scene()
    doc["lights"][0]["transform"][1]["rotate"][0] = "$spin_angl"
    expect_error(doc, "lights[0].transform[1].rotate[0]", "is not declared in [parameters]",
                 "did you mean '$spin_angle'?")


def test_reference_with_no_parameters_declared_is_refused():
    expect_error(with_object(radius="$r"), "objects[0].radius", "'$r' is not declared in [parameters]")


@pytest.mark.parametrize("value", ["fast", True, [1.0]], ids=["string", "boolean", "list"])
def test_declared_parameter_must_be_a_number(value):
    expect_error(scene(parameters={"spin_angle": value}), "parameters.spin_angle", "must be a number")


@pytest.mark.parametrize("value", ["fast", True], ids=["string", "boolean"])
def test_parameter_override_must_be_a_number(value):
    expect_error("seed-example-2", "parameters.spin_angle", "must be a number", spin_angle=value)


def test_parameter_override_changes_the_light_transform():
    base = load_scene("seed-example-2")
    s = load_scene("seed-example-2", spin_angle=45)
    assert s.parameters["spin_angle"] == 45.0
    assert base.lights[0].transform[1] == {"rotate": (0.0, 1.0, 0.0, 0.0)}
    assert s.lights[0].transform[1] == {"rotate": (45.0, 1.0, 0.0, 0.0)}
    # glTranslatef(0, 0, -5); glRotatef(45, 1, 0, 0); light at (0, 0, 1.5, 1), identity view.
    a = math.radians(45.0)
    expected = [0.0, -1.5 * math.sin(a), -5.0 + 1.5 * math.cos(a), 1.0]
    np.testing.assert_allclose(s.lights[0].eye_position(s.camera.view), expected, atol=1e-12)
    np.testing.assert_allclose(base.lights[0].eye_position(base.camera.view), [0, 0, -3.5, 1], atol=1e-12)
    # The marker sphere follows the light.
    assert s.objects[1].transform[1] == {"rotate": (45.0, 1.0, 0.0, 0.0)}


def test_parameters_reach_every_numeric_field():
    s = load_scene(spin_scene(spin_angle=10.0, spot=20.0))
    assert s.lights[0].spot_cutoff == 20.0
    assert s.lights[0].transform[1]["rotate"][0] == 10.0


def test_parameters_are_validated_where_they_are_used():
    expect_error(spin_scene(), "lights[0].spot_cutoff", "must be in [0, 90] or equal 180", spot=95.0)
    doc = {**with_object(slices="$n"), "parameters": {"n": 2.5}}
    expect_error(doc, "objects[0].slices", "must be an integer")


def test_with_parameters_returns_a_new_validated_scene():
    s = load_scene(spin_scene())
    t = s.with_parameters(spin_angle=30.0)
    assert t is not s and isinstance(t, localmodel.Scene)
    assert t.parameters == {"spin_angle": 30.0, "spot": 30.0}
    assert t.lights[0].transform[1]["rotate"][0] == 30.0
    assert s.parameters == {"spin_angle": 0.0, "spot": 30.0}       # the original is untouched
    assert s.lights[0].transform[1]["rotate"][0] == 0.0
    assert t.content_hash() == load_scene(spin_scene(), spin_angle=30.0).content_hash()
    with pytest.raises(SceneError) as info:
        s.with_parameters(spot=120.0)
    assert info.value.field == "lights[0].spot_cutoff"
    with pytest.raises(SceneError) as info:
        s.with_parameters(spinangle=1.0)
    assert info.value.field == "parameters.spinangle" and "did you mean 'spin_angle'?" in str(info.value)


def test_with_parameters_keeps_earlier_overrides():
    s = load_scene(spin_scene(), spin_angle=10.0)
    t = s.with_parameters(spot=20.0)
    assert t.parameters == {"spin_angle": 10.0, "spot": 20.0}
    assert t.lights[0].transform[1]["rotate"][0] == 10.0 and t.lights[0].spot_cutoff == 20.0


def test_with_parameters_keeps_the_file_source(tmp_path):
    p = write(tmp_path, "p.toml", '[parameters]\nr = 1.0\n[[objects]]\nradius = "$r"\n')
    s = load_scene(p).with_parameters(r=2.0)
    assert s.source == str(p) and dict(s.objects[0].params)["radius"] == 2.0
    with pytest.raises(SceneError) as info:
        s.with_parameters(r=-1.0)
    assert info.value.source == str(p) and info.value.field == "objects[0].radius"


# ---- Meshes ------------------------------------------------------------------------------

def test_missing_mesh_file_is_refused(tmp_path):
    p = mesh_scene_file(tmp_path, "missing.ply")
    expect_error(p, "objects[0].path", "mesh file not found", "missing.ply")


def test_mesh_file_must_be_ply_or_obj(tmp_path):
    (tmp_path / "tri.stl").write_text("solid t\nendsolid t\n")
    p = mesh_scene_file(tmp_path, "tri.stl")
    expect_error(p, "objects[0].path", "must end in .ply or .obj", ".stl")


def test_mesh_path_must_be_a_string():
    expect_error(mesh_object(path=3), "objects[0].path", "must be a path to a PLY or OBJ file")


def test_mesh_needs_path_or_positions_and_faces():
    expect_error(mesh_object(), "objects[0]", "a mesh needs path, or positions and faces")
    expect_error(mesh_object(positions=TRIANGLE), "objects[0]", "a mesh needs path, or positions and faces")


def test_mesh_takes_path_or_inline_arrays_not_both(tmp_path):
    ply = write_ply(tmp_path / "tri.ply", TRIANGLE, [[0, 1, 2]])
    expect_error(mesh_object(path=str(ply), positions=TRIANGLE, faces=[[0, 1, 2]]), "objects[0].path",
                 "give either path or inline positions/faces, not both")


def test_truncated_binary_ply_is_refused(tmp_path):
    ply = write_ply(tmp_path / "quad.ply", TRIANGLE + [[1.0, 1.0, 0.0]], [[0, 1, 2], [1, 3, 2]])
    p = mesh_scene_file(tmp_path, "quad.ply")
    assert len(load_scene(p).objects[0].mesh.faces) == 2          # the whole file is valid
    data = ply.read_bytes()
    ply.write_bytes(data[:-6])
    expect_error(p, "objects[0].path", "malformed mesh file", str(ply))


@pytest.mark.parametrize("kind", ["ply", "obj"])
def test_mesh_file_with_nan_vertices_is_refused(tmp_path, kind):
    if kind == "ply":
        mesh = write_ply(tmp_path / "nan.ply", [[0, 0, 0], [np.nan, 0, 0], [0, 1, 0]], [[0, 1, 2]])
    else:
        mesh = write(tmp_path, "nan.obj", "v 0 0 0\nv nan 0 0\nv 0 1 0\nf 1 2 3\n")
    p = mesh_scene_file(tmp_path, mesh.name)
    if kind == "ply":
        expect_error(p, "objects[0].path", "must be finite", str(mesh), "positions[1]")
    else:                       # the OBJ reader names the line
        expect_error(p, "objects[0].path", "a vertex needs 3 finite numbers", str(mesh), "line 2")


def test_inline_nan_positions_are_refused():
    expect_error(mesh_object(positions=[[0, 0, 0], [1, 0, 0], [0, float("nan"), 0]], faces=[[0, 1, 2]]),
                 "objects[0].positions[2]", "must be finite")


@pytest.mark.parametrize("faces, bad", [([[0, 1, 2], [0, 1, 3]], 1), ([[-1, 1, 2]], 0)],
                         ids=["past-the-end", "negative"])
def test_inline_face_indices_out_of_range_are_refused(faces, bad):
    expect_error(mesh_object(positions=TRIANGLE, faces=faces), f"objects[0].faces[{bad}]",
                 "indices must be in [0, 2]")


def test_obj_face_indices_out_of_range_are_refused(tmp_path):
    mesh = write(tmp_path, "far.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\nf 1 2 9\n")
    p = mesh_scene_file(tmp_path, mesh.name)
    expect_error(p, "objects[0].path", "a face names a vertex that no 'v' line defines", str(mesh), "line 5")


def test_obj_face_indices_out_of_range_with_normals_are_refused(tmp_path):
    mesh = write(tmp_path, "farn.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nvn 0 0 1\nf 1//1 2//1 4//1\n")
    p = mesh_scene_file(tmp_path, mesh.name)
    expect_error(p, "objects[0].path", "a face names a vertex that no 'v' line defines", str(mesh), "line 5")
    mesh = write(tmp_path, "farn2.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nvn 0 0 1\nf 1//1 2//1 3//2\n")
    p = mesh_scene_file(tmp_path, mesh.name)
    expect_error(p, "objects[0].path", "a face names a normal that no 'vn' line defines", str(mesh), "line 5")


def test_obj_index_zero_is_out_of_range(tmp_path):
    mesh = write(tmp_path, "zero.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 0 1 2\n")
    p = mesh_scene_file(tmp_path, mesh.name)
    expect_error(p, "objects[0].path", "OBJ indices start at 1; 0 is not an index", "line 4")


def test_ply_face_indices_out_of_range_are_refused(tmp_path):
    mesh = write_ply(tmp_path / "far.ply", TRIANGLE, [[0, 1, 2], [2, 1, 5]])
    p = mesh_scene_file(tmp_path, mesh.name)
    expect_error(p, "objects[0].path", "indices must be in [0, 2]", str(mesh))


@pytest.mark.parametrize("kind", ["ply", "obj"])
def test_face_with_fewer_than_3_vertices_is_refused(tmp_path, kind):
    if kind == "ply":
        mesh = write_ply(tmp_path / "edge.ply", TRIANGLE, [[0, 1, 2], [0, 1]])
    else:
        mesh = write(tmp_path, "edge.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\nf 1 2\n")
    p = mesh_scene_file(tmp_path, mesh.name)
    expect_error(p, "objects[0].path", "a face has 2 vertices" if kind == "ply" else "a face needs 3 or more corners",
                 str(mesh))


def test_inline_face_with_fewer_than_3_vertices_is_refused():
    expect_error(mesh_object(positions=TRIANGLE, faces=[[0, 1]]), "objects[0].faces",
                 "must be a non-empty list of [i, j, k]")


@pytest.mark.parametrize("faces, rule", [
    ([[0, 1, 2.5]], "indices must be integers"),
    ([["a", "b", "c"]], "indices must be integers"),
    ([], "must be a non-empty list of [i, j, k]"),
], ids=["fractional", "strings", "empty"])
def test_inline_faces_must_be_integer_triples(faces, rule):
    expect_error(mesh_object(positions=TRIANGLE, faces=faces), "objects[0].faces", rule)


@pytest.mark.parametrize("positions", [[[0, 0], [1, 0], [0, 1]], [], [0.0, 0.0, 0.0]],
                         ids=["2d", "empty", "flat"])
def test_inline_positions_must_be_n_by_3(positions):
    expect_error(mesh_object(positions=positions, faces=[[0, 1, 2]]), "objects[0].positions",
                 "must be a non-empty list of [x, y, z]")


def test_inline_positions_must_be_numeric():
    expect_error(mesh_object(positions=[["a", 0, 0]] * 3, faces=[[0, 1, 2]]), "objects[0]",
                 "positions and faces must be numeric arrays")


@pytest.mark.parametrize("normals", [[[0, 0, 1], [0, 0, 1]], [[0, 0], [0, 0], [0, 0]]],
                         ids=["too-few", "2d"])
def test_inline_normals_must_match_the_positions(normals):
    expect_error(mesh_object(positions=TRIANGLE, faces=[[0, 1, 2]], normals=normals),
                 "objects[0].normals", "must have one [nx, ny, nz] per position")


@pytest.mark.parametrize("normals", [[[0, 0, 1], [0, 0, 1], [0, 0]], [["a", "b", "c"]] * 3],
                         ids=["ragged", "strings"])
def test_inline_normals_must_be_a_numeric_array(normals):
    expect_error(mesh_object(positions=TRIANGLE, faces=[[0, 1, 2]], normals=normals),
                 "objects[0].normals", "must be a numeric array")


def test_inline_normals_must_be_finite():
    expect_error(mesh_object(positions=TRIANGLE, faces=[[0, 1, 2]], normals=[[0, 0, 1]] * 2 + [[0, 0, math.inf]]),
                 "objects[0].normals", "must be finite")


def test_inline_arrays_keep_face_order_and_accept_numpy():
    pos = np.array(TRIANGLE + [[1.0, 1.0, 0.0]])
    faces = np.array([[2, 0, 1], [1, 3, 2]])
    mesh = load_scene(mesh_object(positions=pos, faces=faces)).objects[0].mesh
    np.testing.assert_array_equal(mesh.faces, faces)
    np.testing.assert_array_equal(mesh.positions, pos)
    assert mesh.faces.dtype == np.int64 and mesh.positions.dtype == np.float64
    # Missing normals: the average of adjacent unit face normals (both CCW seen from +z).
    np.testing.assert_allclose(mesh.normals, [[0.0, 0.0, 1.0]] * 4)


@pytest.mark.parametrize("text", [False, True], ids=["binary", "ascii"])
def test_valid_ply_loads_with_face_order_kept(tmp_path, text):
    pos = TRIANGLE + [[1.0, 1.0, 0.0]]
    faces = [[2, 0, 1], [1, 3, 2]]                 # unsorted: the order is the file's
    normals = [[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]]
    write_ply(tmp_path / "quad.ply", pos, faces, normals=normals, text=text)
    p = mesh_scene_file(tmp_path, "quad.ply")
    mesh = load_scene(p).objects[0].mesh
    np.testing.assert_array_equal(mesh.faces, faces)
    np.testing.assert_array_equal(mesh.faces[:, -1], [1, 2])   # provoking vertex = the file's last
    np.testing.assert_allclose(mesh.positions, pos)
    np.testing.assert_allclose(mesh.normals, normals)          # the file's normals, not recomputed


def test_valid_obj_loads_with_face_order_kept(tmp_path):
    write(tmp_path, "tris.obj", "# two triangles\nv 0 0 0\nv 1 0 0\nv 0 1 0\nv 1 1 0\n"
                                "f 3 1 2\nf 2 4 3\n")
    mesh = load_scene(mesh_scene_file(tmp_path, "tris.obj")).objects[0].mesh
    np.testing.assert_array_equal(mesh.faces, [[2, 0, 1], [1, 3, 2]])
    np.testing.assert_allclose(mesh.normals, [[0.0, 0.0, 1.0]] * 4)


def test_obj_quads_are_split_into_a_fan(tmp_path):
    write(tmp_path, "quad.obj", "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nv -1 0.5 0\n"
                                "f 1 2 3 4\nf 1 4 5\nf 2 3 4 5 1\n")
    mesh = load_scene(mesh_scene_file(tmp_path, "quad.obj")).objects[0].mesh
    np.testing.assert_array_equal(mesh.faces, [[0, 1, 2], [0, 2, 3],                 # the quad
                                               [0, 3, 4],                            # a triangle
                                               [1, 2, 3], [1, 3, 4], [1, 4, 0]])     # a pentagon
    # The polygon's last vertex is the last vertex of its last fan triangle.
    assert mesh.faces[1, -1] == 3 and mesh.faces[5, -1] == 0


def test_obj_corners_with_different_normals_become_separate_vertices(tmp_path):
    write(tmp_path, "split.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 1 1 0\nvn 0 0 1\nvn 0 1 0\n"
                                 "f 1//1 2//1 3//1\nf 2//2 4//2 3//2\n")
    mesh = load_scene(mesh_scene_file(tmp_path, "split.obj")).objects[0].mesh
    assert len(mesh.positions) == 6
    np.testing.assert_array_equal(mesh.faces, [[0, 1, 2], [3, 4, 5]])
    np.testing.assert_allclose(mesh.positions[mesh.faces[1]], [[1, 0, 0], [1, 1, 0], [0, 1, 0]])
    np.testing.assert_allclose(mesh.normals[3:], [[0, 1, 0]] * 3)


def test_mesh_path_is_relative_to_the_scene_file(tmp_path):
    sub = tmp_path / "meshes"
    sub.mkdir()
    write_ply(sub / "tri.ply", TRIANGLE, [[0, 1, 2]])
    p = mesh_scene_file(tmp_path, "meshes/tri.ply")
    assert len(load_scene(p).objects[0].mesh.faces) == 1


def test_reference_mesh_must_load_and_belongs_to_meshes(tmp_path):
    write_ply(tmp_path / "tri.ply", TRIANGLE, [[0, 1, 2]])
    p = write(tmp_path, "ref.toml", '[[objects]]\nshape = "mesh"\npath = "tri.ply"\nreference = "fine.ply"\n')
    expect_error(p, "objects[0].reference.path", "mesh file not found")
    write_ply(tmp_path / "fine.ply", TRIANGLE, [[0, 1, 2]])
    assert load_scene(p).objects[0].reference == str(tmp_path / "fine.ply")
    expect_error(with_object(reference="fine.ply"), "objects[0].reference",
                 "only a mesh object takes a finer reference mesh")


# ---- Empty scene -------------------------------------------------------------------------

@pytest.mark.parametrize("doc", [{}, {"objects": []}, {"lights": [{}]}], ids=["nothing", "no-objects", "lights-only"])
def test_a_scene_needs_at_least_one_object(doc):
    expect_error(doc, "objects", "a scene needs at least one object")


def test_an_empty_file_is_a_scene_without_objects(tmp_path):
    expect_error(write(tmp_path, "empty.toml", ""), "objects", "a scene needs at least one object")


# ---- Defaults ----------------------------------------------------------------------------

@pytest.fixture(scope="module")
def defaults():
    """A valid scene with every optional field omitted: two lights and one object."""
    return load_scene({"lights": [{}, {}], "objects": [{}]})


def test_light0_diffuse_and_specular_default_to_white(defaults):
    assert defaults.lights[0].diffuse == (1.0, 1.0, 1.0, 1.0)
    assert defaults.lights[0].specular == (1.0, 1.0, 1.0, 1.0)


def test_other_lights_diffuse_and_specular_default_to_black(defaults):
    assert defaults.lights[1].diffuse == (0.0, 0.0, 0.0, 1.0)
    assert defaults.lights[1].specular == (0.0, 0.0, 0.0, 1.0)


@pytest.mark.parametrize("i", [0, 1])
def test_light_defaults_follow_gl_table_2_10(defaults, i):
    light = defaults.lights[i]
    assert light.ambient == (0.0, 0.0, 0.0, 1.0)
    assert light.position == (0.0, 0.0, 1.0, 0.0)
    assert light.spot_cutoff == 180.0 and not light.is_spot
    assert light.spot_exponent == 0.0
    assert light.spot_direction == (0.0, 0.0, -1.0)
    assert light.attenuation == (1.0, 0.0, 0.0)
    assert light.frame == "world" and light.transform == ()


def test_material_defaults_follow_gl_table_2_11(defaults):
    m = defaults.objects[0].material
    assert m.ambient == (0.2, 0.2, 0.2, 1.0)
    assert m.diffuse == (0.8, 0.8, 0.8, 1.0)
    assert m.specular == (0.0, 0.0, 0.0, 1.0)
    assert m.emission == (0.0, 0.0, 0.0, 1.0)
    assert m.shininess == 0.0


def test_back_material_defaults_to_the_front_material(defaults):
    obj = defaults.objects[0]
    assert obj.back is None and obj.back_material is obj.material
    s = load_scene(with_object(material={"shininess": 7.0}, back={"diffuse": [0.1, 0.2, 0.3]}))
    back = s.objects[0].back_material
    assert back.diffuse == (0.1, 0.2, 0.3, 1.0)
    assert back.shininess == 0.0          # an omitted back field takes GL's default, not the front's


def test_light_model_defaults(defaults):
    lm = defaults.light_model
    assert lm.ambient == (0.2, 0.2, 0.2, 1.0)
    assert (lm.local_viewer, lm.two_side, lm.separate_specular) == (False, False, False)


def test_camera_defaults(defaults):
    c = defaults.camera
    assert c.fovy == 45.0 and c.near == 0.1 and c.far == 100.0
    assert (c.width, c.height) == (512, 512)
    assert c.up == (0.0, 1.0, 0.0)
    # The default view is OpenGL's identity modelview: at the origin looking down -z.
    np.testing.assert_allclose(c.view, np.eye(4), atol=1e-15)


def test_options_defaults_are_opengls(defaults):
    o = defaults.options
    assert (o.specular, o.flat, o.normalize, o.clamp, o.extended) == ("blinn", "provoking", False, True, False)
    assert o.max_lights == 8 == localmodel.scene.GL_MAX_LIGHTS


def test_object_defaults(defaults):
    obj = defaults.objects[0]
    assert obj.shape == "sphere" and obj.lit is True and obj.transform == ()
    assert obj.color == (1.0, 1.0, 1.0, 1.0)       # unlit objects are drawn white by default
    assert obj.vertex_normals == "average" and obj.reference is None


def test_no_lights_by_default(defaults):
    assert load_scene(scene()).lights == ()
    assert len(defaults.lights) == 2


@pytest.mark.parametrize("doc, get", [
    (with_light(diffuse=[0.5, 0.4, 0.3]), lambda s: s.lights[0].diffuse),
    (with_light(ambient=[0.5, 0.4, 0.3]), lambda s: s.lights[0].ambient),
    (with_light(specular=[0.5, 0.4, 0.3]), lambda s: s.lights[0].specular),
    (with_object(material={"emission": [0.5, 0.4, 0.3]}), lambda s: s.objects[0].material.emission),
    (with_object(back={"ambient": [0.5, 0.4, 0.3]}), lambda s: s.objects[0].back.ambient),
    (scene(light_model={"ambient": [0.5, 0.4, 0.3]}), lambda s: s.light_model.ambient),
    (with_object(color=[0.5, 0.4, 0.3]), lambda s: s.objects[0].color),
], ids=["light-diffuse", "light-ambient", "light-specular", "emission", "back", "global-ambient", "color"])
def test_rgb_colours_get_alpha_1(doc, get):
    assert get(load_scene(doc)) == (0.5, 0.4, 0.3, 1.0)


def test_rgba_colours_keep_their_alpha():
    assert load_scene(with_light(diffuse=[0.5, 0.4, 0.3, 0.25])).lights[0].diffuse == (0.5, 0.4, 0.3, 0.25)


def test_three_component_positions_get_w_1():
    assert load_scene(with_light(position=[1.0, 2.0, 3.0])).lights[0].position == (1.0, 2.0, 3.0, 1.0)
    assert load_scene(with_light(position=[1.0, 2.0, 3.0, 0.0])).lights[0].position == (1.0, 2.0, 3.0, 0.0)


def test_integers_are_read_as_floats():
    light = load_scene(with_light(position=[1, 2, 3], spot_cutoff=45)).lights[0]
    assert all(type(x) is float for x in light.position) and type(light.spot_cutoff) is float


# ---- Immutability and nothing half-built -------------------------------------------------

@pytest.mark.parametrize("target, attr", [
    (lambda s: s, "name"),
    (lambda s: s, "lights"),
    (lambda s: s.camera, "fovy"),
    (lambda s: s.light_model, "two_side"),
    (lambda s: s.options, "extended"),
    (lambda s: s.lights[0], "spot_cutoff"),
    (lambda s: s.objects[0], "lit"),
    (lambda s: s.objects[0].material, "shininess"),
], ids=["scene.name", "scene.lights", "camera", "light_model", "options", "light", "object", "material"])
def test_scene_objects_are_immutable(target, attr):
    s = load_scene("seed-example-2")
    obj = target(s)
    before = getattr(obj, attr)
    with pytest.raises(dataclasses.FrozenInstanceError):
        setattr(obj, attr, 1.0)
    assert getattr(obj, attr) == before


def test_lights_and_objects_are_tuples():
    s = load_scene("seed-example-2")
    assert isinstance(s.lights, tuple) and isinstance(s.objects, tuple)
    assert isinstance(s.lights[0].position, tuple) and isinstance(s.lights[0].transform, tuple)


def test_editing_scene_document_does_not_change_the_scene():
    s = load_scene(spin_scene())
    doc = s.document
    doc["camera"] = {"fovy": 10.0}
    doc["lights"][0]["spot_cutoff"] = 95.0
    assert "camera" not in s.document
    t = s.with_parameters()
    assert t.camera.fovy == 45.0 and t.lights[0].spot_cutoff == 30.0


def test_editing_the_callers_dict_after_loading_does_not_change_the_scene():
    doc = spin_scene()
    s = load_scene(doc)
    doc["lights"][0]["spot_cutoff"] = 95.0
    doc["lights"][0]["transform"].clear()
    assert s.document["lights"][0]["spot_cutoff"] == "$spot"
    t = s.with_parameters(spin_angle=5.0)
    assert t.lights[0].spot_cutoff == 30.0 and t.lights[0].transform[1]["rotate"][0] == 5.0


def test_mesh_arrays_are_read_only():
    mesh = load_scene(mesh_object(positions=TRIANGLE, faces=[[0, 1, 2]])).objects[0].mesh
    for a in (mesh.positions, mesh.normals, mesh.faces):
        with pytest.raises(ValueError):
            a[0, 0] = 5


def test_loading_does_not_change_the_callers_dict():
    doc = spin_scene()
    doc["objects"].append({"shape": "mesh", "positions": np.array(TRIANGLE), "faces": [[0, 1, 2]]})
    before = copy.deepcopy(doc)
    load_scene(doc, spin_angle=10.0)
    bad = copy.deepcopy(doc)
    bad["lights"][0]["spot_cutoff"] = 95.0
    bad_before = copy.deepcopy(bad)
    with pytest.raises(SceneError):
        load_scene(bad)
    for d, b in ((doc, before), (bad, bad_before)):
        assert d.keys() == b.keys()
        assert d["lights"] == b["lights"] and d["parameters"] == b["parameters"]
        np.testing.assert_array_equal(d["objects"][1]["positions"], b["objects"][1]["positions"])


def test_a_failing_load_returns_nothing_and_the_next_load_works():
    good = scene(objects=[dict(SPHERE), {"shape": "cube", "size": 2.0}], lights=[{}])
    bad = copy.deepcopy(good)
    bad["objects"][1]["size"] = -2.0          # the first object and the light are fine
    result = None
    with pytest.raises(SceneError) as info:
        result = load_scene(bad)
    assert result is None
    assert info.value.field == "objects[1].size"
    assert not any(isinstance(v, localmodel.Scene) for v in vars(info.value).values())
    s = load_scene(good)
    assert len(s.objects) == 2 and dict(s.objects[1].params)["size"] == 2.0
    assert s.content_hash() == load_scene(good).content_hash()


# ---- to_dict and content_hash ------------------------------------------------------------

def test_to_dict_is_plain_json_with_every_resolved_field():
    s = load_scene("seed-example-2", spin_angle=45.0)
    d = s.to_dict()
    assert json.loads(json.dumps(d)) == d
    assert d["camera"]["width"] == 500 and d["lights"][0]["transform"][1]["rotate"][0] == 45.0
    assert d["parameters"]["spin_angle"] == 45.0
    assert "document" not in d and "base_dir" not in d


def test_to_dict_hashes_mesh_content():
    d = load_scene(mesh_object(positions=TRIANGLE, faces=[[0, 1, 2]])).to_dict()
    mesh = d["objects"][0]["mesh_data"]
    assert mesh["vertices"] == 3 and mesh["faces"] == 1 and len(mesh["sha256"]) == 64
    moved = load_scene(mesh_object(positions=TRIANGLE[:2] + [[0.0, 2.0, 0.0]], faces=[[0, 1, 2]]))
    assert moved.to_dict()["objects"][0]["mesh_data"]["sha256"] != mesh["sha256"]


def test_content_hash_changes_when_a_parameter_changes_and_not_otherwise():
    a = load_scene("seed-example-2")
    assert a.content_hash() == load_scene("seed-example-2").content_hash()
    assert a.content_hash() == load_scene("seed-example-2", spin_angle=0.0).content_hash()
    assert a.content_hash() == a.with_parameters().content_hash()
    assert a.to_dict() == a.with_parameters(spin_angle=0.0).to_dict()
    b = load_scene("seed-example-2", spin_angle=45.0)
    assert b.content_hash() != a.content_hash() and b.to_dict() != a.to_dict()
    assert a.with_parameters(spin_angle=45.0).content_hash() == b.content_hash()
    assert b.with_parameters(spin_angle=0.0).content_hash() == a.content_hash()
    assert len(a.content_hash()) == 64 and int(a.content_hash(), 16) >= 0


def test_content_hash_changes_with_any_field():
    base = load_scene(with_object(material={"shininess": 10.0}))
    assert base.content_hash() != load_scene(with_object(material={"shininess": 11.0})).content_hash()
    assert base.content_hash() != load_scene({**with_object(material={"shininess": 10.0}),
                                              "options": {"specular": "phong"}}).content_hash()


def test_parameters_and_transforms_of_a_scene_cannot_be_changed_in_place():
    scene = load_scene("seed-example-2")
    with pytest.raises(TypeError):
        scene.parameters["spin_angle"] = 1.0
    with pytest.raises(TypeError):
        scene.lights[0].transform[0]["translate"] = (0.0, 0.0, 0.0)


# ---- A matrix in a transform list (glMultMatrix) ---------------------------------------------

def test_a_matrix_transform_is_glMultMatrix_row_by_row_and_must_be_affine():
    from numpy_model import gl_calls

    rows = [[0.0, -2.0, 0.0, 1.0], [1.0, 0.0, 0.0, 2.0], [0.0, 0.0, 0.5, -5.0], [0.0, 0.0, 0.0, 1.0]]
    ops = [{"translate": [0.5, 0.0, 0.0]}, {"matrix": rows}, {"rotate": [30.0, 0.0, 1.0, 0.0]}]
    scene = load_scene({"objects": [{"shape": "sphere", "transform": ops}]})
    flat = [{"translate": [0.5, 0.0, 0.0]}, {"matrix": [x for r in rows for x in r]}, {"rotate": [30.0, 0.0, 1.0, 0.0]}]
    np.testing.assert_allclose(scene.objects[0].modelview(np.eye(4)), gl_calls(flat), rtol=0, atol=1e-15)
    # the same as 16 numbers
    same = load_scene({"objects": [{"shape": "sphere", "transform": flat}]})
    np.testing.assert_array_equal(same.objects[0].modelview(np.eye(4)), scene.objects[0].modelview(np.eye(4)))
    projective = [r[:] for r in rows]
    projective[3] = [0.0, 0.0, 1.0, 1.0]
    with pytest.raises(SceneError, match=r"objects\[0\]\.transform\[0\]\.matrix: must be affine"):
        load_scene({"objects": [{"shape": "sphere", "transform": [{"matrix": projective}]}]})
    with pytest.raises(SceneError, match=r"matrix: must be a list of 16 numbers"):
        load_scene({"objects": [{"shape": "sphere", "transform": [{"matrix": [1.0, 2.0]}]}]})


# ---- Shapes of other formats: disk, cylinder, rectangle, a subdivided cube; a mesh's surface --------

@pytest.mark.parametrize("keys, field, rule", [
    ({"shape": "disk", "slices": 2}, "objects[0].slices", "must be an integer >= 3"),
    ({"shape": "disk", "loops": 0}, "objects[0].loops", "must be an integer >= 1"),
    ({"shape": "disk", "radius": -1.0}, "objects[0].radius", "must be > 0"),
    ({"shape": "cylinder", "height": 0.0}, "objects[0].height", "must be > 0"),
    ({"shape": "cylinder", "stacks": 0}, "objects[0].stacks", "must be an integer >= 1"),
    ({"shape": "rectangle", "divisions": 0}, "objects[0].divisions", "must be an integer >= 1"),
    ({"shape": "rectangle", "depth": 1.0}, "objects[0].depth", "unknown key"),
    ({"shape": "cube", "divisions": 1.5}, "objects[0].divisions", "must be an integer"),
    ({"shape": "rectangle", "divisions": 20000}, "objects[0].divisions", "at most 268435456"),
    ({"shape": "disk", "slices": 20000, "loops": 20000}, "objects[0].slices", "give 400000001 vertices"),
])
def test_the_new_shapes_check_their_parameters(keys, field, rule):
    expect_error(scene(objects=[keys]), field, rule)


def test_a_cube_keeps_glut_s_parameters_unless_it_asks_for_divisions():
    glut, grid = load_scene(scene(objects=[{"shape": "cube"}, {"shape": "cube", "divisions": 2}])).objects
    assert dict(glut.params) == {"size": 1.0} and dict(grid.params) == {"size": 1.0, "divisions": 2}


def test_a_mesh_says_which_surface_the_references_take():
    mesh = {"shape": "mesh", "positions": TRIANGLE, "faces": [[0, 1, 2]]}
    assert load_scene(scene(objects=[mesh])).objects[0].surface == "subdivision"
    assert load_scene(scene(objects=[{**mesh, "surface": "mesh"}])).objects[0].surface == "mesh"
    assert load_scene(scene(objects=[dict(SPHERE)])).objects[0].surface is None
    expect_error(scene(objects=[{**mesh, "surface": "limit"}]), "objects[0].surface", "must be one of")
    expect_error(scene(objects=[{"shape": "sphere", "surface": "mesh"}]), "objects[0].surface", "unknown key")


@pytest.mark.parametrize("key", ["position", "direction", "to_world"])
def test_a_lights_physical_emitter_is_placed_by_the_gl_light(key):
    light = {"physical": {"type": "point", key: [0.0, 0.0, 1.0]}}
    expect_error(scene(lights=[light]), f"lights[0].physical.{key}", "the GL light places its physical emitter")
