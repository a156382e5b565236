"""One scene's comparison as one object (docs/design.md §5).

:class:`SceneComparison` holds everything one scene's comparison found: the modes at the
scene's own tessellation, the tessellation sweep with its Pareto front and equal-quality
table, the references and their quality, the model error and the path tracer's curve,
the parameter sweeps, the stability battery, the environment and the settings — and, in
memory, the images, error maps and regions the page shows.

:func:`compare.analysis.compare_scene` computes it, every number the page shows
included; :mod:`compare.report` presents it (a folder) and :mod:`compare.notebook` shows
it in a notebook cell; ``results.json`` is its serialisation
(:meth:`SceneComparison.to_json`, :meth:`SceneComparison.from_json`). A study
(:mod:`compare.studies`) presents its aggregated rows as a :class:`StudyComparison`, so
:mod:`compare.report.build` is the only place that turns numbers into tables and
sentences. This module is data: it imports no renderer and no presentation (a comparison
read back from disk needs neither).

Rows are plain dicts (one per configuration), with the keys :mod:`compare.analysis`
documents: ``mode``, ``level``, ``triangles``, timings, and the metrics of
:data:`compare.metrics.METRICS` (linear RGB unless named; ``de2000_*`` is CIEDE2000).
"""

from __future__ import annotations

import dataclasses
import json
import os
from dataclasses import dataclass, field

import numpy as np

from localmodel._files import atomic_write, to_json

__all__ = ["FORMAT", "MODES", "TIERS", "ComparisonSettings", "SceneComparison", "StudyComparison"]

FORMAT = 1
"""Version of ``results.json``; bumped when a field changes meaning."""

MODES = ("flat", "gouraud", "phong")
TIERS = ("exact", "physical")


@dataclass(frozen=True)
class ComparisonSettings:
    """What a scene's comparison computes; validated once, here.

    ``tiers``: the references; ``"exact"`` is always needed (it is the shading error's
    reference). ``levels``: the tessellation levels to sweep (None:
    :func:`compare.analysis.default_levels`). ``sweeps``: ``((name, (value, ...)), ...)``
    parameter sweeps. ``stderr``: the physical reference's target standard error (None: a
    quarter of the model error). ``samples``: k×k sample rays per pixel everywhere.
    ``command``: the command line that reproduces it (shown on the page). ``opengl``:
    also time each configuration in real OpenGL, where a context exists. ``decompose``:
    with the physical tier, also say where the model error comes from
    (:func:`reference.decompose`).
    """

    tiers: tuple = TIERS
    modes: tuple = MODES
    levels: tuple | None = None
    sweeps: tuple = ()
    quick: bool = False
    stderr: float | None = None
    max_spp: int = 1024
    samples: int = 1
    command: str = ""
    opengl: bool = True
    decompose: bool = True

    def __post_init__(self):
        set_ = lambda k, v: object.__setattr__(self, k, v)  # noqa: E731  (frozen)
        set_("tiers", tuple(self.tiers))
        set_("modes", tuple(self.modes))
        set_("levels", None if self.levels is None else tuple(int(n) for n in self.levels))
        set_("sweeps", tuple((str(n), tuple(float(v) for v in vs)) for n, vs in self.sweeps))
        for t in self.tiers:
            if t not in TIERS:
                raise ValueError(f"unknown tier {t!r} (choose from {', '.join(TIERS)})")
        if "exact" not in self.tiers:
            raise ValueError("the exact tier is always needed: it is the shading error's reference "
                             "(ask for exact, or exact,physical)")
        for m in self.modes:
            if m not in MODES:
                raise ValueError(f"unknown mode {m!r} (choose from {', '.join(MODES)})")
        if not self.modes:
            raise ValueError("no shading mode to compare")
        if self.levels is not None and any(n < 3 for n in self.levels):
            raise ValueError("tessellation levels must be >= 3")
        if self.stderr is not None and not self.stderr > 0:
            raise ValueError(f"the physical reference's standard error must be > 0 (got {self.stderr})")
        if self.max_spp < 2:
            raise ValueError(f"the spp cap must be >= 2 (got {self.max_spp})")
        if self.samples < 1:
            raise ValueError(f"samples must be >= 1 (got {self.samples})")

    @property
    def physical(self) -> bool:
        return "physical" in self.tiers

    def to_json(self) -> dict:
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}

    @classmethod
    def from_json(cls, data: dict) -> ComparisonSettings:
        return cls(**{f.name: data[f.name] for f in dataclasses.fields(cls) if f.name in data})


# Fields of SceneComparison that hold arrays: kept in memory, not in results.json.
_ARRAYS = ("images", "maps", "regions", "variances")


@dataclass
class SceneComparison:
    """Everything one scene's comparison found.

    Attributes
    ----------
    scene : dict
        ``name``, ``source``, ``description``, ``parameters``, ``text`` (the scene as
        written, to reproduce it) and ``origin`` (:class:`localmodel.Origin` as plain data:
        ``format``, ``path``, ``chosen``, ``mapping``, ``notes``).
    settings : ComparisonSettings
    level : int or None
        The scene's own level (None: nothing to refine): its tessellation, or for meshes
        its triangle count.
    level_name : str
        What a level counts: "slices = stacks", "sides = rings", "grid" (the teapot's
        per patch), "triangles" (meshes), as :func:`compare.analysis.level_name` says.
    modes : list[dict]
        Each mode at the scene's own level against the exact tier.
    sweep, pareto, pareto_work, pareto_opengl, equal_quality : list[dict]
        The tessellation sweep's rows (against exact), its Pareto front against kernel
        time, against work (``flops_per_frame``) and against OpenGL's time (copies of rows
        of ``sweep``, cheapest first, with ``tied_with``: :func:`compare.rows.pareto_front`),
        and the cheapest configuration per mode and threshold (ties of time broken by work,
        :func:`compare.rows.equal_quality`).
    coarse_level : int or None
        The level whose images teach most (:func:`compare.rows.coarse_level`).
    level_limit : dict or None
        Why a mesh's sweep has fewer levels than asked (``triangles``, ``smallest``,
        ``levels``, ``asked``: :func:`compare.analysis.level_limit`), or None.
    references : list[dict]
        Per tier: ``tier``, ``integrator``, ``spp``, ``stderr`` (dict or None),
        ``seconds``, ``cached``, ``notes``.
    model_error : dict or None
        Exact against physical (physical tier only): its metrics (``rmse``,
        ``de2000_mean``, ...) and, with the decomposition (``settings.decompose``, not for a
        scene whose file is its own physical truth), where it comes from:
        ``order`` (the effects), ``parts`` (in order: ``part``, ``label``, ``rmse``,
        ``rmse_noise``, ``de2000_mean``, ``mean_luminance_change``, ``share``,
        ``within_noise``, ``sentence``, and ``orders`` where the part's order may change)
        and ``total`` (:class:`reference.ModelErrorDecomposition`); otherwise
        ``decomposition_note`` says why there is none.
    materials : list[dict]
        The fitted materials, one row per lit object (:class:`reference.MaterialsTable`):
        GL's shininess, the closed-form and fitted α (GGX, Beckmann), the residuals.
    totals, path_tracer, crossover : list[dict]
        The modes against physical (each also with ``rmse_debiased``, its RMSE less the
        reference's noise, :func:`compare.rows.debiased_rmse`, and ``model_share``, the
        model error's share of model² + shading²), the path tracer's own curve, the
        equal-time crossover (:func:`compare.rows.crossover`).
    parameter_sweeps : list[dict]
        ``{"name", "values", "rows"}`` per swept ``$parameter``.
    stability : dict or None
        ``{"rows", "summary", "worst"}`` of :func:`compare.stability.stability_table`.
    environment : dict
        Hardware, backend and versions.
    seconds : float
        Wall time of the comparison.
    images : dict[str, ndarray]
        In memory only: key → (H, W, 3) linear RGB; ``image_index`` says what each is
        (``kind`` "reference" with ``tier``, or "mode" with ``mode`` and ``level``).
    maps : dict[str, ndarray]
        In memory only: key → (H, W) per-pixel error; ``map_index`` says which
        (``image`` against ``against``, ``kind``: "de2000", "flip" or "relative").
    regions : dict[str, ndarray]
        In memory only: name → (H, W) bool (e.g. ``"highlight"``).
    variances : dict[str, ndarray]
        In memory only: image key → (H, W, 3) variance of that image's per-pixel estimate
        (``"physical"``: the physical reference's, linear RGB squared).

    Notes
    -----
    The arrays are also in a report folder's ``images.exr`` (images float32, maps half
    float): :meth:`load` reads them back when it is there.
    """

    scene: dict
    settings: ComparisonSettings
    level: int | None
    modes: list
    level_name: str = "slices = stacks"
    sweep: list = field(default_factory=list)
    pareto: list = field(default_factory=list)
    pareto_work: list = field(default_factory=list)
    pareto_opengl: list = field(default_factory=list)
    equal_quality: list = field(default_factory=list)
    coarse_level: int | None = None
    level_limit: dict | None = None
    references: list = field(default_factory=list)
    model_error: dict | None = None
    materials: list = field(default_factory=list)
    totals: list = field(default_factory=list)
    path_tracer: list = field(default_factory=list)
    crossover: list = field(default_factory=list)
    parameter_sweeps: list = field(default_factory=list)
    stability: dict | None = None
    environment: dict = field(default_factory=dict)
    seconds: float = 0.0
    image_index: list = field(default_factory=list)
    map_index: list = field(default_factory=list)
    images: dict = field(default_factory=dict, repr=False)
    maps: dict = field(default_factory=dict, repr=False)
    regions: dict = field(default_factory=dict, repr=False)
    variances: dict = field(default_factory=dict, repr=False)

    @property
    def name(self) -> str:
        return self.scene["name"]

    def reference(self, tier: str) -> dict | None:
        """The summary of the ``tier`` reference, or None."""
        return next((r for r in self.references if r["tier"] == tier), None)

    # ---- results.json ------------------------------------------------------------------

    def to_json(self) -> dict:
        """Plain JSON data: every field but the arrays (non-finite numbers become null)."""
        out = {"format": FORMAT}
        for f in dataclasses.fields(self):
            if f.name in _ARRAYS:
                continue
            value = getattr(self, f.name)
            out[f.name] = value.to_json() if isinstance(value, ComparisonSettings) else value
        return json.loads(to_json(out))

    @classmethod
    def from_json(cls, data: dict) -> SceneComparison:
        """A comparison read back from :meth:`to_json`'s data (without the arrays)."""
        if data.get("format") != FORMAT:
            raise ValueError(f"results.json: format {data.get('format')!r}, expected {FORMAT}")
        kw = {f.name: data[f.name] for f in dataclasses.fields(cls) if f.name in data and f.name not in _ARRAYS}
        kw["settings"] = ComparisonSettings.from_json(data["settings"])
        return cls(**kw)

    def save(self, folder: str | os.PathLike) -> str:
        """Write ``folder/results.json``; return its path."""
        return atomic_write(os.path.join(folder, "results.json"), json.dumps(self.to_json(), indent=1,
                                                                           ensure_ascii=False))

    @classmethod
    def load(cls, folder: str | os.PathLike, arrays: bool = True) -> SceneComparison:
        """Read ``folder/results.json`` (a report folder) and, with ``arrays`` and where the
        folder has one, its ``images.exr`` (:meth:`read_images`)."""
        with open(os.path.join(folder, "results.json"), encoding="utf-8") as f:
            comparison = cls.from_json(json.load(f))
        if arrays and os.path.isfile(os.path.join(folder, "images.exr")):
            comparison.read_images(os.path.join(folder, "images.exr"))
        return comparison

    def read_images(self, path: str | os.PathLike) -> None:
        """Fill ``images``, ``maps``, ``variances`` and ``regions`` from a report's
        ``images.exr`` (float32, as written; regions as bool), by the layer index its header
        holds (the OpenEXR library, :func:`localmodel.imageio.read_exr_layers`)."""
        from localmodel.imageio import read_exr_layers

        layers, metadata = read_exr_layers(path)
        index = json.loads(metadata.get("shadecmp", "{}")).get("layers", {})
        for name, where in index.items():
            if name in layers and where["array"] in _ARRAYS:
                value = layers[name]
                getattr(self, where["array"])[where["key"]] = value > 0.5 if where["array"] == "regions" else value

    def add_image(self, key: str, image: np.ndarray, **index) -> None:
        self.images[key] = image
        self.image_index.append({"key": key, **index})

    def add_map(self, key: str, values: np.ndarray, **index) -> None:
        self.maps[key] = values
        self.map_index.append({"key": key, **index})


@dataclass
class StudyComparison:
    """A study's results as :mod:`compare.report.build` presents them.

    ``scenes``: per study scene, a dict ``{"label", "tiers", "grid", "primary_tier",
    "groups": [{"timing", "rows", "pareto", "pareto_work", "equal_quality"}], "rows",
    "model_error"}`` (``pareto_work``: the front against work, lighting flops per frame),
    rows aggregated over the grid points per (mode, level) by :mod:`compare.studies`;
    ``evaluations``: every evaluation row; ``tasks``, ``failures``, ``lost_workers``,
    ``machines``, ``variant``, ``executor``, ``references``: how it ran.
    """

    name: str
    description: str
    metrics: tuple
    thresholds: tuple
    scenes: list
    evaluations: list
    tasks: dict
    failures: list
    lost_workers: list
    machines: list
    variant: dict
    executor: str
    references: list
    environment: dict
    command: str
    text: str
    grid_names: list = field(default_factory=list)
