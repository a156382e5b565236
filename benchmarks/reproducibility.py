"""Do consecutive reports give the same answer? The run-to-run reproducibility of the cost view.

Runs ``shadecmp report SCENE`` N times in a row (fresh processes, one reference cache, so
only the timing differs), then prints

- how much each configuration's kernel-time median moved between the runs (max/min, raw
  and after dividing each run by its own geometric mean), against the half-width of the
  runs' own 95 % intervals;
- for tie margins 0 (intervals that overlap, nothing more), 0.1, the default
  (:data:`compare.stats.TIE_MARGIN`) and 0.5: whether the equal-quality choices
  (mode, threshold → level) and the Pareto front's membership came out the same in every
  run, recomputed from each run's ``results.json`` with that margin.

A time is never asserted: this prints. ``--from DIR ...`` reads earlier runs' report folders
instead of running.

    python benchmarks/reproducibility.py [--runs 3] [--scene seed-example-2] [--from DIR ...]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import subprocess
import sys
import tempfile

from compare.rows import equal_quality, pareto_front
from compare.stats import TIE_MARGIN


def run_reports(scene: str, runs: int, out: str) -> list[str]:
    folders = []
    for i in range(runs):
        folder = os.path.join(out, f"run{i + 1}")
        r = subprocess.run([sys.executable, "-m", "compare", "report", scene, "-o", folder],
                           capture_output=True, text=True, check=False)
        if r.returncode != 0:
            sys.exit(f"run {i + 1} failed:\n{r.stderr[-2000:]}")
        print(f"run {i + 1}: {r.stdout.strip().splitlines()[-1]}", flush=True)
        folders.append(folder)
    return folders


def sweep_of(folder: str, scene: str) -> list[dict]:
    path = os.path.join(folder, scene, "results.json")
    if not os.path.isfile(path):
        path = os.path.join(folder, "results.json")
    with open(path, encoding="utf-8") as f:
        return json.load(f)["sweep"]


def movement(sweeps: list[list[dict]]) -> None:
    raw, norm, half = [], [], []
    means = [math.exp(statistics.fmean(math.log(r["kernel_ms"]) for r in rows)) for rows in sweeps]
    for rows in zip(*sweeps):
        k = [r["kernel_ms"] for r in rows]
        raw.append(max(k) / min(k) - 1)
        n = [r["kernel_ms"] / g for r, g in zip(rows, means)]
        norm.append(max(n) / min(n) - 1)
        half += [(r["kernel_ms_ci"][1] - r["kernel_ms_ci"][0]) / 2 / r["kernel_ms"] for r in rows]
    print(f"{len(raw)} configurations: the median moved between runs by a median {statistics.median(raw):.0%} "
          f"(max {max(raw):.0%}); each run divided by its geometric mean: median {statistics.median(norm):.0%} "
          f"(max {max(norm):.0%}); the runs' own 95 % half-widths: median {statistics.median(half):.1%}")


def answers(rows: list[dict], margin: float) -> tuple[list, list]:
    old = os.environ.get("SHADECMP_TIE_MARGIN")
    os.environ["SHADECMP_TIE_MARGIN"] = repr(margin)
    try:
        eq = [(e["mode"], e["threshold"], e["level"]) for e in equal_quality(rows)]
        front = sorted((r["mode"], r["level"]) for r in pareto_front(rows))
    finally:
        if old is None:
            del os.environ["SHADECMP_TIE_MARGIN"]
        else:
            os.environ["SHADECMP_TIE_MARGIN"] = old
    return eq, front


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scene", default="seed-example-2")
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--from", dest="folders", nargs="+", help="report folders of earlier runs (-o of each)")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        folders = args.folders or run_reports(args.scene, args.runs, tmp)
        sweeps = [sweep_of(f, args.scene) for f in folders]
    movement(sweeps)
    for margin in sorted({0.0, 0.1, TIE_MARGIN, 0.5}):
        results = [answers(rows, margin) for rows in sweeps]
        same_eq = all(r[0] == results[0][0] for r in results)
        same_front = all(r[1] == results[0][1] for r in results)
        sizes = "/".join(str(len(r[1])) for r in results)
        print(f"tie margin {margin:4.0%}{' (default)' if margin == TIE_MARGIN else '          '}: "
              f"equal-quality choices {'the same' if same_eq else 'DIFFER'}, Pareto membership "
              f"{'the same' if same_front else 'DIFFERS'} (front sizes {sizes})")


if __name__ == "__main__":
    main()
