"""OpenGL's matrix calls, in float64 numpy.

Every function returns a 4x4 ``numpy.float64`` matrix that multiplies column vectors,
exactly as the corresponding GL/GLU call multiplies the current matrix on the right.

References: OpenGL 2.1 specification, section 2.11.2 (glRotate, glTranslate, glScale);
GLU 1.3 specification, sections 4.1 (gluPerspective) and 4.2 (gluLookAt).
"""

from __future__ import annotations

from typing import Iterable, Mapping

import numpy as np


def translate(x: float, y: float, z: float) -> np.ndarray:
    """``glTranslatef(x, y, z)``."""
    m = np.eye(4)
    m[:3, 3] = (x, y, z)
    return m


def scale(x: float, y: float, z: float) -> np.ndarray:
    """``glScalef(x, y, z)``."""
    return np.diag([x, y, z, 1.0])


def rotate(angle: float, x: float, y: float, z: float) -> np.ndarray:
    """``glRotatef(angle, x, y, z)``: ``angle`` in degrees, counter-clockwise about (x, y, z).

    The axis is normalised as GL does; a zero axis gives the identity (Mesa's choice).
    """
    axis = np.array([x, y, z], dtype=np.float64)
    length = np.linalg.norm(axis)
    if length == 0.0:
        return np.eye(4)
    x, y, z = axis / length
    a = np.radians(angle)
    c, s = np.cos(a), np.sin(a)
    m = np.eye(4)
    m[:3, :3] = [
        [x * x * (1 - c) + c, x * y * (1 - c) - z * s, x * z * (1 - c) + y * s],
        [y * x * (1 - c) + z * s, y * y * (1 - c) + c, y * z * (1 - c) - x * s],
        [x * z * (1 - c) - y * s, y * z * (1 - c) + x * s, z * z * (1 - c) + c],
    ]
    return m


def unit(v) -> np.ndarray:
    """v / |v| without overflow or underflow of |v|² (v is first divided by its largest
    component); the zero vector stays zero."""
    v = np.asarray(v, dtype=np.float64)
    big = np.max(np.abs(v))
    if not big > 0:
        return np.zeros_like(v)
    v = v / big
    return v / np.linalg.norm(v)


def look_at(eye, center, up) -> np.ndarray:
    """``gluLookAt(eye, center, up)``: the world-to-eye (view) matrix."""
    eye, center, up = (np.asarray(v, dtype=np.float64) for v in (eye, center, up))
    f = unit(center - eye)
    s = unit(np.cross(f, unit(up)))
    u = np.cross(s, f)
    m = np.eye(4)
    m[0, :3], m[1, :3], m[2, :3] = s, u, -f
    return m @ translate(*(-eye))


def perspective(fovy: float, aspect: float, near: float, far: float) -> np.ndarray:
    """``gluPerspective(fovy, aspect, near, far)``: ``fovy`` in degrees, vertical."""
    f = 1.0 / np.tan(np.radians(fovy) / 2.0)
    m = np.zeros((4, 4))
    m[0, 0] = f / aspect
    m[1, 1] = f
    m[2, 2] = (far + near) / (near - far)
    m[2, 3] = 2.0 * far * near / (near - far)
    m[3, 2] = -1.0
    return m


def matrix(*m: float) -> np.ndarray:
    """``glMultMatrixd`` of the 4x4 matrix ``m`` given as 16 numbers row by row (the
    mathematical layout, column vectors; GL's own array is its transpose)."""
    return np.asarray(m, dtype=np.float64).reshape(4, 4).copy()


def compose(ops: Iterable[Mapping[str, tuple]]) -> np.ndarray:
    """Product of a transform list, in call order.

    ``ops`` is a sequence of one-key mappings ``{"translate": (x, y, z)}``,
    ``{"rotate": (angle_degrees, x, y, z)}``, ``{"scale": (x, y, z)}`` or ``{"matrix":
    (16 numbers, row by row)}``; the first is the call made first, so it is the outermost
    factor: ``M = T0 @ T1 @ ...``.
    """
    m = np.eye(4)
    for op in ops:
        (kind, args), = op.items()
        m = m @ {"translate": translate, "rotate": rotate, "scale": scale, "matrix": matrix}[kind](*args)
    return m
