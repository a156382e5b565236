"""Work counts: what a configuration (scene × mode × tessellation) costs, machine-independently.

Counted from the geometry and the visibility buffer, as the technique defines the work
(docs/design.md §5, "work"):

- ``triangles`` — triangles submitted (every object's, as GL draws them all);
  ``triangles_covering`` — those that cover at least one sample;
- ``vertices_lit`` — vertices of lit objects (GL lights every vertex it transforms, for
  flat shading too: it then keeps the provoking vertex's colour);
- ``fragments`` — covered samples; ``fragments_lit`` — those of lit objects;
- ``lights`` — enabled lights;
- ``light_evaluations`` — lit points × lights: vertices for flat (provoking vertex) and
  Gouraud, faces for flat with ``flat = "centroid"`` (the seed's), fragments for Phong;
- ``interpolated_per_fragment`` — floats interpolated across a triangle per fragment:
  0 for flat, the RGB colour (3, or 6 with separate specular) for Gouraud, position and
  normal (6) for Phong;
- ``flops_per_evaluation`` — floating-point operations of the lighting kernel's IR per
  light evaluation (:func:`lighting_flops`: the scene's lights and materials, the mode's
  normals, an FMA counted as 2), and ``flops_per_frame`` — ``light_evaluations`` ×
  ``flops_per_evaluation``: the lighting work of one frame.

:func:`ir_flops` counts the floating-point operations of one lane of a kernel's IR
(LLVM IR, or PTX on CUDA); :func:`frame_flops` sums them over a frame's launches (per
lane × lanes), the work the frame's kernels really did.
"""

from __future__ import annotations

import re

import numpy as np

import localmodel as lm
from localmodel._files import content_key
from localmodel._platform import dr, jit

__all__ = ["INTERPOLATED", "work_counts", "lighting_flops", "ir_flops", "frame_flops"]

INTERPOLATED = {"flat": 0, "gouraud": 3, "phong": 6}
"""Floats interpolated per fragment by each mode (Gouraud: 6 with separate specular)."""

_LLVM_FLOP = re.compile(r"= (fadd|fsub|fmul|fdiv|fneg|frem|call (?:fast )?<\d+ x (?:float|double)> @llvm\."
                        r"(fma|fmuladd|sqrt|fabs|minnum|maxnum|minimum|maximum|log2|exp2|pow|floor|ceil|round|"
                        r"copysign))")
_PTX_FLOP = re.compile(r"^\s*(add|sub|mul|div|fma|sqrt|neg|abs|min|max|rcp|rsqrt|lg2|ex2)(\.[a-z]+)*\.f(32|64)\b",
                       re.MULTILINE)


def ir_flops(ir: str) -> int:
    """Floating-point operations of one lane of a kernel's IR (an FMA counts 2).

    LLVM IR: ``fadd``/``fsub``/``fmul``/``fdiv``/``fneg`` and the float intrinsics
    (``fma``, ``sqrt``, ``minnum``, ``exp2``, ...), each vector instruction one operation
    per lane; PTX (CUDA): the ``.f32``/``.f64`` arithmetic instructions.
    """
    ops = 0
    for m in _LLVM_FLOP.finditer(ir):
        ops += 2 if m.group(2) in ("fma", "fmuladd") else 1
    for m in _PTX_FLOP.finditer(ir):
        ops += 2 if m.group(1) == "fma" else 1
    return ops


def frame_flops(history) -> int:
    """Σ over the JIT launches of a kernel history of (IR flops per lane × lanes)."""
    total = 0
    for k in history:
        if k.get("type") == dr.KernelType.JIT and "ir" in k:
            ir = k["ir"].getvalue() if hasattr(k["ir"], "getvalue") else str(k["ir"])
            total += ir_flops(ir) * int(k.get("size", 0))
    return total


def _lighting_key(scene: lm.Scene, unit_normals: bool, precision: str) -> str:
    d = scene.to_dict()
    return content_key({"lights": d["lights"], "light_model": d["light_model"], "options": d["options"],
                        "materials": [(o["lit"], o["material"], o["back"]) for o in d["objects"]],
                        "unit": unit_normals, "precision": precision})


_FLOPS: dict[str, float] = {}


def lighting_flops(scene: lm.Scene, mode: str, precision: str = "float32") -> float:
    """IR floating-point operations per light evaluation of the scene's lighting kernel.

    The kernel of :func:`localmodel.shade_points` (the one lighting function, with the
    scene's lights, light model, options and materials, unit normals for Phong) is traced
    and run on a few points; its LLVM IR's float operations per lane, divided by the number
    of lights. Cached per lighting configuration (positions and colours do not change it:
    they are opaque). 0 for a scene without lights.
    """
    n_lights = len(scene.lights)
    unit = mode == "phong"
    key = _lighting_key(scene, unit, precision)
    if key in _FLOPS:
        return _FLOPS[key]
    if n_lights == 0:
        return 0.0
    T = lm.precision_types(precision)
    lit = next((k for k, o in enumerate(scene.objects) if o.lit), 0)
    count = 64
    rng = np.random.default_rng(0)
    V = rng.normal(size=(count, 3)) * 0.1 + np.array([0.0, 0.0, -3.0])
    n = rng.normal(size=(count, 3))
    Vj = T.Array3(*(T.Float(np.ascontiguousarray(V[:, i], T.np)) for i in range(3)))
    nj = T.Array3(*(T.Float(np.ascontiguousarray(n[:, i], T.np)) for i in range(3)))
    index = jit.UInt32(np.full(count, lit, np.uint32))
    front = jit.Bool(np.ones(count, bool)) if scene.light_model.two_side else None
    with dr.scoped_set_flag(dr.JitFlag.KernelHistory, True):
        dr.kernel_history()
        c = lm.shade_points(scene, Vj, nj, index, front, jit.Bool(np.ones(count, bool)), precision,
                            renormalize=unit)
        dr.eval(c)
        dr.sync_thread()
        history = dr.kernel_history((dr.KernelType.JIT,))
    ops = sum(ir_flops(k["ir"].getvalue()) for k in history if "ir" in k)
    _FLOPS[key] = ops / n_lights
    return _FLOPS[key]


def work_counts(scene: lm.Scene, vis: lm.VisibilityBuffer, mode: str, precision: str = "float32") -> dict:
    """The work counts of one configuration (module docstring), plain ints and floats."""
    g = vis.geometry
    faces = np.asarray(g.faces)
    face_object = np.asarray(g.face_object)
    lit = np.array([o.lit for o in scene.objects], bool)
    valid = np.asarray(vis.valid, bool)
    prim = np.asarray(vis.prim)[valid]
    obj = np.asarray(vis.object)[valid]
    vertex_object = np.asarray(g.vertex_object)
    vertices_lit = int(lit[vertex_object].sum())
    faces_lit = int(lit[face_object].sum())
    fragments_lit = int(lit[obj].sum()) if obj.size else 0
    n_lights = len(scene.lights)
    if mode == "phong":
        points = fragments_lit
    elif mode == "flat" and scene.options.flat == "centroid":
        points = faces_lit
    else:
        points = vertices_lit
    interpolated = INTERPOLATED[mode]
    if mode == "gouraud" and scene.light_model.separate_specular:
        interpolated = 6
    evaluations = points * n_lights
    per_eval = lighting_flops(scene, mode, precision)
    return {"triangles": int(len(faces)), "triangles_covering": int(np.unique(prim).size),
            "vertices_lit": vertices_lit, "fragments": int(valid.sum()), "fragments_lit": fragments_lit,
            "lights": n_lights, "light_evaluations": evaluations, "interpolated_per_fragment": interpolated,
            "flops_per_evaluation": per_eval, "flops_per_frame": evaluations * per_eval}
