"""Small meshes made in the tests (nothing large in git): an icosphere, a bumpy sphere, a
wavy open sheet, and a PLY writer."""

from __future__ import annotations

import numpy as np


def icosphere(level: int = 2, radius: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """The icosahedron split ``level`` times into 4 (20·4^level triangles), projected to the
    sphere; counter-clockwise seen from outside."""
    t = (1 + 5 ** 0.5) / 2
    P = np.array([[-1, t, 0], [1, t, 0], [-1, -t, 0], [1, -t, 0], [0, -1, t], [0, 1, t], [0, -1, -t], [0, 1, -t],
                  [t, 0, -1], [t, 0, 1], [-t, 0, -1], [-t, 0, 1]], float)
    F = np.array([[0, 11, 5], [0, 5, 1], [0, 1, 7], [0, 7, 10], [0, 10, 11], [1, 5, 9], [5, 11, 4], [11, 10, 2],
                  [10, 7, 6], [7, 1, 8], [3, 9, 4], [3, 4, 2], [3, 2, 6], [3, 6, 8], [3, 8, 9], [4, 9, 5],
                  [2, 4, 11], [6, 2, 10], [8, 6, 7], [9, 8, 1]])
    for _ in range(level):
        e = np.sort(np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]]), axis=1)
        uniq, inv = np.unique(e, axis=0, return_inverse=True)
        mid = len(P) + inv.reshape(3, -1).T
        P = np.concatenate([P, (P[uniq[:, 0]] + P[uniq[:, 1]]) / 2])
        a, b, c = F.T
        ab, bc, ca = mid.T
        F = np.concatenate([np.stack(x, 1) for x in ([a, ab, ca], [ab, b, bc], [ca, bc, c], [ab, bc, ca])])
    return radius * P / np.linalg.norm(P, axis=1, keepdims=True), F


def bumpy(level: int = 4, amplitude: float = 0.08) -> tuple[np.ndarray, np.ndarray]:
    """An icosphere with radius 1 + amplitude·sin(5x)·sin(4y)·sin(6z)."""
    P, F = icosphere(level)
    r = 1 + amplitude * np.sin(5 * P[:, 0]) * np.sin(4 * P[:, 1]) * np.sin(6 * P[:, 2])
    return P * r[:, None], F


def sheet(n: int = 8, wave: float = 0.3) -> tuple[np.ndarray, np.ndarray]:
    """An open (n+1)² grid over [-1, 1]² with z = wave·sin(2x), counter-clockwise from +z."""
    t = np.linspace(-1, 1, n + 1)
    x, y = np.meshgrid(t, t, indexing="xy")
    P = np.stack([x, y, wave * np.sin(2 * x)], -1).reshape(-1, 3)
    i, j = np.meshgrid(np.arange(n), np.arange(n), indexing="xy")
    v = (j * (n + 1) + i).ravel()
    F = np.concatenate([np.stack([v, v + 1, v + n + 2], 1), np.stack([v, v + n + 2, v + n + 1], 1)])
    return P, F


def write_ply(path, positions, faces, normals=None) -> None:
    """A binary little-endian PLY (float32 positions and normals, int32 indices) via plyfile."""
    import plyfile

    names = [("x", "f4"), ("y", "f4"), ("z", "f4")] + ([("nx", "f4"), ("ny", "f4"), ("nz", "f4")] if normals is not None else [])
    v = np.empty(len(positions), dtype=names)
    v["x"], v["y"], v["z"] = np.asarray(positions, np.float32).T
    if normals is not None:
        v["nx"], v["ny"], v["nz"] = np.asarray(normals, np.float32).T
    f = np.empty(len(faces), dtype=[("vertex_indices", "i4", (3,))])
    f["vertex_indices"] = faces
    plyfile.PlyData([plyfile.PlyElement.describe(v, "vertex"), plyfile.PlyElement.describe(f, "face")]).write(str(path))
