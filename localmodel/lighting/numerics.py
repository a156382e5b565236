"""The lighting's numerics: powers, 2^t, dot products, unit vectors, saturation, and the
bound that decides whether saturation is traced.

GL 2.1 §2.14.1 writes the lighting equation with u⊙v = max(u·v, 0), the powers (n⊙h)^s and
(−L·ŝ)^e with 0⁰ = 1, and normalisation under ``GL_NORMALIZE``; it leaves precision and range
to the implementation. This module holds how the kernel does them, as
:func:`localmodel.lighting.light`'s Notes document: never NaN for a valid scene, results
below the precision's normal range are 0, values beyond its range saturate at ± its
largest finite value where the scene can reach them, and δ = 1 − cos is computed without
cancellation for the narrow highlights and cones where the cosine rounds to 1.

- :func:`_dot`, :func:`_unit`, :func:`unit_normal`: u·v without fused multiply-add (as
  Mesa's DP3), v/|v| with 0 for the zero vector, scale-robust normal normalisation;
- :func:`_exp2`, :func:`_power`, :func:`_power_in_range`, :func:`_power_near_one`: 2^t, x^e
  (the last from δ = 1 − x);
- :func:`_delta`: δ = 1 − a·b for unit vectors, as |a − b|²/2;
- :func:`_sat` and :func:`_may_overflow`: saturation, and whether the scene needs it.

Frames and units: the vector helpers work in the frame their arguments share (eye space,
as the kernel calls them); cosines, δ and powers are unitless. Dr.Jit values in the
setup's precision (``T``: :func:`~localmodel.lighting.precision_types`), except
:func:`_may_overflow`, which reads the scene on the host in float64.
"""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np

from .._platform import dr, jit
from ..scene import Material, Scene

__all__ = ["unit_normal"]


def _dot(u, v):
    """u·v as a plain sum of products, without fused multiply-add.

    ``dr.dot`` contracts to FMA, which turns an exact cancellation into a product's
    rounding error: n = (a, 0, a) against L = (−b, b, b) gives ±6e-10 instead of 0, and
    the gate f_i = [n·L > 0] flips where GL (Mesa's DP3) gives exactly 0.
    """
    return u.x * v.x + u.y * v.y + u.z * v.z


def _unit(v):
    """v / |v|, and (0, 0, 0) for the zero vector (``dr.normalize(0)`` is NaN).

    Used for the light vector, the eye vector and the half vector, whose singular cases
    (light at the point, point at the eye, L = −E) are documented in :func:`~localmodel.lighting.light`.
    """
    sq = dr.squared_norm(v)
    return dr.select(sq > 0.0, v * dr.rsqrt(sq), 0.0)


def unit_normal(n, T):
    """n / |n| for normals of any length, (0, 0, 0) for the zero normal.

    Scale-robust: n is first divided by its largest component (clamped to the smallest
    normal float, so the reciprocal stays finite), so normals whose squared length would
    under- or overflow the precision (|n| below 1e-19 or above 1e19 in float32, as after
    ``glScalef(1e20)``) still come out unit to rounding. A zero normal (a vertex whose
    adjacent face normals cancel, or a degenerate face) stays zero: it is lit by emission
    and ambient only.
    """
    big = dr.maximum(dr.maximum(dr.abs(n.x), dr.abs(n.y)), dr.abs(n.z))
    u = n * dr.rcp(dr.maximum(big, float(np.finfo(T.np).tiny)))
    return dr.select(big > 0.0, u * dr.rsqrt(dr.squared_norm(u)), 0.0)


_EXP2_LOW = {"float32": -126.0, "float64": -1022.0}
"""Below 2^this a power is 0: the precision's normal range ends there (Dr.Jit flushes
subnormals to zero on its worker threads), and Dr.Jit 1.5's float64 ``exp2`` returns
−∞ for arguments in [−1024, −1023.5) (so ``dr.power`` does: (1.5e-31)^10 = −∞)."""


def _exp2(t, T):
    """2^t, 0 below the normal range (see ``_EXP2_LOW``)."""
    return dr.select(t < _EXP2_LOW[T.name], 0.0, dr.exp2(t))


def _power(x, e, zero_possible: bool, T):
    """x^e for x ≥ 0 with OpenGL's 0⁰ = 1 (``dr.power(0, 0)`` is NaN).

    As ``dr.power`` (2^(e·log2 x)), but results below the normal range are 0 instead of
    Dr.Jit's float64 −∞ near 2^-1024.
    """
    p = _exp2(e * dr.log2(x), T)
    return dr.select(e == 0, 1.0, p) if zero_possible else p


def _power_in_range(x, e, zero_possible: bool, T):
    """x^e for finite x ≥ 0 and results within range, as :func:`_power` but in float32
    without the special-value branches of ``dr.log2``/``dr.exp2`` that such inputs never
    take (x < 0, x = ∞, NaN, 2^t beyond the range): Dr.Jit 1.5's own polynomials
    (Cephes: log(1 + z) = z − z²/2 + z³·P(z) on [√½, √2), 2^w on [−½, ½]) and exponent
    handling, so the results are the same bit for bit. x = 0 (and subnormal x, which the
    parallel launches treat as 0) gives 0; results below 2^-126 are 0 (``_EXP2_LOW``).
    """
    if T.name != "float32":
        return _power(x, e, zero_possible, T)
    UInt32, Int32, Float = jit.UInt32, jit.Int32, T.Float
    # ---- log2(x) = k + ln(1 + z)·log2(e), x = m·2^k, 1 + z = m ∈ [√½, √2) ----
    bits = dr.reinterpret_array(UInt32, x)
    m = dr.reinterpret_array(Float, (bits & 0x807FFFFF) | 0x3F000000)      # [0.5, 1)
    big = m >= 0.7071067690849304
    z = m + (dr.select(big, 0.0, m) - 1.0)
    z2 = z * z
    z4 = z2 * z2
    z8 = z4 * z4
    P = dr.fma(z8, 0.07037683576345444,
               dr.fma(z4, dr.fma(z2, dr.fma(z, -0.11514610052108765, 0.11676998436450958),
                                 dr.fma(z, -0.12420140951871872, 0.14249323308467865)),
                      dr.fma(z2, dr.fma(z, -0.16668057441711426, 0.2000071406364441),
                             dr.fma(z, -0.24999994039535522, 0.3333333134651184))))
    ln1p = z + dr.fma(-0.5, z2, P * (z * z2))
    k = Float(Int32((bits & 0x7F800000) >> 23) - 127)
    lg = dr.fma(ln1p, 1.4426950216293335, dr.select(big, k + 1.0, k))
    # ---- 2^t = 2^n · 2^w, t = n + w, w ∈ (−½, ½] ----
    t = e * lg
    fl = dr.floor(t)
    w = t - fl
    up = w > 0.5
    w = dr.select(up, w - 1.0, w)
    w2 = w * w
    w4 = w2 * w2
    q = dr.fma(w, dr.fma(w4, dr.fma(w, 1.5353361959569156e-4, 1.3398873852565885e-3),
                         dr.fma(w2, dr.fma(w, 9.61843691766262e-3, 5.5503323674201965e-2),
                                dr.fma(w, 0.24022647738456726, 0.6931471824645996))), 1.0)
    n = Int32(dr.select(up, fl + 1.0, fl))
    p = q * dr.reinterpret_array(Float, UInt32(n + 127) << 23)
    p = dr.select((x > 0.0) & (t >= _EXP2_LOW[T.name]), p, 0.0)
    return dr.select(e == 0, 1.0, p) if zero_possible else p


def _power_near_one(delta, e, T):
    """(1 − δ)^e for δ ≥ 0, accurate where δ is small (a narrow highlight or cone).

    ``dr.power(1 − δ, e)`` inherits the relative rounding error e·ε of 1 − δ (1e-2 in
    float32 at e = 1e5); from δ it keeps about √(2e·δ)·ε. ln(1 − δ) is computed as
    ln(u)·δ/(1 − u) with u = fl(1 − δ) (Goldberg's log1p), −δ where u rounds to 1.
    δ ≥ 1 (cosine ≤ 0) gives 0, and 1 when e = 0 (0⁰ = 1).
    """
    u = 1.0 - delta
    lg = dr.select(u == 1.0, -delta * 1.4426950408889634, dr.log2(u) * (delta / (1.0 - u)))
    p = _exp2(e * lg, T)
    return dr.select(delta >= 1.0, dr.select(e == 0, 1.0, 0.0), dr.select(e == 0, 1.0, p))


def _delta(a, b, check_a: bool, check_b: bool):
    """δ = 1 − a·b for unit vectors a, b, as |a − b|²/2 (no cancellation near a = b).

    A zero a or b (the documented singular cases) gives a·b = 0, δ = 1.
    """
    delta = 0.5 * dr.squared_norm(a - b)
    ok = None
    for v, check in ((a, check_a), (b, check_b)):
        if check:
            nz = dr.squared_norm(v) > 0.0
            ok = nz if ok is None else ok & nz
    return delta if ok is None else dr.select(ok, delta, 1.0)


def _sat(x, setup):
    """Saturate at ± the largest finite value (traced only where the scene can overflow:
    ``setup.saturate`` and ``setup.max_value`` of a :class:`~localmodel.lighting.LightingSetup`)."""
    return dr.clip(x, -setup.max_value, setup.max_value) if setup.saturate else x


def _may_overflow(scene: Scene, mats: Sequence[Material], normal_length: float, max_value: float) -> bool:
    """Whether any term of the equation can leave the precision's range (a scene fact).

    A bound on every product: |material| · |light| · att_max · max(1, |n|, b^s), with
    att_max = 1/k0 (infinite when k0 = 0) and b the power's largest base (|n| for Blinn,
    |R| for Phong), summed over the terms, against the largest finite value with a
    margin of 16.
    """
    def mag(v):
        return max(abs(float(x)) for x in v[:3])

    with np.errstate(over="ignore", divide="ignore", invalid="ignore"):
        c_m = max([mag(getattr(m, k)) for m in mats for k in ("ambient", "diffuse", "specular", "emission")] + [0.0])
        s_max = max([m.shininess for m in mats] + [0.0])
        n = np.float64(normal_length)
        # the power's base: n·h ≤ |n| (Blinn); R·E ≤ |R| = √(4(n·L)²(|n|² − 1) + 1) (Phong)
        base = n if scene.options.specular == "blinn" else np.sqrt(4.0 * n * n * max(n * n - 1.0, 0.0) + 1.0)
        geom = max(1.0, float(n), float(np.power(base, s_max)) if base > 1 else 1.0)
        total = c_m * (1.0 + mag(scene.light_model.ambient))
        for li in scene.lights:
            k0, k1, k2 = li.attenuation
            positional = li.position[3] != 0.0
            attenuated = positional and (k1 != 0.0 or k2 != 0.0)
            if attenuated:
                att = math.inf if k0 == 0.0 else 1.0 / k0
                c_l = max(mag(li.ambient), mag(li.diffuse), mag(li.specular))
            else:
                c_l = max(mag(li.ambient), mag(li.diffuse), mag(li.specular)) / (k0 if positional else 1.0)
                att = 1.0
            total += 3.0 * float(np.float64(c_m) * np.float64(c_l) * np.float64(att) * np.float64(geom))
    return not (total < max_value / 16.0)
