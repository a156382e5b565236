"""Scene documents that shadecmp builds itself: a mesh file given alone gets a camera that
frames it, two lights and a material (:func:`mesh_scene_document`).
"""

from __future__ import annotations

import math
import os

import numpy as np

from .. import geometry
from ..errors import SceneError

__all__ = ["mesh_scene_document", "MESH_SCENE_FOVY", "MESH_SCENE_ELEVATION", "MESH_SCENE_MARGIN"]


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
        "notes": ("Made by localmodel.load_scene from a mesh file alone (localmodel.scene.builders.mesh_scene_document): the "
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
