"""The renders of the model-error chain: every model between OpenGL's and the physical tier's.

:mod:`reference.decomposition` changes OpenGL's model into the physical tier's one effect at
a time. The models it needs are sums of a few ingredients, each computed here once per
sample ray, on one set of first hits (the physical tier's Mitsuba scene) and one set of
paths:

- the exact tier's evaluation of GL's equations (float64, true surfaces), clamped as GL
  clamps and not, and GL's ambient term a_m·(a_global + Σ att_i·spot_i·a_i) alone;
- the emission seen at the first hits (Mitsuba);
- the delta lights' direct light for each (lobe, falloff, visibility): lobe ``"gl"``
  (OpenGL's diffuse and specular terms, :class:`~reference.plugins.glterms.GLTermsBSDF`, the
  diffuse term lit with the lights' diffuse colours, the specular with their specular
  colours) or ``"physical"`` (the mapped BSDF, one colour); falloff ``"gl"`` (GL's
  attenuation, ``glspot``'s ``attenuation``; a directional light's constant spot factor) or
  ``"physical"`` (the mapping's emitters); with or without shadow rays
  (:meth:`~reference.plugins.glpath.GLPathIntegrator.first_lights`);
- the paths' random part, three ways from each path
  (:meth:`~reference.plugins.glpath.GLPathIntegrator.sample_beyond_split`): ``unoccluded``
  (environment and area emitters, no visibility), ``direct`` (with visibility, one bounce)
  and ``full`` (every bounce); with ``material="fitted"`` also ``fitted``, the full path in
  the scene with the fitted microfacet BSDFs, from the same random numbers (the sampler
  cloned at each path's start);
- for each path quantity, and for the differences of the ones the chain subtracts, the
  variance of its mean: from the per-path values, so a difference of two renders that share
  paths carries the noise of the difference, not the sum of the two noises.

Radiance is linear RGB; rays are the exact tier's sample rays (eye space); the arrays are
per sample ray, (N, 3) float64, 0 where the ray meets nothing or an unlit object (whose
colour the decomposition composites).
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass, field

import numpy as np

from localmodel import Scene
from localmodel._platform import dr, jit, mi, to_jit

from .exact import Hits, shade_exact, unit_rays
from .physical import (FLOAT_FLOOR, PATHS_PER_LAUNCH, PILOT_SPP, material_bsdf, mitsuba_scene, more_paths,
                       physical_mapping, stderr_summary)
from .plugins.glspot import gl_spot_profile
from .surfaces import Surface, mitsuba_shape

__all__ = ["ChainRender", "render_chain", "LOBES", "FALLOFFS", "PATH_QUANTITIES", "PATH_DIFFERENCES"]

LOBES = ("gl", "physical")
FALLOFFS = ("gl", "physical")

PATH_QUANTITIES = ("unoccluded", "direct", "full")
"""The paths' random parts (:meth:`~reference.plugins.glpath.GLPathIntegrator.sample_beyond_split`);
``fitted`` joins them with ``material="fitted"``."""

PATH_DIFFERENCES = (("direct", "unoccluded"), ("full", "direct"))
"""The differences of path quantities whose per-path variance is kept (the chain's
shadows and interreflection parts); ``("fitted", "full")`` with ``material="fitted"``."""

_Array3f64 = jit.Array3f64


@dataclass(eq=False)
class ChainRender:
    """The chain's ingredients per sample ray, numpy (N, 3) float64 linear RGB (see the
    module notes).

    ``exact`` and ``exact_unclamped`` (GL's colour, float64), ``gl_ambient`` (GL's ambient
    term, float64), ``emission`` (Mitsuba), ``lights[(lobe, falloff, visible)]``,
    ``paths[q]`` (mean of path quantity q), ``variance[q]`` and ``variance[(a, b)]`` (of the
    mean of q, and of a − b, per channel), ``fitted_emission`` and ``fitted_lights`` (the
    fitted scene's, with visibility) or None; ``traced`` (N,) the rays lit here,
    ``unlit`` (N,) those meeting an unlit object; ``spp`` paths per ray, ``seconds``,
    ``history`` (per round: spp, standard error reached, seconds), ``capped``, and the
    ``mapping`` (and ``mapping_fitted``) of the physical tier.
    """

    exact: np.ndarray
    exact_unclamped: np.ndarray
    gl_ambient: np.ndarray
    emission: np.ndarray
    lights: dict
    paths: dict
    variance: dict
    traced: np.ndarray
    unlit: np.ndarray
    spp: int
    seconds: float
    history: list
    capped: bool
    mapping: dict
    mapping_fitted: dict | None = None
    fitted_emission: np.ndarray | None = None
    fitted_lights: np.ndarray | None = None
    timings: dict = field(default_factory=dict)


# --------------------------------------------------------------------------------------
# GL's side: scenes for the exact tier's evaluation, emitters, BSDFs
# --------------------------------------------------------------------------------------

_BLACK = (0.0, 0.0, 0.0, 1.0)


def unclamped(scene: Scene) -> Scene:
    """The scene with GL's colour clamp off (``options.clamp = False``)."""
    return dataclasses.replace(scene, options=dataclasses.replace(scene.options, clamp=False))


def ambient_only(scene: Scene) -> Scene:
    """The scene with its lights' diffuse and specular colours and its materials' emission
    black and no clamp: GL's lighting is then its ambient term alone."""
    lights = tuple(dataclasses.replace(li, diffuse=_BLACK, specular=_BLACK) for li in scene.lights)

    def dark(m):
        return None if m is None else dataclasses.replace(m, emission=_BLACK)

    objects = tuple(dataclasses.replace(o, material=dark(o.material), back=dark(o.back)) for o in scene.objects)
    return dataclasses.replace(unclamped(scene), lights=lights, objects=objects)


def _spectrum(v):
    return {"type": "rgb", "value": [float(x) for x in v]}


def light_emitters(scene: Scene, mapping: dict, colour: str, falloff: str, mscene) -> list:
    """The delta emitters of every light (those of non-zero ``colour``), standalone objects
    for :meth:`~reference.plugins.glpath.GLPathIntegrator.first_lights`, radiant intensity
    (or irradiance) π × the light's ``colour`` ("diffuse" or "specular", linear RGB):

    - falloff ``"gl"``: a positional light is ``glspot`` with OpenGL's ``attenuation``
      (cutoff 180 without a cone), a directional one Mitsuba's ``directional`` times GL's
      spot factor, constant for a directional light (Mesa applies it; the physical tier does
      not);
    - falloff ``"physical"``: the mapping's emitters (1/d² calibrated at D0, the spot's
      profile), in the light's ``colour``.

    Directional emitters get ``set_scene(mscene)`` (their shadow rays need its bounds).
    """
    view = scene.camera.view
    out = []
    for li, entry in zip(scene.lights, mapping["lights"]):
        c = np.asarray(getattr(li, colour)[:3], dtype=np.float64)
        if not np.any(c):
            continue
        if entry["type"] == "directional":
            scale = 1.0
            if falloff == "gl" and li.is_spot:
                p = li.eye_position(view)[:3]
                s = li.eye_spot_direction(view)
                scale = float(gl_spot_profile(np.dot(-p / np.linalg.norm(p), s / np.linalg.norm(s)),
                                              li.spot_cutoff, li.spot_exponent))
            if scale == 0.0:
                continue
            em = mi.load_dict({"type": "directional", "direction": entry["direction"],
                               "irradiance": _spectrum(math.pi * c * scale)})
            em.set_scene(mscene)
        elif falloff == "gl":
            spot = {"direction": entry["direction"], "cutoff": entry["cutoff"], "exponent": entry["exponent"]} \
                if li.is_spot else {"cutoff": 180.0}
            em = mi.load_dict({"type": "glspot", "position": entry["position"], "intensity": list(math.pi * c),
                               "attenuation": [float(k) for k in li.attenuation[:3]], **spot})
        else:
            intensity = math.pi * c * entry["D0"] ** 2 * entry["attenuation_D0"]
            if li.is_spot:
                em = mi.load_dict({"type": "glspot", "position": entry["position"], "direction": entry["direction"],
                                   "cutoff": entry["cutoff"], "exponent": entry["exponent"],
                                   "intensity": list(intensity)})
            else:
                em = mi.load_dict({"type": "point", "position": entry["position"], "intensity": _spectrum(intensity)})
        out.append(em)
    return out


def gl_terms_bsdfs(scene: Scene, surfs: list[Surface], term: str) -> dict:
    """Per lit object, ``glterms`` with GL's ``term`` ("diffuse" or "specular") of its
    front material alone, GL's lobe and viewer (E = (0, 0, 1) unless a local viewer) and
    two-sidedness: object index → BSDF."""
    out = {}
    for s in surfs:
        o = scene.objects[s.index]
        if not o.lit:
            continue
        m = o.material
        d = {"type": "glterms", "shininess": float(m.shininess), "lobe": scene.options.specular,
             "two_sided": bool(scene.light_model.two_side),
             "diffuse": [float(x) for x in m.diffuse[:3]] if term == "diffuse" else [0.0, 0.0, 0.0],
             "specular": [float(x) for x in m.specular[:3]] if term == "specular" else [0.0, 0.0, 0.0]}
        if not scene.light_model.local_viewer:
            d["viewer"] = [0.0, 0.0, 1.0]
        out[s.index] = mi.load_dict(d)
    return out


def _per_hit(si, shapes: dict, bsdfs: dict):
    """A ``mi.BSDFPtr`` per lane: the BSDF of the object each hit ``si`` is on. The
    pointers do not own the BSDFs: the caller keeps ``bsdfs`` alive while they are used."""
    ptr = dr.zeros(mi.BSDFPtr, dr.width(si.t))
    for index, bsdf in bsdfs.items():
        ptr = dr.select(si.shape == mi.ShapePtr(shapes[index]), mi.BSDFPtr(bsdf), ptr)
    return ptr


def _shapes(mscene) -> dict:
    """The Mitsuba scene's shapes by object index (their ids are ``object{index}``)."""
    return {int(sh.id().removeprefix("object")): sh for sh in mscene.shapes()}


def _geometry_scene(surfs: list[Surface], mapping: dict):
    """The lit objects with their mapped BSDFs and no emitter (a scene with no emitter at
    all has no physical scene; the GL side may still light it)."""
    shapes = {f"object{m['object']}": mitsuba_shape(next(s for s in surfs if s.index == m["object"]),
                                                    bsdf=mi.load_dict(material_bsdf(m, mapping["two_sided"])))
              for m in mapping["materials"]}
    return mi.load_dict({"type": "scene", **shapes})


# --------------------------------------------------------------------------------------
# The paths: one kernel, every quantity's sums
# --------------------------------------------------------------------------------------

class _PathSums:
    """Running float64 sums of each path quantity and of the squares of it and of the
    differences in :data:`PATH_DIFFERENCES`, per traced ray, on the device (as
    :class:`reference.physical._Estimate`, several quantities at once)."""

    def __init__(self, rays: int, quantities: tuple, differences: tuple):
        self.quantities, self.differences = quantities, differences
        self.n = 0
        zero = lambda: dr.opaque(_Array3f64, 0.0, rays)  # noqa: E731
        self.sums = [zero() for _ in quantities]
        self.squares = [zero() for _ in quantities] + [zero() for _ in differences]

    def trace(self, integrator, mscene, sampler, ray, si, m: int, fitted=None) -> None:
        """Add ``m`` paths per ray; ``fitted`` = (scene, first hits) of the fitted scene."""
        index = {q: j for j, q in enumerate(self.quantities)}

        def cond(i, sums, squares, sampler):
            return i < dr.opaque(jit.UInt32, m)

        def body(i, sums, squares, sampler):
            twin = sampler.clone() if fitted is not None else None
            values = list(integrator.sample_beyond_split(mscene, sampler, ray, si))
            if fitted is not None:
                values.append(integrator.sample_beyond(fitted[0], twin, ray, fitted[1]))
            sampler.advance()
            x = [_Array3f64(v) for v in values]    # float32 radiance: x·x is exact in float64
            sums = [s + v for s, v in zip(sums, x)]
            diffs = [x[index[a]] - x[index[b]] for a, b in self.differences]
            squares = [s + v * v for s, v in zip(squares, x + diffs)]
            return i + 1, sums, squares, sampler

        state = (dr.zeros(jit.UInt32, dr.width(ray.o)), self.sums, self.squares, sampler)
        _, self.sums, self.squares, _ = dr.while_loop(state, cond, body, label="model-error chain paths")
        dr.eval(self.sums, self.squares)
        self.n += m

    def host(self):
        """(means {q}, variances of the mean {q or (a, b)}) as numpy (rays, 3) float64."""
        n = max(self.n, 1)
        sums = [_host(s) for s in self.sums]
        squares = [_host(s) for s in self.squares]
        means = {q: s / n for q, s in zip(self.quantities, sums)}
        mean_of = dict(means)
        keys = list(self.quantities) + list(self.differences)
        variance = {}
        for key, sq in zip(keys, squares):
            m = mean_of[key] if isinstance(key, str) else means[key[0]] - means[key[1]]
            if self.n < 2:
                variance[key] = np.zeros_like(m)
            else:
                variance[key] = np.maximum(sq / n - m * m, 0.0) / (n - 1)
        return means, variance


# --------------------------------------------------------------------------------------
# The chain's render
# --------------------------------------------------------------------------------------

def render_chain(scene: Scene, surfs: list[Surface], hits: Hits, mapping: dict, *, spp: int | None = None,
                 stderr: float | None = None, seed: int = 0, max_spp: int = 1024, min_spp: int = 16,
                 quantile: float | None = None, material: str = "gl", progress: bool | None = None) -> ChainRender:
    """Every ingredient of the chain (module notes) along the exact tier's rays ``hits``.

    ``mapping`` is :func:`reference.physical.physical_mapping` of ``scene`` (material
    ``"gl"``). Paths: exactly ``spp`` per ray, or rounds as the physical tier's
    (:func:`reference.physical.render_physical`) until the largest, over the path
    quantities and the kept differences, of the RMS over lit pixels of the per-pixel
    standard error (or its ``quantile``) is at most ``stderr``, or ``max_spp``. Each launch
    has its own seed, derived from ``seed`` as the physical tier's.
    """
    from tqdm.auto import tqdm

    t0 = time.perf_counter()
    timings = {}
    n_rays = len(hits.valid)
    lit_obj = np.array([o.lit for o in scene.objects] + [False])
    obj = np.where(hits.valid, hits.object, -1)
    traced_mask = hits.valid & lit_obj[obj]
    unlit = hits.valid & ~traced_mask
    traced = np.flatnonzero(traced_mask)

    # ---- GL's equations on the true surfaces (the exact tier's evaluation, float64) ----
    exact = shade_exact(scene, hits, surfs)
    exact_unclamped = shade_exact(unclamped(scene), hits, surfs)
    gl_ambient = np.where(traced_mask[:, None], shade_exact(ambient_only(scene), hits, surfs), 0.0)
    timings["exact"] = time.perf_counter() - t0

    full = lambda a: _scatter(a, traced, n_rays)  # noqa: E731
    zeros = np.zeros((n_rays, 3))
    fitted = material == "fitted"
    quantities = PATH_QUANTITIES + (("fitted",) if fitted else ())
    differences = PATH_DIFFERENCES + ((("fitted", "full"),) if fitted else ())
    lights, paths, variance = {}, {q: zeros for q in quantities}, {k: zeros for k in quantities + differences}
    emission = zeros
    history, n_paths, capped = [], 0, False
    mapping_fitted = fitted_emission = fitted_lights = None
    if len(traced):
        t1 = time.perf_counter()
        mscene = mitsuba_scene(surfs, mapping)
        if mscene is None:
            mscene = _geometry_scene(surfs, mapping)
        o_j, d_j, tmax = unit_rays(scene.camera, hits.samples)
        idx_j = to_jit(jit.UInt32, traced)
        ray = mi.Ray3f(dr.gather(mi.Point3f, o_j, idx_j), dr.gather(mi.Vector3f, d_j, idx_j),
                       dr.gather(mi.Float, tmax, idx_j))
        si = mscene.ray_intersect(ray, ray_flags=mi.RayFlags.All, coherent=True)
        integrator = mi.load_dict({"type": "glpath", "max_depth": -1})
        unshadowed = mi.load_dict({"type": "glpath", "max_depth": 2, "visibility": False})
        shapes = _shapes(mscene)
        # (the BSDF objects stay referenced here while their pointers are in use)
        terms = {t: gl_terms_bsdfs(scene, surfs, t) for t in ("diffuse", "specular")}
        bsdf = {t: _per_hit(si, shapes, terms[t]) for t in terms}
        emitters = {(c, f): light_emitters(scene, mapping, c, f, mscene)
                    for c in ("diffuse", "specular") for f in FALLOFFS}
        dr.eval(ray, si)

        # ---- The emission and the delta lights' direct light, once per ray ----
        def direct(lobe: str, falloff: str, visible: bool):
            integ = integrator if visible else unshadowed
            own = falloff == "physical"       # the physical scene's own emitters, diffuse colour
            if lobe == "physical":
                return integ.first_lights(mscene, si, lights=None if own else emitters[("diffuse", "gl")])
            L = integ.first_lights(mscene, si, bsdf=bsdf["diffuse"], lights=None if own else emitters[("diffuse", "gl")])
            return L + integ.first_lights(mscene, si, bsdf=bsdf["specular"], lights=emitters[("specular", falloff)])

        emission = full(_host(integrator.first_emission(mscene, si)))
        for lobe in LOBES:
            for falloff in FALLOFFS:
                for visible in (False, True):
                    lights[(lobe, falloff, visible)] = full(_host(direct(lobe, falloff, visible)))
        twin = None
        if fitted:
            mapping_fitted = physical_mapping(scene, surfs, "fitted")
            mscene_fit = mitsuba_scene(surfs, mapping_fitted) or _geometry_scene(surfs, mapping_fitted)
            si_fit = mscene_fit.ray_intersect(ray, ray_flags=mi.RayFlags.All, coherent=True)
            dr.eval(si_fit)
            fitted_emission = full(_host(integrator.first_emission(mscene_fit, si_fit)))
            fitted_lights = full(_host(integrator.first_lights(mscene_fit, si_fit)))
            twin = (mscene_fit, si_fit)
        timings["first hits and lights"] = time.perf_counter() - t1

        # ---- The paths, in rounds ----
        t2 = time.perf_counter()
        sums = _PathSums(len(traced), quantities, differences)
        sampler = mi.load_dict({"type": "independent"})
        adaptive = spp is None and stderr is not None
        target = spp if spp is not None else max_spp
        launch = 0
        bar = tqdm(total=target, unit="spp", desc="model-error chain", leave=False,
                   disable=None if progress is None else not progress)

        def render(count: int) -> None:
            nonlocal launch
            done = 0
            per_launch = PATHS_PER_LAUNCH // (len(traced) * (2 if fitted else 1))
            while done < count:
                m = max(1, min(count - done, per_launch))
                sampler.seed((seed * 0x9E3779B1 + launch) & 0xFFFFFFFF, len(traced))
                launch += 1
                sums.trace(integrator, mscene, sampler, ray, si, m, twin)
                done += m
                bar.update(sums.n - bar.n)

        k2 = hits.samples ** 2
        lit_index, lit_of_ray = np.unique(traced // k2, return_inverse=True)

        def lit_stderr(v: np.ndarray) -> np.ndarray:
            """Standard error of each lit pixel's mean (largest channel), from the
            variances ``v`` of its traced rays (``pixel_stderr`` on the lit pixels alone:
            their other rays have none)."""
            if k2 == 1:
                return np.sqrt(np.maximum(np.maximum(v[:, 0], v[:, 1]), v[:, 2]))
            px = [np.bincount(lit_of_ray, v[:, c], len(lit_index)) for c in range(3)]
            return np.sqrt(np.maximum(np.maximum(px[0], px[1]), px[2]) / (k2 * k2))

        def measure():
            means, var = sums.host()
            worst, deterministic = 0.0, True
            for key, v in var.items():
                m = means[key] if isinstance(key, str) else means[key[0]] - means[key[1]]
                floor = (FLOAT_FLOOR * np.abs(m)) ** 2
                deterministic &= bool(np.all(v * sums.n <= floor))   # sample variance at the float floor
                worst = max(worst, stderr_summary(lit_stderr(np.maximum(v, floor)), quantile))
            history.append({"spp": sums.n, "stderr": worst, "seconds": time.perf_counter() - t0})
            bar.set_postfix(stderr=f"{worst:.2g}")
            return worst, deterministic, means, var

        try:
            if not adaptive:
                render(target)
                reached, _, means, var = measure()
            else:
                render(min(PILOT_SPP, min_spp))
                while True:
                    reached, deterministic, means, var = measure()
                    if deterministic or sums.n >= target or (reached <= stderr and sums.n >= min_spp):
                        break
                    render(more_paths(sums.n, reached, stderr, min_spp, target))
        finally:
            bar.close()
        capped = adaptive and reached > stderr
        n_paths = sums.n
        paths = {q: full(v) for q, v in means.items()}
        variance = {k: full(v) for k, v in var.items()}
        timings["paths"] = time.perf_counter() - t2
    return ChainRender(exact=exact, exact_unclamped=exact_unclamped, gl_ambient=gl_ambient, emission=emission,
                       lights=lights, paths=paths, variance=variance, traced=traced_mask, unlit=unlit, spp=n_paths,
                       seconds=time.perf_counter() - t0, history=history, capped=capped, mapping=mapping,
                       mapping_fitted=mapping_fitted, fitted_emission=fitted_emission, fitted_lights=fitted_lights,
                       timings=timings)


def _host(v) -> np.ndarray:
    """A Dr.Jit colour or 3-vector as numpy (n, 3) float64, in one transfer."""
    return np.array(dr.ravel(v), dtype=np.float64).reshape(-1, 3)


def _scatter(values: np.ndarray, traced: np.ndarray, n_rays: int) -> np.ndarray:
    """Per traced ray ``values`` (len(traced), 3) into an (n_rays, 3) array, 0 elsewhere."""
    out = np.zeros((n_rays, 3))
    out[traced] = values
    return out
