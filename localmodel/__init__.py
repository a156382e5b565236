"""shadecmp's local model: OpenGL's fixed-function lighting in Dr.Jit.

Public API (docs/design.md §2–3)::

    scene = load_scene("seed-example-2", spin_angle=30)   # validated, immutable
    img = render(scene, mode="gouraud")                   # (H, W, 3) linear RGB

    vis = visibility(scene)                               # once per geometry + camera
    for s in (5, 40, 100):                                # re-shade many times
        img = resolve(vis, shade(scene_with(s), vis, "phong"))

Importing the package loads nothing heavy: the scene model, geometry, file writes, image
I/O and errors need neither Dr.Jit nor Mitsuba, and the renderer (shading, visibility,
lighting, with the platform set-up of :mod:`localmodel._platform`: libLLVM and the Mitsuba
variant) is imported when one of its names is first used (PEP 562).
"""

from __future__ import annotations

import importlib
import sys
import types

from ._version import VERSION
from .errors import SceneError
from .geometry import Mesh, cube, load_mesh, sphere, torus, vertex_normals
from .scene import Camera, Light, LightModel, Material, Object, Options, Origin, Scene, builtin_scenes, load_scene

_RENDERER = {
    "LightingSetup": "lighting", "light": "lighting", "precision_types": "lighting",
    "MODES": "shading", "interpolate": "shading", "render": "shading", "resolve": "shading",
    "shade": "shading", "shade_points": "shading",
    "EyeGeometry": "visibility", "VisibilityBuffer": "visibility", "eye_geometry": "visibility",
    "visibility": "visibility",
}
"""The renderer's public names and the module of each, imported on first use."""


def __getattr__(name: str):
    module = _RENDERER.get(name)
    if module is None:
        raise AttributeError(f"module 'localmodel' has no attribute {name!r}")
    value = getattr(importlib.import_module(f".{module}", __name__), name)
    globals()[name] = value
    return value


def __dir__():
    return sorted(set(globals()) | set(_RENDERER))


class _Package(types.ModuleType):
    """The package module, whose renderer names stay functions: importing the submodule
    ``localmodel.visibility`` would otherwise set the package's attribute ``visibility`` to
    the module and hide the function of that name (Python sets a package's attribute to
    each submodule it imports)."""

    def __setattr__(self, name, value):
        if name in _RENDERER and isinstance(value, types.ModuleType):
            return
        super().__setattr__(name, value)


sys.modules[__name__].__class__ = _Package


__version__ = VERSION

__all__ = [
    "SceneError", "Mesh", "cube", "load_mesh", "sphere", "torus", "vertex_normals",
    "LightingSetup", "light", "precision_types",
    "Camera", "Light", "LightModel", "Material", "Object", "Options", "Origin", "Scene", "builtin_scenes",
    "load_scene", "MODES", "interpolate", "render", "resolve", "shade", "shade_points",
    "EyeGeometry", "VisibilityBuffer", "eye_geometry", "visibility",
]
