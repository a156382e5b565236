"""Conformance: GLUT's teapot, a user's mesh and its simplified levels drawn by localmodel
and by real fixed-function OpenGL (Mesa's llvmpipe through ``compare.opengl.render_gl``).

Both draw the same triangles (``scene.objects[k].mesh``: freeglut's teapot with its
clockwise winding and provoking vertices, or the meshoptimizer output of a level of
detail). The rules are those of ``test_conformance_gl``: over pixels covered in both
images, at least 99.9 % within 1/255 (max channel) and none above 2/255; a pixel covered
in only one image must have its centre within ``EDGE_TOL`` px of a projected triangle
edge (GL snaps window coordinates to 2^-GL_SUBPIXEL_BITS px). Pixels whose centre lies
that close to an edge are left out of the colour comparison: there the two may have
rasterised different triangles (a tie on a shared edge), whose flat colours differ.

Skipped, loudly, only where no GL context can be created.
"""

from __future__ import annotations

import math
import sys
import warnings

import numpy as np
import pytest

import localmodel
from localmodel import geometry, lod

from compare import opengl
from meshes import bumpy, write_ply

_OK, _WHY = opengl.available()
if not _OK:
    _MSG = (f"CONFORMANCE NOT CHECKED: no OpenGL context could be created ({_WHY}); "
            "the teapot was NOT compared with fixed-function OpenGL")
    print("\n" + "!" * 78 + f"\n!!! {_MSG}\n" + "!" * 78, file=sys.stderr)
    warnings.warn(_MSG)
    pytest.skip(_MSG, allow_module_level=True)

TOL_PIXEL, TOL_SHARE, TOL_MAX = 1.0 / 255.0, 0.999, 2.0 / 255.0
_bits = opengl.subpixel_bits() if _OK else 8
EDGE_TOL = max(1e-4, 2.0 ** -_bits / math.sqrt(2.0))

MATERIAL = {"ambient": [0.15, 0.07, 0.04], "diffuse": [0.6, 0.28, 0.16], "specular": [0.8, 0.8, 0.8],
            "shininess": 60.0}


def teapot_doc(grid: int, size: int = 160, **obj) -> dict:
    return {
        "camera": {"eye": [0.1, 1.25, 3.5], "center": [0.1, 0.0, 0.0], "width": size, "height": size * 3 // 4,
                   "fovy": 40.0},
        "light_model": {"ambient": [0.2, 0.2, 0.2]},
        "lights": [{"position": [3.0, 2.0, 3.0, 1.0], "diffuse": [0.9, 0.9, 0.85], "specular": [1, 1, 1]},
                   {"position": [-3.0, 2.0, 2.0, 0.0], "diffuse": [0.25, 0.28, 0.35], "specular": [0.7, 0.75, 0.85]},
                   {"position": [0.0, 3.0, 1.0, 1.0], "spot_direction": [0.0, -1.0, -0.3], "spot_cutoff": 35.0,
                    "spot_exponent": 4.0, "attenuation": [1.0, 0.1, 0.02], "diffuse": [0.3, 0.3, 0.2],
                    "specular": [0.4, 0.4, 0.3]}],
        "objects": [{"shape": "teapot", "grid": grid, "material": MATERIAL,
                     "transform": [{"rotate": [-20.0, 0.0, 1.0, 0.0]}], **obj}],
    }


def _teapot_ply(tmp_path_factory):
    path = tmp_path_factory.mktemp("teapot") / "teapot.ply"
    tp = geometry.teapot(1.0, 8)
    write_ply(path, tp.positions, tp.faces, tp.normals)
    return path


def _bumpy_ply(tmp_path_factory):
    path = tmp_path_factory.mktemp("bumpy") / "bumpy.ply"
    write_ply(path, *bumpy(4))
    return path


CASES = {
    "builtin-teapot": lambda f: localmodel.load_scene("teapot"),                  # freeglut's grid 8, 640x480
    "teapot-grid-4": lambda f: localmodel.load_scene(teapot_doc(4)),
    "teapot-grid-20": lambda f: localmodel.load_scene(teapot_doc(20, size=192)),
    "teapot-two-sided": lambda f: localmodel.load_scene({**teapot_doc(12), "light_model": {"two_side": True}}),
    "teapot-ply-as-user-mesh": lambda f: localmodel.load_scene(str(_teapot_ply(f))),
    "bumpy-ply-simplified-2pct": lambda f: lod.with_detail(localmodel.load_scene(str(_bumpy_ply(f))), 0, 102),
    "bumpy-ply-simplified-20pct": lambda f: lod.with_detail(localmodel.load_scene(str(_bumpy_ply(f))), 0, 1024),
}


def window_edges(scene) -> tuple[np.ndarray, np.ndarray]:
    """Start and end (E, 2) of every drawn triangle edge in window coordinates (x right, y
    down, pixel centres at i + 0.5), triangles wholly in front of the near plane."""
    cam = scene.camera
    starts, ends = [], []
    for obj in scene.objects:
        m = obj.mesh
        mv = obj.modelview(cam.view)
        clip = np.c_[m.positions, np.ones(len(m.positions))] @ (cam.projection @ mv).T
        w = clip[:, 3]
        front = np.all(w[m.faces] >= cam.near, axis=1)
        ndc = clip[:, :2] / np.where(w > 0, w, 1.0)[:, None]
        xy = np.stack([(ndc[:, 0] + 1) / 2 * cam.width, (1 - ndc[:, 1]) / 2 * cam.height], -1)
        tri = xy[m.faces[front]]
        starts.append(tri.reshape(-1, 2))
        ends.append(np.roll(tri, -1, axis=1).reshape(-1, 2))
    return np.concatenate(starts), np.concatenate(ends)


def near_edges(scene, tol: float) -> np.ndarray:
    """(H, W) bool: pixel centres within ``tol`` px of a projected triangle edge."""
    H, W = scene.camera.height, scene.camera.width
    out = np.zeros((H, W), bool)
    a, b = window_edges(scene)
    lo = np.floor(np.minimum(a, b) - tol - 0.5).astype(int)
    hi = np.ceil(np.maximum(a, b) + tol - 0.5).astype(int)
    keep = (hi[:, 0] >= 0) & (hi[:, 1] >= 0) & (lo[:, 0] < W) & (lo[:, 1] < H)
    for p, q, l, h in zip(a[keep], b[keep], lo[keep], hi[keep]):
        x0, y0 = max(l[0], 0), max(l[1], 0)
        x1, y1 = min(h[0], W - 1), min(h[1], H - 1)
        ys, xs = np.mgrid[y0:y1 + 1, x0:x1 + 1]
        c = np.stack([xs + 0.5, ys + 0.5], -1)
        ab = q - p
        t = np.clip(((c - p) @ ab) / max(ab @ ab, 1e-300), 0.0, 1.0)
        d = np.linalg.norm(c - (p + t[..., None] * ab), axis=-1)
        out[y0:y1 + 1, x0:x1 + 1] |= d <= tol
    return out


@pytest.fixture(scope="module")
def scenes(tmp_path_factory):
    cache = {}

    def get(name):
        if name not in cache:
            cache[name] = CASES[name](tmp_path_factory)
        return cache[name]
    return get


@pytest.mark.parametrize("mode", ["gouraud", "flat"])
@pytest.mark.parametrize("name", list(CASES))
def test_teapot_and_meshes_match_opengl(scenes, name, mode):
    scene = scenes(name)
    rgb_gl, cov_gl = opengl.render_gl(scene, mode)
    img = localmodel.render(scene, mode, samples=1)
    cov_lm = localmodel.visibility(scene, 1).coverage > 0
    edge = near_edges(scene, EDGE_TOL)
    problems = []
    stray = (cov_gl ^ cov_lm) & ~edge
    if stray.any():
        r, c = np.argwhere(stray)[0]
        problems.append(f"{int(stray.sum())} pixels covered by one renderer only lie farther than {EDGE_TOL:.4f} px "
                        f"from every edge (first at row {r}, col {c})")
    same = cov_gl & cov_lm & ~edge
    assert same.sum() > 0.9 * cov_gl.sum() > 300, f"{name}: too few pixels to compare ({same.sum()})"
    d = np.abs(img.astype(np.float64) - rgb_gl.astype(np.float64)).max(axis=-1)[same]
    share = float(np.mean(d <= TOL_PIXEL))
    if share < TOL_SHARE or d.max() > TOL_MAX:
        problems.append(f"colour: {share:.5f} of {d.size} pixels within 1/255 (need {TOL_SHARE}), "
                        f"max {d.max() * 255:.2f}/255 (limit 2)")
    assert not problems, f"{name} [{mode}] vs {opengl.describe()}:\n  " + "\n  ".join(problems)


def test_the_cases_draw_what_they_say(scenes):
    # (not a GL check) the PLY teapot is freeglut's triangles; the levels are simplified
    np.testing.assert_array_equal(scenes("teapot-ply-as-user-mesh").objects[0].mesh.faces,
                                  geometry.teapot(1.0, 8).faces)
    assert len(scenes("builtin-teapot").objects[0].mesh.faces) == 3136
    for name, count in (("bumpy-ply-simplified-2pct", 102), ("bumpy-ply-simplified-20pct", 1024)):
        obj = scenes(name).objects[0]
        assert 0.95 * count <= len(obj.mesh.faces) <= count and len(obj.mesh_data.faces) == 5120
