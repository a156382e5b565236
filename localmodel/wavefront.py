"""Wavefront OBJ and MTL files as data: faces grouped by material, corners with their own
normal indices, and the MTL's statements with their line numbers.

Who reads what:

- **tinyobjloader** (PyPI ``tinyobjloader``, the reader of T. Fujita's ``tiny_obj_loader.h``)
  reads the OBJ's structure: faces and their corners, each corner's own vertex and normal
  index (relative indices ``f -3 -2 -1`` resolved against the vertices read *so far*, as
  the format says), polygons, ``usemtl`` per face, groups and objects;
- **numpy** (``np.fromstring``, correctly rounded) reads the numbers of the ``v`` and ``vn``
  lines in float64: tinyobjloader's own number parser reads ``0.3`` as
  0.30000000000000004 and ``nan``, ``x`` or ``1.#IND`` as 0 without a word;
- the MTL file's statements are read here (:func:`read_mtl`), line by line, so that a
  malformed one is named by its line, and because tinyobjloader's Python binding does not
  give ``Ke`` (emission).

Why not trimesh (``python benchmarks/obj_readers.py`` runs the cases): trimesh resolves a
relative index against the *last* vertex of the file, so the Cornell box's light, red
and green walls all become its tall block; it crashes on relative normal indices
(``f -1//-1 ...`` with ``maintain_order``) and reads ``f 0 1 2`` or ``f 1//1 2 3`` as
other faces. tinyobjloader reads all of them right and refuses ``f 0 1 2`` with its line.

Everything malformed raises :class:`ObjSyntaxError` with the file, the line (where there
is one) and the rule; callers turn it into their :class:`~localmodel.errors.SceneError`.
Positions and normals are in the file's own (object) space, float64.
"""

from __future__ import annotations

import os
import re
import warnings
from collections import OrderedDict
from dataclasses import dataclass, field

import numpy as np

__all__ = ["ObjSyntaxError", "ObjFile", "MtlMaterial", "read_obj", "read_mtl", "mtllib_files"]

MAX_INDEX = 2 ** 31 - 1
"""Largest OBJ index read (tinyobjloader's indices are 32-bit ints)."""


class ObjSyntaxError(ValueError):
    """A malformed OBJ or MTL file: ``path``, ``line`` (1-based, or None) and ``rule``."""

    def __init__(self, path: str, line: int | None, rule: str):
        self.path, self.line, self.rule = path, line, rule
        super().__init__(f"{path}: line {line}: {rule}" if line else f"{path}: {rule}")

    @property
    def where(self) -> str:
        return f"line {self.line}" if self.line else ""


# ---- The MTL file ---------------------------------------------------------------------------

@dataclass(frozen=True)
class MtlMaterial:
    """One ``newmtl`` of an MTL file: its statements as read (``values``: key → numbers),
    the texture statements (``maps``: key → file name, relative to the MTL's folder), the
    statements shadecmp does not use (``ignored``), and where it is (``path``, ``line``)."""

    name: str
    path: str
    line: int
    values: dict = field(default_factory=dict)
    maps: dict = field(default_factory=dict)
    ignored: tuple = ()


_COLOUR_KEYS = ("Ka", "Kd", "Ks", "Ke", "Tf")
_SCALAR_KEYS = ("Ns", "Ni", "d", "Tr", "sharpness", "Pr", "Pm", "Ps", "Pc", "Pcr", "aniso", "anisor")
_MAP_KEYS = ("map_Ka", "map_Kd", "map_Ks", "map_Ke", "map_Ns", "map_d", "map_bump", "bump", "disp", "decal",
             "refl", "norm", "map_Pr", "map_Pm", "map_Ps")
_NUMBER = re.compile(r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?")


def _numbers(path: str, line: int, key: str, words: list[str], counts: tuple[int, ...]) -> tuple[float, ...]:
    if len(words) not in counts or not all(_NUMBER.fullmatch(w) for w in words):
        want = " or ".join(str(c) for c in counts)
        raise ObjSyntaxError(path, line, f"'{key}' needs {want} finite number{'s' if max(counts) > 1 else ''} "
                                         f"(got {' '.join(words)!r})")
    return tuple(float(w) for w in words)


def read_mtl(path: str) -> dict[str, MtlMaterial]:
    """The materials of the MTL file at ``path``, by name (the first ``newmtl`` of a name
    wins), every statement shadecmp uses checked.

    ``Ka``, ``Kd``, ``Ks``, ``Ke``, ``Tf``: one number (grey) or three (linear RGB);
    ``Ns``, ``d``, ``Tr``, ``Ni`` and the PBR extension's scalars: one number; ``illum``: an
    integer in [0, 10]; texture statements: options, then a file name. ``d -halo`` is read
    as ``d``. Statements before the first ``newmtl`` and unknown ones are ignored (as
    tinyobjloader does). Raises :class:`ObjSyntaxError` naming the line.
    """
    try:
        with open(path, "rb") as fh:
            text = fh.read().decode("utf-8", errors="replace")
    except OSError as e:
        raise ObjSyntaxError(path, None, f"cannot be read ({e.strerror})") from None
    out: dict[str, MtlMaterial] = {}
    cur = None
    for n, raw in enumerate(text.splitlines(), 1):
        words = raw.split()
        if not words or words[0].startswith("#"):
            continue
        key, args = words[0], words[1:]
        if key == "newmtl":
            name = raw.strip()[len("newmtl"):].strip()
            if not name:
                raise ObjSyntaxError(path, n, "'newmtl' needs a material name")
            cur = None if name in out else MtlMaterial(name=name, path=path, line=n)
            if cur is not None:
                out[name] = cur
            continue
        if cur is None:
            continue
        if key in _COLOUR_KEYS:
            if args[:1] in (["spectral"], ["xyz"]):
                object.__setattr__(cur, "ignored", cur.ignored + ((key, n),))
                continue
            v = _numbers(path, n, key, args, (1, 3))
            cur.values[key] = v * 3 if len(v) == 1 else v
        elif key in _SCALAR_KEYS:
            if key == "d" and args[:1] == ["-halo"]:
                args = args[1:]
            cur.values[key] = _numbers(path, n, key, args, (1,))[0]
        elif key == "illum":
            if len(args) != 1 or not re.fullmatch(r"\d+", args[0]) or int(args[0]) > 10:
                raise ObjSyntaxError(path, n, f"'illum' needs one integer in [0, 10] (got {' '.join(args)!r})")
            cur.values[key] = int(args[0])
        elif key in _MAP_KEYS or key.startswith("map_"):
            if not args:
                raise ObjSyntaxError(path, n, f"'{key}' needs a file name")
            cur.maps[key] = args[-1]
        else:
            object.__setattr__(cur, "ignored", cur.ignored + ((key, n),))
    return out


def mtllib_files(text: str, folder: str) -> tuple[list[str], list[str]]:
    """``(found, missing)``: the absolute paths of the MTL files the OBJ text's ``mtllib``
    statements name (several per statement, a backslash before a space escaping it; a
    name with spaces that exists as a whole is one file), those that exist and those
    that do not."""
    found, missing = [], []
    for m in re.finditer(r"(?m)^[ \t]*mtllib[ \t]+(.*?)[ \t\r]*$", text):
        rest = m.group(1)
        whole = os.path.join(folder, rest.replace("\\ ", " "))
        names = [whole] if os.path.isfile(whole) else [
            os.path.join(folder, w.replace("\\ ", " ")) for w in re.split(r"(?<!\\)[ \t]+", rest) if w]
        for p in names:
            (found if os.path.isfile(p) else missing).append(p)
    return list(dict.fromkeys(found)), list(dict.fromkeys(missing))


# ---- The OBJ file ---------------------------------------------------------------------------

@dataclass(frozen=True, eq=False)
class ObjFile:
    """An OBJ file as read.

    Attributes
    ----------
    path : str
    positions : (V, 3) float64
        The ``v`` lines (x, y, z; a w or vertex colours dropped).
    normals : (N, 3) float64
        The ``vn`` lines, as given (not normalised).
    corners, corner_normals : (C,) int64
        Each polygon corner's vertex index and normal index (-1: none), 0-based.
    face_sizes : (F,) int64
        Corners per polygon, in file order.
    face_parts : (F,) int64
        Each polygon's index into ``parts``.
    parts : tuple of (str or None)
        The material each part's faces name (``usemtl``), in order of first use; None
        for faces that name no material the MTL files define.
    materials : dict
        name → :class:`MtlMaterial`, from ``mtl_files``.
    mtl_files, mtl_missing : tuple of str
        The MTL files read, and those named but not found.
    notes : tuple of str
        What a user should know about how the file was read.
    """

    path: str
    positions: np.ndarray
    normals: np.ndarray
    corners: np.ndarray
    corner_normals: np.ndarray
    face_sizes: np.ndarray
    face_parts: np.ndarray
    parts: tuple
    materials: dict
    mtl_files: tuple
    mtl_missing: tuple
    notes: tuple

    @property
    def has_normals(self) -> bool:
        """Every corner names a normal (else the normals are computed for the whole file)."""
        return len(self.corner_normals) > 0 and bool(np.all(self.corner_normals >= 0))

    def part_triangles(self, part: int | None = None):
        """The triangles of one part (None: all), ``(positions, normals, faces, vertex)``.

        Polygons become fans (v0, vk, vk+1), so each piece's provoking (last) vertex is
        its own last corner. With normals (:attr:`has_normals`) each distinct (vertex,
        normal) pair of the part's corners is one vertex, in order of first use;
        ``vertex`` is then None. Without, ``normals`` is None, the vertices are the
        file's (part=None: all of them; a part: those its faces use, in order of first
        use) and ``vertex`` their indices in the file (for normals computed over the
        whole file).
        """
        starts = np.cumsum(self.face_sizes) - self.face_sizes
        sel = np.arange(len(self.face_sizes)) if part is None else np.flatnonzero(self.face_parts == part)
        sizes, begin = self.face_sizes[sel], starts[sel]
        pieces = sizes - 2
        face = np.repeat(np.arange(len(sel)), pieces)
        k = np.arange(len(face)) - np.repeat(np.cumsum(pieces) - pieces, pieces) + 1
        b = begin[face]
        tri = np.stack([b, b + k, b + k + 1], axis=1)             # corner numbers
        if self.has_normals:
            pairs = np.stack([self.corners[tri.ravel()], self.corner_normals[tri.ravel()]], axis=1)
            keys, first, inverse = np.unique(pairs, axis=0, return_index=True, return_inverse=True)
            order = np.argsort(first, kind="stable")
            rank = np.empty_like(order)
            rank[order] = np.arange(len(order))
            keys = keys[order]
            return (self.positions[keys[:, 0]], self.normals[keys[:, 1]],
                    rank[inverse.ravel()].reshape(-1, 3), None)
        v = self.corners[tri]
        if part is None:
            return self.positions, None, v, np.arange(len(self.positions))
        used, first, inverse = np.unique(v.ravel(), return_index=True, return_inverse=True)
        order = np.argsort(first, kind="stable")
        rank = np.empty_like(order)
        rank[order] = np.arange(len(order))
        return self.positions[used[order]], None, rank[inverse.ravel()].reshape(-1, 3), used[order]


_CACHE: OrderedDict = OrderedDict()
_CACHE_SIZE = 4


def read_obj(path: str) -> ObjFile:
    """Read the OBJ file at ``path`` and its MTL files (kept: the last few files read, by
    path, size and modification time). Raises :class:`ObjSyntaxError`."""
    path = os.path.abspath(path)
    try:
        st = os.stat(path)
    except OSError as e:
        raise ObjSyntaxError(path, None, f"cannot be read ({e.strerror})") from None
    key = (path, st.st_size, st.st_mtime_ns)
    if key in _CACHE:
        _CACHE.move_to_end(key)
        return _CACHE[key]
    obj = _read(path)
    _CACHE[key] = obj
    while len(_CACHE) > _CACHE_SIZE:
        _CACHE.popitem(last=False)
    return obj


_STRICT = {
    "v": (re.compile(rf"{_NUMBER.pattern}(?:[ \t]+{_NUMBER.pattern}){{2,6}}"),
          "a vertex needs 3 finite numbers x y z (a w, or r g b, may follow)"),
    "vn": (re.compile(rf"{_NUMBER.pattern}(?:[ \t]+{_NUMBER.pattern}){{2}}"), "a normal needs 3 finite numbers"),
    "f": (re.compile(r"(?:-?\d{1,10}(?:/(?:-?\d{1,10})?(?:/-?\d{1,10})?)?(?:[ \t]+|$)){3,}"),
          "a face needs 3 or more corners v, v/vt, v//vn or v/vt/vn (nonzero integers)"),
}


def _first_bad_line(path: str, lines: list[str]) -> None:
    """The slow, exact check: raise for the first ``v``, ``vn`` or ``f`` line that breaks
    the format's grammar (run only when the fast checks found something wrong)."""
    for n, raw in enumerate(lines, 1):
        line = raw.split("#", 1)[0].strip()
        head, _, rest = line.partition(" ")
        if head in _STRICT:
            pattern, rule = _STRICT[head]
            if not pattern.fullmatch(rest.strip()):
                raise ObjSyntaxError(path, n, f"{rule} (got {raw.strip()[:80]!r})")
            if head == "f" and any(x and int(x) == 0 for w in rest.split() for x in w.split("/")):
                raise ObjSyntaxError(path, n, f"OBJ indices start at 1; 0 is not an index (got {raw.strip()[:80]!r})")


def _payloads(lines: list[str], key: str) -> list[str]:
    prefix = key + " "
    n = len(prefix)
    return [s[n:] for s in lines if s.startswith(prefix)]


def _floats(path: str, lines: list[str], key: str, width: int) -> np.ndarray:
    """The numbers of every ``key`` line, (count, 3) float64, the first 3 of each line;
    any line that is not ``width`` finite numbers (or, for ``v``, 3 to 7) sends the check
    to :func:`_first_bad_line`."""
    rows = _payloads(lines, key)
    if not rows:
        return np.zeros((0, 3))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        try:
            flat = np.fromstring(" ".join(rows), sep=" ")
        except (ValueError, DeprecationWarning):
            flat = None
    if flat is not None and flat.size == width * len(rows) and np.all(np.isfinite(flat)):
        return flat.reshape(-1, width)
    _first_bad_line(path, lines)
    out = np.empty((len(rows), 3))                      # every line good: some have a w or colours
    for i, r in enumerate(rows):
        out[i] = [float(x) for x in r.split("#", 1)[0].split()[:3]]
    if not np.all(np.isfinite(out)):
        _first_bad_line(path, lines)
        raise ObjSyntaxError(path, None, f"'{key}' values must be finite")
    return out


def _read(path: str) -> ObjFile:
    import tinyobjloader

    try:
        with open(path, "rb") as fh:
            text = fh.read().decode("utf-8", errors="replace")
    except OSError as e:
        raise ObjSyntaxError(path, None, f"cannot be read ({e.strerror})") from None
    if "\0" in text:
        raise ObjSyntaxError(path, None, "is not a text file (it holds NUL bytes)")
    text = text.replace("\r\n", "\n").replace("\t", " ")
    lines = text.split("\n")
    if any(s[:1] == " " for s in lines):
        lines = [s.lstrip(" ") for s in lines]
        text = "\n".join(lines)

    # ---- Numbers: v and vn in float64 ----
    positions = _floats(path, lines, "v", 3)
    normals = _floats(path, lines, "vn", 3)
    faces_text = " ".join(_payloads(lines, "f")).replace("/", " ")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        try:
            idx = np.fromstring(faces_text, dtype=np.int64, sep=" ") if faces_text.strip() else np.zeros(0, np.int64)
            ok = idx.size == 0 or (np.abs(idx).max() <= MAX_INDEX and np.all(idx != 0))
        except (ValueError, DeprecationWarning):
            ok = False
    if not ok:
        _first_bad_line(path, lines)
        raise ObjSyntaxError(path, None, f"face indices must be nonzero integers of at most {MAX_INDEX}")

    # ---- Materials: the MTL files, their names for tinyobjloader ----
    folder = os.path.dirname(path)
    found, missing = mtllib_files(text, folder)
    materials: dict[str, MtlMaterial] = {}
    for p in found:
        for name, m in read_mtl(p).items():
            materials.setdefault(name, m)
    names_text = "".join(f"newmtl {name}\n" for name in materials)

    # ---- Structure: tinyobjloader ----
    reader = tinyobjloader.ObjReader()
    config = tinyobjloader.ObjReaderConfig()
    config.triangulate = False
    ok = reader.ParseFromString(text, names_text, config)
    warn, err = reader.Warning(), reader.Error()
    if not ok or err:
        raise ObjSyntaxError(path, _line_of(err), _tinyobj_rule(err or warn or "tinyobjloader could not read it"))
    notes = []
    for w in warn.splitlines():
        if ("normal indices out of bounds" in w and not len(normals)) or "excoord" in w:
            continue                      # normals the file does not have: computed; texture coordinates: unused
        if "out of bounds" in w or "zero value" in w or "invalid" in w.lower():
            raise ObjSyntaxError(path, _line_of(w), _tinyobj_rule(w))
        if "Degenerated face" in w:
            _first_bad_line(path, lines)
            raise ObjSyntaxError(path, None, "a face has fewer than 3 corners")
    attrib = reader.GetAttrib()
    n_vertices, n_normals = len(attrib.vertices) // 3, len(attrib.normals) // 3
    if (n_vertices, n_normals) != (len(positions), len(normals)):
        _first_bad_line(path, lines)
        raise ObjSyntaxError(path, None, f"tinyobjloader read {n_vertices} vertices and {n_normals} normals where "
                                         f"the file has {len(positions)} 'v' and {len(normals)} 'vn' lines (a line "
                                         "continued with '\\'?)")
    corners, corner_normals, sizes, mats = [], [], [], []
    for shape in reader.GetShapes():
        corners += shape.mesh.vertex_indices()
        corner_normals += shape.mesh.normal_indices()
        sizes += list(shape.mesh.num_face_vertices)
        mats += list(shape.mesh.material_ids)
    corners = np.asarray(corners, dtype=np.int64)
    corner_normals = np.asarray(corner_normals, dtype=np.int64)
    sizes = np.asarray(sizes, dtype=np.int64)
    names = [m.name for m in reader.GetMaterials()]
    if len(sizes) and (corners.min() < 0 or corners.max() >= len(positions)):
        raise ObjSyntaxError(path, None, f"a face names a vertex outside 1..{len(positions)}")
    if not len(normals) and len(corner_normals) and corner_normals.max() >= 0:
        notes.append(f"{os.path.basename(path)}: its faces name normals but it has no 'vn' lines: the normals "
                     "are computed, by the object's rule")
        corner_normals = np.full_like(corner_normals, -1)
    if len(corner_normals) and corner_normals.max() >= len(normals):
        raise ObjSyntaxError(path, None, f"a face names a normal outside 1..{len(normals)}")

    # ---- Parts: one per material, in order of first use ----
    material_of_face = [names[i] if 0 <= i < len(names) and names[i] in materials else None for i in mats]
    parts = tuple(dict.fromkeys(material_of_face))
    index = {p: k for k, p in enumerate(parts)}
    face_parts = np.array([index[p] for p in material_of_face], dtype=np.int64)

    partial = 0 < int(np.sum(corner_normals >= 0)) < len(corner_normals)
    if partial:
        notes.append(f"{os.path.basename(path)}: {int(np.sum(corner_normals < 0))} of {len(corner_normals)} face "
                     "corners name no normal: the normals are computed for the whole file, by the object's rule")
    smooth = re.search(r"(?m)^s[ \t]+(?!off\b|0\b)\S", text) is not None
    if smooth and not (len(corner_normals) and np.all(corner_normals >= 0)):
        notes.append(f"{os.path.basename(path)}: its smoothing groups ('s') are not used (tinyobjloader's Python "
                     "binding does not give them): vertex normals are computed over the shared vertices")
    return ObjFile(path=path, positions=positions, normals=normals, corners=corners, corner_normals=corner_normals,
                   face_sizes=sizes, face_parts=face_parts, parts=parts, materials=materials,
                   mtl_files=tuple(found), mtl_missing=tuple(missing), notes=tuple(notes))


def _line_of(message: str) -> int | None:
    m = re.search(r"[Ll]ine (\d+)", message)
    return int(m.group(1)) if m else None


_TINYOBJ_RULES = {
    "Vertex indices out of bounds": "a face names a vertex that no 'v' line defines",
    "Vertex normal indices out of bounds": "a face names a normal that no 'vn' line defines",
    "Failed to parse `f' line": "a face names index 0, or a relative index before the first vertex, normal or "
                                "texture coordinate",
    "zero value": "OBJ indices start at 1; 0 is not an index",
}


def _tinyobj_rule(message: str) -> str:
    """tinyobjloader's message as a rule (its own words where there is no rule for it)."""
    first = message.strip().splitlines()[0] if message.strip() else message
    for key, rule in _TINYOBJ_RULES.items():
        if key in first:
            return rule
    return "tinyobjloader: " + re.sub(r"\s*\(?[Ll]ine \d+\.?\)?\.?", "", first).strip().rstrip(".")
