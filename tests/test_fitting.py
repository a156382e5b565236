"""reference.fitting: GL materials ↔ Mitsuba microfacet BSDFs by least squares (docs/tiers.md).

The rules:

- a fit recovers the roughness of a BSDF made with a known α (GGX and Beckmann, several α,
  Mitsuba's own roughplastic and the microfacet family), from a start far from it;
- the derivative the search uses (Dr.Jit's forward AD through Mitsuba's BSDFs) is the
  objective's (finite differences);
- every family is affine in its reflectances, as the fit assumes;
- the closed form α = √(2/(n + 2)) agrees with the fit where the lobes agree (Blinn against
  Beckmann at high n) and not where they do not (a Phong lobe: about half the closed form;
  low n);
- the physical tier's material choice: ``material="fitted"`` renders the fitted BSDF, in
  its own cache entry.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from localmodel import load_scene
import reference
from reference import fitting
from reference.fitting import closed_form_alpha, direction_grid, fit, fit_gl_material, fit_to_gl

GRID = direction_grid(10.0, 1.0)    # coarser in the view angle than the default: these tests' speed


def roughplastic(dist, alpha):
    return {"type": "roughplastic", "distribution": dist, "alpha": alpha, "nonlinear": False,
            "diffuse_reflectance": {"type": "rgb", "value": [0.5, 0.25, 0.1]},
            "specular_reflectance": {"type": "rgb", "value": [0.9, 0.9, 0.9]}}


@pytest.mark.parametrize("dist", ["ggx", "beckmann"])
@pytest.mark.parametrize("alpha", [0.05, 0.6])
def test_fit_recovers_a_known_alpha_roughplastic(dist, alpha):
    f = fit(roughplastic(dist, alpha), "roughplastic", dist, start=min(1.0, 3.0 * alpha), grid=GRID)
    assert f.converged
    assert abs(f.value / alpha - 1.0) < 0.03, (f.value, alpha)
    assert f.residual < 1e-3
    np.testing.assert_allclose(f.linear["diffuse"], [0.5, 0.25, 0.1], atol=2e-3)
    np.testing.assert_allclose(f.linear["specular"], [0.9, 0.9, 0.9], atol=2e-2)


@pytest.mark.parametrize("dist", ["ggx", "beckmann"])
@pytest.mark.parametrize("alpha", [0.08, 0.3, 0.9])
def test_fit_recovers_a_known_alpha_microfacet(dist, alpha):
    """The physical tier's fitted family (Lambert + rough conductor with F = 1, as a blend)."""
    fam = fitting.family("microfacet", dist)
    target = fam.bsdf({"diffuse": [0.3, 0.2, 0.1], "specular": [0.5, 0.5, 0.4]}, alpha)
    f = fit(target, "microfacet", dist, start=alpha / 3.0, grid=GRID)
    assert f.converged
    assert abs(f.value / alpha - 1.0) < 0.03, (f.value, alpha)
    np.testing.assert_allclose(f.linear["diffuse"], [0.3, 0.2, 0.1], atol=2e-3)
    np.testing.assert_allclose(f.linear["specular"], [0.5, 0.5, 0.4], atol=5e-3)


@pytest.mark.parametrize("name, variant, x", [("microfacet", "ggx", 0.15), ("roughplastic", "beckmann", 0.3),
                                              ("principled", "ggx", 0.2), ("glphong", "blinn", 30.0)])
def test_derivative_is_the_objectives(name, variant, x):
    """dE/dx from forward AD (envelope theorem at the best reflectances) against a central
    difference of E itself: to 2 %, except roughplastic (5 %), whose diffuse term's
    Fresnel transmittance tables Mitsuba computes for the current α outside the AD graph
    (the derivative misses their dependence on α)."""
    target = {"type": "glphong", "diffuse": [0.4, 0.3, 0.2], "specular": [0.3, 0.3, 0.3], "shininess": 40.0,
              "lobe": "phong"}
    fam = fitting.family(name, variant)
    obj = fitting._Objective(fam, fitting.bsdf_values(target, GRID), GRID, x)
    E, dE, _ = obj.solve(x)
    h = 1e-2 * x
    E_plus, E_minus = obj.solve(x + h)[0], obj.solve(x - h)[0]
    fd = (E_plus - E_minus) / (2 * h)
    tolerance = 0.05 if name == "roughplastic" else 0.02
    assert abs(dE - fd) <= tolerance * abs(fd) + 1e-6 * E, (dE, fd, E)


@pytest.mark.parametrize("name, variant", [("microfacet", "beckmann"), ("roughplastic", "ggx"),
                                           ("principled", "ggx"), ("glphong", "phong")])
def test_families_are_affine_in_their_reflectances(name, variant):
    fam = fitting.family(name, variant)
    x = 25.0 if fam.parameter == "shininess" else 0.25
    rng = np.random.default_rng(3)
    p = {k: list(rng.uniform(0.1, 0.6, 3)) for k in fam.linear}
    f0, bases = fam.parts(x)
    want = np.zeros((len(GRID.view), 3)) if f0 is None else fitting.bsdf_values(f0, GRID)
    for (d, sub), k in zip(bases, fam.linear):
        b = fitting.bsdf_values(d, GRID) - (0.0 if sub is None else fitting.bsdf_values(sub, GRID))
        want = want + b * np.asarray(p[k])
    got = fitting.bsdf_values(fam.bsdf(p, x), GRID)
    np.testing.assert_allclose(got, want, rtol=2e-4, atol=1e-6 * np.abs(want).max())


@pytest.mark.parametrize("n", [300.0, 1000.0])
def test_closed_form_agrees_with_the_fit_for_blinn_and_beckmann_at_high_n(n):
    """Both lobes are narrow Gaussians in θh: cosⁿθh ≈ exp(−nθh²/2), Beckmann ≈
    exp(−θh²/α²)/cos⁴θh; what is left (G, 1/(cos θv cos θl), (n + 2) against n + 4) is
    about 2 %."""
    f = fit_gl_material([0.0] * 3, [1.0] * 3, n, "blinn", "microfacet", "beckmann")
    assert abs(f.value / f.closed_form - 1.0) < 0.03, (f.value, f.closed_form)
    assert f.closed_form == pytest.approx(math.sqrt(2.0 / (n + 2.0)))


def test_closed_form_disagrees_where_the_lobes_differ():
    # A Phong lobe (R·ωl)ⁿ: the angle to the mirror direction is ~2θh near normal
    # incidence, so it is a Blinn lobe of exponent ~4n: α ≈ √(2/(4n + 2)), half the closed form.
    for n in (20.0, 100.0):
        f = fit_gl_material([0.0] * 3, [1.0] * 3, n, "phong", "microfacet", "beckmann")
        assert 0.45 < f.value / f.closed_form < 0.65, (n, f.value, f.closed_form)
        assert f.residual_lobe < f.residual_lobe_closed_form - 0.1
    # Low n: far from the Gaussian limit.
    f = fit_gl_material([0.0] * 3, [1.0] * 3, 5.0, "blinn", "microfacet", "beckmann")
    assert abs(f.value / f.closed_form - 1.0) > 0.15, (f.value, f.closed_form)
    # The agreement improves with n (Blinn, Beckmann).
    ratios = [fit_gl_material([0.0] * 3, [1.0] * 3, n, "blinn", "microfacet", "beckmann").value / closed_form_alpha(n)
              for n in (20.0, 100.0, 300.0)]
    assert abs(ratios[0] - 1) > abs(ratios[1] - 1) > abs(ratios[2] - 1), ratios


def test_fit_to_gl_starts_from_the_inverse_closed_form():
    a = 0.3
    f = fit_to_gl({"type": "roughconductor", "material": "none", "distribution": "beckmann", "alpha": a}, "blinn",
                  alpha=a, grid=GRID)
    assert f.family == "glphong" and f.parameter == "shininess"
    assert f.closed_form == pytest.approx(2.0 / a ** 2 - 2.0)
    assert f.start == pytest.approx(f.closed_form)
    assert f.converged and 0.5 < f.value / f.closed_form < 2.0
    assert f.residual < f.residual_closed_form + 1e-9     # the fit is at least as good as its start


def test_fit_validation():
    with pytest.raises(ValueError, match="family"):
        fitting.family("lambert")
    with pytest.raises(ValueError, match="variant"):
        fitting.family("principled", "beckmann")
    with pytest.raises(ValueError, match="microfacet family"):
        fit_gl_material([0.5] * 3, [0.5] * 3, 10.0, "blinn", "glphong")


def small_scene(width=24):
    doc = load_scene("seed-example-2").document
    doc["camera"]["width"] = doc["camera"]["height"] = width
    return load_scene(doc)


def test_physical_tier_with_the_fitted_material(tmp_path):
    scene = small_scene()
    gl = reference.render(scene, tier="physical", spp=16, cache_dir=str(tmp_path), progress=False)
    fitted = reference.render(scene, tier="physical", spp=16, material="fitted", cache_dir=str(tmp_path),
                              progress=False)
    assert gl.key != fitted.key
    assert fitted.mapping["material"] == "fitted" and gl.mapping["material"] == "gl"
    m = fitted.mapping["materials"][0]["fitted"]
    assert m["family"] == "microfacet" and m["variant"] == "ggx" and m["bsdf"]["type"] == "blendbsdf"
    assert any("fitted GGX" in n for n in fitted.notes)
    lit = gl.variance > 0
    assert np.abs(fitted.image - gl.image)[lit].max() > 0.05        # a different highlight
    again = reference.render(scene, tier="physical", spp=16, material="fitted", cache_dir=str(tmp_path),
                             progress=False)
    assert again.cached and again.key == fitted.key
    with pytest.raises(ValueError, match="material"):
        reference.render(scene, tier="physical", spp=16, material="plastic", cache=False)
