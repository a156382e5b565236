"""Which quadric simplifier for the level-of-detail sweep: fast-simplification, pyfqmr or
meshoptimizer, measured side by side in one run.

For two test meshes (a bumpy icosphere and GLUT's teapot at a fine grid, welded) and each
target share (1 %, 5 %, 25 %), every simplifier (at its default settings; meshoptimizer with
target_error = 1 so that the count decides, as in ``localmodel.lod``) reduces the same welded mesh; we record
the wall time (median of 3), the triangle count reached, the geometric error (distances
between the two surfaces, sampled: mean and max of both directions, in units of the
mesh's bounding radius) and whether two runs give identical output. Needs the three
packages (only meshoptimizer is a dependency of shadecmp):

    pip install fast-simplification pyfqmr meshoptimizer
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
from meshes import bumpy  # noqa: E402  (the tests' small meshes: one icosphere for both)


def fast_simplification_(P, F, n):
    import fast_simplification
    return fast_simplification.simplify(P, F, target_count=n, agg=7.0)   # its default


def pyfqmr_(P, F, n):
    import pyfqmr
    s = pyfqmr.Simplify()
    s.setMesh(P, F.astype(np.int32))
    s.simplify_mesh(target_count=n, aggressiveness=7.0, preserve_border=False, verbose=False)
    v, f, _ = s.getMesh()
    return v, f


def meshoptimizer_(P, F, n):
    import meshoptimizer as mo
    idx = np.ascontiguousarray(F.astype(np.uint32).ravel())
    out = np.zeros_like(idx)
    count = mo.simplify(out, idx, np.ascontiguousarray(P, np.float32), target_index_count=3 * n,
                        target_error=1.0)
    return P, out[:count].reshape(-1, 3)


SIMPLIFIERS = {"fast-simplification": fast_simplification_, "pyfqmr": pyfqmr_, "meshoptimizer": meshoptimizer_}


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
    meshes = {"bumpy icosphere (81,920 triangles)": bumpy(6)}
    P, F, _ = lod.weld(tp.positions, tp.faces)
    P, F = lod._clean(P, F)
    meshes[f"teapot grid 41, welded ({len(F):,} triangles)"] = (P, F)
    print(f"{'mesh':44s} {'share':>5s} {'simplifier':20s} {'target':>7s} {'reached':>7s} {'ms':>8s} "
          f"{'mean err':>9s} {'max err':>9s} {'same twice':>10s}")
    for name, (P, F) in meshes.items():
        radius = np.linalg.norm(P - (P.min(0) + P.max(0)) / 2, axis=1).max()
        x_orig = _sample(P, F, 40000, rng)
        for share in (0.01, 0.05, 0.25):
            n = int(round(share * len(F)))
            for sname, fn in SIMPLIFIERS.items():
                times, outs = [], []
                for _ in range(3):
                    t = time.perf_counter()
                    v, f = fn(P.copy(), F.copy(), n)
                    times.append(time.perf_counter() - t)
                    outs.append((np.asarray(v, np.float64), np.asarray(f, np.int64)))
                v, f = lod._clean(*outs[0])
                same = all(np.array_equal(outs[0][0], o[0]) and np.array_equal(outs[0][1], o[1]) for o in outs)
                x_s = _sample(v, f, 40000, rng)
                d = np.concatenate([distance(x_orig, v, f), distance(x_s, P, F)]) / radius
                print(f"{name:44s} {share:5.0%} {sname:20s} {n:7d} {len(f):7d} {statistics.median(times) * 1e3:8.1f} "
                      f"{d.mean():9.2e} {d.max():9.2e} {str(same):>10s}")


if __name__ == "__main__":
    main()
