"""``reference.render``: ground truth for a Scene in two tiers (docs/design.md §4).

- ``exact``: the local model's own equations per sample on the true surfaces
  (:mod:`reference.exact`); against it a shading mode's error is its shading error alone.
- ``physical``: the scene as light transport in Mitsuba 3 (:mod:`reference.physical`);
  exact against physical is the model error (shadows, interreflection, occluded
  ambient, 1/d² falloff, normalised lobes). A Mitsuba XML scene is its own physical truth:
  its physical tier renders the file (:mod:`reference.scene_file`).

Both use GL's sample rays: pixel centres (``samples = 1``) or the k×k strata of
``localmodel.render(..., samples=k)``, box filtered.
"""

from __future__ import annotations

import json
import threading
import time
from collections import OrderedDict
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field

import numpy as np

from localmodel import Scene, load_scene
from localmodel.visibility import geometry_key, pixel_objects

# Siblings by `from .module import name`, never `from . import module`: see the package's docstring.
from .cache import CorruptEntry, cache_key, load as load_entry, store as store_entry
from .exact import shade_exact, trace
from .physical import MATERIALS, physical_mapping, pixel_stderr, render_physical, stderr_summary
from .physical import forget as forget_physical
from .scene_file import file_mapping, is_file_scene, transport as file_transport
from .scene_file import forget as forget_file_scene
from .surfaces import surfaces

__all__ = ["TIERS", "Reference", "render", "DEFAULT_STDERR", "DEFAULT_MAX_SPP", "forget"]

TIERS = ("exact", "physical")

DEFAULT_STDERR = 0.005
"""Default standard error of a physical reference: the RMS over lit pixels of the
per-pixel standard error, linear RGB (about one 8-bit step of mid grey); used when
neither ``spp`` nor ``stderr`` is given."""

DEFAULT_MAX_SPP = 1024


@dataclass(frozen=True, eq=False)
class Reference:
    """A reference image and how it was made.

    Attributes
    ----------
    image : ndarray (H, W, 3) float64
        Linear RGB, row 0 at the top; NaN on pixels where the reference is undefined.
    variance : ndarray (H, W, 3) or None
        Variance of each pixel's estimate (physical; None for exact).
    tier, integrator : str
    spp : int or None
        Paths per sample ray (physical).
    samples : int
        k of the k×k strata per pixel (1: pixel centres).
    seconds : float
        Wall time of the render (not of a cache load).
    mapping : dict
        The GL → physical translation (physical) or the exact surfaces used (exact).
    coverage : ndarray (H, W)
        Covered fraction of each pixel on the true surfaces.
    defined : ndarray (H, W) bool
        Pixels where the reference is defined (False: no finer reference mesh).
    objects : ndarray (H, W) int32
        The object each pixel shows (−1 none, −2 several or partly covered).
    notes : tuple[str, ...]
        One line per thing a reader must know (undefined objects, energy clamp, spp cap).
    stderr : dict
        Physical: ``target``, ``measure`` ("rms" or "p99" etc.), ``reached`` (by that
        measure), ``rms``, ``p99`` and ``max`` of the per-pixel standard error over lit
        pixels (largest channel), ``capped``, ``spp_per_component`` (paths per ray of each
        separately rendered group of emitters: one, :data:`reference.physical.LABEL`, as
        ``glpath`` samples every emitter along each path), ``history`` (per round: spp,
        standard error reached, seconds).

    Notes
    -----
    A reference from the disk cache (``cached``) reads each array from its entry when it
    is first used (:meth:`from_entry`).
    """

    image: np.ndarray
    variance: np.ndarray | None
    tier: str
    integrator: str
    spp: int | None
    samples: int
    seed: int
    seconds: float
    mapping: dict
    coverage: np.ndarray
    defined: np.ndarray
    objects: np.ndarray
    notes: tuple = ()
    stderr: dict = field(default_factory=dict)
    key: str = ""
    cached: bool = False

    @property
    def standard_error(self) -> np.ndarray | None:
        """(H, W, 3) per-pixel standard error, or None."""
        return None if self.variance is None else np.sqrt(self.variance)

    def _repr_png_(self) -> bytes:
        """The image as a PNG (sRGB, exposure 0; NaN black), for notebooks."""
        from localmodel.imageio import png_bytes

        return png_bytes(self.image)

    def meta(self) -> dict:
        """Everything but the arrays, as plain data."""
        return {k: getattr(self, k) for k in _META} | {"notes": list(self.notes)}

    # ---- As a cache entry (reference.cache stores arrays and plain data by key) ----

    def to_entry(self) -> tuple[dict, dict]:
        """``(arrays, meta)``: the arrays by name (None left out) and :meth:`meta`, as
        :func:`reference.cache.store` takes them."""
        return {k: getattr(self, k) for k in _ARRAYS if getattr(self, k) is not None}, self.meta()

    @classmethod
    def from_entry(cls, arrays: Mapping, meta: dict, *, cached: bool = True,
                   rerender: Callable[[], "Reference"] | None = None) -> "Reference":
        """The reference whose :meth:`to_entry` gave ``arrays`` and ``meta``.

        ``arrays`` may be a :class:`reference.cache.Entry`: each array is taken from it
        when first used (:attr:`image`, :attr:`variance`, ...), so one nobody uses is never
        read. If the entry turns out corrupt then (:class:`reference.cache.CorruptEntry`,
        the entry deleted, one warning), ``rerender()`` makes the reference again and the
        arrays not yet used come from it; without ``rerender`` the error is raised. Pickled
        or copied, the reference reads all its arrays first.
        """
        ref = object.__new__(cls)
        fields = {k: meta[k] for k in _META} | {"notes": tuple(meta.get("notes", ())), "cached": cached}
        state = ref.__dict__
        state.update(fields)
        state.update(_entry=arrays, _rerender=rerender, _lock=threading.Lock())
        return ref

    def __getattr__(self, name: str):
        # Only called for an attribute not set yet: the arrays of a reference made by
        # from_entry, until first used.
        state = self.__dict__
        if name not in _ARRAYS or "_entry" not in state:
            raise AttributeError(f"{type(self).__name__!r} object has no attribute {name!r}")
        with state["_lock"]:
            if name not in state:
                try:
                    state[name] = state["_entry"][name] if name in state["_entry"] else None
                except CorruptEntry:
                    if state["_rerender"] is None:
                        raise
                    fresh = state["_rerender"]()
                    for k in _ARRAYS:
                        state.setdefault(k, getattr(fresh, k))
            if all(k in state for k in _ARRAYS):
                for k in ("_entry", "_rerender"):
                    state.pop(k, None)
        return state[name]

    def __getstate__(self) -> dict:
        for k in _ARRAYS:
            getattr(self, k)                  # read them all now
        return {k: v for k, v in self.__dict__.items() if k not in ("_entry", "_rerender", "_lock")}


_ARRAYS = ("image", "variance", "coverage", "defined", "objects")
_META = ("tier", "integrator", "spp", "samples", "seed", "seconds", "mapping", "stderr", "key")


_TRACED: "OrderedDict[str, tuple]" = OrderedDict()
"""The surfaces and first hits of the last scenes rendered in this process, by geometry:
the exact tier, a physical pilot, the reference and the path tracer's curve of one scene
all see the same rays meet the same surfaces, so they trace them once."""

_TRACED_SIZE = 2
_TRACED_LOCK = threading.Lock()
_TRACED_MAX_RAYS = 1 << 22      # larger ray sets are not kept (memory)


def _surfaces_and_hits(scene: Scene, samples: int):
    """(surfaces, hits) of ``scene`` at ``samples``, from :data:`_TRACED` when its geometry
    (camera, shapes, transforms, meshes and their reference meshes) was traced before."""
    key = json.dumps([geometry_key(scene), samples,
                      [(o.reference, o.vertex_normals) for o in scene.objects]])
    with _TRACED_LOCK:
        if key in _TRACED:
            _TRACED.move_to_end(key)
            return _TRACED[key]
    surfs = surfaces(scene)
    hits = trace(scene, samples, surfs)
    for a in vars(hits).values():
        if isinstance(a, np.ndarray):
            a.setflags(write=False)       # shared between references: read only
    if len(hits.valid) <= _TRACED_MAX_RAYS:
        with _TRACED_LOCK:
            _TRACED[key] = (surfs, hits)
            while len(_TRACED) > _TRACED_SIZE:
                _TRACED.popitem(last=False)
    return surfs, hits


def forget() -> None:
    """Drop what this process keeps between references of the same scene: traced first
    hits (:data:`_TRACED`) and the physical tier's Mitsuba scene
    (:func:`reference.physical.components`). Later references rebuild them."""
    with _TRACED_LOCK:
        _TRACED.clear()
    forget_physical()
    forget_file_scene()


def _resolve(per_sample: np.ndarray, width: int, height: int, samples: int) -> np.ndarray:
    k2 = samples * samples
    return per_sample.reshape(height, width, k2, -1).mean(axis=2)


def _surface_entry(s) -> dict:
    entry = {"object": s.index, "kind": s.kind, "note": s.note, "segments": list(s.segments),
             "sagitta_px": float(s.sagitta_px)}
    if s.kind == "subdivision":
        entry.update(truth="the finest mesh", levels=int(s.segments[0]), triangles=len(s.proxy.faces),
                     displacement=float(s.displacement), displacement_rms=float(s.displacement_rms),
                     displacement_px=float(s.displacement_px))
    return entry


def _exact_mapping(surfs, hits) -> dict:
    return {"surfaces": [_surface_entry(s) for s in surfs],
            "residual": {str(k): {"before": b, "after": a} for k, (b, a) in hits.residual.items()},
            "unconverged": hits.unconverged}


def render(scene, tier: str = "exact", spp: int | None = None, stderr: float | None = None, seed: int = 0,
           samples: int = 1, *, max_spp: int = DEFAULT_MAX_SPP, min_spp: int = 16, quantile: float | None = None,
           cache: bool = True, cache_dir: str | None = None, progress: bool | None = None,
           material: str = "gl") -> Reference:
    """Render a reference of ``scene``.

    Parameters
    ----------
    scene : Scene, or anything :func:`localmodel.load_scene` takes
    tier : "exact" | "physical"
    spp : int, optional
        Physical: exactly this many paths per sample ray (overrides ``stderr``).
    stderr : float, optional
        Physical: render until the RMS over lit pixels of the per-pixel standard error
        (or its ``quantile``, e.g. 0.99, if given) is at most this (linear RGB); default
        :data:`DEFAULT_STDERR` when neither ``spp`` nor ``stderr`` is given. Stops at
        ``max_spp`` and says so; never stops before ``min_spp``.
    seed : int
        Physical: the first batch's seed; batches use independent seeds derived from it.
    samples : int
        k×k stratified sample rays per pixel (1: pixel centres), as ``localmodel.render``.
    cache : bool
        Look up and store the result in the disk cache (:mod:`reference.cache`).
    progress : bool, optional
        Show a progress bar (default: when writing to a terminal).
    material : "gl" | "fitted"
        Physical: GL's lobe, normalised (``glphong``, the default), or the GGX microfacet
        BSDF fitted to it (:mod:`reference.fitting`); part of the cache key.

    Returns
    -------
    Reference
    """
    if tier not in TIERS:
        raise ValueError(f"tier must be one of {', '.join(TIERS)} (got {tier!r})")
    if samples < 1:
        raise ValueError(f"samples must be >= 1 (got {samples})")
    if spp is not None and spp < 2:
        raise ValueError(f"spp must be >= 2, so that the variance can be estimated (got {spp})")
    if stderr is not None and not stderr > 0:
        raise ValueError(f"stderr must be > 0 (got {stderr})")
    if max_spp < 2:
        raise ValueError(f"max_spp must be >= 2 (got {max_spp})")
    if not 2 <= min_spp <= max_spp:
        raise ValueError(f"min_spp must be in [2, max_spp] (got {min_spp})")
    if material not in MATERIALS:
        raise ValueError(f"material must be one of {', '.join(MATERIALS)} (got {material!r})")
    if not isinstance(scene, Scene):
        scene = load_scene(scene)
    if tier == "physical" and spp is None and stderr is None:
        stderr = DEFAULT_STDERR
    settings = {"scene": scene.to_dict(), "tier": tier, "samples": samples}
    if tier == "physical":
        settings |= {"spp": spp, "stderr": None if spp is not None else stderr, "seed": seed,
                     "max_spp": None if spp is not None else max_spp,
                     "min_spp": None if spp is not None else min_spp, "quantile": quantile,
                     "material": material}
    key = cache_key(settings)
    options = dict(spp=spp, stderr=stderr, seed=seed, samples=samples, max_spp=max_spp, min_spp=min_spp,
                   quantile=quantile, progress=progress, key=key, material=material)
    if not cache:
        return _render(scene, tier, **options)

    def render_and_store() -> Reference:
        ref = _render(scene, tier, **options)
        arrays, meta = ref.to_entry()
        store_entry(key, arrays, meta | {"scene": scene.name}, cache_dir)
        return ref

    entry = load_entry(key, cache_dir)
    if entry is not None:
        return Reference.from_entry(entry, entry.meta, rerender=render_and_store)
    return render_and_store()


def _render(scene: Scene, tier: str, *, spp, stderr, seed, samples, max_spp, min_spp, quantile, progress,
            key, material) -> Reference:
    """A new reference (``render``'s arguments checked and resolved)."""
    t0 = time.perf_counter()
    surfs, hits = _surfaces_and_hits(scene, samples)
    W, H = scene.camera.width, scene.camera.height
    coverage = _resolve(hits.valid.astype(np.float64)[:, None], W, H, samples)[..., 0]
    objects = pixel_objects(hits.valid, hits.object, W, H, samples)
    notes = [s.note for s in surfs if not s.defined or s.kind == "subdivision"]
    if hits.unconverged:
        notes.append(f"{hits.unconverged} sample rays met a proxy mesh but not the true surface "
                     "(grazing); counted as uncovered")
    if tier == "exact":
        colour = shade_exact(scene, hits, surfs)
        image = _resolve(colour, W, H, samples)
        variance, spp_used, integrator, stderr_info = None, None, "exact local model (float64)", {}
        mapping = _exact_mapping(surfs, hits)
    else:
        transport = None
        if is_file_scene(scene):         # the file is its own physical truth
            mapping = file_mapping(scene)
            transport = file_transport(scene, mapping)
        else:
            mapping = physical_mapping(scene, surfs, material)
        mapping["surfaces"] = [_surface_entry(s) for s in surfs]
        res = render_physical(scene, surfs, hits, mapping, spp=spp, stderr=stderr, seed=seed,
                              max_spp=max_spp, min_spp=min_spp, quantile=quantile, progress=progress,
                              transport=transport)
        image = _resolve(res.mean, W, H, samples)
        k2 = samples * samples
        variance = res.variance.reshape(H, W, k2, 3).sum(axis=2) / (k2 * k2)
        px = pixel_stderr(res.variance, hits)
        lit = res.lit_pixels
        spp_used, integrator = max(res.spp.values(), default=0), mapping["integrator"]
        stderr_info = {"target": stderr if spp is None else None,
                       "measure": "rms" if quantile is None else f"p{100 * quantile:g}",
                       "reached": stderr_summary(px[lit], quantile),
                       "rms": stderr_summary(px[lit]), "p99": stderr_summary(px[lit], 0.99),
                       "max": float(px[lit].max()) if lit.any() else 0.0,
                       "capped": res.capped, "spp_per_component": res.spp, "history": res.history}
        notes += mapping["approximations"]
        if res.capped:
            notes.append(f"stopped at the cap of {max_spp} spp with standard error "
                         f"{stderr_info['reached']:.3g} (asked {stderr:.3g})")
    defined = ~np.isnan(image).any(axis=2)
    return Reference(image=image, variance=variance, tier=tier, integrator=integrator, spp=spp_used,
                     samples=samples, seed=seed, seconds=time.perf_counter() - t0, mapping=mapping,
                     coverage=coverage, defined=defined, objects=objects, notes=tuple(notes), stderr=stderr_info,
                     key=key)
