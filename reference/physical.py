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


def components(scene: Scene, surfs: list[Surface], mapping: dict) -> list[tuple[str, object]]:
    """One Mitsuba scene (eye space) per emitter group: each light alone, then the
    environment with the emissive objects. Light transport is linear in the emitters, so
    the sum of the components is the whole scene; rendering them apart removes the noise
    of choosing an emitter per path, and leaves a delta light under ``direct`` noiseless.
    The shapes (and their acceleration structures' inputs) are shared between components.
    """
    mats = {m["object"]: m for m in mapping["materials"]}
    plain, glowing = {}, {}
    for s in surfs:
        if s.index not in mats:
            continue
        m = mats[s.index]
        bsdf = mi.load_dict({"type": "glphong", "diffuse": m["diffuse"], "specular": m["specular"],
                             "shininess": m["shininess"], "lobe": m["lobe"], "two_sided": mapping["two_sided"]})
        plain[f"object{s.index}"] = mitsuba_shape(s, bsdf=bsdf)
        if any(x != 0.0 for x in m["emission"]):
            emitter = mi.load_dict({"type": "area", "radiance": _spectrum(m["emission"])})
            glowing[f"object{s.index}"] = mitsuba_shape(s, bsdf=bsdf, emitter=emitter)
    out = []
    for li in mapping["lights"]:
        emitter = _light_emitter(li)
        if emitter is not None:
            out.append((f"light {li['index']}", mi.load_dict({"type": "scene", **plain, "light": emitter})))
    ambient = {**plain, **glowing}
    if any(mapping["environment"]):
        # Reached by BSDF sampling alone: for a uniform environment the BSDF's importance
        # sampling is near perfect, while light sampling (uniform on the sphere) wastes half
        # its samples below the horizon and is noisy on glossy lobes.
        ambient["environment"] = {"type": "constant", "radiance": _spectrum(mapping["environment"]),
                                  "sampling_weight": 0.0}
        if not glowing:
            # Mitsuba needs some emitter to sample; a black one contributes nothing.
            ambient["black"] = {"type": "point", "position": [0.0, 0.0, 0.0], "intensity": _spectrum([0, 0, 0])}
    if glowing or any(mapping["environment"]):
        out.append(("ambient and emission", mi.load_dict({"type": "scene", **ambient})))
    return out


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


class _Estimate:
    """Running sums of one component's radiance per traced ray (float64)."""

    def __init__(self, label: str, mscene, rays: int):
        self.label, self.scene = label, mscene
        self.n = 0
        self.total = np.zeros((rays, 3))
        self.total_sq = np.zeros((rays, 3))
        self.lo = np.full((rays, 3), np.inf)
        self.hi = np.full((rays, 3), -np.inf)

    def add(self, x: np.ndarray) -> None:   # x: (rays, m, 3)
        self.total += x.sum(axis=1)
        self.total_sq += (x * x).sum(axis=1)
        self.lo = np.minimum(self.lo, x.min(axis=1))
        self.hi = np.maximum(self.hi, x.max(axis=1))
        self.n += x.shape[1]

    @property
    def deterministic(self) -> bool:
        """Every path of every ray gave the same value to float32 rounding: delta lights
        under ``direct``, or a Lambertian surface under a uniform environment, whose
        cosine sampling is a zero-variance estimator."""
        return self.n > 1 and bool(np.all(self.hi - self.lo <= FLOAT_FLOOR * np.maximum(-self.lo, self.hi)))

    @property
    def mean(self) -> np.ndarray:
        return self.total / max(self.n, 1)

    @property
    def variance(self) -> np.ndarray:
        """Variance of the mean: the unbiased sample variance / n, at least the float32
        rounding floor (FLOAT_FLOOR·|mean|)², so that a zero-variance estimator does not
        claim more precision than its arithmetic has."""
        m = self.mean
        floor = (FLOAT_FLOOR * m) ** 2
        if self.deterministic or self.n < 2:
            return floor
        return np.maximum(np.maximum(self.total_sq / self.n - m * m, 0.0) / (self.n - 1), floor)


def render_physical(scene: Scene, surfs: list[Surface], hits: Hits, mapping: dict, *,
                    spp: int | None = None, stderr: float | None = None, seed: int = 0,
                    max_spp: int = 1024, min_spp: int = 16, quantile: float | None = None,
                    progress: bool | None = None) -> PhysicalResult:
    """Trace paths along the exact tier's rays until a fixed ``spp`` or a standard error.

    Each emitter group (:func:`components`) is estimated on its own. With ``stderr``,
    rendering goes in rounds: every component that is still noisy doubles its paths
    (each launch with its own seed), until the standard error over the lit pixels is at
    most ``stderr`` (:func:`stderr_summary`: the RMS, or a ``quantile`` if given), or ``max_spp`` is reached
    (``capped``). A ray's variance comes from its own paths; a pixel's is the sum over
    its k² rays divided by k⁴, and the components' variances add.
    """
    from tqdm.auto import tqdm

    t0 = time.perf_counter()
    comps = components(scene, surfs, mapping)
    integrator = make_integrator(mapping)
    n_rays = len(hits.valid)
    lit_obj = np.array([o.lit for o in scene.objects] + [False])
    is_traced = hits.valid & lit_obj[np.where(hits.valid, hits.object, -1)]
    traced = np.flatnonzero(is_traced)
    lit_px = is_traced.reshape(hits.height, hits.width, -1).any(axis=2)
    adaptive = spp is None and stderr is not None
    target = spp if spp is not None else max_spp
    estimates = [_Estimate(label, ms, len(traced)) for label, ms in comps] if len(traced) else []
    history = []

    def combined_variance():
        full = np.zeros((n_rays, 3))
        for e in estimates:
            full[traced] += e.variance
        return full

    if estimates:
        o_j, d_j, tmax = unit_rays(scene.camera, hits.samples)
        idx_j = to_jit(jit.UInt32, traced)
        o_t, d_t = dr.gather(mi.Point3f, o_j, idx_j), dr.gather(mi.Vector3f, d_j, idx_j)
        tmax_t = dr.gather(mi.Float, tmax, idx_j)
        sampler = mi.load_dict({"type": "independent"})
        launch = 0
        bar = tqdm(total=target, unit="spp", desc=f"physical reference ({mapping['integrator']}, "
                   f"{len(estimates)} component{'s' if len(estimates) > 1 else ''})",
                   disable=None if progress is None else not progress, leave=False)
        try:
            active = list(estimates)
            while active:
                for e in active:
                    # Adaptive: the component's total doubles every round.
                    want = min(target - e.n, max(min_spp, e.n) if adaptive else target - e.n)
                    done = 0
                    while done < want:
                        m = max(1, min(want - done, LANES_PER_BATCH // len(traced)))
                        lanes = len(traced) * m
                        sampler.seed((seed * 0x9E3779B1 + launch) & 0xFFFFFFFF, lanes)
                        launch += 1
                        ray_idx = dr.arange(jit.UInt32, lanes) // m
                        ray = mi.RayDifferential3f(mi.Ray3f(dr.gather(mi.Point3f, o_t, ray_idx),
                                                            dr.gather(mi.Vector3f, d_t, ray_idx),
                                                            dr.gather(mi.Float, tmax_t, ray_idx)))
                        L, _valid, _aov = integrator.sample(e.scene, sampler, ray, None, True)
                        x = np.array(dr.ravel(L), dtype=np.float64)   # one interleaved transfer
                        e.add(x.reshape(len(traced), m, 3))
                        done += m
                    bar.update(max(est.n for est in estimates) - bar.n)
                reached = stderr_summary(pixel_stderr(combined_variance(), hits)[lit_px], quantile)
                history.append({"spp": {e.label: e.n for e in estimates}, "stderr": reached,
                                "seconds": time.perf_counter() - t0})
                bar.set_postfix(stderr=f"{reached:.2g}")
                if not adaptive or reached <= stderr:
                    break
                active = [e for e in estimates if not e.deterministic and e.n < target]
        finally:
            bar.close()
    capped = adaptive and bool(history) and history[-1]["stderr"] > stderr
    mean_all = np.zeros((n_rays, 3))
    for e in estimates:
        mean_all[traced] += e.mean
    var_all = combined_variance()
    # Unlit objects show their colour (clamped as OpenGL does), uncovered samples are 0.
    unlit = hits.valid & ~is_traced
    if unlit.any():
        colours = np.array([o.color[:3] for o in scene.objects], dtype=np.float64)
        c = colours[hits.object[unlit]]
        mean_all[unlit] = np.clip(c, 0.0, 1.0) if scene.options.clamp else c
    return PhysicalResult(mean_all, var_all, lit_px, {e.label: e.n for e in estimates}, capped,
                          time.perf_counter() - t0, history)
