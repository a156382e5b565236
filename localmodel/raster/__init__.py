"""Visibility by OpenGL 2.1's own rasterization rules (chapter 3), in Dr.Jit.

GL leaves the precision of some steps to the implementation; where it does, this package
does what Mesa's llvmpipe (22.3, the conformance oracle) does, operation for operation in
float32, so that coverage and triangle ownership agree with it sample for sample. The
pipeline, per frame, one module per stage (each imports only the ones above it):

- :mod:`~localmodel.raster.vertex`: vertex processing (GL 2.1 §2.11-2.12): clip
  coordinates from Mesa's float32 MVP (:func:`mvp_float32`), the clip outcodes, the
  perspective divide and the viewport transform;
- :mod:`~localmodel.raster.clip`: the triangles that cross a plane of the view volume,
  clipped as gallium's clipper does (§2.12, :func:`clip_triangles`);
- :mod:`~localmodel.raster.triangles`: triangle set-up (§2.14.1 eq. 2.6, §3.5.1): snapping
  to ``GL_SUBPIXEL_BITS``, facing, the integer edge functions and fill rule, the bounding
  box of candidate samples and the depth plane, as a
  :class:`~localmodel.raster.triangles.TriangleSetup`;
- :mod:`~localmodel.raster.fragments`: fragment enumeration: one lane per (triangle, row of
  its box) and the row's covered columns, exactly;
- :mod:`~localmodel.raster.depth`: the depth keys, the depth buffer and GL's depth test
  and writes (§3.5.1 eq. 3.10, §4.1.5), in one pass and without an atomic per fragment;
- :mod:`~localmodel.raster.pipeline`: :func:`rasterize`, the whole pass, with the resolve
  of the covered samples to perspective-correct barycentrics (§3.5.1 eq. 3.9), and
  :class:`RasterStats`, its work.

Frames and units: object space (scene units) → clip coordinates (homogeneous) → window
coordinates (pixels, x right and y up from the viewport's lower-left corner, depth in
[0, 1]) → samples (columns and rows of the k×k sample grid, stored in
:class:`~localmodel.visibility.VisibilityBuffer` order, rows from the top). Depth handed on
is −z_eye, scene units.

References: OpenGL 2.1 specification (Segal & Akeley, 2006), sections 2.11-2.12, 2.14.1 and
3.5; Mesa 22.3 ``src/gallium/drivers/llvmpipe/lp_setup_tri.c`` (snapping, edge functions,
fill convention, bounding box), ``lp_state_setup.c`` and ``lp_bld_interp.c`` (depth plane),
``src/gallium/auxiliary/draw/draw_pipe_clip.c`` (clipping), ``draw_llvm.c`` (viewport).
"""

from __future__ import annotations

from .clip import clip_triangles
from .pipeline import RasterStats, rasterize
from .triangles import SUBPIXEL_BITS
from .vertex import mvp_float32

__all__ = ["SUBPIXEL_BITS", "RasterStats", "rasterize", "mvp_float32", "clip_triangles"]
