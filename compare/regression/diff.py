"""Regression diffs: the comparison behind ``shadecmp diff`` and :mod:`compare.regression.testing`.

Compares a test image with a reference image the way OpenImageIO's ``idiff`` does, so
that a CI job can use it as a regression test (docs/design.md §5, "Regression use"):
:func:`diff_images` takes one test image and one reference, computes the per-pixel
errors of a chosen metric (:func:`compare.metrics.pixel_errors`), the counts over the
warn / fail thresholds, idiff's summary (mean, RMS, PSNR, max error and its pixel) and a
verdict; with the reference's variance, the z-test of :mod:`compare.regression.ztest`
instead of (or besides) thresholds. Files are read and written by
:mod:`localmodel.imageio`; the command is in :mod:`compare.cli`.

Exit codes (idiff's)
--------------------
======  ==========================================================================
0       PASS: no more pixels over ``--fail`` than ``--failpercent`` allows, none over
        ``--hardfail``, the z-test (if any) passes, and no more pixels over ``--warn``
        than ``--warnpercent`` allows; or, with ``--allowfailures N`` (N >= 1), at most N
        pixels over ``--fail``, whatever their error (idiff: "OK for this number of
        pixels to fail by any amount": the fail, hard-fail and warn tests are then passed)
1       WARNING: passes the failure tests, but more pixels than ``--warnpercent``
        allows are over ``--warn``
2       FAILURE: more pixels than ``--failpercent`` allows over ``--fail``, a pixel over
        ``--hardfail``, a pixel non-finite in only one image, or the z-test fails;
        also a command-line mistake that concerns no file (one line, as argparse)
3       the images (or the variance and its image) differ in size or channel count
4       a file cannot be read or written: missing, unreadable, not an image, a
        variance that is negative or not finite, an output folder that does not exist
======  ==========================================================================

A pixel is *over* a threshold T when its error is greater than T (idiff: ``error > T``);
a test fails when the count of such pixels is greater than ``percent / 100`` times the
compared pixels. Defaults are idiff's: warn = fail = 1e-6, percents 0, no hard limit, no
allowed failures; with a variance the thresholds are off unless given, and the z-test
decides.

``allowfailures`` (idiff's ``-allowfailures N``, OpenImageIO 2.3.19): when at most N
pixels are over ``--fail``, the comparison passes the threshold tests, as idiff's does.
Two departures, both stated in the result: the allowance needs N >= 1 (idiff tests
``nfail <= N`` also at its default N = 0, so that an image with no pixel over ``--fail``
never warns; here the warning test keeps its meaning), and it does not excuse a pixel
non-finite in only one image or a failed z-test (neither is an amount of error).

The worst pixel
---------------
idiff's ``Max error = 0.254902 @ (700, 222, B)  values are ... vs ...``: the largest
|d_c| over every compared value, its pixel (x = column, y = row, from the top left) and
channel, and the test and reference values of every channel there
(:attr:`DiffResult.worst_pixel`); for a metric other than the channel difference, the
same for the pixel of the largest metric error (:attr:`DiffResult.metric_worst_pixel`).
Channels are named R, G, B (, A) for 3 (4) channels, Y (, A) for 1 (2), else by index.

Per-pixel error of each metric
------------------------------
Images are (H, W, C) arrays; every colour value is *linear* (EXR, ``.npy``) or decoded
to linear (PNG: the sRGB transfer function of IEC 61966-2-1 removed), with the sRGB
primaries and D65 white for the colour metrics. d = test - reference, per channel c.

============  =====================================================================
metric        error of a pixel
============  =====================================================================
``rmse``      max_c |d_c| (idiff's: a pixel is over T when any channel is); ``mae``
              and ``max`` are the same map (they differ only in how the report
              summarises it, and the summary always gives mean, RMS and max)
``relmse``    max_c d_c² / (r_c² + ε), ε = 1e-2 (:data:`compare.metrics.EPSILON`)
``smape``     max_c 2|d_c| / (|t_c| + |r_c| + ε), ε = 1e-2
``relative``  |Y_t - Y_r| / (|Y_r| + ε): relative error of the luminance Y
              (:func:`compare.metrics.error_maps`'s ``relative``, absolute value)
``flip``      FLIP's per-pixel error in [0, 1] (:func:`compare.metrics.error_maps`):
              LDR-FLIP when every compared value of both images is <= 1, HDR-FLIP
              otherwise (``hdr=`` overrides)
``de2000``    CIEDE2000 ΔE00 (:func:`compare.metrics.error_maps`: linear sRGB -> XYZ ->
              L*a*b*, D65, white Y = 1); one JND is about 2.3
============  =====================================================================

A one-channel image is taken as grey (R = G = B) by ``relative``, ``flip`` and
``de2000``, which need RGB. The summary's mean error, RMS error and peak SNR are
idiff's, always on the linear |d| over every compared channel value: mean |d|, sqrt of
mean d², and 20·log10(1 / RMS) (peak 1); they equal :func:`compare.metrics.metrics`'s
``mae``, ``rmse`` and ``psnr`` with ``peak=1``.

Non-finite values
-----------------
A pixel that is non-finite (NaN or ±Inf in any channel) in *both* images is left out
("undefined in both": the exact tier's NaN where it has no reference, matched by the
test). A pixel non-finite in only one image is a failure, whatever ``--failpercent``
allows: it is counted, reported with its first position, and fails the comparison.

The z-test
----------
With a variance, :func:`compare.regression.ztest.z_test` decides (its docstring says how).

References
----------
-   OpenImageIO ``idiff``: https://openimageio.readthedocs.io/en/latest/idiff.html
    (options ``-fail``, ``-failpercent``, ``-hardfail``, ``-allowfailures``, ``-warn``,
    ``-warnpercent``, ``-q``, ``-o``; exit codes 0-4; the summary lines), and its source,
    ``src/idiff/idiff.cpp`` (the order of the tests, the worst pixel's line).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..metrics import METRICS, as_image, finite_pixels, pixel_errors
from .ztest import DEFAULT_ALPHA, DEFAULT_PASS_RATE, DEFAULT_Z_BOUND, ZTestResult, z_test

__all__ = ["CHANNEL_NAMES", "DEFAULT_THRESHOLD", "EXIT_FAIL", "EXIT_FILE", "EXIT_PASS", "EXIT_SIZE", "EXIT_WARN", "STATUS",
           "DiffResult", "SizeMismatch", "diff_images", "shape_text"]

EXIT_PASS, EXIT_WARN, EXIT_FAIL, EXIT_SIZE, EXIT_FILE = 0, 1, 2, 3, 4
"""idiff's exit codes: pass, warning, failure, size mismatch, file error."""

STATUS = {EXIT_PASS: "PASS", EXIT_WARN: "WARNING", EXIT_FAIL: "FAILURE",
          EXIT_SIZE: "SIZE MISMATCH", EXIT_FILE: "FILE ERROR"}

DEFAULT_THRESHOLD: float = 1e-6
"""idiff's default warn and fail thresholds (used when no variance is given)."""

CHANNEL_NAMES = {1: ("Y",), 2: ("Y", "A"), 3: ("R", "G", "B"), 4: ("R", "G", "B", "A")}
"""The names of an image's channels by their count (other counts: ``"channel k"``)."""


def channel_name(c: int, channels: int) -> str:
    """The name of channel ``c`` of an image of ``channels`` channels."""
    names = CHANNEL_NAMES.get(channels)
    return names[c] if names else f"channel {c}"


class SizeMismatch(Exception):
    """Two images (or an image and its variance) differ in size or channels (exit 3)."""


def shape_text(a: np.ndarray) -> str:
    """``"WxH, C channels"``."""
    return f"{a.shape[1]}x{a.shape[0]}, {a.shape[2]} channel{'s' if a.shape[2] != 1 else ''}"


@dataclass(frozen=True, eq=False)
class DiffResult:
    """
    The outcome of :func:`diff_images`.

    Attributes
    ----------
    status : str
        "PASS", "WARNING" or "FAILURE".
    exit_code : int
        0, 1 or 2 (idiff's).
    reasons : tuple[str, ...]
        Why it failed or warned.
    test_name, reference_name : str
        Labels for the summary (file names for the command).
    width, height, channels : int
    metric : str
    pixels : int
        Compared pixels: finite in both (and in the mask).
    undefined_pixels, nonfinite_mismatch : int
        Pixels non-finite in both (left out), and in only one (failures).
    nonfinite_first_xy : list[int] | None
        (x, y) of the first pixel non-finite in only one image.
    mean_error, rms_error, psnr : float
        idiff's: mean |d|, sqrt(mean d²) over every compared channel value, and
        20·log10(1 / RMS) (inf for identical images).
    max_error, max_error_xy, max_error_values : float, list[int] | None, list | None
        The largest |d_c|, its pixel (x, y), and the test and reference values there.
    metric_mean, metric_max, metric_max_xy : float, float, list[int] | None
        The metric's per-pixel error: mean and maximum over compared pixels and where.
    worst_pixel, metric_worst_pixel : dict | None
        The pixel of the largest |d_c| (idiff's max error) and that of the largest metric
        error: ``x``, ``y`` (column and row from the top left), ``channel`` and
        ``channel_name`` (of the largest |d_c| there), ``error`` (|d_c|, or the metric's
        error), and per channel the ``test`` and ``reference`` values and their
        ``difference`` test − reference (linear). None when no pixel was compared.
    thresholds : dict
        ``warn``, ``fail``, ``hardfail``: ``threshold`` (None: off), ``percent``
        allowed, ``pixels`` over it, ``share`` of compared pixels over it; ``fail`` also
        ``allowed_pixels`` (``allowfailures``).
    allowed : bool
        The fail-count was within ``allowfailures`` (>= 1), which passed the threshold tests.
    ztest : ZTestResult | None
    error_map : ndarray (H, W)
        The metric's per-pixel error (NaN where not compared).
    """

    status: str
    exit_code: int
    reasons: tuple
    test_name: str
    reference_name: str
    width: int
    height: int
    channels: int
    metric: str
    pixels: int
    undefined_pixels: int
    nonfinite_mismatch: int
    nonfinite_first_xy: list | None
    mean_error: float
    rms_error: float
    psnr: float
    max_error: float
    max_error_xy: list | None
    max_error_values: list | None
    metric_mean: float
    metric_max: float
    metric_max_xy: list | None
    thresholds: dict
    worst_pixel: dict | None = None
    metric_worst_pixel: dict | None = None
    allowed: bool = False
    ztest: ZTestResult | None = None
    error_map: np.ndarray = field(default=None, repr=False)

    @property
    def passed(self) -> bool:
        """Not a failure (PASS or WARNING)."""
        return self.exit_code != EXIT_FAIL

    def to_dict(self) -> dict:
        """The result as plain data (what ``--json`` prints)."""
        out = {"result": self.status}
        for k in self.__dataclass_fields__:
            if k in ("status", "error_map"):
                continue
            v = getattr(self, k)
            out[k] = v.to_dict() if isinstance(v, ZTestResult) else (list(v) if isinstance(v, tuple) else v)
        out["metric_description"] = METRICS[self.metric].pixel
        return out

    def summary(self) -> str:
        """idiff's report: what was compared, mean / RMS / PSNR / max, counts, verdict."""
        def xy(p):
            return f"({p[0]}, {p[1]})"

        def values(v):
            return ", ".join(f"{c:.6g}" for c in v)

        lines = [f'Comparing "{self.test_name}" and "{self.reference_name}"',
                 f"  {self.width}x{self.height}, {self.channels} channel{'s' if self.channels != 1 else ''}: "
                 f"{self.pixels} pixels compared, {self.undefined_pixels} undefined in both; "
                 f"metric {self.metric} ({METRICS[self.metric].pixel})",
                 f"  Mean error = {self.mean_error:.6g}",
                 f"  RMS error = {self.rms_error:.6g}",
                 f"  Peak SNR = {self.psnr:.6g}"]
        w = self.worst_pixel
        if w is not None and self.max_error != 0.0:           # idiff names no pixel for identical images
            lines.append(f"  Max error = {self.max_error:.6g} @ ({w['x']}, {w['y']}, {w['channel_name']})  "
                         f"values are {values(w['test'])} vs {values(w['reference'])}")
        else:
            lines.append(f"  Max error = {self.max_error:.6g}")
        m = self.metric_worst_pixel
        if self.metric not in ("rmse", "mae", "max") and m is not None:
            lines.append(f"  Mean {self.metric} = {self.metric_mean:.6g}, Max {self.metric} = "
                         f"{self.metric_max:.6g} @ {xy(self.metric_max_xy)}  "
                         f"values are {values(m['test'])} vs {values(m['reference'])}")
        if self.nonfinite_mismatch:
            lines.append(f"  {self.nonfinite_mismatch} pixels non-finite in only one image, the first @ "
                         f"{xy(self.nonfinite_first_xy)}")
        shown = set()
        for kind in ("warn", "fail", "hardfail"):
            t = self.thresholds[kind]
            if t["threshold"] is None or (kind != "hardfail" and (t["threshold"], t["percent"]) in shown):
                continue
            shown.add((t["threshold"], t["percent"]))
            share = 100.0 * t["share"]
            allowed = "" if kind == "hardfail" else f", {t['percent']:g}% allowed"
            if kind == "fail" and t.get("allowed_pixels"):
                allowed += f", or up to {t['allowed_pixels']} pixel{'s' if t['allowed_pixels'] != 1 else ''}"
            lines.append(f"  {t['pixels']} pixels ({share:.4g}%) over {t['threshold']:g} ({kind}{allowed})")
        if self.ztest is not None:
            lines += ["  " + s for s in self.ztest.summary_lines()]
        lines += [f"  {'failed' if self.exit_code == EXIT_FAIL else 'warning'}: {r}" for r in self.reasons]
        if self.allowed:
            n, allowed = self.thresholds["fail"]["pixels"], self.thresholds["fail"]["allowed_pixels"]
            lines.append(f"  {n} pixel{'s' if n != 1 else ''} over the fail threshold, within --allowfailures "
                         f"{allowed}: the threshold tests pass")
        lines.append(self.status)
        return "\n".join(lines)


def _xy(m: np.ndarray, j: int) -> list[int]:
    row, col = np.argwhere(m)[j]
    return [int(col), int(row)]


def _worst(x: np.ndarray, r: np.ndarray, xy: list[int], error: float) -> dict:
    """The worst pixel's record (:attr:`DiffResult.worst_pixel`) at ``xy`` = (x, y)."""
    col, row = xy
    t, ref = x[row, col].astype(np.float64), r[row, col].astype(np.float64)
    c = int(np.argmax(np.abs(t - ref)))
    return {"x": col, "y": row, "channel": c, "channel_name": channel_name(c, x.shape[2]), "error": error,
            "test": t.tolist(), "reference": ref.tolist(), "difference": (t - ref).tolist()}


def diff_images(image, reference, *, metric: str = "rmse", fail: float | None = None,
                failpercent: float = 0.0, hardfail: float | None = None, allowfailures: int = 0,
                warn: float | None = None, warnpercent: float = 0.0, variance=None, test_variance=None, alpha: float = DEFAULT_ALPHA,
                z_bound: float = DEFAULT_Z_BOUND, pass_rate: float = DEFAULT_PASS_RATE,
                variance_floor: float = 0.0, mask=None, hdr: bool | None = None,
                test_name: str = "test", reference_name: str = "reference") -> DiffResult:
    """
    Compare ``image`` with ``reference`` as ``idiff`` does, or statistically with a variance.

    Parameters
    ----------
    image, reference
        (H, W) or (H, W, C) linear values (see :func:`localmodel.imageio.read_image`) of the same shape.
    metric
        The per-pixel error the thresholds apply to (:data:`METRICS`; default ``rmse``:
        the largest channel's |d|, as idiff).
    fail, warn
        Thresholds on the per-pixel error. Default (None): idiff's 1e-6 without a
        variance, off with one (the z-test decides); ``math.inf`` turns one off.
    failpercent, warnpercent
        Percent of compared pixels allowed over ``fail`` / ``warn`` (default 0).
    hardfail
        Fail if any pixel's error is over this (default None: off).
    allowfailures
        idiff's ``-allowfailures``: pass when at most this many pixels are over ``fail``,
        by any amount (default 0: off; see the module's docstring for the two departures).
    variance, test_variance
        The reference's (and the test's) per-value variance: runs :func:`z_test`,
        whose failure fails the comparison.
    alpha, z_bound, pass_rate, variance_floor
        The z-test's settings (:func:`z_test`).
    mask
        Optional (H, W) bool: compare only these pixels.
    hdr
        FLIP only (:func:`pixel_errors`).
    test_name, reference_name
        Labels in the summary.

    Returns
    -------
    DiffResult

    Raises
    ------
    ValueError
        Shapes differ (a :class:`SizeMismatch` for the command), a setting is out of
        range, or a variance is negative or not finite.

    Examples
    --------
    >>> ref = np.zeros((4, 4, 3))
    >>> test = ref.copy(); test[1, 2] = 0.01
    >>> r = diff_images(test, ref, fail=0.1, warn=0.001)
    >>> r.status, r.max_error_xy, r.thresholds["warn"]["pixels"]
    ('WARNING', [2, 1], 1)
    """
    if metric not in METRICS or METRICS[metric].pixel is None:
        names = [m.name for m in METRICS.values() if m.pixel]
        raise ValueError(f"metric: expected one of {', '.join(names)}, found {metric!r}")
    x, r = as_image("image", image), as_image("reference", reference)
    if x.shape != r.shape:
        raise SizeMismatch(f"images differ in size: {test_name} is {shape_text(x)}, "
                           f"{reference_name} {shape_text(r)}")
    for name, p in (("failpercent", failpercent), ("warnpercent", warnpercent)):
        if not 0.0 <= p <= 100.0:
            raise ValueError(f"{name}: expected a percentage in [0, 100], found {p}")
    for name, t in (("fail", fail), ("warn", warn), ("hardfail", hardfail)):
        if t is not None and (math.isnan(t) or t < 0):
            raise ValueError(f"{name}: expected a threshold >= 0, found {t}")
    if isinstance(allowfailures, bool) or not isinstance(allowfailures, (int, np.integer)) or allowfailures < 0:
        raise ValueError(f"allowfailures: expected a count of pixels >= 0, found {allowfailures!r}")
    allowfailures = int(allowfailures)
    statistical = variance is not None
    if fail is None:
        fail = None if statistical else DEFAULT_THRESHOLD
    if warn is None:
        warn = None if statistical else DEFAULT_THRESHOLD
    fail = None if fail is not None and math.isinf(fail) else fail
    warn = None if warn is not None and math.isinf(warn) else warn
    hardfail = None if hardfail is not None and math.isinf(hardfail) else hardfail

    # ---- Which pixels ------------------------------------------------------------------
    H, W, C = x.shape
    region = np.ones((H, W), dtype=bool) if mask is None else np.asarray(mask, dtype=bool)
    if region.shape != (H, W):
        raise ValueError(f"mask: expected shape {(H, W)}, found {region.shape}")
    finite_x = finite_pixels(x)
    finite_r = finite_pixels(r)
    m = region & finite_x & finite_r
    undefined = region & ~finite_x & ~finite_r
    mismatch = region & (finite_x ^ finite_r)
    N = int(m.sum())

    # ---- idiff's summary on the linear differences -------------------------------------
    if N:
        d = x[m] - r[m]
        ad = np.abs(d)
        mean_error = float(ad.mean())
        rms_error = math.sqrt(float(np.mean(d * d)))
        psnr = math.inf if rms_error == 0.0 else 20.0 * math.log10(1.0 / rms_error)
        per_pixel = ad.max(axis=1)
        j = int(np.argmax(per_pixel))
        max_error, max_xy = float(per_pixel[j]), _xy(m, j)
        row, col = max_xy[1], max_xy[0]
        max_values = [x[row, col].tolist(), r[row, col].tolist()]
        worst = _worst(x, r, max_xy, max_error)
    else:
        mean_error = rms_error = max_error = 0.0
        psnr, max_xy, max_values, worst = math.inf, None, None, None

    # ---- The metric's per-pixel error and the thresholds -------------------------------
    emap = pixel_errors(x, r, metric, m, hdr=hdr)
    e = emap[m]
    if N:
        j = int(np.argmax(e))
        metric_mean, metric_max, metric_xy = float(e.mean()), float(e[j]), _xy(m, j)
        metric_worst = _worst(x, r, metric_xy, metric_max)
    else:
        metric_mean, metric_max, metric_xy, metric_worst = 0.0, 0.0, None, None

    def over(threshold, percent):
        n = int(np.sum(e > threshold)) if threshold is not None else 0
        return {"threshold": threshold, "percent": float(percent), "pixels": n, "share": n / N if N else 0.0}

    thresholds = {"warn": over(warn, warnpercent), "fail": over(fail, failpercent) | {"allowed_pixels": allowfailures},
                  "hardfail": over(hardfail, 0.0)}

    z = None
    if statistical:
        z = z_test(x, r, variance, test_variance, alpha=alpha, z_bound=z_bound, pass_rate=pass_rate,
                   variance_floor=variance_floor, mask=m)

    # ---- Verdict (idiff's order: failure, then warning) --------------------------------
    failures, warnings = [], []
    if mismatch.any():
        failures.append(f"{int(mismatch.sum())} pixel(s) non-finite in only one image")
    t = thresholds["fail"]
    # idiff: within -allowfailures the fail, hard-fail and warn tests are passed.
    allowed = allowfailures >= 1 and fail is not None and t["pixels"] <= allowfailures
    if allowed:
        pass
    elif fail is not None and t["pixels"] > failpercent / 100.0 * N:
        failures.append(f"{t['pixels']} pixels ({100 * t['share']:.4g}%) over the fail threshold {fail:g}, "
                        f"{failpercent:g}% allowed")
    if not allowed and hardfail is not None and thresholds["hardfail"]["pixels"]:
        failures.append(f"max {metric} error {metric_max:.6g} is over the hard limit {hardfail:g}")
    if z is not None and not z.passed:
        failures += [f"z-test: {s}" for s in z.reasons]
    t = thresholds["warn"]
    if not failures and not allowed and warn is not None and t["pixels"] > warnpercent / 100.0 * N:
        warnings.append(f"{t['pixels']} pixels ({100 * t['share']:.4g}%) over the warn threshold {warn:g}, "
                        f"{warnpercent:g}% allowed")
    code = EXIT_FAIL if failures else EXIT_WARN if warnings else EXIT_PASS
    first = _xy(mismatch, 0) if mismatch.any() else None
    return DiffResult(
        status=STATUS[code], exit_code=code, reasons=tuple(failures or warnings), test_name=test_name,
        reference_name=reference_name, width=W, height=H, channels=C, metric=metric, pixels=N,
        undefined_pixels=int(undefined.sum()), nonfinite_mismatch=int(mismatch.sum()), nonfinite_first_xy=first,
        mean_error=mean_error, rms_error=rms_error, psnr=psnr, max_error=max_error, max_error_xy=max_xy,
        max_error_values=max_values, metric_mean=metric_mean, metric_max=metric_max, metric_max_xy=metric_xy,
        thresholds=thresholds, worst_pixel=worst, metric_worst_pixel=metric_worst, allowed=allowed, ztest=z,
        error_map=emap)

