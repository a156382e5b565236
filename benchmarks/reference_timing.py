"""Run time of both reference tiers for the built-in scenes at default settings.

Uncached (``cache=False``), one run each, on whatever machine runs it: the numbers in the
README come from this script. The physical tier stops at the default standard error
(``reference.DEFAULT_STDERR``, RMS over lit pixels) or at the spp cap.

    python benchmarks/reference_timing.py [SCENE ...]
"""

import sys

import localmodel as lm
import reference

names = sys.argv[1:] or lm.builtin_scenes()
print(f"{'scene':18s} {'tier':8s} {'integrator':26s} {'seconds':>8s} {'spp':>6s} {'stderr rms':>10s} "
      f"{'p99':>8s}  spp per component")
for name in names:
    scene = lm.load_scene(name)
    for tier in reference.TIERS:
        ref = reference.render(scene, tier, cache=False, progress=False)
        s = ref.stderr
        print(f"{name:18s} {tier:8s} {ref.integrator:26s} {ref.seconds:8.2f} {ref.spp or '-':>6} "
              f"{s.get('rms', float('nan')):10.4f} {s.get('p99', float('nan')):8.4f}  "
              f"{s.get('spp_per_component', '')}{'  capped' if s.get('capped') else ''}", flush=True)
