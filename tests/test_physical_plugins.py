"""Tests of the physical tier's Mitsuba plugins (``reference/plugins/``: glphong.py, glspot.py).

- ``glphong``: Mitsuba's chi-square test of ``sample`` against ``pdf`` (and a check that
  the same harness rejects wrong densities), white-furnace albedos from ``sample()``
  weights against stratified uniform sampling of ``eval()`` and against a numpy
  quadrature, and ``eval``/``pdf`` against an independent numpy transcription of the
  formulas (0⁰ = 1 included).
- ``clamp_energy``.
- ``glspot``: ``sample_direction`` at reference points against ``gl_spot_profile``,
  ``sample_ray``'s cone sampling (chi-square) and flux, and renders with the ``direct``
  integrator against the analytic radiance of a lit plane.

Every tolerance is explained where it is used. All Mitsuba objects are created inside
the tests and dropped there: every live Emitter/BSDF instance is traced by later renders.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from localmodel._platform import dr, mi
from localmodel.lighting import cos_cutoff
from reference.plugins.glphong import clamp_energy
from reference.plugins.glspot import gl_spot_profile

chi2 = mi.chi2  # Mitsuba's chi-square harness (mitsuba/python/chi2.py); needs the variant set

TWO_PI = 2.0 * math.pi


# --------------------------------------------------------------------------------------
# Independent numpy model of glphong (float64), transcribed from the specification
# --------------------------------------------------------------------------------------

def np_pow0(x, s):
    """x**s for x ≥ 0 with 0⁰ = 1."""
    x = np.asarray(x, dtype=np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        p = np.where(x > 0, np.maximum(x, 1e-300) ** s, 1.0 if s == 0 else 0.0)
    return p


def np_glphong(wi, wo, diffuse, specular, s, lobe, two_sided=False):
    """(f·cosθo of shape (n, 3), mixture pdf of shape (n,)) for unit wi, wo of shape (n, 3)."""
    wi = np.array(wi, dtype=np.float64)
    wo = np.array(wo, dtype=np.float64)
    d = np.broadcast_to(np.asarray(diffuse, np.float64), (3,))
    sp = np.broadcast_to(np.asarray(specular, np.float64), (3,))
    if two_sided:
        back = wi[:, 2] < 0
        wi[back, 2] *= -1
        wo[back, 2] *= -1
    valid = (wi[:, 2] > 0) & (wo[:, 2] > 0)
    cos_o = wo[:, 2]
    with np.errstate(invalid="ignore", divide="ignore"):
        if lobe == "phong":
            refl = wi * np.array([-1.0, -1.0, 1.0])
            lobe_v = (s + 2) / TWO_PI * np_pow0(np.maximum(np.sum(refl * wo, 1), 0), s)
            axis = np.array([[0.0, 0.0, 1.0]]) if s == 0 else refl
            ca = np.sum(axis * wo, 1)
            lobe_pdf = np.where(ca > 0, (s + 1) / TWO_PI * np_pow0(ca, s), 0.0)
        else:
            h = wi + wo
            h /= np.linalg.norm(h, axis=1, keepdims=True)
            lobe_v = (s + 8) / (8 * math.pi) * np_pow0(np.maximum(h[:, 2], 0), s)
            lobe_pdf = (s + 1) / TWO_PI * np_pow0(np.maximum(h[:, 2], 0), s) / (4 * np.sum(wo * h, 1))
    md, ms = d.mean(), sp.mean()
    p_spec = ms / (md + ms) if md + ms > 0 else 0.0
    f = d[None, :] / math.pi + sp[None, :] * lobe_v[:, None]
    value = np.where(valid[:, None], f * cos_o[:, None], 0.0)
    pdf = np.where(valid, (1 - p_spec) * cos_o / math.pi + p_spec * lobe_pdf, 0.0)
    return value, pdf


def np_albedo(diffuse, specular, s, lobe, theta_deg, n=500):
    """Directional albedo ∫ f·cosθo dωo by the midpoint rule in (θo, φo) (float64).

    The BRDF is symmetric about the plane of incidence, so φo ∈ [0, π] is integrated and
    doubled. In θ (not cos θ) the cells stay ≈ 3e-3 rad wide at the pole, which resolves
    the s = 100 lobe (angular width ≈ 1/√s = 0.1 rad); the result matches the closed forms
    in ``test_numpy_albedo_matches_closed_forms`` to ≈ 4e-5 (s = 100), < 1e-6 for s ≤ 10.
    """
    th = (np.arange(n) + 0.5) * (math.pi / 2) / n
    ph = (np.arange(2 * n) + 0.5) * math.pi / (2 * n)
    T, F = np.meshgrid(th, ph, indexing="ij")
    wo = np.stack([np.sin(T) * np.cos(F), np.sin(T) * np.sin(F), np.cos(T)], -1).reshape(-1, 3)
    t = math.radians(theta_deg)
    wi = np.broadcast_to([math.sin(t), 0.0, math.cos(t)], wo.shape)
    value, _ = np_glphong(wi, wo, diffuse, specular, s, lobe)
    dA = (math.pi / 2 / n) * (math.pi / (2 * n)) * np.sin(T).reshape(-1)
    return 2.0 * float(np.sum(value[:, 0] * dA))


def blinn_albedo_normal_incidence(s):
    """Closed form of the (s+8)/(8π) Blinn lobe's albedo at normal incidence.

    With ωi = n, ωo = 2(n·h)h − n, cosθo = 2x² − 1 and dωo = 4x dωh for x = n·h, so
    A = (s+8)/(8π) ∫ x^s (2x² − 1) 4x · 2π dx over x ∈ [1/√2, 1].
    """
    def F(x):
        return 2 * x ** (s + 4) / (s + 4) - x ** (s + 2) / (s + 2)

    return (s + 8) * (F(1.0) - F(2 ** -0.5))


# --------------------------------------------------------------------------------------
# Mitsuba-side helpers
# --------------------------------------------------------------------------------------

def glphong(**props):
    return mi.load_dict({"type": "glphong", **props})


def wi_of(theta_deg):
    t = math.radians(theta_deg)
    return [math.sin(t), 0.0, math.cos(t)]


def surface_interaction(wi, n):
    si = dr.zeros(mi.SurfaceInteraction3f, n)
    si.wi = mi.Vector3f(*[np.full(n, c, np.float32) for c in wi]) if np.ndim(wi) == 1 \
        else mi.Vector3f(np.asarray(wi, np.float32).T)
    return si


def to_np(v):
    """A Dr.Jit 3-vector / colour as an (n, 3) float64 array, a Float as (n,)."""
    a = np.array(v, dtype=np.float64)
    return a.T if a.ndim == 2 else a


# --------------------------------------------------------------------------------------
# glphong: chi-square test of the sampling routine
# --------------------------------------------------------------------------------------

CHI2_CASES = [
    # (id, BSDF properties, incident angle θi in degrees)
    ("diffuse", {"diffuse": 0.7, "specular": 0.0}, 30.0),
    ("mixed-phong-s10", {"diffuse": 0.4, "specular": 0.5, "shininess": 10.0}, 45.0),
    ("mixed-blinn-s10", {"diffuse": 0.4, "specular": 0.5, "shininess": 10.0, "lobe": "blinn"}, 60.0),
    ("mixed-rgb-phong-s30", {"diffuse": [0.6, 0.1, 0.1], "specular": [0.1, 0.3, 0.5],
                                 "shininess": 30.0}, 20.0),
    ("phong-s0", {"diffuse": 0.0, "specular": 1.0, "shininess": 0.0}, 50.0),
    ("blinn-s0", {"diffuse": 0.0, "specular": 1.0, "shininess": 0.0, "lobe": "blinn"}, 50.0),
    ("two-sided-back", {"diffuse": 0.3, "specular": 0.6, "shininess": 20.0, "two_sided": True}, 140.0),
] + [
    (f"{lobe}-s{s:g}-th{th:g}", {"diffuse": 0.0, "specular": 1.0, "shininess": s, "lobe": lobe}, th)
    for lobe in ("phong", "blinn") for s in (1.0, 10.0, 100.0) for th in (0.0, 40.0, 75.0)
]

# Histogram resolution: SphericalDomain cells of 4π/(2·41²) ≈ 3.7e-3 sr; the narrowest
# lobe (s = 100, ≈ 2π/101 ≈ 0.06 sr) still covers ~17 cells, and 2e5 samples give the
# test the power to reject a 20 % error in s (test_chi2_rejects_wrong_pdf) in ~0.1 s.
CHI2_SAMPLES = 200_000
CHI2_RES = 101
CHI2_IRES = 10


def run_chi2(sample_func, pdf_func, sample_dim=3, test_count=1):
    test = chi2.ChiSquareTest(domain=chi2.SphericalDomain(), sample_func=sample_func,
                              pdf_func=pdf_func, sample_dim=sample_dim,
                              sample_count=CHI2_SAMPLES, res=CHI2_RES, ires=CHI2_IRES)
    # Significance 1 % for the whole family of tests (Šidák-corrected per test).
    ok = test.run(significance_level=0.01, test_count=test_count, quiet=True)
    return ok, test


@pytest.mark.parametrize("props, theta", [c[1:] for c in CHI2_CASES], ids=[c[0] for c in CHI2_CASES])
def test_chi2_sampling_matches_pdf(props, theta):
    sample_func, pdf_func = chi2.BSDFAdapter("glphong", {"type": "glphong", **props}, wi=wi_of(theta))
    ok, test = run_chi2(sample_func, pdf_func, test_count=len(CHI2_CASES))
    assert ok, test.messages


def test_chi2_rejects_wrong_pdf():
    """The harness above has the power to see a wrong density (so its passes mean something)."""
    wrong = [
        # sampling from s = 10, density claimed for s = 12
        ({"diffuse": 0.0, "specular": 1.0, "shininess": 10.0}, {"diffuse": 0.0, "specular": 1.0, "shininess": 12.0}, 40.0),
        # diffuse/lobe selection probability 0.5 sampled, 0.3 claimed
        ({"diffuse": 0.5, "specular": 0.5, "shininess": 20.0}, {"diffuse": 0.7, "specular": 0.3, "shininess": 20.0}, 30.0),
        # Blinn with s = 100 sampled, s = 80 claimed
        ({"diffuse": 0.0, "specular": 1.0, "shininess": 100.0, "lobe": "blinn"},
         {"diffuse": 0.0, "specular": 1.0, "shininess": 80.0, "lobe": "blinn"}, 60.0),
    ]
    for sampled, claimed, theta in wrong:
        sample_func, _ = chi2.BSDFAdapter("glphong", {"type": "glphong", **sampled}, wi=wi_of(theta))
        _, pdf_func = chi2.BSDFAdapter("glphong", {"type": "glphong", **claimed}, wi=wi_of(theta))
        ok, test = run_chi2(sample_func, pdf_func)
        assert not ok, f"wrong pdf accepted: sampled {sampled}, pdf of {claimed}\n{test.messages}"

    # Blinn's pdf without the 1/(4|ωo·h|) Jacobian of the half-vector mapping
    s, theta = 10.0, 30.0
    sample_func, _ = chi2.BSDFAdapter(
        "glphong", {"type": "glphong", "diffuse": 0.0, "specular": 1.0, "shininess": s, "lobe": "blinn"},
        wi=wi_of(theta))
    wi = mi.Vector3f(wi_of(theta))

    def pdf_no_jacobian(wo):
        h = dr.normalize(wi + wo)
        return dr.select((wo.z > 0) & (h.z > 0), (s + 1) / TWO_PI * dr.power(dr.maximum(h.z, 1e-30), s), 0.0)

    ok, test = run_chi2(sample_func, pdf_no_jacobian)
    assert not ok, test.messages


# --------------------------------------------------------------------------------------
# glphong: eval and pdf against the numpy model
# --------------------------------------------------------------------------------------

def random_unit(rng, n):
    v = rng.normal(size=(n, 3))
    return v / np.linalg.norm(v, axis=1, keepdims=True)


@pytest.mark.parametrize("lobe", ["phong", "blinn"])
@pytest.mark.parametrize("s", [0.0, 1.0, 10.0, 100.0])
@pytest.mark.parametrize("two_sided", [False, True])
def test_eval_pdf_match_numpy(lobe, s, two_sided):
    rng = np.random.default_rng(int(s) * 7 + (lobe == "blinn") * 3 + two_sided)
    n = 4096
    # Directions on the whole sphere (so one-sided zeros and two-sided mirroring are hit),
    # rounded to float32 first so both sides see the same inputs.
    wi = random_unit(rng, n).astype(np.float32).astype(np.float64)
    wo = random_unit(rng, n).astype(np.float32).astype(np.float64)
    # A few exact cases: R·ωo = 0 (0⁰ at s = 0), ωo = R, grazing ωi, normal incidence.
    a = np.float32(math.sqrt(0.5))
    extra_wi = np.array([[a, 0, a], [a, 0, a], [0, 0, 1], [0.6, 0, 0.8], [0, 0.8, 0.6]], np.float64)
    extra_wo = np.array([[a, 0, a], [-a, 0, a], [0, 0, 1], [0, 0.6, 0.8], [0, -0.8, 0.6]], np.float64)
    wi = np.vstack([wi, extra_wi])
    wo = np.vstack([wo, extra_wo])
    n = len(wi)
    diffuse, specular = [0.2, 0.35, 0.5], [0.6, 0.4, 0.1]
    bsdf = glphong(diffuse=diffuse, specular=specular, shininess=s, lobe=lobe, two_sided=two_sided)
    si = surface_interaction(wi, n)
    wo_j = mi.Vector3f(wo.astype(np.float32).T)
    ctx = mi.BSDFContext()
    value = to_np(bsdf.eval(ctx, si, wo_j))
    pdf = to_np(bsdf.pdf(ctx, si, wo_j))
    value2, pdf2 = (to_np(x) for x in bsdf.eval_pdf(ctx, si, wo_j))
    ref_value, ref_pdf = np_glphong(wi, wo, diffuse, specular, s, lobe, two_sided)

    assert np.all(np.isfinite(value)) and np.all(np.isfinite(pdf)), "NaN/inf in eval or pdf"
    # eval_pdf is the same computation as eval and pdf: identical to float32 rounding.
    np.testing.assert_allclose(value2, value, rtol=1e-6, atol=0)
    np.testing.assert_allclose(pdf2, pdf, rtol=1e-6, atol=0)
    # float32 against float64: the inputs are identical, the dot products and the power
    # differ by rounding: relative error ≲ s·(a few ulp) ≈ 1e-5 at s = 100, plus Dr.Jit's
    # exp2/log2 approximations (≈ 1e-6 relative). rtol 1e-4 leaves a margin; atol 1e-6 (of
    # values up to ~16 at s = 100) covers lanes where the power underflows to ≈ 0.
    np.testing.assert_allclose(value, ref_value, rtol=1e-4, atol=1e-6)
    np.testing.assert_allclose(pdf, ref_pdf, rtol=1e-4, atol=1e-6)
    # Sanity: the configuration is not trivially zero, and zeros are where they belong.
    assert np.count_nonzero(value[:, 0]) > n // 8
    if not two_sided:
        assert np.all(value[(wi[:, 2] <= 0) | (wo[:, 2] <= 0)] == 0)
    if s == 0:
        # 0⁰ = 1: the lobe is ρs/π wherever both directions are above the surface
        # (including R·ωo ≤ 0, e.g. the first extra case), whatever the lobe type.
        up = (wi[:, 2] > 0) & (wo[:, 2] > 0)
        expected = (np.array(diffuse) + np.array(specular)) / math.pi * wo[up, 2:3]
        np.testing.assert_allclose(value[up], expected, rtol=1e-5)


def test_eval_zero_reflectance_and_flags():
    b1 = glphong(diffuse=0.5, specular=0.5, shininess=5.0)
    b2 = glphong(diffuse=0.5, specular=0.5, shininess=5.0, two_sided=True)
    F = mi.BSDFFlags
    assert b1.flags() == int(F.DiffuseReflection | F.GlossyReflection | F.FrontSide)
    assert b2.flags() == int(F.DiffuseReflection | F.GlossyReflection | F.FrontSide | F.BackSide)
    b0 = glphong(diffuse=0.0, specular=0.0)
    si = surface_interaction(wi_of(30.0), 4)
    wo = mi.Vector3f(0.1, 0.2, 0.97)
    assert np.all(to_np(b0.eval(mi.BSDFContext(), si, wo)) == 0)
    bs, w = b0.sample(mi.BSDFContext(), si, mi.Float(0.3), mi.Point2f(0.4, 0.6))
    assert np.all(to_np(w) == 0) and np.all(np.isfinite(to_np(bs.pdf)))
    with pytest.raises(RuntimeError, match="lobe"):
        glphong(lobe="cook-torrance")
    with pytest.raises(RuntimeError, match="shininess"):
        glphong(shininess=-1.0)


def test_component_selection_by_context():
    """BSDFContext component masks: diffuse only / lobe only evaluate and sample one part."""
    diffuse, specular, s = [0.3] * 3, [0.6] * 3, 10.0
    bsdf = glphong(diffuse=diffuse, specular=specular, shininess=s)
    rng = np.random.default_rng(5)
    wo = random_unit(rng, 512)
    wo[:, 2] = np.abs(wo[:, 2])
    wi = np.broadcast_to(wi_of(35.0), wo.shape)
    si = surface_interaction(wi_of(35.0), len(wo))
    wo_j = mi.Vector3f(wo.astype(np.float32).T)
    for component, ref_d, ref_s in ((0, diffuse, [0.0] * 3), (1, [0.0] * 3, specular)):
        ctx = mi.BSDFContext()
        ctx.component = component
        value, pdf = (to_np(x) for x in bsdf.eval_pdf(ctx, si, wo_j))
        ref_value, ref_pdf = np_glphong(wi, wo.astype(np.float32), ref_d, ref_s, s, "phong")
        np.testing.assert_allclose(value, ref_value, rtol=1e-4, atol=1e-6)  # as in test_eval_pdf_match_numpy
        np.testing.assert_allclose(pdf, ref_pdf, rtol=1e-4, atol=1e-6)
        bs, _ = bsdf.sample(ctx, si, mi.Float(np.linspace(0, 0.999, len(wo))), mi.Point2f(0.3, 0.7))
        assert np.all(to_np(bs.sampled_component) == component)


# --------------------------------------------------------------------------------------
# glphong: white furnace
# --------------------------------------------------------------------------------------

# Measured: the (s+8)/(8π) Blinn lobe reflects more than it receives near normal
# incidence. Closed form at θi = 0: 1.07500 at s = 8, 1.07478 at s = 10, maximum 1.07520
# at s ≈ 8.76; 1.0243 at s = 1 and 1.0181 at s = 100; ≤ 1 beyond θi ≈ 20° (s = 10). The
# normalised Phong lobe's albedo is ≤ 1 everywhere, = 1 at normal incidence.
BLINN_MAX_ALBEDO = 1.07520

FURNACE_CASES = [
    (rd, 1.0 - rd, s, lobe, th)
    for lobe in ("phong", "blinn")
    for s in (0.0, 1.0, 8.76, 100.0)
    for th in (0.0, 45.0, 80.0)
    for rd in (0.0,)
] + [
    (rd, 1.0 - rd, 10.0, lobe, th)
    for lobe in ("phong", "blinn") for rd in (0.5, 0.8) for th in (0.0, 60.0)
]

N_IS = 1 << 18        # importance-sampled estimate
N_STRATA = 384        # uniform estimate: 384² jittered strata of the hemisphere


def albedo_by_sampling(bsdf, theta, seed=1):
    """Mean of sample() weights (channel 0) and its standard error."""
    sampler = mi.load_dict({"type": "independent"})
    sampler.seed(seed, N_IS)
    si = surface_interaction(wi_of(theta), N_IS)
    _, w = bsdf.sample(mi.BSDFContext(), si, sampler.next_1d(), sampler.next_2d())
    w = np.array(w.x, dtype=np.float64)
    return w.mean(), w.std() / math.sqrt(len(w)), w


def albedo_by_uniform_eval(bsdf, theta, seed=2):
    """2π · mean of eval() at stratified, jittered uniform directions on the hemisphere."""
    m = N_STRATA
    rng = np.random.default_rng(seed)
    i, j = np.meshgrid(np.arange(m), np.arange(m), indexing="ij")
    u = ((i.ravel() + rng.random(m * m)) / m, (j.ravel() + rng.random(m * m)) / m)
    wo = mi.warp.square_to_uniform_hemisphere(mi.Point2f(u[0].astype(np.float32), u[1].astype(np.float32)))
    si = surface_interaction(wi_of(theta), m * m)
    value = np.array(bsdf.eval(mi.BSDFContext(), si, wo).x, dtype=np.float64)
    return TWO_PI * value.mean()


def test_numpy_albedo_matches_closed_forms():
    """The quadrature used as a reference below, against closed forms.

    Tolerance 1e-4: the midpoint rule's error is ≈ 4e-5 for the s = 100 lobe at the pole
    (< 1e-6 for s ≤ 10); that is below the white-furnace tolerance (≥ 1e-4) it feeds.
    """
    for s in (0.0, 1.0, 8.76, 10.0, 100.0):
        # Normalised Phong at normal incidence: albedo = ρs exactly.
        assert abs(np_albedo(0.0, 1.0, s, "phong", 0.0) - 1.0) < 1e-4
        assert abs(np_albedo(0.0, 1.0, s, "blinn", 0.0) - blinn_albedo_normal_incidence(s)) < 1e-4
    assert abs(blinn_albedo_normal_incidence(8.76) - BLINN_MAX_ALBEDO) < 1e-5
    # s = 0: constant ρ/π lobe (0⁰ = 1) → albedo 1 at every angle.
    for lobe in ("phong", "blinn"):
        assert abs(np_albedo(0.0, 1.0, 0.0, lobe, 70.0) - 1.0) < 1e-5


@pytest.mark.parametrize("rd, rs, s, lobe, theta", FURNACE_CASES,
                         ids=[f"{c[3]}-rd{c[0]:g}-s{c[2]:g}-th{c[4]:g}" for c in FURNACE_CASES])
def test_white_furnace(rd, rs, s, lobe, theta):
    bsdf = glphong(diffuse=rd, specular=rs, shininess=s, lobe=lobe)
    est, stderr, _ = albedo_by_sampling(bsdf, theta)
    est_uniform = albedo_by_uniform_eval(bsdf, theta)
    ref = np_albedo(rd, rs, s, lobe, theta)

    # Importance-sampled estimate vs the quadrature: 5 standard errors (a false failure
    # has probability ~6e-7 per case) plus 1e-4 for the float32 weights and quadrature.
    mc_tol = 5 * stderr + 1e-4
    assert abs(est - ref) <= mc_tol, (est, ref, stderr)
    # The two Mitsuba-side estimates (sample() weights vs uniformly sampled eval()) agree.
    # The stratified estimate's error is ~ the variation of the integrand within one of
    # 384² strata: measured ≤ 1e-3 (the s = 100 lobe at the pole), mostly < 1e-4; 3e-3 allowed.
    assert abs(est - est_uniform) <= mc_tol + 3e-3, (est, est_uniform)

    if lobe == "phong":
        # Energy conservation of the normalised Phong BSDF with ρd + ρs = 1.
        assert est <= 1.0 + mc_tol, est
    else:
        # (s+8)/(8π) is not energy-conserving: documented maximum, see BLINN_MAX_ALBEDO.
        assert est <= BLINN_MAX_ALBEDO + mc_tol, est
        if theta == 0.0 and rd == 0.0 and s in (1.0, 8.76, 100.0):
            assert ref > 1.0 + 0.01, ref  # the excess is real (and documented) here


def test_white_furnace_blinn_excess_is_the_documented_maximum():
    bsdf = glphong(diffuse=0.0, specular=1.0, shininess=8.76, lobe="blinn")
    est, stderr, _ = albedo_by_sampling(bsdf, 0.0, seed=11)
    # Same 5σ + float32 tolerance as test_white_furnace.
    assert abs(est - BLINN_MAX_ALBEDO) <= 5 * stderr + 1e-4, (est, stderr)


@pytest.mark.parametrize("theta", [0.0, 30.0, 60.0, 85.0])
def test_white_furnace_pure_diffuse(theta):
    rd = 0.73
    bsdf = glphong(diffuse=rd, specular=0.0, shininess=10.0)
    est, _, w = albedo_by_sampling(bsdf, theta)
    # Cosine-weighted sampling of a Lambertian: every weight is ρd (zero variance), up to
    # float32 rounding of cosθ/π against the pdf cosθ/π (≈ 1e-7 relative).
    np.testing.assert_allclose(w, rd, rtol=1e-5)
    assert abs(est - rd) < 1e-5
    assert abs(albedo_by_uniform_eval(bsdf, theta) - rd) < 1e-4  # smooth integrand: stratification error ≪ 1e-4


# --------------------------------------------------------------------------------------
# clamp_energy
# --------------------------------------------------------------------------------------

def test_clamp_energy():
    d, s, k = clamp_energy([0.2, 0.3, 0.4], [0.1, 0.1, 0.1])
    assert k == 1.0
    np.testing.assert_array_equal(d, [0.2, 0.3, 0.4])
    np.testing.assert_array_equal(s, [0.1, 0.1, 0.1])

    d, s, k = clamp_energy([0.8, 0.8, 0.8], [1.0, 0.5, 0.2])
    assert k == pytest.approx(1.8)
    np.testing.assert_allclose(d + s, [1.0, 1.3 / 1.8, 1.0 / 1.8])
    np.testing.assert_allclose(d / s, np.array([0.8, 0.8, 0.8]) / [1.0, 0.5, 0.2])  # ratio kept
    assert np.max(d + s) == pytest.approx(1.0)

    d, s, k = clamp_energy([1.0, 1.0, 1.0], [0.0, 0.0, 0.0])  # exactly 1: unchanged
    assert k == 1.0 and np.all(d == 1.0)
    d, s, k = clamp_energy([0.0, 0.0, 0.0], [0.0, 0.0, 0.0])
    assert k == 1.0 and np.all(d == 0) and np.all(s == 0)
    with pytest.raises(ValueError):
        clamp_energy([-0.1, 0, 0], [0, 0, 0])


# --------------------------------------------------------------------------------------
# glspot
# --------------------------------------------------------------------------------------

def glspot(**props):
    return mi.load_dict({"type": "glspot", **props})


def test_gl_spot_profile_numpy():
    c = np.array([1.0, 0.9, 0.5, 0.1, 0.0, -0.5])
    np.testing.assert_allclose(gl_spot_profile(c, 90.0, 2.0), [1.0, 0.81, 0.25, 0.01, 0.0, 0.0])
    # Exponent 0: a hard cone. GL 2.1 §2.14.1 lights the boundary (cosα ≥ cos(cutoff)), and
    # cos(90°) is exactly 0 (localmodel.lighting.cos_cutoff), so cosα = 0 is lit with 0⁰ = 1.
    np.testing.assert_array_equal(gl_spot_profile(c, 90.0, 0.0), [1, 1, 1, 1, 1, 0])
    # The test is cosα ≥ cos(cutoff), inclusive (an exact edge: test_spot_sample_direction's
    # edge-e128 case); either side of a 60° cone's edge.
    np.testing.assert_array_equal(gl_spot_profile([0.5 + 1e-9, 0.5 - 1e-9], 60.0, 0.0), [1, 0])
    # Narrower than 1°: the same test on 1 − cosα; a 0.5° cone holds 0.4° and not 0.6°.
    np.testing.assert_array_equal(gl_spot_profile(np.cos(np.radians([0.4, 0.6])), 0.5, 0.0), [1, 0])
    assert gl_spot_profile(0.8, EDGE_DEG, 0.0) == 1.0
    np.testing.assert_array_equal(gl_spot_profile(c, 0.0, 3.0), [1, 0, 0, 0, 0, 0])
    np.testing.assert_allclose(gl_spot_profile(0.8, EDGE_DEG, 128.0), 0.8 ** 128)


# A point x lit from p: x − p = (1.5, 0, −2) is exact in float32, |x − p| = 2.5, and
# cosα = 0.8 exactly in both float32 and float64 against the axis (0, 0, −1). The cone's
# cos(cutoff) is localmodel.lighting.cos_cutoff's sin(90° − cutoff): for the double just
# above degrees(acos(0.8)) it is 0.8 − 1 ulp, which rounds to float32's 0.8, so x is
# exactly on the edge in float32 and 1 ulp inside in float64: lit in both.
EDGE_DEG = float(np.nextafter(math.degrees(math.acos(0.8)), math.inf))
assert cos_cutoff(EDGE_DEG) < 0.8 and np.float32(cos_cutoff(EDGE_DEG)) == np.float32(0.8)

SPOT_CASES = [
    # (id, position, direction, cutoff, exponent, points x)
    ("inside", (0.5, -1.0, 3.0), (0.1, 0.2, -1.0), 30.0, 5.0,
     [(0.5, -1.0, 0.0), (1.0, -0.5, 0.5), (0.2, -1.3, 1.0)]),
    ("edge-e128", (1.0, 2.0, 3.0), (0.0, 0.0, -1.0), EDGE_DEG, 128.0,
     [(2.5, 2.0, 1.0), (1.0, 2.0, 0.0), (2.6, 2.0, 1.0), (2.4, 2.0, 1.0)]),
    ("outside", (0.0, 0.0, 2.0), (0.0, 0.0, -1.0), 20.0, 2.0,
     [(1.5, 0.0, 0.0), (0.0, 3.0, 1.0), (0.0, 0.0, 5.0), (0.3, 0.0, 0.0)]),
    ("cutoff90", (0.0, 0.0, 1.0), (0.0, 0.0, -1.0), 90.0, 1.0,
     [(3.0, 0.0, 0.9), (3.0, 0.0, 1.0), (3.0, 0.0, 1.1), (0.0, 0.0, -2.0), (0.5, 0.5, 0.0)]),
    # (3, 0, 1) is on the cone's boundary, cosα = 0 exactly: lit (GL 2.1 §2.14.1, 0⁰ = 1).
    ("cutoff90-e0", (0.0, 0.0, 1.0), (0.0, 0.0, -1.0), 90.0, 0.0,
     [(3.0, 0.0, 0.9), (3.0, 0.0, 1.0), (3.0, 0.0, 1.1), (0.0, 0.0, -2.0)]),
    # 1e-4 rad off the axis: float32's cosα rounds to 1, the narrow-cone test still sees it.
    ("cutoff0", (0.0, 0.0, 2.0), (0.0, 0.0, -1.0), 0.0, 10.0,
     [(0.0, 0.0, 0.0), (0.0, 0.0, -3.0), (0.01, 0.0, 0.0), (2e-4, 0.0, 0.0)]),
    ("cutoff0.5", (0.0, 0.0, 2.0), (0.0, 0.0, -1.0), 0.5, 2.0,
     [(0.0, 0.0, 0.0), (2.0 * math.tan(math.radians(0.4)), 0.0, 0.0), (2.0 * math.tan(math.radians(0.6)), 0.0, 0.0)]),
    ("exponent0", (0.3, 0.3, 2.0), (0.0, 0.0, -1.0), 45.0, 0.0,
     [(0.3, 0.3, 0.0), (1.0, 0.3, 0.0), (2.5, 0.3, 0.0)]),
]


@pytest.mark.parametrize("position, direction, cutoff, exponent, points",
                         [c[1:] for c in SPOT_CASES], ids=[c[0] for c in SPOT_CASES])
def test_spot_sample_direction(position, direction, cutoff, exponent, points):
    intensity = np.array([2.0, 1.0, 0.5])
    em = glspot(position=position, direction=direction, cutoff=cutoff, exponent=exponent,
                intensity=intensity.tolist())
    x = np.array(points, dtype=np.float64)
    n = len(x)
    it = dr.zeros(mi.Interaction3f, n)
    it.p = mi.Point3f(x.astype(np.float32).T)
    it.time = 0.25
    ds, w = em.sample_direction(it, mi.Point2f(0.3, 0.6))

    p = np.array(position, np.float64)
    sdir = np.array(direction, np.float64) / np.linalg.norm(direction)
    to_light = p - x
    dist = np.linalg.norm(to_light, axis=1)
    d = to_light / dist[:, None]
    cos_alpha = np.sum(-d * sdir, axis=1)
    spot = gl_spot_profile(cos_alpha, cutoff, exponent)
    ref_w = intensity[None, :] * (spot / dist ** 2)[:, None]

    # Geometry in float32 against float64: a few ulp (rtol 1e-6, atol 1e-6 for the zero
    # components of unit vectors).
    np.testing.assert_allclose(to_np(ds.d), d, rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(to_np(ds.dist), dist, rtol=1e-6)
    np.testing.assert_allclose(np.broadcast_to(to_np(ds.p), (n, 3)), np.broadcast_to(p, (n, 3)), rtol=1e-7)
    assert np.all(to_np(ds.pdf) == 1.0) and np.all(np.array(ds.delta))
    np.testing.assert_allclose(to_np(ds.time), 0.25)
    assert np.all(np.array(ds.emitter == mi.EmitterPtr(em)))
    # Weights: float32 cosα has ≈ 1e-7 relative error, amplified e-fold by cosᵉα; rtol
    # 2e-5 covers e = 128 (≈ 1.3e-5) and is far below any modelling error (a missing 1/d²
    # or a clamp at the wrong side is ≥ 10 %). Exact zeros must be exact zeros.
    np.testing.assert_allclose(to_np(w), ref_w, rtol=2e-5, atol=0)
    assert np.array_equal(to_np(w)[:, 0] == 0, spot == 0), "lit/dark decision differs"
    # eval_direction is the same intensity: I·spot/d² (used by light-tracing connections).
    np.testing.assert_allclose(to_np(em.eval_direction(it, ds)), ref_w, rtol=2e-5, atol=0)


def test_spot_cases_cover_the_edges():
    """The cases above hit each branch: on-edge lit (tiny but non-zero), on-axis at cutoff 0, ..."""
    assert gl_spot_profile(0.8, EDGE_DEG, 128.0) == pytest.approx(0.8 ** 128, rel=1e-12)
    assert 0.8 ** 128 > 1e-13  # well inside float32's normal range: not flushed to zero
    assert gl_spot_profile(1.0, 0.0, 10.0) == 1.0
    assert gl_spot_profile(math.cos(math.radians(89.0)), 90.0, 0.0) == 1.0
    assert gl_spot_profile(0.0, 90.0, 0.0) == 1.0     # the boundary of a 90° cone is lit (0⁰ = 1)...
    assert gl_spot_profile(0.0, 90.0, 1.0) == 0.0     # ...with 0^e = 0 for e > 0
    assert gl_spot_profile(-1e-12, 90.0, 0.0) == 0.0  # and just behind it is dark


def test_spot_interface_and_validation():
    em = glspot(position=[0, 0, 1], cutoff=30.0)
    assert em.flags() == int(mi.EmitterFlags.DeltaPosition)
    si = dr.zeros(mi.SurfaceInteraction3f, 3)
    assert np.all(to_np(em.eval(si)) == 0)
    it = dr.zeros(mi.Interaction3f, 3)
    ds, _ = em.sample_direction(it, mi.Point2f(0.5, 0.5))
    assert np.all(to_np(em.pdf_direction(it, ds)) == 0)
    ps, w = em.sample_position(mi.Float(0.0), mi.Point2f(0.5, 0.5))
    np.testing.assert_allclose(to_np(ps.p)[0], [0, 0, 1])
    assert np.all(np.array(ps.delta)) and np.all(to_np(w) == 1)
    bbox = em.bbox()
    assert list(bbox.min) == [0, 0, 1] and list(bbox.max) == [0, 0, 1]
    # A Python exception in a plugin's constructor reaches load_dict's caller as a
    # RuntimeError carrying the original message.
    for bad, word in (({"cutoff": 120.0}, "cutoff"), ({"cutoff": -1.0}, "cutoff"),
                      ({"exponent": -2.0}, "exponent"), ({"direction": [0, 0, 0]}, "direction")):
        with pytest.raises(RuntimeError, match=word):
            glspot(**bad)


@pytest.mark.parametrize("cutoff, exponent", [(30.0, 0.0), (60.0, 20.0), (90.0, 3.0)])
def test_spot_sample_ray(cutoff, exponent):
    """sample_ray: directions ∝ cosᵉα on the cone (chi-square), weight = the spot's flux."""
    direction = np.array([0.3, -0.2, -1.0])
    direction /= np.linalg.norm(direction)
    intensity = [1.0, 2.0, 3.0]
    em = glspot(position=[0.1, 0.2, 0.3], direction=direction.tolist(), cutoff=cutoff,
                exponent=exponent, intensity=intensity)
    axis = mi.Vector3f(direction)
    c = math.cos(math.radians(cutoff))
    e = exponent
    norm = (e + 1) / (TWO_PI * (1 - max(c, 0.0) ** (e + 1)))

    def sample_func(u):
        ray, _ = em.sample_ray(mi.Float(0.0), mi.Float(0.5), mi.Point2f(u.x, u.y), mi.Point2f(0.5, 0.5))
        return ray.d

    def pdf_func(d):
        ca = dr.dot(d, axis)
        return dr.select(ca >= c, norm * dr.power(dr.maximum(ca, 1e-30), e), 0.0)

    ok, test = run_chi2(sample_func, pdf_func, sample_dim=2, test_count=3)
    assert ok, test.messages

    ray, w = em.sample_ray(mi.Float(0.0), mi.Float(0.5), mi.Point2f(0.25, 0.75), mi.Point2f(0.5, 0.5))
    np.testing.assert_allclose(to_np(ray.o)[0], [0.1, 0.2, 0.3], rtol=1e-6)
    # Flux of the spot: ∫ I·spot dω over the sphere, by a fine midpoint rule in α (numpy).
    alpha = (np.arange(200_000) + 0.5) * (math.pi / 200_000)
    flux = TWO_PI * np.sum(gl_spot_profile(np.cos(alpha), cutoff, e) * np.sin(alpha)) * (math.pi / 200_000)
    # 1e-4: the midpoint rule's error at the cone's discontinuous edge (≈ step/2 · spot·sin).
    np.testing.assert_allclose(to_np(w)[0], np.array(intensity) * flux, rtol=1e-4)


# --------------------------------------------------------------------------------------
# glspot + glphong in Mitsuba's direct integrator
# --------------------------------------------------------------------------------------

SPOT = {"position": [0.4, -0.3, 2.0], "direction": [0.25, 0.1, -1.0], "cutoff": 35.0, "exponent": 8.0,
            "intensity": [1.0, 2.0, 3.0]}


def plane_scene(bsdf, width=24, spot=SPOT):
    """A 6×6 plane z = 0 (normal +z) lit only by ``spot``, seen by an orthographic camera looking
    straight down onto [-2, 2]² and sampling every pixel once at its centre."""
    return mi.load_dict({
        "type": "scene",
        "integrator": {"type": "direct"},
        "sensor": {
            "type": "orthographic",
            "to_world": mi.ScalarTransform4f().look_at(origin=[0, 0, 5], target=[0, 0, 0], up=[0, 1, 0])
            @ mi.ScalarTransform4f().scale([2, 2, 1]),
            "film": {"type": "hdrfilm", "width": width, "height": width, "pixel_format": "rgb",
                     "rfilter": {"type": "box"}},
            "sampler": {"type": "stratified", "sample_count": 1, "jitter": False},
        },
        "plane": {"type": "rectangle", "to_world": mi.ScalarTransform4f().scale([3, 3, 1]), "bsdf": bsdf},
        "spot": {"type": "glspot", **spot},
    })


def analytic_radiance(x, diffuse, specular=0.0, shininess=0.0, lobe="phong", spot=SPOT):
    """Radiance towards +z from points x (n, 3) on the plane z = 0, lit by ``spot`` (numpy).

    Also returns cosα at each point (for excluding points on the cone's edge)."""
    p = np.array(spot["position"])
    sdir = np.array(spot["direction"]) / np.linalg.norm(spot["direction"])
    to_light = p - x
    dist = np.linalg.norm(to_light, axis=1)
    L = to_light / dist[:, None]
    cos_alpha = np.sum(-L * sdir, axis=1)
    profile = gl_spot_profile(cos_alpha, spot["cutoff"], spot["exponent"])
    E = (profile * L[:, 2] / dist ** 2)[:, None] * np.array(spot["intensity"])[None, :]  # irradiance
    V = np.broadcast_to([0.0, 0.0, 1.0], x.shape)
    f_cos, _ = np_glphong(L, V, diffuse, specular, shininess, lobe)  # f·cosθo with θo = 0
    return f_cos * E, cos_alpha


def pixel_centres_on_plane(scene, width):
    """World points z = 0 seen at the pixel centres, in film order (row-major).

    From the sensor itself (the camera model is Mitsuba's, not under test); the rays must
    be straight down."""
    sensor = scene.sensors()[0]
    jj, ii = np.meshgrid(np.arange(width), np.arange(width), indexing="ij")  # row, column
    pos = mi.Point2f(((ii.ravel() + 0.5) / width).astype(np.float32), ((jj.ravel() + 0.5) / width).astype(np.float32))
    rays, _ = sensor.sample_ray(mi.Float(0.0), mi.Float(0.5), pos, mi.Point2f(0.5, 0.5))
    o, d = to_np(rays.o), to_np(rays.d)
    np.testing.assert_allclose(d, np.broadcast_to([0, 0, -1], d.shape), atol=1e-6)
    return o + d * (o[:, 2:3] / -d[:, 2:3])


@pytest.mark.parametrize("bsdf, params", [
    ({"type": "diffuse", "reflectance": {"type": "rgb", "value": 0.6}}, {"diffuse": 0.6}),
    ({"type": "glphong", "diffuse": 0.6}, {"diffuse": 0.6}),
    ({"type": "glphong", "diffuse": [0.5, 0.3, 0.2], "specular": 0.4, "shininess": 20.0, "lobe": "blinn"},
     {"diffuse": [0.5, 0.3, 0.2], "specular": 0.4, "shininess": 20.0, "lobe": "blinn"}),
], ids=["mitsuba-diffuse", "glphong-diffuse", "glphong-blinn"])
def test_render_direct_plane(bsdf, params):
    width = 24
    scene = plane_scene(bsdf, width)
    img = np.array(mi.render(scene), dtype=np.float64).reshape(-1, 3)

    x = pixel_centres_on_plane(scene, width)
    ref, cos_alpha = analytic_radiance(x, **params)

    # Pixels whose centre is within 1e-5 of the cone's edge in cosα could be decided
    # differently in float32 and float64: none of them may count (there is normally none).
    keep = np.abs(cos_alpha - math.cos(math.radians(SPOT["cutoff"]))) > 1e-5
    assert np.count_nonzero(ref[keep, 0] > 0) > width * width // 8, "the spot should light the view"
    assert np.count_nonzero(ref[keep, 0] == 0) > width, "the cone's edge should be in view"
    # The delta light makes `direct` noiseless: only float32 rounding remains (ray/plane
    # intersection, normalisations, cos⁸α and (n·h)^20 amplifying ≈ 1e-7 errors ~10–20×):
    # rtol 1e-4 (a wrong π, cosine or 1/d² is ≥ 10 %), and outside the cone exact zeros.
    np.testing.assert_allclose(img[keep], ref[keep], rtol=1e-4, atol=1e-7)
    assert np.all(img[keep & (ref[:, 0] == 0)] == 0)


def test_render_after_parameter_update():
    """traverse(): BSDF and emitter parameters edited through SceneParameters take effect
    (twice, so the references SceneParameters keeps stay live; direction renormalised)."""
    width = 12
    scene = plane_scene({"type": "glphong", "diffuse": 0.6, "specular": 0.2, "shininess": 5.0}, width)
    params = mi.traverse(scene)
    x = pixel_centres_on_plane(scene, width)
    for k, (diffuse, edit) in enumerate([
        (0.3, {"intensity": [2.0, 4.0, 6.0], "position": [0.2, -0.1, 1.5], "direction": [0.5, 0.2, -2.0],
               "exponent": 3.0}),
        (0.45, {"intensity": [1.0, 1.0, 1.0], "position": [-0.3, 0.2, 2.5], "direction": [-0.2, 0.0, -3.0],
                "exponent": 12.0}),
    ]):
        params["plane.bsdf.diffuse"] = mi.Color3f(diffuse)
        params["spot.intensity"] = mi.Color3f(edit["intensity"])
        params["spot.position"] = mi.Point3f(edit["position"])
        params["spot.direction"] = mi.Vector3f(edit["direction"])
        params["spot.exponent"] = mi.Float(edit["exponent"])
        params.update()
        img = np.array(mi.render(scene), dtype=np.float64).reshape(-1, 3)
        spot = {**SPOT, **edit}
        ref, cos_alpha = analytic_radiance(x, diffuse=diffuse, specular=0.2, shininess=5.0, spot=spot)
        keep = np.abs(cos_alpha - math.cos(math.radians(spot["cutoff"]))) > 1e-5  # as in test_render_direct_plane
        assert np.count_nonzero(ref[keep, 0] > 0) > width, k
        # Same float32 rounding budget as test_render_direct_plane.
        np.testing.assert_allclose(img[keep], ref[keep], rtol=1e-4, atol=1e-7)


# --------------------------------------------------------------------------------------
# glpath: the same light transport as Mitsuba's own path and direct integrators
# --------------------------------------------------------------------------------------

def glpath_test_scene(integrator, for_glpath, width=24):
    """A glossy sphere on a diffuse floor (interreflection), beside a small emissive panel,
    under a point light, a glspot and a directional light, in a uniform environment
    reached by BSDF sampling alone. ``glpath`` samples the delta lights itself, so in its
    scene they have sampling weight 0 and the scene's emitter sampling picks the panel."""
    w = 0.0 if for_glpath else 1.0
    T = mi.ScalarTransform4f
    return mi.load_dict({
        "type": "scene",
        "integrator": integrator,
        "sensor": {"type": "perspective", "fov": 40.0,
                   "to_world": T().look_at(origin=[0, 1.2, 4.5], target=[0, 0.2, 0], up=[0, 1, 0]),
                   "film": {"type": "hdrfilm", "width": width, "height": width, "pixel_format": "rgb",
                            "rfilter": {"type": "box"}},
                   "sampler": {"type": "independent"}},
        "ball": {"type": "sphere", "center": [0.0, 0.5, 0.0], "radius": 0.5,
                 "bsdf": {"type": "glphong", "diffuse": [0.5, 0.3, 0.2], "specular": 0.4, "shininess": 20.0}},
        "floor": {"type": "rectangle", "to_world": T().rotate([1, 0, 0], -90) @ T().scale(3.0),
                  "bsdf": {"type": "diffuse", "reflectance": {"type": "rgb", "value": [0.6, 0.6, 0.6]}}},
        "panel": {"type": "rectangle", "to_world": T().translate([-1.2, 0.6, -0.5]) @ T().rotate([0, 1, 0], 40)
                  @ T().scale(0.3),
                  "bsdf": {"type": "diffuse"},
                  "emitter": {"type": "area", "radiance": {"type": "rgb", "value": [3.0, 2.0, 1.0]}}},
        "point": {"type": "point", "position": [1.0, 2.0, 1.0], "intensity": {"type": "rgb", "value": [4.0, 4.0, 3.0]},
                  "sampling_weight": w},
        "spot": {"type": "glspot", "position": [-0.5, 2.0, 1.5], "direction": [0.2, -1.0, -0.6], "cutoff": 35.0,
                 "exponent": 4.0, "intensity": [3.0, 3.0, 5.0], "sampling_weight": w},
        "sun": {"type": "directional", "direction": [-0.3, -1.0, -0.4], "irradiance": {"type": "rgb", "value": 0.8},
                "sampling_weight": w},
        "sky": {"type": "constant", "radiance": {"type": "rgb", "value": [0.2, 0.25, 0.3]}, "sampling_weight": 0.0},
    })


def repeated_renders(scene, spp, k=8):
    """Per-pixel mean of k independent renders and the variance of that mean (numpy)."""
    imgs = np.stack([np.array(mi.render(scene, spp=spp, seed=s), dtype=np.float64) for s in range(k)])
    return imgs.mean(axis=0), imgs.var(axis=0, ddof=1) / k


@pytest.mark.parametrize("glpath, mitsuba", [
    ({"max_depth": -1}, {"type": "path", "max_depth": -1}),
    ({"max_depth": -1, "rr_depth": 1}, {"type": "path", "max_depth": -1}),   # Russian roulette at every vertex
    ({"max_depth": 2}, {"type": "direct"}),
], ids=["path", "path-rr1", "direct"])
def test_glpath_is_mitsubas_light_transport_with_less_noise(glpath, mitsuba):
    ours = glpath_test_scene({"type": "glpath", **glpath}, for_glpath=True)
    theirs = glpath_test_scene(mitsuba, for_glpath=False)
    spp = 64
    m_ours, v_ours = repeated_renders(ours, spp)
    m_theirs, v_theirs = repeated_renders(theirs, spp)
    # Same expectation: the difference of the two means is N(0, v_ours + v_theirs) per pixel
    # if both are unbiased for the same light transport. 24²·3 z-values from 8 renders each
    # (Student's t with 7 degrees of freedom per side): |z| > 5 has probability ~1e-3, so at
    # most 1 % of them; and the image means agree within 4 of their standard errors.
    v = v_ours + v_theirs
    lit = v > 0
    z = (m_ours - m_theirs)[lit] / np.sqrt(v[lit])
    assert lit.sum() > 1000
    assert np.mean(np.abs(z) > 5) < 0.01, np.sort(np.abs(z))[-10:]
    diff = m_ours.mean() - m_theirs.mean()
    assert abs(diff) < 4 * math.sqrt(v.sum()) / v.size, (diff, m_ours.mean())
    assert m_ours.mean() > 0.05                      # lit, not trivially equal
    # Every light sampled at every vertex: no noise of choosing one (3 delta lights and the
    # panel), so glpath's variance at equal spp is well below Mitsuba's.
    assert v_ours.mean() < 0.5 * v_theirs.mean(), (v_ours.mean(), v_theirs.mean())


def test_glpath_validation():
    for bad, word in (({"max_depth": 0}, "max_depth"), ({"rr_depth": 0}, "rr_depth"),
                      ({"hide_emitters": True}, "hide_emitters")):
        with pytest.raises(RuntimeError, match=word):
            mi.load_dict({"type": "glpath", **bad})
