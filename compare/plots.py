"""The report's plots (matplotlib, Agg): error against tessellation, against time, per
parameter value, and the equal-time view against the path tracer.

Every function takes rows of :mod:`compare.study` and writes one PNG atomically.
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Sequence

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

__all__ = ["error_vs_tessellation", "error_vs_time", "parameter_plot", "LABELS", "COLOURS"]

LABELS = {"rmse": "RMSE (linear RGB)", "de2000_mean": "mean ΔE00", "de2000_p95": "95th percentile ΔE00",
          "flip_mean": "mean FLIP", "highlight_rmse": "RMSE at the highlight (linear RGB)",
          "highlight_de2000_mean": "mean ΔE00 at the highlight", "rmse_debiased": "RMSE (linear RGB)"}
COLOURS = {"flat": "#1b9e77", "gouraud": "#d95f02", "phong": "#7570b3", "path tracer": "#444444",
           "exact": "#e7298a"}
MARKERS = {"flat": "s", "gouraud": "o", "phong": "^"}


def _save(fig, path: str) -> str:
    folder = os.path.dirname(os.path.abspath(path))
    fd, tmp = tempfile.mkstemp(suffix=".png", dir=folder)
    os.close(fd)
    try:
        fig.savefig(tmp, dpi=90, format="png", pil_kwargs={"compress_level": 3})
        os.replace(tmp, path)
    finally:
        plt.close(fig)
        if os.path.exists(tmp):
            os.unlink(tmp)
    return path


def _modes(rows):
    return list(dict.fromkeys(r["mode"] for r in rows))


def _positive(rows, x, y):
    return [r for r in rows if r.get(x) and r.get(y) and r[x] > 0 and r[y] > 0]


def error_vs_tessellation(rows: Sequence[dict], path: str, metric: str = "de2000_mean", title: str = "") -> str:
    """Log-log: the metric against the tessellation level, one line per mode."""
    fig, ax = plt.subplots(figsize=(6.0, 4.2), layout="constrained")
    for mode in _modes(rows):
        pts = sorted((r["level"], r[metric]) for r in _positive(rows, "level", metric) if r["mode"] == mode)
        if pts:
            ax.plot(*zip(*pts), marker=MARKERS.get(mode, "o"), color=COLOURS.get(mode), label=mode)
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("tessellation (slices = stacks, or sides = rings)")
    ax.set_ylabel(LABELS.get(metric, metric))
    if metric.startswith("de2000"):
        ax.axhline(2.3, color="#999", lw=0.8, ls="--")
        ax.text(ax.get_xlim()[0], 2.3, " 1 JND (2.3)", va="bottom", fontsize=8, color="#666")
    ax.set_title(title, fontsize=10)
    ax.grid(True, which="both", alpha=0.25)
    ax.legend(frameon=False)
    return _save(fig, path)


def error_vs_time(rows: Sequence[dict], path: str, metric: str = "de2000_mean", cost: str = "shade_ms",
                  front: Sequence[dict] | None = None, curve: Sequence[dict] | None = None,
                  curve_metric: str | None = None, title: str = "", xlabel: str | None = None) -> str:
    """Log-log: the metric against run time per configuration (labelled with its level),
    the Pareto front as a step line, and optionally the path tracer's own curve."""
    fig, ax = plt.subplots(figsize=(6.4, 4.4), layout="constrained")
    for mode in _modes(rows):
        pts = [r for r in _positive(rows, cost, metric) if r["mode"] == mode]
        ax.scatter([r[cost] for r in pts], [r[metric] for r in pts], marker=MARKERS.get(mode, "o"),
                   color=COLOURS.get(mode), label=mode, zorder=3)
        for r in pts:
            if r.get("level") is not None:
                ax.annotate(str(r["level"]), (r[cost], r[metric]), fontsize=6.5, color="#555",
                            xytext=(3, 2), textcoords="offset points")
    if front:
        fx = [r[cost] for r in front]
        fy = [r[metric] for r in front]
        ax.step(fx, fy, where="post", color="#000", lw=0.8, alpha=0.6, label="Pareto front", zorder=2)
    if curve:
        cm = curve_metric or metric
        pts = sorted((c["frame_ms"], c[cm]) for c in curve if c[cm] > 0)
        if pts:
            ax.plot(*zip(*pts), color=COLOURS["path tracer"], marker=".", lw=1.2, label="path tracer (by spp)")
            for c in curve:
                if c[cm] > 0:
                    ax.annotate(f"{c['spp']}", (c["frame_ms"], c[cm]), fontsize=6.5, color="#444",
                                xytext=(3, -8), textcoords="offset points")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel(xlabel or ("shading time per frame, warm (ms)" if cost == "shade_ms" else "frame time (ms)"))
    ax.set_ylabel(LABELS.get(metric, metric))
    ax.set_title(title, fontsize=10)
    ax.grid(True, which="both", alpha=0.25)
    ax.legend(frameon=False, fontsize=8)
    return _save(fig, path)


def parameter_plot(rows: Sequence[dict], path: str, metric: str = "de2000_mean", title: str = "") -> str:
    """The metric against a swept parameter's value, one line per mode."""
    fig, ax = plt.subplots(figsize=(6.0, 4.0), layout="constrained")
    name = rows[0]["parameter"] if rows else ""
    for mode in _modes(rows):
        pts = sorted((r["value"], r[metric]) for r in rows if r["mode"] == mode)
        ax.plot(*zip(*pts), marker=MARKERS.get(mode, "o"), color=COLOURS.get(mode), label=mode)
    ax.set_xlabel(name)
    ax.set_ylabel(LABELS.get(metric, metric))
    ax.set_title(title, fontsize=10)
    ax.grid(True, alpha=0.25)
    ax.legend(frameon=False)
    return _save(fig, path)
