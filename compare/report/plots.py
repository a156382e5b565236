"""Every figure of the reports (matplotlib, no pyplot state): error maps with colour bars,
error against tessellation, against time with the Pareto front and the path tracer's
curve, per parameter value, and per grid parameter of a study.

Every function takes rows (plain dicts, :mod:`compare.analysis`) or an array, and writes
one PNG whole or not at all (:func:`localmodel._files.atomic_write`); it returns the path.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

# Figures are made as matplotlib.figure.Figure objects and saved directly: no pyplot, no
# backend chosen here (choosing "Agg" at import would switch off a notebook's inline plots).
import numpy as np
from matplotlib import colormaps
from matplotlib.figure import Figure

from localmodel._files import atomic_write

from ..metrics import JND_CIEDE2000, metric_label
from .cells import parameter_text

__all__ = ["error_map", "error_vs_tessellation", "error_vs_time", "parameter_plot", "grid_plot", "decomposition_bars",
           "part_maps", "COLOURS", "MARKERS"]

COLOURS = {"flat": "#1b9e77", "gouraud": "#d95f02", "phong": "#7570b3", "path tracer": "#444444",
           "exact": "#e7298a"}
MARKERS = {"flat": "s", "gouraud": "o", "phong": "^"}
DPI = 90


def _figure(width: float, height: float) -> tuple[Figure, object]:
    """A figure with one axes at fixed margins (in inches: room for tick labels like 10⁻⁴,
    an axis label and a title). A layout engine would fit them tighter, at most of a
    figure's drawing time."""
    fig = Figure(figsize=(width, height), dpi=DPI)
    left, right, bottom, top = 0.85, 0.15, 0.6, 0.35
    return fig, fig.add_axes((left / width, bottom / height, 1 - (left + right) / width, 1 - (bottom + top) / height))


def _save(fig: Figure, path: str) -> str:
    return atomic_write(path, lambda tmp: fig.savefig(tmp, format="png", pil_kwargs={"compress_level": 6}))


def _modes(rows):
    return list(dict.fromkeys(r["mode"] for r in rows))


def _positive(rows, x, y):
    return [r for r in rows if r.get(x) and r.get(y) and r[x] > 0 and r[y] > 0]


def error_map(path: str, values, *, title: str, label: str, cmap: str | None = None, vmin: float | None = None,
              vmax: float | None = None, symmetric: bool = False) -> str:
    """
    Write an (H, W) error map as a PNG with a labelled colour bar.

    Parameters
    ----------
    path
        Output ``.png`` path; its folder must exist.
    values
        (H, W) map; NaN (uncompared pixels) is drawn in neutral grey (0.5, 0.5, 0.5).
    title, label
        Figure title and colour bar label (say the unit, e.g. ``"ΔE00"``).
    cmap
        Matplotlib colormap name. Default ``"magma"``, or ``"RdBu_r"`` when ``symmetric``.
    vmin, vmax
        Colour range; default the finite values' range. Values beyond it take the end
        colours, and the colour bar gets an arrow on that side.
    symmetric
        For signed maps: the range is made symmetric about 0 (±max of the given limits,
        else ±max |value|) so that 0 sits at the diverging colormap's centre.
    """
    v = np.asarray(values, dtype=np.float64)
    if v.ndim != 2:
        raise ValueError(f"values: expected an (H, W) map, found shape {v.shape}")
    finite = v[np.isfinite(v)]
    if symmetric:
        given = [abs(float(t)) for t in (vmin, vmax) if t is not None]
        half = max(given) if given else (float(np.max(np.abs(finite))) if finite.size else 1.0)
        half = half if half > 0.0 else 1.0
        vmin, vmax = -half, half
    else:
        vmin = float(vmin) if vmin is not None else (float(finite.min()) if finite.size else 0.0)
        vmax = float(vmax) if vmax is not None else (float(finite.max()) if finite.size else 1.0)
    below = bool(finite.size and finite.min() < vmin)
    above = bool(finite.size and finite.max() > vmax)
    extend = {(False, False): "neither", (True, False): "min", (False, True): "max", (True, True): "both"}[(below, above)]
    colormap = colormaps[cmap or ("RdBu_r" if symmetric else "magma")].with_extremes(bad=(0.5, 0.5, 0.5, 1.0))
    # Fixed axes rather than a layout engine: a report draws a map per mode, level and kind,
    # and constrained layout's passes took most of each figure's time.
    fig = Figure(figsize=(5.6, 4.2), dpi=DPI)
    ax = fig.add_axes((0.02, 0.03, 0.74, 0.87))
    shown = ax.imshow(v, cmap=colormap, vmin=vmin, vmax=vmax, interpolation="nearest")
    ax.set_title(title)
    ax.set_xticks([])
    ax.set_yticks([])
    fig.colorbar(shown, cax=fig.add_axes((0.80, 0.08, 0.035, 0.78)), label=label, extend=extend)
    return _save(fig, path)


def decomposition_bars(parts: Sequence[dict], path: str) -> str:
    """The model error's parts (:func:`reference.decompose`'s, in the chain's order) as
    horizontal bars of their share of Σ‖part‖² (percent); a part within noise of zero is
    drawn hollow, and each bar is labelled with its mean ΔE00 against the step before."""
    fig, ax = _figure(7.2, 0.55 + 0.32 * len(parts) + 0.95)
    y = np.arange(len(parts))[::-1]
    shares = [100 * p["share"] for p in parts]
    for yi, p, share in zip(y, parts, shares):
        hollow = p["within_noise"]
        ax.barh(yi, share, color="none" if hollow else "#7570b3", edgecolor="#7570b3", height=0.7)
        de = p.get("de2000_mean")
        text = ("within noise" if hollow else f"{share:.3g} %") + (f", ΔE00 {de:.3g}" if de is not None else "")
        ax.text(share + 1.0, yi, text, va="center", fontsize=8)
    ax.set_yticks(y, [p["label"] for p in parts], fontsize=8)
    ax.set_xlim(0, 130)
    ax.set_xticks([0, 25, 50, 75, 100])
    ax.set_xlabel("share of Σ‖part‖² (%)")
    ax.set_title("where the model error comes from (exact tier at the top)", fontsize=9)
    fig.subplots_adjust(left=0.38)
    ax.set_position((0.38, ax.get_position().y0, 0.58, ax.get_position().height))
    return _save(fig, path)


def part_maps(maps: Sequence, labels: Sequence[str], path: str, q: float = 99.5) -> str:
    """Each part's (H, W) signed map (the change of luminance it makes) side by side, on
    one symmetric scale (± the ``q`` percentile of |value| over all of them), diverging
    colours, NaN in grey, one colour bar."""
    values = [np.asarray(m, dtype=np.float64) for m in maps]
    finite = np.concatenate([np.abs(v[np.isfinite(v)]) for v in values]) if values else np.zeros(0)
    half = float(np.percentile(finite, q)) if finite.size else 1.0
    half = half if half > 0 else 1.0
    cols = min(4, len(values))
    rows = -(-len(values) // cols)
    h, w = values[0].shape
    cell = 2.2
    fig = Figure(figsize=(cols * cell + 0.9, rows * cell * h / w + 0.35 * rows), dpi=DPI)
    colormap = colormaps["RdBu_r"].with_extremes(bad=(0.5, 0.5, 0.5, 1.0))
    shown = None
    for k, (v, label) in enumerate(zip(values, labels)):
        ax = fig.add_subplot(rows, cols, k + 1)
        shown = ax.imshow(v, cmap=colormap, vmin=-half, vmax=half, interpolation="nearest")
        ax.set_title(label, fontsize=7)
        ax.set_xticks([])
        ax.set_yticks([])
    fig.subplots_adjust(left=0.01, right=0.86, bottom=0.02, top=0.9, wspace=0.05, hspace=0.3)
    fig.colorbar(shown, cax=fig.add_axes((0.89, 0.1, 0.025, 0.75)), label="ΔY (linear)", extend="both")
    return _save(fig, path)


def error_vs_tessellation(rows: Sequence[dict], path: str, metric: str = "de2000_mean", title: str = "",
                          xlabel: str = "slices = stacks, or sides = rings") -> str:
    """Log-log: the metric against the level (a tessellation, or a mesh's triangle
    count), one line per mode."""
    fig, ax = _figure(6.0, 4.2)
    for mode in _modes(rows):
        pts = sorted((r["level"], r[metric]) for r in _positive(rows, "level", metric) if r["mode"] == mode)
        if pts:
            ax.plot(*zip(*pts), marker=MARKERS.get(mode, "o"), color=COLOURS.get(mode), label=mode)
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel(f"level ({xlabel})" if xlabel != "triangles" else "triangles")
    ax.set_ylabel(metric_label(metric))
    if metric.endswith("de2000_mean"):
        ax.axhline(JND_CIEDE2000, color="#999", lw=0.8, ls="--")
        ax.text(ax.get_xlim()[0], JND_CIEDE2000, " 1 JND (2.3)", va="bottom", fontsize=8, color="#666")
    ax.set_title(title, fontsize=10)
    ax.grid(True, which="both", alpha=0.25)
    ax.legend(frameon=False)
    return _save(fig, path)


def error_vs_time(rows: Sequence[dict], path: str, metric: str = "de2000_mean", cost: str = "shade_ms",
                  front: Sequence[dict] | None = None, curve: Sequence[dict] | None = None,
                  title: str = "", xlabel: str | None = None) -> str:
    """Log-log: the metric against a cost per configuration (labelled with its level; a
    time's 95 % interval, ``<cost>_ci``, as a horizontal bar), the Pareto front as a step
    line, and optionally the path tracer's own curve."""
    fig, ax = _figure(6.4, 4.4)
    for mode in _modes(rows):
        pts = [r for r in _positive(rows, cost, metric) if r["mode"] == mode]
        ax.scatter([r[cost] for r in pts], [r[metric] for r in pts], marker=MARKERS.get(mode, "o"),
                   color=COLOURS.get(mode), label=mode, zorder=3)
        bars = [r for r in pts if r.get(f"{cost}_ci")]
        if bars:                                        # the interval of each time
            ax.errorbar([r[cost] for r in bars], [r[metric] for r in bars], fmt="none", ecolor=COLOURS.get(mode),
                        alpha=0.6, lw=0.8, zorder=2,
                        xerr=[[r[cost] - r[f"{cost}_ci"][0] for r in bars], [r[f"{cost}_ci"][1] - r[cost] for r in bars]])
        for r in pts:
            if r.get("level") is not None:
                ax.annotate(str(r["level"]), (r[cost], r[metric]), fontsize=6.5, color="#555",
                            xytext=(3, 2), textcoords="offset points")
    if front:
        ax.step([r[cost] for r in front], [r[metric] for r in front], where="post", color="#000", lw=0.8, alpha=0.6,
                label="Pareto front", zorder=2)
    if curve:
        pts = sorted((c["frame_ms"], c[metric]) for c in curve if c[metric] > 0)
        if pts:
            ax.plot(*zip(*pts), color=COLOURS["path tracer"], marker=".", lw=1.2, label="path tracer (by spp)")
            for c in curve:
                if c[metric] > 0:
                    ax.annotate(f"{c['spp']}", (c["frame_ms"], c[metric]), fontsize=6.5, color="#444",
                                xytext=(3, -8), textcoords="offset points")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel(xlabel or cost)
    ax.set_ylabel(metric_label(metric))
    ax.set_title(title, fontsize=10)
    ax.grid(True, which="both", alpha=0.25)
    ax.legend(frameon=False, fontsize=8)
    return _save(fig, path)


def parameter_plot(rows: Sequence[dict], path: str, metric: str = "de2000_mean", title: str = "") -> str:
    """The metric against a swept parameter's value, one line per mode."""
    fig, ax = _figure(6.0, 4.0)
    for mode in _modes(rows):
        pts = sorted((r["value"], r[metric]) for r in rows if r["mode"] == mode)
        ax.plot(*zip(*pts), marker=MARKERS.get(mode, "o"), color=COLOURS.get(mode), label=mode)
    ax.set_xlabel(rows[0]["parameter"] if rows else "")
    ax.set_ylabel(metric_label(metric))
    ax.set_title(title, fontsize=10)
    ax.grid(True, alpha=0.25)
    ax.legend(frameon=False)
    return _save(fig, path)


def _hashable(v):
    return tuple(v) if isinstance(v, list) else v


def grid_plot(rows: Sequence[dict], path: str, name: str, metric: str, title: str = "") -> str:
    """A study's metric against one grid parameter (``param:<name>`` of its rows): a line
    per (mode, level), each point the mean over the other grid parameters."""
    values = list(dict.fromkeys(_hashable(r[f"param:{name}"]) for r in rows))
    numeric = all(isinstance(v, (int, float)) for v in values)
    xs = sorted(values) if numeric else values
    levels = sorted({r["level"] for r in rows if r["level"] is not None})
    fig, ax = _figure(6.4, 4.2)
    for mode in _modes(rows):
        for j, level in enumerate(levels or [None]):
            pts = []
            for k, v in enumerate(xs):
                got = [r[metric] for r in rows if r["mode"] == mode and r["level"] == level
                       and _hashable(r[f"param:{name}"]) == v and r.get(metric) is not None
                       and math.isfinite(r[metric])]
                if got:
                    pts.append((v if numeric else k, sum(got) / len(got)))
            if pts:
                alpha = 0.35 + 0.65 * (j + 1) / max(1, len(levels or [None]))
                ax.plot(*zip(*pts), marker=MARKERS.get(mode, "o"), color=COLOURS.get(mode, "#333"), alpha=alpha,
                        label=f"{mode}" + (f" {level}" if level is not None else ""))
    if not numeric:
        ax.set_xticks(range(len(xs)))
        ax.set_xticklabels([parameter_text(v) for v in xs], rotation=30, fontsize=7, ha="right")
    ys = [r[metric] for r in rows if r.get(metric) is not None and r[metric] > 0]
    if ys and max(ys) / min(ys) > 30:
        ax.set_yscale("log")
    ax.set_xlabel(name)
    ax.set_ylabel(metric_label(metric))
    ax.set_title(title, fontsize=10)
    ax.grid(True, which="both", alpha=0.25)
    ax.legend(frameon=False, fontsize=7, ncol=2)
    return _save(fig, path)
