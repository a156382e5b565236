"""GLUT's teapot: Newell's bicubic Bézier patches as freeglut 3 draws them (``fg_teapot.c``).

The data are freeglut's ``fg_teapot_data.h`` (Newell's teapot as Jim Blinn published it,
with the bottom freeglut added): 129 control points and 10 input patches of 4×4 indices.
``glutSolidTeapot(size)`` turns them into 32 patches, each in the teapot's own frame
(*object space*, y up, spout towards +x, centred on the origin), in this order:

- input patches 0–5 (rim, body ×2, lid ×2, bottom), each followed by its copies rotated
  90°, 180° and 270° about +y: (x, y, z) → (z, y, −x), (−x, y, −z), (−z, y, x);
- input patches 6–9 (handle ×2, spout ×2), each followed by its mirror image across the
  xy plane (z → −z) with the rows in reverse order, which keeps the winding.

Control point (x, y, z) of the data becomes (x·size/2, (z − 1.575)·size/2, −y·size/2):
freeglut folds the original GLUT's ``glRotated(270, 1, 0, 0)``, ``glScaled(size/2)`` and
``glTranslated(0, 0, −1.575)`` into the control points. Lengths are scene units.

A patch is S(u, v) = Σᵢ Σⱼ Bᵢ(u) Bⱼ(v) P[i, j] with the cubic Bernstein polynomials Bₖ,
(u, v) ∈ [0, 1]²; i indexes the rows of a patch's 16 indices (4i + j). freeglut's vertex
normal is S_v × S_u, normalised: it points *outward*, while freeglut's triangles wind
*clockwise* seen from outside (freeglut's documentation lists this as a bug inherited from
the data; a GL program that culls back faces wraps the teapot in ``glFrontFace(GL_CW)``).

Two rows are degenerate: row 0 of the lid's top (input patch 3) nearly collapses onto
the knob's apex (its two inner control points are 0.002 off it) and row 0 of the bottom
(input patch 5) collapses exactly onto its centre. freeglut replaces the normals of those
rows by (0, 1, 0) and (0, −1, 0). :func:`normals` returns the analytic normal instead, with
the limit S_uv × S_u where S_v vanishes (a collapsed row) and S_v × S_uv where S_u does,
and :func:`outward_normals` orients it outward in the lid's tiny fold at the apex.

References: M. Newell's teapot data (1975) as distributed by F. Crow (1987) and P. Schneider
(1990); freeglut 3, ``src/fg_teapot.c`` (``fghTeaset``, ``evalBezierWithNorm``,
``rotOrReflect``) and ``src/fg_teapot_data.h``.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

__all__ = ["CONTROL_POINTS", "INPUT_PATCHES", "INPUT_PARTS", "Z_OFFSET", "GLUT_GRID", "PATCH_COUNT",
           "PATCH_PART", "PATCH_INPUT", "FIXED_NORMALS", "patches", "bernstein", "evaluate", "normals",
           "outward_normals", "evaluate_grid", "grid_surface", "grid_parameters", "second_derivative_bounds"]

Z_OFFSET = 1.575
"""freeglut's translation along the data's z (the teapot's height axis) before scaling."""

GLUT_GRID = 8
"""freeglut's ``GLUT_SOLID_N_SUBDIV``: vertices along each side of a patch (7×7 quads)."""

CONTROL_POINTS = np.array([
    (1.4, 0, 2.4), (1.4, -0.784, 2.4), (0.784, -1.4, 2.4),
    (0, -1.4, 2.4), (1.3375, 0, 2.53125), (1.3375, -0.749, 2.53125),
    (0.749, -1.3375, 2.53125), (0, -1.3375, 2.53125), (1.4375, 0, 2.53125),
    (1.4375, -0.805, 2.53125), (0.805, -1.4375, 2.53125), (0, -1.4375, 2.53125),
    (1.5, 0, 2.4), (1.5, -0.84, 2.4), (0.84, -1.5, 2.4),
    (0, -1.5, 2.4), (1.75, 0, 1.875), (1.75, -0.98, 1.875),
    (0.98, -1.75, 1.875), (0, -1.75, 1.875), (2, 0, 1.35),
    (2, -1.12, 1.35), (1.12, -2, 1.35), (0, -2, 1.35),
    (2, 0, 0.9), (2, -1.12, 0.9), (1.12, -2, 0.9),
    (0, -2, 0.9), (2, 0, 0.45), (2, -1.12, 0.45),
    (1.12, -2, 0.45), (0, -2, 0.45), (1.5, 0, 0.225),
    (1.5, -0.84, 0.225), (0.84, -1.5, 0.225), (0, -1.5, 0.225),
    (1.5, 0, 0.15), (1.5, -0.84, 0.15), (0.84, -1.5, 0.15),
    (0, -1.5, 0.15), (0, 0, 3.15), (0, -0.002, 3.15),
    (0.002, 0, 3.15), (0.8, 0, 3.15), (0.8, -0.45, 3.15),
    (0.45, -0.8, 3.15), (0, -0.8, 3.15), (0, 0, 2.85),
    (0.2, 0, 2.7), (0.2, -0.112, 2.7), (0.112, -0.2, 2.7),
    (0, -0.2, 2.7), (0.4, 0, 2.55), (0.4, -0.224, 2.55),
    (0.224, -0.4, 2.55), (0, -0.4, 2.55), (1.3, 0, 2.55),
    (1.3, -0.728, 2.55), (0.728, -1.3, 2.55), (0, -1.3, 2.55),
    (1.3, 0, 2.4), (1.3, -0.728, 2.4), (0.728, -1.3, 2.4),
    (0, -1.3, 2.4), (0, 0, 0), (0, -1.425, 0),
    (0.798, -1.425, 0), (1.425, -0.798, 0), (1.425, 0, 0),
    (0, -1.5, 0.075), (0.84, -1.5, 0.075), (1.5, -0.84, 0.075),
    (1.5, 0, 0.075), (-1.6, 0, 2.025), (-1.6, -0.3, 2.025),
    (-1.5, -0.3, 2.25), (-1.5, 0, 2.25), (-2.3, 0, 2.025),
    (-2.3, -0.3, 2.025), (-2.5, -0.3, 2.25), (-2.5, 0, 2.25),
    (-2.7, 0, 2.025), (-2.7, -0.3, 2.025), (-3, -0.3, 2.25),
    (-3, 0, 2.25), (-2.7, 0, 1.8), (-2.7, -0.3, 1.8),
    (-3, -0.3, 1.8), (-3, 0, 1.8), (-2.7, 0, 1.575),
    (-2.7, -0.3, 1.575), (-3, -0.3, 1.35), (-3, 0, 1.35),
    (-2.5, 0, 1.125), (-2.5, -0.3, 1.125), (-2.65, -0.3, 0.9375),
    (-2.65, 0, 0.9375), (-2, 0, 0.9), (-2, -0.3, 0.9),
    (-1.9, -0.3, 0.6), (-1.9, 0, 0.6), (1.7, 0, 1.425),
    (1.7, -0.66, 1.425), (1.7, -0.66, 0.6), (1.7, 0, 0.6),
    (2.6, 0, 1.425), (2.6, -0.66, 1.425), (3.1, -0.66, 0.825),
    (3.1, 0, 0.825), (2.3, 0, 2.1), (2.3, -0.25, 2.1),
    (2.4, -0.25, 2.025), (2.4, 0, 2.025), (2.7, 0, 2.4),
    (2.7, -0.25, 2.4), (3.3, -0.25, 2.4), (3.3, 0, 2.4),
    (2.8, 0, 2.475), (2.8, -0.25, 2.475), (3.525, -0.25, 2.49375),
    (3.525, 0, 2.49375), (2.9, 0, 2.475), (2.9, -0.15, 2.475),
    (3.45, -0.15, 2.5125), (3.45, 0, 2.5125), (2.8, 0, 2.4),
    (2.8, -0.15, 2.4), (3.2, -0.15, 2.4), (3.2, 0, 2.4),
], dtype=np.float64)
"""freeglut's ``cpdata_teapot``: the 129 control points in the data's frame (z up)."""
CONTROL_POINTS.setflags(write=False)

INPUT_PATCHES = np.array([
    [0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15],              # rim
    [12, 13, 14, 15, 16, 17, 18, 19, 20, 21, 22, 23, 24, 25, 26, 27],    # body
    [24, 25, 26, 27, 28, 29, 30, 31, 32, 33, 34, 35, 36, 37, 38, 39],
    [40, 41, 42, 40, 43, 44, 45, 46, 47, 47, 47, 47, 48, 49, 50, 51],    # lid
    [48, 49, 50, 51, 52, 53, 54, 55, 56, 57, 58, 59, 60, 61, 62, 63],
    [64, 64, 64, 64, 65, 66, 67, 68, 69, 70, 71, 72, 39, 38, 37, 36],    # bottom
    [73, 74, 75, 76, 77, 78, 79, 80, 81, 82, 83, 84, 85, 86, 87, 88],    # handle
    [85, 86, 87, 88, 89, 90, 91, 92, 93, 94, 95, 96, 97, 98, 99, 100],
    [101, 102, 103, 104, 105, 106, 107, 108, 109, 110, 111, 112, 113, 114, 115, 116],   # spout
    [113, 114, 115, 116, 117, 118, 119, 120, 121, 122, 123, 124, 125, 126, 127, 128],
], dtype=np.int64)
"""freeglut's ``patchdata_teapot``: 16 control point indices per input patch, row-major."""
INPUT_PATCHES.setflags(write=False)

INPUT_PARTS = ("rim", "body", "body", "lid", "lid", "bottom", "handle", "handle", "spout", "spout")

_ROTATIONS = (np.eye(3), np.array([[0, 0, 1], [0, 1, 0], [-1, 0, 0]], float),
              np.array([[-1, 0, 0], [0, 1, 0], [0, 0, -1]], float),
              np.array([[0, 0, -1], [0, 1, 0], [1, 0, 0]], float))
"""freeglut's ``rotOrReflect(4, ...)``: identity, then 90°, 180° and 270° about +y."""

PATCH_INPUT = tuple(p for p in range(10) for _ in range(4 if p < 6 else 2))
"""The input patch (0–9) each of the 32 patches comes from."""
PATCH_COUNT = len(PATCH_INPUT)
PATCH_PART = tuple(INPUT_PARTS[p] for p in PATCH_INPUT)
"""The part (rim, body, lid, bottom, handle, spout) of each of the 32 patches."""

FIXED_NORMALS = {3: (0.0, 1.0, 0.0), 5: (0.0, -1.0, 0.0)}
"""freeglut's ``normalFix``: input patch → the normal it writes on the patch's row 0."""


@lru_cache(maxsize=32)
def patches(size: float = 1.0) -> np.ndarray:
    """The 32 patches of ``glutSolidTeapot(size)``: (32, 4, 4, 3) control points, float64,
    object space (y up), in freeglut's order (see the module notes). Read-only."""
    out = []
    for p in range(10):
        d = CONTROL_POINTS[INPUT_PATCHES[p]].reshape(4, 4, 3)
        cp = np.stack([d[..., 0], d[..., 2] - Z_OFFSET, -d[..., 1]], axis=-1) * (size / 2.0)
        if p < 6:
            out += [cp @ R.T for R in _ROTATIONS]
        else:
            out += [cp, cp[::-1] * np.array([1.0, 1.0, -1.0])]
    a = np.ascontiguousarray(np.stack(out))
    a.setflags(write=False)
    return a


def bernstein(t, derivative: int = 0) -> np.ndarray:
    """The cubic Bernstein polynomials B₀…B₃ at ``t`` (or their first or second
    derivative): shape ``t.shape + (4,)``, float64."""
    t = np.asarray(t, dtype=np.float64)[..., None]
    s = 1.0 - t
    if derivative == 0:
        terms = [s * s * s, 3.0 * t * s * s, 3.0 * t * t * s, t * t * t]
    elif derivative == 1:
        terms = [-3.0 * s * s, 3.0 * s * s - 6.0 * t * s, 6.0 * t * s - 3.0 * t * t, 3.0 * t * t]
    elif derivative == 2:
        terms = [6.0 * s, 18.0 * t - 12.0, 6.0 - 18.0 * t, 6.0 * t]
    else:
        raise ValueError(f"derivative must be 0, 1 or 2 (got {derivative})")
    return np.concatenate(terms, axis=-1)


def evaluate(cp: np.ndarray, u, v, second: bool = False) -> tuple[np.ndarray, ...]:
    """A bicubic Bézier patch and its partial derivatives at (u, v).

    Parameters
    ----------
    cp : (4, 4, 3) or (N, 4, 4, 3) float64
        Control points P[i, j] (one patch, or one per point); S = Σ Bᵢ(u) Bⱼ(v) P[i, j].
    u, v : (N,) float64
        Patch parameters, [0, 1] on the patch (the polynomial is defined beyond).
    second : bool
        Also return the second derivatives.

    Returns
    -------
    S, S_u, S_v : (N, 3) each, in the control points' frame and units
    S_uu, S_uv, S_vv : (N, 3) each, only with ``second``
    """
    Bu, Bv = bernstein(u), bernstein(v)
    dBu, dBv = bernstein(u, 1), bernstein(v, 1)
    ein = "ni,nj,nijk->nk" if cp.ndim == 4 else "ni,nj,ijk->nk"
    out = [np.einsum(ein, Bu, Bv, cp), np.einsum(ein, dBu, Bv, cp), np.einsum(ein, Bu, dBv, cp)]
    if second:
        out += [np.einsum(ein, bernstein(u, 2), Bv, cp), np.einsum(ein, dBu, dBv, cp),
                np.einsum(ein, Bu, bernstein(v, 2), cp)]
    return tuple(out)


def evaluate_grid(cp: np.ndarray, t, second: bool = False) -> tuple[np.ndarray, ...]:
    """Patches ``cp`` (P, 4, 4, 3) on the lattice u = t[i], v = t[j] (the tensor-product
    form of :func:`evaluate`, one small product per patch): S, S_u, S_v (and with
    ``second`` S_uu, S_uv, S_vv), each (P, len(t), len(t), 3)."""
    B = [bernstein(t, k) for k in range(3 if second else 2)]
    pairs = [(0, 0), (1, 0), (0, 1)] + ([(2, 0), (1, 1), (0, 2)] if second else [])
    return tuple(np.einsum("ia,jb,pabk->pijk", B[a], B[b], cp, optimize=True) for a, b in pairs)


def _normal(Su: np.ndarray, Sv: np.ndarray, Suv: np.ndarray) -> np.ndarray:
    n = np.cross(Sv, Su)
    len_u, len_v = np.linalg.norm(Su, axis=-1), np.linalg.norm(Sv, axis=-1)
    # A collapsed row has S_v = 0 up to rounding (the weights of equal control points sum
    # to 0 only approximately), so "vanishes" is relative to the other derivative.
    flat_v, flat_u = len_v <= 1e-9 * len_u, len_u <= 1e-9 * len_v
    n = np.where(flat_v[..., None], np.cross(Suv, Su), np.where(flat_u[..., None], np.cross(Sv, Suv), n))
    length = np.linalg.norm(n, axis=-1, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        return n / length


def normals(cp: np.ndarray, u, v) -> np.ndarray:
    """Unit normals S_v × S_u / |S_v × S_u| of patch ``cp`` at (u, v): (N, 3).

    Where a row or column of the patch collapses to a point (S_v = 0 along u = const, as
    on the teapot's bottom centre) the cross product vanishes; the normal there is its
    limit, S_uv × S_u (or S_v × S_uv where S_u = 0), which is continuous with the
    neighbouring normals.
    """
    _, Su, Sv, _, Suv, _ = evaluate(cp, u, v, second=True)
    return _normal(Su, Sv, Suv)


def _orient(n: np.ndarray, patch: np.ndarray, u: np.ndarray) -> np.ndarray:
    for p, fixed in FIXED_NORMALS.items():
        ids = [k for k, q in enumerate(PATCH_INPUT) if q == p]
        flip = np.isin(patch, ids) & (u < 0.01) & (n @ np.asarray(fixed) < 0.0)
        n[flip] = -n[flip]
    return n


def grid_parameters(grid: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Patch index, u and v of every vertex of :func:`localmodel.geometry.teapot` with this
    ``grid``: (32·grid²,) int64, float64, float64. Vertex ``p·grid² + i·grid + j`` lies at
    u = i/(grid − 1), v = j/(grid − 1) of patch p (freeglut's order)."""
    t = np.arange(grid, dtype=np.float64) / (grid - 1)
    per = grid * grid
    patch = np.repeat(np.arange(PATCH_COUNT, dtype=np.int64), per)
    u = np.tile(np.repeat(t, grid), PATCH_COUNT)
    v = np.tile(np.tile(t, grid), PATCH_COUNT)
    return patch, u, v


def second_derivative_bounds(cp: np.ndarray) -> tuple[float, float, float]:
    """Upper bounds of |S_uu|, |S_uv| and |S_vv| over [0, 1]² of the patches ``cp``
    ((…, 4, 4, 3)): the derivatives are Bézier patches of the control points' second
    differences (times 6, 9 and 6), within their convex hull."""
    cp = np.asarray(cp, dtype=np.float64)
    duu = cp[..., 2:, :, :] - 2.0 * cp[..., 1:-1, :, :] + cp[..., :-2, :, :]
    dvv = cp[..., :, 2:, :] - 2.0 * cp[..., :, 1:-1, :] + cp[..., :, :-2, :]
    duv = cp[..., 1:, 1:, :] - cp[..., 1:, :-1, :] - cp[..., :-1, 1:, :] + cp[..., :-1, :-1, :]
    top = lambda a: float(np.linalg.norm(a, axis=-1).max())  # noqa: E731
    return 6.0 * top(duu), 9.0 * top(duv), 6.0 * top(dvv)


def outward_normals(cp: np.ndarray, patch: np.ndarray, u, v) -> np.ndarray:
    """:func:`normals` of the teapot's patches ``cp`` (32, 4, 4, 3) at (``patch``, u, v),
    oriented outward where the data fold: (N, 3) unit, object space.

    The lid's top (input patch 3) folds over itself within u < 6e-4 of its apex (1.2e-3·size
    across, flat to 1e-7·size): its two inner control points, 0.002 off the apex, make
    S_v × S_u point down there although the surface is the knob's flat top. There, and on
    the bottom (input patch 5) by the same rule, the normal is turned to agree with
    freeglut's (0, 1, 0) and (0, −1, 0) (within u < 0.01 of those rows); everywhere else it
    is S_v × S_u as it comes.
    """
    patch, u = np.asarray(patch), np.asarray(u, dtype=np.float64)
    return _orient(normals(cp[patch], u, v), patch, u)


def grid_surface(size: float, grid: int) -> tuple[np.ndarray, np.ndarray]:
    """Positions and outward normals (:func:`outward_normals`) of the 32 patches on the
    ``grid`` × ``grid`` lattice, in :func:`grid_parameters` order: (32·grid², 3) each."""
    t = np.arange(grid, dtype=np.float64) / (grid - 1)
    S, Su, Sv, _, Suv, _ = evaluate_grid(patches(size), t, second=True)
    patch, u, _ = grid_parameters(grid)
    n = _orient(_normal(Su, Sv, Suv).reshape(-1, 3), patch, u)
    return S.reshape(-1, 3), n
