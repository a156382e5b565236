"""The bounds the stability judge holds the lighting kernel to (:mod:`compare.stability.judge`)."""

from __future__ import annotations

import numpy as np

__all__ = ["BAND", "DISCONTINUITY_REASON", "EPS32", "F32_MAX", "F64_MAX", "FLOAT32_BOUND", "FLOAT64_BOUND",
           "FLOOR_FRACTION", "VERDICTS"]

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

VERDICTS = ("ok", "precision loss", "undefined (documented)", "fail")
