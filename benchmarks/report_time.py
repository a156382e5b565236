"""How long the main job takes: ``shadecmp report SCENE`` warm and cold, and ``shadecmp --help``,
this tree against another checkout, side by side in one run.

    python benchmarks/report_time.py [--baseline DIR] [--scene NAME] [--reps N] [--no-cold]

Each run is a fresh ``python -m compare.cli`` process with ``PYTHONPATH`` at its tree (so a
baseline checkout needs no install of its own, only this environment's dependencies), and
its own reference cache (``imports``: a fresh ``python -c`` of :data:`IMPORTS`, as often as
``--help``): a **cold** run starts from an empty cache, the **warm** runs reuse
the cache the cold run filled (the report's main job as a user repeats it). Runs of the two
trees alternate, round after round, so that a change of the machine's load reaches both
alike. Printed: each run's seconds, then per measure the median with its range and the
median ratio of this tree's to the baseline's. On a shared machine read the ratios, not the
seconds; a ratio whose runs' ranges overlap is a tie.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parents[1]


IMPORTS = "import reference, compare.analysis, compare.report"
"""What a report imports before its work starts (the ``imports`` measure)."""


def run(tree: Path, args: list[str], cache: str, out: str | None = None, code: str | None = None) -> float:
    env = dict(os.environ, PYTHONPATH=str(tree), SHADECMP_CACHE=cache)
    env.pop("SHADECMP_TIMING_BUDGET", None)
    cmd = ([sys.executable, "-c", code] if code is not None else
           [sys.executable, "-m", "compare.cli", *args] + (["-o", out] if out else []))
    t = time.perf_counter()
    p = subprocess.run(cmd, env=env, cwd=tree, capture_output=True, text=True)
    seconds = time.perf_counter() - t
    if p.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} (in {tree}) exited {p.returncode}:\n{p.stderr[-2000:]}")
    return seconds


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--baseline", type=Path, help="another checkout of shadecmp (e.g. a git worktree of main)")
    ap.add_argument("--scene", default="seed-example-2")
    ap.add_argument("--reps", type=int, default=3, help="warm runs per tree (default 3)")
    ap.add_argument("--help-reps", type=int, default=10, help="runs of shadecmp --help per tree (default 10)")
    ap.add_argument("--no-cold", action="store_true", help="skip the cold runs (the warm ones still fill a cache)")
    a = ap.parse_args()
    trees = {"this": HERE} | ({"baseline": a.baseline.resolve()} if a.baseline else {})
    work = Path(tempfile.mkdtemp(prefix="report-time-"))
    times: dict[tuple[str, str], list[float]] = {}

    for name, tree in trees.items():               # cold: one each, an empty cache
        cache = str(work / f"cache-{name}")
        t = run(tree, ["report", a.scene], cache, str(work / f"cold-{name}"))
        if not a.no_cold:
            times.setdefault(("cold report", name), []).append(t)
        print(f"cold report  {name:8s} {t:7.2f} s", flush=True)
    for k in range(a.reps):                        # warm, alternating
        for name, tree in trees.items():
            t = run(tree, ["report", a.scene], str(work / f"cache-{name}"), str(work / f"warm-{name}-{k}"))
            times.setdefault(("warm report", name), []).append(t)
            print(f"warm report  {name:8s} {t:7.2f} s", flush=True)
    for k in range(a.help_reps):
        for name, tree in trees.items():
            times.setdefault(("--help", name), []).append(run(tree, ["--help"], str(work / f"cache-{name}")))
            times.setdefault(("imports", name), []).append(run(tree, [], str(work / f"cache-{name}"), code=IMPORTS))

    print()
    for measure in dict.fromkeys(m for m, _ in times):
        line = f"{measure:12s}"
        for name in trees:
            x = times.get((measure, name))
            if x:
                line += f"  {name}: median {statistics.median(x):.2f} s [{min(x):.2f}, {max(x):.2f}] (n={len(x)})"
        if len(trees) == 2 and (measure, "baseline") in times:
            ratio = statistics.median(times[(measure, "this")]) / statistics.median(times[(measure, "baseline")])
            line += f"  ratio this/baseline {ratio:.2f}"
        print(line)


if __name__ == "__main__":
    main()
