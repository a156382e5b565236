"""Which glTF reader: pygltflib (with localmodel.scene.gltf reading the specification's
rules) or trimesh's glTF loader, on the things shadecmp needs, side by side in one run.

The files are the tests' hand-written glTF (tests/gltf_files.py), changed per case; the
expected values are the specification's, written here: a sparse accessor's substituted
vertex, KHR_mesh_quantization's normalized int8 normals (c/127), the camera's yfov (40°)
and aspectRatio (1.5), and the KHR_lights_punctual lights as lights (a point and a spot).
trimesh is not a dependency of shadecmp:

    pip install trimesh
    python benchmarks/gltf_readers.py
"""

from __future__ import annotations

import math
import os
import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "tests"))
import gltf_files as gf  # the tests' hand-written glTF files

import localmodel as lm


def sparse_case(folder: Path) -> tuple[Path, np.ndarray]:
    """The floor's vertex 2 lifted to y = 0.5 by a sparse substitution."""
    doc, blob = gf.document(lights=False)
    blob, iv = gf.append_view(doc, blob, np.array([2], "<u2").tobytes())
    blob, vv = gf.append_view(doc, blob, np.array([[1.0, 0.5, 1.0]], "<f4").tobytes())
    doc["accessors"][0]["sparse"] = {"count": 1, "indices": {"bufferView": iv, "componentType": 5123},
                                     "values": {"bufferView": vv}}
    expected = gf.QUAD_P.astype(np.float64).copy()
    expected[2] = [1.0, 0.5, 1.0]
    return gf.write_gltf(folder / "sparse.gltf", doc, blob), expected


def quantized_case(folder: Path) -> tuple[Path, np.ndarray]:
    """The floor's normals as normalized int8 (KHR_mesh_quantization), 4-byte strides."""
    doc, blob = gf.document(lights=False)
    N = np.array([[0, 127, 0], [-90, 90, 0], [0, 127, 0], [90, 90, 0]], "<i1")
    blob, nv = gf.append_view(doc, blob, b"".join(r.tobytes() + b"\0" for r in N), stride=4)
    doc["accessors"].append({"bufferView": nv, "componentType": 5120, "normalized": True, "count": 4, "type": "VEC3"})
    doc["meshes"][0]["primitives"][0]["attributes"]["NORMAL"] = len(doc["accessors"]) - 1
    doc["extensionsUsed"] = ["KHR_mesh_quantization"]
    doc["extensionsRequired"] = ["KHR_mesh_quantization"]
    return gf.write_gltf(folder / "quantized.gltf", doc, blob), N / 127.0


# ---- The readers: (floor positions, floor normals, (yfov°, xfov°), light kinds) -------------

def shadecmp_(path: Path):
    s = lm.load_scene(str(path))
    floor = s.objects[0].mesh
    c = s.camera
    xfov = math.degrees(2 * math.atan(math.tan(math.radians(c.fovy) / 2) * c.width / c.height))
    kinds = ["spot" if li.is_spot else ("directional" if li.position[3] == 0 else "point") for li in s.lights]
    return floor.positions, floor.normals, (c.fovy, xfov), kinds if "lights" not in s.origin.chosen else []


def trimesh_(path: Path):
    import trimesh
    s = trimesh.load(str(path))
    floor = s.geometry[next(iter(s.geometry))]
    kinds = [type(li).__name__ for li in s.lights]
    return (np.asarray(floor.vertices), np.asarray(floor.vertex_normals), tuple(float(x) for x in s.camera.fov[::-1]),
            kinds)


def main() -> int:
    readers = [("shadecmp (pygltflib)", shadecmp_)]
    try:
        import trimesh
        readers.append((f"trimesh {trimesh.__version__}", trimesh_))
    except ImportError:
        print("trimesh is not installed (pip install trimesh): shadecmp's reader alone", file=sys.stderr)
    xfov = math.degrees(2 * math.atan(1.5 * math.tan(math.radians(20.0))))
    with tempfile.TemporaryDirectory() as d:
        folder = Path(d)
        sparse, sparse_p = sparse_case(folder)
        quantized, quantized_n = quantized_case(folder)
        lamp = gf.write_gltf(folder / "lamp.gltf")
        for name, reader in readers:
            print(name)
            P = reader(sparse)[0]
            print(f"  sparse accessor:      {'right' if np.allclose(P, sparse_p) else 'wrong'} (vertex 2 {P[2].tolist()}, "
                  f"expected {sparse_p[2].tolist()})")
            N = reader(quantized)[1]
            print(f"  normalized int8 NORMAL: {'right' if np.allclose(N, quantized_n, atol=1e-6) else 'wrong'} "
                  f"(vertex 1 {np.round(N[1], 4).tolist()}, expected {np.round(quantized_n[1], 4).tolist()})")
            _, _, fov, kinds = reader(lamp)
            ok = abs(fov[0] - 40.0) < 1e-9 and abs(fov[1] - xfov) < 1e-6
            print(f"  camera (yfov, xfov):  {'right' if ok else 'wrong'} ({fov[0]:.4g}°, {fov[1]:.4g}°; expected 40°, "
                  f"{xfov:.4g}°)")
            print(f"  KHR_lights_punctual:  {'right' if sorted(kinds) == ['point', 'spot'] else 'wrong'} ({kinds}; "
                  "expected a point and a spot light)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
