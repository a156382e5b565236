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

from typing import Literal

import numpy as np

from ._platform import dr, jit, to_jit
from .lighting import LightingSetup, MaterialArrays, color_sum, light, precision_types, unit_normal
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
    f = vis.geometry.device(T)["faces"]
    a0, a1, a2 = (dr.gather(type(attr), attr, dr.gather(jit.UInt32, fk, vis.prim), vis.valid) for fk in f)
    b1, b2 = T.Float(vis.b1), T.Float(vis.b2)
    return (1.0 - b1 - b2) * a0 + b1 * a1 + b2 * a2


class _Materials:
    """Front and back materials of the scene's objects, uniform when all lit objects share one."""

    def __init__(self, scene: Scene, setup: LightingSetup):
        self.scene, self.setup = scene, setup
        self.front = [o.material for o in scene.objects]
        self.back = [o.back_material for o in scene.objects]
        lit = [k for k, o in enumerate(scene.objects) if o.lit]
        self.uniform_front = len({self.front[k] for k in lit}) <= 1
        self.uniform_back = len({self.back[k] for k in lit}) <= 1
        self.first_lit = lit[0] if lit else 0

    def at(self, index, back: bool = False) -> MaterialArrays:
        mats = self.back if back else self.front
        if (self.uniform_back if back else self.uniform_front):
            return self.setup.uniform_material(mats[self.first_lit])
        return self.setup.gathered_material(mats, index)


def _select_material(front_mask, mf: MaterialArrays, mb: MaterialArrays) -> MaterialArrays:
    pick = lambda a, b: None if a is None else dr.select(front_mask, a, b)  # noqa: E731
    return MaterialArrays(*(pick(getattr(mf, k), getattr(mb, k))
                            for k in ("ambient", "diffuse", "specular", "emission", "shininess")))


def shade(scene: Scene, vis: VisibilityBuffer, mode: Mode = "phong", precision: str = "float32"):
    """Shade every sample of a visibility buffer.

    Parameters
    ----------
    scene : Scene
        Lights and materials may differ from the scene ``vis`` was computed for; the
        geometry and camera may not (checked).
    vis : VisibilityBuffer
    mode : "flat" | "gouraud" | "phong"
    precision : "float32" | "float64"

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
    vis = vis.covered                     # shade the covered samples only, scatter back below
    if vis.count == 0:
        return dr.zeros(T.Array3, vis.total)
    setup = LightingSetup(scene, T)
    g = vis.geometry.device(T)
    mats = _Materials(scene, setup)
    two_side = scene.light_model.two_side
    front = vis.front if two_side else None     # the visibility pass's facing, per sample

    if mode == "phong":
        # ---- Interpolate position and normal, renormalise, light per sample ----
        V = interpolate(g["positions"], vis, T)
        n = unit_normal(interpolate(g["normals"], vis, T), T)      # a zero normal stays zero
        primary, secondary = _light_points(V, n, vis.object, front, mats, setup, unit_normals=True)
    elif mode == "flat" and scene.options.flat == "centroid":
        # ---- Light each face at its centroid with its geometric normal, then look it up ----
        sides = [light(g["face_centroids"], g["face_normals"], mats.at(g["face_object"]), setup, True)]
        if two_side:
            sides.append(light(g["face_centroids"], -g["face_normals"], mats.at(g["face_object"], back=True),
                               setup, True))
        looked_up = [[None if c is None else dr.gather(T.Array3, c, vis.prim, vis.valid) for c in side]
                     for side in sides]
        primary, secondary = looked_up[0]
        if two_side:
            primary = dr.select(front, primary, looked_up[1][0])
            secondary = None if secondary is None else dr.select(front, secondary, looked_up[1][1])
    else:
        # ---- Light at the vertices, then interpolate (gouraud) or take the provoking vertex ----
        P, N = g["positions"], g["normals"]
        sides = [(mats.at(g["vertex_object"]), N)]
        if two_side:
            sides.append((mats.at(g["vertex_object"], back=True), -N))
        per_side = []
        for m, n in sides:
            primary, secondary = light(P, n, m, setup)
            # One kernel for all vertex colours: gathering from unevaluated components
            # would evaluate (and recompute) each component in a kernel of its own.
            dr.eval(primary, secondary)
            if mode == "gouraud":
                per_side.append([None if c is None else interpolate(c, vis, T) for c in (primary, secondary)])
            else:
                last = dr.gather(jit.UInt32, g["faces"][2], vis.prim, vis.valid)
                per_side.append([None if c is None else dr.gather(T.Array3, c, last, vis.valid)
                                 for c in (primary, secondary)])
        primary, secondary = per_side[0]
        if two_side:
            (pb, sb) = per_side[1]
            primary = dr.select(front, primary, pb)
            secondary = None if secondary is None else dr.select(front, secondary, sb)

    c = _finish(scene, color_sum(primary, secondary, scene.options.clamp, _limit(setup)), vis.object, vis.valid, T)
    out = dr.zeros(T.Array3, vis.total)
    dr.scatter(out, c, vis.index)
    return out


def _light_points(V, n, index, front, mats: _Materials, setup: LightingSetup, unit_normals: bool = False):
    """Light points of objects ``index``; with two-sided lighting, back-facing points
    (``front`` false) use the back material and −n."""
    if front is None:
        return light(V, n, mats.at(index), setup, unit_normals)
    m = _select_material(front, mats.at(index), mats.at(index, back=True))
    return light(V, dr.select(front, n, -n), m, setup, unit_normals)


def _limit(setup: LightingSetup):
    """The colour sum's saturation bound where the setup saturates (see ``light``)."""
    return setup.max_value if setup.saturate else None


def _finish(scene: Scene, c, index, valid, T):
    """Unlit objects (``glDisable(GL_LIGHTING)``) take their colour; uncovered samples are 0."""
    lit = [o.lit for o in scene.objects]
    if not all(lit):
        big = float(np.finfo(T.np).max)     # a colour beyond the precision's range saturates
        colors = np.clip(np.array([o.color[:3] for o in scene.objects], dtype=np.float64), -big, big).astype(T.np)
        table = T.Array3(*(to_jit(T.Float, colors[:, k]) for k in range(3)))
        unlit_c = dr.gather(T.Array3, table, index, valid)
        if scene.options.clamp:
            unlit_c = dr.clip(unlit_c, 0.0, 1.0)
        if any(lit):
            is_lit = dr.gather(jit.Bool, to_jit(jit.Bool, lit), index, valid)
            c = dr.select(is_lit, c, unlit_c)
        else:
            c = unlit_c
    return dr.select(valid, c, 0.0)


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
    mats = _Materials(scene, setup)
    front = front if scene.light_model.two_side else None
    if renormalize:
        n = unit_normal(n, T)
    primary, secondary = _light_points(V, n, index, front, mats, setup, unit_normals=renormalize)
    return _finish(scene, color_sum(primary, secondary, scene.options.clamp, _limit(setup)), index, valid, T)


def resolve(vis: VisibilityBuffer, colour) -> np.ndarray:
    """Box-filter the samples into an image: numpy (height, width, 3), row 0 at the top."""
    k2 = vis.samples ** 2
    # One interleaved transfer (dr.ravel: x0 y0 z0 x1 ...) instead of three and a stack.
    img = np.array(dr.ravel(colour)).reshape(vis.height, vis.width, k2, 3)
    return img[:, :, 0, :] if k2 == 1 else img.mean(axis=2)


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
    vis = visibility(scene, samples)
    return resolve(vis, shade(scene, vis, mode, precision))
