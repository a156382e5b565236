"""The whole rasterization pass, :func:`rasterize`, and its work, :class:`RasterStats`.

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

The stages are :mod:`~localmodel.raster.vertex`, :mod:`~localmodel.raster.clip`,
:mod:`~localmodel.raster.triangles`, :mod:`~localmodel.raster.fragments` and
:mod:`~localmodel.raster.depth`; here they are put in order, and the covered samples
resolved (:func:`_resolve`):

- Barycentrics (§3.5.1, eq. 3.9, perspective-correct): from the triangle's clip-space
  x, y, w (homogeneous 2D: b_i ∝ (v_j × v_k)·(x_ndc, y_ndc, 1)), valid inside clipped
  pieces too; eye depth −z_eye = Σ b_i w_i.

Frames and units: the output is per covered sample, in
:class:`~localmodel.visibility.VisibilityBuffer` order; barycentrics unitless
(perspective-correct), depth −z_eye in scene units.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from .._platform import dr, jit, to_jit
from .capacity import Capacity, padded
from .clip import clip_triangles
from .depth import _EMPTY, COARSE_LANES, _depth_buffer, _depth_test, _fragments, _inline_depth
from .fragments import _lane_set, _row_lanes, _rows
from .triangles import SUBPIXEL_BITS, _counts, _Grid, _setup, _small
from .vertex import _vertex_stage

__all__ = ["RasterStats", "rasterize"]


@dataclass(eq=False)
class RasterStats:
    """Work of one rasterization pass (for counting work per configuration).

    Attributes
    ----------
    triangles_submitted : int
        Triangles drawn (all objects).
    triangles_clipped : int
        Triangles that crossed a plane of the view volume and went through the clipper.
    capacity : Capacity
        The lanes the pass launched where a count is data
        (:mod:`~localmodel.raster.capacity`).
    counted : bool
        The pass read its counts on the host as it went (no capacities were given: the
        first frame of a structure, or a re-run).
    coarse_depth : bool
        The rows were depth-tested front faces first, then back faces against a coarse
        depth buffer (:func:`localmodel.raster.depth._depth_test`; where the row lanes are
        many, :data:`localmodel.raster.depth.COARSE_LANES`).
    reruns : int
        Passes of this frame rasterized again because a count exceeded its capacity (0, or
        1: the first pass's work is thrown away and the second counts exactly).
    counts : dict
        The pass's data-dependent counts (``lanes``, ``fan_lanes``, ``covered``,
        ``clipped``: ints), what a capacity must hold.

    The other counts (properties) are computed on first use, on the host, from per-
    triangle and per-lane counters the first pass kept.
    """

    triangles_submitted: int
    triangles_clipped: int
    _sets: list = field(default_factory=list, repr=False)
    _small: object = field(default=None, repr=False)
    _drawn: object = field(default=None, repr=False)
    _depth: object = field(default=None, repr=False)     # keeps the depth buffer's memory
    capacity: Capacity | None = None
    counted: bool = True
    coarse_depth: bool = False
    reruns: int = 0
    counts: dict = field(default_factory=dict)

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


def rasterize(geo, camera, samples: int = 1, subpixel_bits: int = SUBPIXEL_BITS,
              capacity: Capacity | None = None, coarse_depth: bool | None = None) -> dict:
    """Rasterize an :class:`~localmodel.visibility.EyeGeometry` as GL does (:mod:`localmodel.raster`).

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
    capacity : Capacity, optional
        Launch that many lanes where a count is data, and read no count on the host
        (:mod:`~localmodel.raster.capacity`; with ``capacity.clipped``, the triangle counts
        are read once, to clip); the counts stay on the device for the frame's end to
        compare (:func:`localmodel.raster.capacity.overflowed`). None: read each count when
        it is needed (three host synchronisations) and launch it with a margin
        (:func:`~localmodel.raster.capacity.padded`). Both launch the same kernels.
    coarse_depth : bool, optional
        Depth-test the rows front faces first, then back faces against a coarse depth
        buffer (the same result, less work where back faces cover the screen). None: where
        the row lanes are many (:data:`localmodel.raster.depth.COARSE_LANES`).

    Returns
    -------
    dict with ``covered`` (the covered samples, compacted, in sample order, one per lane:
    ``index`` (UInt32, VisibilityBuffer sample order), ``prim`` (UInt32), ``b1``, ``b2``
    (Float, perspective-correct barycentrics of corners 1 and 2), ``depth`` (Float,
    −z_eye), ``object`` (UInt32), ``front`` (Bool, GL's facing), and ``live`` (UInt32 of
    width 1: how many lanes are covered samples; the lanes past it are padding, index 0)),
    ``samples`` (the number of samples), ``per_sample`` (a function making the same fields
    for every sample, 0/False where nothing is covered, plus ``valid``), ``counts``
    (``lanes``, ``fan_lanes``, ``covered``, ``clipped``: ints where read, else UInt32 of
    width 1 on the device) and ``stats`` (:class:`RasterStats`).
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
    info = inputs["face_object"] | dr.select(st.front, jit.UInt32(1 << 31), 0)
    drawn = small | (rows > 0)
    packed = jit.UInt64(rows) | (jit.UInt64(clip) << 32)
    dr.eval(packed, info, clip, rows, records, drawn)  # one kernel, with the small ones' first pass
    # one prefix sum: the lanes' offsets (low 32 bits) and the clipped count (high)
    packed_offset = dr.prefix_sum(packed)
    offset = jit.UInt32(packed_offset & jit.UInt64(0xFFFFFFFF))
    if T:
        tail = jit.UInt32(T - 1)
        last = dr.gather(jit.UInt64, packed_offset, tail) + dr.gather(jit.UInt64, packed, tail)
        needed, clipped = jit.UInt32(last & jit.UInt64(0xFFFFFFFF)), jit.UInt32(last >> 32)
    else:
        needed = clipped = dr.opaque(jit.UInt32, 0, 1)
    dr.eval(needed, clipped)                            # the counts, on the device
    counts = dict(lanes=needed, clipped=clipped, fan_lanes=0)
    if capacity is None or capacity.clipped:            # read them (a synchronisation): to count, to clip
        counts.update(lanes=int(needed[0]), clipped=int(clipped[0]))
        n_clip = counts["clipped"]
        fits = capacity is not None and counts["lanes"] <= capacity.lanes
        lanes = capacity.lanes if fits else padded(counts["lanes"])
    else:
        n_clip = 0                                      # assumed; checked at the frame's end
        lanes = capacity.lanes
    launched = dict(lanes=lanes, fan_lanes=capacity.fan_lanes if capacity is not None else padded(0))

    sets, owners = [], []
    if T:
        owner, row, active = _rows(rows, offset, lanes, live=needed)
        sets.append(_row_lanes(main_source, owner, row, grid, active))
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
            fan_info = dr.gather(jit.UInt32, inputs["face_object"], fan_prim) | dr.select(fst.front, jit.UInt32(1 << 31), 0)
            dr.scatter(info, fan_info, fan_prim, fst.has_area)
            dr.scatter(drawn, True, fan_prim, fcount > 0)
            dr.eval(fcount, info, drawn)
            fowner, frow, ftotal, factive, launched["fan_lanes"] = _lane_set(
                fcount, capacity.fan_lanes if capacity is not None else None)
            counts["fan_lanes"] = ftotal if capacity is not None else int(ftotal[0])
            sets.append(_row_lanes(fan_source, fowner, frow, grid, factive))
            owners.append((fowner, fan_prim))

    # ---- Depth test: the rows; the small triangles' second pass ----
    coarse = coarse_depth if coarse_depth is not None else (
        (launched["lanes"] + (launched["fan_lanes"] if n_clip else 0)) * COARSE_LANES >= S)
    first = _depth_test(depth, sets, grid, records, coarse=coarse)
    target = depth[0]

    # ---- Resolve: the covered samples, compacted, and their triangle's barycentrics ----
    index, live, launched["covered"] = _compact(target, capacity.covered if capacity is not None else None)
    counts["covered"] = live if capacity is not None else int(live[0])
    cov = _resolve(index, live, target, vt, inputs, info, grid)
    out = dict(covered=cov, samples=S, per_sample=lambda: _full_size(target, cov, S), counts=counts)
    launched = Capacity(**launched, clipped=n_clip > 0 or (capacity is not None and capacity.clipped))
    read = all(isinstance(v, int) for v in counts.values())
    stats = RasterStats(triangles_submitted=T, triangles_clipped=n_clip,
                        _sets=[(ow, fp, cv) for (ow, fp), cv in zip(owners, first)],
                        _small=_fragments(records["bits"]), _drawn=drawn, _depth=depth, capacity=launched,
                        counted=capacity is None, coarse_depth=coarse, counts=counts if read else {})
    out["stats"] = stats
    return out


def _compact(target, capacity: int | None = None):
    """The covered samples (stored key not the cleared one) in sample order, one lane each:
    an exclusive prefix sum of the coverage gives each its lane. Launches ``capacity``
    lanes, or without one reads the count on the host (a synchronisation) and launches it
    with a margin (:func:`~localmodel.raster.capacity.padded`); samples past the lanes are
    dropped (the count, on the device, says so at the frame's end). Returns ``(index, live,
    lanes)``: UInt32 of width ``lanes`` (0 in the lanes past the count), the count (UInt32
    of width 1, evaluated) and the lanes."""
    S = dr.width(target)
    covered = jit.UInt32(target != jit.UInt64(_EMPTY))
    lane = dr.prefix_sum(covered)
    tail = jit.UInt32(S - 1)
    live = dr.gather(jit.UInt32, lane, tail) + dr.gather(jit.UInt32, covered, tail)
    dr.eval(live)
    lanes = capacity if capacity is not None else padded(int(live[0]))
    index = dr.zeros(jit.UInt32, lanes)
    dr.scatter(index, dr.arange(jit.UInt32, S), lane, (covered != 0) & (lane < lanes))
    return index, live, lanes


def _resolve(index, live, target, vt, inputs, info, grid: _Grid) -> dict:
    """Per covered sample (``index``, VisibilityBuffer order): its triangle, the
    perspective-correct barycentrics (GL 2.1 eq. 3.9 in homogeneous form), −z_eye, object
    and facing (``info``: object | front << 31 per triangle). Evaluated arrays, one entry
    per lane, and ``live`` (UInt32 of width 1: the covered samples); the lanes past
    ``live`` read nothing (their fields are those of triangle 0)."""
    if dr.width(index) == 0:
        return dict(index=index, prim=jit.UInt32(), b1=jit.Float(), b2=jit.Float(), depth=jit.Float(),
                    object=jit.UInt32(), front=jit.Bool(), live=live)
    W, H, k = grid.width, grid.height, grid.k
    active = dr.arange(jit.UInt32, dr.width(index)) < live
    key = dr.gather(jit.UInt64, target, index, active)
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
               object=tri & 0x7FFFFFFF, front=(tri >> 31) != 0, live=live)
    dr.eval(out)
    return out


def _full_size(target, cov, S: int) -> dict:
    """The fields of every sample (VisibilityBuffer order) from the compacted ones: 0 (or
    False) where nothing is covered."""
    valid = target != jit.UInt64(_EMPTY)
    out = dict(valid=valid, prim=dr.zeros(jit.UInt32, S), b1=dr.zeros(jit.Float, S), b2=dr.zeros(jit.Float, S),
               depth=dr.zeros(jit.Float, S), object=dr.zeros(jit.UInt32, S), front=dr.zeros(jit.Bool, S))
    if dr.width(cov["index"]):
        active = dr.arange(jit.UInt32, dr.width(cov["index"])) < cov["live"]
        for name in ("prim", "b1", "b2", "depth", "object", "front"):
            dr.scatter(out[name], cov[name], cov["index"], active)
    dr.eval(out)
    return out
