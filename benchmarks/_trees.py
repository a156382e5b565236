"""What the benchmarks that compare this tree with another checkout share: the trees, and
running the benchmark again as a child process with ``PYTHONPATH`` at one of them, whose
last line of output is its measurement as JSON."""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parents[1]
"""This checkout (the benchmarks' parent folder)."""


def add_baseline(ap: argparse.ArgumentParser) -> None:
    """``--baseline DIR`` and the hidden ``--child`` flag."""
    ap.add_argument("--baseline", type=Path, help="another checkout of shadecmp (e.g. a git worktree of main)")
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)


def tree_paths(baseline: Path | None) -> dict[str, Path]:
    """``{"this": HERE}``, and ``"baseline"`` when one is given."""
    return {"this": HERE} | ({"baseline": baseline.resolve()} if baseline else {})


def run_child(script: str, tree: Path, *args: str) -> dict:
    """``python SCRIPT --child ARGS`` in a fresh process with ``PYTHONPATH`` at ``tree``
    (its working folder; no timing budget of the test suite's): the JSON of its last line.
    A child that fails stops the benchmark with the end of its error output."""
    env = dict(os.environ, PYTHONPATH=str(tree))
    env.pop("SHADECMP_TIMING_BUDGET", None)
    p = subprocess.run([sys.executable, str(Path(script).resolve()), "--child", *args], env=env, cwd=tree,
                       capture_output=True, text=True)
    if p.returncode != 0:
        raise SystemExit(f"the run in {tree} exited {p.returncode}:\n{p.stderr[-2000:]}")
    return json.loads(p.stdout.strip().splitlines()[-1])
