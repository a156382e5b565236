"""Fragment enumeration: the covered samples of the triangles whose bounding box holds more
than 2×2 samples, one Dr.Jit lane per (triangle, row of its box) (GL 2.1 §3.5.1).

An exclusive prefix sum of the triangles' row counts gives each triangle its first lane;
:func:`_rows` finds every lane's triangle by a binary search or a prefix maximum over the
segment heads, whichever is less work; :func:`_row_lanes` sets the triangle up again
(:func:`localmodel.raster.triangles._setup`) and solves the row's covered columns exactly
from its three edge functions. The depth test of those columns is
:func:`localmodel.raster.depth._row_depth`. Work is triangles + rows + covered samples, so
0.3-pixel triangles and screen-filling ones are both cheap.

Frames and units: sample units (columns and rows of the k×k sample grid, y up); edge
functions in the grid's fixed point (exact integers in float64).
"""

from __future__ import annotations

from typing import Callable

from .._platform import dr, jit
from .capacity import padded
from .triangles import _Grid, _setup

__all__: list[str] = []


def _rows(count, offset, total: int, live=None):
    """One lane per (triangle, row of its bounding box): ``count`` is each raster
    triangle's number of rows and ``offset`` its exclusive prefix sum (UInt32, evaluated),
    ``total`` their sum, or, with ``live`` (UInt32 of width 1 on the device: that sum), the
    lanes to launch (a :class:`~localmodel.raster.capacity.Capacity`). Returns ``(owner,
    row, active)``: the triangle and the row (from the box's first) of every lane: the last
    triangle whose offset is at most the lane's, found by a binary search when there are
    few lanes, else by a prefix maximum over the segment heads (work lanes·log(triangles)
    against triangles + lanes); ``active`` (Bool, or None without ``live``): the lane is
    one of the ``live`` first, a real (triangle, row)."""
    R = dr.width(count)
    j = dr.arange(jit.UInt32, total)
    if total * max(R.bit_length(), 1) < 4 * (R + total):
        # the predicate is evaluated on [0, R] inclusive: index R is past the offsets (False)
        owner = dr.binary_search(0, R, lambda i: (i < R) & (dr.gather(jit.UInt32, offset, i, i < R) <= j)) - 1
    else:
        heads = dr.zeros(jit.UInt32, total)
        # a segment that starts past the lanes (a capacity too small) has no head
        dr.scatter(heads, dr.arange(jit.UInt32, R), offset, (count > 0) & (offset < total))
        owner = dr.prefix_reduce(dr.ReduceOp.Max, heads, exclusive=False)
    row = j - dr.gather(jit.UInt32, offset, owner)
    return owner, row, None if live is None else j < live


def _lane_set(count, capacity: int | None = None):
    """Lanes of raster triangles with ``count`` rows each: ``(owner, row, total, active,
    lanes)``: ``total`` the rows' sum (UInt32 of width 1 on the device, evaluated),
    ``lanes`` the lanes launched: ``capacity``, or without one the total read on the host
    (a synchronisation) with a margin (:func:`localmodel.raster.capacity.padded`);
    ``active`` the lanes that are rows."""
    offset = dr.prefix_sum(count)
    last = jit.UInt32(dr.width(count) - 1)
    total = dr.gather(jit.UInt32, offset, last) + dr.gather(jit.UInt32, count, last)
    dr.eval(total)
    lanes = capacity if capacity is not None else padded(int(total[0]))
    owner, row, active = _rows(count, offset, lanes, live=total)
    return owner, row, total, active, lanes


def _row_lanes(source: Callable, owner, row, grid: _Grid, active=None) -> dict:
    """Set up every (triangle, row) lane: the row's covered columns, exactly.

    The triangle is set up again from its corners; in its row (sample units, GL frame),
    edge i is E_i(c) = P_i − Q_i·c at column c (exact integers in float64), so the columns
    it allows are c < P_i/Q_i (Q_i > 0), c > P_i/Q_i (Q_i < 0), or all or none (Q_i = 0):
    the quotient is rounded in float64, then moved by at most one column each way by exact
    tests, so the interval is exactly the samples whose three edge functions are positive
    (GL 2.1 §3.5.1, with the fill rule in the constants). Returns, per lane, ``first``
    (UInt32 column), ``n`` (UInt32, covered columns; 0 where not ``active``), ``g`` (UInt32
    row), ``prim``, the depth plane ``a0, dzdx, dzdy`` (Float) and GL's facing ``front``.
    """
    (x, y, z), prim = source(owner)
    st = _setup(x, y, z, grid)
    g = jit.UInt32(st.y0) + row                         # sample row, GL frame (y up)
    u, v = grid.column_affine()                         # sample_fixed(c) = u·c + v
    Sy = jit.Float64(g) * u + v
    lo = jit.Float64(st.x0)
    hi = jit.Float64(st.x0 + st.nx - 1)
    for c, dcdx, dcdy in st.edges:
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
    if active is not None:                              # a lane past the live ones
        n = dr.select(active, n, 0.0)
    a0, dzdx, dzdy = st.depth_plane
    return dict(first=jit.UInt32(dr.maximum(lo, 0.0)), n=jit.UInt32(n), g=g, prim=prim, a0=a0, dzdx=dzdx, dzdy=dzdy,
                front=st.front)
