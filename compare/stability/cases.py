"""The stability battery's cases: stiff and extreme inputs of the lighting equation, and
the cases a scene's own lights, materials and surfaces give (:func:`scene_cases`).

Each :class:`Case` builds a :class:`Probe` (a scene and eye-space points, or whole
images); :mod:`compare.stability.judge` evaluates it. This module is the catalogue: data
and the small functions that make it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np

from .bounds import EPS32, FLOOR_FRACTION, RANGE_REASON

__all__ = ["CASES", "Case", "Probe", "scene_cases"]

# ---- Cases ----------------------------------------------------------------------------

@dataclass
class Probe:
    """What a case evaluates: a scene and points on it.

    ``V``, ``n``: (N, 3) float64 points and normals, eye space (or object space of
    ``index``'s objects when ``object_space``); ``index`` the object of each point;
    ``front`` front-facing (two-sided scenes); ``delta`` an offset added to V by the
    reference only (an input the kernel's coordinates cannot hold); ``renormalize``:
    the Phong path (normals normalised first, then known unit). ``scale`` overrides the
    case's colour scale; ``loss_bound``/``reason`` override the case's.
    ``render``: evaluate whole images instead (:func:`_run_render`).
    """

    scene: object
    V: np.ndarray | None = None
    n: np.ndarray | None = None
    index: np.ndarray | None = None
    front: np.ndarray | None = None
    delta: np.ndarray | None = None
    renormalize: bool = False
    object_space: bool = False
    scale: float | None = None
    loss_bound: float | None = None
    reason: str | None = None
    render: dict | None = None
    expect_kernel_as_given: bool = False


@dataclass(frozen=True)
class Case:
    """One case of the battery.

    ``build()`` returns a :class:`Probe` (or, for ``kind = "refused"``, a scene document
    that loading must refuse, with ``refused_field`` the field it must name).
    ``reason`` and ``loss_bound`` state the precision loss the case expects (its cause,
    and the largest relative error that cause explains); ``arithmetic`` is the
    reference's (``"longdouble"`` or ``"mpmath"``). ``kind``: ``"points"``, ``"render"``,
    ``"sampling"`` or ``"refused"``.
    """

    name: str
    group: str
    what: str
    build: Callable[[], object]
    reason: str = ""
    loss_bound: float | None = None
    arithmetic: str = "longdouble"
    kind: str = "points"
    refused_field: str = ""
    heavy: bool = False


def _load(doc):
    import localmodel as lm
    return lm.load_scene(doc)


def _rng(seed: int):
    return np.random.default_rng(seed)


def _unit(v):
    v = np.asarray(v, np.float64)
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def _frame(axis):
    """Two unit vectors perpendicular to the unit ``axis`` (N, 3) and to each other."""
    axis = np.atleast_2d(axis)
    helper = np.where(np.abs(axis[:, :1]) < 0.9, [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
    t = _unit(np.cross(axis, helper))
    b = np.cross(axis, t)
    return t, b


def _around(axis, angles, rng):
    """Unit vectors at the given angles (radians) from ``axis``, random azimuth."""
    axis = np.broadcast_to(_unit(axis), (len(angles), 3))
    t, b = _frame(axis)
    phi = rng.uniform(0, 2 * np.pi, len(angles))[:, None]
    a = np.asarray(angles)[:, None]
    return np.cos(a) * axis + np.sin(a) * (np.cos(phi) * t + np.sin(phi) * b)


def _graze(axis, sines, rng):
    """Unit normals n with n·axis = sines (|sines| ≪ 1): n = cos·t + sin·axis, t ⟂ axis."""
    axis = np.broadcast_to(_unit(axis), (len(sines), 3))
    t, b = _frame(axis)
    phi = rng.uniform(0, 2 * np.pi, len(sines))[:, None]
    s = np.asarray(sines, np.float64)[:, None]
    return np.sqrt(1 - s * s) * (np.cos(phi) * t + np.sin(phi) * b) + s * axis


def _box(rng, count, lo=(-1.0, -1.0, -4.0), hi=(1.0, 1.0, -2.0)):
    return rng.uniform(lo, hi, (count, 3))


def _doc(lights, material=None, *, clamp=False, two_side=False, local_viewer=False, specular="blinn",
         normalize=False, global_ambient=(0.0, 0.0, 0.0), objects=None, camera=None, extended=True, max_lights=8):
    mat = {"ambient": [0.2, 0.2, 0.2], "diffuse": [0.8, 0.7, 0.6], "specular": [0.5, 0.5, 0.5], "shininess": 20.0}
    mat.update(material or {})
    return {"camera": camera or {"width": 8, "height": 8},
            "light_model": {"ambient": list(global_ambient), "local_viewer": local_viewer, "two_side": two_side},
            "options": {"clamp": clamp, "specular": specular, "normalize": normalize, "extended": extended,
                        "max_lights": max_lights},
            "lights": lights,
            "objects": objects or [{"shape": "sphere", "material": mat}]}


_WHITE = {"ambient": [0.0, 0.0, 0.0], "diffuse": [0.0, 0.0, 0.0], "specular": [1.0, 1.0, 1.0]}
_SPEC_ONLY = {"ambient": [0.0, 0.0, 0.0], "diffuse": [0.0, 0.0, 0.0], "specular": [1.0, 1.0, 1.0],
              "emission": [0.0, 0.0, 0.0]}


# -- shininess --------------------------------------------------------------------------

def _shininess_probe(s: float, renormalize: bool, model: str = "blinn", count: int = 1200):
    rng = _rng(int(s * 7) % 1000 + (1 if renormalize else 0))
    L = _unit([1.0, 1.0, 1.0])
    E = np.array([0.0, 0.0, 1.0])
    h = _unit(L + E)
    width = math.acos(2.0 ** (-1.0 / s)) if s > 0 else 0.5      # half width at half maximum
    q = count // 4
    peak_axis = h if model == "blinn" else None
    if model == "phong":       # R·E peaks where n bisects L and E too
        peak_axis = h
    near = _around(peak_axis, np.abs(rng.normal(0, 1.5 * width, 2 * q)), rng)
    hemi = _around(L, rng.uniform(0, np.pi / 2 - 1e-3, q), rng)
    # n ⟂ h with n·L > 0: the 0⁰ points (n·h = 0 exactly up to float64 rounding)
    t, b = _frame(h[None, :])
    perp = []
    while len(perp) < count - 3 * q:
        phi = rng.uniform(0, 2 * np.pi)
        v = math.cos(phi) * t[0] + math.sin(phi) * b[0]
        if v @ L > 0.05:
            perp.append(v)
    n = np.concatenate([near, hemi, np.array(perp)])
    V = _box(rng, len(n))
    doc = _doc([{"position": [1.0, 1.0, 1.0, 0.0], "diffuse": [0, 0, 0], "specular": [1, 1, 1]}],
               {**_SPEC_ONLY, "shininess": s}, specular=model)
    return Probe(_load(doc), V, n, renormalize=renormalize, scale=1.0)


def _shininess_cases():
    out = []
    for s in (0.0, 1e-3, 1.0, 128.0, 1e3, 1e4, 1e5):
        label = f"{s:g}"
        stiff = s >= 1e3
        raw_reason = ("raw normals (flat/Gouraud without GL_NORMALIZE) are used as given: float32 rounding "
                      f"leaves |n| = 1 ± 6e-8 and GL's (n·h)^s amplifies it {s:g}-fold (relative error ≈ s·6e-8); "
                      "with GL_NORMALIZE or Phong shading the accurate form applies")
        out.append(Case(f"shininess_{label}_vertex", "shininess",
                        f"(n·h)^{label} at raw unit normals (vertex path), Blinn, near the peak, over the "
                        "lit hemisphere and at n ⟂ h (0⁰)",
                        lambda s=s: _shininess_probe(s, False),
                        reason=raw_reason if stiff else "", loss_bound=(40 * s * EPS32) if stiff else None,
                        arithmetic="mpmath" if s == 1e5 else "longdouble"))
        out.append(Case(f"shininess_{label}_phong", "shininess",
                        f"(n·h)^{label} at renormalised normals (Phong path), Blinn",
                        lambda s=s: _shininess_probe(s, True),
                        reason=("the accurate form keeps about √(2s·δ)·ε: relative error ≈ "
                                f"{4 * math.sqrt(s) * EPS32:.1e} at s = {s:g}") if s > 1e4 else "",
                        loss_bound=(20 * math.sqrt(s) * EPS32) if s > 1e4 else None,
                        arithmetic="mpmath" if s == 1e5 else "longdouble"))
    out.append(Case("shininess_1e5_phong_model", "shininess",
                    "(R·E)^1e5 at renormalised normals (the seed's Phong specular)",
                    lambda: _shininess_probe(1e5, True, "phong"),
                    reason="the accurate form keeps about √(2s·δ)·ε (R computed from n and L)",
                    loss_bound=60 * math.sqrt(1e5) * EPS32))
    return out


def _power_underflow_probe(count=600):
    """(n·h)^128 just below float64's normal range: n·h in [2^-8, 2^-7.98) gives 2^-1024…2^-1021."""
    rng = _rng(17)
    L = _unit([1.0, 1.0, 1.0])
    h = _unit(L + np.array([0.0, 0.0, 1.0]))
    t, b = _frame(h[None, :])
    n = []
    while len(n) < count:
        c = rng.uniform(2.0 ** -8.002, 2.0 ** -7.98)
        phi = rng.uniform(0, 2 * np.pi)
        v = c * h + math.sqrt(1 - c * c) * (math.cos(phi) * t[0] + math.sin(phi) * b[0])
        if v @ L > 0.05:
            n.append(v)
    n = np.array(n)
    doc = _doc([{"position": [1.0, 1.0, 1.0, 0.0], "diffuse": [0.8, 0.8, 0.8], "specular": [1, 1, 1]}],
               {"ambient": [0.2, 0.2, 0.2], "diffuse": [0.8, 0.7, 0.6], "specular": [1, 1, 1], "shininess": 128.0},
               clamp=True, extended=False)
    return Probe(_load(doc), _box(rng, count), n, scale=1.0)


def _half_vector_zero_probe(count=300):
    """A directional light exactly opposite the viewer, L = −E: h = normalize(0) where n·L > 0."""
    rng = _rng(18)
    n = _around([0.0, 0.0, -1.0], rng.uniform(0, 1.2, count), rng)     # facing the light, away from the eye
    doc = _doc([{"position": [0.0, 0.0, -1.0, 0.0], "diffuse": [0.8, 0.8, 0.8], "specular": [1, 1, 1]}],
               {"ambient": [0.2, 0.2, 0.2], "diffuse": [0.8, 0.7, 0.6], "specular": [1, 1, 1], "shininess": 10.0},
               global_ambient=(0.1, 0.1, 0.1))
    return Probe(_load(doc), _box(rng, count), n, scale=1.0)


def _point_at_eye_probe(count=300):
    """Points at the eye (V = 0) with a local viewer: E = normalize(0)."""
    rng = _rng(19)
    n = _unit(rng.normal(size=(count, 3)))
    doc = _doc([{"position": [1.0, 2.0, 2.0, 1.0], "diffuse": [0.8, 0.8, 0.8], "specular": [1, 1, 1]}],
               {"ambient": [0.2, 0.2, 0.2], "diffuse": [0.8, 0.7, 0.6], "specular": [1, 1, 1], "shininess": 10.0},
               local_viewer=True, global_ambient=(0.1, 0.1, 0.1))
    return Probe(_load(doc), np.zeros((count, 3)), n, scale=1.0)


def _sampling_case(s: float):
    return Case(f"highlight_sampling_{s:g}", "shininess",
                f"exact reference's pixels vs the pixel-area integral, shininess {s:g}, seed-example-2's pixel size",
                lambda s=s: s, kind="sampling")


# -- grazing ----------------------------------------------------------------------------

def _graze_probe(positional: bool, specular: bool, count=900):
    rng = _rng(11 if positional else 12)
    V = _box(rng, count)
    if positional:
        Pl = np.array([0.3, 2.0, -1.0])
        L = _unit(Pl - V)
        light = {"position": [*Pl, 1.0], "diffuse": [0.8, 0.8, 0.8], "specular": [1, 1, 1],
                 "attenuation": [1.0, 0.1, 0.0]}
    else:
        L = np.broadcast_to(_unit([1.0, 2.0, 2.0]), (count, 3))
        light = {"position": [1.0, 2.0, 2.0, 0.0], "diffuse": [0.8, 0.8, 0.8], "specular": [1, 1, 1]}
    sines = np.repeat([1e-8, -1e-8, 0.0], count // 3)
    n = _graze(L, sines, rng)
    mat = {"ambient": [0, 0, 0], "diffuse": [1, 1, 1], "specular": [1, 1, 1] if specular else [0, 0, 0],
           "shininess": 5.0}
    return Probe(_load(_doc([light], mat)), V, n, scale=1.0)


def _graze_view_probe(model: str, count=900):
    rng = _rng(13)
    V = _box(rng, count)
    E = _unit(-V)
    sines = np.repeat([1e-8, -1e-8, 0.0], count // 3)
    n = _graze(E, sines, rng)
    light = {"position": [0.0, 0.0, 1.0, 0.0], "diffuse": [0.8, 0.8, 0.8], "specular": [1, 1, 1]}
    # the light comes from the eye side: n·L = n·(0,0,1) has either sign; keep n·L clear of 0
    keep = np.abs(n @ np.array([0.0, 0.0, 1.0])) > 1e-3
    mat = {"ambient": [0, 0, 0], "diffuse": [1, 1, 1], "specular": [1, 1, 1], "shininess": 30.0}
    return Probe(_load(_doc([light], mat, local_viewer=True, specular=model)), V[keep], n[keep], scale=1.0)


# -- light on the surface ----------------------------------------------------------------

_ATT_FORMS = {"constant": [1.0, 0.0, 0.0], "linear": [0.0, 1.0, 0.0], "quadratic": [0.0, 0.0, 1.0],
              "mixed": [0.5, 0.5, 0.5]}
_P_ON = np.array([0.5, 0.25, -2.0])      # exact in float32


def _on_surface_probe(form: str, offset: float):
    rng = _rng(21)
    count = 96
    n = _unit(rng.normal(size=(count, 3)))
    u = _unit(n + 0.3 * _unit(rng.normal(size=(count, 3))))    # the light's side of the point
    u = np.where((np.einsum("ij,ij->i", u, n) > 0)[:, None], u, n)
    light = {"position": [*_P_ON, 1.0], "ambient": [0.3, 0.3, 0.3], "diffuse": [0.8, 0.8, 0.8],
             "specular": [1, 1, 1], "attenuation": _ATT_FORMS[form]}
    mat = {"ambient": [0.2, 0.2, 0.2], "diffuse": [0.8, 0.7, 0.6], "specular": [0.5, 0.5, 0.5], "shininess": 10.0}
    V = np.broadcast_to(_P_ON, (count, 3)).copy()
    delta = None if offset == 0 else -offset * u
    return Probe(_load(_doc([light], mat, local_viewer=True)), V, n, delta=delta, scale=1.0,
                 expect_kernel_as_given=offset != 0)


_ON_REASON = ("the light is at the point (d = 0): L is undefined; shadecmp takes L = 0 (no diffuse, no specular) "
              "and keeps the ambient term att·a_m·a_i; with k0 = 0, att = 1/(k1·d + k2·d²) is infinite and is "
              "capped at the precision's largest value (3.4e38 in float32), every product saturating there")
_NEAR_REASON = ("the light is 1e-20 from a point at |V| ≈ 2: below the resolution of eye-space coordinates "
                "(ulp 4.4e-16 in float64, 2.4e-7 in float32), so the kernel's input has the light exactly at the "
                "point and the documented d = 0 result applies (checked); the true value, with L along the offset "
                "and att = 1/(k0 + k1·1e-20 + k2·1e-40), differs by O(1) or more")


# -- spotlights ---------------------------------------------------------------------------

def _spot_probe(cutoff: float, exponent: float, where: str, count=900, direction=(0.0, 0.0, -1.0), transform=()):
    rng = _rng(31 + int(cutoff))
    Pl = np.array([0.0, 0.0, 0.0])
    axis = _unit(direction) if any(direction) else np.array([0.0, 0.0, -1.0])
    c = math.radians(cutoff)
    if where == "edge":
        angles = c + rng.uniform(-math.radians(0.5), math.radians(0.5), count)
    elif where == "band":
        angles = c + rng.uniform(-1e-7, 1e-7, count)
    elif where == "axis":
        angles = np.concatenate([np.zeros(count // 3), np.abs(rng.normal(0, 1e-3, count - count // 3))])
    else:
        angles = rng.uniform(0, math.pi / 2, count)
    angles = np.clip(angles, 0, math.pi)
    dirs = _around(axis, angles, rng)
    dist = rng.uniform(1.0, 3.0, (count, 1))
    if where == "perpendicular":          # exactly 90° off the axis: L·ŝ = 0 exactly
        t, b = _frame(axis[None, :])
        phi = rng.uniform(0, 2 * np.pi, (count, 1))
        dirs = np.cos(phi) * t + np.sin(phi) * b
        dirs[:, 2] = 0.0
        dirs[count // 2:] = _around(axis, rng.uniform(0, math.pi, count - count // 2), rng)
    if where == "axis":
        dirs[: count // 3] = axis
        dist[: count // 3] = np.array([[1.0], [2.0], [0.5]]).repeat(count // 9 + 1, 0)[: count // 3]
    V = Pl + dist * dirs
    n = _unit(-dirs + 0.2 * _unit(rng.normal(size=(count, 3))))
    light = {"position": [*Pl, 1.0], "diffuse": [0.8, 0.8, 0.8], "specular": [1, 1, 1], "ambient": [0.1, 0.1, 0.1],
             "spot_cutoff": cutoff, "spot_exponent": exponent, "spot_direction": list(direction),
             "frame": "eye", "transform": list(transform)}
    return Probe(_load(_doc([light], None)), V, n, scale=1.0)


# -- degenerate geometry, normals ------------------------------------------------------------

def _degenerate_mesh_doc(cancel: bool = False):
    if cancel:     # a sheet drawn twice with opposite windings: every vertex's face normals cancel
        positions = [[-1, -1, 0], [1, -1, 0], [1, 1, 0], [-1, 1, 0]]
        faces = [[0, 1, 2], [0, 2, 3], [0, 2, 1], [0, 3, 2]]
    else:
        positions = [[-1, -1, 0], [1, -1, 0], [1, 1, 0], [-1, 1, 0],       # a good quad
                     [2, 0, 0], [2, 0, 0], [2.5, 1, 0],                       # zero area (coincident positions)
                     [3, 0, 0], [3.5, 0.5, 0], [4, 1, 0],                     # collinear
                     [5, 0, 0], [5, 1, 0]]                                    # repeated index
        faces = [[0, 1, 2], [0, 2, 3], [4, 5, 6], [7, 8, 9], [10, 10, 11], [2, 1, 4]]
    return {"shape": "mesh", "positions": positions, "faces": faces,
            "transform": [{"translate": [-1.5 if not cancel else 0.0, 0.0, -6.0]}, {"rotate": [30.0, 1.0, 0.0, 0.0]}],
            "material": {"ambient": [0.2, 0.2, 0.2], "diffuse": [0.8, 0.7, 0.6], "specular": [0.5, 0.5, 0.5],
                         "shininess": 20.0}}


def _mesh_vertex_probe(cancel: bool, normalize: bool):
    light = {"position": [1.0, 2.0, 2.0, 1.0], "diffuse": [0.8, 0.8, 0.8], "specular": [1, 1, 1],
             "ambient": [0.1, 0.1, 0.1]}
    scene = _load(_doc([light], None, objects=[_degenerate_mesh_doc(cancel)], normalize=normalize,
                       global_ambient=(0.2, 0.2, 0.2)))
    mesh = scene.objects[0].mesh
    return Probe(scene, mesh.positions.copy(), mesh.normals.copy(), index=np.zeros(len(mesh.positions), int),
                 object_space=True, scale=1.0)


def _mesh_render_probe(cancel: bool):
    light = {"position": [1.0, 2.0, 2.0, 1.0], "diffuse": [0.8, 0.8, 0.8], "specular": [1, 1, 1],
             "ambient": [0.1, 0.1, 0.1]}
    scene = _load(_doc([light], None, objects=[_degenerate_mesh_doc(cancel)], global_ambient=(0.2, 0.2, 0.2),
                       camera={"width": 48, "height": 32, "fovy": 60.0}))
    return Probe(scene, render={"modes": ("flat", "gouraud", "phong")}, scale=1.0)


def _normals_probe(lengths, normalize: bool, count_each=150):
    rng = _rng(41)
    L = _unit([1.0, 2.0, 2.0])
    dirs = _around(L, rng.uniform(0, 1.4, count_each * len(lengths)), rng)
    scale = np.repeat(np.asarray(lengths, np.float64), count_each)[:, None]
    n = dirs * scale
    V = _box(rng, len(n))
    light = {"position": [1.0, 2.0, 2.0, 0.0], "diffuse": [0.8, 0.8, 0.8], "specular": [1, 1, 1],
             "ambient": [0.1, 0.1, 0.1]}
    mat = {"ambient": [0.2, 0.2, 0.2], "diffuse": [0.8, 0.7, 0.6], "specular": [0.5, 0.5, 0.5], "shininess": 10.0}
    return Probe(_load(_doc([light], mat, normalize=normalize, global_ambient=(0.2, 0.2, 0.2))), V, n, scale=1.0)


# -- scales ---------------------------------------------------------------------------------

def _sphere_points(count, rng, radius=1.0):
    n = _unit(rng.normal(size=(count, 3)))
    return n * radius, n


def _huge_offset_probe(near_camera: bool):
    rng = _rng(51)
    C = np.array([1e6, -2e6, 3e6])
    if near_camera:
        camera = {"eye": [*(C + [0.0, 0.0, 4.0])], "center": [*C], "up": [0.0, 1.0, 0.0], "near": 0.1, "far": 100.0,
                  "width": 8, "height": 8}
    else:
        camera = {"eye": [0.0, 0.0, 0.0], "center": [*C], "up": [0.0, 1.0, 0.0], "fovy": 1e-3, "near": 1e5,
                  "far": 1e7, "width": 8, "height": 8}
    lights = [{"position": [*(C + [2.0, 3.0, 2.0]), 1.0], "diffuse": [0.8, 0.7, 0.6], "specular": [1, 1, 1],
               "attenuation": [1.0, 0.1, 0.05]},
              {"position": [*(C + [0.0, 0.0, 4.0]), 1.0], "diffuse": [0.3, 0.3, 0.5], "specular": [0.5, 0.5, 0.5],
               "spot_cutoff": 30.0, "spot_exponent": 4.0, "spot_direction": [0.1, 0.0, -1.0]}]
    obj = {"shape": "sphere", "transform": [{"translate": [*C]}],
           "material": {"diffuse": [0.8, 0.7, 0.6], "specular": [0.5, 0.5, 0.5], "shininess": 20.0}}
    scene = _load(_doc(lights, None, objects=[obj], camera=camera, local_viewer=True,
                       global_ambient=(0.1, 0.1, 0.1)))
    P, n = _sphere_points(900, rng)
    probe = Probe(scene, P, n, index=np.zeros(len(P), int), object_space=True, scale=1.0)
    if not near_camera:
        dist = float(np.linalg.norm(C))
        spacing = float(np.spacing(np.float32(dist)))
        probe.loss_bound = 10.0 * spacing / 2.0
        probe.reason = (f"the object is {dist:.2g} from the eye, where float32 spaces eye-space coordinates "
                        f"{spacing:g} apart: the surface points move by up to {spacing / 2:g} and the lights 2–4 "
                        f"units away are seen from the wrong place (directions off by up to ≈ {spacing / 4:.2g} rad); "
                        "float64 resolves 5e-10 there. Keep the camera near what it looks at (eye space keeps "
                        "precision where the eye is), or use precision float64")
    return probe


def _tiny_probe():
    rng = _rng(52)
    camera = {"near": 1e-7, "far": 1.0, "width": 8, "height": 8}
    lights = [{"position": [1e-6, 2e-6, -1e-6, 1.0], "diffuse": [0.8, 0.7, 0.6], "specular": [1, 1, 1],
               "attenuation": [0.0, 0.0, 1.0]},
              {"position": [0.0, 0.0, 0.0, 1.0], "diffuse": [0.3, 0.3, 0.5], "specular": [0.5, 0.5, 0.5],
               "attenuation": [1e-12, 1e-6, 0.0], "spot_cutoff": 20.0, "spot_direction": [0.0, 0.0, -1.0]}]
    obj = {"shape": "sphere", "radius": 1e-6, "transform": [{"translate": [0.0, 0.0, -3e-6]}],
           "material": {"diffuse": [0.8, 0.7, 0.6], "specular": [0.5, 0.5, 0.5], "shininess": 20.0}}
    scene = _load(_doc(lights, None, objects=[obj], camera=camera, local_viewer=True))
    P, n = _sphere_points(900, rng, 1e-6)
    return Probe(scene, P, n, index=np.zeros(len(P), int), object_space=True)


def _scaled_probe(factor: float, normalize: bool):
    rng = _rng(53)
    camera = {"near": 1e-7, "far": 100.0, "width": 8, "height": 8}
    lights = [{"position": [1.0, 2.0, 2.0, 0.0], "diffuse": [0.8, 0.7, 0.6], "specular": [1, 1, 1]}]
    obj = {"shape": "sphere", "transform": [{"translate": [0.0, 0.0, -3.0 * factor]}, {"scale": [factor] * 3}],
           "material": {"diffuse": [0.8, 0.7, 0.6], "specular": [0.5, 0.5, 0.5], "shininess": 25.0}}
    scene = _load(_doc(lights, None, objects=[obj], camera=camera, normalize=normalize))
    P, n = _sphere_points(900, rng)
    return Probe(scene, P, n, index=np.zeros(len(P), int), object_space=True)


def _render_scene_probe(kind: str):
    light = [{"position": [1.0, 2.0, 2.0, 1.0], "diffuse": [0.8, 0.8, 0.8], "specular": [1, 1, 1],
              "ambient": [0.1, 0.1, 0.1], "attenuation": [1.0, 0.05, 0.0]}]
    mat = {"diffuse": [0.8, 0.7, 0.6], "specular": [0.5, 0.5, 0.5], "shininess": 30.0}
    if kind == "near_plane":
        objects = [{"shape": "sphere", "radius": 1.0, "slices": 32, "stacks": 32,
                    "transform": [{"translate": [0.2, 0.0, -1.05]}], "material": mat}]
        doc = _doc(light, None, objects=objects, camera={"width": 48, "height": 48, "near": 0.1}, clamp=True,
                   global_ambient=(0.2, 0.2, 0.2))
    elif kind == "camera_inside":
        objects = [{"shape": "sphere", "radius": 3.0, "slices": 24, "stacks": 24, "material": mat,
                    "back": {"diffuse": [0.2, 0.7, 0.3], "specular": [0.3, 0.3, 0.3], "shininess": 10.0}}]
        light[0]["position"] = [0.5, 0.5, -0.5, 1.0]
        doc = _doc(light, None, objects=objects, camera={"width": 48, "height": 48}, clamp=True, two_side=True,
                   local_viewer=True, global_ambient=(0.2, 0.2, 0.2))
    elif kind == "camera_inside_one_sided":
        objects = [{"shape": "sphere", "radius": 3.0, "slices": 24, "stacks": 24, "material": mat}]
        light[0]["position"] = [0.5, 0.5, -0.5, 1.0]
        doc = _doc(light, None, objects=objects, camera={"width": 48, "height": 48}, clamp=True,
                   global_ambient=(0.2, 0.2, 0.2))
    elif kind == "smallest":
        objects = [{"shape": "sphere", "radius": 0.8, "slices": 3, "stacks": 2,
                    "transform": [{"translate": [-1.0, 0.0, -5.0]}], "material": mat},
                   {"shape": "torus", "inner": 0.2, "outer": 0.6, "sides": 3, "rings": 3,
                    "transform": [{"translate": [1.0, 0.0, -5.0]}, {"rotate": [40.0, 1.0, 0.0, 0.0]}],
                    "material": mat}]
        doc = _doc(light, None, objects=objects, camera={"width": 64, "height": 32}, clamp=True,
                   global_ambient=(0.2, 0.2, 0.2))
    elif kind == "largest":
        lights = [{"position": [1.0, 1.0, 1.0, 0.0], "diffuse": [0.3, 0.3, 0.3], "specular": [0.4, 0.4, 0.4]},
                  {"position": [0.0, 2.0, 0.0, 1.0], "diffuse": [0.3, 0.2, 0.1], "specular": [0.5, 0.5, 0.5],
                   "attenuation": [1.0, 0.2, 0.1]},
                  {"position": [1.5, 0.0, 1.0, 1.0], "diffuse": [0.2, 0.3, 0.1], "spot_cutoff": 25.0,
                   "spot_exponent": 16.0, "spot_direction": [-1.5, 0.0, -4.0], "specular": [0.3, 0.3, 0.3]},
                  {"position": [-1.5, 0.5, 1.0, 1.0], "diffuse": [0.1, 0.2, 0.3], "spot_cutoff": 90.0,
                   "spot_direction": [1.5, -0.5, -4.0], "specular": [0.2, 0.2, 0.2], "attenuation": [0.5, 0.1, 0.0]},
                  {"position": [0.0, -1.0, 0.5, 0.0], "diffuse": [0.1, 0.1, 0.1], "ambient": [0.05, 0.05, 0.05]},
                  {"position": [0.0, 0.0, -8.0, 1.0], "diffuse": [0.2, 0.2, 0.2], "specular": [1, 1, 1]},
                  {"position": [2.0, 2.0, -2.0, 1.0], "diffuse": [0.2, 0.1, 0.2], "spot_cutoff": 60.0,
                   "spot_direction": [-2.0, -2.0, -2.0], "spot_exponent": 128.0},
                  {"position": [-1.0, -1.0, 2.0, 0.5], "diffuse": [0.1, 0.2, 0.1], "specular": [0.3, 0.3, 0.3],
                   "attenuation": [1.0, 0.0, 0.2]}]
        objects = [{"shape": "torus", "inner": 0.4, "outer": 1.0, "sides": 1024, "rings": 1024,
                    "transform": [{"translate": [0.0, 0.0, -4.0]}, {"rotate": [60.0, 1.0, 0.0, 0.0]}],
                    "material": {**mat, "shininess": 128.0}}]
        doc = _doc(lights, None, objects=objects, camera={"width": 64, "height": 64}, clamp=True,
                   local_viewer=True, global_ambient=(0.1, 0.1, 0.1), extended=False)
    else:
        raise ValueError(kind)
    return Probe(_load(doc), render={"modes": ("flat", "gouraud", "phong")}, scale=1.0)


def _many_lights_probe(count_lights=64):
    rng = _rng(61)
    lights = []
    for k in range(count_lights):
        pos = rng.uniform(-3, 3, 3)
        light = {"position": [*pos, float(k % 3 != 0)], "diffuse": list(rng.uniform(0, 0.05, 3)),
                 "specular": list(rng.uniform(0, 0.05, 3)), "ambient": [0.002, 0.002, 0.002]}
        if k % 4 == 1:
            light.update(spot_cutoff=float(rng.uniform(10, 90)), spot_exponent=float(rng.uniform(0, 64)),
                         spot_direction=list(-pos))
        if k % 3 == 2:
            light["attenuation"] = [1.0, 0.1, 0.02]
        lights.append(light)
    doc = _doc(lights, None, max_lights=count_lights, local_viewer=True, global_ambient=(0.1, 0.1, 0.1))
    V = _box(rng, 600)
    n = _unit(rng.normal(size=(600, 3)))
    return Probe(_load(doc), V, n, scale=1.0)


# -- colours ---------------------------------------------------------------------------------

def _colour_probe(light_scale: float, material_scale: float, clamp: bool, negative: str = "", count=900):
    rng = _rng(71)
    V = _box(rng, count)
    n = _unit(rng.normal(size=(count, 3)))
    base = {"ambient": [0.1, 0.1, 0.1], "diffuse": [0.8, 0.7, 0.6], "specular": [1.0, 1.0, 1.0]}
    l0 = {"position": [1.0, 2.0, 2.0, 0.0], **{k: list(np.multiply(v, light_scale)) for k, v in base.items()}}
    l1 = {"position": [-2.0, 1.0, 0.0, 1.0], "attenuation": [1.0, 0.1, 0.0],
          **{k: list(np.multiply(v, light_scale)) for k, v in base.items()}}
    if negative == "light":
        l1.update(diffuse=[-0.5, -1.0, 0.3], specular=[-1.0, -1.0, -1.0], ambient=[-0.1, 0.0, 0.0])
    elif negative == "overflow":
        l1.update({k: list(np.multiply(v, -light_scale)) for k, v in base.items()})
    mat = {k: list(np.multiply(v, material_scale)) for k, v in
           {"ambient": [0.2, 0.2, 0.2], "diffuse": [0.8, 0.7, 0.6], "specular": [0.5, 0.5, 0.5]}.items()}
    mat["emission"] = [0.0, 0.0, 0.0]
    mat["shininess"] = 20.0
    doc = _doc([l0, l1], mat, clamp=clamp, global_ambient=(0.2 * light_scale,) * 3, local_viewer=True)
    return Probe(_load(doc), V, n)


# -- refused input ------------------------------------------------------------------------------

def _refused(doc):
    """A scene document that loading must refuse (kind = "refused")."""
    return doc


def _battery() -> list[Case]:
    cases: list[Case] = []
    cases += _shininess_cases()
    cases += [
        Case("shininess_128_float64_underflow", "shininess",
             "(n·h)^128 with n·h ≈ 2^-8: results at float64's smallest normals (Dr.Jit's exp2 gives −∞ there)",
             _power_underflow_probe),
        Case("half_vector_zero", "shininess", "L = −E (light exactly behind the point as seen from the eye), "
             "n·L > 0: h undefined", _half_vector_zero_probe,
             reason="L + E = 0: the half vector is undefined; h = 0, so (n·h)^s = 0 (1 for s = 0)"),
        Case("point_at_eye_local_viewer", "shininess", "points at the eye (V = 0) with a local viewer: E undefined",
             _point_at_eye_probe, reason="V = 0 with a local viewer: E = 0 (so h = L, R·E = 0)"),
    ]
    cases += [_sampling_case(s) for s in (128.0, 1e3, 1e4, 1e5)]
    cases += [
        Case("grazing_light_directional_diffuse", "grazing", "diffuse at n·L = +1e-8, −1e-8, 0 (directional light)",
             lambda: _graze_probe(False, False)),
        Case("grazing_light_directional_specular", "grazing",
             "diffuse + specular gate f_i at n·L = ±1e-8, 0 (directional light)",
             lambda: _graze_probe(False, True)),
        Case("grazing_light_positional", "grazing", "diffuse + specular at n·L = ±1e-8, 0 (positional, attenuated)",
             lambda: _graze_probe(True, True)),
        Case("grazing_view_blinn", "grazing", "Blinn specular at n·E = ±1e-8, 0 (local viewer)",
             lambda: _graze_view_probe("blinn")),
        Case("grazing_view_phong", "grazing", "Phong (R·E) specular at n·E = ±1e-8, 0 (local viewer)",
             lambda: _graze_view_probe("phong")),
    ]
    for form in _ATT_FORMS:
        cases.append(Case(f"light_on_surface_{form}", "light on surface",
                          f"light exactly at the point (d = 0), attenuation {form} {_ATT_FORMS[form]}",
                          lambda form=form: _on_surface_probe(form, 0.0), reason=_ON_REASON))
        cases.append(Case(f"light_1e-20_from_surface_{form}", "light on surface",
                          f"light 1e-20 from the point along its lit side, attenuation {form}",
                          lambda form=form: _on_surface_probe(form, 1e-20), reason=_NEAR_REASON,
                          arithmetic="mpmath"))
    cases += [
        Case("spot_cutoff_0", "spot", "cutoff 0: points exactly on the axis and within 1e-3 rad of it",
             lambda: _spot_probe(0.0, 0.0, "axis")),
        Case("spot_cutoff_90", "spot", "cutoff 90, exponent 0: points exactly 90° off the axis (−L·ŝ = 0) and elsewhere",
             lambda: _spot_probe(90.0, 0.0, "perpendicular")),
        Case("spot_cutoff_180", "spot", "cutoff 180 (no spotlight): the whole sphere of directions",
             lambda: _spot_probe(180.0, 0.0, "all")),
        Case("spot_exponent_128_edge", "spot", "cutoff 30, exponent 128, within ±0.5° of the cone's edge",
             lambda: _spot_probe(30.0, 128.0, "edge")),
        Case("spot_exponent_128_narrow_edge", "spot", "cutoff 5, exponent 128, within ±0.5° of the edge",
             lambda: _spot_probe(5.0, 128.0, "edge")),
        Case("spot_exponent_1e4_edge", "spot", "cutoff 5, exponent 1e4 (extended), within ±0.5° of the edge",
             lambda: _spot_probe(5.0, 1e4, "edge")),
        Case("spot_edge_band", "spot", "cutoff 30, exponent 0: points within 1e-7 rad of the edge",
             lambda: _spot_probe(30.0, 0.0, "band")),
        Case("spot_direction_zero_length_eye", "spot",
             "spot direction of zero length in eye space (a light transform scaling by 0), cutoff 90",
             lambda: _spot_probe(90.0, 0.0, "all", transform=[{"scale": [0.0, 0.0, 0.0]}]),
             reason="ŝ = 0: −L·ŝ = 0, every point is 90° off the axis (inside a 90° cone, 0^0 = 1)"),
        Case("spot_direction_zero_refused", "spot", "a literal zero spot_direction on a spotlight is refused",
             lambda: _refused(_doc([{"spot_cutoff": 30.0, "spot_direction": [0.0, 0.0, 0.0]}])),
             kind="refused", refused_field="lights[0].spot_direction"),
        Case("directional_zero_refused", "spot", "a directional light (w = 0) with xyz = 0 is refused",
             lambda: _refused(_doc([{"position": [0.0, 0.0, 0.0, 0.0]}])),
             kind="refused", refused_field="lights[0].position"),
        Case("degenerate_triangles_vertices", "degenerate",
             "vertex lighting of a mesh with zero-area, collinear and repeated-index triangles (raw normals, "
             "0 at vertices of degenerate faces only)", lambda: _mesh_vertex_probe(False, False)),
        Case("degenerate_triangles_vertices_normalize", "degenerate", "the same with GL_NORMALIZE (n = 0 stays 0)",
             lambda: _mesh_vertex_probe(False, True), reason="a zero normal under GL_NORMALIZE stays 0"),
        Case("degenerate_triangles_render", "degenerate", "flat, Gouraud and Phong images of that mesh",
             lambda: _mesh_render_probe(False), kind="render"),
        Case("normals_cancel_vertices", "degenerate", "vertex lighting where averaged face normals cancel (n = 0)",
             lambda: _mesh_vertex_probe(True, False)),
        Case("normals_cancel_render", "degenerate", "images of a sheet whose vertex normals cancel",
             lambda: _mesh_render_probe(True), kind="render",
             reason="interpolated normals of 0 (the vertices') stay 0 under renormalisation"),
        Case("zero_normals", "degenerate", "n = 0 without GL_NORMALIZE", lambda: _normals_probe([0.0], False)),
        Case("zero_normals_normalize", "degenerate", "n = 0 with GL_NORMALIZE", lambda: _normals_probe([0.0], True),
             reason="normalize(0) is undefined: n stays 0, lit by emission and ambient"),
        Case("non_unit_normals", "degenerate", "|n| = 1e-3, 0.5, 2, 10 without GL_NORMALIZE (GL uses them as given)",
             lambda: _normals_probe([1e-3, 0.5, 2.0, 10.0], False)),
        Case("non_unit_normals_extreme", "degenerate", "|n| = 1e-30, 1e30 without GL_NORMALIZE",
             lambda: _normals_probe([1e-30, 1e30], False), reason=RANGE_REASON.replace(
                 "the value", "(1e30·n̂·h)^10 = 1e300"), loss_bound=1.0),
        Case("non_unit_normals_normalize", "degenerate", "|n| = 1e-30, 1e-3, 2, 1e30 with GL_NORMALIZE",
             lambda: _normals_probe([1e-30, 1e-3, 2.0, 1e30], True)),
        Case("subnormal_normals_normalize", "degenerate", "|n| = 1e-40 (a float32 subnormal) with GL_NORMALIZE",
             lambda: _normals_probe([1e-40], True),
             reason="Dr.Jit's LLVM backend flushes float32 subnormals (below 1.2e-38) to zero in its parallel "
                    "launches (arrays above about 100 elements), so such a normal is the zero normal there (lit "
                    "by emission and ambient only); float64 keeps it", loss_bound=1.0 / FLOOR_FRACTION),
        Case("huge_offset_camera_near", "scale", "sphere at 3.7e6 from the origin, camera 4 from it (object space → "
             "eye space → kernel; reference transforms in longdouble)", lambda: _huge_offset_probe(True)),
        Case("huge_offset_camera_far", "scale", "the same sphere seen from the origin, 3.7e6 away",
             lambda: _huge_offset_probe(False)),
        Case("tiny_object", "scale", "sphere of radius 1e-6 at 3e-6 from the eye, lights 1e-6 away, 1/d² attenuation",
             _tiny_probe),
        Case("tiny_by_scale", "scale", "unit sphere under glScalef(1e-6) without GL_NORMALIZE (|n| = 1e6)",
             lambda: _scaled_probe(1e-6, False),
             reason="without GL_NORMALIZE the scaled normals are used as given: |n| = 1e6 and (n·h)^25 ≈ 1e150 "
                    "exceeds float32's range (the kernel saturates there; float64 holds it)", loss_bound=1.0),
        Case("tiny_by_scale_normalize", "scale", "unit sphere under glScalef(1e-6) with GL_NORMALIZE",
             lambda: _scaled_probe(1e-6, True)),
        Case("huge_by_scale_normalize", "scale", "unit sphere under glScalef(1e15) with GL_NORMALIZE (|n| = 1e-15)",
             lambda: _scaled_probe(1e15, True)),
        Case("near_plane_clipping", "scale", "sphere cut by the near plane: images", lambda: _render_scene_probe("near_plane"),
             kind="render"),
        Case("camera_inside_two_sided", "scale", "camera inside a sphere, two-sided lighting: images",
             lambda: _render_scene_probe("camera_inside"), kind="render"),
        Case("camera_inside_one_sided", "scale", "camera inside a sphere, one-sided lighting: images",
             lambda: _render_scene_probe("camera_inside_one_sided"), kind="render"),
        Case("colour_light_1e30", "colour", "light colours 1e30, clamp off", lambda: _colour_probe(1e30, 1.0, False)),
        Case("colour_light_1e30_clamped", "colour", "light colours 1e30, clamp on", lambda: _colour_probe(1e30, 1.0, True)),
        Case("colour_material_1e30", "colour", "material colours 1e30, clamp off", lambda: _colour_probe(1.0, 1e30, False)),
        Case("colour_overflow", "colour", "light 1e30 × material 1e30 (1e60), clamp off",
             lambda: _colour_probe(1e30, 1e30, False), reason=RANGE_REASON, loss_bound=1.0),
        Case("colour_overflow_clamped", "colour", "light 1e30 × material 1e30, clamp on",
             lambda: _colour_probe(1e30, 1e30, True)),
        Case("colour_overflow_opposite_signs", "colour", "±1e30 lights × 1e30 material, clamp off (∞ − ∞ without "
             "saturation)", lambda: _colour_probe(1e30, 1e30, False, "overflow"), reason=RANGE_REASON.replace(
                 "holds the true value", "holds the true value; saturated terms of opposite signs cancel to 0 "
                 "instead of NaN"), loss_bound=1.0),
        Case("colour_overflow_opposite_signs_clamped", "colour", "±1e30 lights × 1e30 material, clamp on",
             lambda: _colour_probe(1e30, 1e30, True, "overflow"),
             reason="saturated terms of opposite signs cancel to 0 before the clamp; the true value's sign decides "
                    "0 or 1", loss_bound=1.0),
        Case("colour_1e-30", "colour", "light colours 1e-30, clamp off", lambda: _colour_probe(1e-30, 1.0, False)),
        Case("colour_1e-30_product", "colour", "light 1e-30 × material 1e-30 (1e-60), clamp off",
             lambda: _colour_probe(1e-30, 1e-30, False),
             reason="1e-60 is below float32's smallest subnormal (1.4e-45): the products flush to 0 "
                    "(absolute error < 1e-45; float64 holds them)", loss_bound=1.0),
        Case("colour_negative_lights", "colour", "negative light colours (GL allows them), clamp off",
             lambda: _colour_probe(1.0, 1.0, False, "light")),
        Case("colour_negative_lights_clamped", "colour", "negative light colours, clamp on",
             lambda: _colour_probe(1.0, 1.0, True, "light")),
        Case("largest_scene", "size", "torus 1024×1024 (2.1 M triangles), GL_MAX_LIGHTS = 8 lights of every kind: images",
             lambda: _render_scene_probe("largest"), kind="render", heavy=True),
        Case("most_lights", "size", "64 lights (options.extended), points", _many_lights_probe),
        Case("smallest_scene", "size", "sphere with 3 slices, 2 stacks and a 3×3 torus: images",
             lambda: _render_scene_probe("smallest"), kind="render"),
        Case("tessellation_refused", "size", "a sphere beyond 2^28 vertices is refused",
             lambda: _refused(_doc([{}], None, objects=[{"shape": "sphere", "slices": 100000, "stacks": 100000}])),
             kind="refused", refused_field="objects[0].slices"),
    ]
    return cases


CASES: tuple[Case, ...] = tuple(_battery())
"""The battery: every stiff and extreme case, in groups (shininess, grazing, light on
surface, spot, degenerate, scale, colour, size)."""


# ---- Scene-derived cases ------------------------------------------------------------------

def scene_cases(scene, points_per_object: int = 2000, max_image: int = 200, seed: int = 0) -> list[Case]:
    """Cases from a scene: its own lights and materials on sampled points of its surfaces.

    - ``vertices``: a random subset of each lit object's vertices with their raw normals
      (what flat and Gouraud light);
    - ``surface``: random points inside its triangles, interpolated and renormalised
      normals (what Phong lights), front and back as the camera sees them;
    - per light: its terminator band (the samples with the smallest |n·L|), its highlight
      (the largest n·h) and, for spotlights, its cone edge (−L·ŝ nearest cos(cutoff));
    - ``images``: flat, Gouraud and Phong at the scene's camera (at most ``max_image``
      pixels a side, the view kept).
    """
    import localmodel as lm

    if not isinstance(scene, lm.Scene):
        scene = lm.load_scene(scene)
    rng = _rng(seed)
    lit = [k for k, o in enumerate(scene.objects) if o.lit]
    name = scene.name

    def surface(raw: bool):
        P, N, I, F = [], [], [], []
        view = scene.camera.view
        for k in lit:
            mesh = scene.objects[k].mesh
            if raw:
                pick = rng.choice(len(mesh.positions), min(points_per_object, len(mesh.positions)), replace=False)
                p, nn = mesh.positions[pick], mesh.normals[pick]
            else:
                faces = mesh.faces[rng.integers(0, len(mesh.faces), points_per_object)]
                u = rng.uniform(size=(points_per_object, 2))
                flip = u.sum(axis=1) > 1
                u[flip] = 1 - u[flip]
                w = np.stack([1 - u[:, 0] - u[:, 1], u[:, 0], u[:, 1]], -1)[..., None]
                p = (w * mesh.positions[faces]).sum(axis=1)
                nn = (w * mesh.normals[faces]).sum(axis=1)
            mv = scene.objects[k].modelview(view)
            Ve = p @ mv[:3, :3].T + mv[:3, 3]
            ne = nn @ np.linalg.inv(mv[:3, :3])
            P.append(p), N.append(nn), I.append(np.full(len(p), k))
            F.append(np.einsum("ij,ij->i", ne, -Ve) >= 0)      # facing the eye
        return np.concatenate(P), np.concatenate(N), np.concatenate(I), np.concatenate(F)

    def probe(raw: bool, select=None, reason=None, loss=None):
        P, N, I, F = surface(raw)
        if select is not None:
            keep = select(P, N, I)
            P, N, I, F = P[keep], N[keep], I[keep], F[keep]
        return Probe(scene, P, N, index=I, front=F, object_space=True, renormalize=not raw, reason=reason,
                     loss_bound=loss, scale=1.0 if scene.options.clamp else None)

    def eye(P, N, I):
        view = scene.camera.view
        V = np.empty_like(P)
        n = np.empty_like(N)
        for k in np.unique(I):
            sel = I == k
            mv = scene.objects[k].modelview(view)
            V[sel] = P[sel] @ mv[:3, :3].T + mv[:3, 3]
            n[sel] = _unit(N[sel] @ np.linalg.inv(mv[:3, :3]))
        return V, n

    def light_dir(li, V):
        p = li.eye_position(scene.camera.view)
        return _unit(p[:3] / p[3] - V) if p[3] != 0 else np.broadcast_to(_unit(p[:3]), V.shape)

    cases = [
        Case(f"{name}:vertices", "scene", "its lights and materials at its vertices (raw normals: flat/Gouraud)",
             lambda: probe(True)),
        Case(f"{name}:surface", "scene", "its lights and materials inside its triangles (renormalised: Phong)",
             lambda: probe(False)),
    ]
    for i, li in enumerate(scene.lights):
        def band(P, N, I, li=li):
            V, n = eye(P, N, I)
            nl = np.abs(np.einsum("ij,ij->i", n, light_dir(li, V)))
            return np.argsort(nl)[: max(50, len(nl) // 20)]

        def peak(P, N, I, li=li):
            V, n = eye(P, N, I)
            L = light_dir(li, V)
            E = _unit(-V) if scene.light_model.local_viewer else np.array([0.0, 0.0, 1.0])
            nh = np.einsum("ij,ij->i", n, _unit(L + E))
            return np.argsort(-nh)[: max(50, len(nh) // 20)]

        cases.append(Case(f"{name}:light{i}_terminator", "scene",
                          f"light {i}'s terminator band (smallest |n·L|, Phong path)",
                          lambda band=band: probe(False, band)))
        cases.append(Case(f"{name}:light{i}_highlight", "scene", f"light {i}'s highlight (largest n·h, Phong path)",
                          lambda peak=peak: probe(False, peak)))
        if li.is_spot:
            def edge(P, N, I, li=li):
                V, n = eye(P, N, I)
                s = li.eye_spot_direction(scene.camera.view)
                cos_a = -_unit(light_dir(li, V)) @ _unit(s)
                return np.argsort(np.abs(cos_a - math.cos(math.radians(li.spot_cutoff))))[: max(50, len(cos_a) // 20)]
            cases.append(Case(f"{name}:light{i}_cone_edge", "scene", f"light {i}'s cone edge (Phong path)",
                              lambda edge=edge: probe(False, edge)))

    def images():
        cam = scene.camera
        f = min(1.0, max_image / max(cam.width, cam.height))
        d = scene.document
        d.setdefault("camera", {})
        d["camera"]["width"] = max(1, int(round(cam.width * f)))
        d["camera"]["height"] = max(1, int(round(cam.height * f)))
        small = scene.edited(d)
        return Probe(small, render={"modes": ("flat", "gouraud", "phong")},
                     scale=1.0 if scene.options.clamp else None)

    cases.append(Case(f"{name}:images", "scene", "flat, Gouraud and Phong images", images, kind="render"))
    return cases

