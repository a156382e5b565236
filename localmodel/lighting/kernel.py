"""The one lighting function, :func:`light`: OpenGL 2.1's fixed-function lighting (section 2.14.1).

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

Singular points (the light at the point, L = −E, a point at the eye, a zero normal under
GL_NORMALIZE, a zero spot axis) and values beyond the precision's range have defined,
documented results, never NaN for a valid scene: see :func:`light`, Notes. Where float32
loses precision and why is measured by ``compare.stability``.

Also here: the fast form of one light's term for scenes within range (``_light_term``),
the specular cosine n·h or R·E (``_specular_cosine``), and GL's colour sum (section 3.9,
:func:`color_sum`).

Frames and units: eye space (the eye at the origin looking down −z), scene units; colours
linear RGB (alpha is not carried). The lights, materials and flags come prepared in a
:class:`~localmodel.lighting.LightingSetup`; the numerics are in
:mod:`~localmodel.lighting.numerics`, the cone rule in :mod:`~localmodel.lighting.cone`.

References: OpenGL 2.1 specification, section 2.14.1 and table 2.11; Mesa's
``src/mesa/main/ffvertex_prog.c``; B. T. Phong, "Illumination for computer generated
pictures", CACM 18(6), 1975; J. F. Blinn, "Models of light reflection for computer
synthesized pictures", SIGGRAPH 1977.
"""

from __future__ import annotations

from .._platform import dr
from .cone import _spot_factor
from .numerics import _delta, _dot, _power, _power_in_range, _power_near_one, _sat, _unit, unit_normal
from .state import LightingSetup, MaterialArrays, _LightTerms

__all__ = ["light", "color_sum"]


def light(V, n, m: MaterialArrays, setup: LightingSetup, unit_normals: bool = False):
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
    unit_normals : bool
        The caller has normalised ``n`` (Phong shading): lets shininess above 128 use
        the accurate form of the power (below).

    Returns
    -------
    (primary, secondary) : (Array3, Array3 or None)
        Linear RGB. ``secondary`` is the specular sum when the scene uses
        ``separate_specular``, else ``None`` (specular is in ``primary``). Each is clamped
        to [0, 1] when ``options.clamp`` (GL's vertex colour clamp).

    Notes
    -----
    Singular and extreme cases have defined results, never NaN for a valid scene:

    - **Light at the point** (P = V, d = 0): the light direction is undefined; L = 0, so
      n·L = 0 (no diffuse, f_i = 0: no specular) and −L·ŝ = 0 for a spotlight. What
      remains is the ambient term att·a_m·a_i (zero behind a spot cone narrower than 90°).
      A light nearer to the point than the precision resolves eye-space positions
      (about |V|·6e-8 in float32) is the same case.
    - **Light at the point with k0 = 0**: att = 1/(k1·d + k2·d²) is infinite, so the
      attenuation is capped at the largest finite value of the precision (3.4e38 in
      float32, 1.8e308 in float64) and every product saturates there (below): the light's
      ambient term comes out as that value times a_m·a_i (so 1, or 0 where a_m·a_i ≤ 0,
      after clamping), its diffuse and specular terms are 0 (L = 0). An infinitely
      bright light saturates; it does not make NaN or ∞.
    - **L + E = 0** (Blinn; the light exactly behind the point as seen from the eye):
      the half vector is undefined; h = 0, so (n⊙h)^s = 0, or 1 for shininess 0.
    - **V = 0 with a local viewer** (a point at the eye): E = 0.
    - **n = 0 with GL_NORMALIZE** (a vertex whose face normals cancel, a degenerate
      face): n stays 0; lit by emission and ambient only. Normals of any other length
      normalise to unit length, however short or long (:func:`unit_normal`).
    - **Spot direction of zero length in eye space** (a light transform that scales by 0;
      a zero ``spot_direction`` itself is refused when the scene is loaded): ŝ = 0, so
      −L·ŝ = 0: every point is 90° off the axis (lit only by a 90° cone, with 0^e).
    - **Spot cutoff 90**: cos(cutoff) is exactly 0 (:func:`cos_cutoff`), so points
      exactly 90° off the axis are inside. **Cutoffs below 1°** test 1 − cos(angle) =
      |L + ŝ|²/2 against 2·sin²(cutoff/2) (−L·ŝ rounds to 1 within 3.4e-4 rad in
      float32), so a 0° cone lights its axis alone.
    - **Out of range**: where the scene can exceed the precision's range (colours, 1/k0,
      k0 = 0, or normals longer than 1 raised to the shininess; decided when the scene
      is traced), every product and sum saturates at ± the largest finite value instead
      of overflowing to ±∞, so no ∞·0 or ∞ − ∞ can make NaN. Values beyond the range
      come out as ± that value (±1 after clamping). Scenes within range trace none of it.
    - **A light farther than 2^60 (float32) or 2^500 (float64)** (w → 0) is kept as a
      direction and a distance, so |P − V|² does not overflow.
    - **Below the normal range**: powers under 2^-126 (float32) or 2^-1022 (float64) are
      0 (Dr.Jit 1.5's float64 ``exp2``, hence ``dr.power``, returns −∞ for results in
      [2^-1024, 2^-1023.5): (n·h)^128 at n·h ≈ 2^-8 was −∞, a black ring in float64
      images). Dr.Jit's LLVM backend flushes subnormals to zero in its parallel launches,
      so float32's working range is [1.2e-38, 3.4e38]: a normal shorter than 1.2e-38 is
      the zero normal there. A shininess that rounds to 0 in the precision counts as 0.

    Precision: the lighting runs in eye space on relative vectors (P − V); cone tests
    compare cosines (no acos). Shininess above 128 with unit normals (GL_NORMALIZE or
    Phong shading) and spot exponents above 128 compute the power from δ = 1 − cos as
    |a − b|²/2 and ln(1 − δ) without cancellation, keeping about √(2s·δ)·ε relative
    instead of s·ε (1e-2 at s = 1e5 in float32). With raw normals (flat and Gouraud
    without GL_NORMALIZE), GL's (n·h)^s is computed as given: the float32 rounding of a
    unit normal (|n| = 1 ± 6e-8) is amplified s-fold there.
    """
    T = setup.T
    zero = T.Array3(0.0)
    c = zero
    spec_sum = zero
    if m.emission is not None:
        c = c + m.emission
    if setup.global_ambient is not None and m.ambient is not None:
        c = _sat(c + _sat(m.ambient * setup.global_ambient, setup), setup)
    if setup.normalize:
        n = unit_normal(n, T)
        unit_normals = True
    precise = setup.precise_specular and unit_normals
    # a zero normal (face normals that cancel) makes the accurate form's δ = 1 explicitly
    check_n = True

    # ---- Eye vector: constant (infinite viewer) or per point (local viewer) ----
    if setup.any_specular:
        E = _unit(-V) if setup.local_viewer else T.Array3(0.0, 0.0, 1.0)
    # Scenes within range (no saturating arithmetic) take the short forms below: the same
    # equation, with what is per point computed once for all lights (n·E) and the products
    # of light and material colours written so that, for a uniform material, the compiler
    # hoists them out of the per-point loop (they are kernel constants).
    fast = not setup.saturate
    blinn_fast = fast and not precise and setup.model == "blinn"
    if setup.any_specular and blinn_fast:
        nE = _dot(n, E)

    for t in setup.lights:
        if fast and not t.far:
            c, spec_sum = _light_term(t, V, n, m, setup, c, spec_sum, E if setup.any_specular else None,
                                      nE if (setup.any_specular and blinn_fast) else None, precise, check_n)
            continue
        # ---- Light vector and distance attenuation ----
        att = None
        if t.positional:
            if t.far:
                VP = t.P - V * t.inv_sigma
                L = _unit(VP)
                d = dr.minimum(dr.norm(VP) * t.sigma, setup.max_value)
                if t.attenuated:
                    att = dr.rcp(t.k[0] + d * (t.k[1] + t.k[2] * d))
            else:
                VP = t.P - V
                d2 = dr.squared_norm(VP)
                if setup.saturate:
                    d2 = dr.minimum(d2, setup.max_value)
                d = dr.sqrt(d2)
                L = dr.select(d2 > 0.0, VP / d, 0.0)
                if t.attenuated:
                    att = dr.rcp(t.k[0] + t.k[1] * d + t.k[2] * d2)
            if att is not None and (t.k0_zero or setup.saturate):
                att = dr.minimum(att, setup.max_value)
        else:
            L = t.L

        # ---- Spotlight: (−L·ŝ)^e inside the cone, 0 outside ----
        if t.spot:
            spot = _spot_factor(t, L, T)
            att = spot if att is None else att * spot

        # ---- Ambient + diffuse: scalar factors first, so an exact 0 stays 0 ----
        nL = _dot(n, L)
        term = None
        if t.has_ambient and m.ambient is not None:
            term = _sat((m.ambient if att is None else _sat(att * m.ambient, setup)) * t.ambient, setup)
        if t.has_diffuse:
            g = dr.maximum(nL, 0.0)
            if att is not None:
                g = _sat(att * g, setup)
            diff = _sat(_sat(g * m.diffuse, setup) * t.diffuse, setup)
            term = diff if term is None else _sat(term + diff, setup)

        # ---- Specular: f_i · (n⊙h)^s (Blinn) or f_i · (R⊙E)^s (Phong) ----
        spec = None
        if t.has_specular and setup.any_specular:
            cos_s, delta = _specular_cosine(n, L, E, nL, setup, precise, check_n)
            if setup.shininess_zero:
                power = T.Float(1.0)
            elif precise:
                power = _power_near_one(delta, m.shininess, T)
            else:
                power = _power(dr.maximum(cos_s, 0.0), m.shininess, setup.shininess_mixed, T)
                if setup.saturate:
                    power = dr.minimum(power, setup.max_value)
            g = dr.select(nL > 0.0, power, 0.0)
            if att is not None:
                g = _sat(att * g, setup)
            spec = _sat(_sat(g * m.specular, setup) * t.specular, setup)

        # ---- Accumulate: att_i · spot_i · [...] (att already in each term) ----
        if spec is not None and not setup.separate_specular:
            term = spec if term is None else _sat(term + spec, setup)
            spec = None
        if term is not None:
            c = _sat(c + term, setup)
        if spec is not None:
            spec_sum = _sat(spec_sum + spec, setup)

    secondary = spec_sum if setup.separate_specular else None
    if setup.clamp:
        c = dr.clip(c, 0.0, 1.0)
        if secondary is not None:
            secondary = dr.clip(secondary, 0.0, 1.0)
    return c, secondary


def _specular_cosine(n, L, E, nL, setup: "LightingSetup", precise: bool, check_n: bool):
    """``(cos, delta)`` of the specular term: n·h (Blinn, h = (L + E)/|L + E|) or R·E
    (Phong, R = 2(n·L)n − L); with ``precise`` only δ = 1 − cos, without cancellation
    (:func:`_delta`), and ``cos`` None."""
    if setup.model == "blinn":
        h = _unit(L + E)
        return (None, _delta(n, h, check_n, True)) if precise else (_dot(n, h), None)
    R = 2.0 * nL * n - L
    return (None, _delta(R, E, True, setup.local_viewer)) if precise else (_dot(R, E), None)


def _light_term(t: _LightTerms, V, n, m: MaterialArrays, setup: LightingSetup, c, spec_sum, E, nE,
                precise: bool, check_n: bool):
    """One light's att_i · spot_i · [a_m·a_i + (n⊙L_i)·d_m·d_i + f_i·(n⊙h_i)^s·s_m·s_i],
    added to ``c`` (and to ``spec_sum`` with separate specular), for scenes within range.

    The same equation as the general loop of :func:`light`, arranged for speed:
    L = (P − V)·(1/|P − V|) with one select (|P − V| = 0 gives L = 0), n·h as
    (n·L + n·E)/|L + E| from the per-point n·E (|L + E| = 0 gives h = 0), and each colour
    product (a_m·a_i, d_m·d_i, s_m·s_i) formed before it meets the per-point factors.
    """
    T = setup.T
    # ---- Light vector and distance attenuation ----
    att = None
    if t.positional:
        VP = t.P - V
        d2 = dr.squared_norm(VP)
        inv_d = dr.select(d2 > 0.0, dr.rsqrt(d2), 0.0)
        L = VP * inv_d
        if t.attenuated:
            # 1/x as rsqrt(x)² (x ≥ 0): a fast reciprocal square root and a multiply
            # instead of a division (about 2 ulp instead of ½; 1/0 = ∞ as before)
            r = dr.rsqrt(t.k[0] + t.k[1] * (d2 * inv_d) + t.k[2] * d2)
            att = r * r
            if t.k0_zero:
                att = dr.minimum(att, setup.max_value)
    else:
        L = t.L

    # ---- Spotlight: (−L·ŝ)^e inside the cone, 0 outside ----
    if t.spot:
        spot = _spot_factor(t, L, T)
        att = spot if att is None else att * spot

    # ---- The bracket, scalar factors times constant colours ----
    nL = _dot(n, L)
    inner = None
    if t.has_ambient and m.ambient is not None:
        inner = m.ambient * t.ambient
    if t.has_diffuse:
        diff_colour = m.diffuse * t.diffuse
        g = dr.maximum(nL, 0.0)
        inner = g * diff_colour if inner is None else dr.fma(g, diff_colour, inner)

    # ---- Specular: f_i · (n⊙h)^s (Blinn) or f_i · (R⊙E)^s (Phong) ----
    spec = None
    if t.has_specular and setup.any_specular:
        if nE is not None:
            H = L + E
            sq = dr.squared_norm(H)
            cos_s, delta = (nL + nE) * dr.select(sq > 0.0, dr.rsqrt(sq), 0.0), None
        else:
            cos_s, delta = _specular_cosine(n, L, E, nL, setup, precise, check_n)
        if setup.shininess_zero:
            power = T.Float(1.0)
        elif precise:
            power = _power_near_one(delta, m.shininess, T)
        else:
            power = _power_in_range(dr.maximum(cos_s, 0.0), m.shininess, setup.shininess_mixed, T)
        g = dr.select(nL > 0.0, power, 0.0)
        spec_colour = m.specular * t.specular
        if setup.separate_specular:
            spec = (g if att is None else att * g) * spec_colour
        else:
            inner = g * spec_colour if inner is None else dr.fma(g, spec_colour, inner)

    # ---- Accumulate: att_i · spot_i · [...] ----
    if inner is not None:
        c = c + (inner if att is None else att * inner)
    if spec is not None:
        spec_sum = spec_sum + spec
    return c, spec_sum


def color_sum(primary, secondary, clamp: bool, limit: float | None = None):
    """GL's colour sum (section 3.9): primary + secondary, clamped like a fixed-point buffer.

    ``limit``: saturate the unclamped sum at ±limit (the setup's largest finite value
    when it traces saturating arithmetic), so it cannot overflow to ±∞.
    """
    c = primary if secondary is None else primary + secondary
    if clamp and secondary is not None:
        return dr.clip(c, 0.0, 1.0)
    if limit is not None and secondary is not None:
        return dr.clip(c, -limit, limit)
    return c
