"""Fitted materials: OpenGL's material ↔ Mitsuba's microfacet BSDFs, by least squares.

OpenGL's material (diffuse ρd, specular ρs, shininess n) becomes, in the physical tier, the
normalised Phong or Blinn lobe of :class:`~reference.plugins.glphong.GLPhongBSDF`. A
physically based renderer would use a microfacet BSDF instead; this module finds the one
closest to the GL material (and, the other way, the GL material closest to a microfacet
BSDF) and says how close it is.

The fit
-------
Every family here is *affine* in its reflectances p (per RGB channel) and nonlinear in one
parameter x (the roughness α, or the shininess n)::

    f(ωv, ωl; p, x) = f₀(ωv, ωl; x) + Σ_k p_k · B_k(ωv, ωl; x)

All values come from Mitsuba's own ``mi.BSDF.eval`` on a grid of directions (Mitsuba's
eval is f·cos θl, θl the light's angle: the BRDF divided by nothing, weighted by that cosine,
which is what this fit wants). The objective, per channel and summed over channels, is

.. math::

    E(p, x) = \\sum_{v, l} w_v\\,w_l\\,\\big[(f(\\omega_v, \\omega_l; p, x) - t(\\omega_v,
              \\omega_l))\\cos\\theta_l\\big]^2,
    \\qquad w_v = \\cos\\theta_v\\,\\Delta\\omega_v,\\; w_l = \\Delta\\omega_l

(t the target's BRDF): the squared error of the reflected radiance under a light of unit
irradiance, over light directions uniform on the hemisphere and view directions weighted as
the pixels of a curved object see them (a sphere's projected area per view angle ∝ cos θv).
Grazing directions, where BRDFs disagree most and pixels are fewest, count for little.

For a given x the best reflectances are a linear least-squares problem with bounds
(reflectances in [0, 1], Mitsuba's range; ``scipy.optimize.lsq_linear``); what is left, E(x),
is minimised over t = log x (log(n + 2) for shininess) by a bracketing secant search on its
derivative. That derivative is exact: Mitsuba's BSDFs are differentiated in x with Dr.Jit's
forward-mode AD (``dr.forward_from``), and by the envelope theorem dE/dx at the best p(x)
is ∂E/∂x there. The search starts from the closed form

.. math::

    \\alpha = \\sqrt{2 / (n + 2)}

(Walter et al. 2007, §5.2: the Beckmann distribution whose second moment is that of a
cosⁿ lobe of the half vector), which is also reported as the baseline.

Where the closed form should agree with the fit: a Blinn lobe (n·h)ⁿ against Beckmann at
high n, where both lobes are narrow Gaussians in the half-vector angle θh
(cosⁿθh ≈ exp(−nθh²/2), Beckmann ≈ exp(−θh²/α²)/cos⁴θh). Where it should not: a Phong
lobe (R·ωl)ⁿ, whose angle to the mirror direction is about 2θh near normal incidence, so
that it is a Blinn lobe of exponent about 4n and the fit's α is about half the closed form's;
GGX, whose long tails are no Gaussian's; and low n, far from the Gaussian limit.
``tests/test_fitting.py`` checks all three.

Families
--------
- ``microfacet`` (GGX or Beckmann): Lambertian ρd/π plus Mitsuba's ``roughconductor`` with
  F = 1 (``material = "none"``) scaled by ρs: GL's structure with the lobe replaced by
  D·G/(4 cos θv cos θl). Rendered as a ``blendbsdf`` of ``diffuse`` and ``roughconductor``
  (:meth:`Fit.bsdf`). The physical tier's ``material="fitted"`` (GGX).
- ``roughplastic`` (GGX or Beckmann): Mitsuba's rough plastic, diffuse and specular
  reflectances fitted (its specular is Fresnel-weighted: a dielectric with η = 1.49
  reflects 4 % at normal incidence, so a GL material with a strong lobe cannot be matched).
  Mitsuba computes its diffuse term's Fresnel transmittance tables for the current α
  outside the AD graph, so the derivative misses their dependence on α (2 % of dE/dα at
  α = 0.3): a fit inside the family is exact (E and dE/dα vanish together), one from
  outside may stop a little off the minimum.
- ``principled`` (GGX): Mitsuba's ``principled`` with metallic 0, base colour fitted,
  roughness² = α (Disney's mapping), its ``specular`` fixed at 0.5.
- ``glphong`` (Phong or Blinn): the GL material itself, the fit "back" from a microfacet
  BSDF (:func:`fit_to_gl`).

References
----------
- B. Walter, S. R. Marschner, H. Li and K. E. Torrance, "Microfacet models for refraction
  through rough surfaces", EGSR 2007 (GGX; the Phong–Beckmann correspondence, §5.2).
- R. L. Cook and K. E. Torrance, "A reflectance model for computer graphics", ACM TOG 1(1),
  1982 (Lambertian plus a microfacet lobe).
- B. Burley, "Physically-based shading at Disney", SIGGRAPH 2012 course notes (the
  principled BSDF, α = roughness²).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field

import numpy as np

from localmodel._platform import dr, mi

from .plugins import glphong  # noqa: F401  (registers it; see the package's docstring)

__all__ = ["Grid", "direction_grid", "Family", "family", "Fit", "fit", "fit_gl_material", "fit_to_gl",
           "closed_form_alpha", "closed_form_shininess", "bsdf_values", "FAMILIES"]

FAMILIES = {"microfacet": ("ggx", "beckmann"), "roughplastic": ("ggx", "beckmann"), "principled": ("ggx",),
            "glphong": ("blinn", "phong")}
"""Each family and its variants (microfacet distributions, or GL lobes); the first is the default."""

ALPHA_RANGE = (0.01, 1.0)
"""Roughness α searched (the default grid resolves lobes down to α ≈ 0.02, n ≈ 5000)."""

SHININESS_RANGE = (0.0, 4096.0)

TOLERANCE = 1e-4
"""The search stops when the bracket in t = log α (or log(n + 2)) is this narrow (0.01 %)."""

MAX_EVALUATIONS = 60

SCAN = 5
"""Points of the coarse scan of the domain (log-spaced) that picks the local search's start."""


def closed_form_alpha(shininess: float) -> float:
    """α = √(2/(n + 2)) (Walter et al. 2007, §5.2), for a shininess n ≥ 0."""
    return math.sqrt(2.0 / (float(shininess) + 2.0))


def closed_form_shininess(alpha: float) -> float:
    """n = 2/α² − 2, the inverse of :func:`closed_form_alpha` (0 for α ≥ 1)."""
    return max(0.0, 2.0 / (float(alpha) ** 2) - 2.0)


# --------------------------------------------------------------------------------------
# The grid of directions
# --------------------------------------------------------------------------------------

@dataclass(frozen=True, eq=False)
class Grid:
    """Pairs of directions in the local shading frame (normal +z), numpy (n, 3) float64:
    ``view`` (Mitsuba's ``si.wi``) and ``light`` (its ``wo``), and each pair's ``weight``
    w_v·w_l·cos²θl of the objective (see the module notes; cos²θl because the residual is
    of f·cosθl). Isotropic BSDFs only: view directions in the x–z plane, light azimuths on
    one side of it, each counted twice."""

    view: np.ndarray
    light: np.ndarray
    weight: np.ndarray
    _jit: dict = field(default_factory=dict, repr=False)

    def mitsuba(self):
        """(si, wo): the grid as a ``mi.SurfaceInteraction3f`` and ``mi.Vector3f``."""
        if not self._jit:
            si = dr.zeros(mi.SurfaceInteraction3f, len(self.view))
            si.wi = mi.Vector3f(np.ascontiguousarray(self.view.T, np.float32))
            si.sh_frame = mi.Frame3f(mi.Vector3f(0.0, 0.0, 1.0))
            si.n = mi.Normal3f(0.0, 0.0, 1.0)
            self._jit.update(si=si, wo=mi.Vector3f(np.ascontiguousarray(self.light.T, np.float32)))
        return self._jit["si"], self._jit["wo"]


@functools.lru_cache(maxsize=4)
def direction_grid(view_step: float = 10.0, light_step: float = 1.0) -> Grid:
    """The fit's grid: view angles θv at the midpoints of bins ``view_step`` degrees wide in
    [0°, 90°] (azimuth 0), light directions at the midpoints of bins ``light_step`` degrees
    wide in θl and twice that in φl ∈ [0°, 180°]; midpoint-rule solid angles. The default
    (9 × 90 × 90 = 72,900 pairs; a BRDF varies smoothly with the view angle, so 10° bins
    integrate it to well under 1 %) integrates a lobe of angular width 2α (radians, in ωl)
    to about 2 % down to α ≈ 0.02 (the midpoint rule's error ~ (Δ/σ)²/24), which covers
    GL's shininess range (n ≤ 128: α ≥ 0.12)."""
    tv = np.radians(np.arange(view_step / 2, 90.0, view_step))
    tl = np.radians(np.arange(light_step / 2, 90.0, light_step))
    pl = np.radians(np.arange(light_step, 180.0, 2 * light_step))
    dtv, dtl, dpl = np.radians(view_step), np.radians(light_step), np.radians(2 * light_step)
    V, T, P = np.meshgrid(tv, tl, pl, indexing="ij")
    V, T, P = V.ravel(), T.ravel(), P.ravel()
    view = np.stack([np.sin(V), np.zeros_like(V), np.cos(V)], axis=1)
    light = np.stack([np.sin(T) * np.cos(P), np.sin(T) * np.sin(P), np.cos(T)], axis=1)
    w_view = np.cos(V) * np.sin(V) * dtv               # cos θv dωv (the azimuth's 2π is a constant)
    w_light = 2.0 * np.sin(T) * dtl * dpl              # dωl, both sides of the plane of incidence
    return Grid(view, light, w_view * w_light * np.cos(T) ** 2)


def _numpy(v) -> np.ndarray:
    """A Dr.Jit colour as numpy (n, 3) float64, in one transfer."""
    return np.array(dr.ravel(v), dtype=np.float64).reshape(-1, 3)


def bsdf_values(bsdf, grid: Grid | None = None) -> np.ndarray:
    """Mitsuba's ``eval`` (f·cos θl, linear RGB) of ``bsdf`` (a dict or a loaded BSDF) on
    the grid's pairs: numpy (n, 3) float64."""
    grid = direction_grid() if grid is None else grid
    b = mi.load_dict(bsdf) if isinstance(bsdf, dict) else bsdf
    si, wo = grid.mitsuba()
    return _numpy(b.eval(mi.BSDFContext(), si, wo))


# --------------------------------------------------------------------------------------
# Families: affine in the reflectances, one nonlinear parameter
# --------------------------------------------------------------------------------------

def _rgb(v) -> dict:
    return {"type": "rgb", "value": [float(c) for c in v]}


@dataclass(frozen=True)
class Family:
    """A BSDF family: its ``name`` and ``variant`` (distribution or lobe), the nonlinear
    ``parameter`` ("alpha" or "shininess") and its search ``domain``, and the names of its
    reflectances (``linear``, each RGB in [0, 1]). :meth:`parts` gives Mitsuba
    dictionaries whose evals are f₀ and the B_k of the module notes; :meth:`bsdf` the
    family's BSDF for given reflectances and parameter."""

    name: str
    variant: str
    parameter: str
    domain: tuple
    linear: tuple

    def parts(self, x: float) -> tuple[dict | None, list[tuple[dict, dict | None]]]:
        """(f₀'s dict or None, [(B_k's dict, the dict subtracted from it or None)]) at x,
        each with reflectance 1 (or 0) where the basis needs it, and the traverse key of x
        in :meth:`key`."""
        one, zero = [1.0] * 3, [0.0] * 3
        if self.name == "microfacet":
            return None, [({"type": "diffuse", "reflectance": _rgb(one)}, None),
                          ({"type": "roughconductor", "material": "none", "distribution": self.variant,
                            "alpha": float(x), "specular_reflectance": _rgb(one)}, None)]
        if self.name == "roughplastic":
            base = {"type": "roughplastic", "distribution": self.variant, "alpha": float(x), "nonlinear": False}
            return None, [(base | {"diffuse_reflectance": _rgb(one), "specular_reflectance": _rgb(zero)}, None),
                          (base | {"diffuse_reflectance": _rgb(zero), "specular_reflectance": _rgb(one)}, None)]
        if self.name == "principled":
            base = {"type": "principled", "roughness": math.sqrt(float(x)), "metallic": 0.0, "specular": 0.5}
            f0 = base | {"base_color": _rgb(zero)}
            return f0, [(base | {"base_color": _rgb(one)}, f0)]
        if self.name == "glphong":
            return None, [({"type": "glphong", "diffuse": one, "specular": zero, "shininess": float(x),
                            "lobe": self.variant}, None),
                          ({"type": "glphong", "diffuse": zero, "specular": one, "shininess": float(x),
                            "lobe": self.variant}, None)]
        raise AssertionError(self.name)

    def key(self, d: dict) -> str | None:
        """The traverse key of x in one of :meth:`parts`'s dicts (None: independent of x)."""
        if d["type"] == "glphong":
            return "shininess" if any(d["specular"]) else None     # the diffuse basis has no lobe
        return {"roughconductor": "alpha.value", "roughplastic": "alpha", "principled": "roughness.value"}.get(d["type"])

    def to_parameter(self, d: dict, x):
        """The value stored under :meth:`key` for x (principled stores √α)."""
        return dr.sqrt(x) if d["type"] == "principled" else x

    def bsdf(self, linear: dict, x: float) -> dict:
        """The family's Mitsuba BSDF for reflectances ``linear`` (name → RGB) and x."""
        if self.name == "microfacet":
            rd, rs = np.asarray(linear["diffuse"], float), np.asarray(linear["specular"], float)
            # f = ρd/π + ρs·lobe as Mitsuba's blend (1 − w)·diffuse(ρd/(1 − w)) + w·lobe(ρs/w),
            # with w so that both stay in [0, 1]; where no w does (the channels' maxima
            # add to more than 1), both are scaled down together.
            md, ms = float(rd.max()), float(rs.max())
            scale = max(1.0, md + ms)
            rd, rs, md, ms = rd / scale, rs / scale, md / scale, ms / scale
            w = 0.5 if md + ms == 0.0 else ms / (md + ms)
            diffuse = {"type": "diffuse", "reflectance": _rgb(rd / (1.0 - w) if w < 1.0 else rd * 0.0)}
            lobe = {"type": "roughconductor", "material": "none", "distribution": self.variant, "alpha": float(x),
                    "specular_reflectance": _rgb(rs / w if w > 0.0 else rs * 0.0)}
            return {"type": "blendbsdf", "weight": float(w), "bsdf_0": diffuse, "bsdf_1": lobe}
        if self.name == "roughplastic":
            return {"type": "roughplastic", "distribution": self.variant, "alpha": float(x), "nonlinear": False,
                    "diffuse_reflectance": _rgb(linear["diffuse"]), "specular_reflectance": _rgb(linear["specular"])}
        if self.name == "principled":
            return {"type": "principled", "roughness": math.sqrt(float(x)), "metallic": 0.0, "specular": 0.5,
                    "base_color": _rgb(linear["base_color"])}
        return {"type": "glphong", "diffuse": [float(c) for c in linear["diffuse"]],
                "specular": [float(c) for c in linear["specular"]], "shininess": float(x), "lobe": self.variant}

    # ---- the search variable t ----

    def to_t(self, x: float) -> float:
        return math.log(x + 2.0) if self.parameter == "shininess" else math.log(x)

    def from_t(self, t: float) -> float:
        return math.exp(t) - 2.0 if self.parameter == "shininess" else math.exp(t)

    def dx_dt(self, t: float) -> float:
        return math.exp(t)


def family(name: str = "microfacet", variant: str | None = None) -> Family:
    """The :class:`Family` ``name`` (a key of :data:`FAMILIES`) with ``variant`` (its first
    by default)."""
    if name not in FAMILIES:
        raise ValueError(f"family must be one of {', '.join(FAMILIES)} (got {name!r})")
    variant = FAMILIES[name][0] if variant is None else variant
    if variant not in FAMILIES[name]:
        raise ValueError(f"family {name!r}: variant must be one of {', '.join(FAMILIES[name])} (got {variant!r})")
    if name == "glphong":
        return Family(name, variant, "shininess", SHININESS_RANGE, ("diffuse", "specular"))
    linear = ("base_color",) if name == "principled" else ("diffuse", "specular")
    return Family(name, variant, "alpha", ALPHA_RANGE, linear)


# --------------------------------------------------------------------------------------
# The objective and its derivative
# --------------------------------------------------------------------------------------

class _Objective:
    """E(x) and dE/dx of a family against target values on a grid (module notes)."""

    def __init__(self, fam: Family, target: np.ndarray, grid: Grid, x0: float):
        self.fam, self.grid = fam, grid
        self.target = target
        self.ctx = mi.BSDFContext()
        f0, bases = fam.parts(x0)
        # Each part loaded once; x is written into it through mi.traverse.
        self.items = [None if f0 is None else self._load(f0)]
        self.items += [(self._load(b), None if sub is None else self._load(sub)) for b, sub in bases]
        self.evaluations = 0

    def _load(self, d: dict):
        """(BSDF, dict, its traversed parameters, the key of x) — or, for a part that does
        not depend on x, (None, its values, None, None)."""
        obj = mi.load_dict(d)
        key = self.fam.key(d)
        if key is None:
            si, wo = self.grid.mitsuba()
            return None, _numpy(obj.eval(self.ctx, si, wo)), None, None
        return obj, d, mi.traverse(obj), key

    def _eval(self, item, x):
        """(values, d values / dx) of one part at the Dr.Jit x (numpy (n, 3), or 0)."""
        obj, d, params, key = item
        if obj is None:
            return d, 0.0                       # independent of x: its values, loaded once
        si, wo = self.grid.mitsuba()
        params[key] = self.fam.to_parameter(d, x)
        params.update()
        v = obj.eval(self.ctx, si, wo)
        dr.forward_from(x)
        return _numpy(v), _numpy(dr.grad(v))

    def parts(self, value: float):
        """(f₀, df₀/dx, [B_k], [dB_k/dx]) at x = ``value``."""
        self.evaluations += 1
        x = dr.opaque(mi.Float, value)       # opaque: one kernel for every x
        dr.enable_grad(x)
        f0, df0 = (0.0, 0.0) if self.items[0] is None else self._eval(self.items[0], x)
        B, dB = [], []
        for item, sub in self.items[1:]:
            v, dv = self._eval(item, x)
            if sub is not None:
                s, ds = self._eval(sub, x)
                v, dv = v - s, dv - ds
            B.append(v)
            dB.append(dv)
        return f0, df0, B, dB

    def solve(self, value: float):
        """(E, dE/dx, reflectances (k, 3)) at x = ``value``, the reflectances by bounded
        least squares per channel (on the normal equations: k ≤ 2 unknowns per channel)."""
        f0, df0, B, dB = self.parts(value)
        w = self.grid.weight[:, None]
        y = self.target - f0                                  # (n, 3)
        k = len(B)
        G = np.array([[np.sum(w * B[i] * B[j], axis=0) for j in range(k)] for i in range(k)])   # (k, k, 3)
        h = np.array([np.sum(w * B[i] * y, axis=0) for i in range(k)])                         # (k, 3)
        p = np.stack([_bounded_least_squares(G[:, :, c], h[:, c]) for c in range(3)], axis=1)  # (k, 3)
        r = sum(p[i] * B[i] for i in range(k)) - y
        dr_dx = df0 + sum(p[i] * dB[i] for i in range(k))
        E = float(np.sum(w * r * r))
        dE = 2.0 * float(np.sum(w * r * dr_dx))
        return E, dE, p


def _bounded_least_squares(G: np.ndarray, h: np.ndarray) -> np.ndarray:
    """argmin of pᵀGp − 2pᵀh over p ∈ [0, 1]ᵏ (G = AᵀA, h = Aᵀb of min ‖Ap − b‖²), by
    ``scipy.optimize.lsq_linear`` on the k × k system L p ≈ L⁻ᵀh, G = LᵀL (Cholesky, with a
    relative ridge of 1e-12 for a basis that vanishes on the grid). scipy.optimize is
    imported here, on the first fit: it takes longer to import (0.5–0.9 s) than the rest
    of ``reference``, and a report whose fits are cached needs none."""
    from scipy.optimize import lsq_linear

    k = len(h)
    ridge = 1e-12 * max(float(np.trace(G)) / k, 1e-300)
    L = np.linalg.cholesky(G + ridge * np.eye(k)).T          # G ≈ LᵀL, L upper triangular
    rhs = np.linalg.solve(L.T, h)
    return lsq_linear(L, rhs, bounds=(0.0, 1.0), method="bvls").x


# --------------------------------------------------------------------------------------
# The fit
# --------------------------------------------------------------------------------------

@dataclass(frozen=True)
class Fit:
    """One fitted BSDF, as plain data.

    ``family``, ``variant``, ``parameter`` ("alpha" or "shininess") and its fitted
    ``value``; ``linear``: the fitted reflectances (name → linear RGB); ``start``: where the
    search began; ``closed_form``: the closed form's value of the same parameter
    (:func:`closed_form_alpha` of the target's shininess, or :func:`closed_form_shininess`
    of its α; None when the target has neither); ``residual``: the relative L2 error
    √(E / Σ w t²) of the fitted BSDF against the target; ``residual_lobe``: √E against the
    target's lobe alone (its specular part; None when unknown); ``residual_closed_form``
    and ``residual_lobe_closed_form``: the same with the parameter at the closed form
    (reflectances fitted again); ``evaluations`` of E; ``converged``: the bracket closed
    (or the minimum is at the end of the domain, ``at_bound``).
    """

    family: str
    variant: str
    parameter: str
    value: float
    linear: dict
    start: float
    closed_form: float | None
    residual: float
    residual_lobe: float | None
    residual_closed_form: float | None
    residual_lobe_closed_form: float | None
    evaluations: int
    converged: bool
    at_bound: bool

    def bsdf(self) -> dict:
        """The fitted BSDF as a Mitsuba dictionary (``mi.load_dict``)."""
        return family(self.family, self.variant).bsdf(self.linear, self.value)

    def to_dict(self) -> dict:
        """Plain JSON-able data, with the Mitsuba dictionary under ``bsdf``."""
        d = {k: getattr(self, k) for k in self.__dataclass_fields__}
        return d | {"linear": {k: [float(c) for c in v] for k, v in self.linear.items()}, "bsdf": self.bsdf()}


def fit(target, name: str = "microfacet", variant: str | None = None, *, start: float | None = None,
        closed_form: float | None = None, lobe=None, grid: Grid | None = None) -> Fit:
    """Fit a BSDF of family ``name`` (``variant``) to ``target`` (a Mitsuba BSDF or its
    dictionary), by the least squares of the module notes.

    Parameters
    ----------
    target : dict or mi.BSDF
        Any Mitsuba BSDF (isotropic; evaluated in the local frame, front side).
    name, variant : str
        The family to fit (:data:`FAMILIES`).
    start : float, optional
        The parameter (α or n) the search starts from; default ``closed_form``, else the
        middle of the domain (α = 0.1, n = 50). The local search then starts from the best
        of it and a coarse scan of the domain (:data:`SCAN` points).
    closed_form : float, optional
        The closed form's value, reported beside the fit with its residual.
    lobe : dict or mi.BSDF, optional
        The target's lobe alone (its specular part), for ``residual_lobe``.
    grid : Grid, optional
        Default :func:`direction_grid`.

    Returns
    -------
    Fit
    """
    fam = family(name, variant)
    grid = direction_grid() if grid is None else grid
    t_target = bsdf_values(target, grid)
    lobe_norm = None if lobe is None else float(np.sum(grid.weight[:, None] * bsdf_values(lobe, grid) ** 2))
    norm = float(np.sum(grid.weight[:, None] * t_target ** 2))
    lo, hi = fam.domain
    x0 = start if start is not None else closed_form if closed_form is not None else (
        50.0 if fam.parameter == "shininess" else 0.1)
    x0 = min(max(float(x0), lo), hi)
    objective = _Objective(fam, t_target, grid, x0)
    t_lo, t_hi = fam.to_t(lo), fam.to_t(hi)

    cache: dict[float, tuple] = {}

    def at(t: float):
        """(E, dE/dt, p) at t."""
        if t not in cache:
            E, dE_dx, p = objective.solve(fam.from_t(t))
            cache[t] = (E, dE_dx * fam.dx_dt(t), p)
        return cache[t]

    # ---- A coarse scan of the domain, then the best point so far as the start ----
    # (a lobe whose best reflectance is 0 leaves E flat in x there, and a broad lobe can
    # stand in for the diffuse term: the scan keeps the search out of such plateaus)
    t = fam.to_t(x0)
    at(t)
    for s_ in np.linspace(t_lo, t_hi, SCAN):
        at(float(s_))
    t = min(cache, key=lambda s_: cache[s_][0])
    E, g, _ = at(t)
    step = 0.25 * (-1.0 if g > 0 else 1.0)
    a, ga = t, g
    b = None
    at_bound = False
    while objective.evaluations < MAX_EVALUATIONS:
        t_next = min(max(a + step, t_lo), t_hi)
        if t_next == a:                               # the domain's end: the minimum is there
            at_bound = True
            break
        _, g_next, _ = at(t_next)
        if np.sign(g_next) != np.sign(ga) or g_next == 0.0:
            b, gb = t_next, g_next
            break
        a, ga = t_next, g_next
        step *= 2.0
    converged = at_bound
    # ---- Secant steps on dE/dt inside the bracket (the Illinois algorithm) ----
    if b is not None:
        while abs(b - a) > TOLERANCE and objective.evaluations < MAX_EVALUATIONS:
            c = b - gb * (b - a) / (gb - ga) if gb != ga else 0.5 * (a + b)
            _, gc, _ = at(c)
            if gc == 0.0:
                a = b = c
                break
            if np.sign(gc) != np.sign(gb):
                a, ga = b, gb              # the root is between b and c
            else:
                ga *= 0.5                  # keep a, halve its weight (Illinois)
            b, gb = c, gc
        converged = abs(b - a) <= TOLERANCE
        t = min((a, b), key=lambda s: at(s)[0])
    else:
        t = a
    E, _, p = at(t)
    x = fam.from_t(t)

    def summary(p_: np.ndarray, E_: float):
        return math.sqrt(E_ / norm) if norm > 0 else 0.0, (math.sqrt(E_ / lobe_norm) if lobe_norm else None)

    residual, residual_lobe = summary(p, E)
    rc = rlc = None
    if closed_form is not None:
        xc = min(max(float(closed_form), lo), hi)
        Ec, _, pc = objective.solve(xc)
        rc, rlc = summary(pc, Ec)
    linear = {name_: [float(v) for v in p[k]] for k, name_ in enumerate(fam.linear)}
    return Fit(fam.name, fam.variant, fam.parameter, float(x), linear, float(x0),
               None if closed_form is None else float(closed_form), residual, residual_lobe, rc, rlc,
               objective.evaluations, bool(converged), bool(at_bound))


def _gl_dicts(diffuse, specular, shininess: float, lobe: str):
    d = [float(c) for c in diffuse[:3]]
    s = [float(c) for c in specular[:3]]
    full = {"type": "glphong", "diffuse": d, "specular": s, "shininess": float(shininess), "lobe": lobe}
    return full, full | {"diffuse": [0.0, 0.0, 0.0]}


@functools.lru_cache(maxsize=256)
def _fit_gl_cached(diffuse: tuple, specular: tuple, shininess: float, lobe: str, name: str, variant: str) -> Fit:
    target, lobe_only = _gl_dicts(diffuse, specular, shininess, lobe)
    return fit(target, name, variant, closed_form=closed_form_alpha(shininess), lobe=lobe_only)


def fit_gl_material(diffuse, specular, shininess: float, lobe: str = "blinn", name: str = "microfacet",
                    variant: str | None = None) -> Fit:
    """The microfacet BSDF (family ``name``, ``variant``) closest to a GL material.

    The target is the GL material as the physical tier renders it: ``glphong`` with
    Lambertian ρd = ``diffuse`` and the normalised ``lobe`` of ρs = ``specular`` and
    shininess n (linear RGB; pass the energy-clamped values of
    :func:`reference.plugins.glphong.clamp_energy` for the physical tier's material). The
    search starts at α = √(2/(n + 2)), also reported as ``closed_form``;
    ``residual_lobe`` is relative to the lobe ρs·L alone. Results are cached per material.
    """
    fam = family(name, variant)
    if fam.parameter != "alpha":
        raise ValueError(f"fit_gl_material fits a microfacet family, not {name!r}")
    return _fit_gl_cached(tuple(float(c) for c in diffuse[:3]), tuple(float(c) for c in specular[:3]),
                          float(shininess), lobe, fam.name, fam.variant)


def fit_to_gl(target, lobe: str = "blinn", *, alpha: float | None = None, grid: Grid | None = None) -> Fit:
    """The GL material (``glphong``: ρd, ρs, n, ``lobe``) closest to a Mitsuba BSDF
    ``target``: the other direction of :func:`fit_gl_material`. ``alpha``: the target's
    roughness, if known: the search starts at n = 2/α² − 2, reported as ``closed_form``."""
    cf = None if alpha is None else closed_form_shininess(alpha)
    return fit(target, "glphong", lobe, closed_form=cf, grid=grid)
