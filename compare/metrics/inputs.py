"""An image and its reference, validated once: what every metric of the registry takes.

:class:`Pair` holds the two images, the pixels compared and the options (ε, the PSNR peak,
LDR or HDR), and keeps what several metrics share (the differences, the per-pixel
CIEDE2000, FLIP's map) so that each is computed once. Its two constructors are the one
place inputs are checked:

- :meth:`Pair.compared` — :func:`compare.metrics.metrics` and
  :func:`compare.metrics.error_maps`: (H, W, 3) linear RGB; NaN in the reference marks an
  undefined pixel, never compared; the image must be finite where compared; at least one
  pixel compared;
- :meth:`Pair.mapped` — :func:`compare.metrics.pixel_errors` (``shadecmp diff``): (H, W)
  or (H, W, C) values of any channel count; the mapped pixels must be finite in both; none
  mapped is allowed (an empty map).

Errors say what was expected, where, and what was found.
"""

from __future__ import annotations

import copy
import functools

import numpy as np

from .constants import EPSILON

__all__ = ["Pair", "as_image", "as_rgb", "finite_pixels"]


def finite_pixels(a: np.ndarray) -> np.ndarray:
    """(H, W) bool: the pixels of an (H, W, C) array whose every channel is finite.

    ``np.all(np.isfinite(a), axis=2)`` computes the same, about six times slower: a
    reduction over a short last axis; here one ``&`` per channel.
    """
    f = np.isfinite(a)
    out = f[..., 0].copy()
    for c in range(1, f.shape[-1]):
        out &= f[..., c]
    return out


def as_image(name: str, a) -> np.ndarray:
    """``a`` as float64 (H, W, C): a 2-D array gets C = 1. Raises ValueError naming ``name``."""
    a = np.asarray(a, dtype=np.float64)
    if a.ndim == 2:
        a = a[..., None]
    if a.ndim != 3 or a.shape[2] < 1:
        raise ValueError(f"{name}: expected an (H, W) or (H, W, C) image, found shape {a.shape}")
    return a


def as_rgb(name: str, a) -> np.ndarray:
    """``a`` as a float64 (H, W, 3) RGB array. Raises ValueError naming ``name``."""
    a = np.asarray(a, dtype=np.float64)
    if a.ndim != 3 or a.shape[2] != 3:
        raise ValueError(f"{name}: expected an (H, W, 3) RGB array, found shape {a.shape}")
    return a


class Pair:
    """An image ``x`` and its reference ``r`` over the pixels ``m``, validated (build one
    with :meth:`compared` or :meth:`mapped`).

    Attributes
    ----------
    x, r : (H, W, C) float64
        The image and the reference, linear values (RGB: linear sRGB, D65, white = 1).
    m : (H, W) bool
        The pixels compared; ``N`` of them.
    xs, rs, d : (N, C) float64
        ``x`` and ``r`` at the compared pixels (row-major), and ``d = xs - rs``.
    clamped : bool
        Display-range (LDR) images (True) or HDR (False): FLIP's mode, the default peak.
    eps : float
        ε of relMSE, SMAPE and the relative luminance error.
    variance : (H, W, 3) float64 or None
        The reference's per-pixel variance (finite and ≥ 0 where compared), if given.
    """

    def __init__(self, x: np.ndarray, r: np.ndarray, m: np.ndarray, *, clamped: bool = True, eps: float = EPSILON,
                 peak: float | None = None, variance: np.ndarray | None = None):
        self.x, self.r, self.m = x, r, m
        self.clamped, self.eps, self._peak, self.variance = bool(clamped), float(eps), peak, variance
        self.N = int(m.sum())
        self.xs, self.rs = x[m], r[m]
        self.d = self.xs - self.rs
        self._memo: dict = {}

    # ---- The two ways in ---------------------------------------------------------------------

    @classmethod
    def compared(cls, image, reference, mask=None, variance=None, *, clamped: bool = True, eps: float = EPSILON,
                 peak: float | None = None) -> Pair:
        """The pair :func:`compare.metrics.metrics` and :func:`compare.metrics.error_maps`
        measure: (H, W, 3) RGB of one shape; ``mask`` (H, W) bool, default every pixel
        finite in the reference, and pixels undefined (NaN) in the reference dropped from
        it; the image finite at every compared pixel; at least one compared pixel;
        ``variance`` (H, W, 3), finite and ≥ 0 at compared pixels."""
        x = as_rgb("image", image)
        r = as_rgb("reference", reference)
        if x.shape != r.shape:
            raise ValueError(f"image and reference differ in shape: image {x.shape}, reference {r.shape}")
        defined = finite_pixels(r)
        if mask is None:
            m = defined
        else:
            mask = np.asarray(mask)
            if mask.dtype != np.bool_:
                raise ValueError(f"mask: expected a bool array, found dtype {mask.dtype}")
            if mask.shape != x.shape[:2]:
                raise ValueError(f"mask: expected shape {x.shape[:2]} (the images' H, W), found {mask.shape}")
            m = mask & defined
        if not m.any():
            raise ValueError(f"no pixels to compare: of {m.size} pixels, {int(defined.sum())} are "
                             f"finite in the reference"
                             + ("" if mask is None else f" and {int(mask.sum())} are in the mask")
                             + ", and none is both")
        bad = m & ~finite_pixels(x)
        if bad.any():
            row, col = np.argwhere(bad)[0]
            raise ValueError(f"image: expected finite values at compared pixels, found "
                             f"{int(bad.sum())} non-finite pixel(s), the first at [{row}, {col}]: "
                             f"{x[row, col].tolist()}")
        v = None
        if variance is not None:
            v = np.asarray(variance, dtype=np.float64)
            if v.shape != x.shape:
                raise ValueError(f"variance: expected the images' shape {x.shape}, found {v.shape}")
            vs = v[m]
            if not np.all(np.isfinite(vs)) or np.any(vs < 0):
                raise ValueError(f"variance: expected finite values >= 0 at compared pixels, found "
                                 f"{int(np.sum(~np.isfinite(vs) | (vs < 0)))} that are not")
        return cls(x, r, m, clamped=clamped, eps=eps, peak=peak, variance=v)

    @classmethod
    def mapped(cls, image, reference, mask=None, *, hdr: bool | None = None, eps: float = EPSILON) -> Pair:
        """The pair :func:`compare.metrics.pixel_errors` maps: (H, W) or (H, W, C) of one
        shape; ``mask`` (H, W), default every pixel finite in both, and every mapped pixel
        finite in both; it may map none. ``hdr`` (FLIP's mode): None is LDR when every
        mapped value of both is ≤ 1."""
        x, r = as_image("image", image), as_image("reference", reference)
        if x.shape != r.shape:
            raise ValueError(f"image and reference differ in shape: image {x.shape}, reference {r.shape}")
        finite = finite_pixels(x) & finite_pixels(r)
        m = finite if mask is None else np.asarray(mask, dtype=bool)
        if m.shape != x.shape[:2]:
            raise ValueError(f"mask: expected shape {x.shape[:2]}, found {m.shape}")
        if np.any(m & ~finite):
            raise ValueError("mask: every mapped pixel must be finite in both images")
        if hdr is None:
            hdr = bool(m.any() and max(float(x[m].max()), float(r[m].max())) > 1.0)
        return cls(x, r, m, clamped=not hdr, eps=eps)

    def as_rgb(self, metric: str) -> Pair:
        """This pair as RGB for a colour metric: grey (one channel) repeated to three.
        Raises ValueError for other channel counts, naming ``metric``."""
        channels = self.x.shape[2]
        if channels == 3:
            return self
        if channels != 1:
            raise ValueError(f"image: metric {metric} needs RGB (3 channels) or grey (1), found {channels} channels")
        grey = functools.partial(np.repeat, repeats=3, axis=2)
        return Pair(grey(self.x), grey(self.r), self.m, clamped=self.clamped, eps=self.eps, peak=self._peak,
                    variance=self.variance)

    # ---- What the metrics share --------------------------------------------------------------

    @property
    def peak(self) -> float:
        """The PSNR peak and SSIM ``data_range``: as given, else 1.0 when ``clamped``, else
        the reference's largest compared value; positive and finite (ValueError otherwise)."""
        if "peak" not in self._memo:
            peak = float(self._peak if self._peak is not None else 1.0 if self.clamped else self.rs.max())
            if not (peak > 0.0 and np.isfinite(peak)):
                raise ValueError(f"peak: expected a positive finite PSNR peak / SSIM data_range, found {peak}"
                                 + ("" if self.clamped or self._peak is not None
                                    else " (the reference's largest compared value); pass peak="))
            self._memo["peak"] = peak
        return self._memo["peak"]

    PER_PIXEL = ("de2000", "abs_error")
    """The keys of :meth:`memo` whose values are per compared pixel, (N,) in row-major
    order: what :meth:`within` keeps."""

    def within(self, region) -> Pair:
        """This pair over ``region`` ((H, W) bool) of its compared pixels: the pair
        :meth:`compared` would build with ``mask & region``, which takes the per-pixel
        values computed so far (:data:`PER_PIXEL`) instead of computing them again, and
        validates nothing again. It may hold no pixel (``N == 0``). Raises ValueError for a
        region of another shape or dtype."""
        region = np.asarray(region)
        if region.dtype != np.bool_ or region.shape != self.m.shape:
            raise ValueError(f"region: expected a bool array of shape {self.m.shape}, found "
                             f"{region.dtype} {region.shape}")
        held = region[self.m]                        # (N,): which compared pixels the region holds
        sub = copy.copy(self)                        # the images, variance and options
        sub.m, sub.N = self.m & region, int(held.sum())
        sub.xs, sub.rs, sub.d = self.xs[held], self.rs[held], self.d[held]
        sub._memo = {k: v[held] for k, v in self._memo.items() if k in self.PER_PIXEL}
        return sub

    def memo(self, key: str, compute):
        """``compute()`` once per pair (what several metrics share: ``key`` names it)."""
        if key not in self._memo:
            self._memo[key] = compute()
        return self._memo[key]

    def known(self, key: str):
        """What :meth:`memo` holds for ``key``, or None when nothing computed it."""
        return self._memo.get(key)

    def full(self, values: np.ndarray) -> np.ndarray:
        """(H, W) float64 map of per-compared-pixel ``values`` (N,), NaN elsewhere."""
        out = np.full(self.m.shape, np.nan)
        out[self.m] = values
        return out
