"""Drawing a page's figures and error maps, in worker processes where that pays.

:func:`draw` takes the figures and maps :mod:`compare.report.build` asks for and writes each
PNG (:mod:`compare.report.plots`). A report's 20-odd figures are independent, each a
matplotlib draw and a PNG encode, so with two or more CPUs they are shared among worker
processes (``forkserver``: a server process that imports matplotlib and the plots once, each
worker forked from it). Measured on seed-example-2's report on a 2-core machine, interleaved
(8 figures, 17 maps): two workers take 0.70–1.0× the serial time (median 0.75×); spawned
workers, which each import matplotlib, took 1.2×. ``benchmarks/report_time.py`` measures it.

**Nothing runs beside a timed section.** :func:`draw` returns only when every file is
written and its workers have exited, and it is called only by
:func:`compare.report.write_scene` and :func:`compare.report.write_study`, on a comparison
that :func:`compare.analysis.compare_scene` (or a study) has finished computing: no
worker exists while a time is measured, and none is started before (the pool is made here,
not kept). The forkserver's own server process outlives the first page, blocked on its
socket: it uses no CPU until the next page asks it for workers.

``shadecmp report`` starts that server first (:func:`start`), so that its imports run on
another core while the command does its own, and waits for it (:func:`ready`) before it
computes anything: the server has then imported what it preloads and sits blocked on its
socket, so that nothing of it runs beside a timed section either. This module imports
:mod:`compare.report.plots` (and with it matplotlib) only where it draws, so that the
command can start the server before importing matplotlib itself.
"""

from __future__ import annotations

import multiprocessing
import multiprocessing.forkserver
import os
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor

from ..doctor import cpu_count

__all__ = ["draw", "workers", "start", "ready"]

ENV = "SHADECMP_DRAW_WORKERS"
"""Worker processes for the figures (0 or 1: draw in this process)."""

MIN_JOBS = 6
"""Below this many figures, one process draws them (a worker's start costs about one)."""

PRELOAD = ("compare.report.plots", __name__)
"""What the forkserver's server imports once, before it forks a worker: matplotlib, the
plots and this module."""


def workers() -> int:
    """How many processes draw a page: ``$SHADECMP_DRAW_WORKERS`` if set, else the CPUs
    this process may use, at most 4; 1 where ``forkserver`` is not available (Windows)."""
    if "forkserver" not in multiprocessing.get_all_start_methods():
        return 1
    if os.environ.get(ENV, "").strip():
        return max(1, int(os.environ[ENV]))
    return max(1, min(4, cpu_count()))


def draw(folder: str, figures: Sequence[dict] = (), maps: Sequence[dict] = (), arrays: dict | None = None,
         processes: int | None = None) -> None:
    """Draw :mod:`compare.report.build`'s ``figures`` and error ``maps`` (their arrays in
    ``arrays``, by ``map`` key) into ``folder``; return when all are written.

    ``processes``: how many processes draw (default :func:`workers`); with one, or fewer
    than :data:`MIN_JOBS` figures, this process draws them in order. A figure that fails
    raises its error here, in a worker as in this process.
    """
    jobs = [("figure", folder, f, None) for f in figures] + [("map", folder, m, arrays[m["map"]]) for m in maps]
    n = workers() if processes is None else max(1, processes)
    if n == 1 or len(jobs) < MIN_JOBS:
        for job in jobs:
            _draw_one(job)
        return
    with ProcessPoolExecutor(min(n, len(jobs)), mp_context=_context()) as pool:
        for done in [pool.submit(_draw_one, job) for job in jobs]:
            done.result()


def start() -> None:
    """Start the forkserver's server now and return at once: its process imports
    :data:`PRELOAD` (about a second) while this one goes on. Call :func:`ready` before
    anything is timed. Nothing happens where one process draws (:func:`workers`)."""
    if workers() > 1:
        _context()
        multiprocessing.forkserver.ensure_running()


def ready() -> None:
    """Return once the server :func:`start` began (or a new one) has imported
    :data:`PRELOAD`: a worker forked from it has run and exited. From then on the server is
    blocked on its socket and uses no CPU until :func:`draw` asks it for workers."""
    if workers() > 1:
        worker = _context().Process(target=_nothing, name="shadecmp-draw-ready")
        worker.start()
        worker.join()


def _context():
    context = multiprocessing.get_context("forkserver")
    context.set_forkserver_preload(list(PRELOAD))
    return context


def _nothing() -> None:
    """What :func:`ready`'s worker runs."""


def _draw_one(job: tuple) -> str:
    """One figure or map (a job of :func:`draw`); returns its path."""
    from . import plots                      # matplotlib: imported where a figure is drawn (module docstring)

    kind, folder, spec, values = job
    path = os.path.join(folder, spec["file"])
    if kind == "figure":
        return getattr(plots, spec["plot"])(path=path, **spec["args"])
    os.makedirs(os.path.dirname(path), exist_ok=True)
    return plots.error_map(path, values, title=spec["title"], label=spec["bar"], vmin=spec["vmin"],
                           vmax=spec["vmax"], symmetric=spec["symmetric"], cmap=spec["cmap"])
