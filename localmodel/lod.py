"""Levels of detail for meshes: quadric simplification to a triangle count.

A ``mesh`` object's tessellation level is its triangle count. :func:`simplify` reduces a
mesh to about ``triangles`` triangles by edge collapses ordered by Garland and Heckbert's
quadric error metric, with one of two simplifiers (:data:`SIMPLIFIERS`; :func:`simplifier`
says which one is used):

- **fast-simplification** (PyPI ``fast-simplification``, PyVista's wrapper of S. Forstmann's
  Fast-Quadric-Mesh-Simplification), a dependency of shadecmp with wheels: the default. It
  moves each kept vertex to its quadric's optimum, so a level's vertices are new points near
  the original surface.
- **meshoptimizer** (``meshopt_simplify``, A. Kapoulkine; PyPI ``meshoptimizer``), the
  ``lod`` extra (``pip install "shadecmp[lod]"``; its binding is a source package, so the
  extra needs a C++ compiler): used whenever it is installed. Its collapses keep vertices
  where they are, so every vertex of a level is a vertex of the original and lies on it.

``SHADECMP_SIMPLIFIER`` (one of :data:`SIMPLIFIERS`) picks one explicitly; the report's
environment section and a study's task keys name the one used and its version
(:func:`simplifier_version`).

The vertex normals of the result are recomputed by the object's ``vertex_normals`` rule,
as they would be for a mesh file without normals. A scene asks for a level with the mesh
object's ``triangles`` field (:func:`with_detail`); the object's ``mesh`` is then the
simplified mesh and its ``mesh_data`` stays the original, which is what the references
refine (:mod:`reference.surfaces`), so that one reference serves every level.

Before simplifying, vertices at the same position are welded (a file that splits corners
by normal or texture coordinate has several vertices per position; a simplifier would
tear such a mesh apart at the splits), and so are vertices closer than
:data:`WELD_TOLERANCE` of the mesh's bounding-box diagonal (:func:`weld_near`): patches
evaluated one by one, as GLUT's teapot is, meet at positions that differ in the last bits,
a seam no image can show, at which a simplifier would otherwise stop. Collapses that would flip a triangle are
refused by both simplifiers; degenerate triangles left over are dropped. The face order and
each face's vertex order (winding, provoking vertex) are the simplifier's.

Results are deterministic (same mesh, count and simplifier, same triangles) and kept in a
small cache keyed by the mesh's content and the simplifier, so a sweep that revisits a level
does not simplify again.

What the ``lod`` extra gains (``python benchmarks/lod_simplifiers.py``, the same welded
meshes, the three simplifiers interleaved in one run; docs/scene-format.md has the table):
on the open GLUT teapot at 1 % of its triangles meshoptimizer's level is about 2× closer to
the original in mean and in largest distance; on a closed bumpy sphere fast-simplification's
levels are 1.25–1.7× closer in mean distance; meshoptimizer is 1.5–3× faster; both reach the
count and are deterministic.

References: M. Garland and P. S. Heckbert, "Surface Simplification Using Quadric Error
Metrics", SIGGRAPH 1997; A. Kapoulkine, meshoptimizer, https://github.com/zeux/meshoptimizer;
S. Forstmann, Fast-Quadric-Mesh-Simplification,
https://github.com/sp4cerat/Fast-Quadric-Mesh-Simplification.
"""

from __future__ import annotations

import hashlib
import importlib.metadata
import importlib.util
import os
import threading
from collections import OrderedDict

import numpy as np

from .geometry import Mesh, Weighting, vertex_normals

__all__ = ["SIMPLIFIERS", "MIN_TRIANGLES", "WELD_TOLERANCE", "simplifier", "simplifier_version",
           "available_simplifiers", "mesh_key", "weld", "weld_near", "simplify", "default_counts", "detail_objects",
           "detail", "with_detail"]

SIMPLIFIERS = ("meshoptimizer", "fast-simplification")
"""The quadric simplifiers :func:`simplify` can use (PyPI names), in order of preference:
meshoptimizer where the ``lod`` extra installed it, else fast-simplification."""

MIN_TRIANGLES = 4
"""Fewest triangles a level may ask for (a tetrahedron)."""

WELD_TOLERANCE = 1e-9
"""Vertices closer than this share of the mesh's bounding-box diagonal are one vertex for the
simplifier (a millionth of a pixel for a mesh a thousand pixels across)."""

TARGET_ERROR = 1.0
"""meshoptimizer's ``target_error`` (relative to the mesh's extent): 1 lets the triangle
count alone decide where simplification stops."""

AGGRESSIVENESS = 7.0
"""fast-simplification's ``agg`` (its default): how fast the collapse threshold grows over
its 100 passes; lower values stop above the count on open meshes."""

_MODULES = {"meshoptimizer": "meshoptimizer", "fast-simplification": "fast_simplification"}
_CACHE: OrderedDict = OrderedDict()
_CACHE_SIZE = 32
_FAST_LOCK = threading.Lock()        # fast-simplification keeps its mesh in module state


def available_simplifiers() -> list[str]:
    """The :data:`SIMPLIFIERS` installed here, in order of preference."""
    return [name for name in SIMPLIFIERS if importlib.util.find_spec(_MODULES[name]) is not None]


def simplifier() -> str:
    """The simplifier :func:`simplify` uses by default: ``SHADECMP_SIMPLIFIER`` if set, else the
    first of :func:`available_simplifiers` (meshoptimizer where installed).

    Raises ValueError for an unknown or uninstalled ``SHADECMP_SIMPLIFIER``, and
    ModuleNotFoundError when neither is installed."""
    chosen = os.environ.get("SHADECMP_SIMPLIFIER", "").strip()
    here = available_simplifiers()
    if chosen:
        if chosen not in SIMPLIFIERS:
            raise ValueError(f"SHADECMP_SIMPLIFIER: expected one of {', '.join(SIMPLIFIERS)}, found {chosen!r}")
        if chosen not in here:
            hint = ' (pip install "shadecmp[lod]")' if chosen == "meshoptimizer" else ""
            raise ValueError(f"SHADECMP_SIMPLIFIER={chosen}: {chosen} is not installed{hint}")
        return chosen
    if not here:
        raise ModuleNotFoundError("no mesh simplifier installed: expected fast-simplification "
                                  "(a dependency of shadecmp: pip install fast-simplification)")
    return here[0]


def simplifier_version(name: str | None = None) -> str:
    """``"NAME VERSION"`` of simplifier ``name`` (default: :func:`simplifier`), e.g.
    ``"fast-simplification 0.2.0"``, or why there is none."""
    try:
        name = name or simplifier()
        return f"{name} {importlib.metadata.version(name)}"
    except (ValueError, ModuleNotFoundError, importlib.metadata.PackageNotFoundError) as e:
        return f"none ({e})"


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


def weld_near(positions: np.ndarray, faces: np.ndarray,
              tolerance: float = WELD_TOLERANCE) -> tuple[np.ndarray, np.ndarray]:
    """:func:`weld`, then also merge vertices closer than ``tolerance`` × the bounding-box
    diagonal (chains of such pairs become one vertex). Each merged vertex keeps the position
    of its first-appearing member, so every position is one of the input's. Returns
    ``(positions, faces)``."""
    P, F, _ = weld(positions, faces)
    diagonal = float(np.linalg.norm(np.ptp(P, axis=0))) if len(P) else 0.0
    if len(P) < 2 or diagonal == 0.0:
        return P, F
    # scipy's spatial and graph modules take longer to import than the rest of localmodel
    # without Dr.Jit: loaded only when a mesh is simplified
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components
    from scipy.spatial import cKDTree

    pairs = cKDTree(P).query_pairs(tolerance * diagonal, output_type="ndarray")
    if not len(pairs):
        return P, F
    n = len(P)
    graph = coo_matrix((np.ones(len(pairs), np.int8), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
    count, label = connected_components(graph, directed=False)
    first = np.full(count, n)
    np.minimum.at(first, label, np.arange(n))            # each group's first vertex
    order = np.argsort(first, kind="stable")
    rank = np.empty_like(order)
    rank[order] = np.arange(count)
    return P[first[order]], rank[label][F]


def _meshoptimizer(P: np.ndarray, F: np.ndarray, triangles: int) -> tuple[np.ndarray, np.ndarray]:
    import meshoptimizer

    indices = np.ascontiguousarray(F.astype(np.uint32).ravel())
    out = np.zeros_like(indices)
    count = meshoptimizer.simplify(out, indices, np.ascontiguousarray(P, dtype=np.float32),
                                   target_index_count=3 * triangles, target_error=TARGET_ERROR)
    return P, out[:count].reshape(-1, 3).astype(np.int64)        # float64 original positions


def _fast_simplification(P: np.ndarray, F: np.ndarray, triangles: int) -> tuple[np.ndarray, np.ndarray]:
    import fast_simplification

    with _FAST_LOCK:
        v, f = fast_simplification.simplify(np.ascontiguousarray(P, dtype=np.float64), F.astype(np.int64),
                                            target_count=triangles, agg=AGGRESSIVENESS)
    return np.asarray(v, np.float64), np.asarray(f, np.int64)


_BACKENDS = {"meshoptimizer": _meshoptimizer, "fast-simplification": _fast_simplification}


def simplify(mesh: Mesh, triangles: int, weighting: Weighting = "average", using: str | None = None) -> Mesh:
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
    using : str, optional
        One of :data:`SIMPLIFIERS`; default :func:`simplifier`.

    Returns
    -------
    Mesh
        Welded (:func:`weld_near`); its normals by ``weighting``. With meshoptimizer its
        vertices are a subset of the input's (float64 positions kept); with
        fast-simplification they are moved to their quadrics' optima. Deterministic;
        cached by content and simplifier.
    """
    triangles = int(triangles)
    if triangles >= len(mesh.faces):
        return mesh
    if triangles < MIN_TRIANGLES:
        raise ValueError(f"triangles must be >= {MIN_TRIANGLES} (got {triangles})")
    using = using or simplifier()
    if using not in _BACKENDS:
        raise ValueError(f"simplifier: expected one of {', '.join(SIMPLIFIERS)}, found {using!r}")
    key = (mesh_key(mesh), triangles, weighting, using)
    if key in _CACHE:
        _CACHE.move_to_end(key)
        return _CACHE[key]
    P, F = _clean(*weld_near(mesh.positions, mesh.faces))
    if triangles < len(F):
        P, F = _clean(*_BACKENDS[using](P, F, triangles))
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
