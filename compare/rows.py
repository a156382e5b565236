"""Reading result rows: costs and their intervals, ties, the Pareto front, equal quality,
the coarse level, the noise-corrected RMSE and the equal-time crossover.

A row is a plain dict, one per configuration, as :func:`compare.analysis.evaluate_modes`
writes it: ``mode``, ``level``, ``triangles``, the work counts (``flops_per_frame``, ...),
times in ms with their 95 % intervals (``kernel_ms`` and ``kernel_ms_ci``, ...) and the
metrics of :data:`compare.metrics.METRICS`. Everything here reads such rows and returns new
plain data; nothing renders, times or measures an image, and the only import is
:mod:`compare.stats` (ties), so that a study's aggregation and a report's wording use the
same rules without loading a renderer.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from .stats import tied

__all__ = ["COST", "WORK", "interval", "rows_tied", "cost_order", "row_label", "pareto_front", "near_front",
           "equal_quality", "coarse_level", "debiased_rmse", "crossover"]

COST = "kernel_ms"
"""The cost axis of the Pareto front and the equal-quality table: the technique's time."""

WORK = ("flops_per_frame", "triangles")
"""What breaks a tie of times, in order: the least work is the cheapest."""


# ---- Costs and ties ----------------------------------------------------------------------------

def interval(row: dict, cost: str) -> list[float]:
    """A row's ``[low, high]`` of ``cost``: its ``<cost>_ci``, or ``[value, value]`` for a
    cost without an interval (work counts)."""
    ci = row.get(f"{cost}_ci")
    return list(ci) if ci else [row[cost], row[cost]]


def rows_tied(a: dict, b: dict, cost: str) -> bool:
    """:func:`compare.stats.tied` for two rows: measured times (with their intervals) within
    the tie margin; values without an interval only when equal."""
    measured = bool(a.get(f"{cost}_ci")) and bool(b.get(f"{cost}_ci"))
    return tied(interval(a, cost), interval(b, cost), None if measured else 0.0)


def cost_order(a: dict, b: dict, cost: str = COST, work: Sequence[str] = WORK) -> int:
    """−1 when ``a`` is cheaper than ``b``, 1 when ``b`` is, 0 when they cost the same.

    By the median of ``cost`` when the two times are not tied (:func:`compare.stats.tied`:
    their intervals ``<cost>_ci`` within the tie margin); when they are, the work decides
    (``work``, in order: flops per frame, then triangles); 0 when that is equal too.

    >>> a = {"kernel_ms": 1.0, "kernel_ms_ci": [0.9, 1.1], "flops_per_frame": 900}
    >>> b = {"kernel_ms": 1.05, "kernel_ms_ci": [1.0, 1.1], "flops_per_frame": 500}
    >>> cost_order(a, b)                    # tied in time: b does less work
    1
    """
    if not rows_tied(a, b, cost):
        return -1 if a[cost] < b[cost] else 1
    for w in work:
        x, y = a.get(w), b.get(w)
        if x is not None and y is not None and x != y:
            return -1 if x < y else 1
    return 0


def row_label(r: dict) -> str:
    """``"gouraud 16"`` (mode and level), or the mode alone without a level."""
    return f"{r['mode']} {r['level']}" if r.get("level") is not None else str(r["mode"])


# ---- The Pareto front and equal quality -------------------------------------------------------

def pareto_front(rows: Sequence[dict], cost: str = COST, error: str = "de2000_mean",
                 work: Sequence[str] = WORK) -> list[dict]:
    """The rows no other row dominates, cheapest first: copies, each with ``tied_with``
    (the other front rows whose time is tied with its own, :func:`compare.stats.tied`).

    ``a`` dominates ``b`` when it is at most as costly (:func:`cost_order` ≤ 0) and at
    most as wrong, and better in one of the two: a difference of times inside their
    intervals is no difference, and ties of time are broken by work.
    """
    def dominates(a, b):
        c = cost_order(a, b, cost, work)
        return c <= 0 and a[error] <= b[error] and (c < 0 or a[error] < b[error])

    front = [r for r in rows if not any(dominates(o, r) for o in rows if o is not r)]
    front = sorted(front, key=lambda r: (r[cost], r[error]))
    return [{**r, "tied_with": [row_label(o) for o in front if o is not r and rows_tied(r, o, cost)]} for r in front]


def near_front(rows: Sequence[dict], cost: str = COST, error: str = "de2000_mean",
               work: Sequence[str] = WORK) -> list[bool]:
    """Per row, whether a tighter interval of its cost could change what the page says:
    it and a row of the Pareto front (:func:`pareto_front`; the row itself or another) are
    tied (:func:`rows_tied`) while their medians are not, so that narrower intervals could
    untie them, and with that move a row onto or off the front or change the front's ties.

    Where two medians are themselves within the tie margin, the rows are tied however
    many runs are taken; where the intervals do not tie, a narrower one cannot tie them.
    Either way that pair is settled. A row all of whose pairs with the front are settled
    is measured no more by the stopping rule of OpenGL's timing
    (:func:`compare.timing.time_opengl_rows`).

    >>> rows = [{"mode": "a", "level": 1, "ms": 1.0, "ms_ci": [0.9, 1.1], "e": 1.0},
    ...         {"mode": "b", "level": 1, "ms": 5.0, "ms_ci": [4.0, 6.0], "e": 2.0},
    ...         {"mode": "c", "level": 1, "ms": 1.1, "ms_ci": [1.0, 1.2], "e": 3.0},
    ...         {"mode": "d", "level": 1, "ms": 1.6, "ms_ci": [1.0, 2.4], "e": 4.0}]
    >>> near_front(rows, "ms", "e", work=())    # a front; b far; c tied with a at its median; d undecided
    [True, False, False, True]
    """
    front = pareto_front(rows, cost, error, work)
    keys = {(r["mode"], r.get("level")) for r in front}
    on_front = [(r["mode"], r.get("level")) in keys for r in rows]

    def undecided(a: dict, b: dict) -> bool:
        return rows_tied(a, b, cost) and not tied([a[cost], a[cost]], [b[cost], b[cost]])

    near = [False] * len(rows)
    for i, r in enumerate(rows):
        for j, o in enumerate(rows):
            if i != j and (on_front[i] or on_front[j]) and undecided(r, o):
                near[i] = True
                break
    return near


def equal_quality(rows: Sequence[dict], thresholds: Sequence[float] = (1.0, 2.3), error: str = "de2000_mean",
                  cost: str = COST, work: Sequence[str] = WORK) -> list[dict]:
    """For each mode and threshold, the cheapest row with ``error`` at most the threshold
    (``None`` fields where no level reaches it).

    Cheapest: of the rows whose time is tied with the fastest one's (:func:`compare.stats.tied`),
    the one with the least work (flops per frame, then triangles). ``tied_with`` lists the
    other levels tied in time with the fastest.
    """
    out = []
    for mode in dict.fromkeys(r["mode"] for r in rows):
        for t in thresholds:
            ok = [r for r in rows if r["mode"] == mode and r[error] is not None and r[error] <= t]
            best, tied_with = None, []
            if ok:
                fastest = min(ok, key=lambda r: r[cost])
                tied_rows = [r for r in ok if rows_tied(r, fastest, cost)]
                best = min(tied_rows, key=lambda r: (*(r.get(w) or 0 for w in work), r[cost]))
                tied_with = sorted(r["level"] for r in tied_rows if r is not best and r["level"] is not None)
            out.append({"mode": mode, "threshold": t, "error": error, "level": best and best["level"],
                        "triangles": best and best["triangles"], "cost": cost, cost: best and best[cost],
                        f"{cost}_ci": best and interval(best, cost),
                        **{w: best and best.get(w) for w in work if w != "triangles"},
                        "value": best and best[error], "tied_with": tied_with})
    return out


def coarse_level(rows: Sequence[dict], own_level: int | None) -> int | None:
    """The level whose images teach most: the finest where Gouraud still fails at the
    highlight (mean ΔE00 > 2.3 there), else the level nearest 16; never the scene's own."""
    levels = sorted({r["level"] for r in rows if r["level"] != own_level})
    if not levels:
        return None
    fails = [r["level"] for r in rows if r["mode"] == "gouraud" and r["level"] != own_level
             and (r.get("highlight_de2000_mean") or 0) > 2.3]
    return max(fails) if fails else min(levels, key=lambda n: abs(math.log(n / 16)))


# ---- Against a noisy reference ----------------------------------------------------------------

def debiased_rmse(rmse: float, noise_rmse: float | None) -> float:
    """RMSE against a noisy reference overstates the error by its noise: sqrt(rmse² − σ²).

    >>> round(debiased_rmse(0.05, 0.03), 12)
    0.04
    """
    if noise_rmse is None:
        return rmse
    return math.sqrt(max(rmse * rmse - noise_rmse * noise_rmse, 0.0))


def crossover(curve: Sequence[dict], total_rows: Sequence[dict], error: str = "rmse_debiased") -> list[dict]:
    """For each local mode (rows against the physical reference), the path tracer's run time
    at which its error falls to the mode's total error (log-log interpolation on the
    curve); ``None`` when the curve never gets there, and the mode's own frame time."""
    pts = sorted((c["seconds"], c[error]) for c in curve)
    out = []
    for r in total_rows:
        target = debiased_rmse(r["rmse"], r.get("noise_rmse")) if error == "rmse_debiased" else r[error]
        t_cross, first = None, False
        for (t0, e0), (t1, e1) in zip(pts, pts[1:]):
            if e0 >= target >= e1 and e0 > 0 and e1 > 0 and t0 > 0 and t1 > 0 and e0 != e1:
                f = (math.log(e0) - math.log(target)) / (math.log(e0) - math.log(e1))
                t_cross = math.exp(math.log(t0) + f * (math.log(t1) - math.log(t0)))
                break
        if pts and pts[0][1] <= target:
            t_cross, first = pts[0][0], True      # already at the first point
        out.append({"mode": r["mode"], "level": r.get("level"), "total_error": target, "frame_ms": r["frame_ms"],
                    "crossover_s": t_cross, "at_first_point": first,
                    "time_ratio": (t_cross * 1e3 / r["frame_ms"]) if t_cross else None})
    return out
