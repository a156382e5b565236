"""The spotlight's cone rule, one for every tier, and the spotlight factor (GL 2.1 §2.14.1).

spot_i = (−L_i·ŝ_i)^e inside the cone, where −L_i·ŝ_i ≥ cos(cutoff) (the boundary is
inside), 0 outside, and 1 for a cutoff of 180 (no spotlight); applied to directional
lights too, as Mesa does.

- :func:`cos_cutoff`: cos(cutoff), exactly 0 at 90° and 1 at 0°;
- :func:`spot_cone`: which test decides "inside" (the cosine, or 1 − cos(angle) for cones
  narrower than :data:`NARROW_CUTOFF`) and its threshold. Host arithmetic (float64), used by
  the local model and the exact tier (through :func:`~localmodel.lighting.light`) and by the
  physical tier's ``glspot`` emitter (``reference.plugins.glspot``);
- :func:`_spot_factor`: the factor in the kernel (Dr.Jit), with the power from 1 − cos for
  exponents beyond 128.

Frames and units: cutoffs in degrees; L (from the point towards the light, unit) and ŝ (the
spot axis, unit) in eye space; cosines and the factor are unitless.
"""

from __future__ import annotations

import math

from .._platform import dr
from .numerics import _delta, _dot, _power, _power_near_one

__all__ = ["NARROW_CUTOFF", "cos_cutoff", "spot_cone"]


def cos_cutoff(cutoff_degrees: float) -> float:
    """cos(cutoff) as sin(90° − cutoff): exactly 0 at 90° and 1 at 0°.

    ``cos(radians(90))`` is 6.1e-17, which would put the points exactly perpendicular to
    the spot axis (−L·ŝ = 0) outside a 90° cone; GL 2.1's rule (spot_i = 0 only where
    −L·ŝ < cos(cutoff)) puts them inside.
    """
    return math.sin(math.radians(90.0 - cutoff_degrees))


NARROW_CUTOFF = 1.0
"""Cutoffs (degrees) below this are tested on 1 − cos(angle) instead of the cosine."""


def spot_cone(cutoff_degrees: float) -> tuple[bool, float]:
    """The spotlight's cone test, one rule for every tier (GL 2.1 §2.14.1).

    A point is inside the cone, and lit with (−L·ŝ)^e, where −L·ŝ ≥ cos(cutoff): the
    boundary is inside. Returns ``(narrow, threshold)``:

    - ``narrow`` False: test the cosine, −L·ŝ ≥ ``threshold`` = :func:`cos_cutoff`
      (exactly 0 at 90°, so the points perpendicular to the axis are lit);
    - ``narrow`` True (cutoff below :data:`~localmodel.lighting.cone.NARROW_CUTOFF`): test 1 − cos(angle),
      computed without cancellation as |L + ŝ|²/2, against ``threshold`` =
      1 − cos(cutoff) = 2 sin²(cutoff/2). −L·ŝ rounds to 1 within 3.4e-4 rad in float32,
      so the cosine test would make a 0° cone light a finite one.

    Used by :func:`light` (the local model and the exact tier) and by the physical tier's
    ``glspot`` emitter (``reference.plugins.glspot``).
    """
    if cutoff_degrees < NARROW_CUTOFF:
        return True, 2.0 * math.sin(math.radians(cutoff_degrees) / 2.0) ** 2
    return False, cos_cutoff(cutoff_degrees)


def _spot_factor(t, L, T):
    """OpenGL's spotlight factor (−L·ŝ)^e inside the cone, 0 outside (GL 2.1 §2.14.1),
    with the cone test of :func:`spot_cone` and, for exponents beyond 128, the power from
    1 − cos (``precise_spot``). ``t``: the light's terms (``state._LightTerms``: ŝ, the
    cone test, the exponent); ``L``: unit light vectors, eye space; ``T``: the precision."""
    cos_angle = -_dot(L, t.s_hat)
    if t.narrow:
        inside = _delta(-L, t.s_hat, True, True) <= t.delta_cutoff
    else:
        inside = cos_angle >= t.cos_cutoff
    if t.spot_exp is None:
        return dr.select(inside, 1.0, 0.0)
    if t.precise_spot:
        return dr.select(inside, _power_near_one(_delta(-L, t.s_hat, True, True), t.spot_exp, T), 0.0)
    return dr.select(inside, _power(dr.maximum(cos_angle, 0.0), t.spot_exp, True, T), 0.0)
