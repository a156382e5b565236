"""glTF 2.0 (``.gltf`` with embedded or external buffers, ``.glb``): a file becomes a scene
document.

pygltflib (PyPI ``pygltflib``) reads the container: the JSON (or the GLB's JSON chunk),
its buffers (the GLB's binary chunk, ``data:`` URIs, files beside it) and every field,
extensions included. The rest is the glTF 2.0 specification (Khronos, 2021) read here:

- **accessors** (:func:`~localmodel.scene.gltf_file.accessor`): their bytes as numpy arrays (component types, strides,
  ``normalized``, sparse substitution), each read checked against its buffer view;
- **nodes**: the default scene's node tree; each node's world matrix (``matrix``, or
  T·R·S) becomes the object's or light's transform ``{ matrix = [...] }`` (glMultMatrix);
- **meshes**: one object per primitive (triangles, strips and fans; points and lines are
  left out), POSITION and NORMAL in object space; normals the file does not give are
  computed by the object's rule (``vertex_normals``);
- **the camera**: the scene's first perspective camera (depth-first, in node order):
  gluLookAt from its node, ``fovy`` = yfov, ``width/height`` = aspectRatio, near = znear,
  far = zfar (infinite: the farthest point of the scene, +1 %);
- **lights** (``KHR_lights_punctual``) and **materials** (``pbrMetallicRoughness``): the
  rules of :func:`light_state` and :func:`material_state`, with their mapping rows.

A file with no camera or no lights gets shadecmp's (:mod:`~localmodel.scene.builders`),
recorded in :attr:`Origin.chosen`. The image size is the scene's parameters ``width`` and
``height`` (512 high, as wide as aspectRatio says): ``--set width=1920 --set height=1080``.

Units: a point or spot light's intensity (candela in the file) is taken as radiant
intensity (W/sr), a directional light's (lux) as irradiance (W/m²), one unit each (no
683 lm/W): shadecmp compares images, not photometry. Colours are linear RGB.
"""

from __future__ import annotations

import math
import os
from collections import defaultdict
from collections.abc import Mapping

import numpy as np

from .. import geometry
from ..errors import FileError
from ..imageio import texture_mean
from .builders import CHOSEN_NOTE, DEFAULT_LIGHTS, default_camera, inward_note
from .gltf_file import _File, accessor

__all__ = ["gltf_scene_document", "accessor", "material_state", "light_state", "fit_spot_exponent",
           "SUPPORTED_EXTENSIONS"]

SUPPORTED_EXTENSIONS = ("KHR_lights_punctual", "KHR_materials_emissive_strength", "KHR_materials_unlit",
                        "KHR_mesh_quantization", "KHR_texture_transform")
"""Extensions a file may require (``extensionsRequired``); any other required one is refused.
(Texture transforms change no texture's mean.)"""

_TRIANGLES, _STRIP, _FAN = 4, 5, 6
GL_MAX_SHININESS = 128.0


# ---- Nodes ------------------------------------------------------------------------------------

def _local_matrix(f: _File, node, where: str) -> np.ndarray:
    if node.matrix is not None:
        m = np.asarray(node.matrix, dtype=np.float64)
        if m.shape != (16,) or not np.all(np.isfinite(m)):
            f.fail(f"{where}.matrix", f"must be 16 finite numbers (got {node.matrix!r})")
        return m.reshape(4, 4).T                      # column-major in the file
    t = np.asarray(node.translation if node.translation is not None else [0, 0, 0], dtype=np.float64)
    q = np.asarray(node.rotation if node.rotation is not None else [0, 0, 0, 1], dtype=np.float64)
    s = np.asarray(node.scale if node.scale is not None else [1, 1, 1], dtype=np.float64)
    for key, v, n in (("translation", t, 3), ("rotation", q, 4), ("scale", s, 3)):
        if v.shape != (n,) or not np.all(np.isfinite(v)):
            f.fail(f"{where}.{key}", f"must be {n} finite numbers (got {v.tolist()})")
    x, y, z, w = q / (np.linalg.norm(q) or 1.0)
    R = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                  [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                  [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])
    M = np.eye(4)
    M[:3, :3] = R * s
    M[:3, 3] = t
    return M


def _walk(f: _File):
    """(node index, JSON path, world matrix) of every node of the default scene, depth
    first in node order (each node once: a cycle is refused)."""
    g = f.gltf
    nodes = g.nodes or []
    if g.scenes:
        k = g.scene if g.scene is not None else 0
        sc = f.item("scenes", k, "scene")
        roots = list(sc.nodes or [])
    else:
        children = {c for n in nodes for c in (n.children or [])}
        roots = [i for i in range(len(nodes)) if i not in children]
    seen: set[int] = set()
    stack = [(r, np.eye(4)) for r in reversed(roots)]
    while stack:
        i, parent = stack.pop()
        node = f.item("nodes", i, "scenes[].nodes")
        if i in seen:
            f.fail(f"nodes[{i}]", "is reached twice (a node has one parent, and the node tree no cycle)")
        seen.add(i)
        M = parent @ _local_matrix(f, node, f"nodes[{i}]")
        yield i, f"nodes[{i}]", M
        for c in reversed(node.children or []):
            stack.append((c, M))


def _rows(M: np.ndarray) -> list[list[float]]:
    return [[float(x) for x in row] for row in M]


# ---- Meshes ----------------------------------------------------------------------------------

def _primitive_triangles(f: _File, prim, where: str) -> tuple[np.ndarray, np.ndarray | None, np.ndarray] | None:
    mode = _TRIANGLES if prim.mode is None else prim.mode
    if isinstance(mode, bool) or mode not in range(7):
        f.fail(f"{where}.mode", f"must be an integer in 0..6 (got {mode!r})")
    if mode not in (_TRIANGLES, _STRIP, _FAN):
        return None
    attrs = prim.attributes
    if attrs is None or attrs.POSITION is None:
        f.fail(f"{where}.attributes.POSITION", "a primitive needs POSITION")
    P = accessor(f, attrs.POSITION, f"{where}.attributes.POSITION").astype(np.float64)
    if P.shape[1] != 3:
        f.fail(f"{where}.attributes.POSITION", f"must be VEC3 (got {P.shape[1]} components)")
    N = None
    if attrs.NORMAL is not None:
        N = accessor(f, attrs.NORMAL, f"{where}.attributes.NORMAL").astype(np.float64)
        if N.shape != P.shape:
            f.fail(f"{where}.attributes.NORMAL", f"must be VEC3 with one per position (got {N.shape})")
    if prim.indices is not None:
        idx = accessor(f, prim.indices, f"{where}.indices")
        if idx.shape[1] != 1 or not np.issubdtype(idx.dtype, np.integer):
            f.fail(f"{where}.indices", "must be a SCALAR accessor of unsigned integers")
        idx = idx[:, 0].astype(np.int64)
        if len(idx) and idx.max() >= len(P):
            f.fail(f"{where}.indices", f"names vertex {int(idx.max())}; POSITION has {len(P)}")
    else:
        idx = np.arange(len(P), dtype=np.int64)
    if mode == _TRIANGLES:
        faces = idx[: len(idx) // 3 * 3].reshape(-1, 3)
    else:
        n = len(idx) - 2
        if n < 1:
            return P, N, np.zeros((0, 3), np.int64)
        k = np.arange(n)
        if mode == _STRIP:       # OpenGL's order: odd triangles (k+1, k, k+2), the provoking vertex last
            a, b = np.where(k % 2 == 0, idx[k], idx[k + 1]), np.where(k % 2 == 0, idx[k + 1], idx[k])
            faces = np.stack([a, b, idx[k + 2]], axis=1)
        else:
            faces = np.stack([np.full(n, idx[0]), idx[k + 1], idx[k + 2]], axis=1)
    keep = (faces[:, 0] != faces[:, 1]) & (faces[:, 1] != faces[:, 2]) & (faces[:, 0] != faces[:, 2])
    return P, N, faces[keep]


# ---- Materials --------------------------------------------------------------------------------

def _factor(f: _File, value, default, n: int, where: str) -> np.ndarray:
    v = np.asarray(default if value is None else value, dtype=np.float64)
    if v.shape != (n,) if n > 1 else v.shape != ():
        f.fail(where, f"must be {n} numbers in [0, 1] (got {value!r})" if n > 1 else f"must be a number (got {value!r})")
    if not np.all(np.isfinite(v)):
        f.fail(where, f"must be finite (got {value!r})")
    return v


def _texture_mean(f: _File, info, srgb: bool, where: str) -> np.ndarray:
    tex = f.item("textures", info.index, f"{where}.index")
    if tex.source is None:
        f.fail(f"textures[{info.index}].source", "a texture needs an image (source)")
    img = f.item("images", tex.source, f"textures[{info.index}].source")
    if img.bufferView is not None:
        bv = f.item("bufferViews", img.bufferView, f"images[{tex.source}].bufferView")
        data = f.buffer(bv.buffer, f"bufferViews[{img.bufferView}].buffer")
        data = data[(bv.byteOffset or 0):(bv.byteOffset or 0) + bv.byteLength]
    elif img.uri is not None:
        data = f.uri_bytes(img.uri, f"images[{tex.source}].uri")
    else:
        f.fail(f"images[{tex.source}]", "an image needs a uri or a bufferView")
    try:
        return texture_mean(data, srgb, f"images[{tex.source}]")
    except FileError as e:
        f.fail(f"images[{tex.source}]", e.reason)


def shininess_of_roughness(roughness: float) -> float:
    """Blinn-Phong exponent whose lobe peak matches a microfacet lobe of width α = roughness²
    (glTF's α): n = 2/α² − 2 (B. Walter et al., "Microfacet Models for Refraction through
    Rough Surfaces", EGSR 2007, the Phong-Beckmann correspondence α_b = √(2/(n + 2)))."""
    alpha = max(roughness, 1e-4) ** 2
    return max(2.0 / (alpha * alpha) - 2.0, 0.0)


def material_state(f: _File, index: int | None) -> tuple[dict, dict | None, dict, list[str], bool]:
    """The GL state of material ``index`` (None: glTF's default material): ``(fields,
    physical, row, notes, double_sided)``.

    With b = baseColorFactor (× its texture's mean), m = metallicFactor, r = roughnessFactor
    (× the mean of the metallic-roughness texture's blue and green channels):

    - diffuse Kd = (1 − m)·b (the Lambertian part of the glTF BRDF), ambient = Kd;
    - specular Ks = F0 = 0.04·(1 − m) + m·b (its reflectance at normal incidence);
    - shininess n = 2/α² − 2 with α = r² (:func:`shininess_of_roughness`), at most 128;
    - emission = emissiveFactor (× its texture's mean, × KHR_materials_emissive_strength);
    - KHR_materials_unlit: ``lit = false``, ``color = b``.

    The physical tier gets Mitsuba's ``principled`` with base_color b, metallic m,
    roughness r, specular 0.5 (F0 = 0.04), in ``twosided`` where the material is
    doubleSided. Textures are replaced by their mean (in linear RGB for colour
    textures); normal and occlusion textures are left out; alpha is drawn opaque.
    """
    notes: list[str] = []
    if index is None:
        mat, where, label = None, "materials (default)", "glTF's default material (a primitive has none)"
    else:
        mat, where = f.item("materials", index, "mesh primitive material"), f"materials[{index}]"
        label = f"material {index}" + (f" '{mat.name}'" if mat.name else "")
    pbr = mat.pbrMetallicRoughness if mat is not None else None
    b = _factor(f, pbr.baseColorFactor if pbr else None, [1, 1, 1, 1], 4, f"{where}.pbrMetallicRoughness.baseColorFactor")
    m = float(_factor(f, pbr.metallicFactor if pbr else None, 1.0, 1, f"{where}.pbrMetallicRoughness.metallicFactor"))
    r = float(_factor(f, pbr.roughnessFactor if pbr else None, 1.0, 1, f"{where}.pbrMetallicRoughness.roughnessFactor"))
    e = _factor(f, mat.emissiveFactor if mat else None, [0, 0, 0], 3, f"{where}.emissiveFactor")
    if pbr is not None and pbr.baseColorTexture is not None:
        mean = _texture_mean(f, pbr.baseColorTexture, True, f"{where}.pbrMetallicRoughness.baseColorTexture")
        b = b * mean
        notes.append(f"{label}: its base colour texture is replaced by its mean (linear RGB) "
                     f"[{', '.join(f'{x:.4g}' for x in mean[:3])}]")
    if pbr is not None and pbr.metallicRoughnessTexture is not None:
        mean = _texture_mean(f, pbr.metallicRoughnessTexture, False,
                             f"{where}.pbrMetallicRoughness.metallicRoughnessTexture")
        r, m = r * mean[1], m * mean[2]
        notes.append(f"{label}: its metallic-roughness texture is replaced by its mean (roughness × {mean[1]:.4g}, "
                     f"metallic × {mean[2]:.4g})")
    if mat is not None and mat.emissiveTexture is not None:
        mean = _texture_mean(f, mat.emissiveTexture, True, f"{where}.emissiveTexture")
        e = e * mean[:3]
        notes.append(f"{label}: its emissive texture is replaced by its mean (linear RGB) "
                     f"[{', '.join(f'{x:.4g}' for x in mean[:3])}]")
    for key in ("normalTexture", "occlusionTexture"):
        if mat is not None and getattr(mat, key) is not None:
            notes.append(f"{label}: its {key} is left out (the mesh's own normals, and no ambient occlusion)")
    ext = dict(mat.extensions or {}) if mat is not None else {}
    if "KHR_materials_emissive_strength" in ext:
        strength = ext["KHR_materials_emissive_strength"].get("emissiveStrength", 1.0)
        e = e * float(_factor(f, strength, 1.0, 1, f"{where}.extensions.KHR_materials_emissive_strength"))
    left = sorted(k for k in ext if k not in ("KHR_materials_emissive_strength", "KHR_materials_unlit",
                                              "KHR_texture_transform"))
    if left:
        notes.append(f"{label}: {', '.join(left)} left out (not part of OpenGL's lighting)")
    if mat is not None and (mat.alphaMode in ("BLEND", "MASK") or b[3] < 1.0):
        notes.append(f"{label}: alpha {b[3]:.4g} ({mat.alphaMode or 'OPAQUE'}) is drawn opaque (there is no blending)")
    double = bool(mat.doubleSided) if mat is not None else False
    rgb = [float(x) for x in np.clip(b[:3], 0.0, None)]
    if "KHR_materials_unlit" in ext:
        fields = {"lit": False, "color": rgb}
        row = {"element": label, "gl": f"unlit, color {_fmt(rgb)}", "rule": "KHR_materials_unlit: the unlit "
               "colour baseColor", "exact": True}
        return fields, None, row, notes, double
    m, r = min(max(m, 0.0), 1.0), min(max(r, 0.0), 1.0)
    kd = [(1.0 - m) * c for c in rgb]
    ks = [0.04 * (1.0 - m) + m * c for c in rgb]
    n = shininess_of_roughness(r)
    if n > GL_MAX_SHININESS:
        notes.append(f"{label}: roughness {r:.4g} asks for shininess {n:.4g}; OpenGL's largest is 128")
        n = GL_MAX_SHININESS
    fields = {"material": {"ambient": kd, "diffuse": kd, "specular": ks, "shininess": n,
                           "emission": [float(x) for x in e]}}
    bsdf = {"type": "principled", "base_color": {"type": "rgb", "value": rgb}, "metallic": m, "roughness": r,
            "specular": 0.5}
    physical = {"type": "twosided", "bsdf": bsdf} if double else bsdf
    row = {"element": f"{label} (pbrMetallicRoughness: baseColor {_fmt(rgb)}, metallic {m:.4g}, roughness {r:.4g})",
           "gl": f"diffuse {_fmt(kd)}, specular {_fmt(ks)}, shininess {n:.4g}" + (f", emission {_fmt(e)}" if any(e) else ""),
           "rule": "Kd = (1 − metallic)·baseColor; Ks = 0.04·(1 − metallic) + metallic·baseColor; shininess = "
                   "2/α² − 2, α = roughness²; physical tier: Mitsuba's principled", "exact": False}
    return fields, physical, row, notes, double


def _fmt(v) -> str:
    return "[" + ", ".join(f"{float(x):.4g}" for x in v) + "]"


# ---- Lights ------------------------------------------------------------------------------------

def gltf_spot_profile(theta: np.ndarray, inner: float, outer: float) -> np.ndarray:
    """glTF's spot falloff at angle θ (radians) from the axis (KHR_lights_punctual's
    recommended implementation): s = clamp((cos θ − cos outer)/(cos inner − cos outer), 0, 1),
    squared."""
    scale = 1.0 / max(1e-3, math.cos(inner) - math.cos(outer))
    s = np.clip((np.cos(theta) - math.cos(outer)) * scale, 0.0, 1.0)
    return s * s


def fit_spot_exponent(inner: float, outer: float, maximum: float = 128.0) -> tuple[float, float, float]:
    """OpenGL's spot exponent e for glTF's smooth cone (``inner``, ``outer`` in radians):
    ``(e, rms, largest)``, e minimising ∫ (cosᵉθ − f(θ))² dω over the cone θ ≤ outer
    (f: :func:`gltf_spot_profile`; dω = sin θ dθ dφ, 4,000 midpoints in θ), with the fit's
    RMS residual over the cone's solid angle and its largest difference. The cutoff is
    ``outer``, where both are zero beyond."""
    from scipy.optimize import minimize_scalar

    t = (np.arange(4000) + 0.5) * (outer / 4000)
    w = np.sin(t)
    w = w / w.sum()
    target = gltf_spot_profile(t, inner, outer)
    c = np.cos(t)

    def loss(e):
        return float(np.sum(w * (c ** e - target) ** 2))

    best = minimize_scalar(loss, bounds=(0.0, maximum), method="bounded", options={"xatol": 1e-6})
    e = float(best.x)
    return e, math.sqrt(loss(e)), float(np.max(np.abs(c ** e - target)))


def light_state(f: _File, index: int, M: np.ndarray, node_where: str, count: int,
                extent: tuple[np.ndarray, float]) -> tuple[dict, dict, list[str]]:
    """The GL light of KHR_lights_punctual light ``index`` placed by world matrix ``M``:
    ``(light, row, notes)``.

    - colour c (linear RGB) and intensity I: the light's ``diffuse`` = ``specular`` = c·I/π,
      ``ambient`` 0 (the readers' radiometry, docs/format-gltf.md: a Lambertian ρ lit at d
      is ρ·I·cosθ/(π d²), as the physical tier's emitter of intensity c·I gives);
    - point and spot: positional, ``attenuation`` (0, 0, 1) (the inverse-square law);
      ``range`` has no GL counterpart (GL's attenuation never reaches 0): left out, with
      what its window (1 − (d/range)⁴)² would have been at the scene's far side;
    - spot: ``spot_cutoff`` = outerConeAngle, ``spot_exponent`` fitted
      (:func:`fit_spot_exponent`, residual in the row); the physical tier gets Mitsuba's
      ``spot`` (cutoff_angle = outer, beam_width = inner: a falloff linear in angle, not
      glTF's, noted with the largest difference);
    - directional: ``position`` w = 0 along the node's +z (its light travels along −z).

    Every light's :attr:`Light.physical` is the file's own emitter (Mitsuba's ``point``,
    ``spot`` or ``directional`` of intensity or irradiance c·I), so that the physical
    tier's truth is the file's number, not one derived back from the GL light.
    """
    ext = (f.gltf.extensions or {}).get("KHR_lights_punctual") or {}
    lights = ext.get("lights") or []
    where = f"extensions.KHR_lights_punctual.lights[{index}]"
    if isinstance(index, bool) or not isinstance(index, int) or not 0 <= index < len(lights):
        f.fail(f"{node_where}.extensions.KHR_lights_punctual.light", f"must be an index into "
               f"extensions.KHR_lights_punctual.lights (0 to {len(lights) - 1}; got {index!r})")
    L = lights[index]
    if not isinstance(L, Mapping):
        f.fail(where, "must be an object")
    kind = L.get("type")
    colour = _factor(f, L.get("color"), [1, 1, 1], 3, f"{where}.color")
    intensity = float(_factor(f, L.get("intensity"), 1.0, 1, f"{where}.intensity"))
    if intensity < 0 or np.any(colour < 0):
        f.fail(where, "color and intensity must be >= 0")
    name = f"light {index}" + (f" '{L['name']}'" if isinstance(L.get("name"), str) else "")
    d = [float(x) for x in colour * intensity / math.pi]
    light = {"transform": [{"matrix": _rows(M)}], "frame": "world", "ambient": [0.0, 0.0, 0.0], "diffuse": d,
             "specular": d}
    notes: list[str] = []
    unit = "lux" if kind == "directional" else "cd"
    radiant = {"type": "rgb", "value": [float(x) for x in colour * intensity]}
    if kind == "directional":
        light["position"] = [0.0, 0.0, 1.0, 0.0]
        light["physical"] = {"type": "directional", "irradiance": radiant}
        row = {"element": f"{name} (directional, {intensity:g} {unit})", "gl": f"GL_LIGHT{count}: directional, "
               f"diffuse = specular {_fmt(d)}", "rule": "diffuse = color·E/π (irradiance E, lux taken as W/m²)",
               "exact": True}
        return light, row, notes
    if kind not in ("point", "spot"):
        f.fail(f"{where}.type", f"must be \"point\", \"spot\" or \"directional\" (got {kind!r})")
    light.update(position=[0.0, 0.0, 0.0, 1.0], attenuation=[0.0, 0.0, 1.0],
                 physical={"type": "point", "intensity": radiant})
    rule = "diffuse = color·I/π (intensity I, cd taken as W/sr), attenuation (0, 0, 1): the inverse-square law"
    exact = True
    rng = L.get("range")
    if rng is not None:
        rng = float(_factor(f, rng, 1.0, 1, f"{where}.range"))
        if not rng > 0:
            f.fail(f"{where}.range", f"must be > 0 (got {rng})")
        centre, radius = extent
        far = float(np.linalg.norm(M[:3, 3] - centre)) + radius
        window = max(0.0, 1.0 - (far / rng) ** 4) ** 2
        notes.append(f"{name}: its range {rng:g} is left out (OpenGL's attenuation never reaches zero); its "
                     f"window (1 − (d/range)⁴)² is {window:.3g} at the scene's far side (d = {far:.4g})")
        exact = exact and window > 0.999
    row = {"element": f"{name} ({kind}, {intensity:g} {unit})", "gl": f"GL_LIGHT{count}: positional, diffuse = "
           f"specular {_fmt(d)}, attenuation (0, 0, 1)", "rule": rule, "exact": exact}
    if kind == "spot":
        spot = L.get("spot") or {}
        inner = float(_factor(f, spot.get("innerConeAngle"), 0.0, 1, f"{where}.spot.innerConeAngle"))
        outer = float(_factor(f, spot.get("outerConeAngle"), math.pi / 4, 1, f"{where}.spot.outerConeAngle"))
        if not 0.0 <= inner < outer <= math.pi / 2:
            f.fail(f"{where}.spot", f"needs 0 <= innerConeAngle < outerConeAngle <= pi/2 (got {inner}, {outer})")
        e, rms, largest = fit_spot_exponent(inner, outer)
        light.update(spot_direction=[0.0, 0.0, -1.0], spot_cutoff=math.degrees(outer), spot_exponent=e)
        row["gl"] += f", spot_cutoff {math.degrees(outer):.4g}°, spot_exponent {e:.4g}"
        row["rule"] = (f"{rule}; cutoff = outerConeAngle; cosᵉ fitted to the smooth cone ({math.degrees(inner):.4g}° "
                       f"to {math.degrees(outer):.4g}°) by least squares over its solid angle: RMS residual "
                       f"{rms:.3g}, largest {largest:.3g}")
        row["exact"] = False
        row["residual"] = rms
        t = np.linspace(0.0, outer, 2001)
        linear = np.clip((outer - t) / (outer - inner), 0.0, 1.0)
        mitsuba_gap = float(np.max(np.abs(linear - gltf_spot_profile(t, inner, outer))))
        light["physical"] = {"type": "spot", "intensity": radiant, "cutoff_angle": math.degrees(outer),
                             "beam_width": math.degrees(inner)}
        notes.append(f"{name}: the physical tier's spot (Mitsuba's, falling off linearly in angle from "
                     f"{math.degrees(inner):.4g}° to {math.degrees(outer):.4g}°) differs from glTF's smooth cone by up "
                     f"to {mitsuba_gap:.3g} of its peak; OpenGL's fitted cosᵉ by up to {largest:.3g}")
    return light, row, notes


# ---- The document --------------------------------------------------------------------------------

def _camera(f: _File, index: int, M: np.ndarray, where: str, points: np.ndarray):
    cam = f.item("cameras", index, f"{where}.camera")
    at = f"cameras[{index}]"
    if cam.type != "perspective" or cam.perspective is None:
        return None
    p = cam.perspective
    yfov = float(_factor(f, p.yfov, 0.0, 1, f"{at}.perspective.yfov"))
    if not 0.0 < yfov < math.pi:
        f.fail(f"{at}.perspective.yfov", f"must be in (0, π) radians (got {yfov})")
    znear = float(_factor(f, p.znear, 0.0, 1, f"{at}.perspective.znear"))
    if not znear > 0:
        f.fail(f"{at}.perspective.znear", f"must be > 0 (got {znear})")
    R = M[:3, :3]
    eye = M[:3, 3]
    forward = R @ np.array([0.0, 0.0, -1.0])
    up = R @ np.array([0.0, 1.0, 0.0])
    notes = []
    if p.zfar is None:
        depth = (points - eye) @ (forward / np.linalg.norm(forward))
        far = max(float(depth.max()) * 1.01, znear * 2.0)
        notes.append(f"camera {index}: zfar is infinite; far = {far:.4g} (the scene's farthest point along the view, "
                     "+1 %)")
        far_text = "infinite"
    else:
        far = float(_factor(f, p.zfar, 0.0, 1, f"{at}.perspective.zfar"))
        if not far > znear:
            f.fail(f"{at}.perspective.zfar", f"must be greater than znear {znear} (got {far})")
        far_text = f"{far:g}"
    height = 512
    width = height
    if p.aspectRatio is not None:
        aspect = float(_factor(f, p.aspectRatio, 1.0, 1, f"{at}.perspective.aspectRatio"))
        if not aspect > 0:
            f.fail(f"{at}.perspective.aspectRatio", f"must be > 0 (got {aspect})")
        width = max(1, min(16384, int(round(height * aspect))))
    doc = {"eye": [float(x) for x in eye], "center": [float(x) for x in eye + forward / np.linalg.norm(forward)],
           "up": [float(x) for x in up / np.linalg.norm(up)], "fovy": math.degrees(yfov), "near": znear,
           "far": far, "width": width, "height": height}
    if abs(np.linalg.det(R)) < 1e-300 or not np.allclose(R.T @ R / np.cbrt(np.linalg.det(R)) ** 2, np.eye(3), atol=1e-6):
        notes.append(f"camera {index}: its node's matrix is not a rotation and a uniform scale; gluLookAt takes its "
                     "forward (−z) and up (+y) axes")
    row = {"element": f"camera {index}" + (f" '{cam.name}'" if cam.name else "") + f" (perspective, node {where})",
           "gl": f"gluLookAt from the node; gluPerspective(fovy {math.degrees(yfov):.4g}°, {width}/{height}, "
                 f"{znear:g}, {far:.4g})",
           "rule": f"yfov, aspectRatio ({p.aspectRatio if p.aspectRatio is not None else 'none: 1'}), znear, zfar "
                   f"({far_text})", "exact": p.zfar is not None}
    return doc, row, notes


def gltf_scene_document(path: str) -> tuple[dict, dict]:
    """The scene document of a glTF file, and what :class:`Origin` records (``chosen``,
    ``mapping``, ``notes``). Raises :class:`SceneError` naming the file, the JSON path
    and the rule."""
    path = os.path.abspath(path)
    f = _File(path)
    g = f.gltf
    for i, name in enumerate(g.extensionsRequired or []):
        if name not in SUPPORTED_EXTENSIONS:
            f.fail(f"extensionsRequired[{i}]", f"{name} is not supported (shadecmp reads "
                   f"{', '.join(SUPPORTED_EXTENSIONS)})")
    notes, rows = [], []
    objects, cameras, light_nodes, materials = [], [], [], {}
    points, triangles, mirrored = [], [], set()
    left_out: dict[str, set[str]] = defaultdict(set)
    skipped = 0
    for i, where, M in _walk(f):
        node = g.nodes[i]
        if node.mesh is not None:
            mesh = f.item("meshes", node.mesh, f"{where}.mesh")
            for k, prim in enumerate(mesh.primitives or []):
                pw = f"meshes[{node.mesh}].primitives[{k}]"
                tri = _primitive_triangles(f, prim, pw)
                if tri is None:
                    skipped += 1
                    continue
                P, N, F = tri
                if not len(F):
                    continue
                if getattr(prim.attributes, "COLOR_0", None) is not None:
                    left_out["vertex colours (COLOR_0, which multiply the base colour)"].add(pw)
                if prim.targets:
                    left_out["morph targets (drawn at the base mesh)"].add(pw)
                if prim.material not in materials:
                    materials[prim.material] = material_state(f, prim.material)
                fields, physical, _, _, _ = materials[prim.material]
                if np.linalg.det(M[:3, :3]) < 0:
                    # glTF: a mirroring world matrix makes the file's triangles clockwise-front; GL
                    # takes counter-clockwise as front, so the winding is reversed (normals first,
                    # by the object's rule on the file's winding)
                    if N is None:
                        N = geometry.vertex_normals(P, F, "average")
                    F = F[:, [0, 2, 1]]
                    mirrored.add(where)
                obj = {"shape": "mesh", "positions": P, "faces": F, "transform": [{"matrix": _rows(M)}], **fields}
                if N is not None:
                    obj["normals"] = N
                if physical is not None:
                    obj["physical"] = physical
                objects.append(obj)
                world = P @ M[:3, :3].T + M[:3, 3]
                points.append(world[np.unique(F)])
                triangles.append(world[F])
        if node.skin is not None and node.mesh is not None:
            left_out["skins (drawn in the bind pose)"].add(where)
        if node.camera is not None:
            cameras.append((node.camera, M, where))
        ext = node.extensions or {}
        if "KHR_lights_punctual" in ext:
            light_nodes.append(((ext["KHR_lights_punctual"] or {}).get("light"), M, where))
    for what, where in left_out.items():
        places = sorted(where)
        notes.append(f"{what} left out: {', '.join(places[:3])}" + (f" and {len(places) - 3} more" if len(places) > 3
                                                                     else ""))
    if g.animations:
        notes.append(f"{len(g.animations)} animation{'s' if len(g.animations) != 1 else ''} left out: the nodes are "
                     "drawn as the file places them")
    if skipped:
        notes.append(f"{skipped} primitive{'s' if skipped != 1 else ''} of points or lines left out (only triangles "
                     "are drawn)")
    if not objects:
        f.fail("meshes", "the default scene has no triangles to draw")
    if mirrored:
        notes.append(f"{', '.join(sorted(mirrored, key=lambda w: int(w[6:-1])))}: a mirroring world matrix "
                     "(determinant < 0); the triangles' winding is reversed, as glTF says, so that their front "
                     "faces stay front faces in OpenGL")
    points = np.concatenate(points)
    lo, hi = points.min(axis=0), points.max(axis=0)
    centre = (lo + hi) / 2.0
    extent = (centre, float(np.linalg.norm(points - centre, axis=1).max()))

    chosen = []
    camera = None
    for index, M, where in cameras:
        got = _camera(f, index, M, where, points)
        if got is not None:
            camera, row, more = got
            rows.append(row)
            notes += more
            break
        notes.append(f"camera {index} ({where}) is not perspective: left out")
    if camera is None:
        camera = default_camera(points, path)
        chosen.append("camera")
        rows.append({"element": "camera (the file has none)" if not cameras else "camera (no perspective one)",
                     "gl": "gluLookAt framing the scene, fovy 30", "rule": "chosen by shadecmp", "exact": False})
        tris = np.concatenate(triangles).reshape(-1, 3)
        room = inward_note(tris, np.arange(len(tris)).reshape(-1, 3), camera["eye"], os.path.basename(path),
                           "a perspective camera node inside it, docs/format-gltf.md")
        if room:
            notes.append(room)

    lights = []
    for index, M, where in light_nodes:
        if len(lights) == 8:
            notes.append(f"light of {where} left out: OpenGL has 8 lights (GL_MAX_LIGHTS)")
            continue
        light, row, more = light_state(f, index, M, where, len(lights), extent)
        lights.append(light)
        rows.append(row)
        notes += more
    ambient = [0.0, 0.0, 0.0]
    if not lights:
        lights = [dict(light) for light in DEFAULT_LIGHTS]
        ambient = [0.2, 0.2, 0.2]
        chosen.append("lights")
        rows.append({"element": "lights (the file has none)", "gl": "two directional lights in the eye frame; global "
                     "ambient 0.2", "rule": "chosen by shadecmp", "exact": False})
    for index, (fields, physical, row, more, double) in materials.items():
        rows.append(row)
        notes += more
    doubles = {k for k, v in materials.items() if v[4]}
    if doubles and len(doubles) < len(materials):
        notes.append("two-sided lighting is on for every object (OpenGL's is global): some materials are doubleSided")
    name = os.path.splitext(os.path.basename(path))[0] or "gltf"
    doc = {
        "name": name,
        "description": f"The glTF file {os.path.basename(path)} ({sum(len(o['faces']) for o in objects)} triangles, "
                       f"{len(objects)} primitive{'s' if len(objects) != 1 else ''}, {len(light_nodes)} light"
                       f"{'s' if len(light_nodes) != 1 else ''}).",
        "notes": "Made by localmodel.load_scene from a glTF 2.0 file (localmodel.scene.gltf)"
                 + (f"; {CHOSEN_NOTE}." if chosen else "."),
        "parameters": {"width": float(camera["width"]), "height": float(camera["height"])},
        "camera": {**camera, "width": "$width", "height": "$height"},
        "light_model": {"ambient": ambient, "two_side": bool(doubles)},
        "lights": lights,
        "objects": objects,
    }
    return doc, {"chosen": tuple(chosen), "mapping": tuple(rows), "notes": tuple(notes)}
