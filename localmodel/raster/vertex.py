"""Vertex processing (GL 2.1 §2.11-2.12; Mesa ``ffvertex_prog.c`` and gallium ``draw``).

- Clip coordinates: ``c = (P·M) p`` with ``P`` the projection and ``M`` the object's
  modelview, both rounded to float32 as ``glLoadMatrixd`` stores them, their product formed
  in float32 in Mesa's order (``m_matrix.c: matmul4``), and the object-space position
  ``p`` (float32, w = 1) transformed as the fixed-function vertex program does it:
  ``((x·c₀ + y·c₁) + z·c₂) + c₃``, column by column, every product and sum rounded.
- Clip outcodes (§2.12, eq. 2.13 with GL's −w ≤ x, y, z ≤ w): six bits per vertex, which
  decide the triangles drawn whole, dropped or clipped (:mod:`localmodel.raster.clip`).
- Perspective divide and viewport transform (§2.11.1, eq. 2.12, ``glViewport(0, 0, W, H)``,
  depth range [0, 1]): ``x_w = (x_c·(1/w_c))·(W/2) + W/2`` with the last multiply-add
  fused, as gallium's ``draw_llvm`` emits it (``1/w`` a correctly rounded division).

:func:`mvp_float32` is host state (numpy, once per object, as Mesa computes it);
:func:`_vertex_stage` is the Dr.Jit kernel, one lane per vertex.

Frames and units: object space (scene units, float32, w = 1) → clip coordinates
(homogeneous) → window coordinates (pixels, y up from the viewport's lower-left corner;
depth in [0, 1]).
"""

from __future__ import annotations

import numpy as np

from .._platform import dr, jit

__all__ = ["mvp_float32"]

f32 = np.float32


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
