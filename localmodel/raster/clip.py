"""Clipping against the view volume (GL 2.1 §2.12; gallium ``draw_pipe_clip.c``).

- Clip test (§2.12, eq. 2.13 with GL's −w ≤ x, y, z ≤ w): a per-vertex outcode of six
  bits; a triangle with a vertex outside is clipped in homogeneous space against each
  plane it crosses, in the order x ≤ w, x ≥ −w, y ≤ w, y ≥ −w, z ≥ −w (near), z ≤ w (far),
  by Sutherland-Hodgman with gallium's interpolation (from the vertex nearer the plane)
  and drawn as the fan (v[i−1], v[i], v[0]) of the clipped polygon; a triangle outside one
  plane with all three vertices is dropped. As llvmpipe, there is no guard band: the
  sides are clipped too, so a triangle through the near plane is cut, not dropped, and a
  screen-filling one becomes a polygon on the viewport's border. (Done in numpy float32 for
  the few triangles that need it: :func:`clip_triangles`.)

Frames and units: clip coordinates (homogeneous, float32) in, window coordinates (pixels,
y up; depth in [0, 1]) of the fan triangles out; new vertices get theirs from the
clipper's own perspective divide and viewport transform (plain C float, as gallium).
"""

from __future__ import annotations

import numpy as np

__all__ = ["clip_triangles"]

f32 = np.float32

_PLANES = np.array([[-1, 0, 0, 1], [1, 0, 0, 1], [0, -1, 0, 1], [0, 1, 0, 1], [0, 0, 1, 1], [0, 0, -1, 1]], f32)
_MAX_POLY = 3 + 6 + 1


def clip_triangles(clip: np.ndarray, window: np.ndarray, outcodes: np.ndarray, width: int, height: int):
    """Clip triangles against the view volume as gallium's clipper does, in float32.

    Parameters
    ----------
    clip : (K, 3, 4) float32 clip coordinates of the corners
    window : (K, 3, 3) float32 window coordinates of the corners (used for the corners
        the clipper keeps, as it keeps their vertex data)
    outcodes : (K, 3) clip outcodes of the corners (see :func:`localmodel.raster.vertex._vertex_stage`)

    Returns
    -------
    (tri_window (F, 3, 3) float32, parent (F,) int64): the fan triangles
    (v[i−1], v[i], v[0]) of each clipped polygon in window coordinates, and the index
    (into K) of the triangle each came from, in order.
    """
    K = len(clip)
    if K == 0:
        return np.zeros((0, 3, 3), f32), np.zeros(0, np.int64)
    # Polygons: clip coordinates, window coordinates (NaN: a new vertex), vertex count.
    P = np.zeros((K, _MAX_POLY + 1, 4), f32)
    Wn = np.full((K, _MAX_POLY + 1, 3), np.nan, f32)
    P[:, :3] = clip
    Wn[:, :3] = window
    n = np.full(K, 3)
    alive = np.ones(K, bool)
    codes = np.bitwise_or.reduce(outcodes.astype(np.int64), axis=1)
    rows = np.arange(K)
    for p in range(6):
        sel = rows[alive & ((codes >> p) & 1).astype(bool) & (n >= 3)]
        if len(sel) == 0:
            continue
        plane = _PLANES[p]
        Pi, Wi, ni = P[sel], Wn[sel], n[sel]
        k = len(sel)
        r = np.arange(k)
        Pi[r, ni] = Pi[r, 0]             # close the ring
        Wi[r, ni] = Wi[r, 0]
        dp = (((Pi[..., 0] * plane[0] + Pi[..., 1] * plane[1]) + Pi[..., 2] * plane[2]) + Pi[..., 3] * plane[3])
        bad = ~np.isfinite(dp[:, :_MAX_POLY + 1]) & (np.arange(_MAX_POLY + 1)[None, :] <= ni[:, None])
        Po = np.zeros_like(Pi)
        Wo = np.full_like(Wi, np.nan)
        no = np.zeros(k, np.int64)
        for i in range(1, _MAX_POLY + 1):
            act = i <= ni
            if not act.any():
                break
            prev, cur = Pi[:, i - 1], Pi[:, i]
            dpp, dpc = dp[:, i - 1], dp[:, i]
            keep = act & (dpp >= 0)
            Po[r[keep], no[keep]] = prev[keep]
            Wo[r[keep], no[keep]] = Wi[keep, i - 1]
            no += keep
            cross = act & np.where(dpp >= 0, dpc < 0, ~(dpc < 0))
            if cross.any():
                with np.errstate(divide="ignore", invalid="ignore"):
                    denom = (dpc - dpp).astype(f32)
                    going_out = dpc < 0
                    # gallium interpolates from the vertex nearer the plane
                    from_cur = np.where(going_out, -dpc < dpp, ~(-dpp < dpc))
                    t = np.where(from_cur, np.where(going_out, dpc / denom, dpc / denom),
                                 np.where(going_out, -dpp / denom, -dpp / denom)).astype(f32)
                out_v = np.where(from_cur[:, None], cur, prev)
                in_v = np.where(from_cur[:, None], prev, cur)
                with np.errstate(invalid="ignore", over="ignore"):     # lanes that do not cross
                    new = (out_v + t[:, None] * (in_v - out_v)).astype(f32)   # LINTERP(t, out, in)
                Po[r[cross], no[cross]] = new[cross]
                no += cross
        dead = bad.any(axis=1)
        P[sel], Wn[sel], n[sel] = Po, Wo, no
        alive[sel[dead]] = False
    # Window coordinates of the new vertices (draw_pipe_clip.c interp(): plain C float).
    new = np.isnan(Wn[..., 0])
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        oow = f32(1.0) / P[..., 3]
        s = np.array([width / 2.0, height / 2.0, 0.5], f32)
        for c in range(3):
            Wn[..., c] = np.where(new, (P[..., c] * oow) * s[c] + s[c], Wn[..., c])
    tris, parent = [], []
    for i in range(2, _MAX_POLY):
        has = alive & (n > i)
        if not has.any():
            continue
        idx = rows[has]
        tris.append(np.stack([Wn[idx, i - 1], Wn[idx, i], Wn[idx, 0]], axis=1))
        parent.append(idx)
    if not tris:
        return np.zeros((0, 3, 3), f32), np.zeros(0, np.int64)
    tris, parent = np.concatenate(tris), np.concatenate(parent)
    order = np.argsort(parent, kind="stable")        # draw order: by triangle, then fan order
    return tris[order].astype(f32), parent[order]
