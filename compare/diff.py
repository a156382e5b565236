"""
Regression diffs: ``shadecmp diff`` and the comparison behind :mod:`compare.testing`
==================================================================================

Compares a test image with a reference image the way OpenImageIO's ``idiff`` does, so
that a CI job can use it as a regression test (DESIGN.md section 5, "Regression use"):

-   :func:`compare.diff.diff_images`: one test image against one reference: per-pixel
    errors of a chosen metric, the counts over the warn / fail thresholds, idiff's
    summary (mean, RMS, PSNR, max error and its pixel) and a verdict; with the
    reference's variance, a statistical z-test instead of (or besides) thresholds.
-   :func:`compare.diff.z_test`: the z-test alone (Mitsuba 3's
    ``RenderingRegressionTest``: per-pixel z, two-sided p-values, a Šidák-corrected
    per-pixel significance and a pixel pass rate).
-   :func:`compare.diff.pixel_errors`: the per-pixel error map of a metric.
-   :func:`compare.diff.load_image`, :func:`compare.diff.save_image`: EXR, PNG (8- and
    16-bit) and numpy ``.npy`` files.
-   :func:`compare.diff.add_parser`, :func:`compare.diff.run`, :func:`compare.diff.main`:
    the ``shadecmp diff`` command (``python -m compare.diff TEST REF ...`` on its own).

Exit codes (idiff's)
--------------------
======  ==========================================================================
0       PASS: no more pixels over ``--fail`` than ``--failpercent`` allows, none over
        ``--hardfail``, the z-test (if any) passes, and no more pixels over ``--warn``
        than ``--warnpercent`` allows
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
compared pixels. Defaults are idiff's: warn = fail = 1e-6, percents 0, no hard limit;
with a variance the thresholds are off unless given, and the z-test decides.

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

The z-test (with the reference's variance)
------------------------------------------
For a physical reference (``shadecmp reference --tier physical`` writes
``ref.variance.exr`` beside ``ref.exr``; :attr:`reference.Reference.variance`) the
question is not "how different" but "more different than the reference's noise
explains". Per channel, z = d / sqrt(σ²_ref + σ²_test) (σ²_test when the test image has
a variance too, e.g. two independent renders); the two-sided p-value
p_c = erfc(|z_c| / √2). A pixel's p-value combines its C channels by Šidák,
p = 1 - (1 - min_c p_c)^C, valid for any correlation between the channels. Over the N
tested pixels the per-pixel significance is Šidák's α_pixel = 1 - (1 - α)^(1/N)
(α = 0.01 by default), and the test fails when

1.  any pixel has p < α_pixel (equivalently, the image's p-value
    1 - (1 - min p)^N is below α), or
2.  the pixel pass rate, the share of tested pixels whose largest |z_c| is below the
    bound (default 3), is below the required rate (default 0.95).

False positives: under the null hypothesis (both images estimate the same image, with
Gaussian errors of the stated variance, independent between pixels), criterion 1 fails
with probability at most α: exactly α when the channels' errors are independent, and
1 - (1 - α)^(1/C) (about α/3) when they are fully correlated, as in an RGB path tracer,
whose channels come from the same paths. Criterion 2 adds at most the binomial tail
P(F > (1 - rate)·N) with F ~ Binomial(N, q), q = min(1, C·erfc(bound / √2)); the result
reports it (``pass_rate_false_positive_bound``): below 1e-3 for N >= 100 at the defaults.
A pixel whose variance is estimated from few paths has heavier tails than a Gaussian
(at 16 paths 5 of 200 pairs were rejected at α = 0.01); use at least 64 paths per pixel, where
``tests/test_diff.py`` measures the rate on Mitsuba references at or below α.

Zero variance: a channel whose total variance is 0 is deterministic: equal values (to
float32 precision, :data:`ZERO_VARIANCE_RTOL`) give z = 0, different values z = ∞
(p = 0, a failure: a difference where neither image claims any noise). A pixel with
every channel at zero variance is not a random test and is left out of N (it must be
equal: shadecmp's references have zero variance only where no path is traced, i.e. the
background and unlit markers, which show the same values in any render; lit pixels carry
at least the float32 floor (2⁻¹⁶·value)²).
``variance_floor`` (``--variance-floor``) raises every total variance to at least that
value, as Mitsuba's test does with 1e-4, for references whose variance is not honest.

References
----------
-   OpenImageIO ``idiff``: https://openimageio.readthedocs.io/en/latest/idiff.html
    (options ``-fail``, ``-failpercent``, ``-hardfail``, ``-warn``, ``-warnpercent``,
    ``-o``; exit codes 0-4; the summary lines).
-   Mitsuba 3, ``mitsuba.python.testing.RenderingRegressionTest`` (``run``: z-test,
    Šidák correction, pixel success rate, the p-value image written on failure).
-   Šidák, Z. (1967). Rectangular confidence regions for the means of multivariate
    normal distributions. Journal of the American Statistical Association, 62(318),
    626-633. doi:10.1080/01621459.1967.10482935
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import tempfile
from dataclasses import dataclass, field

import numpy as np

__all__ = [
    "DEFAULT_ALPHA",
    "DEFAULT_PASS_RATE",
    "DEFAULT_THRESHOLD",
    "DEFAULT_Z_BOUND",
    "EXIT_FAIL",
    "EXIT_FILE",
    "EXIT_PASS",
    "EXIT_SIZE",
    "EXIT_WARN",
    "METRICS",
    "ZERO_VARIANCE_RTOL",
    "DiffResult",
    "FileError",
    "SizeMismatch",
    "VarianceError",
    "ZTestResult",
    "add_parser",
    "build_parser",
    "diff_images",
    "load_image",
    "main",
    "pixel_errors",
    "pvalue_display",
    "run",
    "save_image",
    "z_test",
]

EXIT_PASS, EXIT_WARN, EXIT_FAIL, EXIT_SIZE, EXIT_FILE = 0, 1, 2, 3, 4
"""idiff's exit codes: pass, warning, failure, size mismatch, file error."""

STATUS = {EXIT_PASS: "PASS", EXIT_WARN: "WARNING", EXIT_FAIL: "FAILURE",
          EXIT_SIZE: "SIZE MISMATCH", EXIT_FILE: "FILE ERROR"}

DEFAULT_THRESHOLD: float = 1e-6
"""idiff's default warn and fail thresholds (used when no variance is given)."""

DEFAULT_ALPHA: float = 0.01
"""Whole-image significance level of the z-test (Mitsuba 3's)."""

DEFAULT_Z_BOUND: float = 3.0
"""|z| below which a pixel counts as passing in the pass rate (3 standard deviations, as
:data:`compare.metrics.SIGNIFICANCE_SIGMAS`)."""

ZERO_VARIANCE_RTOL: float = 2.0**-22
"""Values of a zero-variance channel are equal when |d| <= this × max(|test|, |ref|):
equal to float32 precision (each rounding is at most 2⁻²⁴ relative), so that a reference
stored as float32 (EXR, ``.npy``) matches the float64 image it was written from."""

DEFAULT_PASS_RATE: float = 0.95
"""Required share of tested pixels with |z| below :data:`DEFAULT_Z_BOUND`."""

METRICS: dict[str, tuple[str, str]] = {
    "rmse": ("largest channel |test - reference|, linear", "|Δ| (linear)"),
    "mae": ("largest channel |test - reference|, linear", "|Δ| (linear)"),
    "max": ("largest channel |test - reference|, linear", "|Δ| (linear)"),
    "relmse": ("largest channel (test - reference)² / (reference² + ε), ε = 0.01", "Δ² / (r² + ε)"),
    "smape": ("largest channel 2|test - reference| / (|test| + |reference| + ε), ε = 0.01", "SMAPE"),
    "relative": ("|Y_test - Y_ref| / (|Y_ref| + ε), relative luminance error, ε = 0.01", "|ΔY| / (Y + ε)"),
    "flip": ("FLIP per-pixel error (NVIDIA flip-evaluator)", "FLIP"),
    "de2000": ("CIEDE2000 ΔE00 (linear sRGB -> L*a*b*, D65)", "ΔE00"),
}
"""Metric name -> (what a pixel's error is, colour bar label)."""

_COLOUR_METRICS = ("relative", "flip", "de2000")


class FileError(Exception):
    """A file cannot be read or written, or holds what no image may hold (exit 4)."""


class SizeMismatch(Exception):
    """Two images (or an image and its variance) differ in size or channels (exit 3)."""


class VarianceError(ValueError):
    """A variance holds a negative or non-finite value where pixels are compared.

    ``which`` is ``"variance"`` (the reference's) or ``"test_variance"``."""

    def __init__(self, which: str, message: str):
        super().__init__(f"{which}: {message}")
        self.which = which
        self.detail = message


class _Usage(Exception):
    """A command-line mistake that concerns no file (exit 2, one line)."""


# ---- Files -------------------------------------------------------------------------------


def load_image(path) -> np.ndarray:
    """
    Read an image file as linear float64 (H, W, C).

    Parameters
    ----------
    path
        ``.npy``: a numeric array (H, W) or (H, W, C), taken as linear values as they
        are (a 2-D array becomes C = 1). Anything else is read by Mitsuba's ``Bitmap``:
        OpenEXR (linear float), PNG 8- or 16-bit (sRGB-decoded to linear; grey
        replicated, alpha dropped), and the other formats ``Bitmap`` reads; these come
        back with C = 3.

    Returns
    -------
    :class:`numpy.ndarray`
        (H, W, C) float64, row 0 at the top; NaN and Inf kept.

    Raises
    ------
    FileError
        The file is missing, unreadable, or not an image.

    Examples
    --------
    >>> import tempfile, os.path
    >>> path = os.path.join(tempfile.mkdtemp(), "a.npy")
    >>> np.save(path, np.zeros((2, 3)))
    >>> load_image(path).shape
    (2, 3, 1)
    """
    path = os.fspath(path)
    if not os.path.exists(path):
        raise FileError(f"{path}: no such file")
    if os.path.isdir(path):
        raise FileError(f"{path}: is a folder, expected an image file")
    if path.lower().endswith(".npy"):
        try:
            a = np.load(path, allow_pickle=False)
        except (OSError, ValueError, EOFError) as e:
            raise FileError(f"{path}: cannot read as a numpy .npy array: {e}") from None
        if not (np.issubdtype(a.dtype, np.integer) or np.issubdtype(a.dtype, np.floating)
                or a.dtype == np.bool_):
            raise FileError(f"{path}: expected a real-valued array, found dtype {a.dtype}")
        if a.ndim == 2:
            a = a[..., None]
        if a.ndim != 3 or a.shape[2] < 1 or a.shape[0] < 1 or a.shape[1] < 1:
            raise FileError(f"{path}: expected an (H, W) or (H, W, C) image array, found shape {a.shape}")
        return a.astype(np.float64)
    from localmodel.imageio import read_image

    try:
        a = read_image(path)
    except (OSError, RuntimeError, ValueError) as e:
        reason = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
        raise FileError(f"{path}: cannot read as an image: {reason}") from None
    return np.asarray(a, dtype=np.float64)


def _atomic(path: str, write) -> None:
    """Run ``write(temporary_path)`` and rename the result onto ``path``."""
    path = os.fspath(path)
    folder = os.path.dirname(os.path.abspath(path))
    name = os.path.basename(path)
    fd, tmp = tempfile.mkstemp(dir=folder, prefix=f".{name}.", suffix=os.path.splitext(name)[1])
    os.close(fd)
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o666 & ~umask)
    try:
        write(tmp)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def save_image(path, image) -> None:
    """
    Write a linear image (H, W) or (H, W, C) by its extension, atomically.

    ``.npy``: float32 as given (C kept). ``.exr``: linear float32 RGB. ``.png``: sRGB
    8-bit. EXR and PNG need C = 3 (C = 1 is written as grey). The file appears whole or
    not at all (written beside, then renamed).

    Examples
    --------
    >>> import tempfile, os.path
    >>> path = os.path.join(tempfile.mkdtemp(), "a.npy")
    >>> save_image(path, np.ones((2, 2, 3)))
    >>> load_image(path).dtype, load_image(path).shape
    (dtype('float64'), (2, 2, 3))
    """
    path = os.fspath(path)
    a = np.asarray(image, dtype=np.float32)
    ext = os.path.splitext(path)[1].lower()
    if ext == ".npy":
        def write(tmp):
            with open(tmp, "wb") as f:
                np.save(f, np.ascontiguousarray(a))
        _atomic(path, write)
        return
    if ext not in (".exr", ".png"):
        raise ValueError(f"{path}: expected .npy, .exr or .png")
    if a.ndim == 2:
        a = a[..., None]
    if a.ndim != 3 or a.shape[2] not in (1, 3):
        raise ValueError(f"{path}: EXR and PNG need an (H, W, 3) or (H, W, 1) image, found {a.shape}")
    if a.shape[2] == 1:
        a = np.repeat(a, 3, axis=2)
    from localmodel.imageio import write_image

    write_image(path, a)   # atomic itself


def _write_map(path: str, values: np.ndarray, *, title: str, label: str) -> None:
    """An (H, W) map: ``.png`` with a colour bar, ``.exr`` grey linear, ``.npy`` float32."""
    if path.lower().endswith(".png"):
        from compare.metrics import write_error_map

        write_error_map(path, values, title=title, label=label)
    else:
        save_image(path, values)


# ---- Per-pixel errors --------------------------------------------------------------------


def _as_image(name: str, a) -> np.ndarray:
    a = np.asarray(a, dtype=np.float64)
    if a.ndim == 2:
        a = a[..., None]
    if a.ndim != 3 or a.shape[2] < 1:
        raise ValueError(f"{name}: expected an (H, W) or (H, W, C) image, found shape {a.shape}")
    return a


def _rgb(name: str, a: np.ndarray, metric: str) -> np.ndarray:
    if a.shape[2] == 3:
        return a
    if a.shape[2] == 1:
        return np.repeat(a, 3, axis=2)
    raise ValueError(f"{name}: metric {metric} needs RGB (3 channels) or grey (1), found {a.shape[2]} channels")


def _shape_text(a: np.ndarray) -> str:
    return f"{a.shape[1]}x{a.shape[0]}, {a.shape[2]} channel{'s' if a.shape[2] != 1 else ''}"


def pixel_errors(image, reference, metric: str = "rmse", mask=None, *,
                 hdr: bool | None = None) -> np.ndarray:
    """
    Per-pixel error map of ``metric`` (the module docstring's table).

    Parameters
    ----------
    image, reference
        (H, W) or (H, W, C) *linear* values of the same shape; colour metrics take
        RGB as *linear sRGB* (D65).
    metric
        One of :data:`METRICS`.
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
    if metric not in METRICS:
        raise ValueError(f"metric: expected one of {', '.join(METRICS)}, found {metric!r}")
    x, r = _as_image("image", image), _as_image("reference", reference)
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
        return out
    from compare import metrics as _metrics

    eps = _metrics.EPSILON
    if metric == "relmse":
        out[m] = np.max(d * d / (r[m] ** 2 + eps), axis=1)
        return out
    if metric == "smape":
        out[m] = np.max(2.0 * np.abs(d) / (np.abs(x[m]) + np.abs(r[m]) + eps), axis=1)
        return out
    xr, rr = _rgb("image", x, metric), _rgb("reference", r, metric)
    if hdr is None:
        hdr = bool(max(float(xr[m].max()), float(rr[m].max())) > 1.0)
    maps = _metrics.error_maps(xr, rr, m, clamped=not hdr)
    values = {"relative": np.abs(maps["relative"]), "flip": maps["flip"], "de2000": maps["de2000"]}[metric]
    out[m] = values[m]
    return out


# ---- The z-test --------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class ZTestResult:
    """
    The outcome of :func:`z_test`.

    Attributes
    ----------
    passed : bool
    reasons : tuple[str, ...]
        Why it failed (empty when it passed).
    alpha, alpha_pixel : float
        Whole-image significance and Šidák's per-pixel significance 1 - (1 - α)^(1/N).
    z_critical : float
        The largest |z_c| a pixel with all C channels random may reach before
        p < α_pixel (for the most common channel count among the tested pixels).
    z_bound, pass_rate_required, pass_rate : float
        The pass rate's bound, the required rate, and the share of tested pixels with
        max_c |z_c| < ``z_bound`` (1.0 when no pixel is tested).
    pixels_tested : int
        N: compared pixels with a positive total variance in some channel.
    zero_variance_pixels, zero_variance_unequal : int
        Compared pixels with zero variance in every channel, and those among them whose
        values differ (each a failure).
    channels : int
    p_value : float
        The image's p-value, 1 - (1 - min p)^N (Šidák); criterion 1 fails when < α.
    min_p, min_p_xy : float, list[int] | None
        The smallest pixel p-value and its (x, y) (x: column, y: row from the top).
    max_abs_z, mean_z : float
        The largest |z_c| and the mean z_c over the tested values (a systematic shift
        shows as a mean far from 0 relative to 1/sqrt(N·C)).
    pass_rate_false_positive_bound : float
        Under the null hypothesis, an upper bound on the chance that criterion 2 fails.
    variance_floor : float
    p_map, z_map : ndarray (H, W)
        Per-pixel p-value (NaN where not compared; 1 where deterministic and equal) and
        the signed z of the channel with the largest |z| (NaN where not compared).
    """

    passed: bool
    reasons: tuple
    alpha: float
    alpha_pixel: float
    z_critical: float
    z_bound: float
    pass_rate_required: float
    pass_rate: float
    pixels_tested: int
    zero_variance_pixels: int
    zero_variance_unequal: int
    channels: int
    p_value: float
    min_p: float
    min_p_xy: list | None
    max_abs_z: float
    mean_z: float
    pass_rate_false_positive_bound: float
    variance_floor: float
    p_map: np.ndarray = field(repr=False)
    z_map: np.ndarray = field(repr=False)

    def to_dict(self) -> dict:
        """Everything but the maps, as plain data (JSON-able; inf as a float)."""
        return {k: getattr(self, k) for k in self.__dataclass_fields__ if k not in ("p_map", "z_map")} | {
            "reasons": list(self.reasons)}

    def summary_lines(self) -> list[str]:
        """The z-test's lines of :meth:`DiffResult.summary`."""
        where = "" if self.min_p_xy is None else f" @ ({self.min_p_xy[0]}, {self.min_p_xy[1]})"
        return [
            f"z-test: {self.pixels_tested} pixels tested ({self.zero_variance_pixels} with zero variance, "
            f"{self.zero_variance_unequal} of them unequal), alpha = {self.alpha:g}, "
            f"Sidak per-pixel level {self.alpha_pixel:.3g} (|z| > {self.z_critical:.3g})",
            f"  image p-value = {self.p_value:.4g}, min pixel p-value = {self.min_p:.4g}{where}, "
            f"max |z| = {self.max_abs_z:.4g}, mean z = {self.mean_z:.3g}",
            f"  pass rate = {100 * self.pass_rate:.4g}% of pixels with |z| < {self.z_bound:g} "
            f"(required {100 * self.pass_rate_required:.4g}%)",
        ]


def _passing_limit(n: int, rate: float) -> int:
    """The largest count F of pixels at or over the bound with (n - F) >= rate·n."""
    k = max(0, min(n, math.floor(n - rate * n)))
    while k + 1 <= n and (n - (k + 1)) >= rate * n:
        k += 1
    while k >= 0 and (n - k) < rate * n:
        k -= 1
    return k


def z_test(image, reference, variance, test_variance=None, *, alpha: float = DEFAULT_ALPHA,
           z_bound: float = DEFAULT_Z_BOUND, pass_rate: float = DEFAULT_PASS_RATE,
           variance_floor: float = 0.0, mask=None) -> ZTestResult:
    """
    Is ``image`` within the noise of ``reference``? The z-test of the module docstring.

    Parameters
    ----------
    image, reference
        (H, W) or (H, W, C) linear values of the same shape.
    variance
        (H, W[, C]) variance of each reference value's estimate (the variance of the
        mean, as :attr:`reference.Reference.variance`), >= 0.
    test_variance
        Optional, the same for ``image`` (two independent renders); added.
    alpha
        Whole-image significance, in (0, 1).
    z_bound, pass_rate
        Criterion 2: the share of tested pixels with max_c |z_c| < ``z_bound`` must be
        at least ``pass_rate`` (in [0, 1]; 0 turns it off).
    variance_floor
        Each channel's total variance is raised to at least this (default 0).
    mask
        Optional (H, W) bool of the pixels to test (default: finite in both images).

    Returns
    -------
    ZTestResult

    Examples
    --------
    >>> rng = np.random.default_rng(1)
    >>> ref = np.full((32, 32, 3), 0.5)
    >>> var = np.full_like(ref, 1e-4)
    >>> noisy = ref + rng.normal(0.0, 1e-2, ref.shape)
    >>> z_test(noisy, ref, var).passed, z_test(noisy + 0.03, ref, var).passed
    (True, False)
    """
    from scipy import special

    if not 0.0 < alpha < 1.0:
        raise ValueError(f"alpha: expected a significance level in (0, 1), found {alpha}")
    if not 0.0 <= pass_rate <= 1.0:
        raise ValueError(f"pass_rate: expected a share in [0, 1], found {pass_rate}")
    if not z_bound > 0.0:
        raise ValueError(f"z_bound: expected a positive |z| bound, found {z_bound}")
    if not (variance_floor >= 0.0 and math.isfinite(variance_floor)):
        raise ValueError(f"variance_floor: expected a finite value >= 0, found {variance_floor}")
    x, r = _as_image("image", image), _as_image("reference", reference)
    if x.shape != r.shape:
        raise ValueError(f"image and reference differ in shape: image {x.shape}, reference {r.shape}")

    finite = np.all(np.isfinite(x), axis=2) & np.all(np.isfinite(r), axis=2)
    m = finite if mask is None else (np.asarray(mask, dtype=bool) & finite)

    def as_variance(name, v):
        v = _as_image(name, v)
        if v.shape != x.shape:
            raise ValueError(f"{name}: expected the images' shape {x.shape}, found {v.shape}")
        vs = v[m]
        bad = (~np.isfinite(vs) | (vs < 0)).any(axis=1)
        if bad.any():
            j = int(np.flatnonzero(bad)[0])
            row, col = np.argwhere(m)[j]
            raise VarianceError(name, f"expected finite values >= 0 at compared pixels, found "
                                      f"{int(bad.sum())} pixel(s) that are not, the first at (x, y) = "
                                      f"({col}, {row}): {vs[j].tolist()}")
        return vs

    vs = as_variance("variance", variance)
    if test_variance is not None:
        vs = vs + as_variance("test_variance", test_variance)

    # ---- Per-channel z and p ------------------------------------------------------------
    vs = np.maximum(vs, variance_floor)
    d = x[m] - r[m]                                            # (M, C)
    random = vs > 0.0                                          # channels with noise
    equal = np.abs(d) <= ZERO_VARIANCE_RTOL * np.maximum(np.abs(x[m]), np.abs(r[m]))
    with np.errstate(divide="ignore", invalid="ignore"):
        z = np.where(random, d / np.sqrt(np.where(random, vs, 1.0)),
                     np.where(equal, 0.0, np.copysign(np.inf, d)))
    abs_z = np.abs(z)
    k = np.argmax(abs_z, axis=1)
    z_pixel = abs_z[np.arange(len(z)), k]                      # (M,) largest |z_c|
    C_pixel = np.maximum(random.sum(axis=1), 1)                # Šidák over the random channels
    p1 = special.erfc(z_pixel / math.sqrt(2.0))
    with np.errstate(divide="ignore"):
        p_pixel = -np.expm1(C_pixel * np.log1p(-p1))           # 1 - (1 - p1)^C
    p_pixel = np.where(p1 >= 1.0, 1.0, p_pixel)

    tested = random.any(axis=1)
    zero_var = ~tested
    zero_unequal = zero_var & (z_pixel > 0.0)
    N = int(tested.sum())

    # ---- Criterion 1: Šidák over the N tested pixels -----------------------------------
    alpha_pixel = float(-math.expm1(math.log1p(-alpha) / N)) if N else alpha
    C_common = int(np.bincount(C_pixel[tested]).argmax()) if N else x.shape[2]
    alpha_channel = -math.expm1(math.log1p(-alpha_pixel) / C_common)
    z_critical = float(math.sqrt(2.0) * special.erfcinv(alpha_channel))
    counted = tested | zero_unequal
    min_p = float(p_pixel[counted].min()) if counted.any() else 1.0
    min_p_tested = float(p_pixel[tested].min()) if N else 1.0
    if counted.any():
        j = int(np.flatnonzero(counted)[np.argmin(p_pixel[counted])])
        row, col = np.argwhere(m)[j]
        min_p_xy = [int(col), int(row)]
    else:
        min_p_xy = None
    if zero_unequal.any():
        p_value = 0.0
    elif N:
        p_value = float(-math.expm1(N * math.log1p(-min_p_tested))) if min_p_tested < 1.0 else 1.0
    else:
        p_value = 1.0

    # ---- Criterion 2: the pixel pass rate ----------------------------------------------
    share = float(np.mean(z_pixel[tested] < z_bound)) if N else 1.0
    if N:
        q = min(1.0, C_common * float(special.erfc(z_bound / math.sqrt(2.0))))
        limit = _passing_limit(N, pass_rate)
        fp_bound = float(special.bdtrc(limit, N, q)) if limit < N else 0.0
    else:
        fp_bound = 0.0

    reasons = []
    if zero_unequal.any():
        reasons.append(f"{int(zero_unequal.sum())} pixel(s) differ where the variance is 0")
    if N and min_p_tested < alpha_pixel:
        over = int(np.sum(p_pixel[tested] < alpha_pixel))
        reasons.append(f"{over} pixel(s) with p < {alpha_pixel:.3g} (the Sidak level of alpha = {alpha:g} "
                       f"over {N} pixels); image p-value {p_value:.3g}")
    if N and share < pass_rate:
        reasons.append(f"pass rate {100 * share:.4g}% of pixels with |z| < {z_bound:g} is below "
                       f"the required {100 * pass_rate:.4g}%")

    p_map = np.full(m.shape, np.nan)
    p_map[m] = p_pixel
    z_map = np.full(m.shape, np.nan)
    z_map[m] = z[np.arange(len(z)), k]
    tested_values = z[random]
    return ZTestResult(
        passed=not reasons, reasons=tuple(reasons), alpha=float(alpha), alpha_pixel=alpha_pixel,
        z_critical=z_critical, z_bound=float(z_bound), pass_rate_required=float(pass_rate), pass_rate=share,
        pixels_tested=N, zero_variance_pixels=int(zero_var.sum()), zero_variance_unequal=int(zero_unequal.sum()),
        channels=int(x.shape[2]), p_value=p_value, min_p=min_p, min_p_xy=min_p_xy,
        max_abs_z=float(z_pixel.max()) if len(z_pixel) else 0.0,
        mean_z=float(tested_values.mean()) if tested_values.size else 0.0,
        pass_rate_false_positive_bound=fp_bound, variance_floor=float(variance_floor), p_map=p_map, z_map=z_map)


# ---- The comparison ----------------------------------------------------------------------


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
    thresholds : dict
        ``warn``, ``fail``, ``hardfail``: ``threshold`` (None: off), ``percent``
        allowed, ``pixels`` over it, ``share`` of compared pixels over it.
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
        out["metric_description"] = METRICS[self.metric][0]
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
                 f"metric {self.metric} ({METRICS[self.metric][0]})",
                 f"  Mean error = {self.mean_error:.6g}",
                 f"  RMS error = {self.rms_error:.6g}",
                 f"  Peak SNR = {self.psnr:.6g}"]
        if self.max_error_xy is not None:
            t, r = self.max_error_values
            lines.append(f"  Max error = {self.max_error:.6g} @ {xy(self.max_error_xy)}  "
                         f"values are {values(t)} vs {values(r)}")
        else:
            lines.append(f"  Max error = {self.max_error:.6g}")
        if self.metric not in ("rmse", "mae", "max") and self.metric_max_xy is not None:
            lines.append(f"  Mean {self.metric} = {self.metric_mean:.6g}, Max {self.metric} = "
                         f"{self.metric_max:.6g} @ {xy(self.metric_max_xy)}")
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
            lines.append(f"  {t['pixels']} pixels ({share:.4g}%) over {t['threshold']:g} ({kind}{allowed})")
        if self.ztest is not None:
            lines += ["  " + s for s in self.ztest.summary_lines()]
        lines += [f"  {'failed' if self.exit_code == EXIT_FAIL else 'warning'}: {r}" for r in self.reasons]
        lines.append(self.status)
        return "\n".join(lines)


def _xy(m: np.ndarray, j: int) -> list[int]:
    row, col = np.argwhere(m)[j]
    return [int(col), int(row)]


def diff_images(image, reference, *, metric: str = "rmse", fail: float | None = None,
                failpercent: float = 0.0, hardfail: float | None = None, warn: float | None = None,
                warnpercent: float = 0.0, variance=None, test_variance=None, alpha: float = DEFAULT_ALPHA,
                z_bound: float = DEFAULT_Z_BOUND, pass_rate: float = DEFAULT_PASS_RATE,
                variance_floor: float = 0.0, mask=None, hdr: bool | None = None,
                test_name: str = "test", reference_name: str = "reference") -> DiffResult:
    """
    Compare ``image`` with ``reference`` as ``idiff`` does, or statistically with a variance.

    Parameters
    ----------
    image, reference
        (H, W) or (H, W, C) linear values (see :func:`load_image`) of the same shape.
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
    if metric not in METRICS:
        raise ValueError(f"metric: expected one of {', '.join(METRICS)}, found {metric!r}")
    x, r = _as_image("image", image), _as_image("reference", reference)
    if x.shape != r.shape:
        raise SizeMismatch(f"images differ in size: {test_name} is {_shape_text(x)}, "
                           f"{reference_name} {_shape_text(r)}")
    for name, p in (("failpercent", failpercent), ("warnpercent", warnpercent)):
        if not 0.0 <= p <= 100.0:
            raise ValueError(f"{name}: expected a percentage in [0, 100], found {p}")
    for name, t in (("fail", fail), ("warn", warn), ("hardfail", hardfail)):
        if t is not None and (math.isnan(t) or t < 0):
            raise ValueError(f"{name}: expected a threshold >= 0, found {t}")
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
    finite_x = np.all(np.isfinite(x), axis=2)
    finite_r = np.all(np.isfinite(r), axis=2)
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
    else:
        mean_error = rms_error = max_error = 0.0
        psnr, max_xy, max_values = math.inf, None, None

    # ---- The metric's per-pixel error and the thresholds -------------------------------
    emap = pixel_errors(x, r, metric, m, hdr=hdr)
    e = emap[m]
    if N:
        j = int(np.argmax(e))
        metric_mean, metric_max, metric_xy = float(e.mean()), float(e[j]), _xy(m, j)
    else:
        metric_mean, metric_max, metric_xy = 0.0, 0.0, None

    def over(threshold, percent):
        n = int(np.sum(e > threshold)) if threshold is not None else 0
        return {"threshold": threshold, "percent": float(percent), "pixels": n, "share": n / N if N else 0.0}

    thresholds = {"warn": over(warn, warnpercent), "fail": over(fail, failpercent),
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
    if fail is not None and t["pixels"] > failpercent / 100.0 * N:
        failures.append(f"{t['pixels']} pixels ({100 * t['share']:.4g}%) over the fail threshold {fail:g}, "
                        f"{failpercent:g}% allowed")
    if hardfail is not None and thresholds["hardfail"]["pixels"]:
        failures.append(f"max {metric} error {metric_max:.6g} is over the hard limit {hardfail:g}")
    if z is not None and not z.passed:
        failures += [f"z-test: {s}" for s in z.reasons]
    t = thresholds["warn"]
    if not failures and warn is not None and t["pixels"] > warnpercent / 100.0 * N:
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
        thresholds=thresholds, ztest=z, error_map=emap)


def pvalue_display(p_map: np.ndarray) -> np.ndarray:
    """-log10 of a p-value map for display (p = 0 shown as 300), NaN kept."""
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(np.isnan(p_map), np.nan, np.minimum(-np.log10(np.maximum(p_map, 1e-300)), 300.0))


# ---- The command -------------------------------------------------------------------------

_OUTPUT_EXTENSIONS = (".png", ".exr", ".npy")


def add_parser(subparsers) -> argparse.ArgumentParser:
    """
    Register ``diff`` on an ``argparse`` sub-parser collection; ``args.func`` is :func:`run`.

    Returns
    -------
    The ``diff`` sub-parser.
    """
    d = subparsers.add_parser(
        "diff", help="compare an image with its reference (idiff's options and exit codes)",
        description="Compare TEST with REF as OpenImageIO's idiff does. Exit status: 0 pass, 1 warning, "
                    "2 failure, 3 size mismatch, 4 file error. With --variance (a physical reference's "
                    "variance), a per-pixel z-test with a Sidak-corrected significance decides.")
    d.add_argument("test", metavar="TEST", help="the image under test (.exr, .png 8/16-bit, .npy, ...)")
    d.add_argument("reference", metavar="REF", help="the reference image")
    d.add_argument("--metric", choices=tuple(METRICS), default="rmse",
                   help="per-pixel error the thresholds apply to (default rmse: largest channel |test - ref|)")
    d.add_argument("--fail", type=float, metavar="T",
                   help="failure threshold on a pixel's error (default 1e-6; off with --variance)")
    d.add_argument("--failpercent", type=float, default=0.0, metavar="P",
                   help="allow P%% of the pixels over --fail (default 0)")
    d.add_argument("--hardfail", type=float, metavar="T", help="fail if any pixel's error is over T")
    d.add_argument("--warn", type=float, metavar="T",
                   help="warning threshold (default 1e-6; off with --variance)")
    d.add_argument("--warnpercent", type=float, default=0.0, metavar="P",
                   help="allow P%% of the pixels over --warn (default 0)")
    d.add_argument("--variance", metavar="REF_VAR",
                   help="the reference's variance image (e.g. ref.variance.exr): run the z-test")
    d.add_argument("--test-variance", metavar="TEST_VAR",
                   help="the test image's own variance (two independent renders), added to REF_VAR")
    d.add_argument("--alpha", type=float, default=DEFAULT_ALPHA,
                   help=f"z-test: whole-image significance (default {DEFAULT_ALPHA:g}), Sidak-corrected per pixel")
    d.add_argument("--z-bound", type=float, default=DEFAULT_Z_BOUND, metavar="Z",
                   help=f"z-test: a pixel passes the pass rate when |z| < Z (default {DEFAULT_Z_BOUND:g})")
    d.add_argument("--pass-rate", type=float, default=DEFAULT_PASS_RATE, metavar="R",
                   help=f"z-test: required share of pixels with |z| < Z (default {DEFAULT_PASS_RATE:g})")
    d.add_argument("--variance-floor", type=float, default=0.0, metavar="V",
                   help="z-test: raise every variance to at least V (default 0)")
    d.add_argument("--pvalue-map", metavar="PATH",
                   help="where the z-test writes its p-value map on failure (.exr, .npy or .png; "
                        "default beside -o, else beside TEST: NAME.pvalue.exr)")
    d.add_argument("-o", "--output", metavar="DIFF",
                   help="write the per-pixel error map: .png (colour bar), .exr or .npy (values)")
    d.add_argument("--json", action="store_true", help="print the result as JSON instead of the summary")
    d.set_defaults(func=run)
    return d


def _check_output(option: str, path: str) -> None:
    ext = os.path.splitext(path)[1].lower()
    if ext not in _OUTPUT_EXTENSIONS:
        raise FileError(f"{option} {path}: expected a name ending in .png, .exr or .npy")
    folder = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(folder):
        raise FileError(f"{option} {path}: folder {folder} does not exist")
    if not os.access(folder, os.W_OK):
        raise FileError(f"{option} {path}: folder {folder} is not writable")


def _plain(v):
    """JSON-able data with non-finite floats as the strings "inf", "-inf", "nan"."""
    if isinstance(v, dict):
        return {k: _plain(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_plain(x) for x in v]
    if isinstance(v, (float, np.floating)):
        v = float(v)
        return v if math.isfinite(v) else ("nan" if math.isnan(v) else ("inf" if v > 0 else "-inf"))
    if isinstance(v, np.integer):
        return int(v)
    if isinstance(v, np.bool_):
        return bool(v)
    return v


def _emit(args, code: int, message: str, result: DiffResult | None = None) -> int:
    if args.json:
        payload = result.to_dict() if result is not None else {"result": STATUS[code], "exit_code": code}
        if message:
            payload["error"] = message
        print(json.dumps(_plain(payload), indent=1))
    elif result is not None:
        print(result.summary())
    if message:
        print(f"shadecmp diff: error: {message}", file=sys.stderr)
    return code


def run(args) -> int:
    """
    Run ``shadecmp diff`` on parsed arguments (:func:`add_parser`); return the exit status.

    Prints idiff's summary (or ``--json``), writes ``-o`` and, when the z-test fails,
    the p-value map. Never raises for bad input: file problems return 4, size
    mismatches 3, other mistakes 2 with one line on stderr.
    """
    try:
        # ---- Settings that concern no file ------------------------------------------
        for name in ("fail", "warn", "hardfail"):
            t = getattr(args, name)
            if t is not None and (math.isnan(t) or t < 0):
                raise _Usage(f"--{name}: expected a threshold >= 0, found {t:g}")
        for name in ("failpercent", "warnpercent"):
            if not 0.0 <= getattr(args, name) <= 100.0:
                raise _Usage(f"--{name}: expected a percentage in [0, 100], found {getattr(args, name):g}")
        if not 0.0 < args.alpha < 1.0:
            raise _Usage(f"--alpha: expected a significance level in (0, 1), found {args.alpha:g}")
        if not 0.0 <= args.pass_rate <= 1.0:
            raise _Usage(f"--pass-rate: expected a share in [0, 1], found {args.pass_rate:g}")
        if not args.z_bound > 0.0:
            raise _Usage(f"--z-bound: expected a positive bound, found {args.z_bound:g}")
        if not (args.variance_floor >= 0.0 and math.isfinite(args.variance_floor)):
            raise _Usage(f"--variance-floor: expected a finite value >= 0, found {args.variance_floor:g}")
        if args.test_variance and not args.variance:
            raise _Usage("--test-variance needs --variance (the reference's)")

        # ---- Files -------------------------------------------------------------------
        if args.output:
            _check_output("-o", args.output)
        if args.pvalue_map:
            _check_output("--pvalue-map", args.pvalue_map)
        test = load_image(args.test)
        ref = load_image(args.reference)
        if test.shape != ref.shape:
            raise SizeMismatch(f"images differ in size: {args.test} is {_shape_text(test)}, "
                               f"{args.reference} {_shape_text(ref)}")
        if args.metric in _COLOUR_METRICS and test.shape[2] not in (1, 3):
            raise FileError(f"{args.test}: metric {args.metric} needs RGB (3 channels) or grey (1), "
                            f"found {test.shape[2]} channels")
        variances = {}
        for option, path, like in (("--variance", args.variance, args.reference),
                                   ("--test-variance", args.test_variance, args.test)):
            if not path:
                continue
            v = load_image(path)
            if v.shape != test.shape:
                raise SizeMismatch(f"{option} {path} is {_shape_text(v)}, its image {like} {_shape_text(test)}")
            variances[option] = v
        try:
            result = diff_images(test, ref, metric=args.metric, fail=args.fail, failpercent=args.failpercent,
                                 hardfail=args.hardfail, warn=args.warn, warnpercent=args.warnpercent,
                                 variance=variances.get("--variance"),
                                 test_variance=variances.get("--test-variance"), alpha=args.alpha,
                                 z_bound=args.z_bound, pass_rate=args.pass_rate,
                                 variance_floor=args.variance_floor, test_name=args.test,
                                 reference_name=args.reference)
        except VarianceError as e:
            option, path = (("--test-variance", args.test_variance) if e.which == "test_variance"
                            else ("--variance", args.variance))
            raise FileError(f"{option} {path}: {e.detail}") from None
        except ValueError as e:
            raise _Usage(str(e)) from None

        # ---- Outputs -----------------------------------------------------------------
        notes = []
        if args.output:
            _write_map(args.output, result.error_map, label=METRICS[args.metric][1],
                       title=f"{args.metric}: {os.path.basename(args.test)} vs {os.path.basename(args.reference)}")
        z = result.ztest
        if z is not None and not z.passed:
            path = args.pvalue_map
            explicit = path is not None
            if path is None:
                base = args.output or args.test
                path = os.path.splitext(base)[0] + ".pvalue.exr"
            values = pvalue_display(z.p_map) if path.lower().endswith(".png") else z.p_map
            try:
                _write_map(path, values, title=f"z-test: -log10 p (Sidak level {z.alpha_pixel:.2g})",
                           label="-log10 p")
                notes.append(f"p-value map: {path}")
            except OSError as e:
                if explicit:
                    raise FileError(f"--pvalue-map {path}: cannot write: {e}") from None
                print(f"shadecmp diff: warning: cannot write the p-value map {path}: {e}", file=sys.stderr)
        code = _emit(args, result.exit_code, "", result)
        if not args.json:
            for n in notes:
                print(f"  {n}")
        return code
    except FileError as e:
        return _emit(args, EXIT_FILE, str(e))
    except SizeMismatch as e:
        return _emit(args, EXIT_SIZE, str(e))
    except _Usage as e:
        return _emit(args, EXIT_FAIL, str(e))
    except OSError as e:
        return _emit(args, EXIT_FILE, f"{getattr(e, 'filename', None) or ''}: {e.strerror or e}".lstrip(": "))


def build_parser() -> argparse.ArgumentParser:
    """A ``shadecmp`` parser holding only the ``diff`` command."""
    parser = argparse.ArgumentParser(prog="shadecmp", description="shadecmp diff on its own")
    add_parser(parser.add_subparsers(dest="command", required=True))
    return parser


def main(argv: list[str] | None = None) -> int:
    """``python -m compare.diff TEST REF [options]``: ``shadecmp diff`` on its own."""
    argv = list(sys.argv[1:] if argv is None else argv)
    args = build_parser().parse_args(["diff", *argv])
    try:
        return args.func(args)
    except KeyboardInterrupt:
        print("shadecmp diff: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
