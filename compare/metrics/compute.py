"""The metrics of an image against its reference, through the registry: every scalar
(:func:`metrics`), one by name (:func:`measure`), the report's error maps
(:func:`error_maps`) and one metric's per-pixel map (:func:`pixel_errors`). Each validates
its inputs once (:class:`~compare.metrics.inputs.Pair`) and dispatches to
:data:`~compare.metrics.METRICS`.
"""

from __future__ import annotations

import numpy as np

from .colour_difference import de2000_pixels, relative_luminance_error
from .constants import EPSILON, JND_CIEDE2000, SIGNIFICANCE_SIGMAS
from .inputs import Pair
from .perceptual import flip_parameters, flip_pixels, ssim_window
from .pointwise import max_error_pixel, significance
from .registry import METRICS

__all__ = ["metrics", "metrics_and_maps", "measure", "error_maps", "pixel_errors"]

_OPTIONAL = {"flip_mean": "flip", "ssim": "ssim"}
"""Scalar metrics :func:`metrics` may leave out (the slow ones), by the flag that asks for them."""


def metrics(image, reference, variance=None, mask=None, *, clamped: bool = True,
            eps: float = EPSILON, peak: float | None = None, flip: bool = True, ssim: bool = True,
            regions: dict | None = None) -> dict:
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
    regions
        Optional named (H, W) bool masks (e.g. a highlight): each gets the metrics, without
        FLIP and SSIM, over the compared pixels it holds, under ``"regions"``.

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
        - ``regions`` (only when ``regions`` is given): name -> what ``metrics(...,
          mask=mask & region, flip=False, ssim=False)`` returns, from the per-pixel values
          already computed (:meth:`~compare.metrics.inputs.Pair.within`); *None* for a
          region that holds no compared pixel.

    Raises
    ------
    ValueError
        Shapes that differ (naming both), no compared pixel, a non-finite image
        value at a compared pixel, a bad variance, or a peak that is not positive.

    Notes
    -----
    One validation (:meth:`~compare.metrics.inputs.Pair.compared`), then every scalar
    metric of :data:`METRICS` by its function, sharing the per-pixel CIEDE2000 and FLIP's
    map.

    +---------------+--------------------------+----------------------------------+
    | **Domain**    | **Range of values**      | **Encoding**                     |
    +===============+==========================+==================================+
    | ``image``     | [0, 1] LDR, [0, +∞) HDR  | linear sRGB, D65, white = 1      |
    +---------------+--------------------------+----------------------------------+
    | ``reference`` | same                     | same; NaN = undefined            |
    +---------------+--------------------------+----------------------------------+
    | ``variance``  | [0, +∞)                  | squared linear units             |
    +---------------+--------------------------+----------------------------------+

    -   Colour difference: :mod:`compare.metrics.colour_difference` (linear sRGB -> *CIE
        XYZ* -> *CIE L\\*a\\*b\\** -> CIEDE2000, colour-science).
    -   SSIM and FLIP: :mod:`compare.metrics.perceptual` (scikit-image, flip-evaluator).
    -   relMSE, SMAPE, the significance rule: :mod:`compare.metrics.pointwise`.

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
    p = Pair.compared(image, reference, mask, variance, clamped=clamped, eps=eps, peak=peak)
    return _scalars(p, flip, ssim, regions)


def metrics_and_maps(image, reference, variance=None, mask=None, *, clamped: bool = True, eps: float = EPSILON,
                     peak: float | None = None, flip: bool = True, ssim: bool = True,
                     regions: dict | None = None) -> tuple[dict, dict]:
    """``(metrics(...), error_maps(...))`` of one pair from one validation, each per-pixel
    quantity computed once: the maps are the very CIEDE2000 and FLIP values the means are
    taken of (what the report shows beside its tables). Parameters as :func:`metrics`;
    ``flip`` also decides the FLIP map."""
    p = Pair.compared(image, reference, mask, variance, clamped=clamped, eps=eps, peak=peak)
    return _scalars(p, flip, ssim, regions), _maps(p, flip)


def _scalars(p: Pair, flip: bool, ssim: bool, regions: dict | None = None) -> dict:
    p.peak                                               # a bad peak fails before anything is computed
    asked = {"flip": flip, "ssim": ssim}
    out: dict = {"pixels": p.N}
    for m in METRICS.values():
        if m.scalar:
            out[m.name] = m.function(p) if asked.get(_OPTIONAL.get(m.name), True) else None
    out["max_error_pixel"] = max_error_pixel(p)
    out.update(significance(p))
    out["constants"] = _constants(p, flip=flip, ssim=ssim)
    if regions is not None:
        subs = {name: p.within(region) for name, region in regions.items()}
        out["regions"] = {name: _scalars(sub, False, False) if sub.N else None for name, sub in subs.items()}
    return out


def _constants(p: Pair, flip: bool, ssim: bool) -> dict:
    """The constants a :func:`metrics` result was computed with."""
    hdr = not p.clamped
    fp = flip_parameters(p) if flip else {}
    return {
        "eps": p.eps,
        "peak": p.peak,
        "data_range": p.peak,
        "white_point": "D65",
        "white_Y": 1.0,
        "jnd": JND_CIEDE2000,
        "flip_mode": "HDR" if hdr else "LDR",
        "exposure": 0.0,
        "significance_sigmas": SIGNIFICANCE_SIGMAS,
        "ssim_win_size": ssim_window(p) if ssim else None,
        "flip_ppd": float(fp["ppd"]) if flip else None,
        "flip_tonemapper": str(fp["tonemapper"]) if hdr and flip else None,
        "flip_start_exposure": float(fp["startExposure"]) if hdr and flip else None,
        "flip_stop_exposure": float(fp["stopExposure"]) if hdr and flip else None,
        "flip_num_exposures": int(fp["numExposures"]) if hdr and flip else None,
    }


def measure(image, reference, metric: str = "rmse", mask=None, *, variance=None, clamped: bool = True,
            eps: float = EPSILON, peak: float | None = None):
    """
    One scalar metric of an image against its reference, by name, in colour-science's
    style (``colour.delta_E(a, b, method=...)``): the inputs as :func:`metrics` takes them,
    validated once, then ``METRICS[metric]``'s function.

    Parameters
    ----------
    image, reference, mask, variance, clamped, eps, peak
        As for :func:`metrics`.
    metric
        A scalar metric of :data:`METRICS`: ``rmse``, ``mae``, ``relmse``, ``smape``,
        ``psnr``, ``ssim``, ``de2000_mean``, ``de2000_p95``, ``de2000_above_jnd``,
        ``flip_mean``, ``max_error``.

    Returns
    -------
    float or None
        The value :func:`metrics` would return under that name.

    Examples
    --------
    >>> reference = np.full((8, 8, 3), 0.5)
    >>> image = reference.copy()
    >>> image[2, 3] = 0.6
    >>> round(measure(image, reference, "rmse"), 6), round(measure(image, reference, "psnr"), 3)
    (0.0125, 38.062)
    """
    if metric not in METRICS or not METRICS[metric].scalar:
        names = [m.name for m in METRICS.values() if m.scalar]
        raise ValueError(f"metric: expected one of {', '.join(names)}, found {metric!r}")
    p = Pair.compared(image, reference, mask, variance, clamped=clamped, eps=eps, peak=peak)
    return METRICS[metric].function(p)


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
    return _maps(Pair.compared(image, reference, mask, clamped=clamped, eps=eps), flip)


def _maps(p: Pair, flip: bool) -> dict[str, np.ndarray]:
    maps = {"de2000": p.full(de2000_pixels(p)), "relative": p.full(relative_luminance_error(p))}
    if flip:
        maps["flip"] = p.full(flip_pixels(p))
    return maps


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
    if metric not in METRICS or METRICS[metric].per_pixel is None:
        names = [m.name for m in METRICS.values() if m.per_pixel]
        raise ValueError(f"metric: expected one of {', '.join(names)}, found {metric!r}")
    m = METRICS[metric]
    p = Pair.mapped(image, reference, mask, hdr=hdr)
    if not p.N:
        return p.full(np.zeros(0))
    if m.colour:
        p = p.as_rgb(metric)
    return p.full(m.per_pixel(p))
