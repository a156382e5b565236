"""The stability judge: each case evaluated, measured against an independent evaluation,
and given a verdict.

Every case (:mod:`compare.stability.cases`) evaluates the lighting kernel
(:func:`localmodel.shade_points`, or a whole :func:`localmodel.shade`) in float32 and in
float64 on sampled points, and compares both with an independent high-precision
evaluation of the same equation (:mod:`compare.stability.independent`: numpy ``longdouble``, or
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

Relative error: |x − r| / max(|r|, FLOOR_FRACTION·scale) with FLOOR_FRACTION = 0.05
(:data:`compare.stability.bounds.FLOOR_FRACTION`), per colour channel, with ``scale`` the
case's colour scale (by default the largest |r| of the case), so that values near zero
are measured against the case's magnitude. ULPs: |x − r| over the float32 spacing at
the same max(|r|, FLOOR_FRACTION·scale).

Points beyond float32's range (the "range" rule, :func:`compare.stability.bounds.beyond_range`:
some channel of the true colour above 3.4e38 in magnitude) are measured apart, as
``range_points`` and ``max_rel_err_beyond_range``: the kernel saturates there (documented),
so they are held to a relative error of at most 1 (a saturated value, or 0: never more than
the true value off)
instead of :data:`FLOAT32_BOUND`, and a case whose error there exceeds that bound is a
"precision loss".

Run it: ``shadecmp stability [SCENE] [--json PATH]``; from Python, :func:`stability`
returns plain rows and :func:`stability_table` the report's table.
"""

from __future__ import annotations

import math
import time

import numpy as np

from .bounds import (BAND, DISCONTINUITY_REASON, F32_MAX, F64_MAX, FLOAT32_BOUND, FLOAT64_BOUND,
                     FLOOR_FRACTION, FLUSH_REASON, RANGE_REASON, VERDICTS, beyond_range)
from .cases import _SPEC_ONLY, CASES, Case, Probe, _doc, _load, _unit, scene_cases

__all__ = ["TABLE_COLUMNS", "format_markdown", "format_table", "kernel_colour", "reference_colour", "run_case",
           "stability", "stability_table"]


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
                     object_space=False, peak=False):
    """The independent evaluation at the same points: (colour (N, 3) longdouble, singular (N,)),
    and with ``peak`` a third item, the largest magnitude the equation forms on the way at each
    point ((N,) longdouble; :func:`compare.stability.independent.light`, for :func:`beyond_range`)."""
    from . import independent as ind

    count = len(V)
    index = np.zeros(count, int) if index is None else np.asarray(index)
    out = np.zeros((count, 3), dtype=np.longdouble)
    singular = np.zeros(count, bool)
    top = np.zeros(count, dtype=np.longdouble)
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
            top[sel] = np.abs(c).max()
            continue
        fr = np.ones(sel.sum(), bool) if (front is None or not two) else np.asarray(front)[sel]
        for side, mat in ((True, obj.material), (False, obj.back_material)):
            part = fr == side
            if not part.any():
                continue
            nn = nk[part] if side else -nk[part]
            c, s, p = ind.color(Vk[part], nn, mat, scene, A, delta=None if dk is None else dk[part],
                                normalize=norm, att_cap=att_cap, limit=limit, lights=lights, peak=True)
            idx = np.flatnonzero(sel)[part]
            out[idx] = A.to_longdouble(c)
            singular[idx] = s
            top[idx] = A.to_longdouble(p)
    return (out, singular, top) if peak else (out, singular)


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
           "range_points": 0, "range_points_above": 0, "max_rel_err_beyond_range": 0.0,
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
    if row["max_rel_err_beyond_range"] > 1.0:
        row["verdict"] = "fail"
        row["reason"] = (f"relative error {row['max_rel_err_beyond_range']:.3g} beyond float32's range: the kernel "
                         "must saturate or flush to 0 there (at most 1)")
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
        elif row["max_rel_err_beyond_range"] > FLOAT32_BOUND:
            row["verdict"] = "precision loss"
            notes = [reason or (RANGE_REASON if row["range_points_above"] else FLUSH_REASON)]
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
    ref, singular, peak = reference_colour(probe.scene, V, n, probe.index, probe.front, A, delta=probe.delta,
                                           peak=True, **kw)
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
    # beyond float32's range (the "range" rule): the kernel saturates there, measured apart
    beyond = beyond_range(peak, ref) & regular & ~band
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
    out = np.flatnonzero(regular & ~band & ~beyond)
    out64 = np.flatnonzero(regular & ~band & ~beyond_range(peak, ref, "float64"))
    inb = np.flatnonzero(band)
    row = _row(case, what or case.what, reference=arithmetic, points=len(V), singular_points=int(singular.sum()),
               documented_points=int(documented.sum()),
               band_points=int(band.sum()), range_points=int(beyond.sum()),
               range_points_above=int((beyond & (peak > F32_MAX)).sum()),
               max_rel_err_beyond_range=_finite_max(rel32[beyond]), nan_count=nan32, inf_count=inf32, nan_count_float64=nan64,
               inf_count_float64=inf64, max_rel_err=_finite_max(rel32[sel]), p99_rel_err=_p99(rel32[sel]),
               max_ulp=_finite_max(ulp32[sel]), max_rel_err_outside_band=_finite_max(rel32[out]),
               max_rel_err_float64_outside_band=_finite_max(rel64[out64]),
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

