"""What a report shows, built from a comparison: the one place that turns numbers into
tables, sentences and labels.

:func:`scene_page` turns a :class:`~compare.comparison.SceneComparison` into the page's
plain data (:mod:`compare.report.html`'s report dict) plus the figures and error maps to
draw; :func:`compare.report.study_page.study_page` does the same for a
:class:`~compare.comparison.StudyComparison` with the tables and labels defined here, and
:mod:`compare.report.exr` names the layers of ``images.exr``. Nothing here computes an
error or draws a pixel: :func:`compare.analysis.compare_scene` measured and stored every
number (the Pareto fronts, the noise-corrected totals, the model error's share), this
module words them (with :mod:`compare.rows`' and :mod:`compare.stats`' rules for which
is cheaper and which times are tied), and :mod:`compare.report.plots` draws. It imports
the comparison, the metric registry's labels, ``rows`` and ``stats``: no renderer.

A figure is ``{"file", "title", "caption", "plot", "args"}``: ``plot`` names a function of
:mod:`compare.report.plots` and ``args`` its keyword arguments (rows and labels). An error
map is ``{"file", "label", "map", "title", "bar", "vmin", "vmax", "symmetric", "cmap"}``
with ``map`` the key of the comparison's array.
"""

from __future__ import annotations

import json
from collections.abc import Sequence

import numpy as np

from ..comparison import SceneComparison
from ..metrics import JND_CIEDE2000, metric_label
from ..rows import cost_order
from ..stats import CONFIDENCE, MAX_RUNS, MAX_SECONDS, TARGET_HALF_WIDTH, TIE_MARGIN, tie_margin, tied
from .cells import (TIER_LABELS, Column, interval_text, level_label, metric_column, mode_label,
                    number_text, table, time_column)
from .model_error import decomposition_sentence, model_error_section

__all__ = ["TIMING_NOTE", "image_label", "time_text", "equal_quality_table", "summary", "scene_page", "index_entry",
           "strip_images", "notebook_view", "viewer_images"]

TIMING_NOTE = (f"Times: the median of warm runs with its {CONFIDENCE:.0%} confidence interval (order statistics), "
               f"repeated until the interval's half-width is ≤ {TARGET_HALF_WIDTH:.0%} of the median or "
               f"{MAX_RUNS} runs / {MAX_SECONDS:g} s (then marked capped); the configurations of a sweep are "
               "measured interleaved, round after round, so that a change of the machine's load reaches them alike. "
               "kernel ms: the sum of the call's launches "
               "as Dr.Jit's kernel history records them (the technique's work); host ms: the rest of the call "
               "(Python tracing, uploads, launching); shade ms: the whole warm call; first run: tracing and "
               "compiling (or Dr.Jit's kernel cache); frame = visibility + warm shading, setup (eye-space transform, "
               "acceleration structure) kept between frames as GL keeps its vertex buffers. Rows whose intervals "
               f"come within {TIE_MARGIN:.0%} of each other are tied (the run-to-run reproducibility of a median "
               "measured on a shared machine; SHADECMP_TIE_MARGIN overrides it); the cheapest of tied rows is the "
               "one with the least work (flops per frame, then triangles).")
"""How the report's times were measured (:mod:`compare.timing`, :mod:`compare.stats`), in words."""


ERROR_COLUMNS = (
    Column("mode", lambda r: mode_label(r["mode"])), Column("level", "level"),
    metric_column("rmse", "RMSE"), metric_column("de2000_mean"), metric_column("de2000_p95", "p95 ΔE00"),
    metric_column("de2000_above_jnd"), metric_column("flip_mean", "FLIP"), metric_column("ssim"),
    Column("silhouette px", "silhouette_pixels"), Column("object edge px", "object_edge_pixels"),
)

COST_COLUMNS = (
    Column("mode", lambda r: mode_label(r["mode"])), Column("level", "level"), Column("triangles", "triangles"),
    Column("covering", "triangles_covering"), Column("vertices lit", "vertices_lit"),
    Column("fragments lit", "fragments_lit"), Column("light evaluations", "light_evaluations"),
    Column("interpolated / fragment", "interpolated_per_fragment"),
    Column("flops / evaluation", "flops_per_evaluation"), Column("flops / frame", "flops_per_frame"),
    time_column("kernel ms", "kernel_ms"), time_column("host ms", "host_ms"), time_column("OpenGL ms", "opengl_ms"),
    Column("first run s", "first_s"), Column("frame ms", "frame_ms"), Column("runs", "runs"),
)

SWEEP_COLUMNS = (
    Column("mode", lambda r: mode_label(r["mode"])), Column("level", "level"), Column("triangles", "triangles"),
    Column("light evaluations", "light_evaluations"), Column("flops / frame", "flops_per_frame"),
    time_column("kernel ms", "kernel_ms"), time_column("host ms", "host_ms"), time_column("OpenGL ms", "opengl_ms"),
    metric_column("rmse", "RMSE"), metric_column("de2000_mean"), metric_column("de2000_p95", "p95 ΔE00"),
    Column("silhouette px", "silhouette_pixels"),
)

ERROR_NOTE = ("Highlight: pixels where the exact specular term is ≥ 25 % of its maximum. Silhouette pixels are "
              "counted apart.")
WORK_NOTE = ("Work (machine-independent): triangles submitted and covering a sample, vertices and fragments lit, "
             "light evaluations (lit points × lights: vertices for flat and Gouraud, fragments for Phong), floats "
             "interpolated per fragment, and the lighting kernel's IR floating-point operations per evaluation and "
             "per frame (light evaluations × flops per evaluation).")


def _regions(rows) -> list[str]:
    return sorted({k[:-len("_de2000_mean")] for r in rows for k in r
                   if k.endswith("_de2000_mean") and k != "de2000_mean"})


def _present(columns, rows) -> list[Column]:
    """The columns some row has a value for (no OpenGL column without GL times)."""
    return [c for c in columns if any(c.cell(r) is not None for r in rows)]


def _mode_table(rows: Sequence[dict], title: str, note: str | None = None, mark_best: bool = True) -> dict:
    columns = [*ERROR_COLUMNS, *(metric_column(f"{g}_de2000_mean", f"{g} ΔE00") for g in _regions(rows))]
    return table(title, _present(columns, rows), rows, note, mark_best)


def _cost_table(rows: Sequence[dict], title: str, note: str | None = None) -> dict:
    return table(title, _present(COST_COLUMNS, rows), rows, note, mark_best=False)


def _sweep_table(rows: Sequence[dict], title: str) -> dict:
    columns = [*SWEEP_COLUMNS, *(metric_column(f"{g}_de2000_mean", f"{g} ΔE00") for g in _regions(rows))]
    return table(title, _present(columns, rows), rows, mark_best=False)


def equal_quality_table(eq: Sequence[dict], title: str, error: str = "de2000_mean") -> dict:
    cost = eq[0]["cost"] if eq else "kernel_ms"
    return table(title, [Column("mode", lambda e: mode_label(e["mode"])),
                         Column(f"{metric_label(error)} at most", "threshold"),
                         Column("level", lambda e: e["level"] if e["level"] is not None else "not reached"),
                         Column("triangles", "triangles"), Column("flops / frame", "flops_per_frame"),
                         time_column(cost.replace("_ms", " ms").replace("kernel", "kernel"), cost),
                         Column("tied in time with levels", lambda e: ", ".join(map(str, e["tied_with"])) or "—"),
                         Column(metric_label(error), "value")], eq, mark_best=False,
                 note=f"Cheapest: of the levels whose time is tied with the fastest one's (intervals within "
                      f"{tie_margin():.0%} of each other), the one with the least work (flops per frame, then triangles).")


def _pareto_table(front: Sequence[dict], title: str, cost: str = "kernel_ms", error: str = "de2000_mean") -> dict:
    return table(title, [Column("mode", lambda r: mode_label(r["mode"])), Column("level", "level"),
                         Column("triangles", "triangles"), Column("flops / frame", "flops_per_frame"),
                         time_column(cost.replace("_", " "), cost),
                         Column("tied in time with", lambda r: ", ".join(r.get("tied_with", [])) or "—"),
                         Column(metric_label(error), error)], front, mark_best=False,
                 note="A row is on the front when no other row is at most as costly and at most as wrong, better in "
                      f"one: times whose intervals come within {tie_margin():.0%} of each other (the run-to-run "
                      "reproducibility of a median) are no difference, and their tie is broken by work.")


# ---- Sentences -------------------------------------------------------------------------------

def _at_level(rows: Sequence[dict], mode: str, level, key: str = "de2000_mean"):
    return next((r[key] for r in rows if r["mode"] == mode and r["level"] == level), None)


def _highlight_sentences(c: SceneComparison) -> list[str]:
    """Where Gouraud fails at the highlight and how every mode converges, from the sweep."""
    by = {r["mode"]: r for r in c.modes}
    if not ("gouraud" in by and "phong" in by and "highlight_de2000_mean" in by["gouraud"]):
        return []
    sweep = c.sweep
    levels = sorted({r["level"] for r in sweep if "highlight_de2000_mean" in r})
    hl = {(r["mode"], r["level"]): r["highlight_de2000_mean"] for r in sweep if "highlight_de2000_mean" in r}
    g, p = by["gouraud"]["highlight_de2000_mean"], by["phong"]["highlight_de2000_mean"]
    at = f" at the scene's {level_label(c.level, c.level_name)}" if c.level else ""
    text = f"At the specular highlight{at} Gouraud's mean ΔE00 is {number_text(g)} against Phong's {number_text(p)}"
    if levels:
        worse = [n for n in levels if hl.get(("gouraud", n), 0) > hl.get(("phong", n), 0)]
        fails = [n for n in levels if hl.get(("gouraud", n), 0) > JND_CIEDE2000]
        p_fails = [n for n in levels if hl.get(("phong", n), 0) > JND_CIEDE2000]
        text += (f"; Gouraud's exceeds Phong's at {len(worse)} of the {len(levels)} levels tried"
                 + (f" and is above one JND (2.3) up to {level_label(max(fails), c.level_name)}" if fails
                    else " and never exceeds one JND (2.3)")
                 + (f", Phong's up to {level_label(max(p_fails), c.level_name)}" if p_fails else ", Phong's never"))
    out = [text + "."]
    parts = [(g_, f"{g_.replace('_highlight', '')}'s highlight") for g_ in _regions(c.modes)
             if g_.endswith("_highlight") and f"{g_}_de2000_mean" in by["gouraud"] and f"{g_}_de2000_mean" in by["phong"]]
    if parts:
        out.append("On the teapot, " + "; ".join(
            f"at the {what} Gouraud's mean ΔE00 is {number_text(by['gouraud'][f'{g_}_de2000_mean'])} against Phong's "
            f"{number_text(by['phong'][f'{g_}_de2000_mean'])}" for g_, what in parts) + ".")
    if len(levels) > 1:
        lo, hi = levels[0], levels[-1]
        bits = [f"{mode_label(m)} from {number_text(_at_level(sweep, m, lo))} ({level_label(lo, c.level_name)}) to "
                f"{number_text(_at_level(sweep, m, hi))} ({level_label(hi, c.level_name)})" for m in by if _at_level(sweep, m, lo) is not None]
        out.append("Convergence with tessellation (mean ΔE00 vs exact): " + "; ".join(bits) + ".")
    return out


def time_text(row: dict, key: str = "kernel_ms") -> str:
    ci = row.get(f"{key}_ci")
    return f"{number_text(row[key])} ms" + (f" {interval_text(ci)}" if ci else "")


def _ties(rows: Sequence[dict], name: str, key: str = "kernel_ms") -> list[str]:
    """Pairs of rows whose times are tied (:func:`compare.stats.tied`), as "A and B" texts."""
    out = []
    for i, a in enumerate(rows):
        for b in rows[i + 1:]:
            if tied(a.get(f"{key}_ci"), b.get(f"{key}_ci")):
                out.append(f"{_what(a, name)} and {_what(b, name)}")
    return out


def _what(r: dict, name: str) -> str:
    return f"{mode_label(r['mode'])}" + (f" {level_label(r['level'], name)}" if r.get("level") else "")


_FORMATS = {"obj": "OBJ", "gltf": "glTF", "ply": "PLY", "mitsuba": "Mitsuba XML", "toml": "TOML"}


def _origin_sentences(c: SceneComparison) -> list[str]:
    """What shadecmp chose for the scene (the file does not say it), why a mesh's sweep is
    short, and the file's notes that change what the images show: first in the summary."""
    o = c.scene.get("origin") or {}
    s = []
    chosen = o.get("chosen") or []
    if chosen:
        what = " and ".join([", ".join(chosen[:-1]), chosen[-1]] if len(chosen) > 1 else chosen)
        s.append(f"The {what} {'were' if len(chosen) > 1 else 'was'} chosen by shadecmp: the "
                 f"{_FORMATS.get(o.get('format'), o.get('format', 'scene'))} file does not give "
                 f"{'them' if len(chosen) > 1 else 'it'} (see the mapping table).")
    s += [n + "." for n in o.get("notes") or [] if "faces face inwards" in n]
    lim = c.level_limit
    if lim:
        if lim["levels"] == 0:
            s.append(f"No level-of-detail sweep: the mesh has {lim['triangles']} triangle"
                     f"{'s' if lim['triangles'] != 1 else ''}, and a mesh is simplified to at least "
                     f"{lim['smallest']}.")
        else:
            s.append(f"The level-of-detail sweep has {lim['levels']} levels instead of {lim['asked']}: the mesh has "
                     f"only {lim['triangles']} triangles, and a mesh is simplified to at least {lim['smallest']}.")
    return s


def _mapping_table(c: SceneComparison) -> dict | None:
    """How the file became OpenGL's state: the reader's mapping table and its notes."""
    o = c.scene.get("origin") or {}
    rows = o.get("mapping") or []
    if not rows:
        return None
    notes = [n for n in o.get("notes") or []]
    return table(f"How the {_FORMATS.get(o.get('format'), o.get('format', ''))} file became OpenGL's state",
                 [Column("element", "element"), Column("OpenGL state", "gl"), Column("rule", "rule"),
                  Column("exact", lambda r: "yes" if r.get("exact") else "no")], rows, mark_best=False,
                 note=("Approximations and what was left out: " + "; ".join(notes) + ".") if notes else None)


def summary(c: SceneComparison) -> list[str]:
    """The summary's sentences: most accurate mode, the costs (ties said as ties), the
    cheapest configuration per quality, the highlight, the model error's share, the
    equal-time crossover. No sentence claims a difference of time inside the intervals."""
    s = _origin_sentences(c)
    ranked = sorted(c.modes, key=lambda r: r["de2000_mean"])
    at = f" at the scene's own level ({level_label(c.level, c.level_name)})" if c.level else ""
    s.append(f"Shading error{at}: " + ", ".join(f"{mode_label(r['mode'])} mean ΔE00 {number_text(r['de2000_mean'])}"
                                                for r in ranked)
             + f"; {mode_label(ranked[0]['mode'])} is the most accurate.")
    if all(r.get("kernel_ms") is not None for r in c.modes):
        text = "Kernel time per frame (median [95 % CI]): " + ", ".join(
            f"{mode_label(r['mode'])} {time_text(r)}" for r in c.modes)
        ties = _ties(c.modes, c.level_name)
        text += (f"; tied (intervals within {tie_margin():.0%} of each other): " + "; ".join(ties)) if ties \
            else "; no two are tied"
        s.append(text + ".")
    cheapest = {e["mode"]: e for e in c.equal_quality if e["threshold"] == 1.0 and e["level"] is not None}
    if cheapest:
        order = sorted(cheapest.values(), key=lambda e: (e["kernel_ms"], e.get("flops_per_frame") or 0))
        win = order[0]
        for e in order[1:]:
            if cost_order(e, win) < 0:
                win = e
        rest = [e for e in cheapest.values() if e is not win]
        tied_modes = [e for e in rest if tied(e.get("kernel_ms_ci"), win.get("kernel_ms_ci"))]
        text = (f"Equal quality: the cheapest configuration reaching mean ΔE00 ≤ 1 is {mode_label(win['mode'])} at "
                f"{level_label(win['level'], c.level_name)} ({time_text(win)}")
        text += ", less work than the configurations tied with it in time)" if tied_modes else ")"
        text += "".join(f"; {mode_label(e['mode'])} needs {level_label(e['level'], c.level_name)} ({time_text(e)}"
                        + (", tied in time" if e in tied_modes else "") + ")" for e in rest)
        text += "".join(f"; {mode_label(r['mode'])} never does in the levels tried" for r in c.modes
                        if r["mode"] not in cheapest)
        s.append(text + ".")
    gl_line = c.environment.get("opengl", "")
    if not any(r.get("opengl_ms") is not None for r in c.modes):
        wanted = c.settings.get("opengl", True) if isinstance(c.settings, dict) else getattr(c.settings, "opengl", True)
        if not wanted:
            s.append("OpenGL's own time was not measured (--no-opengl).")
        elif gl_line.startswith("no OpenGL time"):
            s.append(f"OpenGL's own time is left out: {gl_line[len('no OpenGL time: '):]}.")
    else:
        s.append("In real OpenGL the same frames take " + ", ".join(
            f"{mode_label(r['mode'])} {time_text(r, 'opengl_ms')}" for r in c.modes if r.get("opengl_ms") is not None)
            + f" ({c.environment.get('opengl', 'OpenGL')}; {c.modes[0].get('opengl_clock', 'wall time')}).")
    s += _highlight_sentences(c)
    if c.model_error is not None and c.totals:
        model = c.model_error["rmse"]
        shares = [f"{mode_label(t['mode'])} {number_text(100 * t['model_share'])} %" for t in c.totals]
        s.append(f"Model error (exact local model vs physics, {c.reference('physical')['integrator']}): RMSE "
                 f"{number_text(model)}, mean ΔE00 {number_text(c.model_error['de2000_mean'])}; its share of model² + shading² "
                 f"per mode: " + ", ".join(shares) + ".")
        if c.model_error.get("parts"):
            s.append(decomposition_sentence(c.model_error))
    if c.crossover:
        bits = []
        for x in c.crossover:
            if x["crossover_s"] is None:
                bits.append(f"{mode_label(x['mode'])}: not within the spp tried")
            elif x.get("at_first_point"):
                bits.append(f"{mode_label(x['mode'])}: already at its cheapest point ({number_text(x['crossover_s'])} s, "
                            f"{number_text(x['time_ratio'])}× the mode's frame time)")
            else:
                bits.append(f"{mode_label(x['mode'])}: after {number_text(x['crossover_s'])} s "
                            f"({number_text(x['time_ratio'])}× its frame time)")
        s.append("Equal time against physics, where the path tracer becomes more accurate than each mode: "
                 + "; ".join(bits) + ".")
    return s


# ---- Images and error maps --------------------------------------------------------------------

def image_label(entry: dict, own_level=None, name: str = "slices = stacks") -> str:
    """The viewer's label of an image of the comparison's ``image_index``."""
    if entry["kind"] == "reference":
        return TIER_LABELS.get(entry["tier"], entry["tier"])
    level = own_level if entry.get("own") else entry.get("level")
    return f"{mode_label(entry['mode'])} {level_label(level, name)}".strip()


def _images(c: SceneComparison) -> list[dict]:
    """The viewer's images: references first, then the modes at the own level, then coarse."""
    order = sorted(c.image_index, key=lambda e: (e["kind"] != "reference", e["kind"] == "mode" and not e.get("own")))
    return [{"key": e["key"], "label": image_label(e, c.level, c.level_name), "linear": c.images[e["key"]]}
            for e in order if e["key"] in c.images]


def _scale(maps: Sequence[np.ndarray], q: float = 99.5, floor: float = 1e-6) -> float:
    values = np.concatenate([np.abs(m[np.isfinite(m)]) for m in maps]) if maps else np.zeros(0)
    return max(float(np.percentile(values, q)), floor) if values.size else 1.0


def _bar(kind: str, against: str) -> str:
    if kind == "relative":
        return f"(Y − Y_{against}) / (|Y_{against}| + 0.01)"
    return {"de2000": "ΔE00", "flip": "FLIP"}[kind]


def _maps(c: SceneComparison) -> list[dict]:
    """Error maps to draw. The modes' maps share one colour scale per kind and level, so
    that they compare; the model error's maps take their own range."""
    images = {e["key"]: e for e in c.image_index}
    groups: dict = {}
    for m in c.map_index:
        if m["key"] in c.maps and m["kind"] != "part":      # the model error's parts: its own section
            group = "model" if m["against"] == "physical" else images[m["image"]].get("level")
            groups.setdefault((group, m["kind"]), []).append(m)
    out = []
    for (group, kind), entries in groups.items():
        what = {"de2000": "ΔE00", "flip": "FLIP", "relative": "signed relative error of luminance"}[kind]
        if group == "model":
            scale = {"vmin": 0.0 if kind != "relative" else None, "vmax": None}
        else:
            arrays = [c.maps[m["key"]] for m in entries]
            top = {"de2000": max(_scale(arrays), 1.0), "flip": 1.0, "relative": _scale(arrays)}[kind]
            scale = {"vmin": -top if kind == "relative" else 0.0, "vmax": top}
        for m in entries:
            if group == "model":
                label, title, against = f"Model error: exact vs physical, {what}", "exact vs physical", "phys"
            else:
                name = image_label(images[m["image"]], c.level, c.level_name)
                label, title, against = f"{name}: {what} vs exact", f"{name} vs exact", "exact"
            out.append({"file": f"maps/{m['key'].replace(':', '-')}.png", "label": label, "map": m["key"],
                        "title": title, "bar": _bar(kind, against), "symmetric": kind == "relative",
                        "cmap": "coolwarm" if group == "model" and kind == "relative" else None, **scale})
    return out


# ---- Figures -----------------------------------------------------------------------------------

def _figures(c: SceneComparison) -> list[dict]:
    figs = []
    if c.sweep:
        figs.append({"file": "tessellation.png", "title": f"Shading error against the level ({c.level_name})",
                     "caption": None,
                     "plot": "error_vs_tessellation",
                     "args": {"rows": c.sweep, "metric": "de2000_mean", "title": "mean ΔE00 vs exact",
                              "xlabel": c.level_name}})
        if c.regions or any("highlight_de2000_mean" in r for r in c.sweep):
            figs.append({"file": "highlight.png", "title": "At the highlight", "caption": None,
                         "plot": "error_vs_tessellation",
                         "args": {"rows": c.sweep, "metric": "highlight_de2000_mean",
                                  "title": "mean ΔE00 at the highlight", "xlabel": c.level_name}})
        figs.append({"file": "time.png", "title": "Shading error against kernel time, with the Pareto front",
                     "caption": "Bars: the 95 % confidence interval of each time; a front of tied times is ordered "
                                "by work.", "plot": "error_vs_time",
                     "args": {"rows": c.sweep, "metric": "de2000_mean", "front": c.pareto, "cost": "kernel_ms",
                              "title": "labels: tessellation level", "xlabel": "kernel time per frame (ms)"}})
        figs.append({"file": "work.png", "title": "Shading error against work, with the Pareto front",
                     "caption": "Work: light evaluations × the lighting kernel's IR flops per evaluation; "
                                "machine-independent.", "plot": "error_vs_time",
                     "args": {"rows": c.sweep, "metric": "de2000_mean", "cost": "flops_per_frame",
                              "front": c.pareto_work,
                              "title": "labels: tessellation level", "xlabel": "lighting flops per frame"}})
        if c.pareto_opengl:
            figs.append({"file": "opengl.png", "title": "Shading error against OpenGL's frame time",
                         "caption": f"{c.environment.get('opengl', 'OpenGL')}: the same configurations, timed in real "
                                    "OpenGL (fixed function for flat and Gouraud, GLSL for Phong).",
                         "plot": "error_vs_time",
                         "args": {"rows": c.sweep, "metric": "de2000_mean", "cost": "opengl_ms",
                                  "front": c.pareto_opengl, "title": "labels: tessellation level",
                                  "xlabel": "OpenGL frame time (ms)"}})
    if c.totals and c.path_tracer:
        figs.append({"file": "equal-time.png", "title": "Equal time against physics",
                     "caption": "Local modes: their frame time (visibility + warm shading) and total error; path "
                                "tracer: its own error at increasing spp, each an independent render, timed end to "
                                "end once (no interval: a point can sit off the curve's trend by the machine's load).",
                     "plot": "error_vs_time",
                     "args": {"rows": c.totals, "metric": "rmse_debiased", "cost": "frame_ms", "curve": c.path_tracer,
                              "title": "error against the converged physical reference (its noise removed); "
                                       "labels: spp", "xlabel": "time per frame (ms)"}})
    for i, sweep in enumerate(c.parameter_sweeps):
        figs.append({"file": f"sweep-{i + 1}.png", "title": f"Sweep of ${sweep['name']}", "caption": None,
                     "plot": "parameter_plot",
                     "args": {"rows": sweep["rows"], "metric": "de2000_mean",
                              "title": f"mean ΔE00 vs exact per {sweep['name']}"}})
    return figs


# ---- The scene's page ------------------------------------------------------------------------

def _reference_entry(r: dict) -> dict:
    stderr = None
    if r["stderr"]:
        e = r["stderr"]
        stderr = f"{number_text(e['rms'])} RMS, {number_text(e['p99'])} p99" + (" (capped)" if e["capped"] else "")
    notes = list(r["notes"]) + (["from the cache"] if r.get("cached") else [])
    if r.get("target") is not None:
        notes.insert(0, f"standard error target {number_text(r['target'])} RMS: {r['target_why']}")
    return {"tier": r["tier"], "integrator": r["integrator"], "spp": r["spp"], "stderr": stderr,
            "seconds": round(r["seconds"], 3), "notes": notes}


def _physics_tables(c: SceneComparison) -> list[dict]:
    phys = c.reference("physical")
    split = [{"mode": t["mode"], "shading": o["rmse"], "model": c.model_error["rmse"], "total": t["rmse"],
              "total_de": t["de2000_mean"], "significant": "yes" if t["significant"] else "no (below 3σ)",
              "crossover_s": x["crossover_s"], "ratio": x["time_ratio"]}
             for t, o, x in zip(c.totals, c.modes, c.crossover)]
    return [
        table("Error split against physics: shading (vs exact) + model (exact vs physical) = total",
              [Column("mode", lambda r: mode_label(r["mode"])), Column("shading RMSE", "shading"),
               Column("model RMSE", "model"), Column("total RMSE", "total", "min"),
               Column("total mean ΔE00", "total_de", "min"), Column("total significant", "significant"),
               Column("path tracer equal-error time s", "crossover_s"), Column("× frame time", "ratio")], split,
              note=f"Physical reference: {phys['integrator']} ({phys['mapping_why']}); standard error "
                   f"{number_text(phys['stderr']['rms'])} RMS over lit pixels at {phys['spp']} spp."),
        table("Path tracer against the converged physical reference",
              [Column("spp", "spp"), Column("seconds", "seconds"), Column("RMSE", "rmse"),
               Column("RMSE (noise removed)", "rmse_debiased"), Column("mean ΔE00", "de2000_mean")],
              c.path_tracer, mark_best=False),
    ]


def _stability_tables(st: dict) -> list[dict]:
    sm = st["summary"]
    out = [{"title": "Numerical stability: float32 and float64 against an independent extended-precision "
                     "evaluation", "columns": st["columns"], "rows": st["rows"],
            "note": f"{sm['ok']} ok, {sm['precision loss']} precision loss, {sm['undefined (documented)']} "
                    f"undefined (documented), {sm['fail']} fail; every case finite: "
                    f"{'yes' if sm['all_finite'] else 'NO'}; float32's largest relative error over the ok cases "
                    f"{number_text(sm['float32_max_rel_err_ok_rows'])} (bound {sm['float32_bound']:g}). `shadecmp "
                    "stability` runs the full battery of stiff cases."}]
    worst = [[w["case"], w["verdict"], json.dumps(p, default=str)[:300]] for w in st["worst"] for p in w["points"][:5]]
    if worst:
        out.append({"title": "Numerical stability: the worst points of the cases that are not ok",
                    "columns": ["case", "verdict", "point (eye space V, n; float32, float64, reference)"],
                    "rows": worst})
    return out


def scene_page(c: SceneComparison) -> tuple[dict, list[dict], list[dict]]:
    """``(report, figures, maps)``: the page's data for :func:`compare.report.html.write_report`
    (figure and map files named, not yet drawn), the figures and the error maps to draw."""
    figures, maps = _figures(c), _maps(c)
    model_section, model_figures = model_error_section(c)
    figures += model_figures
    mapping = _mapping_table(c)
    tables = [_mode_table(c.modes, "Shading error against the exact tier, at the scene's tessellation", ERROR_NOTE),
              _cost_table(c.modes, "Cost of each mode at the scene's tessellation: work, and time with intervals",
                          f"{WORK_NOTE} {TIMING_NOTE}")]
    if mapping:
        tables.insert(0, mapping)
    if c.sweep:
        tables.append(equal_quality_table(c.equal_quality,
                                           "Equal quality: the cheapest configuration reaching a mean ΔE00"))
        tables.append(_pareto_table(c.pareto, "Pareto front: error against kernel time (ties of time broken by work)"))
        if c.pareto_opengl:
            tables.append(_pareto_table(c.pareto_opengl, "Pareto front: error against OpenGL's frame time",
                                        cost="opengl_ms"))
        tables.append(_sweep_table(c.sweep, "Tessellation sweep against the exact tier: work, time and error"))
    if c.model_error is not None:
        tables += _physics_tables(c)
    for sweep in c.parameter_sweeps:
        name = sweep["name"]
        tables.append(table(f"Sweep of ${name} (against the exact tier at each value)",
                            [Column(name, "value"), Column("mode", lambda r: mode_label(r["mode"])),
                             Column("mean ΔE00", "de2000_mean"), Column("RMSE", "rmse"),
                             time_column("kernel ms", "kernel_ms")], sweep["rows"], mark_best=False))
    if c.stability:
        tables += _stability_tables(c.stability)
    report = {"title": f"shadecmp: {c.name}", "subtitle": c.scene.get("description", ""), "summary": summary(c),
              "images": _images(c), "error_maps": [{"label": m["label"], "file": m["file"]} for m in maps],
              "tables": tables, "plots": [{"title": f["title"], "file": f["file"], "caption": f["caption"]}
                                          for f in figures],
              "references": [_reference_entry(r) for r in c.references],
              "reproduce": {"command": c.settings.command, "scene_text": c.scene["text"]},
              "environment": c.environment, "model_error": model_section}
    return report, figures, maps


def index_entry(c: SceneComparison, folder: str) -> dict:
    """The index page's entry of a scene whose report is in ``folder`` (relative)."""
    first = summary(c)
    return {"title": c.name, "report": f"{folder}/index.html", "summary": first[0] if first else "",
            "thumbnail": f"{folder}/images/exact.png"}


# ---- Notebooks ---------------------------------------------------------------------------------

def strip_images(c: SceneComparison) -> tuple[list, str]:
    """The images a comparison's notebook picture shows side by side (the exact reference,
    then each mode at the scene's own tessellation) and its caption."""
    keys = [e for e in c.image_index if e["key"] in c.images and (e["kind"] == "reference" and e["tier"] == "exact"
                                                                   or e["kind"] == "mode" and e.get("own"))]
    return ([c.images[e["key"]] for e in keys],
            "Left to right: " + ", ".join(image_label(e, c.level) for e in keys) + " (sRGB, exposure 0).")


def viewer_images(c: SceneComparison) -> list[dict]:
    """The flip viewer's images of a comparison, as on its report page."""
    return _images(c)


def notebook_view(c: SceneComparison, strip_png: bytes | None = None) -> dict:
    """A comparison's notebook cell (:func:`compare.report.html.notebook_fragment`): its
    title, the report's summary sentences, the picture ``strip_png`` (if given) and the
    report's tables at the scene's tessellation, of equal quality and against physics (the
    whole sweep is ``c.sweep``)."""
    tables = [_mode_table(c.modes, "Shading error against the exact tier, at the scene's tessellation", TIMING_NOTE)]
    if c.sweep:
        tables.append(equal_quality_table(c.equal_quality,
                                           "Equal quality: the cheapest configuration reaching a mean ΔE00"))
    if c.model_error is not None:
        tables += _physics_tables(c)
    view = {"title": f"shadecmp: {c.name}", "subtitle": c.scene.get("description", ""), "summary": summary(c),
            "tables": tables}
    if strip_png:
        view["strip"] = {"png": strip_png, "caption": strip_images(c)[1]}
    return view
