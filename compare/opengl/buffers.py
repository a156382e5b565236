"""Vertex buffer objects: a mesh uploaded once and drawn as often as needed.

The geometry is the shared *input* of OpenGL and localmodel: the object-space triangles of
:mod:`localmodel.geometry` (GLUT's solids exactly as freeglut 3 builds them, or the
scene's meshes), as ``float32`` positions and normals and ``uint32`` indices, each face's
third index its provoking vertex (GL's default ``GL_LAST_VERTEX_CONVENTION``). No matrix
is applied here: GL transforms them (:mod:`compare.opengl.state`).

GL calls: :func:`upload` — ``glGenBuffers``, then per array ``glBindBuffer`` +
``glBufferData(GL_STATIC_DRAW)`` (``GL_ARRAY_BUFFER`` for attributes,
``GL_ELEMENT_ARRAY_BUFFER`` for indices); :meth:`Buffers.draw` — per attribute
``glEnableClientState`` + ``glBindBuffer`` + ``glVertexPointer`` / ``glNormalPointer`` /
``glColorPointer``, then ``glDrawElements(GL_TRIANGLES, n, GL_UNSIGNED_INT, 0)`` (indexed)
or ``glDrawArrays(GL_TRIANGLES, 0, n)``, then the client states disabled and the buffers
unbound; :meth:`Buffers.delete` — ``glDeleteBuffers``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["Buffers", "upload", "upload_mesh"]


@dataclass
class Buffers:
    """Buffer names of one object's arrays; ``count`` indices (or vertices) to draw."""

    positions: int
    normals: int | None
    colors: int | None
    indices: int | None
    count: int

    def draw(self) -> None:
        from OpenGL import GL
        GL.glEnableClientState(GL.GL_VERTEX_ARRAY)
        GL.glBindBuffer(GL.GL_ARRAY_BUFFER, self.positions)
        GL.glVertexPointer(3, GL.GL_FLOAT, 0, None)
        if self.normals is not None:
            GL.glEnableClientState(GL.GL_NORMAL_ARRAY)
            GL.glBindBuffer(GL.GL_ARRAY_BUFFER, self.normals)
            GL.glNormalPointer(GL.GL_FLOAT, 0, None)
        if self.colors is not None:
            GL.glEnableClientState(GL.GL_COLOR_ARRAY)
            GL.glBindBuffer(GL.GL_ARRAY_BUFFER, self.colors)
            GL.glColorPointer(4, GL.GL_FLOAT, 0, None)
        if self.indices is not None:
            GL.glBindBuffer(GL.GL_ELEMENT_ARRAY_BUFFER, self.indices)
            GL.glDrawElements(GL.GL_TRIANGLES, self.count, GL.GL_UNSIGNED_INT, None)
            GL.glBindBuffer(GL.GL_ELEMENT_ARRAY_BUFFER, 0)
        else:
            GL.glDrawArrays(GL.GL_TRIANGLES, 0, self.count)
        GL.glBindBuffer(GL.GL_ARRAY_BUFFER, 0)
        for state in (GL.GL_VERTEX_ARRAY, GL.GL_NORMAL_ARRAY, GL.GL_COLOR_ARRAY):
            GL.glDisableClientState(state)

    def delete(self) -> None:
        from OpenGL import GL
        names = [b for b in (self.positions, self.normals, self.colors, self.indices) if b is not None]
        GL.glDeleteBuffers(len(names), names)


def _buffer(target, array: np.ndarray) -> int:
    from OpenGL import GL
    name = int(GL.glGenBuffers(1))
    GL.glBindBuffer(target, name)
    GL.glBufferData(target, array.nbytes, array, GL.GL_STATIC_DRAW)
    GL.glBindBuffer(target, 0)
    return name


def upload(positions, normals=None, colors=None, faces=None) -> Buffers:
    """Upload (N, 3) positions, optional (N, 3) normals and (N, 4) colours (float32) and
    optional (M, 3) faces (uint32; without them every three vertices are a triangle)."""
    from OpenGL import GL
    f32 = lambda a: None if a is None else np.ascontiguousarray(a, dtype=np.float32)  # noqa: E731
    pos, nrm, col = f32(positions), f32(normals), f32(colors)
    return Buffers(
        positions=_buffer(GL.GL_ARRAY_BUFFER, pos),
        normals=None if nrm is None else _buffer(GL.GL_ARRAY_BUFFER, nrm),
        colors=None if col is None else _buffer(GL.GL_ARRAY_BUFFER, col),
        indices=None if faces is None else _buffer(GL.GL_ELEMENT_ARRAY_BUFFER,
                                                    np.ascontiguousarray(faces, dtype=np.uint32)),
        count=len(pos) if faces is None else int(np.size(faces)),
    )


def upload_mesh(mesh) -> Buffers:
    """A :class:`localmodel.geometry.Mesh` (object space) as indexed positions and normals."""
    return upload(mesh.positions, mesh.normals, faces=mesh.faces)
