"""An independent, scalar numpy rasterizer with llvmpipe's arithmetic (tests only).

Written apart from ``localmodel.raster`` and as directly as the sources it follows (Mesa
22.3: ``m_matrix.c`` matmul4, ``ffvertex_prog.c`` position transform, gallium
``draw_llvm.c`` viewport with a fused multiply-add, ``draw_pipe_clip.c`` clipping,
``lp_setup_tri.c`` snapping, area, fill rule and bounding box, ``lp_state_setup.c`` /
``lp_bld_interp.c`` depth plane, Z32_UNORM depth test LESS): one triangle at a time, its
bounding box's samples tested with int64 edge functions. Slow (seconds for 10⁴
triangles): for small scenes, and for checking the Dr.Jit rasterizer where no GL context
exists. Pixel centres only (one sample per pixel).
"""

from __future__ import annotations

import numpy as np

f32 = np.float32
_PLANES = np.array([[-1, 0, 0, 1], [1, 0, 0, 1], [0, -1, 0, 1], [0, 1, 0, 1], [0, 0, 1, 1], [0, 0, -1, 1]], f32)


def _fma32(a, b, c):
    """float32 fused multiply-add (the product is exact in float64)."""
    return (np.float64(a) * np.float64(b) + np.float64(c)).astype(f32)


def _mvp(P, MV):
    A, B = P.astype(f32), MV.astype(f32)
    out = np.zeros((4, 4), f32)
    for i in range(4):
        for j in range(4):
            acc = A[i, 0] * B[0, j]
            for k in range(1, 4):
                acc = acc + A[i, k] * B[k, j]
            out[i, j] = acc
    return out


def _clip_coords(pos, M):
    p = pos.astype(f32)
    out = np.empty((len(p), 4), f32)
    for i in range(4):
        t = p[:, 0] * M[i, 0]
        t = p[:, 1] * M[i, 1] + t
        t = p[:, 2] * M[i, 2] + t
        out[:, i] = M[i, 3] + t
    return out


def _window(clip, W, H):
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):   # vertices at w <= 0 are clipped
        oow = f32(1.0) / clip[..., 3]
        s = np.array([W / 2, H / 2, 0.5], f32)
        return np.stack([_fma32(clip[..., i] * oow, s[i], s[i]) for i in range(3)], -1)


def _outcode(c):
    x, y, z, w = c[0], c[1], c[2], c[3]
    return int(x > w) | int(x + w < 0) << 1 | int(y > w) << 2 | int(y + w < 0) << 3 | int(z + w < 0) << 4 | int(z > w) << 5


def _dot4(a, b):
    return ((a[0] * b[0] + a[1] * b[1]) + a[2] * b[2]) + a[3] * b[3]


def _clip(corners, mask, W, H):
    """gallium's do_clip_tri on one triangle: a list of window vertices, or []."""
    poly = [(c, w) for c, w in corners]                 # (clip coords, window coords or None)
    while mask and len(poly) >= 3:
        p = (mask & -mask).bit_length() - 1
        mask &= ~(1 << p)
        plane = _PLANES[p]
        out = []
        ring = poly + [poly[0]]
        dp_prev = _dot4(ring[0][0], plane)
        for i in range(1, len(ring)):
            prev, cur = ring[i - 1], ring[i]
            dp = _dot4(cur[0], plane)
            if not (np.isfinite(dp) and np.isfinite(dp_prev)):
                return []
            if dp_prev >= 0:
                out.append(prev)
                crossing = dp < 0
            else:
                crossing = not dp < 0
            if crossing:
                denom = f32(dp - dp_prev)
                from_cur = (-dp < dp_prev) if dp < 0 else not (-dp_prev < dp)
                t = f32(dp / denom) if from_cur else f32(-dp_prev / denom)
                o, n = (cur, prev) if from_cur else (prev, cur)
                out.append(((o[0] + t * (n[0] - o[0])).astype(f32), None))
            dp_prev = dp
        poly = out
    if len(poly) < 3:
        return []
    s = np.array([W / 2, H / 2, 0.5], f32)
    verts = []
    for c, w in poly:
        if w is None:
            oow = f32(1.0) / c[3]
            w = np.array([(c[i] * oow) * s[i] + s[i] for i in range(3)], f32)
        verts.append(w)
    return verts


def _depth_plane(v):
    x0c, y0c = v[0][0] - f32(0.5), v[0][1] - f32(0.5)
    dx01, dy01 = v[0][0] - v[1][0], v[0][1] - v[1][1]
    dx20, dy20 = v[2][0] - v[0][0], v[2][1] - v[0][1]
    with np.errstate(divide="ignore", invalid="ignore"):
        ooa = f32(1.0) / (dx01 * dy20 - dy01 * dx20)
    da01, da20 = v[0][2] - v[1][2], v[2][2] - v[0][2]
    dzdx = da01 * (dy20 * ooa) - da20 * (dy01 * ooa)
    dzdy = da20 * (dx01 * ooa) - da01 * (dx20 * ooa)
    return v[0][2] - (dzdx * x0c + dzdy * y0c), dzdx, dzdy


def rasterize(scene, subpixel_bits: int = 8):
    """(H, W) int64: the triangle (global face index) GL draws at each pixel centre, −1
    where none, rows from the top; and (H, W) bool: its facing."""
    cam = scene.camera
    W, H = cam.width, cam.height
    one = 1 << subpixel_bits
    clips, faces, base = [], [], 0
    for obj in scene.objects:
        clips.append(_clip_coords(obj.mesh.positions, _mvp(cam.projection, obj.modelview(cam.view))))
        faces.append(obj.mesh.faces + base)
        base += len(obj.mesh.positions)
    clip, F = np.concatenate(clips), np.concatenate(faces)
    win = _window(clip, W, H)
    depth = np.full((H, W), 2 ** 32, np.int64)
    prim = np.full((H, W), -1, np.int64)
    front = np.zeros((H, W), bool)
    for t, f in enumerate(F):
        codes = [_outcode(clip[k]) for k in f]
        if codes[0] & codes[1] & codes[2]:
            continue
        if codes[0] | codes[1] | codes[2]:
            verts = _clip([(clip[k], win[k]) for k in f], codes[0] | codes[1] | codes[2], W, H)
            pieces = [(verts[i - 1], verts[i], verts[0]) for i in range(2, len(verts))]
        else:
            pieces = [tuple(win[k] for k in f)]
        for v in pieces:
            X = [int(np.rint((p[0] - f32(0.5)) * f32(one))) for p in v]
            Y = [int(np.rint((p[1] - f32(0.5)) * f32(one))) for p in v]
            area = (X[0] - X[1]) * (Y[2] - Y[0]) - (X[2] - X[0]) * (Y[0] - Y[1])
            if area == 0:
                continue
            if area < 0:                                # llvmpipe: swap 0 and 1 (clockwise in y-up)
                X[0], X[1], Y[0], Y[1] = X[1], X[0], Y[1], Y[0]
                v = (v[1], v[0], v[2])
            x0, x1 = max(min(X) // one, 0), min((max(X) - 1) // one, W - 1)
            y0, y1 = max(min(Y) // one, 0), min((max(Y) - 1) // one, H - 1)
            a0, dzdx, dzdy = _depth_plane(v)
            for j in range(y0, y1 + 1):
                for i in range(x0, x1 + 1):
                    inside = True
                    for e in range(3):
                        n = (e + 1) % 3
                        dcdx, dcdy = Y[e] - Y[n], X[e] - X[n]
                        c = dcdx * X[e] - dcdy * Y[e] + (1 if dcdx < 0 or (dcdx == 0 and dcdy > 0) else 0)
                        inside &= c + dcdy * j * one - dcdx * i * one > 0
                    if not inside:
                        continue
                    z = _fma32(dzdy, f32(j), _fma32(dzdx, f32(i), a0))
                    z = min(max(float(z), 0.0), 1.0)
                    q = int(np.float64(np.float32(z)) * 2.0 ** 31)
                    r = H - 1 - j
                    if z < 1.0 and q < depth[r, i]:         # LESS: the first drawn keeps a tie
                        depth[r, i], prim[r, i], front[r, i] = q, t, area < 0
    return prim, front
