"""How much worse is Gouraud than Phong on the seed's sphere, per millisecond?

The report's steps as plain data: a tessellation sweep of flat, Gouraud and Phong against
the exact reference, the error at the specular highlight, the Pareto front and the
equal-quality table, written as a CSV and a log-log plot of your own.

    python examples/gouraud_vs_phong.py [OUT_DIR]
"""

import csv
import os
import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt

import localmodel as lm
import reference
from compare import analysis

out = sys.argv[1] if len(sys.argv) > 1 else "reports/example"
os.makedirs(out, exist_ok=True)

scene = lm.load_scene("seed-example-2", spin_angle=30.0)
exact = reference.render(scene, "exact")                       # cached on disk
highlight = analysis.highlight_mask(scene, exact)                 # where the exact specular term is large
rows = analysis.tessellation_sweep(scene, [4, 8, 16, 32, 64, 128, 256], reference=exact,
                                regions={"highlight": highlight})

with open(os.path.join(out, "sweep.csv"), "w", newline="") as f:
    keys = ["mode", "level", "triangles", "flops_per_frame", "kernel_ms", "kernel_ms_ci", "rmse", "de2000_mean",
            "highlight_de2000_mean"]
    w = csv.DictWriter(f, keys, extrasaction="ignore")
    w.writeheader()
    w.writerows(rows)

# The cheapest level: of those whose kernel-time interval overlaps the fastest one's, the least work.
for e in analysis.equal_quality(rows, thresholds=(1.0,)):
    if e["level"] is None:
        print(f"{e['mode']:8s} never reaches mean ΔE00 ≤ 1 in these levels")
        continue
    lo, hi = e[f"{e['cost']}_ci"]
    print(f"{e['mode']:8s} reaches mean ΔE00 ≤ 1 at {e['level']}×{e['level']}: {e['flops_per_frame']:.3g} flops"
          f" a frame, kernels {lo:.3g}–{hi:.3g} ms (95 % interval; tied: {e['tied_with'] or 'none'})")
print("Pareto front:", [(r["mode"], r["level"]) for r in analysis.pareto_front(rows)])

fig, ax = plt.subplots()
for mode in lm.MODES:
    pts = [(r["level"], r["highlight_de2000_mean"]) for r in rows if r["mode"] == mode]
    ax.loglog(*zip(*pts), marker="o", label=mode)
ax.set_xlabel("slices = stacks")
ax.set_ylabel("mean ΔE00 at the highlight")
ax.legend()
fig.savefig(os.path.join(out, "highlight.png"), dpi=100)
print(f"wrote {out}/sweep.csv and {out}/highlight.png")
