"""Triangle geometry: GLUT's solids, PLY/OBJ meshes, inline arrays, vertex normals.

All positions and normals are in *object space* (before the modelview), float64.
Faces are int64 index triples in the order they are drawn; each face's *last* vertex is
its provoking vertex (``GL_LAST_VERTEX_CONVENTION``) and counter-clockwise seen from
outside is the front.

The GLUT solids follow freeglut 3's ``fg_geometry.c`` exactly: the same vertices, the
same triangle strips (turned into triangles with the strip's winding and provoking
vertex kept), with 32-bit indices instead of freeglut's wrapping 16-bit ones. Strip
triangles that repeat an index (the pole caps of the sphere) are dropped, as GL draws
nothing for them.

The disk and the cylinder take GLU's parameters (``gluDisk(q, 0, radius, slices, loops)``,
``gluCylinder(q, radius, radius, height, slices, stacks)``, normals ``GLU_OUTSIDE``, in
GLU's frame) but not GLU's vertex order; the rectangle has no GL counterpart. These three
and a subdivided cube are the shapes of Mitsuba scenes (:mod:`localmodel.scene.mitsuba`),
each with a tessellation argument that a sweep refines.
"""

from __future__ import annotations

import os
import warnings
from dataclasses import dataclass
from functools import lru_cache
from typing import Literal

import numpy as np

from . import teapot as teapot_data, wavefront
from .errors import SceneError

Weighting = Literal["average", "area", "angle"]


@dataclass(frozen=True, eq=False)
class Mesh:
    """An indexed triangle mesh in object space.

    Attributes
    ----------
    positions : (N, 3) float64
    normals : (N, 3) float64, vertex normals (unit for the GLUT solids)
    faces : (M, 3) int64, vertex indices; the last of each row is the provoking vertex
    """

    positions: np.ndarray
    normals: np.ndarray
    faces: np.ndarray

    def __post_init__(self):
        for a in (self.positions, self.normals, self.faces):
            a.setflags(write=False)

    @property
    def face_normals(self) -> np.ndarray:
        """(M, 3) unit geometric normals from the winding (zero for degenerate faces)."""
        p = self.positions[self.faces]
        n = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
        return _normalize_rows(n)


def _normalize_rows(v: np.ndarray) -> np.ndarray:
    length = np.linalg.norm(v, axis=1, keepdims=True)
    return np.divide(v, length, out=np.zeros_like(v), where=length > 0)


def _strips_to_triangles(strips: np.ndarray) -> np.ndarray:
    """Triangles of ``GL_TRIANGLE_STRIP`` index rows, in draw order.

    Triangle k of a strip is (s[k], s[k+1], s[k+2]) for even k and (s[k+1], s[k], s[k+2])
    for odd k (OpenGL 2.1 section 2.6.1): the winding alternates back and the provoking
    vertex s[k+2] stays last. Triangles with a repeated index are dropped.
    """
    n = strips.shape[1] - 2
    k = np.arange(n)
    a = np.where(k % 2 == 0, strips[:, k], strips[:, k + 1])
    b = np.where(k % 2 == 0, strips[:, k + 1], strips[:, k])
    c = strips[:, k + 2]
    tris = np.stack([a, b, c], axis=-1).reshape(-1, 3)
    keep = (tris[:, 0] != tris[:, 1]) & (tris[:, 1] != tris[:, 2]) & (tris[:, 0] != tris[:, 2])
    return tris[keep].astype(np.int64)


def _circle_table(n: int, half: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """freeglut's ``fghCircleTable``: sin/cos of |n|+1 angles, negative n runs clockwise."""
    size = abs(n)
    angle = (1 if half else 2) * np.pi / n
    t = angle * np.arange(size + 1)
    s, c = np.sin(t), np.cos(t)
    s[0], c[0] = 0.0, 1.0
    if half:
        s[size], c[size] = 0.0, -1.0
    else:
        s[size], c[size] = 0.0, 1.0
    return s, c


@lru_cache(maxsize=16)  # meshes are read-only: a sweep reuses them
def sphere(radius: float = 1.0, slices: int = 16, stacks: int = 16) -> Mesh:
    """``glutSolidSphere(radius, slices, stacks)``: poles on ±z, analytic unit normals.

    ``slices*(stacks-1)+2`` vertices, ``2*slices*(stacks-1)`` triangles.
    """
    if slices < 3 or stacks < 2:
        raise ValueError("sphere needs slices >= 3 and stacks >= 2")
    sint1, cost1 = _circle_table(-slices)
    sint2, cost2 = _circle_table(stacks, half=True)
    i = np.arange(1, stacks)[:, None]
    j = np.arange(slices)[None, :]
    ring = np.stack(
        [cost1[j] * sint2[i], sint1[j] * sint2[i], np.broadcast_to(cost2[i], (stacks - 1, slices))],
        axis=-1,
    ).reshape(-1, 3)
    normals = np.concatenate([[[0.0, 0.0, 1.0]], ring, [[0.0, 0.0, -1.0]]])
    n_vert = len(normals)
    strips = []
    jj = np.arange(slices)
    top = np.empty(2 * (slices + 1), np.int64)
    top[0:-2:2], top[1:-2:2], top[-2], top[-1] = jj + 1, 0, 1, 0
    strips.append(top)
    for s in range(stacks - 2):
        off = 1 + s * slices
        row = np.empty(2 * (slices + 1), np.int64)
        row[0:-2:2], row[1:-2:2] = off + jj + slices, off + jj
        row[-2], row[-1] = off + slices, off
        strips.append(row)
    off = 1 + (stacks - 2) * slices
    bottom = np.empty(2 * (slices + 1), np.int64)
    bottom[0:-2:2], bottom[1:-2:2], bottom[-2], bottom[-1] = n_vert - 1, off + jj, n_vert - 1, off
    strips.append(bottom)
    faces = _strips_to_triangles(np.stack(strips))
    return Mesh(normals * radius, normals.copy(), faces)


@lru_cache(maxsize=16)  # meshes are read-only: a sweep reuses them
def torus(inner: float = 0.3, outer: float = 0.6, sides: int = 16, rings: int = 16) -> Mesh:
    """``glutSolidTorus(inner, outer, sides, rings)``: axis z, tube radius ``inner``.

    ``sides*rings`` vertices, ``2*sides*rings`` triangles.
    """
    if sides < 3 or rings < 3:
        raise ValueError("torus needs sides >= 3 and rings >= 3")
    spsi, cpsi = _circle_table(rings)
    sphi, cphi = _circle_table(-sides)
    j = np.arange(rings)[:, None]
    i = np.arange(sides)[None, :]
    r = outer + cphi[i] * inner
    shape = (rings, sides)
    pos = np.stack([cpsi[j] * r, spsi[j] * r, np.broadcast_to(sphi[i] * inner, shape)], -1)
    nrm = np.stack([cpsi[j] * cphi[i], spsi[j] * cphi[i], np.broadcast_to(sphi[i], shape)], -1)
    strips = np.empty((sides, 2 * (rings + 1)), np.int64)
    for s in range(sides):
        ioff = -s if s == sides - 1 else 1
        offset = np.arange(rings) * sides + s
        strips[s, 0:-2:2], strips[s, 1:-2:2] = offset, offset + ioff
        strips[s, -2], strips[s, -1] = s, s + ioff
    return Mesh(pos.reshape(-1, 3), nrm.reshape(-1, 3), _strips_to_triangles(strips))


_CUBE_V = np.array(
    [[.5, .5, .5], [-.5, .5, .5], [-.5, -.5, .5], [.5, -.5, .5],
     [.5, -.5, -.5], [.5, .5, -.5], [-.5, .5, -.5], [-.5, -.5, -.5]]
)
_CUBE_N = np.array([[0, 0, 1], [1, 0, 0], [0, 1, 0], [-1, 0, 0], [0, -1, 0], [0, 0, -1]], float)
_CUBE_VI = np.array([[0, 1, 2, 3], [0, 3, 4, 5], [0, 5, 6, 1], [1, 6, 7, 2], [7, 4, 3, 2], [4, 7, 6, 5]])


@lru_cache(maxsize=16)  # meshes are read-only: a sweep reuses them
def cube(size: float = 1.0, divisions: int = 1) -> Mesh:
    """``glutSolidCube(size)``: 24 vertices with face normals, quads split (0,1,2), (0,2,3).

    ``divisions`` > 1 (not GLUT's) splits each face into a ``divisions`` × ``divisions``
    grid of such quads: 6·(divisions + 1)² vertices, 12·divisions² triangles, the face's
    corners 0, 1, 2, 3 at grid points (0, 0), (d, 0), (d, d), (0, d).
    """
    if divisions < 1:
        raise ValueError("cube needs divisions >= 1")
    if divisions == 1:
        pos = _CUBE_V[_CUBE_VI.reshape(-1)] * size
        nrm = np.repeat(_CUBE_N, 4, axis=0)
        base = 4 * np.arange(6)[:, None]
        faces = np.concatenate([base + [0, 1, 2], base + [0, 2, 3]], axis=1).reshape(-1, 3)
        return Mesh(pos, nrm, faces.astype(np.int64))
    corners = _CUBE_V[_CUBE_VI] * size                            # (6, 4, 3)
    t = np.arange(divisions + 1) / divisions
    u, v = np.meshgrid(t, t, indexing="ij")                         # u along corner 0 → 1, v along 0 → 3
    c0, c1, c3 = corners[:, None, None, 0], corners[:, None, None, 1], corners[:, None, None, 3]
    pos = c0 + u[None, ..., None] * (c1 - c0) + v[None, ..., None] * (c3 - c0)
    nrm = np.broadcast_to(_CUBE_N[:, None, None, :], pos.shape)
    quad = _grid_quads(divisions, divisions)
    per_face = (divisions + 1) ** 2
    faces = (np.arange(6)[:, None, None] * per_face + quad[None]).reshape(-1, 3)
    return Mesh(pos.reshape(-1, 3), nrm.reshape(-1, 3).copy(), faces.astype(np.int64))


def _grid_quads(nu: int, nv: int) -> np.ndarray:
    """Triangles of an (nu + 1) × (nv + 1) vertex grid (vertex i·(nv + 1) + j at (u_i, v_j)):
    each cell (i, j) → (a, b, c), (a, c, d) with a = (i, j), b = (i+1, j), c = (i+1, j+1),
    d = (i, j+1); counter-clockwise where u × v points to the front."""
    i, j = np.meshgrid(np.arange(nu), np.arange(nv), indexing="ij")
    a = (i * (nv + 1) + j).ravel()
    b, c, d = a + nv + 1, a + nv + 2, a + 1
    return np.stack([np.stack([a, b, c], 1), np.stack([a, c, d], 1)], 1).reshape(-1, 3).astype(np.int64)


@lru_cache(maxsize=16)  # meshes are read-only: a sweep reuses them
def rectangle(width: float = 1.0, height: float = 1.0, divisions: int = 1) -> Mesh:
    """A ``width`` × ``height`` rectangle centred at the origin in the z = 0 plane, front
    +z (Mitsuba's ``rectangle`` is ``rectangle(2, 2)``), as a ``divisions`` ×
    ``divisions`` grid of quads split (a, b, c), (a, c, d): (divisions + 1)² vertices with
    normal (0, 0, 1), 2·divisions² triangles."""
    if divisions < 1:
        raise ValueError("rectangle needs divisions >= 1")
    t = np.linspace(-0.5, 0.5, divisions + 1)
    x, y = np.meshgrid(t * width, t * height, indexing="ij")
    pos = np.stack([x, y, np.zeros_like(x)], axis=-1).reshape(-1, 3)
    nrm = np.broadcast_to([0.0, 0.0, 1.0], pos.shape).copy()
    return Mesh(pos, nrm, _grid_quads(divisions, divisions))


@lru_cache(maxsize=16)  # meshes are read-only: a sweep reuses them
def disk(radius: float = 1.0, slices: int = 16, loops: int = 1) -> Mesh:
    """``gluDisk(q, 0, radius, slices, loops)``'s surface: the disk x² + y² ≤ radius² in the
    z = 0 plane, front +z (Mitsuba's ``disk`` is ``disk(1)``).

    Vertex 0 is the centre; ring l = 1 … ``loops`` (radius·l/loops) has ``slices`` vertices
    at angles 2πj/slices counter-clockwise from +x. Triangles: the centre's fan (0, ring₁[j],
    ring₁[j+1]), then each band's quads split (inner j, outer j, outer j+1), (inner j, outer
    j+1, inner j+1). 1 + slices·loops vertices with normal (0, 0, 1), slices·(2·loops − 1)
    triangles.
    """
    if slices < 3 or loops < 1:
        raise ValueError("disk needs slices >= 3 and loops >= 1")
    theta = 2.0 * np.pi * np.arange(slices) / slices
    r = radius * np.arange(1, loops + 1) / loops
    ring = np.stack([r[:, None] * np.cos(theta), r[:, None] * np.sin(theta), np.zeros((loops, slices))], -1)
    pos = np.concatenate([[[0.0, 0.0, 0.0]], ring.reshape(-1, 3)])
    nrm = np.broadcast_to([0.0, 0.0, 1.0], pos.shape).copy()
    j = np.arange(slices)
    nxt = (j + 1) % slices
    tris = [np.stack([np.zeros(slices, np.int64), 1 + j, 1 + nxt], 1)]
    for band in range(loops - 1):
        inner, outer = 1 + band * slices, 1 + (band + 1) * slices
        tris.append(np.stack([inner + j, outer + j, outer + nxt], 1))
        tris.append(np.stack([inner + j, outer + nxt, inner + nxt], 1))
    return Mesh(pos, nrm, np.concatenate(tris).astype(np.int64))


@lru_cache(maxsize=16)  # meshes are read-only: a sweep reuses them
def cylinder(radius: float = 1.0, height: float = 1.0, slices: int = 16, stacks: int = 1) -> Mesh:
    """``gluCylinder(q, radius, radius, height, slices, stacks)``'s surface: the open tube
    x² + y² = radius², 0 ≤ z ≤ height, no caps, normals outward (Mitsuba's ``cylinder`` is
    ``cylinder(1, 1)``).

    Ring k = 0 … ``stacks`` (z = height·k/stacks) has ``slices`` vertices at angles
    2πj/slices counter-clockwise from +x, vertex k·slices + j, with normal (cos, sin, 0);
    each quad (k, j) → ((k, j), (k, j+1), (k+1, j+1)) and ((k, j), (k+1, j+1), (k+1, j)),
    counter-clockwise seen from outside. slices·(stacks + 1) vertices, 2·slices·stacks
    triangles.
    """
    if slices < 3 or stacks < 1:
        raise ValueError("cylinder needs slices >= 3 and stacks >= 1")
    theta = 2.0 * np.pi * np.arange(slices) / slices
    z = height * np.arange(stacks + 1) / stacks
    c, s = np.cos(theta), np.sin(theta)
    pos = np.stack([np.broadcast_to(radius * c, (stacks + 1, slices)), np.broadcast_to(radius * s, (stacks + 1, slices)),
                    np.broadcast_to(z[:, None], (stacks + 1, slices))], -1).reshape(-1, 3)
    nrm = np.broadcast_to(np.stack([c, s, np.zeros(slices)], -1), (stacks + 1, slices, 3)).reshape(-1, 3).copy()
    k, j = np.meshgrid(np.arange(stacks), np.arange(slices), indexing="ij")
    a = (k * slices + j).ravel()
    b = (k * slices + (j + 1) % slices).ravel()
    c_, d = b + slices, a + slices
    faces = np.stack([np.stack([a, b, c_], 1), np.stack([a, c_, d], 1)], 1).reshape(-1, 3)
    return Mesh(pos, nrm, faces.astype(np.int64))


@lru_cache(maxsize=16)  # meshes are read-only: a sweep reuses them
def teapot(size: float = 1.0, grid: int = teapot_data.GLUT_GRID) -> Mesh:
    """``glutSolidTeapot(size)`` as freeglut 3 builds it (``fg_teapot.c``, ``fghTeaset``).

    Each of the 32 Bézier patches of :mod:`localmodel.teapot` (freeglut's order, y up,
    spout towards +x) is evaluated on a ``grid`` × ``grid`` lattice, vertex ``i·grid + j``
    at u = i/(grid − 1), v = j/(grid − 1); each lattice square (i, j) becomes freeglut's two
    triangles (a, b, b+1) and (a, b+1, a+1) with a = i·grid + j, b = a + grid, so that the
    provoking (last) vertex is freeglut's. ``grid`` = 8 is freeglut's ``GLUT_SOLID_N_SUBDIV``
    (``glutSolidTeapot`` has no grid argument; other values are the same construction,
    finer or coarser). Patches are not welded: 32·grid² vertices, 64·(grid − 1)² triangles.

    Normals are freeglut's: S_v × S_u normalised (outward), with row 0 of the lid's top
    set to (0, 1, 0) and row 0 of the bottom to (0, −1, 0) (``normalFix``). The triangles
    wind **clockwise seen from outside**, as freeglut's do (its documented bug): front
    faces in GL's sense are the inside, which matters only to two-sided lighting.
    Positions in scene units; 32-bit indices where freeglut's are 16-bit.
    """
    if grid < 2:
        raise ValueError("teapot needs grid >= 2")
    t = np.arange(grid, dtype=np.float64) / (grid - 1)
    S, Su, Sv = (a.reshape(-1, 3) for a in teapot_data.evaluate_grid(teapot_data.patches(size), t))
    patch, u, _ = teapot_data.grid_parameters(grid)
    with np.errstate(invalid="ignore", divide="ignore"):
        n = np.cross(Sv, Su)                      # freeglut: tan1 (d/dv) x tan2 (d/du)
        n /= np.linalg.norm(n, axis=1, keepdims=True)
    for p, fixed in teapot_data.FIXED_NORMALS.items():
        rows = np.isin(patch, [k for k, q in enumerate(teapot_data.PATCH_INPUT) if q == p]) & (u == 0.0)
        n[rows] = fixed
    return Mesh(S, n, teapot_faces(grid))


def teapot_faces(grid: int) -> np.ndarray:
    """freeglut's teapot triangles for a ``grid`` × ``grid`` lattice per patch: (64·(grid − 1)², 3)
    int64, square (i, j) of patch p giving (a, b, b+1), (a, b+1, a+1), a = p·grid² + i·grid + j,
    b = a + grid (clockwise seen from outside)."""
    i, j = np.meshgrid(np.arange(grid - 1), np.arange(grid - 1), indexing="ij")
    a = (i * grid + j).ravel()
    b = a + grid
    quad = np.stack([np.stack([a, b, b + 1], 1), np.stack([a, b + 1, a + 1], 1)], 1).reshape(-1, 3)
    faces = (np.arange(teapot_data.PATCH_COUNT)[:, None, None] * grid * grid + quad[None]).reshape(-1, 3)
    return faces.astype(np.int64)


# ---- Vertex normals --------------------------------------------------------------------

def vertex_normals(positions: np.ndarray, faces: np.ndarray, weighting: Weighting = "average") -> np.ndarray:
    """Vertex normals from the adjacent faces.

    ``"average"``: the seed's n = (n1 + ... + nk) / |n1 + ... + nk| over unit face normals;
    ``"area"``: unnormalised cross products (area-weighted); ``"angle"``: unit face normals
    weighted by the corner angle (Thürmer and Wüthrich 1998). Degenerate faces add
    nothing; a vertex whose normals cancel gets (0, 0, 0).
    """
    p = positions[faces]
    cross = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
    if weighting == "area":
        w = np.repeat(cross[:, None, :], 3, axis=1)
    else:
        unit = _normalize_rows(cross)
        if weighting == "average":
            w = np.repeat(unit[:, None, :], 3, axis=1)
        elif weighting == "angle":
            e1 = np.roll(p, -1, axis=1) - p
            e2 = np.roll(p, 1, axis=1) - p
            cosang = np.einsum("fki,fki->fk", _normalize_rows(e1.reshape(-1, 3)).reshape(e1.shape),
                               _normalize_rows(e2.reshape(-1, 3)).reshape(e2.shape))
            w = unit[:, None, :] * np.arccos(np.clip(cosang, -1.0, 1.0))[..., None]
        else:
            raise ValueError(f"unknown weighting {weighting!r}")
    idx, w = faces.reshape(-1), w.reshape(-1, 3)
    acc = np.stack([np.bincount(idx, weights=w[:, c], minlength=len(positions)) for c in range(3)], axis=1)
    return _normalize_rows(acc)


# ---- Files and arrays ------------------------------------------------------------------

def from_arrays(positions, faces, normals=None, weighting: Weighting = "average",
                source: str = "<dict>", field: str = "mesh") -> Mesh:
    """A mesh from inline arrays, validated: finite values, indices in range."""
    try:
        pos = np.asarray(positions, dtype=np.float64)
        fac = np.asarray(faces)
    except (TypeError, ValueError) as e:
        raise SceneError(source, field, f"positions and faces must be numeric arrays ({e})") from None
    if pos.ndim != 2 or pos.shape[1] != 3 or len(pos) == 0:
        raise SceneError(source, f"{field}.positions", f"must be a non-empty list of [x, y, z] (got shape {pos.shape})")
    if fac.ndim != 2 or fac.shape[1] != 3 or len(fac) == 0:
        raise SceneError(source, f"{field}.faces", f"must be a non-empty list of [i, j, k] (got shape {fac.shape})")
    if not np.issubdtype(fac.dtype, np.integer):
        if not np.issubdtype(fac.dtype, np.number) or not np.all(np.mod(fac, 1) == 0):
            raise SceneError(source, f"{field}.faces", "indices must be integers")
    fac = fac.astype(np.int64)
    if not np.all(np.isfinite(pos)):
        bad = int(np.argwhere(~np.isfinite(pos))[0, 0])
        raise SceneError(source, f"{field}.positions[{bad}]", "must be finite (found NaN or Inf)")
    if fac.min() < 0 or fac.max() >= len(pos):
        bad = int(np.argwhere((fac < 0) | (fac >= len(pos)))[0, 0])
        raise SceneError(source, f"{field}.faces[{bad}]",
                         f"indices must be in [0, {len(pos) - 1}] (got {fac[bad].tolist()})")
    if normals is None:
        with np.errstate(over="ignore", invalid="ignore"):
            nrm = vertex_normals(pos, fac, weighting)
        nrm[~np.isfinite(nrm).all(axis=1)] = 0.0     # cross products beyond float64's range
    else:
        try:
            nrm = np.asarray(normals, dtype=np.float64)
        except (TypeError, ValueError) as e:
            raise SceneError(source, f"{field}.normals", f"must be a numeric array of [nx, ny, nz] ({e})") from None
        if nrm.shape != pos.shape:
            raise SceneError(source, f"{field}.normals", f"must have one [nx, ny, nz] per position (got shape {nrm.shape}, expected {pos.shape})")
        if not np.all(np.isfinite(nrm)):
            raise SceneError(source, f"{field}.normals", "must be finite (found NaN or Inf)")
    return Mesh(pos, nrm, fac)


def load_mesh(path: str, weighting: Weighting = "average", source: str | None = None,
              field: str = "mesh", part: int | None = None) -> Mesh:
    """Read a PLY (ASCII or binary, via ``plyfile``) or OBJ file (via
    :mod:`localmodel.wavefront`: tinyobjloader, numbers in float64).

    Polygons with more than three vertices are split into a fan (v0, vi, vi+1), so the
    provoking vertex of each piece is its last. OBJ corners with different normals at one
    position become separate vertices. Missing normals are computed with ``weighting``
    (for an OBJ over the whole file, so that they are continuous across its materials).
    ``part``: an OBJ's faces of one material only (an index into
    :attr:`localmodel.wavefront.ObjFile.parts`), their vertices those the faces use.
    """
    src = source or path
    if not os.path.isfile(path):
        raise SceneError(src, f"{field}.path", f"mesh file not found: {path}")
    ext = os.path.splitext(path)[1].lower()
    if ext not in (".ply", ".obj"):
        raise SceneError(src, f"{field}.path", f"must end in .ply or .obj (got {ext or 'no extension'})")
    if ext == ".obj":
        return _load_obj(path, weighting, src, field, part)
    try:
        # a parser's warning (a value that overflows its type, an empty element) is an error here
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            pos, nrm, polys = _read_ply(path)
        if isinstance(polys, np.ndarray):                  # (n, k): every polygon has k vertices
            if polys.shape[1] < 3:
                raise SceneError(src, f"{field}.path", f"malformed mesh file {path}: a face has {polys.shape[1]} vertices")
            fan = [polys[:, [0, k, k + 1]] for k in range(1, polys.shape[1] - 1)]
            faces = np.stack(fan, axis=1).reshape(-1, 3)
        else:
            faces = []
            for poly in polys:
                if len(poly) < 3:
                    raise SceneError(src, f"{field}.path", f"malformed mesh file {path}: a face has {len(poly)} vertices")
                for k in range(1, len(poly) - 1):
                    faces.append((poly[0], poly[k], poly[k + 1]))
            faces = np.array(faces, dtype=np.int64)
    except SceneError:
        raise
    except Exception as e:  # noqa: BLE001 - any parser failure is a malformed file
        raise SceneError(src, f"{field}.path", f"malformed mesh file {path}: {type(e).__name__}: {e}") from None
    return _checked_mesh(path, pos, faces, nrm, weighting, src, field)


def _checked_mesh(path, pos, faces, nrm, weighting, src, field) -> Mesh:
    if not len(faces):
        raise SceneError(src, f"{field}.path", f"mesh file {path} has no faces")
    try:
        return from_arrays(pos, faces, nrm, weighting, source=src, field=field)
    except SceneError as e:  # name the mesh file: the scene has no inline positions/faces here
        sub = e.field[len(field) + 1:] if e.field.startswith(f"{field}.") else e.field
        raise SceneError(src, f"{field}.path", f"malformed mesh file {path}: {sub}: {e.rule}") from None


def _load_obj(path: str, weighting: Weighting, src: str, field: str, part: int | None) -> Mesh:
    try:
        obj = wavefront.read_obj(path)
    except wavefront.ObjSyntaxError as e:
        where = f"{e.where}: " if e.where else ""
        raise SceneError(src, f"{field}.path", f"malformed mesh file {path}: {where}{e.rule}") from None
    if part is not None and not 0 <= part < len(obj.parts):
        raise SceneError(src, f"{field}.path", f"{path} has {len(obj.parts)} material parts (asked for part {part})")
    key = (id(obj), weighting, part)
    if _OBJ_MESHES.get(key, (None,))[0] is obj:
        return _OBJ_MESHES[key][1]
    pos, nrm, faces, vertex = obj.part_triangles(part)
    if part is not None and nrm is None and len(faces):
        p0, _, f0, _ = obj.part_triangles(None)
        nrm = _checked_mesh(path, p0, f0, None, weighting, src, field).normals[vertex]
    mesh = _checked_mesh(path, pos, faces, nrm, weighting, src, field)
    _OBJ_MESHES[key] = (obj, mesh)          # the file read keeps its id alive
    while len(_OBJ_MESHES) > 32:
        _OBJ_MESHES.pop(next(iter(_OBJ_MESHES)))
    return mesh


_OBJ_MESHES: dict = {}
"""The meshes last made from OBJ files read (:func:`localmodel.wavefront.read_obj` keeps the
files): a scene of several materials, validated again at each level of a sweep, reads its
file once."""


_PLY_SIZES = {"char": 1, "uchar": 1, "int8": 1, "uint8": 1, "short": 2, "ushort": 2, "int16": 2, "uint16": 2,
              "int": 4, "uint": 4, "int32": 4, "uint32": 4, "float": 4, "float32": 4, "double": 8, "float64": 8}


def _check_ply_header(path: str) -> None:
    """Refuse element counts the file is too short to hold, before anything is allocated.

    Each row takes at least 2 bytes per property in ASCII ("0 ") and its scalar sizes in
    binary (a list at least its count's size).
    """
    size = os.path.getsize(path)
    with open(path, "rb") as fh:
        head = fh.read(65536)
    end = head.find(b"end_header")
    if not head.startswith(b"ply") or end < 0:
        return                       # plyfile says what is wrong
    lines = head[:end].decode("ascii", "replace").splitlines()
    ascii_ = any(line.split()[:2] == ["format", "ascii"] for line in lines if line.strip())
    need, count, name, row = 0, 0, None, 0

    def close():
        nonlocal need
        if name is not None:
            need += count * max(row, 1)
            if need > size:
                raise ValueError(f"element {name!r} declares {count} rows, more than the file's {size} bytes can hold")

    for line in lines:
        words = line.split()
        if words[:1] == ["element"] and len(words) >= 3:
            close()
            name, row = words[1], 0
            count = int(words[2])
        elif words[:1] == ["property"] and len(words) >= 3:
            if words[1] == "list":
                row += 2 if ascii_ else _PLY_SIZES.get(words[2], 1)
            else:
                row += 2 if ascii_ else _PLY_SIZES.get(words[1], 1)
    close()


def _read_ply(path: str):
    import plyfile

    _check_ply_header(path)
    try:    # triangles only (the common case): plyfile maps the faces as one array
        ply = plyfile.PlyData.read(path, known_list_len={"face": {"vertex_indices": 3, "vertex_index": 3}})
    except plyfile.PlyParseError:
        ply = plyfile.PlyData.read(path)
    v = ply["vertex"].data
    pos = np.stack([v["x"], v["y"], v["z"]], axis=1).astype(np.float64)   # copies out of a memory map
    names = v.dtype.names
    nrm = None
    if all(k in names for k in ("nx", "ny", "nz")):
        nrm = np.stack([v["nx"], v["ny"], v["nz"]], axis=1).astype(np.float64)
    f = ply["face"].data
    key = "vertex_indices" if "vertex_indices" in f.dtype.names else "vertex_index"
    rows = f[key]
    if rows.dtype != object and rows.ndim == 2:                # mapped with a known length
        return pos, nrm, np.array(rows, dtype=np.int64)
    return pos, nrm, [list(map(int, row)) for row in rows]
