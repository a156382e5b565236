"""Image files: ``.exr`` (linear float), ``.png`` (sRGB-encoded, 8-bit; read also 16-bit)
and ``.npy`` (numpy, values as they are) — the one home of image reading, writing and the
sRGB encoding.

Every image is *linear* RGB with the sRGB primaries and D65 white (IEC 61966-2-1), row 0
at the top. OpenEXR files are read and written by the OpenEXR library (PyPI ``OpenEXR``),
8-bit PNG files are written by Pillow, PNG files of any bit depth are read by pypng, and
colour-science's IEC 61966-2-1 transfer function encodes and decodes sRGB (:func:`srgb8`;
the viewer's JavaScript applies the same formula). Nothing here imports Dr.Jit or
Mitsuba. Writes are whole or nothing (:func:`localmodel._files.atomic_write`); problems
with files raise :class:`~localmodel.errors.FileError`.
"""

from __future__ import annotations

import io
import json
import os

import numpy as np

from ._files import atomic_write, os_error
from .errors import FileError

__all__ = ["IMAGE_EXTENSIONS", "png_bytes", "read_exr_layers", "read_image", "srgb8", "texture_mean", "write_exr_layers",
           "write_image"]

IMAGE_EXTENSIONS = (".exr", ".png", ".npy")

PNG_COMPRESS_LEVEL = 6
"""zlib level of the PNG files written (6: zlib's default, the usual size/time balance)."""


def srgb8(linear: np.ndarray) -> np.ndarray:
    """Linear RGB (H, W, 3) → sRGB-encoded uint8 (H, W, 3): values clipped to [0, 1],
    IEC 61966-2-1's transfer function (colour-science's ``cctf_encoding``, in float64),
    rounded half up; NaN (an undefined pixel) shows as black.

    >>> srgb8(np.array([[[0.0, 0.0031308, 0.5]], [[1.0, np.nan, 2.0]]])).tolist()
    [[[0, 10, 188]], [[255, 0, 255]]]
    """
    import colour

    c = np.clip(np.nan_to_num(np.asarray(linear, np.float64), nan=0.0), 0.0, 1.0)
    return np.floor(colour.cctf_encoding(c, function="sRGB") * 255.0 + 0.5).astype(np.uint8)


def _srgb_decode(encoded: np.ndarray) -> np.ndarray:
    """sRGB-encoded values in [0, 1] → linear (IEC 61966-2-1, colour-science's
    ``cctf_decoding``, float64)."""
    import colour

    return np.asarray(colour.cctf_decoding(encoded, function="sRGB"), dtype=np.float64)


def _as_image(path: str, image) -> np.ndarray:
    a = np.asarray(image)
    if a.ndim == 2:
        a = a[..., None]
    if a.ndim != 3 or min(a.shape) < 1:
        raise FileError(path, "write", f"expected an (H, W) or (H, W, C) image, got shape {a.shape}")
    return a


def _rgb(path: str, image) -> np.ndarray:
    """(H, W, 3) float32 from (H, W), (H, W, 1) grey or (H, W, 3) RGB."""
    a = _as_image(path, image).astype(np.float32)
    if a.shape[2] == 1:
        a = np.repeat(a, 3, axis=2)
    if a.shape[2] != 3:
        ext = os.path.splitext(path)[1].lower() or "the image"
        raise FileError(path, "write", f"{ext} holds RGB (3 channels) or grey (1), got {a.shape[2]}")
    return a


def _png_encode(a: np.ndarray, stream) -> None:
    from PIL import Image

    Image.fromarray(srgb8(a), mode="RGB").save(stream, format="PNG", compress_level=PNG_COMPRESS_LEVEL)


def write_image(path: str | os.PathLike, image) -> str:
    """Write an image by its extension, whole or not at all; return ``path``.

    ``.exr``: linear float32 RGB (channels R, G, B; ZIP compression). ``.png``:
    sRGB-encoded 8-bit (:func:`srgb8`). Both take (H, W, 3), or one channel written as
    grey. ``.npy``: float32, of the shape given. Raises :class:`FileError` for another
    extension, a shape the format cannot hold, or an OS fault (the path, the operation,
    the reason).
    """
    path = os.fspath(path)
    ext = os.path.splitext(path)[1].lower()
    if ext not in IMAGE_EXTENSIONS:
        raise FileError(path, "write", f"expected a name ending in {', '.join(IMAGE_EXTENSIONS)}")
    if ext == ".npy":
        values = np.ascontiguousarray(np.asarray(image, dtype=np.float32))
        return atomic_write(path, lambda tmp: np.save(tmp, values))
    a = _rgb(path, image)
    if ext == ".exr":
        return _write_exr(path, {"R": a[..., 0], "G": a[..., 1], "B": a[..., 2]}, {})

    def write(tmp: str) -> None:
        with open(tmp, "wb") as fh:
            _png_encode(a, fh)

    return atomic_write(path, write)


def png_bytes(image) -> bytes:
    """The PNG file of a linear RGB image (H, W, 3) or grey (H, W), as bytes:
    sRGB-encoded 8-bit (:func:`srgb8`, exposure 0), what :func:`write_image` writes to a
    ``.png`` (for notebooks' ``_repr_png_`` and data: URLs)."""
    stream = io.BytesIO()
    _png_encode(_rgb("<png>", image), stream)
    return stream.getvalue()


def _read_npy(path: str) -> np.ndarray:
    try:
        a = np.load(path, allow_pickle=False)
    except OSError as e:
        raise os_error(e, "read", path) from None
    except (ValueError, EOFError) as e:
        raise FileError(path, "read", f"not a numpy .npy array ({e})") from None
    if not (np.issubdtype(a.dtype, np.integer) or np.issubdtype(a.dtype, np.floating) or a.dtype == np.bool_):
        raise FileError(path, "read", f"expected a real-valued array, found dtype {a.dtype}")
    if a.ndim == 2:
        a = a[..., None]
    if a.ndim != 3 or min(a.shape) < 1:
        raise FileError(path, "read", f"expected an (H, W) or (H, W, C) image array, found shape {a.shape}")
    return a.astype(np.float64)


def _read_png(path: str) -> np.ndarray:
    """A PNG of any bit depth and colour type (pypng): sRGB-decoded to linear, grey
    replicated to RGB, alpha dropped."""
    import png

    try:
        width, height, rows, info = png.Reader(filename=path).asDirect()
        codes = np.vstack([np.asarray(row, dtype=np.float64) for row in rows])
    except OSError as e:
        raise os_error(e, "read", path) from None
    except (png.Error, ValueError) as e:
        raise FileError(path, "read", f"not a PNG image ({str(e).strip() or type(e).__name__})") from None
    planes = info["planes"]
    codes = codes.reshape(height, width, planes)
    colour_planes = 3 if planes >= 3 else 1
    codes = codes[..., :colour_planes]
    if colour_planes == 1:
        codes = np.repeat(codes, 3, axis=2)
    return _srgb_decode(codes / float(2 ** info["bitdepth"] - 1))


def texture_mean(data: bytes, srgb: bool, name: str = "<texture>") -> np.ndarray:
    """The mean of a texture image's texels, (4,) float64 RGBA in [0, 1]: PNG, JPEG or any
    format Pillow decodes (8 or 16 bits; grey replicated, no alpha: 1).

    ``srgb``: the colour channels are sRGB-encoded (a base colour or emissive texture),
    decoded to linear before the mean; else they are data, averaged as they are (a
    metallic-roughness texture). Alpha is always linear. Raises :class:`FileError` when
    the bytes are not an image.
    """
    from PIL import Image, UnidentifiedImageError

    try:
        with Image.open(io.BytesIO(data)) as im:
            im.load()
            bits = 16 if im.mode in ("I;16", "I;16B", "I") else 8
            rgba = np.asarray(im.convert("RGBA") if bits == 8 else im, dtype=np.float64)
    except (UnidentifiedImageError, OSError, ValueError, SyntaxError) as e:
        raise FileError(name, "read", f"not an image Pillow can decode ({str(e).strip() or type(e).__name__})") from None
    if rgba.ndim == 2:                                   # 16-bit grey
        rgba = np.stack([rgba, rgba, rgba, np.full_like(rgba, 65535.0)], axis=-1)
    rgba = rgba / (65535.0 if bits == 16 else 255.0)
    rgb = _srgb_decode(rgba[..., :3]) if srgb else rgba[..., :3]
    return np.concatenate([rgb.reshape(-1, 3).mean(axis=0), [rgba[..., 3].mean()]])


def read_image(path: str | os.PathLike) -> np.ndarray:
    """Read an image file as linear float64 (H, W, C), row 0 at the top; NaN and Inf kept.

    ``.npy``: a real-valued (H, W) or (H, W, C) array as it is (C = 1 for 2-D). ``.exr``:
    its R, G, B channels (or Y, replicated), linear. ``.png``: 8- or 16-bit, sRGB-decoded
    to linear (grey replicated, alpha dropped). EXR and PNG come back with C = 3. Raises
    :class:`FileError` when the file is missing, unreadable or not an image.
    """
    path = os.fspath(path)
    if not os.path.exists(path):
        raise FileError(path, "read", "no such file")
    if os.path.isdir(path):
        raise FileError(path, "read", "it is a folder, not an image file")
    with open(path, "rb") as fh:
        magic = fh.read(8)
    if path.lower().endswith(".npy"):
        return _read_npy(path)
    if magic.startswith(b"\x89PNG\r\n\x1a\n"):
        return _read_png(path)
    if magic.startswith(b"\x76\x2f\x31\x01"):
        return _exr_channels(path)
    raise FileError(path, "read", "not an image (expected an OpenEXR or PNG file, or a .npy array)")


def _exr_channels(path: str) -> np.ndarray:
    """(H, W, 3) float64 of an OpenEXR file's R, G, B channels (or its Y channel as grey):
    the unnamed layer first, else the only layer that has them."""
    layers, _ = read_exr_layers(path)
    if all(c in layers and layers[c].ndim == 2 for c in "RGB"):
        return np.stack([layers[c] for c in "RGB"], axis=-1).astype(np.float64)
    rgb = [n for n in sorted(layers) if layers[n].ndim == 3]
    if len(rgb) == 1:
        return layers[rgb[0]].astype(np.float64)
    grey = [n for n in sorted(layers) if layers[n].ndim == 2 and n.rpartition(".")[2] == "Y"]
    if len(grey) == 1 or "Y" in layers:
        return np.repeat(layers["Y" if "Y" in layers else grey[0]][..., None], 3, axis=2).astype(np.float64)
    raise FileError(path, "read", f"no R, G, B or Y channels (found {', '.join(sorted(layers)) or 'none'})")


# ---- Multi-layer OpenEXR ----------------------------------------------------------------------
# Read and written by the OpenEXR library's Python binding; the tests read them back with
# Mitsuba's Bitmap, an independent implementation of the format.


def write_exr_layers(path: str | os.PathLike, layers: dict, metadata: dict | None = None) -> str:
    """Write one multi-layer OpenEXR file (ZIP compression), whole or not at all; return
    ``path``.

    ``layers``: layer name → (H, W, 3) linear RGB, written as channels ``<name>.R``,
    ``<name>.G``, ``<name>.B``, or (H, W) values, written as ``<name>.Y`` (the layer
    convention tev, Blender and OpenImageIO read: the text before the last dot is the
    layer). A float16 array is written as half float, anything else as float32. All layers
    share one H × W; row 0 is the top (increasing-y line order), NaN and
    Inf are kept. ``metadata``: optional string attributes of the header (JSON-able values
    are written as JSON text). Written by the OpenEXR library (PyPI ``OpenEXR``). Raises
    :class:`FileError` for a bad shape or name.
    """
    path = os.fspath(path)
    channels, shape = {}, None
    for name, values in layers.items():
        a = np.asarray(values)
        a = a if a.dtype == np.float16 else a.astype(np.float32, copy=False)
        if a.ndim == 3 and a.shape[2] == 1:
            a = a[..., 0]
        if not (a.ndim == 2 or (a.ndim == 3 and a.shape[2] == 3)) or min(a.shape) < 1:
            raise FileError(path, "write", f"layer {name!r}: expected (H, W, 3) or (H, W), got shape {a.shape}")
        if shape is not None and a.shape[:2] != shape:
            raise FileError(path, "write", f"layer {name!r}: every layer must be {shape}, got {a.shape[:2]}")
        if not name or "\0" in name or name.endswith("."):
            raise FileError(path, "write", f"bad layer name {name!r}")
        shape = a.shape[:2]
        for c, ch in enumerate("RGB" if a.ndim == 3 else "Y"):
            channels[f"{name}.{ch}"] = np.ascontiguousarray(a[..., c] if a.ndim == 3 else a)
    if not channels:
        raise FileError(path, "write", "no layer to write")
    return _write_exr(path, channels, metadata or {})


def _write_exr(path: str, channels: dict, metadata: dict) -> str:
    """One OpenEXR file of ``channels`` (name → (H, W) float16/float32), ZIP compression,
    scan lines top first, ``metadata`` as string attributes (JSON for other values)."""
    import OpenEXR

    channels = {k: np.ascontiguousarray(v) for k, v in channels.items()}
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage,
              "lineOrder": OpenEXR.INCREASING_Y}
    for key, value in metadata.items():
        header[key] = value if isinstance(value, str) else json.dumps(value, separators=(",", ":"))

    def write(tmp: str) -> None:
        with OpenEXR.File(header, channels) as f:
            f.write(tmp)

    return atomic_write(path, write)


def read_exr_layers(path: str | os.PathLike) -> tuple[dict, dict]:
    """Read a multi-layer OpenEXR file (the OpenEXR library, PyPI ``OpenEXR``):
    ``(layers, metadata)``, layers as :func:`write_exr_layers` takes them ((H, W, 3) for
    ``.R/.G/.B``, (H, W) for one channel, other channel sets one array per channel; float32
    whatever the file's channel type, half channels exactly), metadata the header's string
    attributes. Raises :class:`FileError` when the file is missing or not an EXR."""
    import OpenEXR

    path = os.fspath(path)
    if not os.path.isfile(path):
        raise FileError(path, "read", "no such file")
    try:
        with OpenEXR.File(path, separate_channels=True) as f:
            channels = {name: np.asarray(ch.pixels) for name, ch in f.channels().items()}
            header = dict(f.header())
    except OSError as e:
        raise os_error(e, "read", path) from None
    except (RuntimeError, ValueError, TypeError) as e:
        first = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
        raise FileError(path, "read", f"not an OpenEXR file ({first})") from None
    groups: dict = {}
    for n, v in channels.items():
        layer, _, ch = n.rpartition(".")
        groups.setdefault(layer if layer else n, {})[ch if layer else ""] = v
    layers = {}
    for layer, chans in groups.items():
        if set(chans) == {"R", "G", "B"}:
            layers[layer] = np.stack([chans["R"], chans["G"], chans["B"]], -1).astype(np.float32)
        elif len(chans) == 1:
            layers[layer] = next(iter(chans.values())).astype(np.float32)
        else:
            for ch, v in chans.items():
                layers[f"{layer}.{ch}"] = v.astype(np.float32)
    return layers, {k: v for k, v in header.items() if isinstance(v, str)}
