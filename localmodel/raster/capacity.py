"""Capacities: how many lanes a frame launches where the count is only known on the device.

Three counts of a rasterization pass are data: the (triangle, row) lanes of
:mod:`~localmodel.raster.fragments`, the lanes of the clipper's fan triangles, and the
covered samples that the resolve and shading run on. Reading one on the host waits for
both worker threads and leaves them idle while the next kernels are traced. A frame
launched with a :class:`Capacity` reads none of them: it launches that many lanes (the
lanes beyond the count do nothing and write nothing), keeps the counts on the device, and
its end reads them once (:func:`overflowed`); a count over its capacity makes the caller
rasterize again, counting, and the capacities grow (:func:`remember`). The clipper runs on
the host (:func:`localmodel.raster.clip.clip_triangles`), so a frame of a structure whose
last frame had clipped triangles still reads the triangle counts once.

Capacities come from the previous frame of the same structure (:func:`structure_key`: the
triangle and vertex counts, objects, viewport and samples, not the camera's pose), with a
margin, and are kept while they fit and are not more than twice the need.

Units: lanes (one per Dr.Jit lane; samples for ``covered``).
"""

from __future__ import annotations

import threading
from collections import OrderedDict
from dataclasses import dataclass

__all__ = ["Capacity", "structure_key", "capacity_of", "padded", "remember", "keep", "overflowed", "count_rerun", "reruns", "forget"]


@dataclass(frozen=True)
class Capacity:
    """Lanes to launch for each count of a frame (see the module docstring)."""

    lanes: int
    """(Triangle, row) lanes of the triangles not tested in their set-up kernel."""

    fan_lanes: int
    """(Triangle, row) lanes of the clipper's fan triangles."""

    covered: int
    """Covered samples (the compacted samples resolved and shaded)."""

    clipped: bool
    """The last frame had clipped triangles: read the triangle counts and clip on the host."""


KEEP = 16
"""Structures whose capacities are kept (most recently used last)."""

_KEPT: OrderedDict[tuple, Capacity] = OrderedDict()
_RERUNS = [0]
_LOCK = threading.Lock()


def structure_key(geo, camera, samples: int, subpixel_bits: int) -> tuple:
    """What fixes a frame's arrays but not its counts: triangles, vertices, objects, viewport,
    samples and subpixel bits (a camera or object moving keeps it)."""
    return (len(geo.faces), len(geo.positions), len(geo.mvp), camera.width, camera.height, samples, subpixel_bits)


def capacity_of(key: tuple) -> Capacity | None:
    """The capacities for a frame of structure ``key``, or None before its first frame."""
    with _LOCK:
        cap = _KEPT.get(key)
        if cap is not None:
            _KEPT.move_to_end(key)
        return cap


def padded(n: int) -> int:
    """A count with a margin: 1/64 more, rounded up to a multiple of 256 (at least 256)."""
    return max(256, -(-(n + n // 64) // 256) * 256)


def remember(key: tuple, counts: dict, used: Capacity | None = None) -> Capacity:
    """Keep the capacities for the next frame of ``key`` from this frame's ``counts``
    (``lanes``, ``fan_lanes``, ``covered``, ``clipped``: ints): the ones ``used`` while
    every count fits and none is under half its capacity (so a recorded shading frame stays
    valid), else the counts with a margin. Returns what is kept."""
    fits = used is not None and not overflowed(used, counts) and all(
        counts[k] * 2 >= getattr(used, k) or getattr(used, k) <= 256 for k in ("lanes", "fan_lanes", "covered"))
    cap = used if fits else Capacity(lanes=padded(counts["lanes"]), fan_lanes=padded(counts["fan_lanes"]),
                                     covered=padded(counts["covered"]), clipped=counts["clipped"] > 0)
    return keep(key, cap)


def keep(key: tuple, cap: Capacity) -> Capacity:
    """Launch the next frame of structure ``key`` with ``cap`` (for a caller that knows its
    counts, and for tests). Returns ``cap``."""
    with _LOCK:
        _KEPT[key] = cap
        _KEPT.move_to_end(key)
        while len(_KEPT) > KEEP:
            _KEPT.popitem(last=False)
    return cap


def overflowed(cap: Capacity, counts: dict) -> bool:
    """Whether a frame launched with ``cap`` lost work: a count over its capacity, or
    clipped triangles in a frame that assumed none."""
    return (counts["lanes"] > cap.lanes or counts["fan_lanes"] > cap.fan_lanes or counts["covered"] > cap.covered
            or (counts["clipped"] > 0 and not cap.clipped))


def count_rerun() -> None:
    """Count one frame rasterized again after an overflow."""
    with _LOCK:
        _RERUNS[0] += 1


def reruns() -> int:
    """Frames rasterized again after an overflow, since the process started."""
    return _RERUNS[0]


def forget() -> None:
    """Drop every kept capacity (the next frame of each structure counts again)."""
    with _LOCK:
        _KEPT.clear()
