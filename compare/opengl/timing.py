"""OpenGL's own frame time for a scene and shading mode (docs/design.md §5, "OpenGL's time").

Frames of the one set-up of :func:`compare.opengl.frames.frames_of`: flat and Gouraud by
the fixed-function pipeline, Phong by the GLSL program (:mod:`compare.opengl.glsl`), from
vertex buffer objects uploaded once before the first frame, as a GL program keeps its
buffers (:mod:`compare.opengl.buffers`). Every matrix comes from the scene file through
GL/GLU calls (:mod:`compare.opengl.state`). A fixed number of frames, or as many as the
caller's stopping rule asks for (``more``: :func:`compare.timing.time_opengl` stops when
the median's interval is tight).

Setup, once, not timed: the framebuffer (RGBA32F colour, 32-bit depth, ``width x
height``), the buffers, the GLSL program (compiled and linked), ``glGenQueries``.

One frame, timed: ``glClear`` (colour and depth); ``gluPerspective``; ``glShadeModel``;
the light model; eye-frame lights, ``gluLookAt``, world-frame lights; per object push,
transforms, materials, (Phong: ``glUseProgram`` + uniforms), ``glDrawElements``, pop; then
``glFinish``. The frame re-issues the camera and light state, as a display callback does.
**Read-back (``glReadPixels``) is not part of a frame** unless ``readback=True`` asks for
it (then ``glReadPixels(GL_RGBA, GL_FLOAT)`` of the whole image follows the draws, inside
the timed span and, with the timer query, inside the query).

Clocks:

- ``"GL_TIME_ELAPSED"`` (where the context has GL 3.3 or ``GL_ARB_timer_query``):
  ``glBeginQuery(GL_TIME_ELAPSED)`` before the clear, ``glEndQuery`` after the last draw,
  ``glFinish``, ``glGetQueryObjectui64v(GL_QUERY_RESULT)``: the GL implementation's
  own measure of the commands' execution, in nanoseconds. On llvmpipe it is the span of
  the rasteriser threads' work (earliest start to latest end over its threads,
  ``lp_query.c``), which leaves out vertex processing llvmpipe does on the calling thread
  while the draw is issued (fixed-function lighting, the vertex shader). Measured here
  (seed-example-2, 500x500, 319,380 triangles, Mesa 22.3.6 on 2 shared cores): Gouraud
  30 ms by the query against 90 ms of wall time per frame, and 31 ms against 61 ms at
  16x16 pixels, where there is almost nothing to rasterise. The wall-clock samples are
  returned beside the query's for that reason (``wall_s``), and ``caveat`` says so.
- ``"glFinish wall time"``: ``time.perf_counter`` before the clear and after
  ``glFinish`` (the Python call overhead of the frame's GL calls included).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence

from . import context, framebuffer, state
from .frames import frames_of

__all__ = ["time_frames", "METHODS"]

METHODS = ("auto", "GL_TIME_ELAPSED", "glFinish wall time")


def time_frames(scene, mode: str, frames: int = 20, warmup: int = 3, method: str = "auto", readback: bool = False,
                more: Callable[[Sequence[float]], bool] | None = None) -> tuple[list[float], dict]:
    """Time ``frames`` frames of ``scene`` in ``mode`` in real OpenGL.

    Parameters
    ----------
    scene : localmodel.Scene
    mode : "flat" | "gouraud" (fixed function; ``options.specular = "blinn"``,
        ``options.flat = "provoking"``) | "phong" (the GLSL program)
    frames : int
        Timed frames (samples returned), ≥ 1; with ``more``, the fewest.
    warmup : int
        Frames drawn first and discarded (shader generation and first-use costs in the
        driver), ≥ 0.
    method : "auto" | "GL_TIME_ELAPSED" | "glFinish wall time"
        "auto": timer queries where the context has them, else wall time.
    readback : bool
        Include ``glReadPixels`` of the image in every frame (default: not included).
    more : callable, optional
        ``more(samples) -> bool``, asked after each timed frame from the ``frames``-th on
        with the samples so far: one more frame while it returns True (the same set-up,
        so a long measurement uploads nothing again).

    Returns
    -------
    samples : list[float]
        Seconds per timed frame, in order, by ``method`` (warm-up frames excluded). No
        statistics: the median and its interval are the caller's
        (:func:`compare.timing.time_opengl`).
    about : dict
        ``method`` (the clock used), ``frame`` (what one frame includes, in words),
        ``readback_included`` (``readback``), ``warmup`` and ``frames``, ``wall_s`` (the
        wall-clock seconds of the same frames, whatever the method), ``mode``, ``shader``
        ("fixed-function" or "GLSL 1.20"), ``width``, ``height``, ``triangles`` (submitted
        per frame), ``renderer``, ``version`` (``GL_RENDERER``, ``GL_VERSION``) and
        ``timer_query`` (whether the context has it); ``caveat`` (a sentence) where the
        timer query is known to leave work out (llvmpipe), absent otherwise.

    Raises
    ------
    ValueError
        An unknown mode or method, ``GL_TIME_ELAPSED`` asked for where it does not exist,
        or what GL does not draw (:func:`compare.opengl.frames.check`).
    RuntimeError
        No GL context, or a GL error.
    """
    if method not in METHODS:
        raise ValueError(f"method must be one of {', '.join(map(repr, METHODS))} (got {method!r})")
    if frames < 1 or warmup < 0:
        raise ValueError(f"frames must be >= 1 and warmup >= 0 (got {frames}, {warmup})")

    from OpenGL import GL
    samples, wall = [], []
    with frames_of(scene, mode, readback) as frame:          # checks what GL can draw, sets up once
        gl = context.info()
        if method == "auto":
            method = "GL_TIME_ELAPSED" if gl["timer_query"] else "glFinish wall time"
        elif method == "GL_TIME_ELAPSED" and not gl["timer_query"]:
            raise ValueError(f"this context has no timer queries (GL 3.3 or GL_ARB_timer_query): {gl['version']}")
        query = method == "GL_TIME_ELAPSED"
        q = GL.glGenQueries(1) if query else None
        q = int(q[0]) if query and hasattr(q, "__len__") else q
        try:
            k = 0
            while k < warmup + frames or (more is not None and more(samples)):
                t0 = time.perf_counter()
                if query:
                    GL.glBeginQuery(GL.GL_TIME_ELAPSED, q)
                frame(finish=False)
                if query:
                    GL.glEndQuery(GL.GL_TIME_ELAPSED)
                GL.glFinish()
                t1 = time.perf_counter()
                if query:
                    ns = GL.glGetQueryObjectui64v(q, GL.GL_QUERY_RESULT)
                    ns = int(ns[0]) if hasattr(ns, "__len__") else int(ns)
                if k >= warmup:
                    wall.append(t1 - t0)
                    samples.append(ns * 1e-9 if query else t1 - t0)
                k += 1
            framebuffer.check_error("while timing")
        finally:
            if query:
                GL.glDeleteQueries(1, [q])
    data = state.scene_data(scene)
    W, H = data["camera"]["width"], data["camera"]["height"]
    shader = "GLSL 1.20" if mode == "phong" else "fixed-function"
    about = {
        "method": method,
        "frame": (f"glClear + camera/light state + every object drawn from vertex buffer objects ({shader}) "
                  + ("+ glReadPixels (RGBA float) + glFinish" if readback else "+ glFinish; glReadPixels not included")),
        "readback_included": bool(readback),
        "warmup": warmup, "frames": len(samples), "wall_s": wall,
        "mode": mode, "shader": shader, "width": W, "height": H,
        "triangles": int(sum(len(o.mesh.faces) for o in scene.objects)),
        "renderer": gl["renderer"], "version": gl["version"], "timer_query": gl["timer_query"],
    }
    if method == "GL_TIME_ELAPSED" and "llvmpipe" in gl["renderer"]:
        about["caveat"] = ("llvmpipe's GL_TIME_ELAPSED spans only its rasteriser threads' work: vertex processing "
                           "done on the calling thread during the draw (lighting, the vertex shader) is left out; "
                           "wall_s holds the whole frames")
    return samples, about
