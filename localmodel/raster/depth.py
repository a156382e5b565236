"""Depth: the depth keys, the depth buffer, and GL's depth test and writes (GL 2.1 §3.5.1
eq. 3.10, §4.1.5; llvmpipe ``lp_bld_interp.c`` and its Z32_UNORM buffer).

Window z is linear in window coordinates, interpolated with llvmpipe's plane
(``a₀ + x·∂z/∂x + y·∂z/∂y``, float32, in its order; set up by
:mod:`localmodel.raster.triangles`), clamped to [0, 1] and quantised as a
``GL_DEPTH_COMPONENT32`` buffer stores it (``trunc(z·2³¹)``); the test is LESS against a
buffer cleared to 1, so the nearest fragment wins and, at equal stored depth, the first
drawn: the lower triangle index (objects in order, faces in order), through a 64-bit key
depth << 32 | triangle whose minimum per sample is kept (:func:`_key`, :func:`_depth_write`).

The depth test needs no atomic per fragment: each fragment reads the key stored at its
sample, from the memory the kernel writes, and only a fragment in front of it writes, with
an atomic minimum (exact whatever the order: :func:`_depth_write`). The small triangles
(a box of at most 2×2 samples) are tested in their set-up kernel with plain stores
(:func:`_inline_depth`) and get an atomic pass from their records after every first-pass
write (:func:`_inline_exact`); the rows of :mod:`localmodel.raster.fragments` are tested
in one pass of atomic writes (:func:`_row_depth`); :func:`_depth_test` orders the passes.

Frames and units: samples in :class:`~localmodel.visibility.VisibilityBuffer` order (rows
from the top: :func:`localmodel.raster.triangles._sample_index`); window z in [0, 1],
stored as ``trunc(z·2³¹)``; a key is that depth << 32 | the triangle's index.
"""

from __future__ import annotations

import numpy as np

from .._platform import dr, jit
from .triangles import TriangleSetup, _Grid, _local_edges, _sample_index

__all__: list[str] = []

_EMPTY = np.uint64(0xFFFFFFFFFFFFFFFF)
"""The depth key of a sample nothing covers (the cleared depth buffer)."""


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


def _depth_buffer(size: int):
    """A depth buffer of ``size`` keys, cleared (to ``_EMPTY``, GL's cleared depth 1.0), as
    two Dr.Jit arrays mapping the same 64-byte aligned host memory: one to read, one to
    write. Dr.Jit would otherwise copy an array that a kernel both reads and writes."""
    raw = np.empty(size + 8, np.uint64)
    off = (-raw.ctypes.data % 64) // 8
    buf = raw[off:off + size]
    buf.fill(_EMPTY)
    return jit.UInt64(buf), jit.UInt64(buf)


def _inline_depth(st: TriangleSetup, small, prim, grid: _Grid, depth):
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
    a0, dzdx, dzdy = st.depth_plane
    prim64 = jit.UInt64(prim)
    nx, ny = jit.UInt32(st.nx), jit.UInt32(st.ny)
    x0, y0 = jit.UInt32(dr.maximum(st.x0, 0)), jit.UInt32(dr.maximum(st.y0, 0))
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
            for cc, dcdx, dcdy in st.edges:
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


COARSE_CELL = 16
"""Pixels per cell of the coarse depth test (:func:`_coarse_max`): consecutive pixels of
the visibility buffer's order, with all their samples."""

COARSE_LANES = 16
"""The coarse depth test runs where the row lanes are at least one per this many samples
(big triangles: their back faces cover much of the screen); elsewhere its coarse buffer
and second pass cost more than it skips (measured: docs/performance.md)."""


def _row_depth(lanes: dict, grid: _Grid, depth, pick=None, coarse=None):
    """The depth test of the covered samples of every lane (of the lanes ``pick``ed).

    Visits the lane's columns in a loop; at each, the window depth is llvmpipe's plane
    ``fma(dz/dy, y, fma(dz/dx, x, a0))``, clamped to [0, 1] and stored as Z32_UNORM does
    (``trunc(z·2^31)``); the fragment passes if z < 1 (LESS against the cleared 1.0), and
    its key (depth << 32 | triangle) goes into the depth buffer where it is lower than the
    key there (:func:`_depth_write`). With ``coarse`` (the cells' largest stored keys,
    :func:`_coarse_max`), the columns are taken cell by cell and a cell's columns are
    skipped when every fragment there is covered (z < 1) and its lowest key is above the
    cell's largest stored key: none of them can pass, whatever the order. The key is
    monotonic along a row (every step of the plane is a rounding of a monotonic function of
    the column), so its lowest over the columns is at one of their ends. Returns per lane
    ``(covered, written)``: fragments (the skipped ones too), and writes.
    """
    first, n, g = lanes["first"], lanes["n"], lanes["g"]
    if pick is not None:
        n = dr.select(pick, n, 0)
    a0, dzdx, dzdy = lanes["a0"], lanes["dzdx"], lanes["dzdy"]
    yp = grid.sample_pixel(g)
    prim64 = jit.UInt64(lanes["prim"])
    base = _sample_index(jit.UInt32(0), g, grid) if grid.k == 1 else None
    end = first + n

    def depth_at(c):
        return dr.clip(dr.fma(dzdy, yp, dr.fma(dzdx, grid.sample_pixel(c), a0)), 0.0, 1.0)   # llvmpipe's order

    def sample_at(c):
        return base + c if base is not None else _sample_index(c, g, grid)

    def fragments(start, stop, covered, lowered):
        def cond(c, covered, lowered):
            return c < stop

        def body(c, covered, lowered):
            zf = depth_at(c)
            inside = zf < 1.0                           # LESS against the cleared 1.0
            lower = _depth_write(depth, _key(zf, prim64), sample_at(c), inside)
            return c + 1, covered + jit.UInt32(inside), lowered + jit.UInt32(lower)

        return dr.while_loop((start, covered, lowered), cond, body)

    zero = dr.zeros(jit.UInt32, dr.width(first))
    if coarse is None:
        _, covered, lowered = fragments(first, end, zero, zero)
        return covered, lowered

    k, B = grid.k, COARSE_CELL

    def cond(c, covered, lowered):
        return c < end

    def body(c, covered, lowered):
        pixel = sample_at(c) // (k * k)                  # VisibilityBuffer pixel order
        stop = dr.minimum(end, (c // k + (B - pixel % B)) * k)   # the cell's last column + 1
        z0, z1 = depth_at(c), depth_at(stop - 1)
        lowest = dr.minimum(_key(z0, prim64), _key(z1, prim64))
        skip = (dr.maximum(z0, z1) < 1.0) & (lowest > dr.gather(jit.UInt64, coarse, pixel // B))
        _, covered, lowered = fragments(c, dr.select(skip, c, stop), covered, lowered)
        return stop, covered + dr.select(skip, stop - c, 0), lowered

    _, covered, lowered = dr.while_loop((first, zero, zero), cond, body)
    return covered, lowered


def _coarse_max(target, grid: _Grid):
    """The coarse depth buffer: per cell of :data:`COARSE_CELL` consecutive pixels (in
    VisibilityBuffer order, with all their samples), the largest key stored there (UInt64).
    A fragment of the cell with a higher key fails the test against every stored key of
    the cell, now and after (stored keys only decrease)."""
    return dr.block_reduce(dr.ReduceOp.Max, target, COARSE_CELL * grid.k ** 2)   # the last cell may be partial


def _depth_test(depth, sets, grid: _Grid, small: dict, coarse: bool = False):
    """GL's depth test, exactly: LESS, and at equal depth the first drawn (the lower
    triangle index) wins. The lanes' rows are tested in one pass of atomic writes
    (:func:`_row_depth`); the small triangles, whose first pass (plain stores) ran in their
    setup kernel (:func:`_inline_depth`), get their atomic pass from their records
    (:func:`_inline_exact`), after every first-pass write. With ``coarse``, the rows of
    front-facing triangles go first, then the coarse depth buffer of what they and the
    small triangles stored (:func:`_coarse_max`) lets the rows of back-facing ones skip
    the cells they cannot pass. Returns, per set, the lanes' fragment counts."""
    dr.eval(sets)                                       # set the lanes up once
    if not coarse:
        covered = [_row_depth(lanes, grid, depth)[0] for lanes in sets]
        dr.eval(covered, _inline_exact(small, grid, depth))
        return covered
    front = [_row_depth(lanes, grid, depth, pick=lanes["front"])[0] for lanes in sets]
    dr.eval(front, _inline_exact(small, grid, depth))
    cmax = _coarse_max(depth[0], grid)
    dr.eval(cmax)
    back = [_row_depth(lanes, grid, depth, pick=~lanes["front"], coarse=cmax)[0] for lanes in sets]
    covered = [a + b for a, b in zip(front, back)]
    dr.eval(covered)
    return covered
