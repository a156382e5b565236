"""An independent float64 numpy evaluation of docs/design.md §3, for the tests.

Written from the specification (OpenGL 2.1 section 2.14.1), not from
``localmodel/lighting/``: one point at a time in vectorised numpy, no term left out.
It reads the scene as plain data (:meth:`Scene.to_dict`: the light's ``position``,
``frame``, ``transform`` and ``spot_direction``, the camera's eye, center and up) and
builds the matrices itself, from the GL/GLU man pages, with none of
``localmodel.transforms`` or the Scene's ``view``/``modelview``/``eye_position``: a wrong
matrix there shows up as a wrong colour here.
"""

from __future__ import annotations

import math

import numpy as np


def _dot(a, b):
    return np.einsum("ij,ij->i", a, b)


def _unit(v):
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


# ---- Matrices, from the man pages (column vectors, M multiplies on the right) -------------

def gl_translate(x, y, z):
    """glTranslate(3G): [[1, 0, 0, x], [0, 1, 0, y], [0, 0, 1, z], [0, 0, 0, 1]]."""
    return np.array([[1.0, 0.0, 0.0, x], [0.0, 1.0, 0.0, y], [0.0, 0.0, 1.0, z], [0.0, 0.0, 0.0, 1.0]])


def gl_scale(x, y, z):
    """glScale(3G): diag(x, y, z, 1)."""
    return np.array([[x, 0.0, 0.0, 0.0], [0.0, y, 0.0, 0.0], [0.0, 0.0, z, 0.0], [0.0, 0.0, 0.0, 1.0]])


def gl_rotate(angle, x, y, z):
    """glRotate(3G): ``angle`` degrees about (x, y, z), normalised; c = cos, s = sin::

        x²(1−c)+c   xy(1−c)−zs  xz(1−c)+ys  0
        yx(1−c)+zs  y²(1−c)+c   yz(1−c)−xs  0
        xz(1−c)−ys  yz(1−c)+xs  z²(1−c)+c   0
        0           0           0           1
    """
    r = math.sqrt(x * x + y * y + z * z)
    if r == 0.0:
        return np.eye(4)
    x, y, z = x / r, y / r, z / r
    c, s = math.cos(math.radians(angle)), math.sin(math.radians(angle))
    C = 1.0 - c
    return np.array([[x * x * C + c, x * y * C - z * s, x * z * C + y * s, 0.0],
                     [y * x * C + z * s, y * y * C + c, y * z * C - x * s, 0.0],
                     [x * z * C - y * s, y * z * C + x * s, z * z * C + c, 0.0],
                     [0.0, 0.0, 0.0, 1.0]])


def glu_look_at(eye, center, up):
    """gluLookAt(3G): F = center − eye, f = F/‖F‖, UP' = up/‖up‖, s = f × UP', u = s' × f
    with s' = s/‖s‖ (the man page's own formula leaves s unnormalised; GLU normalises it),
    M = [[s', 0], [u, 0], [−f, 0], [0, 0, 0, 1]] (rows), and the result is
    M · glTranslate(−eye): rotate after moving the eye to the origin."""
    eye, center, up = (np.array(v, dtype=np.float64) for v in (eye, center, up))
    F = center - eye
    f = F / math.sqrt(F @ F)
    UP = up / math.sqrt(up @ up)
    s = np.array([f[1] * UP[2] - f[2] * UP[1], f[2] * UP[0] - f[0] * UP[2], f[0] * UP[1] - f[1] * UP[0]])
    s = s / math.sqrt(s @ s)
    u = np.array([s[1] * f[2] - s[2] * f[1], s[2] * f[0] - s[0] * f[2], s[0] * f[1] - s[1] * f[0]])
    M = np.eye(4)
    M[0, :3], M[1, :3], M[2, :3] = s, u, -f
    return M @ gl_translate(-eye[0], -eye[1], -eye[2])


def gl_mult_matrix(*m):
    """glMultMatrix(3G) of 16 numbers given row by row (GL's array is column-major: the
    transpose of this list)."""
    return np.array(m, dtype=np.float64).reshape(4, 4)


_CALLS = {"translate": gl_translate, "rotate": gl_rotate, "scale": gl_scale, "matrix": gl_mult_matrix}


def gl_calls(ops):
    """The matrix left by calling ``ops`` (``[{"translate": [x, y, z]}, {"rotate": [...]}, ...]``)
    in order on the identity: each call multiplies the current matrix on the right."""
    M = np.eye(4)
    for op in ops:
        (name, args), = op.items()
        M = M @ _CALLS[name](*args)
    return M


def view_matrix(scene):
    """World to eye: gluLookAt of the scene's camera."""
    cam = scene.to_dict()["camera"]
    return glu_look_at(cam["eye"], cam["center"], cam["up"])


def object_modelview(scene, index=0):
    """Object ``index`` to eye: the view, then its transform calls."""
    return view_matrix(scene) @ gl_calls(scene.to_dict()["objects"][index]["transform"])


def eye_lights(scene):
    """Each light's eye-space homogeneous position (4,) and spot direction (3,), as OpenGL
    takes them at glLightfv: times the modelview current then, view × its transform calls
    (frame "world", set after gluLookAt) or its transform calls alone (frame "eye")."""
    view = view_matrix(scene)
    out = []
    for li in scene.to_dict()["lights"]:
        M = gl_calls(li["transform"])
        if li["frame"] == "world":
            M = view @ M
        out.append((M @ np.array(li["position"], dtype=np.float64),
                    M[:3, :3] @ np.array(li["spot_direction"], dtype=np.float64)))
    return out


# ---- Lighting ---------------------------------------------------------------------------

def gl_light(V, n, material, scene):
    """Primary and secondary (specular, or zeros) colours, unclamped, (N, 3) float64.

    V, n: (N, 3) eye-space points and normals (n used as given); material: a
    localmodel.Material (or a dict of its fields); scene: a localmodel.Scene, read as
    plain data (:meth:`Scene.to_dict`).
    """
    d = scene.to_dict()
    model, options = d["light_model"], d["options"]
    m = material if isinstance(material, dict) else {k: getattr(material, k) for k in
                                                      ("ambient", "diffuse", "specular", "emission", "shininess")}
    V = np.asarray(V, np.float64)
    n = np.asarray(n, np.float64)
    if options["normalize"]:
        n = _unit(n)
    a_m, d_m, s_m, e_m = (np.array(m[k][:3]) for k in ("ambient", "diffuse", "specular", "emission"))
    shin = m["shininess"]
    c = np.broadcast_to(e_m + a_m * np.array(model["ambient"][:3]), V.shape).copy()
    spec_total = np.zeros_like(V)
    E = _unit(-V) if model["local_viewer"] else np.broadcast_to([0.0, 0.0, 1.0], V.shape)
    for li, (p, s_dir) in zip(d["lights"], eye_lights(scene)):
        if p[3] != 0:
            VP = p[:3] / p[3] - V
            dist = np.linalg.norm(VP, axis=1)
            L = VP / dist[:, None]
            k0, k1, k2 = li["attenuation"]
            att = 1.0 / (k0 + k1 * dist + k2 * dist * dist)
        else:
            L = np.broadcast_to(_unit(p[:3]), V.shape)
            att = np.ones(len(V))
        if li["spot_cutoff"] != 180.0:
            s_hat = s_dir / np.linalg.norm(s_dir)
            cos_a = -L @ s_hat
            # cos(90°) is 0 exactly (numpy's cos(π/2) is 6e-17, which would leave out the
            # points exactly 90° off the axis that OpenGL's ≥ comparison takes in)
            cos_cutoff = 0.0 if li["spot_cutoff"] == 90.0 else np.cos(np.radians(li["spot_cutoff"]))
            inside = cos_a >= cos_cutoff
            with np.errstate(invalid="ignore", divide="ignore"):
                powed = np.where(li["spot_exponent"] == 0, 1.0, np.maximum(cos_a, 0.0) ** li["spot_exponent"])
            spot = np.where(inside, powed, 0.0)
        else:
            spot = np.ones(len(V))
        nL = _dot(n, L)
        if options["specular"] == "blinn":
            h = _unit(L + E)
            cos_s = np.maximum(_dot(n, h), 0.0)
        else:
            R = 2.0 * nL[:, None] * n - L
            cos_s = np.maximum(_dot(R, E), 0.0)
        power = np.ones_like(cos_s) if shin == 0 else cos_s ** shin
        f = (nL > 0).astype(np.float64)
        a_i, d_i, s_i = (np.array(li[k][:3]) for k in ("ambient", "diffuse", "specular"))
        w = (att * spot)[:, None]
        amb_diff = a_m * a_i + np.maximum(nL, 0.0)[:, None] * d_m * d_i
        spec = (f * power)[:, None] * s_m * s_i
        c += w * amb_diff
        spec_total += w * spec
    if model["separate_specular"]:
        return c, spec_total
    return c + spec_total, np.zeros_like(c)


def gl_color(V, n, material, scene):
    """Final colour with GL's clamps (vertex colours, then the colour sum)."""
    p, s = gl_light(V, n, material, scene)
    if scene.to_dict()["options"]["clamp"]:
        p, s = np.clip(p, 0, 1), np.clip(s, 0, 1)
        return np.clip(p + s, 0, 1)
    return p + s


def _unit_or_zero(v):
    """v/|v|, and 0 for v = 0 (the documented result of renormalising a zero normal)."""
    length = np.linalg.norm(v, axis=-1, keepdims=True)
    return np.divide(v, length, out=np.zeros_like(v), where=length > 0)


def shade_visibility(scene, vis, mode):
    """What each shading mode must make of a visibility buffer's (face, b1, b2) per pixel
    sample, for a scene of one object lit one-sided: its vertices and normals put in eye space by this
    model's own matrices (normals by the inverse transpose), then flat = the provoking
    (last) vertex's colour, gouraud = the barycentric mix of the vertex colours, phong =
    the colour at the mixed position with the mixed normal renormalised (0 stays 0).
    Pixel centres only (samples = 1); (H, W, 3) float64, zero where uncovered."""
    M = object_modelview(scene)
    mesh = scene.objects[0].mesh
    P = mesh.positions @ M[:3, :3].T + M[:3, 3]
    N = mesh.normals @ np.linalg.inv(M[:3, :3])
    valid = np.asarray(vis.valid)
    face = mesh.faces[np.asarray(vis.prim)[valid]]
    b1, b2 = np.asarray(vis.b1, np.float64)[valid], np.asarray(vis.b2, np.float64)[valid]
    b = np.stack([1.0 - b1 - b2, b1, b2], axis=1)[..., None]
    material = scene.objects[0].material
    if mode == "flat":
        colour = gl_color(P[face[:, 2]], N[face[:, 2]], material, scene)
    elif mode == "gouraud":
        corners = [gl_color(P[face[:, k]], N[face[:, k]], material, scene) for k in range(3)]
        colour = sum(b[:, k] * corners[k] for k in range(3))
    else:
        colour = gl_color((b * P[face]).sum(axis=1), _unit_or_zero((b * N[face]).sum(axis=1)), material, scene)
    out = np.zeros((valid.size, 3))
    out[valid] = colour
    return out.reshape(scene.camera.height, scene.camera.width, 3)


def sphere_hits(camera, center, radius):
    """Exact ray-sphere hits for GL's pixel-centre rays (float64).

    Returns (mask (H, W) bool, points (H, W, 3), normals (H, W, 3)), eye space; ``center``
    is the sphere centre in eye space.
    """
    W, H = camera.width, camera.height
    j, i = np.meshgrid(np.arange(H), np.arange(W), indexing="ij")
    t = np.tan(np.radians(camera.fovy) / 2)
    x = (2 * (i + 0.5) / W - 1) * t * W / H
    y = (1 - 2 * (j + 0.5) / H) * t
    d = _unit(np.stack([x, y, -np.ones_like(x)], -1).reshape(-1, 3))
    c = np.asarray(center, np.float64)
    b = d @ c
    disc = b * b - (c @ c - radius * radius)
    hit = disc >= 0
    tt = b - np.sqrt(np.maximum(disc, 0))
    P = d * tt[:, None]
    N = (P - c) / radius
    return hit.reshape(H, W), P.reshape(H, W, 3), N.reshape(H, W, 3)
