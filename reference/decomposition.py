"""Where the model error comes from: the chain from OpenGL's model to light transport.

``reference.decompose(scene)`` renders a chain of images along the same sample rays, from the
exact tier (OpenGL's equations on the true surfaces) to the physical tier (light transport),
each step changing one thing (an *effect*):

=================  =======================================================================
effect             what changes
=================  =======================================================================
clamp              GL clamps each colour to [0, 1]; light transport does not
machinery          GL's equations in float32 through the physical tier's machinery: its
                   first hits (proxies of curved surfaces), Mitsuba's emitters and
                   next-event estimation (``glterms``, ``glspot`` with GL's attenuation).
                   Within float32 rounding of the previous step by construction (tested)
lobe               GL's diffuse and specular terms → the physical BSDF: the lobe's
                   normalisation, cos θi on the specular, the energy clamp ρd + ρs ≤ 1,
                   one emitter colour (the light's diffuse) for both terms, and the true
                   direction to the eye instead of GL's viewer at infinity
falloff            GL's attenuation 1/(k0 + k1·d + k2·d²) → 1/d² calibrated at D0 (and a
                   directional light's spot factor dropped); the spot's cosᵉ profile stays
ambient            GL's ambient term a_m·(a_global + Σ att_i·spot_i·a_i) → the mapping's
                   uniform environment reflected by the BSDF (ρd, not a_m), and the light
                   of emissive objects on the others; no visibility yet
shadows            visibility: shadow rays to every light, the environment and the
                   emitters occluded by the scene
interreflection    light reflected between surfaces: the path tracer's full depth. This
                   step is the physical tier (``reference.render(scene, tier="physical")``,
                   in expectation)
microfacet         (``material="fitted"``) GL's normalised lobe → the GGX microfacet BSDF
                   fitted to it (:mod:`reference.fitting`)
=================  =======================================================================

The order (:data:`DEFAULT_ORDER`): first what is not physics at all (the clamp, then the
machinery, a check that the rest measures the model and not the renderer), then the local
model's terms one by one, from the material (the lobe: everything else is then evaluated
with the physical BSDF) through the lights (falloff) to the light that GL does not trace
(ambient), and last what needs the scene's geometry beyond the shaded point: shadows, then
interreflection. Every later step is a physical render; the lobe must come before the
ambient step (GL's specular term as a BRDF is s_m·(n·h)ˢ/cos θl, which diverges at grazing
light: an environment reflected by it has infinite variance),
and interreflection last (paths carry only physical light). Within those rules the four
middle effects can be taken in 12 orders; their parts differ between orders where effects
interact (the falloff scales the lobe's change, shadows the ambient one), so each part's
range over those orders is reported too (``orders``), and its Shapley value (its mean over
the orders) for the mean luminance, which is additive.

Parts: part k = image(k) − image(k−1); they telescope to the total, image(last) −
image(exact), exactly. Steps after the machinery share first hits and paths (common random
numbers, :mod:`reference.chain`), so a part's noise is that of the per-path difference.
Statistics are over ``mask`` (default: pixels fully covered by one object, defined in
every step, as ``compare.metrics.compared_mask``), linear RGB: RMSE over pixels and
channels, its noise √(mean variance), the signed mean luminance change (Y of linear sRGB,
IEC 61966-2-1), the share of Σ‖part‖², and whether the part is within noise of zero
(RMSE ≤ 3 × its noise, the project's significance rule). CIEDE2000 is computed by the caller
(``de2000_mean`` is None until :meth:`ModelErrorDecomposition.with_de2000` is given
``compare``'s per-pixel ΔE00): ``reference`` does not import ``compare``.
"""

from __future__ import annotations

import itertools
import math
import time
from dataclasses import dataclass, field, replace

import numpy as np

from localmodel import Scene, load_scene
from localmodel._files import content_key
from localmodel.visibility import pixel_objects

from .cache import CorruptEntry, cache_key
from .cache import load as load_entry
from .cache import store as store_entry
from .chain import ChainRender, render_chain
from .materials import MaterialsTable, materials_table
from .physical import FLOAT_FLOOR, MATERIALS, physical_mapping, stderr_summary
from .tiers import DEFAULT_MAX_SPP, DEFAULT_STDERR, _resolve, _surfaces_and_hits

__all__ = ["decompose", "ModelErrorDecomposition", "materials_table", "MaterialsTable", "EFFECTS", "DEFAULT_ORDER", "ORDERABLE", "LUMINANCE",
           "SIGMAS", "valid_order"]

EFFECTS = {
    "clamp": "GL's clamp to [0, 1]",
    "machinery": "float32 and the physical tier's surfaces",
    "lobe": "GL's terms → the physical lobe",
    "falloff": "GL's attenuation → 1/d²",
    "ambient": "GL's ambient → the environment",
    "shadows": "shadows",
    "interreflection": "interreflection",
    "microfacet": "GL's lobe → the fitted microfacet",
}
"""Each effect and its label (the part it makes is named after it)."""

DEFAULT_ORDER = ("clamp", "machinery", "lobe", "falloff", "ambient", "shadows", "interreflection")

ORDERABLE = ("lobe", "falloff", "ambient", "shadows")
"""The effects whose order may change (the lobe before the ambient step)."""

LUMINANCE = np.array([0.2126390059, 0.7151686788, 0.0721923153])
"""Y of linear sRGB (IEC 61966-2-1, D65; the row of colour-science's sRGB → XYZ matrix)."""

SIGMAS = 3.0
"""A part is within noise of zero when its RMSE is at most this many times its noise (the
project's 3-sigma rule, ``compare.metrics.SIGNIFICANCE_SIGMAS``)."""


def valid_order(order, material: str = "gl") -> tuple[str, ...]:
    """``order`` checked: every effect once (``microfacet`` only with material
    "fitted", and then last), ``clamp`` then ``machinery`` first, ``lobe`` before
    ``ambient``, ``interreflection`` after the orderable effects. Raises ValueError saying
    what was expected."""
    order = tuple(order)
    want = DEFAULT_ORDER + (("microfacet",) if material == "fitted" else ())
    if sorted(order) != sorted(want):
        raise ValueError(f"order must hold each of {', '.join(want)} once (got {', '.join(order)})")
    if order[:2] != ("clamp", "machinery"):
        raise ValueError(f"order must start with clamp, machinery (got {', '.join(order[:2])})")
    if order.index("lobe") > order.index("ambient"):
        raise ValueError("order: 'lobe' must come before 'ambient' (an environment reflected by GL's specular "
                         "term, a BRDF s_m·(n·h)^s/cos θl, has infinite variance)")
    if order[6] != "interreflection":
        raise ValueError(f"order: 'interreflection' must follow {', '.join(ORDERABLE)} (got it at "
                         f"position {order.index('interreflection') + 1})")
    if material == "fitted" and order[-1] != "microfacet":
        raise ValueError("order: 'microfacet' must come last")
    return order


def _orders() -> list[tuple[str, ...]]:
    """Every valid order of :data:`ORDERABLE` (12)."""
    return [p for p in itertools.permutations(ORDERABLE) if p.index("lobe") < p.index("ambient")]


# --------------------------------------------------------------------------------------
# Models: which ingredients of the chain each one sums
# --------------------------------------------------------------------------------------

def _model(chain: ChainRender, done: frozenset, rows=lambda a: a):
    """(value per ray, its random path quantity or None, whether Mitsuba computed it) of
    the model with the effects ``done`` applied; ``rows`` picks the rays of each of the
    chain's (N, 3) arrays (default: all). A float32 model's array is its own."""
    if "machinery" not in done:
        return rows(chain.exact_unclamped if "clamp" in done else chain.exact), None, False
    if "microfacet" in done:
        return rows(chain.fitted_emission) + rows(chain.fitted_lights) + rows(chain.paths["fitted"]), "fitted", True
    lights = rows(chain.lights[("physical" if "lobe" in done else "gl", "physical" if "falloff" in done else "gl",
                                "shadows" in done)])
    if "ambient" not in done:
        return rows(chain.emission) + lights + rows(chain.gl_ambient), None, True
    q = "full" if "interreflection" in done else "direct" if "shadows" in done else "unoccluded"
    return rows(chain.emission) + lights + rows(chain.paths[q]), q, True


def _finite(image: np.ndarray) -> np.ndarray:
    """(H, W) bool: every channel of the (H, W, 3) image finite (channel by channel: numpy
    reduces a short last axis slowly)."""
    return np.isfinite(image[..., 0]) & np.isfinite(image[..., 1]) & np.isfinite(image[..., 2])


def _pair_variance(chain: ChainRender, a: str | None, b: str | None) -> np.ndarray:
    """Variance of the mean of path quantity a − b (None: no random part), per ray."""
    if a == b:
        return np.zeros_like(chain.exact)
    if a is None or b is None:
        return chain.variance[a or b]
    key = (a, b) if (a, b) in chain.variance else (b, a)
    return chain.variance[key]


class _Stepper:
    """Resolves models to pixels (once each) and measures parts on the mask.

    The work is done on the pixels with a traced ray (``px``, flat indices; the lit
    objects' pixels): everywhere else every float32 model is the same (0, or GL's colour
    on unlit objects), every exact model is the exact tier's, and no model has noise, so
    a part is 0 there. Full (H, W, 3) images are made only for the chain's own steps and
    parts; the orders' parts are measured on the masked traced pixels alone."""

    def __init__(self, chain: ChainRender, width: int, height: int, samples: int):
        self.chain, self.width, self.height, self.samples = chain, width, height, samples
        k2 = samples * samples
        self.px = np.flatnonzero(chain.traced.reshape(-1, k2).any(axis=1))
        self.rays = (self.px[:, None] * k2 + np.arange(k2)).ravel()
        self.unlit = chain.unlit[self.rays]
        self._compact: dict = {}
        self._models: dict = {}
        self._pairs: dict = {}
        self._bases: dict = {}
        self.set_mask(np.zeros((height, width), bool))

    def set_mask(self, mask: np.ndarray) -> None:
        """The pixels the statistics use: ``n`` of them, ``in_idx`` the indices into ``px`` of
        those among them."""
        self.mask = mask
        self.n = int(mask.sum())
        self.in_idx = np.flatnonzero(mask.reshape(-1)[self.px])
        self._between: dict = {}
        self._mask_cache: dict = {}

    def _c(self, per_ray: np.ndarray) -> np.ndarray:
        """A chain array (N, 3) on the rays of ``px``."""
        key = id(per_ray)
        if key not in self._compact:
            self._compact[key] = (per_ray, np.take(per_ray, self.rays, axis=0))   # (kept: its id stays its own)
        return self._compact[key][1]

    def _pixels(self, per_ray: np.ndarray) -> np.ndarray:
        """Rays of ``px`` (len(px)·k², 3) → their pixels' box-filtered means (len(px), 3)."""
        if self.samples == 1:
            return per_ray
        return per_ray.reshape(len(self.px), self.samples ** 2, 3).mean(axis=1)

    def _pixel_variance(self, per_ray_variance: np.ndarray) -> np.ndarray:
        """Σ over a pixel's k² rays / k⁴ (the rays' estimates are independent)."""
        k2 = self.samples ** 2
        if k2 == 1:
            return per_ray_variance
        return per_ray_variance.reshape(len(self.px), k2, 3).sum(axis=1) / (k2 * k2)

    def model(self, done: frozenset):
        """(image, its float32 floor variance or None, its random path quantity or None),
        (len(px), 3) pixels of ``px``, of the model with the effects ``done``; unlit
        objects show GL's colour in every model (the chain's other arrays are 0 on rays it
        does not trace)."""
        if done not in self._models:
            v, q, float32 = _model(self.chain, done, self._c)
            unlit, floor = self.unlit, None
            if float32:                       # v is the model's own array: changed in place
                v[unlit] = self._c(self.chain.exact)[unlit]
                floor = np.square(v)
                floor *= FLOAT_FLOOR ** 2
                floor[unlit] = 0.0
                floor = self._pixel_variance(floor)
            elif unlit.any():
                v = np.where(unlit[:, None], self._c(self.chain.exact), v)
            self._models[done] = (self._pixels(v), floor, q)
        return self._models[done]

    def pair(self, a: str | None, b: str | None):
        """Pixel variance (len(px), 3) of path quantity a − b (None when both are the same or None)."""
        if a == b:
            return None
        if (a, b) not in self._pairs:
            self._pairs[(a, b)] = self._pixel_variance(self._c(_pair_variance(self.chain, a, b)))
        return self._pairs[(a, b)]

    @staticmethod
    def _sum(shape, *terms):
        terms = [t for t in terms if t is not None]
        if not terms:
            return np.zeros(shape)
        out = terms[0].copy()
        for t in terms[1:]:
            out += t
        return out

    def _full(self, values: np.ndarray, base: np.ndarray | None = None) -> np.ndarray:
        """(H, W, 3): ``values`` on ``px``, ``base`` (default 0) elsewhere."""
        out = np.zeros((self.height * self.width, 3)) if base is None else base.reshape(-1, 3).copy()
        out[self.px] = values
        return out.reshape(self.height, self.width, 3)

    def _base(self, done: frozenset) -> np.ndarray:
        """The model's image off ``px`` (where it is the same for every model of its kind:
        the exact tier's, unclamped or not, or the float32 models')."""
        kind = "float32" if "machinery" in done else "unclamped" if "clamp" in done else "exact"
        if kind not in self._bases:
            c = self.chain
            v = np.zeros_like(c.exact) if kind == "float32" else c.exact_unclamped if kind == "unclamped" else c.exact
            v = np.where(c.unlit[:, None], c.exact, v)
            self._bases[kind] = _resolve(v, self.width, self.height, self.samples)
        return self._bases[kind]

    def stderr(self, q: str) -> np.ndarray:
        """The standard error of path quantity q's mean on each pixel of ``px`` (largest
        channel): ``reference.physical.pixel_stderr`` on the lit pixels."""
        v = self.pair(q, None)
        return np.sqrt(np.maximum(np.maximum(v[:, 0], v[:, 1]), v[:, 2]))

    def image(self, done: frozenset) -> np.ndarray:
        """The model's (H, W, 3) image."""
        return self._full(self.model(done)[0], self._base(done))

    def variance(self, done: frozenset) -> np.ndarray:
        """Pixel variance (H, W, 3) of a model's image."""
        img, floor, q = self.model(done)
        return self._full(self._sum(img.shape, floor, self.pair(q, None)))

    def part_variance(self, before: frozenset, after: frozenset) -> np.ndarray:
        """Pixel variance (H, W, 3) of the part from ``before`` to ``after``."""
        a, fa, qa = self.model(before)
        _, fb, qb = self.model(after)
        return self._full(self._sum(a.shape, self.pair(qb, qa), fa, fb))

    def between(self, before: frozenset, after: frozenset, noise: bool = True) -> dict:
        """:meth:`_statistics` of the part from ``before`` to ``after`` (once per pair: the
        orders share most of their parts); without ``noise``, its noise is left out (None)."""
        if (before, after, True) in self._between:
            return self._between[(before, after, True)]
        if (before, after, noise) not in self._between:
            a, b = self._on_mask(("image", before), lambda: self.model(before)[0]), \
                self._on_mask(("image", after), lambda: self.model(after)[0])
            v = None
            if noise:
                qa, qb = self.model(before)[2], self.model(after)[2]
                v = self._sum(a.shape, self._on_mask(("pair", qb, qa), lambda: self.pair(qb, qa)),
                              self._on_mask(("floor", before), lambda: self.model(before)[1]),
                              self._on_mask(("floor", after), lambda: self.model(after)[1]))
            self._between[(before, after, noise)] = self._statistics(b - a, v, self.n)
        return self._between[(before, after, noise)]

    def _on_mask(self, key, make):
        """``make()`` (an array on ``px``, or None) on the masked pixels of ``px``, once."""
        if key not in self._mask_cache:
            v = make()
            self._mask_cache[key] = None if v is None else np.take(v, self.in_idx, axis=0)
        return self._mask_cache[key]

    @staticmethod
    def _statistics(d: np.ndarray, v: np.ndarray, n: int) -> dict:
        """RMSE and its noise, mean luminance change and its noise (an upper bound: the
        channels share paths, so σ_Y ≤ Σ_c w_c σ_c), and Σ d² (for the shares), over ``n``
        pixels of which ``d`` and ``v`` (rows) hold those that may differ from 0; the
        noises None without ``v``."""
        if n == 0:
            return {"rmse": 0.0, "rmse_noise": 0.0, "mean_luminance_change": 0.0, "mean_luminance_noise": 0.0,
                    "energy": 0.0}
        # (einsum: numpy's own loops; matmul of (N, 3) arrays goes through BLAS threads,
        # slow on a loaded machine)
        energy = float(np.einsum("ij,ij->", d, d))
        stats = {"rmse": math.sqrt(energy / (3 * n)), "rmse_noise": None,
                 "mean_luminance_change": float(np.einsum("ij,j->", d, LUMINANCE)) / n, "mean_luminance_noise": None,
                 "energy": energy}
        if v is not None:
            sd_Y = np.einsum("ij,j->i", np.sqrt(v), LUMINANCE)
            stats["rmse_noise"] = math.sqrt(float(np.sum(v)) / (3 * n))
            stats["mean_luminance_noise"] = math.sqrt(float(np.einsum("i,i->", sd_Y, sd_Y))) / n
        return stats


# --------------------------------------------------------------------------------------
# Words
# --------------------------------------------------------------------------------------

def _facts(scene: Scene, mapping: dict, chain: ChainRender) -> dict:
    """What the sentences may say about the scene."""
    lit = [o for o in scene.objects if o.lit]
    positional = [li for li in scene.lights if li.position[3] != 0.0]
    env = np.asarray(mapping["environment"])
    return {
        "one_convex": mapping["integrator"] == "direct" and len(lit) == 1,
        "lit_objects": len(lit),
        "no_ambient": not np.any(env) and not np.any(chain.gl_ambient),
        "no_specular": not any(any(o.material.specular[:3]) for o in lit),
        "energy_ok": all(m["energy_factor"] == 1.0 for m in mapping["materials"]),
        "directional": not positional,
        "inverse_square": all(tuple(li.attenuation[:3]) == (0.0, 0.0, 1.0) for li in positional),
        "clamps": bool(scene.options.clamp),
        "emissive": any(any(o.material.emission[:3]) for o in lit),
    }


def _reason_zero(effect: str, facts: dict) -> str:
    """Why a part within noise of zero is zero, in words (or a neutral phrase)."""
    if effect == "clamp":
        return "GL's colours stay within [0, 1]" if facts["clamps"] else "the scene does not clamp"
    if effect == "machinery":
        return "the physical tier's surfaces and float32 arithmetic reproduce GL's equations"
    if effect == "lobe":
        if facts["no_specular"] and facts["energy_ok"]:
            return "the materials have no specular lobe and reflect at most all the light: GL's diffuse term " \
                   "is the Lambertian BSDF"
        return "the physical lobe reflects what GL's terms do here"
    if effect == "falloff":
        if facts["directional"]:
            return "every light is directional"
        if facts["inverse_square"]:
            return "the lights already fall off as 1/d²"
        return "GL's attenuation and 1/d² agree over the lit surfaces"
    if effect == "ambient":
        return "the scene has no ambient light" if facts["no_ambient"] else \
            "the environment gives what GL's ambient term does"
    if effect == "shadows":
        return "nothing casts a shadow: one convex object" if facts["one_convex"] else \
            "no surface shadows another from these lights"
    if effect == "interreflection":
        return "no light reflects between surfaces: one convex object" if facts["one_convex"] else \
            "little light reflects between the surfaces"
    return "the fitted microfacet lobe reflects what GL's lobe does"


_WHAT = {
    "clamp": "GL clips the highlights and bright colours at 1",
    "machinery": "the physical tier's surfaces differ from the true ones",
    "lobe": "the normalised lobe, cos θi and the energy clamp change the reflected light",
    "falloff": "1/d² calibrated at the lit objects' centre replaces GL's attenuation",
    "ambient": "the environment reflected by the BSDF replaces GL's ambient term",
    "shadows": "surfaces block the lights and the environment",
    "interreflection": "light reflected by other surfaces adds up",
    "microfacet": "the microfacet lobe spreads the highlight differently",
}


def _sentence(effect: str, stats: dict, facts: dict) -> str:
    label = EFFECTS[effect]
    if stats["within_noise"]:
        return (f"{label}: within noise of zero (RMSE {stats['rmse']:.2g}, noise {stats['rmse_noise']:.2g}): "
                f"{_reason_zero(effect, facts)}.")
    dY = stats["mean_luminance_change"]
    way = "brighter" if dY > 0 else "darker"
    return (f"{label}: RMSE {stats['rmse']:.3g} (noise {stats['rmse_noise']:.2g}), {100 * stats['share']:.2g} % "
            f"of the parts' squared size; {_WHAT[effect]}, and the image gets {way} by {abs(dY):.3g} in mean "
            f"luminance.")


# --------------------------------------------------------------------------------------
# The result
# --------------------------------------------------------------------------------------

@dataclass(frozen=True, eq=False)
class ModelErrorDecomposition:
    """The model error split into parts that add up, and the fitted materials.

    Attributes
    ----------
    scene : str
    order : tuple[str, ...]
        The effects in the chain's order (:data:`EFFECTS`).
    parts : list[dict]
        One per effect, in order: ``part`` (the effect), ``label``, ``rmse``,
        ``rmse_noise``, ``de2000_mean`` (None until :meth:`with_de2000`), ``mean_luminance_change``
        (and ``mean_luminance_noise``, an upper bound), ``share`` (of Σ‖part‖² over the
        mask), ``within_noise``, ``sentence``; for the orderable effects ``orders``: the
        part's ``rmse`` and ``share`` ranges [min, max] over the 12 valid orders and its
        ``mean_luminance_change`` range and mean (the Shapley value).
    total : dict
        The same statistics of image(last) − image(exact) (``rmse``, ``rmse_noise``,
        ``mean_luminance_change``, ``de2000_mean``, ``within_noise``).
    materials : MaterialsTable
        The fitted materials, one row per lit object (empty with ``fit_materials=False``).
    material : str
        "gl" or "fitted" (the chain then ends with the ``microfacet`` part).
    steps : list[dict]
        ``name`` (the effect applied last, "exact" for the first image) and ``label``.
    step_images, step_variances, part_images, part_variances : list of ndarray (H, W, 3)
        Linear RGB images (and the variance of each pixel's estimate) of every step and
        every part, float64; ``part_images[k] = step_images[k + 1] − step_images[k]``,
        signed (the part of ``order[k]``), and its variance that of the per-path
        difference; NaN where a step is undefined.
    mask : ndarray (H, W) bool
        The pixels the statistics use.
    spp, seconds, stderr, mapping, timings
        Paths per ray, wall time, the noise target and what was reached
        (``target``, ``reached``, ``capped``, ``history``), the physical mapping, and
        where the time went.
    """

    scene: str
    order: tuple
    parts: list
    total: dict
    materials: MaterialsTable
    material: str
    steps: list
    step_images: list = field(repr=False)
    step_variances: list = field(repr=False)
    part_images: list = field(repr=False)
    part_variances: list = field(repr=False)
    mask: np.ndarray = field(repr=False)
    spp: int = 0
    seconds: float = 0.0
    stderr: dict = field(default_factory=dict)
    mapping: dict = field(default_factory=dict, repr=False)
    timings: dict = field(default_factory=dict)

    def with_de2000(self, pixel_de2000) -> ModelErrorDecomposition:
        """A copy with ``de2000_mean`` filled in: each part's mean CIEDE2000 ΔE00 over
        ``mask`` between its two neighbouring steps (image k against image k − 1), and
        the total's (the last step against the exact tier).

        ``pixel_de2000(image, reference, mask)`` returns the (H, W) per-pixel ΔE00 of two
        (H, W, 3) linear sRGB images, NaN outside the mask: pass
        ``lambda x, r, m: compare.metrics.pixel_errors(x, r, "de2000", m)`` (``reference``
        does not import ``compare``, which holds the one CIEDE2000 of the project).
        """
        def mean(x, r):
            if not self.mask.any():
                return 0.0
            return float(np.mean(np.asarray(pixel_de2000(x, r, self.mask))[self.mask]))

        images = self.step_images
        parts = [p | {"de2000_mean": mean(images[k + 1], images[k])} for k, p in enumerate(self.parts)]
        total = self.total | {"de2000_mean": mean(images[-1], images[0])}
        return replace(self, parts=parts, total=total)

    def to_entry(self) -> tuple[dict, dict]:
        """``(arrays, meta)`` as :func:`reference.cache.store` takes them: the step and part
        images and variances stacked (steps, H, W, 3), the mask, and the plain data."""
        arrays = {"step_images": np.stack(self.step_images), "step_variances": np.stack(self.step_variances),
                  "part_images": np.stack(self.part_images), "part_variances": np.stack(self.part_variances),
                  "mask": self.mask}
        meta = {"order": list(self.order), "parts": [dict(p) for p in self.parts], "total": dict(self.total),
                "materials": self.materials.to_dict(), "material": self.material,
                "steps": [dict(s) for s in self.steps], "spp": self.spp, "seconds": self.seconds,
                "stderr": dict(self.stderr)}
        return arrays, meta

    @classmethod
    def from_entry(cls, arrays, meta: dict) -> ModelErrorDecomposition:
        """The decomposition whose :meth:`to_entry` gave ``arrays`` (a mapping, e.g. a
        :class:`reference.cache.Entry`) and ``meta``."""
        return cls(scene=meta.get("scene", ""), order=tuple(meta["order"]), parts=list(meta["parts"]),
                   total=dict(meta["total"]), materials=MaterialsTable(tuple(meta["materials"])),
                   material=meta["material"], steps=list(meta["steps"]), step_images=list(arrays["step_images"]),
                   step_variances=list(arrays["step_variances"]), part_images=list(arrays["part_images"]),
                   part_variances=list(arrays["part_variances"]), mask=np.asarray(arrays["mask"], bool),
                   spp=meta["spp"], seconds=meta["seconds"], stderr=dict(meta["stderr"]))

    def to_dict(self) -> dict:
        """Plain JSON-able data: ``{"model_error": {...}, "materials": [...]}``, the
        fields results.json carries under those names (no images)."""
        return {"model_error": {"order": list(self.order), "parts": [dict(p) for p in self.parts],
                                "total": dict(self.total), "material": self.material,
                                "steps": [dict(s) for s in self.steps], "spp": self.spp, "seconds": self.seconds,
                                "stderr": dict(self.stderr), "pixels": int(self.mask.sum())},
                "materials": self.materials.to_dict()}


def decompose(scene, *, stderr: float | None = None, spp: int | None = None, seed: int = 0, samples: int = 1,
              order=None, material: str = "gl", mask: np.ndarray | None = None, orders: bool = True,
              fit_materials: bool = True, max_spp: int = DEFAULT_MAX_SPP, min_spp: int = 16,
              quantile: float | None = None, progress: bool | None = None, cache: bool = True,
              cache_dir: str | None = None) -> ModelErrorDecomposition:
    """Split the model error (exact tier → physical tier) into parts that add up.

    Parameters
    ----------
    scene : Scene, or anything :func:`localmodel.load_scene` takes
    stderr, spp, seed, max_spp, min_spp, quantile
        The paths' noise, as :func:`reference.render`'s physical tier (default
        :data:`reference.tiers.DEFAULT_STDERR`): every path quantity and every random
        part reaches it.
    samples : int
        k×k sample rays per pixel, as the tiers.
    order : sequence of str, optional
        The effects' order (:func:`valid_order`); default :data:`DEFAULT_ORDER` (then
        ``microfacet`` with ``material="fitted"``).
    material : "gl" | "fitted"
        "fitted" adds the last step, GL's lobe → the fitted GGX microfacet BSDF.
    mask : ndarray (H, W) bool, optional
        The pixels the statistics use (default: see the module notes).
    orders : bool
        Measure each orderable part over every valid order (cheap: no more paths).
    fit_materials : bool
        Fit every lit material (the ``materials`` table; about a second each).
    cache : bool
        Look up and store the result in the reference cache (:mod:`reference.cache`),
        keyed by the scene and every argument here, as :func:`reference.render`'s
        references are; a cached result has no ``mapping`` and no ``timings``.

    Returns
    -------
    ModelErrorDecomposition
    """
    if material not in MATERIALS:
        raise ValueError(f"material must be one of {', '.join(MATERIALS)} (got {material!r})")
    if not isinstance(scene, Scene):
        scene = load_scene(scene)
    order = valid_order(DEFAULT_ORDER + (("microfacet",) if material == "fitted" else ()) if order is None
                        else order, material)
    if spp is None and stderr is None:
        stderr = DEFAULT_STDERR
    options = dict(stderr=stderr, spp=spp, seed=seed, samples=samples, order=order, material=material, mask=mask,
                   orders=orders, fit_materials=fit_materials, max_spp=max_spp, min_spp=min_spp, quantile=quantile)
    if not cache:
        return _decompose(scene, progress=progress, **options)
    settings = {"decompose": scene.to_dict()} | options | {
        "order": list(order), "mask": None if mask is None else content_key([list(np.shape(mask)), np.packbits(np.asarray(mask, bool)).tobytes().hex()])}
    key = cache_key(settings)
    entry = load_entry(key, cache_dir)
    if entry is not None:
        try:
            return ModelErrorDecomposition.from_entry(entry, entry.meta)
        except CorruptEntry:
            pass                                  # deleted, with its warning: computed again below
    result = _decompose(scene, progress=progress, **options)
    arrays, meta = result.to_entry()
    store_entry(key, arrays, meta | {"scene": scene.name}, cache_dir)
    return result


def _decompose(scene: Scene, *, stderr, spp, seed, samples, order, material, mask, orders, fit_materials, max_spp,
               min_spp, quantile, progress) -> ModelErrorDecomposition:
    """:func:`decompose`'s computation (arguments checked and resolved)."""
    t0 = time.perf_counter()
    surfs, hits = _surfaces_and_hits(scene, samples)
    W, H = scene.camera.width, scene.camera.height
    mapping = physical_mapping(scene, surfs)
    chain = render_chain(scene, surfs, hits, mapping, spp=spp, stderr=stderr, seed=seed, max_spp=max_spp,
                         min_spp=min_spp, quantile=quantile, material=material, progress=progress)

    timings = dict(chain.timings)
    t1 = time.perf_counter()

    # ---- The default mask: fully covered by one object, defined in every step ----
    stepper = _Stepper(chain, W, H, samples)
    dones = [frozenset(order[:k]) for k in range(len(order) + 1)]
    images = [stepper.image(d) for d in dones]
    if mask is None:
        coverage = _resolve(hits.valid.astype(np.float64)[:, None], W, H, samples)[..., 0]
        objects = pixel_objects(hits.valid, hits.object, W, H, samples)
        mask = (coverage >= 1.0) & (objects >= 0)
    mask = np.asarray(mask, bool)
    for img in images:
        mask = mask & _finite(img)
    stepper.set_mask(mask)

    timings["models"] = time.perf_counter() - t1
    t1 = time.perf_counter()

    # ---- Steps and parts ----
    variances = [stepper.variance(d) for d in dones]
    parts, part_images, part_variances = [], [], []
    for k, effect in enumerate(order):
        part_images.append(images[k + 1] - images[k])
        part_variances.append(stepper.part_variance(dones[k], dones[k + 1]))
        parts.append({"part": effect, "label": EFFECTS[effect], **stepper.between(dones[k], dones[k + 1])})
    energy = sum(p["energy"] for p in parts)
    facts = _facts(scene, mapping, chain)
    for p in parts:
        p["share"] = p["energy"] / energy if energy > 0 else 0.0
        p["de2000_mean"] = None
        p["within_noise"] = bool(p["rmse"] <= SIGMAS * p["rmse_noise"])
        p["sentence"] = _sentence(p["part"], p, facts)
    total = dict(stepper.between(dones[0], dones[-1]))    # (the exact tier has no noise of its own)
    total.pop("energy")
    total |= {"de2000_mean": None, "within_noise": bool(total["rmse"] <= SIGMAS * total["rmse_noise"])}

    timings["parts"] = time.perf_counter() - t1
    t1 = time.perf_counter()

    # ---- Each orderable part over every valid order ----
    if orders:
        head = frozenset(order[:2])
        rest = sum(p["energy"] for p in parts if p["part"] not in ORDERABLE)    # the same in every order
        seen: dict[str, list] = {e: [] for e in ORDERABLE}
        for o in _orders():
            done = head
            stats = {}
            for e in o:
                stats[e] = stepper.between(done, done | {e}, noise=False)
                done = done | {e}
            total_energy = rest + sum(s["energy"] for s in stats.values())
            for e in o:
                s = stats[e]
                seen[e].append((s["rmse"], s["energy"] / total_energy if total_energy > 0 else 0.0,
                                s["mean_luminance_change"]))
        for p in parts:
            if p["part"] in seen:
                r, sh, dY = zip(*seen[p["part"]])
                p["orders"] = {"count": len(r), "rmse": [min(r), max(r)], "share": [min(sh), max(sh)],
                               "mean_luminance_change": [min(dY), max(dY)], "shapley_mean_luminance_change":
                               float(np.mean(dY))}

    for p in parts:
        del p["energy"]
    stderr_info = {"target": stderr if spp is None else None, "reached": chain.history[-1]["stderr"]
                   if chain.history else 0.0, "final_rms": stderr_summary(stepper.stderr("full")),
                   "capped": chain.capped,
                   "history": chain.history}
    timings["orders and noise"] = time.perf_counter() - t1
    t1 = time.perf_counter()
    materials = materials_table(scene, mapping) if fit_materials else MaterialsTable()
    timings["materials"] = time.perf_counter() - t1
    steps = [{"name": "exact", "label": "the exact tier (GL's equations on the true surfaces)"}] + [
        {"name": e, "label": EFFECTS[e]} for e in order]
    return ModelErrorDecomposition(scene=scene.name, order=order, parts=parts, total=total, materials=materials,
                                   material=material, steps=steps, step_images=images, step_variances=variances,
                                   part_images=part_images, part_variances=part_variances, mask=mask,
                                   spp=chain.spp, seconds=time.perf_counter() - t0, stderr=stderr_info,
                                   mapping=mapping, timings=timings)
