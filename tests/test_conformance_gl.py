"""Conformance: localmodel's images against real OpenGL (Mesa's llvmpipe, headless).

The oracle (``compare.opengl``) draws each scene through Mesa: flat and Gouraud by the
fixed-function pipeline (``render_gl``), per-pixel Phong by a GLSL 1.20 program over the
same fixed-function lighting state (``render_glsl``), every matrix built by GL/GLU from the
scene file (never copied from localmodel). For every scene and mode (``"gouraud"``,
``"flat"``, ``"phong"``; the seed's R.V specular in ``"phong"`` only), at pixel centres
(``samples=1``), with localmodel's visibility rasterized at the context's
``GL_SUBPIXEL_BITS``:

- coverage: the pixels covered in exactly one image are at most ``TOL_COVERAGE`` of the
  pixels GL covers, and so are the pixels both cover with a different triangle (GL's
  triangle ownership, from a second pass that draws each face's index);
- colour: over every pixel covered in both images, at least 99.9% have max-channel
  |difference| <= 1/255 and none has more than 2/255.

The cameras include non-square images and off-centre, tilted views, so that a wrong view
matrix or aspect ratio in localmodel fails here on colour.

If no GL context can be created the module is skipped, loudly: conformance was NOT
checked. That is the only allowed skip (and under ``CI=1`` it fails the run:
``tests/conftest.py``). Diagnosed discrepancies are strict xfails with the diagnosis as
the reason (``XFAIL``): the one left is Mesa's fixed-function pipeline's.
"""

from __future__ import annotations

import sys
import warnings

import numpy as np
import pytest

import localmodel
from localmodel import geometry

from compare import opengl

_OK, _WHY = opengl.available()
if not _OK:
    _MSG = f"CONFORMANCE NOT CHECKED: {_WHY}; localmodel was NOT compared with OpenGL"
    print("\n" + "!" * 78 + f"\n!!! {_MSG}\n" + "!" * 78, file=sys.stderr)
    warnings.warn(_MSG)
    pytest.skip(_MSG, allow_module_level=True)

MODES = ("gouraud", "flat", "phong")
FIXED_FUNCTION = ("gouraud", "flat")   # drawn by GL's fixed-function pipeline; "phong" by the GLSL program
TOL_PIXEL = 1.0 / 255.0     # per-pixel max-channel difference ...
TOL_SHARE = 0.999           # ... met by this share of the compared pixels
TOL_MAX = 2.0 / 255.0       # and never exceeded
TOL_COVERAGE = 1e-4         # pixels covered by one renderer only, or by different triangles
SUBPIXEL_BITS = opengl.subpixel_bits()   # window coordinates snap to 2^-bits pixel in GL


# ---- Geometry helpers -------------------------------------------------------------------

def sheet(n: int = 16, size: float = 4.0, bend: float = 0.0) -> dict:
    """An open n x n grid in the xy plane, front (+z) counter-clockwise; ``bend`` curls it
    into a trough z = bend·x² (normals from the surface), so both sides can be seen."""
    t = np.linspace(-size / 2, size / 2, n + 1)
    x, y = np.meshgrid(t, t, indexing="xy")
    z = bend * x ** 2
    pos = np.stack([x, y, z], -1).reshape(-1, 3)
    nrm = np.stack([-2 * bend * x, np.zeros_like(x), np.ones_like(x)], -1).reshape(-1, 3)
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    i, j = np.meshgrid(np.arange(n), np.arange(n), indexing="xy")
    v00 = (j * (n + 1) + i).ravel()
    v10, v01, v11 = v00 + 1, v00 + n + 1, v00 + n + 2
    faces = np.concatenate([np.stack([v00, v10, v11], 1), np.stack([v00, v11, v01], 1)])
    return {"shape": "mesh", "positions": pos, "normals": nrm, "faces": faces}


def dome(slices: int = 20, stacks: int = 12) -> dict:
    """The upper half (z >= 0) of glutSolidSphere(1): open at z = 0, its inside visible."""
    m = geometry.sphere(1.0, slices, stacks)
    keep = np.all(m.positions[m.faces][:, :, 2] >= -1e-9, axis=1)
    used = np.unique(m.faces[keep])
    remap = np.full(len(m.positions), -1)
    remap[used] = np.arange(len(used))
    return {"shape": "mesh", "positions": m.positions[used], "normals": m.normals[used],
            "faces": remap[m.faces[keep]]}


def camera(eye, center=(0.0, 0.0, 0.0), size=128, fovy=40.0, **kw) -> dict:
    return {"eye": list(eye), "center": list(center), "width": size, "height": size, "fovy": fovy, **kw}


def mat(diffuse, ambient=None, specular=(0.0, 0.0, 0.0), shininess=0.0, emission=(0.0, 0.0, 0.0)) -> dict:
    return {"ambient": list(ambient if ambient is not None else np.multiply(diffuse, 0.5)),
            "diffuse": list(diffuse), "specular": list(specular), "emission": list(emission),
            "shininess": shininess}


# ---- Scenes: each a dict for localmodel.load_scene, with the features it covers ---------

SCENES: dict[str, callable] = {}


def scene(fn):
    SCENES[fn.__name__] = fn
    return fn


@scene
def ambient_emission():
    # emission, global ambient, per-light ambient/diffuse/specular, a directional light,
    # several objects with different materials, an unlit object
    return {
        "camera": camera((0.6, 0.9, 5.0), size=128),
        "light_model": {"ambient": [0.3, 0.25, 0.15, 1.0]},
        "lights": [{"position": [1.0, 1.5, 1.0, 0.0], "ambient": [0.1, 0.15, 0.3],
                    "diffuse": [0.7, 0.6, 0.5], "specular": [0.6, 0.6, 0.5]}],
        "objects": [
            {"shape": "sphere", "radius": 0.7, "slices": 20, "stacks": 14,
             "transform": [{"translate": [-0.8, 0.3, 0.0]}],
             "material": mat((0.6, 0.2, 0.2), specular=(0.5, 0.5, 0.5), shininess=30.0,
                             emission=(0.1, 0.05, 0.0))},
            {"shape": "cube", "size": 0.9,
             "transform": [{"translate": [0.9, 0.4, -0.3]}, {"rotate": [33.0, 0.4, 1.0, 0.2]}],
             "material": mat((0.2, 0.5, 0.7), ambient=(0.3, 0.3, 0.1), emission=(0.0, 0.1, 0.2))},
            {"shape": "torus", "inner": 0.15, "outer": 0.45, "sides": 12, "rings": 20,
             "transform": [{"translate": [0.1, -0.9, 0.2]}, {"rotate": [-60.0, 1.0, 0.1, 0.0]}],
             "material": mat((0.3, 0.6, 0.2), specular=(0.3, 0.4, 0.3), shininess=8.0)},
            {"shape": "sphere", "radius": 0.2, "slices": 10, "stacks": 8, "lit": False,
             "color": [0.9, 0.8, 0.1], "transform": [{"translate": [1.2, -0.9, 0.5]}]},
        ],
    }


@scene
def attenuation_w1():
    # positional lights (w = 1) with constant, linear and quadratic attenuation
    return {
        "camera": camera((0.0, 1.0, 5.0), size=128, fovy=45.0),
        "light_model": {"ambient": [0.05, 0.05, 0.05]},
        "lights": [
            {"position": [1.5, 1.0, 1.8, 1.0], "attenuation": [0.4, 0.35, 0.25],
             "ambient": [0.2, 0.1, 0.1], "diffuse": [1.0, 0.9, 0.8], "specular": [1.0, 1.0, 1.0]},
            {"position": [-2.0, -0.5, 0.8, 1.0], "attenuation": [0.2, 0.0, 0.6],
             "diffuse": [0.3, 0.5, 1.0], "specular": [0.4, 0.6, 1.0]},
        ],
        "objects": [
            {"shape": "torus", "inner": 0.3, "outer": 0.8, "sides": 16, "rings": 24,
             "transform": [{"rotate": [-65.0, 1.0, 0.0, 0.0]}],
             "material": mat((0.8, 0.8, 0.8), specular=(0.7, 0.7, 0.7), shininess=20.0)},
            {"shape": "sphere", "radius": 0.45, "slices": 18, "stacks": 12,
             "transform": [{"translate": [0.0, 0.0, 0.3]}],
             "material": mat((0.9, 0.6, 0.3), specular=(0.5, 0.5, 0.5), shininess=50.0)},
        ],
    }


@scene
def homogeneous_w():
    # positional lights with w = 2 and w = 0.5 (divided by w), with attenuation
    return {
        "camera": camera((0.3, 0.5, 4.5), size=112),
        "lights": [
            {"position": [2.0, 2.0, 4.0, 2.0], "attenuation": [0.3, 0.4, 0.2],
             "diffuse": [1.0, 0.8, 0.6], "specular": [1.0, 1.0, 1.0]},
            {"position": [-0.6, -0.25, 0.5, 0.5], "attenuation": [0.5, 0.2, 0.3],
             "diffuse": [0.4, 0.6, 1.0], "specular": [0.5, 0.5, 1.0]},
        ],
        "objects": [
            {"shape": "sphere", "radius": 1.0, "slices": 24, "stacks": 16,
             "transform": [{"rotate": [20.0, 1.0, 0.0, 0.0]}],
             "material": mat((0.8, 0.8, 0.8), specular=(0.6, 0.6, 0.6), shininess=15.0)},
        ],
    }


@scene
def spot_exponent0():
    # spotlights with cutoff < 90 and exponent 0 (hard cone), on an open sheet
    return {
        "camera": camera((0.0, -3.5, 4.0), size=128, fovy=45.0),
        "light_model": {"ambient": [0.1, 0.1, 0.1]},
        "lights": [
            {"position": [0.3, 0.2, 2.0, 1.0], "spot_direction": [0.15, -0.1, -1.0],
             "spot_cutoff": 30.0, "spot_exponent": 0.0,
             "diffuse": [1.0, 0.9, 0.7], "specular": [0.8, 0.8, 0.8]},
            {"position": [-1.0, 0.8, 1.5, 1.0], "spot_direction": [-0.2, 0.3, -1.0],
             "spot_cutoff": 15.0, "spot_exponent": 0.0, "attenuation": [1.0, 0.1, 0.0],
             "diffuse": [0.2, 0.5, 1.0], "specular": [0.2, 0.5, 1.0]},
        ],
        "objects": [
            {**sheet(28, 4.0), "transform": [{"rotate": [7.0, 0.0, 0.0, 1.0]}],
             "material": mat((0.8, 0.8, 0.8), specular=(0.4, 0.4, 0.4), shininess=10.0)},
        ],
    }


@scene
def spot_exponent():
    # spotlights with exponent > 0 (10 and 64), cutoffs 45 and 60, attenuation
    return {
        "camera": camera((0.5, -3.0, 4.0), size=128, fovy=45.0),
        "light_model": {"ambient": [0.05, 0.05, 0.05]},
        "lights": [
            {"position": [0.0, 0.0, 2.5, 1.0], "spot_direction": [0.1, 0.05, -1.0],
             "spot_cutoff": 45.0, "spot_exponent": 10.0, "attenuation": [0.8, 0.1, 0.05],
             "diffuse": [1.0, 0.8, 0.6], "specular": [1.0, 1.0, 1.0]},
            {"position": [1.2, 1.0, 1.2, 1.0], "spot_direction": [-1.0, -0.8, -0.8],
             "spot_cutoff": 60.0, "spot_exponent": 64.0,
             "diffuse": [0.3, 1.0, 0.4], "specular": [0.3, 1.0, 0.4]},
        ],
        "objects": [
            {**sheet(24, 4.0), "material": mat((0.7, 0.7, 0.7))},
            {"shape": "sphere", "radius": 0.5, "slices": 20, "stacks": 14,
             "transform": [{"translate": [-0.3, 0.2, 0.5]}],
             "material": mat((0.8, 0.8, 0.8), specular=(0.8, 0.8, 0.8), shininess=40.0)},
        ],
    }


@scene
def spot_directional():
    # spot cutoff on directional lights (w = 0): one inside its cone (exponent 5), one outside
    return {
        "camera": camera((0.4, 0.6, 4.0), size=96),
        "lights": [
            {"position": [0.0, 0.0, 1.0, 0.0], "spot_direction": [0.0, 0.3, -1.0],
             "spot_cutoff": 40.0, "spot_exponent": 5.0,
             "diffuse": [1.0, 0.7, 0.5], "specular": [1.0, 1.0, 1.0]},
            {"position": [1.0, 0.0, 0.2, 0.0], "spot_direction": [0.0, 0.0, -1.0],
             "spot_cutoff": 40.0, "diffuse": [0.0, 1.0, 0.0], "specular": [0.0, 1.0, 0.0]},
            {"position": [-1.0, 1.0, 0.5, 0.0], "spot_direction": [0.9, -0.8, -0.5],
             "spot_cutoff": 20.0, "spot_exponent": 0.0, "diffuse": [0.2, 0.3, 0.9]},
        ],
        "objects": [
            {"shape": "sphere", "radius": 1.0, "slices": 24, "stacks": 16,
             "material": mat((0.8, 0.8, 0.8), specular=(0.6, 0.6, 0.6), shininess=20.0)},
        ],
    }


def _shininess_row(local_viewer: bool) -> dict:
    spheres = [
        {"shape": "sphere", "radius": 0.4, "slices": 20, "stacks": 14,
         "transform": [{"translate": [x, 0.15 * k - 0.2, -0.2 * k]}, {"rotate": [17.0 * k, 0.3, 1.0, 0.0]}],
         "material": mat((0.5, 0.3, 0.2), specular=(0.8, 0.8, 0.8), shininess=s)}
        for k, (x, s) in enumerate(zip((-1.5, -0.5, 0.5, 1.5), (0.0, 3.0, 30.0, 128.0)))
    ]
    return {
        "camera": camera((0.0, 0.4, 3.6), size=160, fovy=60.0),
        "light_model": {"ambient": [0.1, 0.1, 0.1], "local_viewer": local_viewer},
        "lights": [
            {"position": [0.5, 1.0, 1.5, 1.0], "diffuse": [0.8, 0.8, 0.8], "specular": [1.0, 1.0, 1.0]},
            {"position": [-1.0, 0.3, 0.6, 0.0], "diffuse": [0.2, 0.2, 0.4], "specular": [0.5, 0.5, 0.9]},
        ],
        "objects": spheres,
    }


@scene
def shininess_local_viewer():
    # Blinn specular with shininess 0, 3, 30, 128 and a local viewer, close camera
    return _shininess_row(True)


@scene
def shininess_infinite_viewer():
    # Blinn specular with shininess 0, 3, 30, 128 and an infinite viewer (E = (0, 0, 1))
    return _shininess_row(False)


def _separate(clamp: bool) -> dict:
    return {
        "camera": camera((0.0, 0.5, 4.0), size=112),
        "light_model": {"ambient": [0.2, 0.2, 0.2], "separate_specular": True},
        "options": {"clamp": clamp},
        "lights": [
            {"position": [1.0, 1.5, 2.0, 1.0], "diffuse": [1.0, 0.7, 0.4], "specular": [1.0, 1.0, 1.0]},
            {"position": [-1.5, 0.0, 1.0, 0.0], "diffuse": [0.3, 0.3, 0.8], "specular": [0.6, 0.6, 1.2]},
        ],
        "objects": [
            {"shape": "sphere", "radius": 0.8, "slices": 24, "stacks": 16,
             "transform": [{"translate": [-0.5, 0.0, 0.0]}],
             "material": mat((0.9, 0.5, 0.2), specular=(0.9, 0.9, 0.9), shininess=12.0)},
            {"shape": "torus", "inner": 0.2, "outer": 0.5, "sides": 12, "rings": 20,
             "transform": [{"translate": [0.9, 0.1, 0.2]}, {"rotate": [50.0, 1.0, 0.5, 0.0]}],
             "material": mat((0.2, 0.8, 0.6), specular=(1.0, 0.8, 0.8), shininess=5.0)},
        ],
    }


@scene
def separate_specular():
    # GL_SEPARATE_SPECULAR_COLOR with clamping: specular sum clamped on its own, added last
    return _separate(True)


@scene
def separate_specular_hdr():
    # GL_SEPARATE_SPECULAR_COLOR without clamping (clamp = false)
    return _separate(False)


def _two_sided(two_side: bool) -> dict:
    return {
        "camera": camera((0.6, -2.2, -1.6), center=(0.0, 0.0, 0.3), size=128, fovy=50.0),
        "light_model": {"ambient": [0.15, 0.15, 0.15], "two_side": two_side},
        "lights": [
            {"position": [0.2, -0.3, 0.4, 1.0], "attenuation": [0.6, 0.3, 0.0],
             "diffuse": [1.0, 1.0, 0.9], "specular": [1.0, 1.0, 1.0]},
            {"position": [0.5, -1.0, -1.0, 0.0], "diffuse": [0.4, 0.4, 0.5], "specular": [0.5, 0.5, 0.5]},
        ],
        "objects": [
            {**dome(20, 12), "transform": [{"rotate": [12.0, 0.0, 0.0, 1.0]}],
             "material": mat((0.8, 0.3, 0.2), specular=(0.6, 0.6, 0.6), shininess=25.0),
             "back": mat((0.2, 0.4, 0.9), ambient=(0.1, 0.2, 0.4), specular=(0.9, 0.9, 0.3), shininess=6.0,
                         emission=(0.0, 0.05, 0.0))},
            {**sheet(10, 1.6, bend=0.6), "transform": [{"translate": [1.4, 0.0, -0.3]},
                                                       {"rotate": [80.0, 1.0, 0.0, 0.0]}],
             "material": mat((0.6, 0.7, 0.3)),
             "back": mat((0.7, 0.2, 0.7), specular=(0.5, 0.5, 0.5), shininess=0.0)},
        ],
    }


@scene
def two_sided():
    # two-sided lighting: back faces of an open dome and a curled sheet use the back material and -n
    return _two_sided(True)


@scene
def one_sided_back_faces():
    # two_side off: back faces seen through the opening are lit with the front material and n
    return _two_sided(False)


def _nonuniform(normalize: bool) -> dict:
    return {
        "camera": camera((0.5, 0.8, 4.5), size=128),
        "options": {"normalize": normalize},
        "lights": [
            {"position": [1.0, 2.0, 2.0, 1.0], "diffuse": [0.9, 0.8, 0.7], "specular": [0.8, 0.8, 0.8]},
            {"position": [-1.0, -0.5, 1.0, 0.0], "diffuse": [0.2, 0.3, 0.6], "specular": [0.3, 0.3, 0.6]},
        ],
        "objects": [
            {"shape": "sphere", "radius": 0.7, "slices": 24, "stacks": 16,
             "transform": [{"translate": [-0.8, 0.2, 0.0]}, {"rotate": [30.0, 0.0, 0.0, 1.0]},
                           {"scale": [1.6, 0.6, 1.0]}],
             "material": mat((0.8, 0.6, 0.4), specular=(0.7, 0.7, 0.7), shininess=20.0)},
            {"shape": "torus", "inner": 0.2, "outer": 0.5, "sides": 14, "rings": 22,
             "transform": [{"translate": [0.9, -0.3, 0.0]}, {"scale": [0.7, 1.5, 0.5]},
                           {"rotate": [-50.0, 1.0, 0.0, 0.0]}],
             "material": mat((0.3, 0.7, 0.8), specular=(0.5, 0.5, 0.5), shininess=10.0)},
        ],
    }


@scene
def normalize_on():
    # GL_NORMALIZE on with non-uniform scale transforms
    return _nonuniform(True)


@scene
def normalize_off():
    # GL_NORMALIZE off with non-uniform scale transforms (non-unit normals used as given)
    return _nonuniform(False)


@scene
def matrix_transform():
    # glMultMatrixd of a sheared affine matrix (a glTF node's or a Mitsuba to_world), between
    # glTranslate and glRotate calls
    d = _nonuniform(True)
    d["objects"][0]["transform"] = [{"translate": [-0.8, 0.2, 0.0]},
                                    {"matrix": [[1.3, 0.4, 0.0, 0.1], [0.0, 0.7, 0.2, 0.0],
                                                [0.3, 0.0, 0.9, -0.2], [0.0, 0.0, 0.0, 1.0]]},
                                    {"rotate": [30.0, 0.0, 0.0, 1.0]}]
    return d


def _bright(clamp: bool) -> dict:
    return {
        "camera": camera((0.0, 0.6, 4.5), size=112),
        "light_model": {"ambient": [0.4, 0.4, 0.4]},
        "options": {"clamp": clamp},
        "lights": [
            {"position": [1.5, 1.5, 2.0, 1.0], "ambient": [0.5, 0.5, 0.5],
             "diffuse": [2.5, 2.0, 1.5], "specular": [3.0, 3.0, 3.0]},
            {"position": [-1.0, 0.0, 0.5, 0.0], "diffuse": [0.5, 1.8, 2.2]},
        ],
        "objects": [
            {"shape": "sphere", "radius": 0.8, "slices": 24, "stacks": 16,
             "transform": [{"translate": [-0.4, 0.0, 0.0]}],
             "material": mat((0.7, 0.7, 0.7), specular=(0.8, 0.8, 0.8), shininess=10.0,
                             emission=(0.2, 0.0, 0.0))},
            {"shape": "cube", "size": 0.5, "lit": False, "color": [1.5, 0.4, 2.0],
             "transform": [{"translate": [1.1, 0.5, 0.0]}, {"rotate": [30.0, 1.0, 1.0, 0.0]}]},
            {"shape": "sphere", "radius": 0.3, "slices": 12, "stacks": 8, "lit": False,
             "color": [0.2, 0.9, 0.4], "transform": [{"translate": [1.0, -0.6, 0.2]}]},
        ],
    }


@scene
def clamp_off_hdr():
    # clamp = false: light colours > 1 give values above 1; an unlit colour above 1
    return _bright(False)


@scene
def clamp_on_bright():
    # clamp = true with the same over-bright lights and unlit colour (GL clamps to [0, 1])
    return _bright(True)


@scene
def light_frames():
    # light frames: "world" fixed, "world" with its own transform (moving), "eye" (and eye + transform)
    return {
        "camera": camera((2.5, 1.8, 4.0), size=128, fovy=35.0),
        "light_model": {"ambient": [0.1, 0.1, 0.1]},
        "lights": [
            {"position": [2.0, 3.0, 2.0, 1.0], "frame": "world",
             "diffuse": [0.8, 0.2, 0.2], "specular": [1.0, 0.3, 0.3]},
            {"position": [2.5, 0.5, 0.0, 1.0], "frame": "world",
             "transform": [{"rotate": [70.0, 0.0, 1.0, 0.0]}, {"translate": [0.0, 0.3, 0.0]}],
             "spot_direction": [-1.0, -0.2, 0.0], "spot_cutoff": 35.0, "spot_exponent": 2.0,
             "diffuse": [0.2, 0.8, 0.2], "specular": [0.3, 1.0, 0.3]},
            {"position": [0.0, 0.0, 0.0, 1.0], "frame": "eye", "attenuation": [0.5, 0.1, 0.02],
             "diffuse": [0.2, 0.2, 0.8], "specular": [0.3, 0.3, 1.0]},
            {"position": [0.0, 1.0, 0.3, 0.0], "frame": "eye",
             "transform": [{"rotate": [-40.0, 0.0, 0.0, 1.0]}],
             "diffuse": [0.3, 0.3, 0.1], "specular": [0.2, 0.2, 0.1]},
        ],
        "objects": [
            {"shape": "cube", "size": 1.1, "transform": [{"translate": [-0.8, 0.0, 0.0]},
                                                        {"rotate": [30.0, 0.0, 1.0, 0.0]}],
             "material": mat((0.8, 0.8, 0.8), specular=(0.6, 0.6, 0.6), shininess=20.0)},
            {"shape": "sphere", "radius": 0.6, "slices": 20, "stacks": 14,
             "transform": [{"translate": [0.8, 0.0, 0.0]}],
             "material": mat((0.8, 0.8, 0.8), specular=(0.8, 0.8, 0.8), shininess=40.0)},
        ],
    }


@scene
def eight_lights():
    # 8 lights of every kind at once (directional, w = 1, w = 2, spots, attenuation, frames),
    # local viewer, separate specular, several objects and materials
    lights = [
        {"position": [1.0, 1.0, 1.0, 0.0], "diffuse": [0.3, 0.2, 0.1], "specular": [0.3, 0.3, 0.3],
         "ambient": [0.05, 0.05, 0.05]},
        {"position": [-2.0, 1.0, 1.0, 1.0], "attenuation": [0.5, 0.2, 0.1], "diffuse": [0.1, 0.4, 0.2]},
        {"position": [4.0, -2.0, 4.0, 2.0], "attenuation": [0.3, 0.1, 0.1], "diffuse": [0.4, 0.1, 0.3],
         "specular": [0.5, 0.2, 0.4]},
        {"position": [0.0, 2.0, 1.0, 1.0], "spot_direction": [0.0, -1.0, -0.5], "spot_cutoff": 50.0,
         "spot_exponent": 3.0, "diffuse": [0.3, 0.3, 0.0], "specular": [0.6, 0.6, 0.0]},
        {"position": [0.0, 0.0, 0.0, 1.0], "frame": "eye", "attenuation": [1.0, 0.05, 0.0],
         "diffuse": [0.1, 0.1, 0.3], "specular": [0.2, 0.2, 0.4]},
        {"position": [0.0, -1.0, 0.3, 0.0], "spot_direction": [0.0, 1.0, -0.2], "spot_cutoff": 60.0,
         "diffuse": [0.2, 0.0, 0.2]},
        {"position": [1.5, 0.0, 0.0, 1.0], "transform": [{"rotate": [120.0, 0.0, 1.0, 0.0]}],
         "ambient": [0.05, 0.0, 0.05], "diffuse": [0.0, 0.3, 0.3], "specular": [0.0, 0.5, 0.5]},
        {"position": [0.5, 0.5, 3.0, 0.5], "spot_direction": [-0.1, -0.1, -1.0], "spot_cutoff": 12.0,
         "spot_exponent": 0.0, "attenuation": [0.2, 0.05, 0.01], "diffuse": [0.5, 0.5, 0.5],
         "specular": [0.5, 0.5, 0.5]},
    ]
    return {
        "camera": camera((0.4, 0.9, 4.2), size=128),
        "light_model": {"ambient": [0.1, 0.1, 0.1], "local_viewer": True, "separate_specular": True},
        "lights": lights,
        "objects": [
            {"shape": "torus", "inner": 0.25, "outer": 0.7, "sides": 16, "rings": 24,
             "transform": [{"rotate": [-70.0, 1.0, 0.0, 0.0]}],
             "material": mat((0.8, 0.8, 0.8), specular=(0.7, 0.7, 0.7), shininess=16.0)},
            {"shape": "sphere", "radius": 0.35, "slices": 16, "stacks": 12,
             "material": mat((0.9, 0.9, 0.5), specular=(1.0, 1.0, 1.0), shininess=60.0)},
            {"shape": "cube", "size": 0.4, "transform": [{"translate": [1.2, 0.7, 0.0]},
                                                        {"rotate": [40.0, 1.0, 1.0, 1.0]}],
             "material": mat((0.5, 0.5, 0.9), specular=(0.5, 0.5, 0.5), shininess=4.0)},
        ],
    }


_MESA_SHININESS0 = (
    "ORACLE (Mesa 22.3) BUG, not localmodel: with material shininess 0 and a light that is "
    "attenuated (k != (1,0,0)) or a spotlight, Mesa's ffvertex_prog.c build_lighting writes "
    "DP3 n.L into all four components of `dots` and then emits LIT (not emit_degenerate_lit), "
    "so LIT's exponent is n.L: the specular factor is (n.L)^(n.L) instead of GL 2.1's "
    "(n.h)^0 = 1. Confirmed to 4e-8 per vertex; localmodel follows the GL 2.1 specification.")


@scene
def shininess0_attenuated():
    # shininess 0 under an attenuated positional light and a spotlight (0^0 = 1: specular
    # is s_m*s_l wherever n.L > 0) -- see _MESA_SHININESS0
    return {
        "camera": camera((0.5, 0.8, 4.0), size=96),
        "lights": [
            {"position": [1.0, 1.5, 2.0, 1.0], "attenuation": [1.0, 0.2, 0.05],
             "diffuse": [0.5, 0.5, 0.5], "specular": [0.8, 0.8, 0.8]},
            {"position": [-1.5, 0.5, 1.5, 1.0], "spot_direction": [1.5, -0.5, -1.5],
             "spot_cutoff": 40.0, "spot_exponent": 2.0, "diffuse": [0.2, 0.2, 0.5],
             "specular": [0.4, 0.4, 0.8]},
        ],
        "objects": [
            {"shape": "sphere", "radius": 0.9, "slices": 20, "stacks": 14,
             "material": mat((0.5, 0.4, 0.3), specular=(0.6, 0.6, 0.6), shininess=0.0)},
        ],
    }


# ---- Cameras: non-square images, off-centre eyes, tilted up vectors --------------------
# The eye is off the origin and off every axis, the center off the axes, the up vector
# tilted, and the objects stand before a wall of two large triangles under close lights,
# so that the image has steep colour gradients everywhere. A wrong view matrix (gluLookAt's
# rotation and translation in the wrong order moves the eye by R·eye − eye: a few pixels
# here) or aspect ratio in localmodel then leaves two overlapping images that differ in
# colour on the same triangles, instead of an empty comparison.

def wall(size: float) -> dict:
    """A square of two triangles in the xy plane, front +z, whose origin lies deep inside
    one of them (0.35·size from the diagonal, 0.25·size from the sides): placed at the
    point a camera looks at, it fills the view with one triangle, which a slightly wrong
    camera still sees (so the pixels compare the same triangle)."""
    d = sheet(1, size)
    return {**d, "positions": d["positions"] + [-size / 4.0, size / 4.0, 0.0]}


@scene
def camera_wide_off_centre():
    # 160x120 (W/H = 4/3); a wall, a sphere and a cube under an attenuated positional light,
    # a spotlight and a directional light; local viewer
    return {
        "camera": {"eye": [0.35, -0.2, 0.25], "center": [1.1, 0.7, -4.6], "up": [0.3, 1.0, 0.1],
                   "fovy": 40.0, "width": 160, "height": 120},
        "light_model": {"ambient": [0.1, 0.1, 0.1], "local_viewer": True},
        "lights": [
            {"position": [2.0, 1.6, -4.2, 1.0], "attenuation": [0.2, 0.3, 0.15],
             "diffuse": [1.0, 0.85, 0.7], "specular": [1.0, 1.0, 1.0]},
            {"position": [0.0, 2.0, -3.5, 1.0], "spot_direction": [0.4, -0.5, -1.0], "spot_cutoff": 30.0,
             "spot_exponent": 6.0, "diffuse": [0.3, 0.5, 1.0], "specular": [0.3, 0.5, 1.0]},
            {"position": [-0.5, 1.0, 0.8, 0.0], "diffuse": [0.15, 0.15, 0.1]},
        ],
        "objects": [
            {**wall(30.0), "transform": [{"translate": [1.1, 0.7, -6.5]}, {"rotate": [10.0, 0.0, 1.0, 0.0]}],
             "material": mat((0.7, 0.7, 0.6), specular=(0.5, 0.5, 0.5), shininess=12.0)},
            {"shape": "sphere", "radius": 0.7, "slices": 16, "stacks": 12,
             "transform": [{"translate": [1.4, 1.0, -4.9]}],
             "material": mat((0.8, 0.4, 0.3), specular=(0.7, 0.7, 0.7), shininess=30.0)},
            {"shape": "cube", "size": 0.8, "transform": [{"translate": [0.4, 0.2, -4.3]},
                                                        {"rotate": [25.0, 0.3, 1.0, 0.0]}],
             "material": mat((0.3, 0.7, 0.5), specular=(0.4, 0.4, 0.4), shininess=8.0)},
        ],
    }


@scene
def camera_tall_rolled():
    # 90x200 (W/H = 0.45), up rolled well off vertical; a torus and a box scaled non-uniformly
    # (GL_NORMALIZE) before a wall; local viewer, an eye-frame light
    return {
        "camera": {"eye": [-0.3, 0.4, 0.2], "center": [-1.2, -0.6, -4.0], "up": [-0.5, 1.0, 0.3],
                   "fovy": 50.0, "width": 90, "height": 200},
        "light_model": {"ambient": [0.08, 0.08, 0.1], "local_viewer": True},
        "options": {"normalize": True},
        "lights": [
            {"position": [-0.6, 0.4, -4.8, 1.0], "attenuation": [0.2, 0.4, 0.2],
             "diffuse": [1.0, 0.9, 0.8], "specular": [1.0, 1.0, 1.0]},
            {"position": [0.3, 0.5, 0.0, 1.0], "frame": "eye", "attenuation": [0.5, 0.1, 0.0],
             "diffuse": [0.2, 0.3, 0.6], "specular": [0.3, 0.3, 0.6]},
        ],
        "objects": [
            {"shape": "torus", "inner": 0.2, "outer": 0.5, "sides": 12, "rings": 18,
             "transform": [{"translate": [-1.2, -0.2, -4.2]}, {"rotate": [-35.0, 1.0, 0.2, 0.0]}],
             "material": mat((0.8, 0.7, 0.3), specular=(0.8, 0.8, 0.8), shininess=24.0)},
            {"shape": "cube", "size": 0.4, "transform": [{"translate": [-1.0, -1.4, -4.6]},
                                                        {"rotate": [20.0, 0.0, 1.0, 0.0]},
                                                        {"scale": [1.0, 3.0, 1.2]}],
             "material": mat((0.4, 0.5, 0.9), specular=(0.5, 0.5, 0.5), shininess=10.0)},
            {**wall(40.0), "transform": [{"translate": [-1.2, -0.6, -6.0]}],
             "material": mat((0.6, 0.6, 0.6), specular=(0.3, 0.3, 0.3), shininess=6.0)},
        ],
    }


@scene
def light_frames_off_centre():
    # the light frames under a non-trivial view (144x96): "world" fixed, "world" moved by its
    # own transform (a spot), "eye" at the eye, "eye" with its own transform (a spot that
    # follows the viewer)
    return {
        "camera": {"eye": [0.4, 0.3, -0.3], "center": [-0.8, 0.5, -5.0], "up": [0.15, 1.0, -0.2],
                   "fovy": 45.0, "width": 144, "height": 96},
        "light_model": {"ambient": [0.05, 0.05, 0.05]},
        "lights": [
            {"position": [0.5, 2.0, -4.0, 1.0], "frame": "world", "attenuation": [0.5, 0.1, 0.05],
             "diffuse": [0.7, 0.2, 0.2], "specular": [1.0, 0.4, 0.4]},
            {"position": [1.5, 0.3, 0.0, 1.0], "frame": "world",
             "transform": [{"translate": [-0.8, 0.5, -5.5]}, {"rotate": [60.0, 0.0, 1.0, 0.0]}],
             "spot_direction": [-1.0, -0.1, 0.1], "spot_cutoff": 40.0, "spot_exponent": 3.0,
             "diffuse": [0.2, 0.8, 0.2], "specular": [0.3, 1.0, 0.3]},
            {"position": [0.0, 0.0, 0.0, 1.0], "frame": "eye", "attenuation": [0.3, 0.1, 0.02],
             "diffuse": [0.2, 0.2, 0.7], "specular": [0.3, 0.3, 1.0]},
            {"position": [0.6, 0.4, 0.0, 1.0], "frame": "eye",
             "transform": [{"rotate": [-25.0, 0.0, 0.0, 1.0]}, {"translate": [0.0, 0.3, 0.0]}],
             "spot_direction": [-0.1, -0.15, -1.0], "spot_cutoff": 12.0, "spot_exponent": 2.0,
             "diffuse": [0.6, 0.6, 0.2], "specular": [0.5, 0.5, 0.2]},
        ],
        "objects": [
            {"shape": "cube", "size": 0.9, "transform": [{"translate": [-1.3, 0.3, -4.8]},
                                                        {"rotate": [35.0, 0.2, 1.0, 0.0]}],
             "material": mat((0.8, 0.8, 0.8), specular=(0.6, 0.6, 0.6), shininess=20.0)},
            {"shape": "sphere", "radius": 0.5, "slices": 16, "stacks": 12,
             "transform": [{"translate": [-0.2, 0.6, -5.2]}],
             "material": mat((0.8, 0.8, 0.8), specular=(0.8, 0.8, 0.8), shininess=40.0)},
            {**wall(30.0), "transform": [{"translate": [-0.8, 0.5, -7.0]}, {"rotate": [-10.0, 0.0, 1.0, 0.0]}],
             "material": mat((0.6, 0.6, 0.6), specular=(0.4, 0.4, 0.4), shininess=10.0)},
        ],
    }


# ---- The seed's Phong specular (R.V): per-pixel Phong only, against the GLSL program ----

@scene
def rv_specular_local_viewer():
    # options.specular = "phong" (the seed's (R.E)^s) with a local viewer, shininess 0 ... 128
    return {**_shininess_row(True), "options": {"specular": "phong"}}


@scene
def rv_specular_two_sided():
    # the seed's R.E with two-sided lighting (back material, -n), an infinite viewer and a
    # spotlight on a directional light; 120x90
    doc = _two_sided(True)
    doc["camera"] = {**doc["camera"], "width": 120, "height": 90}
    doc["options"] = {"specular": "phong"}
    doc["lights"].append({"position": [0.0, -1.0, 0.2, 0.0], "spot_direction": [0.0, 1.0, 0.1],
                          "spot_cutoff": 50.0, "spot_exponent": 2.0, "diffuse": [0.3, 0.3, 0.2],
                          "specular": [0.6, 0.6, 0.4]})
    return doc


@scene
def near_far_crossing():
    # clipping in homogeneous space: a ground sheet from behind the eye through the near
    # plane to beyond the far plane, a cube cut by the near plane; 160x120 (aspect 4:3)
    return {
        "camera": {"eye": [0.3, 0.6, 0.0], "center": [0.0, 0.2, -4.0], "width": 160, "height": 120,
                   "fovy": 50.0, "near": 0.5, "far": 9.0},
        "light_model": {"ambient": [0.1, 0.1, 0.1]},
        "lights": [{"position": [1.0, 3.0, -2.0, 1.0], "diffuse": [0.9, 0.8, 0.7], "specular": [0.6, 0.6, 0.6],
                    "attenuation": [0.5, 0.1, 0.02]},
                   {"position": [-1.0, 1.0, 1.0, 0.0], "diffuse": [0.2, 0.3, 0.5]}],
        "objects": [
            {**sheet(24, 24.0), "transform": [{"translate": [0.0, -0.4, -6.0]}, {"rotate": [-90.0, 1.0, 0.0, 0.0]},
                                              {"rotate": [11.0, 0.0, 0.0, 1.0]}],
             "material": mat((0.7, 0.6, 0.5), specular=(0.3, 0.3, 0.3), shininess=8.0)},
            {"shape": "cube", "size": 1.0,
             "transform": [{"translate": [0.55, 0.4, -0.6]}, {"rotate": [35.0, 0.3, 1.0, 0.2]}],
             "material": mat((0.3, 0.5, 0.8), specular=(0.5, 0.5, 0.5), shininess=20.0)},
            {"shape": "sphere", "radius": 0.6, "slices": 16, "stacks": 12,
             "transform": [{"translate": [-0.5, 0.1, -2.5]}],
             "material": mat((0.8, 0.3, 0.3), specular=(0.6, 0.6, 0.6), shininess=30.0)},
        ],
    }


@scene
def screen_filling():
    # one triangle far larger than the view (clipped to a polygon on the viewport's
    # border), a torus in front of it; 144x112
    big = {"shape": "mesh", "positions": [[-40.0, -30.0, 0.0], [45.0, -25.0, 0.0], [-5.0, 50.0, 0.0]],
           "normals": [[0.1, 0.0, 1.0], [0.0, 0.1, 1.0], [-0.1, -0.1, 1.0]], "faces": [[0, 1, 2]]}
    return {
        "camera": {"eye": [0.0, 0.0, 4.0], "center": [0.0, 0.0, 0.0], "width": 144, "height": 112, "fovy": 45.0},
        "lights": [{"position": [0.5, 1.0, 2.0, 1.0], "diffuse": [0.8, 0.8, 0.7], "specular": [0.5, 0.5, 0.5]},
                   {"position": [-1.0, -0.5, 1.0, 0.0], "diffuse": [0.2, 0.2, 0.4], "specular": [0.3, 0.3, 0.4]}],
        "objects": [
            {**big, "transform": [{"translate": [0.0, 0.0, -1.5]}, {"rotate": [8.0, 1.0, 0.5, 0.0]}],
             "material": mat((0.5, 0.6, 0.7), specular=(0.4, 0.4, 0.4), shininess=10.0)},
            {"shape": "torus", "inner": 0.2, "outer": 0.6, "sides": 12, "rings": 20,
             "transform": [{"rotate": [60.0, 1.0, 0.2, 0.0]}],
             "material": mat((0.8, 0.6, 0.2), specular=(0.6, 0.6, 0.6), shininess=25.0)},
        ],
    }


GLSL_ONLY = {"rv_specular_local_viewer", "rv_specular_two_sided"}
"""Scenes fixed-function GL cannot draw (the seed's R.V specular): checked in phong mode only."""


# The built-in scenes, at reduced tessellation (their own resolution).
BUILTINS = {
    "seed-example-1": {"sides": 40, "rings": 40},
    "seed-example-2": {"slices": 40, "stacks": 40},
    "seed-coefficients": {"slices": 16, "stacks": 16},
    "seed-light-frames": {},
}


# Known, diagnosed discrepancies: (scene) -> xfail reason.
XFAIL = {"shininess0_attenuated": _MESA_SHININESS0}


def load(name: str) -> localmodel.Scene:
    if name in BUILTINS:
        return localmodel.load_scene(name, **BUILTINS[name])
    return localmodel.load_scene({"name": name, **SCENES[name]()})


# ---- The test --------------------------------------------------------------------------

def _case(name: str, mode: str):
    # XFAIL's diagnoses are of Mesa's fixed-function pipeline: the GLSL program is not affected.
    marks = [pytest.mark.xfail(strict=True, reason=XFAIL[name])] if name in XFAIL and mode in FIXED_FUNCTION else []
    return pytest.param(name, mode, marks=marks, id=f"{name}-{mode}")


_CASES = [_case(n, m) for n in list(SCENES) + list(BUILTINS) for m in MODES
          if m == "phong" or n not in GLSL_ONLY]


def render_oracle(scene, mode: str):
    """Real GL's image: fixed function for flat and Gouraud, the GLSL program for Phong."""
    return opengl.render_glsl(scene) if mode == "phong" else opengl.render_gl(scene, mode)


_CACHE: dict = {}


def _prepared(name: str):
    """Scene, localmodel visibility/coverage/triangles, GL's triangles (per scene)."""
    if name not in _CACHE:
        s = load(name)
        # GL's alpha marks coverage only if every lit diffuse alpha and unlit alpha is 1.
        alphas = [o.material.diffuse[3] if o.lit else o.color[3] for o in s.objects]
        alphas += [o.back_material.diffuse[3] for o in s.objects if o.lit]
        assert all(a == 1.0 for a in alphas), f"{name}: a test scene needs alpha 1 everywhere"
        vis = localmodel.visibility(s, 1, subpixel_bits=SUBPIXEL_BITS)
        H, W = s.camera.height, s.camera.width
        cov = vis.coverage > 0
        prim = np.where(cov, np.array(vis.prim).astype(np.int64).reshape(H, W), -1)
        _CACHE.clear()
        _CACHE[name] = (s, vis, cov, prim, opengl.render_gl_prims(s))
    return _CACHE[name]


@pytest.mark.parametrize("name, mode", _CASES)
def test_matches_opengl(name, mode):
    scene, vis, cov_lm, prim_lm, prim_gl = _prepared(name)
    rgb_gl, cov_gl = render_oracle(scene, mode)
    img = localmodel.resolve(vis, localmodel.shade(scene, vis, mode))
    problems = []

    # ---- Coverage and triangle ownership: GL's, but for TOL_COVERAGE of the pixels ----
    assert np.array_equal(cov_gl, prim_gl >= 0), "GL's colour and primitive passes disagree on coverage"
    both = cov_gl & cov_lm
    budget = TOL_COVERAGE * cov_gl.sum()
    for what, mask in (("covered by one renderer only", cov_gl ^ cov_lm),
                       ("covered by a different triangle", both & (prim_gl != prim_lm))):
        if mask.sum() > budget:
            r, c = np.argwhere(mask)[0]
            problems.append(f"{int(mask.sum())} pixels {what} (limit {budget:.2f}, {TOL_COVERAGE:.2%} of "
                            f"{int(cov_gl.sum())}); first at row {r}, col {c}")
    assert both.sum() > 0.5 * cov_gl.sum(), f"{name}: too few pixels to compare ({both.sum()})"

    # ---- Colour, on every pixel both cover ----
    diff = np.abs(img.astype(np.float64) - rgb_gl.astype(np.float64)).max(axis=-1)
    d = diff[both]
    share = float(np.mean(d <= TOL_PIXEL))
    r, c = np.unravel_index(int(np.argmax(np.where(both, diff, -1.0))), diff.shape)
    worst = (f"max {d.max():.3g} (= {d.max() * 255:.2f}/255) at row {r}, col {c}: "
             f"localmodel {img[r, c].tolist()} vs GL {rgb_gl[r, c].tolist()}")
    if share < TOL_SHARE or d.max() > TOL_MAX:
        problems.append(f"colour: {share:.5f} of {d.size} compared pixels within 1/255 "
                        f"(need {TOL_SHARE}), {worst} (limit 2/255)")
    assert not problems, f"{name} [{mode}] vs {opengl.describe()}:\n  " + "\n  ".join(problems)


def test_oracle_refuses_what_gl_does_not_do():
    """Phong shading, the seed's R.V specular and centroid flat shading are not fixed-function OpenGL."""
    s = load("attenuation_w1")
    with pytest.raises(ValueError):
        opengl.render_gl(s, "phong")
    doc = SCENES["attenuation_w1"]()
    for opt in ({"specular": "phong"}, {"flat": "centroid"}):
        with pytest.raises(ValueError):
            opengl.render_gl(localmodel.load_scene({**doc, "options": opt}), "gouraud")
