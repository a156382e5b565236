"""One headless OpenGL context per process: EGL on Mesa's surfaceless platform.

PyOpenGL (``pip install "shadecmp[gl]"``) with ``PYOPENGL_PLATFORM=egl`` and
``EGL_PLATFORM=surfaceless`` (both set here unless the user has set them, before OpenGL
is first imported) talks to Mesa's llvmpipe without a display (docs/design.md §6). The
context is a compatibility profile (fixed function and GLSL 1.20 both available); it has
no window, so everything draws into framebuffer objects (:mod:`compare.opengl.framebuffer`).

EGL calls made by :func:`available` the first time, in order:
``eglGetPlatformDisplayEXT(EGL_PLATFORM_SURFACELESS_MESA, EGL_DEFAULT_DISPLAY)`` (falling
back to ``eglGetDisplay(EGL_DEFAULT_DISPLAY)``), ``eglInitialize``,
``eglBindAPI(EGL_OPENGL_API)``, ``eglChooseConfig`` (``EGL_PBUFFER_BIT``,
``EGL_OPENGL_BIT``), ``eglCreateContext`` (no attributes: a compatibility context),
``eglMakeCurrent(EGL_NO_SURFACE, EGL_NO_SURFACE)``, then ``glGetString(GL_VERSION)``.

:func:`current` makes the context current on the calling thread for the duration of a
``with`` block and releases it afterwards, one thread at a time, so the renderers and the
timing may be called from any thread.
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import threading

os.environ.setdefault("PYOPENGL_PLATFORM", "egl")
os.environ.setdefault("EGL_PLATFORM", "surfaceless")

__all__ = ["available", "current", "info", "describe", "version", "extensions", "has_timer_query", "subpixel_bits"]

EGL_PLATFORM_SURFACELESS_MESA = 0x31DD

_lock = threading.RLock()
_context = None        # (display, context) once created
_failure = None        # the one-line reason once creation failed
_depth = 0             # nesting of current() on the thread holding _lock


def _egl_error(e: BaseException) -> str:
    """The EGL error name of a PyOpenGL EGLError (``EGL_BAD_PARAMETER``), else the message."""
    err = getattr(e, "err", None)
    if err is not None:
        return getattr(err, "name", None) or str(err)
    return " ".join(str(e).split())


def _step(what: str, call, hint: str = ""):
    """Run one EGL call; a failure (an exception or a false result) raises RuntimeError
    naming the call, the EGL error and what to install."""
    try:
        result = call()
    except Exception as e:  # noqa: BLE001  (PyOpenGL raises EGLError for EGL_FALSE / EGL_NO_* results)
        raise RuntimeError(f"{what} failed ({_egl_error(e)}){hint}") from None
    if not result:
        raise RuntimeError(f"{what} failed{hint}")
    return result


_NO_DRIVER = "; is Mesa's EGL driver installed (Debian: libegl1 libegl-mesa0 libgl1-mesa-dri)?"


def _create():
    """EGL display (surfaceless), eglInitialize, OpenGL API, compatibility context, current."""
    try:
        from OpenGL import EGL
        EGL.eglGetError            # loads libEGL
    except Exception as e:  # noqa: BLE001  (whatever PyOpenGL raises when libEGL is missing)
        raise RuntimeError(f"no EGL library ({_one_line(e)}){_NO_DRIVER}") from None

    display = EGL.EGL_NO_DISPLAY
    try:
        from OpenGL.EGL.EXT.platform_base import eglGetPlatformDisplayEXT
        display = eglGetPlatformDisplayEXT(EGL_PLATFORM_SURFACELESS_MESA, EGL.EGL_DEFAULT_DISPLAY, None)
    except Exception:  # noqa: BLE001  (extension missing: fall back to the default display)
        display = EGL.EGL_NO_DISPLAY
    if not display:
        display = _step("eglGetDisplay", lambda: EGL.eglGetDisplay(EGL.EGL_DEFAULT_DISPLAY), _NO_DRIVER)
    major, minor = EGL.EGLint(), EGL.EGLint()
    _step("eglInitialize", lambda: EGL.eglInitialize(display, ctypes.pointer(major), ctypes.pointer(minor)),
          _NO_DRIVER)
    _step("eglBindAPI(EGL_OPENGL_API)", lambda: EGL.eglBindAPI(EGL.EGL_OPENGL_API), " (no desktop OpenGL)")
    # EGL_SURFACE_TYPE defaults to EGL_WINDOW_BIT, which surfaceless configs lack.
    attribs = (EGL.EGLint * 5)(EGL.EGL_SURFACE_TYPE, EGL.EGL_PBUFFER_BIT,
                               EGL.EGL_RENDERABLE_TYPE, EGL.EGL_OPENGL_BIT, EGL.EGL_NONE)
    config = EGL.EGLConfig()
    count = EGL.EGLint()
    _step("eglChooseConfig (an OpenGL pbuffer config)",
          lambda: EGL.eglChooseConfig(display, attribs, ctypes.pointer(config), 1, ctypes.pointer(count))
          and count.value >= 1)
    # No profile attributes: the default is a compatibility context with fixed function.
    context = _step("eglCreateContext", lambda: EGL.eglCreateContext(display, config, EGL.EGL_NO_CONTEXT, None))
    _step("eglMakeCurrent(EGL_NO_SURFACE)",
          lambda: EGL.eglMakeCurrent(display, EGL.EGL_NO_SURFACE, EGL.EGL_NO_SURFACE, context),
          " (no surfaceless support)")
    return display, context


def _one_line(e: BaseException) -> str:
    return " ".join(f"{type(e).__name__}: {e}".split())


def available() -> tuple[bool, str]:
    """Whether an OpenGL context exists here, and if not, why, in one line.

    The context is created on the first call (once per process); later calls return the
    first answer. ``(True, "")`` or ``(False, "no OpenGL context: <reason>")``, where the
    reason names what failed (PyOpenGL missing, no EGL library or driver, ...), for a
    report that says so in one line and leaves the OpenGL column out.
    """
    global _context, _failure
    with _lock:
        if _context is not None:
            return True, ""
        if _failure is not None:
            return False, _failure
        try:
            import OpenGL  # noqa: F401
        except ImportError:
            _failure = "no OpenGL context: PyOpenGL is not installed (pip install \"shadecmp[gl]\")"
            return False, _failure
        try:
            _context = _create()
            from OpenGL import GL
            GL.glGetString(GL.GL_VERSION)
        except Exception as e:  # noqa: BLE001  (any failure means: no real GL on this machine)
            why = " ".join(str(e).split()) if type(e) is RuntimeError else _one_line(e)
            _failure = f"no OpenGL context: {why}"
            _context = None
            return False, _failure
        _release()
        return True, ""


def _release() -> None:
    from OpenGL import EGL
    display, _ = _context
    EGL.eglMakeCurrent(display, EGL.EGL_NO_SURFACE, EGL.EGL_NO_SURFACE, EGL.EGL_NO_CONTEXT)


@contextlib.contextmanager
def current():
    """``with current():`` the context is current on this thread (``eglMakeCurrent``),
    other threads wait; released on exit. Raises RuntimeError when there is no context."""
    ok, why = available()
    if not ok:
        raise RuntimeError(why)
    from OpenGL import EGL
    global _depth
    with _lock:
        display, context = _context
        if _depth == 0 and not EGL.eglMakeCurrent(display, EGL.EGL_NO_SURFACE, EGL.EGL_NO_SURFACE, context):
            raise RuntimeError("eglMakeCurrent failed")
        _depth += 1
        try:
            yield
        finally:
            _depth -= 1
            if _depth == 0:
                _release()


def info() -> dict:
    """``GL_RENDERER``, ``GL_VERSION``, ``GL_VENDOR``, ``GL_SHADING_LANGUAGE_VERSION`` and
    whether timer queries exist (``timer_query``), as strings and a bool.

    Example: ``{"renderer": "llvmpipe (LLVM 15.0.6, 256 bits)", "version": "4.5
    (Compatibility Profile) Mesa 22.3.6", ...}``.
    """
    with current():
        from OpenGL import GL
        get = lambda name: GL.glGetString(name).decode()  # noqa: E731
        return {"renderer": get(GL.GL_RENDERER), "version": get(GL.GL_VERSION), "vendor": get(GL.GL_VENDOR),
                "shading_language": get(GL.GL_SHADING_LANGUAGE_VERSION), "timer_query": has_timer_query()}


def describe() -> str:
    """``"<GL_RENDERER> / <GL_VERSION>"`` in one line, for messages and reports."""
    i = info()
    return f"{i['renderer']} / {i['version']}"


def extensions() -> frozenset[str]:
    """The context's extension names (``glGetStringi(GL_EXTENSIONS, i)``)."""
    with current():
        from OpenGL import GL
        n = int(GL.glGetIntegerv(GL.GL_NUM_EXTENSIONS))
        return frozenset(GL.glGetStringi(GL.GL_EXTENSIONS, i).decode() for i in range(n))


def version() -> tuple[int, int]:
    """``(GL_MAJOR_VERSION, GL_MINOR_VERSION)``."""
    with current():
        from OpenGL import GL
        return int(GL.glGetIntegerv(GL.GL_MAJOR_VERSION)), int(GL.glGetIntegerv(GL.GL_MINOR_VERSION))


def has_timer_query() -> bool:
    """Whether ``GL_TIME_ELAPSED`` queries exist: GL 3.3 or ``GL_ARB_timer_query``."""
    return version() >= (3, 3) or "GL_ARB_timer_query" in extensions()


def subpixel_bits() -> int:
    """``GL_SUBPIXEL_BITS``: window coordinates are snapped to 2^-bits pixel (8 on llvmpipe)."""
    with current():
        from OpenGL import GL
        return int(GL.glGetIntegerv(GL.GL_SUBPIXEL_BITS))
