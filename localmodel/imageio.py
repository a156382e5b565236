"""Writing and reading images: PNG (sRGB-encoded, 8-bit) and OpenEXR (linear float).

Mitsuba's ``Bitmap`` does the encoding: ``convert(..., srgb_gamma=True)`` applies the
IEC 61966-2-1 sRGB transfer function to linear values clamped to [0, 1].
"""

from __future__ import annotations

import os
import tempfile

import numpy as np

from ._platform import mi

__all__ = ["write_image", "read_image", "to_srgb8"]


def to_srgb8(linear: np.ndarray) -> np.ndarray:
    """Linear RGB (H, W, 3) → sRGB-encoded uint8 (H, W, 3), values clipped to [0, 1] first
    (NaN, an undefined reference pixel, shows as black)."""
    bmp = mi.Bitmap(np.ascontiguousarray(np.clip(np.nan_to_num(linear), 0.0, 1.0), dtype=np.float32),
                    mi.Bitmap.PixelFormat.RGB)
    return np.array(bmp.convert(mi.Bitmap.PixelFormat.RGB, mi.Struct.Type.UInt8, srgb_gamma=True))


def write_image(path: str, linear: np.ndarray) -> None:
    """Write linear RGB (H, W, 3) to ``path``: ``.exr`` keeps linear float32, ``.png`` is
    sRGB-encoded 8-bit. The file appears whole or not at all (written beside, then renamed).
    """
    ext = os.path.splitext(path)[1].lower()
    if ext not in (".png", ".exr"):
        raise ValueError(f"output must end in .png or .exr (got {path!r})")
    folder = os.path.dirname(os.path.abspath(path))
    fd, tmp = tempfile.mkstemp(suffix=ext, dir=folder)
    os.close(fd)
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o666 & ~umask)   # mkstemp's 0600 would outlive the rename
    try:
        if ext == ".exr":
            bmp = mi.Bitmap(np.ascontiguousarray(linear, dtype=np.float32), mi.Bitmap.PixelFormat.RGB)
        else:
            bmp = mi.Bitmap(to_srgb8(linear), mi.Bitmap.PixelFormat.RGB)
        bmp.write(tmp)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def read_image(path: str) -> np.ndarray:
    """Read an EXR (linear) or PNG (sRGB-decoded to linear) into float32 (H, W, 3)."""
    bmp = mi.Bitmap(path)
    linear = bmp.convert(mi.Bitmap.PixelFormat.RGB, mi.Struct.Type.Float32, srgb_gamma=False)
    return np.array(linear)
