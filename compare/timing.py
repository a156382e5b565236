"""Run time of the shading modes, measured as DESIGN.md section 5 asks.

The LLVM backend is asynchronous, so every measurement ends with ``dr.sync_thread()``.
A mode's *shading* time is the median of several warm calls of
:func:`localmodel.shade` on a kept visibility buffer (the kernels compiled, the Python
trace still paid, as a user pays it); its *first-run* time is the first call (tracing plus
compiling, or loading from Dr.Jit's kernel cache in ``~/.drjit``); *visibility* is the
ray-casting pass (acceleration structure built included); a *frame* is visibility + warm
shading, with the acceleration structure kept between frames as a GL program keeps its
vertex buffers (its build is ``setup_s``). Times in seconds unless the key ends in ``_ms``.
"""

from __future__ import annotations

import os
import platform
import statistics
import time

import localmodel as lm
from localmodel._platform import VARIANT, dr

__all__ = ["time_mode", "environment", "cpu_count", "cpu_name", "RUNS"]

RUNS = 5
"""Warm runs per measurement (the median is reported)."""


def time_mode(scene: lm.Scene, vis: lm.VisibilityBuffer, mode: str, precision: str = "float32",
              runs: int = RUNS) -> tuple[dict, object]:
    """Time :func:`localmodel.shade` for one mode; returns ``(timing, colour)``.

    ``timing``: ``first_s`` (first call), ``shade_ms`` (median of ``runs`` warm calls),
    ``shade_ms_min``, ``shade_ms_max``, ``runs``, ``visibility_s`` (the ray-casting pass
    of ``vis``), ``setup_s`` (its eye-space transform and acceleration-structure build, 0
    when kept from an earlier pass) and ``frame_ms`` (ray casting + warm shading). ``colour`` is the last call's result.
    """
    t0 = time.perf_counter()
    colour = lm.shade(scene, vis, mode, precision)
    dr.eval(colour)
    dr.sync_thread()
    first = time.perf_counter() - t0
    warm = []
    for _ in range(runs):
        t0 = time.perf_counter()
        colour = lm.shade(scene, vis, mode, precision)
        dr.eval(colour)
        dr.sync_thread()
        warm.append(time.perf_counter() - t0)
    med = statistics.median(warm) * 1e3
    return {"first_s": first, "shade_ms": med, "shade_ms_min": min(warm) * 1e3, "shade_ms_max": max(warm) * 1e3,
            "runs": runs, "visibility_s": vis.seconds, "setup_s": vis.setup_seconds,
            "frame_ms": vis.seconds * 1e3 + med}, colour


def cpu_name() -> str:
    """The processor's model name (``/proc/cpuinfo``, else ``platform``)."""
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def cpu_count() -> int:
    """The cores this process may run on (its affinity mask where the OS has one)."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)


def environment() -> dict:
    """Hardware, backend and versions, as plain data for the report."""
    import drjit
    import mitsuba
    import numpy

    cores = cpu_count()
    backend = ("CUDA" if VARIANT.startswith("cuda") else "LLVM (CPU)") + f", Mitsuba variant {VARIANT}"
    return {"hardware": f"{cpu_name()}, {cores} cores, {platform.system()} {platform.machine()}",
            "backend": backend,
            "versions": {"shadecmp": lm.__version__, "mitsuba": mitsuba.__version__, "drjit": drjit.__version__,
                         "numpy": numpy.__version__, "python": platform.python_version()}}
