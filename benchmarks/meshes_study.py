"""Measurements behind docs/scene-format.md's "Meshes and the teapot": the exact teapot's residuals and
proxy, Phong/Gouraud/flat convergence on it as the grid refines (whole teapot, spout and
handle highlights), and the finest-mesh truth of a mesh file (Loop displacement; how far
the teapot read from PLY and refined lies from the Bézier truth).

    python benchmarks/meshes_study.py            # about 3 minutes on 2 cores

Errors: mean CIEDE2000 (compare.metrics) over pixels fully covered by the same object in
both images; highlights: the brightest quarter of the exact image's specular-lit pixels
(compare's highlight rule is not used, to keep this script independent of compare's
sweep code) intersected with reference.part_masks.
"""

from __future__ import annotations

import sys
import time

import numpy as np

import localmodel as lm
import reference
from compare.metrics import metrics

sys.path.insert(0, "tests")
from meshes import bumpy, write_ply


def main():
    scene = lm.load_scene("teapot")
    t = time.perf_counter()
    surfs = reference.surfaces(scene)
    hits = reference.trace(scene, 1, surfs)
    exact = reference.render(scene, "exact", cache=False)
    print(f"exact teapot (640x480): {time.perf_counter() - t:.1f} s (surfaces and trace included twice); "
          f"proxy grid {surfs[0].segments[0]} ({len(surfs[0].proxy.faces):,} triangles), chord bound "
          f"{surfs[0].sagitta_px:.3g} px; residual before {hits.residual[0][0]:.2e}, after "
          f"{hits.residual[0][1]:.2e} of the size; unconverged {hits.unconverged}")
    masks = reference.part_masks(scene, hits=hits)
    lum = exact.image.mean(axis=2)
    lit = np.isfinite(lum) & (exact.coverage == 1)
    bright = lit & (lum >= np.quantile(lum[lit], 0.9))
    regions = {"spout": bright & masks["spout"], "handle": bright & masks["handle"]}
    print("highlight pixels:", {k: int(v.sum()) for k, v in regions.items()})
    print(f"{'grid':>5s} {'triangles':>9s}  " + "  ".join(f"{m + ' (spout, handle)':>30s}" for m in lm.MODES))
    for grid in (3, 4, 6, 8, 12, 16, 24, 32, 48, 64):
        s = lm.load_scene("teapot", grid=grid)
        vis = lm.visibility(s)
        mask = (vis.coverage == 1) & (exact.coverage == 1) & (vis.objects == exact.objects)
        cells = []
        for mode in lm.MODES:
            img = lm.render(s, mode)
            whole = metrics(img, exact.image, None, mask, clamped=True, flip=False, ssim=False)["de2000_mean"]
            parts = [metrics(img, exact.image, None, mask & r, clamped=True, flip=False, ssim=False)["de2000_mean"]
                     for r in regions.values()]
            cells.append(f"{whole:8.3g} ({parts[0]:7.3g}, {parts[1]:7.3g})")
        print(f"{grid:5d} {len(vis.geometry.faces):9d}  " + "  ".join(f"{c:>30s}" for c in cells))

    # ---- The finest mesh of a mesh file ----
    import tempfile, os  # noqa: E401
    tmp = tempfile.mkdtemp()
    tp = lm.geometry.teapot(1.0, 8)
    write_ply(os.path.join(tmp, "teapot.ply"), tp.positions, tp.faces, tp.normals)
    write_ply(os.path.join(tmp, "bumpy.ply"), *bumpy(5))
    for name in ("teapot.ply", "bumpy.ply"):
        s = lm.load_scene(os.path.join(tmp, name))
        t = time.perf_counter()
        sf = reference.surfaces(s)[0]
        print(f"{name}: {len(s.objects[0].mesh.faces):,} triangles, Loop {sf.segments[0]} levels "
              f"({len(sf.proxy.faces):,} triangles) in {time.perf_counter() - t:.1f} s; displacement max "
              f"{sf.displacement:.3g} scene units = {sf.displacement_px:.3g} px, RMS {sf.displacement_rms:.3g}")
    # the teapot's finest mesh against its true surface, same camera and lights
    doc = lm.load_scene(os.path.join(tmp, "teapot.ply")).document
    as_shape = {**doc, "objects": [{"shape": "teapot", "material": doc["objects"][0]["material"]}]}
    finest = reference.render(lm.load_scene(doc), "exact", cache=False)
    true = reference.render(lm.load_scene(as_shape), "exact", cache=False)
    both = (finest.coverage == 1) & (true.coverage == 1)
    m = metrics(finest.image, true.image, None, both, clamped=True, flip=False, ssim=False)
    mesh_scene = lm.load_scene(doc)
    ph = metrics(lm.render(mesh_scene, "phong"), true.image, None, both, clamped=True, flip=False, ssim=False)
    print(f"teapot grid 8 as a PLY: its finest mesh against the Bézier truth: mean dE00 {m['de2000_mean']:.3g}, "
          f"p95 {m['de2000_p95']:.3g}; Phong on the grid-8 mesh against the Bézier truth {ph['de2000_mean']:.3g}; "
          f"coverage differs on {int(((finest.coverage > 0) != (true.coverage > 0)).sum())} pixels")


if __name__ == "__main__":
    main()
