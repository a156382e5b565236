"""Visibility by OpenGL 2.1's own rasterization rules (chapter 3), in Dr.Jit.

GL leaves the precision of some steps to the implementation; where it does, this module
does what Mesa's llvmpipe (22.3, the conformance oracle) does, operation for operation in
float32, so that coverage and triangle ownership agree with it sample for sample. The
pipeline, per frame, with the rule each step implements:

**Vertex processing** (GL 2.1 §2.11-2.12; Mesa ``ffvertex_prog.c`` and gallium ``draw``)

- Clip coordinates: ``c = (P·M) p`` with ``P`` the projection and ``M`` the object's
  modelview, both rounded to float32 as ``glLoadMatrixd`` stores them, their product formed
  in float32 in Mesa's order (``m_matrix.c: matmul4``), and the object-space position
  ``p`` (float32, w = 1) transformed as the fixed-function vertex program does it:
  ``((x·c₀ + y·c₁) + z·c₂) + c₃``, column by column, every product and sum rounded.
- Clip test (§2.12, eq. 2.13 with GL's −w ≤ x, y, z ≤ w): a per-vertex outcode of six
  bits; a triangle with a vertex outside is clipped in homogeneous space against each
  plane it crosses, in the order x ≤ w, x ≥ −w, y ≤ w, y ≥ −w, z ≥ −w (near), z ≤ w (far),
  by Sutherland-Hodgman with gallium's interpolation (from the vertex nearer the plane)
  and drawn as the fan (v[i−1], v[i], v[0]) of the clipped polygon; a triangle outside one
  plane with all three vertices is dropped. As llvmpipe, there is no guard band: the
  sides are clipped too, so a triangle through the near plane is cut, not dropped, and a
  screen-filling one becomes a polygon on the viewport's border. (Done in numpy float32 for
  the few triangles that need it: :func:`clip_triangles`.)
- Perspective divide and viewport transform (§2.11.1, eq. 2.12, ``glViewport(0, 0, W, H)``,
  depth range [0, 1]): ``x_w = (x_c·(1/w_c))·(W/2) + W/2`` with the last multiply-add
  fused, as gallium's ``draw_llvm`` emits it (``1/w`` a correctly rounded division).

**Rasterization** (GL 2.1 §3.5)

- Window x/y snapped to ``2^-subpixel_bits`` pixel (``GL_SUBPIXEL_BITS``, 8 on llvmpipe),
  round to nearest even, after moving the sample grid to integers: ``X = rint((x_w − ½)·2^b)``.
- Facing (§2.14.1, eq. 2.6): the sign of the snapped signed area; counter-clockwise in
  window coordinates (y up) is front. A zero snapped area draws nothing.
- Coverage (§3.5.1): three integer edge functions of the triangle taken clockwise (in
  y-up window coordinates), evaluated exactly (int32 relative to the box for triangles
  whose bounding box holds at most 2×2 samples, else float64 integers); a sample is inside
  when all three are positive, and a sample exactly on an edge only for left edges and
  bottom edges: llvmpipe's top-left convention in its y-down frame (``bottom_edge_rule``
  0 on an FBO), i.e. edge i→j is taken when y_i < y_j, or y_i = y_j and x_i > x_j. A
  sample on an edge shared by two triangles belongs to exactly one of them.
- Samples: pixel centres ``(i + ½, j + ½)``; with ``samples = k`` the k×k grid
  ``(i + (a + ½)/k, j + (b + ½)/k)`` (the same positions as ray casting), the snapped
  vertices scaled by 2k so that the edge functions stay exact integers.
- Depth (§3.5.1, eq. 3.10, §4.1.5): window z is linear in window coordinates,
  interpolated with llvmpipe's plane (``a₀ + x·∂z/∂x + y·∂z/∂y``, float32, in its order),
  clamped to [0, 1] and quantised as a ``GL_DEPTH_COMPONENT32`` buffer stores it
  (``trunc(z·2³¹)``); the test is LESS against a buffer cleared to 1, so the nearest
  fragment wins and, at equal stored depth, the first drawn: the lower triangle index
  (objects in order, faces in order), through a 64-bit key depth << 32 | triangle whose
  minimum per sample is kept (:func:`_depth_write`).
- Barycentrics (§3.5.1, eq. 3.9, perspective-correct): from the triangle's clip-space
  x, y, w (homogeneous 2D: b_i ∝ (v_j × v_k)·(x_ndc, y_ndc, 1)), valid inside clipped
  pieces too; eye depth −z_eye = Σ b_i w_i.

**Data-parallel formulation.** One kernel per vertex. One per triangle: setup, the
bounding box of candidate samples (llvmpipe's, its low end rounded up: a sample left of or
below every vertex is outside), and, for a box of at most 2×2 samples (most triangles of
a finely tessellated mesh), the depth test of those samples right there. For the other
triangles, one lane per (triangle, row of its box): an exclusive prefix sum of the row
counts, the lane's triangle found by a binary search or a prefix maximum over the segment
heads, and the row's covered columns solved exactly from the three edge functions; then a
loop over those columns does the depth test. The depth test needs no atomic per fragment:
each reads the key stored at its sample, from the memory the kernel writes, and only a
fragment in front of it writes, with an atomic minimum (exact whatever the order). One
compaction of the covered samples and one resolve kernel over them (barycentrics, object,
facing). Work is triangles + covered samples, so 0.3-pixel triangles and screen-filling
ones are both cheap.

References: OpenGL 2.1 specification (Segal & Akeley, 2006), sections 2.11-2.12, 2.14.1 and
3.5; Mesa 22.3 ``src/gallium/drivers/llvmpipe/lp_setup_tri.c`` (snapping, edge functions,
fill convention, bounding box), ``lp_state_setup.c`` and ``lp_bld_interp.c`` (depth plane),
``src/gallium/auxiliary/draw/draw_pipe_clip.c`` (clipping), ``draw_llvm.c`` (viewport).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property
from typing import Callable

import numpy as np

from ._platform import dr, jit, to_jit

__all__ = ["SUBPIXEL_BITS", "RasterStats", "rasterize", "mvp_float32", "clip_triangles"]

SUBPIXEL_BITS = 8
"""llvmpipe's ``GL_SUBPIXEL_BITS`` (``FIXED_ORDER`` in ``lp_rast.h``)."""

_EMPTY = np.uint64(0xFFFFFFFFFFFFFFFF)
"""The depth key of a sample nothing covers (the cleared depth buffer)."""

f32 = np.float32


# ---- Vertex processing (state on the host, as Mesa computes it) ---------------------------

def mvp_float32(projection: np.ndarray, modelview: np.ndarray) -> np.ndarray:
    """``P·M`` as Mesa forms ``_ModelProjectMatrix``: both rounded to float32
    (``glLoadMatrixd``), each entry a left-to-right float32 sum of four products
    (``m_matrix.c: matmul4``). Returns (4, 4) float32 for column vectors."""
    A = np.asarray(projection, np.float64).astype(f32)
    B = np.asarray(modelview, np.float64).astype(f32)
    out = np.empty((4, 4), f32)
    for i in range(4):
        for j in range(4):
            acc = A[i, 0] * B[0, j]
            acc = acc + A[i, 1] * B[1, j]
            acc = acc + A[i, 2] * B[2, j]
            out[i, j] = acc + A[i, 3] * B[3, j]
    return out


def _np_transform(p: np.ndarray, M: np.ndarray) -> np.ndarray:
    """Clip coordinates (K, 4) float32 of object-space points (K, 3), the vertex program's
    order (see the module docstring); the same arithmetic as :func:`_vertex_stage`."""
    p = p.astype(f32)
    out = np.empty((len(p), 4), f32)
    for i in range(4):
        t = p[:, 0] * M[i, 0]
        t = p[:, 1] * M[i, 1] + t
        t = p[:, 2] * M[i, 2] + t
        out[:, i] = M[i, 3] + t
    return out


def _vertex_stage(inputs: dict, width: int, height: int):
    """Per vertex (Dr.Jit): clip coordinates, the clip outcode, window coordinates.

    Outcode bits (gallium ``draw_llvm.c: generate_clipmask``): 0 x > w, 1 x + w < 0,
    2 y > w, 3 y + w < 0, 4 z + w < 0 (near), 5 z > w (far).
    """
    UInt32 = jit.UInt32
    x, y, z = inputs["positions"]
    objects = inputs["mvp_objects"]      # per object, 16 opaque Float scalars (row-major)
    if len(objects) == 1:
        m = objects[0]
    elif len(objects) <= 4:              # a few objects: select, cheaper than 16 gathers
        vo = inputs["vertex_object"]
        m = list(objects[0])
        for o in range(1, len(objects)):
            is_o = vo == o
            m = [dr.select(is_o, objects[o][e], m[e]) for e in range(16)]
    else:
        m = [dr.gather(jit.Float, t, inputs["vertex_object"]) for t in inputs["mvp_tables"]]
    c = []
    for i in range(4):
        t = x * m[4 * i + 0]
        t = y * m[4 * i + 1] + t
        t = z * m[4 * i + 2] + t
        c.append(m[4 * i + 3] + t)
    cx, cy, cz, cw = c
    one = UInt32(1)
    mask = dr.select(cx > cw, one, 0)
    mask |= dr.select(cx + cw < 0.0, UInt32(2), 0)
    mask |= dr.select(cy > cw, UInt32(4), 0)
    mask |= dr.select(cy + cw < 0.0, UInt32(8), 0)
    mask |= dr.select(cz + cw < 0.0, UInt32(16), 0)
    mask |= dr.select(cz > cw, UInt32(32), 0)
    oow = 1.0 / cw
    sx, sy = float(width) / 2.0, float(height) / 2.0
    xw = dr.fma(cx * oow, sx, sx)
    yw = dr.fma(cy * oow, sy, sy)
    zw = dr.fma(cz * oow, 0.5, 0.5)
    # clip x and y packed in one 64-bit word: one gather for both where a sample is resolved
    cxy = jit.UInt64(dr.reinterpret_array(UInt32, cx)) | (jit.UInt64(dr.reinterpret_array(UInt32, cy)) << 32)
    return dict(cxy=cxy, cz=cz, cw=cw, xw=xw, yw=yw, zw=zw, mask=mask)


# ---- Clipping (numpy float32, gallium draw_pipe_clip.c) ------------------------------------

_PLANES = np.array([[-1, 0, 0, 1], [1, 0, 0, 1], [0, -1, 0, 1], [0, 1, 0, 1], [0, 0, 1, 1], [0, 0, -1, 1]], f32)
_MAX_POLY = 3 + 6 + 1


def clip_triangles(clip: np.ndarray, window: np.ndarray, outcodes: np.ndarray, width: int, height: int):
    """Clip triangles against the view volume as gallium's clipper does, in float32.

    Parameters
    ----------
    clip : (K, 3, 4) float32 clip coordinates of the corners
    window : (K, 3, 3) float32 window coordinates of the corners (used for the corners
        the clipper keeps, as it keeps their vertex data)
    outcodes : (K, 3) clip outcodes of the corners (see :func:`_vertex_stage`)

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


# ---- Triangle setup (Dr.Jit, shared by the triangle and the row kernels) -------------------

@dataclass
class _Grid:
    """The sample grid in llvmpipe's fixed point: ``k`` samples per pixel and axis, vertex
    coordinates scaled by ``s`` (1, or 2k when k > 1) so that every sample lies on the grid."""

    width: int
    height: int
    k: int
    bits: int

    @property
    def s(self) -> int:
        return 1 if self.k == 1 else 2 * self.k

    def sample_fixed(self, c):
        """Fixed-point position (scaled units, Float64) of sample column (or row) ``c``."""
        if self.k == 1:
            return jit.Float64(c) * float(1 << self.bits)
        return (jit.Float64(c) * 2.0 + float(1 - self.k)) * float(1 << self.bits)

    def column_affine(self) -> tuple[float, float]:
        """(u, v) with ``sample_fixed(c) = u·c + v`` (the same for rows)."""
        if self.k == 1:
            return float(1 << self.bits), 0.0
        return float(2 << self.bits), float((1 - self.k) * (1 << self.bits))

    def sample_pixel(self, c):
        """Position of sample column ``c`` in pixels, minus the half-pixel offset (Float)."""
        if self.k == 1:
            return jit.Float(c)
        return (jit.Float(c) + 0.5) * (1.0 / self.k) - 0.5


def _snap(v, bits: int):
    """llvmpipe's ``subpixel_snap(v − ½)``: round to nearest even in 2^-bits pixel."""
    return jit.Int32(dr.round((v - 0.5) * float(1 << bits)))


def _setup(x, y, z, grid: _Grid):
    """Setup of triangles with window corners ``x, y, z`` (3 lists of Float each).

    Returns a dict: ``front`` (Bool), ``ok`` (non-zero area), bounding box of candidate
    samples ``x0, y0, nx, ny`` (Int32, sample units, clamped to the viewport; nx, ny ≤ 0:
    none), the three edge functions ``(c, dcdx, dcdy)`` (Float64, exact integers) and the
    depth plane ``(a0, dzdx, dzdy)`` (Float, llvmpipe's).
    """
    bits, s = grid.bits, grid.s
    X = [_snap(v, bits) for v in x]
    Y = [_snap(v, bits) for v in y]
    Xd = [jit.Float64(v) * float(s) for v in X]
    Yd = [jit.Float64(v) * float(s) for v in Y]
    # lp_setup_tri.c calc_fixed_position: area > 0 is llvmpipe's "ccw" (y down): GL clockwise
    area = (Xd[0] - Xd[1]) * (Yd[2] - Yd[0]) - (Xd[2] - Xd[0]) * (Yd[0] - Yd[1])
    swap = area < 0.0
    front = swap                      # GL counter-clockwise (eq. 2.6 a > 0) = llvmpipe area < 0
    ok = area != 0.0

    def sw(a):
        return [dr.select(swap, a[1], a[0]), dr.select(swap, a[0], a[1]), a[2]]

    Xd, Yd, x, y, z = sw(Xd), sw(Yd), sw(x), sw(y), sw(z)
    planes = []
    for i in range(3):
        j = (i + 1) % 3
        dcdx = Yd[i] - Yd[j]
        dcdy = Xd[i] - Xd[j]
        c = dcdx * Xd[i] - dcdy * Yd[i]
        take = (dcdx < 0.0) | ((dcdx == 0.0) & (dcdy > 0.0))
        planes.append((dr.select(take, c + 1.0, c), dcdx, dcdy))
    # Bounding box of candidate samples
    Xi = [dr.select(swap, X[1], X[0]), dr.select(swap, X[0], X[1]), X[2]]
    Yi = [dr.select(swap, Y[1], Y[0]), dr.select(swap, Y[0], Y[1]), Y[2]]
    if grid.k == 1:
        # llvmpipe's box, tightened at the low end: a sample left of (below) every vertex
        # is outside, so the first column is ceil(min), not floor(min); the high end
        # excludes max itself as llvmpipe does (right and top edges are not drawn).
        one = (1 << bits) - 1
        x0 = (dr.minimum(dr.minimum(Xi[0], Xi[1]), Xi[2]) + one) >> bits
        x1 = (dr.maximum(dr.maximum(Xi[0], Xi[1]), Xi[2]) - 1) >> bits
        y0 = (dr.minimum(dr.minimum(Yi[0], Yi[1]), Yi[2]) + one) >> bits
        y1 = (dr.maximum(dr.maximum(Yi[0], Yi[1]), Yi[2]) - 1) >> bits
    else:
        def lo(v):
            return jit.Int32(dr.ceil((jit.Float64(v) * (float(s) / float(1 << bits)) + (grid.k - 1)) * 0.5))

        def hi(v):
            return jit.Int32(dr.floor((jit.Float64(v) * (float(s) / float(1 << bits)) + (grid.k - 1)) * 0.5))
        x0 = lo(dr.minimum(dr.minimum(Xi[0], Xi[1]), Xi[2]))
        x1 = hi(dr.maximum(dr.maximum(Xi[0], Xi[1]), Xi[2]))
        y0 = lo(dr.minimum(dr.minimum(Yi[0], Yi[1]), Yi[2]))
        y1 = hi(dr.maximum(dr.maximum(Yi[0], Yi[1]), Yi[2]))
    x0 = dr.maximum(x0, 0)
    y0 = dr.maximum(y0, 0)
    x1 = dr.minimum(x1, grid.k * grid.width - 1)
    y1 = dr.minimum(y1, grid.k * grid.height - 1)
    # Depth plane (lp_state_setup.c init_args/calc_coef4), float32 in llvmpipe's order
    x0c, y0c = x[0] - 0.5, y[0] - 0.5
    dx01, dy01 = x[0] - x[1], y[0] - y[1]
    dx20, dy20 = x[2] - x[0], y[2] - y[0]
    ooa = 1.0 / (dx01 * dy20 - dy01 * dx20)
    dx20o, dy20o, dx01o, dy01o = dx20 * ooa, dy20 * ooa, dx01 * ooa, dy01 * ooa
    da01, da20 = z[0] - z[1], z[2] - z[0]
    dzdx = da01 * dy20o - da20 * dy01o
    dzdy = da20 * dx01o - da01 * dx20o
    a0 = z[0] - (dzdx * x0c + dzdy * y0c)
    return dict(front=front, ok=ok, x0=x0, y0=y0, nx=x1 - x0 + 1, ny=y1 - y0 + 1, planes=planes,
                zplane=(a0, dzdx, dzdy), X=Xi, Y=Yi)


def _counts(st):
    """Rows of candidate samples of each triangle (UInt32): its bounding box's, 0 for none."""
    n = dr.select(st["ok"] & (st["nx"] > 0) & (st["ny"] > 0), st["ny"], 0)
    return jit.UInt32(n)


def _small(st):
    """Triangles whose bounding box holds at most 2×2 samples (and at least one): their
    samples are tested in the setup kernel itself (:func:`_inline_depth`)."""
    return st["ok"] & (st["nx"] > 0) & (st["ny"] > 0) & (st["nx"] <= 2) & (st["ny"] <= 2)


def _local_edges(st, x0, y0, grid: _Grid):
    """The edge functions of small triangles in int32, relative to the box's first sample
    (X0, Y0): E_i = e0_i − dcdx_i·ΔX + dcdy_i·ΔY with e0_i = dcdx_i·(x_i − X0) −
    dcdy_i·(y_i − Y0) + [fill rule]. The corners of a box of 2×2 samples lie within a few
    pixels of it, so every product stays far below 2^31: the same integers as the float64
    ones of :func:`_setup`, cheaper."""
    X, Y = st["X"], st["Y"]
    X0 = jit.Int32(x0) << grid.bits
    Y0 = jit.Int32(y0) << grid.bits
    out = []
    for i in range(3):
        j = (i + 1) % 3
        dcdx, dcdy = Y[i] - Y[j], X[i] - X[j]
        take = (dcdx < 0) | ((dcdx == 0) & (dcdy > 0))
        e0 = dcdx * (X[i] - X0) - dcdy * (Y[i] - Y0) + dr.select(take, 1, 0)
        out.append((e0, dcdx, dcdy))
    return out


def _key(zf, prim64):
    """The depth key of a fragment: window z as a Z32_UNORM buffer stores it (llvmpipe:
    ``trunc(z·2^31)``, z clamped to [0, 1] first) above the triangle index, so that the
    minimum key is the nearest fragment and, at equal stored depth, the first drawn."""
    return (jit.UInt64(jit.UInt32(zf * float(2 ** 31))) << 32) | prim64


def _depth_write(depth, key, sample, passes, atomic: bool = True):
    """GL's depth test and write of one fragment: where it ``passes`` (covered, z < 1) and
    its ``key`` is lower than the stored key read back, write the key, with an atomic
    minimum (``atomic``) or a plain store. The read is of the same memory the kernel writes
    (``depth`` is one buffer as two Dr.Jit arrays), so a fragment behind one drawn earlier
    costs no write. With atomic writes, every fragment either saw a stored key no higher
    than its own or wrote its own with a minimum, and the stored key only decreases: after
    one pass the buffer holds, per sample, the minimum key over its fragments, whatever the
    order the lanes ran in. A plain store can lose a lower key to a concurrent higher one
    (two lanes of a SIMD packet, or two threads, on one sample): a pass of plain stores
    needs an atomic pass over the same fragments after it. Returns the writes."""
    read, write = depth
    lower = passes & (key < dr.gather(jit.UInt64, read, sample, passes))
    if atomic:
        dr.scatter_reduce(dr.ReduceOp.Min, write, key, sample, lower, mode=dr.ReduceMode.Direct)
    else:
        dr.scatter(write, key, sample, lower)
    return lower


def _inline_depth(st, small, prim, grid: _Grid, depth):
    """The first depth-test pass of the small triangles, in their setup kernel: a loop over
    the up to four samples of the bounding box (a loop, so that its one scatter is one side
    effect of one kernel), each tested against the three edge functions (exact integers;
    positive = inside, the fill rule is in the constants), then :func:`_depth_write` with a
    plain store (an atomic per fragment costs here what two threads writing the same cache
    lines cost: several times the whole kernel).

    Returns the per-triangle record the second pass reads (:func:`_inline_exact`):
    ``bits`` (UInt32: bit u for the covered sample u of the box, bit 4 a box two samples
    wide, bits 5-7 the box's sample count), ``corner`` (x0 | y0 << 16) and the depth plane.
    """
    a0, dzdx, dzdy = st["zplane"]
    prim64 = jit.UInt64(prim)
    nx, ny = jit.UInt32(st["nx"]), jit.UInt32(st["ny"])
    x0, y0 = jit.UInt32(dr.maximum(st["x0"], 0)), jit.UInt32(dr.maximum(st["y0"], 0))
    wide = nx == 2
    n = dr.select(small, nx * ny, 0)

    def cond(u, bits):
        return u < n

    edges = _local_edges(st, x0, y0, grid) if grid.k == 1 else None

    def body(u, bits):
        dx, dy = dr.select(wide, u & 1, 0), dr.select(wide, u >> 1, u)
        c, g = x0 + dx, y0 + dy
        inside = jit.Bool(True)
        if edges is not None:                           # int32, exact: a box of 2x2 samples
            step = 1 << grid.bits
            for e0, ex, ey in edges:
                inside &= (e0 - ex * jit.Int32(dx * step) + ey * jit.Int32(dy * step)) > 0
        else:
            Sx, Sy = grid.sample_fixed(c), grid.sample_fixed(g)
            for cc, dcdx, dcdy in st["planes"]:
                inside &= (cc + dcdy * Sy - dcdx * Sx) > 0.0
        zf = dr.clip(dr.fma(dzdy, grid.sample_pixel(g), dr.fma(dzdx, grid.sample_pixel(c), a0)), 0.0, 1.0)
        inside &= zf < 1.0
        _depth_write(depth, _key(zf, prim64), _sample_index(c, g, grid), inside, atomic=False)
        return u + 1, bits | (jit.UInt32(inside) << u)

    zero = dr.zeros(jit.UInt32, dr.width(small))
    bits = dr.while_loop((zero, zero), cond, body)[1]
    bits = bits | (jit.UInt32(wide) << 4) | (n << 5)
    return dict(bits=bits, corner=x0 | (y0 << 16), a0=a0, dzdx=dzdx, dzdy=dzdy, prim=jit.UInt32(prim))


def _inline_exact(rec: dict, grid: _Grid, depth):
    """The second depth-test pass of the small triangles, from their records: each covered
    sample's key again, written with an atomic minimum where still lower than the stored
    one (only a key a race of the first pass lost). Returns the writes per triangle."""
    bits = rec["bits"]
    n = bits >> 5
    wide = (bits & 16) != 0
    x0, y0 = rec["corner"] & 0xFFFF, rec["corner"] >> 16
    prim64 = jit.UInt64(rec["prim"])
    a0, dzdx, dzdy = rec["a0"], rec["dzdx"], rec["dzdy"]

    def cond(u, fixed):
        return u < n

    def body(u, fixed):
        c = x0 + dr.select(wide, u & 1, 0)
        g = y0 + dr.select(wide, u >> 1, u)
        zf = dr.clip(dr.fma(dzdy, grid.sample_pixel(g), dr.fma(dzdx, grid.sample_pixel(c), a0)), 0.0, 1.0)
        hit = ((bits >> u) & 1) != 0
        lower = _depth_write(depth, _key(zf, prim64), _sample_index(c, g, grid), hit)
        return u + 1, fixed + jit.UInt32(lower)

    zero = dr.zeros(jit.UInt32, dr.width(bits))
    return dr.while_loop((zero, zero), cond, body)[1]


def _fragments(bits):
    """Fragments per small triangle, from its record's coverage bits."""
    b = bits & 15
    return (b & 1) + ((b >> 1) & 1) + ((b >> 2) & 1) + ((b >> 3) & 1)


# ---- Rows of candidate samples and the depth test -------------------------------------------

def _rows(count, offset, total: int):
    """One lane per (triangle, row of its bounding box): ``count`` is each raster
    triangle's number of rows and ``offset`` its exclusive prefix sum (UInt32, evaluated),
    ``total`` their sum. Returns ``(owner, row)``: the triangle and the row (from the box's
    first) of every lane: the last triangle whose offset is at most the lane's, found by a
    binary search when there are few lanes, else by a prefix maximum over the segment heads
    (work lanes·log(triangles) against triangles + lanes)."""
    R = dr.width(count)
    j = dr.arange(jit.UInt32, total)
    if total * max(R.bit_length(), 1) < 4 * (R + total):
        owner = dr.binary_search(0, R, lambda i: dr.gather(jit.UInt32, offset, i) <= j) - 1
    else:
        heads = dr.zeros(jit.UInt32, total)
        dr.scatter(heads, dr.arange(jit.UInt32, R), offset, count > 0)
        owner = dr.prefix_reduce(dr.ReduceOp.Max, heads, exclusive=False)
    row = j - dr.gather(jit.UInt32, offset, owner)
    return owner, row


def _lane_set(count):
    """Lanes of raster triangles with ``count`` rows each: ``(owner, row, total)``."""
    offset = dr.prefix_sum(count)
    dr.eval(offset)
    R = dr.width(count)
    total = int(offset[R - 1]) + int(count[R - 1]) if R else 0
    if total == 0:
        return None, None, 0
    owner, row = _rows(count, offset, total)
    return owner, row, total


def _row_lanes(source: Callable, owner, row, grid: _Grid) -> dict:
    """Set up every (triangle, row) lane: the row's covered columns, exactly.

    The triangle is set up again from its corners; in its row (sample units, GL frame),
    edge i is E_i(c) = P_i − Q_i·c at column c (exact integers in float64), so the columns
    it allows are c < P_i/Q_i (Q_i > 0), c > P_i/Q_i (Q_i < 0), or all or none (Q_i = 0):
    the quotient is rounded in float64, then moved by at most one column each way by exact
    tests, so the interval is exactly the samples whose three edge functions are positive
    (GL 2.1 §3.5.1, with the fill rule in the constants). Returns, per lane, ``first``
    (UInt32 column), ``n`` (UInt32, covered columns), ``g`` (UInt32 row), ``prim`` and the
    depth plane ``a0, dzdx, dzdy`` (Float).
    """
    (x, y, z), prim = source(owner)
    st = _setup(x, y, z, grid)
    g = jit.UInt32(st["y0"]) + row                      # sample row, GL frame (y up)
    u, v = grid.column_affine()                         # sample_fixed(c) = u·c + v
    Sy = jit.Float64(g) * u + v
    lo = jit.Float64(st["x0"])
    hi = jit.Float64(st["x0"] + st["nx"] - 1)
    for c, dcdx, dcdy in st["planes"]:
        P = c + dcdy * Sy - dcdx * v
        Q = dcdx * u

        def E(col):
            return P - Q * col

        m = dr.floor(P / Q)
        # Q > 0: the last column with E > 0
        up = dr.select(E(m + 1.0) > 0.0, m + 1.0, m)
        up = dr.select(E(up) > 0.0, up, up - 1.0)
        # Q < 0: the first column with E > 0
        dn = m + 1.0
        dn = dr.select(E(dn - 1.0) > 0.0, dn - 1.0, dn)
        dn = dr.select(E(dn) > 0.0, dn, dn + 1.0)
        hi = dr.select(Q > 0.0, dr.minimum(hi, up), hi)
        lo = dr.select(Q < 0.0, dr.maximum(lo, dn), lo)
        hi = dr.select((Q == 0.0) & (P <= 0.0), lo - 1.0, hi)
    n = dr.maximum(hi - lo + 1.0, 0.0)
    a0, dzdx, dzdy = st["zplane"]
    return dict(first=jit.UInt32(dr.maximum(lo, 0.0)), n=jit.UInt32(n), g=g, prim=prim, a0=a0, dzdx=dzdx, dzdy=dzdy)


def _row_depth(lanes: dict, grid: _Grid, depth):
    """The depth test of the covered samples of every lane.

    Visits the lane's columns in a loop; at each, the window depth is llvmpipe's plane
    ``fma(dz/dy, y, fma(dz/dx, x, a0))``, clamped to [0, 1] and stored as Z32_UNORM does
    (``trunc(z·2^31)``); the fragment passes if z < 1 (LESS against the cleared 1.0), and
    its key (depth << 32 | triangle) goes into the depth buffer where it is lower than the
    key there (:func:`_depth_write`). Returns per lane ``(covered, written)``: fragments,
    and writes.
    """
    first, n, g = lanes["first"], lanes["n"], lanes["g"]
    a0, dzdx, dzdy = lanes["a0"], lanes["dzdx"], lanes["dzdy"]
    yp = grid.sample_pixel(g)
    prim64 = jit.UInt64(lanes["prim"])
    base = _sample_index(jit.UInt32(0), g, grid) if grid.k == 1 else None
    end = first + n

    def cond(c, covered, lowered):
        return c < end

    def body(c, covered, lowered):
        zf = dr.clip(dr.fma(dzdy, yp, dr.fma(dzdx, grid.sample_pixel(c), a0)), 0.0, 1.0)   # llvmpipe's order
        inside = zf < 1.0                               # LESS against the cleared 1.0
        sample = base + c if base is not None else _sample_index(c, g, grid)
        lower = _depth_write(depth, _key(zf, prim64), sample, inside)
        return c + 1, covered + jit.UInt32(inside), lowered + jit.UInt32(lower)

    zero = dr.zeros(jit.UInt32, dr.width(first))
    _, covered, lowered = dr.while_loop((first, zero, zero), cond, body)
    return covered, lowered


def _sample_index(c, g, grid: _Grid):
    """VisibilityBuffer sample index of GL sample column ``c`` and row ``g`` (y up)."""
    k, W, H = grid.k, grid.width, grid.height
    q = jit.UInt32(k * H - 1) - g                       # sample row from the top
    if k == 1:
        return q * W + c
    r, b = q // k, q % k
    i, a = c // k, c % k
    return (r * W + i) * (k * k) + b * k + a


def _depth_buffer(size: int):
    """A depth buffer of ``size`` keys, cleared (to ``_EMPTY``, GL's cleared depth 1.0), as
    two Dr.Jit arrays mapping the same 64-byte aligned host memory: one to read, one to
    write. Dr.Jit would otherwise copy an array that a kernel both reads and writes."""
    raw = np.empty(size + 8, np.uint64)
    off = (-raw.ctypes.data % 64) // 8
    buf = raw[off:off + size]
    buf.fill(_EMPTY)
    return jit.UInt64(buf), jit.UInt64(buf)


def _depth_test(depth, sets, grid: _Grid, small: dict):
    """GL's depth test, exactly: LESS, and at equal depth the first drawn (the lower
    triangle index) wins. The lanes' rows are tested in one pass of atomic writes
    (:func:`_row_depth`); the small triangles, whose first pass (plain stores) ran in their
    setup kernel (:func:`_inline_depth`), get their atomic pass from their records
    (:func:`_inline_exact`), after every first-pass write. Returns, per set, the lanes'
    fragment counts."""
    dr.eval(sets)                                       # set the lanes up once
    covered = [_row_depth(lanes, grid, depth)[0] for lanes in sets]
    dr.eval(covered, _inline_exact(small, grid, depth))
    return covered


# ---- The whole pass ------------------------------------------------------------------------

@dataclass(eq=False)
class RasterStats:
    """Work of one rasterization pass (for counting work per configuration).

    Attributes
    ----------
    triangles_submitted : int
        Triangles drawn (all objects).
    triangles_clipped : int
        Triangles that crossed a plane of the view volume and went through the clipper.

    The other counts (properties) are computed on first use, on the host, from per-
    triangle and per-lane counters the first pass kept.
    """

    triangles_submitted: int
    triangles_clipped: int
    _sets: list = field(default_factory=list, repr=False)
    _small: object = field(default=None, repr=False)
    _drawn: object = field(default=None, repr=False)
    _depth: object = field(default=None, repr=False)     # keeps the depth buffer's memory

    @cached_property
    def fragments_per_triangle(self) -> np.ndarray:
        """(triangles_submitted,) int64: samples each triangle covers before the depth test
        (GL's fragments, §3.5.1), summed over a clipped triangle's pieces."""
        T = self.triangles_submitted
        out = np.asarray(self._small).astype(np.int64) if self._small is not None else np.zeros(T, np.int64)
        for owner, fan_prim, covered in self._sets:
            prim = np.asarray(owner).astype(np.int64)
            if fan_prim is not None:
                prim = np.asarray(fan_prim).astype(np.int64)[prim]
            out = out + np.bincount(prim, weights=np.asarray(covered), minlength=T).astype(np.int64)
        return out

    @property
    def triangles_rasterized(self) -> int:
        """Triangles that survived clipping and culling with a non-zero snapped area and a
        bounding box that meets the viewport (they reached the edge functions)."""
        return int(np.count_nonzero(np.asarray(self._drawn))) if self._drawn is not None else 0

    @property
    def triangles_covering(self) -> int:
        """Triangles covering at least one sample (before the depth test)."""
        return int(np.count_nonzero(self.fragments_per_triangle))

    @property
    def fragments(self) -> int:
        """Samples covered, summed over triangles, before the depth test."""
        return int(self.fragments_per_triangle.sum())



def rasterize(geo, camera, samples: int = 1, subpixel_bits: int = SUBPIXEL_BITS) -> dict:
    """Rasterize an :class:`~localmodel.visibility.EyeGeometry` as GL does (module docstring).

    Parameters
    ----------
    geo : EyeGeometry
        Its object-space positions and Mesa-rounded MVP matrices are what is drawn.
    camera : Camera
        Viewport ``width`` × ``height`` (``glViewport(0, 0, W, H)``, depth range [0, 1]).
    samples : int
        k: k×k samples per pixel (1: pixel centres, as GL without multisampling).
    subpixel_bits : int
        ``GL_SUBPIXEL_BITS``: window x/y are snapped to 2^-bits pixel.

    Returns
    -------
    dict with ``covered`` (the covered samples, compacted, in sample order: ``index``
    (UInt32, VisibilityBuffer sample order), ``prim`` (UInt32), ``b1``, ``b2`` (Float,
    perspective-correct barycentrics of corners 1 and 2), ``depth`` (Float, −z_eye),
    ``object`` (UInt32), ``front`` (Bool, GL's facing)), ``samples`` (the number of
    samples), ``per_sample`` (a function making the same fields for every sample, 0/False
    where nothing is covered, plus ``valid``) and ``stats`` (:class:`RasterStats`).
    """
    W, H, k = camera.width, camera.height, samples
    grid = _Grid(W, H, k, subpixel_bits)
    if (max(W, H) * k * 2.0 * (1 << subpixel_bits) * grid.s) ** 2 * 4 >= 2.0 ** 53:
        raise ValueError(f"image too large for exact edge functions ({W}x{H}, {k}x{k} samples, "
                         f"{subpixel_bits} subpixel bits)")
    inputs = geo.raster_inputs()
    vt = _vertex_stage(inputs, W, H)
    faces = inputs["faces"]
    dr.eval(vt)
    T = len(geo.faces)
    S = W * H * k * k

    # ---- Triangle setup: outcodes, clipping, facing, the small triangles' samples ----
    depth = _depth_buffer(S)
    corners = [faces[0], faces[1], faces[2]]

    def main_source(index):
        f = [dr.gather(jit.UInt32, fk, index) for fk in corners]
        xyz = tuple([dr.gather(jit.Float, vt[a], fi) for fi in f] for a in ("xw", "yw", "zw"))
        return xyz, index

    t = dr.arange(jit.UInt32, T)
    m = [dr.gather(jit.UInt32, vt["mask"], f) for f in corners]
    culled = (m[0] & m[1] & m[2]) != 0
    clip = ((m[0] | m[1] | m[2]) != 0) & ~culled
    (x, y, z), _ = main_source(t)
    st = _setup(x, y, z, grid)
    small = _small(st) & ~clip & ~culled
    records = _inline_depth(st, small, t, grid, depth)  # the small triangles' first pass
    rows = dr.select(clip | culled | small, 0, _counts(st))
    # per triangle, the object (bits 0-30) and GL's facing (bit 31): one gather in the resolve
    info = inputs["face_object"] | dr.select(st["front"], jit.UInt32(1 << 31), 0)
    drawn = small | (rows > 0)
    packed = jit.UInt64(rows) | (jit.UInt64(clip) << 32)
    dr.eval(packed, info, clip, rows, records, drawn)  # one kernel, with the small ones' first pass
    # one prefix sum: the lanes' offsets (low 32 bits) and the clipped count (high)
    packed_offset = dr.prefix_sum(packed)
    dr.eval(packed_offset)
    last = int(packed_offset[T - 1]) + int(packed[T - 1]) if T else 0
    n_lanes, n_clip = last & 0xFFFFFFFF, last >> 32
    packed = packed_offset

    sets, owners = [], []
    if n_lanes:
        owner, row = _rows(rows, jit.UInt32(packed & jit.UInt64(0xFFFFFFFF)), n_lanes)
        sets.append(_row_lanes(main_source, owner, row, grid))
        owners.append((owner, None))
    fan_prim = None

    # ---- Triangles through a plane of the view volume: the clipper's fan triangles ----
    if n_clip:
        idx = np.flatnonzero(np.asarray(clip))
        fidx = np.asarray(geo.faces[idx])
        cxy = np.asarray(vt["cxy"]).view(np.float32).reshape(-1, 2)   # (x, y) per vertex
        cc = np.concatenate([cxy, np.stack([np.asarray(vt[a]) for a in ("cz", "cw")], -1)], -1)[fidx]
        ww = np.stack([np.asarray(vt[a]) for a in ("xw", "yw", "zw")], -1)[fidx]
        oc = np.asarray(vt["mask"])[fidx]
        tri, parent = clip_triangles(cc, ww, oc, W, H)
        if len(tri):
            fan = [[to_jit(jit.Float, tri[:, c, a]) for c in range(3)] for a in range(3)]
            fan_prim = to_jit(jit.UInt32, idx[parent])

            def fan_source(index):
                xyz = tuple([dr.gather(jit.Float, fan[a][c], index) for c in range(3)] for a in range(3))
                return xyz, dr.gather(jit.UInt32, fan_prim, index)

            (fx, fy, fz), _ = fan_source(dr.arange(jit.UInt32, len(tri)))
            fst = _setup(fx, fy, fz, grid)
            fcount = _counts(fst)
            # facing of a clipped triangle: that of its pieces (they share its plane)
            fan_info = dr.gather(jit.UInt32, inputs["face_object"], fan_prim) | dr.select(fst["front"], jit.UInt32(1 << 31), 0)
            dr.scatter(info, fan_info, fan_prim, fst["ok"])
            dr.scatter(drawn, True, fan_prim, fcount > 0)
            dr.eval(fcount, info, drawn)
            fowner, frow, flanes = _lane_set(fcount)
            if flanes:
                sets.append(_row_lanes(fan_source, fowner, frow, grid))
                owners.append((fowner, fan_prim))

    # ---- Depth test: the rows; the small triangles' second pass ----
    first = _depth_test(depth, sets, grid, records)
    target = depth[0]

    # ---- Resolve: the covered samples, compacted, and their triangle's barycentrics ----
    index = dr.compress(target != jit.UInt64(_EMPTY))   # the covered samples, in sample order
    cov = _resolve(index, target, vt, inputs, info, grid)
    out = dict(covered=cov, samples=S, per_sample=lambda: _full_size(target, cov, S))
    stats = RasterStats(triangles_submitted=T, triangles_clipped=n_clip,
                        _sets=[(ow, fp, cv) for (ow, fp), cv in zip(owners, first)],
                        _small=_fragments(records["bits"]), _drawn=drawn, _depth=depth)
    out["stats"] = stats
    return out


def _resolve(index, target, vt, inputs, info, grid: _Grid) -> dict:
    """Per covered sample (``index``, VisibilityBuffer order): its triangle, the
    perspective-correct barycentrics (GL 2.1 eq. 3.9 in homogeneous form), −z_eye, object
    and facing (``info``: object | front << 31 per triangle). Evaluated arrays, one entry
    per covered sample."""
    if dr.width(index) == 0:
        return dict(index=index, prim=jit.UInt32(), b1=jit.Float(), b2=jit.Float(), depth=jit.Float(),
                    object=jit.UInt32(), front=jit.Bool())
    W, H, k = grid.width, grid.height, grid.k
    key = dr.gather(jit.UInt64, target, index)
    prim = jit.UInt32(key & jit.UInt64(0xFFFFFFFF))
    pix, sub = (index, 0) if k == 1 else (index // (k * k), index % (k * k))
    col, row = pix % W, pix // W
    if k == 1:
        xs = (jit.Float(col) + 0.5) * (2.0 / W) - 1.0
        ys = 1.0 - (jit.Float(row) + 0.5) * (2.0 / H)
    else:
        xs = (jit.Float(col) + (jit.Float(sub % k) + 0.5) * (1.0 / k)) * (2.0 / W) - 1.0
        ys = 1.0 - (jit.Float(row) + (jit.Float(sub // k) + 0.5) * (1.0 / k)) * (2.0 / H)
    v = []
    for fk in inputs["faces"]:
        fi = dr.gather(jit.UInt32, fk, prim)
        xy = dr.gather(jit.UInt64, vt["cxy"], fi)
        v.append([dr.reinterpret_array(jit.Float, jit.UInt32(xy & jit.UInt64(0xFFFFFFFF))),
                  dr.reinterpret_array(jit.Float, jit.UInt32(xy >> 32)), dr.gather(jit.Float, vt["cw"], fi)])
    e = []
    for i in range(3):
        a, b = v[(i + 1) % 3], v[(i + 2) % 3]
        # (a × b) · (x_ndc, y_ndc, 1) in the homogeneous (x, y, w) plane
        e.append((a[1] * b[2] - a[2] * b[1]) * xs + (a[2] * b[0] - a[0] * b[2]) * ys + (a[0] * b[1] - a[1] * b[0]))
    inv = 1.0 / (e[0] + e[1] + e[2])
    b1, b2 = e[1] * inv, e[2] * inv
    tri = dr.gather(jit.UInt32, info, prim)
    out = dict(index=index, prim=prim, b1=b1, b2=b2, depth=(1.0 - b1 - b2) * v[0][2] + b1 * v[1][2] + b2 * v[2][2],
               object=tri & 0x7FFFFFFF, front=(tri >> 31) != 0)
    dr.eval(out)
    return out


def _full_size(target, cov, S: int) -> dict:
    """The fields of every sample (VisibilityBuffer order) from the compacted ones: 0 (or
    False) where nothing is covered."""
    valid = target != jit.UInt64(_EMPTY)
    out = dict(valid=valid, prim=dr.zeros(jit.UInt32, S), b1=dr.zeros(jit.Float, S), b2=dr.zeros(jit.Float, S),
               depth=dr.zeros(jit.Float, S), object=dr.zeros(jit.UInt32, S), front=dr.zeros(jit.Bool, S))
    if dr.width(cov["index"]):
        for name in ("prim", "b1", "b2", "depth", "object", "front"):
            dr.scatter(out[name], cov[name], cov["index"])
    dr.eval(out)
    return out
