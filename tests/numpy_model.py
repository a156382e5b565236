"""An independent float64 numpy evaluation of DESIGN.md section 3, for the tests.

Written from the specification (OpenGL 2.1 section 2.14.1), not from
``localmodel/lighting.py``: one point at a time in vectorised numpy, no term left out.
"""

from __future__ import annotations

import numpy as np


def _dot(a, b):
    return np.einsum("ij,ij->i", a, b)


def _unit(v):
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def gl_light(V, n, material, scene):
    """Primary and secondary (specular, or zeros) colours, unclamped, (N, 3) float64.

    V, n: (N, 3) eye-space points and normals (n used as given); material: a
    localmodel.Material; scene: a localmodel.Scene (its lights, light model, options).
    """
    V = np.asarray(V, np.float64)
    n = np.asarray(n, np.float64)
    if scene.options.normalize:
        n = _unit(n)
    a_m, d_m, s_m, e_m = (np.array(getattr(material, k)[:3]) for k in ("ambient", "diffuse", "specular", "emission"))
    shin = material.shininess
    c = np.broadcast_to(e_m + a_m * np.array(scene.light_model.ambient[:3]), V.shape).copy()
    spec_total = np.zeros_like(V)
    view = scene.camera.view
    E = _unit(-V) if scene.light_model.local_viewer else np.broadcast_to([0.0, 0.0, 1.0], V.shape)
    for li in scene.lights:
        p = li.eye_position(view)
        if p[3] != 0:
            VP = p[:3] / p[3] - V
            d = np.linalg.norm(VP, axis=1)
            L = VP / d[:, None]
            k0, k1, k2 = li.attenuation
            att = 1.0 / (k0 + k1 * d + k2 * d * d)
        else:
            L = np.broadcast_to(_unit(p[:3]), V.shape)
            att = np.ones(len(V))
        if li.spot_cutoff != 180.0:
            s_hat = li.eye_spot_direction(view)
            s_hat = s_hat / np.linalg.norm(s_hat)
            cos_a = -L @ s_hat
            inside = cos_a >= np.cos(np.radians(li.spot_cutoff))
            with np.errstate(invalid="ignore", divide="ignore"):
                powed = np.where(li.spot_exponent == 0, 1.0, np.maximum(cos_a, 0.0) ** li.spot_exponent)
            spot = np.where(inside, powed, 0.0)
        else:
            spot = np.ones(len(V))
        nL = _dot(n, L)
        if scene.options.specular == "blinn":
            h = _unit(L + E)
            cos_s = np.maximum(_dot(n, h), 0.0)
        else:
            R = 2.0 * nL[:, None] * n - L
            cos_s = np.maximum(_dot(R, E), 0.0)
        power = np.ones_like(cos_s) if shin == 0 else cos_s ** shin
        f = (nL > 0).astype(np.float64)
        a_i, d_i, s_i = (np.array(getattr(li, k)[:3]) for k in ("ambient", "diffuse", "specular"))
        w = (att * spot)[:, None]
        amb_diff = a_m * a_i + np.maximum(nL, 0.0)[:, None] * d_m * d_i
        spec = (f * power)[:, None] * s_m * s_i
        c += w * amb_diff
        spec_total += w * spec
    if scene.light_model.separate_specular:
        return c, spec_total
    return c + spec_total, np.zeros_like(c)


def gl_color(V, n, material, scene):
    """Final colour with GL's clamps (vertex colours, then the colour sum)."""
    p, s = gl_light(V, n, material, scene)
    if scene.options.clamp:
        p, s = np.clip(p, 0, 1), np.clip(s, 0, 1)
        return np.clip(p + s, 0, 1)
    return p + s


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
