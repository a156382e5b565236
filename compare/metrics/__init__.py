"""
Image comparison metrics
========================

Compares a rendered image with its reference over the pixels both cover (docs/design.md §5)
and draws per-pixel error maps:

-   :func:`compare.metrics.metrics`: one image against one reference: RMSE, MAE,
    relMSE, SMAPE, PSNR, SSIM, CIEDE2000 (mean, 95th percentile, share above one
    JND), FLIP mean, the largest error and where it is, and, given the
    reference's variance, whether the error stands above the reference's noise.
-   :func:`compare.metrics.measure`: one of them, by name.
-   :func:`compare.metrics.silhouette`: where the two coverages disagree.
-   :func:`compare.metrics.compared_mask`: the pixels the comparison uses by
    default: fully covered in both images and defined in the reference.
-   :func:`compare.metrics.error_maps`: per-pixel CIEDE2000, FLIP and signed
    relative luminance error.
-   :func:`compare.metrics.pixel_errors`: the per-pixel error of one metric, the
    map ``shadecmp diff`` thresholds.
-   :data:`compare.metrics.METRICS`: the one registry of metrics: name, label,
    unit, which way is better, what a pixel's error is, and the function that
    computes it.

Every image here is *linear* RGB with the *sRGB* primaries and the *D65*
whitepoint of IEC 61966-2-1 (no transfer function applied), diffuse white = 1.

The package, by stage:

-   :mod:`~compare.metrics.inputs`: :class:`Pair`, the one validation of an image
    and its reference, and what several metrics share;
-   :mod:`~compare.metrics.pointwise`: RMSE, MAE, relMSE, SMAPE, PSNR, the largest
    error, the significance against the reference's noise;
-   :mod:`~compare.metrics.colour_difference`: CIEDE2000 and the relative luminance
    error (colour-science);
-   :mod:`~compare.metrics.perceptual`: FLIP (NVIDIA's ``flip-evaluator``) and SSIM
    (scikit-image's);
-   :mod:`~compare.metrics.registry`: :data:`METRICS` and :func:`metric_label`;
-   :mod:`~compare.metrics.compute`: :func:`metrics`, :func:`measure`,
    :func:`error_maps`, :func:`pixel_errors`, which dispatch through the registry;
-   :mod:`~compare.metrics.silhouettes`: :func:`silhouette`, :func:`compared_mask`.

This package imports neither Mitsuba, Dr.Jit nor :mod:`localmodel`; colour-science
and scikit-image's SSIM (over a second each to import) load when first used, so that
the registry's labels cost a report's wording or ``shadecmp --help`` nothing.
``SRGB_COLOURSPACE`` and ``CCS_WHITEPOINT_D65`` are resolved on first access.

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

from .colour_difference import CCS_whitepoint_D65, sRGB_colourspace
from .compute import error_maps, measure, metrics, metrics_and_maps, pixel_errors
from .constants import EPSILON, JND_CIEDE2000, SIGNIFICANCE_SIGMAS
from .inputs import Pair, as_image, finite_pixels
from .registry import METRICS, Metric, metric_label
from .silhouettes import compared_mask, silhouette

__all__ = [
    "CCS_WHITEPOINT_D65",
    "EPSILON",
    "JND_CIEDE2000",
    "METRICS",
    "Metric",
    "Pair",
    "SIGNIFICANCE_SIGMAS",
    "SRGB_COLOURSPACE",
    "as_image",
    "compared_mask",
    "error_maps",
    "finite_pixels",
    "measure",
    "metric_label",
    "metrics",
    "metrics_and_maps",
    "pixel_errors",
    "silhouette",
]

_LAZY = {"SRGB_COLOURSPACE": sRGB_colourspace, "CCS_WHITEPOINT_D65": CCS_whitepoint_D65}


def __getattr__(name: str):
    """``SRGB_COLOURSPACE`` (:func:`~compare.metrics.colour_difference.sRGB_colourspace`) and
    ``CCS_WHITEPOINT_D65``, made by colour-science on first access."""
    if name in _LAZY:
        return _LAZY[name]()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
