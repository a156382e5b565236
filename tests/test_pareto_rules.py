"""The Pareto front's and the equal-quality table's rules on hand-made rows (compare.analysis).

A row dominates another when it is at most as costly (a time tied within the intervals
counts as equal, and work breaks the tie) and at most as wrong, and better in one of the
two. The equal-quality table takes, per mode and threshold, the cheapest row whose error is
at most the threshold. Each test below fails if one comparison of those rules is made
strict or loose (tools/mutants.toml: ``pareto-tied-cost``, ``pareto-equal-error``,
``equal-quality-threshold``).
"""

from __future__ import annotations

from compare.rows import equal_quality, pareto_front


def row(mode, level, error, ms, ci, flops, triangles):
    """A measured row: mean ΔE00 ``error``, kernel time ``ms`` (median) with its 95 % interval
    ``ci``, work in flops per frame and triangles."""
    return {"mode": mode, "level": level, "de2000_mean": error, "kernel_ms": ms, "kernel_ms_ci": list(ci),
            "flops_per_frame": flops, "triangles": triangles}


def on_front(rows):
    return {(r["mode"], r["level"]) for r in pareto_front(rows)}


# ---- The Pareto front -----------------------------------------------------------------------

def test_a_row_tied_in_cost_and_work_but_less_accurate_leaves_the_front():
    accurate = row("phong", 8, 0.5, 1.00, (0.95, 1.05), 500, 128)
    worse = row("gouraud", 8, 0.9, 0.99, (0.94, 1.04), 500, 128)       # faster median, inside the interval
    assert on_front([accurate, worse]) == {("phong", 8)}
    assert on_front([worse, accurate]) == {("phong", 8)}


def test_a_dearer_row_of_equal_error_leaves_the_front():
    cheap = row("gouraud", 16, 0.5, 1.00, (0.98, 1.02), 2000, 512)
    dear = row("phong", 16, 0.5, 2.00, (1.96, 2.04), 4000, 512)        # slower, clearly: not tied
    assert on_front([cheap, dear]) == {("gouraud", 16)}
    assert on_front([dear, cheap]) == {("gouraud", 16)}


def test_a_row_of_equal_error_and_tied_time_but_more_work_leaves_the_front():
    light = row("gouraud", 16, 0.5, 1.00, (0.95, 1.05), 2000, 512)
    heavy = row("phong", 16, 0.5, 0.99, (0.94, 1.04), 3000, 512)       # tied time, more flops
    assert on_front([light, heavy]) == {("gouraud", 16)}


def test_rows_equal_in_cost_work_and_error_both_stay_on_the_front():
    a = row("gouraud", 8, 0.5, 1.00, (0.95, 1.05), 500, 128)
    b = row("flat", 8, 0.5, 1.01, (0.96, 1.06), 500, 128)
    front = pareto_front([a, b])
    assert {(r["mode"], r["level"]) for r in front} == {("gouraud", 8), ("flat", 8)}
    assert all(r["tied_with"] for r in front)


def test_a_cheaper_but_less_accurate_row_stays_on_the_front():
    cheap = row("gouraud", 8, 0.9, 1.00, (0.98, 1.02), 500, 128)
    accurate = row("phong", 8, 0.5, 2.00, (1.96, 2.04), 4000, 128)
    assert on_front([cheap, accurate]) == {("gouraud", 8), ("phong", 8)}


# ---- The equal-quality table ----------------------------------------------------------------

def chosen(rows, threshold):
    [entry] = [e for e in equal_quality(rows, thresholds=(threshold,)) if e["mode"] == rows[0]["mode"]]
    return entry["level"]


def test_a_row_whose_error_equals_the_threshold_reaches_it():
    assert chosen([row("gouraud", 8, 1.0, 1.00, (0.98, 1.02), 500, 128)], 1.0) == 8
    assert chosen([row("gouraud", 8, 1.0 + 1e-12, 1.00, (0.98, 1.02), 500, 128)], 1.0) is None


def test_of_two_rows_of_equal_error_the_dearer_is_not_chosen():
    cheap = row("gouraud", 16, 0.5, 1.00, (0.98, 1.02), 2000, 512)
    dear = row("gouraud", 32, 0.5, 2.00, (1.96, 2.04), 8000, 2048)
    assert chosen([dear, cheap], 1.0) == 16
    assert chosen([cheap, dear], 1.0) == 16


def test_of_rows_tied_in_time_the_least_work_is_chosen_and_the_others_listed():
    fast = row("gouraud", 16, 0.5, 1.00, (0.95, 1.05), 2000, 512)
    light = row("gouraud", 8, 0.9, 1.02, (0.97, 1.07), 500, 128)       # tied with the fastest, less work
    [entry] = [e for e in equal_quality([fast, light], thresholds=(1.0,))]
    assert entry["level"] == 8 and entry["tied_with"] == [16]
