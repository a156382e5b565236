"""The exact reference tier against independent closed-form evaluations (docs/design.md §4)."""

from __future__ import annotations

import numpy as np
import pytest

import localmodel as lm
import reference

from numpy_model import gl_color, object_modelview, sphere_hits

CENTRE = (0.3, -0.2, -4.0)
SIZE = (88, 64)
"""Width and height of the sphere scenes: not square, so that the aspect ratio counts."""

LIGHTS = {
    "directional": {"position": [1.0, 2.0, 3.0, 0.0], "diffuse": [0.8, 0.7, 0.6], "specular": [1, 1, 1],
                    "ambient": [0.1, 0.1, 0.1]},
    "positional": {"position": [2.0, 1.5, -1.0, 1.0], "diffuse": [0.9, 0.9, 0.8], "specular": [1, 0.9, 0.9],
                   "attenuation": [0.5, 0.2, 0.05]},
    "spot": {"position": [0.0, 2.5, -2.0, 1.0], "diffuse": [1, 1, 1], "specular": [1, 1, 1],
             "spot_direction": [0.1, -1.0, -0.6], "spot_cutoff": 25.0, "spot_exponent": 12.0},
}


AWAY = {"eye": [0.9, 0.8, -1.2], "center": [0.3, -0.2, -4.0], "up": [0.3, 1.0, 0.0]}
"""A camera away from the origin, looking at the sphere's centre."""


def sphere_scene(light, local_viewer=False, slices=12, size=SIZE, transform=None, specular="blinn", camera=None):
    return lm.load_scene({
        "camera": {"width": size[0], "height": size[1], "fovy": 35.0, **(camera or {})},
        "light_model": {"local_viewer": local_viewer, "ambient": [0.05, 0.05, 0.05]},
        "options": {"specular": specular},
        "lights": [light],
        "objects": [{"shape": "sphere", "radius": 1.0, "slices": slices, "stacks": slices,
                     "transform": transform or [{"translate": list(CENTRE)}, {"rotate": [40.0, 1.0, 1.0, 0.0]}],
                     "material": {"diffuse": [0.7, 0.6, 0.5], "specular": [0.8, 0.8, 0.8], "shininess": 30.0,
                                  "ambient": [0.3, 0.2, 0.2]}}],
    })


def closed_form(scene):
    """The unit sphere's exact hits and colours; its centre (the object's origin) placed in
    eye space by the numpy model's own gluLookAt and glTranslate/glRotate."""
    hit, P, N = sphere_hits(scene.camera, object_modelview(scene)[:3, 3], 1.0)
    img = np.zeros(P.shape)
    img[hit] = gl_color(P[hit], N[hit], scene.objects[0].material, scene)
    return hit, img


def assert_matches_the_closed_form(scene):
    ref = reference.render(scene, "exact", cache=False)
    hit, expected = closed_form(scene)
    both = hit & (ref.coverage > 0)
    assert both.sum() > 1000
    assert expected[both].max() > 0.3          # something is lit
    # Relative error with a floor of 1e-3 (a pixel at 1e-6 of black has no relative scale).
    rel = np.abs(ref.image - expected)[both] / np.maximum(np.abs(expected[both]), 1e-3)
    assert rel.max() < 1e-5, rel.max()
    # Coverage agrees except where a pixel centre lies within float32 rounding of the rim.
    assert (hit != (ref.coverage > 0)).sum() <= 2
    assert ref.variance is None and ref.tier == "exact"


@pytest.mark.parametrize("local_viewer", [False, True])
@pytest.mark.parametrize("specular", ["blinn", "phong"])
@pytest.mark.parametrize("light", sorted(LIGHTS))
def test_exact_sphere_matches_the_closed_form_to_1e_5(light, local_viewer, specular):
    assert_matches_the_closed_form(sphere_scene(LIGHTS[light], local_viewer, specular=specular))


@pytest.mark.parametrize("light", sorted(LIGHTS))
def test_exact_sphere_seen_from_a_camera_away_from_the_origin_matches_the_closed_form(light):
    assert_matches_the_closed_form(sphere_scene(LIGHTS[light], local_viewer=True, camera=AWAY))


def test_exact_does_not_depend_on_the_tessellation_but_phong_converges_to_it():
    coarse = reference.render(sphere_scene(LIGHTS["directional"], slices=6), "exact", cache=False)
    fine = reference.render(sphere_scene(LIGHTS["directional"], slices=200), "exact", cache=False)
    np.testing.assert_array_equal(coarse.coverage, fine.coverage)
    np.testing.assert_allclose(coarse.image, fine.image, rtol=0, atol=1e-12)
    errors = []
    for k in (6, 24, 96):
        scene = sphere_scene(LIGHTS["directional"], slices=k)
        img = lm.render(scene, "phong", precision="float64")
        both = (lm.visibility(scene).coverage > 0) & (fine.coverage > 0)
        errors.append(np.abs(img - fine.image)[both].mean())
    assert errors[0] > 4 * errors[1] > 16 * errors[2], errors


def test_an_ellipsoid_is_solved_exactly_through_its_proxy():
    # x scaled by 1.6: not a similarity, so a proxy mesh finds the hits and the quadric fixes them.
    transform = [{"translate": list(CENTRE)}, {"scale": [1.6, 1.0, 1.0]}]
    scene = sphere_scene(LIGHTS["directional"], transform=transform)
    ref = reference.render(scene, "exact", cache=False)
    assert ref.mapping["surfaces"][0]["segments"]          # a proxy was built
    assert ref.mapping["residual"]["0"]["after"] < 1e-13
    # Independent: the ellipsoid as a sphere in its own frame, rays mapped into it.
    W, H = SIZE
    t = np.tan(np.radians(35.0) / 2)
    j, i = np.meshgrid(np.arange(H), np.arange(W), indexing="ij")
    d = np.stack([(2 * (i + 0.5) / W - 1) * t * W / H, (1 - 2 * (j + 0.5) / H) * t, -np.ones((H, W))],
                 -1).reshape(-1, 3)
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    S = np.array([1.6, 1.0, 1.0])
    c = np.array(CENTRE)
    oo, dd = -c / S, d / S
    a, b, cc = (dd * dd).sum(1), (oo * dd).sum(1), (oo * oo).sum() - 1.0
    disc = b * b - a * cc
    hit = disc >= 0
    tt = (-b - np.sqrt(np.maximum(disc, 0))) / a
    P = d * tt[:, None]
    N = (oo + tt[:, None] * dd) / S          # inverse transpose of diag(S)
    N /= np.linalg.norm(N, axis=1, keepdims=True)
    expected = np.zeros((H * W, 3))
    expected[hit] = gl_color(P[hit], N[hit], scene.objects[0].material, scene)
    hit, expected = hit.reshape(H, W), expected.reshape(H, W, 3)
    both = hit & (ref.coverage > 0)
    assert (hit != (ref.coverage > 0)).sum() <= 3
    np.testing.assert_allclose(ref.image[both], expected[both], rtol=1e-5, atol=1e-8)


def torus_scene(sides=8, rings=12, size=96):
    return lm.load_scene({
        "camera": {"width": size, "height": size, "fovy": 40.0, "eye": [0.0, -1.2, 2.2], "center": [0, 0, 0]},
        "lights": [{"position": [1.0, 1.0, 2.0, 1.0], "diffuse": [1, 1, 1], "specular": [1, 1, 1]}],
        "objects": [{"shape": "torus", "inner": 0.3, "outer": 0.6, "sides": sides, "rings": rings,
                     "material": {"specular": [0.6, 0.6, 0.6], "shininess": 20.0}}],
    })


def test_torus_hits_are_refined_to_the_true_surface_at_float64_precision():
    ref = reference.render(torus_scene(), "exact", cache=False)
    res = ref.mapping["residual"]["0"]
    assert res["before"] > 1e-7            # the proxy alone is off by its chords and float32
    assert res["after"] < 1e-14            # Newton lands on the surface to float64 rounding
    seg = ref.mapping["surfaces"][0]
    assert seg["sagitta_px"] <= 0.011 and min(seg["segments"]) >= 12
    assert ref.coverage.mean() > 0.2
    assert ref.mapping["unconverged"] == 0


def test_torus_normals_are_the_analytic_ones():
    scene = torus_scene()
    surfs = reference.surfaces(scene)
    hits = reference.trace(scene, 1, surfs)
    P = hits.P[hits.valid] @ np.linalg.inv(scene.camera.view)[:3, :3].T + np.linalg.inv(scene.camera.view)[:3, 3]
    rho = np.hypot(P[:, 0], P[:, 1])
    ring = np.stack([P[:, 0] / rho * 0.6, P[:, 1] / rho * 0.6, np.zeros_like(rho)], 1)
    n_world = (P - ring) / 0.3
    n_eye = n_world @ scene.camera.view[:3, :3].T
    np.testing.assert_allclose(hits.N[hits.valid], n_eye, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(P - ring, axis=1), 0.3, atol=1e-14)


def test_cube_is_exact_as_tessellated_and_agrees_with_phong():
    scene = lm.load_scene({
        "camera": {"width": 64, "height": 64, "eye": [2.0, 1.5, 3.0], "center": [0, 0, 0], "fovy": 40.0},
        "lights": [{"position": [1.0, 3.0, 2.0, 1.0], "diffuse": [1, 1, 1], "specular": [1, 1, 1]}],
        "objects": [{"shape": "cube", "size": 1.0, "material": {"specular": [0.5, 0.5, 0.5], "shininess": 10.0}}],
    })
    ref = reference.render(scene, "exact", cache=False)
    img = lm.render(scene, "phong", precision="float64")
    same = (ref.coverage > 0) & (lm.visibility(scene).coverage > 0)
    assert same.sum() > 500
    # Phong on a flat face is exact: only the float32 hit position of the local model differs.
    assert np.abs(img - ref.image)[same].max() < 1e-5


def test_a_mesh_without_reference_is_its_finest_mesh_not_undefined(tmp_path):
    tri = {"shape": "mesh", "positions": [[-1, -1, -3], [1, -1, -3], [0, 1, -3]], "faces": [[0, 1, 2]]}
    ball = {"shape": "sphere", "radius": 0.4, "transform": [{"translate": [0.0, 0.0, -2.0]}]}
    scene = lm.load_scene({"camera": {"width": 48, "height": 48},
                           "lights": [{"diffuse": [1, 1, 1]}], "objects": [tri, ball]})
    ref = reference.render(scene, "exact", cache=False)
    # A lone triangle's Loop refinement is itself (its corners lie on one face each: kept),
    # and the note says what the truth is.
    assert any("object 0" in n and "the finest mesh, not a true surface" in n for n in ref.notes)
    assert ref.mapping["surfaces"][0]["kind"] == "subdivision"
    assert ref.mapping["surfaces"][0]["displacement"] < 1e-15
    assert ref.defined.all() and np.isfinite(ref.image).all()
    img = lm.render(scene, "phong", precision="float64")
    vis = lm.visibility(scene)
    same = (ref.coverage == 1) & (vis.coverage == 1) & (ref.objects == 0) & (vis.objects == 0)
    assert same.sum() > 100 and np.abs(img - ref.image)[same].max() < 1e-5
    # The sphere in front of the triangle is the analytic sphere.
    assert ref.mapping["surfaces"][1]["kind"] == "sphere" and ref.image[24, 24].sum() > 0
    # With a finer reference mesh that one is the truth.
    ply = tmp_path / "fine.obj"
    ply.write_text("v -1 -1 -3\nv 1 -1 -3\nv 0 1 -3\nv 0 -1 -3\nf 1 4 3\nf 4 2 3\n")
    doc = scene.document
    doc["objects"][0]["reference"] = str(ply)
    ref2 = reference.render(lm.load_scene(doc), "exact", cache=False)
    assert ref2.defined.all() and not ref2.notes
    assert ref2.mapping["surfaces"][0]["kind"] == "mesh"


def test_supersampled_exact_uses_the_local_models_strata():
    scene = sphere_scene(LIGHTS["directional"], size=(40, 28), slices=400)
    ref = reference.render(scene, "exact", samples=3, cache=False)
    vis = lm.visibility(scene, samples=3)
    # Same strata: the fraction covered agrees with the (fine) local model except at the rim.
    assert np.abs(ref.coverage - vis.coverage).max() <= 1 / 9 + 1e-12
    edge = (ref.coverage > 0) & (ref.coverage < 1)
    assert edge.sum() > 20
