"""A study's page: what ``shadecmp study`` found, as tables, sentences and figures.

:func:`study_page` turns a :class:`~compare.comparison.StudyComparison` into the page's
sections and the figures to draw, with :mod:`compare.report.build`'s tables and labels (the
one place numbers become words); ``compare.report.write_study`` draws and writes them.
"""

from __future__ import annotations

from ..comparison import StudyComparison
from ..metrics import metric_label
from .build import equal_quality_table, time_text
from .cells import Column, mode_label, number_text, parameter_text, table, time_column

__all__ = ["study_page"]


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
            "stderr": (f"{number_text(min(errs))}–{number_text(max(errs))} RMS" if len(errs) > 1 else f"{number_text(errs[0])} RMS")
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
                figure(f"work-{_slug(label)}.png", f"{label}: error against work with the Pareto front",
                       "error_vs_time", "Work: light evaluations × IR flops per evaluation (machine-independent).",
                       rows=agg, metric=primary, front=g["pareto_work"],
                       cost="flops_per_frame", xlabel="lighting flops per frame",
                       title=f"{label}: labels: tessellation level")
            points = agg[0]["points"]
            report["tables"].append(table(
                f"{label}: Pareto front ({metric_label(primary)} averaged over {points} grid point"
                f"{'s' if points > 1 else ''}, {ptier} reference; timed with {timing})",
                [Column("mode", lambda r: mode_label(r["mode"])), Column("level", "level"),
                 Column("triangles", "triangles"), Column("flops / frame", "flops_per_frame"),
                 time_column("kernel ms (median over the grid)", "kernel_ms"),
                 Column("tied in time with", lambda r: ", ".join(r.get("tied_with", [])) or "—"),
                 Column(primary, primary)], g["pareto"], mark_best=False))
            if s.thresholds:
                report["tables"].append(equal_quality_table(
                    g["equal_quality"], f"{label}: equal quality, the cheapest level whose {primary} averaged over the "
                                        f"grid is at most the threshold (timed with {timing})", primary))
            if gi == 0:
                best = min(agg, key=lambda r: r[primary])
                report["summary"].append(
                    f"{label}: the most accurate configuration, averaged over the grid, is {mode_label(best['mode'])}"
                    + (f" at level {best['level']}" if best["level"] is not None else "")
                    + f" ({primary} {number_text(best[primary])} against {ptier}, kernel {time_text(best)}).")
        if sc["model_error"]:
            pnames = [n for n, _ in sc["grid"]]
            report["tables"].append(table(
                f"{label}: model error (exact against physical) per grid point",
                [*(Column(n, lambda r, n=n: parameter_text(r[f"param:{n}"])) for n in pnames), Column("RMSE", "rmse", "min"),
                 Column("mean ΔE00", "de2000_mean", "min"), Column("significant", "significant")], sc["model_error"]))

    rows = s.evaluations
    if 0 < len(rows) <= 400:
        params = [Column(n, lambda r, n=n: parameter_text(r[f"param:{n}"]) if r.get(f"param:{n}") is not None else None)
                  for n in s.grid_names]
        report["tables"].append(table(
            "Every evaluation",
            [Column("scene", "scene"), *params, Column("tier", "tier"), Column("mode", "mode"), Column("level", "level"),
             *(Column(m, m) for m in s.metrics), Column("flops / frame", "flops_per_frame"),
             time_column("kernel ms", "kernel_ms"),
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
