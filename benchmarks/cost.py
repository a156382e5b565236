"""Does kernel time follow work? A least-squares line through seed-example-2's sweep.

Every configuration of the tessellation sweep (flat, Gouraud, Phong at 4…400 slices) is
timed as the report times it (compare.timing.time_modes: interleaved, medians with 95 %
intervals) and its work counted (compare.work). The kernel time is then fitted as

    kernel_ms ≈ a + b · flops_per_frame + c · interpolated floats + d · triangles

(lighting work, the floats interpolated across the covered fragments, the triangles the
frame's kernels gather from), and the fit's R², its residuals and the rows that deviate
most are printed. A time is never asserted: this prints.

    python benchmarks/cost.py [--quick] [--scene NAME]
"""

from __future__ import annotations

import argparse

import numpy as np

import localmodel as lm
import reference
from compare import analysis


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scene", default="seed-example-2")
    ap.add_argument("--quick", action="store_true", help="6 levels instead of 11")
    args = ap.parse_args()
    scene = lm.load_scene(args.scene)
    exact = reference.render(scene, "exact", progress=False)
    levels = analysis.default_levels(scene, quick=args.quick)
    rows = analysis.tessellation_sweep(scene, levels, reference=exact)
    X = np.array([[1.0, r["flops_per_frame"] / 1e6, r["fragments_lit"] * r["interpolated_per_fragment"] / 1e6,
                   r["triangles"] / 1e6] for r in rows])
    y = np.array([r["kernel_ms"] for r in rows])
    coef, *_ = np.linalg.lstsq(X, y, rcond=None)
    fit = X @ coef
    residual = y - fit
    r2 = 1.0 - float(residual @ residual) / float(((y - y.mean()) ** 2).sum())
    print(f"# {args.scene}: {len(rows)} configurations, kernel ms = a + b·Mflops + c·M interpolated floats + "
          f"d·M triangles")
    print(f"a = {coef[0]:.3g} ms, b = {coef[1]:.3g} ms/Mflop, c = {coef[2]:.3g} ms/M floats, d = {coef[3]:.3g} "
          f"ms/M triangles; R² = {r2:.3f}, residual RMS {np.sqrt(np.mean(residual ** 2)):.3g} ms "
          f"({100 * np.sqrt(np.mean((residual / y) ** 2)):.0f} % relative)")
    print(f"{'mode':8s} {'level':>5s} {'triangles':>9s} {'Mflops':>8s} {'kernel ms [95 % CI]':>24s} {'fit':>7s} "
          f"{'residual':>9s}")
    for r, f, e in sorted(zip(rows, fit, residual), key=lambda t: (t[0]["mode"], t[0]["level"])):
        lo, hi = r["kernel_ms_ci"]
        print(f"{r['mode']:8s} {r['level']:5d} {r['triangles']:9d} {r['flops_per_frame'] / 1e6:8.3g} "
              f"{r['kernel_ms']:8.3g} [{lo:6.3g}, {hi:6.3g}] {f:7.3g} {e:+9.3g}")


if __name__ == "__main__":
    main()
