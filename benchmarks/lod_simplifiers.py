"""Which quadric simplifier for the level-of-detail sweep: fast-simplification (shadecmp's
default), meshoptimizer (the ``lod`` extra) and pyfqmr, measured side by side in one run.

For three test meshes (a bumpy icosphere; GLUT's teapot at a fine grid, welded at
bit-identical positions only, and welded as ``localmodel.lod`` welds, closing the seams
between its patches) and each target share (1 %, 5 %, 25 %), every simplifier reduces the
same welded mesh: fast-simplification and meshoptimizer exactly as ``localmodel.lod`` calls
them, pyfqmr at its defaults. We record the wall time (median of 5, the three interleaved), the triangle count
reached, the geometric error (distances between the two surfaces, sampled: mean and max of
both directions, in units of the mesh's bounding radius) and whether two runs give
identical output. Ratios are what count: the three run interleaved in one process. Needs
the three packages (fast-simplification is a dependency of shadecmp, meshoptimizer its
``lod`` extra):

    pip install -e ".[lod]" pyfqmr
    python benchmarks/lod_simplifiers.py
"""

from __future__ import annotations

import os
import statistics
import sys
import time

import numpy as np
from scipy.spatial import cKDTree

from localmodel import geometry, lod

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "tests"))
from meshes import bumpy  # the tests' small meshes: one icosphere for both


def pyfqmr_(P, F, n):
    import pyfqmr
    s = pyfqmr.Simplify()
    s.setMesh(P, F.astype(np.int32))
    s.simplify_mesh(target_count=n, aggressiveness=7.0, preserve_border=False, verbose=False)
    v, f, _ = s.getMesh()
    return v, f


REPEATS = 5

SIMPLIFIERS = {"fast-simplification": lod._BACKENDS["fast-simplification"], "pyfqmr": pyfqmr_,
               "meshoptimizer": lod._BACKENDS["meshoptimizer"]}


# ---- Distance between surfaces ----

def _sample(P, F, n, rng):
    a = np.linalg.norm(np.cross(P[F[:, 1]] - P[F[:, 0]], P[F[:, 2]] - P[F[:, 0]]), axis=1)
    f = rng.choice(len(F), n, p=a / a.sum())
    r1, r2 = rng.random(n), rng.random(n)
    s = np.sqrt(r1)
    w = np.stack([1 - s, s * (1 - r2), s * r2], 1)
    return np.einsum("nk,nkj->nj", w, P[F[f]])


def _closest_on_triangles(x, A, B, C):
    """Distance from points x (n, 3) to triangles (A, B, C) (n, k, 3): (n, k)."""
    x = x[:, None, :]
    ab, ac, ap = B - A, C - A, x - A
    d1, d2 = (ab * ap).sum(-1), (ac * ap).sum(-1)
    bp = x - B
    d3, d4 = (ab * bp).sum(-1), (ac * bp).sum(-1)
    cp = x - C
    d5, d6 = (ab * cp).sum(-1), (ac * cp).sum(-1)
    va, vb, vc = d3 * d6 - d5 * d4, d5 * d2 - d1 * d6, d1 * d4 - d3 * d2
    with np.errstate(divide="ignore", invalid="ignore"):
        denom = va + vb + vc
        v, w = vb / denom, vc / denom
        q = A + v[..., None] * ab + w[..., None] * ac
        cands = [q]
        for s0, s1 in ((A, B), (B, C), (C, A)):
            e = s1 - s0
            t = np.clip(((x - s0) * e).sum(-1) / np.maximum((e * e).sum(-1), 1e-300), 0, 1)
            cands.append(s0 + t[..., None] * e)
    inside = (va >= 0) & (vb >= 0) & (vc >= 0) & (denom > 0)
    dist = [np.where(inside, np.linalg.norm(cands[0] - x, axis=-1), np.inf)]
    dist += [np.linalg.norm(c - x, axis=-1) for c in cands[1:]]
    return np.min(dist, axis=0)


def distance(x, P, F, k=24):
    tree = cKDTree(P[F].mean(axis=1))
    _, idx = tree.query(x, k=min(k, len(F)))
    T = P[F[idx]]
    return _closest_on_triangles(x, T[..., 0, :], T[..., 1, :], T[..., 2, :]).min(axis=1)


def main():
    rng = np.random.default_rng(1)
    tp = geometry.teapot(1.0, 41)
    meshes = {"bumpy icosphere (81,920)": bumpy(6)}
    P, F, _ = lod.weld(tp.positions, tp.faces)
    P, F = lod._clean(P, F)
    meshes[f"teapot 41, bit-welded ({len(F):,})"] = (P, F)
    P, F = lod._clean(*lod.weld_near(tp.positions, tp.faces))
    meshes[f"teapot 41, weld_near ({len(F):,})"] = (P, F)
    base = "fast-simplification"
    print(f"{'mesh':38s} {'share':>5s} {'simplifier':20s} {'target':>7s} {'reached':>7s} {'ms':>7s} "
          f"{'mean err':>9s} {'max err':>9s} {'same':>5s}   ratios to {base}: time, mean err, max err")
    for name, (P, F) in meshes.items():
        radius = np.linalg.norm(P - (P.min(0) + P.max(0)) / 2, axis=1).max()
        x_orig = _sample(P, F, 40000, rng)
        for share in (0.01, 0.05, 0.25):
            n = int(round(share * len(F)))
            times = {s: [] for s in SIMPLIFIERS}
            outs = {s: [] for s in SIMPLIFIERS}
            for _ in range(REPEATS):                      # interleaved: load on the machine hits all alike
                for sname, fn in SIMPLIFIERS.items():
                    t = time.perf_counter()
                    v, f = fn(P.copy(), F.copy(), n)
                    times[sname].append(time.perf_counter() - t)
                    outs[sname].append((np.asarray(v, np.float64), np.asarray(f, np.int64)))
            rows = {}
            for sname in SIMPLIFIERS:
                o = outs[sname]
                v, f = lod._clean(*o[0])
                same = all(np.array_equal(o[0][0], x[0]) and np.array_equal(o[0][1], x[1]) for x in o)
                x_s = _sample(v, f, 40000, rng)
                d = np.concatenate([distance(x_orig, v, f), distance(x_s, P, F)]) / radius
                rows[sname] = (len(f), statistics.median(times[sname]), d.mean(), d.max(), same)
            t0, m0, x0 = rows[base][1], rows[base][2], rows[base][3]
            for sname, (count, t, mean, worst, same) in rows.items():
                print(f"{name:38s} {share:5.0%} {sname:20s} {n:7d} {count:7d} {t * 1e3:7.1f} {mean:9.2e} {worst:9.2e} "
                      f"{str(same):>5s}   {t / t0:5.2f} {mean / m0:5.2f} {worst / x0:5.2f}")

if __name__ == "__main__":
    main()
