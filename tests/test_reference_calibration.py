"""The physical tier's lights are calibrated to OpenGL's at D0 (docs/design.md §4).

A positional light of diffuse colour d_i and attenuation att(d) = 1/(k0 + k1·d + k2·d²)
lights a Lambertian point at distance D in OpenGL with att(D)·d_m·d_i·(n·L). The
physical tier gives it the intensity I = π·d_i·D0²·att(D0) (D0: from the light to the
centre of the lit objects' bounds); a Lambertian BRDF ρ/π under it reflects
(ρ/π)·I/D²·(n·L) = d_m·d_i·(n·L)·att(D0)·D0²/D². So, wherever a surface point is lit,

    physical / exact = att(D0)·D0² / (att(D)·D²)          (exact / physical = att(D)·D²/(att(D0)·D0²))

equal to 1 at D = D0 and nowhere else unless att ∝ 1/d². A spotlight has the same
profile in both tiers, so the same ratio holds inside its cone. A directional light has
no distance: OpenGL ignores its attenuation, the physical irradiance is π·d_i, and the
ratio is 1. The ambient term a_m·a_i·att(D) becomes an environment of radiance
a_i·att(D0), so with a_m = d_m the ambient ratio is att(D0)/att(D).

Everything on the right-hand side is computed here: the hit points and normals from a
closed-form ray-sphere intersection (tests/numpy_model.py, GL's pixel-centre rays), the
light's eye-space position from the numpy model's own gluLookAt and transforms, D0 from
the sphere's centre. Attenuations are never (1, 0, 0), so that att(D0) ≠ 1 counts.
"""

from __future__ import annotations

import numpy as np
import pytest

import localmodel as lm
import reference

from numpy_model import eye_lights, object_modelview, sphere_hits

WIDTH, HEIGHT = 80, 56
RADIUS = 1.0
CENTRE = [0.2, -0.1, -4.0]            # world space; the camera looks at it from away
CAMERA = {"width": WIDTH, "height": HEIGHT, "fovy": 40.0, "eye": [0.4, 0.3, -0.8], "center": CENTRE,
          "up": [0.1, 1.0, 0.0]}
ATTENUATIONS = {"constant_and_linear": [0.5, 0.4, 0.0], "all_three": [0.3, 0.2, 0.15],
                "quadratic_only": [0.0, 0.0, 0.7]}
POSITION = [1.2, 1.1, -2.6, 1.0]       # close to the sphere: its lit points span a wide range of D

TOLERANCE = 2e-5
"""Relative: a delta light under ``direct`` is noiseless; Mitsuba's float32 radiance (hit
points, normals, arithmetic) rounds at about 2^-16."""


def att(k, d):
    k0, k1, k2 = k
    return 1.0 / (k0 + k1 * d + k2 * d * d)


def scene_of(light, material=None):
    mat = {"ambient": [0.0, 0.0, 0.0], "diffuse": [0.8, 0.7, 0.6], "specular": [0.0, 0.0, 0.0],
           **(material or {})}
    return lm.load_scene({"camera": CAMERA, "light_model": {"ambient": [0.0, 0.0, 0.0]}, "lights": [light],
                          "options": {"clamp": False},        # the equation, not GL's clamped colour
                          "objects": [{"shape": "sphere", "radius": RADIUS, "slices": 24, "stacks": 24,
                                       "transform": [{"translate": CENTRE}], "material": mat}]})


def both_tiers(scene):
    exact = reference.render(scene, "exact", cache=False)
    physical = reference.render(scene, "physical", cache=False, progress=False)
    return exact, physical


def geometry(scene):
    """(lit-candidate mask, eye-space hit points (H, W, 3), light position, D0), all
    computed by the numpy model."""
    centre = object_modelview(scene)[:3, 3]
    hit, P, _ = sphere_hits(scene.camera, centre, RADIUS)
    p, _ = eye_lights(scene)[0]
    position = p[:3] / p[3] if p[3] != 0 else None
    D0 = None if position is None else float(np.linalg.norm(position - centre))
    return hit, P, position, D0


def lit(exact, physical, hit):
    """Pixels fully on the sphere (in both tiers and the closed form) and clearly lit."""
    return hit & (exact.coverage == 1) & (physical.coverage == 1) & (exact.image.min(axis=2) > 0.01)


def assert_several_distances(D, spread=1.4, bins=5, least=20):
    """The lit pixels lie at distances spread over a range (every lit point of a sphere
    is nearer to the light than its centre, so all below D0), every part of it held by
    many pixels: the ratio changes along it by far more than the tolerance."""
    assert D.max() > spread * D.min(), (D.min(), D.max())
    counts, _ = np.histogram(D, bins=bins)
    assert (counts >= least).all(), counts


@pytest.mark.parametrize("attenuation", list(ATTENUATIONS))
def test_point_light_physical_over_exact_is_att_D0_D0_squared_over_att_D_D_squared(attenuation):
    k = ATTENUATIONS[attenuation]
    scene = scene_of({"position": POSITION, "diffuse": [1.0, 0.9, 0.8], "specular": [0, 0, 0], "attenuation": k})
    exact, physical = both_tiers(scene)
    hit, P, position, D0 = geometry(scene)
    (entry,) = physical.mapping["lights"]
    assert entry["type"] == "point" and physical.integrator == "direct"
    assert entry["D0"] == pytest.approx(D0, rel=1e-12)
    px = lit(exact, physical, hit)
    D = np.linalg.norm(P - position, axis=2)[px]
    assert_several_distances(D)
    expected = att(k, D0) * D0 ** 2 / (att(k, D) * D ** 2)
    ratio = physical.image[px] / exact.image[px]
    np.testing.assert_allclose(ratio, np.broadcast_to(expected[:, None], ratio.shape), rtol=TOLERANCE)


@pytest.mark.parametrize("attenuation", list(ATTENUATIONS))
def test_spot_light_physical_over_exact_is_att_D0_D0_squared_over_att_D_D_squared_inside_the_cone(attenuation):
    k = ATTENUATIONS[attenuation]
    light = {"position": POSITION, "diffuse": [1.0, 0.9, 0.8], "specular": [0, 0, 0], "attenuation": k,
             # a cone narrower than the sphere, with a soft edge (cos^40 of 35° is 3e-4)
             "spot_direction": [-0.45, -0.55, -0.7], "spot_cutoff": 35.0, "spot_exponent": 40.0}
    scene = scene_of(light)
    exact, physical = both_tiers(scene)
    hit, P, position, D0 = geometry(scene)
    (entry,) = physical.mapping["lights"]
    assert entry["type"] == "spot" and entry["D0"] == pytest.approx(D0, rel=1e-12)
    px = lit(exact, physical, hit)
    D = np.linalg.norm(P - position, axis=2)[px]
    assert px.sum() > 200
    assert_several_distances(D, spread=1.2, bins=4, least=10)           # the cone holds fewer
    expected = att(k, D0) * D0 ** 2 / (att(k, D) * D ** 2)
    ratio = physical.image[px] / exact.image[px]
    np.testing.assert_allclose(ratio, np.broadcast_to(expected[:, None], ratio.shape), rtol=TOLERANCE)
    # outside the cone both are dark
    dark = hit & (exact.coverage == 1) & (exact.image.max(axis=2) == 0)
    assert dark.sum() > 100 and np.all(physical.image[dark] == 0)


@pytest.mark.parametrize("attenuation", list(ATTENUATIONS))
def test_directional_light_physical_equals_exact_whatever_the_attenuation(attenuation):
    scene = scene_of({"position": [0.6, 0.9, 0.7, 0.0], "diffuse": [1.0, 0.9, 0.8], "specular": [0, 0, 0],
                      "attenuation": ATTENUATIONS[attenuation]})
    exact, physical = both_tiers(scene)
    hit, *_ = geometry(scene)
    (entry,) = physical.mapping["lights"]
    assert entry["type"] == "directional"
    px = lit(exact, physical, hit)
    assert px.sum() > 500
    np.testing.assert_allclose(physical.image[px], exact.image[px], rtol=TOLERANCE)


@pytest.mark.parametrize("kind", ["point", "directional"])
def test_ambient_light_physical_over_exact_is_att_D0_over_att_D(kind):
    """The light's ambient a_i alone (diffuse 0), on a material with a_m = d_m: OpenGL's
    a_m·a_i·att(D) against the environment's ρd·a_i·att(D0). Lambertian cosine sampling
    of a constant environment has no variance, so only float32 rounding remains."""
    k = ATTENUATIONS["all_three"]
    position = POSITION if kind == "point" else [0.6, 0.9, 0.7, 0.0]
    scene = scene_of({"position": position, "ambient": [0.6, 0.5, 0.4], "diffuse": [0, 0, 0],
                      "specular": [0, 0, 0], "attenuation": k},
                     {"ambient": [0.8, 0.7, 0.6], "diffuse": [0.8, 0.7, 0.6]})
    exact, physical = both_tiers(scene)
    hit, P, pos, D0 = geometry(scene)
    px = hit & (exact.coverage == 1) & (physical.coverage == 1)
    assert px.sum() > 500
    if kind == "point":
        D = np.linalg.norm(P - pos, axis=2)[px]
        assert_several_distances(D)
        expected = att(k, D0) / att(k, D)
        np.testing.assert_allclose(physical.mapping["environment"], np.array([0.6, 0.5, 0.4]) * att(k, D0),
                                   rtol=1e-12)
    else:
        expected = np.ones(px.sum())
        np.testing.assert_allclose(physical.mapping["environment"], [0.6, 0.5, 0.4], rtol=1e-12)
    ratio = physical.image[px] / exact.image[px]
    np.testing.assert_allclose(ratio, np.broadcast_to(expected[:, None], ratio.shape), rtol=3 * 2.0 ** -16)
