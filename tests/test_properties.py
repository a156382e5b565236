"""Property-based tests of the lighting kernel over random valid scenes and points (hypothesis).

Stated bounds (compare.stability): away from the equation's discontinuities (a terminator
n·L = 0, a spot cone's edge, n·h = 0 for shininess below 1: within 1e-6, see
``stability._band``), float32 is within FLOAT32_BOUND = 3e-5 of float64, relatively, with
values below 5% of the sample's largest measured against that 5% (1.5e-6 of it
absolute); float64 is within 1e-9 of the independent longdouble evaluation. Neither bound
is claimed where the equation leaves the precision's range (``bounds.beyond_range``, the
battery's "range" rule): there the kernel saturates or flushes, as documented.

Reproducible: ``derandomize=True`` and hypothesis's pool of local constants pinned
(tests/conftest.py), so the examples are a function of the test, whatever ran before; each
example's points come from a numpy generator seeded by the example.
"""

from __future__ import annotations

import importlib
import sys

import numpy as np
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as hs

import localmodel as lm
from compare.stability import independent as ind
from compare.stability import judge as st
from compare.stability.bounds import beyond_range

SETTINGS = dict(derandomize=True, deadline=None, database=None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])

colour = hs.lists(hs.floats(-0.5, 1.5, allow_nan=False), min_size=3, max_size=3)
reflectance = hs.lists(hs.floats(0.0, 1.0, allow_nan=False), min_size=3, max_size=3)
coord = hs.floats(-4.0, 4.0, allow_nan=False)
# Exponents float32 represents exactly, so that both precisions evaluate the same scene:
# a shininess like 2.5e-54 counts as 0 in float32 (0^0 = 1 where n.h <= 0) but not in
# float64 (0^2.5e-54 = 0), a difference of scenes, not of arithmetic.
exponent = hs.floats(0.0, 128.0, width=32, allow_subnormal=False)


@hs.composite
def lights(draw):
    w = draw(hs.sampled_from([0.0, 1.0, 1.0, 0.5, 2.0]))
    xyz = draw(hs.lists(coord, min_size=3, max_size=3).filter(lambda v: np.linalg.norm(v) > 0.1))
    light = {"position": [*xyz, w], "ambient": draw(colour), "diffuse": draw(colour), "specular": draw(colour),
             "frame": draw(hs.sampled_from(["world", "eye"]))}
    k0 = draw(hs.sampled_from([0.0, 0.5, 1.0, 2.0]))
    k1, k2 = draw(hs.floats(0.0, 1.0)), draw(hs.floats(0.0, 1.0))
    if k0 + k1 + k2 == 0:
        k0 = 1.0
    light["attenuation"] = [k0, k1, k2]
    if draw(hs.booleans()):
        light["spot_cutoff"] = draw(hs.one_of(hs.sampled_from([0.0, 90.0]), hs.floats(0.0, 90.0)))
        light["spot_exponent"] = draw(hs.one_of(hs.just(0.0), exponent))
        light["spot_direction"] = draw(hs.lists(coord, min_size=3, max_size=3).filter(lambda v: np.linalg.norm(v) > 0.1))
    return light


@hs.composite
def materials(draw):
    return {"ambient": draw(reflectance), "diffuse": draw(reflectance), "specular": draw(reflectance),
            "emission": draw(hs.lists(hs.floats(0.0, 0.3), min_size=3, max_size=3)),
            "shininess": draw(hs.one_of(hs.sampled_from([0.0, 0.5, 1.0, 128.0]), exponent))}


@hs.composite
def scenes(draw, max_lights=3):
    doc = {
        "camera": {"width": 8, "height": 8, "eye": [0.0, 0.0, 0.0], "center": [0.0, 0.0, -1.0]},
        "light_model": {"ambient": draw(hs.lists(hs.floats(0.0, 0.5), min_size=3, max_size=3)),
                        "local_viewer": draw(hs.booleans()), "two_side": draw(hs.booleans()),
                        "separate_specular": draw(hs.booleans())},
        "options": {"clamp": draw(hs.booleans()), "normalize": draw(hs.booleans()),
                    "specular": draw(hs.sampled_from(["blinn", "phong"]))},
        "lights": draw(hs.lists(lights(), min_size=1, max_size=max_lights)),
        "objects": [{"shape": "sphere", "material": draw(materials())}],
    }
    if doc["light_model"]["two_side"]:
        doc["objects"][0]["back"] = draw(materials())
    return lm.load_scene(doc)


def points(scene, seed, count=64):
    rng = np.random.default_rng(seed)
    V = rng.uniform([-2.0, -2.0, -6.0], [2.0, 2.0, -1.5], (count, 3))
    n = rng.normal(size=(count, 3))
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    if scene.options.normalize:                 # GL_NORMALIZE: any length
        n *= rng.uniform(0.1, 10.0, (count, 1))
    front = rng.random(count) < 0.5 if scene.light_model.two_side else None
    return V, n, front


def scale_of(x):
    m = float(np.abs(x).max()) if x.size else 0.0
    return m if m > 0 else 1.0


def outside_band(scene, V, n, front):
    return ~st._band(scene, V, n, None, front)


SATURATING = {     # found by hypothesis: att = 1/(1.02e-278·d²) ≈ 1e278 takes the ambient term beyond float32's range
    "camera": {"width": 8, "height": 8, "eye": [0.0, 0.0, 0.0], "center": [0.0, 0.0, -1.0]},
    "light_model": {"ambient": [0.0, 0.0, 0.0]}, "options": {"clamp": False},
    "lights": [{"position": [0.0, 0.0, 1.0, 1.0], "ambient": [0.0, 1.0, 0.0], "diffuse": [0.0, 0.0, 0.0],
                "specular": [0.0, 0.0, 0.0], "attenuation": [0.0, 0.0, 1.0210511422532396e-278]}],
    "objects": [{"shape": "sphere", "material": {"ambient": [0.0, 1.0, 0.0], "diffuse": [0.0, 0.0, 0.0],
                                                 "specular": [0.0, 0.0, 0.0], "shininess": 0.0}}],
}


@settings(max_examples=20, **SETTINGS)
@given(scene=scenes(), seed=hs.integers(0, 2 ** 32 - 1), renormalize=hs.booleans())
@example(scene=lm.load_scene(SATURATING), seed=0, renormalize=False)
def test_random_scenes_are_finite_float32_is_within_the_bound_and_clamps_hold(scene, seed, renormalize):
    V, n, front = points(scene, seed)
    x32 = st.kernel_colour(scene, V, n, None, front, "float32", renormalize)
    x64 = st.kernel_colour(scene, V, n, None, front, "float64", renormalize)
    # finite output, never NaN, for every valid scene
    assert np.isfinite(x32).all() and np.isfinite(x64).all()
    # away from the discontinuities, and where the equation stays within the precision's range
    # (the battery's "range" rule: beyond it the kernel saturates or flushes, documented, and
    # no bound is claimed)
    ref, _, peak = st.reference_colour(scene, V, n, None, front, ind.Arithmetic(), normalize=renormalize,
                                       att_cap=st.F64_MAX, limit=st.F64_MAX, peak=True)
    keep = outside_band(scene, V, n, front)
    # float64 against the independent high-precision evaluation (the documented result at
    # singular points, e.g. L = −E)
    keep64 = keep & ~beyond_range(peak, ref, "float64")
    rel64, _ = st._errors(x64[keep64], ref[keep64], scale_of(x64[keep64]))
    assert rel64.max(initial=0.0) <= 1e-9
    # float32 within the stated bound of float64
    beyond = beyond_range(peak, ref, "float32")
    keep32 = keep & ~beyond
    rel, _ = st._errors(x32[keep32], x64[keep32], scale_of(x64[keep32]))
    assert rel.max(initial=0.0) <= st.FLOAT32_BOUND, (rel.max(), np.flatnonzero(keep32)[np.argmax(rel)])
    # beyond it, a saturated value or 0: a relative error of at most 1
    rel_beyond, _ = st._errors(x32[beyond], ref[beyond], scale_of(ref[beyond]))
    assert rel_beyond.max(initial=0.0) <= 1.0
    # clamping: no negative colour (and none above 1) when clamp is on
    if scene.options.clamp:
        assert x32.min() >= 0.0 and x32.max() <= 1.0
        assert x64.min() >= 0.0 and x64.max() <= 1.0


@settings(max_examples=12, **SETTINGS)
@given(scene=scenes(max_lights=1), seed=hs.integers(0, 2 ** 32 - 1))
def test_no_specular_and_no_diffuse_on_the_unlit_side(scene, seed):
    V, n, front = points(scene, seed, 96)
    li = scene.lights[0]
    p = li.eye_position(scene.camera.view)
    L = p[:3] / p[3] - V if p[3] != 0 else np.broadcast_to(p[:3], V.shape)
    L = L / np.linalg.norm(L, axis=1, keepdims=True)
    facing = n if front is None else np.where(front[:, None], n, -n)
    unit = facing / np.linalg.norm(facing, axis=1, keepdims=True)
    unlit = np.einsum("ij,ij->i", unit, L) < -1e-4
    assert unlit.sum() > 10                 # random normals: about half face away from the light
    d = scene.document
    d["lights"][0]["diffuse"] = [0.0, 0.0, 0.0]
    d["lights"][0]["specular"] = [0.0, 0.0, 0.0]
    dark = scene.edited(d)
    for precision in ("float32", "float64"):
        lit_c = st.kernel_colour(scene, V, n, None, front, precision)
        dark_c = st.kernel_colour(dark, V, n, None, front, precision)
        tol = 1e-6 if precision == "float32" else 1e-13
        # on the unlit side the light adds its ambient term only: no diffuse, no specular (f_i = 0)
        np.testing.assert_allclose(lit_c[unlit], dark_c[unlit], rtol=tol, atol=tol * scale_of(dark_c))


@settings(max_examples=12, **SETTINGS)
@given(scene=scenes(), seed=hs.integers(0, 2 ** 32 - 1))
def test_gouraud_and_flat_vertex_colours_are_finite_and_clamped(scene, seed):
    """The vertex path (raw normals, as flat and Gouraud light them) keeps the same invariants."""
    V, n, front = points(scene, seed, 48)
    c = st.kernel_colour(scene, V, n * np.random.default_rng(seed).uniform(0.5, 2.0, (len(n), 1)), None, front,
                         "float32")
    assert np.isfinite(c).all()
    if scene.options.clamp:
        assert c.min() >= 0.0 and c.max() <= 1.0


# ---- The examples are a function of the test ------------------------------------------------

def test_the_examples_do_not_depend_on_the_modules_imported_before(tmp_path, monkeypatch):
    """Hypothesis draws some numbers from the literals of the modules in sys.modules; with that
    pool pinned (tests/conftest.py), a module of new literals imported between two runs of a
    derandomized test changes none of its examples, so no test file changes another's verdict."""
    drawn = []

    @settings(max_examples=100, **SETTINGS)
    @given(x=hs.floats(-4.0, 4.0), k=hs.integers(0, 2 ** 32 - 1))
    def draw(x, k):
        drawn.append((x, k))

    draw()
    before, drawn[:] = list(drawn), []
    name = "shadecmp_module_of_new_literals"
    literals = [round(0.001 * i - 3.9, 3) for i in range(0, 7800, 37)] + [7919 * i for i in range(1, 200)]
    (tmp_path / f"{name}.py").write_text("".join(f"C{i} = {v!r}\n" for i, v in enumerate(literals)))
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.delitem(sys.modules, name, raising=False)
    importlib.import_module(name)
    try:
        draw()
    finally:
        sys.modules.pop(name, None)
    assert drawn == before
