"""``shadecmp study``: parameter studies from a TOML description, on one machine or a Dask cluster.

A study crosses scenes × parameter grids × tessellation levels × shading modes × reference
tiers. Each cell is one *task* a worker can redo on its own:

- ``reference`` — one reference (exact or physical) of one scene at one grid point
  (:func:`reference.render`; the references do not depend on the tessellation, so one
  serves every level, as in :func:`compare.analysis.tessellation_sweep`);
- ``evaluate`` — one mode at one tessellation level against one reference
  (:func:`compare.analysis.evaluate_modes` with that single mode: render, time, measure);
- ``model_error`` — exact against physical at one grid point
  (:func:`compare.analysis.model_error`), when a scene has both tiers.

Every task has a content key (:mod:`compare.studies.plan`): the SHA-256 of everything that affects its result (the
scene's :meth:`~localmodel.Scene.to_dict` without its ``source``, the mode, level, tier,
the reference's key and quality settings, precision, samples, timing runs, and
:func:`reference.cache.versions` with the variant the workers run). A finished task is one
JSON file ``DIR/tasks/<key>.json`` (a reference also ``DIR/tasks/<key>.npz``, in the
reference cache's checksummed format), written beside its name and renamed into place. A
restarted study loads every file whose key it needs and runs only the rest; a file of
other settings has another name, so results of different settings never mix.

Execution (:func:`run_study`): Dask distributed — a ``LocalCluster`` sized to the machine
by default (processes, one thread each), ``scheduler="tcp://..."`` for a real cluster —
or, with ``workers=0``, this process alone (no Dask; the same task functions in plan
order). Each worker sets its Mitsuba variant once (a Dask ``WorkerPlugin``, before Dr.Jit
is imported there). Results travel back to the client, which writes the files, so the
workers need no shared folder (``cache_dir`` names a reference cache every worker sees, if
there is one). A task whose worker dies is rescheduled by Dask (the lost workers and the
tasks they held are reported); a task that raises is resubmitted ``retries`` times and
every failed attempt is reported. Results are identical whatever the executor, except the
fields in :data:`~compare.studies.results.TIMING_FIELDS` and
:data:`~compare.studies.results.RUN_FIELDS`.

Output, in ``DIR`` (a folder shadecmp made, or an empty one): ``index.html`` (the report
of :func:`compare.report.write_study`: tables, error against each parameter, against
tessellation, against time with the Pareto front per scene),
``DIR/results.csv`` (one row per evaluation and model error) and ``DIR/results.json`` (the
settings, versions, variant, machines, task counts, failures, lost workers, references).

Modules: :mod:`~compare.studies.description` (the study file), :mod:`~compare.studies.plan`
(tasks and keys), :mod:`~compare.studies.worker` (one task), :mod:`~compare.studies.store`
(finished tasks on disk), :mod:`~compare.studies.execute` (serial or Dask),
:mod:`~compare.studies.results` (the table, the sidecar, the report's object).
"""

import importlib

_EXPORTS = {
    "MATERIAL_FIELDS": "description", "Study": "description", "StudyError": "description",
    "StudyScene": "description", "load_study": "description", "run_study": "execute", "FORMAT": "plan",
    "Plan": "plan", "Task": "plan", "plan_study": "plan", "RUN_FIELDS": "results", "TIMING_FIELDS": "results",
    "ResultStore": "store", "VARIANTS": "worker", "default_workers": "worker", "resolve_variant": "worker",
}
__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    # Lazy, so that a Dask worker importing compare.studies.worker does not import
    # localmodel (and fix the Mitsuba variant) before its variant is chosen.
    if name in _EXPORTS:
        return getattr(importlib.import_module(f".{_EXPORTS[name]}", __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
