"""A glTF 2.0 file's container and binary data, for :mod:`localmodel.scene.gltf`: the file
read by pygltflib (PyPI ``pygltflib``; ``.gltf`` with embedded or external buffers, ``.glb``),
its items and buffers fetched with the JSON path of what asked for them, and **accessors**
(:func:`accessor`): their bytes as numpy arrays (component types, strides, ``normalized``,
sparse substitution; glTF 2.0 specification §3.6), each read checked against its buffer
view. Every error names the file and the JSON path (:class:`~localmodel.errors.SceneError`).
"""

from __future__ import annotations

import base64
import json
import os
from typing import Any

import numpy as np

from ..errors import SceneError

__all__ = ["accessor"]

_COMPONENTS = {5120: np.int8, 5121: np.uint8, 5122: np.int16, 5123: np.uint16, 5125: np.uint32, 5126: np.float32}
_SIZES = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT2": 4, "MAT3": 9, "MAT4": 16}

class _File:
    """The glTF being read: its JSON as pygltflib gives it, its buffers, and its errors."""

    def __init__(self, path: str):
        import pygltflib

        self.path, self.folder = path, os.path.dirname(path)
        try:
            self.gltf = pygltflib.GLTF2().load(path)
        except json.JSONDecodeError as e:
            raise SceneError(path, f"line {e.lineno}", f"malformed glTF JSON: {e.msg} (column {e.colno})") from None
        except Exception as e:  # noqa: BLE001 - pygltflib's failure on a malformed file
            raise SceneError(path, _first_bad_path(path) or "", f"malformed glTF: {type(e).__name__}: {e}") from None
        if self.gltf is None:
            raise SceneError(path, "", "not a glTF 2.0 file (pygltflib read nothing)")
        self._buffers: dict[int, bytes] = {}

    def fail(self, where: str, rule: str):
        raise SceneError(self.path, where, rule)

    def item(self, kind: str, index: Any, where: str):
        items = getattr(self.gltf, kind) or []
        if isinstance(index, bool) or not isinstance(index, int) or not 0 <= index < len(items):
            self.fail(where, f"must be an index into {kind} (0 to {len(items) - 1}; got {index!r})")
        return items[index]

    def buffer(self, index: int, where: str) -> bytes:
        if index in self._buffers:
            return self._buffers[index]
        b = self.item("buffers", index, where)
        uri = b.uri
        if uri is None:
            data = self.gltf.binary_blob()
            if data is None:
                self.fail(f"buffers[{index}]", "has no uri and the file has no GLB binary chunk")
        else:
            data = self.uri_bytes(uri, f"buffers[{index}].uri")
        if b.byteLength is not None and len(data) < b.byteLength:
            self.fail(f"buffers[{index}].byteLength", f"is {b.byteLength} but the buffer holds {len(data)} bytes")
        self._buffers[index] = data
        return data

    def uri_bytes(self, uri: str, where: str) -> bytes:
        if not isinstance(uri, str):
            self.fail(where, f"must be a string (got {uri!r})")
        if uri.startswith("data:"):
            head, _, payload = uri.partition(",")
            try:
                return base64.b64decode(payload, validate=True) if head.endswith(";base64") else payload.encode()
            except ValueError as e:
                self.fail(where, f"malformed base64 data URI ({e})")
        from urllib.parse import unquote

        p = os.path.join(self.folder, unquote(uri))
        try:
            with open(p, "rb") as fh:
                return fh.read()
        except OSError as e:
            self.fail(where, f"cannot read {p} ({e.strerror})")


def _first_bad_path(path: str) -> str | None:
    """Where a .gltf's JSON breaks the shape pygltflib expects (top-level arrays of
    objects), to name it when pygltflib fails without saying where."""
    try:
        with open(path, encoding="utf-8") as fh:
            doc = json.load(fh)
    except (OSError, ValueError):
        return None
    if not isinstance(doc, dict):
        return ""
    for key in ("accessors", "bufferViews", "buffers", "cameras", "images", "materials", "meshes", "nodes",
                "samplers", "scenes", "textures"):
        v = doc.get(key)
        if v is not None and not isinstance(v, list):
            return key
        for i, x in enumerate(v or []):
            if not isinstance(x, dict):
                return f"{key}[{i}]"
    return None


# ---- Accessors ------------------------------------------------------------------------------

def accessor(f: _File, index: int, where: str) -> np.ndarray:
    """Accessor ``index`` as a (count, size) array of its component type (float64 where
    ``normalized``: integers mapped to [0, 1] or [−1, 1] as the specification says),
    sparse values substituted. Every read is checked against its buffer view."""
    a = f.item("accessors", index, where)
    at = f"accessors[{index}]"
    if a.componentType not in _COMPONENTS:
        f.fail(f"{at}.componentType", f"must be one of {sorted(_COMPONENTS)} (got {a.componentType!r})")
    if a.type not in _SIZES:
        f.fail(f"{at}.type", f"must be one of {', '.join(_SIZES)} (got {a.type!r})")
    dtype, size = np.dtype(_COMPONENTS[a.componentType]).newbyteorder("<"), _SIZES[a.type]
    count = a.count
    if isinstance(count, bool) or not isinstance(count, int) or count < 1:
        f.fail(f"{at}.count", f"must be an integer >= 1 (got {count!r})")
    if a.bufferView is None:
        out = np.zeros((count, size), dtype=dtype)
    else:
        out = _view(f, a.bufferView, a.byteOffset or 0, dtype, size, count, at)
    if a.sparse is not None:
        s, sat = a.sparse, f"{at}.sparse"
        out = out.copy()
        if s.indices.componentType not in (5121, 5123, 5125):
            f.fail(f"{sat}.indices.componentType", f"must be 5121, 5123 or 5125 (unsigned) (got {s.indices.componentType!r})")
        idx_dtype = np.dtype(_COMPONENTS[s.indices.componentType]).newbyteorder("<")
        idx = _view(f, s.indices.bufferView, s.indices.byteOffset or 0, idx_dtype, 1, s.count, f"{sat}.indices")[:, 0]
        vals = _view(f, s.values.bufferView, s.values.byteOffset or 0, dtype, size, s.count, f"{sat}.values")
        if len(idx) and int(idx.max()) >= count:
            f.fail(f"{sat}.indices", f"must be below the accessor's count {count} (got {int(idx.max())})")
        out[idx.astype(np.int64)] = vals
    if a.normalized and np.issubdtype(dtype, np.integer):
        info = np.iinfo(dtype)
        out = np.maximum(out.astype(np.float64) / info.max, -1.0)
    return out


def _view(f: _File, view: int, offset: int, dtype: np.dtype, size: int, count: int, at: str) -> np.ndarray:
    bv = f.item("bufferViews", view, f"{at}.bufferView")
    data = f.buffer(bv.buffer, f"bufferViews[{view}].buffer")
    start = (bv.byteOffset or 0) + offset
    elem = dtype.itemsize * size
    stride = bv.byteStride or elem
    if stride < elem:
        f.fail(f"bufferViews[{view}].byteStride", f"is {stride}, less than an element's {elem} bytes")
    need = offset + stride * (count - 1) + elem
    if need > bv.byteLength or start + stride * (count - 1) + elem > len(data):
        f.fail(at, f"reads {need} bytes of bufferView {view}, which has {bv.byteLength} (buffer {len(data)})")
    raw = np.frombuffer(data, dtype=np.uint8, count=stride * (count - 1) + elem, offset=start)
    if stride == elem:
        return raw.view(dtype).reshape(count, size)
    rows = np.lib.stride_tricks.as_strided(raw, shape=(count, elem), strides=(stride, 1))
    return np.ascontiguousarray(rows).view(dtype).reshape(count, size)
