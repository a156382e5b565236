"""The physical reference tier: calibration, model error, and honest noise (docs/design.md §4)."""

from __future__ import annotations

from collections import Counter

import numpy as np
import pytest

import localmodel as lm
import reference
from reference.physical import LABEL

from numpy_model import sphere_hits, view_matrix

CENTRE = np.array([0.0, 0.0, -4.0])


def ball(**material):
    return {"shape": "sphere", "radius": 1.0, "slices": 24, "stacks": 24,
            "transform": [{"translate": CENTRE.tolist()}], "material": {"specular": [0, 0, 0], **material}}


def scene_of(lights, objects, size=64, ambient=(0.0, 0.0, 0.0), **extra):
    return lm.load_scene({"camera": {"width": size, "height": size, "fovy": 35.0, **extra.get("camera", {})},
                          "light_model": {"ambient": list(ambient)}, "lights": lights, "objects": objects})


def lit_interior(ref, exact):
    """Pixels fully covered by the true surface and lit (n·L clearly positive)."""
    return (ref.coverage == 1) & (exact.image.max(axis=2) > 0.02)


def test_lambertian_sphere_under_a_directional_light_equals_exact():
    scene = scene_of([{"position": [1.0, 1.0, 1.0, 0.0], "diffuse": [0.9, 0.8, 0.7]}],
                     [ball(diffuse=[0.7, 0.6, 0.5])])
    exact = reference.render(scene, "exact", cache=False)
    phys = reference.render(scene, "physical", cache=False, progress=False)
    assert phys.integrator == "direct"
    lit = lit_interior(phys, exact)
    assert lit.sum() > 500
    # A delta light under `direct` is noiseless: σ is only the float32 rounding floor
    # (2^-16 relative), and physical equals exact within 3σ.
    sigma = phys.standard_error[lit]
    np.testing.assert_allclose(sigma, 2.0 ** -16 * phys.image[lit], rtol=1e-12)
    np.testing.assert_array_less(np.abs(phys.image - exact.image)[lit], 3 * sigma)


def test_ambient_on_a_convex_sphere_equals_exact():
    # With ambient = diffuse reflectance, OpenGL's ambient term m_a·A equals the physical
    # ρd·A of an unoccluded uniform environment: the model error is 0. Cosine sampling of
    # a Lambertian BSDF under a uniform environment is a zero-variance estimator, so only
    # float32 rounding remains, which the reported standard error covers.
    scene = scene_of([{"position": [1.0, 1.0, 1.0, 0.0], "diffuse": [0.9, 0.8, 0.7]}],
                     [ball(diffuse=[0.7, 0.6, 0.5], ambient=[0.7, 0.6, 0.5])], ambient=(0.3, 0.3, 0.3))
    exact = reference.render(scene, "exact", cache=False)
    phys = reference.render(scene, "physical", cache=False, progress=False)
    lit = lit_interior(phys, exact)
    assert phys.spp == 16 and phys.stderr["reached"] < 2 * 2.0 ** -16   # two components at the floor
    sigma = phys.standard_error[lit]
    assert np.all(sigma > 0)            # the rounding floor, never a claim of zero error
    np.testing.assert_array_less(np.abs(phys.image - exact.image)[lit], 3 * sigma + 1e-6 * exact.image[lit])


def test_reported_standard_error_is_honest_between_independent_references():
    scene = scene_of([{"position": [1.0, 1.0, 1.0, 0.0], "diffuse": [0.5, 0.5, 0.5]}],
                     [ball(diffuse=[0.6, 0.6, 0.6], specular=[0.3, 0.3, 0.3], shininess=20.0)],
                     ambient=(0.4, 0.4, 0.4))
    a = reference.render(scene, "physical", spp=64, seed=1, cache=False, progress=False)
    b = reference.render(scene, "physical", spp=64, seed=2, cache=False, progress=False)
    noisy = (a.variance + b.variance) > 0
    assert noisy.sum() > 3000
    z = (a.image - b.image)[noisy] / np.sqrt(a.variance + b.variance)[noisy]
    # The difference of two independent estimates is N(0, va + vb) if the variances are right.
    assert abs(z.mean()) < 0.05 and 0.9 < z.std() < 1.1, (z.mean(), z.std())
    assert np.mean(np.abs(z) > 3) < 0.01
    # And the same seed reproduces the same image.
    c = reference.render(scene, "physical", spp=64, seed=1, cache=False, progress=False)
    np.testing.assert_array_equal(a.image, c.image)


@pytest.mark.parametrize("spp", [2, 3, 4])
def test_reported_variance_is_honest_at_very_low_spp(spp):
    """At 2-4 paths a variance estimate is too noisy for z-scores (two paths that happen to
    agree give a variance at the floor), but its mean is still right: over the pixels, the
    squared difference of independent references equals the sum of their reported variances.
    A variance of the mean divided by n instead of n − 1 gives (n − 1)/n of it: 1/2 at 2 paths."""
    scene = scene_of([{"position": [1.0, 1.0, 1.0, 0.0], "diffuse": [0.5, 0.5, 0.5]}],
                     [ball(diffuse=[0.6, 0.6, 0.6], specular=[0.3, 0.3, 0.3], shininess=20.0)],
                     ambient=(0.4, 0.4, 0.4))
    squared, reported = 0.0, 0.0
    for seed in (1, 3, 5, 7):
        a = reference.render(scene, "physical", spp=spp, seed=seed, cache=False, progress=False)
        b = reference.render(scene, "physical", spp=spp, seed=seed + 1, cache=False, progress=False)
        assert a.spp == b.spp == spp
        noisy = (a.variance + b.variance) > 0
        squared += float(((a.image - b.image) ** 2)[noisy].sum())
        reported += float((a.variance + b.variance)[noisy].sum())
    assert 0.9 < squared / reported < 1.1, squared / reported


@pytest.mark.parametrize("n", [2, 3, 4])
def test_the_variance_of_the_mean_is_the_unbiased_sample_variance_over_n(n):
    """The physical tier's running estimate (reference.physical._Estimate, traced in its own
    Dr.Jit loop) against numpy's ``var(ddof=1) / n`` of the same paths. The paths (a
    Transport's) stand in for glpath's: three uniform numbers per path from Mitsuba's
    independent sampler, drawn again outside the loop from the same seed."""
    import drjit as dr
    import mitsuba as mi
    from reference.physical import FLOAT_FLOOR, Transport, _Estimate

    class UniformPaths:
        def sample_beyond(self, mscene, sampler, ray, si):
            return mi.Color3f(sampler.next_1d(), sampler.next_1d(), 2.0 * sampler.next_1d())

    rays = 512
    sampler = mi.load_dict({"type": "independent"})
    sampler.seed(7, rays)
    ray = mi.Ray3f(dr.zeros(mi.Point3f, rays), dr.zeros(mi.Vector3f, rays) + mi.Vector3f(0.0, 0.0, -1.0))
    estimate = _Estimate(rays)
    paths_of = UniformPaths()
    estimate.trace(Transport(None, lambda sampler, ray, si: paths_of.sample_beyond(None, sampler, ray, si)), sampler,
                   ray, None, n)
    again = mi.load_dict({"type": "independent"})
    again.seed(7, rays)
    paths = []
    for _ in range(n):
        paths.append(np.array(UniformPaths().sample_beyond(None, again, None, None), np.float64).T)
        again.advance()
    paths = np.stack(paths)                                        # (n, rays, 3)
    assert estimate.n == n
    np.testing.assert_allclose(np.array(estimate.mean).T, paths.mean(axis=0), rtol=1e-12)
    want = np.maximum(paths.var(axis=0, ddof=1) / n, (FLOAT_FLOOR * paths.mean(axis=0)) ** 2)
    np.testing.assert_allclose(np.array(estimate.variance).T, want, rtol=1e-9)


def test_stderr_target_is_met_or_the_cap_is_reported():
    scene = scene_of([{"position": [1.0, 1.0, 1.0, 0.0], "diffuse": [0.5, 0.5, 0.5]}],
                     [ball(diffuse=[0.6, 0.6, 0.6], specular=[0.3, 0.3, 0.3], shininess=20.0)],
                     ambient=(0.4, 0.4, 0.4), size=32)
    ok = reference.render(scene, "physical", stderr=0.01, cache=False, progress=False)
    assert not ok.stderr["capped"] and ok.stderr["reached"] <= 0.01
    assert ok.stderr["measure"] == "rms" and ok.stderr["reached"] == ok.stderr["rms"]
    assert ok.stderr["p99"] > ok.stderr["rms"]        # the stricter per-pixel measure is not met
    strict = reference.render(scene, "physical", stderr=0.01, quantile=0.99, cache=False, progress=False)
    assert strict.stderr["measure"] == "p99" and strict.stderr["p99"] <= 0.01 and strict.spp > ok.spp
    # One estimate for every emitter (glpath samples each light at each vertex), its paths
    # planned from the pilot's variance: the target is met in few rounds and without the
    # overshoot of doubling (up to √2 below the target).
    assert list(ok.stderr["spp_per_component"]) == [LABEL] and ok.spp > 16
    assert len(ok.stderr["history"]) <= 3 and ok.stderr["reached"] > 0.9 * 0.01, ok.stderr["history"]
    capped = reference.render(scene, "physical", stderr=1e-5, max_spp=32, cache=False, progress=False)
    assert capped.stderr["capped"] and capped.spp == 32
    assert any("cap of 32 spp" in n for n in capped.notes)


@pytest.mark.parametrize("kind", ["point", "spot"])
def test_point_and_spot_lights_are_calibrated_at_D0(kind):
    light = {"position": [0.5, 2.0, -1.0, 1.0], "diffuse": [1.0, 1.0, 1.0], "attenuation": [1.0, 0.0, 0.0]}
    if kind == "spot":
        light |= {"spot_direction": [-0.1, -1.0, -0.9], "spot_cutoff": 30.0, "spot_exponent": 8.0}
    scene = scene_of([light], [ball(diffuse=[0.8, 0.8, 0.8])], size=64)
    exact = reference.render(scene, "exact", cache=False)
    phys = reference.render(scene, "physical", cache=False, progress=False)
    (entry,) = phys.mapping["lights"]
    assert entry["type"] == kind
    D0 = entry["D0"]
    np.testing.assert_allclose(D0, np.linalg.norm(np.array([0.5, 2.0, -1.0]) - CENTRE), rtol=1e-12)
    # OpenGL (no attenuation) and physics (1/d²) differ exactly by (D0/d)² on a Lambertian
    # surface: check the ratio at every lit pixel, at the closed-form hit points (the camera
    # is at the origin: eye space is world space).
    _, P, _ = sphere_hits(scene.camera, CENTRE, 1.0)
    d = np.linalg.norm(P - np.array([0.5, 2.0, -1.0]), axis=2)
    lit = lit_interior(phys, exact)
    assert lit.sum() > 200
    ratio = phys.image[lit] / exact.image[lit] * (d[lit, None] / D0) ** 2
    np.testing.assert_allclose(ratio, 1.0, rtol=2e-5)
    if kind == "spot":
        # Outside the cone both are dark; the cone's edge is where exact turns dark.
        dark = (exact.coverage == 1) & (exact.image.max(axis=2) == 0)
        assert dark.sum() > 100 and np.all(phys.image[dark] == 0)


def test_an_objects_own_bsdf_replaces_its_materials_mapping_in_the_physical_tier():
    """Object.physical (e.g. a glTF material's principled): the physical tier renders that
    BSDF; GL keeps the material. A Lambertian ρ under a directional light of GL diffuse
    d_i gives ρ·d_i·cosθ, so physical/exact is ρ/Kd on every lit pixel."""
    rho = np.array([0.2, 0.3, 0.4])
    obj = ball(diffuse=[0.7, 0.7, 0.7]) | {"physical": {"type": "diffuse",
                                                        "reflectance": {"type": "rgb", "value": rho.tolist()}}}
    scene = scene_of([{"position": [1.0, 1.0, 1.0, 0.0], "diffuse": [0.9, 0.8, 0.7]}], [obj])
    exact = reference.render(scene, "exact", cache=False)
    phys = reference.render(scene, "physical", cache=False, progress=False)
    lit = lit_interior(phys, exact)
    assert lit.sum() > 500
    np.testing.assert_allclose(phys.image[lit] / exact.image[lit], np.broadcast_to(rho / 0.7, (lit.sum(), 3)), rtol=2e-5)
    assert phys.mapping["materials"][0]["bsdf"]["type"] == "diffuse"


@pytest.mark.parametrize("kind", ["point", "spot"])
def test_a_lights_own_emitter_replaces_its_mapping_placed_by_the_gl_light(kind):
    """Light.physical (e.g. a glTF spot's profile): the physical tier renders that emitter
    at the GL light's position, along its spot direction, with the emitter's own
    intensity: ρ/π·I·cosθ/d² (by hand here) inside Mitsuba's cone, 0 outside it."""
    pos, axis = np.array([0.5, 2.0, -1.0]), np.array([-0.1, -1.0, -0.9])
    light = {"position": [*pos, 1.0], "diffuse": [1.0, 1.0, 1.0], "attenuation": [1.0, 0.0, 0.0]}
    own = {"type": kind, "intensity": {"type": "rgb", "value": [3.0, 2.0, 1.0]}}
    if kind == "spot":
        light |= {"spot_direction": axis.tolist(), "spot_cutoff": 30.0}
        own |= {"cutoff_angle": 20.0, "beam_width": 20.0}
    scene = scene_of([light | {"physical": own}], [ball(diffuse=[0.8, 0.8, 0.8])], size=64)
    exact = reference.render(scene, "exact", cache=False)
    phys = reference.render(scene, "physical", cache=False, progress=False)
    assert phys.mapping["lights"][0]["emitter"]["type"] == kind
    hit, P, N = sphere_hits(scene.camera, CENTRE, 1.0)
    L = pos - P
    d = np.linalg.norm(L, axis=2)
    cos = np.maximum(np.einsum("hwk,hwk->hw", N, L) / d, 0.0)
    want = 0.8 / np.pi * np.array([3.0, 2.0, 1.0]) * (cos / d ** 2)[..., None]
    inside = (exact.coverage == 1) & (cos > 0.05)
    if kind == "spot":
        angle = np.degrees(np.arccos(np.einsum("hwk,k->hw", -L / d[..., None], axis / np.linalg.norm(axis))))
        want = np.where((angle < 20.0)[..., None], want, 0.0)
        inside &= np.abs(angle - 20.0) > 0.5            # away from the cone's edge, where one pixel straddles it
        assert (inside & (angle < 20.0)).sum() > 50 and (inside & (angle > 20.0)).sum() > 50
    np.testing.assert_allclose(phys.image[inside], want[inside], rtol=2e-5, atol=1e-7)


def test_both_tiers_light_the_boundary_of_a_90_degree_cone_alike():
    # GL 2.1 §2.14.1: spot = (−L·ŝ)^e where −L·ŝ ≥ cos(cutoff), so the cone's boundary is lit.
    # A spot at x = 0 pointing along +x with cutoff 90 lights the half-space x ≥ 0; with an
    # odd width the centre column's rays have x = 0 exactly (float32 and float64), so every
    # point they hit lies on the boundary, −L·ŝ = 0 exactly, in both tiers. Attenuation
    # 1/d² is the physical falloff, so there the two tiers agree to float32 rounding.
    size = 33
    light = {"position": [0.0, 2.0, -2.5, 1.0], "diffuse": [1.0, 1.0, 1.0], "specular": [0, 0, 0],
             "spot_direction": [1.0, 0.0, 0.0], "spot_cutoff": 90.0, "spot_exponent": 0.0,
             "attenuation": [0.0, 0.0, 1.0]}
    scene = scene_of([light], [ball(diffuse=[0.8, 0.8, 0.8])], size=size)
    exact = reference.render(scene, "exact", cache=False)
    phys = reference.render(scene, "physical", cache=False, progress=False)
    assert phys.integrator == "direct" and phys.mapping["lights"][0]["type"] == "spot"
    centre = size // 2
    lit = lit_interior(phys, exact)
    edge = lit[:, centre]
    assert edge.sum() > 5                               # the boundary is lit in the exact tier...
    np.testing.assert_allclose(phys.image[edge, centre], exact.image[edge, centre], rtol=2e-5)   # ...and alike
    assert np.all(exact.image[:, centre - 1] == 0) and np.all(phys.image[:, centre - 1] == 0)   # x < 0: dark
    right = lit[:, centre + 1]
    np.testing.assert_allclose(phys.image[right, centre + 1], exact.image[right, centre + 1], rtol=2e-5)


def floor_scene():
    floor = {"shape": "cube", "size": 1.0, "transform": [{"translate": [0.0, -1.05, -4.0]}, {"scale": [6.0, 0.1, 6.0]}],
             "material": {"diffuse": [0.6, 0.6, 0.6], "specular": [0, 0, 0]}}
    return scene_of([{"position": [0.6, 1.0, 0.5, 0.0], "diffuse": [1, 1, 1]}],
                    [ball(diffuse=[0.5, 0.5, 0.5]), floor], size=64,
                    camera={"eye": [0.0, 1.5, 0.0], "center": CENTRE.tolist()})


def test_with_a_floor_the_model_error_is_where_the_shadow_is():
    scene = floor_scene()
    exact = reference.render(scene, "exact", cache=False)
    phys = reference.render(scene, "physical", spp=64, cache=False, progress=False)
    assert phys.integrator == "path" and "2 lit objects" in phys.mapping["why"]
    # Independent shadow test: rays from the floor's hit points toward the light, against
    # the sphere in eye space.
    hits = reference.trace(scene)     # the floor's hit points (a cube: the exact tier's own trace)
    view = view_matrix(scene)            # the numpy model's own gluLookAt
    L = view[:3, :3] @ np.array([0.6, 1.0, 0.5])
    L /= np.linalg.norm(L)
    c = view[:3, :3] @ CENTRE + view[:3, 3]
    on_floor = hits.valid & (hits.object == 1)
    oc = hits.P - c
    b = oc @ L
    disc = b * b - (np.einsum("ij,ij->i", oc, oc) - 1.0)
    shadow = (on_floor & (disc > 0) & (-b - np.sqrt(np.maximum(disc, 0)) > 0)).reshape(64, 64)
    full = exact.coverage == 1
    assert (shadow & full).sum() > 100
    error = np.abs(exact.image - phys.image).max(axis=2)
    # In the shadow OpenGL lights the floor fully and physics does not: a large model error...
    assert np.median(error[shadow & full]) > 0.2
    # ...and on the lit floor away from the sphere, only interreflection and noise remain.
    lit_floor = full & (hits.object.reshape(64, 64) == 1) & ~shadow
    assert np.median(error[lit_floor]) < 0.05
    big = error > 0.15
    overlap = (big & shadow).sum() / big.sum()
    assert overlap > 0.8, overlap


def test_unlit_markers_neither_block_nor_reflect_light():
    marker = {"shape": "sphere", "radius": 0.1, "lit": False, "color": [1.0, 1.0, 0.0],
              "transform": [{"translate": [0.0, 0.0, -2.5]}]}
    scene = scene_of([{"position": [0.0, 0.0, -2.5, 1.0], "diffuse": [1, 1, 1]}],
                     [ball(diffuse=[0.5, 0.5, 0.5]), marker], size=48)
    phys = reference.render(scene, "physical", cache=False, progress=False)
    assert phys.integrator == "direct" and phys.mapping["unlit"] == [1]
    np.testing.assert_allclose(phys.image[24, 24], [1.0, 1.0, 0.0])   # the marker's colour
    # The light inside the marker still reaches the ball around the marker.
    assert phys.image[24, 18].max() > 0.1


def test_mapping_reports_energy_clamp_and_the_integrators_reason():
    scene = scene_of([{"position": [0.0, 0.0, 1.0, 0.0], "diffuse": [1, 1, 1], "specular": [1, 1, 1]}],
                     [ball(diffuse=[0.8, 0.8, 0.8], specular=[0.6, 0.6, 0.6], shininess=10.0)], size=16)
    m = reference.physical_mapping(scene, reference.surfaces(scene))
    (mat,) = m["materials"]
    assert mat["energy_factor"] == pytest.approx(1.4)
    np.testing.assert_allclose(np.add(mat["diffuse"], mat["specular"]), 1.0)
    assert any("exceeds 1" in n for n in m["approximations"])
    assert m["integrator"] == "direct" and "convex" in m["why"]
    torus = lm.load_scene({"objects": [{"shape": "torus", "transform": [{"translate": [0, 0, -3]}]}],
                           "lights": [{"diffuse": [1, 1, 1]}]})
    m = reference.physical_mapping(torus, reference.surfaces(torus))
    assert m["integrator"] == "path" and "non-convex" in m["why"]
    assert m["tessellation"][0]["sagitta_px"] <= 0.0101


def test_every_launch_of_a_reference_reuses_one_compiled_kernel():
    # The seed and the paths per launch are opaque: launches differ in data, not in code.
    from localmodel._platform import dr

    scene = scene_of([{"position": [1.0, 1.0, 1.0, 0.0], "diffuse": [0.5, 0.5, 0.5]}],
                     [ball(diffuse=[0.6, 0.6, 0.6], specular=[0.3, 0.3, 0.3], shininess=20.0)],
                     ambient=(0.4, 0.4, 0.4), size=32)
    dr.set_flag(dr.JitFlag.KernelHistory, True)
    try:
        dr.kernel_history()
        a = reference.render(scene, "physical", stderr=0.004, seed=3, cache=False, progress=False)
        # the next reference: one more launch of the same kernel
        reference.render(scene, "physical", spp=24, seed=4, cache=False, progress=False)
        history = [h for h in dr.kernel_history() if h["type"] == dr.KernelType.JIT]
    finally:
        dr.set_flag(dr.JitFlag.KernelHistory, False)
    assert len(a.stderr["history"]) >= 2            # several rounds, so several launches
    paths = max(history, key=lambda h: h["operation_count"])
    launches = [h for h in history if h["hash"] == paths["hash"]]
    assert len(launches) == len(a.stderr["history"]) + 1
    assert all(h["cache_hit"] for h in launches[1:])
    # The other large kernel (the first hits' direct light) runs once per reference.
    others = Counter(h["hash"] for h in history if h["hash"] != paths["hash"] and h["operation_count"] > 200)
    assert others and max(others.values()) <= 2, others


def test_references_of_one_scene_share_its_hits_and_mitsuba_scene_and_are_the_same_for_it():
    from reference import physical, tiers

    scene = floor_scene()
    reference.forget()
    a = reference.render(scene, "physical", spp=8, seed=5, cache=False, progress=False)
    kept = physical._LAST["scene"]
    assert len(tiers._TRACED) == 1
    reference.render(scene, "exact", cache=False)                      # same rays, same surfaces
    b = reference.render(scene, "physical", spp=8, seed=5, cache=False, progress=False)
    assert physical._LAST["scene"] is kept and len(tiers._TRACED) == 1
    reference.forget()
    assert not physical._LAST and not tiers._TRACED
    c = reference.render(scene, "physical", spp=8, seed=5, cache=False, progress=False)
    assert physical._LAST["scene"] is not kept
    # Kept or rebuilt, the same seed gives the same image.
    np.testing.assert_array_equal(a.image, b.image)
    np.testing.assert_array_equal(a.image, c.image)
    np.testing.assert_array_equal(a.variance, c.variance)
