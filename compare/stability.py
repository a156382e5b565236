"""Numerical stability of the local model: stiff and extreme cases, measured.

Every case of the battery (:data:`CASES`) evaluates the lighting kernel
(:func:`localmodel.shade_points`, or a whole :func:`localmodel.shade`) in float32 and in
float64 on sampled points, and compares both with an independent high-precision
evaluation of the same equation (:mod:`compare.independent`: numpy ``longdouble``, or
mpmath at 40 digits for the stiffest cases). A row says how many NaN and ∞ came out, the
largest and the 99th-percentile relative error, the largest error in float32 ULPs, the
worst points, and a verdict with its reason:

- ``"ok"``: finite, float32 within :data:`FLOAT32_BOUND` and float64 within
  :data:`FLOAT64_BOUND` (relative) of the high-precision value;
- ``"precision loss"``: finite, beyond those bounds for a reason the case states (a
  discontinuity of the equation below float32's resolution, a value beyond the
  precision's range, an input the coordinates cannot resolve, a highlight narrower than
  a pixel) and within the bound that reason predicts;
- ``"undefined (documented)"``: the case holds points where the equation is undefined;
  the kernel returns the documented result there (``localmodel.lighting.light``, Notes)
  and is within bounds elsewhere;
- ``"fail"``: NaN, an unexplained ∞, a documented result not met, or an error beyond
  the bound.

Relative error: |x − r| / max(|r|, 1e-6·scale), per colour channel, with ``scale`` the
case's colour scale (by default the largest |r| of the case), so that values near zero
are measured against the case's magnitude. ULPs: |x − r| over the float32 spacing at
max(|r|, 1e-6·scale).

Run it: ``python -m compare.stability [SCENE] [--json PATH]`` or ``shadecmp stability``;
from Python, :func:`stability` returns plain rows and :func:`stability_table` the
report's table.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from dataclasses import dataclass
from typing import Callable

import numpy as np

__all__ = ["CASES", "Case", "Probe", "FLOAT32_BOUND", "FLOAT64_BOUND", "run_case", "stability",
           "stability_table", "scene_cases", "format_table", "format_markdown", "add_parser", "run", "main"]

FLOAT32_BOUND = 3e-5
"""Relative error bound of the float32 kernel where the equation is well conditioned
(shininess up to GL's 128 amplifies the 1.2e-7 rounding of unit vectors 128-fold)."""

FLOAT64_BOUND = 1e-12
"""Relative error bound of the float64 kernel where the equation is well conditioned."""

FLOOR_FRACTION = 0.05
"""Relative errors are measured against max(|r|, FLOOR_FRACTION · the case's scale): the
float32 bound then allows FLOAT32_BOUND · FLOOR_FRACTION = 1.5e-6 of the scale, absolute,
for values near zero (a dot product of unit vectors rounds at 1.2e-7)."""

BAND = 1e-6
"""Points this close to a discontinuity of the equation (|n̂·L|, the cone edge, n·h for
shininess below 1) may come out on either side: their errors are reported apart."""

DISCONTINUITY_REASON = (
    "points within 1e-6 of a discontinuity of the equation (the terminator n·L = 0 where the gate f_i and "
    "max(n·L, 0) switch, a spot cone's edge, n·h = 0 for shininess below 1) fall on either side by rounding: "
    "there the error reaches the size of the jump (reported as band_abs_err, at most the case's scale); "
    "every other point is within the bound")

EPS32 = 2.0 ** -24          # float32 unit roundoff
F32_MAX = float(np.finfo(np.float32).max)
F64_MAX = float(np.finfo(np.float64).max)

VERDICTS = ("ok", "precision loss", "undefined (documented)", "fail")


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


_RANGE_REASON = ("the value exceeds float32's range (3.4e38): the kernel saturates there (documented) and float64 "
                 "holds the true value")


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
             lambda: _normals_probe([1e-30, 1e30], False), reason=_RANGE_REASON.replace(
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
             lambda: _colour_probe(1e30, 1e30, False), reason=_RANGE_REASON, loss_bound=1.0),
        Case("colour_overflow_clamped", "colour", "light 1e30 × material 1e30, clamp on",
             lambda: _colour_probe(1e30, 1e30, True)),
        Case("colour_overflow_opposite_signs", "colour", "±1e30 lights × 1e30 material, clamp off (∞ − ∞ without "
             "saturation)", lambda: _colour_probe(1e30, 1e30, False, "overflow"), reason=_RANGE_REASON.replace(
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


# ---- Evaluation ----------------------------------------------------------------------------

def _eye_inputs(probe: Probe):
    """The kernel's inputs: eye-space V, n (float64), transformed as localmodel does."""
    if not probe.object_space:
        return probe.V, probe.n
    scene = probe.scene
    view = scene.camera.view
    V = np.empty_like(probe.V)
    n = np.empty_like(probe.n)
    for k in np.unique(probe.index):
        sel = probe.index == k
        mv = scene.objects[k].modelview(view)
        V[sel] = probe.V[sel] @ mv[:3, :3].T + mv[:3, 3]
        n[sel] = probe.n[sel] @ np.linalg.inv(mv[:3, :3])
    return V, n


def kernel_colour(scene, V, n, index=None, front=None, precision="float32", renormalize=False) -> np.ndarray:
    """:func:`localmodel.shade_points` at numpy points: (N, 3) float64 of the kernel's result."""
    from localmodel import shade_points
    from localmodel._platform import jit, to_jit
    from localmodel.lighting import precision_types

    T = precision_types(precision)
    count = len(V)
    a3 = lambda a: T.Array3(*(to_jit(T.Float, np.ascontiguousarray(a[:, k])) for k in range(3)))  # noqa: E731
    index = np.zeros(count, np.uint32) if index is None else np.asarray(index, np.uint32)
    fr = None if front is None else to_jit(jit.Bool, np.asarray(front, bool))
    with np.errstate(over="ignore", invalid="ignore"):
        bound = float(np.max(np.linalg.norm(np.asarray(n, np.float64), axis=1))) if count else 1.0
    c = shade_points(scene, a3(V), a3(n), to_jit(jit.UInt32, index), fr, to_jit(jit.Bool, np.ones(count, bool)),
                     precision, renormalize=renormalize, max_normal_length=bound if math.isfinite(bound) else 1e300)
    return np.stack([np.asarray(c[k]) for k in range(3)], -1).astype(np.float64)


def reference_colour(scene, V, n, index, front, A, *, delta=None, normalize=False, att_cap=np.inf, limit=None,
                     object_space=False):
    """The independent evaluation at the same points: (colour (N, 3) longdouble, singular (N,))."""
    from . import independent as ind

    count = len(V)
    index = np.zeros(count, int) if index is None else np.asarray(index)
    out = np.zeros((count, 3), dtype=np.longdouble)
    singular = np.zeros(count, bool)
    lights = ind.eye_lights(scene, A)
    norm = normalize or scene.options.normalize
    two = scene.light_model.two_side
    for k in np.unique(index):
        sel = index == k
        obj = scene.objects[k]
        if object_space:
            Vk, nk = ind.object_to_eye(scene, int(k), V[sel], n[sel], A)
        else:
            Vk, nk = A.array(V[sel]), A.array(n[sel])
        dk = None if delta is None else delta[sel]
        if not obj.lit:
            c = np.clip(np.array(obj.color[:3], np.longdouble), 0, 1) if scene.options.clamp else \
                np.array(obj.color[:3], np.longdouble)
            out[sel] = c
            continue
        fr = np.ones(sel.sum(), bool) if (front is None or not two) else np.asarray(front)[sel]
        for side, mat in ((True, obj.material), (False, obj.back_material)):
            part = fr == side
            if not part.any():
                continue
            nn = nk[part] if side else -nk[part]
            c, s = ind.color(Vk[part], nn, mat, scene, A, delta=None if dk is None else dk[part], normalize=norm,
                             att_cap=att_cap, limit=limit, lights=lights)
            idx = np.flatnonzero(sel)[part]
            out[idx] = A.to_longdouble(c)
            singular[idx] = s
    return out, singular


def _ulp32(x):
    x = np.abs(np.asarray(x, np.longdouble))
    with np.errstate(divide="ignore", invalid="ignore"):
        e = np.floor(np.log2(np.where(x > 0, x, 1)))
    return np.maximum(np.exp2(e - 23), np.longdouble(2.0) ** -149)


def _errors(x, r, scale):
    """Per point (max over channels): relative error |x − r| / max(|r|, FLOOR·scale) and
    the same difference in float32 ULPs at max(|r|, FLOOR·scale)."""
    x = np.asarray(x, np.longdouble)
    r = np.asarray(r, np.longdouble)
    floor = np.longdouble(FLOOR_FRACTION) * np.longdouble(scale)
    with np.errstate(invalid="ignore", over="ignore"):
        diff = np.abs(x - r)
        both_inf = np.isinf(x) & np.isinf(r) & (np.sign(x) == np.sign(r))
        diff = np.where(both_inf, 0, diff)
        ref = np.maximum(np.abs(r), floor)
        rel = diff / ref
        ulp = diff / _ulp32(ref)
    rel = np.where(np.isnan(rel), np.inf, rel)
    ulp = np.where(np.isnan(ulp), np.inf, ulp)
    return rel.max(axis=1).astype(np.float64), ulp.max(axis=1).astype(np.float64)


def _band(scene, V, n, index, front, threshold=BAND):
    """Points within ``threshold`` of a discontinuity of the equation (float64, eye space):

    - a light's terminator, |n̂·L| < threshold (the gate f_i and max(n·L, 0));
    - a spotlight's cone edge, |−L·ŝ − cos(cutoff)| < threshold;
    - n̂·h (Blinn) or R·E (Phong) within threshold of 0 for shininess below 1, where
      (x)^s climbs from 0 to nearly 1 within rounding noise of x = 0.
    """
    from localmodel.lighting import cos_cutoff

    view = scene.camera.view
    count = len(V)
    index = np.zeros(count, int) if index is None else np.asarray(index)
    two = scene.light_model.two_side
    out = np.zeros(count, bool)
    with np.errstate(invalid="ignore", divide="ignore"):
        length = np.linalg.norm(n, axis=1, keepdims=True)
        nh = np.where(length > 0, n / np.where(length > 0, length, 1), 0.0)
        if two and front is not None:
            nh = np.where(np.asarray(front)[:, None], nh, -nh)
        E = _unit(-V) if scene.light_model.local_viewer else np.broadcast_to([0.0, 0.0, 1.0], V.shape)
        shin = np.array([scene.objects[k].material.shininess for k in range(len(scene.objects))])[index]
        for li in scene.lights:
            p = li.eye_position(view)
            L = (p[:3] / p[3] - V) if p[3] != 0 else np.broadcast_to(p[:3], V.shape)
            dl = np.linalg.norm(L, axis=1, keepdims=True)
            L = np.where(dl > 0, L / np.where(dl > 0, dl, 1), 0.0)
            nl = np.einsum("ij,ij->i", nh, L)
            if any(li.diffuse[:3]) or any(li.specular[:3]):
                out |= (np.abs(nl) < threshold) & (length[:, 0] > 0) & (dl[:, 0] > 0)
            if li.is_spot:
                s = li.eye_spot_direction(view)
                if np.linalg.norm(s) > 0:
                    cos_a = -(L @ (s / np.linalg.norm(s)))
                    out |= np.abs(cos_a - cos_cutoff(li.spot_cutoff)) < threshold
            if any(li.specular[:3]):
                if scene.options.specular == "blinn":
                    x = np.einsum("ij,ij->i", nh, _unit(L + E + 1e-300))
                else:
                    x = np.einsum("ij,ij->i", 2 * nl[:, None] * nh - L, E)
                out |= (shin < 1) & (shin > 0) & (np.abs(x) < threshold)
    return out


def _row(case: Case, what: str, **k) -> dict:
    row = {"case": case.name, "group": case.group, "kind": case.kind, "what": what,
           "reference": k.pop("reference", case.arithmetic), "points": 0, "singular_points": 0, "band_points": 0,
           "nan_count": 0, "inf_count": 0, "nan_count_float64": 0, "inf_count_float64": 0,
           "max_rel_err": 0.0, "p99_rel_err": 0.0, "max_ulp": 0.0, "max_rel_err_outside_band": 0.0,
           "max_rel_err_float32_vs_float64": 0.0, "max_rel_err_float64": 0.0, "bound": FLOAT32_BOUND,
           "verdict": "ok", "reason": "", "worst": [], "seconds": 0.0}
    row.update(k)
    return row


def _judge(row, case: Case, probe: Probe | None, singular_ok: bool, extra_fail: str = ""):
    """Set the verdict and its reason from the measured numbers and the case's expectations."""
    reason = (probe.reason if probe is not None and probe.reason else None) or case.reason
    loss = probe.loss_bound if (probe is not None and probe.loss_bound is not None) else case.loss_bound
    out32, out64 = row["max_rel_err_outside_band"], row["max_rel_err_float64_outside_band"]
    band32, band64 = row["band_abs_err"], row["band_abs_err_float64"]
    singular_any = row["singular_points"] > 0
    if row["nan_count"] or row["nan_count_float64"]:
        row["verdict"] = "fail"
        row["reason"] = f"NaN for valid input ({row['nan_count']} in float32, {row['nan_count_float64']} in float64)"
        return row
    if extra_fail:
        row["verdict"], row["reason"] = "fail", extra_fail
        return row
    if row.get("documented_points", 0) and not singular_ok:
        row["verdict"] = "fail"
        row["reason"] = "the kernel does not return the documented result at the singular points" + \
            (f" (expected: {reason})" if reason else "")
        return row
    jump = max(1.0, 2.0 * row.get("max_abs_ref", 0.0) / row["scale"])
    if band32 > jump or band64 > jump:
        row["verdict"] = "fail"
        row["reason"] = (f"error {max(band32, band64):.3g} of the case's scale at a discontinuity (at most {jump:.3g}, "
                         "twice the largest value, expected)")
        return row
    band_loss = row["band_points"] and (row["max_rel_err"] > FLOAT32_BOUND or row["max_rel_err_float64"] > FLOAT64_BOUND)
    notes = [DISCONTINUITY_REASON] if band_loss else []
    if out32 <= FLOAT32_BOUND and out64 <= FLOAT64_BOUND:
        if band_loss:
            row["verdict"] = "precision loss"
            notes = ([reason] if reason else []) + notes
        elif singular_any:
            row["verdict"] = "undefined (documented)"
            notes = [reason or "documented singular result"]
        else:
            row["verdict"] = "ok"
        row["reason"] = "; ".join(notes)
        return row
    if reason and (loss is None or (out32 <= loss and out64 <= max(loss, FLOAT64_BOUND))):
        row["verdict"] = "precision loss"
        row["reason"] = "; ".join([reason] + notes)
        if loss is not None:
            row["bound"] = loss
        return row
    bound = loss if (reason and loss is not None) else FLOAT32_BOUND
    row["verdict"] = "fail"
    row["reason"] = (f"max relative error {out32:.3g} (float32), {out64:.3g} (float64) away from discontinuities, "
                     f"above the bound {bound:.3g}" + (f"; expected: {reason}" if reason else ""))
    return row


def _arithmetic(name: str):
    """The reference's arithmetic; mpmath falls back to longdouble where it is not installed."""
    from .independent import Arithmetic

    try:
        return Arithmetic(name), name
    except ImportError:
        return Arithmetic("longdouble"), "longdouble (mpmath is not installed)"


def _measure_points(case: Case, probe: Probe, V, n, x32, x64, pixels=None, what=None):
    """Compare kernel outputs x32, x64 at the probe's points with the reference."""
    A, arithmetic = _arithmetic(case.arithmetic)
    kw = dict(normalize=probe.renormalize, object_space=probe.object_space)
    ref, singular = reference_colour(probe.scene, V, n, probe.index, probe.front, A, delta=probe.delta, **kw)
    # The documented results: the precision's attenuation cap and saturation, and (for an
    # input the coordinates cannot hold) the value at the representable input.
    doc_delta = None if probe.expect_kernel_as_given else probe.delta
    doc32, sing32 = reference_colour(probe.scene, V, n, probe.index, probe.front, A, delta=doc_delta,
                                     att_cap=F32_MAX, limit=F32_MAX, **kw)
    doc64, _ = reference_colour(probe.scene, V, n, probe.index, probe.front, A, delta=doc_delta,
                                att_cap=F64_MAX, limit=F64_MAX, **kw)
    # where the kernel must return the documented result: the equation's singular points,
    # and those of the input as the kernel's coordinates hold it
    documented = singular | sing32 if probe.expect_kernel_as_given else singular
    Ve, ne = _eye_inputs(probe)
    band = _band(probe.scene, Ve, ne, probe.index, probe.front) & ~singular
    regular = ~singular
    scale = probe.scale
    if scale is None:
        vals = np.abs(ref[regular & np.isfinite(ref).all(axis=1)])
        scale = float(vals.max()) if vals.size and vals.max() > 0 else 1.0
    rel32, ulp32 = _errors(x32, ref, scale)
    rel64, _ = _errors(x64, ref, scale)
    rel3264, _ = _errors(x32, x64, scale)
    doc_rel32, _ = _errors(x32, doc32, scale)
    doc_rel64, _ = _errors(x64, doc64, scale)
    singular_ok = bool(np.all(doc_rel32[documented] <= 1e-4) and np.all(doc_rel64[documented] <= 1e-9))
    nan32 = int(np.isnan(x32).any(axis=1).sum())
    nan64 = int(np.isnan(x64).any(axis=1).sum())
    inf32 = int(np.isinf(x32).any(axis=1).sum())
    inf64 = int(np.isinf(x64).any(axis=1).sum())
    extra = ""
    if inf32 and np.isfinite(doc32[np.isinf(x32).any(axis=1)]).all():
        extra = f"{inf32} points are ±∞ in float32 where the documented result is finite"
    sel = np.flatnonzero(regular)
    out = np.flatnonzero(regular & ~band)
    inb = np.flatnonzero(band)
    row = _row(case, what or case.what, reference=arithmetic, points=len(V), singular_points=int(singular.sum()),
               documented_points=int(documented.sum()),
               band_points=int(band.sum()), nan_count=nan32, inf_count=inf32, nan_count_float64=nan64,
               inf_count_float64=inf64, max_rel_err=_finite_max(rel32[sel]), p99_rel_err=_p99(rel32[sel]),
               max_ulp=_finite_max(ulp32[sel]), max_rel_err_outside_band=_finite_max(rel32[out]),
               max_rel_err_float64_outside_band=_finite_max(rel64[out]),
               band_abs_err=_finite_max(_abs_err(x32[inb], ref[inb], scale)) if inb.size else 0.0,
               band_abs_err_float64=_finite_max(_abs_err(x64[inb], ref[inb], scale)) if inb.size else 0.0,
               max_rel_err_float32_vs_float64=_finite_max(rel3264[sel]), max_rel_err_float64=_finite_max(rel64[sel]),
               scale=scale, max_abs_ref=float(np.abs(ref[regular]).max()) if regular.any() else 0.0)
    order = sel[np.argsort(-rel32[sel])][:3] if sel.size else np.flatnonzero(singular)[:3]
    row["worst"] = [_fmt_point(Ve[i], ne[i], x32[i], x64[i], ref[i].astype(np.float64),
                               None if pixels is None else pixels[i])
                    | {"rel_err": float(rel32[i]), "near_discontinuity": bool(band[i]), "singular": bool(singular[i])}
                    for i in order]
    return _judge(row, case, probe, singular_ok, extra)


def _abs_err(x, r, scale):
    with np.errstate(invalid="ignore", over="ignore"):
        d = np.abs(np.asarray(x, np.longdouble) - np.asarray(r, np.longdouble)) / np.longdouble(scale)
    return np.where(np.isnan(d), np.inf, d).max(axis=1).astype(np.float64)


def _finite_max(a):
    a = np.asarray(a, np.float64)
    return float(a.max()) if a.size else 0.0


def _p99(a):
    a = np.asarray(a, np.float64)
    return float(np.percentile(a, 99)) if a.size else 0.0


def _fmt_point(V, n, x32, x64, r, pixel=None):
    d = {"V": [float(v) for v in V], "n": [float(v) for v in n], "float32": [float(v) for v in x32],
         "float64": [float(v) for v in x64], "reference": [float(v) for v in r]}
    if pixel is not None:
        d["pixel"] = [int(pixel[0]), int(pixel[1])]
    return d


def run_case(case: Case) -> dict:
    """Run one case of the battery: a plain-data row (see the module docstring)."""
    t0 = time.perf_counter()
    if case.kind == "refused":
        row = _run_refused(case)
    elif case.kind == "sampling":
        row = _run_sampling(case)
    else:
        probe = case.build()
        if probe.render is not None:
            row = _run_render(case, probe)
        else:
            V, n = probe.V, probe.n
            Ve, ne = _eye_inputs(probe)
            x32 = kernel_colour(probe.scene, Ve, ne, probe.index, probe.front, "float32", probe.renormalize)
            x64 = kernel_colour(probe.scene, Ve, ne, probe.index, probe.front, "float64", probe.renormalize)
            row = _measure_points(case, probe, V, n, x32, x64)
    row["seconds"] = round(time.perf_counter() - t0, 3)
    return row


def _run_refused(case: Case) -> dict:
    from localmodel import SceneError, load_scene

    try:
        load_scene(case.build())
    except SceneError as e:
        ok = e.field == case.refused_field
        return _row(case, case.what, reference="-", verdict="ok" if ok else "fail",
                    reason=str(e) if ok else f"refused, but naming {e.field!r} instead of {case.refused_field!r}: {e}")
    return _row(case, case.what, reference="-", verdict="fail", reason="accepted")


def _render_points(vis):
    """Eye-space points and unit normals (float64) of every covered sample, from the
    visibility buffer's barycentrics, and the object, front and pixel of each."""
    geo = vis.geometry
    valid = np.asarray(vis.valid, bool)
    prim = np.asarray(vis.prim, np.int64)[valid]
    b1 = np.asarray(vis.b1, np.float64)[valid][:, None]
    b2 = np.asarray(vis.b2, np.float64)[valid][:, None]
    f = geo.faces[prim]
    w0 = 1.0 - b1 - b2
    V = w0 * geo.positions[f[:, 0]] + b1 * geo.positions[f[:, 1]] + b2 * geo.positions[f[:, 2]]
    n = w0 * geo.normals[f[:, 0]] + b1 * geo.normals[f[:, 1]] + b2 * geo.normals[f[:, 2]]
    sample = np.flatnonzero(valid)
    k2 = vis.samples ** 2
    pix = sample // k2
    pixels = np.stack([pix // vis.width, pix % vis.width], -1)
    return valid, V, n, geo.face_object[prim].astype(int), geo.face_front[prim], pixels


def _run_render(case: Case, probe: Probe) -> dict:
    """Images of every mode in both precisions: NaN/∞ counts per mode, and the Phong image
    against the reference at its own interpolated surface points."""
    import localmodel as lm

    scene = probe.scene
    vis = lm.visibility(scene)
    images = {}
    for mode in probe.render["modes"]:
        for precision in ("float32", "float64"):
            c = lm.shade(scene, vis, mode, precision)
            images[mode, precision] = np.stack([np.asarray(c[k]) for k in range(3)], -1).astype(np.float64)
    valid, V, n, index, front, pixels = _render_points(vis)
    sub = Probe(scene, V, n, index=index, front=front, renormalize=True, scale=probe.scale, reason=probe.reason)
    what = f"{case.what} ({int(valid.sum())} covered samples; phong against the reference at its interpolated points)"
    row = _measure_points(case, sub, V, n, images["phong", "float32"][valid], images["phong", "float64"][valid],
                          pixels=pixels, what=what)

    def bad(mode, precision, test):
        return int(test(images[mode, precision]).any(axis=1).sum())

    row["modes"] = {m: {"nan": bad(m, "float32", np.isnan) + bad(m, "float64", np.isnan),
                        "inf": bad(m, "float32", np.isinf) + bad(m, "float64", np.isinf),
                        "max_abs_float32_vs_float64": float(np.abs(images[m, "float32"] - images[m, "float64"]).max())}
                    for m in probe.render["modes"]}
    others = [m for m in probe.render["modes"] if m != "phong"]
    row["nan_count"] += sum(bad(m, "float32", np.isnan) for m in others)
    row["nan_count_float64"] += sum(bad(m, "float64", np.isnan) for m in others)
    row["inf_count"] += sum(bad(m, "float32", np.isinf) for m in others)
    row["inf_count_float64"] += sum(bad(m, "float64", np.isinf) for m in others)
    broken = {m: v for m, v in row["modes"].items() if m != "phong" and (v["nan"] or v["inf"])}
    if broken:
        row["verdict"] = "fail"
        row["reason"] = "NaN or ∞ in " + ", ".join(f"{m} ({v['nan']} NaN, {v['inf']} ∞)" for m, v in broken.items())
    row["image_size"] = [scene.camera.height, scene.camera.width]
    return row


# ---- Highlight sampling (the references must resolve a highlight narrower than a pixel) ----

SAMPLING_LEVELS = (1, 2, 4, 8, 16)
"""k×k samples per pixel tried for the exact reference (the stated limit: up to 16×16)."""

SAMPLING_TOLERANCE = 0.01
"""A pixel is resolved when within 1% of the highlight's peak of its pixel-area integral."""


def _run_sampling(case: Case) -> dict:
    import reference

    s = float(case.build())
    size = 24
    half_angle = math.radians(22.5)
    fovy = math.degrees(2 * math.atan(size / 500 * math.tan(half_angle)))
    doc = _doc([{"position": [0.0, 0.0, 1.0, 0.0], "diffuse": [0, 0, 0], "specular": [1, 1, 1]}],
               {**_SPEC_ONLY, "shininess": s},
               objects=[{"shape": "sphere", "radius": 1.0, "slices": 64, "stacks": 64,
                         "transform": [{"translate": [0.0, 0.0, -5.0]}], "material": {**_SPEC_ONLY, "shininess": s}}],
               camera={"width": size, "height": size, "fovy": fovy})
    scene = _load(doc)
    truth = _pixel_integral(scene, s, 64)
    peak = float(truth.max())
    errs = {}
    for k in SAMPLING_LEVELS:
        img = reference.render(scene, "exact", samples=k, cache=False, progress=False).image
        errs[k] = np.abs(np.nan_to_num(img, nan=0.0) - truth).max(axis=2)
    pixel_angle = 2 * math.tan(half_angle) / 500
    theta = math.acos(2.0 ** (-1.0 / s))
    fwhm_px = 2 * theta / (4 * pixel_angle)      # normal angle per pixel at the front of the sphere (d = 4, r = 1)
    need = next((k for k in SAMPLING_LEVELS if errs[k].max() <= SAMPLING_TOLERANCE * peak), None)
    e1 = errs[1] / peak
    worst = np.unravel_index(np.argsort(-e1, axis=None)[:3], e1.shape)
    row = _row(case, f"{case.what}: highlight {fwhm_px:.2g} px wide (FWHM)", reference="float64, 64×64 per pixel",
               points=size * size, max_rel_err=float(e1.max()), p99_rel_err=float(np.percentile(e1, 99)),
               bound=SAMPLING_TOLERANCE, fwhm_px=fwhm_px,
               error_by_samples={str(k): float(errs[k].max() / peak) for k in SAMPLING_LEVELS},
               samples_needed=need)
    row["worst"] = [{"pixel": [int(i), int(j)], "reference_k1": None, "rel_err": float(e1[i, j])}
                    for i, j in zip(*worst)]
    if need == 1:
        row["verdict"], row["reason"] = "ok", "pixel centres resolve it"
    elif need is not None:
        row["verdict"] = "precision loss"
        row["reason"] = (f"a highlight {fwhm_px:.2g} px wide aliases at pixel centres (error {e1.max():.2g} of the peak): "
                         f"the exact reference resolves it within {SAMPLING_TOLERANCE:.0%} with samples = {need} "
                         f"({need}×{need} per pixel; `shadecmp reference --samples {need}`)")
    else:
        row["verdict"] = "fail"
        row["reason"] = f"not resolved within {SAMPLING_TOLERANCE:.0%} even at 16×16 samples per pixel (the stated limit)"
    return row


def _pixel_integral(scene, s: float, k: int) -> np.ndarray:
    """Box-filtered specular (n·h)^s over each pixel of the analytic sphere at (0, 0, −5),
    radius 1, directional light (0, 0, 1), infinite viewer: k×k samples per pixel (float64)."""
    cam = scene.camera
    W, H = cam.width, cam.height
    t = math.tan(math.radians(cam.fovy) / 2)
    out = np.zeros((H, W, 3))
    sub = (np.arange(k) + 0.5) / k
    c = np.array([0.0, 0.0, -5.0])
    h = np.array([0.0, 0.0, 1.0])               # normalize(L + E) with L = E = (0, 0, 1)
    for j in range(H):
        # rows j + sub (ky), columns i + sub (kx): (W, ky, kx)
        ii = (np.arange(W)[:, None, None] + sub[None, None, :]) * np.ones((1, k, 1))
        jj = (j + sub)[None, :, None] * np.ones((W, 1, k))
        x = (2 * ii / W - 1) * t * W / H
        y = (1 - 2 * jj / H) * t
        d = np.stack([x, y, -np.ones_like(x)], -1)
        d /= np.linalg.norm(d, axis=-1, keepdims=True)
        b = d @ c
        disc = b * b - (c @ c - 1.0)
        hit = disc >= 0
        tt = b - np.sqrt(np.maximum(disc, 0))
        N = d * tt[..., None] - c
        nh = np.maximum(N @ h, 0.0)
        val = np.where(hit, nh ** s, 0.0)
        out[j] = val.mean(axis=(1, 2))[:, None]
    return out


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


# ---- Entry points ----------------------------------------------------------------------------

def stability(scene=None, cases=None, *, heavy: bool = True, progress=None) -> list[dict]:
    """Run the battery (``scene=None``) or the cases derived from ``scene``.

    Parameters
    ----------
    scene : Scene, path, dict or built-in name, optional
        With a scene: :func:`scene_cases` (its lights and materials on its own surfaces).
    cases : sequence of Case, optional
        Run these instead.
    heavy : bool
        Include the heavy cases (the largest scene).

    Returns
    -------
    list of dict
        One plain-data row per case (module docstring): ``case``, ``group``, ``what``,
        ``nan_count``, ``inf_count``, ``max_rel_err``, ``p99_rel_err``, ``max_ulp``,
        ``max_rel_err_float32_vs_float64``, ``max_rel_err_float64``, ``worst`` (points or
        pixels), ``verdict``, ``reason``, ...
    """
    if cases is None:
        cases = scene_cases(scene) if scene is not None else [c for c in CASES if heavy or not c.heavy]
    rows = []
    for case in cases:
        if progress:
            progress(case)
        rows.append(run_case(case))
    return rows


TABLE_COLUMNS = ("case", "group", "what", "nan_count", "inf_count", "max_rel_err", "p99_rel_err", "max_ulp",
                 "max_rel_err_float64", "verdict", "reason")


def stability_table(rows: list[dict]) -> dict:
    """The report's table: ``{"columns": [...], "rows": [[...], ...], "worst": [...],
    "summary": {...}}`` as plain data.

    ``worst`` lists, per case that is not "ok", its worst points (eye-space V and n, the
    float32, float64 and reference colours) or pixels (row, column) with their errors.
    ``summary`` counts the verdicts and states the float32 bound met by the "ok" rows.
    """
    out_rows = [[r.get(c) for c in TABLE_COLUMNS] for r in rows]
    worst = [{"case": r["case"], "verdict": r["verdict"], "points": r["worst"]} for r in rows
             if r["verdict"] != "ok" and r.get("worst")]
    ok = [r for r in rows if r["verdict"] == "ok" and r.get("kind", "points") in ("points", "render")]
    summary = {v: sum(r["verdict"] == v for r in rows) for v in VERDICTS}
    summary["all_finite"] = all(r["nan_count"] == 0 and r["inf_count"] == 0 for r in rows)
    summary["float32_bound"] = FLOAT32_BOUND
    summary["float32_max_rel_err_ok_rows"] = max([r["max_rel_err"] for r in ok] + [0.0])
    summary["float32_p99_rel_err_ok_rows"] = max([r["p99_rel_err"] for r in ok] + [0.0])
    return {"columns": list(TABLE_COLUMNS), "rows": out_rows, "worst": worst, "summary": summary}


def format_table(rows: list[dict]) -> str:
    """A plain-text table of the rows (for the terminal)."""
    head = f"{'case':44s} {'NaN':>4s} {'Inf':>4s} {'max rel':>9s} {'p99 rel':>9s} {'max ULP':>9s} {'f64 rel':>9s}  verdict"
    lines = [head, "-" * len(head)]
    for r in rows:
        lines.append(f"{r['case'][:44]:44s} {r['nan_count']:4d} {r['inf_count']:4d} {r['max_rel_err']:9.2g} "
                     f"{r['p99_rel_err']:9.2g} {r['max_ulp']:9.3g} {r['max_rel_err_float64']:9.2g}  {r['verdict']}")
        if r["verdict"] != "ok" and r["reason"]:
            lines.append(f"{'':46s}{r['reason'][:200]}")
    t = stability_table(rows)["summary"]
    lines.append("")
    lines.append(f"{t['ok']} ok, {t['precision loss']} precision loss, {t['undefined (documented)']} undefined "
                 f"(documented), {t['fail']} fail; every case finite: {'yes' if t['all_finite'] else 'NO'}; "
                 f"float32 max relative error over the ok cases {t['float32_max_rel_err_ok_rows']:.2g} "
                 f"(bound {FLOAT32_BOUND:g})")
    return "\n".join(lines)


def format_markdown(rows: list[dict], reasons: bool = False) -> str:
    """The rows as a Markdown table (case, NaN, ∞, max and p99 relative error, max ULP,
    float64's max relative error, verdict), e.g. for a README."""
    head = "| case | NaN | ∞ | max rel. err. | p99 rel. err. | max ULP | float64 max rel. err. | verdict |"
    lines = [head, "|---|---:|---:|---:|---:|---:|---:|---|"]
    for r in rows:
        verdict = r["verdict"] + (f": {r['reason']}" if reasons and r["reason"] else "")
        lines.append(f"| {r['case']} | {r['nan_count']} | {r['inf_count']} | {r['max_rel_err']:.2g} | "
                     f"{r['p99_rel_err']:.2g} | {r['max_ulp']:.3g} | {r['max_rel_err_float64']:.2g} | {verdict} |")
    return "\n".join(lines)


class _Usage(Exception):
    pass


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Add ``stability`` to a ``shadecmp`` sub-command parser; ``run`` is its function."""
    p = subparsers.add_parser("stability", help="numerical stability: the battery of stiff and extreme cases, "
                                                 "or the cases derived from a scene")
    _arguments(p)
    p.set_defaults(func=run)
    return p


def _arguments(p):
    p.add_argument("scene", nargs="?", help="a TOML scene file or built-in name (default: the battery)")
    p.add_argument("--json", metavar="PATH", help="also write the rows as JSON to PATH")
    p.add_argument("--case", action="append", default=[], metavar="NAME",
                   help="run only the battery cases whose name contains NAME (repeatable)")
    p.add_argument("--no-heavy", action="store_true", help="leave out the largest scene")
    p.add_argument("--markdown", action="store_true", help="print a Markdown table instead")


def run(args) -> int:
    """The ``stability`` command: print the table, write ``--json``; exit 2 on bad input,
    1 when a case fails, 0 otherwise."""
    from localmodel import SceneError

    try:
        if args.json:
            _check_writable(args.json)
        if args.scene is not None:
            import localmodel as lm
            scene = lm.load_scene(args.scene)
            cases = scene_cases(scene)
        else:
            cases = [c for c in CASES if not (args.no_heavy and c.heavy)]
        if args.case:
            cases = [c for c in cases if any(s in c.name for s in args.case)]
            if not cases:
                raise _Usage(f"--case {', '.join(args.case)}: no such case")
        rows = stability(cases=cases)
    except (SceneError, _Usage) as e:
        print(f"shadecmp: error: {e}", file=sys.stderr)
        return 2
    print(format_markdown(rows) if args.markdown else format_table(rows))
    if args.json:
        tmp = args.json + ".part"
        try:
            with open(tmp, "w") as f:
                json.dump({"rows": rows, "table": stability_table(rows)}, f, indent=1, default=_json_default)
            os.replace(tmp, args.json)
        except OSError as e:
            if os.path.exists(tmp):
                os.remove(tmp)
            print(f"shadecmp: error: --json {args.json}: cannot write ({e.strerror})", file=sys.stderr)
            return 2
    return 1 if any(r["verdict"] == "fail" for r in rows) else 0


def _json_default(v):
    if isinstance(v, (np.floating, np.integer)):
        return v.item()
    if isinstance(v, np.ndarray):
        return v.tolist()
    return str(v)


def _check_writable(path: str) -> None:
    folder = os.path.dirname(os.path.abspath(path))
    if os.path.isdir(path):
        raise _Usage(f"--json {path}: is a folder")
    if not os.path.isdir(folder):
        raise _Usage(f"--json {path}: folder {folder} does not exist")
    if not os.access(folder, os.W_OK):
        raise _Usage(f"--json {path}: folder {folder} is not writable")


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m compare.stability", description=__doc__.split("\n\n")[0])
    _arguments(p)
    args = p.parse_args(argv)
    try:
        return run(args)
    except KeyboardInterrupt:
        print("shadecmp: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
