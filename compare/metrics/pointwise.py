"""Pointwise errors of an image against its reference: RMSE, MAE, relMSE, SMAPE, PSNR, the
largest error and where it is, and whether the error stands above the reference's noise.

Each function takes a validated :class:`~compare.metrics.inputs.Pair`; with ``d = x − r``,
means run over the compared pixels and the channels, in the images' own linear units.
relMSE with ε follows the relative MSE of the Monte Carlo denoising literature (e.g.
Rousselle, Knaus & Zwicker 2011); ε = 1e-2 and the 3-sigma significance rule are docs/design.md
§5's. The per-pixel forms (``*_pixels``, (N,) over the compared pixels) are the
largest over the channels: what ``shadecmp diff`` thresholds.
"""

from __future__ import annotations

import math

import numpy as np

from .constants import SIGNIFICANCE_SIGMAS
from .inputs import Pair

__all__ = ["rmse", "mae", "relmse", "smape", "psnr", "max_error", "max_error_pixel", "significance",
           "abs_error_pixels", "relmse_pixels", "smape_pixels"]


# ---- Scalars ----------------------------------------------------------------------------------

def _mse(p: Pair) -> float:
    return p.memo("mse", lambda: float(np.mean(p.d ** 2)))


def rmse(p: Pair) -> float:
    """sqrt(mean(d²)), linear units."""
    return math.sqrt(_mse(p))


def mae(p: Pair) -> float:
    """mean(|d|), linear units."""
    return float(np.mean(np.abs(p.d)))


def relmse(p: Pair) -> float:
    """mean(d² / (r² + ε))."""
    return float(np.mean(p.d ** 2 / (p.rs ** 2 + p.eps)))


def smape(p: Pair) -> float:
    """mean(2|d| / (|x| + |r| + ε))."""
    return float(np.mean(2.0 * np.abs(p.d) / (np.abs(p.xs) + np.abs(p.rs) + p.eps)))


def psnr(p: Pair) -> float:
    """20 log10(peak / rmse) in dB (``inf`` for identical images)."""
    mse = _mse(p)
    return float("inf") if mse == 0.0 else 10.0 * math.log10(p.peak ** 2 / mse)


def max_error(p: Pair) -> float:
    """The largest |d| over channels and compared pixels, linear units."""
    return float(abs_error_pixels(p).max())


def max_error_pixel(p: Pair) -> list[int]:
    """``[row, col]`` of :func:`max_error` (the first in row-major order on ties)."""
    k = int(np.argmax(abs_error_pixels(p)))
    row, col = np.argwhere(p.m)[k]
    return [int(row), int(col)]


def significance(p: Pair) -> dict:
    """Whether the error stands above the reference's noise (given its variance):
    ``noise_rmse`` sqrt(mean(variance)); ``significant`` rmse > 3 noise_rmse;
    ``significant_share`` the share of compared pixels where some channel has |d_c| > 3 σ_c
    (σ_c = sqrt(variance_c) at that pixel). All three None without a variance."""
    if p.variance is None:
        return {"noise_rmse": None, "significant": None, "significant_share": None}
    vs = p.variance[p.m]
    noise = math.sqrt(float(np.mean(vs)))
    return {"noise_rmse": noise, "significant": bool(rmse(p) > SIGNIFICANCE_SIGMAS * noise),
            "significant_share": float(np.mean(np.any(np.abs(p.d) > SIGNIFICANCE_SIGMAS * np.sqrt(vs), axis=1)))}


# ---- Per pixel (the largest channel) ----------------------------------------------------------

def abs_error_pixels(p: Pair) -> np.ndarray:
    """(N,) the largest channel |d| of each compared pixel (RMSE's, MAE's and max's map)."""
    return p.memo("abs_error", lambda: np.max(np.abs(p.d), axis=1))


def relmse_pixels(p: Pair) -> np.ndarray:
    """(N,) the largest channel d² / (r² + ε)."""
    return np.max(p.d * p.d / (p.rs ** 2 + p.eps), axis=1)


def smape_pixels(p: Pair) -> np.ndarray:
    """(N,) the largest channel 2|d| / (|x| + |r| + ε)."""
    return np.max(2.0 * np.abs(p.d) / (np.abs(p.xs) + np.abs(p.rs) + p.eps), axis=1)
