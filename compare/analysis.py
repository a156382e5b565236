"""The research API: a comparison's steps as functions returning plain data, and
:func:`compare_scene`, which runs them all and returns one :class:`SceneComparison`.

A research script builds its own table or plot from these; ``shadecmp report`` is one
user of :func:`compare_scene`. Reading rows (the Pareto front, equal quality, ties, the
crossover) is :mod:`compare.rows`'; the ones :func:`compare_scene` uses are importable from
here too. Every row is a JSON-able dict: the scene's name, ``mode``,
``level`` (the tessellation) and ``triangles``, the timing of
:func:`compare.timing.time_modes`, the metrics of :func:`compare.metrics.metrics` against
a reference (linear RGB unless named: ``de2000_*`` is CIEDE2000, ``flip_mean`` is FLIP),
``pixels`` compared, ``silhouette_pixels`` and ``object_edge_pixels`` counted apart, and
``<region>_rmse``, ``<region>_de2000_mean`` for named regions (the highlight).

Errors split as docs/design.md §5 says: *shading error* = mode vs the exact tier,
*model error* = exact vs physical, *total error* = mode vs physical.

Example (slow: it renders)::

    import localmodel as lm
    from compare.analysis import ComparisonSettings, compare_scene

    comparison = compare_scene(lm.load_scene("seed-example-2"), ComparisonSettings(tiers=("exact",)))
    comparison.equal_quality        # the cheapest level per mode reaching mean ΔE00 ≤ 1 and ≤ 2.3
"""

from __future__ import annotations

import json
import math
import os
import time
from collections.abc import Callable, Iterable, Iterator, Sequence
from importlib import resources

import numpy as np
from tqdm.auto import tqdm

import localmodel as lm
from localmodel import lod
from reference import Reference, decompose, part_masks
from reference import render as render_reference
from reference.decomposition import LUMINANCE
from reference.scene_file import is_file_scene

from .comparison import ComparisonSettings, SceneComparison
from .metrics import (METRICS, compared_mask, error_maps, finite_pixels, metrics, metrics_and_maps, pixel_errors,
                      silhouette)
from .rows import coarse_level, crossover, debiased_rmse, equal_quality, pareto_front
from .stability import stability, stability_table
from .timing import environment, first_shade, opengl_status, time_modes, time_opengl_rows
from .work import work_counts

__all__ = [
    "ComparisonSettings", "SceneComparison", "TESSELLATION", "ROW_ERRORS", "MIN_CONVERGED_SPP",
    "tessellated_objects", "level_kind", "level_name", "with_tessellation", "with_level", "default_levels", "scene_level",
    "tessellation_level", "evaluate_modes", "time_rows",
    "tessellation_sweep", "parameter_sweep", "parse_range", "parse_sweep",
    "highlight_mask", "model_error", "path_tracer_curve", "scene_text", "compare_scene",
]

TESSELLATION = {"sphere": ("slices", "stacks"), "torus": ("sides", "rings"), "teapot": ("grid",),
                "disk": ("slices", "loops"), "cylinder": ("slices", "stacks"), "rectangle": ("divisions",),
                "cube": ("divisions",)}
"""The fields a tessellation level sets, per shape (GLUT's and GLU's parameterisation; the
teapot's ``grid`` is freeglut's grid per Bézier patch). A cube is refined only when it has
``divisions`` (GLUT's cube has none; Mitsuba scenes' cubes do)."""

_LEAST = {"slices": 3, "stacks": 2, "sides": 3, "rings": 3, "grid": 2, "loops": 1, "divisions": 1}
"""The smallest value of each tessellation field (a level below it sets it to this)."""

ROW_ERRORS = (*(m.name for m in METRICS.values() if m.scalar), "max_error_pixel", "pixels", "noise_rmse",
              "significant", "significant_share")
"""The keys of :func:`compare.metrics.metrics` a row carries."""

MIN_CONVERGED_SPP = 256
"""The physical reference gets at least this many spp, so that the path tracer's own curve
(up to a quarter of it) is measured against something better converged than itself."""


# ---- Tessellation ---------------------------------------------------------------------------

def tessellated_objects(scene: lm.Scene) -> list[int]:
    """Indices of the lit spheres, tori and teapots: the objects a tessellation sweep
    refines (unlit markers keep their own tessellation)."""
    return [k for k, o in enumerate(scene.objects) if o.lit and o.shape in TESSELLATION
            and (o.shape != "cube" or "divisions" in dict(o.params))]


def level_kind(scene: lm.Scene) -> str | None:
    """What a sweep's level is for this scene: ``"tessellation"`` (slices = stacks, sides
    = rings, the teapot's grid) when it has lit GLUT solids, else ``"detail"`` (the
    triangle count of its lit meshes, simplified by :mod:`localmodel.lod`), else None."""
    if tessellated_objects(scene):
        return "tessellation"
    return "detail" if lod.detail_objects(scene) else None


def level_name(scene: lm.Scene) -> str | None:
    """What the scene's levels count: ``"slices = stacks"``, ``"sides = rings"``,
    ``"grid"`` (a teapot's, per Bézier patch), several of them joined by ", ", or
    ``"triangles"`` (meshes); None when there is nothing to refine."""
    names = {"sphere": "slices = stacks", "torus": "sides = rings", "teapot": "grid", "disk": "slices = loops",
             "cylinder": "slices = stacks", "rectangle": "divisions", "cube": "divisions"}
    kinds = [names[scene.objects[k].shape] for k in tessellated_objects(scene)]
    if kinds:
        return ", ".join(dict.fromkeys(kinds))
    return "triangles" if lod.detail_objects(scene) else None


def with_tessellation(scene: lm.Scene, level: int) -> lm.Scene:
    """The scene with every lit sphere, torus and teapot tessellated at ``level``.

    A field given as ``"$name"`` is changed through its parameter, so parameters shared by
    several objects stay shared.
    """
    doc = scene.document
    params = dict(scene.parameters)
    for k in tessellated_objects(scene):
        obj = doc["objects"][k]
        for key in TESSELLATION[scene.objects[k].shape]:
            value = obj.get(key)
            value_at = max(int(level), _LEAST[key])
            if isinstance(value, str) and value.startswith("$"):
                params[value[1:]] = float(value_at)
            else:
                obj[key] = value_at
    return scene.edited(doc, **params)


def with_level(scene: lm.Scene, level: int) -> lm.Scene:
    """The scene at a sweep's ``level`` (:func:`level_kind`): tessellated, or its lit
    meshes simplified to ``level`` triangles in all, shared in proportion to their own
    counts (:func:`localmodel.lod.with_detail`)."""
    if level_kind(scene) != "detail":
        return with_tessellation(scene, level)
    ks = lod.detail_objects(scene)
    full = {k: len(scene.objects[k].mesh_data.faces) for k in ks}
    total = sum(full.values())
    for k in ks:
        scene = lod.with_detail(scene, k, max(lod.MIN_TRIANGLES, int(round(level * full[k] / total))))
    return scene


def default_levels(scene: lm.Scene, quick: bool = False) -> list[int]:
    """The sweep's levels, always including the scene's own: log-spaced 4…400 for spheres,
    4…800 for tori, 3…64 for the teapot's grid; for meshes, log-spaced triangle counts
    from about 1 % of the original up to all of it (:func:`localmodel.lod.default_counts`;
    fewer for a mesh of few triangles, none for one of :data:`localmodel.lod.MIN_TRIANGLES`
    or fewer, which cannot be simplified)."""
    kind = level_kind(scene)
    if kind is None:
        return []
    if kind == "detail":
        total = sum(len(scene.objects[k].mesh_data.faces) for k in lod.detail_objects(scene))
        if total <= lod.MIN_TRIANGLES:          # too few triangles to simplify: no sweep
            return []
        counts = lod.default_counts(total, levels=5 if quick else 9)
        return sorted(set(counts) | {scene_level(scene)})
    shapes = {scene.objects[k].shape for k in tessellated_objects(scene)}
    low, top = (3, 64) if shapes == {"teapot"} else (4, 800 if "torus" in shapes else 400)
    if shapes & {"rectangle", "cube"}:     # divisions² quads per face: a flat face needs few
        low, top = 1, 64
    levels = {int(round(x)) for x in np.geomspace(low, top, 6 if quick else 11)}
    levels.add(scene_level(scene))
    return sorted(levels)


def scene_level(scene: lm.Scene) -> int | None:
    """The scene's own level: the first lit GLUT solid's slices (sides, grid), or the
    triangle count of its lit meshes; None without either."""
    ks = tessellated_objects(scene)
    if ks:
        p = dict(scene.objects[ks[0]].params)
        return int(p[TESSELLATION[scene.objects[ks[0]].shape][0]])
    meshes = lod.detail_objects(scene)
    return sum(lod.detail(scene, k) for k in meshes) if meshes else None


tessellation_level = scene_level


# ---- Evaluating modes ---------------------------------------------------------------------

def _errors(m: dict) -> dict:
    """The keys of :data:`ROW_ERRORS` of a :func:`compare.metrics.metrics` result."""
    return {k: m[k] for k in ROW_ERRORS if k in m}


def evaluate_modes(scene: lm.Scene, reference: Reference, modes: Sequence[str] = lm.MODES,
                   precision: str = "float32", samples: int = 1, runs: int | None = None,
                   regions: dict | None = None, keep_images: bool = False, flip: bool = True,
                   opengl: bool = False, timed: bool = True):
    """Render, time and measure each mode against ``reference``.

    Each row has the mode's work counts (:func:`compare.work.work_counts`), its first run,
    its time (:func:`compare.timing.time_modes`: kernel, host and whole-call ms with their
    intervals, the modes measured interleaved; ``runs`` fixes the number of warm calls
    instead of repeating to the target) and, with ``opengl``, the same configuration's time
    in real OpenGL (:func:`compare.timing.time_opengl_rows`, where a context exists).
    ``timed=False`` leaves the time out and returns the configurations in ``extras`` so
    that a sweep times all its levels together (:func:`time_rows`).
    ``regions``: optional named (H, W) masks (e.g. ``{"highlight": mask}``); each adds
    ``<name>_rmse``, ``<name>_de2000_mean`` and ``<name>_pixels`` over that region. Returns
    ``(rows, extras)``; with ``keep_images``, ``extras`` holds ``images`` (mode → (H, W, 3)
    linear image), ``maps`` (mode → its error maps, :func:`compare.metrics.error_maps`,
    computed with the row's metrics: each per-pixel error once), ``mask`` (the compared
    pixels) and ``coverage`` (the local model's).
    ``flip=False`` skips FLIP and SSIM (the slowest metrics; sweeps).
    """
    vis = lm.visibility(scene, samples)
    ref = reference
    mask = compared_mask(vis.coverage, ref.coverage, ref.image, vis.objects, ref.objects)
    sil = silhouette(vis.coverage, ref.coverage, vis.objects, ref.objects)
    clamped = scene.options.clamp
    rows, images, maps, configs = [], {}, {}, []
    for mode in modes:
        first, colour = first_shade(scene, vis, mode, precision)
        img = lm.resolve(vis, colour)
        if keep_images:
            m, maps[mode] = metrics_and_maps(img, ref.image, ref.variance, mask, clamped=clamped, flip=flip, ssim=flip,
                                             regions=regions or {})
        else:
            m = metrics(img, ref.image, ref.variance, mask, clamped=clamped, flip=flip, ssim=flip, regions=regions or {})
        row = {"scene": scene.name, "mode": mode, "level": scene_level(scene),
               "reference": ref.tier, "precision": precision, "samples": samples,
               **work_counts(scene, vis, mode, precision), "first_s": first, **_errors(m),
               "silhouette_pixels": sil["mismatch_pixels"], "silhouette_share": sil["mismatch_share"],
               "object_edge_pixels": sil["object_mismatch_pixels"]}
        for name, rm in m["regions"].items():
            if rm is not None:
                row[f"{name}_rmse"], row[f"{name}_de2000_mean"] = rm["rmse"], rm["de2000_mean"]
                row[f"{name}_pixels"] = rm["pixels"]
        rows.append(row)
        configs.append((scene, vis, mode))
        if keep_images:
            images[mode] = img
    extras = {"images": images, "maps": maps, "mask": mask, "coverage": vis.coverage} if keep_images else {}
    if timed:
        time_rows(rows, configs, precision, runs, opengl)
    else:
        extras["configs"] = configs
    return rows, extras


def time_rows(rows: Sequence[dict], configs: Sequence[tuple], precision: str = "float32", runs: int | None = None,
              opengl: bool = False) -> None:
    """Add to each row the time of its configuration ``(scene, vis, mode)``, all measured
    together, interleaved (:func:`compare.timing.time_modes`), and with ``opengl`` its
    time in real OpenGL (:func:`compare.timing.time_opengl_rows`: more frames where the
    time decides the front of error against OpenGL's time)."""
    for row, timing in zip(rows, time_modes(configs, precision, runs)):
        row.update(timing)
    if opengl:
        time_opengl_rows(rows, configs)


def _sweep(points: Iterable[tuple[lm.Scene, Reference, dict]], modes: Sequence[str], precision: str,
           runs: int | None, opengl: bool, progress: Callable[[int], object] | None, **kw) -> list[dict]:
    """Every mode at every point ``(scene, reference, fields)`` (``fields`` added to its
    rows), without FLIP and SSIM (they would dominate a sweep's time); all configurations
    timed together at the end, interleaved, so that they compare (:func:`time_rows`)."""
    rows, configs = [], []
    for scene, reference, fields in points:
        point_rows, extras = evaluate_modes(scene, reference, modes, flip=False, precision=precision, timed=False,
                                            **kw)
        for r in point_rows:
            r.update(fields)
        rows += point_rows
        configs += extras["configs"]
        if progress:
            progress(1)
    time_rows(rows, configs, precision, runs, opengl)
    return rows


def tessellation_sweep(scene: lm.Scene, levels: Iterable[int] | None = None, modes: Sequence[str] = lm.MODES,
                       reference: Reference | None = None, regions: dict | None = None,
                       progress: Callable[[int], object] | None = None, precision: str = "float32",
                       runs: int | None = None, opengl: bool = False, **kw) -> list[dict]:
    """Every mode at every level (:func:`with_level`: a tessellation, or a mesh's triangle
    count) against one reference (default: exact), without FLIP and SSIM. All
    configurations are timed together at the end, interleaved, so that they compare
    (:func:`time_rows`).

    The references do not depend on the level (the exact tier uses the true surfaces, or
    the finest mesh), so one reference serves every level. ``progress``: an optional
    callable taking the number of steps done (e.g. a tqdm's ``update``).
    """
    reference = reference or render_reference(scene, "exact")
    levels = levels if levels is not None else default_levels(scene)
    return _sweep(((with_level(scene, level), reference, {}) for level in levels), modes, precision, runs, opengl,
                  progress, regions=regions, **kw)


def parameter_sweep(scene: lm.Scene, name: str, values: Iterable[float], modes: Sequence[str] = lm.MODES,
                    tier: str = "exact", progress: Callable[[int], object] | None = None, precision: str = "float32",
                    runs: int | None = None, opengl: bool = False, **kw) -> list[dict]:
    """Every mode at every value of a scene ``$parameter``, each against its own reference
    (the ``tier`` of the scene at that value); the rows carry ``parameter`` and ``value``.
    Timed as :func:`tessellation_sweep` times."""
    if name not in scene.parameters:
        known = ", ".join(scene.parameters) or "none"
        raise lm.SceneError(scene.source, f"parameters.{name}", f"is not a parameter of this scene (it has: {known})")

    def points() -> Iterator[tuple[lm.Scene, Reference, dict]]:
        for v in values:
            s = scene.with_parameters(**{name: v})
            yield s, render_reference(s, tier, progress=False), {"parameter": name, "value": v}

    return _sweep(points(), modes, precision, runs, opengl, progress, **kw)


def parse_range(text: str) -> list[float]:
    """``"start:stop:step"`` (stop excluded, as ``range``; at most 10000 values) or
    ``"a,b,c"`` → the values. Raises ValueError with the rule."""
    try:
        if ":" in text:
            parts = [float(x) for x in text.split(":")]
            if len(parts) != 3 or parts[2] == 0 or not all(math.isfinite(p) for p in parts):
                raise ValueError
            start, stop, step = parts
            count = math.ceil((stop - start) / step - 1e-9)
            if count <= 0 or count > 10000:
                raise ValueError
            return [start + i * step for i in range(count)]
        values = [float(x) for x in text.split(",") if x.strip()]
        if not values or not all(math.isfinite(v) for v in values):
            raise ValueError
        return values
    except ValueError:
        raise ValueError(f"{text!r}: expected start:stop:step (stop excluded, nonzero step, at most 10000 "
                         "values) or a,b,c with numbers") from None


def parse_sweep(text: str) -> tuple[str, list[float]]:
    """``"name=start:stop:step"`` or ``"name=a,b,c"`` → ``(name, values)``."""
    name, sep, spec = text.partition("=")
    if not sep or not name.strip():
        raise ValueError(f"--sweep {text!r}: expected name=start:stop:step or name=a,b,c")
    try:
        return name.strip(), parse_range(spec)
    except ValueError as e:
        raise ValueError(f"--sweep {name.strip()}={e}") from None


# ---- References ---------------------------------------------------------------------------

def highlight_mask(scene: lm.Scene, exact: Reference, share: float = 0.25) -> np.ndarray:
    """(H, W) pixels where the exact specular term is at least ``share`` of its maximum:
    the exact tier minus the exact tier of the scene with every specular reflectance 0."""
    doc = scene.document
    for obj in doc["objects"]:
        for side in ("material", "back"):
            if isinstance(obj.get(side), dict):
                obj[side]["specular"] = [0.0, 0.0, 0.0]
    diffuse_only = render_reference(scene.edited(doc), "exact", samples=exact.samples)
    spec = np.nan_to_num(exact.image - diffuse_only.image).max(axis=2)
    top = spec.max()
    return spec >= share * top if top > 0 else np.zeros(spec.shape, bool)


def _regions(scene: lm.Scene, exact: Reference) -> dict[str, np.ndarray]:
    """The regions a comparison measures apart: the highlight and, on a teapot, the
    highlight at its spout and at its handle (:func:`reference.part_masks`, one more trace
    of the true surface)."""
    hl = highlight_mask(scene, exact)
    if not hl.any():
        return {}
    regions = {"highlight": hl}
    if any(o.shape == "teapot" and o.lit for o in scene.objects):
        parts = part_masks(scene, exact.samples)
        for part in ("spout", "handle"):
            if (hl & parts[part]).any():
                regions[f"{part}_highlight"] = hl & parts[part]
    return regions


def _compared(a: Reference, b: Reference) -> np.ndarray:
    return (compared_mask(a.coverage, b.coverage, a.image, a.objects, b.objects)
            & finite_pixels(b.image))


def model_error(exact: Reference, physical: Reference, clamped: bool = True) -> dict:
    """Exact vs physical over pixels both cover fully: the local model's model error
    (FLIP and SSIM left out)."""
    m = metrics(exact.image, physical.image, physical.variance, _compared(exact, physical), clamped=clamped,
                flip=False, ssim=False)
    return {**_errors(m), "reference": "physical", "mode": "exact"}


def path_tracer_curve(scene: lm.Scene, converged: Reference, spp_levels: Sequence[int] | None = None,
                      progress: Callable[[int], object] | None = None) -> list[dict]:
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
        r = render_reference(scene, "physical", spp=int(spp), seed=converged.seed + 7919 * (k + 1),
                             samples=converged.samples, progress=False)
        m = metrics(r.image, converged.image, converged.variance, mask, clamped=scene.options.clamp, flip=False,
                    ssim=False)
        rows.append({"mode": "path tracer", "spp": int(spp), "seconds": r.seconds, "frame_ms": r.seconds * 1e3,
                     **_errors(m), "rmse_debiased": debiased_rmse(m["rmse"], m.get("noise_rmse"))})
        if progress:
            progress(1)
    return rows


_COST_KEYS = {"first_s", "kernel_ms", "kernel_ms_ci", "host_ms", "host_ms_ci", "shade_ms", "shade_ms_ci", "runs",
              "capped", "launches", "frame_flops", "frame_ms", "frame_ms_ci", "opengl_ms", "opengl_ms_ci",
              "opengl_runs", "opengl_capped", "opengl_stop", "opengl_clock"}
"""Row keys of time: the modes against physics are the same configurations as against
exact, so they take these from those rows instead of being timed again."""


def _model_share(model_rmse: float, shading_rmse: float) -> float:
    """The model error's share of model² + shading² (0 when both are 0)."""
    denom = model_rmse ** 2 + shading_rmse ** 2
    return model_rmse ** 2 / denom if denom else 0.0


def _reference_summary(ref: Reference, **extra) -> dict:
    return {"tier": ref.tier, "integrator": ref.integrator, "spp": ref.spp, "samples": ref.samples,
            "seed": ref.seed, "seconds": ref.seconds, "cached": ref.cached,
            "stderr": ({k: ref.stderr.get(k) for k in ("target", "measure", "rms", "p99", "max", "capped")}
                       if ref.tier == "physical" else None),
            "mapping_why": ref.mapping.get("why") if ref.tier == "physical" else None,
            "notes": list(ref.notes), **extra}


# ---- The whole comparison -----------------------------------------------------------------

def _add_level_views(comparison: SceneComparison, extras: dict, modes: Sequence[str], level: int | None) -> None:
    """The modes' images at one level and their error maps against exact (computed with
    their metrics, :func:`evaluate_modes`)."""
    for mode in modes:
        key = f"{mode}-{'own' if level is None else level}"
        comparison.add_image(key, extras["images"][mode], kind="mode", mode=mode, level=level,
                             own=level is None)
        for kind, values in extras["maps"][mode].items():
            comparison.add_map(f"{key}:{kind}", values, image=key, against="exact", kind=kind)


def _add_decomposition(comparison: SceneComparison, scene: lm.Scene, target: float, settings: ComparisonSettings,
                       progress: bool | None) -> None:
    """Where the model error comes from (:func:`reference.decompose`, at the physical
    reference's noise target): its parts into ``comparison.model_error``, the fitted
    materials into ``comparison.materials``, each part's signed luminance (Y of linear
    sRGB) as the map ``model-part:<effect>``."""
    if is_file_scene(scene):
        comparison.model_error["decomposition_note"] = (
            "not computed: the file is its own physical truth (its BSDFs, emitters and integrator), and the chain "
            "steps from GL's equations through GL's own physical mapping")
        return
    d = decompose(scene, stderr=target, samples=settings.samples, max_spp=settings.max_spp,
                  min_spp=min(MIN_CONVERGED_SPP, settings.max_spp), progress=progress)
    d = d.with_de2000(lambda x, r, m: pixel_errors(x, r, "de2000", m))
    data = d.to_dict()
    comparison.model_error.update(data["model_error"])
    comparison.materials = data["materials"]
    for part, image in zip(d.order, d.part_images):
        luminance = np.where(d.mask, np.asarray(image) @ LUMINANCE, np.nan)
        comparison.add_map(f"model-part:{part}", luminance, image="physical", against="exact", kind="part",
                           part=part)


def _scene_summary(scene: lm.Scene) -> dict:
    o = scene.origin
    origin = {"format": o.format, "path": o.path, "chosen": list(o.chosen),
              "mapping": [dict(r) for r in o.mapping], "notes": list(o.notes)}
    return {"name": scene.name, "source": scene.source, "description": scene.document.get("description", ""),
            "parameters": dict(scene.parameters), "text": scene_text(scene), "origin": origin}


def level_limit(scene: lm.Scene, levels: Sequence[int], quick: bool) -> dict | None:
    """Why a mesh scene's own sweep has fewer levels than asked, as facts: its lit meshes'
    ``triangles``, the simplifier's ``smallest`` count, the ``levels`` swept and the number
    ``asked`` (None when the sweep is whole, or not a mesh sweep)."""
    if level_kind(scene) != "detail":
        return None
    asked = 5 if quick else 9
    if len(levels) >= asked:
        return None
    total = sum(len(scene.objects[k].mesh_data.faces) for k in lod.detail_objects(scene))
    return {"triangles": total, "smallest": lod.MIN_TRIANGLES, "levels": len(levels), "asked": asked}


def scene_text(scene: lm.Scene) -> str:
    """The scene as written (its TOML file, or its document as JSON), with its source and
    parameter values on the first line: what reproduces it."""
    src = scene.source
    path = None
    if src.startswith("builtin:"):
        path = resources.files("localmodel") / "scenes" / f"{src.split(':', 1)[1]}.toml"
    elif os.path.isfile(src) and src.lower().endswith((".toml", ".xml")):
        path = src                   # a mesh file (.ply, .obj) is shown as the scene made of it
    params = ", ".join(f"{k} = {v:g}" for k, v in scene.parameters.items())
    head = f"# {src}" + (f"; parameters: {params}" if params else "") + "\n"
    if path is not None:
        with open(path, encoding="utf-8") as f:
            return head + f.read()
    return head + json.dumps(scene.document, indent=1, default=str)


def compare_scene(scene, settings: ComparisonSettings | None = None, *,
                  progress: bool | None = None) -> SceneComparison:
    """Compute one scene's whole comparison (what ``shadecmp report`` shows).

    Steps: the exact reference and its highlight region; each mode at the scene's own
    tessellation (images, error maps with FLIP); the tessellation sweep, its Pareto fronts
    against kernel time, work and OpenGL's time, equal-quality table and a coarse level's
    images; with the physical tier, its reference (target standard error:
    ``settings.stderr``, else a quarter of the model error's RMSE from a 16-spp pilot, at
    least 0.001; at least :data:`MIN_CONVERGED_SPP` spp), the model error and its maps, the
    modes against physics (with their noise-corrected RMSE and the model error's share),
    the path tracer's curve and the crossover; the parameter sweeps; the scene's stability
    cases. Every number the report shows is stored here: :mod:`compare.report` only words
    and draws them.

    Parameters
    ----------
    scene : Scene, or what :func:`localmodel.load_scene` takes
    settings : ComparisonSettings, optional
    progress : bool, optional
        A progress bar (default: when writing to a terminal).

    Returns
    -------
    SceneComparison
    """
    settings = settings or ComparisonSettings()
    scene = scene if isinstance(scene, lm.Scene) else lm.load_scene(scene)
    t_start = time.perf_counter()
    levels = list(settings.levels) if settings.levels is not None else default_levels(scene, settings.quick)
    steps = 4 + len(levels) + (5 if settings.physical else 0) + sum(len(v) for _, v in settings.sweeps)
    bar = tqdm(total=steps, desc=f"compare {scene.name}", unit="step",
               disable=None if progress is None else not progress)
    k, clamped = settings.samples, scene.options.clamp
    try:
        # ---- Exact reference and the modes at the scene's own tessellation ----
        exact = render_reference(scene, "exact", samples=k, progress=False)
        regions = _regions(scene, exact)
        gl = settings.opengl and opengl_status()[0]
        level = scene_level(scene)
        own, extras = evaluate_modes(scene, exact, settings.modes, samples=k, regions=regions, keep_images=True,
                                     opengl=gl, timed=level not in levels)
        comparison = SceneComparison(scene=_scene_summary(scene), settings=settings, level=level, modes=own,
                                     level_name=level_name(scene) or "", references=[_reference_summary(exact)],
                                     regions=regions)
        if settings.levels is None:
            comparison.level_limit = level_limit(scene, levels, settings.quick)
        comparison.add_image("exact", exact.image, kind="reference", tier="exact")
        _add_level_views(comparison, extras, settings.modes, None)
        bar.update(2)

        # ---- Tessellation sweep ----
        if levels:
            rows = tessellation_sweep(scene, levels, settings.modes, reference=exact, regions=regions, samples=k,
                                      progress=bar.update, opengl=gl)
            for r in own:     # the scene's own level is one of the sweep's: the same configuration, timed there
                same = next((x for x in rows if x["mode"] == r["mode"] and x["level"] == r["level"]), None)
                if same is not None:
                    r.update({key: same[key] for key in same if key in _COST_KEYS and key != "first_s"})
            comparison.sweep, comparison.pareto = rows, pareto_front(rows)
            comparison.pareto_work = pareto_front(rows, cost="flops_per_frame")
            comparison.equal_quality = equal_quality(rows)
            if gl and all("opengl_ms" in r for r in rows):
                comparison.pareto_opengl = pareto_front(rows, cost="opengl_ms")
            comparison.coarse_level = coarse_level(rows, level)
            if comparison.coarse_level is not None:
                _, cx = evaluate_modes(with_level(scene, comparison.coarse_level), exact, settings.modes,
                                       samples=k, keep_images=True, flip=False, timed=False)
                _add_level_views(comparison, cx, settings.modes, comparison.coarse_level)
        bar.update(1)

        # ---- Physics ----
        if settings.physical:
            if settings.stderr:
                target, why = settings.stderr, "as asked"
            else:
                pilot = render_reference(scene, "physical", spp=16, samples=k, progress=False)
                target = max(1e-3, model_error(exact, pilot, clamped)["rmse"] / 4)
                why = "a quarter of the model error's RMSE (16-spp pilot), at least 0.001"
            phys = render_reference(scene, "physical", stderr=target, max_spp=settings.max_spp,
                                    min_spp=min(MIN_CONVERGED_SPP, settings.max_spp), samples=k,
                                    progress=progress)
            comparison.references.append(_reference_summary(phys, target=target, target_why=why))
            comparison.add_image("physical", phys.image, kind="reference", tier="physical")
            comparison.variances["physical"] = phys.variance
            bar.update(1)
            comparison.model_error = model_error(exact, phys, clamped)
            totals, _ = evaluate_modes(scene, phys, settings.modes, samples=k, flip=False, runs=1)
            model = comparison.model_error["rmse"]
            comparison.totals = [{**t, **{key: o[key] for key in o if key in _COST_KEYS},
                                  "rmse_debiased": debiased_rmse(t["rmse"], t.get("noise_rmse")),
                                  "model_share": _model_share(model, o["rmse"])} for t, o in zip(totals, own)]
            for kind, values in error_maps(exact.image, phys.image, _compared(exact, phys), clamped=clamped,
                                           flip=False).items():
                comparison.add_map(f"model:{kind}", values, image="exact", against="physical", kind=kind)
            bar.update(1)
            comparison.path_tracer = path_tracer_curve(scene, phys)
            comparison.crossover = crossover(comparison.path_tracer, comparison.totals)
            bar.update(2)
            if settings.decompose:
                _add_decomposition(comparison, scene, target, settings, progress)
            bar.update(1)

        # ---- Parameter sweeps ----
        for name, values in settings.sweeps:
            rows = parameter_sweep(scene, name, values, settings.modes, samples=k, progress=bar.update)
            comparison.parameter_sweeps.append({"name": name, "values": list(values), "rows": rows})

        # ---- Stability of the scene's own cases ----
        comparison.stability = stability_table(stability(scene))
        comparison.environment = environment()
        comparison.seconds = time.perf_counter() - t_start
        bar.update(1)
        return comparison
    finally:
        bar.close()
