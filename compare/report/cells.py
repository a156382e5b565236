"""The report's words and cells: labels of modes, tiers and levels, numbers as text, and
tables built from column specifications (what :mod:`compare.report.build`, the model
error's section and a study's page share). Plain data in, plain data out.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

from ..metrics import METRICS, metric_label
from .html import format_cell

__all__ = ["MODE_LABELS", "TIER_LABELS", "Column", "table", "mode_label", "level_label", "number_text",
           "parameter_text", "interval_text", "metric_column", "time_cell", "time_column"]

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


def parameter_text(v) -> str:
    """A study parameter's value as a label: ``0.5``, ``(4, 8)``."""
    if isinstance(v, (list, tuple)):
        return "(" + ", ".join(parameter_text(x) for x in v) + ")"
    return f"{v:g}" if isinstance(v, float) else str(v)


def number_text(x) -> str:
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


def metric_column(key: str, title: str | None = None) -> Column:
    return Column(title or metric_label(key), key, _better(key))


def interval_text(ci) -> str:
    return f"[{number_text(ci[0])}, {number_text(ci[1])}]"


def time_cell(row: dict, key: str):
    """A time as its median with the interval beside it (a cell), or None."""
    if row.get(key) is None:
        return None
    ci = row.get(f"{key}_ci")
    suffix = interval_text(ci) if ci else None
    capped = row.get("capped" if key != "opengl_ms" else "opengl_capped")
    settled = key == "opengl_ms" and row.get("opengl_stop") == "settled"
    if capped:
        suffix = (suffix or "") + " capped"
    title = "median [95 % confidence interval]"
    if capped:
        title += " (the run cap was reached first)"
    elif settled:
        title += f" from {row.get('opengl_runs')} frames: no tighter interval would change the front or its ties"
    return {"value": row[key], "suffix": suffix, "title": title}


def time_column(title: str, key: str) -> Column:
    return Column(title, lambda r, key=key: time_cell(r, key))
