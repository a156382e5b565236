"""Conformance oracle: a :class:`localmodel.Scene` drawn by real fixed-function OpenGL.

OpenGL here is Mesa (llvmpipe) through PyOpenGL, headless: EGL on Mesa's surfaceless
platform, a compatibility-profile context created once per process, and an off-screen
framebuffer object. Nothing is mocked; this is what a GL 2.1 program does with the
scene's state (DESIGN.md sections 2, 3 and 6).

GL calls made by :func:`render_gl`, in order:

- FBO with a ``GL_RGBA32F`` colour and a ``GL_DEPTH_COMPONENT32``/``24`` depth
  renderbuffer of ``width x height``; ``glViewport(0, 0, W, H)``; clear to (0, 0, 0, 0)
  and depth 1; ``GL_DEPTH_TEST`` with ``GL_LESS``; no face culling.
- ``glClampColor``: ``GL_CLAMP_VERTEX_COLOR`` and ``GL_CLAMP_FRAGMENT_COLOR`` follow
  ``options.clamp``; ``GL_CLAMP_READ_COLOR`` is off (read back what is stored).
- ``GL_PROJECTION`` = ``camera.projection``; ``glShadeModel(GL_FLAT | GL_SMOOTH)``;
  ``glLightModelfv/i`` (ambient, local viewer, two-sided, colour control);
  ``GL_NORMALIZE`` iff ``options.normalize``.
- per light i: ``GL_MODELVIEW`` = ``light.modelview(view)`` (view @ T for frame "world",
  T for frame "eye"), then ``glLightfv`` position, spot direction, cutoff, exponent,
  colours and attenuation, so GL transforms position and spot direction itself.
- per object: ``GL_MODELVIEW`` = ``view @ T``; lit: ``GL_LIGHTING`` on and
  ``glMaterialfv(GL_FRONT)`` / ``(GL_BACK)`` from ``material`` / ``back_material``;
  unlit: ``GL_LIGHTING`` off and ``glColor4f(color)``; the object-space mesh drawn with
  vertex arrays (float32 positions and normals, ``GL_UNSIGNED_INT`` indices,
  ``GL_TRIANGLES``; GL's default last-vertex convention makes the third index provoking).
- ``glReadPixels(GL_RGBA, GL_FLOAT)``; GL's rows run bottom-up, so they are flipped to
  put row 0 at the top, as localmodel's images are.

:func:`render_gl_prims` draws the same triangles once more, unlit, with each face's index
as its flat colour: which triangle GL rasterised at each pixel, for telling edge ties
apart from shading differences.

Matrices: localmodel's are row-major float64 numpy for column vectors; GL wants
column-major, so the transpose is passed to ``glLoadMatrixd``.
"""

from __future__ import annotations

import os

os.environ.setdefault("PYOPENGL_PLATFORM", "egl")
os.environ.setdefault("EGL_PLATFORM", "surfaceless")

import contextlib  # noqa: E402
import ctypes  # noqa: E402

import numpy as np  # noqa: E402

__all__ = ["gl_available", "render_gl", "render_gl_prims", "gl_info", "subpixel_bits"]

EGL_PLATFORM_SURFACELESS_MESA = 0x31DD

_context = None        # (display, context) once created
_failure = None        # reason string once creation failed


def _create_context():
    """EGL display (surfaceless), eglInitialize, OpenGL API, compatibility context, current."""
    from OpenGL import EGL

    display = EGL.EGL_NO_DISPLAY
    try:
        from OpenGL.EGL.EXT.platform_base import eglGetPlatformDisplayEXT
        display = eglGetPlatformDisplayEXT(EGL_PLATFORM_SURFACELESS_MESA, EGL.EGL_DEFAULT_DISPLAY, None)
    except Exception:  # extension missing: fall back to the default display
        display = EGL.EGL_NO_DISPLAY
    if not display:
        display = EGL.eglGetDisplay(EGL.EGL_DEFAULT_DISPLAY)
    if not display:
        raise RuntimeError("no EGL display")
    major, minor = EGL.EGLint(), EGL.EGLint()
    if not EGL.eglInitialize(display, ctypes.pointer(major), ctypes.pointer(minor)):
        raise RuntimeError("eglInitialize failed")
    if not EGL.eglBindAPI(EGL.EGL_OPENGL_API):
        raise RuntimeError("eglBindAPI(EGL_OPENGL_API) failed")
    # EGL_SURFACE_TYPE defaults to EGL_WINDOW_BIT, which surfaceless configs lack.
    attribs = (EGL.EGLint * 5)(EGL.EGL_SURFACE_TYPE, EGL.EGL_PBUFFER_BIT,
                               EGL.EGL_RENDERABLE_TYPE, EGL.EGL_OPENGL_BIT, EGL.EGL_NONE)
    config = EGL.EGLConfig()
    count = EGL.EGLint()
    if not EGL.eglChooseConfig(display, attribs, ctypes.pointer(config), 1, ctypes.pointer(count)) or count.value < 1:
        raise RuntimeError("eglChooseConfig found no OpenGL config")
    # No profile attributes: the default is a compatibility context with fixed function.
    context = EGL.eglCreateContext(display, config, EGL.EGL_NO_CONTEXT, None)
    if not context:
        raise RuntimeError("eglCreateContext failed")
    if not EGL.eglMakeCurrent(display, EGL.EGL_NO_SURFACE, EGL.EGL_NO_SURFACE, context):
        raise RuntimeError("eglMakeCurrent(EGL_NO_SURFACE) failed (no surfaceless support)")
    return display, context


def gl_available() -> tuple[bool, str]:
    """Whether a GL context exists (created on first call, once per process), and why not."""
    global _context, _failure
    if _context is not None:
        return True, ""
    if _failure is not None:
        return False, _failure
    try:
        _context = _create_context()
        from OpenGL import GL
        GL.glGetString(GL.GL_VERSION)
    except Exception as e:  # any failure means: no oracle on this machine
        _failure = " ".join(f"{type(e).__name__}: {e}".split())
        _context = None
        return False, _failure
    return True, ""


def gl_info() -> str:
    """Renderer and version strings of the current context."""
    from OpenGL import GL
    return f"{GL.glGetString(GL.GL_RENDERER).decode()} / {GL.glGetString(GL.GL_VERSION).decode()}"


def _f4(v) -> list[float]:
    return [float(x) for x in v[:4]]


def _set_material(face, m) -> None:
    from OpenGL import GL
    GL.glMaterialfv(face, GL.GL_AMBIENT, _f4(m.ambient))
    GL.glMaterialfv(face, GL.GL_DIFFUSE, _f4(m.diffuse))
    GL.glMaterialfv(face, GL.GL_SPECULAR, _f4(m.specular))
    GL.glMaterialfv(face, GL.GL_EMISSION, _f4(m.emission))
    GL.glMaterialf(face, GL.GL_SHININESS, float(m.shininess))


def subpixel_bits() -> int:
    """``GL_SUBPIXEL_BITS``: window coordinates are snapped to 2^-bits pixel (8 on llvmpipe)."""
    from OpenGL import GL
    return int(GL.glGetIntegerv(GL.GL_SUBPIXEL_BITS))


@contextlib.contextmanager
def _framebuffer(W: int, H: int, clamp: bool):
    """Bind a fresh FBO (RGBA32F colour, 32/24-bit depth), cleared, depth-tested; deleted after."""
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
        GL.glClear(GL.GL_COLOR_BUFFER_BIT | GL.GL_DEPTH_BUFFER_BIT)
        GL.glEnable(GL.GL_DEPTH_TEST)
        GL.glDepthFunc(GL.GL_LESS)
        for cap in (GL.GL_CULL_FACE, GL.GL_BLEND, GL.GL_DITHER, GL.GL_COLOR_MATERIAL, GL.GL_RESCALE_NORMAL):
            GL.glDisable(cap)
        c = GL.GL_TRUE if clamp else GL.GL_FALSE
        GL.glClampColor(GL.GL_CLAMP_VERTEX_COLOR, c)
        GL.glClampColor(GL.GL_CLAMP_FRAGMENT_COLOR, c)
        GL.glClampColor(GL.GL_CLAMP_READ_COLOR, GL.GL_FALSE)
        yield
        GL.glFinish()
        err = GL.glGetError()
        if err != GL.GL_NO_ERROR:
            raise RuntimeError(f"OpenGL error 0x{int(err):x}")
    finally:
        GL.glBindFramebuffer(GL.GL_FRAMEBUFFER, 0)
        GL.glDeleteRenderbuffers(2, rbs)
        GL.glDeleteFramebuffers(1, [fbo])


def _read_rgba(W: int, H: int) -> np.ndarray:
    """glReadPixels(GL_RGBA, GL_FLOAT) as (H, W, 4), rows flipped so row 0 is the top."""
    from OpenGL import GL
    GL.glPixelStorei(GL.GL_PACK_ALIGNMENT, 1)
    data = GL.glReadPixels(0, 0, W, H, GL.GL_RGBA, GL.GL_FLOAT)
    return np.frombuffer(data, dtype=np.float32).reshape(H, W, 4)[::-1].copy()


def _check(scene, mode: str) -> None:
    if mode not in ("flat", "gouraud"):
        raise ValueError(f"OpenGL has no {mode!r} shading (only 'flat' and 'gouraud')")
    if scene.options.specular != "blinn":
        raise ValueError("OpenGL's specular is Blinn's half vector (options.specular must be 'blinn')")
    if scene.options.flat != "provoking":
        raise ValueError("OpenGL's flat shading uses the provoking vertex (options.flat must be 'provoking')")
    ok, why = gl_available()
    if not ok:
        raise RuntimeError(f"no OpenGL context: {why}")


def render_gl(scene, mode: str) -> tuple[np.ndarray, np.ndarray]:
    """Draw ``scene`` with fixed-function OpenGL (see the module docstring for the calls).

    Parameters
    ----------
    scene : localmodel.Scene
    mode : "flat" (``GL_FLAT``, provoking = last vertex) or "gouraud" (``GL_SMOOTH``)

    Returns
    -------
    rgb : (H, W, 3) float32, linear, row 0 at the top (GL's rows flipped)
    covered : (H, W) bool, alpha > 0 (lit alpha is the material's diffuse alpha, unlit
        alpha the colour's: 1 in every test scene)

    Raises
    ------
    ValueError
        For what GL does not do: mode "phong", ``options.specular != "blinn"``,
        ``options.flat != "provoking"``.
    RuntimeError
        When no GL context can be created, the framebuffer is incomplete or GL reports an error.
    """
    _check(scene, mode)
    from OpenGL import GL

    cam = scene.camera
    W, H, view = cam.width, cam.height, cam.view
    with _framebuffer(W, H, scene.options.clamp):
        # ---- Projection, shading model, light model ----
        GL.glMatrixMode(GL.GL_PROJECTION)
        GL.glLoadMatrixd(np.ascontiguousarray(cam.projection.T))
        GL.glShadeModel(GL.GL_FLAT if mode == "flat" else GL.GL_SMOOTH)
        lm = scene.light_model
        GL.glLightModelfv(GL.GL_LIGHT_MODEL_AMBIENT, _f4(lm.ambient))
        GL.glLightModeli(GL.GL_LIGHT_MODEL_LOCAL_VIEWER, int(lm.local_viewer))
        GL.glLightModeli(GL.GL_LIGHT_MODEL_TWO_SIDE, int(lm.two_side))
        GL.glLightModeli(GL.GL_LIGHT_MODEL_COLOR_CONTROL,
                         GL.GL_SEPARATE_SPECULAR_COLOR if lm.separate_specular else GL.GL_SINGLE_COLOR)
        (GL.glEnable if scene.options.normalize else GL.glDisable)(GL.GL_NORMALIZE)

        # ---- Lights: GL transforms position and spot direction by the modelview current here ----
        GL.glMatrixMode(GL.GL_MODELVIEW)
        for i in range(int(GL.glGetIntegerv(GL.GL_MAX_LIGHTS))):
            GL.glDisable(GL.GL_LIGHT0 + i)
        for i, li in enumerate(scene.lights):
            L = GL.GL_LIGHT0 + i
            GL.glEnable(L)
            GL.glLoadMatrixd(np.ascontiguousarray(li.modelview(view).T))
            GL.glLightfv(L, GL.GL_POSITION, _f4(li.position))
            GL.glLightfv(L, GL.GL_SPOT_DIRECTION, [float(x) for x in li.spot_direction[:3]])
            GL.glLightf(L, GL.GL_SPOT_CUTOFF, float(li.spot_cutoff))
            GL.glLightf(L, GL.GL_SPOT_EXPONENT, float(li.spot_exponent))
            GL.glLightfv(L, GL.GL_AMBIENT, _f4(li.ambient))
            GL.glLightfv(L, GL.GL_DIFFUSE, _f4(li.diffuse))
            GL.glLightfv(L, GL.GL_SPECULAR, _f4(li.specular))
            for pname, k in zip((GL.GL_CONSTANT_ATTENUATION, GL.GL_LINEAR_ATTENUATION,
                                 GL.GL_QUADRATIC_ATTENUATION), li.attenuation):
                GL.glLightf(L, pname, float(k))

        # ---- Objects, object space, drawn with vertex arrays ----
        GL.glEnableClientState(GL.GL_VERTEX_ARRAY)
        GL.glEnableClientState(GL.GL_NORMAL_ARRAY)
        for obj in scene.objects:
            GL.glLoadMatrixd(np.ascontiguousarray(obj.modelview(view).T))
            if obj.lit:
                GL.glEnable(GL.GL_LIGHTING)
                _set_material(GL.GL_FRONT, obj.material)
                _set_material(GL.GL_BACK, obj.back_material)
            else:
                GL.glDisable(GL.GL_LIGHTING)
                GL.glColor4f(*_f4(obj.color))
            mesh = obj.mesh
            pos = np.ascontiguousarray(mesh.positions, dtype=np.float32)
            nrm = np.ascontiguousarray(mesh.normals, dtype=np.float32)
            idx = np.ascontiguousarray(mesh.faces, dtype=np.uint32)
            GL.glVertexPointer(3, GL.GL_FLOAT, 0, pos)
            GL.glNormalPointer(GL.GL_FLOAT, 0, nrm)
            GL.glDrawElements(GL.GL_TRIANGLES, idx.size, GL.GL_UNSIGNED_INT, idx)
        GL.glDisableClientState(GL.GL_VERTEX_ARRAY)
        GL.glDisableClientState(GL.GL_NORMAL_ARRAY)
        img = _read_rgba(W, H)
    return img[:, :, :3], img[:, :, 3] > 0.0


def render_gl_prims(scene) -> np.ndarray:
    """Which triangle GL rasterised at each pixel: (H, W) int64, -1 where nothing is drawn.

    The same projection, modelviews, float32 object-space positions and depth test as
    :func:`render_gl`, lighting off, ``GL_FLAT`` with the provoking vertex carrying the
    face index (global, in ``localmodel.eye_geometry`` order) as an unclamped float
    colour. Lets a test tell "the two renderers shaded a different triangle here" (a
    rasterisation tie on an edge) from "they shaded the same triangle differently".
    """
    _check(scene, "flat")
    from OpenGL import GL

    cam = scene.camera
    W, H, view = cam.width, cam.height, cam.view
    with _framebuffer(W, H, clamp=False):
        GL.glMatrixMode(GL.GL_PROJECTION)
        GL.glLoadMatrixd(np.ascontiguousarray(cam.projection.T))
        GL.glShadeModel(GL.GL_FLAT)
        GL.glDisable(GL.GL_LIGHTING)
        GL.glMatrixMode(GL.GL_MODELVIEW)
        GL.glEnableClientState(GL.GL_VERTEX_ARRAY)
        GL.glEnableClientState(GL.GL_COLOR_ARRAY)
        base = 0
        for obj in scene.objects:
            GL.glLoadMatrixd(np.ascontiguousarray(obj.modelview(view).T))
            mesh = obj.mesh
            pos = np.ascontiguousarray(mesh.positions.astype(np.float32)[mesh.faces].reshape(-1, 3))
            ids = base + 1 + np.arange(len(mesh.faces), dtype=np.float64)
            col = np.zeros((len(mesh.faces), 3, 4), np.float32)
            col[:, :, 0] = ids[:, None]
            col[:, :, 3] = 1.0
            col = np.ascontiguousarray(col.reshape(-1, 4))
            GL.glVertexPointer(3, GL.GL_FLOAT, 0, pos)
            GL.glColorPointer(4, GL.GL_FLOAT, 0, col)
            GL.glDrawArrays(GL.GL_TRIANGLES, 0, len(pos))
            base += len(mesh.faces)
        GL.glDisableClientState(GL.GL_VERTEX_ARRAY)
        GL.glDisableClientState(GL.GL_COLOR_ARRAY)
        img = _read_rgba(W, H)
    return np.where(img[:, :, 3] > 0.0, np.rint(img[:, :, 0]).astype(np.int64) - 1, -1)
