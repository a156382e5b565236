"""Numerical stability: the battery of stiff and extreme cases, the documented singular
results, and the ``stability`` command (compare.stability, localmodel.lighting)."""

from __future__ import annotations

import json
import math
import subprocess
import sys

import numpy as np
import pytest

import localmodel as lm
from compare.stability import cases as stc
from compare.stability import independent as ind
from compare.stability import judge as st
from compare.stability.bounds import FLUSH_REASON, RANGE_REASON
from localmodel.lighting import cos_cutoff

from cli_in_process import run_main
from numpy_model import eye_lights, gl_color, object_modelview, shade_visibility

F32_MAX = float(np.finfo(np.float32).max)


@pytest.fixture(scope="module")
def battery():
    """Every case of the battery but the heavy one, run once (about 10 s)."""
    return {r["case"]: r for r in st.stability(heavy=False)}


def kernel(doc_or_scene, V, n, precision="float32", renormalize=False, front=None, index=None):
    scene = doc_or_scene if isinstance(doc_or_scene, lm.Scene) else lm.load_scene(doc_or_scene)
    return st.kernel_colour(scene, np.asarray(V, float), np.asarray(n, float), index, front, precision, renormalize)


def scene_doc(lights, material=None, **kw):
    return stc._doc(lights, material, **kw)


# ---- The battery ------------------------------------------------------------------------

REQUIRED = [
    *(f"shininess_{s}_{p}" for s in ("0", "0.001", "1", "128", "1000", "10000", "100000") for p in ("vertex", "phong")),
    "highlight_sampling_100000", "grazing_light_directional_specular", "grazing_light_positional",
    "grazing_view_blinn", "grazing_view_phong",
    *(f"light_on_surface_{f}" for f in ("constant", "linear", "quadratic", "mixed")),
    *(f"light_1e-20_from_surface_{f}" for f in ("constant", "linear", "quadratic", "mixed")),
    "spot_cutoff_0", "spot_cutoff_90", "spot_cutoff_180", "spot_exponent_128_edge", "spot_direction_zero_length_eye",
    "spot_direction_zero_refused", "degenerate_triangles_vertices", "degenerate_triangles_render",
    "normals_cancel_render", "zero_normals", "zero_normals_normalize", "non_unit_normals", "non_unit_normals_normalize",
    "huge_offset_camera_near", "tiny_object", "near_plane_clipping", "camera_inside_two_sided",
    "colour_light_1e30", "colour_1e-30", "colour_negative_lights", "colour_overflow", "colour_overflow_clamped",
    "largest_scene", "smallest_scene",
]


def test_the_battery_holds_every_case_the_issue_names():
    names = {c.name for c in st.CASES}
    missing = [r for r in REQUIRED if r not in names]
    assert not missing, missing


def test_no_case_of_the_battery_fails(battery):
    failed = {k: r["reason"] for k, r in battery.items() if r["verdict"] == "fail"}
    assert not failed, failed


def test_no_case_of_the_battery_has_nan(battery):
    assert all(r["nan_count"] == 0 and r["nan_count_float64"] == 0 for r in battery.values())


def test_rows_are_plain_data_with_every_column(battery):
    keys = {"case", "group", "what", "nan_count", "inf_count", "max_rel_err", "p99_rel_err", "max_ulp", "worst",
            "verdict", "reason"}
    for r in battery.values():
        assert keys <= set(r), r["case"]
        assert r["verdict"] in st.VERDICTS
        json.dumps(r)                       # plain data
        if r["verdict"] != "ok":
            assert r["reason"], r["case"]


def test_ok_cases_meet_the_stated_float32_bound(battery):
    for r in battery.values():
        if r["verdict"] == "ok" and r["kind"] in ("points", "render"):
            assert r["max_rel_err"] <= st.FLOAT32_BOUND, r["case"]
            assert r["max_rel_err_float64"] <= st.FLOAT64_BOUND, r["case"]


VERDICTS = [
    ("light_on_surface_linear", "undefined (documented)"),
    ("light_1e-20_from_surface_quadratic", "precision loss"),
    ("zero_normals_normalize", "undefined (documented)"),
    ("spot_cutoff_0", "ok"),
    ("spot_cutoff_90", "ok"),
    ("shininess_100000_vertex", "precision loss"),
    ("shininess_1000_phong", "ok"),
    ("shininess_128_float64_underflow", "ok"),
    ("huge_offset_camera_near", "ok"),
    ("huge_offset_camera_far", "precision loss"),
    ("colour_overflow", "precision loss"),
    ("colour_overflow_clamped", "ok"),
    ("grazing_light_directional_specular", "precision loss"),
    ("highlight_sampling_100000", "precision loss"),
    ("spot_direction_zero_refused", "ok"),
    ("tessellation_refused", "ok"),
]


@pytest.mark.parametrize("case, verdict", VERDICTS)
def test_verdicts_of_the_cases_that_say_where_precision_is_lost(battery, case, verdict):
    """The battery's verdict is the one listed; the listed verdicts are justified, case by
    case, by the independent measurement of the next test."""
    assert battery[case]["verdict"] == verdict, battery[case]["reason"]


def independent_errors(case):
    """The kernel's largest relative error in float32 and float64 at the case's points,
    measured against the numpy model (tests/numpy_model.py, float64) in this file's own
    way, not compare.stability's: points in eye space by the numpy model's matrices,
    |x − r| / max(|r|, FLOOR_FRACTION · scale) per channel (compare.stability's
    documented measure), over all points and over the points farther than 1e-6 from the
    terminator (|n̂·L| > 1e-6) and a spot cone's edge. The offset ``delta`` of a light
    1e-20 from a point is applied as (P − V) − delta, which float64 holds exactly.
    Returns (float32, float32 off the band, float64, x32, r, singular),
    ``singular`` marking points where the light is at the point or n = 0."""
    probe = case.build()
    scene = probe.scene
    V, n = np.asarray(probe.V, float), np.asarray(probe.n, float)
    index = np.zeros(len(V), int) if probe.index is None else np.asarray(probe.index)
    if probe.object_space:
        Ve, ne = np.empty_like(V), np.empty_like(n)
        for k in np.unique(index):
            M = object_modelview(scene, k)
            sel = index == k
            Ve[sel] = V[sel] @ M[:3, :3].T + M[:3, 3]
            ne[sel] = n[sel] @ np.linalg.inv(M[:3, :3])
        V, n = Ve, ne
    x32 = st.kernel_colour(scene, V, n, probe.index, probe.front, "float32", probe.renormalize)
    x64 = st.kernel_colour(scene, V, n, probe.index, probe.front, "float64", probe.renormalize)
    n_ref = n / np.linalg.norm(n, axis=1, keepdims=True) if probe.renormalize else n
    r = np.empty_like(x32)
    with np.errstate(all="ignore"):
        for k in np.unique(index):
            sel = index == k
            Vr = V[sel]
            if probe.delta is not None:           # P − (V + delta) = (P − V) − delta, exact in float64
                (p, _), = eye_lights(scene)
                assert np.all(Vr == p[:3] / p[3])
                Vr = p[:3] / p[3] + np.asarray(probe.delta, float)[sel]
                r[sel] = gl_color_near_light(Vr, n_ref[sel], scene.objects[k].material, scene, probe.delta[sel])
            else:
                r[sel] = gl_color(Vr, n_ref[sel], scene.objects[k].material, scene)
    singular = ~np.isfinite(r).all(axis=1) | (np.linalg.norm(n, axis=1) == 0)
    band = np.zeros(len(V), bool)
    n_hat = n / np.where(np.linalg.norm(n, axis=1, keepdims=True) > 0, np.linalg.norm(n, axis=1, keepdims=True), 1)
    for li, (p, s_dir) in zip(scene.to_dict()["lights"], eye_lights(scene)):
        with np.errstate(all="ignore"):
            L = p[:3] / p[3] - V if p[3] != 0 else np.broadcast_to(p[:3], V.shape)
            L = L / np.linalg.norm(L, axis=1, keepdims=True)
            band |= np.abs(np.einsum("ij,ij->i", n_hat, L)) < st.BAND
            if li["spot_cutoff"] != 180.0:
                cos_a = -L @ (s_dir / np.linalg.norm(s_dir))
                edge = 0.0 if li["spot_cutoff"] == 90.0 else math.cos(math.radians(li["spot_cutoff"]))
                band |= np.abs(cos_a - edge) < st.BAND
    ok = ~singular
    scale = probe.scale if probe.scale is not None else float(np.max(np.abs(r[ok])))
    floor = st.FLOOR_FRACTION * scale

    def rel(x, sel):
        if not sel.any():
            return 0.0
        return float(np.max(np.abs(x[sel] - r[sel]) / np.maximum(np.abs(r[sel]), floor)))

    return rel(x32, ok), rel(x32, ok & ~band), rel(x64, ok), x32, r, singular


def gl_color_near_light(V, n, material, scene, delta):
    """gl_color for points at V + delta whose light is at V: the light's vector P − V is
    −delta, exactly (what gl_color would compute as the difference of two numbers 1e20
    times larger than it)."""
    (li,) = scene.to_dict()["lights"]
    m = {k: np.array(getattr(material, k)[:3]) for k in ("ambient", "diffuse", "specular", "emission")}
    VP = -np.asarray(delta, float)
    d = np.linalg.norm(VP, axis=1)
    L = VP / d[:, None]
    k0, k1, k2 = li["attenuation"]
    att = 1.0 / (k0 + k1 * d + k2 * d * d)
    E = -V / np.linalg.norm(V, axis=1, keepdims=True)       # the probe's scenes use a local viewer
    assert scene.light_model.local_viewer and scene.options.specular == "blinn"
    nL = np.einsum("ij,ij->i", n, L)
    h = L + E
    h /= np.linalg.norm(h, axis=1, keepdims=True)
    spec = np.where(nL > 0, np.maximum(np.einsum("ij,ij->i", n, h), 0) ** material.shininess, 0.0)
    a = np.array(scene.light_model.ambient[:3])
    return (m["emission"] + m["ambient"] * a
            + att[:, None] * (m["ambient"] * np.array(li["ambient"][:3])
                              + np.maximum(nL, 0)[:, None] * m["diffuse"] * np.array(li["diffuse"][:3])
                              + spec[:, None] * m["specular"] * np.array(li["specular"][:3])))


def documented_at_the_singular_points(case, x32):
    """localmodel.lighting.light, Notes: a light at the point has L = 0 (no diffuse, no
    specular) and keeps att·a_m·a_i, att capped at float32's largest value when k0 = 0;
    a zero normal under GL_NORMALIZE stays 0: emission and ambient only."""
    probe = case.build()
    scene = probe.scene
    m = scene.objects[0].material
    (li,) = scene.lights
    k0 = li.attenuation[0]
    att = F32_MAX if k0 == 0 else 1.0 / k0
    expected = (np.array(m.emission[:3]) + np.array(m.ambient[:3]) * np.array(scene.light_model.ambient[:3])
                + att * np.array(m.ambient[:3]) * np.array(li.ambient[:3]))
    return np.broadcast_to(np.minimum(expected, F32_MAX), x32.shape)


@pytest.mark.parametrize("case, verdict", [v for v in VERDICTS if v[0] != "highlight_sampling_100000"])
def test_each_listed_verdict_follows_from_an_independent_measurement(case, verdict):
    """ok: float32 within FLOAT32_BOUND and float64 within FLOAT64_BOUND of the numpy
    model at every point (stricter than the rule, which leaves out the points within 1e-6
    of a discontinuity); precision loss: float32 beyond FLOAT32_BOUND (a loss that is
    really there), finite, and within the case's stated loss bound; undefined
    (documented): the documented result where the equation is undefined, within the
    bounds elsewhere; refused: loading raises a SceneError naming the field.
    ``highlight_sampling_100000`` is a sampling case (pixel centres against the pixel
    integral), checked by test_the_references_resolve_a_highlight_narrower_than_a_pixel."""
    c = next(c for c in st.CASES if c.name == case)
    if c.kind == "refused":
        with pytest.raises(lm.SceneError) as info:
            lm.load_scene(c.build())
        assert info.value.field == c.refused_field
        return
    e32_all, e32_off_band, e64, x32, r, singular = independent_errors(c)
    assert np.isfinite(x32).all()
    if case == "light_1e-20_from_surface_quadratic":
        # the kernel's input holds the light at the point: the documented d = 0 result...
        np.testing.assert_allclose(x32, documented_at_the_singular_points(c, x32), rtol=1e-6)
        singular = np.ones(len(x32), bool)
    if verdict == "ok":
        assert e32_all <= st.FLOAT32_BOUND and e64 <= st.FLOAT64_BOUND, (e32_all, e64)
    elif verdict == "precision loss":
        assert e32_all > st.FLOAT32_BOUND, e32_all
        bound = c.loss_bound if c.loss_bound is not None else c.build().loss_bound
        if bound is not None:
            assert e32_all <= bound, (e32_all, bound)
    else:
        assert singular.any() and e32_off_band <= st.FLOAT32_BOUND, e32_off_band
        np.testing.assert_allclose(x32[singular], documented_at_the_singular_points(c, x32)[singular], rtol=1e-6)


def test_the_references_resolve_a_highlight_narrower_than_a_pixel_with_stated_samples(battery):
    r = battery["highlight_sampling_100000"]
    assert r["fwhm_px"] < 1.5
    assert r["error_by_samples"]["1"] > st.SAMPLING_TOLERANCE          # pixel centres alias it
    assert r["samples_needed"] is not None and r["samples_needed"] <= 16
    assert r["error_by_samples"][str(r["samples_needed"])] <= st.SAMPLING_TOLERANCE
    assert f"--samples {r['samples_needed']}" in r["reason"]


@pytest.mark.slow
def test_the_largest_scene_is_finite_in_every_mode():
    r = st.run_case(next(c for c in st.CASES if c.name == "largest_scene"))
    assert r["verdict"] == "ok", r["reason"]
    assert all(m["nan"] == 0 and m["inf"] == 0 for m in r["modes"].values())


# ---- The measurement can fail ---------------------------------------------------------------

def test_a_wrong_kernel_value_is_a_fail():
    case = next(c for c in st.CASES if c.name == "shininess_128_vertex")
    probe = case.build()
    x64 = st.kernel_colour(probe.scene, probe.V, probe.n, None, None, "float64")
    wrong = x64 * (1 + 1e-3)
    assert st._measure_points(case, probe, probe.V, probe.n, wrong, x64)["verdict"] == "fail"
    with_nan = x64.copy()
    with_nan[3] = np.nan
    row = st._measure_points(case, probe, probe.V, probe.n, with_nan, x64)
    assert row["verdict"] == "fail" and row["nan_count"] == 1


def test_a_documented_result_not_met_is_a_fail():
    case = next(c for c in st.CASES if c.name == "light_on_surface_constant")
    probe = case.build()
    x = st.kernel_colour(probe.scene, probe.V, probe.n, None, None, "float32")
    row = st._measure_points(case, probe, probe.V, probe.n, x + 0.1, x.astype(np.float64))
    assert row["verdict"] == "fail" and "documented" in row["reason"]


def test_points_beyond_float32s_range_are_measured_apart_and_named():
    """Cases that declare no reason: where the equation leaves float32's range
    (bounds.beyond_range) the kernel saturates (above) or flushes to 0 (below); the judge
    counts those points apart, holds them to a relative error of 1 instead of the bound, and
    names the range as the reason, while the other points keep the bound."""
    mixed = stc.Case("mixed", "degenerate", "|n| = 1e-30 and 1e30, no reason declared",
                     lambda: stc._normals_probe([1e-30, 1e30], False))
    row = st.run_case(mixed)
    assert 0 < row["range_points"] == row["range_points_above"] < row["points"]
    assert row["max_rel_err_outside_band"] <= st.FLOAT32_BOUND < row["max_rel_err_beyond_range"] <= 1.0
    assert row["verdict"] == "precision loss" and row["reason"] == RANGE_REASON
    below = st.run_case(stc.Case("below", "colour", "1e-30 × 1e-30, no reason declared",
                                 lambda: stc._colour_probe(1e-30, 1e-30, False)))
    assert below["range_points"] == below["points"] and below["range_points_above"] == 0
    assert below["verdict"] == "precision loss" and below["reason"] == FLUSH_REASON
    # below the range a value other than 0 (or the true one) is more than the true value off: a fail
    case = next(c for c in st.CASES if c.name == "colour_1e-30_product")
    probe = case.build()
    x64 = st.kernel_colour(probe.scene, probe.V, probe.n, None, None, "float64")
    row = st._measure_points(case, probe, probe.V, probe.n, np.full_like(x64, 1e-40), x64)
    assert row["verdict"] == "fail" and "beyond float32's range" in row["reason"], row["reason"]


def test_a_refused_case_naming_another_field_fails():
    case = stc.Case("x", "spot", "zero spot direction", lambda: stc._doc([{"spot_cutoff": 30.0,
                                                                         "spot_direction": [0, 0, 0]}]),
                   kind="refused", refused_field="lights[0].position")
    assert st.run_case(case)["verdict"] == "fail"


# ---- Documented singular results (localmodel.light, Notes) ------------------------------------

LIGHT = {"position": [0.5, 0.25, -2.0, 1.0], "ambient": [0.3, 0.3, 0.3], "diffuse": [0.8, 0.8, 0.8],
         "specular": [1, 1, 1]}
MAT = {"ambient": [0.2, 0.2, 0.2], "diffuse": [0.8, 0.7, 0.6], "specular": [0.5, 0.5, 0.5], "shininess": 10.0,
       "emission": [0.01, 0.02, 0.03]}


@pytest.mark.parametrize("precision", ["float32", "float64"])
def test_light_at_the_point_leaves_the_ambient_term(precision):
    V = np.array([[0.5, 0.25, -2.0]] * 4)
    n = np.array([[0, 0, 1], [1, 0, 0], [0, -1, 0], [0.6, 0.8, 0]], float)
    c = kernel(scene_doc([{**LIGHT, "attenuation": [2.0, 0.5, 0.0]}], MAT, global_ambient=(0.1, 0.1, 0.1),
                         local_viewer=True), V, n, precision)
    expected = np.array(MAT["emission"]) + 0.2 * 0.1 + 0.2 * 0.3 / 2.0   # e + a_m·a_g + a_m·a_i/k0
    np.testing.assert_allclose(c, np.broadcast_to(expected, c.shape), rtol=1e-6)


@pytest.mark.parametrize("precision, big", [("float32", F32_MAX), ("float64", float(np.finfo(np.float64).max))])
def test_light_at_the_point_with_k0_zero_saturates_at_the_largest_value(precision, big):
    V = np.array([[0.5, 0.25, -2.0]] * 2)
    n = np.array([[0, 0, 1], [1, 0, 0]], float)
    mat = {**MAT, "emission": [0, 0, 0]}
    c = kernel(scene_doc([{**LIGHT, "attenuation": [0.0, 0.0, 1.0]}], mat), V, n, precision)
    assert np.isfinite(c).all()
    np.testing.assert_allclose(c, big * 0.2 * 0.3, rtol=1e-6)           # att capped, times a_m·a_i
    clamped = kernel(scene_doc([{**LIGHT, "attenuation": [0.0, 0.0, 1.0]}], mat, clamp=True), V, n, precision)
    assert (clamped == 1.0).all()


def test_a_light_exactly_behind_the_point_gives_no_specular():
    n = np.array([[0.1, 0.2, -1.0]]) / np.linalg.norm([0.1, 0.2, -1.0])
    doc = scene_doc([{"position": [0, 0, -1, 0], "diffuse": [0, 0, 0], "specular": [1, 1, 1]}],
                    {"ambient": [0, 0, 0], "diffuse": [0, 0, 0], "specular": [1, 1, 1], "shininess": 5.0})
    assert kernel(doc, [[0, 0, -3]], n).max() == 0.0
    doc["objects"][0]["material"]["shininess"] = 0.0                   # (n·h)^0 = 1, h or no h
    np.testing.assert_allclose(kernel(doc, [[0, 0, -3]], n), 1.0)


@pytest.mark.parametrize("precision", ["float32", "float64"])
def test_a_point_at_the_eye_with_a_local_viewer_has_E_zero(precision):
    """Documented: E = normalize(0) = 0, so Blinn's h = normalize(L) = L and the specular
    term is (n⊙L)^s (what is left when the viewer sits on the point)."""
    L = np.array(LIGHT["position"][:3]) / np.linalg.norm(LIGHT["position"][:3])   # P − V with V = 0
    rng = np.random.default_rng(11)
    n = rng.normal(size=(40, 3))
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    n[0] = L                                                                      # n·L = 1
    c = kernel(scene_doc([LIGHT], MAT, local_viewer=True, global_ambient=(0.1, 0.1, 0.1)), np.zeros((40, 3)), n,
               precision)
    nL = n @ L
    a_m, d_m, s_m, e_m = (np.array(MAT[k]) for k in ("ambient", "diffuse", "specular", "emission"))
    expected = (e_m + a_m * 0.1 + a_m * 0.3
                + np.maximum(nL, 0)[:, None] * d_m * 0.8
                + (np.where(nL > 0, np.maximum(nL, 0) ** MAT["shininess"], 0.0))[:, None] * s_m * 1.0)
    assert (nL > 0).sum() > 10 and (nL < 0).sum() > 10
    np.testing.assert_allclose(c, expected, rtol=1e-5 if precision == "float32" else 1e-12)


@pytest.mark.parametrize("renormalize", [False, True])
def test_a_zero_normal_is_lit_by_emission_and_ambient_only(renormalize):
    doc = scene_doc([LIGHT], MAT, normalize=not renormalize, global_ambient=(0.1, 0.1, 0.1))
    c = kernel(doc, [[0, 0, -3]], [[0, 0, 0]], renormalize=renormalize)
    np.testing.assert_allclose(c[0], np.array(MAT["emission"]) + 0.02 + 0.2 * 0.3, rtol=1e-6)


def test_normals_of_any_length_normalise_to_unit():
    doc = scene_doc([{"position": [1, 2, 2, 0], "diffuse": [1, 1, 1], "specular": [0, 0, 0]}],
                    {"ambient": [0, 0, 0], "diffuse": [1, 1, 1], "specular": [0, 0, 0]}, normalize=True)
    d = np.array([2.0, 1.0, 2.0]) / 3
    lengths = np.array([1e-30, 1e-10, 1.0, 1e10, 1e30])
    c = kernel(doc, np.zeros((5, 3)) - [0, 0, 3], d * lengths[:, None])
    np.testing.assert_allclose(c[:, 0], d @ (np.array([1, 2, 2]) / 3), rtol=1e-6)


def test_a_cone_of_90_degrees_holds_the_points_perpendicular_to_its_axis():
    assert cos_cutoff(90.0) == 0.0 and cos_cutoff(0.0) == 1.0
    assert math.cos(math.radians(90.0)) > 0          # what the plain formula would give
    doc = scene_doc([{"position": [0, 0, -2, 1], "frame": "eye", "spot_cutoff": 90.0, "spot_direction": [0, 0, -1],
                      "diffuse": [1, 1, 1], "specular": [0, 0, 0]}],
                    {"ambient": [0, 0, 0], "diffuse": [1, 1, 1], "specular": [0, 0, 0]})
    V = np.array([[1.0, 0.0, -2.0], [0.0, -3.0, -2.0]])                 # exactly 90° off the axis
    n = np.array([[-1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    np.testing.assert_allclose(kernel(doc, V, n), 1.0)


def test_a_cone_of_0_degrees_lights_only_its_axis():
    doc = scene_doc([{"position": [0, 0, 0, 1], "frame": "eye", "spot_cutoff": 0.0, "spot_direction": [0, 0, -1],
                      "diffuse": [1, 1, 1], "specular": [0, 0, 0]}],
                    {"ambient": [0, 0, 0], "diffuse": [1, 1, 1], "specular": [0, 0, 0]})
    V = np.array([[0.0, 0.0, -2.0], [1e-5, 0.0, -2.0], [0.0, 2e-4, -2.0]])   # on the axis, 5e-6 and 1e-4 rad off
    n = np.array([[0.0, 0.0, 1.0]] * 3)
    c = kernel(doc, V, n)
    assert c[0, 0] == pytest.approx(1.0) and c[1:].max() == 0.0


def test_a_spot_direction_scaled_to_zero_puts_every_point_90_degrees_off_the_axis():
    light = {"position": [0, 0, 0, 1], "frame": "eye", "spot_cutoff": 90.0, "spot_direction": [0, 0, -1],
             "transform": [{"scale": [0.0, 0.0, 0.0]}], "diffuse": [1, 1, 1], "specular": [0, 0, 0]}
    mat = {"ambient": [0, 0, 0], "diffuse": [1, 1, 1], "specular": [0, 0, 0]}
    V = np.array([[0.0, 0.0, -2.0], [1.0, 1.0, -1.0]])
    n = -V / np.linalg.norm(V, axis=1, keepdims=True)
    np.testing.assert_allclose(kernel(scene_doc([light], mat), V, n), 1.0)          # inside a 90° cone, 0^0 = 1
    light["spot_exponent"] = 2.0
    assert kernel(scene_doc([light], mat), V, n).max() == 0.0                        # 0^2 = 0
    light["spot_cutoff"], light["spot_exponent"] = 60.0, 0.0
    assert kernel(scene_doc([light], mat), V, n).max() == 0.0                        # outside a narrower cone


def test_float64_powers_at_the_bottom_of_the_range_are_not_minus_infinity():
    # (n·h)^128 with n·h = 2^-8.0 lands in [2^-1024, 2^-1023.5), where Dr.Jit 1.5's exp2 gives −∞
    case = next(c for c in st.CASES if c.name == "shininess_128_float64_underflow")
    p = case.build()
    c = st.kernel_colour(p.scene, p.V, p.n, None, None, "float64")
    ref, _ = st.reference_colour(p.scene, p.V, p.n, None, None, ind.Arithmetic())
    assert np.isfinite(c).all()
    np.testing.assert_allclose(c, ref.astype(float), rtol=1e-12, atol=1e-15)


def test_colours_beyond_the_range_saturate_instead_of_overflowing():
    light = {"position": [1, 2, 2, 0], "diffuse": [1e30] * 3, "specular": [1e30] * 3, "ambient": [1e30] * 3}
    neg = {**light, "position": [1, 2, 2.5, 0], "diffuse": [-1e30] * 3, "specular": [-1e30] * 3,
           "ambient": [-1e30] * 3}
    mat = {"ambient": [1e30] * 3, "diffuse": [1e30] * 3, "specular": [1e30] * 3, "shininess": 10.0}
    V = np.array([[0.0, 0.0, -3.0]] * 3)
    n = np.array([[2.0, 1.0, 2.0], [0, 0, 1], [-1, -2, -2]]) / 3
    one = kernel(scene_doc([light], mat), V, n)
    np.testing.assert_allclose(one, F32_MAX)                            # 1e60 saturates at FLT_MAX
    both = kernel(scene_doc([light, neg], mat), V, n)
    assert np.isfinite(both).all()                                      # ∞ − ∞ cannot happen
    scene = lm.load_scene(scene_doc([light, neg], mat))
    ref, _ = st.reference_colour(scene, V, n, None, None, ind.Arithmetic())
    np.testing.assert_allclose(kernel(scene, V, n, "float64"), ref.astype(float), rtol=1e-12)   # float64 holds it


def test_accurate_powers_for_shininess_above_128_on_unit_normals():
    rows = {}
    for path in ("vertex", "phong"):
        case = next(c for c in st.CASES if c.name == f"shininess_100000_{path}")
        rows[path] = st.run_case(case)
    assert rows["phong"]["max_rel_err"] < 1e-4                     # √(2s·δ)·ε
    assert rows["vertex"]["max_rel_err"] > 1e-3                    # raw normals: s·ε, GL's formula as given


def test_a_far_positional_light_is_its_direction():
    far = {"position": [1.0, 2.0, 2.0, 1e-300], "diffuse": [1, 1, 1], "specular": [0, 0, 0]}
    sun = {**far, "position": [1.0, 2.0, 2.0, 0.0]}
    mat = {"ambient": [0, 0, 0], "diffuse": [1, 1, 1], "specular": [0, 0, 0]}
    V = np.random.default_rng(3).uniform(-1, 1, (50, 3)) - [0, 0, 3]
    n = stc._unit(np.random.default_rng(4).normal(size=(50, 3)))
    for precision in ("float32", "float64"):
        a, b = kernel(scene_doc([far], mat), V, n, precision), kernel(scene_doc([sun], mat), V, n, precision)
        np.testing.assert_allclose(a, b, atol=1e-6)
        att = lm.load_scene(scene_doc([{**far, "attenuation": [1.0, 1.0, 0.0]}], mat))   # 1/(1 + d), d = 3e300
        ref, _ = st.reference_colour(att, V, n, None, None, ind.Arithmetic())
        c = kernel(att, V, n, precision)
        assert np.isfinite(c).all()
        if precision == "float32":
            assert np.abs(c).max() == 0.0                          # below float32's range
        else:
            np.testing.assert_allclose(c, ref.astype(float), rtol=1e-12)


@pytest.mark.parametrize("cancel", [False, True], ids=["degenerate_faces", "cancelling_normals"])
def test_images_of_degenerate_and_cancelling_geometry_are_their_documented_colours_in_every_mode(cancel):
    """Zero-area, collinear and repeated-index faces cover no pixel and leave the good
    faces' colours as the numpy model gives them; a sheet drawn twice with opposite
    windings has vertex normals that cancel to 0, which is lit by emission and ambient
    only (documented): e + a_m·a_global + a_m·a_i = 0.2·0.2 + 0.2·0.1 = 0.06, every mode."""
    scene = stc._mesh_render_probe(cancel).scene
    vis = lm.visibility(scene)
    covered = vis.coverage > 0
    assert covered.sum() > 50
    for mode in lm.MODES:
        expected = shade_visibility(scene, vis, mode)
        if cancel:
            np.testing.assert_allclose(expected[covered], 0.06, rtol=1e-12)
        for precision in ("float32", "float64"):
            image = lm.render(scene, mode, precision)
            assert np.isfinite(image).all(), (mode, precision)
            np.testing.assert_allclose(image, expected, atol=2e-5 if precision == "float32" else 1e-9,
                                       err_msg=f"{mode} {precision}")


# ---- Scene-derived cases ---------------------------------------------------------------------------

def test_scene_cases_use_the_scenes_own_lights_and_surfaces():
    scene = lm.load_scene("seed-light-frames")
    rows = st.stability(scene)
    names = [r["case"] for r in rows]
    assert names[0] == "seed-light-frames:vertices" and "seed-light-frames:images" in names
    assert sum("terminator" in n for n in names) == len(scene.lights)
    assert all(r["verdict"] != "fail" and r["nan_count"] == 0 and r["inf_count"] == 0 for r in rows)
    table = st.stability_table(rows)
    assert table["columns"][0] == "case" and len(table["rows"]) == len(rows)
    assert table["summary"]["all_finite"] and table["summary"]["fail"] == 0


def test_stability_table_lists_the_worst_points_of_cases_that_are_not_ok(battery):
    table = st.stability_table(list(battery.values()))
    worst = {w["case"]: w for w in table["worst"]}
    assert "colour_overflow" in worst and "V" in worst["colour_overflow"]["points"][0]
    assert "pixel" in worst["highlight_sampling_100000"]["points"][0]
    assert table["summary"]["float32_max_rel_err_ok_rows"] <= st.FLOAT32_BOUND
    assert set(table["summary"]) >= {"ok", "precision loss", "undefined (documented)", "fail", "all_finite"}


# ---- The command ---------------------------------------------------------------------------------

def run_cli(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "compare", "stability", *args], capture_output=True, text=True,
                          cwd=cwd)


def test_cli_runs_cases_and_writes_json(tmp_path):
    out = tmp_path / "rows.json"
    r = run_cli("--case", "shininess_128", "--case", "spot_cutoff_90", "--json", str(out))
    assert r.returncode == 0, r.stderr
    assert "shininess_128_vertex" in r.stdout and "verdict" in r.stdout
    data = json.loads(out.read_text())
    assert {row["case"] for row in data["rows"]} >= {"shininess_128_vertex", "spot_cutoff_90"}
    assert data["table"]["columns"][0] == "case"
    assert not list(tmp_path.glob("*.part"))
    md = run_cli("--case", "spot_cutoff_90", "--markdown")
    assert md.returncode == 0 and "| spot_cutoff_90 | 0 | 0 |" in md.stdout


def test_cli_scene_argument_derives_the_cases(tmp_path):
    p = tmp_path / "s.toml"
    p.write_text('[camera]\nwidth = 16\nheight = 16\n[[lights]]\nposition = [1.0, 1.0, 1.0, 0.0]\n'
                 '[[objects]]\nshape = "sphere"\nslices = 8\nstacks = 6\ntransform = [{ translate = [0.0, 0.0, -4.0] }]\n'
                 '[objects.material]\nspecular = [1.0, 1.0, 1.0]\nshininess = 20.0\n')
    r = run_cli(str(p))
    assert r.returncode == 0, r.stdout + r.stderr
    assert "s:vertices" in r.stdout and "s:images" in r.stdout


@pytest.mark.parametrize("args, message", [
    (["no-such-scene"], "no such scene file or built-in scene"),
    (["--case", "no-such-case"], "no such case"),
    (["--case", "spot_cutoff_90", "--json", "/nonexistent-folder/x.json"], "does not exist"),
])
def test_cli_bad_input_exits_2_with_one_line_and_no_output(tmp_path, args, message):
    from compare.cli import main

    r = run_main(main, ["stability", *args], cwd=tmp_path)   # in this process; test_cli_runs_cases runs the process
    assert r.returncode == 2, r.stdout + r.stderr
    assert "Traceback" not in r.stderr and message in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1
    assert not any(tmp_path.iterdir())


def test_cli_bad_scene_file_names_file_field_and_rule(tmp_path):
    p = tmp_path / "bad.toml"
    p.write_text('[[lights]]\nspot_cutoff = 95.0\n[[objects]]\nshape = "sphere"\n')
    from compare.cli import main

    r = run_main(main, ["stability", str(p), "--json", str(tmp_path / "out.json")])
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert f"{p}: lights[0].spot_cutoff: must be in [0, 90] or equal 180" in r.stderr
    assert not (tmp_path / "out.json").exists()


def test_the_stability_command_is_wired_into_shadecmp():
    from compare.cli import COMMANDS, build_parser, cmd_stability

    args = build_parser().parse_args(["stability", "--case", "spot_cutoff_180"])
    assert COMMANDS[args.command] is cmd_stability and args.case == ["spot_cutoff_180"] and args.scene is None
