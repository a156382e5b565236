"""CIEDE2000 of linear sRGB images written out for the tests, not taken from compare.metrics."""

from __future__ import annotations

import numpy as np


def de2000_by_hand(test, ref):
    """CIEDE2000 of linear sRGB pixels: RGB -> XYZ by the matrix derived from the sRGB
    primaries and D65 (IEC 61966-2-1's, unrounded), XYZ -> L*a*b* (white Y = 1), then
    colour-science's CIE 2000 difference (checked against Sharma et al. in test_metrics)."""
    import colour

    space = colour.RGB_COLOURSPACES["sRGB"]
    M = colour.normalised_primary_matrix(space.primaries, space.whitepoint)
    white = colour.CCS_ILLUMINANTS["CIE 1931 2 Degree Standard Observer"]["D65"]
    with colour.domain_range_scale("reference"):
        lab = [colour.XYZ_to_Lab(np.einsum("ij,...j->...i", M, x), white) for x in (test, ref)]
        return np.asarray(colour.delta_E(lab[0], lab[1], method="CIE 2000"))
