"""Run time, measured so that a difference is never noise (DESIGN.md section 5, "our time").

Every time is the **median of repeated warm measurements with a 95 % confidence
interval** (:func:`median_ci`: order statistics, distribution-free). A measurement is
repeated until the interval's half-width is at most :data:`TARGET_HALF_WIDTH` of the
median (5 %), or until :data:`MAX_RUNS` runs or :data:`MAX_SECONDS` of measuring, which the
row records (``capped``). Two times are **tied** (:func:`tied`) when their intervals come
within :data:`TIE_MARGIN` of each other: an interval says how well one run pins a median,
not how well the next run repeats it, and on a shared machine the next run's medians move
by more than the interval (below).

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
``dr.sync_thread()``. Times in seconds unless the key ends in ``_ms``.
"""

from __future__ import annotations

import functools
import os
import platform
import statistics
import time
from collections.abc import Sequence

import localmodel as lm
from localmodel import lod
from localmodel._platform import VARIANT, dr

__all__ = ["CONFIDENCE", "MAX_RUNS", "MAX_SECONDS", "MIN_RUNS", "TARGET_HALF_WIDTH", "cpu_count", "cpu_name",
           "budget", "environment", "first_shade", "median_ci", "tie_margin", "tied", "time_mode", "time_modes",
           "time_opengl", "TIE_MARGIN", "TIMING_NOTE"]

CONFIDENCE = 0.95
TARGET_HALF_WIDTH = 0.05
"""Repeat until the interval's half-width is at most this share of the median."""
MIN_RUNS = 10
MAX_RUNS = 400
MAX_SECONDS = 3.0
"""The cap of one measurement: at most this many runs, or this many seconds measuring."""
TIE_MARGIN = 0.25
"""Times within this share of each other's interval are tied (``SHADECMP_TIE_MARGIN``
overrides it): the run-to-run reproducibility of a median on this class of machine.
Measured on a 2-core shared machine, three consecutive ``shadecmp report seed-example-2``
runs: a configuration's kernel-time median moved by a median 24 % between runs (12 % after
dividing each run by its own geometric mean, up to 55 %), while each run's 95 % intervals
were ±5 %. With intervals alone, the Pareto front's membership changed from run to run;
with this margin it did not (``python benchmarks/reproducibility.py`` measures a machine's
own)."""
GL_FRAMES, GL_MAX_FRAMES, GL_MAX_SECONDS = 6, 30, 1.5
"""OpenGL's frames are dearer (a software rasteriser's frame of 319k triangles takes a
tenth of a second): at least 6 (the fewest a 95 % interval of a median needs), at most 30
or 1.5 s."""

TIMING_NOTE = (f"Times: the median of warm runs with its {CONFIDENCE:.0%} confidence interval (order statistics), "
               f"repeated until the interval's half-width is ≤ {TARGET_HALF_WIDTH:.0%} of the median or "
               f"{MAX_RUNS} runs / {MAX_SECONDS:g} s (then marked capped); the configurations of a sweep are "
               "measured interleaved, round after round, so that a change of the machine's load reaches them alike. "
               "kernel ms: the sum of the call's launches "
               "as Dr.Jit's kernel history records them (the technique's work); host ms: the rest of the call "
               "(Python tracing, uploads, launching); shade ms: the whole warm call; first run: tracing and "
               "compiling (or Dr.Jit's kernel cache); frame = visibility + warm shading, setup (eye-space transform, "
               "acceleration structure) kept between frames as GL keeps its vertex buffers. Rows whose intervals "
               f"come within {TIE_MARGIN:.0%} of each other are tied (the run-to-run reproducibility of a median "
               "measured on a shared machine; SHADECMP_TIE_MARGIN overrides it); the cheapest of tied rows is the "
               "one with the least work (flops per frame, then triangles).")


# ---- Statistics --------------------------------------------------------------------------------

def median_ci(samples: Sequence[float], confidence: float = CONFIDENCE) -> tuple[float, float, float]:
    """``(median, low, high)``: the sample median and a distribution-free confidence
    interval for the population median from order statistics.

    With n sorted samples x₍₁₎ ≤ … ≤ x₍ₙ₎, the interval is [x₍ₖ₎, x₍ₙ₋ₖ₊₁₎] with the
    largest k such that P(B ≤ k − 1) ≤ (1 − confidence)/2, B ~ Binomial(n, ½); its coverage
    is 1 − 2 P(B ≤ k − 1) ≥ ``confidence``. Fewer than 6 samples cannot reach 95 %: the
    interval is then [min, max] (coverage 1 − 2^(1−n)).

    References: Conover, W. J. (1999). Practical Nonparametric Statistics, 3rd ed., §3.2.

    >>> median_ci([5.0, 1.0, 3.0, 2.0, 4.0, 6.0, 7.0, 8.0, 9.0, 10.0])
    (5.5, 2.0, 9.0)
    """
    xs = sorted(float(x) for x in samples)
    n = len(xs)
    if n == 0:
        raise ValueError("median_ci: no samples")
    med = statistics.median(xs)
    k = _order_statistic(n, confidence)
    if k == 0:
        return med, xs[0], xs[-1]
    return med, xs[k - 1], xs[n - k]


@functools.lru_cache(maxsize=4096)
def _order_statistic(n: int, confidence: float) -> int:
    """The k of :func:`median_ci` for n samples (0: none reaches ``confidence``); it depends
    on n alone, so it is computed once per n (a sweep's convergence test asks thousands of
    times)."""
    from scipy.stats import binom

    alpha = (1.0 - confidence) / 2.0
    k = 0
    while k + 1 <= n // 2 and binom.cdf(k, n, 0.5) <= alpha:     # P(B <= k) = P(B <= (k+1) - 1)
        k += 1
    return k


def _converged(samples: Sequence[float], min_runs: int = MIN_RUNS) -> bool:
    if len(samples) < min_runs:
        return False
    med, lo, hi = median_ci(samples)
    return max(med - lo, hi - med) <= TARGET_HALF_WIDTH * abs(med)


def budget(default: float = MAX_SECONDS) -> float:
    """Seconds one measurement may take: ``default``, or ``$SHADECMP_TIMING_BUDGET`` when
    set (the test suite sets it low; the statistics stay the same, the cap comes sooner)."""
    try:
        return min(default, float(os.environ["SHADECMP_TIMING_BUDGET"]))
    except (KeyError, ValueError):
        return default


def tie_margin() -> float:
    """:data:`TIE_MARGIN`, or ``$SHADECMP_TIE_MARGIN`` when set (a share ≥ 0; 0: intervals
    that overlap, nothing more)."""
    value = os.environ.get("SHADECMP_TIE_MARGIN", "").strip()
    if value:
        try:
            margin = float(value)
        except ValueError:
            margin = -1.0
        if not margin >= 0.0:
            raise ValueError(f"SHADECMP_TIE_MARGIN must be a number ≥ 0 (got {value!r})")
        return margin
    return TIE_MARGIN


def tied(a: Sequence[float] | None, b: Sequence[float] | None, margin: float | None = None) -> bool:
    """Whether two times ``[low, high]`` are a difference inside the noise: the higher low
    end is at most ``1 + margin`` times the lower high end (``margin`` 0: the intervals
    overlap; default :func:`tie_margin`). A missing interval ties with anything."""
    if a is None or b is None:
        return True
    margin = tie_margin() if margin is None else margin
    return max(a[0], b[0]) <= min(a[1], b[1]) * (1.0 + margin)


def _summary(prefix: str, values: Sequence[float]) -> dict:
    med, lo, hi = median_ci(values)
    return {prefix: med, f"{prefix}_ci": [lo, hi]}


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
    from .work import frame_flops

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
                st["done"] = runs is None and _converged([x["kernel"] for x in st["samples"]])
        if all(st["done"] for st in states) or (runs is None and time.perf_counter() - t0 > limit):
            break
    out = []
    for (scene, vis, mode), st in zip(configs, states):
        samples = st["samples"]
        row = {**_summary("kernel_ms", [x["kernel"] for x in samples]), **_summary("host_ms", [x["host"] for x in samples]),
               **_summary("shade_ms", [x["wall"] for x in samples]), "runs": len(samples),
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
    """The same configuration's frame time in real OpenGL (:func:`compare.opengl.time_frames`),
    with the same statistics: ``opengl_ms``, ``opengl_ms_ci``, ``opengl_runs``,
    ``opengl_capped``, ``opengl_clock``. None when there is no GL context (the reason is
    :func:`opengl_status`'s) or the mode has no GL counterpart in this scene.

    The clock is ``glFinish`` wall time on a software rasteriser (llvmpipe): its
    ``GL_TIME_ELAPSED`` query spans only the rasteriser threads and leaves out the vertex
    stage (fixed-function lighting, the vertex shader), so it would understate GL's frame
    (``compare/opengl/timing.py``); elsewhere the timer query where the context has one.
    """
    ok, _ = opengl_status()
    if not ok:
        return None
    from . import opengl

    software = "llvmpipe" in opengl.info()["renderer"].lower() or "softpipe" in opengl.info()["renderer"].lower()
    method = "glFinish wall time" if software else "auto"
    t0 = time.perf_counter()
    samples: list[float] = []
    converged = lambda: _converged(samples, GL_FRAMES)  # noqa: E731
    more = lambda: (not converged() and len(samples) < GL_MAX_FRAMES  # noqa: E731
                    and time.perf_counter() - t0 < budget(GL_MAX_SECONDS))
    try:
        if software:
            # Wall time: set up once, then frames until the interval is tight (a set-up per
            # batch of frames uploaded every vertex buffer again).
            from .opengl.frames import frames_of

            with frames_of(scene, mode) as frame:
                frame()                                                 # warm-up
                while len(samples) < GL_FRAMES or more():
                    samples.append(frame() * 1e3)
            clock = method
        else:
            frames, about = opengl.time_frames(scene, mode, frames=GL_FRAMES, warmup=1, method=method)
            samples += [s * 1e3 for s in frames]
            while more():
                frames, _ = opengl.time_frames(scene, mode, frames=GL_FRAMES, warmup=0, method=method)
                samples += [s * 1e3 for s in frames]
            clock = about["method"]
    except (ValueError, RuntimeError):        # a configuration GL cannot draw (e.g. beyond GL_MAX_LIGHTS)
        return None
    med, lo, hi = median_ci(samples)
    return {"opengl_ms": med, "opengl_ms_ci": [lo, hi], "opengl_runs": len(samples),
            "opengl_capped": not converged(), "opengl_clock": clock}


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

    backend = ("CUDA" if VARIANT.startswith("cuda") else "LLVM (CPU)") + f", Mitsuba variant {VARIANT}"
    gl_ok, gl_line = opengl_status()
    return {"hardware": f"{cpu_name()}, {cpu_count()} cores, {platform.system()} {platform.machine()}",
            "backend": backend, "opengl": gl_line,
            "versions": {"shadecmp": lm.__version__, "mitsuba": mitsuba.__version__, "drjit": drjit.__version__,
                         "numpy": numpy.__version__, "python": platform.python_version(),
                         "simplifier": lod.simplifier_version()}}      # the mesh levels' (localmodel.lod)
