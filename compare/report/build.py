"""What a report shows, built from a comparison: the one place that turns numbers into
tables, sentences and labels.

:func:`scene_page` turns a :class:`~compare.comparison.SceneComparison` into the page's
plain data (:mod:`compare.report.html`'s report dict) plus the figures and error maps to
draw; :func:`study_page` does the same for a
:class:`~compare.comparison.StudyComparison`. Nothing here computes an error or draws a
pixel: :mod:`compare.analysis` measured everything, :mod:`compare.report.plots` draws.

A figure is ``{"file", "title", "caption", "plot", "args"}``: ``plot`` names a function of
:mod:`compare.report.plots` and ``args`` its keyword arguments (rows and labels). An error
map is ``{"file", "label", "map", "title", "bar", "vmin", "vmax", "symmetric", "cmap"}``
with ``map`` the key of the comparison's array.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from ..comparison import SceneComparison, StudyComparison
from ..metrics import JND_CIEDE2000, METRICS, metric_label
from ..timing import TIMING_NOTE, tie_margin, tied
from .html import format_cell

__all__ = ["MODE_LABELS", "TIER_LABELS", "Column", "table", "mode_label", "level_label", "image_label",
           "summary", "scene_page", "study_page", "index_entry", "EXR_MAP_NAMES", "exr_layer_name", "exr_layers",
           "strip_images", "notebook_view", "viewer_images"]

MODE_LABELS = {"flat": "Flat", "gouraud": "Gouraud", "phong": "Phong", "exact": "Exact (model error)",
               "path tracer": "Path tracer"}
TIER_LABELS = {"exact": "Exact (true surface)", "physical": "Physical (Mitsuba)"}


def mode_label(mode: str) -> str:
    return MODE_LABELS.get(mode, mode)


def level_label(level, name: str = "slices = stacks") -> str:
    """A level as the page writes it: ``16`` → ``"16×16"`` (slices = stacks, sides = rings),
    ``"grid 8"`` (a teapot's), ``"5,000 triangles"`` (a mesh's level of detail); None → ``""``."""
    if level is None:
        return ""
    if name == "triangles":
        return f"{level:,} triangles"
    if name == "grid":
        return f"grid {level}"
    return f"{level}×{level}"


def _fmt(x) -> str:
    return format_cell(x)


# ---- Tables ----------------------------------------------------------------------------------

@dataclass(frozen=True)
class Column:
    """A table column: its title, how a row gives its cell (a key or a function), and
    whether the lowest or highest value is marked best (``"min"``, ``"max"`` or None)."""

    title: str
    value: str | Callable[[dict], object]
    best: str | None = None

    def cell(self, row: dict):
        return self.value(row) if callable(self.value) else row.get(self.value)


def _better(key: str) -> str | None:
    """"min" or "max" for a metric key (a region's too), from the metric registry."""
    m = METRICS.get(key) or METRICS.get(key.partition("_")[2])
    return None if m is None else ("min" if m.better == "lower" else "max")


def table(title: str, columns: Sequence[Column], rows: Sequence[dict], note: str | None = None,
          mark_best: bool = True) -> dict:
    """A table for :func:`compare.report.html.write_report` from column specifications."""
    best = {i: c.best for i, c in enumerate(columns) if c.best and mark_best}
    return {"title": title, "columns": [c.title for c in columns], "rows": [[c.cell(r) for c in columns] for r in rows],
            "best": best, "note": note}


def _metric(key: str, title: str | None = None) -> Column:
    return Column(title or metric_label(key), key, _better(key))


def _interval_text(ci) -> str:
    return f"[{_fmt(ci[0])}, {_fmt(ci[1])}]"


def time_cell(row: dict, key: str):
    """A time as its median with the interval beside it (a cell), or None."""
    if row.get(key) is None:
        return None
    ci = row.get(f"{key}_ci")
    suffix = _interval_text(ci) if ci else None
    if row.get("capped" if key != "opengl_ms" else "opengl_capped"):
        suffix = (suffix or "") + " capped"
    return {"value": row[key], "suffix": suffix,
            "title": "median [95 % confidence interval]" + (" (the run cap was reached first)"
                                                           if row.get("capped") else "")}


def _time(title: str, key: str) -> Column:
    return Column(title, lambda r, key=key: time_cell(r, key))


ERROR_COLUMNS = (
    Column("mode", lambda r: mode_label(r["mode"])), Column("level", "level"),
    _metric("rmse", "RMSE"), _metric("de2000_mean"), _metric("de2000_p95", "p95 ΔE00"),
    _metric("de2000_above_jnd"), _metric("flip_mean", "FLIP"), _metric("ssim"),
    Column("silhouette px", "silhouette_pixels"), Column("object edge px", "object_edge_pixels"),
)

COST_COLUMNS = (
    Column("mode", lambda r: mode_label(r["mode"])), Column("level", "level"), Column("triangles", "triangles"),
    Column("covering", "triangles_covering"), Column("vertices lit", "vertices_lit"),
    Column("fragments lit", "fragments_lit"), Column("light evaluations", "light_evaluations"),
    Column("interpolated / fragment", "interpolated_per_fragment"),
    Column("flops / evaluation", "flops_per_evaluation"), Column("flops / frame", "flops_per_frame"),
    _time("kernel ms", "kernel_ms"), _time("host ms", "host_ms"), _time("OpenGL ms", "opengl_ms"),
    Column("first run s", "first_s"), Column("frame ms", "frame_ms"), Column("runs", "runs"),
)

SWEEP_COLUMNS = (
    Column("mode", lambda r: mode_label(r["mode"])), Column("level", "level"), Column("triangles", "triangles"),
    Column("light evaluations", "light_evaluations"), Column("flops / frame", "flops_per_frame"),
    _time("kernel ms", "kernel_ms"), _time("host ms", "host_ms"), _time("OpenGL ms", "opengl_ms"),
    _metric("rmse", "RMSE"), _metric("de2000_mean"), _metric("de2000_p95", "p95 ΔE00"),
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
    columns = [*ERROR_COLUMNS, *(_metric(f"{g}_de2000_mean", f"{g} ΔE00") for g in _regions(rows))]
    return table(title, _present(columns, rows), rows, note, mark_best)


def _cost_table(rows: Sequence[dict], title: str, note: str | None = None) -> dict:
    return table(title, _present(COST_COLUMNS, rows), rows, note, mark_best=False)


def _sweep_table(rows: Sequence[dict], title: str) -> dict:
    columns = [*SWEEP_COLUMNS, *(_metric(f"{g}_de2000_mean", f"{g} ΔE00") for g in _regions(rows))]
    return table(title, _present(columns, rows), rows, mark_best=False)


def _equal_quality_table(eq: Sequence[dict], title: str, error: str = "de2000_mean") -> dict:
    cost = eq[0]["cost"] if eq else "kernel_ms"
    return table(title, [Column("mode", lambda e: mode_label(e["mode"])),
                         Column(f"{metric_label(error)} at most", "threshold"),
                         Column("level", lambda e: e["level"] if e["level"] is not None else "not reached"),
                         Column("triangles", "triangles"), Column("flops / frame", "flops_per_frame"),
                         _time(cost.replace("_ms", " ms").replace("kernel", "kernel"), cost),
                         Column("tied in time with levels", lambda e: ", ".join(map(str, e["tied_with"])) or "—"),
                         Column(metric_label(error), "value")], eq, mark_best=False,
                 note=f"Cheapest: of the levels whose time is tied with the fastest one's (intervals within "
                      f"{tie_margin():.0%} of each other), the one with the least work (flops per frame, then triangles).")


def _pareto_table(front: Sequence[dict], title: str, cost: str = "kernel_ms", error: str = "de2000_mean") -> dict:
    return table(title, [Column("mode", lambda r: mode_label(r["mode"])), Column("level", "level"),
                         Column("triangles", "triangles"), Column("flops / frame", "flops_per_frame"),
                         _time(cost.replace("_", " "), cost),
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
    text = f"At the specular highlight{at} Gouraud's mean ΔE00 is {_fmt(g)} against Phong's {_fmt(p)}"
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
            f"at the {what} Gouraud's mean ΔE00 is {_fmt(by['gouraud'][f'{g_}_de2000_mean'])} against Phong's "
            f"{_fmt(by['phong'][f'{g_}_de2000_mean'])}" for g_, what in parts) + ".")
    if len(levels) > 1:
        lo, hi = levels[0], levels[-1]
        bits = [f"{mode_label(m)} from {_fmt(_at_level(sweep, m, lo))} ({level_label(lo, c.level_name)}) to "
                f"{_fmt(_at_level(sweep, m, hi))} ({level_label(hi, c.level_name)})" for m in by if _at_level(sweep, m, lo) is not None]
        out.append("Convergence with tessellation (mean ΔE00 vs exact): " + "; ".join(bits) + ".")
    return out


def _ms(row: dict, key: str = "kernel_ms") -> str:
    ci = row.get(f"{key}_ci")
    return f"{_fmt(row[key])} ms" + (f" {_interval_text(ci)}" if ci else "")


def _ties(rows: Sequence[dict], name: str, key: str = "kernel_ms") -> list[str]:
    """Pairs of rows whose times are tied (:func:`compare.timing.tied`), as "A and B" texts."""
    out = []
    for i, a in enumerate(rows):
        for b in rows[i + 1:]:
            if tied(a.get(f"{key}_ci"), b.get(f"{key}_ci")):
                out.append(f"{_what(a, name)} and {_what(b, name)}")
    return out


def _what(r: dict, name: str) -> str:
    return f"{mode_label(r['mode'])}" + (f" {level_label(r['level'], name)}" if r.get("level") else "")


def summary(c: SceneComparison) -> list[str]:
    """The summary's sentences: most accurate mode, the costs (ties said as ties), the
    cheapest configuration per quality, the highlight, the model error's share, the
    equal-time crossover. No sentence claims a difference of time inside the intervals."""
    from ..analysis import cost_order

    s = []
    ranked = sorted(c.modes, key=lambda r: r["de2000_mean"])
    at = f" at the scene's own level ({level_label(c.level, c.level_name)})" if c.level else ""
    s.append(f"Shading error{at}: " + ", ".join(f"{mode_label(r['mode'])} mean ΔE00 {_fmt(r['de2000_mean'])}"
                                                for r in ranked)
             + f"; {mode_label(ranked[0]['mode'])} is the most accurate.")
    if all(r.get("kernel_ms") is not None for r in c.modes):
        text = "Kernel time per frame (median [95 % CI]): " + ", ".join(
            f"{mode_label(r['mode'])} {_ms(r)}" for r in c.modes)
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
                f"{level_label(win['level'], c.level_name)} ({_ms(win)}")
        text += ", less work than the configurations tied with it in time)" if tied_modes else ")"
        text += "".join(f"; {mode_label(e['mode'])} needs {level_label(e['level'], c.level_name)} ({_ms(e)}"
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
            f"{mode_label(r['mode'])} {_ms(r, 'opengl_ms')}" for r in c.modes if r.get("opengl_ms") is not None)
            + f" ({c.environment.get('opengl', 'OpenGL')}; {c.modes[0].get('opengl_clock', 'wall time')}).")
    s += _highlight_sentences(c)
    if c.model_error is not None and c.totals:
        model = c.model_error["rmse"]
        shares = []
        for t, o in zip(c.totals, c.modes):
            denom = model ** 2 + o["rmse"] ** 2
            shares.append(f"{mode_label(t['mode'])} {_fmt(100 * model ** 2 / denom if denom else 0.0)} %")
        s.append(f"Model error (exact local model vs physics, {c.reference('physical')['integrator']}): RMSE "
                 f"{_fmt(model)}, mean ΔE00 {_fmt(c.model_error['de2000_mean'])}; its share of model² + shading² "
                 f"per mode: " + ", ".join(shares) + ".")
    if c.crossover:
        bits = []
        for x in c.crossover:
            if x["crossover_s"] is None:
                bits.append(f"{mode_label(x['mode'])}: not within the spp tried")
            elif x.get("at_first_point"):
                bits.append(f"{mode_label(x['mode'])}: already at its cheapest point ({_fmt(x['crossover_s'])} s, "
                            f"{_fmt(x['time_ratio'])}× the mode's frame time)")
            else:
                bits.append(f"{mode_label(x['mode'])}: after {_fmt(x['crossover_s'])} s "
                            f"({_fmt(x['time_ratio'])}× its frame time)")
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
        if m["key"] in c.maps:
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


# ---- images.exr ------------------------------------------------------------------------------

EXR_MAP_NAMES = {"de2000": "dE2000", "flip": "FLIP", "relative": "relative"}
"""An error map's kind as it ends its layer's name in ``images.exr``."""


def exr_layer_name(entry: dict, own_level=None) -> str:
    """The ``images.exr`` layer of an ``image_index`` entry: the tier (``exact``,
    ``physical``) or ``<mode> <N>x<N>`` (``gouraud 16x16``; the mode alone without a
    tessellation), ASCII so that every EXR tool shows it."""
    if entry["kind"] == "reference":
        return entry["tier"]
    level = own_level if entry.get("own") else entry.get("level")
    return entry["mode"] if level is None else f"{entry['mode']} {level}x{level}"


def exr_layers(c: SceneComparison) -> tuple[dict, dict]:
    """``(layers, metadata)`` of a comparison's ``images.exr``
    (:func:`localmodel.imageio.write_exr_layers`): every image (``exact``, ``physical``,
    ``gouraud 16x16``: linear RGB), the physical variance (``physical variance``, per
    channel), every error map (``<image> dE2000``, ``<image> FLIP``, ``<image> relative``:
    the signed relative error of luminance; the model error's ``exact vs physical dE2000``,
    ...: one channel Y, half float: three significant digits, what a map is read for) and
    every region (``highlight region``: 1 inside, 0 outside, half float). Images and
    variances stay float32.
    ``metadata["shadecmp"]``: layer → ``{"array", "key"}``, the comparison's dict and key
    each layer holds (what :meth:`SceneComparison.read_images` reads back)."""
    images = {e["key"]: e for e in c.image_index}
    layers, index = {}, {}

    def add(name, array, where, key):
        layers[name] = array
        index[name] = {"array": where, "key": key}

    for e in c.image_index:
        if e["key"] in c.images:
            add(exr_layer_name(e, c.level), c.images[e["key"]], "images", e["key"])
    for key, v in getattr(c, "variances", {}).items():
        add(f"{key} variance", v, "variances", key)
    for m in c.map_index:
        if m["key"] in c.maps:
            image = "exact vs physical" if m["against"] == "physical" else exr_layer_name(images[m["image"]], c.level)
            add(f"{image} {EXR_MAP_NAMES.get(m['kind'], m['kind'])}", _half(c.maps[m["key"]]), "maps", m["key"])
    for name, mask in c.regions.items():
        add(f"{name} region", np.asarray(mask, np.float16), "regions", name)
    return layers, {"shadecmp": {"scene": c.name, "layers": index}}


def _half(values: np.ndarray) -> np.ndarray:
    """``values`` as float16: finite magnitudes beyond half's range clipped to ±65504, NaN
    and ±Inf kept."""
    a = np.asarray(values, np.float32)
    return np.where(np.isfinite(a), np.clip(a, -65504.0, 65504.0), a).astype(np.float16)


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
        from ..analysis import pareto_front

        figs.append({"file": "work.png", "title": "Shading error against work, with the Pareto front",
                     "caption": "Work: light evaluations × the lighting kernel's IR flops per evaluation; "
                                "machine-independent.", "plot": "error_vs_time",
                     "args": {"rows": c.sweep, "metric": "de2000_mean", "cost": "flops_per_frame",
                              "front": pareto_front(c.sweep, cost="flops_per_frame"),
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
        from ..analysis import debiased_rmse

        totals = [{**r, "rmse_debiased": debiased_rmse(r["rmse"], r.get("noise_rmse"))} for r in c.totals]
        figs.append({"file": "equal-time.png", "title": "Equal time against physics",
                     "caption": "Local modes: their frame time (visibility + warm shading) and total error; path "
                                "tracer: its own error at increasing spp, each an independent render, timed end to "
                                "end once (no interval: a point can sit off the curve's trend by the machine's load).",
                     "plot": "error_vs_time",
                     "args": {"rows": totals, "metric": "rmse_debiased", "cost": "frame_ms", "curve": c.path_tracer,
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
        stderr = f"{_fmt(e['rms'])} RMS, {_fmt(e['p99'])} p99" + (" (capped)" if e["capped"] else "")
    notes = list(r["notes"]) + (["from the cache"] if r.get("cached") else [])
    if r.get("target") is not None:
        notes.insert(0, f"standard error target {_fmt(r['target'])} RMS: {r['target_why']}")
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
                   f"{_fmt(phys['stderr']['rms'])} RMS over lit pixels at {phys['spp']} spp."),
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
                    f"{_fmt(sm['float32_max_rel_err_ok_rows'])} (bound {sm['float32_bound']:g}). `shadecmp "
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
    tables = [_mode_table(c.modes, "Shading error against the exact tier, at the scene's tessellation", ERROR_NOTE),
              _cost_table(c.modes, "Cost of each mode at the scene's tessellation: work, and time with intervals",
                          f"{WORK_NOTE} {TIMING_NOTE}")]
    if c.sweep:
        tables.append(_equal_quality_table(c.equal_quality,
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
                             _time("kernel ms", "kernel_ms")], sweep["rows"], mark_best=False))
    if c.stability:
        tables += _stability_tables(c.stability)
    report = {"title": f"shadecmp: {c.name}", "subtitle": c.scene.get("description", ""), "summary": summary(c),
              "images": _images(c), "error_maps": [{"label": m["label"], "file": m["file"]} for m in maps],
              "tables": tables, "plots": [{"title": f["title"], "file": f["file"], "caption": f["caption"]}
                                          for f in figures],
              "references": [_reference_entry(r) for r in c.references],
              "reproduce": {"command": c.settings.command, "scene_text": c.scene["text"]},
              "environment": c.environment}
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
        tables.append(_equal_quality_table(c.equal_quality,
                                           "Equal quality: the cheapest configuration reaching a mean ΔE00"))
    if c.model_error is not None:
        tables += _physics_tables(c)
    view = {"title": f"shadecmp: {c.name}", "subtitle": c.scene.get("description", ""), "summary": summary(c),
            "tables": tables}
    if strip_png:
        view["strip"] = {"png": strip_png, "caption": strip_images(c)[1]}
    return view


# ---- A study's page -------------------------------------------------------------------------

def _show(v) -> str:
    if isinstance(v, (list, tuple)):
        return "(" + ", ".join(_show(x) for x in v) + ")"
    return f"{v:g}" if isinstance(v, float) else str(v)


def _study_summary(s: StudyComparison) -> list[str]:
    tk = s.tasks
    out = [f"{len(s.scenes)} scene{'s' if len(s.scenes) > 1 else ''}, {tk['total']} tasks: {tk['computed']} "
           f"computed in this run, {tk['reused']} reused from earlier runs, {tk['failed']} failed, {tk['retried']} "
           f"retried. Executor: {s.executor}.",
           f"Mitsuba variant {s.variant['used']} ({s.variant['why']})."]
    if len(s.machines) > 1:
        out.append(f"Timings come from {len(s.machines)} machine/variant combinations: "
                   + "; ".join(m["timing_group"] for m in s.machines)
                   + ". They are never plotted on one axis: each time plot and Pareto table is for one.")
    elif s.machines:
        m = s.machines[0]
        out.append(f"Timings: {m['timing_group']}, {m['processes']} worker process{'es' if m['processes'] > 1 else ''}"
                   " running concurrently; times measured while other tasks ran on the same cores.")
    if s.lost_workers:
        n = len(s.lost_workers)
        out.append(f"{n} worker{'s' if n > 1 else ''} died during the study; Dask ran their tasks again elsewhere "
                   "(table 'Lost workers').")
    failed = [f for f in s.failures if f["final"]]
    if failed:
        out.append(f"{len(failed)} task{'s' if len(failed) > 1 else ''} failed after their retries and are left out "
                   "of the plots; the table 'Failures' says why, and running the study again retries them.")
    return out


def _study_reference(r: dict) -> dict:
    """One study scene's references of one tier (one per grid point) as a page entry."""
    res = r["results"]
    spps = sorted({x["spp"] for x in res if x.get("spp") is not None})
    errs = [(x.get("stderr") or {}).get("rms") for x in res if (x.get("stderr") or {}).get("rms") is not None]
    notes = list(dict.fromkeys(n for x in res for n in x.get("notes", [])))
    notes.insert(0, f"{len(res)} reference{'s' if len(res) > 1 else ''} ({r['scene']}, one per grid point); "
                    "seconds: their total render time")
    if r["tier"] == "physical":
        q = r["quality"]
        notes.insert(1, f"asked: {q['spp']} spp" if "spp" in q else
                     f"asked: RMS standard error {q['stderr']} (max {q['max_spp']} spp)")
    return {"tier": r["tier"], "integrator": ", ".join(sorted({x["integrator"] for x in res})),
            "spp": (f"{spps[0]}" if len(spps) == 1 else f"{spps[0]}–{spps[-1]}") if spps else None,
            "stderr": (f"{_fmt(min(errs))}–{_fmt(max(errs))} RMS" if len(errs) > 1 else f"{_fmt(errs[0])} RMS")
            if errs else None,
            "seconds": round(sum(x.get("seconds") or 0 for x in res), 3), "notes": notes}


def _slug(text) -> str:
    from localmodel._files import safe_name

    return safe_name(str(text), "x").lower()


def study_page(s: StudyComparison) -> tuple[dict, list[dict]]:
    """``(report, figures)`` of a study's page (no images, no error maps)."""
    primary = s.metrics[0]
    report = {"title": f"Study: {s.name}", "subtitle": s.description or None, "summary": _study_summary(s),
              "tables": [], "plots": [], "references": [_study_reference(r) for r in s.references],
              "sections_order": ["summary", "tables", "plots"]}
    figures = []

    def figure(file, heading, plot, caption=None, **args):
        figures.append({"file": file, "title": heading, "caption": caption, "plot": plot, "args": args})

    for sc in s.scenes:
        label = sc["label"]
        for tier, trows in sc["by_tier"].items():
            what = "shading error (vs exact)" if tier == "exact" else "total error (vs physical)"
            for metric in s.metrics:
                for name, values in sc["grid"]:
                    if len(values) >= 2:
                        figure(f"param-{_slug(label)}-{tier}-{_slug(metric)}-{_slug(name)}.png",
                               f"{label}: {metric_label(metric)} against {name} ({tier} reference)", "grid_plot",
                               "Each point: the mean over the other grid parameters; one line per mode and "
                               "tessellation level (darker: finer).", rows=trows, name=name, metric=metric,
                               title=f"{label}: {what} per {name}")
                if len({r["level"] for r in trows}) > 1:
                    figure(f"tess-{_slug(label)}-{tier}-{_slug(metric)}.png",
                           f"{label}: {metric_label(metric)} against tessellation ({tier} reference)",
                           "error_vs_tessellation", rows=sc["aggregated"][tier][metric], metric=metric,
                           title=f"{label}: mean over the grid, {tier} reference")
        ptier = sc["primary_tier"]
        groups = sc["groups"]
        for gi, g in enumerate(groups):
            agg, timing = g["rows"], g["timing"]
            caption = f"Error averaged over the grid against the kernel time (median over the grid, the interval " \
                      f"that holds every point's), {ptier} reference. Timings: {timing}."
            if len(groups) > 1:
                caption += (f" This scene's results were timed on {len(groups)} machine/variant combinations; each "
                            "has its own plot, as their times are not comparable.")
            figure(f"time-{_slug(label)}-{gi}.png", f"{label}: error against time with the Pareto front"
                   + (f" ({timing})" if len(groups) > 1 else ""), "error_vs_time", caption, rows=agg, metric=primary,
                   front=g["pareto"], cost="kernel_ms", xlabel="kernel time per frame (ms)",
                   title=f"{label}: timed with {timing}\nlabels: tessellation level")
            if gi == 0:
                from ..analysis import pareto_front

                figure(f"work-{_slug(label)}.png", f"{label}: error against work with the Pareto front",
                       "error_vs_time", "Work: light evaluations × IR flops per evaluation (machine-independent).",
                       rows=agg, metric=primary, front=pareto_front(agg, cost="flops_per_frame", error=primary),
                       cost="flops_per_frame", xlabel="lighting flops per frame",
                       title=f"{label}: labels: tessellation level")
            points = agg[0]["points"]
            report["tables"].append(table(
                f"{label}: Pareto front ({metric_label(primary)} averaged over {points} grid point"
                f"{'s' if points > 1 else ''}, {ptier} reference; timed with {timing})",
                [Column("mode", lambda r: mode_label(r["mode"])), Column("level", "level"),
                 Column("triangles", "triangles"), Column("flops / frame", "flops_per_frame"),
                 _time("kernel ms (median over the grid)", "kernel_ms"),
                 Column("tied in time with", lambda r: ", ".join(r.get("tied_with", [])) or "—"),
                 Column(primary, primary)], g["pareto"], mark_best=False))
            if s.thresholds:
                report["tables"].append(_equal_quality_table(
                    g["equal_quality"], f"{label}: equal quality, the cheapest level whose {primary} averaged over the "
                                        f"grid is at most the threshold (timed with {timing})", primary))
            if gi == 0:
                best = min(agg, key=lambda r: r[primary])
                report["summary"].append(
                    f"{label}: the most accurate configuration, averaged over the grid, is {mode_label(best['mode'])}"
                    + (f" at level {best['level']}" if best["level"] is not None else "")
                    + f" ({primary} {_fmt(best[primary])} against {ptier}, kernel {_ms(best)}).")
        if sc["model_error"]:
            pnames = [n for n, _ in sc["grid"]]
            report["tables"].append(table(
                f"{label}: model error (exact against physical) per grid point",
                [*(Column(n, lambda r, n=n: _show(r[f"param:{n}"])) for n in pnames), Column("RMSE", "rmse", "min"),
                 Column("mean ΔE00", "de2000_mean", "min"), Column("significant", "significant")], sc["model_error"]))

    rows = s.evaluations
    if 0 < len(rows) <= 400:
        params = [Column(n, lambda r, n=n: _show(r[f"param:{n}"]) if r.get(f"param:{n}") is not None else None)
                  for n in s.grid_names]
        report["tables"].append(table(
            "Every evaluation",
            [Column("scene", "scene"), *params, Column("tier", "tier"), Column("mode", "mode"), Column("level", "level"),
             *(Column(m, m) for m in s.metrics), Column("flops / frame", "flops_per_frame"),
             _time("kernel ms", "kernel_ms"),
             Column("status", lambda r: r["status"] if r["status"] == "done" else f"failed: {r['error']}")],
            rows, note="Also in results.csv, with every column.", mark_best=False))
    if s.failures:
        report["tables"].append(table(
            "Failures", [Column("task", "task"), Column("attempts failed", lambda f: len(f["errors"])),
                         Column("final", lambda f: "yes" if f["final"] else "no (then succeeded)"),
                         Column("last error", lambda f: (f["errors"][-1] if f["errors"] else f["error"])[:300])],
            s.failures, note="Every failed attempt; a task that failed its last attempt is left out of the plots and "
                             "run again next time.", mark_best=False))
    if s.lost_workers:
        report["tables"].append(table(
            "Lost workers", [Column("worker", "worker"),
                             Column("tasks it was running", lambda w: ", ".join(w["processing"]) or "—"),
                             Column("results it held", lambda w: ", ".join(w["lost_results"]) or "—")], s.lost_workers,
            note="Workers that died while the study ran (not closed by it). Dask ran their tasks, and recomputed the "
                 "results they held, on other workers.", mark_best=False))
    report["plots"] = [{"title": f["title"], "file": f["file"], "caption": f["caption"]} for f in figures]
    report["environment"] = s.environment
    report["reproduce"] = {"command": s.command, "scene_text": s.text}
    return report, figures
