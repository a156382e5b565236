"""The bounds the stability judge holds the lighting kernel to (:mod:`compare.stability.judge`)."""

from __future__ import annotations

import numpy as np

__all__ = ["BAND", "DISCONTINUITY_REASON", "EPS32", "F32_MAX", "F64_MAX", "FLOAT32_BOUND", "FLOAT64_BOUND",
           "FLOOR_FRACTION", "FLUSH_REASON", "RANGE_REASON", "VERDICTS", "beyond_range"]

FLOAT32_BOUND = 3e-5
"""Relative error bound of the float32 kernel where the equation is well conditioned
(shininess up to GL's 128 amplifies the 1.2e-7 rounding of unit vectors 128-fold)."""

FLOAT64_BOUND = 1e-12
"""Relative error bound of the float64 kernel where the equation is well conditioned."""

FLOOR_FRACTION = 0.05
"""Relative errors are measured against max(|r|, FLOOR_FRACTION · the case's scale): the
float32 bound then allows FLOAT32_BOUND · FLOOR_FRACTION = 1.5e-6 of the scale, absolute,
for values near zero (a dot product of unit vectors rounds at 1.2e-7)."""

BAND = 1e-6
"""Points this close to a discontinuity of the equation (|n̂·L|, the cone edge, n·h for
shininess below 1) may come out on either side: their errors are reported apart."""

DISCONTINUITY_REASON = (
    "points within 1e-6 of a discontinuity of the equation (the terminator n·L = 0 where the gate f_i and "
    "max(n·L, 0) switch, a spot cone's edge, n·h = 0 for shininess below 1) fall on either side by rounding: "
    "there the error reaches the size of the jump (reported as band_abs_err, at most the case's scale); "
    "every other point is within the bound")

EPS32 = 2.0 ** -24          # float32 unit roundoff
F32_MAX = float(np.finfo(np.float32).max)
F64_MAX = float(np.finfo(np.float64).max)

RANGE_REASON = ("the value exceeds float32's range (3.4e38): the kernel saturates there (documented) and float64 "
                "holds the true value")
"""The "range" reason: why a point beyond float32's range (:func:`beyond_range`, above it) is
not held to :data:`FLOAT32_BOUND`."""

FLUSH_REASON = ("the value is below float32's smallest normal number (1.2e-38): the kernel flushes it to 0 there "
                "(documented) and float64 holds it")
"""The same below the range: a colour under float32's smallest normal number."""


def beyond_range(peak, colour, precision: str = "float32") -> np.ndarray:
    """The "range" rule, per point: whether the equation leaves a precision's range there.

    Above the range, the kernel saturates every product and sum at ± the precision's largest
    finite value (documented, :data:`RANGE_REASON`); below it, a result under the smallest
    normal number flushes to 0. Either way its relative error there is up to 1 and no
    precision bound (:data:`FLOAT32_BOUND`, :data:`FLOAT64_BOUND`) applies. The stability
    judge measures such points apart (``range_points``); the property tests leave them out
    of their bounds. One rule for both.

    Parameters
    ----------
    peak : (N,) array, float64 or longdouble
        The largest magnitude the true evaluation forms at each point on the way to its
        colour (the attenuation, att·spot, the power, each light's weighted terms, the
        sums): ``reference_colour(..., peak=True)`` of :mod:`compare.stability.judge`.
    colour : (N, 3) array, float64 or longdouble
        The true colour at the same points, linear RGB, after GL's clamps where clamping
        is on.
    precision : "float32" or "float64"

    Returns
    -------
    (N,) bool
        True where ``peak`` exceeds the precision's largest finite value (3.4e38 for
        float32, 1.8e308 for float64), or where the colour's largest channel is non-zero
        but below its smallest normal number (1.2e-38, 2.2e-308). NaN counts as neither.

    Example
    -------
    >>> beyond_range(np.array([2.1e276, 1.0, 1e-60]), np.array([[2.1e276, 0, 0], [1.0, 0, 0], [1e-60, 0, 0]])).tolist()
    [True, False, True]
    """
    info = {"float32": np.finfo(np.float32), "float64": np.finfo(np.float64)}[precision]
    with np.errstate(invalid="ignore"):
        top = np.asarray(peak, np.longdouble)
        largest = np.abs(np.asarray(colour, np.longdouble)).max(axis=-1)
        return (top > float(info.max)) | ((largest > 0) & (largest < float(info.tiny)))


VERDICTS = ("ok", "precision loss", "undefined (documented)", "fail")
