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
- ``teapot``: GLUT's teapot is 32 bicubic Bézier patches (:mod:`localmodel.teapot`); a
  fine proxy mesh of the same patches (a uniform grid whose chords stay within
  ``tolerance_px`` of the patches, by the bound on their second derivatives) finds each
  hit, and the exact tier solves it again on the patch by Newton steps in (t, u, v).
- ``disk``: Mitsuba's analytic ``disk`` finds each hit, and the exact tier solves the
  ray-plane equation in object space in float64;
- ``cylinder``: Mitsuba's analytic ``cylinder`` when the modelview keeps the tube's cross
  section a circle (x and y axes orthogonal, of equal length, normal to z), else a fine
  proxy mesh (as the ellipsoid's); the exact tier solves the ray-quadric equation
  x² + y² = r² in object space in float64 either way, 0 ≤ z ≤ height;
- ``planar`` (the cube and the rectangle): their triangles (one quad per face, whatever
  the object's ``divisions``) are the exact surface.
- ``mesh``: a ``mesh`` object with a finer ``reference`` mesh, which stands for the
  surface, or with ``surface = "mesh"``: its own triangles are the surface (a Mitsuba
  scene's meshes, as Mitsuba renders them).
- ``subdivision``: a ``mesh`` object without one. Its *finest mesh* stands for the
  surface: the mesh as given (``mesh_data``, not a simplified level) refined by Loop
  subdivision to its limit surface (:mod:`reference.subdivision`), with enough levels that
  the longest edge is about a pixel on screen (at most 2²¹ triangles). This is not a true
  surface; the Surface records how far the refinement moved it from the mesh
  (``displacement``, in scene units and pixels) and its note says so.
- ``undefined``: kept for objects with no surface at all (none today): such an object
  still occludes, but the shading error on it is undefined.

Frames: object space (the shape's own), eye space (OpenGL's, camera at the origin
looking down −z). Lengths in scene units unless named ``_px`` (pixels at the object's
nearest depth).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from localmodel import Scene, geometry, lod, teapot
from localmodel._platform import jit, mi

from .subdivision import levels_for, loop_subdivide

__all__ = ["Surface", "surfaces", "mitsuba_shape", "teapot_proxy", "TOLERANCE_PX", "MAX_SEGMENTS",
           "MAX_TEAPOT_GRID"]

TOLERANCE_PX = 0.01
"""Default largest distance, in pixels, between a proxy mesh and its true surface."""

MAX_SEGMENTS = 1024
"""Most segments per direction of a proxy tessellation (2·1024² triangles for a torus)."""

MAX_TEAPOT_GRID = 182
"""Most vertices along a patch side of the teapot's proxy (64·181² ≈ 2.1 M triangles)."""


@dataclass(frozen=True, eq=False)
class Surface:
    """One object's true surface and the triangles (if any) Mitsuba intersects for it.

    Attributes
    ----------
    index : int           the object's index in ``scene.objects``
    kind : str            "sphere" | "torus" | "teapot" | "disk" | "cylinder" | "planar" | "mesh" |
                          "subdivision" | "undefined"
    modelview : ndarray   object → eye (float64 4×4)
    params : dict         the shape's parameters (radius; inner, outer; ...)
    proxy : Mesh or None  object-space triangles to intersect; None: Mitsuba's analytic sphere,
                          disk or cylinder
    segments : tuple      the proxy's tessellation (slices, stacks) / (sides, rings) / (grid,)
                          of a teapot / (Loop levels,) of a subdivision, or ()
    sagitta : float       largest distance of the proxy from the true surface, object units
                          (an upper bound for the teapot)
    sagitta_px : float    the same in pixels at the object's nearest depth
    displacement : float  subdivision: largest distance its refinement moved the mesh, scene
                          (eye-space) units; displacement_rms its RMS over the refined vertices
    displacement_px : float  the largest in pixels at the object's nearest depth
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
    displacement: float = 0.0
    displacement_rms: float = 0.0
    displacement_px: float = 0.0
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


def _round_tube(m3: np.ndarray, rtol: float = 1e-9) -> bool:
    """Whether ``m3`` keeps a cylinder's cross-section a circle, as Mitsuba's analytic
    ``cylinder`` needs: x and y images orthogonal, of equal length, both normal to z's."""
    x, y, z = m3[:, 0], m3[:, 1], m3[:, 2]
    s = float(x @ x)
    return s > 0 and abs(x @ y) <= rtol * s and abs(y @ y - s) <= rtol * s and \
        abs(x @ z) <= rtol * math.sqrt(s * (z @ z)) and abs(y @ z) <= rtol * math.sqrt(s * (z @ z))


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
        elif obj.shape == "teapot":
            cp = teapot.patches(p["size"])
            ppu = _pixels_per_unit(scene, mv, float(np.linalg.norm(cp, axis=-1).max()))
            grid, sag = _teapot_grid(cp, ppu, tolerance_px, int(p["grid"]))
            out.append(Surface(k, "teapot", mv, p, teapot_proxy(p["size"], grid), (grid,), sag, sag * ppu,
                               note=f"teapot: Bézier patches, proxy grid {grid} (within {sag * ppu:.2g} px), "
                                    "hits solved on the patches by Newton"))
        elif obj.shape == "cube":
            out.append(Surface(k, "planar", mv, p, geometry.cube(p["size"]), note="cube: its faces are exact"))
        elif obj.shape == "rectangle":
            out.append(Surface(k, "planar", mv, p, geometry.rectangle(p["width"], p["height"]),
                               note="rectangle: its two triangles are exact"))
        elif obj.shape == "disk":
            out.append(Surface(k, "disk", mv, p, None, note="analytic disk (Mitsuba), hits solved on its plane"))
        elif obj.shape == "cylinder":
            r, h = p["radius"], p["height"]
            if _round_tube(mv[:3, :3]):
                out.append(Surface(k, "cylinder", mv, p, None, note="analytic cylinder (Mitsuba), hits solved exactly"))
                continue
            ppu = _pixels_per_unit(scene, mv, math.hypot(r, h))
            n, sag = _segments(r, ppu, tolerance_px, p["slices"])
            out.append(Surface(k, "cylinder", mv, p, geometry.cylinder(r, h, n, 1), (n, 1), sag, sag * ppu,
                               note=f"elliptic cylinder: proxy {n} slices, hits solved exactly"))
        elif obj.surface == "mesh":
            out.append(Surface(k, "mesh", mv, p, obj.mesh_data,
                               note=f"mesh: its own {len(obj.mesh_data.faces)} triangles are the surface"))
        elif obj.reference is not None:
            ref = geometry.load_mesh(obj.reference, obj.vertex_normals)
            out.append(Surface(k, "mesh", mv, p, ref,
                               note=f"mesh: reference mesh {obj.reference} ({len(ref.faces)} triangles)"))
        else:
            out.append(_subdivision(scene, k, obj, mv, p))
    return out


_REFINED: dict = {}
"""The last two refined meshes, by mesh content and levels (the exact and the physical tier
of one scene, and every level of detail of it, refine the same mesh)."""


def _subdivision(scene: Scene, k: int, obj, mv: np.ndarray, p: dict) -> Surface:
    """The finest mesh of mesh object ``k``: its own mesh refined by Loop subdivision."""
    mesh = obj.mesh_data
    ppu = _pixels_per_unit(scene, mv, float(np.linalg.norm(mesh.positions, axis=1).max()))
    levels = levels_for(mesh, ppu)
    key = (lod.mesh_key(mesh), levels)
    refined = _REFINED.pop(key, None) or loop_subdivide(mesh, levels)
    _REFINED[key] = refined                              # most recent last
    while len(_REFINED) > 2:
        _REFINED.pop(next(iter(_REFINED)))
    scale = float(np.linalg.norm(mv[:3, :3], 2))
    d, d_rms, d_px = refined.displacement * scale, refined.displacement_rms * scale, refined.displacement * ppu
    note = (f"object {k} (mesh, {len(mesh.faces)} triangles): the truth is the finest mesh, not a true surface: "
            f"the mesh refined by {levels} level{'s' if levels != 1 else ''} of Loop subdivision to its limit "
            f"surface ({len(refined.mesh.faces)} triangles, {refined.creases} crease edges kept sharp), "
            f"which moved it by up to {d:.3g} scene units ({d_px:.3g} px; RMS {d_rms:.3g})")
    return Surface(k, "subdivision", mv, p, refined.mesh, (levels,), displacement=d, displacement_rms=d_rms,
                   displacement_px=d_px, note=note)


def _teapot_grid(cp: np.ndarray, ppu: float, tolerance_px: float, at_least: int) -> tuple[int, float]:
    """The uniform patch grid (vertices per side) whose triangles stay within
    ``tolerance_px`` of every patch, and the bound on their distance (object units).

    A triangle of the grid (legs h = 1/(grid − 1) in (u, v)) is within
    (h²/4)·max_e |∂²S/∂e²| ≤ (h²/4)·(max(|S_uu|, |S_vv|) + |S_uv|) of its patch (linear
    interpolation error on a right triangle, whose farthest point from its vertices is the
    hypotenuse's midpoint at h/√2), bounded by the control points' second differences."""
    bound = max(max(uu, vv) + uv for uu, uv, vv in (teapot.second_derivative_bounds(c) for c in cp))
    sag_units = tolerance_px / ppu
    grid = math.ceil(math.sqrt(bound / (4.0 * sag_units))) + 1
    grid = int(min(max(grid, at_least, 2), MAX_TEAPOT_GRID))
    h = 1.0 / (grid - 1)
    return grid, bound * h * h / 4.0


@lru_cache(maxsize=2)
def teapot_proxy(size: float, grid: int) -> geometry.Mesh:
    """The teapot's patches on a ``grid`` × ``grid`` lattice each (the vertices of
    :func:`localmodel.geometry.teapot`, same order) with the analytic outward normals
    (:func:`localmodel.teapot.outward_normals`) and the triangles wound counter-clockwise
    seen from outside (the reverse of freeglut's), for the references' ray casting."""
    S, n = teapot.grid_surface(size, grid)
    n[~np.isfinite(n).all(axis=1)] = 0.0
    faces = geometry.teapot_faces(grid)[:, ::-1].copy()
    return geometry.Mesh(S, n, faces)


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

    Spheres, disks and cylinders without a proxy become Mitsuba's analytic ``sphere``,
    ``disk`` and ``cylinder`` (its unit shape scaled to the object's radius and height);
    everything else a ``mi.Mesh`` of the proxy with its (unit, eye-space) vertex normals.
    """
    if surface.proxy is None:
        r = surface.params["radius"]
        h = surface.params.get("height", 1.0) if surface.kind == "cylinder" else r
        d = {"type": surface.kind, "to_world": mi.ScalarTransform4f(surface.modelview @ np.diag([r, r, h, 1.0]))}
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
