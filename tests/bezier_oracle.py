"""An evaluation of GLUT's teapot that shares only the data with localmodel.teapot.

It evaluates freeglut's 10 input patches by de Casteljau's algorithm (not Bernstein
sums) and makes the 32 patches as freeglut's ``rotOrReflect`` does, by moving *evaluated
points* (rotations about +y of the vertex values; the flip by z → −z with the rows read
in reverse, i.e. u → 1 − u), where localmodel transforms control points.
"""

from __future__ import annotations

import numpy as np

from localmodel.teapot import CONTROL_POINTS, INPUT_PATCHES


def casteljau(points: np.ndarray, t: float) -> tuple[np.ndarray, np.ndarray]:
    """Point and derivative of the cubic Bézier curve ``points`` (4, 3) at ``t``."""
    p = np.array(points, dtype=np.float64)
    while len(p) > 2:
        p = (1 - t) * p[:-1] + t * p[1:]
    return (1 - t) * p[0] + t * p[1], 3.0 * (p[1] - p[0])


def oracle_patch(cp: np.ndarray, n: int):
    """freeglut's evalBezierWithNorm for one 4×4 patch (rows i ↔ u): positions, tangents
    d/du and d/dv on the n×n lattice, u-major."""
    P, Tu, Tv = (np.zeros((n, n, 3)) for _ in range(3))
    for a in range(n):
        for b in range(n):
            u, v = a / (n - 1), b / (n - 1)
            rows = [casteljau(cp[i], v) for i in range(4)]          # along v, each row
            P[a, b], Tu[a, b] = casteljau(np.array([r[0] for r in rows]), u)
            Tv[a, b] = casteljau(np.array([r[1] for r in rows]), u)[0]
    return P, Tu, Tv


def oracle_teapot(size: float, n: int):
    """Vertices and normals as fghTeaset + rotOrReflect produce them."""
    verts, norms = [], []
    for p in range(10):
        d = CONTROL_POINTS[INPUT_PATCHES[p]].reshape(4, 4, 3)
        cp = np.stack([d[..., 0] * size / 2, (d[..., 2] - 1.575) * size / 2, -d[..., 1] * size / 2], -1)
        P, Tu, Tv = oracle_patch(cp, n)
        N = np.cross(Tv, Tu)                                  # tan1 = d/dv, tan2 = d/du
        with np.errstate(invalid="ignore", divide="ignore"):
            N /= np.linalg.norm(N, axis=-1, keepdims=True)
        if p == 3:
            N[0] = (0, 1, 0)
        if p == 5:
            N[0] = (0, -1, 0)
        if p < 6:
            for arr, out in ((P, verts), (N, norms)):
                x, y, z = arr[..., 0], arr[..., 1], arr[..., 2]
                out += [arr, np.stack([z, y, -x], -1), np.stack([-x, y, -z], -1), np.stack([-z, y, x], -1)]
        else:
            for arr, out in ((P, verts), (N, norms)):
                flipped = arr[::-1] * np.array([1.0, 1.0, -1.0])
                out += [arr, flipped]
    return np.concatenate([v.reshape(-1, 3) for v in verts]), np.concatenate([v.reshape(-1, 3) for v in norms])


def input_patch(p: int, size: float = 1.0) -> np.ndarray:
    """freeglut's control points cp[i][j] of input patch p (fghTeaset's axis swap and scale)."""
    d = CONTROL_POINTS[INPUT_PATCHES[p]].reshape(4, 4, 3)
    return np.stack([d[..., 0] * size / 2, (d[..., 2] - 1.575) * size / 2, -d[..., 1] * size / 2], -1)


def _copy(q: int) -> tuple[int, str, int]:
    """Patch q (0..31) as (input patch, "rotate" | "flip", copy index), freeglut's order."""
    if q < 24:
        return q // 4, "rotate", q % 4
    return 6 + (q - 24) // 2, "flip", (q - 24) % 2


def _rotate(x: np.ndarray, k: int) -> np.ndarray:
    a, b, c = x[..., 0], x[..., 1], x[..., 2]
    return [x, np.stack([c, b, -a], -1), np.stack([-a, b, -c], -1), np.stack([-c, b, a], -1)][k]


def point(q: int, u: float, v: float, size: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """Position and unit normal S_v × S_u of patch q at (u, v), by this module's route."""
    p, how, k = _copy(q)
    cp = input_patch(p, size)
    uu = 1.0 - u if (how == "flip" and k == 1) else u
    rows = [casteljau(cp[i], v) for i in range(4)]
    P, Tu = casteljau(np.array([r[0] for r in rows]), uu)
    Tv = casteljau(np.array([r[1] for r in rows]), uu)[0]
    n = np.cross(Tv, Tu)
    n = n / np.linalg.norm(n)
    if how == "rotate":
        return _rotate(P, k), _rotate(n, k)
    if k == 1:
        return P * [1.0, 1.0, -1.0], n * [1.0, 1.0, -1.0]
    return P, n
