"""shadecmp against Mesa's llvmpipe, numpy and its own ray casting, side by side in one run.

    python benchmarks/performance.py [--quick] [--runs N] [--sections 3,4]

Ratios, not absolutes: every comparison is measured in the same run, the two sides
interleaved (A, B, A, B, ...) so that a change of the machine's load hits both. The frame
ratios (sections 3 and 4) are the median of the per-pair ratios, with a distribution-free
95 % interval for that median (order statistics of the pairs; :func:`median_interval`). Every
timing is the median of several runs, each ended by ``dr.sync_thread()`` (Dr.Jit) or by
``glReadPixels`` (GL); first runs (compilation, GL's shader generation) are excluded and
reported apart. The process's CPU time is printed beside the wall time of the Dr.Jit
measurements: on a shared machine it moves less with the load of other programs.

1. Visibility by rasterization (GL's rules, ``method="raster"``) against ray casting
   (``method="raycast"``, the acceleration structure kept): seed-example-2 at 500² (the
   400×400 sphere, 319,200 triangles) and a 64×64 sphere filling a 1024² frame.
2. How visibility time grows with triangles: spheres of 4×4 … 400×400 at 500², both
   methods.
3. A frame of seed-example-2 with a second light (500²) in gouraud, flat and phong:
   shadecmp's visibility + shading + transfer to numpy, with the eye geometry kept between
   frames as a GL program keeps its vertex buffers; Mesa llvmpipe's fixed-function pipeline
   drawing the same triangles from vertex buffer objects with ``glReadPixels`` of the RGBA
   float image; and shadecmp re-shading a cached visibility buffer (the sweep case).
4. Per-pixel Phong at 1024² with 8 lights, the 64×64 sphere filling the frame: shadecmp's
   whole frame (visibility, shading, transfer) against a straightforward numpy float32
   implementation of the lighting alone at the same points.
5. The lighting kernel's throughput in light evaluations per second (points × lights) for
   1 and 8 lights at 1024², float32 and float64, against an estimate of this machine's peak
   from the kernel's own floating-point operation count.
6. ``shadecmp report seed-example-2`` end to end, cold (empty reference cache) and warm.
7. Peak resident memory of rendering seed-example-1 (the 800×800 torus, 1.28 M triangles)
   at 1024² in all three modes.
8. Each step of issue 26 alone, A and B interleaved in one process (per-run ratio B/A):
   the frame counting on the host (capacities forgotten) against the frame with the
   previous frame's capacities; the plain depth test against the coarse one (a
   visibility pass); the transfer of shade's colour against resolve's view of it.
"""

from __future__ import annotations

import argparse
import os
import re
import statistics
import subprocess
import sys
import tempfile
import time

import numpy as np

import localmodel as lm
from localmodel._platform import dr
from localmodel.lighting import LightingSetup, light, precision_types

HERE = os.path.dirname(os.path.abspath(__file__))


def timed(fn):
    """(wall seconds, process CPU seconds) of one call, synchronised."""
    dr.sync_thread()
    t0, c0 = time.perf_counter(), time.process_time()
    fn()
    dr.sync_thread()
    return time.perf_counter() - t0, time.process_time() - c0


def side_by_side(fns: dict, runs: int) -> dict:
    """Median (wall, cpu) per named function, calls interleaved; first calls excluded."""
    for fn in fns.values():
        fn()
    out = {k: ([], []) for k in fns}
    for _ in range(runs):
        for k, fn in fns.items():
            w, c = timed(fn)
            out[k][0].append(w)
            out[k][1].append(c)
    return {k: (statistics.median(w), statistics.median(c)) for k, (w, c) in out.items()}


def median_interval(values, level=0.95):
    """(median, low, high) of ``values``: ``[low, high]`` is the distribution-free interval
    for the median from order statistics (the ranks where a Binomial(n, ½) count leaves at
    most (1 − level)/2 in each tail); with fewer than 6 values it is the range."""
    v = sorted(values)
    n = len(v)
    if n < 6:
        return statistics.median(v), v[0], v[-1]
    from math import comb
    tail, j = 0.0, 0
    while True:                      # largest j with P(X < j+1) <= (1 - level) / 2
        nxt = tail + comb(n, j) / 2 ** n
        if nxt > (1 - level) / 2:
            break
        tail, j = nxt, j + 1
    j = max(j, 1)
    return statistics.median(v), v[j - 1], v[n - j]


def ratio_text(values, fmt="5.2f", unit=""):
    m, lo, hi = median_interval(values)
    return f"{m:{fmt}}{unit} [{lo:{fmt}}, {hi:{fmt}}]"


def median_time(fn, runs):
    times = []
    for _ in range(runs):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def two_light_scene(name="seed-example-2"):
    scene = lm.load_scene(name)
    doc = scene.document
    doc["lights"].append({"position": [-2.0, 1.0, 1.0, 0.0], "diffuse": [0.3, 0.3, 0.4],
                          "specular": [0.5, 0.5, 0.5]})
    return scene.edited(doc)


def eight_lights(n_lights=8):
    return [{"position": [float(np.cos(a)) * 3, float(np.sin(a)) * 3, 2.0, 1.0], "diffuse": [0.3, 0.3, 0.3],
             "specular": [0.4, 0.4, 0.4], "ambient": [0.02, 0.02, 0.02], "attenuation": [1.0, 0.05, 0.01]}
            for a in np.linspace(0, 2 * np.pi, n_lights, endpoint=False)]


def filling_sphere(size=1024, slices=64, n_lights=8):
    """A slices×slices sphere filling a size² frame (every pixel covered), lit by the
    kernel benchmark's lights and material."""
    return lm.load_scene({
        "camera": {"width": size, "height": size, "fovy": 30.0},
        "lights": eight_lights(n_lights), "light_model": {"local_viewer": True},
        "objects": [{"shape": "sphere", "slices": slices, "stacks": slices, "transform": [{"translate": [0, 0, -1.5]}],
                     "material": {"specular": [0.8, 0.8, 0.8], "shininess": 40.0}}]})


def sphere_at(slices, size=500):
    """seed-example-2's camera and sphere at another tessellation (no marker)."""
    return lm.load_scene({"camera": {"width": size, "height": size, "fovy": 45.0},
                          "objects": [{"shape": "sphere", "slices": slices, "stacks": slices,
                                       "transform": [{"translate": [0, 0, -5.0]}]}]})


# ---- 1. and 2. Visibility ----------------------------------------------------------------

def visibility_pair(scene, runs):
    for m in ("raster", "raycast"):
        lm.visibility(scene, method=m)
    return side_by_side({m: (lambda m=m: lm.visibility(scene, method=m)) for m in ("raster", "raycast")}, runs)


# ---- 3. Frames -----------------------------------------------------------------------------

def shadecmp_frame(scene, mode, runs):
    def frame():
        return lm.render(scene, mode)   # visibility, shade, resolve (eye geometry kept)
    first = median_time(frame, 1)   # compiles (or loads from the kernel cache)
    return frame, first


def shadecmp_reshade(scene, mode):
    """A re-shade of a cached visibility buffer, to numpy (its first call made here)."""
    vis = lm.visibility(scene)

    def reshade():
        return lm.resolve(vis, lm.shade(scene, vis, mode))
    reshade()
    return reshade


def mesa_frames(scene, modes, runs, ours: dict | None = None):
    """llvmpipe frames per mode (clear, camera and lights from the scene file through
    GL/GLU, draw from vertex buffers uploaded once, glReadPixels, glFinish:
    :func:`compare.opengl.frames.frames_of`), each run interleaved with one call of every
    function of ``ours[mode]`` (a dict name -> function) when given. Returns
    ``({mode: (GL wall seconds per run, first frame)}, GL's description, {mode: {name:
    wall seconds per run}})``."""
    from compare import opengl
    from compare.opengl.frames import frames_of

    ok, why = opengl.available()
    if not ok:
        return None, why, {}
    out, mine = {}, {}
    for mode in modes:
        fns = (ours or {}).get(mode, {})
        with frames_of(scene, mode, readback=True) as frame:
            first = frame()
            g, s = [], {name: [] for name in fns}
            for _ in range(runs):
                g.append(frame())
                for name, fn in fns.items():
                    s[name].append(timed(fn)[0])
        out[mode] = (g, first)
        mine[mode] = s
    return out, opengl.describe(), mine


# ---- 4. and 5. The lighting kernel ---------------------------------------------------------

def lit_points(n_lights, size=1024, seed=0):
    """A scene with ``n_lights`` positional lights and ``size²`` points on a unit sphere
    facing the eye, with their normals (float64 numpy)."""
    rng = np.random.default_rng(seed)
    scene = lm.load_scene({"lights": eight_lights(n_lights), "light_model": {"local_viewer": True},
                           "objects": [{"shape": "sphere", "material": {"specular": [0.8, 0.8, 0.8],
                                                                         "shininess": 40.0}}]})
    u = rng.uniform(-0.9, 0.9, (size * size, 2))
    z = np.sqrt(np.maximum(1 - (u ** 2).sum(1), 0.0))
    n = np.c_[u, z]
    V = n + np.array([0.0, 0.0, -4.0])
    return scene, V, n


def numpy_phong_f32(V, n, scene):
    """The straightforward numpy float32 implementation: OpenGL's equation, all lights."""
    V = V.astype(np.float32)
    n = n.astype(np.float32)
    m = scene.objects[0].material
    a_m, d_m, s_m = (np.array(getattr(m, k)[:3], np.float32) for k in ("ambient", "diffuse", "specular"))
    c = np.broadcast_to(a_m * np.array(scene.light_model.ambient[:3], np.float32), V.shape).copy()
    E = -V / np.linalg.norm(V, axis=1, keepdims=True)
    view = scene.camera.view
    for li in scene.lights:
        p = li.eye_position(view).astype(np.float32)
        VP = p[:3] / p[3] - V
        d = np.linalg.norm(VP, axis=1)
        L = VP / d[:, None]
        k0, k1, k2 = li.attenuation
        att = 1.0 / (k0 + k1 * d + k2 * d * d)
        nL = np.einsum("ij,ij->i", n, L)
        h = L + E
        h /= np.linalg.norm(h, axis=1, keepdims=True)
        nh = np.maximum(np.einsum("ij,ij->i", n, h), 0)
        spec = np.where(nL > 0, nh ** np.float32(m.shininess), 0)
        a_i, d_i, s_i = (np.array(getattr(li, k)[:3], np.float32) for k in ("ambient", "diffuse", "specular"))
        c += att[:, None] * (a_m * a_i + np.maximum(nL, 0)[:, None] * d_m * d_i + spec[:, None] * s_m * s_i)
    return np.clip(c, 0, 1)


def covered_points(scene):
    """Eye-space points and unit normals (float64 numpy) of a frame's covered samples, as
    Phong shading interpolates them."""
    vis = lm.visibility(scene)
    geo = vis.geometry
    valid = np.asarray(vis.valid, bool)
    prim = np.asarray(vis.prim, np.int64)[valid]
    b1 = np.asarray(vis.b1, np.float64)[valid][:, None]
    b2 = np.asarray(vis.b2, np.float64)[valid][:, None]
    f = geo.faces[prim]
    w = (1.0 - b1 - b2, b1, b2)
    V = sum(wk * geo.positions[f[:, k]] for k, wk in enumerate(w))
    n = sum(wk * geo.normals[f[:, k]] for k, wk in enumerate(w))
    return V, n / np.linalg.norm(n, axis=1, keepdims=True)


def kernel(scene, V, n, precision):
    T = precision_types(precision)
    setup = LightingSetup(scene, T)
    m = setup.uniform_material(scene.objects[0].material)
    Vj = T.Array3(*(T.Float(np.ascontiguousarray(V[:, k], T.np)) for k in range(3)))
    nj = T.Array3(*(T.Float(np.ascontiguousarray(n[:, k], T.np)) for k in range(3)))
    dr.eval(Vj, nj)

    def run():
        p, s = light(Vj, nj, m, setup)
        dr.eval(p)
        dr.sync_thread()
        return p
    return run


def flops_per_lane(run):
    """Floating-point operations per lane in the kernel's LLVM IR (one evaluation of all
    lights at one point), counting an FMA as 2 and vector widths out."""
    with dr.scoped_set_flag(dr.JitFlag.KernelHistory, True):
        dr.kernel_history()
        run()
        hist = dr.kernel_history((dr.KernelType.JIT,))
    ir = "".join(k["ir"].getvalue() for k in hist if "ir" in k)
    ops = 0
    for m in re.finditer(r"= (fadd|fsub|fmul|fdiv|fneg|call <\d+ x (?:float|double)> @llvm\.(fma|sqrt|fabs|minnum|maxnum|"
                         r"minimum|maximum|log2|exp2|pow))", ir):
        ops += 2 if m.group(2) == "fma" else 1
    width = re.search(r"<(\d+) x (?:float|double)>", ir)
    return ops, int(width.group(1)) if width else 1


# ---- 8. Each step of issue 26 alone --------------------------------------------------------

def ab_ratio(a, b, runs):
    """(median A, median B, per-run B/A as (median, low, high)), A and B interleaved."""
    for fn in (a, b, a, b):
        fn()
    ta, tb = [], []
    for _ in range(runs):
        ta.append(timed(a)[0])
        tb.append(timed(b)[0])
    return statistics.median(ta), statistics.median(tb), median_interval([y / x for x, y in zip(ta, tb)])


def steps_alone(runs):
    from localmodel import raster
    from localmodel.raster import capacity

    cases = (("seed-example-2 + a light, gouraud, 500²", two_light_scene(), "gouraud"),
             ("64x64 sphere filling 1024², phong, 8 lights", filling_sphere(), "phong"))
    for label, scene, mode in cases:
        def counted():
            capacity.forget()
            return lm.render(scene, mode)

        def launched():
            return lm.render(scene, mode)
        yield "frame: counting on the host -> with capacities", label, ab_ratio(counted, launched, runs)
        geo = lm.eye_geometry(scene)

        def plain():
            return raster.rasterize(geo, scene.camera, coarse_depth=False)["counts"]["covered"]

        def gated():
            return raster.rasterize(geo, scene.camera)["counts"]["covered"]
        yield "visibility: plain depth test -> coarse where it pays", label, ab_ratio(plain, gated, runs)
        vis = lm.visibility(scene)

        def transfer():
            colour = lm.shade(scene, vis, mode)
            return np.array(dr.ravel(colour)).reshape(vis.height, vis.width, 3)

        def view():
            return np.asarray(lm.resolve(vis, lm.shade(scene, vis, mode)))
        yield "re-shade: shade + transfer -> shade + resolve's view", label, ab_ratio(transfer, view, runs)


# ---- 6. and 7. End to end, memory ---------------------------------------------------------

def report_times():
    with tempfile.TemporaryDirectory() as tmp:
        env = {**os.environ, "SHADECMP_CACHE": os.path.join(tmp, "cache")}
        cmd = [sys.executable, "-m", "compare.cli", "report", "seed-example-2", "-o", os.path.join(tmp, "r")]
        out = []
        for _ in range(2):
            t0 = time.perf_counter()
            subprocess.run(cmd, env=env, check=True, capture_output=True)
            out.append(time.perf_counter() - t0)
    return out


RSS_SCRIPT = """
import resource, localmodel as lm
s = lm.load_scene("seed-example-1")
doc = s.document
doc["camera"]["width"] = doc["camera"]["height"] = 1024
s = s.edited(doc)
for mode in lm.MODES:
    lm.render(s, mode)
print(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)
"""


def peak_rss_gib():
    r = subprocess.run([sys.executable, "-c", RSS_SCRIPT], check=True, capture_output=True, text=True)
    return int(r.stdout.split()[-1]) / 2 ** 20


def ms(x):
    return f"{x * 1e3:7.1f} ms"


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="fewer runs, skip the report and the memory test")
    ap.add_argument("--runs", type=int, help="runs per measurement (default 15, 5 with --quick)")
    ap.add_argument("--sections", default="1,2,3,4,5,6,7,8", help="comma-separated sections to run (default all)")
    args = ap.parse_args()
    runs = args.runs or (5 if args.quick else 15)
    want = {int(x) for x in args.sections.split(",")}
    print(f"# shadecmp {lm.__version__}, {os.cpu_count()} cores; medians of {runs} runs, interleaved\n")

    # ---- 1. Visibility ----
    if 1 in want:
        print("## 1. Visibility: rasterization (GL's rules) vs ray casting (median wall / process CPU)")
        for label, scene in (("seed-example-2, 500², 319,300 triangles", lm.load_scene("seed-example-2")),
                             ("64x64 sphere filling 1024²", filling_sphere())):
            t = visibility_pair(scene, runs)
            (rw, rc), (cw, cc) = t["raster"], t["raycast"]
            print(f"   {label}: raster {ms(rw)} / {ms(rc)} CPU, raycast {ms(cw)} / {ms(cc)} CPU -> "
                  f"raster is {cw / rw:4.1f}x faster (CPU {cc / rc:4.1f}x; target >= 3)")

    # ---- 2. Growth with triangles ----
    if 2 in want:
        print("\n## 2. Visibility time against triangles (sphere at 500², median wall)")
        print(f"   {'tessellation':>12} {'triangles':>10} {'raster':>10} {'raycast':>10}  raycast/raster")
        for k in (4, 8, 16, 32, 64, 128, 256, 400):
            scene = sphere_at(k)
            t = visibility_pair(scene, max(3, runs // 3))
            tris = sum(len(o.mesh.faces) for o in scene.objects)
            print(f"   {f'{k}x{k}':>12} {tris:10d} {ms(t['raster'][0])} {ms(t['raycast'][0])}  {t['raycast'][0] / t['raster'][0]:5.1f}x")

    # ---- 3. Frames against Mesa ----
    if 3 in want:
        scene = two_light_scene()
        tris = sum(len(o.mesh.faces) for o in scene.objects)
        print(f"\n## 3. Frame: seed-example-2 + a second light, {scene.camera.width}x{scene.camera.height}, {tris} triangles")
        frames, firsts, ours = {}, {}, {}
        for mode in ("gouraud", "flat", "phong"):
            frames[mode], firsts[mode] = shadecmp_frame(scene, mode, runs)
            ours[mode] = {"frame": frames[mode], "reshade": shadecmp_reshade(scene, mode)}
        mesa, info, mine = mesa_frames(scene, ("gouraud", "flat"), runs, ours=ours)
        print(f"   Mesa: {info}")
        print("   medians; [ ] the 95 % interval of the median of the interleaved per-run ratios")
        for mode in ("gouraud", "flat", "phong"):
            if mesa and mode in mesa:
                f, r = mine[mode]["frame"], mine[mode]["reshade"]
            else:
                t = {k: ([], []) for k in ours[mode]}
                for _ in range(runs):
                    for k, fn in ours[mode].items():
                        t[k][0].append(timed(fn)[0])
                f, r = t["frame"][0], t["reshade"][0]
            line = (f"   {mode:8s} shadecmp frame {ms(statistics.median(f))} (first {firsts[mode]:5.2f} s), "
                    f"re-shade {ms(statistics.median(r))}")
            if mesa and mode in mesa:
                g, g_first = mesa[mode]
                line += (f" | llvmpipe frame {ms(statistics.median(g))} (first {g_first:5.2f} s) | frame ratio "
                         f"shadecmp/Mesa {ratio_text([a / b for a, b in zip(f, g)])} (target <= 0.15), Mesa/re-shade "
                         f"{ratio_text([b / a for a, b in zip(r, g)], '5.1f', 'x')} (target >= 50x)")
            print(line)

    # ---- 4. Per-pixel Phong frame against numpy's lighting ----
    if 4 in want:
        print("\n## 4. Per-pixel Phong, 64x64 sphere filling 1024², 8 lights, float32")
        sc = filling_sphere()
        V, n = covered_points(sc)

        def phong_frame():
            return lm.render(sc, "phong")
        phong_frame()
        numpy_phong_f32(V, n, sc)
        t, c, t_np = [], [], []
        for _ in range(runs):                                 # interleaved: frame, numpy, frame, ...
            w, cpu = timed(phong_frame)
            t.append(w)
            c.append(cpu)
            t_np.append(timed(lambda: numpy_phong_f32(V, n, sc))[0])
        mt, mnp = statistics.median(t), statistics.median(t_np)
        print(f"   shadecmp whole frame {ms(mt)} (CPU {ms(statistics.median(c))}) for {len(V)} covered pixels | numpy "
              f"float32 lighting alone {ms(mnp)} ({len(V) * 8 / mnp:.3g} evaluations/s) -> "
              f"{ratio_text([b / a for a, b in zip(t, t_np)], '.0f', 'x')} (median of per-run ratios, 95 % interval; "
              "target >= 50x)")

    # ---- 5. The lighting kernel ----
    if 5 in want:
        print("\n## 5. Lighting kernel, 1024² points")
        for n_lights in (1, 8):
            sc, V, n = lit_points(n_lights)
            for precision in ("float32", "float64"):
                run = kernel(sc, V, n, precision)
                run()
                t = median_time(run, runs)
                ops, width = flops_per_lane(run)
                evals = V.shape[0] * n_lights / t
                line = (f"   {n_lights} light{'s' if n_lights > 1 else ' '} {precision}: {t * 1e3:7.2f} ms, "
                        f"{evals:.3g} light evaluations/s, {ops / n_lights:.0f} flops per evaluation (IR, {width} lanes)")
                if precision == "float32":
                    # Peak: cores x 2.6 GHz x lanes x 2 (FMA) x 2 FMA units.
                    peak_flops = (os.cpu_count() or 1) * 2.6e9 * width * 2 * 2
                    peak_evals = peak_flops / (ops / n_lights)
                    line += f"; peak estimate {peak_evals:.3g}/s -> {evals / peak_evals:.0%} of it"
                    if n_lights == 8:
                        line += " (target >= 1e9/s)"
                print(line)
    if not args.quick and 6 in want:
        cold, warm = report_times()
        print(f"\n## 6. shadecmp report seed-example-2: cold {cold:.1f} s (target < 60), warm {warm:.1f} s (target < 10)")
    if not args.quick and 7 in want:
        print(f"\n## 7. Peak RSS, seed-example-1 at 1024², three modes: {peak_rss_gib():.2f} GiB (target < 2)")
    if 8 in want:
        print("\n## 8. Each step of issue 26 alone: A -> B interleaved, median wall, per-run B/A [95 % interval]")
        for step, label, (ta, tb, (m, lo, hi)) in steps_alone(runs):
            print(f"   {step}, {label}: {ms(ta)} -> {ms(tb)}, B/A {m:.3f} [{lo:.3f}, {hi:.3f}]")

if __name__ == "__main__":
    main()
