"""The one lighting function: OpenGL 2.1's fixed-function lighting (section 2.14.1).

Eye space throughout; u⊙v = max(u·v, 0). For a point V with normal n and material m::

    c = e_m + a_m·a_global
        + Σ_i att_i · spot_i · [ a_m·a_i + (n⊙L_i)·d_m·d_i + f_i·(n⊙h_i)^s · s_m·s_i ]

- positional light (w ≠ 0): L_i = normalize(P_i − V), d = |P_i − V|,
  att_i = 1 / (k0 + k1·d + k2·d²); directional (w = 0): L_i = normalize(P_i.xyz), att_i = 1;
- spot_i = 1 if cutoff = 180, else (−L_i·ŝ_i)^e if −L_i·ŝ_i ≥ cos(cutoff), else 0
  (applied to directional lights too, as Mesa does);
- f_i = 1 if n·L_i > 0 else 0; Blinn (OpenGL): h_i = normalize(L_i + E) with E = (0, 0, 1),
  or normalize(−V) with a local viewer; Phong (the seed): (R_i⊙E)^s, R_i = 2(n·L_i)n − L_i;
- 0⁰ = 1 (shininess 0, spot exponent 0);
- separate specular: the specular sum is a second colour, clamped on its own.

Colours are linear RGB (alpha is not carried). The kernel is *traced from the scene*:
a term the scene cannot use (no spotlight, black specular, no attenuation, no local
viewer, ...) is not in it, and every number that may change between frames of a sweep is
an opaque Dr.Jit variable, so a sweep reuses one compiled kernel.

References: OpenGL 2.1 specification, section 2.14.1 and table 2.11; Mesa's
``src/mesa/main/ffvertex_prog.c``; B. T. Phong, "Illumination for computer generated
pictures", CACM 18(6), 1975; J. F. Blinn, "Models of light reflection for computer
synthesized pictures", SIGGRAPH 1977.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from types import SimpleNamespace
from typing import Any, Sequence

import numpy as np

from ._platform import dr, jit, to_jit
from .scene import Light, Material, Scene

__all__ = ["Precision", "precision_types", "MaterialArrays", "LightingSetup", "light", "color_sum"]

Precision = str  # "float32" | "float64"


def precision_types(precision: Precision) -> SimpleNamespace:
    """Dr.Jit types for ``"float32"`` or ``"float64"``: Float, Array3, UInt32, Bool."""
    if precision == "float32":
        return SimpleNamespace(name=precision, Float=jit.Float, Array3=jit.Array3f, UInt32=jit.UInt32,
                               Bool=jit.Bool, np=np.float32)
    if precision == "float64":
        return SimpleNamespace(name=precision, Float=jit.Float64, Array3=jit.Array3f64, UInt32=jit.UInt32,
                               Bool=jit.Bool, np=np.float64)
    raise ValueError(f"precision must be 'float32' or 'float64' (got {precision!r})")


def _opaque3(T, v: Sequence[float]):
    return T.Array3(*(dr.opaque(T.Float, float(x)) for x in v[:3]))


def _nonzero(v: Sequence[float]) -> bool:
    return any(float(x) != 0.0 for x in v[:3])


@dataclass
class MaterialArrays:
    """Material terms at the shaded points: Array3 (linear RGB) ``ambient``, ``diffuse``,
    ``specular``, ``emission``, and Float ``shininess``. Either one opaque value for all
    points or gathered per point; ``None`` marks a term that is zero for every object.
    """

    ambient: Any
    diffuse: Any
    specular: Any
    emission: Any
    shininess: Any


class _LightTerms:
    """One light in eye space, with the facts that decide which code is traced."""

    def __init__(self, light: Light, view: np.ndarray, T, any_ambient: bool, any_specular: bool):
        p = light.eye_position(view)
        self.positional = p[3] != 0.0
        k0, k1, k2 = light.attenuation
        # A constant attenuation alone is a constant factor: fold it into the colours.
        self.attenuated = self.positional and (k1 != 0.0 or k2 != 0.0)
        scale = 1.0 / k0 if (self.positional and not self.attenuated) else 1.0
        self.has_ambient = any_ambient and _nonzero(light.ambient)
        self.has_diffuse = _nonzero(light.diffuse)
        self.has_specular = any_specular and _nonzero(light.specular)
        if self.positional:
            self.P = _opaque3(T, p[:3] / p[3])
        else:
            d = p[:3]
            length = np.linalg.norm(d)
            self.L = _opaque3(T, d / length if length > 0 else d)
        if self.attenuated:
            self.k = [dr.opaque(T.Float, k) for k in (k0, k1, k2)]
        self.ambient = _opaque3(T, np.multiply(light.ambient[:3], scale)) if self.has_ambient else None
        self.diffuse = _opaque3(T, np.multiply(light.diffuse[:3], scale)) if self.has_diffuse else None
        self.specular = _opaque3(T, np.multiply(light.specular[:3], scale)) if self.has_specular else None
        self.spot = light.is_spot
        if self.spot:
            s = light.eye_spot_direction(view)
            length = np.linalg.norm(s)
            self.s_hat = _opaque3(T, s / length if length > 0 else s)
            self.cos_cutoff = dr.opaque(T.Float, math.cos(math.radians(light.spot_cutoff)))
            self.spot_exp = dr.opaque(T.Float, light.spot_exponent) if light.spot_exponent != 0.0 else None


class LightingSetup:
    """Everything the lighting function needs from a scene, in eye space, as Dr.Jit values.

    Build once per scene and precision; :func:`light` traces only the terms it flags.
    """

    def __init__(self, scene: Scene, T):
        self.T = T
        lit = [o for o in scene.objects if o.lit]
        mats = [m for o in lit for m in ((o.material, o.back_material) if scene.light_model.two_side else (o.material,))]
        self.any_ambient = any(_nonzero(m.ambient) for m in mats)
        self.any_specular = any(_nonzero(m.specular) for m in mats)
        self.any_emission = any(_nonzero(m.emission) for m in mats)
        shiny = {m.shininess == 0.0 for m in mats if _nonzero(m.specular)}
        self.shininess_zero = shiny == {True}     # every visible power is 0⁰ = 1: no power at all
        # 0⁰ needs a guard wherever any material has shininess 0, specular or not: a black
        # specular times NaN is still NaN
        self.shininess_mixed = not self.shininess_zero and any(m.shininess == 0.0 for m in mats)
        view = scene.camera.view
        self.lights = [_LightTerms(li, view, T, self.any_ambient, self.any_specular) for li in scene.lights]
        self.any_specular = self.any_specular and any(t.has_specular for t in self.lights)
        g = scene.light_model.ambient
        self.global_ambient = _opaque3(T, g) if (self.any_ambient and _nonzero(g)) else None
        self.local_viewer = scene.light_model.local_viewer
        self.separate_specular = scene.light_model.separate_specular
        self.model = scene.options.specular
        self.normalize = scene.options.normalize
        self.clamp = scene.options.clamp

    def uniform_material(self, m: Material) -> MaterialArrays:
        """One material for every point, as opaque values."""
        T = self.T
        return MaterialArrays(
            ambient=_opaque3(T, m.ambient) if self.any_ambient else None,
            diffuse=_opaque3(T, m.diffuse),
            specular=_opaque3(T, m.specular) if self.any_specular else None,
            emission=_opaque3(T, m.emission) if self.any_emission else None,
            shininess=dr.opaque(T.Float, m.shininess) if self.any_specular and not self.shininess_zero else None,
        )

    def gathered_material(self, materials: Sequence[Material], index) -> MaterialArrays:
        """Per-point materials: ``materials[index]`` for a UInt32 ``index`` per point."""
        T = self.T

        def table3(attr):
            a = np.array([getattr(m, attr)[:3] for m in materials], dtype=T.np)
            return dr.gather(T.Array3, T.Array3(*(to_jit(T.Float, a[:, c]) for c in range(3))), index)

        shin = to_jit(T.Float, [m.shininess for m in materials])
        return MaterialArrays(
            ambient=table3("ambient") if self.any_ambient else None,
            diffuse=table3("diffuse"),
            specular=table3("specular") if self.any_specular else None,
            emission=table3("emission") if self.any_emission else None,
            shininess=dr.gather(T.Float, shin, index) if self.any_specular and not self.shininess_zero else None,
        )


def _dot(u, v):
    """u·v as a plain sum of products, without fused multiply-add.

    ``dr.dot`` contracts to FMA, which turns an exact cancellation into a product's
    rounding error: n = (a, 0, a) against L = (−b, b, b) gives ±6e-10 instead of 0, and
    the gate f_i = [n·L > 0] flips where GL (Mesa's DP3) gives exactly 0.
    """
    return u.x * v.x + u.y * v.y + u.z * v.z


def _power(x, e, zero_possible: bool):
    """x^e for x ≥ 0 with OpenGL's 0⁰ = 1 (``dr.power(0, 0)`` is NaN)."""
    p = dr.power(x, e)
    return dr.select(e == 0, 1.0, p) if zero_possible else p


def light(V, n, m: MaterialArrays, setup: LightingSetup):
    """Lit colour at eye-space points: the equation in this module's docstring.

    Parameters
    ----------
    V : Array3 (float32 or float64)
        Points, eye space (the eye at the origin looking down −z).
    n : Array3
        Normals, eye space, used as given (unit only when the caller normalised them, as
        with ``GL_NORMALIZE``).
    m : MaterialArrays
        Material at each point (front, or back with ``-n`` for two-sided back faces).
    setup : LightingSetup
        The scene's lights and light model.

    Returns
    -------
    (primary, secondary) : (Array3, Array3 or None)
        Linear RGB. ``secondary`` is the specular sum when the scene uses
        ``separate_specular``, else ``None`` (specular is in ``primary``). Each is clamped
        to [0, 1] when ``options.clamp`` (GL's vertex colour clamp).
    """
    T = setup.T
    zero = T.Array3(0.0)
    c = zero
    spec_sum = zero
    if m.emission is not None:
        c = c + m.emission
    if setup.global_ambient is not None and m.ambient is not None:
        c = c + m.ambient * setup.global_ambient
    if setup.normalize:
        n = dr.normalize(n)

    # ---- Eye vector: constant (infinite viewer) or per point (local viewer) ----
    if setup.any_specular:
        E = dr.normalize(-V) if setup.local_viewer else T.Array3(0.0, 0.0, 1.0)

    for t in setup.lights:
        # ---- Light vector and distance attenuation ----
        att = None
        if t.positional:
            VP = t.P - V
            d2 = dr.squared_norm(VP)
            d = dr.sqrt(d2)
            L = VP / d
            if t.attenuated:
                att = dr.rcp(t.k[0] + t.k[1] * d + t.k[2] * d2)
        else:
            L = t.L

        # ---- Spotlight: (−L·ŝ)^e inside the cone, 0 outside ----
        if t.spot:
            cos_angle = -_dot(L, t.s_hat)
            inside = cos_angle >= t.cos_cutoff
            spot = dr.select(inside, 1.0, 0.0) if t.spot_exp is None else \
                dr.select(inside, _power(dr.maximum(cos_angle, 0.0), t.spot_exp, True), 0.0)
            att = spot if att is None else att * spot

        # ---- Ambient + diffuse ----
        nL = _dot(n, L)
        term = None
        if t.has_ambient and m.ambient is not None:
            term = m.ambient * t.ambient
        if t.has_diffuse:
            diff = dr.maximum(nL, 0.0) * (m.diffuse * t.diffuse)
            term = diff if term is None else term + diff

        # ---- Specular: f_i · (n⊙h)^s (Blinn) or f_i · (R⊙E)^s (Phong) ----
        spec = None
        if t.has_specular and setup.any_specular:
            if setup.model == "blinn":
                cos_s = _dot(n, dr.normalize(L + E))
            else:
                R = 2.0 * nL * n - L
                cos_s = _dot(R, E)
            cos_s = dr.maximum(cos_s, 0.0)
            if setup.shininess_zero:
                power = T.Float(1.0)
            else:
                power = _power(cos_s, m.shininess, setup.shininess_mixed)
            spec = dr.select(nL > 0.0, power, 0.0) * (m.specular * t.specular)

        # ---- Accumulate: att_i · spot_i · [...] ----
        if spec is not None and not setup.separate_specular:
            term = spec if term is None else term + spec
            spec = None
        if term is not None:
            c = c + (term if att is None else att * term)
        if spec is not None:
            spec_sum = spec_sum + (spec if att is None else att * spec)

    secondary = spec_sum if setup.separate_specular else None
    if setup.clamp:
        c = dr.clip(c, 0.0, 1.0)
        if secondary is not None:
            secondary = dr.clip(secondary, 0.0, 1.0)
    return c, secondary


def color_sum(primary, secondary, clamp: bool):
    """GL's colour sum (section 3.9): primary + secondary, clamped like a fixed-point buffer."""
    c = primary if secondary is None else primary + secondary
    return dr.clip(c, 0.0, 1.0) if (clamp and secondary is not None) else c
