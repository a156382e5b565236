"""Flat, Gouraud and Phong shading: where the one lighting function is evaluated.

The three modes are compositions of three pieces, as in nvdiffrast:
:func:`~localmodel.visibility.visibility` → :func:`interpolate` →
:func:`~localmodel.lighting.light`:

- ``flat``: light at the vertices, take the provoking (last) vertex of the face
  (OpenGL's ``GL_FLAT``); or, with ``options.flat = "centroid"`` (the seed), light at the
  face centroid with the geometric face normal;
- ``gouraud``: light at the vertices (clamped), interpolate the colours
  perspective-correctly (OpenGL's ``GL_SMOOTH``);
- ``phong``: interpolate position and normal perspective-correctly, renormalise the
  normal, light per sample.

All colours are linear RGB, eye space geometry.
"""

from __future__ import annotations

import copy
import gc
import threading
import weakref
from collections import OrderedDict
from dataclasses import dataclass
from typing import Literal

import numpy as np

from ._platform import VARIANT, dr, jit, to_jit
from .lighting import LightingSetup, MaterialArrays, color_sum, light, precision_types, unit_normal
from .lighting.state import _Table
from .scene import Scene, load_scene
from .visibility import VisibilityBuffer, geometry_key, visibility

__all__ = ["MODES", "interpolate", "shade", "shade_points", "resolve", "render"]

Mode = Literal["flat", "gouraud", "phong"]
MODES: tuple[str, ...] = ("flat", "gouraud", "phong")


def interpolate(attr, vis: VisibilityBuffer, T):
    """Perspective-correct interpolation of a per-vertex attribute at every sample.

    ``attr`` is an Array3 with one value per vertex of ``vis.geometry``; the result has one
    value per sample of ``vis`` (a :class:`VisibilityBuffer`, or its ``covered`` samples):
    (1 − b1 − b2)·a0 + b1·a1 + b2·a2 for the sample's triangle.
    """
    faces = vis.geometry.device(T)["faces"]
    return _interpolate(attr, faces, vis.prim, vis.valid, vis.b1, vis.b2, T)


def _interpolate(attr, faces, prim, valid, b1, b2, T):
    a0, a1, a2 = (dr.gather(type(attr), attr, dr.gather(jit.UInt32, fk, prim), valid) for fk in faces)
    b1, b2 = T.Float(b1), T.Float(b2)
    return (1.0 - b1 - b2) * a0 + b1 * a1 + b2 * a2


class _Objects:
    """What shading needs of the scene's objects beyond the lights: front and back
    materials (uniform when all lit objects share one, else a table gathered per point)
    and the colours of unlit objects (``glDisable(GL_LIGHTING)``), as constants of the
    setup (packed or opaque, :class:`~localmodel.lighting.LightingSetup`)."""

    def __init__(self, scene: Scene, setup: LightingSetup):
        self.T = setup.T
        front = [o.material for o in scene.objects]
        back = [o.back_material for o in scene.objects]
        lit = [k for k, o in enumerate(scene.objects) if o.lit]
        first = lit[0] if lit else 0

        def side(mats):
            uniform = len({mats[k] for k in lit}) <= 1
            return setup.uniform_material(mats[first]) if uniform else setup.material_table(mats)

        self.front = side(front)
        self.back = side(back) if scene.light_model.two_side else None
        self.lit = tuple(o.lit for o in scene.objects)
        self.unlit = None
        if not all(self.lit):
            big = float(np.finfo(self.T.np).max)     # a colour beyond the precision's range saturates
            colors = np.clip(np.array([o.color[:3] for o in scene.objects], dtype=np.float64), -big, big)
            self.unlit = setup.table(np.column_stack([colors, self.lit]))
        self.clamp = scene.options.clamp

    def bound(self, packed: LightingSetup, constants) -> tuple[LightingSetup, "_Objects"]:
        """The packed setup these objects were made with, and a copy of them, reading their
        constants from the uploaded array (``LightingSetup.bound``)."""
        setup, front, back = packed.bound(constants, self.front, self.back)
        new = copy.copy(self)
        new.front, new.back = front, back
        return setup, new

    def signature(self) -> tuple:
        return (self.front, self.back, self.lit, self.unlit, self.clamp)

    def at(self, setup: LightingSetup, index, back: bool = False) -> MaterialArrays:
        m = self.back if back else self.front
        return setup.gathered_material(m, index) if isinstance(m, _Table) else m

    def finish(self, setup: LightingSetup, c, index, valid):
        """Unlit objects take their colour; uncovered samples are 0."""
        if self.unlit is not None:
            unlit_c = self.T.Array3(*(setup.lookup(self.unlit, index, k) for k in range(3)))
            if self.clamp:
                unlit_c = dr.clip(unlit_c, 0.0, 1.0)
            if any(self.lit):
                c = dr.select(setup.lookup(self.unlit, index, 3) > 0.5, c, unlit_c)
            else:
                c = unlit_c
        return dr.select(valid, c, 0.0)


def _select_material(front_mask, mf: MaterialArrays, mb: MaterialArrays) -> MaterialArrays:
    pick = lambda a, b: None if a is None else dr.select(front_mask, a, b)  # noqa: E731
    return MaterialArrays(*(pick(getattr(mf, k), getattr(mb, k))
                            for k in ("ambient", "diffuse", "specular", "emission", "shininess")))


def shade(scene: Scene, vis: VisibilityBuffer, mode: Mode = "phong", precision: str = "float32",
          frozen: bool = True):
    """Shade every sample of a visibility buffer.

    Parameters
    ----------
    scene : Scene
        Lights and materials may differ from the scene ``vis`` was computed for; the
        geometry and camera may not (checked).
    vis : VisibilityBuffer
    mode : "flat" | "gouraud" | "phong"
    precision : "float32" | "float64"
    frozen : bool
        Replay the frame's recorded kernels (``dr.freeze``) when a frame of the same
        structure was shaded before: the same mode, precision, sample counts and
        lighting terms (:meth:`~localmodel.lighting.LightingSetup.signature`), whatever
        the colours, positions and other values. Every number of the scene is uploaded in
        one array, once per scene, so a repeat traces nothing. Frozen calls from several
        threads run one at a time. ``False`` traces the frame as it goes (the kernel
        history then has each kernel's IR).

    Returns
    -------
    Array3 (Dr.Jit, one value per sample)
        Linear RGB; 0 where no object is covered. Use :func:`resolve` for an image.
    """
    if mode not in MODES:
        raise ValueError(f"mode must be one of {', '.join(MODES)} (got {mode!r})")
    if geometry_key(scene) != vis.geometry.key:
        raise ValueError("the visibility buffer was computed for another geometry or camera; "
                         "compute it again with localmodel.visibility(scene)")
    T = precision_types(precision)
    cov = vis._lanes()                    # shade the covered samples only, scatter back below
    if cov.count == 0:
        return dr.zeros(T.Array3, cov.total)
    plan, constants, signature = _prepared(scene, T, mode, cov.total)
    g = cov.geometry.device(T)
    inputs = {"constants": constants,
              "geometry": {k: g[k] for k in _GEOMETRY[plan.kind]},
              "samples": {"prim": cov.prim, "b1": cov.b1, "b2": cov.b2, "object": cov.object, "index": cov.index,
                          "live": cov.live, **({"front": cov.front} if plan.two_side else {})}}
    if not frozen:
        c = _shade_body(plan, inputs)
    else:
        key = (signature, cov.lanes, len(cov.geometry.positions), len(cov.geometry.faces))
        with _FROZEN_LOCK:                # one recording or replay at a time, from any thread
            body = _FROZEN.get(key)
            if body is None:
                body = _FROZEN[key] = _freeze(plan)
                while len(_FROZEN) > KEEP_FROZEN:
                    _FROZEN.popitem(last=False)
            _FROZEN.move_to_end(key)
            c = _without_gc(body, inputs)
    out = _image(c, cov, T)
    if cov.count is None and vis._settle():   # the pass's end: its lanes did not hold it
        return shade(scene, vis, mode, precision, frozen)
    return out


def _image(c, cov, T):
    """The colour of every sample (Array3 of ``cov.total``): the lanes' colours ``c``
    scattered to their samples (the lanes past ``cov.live`` are a capacity's padding), 0
    elsewhere. On the LLVM backend the three components are planes of one zeroed numpy
    buffer that the arrays map, 64-byte aligned (as :func:`~localmodel._platform.to_jit`),
    so that :func:`resolve` hands numpy a view of them instead of a copy."""
    S = cov.total
    live = dr.arange(jit.UInt32, cov.lanes) < cov.live
    if not VARIANT.startswith("llvm"):
        out = dr.zeros(T.Array3, S)
        dr.scatter(out, c, cov.index, live)
        return out
    step = 64 // np.dtype(T.np).itemsize
    stride = -(-S // step) * step
    buf = np.zeros(3 * stride + step, T.np)
    off = (-buf.ctypes.data % 64) // buf.itemsize
    planes = buf[off:off + 3 * stride].reshape(3, stride)
    out = T.Array3(*(T.Float(planes[k, :S]) for k in range(3)))
    dr.scatter(out, c, cov.index, live)
    dr.eval(out)
    _PLANES[planes.ctypes.data] = buf
    return out


_PLANES: "weakref.WeakValueDictionary[int, np.ndarray]" = weakref.WeakValueDictionary()
"""The numpy buffers that shade's colours map, by the address of their first plane (kept
alive by the colour's arrays, and by the images that view them)."""


def _without_gc(body, inputs):
    """``body(inputs)`` with Python's cyclic collector paused. A collection while a frozen
    function records frees garbage Dr.Jit arrays, and a release that needs a host callback
    cannot be recorded in Dr.Jit 1.x ("RecordThreadState::enqueue_host_func(): this
    function cannot be recorded!", then abort); seen after many warm calls under the kernel
    history (tests/test_frozen.py)."""
    enabled = gc.isenabled()
    gc.disable()
    try:
        return body(inputs)
    finally:
        if enabled:
            gc.enable()


def _prepared(scene: Scene, T, mode: str, total: int):
    """The frame's plan, its constants uploaded, and its signature: made once per scene,
    precision, mode and sample count (a Scene never changes) and kept with the scene."""
    per_scene = _PREPARED.setdefault(scene, {})
    key = (T.name, mode, total)
    if key not in per_scene:
        setup = LightingSetup(scene, T, packed=True)
        objects = _Objects(scene, setup)
        plan = _Plan(mode=mode, two_side=scene.light_model.two_side,
                     centroid=mode == "flat" and scene.options.flat == "centroid", total=total,
                     setup=setup, objects=objects)
        constants = to_jit(T.Float, setup.constants())
        dr.eval(constants)
        per_scene[key] = (plan, constants, plan.signature())
    return per_scene[key]


_PREPARED: "weakref.WeakKeyDictionary[Scene, dict]" = weakref.WeakKeyDictionary()


def _freeze(plan: "_Plan"):
    """The frame of ``plan`` frozen: recorded at its first call, replayed after."""
    def frame(inputs):
        return _shade_body(plan, inputs)
    return dr.freeze(frame, limit=1)


KEEP_FROZEN = 64
"""Frozen frames kept (most recently used last), one per frame structure and size."""
_FROZEN: OrderedDict = OrderedDict()
_FROZEN_LOCK = threading.Lock()

_GEOMETRY = {"phong": ("positions", "normals", "faces"),
             "centroid": ("face_centroids", "face_normals", "face_object"),
             "vertex": ("positions", "normals", "faces", "vertex_object")}
"""The eye-space geometry arrays each kind of frame reads (``EyeGeometry.device``)."""


@dataclass(frozen=True, eq=False)
class _Plan:
    """What a frame traces from, besides its input arrays: the mode, the two-sided and
    centroid flags, the sample count, and the packed setup and objects (their slots)."""

    mode: str
    two_side: bool
    centroid: bool
    total: int
    setup: LightingSetup
    objects: _Objects

    @property
    def kind(self) -> str:
        return "phong" if self.mode == "phong" else "centroid" if self.centroid else "vertex"

    def signature(self) -> tuple:
        return (self.mode, self.two_side, self.centroid, self.total,
                self.setup.signature(*self.objects.signature()))


def _shade_body(plan: _Plan, inputs: dict):
    """The frame from its inputs (constants, eye-space geometry, covered samples): what
    :func:`shade` freezes. Reads no value from the scene, only the plan's structure.
    Returns the colour of every lane (Array3; :func:`_image` puts them at their samples)."""
    T = plan.setup.T
    setup, objects = plan.objects.bound(plan.setup, inputs["constants"])
    g, s = inputs["geometry"], inputs["samples"]
    prim, obj, valid = s["prim"], s["object"], True
    front = s["front"] if plan.two_side else None      # the visibility pass's facing, per sample

    if plan.kind == "phong":
        # ---- Interpolate position and normal, renormalise, light per sample ----
        V = _interpolate(g["positions"], g["faces"], prim, valid, s["b1"], s["b2"], T)
        n = unit_normal(_interpolate(g["normals"], g["faces"], prim, valid, s["b1"], s["b2"], T), T)
        primary, secondary = _light_points(V, n, obj, front, objects, setup, unit_normals=True)
    elif plan.kind == "centroid":
        # ---- Light each face at its centroid with its geometric normal, then look it up ----
        C, N, fo = g["face_centroids"], g["face_normals"], g["face_object"]
        sides = [light(C, N, objects.at(setup, fo), setup, True)]
        if plan.two_side:
            sides.append(light(C, -N, objects.at(setup, fo, back=True), setup, True))
        looked_up = [[None if c is None else dr.gather(T.Array3, c, prim, valid) for c in side] for side in sides]
        primary, secondary = looked_up[0]
        if plan.two_side:
            primary = dr.select(front, primary, looked_up[1][0])
            secondary = None if secondary is None else dr.select(front, secondary, looked_up[1][1])
    else:
        # ---- Light at the vertices, then interpolate (gouraud) or take the provoking vertex ----
        P, N, vo = g["positions"], g["normals"], g["vertex_object"]
        sides = [(objects.at(setup, vo), N)]
        if plan.two_side:
            sides.append((objects.at(setup, vo, back=True), -N))
        per_side = []
        for m, n in sides:
            primary, secondary = light(P, n, m, setup)
            # One kernel for all vertex colours: gathering from unevaluated components
            # would evaluate (and recompute) each component in a kernel of its own.
            dr.eval(primary, secondary)
            if plan.mode == "gouraud":
                per_side.append([None if c is None else _interpolate(c, g["faces"], prim, valid, s["b1"], s["b2"], T)
                                 for c in (primary, secondary)])
            else:
                last = dr.gather(jit.UInt32, g["faces"][2], prim, valid)
                per_side.append([None if c is None else dr.gather(T.Array3, c, last, valid)
                                 for c in (primary, secondary)])
        primary, secondary = per_side[0]
        if plan.two_side:
            (pb, sb) = per_side[1]
            primary = dr.select(front, primary, pb)
            secondary = None if secondary is None else dr.select(front, secondary, sb)

    return objects.finish(setup, color_sum(primary, secondary, setup.clamp, _limit(setup)), obj, valid)


def _light_points(V, n, index, front, objects: _Objects, setup: LightingSetup, unit_normals: bool = False):
    """Light points of objects ``index``; with two-sided lighting, back-facing points
    (``front`` false) use the back material and −n."""
    if front is None:
        return light(V, n, objects.at(setup, index), setup, unit_normals)
    m = _select_material(front, objects.at(setup, index), objects.at(setup, index, back=True))
    return light(V, dr.select(front, n, -n), m, setup, unit_normals)


def _limit(setup: LightingSetup):
    """The colour sum's saturation bound where the setup saturates (see ``light``)."""
    return setup.max_value if setup.saturate else None


def shade_points(scene: Scene, V, n, index, front, valid, precision: str = "float32", *,
                 renormalize: bool = False, max_normal_length: float | None = None):
    """The scene's lighting at arbitrary eye-space points (per-pixel, like ``phong``).

    For callers that find the points themselves (the exact reference tier of
    ``reference``): ``V`` and ``n`` are Array3 of ``precision`` (eye space; ``n`` used as
    given), ``index`` the UInt32 object of each point, ``front`` a Bool (front-facing;
    ``None`` when the scene is not two-sided) and ``valid`` a Bool coverage mask.
    Returns the final linear RGB colour, with GL's clamps, 0 where not ``valid``.

    ``renormalize``: normalise ``n`` first, as ``phong`` does with its interpolated
    normals (zero stays zero), and use that it is unit (see ``localmodel.light``).
    ``max_normal_length``: a bound on |n| when the normals are not the scene's own
    (default: the scene's vertex normals; :class:`~localmodel.lighting.LightingSetup`).
    """
    T = precision_types(precision)
    setup = LightingSetup(scene, T, max_normal_length=1.0 if renormalize else max_normal_length)
    objects = _Objects(scene, setup)
    front = front if scene.light_model.two_side else None
    if renormalize:
        n = unit_normal(n, T)
    primary, secondary = _light_points(V, n, index, front, objects, setup, unit_normals=renormalize)
    return objects.finish(setup, color_sum(primary, secondary, setup.clamp, _limit(setup)), index, valid)


def resolve(vis: VisibilityBuffer, colour) -> np.ndarray:
    """Box-filter the samples into an image: numpy (height, width, 3), row 0 at the top.

    ``colour`` (Array3, one value per sample, as :func:`shade` returns it) stays on the
    device until this asks for it. A colour from :func:`shade` on the LLVM backend already
    lies in numpy's memory, as three planes of one buffer: with one sample per pixel the
    image is a view of them (strided: channel by channel), no copy, and it shares memory
    with ``colour``; with k×k samples it is their mean, a new array. Any other colour is
    transferred once, interleaved.
    """
    k2 = vis.samples ** 2
    planes = _planes_of(colour, vis.height * vis.width * k2)
    if planes is not None:
        img = planes.reshape(3, vis.height, vis.width, k2)
        return (img[..., 0] if k2 == 1 else img.mean(axis=3)).transpose(1, 2, 0)
    # One interleaved transfer (dr.ravel: x0 y0 z0 x1 ...) instead of three and a stack.
    img = np.array(dr.ravel(colour)).reshape(vis.height, vis.width, k2, 3)
    return img[:, :, 0, :] if k2 == 1 else img.mean(axis=2)


def _planes_of(colour, size: int):
    """The (3, size) numpy view of the planes that ``colour``'s components map
    (:func:`_image`), or None when they are not such planes. Reading the components'
    addresses waits for the kernels that write them."""
    if not VARIANT.startswith("llvm") or dr.depth_v(colour) != 2 or len(colour) != 3 or dr.width(colour) != size:
        return None
    views = [np.asarray(colour[k]) for k in range(3)]
    buf = _PLANES.get(views[0].ctypes.data)
    if buf is None:
        return None
    item = buf.itemsize
    start = views[0].ctypes.data - buf.ctypes.data
    stride = views[1].ctypes.data - views[0].ctypes.data
    if (views[0].dtype != buf.dtype or stride < size * item or stride % item
            or views[2].ctypes.data - views[1].ctypes.data != stride or start + 2 * stride + size * item > buf.nbytes):
        return None
    return np.ndarray((3, size), buf.dtype, buffer=buf, offset=start, strides=(stride, item))


def render(scene, mode: Mode = "phong", precision: str = "float32", samples: int = 1) -> np.ndarray:
    """Render a scene with the local model.

    Parameters
    ----------
    scene : Scene, or anything :func:`~localmodel.scene.load_scene` takes
    mode : "flat" | "gouraud" | "phong"
    precision : "float32" | "float64"
        Arithmetic of the lighting and interpolation (visibility is float32, as GL's).
    samples : int
        k×k stratified samples per pixel, box filtered (1: pixel centres).

    Returns
    -------
    numpy.ndarray, (height, width, 3)
        Linear RGB (``float32`` or ``float64``), row 0 at the top; 0 where nothing is drawn.

    Examples
    --------
    >>> img = render("seed-example-2", mode="gouraud")
    >>> img.shape
    (500, 500, 3)
    """
    if not isinstance(scene, Scene):
        scene = load_scene(scene)
    vis = visibility(scene, samples, wait=False)   # the frame's one synchronisation: shade's end
    return resolve(vis, shade(scene, vis, mode, precision))
