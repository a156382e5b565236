"""What loading a report's references from the disk cache costs, before and after arrays
were read on first use.

The references a report of SCENE uses (``compare_scene``, without OpenGL's timing) are
rendered once (or taken from ``$SHADECMP_CACHE``), and the arrays the report uses of each
are recorded. Each reference is then written twice into a temporary folder:

- **baseline** (the cache's format 2): one ``.npz`` (uncompressed zip) holding every
  array and a JSON header with the SHA-256 of each; a hit read every array through
  ``np.load`` (its CRC-32 checked by zipfile) and hashed each;
- **now** (:mod:`reference.cache`, format 3): the header read and checked at the hit, each
  array read and hashed when first used.

Rounds alternate the three ways of loading every reference, in a rotating order (the
page cache is warm: every file was just written): the baseline, now with the arrays the
report uses, and now with every array. Medians of the rounds and their ratios to the
baseline are printed; a time is never asserted.

    python benchmarks/cache_load.py [--scene seed-example-2] [--rounds 7]
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import statistics
import tempfile
import time

import numpy as np

import localmodel as lm
import reference
from compare import analysis
from compare.comparison import ComparisonSettings
from reference.tiers import _ARRAYS


def used_arrays(scene) -> list[tuple[reference.Reference, set]]:
    """The references ``compare_scene(scene)`` renders, each with the arrays it used."""
    seen = []
    render = analysis.render_reference

    def recording(*args, **kwargs):
        ref = render(*args, **kwargs)
        seen.append(ref)
        return ref

    analysis.render_reference = recording
    try:
        analysis.compare_scene(scene, ComparisonSettings(opengl=False), progress=False)
    finally:
        analysis.render_reference = render
    out = []
    for ref in seen:                     # a lazy reference holds what was used in its __dict__
        out.append((ref, {k for k in _ARRAYS if k in vars(ref)} if ref.cached else set(_ARRAYS)))
    return out


# ---- The baseline: format 2, as reference/cache.py wrote and read it before -------------

def _digest(a: np.ndarray) -> str:
    return hashlib.sha256(np.ascontiguousarray(a).tobytes()).hexdigest() + f":{a.dtype.str}:{a.shape}"


def store_npz(path: str, arrays: dict, meta: dict, key: str) -> None:
    header = {**meta, "key": key, "arrays": {k: _digest(v) for k, v in arrays.items()}}
    with open(path, "wb") as f:
        np.savez(f, __meta__=np.array(json.dumps(header, default=float)), **arrays)


def load_npz(path: str, key: str) -> dict:
    with np.load(path, allow_pickle=False) as z:
        meta = json.loads(str(z["__meta__"]))
        arrays = {name: z[name] for name in meta["arrays"]}
    assert meta["key"] == key
    for name, digest in meta["arrays"].items():
        assert _digest(arrays[name]) == digest, name
    return arrays


# ---- Timing ------------------------------------------------------------------------------

def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scene", default="seed-example-2")
    ap.add_argument("--rounds", type=int, default=7)
    args = ap.parse_args()
    refs = used_arrays(lm.load_scene(args.scene))
    with tempfile.TemporaryDirectory() as tmp:
        old, new = os.path.join(tmp, "format2"), os.path.join(tmp, "format3")
        os.makedirs(old)
        for ref, _ in refs:
            arrays, meta = ref.to_entry()
            store_npz(os.path.join(old, f"{ref.key}.npz"), arrays, meta, ref.key)
            reference.cache.store(ref.key, arrays, meta, new, capped=False)

        def baseline():
            return sum(sum(a.nbytes for a in load_npz(os.path.join(old, f"{r.key}.npz"), r.key).values())
                       for r, _ in refs)

        def now(only_used: bool):
            def run():
                n = 0
                for r, used in refs:
                    entry = reference.cache.load(r.key, new)
                    ref = reference.Reference.from_entry(entry, entry.meta)
                    for k in (used if only_used else _ARRAYS):
                        a = getattr(ref, k)
                        n += 0 if a is None else a.nbytes
                return n
            return run

        ways = {"baseline (format 2, every array)": baseline, "now, the arrays the report uses": now(True),
                "now, every array": now(False)}
        times = {name: [] for name in ways}
        read = {}
        for i in range(args.rounds):
            names = list(ways)
            for name in names[i % 3:] + names[:i % 3]:
                t0 = time.perf_counter()
                read[name] = ways[name]()
                times[name].append(time.perf_counter() - t0)
    base = statistics.median(times["baseline (format 2, every array)"])
    print(f"{args.scene}: {len(refs)} references, median of {args.rounds} interleaved rounds (warm page cache)")
    for name, ts in times.items():
        med = statistics.median(ts)
        print(f"  {name:34s} {med * 1e3:8.1f} ms  (min {min(ts) * 1e3:.1f}, max {max(ts) * 1e3:.1f})  "
              f"{read[name] / 2**20:7.1f} MiB read  {med / base:5.2f}x the baseline")


if __name__ == "__main__":
    main()
