"""The report's OpenGL timing alone (``compare.timing.time_opengl_rows``, the stopping
rule), this tree against another checkout, side by side in one run.

    python benchmarks/opengl_stopping.py [--baseline DIR] [--scene NAME] [--reps N]

Each run is a fresh process with ``PYTHONPATH`` at its tree. It builds the report's
tessellation sweep of SCENE (every mode at every default level, against the exact tier,
untimed: the rows' errors and work as the report has them), then times only
``time_opengl_rows`` on it: its wall seconds, the frames it took (warm-up frames not
counted) and how its rows stopped. The trees alternate, round after round, so that a
change of the machine's load reaches both alike. Printed: each run, then per tree the
median seconds and frames with their ranges, and the median of the per-round ratios of
this tree's seconds to the baseline's. On a shared machine read the ratios; ranges that
overlap are a tie.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from collections import Counter

from _trees import add_baseline, run_child, tree_paths


def child(scene_name: str) -> dict:
    """One measurement in this process (the tree on ``sys.path``)."""
    import localmodel as lm
    from compare import timing
    from compare.analysis import default_levels, evaluate_modes, with_level
    from reference import render as render_reference

    scene = lm.load_scene(scene_name)
    reference = render_reference(scene, "exact")
    rows, configs = [], []
    for level in default_levels(scene):
        r, extras = evaluate_modes(with_level(scene, level), reference, lm.MODES, flip=False, timed=False)
        rows += r
        configs += extras["configs"]
    t0 = time.perf_counter()
    timing.time_opengl_rows(rows, configs)
    seconds = time.perf_counter() - t0
    return {"seconds": seconds, "frames": sum(r.get("opengl_runs", 0) for r in rows),
            "stops": dict(Counter(r.get("opengl_stop") for r in rows)), "rows": len(rows)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    add_baseline(ap)
    ap.add_argument("--scene", default="seed-example-2")
    ap.add_argument("--reps", type=int, default=5, help="runs per tree (default 5)")
    a = ap.parse_args()
    if a.child:
        print(json.dumps(child(a.scene)))
        return
    trees = tree_paths(a.baseline)
    got: dict[str, list[dict]] = {name: [] for name in trees}
    for k in range(a.reps):
        for name, tree in trees.items():
            m = run_child(__file__, tree, "--scene", a.scene)
            got[name].append(m)
            print(f"round {k + 1}  {name:8s} {m['seconds']:6.2f} s  {m['frames']:4d} frames  {m['stops']}",
                  flush=True)
    print()
    for name, ms in got.items():
        s = [m["seconds"] for m in ms]
        f = [m["frames"] for m in ms]
        print(f"{name:8s} {statistics.median(s):6.2f} s [{min(s):.2f}, {max(s):.2f}]   "
              f"{statistics.median(f):5.0f} frames [{min(f)}, {max(f)}]")
    if "baseline" in got:
        ratios = [t["seconds"] / b["seconds"] for t, b in zip(got["this"], got["baseline"])]
        print(f"this ÷ baseline, seconds: median {statistics.median(ratios):.2f} "
              f"[{min(ratios):.2f}, {max(ratios):.2f}] over {len(ratios)} rounds")


if __name__ == "__main__":
    main()
