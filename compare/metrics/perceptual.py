"""Perceptual differences: FLIP (NVIDIA's ``flip-evaluator``) and SSIM (scikit-image's).

-   FLIP (Andersson et al. 2020, 2021): ``flip_evaluator.evaluate``, reference first,
    uncompared pixels set to 0 in both; LDR-FLIP on linear values clipped to [0, 1] with
    ``inputsRGB=False`` when the pair is ``clamped``, HDR-FLIP (linear, negatives clipped
    to 0) otherwise; its default 67 pixels per degree.
-   SSIM (Wang et al. 2004): ``skimage.metrics.structural_similarity`` with
    ``channel_axis=2``, ``data_range=peak``, ``full=True`` and its default 7 x 7 uniform
    window (the largest odd size that fits on smaller images); uncompared pixels of both
    images are set to 0 first, then the map is averaged over the compared pixels and
    channels. scikit-image's SSIM loads SciPy's ndimage (about two seconds), so it is
    imported when an SSIM is first computed.

References
----------
-   Andersson, P., Nilsson, J., Akenine-Moller, T., Oskarsson, M., Astrom, K., &
    Fairchild, M. D. (2020). FLIP: A Difference Evaluator for Alternating Images.
    Proceedings of the ACM on Computer Graphics and Interactive Techniques, 3(2),
    15:1-15:23. doi:10.1145/3406183
-   Andersson, P., Nilsson, J., Shirley, P., & Akenine-Moller, T. (2021). Visualizing
    Errors in Rendered High Dynamic Range Images. Eurographics 2021 Short Papers.
    doi:10.2312/egs.20211015
-   Wang, Z., Bovik, A. C., Sheikh, H. R., & Simoncelli, E. P. (2004). Image quality
    assessment: From error visibility to structural similarity. IEEE Transactions on Image
    Processing, 13(4), 600-612. doi:10.1109/TIP.2003.819861
"""

from __future__ import annotations

import flip_evaluator
import numpy as np

from .inputs import Pair

__all__ = ["flip_map", "flip_parameters", "flip_mean", "flip_pixels", "ssim_window", "ssim"]


# ---- FLIP --------------------------------------------------------------------------------------

def _flip(p: Pair) -> tuple[np.ndarray, dict]:
    x = np.where(p.m[..., None], p.x, 0.0)
    r = np.where(p.m[..., None], p.r, 0.0)
    if p.clamped:
        mode, x, r = "LDR", np.clip(x, 0.0, 1.0), np.clip(r, 0.0, 1.0)
    else:
        mode, x, r = "HDR", np.maximum(x, 0.0), np.maximum(r, 0.0)
    values, _, parameters = flip_evaluator.evaluate(
        np.ascontiguousarray(r, dtype=np.float32),   # reference first, then test
        np.ascontiguousarray(x, dtype=np.float32),
        mode, inputsRGB=False, applyMagma=False, computeMeanError=False, parameters={})
    return np.asarray(values, dtype=np.float64).reshape(p.m.shape), dict(parameters)


def flip_map(p: Pair) -> np.ndarray:
    """FLIP's per-pixel error map (H, W) in [0, 1], computed once per pair.

    Uncompared pixels are set to 0 in both images. LDR: values clipped to [0, 1] and passed
    as *linear* (``inputsRGB=False``): with ``inputsRGB=True`` FLIP would apply the sRGB
    decoding to values that are already linear. HDR: negative values clipped to 0 (FLIP
    needs non-negative input); FLIP treats HDR input as linear sRGB and picks its own
    exposure range from the reference.
    """
    return p.memo("flip", lambda: _flip(p))[0]


def flip_parameters(p: Pair) -> dict:
    """The parameters FLIP used on this pair (``ppd``; in HDR ``tonemapper``,
    ``startExposure``, ``stopExposure``, ``numExposures``)."""
    return p.memo("flip", lambda: _flip(p))[1]


def flip_mean(p: Pair) -> float:
    """Mean of FLIP's map over the compared pixels."""
    return float(np.mean(flip_map(p)[p.m]))


def flip_pixels(p: Pair) -> np.ndarray:
    """(N,) FLIP's error at each compared pixel."""
    return flip_map(p)[p.m]


# ---- SSIM --------------------------------------------------------------------------------------

def ssim_window(p: Pair) -> int | None:
    """SSIM's window: the largest odd size ≤ 7 that fits the image; None below 3 pixels."""
    size = min(7, min(p.m.shape) - (1 - min(p.m.shape) % 2))
    return size if size >= 3 else None


def ssim(p: Pair) -> float | None:
    """The mean of scikit-image's SSIM map over the compared pixels and channels (None when
    the image is smaller than 3 pixels on a side)."""
    win_size = ssim_window(p)
    if win_size is None:
        return None
    from skimage.metrics import structural_similarity      # loads SciPy's ndimage: module docstring

    x0 = np.where(p.m[..., None], p.x, 0.0)
    r0 = np.where(p.m[..., None], p.r, 0.0)
    _, S = structural_similarity(x0, r0, win_size=win_size, channel_axis=2, data_range=p.peak, full=True)
    return float(np.mean(S[p.m]))
