"""Colour difference of linear sRGB images: CIEDE2000 and the relative luminance error.

Linear sRGB (IEC 61966-2-1 primaries, D65 whitepoint, no transfer function, white = 1) ->
*CIE XYZ* (white *Y* = 1; ``colour.RGB_to_XYZ``, no decoding, no chromatic adaptation) ->
*CIE L\\*a\\*b\\** (``colour.XYZ_to_Lab``, D65, CIE 1931 2 degree standard observer) ->
``colour.delta_E(method="CIE 2000")`` (Sharma et al. 2005), all through colour-science.

colour-science takes about a second and a half to import, so it is imported when a colour
difference is first computed (:func:`colour_science`): the metric registry, ``shadecmp
--help`` and a report's wording do not load it.

Every step is per pixel, so :func:`delta_E_CIE2000` splits a large array into blocks of
rows that threads compute at once (numpy leaves the interpreter lock in its loops), one
block per core this process may use, each at least :data:`MIN_BLOCK` pixels: the values are
the bits one call over the whole array gives (tested). The call returns when every block
is done, so no colour difference ever runs beside a timed section.

References
----------
-   IEC. (1999). IEC 61966-2-1:1999 - Multimedia systems and equipment - Colour
    measurement and management - Part 2-1: Colour management - Default RGB colour space -
    sRGB.
-   CIE. (2018). CIE 015:2018 Colorimetry, 4th Edition. doi:10.25039/TR.015.2018
-   Sharma, G., Wu, W., & Dalal, E. N. (2005). The CIEDE2000 color-difference formula:
    Implementation notes, supplementary test data, and mathematical observations. Color
    Research & Application, 30(1), 21-30. doi:10.1002/col.20070
"""

from __future__ import annotations

import functools
import os
import threading
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from ..doctor import cpu_count
from .constants import JND_CIEDE2000
from .inputs import Pair

__all__ = ["MIN_BLOCK", "colour_science", "sRGB_colourspace", "CCS_whitepoint_D65", "RGB_to_Lab", "delta_E_CIE2000",
           "RGB_luminance", "de2000_pixels", "de2000_mean", "de2000_p95", "de2000_above_jnd",
           "relative_luminance_error", "relative_pixels"]


MIN_BLOCK = 8192
"""The fewest pixels a thread of :func:`delta_E_CIE2000` takes: below about this, starting
a block costs more than its share of the work saves."""

_SCALE = threading.Lock()
"""Held while colour's domain-range scale is set: the scale is one global of the process,
and two threads setting and restoring it at once could leave one of them computing under a
caller's other scale."""


def colour_science():
    """The ``colour`` module (colour-science), imported on first use (module docstring)."""
    import colour

    return colour


@functools.cache
def CCS_whitepoint_D65() -> np.ndarray:
    """*CIE xy* chromaticity of CIE Illuminant D65, CIE 1931 2 degree standard observer."""
    return colour_science().CCS_ILLUMINANTS["CIE 1931 2 Degree Standard Observer"]["D65"]


@functools.cache
def sRGB_colourspace():
    """The sRGB colourspace (IEC 61966-2-1 primaries, D65 whitepoint) with its RGB <-> XYZ
    matrices derived from the primaries and whitepoint rather than the rounded published
    ones; used with no transfer function (the images here are linear).

    colour's sRGB carries the 4-decimal matrices printed in IEC 61966-2-1, which are not
    exact inverses of each other and map RGB (1, 1, 1) to L*a*b* (100, 0.0077, 0.0035).
    Deriving both from the primaries and the D65 whitepoint puts white on (100, 0, 0) and
    makes XYZ_to_RGB the exact inverse of RGB_to_XYZ.
    """
    colourspace = colour_science().RGB_COLOURSPACES["sRGB"].copy()
    colourspace.name = "sRGB (linear, derived matrices)"
    colourspace.use_derived_matrix_RGB_to_XYZ = True
    colourspace.use_derived_matrix_XYZ_to_RGB = True
    return colourspace


def RGB_to_Lab(RGB: np.ndarray) -> np.ndarray:
    """Linear sRGB (white = 1), (..., 3) -> CIE L*a*b* (D65, 2 degree observer), L* in [0, 100]."""
    colour = colour_science()
    with _SCALE, colour.domain_range_scale("reference"):
        return _Lab(colour, RGB)


def delta_E_CIE2000(RGB_a: np.ndarray, RGB_b: np.ndarray) -> np.ndarray:
    """CIEDE2000 ΔE00 between two linear sRGB arrays (..., 3) (Sharma et al. 2005), float64
    of their shape less the last axis; large arrays in blocks of rows computed by threads
    (module docstring)."""
    a, b = np.broadcast_arrays(np.asarray(RGB_a, dtype=np.float64), np.asarray(RGB_b, dtype=np.float64))
    if a.shape[-1:] != (3,):
        raise ValueError(f"delta_E_CIE2000: expected linear sRGB arrays of shape (..., 3), found {a.shape}")
    shape = a.shape[:-1]
    a, b = a.reshape(-1, 3), b.reshape(-1, 3)
    blocks = _blocks(len(a))
    colour = colour_science()
    # colour's domain-range scale is one global of the process: set once here, not per thread.
    with _SCALE, colour.domain_range_scale("reference"):
        if len(blocks) == 1:
            return _delta_E(colour, a, b).reshape(shape)
        out = np.empty(len(a))

        def one(block: slice) -> None:
            out[block] = _delta_E(colour, a[block], b[block])

        list(_pool().map(one, blocks))
    return out.reshape(shape)


def _delta_E(colour, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """ΔE00 of (N, 3) linear sRGB rows, under the caller's domain-range scale."""
    return np.asarray(colour.delta_E(_Lab(colour, a), _Lab(colour, b), method="CIE 2000"), dtype=np.float64)


def _Lab(colour, RGB: np.ndarray) -> np.ndarray:
    XYZ = colour.RGB_to_XYZ(RGB, sRGB_colourspace(), apply_cctf_decoding=False)
    return colour.XYZ_to_Lab(XYZ, CCS_whitepoint_D65())


def _blocks(n: int) -> list[slice]:
    """``n`` rows as at most one block per core, each at least :data:`MIN_BLOCK` rows (one
    block when ``n`` is small)."""
    k = max(1, min(cpu_count(), n // MIN_BLOCK))
    edges = np.linspace(0, n, k + 1).round().astype(int)
    return [slice(int(lo), int(hi)) for lo, hi in zip(edges[:-1], edges[1:])]


_POOLS: dict[int, ThreadPoolExecutor] = {}


def _pool() -> ThreadPoolExecutor:
    """The threads of :func:`delta_E_CIE2000`, started on first use in each process (a
    forked child has none of its parent's threads), idle between calls."""
    pid = os.getpid()
    if pid not in _POOLS:
        _POOLS[pid] = ThreadPoolExecutor(max_workers=cpu_count(), thread_name_prefix="shadecmp-de2000")
    return _POOLS[pid]


def RGB_luminance(RGB: np.ndarray) -> np.ndarray:
    """Relative luminance *Y* of linear sRGB (white = 1), from the same matrix as the Lab path."""
    return RGB @ sRGB_colourspace().matrix_RGB_to_XYZ[1]


# ---- Metrics of a pair -------------------------------------------------------------------------

def de2000_pixels(p: Pair) -> np.ndarray:
    """(N,) CIEDE2000 of each compared pixel (computed once per pair)."""
    return p.memo("de2000", lambda: delta_E_CIE2000(p.xs, p.rs))


def de2000_mean(p: Pair) -> float:
    """Mean ΔE00 over the compared pixels."""
    return float(np.mean(de2000_pixels(p)))


def de2000_p95(p: Pair) -> float:
    """95th percentile of ΔE00 (numpy's linear interpolation)."""
    return float(np.percentile(de2000_pixels(p), 95))


def de2000_above_jnd(p: Pair) -> float:
    """Share of compared pixels with ΔE00 > :data:`~compare.metrics.JND_CIEDE2000` (2.3)."""
    return float(np.mean(de2000_pixels(p) > JND_CIEDE2000))


def relative_luminance_error(p: Pair) -> np.ndarray:
    """(N,) signed relative error of luminance, (Y_x − Y_r) / (|Y_r| + ε): positive where
    the image is brighter."""
    Y_x, Y_r = RGB_luminance(p.xs), RGB_luminance(p.rs)
    return (Y_x - Y_r) / (np.abs(Y_r) + p.eps)


def relative_pixels(p: Pair) -> np.ndarray:
    """(N,) |Y_x − Y_r| / (|Y_r| + ε): ``shadecmp diff --metric relative``."""
    return np.abs(relative_luminance_error(p))
