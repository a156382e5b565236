"""The rules that turn a Mitsuba 3 scene's elements into OpenGL state (docs/format-mitsuba.md).

Plain numbers in, plain scene-document fragments out: :mod:`localmodel.scene.mitsuba` reads
the file with Mitsuba and evaluates what Mitsuba must evaluate (BSDFs at normal incidence,
texture means); the arithmetic of each rule is here, so that the table in the docs and the
code say the same thing, and the tests can check each rule by hand. Nothing here imports
Mitsuba or Dr.Jit.

Frames: everything in Mitsuba's world space, which becomes GL's world space (lights with
``frame = "world"``, objects with their ``to_world`` as a ``matrix`` transform). Colours
linear RGB, Mitsuba's radiometric units (W/sr for intensity, W/m² for irradiance, W/(m²·sr)
for radiance); GL's output is radiance.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["camera", "point_light", "spot_light", "directional_light", "area_lights", "spot_exponent",
           "shininess", "material", "SMOOTH_SHININESS", "GL_SHININESS_MAX", "AREA_LIGHT_GRID"]

GL_SHININESS_MAX = 128.0
"""GL 2.1's largest shininess (and spot exponent)."""

SMOOTH_SHININESS = GL_SHININESS_MAX
"""The shininess of a delta (mirror) lobe: the sharpest lobe GL can draw."""

AREA_LIGHT_GRID = 2
"""A planar area emitter becomes at most AREA_LIGHT_GRID² GL spotlights (fewer when the
scene's other lights leave fewer of GL's eight free)."""


def _rgb(v) -> list[float]:
    return [float(x) for x in np.asarray(v, dtype=np.float64).reshape(-1)[:3]]


# ---- Sensor ---------------------------------------------------------------------------------

def camera(to_world: np.ndarray, x_fov: float, width: int, height: int, near: float, far: float) -> tuple[dict, str]:
    """``gluLookAt`` + ``gluPerspective`` of a ``perspective`` sensor.

    Mitsuba's camera looks along its local +z with local +y up (local +x is the image's
    left), so eye = t, center = t + z, up = y (the columns of ``to_world``). Mitsuba's
    ``fov`` with its ``fov_axis`` resolves to the horizontal ``x_fov``; GL's vertical fovy
    = 2·atan(tan(x_fov/2)·height/width). Near and far clip as given.

    Raises ValueError where ``to_world`` is not a rotation and a translation (a scale, a
    shear, or a mirror, which gluLookAt cannot express).
    """
    m = np.asarray(to_world, dtype=np.float64)
    r = m[:3, :3]
    if not np.allclose(r.T @ r, np.eye(3), atol=1e-5):
        raise ValueError("its to_world must be a rotation and a translation (gluLookAt); it scales or shears")
    if np.linalg.det(r) < 0:
        raise ValueError("its to_world mirrors the image (determinant -1), which gluLookAt cannot express")
    eye = m[:3, 3]
    fovy = math.degrees(2.0 * math.atan(math.tan(math.radians(x_fov) / 2.0) * height / width))
    doc = {"eye": _rgb(eye), "center": _rgb(eye + r[:, 2]), "up": _rgb(r[:, 1]), "fovy": fovy,
           "near": float(near), "far": float(far), "width": int(width), "height": int(height)}
    gl = (f"gluLookAt(eye {_fmt(eye)}, center {_fmt(eye + r[:, 2])}, up {_fmt(r[:, 1])}); "
          f"gluPerspective(fovy {fovy:.6g}°, {width}/{height}, near {near:.6g}, far {far:.6g})")
    return doc, gl


def _fmt(v) -> str:
    return "(" + ", ".join(f"{x:.4g}" for x in np.asarray(v).reshape(-1)) + ")"


# ---- Emitters -------------------------------------------------------------------------------

def point_light(position, intensity) -> tuple[dict, str]:
    """A ``point`` emitter of intensity I (W/sr): a positional GL light with attenuation
    (0, 0, 1) and diffuse = specular = I/π, so that a Lambertian surface of reflectance ρ
    (GL's diffuse ρ) has the radiance ρ·I·cosθ/(π·d²) in both (exact)."""
    c = np.asarray(intensity, dtype=np.float64) / math.pi
    doc = {"position": _rgb(position) + [1.0], "frame": "world", "ambient": [0.0, 0.0, 0.0],
           "diffuse": _rgb(c), "specular": _rgb(c), "attenuation": [0.0, 0.0, 1.0]}
    return doc, f"positional {_fmt(position)}, diffuse = specular = I/π = {_fmt(c)}, attenuation (0, 0, 1)"


def spot_exponent(cutoff: float, beam_width: float, max_exponent: float = GL_SHININESS_MAX,
                  samples: int = 2048) -> tuple[float, float, float]:
    """GL's spot exponent e that best fits Mitsuba's ``spot`` profile, and the fit's residual.

    Mitsuba's profile (``src/emitters/spot.cpp``, ``falloff_curve``) at angle θ from the
    axis is 1 for θ ≤ beam_width, (cutoff − θ)/(cutoff − beam_width) between, 0 beyond the
    cutoff; GL's (with the same cutoff) is cos^e θ for θ ≤ cutoff, 0 beyond. e minimises
    the squared difference over the cone weighted by solid angle, ∫₀^cutoff (f − cosᵉθ)²
    sinθ dθ (where the light goes), on [0, ``max_exponent``] (bounded Brent, scipy).

    Returns (e, RMS difference over the cone's solid angle, largest |difference|).
    Angles in degrees.
    """
    from scipy.optimize import minimize_scalar

    c, b = math.radians(cutoff), math.radians(min(beam_width, cutoff))
    theta = (np.arange(samples) + 0.5) / samples * c
    f = np.where(theta <= b, 1.0, (c - theta) / max(c - b, 1e-300))
    w = np.sin(theta)
    w /= w.sum()
    cos = np.cos(theta)

    def err(e: float) -> float:
        return float(np.sum(w * (f - cos ** e) ** 2))

    e = float(minimize_scalar(err, bounds=(0.0, max_exponent), method="bounded",
                              options={"xatol": 1e-6}).x)
    return e, math.sqrt(err(e)), float(np.max(np.abs(f - cos ** e)))


def spot_light(to_world: np.ndarray, intensity, cutoff: float, beam_width: float) -> tuple[dict, str, bool]:
    """A ``spot`` emitter: a GL spotlight at the translation of ``to_world``, along its +z,
    with spot_cutoff = cutoff_angle and the fitted exponent (:func:`spot_exponent`),
    diffuse = specular = I/π, attenuation (0, 0, 1). Returns (light, GL text with the fit's
    residual, whether exact: only a beam as wide as its cutoff with exponent 0 is).

    Raises ValueError for a cutoff above 90° (GL's spot_cutoff is at most 90°).
    """
    if not 0.0 < cutoff <= 90.0:
        raise ValueError(f"its cutoff_angle {cutoff:g}° is outside GL's spot_cutoff range (0, 90]")
    m = np.asarray(to_world, dtype=np.float64)
    d = m[:3, 2] / np.linalg.norm(m[:3, 2])
    e, rms, worst = spot_exponent(cutoff, beam_width)
    c = np.asarray(intensity, dtype=np.float64) / math.pi
    doc = {"position": _rgb(m[:3, 3]) + [1.0], "frame": "world", "ambient": [0.0, 0.0, 0.0],
           "diffuse": _rgb(c), "specular": _rgb(c), "attenuation": [0.0, 0.0, 1.0],
           "spot_direction": _rgb(d), "spot_cutoff": float(cutoff), "spot_exponent": e}
    gl = (f"spotlight at {_fmt(m[:3, 3])} along {_fmt(d)}, spot_cutoff {cutoff:g}°, spot_exponent {e:.4g} "
          f"(fit of the linear falloff from beam_width {beam_width:g}°: residual RMS {rms:.3g}, max {worst:.3g}), "
          f"diffuse = specular = I/π = {_fmt(c)}, attenuation (0, 0, 1)")
    return doc, gl, worst < 1e-9


def directional_light(direction, irradiance) -> tuple[dict, str]:
    """A ``directional`` emitter of irradiance E (W/m²) travelling along ``direction``: a
    GL light at w = 0 pointing back along it, diffuse = specular = E/π (exact, as
    :func:`point_light`)."""
    d = np.asarray(direction, dtype=np.float64)
    d = d / np.linalg.norm(d)
    c = np.asarray(irradiance, dtype=np.float64) / math.pi
    doc = {"position": _rgb(-d) + [0.0], "frame": "world", "ambient": [0.0, 0.0, 0.0],
           "diffuse": _rgb(c), "specular": _rgb(c)}
    return doc, f"directional (w = 0) towards {_fmt(-d)}, diffuse = specular = E/π = {_fmt(c)}"


def area_lights(P: np.ndarray, F: np.ndarray, radiance, grid: int) -> tuple[list[dict], str]:
    """GL lights standing for an ``area`` emitter of radiance Le on the world-space triangles
    (P, F) of its shape: a documented approximation, exact only in the far field.

    - planar shape (every face normal within 1e-6 of the mean): its triangles are split by
      their centroids into a ``grid`` × ``grid`` lattice over the shape's extent in its
      plane (axes: the principal axes of the centroids); each non-empty cell of area A_c
      becomes a GL spotlight at the cell's area-weighted centroid, along the normal, with
      spot_cutoff 90° and spot_exponent 1 (the cosine lobe of a Lambertian emitter:
      I(θ) = Le·A_c·cosθ) and diffuse = specular = Le·A_c/π. The cells together carry the
      emitter's power π·Le·A;
    - any other shape: one positional light at its area-weighted centroid radiating the
      emitter's power π·Le·A evenly, I = Le·A/4, diffuse = specular = Le·A/(4π) (exact in
      the far field of a sphere).

    Every light has attenuation (0, 0, 1). Returns the lights and a sentence for the table.
    """
    Le = np.asarray(radiance, dtype=np.float64)
    p = P[F]
    cross = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
    area = 0.5 * np.linalg.norm(cross, axis=1)
    total = float(area.sum())
    cen = p.mean(axis=1)
    unit = cross / np.maximum(2.0 * area, 1e-300)[:, None]
    n = (unit * area[:, None]).sum(axis=0)
    n_len = float(np.linalg.norm(n))
    planar = n_len > 0 and bool(np.all(unit[area > 0] @ (n / n_len) > 1.0 - 1e-6))
    base = {"frame": "world", "ambient": [0.0, 0.0, 0.0], "attenuation": [0.0, 0.0, 1.0]}
    if not planar:
        c = (cen * area[:, None]).sum(axis=0) / total
        colour = Le * total / (4.0 * math.pi)
        light = base | {"position": _rgb(c) + [1.0], "diffuse": _rgb(colour), "specular": _rgb(colour)}
        return [light], (f"one positional light at the centroid {_fmt(c)} radiating the power π·Le·A evenly "
                         f"(A = {total:.4g}): diffuse = specular = Le·A/(4π) = {_fmt(colour)}")
    n = n / n_len
    rel = cen - (cen * area[:, None]).sum(axis=0) / total
    rel -= np.outer(rel @ n, n)
    cov = (rel * area[:, None]).T @ rel
    axes = np.linalg.eigh(cov)[1][:, ::-1]
    e1 = axes[:, 0] - (axes[:, 0] @ n) * n
    e1 /= np.linalg.norm(e1) if np.linalg.norm(e1) > 0 else 1.0
    e2 = np.cross(n, e1)
    s, t = rel @ e1, rel @ e2

    def cell(x):
        lo, hi = x.min(), x.max()
        k = np.floor((x - lo) / max(hi - lo, 1e-300) * grid).astype(np.int64)
        return np.clip(k, 0, grid - 1)

    key = cell(s) * grid + cell(t)
    lights = []
    for k in np.unique(key):
        sel = key == k
        a = float(area[sel].sum())
        if a <= 0:
            continue
        c = (cen[sel] * area[sel, None]).sum(axis=0) / a
        colour = Le * a / math.pi
        lights.append(base | {"position": _rgb(c) + [1.0], "diffuse": _rgb(colour), "specular": _rgb(colour),
                              "spot_direction": _rgb(n), "spot_cutoff": 90.0, "spot_exponent": 1.0})
    return lights, (f"{len(lights)} GL spotlight{'s' if len(lights) != 1 else ''} ({grid}×{grid} cells of the "
                    f"emitting surface, A = {total:.4g}) along its normal {_fmt(n)}, spot_cutoff 90°, "
                    "spot_exponent 1 (a Lambertian emitter's cosine lobe), each diffuse = specular = Le·A_cell/π")


# ---- BSDFs ----------------------------------------------------------------------------------

def shininess(alpha: float | None) -> float:
    """GL's shininess n of a microfacet lobe of roughness α, by peak matching: the
    Blinn-Phong distribution (n + 2)/(2π)·cosⁿθ_h and Beckmann's (or GGX's) both peak at
    1/(πα²) when α = √(2/(n + 2)), so n = 2/α² − 2 (the relation of Walter et al.,
    "Microfacet models for refraction through rough surfaces", EGSR 2007), clamped to
    GL's [0, 128];
    a delta lobe (α None or 0) gets :data:`SMOOTH_SHININESS`."""
    if alpha is None or alpha <= 0.0:
        return SMOOTH_SHININESS
    return float(min(max(2.0 / (alpha * alpha) - 2.0, 0.0), GL_SHININESS_MAX))


def material(diffuse, specular, alpha: float | None, emission=(0.0, 0.0, 0.0)) -> dict:
    """A GL material from a BSDF's reflectances at normal incidence (linear RGB):
    diffuse = Kd (π·f_diffuse(n, n)), specular = Ks (the glossy and delta lobes' albedo),
    ambient = Kd + Ks (the BSDF's whole albedo, so that a uniform environment, GL's global
    ambient, is reflected as a physical surface that nothing occludes reflects it), the
    shininess of :func:`shininess` and the emitted radiance as emission."""
    kd, ks = np.asarray(diffuse, dtype=np.float64), np.asarray(specular, dtype=np.float64)
    return {"ambient": _rgb(kd + ks), "diffuse": _rgb(kd), "specular": _rgb(ks),
            "emission": _rgb(emission), "shininess": shininess(alpha) if np.any(ks > 0) else 0.0}


def principled_reflectances(base_color, metallic: float, specular: float, spec_tint: float,
                            spec_trans: float) -> tuple[np.ndarray, np.ndarray]:
    """Kd and Ks of Mitsuba's ``principled`` (Disney's model) at normal incidence, in closed
    form: Kd = base_color·(1 − metallic)·(1 − spec_trans) (Disney's diffuse at normal
    incidence is base_color/π); Ks = (1 − metallic)·(1 − spec_trans)·0.08·specular·
    lerp(1, tint, spec_tint) + metallic·base_color, tint = base_color / its luminance
    (the dielectric Fresnel reflectance at normal incidence, ((η − 1)/(η + 1))² = 0.08·
    specular, Mitsuba's ``principled`` η from ``specular``)."""
    c = np.asarray(base_color, dtype=np.float64)
    lum = float(c @ [0.212671, 0.715160, 0.072169])
    tint = c / lum if lum > 0 else np.ones(3)
    dielectric = 0.08 * specular * ((1.0 - spec_tint) + spec_tint * tint)
    kd = c * (1.0 - metallic) * (1.0 - spec_trans)
    ks = (1.0 - metallic) * (1.0 - spec_trans) * dielectric + metallic * c
    return kd, ks
