"""shadecmp's local model: OpenGL's fixed-function lighting in Dr.Jit.

Public API (DESIGN.md sections 2-3)::

    scene = load_scene("seed-example-2", spin_angle=30)   # validated, immutable
    img = render(scene, mode="gouraud")                   # (H, W, 3) linear RGB

    vis = visibility(scene)                               # once per geometry + camera
    for s in (5, 40, 100):                                # re-shade many times
        img = resolve(vis, shade(scene_with(s), vis, "phong"))
"""

from . import _platform  # noqa: F401  (sets up LLVM before Dr.Jit is imported)
from .errors import SceneError
from .geometry import Mesh, cube, load_mesh, sphere, torus, vertex_normals
from .lighting import LightingSetup, light, precision_types
from .scene import Camera, Light, LightModel, Material, Object, Options, Scene, builtin_scenes, load_scene
from .shading import MODES, interpolate, render, resolve, shade, shade_points
from .visibility import EyeGeometry, VisibilityBuffer, eye_geometry, visibility

__version__ = "0.1.0"

__all__ = [
    "SceneError", "Mesh", "cube", "load_mesh", "sphere", "torus", "vertex_normals",
    "LightingSetup", "light", "precision_types",
    "Camera", "Light", "LightModel", "Material", "Object", "Options", "Scene", "builtin_scenes", "load_scene",
    "MODES", "interpolate", "render", "resolve", "shade", "shade_points",
    "EyeGeometry", "VisibilityBuffer", "eye_geometry", "visibility",
]
