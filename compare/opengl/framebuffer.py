"""The off-screen framebuffer every renderer here draws into, and its read-back.

GL calls made by :func:`framebuffer`, in order: ``glGenFramebuffers``,
``glGenRenderbuffers(2)``; a ``GL_RGBA32F`` colour renderbuffer and a
``GL_DEPTH_COMPONENT32`` (``24`` where 32 is incomplete) depth renderbuffer of ``W x H``
attached; ``glDrawBuffer``/``glReadBuffer(GL_COLOR_ATTACHMENT0)``; ``glViewport(0, 0, W,
H)``; ``glClearColor(0, 0, 0, 0)``, ``glClearDepth(1)``, ``glClear``; ``GL_DEPTH_TEST``
with ``GL_LESS``; ``GL_CULL_FACE``, ``GL_BLEND``, ``GL_DITHER``, ``GL_COLOR_MATERIAL``,
``GL_RESCALE_NORMAL`` disabled; ``glClampColor``: ``GL_CLAMP_VERTEX_COLOR`` and
``GL_CLAMP_FRAGMENT_COLOR`` follow ``clamp``, ``GL_CLAMP_READ_COLOR`` off (read back what
is stored). On leaving: ``glFinish``, ``glGetError`` (an error raises), the framebuffer
unbound and deleted.

Window frame: GL's rows run bottom-up; :func:`read_rgba` flips them so row 0 is the top,
as localmodel's images are.
"""

from __future__ import annotations

import contextlib

import numpy as np

__all__ = ["framebuffer", "clear", "read_rgba", "check_error"]


def check_error(where: str) -> None:
    """Raise RuntimeError naming ``where`` if ``glGetError`` reports an error."""
    from OpenGL import GL
    err = GL.glGetError()
    if err != GL.GL_NO_ERROR:
        raise RuntimeError(f"OpenGL error 0x{int(err):x} {where}")


def clear() -> None:
    """``glClear(GL_COLOR_BUFFER_BIT | GL_DEPTH_BUFFER_BIT)`` to (0, 0, 0, 0) and depth 1."""
    from OpenGL import GL
    GL.glClear(GL.GL_COLOR_BUFFER_BIT | GL.GL_DEPTH_BUFFER_BIT)


@contextlib.contextmanager
def framebuffer(W: int, H: int, clamp: bool):
    """Bind a fresh FBO (RGBA32F colour, 32/24-bit depth), cleared, depth-tested; deleted after.

    Call inside :func:`compare.opengl.context.current`.
    """
    from OpenGL import GL
    fbo = GL.glGenFramebuffers(1)
    rbs = GL.glGenRenderbuffers(2)
    try:
        GL.glBindFramebuffer(GL.GL_FRAMEBUFFER, fbo)
        GL.glBindRenderbuffer(GL.GL_RENDERBUFFER, rbs[0])
        GL.glRenderbufferStorage(GL.GL_RENDERBUFFER, GL.GL_RGBA32F, W, H)
        GL.glFramebufferRenderbuffer(GL.GL_FRAMEBUFFER, GL.GL_COLOR_ATTACHMENT0, GL.GL_RENDERBUFFER, rbs[0])
        GL.glBindRenderbuffer(GL.GL_RENDERBUFFER, rbs[1])
        GL.glRenderbufferStorage(GL.GL_RENDERBUFFER, GL.GL_DEPTH_COMPONENT32, W, H)
        GL.glFramebufferRenderbuffer(GL.GL_FRAMEBUFFER, GL.GL_DEPTH_ATTACHMENT, GL.GL_RENDERBUFFER, rbs[1])
        if GL.glCheckFramebufferStatus(GL.GL_FRAMEBUFFER) != GL.GL_FRAMEBUFFER_COMPLETE:
            GL.glRenderbufferStorage(GL.GL_RENDERBUFFER, GL.GL_DEPTH_COMPONENT24, W, H)
            status = GL.glCheckFramebufferStatus(GL.GL_FRAMEBUFFER)
            if status != GL.GL_FRAMEBUFFER_COMPLETE:
                raise RuntimeError(f"framebuffer incomplete (status 0x{int(status):x})")
        GL.glDrawBuffer(GL.GL_COLOR_ATTACHMENT0)
        GL.glReadBuffer(GL.GL_COLOR_ATTACHMENT0)
        GL.glViewport(0, 0, W, H)
        GL.glClearColor(0.0, 0.0, 0.0, 0.0)
        GL.glClearDepth(1.0)
        clear()
        GL.glEnable(GL.GL_DEPTH_TEST)
        GL.glDepthFunc(GL.GL_LESS)
        for cap in (GL.GL_CULL_FACE, GL.GL_BLEND, GL.GL_DITHER, GL.GL_COLOR_MATERIAL, GL.GL_RESCALE_NORMAL):
            GL.glDisable(cap)
        c = GL.GL_TRUE if clamp else GL.GL_FALSE
        GL.glClampColor(GL.GL_CLAMP_VERTEX_COLOR, c)
        GL.glClampColor(GL.GL_CLAMP_FRAGMENT_COLOR, c)
        GL.glClampColor(GL.GL_CLAMP_READ_COLOR, GL.GL_FALSE)
        check_error("setting up the framebuffer")
        yield
        GL.glFinish()
        check_error("while drawing")
    finally:
        GL.glBindFramebuffer(GL.GL_FRAMEBUFFER, 0)
        GL.glDeleteRenderbuffers(2, rbs)
        GL.glDeleteFramebuffers(1, [fbo])


def read_rgba(W: int, H: int) -> np.ndarray:
    """``glReadPixels(0, 0, W, H, GL_RGBA, GL_FLOAT)`` as (H, W, 4) float32, rows flipped
    so row 0 is the top."""
    from OpenGL import GL
    GL.glPixelStorei(GL.GL_PACK_ALIGNMENT, 1)
    data = GL.glReadPixels(0, 0, W, H, GL.GL_RGBA, GL.GL_FLOAT)
    return np.frombuffer(data, dtype=np.float32).reshape(H, W, 4)[::-1].copy()
