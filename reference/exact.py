"""The exact tier: the local model evaluated per sample on the true surfaces.

Rays are GL's sample rays (:func:`localmodel.visibility.pixel_rays`), so the pixel grid
and the k×k strata are those of ``localmodel.render``. Mitsuba finds which surface each
ray meets first (its analytic sphere, or a proxy mesh); every hit is then solved again
in float64 on the true surface, in object space:

- sphere (and ellipsoid): the ray-quadric equation, closed form (the numerically stable
  root, the one nearest Mitsuba's hit);
- torus: Newton steps on the signed distance ``sqrt((ρ − R)² + z²) − r`` along the ray,
  starting at the proxy hit; the normal is its gradient;
- teapot: Newton steps in (t, u, v) on S(u, v) = o + t·d for the Bézier patch of the proxy
  triangle hit, from the proxy hit's parameters; a solution that leaves the patch's domain
  [0, 1]² is sought again on the other patches; the normal is the patch's analytic one
  (:func:`localmodel.teapot.outward_normals`), and facing follows freeglut's clockwise
  winding (GL's front faces are the teapot's inside);
- disk: the ray-plane equation z = 0, closed form;
- cylinder: the ray-quadric equation x² + y² = r², closed form (the stable root nearest
  Mitsuba's hit, one Newton step), the normal (x, y, 0)/r;
- triangles (cube, rectangle, reference meshes, refined meshes): the ray-plane
  intersection and barycentrics.

The lighting is :func:`localmodel.shade_points` in float64 with the unit true normal.
Hits that do not converge to the true surface (rays grazing a proxy that the true
surface misses) count as uncovered and are reported.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from localmodel import Scene, shade_points, teapot
from localmodel._platform import dr, jit, mi, to_jit
from localmodel.lighting import precision_types
from localmodel.visibility import pixel_rays

from .surfaces import Surface, eye_mesh, mitsuba_shape, surfaces as scene_surfaces

__all__ = ["Hits", "trace", "shade_exact", "part_masks", "NEWTON_STEPS", "PATCH_NEWTON_STEPS", "PATCH_TOLERANCE"]

NEWTON_STEPS = 8
"""Newton steps on the torus (quadratic convergence from a hit within 1e-3 of the tube)."""

PATCH_NEWTON_STEPS = 12
"""Newton steps in (t, u, v) on a teapot patch (quadratic convergence from the proxy hit)."""

PATCH_TOLERANCE = 1e-12
"""A teapot hit has converged when |S(u, v) − (o + t·d)| ≤ this × size (float64 Newton
reaches ~1e-16) with (u, v) in the patch's domain [0, 1]² (to 1e-10)."""

DOMAIN_SLACK = 1e-10


@dataclass(eq=False)
class Hits:
    """What each sample ray meets first, numpy arrays of length height·width·samples².

    ``P`` eye-space points and ``N`` unit outward normals (float64, refined to the true
    surface), ``t`` the distance from the eye along the unit ray direction, ``object`` the
    object index, ``front`` whether the outward normal faces the eye, ``valid`` coverage.
    ``residual`` maps object index → (largest |distance to the true surface| before and
    after refinement, relative to the object's size: radius, tube radius or teapot size).
    ``patch`` and ``uv``: for teapot hits, the Bézier patch (0–31, −1 elsewhere) and its
    (u, v) parameters, clipped to [0, 1]².
    """

    width: int
    height: int
    samples: int
    valid: np.ndarray
    object: np.ndarray
    t: np.ndarray
    P: np.ndarray
    N: np.ndarray
    front: np.ndarray
    o: np.ndarray
    d: np.ndarray
    unconverged: int = 0
    residual: dict = field(default_factory=dict)
    patch: np.ndarray | None = None
    uv: np.ndarray | None = None


def unit_rays(camera, samples: int):
    """GL's sample rays with unit directions: Dr.Jit ``(o, d, tmax)`` (eye space)."""
    o, d, tmax = pixel_rays(camera, samples)
    length = dr.norm(d)
    return o, d / length, tmax * length


def _mitsuba_scene(surfs: list[Surface]):
    shapes = [mitsuba_shape(s) for s in surfs]
    scene = mi.load_dict({"type": "scene", **{f"object{k}": sh for k, sh in enumerate(shapes)}})
    ids = [int(dr.reinterpret_array(mi.UInt32, mi.ShapePtr(sh))[0]) for sh in shapes]
    return scene, ids, shapes


def _to_object(surface: Surface, o, d):
    inv = surface.inverse
    return o @ inv[:3, :3].T + inv[:3, 3], d @ inv[:3, :3].T


def _normal_to_eye(surface: Surface, n_obj):
    n = n_obj @ surface.inverse[:3, :3]  # (M^-T n) as row vectors
    return n / np.linalg.norm(n, axis=1, keepdims=True)


def _nearer_root(a, b, c, t0):
    """``(t, disc)``: the root of a·t² + 2b·t + c = 0 nearest ``t0`` (the proxy's hit: the
    visible side), inf where it is not finite, by the stable pair of formulas (q = −(b +
    sign(b)·√disc), t = q/a and c/q); ``disc`` = b² − a·c (< 0: no real root)."""
    disc = b * b - a * c
    q = -(b + np.copysign(np.sqrt(np.maximum(disc, 0.0)), b))
    with np.errstate(divide="ignore", invalid="ignore"):
        t1, t2 = q / a, c / q
    t1 = np.where(np.isfinite(t1), t1, np.inf)
    t2 = np.where(np.isfinite(t2), t2, np.inf)
    return np.where(np.abs(t1 - t0) <= np.abs(t2 - t0), t1, t2), disc


def _sphere(surface: Surface, o, d, t0):
    """Closed-form ray-sphere hit in object space, the root nearest ``t0``."""
    r = surface.params["radius"]
    oo, dd = _to_object(surface, o, d)
    a = np.einsum("ij,ij->i", dd, dd)
    b = np.einsum("ij,ij->i", oo, dd)
    c = np.einsum("ij,ij->i", oo, oo) - r * r
    t, disc = _nearer_root(a, b, c, t0)
    ok = disc >= 0.0
    # One Newton step on |p|² − r² polishes the cancellation in c when the eye is far.
    p = oo + t[:, None] * dd
    with np.errstate(divide="ignore", invalid="ignore"):
        step = (np.einsum("ij,ij->i", p, p) - r * r) / (2.0 * np.einsum("ij,ij->i", p, dd))
    t = np.where(np.isfinite(step), t - step, t)
    p = oo + t[:, None] * dd
    before = np.abs(np.linalg.norm(oo + t0[:, None] * dd, axis=1) - r) / r
    after = np.abs(np.linalg.norm(p, axis=1) - r) / r
    return t, p, ok & np.isfinite(t), before, after


def _disk(surface: Surface, o, d, t0):
    """Closed-form ray-plane hit on the disk z = 0 (object space); the hit must lie within
    the radius (to 1e-9 relative: Mitsuba's float32 hit found it)."""
    r = surface.params["radius"]
    oo, dd = _to_object(surface, o, d)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = -oo[:, 2] / dd[:, 2]
    p = oo + t[:, None] * dd
    before = np.abs((oo + t0[:, None] * dd)[:, 2]) / r
    after = np.abs(p[:, 2]) / r
    ok = np.isfinite(t) & (np.hypot(p[:, 0], p[:, 1]) <= r * (1.0 + 1e-6))
    n = np.broadcast_to([0.0, 0.0, 1.0], p.shape)
    return t, n, ok, before, after


def _cylinder(surface: Surface, o, d, t0):
    """Closed-form ray-cylinder hit on x² + y² = r², 0 ≤ z ≤ height (object space), the
    root nearest ``t0``, polished by one Newton step; the outward normal (x, y, 0)/r."""
    r, h = surface.params["radius"], surface.params["height"]
    oo, dd = _to_object(surface, o, d)
    a = dd[:, 0] ** 2 + dd[:, 1] ** 2
    b = oo[:, 0] * dd[:, 0] + oo[:, 1] * dd[:, 1]
    c = oo[:, 0] ** 2 + oo[:, 1] ** 2 - r * r
    t, disc = _nearer_root(a, b, c, t0)
    p = oo + t[:, None] * dd
    with np.errstate(divide="ignore", invalid="ignore"):
        step = (p[:, 0] ** 2 + p[:, 1] ** 2 - r * r) / (2.0 * (p[:, 0] * dd[:, 0] + p[:, 1] * dd[:, 1]))
    t = np.where(np.isfinite(step), t - step, t)
    p = oo + t[:, None] * dd
    p0 = oo + t0[:, None] * dd
    before = np.abs(np.hypot(p0[:, 0], p0[:, 1]) - r) / r
    after = np.abs(np.hypot(p[:, 0], p[:, 1]) - r) / r
    slack = 1e-6 * max(r, h)
    ok = (disc >= 0.0) & np.isfinite(t) & (p[:, 2] >= -slack) & (p[:, 2] <= h + slack)
    n = np.stack([p[:, 0], p[:, 1], np.zeros(len(p))], axis=1) / r
    return t, n, ok, before, after


def _torus_sdf(p, R, r):
    rho = np.hypot(p[:, 0], p[:, 1])
    q = np.stack([rho - R, p[:, 2]], axis=1)
    dist = np.linalg.norm(q, axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        grad = np.stack([q[:, 0] * p[:, 0] / rho, q[:, 0] * p[:, 1] / rho, q[:, 1]], axis=1) / dist[:, None]
    return dist - r, grad


def _torus(surface: Surface, o, d, t0):
    """Newton on the torus' signed distance along the ray (object space)."""
    r, R = surface.params["inner"], surface.params["outer"]
    oo, dd = _to_object(surface, o, d)
    t = t0.copy()
    before = np.abs(_torus_sdf(oo + t[:, None] * dd, R, r)[0]) / r
    for _ in range(NEWTON_STEPS):
        g, grad = _torus_sdf(oo + t[:, None] * dd, R, r)
        slope = np.einsum("ij,ij->i", grad, dd)
        with np.errstate(divide="ignore", invalid="ignore"):
            t = t - g / slope
    p = oo + t[:, None] * dd
    g, grad = _torus_sdf(p, R, r)
    after = np.abs(g) / r
    # Converged: within 1e-9 of the tube radius (float64 Newton reaches ~1e-16), and still
    # near the proxy hit. A grazing ray moves far along itself for a small offset normal to
    # the surface (sagitta / cos θ), so "near" is 5 % of the tube radius, not the sagitta.
    tube = r * float(np.linalg.norm(surface.modelview[:3, :3], 2))
    ok = np.isfinite(t) & (after < 1e-9) & (np.abs(t - t0) <= 0.05 * tube)
    return t, p, grad, ok, before, after


def _patch_newton(cp, oo, dd, t, u, v):
    """Newton on G(t, u, v) = S(u, v) − (o + t·d) = 0 for per-ray patches ``cp`` (N, 4, 4, 3);
    the 3×3 systems [S_u S_v −d]·δ = −G solved by Cramer's rule (singular: no step)."""
    for _ in range(PATCH_NEWTON_STEPS):
        S, Su, Sv = teapot.evaluate(cp, u, v)
        G = S - (oo + t[:, None] * dd)
        a, b, c = Su, Sv, -dd
        bc = np.cross(b, c)
        det = np.einsum("ij,ij->i", a, bc)
        with np.errstate(divide="ignore", invalid="ignore"):
            du = -np.einsum("ij,ij->i", G, bc) / det
            dv = -np.einsum("ij,ij->i", a, np.cross(G, c)) / det
            dt = -np.einsum("ij,ij->i", a, np.cross(b, G)) / det
        good = np.isfinite(du) & np.isfinite(dv) & np.isfinite(dt)
        u, v, t = np.where(good, u + du, u), np.where(good, v + dv, v), np.where(good, t + dt, t)
    S = teapot.evaluate(cp, u, v)[0]
    return t, u, v, np.linalg.norm(S - (oo + t[:, None] * dd), axis=1)


def _teapot(surface: Surface, o, d, t0, prim):
    """Hits on the teapot's Bézier patches (object space), from the proxy hits."""
    size = surface.params["size"]
    cp = teapot.patches(size)
    grid = surface.segments[0]
    oo, dd = _to_object(surface, o, d)
    # ---- Start: the proxy hit's patch and interpolated (u, v) ----
    pv, uv_u, uv_v = teapot.grid_parameters(grid)
    f = surface.proxy.faces[prim]
    P = surface.proxy.positions
    p0, p1, p2 = P[f[:, 0]], P[f[:, 1]], P[f[:, 2]]
    e1, e2 = p1 - p0, p2 - p0
    pvec = np.cross(dd, e2)
    with np.errstate(divide="ignore", invalid="ignore"):
        inv_det = 1.0 / np.einsum("ij,ij->i", e1, pvec)
        tvec = oo - p0
        b1 = np.einsum("ij,ij->i", tvec, pvec) * inv_det
        b2 = np.einsum("ij,ij->i", dd, np.cross(tvec, e1)) * inv_det
    b0 = 1.0 - b1 - b2
    patch = pv[f[:, 0]]
    u = b0 * uv_u[f[:, 0]] + b1 * uv_u[f[:, 1]] + b2 * uv_u[f[:, 2]]
    v = b0 * uv_v[f[:, 0]] + b1 * uv_v[f[:, 1]] + b2 * uv_v[f[:, 2]]
    u, v = np.nan_to_num(u, nan=0.5), np.nan_to_num(v, nan=0.5)
    x0 = oo + t0[:, None] * dd
    before = np.linalg.norm(teapot.evaluate(cp[patch], u, v)[0] - x0, axis=1) / size
    # ---- Newton on the proxy's patch ----
    t, u, v, res = _patch_newton(cp[patch], oo, dd, t0.copy(), u, v)
    reach = 0.05 * size * float(np.linalg.norm(surface.modelview[:3, :3], 2))

    def accepted(t, u, v, res, start):
        inside = (u >= -DOMAIN_SLACK) & (u <= 1 + DOMAIN_SLACK) & (v >= -DOMAIN_SLACK) & (v <= 1 + DOMAIN_SLACK)
        return np.isfinite(t) & (res <= PATCH_TOLERANCE * size) & inside & (np.abs(t - start) <= reach)

    ok = accepted(t, u, v, res, t0)
    # ---- Hits that left their patch: try every patch, from its nearest lattice point ----
    retry = np.flatnonzero(~ok)
    if retry.size:
        coarse = 17
        lat, lat_u, lat_v = teapot.grid_parameters(coarse)
        pts = teapot.evaluate(cp[lat], lat_u, lat_v)[0].reshape(teapot.PATCH_COUNT, coarse * coarse, 3)
        lat_u, lat_v = lat_u[:coarse * coarse], lat_v[:coarse * coarse]
        start = t0[retry]
        best = np.full(retry.size, np.inf)               # |t - t0| of the best solution so far
        for q in range(teapot.PATCH_COUNT):
            near = np.argmin(np.linalg.norm(pts[q][None, :, :] - x0[retry][:, None, :], axis=2), axis=1)
            cq = np.broadcast_to(cp[q], (retry.size, 4, 4, 3))
            tq, uq, vq, rq = _patch_newton(cq, oo[retry], dd[retry], start.copy(), lat_u[near], lat_v[near])
            good = accepted(tq, uq, vq, rq, start) & (np.abs(tq - start) < best)
            sel = retry[good]
            t[sel], u[sel], v[sel], res[sel], patch[sel] = tq[good], uq[good], vq[good], rq[good], q
            best[good] = np.abs(tq - start)[good]
        ok = accepted(t, u, v, res, t0)
    u, v = np.clip(u, 0.0, 1.0), np.clip(v, 0.0, 1.0)
    n = teapot.outward_normals(cp, patch, u, v)
    ok &= np.isfinite(n).all(axis=1)
    after = res / size
    return t, patch, u, v, np.where(ok[:, None], n, 1.0), ok, before, after


def _triangles(surface: Surface, o, d, prim):
    """Float64 ray-plane hit and barycentrics on the hit triangle (eye space)."""
    P, N, F = eye_mesh(surface)
    f = F[prim]
    p0, p1, p2 = P[f[:, 0]], P[f[:, 1]], P[f[:, 2]]
    e1, e2 = p1 - p0, p2 - p0
    cross = np.cross(e1, e2)
    # Möller-Trumbore in float64.
    pvec = np.cross(d, e2)
    det = np.einsum("ij,ij->i", e1, pvec)
    tvec = o - p0
    qvec = np.cross(tvec, e1)
    with np.errstate(divide="ignore", invalid="ignore"):
        b1 = np.einsum("ij,ij->i", tvec, pvec) / det
        b2 = np.einsum("ij,ij->i", d, qvec) / det
        t = np.einsum("ij,ij->i", e2, qvec) / det
    x = o + t[:, None] * d
    n = (1.0 - b1 - b2)[:, None] * N[f[:, 0]] + b1[:, None] * N[f[:, 1]] + b2[:, None] * N[f[:, 2]]
    length = np.linalg.norm(n, axis=1, keepdims=True)
    n = np.divide(n, length, out=np.zeros_like(n), where=length > 0)
    front = np.einsum("ij,ij->i", cross, p0) <= 0.0
    return t, x, n, front, np.isfinite(t) & (length[:, 0] > 0)


def trace(scene: Scene, samples: int = 1, surfs: list[Surface] | None = None) -> Hits:
    """First hit of every sample ray on the scene's true surfaces (see the module notes)."""
    if samples < 1:
        raise ValueError(f"samples must be >= 1 (got {samples})")
    surfs = scene_surfaces(scene) if surfs is None else surfs
    mscene, ids, _keep = _mitsuba_scene(surfs)
    o_j, d_j, tmax = unit_rays(scene.camera, samples)
    pi = mscene.ray_intersect_preliminary(mi.Ray3f(o_j, d_j, tmax))
    valid = np.array(pi.is_valid())
    shape_id = np.array(dr.reinterpret_array(mi.UInt32, pi.shape))
    t0 = np.array(pi.t, dtype=np.float64)
    prim = np.array(pi.prim_index, dtype=np.int64)
    n_rays = len(valid)
    o, d = (np.stack([np.broadcast_to(np.array(v[k], dtype=np.float64), n_rays) for k in range(3)], axis=1)
            for v in (o_j, d_j))
    obj = np.zeros(n_rays, np.int64)
    t = np.zeros(n_rays)
    P = np.zeros((n_rays, 3))
    N = np.zeros((n_rays, 3))
    front = np.ones(n_rays, bool)
    ok_all = np.zeros(n_rays, bool)
    residual = {}
    unconverged = 0
    patch = np.full(n_rays, -1, np.int64)
    uv = np.zeros((n_rays, 2))
    for s, sid in zip(surfs, ids):
        sel = np.flatnonzero(valid & (shape_id == sid))
        if sel.size == 0:
            continue
        oo, dd, tt = o[sel], d[sel], t0[sel]
        if s.kind == "sphere":
            ts, p_obj, ok, before, after = _sphere(s, oo, dd, tt)
            n = _normal_to_eye(s, p_obj)
            x = oo + ts[:, None] * dd
            fr = np.einsum("ij,ij->i", n, x) <= 0.0
            residual[s.index] = (float(before.max()), float(after[ok].max()) if ok.any() else 0.0)
        elif s.kind in ("disk", "cylinder"):
            ts, n_obj, ok, before, after = (_disk if s.kind == "disk" else _cylinder)(s, oo, dd, tt)
            n = _normal_to_eye(s, n_obj)
            x = oo + ts[:, None] * dd
            fr = np.einsum("ij,ij->i", n, x) <= 0.0
            residual[s.index] = (float(before.max()), float(after[ok].max()) if ok.any() else 0.0)
        elif s.kind == "torus":
            ts, _p, grad, ok, before, after = _torus(s, oo, dd, tt)
            n = _normal_to_eye(s, np.where(ok[:, None], grad, 1.0))
            x = oo + ts[:, None] * dd
            fr = np.einsum("ij,ij->i", n, x) <= 0.0
            residual[s.index] = (float(before.max()), float(after[ok].max()) if ok.any() else 0.0)
        elif s.kind == "teapot":
            ts, pq, uq, vq, n_obj, ok, before, after = _teapot(s, oo, dd, tt, prim[sel])
            n = _normal_to_eye(s, n_obj)
            x = oo + ts[:, None] * dd
            # freeglut winds the teapot clockwise seen from outside: GL's front is the inside.
            fr = np.einsum("ij,ij->i", n, x) > 0.0
            residual[s.index] = (float(before.max()), float(after[ok].max()) if ok.any() else 0.0)
            patch[sel], uv[sel] = np.where(ok, pq, -1), np.stack([uq, vq], axis=1)
        else:
            ts, x, n, fr, ok = _triangles(s, oo, dd, prim[sel])
        unconverged += int((~ok).sum())
        obj[sel], t[sel], P[sel], N[sel], front[sel], ok_all[sel] = s.index, ts, x, n, fr, ok
    return Hits(scene.camera.width, scene.camera.height, samples, ok_all, obj, t,
                np.where(ok_all[:, None], P, 0.0), np.where(ok_all[:, None], N, 0.0),
                front, o, d, unconverged, residual, np.where(ok_all, patch, -1), uv)


def shade_exact(scene: Scene, hits: Hits, surfs: list[Surface]):
    """Per-sample float64 colour (N, 3) on the true surfaces; NaN on undefined objects."""
    T = precision_types("float64")
    arr = lambda a: T.Array3(*(to_jit(T.Float, a[:, k]) for k in range(3)))  # noqa: E731
    c = shade_points(scene, arr(hits.P), arr(hits.N), to_jit(jit.UInt32, hits.object),
                     to_jit(jit.Bool, hits.front), to_jit(jit.Bool, hits.valid), "float64")
    colour = np.stack([np.array(c[k]) for k in range(3)], axis=1)
    undefined = [s.index for s in surfs if not s.defined]
    if undefined:
        colour[hits.valid & np.isin(hits.object, undefined)] = np.nan
    return colour


def part_masks(scene: Scene, samples: int = 1, hits: Hits | None = None) -> dict[str, np.ndarray]:
    """Which part of a teapot each pixel shows, on the true surface: ``{part: (H, W) bool}``
    for the parts of :data:`localmodel.teapot.PATCH_PART` (rim, body, lid, bottom, handle,
    spout), True where every sample of the pixel hits that part of a teapot object.

    ``hits``: a :func:`trace` of ``scene`` with the same ``samples`` (traced here if not
    given). Meant for the report's regions, e.g. ``highlight & masks["spout"]``.
    """
    hits = trace(scene, samples) if hits is None else hits
    H, W, k2 = scene.camera.height, scene.camera.width, samples * samples
    patch = np.where(hits.valid, hits.patch, -1).reshape(H, W, k2)
    names = np.array(teapot.PATCH_PART + ("",))
    part = names[np.where(patch >= 0, patch, len(names) - 1)]
    same = (part == part[:, :, :1]).all(axis=2) & (patch >= 0).all(axis=2)
    return {name: same & (part[:, :, 0] == name) for name in dict.fromkeys(teapot.PATCH_PART)}
