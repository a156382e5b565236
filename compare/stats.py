"""The statistics of a measured time: a median's confidence interval, when a measurement
has converged, and when two times are tied (docs/design.md §5, "our time").

Every time shadecmp reports is the **median of repeated warm measurements with a 95 %
confidence interval** (:func:`median_ci`: order statistics, distribution-free). A
measurement is repeated until the interval's half-width is at most
:data:`TARGET_HALF_WIDTH` of the median (:func:`converged`), or until :data:`MAX_RUNS` runs
or :data:`MAX_SECONDS` of measuring (:mod:`compare.timing` applies the cap). Two times are
**tied** (:func:`tied`) when their intervals come within :data:`TIE_MARGIN` of each other:
an interval says how well one run pins a median, not how well the next run repeats it, and
on a shared machine the next run's medians move by more than the interval.

Pure: the standard library only (no renderer, no numpy), so that reading rows
(:mod:`compare.rows`) and wording a report (:mod:`compare.report`) need nothing else.
"""

from __future__ import annotations

import functools
import math
import os
import statistics
from collections.abc import Sequence

__all__ = ["CONFIDENCE", "TARGET_HALF_WIDTH", "MIN_RUNS", "MAX_RUNS", "MAX_SECONDS", "TIE_MARGIN",
           "median_ci", "converged", "summary", "tie_margin", "tied"]

CONFIDENCE = 0.95
"""The confidence of every interval of a median."""
TARGET_HALF_WIDTH = 0.05
"""Repeat until the interval's half-width is at most this share of the median."""
MIN_RUNS = 10
"""The fewest runs of a measurement before its interval is asked whether it converged."""
MAX_RUNS = 400
MAX_SECONDS = 3.0
"""The cap of one measurement: at most this many runs, or this many seconds measuring."""
TIE_MARGIN = 0.25
"""Times within this share of each other's interval are tied (``SHADECMP_TIE_MARGIN``
overrides it): the run-to-run reproducibility of a median on this class of machine.
Measured on a 2-core shared machine, three consecutive ``shadecmp report seed-example-2``
runs: a configuration's kernel-time median moved by a median 24 % between runs (12 % after
dividing each run by its own geometric mean, up to 55 %), while each run's 95 % intervals
were ±5 %. With intervals alone, the Pareto front's membership changed from run to run;
with this margin it did not (``python benchmarks/reproducibility.py`` measures a machine's
own)."""


# ---- A median and its interval -----------------------------------------------------------------

def median_ci(samples: Sequence[float], confidence: float = CONFIDENCE) -> tuple[float, float, float]:
    """``(median, low, high)``: the sample median and a distribution-free confidence
    interval for the population median from order statistics.

    With n sorted samples x₍₁₎ ≤ … ≤ x₍ₙ₎, the interval is [x₍ₖ₎, x₍ₙ₋ₖ₊₁₎] with the
    largest k such that P(B ≤ k − 1) ≤ (1 − confidence)/2, B ~ Binomial(n, ½); its coverage
    is 1 − 2 P(B ≤ k − 1) ≥ ``confidence``. Fewer than 6 samples cannot reach 95 %: the
    interval is then [min, max] (coverage 1 − 2^(1−n)).

    References: Conover, W. J. (1999). Practical Nonparametric Statistics, 3rd ed., §3.2.

    >>> median_ci([5.0, 1.0, 3.0, 2.0, 4.0, 6.0, 7.0, 8.0, 9.0, 10.0])
    (5.5, 2.0, 9.0)
    """
    xs = sorted(float(x) for x in samples)
    n = len(xs)
    if n == 0:
        raise ValueError("median_ci: no samples")
    med = statistics.median(xs)
    k = _order_statistic(n, confidence)
    if k == 0:
        return med, xs[0], xs[-1]
    return med, xs[k - 1], xs[n - k]


@functools.lru_cache(maxsize=4096)
def _order_statistic(n: int, confidence: float) -> int:
    """The k of :func:`median_ci` for n samples (0: none reaches ``confidence``).

    P(B ≤ k) for B ~ Binomial(n, ½) is Σ_{i ≤ k} C(n, i) / 2ⁿ, summed in integers and
    divided once (Python's int division rounds correctly at any n). It depends on n alone,
    so it is computed once per n (a sweep's convergence test asks thousands of times)."""
    alpha = (1.0 - confidence) / 2.0
    k, below = 0, 0                       # below = Σ_{i < k+1} C(n, i), the count of P(B ≤ k)
    while k + 1 <= n // 2:
        below += math.comb(n, k)
        if below / 2 ** n > alpha:        # P(B ≤ k) = P(B ≤ (k+1) − 1) too large: k+1 fails
            break
        k += 1
    return k


def summary(prefix: str, values: Sequence[float]) -> dict:
    """``{prefix: median, prefix + "_ci": [low, high]}`` of :func:`median_ci` (a row's columns)."""
    med, lo, hi = median_ci(values)
    return {prefix: med, f"{prefix}_ci": [lo, hi]}


def converged(samples: Sequence[float], min_runs: int = MIN_RUNS, target: float = TARGET_HALF_WIDTH) -> bool:
    """Whether a measurement may stop: at least ``min_runs`` samples, and the interval's
    half-width (the larger side) at most ``target`` × |median|."""
    if len(samples) < min_runs:
        return False
    med, lo, hi = median_ci(samples)
    return max(med - lo, hi - med) <= target * abs(med)


# ---- Ties --------------------------------------------------------------------------------------

def tie_margin() -> float:
    """:data:`TIE_MARGIN`, or ``$SHADECMP_TIE_MARGIN`` when set (a share ≥ 0; 0: intervals
    that overlap, nothing more)."""
    value = os.environ.get("SHADECMP_TIE_MARGIN", "").strip()
    if value:
        try:
            margin = float(value)
        except ValueError:
            margin = -1.0
        if not margin >= 0.0:
            raise ValueError(f"SHADECMP_TIE_MARGIN must be a number ≥ 0 (got {value!r})")
        return margin
    return TIE_MARGIN


def tied(a: Sequence[float] | None, b: Sequence[float] | None, margin: float | None = None) -> bool:
    """Whether two times ``[low, high]`` are a difference inside the noise: the higher low
    end is at most ``1 + margin`` times the lower high end (``margin`` 0: the intervals
    overlap; default :func:`tie_margin`). A missing interval ties with anything.

    >>> tied([0.95, 1.05], [1.2, 1.3]), tied([0.95, 1.05], [1.2, 1.3], margin=0.0)
    (True, False)
    """
    if a is None or b is None:
        return True
    margin = tie_margin() if margin is None else margin
    return max(a[0], b[0]) <= min(a[1], b[1]) * (1.0 + margin)
