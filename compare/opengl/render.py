"""OpenGL's images read back as float arrays: fixed-function flat and Gouraud
(:func:`render_gl`), the GLSL Phong (:func:`render_glsl`), and which triangle GL
rasterised at each pixel (:func:`render_gl_prims`).

GL calls made by :func:`render_gl`, in order (each step's calls are listed in the module
named):

1. :func:`~compare.opengl.frames.check` (what GL can draw), the vertex buffers
   (:func:`~compare.opengl.buffers.upload_mesh`),
   :func:`~compare.opengl.framebuffer.framebuffer` — RGBA32F FBO of ``width x height``,
   cleared, ``GL_DEPTH_TEST``/``GL_LESS``, colour clamps from ``options.clamp``; the
   frame's own ``glClear`` (one frame of :func:`compare.opengl.frames.frames_of`);
2. :func:`~compare.opengl.state.set_projection` — ``gluPerspective`` on
   ``GL_PROJECTION``;
3. ``glShadeModel(GL_FLAT | GL_SMOOTH)``; :func:`~compare.opengl.state.set_light_model`;
4. :func:`~compare.opengl.state.set_view_and_lights` — eye-frame lights, ``gluLookAt``,
   world-frame lights, each light in its own ``glPushMatrix``/``glPopMatrix`` with its
   transforms, so GL transforms positions and spot directions itself;
5. :func:`~compare.opengl.state.draw_objects` — per object push, its transforms,
   materials (``GL_FRONT`` and ``GL_BACK``) or ``glColor4f``, the object-space mesh from
   vertex buffer objects (:mod:`compare.opengl.buffers`), pop;
6. ``glFinish`` and :func:`~compare.opengl.framebuffer.read_rgba` (``glReadPixels``
   ``GL_RGBA``/``GL_FLOAT``, rows flipped so row 0 is the top).

:func:`render_glsl` makes the same calls with ``glShadeModel(GL_SMOOTH)``, the GLSL
program compiled before the frame (:func:`compare.opengl.glsl.program`), and
``glUseProgram`` + ``glUniform1i`` of the scene-wide uniforms
(:func:`compare.opengl.glsl.use_program`) before the objects, ``glUniform1i(lit)`` per
object and ``glUseProgram(0)`` after them.

Everything comes from the scene file's resolved values (:mod:`compare.opengl.state`);
only the object-space triangles (:mod:`localmodel.geometry`) are shared with localmodel.
"""

from __future__ import annotations

import numpy as np

from . import buffers, context, framebuffer, state
from .frames import FIXED_FUNCTION, frames_of

__all__ = ["render_gl", "render_glsl", "render_gl_prims"]


def _one_frame(scene, mode: str) -> tuple[np.ndarray, np.ndarray]:
    """One frame of :func:`~compare.opengl.frames.frames_of`, read back: ``(rgb, covered)``."""
    cam = state.scene_data(scene)["camera"]
    W, H = cam["width"], cam["height"]
    with frames_of(scene, mode) as frame:
        frame()
        img = framebuffer.read_rgba(W, H)
    return img[:, :, :3], img[:, :, 3] > 0.0


def render_gl(scene, mode: str) -> tuple[np.ndarray, np.ndarray]:
    """Draw ``scene`` with fixed-function OpenGL (the calls are in the module docstring).

    Parameters
    ----------
    scene : localmodel.Scene
    mode : "flat" (``GL_FLAT``, provoking = last vertex) or "gouraud" (``GL_SMOOTH``)

    Returns
    -------
    rgb : (H, W, 3) float32, linear RGB as GL computed it, row 0 at the top
    covered : (H, W) bool, alpha > 0 (lit alpha is the material's diffuse alpha, unlit
        alpha the colour's)

    Raises
    ------
    ValueError
        For what GL does not do: mode "phong", ``options.specular != "blinn"``,
        ``options.flat != "provoking"``, more lights than ``GL_MAX_LIGHTS``.
    RuntimeError
        When no GL context can be created, the framebuffer is incomplete or GL reports an error.
    """
    if mode not in FIXED_FUNCTION:          # frames_of would draw "phong" with the GLSL program
        raise ValueError(f"fixed-function OpenGL has no {mode!r} shading (only 'flat' and 'gouraud'; "
                         "per-pixel Phong is compare.opengl.render_glsl)")
    return _one_frame(scene, mode)


def render_glsl(scene) -> tuple[np.ndarray, np.ndarray]:
    """Per-pixel Phong shading of ``scene`` by real OpenGL (the GLSL program of
    :mod:`compare.opengl.glsl`).

    Parameters
    ----------
    scene : localmodel.Scene
        Any scene within OpenGL's ranges (``options.specular`` "blinn" or "phong";
        ``options.flat`` does not apply).

    Returns
    -------
    rgb : (H, W, 3) float32, linear RGB, row 0 at the top
    covered : (H, W) bool, alpha > 0

    Raises
    ------
    ValueError
        More lights than ``GL_MAX_LIGHTS``.
    RuntimeError
        No GL context, a GLSL compile/link error, an incomplete framebuffer or a GL error.
    """
    return _one_frame(scene, "phong")


def render_gl_prims(scene) -> np.ndarray:
    """Which triangle GL rasterised at each pixel: (H, W) int64, -1 where nothing is drawn.

    The same projection, view, object transforms, float32 object-space positions and depth
    test as :func:`render_gl`, lighting off, ``GL_FLAT`` with the provoking vertex carrying
    the face index + 1 (global, objects in scene order, faces in mesh order: the order of
    ``localmodel.eye_geometry``) as an unclamped float colour. Lets a test tell "the two
    renderers shaded a different triangle here" (a rasterisation tie on an edge) from
    "they shaded the same triangle differently". Any scene (lighting options do not apply);
    the GLSL program's ``ftransform()`` rasterises the same triangles at the same pixels.
    """
    ok, why = context.available()
    if not ok:
        raise RuntimeError(why)
    data = state.scene_data(scene)
    cam = data["camera"]
    W, H = cam["width"], cam["height"]
    from OpenGL import GL
    with context.current():
        bufs, base = [], 0
        for o in scene.objects:
            mesh = o.mesh
            pos = mesh.positions.astype(np.float32)[mesh.faces].reshape(-1, 3)
            col = np.zeros((len(mesh.faces), 3, 4), np.float32)
            col[:, :, 0] = (base + 1 + np.arange(len(mesh.faces), dtype=np.float64))[:, None]
            col[:, :, 3] = 1.0
            bufs.append(buffers.upload(pos, colors=col.reshape(-1, 4)))
            base += len(mesh.faces)
        try:
            with framebuffer.framebuffer(W, H, clamp=False):
                state.set_projection(cam)
                GL.glShadeModel(GL.GL_FLAT)
                GL.glDisable(GL.GL_LIGHTING)
                state.set_view(cam)
                state.draw_objects(data, [b.draw for b in bufs], lighting=False)
                GL.glFinish()
                img = framebuffer.read_rgba(W, H)
        finally:
            for b in bufs:
                b.delete()
    return np.where(img[:, :, 3] > 0.0, np.rint(img[:, :, 0]).astype(np.int64) - 1, -1)
