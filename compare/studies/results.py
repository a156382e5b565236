"""A study's results: the table (``results.csv``), its sidecar (``results.json``), and the
:class:`~compare.comparison.StudyComparison` its report presents."""

from __future__ import annotations

import csv
import io
import json
import math
import os
import statistics
import time

from localmodel._files import atomic_write, plain, to_json

from ..comparison import StudyComparison
from ..metrics import METRICS
from ..rows import equal_quality, pareto_front
from ..timing import environment
from .plan import Plan

__all__ = ["RUN_FIELDS", "TIMING_FIELDS", "aggregate", "machines", "rows", "study_comparison", "write_results"]

STUDY_METRICS = tuple(m.name for m in METRICS.values() if m.scalar)

TIMING_FIELDS = ("first_s", "kernel_ms", "kernel_ms_ci", "host_ms", "host_ms_ci", "shade_ms", "shade_ms_ci",
                 "runs", "capped", "launches", "visibility_s", "setup_s", "frame_ms", "frame_ms_ci", "opengl_ms",
                 "opengl_ms_ci", "opengl_runs", "opengl_capped", "opengl_stop", "seconds")
"""Result fields that are measured times, or depend on what the process ran before (a
call's kernel ``launches``: a frame's capacities come from the previous frame of the same
structure): they differ between runs of the same task."""

RUN_FIELDS = ("host", "hardware", "pid", "worker", "threads", "reused", "attempts", "finished")
"""Result fields that say where and when a task ran: they differ between runs too."""

_CONTEXT = ("study", "scene", "scene_name", "kind", "tier", "mode", "level", "status", "error")
_TAIL = ("triangles", "precision", "samples", "runs", "pixels", "noise_rmse", "significant", "significant_share",
         "silhouette_pixels", "silhouette_share", "object_edge_pixels", "max_error_pixel")


def rows(plan: Plan, out) -> list[dict]:
    """One row per evaluation and model error of the plan (in plan order), with the grid
    point as ``param:<name>`` columns; failed tasks keep a row with their error."""
    rows = []
    params = list(dict.fromkeys(n for sc in plan.study.scenes for n, _ in sc.grid))
    for task in plan.tasks.values():
        if task.kind == "reference":
            continue
        rec = out.records.get(task.key)
        for e in task.entries:
            row = {"study": plan.study.name, "scene": e["scene"], "scene_name": e["scene_name"], "kind": task.kind,
                   "tier": e["tier"], "mode": e.get("mode"), "level": e.get("level"),
                   "status": "done" if rec else "failed",
                   "error": None if rec else out.failed.get(task.key, "not run (interrupted)")}
            for n in params:
                v = e["point"].get(n)
                row[f"param:{n}"] = list(v) if isinstance(v, tuple) else v
            if rec:
                result = dict(rec["result"])
                for k in ("scene", "reference", "mode"):
                    result.pop(k, None)
                if task.kind == "evaluate":
                    row["level"] = result.pop("level", row["level"])
                row.update(result)
                run = rec["run"]
                row.update({"variant": rec["versions"].get("variant"), "host": run.get("host"),
                            "hardware": run.get("hardware"), "pid": run.get("pid"), "worker": run.get("worker"),
                            "threads": run.get("threads"), "attempts": run.get("attempts"),
                            "finished": run.get("finished"), "reused": task.key in out.reused})
            row["key"] = task.key
            row["reference_key"] = task.deps[0] if task.kind == "evaluate" else None
            rows.append(row)
    order = {sc.label: i for i, sc in enumerate(plan.study.scenes)}
    rows.sort(key=lambda r: (order[r["scene"]], r["kind"] != "evaluate"))     # stable: plan order within
    return rows


def _csv_cell(v):
    if v is None:
        return ""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (list, tuple, dict)):
        return json.dumps(v)
    return repr(v) if isinstance(v, float) else v


def _columns(rows: list[dict]) -> list[str]:
    seen = list(dict.fromkeys(k for r in rows for k in r))
    params = [k for k in seen if k.startswith("param:")]
    metrics = [k for k in STUDY_METRICS if k in seen]
    timing = [k for k in TIMING_FIELDS if k in seen]
    run = ["variant"] + [k for k in RUN_FIELDS if k in seen]
    fixed = set(_CONTEXT) | set(params) | set(metrics) | set(timing) | set(run) | {"key", "reference_key"}
    tail = [k for k in _TAIL if k in seen]
    other = sorted(k for k in seen if k not in fixed and k not in tail)
    return [*_CONTEXT, *params, *metrics, *other, *tail, *timing, *run, "key", "reference_key"]


def write_results(out_dir: str, plan: Plan, out, rows: list[dict], summary: dict, command) -> None:
    """``out_dir/results.csv`` (one row per evaluation and model error) and
    ``out_dir/results.json`` (the settings, versions, machines, tasks, references)."""
    cols = _columns(rows)
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(cols)
    for r in rows:
        w.writerow([_csv_cell(r.get(c)) for c in cols])
    atomic_write(os.path.join(out_dir, "results.csv"), buf.getvalue())
    refs = []
    for task in plan.tasks.values():
        if task.kind != "reference":
            continue
        rec = out.records.get(task.key)
        for e in task.entries:
            refs.append({"scene": e["scene"], "tier": e["tier"], "point": plain(e["point"]), "key": task.key,
                         "status": "done" if rec else "failed",
                         **({k: rec["result"].get(k) for k in ("integrator", "spp", "seconds", "cached", "notes")}
                            | {"stderr_rms": (rec["result"].get("stderr") or {}).get("rms")} if rec else
                            {"error": out.failed.get(task.key)})})
    sidecar = {
        "study": plan.study.settings(), "command": command, "versions": {**plan.versions, **_dask_versions()},
        "variant": summary["variant"], "executor": summary["executor"], "dashboard": summary["dashboard"],
        "machines": machines(rows), "tasks": summary["tasks"], "failures": summary["failures"],
        "lost_workers": summary["lost_workers"], "references": refs,
        "columns": {"param:<name>": "the grid point's value of <name>",
                    **{k: "a measured time: differs between runs" for k in TIMING_FIELDS},
                    **{k: "where and when the task ran: differs between runs" for k in RUN_FIELDS},
                    "key": "the task's content key (DIR/tasks/<key>.json)",
                    "reference_key": "the key of the reference it was measured against"},
        "identical_across_runs": "every column except those in TIMING_FIELDS and RUN_FIELDS",
        "timing_fields": list(TIMING_FIELDS), "run_fields": list(RUN_FIELDS),
        "written": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
    }
    atomic_write(os.path.join(out_dir, "results.json"), to_json(sidecar))


def _dask_versions() -> dict:
    out = {}
    for name in ("dask", "distributed"):
        try:
            out[name] = __import__(name).__version__
        except ImportError:
            pass
    return out


def machines(rows: list[dict]) -> list[dict]:
    out = {}
    for r in rows:
        if r.get("status") == "done" and r.get("host"):
            m = out.setdefault(_group(r), {"timing_group": _group(r), "variant": r.get("variant"),
                                           "host": r.get("host"), "hardware": r.get("hardware"), "processes": set(),
                                           "results": 0})
            m["processes"].add(r.get("pid"))
            m["results"] += 1
    return [{**m, "processes": len(m["processes"])} for m in out.values()]


# ---- The report's object ----------------------------------------------------------------

def _mean(xs):
    xs = [x for x in xs if x is not None and math.isfinite(x)]
    return sum(xs) / len(xs) if xs else None


WORK_FIELDS = ("triangles", "triangles_covering", "vertices_lit", "fragments", "fragments_lit", "lights",
               "light_evaluations", "interpolated_per_fragment", "flops_per_evaluation", "flops_per_frame")


def aggregate(rows: list[dict], metric: str) -> list[dict]:
    """Per (mode, level): the metric's mean over the grid points, the work counts (their
    mean), and each time's median over the points with the interval that holds every
    point's interval (the conservative pool: more ties, never a false difference); the
    configurations a Pareto front compares."""
    groups: dict = {}
    for r in rows:
        groups.setdefault((r["mode"], r["level"]), []).append(r)
    out = []
    for (mode, level), rs in groups.items():
        m = _mean([r.get(metric) for r in rs])
        if m is None or not any(r.get("kernel_ms") is not None for r in rs):
            continue
        row = {"mode": mode, "level": level, metric: m, "points": len(rs)}
        for w in WORK_FIELDS:
            row[w] = _mean([r.get(w) for r in rs])
        for t in ("kernel_ms", "host_ms", "shade_ms", "frame_ms", "opengl_ms"):
            values = [r[t] for r in rs if r.get(t) is not None]
            if values:
                row[t] = statistics.median(values)
                cis = [r[f"{t}_ci"] for r in rs if r.get(f"{t}_ci")]
                row[f"{t}_ci"] = [min(c[0] for c in cis), max(c[1] for c in cis)] if cis else None
        out.append(row)
    return sorted(out, key=lambda r: (r["mode"], r["level"] or 0))


def _group(row: dict) -> str:
    """The machine and backend a row's timings come from: timings compare only within one."""
    return f"{row.get('variant')} on {row.get('host')} ({row.get('hardware')})"


def study_comparison(plan: Plan, out, rows: list[dict], summary: dict, command: str | None) -> StudyComparison:
    """The study's results as the report presents them: per scene, rows aggregated over
    the grid per (mode, level) and timing group, with their Pareto fronts (against kernel
    time and against work) and equal-quality table; every evaluation; how the study ran."""
    study = plan.study
    primary = study.metrics[0]
    done = [r for r in rows if r["status"] == "done"]
    scenes = []
    for sc in study.scenes:
        srows = [r for r in done if r["scene"] == sc.label and r["kind"] == "evaluate"]
        if not srows:
            continue
        ptier = "exact" if "exact" in sc.tiers else sc.tiers[0]
        by_tier = {t: [r for r in srows if r["tier"] == t] for t in sc.tiers}
        groups = []
        prows = by_tier.get(ptier, [])
        for g in dict.fromkeys(_group(r) for r in prows):
            agg = aggregate([r for r in prows if _group(r) == g], primary)
            if agg:
                groups.append({"timing": g, "rows": agg, "pareto": pareto_front(agg, error=primary),
                               "pareto_work": pareto_front(agg, cost="flops_per_frame", error=primary),
                               "equal_quality": equal_quality(agg, thresholds=study.thresholds, error=primary)
                               if study.thresholds else []})
        scenes.append({"label": sc.label, "tiers": list(sc.tiers), "grid": [(n, list(v)) for n, v in sc.grid],
                       "primary_tier": ptier, "by_tier": by_tier,
                       "aggregated": {t: {m: aggregate(tr, m) for m in study.metrics} for t, tr in by_tier.items()},
                       "groups": groups,
                       "model_error": [r for r in done if r["scene"] == sc.label and r["kind"] == "model_error"]})
    references = []
    for sc in study.scenes:
        for tier in sc.tiers:
            res = [out.records[t.key]["result"] for t in plan.tasks.values() if t.kind == "reference"
                   and t.key in out.records and any(e["scene"] == sc.label and e["tier"] == tier for e in t.entries)]
            if res:
                references.append({"scene": sc.label, "tier": tier, "results": res, "quality": dict(study.quality)})
    env = environment()
    machines_text = "; ".join(f"{m['timing_group']}: {m['processes']} processes, {m['results']} results"
                              for m in machines(rows))
    v = summary["variant"]
    environment_ = {"hardware": f"client: {env['hardware']}" + (f"; results from {machines_text}"
                                                               if machines_text else ""),
                    "backend": f"Mitsuba variant {v['used']} on the workers ({v['why']}); {summary['executor']}",
                    "versions": {**env["versions"], **_dask_versions()}}
    lost = [{**lw, "processing": [plan.tasks[k].title for k in lw["processing"]],
             "lost_results": [plan.tasks[k].title for k in lw["lost_results"]]} for lw in summary["lost_workers"]]
    return StudyComparison(
        name=study.name, description=study.description, metrics=tuple(study.metrics),
        thresholds=tuple(study.thresholds), scenes=scenes, evaluations=[r for r in rows if r["kind"] == "evaluate"],
        tasks=summary["tasks"], failures=summary["failures"], lost_workers=lost, machines=machines(rows),
        variant=v, executor=summary["executor"], references=references, environment=environment_,
        command=command or f"shadecmp study {study.source}",
        text=study.text or json.dumps(study.settings(), indent=1, default=str),
        grid_names=list(dict.fromkeys(n for sc in study.scenes for n, _ in sc.grid)))
