"""The physical tier: the same scene as light transport, rendered by Mitsuba 3.

:func:`physical_mapping` translates the OpenGL scene into physical quantities
(docs/design.md §4) as plain data, so that the report can print what was assumed:

- material → :class:`~reference.plugins.glphong.GLPhongBSDF`: Lambertian ρd = diffuse plus a
  normalised Phong (ρs·(s+2)/(2π)·(R·ωo)ˢ) or Blinn (ρs·(s+8)/(8π)·(n·h)ˢ) lobe,
  ρs = specular; both scaled down together when ρd + ρs > 1 in some channel (energy
  conservation), which the mapping records; Mitsuba's own ``diffuse`` where ρs = 0
  (:func:`material_bsdf`); with ``material="fitted"`` the lobe is replaced by the GGX
  microfacet BSDF fitted to it (:func:`reference.fitting.fit_gl_material`);
- positional light → Mitsuba ``point`` (or :class:`~reference.plugins.glspot.GLSpotEmitter` with
  OpenGL's cosᵉ profile) of intensity π·d_i·D0²·att(D0), D0 the distance from the light to
  the centre of the lit objects' bounds, so that OpenGL's diffuse term is matched at D0;
  directional light → ``directional`` of irradiance π·d_i;
- ambient → a uniform ``constant`` environment of radiance a_global + Σ a_i·att_i(D0);
- emission → an ``area`` emitter of radiance e_m on the object;
- an object's own physical BSDF (:attr:`localmodel.Object.physical`, e.g. a glTF
  material's ``principled``) replaces its material's mapping, and a light's own emitter
  (:attr:`localmodel.Light.physical`, e.g. a smooth spot profile) replaces its emitter,
  placed by the GL light (:func:`placed_emitter`); the mapping records both.

Unlit objects (``lit = false``) are not part of the light transport: they neither block
nor reflect light; a sample whose first hit is one shows its colour, as in OpenGL.

Rays are the exact tier's: GL's pixel centres (or k×k strata), unit directions, eye
space; so the physical and exact images differ only by the model and by Monte Carlo
noise, never by pixel sampling. Each ray's radiance comes from
:class:`~reference.plugins.glpath.GLPathIntegrator`, Mitsuba's path tracer with next-event
estimation to every light at every vertex, in one Mitsuba scene (:func:`mitsuba_scene`):
``direct`` (one bounce) when no light can travel from one surface to another (one convex
object), ``path`` (unbounded depth, Russian roulette) otherwise. Radiance is linear RGB
(Mitsuba's ``rgb`` variants), not clamped.

Where the time goes (seed-example-1 at the report's 256 spp, a 1.6 M-triangle torus proxy):
the paths' ray casting against the proxy; one launch per round is one kernel over a lane per
traced ray, the first hits are cast once, and the scene is built once per process
(:data:`_LAST`).
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from localmodel import Scene
from localmodel._platform import dr, mi, to_jit, jit

from .plugins import glpath, glphong, glspot  # noqa: F401  (registers them; see the package's docstring)
from .exact import Hits, unit_rays
from .fitting import fit_gl_material
from .plugins.glphong import clamp_energy
from .surfaces import Surface, eye_mesh, mitsuba_shape

__all__ = ["physical_mapping", "PhysicalResult", "render_physical", "PATHS_PER_LAUNCH", "MATERIALS", "Transport",
           "glpath_transport", "mapped_transport", "placed_emitter"]

MATERIALS = ("gl", "fitted")
"""The physical tier's materials: GL's lobe normalised (``glphong``), or the microfacet BSDF
fitted to it."""

PATHS_PER_LAUNCH = 1 << 22
"""Most paths traced in one kernel launch (~4 M): the progress bar's step. Memory does not
bound it: a launch is one lane per ray looping over its paths."""

CONVEX = ("sphere", "planar", "disk")

FLOAT_FLOOR = 2.0 ** -16
"""Relative error of Mitsuba's float32 radiance (hit points, normals and arithmetic rounded to
float32: 128 ulp; measured up to ~40 ulp on a lit sphere), the least standard error claimed."""


def _rgb(v) -> list[float]:
    return [float(x) for x in v[:3]]


def _bounds(s: Surface) -> tuple[np.ndarray, np.ndarray]:
    """Eye-space bounds of a surface (of its analytic shape's local box, or its proxy)."""
    if s.proxy is None and s.kind == "sphere":
        r = s.params["radius"] * float(np.linalg.norm(s.modelview[:3, :3], 2))
        c = s.modelview[:3, 3]
        return c - r, c + r
    if s.proxy is None:             # disk (z = 0) or cylinder (0 <= z <= height), radius r
        r = s.params["radius"]
        h = s.params["height"] if s.kind == "cylinder" else 0.0
        box = np.array([[x, y, z, 1.0] for x in (-r, r) for y in (-r, r) for z in (0.0, h)])
        P = (box @ s.modelview.T)[:, :3]
        return P.min(axis=0), P.max(axis=0)
    P = eye_mesh(s)[0]
    return P.min(axis=0), P.max(axis=0)


def _plain(v):
    """A read-only plugin dict (mappings and tuples) as plain dicts and lists."""
    if isinstance(v, Mapping):
        return {str(k): _plain(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_plain(x) for x in v]
    return v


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


def physical_mapping(scene: Scene, surfs: list[Surface], material: str = "gl") -> dict:
    """How the OpenGL scene becomes a physical one, as plain (JSON-able) data.

    Keys: ``centre`` (eye space, of the lit objects' bounds), ``lights`` (one dict per
    light: type, eye-space position or direction, D0, att(D0), the emitter's intensity
    or irradiance), ``environment`` (radiance), ``materials`` (per object: ρd, ρs,
    shininess, lobe, energy factor; with ``material="fitted"`` and a lobe, ``fitted``:
    the fit's :meth:`reference.fitting.Fit.to_dict`), ``material``, ``integrator`` and
    ``why``, ``unlit`` (objects composited by colour) and ``approximations`` (one sentence
    per thing the physical model cannot represent).
    """
    if material not in MATERIALS:
        raise ValueError(f"material must be one of {', '.join(MATERIALS)} (got {material!r})")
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
        if li.physical is not None:
            entry["emitter"] = _plain(li.physical)      # its own emitter, placed by the GL light
            if "direction" not in entry:
                s_dir = li.eye_spot_direction(view)
                entry["direction"] = _rgb(s_dir / np.linalg.norm(s_dir)) if any(s_dir) else [0.0, 0.0, -1.0]
        elif li.specular[:3] != li.diffuse[:3]:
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
        if obj.physical is not None:
            entry["bsdf"] = _plain(obj.physical)        # its own BSDF instead of the material's mapping
            continue
        if scene.options.specular == "blinn" and any(sp):
            notes.append(f"object {s.index}: the (s+8)/(8π) Blinn lobe is normalised only approximately: "
                         "near normal incidence it reflects up to 7.5 % more than it receives "
                         "(at s ≈ 9; 1.8 % at s = 100)")
        if factor > 1.0:
            notes.append(f"object {s.index}: diffuse + specular exceeds 1 (by a factor {factor:.4g}); "
                         "both scaled down to conserve energy")
        if material == "fitted" and any(sp):
            fit = fit_gl_material(d, sp, float(m.shininess), scene.options.specular)
            entry["fitted"] = fit.to_dict()
            notes.append(f"object {s.index}: the {scene.options.specular} lobe (shininess {m.shininess:g}) is "
                         f"replaced by the fitted GGX microfacet lobe, alpha = {fit.value:.3g} (closed form "
                         f"{fit.closed_form:.3g}), lobe residual {fit.residual_lobe:.2g}")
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
        "material": material,
        "integrator": integrator,
        "why": why,
        "two_sided": bool(scene.light_model.two_side),
        "unlit": [s.index for s in surfs if not scene.objects[s.index].lit],
        "tessellation": [{"object": s.index, "segments": list(s.segments), "sagitta": s.sagitta,
                          "sagitta_px": s.sagitta_px} for s in surfs if s.proxy is not None and s.kind in
                         ("sphere", "torus", "teapot")],
        "approximations": notes,
    }


def _spectrum(v):
    return {"type": "rgb", "value": [float(x) for x in v]}


def placed_emitter(li: dict) -> dict:
    """A light's own emitter (``li["emitter"]``, :attr:`localmodel.Light.physical`) placed
    by its GL light, in eye space: ``to_world`` is the frame at the light's position
    (the origin for a directional light) whose +z is its spot direction (a directional
    light's: the direction its light travels), so that Mitsuba's ``point``, ``spot`` and
    ``directional`` (all of which emit along local +z, from the local origin) sit where
    the GL light does. Its intensity, irradiance and profile are the dict's own."""
    d = np.asarray(li["direction"], dtype=np.float64)
    o = np.asarray(li.get("position", [0.0, 0.0, 0.0]), dtype=np.float64)
    up = np.array([0.0, 1.0, 0.0]) if abs(d[1]) < 0.9 * np.linalg.norm(d) else np.array([1.0, 0.0, 0.0])
    to_world = mi.ScalarTransform4f().look_at(origin=mi.ScalarPoint3f(*o), target=mi.ScalarPoint3f(*(o + d)),
                                             up=mi.ScalarVector3f(*up))
    return dict(li["emitter"]) | {"to_world": to_world}


def _light_emitter(li: dict):
    if "emitter" in li:
        return placed_emitter(li)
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
    otherwise; the object's own BSDF (``material["bsdf"]``) where it has one, or the fitted
    microfacet BSDF where the material carries a ``fitted`` entry (``material="fitted"``).
    """
    if "bsdf" in material:
        return material["bsdf"]
    if "fitted" in material:
        bsdf = material["fitted"]["bsdf"]
        return {"type": "twosided", "bsdf": bsdf} if two_sided else bsdf
    if not any(material["specular"]):
        bsdf = {"type": "diffuse", "reflectance": _spectrum(material["diffuse"])}
        return {"type": "twosided", "bsdf": bsdf} if two_sided else bsdf
    return {"type": "glphong", "diffuse": material["diffuse"], "specular": material["specular"],
            "shininess": material["shininess"], "lobe": material["lobe"], "two_sided": two_sided}


LABEL = "lights, environment and emission"
"""The one estimate's name in ``stderr["spp_per_component"]``: ``glpath`` samples every
light at every vertex, so the lights are not rendered apart."""

_LAST: dict = {}
"""The last Mitsuba scene built, by its surfaces and mapping: the references of one scene
(a pilot, the reference, the path tracer's curve) share one Mitsuba scene, its
acceleration structure and its kernel."""


def forget() -> None:
    """Drop the Mitsuba scene kept by :func:`mitsuba_scene` (and its plugins' instances)."""
    _LAST.clear()


def mitsuba_scene(surfs: list[Surface], mapping: dict):
    """The physical scene in Mitsuba (eye space), or None when it has no emitter.

    Lit objects with their BSDFs (:func:`material_bsdf`) and, where the material emits,
    an ``area`` emitter; every light as its emitter; the ambient light as a ``constant``
    environment of sampling weight 0: for a uniform environment the BSDF's importance
    sampling is near perfect, while light sampling (uniform on the sphere) wastes half its
    samples below the horizon and is noisy on glossy lobes. ``glpath`` samples every delta
    light itself; where there are area emitters the lights get sampling weight 0, so that
    the scene's emitter sampling picks among the area emitters alone.

    The same object again for the same surfaces and mapping as the last call
    (:data:`_LAST`).
    """
    key = (tuple(id(s) for s in surfs), json.dumps(mapping, sort_keys=True))
    if _LAST.get("key") == key:
        return _LAST["scene"]
    _LAST.clear()
    mats = {m["object"]: m for m in mapping["materials"]}
    shapes, glowing = {}, False
    for s in surfs:
        if s.index not in mats:
            continue
        m = mats[s.index]
        bsdf = mi.load_dict(material_bsdf(m, mapping["two_sided"]))
        emitter = None
        if any(x != 0.0 for x in m["emission"]):
            emitter = mi.load_dict({"type": "area", "radiance": _spectrum(m["emission"])})
            glowing = True
        shapes[f"object{s.index}"] = mitsuba_shape(s, bsdf=bsdf, emitter=emitter)
    emitters = {}
    for li in mapping["lights"]:
        emitter = _light_emitter(li)
        if emitter is not None:
            emitters[f"light{li['index']}"] = emitter | {"sampling_weight": 0.0 if glowing else 1.0}
    if any(mapping["environment"]):
        # Mitsuba's emitter sampling needs some positive weight: with nothing else, the
        # environment's (glpath then samples no emitter through the scene at all).
        emitters["environment"] = {"type": "constant", "radiance": _spectrum(mapping["environment"]),
                                   "sampling_weight": 0.0 if emitters or glowing else 1.0}
    mscene = None
    if emitters or glowing:
        mscene = mi.load_dict({"type": "scene", **shapes, **emitters})
    _LAST.update(key=key, scene=mscene, surfaces=surfs)   # the surfaces keep the ids above alive
    return mscene


def make_integrator(mapping: dict):
    """``glpath`` (every light at every vertex): unbounded with Russian roulette for
    ``path``; one bounce (direct light, and the emitters met by one BSDF sample) for
    ``direct``, the estimator of Mitsuba's ``direct``."""
    if mapping["integrator"] == "path":
        return mi.load_dict({"type": "glpath", "max_depth": -1})
    return mi.load_dict({"type": "glpath", "max_depth": 2})


@dataclass(eq=False)
class Transport:
    """What the paths of a physical reference trace: a Mitsuba scene and an estimator.

    ``first(ray, si)``: the part of a ray's radiance that is the same for every path
    (``mi.Spectrum``), computed once per ray, or None; ``path(sampler, ray, si)``: one
    path's (random) radiance. ``si``: the rays' first hits in ``scene`` (computed once when
    ``hits`` is true, else None). ``to_scene``: the 4×4 rigid map from GL's eye space to the
    scene's frame (None: the scene is in eye space). ``label`` names it on the progress bar.
    """

    scene: object
    path: object
    first: object = None
    to_scene: np.ndarray | None = None
    hits: bool = True
    label: str = ""


def glpath_transport(mscene, integrator, to_scene: np.ndarray | None = None, label: str = "") -> Transport:
    """``glpath`` along the rays: its deterministic first vertex once per ray
    (:meth:`~reference.plugins.glpath.GLPathIntegrator.first_direct`), the rest per path
    (``sample_beyond``)."""
    return Transport(mscene, lambda sampler, ray, si: integrator.sample_beyond(mscene, sampler, ray, si),
                     lambda ray, si: integrator.first_direct(mscene, ray, si), to_scene, True, label)


def mapped_transport(surfs: list[Surface], mapping: dict) -> Transport | None:
    """The GL scene's physical mapping (:func:`mitsuba_scene`, eye space) traced by
    ``glpath`` (:func:`make_integrator`); None without an emitter."""
    mscene = mitsuba_scene(surfs, mapping)
    if mscene is None:
        return None
    return glpath_transport(mscene, make_integrator(mapping), label=mapping["integrator"])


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
"""Paths per ray of the first round under a standard-error target: enough to see whether
the estimate is deterministic and to measure its variance."""

MAX_GROWTH = 8
"""Largest factor by which one round multiplies the paths (a variance measured from few
paths may be low, e.g. before a rare bright path is seen: the next round corrects it,
rather than overshooting)."""

MARGIN = 1.05
"""Paths planned beyond the variance's estimate of what the target needs, so that the
estimate's own noise seldom costs one more round."""

_Float64, _Array3f64 = jit.Float64, jit.Array3f64


def _divide(v, n: int):
    """``v / n`` per channel, correctly rounded (as numpy divides). Dr.Jit turns a division
    by a literal, or of a 3-vector by one number, into a multiplication by its reciprocal,
    which rounds differently; a channel divided by an opaque number is a true division."""
    d = dr.opaque(_Float64, n)
    return _Array3f64(v.x / d, v.y / d, v.z / d)


class _Estimate:
    """Running float64 sums of the radiance along every traced ray, on the device.

    ``total`` and ``total_sq`` (Σx, Σx², float64) and the range ``lo``/``hi`` (float32)
    of every ray's paths. A launch (:meth:`trace`) is one kernel with a lane per ray that
    loops over ``m`` paths (a symbolic ``dr.while_loop`` around ``glpath``), adding each
    path's radiance to the sums in registers: a sum in path order, deterministic (no
    atomics), and no per-path array in memory. The camera rays' first hits are computed
    once, before the first launch. ``m`` and the seed are opaque, so every launch reuses
    one compiled kernel.
    """

    def __init__(self, rays: int, fixed=None):
        self.n = 0
        self.fixed = fixed             # the part that is the same for every path (Array3f64)
        # Opaque (in memory, not literals that the first launch would fold away), so that
        # the first launch compiles the same kernel as the later ones.
        self.total = dr.opaque(_Array3f64, 0.0, rays)
        self.total_sq = dr.opaque(_Array3f64, 0.0, rays)
        self.lo = dr.opaque(mi.Color3f, math.inf, rays)
        self.hi = dr.opaque(mi.Color3f, -math.inf, rays)
        self._deterministic = None     # unknown until paths are in

    def trace(self, transport: Transport, sampler, ray, si, m: int) -> None:
        """Add ``m`` paths per ray along ``ray`` (first hits ``si``; ``sampler`` seeded):
        their random part, ``transport.path``."""

        def cond(i, total, total_sq, lo, hi, sampler):
            return i < dr.opaque(jit.UInt32, m)

        def body(i, total, total_sq, lo, hi, sampler):
            L = transport.path(sampler, ray, si)
            sampler.advance()
            x = _Array3f64(L)   # float32 radiance: x·x is exact in float64
            return i + 1, total + x, total_sq + x * x, dr.minimum(lo, L), dr.maximum(hi, L), sampler

        state = (dr.zeros(jit.UInt32, dr.width(ray.o)), self.total, self.total_sq, self.lo, self.hi, sampler)
        _, self.total, self.total_sq, self.lo, self.hi, _ = dr.while_loop(state, cond, body,
                                                                          label="physical reference paths")
        dr.eval(self.total, self.total_sq, self.lo, self.hi)
        self.n += m
        self._deterministic = None

    @property
    def deterministic(self) -> bool:
        """Every path of every ray gave the same value to float32 rounding: delta lights
        under ``direct``, with a Lambertian surface under a uniform environment, whose
        cosine sampling is a zero-variance estimator."""
        if self.n < 2:
            return False
        if self._deterministic is None:
            lo, hi = self.lo, self.hi
            same = (hi - lo) <= FLOAT_FLOOR * dr.maximum(-lo, hi)
            self._deterministic = bool(dr.all(same.x & same.y & same.z, axis=None)[0])
        return self._deterministic

    @property
    def mean(self):
        """Mean radiance per ray: the fixed part plus the paths' mean."""
        m = _divide(self.total, max(self.n, 1))
        return m if self.fixed is None else self.fixed + m

    @property
    def variance(self):
        """Variance of the mean (``Array3f64``): the unbiased sample variance / n, at least
        the float32 rounding floor (FLOAT_FLOOR·|mean|)², so that a zero-variance estimator
        does not claim more precision than its arithmetic has."""
        floor = dr.square(FLOAT_FLOOR * self.mean)
        if self.deterministic or self.n < 2:
            return floor
        m = _divide(self.total, self.n)
        sample_var = _divide(dr.maximum(_divide(self.total_sq, self.n) - m * m, 0.0), self.n - 1)
        return dr.maximum(sample_var, floor)


class _PixelError:
    """The stopping measure on the device: per-pixel standard error of the box-filtered
    mean (largest channel), over the lit pixels, summarised by its RMS or a quantile
    (the quantile is taken on the host, from one value per lit pixel)."""

    def __init__(self, hits: Hits, traced: np.ndarray, lit_px: np.ndarray, quantile: float | None):
        self.n_rays, self.k2 = len(hits.valid), hits.samples ** 2
        self.traced = to_jit(jit.UInt32, traced)
        self.lit = to_jit(jit.UInt32, np.flatnonzero(lit_px.ravel()))
        self.quantile = quantile

    def __call__(self, variance) -> float:
        if dr.width(self.lit) == 0:
            return 0.0
        full = dr.zeros(_Array3f64, self.n_rays)
        dr.scatter(full, variance, self.traced)
        v = dr.block_reduce(dr.ReduceOp.Add, full, self.k2) / (self.k2 * self.k2) if self.k2 > 1 else full
        px = dr.gather(_Float64, dr.maximum(dr.maximum(v.x, v.y), v.z), self.lit)
        if self.quantile is None:
            return math.sqrt(dr.mean(px, axis=None)[0])
        return float(np.quantile(np.sqrt(np.array(px)), self.quantile))


def paths_needed(n: int, reached: float, target: float) -> int:
    """Paths per ray that bring the standard error from ``reached`` (at ``n`` paths) to
    ``target``: the variance of a mean falls as 1/n, so n·(reached/target)², times
    :data:`MARGIN`."""
    return int(math.ceil(n * (reached / target) ** 2 * MARGIN))


def more_paths(n: int, reached: float, target_stderr: float, min_spp: int, max_paths: int) -> int:
    """The next round's paths per ray of an adaptive render at ``n`` paths whose standard
    error is ``reached``: what :func:`paths_needed` says the target needs (at least
    ``min_spp`` in all), at most :data:`MAX_GROWTH` times the paths so far and ``max_paths``
    in all; where the estimate says the target is met but the measure says not (by a
    hair), a quarter more. The one rule of the physical tier and the model error's chain."""
    want = max(paths_needed(n, reached, target_stderr) if reached > target_stderr else n, min_spp)
    more = min(want, max(MAX_GROWTH * n, min_spp), max_paths) - n
    return more if more > 0 else min(max_paths, max(n + 1, n * 5 // 4)) - n


def render_physical(scene: Scene, surfs: list[Surface], hits: Hits, mapping: dict, *,
                    spp: int | None = None, stderr: float | None = None, seed: int = 0,
                    max_spp: int = 1024, min_spp: int = 16, quantile: float | None = None,
                    progress: bool | None = None, transport: Transport | None = None) -> PhysicalResult:
    """Trace paths along the exact tier's rays until a fixed ``spp`` or a standard error.

    ``transport`` says what is traced (default :func:`mapped_transport`: the GL scene's
    mapping, where ``glpath`` samples every light at every vertex, so one estimate covers
    all emitters; a file that is its own physical truth brings its own,
    :func:`reference.scene_file.transport`). The moments are kept per ray in float64 on
    the device and the images come to the host once, at the end.

    With ``spp``, exactly ``spp`` paths per ray. With ``stderr``, rendering goes in
    rounds: the first traces :data:`PILOT_SPP` paths (``min_spp`` if fewer), and a
    deterministic estimate stops there; each further round traces the paths the measured
    variance says the target needs (:func:`paths_needed`; at least ``min_spp``, at most
    ``max_spp`` and :data:`MAX_GROWTH` times the paths so far), until the standard error
    over the lit pixels (:func:`stderr_summary`: the RMS, or a ``quantile`` if given) is at
    most ``stderr``, or ``max_spp`` is reached (``capped``). Each launch has its own seed.
    A ray's variance comes from its own paths; a pixel's is the sum over its k² rays
    divided by k⁴.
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
    if transport is None and len(traced):
        transport = mapped_transport(surfs, mapping)
    history = []
    e = None

    if transport is not None and len(traced):
        error = _PixelError(hits, traced, lit_px, quantile)
        o_j, d_j, tmax = unit_rays(scene.camera, hits.samples)
        idx_j = to_jit(jit.UInt32, traced)
        o, d = dr.gather(mi.Point3f, o_j, idx_j), dr.gather(mi.Vector3f, d_j, idx_j)
        if transport.to_scene is not None:        # GL's eye space → the scene's own frame (rigid)
            T = mi.Transform4f(transport.to_scene)
            o, d = T @ o, T @ d
        ray = mi.Ray3f(o, d, dr.gather(mi.Float, tmax, idx_j))
        # ---- The camera rays' first hits and what is the same for every path, once ----
        mscene = transport.scene
        si = mscene.ray_intersect(ray, ray_flags=mi.RayFlags.All, coherent=True) if transport.hits else None
        fixed = _Array3f64(transport.first(ray, si)) if transport.first is not None else None
        dr.eval(*(x for x in (ray, si, fixed) if x is not None))
        sampler = mi.load_dict({"type": "independent"})
        e = _Estimate(len(traced), fixed)
        launch = 0
        bar = tqdm(total=target, unit="spp", desc=f"physical reference ({transport.label or mapping['integrator']})",
                   disable=None if progress is None else not progress, leave=False)

        def render(paths: int) -> None:
            """``paths`` more paths per ray, in launches of at most PATHS_PER_LAUNCH paths,
            each with its own seed."""
            nonlocal launch
            done = 0
            while done < paths:
                m = max(1, min(paths - done, PATHS_PER_LAUNCH // len(traced)))
                sampler.seed((seed * 0x9E3779B1 + launch) & 0xFFFFFFFF, len(traced))
                launch += 1
                e.trace(transport, sampler, ray, si, m)
                done += m
                bar.update(e.n - bar.n)

        def measure() -> float:
            reached = error(e.variance)
            history.append({"spp": {LABEL: e.n}, "stderr": reached, "seconds": time.perf_counter() - t0})
            bar.set_postfix(stderr=f"{reached:.2g}")
            return reached

        try:
            if not adaptive:
                render(target)
                measure()
            else:
                render(min(PILOT_SPP, min_spp))
                while True:
                    reached = measure()
                    if e.deterministic or e.n >= target or (reached <= stderr and e.n >= min_spp):
                        break
                    render(more_paths(e.n, reached, stderr, min_spp, target))
        finally:
            bar.close()
    capped = adaptive and bool(history) and history[-1]["stderr"] > stderr
    mean_all = np.zeros((n_rays, 3))
    var_all = np.zeros((n_rays, 3))
    if e is not None:
        # The images come to the host once, here.
        mean_all[traced] = np.array(e.mean).T
        var_all[traced] = np.array(e.variance).T
    # Unlit objects show their colour (clamped as OpenGL does), uncovered samples are 0.
    unlit = hits.valid & ~is_traced
    if unlit.any():
        colours = np.array([o.color[:3] for o in scene.objects], dtype=np.float64)
        c = colours[hits.object[unlit]]
        mean_all[unlit] = np.clip(c, 0.0, 1.0) if scene.options.clamp else c
    return PhysicalResult(mean_all, var_all, lit_px, {LABEL: e.n} if e is not None else {}, capped,
                          time.perf_counter() - t0, history)
