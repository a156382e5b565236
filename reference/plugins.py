"""Mitsuba 3 plugins for the *physical* reference tier: OpenGL's materials and spotlight.

The exact tier reproduces OpenGL 2.1's fixed-function lighting equation; the physical tier
asks what a light-transport simulation makes of the *same* scene description. That needs
two things Mitsuba 3 does not ship:

``glphong`` (:class:`GLPhongBSDF`)
    OpenGL's material (diffuse ρd, specular ρs, shininess s) as an energy-normalised,
    importance-sampled BSDF: a Lambertian term plus a normalised Phong or Blinn–Phong lobe.

``glspot`` (:class:`GLSpotEmitter`)
    OpenGL's spotlight (position, spot direction, cutoff, exponent) as a point light with
    the ``cosᵉα`` profile.

Both are registered with Mitsuba's plugin system when this module is imported, so
``mi.load_dict({"type": "glphong", ...})`` and ``{"type": "glspot", ...}`` work after
``import reference.plugins``. The module imports Mitsuba through
:mod:`localmodel._platform`, which selects the variant (RGB variants only: colours are
``mi.Color3f``).

Conventions
-----------
- Colours are linear RGB; reflectances ρd, ρs are dimensionless albedos in [0, 1].
- BSDF methods work in Mitsuba's *local shading frame*: the normal is +z, ``si.wi`` and
  ``wo`` point *away* from the surface, and ``eval`` returns f(ωi, ωo)·cosθo (the cosine
  factor included, as for every Mitsuba BSDF); ``sample`` returns f·cosθo / pdf.
- The spotlight's intensity is a radiant intensity (W/sr in a physical reading; any
  consistent unit works, the comparison is linear in it); irradiance at distance d and
  incidence angle θ is I·spot(α)·cosθ / d².
- 0⁰ = 1 everywhere, as in OpenGL (``dr.power(0, 0)`` with an array exponent is NaN in
  Dr.Jit, so powers go through a guard).

References
----------
- The Khronos Group, *The OpenGL Graphics System: A Specification*, version 2.1 (2006),
  section 2.14.1 "Lighting" (the spotlight factor and the specular power term).
- E. P. F. Lafortune and Y. D. Willems, "Using the modified Phong reflectance model for
  physically based rendering", Tech. Rep. CW197, KU Leuven, 1994 (the (s+2)/(2π)
  normalisation and the cosˢ-lobe sampling).
- R. R. Lewis, "Making shaders more physically plausible", Computer Graphics Forum 13(2),
  1994 (energy conservation of the normalised Phong BRDF).
- T. Akenine-Möller, E. Haines and N. Hoffman, *Real-Time Rendering*, 3rd ed., 2008,
  section 7.6 (the (s+8)/(8π) normalisation of the Blinn–Phong lobe).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from localmodel._platform import dr, mi

__all__ = [
    "GLPhongBSDF",
    "GLSpotEmitter",
    "clamp_energy",
    "gl_spot_profile",
]

_LOBES = ("phong", "blinn")


# --------------------------------------------------------------------------------------
# Helpers
# --------------------------------------------------------------------------------------

def _pow0(x, e):
    """``x**e`` for ``x ≥ 0`` with OpenGL's 0⁰ = 1, NaN-free (also in AD).

    ``x`` and ``e`` are Dr.Jit arrays (``e`` may be a width-1 array). Lanes with x ≤ 0 give
    1 where e = 0 and 0 otherwise; the power itself only sees positive bases.
    """
    positive = x > 0.0
    p = dr.power(dr.select(positive, x, 1.0), e)
    return dr.select(positive, p, dr.select(e == 0.0, 1.0, 0.0))


def _prop_rgb(props, name: str, default: Sequence[float]) -> tuple[float, float, float]:
    """An RGB property as three floats: a float (grey) or any 3-vector / colour."""
    if name not in props:
        return tuple(float(c) for c in default)
    v = props[name]
    if isinstance(v, mi.Object):
        raise TypeError(f"'{name}' must be a constant RGB value (float or 3-vector), "
                        f"not a {type(v).__name__} object")
    if isinstance(v, (int, float)):
        return (float(v),) * 3
    rgb = tuple(float(c) for c in v)
    if len(rgb) != 3:
        raise ValueError(f"'{name}' must have 3 components, got {len(rgb)}")
    return rgb


def _prop_vec3(props, name: str, default: Sequence[float]) -> tuple[float, float, float]:
    if name not in props:
        return tuple(float(c) for c in default)
    v = tuple(float(c) for c in props[name])
    if len(v) != 3:
        raise ValueError(f"'{name}' must have 3 components, got {len(v)}")
    return v


def _prop_float(props, name: str, default: float) -> float:
    return float(props[name]) if name in props else float(default)


def _prop_bool(props, name: str, default: bool) -> bool:
    return bool(props[name]) if name in props else bool(default)


def _mean3(c):
    """Mean of an ``mi.Color3f``'s channels (a ``mi.Float``)."""
    return (c.x + c.y + c.z) * (1.0 / 3.0)


def clamp_energy(diffuse, specular):
    """Scale ρd and ρs so that ρd + ρs ≤ 1 in every channel.

    OpenGL materials routinely have ρd + ρs > 1 (e.g. white diffuse with white
    specular), which no passive surface can reflect. This divides both by the same
    factor, ``max(1, max over channels of ρd + ρs)``, so their ratio (the hue and the
    diffuse/specular balance) is kept.

    Parameters
    ----------
    diffuse, specular : array_like, shape (3,) (or broadcastable)
        Linear RGB reflectances.

    Returns
    -------
    diffuse, specular : numpy.ndarray, float64
        The scaled reflectances.
    factor : float
        The divisor; 1.0 means the inputs were already energy-conserving (and are
        returned unchanged).
    """
    d = np.asarray(diffuse, dtype=np.float64)
    s = np.asarray(specular, dtype=np.float64)
    if np.any(d < 0) or np.any(s < 0):
        raise ValueError("reflectances must be non-negative")
    factor = float(max(1.0, float(np.max(d + s))))
    return d / factor, s / factor, factor


def gl_spot_profile(cos_alpha, cutoff_deg: float, exponent: float):
    """OpenGL 2.1's spotlight factor (section 2.14.1), in numpy (float64).

    ``spot = max(cosα, 0)^e`` where ``cosα ≥ cos(cutoff)``, else 0, with 0⁰ = 1 and
    ``cos(cutoff)`` computed as ``cos(radians(cutoff))`` in double precision (the same
    test as :mod:`localmodel.lighting`; at cutoff = 90° this is 6.1e-17, so points exactly
    perpendicular to the spot axis and everything behind the light are dark).

    Parameters
    ----------
    cos_alpha : array_like
        Cosine between the spot direction and the direction from the light to the point.
    cutoff_deg : float
        Cutoff angle in degrees, in [0, 90].
    exponent : float
        Spot exponent e ≥ 0.

    Returns
    -------
    numpy.ndarray
        The factor in [0, 1], same shape as ``cos_alpha``.
    """
    c = np.asarray(cos_alpha, dtype=np.float64)
    inside = c >= math.cos(math.radians(cutoff_deg))
    if exponent == 0.0:
        powed = np.ones_like(c)
    else:
        powed = np.maximum(c, 0.0) ** exponent
    return np.where(inside, powed, 0.0)


# --------------------------------------------------------------------------------------
# BSDF
# --------------------------------------------------------------------------------------

class GLPhongBSDF(mi.BSDF):
    r"""OpenGL's material as a normalised, importance-sampled Phong / Blinn–Phong BSDF.

    .. math::

        f(\omega_i, \omega_o) = \frac{\rho_d}{\pi} + \rho_s \, L(\omega_i, \omega_o)

    with one of two normalised lobes (``lobe`` property)

    - ``"phong"`` (Lafortune & Willems 1994; Lewis 1994):
      :math:`L = \frac{s+2}{2\pi}\max(0, R\cdot\omega_o)^s`, :math:`R` the mirror image of
      :math:`\omega_i` about the normal. Energy-conserving: the lobe's directional albedo is
      ≤ 1 with equality at normal incidence.
    - ``"blinn"`` (Akenine-Möller et al.):
      :math:`L = \frac{s+8}{8\pi}\max(0, n\cdot h)^s`, :math:`h` the normalised half
      vector of :math:`\omega_i` and :math:`\omega_o`. This normalisation is an
      approximation and not energy-conserving: the lobe's directional albedo at normal
      incidence is 1.0243 (s = 1), 1.0752 (its maximum, s ≈ 8.8), 1.0181 (s = 100), and it
      exceeds 1 only near normal incidence, θi ≲ 20° (``tests/test_physical_plugins.py``).

    0⁰ = 1 (OpenGL): with s = 0 either lobe is the constant :math:`\rho_s/\pi` over the
    whole upper hemisphere.

    All directions are in the local shading frame (normal +z), pointing away from the
    surface. ``eval`` returns :math:`f\cos\theta_o` (Mitsuba's convention). One-sided by
    default: zero unless :math:`\cos\theta_i > 0` and :math:`\cos\theta_o > 0`; with
    ``two_sided`` a query from the back side is mirrored to the front (like Mitsuba's
    ``twosided`` adapter).

    Sampling picks the diffuse component with probability
    :math:`\bar\rho_d / (\bar\rho_d + \bar\rho_s)` (channel means; pure diffuse when
    ρs = 0, pure lobe when ρd = 0), then

    - diffuse: cosine-weighted hemisphere, pdf :math:`\cos\theta_o/\pi`;
    - Phong: :math:`\cos\alpha = u^{1/(s+1)}` about :math:`R`, pdf
      :math:`\frac{s+1}{2\pi}\cos^s\alpha` (for s = 0 the lobe covers the whole
      hemisphere, so it is sampled about the normal instead, pdf :math:`1/(2\pi)`);
    - Blinn: :math:`h` with :math:`\cos\theta_h = u^{1/(s+1)}` about the normal, mirrored
      :math:`\omega_o = 2(\omega_i\cdot h)h - \omega_i`, pdf
      :math:`\frac{s+1}{2\pi}\cos^s\theta_h / (4\,|\omega_o\cdot h|)`.

    Directions below the horizon get weight 0. ``pdf`` and ``eval_pdf`` return the density
    of this mixture, so multiple importance sampling in the integrators is exact.

    Properties
    ----------
    diffuse : RGB (float or 3-vector), default 0.5
        ρd, the Lambertian albedo.
    specular : RGB, default 0
        ρs, the lobe's scale (its albedo at normal incidence for ``phong``).
    shininess : float ≥ 0, default 0
        The exponent s (OpenGL's ``GL_SHININESS``).
    lobe : string, default ``"phong"``
        ``"phong"`` or ``"blinn"``.
    two_sided : bool, default False
        Reflect on both sides.

    Colours are taken as given; use :func:`clamp_energy` first to make ρd + ρs ≤ 1.
    ``traverse`` exposes ``diffuse``, ``specular`` (differentiable) and ``shininess``.
    """

    def __init__(self, props):
        mi.BSDF.__init__(self, props)
        d = _prop_rgb(props, "diffuse", (0.5, 0.5, 0.5))
        s = _prop_rgb(props, "specular", (0.0, 0.0, 0.0))
        shininess = _prop_float(props, "shininess", 0.0)
        lobe = props.get("lobe", "phong")
        self.two_sided = _prop_bool(props, "two_sided", False)

        if lobe not in _LOBES:
            raise ValueError(f"glphong: 'lobe' must be one of {_LOBES}, got {lobe!r}")
        if min(d) < 0 or min(s) < 0:
            raise ValueError("glphong: 'diffuse' and 'specular' must be non-negative")
        if not (shininess >= 0.0 and math.isfinite(shininess)):
            raise ValueError(f"glphong: 'shininess' must be finite and >= 0, got {shininess}")

        self.lobe = lobe
        # Opaque: a sweep over materials reuses one compiled kernel.
        self.diffuse = dr.opaque(mi.Color3f, d)
        self.specular = dr.opaque(mi.Color3f, s)
        self.shininess = dr.opaque(mi.Float, shininess)

        sides = mi.BSDFFlags.FrontSide
        if self.two_sided:
            sides = sides | mi.BSDFFlags.BackSide
        diffuse_flags = mi.BSDFFlags.DiffuseReflection | sides
        glossy_flags = mi.BSDFFlags.GlossyReflection | sides
        self.m_components = [diffuse_flags, glossy_flags]
        self.m_flags = diffuse_flags | glossy_flags

    # ---- internals (all Dr.Jit, local frame) ----

    def _to_front(self, wi):
        """(wi on the front side, flip mask): mirror a back-side query when two-sided."""
        if not self.two_sided:
            return wi, mi.Bool(False)
        flip = wi.z < 0.0
        return mi.Vector3f(wi.x, wi.y, dr.select(flip, -wi.z, wi.z)), flip

    @staticmethod
    def _flip_z(v, flip):
        return mi.Vector3f(v.x, v.y, dr.select(flip, -v.z, v.z))

    def _enabled(self, ctx):
        return (ctx.is_enabled(mi.BSDFFlags.DiffuseReflection, 0),
                ctx.is_enabled(mi.BSDFFlags.GlossyReflection, 1))

    def _spec_prob(self, has_diffuse: bool, has_glossy: bool):
        """Probability of sampling the lobe: mean ρs / (mean ρd + mean ρs)."""
        md = _mean3(self.diffuse) if has_diffuse else mi.Float(0.0)
        ms = _mean3(self.specular) if has_glossy else mi.Float(0.0)
        total = md + ms
        return dr.select(total > 0.0, ms / dr.select(total > 0.0, total, 1.0), 0.0)

    def _phong_axis(self, wi):
        """Sampling axis of the Phong lobe: R, or the normal when s = 0 (see class doc)."""
        r = mi.reflect(wi)
        return dr.select(self.shininess == 0.0, mi.Vector3f(0.0, 0.0, 1.0), r)

    def _lobe_value(self, wi, wo):
        """The normalised lobe L(ωi, ωo) (without ρs and without the cosine)."""
        s = self.shininess
        if self.lobe == "phong":
            c = dr.dot(mi.reflect(wi), wo)
            return (s + 2.0) * (0.5 * dr.inv_pi) * _pow0(dr.maximum(c, 0.0), s)
        h = dr.normalize(wi + wo)
        return (s + 8.0) * (0.125 * dr.inv_pi) * _pow0(dr.maximum(h.z, 0.0), s)

    def _lobe_pdf(self, wi, wo):
        """Solid-angle density of the lobe's sampling routine at ωo (upper hemisphere)."""
        s = self.shininess
        norm = (s + 1.0) * (0.5 * dr.inv_pi)
        if self.lobe == "phong":
            c = dr.dot(self._phong_axis(wi), wo)
            return dr.select(c > 0.0, norm * _pow0(c, s), 0.0)
        h = dr.normalize(wi + wo)
        wo_h = dr.dot(wo, h)
        pdf_h = dr.select(h.z > 0.0, norm * _pow0(dr.maximum(h.z, 0.0), s), 0.0)
        return dr.select(wo_h > 0.0, pdf_h / (4.0 * dr.select(wo_h > 0.0, wo_h, 1.0)), 0.0)

    def _eval_pdf_front(self, ctx, wi, wo, active):
        """(f·cosθo, mixture pdf) for wi, wo on the front side."""
        has_diffuse, has_glossy = self._enabled(ctx)
        cos_i, cos_o = wi.z, wo.z
        valid = active & (cos_i > 0.0) & (cos_o > 0.0)

        f = dr.zeros(mi.Color3f)
        pdf = mi.Float(0.0)
        p_spec = self._spec_prob(has_diffuse, has_glossy)
        if has_diffuse:
            f += self.diffuse * dr.inv_pi
            pdf += (1.0 - p_spec) * (cos_o * dr.inv_pi)
        if has_glossy:
            f += self.specular * self._lobe_value(wi, wo)
            pdf += p_spec * self._lobe_pdf(wi, wo)

        value = dr.select(valid, f * cos_o, 0.0)
        return value, dr.select(valid, pdf, 0.0)

    def _sample_cos_power(self, axis, u):
        """Direction with cos α = u.x^(1/(s+1)) about ``axis``, azimuth 2π·u.y."""
        cos_a = dr.power(u.x, dr.rcp(self.shininess + 1.0))
        sin_a = dr.safe_sqrt(1.0 - cos_a * cos_a)
        sin_p, cos_p = dr.sincos(dr.two_pi * u.y)
        local = mi.Vector3f(cos_p * sin_a, sin_p * sin_a, cos_a)
        return mi.Frame3f(axis).to_world(local)

    # ---- mi.BSDF interface ----

    def sample(self, ctx, si, sample1, sample2, active=True):
        has_diffuse, has_glossy = self._enabled(ctx)
        wi, flip = self._to_front(si.wi)
        active = mi.Bool(active) & (wi.z > 0.0)

        p_spec = self._spec_prob(has_diffuse, has_glossy)
        pick_lobe = sample1 < p_spec

        wo = mi.warp.square_to_cosine_hemisphere(sample2)
        if has_glossy:
            if self.lobe == "phong":
                wo_lobe = self._sample_cos_power(self._phong_axis(wi), sample2)
            else:
                h = self._sample_cos_power(mi.Vector3f(0.0, 0.0, 1.0), sample2)
                wo_lobe = mi.reflect(wi, h)
            wo = dr.select(pick_lobe, wo_lobe, wo)

        value, pdf = self._eval_pdf_front(ctx, wi, wo, active)
        active &= (wo.z > 0.0) & (pdf > 0.0)

        bs = dr.zeros(mi.BSDFSample3f)
        bs.wo = self._flip_z(wo, flip) if self.two_sided else wo
        bs.pdf = dr.select(active, pdf, 0.0)
        bs.eta = 1.0
        bs.sampled_component = dr.select(pick_lobe, mi.UInt32(1), mi.UInt32(0))
        bs.sampled_type = dr.select(pick_lobe, mi.UInt32(+mi.BSDFFlags.GlossyReflection),
                                    mi.UInt32(+mi.BSDFFlags.DiffuseReflection))
        weight = dr.select(active, value / dr.select(active, pdf, 1.0), 0.0)
        return bs, weight

    def eval(self, ctx, si, wo, active=True):
        return self.eval_pdf(ctx, si, wo, active)[0]

    def pdf(self, ctx, si, wo, active=True):
        return self.eval_pdf(ctx, si, wo, active)[1]

    def eval_pdf(self, ctx, si, wo, active=True):
        wi, flip = self._to_front(si.wi)
        if self.two_sided:
            wo = self._flip_z(wo, flip)
        return self._eval_pdf_front(ctx, wi, wo, mi.Bool(active))

    def eval_diffuse_reflectance(self, si, active=True):
        return dr.select(mi.Bool(active), self.diffuse, 0.0)

    def traverse(self, callback):
        callback.put("diffuse", self.diffuse, mi.ParamFlags.Differentiable)
        callback.put("specular", self.specular, mi.ParamFlags.Differentiable)
        callback.put("shininess", self.shininess, mi.ParamFlags.NonDifferentiable)

    def parameters_changed(self, keys):
        pass  # every derived quantity is computed in the kernel from the parameters

    def to_string(self):
        return ("GLPhongBSDF[\n"
                f"  diffuse = {self.diffuse},\n"
                f"  specular = {self.specular},\n"
                f"  shininess = {self.shininess},\n"
                f"  lobe = {self.lobe},\n"
                f"  two_sided = {self.two_sided}\n"
                "]")


# --------------------------------------------------------------------------------------
# Emitter
# --------------------------------------------------------------------------------------

class GLSpotEmitter(mi.Emitter):
    r"""OpenGL's spotlight (OpenGL 2.1 §2.14.1) as a Mitsuba point light.

    A point light at ``position`` whose radiant intensity towards a point x is

    .. math::

        I(x) = I_0 \cdot \mathrm{spot}(\cos\alpha), \quad
        \cos\alpha = \hat{d}\cdot\frac{x - p}{\lVert x - p\rVert}, \quad
        \mathrm{spot}(c) = \begin{cases} \max(c, 0)^e & c \ge \cos(\mathrm{cutoff}) \\
                                          0 & \text{otherwise} \end{cases}

    with 0⁰ = 1 (so e = 0 gives a hard-edged cone). This is the spot factor of OpenGL's
    lighting equation, without OpenGL's distance attenuation: physically, irradiance falls
    off as 1/d², which this emitter applies (``sample_direction``'s weight is
    I₀·spot/d²). The profile is :mod:`localmodel.lighting`'s: ``cos(cutoff)`` computed in
    double precision, rounded to float32, compared with the float32 cosα (inclusive);
    :func:`gl_spot_profile` makes the same test in float64, so the two can only disagree
    for cosα within a float32 rounding of cos(cutoff).

    World space throughout; ``direction`` is the direction the spot points to (OpenGL's
    ``GL_SPOT_DIRECTION``, normalised here). ``m_flags = DeltaPosition``: the light can
    only be reached by next-event estimation; ``eval`` and ``pdf_direction`` are 0.
    ``sample_ray`` (for light tracing) samples the cone proportionally to cosᵉα.

    Properties
    ----------
    position : 3-vector, default (0, 0, 0)
        The light's position p.
    direction : 3-vector, default (0, 0, -1)
        Spot direction d̂ (OpenGL's default), any non-zero length.
    cutoff : float, degrees in [0, 90], default 90
        Half-angle of the cone. (OpenGL's 180 — no spot — is Mitsuba's ``point``.)
    exponent : float ≥ 0, default 0
        Spot exponent e (``GL_SPOT_EXPONENT``).
    intensity : RGB (float or 3-vector), default 1
        Radiant intensity I₀ on the axis.

    ``traverse`` exposes ``intensity`` (differentiable), ``position``, ``direction`` and
    ``exponent``.
    """

    def __init__(self, props):
        mi.Emitter.__init__(self, props)
        position = _prop_vec3(props, "position", (0.0, 0.0, 0.0))
        direction = np.asarray(_prop_vec3(props, "direction", (0.0, 0.0, -1.0)))
        cutoff = _prop_float(props, "cutoff", 90.0)
        exponent = _prop_float(props, "exponent", 0.0)
        intensity = _prop_rgb(props, "intensity", (1.0, 1.0, 1.0))

        norm = float(np.linalg.norm(direction))
        if not (norm > 0.0 and math.isfinite(norm)):
            raise ValueError("glspot: 'direction' must be a finite non-zero vector")
        if not 0.0 <= cutoff <= 90.0:
            raise ValueError(f"glspot: 'cutoff' must be in [0, 90] degrees, got {cutoff} "
                             "(use Mitsuba's 'point' emitter for OpenGL's cutoff 180)")
        if not (exponent >= 0.0 and math.isfinite(exponent)):
            raise ValueError(f"glspot: 'exponent' must be finite and >= 0, got {exponent}")
        if min(intensity) < 0.0:
            raise ValueError("glspot: 'intensity' must be non-negative")

        self.cutoff = cutoff
        self._scalar_position = tuple(position)
        self.position = dr.opaque(mi.Point3f, position)
        self.direction = dr.opaque(mi.Vector3f, tuple(direction / norm))
        self.cos_cutoff = dr.opaque(mi.Float, math.cos(math.radians(cutoff)))
        self.exponent = dr.opaque(mi.Float, exponent)
        self.intensity = dr.opaque(mi.Color3f, intensity)
        self.m_flags = mi.EmitterFlags.DeltaPosition

    # ---- internals ----

    def _profile(self, cos_alpha):
        inside = cos_alpha >= self.cos_cutoff
        return dr.select(inside, _pow0(dr.maximum(cos_alpha, 0.0), self.exponent), 0.0)

    # ---- mi.Emitter interface ----

    def sample_direction(self, it, sample, active=True):
        ds = dr.zeros(mi.DirectionSample3f)
        ds.p = mi.Point3f(self.position)
        ds.n = mi.Normal3f(0.0)
        ds.uv = mi.Point2f(0.0)
        ds.time = it.time
        ds.pdf = 1.0
        ds.delta = True
        ds.emitter = mi.EmitterPtr(self)
        d = ds.p - it.p
        dist2 = dr.squared_norm(d)
        inv_dist = dr.rsqrt(dist2)
        ds.d = d * inv_dist
        ds.dist = dr.sqrt(dist2)
        spot = self._profile(-dr.dot(ds.d, self.direction))
        weight = self.intensity * (spot * dr.square(inv_dist))
        return ds, dr.select(mi.Bool(active) & (spot > 0.0), weight, 0.0)

    def pdf_direction(self, it, ds, active=True):
        return mi.Float(0.0)

    def eval_direction(self, it, ds, active=True):
        d = it.p - ds.p
        dist2 = dr.squared_norm(d)
        spot = self._profile(dr.dot(d, self.direction) * dr.rsqrt(dist2))
        value = self.intensity * (spot * dr.rcp(dist2))
        return dr.select(mi.Bool(active) & (spot > 0.0), value, 0.0)

    def sample_ray(self, time, sample1, sample2, sample3, active=True):
        # Direction ∝ cosᵉα on the cone [cos(cutoff), 1]: with c = max(cos cutoff, 0) and
        # t = cosα, the CDF (t^(e+1) − c^(e+1)) / (1 − c^(e+1)) is inverted in closed form;
        # the weight I·spot/pdf is then the constant I·2π(1 − c^(e+1))/(e+1), the total
        # radiant flux of the spot. ``sample2`` drives the direction, as in ``spot.cpp``.
        e1 = self.exponent + 1.0
        c = dr.maximum(self.cos_cutoff, 0.0)
        c_e1 = dr.power(dr.select(c > 0.0, c, 1.0), e1)
        c_e1 = dr.select(c > 0.0, c_e1, 0.0)
        t = dr.power(c_e1 + sample2.x * (1.0 - c_e1), dr.rcp(e1))
        t = dr.minimum(dr.maximum(t, c), 1.0)
        sin_t = dr.safe_sqrt(1.0 - t * t)
        sin_p, cos_p = dr.sincos(dr.two_pi * sample2.y)
        local = mi.Vector3f(cos_p * sin_t, sin_p * sin_t, t)
        d = mi.Frame3f(self.direction).to_world(local)
        ray = mi.Ray3f(mi.Point3f(self.position), d, time, dr.zeros(mi.Color0f))
        flux = self.intensity * (dr.two_pi * (1.0 - c_e1) / e1)
        return ray, dr.select(mi.Bool(active), flux, 0.0)

    def sample_position(self, time, sample, active=True):
        ps = dr.zeros(mi.PositionSample3f)
        ps.p = mi.Point3f(self.position)
        ps.n = mi.Normal3f(self.direction)
        ps.uv = mi.Point2f(0.5)
        ps.time = time
        ps.pdf = 1.0
        ps.delta = True
        return ps, dr.select(mi.Bool(active), mi.Float(1.0), 0.0)

    def pdf_position(self, ps, active=True):
        return mi.Float(0.0)

    def sample_wavelengths(self, si, sample, active=True):
        # RGB variants: no wavelengths; the weight is the emitted colour.
        return dr.zeros(mi.Color0f), dr.select(mi.Bool(active), self.intensity, 0.0)

    def eval(self, si, active=True):
        return dr.zeros(mi.Color3f)

    def bbox(self):
        p = mi.ScalarPoint3f(self._scalar_position)
        return mi.ScalarBoundingBox3f(p, p)

    def traverse(self, callback):
        callback.put("intensity", self.intensity, mi.ParamFlags.Differentiable)
        callback.put("position", self.position, mi.ParamFlags.NonDifferentiable)
        callback.put("direction", self.direction, mi.ParamFlags.NonDifferentiable)
        callback.put("exponent", self.exponent, mi.ParamFlags.NonDifferentiable)

    def parameters_changed(self, keys):
        # In place: SceneParameters keeps references to the traversed arrays.
        if not keys or "direction" in keys:
            mi.set_property(self.direction, dr.normalize(self.direction))
            dr.make_opaque(self.direction)
        if not keys or "position" in keys:
            p = self.position
            self._scalar_position = (p.x[0], p.y[0], p.z[0])

    def to_string(self):
        return ("GLSpotEmitter[\n"
                f"  position = {self.position},\n"
                f"  direction = {self.direction},\n"
                f"  cutoff = {self.cutoff},\n"
                f"  exponent = {self.exponent},\n"
                f"  intensity = {self.intensity}\n"
                "]")


mi.register_bsdf("glphong", lambda props: GLPhongBSDF(props))
mi.register_emitter("glspot", lambda props: GLSpotEmitter(props))
