"""``glterms``: OpenGL's diffuse and specular lighting terms as a Mitsuba 3 BSDF.

Not a physical material: OpenGL's per-light terms, written in Mitsuba's BSDF interface so
that the model-error decomposition (:mod:`reference.decomposition`) can render OpenGL's
equations with the physical tier's machinery (its first hits, its emitters, ``glpath``'s
next-event estimation) and then change one thing at a time. Rendered with a delta light
of radiant intensity π·c (or irradiance π·c), c a GL light colour, the radiance is

.. math::

    L = \\underbrace{d_m\\,c\\,(n\\odot L)}_{\\text{diffuse}}
      + \\underbrace{[n\\cdot L > 0]\\, s_m\\,c\\,(n\\odot h)^s}_{\\text{specular}}

times the emitter's falloff (GL's att·spot with ``glspot``'s ``attenuation``): OpenGL 2.1's
diffuse and specular terms (§2.14.1), with GL's viewer (E = (0, 0, 1) in eye space, or the
true direction with a local viewer) and GL's Blinn (n·h) or Phong (R·E) power. OpenGL's
light has two colours (d_i for the diffuse term, s_i for the specular): the decomposition
renders the two terms with two emitter sets, one ``glterms`` with ``specular`` 0 and one
with ``diffuse`` 0.

Importing this module registers the plugin (``mi.load_dict({"type": "glterms", ...})``).

Conventions
-----------
- Colours linear RGB; GL's material colours as given (no energy clamp).
- Mitsuba's local shading frame (normal +z); ``si.wi`` points to the viewer, ``wo`` to
  the light; ``eval`` returns the value above divided by the emitter's π·c (Mitsuba's
  "f·cosθo" slot): :math:`d_m\\max(\\cos\\theta_o, 0)/\\pi + [\\cos\\theta_o > 0]\\,s_m P/\\pi`.
- One-sided lighting is OpenGL's: the front normal lights every point, whichever side
  the viewer is on; two-sided lighting mirrors a back-side query to the front (GL's
  flipped normal).
- 0⁰ = 1, as in OpenGL (:func:`reference.plugins.common.pow0`).

References
----------
- The Khronos Group, *The OpenGL Graphics System: A Specification*, version 2.1 (2006),
  section 2.14.1 "Lighting".
"""

from __future__ import annotations

import math

from localmodel._platform import dr, mi

from .common import gl_material_props, gl_reflection_flags, pow0, prop_vec3

__all__ = ["GLTermsBSDF"]



class GLTermsBSDF(mi.BSDF):
    r"""OpenGL's diffuse and specular terms of one material (not a physical BSDF).

    ``eval`` (see the module notes) is

    .. math::

        \frac{d_m}{\pi}\max(\cos\theta_o, 0) + [\cos\theta_o > 0]\,\frac{s_m}{\pi}\,P,\qquad
        P = \begin{cases}\max(n\cdot h, 0)^s, & h = \mathrm{normalize}(\omega_o + E)
            \quad\text{(Blinn, OpenGL)}\\
            \max(R\cdot E, 0)^s, & R = 2(n\cdot\omega_o)n - \omega_o\quad\text{(Phong)}
            \end{cases}

    with E the viewer: ``si.wi`` (a local viewer), or ``viewer`` (a fixed world-space
    direction; OpenGL's default is (0, 0, 1) in eye space, the physical tier's world).
    ``sample`` draws cosine-weighted directions and returns eval/pdf: the BSDF is meant
    for next-event estimation at first hits, where only ``eval`` is used.

    Parameters
    ----------

    ============  =====================  ===========  =============================================
    Parameter     Type                   Default      Meaning
    ============  =====================  ===========  =============================================
    ``diffuse``   RGB (float, 3-vector)  0            d_m, OpenGL's diffuse reflectance
    ``specular``  RGB (float, 3-vector)  0            s_m, OpenGL's specular reflectance
    ``shininess`` float ≥ 0              0            the exponent s (``GL_SHININESS``)
    ``lobe``      string                 ``"blinn"``  ``"blinn"`` (n·h, OpenGL) or ``"phong"`` (R·E)
    ``viewer``    3-vector               (local)      OpenGL's non-local viewer direction E (world
                                                      space); absent: the true direction, ``si.wi``
    ``two_sided`` bool                   false        OpenGL's two-sided lighting
    ============  =====================  ===========  =============================================

    The dictionary that instantiates it::

        mi.load_dict({"type": "glterms", "diffuse": [0.9, 0.9, 0.9], "specular": 0.0,
                      "shininess": 25.0, "lobe": "blinn", "viewer": [0.0, 0.0, 1.0]})
    """

    def __init__(self, props):
        mi.BSDF.__init__(self, props)
        d, s, shininess, self.lobe, self.two_sided = gl_material_props("glterms", props, (0.0, 0.0, 0.0), "blinn")
        self.viewer = None
        if "viewer" in props:
            v = prop_vec3(props, "viewer", (0.0, 0.0, 1.0))
            norm = math.sqrt(sum(x * x for x in v))
            if not norm > 0.0:
                raise ValueError("glterms: 'viewer' must be a non-zero direction")
            self.viewer = dr.opaque(mi.Vector3f, tuple(x / norm for x in v))
        self.diffuse = dr.opaque(mi.Color3f, d)
        self.specular = dr.opaque(mi.Color3f, s)
        self.shininess = dr.opaque(mi.Float, shininess)
        self.m_components = gl_reflection_flags(self.two_sided)
        self.m_flags = self.m_components[0] | self.m_components[1]

    def _terms(self, si, wo, active):
        """eval's value (see the class notes), local frame."""
        E = si.wi if self.viewer is None else si.to_local(self.viewer)
        if self.two_sided:
            flip = si.wi.z < 0.0
            E = mi.Vector3f(E.x, E.y, dr.select(flip, -E.z, E.z))
            wo = mi.Vector3f(wo.x, wo.y, dr.select(flip, -wo.z, wo.z))
        cos_l = wo.z
        lit = mi.Bool(active) & (cos_l > 0.0)
        if self.lobe == "blinn":
            c = dr.normalize(wo + E).z
        else:
            c = dr.dot(mi.reflect(wo), E)    # R = 2(n·L)n − L: Mitsuba's reflect about the normal
        P = pow0(dr.maximum(c, 0.0), self.shininess)
        value = (self.diffuse * cos_l + self.specular * P) * dr.inv_pi
        return dr.select(lit, value, 0.0)

    def eval(self, ctx, si, wo, active=True):
        return self._terms(si, wo, active)

    def pdf(self, ctx, si, wo, active=True):
        return dr.select(mi.Bool(active), mi.warp.square_to_cosine_hemisphere_pdf(wo), 0.0)

    def eval_pdf(self, ctx, si, wo, active=True):
        return self.eval(ctx, si, wo, active), self.pdf(ctx, si, wo, active)

    def sample(self, ctx, si, sample1, sample2, active=True):
        wo = mi.warp.square_to_cosine_hemisphere(sample2)
        pdf = mi.warp.square_to_cosine_hemisphere_pdf(wo)
        active = mi.Bool(active) & (pdf > 0.0)
        bs = dr.zeros(mi.BSDFSample3f)
        bs.wo, bs.pdf, bs.eta = wo, dr.select(active, pdf, 0.0), 1.0
        bs.sampled_component = mi.UInt32(0)
        bs.sampled_type = mi.UInt32(+mi.BSDFFlags.DiffuseReflection)
        value = self._terms(si, wo, active)
        return bs, dr.select(active, value / dr.select(active, pdf, 1.0), 0.0)

    def traverse(self, callback):
        callback.put("diffuse", self.diffuse, mi.ParamFlags.NonDifferentiable)
        callback.put("specular", self.specular, mi.ParamFlags.NonDifferentiable)
        callback.put("shininess", self.shininess, mi.ParamFlags.NonDifferentiable)

    def parameters_changed(self, keys):
        pass

    def to_string(self):
        return (f"GLTermsBSDF[diffuse = {self.diffuse}, specular = {self.specular}, shininess = {self.shininess}, "
                f"lobe = {self.lobe}, viewer = {self.viewer}, two_sided = {self.two_sided}]")


mi.register_bsdf("glterms", lambda props: GLTermsBSDF(props))
