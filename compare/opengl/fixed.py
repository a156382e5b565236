"""Flat and Gouraud shading by OpenGL's fixed-function pipeline, read back as float images.

GL calls made by :func:`render_gl`, in order (each step's calls are listed in the module
named):

1. :func:`~compare.opengl.framebuffer.framebuffer` — RGBA32F FBO of ``width x height``,
   cleared, ``GL_DEPTH_TEST``/``GL_LESS``, colour clamps from ``options.clamp``; the
   frame's own ``glClear`` (:func:`compare.opengl.frames.frames_of` draws it);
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

Everything comes from the scene file's resolved values (:mod:`compare.opengl.state`);
only the object-space triangles (:mod:`localmodel.geometry`) are shared with localmodel.
"""

from __future__ import annotations

import numpy as np

from . import buffers, context, framebuffer, state

__all__ = ["render_gl", "render_gl_prims", "check_fixed_function"]


def check_fixed_function(scene, mode: str) -> None:
    """Raise ValueError for what fixed-function GL does not do, RuntimeError without GL."""
    if mode not in ("flat", "gouraud"):
        raise ValueError(f"fixed-function OpenGL has no {mode!r} shading (only 'flat' and 'gouraud'; "
                         "per-pixel Phong is compare.opengl.render_glsl)")
    if scene.options.specular != "blinn":
        raise ValueError("fixed-function OpenGL's specular is Blinn's half vector (options.specular must be 'blinn')")
    if scene.options.flat != "provoking":
        raise ValueError("OpenGL's flat shading uses the provoking vertex (options.flat must be 'provoking')")
    ok, why = context.available()
    if not ok:
        raise RuntimeError(why)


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
    from .frames import frames_of           # frames imports this module's check

    check_fixed_function(scene, mode)       # frames_of would draw "phong" with the GLSL program
    cam = state.scene_data(scene)["camera"]
    W, H = cam["width"], cam["height"]
    with frames_of(scene, mode) as frame:
        frame()
        img = framebuffer.read_rgba(W, H)
    return img[:, :, :3], img[:, :, 3] > 0.0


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
