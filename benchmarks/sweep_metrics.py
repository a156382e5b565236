"""A report's metrics alone, of its tessellation sweep or of the modes at the scene's own
level, this tree against another checkout, side by side in one run.

    python benchmarks/sweep_metrics.py [--baseline DIR] [--scene NAME] [--part sweep|scene]
                                       [--rounds N] [--pairs N]

Each run is a fresh process with ``PYTHONPATH`` at its tree. It renders the report's sweep
of SCENE (every mode at every default level, against the exact tier, untimed), then times
what the report computes of each image there: ``compare.metrics.metrics`` without FLIP and
SSIM over the compared pixels, with the highlight region's metrics (``regions=``, or in a
tree before it a second call over the region); with ``--part scene``, what the report
computes at the scene's own level instead, ``evaluate_modes(..., keep_images=True,
timed=False)`` of the three modes with FLIP, SSIM and the error maps (its visibility and
warm first shades included, a few ms), ``--rounds`` times over
all images, after one round untimed (colour-science's import and first calls). The two
trees' processes alternate, ``--pairs`` of each, so that a change of the machine's load
reaches both alike. Printed: each process's median round, then per tree the median over
its rounds with their range, and the median of the per-process ratios of this tree's
median round to the baseline's with its 95 % interval (order statistics). The metrics'
values are the same in both trees (checked). On a shared machine read the ratios.
"""

from __future__ import annotations

import argparse
import inspect
import json
import statistics
import time

from _trees import add_baseline, run_child, tree_paths


def child(scene_name: str, rounds: int, part: str = "sweep") -> dict:
    """The measurement in this process (the tree on ``sys.path``)."""
    import localmodel as lm
    from compare.analysis import _regions, default_levels, evaluate_modes, with_level
    from compare.metrics import compared_mask, metrics
    from reference import render as render_reference

    scene = lm.load_scene(scene_name)
    ref = render_reference(scene, "exact")
    regions = _regions(scene, ref)
    pairs = []
    for level in default_levels(scene) if part == "sweep" else ():
        s = with_level(scene, level)
        vis = lm.visibility(s)
        mask = compared_mask(vis.coverage, ref.coverage, ref.image, vis.objects, ref.objects)
        for mode in lm.MODES:
            pairs.append((lm.resolve(vis, lm.shade(s, vis, mode)), mask))

    clamped = scene.options.clamp
    together = "regions" in inspect.signature(metrics).parameters     # a tree before metrics(regions=)

    def scene_round() -> list:
        rows, _ = evaluate_modes(scene, ref, lm.MODES, regions=regions, keep_images=True, timed=False)
        return [[r[k] for k in ("de2000_mean", "flip_mean", "ssim", "highlight_de2000_mean")] for r in rows]

    def sweep_round() -> list:
        out = []
        for img, mask in pairs:
            if together:
                m = metrics(img, ref.image, ref.variance, mask, clamped=clamped, flip=False, ssim=False,
                            regions=regions)
                subs = [m["regions"][name] for name in regions]
            else:
                m = metrics(img, ref.image, ref.variance, mask, clamped=clamped, flip=False, ssim=False)
                subs = [metrics(img, ref.image, ref.variance, mask & region, clamped=clamped, flip=False,
                                ssim=False) if (mask & region).any() else None for region in regions.values()]
            out += [m["de2000_mean"], *(None if x is None else x["de2000_mean"] for x in subs)]
        return out

    one_round = scene_round if part == "scene" else sweep_round
    values = one_round()
    seconds = []
    for _ in range(rounds):
        t0 = time.perf_counter()
        one_round()
        seconds.append(time.perf_counter() - t0)
    return {"seconds": seconds, "images": len(pairs), "pixels": int(sum(m.sum() for _, m in pairs)),
            "values": values}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    add_baseline(ap)
    ap.add_argument("--scene", default="seed-example-2")
    ap.add_argument("--part", choices=("sweep", "scene"), default="sweep",
                    help="the sweep's metrics (default) or the modes at the scene's own level")
    ap.add_argument("--rounds", type=int, default=5, help="timed rounds per process (default 5)")
    ap.add_argument("--pairs", type=int, default=6, help="processes per tree (default 6)")
    a = ap.parse_args()
    if a.child:
        print(json.dumps(child(a.scene, a.rounds, a.part)))
        return
    from compare.stats import median_ci

    trees = tree_paths(a.baseline)
    got: dict[str, list[dict]] = {name: [] for name in trees}
    for k in range(a.pairs):
        for name, tree in (trees.items() if k % 2 == 0 else reversed(trees.items())):
            m = run_child(__file__, tree, "--scene", a.scene, "--rounds", str(a.rounds), "--part", a.part)
            got[name].append(m)
            print(f"process {k + 1}  {name:8s} median round {statistics.median(m['seconds']):.3f} s "
                  f"({m['images']} images, {m['pixels']} compared pixels)", flush=True)
    print()
    for name, ms in got.items():
        s = [x for m in ms for x in m["seconds"]]
        print(f"{name:8s} median round {statistics.median(s):.3f} s [{min(s):.3f}, {max(s):.3f}]")
    if "baseline" in got:
        same = all(t["values"] == b["values"] for t, b in zip(got["this"], got["baseline"]))
        ratios = [statistics.median(t["seconds"]) / statistics.median(b["seconds"])
                  for t, b in zip(got["this"], got["baseline"])]
        med, lo, hi = median_ci(ratios)
        print(f"this ÷ baseline: {med:.2f} [{lo:.2f}, {hi:.2f}] over {len(ratios)} pairs of processes; "
              f"values {'the same' if same else 'DIFFER'}")


if __name__ == "__main__":
    main()
