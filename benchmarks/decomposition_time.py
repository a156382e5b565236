"""What the model-error decomposition adds to a report, against the physical tier's own time.

    python benchmarks/decomposition_time.py [--scene NAME] [--reps N] [--stderr E] [--min-spp N]

At ``shadecmp report``'s settings for the physical reference (a standard error of a quarter
of the model error's RMSE from a 16-spp pilot, at least 0.001, at least 256 and at most
1024 spp; ``--stderr`` fixes it instead), in one process, interleaved: the physical tier
(``reference.render(tier="physical", cache=False)``, end to end), ``reference.decompose``
without the material fits (with where its time went: ``ModelErrorDecomposition.timings``,
and "the rest": the first hits, the mapping, the Mitsuba scene) and the fits alone
(``materials_table``, cold: its cache cleared). Each repetition forgets the scene's Mitsuba objects first (``reference.forget``),
so every render builds its own; the Dr.Jit kernels are compiled in a warm-up round that is
not counted. Prints each run and the medians' ratios to the physical tier. Times on a
shared machine move with its load: read the ratios, measured side by side, not the seconds.
"""

from __future__ import annotations

import argparse
import statistics
import time

import localmodel as lm
import reference
from reference import decomposition, fitting
from reference.physical import physical_mapping
from reference.tiers import _surfaces_and_hits


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scene", default="seed-example-2")
    ap.add_argument("--reps", type=int, default=3)
    ap.add_argument("--stderr", type=float, default=None)
    ap.add_argument("--min-spp", type=int, default=256)
    args = ap.parse_args()
    scene = lm.load_scene(args.scene)
    if args.stderr is None:
        exact = reference.render(scene, "exact", cache=False, progress=False)
        pilot = reference.render(scene, "physical", spp=16, cache=False, progress=False)
        m = exact.defined & pilot.defined
        rmse = float(((exact.image - pilot.image)[m] ** 2).mean() ** 0.5)
        stderr = max(1e-3, rmse / 4)
    else:
        stderr = args.stderr
    print(f"{args.scene}: stderr target {stderr:.3g}, min_spp {args.min_spp}, max_spp 1024")
    surfs, hits = _surfaces_and_hits(scene, 1)
    mapping = physical_mapping(scene, surfs)

    def physical(seed):
        reference.forget()
        t = time.perf_counter()
        r = reference.render(scene, "physical", stderr=stderr, min_spp=args.min_spp, seed=seed, cache=False,
                             progress=False)
        return time.perf_counter() - t, r.spp

    def chain(seed):
        reference.forget()
        t = time.perf_counter()
        d = reference.decompose(scene, stderr=stderr, min_spp=args.min_spp, seed=seed, fit_materials=False,
                                progress=False)
        s = time.perf_counter() - t
        where = ", ".join(f"{k} {v:.2f}" for k, v in d.timings.items() if k != "materials")
        return s, f"{d.spp}; {where}; the rest {s - sum(d.timings.values()):.2f}"

    def fits(_seed):
        fitting._fit_gl_cached.cache_clear()
        t = time.perf_counter()
        rows = decomposition.materials_table(scene, mapping)
        return time.perf_counter() - t, len(rows)

    runs = {"physical": [], "chain": [], "fits": []}
    for rep in range(args.reps + 1):
        for name, f in (("physical", physical), ("chain", chain), ("fits", fits)):
            s, n = f(rep)
            if rep:                                   # rep 0 compiles the kernels
                runs[name].append(s)
            print(f"  {'warm-up' if rep == 0 else f'rep {rep}'}: {name:8s} {s:7.2f} s ({n})", flush=True)
    med = {k: statistics.median(v) for k, v in runs.items()}
    print(f"medians: physical {med['physical']:.2f} s, chain {med['chain']:.2f} s, fits {med['fits']:.2f} s")
    print(f"chain / physical = {med['chain'] / med['physical']:.2f}; "
          f"(chain + fits) / physical = {(med['chain'] + med['fits']) / med['physical']:.2f}")


if __name__ == "__main__":
    main()
