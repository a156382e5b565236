"""Levels of detail for meshes: quadric simplification to a triangle count.

A ``mesh`` object's tessellation level is its triangle count. :func:`simplify` reduces a
mesh to about ``triangles`` triangles by edge collapses ordered by Garland and Heckbert's
quadric error metric, with meshoptimizer's ``meshopt_simplify`` (A. Kapoulkine; PyPI
``meshoptimizer``). Its collapses keep vertices where they are, so every vertex of a
simplified mesh is a vertex of the original and lies on it. The vertex normals of the result are recomputed by the object's ``vertex_normals`` rule,
as they would be for a mesh file without normals. A scene asks for a level with the mesh
object's ``triangles`` field (:func:`with_detail`); the object's ``mesh`` is then the
simplified mesh and its ``mesh_data`` stays the original, which is what the references
refine (:mod:`reference.surfaces`), so that one reference serves every level.

Before simplifying, vertices at the same position are welded (a file that splits corners
by normal or texture coordinate has several vertices per position; a simplifier would
tear such a mesh apart at the splits). Collapses that would flip a triangle are refused
by the simplifier; degenerate triangles left over are dropped. The face order and each
face's vertex order (winding, provoking vertex) are the simplifier's.

Results are deterministic (same mesh and count, same triangles) and kept in a small cache
keyed by the mesh's content, so a sweep that revisits a level does not simplify again.

Why meshoptimizer (``python benchmarks/lod_simplifiers.py`` compares it with
fast-simplification and pyfqmr, both wrappers of Fast-Quadric-Mesh-Simplification, on
the same welded meshes): on the open GLUT teapot it reaches 1 % of the triangles (1,022 for
1,024 asked) where the other two stop at 1,529 with a mean distance to the original 12×
larger (5.4e-2 against 4.3e-3 of the bounding radius); on a closed bumpy sphere the other two
are 1.6–1.7× closer in mean distance (they move vertices to the quadric optimum) and all
three reach the count; it is 2–3× faster; all three are deterministic.

References: M. Garland and P. S. Heckbert, "Surface Simplification Using Quadric Error
Metrics", SIGGRAPH 1997; A. Kapoulkine, meshoptimizer, https://github.com/zeux/meshoptimizer.
"""

from __future__ import annotations

import hashlib
from collections import OrderedDict

import numpy as np

from .geometry import Mesh, Weighting, vertex_normals

__all__ = ["SIMPLIFIER", "MIN_TRIANGLES", "mesh_key", "weld", "simplify", "default_counts", "detail_objects",
           "detail", "with_detail"]

SIMPLIFIER = "meshoptimizer"
"""The quadric simplifier used (its PyPI name)."""

MIN_TRIANGLES = 4
"""Fewest triangles a level may ask for (a tetrahedron)."""

TARGET_ERROR = 1.0
"""meshoptimizer's ``target_error`` (relative to the mesh's extent): 1 lets the triangle
count alone decide where simplification stops."""

_CACHE: OrderedDict = OrderedDict()
_CACHE_SIZE = 32


def mesh_key(mesh: Mesh) -> str:
    """SHA-256 of a mesh's positions, normals and faces (its content)."""
    key = mesh.__dict__.get("_content_key")
    if key is None:
        h = hashlib.sha256()
        for a in (mesh.positions, mesh.normals, mesh.faces):
            h.update(str(a.shape).encode())
            h.update(np.ascontiguousarray(a).tobytes())
        key = h.hexdigest()
        mesh.__dict__["_content_key"] = key           # meshes are immutable: hash once
    return key


def weld(positions: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Merge vertices with bit-identical positions.

    Returns ``(positions, faces, index)``: the unique positions (in order of first
    appearance), the faces re-indexed to them, and for each input vertex its welded index.
    """
    pos = np.ascontiguousarray(positions, dtype=np.float64)
    _, first, inverse = np.unique(pos.view(np.dtype((np.void, 24))).ravel(), return_index=True,
                                  return_inverse=True)
    order = np.argsort(first, kind="stable")          # keep first-appearance order
    rank = np.empty_like(order)
    rank[order] = np.arange(len(order))
    index = rank[inverse.ravel()]
    return pos[first[order]], index[faces], index


def _clean(positions: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Drop faces with a repeated index and vertices no face uses."""
    f = faces[(faces[:, 0] != faces[:, 1]) & (faces[:, 1] != faces[:, 2]) & (faces[:, 0] != faces[:, 2])]
    used, inv = np.unique(f.ravel(), return_inverse=True)
    return positions[used], inv.reshape(-1, 3).astype(np.int64)


def simplify(mesh: Mesh, triangles: int, weighting: Weighting = "average") -> Mesh:
    """``mesh`` simplified to about ``triangles`` triangles (object space, float64).

    Parameters
    ----------
    mesh : Mesh
    triangles : int
        Target triangle count, at least :data:`MIN_TRIANGLES` (or the mesh's own count:
        a mesh of fewer triangles is never simplified). At or above the mesh's own count
        the mesh is returned unchanged (its own normals kept). The result has
        at most this many triangles where the mesh's topology allows (it usually lands
        within 1 % below); where it does not (many separate pieces), as few as it can.
    weighting : "average" | "area" | "angle"
        The vertex-normal rule for the simplified mesh (:func:`~localmodel.geometry.vertex_normals`).

    Returns
    -------
    Mesh
        Welded; its vertices are a subset of the input's (float64 positions kept), its
        normals by ``weighting``. Deterministic; cached by content.
    """
    triangles = int(triangles)
    if triangles >= len(mesh.faces):
        return mesh
    if triangles < MIN_TRIANGLES:
        raise ValueError(f"triangles must be >= {MIN_TRIANGLES} (got {triangles})")
    key = (mesh_key(mesh), triangles, weighting)
    if key in _CACHE:
        _CACHE.move_to_end(key)
        return _CACHE[key]
    P, F, _ = weld(mesh.positions, mesh.faces)
    P, F = _clean(P, F)
    if triangles < len(F):
        import meshoptimizer

        indices = np.ascontiguousarray(F.astype(np.uint32).ravel())
        out = np.zeros_like(indices)
        count = meshoptimizer.simplify(out, indices, np.ascontiguousarray(P, dtype=np.float32),
                                       target_index_count=3 * triangles, target_error=TARGET_ERROR)
        P, F = _clean(P, out[:count].reshape(-1, 3).astype(np.int64))    # float64 original positions
    with np.errstate(over="ignore", invalid="ignore"):
        N = vertex_normals(P, F, weighting)
    out = Mesh(P, N, F)
    _CACHE[key] = out
    while len(_CACHE) > _CACHE_SIZE:
        _CACHE.popitem(last=False)
    return out


def default_counts(mesh: Mesh | int, levels: int = 9, smallest: float = 0.01) -> list[int]:
    """Log-spaced triangle counts from ``smallest`` (1 %) of the mesh's count (or of the
    count given) up to all of it: ``levels`` values, the last the full count, none below
    :data:`MIN_TRIANGLES` (duplicates after rounding removed)."""
    total = mesh if isinstance(mesh, (int, np.integer)) else len(mesh.faces)
    low = max(MIN_TRIANGLES, int(round(smallest * total)))
    if low >= total:
        return [total]
    counts = {int(round(x)) for x in np.geomspace(low, total, levels)}
    return sorted(counts | {total})


# ---- Scenes -----------------------------------------------------------------------------

def detail_objects(scene) -> list[int]:
    """Indices of the lit ``mesh`` objects: the objects a level-of-detail sweep simplifies
    (unlit markers keep their triangles)."""
    return [k for k, o in enumerate(scene.objects) if o.lit and o.shape == "mesh"]


def detail(scene, index: int) -> int:
    """The triangle count object ``index`` of ``scene`` is drawn with."""
    return len(scene.objects[index].mesh.faces)


def with_detail(scene, index: int | None, triangles: int):
    """The scene with mesh object ``index`` (None: every :func:`detail_objects`) simplified
    to ``triangles`` triangles (its ``triangles`` field; validated again).

    A field given as ``"$name"`` is changed through its parameter, as
    ``compare``'s ``with_tessellation`` does. ``triangles`` at or above an object's own
    count draws the original mesh.
    """
    doc = scene.document
    params = dict(scene.parameters)
    for k in (detail_objects(scene) if index is None else [index]):
        if scene.objects[k].shape != "mesh":
            raise ValueError(f"object {k} is a {scene.objects[k].shape}, not a mesh")
        obj = doc["objects"][k]
        value = obj.get("triangles")
        full = len(scene.objects[k].mesh_data.faces)
        n = min(int(triangles), full)
        if isinstance(value, str) and value.startswith("$"):
            params[value[1:]] = float(n)
        else:
            obj["triangles"] = n
    return scene.edited(doc, **params)
