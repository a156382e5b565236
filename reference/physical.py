"""The physical tier: the same scene as light transport, rendered by Mitsuba 3.

:func:`physical_mapping` translates the OpenGL scene into physical quantities
(DESIGN.md section 4) as plain data, so that the report can print what was assumed:

- material → :class:`~reference.plugins.glphong.GLPhongBSDF`: Lambertian ρd = diffuse plus a
  normalised Phong (ρs·(s+2)/(2π)·(R·ωo)ˢ) or Blinn (ρs·(s+8)/(8π)·(n·h)ˢ) lobe,
  ρs = specular; both scaled down together when ρd + ρs > 1 in some channel (energy
  conservation), which the mapping records;
- positional light → Mitsuba ``point`` (or :class:`~reference.plugins.glspot.GLSpotEmitter` with
  OpenGL's cosᵉ profile) of intensity π·d_i·D0²·att(D0), D0 the distance from the light to
  the centre of the lit objects' bounds, so that OpenGL's diffuse term is matched at D0;
  directional light → ``directional`` of irradiance π·d_i;
- ambient → a uniform ``constant`` environment of radiance a_global + Σ a_i·att_i(D0);
- emission → an ``area`` emitter of radiance e_m on the object.

Unlit objects (``lit = false``) are not part of the light transport: they neither block
nor reflect light; a sample whose first hit is one shows its colour, as in OpenGL.

Rays are the exact tier's: GL's pixel centres (or k×k strata), unit directions, eye
space; so the physical and exact images differ only by the model and by Monte Carlo
noise, never by pixel sampling. Each ray's radiance comes from Mitsuba's own integrator
(``integrator.sample``); the integrator is ``direct`` when no light can travel from one
surface to another (one convex object) and ``path`` (unbounded depth, Russian roulette)
otherwise. Radiance is linear RGB (Mitsuba's ``rgb`` variants), not clamped.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from localmodel import Scene
from localmodel._platform import dr, mi, to_jit, jit

from . import plugins  # noqa: F401  (registers glphong and glspot)
from .exact import Hits, unit_rays
from .plugins.glphong import clamp_energy
from .surfaces import Surface, eye_mesh, mitsuba_shape

__all__ = ["physical_mapping", "PhysicalResult", "render_physical", "LANES_PER_BATCH"]

LANES_PER_BATCH = 1 << 22
"""Most ray samples traced in one Mitsuba kernel launch (memory bound, ~4 M)."""

CONVEX = ("sphere", "planar")

FLOAT_FLOOR = 2.0 ** -16
"""Relative error of Mitsuba's float32 radiance (hit points, normals and arithmetic rounded to
float32: 128 ulp; measured up to ~40 ulp on a lit sphere), the least standard error claimed."""


def _rgb(v) -> list[float]:
    return [float(x) for x in v[:3]]


def _bounds(s: Surface) -> tuple[np.ndarray, np.ndarray]:
    if s.proxy is None:
        r = s.params["radius"] * float(np.linalg.norm(s.modelview[:3, :3], 2))
        c = s.modelview[:3, 3]
        return c - r, c + r
    P = eye_mesh(s)[0]
    return P.min(axis=0), P.max(axis=0)


def _integrator_choice(scene: Scene, surfs: list[Surface]) -> tuple[str, str]:
    lit = [s for s in surfs if scene.objects[s.index].lit]
    if len(lit) == 1 and lit[0].kind in CONVEX:
        return "direct", ("one convex object: no light can reach it from another surface, "
                          "so direct lighting is the whole solution")
    if len(lit) == 0:
        return "direct", "no lit objects"
    kinds = ", ".join(sorted({s.kind for s in lit}))
    why = (f"{len(lit)} lit objects" if len(lit) > 1 else f"a non-convex object ({kinds})")
    return "path", f"{why}: light reflects between surfaces, so paths of every length are traced"


def physical_mapping(scene: Scene, surfs: list[Surface]) -> dict:
    """How the OpenGL scene becomes a physical one, as plain (JSON-able) data.

    Keys: ``centre`` (eye space, of the lit objects' bounds), ``lights`` (one dict per
    light: type, eye-space position or direction, D0, att(D0), the emitter's intensity
    or irradiance), ``environment`` (radiance), ``materials`` (per object: ρd, ρs,
    shininess, lobe, energy factor), ``integrator`` and ``why``, ``unlit`` (objects
    composited by colour) and ``approximations`` (one sentence per thing the physical
    model cannot represent).
    """
    view = scene.camera.view
    lit = [s for s in surfs if scene.objects[s.index].lit]
    notes = []
    if lit:
        lo, hi = zip(*(_bounds(s) for s in lit))
        centre = (np.min(lo, axis=0) + np.max(hi, axis=0)) / 2.0
    else:
        centre = np.zeros(3)
    env = np.array(scene.light_model.ambient[:3], dtype=np.float64)
    lights = []
    for k, li in enumerate(scene.lights):
        p = li.eye_position(view)
        entry = {"index": k}
        d_i = np.array(li.diffuse[:3])
        if p[3] == 0.0:
            L = p[:3] / np.linalg.norm(p[:3])
            entry.update(type="directional", direction=_rgb(-L), irradiance=_rgb(math.pi * d_i))
            att = 1.0
            if li.is_spot:
                notes.append(f"light {k}: a spot cutoff on a directional light has no effect in OpenGL either")
        else:
            pos = p[:3] / p[3]
            D0 = float(np.linalg.norm(pos - centre))
            k0, k1, k2 = li.attenuation
            att = 1.0 / (k0 + k1 * D0 + k2 * D0 * D0)
            entry.update(type="spot" if li.is_spot else "point", position=_rgb(pos), D0=D0,
                         attenuation_D0=att, intensity=_rgb(math.pi * d_i * D0 * D0 * att))
            if li.is_spot:
                s_dir = li.eye_spot_direction(view)
                entry.update(direction=_rgb(s_dir / np.linalg.norm(s_dir)), cutoff=float(li.spot_cutoff),
                             exponent=float(li.spot_exponent))
            if (k1, k2) != (0.0, 1.0):
                notes.append(f"light {k}: OpenGL attenuation 1/({k0:g}+{k1:g}d+{k2:g}d²) becomes the "
                             f"physical 1/d², equal at D0 = {D0:.4g}")
        if li.specular[:3] != li.diffuse[:3]:
            notes.append(f"light {k}: specular colour {_rgb(li.specular)} differs from the diffuse "
                         f"{_rgb(li.diffuse)}; one physical emitter has the diffuse colour")
        env += np.array(li.ambient[:3]) * att
        lights.append(entry)
    materials = []
    for s in surfs:
        obj = scene.objects[s.index]
        if not obj.lit:
            continue
        m = obj.material
        d, sp, factor = clamp_energy(m.diffuse[:3], m.specular[:3])
        entry = {"object": s.index, "diffuse": _rgb(d), "specular": _rgb(sp), "shininess": float(m.shininess),
                 "lobe": scene.options.specular, "energy_factor": float(factor),
                 "emission": _rgb(m.emission)}
        materials.append(entry)
        if scene.options.specular == "blinn" and any(sp):
            notes.append(f"object {s.index}: the (s+8)/(8π) Blinn lobe is normalised only approximately: "
                         "near normal incidence it reflects up to 7.5 % more than it receives "
                         "(at s ≈ 9; 1.8 % at s = 100)")
        if factor > 1.0:
            notes.append(f"object {s.index}: diffuse + specular exceeds 1 (by a factor {factor:.4g}); "
                         "both scaled down to conserve energy")
        if m.ambient[:3] != m.diffuse[:3] and any(env > 0):
            notes.append(f"object {s.index}: ambient reflectance {_rgb(m.ambient)} differs from the diffuse; "
                         "ambient light is reflected with the diffuse reflectance")
        if scene.light_model.two_side and obj.back is not None and obj.back != obj.material:
            notes.append(f"object {s.index}: a separate back material is not modelled; both sides use the front")
    integrator, why = _integrator_choice(scene, surfs)
    return {
        "centre": _rgb(centre),
        "lights": lights,
        "environment": _rgb(env),
        "materials": materials,
        "integrator": integrator,
        "why": why,
        "two_sided": bool(scene.light_model.two_side),
        "unlit": [s.index for s in surfs if not scene.objects[s.index].lit],
        "tessellation": [{"object": s.index, "segments": list(s.segments), "sagitta": s.sagitta,
                          "sagitta_px": s.sagitta_px} for s in surfs if s.proxy is not None and s.kind in
                         ("sphere", "torus")],
        "approximations": notes,
    }


def _spectrum(v):
    return {"type": "rgb", "value": [float(x) for x in v]}


def _light_emitter(li: dict):
    if li["type"] == "directional":
        if not any(li["irradiance"]):
            return None
        return {"type": "directional", "direction": li["direction"], "irradiance": _spectrum(li["irradiance"])}
    if not any(li["intensity"]):
        return None
    if li["type"] == "point":
        return {"type": "point", "position": li["position"], "intensity": _spectrum(li["intensity"])}
    return {"type": "glspot", "position": li["position"], "direction": li["direction"],
            "cutoff": li["cutoff"], "exponent": li["exponent"], "intensity": li["intensity"]}


def material_bsdf(material: dict, two_sided: bool) -> dict:
    """The Mitsuba BSDF of one mapped material (an entry of ``mapping["materials"]``).

    Mitsuba's built-in ``diffuse`` where the material has no specular lobe (ρs = 0: then
    ``glphong`` is exactly the Lambertian ρd/π, and the built-in is the same BSDF with
    fewer instructions and a zero-variance cosine sampling weight ρd), wrapped in
    ``twosided`` for two-sided lighting as ``glphong``'s ``two_sided`` does; ``glphong``
    otherwise.
    """
    if not any(material["specular"]):
        bsdf = {"type": "diffuse", "reflectance": _spectrum(material["diffuse"])}
        return {"type": "twosided", "bsdf": bsdf} if two_sided else bsdf
    return {"type": "glphong", "diffuse": material["diffuse"], "specular": material["specular"],
            "shininess": material["shininess"], "lobe": material["lobe"], "two_sided": two_sided}


@dataclass(eq=False)
class Components:
    """One Mitsuba scene (eye space) holding every emitter, rendered one emitter group at a
    time: each light alone, then the environment with the emissive objects.

    Light transport is linear in the emitters, so the sum of the components is the whole
    scene; rendering them apart removes the noise of choosing an emitter per path, and
    leaves a delta light under ``direct`` noiseless. :meth:`select` makes one group the
    scene's only emitters: Mitsuba's emitter sampling weights pick its emitters alone
    (one-hot), and the radiance of the environment and of the area emitters is 0 outside
    their group. So all components share one acceleration structure (built once) and,
    since only opaque parameters change between them, one compiled kernel.
    """

    scene: object
    labels: list
    settings: list          # per component: {scene parameter: value}
    params: object = None

    def __len__(self):
        return len(self.labels)

    def select(self, k: int) -> None:
        """Make component ``k`` the scene's light (no-op when there is one component)."""
        if len(self.labels) < 2:
            return
        for key, value in self.settings[k].items():
            self.params[key] = value
        self.params.update()


def components(scene: Scene, surfs: list[Surface], mapping: dict) -> Components:
    """The scene's emitter groups in one Mitsuba scene (:class:`Components`)."""
    mats = {m["object"]: m for m in mapping["materials"]}
    shapes, glowing = {}, []
    for s in surfs:
        if s.index not in mats:
            continue
        m = mats[s.index]
        bsdf = mi.load_dict(material_bsdf(m, mapping["two_sided"]))
        emitter = None
        if any(x != 0.0 for x in m["emission"]):
            emitter = mi.load_dict({"type": "area", "radiance": _spectrum(m["emission"])})
            glowing.append(f"object{s.index}")
        shapes[f"object{s.index}"] = mitsuba_shape(s, bsdf=bsdf, emitter=emitter)
    lights = {}
    for li in mapping["lights"]:
        emitter = _light_emitter(li)
        if emitter is not None:
            lights[f"light{li['index']}"] = emitter
    emitters = dict(lights)
    ambient = any(mapping["environment"])
    if ambient:
        # Reached by BSDF sampling alone (sampling weight 0): for a uniform environment the
        # BSDF's importance sampling is near perfect, while light sampling (uniform on the
        # sphere) wastes half its samples below the horizon and is noisy on glossy lobes.
        emitters["environment"] = {"type": "constant", "radiance": _spectrum(mapping["environment"]),
                                   "sampling_weight": 0.0}
        if not glowing:
            # Mitsuba's emitter sampling needs a positive weight; a black light contributes nothing.
            emitters["black"] = {"type": "point", "position": [0.0, 0.0, 0.0], "intensity": _spectrum([0, 0, 0]),
                                 "sampling_weight": 0.0}
    labels, groups = [f"light {name[5:]}" for name in lights], [[name] for name in lights]
    if glowing or ambient:
        labels.append("ambient and emission")
        groups.append(glowing or ["black"])
    if not labels:
        return Components(None, [], [])
    mscene = mi.load_dict({"type": "scene", **shapes, **emitters})
    params = mi.traverse(mscene)
    radiance = (["environment.radiance.value"] if ambient else []) + [f"{g}.emitter.radiance.value" for g in glowing]
    on = {key: type(params[key])(params[key]) for key in radiance}
    off = {key: dr.zeros(type(v), dr.width(v)) for key, v in on.items()}
    weighted = list(lights) + (["black"] if ambient and not glowing else []) + glowing
    settings = []
    for label, group in zip(labels, groups):
        emitting = label == "ambient and emission"
        weights = {f"{e}.emitter.sampling_weight" if e in glowing else f"{e}.sampling_weight": float(e in group)
                   for e in weighted}
        settings.append(weights | (on if emitting else off))
    comps = Components(mscene, labels, settings, params)
    if len(labels) > 1:
        for key in settings[0]:
            if key not in params:
                raise RuntimeError(f"physical tier: Mitsuba scene parameter {key!r} not found")
    return comps


def make_integrator(mapping: dict):
    if mapping["integrator"] == "path":
        return mi.load_dict({"type": "path", "max_depth": -1, "hide_emitters": False})
    return mi.load_dict({"type": "direct", "hide_emitters": False})


@dataclass(eq=False)
class PhysicalResult:
    """Per-sample mean radiance and variance of the mean (numpy (N, 3) float64), the
    (H, W) pixels with a traced (lit) sample, paths per sample ray of each component,
    and whether the spp cap stopped the render."""

    mean: np.ndarray
    variance: np.ndarray
    lit_pixels: np.ndarray
    spp: dict
    capped: bool
    seconds: float
    history: list


def pixel_stderr(variance: np.ndarray, hits: Hits) -> np.ndarray:
    """(H, W) standard error of each pixel's box-filtered mean (largest channel)."""
    k2 = hits.samples ** 2
    v = variance.reshape(hits.height, hits.width, k2, 3).sum(axis=2) / (k2 * k2)
    return np.sqrt(v.max(axis=2))


def stderr_summary(px: np.ndarray, quantile: float | None = None) -> float:
    """One number for per-pixel standard errors ``px``: their RMS (the noise an RMSE
    over those pixels carries), or their ``quantile`` (a stricter, per-pixel bound)."""
    if px.size == 0:
        return 0.0
    return float(np.sqrt(np.mean(px * px))) if quantile is None else float(np.quantile(px, quantile))


PILOT_SPP = 16
"""Paths per ray of every component's first round under a standard-error target: enough
to see whether the component is deterministic and to estimate its variance."""

MAX_GROWTH = 8
"""Largest factor by which one round multiplies a component's paths (a variance estimated
from few paths may be low: the next round corrects it, rather than overshooting)."""

_Float64, _Array3f64 = jit.Float64, jit.Array3f64


def _divide(v, n: int):
    """``v / n`` per channel, correctly rounded (as numpy divides). Dr.Jit turns a division
    by a literal, or of a 3-vector by one number, into a multiplication by its reciprocal,
    which rounds differently; a channel divided by an opaque number is a true division."""
    d = dr.opaque(_Float64, n)
    return _Array3f64(v.x / d, v.y / d, v.z / d)


class _Estimate:
    """Running float64 sums of one component's radiance per traced ray, on the device.

    ``total`` and ``total_sq`` (Σx, Σx², float64) and the range ``lo``/``hi`` (float32)
    of every ray's paths; a batch of ``m`` consecutive paths per ray is folded in by
    :func:`drjit.block_reduce` in evaluated mode: a sum in path order, deterministic (no
    atomics). Σx of float32 radiance is exact in float64 (so equal to numpy's) unless a
    ray's paths span more than 2²⁹ in magnitude; Σx² rounds, in another order than
    numpy's unrolled sum (a relative 1e-13 in the variance). The range is kept until it
    shows the component is not deterministic.
    """

    def __init__(self, label: str, rays: int):
        self.label = label
        self.n = 0
        self.total = dr.zeros(_Array3f64, rays)
        self.total_sq = dr.zeros(_Array3f64, rays)
        self.lo = dr.full(mi.Color3f, math.inf, rays)
        self.hi = dr.full(mi.Color3f, -math.inf, rays)
        self._deterministic = None     # unknown until the first paths are in
        self.rate = None               # seconds per path per ray in its latest round
        self.share = 0.0               # its part of the mean-square measure (set by measure())
        self.a = 0.0                   # share · n: its part at one path per ray

    def add(self, L, m: int) -> None:
        """Fold in radiance ``L`` (``mi.Color3f``, ``m`` consecutive paths per ray)."""
        dr.eval(L)
        x = _Array3f64(L)
        self.total += dr.block_reduce(dr.ReduceOp.Add, x, m, mode="evaluated")
        self.total_sq += dr.block_reduce(dr.ReduceOp.Add, x * x, m, mode="evaluated")
        if self._deterministic is not False:
            self.lo = dr.minimum(self.lo, dr.block_reduce(dr.ReduceOp.Min, L, m))
            self.hi = dr.maximum(self.hi, dr.block_reduce(dr.ReduceOp.Max, L, m))
            dr.eval(self.lo, self.hi)
            self._deterministic = None
        dr.eval(self.total, self.total_sq)
        self.n += m

    @property
    def deterministic(self) -> bool:
        """Every path of every ray gave the same value to float32 rounding: delta lights
        under ``direct``, or a Lambertian surface under a uniform environment, whose
        cosine sampling is a zero-variance estimator."""
        if self.n < 2:
            return False
        if self._deterministic is None:
            lo, hi = self.lo, self.hi
            same = (hi - lo) <= FLOAT_FLOOR * dr.maximum(-lo, hi)
            self._deterministic = bool(dr.all(same.x & same.y & same.z, axis=None)[0])
            if not self._deterministic:
                self.lo = self.hi = None      # it stays so: no need to keep the range
        return self._deterministic

    @property
    def mean(self):
        return _divide(self.total, max(self.n, 1))

    @property
    def variance(self):
        """Variance of the mean (``Array3f64``): the unbiased sample variance / n, at least
        the float32 rounding floor (FLOAT_FLOOR·|mean|)², so that a zero-variance estimator
        does not claim more precision than its arithmetic has."""
        m = self.mean
        floor = dr.square(FLOAT_FLOOR * m)
        if self.deterministic or self.n < 2:
            return floor
        sample_var = _divide(dr.maximum(_divide(self.total_sq, self.n) - m * m, 0.0), self.n - 1)
        return dr.maximum(sample_var, floor)


class _PixelError:
    """The stopping measure on the device: per-pixel standard error of the box-filtered
    mean (largest channel), over the lit pixels, summarised by its RMS or a quantile."""

    def __init__(self, hits: Hits, traced: np.ndarray, lit_px: np.ndarray, quantile: float | None):
        self.n_rays, self.k2 = len(hits.valid), hits.samples ** 2
        self.traced = to_jit(jit.UInt32, traced)
        self.lit = to_jit(jit.UInt32, np.flatnonzero(lit_px.ravel()))
        self.quantile = quantile

    def pixel_variance(self, variance):
        """(lit pixels,) float64: the largest channel of each lit pixel's variance."""
        full = dr.zeros(_Array3f64, self.n_rays)
        dr.scatter(full, variance, self.traced)
        v = dr.block_reduce(dr.ReduceOp.Add, full, self.k2) / (self.k2 * self.k2) if self.k2 > 1 else full
        return dr.gather(_Float64, dr.maximum(dr.maximum(v.x, v.y), v.z), self.lit)

    def summary(self, pixel_variance) -> float:
        if dr.width(self.lit) == 0:
            return 0.0
        if self.quantile is None:
            return math.sqrt(dr.mean(pixel_variance, axis=None)[0])
        return float(np.quantile(np.sqrt(np.array(pixel_variance)), self.quantile))


def _plan(estimates: list, free: list, target_ms: float, min_spp: int, max_spp: int) -> dict:
    """Paths per ray of each free component so that the modelled mean-square error
    Σ a_c / n_c reaches ``target_ms`` at the least time Σ n_c·t_c.

    a_c is the component's share of the measure at one path per ray (its variance term
    times its paths), t_c its seconds per path per ray. The optimum is
    n_c ∝ √(a_c / t_c) (a Lagrange multiplier); components that the optimum would give
    fewer paths than they have (or than ``min_spp``) keep their count, those beyond
    ``max_spp`` stop there, and the rest are solved again without them.
    """
    plan = {e.label: e.n for e in estimates}
    fixed_ms = sum(e.share for e in estimates if e not in free)
    free = list(free)
    while free:
        budget = target_ms - fixed_ms
        if budget <= 0:
            for e in free:
                plan[e.label] = max_spp
            break
        scale = sum(math.sqrt(e.a * e.t) for e in free) / budget
        want = {e.label: math.sqrt(e.a / e.t) * scale for e in free}
        low = [e for e in free if want[e.label] < max(e.n, min_spp)]
        high = [e for e in free if want[e.label] > max_spp]
        if not low and not high:
            for e in free:
                plan[e.label] = int(math.ceil(want[e.label]))
            break
        for e in low:
            plan[e.label] = max(e.n, min_spp)
        for e in high:
            plan[e.label] = max_spp
        for e in low + high:
            fixed_ms += e.a / plan[e.label]
            free.remove(e)
    return plan


def render_physical(scene: Scene, surfs: list[Surface], hits: Hits, mapping: dict, *,
                    spp: int | None = None, stderr: float | None = None, seed: int = 0,
                    max_spp: int = 1024, min_spp: int = 16, quantile: float | None = None,
                    progress: bool | None = None) -> PhysicalResult:
    """Trace paths along the exact tier's rays until a fixed ``spp`` or a standard error.

    Each emitter group (:func:`components`) is estimated on its own, its moments kept
    per ray in float64 on the device; the images come to the host once, at the end.

    With ``spp``, every component gets exactly ``spp`` paths per ray. With ``stderr``,
    rendering goes in rounds. The first gives every component :data:`PILOT_SPP` paths
    (or ``min_spp`` if fewer); a deterministic component stops there. Then, from the
    measured variance and seconds of each component, :func:`_plan` gives each the paths
    that reach the target at the least time (at least ``min_spp``, at most ``max_spp``,
    at most :data:`MAX_GROWTH` times its count per round); a component that has reached
    its share of the error budget stops. Rounds go on until the standard error over the
    lit pixels (:func:`stderr_summary`: the RMS, or a ``quantile`` if given) is at most
    ``stderr``, or every component is deterministic or at ``max_spp`` (``capped``).
    Each launch has its own seed. A ray's variance comes from its own paths; a pixel's is
    the sum over its k² rays divided by k⁴, and the components' variances add.
    """
    from tqdm.auto import tqdm

    t0 = time.perf_counter()
    n_rays = len(hits.valid)
    lit_obj = np.array([o.lit for o in scene.objects] + [False])
    is_traced = hits.valid & lit_obj[np.where(hits.valid, hits.object, -1)]
    traced = np.flatnonzero(is_traced)
    lit_px = is_traced.reshape(hits.height, hits.width, -1).any(axis=2)
    adaptive = spp is None and stderr is not None
    target = spp if spp is not None else max_spp
    comps = components(scene, surfs, mapping) if len(traced) else Components(None, [], [])
    estimates = [_Estimate(label, len(traced)) for label in comps.labels]
    history = []
    mean_t = var_t = None

    if estimates:
        integrator = make_integrator(mapping)
        error = _PixelError(hits, traced, lit_px, quantile)
        o_j, d_j, tmax = unit_rays(scene.camera, hits.samples)
        idx_j = to_jit(jit.UInt32, traced)
        o_t, d_t = dr.gather(mi.Point3f, o_j, idx_j), dr.gather(mi.Vector3f, d_j, idx_j)
        tmax_t = dr.gather(mi.Float, tmax, idx_j)
        dr.eval(o_t, d_t, tmax_t)
        sampler = mi.load_dict({"type": "independent"})
        launch = 0
        bar = tqdm(total=target, unit="spp", desc=f"physical reference ({mapping['integrator']}, "
                   f"{len(estimates)} component{'s' if len(estimates) > 1 else ''})",
                   disable=None if progress is None else not progress, leave=False)

        def render(k: int, e: _Estimate, paths: int) -> None:
            """``paths`` more paths per ray of component k, in launches of at most
            LANES_PER_BATCH lanes; ``m`` (opaque) and the seed change, the kernel does not."""
            nonlocal launch
            comps.select(k)
            done = 0
            t = time.perf_counter()
            while done < paths:
                m = max(1, min(paths - done, LANES_PER_BATCH // len(traced)))
                lanes = len(traced) * m
                sampler.seed((seed * 0x9E3779B1 + launch) & 0xFFFFFFFF, lanes)
                launch += 1
                ray_idx = dr.arange(jit.UInt32, lanes) // dr.opaque(jit.UInt32, m)
                ray = mi.RayDifferential3f(mi.Ray3f(dr.gather(mi.Point3f, o_t, ray_idx),
                                                    dr.gather(mi.Vector3f, d_t, ray_idx),
                                                    dr.gather(mi.Float, tmax_t, ray_idx)))
                L, _valid, _aov = integrator.sample(comps.scene, sampler, ray, None, True)
                e.add(L, m)
                done += m
            e.rate = (time.perf_counter() - t) / paths
            bar.update(max(est.n for est in estimates) - bar.n)

        def measure() -> float:
            per = [error.pixel_variance(e.variance) for e in estimates]
            total = per[0]
            for v in per[1:]:
                total = total + v
            reached = error.summary(total)
            # Each component's share of the mean-square measure, and its value at one path.
            ms_alone = [dr.mean(v, axis=None)[0] if dr.width(v) else 0.0 for v in per]
            ratio = (reached * reached) / max(sum(ms_alone), 1e-300)
            for e, ms in zip(estimates, ms_alone):
                e.share = ms * ratio
                e.a = e.share * e.n
            history.append({"spp": {e.label: e.n for e in estimates}, "stderr": reached,
                            "seconds": time.perf_counter() - t0})
            bar.set_postfix(stderr=f"{reached:.2g}")
            return reached

        try:
            if not adaptive:
                for k, e in enumerate(estimates):
                    render(k, e, target)
                measure()
            else:
                pilot = min(PILOT_SPP, min_spp)
                for k, e in enumerate(estimates):
                    render(k, e, pilot)
                first = True
                while True:
                    reached = measure()
                    free = [e for e in estimates if not e.deterministic and e.n < target]
                    if not free or (reached <= stderr and all(e.n >= min_spp for e in free)):
                        break
                    # Seconds per path: each component's own from its latest round, except
                    # after the pilot, whose first launch also compiled the kernel: equal.
                    for e in free:
                        e.t = float(np.median([f.rate for f in free])) if first else e.rate
                    first = False
                    plan = (_plan(estimates, free, stderr * stderr, min_spp, target) if reached > stderr
                            else {e.label: e.n for e in estimates})
                    more = {}
                    for e in free:
                        want = max(plan[e.label], min_spp)
                        more[e.label] = min(want, max(MAX_GROWTH * e.n, min_spp), target) - e.n
                    if reached > stderr and not any(v > 0 for v in more.values()):
                        # The model says the target is met but the measure says not (the
                        # variance estimate is noisy): a quarter more paths for each.
                        more = {e.label: min(target, max(e.n + 1, e.n * 5 // 4)) - e.n for e in free}
                    for k, e in enumerate(estimates):
                        if more.get(e.label, 0) > 0:
                            render(k, e, more[e.label])
        finally:
            bar.close()
        mean_t, var_t = estimates[0].mean, estimates[0].variance
        for e in estimates[1:]:
            mean_t, var_t = mean_t + e.mean, var_t + e.variance
    capped = adaptive and bool(history) and history[-1]["stderr"] > stderr
    mean_all = np.zeros((n_rays, 3))
    var_all = np.zeros((n_rays, 3))
    if mean_t is not None:
        # The images come to the host once, here.
        mean_all[traced] = np.array(mean_t).T
        var_all[traced] = np.array(var_t).T
    # Unlit objects show their colour (clamped as OpenGL does), uncovered samples are 0.
    unlit = hits.valid & ~is_traced
    if unlit.any():
        colours = np.array([o.color[:3] for o in scene.objects], dtype=np.float64)
        c = colours[hits.object[unlit]]
        mean_all[unlit] = np.clip(c, 0.0, 1.0) if scene.options.clamp else c
    return PhysicalResult(mean_all, var_all, lit_px, {e.label: e.n for e in estimates}, capped,
                          time.perf_counter() - t0, history)
