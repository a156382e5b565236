"""The one lighting function against an independent numpy evaluation (docs/design.md §3)."""

from __future__ import annotations

import numpy as np
import pytest

import localmodel as lm
from localmodel.lighting import LightingSetup, light, precision_types

from numpy_model import eye_lights, gl_light


def base_scene(**changes):
    d = {
        "camera": {"width": 8, "height": 8},
        "options": {"clamp": False},
        "light_model": {"ambient": [0.15, 0.1, 0.05]},
        "lights": [
            {"position": [1.0, 2.0, 1.0, 1.0], "ambient": [0.1, 0.2, 0.3], "diffuse": [0.8, 0.7, 0.6],
             "specular": [1.0, 0.9, 0.8], "attenuation": [1.0, 0.1, 0.05]},
            {"position": [-1.0, 0.5, 2.0, 0.0], "diffuse": [0.3, 0.3, 0.5], "specular": [0.5, 0.5, 0.5]},
        ],
        "objects": [{"shape": "sphere", "material": {"ambient": [0.3, 0.2, 0.1], "diffuse": [0.7, 0.5, 0.3],
                                                     "specular": [0.9, 0.9, 0.9], "emission": [0.05, 0.0, 0.02],
                                                     "shininess": 30.0}}],
    }
    for path, value in changes.items():
        node = d
        keys = path.split(".")
        for k in keys[:-1]:
            node = node[int(k)] if k.isdigit() else node[k]
        last = keys[-1]
        node[int(last) if last.isdigit() else last] = value
    return lm.load_scene(d)


def points(count=4000, seed=7):
    """The same points in every test, whatever order the tests run in."""
    rng = np.random.default_rng(seed)
    V = rng.uniform([-2, -2, -6], [2, 2, -2], (count, 3))
    n = rng.normal(size=(count, 3))
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    return V, n


def evaluate(scene, V, n, precision="float32", material=None):
    T = precision_types(precision)
    setup = LightingSetup(scene, T)
    m = setup.uniform_material(material or scene.objects[0].material)
    a3 = lambda a: T.Array3(*(T.Float(np.ascontiguousarray(a[:, k], T.np)) for k in range(3)))  # noqa: E731
    p, s = light(a3(V), a3(n), m, setup)
    to_np = lambda c: np.stack([np.asarray(c[k]) for k in range(3)], -1).astype(np.float64)  # noqa: E731
    return to_np(p), (None if s is None else to_np(s))


CASES = {
    "positional_attenuated_and_directional": {},
    "positional_w_not_1": {"lights.0.position": [0.5, 1.0, 0.5, 0.5]},
    "spotlight_exponent": {"lights.0.spot_cutoff": 40.0, "lights.0.spot_exponent": 12.0,
                           "lights.0.spot_direction": [-0.3, -1.0, -1.5]},
    "spotlight_no_exponent": {"lights.0.spot_cutoff": 60.0, "lights.0.spot_direction": [-0.3, -1.0, -1.5]},
    "spot_on_directional_light": {"lights.1.spot_cutoff": 30.0, "lights.1.spot_direction": [1.0, -0.5, -2.0]},
    "local_viewer": {"light_model.local_viewer": True},
    "phong_specular": {"options.specular": "phong"},
    "phong_specular_local_viewer": {"options.specular": "phong", "light_model.local_viewer": True},
    "shininess_zero": {"objects.0.material.shininess": 0.0},
    "separate_specular": {"light_model.separate_specular": True},
    "normalize_non_unit_normals": {"options.normalize": True},
    "eye_frame_light": {"lights.0.frame": "eye", "lights.0.transform": [{"rotate": [30.0, 0.0, 1.0, 0.0]}]},
    "moving_light": {"lights.0.transform": [{"translate": [0.0, 0.0, -4.0]}, {"rotate": [45.0, 1.0, 0.0, 0.0]}]},
    "no_specular": {"objects.0.material.specular": [0.0, 0.0, 0.0]},
    "constant_attenuation_only": {"lights.0.attenuation": [2.0, 0.0, 0.0]},
    # gluLookAt away from the origin: the world-frame lights are moved and turned by the view
    "camera_away_from_the_origin": {"camera.eye": [1.5, 2.0, 3.0], "camera.center": [0.0, 0.5, -4.0],
                                    "camera.up": [0.2, 1.0, 0.0],
                                    "lights.0.spot_cutoff": 50.0, "lights.0.spot_direction": [-0.2, -0.8, -1.0]},
    "moving_light_seen_from_away": {"camera.eye": [-2.0, 1.0, 2.5], "camera.center": [0.0, 0.0, -4.0],
                                    "lights.0.transform": [{"translate": [0.5, 0.0, -3.0]},
                                                           {"rotate": [35.0, 0.3, 1.0, 0.0]},
                                                           {"scale": [1.5, 0.5, 1.0]}]},
}


@pytest.mark.parametrize("precision", ["float32", "float64"])
@pytest.mark.parametrize("case", list(CASES))
def test_light_matches_independent_numpy_evaluation(case, precision):
    scene = base_scene(**CASES[case])
    V, n = points()
    if case == "normalize_non_unit_normals":
        n = n * np.random.default_rng(8).uniform(0.2, 3.0, (len(n), 1))
    ref_p, ref_s = gl_light(V, n, scene.objects[0].material, scene)
    p, s = evaluate(scene, V, n, precision)   # clamp off: the raw equation
    tol = 2e-5 if precision == "float32" else 1e-12
    np.testing.assert_allclose(p, ref_p, rtol=tol, atol=tol)
    if scene.light_model.separate_specular:
        np.testing.assert_allclose(s, ref_s, rtol=tol, atol=tol)
    else:
        assert s is None


@pytest.mark.parametrize("precision", ["float32", "float64"])
def test_clamp_limits_each_colour_to_unit_range(precision):
    scene = base_scene(**{"lights.0.diffuse": [5.0, -5.0, 5.0], "lights.0.specular": [4.0, -2.0, 3.0],
                          "options.clamp": True})
    V, n = points()
    p, _ = evaluate(scene, V, n, precision)
    ref, _ = gl_light(V, n, scene.objects[0].material, scene)
    # float32: the raw equation's tolerance; the ±5 light colours cancel near 0, where 2e-6 was too tight
    tol = 2e-5 if precision == "float32" else 1e-12
    np.testing.assert_allclose(p, np.clip(ref, 0, 1), atol=tol)
    assert ref.max() > 1.5 and ref.min() < 0  # the case does exercise the clamp


@pytest.mark.parametrize("shininess, expected", [(0.0, 1.0), (10.0, 0.0)])
def test_shininess_zero_is_power_one_even_where_n_dot_h_is_zero(shininess, expected):
    # directional light along (1, 0, 1), infinite viewer: h ∝ (0.707, 0, 1.707); n ⟂ h with n·L > 0
    h = np.array([np.sqrt(0.5), 0.0, 1.0 + np.sqrt(0.5)])
    n = np.array([[h[2], 0.0, -h[0]]]) / np.linalg.norm(h)
    scene = lm.load_scene({
        "light_model": {"ambient": [0, 0, 0]},
        "lights": [{"position": [1.0, 0.0, 1.0, 0.0], "diffuse": [0, 0, 0], "specular": [1, 1, 1]}],
        "objects": [{"material": {"ambient": [0, 0, 0], "diffuse": [0, 0, 0], "specular": [1, 1, 1],
                                  "shininess": shininess}}]})
    p, _ = evaluate(scene, np.array([[0.0, 0.0, -3.0]]), n)
    np.testing.assert_allclose(p, expected, atol=1e-6)


def test_no_specular_on_the_unlit_side():
    scene = base_scene(**{"lights.1.diffuse": [0.0, 0.0, 0.0], "lights.1.specular": [0.0, 0.0, 0.0],
                          "objects.0.material.ambient": [0.0, 0.0, 0.0],
                          "objects.0.material.emission": [0.0, 0.0, 0.0],
                          "lights.0.ambient": [0.0, 0.0, 0.0], "light_model.ambient": [0.0, 0.0, 0.0]})
    V, n = points()
    L = eye_lights(scene)[0][0][:3] - V
    back = np.einsum("ij,ij->i", n, L) <= 0
    p, _ = evaluate(scene, V, n)
    assert back.sum() > 100
    assert np.all(p[back] == 0.0)


def test_float32_and_float64_come_from_the_same_code_and_agree():
    scene = base_scene(**{"lights.0.spot_cutoff": 45.0, "lights.0.spot_exponent": 3.0,
                          "light_model.local_viewer": True})
    V, n = points()
    p32, _ = evaluate(scene, V, n, "float32")
    p64, _ = evaluate(scene, V, n, "float64")
    assert np.abs(p32 - p64).max() < 1e-5
    assert np.abs(p32 - p64).max() > 0  # really two precisions


def test_an_exactly_perpendicular_light_gets_no_specular_despite_fma():
    # GLUT's 16x16 sphere normal (0.7071, 0, 0.7071) under the light (-1, 1, 1): n·L = 0
    # exactly; a fused dot gives a product's rounding error (~6e-10) and would gate it on.
    scene = lm.load_scene({
        "light_model": {"ambient": [0, 0, 0]},
        "lights": [{"position": [-1.0, 1.0, 1.0, 0.0], "diffuse": [0, 0, 0], "specular": [1, 1, 1]}],
        "objects": [{"material": {"ambient": [0, 0, 0], "specular": [1, 1, 1], "shininess": 5.0}}]})
    a = float(np.float32(np.sqrt(0.5)))
    p, _ = evaluate(scene, np.array([[0.0, 0.0, -3.0]]), np.array([[a, 0.0, a]]))
    assert p.max() == 0.0


def test_zero_power_guard_covers_black_specular_materials_beside_shiny_ones():
    # point with n·L > 0 and n·h = 0; its material (index 1) has specular 0 and shininess 0,
    # the other object's is shiny: dr.power(0, 0) = NaN must not leak through NaN · 0
    h = np.array([np.sqrt(0.5), 0.0, 1.0 + np.sqrt(0.5)])
    n = np.array([[h[2], 0.0, -h[0]]]) / np.linalg.norm(h)
    scene = lm.load_scene({
        "lights": [{"position": [1.0, 0.0, 1.0, 0.0]}],
        "objects": [{"material": {"specular": [1, 1, 1], "shininess": 10.0}}, {}]})
    T = precision_types("float32")
    setup = LightingSetup(scene, T)
    m = setup.gathered_material([o.material for o in scene.objects], T.UInt32([1]))
    a3 = lambda a: T.Array3(*(T.Float(a[:, k].astype(np.float32)) for k in range(3)))  # noqa: E731
    p, _ = light(a3(np.array([[0.0, 0.0, -3.0]])), a3(n), m, setup)
    ref, _ = gl_light(np.array([[0.0, 0.0, -3.0]]), n, scene.objects[1].material, scene)
    np.testing.assert_allclose([p[k][0] for k in range(3)], ref[0], atol=1e-6)
