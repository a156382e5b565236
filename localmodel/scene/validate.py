"""Validation: a scene document (plain nested data) becomes a typed :class:`Scene`.

Every omitted field takes OpenGL's default (GL 2.1 tables 2.10/2.11), any numeric field may
say ``"$name"`` to use a named parameter, and every rule broken raises
:class:`~localmodel.errors.SceneError` naming the source, the field and the rule; nothing
is returned half-built. Every reader of a file format (:mod:`localmodel.scene.toml`,
:mod:`~localmodel.scene.builders`, ...) produces such a document and hands it to
:func:`build`.
"""

from __future__ import annotations

import difflib
import math
import os
from collections.abc import Callable, Mapping
from dataclasses import fields, replace
from types import MappingProxyType
from typing import Any

import numpy as np

from .. import geometry, lod, teapot as teapot_data, transforms
from ..errors import SceneError
from .model import GL_MAX_LIGHTS, Camera, Light, LightModel, Material, Object, Options, Origin, Scene, Vec
from .obj import expand_file_materials, part_index, read_obj_file

__all__ = ["build", "MAX_IMAGE_SIZE", "MAX_MESH_VERTICES", "MAX_EXTENT"]

MAX_IMAGE_SIZE = 16384
MAX_MESH_VERTICES = 2 ** 28
"""Largest GLUT solid (vertices): 3·faces indices must fit 32 bits (faces ≈ 2·vertices)."""
MAX_EXTENT = 2.0 ** 60
"""Largest eye-space distance (and transform scale, and its inverse) an object may reach:
squared lengths must stay within float32's range (|x|² < 3.4e38 needs |x| < 1.8e19)."""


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


def build(doc: dict, source: str, overrides: Mapping[str, float], base_dir: str | None,
          origin: Origin | None = None, reread: bool = False, *,
          rebuild: Callable[..., Scene] | None = None) -> Scene:
    """Validate ``doc`` and build the :class:`Scene` it describes.

    Parameters
    ----------
    doc : dict
        The scene document (the structure of a TOML scene file); not modified.
    source : str
        What errors name as the scene's source (a path, ``"<dict>"``, ``"builtin:NAME"``).
    overrides : mapping
        Values for the document's declared ``[parameters]``.
    base_dir : str or None
        The folder relative mesh paths are read from.
    origin : Origin, optional
        Where the document came from (default: a TOML document).
    reread : bool
        Unused here (the scene was made from its document); a reader whose file its
        parameters change passes its own ``rebuild`` instead.
    rebuild : callable, optional
        What :meth:`Scene.with_parameters` and :meth:`Scene.edited` call, with this
        function's positional arguments; default :func:`build`.
    """
    origin = origin if origin is not None else Origin()
    top = _Reader(source, "", doc, _TOP)
    doc, rows, notes = expand_file_materials(doc, source, base_dir)    # materials = "file": one object per material
    if rows or notes:
        origin = replace(origin, mapping=origin.mapping + tuple(rows), notes=origin.notes + tuple(notes))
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
                 _doc=doc, base_dir=base_dir, origin=origin, _rebuild=rebuild or build)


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
        physical=_plugin(r, "physical", "an emitter"),
    )
    for key in ("position", "direction", "to_world"):
        if light.physical is not None and key in light.physical:
            r.fail(f"physical.{key}", "the GL light places its physical emitter (position, spot_direction, "
                                      "transform, frame): give the emitter's type, intensity and profile only")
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


def _frozen(v: Any) -> Any:
    """A read-only copy of plain data: tables as mappings, lists as tuples."""
    if isinstance(v, Mapping):
        return MappingProxyType({str(k): _frozen(x) for k, x in v.items()})
    if isinstance(v, (list, tuple)):
        return tuple(_frozen(x) for x in v)
    if isinstance(v, np.ndarray):
        return _frozen(v.tolist())
    return v


def _plugin(r: _Reader, key: str, what: str) -> Mapping[str, Any] | None:
    """An optional Mitsuba-style plugin dict (a table with a string ``type``), read-only."""
    d = r.table.get(key)
    if d is None:
        return None
    if not isinstance(d, Mapping) or not isinstance(d.get("type"), str) or not d["type"]:
        r.fail(key, f"must be a table naming {what} plugin, e.g. {{ type = \"...\", ... }} (got {_typename(d)})")
    return _frozen(d)


def _transform(r: _Reader, key: str) -> tuple:
    """A transform list: ``{ translate = [x, y, z] }``, ``{ rotate = [angle, x, y, z] }``,
    ``{ scale = [x, y, z] }`` or ``{ matrix = [[...], [...], [...], [0, 0, 0, 1]] }`` (an
    affine 4x4 matrix row by row, or its 16 numbers; ``glMultMatrix``), in call order."""
    ops = r.table.get(key, [])
    if not isinstance(ops, (list, tuple)):
        r.fail(key, f"must be a list of {{ translate | rotate | scale | matrix = [...] }} (got {_typename(ops)})")
    out = []
    sizes = {"translate": 3, "rotate": 4, "scale": 3, "matrix": 16}
    for i, op in enumerate(ops):
        where = f"{key}[{i}]"
        if not isinstance(op, Mapping) or len(op) != 1:
            r.fail(where, "must be one of { translate = [x, y, z] }, { rotate = [angle, x, y, z] }, "
                          "{ scale = [x, y, z] }, { matrix = [[4 numbers] x 4] }")
        (kind, args), = op.items()
        if kind not in sizes:
            close = difflib.get_close_matches(str(kind), list(sizes), n=1)
            hint = f"; did you mean {close[0]!r}?" if close else ""
            r.fail(f"{where}.{kind}", f"unknown transform{hint} (allowed: translate, rotate, scale, matrix)")
        if kind == "matrix":
            a = np.asarray(args.tolist() if isinstance(args, np.ndarray) else args, dtype=object)
            if a.shape == (4, 4):
                op = {kind: [x for row in args for x in row]}
        sub = _Reader(r.source, r.where(where), op, [kind])
        values = sub.vector(kind, (), (sizes[kind],))
        if kind == "matrix" and values[12:] != (0.0, 0.0, 0.0, 1.0):
            sub.fail(kind, f"must be affine: its last row must be [0, 0, 0, 1] (got {list(values[12:])})")
        out.append(MappingProxyType({kind: values}))
    return tuple(out)


_SHAPES = {
    "sphere": {"radius": 1.0, "slices": (16, 3), "stacks": (16, 2)},
    "torus": {"inner": 0.3, "outer": 0.6, "sides": (16, 3), "rings": (16, 3)},
    "cube": {"size": 1.0, "divisions": (1, 1)},
    "teapot": {"size": 1.0, "grid": (teapot_data.GLUT_GRID, 2)},
    "disk": {"radius": 1.0, "slices": (16, 3), "loops": (1, 1)},
    "cylinder": {"radius": 1.0, "height": 1.0, "slices": (16, 3), "stacks": (1, 1)},
    "rectangle": {"width": 1.0, "height": 1.0, "divisions": (1, 1)},
    "mesh": {},
}
"""Each shape's parameters, read in this order: a float is a length's default (> 0), a pair
an integer's default and its least value."""
_MESH_KEYS = ["path", "usemtl", "positions", "normals", "faces", "triangles", "surface"]
_OBJECT_KEYS = ["shape", "transform", "lit", "color", "material", "back", "vertex_normals", "reference", "physical"]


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
    for key, default in _SHAPES[shape].items():
        if shape == "cube" and key == "divisions" and not r.has(key):
            continue                # GLUT's cube has none: only a cube that asks for it is refined
        if isinstance(default, float):
            params[key] = r.number(key, default, positive)
        else:
            params[key] = r.integer(key, *default)
    if shape == "teapot":
        count = teapot_data.PATCH_COUNT * params["grid"] ** 2
        if count > MAX_MESH_VERTICES:
            r.fail("grid", f"grid = {params['grid']} gives {count} vertices; at most {MAX_MESH_VERTICES} "
                           "(2^28, so that face indices fit 32 bits)")
    if shape in ("sphere", "torus", "disk", "cylinder"):
        a, b = {"sphere": ("slices", "stacks"), "torus": ("sides", "rings"), "disk": ("slices", "loops"),
                "cylinder": ("slices", "stacks")}[shape]
        count = {"sphere": params[a] * (params[b] - 1) + 2, "torus": params[a] * params[b],
                 "disk": 1 + params[a] * params[b], "cylinder": params[a] * (params[b] + 1)}[shape]
        if count > MAX_MESH_VERTICES:
            r.fail(a, f"{a} = {params[a]} and {b} = {params[b]} give {count} vertices; at most "
                      f"{MAX_MESH_VERTICES} (2^28, so that face indices fit 32 bits)")
    if "divisions" in params:
        n = params["divisions"]
        count = (6 if shape == "cube" else 1) * (n + 1) ** 2
        if count > MAX_MESH_VERTICES:
            r.fail("divisions", f"divisions = {n} gives {count} vertices; at most {MAX_MESH_VERTICES} "
                                "(2^28, so that face indices fit 32 bits)")
    vertex_normals = r.choice("vertex_normals", "average", ("average", "area", "angle"))
    mesh_data = None
    surface = None
    if shape == "mesh":
        mesh_data = _mesh(r, vertex_normals, base_dir)
        surface = r.choice("surface", "subdivision", ("subdivision", "mesh"))
        if surface == "mesh" and r.has("reference"):
            r.fail("surface", "surface = \"mesh\" (the triangles are the true surface) contradicts a reference mesh")
        if r.has("triangles"):
            full = len(mesh_data.faces)
            n = r.integer("triangles", full, 1)
            if n > full:
                r.fail("triangles", f"must be at most the mesh's own {full} triangles (got {n})")
            if n < min(lod.MIN_TRIANGLES, full):
                r.fail("triangles", f"a mesh is simplified to at least {lod.MIN_TRIANGLES} triangles, or drawn "
                                    f"with all of its own {full} (got {n})")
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
                  mesh_data=mesh_data, physical=_plugin(r, "physical", "a BSDF"), surface=surface)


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
        elif shape == "disk":
            size = params["radius"]
        elif shape == "cylinder":
            size = math.hypot(params["radius"], params["height"])
        elif shape == "rectangle":
            size = math.hypot(params["width"], params["height"]) / 2.0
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
        full = _resolve_path(p, base_dir)
        part = None
        if r.has("usemtl"):                 # the faces of one material of an OBJ file
            name = r.table["usemtl"]
            if not isinstance(name, str):
                r.fail("usemtl", f"must be the name of a material of the OBJ file (got {_typename(name)})")
            if not p.lower().endswith(".obj") or not os.path.isfile(full):
                r.fail("usemtl", f"needs the path of an existing .obj file (got {p!r})")
            obj = read_obj_file(full, r.source, r.where("path"))
            part = part_index(obj, name)
            if part is None:
                known = ", ".join(repr(n or "") for n in obj.parts)
                r.fail("usemtl", f"{os.path.basename(full)} has no faces of material {name!r} (its parts: {known}; "
                                 "\"\" is the faces that name no MTL material)")
        return geometry.load_mesh(full, weighting, source=r.source, field=r.path, part=part)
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
