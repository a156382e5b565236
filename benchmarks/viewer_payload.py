"""The report viewer's payloads (``compare.report.html.viewer_payload``) at two zlib levels,
side by side in one process.

    python benchmarks/viewer_payload.py [--scene NAME] [--levels 6 9] [--rounds N]

The images are a report's kind: each mode (flat, gouraud, phong) of SCENE at its coarsest
and finest default levels and at its own, linear RGB at the scene's size. Each round encodes every
image at each level, the levels' order alternating from round to round. Printed per level:
the median seconds of a round with its range, and the bytes of the base64 data; then the
median of the per-round ratios of the second level's seconds to the first's with its 95 %
interval (order statistics), and the ratio of their sizes. The decoded pixels are the same
at every level (checked).
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

import localmodel as lm
from compare.analysis import default_levels, with_level
from compare.report.html import decode_payload, viewer_payload
from compare.stats import median_ci


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scene", default="seed-example-2")
    ap.add_argument("--levels", type=int, nargs=2, default=(6, 9))
    ap.add_argument("--rounds", type=int, default=11)
    a = ap.parse_args()
    scene = lm.load_scene(a.scene)
    levels = default_levels(scene)
    images = [lm.render(with_level(scene, level), mode) for level in (levels[0], levels[-1]) for mode in lm.MODES]
    images += [lm.render(scene, mode) for mode in lm.MODES]
    first, second = a.levels
    for img in images:
        np.testing.assert_array_equal(decode_payload(viewer_payload(img, level=first)),
                                      decode_payload(viewer_payload(img, level=second)))
    seconds: dict[int, list[float]] = {first: [], second: []}
    sizes = {lv: sum(len(viewer_payload(img, level=lv)["data"]) for img in images) for lv in (first, second)}
    for k in range(a.rounds):
        for lv in ((first, second) if k % 2 == 0 else (second, first)):
            t = time.perf_counter()
            for img in images:
                viewer_payload(img, level=lv)
            seconds[lv].append(time.perf_counter() - t)
    print(f"{len(images)} images of {images[0].shape[1]}x{images[0].shape[0]}, {a.rounds} rounds")
    for lv in (first, second):
        s = seconds[lv]
        print(f"level {lv}: median {statistics.median(s):.3f} s [{min(s):.3f}, {max(s):.3f}], {sizes[lv]} bytes")
    med, lo, hi = median_ci([b / f for f, b in zip(seconds[first], seconds[second])])
    print(f"level {second} ÷ level {first}: time {med:.2f} [{lo:.2f}, {hi:.2f}], bytes {sizes[second] / sizes[first]:.3f}")


if __name__ == "__main__":
    main()
