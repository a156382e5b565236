"""Indicative timing of the local model on the built-in scenes (not a benchmark suite yet).

Visibility once per scene, then the median of 5 warm ``shade`` calls per mode, synchronised
with ``dr.sync_thread()`` (the LLVM backend is asynchronous). Issue 6 turns this into
side-by-side ratios against Mesa and numpy.

    python benchmarks/shade_timing.py
"""

import statistics
import time

import localmodel as lm
from localmodel._platform import dr

for name in lm.builtin_scenes():
    scene = lm.load_scene(name)
    t = time.perf_counter()
    vis = lm.visibility(scene)
    row = [f"{name:18s} triangles={len(vis.geometry.faces):8d} visibility={time.perf_counter() - t:6.3f}s"]
    for mode in lm.MODES:
        times = []
        for _ in range(5):
            t = time.perf_counter()
            dr.eval(lm.shade(scene, vis, mode))
            dr.sync_thread()
            times.append(time.perf_counter() - t)
        row.append(f"{mode}={statistics.median(times) * 1e3:6.1f}ms")
    print("  ".join(row))
