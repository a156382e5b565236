"""Run time, measured so that a difference is never noise (docs/design.md §5, "our time").

Every time is the median of repeated warm measurements with a 95 % confidence interval,
repeated until the interval is tight or the cap is reached, and two times are tied when
their intervals come within the tie margin of each other: the statistics and their
constants are :mod:`compare.stats`' (:func:`~compare.stats.median_ci`,
:func:`~compare.stats.tied`, :data:`~compare.stats.TIE_MARGIN`). :func:`budget` applies
the cap's seconds.

A mode's shading, on a kept visibility buffer (:func:`time_modes`), is split in two:

- ``kernel_ms`` — the sum of the execution times of the call's launches (kernels,
  memsets, host functions) as Dr.Jit's kernel history records them: the time the
  technique's work takes on the device;
- ``host_ms`` — the rest of the call's wall time (``shade_ms``): Python tracing, uploads
  and launching, which do not depend on the technique.

``first_s`` is the first call (tracing plus compiling, or loading from Dr.Jit's kernel
cache in ``~/.drjit``); ``visibility_s`` the visibility pass of the buffer (rasterisation
or ray casting) and ``setup_s`` its one-time setup (eye-space transform, acceleration
structure), kept between frames as a GL program keeps its buffers; ``frame_ms`` =
visibility + warm shading. The LLVM backend is asynchronous: every measurement ends with
``dr.sync_thread()``. Times in seconds unless the key ends in ``_ms``. OpenGL's own time of
the same configuration is :func:`time_opengl` (frames of :func:`compare.opengl.time_frames`).
"""

from __future__ import annotations

import os
import platform
import time
from collections.abc import Sequence

import localmodel as lm
from localmodel._platform import VARIANT, dr

from .rows import near_front
from .stats import MAX_RUNS, MAX_SECONDS, converged, median_ci, summary
from .work import frame_flops
from .doctor import cpu_count, cpu_name, diagnose

__all__ = ["GL_FRAMES", "GL_MAX_FRAMES", "GL_MAX_SECONDS", "budget", "first_shade", "time_mode", "time_modes",
           "time_opengl", "time_opengl_rows", "opengl_status", "cpu_name", "cpu_count", "environment"]

GL_FRAMES, GL_MAX_FRAMES, GL_MAX_SECONDS = 6, 30, 1.5
"""OpenGL's frames are dearer (a software rasteriser's frame of 319k triangles takes a
tenth of a second): at least 6 (the fewest a 95 % interval of a median needs), at most 30
or 1.5 s."""
GL_FIRST_FRAMES = 10
"""The frames of every configuration of a sweep before the stopping rule asks which need
more (:func:`time_opengl_rows`): 10, whose 95 % interval is [x₍₂₎, x₍₉₎], where 6 frames'
is their whole range [x₍₁₎, x₍₆₎], which ties nearly everything on a loaded machine."""


def budget(default: float = MAX_SECONDS) -> float:
    """Seconds one measurement may take: ``default``, or ``$SHADECMP_TIMING_BUDGET`` when
    set (the test suite sets it low; the statistics stay the same, the cap comes sooner)."""
    try:
        return min(default, float(os.environ["SHADECMP_TIMING_BUDGET"]))
    except (KeyError, ValueError):
        return default


# ---- The local model's time ----------------------------------------------------------------------

def first_shade(scene: lm.Scene, vis: lm.VisibilityBuffer, mode: str, precision: str = "float32"):
    """The first :func:`localmodel.shade` of a configuration: ``(seconds, colour)``
    (tracing plus compiling, or Dr.Jit's kernel cache)."""
    t0 = time.perf_counter()
    colour = lm.shade(scene, vis, mode, precision)
    dr.eval(colour)
    dr.sync_thread()
    return time.perf_counter() - t0, colour


def _warm_run(scene, vis, mode, precision, facts: dict) -> dict:
    """One warm shade under Dr.Jit's kernel history: its wall, kernel and host ms; on the
    first, the call's launches and its flops (``facts``)."""
    with dr.scoped_set_flag(dr.JitFlag.KernelHistory, True):
        dr.kernel_history()                          # clear
        t0 = time.perf_counter()
        colour = lm.shade(scene, vis, mode, precision)
        dr.eval(colour)
        dr.sync_thread()
        wall = time.perf_counter() - t0
        history = dr.kernel_history()
    kernel = sum(k.get("execution_time", 0.0) for k in history) * 1e-3      # ms → s
    if not facts:
        # A replayed (frozen) frame's history has no IR: count its flops on a traced one.
        with dr.scoped_set_flag(dr.JitFlag.KernelHistory, True):
            dr.kernel_history()
            dr.eval(lm.shade(scene, vis, mode, precision, frozen=False))
            dr.sync_thread()
            traced = dr.kernel_history()
        facts.update(launches=len(history), frame_flops=frame_flops(traced))
    return {"kernel": kernel * 1e3, "wall": wall * 1e3, "host": max(wall - kernel, 0.0) * 1e3}


def time_modes(configs: Sequence[tuple], precision: str = "float32", runs: int | None = None) -> list[dict]:
    """Time several configurations ``(scene, vis, mode)`` together, **interleaved**: round
    after round, each configuration whose interval is not yet tight runs once, so a change
    of the machine's load reaches every configuration alike and their comparison holds.

    Each warm run is a :func:`localmodel.shade` on the kept visibility buffer, ended by
    ``dr.sync_thread()``, under Dr.Jit's kernel history. A configuration stops when its
    kernel time's interval is within :data:`TARGET_HALF_WIDTH`, or at :data:`MAX_RUNS`;
    all stop at :func:`budget` × the number of configurations (``capped`` says which did
    not converge). ``runs``: exactly that many warm runs each instead.

    Returns per configuration: ``kernel_ms``, ``host_ms``, ``shade_ms`` with their
    ``*_ci`` intervals (module docstring), ``runs``, ``capped``, ``launches`` (per call),
    ``frame_flops`` (Σ IR flops × lanes over a call's kernels,
    :func:`compare.work.frame_flops`), ``visibility_s``, ``setup_s``, ``frame_ms`` and
    ``frame_ms_ci``. The configurations must have been shaded once (:func:`first_shade`).
    """
    states = [{"samples": [], "facts": {}, "done": False} for _ in configs]
    t0, limit = time.perf_counter(), budget() * max(1, len(configs))
    rounds = runs if runs is not None else MAX_RUNS
    for _ in range(rounds):
        for (scene, vis, mode), st in zip(configs, states):
            if not st["done"]:
                st["samples"].append(_warm_run(scene, vis, mode, precision, st["facts"]))
                st["done"] = runs is None and converged([x["kernel"] for x in st["samples"]])
        if all(st["done"] for st in states) or (runs is None and time.perf_counter() - t0 > limit):
            break
    out = []
    for (scene, vis, mode), st in zip(configs, states):
        samples = st["samples"]
        row = {**summary("kernel_ms", [x["kernel"] for x in samples]), **summary("host_ms", [x["host"] for x in samples]),
               **summary("shade_ms", [x["wall"] for x in samples]), "runs": len(samples),
               "capped": runs is None and not st["done"], **st["facts"],
               "visibility_s": vis.seconds, "setup_s": vis.setup_seconds}
        row["frame_ms"] = vis.seconds * 1e3 + row["shade_ms"]
        row["frame_ms_ci"] = [vis.seconds * 1e3 + x for x in row["shade_ms_ci"]]
        out.append(row)
    return out


def time_mode(scene: lm.Scene, vis: lm.VisibilityBuffer, mode: str, precision: str = "float32",
              runs: int | None = None) -> tuple[dict, object]:
    """Time :func:`localmodel.shade` for one configuration: ``(timing, colour)``, the
    timing of :func:`time_modes` with ``first_s`` (the first call)."""
    first, colour = first_shade(scene, vis, mode, precision)
    return {"first_s": first, **time_modes([(scene, vis, mode)], precision, runs)[0]}, colour


# ---- OpenGL's time --------------------------------------------------------------------------------

def time_opengl(scene: lm.Scene, mode: str) -> dict | None:
    """The same configuration's frame time in real OpenGL, with the same statistics:
    ``opengl_ms``, ``opengl_ms_ci``, ``opengl_runs``, ``opengl_capped``, ``opengl_clock``.
    None when there is no GL context (the reason is :func:`opengl_status`'s) or GL cannot
    draw the configuration (e.g. more lights than ``GL_MAX_LIGHTS``).

    One set-up, then frames of :func:`compare.opengl.time_frames` (one warm-up) until the
    interval is tight (:func:`compare.stats.converged` with at least :data:`GL_FRAMES`),
    :data:`GL_MAX_FRAMES` frames or :func:`budget` (:data:`GL_MAX_SECONDS`) seconds.

    The clock is ``glFinish`` wall time on a software rasteriser (llvmpipe): its
    ``GL_TIME_ELAPSED`` query spans only the rasteriser threads and leaves out the vertex
    stage (fixed-function lighting, the vertex shader), so it would understate GL's frame
    (``compare/opengl/timing.py``); elsewhere the timer query where the context has one.
    """
    if not opengl_status()[0]:
        return None
    measured = _gl_frames(scene, mode)
    return None if measured is None else _gl_fields(*measured)


def time_opengl_rows(rows: Sequence[dict], configs: Sequence[tuple], error: str = "de2000_mean") -> None:
    """OpenGL's frame time of every configuration ``(scene, vis, mode)`` of a sweep, into its
    row (``rows``: the configurations' rows, with ``error`` measured), by a stopping rule
    that asks only what the report uses.

    First :data:`GL_FIRST_FRAMES` frames of each.
    Then the rows for which a tighter interval could change the front of error against
    OpenGL's time or its ties (:func:`compare.rows.near_front` on these first intervals:
    tied with a front row while their medians are apart) get more frames, as
    :func:`time_opengl` measures, until their interval is tight or the cap. Every other row
    stops at its first frames: its interval, from order statistics of those frames, is as
    honest as any and only wider, and no tighter one would change the page. Each row says
    why it stopped (``opengl_stop``: "converged", "capped" or "settled").
    """
    if not opengl_status()[0]:
        return
    first = [_gl_frames(scene, mode, more=False, frames=GL_FIRST_FRAMES) for scene, _, mode in configs]
    fields = [_gl_fields(*m) if m is not None else None for m in first]
    drawn = [k for k, f in enumerate(fields) if f is not None]
    near = near_front([rows[k] | fields[k] for k in drawn], "opengl_ms", error)
    for k, is_near in zip(drawn, near):
        if is_near:
            scene, _, mode = configs[k]
            more = _gl_frames(scene, mode, before=first[k][0])
            if more is not None:
                fields[k] = _gl_fields(first[k][0] + more[0], more[1])
        else:
            fields[k]["opengl_stop"] = "settled"
            fields[k]["opengl_capped"] = False
    for row, f in zip(rows, fields):
        row.update(f or {})


def _gl_frames(scene: lm.Scene, mode: str, before: Sequence[float] = (), more: bool = True,
               frames: int = GL_FRAMES):
    """``(ms, clock)``: frames of one set-up (:func:`compare.opengl.time_frames`, one
    warm-up), ``frames`` of them (default :data:`GL_FRAMES`) less those ``before``, and with ``more`` until
    the interval over ``before`` and these is tight, :data:`GL_MAX_FRAMES` frames or
    :func:`budget` (:data:`GL_MAX_SECONDS`) seconds; None where GL cannot draw the
    configuration.

    The clock is ``glFinish`` wall time on a software rasteriser (llvmpipe): its
    ``GL_TIME_ELAPSED`` query spans only the rasteriser threads and leaves out the vertex
    stage (fixed-function lighting, the vertex shader), so it would understate GL's frame
    (``compare/opengl/timing.py``); elsewhere the timer query where the context has one.
    """
    from . import opengl          # PyOpenGL: the optional gl extra

    renderer = opengl.info()["renderer"].lower()
    software = "llvmpipe" in renderer or "softpipe" in renderer
    t0 = time.perf_counter()

    def go_on(samples: Sequence[float]) -> bool:
        ms = list(before) + [s * 1e3 for s in samples]
        return (more and not converged(ms, GL_FRAMES) and len(ms) < GL_MAX_FRAMES
                and time.perf_counter() - t0 < budget(GL_MAX_SECONDS))

    try:
        samples, about = opengl.time_frames(scene, mode, frames=max(1, frames - len(before)), warmup=1,
                                            method="glFinish wall time" if software else "auto", more=go_on)
    except (ValueError, RuntimeError):        # a configuration GL cannot draw (e.g. beyond GL_MAX_LIGHTS)
        return None
    return [s * 1e3 for s in samples], about["method"]


def _gl_fields(ms: Sequence[float], clock: str) -> dict:
    med, lo, hi = median_ci(ms)
    done = converged(ms, GL_FRAMES)
    return {"opengl_ms": med, "opengl_ms_ci": [lo, hi], "opengl_runs": len(ms), "opengl_capped": not done,
            "opengl_stop": "converged" if done else "capped", "opengl_clock": clock}


_GL_STATUS: list = []


def opengl_status() -> tuple[bool, str]:
    """``(available, one line)``: whether OpenGL's own time can be measured here (the
    ``gl`` extra, PyOpenGL, and an EGL context), and what it runs on or why not."""
    if not _GL_STATUS:
        try:
            from . import opengl
        except ImportError as e:
            _GL_STATUS.append((False, f"no OpenGL time: {e} (pip install \"shadecmp[gl]\")"))
        else:
            ok, why = opengl.available()
            _GL_STATUS.append((True, f"OpenGL: {opengl.describe()}") if ok else (False, f"no OpenGL time: {why}"))
    return _GL_STATUS[0]


# ---- The machine ---------------------------------------------------------------------------------

def environment() -> dict:
    """Hardware, backend, versions and the checks of ``shadecmp doctor``
    (:func:`compare.doctor.diagnose`, without the browser and output checks), as plain data
    for the report: ``hardware``, ``backend``, ``opengl`` and ``versions`` in one line each,
    and ``checks`` (``title``, ``status``, ``lines`` of each check)."""
    result = diagnose(None, browser=False)
    by_name = {c["name"]: c for c in result["checks"]}
    backend = ("CUDA" if VARIANT.startswith("cuda") else "LLVM (CPU)") + f", Mitsuba variant {VARIANT}"
    gl_ok, gl_line = opengl_status()
    versions = {k.lower().replace(".", ""): v for k, v in by_name["versions"]["data"]["versions"].items()}
    return {"hardware": f"{cpu_name()}, {cpu_count()} cores, {platform.system()} {platform.machine()}",
            "backend": backend, "opengl": gl_line, "versions": versions,
            "checks": [{"title": c["title"], "status": c["status"], "lines": c["lines"]} for c in result["checks"]]}
