"""Scenes: OpenGL's vocabulary, loaded and validated once (docs/design.md §2).

- :mod:`~localmodel.scene.model`: the immutable typed :class:`Scene` and its parts;
- :mod:`~localmodel.scene.validate`: a scene document (plain data) becomes a Scene, with
  one clear error per broken rule;
- :mod:`~localmodel.scene.load`: :func:`load_scene` (built-in names, dicts, files) and the
  reader of each file format (:data:`~localmodel.scene.load.READERS`);
- :mod:`~localmodel.scene.toml`: the TOML format; :mod:`~localmodel.scene.builders`: the
  documents shadecmp makes itself (a mesh file given alone).

Nothing here imports Dr.Jit or Mitsuba.
"""

from .builders import mesh_scene_document
from .load import READERS, builtin_scenes, load_scene
from .model import GL_MAX_LIGHTS, Camera, Light, LightModel, Material, Object, Options, Origin, Scene
from .validate import MAX_EXTENT, MAX_IMAGE_SIZE, MAX_MESH_VERTICES

__all__ = [
    "Camera", "LightModel", "Options", "Light", "Material", "Object", "Origin", "Scene",
    "load_scene", "builtin_scenes", "mesh_scene_document", "READERS", "GL_MAX_LIGHTS",
    "MAX_IMAGE_SIZE", "MAX_MESH_VERTICES", "MAX_EXTENT",
]
