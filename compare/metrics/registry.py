"""The one registry of metrics: :data:`METRICS`, name → :class:`Metric`, in colour-science's
style (``colour.DELTA_E_METHODS``): each entry carries its label, unit and which way is
better, and dispatches to the function that computes it on a validated
:class:`~compare.metrics.inputs.Pair` (a scalar, :attr:`Metric.function`) or maps it per
pixel (:attr:`Metric.per_pixel`). :func:`compare.metrics.metrics`,
:func:`~compare.metrics.error_maps`, :func:`~compare.metrics.pixel_errors` and
:func:`~compare.metrics.measure` validate their inputs once and call these; reports,
studies and ``shadecmp diff`` read the labels. Importing it loads numpy and
``flip-evaluator`` only (colour-science and scikit-image's SSIM come when first used).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from . import colour_difference as cd
from . import perceptual, pointwise
from .inputs import Pair

__all__ = ["Metric", "METRICS", "metric_label"]


@dataclass(frozen=True)
class Metric:
    """One metric: how it is computed, labelled and read.

    ``better``: ``"lower"`` or ``"higher"``. ``function(pair)``: its value over the
    compared pixels, for a scalar metric that :func:`compare.metrics.metrics` returns (a
    study or report may rank by it); None for a map only. ``per_pixel(pair)``: the (N,)
    error of each compared pixel, for a metric ``shadecmp diff --metric`` maps, with
    ``pixel`` saying in words what a pixel's error is; both None otherwise. ``colour``:
    it reads RGB as linear sRGB (a grey image is repeated to RGB first).
    """

    name: str
    label: str
    unit: str
    better: str
    function: Callable[[Pair], float | None] | None = None
    per_pixel: Callable[[Pair], np.ndarray] | None = None
    pixel: str | None = None
    colour: bool = False

    def __post_init__(self):
        if self.better not in ("lower", "higher"):
            raise ValueError(f"metric {self.name}: better must be 'lower' or 'higher', found {self.better!r}")
        if (self.per_pixel is None) != (self.pixel is None):
            raise ValueError(f"metric {self.name}: a per-pixel function needs its description (pixel) and back")

    @property
    def scalar(self) -> bool:
        """Whether :func:`compare.metrics.metrics` returns it."""
        return self.function is not None

    def __call__(self, pair: Pair):
        """The metric's value on ``pair`` (a scalar metric), else its per-pixel error (N,)."""
        return self.function(pair) if self.function is not None else self.per_pixel(pair)


_ABS = "largest channel |test - reference|, linear"

METRICS: dict[str, Metric] = {m.name: m for m in (
    Metric("rmse", "RMSE", "linear RGB", "lower", pointwise.rmse, pointwise.abs_error_pixels, _ABS),
    Metric("mae", "MAE", "linear RGB", "lower", pointwise.mae, pointwise.abs_error_pixels, _ABS),
    Metric("max", "max |Δ|", "linear RGB", "lower", None, pointwise.abs_error_pixels, _ABS),
    Metric("relmse", "relMSE", "", "lower", pointwise.relmse, pointwise.relmse_pixels,
           "largest channel (test - reference)² / (reference² + ε), ε = 0.01"),
    Metric("smape", "SMAPE", "", "lower", pointwise.smape, pointwise.smape_pixels,
           "largest channel 2|test - reference| / (|test| + |reference| + ε), ε = 0.01"),
    Metric("relative", "|ΔY| / (Y + ε)", "", "lower", None, cd.relative_pixels,
           "|Y_test - Y_ref| / (|Y_ref| + ε), relative luminance error, ε = 0.01", colour=True),
    Metric("psnr", "PSNR", "dB", "higher", pointwise.psnr),
    Metric("ssim", "SSIM", "", "higher", perceptual.ssim),
    Metric("de2000_mean", "mean ΔE00", "ΔE00", "lower", cd.de2000_mean, colour=True),
    Metric("de2000_p95", "95th percentile ΔE00", "ΔE00", "lower", cd.de2000_p95, colour=True),
    Metric("de2000_above_jnd", "share ΔE00 > 2.3", "", "lower", cd.de2000_above_jnd, colour=True),
    Metric("de2000", "ΔE00", "ΔE00", "lower", None, cd.de2000_pixels,
           "CIEDE2000 ΔE00 (linear sRGB -> L*a*b*, D65)", colour=True),
    Metric("flip_mean", "mean FLIP", "", "lower", perceptual.flip_mean, colour=True),
    Metric("flip", "FLIP", "", "lower", None, perceptual.flip_pixels,
           "FLIP per-pixel error (NVIDIA flip-evaluator)", colour=True),
    Metric("max_error", "max error", "linear RGB", "lower", pointwise.max_error),
)}
"""Every metric shadecmp computes, by name: the one registry (the computations, reports,
studies and ``shadecmp diff`` read it)."""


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
