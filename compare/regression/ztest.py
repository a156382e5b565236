"""The z-test of ``shadecmp diff``: is an image within the noise of its reference?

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
-   Mitsuba 3, ``mitsuba.python.testing.RenderingRegressionTest`` (``run``: z-test,
    Šidák correction, pixel success rate, the p-value image written on failure).
-   Šidák, Z. (1967). Rectangular confidence regions for the means of multivariate
    normal distributions. Journal of the American Statistical Association, 62(318),
    626-633. doi:10.1080/01621459.1967.10482935
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..metrics import as_image, finite_pixels

__all__ = ["DEFAULT_ALPHA", "DEFAULT_PASS_RATE", "DEFAULT_Z_BOUND", "ZERO_VARIANCE_RTOL", "VarianceError",
           "ZTestResult", "pvalue_display", "z_test"]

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


class VarianceError(ValueError):
    """A variance holds a negative or non-finite value where pixels are compared.

    ``which`` is ``"variance"`` (the reference's) or ``"test_variance"``."""

    def __init__(self, which: str, message: str):
        super().__init__(f"{which}: {message}")
        self.which = which
        self.detail = message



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
    x, r = as_image("image", image), as_image("reference", reference)
    if x.shape != r.shape:
        raise ValueError(f"image and reference differ in shape: image {x.shape}, reference {r.shape}")

    finite = finite_pixels(x) & finite_pixels(r)
    m = finite if mask is None else (np.asarray(mask, dtype=bool) & finite)

    def as_variance(name, v):
        v = as_image(name, v)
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



def pvalue_display(p_map: np.ndarray) -> np.ndarray:
    """-log10 of a p-value map for display (p = 0 shown as 300), NaN kept."""
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(np.isnan(p_map), np.nan, np.minimum(-np.log10(np.maximum(p_map, 1e-300)), 300.0))
