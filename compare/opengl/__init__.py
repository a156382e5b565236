"""Real OpenGL (Mesa's llvmpipe, headless), driven the way a GL 2.1 program drives it.

``pip install "shadecmp[gl]"`` (PyOpenGL). The conformance oracle of localmodel and the
source of OpenGL's own frame times (docs/design.md §5):

- :func:`render_gl` / :func:`render_gl_prims` — flat and Gouraud shading by the
  fixed-function pipeline, and which triangle GL rasterised at each pixel; and
  :func:`render_glsl` — per-pixel Phong by a GLSL 1.20 program that reads the
  fixed-function lighting state (:mod:`~compare.opengl.render`, the program in
  :mod:`~compare.opengl.glsl`);
- :func:`time_frames` — frames of the same configuration timed in GL
  (:mod:`~compare.opengl.timing`);
- :func:`check` — whether GL can draw a scene in a mode, and :func:`frames_of` — the one
  set-up every image and timing draws its frames from (:mod:`~compare.opengl.frames`);
- :func:`available`, :func:`info`, :func:`describe`, :func:`subpixel_bits` — the
  headless EGL context, created once per process (:mod:`~compare.opengl.context`).

The layers, bottom up: ``context``, ``framebuffer``, ``buffers``, ``state`` (GL calls from
the scene file) and ``glsl`` (the program); ``frames`` (the check and the set-up); then
``render`` and ``timing``, which only draw frames of it.

Every matrix comes from the scene file through GL/GLU calls (``gluPerspective``,
``gluLookAt``, ``glTranslatef``/``glRotatef``/``glScalef`` in push/pop frames), never from
localmodel's matrices (:mod:`~compare.opengl.state`). The one input shared with localmodel
is the object-space triangles of :mod:`localmodel.geometry` (GLUT's solids as freeglut
builds them, and the scene's meshes).
"""

from .context import available, describe, info, subpixel_bits
from .frames import check, frames_of
from .render import render_gl, render_gl_prims, render_glsl
from .timing import time_frames

__all__ = ["available", "info", "describe", "subpixel_bits", "check", "frames_of", "render_gl", "render_gl_prims",
           "render_glsl", "time_frames"]
