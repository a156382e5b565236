"""The constants of the metrics (docs/design.md §5): ε of the relative errors, one
just-noticeable difference of CIEDE2000, and the significance rule against a reference's
noise."""

from __future__ import annotations

__all__ = ["EPSILON", "JND_CIEDE2000", "SIGNIFICANCE_SIGMAS"]

EPSILON: float = 1e-2
"""ε of relMSE, SMAPE and the relative luminance map (docs/design.md §5)."""

JND_CIEDE2000: float = 2.3
"""One just-noticeable difference. 2.3 is Mahy et al.'s (1994) estimate for ΔE*ab;
docs/design.md §5 applies it to ΔE00."""

SIGNIFICANCE_SIGMAS: float = 3.0
"""An error below this many standard deviations of the reference's noise is not
significant (docs/design.md §5)."""
