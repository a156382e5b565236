"""The comparison's steps as functions that return plain data (lists of dicts).

A research script builds its own table or plot from these; the report is one user of them.
Every row is JSON-able: the scene's name, the mode, the tessellation level and triangle
count, the timing of :func:`compare.timing.time_mode`, and the metrics of
:func:`compare.metrics.metrics` against a reference (errors in linear RGB unless named:
``de2000_*`` is CIEDE2000, ``flip_mean`` is FLIP).

Errors are split as DESIGN.md section 5 says: *shading error* = mode vs the exact tier,
*model error* = exact vs physical, *total error* = mode vs physical.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence

import numpy as np

import localmodel as lm
import reference as ref_mod

from .metrics import compared_mask, metrics, silhouette
from .timing import RUNS, time_mode

__all__ = [
    "tessellated_objects", "with_tessellation", "default_levels", "evaluate_modes", "tessellation_sweep",
    "parameter_sweep", "parse_sweep", "pareto_front", "equal_quality", "highlight_mask", "model_error",
    "path_tracer_curve", "crossover", "debiased_rmse", "tessellation_level", "ERROR_KEYS",
]

ERROR_KEYS = ("rmse", "mae", "relmse", "smape", "psnr", "ssim", "de2000_mean", "de2000_p95", "de2000_above_jnd",
              "flip_mean", "max_error", "max_error_pixel", "pixels", "noise_rmse", "significant", "significant_share")

_TESSELLATION = {"sphere": ("slices", "stacks"), "torus": ("sides", "rings")}


def tessellated_objects(scene: lm.Scene) -> list[int]:
    """Indices of the lit spheres and tori: the objects a tessellation sweep refines
    (unlit markers keep their own tessellation)."""
    return [k for k, o in enumerate(scene.objects) if o.lit and o.shape in _TESSELLATION]


def with_tessellation(scene: lm.Scene, level: int) -> lm.Scene:
    """The scene with every lit sphere and torus tessellated level × level.

    A field given as ``"$name"`` is changed through its parameter, so parameters shared by
    several objects stay shared.
    """
    doc = scene.document
    params = dict(scene.parameters)
    for k in tessellated_objects(scene):
        obj = doc["objects"][k]
        for key in _TESSELLATION[scene.objects[k].shape]:
            value = obj.get(key)
            if isinstance(value, str) and value.startswith("$"):
                params[value[1:]] = float(level)
            else:
                obj[key] = int(level)
    return scene.edited(doc, **params)


def default_levels(scene: lm.Scene, quick: bool = False) -> list[int]:
    """Log-spaced levels, 4…400 for spheres, 4…800 for tori (fewer with ``quick``),
    always including the scene's own level."""
    shapes = {scene.objects[k].shape for k in tessellated_objects(scene)}
    if not shapes:
        return []
    top = 800 if "torus" in shapes else 400
    count = 6 if quick else 11
    levels = {int(round(x)) for x in np.geomspace(4, top, count)}
    own = dict(scene.objects[tessellated_objects(scene)[0]].params)
    levels.add(int(own.get("slices", own.get("sides", 4))))
    return sorted(levels)


def tessellation_level(scene: lm.Scene) -> int | None:
    """The first lit sphere's slices (or torus' sides), None without one."""
    ks = tessellated_objects(scene)
    if not ks:
        return None
    p = dict(scene.objects[ks[0]].params)
    return int(p.get("slices", p.get("sides")))


def _errors(m: dict, prefix: str = "") -> dict:
    return {prefix + k: m[k] for k in ERROR_KEYS if k in m}


def evaluate_modes(scene: lm.Scene, reference: ref_mod.Reference, modes: Sequence[str] = lm.MODES,
                   precision: str = "float32", samples: int = 1, runs: int = RUNS,
                   regions: dict | None = None, keep_images: bool = False, flip: bool = True):
    """Render, time and measure each mode against ``reference``.

    ``regions``: optional named (H, W) masks (e.g. ``{"highlight": mask}``); each adds
    ``<name>_rmse`` and ``<name>_de2000_mean`` over that region. Returns ``(rows, extras)``;
    with ``keep_images``, ``extras`` holds ``images`` (mode → (H, W, 3) linear image),
    ``mask`` (the compared pixels) and ``coverage`` (the local model's). ``flip=False``
    skips FLIP and SSIM (the slowest metrics; sweeps).
    """
    vis = lm.visibility(scene, samples)
    mask = compared_mask(vis.coverage, reference.coverage, reference.image, vis.objects, reference.objects)
    sil = silhouette(vis.coverage, reference.coverage, vis.objects, reference.objects)
    clamped = scene.options.clamp
    rows, images = [], {}
    for mode in modes:
        timing, colour = time_mode(scene, vis, mode, precision, runs)
        img = lm.resolve(vis, colour)
        m = metrics(img, reference.image, reference.variance, mask, clamped=clamped, flip=flip, ssim=flip)
        row = {"scene": scene.name, "mode": mode, "level": tessellation_level(scene), "triangles": len(vis.geometry.faces),
               "reference": reference.tier, "precision": precision, "samples": samples,
               **timing, **_errors(m), "silhouette_pixels": sil["mismatch_pixels"],
               "silhouette_share": sil["mismatch_share"], "object_edge_pixels": sil["object_mismatch_pixels"]}
        for name, region in (regions or {}).items():
            sub = mask & region
            if sub.any():
                rm = metrics(img, reference.image, reference.variance, sub, clamped=clamped, flip=False, ssim=False)
                row[f"{name}_rmse"], row[f"{name}_de2000_mean"] = rm["rmse"], rm["de2000_mean"]
                row[f"{name}_pixels"] = rm["pixels"]
        rows.append(row)
        if keep_images:
            images[mode] = img
    return rows, ({"images": images, "mask": mask, "coverage": vis.coverage} if keep_images else {})


def tessellation_sweep(scene: lm.Scene, levels: Iterable[int] | None = None, modes: Sequence[str] = lm.MODES,
                       reference: ref_mod.Reference | None = None, regions: dict | None = None,
                       progress=None, **kw) -> list[dict]:
    """Every mode at every tessellation level, against one reference (default: exact),
    without FLIP and SSIM (None: they would dominate the sweep's time).

    The references do not depend on the tessellation (the exact tier uses the true
    surfaces), so one reference serves every level. ``progress``: an optional callable
    taking the number of steps done (e.g. a tqdm's ``update``).
    """
    reference = reference or ref_mod.render(scene, "exact")
    rows = []
    for level in (levels if levels is not None else default_levels(scene)):
        level_rows, _ = evaluate_modes(with_tessellation(scene, level), reference, modes, regions=regions,
                                       flip=False, **kw)
        rows += level_rows
        if progress:
            progress(1)
    return rows


def parse_sweep(text: str) -> tuple[str, list[float]]:
    """``"name=start:stop:step"`` (stop excluded, as ``range``) or ``"name=a,b,c"``."""
    name, sep, spec = text.partition("=")
    if not sep or not name.strip():
        raise ValueError(f"--sweep {text!r}: expected name=start:stop:step or name=a,b,c")
    try:
        if ":" in spec:
            parts = [float(x) for x in spec.split(":")]
            if len(parts) != 3 or parts[2] == 0:
                raise ValueError
            start, stop, step = parts
            count = math.ceil((stop - start) / step - 1e-9)
            if count <= 0 or count > 10000:
                raise ValueError
            values = [start + i * step for i in range(count)]
        else:
            values = [float(x) for x in spec.split(",") if x.strip()]
            if not values:
                raise ValueError
    except ValueError:
        raise ValueError(f"--sweep {text!r}: expected name=start:stop:step (nonzero step, at most 10000 "
                         "values) or name=a,b,c with numbers") from None
    return name.strip(), values


def parameter_sweep(scene: lm.Scene, name: str, values: Iterable[float], modes: Sequence[str] = lm.MODES,
                    tier: str = "exact", progress=None, **kw) -> list[dict]:
    """Every mode at every value of a scene parameter, each against its own reference."""
    if name not in scene.parameters:
        known = ", ".join(scene.parameters) or "none"
        raise lm.SceneError(scene.source, f"parameters.{name}", f"is not a parameter of this scene (it has: {known})")
    rows = []
    for v in values:
        s = scene.with_parameters(**{name: v})
        ref = ref_mod.render(s, tier, progress=False)
        value_rows, _ = evaluate_modes(s, ref, modes, flip=False, **kw)
        for r in value_rows:
            r["parameter"], r["value"] = name, v
        rows += value_rows
        if progress:
            progress(1)
    return rows


def pareto_front(rows: Sequence[dict], cost: str = "shade_ms", error: str = "de2000_mean") -> list[dict]:
    """The rows no other row beats in both cost and error (ties kept), cheapest first."""
    ordered = sorted(rows, key=lambda r: (r[cost], r[error]))
    front, best = [], math.inf
    for r in ordered:
        if r[error] < best or (front and r[error] == best and r[cost] == front[-1][cost]):
            front.append(r)
            best = min(best, r[error])
    return front


def equal_quality(rows: Sequence[dict], thresholds: Sequence[float] = (1.0, 2.3), error: str = "de2000_mean",
                  cost: str = "shade_ms") -> list[dict]:
    """For each mode and threshold, the cheapest row with ``error`` at most the threshold
    (``None`` fields where no level reaches it)."""
    out = []
    for mode in dict.fromkeys(r["mode"] for r in rows):
        for t in thresholds:
            ok = [r for r in rows if r["mode"] == mode and r[error] <= t]
            best = min(ok, key=lambda r: r[cost]) if ok else None
            out.append({"mode": mode, "threshold": t, "error": error, "level": best and best["level"],
                        "triangles": best and best["triangles"], cost: best and best[cost],
                        "value": best and best[error]})
    return out


def highlight_mask(scene: lm.Scene, exact: ref_mod.Reference, share: float = 0.25) -> np.ndarray:
    """(H, W) pixels where the exact specular term is at least ``share`` of its maximum:
    the exact tier minus the exact tier of the scene with every specular reflectance 0."""
    doc = scene.document
    for obj in doc["objects"]:
        for side in ("material", "back"):
            if isinstance(obj.get(side), dict):
                obj[side]["specular"] = [0.0, 0.0, 0.0]
    flat = ref_mod.render(scene.edited(doc), "exact")
    spec = np.nan_to_num(exact.image - flat.image).max(axis=2)
    top = spec.max()
    return spec >= share * top if top > 0 else np.zeros(spec.shape, bool)


def model_error(exact: ref_mod.Reference, physical: ref_mod.Reference, clamped: bool = True) -> dict:
    """Exact vs physical over pixels both cover fully: the local model's model error
    (FLIP and SSIM left out)."""
    mask = (compared_mask(exact.coverage, physical.coverage, exact.image, exact.objects, physical.objects)
            & np.isfinite(physical.image).all(axis=2))
    return {**_errors(metrics(exact.image, physical.image, physical.variance, mask, clamped=clamped,
                              flip=False, ssim=False)),
            "reference": "physical", "mode": "exact"}


def debiased_rmse(rmse: float, noise_rmse: float | None) -> float:
    """RMSE against a noisy reference overstates the error by its noise: sqrt(rmse² − σ²)."""
    if noise_rmse is None:
        return rmse
    return math.sqrt(max(rmse * rmse - noise_rmse * noise_rmse, 0.0))


def path_tracer_curve(scene: lm.Scene, converged: ref_mod.Reference, spp_levels: Sequence[int] | None = None,
                      progress=None) -> list[dict]:
    """The physical renderer's own error against a longer-converged physical reference,
    at increasing spp, with its run time: the equal-time view's curve.

    Each point is rendered with a seed the converged reference does not use and timed end
    to end when rendered (a point from the disk cache keeps the time of its render).
    ``rmse_debiased`` removes the converged reference's own noise.
    """
    if spp_levels is None:
        top = max(2, (converged.spp or 2) // 4)
        spp_levels = sorted({int(x) for x in np.geomspace(2, top, max(2, int(math.log2(top)) + 1))} | {top})
    mask = compared_mask(converged.coverage, converged.coverage, converged.image, converged.objects,
                         converged.objects)
    rows = []
    for k, spp in enumerate(spp_levels):
        r = ref_mod.render(scene, "physical", spp=int(spp), seed=converged.seed + 7919 * (k + 1),
                           samples=converged.samples, progress=False)
        m = metrics(r.image, converged.image, converged.variance, mask, clamped=scene.options.clamp, flip=False,
                    ssim=False)
        rows.append({"mode": "path tracer", "spp": int(spp), "seconds": r.seconds, "frame_ms": r.seconds * 1e3,
                     **_errors(m), "rmse_debiased": debiased_rmse(m["rmse"], m.get("noise_rmse"))})
        if progress:
            progress(1)
    return rows


def crossover(curve: Sequence[dict], total_rows: Sequence[dict], error: str = "rmse_debiased") -> list[dict]:
    """For each local mode (rows against the physical reference), the path tracer's run time
    at which its error falls to the mode's total error (log-log interpolation on the
    curve); ``None`` when the curve never gets there, and the mode's own frame time."""
    pts = sorted((c["seconds"], c[error]) for c in curve)
    out = []
    for r in total_rows:
        target = debiased_rmse(r["rmse"], r.get("noise_rmse")) if error == "rmse_debiased" else r[error]
        t_cross, first = None, False
        for (t0, e0), (t1, e1) in zip(pts, pts[1:]):
            if e0 >= target >= e1 and e0 > 0 and e1 > 0 and t0 > 0 and t1 > 0 and e0 != e1:
                f = (math.log(e0) - math.log(target)) / (math.log(e0) - math.log(e1))
                t_cross = math.exp(math.log(t0) + f * (math.log(t1) - math.log(t0)))
                break
        if pts and pts[0][1] <= target:
            t_cross, first = pts[0][0], True      # already at the first point
        out.append({"mode": r["mode"], "level": r.get("level"), "total_error": target, "frame_ms": r["frame_ms"],
                    "crossover_s": t_cross, "at_first_point": first,
                    "time_ratio": (t_cross * 1e3 / r["frame_ms"]) if t_cross else None})
    return out
