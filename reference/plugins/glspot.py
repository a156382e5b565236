"""``glspot``: OpenGL's spotlight as a Mitsuba 3 emitter.

A point light at the light's position with OpenGL's profile: cosᵉα inside the cutoff
cone, 0 outside (GL 2.1 §2.14.1), and physical 1/d² falloff. Mitsuba's own ``spot`` has
a smooth falloff between two angles and no cosᵉ profile, so it cannot express it; the
physical tier makes a light without a cone (cutoff 180) Mitsuba's ``point``
(:mod:`reference.physical`).

With ``attenuation`` = (k0, k1, k2) the intensity falls off as OpenGL's
1/(k0 + k1·d + k2·d²) instead of 1/d² (cutoff 180 then gives OpenGL's attenuated point
light): not a physical light, but the GL side of the model-error decomposition
(:mod:`reference.decomposition`), which renders OpenGL's falloff with the physical tier's
machinery.

Importing this module registers the plugin (``mi.load_dict({"type": "glspot", ...})``).

Conventions
-----------
- World space (the physical tier's is OpenGL's eye space); ``direction`` is the direction
  the spot points to, as ``GL_SPOT_DIRECTION``.
- The intensity is a radiant intensity in linear RGB (W/sr in a physical reading; any
  consistent unit works, the comparison is linear in it); irradiance at distance d and
  incidence angle θ is I·spot(α)·cosθ / d².
- 0⁰ = 1, as in OpenGL (:func:`reference.plugins.common.pow0`).

References
----------
- The Khronos Group, *The OpenGL Graphics System: A Specification*, version 2.1 (2006),
  section 2.14.1 "Lighting" (the spotlight factor).
"""

from __future__ import annotations

import math

import numpy as np

from localmodel._platform import dr, mi
from localmodel.lighting import cos_cutoff, spot_cone

from .common import pow0, prop_float, prop_rgb, prop_vec3

__all__ = ["GLSpotEmitter", "gl_spot_profile"]


# --------------------------------------------------------------------------------------
# The profile in numpy (float64): the tests' reference
# --------------------------------------------------------------------------------------

def gl_spot_profile(cos_alpha, cutoff_deg: float, exponent: float):
    """OpenGL 2.1's spotlight factor (section 2.14.1), in numpy (float64).

    ``spot = max(cosα, 0)^e`` inside the cone, else 0, with 0⁰ = 1; the cone test is
    :func:`localmodel.lighting.spot_cone`'s, as in the local model and :class:`GLSpotEmitter`:
    ``cosα ≥ cos(cutoff)`` with the boundary inside (cos(cutoff) exactly 0 at 90°, so the
    points perpendicular to the axis are lit), for cones narrower than 1° the same test on
    ``1 − cosα``.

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
    narrow, threshold = spot_cone(cutoff_deg)
    inside = (1.0 - c <= threshold) if narrow else (c >= threshold)
    if exponent == 0.0:
        powed = np.ones_like(c)
    else:
        powed = np.maximum(c, 0.0) ** exponent
    return np.where(inside, powed, 0.0)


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
    I₀·spot/d²); with ``attenuation`` it is OpenGL's I₀·spot/(k0 + k1·d + k2·d²).
    Cutoff 180 is OpenGL's light without a cone: spot = 1 in every direction (the
    exponent is then ignored, as in OpenGL). The cone test is the local model's own, :func:`localmodel.lighting.spot_cone`:
    cosα ≥ cos(cutoff) with the boundary inside (cos(cutoff) is exactly 0 at 90°, so the
    points perpendicular to the axis are lit), and for cones narrower than 1° the same test
    on 1 − cosα = |d̂ − ŵ|²/2, ŵ the unit direction from the light to x. The emitter makes
    it in float32 and :func:`gl_spot_profile` in float64, so the two can only disagree
    for cosα within a float32 rounding of cos(cutoff).

    World space throughout; ``direction`` is the direction the spot points to (OpenGL's
    ``GL_SPOT_DIRECTION``, normalised here). ``m_flags = DeltaPosition``: the light can
    only be reached by next-event estimation; ``eval`` and ``pdf_direction`` are 0.
    ``sample_ray`` (for light tracing) samples the cone proportionally to cosᵉα.

    Parameters
    ----------

    =============  =====================  ============  ============================================
    Parameter      Type                   Default       Meaning
    =============  =====================  ============  ============================================
    ``position``   3-vector               (0, 0, 0)     the light's position p (world space)
    ``direction``  3-vector               (0, 0, −1)    spot direction d̂ (``GL_SPOT_DIRECTION``),
                                                        any non-zero length
    ``cutoff``     float, degrees         90            half-angle of the cone, in [0, 90], or 180
                                                        (OpenGL's light without a cone)
    ``exponent``   float ≥ 0              0             spot exponent e (``GL_SPOT_EXPONENT``)
    ``intensity``  RGB (float, 3-vector)  1             radiant intensity I₀ on the axis (linear RGB)
    ``sampling_    float ≥ 0              1             Mitsuba's emitter sampling weight (every
    weight``                                            emitter's)
    ``attenuat-    3-vector ≥ 0           (none: 1/d²)  OpenGL's (k0, k1, k2): falloff
    ion``                                               1/(k0 + k1·d + k2·d²) instead of 1/d² (not
                                                        physical; ``sample_ray`` refuses it)
    =============  =====================  ============  ============================================

    ``traverse`` exposes ``sampling_weight`` (Mitsuba's, of every emitter), ``intensity``
    (differentiable), ``position``, ``direction`` and ``exponent``. The dictionary that
    instantiates it::

        mi.load_dict({"type": "glspot", "position": [1.0, 1.0, 1.0], "direction": [-0.5, -1.0, -1.0],
                      "cutoff": 20.0, "exponent": 1.0, "intensity": [1.6, 0.6, 0.9]})
    """

    def __init__(self, props):
        mi.Emitter.__init__(self, props)
        position = prop_vec3(props, "position", (0.0, 0.0, 0.0))
        direction = np.asarray(prop_vec3(props, "direction", (0.0, 0.0, -1.0)))
        cutoff = prop_float(props, "cutoff", 90.0)
        exponent = prop_float(props, "exponent", 0.0)
        intensity = prop_rgb(props, "intensity", (1.0, 1.0, 1.0))

        norm = float(np.linalg.norm(direction))
        if not (norm > 0.0 and math.isfinite(norm)):
            raise ValueError("glspot: 'direction' must be a finite non-zero vector")
        if not (0.0 <= cutoff <= 90.0 or cutoff == 180.0):
            raise ValueError(f"glspot: 'cutoff' must be in [0, 90] degrees or 180 (no cone), got {cutoff}")
        if not (exponent >= 0.0 and math.isfinite(exponent)):
            raise ValueError(f"glspot: 'exponent' must be finite and >= 0, got {exponent}")
        if min(intensity) < 0.0:
            raise ValueError("glspot: 'intensity' must be non-negative")

        self.cutoff = cutoff
        self.cone = cutoff != 180.0
        self.attenuation = None
        if "attenuation" in props:
            k = prop_vec3(props, "attenuation", (0.0, 0.0, 1.0))
            if min(k) < 0.0 or max(k) <= 0.0 or not all(math.isfinite(x) for x in k):
                raise ValueError(f"glspot: 'attenuation' must be finite, >= 0 and not all 0, got {k}")
            self.attenuation = tuple(dr.opaque(mi.Float, x) for x in k)
        self._scalar_position = tuple(position)
        self.position = dr.opaque(mi.Point3f, position)
        self.direction = dr.opaque(mi.Vector3f, tuple(direction / norm))
        self.narrow, threshold = spot_cone(cutoff if self.cone else 90.0)
        self.threshold = dr.opaque(mi.Float, threshold)
        self.cos_cutoff = dr.opaque(mi.Float, cos_cutoff(cutoff))   # the cone sampled by sample_ray
        self.exponent = dr.opaque(mi.Float, exponent)
        self.intensity = dr.opaque(mi.Color3f, intensity)
        self.m_flags = mi.EmitterFlags.DeltaPosition

    # ---- internals ----

    def _profile(self, w):
        """spot(cosα) towards the unit direction ``w`` from the light (spot_cone's test);
        1 without a cone."""
        if not self.cone:
            return dr.full(mi.Float, 1.0, dr.width(w))
        cos_alpha = dr.dot(w, self.direction)
        if self.narrow:
            inside = 0.5 * dr.squared_norm(w - self.direction) <= self.threshold
        else:
            inside = cos_alpha >= self.threshold
        return dr.select(inside, pow0(dr.maximum(cos_alpha, 0.0), self.exponent), 0.0)

    def _falloff(self, dist2, dist, inv_dist):
        """1/d² (from ``inv_dist`` when given, as ``sample_direction`` computes it), or
        OpenGL's 1/(k0 + k1·d + k2·d²) with ``attenuation``."""
        if self.attenuation is None:
            return dr.rcp(dist2) if inv_dist is None else dr.square(inv_dist)
        k0, k1, k2 = self.attenuation
        return dr.rcp(k0 + k1 * dist + k2 * dist2)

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
        spot = self._profile(-ds.d)
        weight = self.intensity * (spot * self._falloff(dist2, ds.dist, inv_dist))
        return ds, dr.select(mi.Bool(active) & (spot > 0.0), weight, 0.0)

    def pdf_direction(self, it, ds, active=True):
        return mi.Float(0.0)

    def eval_direction(self, it, ds, active=True):
        d = it.p - ds.p
        dist2 = dr.squared_norm(d)
        spot = self._profile(d * dr.rsqrt(dist2))
        value = self.intensity * (spot * self._falloff(dist2, dr.sqrt(dist2), None))
        return dr.select(mi.Bool(active) & (spot > 0.0), value, 0.0)

    def sample_ray(self, time, sample1, sample2, sample3, active=True):
        # Direction ∝ cosᵉα on the cone [cos(cutoff), 1]: with c = max(cos cutoff, 0) and
        # t = cosα, the CDF (t^(e+1) − c^(e+1)) / (1 − c^(e+1)) is inverted in closed form;
        # the weight I·spot/pdf is then the constant I·2π(1 − c^(e+1))/(e+1), the total
        # radiant flux of the spot. ``sample2`` drives the direction, as in ``spot.cpp``.
        # Without a cone the direction is uniform on the sphere and the flux 4π·I.
        if self.attenuation is not None:
            raise ValueError("glspot: 'attenuation' (OpenGL's falloff) is not a physical light; "
                             "sample_ray (light tracing) is defined for 1/d² only")
        if not self.cone:
            d = mi.warp.square_to_uniform_sphere(sample2)
            ray = mi.Ray3f(mi.Point3f(self.position), d, time, dr.zeros(mi.Color0f))
            return ray, dr.select(mi.Bool(active), self.intensity * (4.0 * dr.pi), 0.0)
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
        mi.Emitter.traverse(self, callback)   # sampling_weight, as every Mitsuba emitter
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
                f"  intensity = {self.intensity},\n"
                f"  attenuation = {self.attenuation}\n"
                "]")


mi.register_emitter("glspot", lambda props: GLSpotEmitter(props))
