"""One OpenGL set-up and its frames: what every image and every timing of compare.opengl draws.

:func:`frames_of` makes the context current, uploads the vertex buffers, makes the
framebuffer and, for Phong, compiles the GLSL program, once; each frame then issues the
camera, light and object state from the scene file and draws (the GL calls are listed in
:mod:`compare.opengl.fixed` and :mod:`compare.opengl.glsl`).
"""

from __future__ import annotations

import contextlib
import time

from . import buffers, context, framebuffer, glsl, state
from .fixed import check_fixed_function

__all__ = ["frames_of"]


@contextlib.contextmanager
def frames_of(scene, mode: str, readback: bool = False):
    """Set up once (framebuffer, vertex buffers, the GLSL program; the context current) and
    yield ``frame(finish=True)``, which draws one frame of ``scene`` in ``mode`` (clear,
    camera and light state, every object; ``glReadPixels`` with ``readback``) and, with
    ``finish``, ends it with ``glFinish`` and returns its wall seconds. For callers that
    interleave GL frames with other work (``benchmarks/performance.py``), for the timing
    (:func:`compare.opengl.timing.time_frames`) and for one read-back image
    (:func:`~compare.opengl.render_gl`, :func:`~compare.opengl.render_glsl`): the
    framebuffer stays bound inside the ``with``."""
    if mode == "phong":
        glsl.check_glsl(scene)
    else:
        check_fixed_function(scene, mode)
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
