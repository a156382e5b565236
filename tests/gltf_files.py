"""Small glTF 2.0 files written by hand (JSON, base64 buffers, the GLB container) for the
tests, independent of the reader under test (no pygltflib here): the byte layouts are the
specification's (Khronos glTF 2.0, sections 3.6 Binary Data Storage and 4.4 GLB).

The scene: a 2×2 floor quad at y = 0 facing +y (material 0, PBR), a 0.5 box above it
(material 1, metallic), a perspective camera at (0, 3, 3) looking at the origin, a
point light 1 above the floor's centre and a spot light pointing straight down from
(0.5, 1.5, 0).
"""

from __future__ import annotations

import base64
import json
import math
import struct
import urllib.parse
from pathlib import Path

import numpy as np

QUAD_P = np.array([[-1, 0, -1], [-1, 0, 1], [1, 0, 1], [1, 0, -1]], np.float32)
QUAD_N = np.tile(np.array([[0, 1, 0]], np.float32), (4, 1))
QUAD_I = np.array([0, 1, 2, 0, 2, 3], np.uint16)          # counter-clockwise seen from +y

CAMERA_EYE = (0.0, 3.0, 3.0)
POINT_AT = (0.0, 1.0, 0.0)
SPOT_AT = (0.5, 1.5, 0.0)
POINT_INTENSITY = 5.0           # candela
SPOT_INTENSITY = 8.0
SPOT_INNER, SPOT_OUTER = 0.3, 0.6


def box():
    """A 0.5 cube's 24 vertices (face normals) and 12 triangles, counter-clockwise outside."""
    P, N, I = [], [], []
    for axis in range(3):
        for sign in (1.0, -1.0):
            n = np.zeros(3)
            n[axis] = sign
            u = np.zeros(3)
            u[(axis + 1) % 3] = 1.0
            v = np.cross(n, u)
            c = 0.25 * n
            base = len(P)
            for a, b in ((-1, -1), (1, -1), (1, 1), (-1, 1)):
                P.append(c + 0.25 * (a * u + b * v))
                N.append(n)
            I += [base, base + 1, base + 2, base, base + 2, base + 3]
    return np.array(P, np.float32), np.array(N, np.float32), np.array(I, np.uint16)


def _quat_x(angle: float) -> list[float]:
    return [math.sin(angle / 2), 0.0, 0.0, math.cos(angle / 2)]


def document(camera: bool = True, lights: bool = True, texture: bytes | None = None,
             extra_required: tuple = ()) -> tuple[dict, bytes]:
    """The glTF JSON (without buffer uris) and its one binary buffer."""
    BP, BN, BI = box()
    chunks, views, accessors = [], [], []

    def add(array: np.ndarray, kind: str, component: int, target: int | None, minmax: bool = False):
        offset = sum(len(c) for c in chunks)
        data = array.tobytes()
        chunks.append(data + b"\0" * (-len(data) % 4))
        view = {"buffer": 0, "byteOffset": offset, "byteLength": len(data)}
        if target:
            view["target"] = target
        views.append(view)
        acc = {"bufferView": len(views) - 1, "componentType": component, "count": len(array), "type": kind}
        if minmax:
            acc["min"], acc["max"] = array.min(axis=0).tolist(), array.max(axis=0).tolist()
        accessors.append(acc)
        return len(accessors) - 1

    qp, qn, qi = add(QUAD_P, "VEC3", 5126, 34962, True), add(QUAD_N, "VEC3", 5126, 34962), add(QUAD_I, "SCALAR", 5123, 34963)
    bp, bn, bi = add(BP, "VEC3", 5126, 34962, True), add(BN, "VEC3", 5126, 34962), add(BI, "SCALAR", 5123, 34963)
    materials = [
        {"name": "clay", "pbrMetallicRoughness": {"baseColorFactor": [0.8, 0.3, 0.2, 1.0], "metallicFactor": 0.0,
                                                   "roughnessFactor": 0.5}},
        {"name": "gold", "pbrMetallicRoughness": {"baseColorFactor": [1.0, 0.8, 0.3, 1.0], "metallicFactor": 1.0,
                                                   "roughnessFactor": 0.3},
         "emissiveFactor": [0.1, 0.0, 0.0]},
    ]
    doc = {
        "asset": {"version": "2.0", "generator": "shadecmp tests (by hand)"},
        "scene": 0,
        "scenes": [{"nodes": [0, 1] + ([2] if camera else []) + ([3, 4] if lights else [])}],
        "nodes": [
            {"name": "floor", "mesh": 0},
            {"name": "box", "mesh": 1, "translation": [0.0, 0.25, 0.0]},
        ],
        "meshes": [{"primitives": [{"attributes": {"POSITION": qp, "NORMAL": qn}, "indices": qi, "material": 0}]},
                   {"primitives": [{"attributes": {"POSITION": bp, "NORMAL": bn}, "indices": bi, "material": 1}]}],
        "materials": materials,
        "accessors": accessors,
        "bufferViews": views,
    }
    if camera:
        doc["nodes"].append({"name": "eye", "camera": 0, "translation": list(CAMERA_EYE),
                             "rotation": _quat_x(-math.pi / 4)})
        doc["cameras"] = [{"type": "perspective", "perspective": {"yfov": math.radians(40.0), "aspectRatio": 1.5,
                                                                  "znear": 0.1, "zfar": 20.0}}]
    if lights:
        doc["nodes"] += [
            {"name": "bulb", "translation": list(POINT_AT), "extensions": {"KHR_lights_punctual": {"light": 0}}},
            {"name": "lamp", "translation": list(SPOT_AT), "rotation": _quat_x(-math.pi / 2),
             "extensions": {"KHR_lights_punctual": {"light": 1}}},
        ]
        doc["extensionsUsed"] = ["KHR_lights_punctual"]
        doc["extensions"] = {"KHR_lights_punctual": {"lights": [
            {"name": "bulb", "type": "point", "color": [1.0, 0.9, 0.8], "intensity": POINT_INTENSITY},
            {"name": "lamp", "type": "spot", "color": [1.0, 1.0, 1.0], "intensity": SPOT_INTENSITY,
             "spot": {"innerConeAngle": SPOT_INNER, "outerConeAngle": SPOT_OUTER}},
        ]}}
    if texture is not None:
        offset = sum(len(c) for c in chunks)
        chunks.append(texture + b"\0" * (-len(texture) % 4))
        views.append({"buffer": 0, "byteOffset": offset, "byteLength": len(texture)})
        doc["images"] = [{"bufferView": len(views) - 1, "mimeType": "image/png"}]
        doc["textures"] = [{"source": 0}]
        materials[0]["pbrMetallicRoughness"]["baseColorTexture"] = {"index": 0}
    if extra_required:
        doc["extensionsRequired"] = list(extra_required)
    blob = b"".join(chunks)
    doc["buffers"] = [{"byteLength": len(blob)}]
    return doc, blob


def append_view(doc: dict, blob: bytes, data: bytes, stride: int | None = None) -> tuple[bytes, int]:
    """``blob`` with ``data`` appended (4-byte aligned) as a new bufferView of ``doc`` (with
    ``byteStride`` when given); returns the new blob and the view's index."""
    offset = len(blob) + (-len(blob) % 4)
    blob = blob + b"\0" * (offset - len(blob)) + data
    view = {"buffer": 0, "byteOffset": offset, "byteLength": len(data)}
    if stride is not None:
        view["byteStride"] = stride
    doc["bufferViews"].append(view)
    doc["buffers"][0]["byteLength"] = len(blob)
    return blob, len(doc["bufferViews"]) - 1


def write_gltf(path: Path, doc: dict | None = None, blob: bytes | None = None, **kw) -> Path:
    """A .gltf with its buffer embedded as a base64 data URI (``doc``, ``blob``: a
    :func:`document` changed by the test; default ``document(**kw)``)."""
    if doc is None:
        doc, blob = document(**kw)
    doc["buffers"][0]["uri"] = "data:application/octet-stream;base64," + base64.b64encode(blob).decode()
    path.write_text(json.dumps(doc, indent=1))
    return path


def write_gltf_external(path: Path, **kw) -> Path:
    """A .gltf with its buffer in a .bin file beside it (its uri percent-encoded, as a
    URI is: a space is %20)."""
    doc, blob = document(**kw)
    bin_path = path.with_suffix(".bin")
    bin_path.write_bytes(blob)
    doc["buffers"][0]["uri"] = urllib.parse.quote(bin_path.name)
    path.write_text(json.dumps(doc))
    return path


def write_glb(path: Path, doc: dict | None = None, blob: bytes | None = None, **kw) -> Path:
    """A .glb: 12-byte header, the JSON chunk (padded with spaces), the BIN chunk."""
    if doc is None:
        doc, blob = document(**kw)
    text = json.dumps(doc).encode()
    text += b" " * (-len(text) % 4)
    blob += b"\0" * (-len(blob) % 4)
    body = struct.pack("<II", len(text), 0x4E4F534A) + text + struct.pack("<II", len(blob), 0x004E4942) + blob
    path.write_bytes(struct.pack("<III", 0x46546C67, 2, 12 + len(body)) + body)
    return path
