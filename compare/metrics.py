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
-   :func:`compare.metrics.write_error_map`: one such map as a PNG with a
    labelled colour bar.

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
import os
import tempfile

import colour
import flip_evaluator
import numpy as np
from skimage.metrics import structural_similarity

__all__ = [
    "CCS_WHITEPOINT_D65",
    "EPSILON",
    "JND_CIEDE2000",
    "SIGNIFICANCE_SIGMAS",
    "SRGB_COLOURSPACE",
    "compared_mask",
    "error_maps",
    "metrics",
    "silhouette",
    "write_error_map",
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


def write_error_map(path, values, *, title: str, label: str, cmap: str | None = None,
                    vmin: float | None = None, vmax: float | None = None,
                    symmetric: bool = False):
    """
    Write an (H, W) error map as a PNG with a labelled colour bar.

    Parameters
    ----------
    path
        Output ``.png`` path; its folder must exist. Written atomically: a temporary
        file in the same folder, then :func:`os.replace`; nothing is left if it fails.
    values
        (H, W) map; NaN (uncompared pixels) is drawn in neutral grey (0.5, 0.5, 0.5).
    title, label
        Figure title and colour bar label (say the unit, e.g. ``"ΔE00"``).
    cmap
        Matplotlib colormap name. Default ``"magma"``, or ``"RdBu_r"`` when
        ``symmetric``.
    vmin, vmax
        Colour range; default the finite values' range. Values beyond it take the
        end colours, and the colour bar gets an arrow on that side.
    symmetric
        For signed maps: the range is made symmetric about 0 (±max of the given
        limits, else ±max |value|) so that 0 sits at the diverging colormap's centre.

    Returns
    -------
    ``path``, as given.

    Examples
    --------
    >>> import tempfile, os.path
    >>> folder = tempfile.mkdtemp()
    >>> out = write_error_map(os.path.join(folder, "de.png"), np.eye(8), title="ΔE00",
    ...                       label="ΔE00")
    >>> os.path.getsize(out) > 0
    True
    """
    from matplotlib import colormaps
    from matplotlib.figure import Figure

    v = np.asarray(values, dtype=np.float64)
    if v.ndim != 2:
        raise ValueError(f"values: expected an (H, W) map, found shape {v.shape}")
    finite = v[np.isfinite(v)]
    if symmetric:
        given = [abs(float(t)) for t in (vmin, vmax) if t is not None]
        half = max(given) if given else (float(np.max(np.abs(finite))) if finite.size else 1.0)
        half = half if half > 0.0 else 1.0
        vmin, vmax = -half, half
    else:
        vmin = float(vmin) if vmin is not None else (float(finite.min()) if finite.size else 0.0)
        vmax = float(vmax) if vmax is not None else (float(finite.max()) if finite.size else 1.0)
    below = finite.size and finite.min() < vmin
    above = finite.size and finite.max() > vmax
    extend = {(False, False): "neither", (True, False): "min",
              (False, True): "max", (True, True): "both"}[(bool(below), bool(above))]
    colormap = colormaps[cmap or ("RdBu_r" if symmetric else "magma")].with_extremes(
        bad=(0.5, 0.5, 0.5, 1.0))

    # ---- Figure (no pyplot: no global state, no display) -------------------------------
    figure = Figure(figsize=(5.6, 4.2), dpi=90, layout="constrained")
    axes = figure.add_subplot()
    shown = axes.imshow(v, cmap=colormap, vmin=vmin, vmax=vmax, interpolation="nearest")
    axes.set_title(title)
    axes.set_xticks([])
    axes.set_yticks([])
    figure.colorbar(shown, ax=axes, label=label, extend=extend)

    # ---- Atomic write ------------------------------------------------------------------
    folder = os.path.dirname(os.path.abspath(os.fspath(path)))
    fd, temporary = tempfile.mkstemp(dir=folder, prefix=f".{os.path.basename(path)}.",
                                     suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            figure.savefig(f, format="png", pil_kwargs={"compress_level": 3})
        os.replace(temporary, path)
    except BaseException:
        try:
            os.unlink(temporary)
        except FileNotFoundError:
            pass
        raise
    return path
