"""Triangle set-up (GL 2.1 §2.14.1 and §3.5; Mesa's llvmpipe ``lp_setup_tri.c``,
``lp_state_setup.c``): what coverage and depth need of each triangle, in llvmpipe's
fixed point.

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
- Depth plane (§3.5.1, eq. 3.10): window z is linear in window coordinates; llvmpipe's
  plane (``a₀ + x·∂z/∂x + y·∂z/∂y``, float32, in its order) is set up here and evaluated
  per sample by :mod:`localmodel.raster.depth`.

:func:`_setup` returns a :class:`TriangleSetup` (one Dr.Jit lane per triangle); it serves
the triangle kernel of :func:`localmodel.raster.rasterize` and, set up again from the
corners, the row lanes of :mod:`localmodel.raster.fragments`. :class:`_Grid` is the sample
grid and :func:`_sample_index` its mapping to the visibility buffer's sample order.

Frames and units: window coordinates (pixels, y up) in; snapped corners in 2^-bits pixel
(after moving the sample grid to integers); edge functions and samples in the grid's
scaled fixed point; boxes in sample units (columns and rows of the k×k grid, y up).
"""

from __future__ import annotations

from dataclasses import dataclass

from .._platform import dr, jit

__all__ = ["SUBPIXEL_BITS", "TriangleSetup"]

SUBPIXEL_BITS = 8
"""llvmpipe's ``GL_SUBPIXEL_BITS`` (``FIXED_ORDER`` in ``lp_rast.h``)."""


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


def _sample_index(c, g, grid: _Grid):
    """VisibilityBuffer sample index of GL sample column ``c`` and row ``g`` (y up)."""
    k, W, H = grid.k, grid.width, grid.height
    q = jit.UInt32(k * H - 1) - g                       # sample row from the top
    if k == 1:
        return q * W + c
    r, b = q // k, q % k
    i, a = c // k, c % k
    return (r * W + i) * (k * k) + b * k + a


def _snap(v, bits: int):
    """llvmpipe's ``subpixel_snap(v − ½)``: round to nearest even in 2^-bits pixel."""
    return jit.Int32(dr.round((v - 0.5) * float(1 << bits)))


@dataclass
class TriangleSetup:
    """Triangles set up for coverage and depth (GL 2.1 §3.5.1; llvmpipe's
    ``lp_setup_tri.c`` and ``lp_state_setup.c``): one Dr.Jit lane per triangle, made by
    :func:`_setup`.

    The corners are in llvmpipe's order, clockwise in y-up window coordinates (corners 0
    and 1 swapped where GL sees the triangle counter-clockwise): the order of ``edges``,
    ``X`` and ``Y``. Sample units are the columns and rows of the viewport's k×k sample
    grid (:class:`_Grid`), from its lower-left corner.
    """

    front: jit.Bool
    """GL's facing (eq. 2.6): counter-clockwise in window coordinates (y up), from the sign
    of the snapped signed area."""

    has_area: jit.Bool
    """The snapped signed area is not zero (a triangle of zero area draws nothing)."""

    x0: jit.Int32
    """First column of the bounding box of candidate samples (sample units, at least 0)."""

    y0: jit.Int32
    """First row of the box (sample units, y up, at least 0)."""

    nx: jit.Int32
    """Columns of the box, clamped to the viewport (0 or less: no candidate sample)."""

    ny: jit.Int32
    """Rows of the box, clamped to the viewport (0 or less: no candidate sample)."""

    edges: list
    """The three edge functions, ``(c, dcdx, dcdy)`` each (Float64 holding exact integers
    of the grid's fixed point): the sample at (Sx, Sy) (:meth:`_Grid.sample_fixed`) is
    inside edge i where ``c + dcdy·Sy − dcdx·Sx > 0``; the fill rule (a sample on a left or
    bottom edge is inside) is folded into ``c``."""

    depth_plane: tuple
    """llvmpipe's depth plane ``(a0, dzdx, dzdy)`` (Float, float32 in its order): window z
    at a sample is ``fma(dzdy, y, fma(dzdx, x, a0))`` with (x, y) its window position less
    ½ (:meth:`_Grid.sample_pixel`), before the clamp to [0, 1]."""

    X: list
    """The corners' snapped window x (three Int32: ``rint((x_w − ½)·2^bits)``, 2^-bits pixel)."""

    Y: list
    """The corners' snapped window y (three Int32, likewise)."""


def _setup(x, y, z, grid: _Grid):
    """Setup of triangles with window corners ``x, y, z`` (3 lists of Float each).

    Returns a :class:`TriangleSetup`: facing, non-zero area, the bounding box of candidate
    samples (sample units, clamped to the viewport), the three edge functions (exact
    integers) and llvmpipe's depth plane.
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
    edges = []
    for i in range(3):
        j = (i + 1) % 3
        dcdx = Yd[i] - Yd[j]
        dcdy = Xd[i] - Xd[j]
        c = dcdx * Xd[i] - dcdy * Yd[i]
        take = (dcdx < 0.0) | ((dcdx == 0.0) & (dcdy > 0.0))
        edges.append((dr.select(take, c + 1.0, c), dcdx, dcdy))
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
    return TriangleSetup(front=front, has_area=ok, x0=x0, y0=y0, nx=x1 - x0 + 1, ny=y1 - y0 + 1, edges=edges,
                         depth_plane=(a0, dzdx, dzdy), X=Xi, Y=Yi)


def _counts(st: TriangleSetup):
    """Rows of candidate samples of each triangle (UInt32): its bounding box's, 0 for none."""
    n = dr.select(st.has_area & (st.nx > 0) & (st.ny > 0), st.ny, 0)
    return jit.UInt32(n)


def _small(st: TriangleSetup):
    """Triangles whose bounding box holds at most 2×2 samples (and at least one): their
    samples are tested in the setup kernel itself (:func:`localmodel.raster.depth._inline_depth`)."""
    return st.has_area & (st.nx > 0) & (st.ny > 0) & (st.nx <= 2) & (st.ny <= 2)


def _local_edges(st: TriangleSetup, x0, y0, grid: _Grid):
    """The edge functions of small triangles in int32, relative to the box's first sample
    (X0, Y0): E_i = e0_i − dcdx_i·ΔX + dcdy_i·ΔY with e0_i = dcdx_i·(x_i − X0) −
    dcdy_i·(y_i − Y0) + [fill rule]. The corners of a box of 2×2 samples lie within a few
    pixels of it, so every product stays far below 2^31: the same integers as the float64
    ones of :func:`_setup`, cheaper."""
    X, Y = st.X, st.Y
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
