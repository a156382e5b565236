"""The typed scene: OpenGL's vocabulary as immutable dataclasses (docs/design.md §2).

A :class:`Scene` is built by :func:`localmodel.scene.load_scene` from a document (a TOML
file, a dict, a built-in name, or a document made by a reader of another format) and
validated once; nothing here parses or validates.

Frames: the camera is ``gluLookAt(eye, center, up)`` + ``gluPerspective(fovy,
width/height, near, far)``. An object's modelview is ``view @ T0 @ T1 @ ...`` (its
transform list in call order). A light's position and spot direction are multiplied by
``view @ T...`` (``frame = "world"``: set after gluLookAt, fixed in the world) or by
``T...`` alone (``frame = "eye"``: set before gluLookAt, moves with the viewer).
Colours are linear RGBA, angles degrees, lengths scene units.
"""

from __future__ import annotations

import copy
import hashlib
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, fields
from functools import cached_property
from typing import Any

import numpy as np

from .. import geometry, lod, transforms
from .._files import content_key

__all__ = ["Camera", "LightModel", "Options", "Light", "Material", "Object", "Origin", "Scene", "GL_MAX_LIGHTS"]

GL_MAX_LIGHTS = 8

Vec = tuple[float, ...]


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
    physical: Mapping[str, Any] | None = None
    """What the physical tier uses for this light instead of the mapping's own emitter
    (a read-only Mitsuba-style dict, e.g. a smooth spot profile read from a glTF or XML
    file), or None: see :mod:`reference.physical`."""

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
    physical: Mapping[str, Any] | None = None
    """The Mitsuba BSDF (a read-only plugin dict) the physical tier uses for this object
    instead of the mapping of its GL material, e.g. a glTF material's ``principled`` or an
    XML scene's own BSDF; None: the mapping (:mod:`reference.physical`)."""
    surface: str | None = None
    """A mesh's true surface for the references: ``"subdivision"`` (its Loop limit surface,
    or its ``reference`` mesh when it has one) or ``"mesh"`` (its own triangles with their
    interpolated vertex normals, as the renderer of the file it came from draws them);
    None for the other shapes."""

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
            return geometry.cube(p["size"], int(p.get("divisions", 1)))
        if self.shape == "teapot":
            return geometry.teapot(p["size"], int(p["grid"]))
        if self.shape == "disk":
            return geometry.disk(p["radius"], int(p["slices"]), int(p["loops"]))
        if self.shape == "cylinder":
            return geometry.cylinder(p["radius"], p["height"], int(p["slices"]), int(p["stacks"]))
        if self.shape == "rectangle":
            return geometry.rectangle(p["width"], p["height"], int(p["divisions"]))
        if "triangles" in p:
            return lod.simplify(self.mesh_data, int(p["triangles"]), self.vertex_normals)
        return self.mesh_data


@dataclass(frozen=True)
class Origin:
    """Where a scene came from, and what shadecmp did to turn it into OpenGL's terms.

    Attributes
    ----------
    format : str
        ``"builtin"``, ``"toml"``, ``"dict"``, ``"ply"``, ``"obj"``, ``"gltf"`` or
        ``"mitsuba"`` (a Mitsuba 3 XML file).
    path : str or None
        The file read (absolute), if any.
    chosen : tuple of str
        What shadecmp chose because the file does not say it: ``"camera"``, ``"lights"``,
        ``"material"``. The report says so.
    mapping : tuple of dict
        The mapping table: one row per element of the file turned into GL state, each
        ``{"element": ..., "gl": ..., "rule": ..., "exact": bool}`` (plain strings).
    notes : tuple of str
        One sentence per approximation, per thing replaced by its mean, per thing
        dropped.
    physical : dict or None
        For a file that is its own physical truth (a Mitsuba XML scene): what the
        physical tier loads instead of the GL mapping, e.g. ``{"mitsuba": path,
        "parameters": {...}, "sha256": ...}``. None: the physical tier maps the GL scene.
    """

    format: str = "toml"
    path: str | None = None
    chosen: tuple[str, ...] = ()
    mapping: tuple[Mapping[str, Any], ...] = ()
    notes: tuple[str, ...] = ()
    physical: Mapping[str, Any] | None = None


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
    origin: Origin = Origin()
    _rebuild: Callable[..., "Scene"] | None = field(repr=False, default=None)
    """How to build this scene again from a document and parameter values (set by the
    loader: the validator, or a reader whose file the parameters change)."""

    @property
    def document(self) -> dict:
        """A copy of the scene as plain data, ``$parameters`` unresolved (edit it and load it again)."""
        return copy.deepcopy(dict(self._doc))

    def with_parameters(self, **values: float) -> "Scene":
        """The same scene with some ``$parameters`` set to new values."""
        params = {**self.parameters, **values}
        return self._rebuild(self.document, self.source, params, self.base_dir, self.origin, reread=True)

    def edited(self, document: Mapping[str, Any], **values: float) -> "Scene":
        """A scene from an edited :attr:`document`, with this one's source, mesh folder and
        parameter values (``values`` override them), validated again."""
        return self._rebuild(copy.deepcopy(dict(document)), self.source, {**self.parameters, **values},
                             self.base_dir, self.origin, reread=False)

    def to_dict(self) -> dict:
        """Every resolved field that affects an image, as plain JSON-able data (meshes as
        content hashes). Of :attr:`origin`, only its ``physical`` truth counts (where the
        scene came from and its mapping table change no pixel)."""
        def conv(v):
            if isinstance(v, geometry.Mesh):
                h = hashlib.sha256()
                for a in (v.positions, v.normals, v.faces):
                    h.update(np.ascontiguousarray(a).tobytes())
                return {"sha256": h.hexdigest(), "vertices": len(v.positions), "faces": len(v.faces)}
            if hasattr(v, "__dataclass_fields__"):
                out = {f.name: conv(getattr(v, f.name)) for f in fields(v)
                       if f.name not in ("_doc", "base_dir", "_rebuild", "origin")}
                if isinstance(v, Scene) and v.origin.physical is not None:
                    out["physical"] = conv(v.origin.physical)
                return out
            if isinstance(v, (list, tuple)):
                return [conv(x) for x in v]
            if isinstance(v, Mapping):
                return {k: conv(x) for k, x in v.items()}
            return v
        return conv(self)

    def content_hash(self) -> str:
        """SHA-256 of :meth:`to_dict` (everything that affects an image of this scene)."""
        return content_key(self.to_dict())
