"""One OpenGL set-up and its frames: what every image and every timing of compare.opengl draws.

:func:`check` says whether OpenGL can draw a scene in a mode (once, here, for everything
above it). :func:`frames_of` makes the context current, uploads the vertex buffers, makes
the framebuffer and, for Phong, compiles the GLSL program (:mod:`compare.opengl.glsl`),
once; each frame then issues the camera, light and object state from the scene file
(:mod:`compare.opengl.state`) and draws. Flat and Gouraud are the fixed-function pipeline
(``GL_FLAT`` with the provoking vertex, ``GL_SMOOTH``), Phong the GLSL program over the
same state. The images (:mod:`compare.opengl.render`) and the timing
(:mod:`compare.opengl.timing`) are frames of this one set-up.
"""

from __future__ import annotations

import contextlib
import time

from . import buffers, context, framebuffer, glsl, state

__all__ = ["MODES", "FIXED_FUNCTION", "check", "frames_of"]

MODES = ("flat", "gouraud", "phong")
"""What OpenGL draws: flat and Gouraud by the fixed-function pipeline, Phong by GLSL."""

FIXED_FUNCTION = ("flat", "gouraud")


def check(scene, mode: str) -> None:
    """Whether OpenGL can draw ``scene`` in ``mode``: raise ValueError for what it does not
    do, RuntimeError where there is no GL context.

    Fixed-function flat and Gouraud need Blinn's half vector (``options.specular =
    "blinn"``) and flat shading by the provoking vertex (``options.flat = "provoking"``);
    the GLSL Phong draws either specular and has no flat rule. More lights than
    ``GL_MAX_LIGHTS`` is found when the lights are set (a ValueError too).
    """
    if mode not in MODES:
        raise ValueError(f"OpenGL has no {mode!r} shading (choose from {', '.join(MODES)})")
    if mode in FIXED_FUNCTION:
        if scene.options.specular != "blinn":
            raise ValueError("fixed-function OpenGL's specular is Blinn's half vector "
                             "(options.specular must be 'blinn')")
        if scene.options.flat != "provoking":
            raise ValueError("OpenGL's flat shading uses the provoking vertex (options.flat must be 'provoking')")
    ok, why = context.available()
    if not ok:
        raise RuntimeError(why)


@contextlib.contextmanager
def frames_of(scene, mode: str, readback: bool = False):
    """Set up once (:func:`check`; the framebuffer, vertex buffers, the GLSL program; the
    context current) and yield ``frame(finish=True)``, which draws one frame of ``scene``
    in ``mode`` (clear, camera and light state, every object; ``glReadPixels`` with
    ``readback``) and, with ``finish``, ends it with ``glFinish`` and returns its wall
    seconds. For callers that interleave GL frames with other work
    (``benchmarks/performance.py``), for the timing (:func:`compare.opengl.time_frames`)
    and for one read-back image (:func:`~compare.opengl.render_gl`,
    :func:`~compare.opengl.render_glsl`): the framebuffer stays bound inside the ``with``."""
    check(scene, mode)
    data = state.scene_data(scene)
    cam = data["camera"]
    W, H = cam["width"], cam["height"]
    from OpenGL import GL
    with context.current():
        bufs = [buffers.upload_mesh(o.mesh) for o in scene.objects]
        try:
            with framebuffer.framebuffer(W, H, data["options"]["clamp"]):
                if mode == "phong":
                    glsl.program(len(data["lights"]))          # compiled before the first frame
                draws = [b.draw for b in bufs]

                def frame(finish: bool = True):
                    t0 = time.perf_counter()
                    framebuffer.clear()
                    state.set_projection(cam)
                    GL.glShadeModel(GL.GL_FLAT if mode == "flat" else GL.GL_SMOOTH)
                    state.set_light_model(data["light_model"], data["options"])
                    state.set_view_and_lights(data)
                    if mode == "phong":
                        before_draw = glsl.use_program(data)
                        state.draw_objects(data, draws, before_draw)
                        GL.glUseProgram(0)
                    else:
                        state.draw_objects(data, draws)
                    if readback:
                        framebuffer.read_rgba(W, H)
                    if finish:
                        GL.glFinish()
                        return time.perf_counter() - t0
                    return None

                yield frame
        finally:
            for b in bufs:
                b.delete()
