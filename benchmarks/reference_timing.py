"""The physical reference tier against Mitsuba's own ``mi.render``, side by side in one run.

    python benchmarks/reference_timing.py [--baseline TREE] [--parts spp,error,builtins,report]
                                          [--reps N] [--stderr E]

Parts (each prints its table and ratios):

- ``spp`` — equal spp on a scene Mitsuba's built-in plugins express exactly (a diffuse
  sphere on a diffuse floor, one point light, ``path``; 320×240): ``mi.render`` of the same
  scene with ``diffuse`` and ``point`` against ``reference.render(tier="physical", spp=…)``,
  64 and 256 spp, and whether the two agree within their noise.
- ``error`` — equal standard error on the same scene with three point lights: the
  physical tier renders until its standard error is ``--stderr`` (default 0.01); ``mi.render``
  gets the spp that its own variance (measured from repeated renders) says reach the same
  standard error over the same pixels, with its own emitter sampling.
- ``builtins`` — the four built-in scenes' physical references at ``shadecmp report``'s
  settings: a standard error of a quarter of the model error's RMSE from a 16-spp pilot
  (at least 0.001), at least 256 spp, at most 1024.
- ``report`` — a cold ``shadecmp report`` of the four built-ins (fresh cache, default settings).

``--baseline TREE`` runs every physical measurement also on another checkout (e.g. the
branch's starting commit: ``git archive COMMIT | tar -x -C /tmp/base``). Each tree runs in
its own worker process (its ``localmodel``/``reference`` first on ``sys.path``), warmed up
once per scene; tasks go to the workers in turn, so that the load of a shared machine falls
on all variants alike; times are medians of ``--reps`` runs (the built-ins and the report:
one run each). ``mi.render`` times the render alone, its scene built beforehand; the
physical tier's times are ``reference.render`` end to end (``Reference.seconds``: first
hits, Mitsuba scene, paths, moments), with the scene's Mitsuba objects kept between
references where the tree keeps them (``reference.forget``), as a report's references of
one scene do.
"""

from __future__ import annotations

import argparse
import json
import math

import numpy as np
import os
import statistics
import subprocess
import sys
import tempfile
import time

HERE = os.path.dirname(os.path.abspath(__file__))
TREE = os.path.dirname(HERE)

CENTRE = [0.0, 0.0, -4.0]


def two_diffuse(lights: int = 1, width: int = 320, height: int = 240) -> dict:
    """A diffuse sphere on a diffuse floor (a flat box) under 1–3 white-ish point lights,
    no ambient, no specular: Mitsuba's ``diffuse`` and ``point`` express it exactly, and
    light reflects between the two objects (``path``)."""
    positions = [[0.6, 2.0, -2.5, 1.0], [-1.5, 1.5, -3.0, 1.0], [1.5, 0.8, -5.5, 1.0]]
    colours = [[1.0, 1.0, 1.0], [0.6, 0.7, 1.0], [1.0, 0.7, 0.5]]
    return {"name": f"two-diffuse-{lights}", "camera": {"width": width, "height": height, "fovy": 35.0,
                                                        "eye": [0.0, 1.5, 0.0], "center": CENTRE},
            "light_model": {"ambient": [0.0, 0.0, 0.0]},
            "lights": [{"position": positions[k], "diffuse": colours[k], "specular": [0, 0, 0]}
                       for k in range(lights)],
            "objects": [
                {"shape": "sphere", "radius": 1.0, "transform": [{"translate": CENTRE}],
                 "material": {"diffuse": [0.5, 0.5, 0.5], "specular": [0, 0, 0]}},
                {"shape": "cube", "size": 1.0,
                 "transform": [{"translate": [0.0, -1.05, -4.0]}, {"scale": [6.0, 0.1, 6.0]}],
                 "material": {"diffuse": [0.6, 0.6, 0.6], "specular": [0, 0, 0]}}]}


# --------------------------------------------------------------------------------------
# Worker: one process per source tree, tasks as JSON lines on stdin
# --------------------------------------------------------------------------------------

def worker() -> None:
    import localmodel as lm
    import reference
    from localmodel._platform import dr, mi
    from reference.surfaces import mitsuba_shape

    scenes, builtin = {}, {}

    def load(spec):
        key = json.dumps(spec, sort_keys=True)
        if key not in scenes:
            scenes[key] = lm.load_scene(spec)
        return scenes[key]

    def builtin_scene(spec):
        """The physical mapping of ``spec`` with Mitsuba's built-in plugins and a camera
        through GL's pixel grid (box filter, random positions in the pixel)."""
        key = json.dumps(spec, sort_keys=True)
        if key not in builtin:
            scene = load(spec)
            surfs = reference.surfaces(scene)
            mapping = reference.physical_mapping(scene, surfs)
            cam = scene.camera
            d = {"type": "scene", "integrator": {"type": mapping["integrator"], "max_depth": -1}
                 if mapping["integrator"] == "path" else {"type": "direct"},
                 "sensor": {"type": "perspective", "fov_axis": "y", "fov": cam.fovy, "near_clip": cam.near,
                            "far_clip": cam.far,
                            "to_world": mi.ScalarTransform4f().look_at(origin=[0, 0, 0], target=[0, 0, -1],
                                                                       up=[0, 1, 0]),
                            "film": {"type": "hdrfilm", "width": cam.width, "height": cam.height,
                                     "pixel_format": "rgb", "rfilter": {"type": "box"}},
                            "sampler": {"type": "independent"}}}
            mats = {m["object"]: m for m in mapping["materials"]}
            for s in surfs:
                m = mats[s.index]
                assert not any(m["specular"]) and not any(m["emission"]), "not expressible by 'diffuse'"
                bsdf = mi.load_dict({"type": "diffuse", "reflectance": {"type": "rgb", "value": m["diffuse"]}})
                d[f"object{s.index}"] = mitsuba_shape(s, bsdf=bsdf)
            for li in mapping["lights"]:
                assert li["type"] == "point", "not expressible by 'point'"
                d[f"light{li['index']}"] = {"type": "point", "position": li["position"],
                                            "intensity": {"type": "rgb", "value": li["intensity"]}}
            assert not any(mapping["environment"]), "no ambient in these scenes"
            builtin[key] = mi.load_dict(d)
        return builtin[key]

    def run(task):
        kind = task["kind"]
        if kind == "physical":
            scene = load(task["scene"])
            kw = {k: task[k] for k in ("spp", "stderr", "min_spp", "max_spp", "seed", "samples")
                  if task.get(k) is not None}
            if task.get("forget") and hasattr(reference, "forget"):
                reference.forget()
            t = time.perf_counter()
            r = reference.render(scene, "physical", cache=False, progress=False, **kw)
            wall = time.perf_counter() - t
            if task.get("save"):
                np.savez(task["save"], image=r.image, variance=r.variance, coverage=r.coverage)
            return {"seconds": r.seconds, "wall": wall, "spp": r.spp, "rms": r.stderr["rms"],
                    "per_component": r.stderr["spp_per_component"], "integrator": r.integrator,
                    "capped": r.stderr["capped"]}
        if kind == "mi.render":
            ms = builtin_scene(task["scene"])
            t = time.perf_counter()
            img = np.array(mi.render(ms, spp=task["spp"], seed=task.get("seed", 0)), dtype=np.float64)
            dr.sync_thread()
            seconds = time.perf_counter() - t
            if task.get("save"):
                np.save(task["save"], img)
            return {"seconds": seconds}
        if kind == "mi.scene":
            key = json.dumps(task["scene"], sort_keys=True)
            builtin.pop(key, None)
            t = time.perf_counter()
            builtin_scene(task["scene"])
            dr.sync_thread()
            return {"seconds": time.perf_counter() - t}
        if kind == "builtin_names":
            return {"names": lm.builtin_scenes()}
        if kind == "report_target":
            return {"target": report_target(load(task["scene"]))}
        raise ValueError(kind)

    def report_target(scene):
        """``shadecmp report``'s physical standard error: a quarter of the model error's RMSE
        (exact against a 16-spp physical pilot), at least 0.001."""
        exact = reference.render(scene, "exact", cache=False)
        pilot = reference.render(scene, "physical", spp=16, cache=False, progress=False)
        from compare.study import model_error

        return max(1e-3, model_error(exact, pilot, scene.options.clamp)["rmse"] / 4)

    for line in sys.stdin:
        task = json.loads(line)
        try:
            out = {"ok": True, **run(task)}
        except Exception as e:  # noqa: BLE001  (report it to the parent, keep serving)
            out = {"ok": False, "error": f"{type(e).__name__}: {e}"}
        print(json.dumps(out), flush=True)


class Worker:
    """A worker process importing shadecmp from ``tree``."""

    def __init__(self, name: str, tree: str):
        self.name, self.tree = name, tree
        env = dict(os.environ, PYTHONPATH=tree + os.pathsep + os.environ.get("PYTHONPATH", ""))
        self.proc = subprocess.Popen([sys.executable, os.path.abspath(__file__), "--worker"], cwd=tree, env=env,
                                     stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)

    def __call__(self, **task) -> dict:
        self.proc.stdin.write(json.dumps(task) + "\n")
        self.proc.stdin.flush()
        line = self.proc.stdout.readline()
        if not line:
            raise RuntimeError(f"{self.name}: the worker process ended (exit {self.proc.wait()}; "
                               "-9 is a kill, e.g. by the kernel's out-of-memory killer)")
        out = json.loads(line)
        if not out.pop("ok"):
            raise RuntimeError(f"{self.name}: {out['error']}")
        return out

    def close(self) -> None:
        self.proc.stdin.close()
        self.proc.wait()


def median(xs):
    return statistics.median(xs)


# --------------------------------------------------------------------------------------
# Parts
# --------------------------------------------------------------------------------------

def part_spp(workers, reps, tmp):
    new = workers["this tree"]
    spec = two_diffuse(1)
    print("\n## Equal spp: built-in-expressible scene (diffuse sphere + floor, 1 point light, path, 320×240)")
    for w in workers.values():                                   # warm-up: kernels, first hits, scenes
        w(kind="physical", scene=spec, spp=4)
    new(kind="mi.render", scene=spec, spp=4)
    build = new(kind="mi.scene", scene=spec)["seconds"]
    rows = []
    for spp in (64, 256):
        times = {"mi.render": []} | {name: [] for name in workers}
        for rep in range(reps):
            times["mi.render"].append(new(kind="mi.render", scene=spec, spp=spp, seed=rep)["seconds"])
            for name, w in workers.items():
                times[name].append(w(kind="physical", scene=spec, spp=spp, seed=rep)["seconds"])
        rows.append((spp, {k: median(v) for k, v in times.items()}))
    base = "mi.render"
    names = ["mi.render"] + list(workers)
    print(f"{'spp':>5s} " + " ".join(f"{n:>22s}" for n in names) + "   ratios to mi.render")
    for spp, t in rows:
        print(f"{spp:5d} " + " ".join(f"{t[n]:21.2f}s" for n in names) + "   "
              + ", ".join(f"{n} {t[n] / t[base]:.2f}×" for n in names[1:]))
    print(f"(medians of {reps}; mi.render's scene construction, not in its times: {build:.3f} s)")

    # Agreement within the noise, over fully covered pixels away from edges. mi.render
    # averages the pixel area (box filter, random positions); the physical tier here too,
    # with 4×4 strata per pixel (samples=4) and 16 paths each. mi.render's variance comes
    # from k renders, so z follows Student's t with k − 1 degrees of freedom.
    k = 8
    for rep in range(k):
        new(kind="mi.render", scene=spec, spp=64, seed=100 + rep, save=os.path.join(tmp, f"mi{rep}.npy"))
    new(kind="physical", scene=spec, spp=16, samples=4, seed=7, save=os.path.join(tmp, "phys.npz"))
    mis = np.stack([np.load(os.path.join(tmp, f"mi{rep}.npy")) for rep in range(k)])
    phys = np.load(os.path.join(tmp, "phys.npz"))
    # Away from shadow edges too: there 16 strata and random positions cover a hard edge
    # differently, pixel by pixel (up to 1/16 of the contrast).
    grey = phys["image"].mean(axis=2)
    smooth = np.ones_like(grey, bool)
    for axis in (0, 1):
        step = np.abs(np.roll(grey, 1, axis=axis) - np.roll(grey, -1, axis=axis))
        smooth &= step < 0.02 * max(float(grey.max()), 1e-9)
    inner = interior(phys["coverage"]) & smooth
    v = mis.var(axis=0, ddof=1) / k + phys["variance"]
    keep = inner[..., None] & (v > 0)
    z = (mis.mean(axis=0) - phys["image"])[keep] / np.sqrt(v[keep])
    d = (mis.mean(axis=0) - phys["image"])[keep]
    print(f"agreement over {inner.sum()} interior pixels off shadow edges, physical (4×4 strata × 16 spp) against the mean of "
          f"{k} mi.render (64 spp each): z mean {z.mean():+.3f}, s.d. {z.std():.3f} (t with {k - 1} d.o.f.: "
          f"{math.sqrt((k - 1) / (k - 3)):.3f}), |z| > 5: {np.mean(np.abs(z) > 5):.2%} (t: 0.16 %); "
          f"mean difference {d.mean():+.2e} ± {math.sqrt(v[keep].sum()) / keep.sum():.1e} "
          f"(mean value {phys['image'][keep].mean():.3f})")


def interior(coverage):
    """Fully covered pixels whose four neighbours are fully covered too."""
    full = coverage == 1
    inner = full.copy()
    for axis in (0, 1):
        for shift in (1, -1):
            inner &= np.roll(full, shift, axis=axis)
    return inner


def part_error(workers, reps, tmp, target):
    new = workers["this tree"]
    spec = two_diffuse(3)
    print(f"\n## Equal standard error: the same scene with 3 point lights (path, 320×240), "
          f"target {target:g} RMS over lit pixels")
    for w in workers.values():
        w(kind="physical", scene=spec, spp=4)
    new(kind="mi.render", scene=spec, spp=4)
    phys = {name: [] for name in workers}
    info = {}
    for rep in range(reps):
        for name, w in workers.items():
            r = w(kind="physical", scene=spec, stderr=target, max_spp=4096, seed=rep,
                  save=os.path.join(tmp, f"err-{name.replace(' ', '_')}.npz") if rep == 0 else None)
            phys[name].append(r["seconds"])
            info.setdefault(name, r)
    # The physical tier's standard error over the interior pixels (mi.render's area
    # sampling adds edge noise the physical tier does not have; leave the edges out).
    ref = np.load(os.path.join(tmp, "err-this_tree.npz"))
    inner = interior(ref["coverage"])
    e_phys = math.sqrt(np.mean(ref["variance"].max(axis=2)[inner]))
    # mi.render's own variance at s0 spp, from k independent renders: E(s) = E(s0)·√(s0/s).
    s0, k = 64, 6
    for rep in range(k):
        new(kind="mi.render", scene=spec, spp=s0, seed=200 + rep, save=os.path.join(tmp, f"e{rep}.npy"))
    imgs = np.stack([np.load(os.path.join(tmp, f"e{rep}.npy")) for rep in range(k)])
    e_mi0 = math.sqrt(np.mean(imgs.var(axis=0, ddof=1).max(axis=2)[inner]))
    spp_mi = int(math.ceil(s0 * (e_mi0 / e_phys) ** 2))
    mi_reps = reps if spp_mi <= 4096 else 1          # minutes per render: once
    mi_times = [new(kind="mi.render", scene=spec, spp=spp_mi, seed=rep)["seconds"] for rep in range(mi_reps)]
    t_mi = median(mi_times)
    print(f"physical (this tree): {info['this tree']['spp']} spp, standard error {info['this tree']['rms']:.4f} "
          f"over lit pixels, {e_phys:.4f} over the {inner.sum()} interior pixels")
    print(f"mi.render: {e_mi0:.4f} at {s0} spp over the same pixels, so {spp_mi} spp for {e_phys:.4f}")
    print(f"{'variant':28s} {'seconds':>8s} {'spp':>6s}  ratio to mi.render")
    print(f"{'mi.render (built-ins)':28s} {t_mi:8.2f} {spp_mi:6d}  1.00×")
    for name in workers:
        t = median(phys[name])
        print(f"{'physical, ' + name:28s} {t:8.2f} {info[name]['spp']:6d}  {t / t_mi:.2f}×  "
              f"(reached {info[name]['rms']:.4f}; {info[name]['per_component']})")
    print(f"(medians of {reps}; mi.render: of {mi_reps})")


def part_builtins(workers, tmp):
    new = workers["this tree"]
    print("\n## The built-ins' physical references at `shadecmp report`'s settings (one run each)")
    print(f"{'scene':18s} {'target':>8s} " + " ".join(f"{n + ' s':>16s} {'spp':>5s} {'reached':>8s}" for n in workers)
          + "   ratio")
    for k, name in enumerate(new(kind="builtin_names")["names"]):
        target = new(kind="report_target", scene=name)["target"]
        out = {}
        order = list(workers.items())
        for wname, w in (order if k % 2 == 0 else order[::-1]):      # alternate who goes first
            out[wname] = w(kind="physical", scene=name, stderr=target, min_spp=256, max_spp=1024, seed=0)
        # The same, with nothing kept from the pilot (first hits, Mitsuba scene built again).
        cold = new(kind="physical", scene=name, stderr=target, min_spp=256, max_spp=1024, seed=0, forget=True)
        cells = " ".join(f"{out[n]['seconds']:16.1f} {out[n]['spp']:5d} {out[n]['rms']:8.4f}" for n in workers)
        ratio = ""
        if "baseline" in out:
            ratio = f"{out['baseline']['seconds'] / out['this tree']['seconds']:.2f}× faster"
        print(f"{name:18s} {target:8.4f} {cells}   {ratio}; this tree cold {cold['seconds']:.1f} s", flush=True)


def part_report(trees, tmp):
    print("\n## Cold `shadecmp report` of the four built-ins (fresh cache, default settings; one run each)")
    for name, tree in trees.items():
        cache = tempfile.mkdtemp(prefix="cache-", dir=tmp)
        out = tempfile.mkdtemp(prefix="report-", dir=tmp)
        env = dict(os.environ, PYTHONPATH=tree, SHADECMP_CACHE=cache)
        t = time.perf_counter()
        p = subprocess.run([sys.executable, "-m", "compare.cli", "report", "-o", out], cwd=tree, env=env,
                           capture_output=True, text=True)
        seconds = time.perf_counter() - t
        status = "ok" if p.returncode == 0 else f"exit {p.returncode}: {p.stderr.strip().splitlines()[-1:]}"
        print(f"{name:12s} {seconds:7.1f} s ({seconds / 60:.0f} min {seconds % 60:02.0f} s)  {status}", flush=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--baseline", help="another checkout of shadecmp, measured side by side")
    ap.add_argument("--parts", default="spp,error,builtins", help="spp,error,builtins,report")
    ap.add_argument("--reps", type=int, default=5)
    ap.add_argument("--stderr", type=float, default=0.01)
    args = ap.parse_args()
    if args.worker:
        worker()
        return
    sys.stdout.reconfigure(line_buffering=True)
    trees = {"this tree": TREE} | ({"baseline": os.path.abspath(args.baseline)} if args.baseline else {})
    parts = args.parts.split(",")
    print("trees: " + ", ".join(f"{k} = {v}" for k, v in trees.items()))
    print(f"machine: {os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.1f} at start")
    with tempfile.TemporaryDirectory(prefix="shadecmp-bench-") as tmp:
        workers = {name: Worker(name, tree) for name, tree in trees.items()}
        try:
            if "spp" in parts:
                part_spp(workers, args.reps, tmp)
            if "error" in parts:
                part_error(workers, args.reps, tmp, args.stderr)
            if "builtins" in parts:
                part_builtins(workers, tmp)
        finally:
            for w in workers.values():
                w.close()
        if "report" in parts:
            part_report(trees, tmp)
    print(f"load average {os.getloadavg()[0]:.1f} at the end")


if __name__ == "__main__":
    main()
