"""The OBJ format with its MTL materials: a Wavefront file becomes a scene document.

The file is read by :mod:`localmodel.wavefront` (tinyobjloader for its structure, numpy for
its numbers, the MTL line by line). Its faces become **one object per material**
(``usemtl``), in order of first use, each a ``mesh`` object ``{ shape = "mesh", path =
"box.obj", usemtl = "red" }`` (``usemtl = ""``: the faces that name no material the MTL
files define). Each MTL material becomes GL state by the rules of :func:`mtl_material`
(the illumination models 0, 1 and 2 are OpenGL's own model, exactly).

An OBJ file given alone (:func:`obj_scene_document`) gets shadecmp's camera and lights
(:mod:`~localmodel.scene.builders`); a TOML scene gets the file's materials with
``materials = "file"`` on a mesh object (:func:`expand_file_materials`), and sets its own
camera and lights.
"""

from __future__ import annotations

import copy
import os
import warnings
from collections.abc import Mapping

import numpy as np

from .. import geometry, wavefront
from ..errors import SceneError
from .builders import (
    CHOSEN_NOTE,
    DEFAULT_LIGHTS,
    DEFAULT_MATERIAL,
    default_camera,
    inward_note,
)

__all__ = ["mtl_material", "obj_parts", "obj_scene_document", "expand_file_materials", "read_obj_file",
           "part_index", "MTL_DEFAULTS", "GL_MAX_SHININESS"]

GL_MAX_SHININESS = 128.0
"""OpenGL's largest ``GL_SHININESS`` (MTL's ``Ns`` goes to 1000)."""

MTL_DEFAULTS = {"Ka": (0.2, 0.2, 0.2), "Kd": (0.8, 0.8, 0.8), "Ks": (0.0, 0.0, 0.0), "Ke": (0.0, 0.0, 0.0),
                "Ns": 0.0, "illum": 2, "d": 1.0}
"""What a statement an MTL material leaves out takes: OpenGL's default material (the MTL
format names no defaults), and illumination model 2."""

_ILLUM_NAMES = {0: "colour on, ambient off", 1: "colour on, ambient on", 2: "highlight on",
                3: "reflection on, ray trace on", 4: "transparency: glass on, reflection: ray trace on",
                5: "reflection: Fresnel on, ray trace on", 6: "transparency: refraction on, reflection: Fresnel off, "
                "ray trace on", 7: "transparency: refraction on, reflection: Fresnel on, ray trace on",
                8: "reflection on, ray trace off", 9: "transparency: glass on, reflection: ray trace off",
                10: "casts shadows onto invisible surfaces"}


def _rgb(v) -> list[float]:
    return [float(x) for x in v[:3]]


def _text(v) -> str:
    return "[" + ", ".join(f"{x:.4g}" for x in v) + "]"


def mtl_material(m: wavefront.MtlMaterial | None, extended: bool = False) -> tuple[dict, dict, list[str]]:
    """The GL state of one MTL material: ``(fields, row, notes)``.

    ``fields`` are an object's document fields (``material``, and for illum 0 ``lit`` and
    ``color``); ``row`` its mapping-table row; ``notes`` one sentence per approximation.

    Rules (linear RGB as the file gives it; a statement left out takes
    :data:`MTL_DEFAULTS`):

    ======== ================================================================ =======
    illum    GL state                                                          exact
    ======== ================================================================ =======
    0        unlit: ``lit = false``, ``color = Kd``                            yes
    1        ambient Ka, diffuse Kd, specular 0, shininess 0, emission Ke      yes
    2        ambient Ka, diffuse Kd, specular Ks, shininess Ns, emission Ke    yes
    3–10     as 2; reflection, refraction and ray tracing are left out          no
    ======== ================================================================ =======

    ``Ns`` above 128 (OpenGL's largest shininess) becomes 128 with a warning, unless
    ``extended``; ``d`` < 1 (or ``Tr`` > 0) is drawn opaque (no blending); texture maps
    are not drawn (their material's colours are); ``Tf``, ``Ni`` and the PBR extension's
    statements are left out. None (faces with no material): shadecmp's default material.
    """
    if m is None:
        return ({"material": dict(DEFAULT_MATERIAL)},
                {"element": "faces with no MTL material", "gl": f"diffuse {_text(DEFAULT_MATERIAL['diffuse'])}, "
                 f"specular {_text(DEFAULT_MATERIAL['specular'])}, shininess {DEFAULT_MATERIAL['shininess']:g}",
                 "rule": "shadecmp's default material (chosen)", "exact": False}, [])
    v = {**MTL_DEFAULTS, **m.values}
    illum, notes, exact = int(v["illum"]), [], True
    where = f"material '{m.name}' ({os.path.basename(m.path)}, line {m.line})"
    ka, kd, ks, ke, ns = _rgb(v["Ka"]), _rgb(v["Kd"]), _rgb(v["Ks"]), _rgb(v["Ke"]), float(v["Ns"])
    if illum == 0:
        fields = {"lit": False, "color": kd}
        gl, rule = f"unlit, color Kd {_text(kd)}", "illum 0 (colour on, ambient off): the unlit colour Kd"
    else:
        if illum == 1:
            ks, ns = [0.0, 0.0, 0.0], 0.0
        if ns > GL_MAX_SHININESS and not extended:
            notes.append(f"{where}: Ns {ns:g} is above OpenGL's largest shininess 128: clamped to 128 "
                         "(options.extended = true keeps it)")
            warnings.warn(f"{m.path}: {where}: Ns {ns:g} clamped to OpenGL's 128 (options.extended = true keeps it)",
                          stacklevel=3)
            ns, exact = GL_MAX_SHININESS, False
        if ns < 0.0:
            raise wavefront.ObjSyntaxError(m.path, m.line, f"material '{m.name}': Ns must be >= 0 (got {ns:g})")
        fields = {"material": {"ambient": ka, "diffuse": kd, "specular": ks, "shininess": ns, "emission": ke}}
        gl = (f"ambient {_text(ka)}, diffuse {_text(kd)}, specular {_text(ks)}, shininess {ns:g}"
              + (f", emission {_text(ke)}" if any(ke) else ""))
        rule = {1: "illum 1 (colour on, ambient on): Ka, Kd, Ke; no specular",
                2: "illum 2 (highlight on): Ka, Kd, Ks, Ns, Ke: OpenGL's model (Blinn's half vector)"}.get(illum)
        if rule is None:
            rule = f"illum {illum} ({_ILLUM_NAMES[illum]}) drawn as illum 2: GL has no reflection or refraction"
            notes.append(f"{where}: illum {illum} ({_ILLUM_NAMES[illum]}) is drawn as illum 2; its reflection, "
                         "refraction or shadows are left out")
            exact = False
    dissolve = min(float(v["d"]), 1.0 - float(m.values.get("Tr", 0.0)))
    if dissolve < 1.0:
        notes.append(f"{where}: dissolve {dissolve:g} is drawn opaque (there is no blending)")
        exact = False
    for key, name in m.maps.items():
        notes.append(f"{where}: {key} '{name}' is not drawn (no textures): its material's colours are")
        exact = False
    left = sorted({k for k in ("Tf", "Ni", "Pr", "Pm", "Ps", "Pc", "Pcr", "aniso", "anisor") if k in m.values}
                  | {k for k, _ in m.ignored})
    if left:
        notes.append(f"{where}: {', '.join(left)} left out (not part of OpenGL's lighting)")
    return fields, {"element": where, "gl": gl, "rule": rule, "exact": exact}, notes


def read_obj_file(path: str, source: str, field: str) -> wavefront.ObjFile:
    """:func:`localmodel.wavefront.read_obj`, its errors as :class:`SceneError`: for the
    OBJ file given alone (``source == path``) ``path: line N: rule``, else naming the
    scene's field and the file."""
    try:
        return wavefront.read_obj(path)
    except wavefront.ObjSyntaxError as e:
        if os.path.abspath(source) == os.path.abspath(e.path):
            raise SceneError(source, e.where, e.rule) from None
        where = f"{e.where}: " if e.where else ""
        raise SceneError(source, field, f"malformed file {e.path}: {where}{e.rule}") from None


def obj_parts(obj: wavefront.ObjFile, extended: bool, source: str) -> tuple[list[dict], list[dict], list[str]]:
    """``(objects, rows, notes)``: one object document per material part of ``obj`` (its
    ``usemtl`` and GL fields, no ``shape`` or ``path``), the mapping rows and the notes."""
    objects, rows, notes = [], [], list(obj.notes)
    for p in obj.mtl_missing:
        notes.append(f"{os.path.basename(obj.path)}: the MTL file {os.path.basename(p)} (mtllib) is not there: "
                     "its materials take shadecmp's default material")
    for k, name in enumerate(obj.parts):
        try:
            fields, row, more = mtl_material(obj.materials.get(name) if name is not None else None, extended)
        except wavefront.ObjSyntaxError as e:
            raise SceneError(source, e.where, f"{e.path}: {e.rule}") from None
        count = int(np.sum(obj.face_sizes[obj.face_parts == k] - 2))
        row = {**row, "element": f"{row['element']}: {count} triangle{'s' if count != 1 else ''}"}
        objects.append({"usemtl": name or "", **fields})
        rows.append(row)
        notes += more
    return objects, rows, notes


def obj_scene_document(path: str) -> tuple[dict, dict]:
    """The scene document of an OBJ file given alone, and what :class:`Origin` records
    (``chosen``, ``mapping``, ``notes``).

    One object per material part; the camera, lights and global ambient shadecmp's
    (:func:`~localmodel.scene.builders.default_camera`,
    :data:`~localmodel.scene.builders.DEFAULT_LIGHTS`), and a note where the mesh is a
    room seen from outside (:func:`~localmodel.scene.builders.inward_note`). The image size
    is the parameters ``width`` and ``height`` (512 each); a file of one part has the
    parameter ``triangles`` too (``--set triangles=N`` simplifies it), as a PLY file given
    alone does.
    """
    path = os.path.abspath(path)
    obj = read_obj_file(path, path, "")
    parts, rows, notes = obj_parts(obj, False, path)
    whole = geometry.load_mesh(path, source=path, field="objects[0]")
    camera = default_camera(whole.positions, path)
    chosen = ["camera", "lights"] + (["material"] if None in obj.parts else [])
    rows.insert(0, {"element": "camera and lights (the file has none)", "gl": "gluLookAt framing the mesh, fovy 30; "
                    "two directional lights in the eye frame; global ambient 0.2", "rule": "chosen by shadecmp",
                    "exact": False})
    room = inward_note(whole.positions, whole.faces, camera["eye"], os.path.basename(path))
    if room:
        notes.append(room)
    name = os.path.splitext(os.path.basename(path))[0] or "mesh"
    doc = {
        "name": name,
        "description": f"The OBJ file {os.path.basename(path)} ({len(whole.faces)} triangles, {len(parts)} "
                       f"material{'s' if len(parts) != 1 else ''}) with a camera and lights chosen by shadecmp.",
        "notes": f"Made by localmodel.load_scene from an OBJ file alone (localmodel.scene.obj): {CHOSEN_NOTE}.",
        "camera": camera,
        "lights": [dict(light) for light in DEFAULT_LIGHTS],
        "objects": [{"shape": "mesh", "path": path, **part} for part in parts],
    }
    doc["parameters"] = {"width": float(camera["width"]), "height": float(camera["height"])}
    doc["camera"].update(width="$width", height="$height")
    if len(parts) == 1:
        doc["parameters"]["triangles"] = float(len(whole.faces))
        doc["objects"][0]["triangles"] = "$triangles"
    return doc, {"chosen": tuple(chosen), "mapping": tuple(rows), "notes": tuple(notes)}


_FROM_FILE = ("material", "lit", "color")


def expand_file_materials(doc: dict, source: str, base_dir: str | None) -> tuple[dict, list[dict], list[str]]:
    """``doc`` with each mesh object that says ``materials = "file"`` replaced by one object
    per material part of its OBJ file, and the mapping rows and notes; ``doc`` itself is
    not changed (returned as is when no object says it).

    Each part keeps the object's other fields (transform, vertex_normals, back, physical,
    ...); the part's MTL material sets ``material`` (and, for illum 0, ``lit = false``
    and ``color``). The object's own ``[objects.material]`` is the material of the faces
    that name no MTL material, instead of shadecmp's default; its own ``lit`` and
    ``color``, where given, hold for every part. ``triangles`` and ``reference`` (one
    count, one finer mesh for the whole file) are refused there; give a part its own
    object to set them.
    """
    objects = doc.get("objects")
    if not isinstance(objects, list) or not any(isinstance(o, Mapping) and "materials" in o for o in objects):
        return doc, [], []
    extended = isinstance(doc.get("options"), Mapping) and doc["options"].get("extended") is True
    out, rows, notes = [], [], []
    for i, o in enumerate(objects):
        if not (isinstance(o, Mapping) and "materials" in o):
            out.append(o)
            continue
        where = f"objects[{i}]"
        if o["materials"] != "file":
            raise SceneError(source, f"{where}.materials", f"must be \"file\" (the OBJ file's MTL materials) or left "
                                                           f"out (got {o['materials']!r})")
        p = o.get("path")
        if o.get("shape") != "mesh" or not isinstance(p, str) or not p.lower().endswith(".obj"):
            raise SceneError(source, f"{where}.materials", "materials = \"file\" needs shape = \"mesh\" and the path of "
                                                           "an .obj file")
        for key in ("triangles", "reference", "usemtl"):
            if key in o:
                raise SceneError(source, f"{where}.{key}", "cannot be given with materials = \"file\" (one object per "
                                                           "material of the file): give a part its own object")
        full = p if os.path.isabs(p) or base_dir is None else os.path.join(base_dir, p)
        if not os.path.isfile(full):
            raise SceneError(source, f"{where}.path", f"mesh file not found: {full}")
        obj = read_obj_file(full, source, f"{where}.path")
        parts, part_rows, part_notes = obj_parts(obj, extended, source)
        base = {k: copy.deepcopy(v) for k, v in o.items() if k != "materials"}
        for part, row in zip(parts, part_rows):
            entry = dict(base)
            own = part["usemtl"] == "" and "material" in o
            for key in _FROM_FILE:
                if key in part and not (key in ("lit", "color") and key in o) and not own:
                    entry[key] = part[key]
            entry["usemtl"] = part["usemtl"]
            entry["path"] = os.path.abspath(full)        # the expanded document loads from anywhere
            out.append(entry)
            rows.append({**row, "element": f"{where} {row['element']}"} if not own else
                        {"element": f"{where} faces with no MTL material", "gl": "the object's own [objects.material]",
                         "rule": "materials = \"file\": the TOML material holds where the file names none",
                         "exact": True})
        notes += part_notes
    return {**doc, "objects": out}, rows, notes


def part_index(obj: wavefront.ObjFile, usemtl: str) -> int | None:
    """The index of the part whose faces use material ``usemtl`` ("" : no material), or None."""
    name = usemtl or None
    return obj.parts.index(name) if name in obj.parts else None
