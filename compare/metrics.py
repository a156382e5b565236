"""
Image comparison metrics
========================

Compares a rendered image with its reference over the pixels both cover (DESIGN.md
section 5) and draws per-pixel error maps:

-   :func:`compare.metrics.metrics`: one image against one reference: RMSE, MAE,
    relMSE, SMAPE, PSNR, SSIM, CIEDE2000 (mean, 95th percentile, share above one
    JND), FLIP mean, the largest error and where it is, and, given the
    reference's variance, whether the error stands above the reference's noise.
-   :func:`compare.metrics.silhouette`: where the two coverages disagree.
-   :func:`compare.metrics.compared_mask`: the pixels the comparison uses by
    default: fully covered in both images and defined in the reference.
-   :func:`compare.metrics.error_maps`: per-pixel CIEDE2000, FLIP and signed
    relative luminance error.
-   :func:`compare.metrics.pixel_errors`: the per-pixel error of one metric, the
    map ``shadecmp diff`` thresholds.
-   :data:`compare.metrics.METRICS`: the one registry of metrics: name, label,
    unit, which way is better, and what a pixel's error is.

Every image here is *linear* RGB with the *sRGB* primaries and the *D65*
whitepoint of IEC 61966-2-1 (no transfer function applied), diffuse white = 1.

Colour differences go linear sRGB -> *CIE XYZ* (white *Y* = 1) -> *CIE L\\*a\\*b\\**
(D65, CIE 1931 2 degree standard observer) -> CIEDE2000, all through
colour-science; FLIP is NVIDIA's ``flip-evaluator``; SSIM is scikit-image's.
This module imports neither Mitsuba, Dr.Jit nor :mod:`localmodel`.

References
----------
-   IEC. (1999). IEC 61966-2-1:1999 - Multimedia systems and equipment - Colour
    measurement and management - Part 2-1: Colour management - Default RGB
    colour space - sRGB.
-   CIE. (2018). CIE 015:2018 Colorimetry, 4th Edition. doi:10.25039/TR.015.2018
-   Sharma, G., Wu, W., & Dalal, E. N. (2005). The CIEDE2000 color-difference
    formula: Implementation notes, supplementary test data, and mathematical
    observations. Color Research & Application, 30(1), 21-30.
    doi:10.1002/col.20070
-   Andersson, P., Nilsson, J., Akenine-Moller, T., Oskarsson, M., Astrom, K.,
    & Fairchild, M. D. (2020). FLIP: A Difference Evaluator for Alternating
    Images. Proceedings of the ACM on Computer Graphics and Interactive
    Techniques, 3(2), 15:1-15:23. doi:10.1145/3406183
-   Andersson, P., Nilsson, J., Shirley, P., & Akenine-Moller, T. (2021).
    Visualizing Errors in Rendered High Dynamic Range Images. Eurographics
    2021 Short Papers. doi:10.2312/egs.20211015
-   Wang, Z., Bovik, A. C., Sheikh, H. R., & Simoncelli, E. P. (2004). Image
    quality assessment: From error visibility to structural similarity. IEEE
    Transactions on Image Processing, 13(4), 600-612. doi:10.1109/TIP.2003.819861
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import colour
import flip_evaluator
import numpy as np
from skimage.metrics import structural_similarity

__all__ = [
    "CCS_WHITEPOINT_D65",
    "EPSILON",
    "JND_CIEDE2000",
    "METRICS",
    "Metric",
    "SIGNIFICANCE_SIGMAS",
    "SRGB_COLOURSPACE",
    "as_image",
    "compared_mask",
    "error_maps",
    "metric_label",
    "metrics",
    "pixel_errors",
    "silhouette",
]

EPSILON: float = 1e-2
"""ε of relMSE, SMAPE and the relative luminance map (DESIGN.md section 5)."""

JND_CIEDE2000: float = 2.3
"""One just-noticeable difference. 2.3 is Mahy et al.'s (1994) estimate for ΔE*ab;
DESIGN.md section 5 applies it to ΔE00."""

SIGNIFICANCE_SIGMAS: float = 3.0
"""An error below this many standard deviations of the reference's noise is not
significant (DESIGN.md section 5)."""

CCS_WHITEPOINT_D65 = colour.CCS_ILLUMINANTS["CIE 1931 2 Degree Standard Observer"]["D65"]
"""*CIE xy* chromaticity of CIE Illuminant D65, CIE 1931 2 degree standard observer."""



def _sRGB_derived() -> colour.RGB_Colourspace:
    # colour's sRGB carries the 4-decimal matrices printed in IEC 61966-2-1, which are not
    # exact inverses of each other and map RGB (1, 1, 1) to L*a*b* (100, 0.0077, 0.0035).
    # Deriving both from the primaries and the D65 whitepoint puts white on (100, 0, 0)
    # and makes XYZ_to_RGB the exact inverse of RGB_to_XYZ.
    colourspace = colour.RGB_COLOURSPACES["sRGB"].copy()
    colourspace.name = "sRGB (linear, derived matrices)"
    colourspace.use_derived_matrix_RGB_to_XYZ = True
    colourspace.use_derived_matrix_XYZ_to_RGB = True
    return colourspace


SRGB_COLOURSPACE: colour.RGB_Colourspace = _sRGB_derived()
"""The sRGB colourspace (IEC 61966-2-1 primaries, D65 whitepoint) with its RGB <-> XYZ
matrices derived from the primaries and whitepoint rather than the rounded published ones;
used with no transfer function (the images here are linear)."""


# ---- The registry ------------------------------------------------------------------------


@dataclass(frozen=True)
class Metric:
    """One metric: how it is called, labelled and read.

    ``better``: ``"lower"`` or ``"higher"`` for a scalar metric; ``scalar``: whether
    :func:`metrics` returns it (a study or report may rank by it); ``pixel``: what a
    pixel's error is, when :func:`pixel_errors` can map it (``shadecmp diff --metric``),
    else None.
    """

    name: str
    label: str
    unit: str
    better: str
    scalar: bool
    pixel: str | None = None


METRICS: dict[str, Metric] = {m.name: m for m in (
    Metric("rmse", "RMSE", "linear RGB", "lower", True,
           "largest channel |test - reference|, linear"),
    Metric("mae", "MAE", "linear RGB", "lower", True,
           "largest channel |test - reference|, linear"),
    Metric("max", "max |Δ|", "linear RGB", "lower", False,
           "largest channel |test - reference|, linear"),
    Metric("relmse", "relMSE", "", "lower", True,
           "largest channel (test - reference)² / (reference² + ε), ε = 0.01"),
    Metric("smape", "SMAPE", "", "lower", True,
           "largest channel 2|test - reference| / (|test| + |reference| + ε), ε = 0.01"),
    Metric("relative", "|ΔY| / (Y + ε)", "", "lower", False,
           "|Y_test - Y_ref| / (|Y_ref| + ε), relative luminance error, ε = 0.01"),
    Metric("psnr", "PSNR", "dB", "higher", True),
    Metric("ssim", "SSIM", "", "higher", True),
    Metric("de2000_mean", "mean ΔE00", "ΔE00", "lower", True),
    Metric("de2000_p95", "95th percentile ΔE00", "ΔE00", "lower", True),
    Metric("de2000_above_jnd", "share ΔE00 > 2.3", "", "lower", True),
    Metric("de2000", "ΔE00", "ΔE00", "lower", False, "CIEDE2000 ΔE00 (linear sRGB -> L*a*b*, D65)"),
    Metric("flip_mean", "mean FLIP", "", "lower", True),
    Metric("flip", "FLIP", "", "lower", False, "FLIP per-pixel error (NVIDIA flip-evaluator)"),
    Metric("max_error", "max error", "linear RGB", "lower", True),
)}
"""Every metric shadecmp computes, by name: the one registry (reports, studies and
``shadecmp diff`` read it)."""


def metric_label(key: str) -> str:
    """The label of a metric key, also of a region's (``highlight_de2000_mean`` → "mean
    ΔE00 at the highlight") and of a noise-corrected RMSE (``rmse_debiased``).

    >>> metric_label("highlight_de2000_mean"), metric_label("rmse")
    ('mean ΔE00 at the highlight', 'RMSE (linear RGB)')
    """
    if key == "rmse_debiased":
        return metric_label("rmse")
    if key in METRICS:
        m = METRICS[key]
        return f"{m.label} ({m.unit})" if m.unit and m.unit != m.label.split()[-1] else m.label
    for name in sorted(METRICS, key=len, reverse=True):     # a region's: "<region>_<metric>"
        if key.endswith("_" + name) and len(key) > len(name) + 1:
            return f"{METRICS[name].label} at the {key[:-len(name) - 1].replace('_', ' ')}"
    return key


# ---- Validation --------------------------------------------------------------------------


def _as_rgb(name: str, a) -> np.ndarray:
    a = np.asarray(a, dtype=np.float64)
    if a.ndim != 3 or a.shape[2] != 3:
        raise ValueError(f"{name}: expected an (H, W, 3) RGB array, found shape {a.shape}")
    return a


def _prepare(image, reference, mask) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Checks shapes and finiteness; returns float64 image, reference and the effective mask."""
    x = _as_rgb("image", image)
    r = _as_rgb("reference", reference)
    if x.shape != r.shape:
        raise ValueError(f"image and reference differ in shape: image {x.shape}, "
                         f"reference {r.shape}")
    defined = np.all(np.isfinite(r), axis=2)
    if mask is None:
        m = defined
    else:
        mask = np.asarray(mask)
        if mask.dtype != np.bool_:
            raise ValueError(f"mask: expected a bool array, found dtype {mask.dtype}")
        if mask.shape != x.shape[:2]:
            raise ValueError(f"mask: expected shape {x.shape[:2]} (the images' H, W), "
                             f"found {mask.shape}")
        m = mask & defined
    if not m.any():
        raise ValueError(f"no pixels to compare: of {m.size} pixels, {int(defined.sum())} are "
                         f"finite in the reference"
                         + ("" if mask is None else f" and {int(mask.sum())} are in the mask")
                         + ", and none is both")
    bad = m & ~np.all(np.isfinite(x), axis=2)
    if bad.any():
        row, col = np.argwhere(bad)[0]
        raise ValueError(f"image: expected finite values at compared pixels, found "
                         f"{int(bad.sum())} non-finite pixel(s), the first at [{row}, {col}]: "
                         f"{x[row, col].tolist()}")
    return x, r, m


# ---- Colour science ---------------------------------------------------------------------


def _RGB_to_Lab(RGB: np.ndarray) -> np.ndarray:
    """Linear sRGB (white = 1) -> CIE L*a*b* (D65, 2 degree observer), L* in [0, 100]."""
    with colour.domain_range_scale("reference"):
        XYZ = colour.RGB_to_XYZ(RGB, SRGB_COLOURSPACE, apply_cctf_decoding=False)
        return colour.XYZ_to_Lab(XYZ, CCS_WHITEPOINT_D65)


def _delta_E_CIE2000(RGB_a: np.ndarray, RGB_b: np.ndarray) -> np.ndarray:
    with colour.domain_range_scale("reference"):
        return np.asarray(colour.delta_E(_RGB_to_Lab(RGB_a), _RGB_to_Lab(RGB_b),
                                         method="CIE 2000"), dtype=np.float64)


def _luminance(RGB: np.ndarray) -> np.ndarray:
    """Relative luminance *Y* of linear sRGB (white = 1), from the same matrix as the Lab path."""
    return RGB @ SRGB_COLOURSPACE.matrix_RGB_to_XYZ[1]


def _flip(x: np.ndarray, r: np.ndarray, m: np.ndarray, clamped: bool) -> tuple[np.ndarray, dict]:
    """FLIP's per-pixel error map (H, W) and the parameters FLIP used.

    Uncompared pixels are set to 0 in both images. LDR: values clipped to [0, 1] and passed
    as *linear* (``inputsRGB=False``): with ``inputsRGB=True`` FLIP would apply the sRGB
    decoding to values that are already linear. HDR: negative values clipped to 0 (FLIP
    needs non-negative input); FLIP treats HDR input as linear sRGB and picks its own
    exposure range from the reference.
    """
    x = np.where(m[..., None], x, 0.0)
    r = np.where(m[..., None], r, 0.0)
    if clamped:
        mode, x, r = "LDR", np.clip(x, 0.0, 1.0), np.clip(r, 0.0, 1.0)
    else:
        mode, x, r = "HDR", np.maximum(x, 0.0), np.maximum(r, 0.0)
    flip_map, _, parameters = flip_evaluator.evaluate(
        np.ascontiguousarray(r, dtype=np.float32),   # reference first, then test
        np.ascontiguousarray(x, dtype=np.float32),
        mode, inputsRGB=False, applyMagma=False, computeMeanError=False, parameters={})
    return np.asarray(flip_map, dtype=np.float64).reshape(m.shape), dict(parameters)


# ---- Metrics ----------------------------------------------------------------------------


def metrics(image, reference, variance=None, mask=None, *, clamped: bool = True,
            eps: float = EPSILON, peak: float | None = None, flip: bool = True, ssim: bool = True) -> dict:
    """
    Compare an image with its reference over the compared pixels.

    Parameters
    ----------
    image
        (H, W, 3) rendered image, *linear* RGB, sRGB primaries, D65 white, white = 1.
    reference
        (H, W, 3) reference, same encoding. NaN (in any channel) marks an undefined
        pixel, which is never compared.
    variance
        Optional (H, W, 3) variance of the reference's estimate (a Monte Carlo
        reference), in squared linear units; finite and >= 0 at compared pixels.
    mask
        Optional (H, W) bool array of the pixels to compare; pixels undefined in the
        reference are dropped from it. Default: every pixel where the reference is
        finite. :func:`compared_mask` gives the mask that sets silhouette pixels apart.
    clamped
        *True*: display-range (LDR) images, values in [0, 1]; *False*: HDR.
    eps
        ε of relMSE and SMAPE.
    peak
        PSNR peak and SSIM ``data_range``. Default 1.0 when ``clamped``, else the
        reference's largest value over the compared pixels and channels.
    flip, ssim
        Compute FLIP (the slowest metric, ~0.4 s for 500 x 500) and SSIM (~0.1 s);
        *False* leaves ``flip_mean`` / ``ssim`` and their constants *None* (the
        report's sweeps).

    Returns
    -------
    :class:`dict`
        Plain Python values, JSON-able except that a PSNR of identical images is
        ``float('inf')``; ``d = image - reference``, means over the compared pixels and
        the 3 channels unless said otherwise:

        - ``pixels``: number of compared pixels.
        - ``rmse``: sqrt(mean(d²)); ``mae``: mean(|d|); linear units.
        - ``relmse``: mean(d² / (r² + ε)).
        - ``smape``: mean(2|d| / (|x| + |r| + ε)).
        - ``psnr``: 20 log10(peak / rmse) in dB.
        - ``ssim``: the mean of scikit-image's SSIM map over the compared pixels
          (*None* when the image is smaller than 3 pixels on a side).
        - ``de2000_mean``, ``de2000_p95``: mean and 95th percentile (numpy's linear
          interpolation) of the per-pixel CIEDE2000; ``de2000_above_jnd``: share of
          compared pixels with ΔE00 > 2.3.
        - ``flip_mean``: mean of FLIP's per-pixel error map over the compared pixels.
        - ``max_error``: largest |d| over channels and compared pixels;
          ``max_error_pixel``: its [row, col] (the first in row-major order on ties).
        - ``noise_rmse``: sqrt(mean(variance)); ``significant``: ``rmse > 3 noise_rmse``;
          ``significant_share``: share of compared pixels where some channel has
          |d_c| > 3 σ_c (σ_c = sqrt(variance_c) at that pixel). All three *None*
          without ``variance``.
        - ``constants``: ``eps``, ``peak``, ``data_range``, ``white_point``,
          ``white_Y``, ``jnd``, ``flip_mode`` (``"LDR"``/``"HDR"``), ``exposure``
          (0.0: no exposure is applied to the images), ``significance_sigmas``,
          ``ssim_win_size``, ``flip_ppd``, ``flip_tonemapper``,
          ``flip_start_exposure``, ``flip_stop_exposure``, ``flip_num_exposures``
          (FLIP's automatic HDR exposure range; *None* in LDR).

    Raises
    ------
    ValueError
        Shapes that differ (naming both), no compared pixel, a non-finite image
        value at a compared pixel, a bad variance, or a peak that is not positive.

    Notes
    -----
    +---------------+--------------------------+----------------------------------+
    | **Domain**    | **Range of values**      | **Encoding**                     |
    +===============+==========================+==================================+
    | ``image``     | [0, 1] LDR, [0, +∞) HDR  | linear sRGB, D65, white = 1      |
    +---------------+--------------------------+----------------------------------+
    | ``reference`` | same                     | same; NaN = undefined            |
    +---------------+--------------------------+----------------------------------+
    | ``variance``  | [0, +∞)                  | squared linear units             |
    +---------------+--------------------------+----------------------------------+

    -   Colour difference: linear sRGB -> *CIE XYZ* (``colour.RGB_to_XYZ``, no
        decoding, no chromatic adaptation, white *Y* = 1) -> *CIE L\\*a\\*b\\**
        (``colour.XYZ_to_Lab``, D65, CIE 1931 2 degree observer) ->
        ``colour.delta_E(method="CIE 2000")`` (Sharma et al. 2005).
    -   SSIM (Wang et al. 2004): ``skimage.metrics.structural_similarity`` with
        ``channel_axis=2``, ``data_range=peak``, ``full=True`` and its default 7 x 7
        uniform window (the largest odd size that fits on smaller images);
        uncompared pixels of both images are set to 0 first, then the map is
        averaged over the compared pixels and channels.
    -   FLIP (Andersson et al. 2020, 2021): ``flip_evaluator.evaluate``, reference
        first, uncompared pixels set to 0 in both; LDR-FLIP on linear values clipped
        to [0, 1] with ``inputsRGB=False`` when ``clamped``, HDR-FLIP (linear,
        negatives clipped to 0) otherwise; default 67 pixels per degree.
    -   relMSE with ε follows the relative MSE of the Monte Carlo denoising
        literature (e.g. Rousselle, Knaus & Zwicker 2011); ε = 1e-2 and the
        3-sigma significance rule are DESIGN.md section 5's.

    References
    ----------
    Sharma et al. (2005), Andersson et al. (2020, 2021), Wang et al. (2004): see the
    module docstring.

    Examples
    --------
    >>> reference = np.full((8, 8, 3), 0.5)
    >>> image = reference.copy()
    >>> image[2, 3] = 0.6
    >>> result = metrics(image, reference)
    >>> result["pixels"], result["max_error_pixel"], round(result["max_error"], 6)
    (64, [2, 3], 0.1)
    >>> round(result["rmse"], 6)
    0.0125
    """
    x, r, m = _prepare(image, reference, mask)
    N = int(m.sum())
    xs, rs = x[m], r[m]                                  # (N, 3)
    d = xs - rs

    # ---- Peak --------------------------------------------------------------------------
    if peak is None:
        peak = 1.0 if clamped else float(rs.max())
    peak = float(peak)
    if not (peak > 0.0 and math.isfinite(peak)):
        raise ValueError(f"peak: expected a positive finite PSNR peak / SSIM data_range, "
                         f"found {peak}" + ("" if clamped else
                         " (the reference's largest compared value); pass peak="))

    # ---- Pointwise errors --------------------------------------------------------------
    mse = float(np.mean(d**2))
    rmse = math.sqrt(mse)
    mae = float(np.mean(np.abs(d)))
    relmse = float(np.mean(d**2 / (rs**2 + eps)))
    smape = float(np.mean(2.0 * np.abs(d) / (np.abs(xs) + np.abs(rs) + eps)))
    psnr = float("inf") if mse == 0.0 else 10.0 * math.log10(peak**2 / mse)

    abs_d = np.max(np.abs(d), axis=1)                   # (N,), compared pixels row-major
    k = int(np.argmax(abs_d))
    row, col = np.argwhere(m)[k]
    max_error = float(abs_d[k])

    # ---- SSIM --------------------------------------------------------------------------
    win_size = min(7, min(m.shape) - (1 - min(m.shape) % 2))  # largest odd size <= 7 that fits
    if not ssim:
        ssim_value, win_size = None, None
    elif win_size >= 3:
        x0 = np.where(m[..., None], x, 0.0)
        r0 = np.where(m[..., None], r, 0.0)
        _, S = structural_similarity(x0, r0, win_size=win_size, channel_axis=2,
                                     data_range=peak, full=True)
        ssim_value = float(np.mean(S[m]))
    else:
        ssim_value, win_size = None, None

    # ---- CIEDE2000 ---------------------------------------------------------------------
    dE = _delta_E_CIE2000(xs, rs)

    # ---- FLIP --------------------------------------------------------------------------
    if flip:
        flip_map, flip_parameters = _flip(x, r, m, clamped)
    else:
        flip_map, flip_parameters = None, {}

    # ---- Significance against the reference's noise ------------------------------------
    noise_rmse = significant = significant_share = None
    if variance is not None:
        v = np.asarray(variance, dtype=np.float64)
        if v.shape != x.shape:
            raise ValueError(f"variance: expected the images' shape {x.shape}, found {v.shape}")
        vs = v[m]
        if not np.all(np.isfinite(vs)) or np.any(vs < 0):
            raise ValueError(f"variance: expected finite values >= 0 at compared pixels, found "
                             f"{int(np.sum(~np.isfinite(vs) | (vs < 0)))} that are not")
        noise_rmse = math.sqrt(float(np.mean(vs)))
        significant = bool(rmse > SIGNIFICANCE_SIGMAS * noise_rmse)
        significant_share = float(np.mean(np.any(np.abs(d) > SIGNIFICANCE_SIGMAS * np.sqrt(vs),
                                                 axis=1)))

    hdr = not clamped
    return {
        "pixels": N,
        "rmse": rmse,
        "mae": mae,
        "relmse": relmse,
        "smape": smape,
        "psnr": psnr,
        "ssim": ssim_value,
        "de2000_mean": float(np.mean(dE)),
        "de2000_p95": float(np.percentile(dE, 95)),
        "de2000_above_jnd": float(np.mean(dE > JND_CIEDE2000)),
        "flip_mean": float(np.mean(flip_map[m])) if flip else None,
        "max_error": max_error,
        "max_error_pixel": [int(row), int(col)],
        "noise_rmse": noise_rmse,
        "significant": significant,
        "significant_share": significant_share,
        "constants": {
            "eps": float(eps),
            "peak": peak,
            "data_range": peak,
            "white_point": "D65",
            "white_Y": 1.0,
            "jnd": JND_CIEDE2000,
            "flip_mode": "HDR" if hdr else "LDR",
            "exposure": 0.0,
            "significance_sigmas": SIGNIFICANCE_SIGMAS,
            "ssim_win_size": win_size,
            "flip_ppd": float(flip_parameters["ppd"]) if flip else None,
            "flip_tonemapper": str(flip_parameters["tonemapper"]) if hdr and flip else None,
            "flip_start_exposure": float(flip_parameters["startExposure"]) if hdr and flip else None,
            "flip_stop_exposure": float(flip_parameters["stopExposure"]) if hdr and flip else None,
            "flip_num_exposures": int(flip_parameters["numExposures"]) if hdr and flip else None,
        },
    }


# ---- Coverage ---------------------------------------------------------------------------


def _as_coverage(name: str, a, shape=None) -> np.ndarray:
    a = np.asarray(a, dtype=np.float64)
    if a.ndim != 2:
        raise ValueError(f"{name}: expected an (H, W) coverage array, found shape {a.shape}")
    if shape is not None and a.shape != shape:
        raise ValueError(f"coverage and reference_coverage differ in shape: coverage {shape}, "
                         f"reference_coverage {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name}: expected finite fractions in [0, 1], found "
                         f"{int(np.sum(~np.isfinite(a)))} non-finite value(s)")
    return a


def silhouette(coverage, reference_coverage, objects=None, reference_objects=None) -> dict:
    """
    Count the pixels where the two silhouettes disagree.

    Parameters
    ----------
    coverage
        (H, W) share of each pixel the rendered image's geometry covers, in [0, 1].
    reference_coverage
        (H, W) the same for the reference.
    objects, reference_objects
        Optional (H, W) int object index of each pixel (-1 none, -2 several): pixels
        both cover fully but with different objects (one object's silhouette in front
        of another) are counted in ``object_mismatch_pixels``.

    Returns
    -------
    :class:`dict`
        - ``mismatch_pixels``: pixels covered (> 0) in exactly one of the two.
        - ``mismatch_share``: ``mismatch_pixels`` over the pixels covered in either
          (0.0 when neither covers any pixel).
        - ``partial_pixels``: pixels with 0 < coverage < 1 in either.
        - ``covered_pixels``, ``reference_covered_pixels``, ``union_pixels``: the
          counts behind the share.
        - ``object_mismatch_pixels``: with object maps, fully covered pixels whose
          objects differ (0 without them).

    Examples
    --------
    >>> silhouette(np.array([[1.0, 0.5, 0.0]]), np.array([[1.0, 0.0, 0.0]]))["mismatch_pixels"]
    1
    """
    c = _as_coverage("coverage", coverage)
    c_r = _as_coverage("reference_coverage", reference_coverage, c.shape)
    covered, covered_r = c > 0.0, c_r > 0.0
    union = int(np.sum(covered | covered_r))
    mismatch = int(np.sum(covered ^ covered_r))
    partial = ((c > 0.0) & (c < 1.0)) | ((c_r > 0.0) & (c_r < 1.0))
    objects_differ = 0
    if objects is not None and reference_objects is not None:
        objects_differ = int(np.sum((c >= 1.0) & (c_r >= 1.0) & (np.asarray(objects) != np.asarray(reference_objects))))
    return {
        "object_mismatch_pixels": objects_differ,
        "mismatch_pixels": mismatch,
        "mismatch_share": mismatch / union if union else 0.0,
        "partial_pixels": int(partial.sum()),
        "covered_pixels": int(covered.sum()),
        "reference_covered_pixels": int(covered_r.sum()),
        "union_pixels": union,
    }


def compared_mask(coverage, reference_coverage, reference, objects=None, reference_objects=None) -> np.ndarray:
    """
    The pixels the comparison uses by default: fully covered in both and defined.

    Parameters
    ----------
    coverage, reference_coverage
        (H, W) coverage fractions in [0, 1]; a pixel counts as fully covered when its
        coverage is >= 1 (exactly 1 for a count of covered samples over all samples).
    reference
        (H, W, 3) reference, *linear* sRGB; NaN marks an undefined pixel.
    objects, reference_objects
        Optional (H, W) int object index of each pixel (-1 none, -2 several); when
        given, a pixel is compared only where both show the same single object.

    Returns
    -------
    :class:`numpy.ndarray`
        (H, W) bool: coverage == 1 in both and the reference finite in every channel.
        Silhouette pixels (covered in one, or partly) are left out, to be counted by
        :func:`silhouette`.

    Examples
    --------
    >>> compared_mask(np.array([[1.0, 0.5]]), np.array([[1.0, 1.0]]),
    ...               np.zeros((1, 2, 3))).tolist()
    [[True, False]]
    """
    c = _as_coverage("coverage", coverage)
    c_r = _as_coverage("reference_coverage", reference_coverage, c.shape)
    r = _as_rgb("reference", reference)
    if r.shape[:2] != c.shape:
        raise ValueError(f"reference: expected shape {c.shape + (3,)} (the coverage's H, W), "
                         f"found {r.shape}")
    mask = (c >= 1.0) & (c_r >= 1.0) & np.all(np.isfinite(r), axis=2)
    if objects is not None and reference_objects is not None:
        o, o_r = np.asarray(objects), np.asarray(reference_objects)
        mask &= (o == o_r) & (o >= 0)
    return mask


# ---- Error maps -------------------------------------------------------------------------


def error_maps(image, reference, mask=None, *, clamped: bool = True,
               eps: float = EPSILON, flip: bool = True) -> dict[str, np.ndarray]:
    """
    Per-pixel error maps of an image against its reference.

    Parameters
    ----------
    image, reference
        (H, W, 3) *linear* sRGB (D65, white = 1), as for :func:`metrics`; NaN in the
        reference marks undefined pixels.
    mask
        Optional (H, W) bool array of the pixels to map (default: every pixel where the
        reference is finite).
    clamped
        *True*: LDR-FLIP on display-range images; *False*: HDR-FLIP.
    eps
        ε of the relative map.
    flip
        *False* leaves the FLIP map out (it is the slow one).

    Returns
    -------
    :class:`dict` [:class:`str`, :class:`numpy.ndarray`]
        (H, W) float64 maps, NaN outside the mask:

        - ``de2000``: CIEDE2000 (Sharma et al. 2005), same pipeline as :func:`metrics`.
        - ``flip``: FLIP's per-pixel error in [0, 1] (Andersson et al. 2020), same
          call as :func:`metrics`.
        - ``relative``: signed relative error of luminance, (Y_x - Y_r) / (|Y_r| + ε),
          with *Y* the relative luminance of linear sRGB (white *Y* = 1); positive
          where the image is brighter.

    Examples
    --------
    >>> maps = error_maps(np.full((4, 4, 3), 0.6), np.full((4, 4, 3), 0.5))
    >>> sorted(maps), maps["relative"].shape, round(float(maps["relative"][0, 0]), 4)
    (['de2000', 'flip', 'relative'], (4, 4), 0.1961)
    """
    x, r, m = _prepare(image, reference, mask)
    de2000 = np.full(m.shape, np.nan)
    de2000[m] = _delta_E_CIE2000(x[m], r[m])
    Y_x, Y_r = _luminance(x[m]), _luminance(r[m])
    relative = np.full(m.shape, np.nan)
    relative[m] = (Y_x - Y_r) / (np.abs(Y_r) + eps)
    maps = {"de2000": de2000, "relative": relative}
    if flip:
        flip_map, _ = _flip(x, r, m, clamped)
        maps["flip"] = np.where(m, flip_map, np.nan)
    return maps


# ---- Per-pixel errors of one metric --------------------------------------------------------


def as_image(name: str, a) -> np.ndarray:
    """``a`` as float64 (H, W, C): a 2-D array gets C = 1. Raises ValueError naming ``name``."""
    a = np.asarray(a, dtype=np.float64)
    if a.ndim == 2:
        a = a[..., None]
    if a.ndim != 3 or a.shape[2] < 1:
        raise ValueError(f"{name}: expected an (H, W) or (H, W, C) image, found shape {a.shape}")
    return a


def _grey_to_rgb(name: str, a: np.ndarray, metric: str) -> np.ndarray:
    if a.shape[2] == 3:
        return a
    if a.shape[2] == 1:
        return np.repeat(a, 3, axis=2)
    raise ValueError(f"{name}: metric {metric} needs RGB (3 channels) or grey (1), found {a.shape[2]} channels")


def pixel_errors(image, reference, metric: str = "rmse", mask=None, *, hdr: bool | None = None) -> np.ndarray:
    """
    Per-pixel error map of one metric: what ``shadecmp diff`` thresholds.

    Parameters
    ----------
    image, reference
        (H, W) or (H, W, C) *linear* values of the same shape; the colour metrics
        (``relative``, ``flip``, ``de2000``) take RGB as *linear sRGB* (D65), and a
        one-channel image as grey.
    metric
        A name in :data:`METRICS` with a ``pixel`` definition: ``rmse``, ``mae`` and
        ``max`` (all the largest channel |d|), ``relmse``, ``smape``, ``relative``,
        ``flip``, ``de2000``.
    mask
        Optional (H, W) bool: the pixels to map (default: every pixel finite in both).
        Mapped pixels must be finite in both images.
    hdr
        FLIP only: *True* HDR-FLIP, *False* LDR-FLIP, *None* LDR when every mapped
        value of both is <= 1.

    Returns
    -------
    :class:`numpy.ndarray`
        (H, W) float64, >= 0, NaN outside the mask.

    Examples
    --------
    >>> e = pixel_errors(np.full((1, 2, 3), 0.5), [[[0.5, 0.5, 0.5], [0.5, 0.7, 0.4]]])
    >>> [round(float(v), 6) for v in e[0]]
    [0.0, 0.2]
    """
    if metric not in METRICS or METRICS[metric].pixel is None:
        names = [m.name for m in METRICS.values() if m.pixel]
        raise ValueError(f"metric: expected one of {', '.join(names)}, found {metric!r}")
    x, r = as_image("image", image), as_image("reference", reference)
    if x.shape != r.shape:
        raise ValueError(f"image and reference differ in shape: image {x.shape}, reference {r.shape}")
    finite = np.all(np.isfinite(x), axis=2) & np.all(np.isfinite(r), axis=2)
    m = finite if mask is None else np.asarray(mask, dtype=bool)
    if m.shape != x.shape[:2]:
        raise ValueError(f"mask: expected shape {x.shape[:2]}, found {m.shape}")
    if np.any(m & ~finite):
        raise ValueError("mask: every mapped pixel must be finite in both images")
    out = np.full(m.shape, np.nan)
    if not m.any():
        return out
    d = x[m] - r[m]                                           # (N, C)
    if metric in ("rmse", "mae", "max"):
        out[m] = np.max(np.abs(d), axis=1)
    elif metric == "relmse":
        out[m] = np.max(d * d / (r[m] ** 2 + EPSILON), axis=1)
    elif metric == "smape":
        out[m] = np.max(2.0 * np.abs(d) / (np.abs(x[m]) + np.abs(r[m]) + EPSILON), axis=1)
    else:
        xr, rr = _grey_to_rgb("image", x, metric), _grey_to_rgb("reference", r, metric)
        if hdr is None:
            hdr = bool(max(float(xr[m].max()), float(rr[m].max())) > 1.0)
        maps = error_maps(xr, rr, m, clamped=not hdr, flip=metric == "flip")
        values = np.abs(maps["relative"]) if metric == "relative" else maps[metric]
        out[m] = values[m]
    return out
