"""Scenes: OpenGL's vocabulary, loaded and validated once (DESIGN.md section 2).

A scene comes from a TOML file, a Python dict or a built-in name. Every omitted field
takes OpenGL's default (GL 2.1 tables 2.10/2.11), any numeric field may say
``"$name"`` to use a named parameter, and the result is an immutable, typed
:class:`Scene`. Every rule broken raises :class:`~localmodel.errors.SceneError` naming
the source, the field and the rule; nothing is returned half-built.

Frames: the camera is ``gluLookAt(eye, center, up)`` + ``gluPerspective(fovy,
width/height, near, far)``. An object's modelview is ``view @ T0 @ T1 @ ...`` (its
transform list in call order). A light's position and spot direction are multiplied by
``view @ T...`` (``frame = "world"``: set after gluLookAt, fixed in the world) or by
``T...`` alone (``frame = "eye"``: set before gluLookAt, moves with the viewer).
"""

from __future__ import annotations

import copy
import difflib
import hashlib
import math
import os
import tomllib
from types import MappingProxyType
from dataclasses import dataclass, field, fields
from functools import cached_property
from importlib import resources
from typing import Any, Callable, Mapping

import numpy as np

from . import geometry, lod, teapot as teapot_data, transforms
from .errors import SceneError

__all__ = [
    "Camera", "LightModel", "Options", "Light", "Material", "Object", "Scene",
    "load_scene", "builtin_scenes", "mesh_scene_document", "GL_MAX_LIGHTS",
]

GL_MAX_LIGHTS = 8
MAX_IMAGE_SIZE = 16384
MAX_MESH_VERTICES = 2 ** 28
"""Largest GLUT solid (vertices): 3·faces indices must fit 32 bits (faces ≈ 2·vertices)."""
MAX_EXTENT = 2.0 ** 60
"""Largest eye-space distance (and transform scale, and its inverse) an object may reach:
squared lengths must stay within float32's range (|x|² < 3.4e38 needs |x| < 1.8e19)."""

Vec = tuple[float, ...]


# ---- Typed scene ------------------------------------------------------------------------

@dataclass(frozen=True)
class Camera:
    """``gluLookAt`` + ``gluPerspective``. Lengths in scene units, ``fovy`` in degrees.

    Pixel (i, j) has its centre at (i + 0.5, j + 0.5), row 0 at the top.
    """

    eye: Vec = (0.0, 0.0, 0.0)
    center: Vec = (0.0, 0.0, -1.0)
    up: Vec = (0.0, 1.0, 0.0)
    fovy: float = 45.0
    near: float = 0.1
    far: float = 100.0
    width: int = 512
    height: int = 512

    @cached_property
    def view(self) -> np.ndarray:
        """World-to-eye matrix (float64 4x4, read-only; computed once)."""
        m = transforms.look_at(self.eye, self.center, self.up)
        m.flags.writeable = False
        return m

    @cached_property
    def projection(self) -> np.ndarray:
        """Eye-to-clip matrix (float64 4x4, read-only; computed once)."""
        m = transforms.perspective(self.fovy, self.width / self.height, self.near, self.far)
        m.flags.writeable = False
        return m


@dataclass(frozen=True)
class LightModel:
    """``glLightModel*``: global ambient (linear RGBA), local viewer, two-sided, separate specular."""

    ambient: Vec = (0.2, 0.2, 0.2, 1.0)
    local_viewer: bool = False
    two_side: bool = False
    separate_specular: bool = False


@dataclass(frozen=True)
class Options:
    """Choices outside OpenGL's state, and ``glEnable(GL_NORMALIZE)``.

    ``specular``: ``"blinn"`` (OpenGL's half vector) or ``"phong"`` (the seed's R·V).
    ``flat``: ``"provoking"`` (OpenGL, last vertex of each face) or ``"centroid"`` (the
    seed: lighting at the face centroid with the geometric face normal).
    ``clamp``: clamp colours to [0, 1] where GL does; ``False`` keeps HDR values.
    ``extended``: lift OpenGL's ranges (shininess and spot exponent above 128, more than
    8 lights). ``max_lights``: the GL_MAX_LIGHTS the scene is checked against.
    """

    specular: str = "blinn"
    flat: str = "provoking"
    normalize: bool = False
    clamp: bool = True
    extended: bool = False
    max_lights: int = GL_MAX_LIGHTS


@dataclass(frozen=True)
class Light:
    """One ``GL_LIGHTi``. Colours linear RGBA; ``position`` homogeneous (w = 0: directional).

    ``transform`` is the modelview pushed before ``glLightfv(GL_POSITION)``, in call order.
    ``spot_cutoff`` in degrees ([0, 90] or 180), ``attenuation`` = (k0, k1, k2).
    """

    position: Vec = (0.0, 0.0, 1.0, 0.0)
    frame: str = "world"
    transform: tuple = ()
    ambient: Vec = (0.0, 0.0, 0.0, 1.0)
    diffuse: Vec = (0.0, 0.0, 0.0, 1.0)
    specular: Vec = (0.0, 0.0, 0.0, 1.0)
    spot_direction: Vec = (0.0, 0.0, -1.0)
    spot_cutoff: float = 180.0
    spot_exponent: float = 0.0
    attenuation: Vec = (1.0, 0.0, 0.0)

    def modelview(self, view: np.ndarray) -> np.ndarray:
        """The modelview current at ``glLightfv``: ``view @ T`` (world) or ``T`` (eye)."""
        m = transforms.compose(self.transform)
        return view @ m if self.frame == "world" else m

    def eye_position(self, view: np.ndarray) -> np.ndarray:
        """Position in eye space, homogeneous (4,), float64, not divided by w."""
        return self.modelview(view) @ np.asarray(self.position, dtype=np.float64)

    def eye_spot_direction(self, view: np.ndarray) -> np.ndarray:
        """Spot direction times the upper 3x3 of the modelview (not its inverse transpose)."""
        return self.modelview(view)[:3, :3] @ np.asarray(self.spot_direction, dtype=np.float64)

    @property
    def is_spot(self) -> bool:
        return self.spot_cutoff != 180.0


@dataclass(frozen=True)
class Material:
    """``glMaterialfv``: linear RGBA reflectances, emission, and the shininess exponent."""

    ambient: Vec = (0.2, 0.2, 0.2, 1.0)
    diffuse: Vec = (0.8, 0.8, 0.8, 1.0)
    specular: Vec = (0.0, 0.0, 0.0, 1.0)
    emission: Vec = (0.0, 0.0, 0.0, 1.0)
    shininess: float = 0.0


@dataclass(frozen=True, eq=False)
class Object:
    """One drawn object: a GLUT solid or a mesh, its transform and its materials.

    ``params`` holds the shape's arguments (``radius``, ``slices``, ...; for a mesh drawn
    simplified, ``triangles``); ``mesh_data`` the loaded mesh of a ``mesh`` object, as
    given (the references refine that one). ``color`` (linear RGBA) is used when ``lit``
    is false.
    """

    shape: str
    params: tuple = ()
    transform: tuple = ()
    lit: bool = True
    color: Vec = (1.0, 1.0, 1.0, 1.0)
    material: Material = Material()
    back: Material | None = None
    vertex_normals: str = "average"
    reference: str | None = None
    mesh_data: geometry.Mesh | None = None

    @property
    def back_material(self) -> Material:
        return self.back if self.back is not None else self.material

    def modelview(self, view: np.ndarray) -> np.ndarray:
        return view @ transforms.compose(self.transform)

    @cached_property
    def mesh(self) -> geometry.Mesh:
        """The triangles in object space (generated once per object)."""
        p = dict(self.params)
        if self.shape == "sphere":
            return geometry.sphere(p["radius"], p["slices"], p["stacks"])
        if self.shape == "torus":
            return geometry.torus(p["inner"], p["outer"], p["sides"], p["rings"])
        if self.shape == "cube":
            return geometry.cube(p["size"])
        if self.shape == "teapot":
            return geometry.teapot(p["size"], int(p["grid"]))
        if "triangles" in p:
            return lod.simplify(self.mesh_data, int(p["triangles"]), self.vertex_normals)
        return self.mesh_data


@dataclass(frozen=True, eq=False)
class Scene:
    """A validated scene. Build it with :func:`load_scene`; change it with
    :meth:`with_parameters` (a new Scene, validated again).
    """

    name: str
    source: str
    parameters: Mapping[str, float]
    camera: Camera
    light_model: LightModel
    options: Options
    lights: tuple[Light, ...]
    objects: tuple[Object, ...]
    _doc: Mapping[str, Any] = field(repr=False, default_factory=dict)
    base_dir: str | None = field(repr=False, default=None)

    @property
    def document(self) -> dict:
        """A copy of the scene as plain data, ``$parameters`` unresolved (edit it and load it again)."""
        return copy.deepcopy(dict(self._doc))

    def with_parameters(self, **values: float) -> "Scene":
        """The same scene with some ``$parameters`` set to new values."""
        params = {**self.parameters, **values}
        return _build(self.document, self.source, params, self.base_dir)

    def edited(self, document: Mapping[str, Any], **values: float) -> "Scene":
        """A scene from an edited :attr:`document`, with this one's source, mesh folder and
        parameter values (``values`` override them), validated again."""
        return _build(copy.deepcopy(dict(document)), self.source, {**self.parameters, **values}, self.base_dir)

    def to_dict(self) -> dict:
        """Every resolved field as plain JSON-able data (meshes as content hashes)."""
        def conv(v):
            if isinstance(v, geometry.Mesh):
                h = hashlib.sha256()
                for a in (v.positions, v.normals, v.faces):
                    h.update(np.ascontiguousarray(a).tobytes())
                return {"sha256": h.hexdigest(), "vertices": len(v.positions), "faces": len(v.faces)}
            if hasattr(v, "__dataclass_fields__"):
                return {f.name: conv(getattr(v, f.name)) for f in fields(v)
                        if f.name not in ("_doc", "base_dir")}
            if isinstance(v, (list, tuple)):
                return [conv(x) for x in v]
            if isinstance(v, Mapping):
                return {k: conv(x) for k, x in v.items()}
            return v
        return conv(self)

    def content_hash(self) -> str:
        """SHA-256 of :meth:`to_dict` (everything that affects an image of this scene)."""
        from ._files import content_key

        return content_key(self.to_dict())


# ---- Loading ----------------------------------------------------------------------------

def builtin_scenes() -> list[str]:
    """Names of the built-in scenes (``localmodel/scenes/*.toml``)."""
    root = resources.files("localmodel") / "scenes"
    return sorted(p.name[:-5] for p in root.iterdir() if p.name.endswith(".toml"))


def load_scene(source: "str | os.PathLike | Mapping[str, Any]", **parameters: float) -> Scene:
    """Load and validate a scene.

    Parameters
    ----------
    source
        Path to a TOML file, a dict of the same structure, a built-in name
        (:func:`builtin_scenes`), or a PLY or OBJ mesh file: a scene of that mesh alone
        with a default camera, lights and material (:func:`mesh_scene_document`).
    **parameters
        Values for the scene's ``[parameters]`` (each must be declared there).

    Returns
    -------
    Scene
        Immutable; colours linear RGB(A), angles in degrees, lengths in scene units.

    Raises
    ------
    SceneError
        The first rule broken, naming the source, the field and the rule.

    Examples
    --------
    >>> scene = load_scene("seed-example-2", spin_angle=45.0)
    >>> scene.lights[0].diffuse
    (0.8, 0.7, 0.6, 1.0)
    """
    if isinstance(source, Mapping):
        return _build(copy.deepcopy(dict(source)), "<dict>", parameters, None)
    path = os.fspath(source)
    if not os.path.exists(path) and path in builtin_scenes():
        text = (resources.files("localmodel") / "scenes" / f"{path}.toml").read_text("utf-8")
        base = str(resources.files("localmodel") / "scenes")
        return _build(_parse_toml(text, f"builtin:{path}"), f"builtin:{path}", parameters, base)
    if os.path.splitext(path)[1].lower() in (".ply", ".obj"):
        doc = mesh_scene_document(path)
        return _build(doc, path, parameters, os.path.dirname(os.path.abspath(path)))
    if not os.path.isfile(path):
        names = builtin_scenes()
        hint = difflib.get_close_matches(path, names, n=1)
        hint_text = f"; did you mean {hint[0]!r}?" if hint else ""
        raise SceneError(path, "", f"no such scene file or built-in scene (built-ins: {', '.join(names)}){hint_text}")
    try:
        with open(path, "rb") as fh:
            raw = fh.read()
        text = raw.decode("utf-8")
    except UnicodeDecodeError as e:
        raise SceneError(path, "", f"must be UTF-8 TOML text ({e})") from None
    except OSError as e:
        raise SceneError(path, "", f"cannot be read ({e.strerror})") from None
    return _build(_parse_toml(text, path), path, parameters, os.path.dirname(os.path.abspath(path)))


MESH_SCENE_FOVY = 30.0
"""Vertical field of view (degrees) of the default camera of a mesh file's scene."""
MESH_SCENE_ELEVATION = 20.0
"""Degrees above the mesh's +z axis from which the default camera looks at it."""
MESH_SCENE_MARGIN = 1.1
"""The bounding sphere's radius times this fills the default camera's field of view."""


def mesh_scene_document(path: "str | os.PathLike") -> dict:
    """The scene document :func:`load_scene` makes for a PLY or OBJ file given alone.

    - **object**: the mesh (``path`` absolute, its normals as the file gives them or
      ``"average"``), with ``triangles = "$triangles"``: the parameter ``triangles``
      (default: the file's triangle count) simplifies it (``--set triangles=N``);
    - **camera**: looks at the centre c of the mesh's bounding box from
      c + D·(0, sin 20°, cos 20°) (20° above the +z axis, OpenGL's viewing direction
      reversed), up +y, ``fovy`` 30°, D = 1.1·r / sin(15°) with r the largest distance of
      a vertex from c, so that the bounding sphere fills the view with a 10 % margin;
      near = D − 1.5·r, far = D + 1.5·r; 512×512;
    - **lights**: two directional lights in the eye frame (they follow the camera): a key
      light GL_LIGHT0 from the viewer's upper right (1, 1, 2), white, and a fill light from
      the left (−1, 0.3, 0.5), diffuse and specular 0.3; global ambient OpenGL's 0.2;
    - **material**: OpenGL's default ambient 0.2 and diffuse 0.8, with specular 0.5 and
      shininess 40 instead of GL's 0 and 0 (with no specular there is no highlight, and
      nothing for Gouraud shading to miss).

    Raises :class:`SceneError` for a missing or malformed file.
    """
    path = os.path.abspath(os.fspath(path))
    mesh = geometry.load_mesh(path, source=path, field="objects[0]")
    lo, hi = mesh.positions.min(axis=0), mesh.positions.max(axis=0)
    c = (lo + hi) / 2.0
    r = float(np.linalg.norm(mesh.positions - c, axis=1).max())
    if not r > 0.0:
        raise SceneError(path, "objects[0].path", "the mesh has no extent (every vertex at one point)")
    D = MESH_SCENE_MARGIN * r / math.sin(math.radians(MESH_SCENE_FOVY) / 2.0)
    e = math.radians(MESH_SCENE_ELEVATION)
    eye = c + D * np.array([0.0, math.sin(e), math.cos(e)])
    name = os.path.splitext(os.path.basename(path))[0] or "mesh"
    return {
        "name": name,
        "description": f"The mesh {os.path.basename(path)} ({len(mesh.faces)} triangles) with a default camera, "
                       "lights and material.",
        "notes": ("Made by localmodel.load_scene from a mesh file alone (localmodel.scene.mesh_scene_document): the "
                  "camera frames the mesh's bounding sphere from 20 degrees above its +z axis (fovy 30, 10 % margin); "
                  "a white key light from the viewer's upper right and a 0.3 fill light from the left, both "
                  "directional in the eye frame; OpenGL's default ambient and diffuse with specular 0.5 and "
                  "shininess 40. The parameter 'triangles' simplifies the mesh (localmodel.lod)."),
        "parameters": {"triangles": float(len(mesh.faces))},
        "camera": {"eye": [float(x) for x in eye], "center": [float(x) for x in c], "up": [0.0, 1.0, 0.0],
                   "fovy": MESH_SCENE_FOVY, "near": D - 1.5 * r, "far": D + 1.5 * r, "width": 512, "height": 512},
        "lights": [
            {"position": [1.0, 1.0, 2.0, 0.0], "frame": "eye", "diffuse": [1.0, 1.0, 1.0], "specular": [1.0, 1.0, 1.0]},
            {"position": [-1.0, 0.3, 0.5, 0.0], "frame": "eye", "diffuse": [0.3, 0.3, 0.3],
             "specular": [0.3, 0.3, 0.3]},
        ],
        "objects": [{"shape": "mesh", "path": path, "triangles": "$triangles",
                     "material": {"ambient": [0.2, 0.2, 0.2], "diffuse": [0.8, 0.8, 0.8],
                                  "specular": [0.5, 0.5, 0.5], "shininess": 40.0}}],
    }


def _parse_toml(text: str, source: str) -> dict:
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise SceneError(source, "", f"malformed TOML: {e}") from None
    except RecursionError:
        raise SceneError(source, "", "malformed TOML: nested too deeply") from None


# ---- Validation -------------------------------------------------------------------------

class _Reader:
    """Reads one table of the document against a set of allowed keys."""

    def __init__(self, source: str, path: str, table: Any, allowed: list[str]):
        self.source, self.path = source, path
        if not isinstance(table, Mapping):
            self.fail("", f"must be a table (got {_typename(table)})")
        self.table = table
        for key in table:
            if key not in allowed:
                close = difflib.get_close_matches(str(key), allowed, n=1)
                hint = f"; did you mean {close[0]!r}?" if close else f" (allowed: {', '.join(allowed)})"
                self.fail(key, f"unknown key{hint}")

    def where(self, key: str) -> str:
        if not key:
            return self.path
        return f"{self.path}.{key}" if self.path else key

    def fail(self, key: str, rule: str):
        raise SceneError(self.source, self.where(key), rule)

    def has(self, key: str) -> bool:
        return key in self.table

    def number(self, key: str, default: float, check: Callable[[float], str | None] | None = None) -> float:
        v = self.table.get(key, default)
        v = _as_number(v, lambda r: self.fail(key, r))
        if check is not None and (msg := check(v)):
            self.fail(key, f"{msg} (got {v!r})")
        return v

    def integer(self, key: str, default: int, minimum: int, maximum: int | None = None) -> int:
        v = self.number(key, default)
        if v != math.floor(v):
            self.fail(key, f"must be an integer (got {v!r})")
        if v < minimum or (maximum is not None and v > maximum):
            rng = f">= {minimum}" if maximum is None else f"in [{minimum}, {maximum}]"
            self.fail(key, f"must be an integer {rng} (got {int(v)})")
        return int(v)

    def boolean(self, key: str, default: bool) -> bool:
        v = self.table.get(key, default)
        if not isinstance(v, bool):
            self.fail(key, f"must be true or false (got {_typename(v)} {v!r})")
        return v

    def choice(self, key: str, default: str, choices: tuple[str, ...]) -> str:
        v = self.table.get(key, default)
        if not isinstance(v, str) or v not in choices:
            self.fail(key, f"must be one of {', '.join(repr(c) for c in choices)} (got {v!r})")
        return v

    def vector(self, key: str, default: Vec, sizes: tuple[int, ...], pad: float | None = None) -> Vec:
        v = self.table.get(key, default)
        if isinstance(v, np.ndarray):
            v = v.tolist()
        if not isinstance(v, (list, tuple)) or len(v) not in sizes:
            want = " or ".join(str(s) for s in sizes)
            self.fail(key, f"must be a list of {want} numbers (got {_typename(v)} {v!r})")
        out = []
        for k, x in enumerate(v):
            out.append(_as_number(x, lambda r, k=k: self.fail(f"{key}[{k}]", r)))
        if pad is not None and len(out) < max(sizes):
            out.append(pad)
        return tuple(out)

    def color(self, key: str, default: Vec) -> Vec:
        """RGB or RGBA (alpha defaults to 1), linear; negative values are legal in GL."""
        return self.vector(key, default, (3, 4), pad=1.0)


def _typename(v: Any) -> str:
    return {bool: "boolean", int: "integer", float: "number", str: "string",
            list: "list", tuple: "list", dict: "table"}.get(type(v), type(v).__name__)


def _as_number(v: Any, fail: Callable[[str], None]) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)):
        if isinstance(v, str) and v.startswith("$"):
            fail(f"parameter {v!r} is not declared in [parameters]")
        fail(f"must be a number (got {_typename(v)} {v!r})")
    try:
        v = float(v)
    except OverflowError:
        fail(f"must be finite (got an integer of {len(str(abs(int(v))))} digits)")
    if not math.isfinite(v):
        fail(f"must be finite (got {v})")
    return v


def _resolve_parameters(doc: Any, params: Mapping[str, float], source: str, path: str = "") -> Any:
    """Replace every ``"$name"`` string by its parameter value, recursively."""
    if isinstance(doc, str) and doc.startswith("$"):
        name = doc[1:]
        if name not in params:
            close = difflib.get_close_matches(name, list(params), n=1)
            hint = f"; did you mean '${close[0]}'?" if close else ""
            raise SceneError(source, path, f"parameter {doc!r} is not declared in [parameters]{hint}")
        return params[name]
    if isinstance(doc, Mapping):
        return {k: _resolve_parameters(v, params, source, f"{path}.{k}" if path else str(k)) for k, v in doc.items()}
    if isinstance(doc, (list, tuple)):
        return [_resolve_parameters(v, params, source, f"{path}[{i}]") for i, v in enumerate(doc)]
    return doc


_TOP = ["name", "description", "notes", "parameters", "camera", "light_model", "options", "lights", "objects"]


def _build(doc: dict, source: str, overrides: Mapping[str, float], base_dir: str | None) -> Scene:
    top = _Reader(source, "", doc, _TOP)
    name = doc.get("name", os.path.splitext(os.path.basename(source))[0] if source != "<dict>" else "scene")
    if not isinstance(name, str) or not name:
        top.fail("name", f"must be a non-empty string (got {name!r})")

    # ---- Parameters ----
    declared = doc.get("parameters", {})
    if not isinstance(declared, Mapping):
        top.fail("parameters", f"must be a table (got {_typename(declared)})")
    params: dict[str, float] = {}
    for key, value in declared.items():
        params[key] = _as_number(value, lambda r, key=key: top.fail(f"parameters.{key}", r))
    for key, value in overrides.items():
        if key not in params:
            close = difflib.get_close_matches(key, list(params), n=1)
            hint = f"; did you mean {close[0]!r}?" if close else ""
            known = f" (declared: {', '.join(params)})" if params else " (the scene declares none)"
            raise SceneError(source, f"parameters.{key}", f"is not a parameter of this scene{hint}{known}")
        params[key] = _as_number(value, lambda r, key=key: top.fail(f"parameters.{key}", r))
    body = {k: v for k, v in doc.items() if k != "parameters"}
    body = _resolve_parameters(body, params, source)

    options = _options(source, body.get("options", {}))
    camera = _camera(source, body.get("camera", {}))
    light_model = _light_model(source, body.get("light_model", {}))

    lights_doc = body.get("lights", [])
    if not isinstance(lights_doc, list):
        top.fail("lights", f"must be an array of tables [[lights]] (got {_typename(lights_doc)})")
    if len(lights_doc) > options.max_lights:
        top.fail("lights", f"at most options.max_lights = {options.max_lights} lights (got {len(lights_doc)})")
    lights = tuple(_light(source, f"lights[{i}]", d, i, options) for i, d in enumerate(lights_doc))

    objects_doc = body.get("objects", [])
    if not isinstance(objects_doc, list):
        top.fail("objects", f"must be an array of tables [[objects]] (got {_typename(objects_doc)})")
    if not objects_doc:
        top.fail("objects", "a scene needs at least one object")
    objects = tuple(_object(source, f"objects[{i}]", d, options, base_dir, camera) for i, d in enumerate(objects_doc))

    return Scene(name=name, source=source, parameters=MappingProxyType(dict(params)), camera=camera,
                 light_model=light_model, options=options, lights=lights, objects=objects,
                 _doc=doc, base_dir=base_dir)


def _options(source: str, d: Any) -> Options:
    r = _Reader(source, "options", d, [f.name for f in fields(Options)])
    extended = r.boolean("extended", False)
    max_lights = r.integer("max_lights", GL_MAX_LIGHTS, 1)
    if max_lights > GL_MAX_LIGHTS and not extended:
        r.fail("max_lights", f"above GL_MAX_LIGHTS = {GL_MAX_LIGHTS} needs options.extended = true (got {max_lights})")
    return Options(
        specular=r.choice("specular", "blinn", ("blinn", "phong")),
        flat=r.choice("flat", "provoking", ("provoking", "centroid")),
        normalize=r.boolean("normalize", False),
        clamp=r.boolean("clamp", True),
        extended=extended,
        max_lights=max_lights,
    )


def _camera(source: str, d: Any) -> Camera:
    r = _Reader(source, "camera", d, [f.name for f in fields(Camera)])
    c = Camera(
        eye=r.vector("eye", Camera.eye, (3,)),
        center=r.vector("center", Camera.center, (3,)),
        up=r.vector("up", Camera.up, (3,)),
        fovy=r.number("fovy", Camera.fovy, lambda v: None if 0 < v < 180 else "must be in (0, 180) degrees"),
        near=r.number("near", Camera.near, lambda v: None if v > 0 else "must be > 0"),
        far=r.number("far", Camera.far),
        width=r.integer("width", Camera.width, 1, MAX_IMAGE_SIZE),
        height=r.integer("height", Camera.height, 1, MAX_IMAGE_SIZE),
    )
    if not c.far > c.near:
        r.fail("far", f"must be greater than near = {c.near} (got {c.far})")
    with np.errstate(over="ignore", invalid="ignore"):
        f = np.subtract(c.center, c.eye)
    if not np.all(np.isfinite(f)):
        r.fail("center", f"center - eye overflows float64 (eye {list(c.eye)}, center {list(c.center)})")
    if not np.any(f != 0):
        r.fail("center", "must differ from eye (the view direction is undefined)")
    if not np.linalg.norm(np.cross(transforms.unit(f), transforms.unit(c.up))) > 1e-12:
        r.fail("up", "must not be zero or parallel to the view direction center - eye")
    return c


def _light_model(source: str, d: Any) -> LightModel:
    r = _Reader(source, "light_model", d, [f.name for f in fields(LightModel)])
    return LightModel(
        ambient=r.color("ambient", LightModel.ambient),
        local_viewer=r.boolean("local_viewer", False),
        two_side=r.boolean("two_side", False),
        separate_specular=r.boolean("separate_specular", False),
    )


def _light(source: str, path: str, d: Any, index: int, options: Options) -> Light:
    r = _Reader(source, path, d, [f.name for f in fields(Light)])
    # GL_LIGHT0 is white; the others default to black (GL 2.1 table 2.10).
    white = (1.0, 1.0, 1.0, 1.0) if index == 0 else (0.0, 0.0, 0.0, 1.0)
    max_exp = math.inf if options.extended else 128.0
    exp_rule = "must be >= 0" if options.extended else "must be in [0, 128] (options.extended = true lifts the upper bound)"
    light = Light(
        position=r.vector("position", Light.position, (3, 4), pad=1.0),
        frame=r.choice("frame", "world", ("world", "eye")),
        transform=_transform(r, "transform"),
        ambient=r.color("ambient", Light.ambient),
        diffuse=r.color("diffuse", white),
        specular=r.color("specular", white),
        spot_direction=r.vector("spot_direction", Light.spot_direction, (3,)),
        spot_cutoff=r.number("spot_cutoff", 180.0,
                             lambda v: None if (0 <= v <= 90 or v == 180) else "must be in [0, 90] or equal 180"),
        spot_exponent=r.number("spot_exponent", 0.0, lambda v: None if 0 <= v <= max_exp else exp_rule),
        attenuation=r.vector("attenuation", Light.attenuation, (3,)),
    )
    for k, a in enumerate(light.attenuation):
        if a < 0:
            r.fail(f"attenuation[{k}]", f"must be >= 0 (got {a})")
    if all(a == 0 for a in light.attenuation):
        r.fail("attenuation", "constant, linear and quadratic attenuation must not all be zero")
    if light.position[3] == 0.0 and not any(light.position[:3]):
        r.fail("position", "a directional light (w = 0) needs a nonzero direction x, y, z (got 0, 0, 0)")
    if light.is_spot and not any(light.spot_direction):
        r.fail("spot_direction", f"a spotlight (spot_cutoff = {light.spot_cutoff} != 180) needs a nonzero "
                                 "direction (got 0, 0, 0)")
    return light


def _transform(r: _Reader, key: str) -> tuple:
    ops = r.table.get(key, [])
    if not isinstance(ops, list):
        r.fail(key, f"must be a list of {{ translate | rotate | scale = [...] }} (got {_typename(ops)})")
    out = []
    sizes = {"translate": 3, "rotate": 4, "scale": 3}
    for i, op in enumerate(ops):
        where = f"{key}[{i}]"
        if not isinstance(op, Mapping) or len(op) != 1:
            r.fail(where, "must be one of { translate = [x, y, z] }, { rotate = [angle, x, y, z] }, { scale = [x, y, z] }")
        (kind, args), = op.items()
        if kind not in sizes:
            close = difflib.get_close_matches(str(kind), list(sizes), n=1)
            hint = f"; did you mean {close[0]!r}?" if close else ""
            r.fail(f"{where}.{kind}", f"unknown transform{hint} (allowed: translate, rotate, scale)")
        sub = _Reader(r.source, r.where(where), op, [kind])
        out.append(MappingProxyType({kind: sub.vector(kind, (), (sizes[kind],))}))
    return tuple(out)


_SHAPES = {
    "sphere": {"radius": 1.0, "slices": 16, "stacks": 16},
    "torus": {"inner": 0.3, "outer": 0.6, "sides": 16, "rings": 16},
    "cube": {"size": 1.0},
    "teapot": {"size": 1.0, "grid": teapot_data.GLUT_GRID},
    "mesh": {},
}
_MESH_KEYS = ["path", "positions", "normals", "faces", "triangles"]
_OBJECT_KEYS = ["shape", "transform", "lit", "color", "material", "back", "vertex_normals", "reference"]


def _object(source: str, path: str, d: Any, options: Options, base_dir: str | None, camera: Camera) -> Object:
    if not isinstance(d, Mapping):
        raise SceneError(source, path, f"must be a table (got {_typename(d)})")
    shape = d.get("shape", "sphere")
    if not isinstance(shape, str) or shape not in _SHAPES:
        close = difflib.get_close_matches(str(shape), list(_SHAPES), n=1)
        hint = f"; did you mean {close[0]!r}?" if close else ""
        raise SceneError(source, f"{path}.shape", f"must be one of {', '.join(_SHAPES)}{hint} (got {shape!r})")
    extra = _MESH_KEYS if shape == "mesh" else list(_SHAPES[shape])
    r = _Reader(source, path, d, _OBJECT_KEYS + extra)
    params: dict[str, float] = {}
    positive = lambda v: None if v > 0 else "must be > 0"  # noqa: E731
    if shape == "sphere":
        params["radius"] = r.number("radius", 1.0, positive)
        params["slices"] = r.integer("slices", 16, 3)
        params["stacks"] = r.integer("stacks", 16, 2)
    elif shape == "torus":
        params["inner"] = r.number("inner", 0.3, positive)
        params["outer"] = r.number("outer", 0.6, positive)
        params["sides"] = r.integer("sides", 16, 3)
        params["rings"] = r.integer("rings", 16, 3)
    elif shape == "cube":
        params["size"] = r.number("size", 1.0, positive)
    elif shape == "teapot":
        params["size"] = r.number("size", 1.0, positive)
        params["grid"] = r.integer("grid", teapot_data.GLUT_GRID, 2)
        count = teapot_data.PATCH_COUNT * params["grid"] ** 2
        if count > MAX_MESH_VERTICES:
            r.fail("grid", f"grid = {params['grid']} gives {count} vertices; at most {MAX_MESH_VERTICES} "
                           "(2^28, so that face indices fit 32 bits)")
    if shape in ("sphere", "torus"):
        a, b = ("slices", "stacks") if shape == "sphere" else ("sides", "rings")
        count = params[a] * (params[b] - 1) + 2 if shape == "sphere" else params[a] * params[b]
        if count > MAX_MESH_VERTICES:
            r.fail(a, f"{a} = {params[a]} and {b} = {params[b]} give {count} vertices; at most "
                      f"{MAX_MESH_VERTICES} (2^28, so that face indices fit 32 bits)")
    vertex_normals = r.choice("vertex_normals", "average", ("average", "area", "angle"))
    mesh_data = None
    if shape == "mesh":
        mesh_data = _mesh(r, vertex_normals, base_dir)
        if r.has("triangles"):
            full = len(mesh_data.faces)
            n = r.integer("triangles", full, lod.MIN_TRIANGLES)
            if n > full:
                r.fail("triangles", f"must be at most the mesh's own {full} triangles (got {n})")
            if n < full:
                params["triangles"] = n
    reference = r.table.get("reference")
    if reference is not None:
        if not isinstance(reference, str):
            r.fail("reference", f"must be a path to a PLY or OBJ file (got {_typename(reference)})")
        if shape != "mesh":
            r.fail("reference", "only a mesh object takes a finer reference mesh")
        reference = _resolve_path(reference, base_dir)
        geometry.load_mesh(reference, vertex_normals, source=source, field=r.where("reference"))
    material = _material(source, f"{path}.material", d.get("material", {}), options)
    back = _material(source, f"{path}.back", d["back"], options) if "back" in d else None
    transform = _transform(r, "transform")
    _check_extent(r, shape, params, mesh_data, transform, camera)
    return Object(shape=shape, params=tuple(params.items()), transform=transform,
                  lit=r.boolean("lit", True), color=r.color("color", (1.0, 1.0, 1.0, 1.0)),
                  material=material, back=back, vertex_normals=vertex_normals, reference=reference,
                  mesh_data=mesh_data)


def _check_extent(r: _Reader, shape: str, params: dict, mesh, transform: tuple, camera: Camera) -> None:
    """The object's transform must be invertible with scales in [2^-60, 2^60], and the
    object must stay within 2^60 of the eye (:data:`MAX_EXTENT`)."""
    with np.errstate(all="ignore"):
        m = transforms.compose(transform)
        sv = np.linalg.svd(m[:3, :3], compute_uv=False)
        if not (np.all(np.isfinite(sv)) and sv[-1] > 0):
            r.fail("transform", "must be invertible (a scale of 0 flattens the object and leaves its normals "
                                "undefined)")
        if sv[0] > MAX_EXTENT or sv[-1] < 1.0 / MAX_EXTENT:
            r.fail("transform", f"scales by {sv[-1]:.3g} to {sv[0]:.3g}; scales must lie in [2^-60, 2^60] "
                                "(8.7e-19 to 1.2e18) so that eye-space positions and normals fit float32")
        if shape == "sphere":
            size = params["radius"]
        elif shape == "torus":
            size = params["inner"] + params["outer"]
        elif shape == "cube":
            size = params["size"] * math.sqrt(3.0) / 2.0
        elif shape == "teapot":    # the control points' convex hull holds the surface
            size = float(np.linalg.norm(teapot_data.patches(params["size"]), axis=-1).max())
        else:
            size = float(np.max(np.linalg.norm(mesh.positions, axis=1)))
        reach = float(np.linalg.norm(m[:3, 3] - np.asarray(camera.eye))) + sv[0] * size
    if not reach <= MAX_EXTENT:
        r.fail("", f"reaches {reach:.3g} from the eye; eye-space coordinates must stay within 2^60 (1.2e18), "
                   "where their squared lengths still fit float32")


def _resolve_path(p: str, base_dir: str | None) -> str:
    return p if os.path.isabs(p) or base_dir is None else os.path.join(base_dir, p)


def _mesh(r: _Reader, weighting: str, base_dir: str | None) -> geometry.Mesh:
    if r.has("path"):
        if any(r.has(k) for k in ("positions", "faces", "normals")):
            r.fail("path", "give either path or inline positions/faces, not both")
        p = r.table["path"]
        if not isinstance(p, str):
            r.fail("path", f"must be a path to a PLY or OBJ file (got {_typename(p)})")
        return geometry.load_mesh(_resolve_path(p, base_dir), weighting, source=r.source, field=r.path)
    if not (r.has("positions") and r.has("faces")):
        r.fail("", "a mesh needs path, or positions and faces")
    return geometry.from_arrays(r.table["positions"], r.table["faces"], r.table.get("normals"),
                                weighting, source=r.source, field=r.path)


def _material(source: str, path: str, d: Any, options: Options) -> Material:
    r = _Reader(source, path, d, [f.name for f in fields(Material)])
    max_s = math.inf if options.extended else 128.0
    rule = "must be >= 0" if options.extended else "must be in [0, 128] (options.extended = true lifts the upper bound)"
    return Material(
        ambient=r.color("ambient", Material.ambient),
        diffuse=r.color("diffuse", Material.diffuse),
        specular=r.color("specular", Material.specular),
        emission=r.color("emission", Material.emission),
        shininess=r.number("shininess", 0.0, lambda v: None if 0 <= v <= max_s else rule),
    )
