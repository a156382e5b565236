"""The cost view (docs/design.md §5): work counts that follow the technique, times as
medians with distribution-free intervals, and ties of time that never decide a ranking."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.stats import binom

import localmodel as lm
from compare import stats
from compare.rows import cost_order, equal_quality, pareto_front
from compare.stats import median_ci, tied
from compare.work import INTERPOLATED, ir_flops, lighting_flops, work_counts

W, H, FOVY, DEPTH = 64, 48, 40.0, 3.0


def quad_scene(lights=2, separate_specular=False, marker=True):
    """A square of side 1.2 facing the camera at z = -3, drawn as two triangles, with
    ``lights`` lights, and a small unlit triangle (a marker) in front of it."""
    objects = [{"shape": "mesh", "positions": [[-0.6, -0.6, 0], [0.6, -0.6, 0], [0.6, 0.6, 0], [-0.6, 0.6, 0]],
                "faces": [[0, 1, 2], [0, 2, 3]], "transform": [{"translate": [0.1, 0.05, -DEPTH]}],
                "material": {"specular": [0.5, 0.5, 0.5], "shininess": 20.0}}]
    if marker:
        objects.append({"shape": "mesh", "positions": [[-0.05, -0.05, 0], [0.05, -0.05, 0], [0.0, 0.05, 0]],
                        "faces": [[0, 1, 2]], "lit": False, "transform": [{"translate": [-0.3, -0.3, -2.0]}]})
    return lm.load_scene({"camera": {"width": W, "height": H, "fovy": FOVY},
                          "light_model": {"separate_specular": separate_specular},
                          "lights": [{"position": [0.3 * k, 0.5, 1.0, 0.0], "diffuse": [0.4, 0.4, 0.4]}
                                     for k in range(lights)],
                          "objects": objects})


def covered_pixel_centres(x0, x1, y0, y1, depth):
    """Pixel centres inside the projection of the eye-space rectangle [x0, x1] × [y0, y1] at
    z = -depth, counted from gluPerspective's definition (not from localmodel)."""
    f = 1.0 / math.tan(math.radians(FOVY) / 2.0)
    aspect = W / H
    cols = (np.arange(W) + 0.5) / W * 2.0 - 1.0          # x_ndc of the centres
    rows = 1.0 - (np.arange(H) + 0.5) / H * 2.0          # y_ndc, row 0 at the top
    inside_x = (cols > x0 * f / aspect / depth) & (cols < x1 * f / aspect / depth)
    inside_y = (rows > y0 * f / depth) & (rows < y1 * f / depth)
    return int(inside_x.sum() * inside_y.sum())


def test_work_counts_follow_each_technique_exactly():
    scene = quad_scene(lights=2, marker=False)
    vis = lm.visibility(scene)
    fragments = covered_pixel_centres(-0.5, 0.7, -0.55, 0.65, DEPTH)
    assert 500 < fragments < W * H
    for mode in lm.MODES:
        w = work_counts(scene, vis, mode)
        assert w["triangles"] == 2 and w["triangles_covering"] == 2
        assert w["vertices_lit"] == 4 and w["lights"] == 2
        assert w["fragments"] == w["fragments_lit"] == fragments
        expected = {"flat": 4 * 2, "gouraud": 4 * 2, "phong": fragments * 2}[mode]     # lit points × lights
        assert w["light_evaluations"] == expected, mode
        assert w["interpolated_per_fragment"] == {"flat": 0, "gouraud": 3, "phong": 6}[mode]
        assert w["flops_per_frame"] == w["light_evaluations"] * w["flops_per_evaluation"] > 0


def test_unlit_objects_add_triangles_and_fragments_but_no_lighting():
    scene = quad_scene(lights=1, marker=True)
    vis = lm.visibility(scene)
    w = work_counts(scene, vis, "phong")
    g = work_counts(scene, vis, "gouraud")
    assert w["triangles"] == 3 and g["vertices_lit"] == 4                       # the marker's 3 vertices are not lit
    assert w["fragments"] > w["fragments_lit"] == w["light_evaluations"]        # its fragments are not lit either


def test_the_seeds_centroid_flat_lights_each_face_once_and_separate_specular_interpolates_two_colours():
    doc = quad_scene(lights=3, marker=False).document
    doc["options"] = {"flat": "centroid"}
    scene = lm.load_scene(doc)
    vis = lm.visibility(scene)
    assert work_counts(scene, vis, "flat")["light_evaluations"] == 2 * 3        # faces × lights
    sep = quad_scene(lights=1, separate_specular=True, marker=False)
    assert work_counts(sep, lm.visibility(sep), "gouraud")["interpolated_per_fragment"] == 6
    assert INTERPOLATED["gouraud"] == 3


def test_flops_per_evaluation_are_read_from_the_kernels_ir_and_follow_what_the_scene_needs():
    plain = quad_scene(lights=1, marker=False)
    doc = plain.document
    doc["lights"][0].update(position=[0.0, 0.5, 1.0, 1.0], spot_cutoff=30.0, spot_exponent=2.0,
                            spot_direction=[0.0, 0.0, -1.0], attenuation=[1.0, 0.2, 0.1])
    spot = lm.load_scene(doc)
    assert lighting_flops(spot, "phong") > lighting_flops(plain, "phong") > 0
    assert lighting_flops(plain, "phong") != lighting_flops(plain, "gouraud")  # unit normals take another path
    assert ir_flops("%1 = fadd <16 x float> %a, %b\n%2 = call <16 x float> @llvm.fma.v16f32(<16 x float> %1)") == 3
    assert ir_flops("fma.rn.f32 %f1, %f2, %f3, %f4;\nadd.f32 %f5, %f1, %f1;") == 3


@pytest.mark.parametrize("n", [6, 10, 20, 57, 200])
def test_the_median_interval_is_the_order_statistics_binomial_interval(n):
    xs = list(np.random.default_rng(n).permutation(np.arange(1.0, n + 1)))
    med, lo, hi = median_ci(xs)
    assert med == (n + 1) / 2
    # the largest k with P(B <= k - 1) <= 2.5 %, B ~ Binomial(n, 1/2): [x_k, x_(n-k+1)]
    k = max(k for k in range(1, n // 2 + 1) if binom.cdf(k - 1, n, 0.5) <= 0.025)
    assert (lo, hi) == (float(k), float(n - k + 1))
    assert 1 - 2 * binom.cdf(k - 1, n, 0.5) >= 0.95


def test_the_median_interval_covers_the_true_median_at_least_95_percent_of_the_time():
    rng = np.random.default_rng(7)
    hits = sum(lo <= math.log(2) <= hi for _, lo, hi in (median_ci(rng.exponential(size=25)) for _ in range(2000)))
    assert hits / 2000 >= 0.945


def row(mode, level, error, ms, ci, flops, triangles=None):
    return {"mode": mode, "level": level, "de2000_mean": error, "kernel_ms": ms, "kernel_ms_ci": list(ci),
            "flops_per_frame": flops, "triangles": triangles if triangles is not None else 2 * level * level}


def test_rows_whose_intervals_overlap_are_tied_and_the_cheapest_of_them_is_the_least_work():
    rows = [row("gouraud", 8, 0.9, 1.00, (0.95, 1.05), 500),      # fastest by median, but not least work
            row("gouraud", 16, 0.5, 1.02, (0.97, 1.08), 2000),
            row("gouraud", 6, 0.95, 1.04, (1.00, 1.07), 300),     # tied with the fastest, least work
            row("gouraud", 64, 0.1, 3.0, (2.9, 3.1), 30000),      # clearly slower
            row("phong", 4, 2.0, 0.5, (0.45, 0.55), 100)]
    assert tied([0.95, 1.05], [1.0, 1.07]) and not tied([0.95, 1.05], [2.9, 3.1])
    assert tied([0.95, 1.05], [1.2, 1.3]) and not tied([0.95, 1.05], [1.2, 1.3], margin=0.0)   # the margin
    eq = {(e["mode"], e["threshold"]): e for e in equal_quality(rows)}
    assert eq["gouraud", 1.0]["level"] == 6 and eq["gouraud", 1.0]["tied_with"] == [8, 16]
    assert eq["phong", 1.0]["level"] is None and eq["phong", 2.3]["level"] == 4
    # the same rows in any order give the same choice
    again = {(e["mode"], e["threshold"]): e for e in equal_quality(rows[::-1])}
    assert again["gouraud", 1.0]["level"] == 6


def test_the_pareto_front_never_ranks_a_difference_inside_the_intervals():
    rows = [row("gouraud", 8, 0.9, 1.00, (0.95, 1.05), 500),
            row("gouraud", 16, 0.5, 1.02, (0.97, 1.08), 2000),    # tied in time, more accurate: on the front
            row("gouraud", 6, 0.95, 1.04, (1.00, 1.07), 300),     # tied, less work, least accurate: on the front
            row("flat", 8, 0.95, 0.99, (0.94, 1.06), 600),        # tied, more work than gouraud 6, no better: off
            row("gouraud", 64, 0.1, 3.0, (2.9, 3.1), 30000),
            row("phong", 64, 0.2, 3.05, (2.95, 3.2), 40000)]      # tied with gouraud 64 and worse: off
    front = pareto_front(rows)
    assert {(r["mode"], r["level"]) for r in front} == {("gouraud", 6), ("gouraud", 8), ("gouraud", 16),
                                                         ("gouraud", 64)}
    by = {(r["mode"], r["level"]): r for r in front}
    assert set(by["gouraud", 8]["tied_with"]) == {"gouraud 16", "gouraud 6"}
    assert by["gouraud", 64]["tied_with"] == []
    # without intervals, the same rows are ranked by their medians alone
    point = [{**r, "kernel_ms_ci": None} for r in rows]
    assert ("gouraud", 6) not in {(r["mode"], r["level"]) for r in pareto_front(point)}


def test_the_tie_margin_ties_what_the_next_run_would_not_repeat(monkeypatch):
    """Times within the tie margin of each other's interval are tied (the run-to-run
    reproducibility); with margin 0 only overlapping intervals are."""
    fast = row("gouraud", 16, 0.5, 1.00, (0.98, 1.02), 2000)          # faster, more work, more accurate
    slow = row("gouraud", 8, 0.9, 1.20, (1.18, 1.22), 500)           # 18 % slower: inside a 25 % margin
    both = lambda: {(r["mode"], r["level"]) for r in pareto_front([fast, slow])}  # noqa: E731
    assert stats.TIE_MARGIN == 0.25 and stats.tie_margin() == 0.25
    assert both() == {("gouraud", 8), ("gouraud", 16)}                # tied: work decides, both on the front
    assert cost_order(slow, fast) == -1                      # less work wins a tie
    monkeypatch.setenv("SHADECMP_TIE_MARGIN", "0")
    assert stats.tie_margin() == 0.0
    assert cost_order(slow, fast) == 1                       # not tied: the median decides
    assert both() == {("gouraud", 16)}                                # faster and more accurate: 8 is off
    monkeypatch.setenv("SHADECMP_TIE_MARGIN", "0.1")
    assert not tied(fast["kernel_ms_ci"], slow["kernel_ms_ci"])
    monkeypatch.setenv("SHADECMP_TIE_MARGIN", "fast")
    with pytest.raises(ValueError, match="SHADECMP_TIE_MARGIN must be a number"):
        stats.tie_margin()


def test_cost_order_uses_the_median_only_outside_the_intervals_and_work_inside():
    a, b = row("x", 1, 0, 1.0, (0.9, 1.1), 10), row("y", 1, 0, 1.05, (1.0, 1.1), 5)
    assert cost_order(a, b) == 1 and cost_order(b, a) == -1      # tied: b has less work
    c = row("z", 1, 0, 2.0, (1.9, 2.1), 1)
    assert cost_order(a, c) == -1                                         # clearly faster, more work
    assert cost_order(a, dict(a)) == 0
