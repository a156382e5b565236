"""A report's imports and drawing with its drawing server started first or not, this tree
against another checkout, side by side in one run.

    python benchmarks/drawing_server.py [--baseline DIR] [--report DIR] [--pairs N]

What ``shadecmp report`` does outside its computation, in a fresh process with
``PYTHONPATH`` at its tree: ``compare.report.drawing.start()`` where the tree has it, the
report's imports (``import reference, compare.analysis, compare.report``),
``drawing.ready()`` where the tree has it, then a finished comparison read back from a
report's folder (``SceneComparison.load``: ``results.json`` and ``images.exr``; its time
left out) and its page written (``compare.report.write_scene``: the figures drawn by the
workers, the page, the EXR). Printed: each process's seconds from its first line to the
page written, then per tree the median with its range, and the median of the per-pair
ratios of this tree's to the baseline's with its 95 % interval (order statistics). The
trees alternate, first one then the other. ``--report``: a report's folder (default: one
``shadecmp report seed-example-2`` by this tree, made first). On a shared machine read the
ratios.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from _trees import HERE, add_baseline, run_child, tree_paths


def child(report: str, out: str) -> dict:
    """The measurement in this process (the tree on ``sys.path``)."""
    t0 = time.perf_counter()
    from compare.report import drawing

    start, ready = getattr(drawing, "start", None), getattr(drawing, "ready", None)
    if start:
        start()
    import compare.analysis
    import compare.report
    import reference  # noqa: F401

    if ready:
        ready()
    t1 = time.perf_counter()
    from compare.comparison import SceneComparison

    comparison = SceneComparison.load(report)
    t2 = time.perf_counter()
    compare.report.write_scene(comparison, out)
    t3 = time.perf_counter()
    return {"seconds": (t1 - t0) + (t3 - t2), "imports": t1 - t0, "page": t3 - t2, "early": bool(start)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    add_baseline(ap)
    ap.add_argument("--report", help="a report's folder (results.json and images.exr)")
    ap.add_argument("--pairs", type=int, default=8, help="processes per tree (default 8)")
    ap.add_argument("--out", help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a.child:
        print(json.dumps(child(a.report, a.out)))
        return
    from compare.stats import median_ci

    work = Path(tempfile.mkdtemp(prefix="drawing-server-"))
    report = a.report
    if report is None:
        subprocess.run([sys.executable, "-m", "compare.cli", "report", "seed-example-2", "-o", str(work / "made")],
                       env=dict(os.environ, PYTHONPATH=str(HERE)), cwd=HERE, check=True, capture_output=True)
        report = str(work / "made" / "seed-example-2")
    trees = tree_paths(a.baseline)
    got: dict[str, list[dict]] = {name: [] for name in trees}
    for k in range(a.pairs):
        for name, tree in (trees.items() if k % 2 == 0 else reversed(trees.items())):
            m = run_child(__file__, tree, "--report", report, "--out", str(work / f"{name}-{k}"))
            got[name].append(m)
            print(f"pair {k + 1}  {name:8s} {m['seconds']:.2f} s (imports {m['imports']:.2f}, page "
                  f"{m['page']:.2f}; server started first: {m['early']})", flush=True)
    print()
    for name, ms in got.items():
        s = [m["seconds"] for m in ms]
        print(f"{name:8s} {statistics.median(s):.2f} s [{min(s):.2f}, {max(s):.2f}]")
    if "baseline" in got:
        med, lo, hi = median_ci([t["seconds"] / b["seconds"] for t, b in zip(got["this"], got["baseline"])])
        print(f"this ÷ baseline: {med:.2f} [{lo:.2f}, {hi:.2f}] over {len(got['this'])} pairs")


if __name__ == "__main__":
    main()
