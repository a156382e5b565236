"""Visibility: which triangle each pixel sample sees (the rasterisation step).

One pass per scene geometry and camera gives, per sample, the primitive id, the
barycentrics, the eye-space depth, the object and the facing; every shading mode and every
re-shade reads it (nvdiffrast's ``rasterize``). Two methods fill the same buffer:

- ``method="raster"`` (the default): OpenGL 2.1's rasterization rules (chapter 3) in
  Dr.Jit, with the implementation-defined steps done as Mesa's llvmpipe does them, so
  coverage and triangle ownership are GL's sample for sample; see :mod:`localmodel.raster`;
- ``method="raycast"``: rays cast with Mitsuba 3 through the same sample positions,
  against the scene's triangles transformed to eye space (what the reference tiers build
  on):

- pixel (i, j), row 0 at the top, has its centre at (i + 0.5, j + 0.5); with ``samples
  = k`` each pixel holds a k×k stratified grid at ((a + 0.5)/k, (b + 0.5)/k);
- the ray through window point (x, y) is ``d = (x_ndc·aspect·tan(fovy/2),
  y_ndc·tan(fovy/2), −1)``, started on the near plane (``o = near·d``) and ended on the
  far plane, so clipping is GL's: z_eye ∈ [−far, −near];
- barycentrics of a ray hit are the perspective-correct ones GL interpolates with.

Ray casting sees the exact edges; GL snaps window coordinates to 1/256 pixel and breaks
ties on shared edges by a fill rule, so the two differ at a few edge samples per image.
"""

from __future__ import annotations

import hashlib
import json
import threading
import time
from collections import OrderedDict
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from . import raster as _raster
from ._platform import dr, jit, mi, to_jit
from .raster import capacity as _capacity
from .scene import Scene

__all__ = ["EyeGeometry", "VisibilityBuffer", "CoveredSamples", "METHODS", "eye_geometry", "geometry_key",
           "visibility", "pixel_rays", "pixel_objects"]


def geometry_key(scene: Scene) -> str:
    """Hash of what decides visibility: the camera and every object's shape and transform
    (computed once per Scene, which is immutable)."""
    key = scene.__dict__.get("_geometry_key")
    if key is None:
        key = _geometry_key(scene)
        scene.__dict__["_geometry_key"] = key
    return key


def _geometry_key(scene: Scene) -> str:
    d = scene.to_dict()
    keep = {"camera": d["camera"],
            "objects": [{k: o[k] for k in ("shape", "params", "transform", "mesh_data")} for o in d["objects"]]}
    return hashlib.sha256(json.dumps(keep, sort_keys=True).encode()).hexdigest()


@dataclass(frozen=True, eq=False)
class EyeGeometry:
    """All objects' triangles in eye space, concatenated (float64 numpy).

    Attributes
    ----------
    positions, normals : (N, 3)
        Vertex positions (modelview applied) and normals (inverse transpose of the
        modelview's upper 3x3 applied, *not* renormalised), eye space.
    faces : (M, 3) int64
        Global vertex indices; the last is the provoking vertex.
    face_object, vertex_object : (M,), (N,) int32
        Object index of each face and vertex.
    face_front : (M,) bool
        Counter-clockwise in window coordinates (GL's front face).
    face_normals : (M, 3)
        Unit geometric normals from the winding, eye space.
    object_positions : (N, 3) float32
        Vertex positions in object space, as GL is given them (``glVertexPointer``).
    mvp : (objects, 4, 4) float32
        Each object's projection × modelview as Mesa forms it
        (:func:`localmodel.raster.mvp_float32`): object space to clip space.
    """

    positions: np.ndarray
    normals: np.ndarray
    faces: np.ndarray
    face_object: np.ndarray
    vertex_object: np.ndarray
    face_front: np.ndarray
    face_normals: np.ndarray
    key: str = ""
    object_positions: np.ndarray | None = None
    mvp: np.ndarray | None = None
    _device: dict = field(default_factory=dict, repr=False)

    def indices(self) -> dict:
        """The precision-independent arrays on the device: ``faces`` (three UInt32, one per
        corner), ``face_object``, ``vertex_object`` (UInt32) and ``face_front`` (Bool)."""
        if "indices" not in self._device:
            arrays = dict(
                faces=[to_jit(jit.UInt32, self.faces[:, k]) for k in range(3)],
                face_object=to_jit(jit.UInt32, self.face_object),
                vertex_object=to_jit(jit.UInt32, self.vertex_object),
                face_front=to_jit(jit.Bool, self.face_front),
            )
            dr.eval(arrays)
            self._device["indices"] = arrays
        return self._device["indices"]

    def raster_inputs(self) -> dict:
        """What the rasterizer reads each frame, uploaded once and kept (as a GL program keeps
        its vertex buffers and uniforms): object-space ``positions`` (three Float), per
        object the 16 entries of ``mvp`` as opaque Float scalars (row-major), the vertex
        object (UInt32) and :meth:`indices`."""
        if "raster" not in self._device:
            P = self.object_positions
            arrays = dict(
                positions=[to_jit(jit.Float, P[:, k]) for k in range(3)],
                mvp_objects=[[dr.opaque(jit.Float, float(v)) for v in m.ravel()] for m in self.mvp],
                mvp_tables=[to_jit(jit.Float, self.mvp.reshape(-1, 16)[:, e]) for e in range(16)],
            )
            dr.eval(arrays)
            self._device["raster"] = arrays
        return {**self._device["raster"], **self.indices()}

    def device(self, T):
        """All arrays on the device, floating-point ones of precision ``T`` (uploaded once
        and kept), plus :meth:`indices`."""
        if T.name not in self._device:
            def a3(a):
                return T.Array3(*(to_jit(T.Float, a[:, k]) for k in range(3)))
            arrays = dict(
                positions=a3(self.positions), normals=a3(self.normals),
                face_normals=a3(self.face_normals),
                face_centroids=a3(self.positions[self.faces].mean(axis=1)),
            )
            dr.eval(arrays)
            self._device[T.name] = arrays
        return {**self._device[T.name], **self.indices()}


_KEPT: OrderedDict[str, EyeGeometry] = OrderedDict()
KEEP_GEOMETRIES = 2
"""Eye geometries (with their device arrays and Mitsuba acceleration structure) kept for
reuse by :func:`eye_geometry`, most recently used first out last, as a GL program keeps its
vertex buffers between frames."""


def eye_geometry(scene: Scene, reuse: bool = True) -> EyeGeometry:
    """Every object of ``scene`` in eye space (float64), reused while the camera and the
    geometry stay the same (``reuse=False`` builds a new one and keeps nothing)."""
    key = geometry_key(scene)
    if reuse and key in _KEPT:
        _KEPT.move_to_end(key)
        return _KEPT[key]
    geo = _eye_geometry(scene, key)
    if reuse:
        _KEPT[key] = geo
        while len(_KEPT) > KEEP_GEOMETRIES:
            _KEPT.popitem(last=False)
    return geo


def _eye_geometry(scene: Scene, key: str) -> EyeGeometry:
    view = scene.camera.view
    P, N, F, fo, vo, Po, mvp = [], [], [], [], [], [], []
    base = 0
    for k, obj in enumerate(scene.objects):
        mesh = obj.mesh
        mv = obj.modelview(view)
        Po.append(mesh.positions.astype(np.float32))
        mvp.append(_raster.mvp_float32(scene.camera.projection, mv))
        P.append(mesh.positions @ mv[:3, :3].T + mv[:3, 3])
        N.append(mesh.normals @ np.linalg.inv(mv[:3, :3]))  # (M^-T n) as row vectors
        F.append(mesh.faces + base)
        fo.append(np.full(len(mesh.faces), k, np.int32))
        vo.append(np.full(len(mesh.positions), k, np.int32))
        base += len(mesh.positions)
    P, N, F = np.concatenate(P), np.concatenate(N), np.concatenate(F)
    p = P[F]
    cross = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
    # Front when counter-clockwise on screen: the winding normal faces the eye at the origin.
    front = np.einsum("ij,ij->i", cross, p[:, 0]) <= 0.0
    length = np.linalg.norm(cross, axis=1, keepdims=True)
    fn = np.divide(cross, length, out=np.zeros_like(cross), where=length > 0)
    return EyeGeometry(P, N, F, np.concatenate(fo), np.concatenate(vo), front, fn, key=key,
                       object_positions=np.concatenate(Po), mvp=np.stack(mvp))


@dataclass(frozen=True, eq=False)
class VisibilityBuffer:
    """Per-sample visibility, as Dr.Jit arrays of length ``height*width*samples²``.

    Sample s = (row·width + column)·samples² + sub, sub = b·samples + a for the
    stratum (a, b). ``valid`` is coverage; where it is false the other fields are 0.

    Attributes
    ----------
    valid : Bool
    prim : UInt32        global face index (into ``geometry.faces``)
    b1, b2 : Float       barycentrics of vertices 1 and 2 (vertex 0 has 1 − b1 − b2)
    depth : Float        distance along −z in eye space (−z_eye), scene units
    object : UInt32      object index
    front : Bool         the triangle faces the viewer: counter-clockwise in window
                         coordinates (GL 2.1 eq. 2.6; for ray casting, ``geometry.face_front``)
    seconds : float or None
        wall time of the visibility pass (synchronised); None for a pass not waited for
        (``visibility(..., wait=False)``)
    setup_seconds : float  eye-space transform + acceleration structure build (0: kept)
    method : str         ``"raster"`` or ``"raycast"``
    stats : RasterStats or None
        Work of a rasterization pass (:class:`localmodel.raster.RasterStats`: triangles
        submitted, clipped, rasterized and covering a sample, candidate samples, fragments
        per triangle, the capacities it ran with and its re-runs); None for ray casting.

    Notes
    -----
    A rasterization pass launched with capacities (:mod:`localmodel.raster.capacity`) and
    not waited for ends when something reads it: :func:`~localmodel.shading.shade` at the
    end of its own work, or any attribute above. That end reads the pass's counts once and,
    if one exceeded its capacity, rasterizes again (``stats.reruns``), so every value read
    is the exact pass's.
    """

    width: int
    height: int
    samples: int
    geometry: EyeGeometry
    seconds: float | None
    setup_seconds: float = 0.0
    method: str = "raycast"
    _samples: object = field(default=None, repr=False)   # ray casting's per-sample fields
    _frame: object = field(default=None, repr=False)     # a rasterization pass (_RasterFrame)

    @property
    def stats(self):
        return self._frame.settled()["stats"] if self._frame is not None else None

    @cached_property
    def _per_sample(self) -> dict:
        """The per-sample fields: given (ray casting), or made on first use from the
        compacted covered samples (rasterization, where shading needs the compact ones only)."""
        return self._frame.settled()["per_sample"]() if self._frame is not None else self._samples

    valid = property(lambda self: self._per_sample["valid"], doc="Bool: coverage")
    prim = property(lambda self: self._per_sample["prim"], doc="UInt32: global face index")
    b1 = property(lambda self: self._per_sample["b1"], doc="Float: barycentric of vertex 1")
    b2 = property(lambda self: self._per_sample["b2"], doc="Float: barycentric of vertex 2")
    depth = property(lambda self: self._per_sample["depth"], doc="Float: −z_eye")
    object = property(lambda self: self._per_sample["object"], doc="UInt32: object index")
    front = property(lambda self: self._per_sample["front"], doc="Bool: front facing")

    @cached_property
    def covered(self) -> "CoveredSamples":
        """The covered samples alone (gathered once): shading works on these and scatters
        the result back, so uncovered background costs nothing."""
        if self._frame is not None:
            out = self._frame.settled()
            return _exact(out["covered"], self.geometry, out["samples"])
        index = dr.compress(self.valid)
        count = dr.width(index)
        fields_ = dict(prim=dr.gather(jit.UInt32, self.prim, index), b1=dr.gather(jit.Float, self.b1, index),
                       b2=dr.gather(jit.Float, self.b2, index), object=dr.gather(jit.UInt32, self.object, index),
                       front=dr.gather(jit.Bool, self.front, index))
        dr.eval(index, fields_)
        return CoveredSamples(geometry=self.geometry, index=index, count=count, total=dr.width(self.valid),
                              live=dr.opaque(jit.UInt32, count), **fields_)

    def _lanes(self) -> "CoveredSamples":
        """The covered samples as the pass launched them, without waiting for its end:
        with capacities, ``capacity`` lanes of which the first ``live`` (on the device) are
        covered samples, ``count`` None until the pass ends. What
        :func:`~localmodel.shading.shade` reads, so that every frame of a structure has the
        same lanes. Ray casting's are :attr:`covered`."""
        if self._frame is None:
            return self.covered
        cov = self._frame.out["covered"]
        count = None if self._frame.pending else self._frame.out["counts"]["covered"]
        return CoveredSamples(geometry=self.geometry, index=cov["index"], prim=cov["prim"], b1=cov["b1"],
                              b2=cov["b2"], object=cov["object"], front=cov["front"], count=count,
                              total=self._frame.out["samples"], live=cov["live"])

    def _settle(self) -> bool:
        """End a pass launched with capacities (one host read, waiting for everything
        launched): True if a count had exceeded its capacity and the pass was rasterized
        again, so that what was computed from :meth:`_lanes` must be computed again."""
        return self._frame.settle() if self._frame is not None else False

    @cached_property
    def objects(self) -> np.ndarray:
        """(height, width) int: the object every sample of a pixel hits; −1 none, −2 several
        or partly covered (see :func:`pixel_objects`)."""
        return pixel_objects(np.array(self.valid), np.array(self.object), self.width, self.height, self.samples)

    @cached_property
    def coverage(self) -> np.ndarray:
        """(height, width) float: the covered fraction of each pixel."""
        v = np.array(self.valid, dtype=np.float64)
        return v.reshape(self.height, self.width, self.samples ** 2).mean(axis=2)


class _RasterFrame:
    """One rasterization pass of a visibility buffer: launched with the capacities of the
    previous pass of its structure (:mod:`localmodel.raster.capacity`), or counting on the
    host for the first; :meth:`settled` is the pass once its counts are read and fit."""

    def __init__(self, geo: EyeGeometry, camera, samples: int, subpixel_bits: int):
        self.geo, self.camera, self.samples, self.bits = geo, camera, samples, subpixel_bits
        self.key = _capacity.structure_key(geo, camera, samples, subpixel_bits)
        self._lock = threading.Lock()
        self.out = _raster.rasterize(geo, camera, samples, subpixel_bits, capacity=_capacity.capacity_of(self.key))
        self.pending = not self.out["stats"].counts             # counts left on the device
        if not self.pending:
            _capacity.remember(self.key, self.out["counts"], used=self.out["stats"].capacity)

    def settle(self) -> bool:
        """Read the counts (waiting for the pass and whatever was launched after it); where
        one exceeded its capacity, rasterize again counting exactly. True if it did."""
        with self._lock:
            if not self.pending:
                return False
            cap = self.out["stats"].capacity
            counts = {k: v if isinstance(v, int) else int(v[0]) for k, v in self.out["counts"].items()}
            if not _capacity.overflowed(cap, counts):
                _capacity.remember(self.key, counts, used=cap)
                self.out["counts"] = self.out["stats"].counts = counts
                self.pending = False
                return False
            _capacity.count_rerun()
            self.out = _raster.rasterize(self.geo, self.camera, self.samples, self.bits)
            self.out["stats"].reruns = 1
            _capacity.remember(self.key, self.out["counts"], used=self.out["stats"].capacity)
            self.pending = False
            return True

    def settled(self) -> dict:
        self.settle()
        return self.out


def _exact(cov: dict, geo: EyeGeometry, total: int) -> "CoveredSamples":
    """The covered samples of a settled pass, one lane each (the padding lanes of a pass
    launched with capacities dropped)."""
    count = int(cov["live"][0])
    fields_ = {k: cov[k] for k in ("index", "prim", "b1", "b2", "object", "front")}
    if dr.width(cov["index"]) != count:                 # gathered when read
        first = dr.arange(jit.UInt32, count)
        fields_ = {k: dr.gather(type(v), v, first) for k, v in fields_.items()}
    return CoveredSamples(geometry=geo, count=count, total=total, live=cov["live"], **fields_)


@dataclass(frozen=True, eq=False)
class CoveredSamples:
    """The covered samples of a :class:`VisibilityBuffer`, compacted: ``index`` (UInt32,
    into the full sample order) and the same fields as the buffer, one per covered
    sample; ``valid`` is True for all of them. ``count`` is their number (None while a
    pass launched with capacities has not ended: then the arrays have one lane per unit of
    capacity and ``live``, UInt32 of width 1 on the device, says how many are covered
    samples); ``live`` is that count on the device."""

    geometry: EyeGeometry
    index: object
    prim: object
    b1: object
    b2: object
    object: object
    count: int | None
    total: int
    front: object = None
    valid: bool = True
    live: object = None

    @property
    def lanes(self) -> int:
        """Lanes of the arrays (``count``, or the capacity)."""
        return dr.width(self.index)


def pixel_objects(valid: np.ndarray, obj: np.ndarray, width: int, height: int, samples: int) -> np.ndarray:
    """Per-pixel object index from per-sample ``valid`` and ``obj`` (sample order of
    :class:`VisibilityBuffer`): the object when all k² samples hit it, −1 when none hits
    anything, −2 when they differ (an edge between objects, or partial coverage)."""
    o = np.where(valid, obj.astype(np.int64), -1).reshape(height, width, samples * samples)
    same = (o == o[:, :, :1]).all(axis=2)
    return np.where(same, o[:, :, 0], -2).astype(np.int32)


def pixel_rays(camera, samples: int = 1):
    """Origins (on the near plane) and directions (z = −1) of GL's sample rays, eye space.

    Returns Dr.Jit ``(o, d, tmax)`` with Array3f o, d and tmax = far − near.
    """
    W, H, k = camera.width, camera.height, samples
    n = W * H * k * k
    idx = dr.arange(jit.UInt32, n)
    sub = idx % (k * k)
    pix = idx // (k * k)
    col, row = pix % W, pix // W
    ox = (jit.Float(sub % k) + 0.5) / k
    oy = (jit.Float(sub // k) + 0.5) / k
    # float64 here: pixel positions of a 16k image are exact and the ray direction is
    # rounded once to float32.
    x = (jit.Float64(col) + jit.Float64(ox)) / W * 2.0 - 1.0
    y = 1.0 - (jit.Float64(row) + jit.Float64(oy)) / H * 2.0
    tan_half = np.tan(np.radians(camera.fovy) / 2.0)
    aspect = W / H
    d = mi.Vector3f(jit.Float(x * (aspect * tan_half)), jit.Float(y * tan_half), -1.0)
    o = mi.Point3f(d * camera.near)
    return o, d, float(camera.far - camera.near)


def _mitsuba_scene(geo: EyeGeometry):
    """The geometry's Mitsuba scene (acceleration structure), built once per geometry."""
    if "mitsuba" not in geo._device:
        geo._device["mitsuba"] = _build_mitsuba_scene(geo)
    return geo._device["mitsuba"]


def _build_mitsuba_scene(geo: EyeGeometry):
    mesh = mi.Mesh("shadecmp", len(geo.positions), len(geo.faces), has_vertex_normals=False)
    params = mi.traverse(mesh)
    params["vertex_positions"] = jit.Float(np.ascontiguousarray(geo.positions, dtype=np.float32).ravel())
    params["faces"] = jit.UInt32(np.ascontiguousarray(geo.faces, dtype=np.uint32).ravel())
    params.update()
    return mi.load_dict({"type": "scene", "mesh": mesh})


METHODS = ("raster", "raycast")


def visibility(scene: Scene, samples: int = 1, geometry: EyeGeometry | None = None, method: str = "raster",
               subpixel_bits: int = _raster.SUBPIXEL_BITS, wait: bool = True) -> VisibilityBuffer:
    """Which triangle every sample sees: by GL's rasterization rules, or by ray casting.

    Parameters
    ----------
    scene : Scene
    samples : int
        k for a k×k stratified grid per pixel (1: pixel centres, as GL samples).
    geometry : EyeGeometry, optional
        Reuse an already transformed geometry (``eye_geometry(scene)``); by default the
        last geometries are kept and reused while camera and objects stay the same.
    method : "raster" | "raycast"
        ``"raster"``: OpenGL 2.1 chapter 3 as llvmpipe implements it
        (:func:`localmodel.raster.rasterize`: clipping, window coordinates snapped to
        ``2^-subpixel_bits`` pixel, integer edge functions with the fill rule, depth LESS
        with the first drawn winning ties). ``"raycast"``: Mitsuba rays through the same
        sample positions against the exact triangles.
    subpixel_bits : int
        ``GL_SUBPIXEL_BITS`` of the rasterizer (llvmpipe: 8).
    wait : bool
        Return with the pass done and timed (``seconds``). False (rasterization): return
        as soon as it is launched, with no host synchronisation where the previous frame of
        the same structure gave the capacities (:mod:`localmodel.raster.capacity`); the
        pass ends when it is read (:func:`~localmodel.shading.shade` reads it at the end
        of its own work: one synchronisation for the frame), and ``seconds`` is None.

    Notes
    -----
    ``seconds`` of the result is the visibility pass (vertex processing and rasterization,
    or ray casting); ``setup_seconds`` the transform to eye space and, for ray casting, the
    acceleration structure's build (0 when they were kept).
    """
    if samples < 1:
        raise ValueError(f"samples must be >= 1 (got {samples})")
    if method not in METHODS:
        raise ValueError(f"method must be one of {', '.join(METHODS)} (got {method!r})")
    t_setup = time.perf_counter()
    geo = geometry if geometry is not None else eye_geometry(scene)
    if method == "raster":
        geo.raster_inputs()
        if wait:
            dr.sync_thread()
        t0 = time.perf_counter()
        frame = _RasterFrame(geo, scene.camera, samples, subpixel_bits)
        if wait:
            frame.settle()
            dr.sync_thread()
        return VisibilityBuffer(width=scene.camera.width, height=scene.camera.height, samples=samples,
                                geometry=geo, seconds=time.perf_counter() - t0 if wait else None,
                                setup_seconds=t0 - t_setup, method=method, _frame=frame)
    mscene = _mitsuba_scene(geo)
    dr.sync_thread()
    t0 = time.perf_counter()
    setup = t0 - t_setup
    o, d, tmax = pixel_rays(scene.camera, samples)
    pi = mscene.ray_intersect_preliminary(mi.Ray3f(o, d, tmax))
    valid = pi.is_valid()
    prim = dr.select(valid, pi.prim_index, 0)
    fields_ = dict(
        valid=valid, prim=prim,
        b1=dr.select(valid, pi.prim_uv.x, 0.0), b2=dr.select(valid, pi.prim_uv.y, 0.0),
        depth=dr.select(valid, pi.t + scene.camera.near, 0.0),
        object=dr.gather(jit.UInt32, geo.indices()["face_object"], prim, valid),
        front=dr.gather(jit.Bool, geo.indices()["face_front"], prim, valid),
    )
    dr.eval(fields_)
    dr.sync_thread()
    return VisibilityBuffer(width=scene.camera.width, height=scene.camera.height, samples=samples,
                            geometry=geo, seconds=time.perf_counter() - t0, setup_seconds=setup, method=method,
                            _samples=fields_)
