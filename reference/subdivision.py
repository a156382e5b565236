"""Loop subdivision: the "finest mesh" that stands for a mesh object's surface.

A mesh file has no true surface behind it. When a ``mesh`` object names no finer
``reference`` mesh, the references use the mesh refined by Loop's subdivision (C. Loop,
"Smooth Subdivision Surfaces Based on Triangles", M.S. thesis, University of Utah, 1987),
pushed to its limit surface: a smooth (C², C¹ at extraordinary vertices) surface that
the mesh is the control net of. This is *the finest mesh*, not a true surface: Loop's
scheme is approximating, so the refined surface lies near, not on, the original
vertices; :class:`Refined` says how far it moved.

Rules, with the mesh taken as given (object space, float64):

- **topology**: vertices at bit-identical positions are welded first (files split corners
  by normal or texture coordinate);
- **creases**: an edge is a crease where the mesh is open (one face), non-manifold (more
  than two), or where the faces on its two sides give an endpoint different vertex
  normals (a split vertex with distinct normals, farther apart than
  :data:`CREASE_NORMAL_TOLERANCE`): the mesh's own declaration of a hard edge. Crease
  edges subdivide as cubic B-spline curves (Hoppe et al. 1994): edge point ½(a + b),
  vertex on exactly two crease edges ¾v + ⅛(a + b), on three or more a corner (fixed); a
  vertex of a single face is a corner too (OpenSubdiv's "edge and corner" boundary rule:
  a lone triangle or a sheet's corner keeps its point);
- **smooth**: edge point ⅜(a + b) + ⅛(c + d) (c, d opposite), vertex (1 − nβ)v + βΣvᵢ
  with Loop's β = (5/8 − (3/8 + ¼cos(2π/n))²)/n;
- **limit**: after the last level every vertex is moved to its limit position, v∞ =
  (1 − nχ)v + χΣvᵢ with χ = 1/(3/(8β) + n) (smooth), ⅔v + ⅙(a + b) (crease), v (corner);
  vertex normals are the refined triangles' angle-weighted average (within O(h²) of the
  limit surface's normal for triangles of size h), turned to the side of the mesh's own
  vertex normals (interpolated linearly like the positions), so that a mesh whose winding
  disagrees with its normals (GLUT's teapot winds clockwise outside) keeps its outside;
- **displacement**: the same levels of *linear* subdivision (midpoints) give each refined
  vertex its point on the original mesh; |limit − linear| is how far Loop moved the
  surface there (its largest value bounds the distance from the refined mesh's vertices
  to the original mesh).

References: C. Loop (1987); H. Hoppe et al., "Piecewise Smooth Surface Reconstruction",
SIGGRAPH 1994 (crease rules); J. Stam, "Evaluation of Loop Subdivision Surfaces",
SIGGRAPH 1998 (limit masks).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from localmodel import geometry
from localmodel.lod import weld

__all__ = ["Refined", "loop_subdivide", "levels_for", "CREASE_NORMAL_TOLERANCE", "MAX_REFINED_TRIANGLES",
           "TARGET_EDGE_PX"]

CREASE_NORMAL_TOLERANCE = 1e-3
"""Largest |n₁ − n₂| between the unit normals two faces give a welded vertex for the edge
between them to stay smooth (about 0.06°; float32 files round normals to ~1e-7)."""

MAX_REFINED_TRIANGLES = 1 << 21
"""Most triangles of a refined mesh (2,097,152; each level multiplies the count by 4)."""

TARGET_EDGE_PX = 1.0
"""Levels are added until the longest refined edge is at most this many pixels on screen."""


@dataclass(frozen=True, eq=False)
class Refined:
    """A mesh refined by Loop subdivision to its limit surface.

    Attributes
    ----------
    mesh : Mesh             limit positions, angle-weighted normals, faces (object space)
    levels : int            subdivision levels applied (0: the welded mesh itself)
    displacement : float    largest |limit − linear| over the refined vertices (object units)
    displacement_rms : float  its root mean square
    creases : int           crease edges of the welded input (boundary, non-manifold, split normals)
    """

    mesh: geometry.Mesh
    levels: int
    displacement: float
    displacement_rms: float
    creases: int


def _sum_at(index: np.ndarray, values: np.ndarray, n: int) -> np.ndarray:
    """Σ of ``values`` (k, 3) rows grouped by ``index`` (k,) into (n, 3) (np.bincount)."""
    return np.stack([np.bincount(index, weights=values[:, c], minlength=n) for c in range(3)], axis=1)


def _edges(F: np.ndarray, n: int):
    """Unique undirected edges of faces ``F`` over ``n`` vertices: keys a·n + b (a < b), the
    edge of each face-edge (face-edges ordered (0,1) of all faces, then (1,2), then (2,0)),
    the faces per edge, and the vertex opposite each face-edge."""
    e = np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])
    lo, hi = e.min(axis=1), e.max(axis=1)
    keys, inv = np.unique(lo * n + hi, return_inverse=True)
    count = np.bincount(inv, minlength=len(keys))
    opposite = np.concatenate([F[:, 2], F[:, 0], F[:, 1]])
    return keys, inv.ravel(), count, opposite


def _beta(valence: np.ndarray) -> np.ndarray:
    v = np.maximum(valence, 1).astype(np.float64)
    return (5.0 / 8.0 - (3.0 / 8.0 + 0.25 * np.cos(2.0 * math.pi / v)) ** 2) / v


def _vertex_rules(P, keys, crease_edge, n):
    """Per vertex: valence, neighbour sum, crease-edge count and crease-neighbour sum."""
    a, b = keys // n, keys % n
    valence = np.bincount(a, minlength=n) + np.bincount(b, minlength=n)
    nsum = _sum_at(np.concatenate([a, b]), np.concatenate([P[b], P[a]]), n)
    ca, cb = a[crease_edge], b[crease_edge]
    ccount = np.bincount(ca, minlength=n) + np.bincount(cb, minlength=n)
    csum = _sum_at(np.concatenate([ca, cb]), np.concatenate([P[cb], P[ca]]), n)
    return valence, nsum, ccount, csum


def _crease_keys(mesh: geometry.Mesh, F: np.ndarray, n: int) -> np.ndarray:
    """Keys of the welded edges (``F``: ``mesh.faces`` re-indexed by :func:`weld`) whose
    two sides give an endpoint different normals."""
    Fo = mesh.faces
    corners = [(0, 1), (1, 2), (2, 0)]
    e = np.concatenate([F[:, list(c)] for c in corners])
    na = np.concatenate([mesh.normals[Fo[:, i]] for i, _ in corners])
    nb = np.concatenate([mesh.normals[Fo[:, j]] for _, j in corners])
    swap = e[:, 0] > e[:, 1]
    lo, hi = np.where(swap, e[:, 1], e[:, 0]), np.where(swap, e[:, 0], e[:, 1])
    n_lo = np.where(swap[:, None], nb, na)
    n_hi = np.where(swap[:, None], na, nb)
    keys, inv = np.unique(lo * n + hi, return_inverse=True)
    inv = inv.ravel()
    both = np.concatenate([n_lo, n_hi], axis=1)                  # (k, 6)
    big = np.full((len(keys), 6), -np.inf)
    small = np.full((len(keys), 6), np.inf)
    np.maximum.at(big, inv, both)
    np.minimum.at(small, inv, both)
    spread = np.maximum(np.linalg.norm((big - small)[:, :3], axis=1), np.linalg.norm((big - small)[:, 3:], axis=1))
    return keys[spread > CREASE_NORMAL_TOLERANCE]


def loop_subdivide(mesh: geometry.Mesh, levels: int) -> Refined:
    """``mesh`` refined by ``levels`` of Loop subdivision and moved to the limit surface.

    See the module notes for the rules. Faces keep the input's winding (each face splits
    into its three corner triangles and the middle one). Returns :class:`Refined`.
    """
    if levels < 0:
        raise ValueError(f"levels must be >= 0 (got {levels})")
    P, F, index = weld(mesh.positions, mesh.faces)
    n = len(P)
    creases = _crease_keys(mesh, F, n)
    side = _sum_at(index, mesh.normals, n)             # the mesh's normals, summed per welded vertex
    F = F[(F[:, 0] != F[:, 1]) & (F[:, 1] != F[:, 2]) & (F[:, 0] != F[:, 2])]
    lin = P.copy()
    n_creases = 0
    for level in range(levels + 1):
        n = len(P)
        keys, inv, count, opposite = _edges(F, n)
        crease_edge = (count != 2) | np.isin(keys, creases)
        if level == 0:
            n_creases = int(crease_edge.sum())
        valence, nsum, ccount, csum = _vertex_rules(P, keys, crease_edge, n)
        faces_at = np.bincount(F.ravel(), minlength=n)
        corner = (ccount > 2) | ((faces_at == 1) & (ccount == 2))
        smooth, crease = ccount < 2, (ccount == 2) & ~corner
        beta = _beta(valence)[:, None]
        if level == levels:
            # ---- Limit positions ----
            chi = 1.0 / (3.0 / (8.0 * beta) + valence[:, None])
            limit = np.where(smooth[:, None], (1.0 - valence[:, None] * chi) * P + chi * nsum, P)
            limit = np.where(crease[:, None], (2.0 / 3.0) * P + csum / 6.0, limit)
            limit = np.where((valence == 0)[:, None] | corner[:, None], P, limit)
            P = limit
            break
        # ---- Edge points ----
        a, b = keys // n, keys % n
        opp_sum = _sum_at(inv, P[opposite], len(keys))
        edge_pt = np.where(crease_edge[:, None], 0.5 * (P[a] + P[b]), 0.375 * (P[a] + P[b]) + 0.125 * opp_sum)
        # ---- Vertex points ----
        vert = np.where(smooth[:, None], (1.0 - valence[:, None] * beta) * P + beta * nsum, P)
        vert = np.where(crease[:, None], 0.75 * P + 0.125 * csum, vert)
        vert = np.where((valence == 0)[:, None] | corner[:, None], P, vert)
        # ---- Topology: four triangles per face, winding kept ----
        nf = len(F)
        m01, m12, m20 = (n + inv[k * nf:(k + 1) * nf] for k in range(3))
        v0, v1, v2 = F[:, 0], F[:, 1], F[:, 2]
        F = np.concatenate([np.stack(t, axis=1) for t in
                            ((v0, m01, m20), (m01, v1, m12), (m20, m12, v2), (m01, m12, m20))])
        lin = np.concatenate([lin, 0.5 * (lin[a] + lin[b])])
        side = np.concatenate([side, 0.5 * (side[a] + side[b])])
        # Declared creases split in two; boundaries and non-manifold edges are found again.
        declared = np.isin(keys, creases)
        m = n + np.flatnonzero(declared)
        n2 = n + len(keys)
        ca, cb = a[declared], b[declared]
        creases = np.concatenate([np.minimum(ca, m) * n2 + np.maximum(ca, m),
                                  np.minimum(cb, m) * n2 + np.maximum(cb, m)])
        P = np.concatenate([vert, edge_pt])
    F = F.astype(np.int64)
    with np.errstate(invalid="ignore", divide="ignore"):
        N = geometry.vertex_normals(P, F, "angle")
    N[np.einsum("ij,ij->i", N, side) < 0.0] *= -1.0
    d = np.linalg.norm(P - lin, axis=1)
    return Refined(geometry.Mesh(P, N, F), levels, float(d.max()) if len(d) else 0.0,
                   float(np.sqrt(np.mean(d * d))) if len(d) else 0.0, n_creases)


def levels_for(mesh: geometry.Mesh, pixels_per_unit: float, target_px: float = TARGET_EDGE_PX,
               max_triangles: int = MAX_REFINED_TRIANGLES) -> int:
    """Subdivision levels that bring the longest edge of ``mesh`` to ``target_px`` pixels
    at ``pixels_per_unit`` (object units to pixels), at least 1, and at most as many as
    keep the refined mesh within ``max_triangles`` (0 when the mesh alone exceeds it)."""
    p = mesh.positions[mesh.faces]
    longest = float(np.linalg.norm(p - np.roll(p, 1, axis=1), axis=2).max()) if len(p) else 0.0
    want = math.ceil(math.log2(longest * pixels_per_unit / target_px)) if longest * pixels_per_unit > target_px else 1
    cap = 0
    while len(mesh.faces) * 4 ** (cap + 1) <= max_triangles:
        cap += 1
    return int(min(max(want, 1), cap))
