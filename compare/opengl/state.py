"""A scene file's state, issued as the GL/GLU calls a GL 2.1 program makes.

Every value comes from the scene's *resolved data* (:meth:`localmodel.Scene.to_dict`:
each field as plain numbers, ``$parameters`` substituted, OpenGL's defaults filled in),
and every matrix is built by GL and GLU themselves from those numbers: nothing here reads
localmodel's matrices (``Camera.view``/``projection``, ``Light.modelview``,
``Object.modelview``) or :mod:`localmodel.transforms`. A camera, light or transform bug in
localmodel therefore shows up as a difference from GL instead of being copied into it.

Frames, as docs/design.md §2 says a program calls them:

- :func:`set_projection` — ``glMatrixMode(GL_PROJECTION)``, ``glLoadIdentity``,
  ``gluPerspective(fovy, width/height, near, far)``.
- :func:`set_light_model` — ``glLightModelfv(GL_LIGHT_MODEL_AMBIENT)``,
  ``glLightModeli`` (``GL_LIGHT_MODEL_LOCAL_VIEWER``, ``GL_LIGHT_MODEL_TWO_SIDE``,
  ``GL_LIGHT_MODEL_COLOR_CONTROL``), ``glEnable/glDisable(GL_NORMALIZE)``.
- :func:`set_view` — ``glMatrixMode(GL_MODELVIEW)``, ``glLoadIdentity``, ``gluLookAt``
  (for drawing without lights).
- :func:`set_view_and_lights` — ``glMatrixMode(GL_MODELVIEW)``, ``glLoadIdentity``; all
  ``GL_MAX_LIGHTS`` lights disabled; for each ``frame = "eye"`` light, in scene order:
  ``glPushMatrix``, its ``glTranslatef/glRotatef/glScalef`` in call order,
  :func:`set_light`, ``glPopMatrix``; then ``gluLookAt(eye, center, up)``; then for each
  ``frame = "world"`` light: ``glPushMatrix``, its transforms, :func:`set_light`,
  ``glPopMatrix``. The modelview is left at the view (eye space ← world space).
- :func:`set_light` — ``glEnable(GL_LIGHTi)``, ``glLightfv(GL_POSITION)`` and
  ``glLightfv(GL_SPOT_DIRECTION)`` (GL multiplies them by the modelview current now),
  ``glLightf`` cutoff and exponent, ``glLightfv`` ambient, diffuse, specular,
  ``glLightf`` constant, linear, quadratic attenuation.
- :func:`draw_objects` — per object: ``glPushMatrix``, its transforms (object space →
  world), lit: ``glEnable(GL_LIGHTING)`` + :func:`set_material` for ``GL_FRONT`` and
  ``GL_BACK``; unlit: ``glDisable(GL_LIGHTING)`` + ``glColor4f(color)``; the draw;
  ``glPopMatrix``.

GL keeps matrices in float32 (Mesa composes them in float), so its transforms differ
from localmodel's float64 ones by rounding (about 1e-7 relative).
"""

from __future__ import annotations

from typing import Callable, Sequence

__all__ = ["scene_data", "set_projection", "set_light_model", "set_view", "set_view_and_lights", "set_light",
           "set_material", "apply_transform", "draw_objects"]


def scene_data(scene) -> dict:
    """The resolved scene as plain data (:meth:`localmodel.Scene.to_dict`)."""
    return scene.to_dict()


def _f(v, n: int = 4) -> list[float]:
    return [float(x) for x in v[:n]]


def set_projection(camera: dict) -> None:
    """``gluPerspective(fovy, width/height, near, far)`` on a fresh ``GL_PROJECTION``."""
    from OpenGL import GL, GLU
    GL.glMatrixMode(GL.GL_PROJECTION)
    GL.glLoadIdentity()
    GLU.gluPerspective(float(camera["fovy"]), camera["width"] / camera["height"],
                       float(camera["near"]), float(camera["far"]))


def set_light_model(light_model: dict, options: dict) -> None:
    """``glLightModel*`` from the scene's light model and ``GL_NORMALIZE`` from its options."""
    from OpenGL import GL
    GL.glLightModelfv(GL.GL_LIGHT_MODEL_AMBIENT, _f(light_model["ambient"]))
    GL.glLightModeli(GL.GL_LIGHT_MODEL_LOCAL_VIEWER, int(bool(light_model["local_viewer"])))
    GL.glLightModeli(GL.GL_LIGHT_MODEL_TWO_SIDE, int(bool(light_model["two_side"])))
    GL.glLightModeli(GL.GL_LIGHT_MODEL_COLOR_CONTROL,
                     GL.GL_SEPARATE_SPECULAR_COLOR if light_model["separate_specular"] else GL.GL_SINGLE_COLOR)
    (GL.glEnable if options["normalize"] else GL.glDisable)(GL.GL_NORMALIZE)


def apply_transform(ops: Sequence[dict]) -> None:
    """``glTranslatef`` / ``glRotatef(angle°, x, y, z)`` / ``glScalef`` / ``glMultMatrixd``
    (a ``matrix`` op's 16 numbers are row by row; GL takes the columns) in call order."""
    from OpenGL import GL
    calls = {"translate": GL.glTranslatef, "rotate": GL.glRotatef, "scale": GL.glScalef}
    for op in ops:
        (kind, args), = op.items()
        if kind == "matrix":
            rows = [[float(args[4 * i + j]) for j in range(4)] for i in range(4)]
            GL.glMultMatrixd([rows[i][j] for j in range(4) for i in range(4)])
        else:
            calls[kind](*(float(a) for a in args))


def set_light(index: int, light: dict) -> None:
    """Every parameter of ``GL_LIGHT0 + index``; position and spot direction are
    transformed by the modelview current now (GL 2.1 section 2.14.1)."""
    from OpenGL import GL
    L = GL.GL_LIGHT0 + index
    GL.glEnable(L)
    GL.glLightfv(L, GL.GL_POSITION, _f(light["position"]))
    GL.glLightfv(L, GL.GL_SPOT_DIRECTION, _f(light["spot_direction"], 3))
    GL.glLightf(L, GL.GL_SPOT_CUTOFF, float(light["spot_cutoff"]))
    GL.glLightf(L, GL.GL_SPOT_EXPONENT, float(light["spot_exponent"]))
    GL.glLightfv(L, GL.GL_AMBIENT, _f(light["ambient"]))
    GL.glLightfv(L, GL.GL_DIFFUSE, _f(light["diffuse"]))
    GL.glLightfv(L, GL.GL_SPECULAR, _f(light["specular"]))
    for pname, k in zip((GL.GL_CONSTANT_ATTENUATION, GL.GL_LINEAR_ATTENUATION, GL.GL_QUADRATIC_ATTENUATION),
                        light["attenuation"]):
        GL.glLightf(L, pname, float(k))


def _look_at(camera: dict) -> None:
    from OpenGL import GLU
    GLU.gluLookAt(*_f(camera["eye"], 3), *_f(camera["center"], 3), *_f(camera["up"], 3))


def set_view(camera: dict) -> None:
    """``gluLookAt(eye, center, up)`` on a fresh ``GL_MODELVIEW`` (no lights set)."""
    from OpenGL import GL
    GL.glMatrixMode(GL.GL_MODELVIEW)
    GL.glLoadIdentity()
    _look_at(camera)


def set_view_and_lights(data: dict) -> None:
    """Eye-frame lights, ``gluLookAt``, world-frame lights (see the module docstring);
    leaves ``GL_MODELVIEW`` current and equal to the view."""
    from OpenGL import GL
    lights = data["lights"]
    max_lights = int(GL.glGetIntegerv(GL.GL_MAX_LIGHTS))
    if len(lights) > max_lights:
        raise ValueError(f"the scene has {len(lights)} lights; this OpenGL has GL_MAX_LIGHTS = {max_lights}")
    GL.glMatrixMode(GL.GL_MODELVIEW)
    GL.glLoadIdentity()
    for i in range(max_lights):
        GL.glDisable(GL.GL_LIGHT0 + i)

    def light_in_current_frame(i: int, li: dict) -> None:
        GL.glPushMatrix()
        apply_transform(li["transform"])
        set_light(i, li)
        GL.glPopMatrix()

    for i, li in enumerate(lights):          # set before gluLookAt: they move with the eye
        if li["frame"] == "eye":
            light_in_current_frame(i, li)
    _look_at(data["camera"])
    for i, li in enumerate(lights):          # set after gluLookAt: fixed in the world
        if li["frame"] == "world":
            light_in_current_frame(i, li)


def set_material(face, material: dict) -> None:
    """``glMaterialfv`` ambient, diffuse, specular, emission and ``glMaterialf`` shininess."""
    from OpenGL import GL
    for pname, key in ((GL.GL_AMBIENT, "ambient"), (GL.GL_DIFFUSE, "diffuse"), (GL.GL_SPECULAR, "specular"),
                       (GL.GL_EMISSION, "emission")):
        GL.glMaterialfv(face, pname, _f(material[key]))
    GL.glMaterialf(face, GL.GL_SHININESS, float(material["shininess"]))


def draw_objects(data: dict, draws: Sequence[Callable[[], None]],
                 before_draw: Callable[[int, dict], None] | None = None, lighting: bool = True) -> None:
    """Each object in its own frame: push, transforms, materials (or colour), draw, pop.

    ``draws[k]()`` issues object k's draw call (e.g. :meth:`Buffers.draw`);
    ``before_draw(k, obj)``, if given, runs just before it (a GLSL program's uniforms);
    ``lighting=False`` leaves ``GL_LIGHTING`` off and sets no material or colour.
    """
    from OpenGL import GL
    GL.glMatrixMode(GL.GL_MODELVIEW)
    for k, (obj, draw) in enumerate(zip(data["objects"], draws)):
        GL.glPushMatrix()
        apply_transform(obj["transform"])
        if lighting and obj["lit"]:
            GL.glEnable(GL.GL_LIGHTING)
            set_material(GL.GL_FRONT, obj["material"])
            set_material(GL.GL_BACK, obj["back"] if obj["back"] is not None else obj["material"])
        else:
            GL.glDisable(GL.GL_LIGHTING)
            if lighting:
                GL.glColor4f(*_f(obj["color"]))
        if before_draw is not None:
            before_draw(k, obj)
        draw()
        GL.glPopMatrix()
