"""``glphong``: OpenGL's material as a normalised, importance-sampled Mitsuba 3 BSDF.

The physical tier asks what a light-transport simulation makes of an OpenGL material
(diffuse ρd, specular ρs, shininess s): a Lambertian term plus an energy-normalised Phong
or Blinn–Phong lobe, which Mitsuba 3 does not ship. A material whose specular is 0 needs
no such lobe: the physical tier gives it Mitsuba's own ``diffuse`` instead
(:func:`reference.physical.material_bsdf`), which is the same BSDF.

Importing this module registers the plugin (``mi.load_dict({"type": "glphong", ...})``).
It imports Mitsuba through :mod:`localmodel._platform`, which selects the variant (RGB
variants only: colours are ``mi.Color3f``).

Conventions
-----------
- Colours are linear RGB; reflectances ρd, ρs are dimensionless albedos in [0, 1].
- Methods work in Mitsuba's *local shading frame*: the normal is +z, ``si.wi`` and ``wo``
  point *away* from the surface, and ``eval`` returns f(ωi, ωo)·cosθo (the cosine factor
  included, as for every Mitsuba BSDF); ``sample`` returns f·cosθo / pdf.
- 0⁰ = 1, as in OpenGL (:func:`reference.plugins.common.pow0`).

References
----------
- The Khronos Group, *The OpenGL Graphics System: A Specification*, version 2.1 (2006),
  section 2.14.1 "Lighting" (the specular power term).
- E. P. F. Lafortune and Y. D. Willems, "Using the modified Phong reflectance model for
  physically based rendering", Tech. Rep. CW197, KU Leuven, 1994 (the (s+2)/(2π)
  normalisation and the cosˢ-lobe sampling).
- R. R. Lewis, "Making shaders more physically plausible", Computer Graphics Forum 13(2),
  1994 (energy conservation of the normalised Phong BRDF).
- T. Akenine-Möller, E. Haines and N. Hoffman, *Real-Time Rendering*, 3rd ed., 2008,
  section 7.6 (the (s+8)/(8π) normalisation of the Blinn–Phong lobe).
"""

from __future__ import annotations


import numpy as np

from localmodel._platform import dr, mi

from .common import gl_material_props, gl_reflection_flags, mean3, pow0

__all__ = ["GLPhongBSDF", "clamp_energy"]



# --------------------------------------------------------------------------------------
# Energy conservation of the mapped material
# --------------------------------------------------------------------------------------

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

    Parameters
    ----------

    ============  =====================  ===========  ===============================================
    Parameter     Type                   Default      Meaning
    ============  =====================  ===========  ===============================================
    ``diffuse``   RGB (float, 3-vector)  0.5          ρd, the Lambertian albedo (linear RGB)
    ``specular``  RGB (float, 3-vector)  0            ρs, the lobe's scale (linear RGB; its albedo at
                                                      normal incidence for ``phong``)
    ``shininess`` float ≥ 0              0            the exponent s (OpenGL's ``GL_SHININESS``)
    ``lobe``      string                 ``"phong"``  ``"phong"`` (R·ωo) or ``"blinn"`` (n·h)
    ``two_sided`` bool                   false        reflect on both sides
    ============  =====================  ===========  ===============================================

    Colours are taken as given; use :func:`clamp_energy` first to make ρd + ρs ≤ 1.
    ``traverse`` exposes ``diffuse``, ``specular`` and ``shininess``, all differentiable (the
    material fits of :mod:`reference.fitting` differentiate the lobe in s).
    The dictionary that instantiates it::

        mi.load_dict({"type": "glphong", "diffuse": [0.6, 0.2, 0.2], "specular": 0.3,
                      "shininess": 40.0, "lobe": "blinn", "two_sided": False})
    """

    def __init__(self, props):
        mi.BSDF.__init__(self, props)
        d, s, shininess, self.lobe, self.two_sided = gl_material_props("glphong", props, (0.5, 0.5, 0.5), "phong")
        # Opaque: a sweep over materials reuses one compiled kernel.
        self.diffuse = dr.opaque(mi.Color3f, d)
        self.specular = dr.opaque(mi.Color3f, s)
        self.shininess = dr.opaque(mi.Float, shininess)

        self.m_components = gl_reflection_flags(self.two_sided)
        self.m_flags = self.m_components[0] | self.m_components[1]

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
        md = mean3(self.diffuse) if has_diffuse else mi.Float(0.0)
        ms = mean3(self.specular) if has_glossy else mi.Float(0.0)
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
            return (s + 2.0) * (0.5 * dr.inv_pi) * pow0(dr.maximum(c, 0.0), s)
        h = dr.normalize(wi + wo)
        return (s + 8.0) * (0.125 * dr.inv_pi) * pow0(dr.maximum(h.z, 0.0), s)

    def _lobe_pdf(self, wi, wo):
        """Solid-angle density of the lobe's sampling routine at ωo (upper hemisphere)."""
        s = self.shininess
        norm = (s + 1.0) * (0.5 * dr.inv_pi)
        if self.lobe == "phong":
            c = dr.dot(self._phong_axis(wi), wo)
            return dr.select(c > 0.0, norm * pow0(c, s), 0.0)
        h = dr.normalize(wi + wo)
        wo_h = dr.dot(wo, h)
        pdf_h = dr.select(h.z > 0.0, norm * pow0(dr.maximum(h.z, 0.0), s), 0.0)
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
        callback.put("shininess", self.shininess, mi.ParamFlags.Differentiable)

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


mi.register_bsdf("glphong", lambda props: GLPhongBSDF(props))
