"""Mitsuba 3 XML scenes: read by Mitsuba's own parser, turned into GL by written rules.

:func:`read_mitsuba` (the reader of ``.xml`` in :data:`localmodel.scene.load.READERS`)
reads the file with ``mi.parser`` (``merge_meshes`` and ``merge_equivalent`` off, so that
every shape of the file stays an object of its own), instantiates it, and derives the GL
scene by the rules of :mod:`~localmodel.scene.mitsuba_rules` (the table in
docs/format-mitsuba.md), one row of :attr:`Origin.mapping` per sensor, integrator, emitter,
shape and BSDF. The file stays its own physical truth: :attr:`Origin.physical` names it
with its parameter values and content hash, and the physical tier renders it
(:mod:`reference.scene_file`).

Parameters: the file's numeric ``<default>`` values are the scene's parameters;
``load_scene("scene.xml", name=value)`` (``--set name=value``) passes new values to
Mitsuba's parser, and :meth:`Scene.with_parameters` reads the file again with them.

Mitsuba is imported inside :func:`read_mitsuba` (through :mod:`localmodel._platform`, which
selects the variant): ``import localmodel`` loads no renderer.
"""

from __future__ import annotations

import hashlib
import math
import os
import re
import xml.etree.ElementTree as ElementTree
from collections.abc import Mapping
from types import MappingProxyType

import numpy as np

from ..errors import SceneError
from . import mitsuba_rules as rules
from .model import GL_MAX_LIGHTS, Origin, Scene
from .validate import build

__all__ = ["read_mitsuba", "TESSELLATION_LEVEL", "UV_STRATA", "SHAPES", "BSDFS", "EMITTERS"]

TESSELLATION_LEVEL = 16
"""The GL tessellation of Mitsuba's analytic shapes: sphere slices = stacks, disk slices =
loops, cylinder slices = stacks, rectangle and cube divisions (a sweep varies it)."""

UV_STRATA = 16
"""A BSDF or emitter is evaluated at UV_STRATA² stratified (u, v) and its values averaged
(the mean of a texture; exact for untextured ones)."""

SHAPES = ("obj", "ply", "serialized", "sphere", "rectangle", "disk", "cube", "cylinder")
BSDFS = ("diffuse", "plastic", "roughplastic", "conductor", "roughconductor", "principled", "twosided",
         "dielectric", "thindielectric", "roughdielectric", "blendbsdf", "mask", "bumpmap", "normalmap")
EMITTERS = ("point", "spot", "directional", "constant", "envmap", "area")
_SPECTRA = ("uniform", "srgb", "d65", "regular", "irregular", "blackbody", "rawconstant")
_REFLECTION_ONLY = ("dielectric", "thindielectric", "roughdielectric")


# ---- Parameters and errors ------------------------------------------------------------------

def _numeric_defaults(path: str) -> dict[str, float]:
    """The numeric ``<default name= value=>`` of the file's root (ElementTree, after Mitsuba
    has parsed the file: only to list them)."""
    out = {}
    for d in ElementTree.parse(path).getroot().findall("default"):
        try:
            out[d.get("name")] = float(d.get("value"))
        except (TypeError, ValueError):
            pass
    return out


def _text(v: float) -> str:
    return str(int(v)) if float(v).is_integer() else repr(float(v))


_LOCATION = re.compile(r'^(?:At|While loading|Error while loading)\s+"?(.+?)"?\s+\(line (\d+), col (\d+)\):\s*')
_XML = re.compile(r'^Parsing of XML file "(.+?)" failed:\s*(.*?)\s*\(line (\d+), col (\d+)\)\s*$')


def _mitsuba_error(path: str, e: Exception) -> SceneError:
    """Mitsuba's parser error as one line: the file, the line and the rule."""
    text = re.sub(r"\[[\w./]+:\d+\]\s*", "", str(e))
    text = re.sub(r"\[PluginManager\]\s*", "", text)
    text = " ".join(part.strip().lstrip("- ").strip() for part in text.splitlines() if part.strip())
    text = text.replace(": :", ":")
    where = ""
    m = _XML.match(text)
    if m:
        file, rule, line, col = m.groups()
        text, where = f"malformed XML: {rule}", f"line {line}, col {col}"
    else:
        m = _LOCATION.match(text)
        if m:
            file, line, col = m.groups()
            text, where = text[m.end():], f"line {line}, col {col}"
        else:
            file = path
    if where and os.path.abspath(file) != os.path.abspath(path):
        where = f"{os.path.basename(file)} {where}"
    return SceneError(path, where, text)


# ---- One reading of a file ------------------------------------------------------------------

class _Reading:
    """The parser state of one file, its instantiated scene, and the node of every object."""

    def __init__(self, path: str, parameters: Mapping[str, float]):
        from .._platform import dr, mi

        self.mi, self.dr, self.path = mi, dr, path
        P = mi.parser
        config = P.ParserConfig(mi.variant())
        config.merge_meshes = False         # every shape of the file stays an object of its own
        config.merge_equivalent = False
        resolver = mi.file_resolver()
        saved = [str(p) for p in resolver]
        resolver.prepend(os.path.dirname(path))    # relative file names, as mi.load_file resolves them
        try:
            self.state = P.parse_file(config, path, **{k: _text(v) for k, v in parameters.items()})
            P.transform_all(config, self.state)
            # Instantiating consumes the nodes' properties: what the rules read is kept first.
            self.nodes = [_snapshot(P, self.state, node) for node in self.state.nodes]
            for i, node in enumerate(self.state.nodes):
                node.props.set_id(f"shadecmp.{i}")   # each object's id names its node
            self.scene = P.instantiate(config, self.state)
        except Exception as e:   # noqa: BLE001 - Mitsuba raises RuntimeError (and others) for any bad file
            raise _mitsuba_error(path, e) from None
        finally:
            resolver.clear()
            for folder in saved:
                resolver.append(folder)
        self.user_ids = {i: n["id"] for i, n in enumerate(self.nodes)}
        self.files = [str(f) for f in self.state.files]

    # ---- nodes ----

    def node_of(self, obj) -> int | None:
        oid = obj.id() if obj is not None else ""
        return int(oid.split(".", 1)[1]) if oid.startswith("shadecmp.") else None

    def plugin(self, i: int | None) -> str:
        return self.nodes[i]["plugin"] if i is not None else ""

    def type(self, i: int) -> str:
        return self.nodes[i]["type"]

    def children(self, i: int) -> list[tuple[str, int]]:
        return self.nodes[i]["children"]

    def subtree(self, i: int) -> list[int]:
        out, todo = [], [i]
        while todo:
            j = todo.pop()
            out.append(j)
            todo.extend(c for _, c in self.children(j))
        return out

    def prop(self, i: int | None, key: str, default=None):
        return default if i is None else self.nodes[i]["props"].get(key, default)

    def line(self, i: int | None) -> str:
        if i is None:
            return "added by Mitsuba"
        loc = self.nodes[i]["location"]
        m = re.search(r"\(line (\d+), col (\d+)\)", loc)
        file = loc[:m.start()].strip() if m else loc
        line = f"line {m.group(1)}" if m else loc
        return line if os.path.abspath(file) == self.path else f"{os.path.basename(file)} {line}"

    def element(self, kind: str, i: int | None, plugin: str | None = None) -> str:
        """``bsdf 'red' (diffuse, line 13)``: how the table names an element."""
        uid = self.user_ids.get(i, "") if i is not None else ""
        name = f" '{uid}'" if uid else ""
        return f"{kind}{name} ({plugin or self.plugin(i) or 'default'}, {self.line(i)})"

    def refuse(self, kind: str, i: int | None, why: str, plugin: str | None = None) -> SceneError:
        uid = self.user_ids.get(i, "") if i is not None else ""
        name = f" '{uid}'" if uid else ""
        return SceneError(self.path, self.line(i), f"{kind} plugin '{plugin or self.plugin(i)}'{name}: {why}")

    def hash(self) -> str:
        """SHA-256 of the file, the files it includes and every file a plugin reads."""
        h = hashlib.sha256()
        files = list(self.files)
        for node in self.nodes:
            if "filename" in node["props"]:
                f = str(node["props"]["filename"])
                files.append(f if os.path.isabs(f) else os.path.join(os.path.dirname(self.path), f))
        for f in dict.fromkeys(files):
            h.update(f.encode())
            try:
                with open(f, "rb") as fh:
                    h.update(hashlib.sha256(fh.read()).digest())
            except OSError:
                h.update(b"unreadable")
        return h.hexdigest()


def _snapshot(P, state, node) -> dict:
    """What the rules read of one parser node, as plain data: plugin, type, user id, file
    location, child nodes (by property name) and scalar properties (transforms as matrices)."""
    props, children, values = node.props, [], {}
    for key in props.keys():
        v = props[key]
        if type(v).__name__ == "ResolvedReference":
            children.append((key, v.index()))
        elif hasattr(v, "matrix"):             # a 4×4 (or a texture's 3×3) transform
            values[key] = np.array(v.matrix, dtype=np.float64).squeeze()
        elif isinstance(v, (bool, int, float, str)):
            values[key] = v
        else:
            values[key] = str(v)
    return {"plugin": props.plugin_name(), "type": str(node.type).rsplit(".", 1)[-1], "id": props.id(),
            "location": P.file_location(state, node), "children": children, "props": values}


# ---- Evaluating Mitsuba's objects --------------------------------------------------------------

def _matrix(transform) -> np.ndarray:
    return np.array(transform.matrix, dtype=np.float64).reshape(4, 4)


def _strata():
    t = (np.arange(UV_STRATA) + 0.5) / UV_STRATA
    u, v = np.meshgrid(t, t, indexing="ij")
    return u.ravel(), v.ravel()


def _surface_point(mi, dr, side: float):
    """UV_STRATA² surface interactions at the origin, normal +z, seen from ``side`` (±1)."""
    u, v = _strata()
    si = dr.zeros(mi.SurfaceInteraction3f, len(u))
    si.n = mi.Normal3f(0.0, 0.0, 1.0)
    si.sh_frame = mi.Frame3f(mi.Vector3f(0.0, 0.0, 1.0))
    si.wi = mi.Vector3f(0.0, 0.0, side)
    si.uv = mi.Point2f(mi.Float(u), mi.Float(v))
    si.t = mi.Float(1.0)
    return si, mi.Point2f(mi.Float(u), mi.Float(v))


def _normal_incidence(mi, dr, bsdf, side: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """(Kd, Ks) of a BSDF at normal incidence from ``side``: Kd = π·f_diffuse(n, n) (its
    diffuse components' value), Ks = the albedo of its glossy and delta reflection
    components (the mean of Mitsuba's sample weights over stratified samples), both
    averaged over stratified (u, v)."""
    si, xi = _surface_point(mi, dr, side)
    diffuse = mi.BSDFContext(mi.TransportMode.Radiance, mi.BSDFFlags.DiffuseReflection)
    f = bsdf.eval(diffuse, si, mi.Vector3f(0.0, 0.0, side))
    glossy = mi.BSDFContext(mi.TransportMode.Radiance, mi.BSDFFlags.GlossyReflection | mi.BSDFFlags.DeltaReflection)
    bs, w = bsdf.sample(glossy, si, mi.Float(0.5), xi)
    w = dr.select(dr.isfinite(w), w, 0.0)
    kd = np.array(f, dtype=np.float64).reshape(3, -1).mean(axis=1) * math.pi
    ks = np.array(w, dtype=np.float64).reshape(3, -1).mean(axis=1)
    return np.maximum(kd, 0.0), np.maximum(ks, 0.0)


def _alpha(mi, params) -> float | None:
    """A BSDF's microfacet roughness α from its traversed parameters (``alpha``, or
    √(α_u·α_v)); None for a smooth one. Textured values by their mean."""
    found = {}
    for key in params.keys():
        parts = [p for p in key.split(".") if p not in ("value", "data")]
        if parts and parts[-1] in ("alpha", "alpha_u", "alpha_v"):
            found.setdefault(parts[-1], float(np.mean(np.array(params[key], dtype=np.float64))))
    if "alpha" in found:
        return found["alpha"]
    if "alpha_u" in found and "alpha_v" in found:
        return math.sqrt(found["alpha_u"] * found["alpha_v"])
    return None


def _mean_radiance(mi, dr, emitter) -> np.ndarray:
    """The mean radiance of an area emitter over its (u, v), seen along its normal."""
    si, _ = _surface_point(mi, dr, 1.0)
    return np.array(emitter.eval(si), dtype=np.float64).reshape(3, -1).mean(axis=1)


def _environment_mean(mi, dr, emitter, n: int = 256) -> np.ndarray:
    """The mean radiance of an environment over the sphere of directions (solid-angle
    weighted: n × 2n stratified uniform directions)."""
    i, j = np.meshgrid((np.arange(n) + 0.5) / n, (np.arange(2 * n) + 0.5) / (2 * n), indexing="ij")
    z = 1.0 - 2.0 * i.ravel()
    phi = 2.0 * math.pi * j.ravel()
    r = np.sqrt(np.maximum(1.0 - z * z, 0.0))
    d = mi.Vector3f(mi.Float(r * np.cos(phi)), mi.Float(r * np.sin(phi)), mi.Float(z))
    si = dr.zeros(mi.SurfaceInteraction3f, len(z))
    si.wi = -d
    return np.array(emitter.eval(si), dtype=np.float64).reshape(3, -1).mean(axis=1)


# ---- The reader ---------------------------------------------------------------------------------

def read_mitsuba(path: str, parameters: Mapping[str, float]) -> Scene:
    """Read a Mitsuba 3 XML scene (see the module notes); ``parameters`` set its numeric
    ``<default>`` values. Raises :class:`SceneError` (one line: the file, the line and the
    rule) for a file Mitsuba cannot read and for a plugin GL cannot express."""
    path = os.path.abspath(os.fspath(path))
    try:
        defaults = _numeric_defaults(path)
    except ElementTree.ParseError:
        defaults = None                 # malformed: Mitsuba's parser says where and why
    for key in parameters if defaults is not None else ():
        if key not in defaults:
            raise SceneError(path, "parameters", f"{key!r} is not a numeric <default> of the file "
                                                 f"(its numeric defaults: {', '.join(defaults) or 'none'})")
    reading = _Reading(path, parameters)
    values = {**defaults, **{k: float(v) for k, v in parameters.items()}}
    doc, rows, notes, integrator = _document(reading)
    doc["parameters"] = defaults
    physical = MappingProxyType({"mitsuba": path, "parameters": MappingProxyType(values), "sha256": reading.hash(),
                                 "integrator": MappingProxyType(integrator)})
    origin = Origin(format="mitsuba", path=path, mapping=tuple(MappingProxyType(r) for r in rows),
                    notes=tuple(notes), physical=physical)
    return build(doc, path, parameters, os.path.dirname(path), origin, rebuild=_rebuild)


def _rebuild(doc, source, params, base_dir, origin, reread=False) -> Scene:
    """:meth:`Scene.with_parameters` reads the file again with the new ``<default>``
    values; :meth:`Scene.edited` builds the edited document with the file's values."""
    if reread:
        return read_mitsuba(origin.path, params)
    if any(float(v) != origin.physical["parameters"].get(k) for k, v in params.items()):
        raise SceneError(source, "parameters", "an edited Mitsuba scene keeps its file's <default> values; "
                                               "set them with with_parameters (which reads the file again)")
    return build(doc, source, params, base_dir, origin, rebuild=_rebuild)


def _document(rd: _Reading) -> tuple[dict, list[dict], list[str], dict]:
    """The GL scene document of a reading, its mapping rows, notes and integrator."""
    mi, dr = rd.mi, rd.dr
    rows: list[dict] = []
    notes: list[str] = []

    def row(element: str, gl: str, rule: str, exact: bool) -> None:
        rows.append({"element": element, "gl": gl, "rule": rule, "exact": bool(exact)})

    for i in range(len(rd.nodes)):
        if rd.type(i) in ("Medium", "PhaseFunction"):
            raise rd.refuse("medium", i, "GL draws no participating media: refused")

    # ---- Sensor ----
    sensors = rd.scene.sensors()
    if not sensors:
        raise SceneError(rd.path, "", "the scene has no sensor (Mitsuba cannot render it either): add a perspective sensor")
    sensor = sensors[0]
    si_node = rd.node_of(sensor)
    plugin = rd.plugin(si_node) or "perspective"
    if plugin != "perspective":
        raise rd.refuse("sensor", si_node, "GL's camera is gluLookAt + gluPerspective: only 'perspective' "
                                           "sensors are read", plugin)
    if len(sensors) > 1:
        notes.append(f"{len(sensors)} sensors: shadecmp uses the first, {rd.element('sensor', si_node, plugin)}")
    sp = mi.traverse(sensor)
    film = sensor.film()
    width, height = (int(x) for x in film.size())
    if tuple(int(x) for x in film.crop_size()) != (width, height):
        raise rd.refuse("sensor", si_node, "its film is cropped; GL renders the whole film: refused", plugin)
    if float(sp["principal_point_offset_x"][0]) or float(sp["principal_point_offset_y"][0]):
        raise rd.refuse("sensor", si_node, "a principal point offset has no gluPerspective counterpart: refused",
                        plugin)
    try:
        camera, gl = rules.camera(_matrix(sensor.world_transform()), float(sp["x_fov"][0]), width, height,
                                  float(sp["near_clip"]), float(sp["far_clip"]))
    except ValueError as e:
        raise rd.refuse("sensor", si_node, f"{e}: refused", plugin) from None
    fov, axis = rd.prop(si_node, "fov"), rd.prop(si_node, "fov_axis", "x")
    row(rd.element("sensor", si_node, plugin), gl,
        f"perspective → gluLookAt(to_world's translation, +z, +y) + gluPerspective (fov {fov if fov is not None else 'from focal_length'}, "
        f"fov_axis {axis} → fovy; film {width}×{height}; near_clip, far_clip)", True)
    rfilter = film.rfilter().class_name()
    notes.append(f"the film's {rfilter} reconstruction filter is not used: both tiers and GL take one sample "
                 "per pixel centre (or k×k strata, box filtered)")

    # ---- Integrator ----
    integrator = rd.scene.integrator()
    in_node = rd.node_of(integrator)
    itype = rd.plugin(in_node) or "path"
    settings = {"type": itype,
                "max_depth": int(rd.prop(in_node, "max_depth", -1 if itype != "direct" else 2)),
                "rr_depth": int(rd.prop(in_node, "rr_depth", 5)),
                "hide_emitters": bool(rd.prop(in_node, "hide_emitters", False))}
    row(rd.element("integrator", in_node, itype), "none (GL is a local model)",
        f"the physical tier renders the file with its integrator ({itype}, max_depth {settings['max_depth']})", True)

    # ---- Shapes, their BSDFs and area emitters ----
    objects, lights, areas = [], [], []
    two_side = False
    for shape in rd.scene.shapes():
        k = rd.node_of(shape)
        kind = rd.plugin(k) or shape.class_name().lower()
        if kind not in SHAPES and not (shape.is_mesh() and "vertex_positions" in mi.traverse(shape)):
            why = ("instancing is not flattened: refused" if kind in ("instance", "shapegroup")
                   else f"GL draws only {', '.join(SHAPES)}: refused")
            raise rd.refuse("shape", k, why, kind)
        if rd.prop(k, "flip_normals", False):
            raise rd.refuse("shape", k, "flip_normals has no GL counterpart here: refused", kind)
        obj, triangles = _shape(mi, rd, shape, k, kind, row)
        material, back, bsdf_rows = _bsdf(mi, dr, rd, shape, k, notes)
        rows.extend(bsdf_rows)
        if any(back["diffuse"]) or any(back["specular"]):
            two_side = True
        emitter = shape.emitter()
        if emitter is not None:
            e_node = rd.node_of(emitter)
            Le = _mean_radiance(mi, dr, emitter)
            material["emission"] = [float(x) for x in Le]
            areas.append((e_node, triangles, Le, len(objects)))
            if any(n for j in rd.subtree(e_node)[1:] if (n := rd.plugin(j)) not in _SPECTRA):
                notes.append(f"{rd.element('emitter', e_node)}: its textured radiance is replaced by its mean")
        obj["material"], obj["back"] = material, back
        objects.append(obj)
    if not objects:
        raise SceneError(rd.path, "", "the scene has no shapes; there is nothing for GL to draw")
    seen = set()
    rows[:] = [r for r in rows if (key := tuple(r.values())) not in seen and not seen.add(key)]  # a shared BSDF once

    # ---- Emitters ----
    ambient = np.zeros(3)
    delta = []
    for emitter in rd.scene.emitters():
        k = rd.node_of(emitter)
        kind = rd.plugin(k) or emitter.class_name()
        if kind == "area":
            continue
        if kind not in EMITTERS:
            raise rd.refuse("emitter", k, f"GL has point, spot, directional lights and a global ambient: "
                                          f"shadecmp reads {', '.join(EMITTERS)}: refused", kind)
        ep = mi.traverse(emitter)
        m = _matrix(emitter.world_transform())
        if kind == "point":
            position = np.array(ep["position"], dtype=np.float64).reshape(-1) if "position" in ep else m[:3, 3]
            light, gl = rules.point_light(position, _spectrum(ep, "intensity"))
            row(rd.element("emitter", k, kind), f"GL_LIGHT{len(delta)}: {gl}",
                "point → positional light, attenuation (0, 0, 1), Ld = I/π", True)
            delta.append(light)
        elif kind == "spot":
            texture = dict(rd.children(k)).get("texture") if k is not None else None
            if texture is not None and rd.plugin(texture) not in _SPECTRA:
                raise rd.refuse("emitter", k, "a projected texture has no GL counterpart: refused", kind)
            try:
                light, gl, exact = rules.spot_light(m, _spectrum(ep, "intensity"), float(ep["cutoff_angle"][0]),
                                                    float(ep["beam_width"][0]))
            except ValueError as e:
                raise rd.refuse("emitter", k, f"{e}: refused", kind) from None
            row(rd.element("emitter", k, kind), f"GL_LIGHT{len(delta)}: {gl}",
                "spot → spotlight, Mitsuba's linear falloff fitted by cosᵉ (solid-angle weighted least squares)",
                exact)
            delta.append(light)
        elif kind == "directional":
            light, gl = rules.directional_light(m[:3, 2], _spectrum(ep, "irradiance"))
            row(rd.element("emitter", k, kind), f"GL_LIGHT{len(delta)}: {gl}",
                "directional → w = 0 light, Ld = E/π", True)
            delta.append(light)
        else:                                   # constant, envmap
            L = _environment_mean(mi, dr, emitter)
            ambient += L
            exact = kind == "constant"
            row(rd.element("emitter", k, kind), f"global ambient += {rules._fmt(L)}",
                "constant → global ambient (its radiance)" if exact else
                "envmap → global ambient (its mean radiance over the sphere)", exact)
            notes.append(f"{rd.element('emitter', k, kind)}: GL's global ambient stands for it"
                         + (" by its mean radiance over the sphere" if not exact else "")
                         + "; GL's ambient is unoccluded and reaches every surface alike (an approximation)")
    lights = list(delta)
    free = max(GL_MAX_LIGHTS - len(delta), 0)
    for e_node, (P, F), Le, index in areas:
        share = free // len(areas) if areas else 0
        grid = max(1, min(rules.AREA_LIGHT_GRID, int(math.isqrt(max(share, 1)))))
        group, how = rules.area_lights(P, F, Le, grid)
        first = len(lights)
        lights.extend(group)
        ids = f"GL_LIGHT{first}" + (f"–{first + len(group) - 1}" if len(group) > 1 else "")
        row(rd.element("emitter", e_node, "area"), f"{ids}: {how}; its surface (object {index}) drawn with "
            f"GL emission {rules._fmt(Le)}", "area → GL lights carrying its power (an approximation), and emission",
            False)
        notes.append(f"{rd.element('emitter', e_node, 'area')}: GL has no area lights; {len(group)} point-like "
                     "light(s) carry its power, exact only far from it (no penumbrae, no near-field falloff)")
    options = {"normalize": True, "specular": "blinn"}
    if len(lights) > GL_MAX_LIGHTS:
        options |= {"extended": True, "max_lights": len(lights)}
        notes.append(f"{len(lights)} GL lights, more than GL_MAX_LIGHTS = {GL_MAX_LIGHTS}: options.extended "
                     "(real OpenGL cannot draw this scene)")
    if not lights and not ambient.any():
        notes.append("the scene has no emitter GL can express: the GL images are black")
    row("light model", f"global ambient {rules._fmt(ambient)}, local_viewer, two_side {str(two_side).lower()}",
        "ambient: the environment's radiance (0 without one); local viewer (Mitsuba's view direction is the "
        "true one); two-sided lighting where some BSDF has a back side (one-sided BSDFs get a black back)", True)
    if not two_side:
        for obj in objects:
            del obj["back"]
    if any(float(o["material"]["shininess"]) >= rules.GL_SHININESS_MAX for o in objects):
        notes.append("a lobe sharper than GL's shininess 128 (a mirror, or α < 0.124) is drawn at 128")
    name = os.path.splitext(os.path.basename(rd.path))[0] or "scene"
    doc = {
        "name": name,
        "description": f"Mitsuba 3 scene {os.path.basename(rd.path)}: {len(objects)} shapes, "
                       f"{len(rd.scene.emitters())} emitters, integrator {itype}.",
        "notes": "Read by localmodel.scene.mitsuba with Mitsuba's parser; the GL scene follows the rules of "
                 "docs/format-mitsuba.md (the mapping table), the physical tier renders the file itself.",
        "camera": camera,
        "light_model": {"ambient": [float(x) for x in ambient], "local_viewer": True, "two_side": two_side},
        "options": options,
        "lights": lights,
        "objects": objects,
    }
    return doc, rows, notes, settings


def _spectrum(params, key: str) -> np.ndarray:
    """An RGB value from a traversed ``key.value`` (a uniform value is grey)."""
    v = np.array(params[f"{key}.value"], dtype=np.float64).reshape(-1)
    return np.repeat(v[:1], 3) if v.size == 1 else v[:3]


def _shape(mi, rd: _Reading, shape, k, kind: str, row) -> tuple[dict, tuple[np.ndarray, np.ndarray]]:
    """One GL object of a Mitsuba shape (without its material) and its world-space
    triangles (for area emitters)."""
    from .. import geometry

    L = TESSELLATION_LEVEL
    element = rd.element("shape", k, kind)
    analytic = {"sphere": ({"shape": "sphere", "radius": 1.0, "slices": L, "stacks": L},
                           lambda: geometry.sphere(1.0, L, L), "GL sphere (radius 1) of the shape's to_world"),
                "disk": ({"shape": "disk", "radius": 1.0, "slices": L, "loops": L},
                         lambda: geometry.disk(1.0, L, L), "GL disk (radius 1) of the shape's to_world"),
                "cylinder": ({"shape": "cylinder", "radius": 1.0, "height": 1.0, "slices": L, "stacks": L},
                             lambda: geometry.cylinder(1.0, 1.0, L, L),
                             "GL cylinder (radius 1, height 1) of the shape's to_world (p0, p1, radius)"),
                "rectangle": ({"shape": "rectangle", "width": 2.0, "height": 2.0, "divisions": L},
                              lambda: geometry.rectangle(2.0, 2.0, L), "GL rectangle [-1, 1]² of the shape's to_world"),
                "cube": ({"shape": "cube", "size": 2.0, "divisions": L},
                         lambda: geometry.cube(2.0, L), "GL cube [-1, 1]³ of the shape's to_world")}
    if kind in analytic:
        obj, mesh, what = analytic[kind]
        if kind == "cube":      # a mesh in Mitsuba, its vertices already in world space
            m = rd.prop(k, "to_world", np.eye(4))
        else:
            m = _matrix(mi.traverse(shape)["to_world"])
        obj = dict(obj) | {"transform": [{"matrix": m.tolist()}]}
        g = mesh()
        P = g.positions @ m[:3, :3].T + m[:3, 3]
        row(element, f"{what}, tessellation {L}", f"{kind} → GL {kind}, tessellated (the sweep's level); "
            "the exact tier takes its true surface", True)
        return obj, (P, g.faces)
    params = mi.traverse(shape)
    P = np.array(params["vertex_positions"], dtype=np.float64).reshape(-1, 3)
    F = np.array(params["faces"], dtype=np.int64).reshape(-1, 3)
    if shape.has_vertex_normals():
        N = np.array(params["vertex_normals"], dtype=np.float64).reshape(-1, 3)
        obj = {"shape": "mesh", "positions": P, "faces": F, "normals": N, "surface": "mesh"}
        how = "its vertex normals"
    else:       # Mitsuba shades it with its face normals: one vertex per corner
        p = P[F]
        n = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
        n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-300)
        obj = {"shape": "mesh", "positions": p.reshape(-1, 3), "faces": np.arange(3 * len(F)).reshape(-1, 3),
               "normals": np.repeat(n, 3, axis=0), "surface": "mesh"}
        how = "face normals (one vertex per corner: the mesh has no vertex normals)"
    row(element, f"GL mesh, {len(F)} triangles in world space, {how}",
        "mesh → its Mitsuba buffers (world space); the exact tier takes its triangles as the surface", True)
    return obj, (P, F)


def _bsdf(mi, dr, rd: _Reading, shape, k, notes: list[str]) -> tuple[dict, dict, list[dict]]:
    """The front and back GL materials of a shape's BSDF and its table row."""
    bsdf = shape.bsdf()
    b = rd.node_of(bsdf)
    element = rd.element("bsdf", b) if b is not None else f"bsdf of {rd.element('shape', k)} (Mitsuba's default diffuse 0.5)"
    nodes = rd.subtree(b) if b is not None else []
    plugins = [(j, rd.plugin(j)) for j in nodes]
    for j, p in plugins:
        if rd.type(j) == "BSDF" and p not in BSDFS:
            why = ("an invisible surface (a medium's boundary): refused" if p == "null"
                   else f"GL's material is ambient/diffuse/specular/shininess; shadecmp maps {', '.join(BSDFS)}: refused")
            raise rd.refuse("bsdf", j, why, p)
    textures = [(j, p) for j, p in plugins if rd.type(j) == "Texture" and p not in _SPECTRA]
    for j, p in textures:
        notes.append(f"{rd.element('texture', j, p)} in {element}: replaced by its mean over (u, v)")
    names = {p for _, p in plugins}
    top = rd.plugin(b) if b is not None else "diffuse"
    params = mi.traverse(bsdf)
    if "principled" in names:
        if top != "principled" and top != "twosided":
            raise rd.refuse("bsdf", b, "a principled BSDF nested in another is not mapped: refused", top)
        kd, ks = _principled(params)
        back_kd, back_ks = (kd, ks) if top == "twosided" else (np.zeros(3), np.zeros(3))
        rough = [float(np.mean(np.array(params[key]))) for key in params.keys() if key.split(".")[-2:] in
                 (["roughness", "value"], ["roughness"])]
        alpha = rough[0] ** 2 if rough else None
        for key, what in (("clearcoat", "clearcoat"), ("sheen", "sheen"), ("anisotropic", "anisotropy"),
                          ("spec_trans", "transmission"), ("flatness", "flatness")):
            vals = [float(np.mean(np.array(params[x]))) for x in params.keys() if key in x.split(".")]
            if vals and vals[0] > 0:
                notes.append(f"{element}: its {what} ({vals[0]:g}) is not in the GL material")
        rule = ("principled → Kd = base_color·(1 − metallic)·(1 − spec_trans), Ks = its Fresnel reflectance "
                "at normal incidence, shininess 2/α² − 2 with α = roughness² (peak matching)")
    else:
        kd, ks = _normal_incidence(mi, dr, bsdf, 1.0)
        back_kd, back_ks = _normal_incidence(mi, dr, bsdf, -1.0)
        alpha = _alpha(mi, params)
        rule = {
            "diffuse": "diffuse → Kd = reflectance, Ks = 0 (exact)",
            "twosided": "twosided → two-sided lighting: front and back materials of its BSDF(s)",
        }.get(top, f"{top} → Kd = π·f_diffuse(n, n), Ks = its lobe's albedo at normal incidence (Mitsuba's "
                   "own values), shininess 2/α² − 2 (peak matching; 128 for a smooth lobe)")
        for j, p in plugins:
            if p in _REFLECTION_ONLY:
                notes.append(f"{rd.element('bsdf', j, p)}: GL cannot refract; shadecmp draws its reflection only")
            elif p in ("mask", "bumpmap", "normalmap"):
                notes.append(f"{rd.element('bsdf', j, p)}: its {'opacity' if p == 'mask' else 'normal perturbation'} "
                             "is replaced by its mean effect at normal incidence")
            elif p == "blendbsdf":
                notes.append(f"{rd.element('bsdf', j, p)}: the blend of its BSDFs' GL materials at its mean weight")
    material = rules.material(kd, ks, alpha)
    back = rules.material(back_kd, back_ks, alpha)
    exact = names <= {"diffuse", "twosided"} and not textures
    gl = (f"ambient {rules._fmt(material['ambient'])}, diffuse {rules._fmt(material['diffuse'])}, specular "
          f"{rules._fmt(material['specular'])}, shininess {material['shininess']:.4g}")
    if any(back["diffuse"]) or any(back["specular"]):
        gl += f"; back: diffuse {rules._fmt(back['diffuse'])}, specular {rules._fmt(back['specular'])}"
    row = {"element": element, "gl": gl, "rule": rule, "exact": bool(exact)}
    return material, back, [row]


def _principled(params) -> tuple[np.ndarray, np.ndarray]:
    def value(name: str, default: float) -> np.ndarray:
        for key in params.keys():
            parts = [p for p in key.split(".") if p not in ("value", "data")]
            if parts and parts[-1] == name:
                a = np.array(params[key], dtype=np.float64)
                a = a.reshape(-1, a.shape[-1]).mean(axis=0) if a.ndim == 3 else a.reshape(-1)   # a bitmap: its mean
                return a if name == "base_color" else np.array([float(a.mean())])
        return np.array([default])

    base = value("base_color", 0.5)
    base = np.repeat(base[:1], 3) if base.size != 3 else base
    return rules.principled_reflectances(base, float(value("metallic", 0.0)[0]), float(value("specular", 0.5)[0]),
                                         float(value("spec_tint", 0.0)[0]), float(value("spec_trans", 0.0)[0]))
