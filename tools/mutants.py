"""Mutation testing by hand: apply each small deliberate bug of ``tools/mutants.toml`` to a
copy of the tree, run the tests that should catch it, and say whether they did.

    python tools/mutants.py                 # every mutant, then the tally
    python tools/mutants.py pareto-tied-cost physical-variance-n   # some of them
    python tools/mutants.py --list          # the list, without running anything

The copy is the working tree as ``git ls-files --cached --others --exclude-standard`` lists
it (uncommitted edits included, ignored files such as reports and caches left out), in a
temporary folder. Each mutant replaces one exact piece of text (which must occur exactly
once in its file, or the mutant is reported ``stale``), runs

    python -m pytest -x -q -p no:randomly <its tests>

in the copy with ``PYTHONPATH`` set to it (so the copy's modules shadow an installed
shadecmp), and puts the file back. Before the mutants, each distinct test selection runs once
on the unmutated copy (``--no-baseline`` skips that): a selection that fails there would
"catch" every mutant. Verdicts: ``caught`` (pytest exit 1: a test failed), ``SURVIVED`` (exit
0), ``timeout`` (counted as caught: the bug made a test hang), ``error`` (any other exit:
usage, collection, no tests selected), ``stale`` (the original text is not in the file once).

The exit status is 0 when every mutant is caught, 1 otherwise. Run it before closing an
issue that changes an estimator, a rule or an oracle (docs/checks.md); add a mutant for each
new rule, with the narrowest test selection that catches it. Timings are wall-clock seconds
on this machine, for planning only.
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

try:
    import tomllib
except ModuleNotFoundError:                 # Python 3.10
    import tomli as tomllib

ROOT = Path(__file__).resolve().parent.parent
LIST = ROOT / "tools" / "mutants.toml"


@dataclass(frozen=True)
class Mutant:
    """One deliberate bug: in ``file`` (relative to the repository root), ``original``
    (exact text, once in the file) becomes ``replacement``; ``tests`` are pytest's
    arguments (files, node ids, ``-k`` expressions) that must fail; ``why`` says which rule
    it breaks."""

    name: str
    file: str
    original: str
    replacement: str
    tests: tuple[str, ...]
    why: str = ""


def load(path: Path = LIST) -> list[Mutant]:
    """The mutants of ``path`` (``[[mutant]]`` tables), names unique."""
    with open(path, "rb") as f:
        doc = tomllib.load(f)
    out, seen = [], set()
    for i, m in enumerate(doc.get("mutant", [])):
        missing = [k for k in ("name", "file", "original", "replacement", "tests") if k not in m]
        if missing:
            raise SystemExit(f"{path}: mutant {i + 1} lacks {', '.join(missing)}")
        if m["name"] in seen:
            raise SystemExit(f"{path}: two mutants are named {m['name']!r}")
        if m["original"] == m["replacement"]:
            raise SystemExit(f"{path}: mutant {m['name']!r} replaces its text with the same text")
        seen.add(m["name"])
        out.append(Mutant(m["name"], m["file"], m["original"], m["replacement"], tuple(m["tests"]), m.get("why", "")))
    return out


def copy_tree(dest: Path) -> None:
    """The working tree's tracked and untracked-but-not-ignored files, into ``dest``."""
    listed = subprocess.run(["git", "ls-files", "-z", "--cached", "--others", "--exclude-standard"], cwd=ROOT,
                            check=True, capture_output=True).stdout.decode().split("\0")
    for rel in filter(None, listed):
        src = ROOT / rel
        if not src.is_file():               # deleted in the working tree, or a submodule
            continue
        target = dest / rel
        target.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(src, target)


def run_tests(tree: Path, tests: tuple[str, ...], timeout: float) -> tuple[int | None, float, str]:
    """(pytest's exit status or None on timeout, seconds, the first failing test or the last line)."""
    env = dict(os.environ, PYTHONPATH=str(tree) + os.pathsep + os.environ.get("PYTHONPATH", ""),
               PYTHONDONTWRITEBYTECODE="1")
    cmd = [sys.executable, "-m", "pytest", "-x", "-q", "-p", "no:randomly", "-p", "no:cacheprovider", *tests]
    t0 = time.perf_counter()
    try:
        p = subprocess.run(cmd, cwd=tree, env=env, capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired:
        return None, time.perf_counter() - t0, f"no result within {timeout:.0f} s"
    lines = p.stdout.strip().splitlines()
    failed = next((ln.split(" ", 1)[1].split(" - ")[0] for ln in lines if ln.startswith(("FAILED ", "ERROR "))),
                  None)
    return p.returncode, time.perf_counter() - t0, failed or (lines[-1] if lines else p.stderr.strip()[-200:])


def apply(tree: Path, m: Mutant) -> str | None:
    """Write the mutant into the copy; the file's original text, or None if the mutant is stale."""
    path = tree / m.file
    if not path.is_file():
        return None
    text = path.read_text(encoding="utf-8")
    if text.count(m.original) != 1:
        return None
    path.write_text(text.replace(m.original, m.replacement), encoding="utf-8")
    return text


VERDICT = {1: "caught", 0: "SURVIVED", None: "timeout"}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("names", nargs="*", help="run only these mutants (default: all)")
    parser.add_argument("--list", action="store_true", help="list the mutants and their tests, run nothing")
    parser.add_argument("--no-baseline", action="store_true", help="skip the run of each selection unmutated")
    parser.add_argument("--timeout", type=float, default=600.0, help="seconds per test run (default 600)")
    parser.add_argument("--file", type=Path, default=LIST, help=f"the list (default {LIST.relative_to(ROOT)})")
    args = parser.parse_args(argv)

    mutants = load(args.file)
    if args.names:
        unknown = sorted(set(args.names) - {m.name for m in mutants})
        if unknown:
            parser.error(f"no mutant named {', '.join(unknown)} in {args.file}")
        mutants = [m for m in mutants if m.name in args.names]
    if args.list:
        for m in mutants:
            print(f"{m.name:34s} {m.file:36s} {' '.join(m.tests)}")
        print(f"{len(mutants)} mutants")
        return 0

    t_start = time.perf_counter()
    counts: dict[str, int] = {}
    with tempfile.TemporaryDirectory(prefix="shadecmp-mutants-") as tmp:
        tree = Path(tmp)
        copy_tree(tree)
        if not args.no_baseline:
            for sel in dict.fromkeys(m.tests for m in mutants):
                rc, dt, what = run_tests(tree, sel, args.timeout)
                if rc != 0:
                    print(f"baseline FAILS ({rc}, {dt:.1f} s) for {' '.join(sel)}: {what}", flush=True)
                    return 1
            print(f"baseline: {len(set(m.tests for m in mutants))} test selections pass unmutated "
                  f"({time.perf_counter() - t_start:.0f} s)", flush=True)
        for m in mutants:
            original = apply(tree, m)
            if original is None:
                verdict, dt, what = "stale", 0.0, f"the original text is not once in {m.file}"
            else:
                try:
                    rc, dt, what = run_tests(tree, m.tests, args.timeout)
                finally:
                    (tree / m.file).write_text(original, encoding="utf-8")
                verdict = VERDICT.get(rc, "error")
                if verdict == "SURVIVED":
                    what = m.why or "no test failed"
            counts[verdict] = counts.get(verdict, 0) + 1
            print(f"{verdict:9s} {m.name:34s} {dt:6.1f} s  {what}", flush=True)

    caught = counts.get("caught", 0) + counts.get("timeout", 0)
    rest = ", ".join(f"{counts[k]} {k.lower()}" for k in ("SURVIVED", "timeout", "error", "stale") if counts.get(k))
    print(f"\n{caught} of {len(mutants)} mutants caught" + (f" ({rest})" if rest else "")
          + f" in {time.perf_counter() - t_start:.0f} s")
    return 0 if caught == len(mutants) else 1


if __name__ == "__main__":
    sys.exit(main())
