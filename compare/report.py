"""``shadecmp report``: one folder per scene with the comparison a paper's supplement needs.

:func:`report_scene` runs the steps of :mod:`compare.study` for one scene and writes
``DIR/index.html`` with its images, error maps, tables and plots; :func:`report_scenes`
does several and adds an index page. A report is built in a temporary folder beside its
destination and renamed into place at the end, so an interrupted run leaves the previous
report (or none), never a broken one.
"""

from __future__ import annotations

import json
import math
import os
import shlex
import shutil
import sys
import tempfile
import time
from collections.abc import Sequence

import numpy as np

import localmodel as lm
import reference as ref_mod

from . import html, plots, stability, study
from .metrics import error_maps, write_error_map
from .timing import environment

__all__ = ["report_scene", "report_scenes", "ReportSettings", "DEFAULT_TIERS"]

DEFAULT_TIERS = ("exact", "physical")

MODE_LABELS = {"flat": "Flat", "gouraud": "Gouraud", "phong": "Phong"}

MIN_CONVERGED_SPP = 256
"""The physical reference gets at least this many spp, so that the path tracer's own curve
(up to a quarter of it) is measured against something better converged than itself."""


class ReportSettings:
    """What a report computes. ``levels`` None: :func:`compare.study.default_levels`."""

    def __init__(self, tiers: Sequence[str] = DEFAULT_TIERS, modes: Sequence[str] = lm.MODES,
                 levels: Sequence[int] | None = None, sweeps: Sequence[tuple[str, list[float]]] = (),
                 quick: bool = False, stderr: float | None = None, max_spp: int = ref_mod.DEFAULT_MAX_SPP,
                 samples: int = 1, progress: bool | None = None, command: str | None = None):
        for t in tiers:
            if t not in ref_mod.TIERS:
                raise ValueError(f"unknown tier {t!r} (choose from {', '.join(ref_mod.TIERS)})")
        if "exact" not in tiers:
            raise ValueError("the exact tier is always needed: it is the shading error's reference")
        for m in modes:
            if m not in lm.MODES:
                raise ValueError(f"unknown mode {m!r} (choose from {', '.join(lm.MODES)})")
        self.tiers, self.modes, self.levels, self.sweeps = tuple(tiers), tuple(modes), levels, tuple(sweeps)
        self.quick, self.stderr, self.max_spp, self.samples = quick, stderr, max_spp, samples
        self.progress = progress
        self.command = command or "shadecmp " + " ".join(shlex.quote(a) for a in sys.argv[1:])


def _fmt(x, digits=3):
    if x is None:
        return "–"
    if isinstance(x, float):
        if math.isinf(x):
            return "∞"
        if x == 0:
            return "0"
        if abs(x) < 1e-3 or abs(x) >= 1e5:
            return f"{x:.{digits - 1}e}"
        return f"{x:.{digits}g}"
    return x


def _scene_text(scene: lm.Scene) -> str:
    src = scene.source
    path = None
    if src.startswith("builtin:"):
        from importlib import resources

        path = resources.files("localmodel") / "scenes" / f"{src.split(':', 1)[1]}.toml"
    elif os.path.isfile(src):
        path = src
    params = ", ".join(f"{k} = {v:g}" for k, v in scene.parameters.items())
    head = f"# {src}" + (f"; parameters: {params}" if params else "") + "\n"
    if path is not None:
        return head + open(path, encoding="utf-8").read()
    return head + json.dumps(scene.document, indent=1)


def _relative_map(folder, name, values, title, label, **kw):
    os.makedirs(os.path.join(folder, "maps"), exist_ok=True)
    write_error_map(os.path.join(folder, "maps", name), values, title=title, label=label, **kw)
    return f"maps/{name}"


def _mode_table(rows, title, regions=("highlight",), note=""):
    cols = ["mode", "level", "triangles", "shade ms (warm)", "first run s", "frame ms", "setup s", "RMSE", "mean ΔE00",
            "p95 ΔE00", "share ΔE00 > 2.3", "FLIP", "SSIM", "silhouette px", "object edge px"]
    extra = [f"{r} ΔE00" for r in regions if any(f"{r}_de2000_mean" in x for x in rows)]
    cols += extra
    out = []
    for r in rows:
        out.append([MODE_LABELS.get(r["mode"], r["mode"]), r.get("level"), r.get("triangles"), r["shade_ms"],
                    r["first_s"], r["frame_ms"], r["setup_s"], r["rmse"], r["de2000_mean"],
                    r["de2000_p95"], r["de2000_above_jnd"], r["flip_mean"], r["ssim"],
                    r["silhouette_pixels"], r["object_edge_pixels"]]
                   + [r.get(f"{x.split()[0]}_de2000_mean") for x in extra])
    best = {3: "min", 5: "min", 7: "min", 8: "min", 9: "min", 10: "min", 11: "min", 12: "max"}
    for k in range(len(extra)):
        best[15 + k] = "min"
    return {"title": title, "columns": cols, "rows": out, "best": best, "note": note}


def _highlight_sentence(own, sweep):
    """Where Gouraud fails at the highlight and how both converge, from the sweep."""
    by = {r["mode"]: r for r in own}
    if not ("gouraud" in by and "phong" in by and "highlight_de2000_mean" in by["gouraud"]):
        return []
    out = []
    levels = sorted({r["level"] for r in sweep if "highlight_de2000_mean" in r})
    hl = {(r["mode"], r["level"]): r["highlight_de2000_mean"] for r in sweep if "highlight_de2000_mean" in r}
    g, p = by["gouraud"]["highlight_de2000_mean"], by["phong"]["highlight_de2000_mean"]
    level = by["gouraud"].get("level")
    at = f" at the scene's {level}×{level}" if level else ""
    text = f"At the specular highlight{at} Gouraud's mean ΔE00 is {_fmt(g)} against Phong's {_fmt(p)}"
    if levels:
        worse = [n for n in levels if hl.get(("gouraud", n), 0) > hl.get(("phong", n), 0)]
        fails = [n for n in levels if hl.get(("gouraud", n), 0) > 2.3]
        text += (f"; Gouraud's exceeds Phong's at {len(worse)} of the {len(levels)} levels tried"
                 + (f" and is above one JND (2.3) up to {max(fails)}×{max(fails)}" if fails else
                    " and never exceeds one JND (2.3)"))
        p_fails = [n for n in levels if hl.get(("phong", n), 0) > 2.3]
        text += (f", Phong's up to {max(p_fails)}×{max(p_fails)}" if p_fails else ", Phong's never")
    out.append(text + ".")
    if levels and len(levels) > 1:
        lo, hi = levels[0], levels[-1]
        bits = [f"{MODE_LABELS[m]} from {_fmt(_get(sweep, m, lo))} ({lo}×{lo}) to {_fmt(_get(sweep, m, hi))} "
                f"({hi}×{hi})" for m in by if _get(sweep, m, lo) is not None]
        out.append("Convergence with tessellation (mean ΔE00 vs exact): " + "; ".join(bits) + ".")
    return out


def _get(rows, mode, level, key="de2000_mean"):
    for r in rows:
        if r["mode"] == mode and r["level"] == level:
            return r[key]
    return None


def _summary(scene, own, eq, sweep, model=None, totals=None, cross=None, phys=None):
    s = []
    by = {r["mode"]: r for r in own}
    ranked = sorted(own, key=lambda r: r["de2000_mean"])
    level = own[0].get("level")
    at = f" at the scene's tessellation ({level}×{level})" if level else ""
    s.append(f"Shading error{at}: " + ", ".join(
        f"{MODE_LABELS[r['mode']]} mean ΔE00 {_fmt(r['de2000_mean'])} in {_fmt(r['shade_ms'])} ms"
        for r in ranked) + f"; {MODE_LABELS[ranked[0]['mode']]} is the most accurate.")
    cheapest = {}
    for e in eq:
        if e["threshold"] == 1.0 and e["shade_ms"] is not None:
            cheapest[e["mode"]] = e
    if cheapest:
        win = min(cheapest.values(), key=lambda e: e["shade_ms"])
        s.append(f"Per ms: the cheapest configuration reaching mean ΔE00 ≤ 1 is {MODE_LABELS[win['mode']]} at "
                 f"{win['level']}×{win['level']} ({_fmt(win['shade_ms'])} ms warm)"
                 + "".join(f"; {MODE_LABELS[m]} needs {e['level']}×{e['level']} ({_fmt(e['shade_ms'])} ms)"
                           for m, e in cheapest.items() if m != win["mode"])
                 + "".join(f"; {MODE_LABELS[m]} never does in the levels tried" for m in by
                           if m not in cheapest) + ".")
    s += _highlight_sentence(own, sweep)
    if model is not None and totals:
        shares = []
        for t, o in zip(totals, own):
            denom = model["rmse"] ** 2 + o["rmse"] ** 2
            shares.append(f"{MODE_LABELS[t['mode']]} {_fmt(100 * model['rmse'] ** 2 / denom if denom else 0.0, 3)} %")
        s.append(f"Model error (exact local model vs physics, {phys.integrator}): RMSE {_fmt(model['rmse'])}, "
                 f"mean ΔE00 {_fmt(model['de2000_mean'])}; its share of model² + shading² per mode: "
                 + ", ".join(shares) + ".")
    if cross:
        bits = []
        for c in cross:
            if c["crossover_s"] is None:
                bits.append(f"{MODE_LABELS[c['mode']]}: not within the spp tried")
            elif c.get("at_first_point"):
                bits.append(f"{MODE_LABELS[c['mode']]}: already at its cheapest point ({_fmt(c['crossover_s'])} s, "
                            f"{_fmt(c['time_ratio'])}× the mode's frame time)")
            else:
                bits.append(f"{MODE_LABELS[c['mode']]}: after {_fmt(c['crossover_s'])} s "
                            f"({_fmt(c['time_ratio'])}× its frame time)")
        s.append("Equal time against physics, where the path tracer becomes more accurate than each mode: "
                 + "; ".join(bits) + ".")
    return s


def report_scene(scene, out_dir: str, settings: ReportSettings | None = None) -> dict:
    """Compute and write one scene's report into ``out_dir`` (replaced atomically).

    Returns an index entry: ``{"name", "path", "summary", "thumbnail", "seconds"}``.
    """
    from tqdm.auto import tqdm

    settings = settings or ReportSettings()
    scene = scene if isinstance(scene, lm.Scene) else lm.load_scene(scene)
    t_start = time.perf_counter()
    parent = os.path.dirname(os.path.abspath(out_dir)) or "."
    os.makedirs(parent, exist_ok=True)
    tmp = tempfile.mkdtemp(prefix=f".{os.path.basename(out_dir)}.partial-", dir=parent)
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o777 & ~umask)    # mkdtemp's 0700 would outlive the rename
    levels = list(settings.levels) if settings.levels is not None else study.default_levels(scene, settings.quick)
    physical = "physical" in settings.tiers
    steps = 4 + len(levels) + (4 if physical else 0) + sum(len(v) for _, v in settings.sweeps)
    bar = tqdm(total=steps, desc=f"report {scene.name}", unit="step",
               disable=None if settings.progress is None else not settings.progress)
    try:
        rep = {"title": f"shadecmp: {scene.name}", "subtitle": scene.document.get("description", ""),
               "images": [], "error_maps": [], "tables": [], "plots": [], "references": []}
        exact = ref_mod.render(scene, "exact", samples=settings.samples, progress=False)
        rep["references"].append(_ref_entry(exact))
        hl = study.highlight_mask(scene, exact)
        regions = {"highlight": hl} if hl.any() else {}
        bar.update(1)

        own, extras = study.evaluate_modes(scene, exact, settings.modes, samples=settings.samples,
                                           regions=regions, keep_images=True)
        rep["images"].append({"key": "exact", "label": "Exact (true surface)", "linear": exact.image})
        level = study.tessellation_level(scene)
        suffix = f" {level}×{level}" if level else ""
        _add_views(rep, tmp, extras, exact, settings.modes, suffix, scene.options.clamp, flip_maps=True)
        rep["tables"].append(_mode_table(own, "Shading error against the exact tier, at the scene's tessellation",
                                         note="Time: warm shading (median of 5, synchronised); first run includes "
                                              "tracing and compiling (or Dr.Jit's kernel cache); frame = ray casting "
                                              "+ warm shading with the acceleration structure kept (as GL keeps its "
                                              "vertex buffers); setup = eye-space transform + its build. Highlight: pixels where the exact specular term is "
                                              "≥ 25 % of its maximum. Silhouette pixels are counted apart."))
        bar.update(1)

        rows = []
        if levels:
            rows = study.tessellation_sweep(scene, levels, settings.modes, reference=exact, regions=regions,
                                            samples=settings.samples, progress=bar.update)
            front = study.pareto_front(rows)
            eq = study.equal_quality(rows)
            coarse = _coarse_level(rows, level)
            if coarse is not None:
                _, cx = study.evaluate_modes(study.with_tessellation(scene, coarse), exact, settings.modes,
                                             samples=settings.samples, keep_images=True, flip=False, runs=1)
                _add_views(rep, tmp, cx, exact, settings.modes, f" {coarse}×{coarse}", scene.options.clamp,
                           flip_maps=False)
            rep["plots"].append({"title": "Shading error against tessellation",
                                 "file": plots.error_vs_tessellation(rows, os.path.join(tmp, "tessellation.png"),
                                                                     "de2000_mean", "mean ΔE00 vs exact")})
            if regions:
                rep["plots"].append({"title": "At the highlight",
                                     "file": plots.error_vs_tessellation(rows, os.path.join(tmp, "highlight.png"),
                                                                         "highlight_de2000_mean",
                                                                         "mean ΔE00 at the highlight")})
            rep["plots"].append({"title": "Shading error against time, with the Pareto front",
                                 "file": plots.error_vs_time(rows, os.path.join(tmp, "time.png"), "de2000_mean",
                                                             front=front, title="labels: tessellation level")})
            for p in rep["plots"]:
                p["file"] = os.path.basename(p["file"])
            rep["tables"].append({"title": "Equal quality: the cheapest configuration reaching a mean ΔE00",
                                  "columns": ["mode", "ΔE00 at most", "level", "triangles", "shade ms", "mean ΔE00"],
                                  "rows": [[MODE_LABELS[e["mode"]], e["threshold"], e["level"] or "not reached",
                                            e["triangles"], e["shade_ms"], e["value"]] for e in eq],
                                  "best": {4: "min"}})
            rep["tables"].append(_mode_table(rows, "Tessellation sweep against the exact tier"))
            rep["tables"][-1]["best"] = {}
        else:
            eq = []
        bar.update(1)

        model = totals = cross = phys = None
        if physical:
            if settings.stderr:
                target, why = settings.stderr, "as asked"
            else:
                # A quarter of the smallest error reported against physics: the model error,
                # estimated from a 16-spp pilot.
                pilot = ref_mod.render(scene, "physical", spp=16, samples=settings.samples, progress=False)
                target = max(1e-3, study.model_error(exact, pilot, scene.options.clamp)["rmse"] / 4)
                why = "a quarter of the model error's RMSE (16-spp pilot), at least 0.001"
            phys = ref_mod.render(scene, "physical", stderr=target, max_spp=settings.max_spp,
                                  min_spp=min(MIN_CONVERGED_SPP, settings.max_spp), samples=settings.samples,
                                  progress=settings.progress)
            phys_target_note = f"standard error target {_fmt(target)} RMS: {why}"
            rep["references"].append(_ref_entry(phys))
            rep["references"][-1]["notes"].insert(0, phys_target_note)
            rep["images"].insert(1, {"key": "physical", "label": "Physical (Mitsuba)", "linear": phys.image})
            bar.update(1)
            model = study.model_error(exact, phys, scene.options.clamp)
            totals, _ = study.evaluate_modes(scene, phys, settings.modes, samples=settings.samples, flip=False)
            mm = error_maps(exact.image, phys.image, _compared(exact, phys), clamped=scene.options.clamp, flip=False)
            rep["error_maps"].append({"label": "Model error: exact vs physical, ΔE00",
                                      "file": _relative_map(tmp, "model-de2000.png", mm["de2000"],
                                                            title="exact vs physical", label="ΔE00", vmin=0)})
            rep["error_maps"].append({"label": "Model error: signed relative error of luminance",
                                      "file": _relative_map(tmp, "model-relative.png", mm["relative"],
                                                            title="exact vs physical",
                                                            label="(Y − Y_phys) / (|Y_phys| + 0.01)",
                                                            symmetric=True, cmap="coolwarm")})
            bar.update(1)
            curve = study.path_tracer_curve(scene, phys)
            cross = study.crossover(curve, totals)
            bar.update(1)
            rep["plots"].append({"title": "Equal time against physics",
                                 "file": os.path.basename(plots.error_vs_time(
                                     [{**r, "rmse_debiased": study.debiased_rmse(r["rmse"], r.get("noise_rmse"))}
                                      for r in totals],
                                     os.path.join(tmp, "equal-time.png"), "rmse_debiased", cost="frame_ms",
                                     curve=curve, title="error against the converged physical reference "
                                                        "(its noise removed); labels: spp",
                                     xlabel="time per frame (ms)")),
                                 "caption": "Local modes: their frame time (ray casting + warm shading) and total "
                                            "error; path tracer: its own error at increasing spp, each an "
                                            "independent render, timed end to end."})
            rep["tables"].append({
                "title": "Error split against physics: shading (vs exact) + model (exact vs physical) = total",
                "columns": ["mode", "shading RMSE", "model RMSE", "total RMSE", "total mean ΔE00",
                            "total significant", "path tracer equal-error time s", "× frame time"],
                "rows": [[MODE_LABELS[t["mode"]], o["rmse"], model["rmse"], t["rmse"],
                          t["de2000_mean"], "yes" if t["significant"] else "no (below 3σ)",
                          c["crossover_s"], c["time_ratio"]]
                         for t, o, c in zip(totals, own, cross)],
                "best": {3: "min", 4: "min"},
                "note": f"Physical reference: {phys.integrator} ({phys.mapping['why']}); standard error "
                        f"{_fmt(phys.stderr['rms'])} RMS over lit pixels at {phys.spp} spp."})
            rep["tables"].append({"title": "Path tracer against the converged physical reference",
                                  "columns": ["spp", "seconds", "RMSE", "RMSE (noise removed)", "mean ΔE00"],
                                  "rows": [[c["spp"], c["seconds"], c["rmse"], c["rmse_debiased"],
                                            c["de2000_mean"]] for c in curve]})
            bar.update(1)

        for name, values in settings.sweeps:
            srows = study.parameter_sweep(scene, name, values, settings.modes, samples=settings.samples,
                                          progress=bar.update)
            fname = f"sweep-{name}.png"
            plots.parameter_plot(srows, os.path.join(tmp, fname), "de2000_mean", f"mean ΔE00 vs exact per {name}")
            rep["plots"].append({"title": f"Sweep of ${name}", "file": fname})
            rep["tables"].append({"title": f"Sweep of ${name} (against the exact tier at each value)",
                                  "columns": [name, "mode", "mean ΔE00", "RMSE", "shade ms"],
                                  "rows": [[r["value"], MODE_LABELS[r["mode"]], r["de2000_mean"],
                                            r["rmse"], r["shade_ms"]] for r in srows]})

        st_rows = stability.stability(scene)
        st = stability.stability_table(st_rows)
        sm = st["summary"]
        rep["tables"].append({
            "title": "Numerical stability: float32 and float64 against an independent extended-precision evaluation",
            "columns": st["columns"], "rows": st["rows"],
            "note": f"{sm['ok']} ok, {sm['precision loss']} precision loss, {sm['undefined (documented)']} undefined "
                    f"(documented), {sm['fail']} fail; every case finite: {'yes' if sm['all_finite'] else 'NO'}; "
                    f"float32's largest relative error over the ok cases {_fmt(sm['float32_max_rel_err_ok_rows'])} "
                    f"(bound {sm['float32_bound']:g}). `shadecmp stability` runs the full battery of stiff cases."})
        worst = [[w["case"], w["verdict"], json.dumps(p, default=_json_default)[:300]]
                 for w in st["worst"] for p in w["points"][:5]]
        if worst:
            rep["tables"].append({"title": "Numerical stability: the worst points of the cases that are not ok",
                                  "columns": ["case", "verdict", "point (eye space V, n; float32, float64, reference)"],
                                  "rows": worst})
        bar.update(1)
        rep["summary"] = _summary(scene, own, eq, rows, model, totals, cross, phys)
        rep["reproduce"] = {"command": settings.command, "scene_text": _scene_text(scene)}
        rep["environment"] = environment()
        data = {"scene": scene.name, "own": own, "sweep": rows, "equal_quality": eq, "model_error": model,
                "totals": totals, "crossover": cross, "environment": rep["environment"],
                "references": rep["references"]}
        with open(os.path.join(tmp, "results.json"), "w") as f:
            json.dump(_plain(data), f, indent=1, allow_nan=False, default=_json_default)
        html.write_report(tmp, rep)
        _replace_dir(tmp, out_dir)
        tmp = None
    finally:
        bar.close()
        if tmp is not None:
            shutil.rmtree(tmp, ignore_errors=True)
    return {"name": scene.name, "path": os.path.join(os.path.basename(out_dir), "index.html"),
            "summary": rep["summary"][0] if rep["summary"] else "", "seconds": time.perf_counter() - t_start,
            "thumbnail": os.path.join(os.path.basename(out_dir), "images", "exact.png")}


def _coarse_level(rows, own_level):
    """The level whose images teach most: the finest where Gouraud still fails at the
    highlight (mean ΔE00 > 2.3 there), else the level nearest 16; never the scene's own."""
    levels = sorted({r["level"] for r in rows if r["level"] != own_level})
    if not levels:
        return None
    fails = [r["level"] for r in rows if r["mode"] == "gouraud" and r["level"] != own_level
             and (r.get("highlight_de2000_mean") or 0) > 2.3]
    return max(fails) if fails else min(levels, key=lambda n: abs(math.log(n / 16)))


def _add_views(rep, folder, extras, exact, modes, suffix, clamped, flip_maps):
    """The modes' images for the viewer and their error maps against exact, one colour
    scale per kind of map for all modes of this level (so that they compare)."""
    images = extras["images"]
    maps = {m: error_maps(images[m], exact.image, extras["mask"], clamped=clamped, flip=flip_maps) for m in modes}

    def top(kind, q=99.5, floor=1e-6):
        vals = np.concatenate([np.abs(mp[kind][np.isfinite(mp[kind])]) for mp in maps.values()])
        return max(float(np.percentile(vals, q)), floor) if vals.size else 1.0

    de_max, rel_max = max(top("de2000"), 1.0), top("relative")
    tag = suffix.strip().replace("×", "x") or "own"
    for m in modes:
        name = f"{MODE_LABELS[m]}{suffix}"
        rep["images"].append({"key": f"{m}-{tag}", "label": name, "linear": images[m]})
        rep["error_maps"].append({"label": f"{name}: ΔE00 vs exact",
                                  "file": _relative_map(folder, f"{m}-{tag}-de2000.png", maps[m]["de2000"],
                                                        title=f"{name} vs exact", label="ΔE00", vmin=0,
                                                        vmax=de_max)})
        if flip_maps:
            rep["error_maps"].append({"label": f"{name}: FLIP vs exact",
                                      "file": _relative_map(folder, f"{m}-{tag}-flip.png", maps[m]["flip"],
                                                            title=f"{name} vs exact", label="FLIP", vmin=0,
                                                            vmax=1)})
        rep["error_maps"].append({"label": f"{name}: signed relative error of luminance",
                                  "file": _relative_map(folder, f"{m}-{tag}-relative.png", maps[m]["relative"],
                                                        title=f"{name} vs exact",
                                                        label="(Y − Y_exact) / (|Y_exact| + 0.01)",
                                                        symmetric=True, vmin=-rel_max, vmax=rel_max)})


def _compared(a, b):
    from .metrics import compared_mask

    return compared_mask(a.coverage, b.coverage, a.image, a.objects, b.objects)


def _ref_entry(r: ref_mod.Reference) -> dict:
    stderr = None
    if r.tier == "physical":
        stderr = f"{_fmt(r.stderr['rms'])} RMS, {_fmt(r.stderr['p99'])} p99" + (" (capped)" if r.stderr["capped"] else "")
    return {"tier": r.tier, "integrator": r.integrator, "spp": r.spp, "stderr": stderr,
            "seconds": round(r.seconds, 3), "notes": list(r.notes) + (["from the cache"] if r.cached else [])}


def _plain(o):
    """Standard JSON: non-finite floats (an infinite PSNR) become null."""
    if isinstance(o, float) and not math.isfinite(o):
        return None
    if isinstance(o, dict):
        return {k: _plain(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_plain(v) for v in o]
    return o


def _json_default(o):
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    return str(o)


def _replace_dir(src: str, dst: str) -> None:
    """Move the finished folder into place; an old report is removed only after."""
    old = None
    if os.path.exists(dst):
        old = tempfile.mkdtemp(prefix=f".{os.path.basename(dst)}.old-", dir=os.path.dirname(os.path.abspath(dst)))
        os.rename(dst, os.path.join(old, "report"))
    os.rename(src, dst)
    if old:
        shutil.rmtree(old, ignore_errors=True)


def report_scenes(scenes: Sequence, out_root: str = "reports", settings: ReportSettings | None = None) -> str:
    """Reports for several scenes under ``out_root/<name>/`` plus ``out_root/index.html``;
    returns the path of the page to open (the scene's own when there is one scene)."""
    settings = settings or ReportSettings()
    loaded = [s if isinstance(s, lm.Scene) else lm.load_scene(s) for s in scenes]
    os.makedirs(out_root, exist_ok=True)
    entries = [report_scene(s, os.path.join(out_root, s.name), settings) for s in loaded]
    if len(entries) == 1:
        return os.path.join(out_root, entries[0]["path"])
    return html.write_index(out_root, entries)
