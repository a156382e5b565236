"""Loading a scene: a built-in name, a dict, or a file of any format shadecmp reads.

One reader per format turns a file into a scene document and builds it
(:func:`localmodel.scene.validate.build`); nothing downstream learns which format a scene
came from, except through :attr:`Scene.origin` (the mapping table, and the physical truth
of a file that carries its own).
"""

from __future__ import annotations

import copy
import difflib
import os
from collections.abc import Callable, Mapping
from importlib import resources
from typing import Any

from ..errors import SceneError
from .builders import mesh_scene_document
from .mitsuba import read_mitsuba
from .model import Origin, Scene
from .gltf import gltf_scene_document
from .obj import obj_scene_document
from .toml import parse_toml, read_toml
from .validate import build

__all__ = ["load_scene", "builtin_scenes", "READERS"]


def builtin_scenes() -> list[str]:
    """Names of the built-in scenes (``localmodel/scenes/*.toml``)."""
    root = resources.files("localmodel") / "scenes"
    return sorted(p.name[:-5] for p in root.iterdir() if p.name.endswith(".toml"))


def _folder(path: str) -> str:
    return os.path.dirname(os.path.abspath(path))


def _read_toml_scene(path: str, parameters: Mapping[str, float]) -> Scene:
    origin = Origin(format="toml", path=os.path.abspath(path))
    return build(read_toml(path), path, parameters, _folder(path), origin)


def _read_mesh_scene(path: str, parameters: Mapping[str, float]) -> Scene:
    fmt = os.path.splitext(path)[1].lower().lstrip(".")
    origin = Origin(format=fmt, path=os.path.abspath(path), chosen=("camera", "lights", "material"))
    return build(mesh_scene_document(path), path, parameters, _folder(path), origin)


def _read_obj_scene(path: str, parameters: Mapping[str, float]) -> Scene:
    doc, told = obj_scene_document(path)
    origin = Origin(format="obj", path=os.path.abspath(path), **told)
    return build(doc, path, parameters, _folder(path), origin)


def _read_gltf_scene(path: str, parameters: Mapping[str, float]) -> Scene:
    doc, told = gltf_scene_document(path)
    origin = Origin(format="gltf", path=os.path.abspath(path), **told)
    return build(doc, path, parameters, _folder(path), origin)


READERS: dict[str, Callable[[str, Mapping[str, float]], Scene]] = {
    ".toml": _read_toml_scene,
    ".ply": _read_mesh_scene,
    ".obj": _read_obj_scene,
    ".gltf": _read_gltf_scene,
    ".glb": _read_gltf_scene,
    ".xml": read_mitsuba,
}
"""The reader of each file extension (lower case): ``reader(path, parameters) -> Scene``.
A file whose extension is not here is read as TOML."""


def load_scene(source: "str | os.PathLike | Mapping[str, Any]", **parameters: float) -> Scene:
    """Load and validate a scene.

    Parameters
    ----------
    source
        Path to a scene file (TOML, or any format in :data:`READERS`: a PLY mesh alone gets
        a default camera, lights and material, :func:`mesh_scene_document`; an OBJ file
        its MTL materials, :mod:`~localmodel.scene.obj`; a glTF 2.0 file its camera,
        lights and materials, :mod:`~localmodel.scene.gltf`; a Mitsuba 3 XML scene is read
        by :func:`~localmodel.scene.mitsuba.read_mitsuba`), a
        dict of the TOML structure, or a built-in name (:func:`builtin_scenes`).
    **parameters
        Values for the scene's ``[parameters]`` (each must be declared there; an XML
        scene's are its numeric ``<default>`` values).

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
        return build(copy.deepcopy(dict(source)), "<dict>", parameters, None, Origin(format="dict"))
    path = os.fspath(source)
    if not os.path.exists(path) and path in builtin_scenes():
        text = (resources.files("localmodel") / "scenes" / f"{path}.toml").read_text("utf-8")
        base = str(resources.files("localmodel") / "scenes")
        return build(parse_toml(text, f"builtin:{path}"), f"builtin:{path}", parameters, base,
                     Origin(format="builtin"))
    if not os.path.isfile(path):
        names = builtin_scenes()
        hint = difflib.get_close_matches(path, names, n=1)
        hint_text = f"; did you mean {hint[0]!r}?" if hint else ""
        raise SceneError(path, "", f"no such scene file or built-in scene (built-ins: {', '.join(names)}){hint_text}")
    reader = READERS.get(os.path.splitext(path)[1].lower(), _read_toml_scene)
    return reader(path, parameters)
