"""The true surfaces of a scene's objects, shared by both reference tiers.

A GLUT sphere or torus is a tessellation of a surface we know exactly; the references
render the surface, not the triangles. Each object becomes a :class:`Surface`:

- ``sphere``: Mitsuba's analytic sphere when the modelview is a similarity (rotation,
  translation, uniform scale), else a fine proxy mesh; the exact tier then solves the
  ray-quadric equation in object space in float64 either way.
- ``torus``: a fine proxy mesh with analytic normals, fine enough that it lies within
  ``tolerance_px`` of the true surface on screen (or the finest allowed, with the achieved
  distance reported); the exact tier refines every hit to the true torus by Newton steps
  on its signed distance along the ray.
- ``planar`` (the cube): its triangles are the exact surface.
- ``mesh``: a ``mesh`` object with a finer ``reference`` mesh, which stands for the
  surface; without one the object is ``undefined``: it still occludes, but the shading
  error on it is undefined and the references say so instead of inventing a surface.

Frames: object space (the shape's own), eye space (OpenGL's, camera at the origin
looking down −z). Lengths in scene units unless named ``_px`` (pixels at the object's
nearest depth).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from localmodel import Scene, geometry
from localmodel._platform import jit, mi

__all__ = ["Surface", "surfaces", "mitsuba_shape", "TOLERANCE_PX", "MAX_SEGMENTS"]

TOLERANCE_PX = 0.01
"""Default largest distance, in pixels, between a proxy mesh and its true surface."""

MAX_SEGMENTS = 1024
"""Most segments per direction of a proxy tessellation (2·1024² triangles for a torus)."""


@dataclass(frozen=True, eq=False)
class Surface:
    """One object's true surface and the triangles (if any) Mitsuba intersects for it.

    Attributes
    ----------
    index : int           the object's index in ``scene.objects``
    kind : str            "sphere" | "torus" | "planar" | "mesh" | "undefined"
    modelview : ndarray   object → eye (float64 4×4)
    params : dict         the shape's parameters (radius; inner, outer; ...)
    proxy : Mesh or None  object-space triangles to intersect; None: Mitsuba's sphere
    segments : tuple      the proxy's tessellation (slices, stacks) / (sides, rings), or ()
    sagitta : float       largest distance of the proxy from the true surface, scene units
    sagitta_px : float    the same in pixels at the object's nearest depth
    note : str            one line for the report
    """

    index: int
    kind: str
    modelview: np.ndarray
    params: dict
    proxy: geometry.Mesh | None
    segments: tuple = ()
    sagitta: float = 0.0
    sagitta_px: float = 0.0
    note: str = ""

    @property
    def defined(self) -> bool:
        return self.kind != "undefined"

    @property
    def inverse(self) -> np.ndarray:
        """Eye → object (float64 4×4)."""
        return np.linalg.inv(self.modelview)


def _is_similarity(m3: np.ndarray, rtol: float = 1e-9) -> bool:
    g = m3.T @ m3
    s = np.trace(g) / 3.0
    return s > 0 and np.allclose(g, s * np.eye(3), rtol=0.0, atol=rtol * s)


def _pixels_per_unit(scene: Scene, mv: np.ndarray, bound: float) -> float:
    """Screen pixels per scene unit at the nearest depth of a sphere of radius ``bound``
    (object units) around the object's origin; a conservative (largest) value."""
    cam = scene.camera
    scale = float(np.linalg.norm(mv[:3, :3], 2))
    centre = mv[:3, 3]
    z = max(cam.near, -centre[2] - bound * scale)
    return cam.height / (2.0 * math.tan(math.radians(cam.fovy) / 2.0) * z) * scale


def _segments(radius: float, ppu: float, tolerance_px: float, at_least: int) -> tuple[int, float]:
    """Segments of a circle of ``radius`` whose chords stay within ``tolerance_px``."""
    sag_units = tolerance_px / ppu
    if sag_units >= radius:
        n = 3
    else:
        n = math.ceil(math.pi / math.acos(1.0 - sag_units / radius))
    n = int(min(max(n, at_least, 3), MAX_SEGMENTS))
    return n, radius * (1.0 - math.cos(math.pi / n))


def surfaces(scene: Scene, tolerance_px: float = TOLERANCE_PX) -> list[Surface]:
    """The true surface of every object of ``scene`` (same order as ``scene.objects``)."""
    out = []
    view = scene.camera.view
    for k, obj in enumerate(scene.objects):
        mv = obj.modelview(view)
        p = dict(obj.params)
        if obj.shape == "sphere":
            r = p["radius"]
            if _is_similarity(mv[:3, :3]):
                out.append(Surface(k, "sphere", mv, p, None, note="analytic sphere (Mitsuba)"))
                continue
            ppu = _pixels_per_unit(scene, mv, r)
            n, sag = _segments(r, ppu, tolerance_px, max(p["slices"], p["stacks"]))
            out.append(Surface(k, "sphere", mv, p, geometry.sphere(r, n, n), (n, n), sag, sag * ppu,
                               note=f"ellipsoid: proxy sphere {n}×{n}, hits solved exactly"))
        elif obj.shape == "torus":
            r, R = p["inner"], p["outer"]
            ppu = _pixels_per_unit(scene, mv, R + r)
            # The two chord errors add (at most), so each gets half the tolerance.
            sides, sag_s = _segments(r, ppu, tolerance_px / 2, p["sides"])
            rings, sag_r = _segments(R + r, ppu, tolerance_px / 2, p["rings"])
            sag = sag_s + sag_r
            out.append(Surface(k, "torus", mv, p, geometry.torus(r, R, sides, rings), (sides, rings),
                               sag, sag * ppu, note=f"torus: proxy {sides}×{rings}, refined by Newton"))
        elif obj.shape == "cube":
            out.append(Surface(k, "planar", mv, p, obj.mesh, note="cube: its faces are exact"))
        elif obj.reference is not None:
            ref = geometry.load_mesh(obj.reference, obj.vertex_normals)
            out.append(Surface(k, "mesh", mv, p, ref,
                               note=f"mesh: reference mesh {obj.reference} ({len(ref.faces)} triangles)"))
        else:
            out.append(Surface(k, "undefined", mv, p, obj.mesh,
                               note=f"object {k} (mesh, {len(obj.mesh.faces)} triangles) has no finer "
                                    "reference mesh: shading error undefined for object "
                                    f"{k}"))
    return out


def eye_mesh(surface: Surface) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The proxy's eye-space positions, unit normals (inverse transpose) and faces, float64
    (computed once per Surface, read only)."""
    cached = surface.__dict__.get("_eye_mesh")
    if cached is None:
        cached = _eye_mesh(surface)
        for a in cached:
            a.setflags(write=False)
        surface.__dict__["_eye_mesh"] = cached       # a frozen dataclass: set through __dict__
    return cached


def _eye_mesh(surface: Surface) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    m = surface.proxy
    mv = surface.modelview
    P = m.positions @ mv[:3, :3].T + mv[:3, 3]
    N = m.normals @ np.linalg.inv(mv[:3, :3])
    length = np.linalg.norm(N, axis=1, keepdims=True)
    N = np.divide(N, length, out=np.zeros_like(N), where=length > 0)
    return P, N, m.faces


def mitsuba_shape(surface: Surface, bsdf=None, emitter=None):
    """A Mitsuba shape of the surface in eye space, with an optional BSDF and area emitter.

    Spheres without a proxy become Mitsuba's analytic ``sphere``; everything else a
    ``mi.Mesh`` of the proxy with its (unit, eye-space) vertex normals.
    """
    if surface.proxy is None:
        r = surface.params["radius"]
        d = {"type": "sphere", "to_world": mi.ScalarTransform4f(surface.modelview @ np.diag([r, r, r, 1.0]))}
        if bsdf is not None:
            d["bsdf"] = bsdf
        if emitter is not None:
            d["emitter"] = emitter
        return mi.load_dict(d)
    P, N, F = eye_mesh(surface)
    props = mi.Properties()
    if bsdf is not None:
        props["bsdf"] = bsdf
    if emitter is not None:
        props["emitter"] = emitter
    mesh = mi.Mesh(f"object{surface.index}", len(P), len(F), props=props, has_vertex_normals=True)
    params = mi.traverse(mesh)
    params["vertex_positions"] = jit.Float(np.ascontiguousarray(P, np.float32).ravel())
    params["vertex_normals"] = jit.Float(np.ascontiguousarray(N, np.float32).ravel())
    params["faces"] = jit.UInt32(np.ascontiguousarray(F, np.uint32).ravel())
    params.update()
    return mesh
