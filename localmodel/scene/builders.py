"""Scene documents that shadecmp builds itself: a mesh file given alone gets a camera that
frames it, two lights and a material (:func:`mesh_scene_document`); the readers of other
formats take the same camera and lights from here where their file has none
(:func:`default_camera`, :data:`DEFAULT_LIGHTS`), and say so (:attr:`Origin.chosen`).
"""

from __future__ import annotations

import math
import os

import numpy as np

from .. import geometry
from ..errors import SceneError

__all__ = ["mesh_scene_document", "default_camera", "inward_note", "ROOM_SIDES", "DEFAULT_LIGHTS", "DEFAULT_MATERIAL",
           "MESH_SCENE_FOVY", "MESH_SCENE_ELEVATION", "MESH_SCENE_MARGIN"]


MESH_SCENE_FOVY = 30.0
"""Vertical field of view (degrees) of the default camera of a mesh file's scene."""
MESH_SCENE_ELEVATION = 20.0
"""Degrees above the mesh's +z axis from which the default camera looks at it."""
MESH_SCENE_MARGIN = 1.1
"""The bounding sphere's radius times this fills the default camera's field of view."""


DEFAULT_LIGHTS = (
    {"position": [1.0, 1.0, 2.0, 0.0], "frame": "eye", "diffuse": [1.0, 1.0, 1.0], "specular": [1.0, 1.0, 1.0]},
    {"position": [-1.0, 0.3, 0.5, 0.0], "frame": "eye", "diffuse": [0.3, 0.3, 0.3], "specular": [0.3, 0.3, 0.3]},
)
"""The lights shadecmp chooses for a file that has none: a white key light from the
viewer's upper right and a 0.3 fill light from the left, directional, in the eye frame."""

DEFAULT_MATERIAL = {"ambient": [0.2, 0.2, 0.2], "diffuse": [0.8, 0.8, 0.8], "specular": [0.5, 0.5, 0.5],
                    "shininess": 40.0}
"""The material shadecmp chooses for a mesh without one: OpenGL's default ambient and
diffuse, with specular 0.5 and shininess 40 instead of GL's 0 and 0."""

CHOSEN_NOTE = ("The camera frames the mesh's bounding sphere from 20 degrees above its +z axis (fovy 30, 10 % "
               "margin); a white key light from the viewer's upper right and a 0.3 fill light from the left, both "
               "directional in the eye frame")


def default_camera(positions: np.ndarray, source: str, width: int = 512, height: int = 512) -> dict:
    """The camera document that frames ``positions`` ((N, 3), world space): it looks at the
    centre c of their bounding box from c + D·(0, sin 20°, cos 20°), up +y, ``fovy`` 30°,
    D = 1.1·r / sin(15°) with r the largest distance of a point from c; near = D − 1.5·r,
    far = D + 1.5·r. Raises :class:`SceneError` when every point is at one place."""
    lo, hi = positions.min(axis=0), positions.max(axis=0)
    c = (lo + hi) / 2.0
    r = float(np.linalg.norm(positions - c, axis=1).max())
    if not r > 0.0:
        raise SceneError(source, "objects[0].path", "the mesh has no extent (every vertex at one point)")
    D = MESH_SCENE_MARGIN * r / math.sin(math.radians(MESH_SCENE_FOVY) / 2.0)
    e = math.radians(MESH_SCENE_ELEVATION)
    eye = c + D * np.array([0.0, math.sin(e), math.cos(e)])
    return {"eye": [float(x) for x in eye], "center": [float(x) for x in c], "up": [0.0, 1.0, 0.0],
            "fovy": MESH_SCENE_FOVY, "near": D - 1.5 * r, "far": D + 1.5 * r, "width": width, "height": height}


ROOM_ADVICE_OBJ = "a TOML scene with [camera] and materials = \"file\", docs/format-obj.md"
"""How to give an OBJ file a camera inside it (the end of :func:`inward_note`'s sentence)."""


ROOM_SIDES = 3
"""How many of the six axis directions a room's inward faces must come from (a floor alone: 1;
the Cornell box: 5)."""


def inward_note(positions: np.ndarray, faces: np.ndarray, eye, name: str, advice: str = ROOM_ADVICE_OBJ) -> str | None:
    """One sentence for the report when a mesh is a room seen from outside, else None.

    A room: its faces face inwards (the area-weighted sum of n·(centroid − c) is negative,
    c the centre of its bounding box, n a face's normal by its winding) and the faces that
    face inwards enclose c from at least :data:`ROOM_SIDES` of the six axis directions
    (each such side, by a face's largest normal component, holds >= 5 % of the area): a
    closed or open box whose walls face into it, like the Cornell box, and not a floor with
    something on it. Seen from outside: ``eye`` lies outside the bounding box. ``advice``
    says how to give the format's file a camera inside it."""
    p = positions[faces]
    cross = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])         # area-weighted normals
    lo, hi = positions.min(axis=0), positions.max(axis=0)
    c = (lo + hi) / 2.0
    facing = np.sum(cross * (p.mean(axis=1) - c), axis=1)
    area = np.linalg.norm(cross, axis=1)
    inward = facing < 0.0
    axis = np.argmax(np.abs(cross), axis=1)
    side = 2 * axis + (cross[np.arange(len(cross)), axis] > 0)
    share = np.bincount(side[inward], weights=area[inward], minlength=6) / max(float(area.sum()), 1e-300)
    sides = int(np.sum(share >= 0.05))
    inside = bool(np.all(np.asarray(eye) >= lo) and np.all(np.asarray(eye) <= hi))
    if float(facing.sum()) < 0.0 and sides >= ROOM_SIDES and not inside:
        return (f"{name}'s faces face inwards (a room or box meant to be seen from inside, like the Cornell box), "
                "but the camera shadecmp chose looks at it from outside, through its back walls: give a scene a "
                f"camera inside it ({advice})")
    return None


def mesh_scene_document(path: str | os.PathLike) -> dict:
    """The scene document :func:`load_scene` makes for a PLY file given alone (an OBJ file
    given alone gets its MTL materials too, :func:`localmodel.scene.obj.obj_scene_document`;
    for an OBJ this document is its mesh with the default material).

    - **object**: the mesh (``path`` absolute, its normals as the file gives them or
      ``"average"``), with ``triangles = "$triangles"``: the parameter ``triangles``
      (default: the file's triangle count) simplifies it (``--set triangles=N``);
    - **camera**: :func:`default_camera` of its vertices, 512×512;
    - **lights**: :data:`DEFAULT_LIGHTS` (they follow the camera); global ambient OpenGL's 0.2;
    - **material**: :data:`DEFAULT_MATERIAL` (with no specular there is no highlight, and
      nothing for Gouraud shading to miss).

    Raises :class:`SceneError` for a missing or malformed file.
    """
    path = os.path.abspath(os.fspath(path))
    mesh = geometry.load_mesh(path, source=path, field="objects[0]")
    camera = default_camera(mesh.positions, path)
    name = os.path.splitext(os.path.basename(path))[0] or "mesh"
    return {
        "name": name,
        "description": f"The mesh {os.path.basename(path)} ({len(mesh.faces)} triangles) with a default camera, "
                       "lights and material.",
        "notes": ("Made by localmodel.load_scene from a mesh file alone (localmodel.scene.builders.mesh_scene_document): "
                  f"{CHOSEN_NOTE}; OpenGL's default ambient and diffuse with specular 0.5 and "
                  "shininess 40. The parameter 'triangles' simplifies the mesh (localmodel.lod)."),
        "parameters": {"triangles": float(len(mesh.faces))},
        "camera": camera,
        "lights": [dict(light) for light in DEFAULT_LIGHTS],
        "objects": [{"shape": "mesh", "path": path, "triangles": "$triangles", "material": dict(DEFAULT_MATERIAL)}],
    }
