"""``shadecmp study``: parameter studies from a TOML description, on one machine or a Dask cluster.

A study crosses scenes × parameter grids × tessellation levels × shading modes × reference
tiers. Each cell is one *task* a worker can redo on its own:

- ``reference`` — one reference (exact or physical) of one scene at one grid point
  (:func:`reference.render`; the references do not depend on the tessellation, so one
  serves every level, as in :func:`compare.study.tessellation_sweep`);
- ``evaluate`` — one mode at one tessellation level against one reference
  (:func:`compare.study.evaluate_modes` with that single mode: render, time, measure);
- ``model_error`` — exact against physical at one grid point
  (:func:`compare.study.model_error`), when a scene has both tiers.

Every task has a content key: the SHA-256 of everything that affects its result (the
scene's :meth:`~localmodel.Scene.to_dict` without its ``source``, the mode, level, tier,
the reference's key and quality settings, precision, samples, timing runs, and
:func:`reference.cache.versions` with the variant the workers run). A finished task is one
JSON file ``DIR/tasks/<key>.json`` (a reference also ``DIR/tasks/<key>.npz``, in the
reference cache's checksummed format), written beside its name and renamed into place. A
restarted study loads every file whose key it needs and runs only the rest; a file of
other settings has another name, so results of different settings never mix.

Execution (:func:`run_study`): Dask distributed — a ``LocalCluster`` sized to the machine
by default (processes, one thread each), ``scheduler="tcp://..."`` for a real cluster —
or, with ``workers=0``, this process alone (no Dask; the same task functions in plan
order). Each worker sets its Mitsuba variant once (a Dask ``WorkerPlugin``, before Dr.Jit
is imported there). Results travel back to the client, which writes the files, so the
workers need no shared folder (``cache_dir`` names a reference cache every worker sees, if
there is one). A task whose worker dies is rescheduled by Dask (the lost workers and the
tasks they held are reported); a task that raises is resubmitted ``retries`` times and
every failed attempt is reported. Results are identical whatever the executor, except the
fields in :data:`TIMING_FIELDS` and :data:`RUN_FIELDS`.

Output: ``DIR/index.html`` (:func:`compare.html.write_report`: tables, error against each
parameter, against tessellation, against time with the Pareto front per scene),
``DIR/results.csv`` (one row per evaluation and model error) and ``DIR/results.json`` (the
settings, versions, variant, machines, task counts, failures, lost workers, references).

The study file (TOML; every field but ``scenes`` optional)::

    name = "sphere-shininess"             # the report's title (default: the file's stem)
    description = "..."
    modes = ["flat", "gouraud", "phong"]   # default: all three
    tiers = ["exact"]                      # "exact" and/or "physical" (default ["exact"])
    tessellation = [8, 16, 32]             # levels of every lit sphere/torus (default: the scene's own)
    metrics = ["de2000_mean", "rmse"]      # reported and plotted; the first (an error: lower is
                                           # better) ranks the Pareto front
    thresholds = [1.0, 2.3]                # equal-quality table on the first metric (default: [1.0,
                                           # 2.3] for de2000_*, none otherwise)
    precision = "float32"                  # or "float64"
    samples = 1                            # k×k sample rays per pixel everywhere
    runs = 5                               # warm timing runs per evaluation (median reported)

    [reference]                            # the physical tier's quality (the exact tier has none)
    spp = 64                               # exactly this many paths per sample ray, or
    stderr = 0.005                         # adaptive: RMS standard error over lit pixels
    max_spp = 1024                         # cap of the adaptive render
    min_spp = 16
    seed = 0

    [grid]                                 # crossed with every scene (a scene's own grid adds to it)
    shininess = [5, 40, 100]               # a list of values
    spin_angle = "0:360:15"                # or start:stop:step, stop excluded (as range)

    [[scenes]]
    scene = "seed-example-2"               # a built-in name or a TOML file (relative to this file)
    label = "sphere"                       # unique name in the report (default: the scene's name)
    set = { spin_angle = 30.0 }            # fixed $parameters
    edit = { "camera.width" = 96, "camera.height" = 96 }   # fixed document edits (paths below)
    grid = { "lights[0].position" = [[0, 0, 1.5, 1], [0, 1, 1.5, 1]] }
    modes = [...]                          # this scene's own modes, tiers, tessellation
    tiers = [...]
    tessellation = [...]

A grid or ``edit`` name is, in this order: a ``$parameter`` the scene declares
(``spin_angle``); a material field of every lit object (``shininess``, ``ambient``,
``diffuse``, ``specular``, ``emission``; a number for a colour means grey); or a path into
the scene document (``objects[0].material.shininess``, ``lights[1].position``,
``camera.width``). A scene may also be given as a plain string in ``scenes = [...]``.
Bad input raises :class:`StudyError`, one line naming the file, the field and the rule.
"""

from __future__ import annotations

import csv
import difflib
import hashlib
import io
import itertools
import json
import math
import os
import re
import shlex
import socket
import statistics
import sys
import tempfile
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field

import tomllib

__all__ = [
    "FORMAT",
    "METRICS",
    "RUN_FIELDS",
    "TIMING_FIELDS",
    "VARIANTS",
    "Plan",
    "ResultStore",
    "Study",
    "StudyError",
    "StudyScene",
    "Task",
    "add_parser",
    "default_workers",
    "load_study",
    "main",
    "plan_study",
    "resolve_variant",
    "run",
    "run_study",
]

FORMAT = 1
"""Bumped whenever a task's stored result changes meaning (part of every key)."""

VARIANTS = ("llvm_ad_rgb", "cuda_ad_rgb", "auto")

METRICS = {"rmse": "min", "mae": "min", "relmse": "min", "smape": "min", "psnr": "max", "ssim": "max",
           "de2000_mean": "min", "de2000_p95": "min", "de2000_above_jnd": "min", "flip_mean": "min",
           "max_error": "min"}
"""Metrics a study may report (:func:`compare.metrics.metrics`) and which way is better."""

TIMING_FIELDS = ("first_s", "shade_ms", "shade_ms_min", "shade_ms_max", "visibility_s", "setup_s", "frame_ms",
                 "seconds")
"""Result fields that are measured times: they differ between runs of the same task."""

RUN_FIELDS = ("host", "hardware", "pid", "worker", "threads", "reused", "attempts", "finished")
"""Result fields that say where and when a task ran: they differ between runs too."""

MATERIAL_FIELDS = ("shininess", "ambient", "diffuse", "specular", "emission")
_TOP_KEYS = ["name", "description", "modes", "tiers", "tessellation", "metrics", "thresholds", "precision",
             "samples", "runs", "reference", "grid", "scenes"]
_SCENE_KEYS = ["scene", "label", "set", "edit", "grid", "modes", "tiers", "tessellation"]
_REFERENCE_KEYS = ["spp", "stderr", "max_spp", "min_spp", "seed"]
_MODES = ("flat", "gouraud", "phong")
_TIERS = ("exact", "physical")
_TESSELLATION = {"sphere": ("slices", "stacks"), "torus": ("sides", "rings")}     # as compare.study
_SEGMENT = re.compile(r"^([A-Za-z_][A-Za-z0-9_]*)((?:\[\d+\])*)$")


class StudyError(ValueError):
    """A study description (or a command-line value) that breaks a rule.

    Like :class:`localmodel.SceneError`: the message names the source, the field and the
    rule, e.g. ``study.toml: scenes[0].grid.shininess: values must be numbers (got 'x')``.
    Attributes ``source``, ``field`` and ``rule``.
    """

    def __init__(self, source: str, field: str, rule: str):
        self.source, self.field, self.rule = source, field, rule
        where = f"{source}: {field}" if field else source
        super().__init__(f"{where}: {rule}")


# ---- Study description -----------------------------------------------------------------

@dataclass(frozen=True, eq=False)
class StudyScene:
    """One scene of a study: its base scene (``set`` and ``edit`` applied), its grid and
    what it is evaluated with.

    ``grid``: ``((name, (value, ...)), ...)`` in declaration order; ``targets``: name →
    ``"parameter"`` | ``"material"`` | ``"path"``; ``levels``: tessellation levels, or
    ``(None,)`` for the scene's own.
    """

    label: str
    source: str
    scene: object            # localmodel.Scene
    set: Mapping
    edit: Mapping
    grid: tuple
    targets: Mapping
    modes: tuple
    tiers: tuple
    levels: tuple

    def points(self) -> list[dict]:
        """Every grid point as ``{name: value}`` (the cross product, first name slowest)."""
        names = [n for n, _ in self.grid]
        return [dict(zip(names, combo)) for combo in itertools.product(*(v for _, v in self.grid))]


@dataclass(frozen=True, eq=False)
class Study:
    """A validated study (:func:`load_study`). ``quality``: the physical tier's settings
    (``spp`` or ``stderr``, ``max_spp``, ``min_spp``, ``seed``)."""

    name: str
    description: str
    source: str
    text: str | None
    scenes: tuple
    metrics: tuple
    thresholds: tuple
    precision: str
    samples: int
    runs: int
    quality: Mapping

    @property
    def flip(self) -> bool:
        """Whether the evaluations compute FLIP and SSIM (the slowest metrics)."""
        return any(m in ("flip_mean", "ssim") for m in self.metrics)

    def settings(self) -> dict:
        """The study as plain data (the results sidecar records it)."""
        return {"name": self.name, "description": self.description, "source": self.source,
                "metrics": list(self.metrics), "thresholds": list(self.thresholds), "precision": self.precision,
                "samples": self.samples, "runs": self.runs, "reference": dict(self.quality),
                "scenes": [{"label": s.label, "scene": s.source, "set": dict(s.set), "edit": dict(s.edit),
                            "grid": {n: list(v) for n, v in s.grid}, "targets": dict(s.targets),
                            "modes": list(s.modes), "tiers": list(s.tiers), "tessellation": list(s.levels)}
                           for s in self.scenes]}


def _typename(v) -> str:
    return {bool: "a boolean", int: "an integer", float: "a number", str: "a string", list: "an array",
            dict: "a table"}.get(type(v), type(v).__name__)


def _unknown(source: str, where: str, table: Mapping, allowed: Sequence[str]) -> None:
    for key in table:
        if key not in allowed:
            close = difflib.get_close_matches(str(key), allowed, n=1)
            hint = f"; did you mean {close[0]!r}?" if close else ""
            raise StudyError(source, f"{where}{'.' if where else ''}{key}",
                             f"unknown field{hint} (expected one of: {', '.join(allowed)})")


def _is_number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _choices(source, where, value, choices) -> tuple:
    if isinstance(value, str):
        value = [value]
    if not isinstance(value, list) or not value:
        raise StudyError(source, where, f"must be a non-empty array of {', '.join(map(repr, choices))} "
                                        f"(got {value!r})")
    for v in value:
        if v not in choices:
            close = difflib.get_close_matches(str(v), list(choices), n=1)
            hint = f"; did you mean {close[0]!r}?" if close else ""
            raise StudyError(source, where, f"unknown {v!r}{hint} (choose from {', '.join(choices)})")
    if len(set(value)) != len(value):
        raise StudyError(source, where, f"lists a value twice ({value!r})")
    return tuple(value)


def _levels(source, where, value) -> tuple:
    if not isinstance(value, list) or not value:
        raise StudyError(source, where, f"must be a non-empty array of integers >= 3 (got {value!r})")
    for v in value:
        if not isinstance(v, int) or isinstance(v, bool) or v < 3:
            raise StudyError(source, where, f"levels must be integers >= 3 (got {v!r})")
    if len(set(value)) != len(value):
        raise StudyError(source, where, f"lists a level twice ({value!r})")
    return tuple(value)


def _integer(source, where, value, minimum) -> int:
    if not isinstance(value, int) or isinstance(value, bool) or value < minimum:
        raise StudyError(source, where, f"must be an integer >= {minimum} (got {value!r})")
    return value


def _flatten(table: Mapping, prefix: str = "") -> dict:
    """``{"camera": {"width": 48}}`` (TOML's dotted keys) → ``{"camera.width": 48}``."""
    out = {}
    for k, v in table.items():
        name = f"{prefix}.{k}" if prefix else str(k)
        if isinstance(v, Mapping):
            out.update(_flatten(v, name))
        else:
            out[name] = v
    return out


def _parse_path(source, where, path: str) -> list:
    """``"objects[0].material.shininess"`` → ``["objects", 0, "material", "shininess"]``."""
    out = []
    for part in path.split("."):
        m = _SEGMENT.match(part)
        if not m:
            raise StudyError(source, where, f"{path!r} is not a document path (expected names and [index], "
                                            "e.g. objects[0].material.shininess)")
        out.append(m.group(1))
        out += [int(i) for i in re.findall(r"\[(\d+)\]", m.group(2))]
    return out


def _set_path(doc: dict, path: list, value, fail: Callable[[str], None]) -> None:
    node = doc
    for i, step in enumerate(path):
        last = i == len(path) - 1
        here = "".join(f"[{s}]" if isinstance(s, int) else f".{s}" for s in path[:i + 1]).lstrip(".")
        if isinstance(step, int):
            if not isinstance(node, list):
                fail(f"{here}: the scene has no array there")
            if step >= len(node):
                fail(f"{here}: index out of range (the scene has {len(node)})")
        else:
            if not isinstance(node, dict):
                fail(f"{here}: the scene has no table there")
            if not last and step not in node:
                node[step] = [] if isinstance(path[i + 1], int) else {}
        if last:
            node[step] = value
        else:
            node = node[step]


def _grid_values(source, where, raw) -> tuple:
    """A grid entry: an array of numbers or of number arrays, or ``"start:stop:step"``."""
    if isinstance(raw, str):
        try:
            _, values = _parse_range(raw)
        except ValueError:
            raise StudyError(source, where, f"{raw!r}: expected start:stop:step (stop excluded, nonzero step, "
                                            "at most 10000 values) or an array of values") from None
        return tuple(values)
    if not isinstance(raw, list) or not raw:
        raise StudyError(source, where, f"must be a non-empty array of values or \"start:stop:step\" "
                                        f"(got {_typename(raw)})")
    out = []
    for v in raw:
        if _is_number(v):
            out.append(v)
        elif isinstance(v, list) and v and all(_is_number(x) for x in v):
            out.append(tuple(v))
        else:
            raise StudyError(source, where, f"values must be finite numbers or arrays of them (got {v!r})")
    if len(set(out)) != len(out):
        raise StudyError(source, where, f"lists a value twice ({raw!r})")
    return tuple(out)


def _parse_range(text: str) -> tuple[str, list[float]]:
    """``start:stop:step`` with :func:`compare.study.parse_sweep`'s rules (stop excluded)."""
    parts = text.split(":")
    if len(parts) != 3:
        raise ValueError(text)
    start, stop, step = (float(p) for p in parts)
    if step == 0 or not all(math.isfinite(x) for x in (start, stop, step)):
        raise ValueError(text)
    count = math.ceil((stop - start) / step - 1e-9)
    if count <= 0 or count > 10000:
        raise ValueError(text)
    return "", [start + i * step for i in range(count)]


def _target(scene, name: str) -> str:
    if name in scene.parameters:
        return "parameter"
    if name in MATERIAL_FIELDS:
        return "material"
    if "." in name or "[" in name:
        return "path"
    return ""


def _apply(scene, values: Mapping, targets: Mapping, source: str, where: str):
    """``scene`` with ``values`` (name → value) applied through their targets; a new,
    validated Scene. Loading errors become StudyErrors naming ``where``."""
    import localmodel as lm

    doc = scene.document
    params = {}

    def fail(rule):
        raise StudyError(source, where, rule)

    for name, value in values.items():
        kind = targets[name]
        if kind == "parameter":
            if not _is_number(value):
                fail(f"{name}: a $parameter takes a number (got {value!r})")
            params[name] = float(value)
        elif kind == "material":
            if name != "shininess" and _is_number(value):
                value = [float(value)] * 3            # a number for a colour: grey
            lit = [o for o in doc["objects"] if o.get("lit", True) is not False]
            if not lit:
                fail(f"{name}: the scene has no lit object whose material it could set")
            for obj in lit:
                for side in ("material", "back"):
                    if side == "material" or isinstance(obj.get("back"), Mapping):
                        if not isinstance(obj.get(side, {}), Mapping):
                            fail(f"{name}: an object's {side} is not a table")
                        obj.setdefault(side, {})[name] = list(value) if isinstance(value, tuple) else value
        else:
            _set_path(doc, _parse_path(source, where, name), list(value) if isinstance(value, tuple) else value,
                      lambda rule, name=name: fail(f"{name}: {rule}"))
    try:
        return scene.edited(doc, **params)
    except lm.SceneError as e:
        raise StudyError(source, where, str(e)) from None


def load_study(source: str | os.PathLike | Mapping) -> Study:
    """Load and validate a study description.

    Parameters
    ----------
    source
        A TOML file (scene paths in it are relative to its folder) or a dict of the same
        structure (scene paths relative to the current folder).

    Returns
    -------
    Study
        Every scene loaded (``set`` and ``edit`` applied) and every grid name resolved;
        the grid points themselves are built by :func:`plan_study`.

    Raises
    ------
    StudyError
        The first rule broken, naming the file, the field and the rule; scene errors
        (from :func:`localmodel.load_scene`) are wrapped with the study field they came from.
    """
    import localmodel as lm

    text = None
    if isinstance(source, Mapping):
        doc, src, base = dict(source), "<dict>", os.getcwd()
    else:
        src = os.fspath(source)
        try:
            with open(src, "rb") as f:
                text = f.read().decode("utf-8")
        except FileNotFoundError:
            raise StudyError(src, "", "no such study file") from None
        except (OSError, UnicodeDecodeError) as e:
            raise StudyError(src, "", f"cannot be read as UTF-8 text ({e})") from None
        try:
            doc = tomllib.loads(text)
        except tomllib.TOMLDecodeError as e:
            raise StudyError(src, "", f"malformed TOML: {e}") from None
        base = os.path.dirname(os.path.abspath(src))
    _unknown(src, "", doc, _TOP_KEYS)

    name = doc.get("name", os.path.splitext(os.path.basename(src))[0] if src != "<dict>" else "study")
    if not isinstance(name, str) or not name.strip():
        raise StudyError(src, "name", f"must be a non-empty string (got {name!r})")
    description = doc.get("description", "")
    if not isinstance(description, str):
        raise StudyError(src, "description", f"must be a string (got {_typename(description)})")
    modes = _choices(src, "modes", doc.get("modes", list(_MODES)), _MODES)
    tiers = _choices(src, "tiers", doc.get("tiers", ["exact"]), _TIERS)
    levels = _levels(src, "tessellation", doc["tessellation"]) if "tessellation" in doc else (None,)
    metrics = _choices(src, "metrics", doc.get("metrics", ["de2000_mean", "rmse"]), tuple(METRICS))
    if METRICS[metrics[0]] != "min":
        raise StudyError(src, "metrics", f"the first metric ranks the Pareto front and must be an error (lower "
                                         f"is better), not {metrics[0]!r}")
    if "thresholds" in doc:
        th = doc["thresholds"]
        if not isinstance(th, list) or not all(_is_number(t) and t > 0 for t in th):
            raise StudyError(src, "thresholds", f"must be an array of positive numbers (got {th!r})")
        thresholds = tuple(float(t) for t in th)
    else:
        thresholds = (1.0, 2.3) if metrics[0].startswith("de2000") else ()
    precision = doc.get("precision", "float32")
    if precision not in ("float32", "float64"):
        raise StudyError(src, "precision", f"must be 'float32' or 'float64' (got {precision!r})")
    samples = _integer(src, "samples", doc.get("samples", 1), 1)
    runs = _integer(src, "runs", doc.get("runs", 5), 1)

    ref = doc.get("reference", {})
    if not isinstance(ref, Mapping):
        raise StudyError(src, "reference", f"must be a table (got {_typename(ref)})")
    _unknown(src, "reference", ref, _REFERENCE_KEYS)
    if "spp" in ref and "stderr" in ref:
        raise StudyError(src, "reference", "give spp (an exact count) or stderr (adaptive), not both")
    quality: dict = {"seed": _integer(src, "reference.seed", ref.get("seed", 0), 0)}
    if "spp" in ref:
        quality["spp"] = _integer(src, "reference.spp", ref["spp"], 2)
        for k in ("max_spp", "min_spp"):
            if k in ref:
                raise StudyError(src, f"reference.{k}", "applies to the adaptive render (stderr) only, not with spp")
    else:
        e = ref.get("stderr", 0.005)
        if not _is_number(e) or e <= 0:
            raise StudyError(src, "reference.stderr", f"must be a number > 0 (got {e!r})")
        quality["stderr"] = float(e)
        quality["max_spp"] = _integer(src, "reference.max_spp", ref.get("max_spp", 1024), 2)
        quality["min_spp"] = _integer(src, "reference.min_spp", ref.get("min_spp", 16), 2)
        if quality["min_spp"] > quality["max_spp"]:
            raise StudyError(src, "reference.min_spp", f"must be at most max_spp = {quality['max_spp']} "
                                                       f"(got {quality['min_spp']})")

    grid = doc.get("grid", {})
    if not isinstance(grid, Mapping):
        raise StudyError(src, "grid", f"must be a table (got {_typename(grid)})")
    grid = {n: _grid_values(src, f"grid.{n}", v) for n, v in _flatten(grid).items()}

    entries = doc.get("scenes")
    if entries is None:
        raise StudyError(src, "scenes", "a study needs at least one scene: [[scenes]] scene = \"NAME or file.toml\"")
    if not isinstance(entries, list) or not entries:
        raise StudyError(src, "scenes", f"must be a non-empty array of scene names or tables (got {entries!r})")
    scenes, labels = [], set()
    for i, entry in enumerate(entries):
        where = f"scenes[{i}]"
        if isinstance(entry, str):
            entry = {"scene": entry}
        if not isinstance(entry, Mapping):
            raise StudyError(src, where, f"must be a scene name or a table (got {_typename(entry)})")
        _unknown(src, where, entry, _SCENE_KEYS)
        name_or_path = entry.get("scene")
        if not isinstance(name_or_path, str) or not name_or_path:
            raise StudyError(src, f"{where}.scene", f"must be a built-in scene name or a TOML file (got "
                                                    f"{name_or_path!r})")
        scene_src = name_or_path if os.path.isabs(name_or_path) else os.path.join(base, name_or_path)
        if not os.path.exists(scene_src):
            scene_src = name_or_path       # a built-in name (or load_scene's message, with its hint)
        fixed = entry.get("set", {})
        if not isinstance(fixed, Mapping):
            raise StudyError(src, f"{where}.set", f"must be a table of $parameter values (got {_typename(fixed)})")
        for k, v in fixed.items():
            if not _is_number(v):
                raise StudyError(src, f"{where}.set.{k}", f"must be a finite number (got {v!r})")
        try:
            scene = lm.load_scene(scene_src, **{k: float(v) for k, v in fixed.items()})
        except lm.SceneError as e:
            raise StudyError(src, f"{where}.scene" if not fixed else f"{where}", str(e)) from None
        edit = entry.get("edit", {})
        if not isinstance(edit, Mapping):
            raise StudyError(src, f"{where}.edit", f"must be a table of document paths (got {_typename(edit)})")
        edit = _flatten(edit)
        if edit:
            targets = {}
            for k in edit:
                t = _target(scene, k)
                if t == "parameter":
                    raise StudyError(src, f"{where}.edit.{k}", "is a $parameter of the scene: give it in set")
                if not t:
                    raise StudyError(src, f"{where}.edit.{k}", "is not a document path (e.g. camera.width, "
                                                              "objects[0].material.shininess) or a material field")
                targets[k] = t
            scene = _apply(scene, edit, targets, src, f"{where}.edit")

        own = entry.get("grid", {})
        if not isinstance(own, Mapping):
            raise StudyError(src, f"{where}.grid", f"must be a table (got {_typename(own)})")
        own = {n: _grid_values(src, f"{where}.grid.{n}", v) for n, v in _flatten(own).items()}
        merged = {**grid, **own}
        targets = {}
        for n in merged:
            t = _target(scene, n)
            if not t:
                field_ = f"{where}.grid.{n}" if n in own else f"grid.{n}"
                known = ", ".join(scene.parameters) or "none"
                raise StudyError(src, field_, f"is not a $parameter of scene {scene.name} (it has: {known}), a "
                                              f"material field ({', '.join(MATERIAL_FIELDS)}), or a document path "
                                              "such as objects[0].material.shininess")
            targets[n] = t
        s_modes = _choices(src, f"{where}.modes", entry["modes"], _MODES) if "modes" in entry else modes
        s_tiers = _choices(src, f"{where}.tiers", entry["tiers"], _TIERS) if "tiers" in entry else tiers
        s_levels = _levels(src, f"{where}.tessellation", entry["tessellation"]) if "tessellation" in entry \
            else levels
        if s_levels != (None,):
            from .study import tessellated_objects

            lit = tessellated_objects(scene)
            if not lit:
                raise StudyError(src, f"{where}.tessellation" if "tessellation" in entry else "tessellation",
                                 f"scene {scene.name} has no lit sphere or torus to tessellate")
            doc = scene.document
            for k in lit:
                for key in _TESSELLATION[scene.objects[k].shape]:
                    value = doc["objects"][k].get(key)
                    pname = value[1:] if isinstance(value, str) and value.startswith("$") else key
                    if pname in merged:
                        raise StudyError(src, f"{where}.grid.{pname}" if pname in own else f"grid.{pname}",
                                         f"sets objects[{k}].{key}, which the tessellation levels set too: give "
                                         "the levels in tessellation only")
        label = entry.get("label", scene.name)
        if not isinstance(label, str) or not label.strip():
            raise StudyError(src, f"{where}.label", f"must be a non-empty string (got {label!r})")
        if label in labels:
            raise StudyError(src, f"{where}.label", f"{label!r} is used by another scene; give each a label")
        labels.add(label)
        scenes.append(StudyScene(label=label, source=name_or_path, scene=scene, set=dict(fixed), edit=edit,
                                 grid=tuple(merged.items()), targets=targets, modes=s_modes, tiers=s_tiers,
                                 levels=s_levels))
    return Study(name=name.strip(), description=description, source=src, text=text, scenes=tuple(scenes),
                 metrics=metrics, thresholds=thresholds, precision=precision, samples=samples, runs=runs,
                 quality=quality)


# ---- Plan: tasks and their content keys -------------------------------------------------

@dataclass(eq=False)
class Task:
    """One unit a worker can redo.

    ``key``: SHA-256 of ``spec`` (what affects the result); ``payload``: what the worker
    needs (the scene's recipe, mode, ...); ``deps``: keys of the references it consumes;
    ``entries``: where it appears in the study (scene label, grid point, tier, mode, level;
    one task may serve several, e.g. two scene entries that resolve to the same scene).
    """

    key: str
    kind: str
    spec: dict
    payload: dict
    deps: tuple = ()
    entries: list = field(default_factory=list)

    @property
    def title(self) -> str:
        e = self.entries[0] if self.entries else {}
        parts = [self.kind, e.get("scene", ""), e.get("tier", "")]
        if self.kind == "evaluate":
            parts += [e.get("mode", ""), f"level {e.get('level')}"]
        point = e.get("point") or {}
        if point:
            parts.append(", ".join(f"{k}={_show(v)}" for k, v in point.items()))
        return " ".join(p for p in parts if p)


@dataclass(eq=False)
class Plan:
    """Every task of a study, in execution order (references before what uses them)."""

    study: Study
    variant: str
    versions: dict
    tasks: dict          # key → Task, insertion-ordered

    def __len__(self) -> int:
        return len(self.tasks)


def _show(v) -> str:
    if isinstance(v, (list, tuple)):
        return "(" + ", ".join(_show(x) for x in v) + ")"
    return f"{v:g}" if isinstance(v, float) else str(v)


def _canonical(obj) -> str:
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), default=_json_default, allow_nan=True)


def _json_default(o):
    import numpy as np

    if isinstance(o, (np.floating, np.integer, np.bool_)):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, (set, frozenset)):
        return sorted(o)
    return str(o)


def _plain(o):
    """JSON-able data: numpy scalars and arrays as Python values, tuples as lists,
    non-finite floats as None (standard JSON)."""
    import numpy as np

    if isinstance(o, (np.floating, np.integer, np.bool_)):
        o = o.item()
    if isinstance(o, float):
        return o if math.isfinite(o) else None
    if isinstance(o, Mapping):
        return {str(k): _plain(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_plain(v) for v in o]
    if isinstance(o, np.ndarray):
        return _plain(o.tolist())
    return o


def _key(spec: dict) -> str:
    return hashlib.sha256(_canonical(spec).encode()).hexdigest()


def _content(scene) -> dict:
    """The scene's :meth:`to_dict` without ``source``: its content, not where it was read
    from (a study file moved elsewhere keeps its results)."""
    d = scene.to_dict()
    d.pop("source", None)
    return d


def _recipe(scene) -> dict:
    """What a worker needs to build ``scene`` again: its document, parameter values and,
    for a built-in, its name (mesh paths made absolute for the rest)."""
    doc = scene.document
    doc.setdefault("name", scene.name)
    if scene.source.startswith("builtin:"):
        return {"builtin": scene.source.split(":", 1)[1], "document": doc, "parameters": dict(scene.parameters)}
    base = scene.base_dir or os.getcwd()
    for obj in doc.get("objects", []):
        if isinstance(obj, dict) and obj.get("shape") == "mesh":
            for k in ("path", "reference"):
                p = obj.get(k)
                if isinstance(p, str) and not p.startswith("$") and not os.path.isabs(p):
                    obj[k] = os.path.join(base, p)
    return {"builtin": None, "document": doc, "parameters": dict(scene.parameters)}


def _quality(study: Study, tier: str) -> dict:
    return dict(study.quality) if tier == "physical" else {}


def plan_study(study: Study, variant: str = "llvm_ad_rgb") -> Plan:
    """Every task of ``study`` with its content key, for workers running ``variant``.

    Builds (and so validates) the scene of every grid point and level; a point that breaks
    a scene rule raises :class:`StudyError` naming the scene and the point, before anything
    runs.
    """
    from reference.cache import versions as _versions

    from . import study as study_mod

    vers = {**_versions(), "variant": variant, "study_format": FORMAT}
    tasks: dict[str, Task] = {}

    def add(kind, spec, payload, deps, entry):
        spec = {"kind": kind, **spec, "versions": vers}
        key = _key(spec)
        if key not in tasks:
            tasks[key] = Task(key=key, kind=kind, spec=spec, payload={"kind": kind, "key": key, "variant": variant,
                                                                      **payload}, deps=tuple(deps))
        tasks[key].entries.append(entry)
        return key

    for sc in study.scenes:
        for point in sc.points():
            where = f"{sc.label} at " + (", ".join(f"{k}={_show(v)}" for k, v in point.items()) or "its own settings")
            scene = _apply(sc.scene, point, sc.targets, study.source, where) if point else sc.scene
            content, recipe = _content(scene), _recipe(scene)
            base = {"scene": sc.label, "scene_name": scene.name, "point": point}
            refs = {}
            for tier in sc.tiers:
                refs[tier] = add("reference", {"scene": content, "tier": tier, "quality": _quality(study, tier),
                                               "samples": study.samples},
                                 {"recipe": recipe, "level": None, "scene_hash": _key(content), "tier": tier,
                                  "quality": _quality(study, tier), "samples": study.samples},
                                 (), {**base, "tier": tier})
            if set(sc.tiers) == set(_TIERS):
                add("model_error", {"exact": refs["exact"], "physical": refs["physical"]},
                    {"clamped": scene.options.clamp, "tier": "physical"}, (refs["exact"], refs["physical"]),
                    {**base, "tier": "physical", "mode": "exact"})
            for level in sc.levels:
                if level is None:
                    lv_scene = scene
                else:
                    try:
                        lv_scene = study_mod.with_tessellation(scene, level)
                    except ValueError as e:  # a SceneError: e.g. a level a $parameter cannot take
                        raise StudyError(study.source, f"{where}, tessellation {level}", str(e)) from None
                lv_content = _content(lv_scene)
                for tier in sc.tiers:
                    for mode in sc.modes:
                        add("evaluate", {"scene": lv_content, "mode": mode, "level": level, "tier": tier,
                                         "reference": refs[tier], "precision": study.precision,
                                         "samples": study.samples, "runs": study.runs, "flip": study.flip},
                            {"recipe": recipe, "level": level, "scene_hash": _key(lv_content), "tier": tier,
                             "mode": mode, "precision": study.precision, "samples": study.samples,
                             "runs": study.runs, "flip": study.flip},
                            (refs[tier],), {**base, "tier": tier, "mode": mode, "level": level})
    # references first, then what uses them (the dict keeps that order within each kind)
    order = {"reference": 0, "model_error": 1, "evaluate": 2}
    ordered = dict(sorted(tasks.items(), key=lambda kv: order[kv[1].kind]))
    return Plan(study=study, variant=variant, versions=vers, tasks=ordered)


# ---- Worker side -----------------------------------------------------------------------

def _ensure_variant(variant: str) -> str:
    """Select ``variant`` in this process before Dr.Jit is imported (``$SHADECMP_VARIANT``,
    read by :mod:`localmodel._platform`); fail clearly when the process already runs another."""
    if "localmodel._platform" not in sys.modules:
        os.environ["SHADECMP_VARIANT"] = variant
    from localmodel import _platform

    if _platform.VARIANT != variant:
        raise RuntimeError(f"this process already runs the Mitsuba variant {_platform.VARIANT} but the study asks "
                           f"for {variant}: start it (or its Dask workers) with SHADECMP_VARIANT={variant}")
    return variant


def _worker_info() -> dict:
    from localmodel._platform import VARIANT, dr

    address = None
    try:
        from distributed import get_worker

        address = get_worker().address
    except (ImportError, ValueError):
        pass
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    from .timing import cpu_name     # localmodel (and so the variant) is already set up here

    return {"host": socket.gethostname(), "hardware": f"{cpu_name()}, {cores} cores", "pid": os.getpid(),
            "worker": address, "variant": VARIANT, "threads": dr.thread_count()}


def _trace(path: str | None, event: str, payload: dict, **extra) -> None:
    """Append one JSON line to ``path`` (a file every worker can write): a debugging and
    testing aid that records each task's start and end, with the process that ran it."""
    if not path:
        return
    line = json.dumps({"event": event, "key": payload["key"], "kind": payload["kind"], "tier": payload.get("tier"),
                       "mode": payload.get("mode"), "level": payload.get("level"), "pid": os.getpid(),
                       "host": socket.gethostname(), "time": time.time(), **extra})
    with open(path, "a") as f:
        f.write(line + "\n")


def _build_scene(recipe: dict, level):
    import localmodel as lm

    from . import study as study_mod

    if recipe["builtin"]:
        scene = lm.load_scene(recipe["builtin"]).edited(recipe["document"], **recipe["parameters"])
    else:
        scene = lm.load_scene(recipe["document"], **recipe["parameters"])
    return study_mod.with_tessellation(scene, level) if level is not None else scene


def _execute(payload: dict, *deps, cache_dir=None, trace: str | None = None) -> dict:
    """Run one task (in a Dask worker or in this process); returns its result.

    ``deps``: the results of the reference tasks it uses. ``cache_dir``: the reference
    cache (None: the worker's default, ``$SHADECMP_CACHE``; False: none).
    """
    _trace(trace, "start", payload)
    _ensure_variant(payload["variant"])
    from reference.cache import versions as _versions

    from . import study as study_mod

    out = {"kind": payload["kind"], "key": payload["key"], "versions": {**_versions(), "study_format": FORMAT},
           "run": _worker_info()}
    if payload["kind"] == "model_error":
        exact, physical = deps[0]["reference"], deps[1]["reference"]
        out["result"] = _plain(study_mod.model_error(exact, physical, payload["clamped"]))
    else:
        scene = _build_scene(payload["recipe"], payload["level"])
        out["scene_hash"] = _key(_content(scene))
        if out["scene_hash"] != payload["scene_hash"]:
            raise RuntimeError(f"this worker built a different scene than the client (hash {out['scene_hash'][:12]} "
                               f"vs {payload['scene_hash'][:12]}): are its shadecmp and its mesh files the same?")
        if payload["kind"] == "reference":
            import reference

            q = payload["quality"]
            ref = reference.render(scene, payload["tier"], spp=q.get("spp"), stderr=q.get("stderr"),
                                   seed=q.get("seed", 0), samples=payload["samples"],
                                   max_spp=q.get("max_spp", reference.DEFAULT_MAX_SPP), min_spp=q.get("min_spp", 16),
                                   cache=cache_dir is not False, cache_dir=cache_dir or None, progress=False)
            out["reference"] = ref
        else:
            ref = deps[0]["reference"]
            rows, _ = study_mod.evaluate_modes(scene, ref, [payload["mode"]], precision=payload["precision"],
                                               samples=payload["samples"], runs=payload["runs"],
                                               flip=payload["flip"])
            out["result"] = _plain(rows[0])
    _trace(trace, "end", payload)
    return out


def _given(result: dict) -> dict:
    """A finished reference loaded from the results folder, as a task result (its data
    lives in the task graph, so Dask can restore it if the worker holding it dies)."""
    return result


def _cuda_available_local() -> bool:
    """Whether this machine has a CUDA device Dr.Jit can use (asked in a fresh Python, so
    that this process's own variant is not fixed by the question)."""
    import subprocess

    code = "import drjit; print(int(bool(drjit.has_backend(drjit.JitBackend.CUDA))))"
    try:
        r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=False)
    except (OSError, subprocess.TimeoutExpired):
        return False
    return r.returncode == 0 and r.stdout.strip().endswith("1")


def resolve_variant(requested: str = "llvm_ad_rgb", client=None) -> tuple[str, str]:
    """The Mitsuba variant a study runs, and why.

    ``"llvm_ad_rgb"``: always (the CPU backend). ``"cuda_ad_rgb"``: when every worker (or,
    without a ``client``, this machine) has a CUDA device, else ``"llvm_ad_rgb"`` with the
    reason. ``"auto"``: ``cuda_ad_rgb`` where available, else ``llvm_ad_rgb``.
    """
    if requested not in VARIANTS:
        raise StudyError("--variant", "", f"must be one of {', '.join(VARIANTS)} (got {requested!r})")
    if requested == "llvm_ad_rgb":
        return "llvm_ad_rgb", "the CPU backend, as asked"
    if client is not None:
        answers = client.run(_cuda_available_local)
        ok = bool(answers) and all(answers.values())
        where = "on every worker" if ok else f"on {sum(not v for v in answers.values())} of {len(answers)} workers"
    else:
        ok, where = _cuda_available_local(), "on this machine"
    if ok:
        return "cuda_ad_rgb", f"{'as asked' if requested == 'cuda_ad_rgb' else 'auto'}: a CUDA device {where}"
    return "llvm_ad_rgb", f"{requested} asked for, but no CUDA device {where}: the CPU backend instead"


def default_workers() -> int:
    """Worker processes for a LocalCluster on this machine: one per core, at most one per
    2 GiB of available memory, at least one."""
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    try:
        import psutil

        mem = psutil.virtual_memory().available
    except ImportError:
        mem = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_AVPHYS_PAGES")
    return max(1, min(cores, int(mem // (2 << 30))))


# ---- Results store ---------------------------------------------------------------------

def _write_atomic(path: str, data: bytes) -> None:
    folder = os.path.dirname(os.path.abspath(path))
    fd, tmp = tempfile.mkstemp(prefix=".tmp-", suffix=os.path.splitext(path)[1], dir=folder)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


class ResultStore:
    """Finished tasks as files in one folder: ``<key>.json`` (the spec that was hashed and
    the result) and, for references, ``<key>.npz`` (:mod:`reference.cache`'s checksummed
    format). Both are written beside their name and renamed into place, the ``.npz``
    first, so a ``.json`` means the task is whole. A file whose key, spec hash or checksums
    do not match is ignored (and its task run again)."""

    STALE_S = 3600
    """Temporary files older than this are left over from a killed run, and removed."""

    def __init__(self, folder: str):
        self.folder = folder
        os.makedirs(folder, exist_ok=True)
        now = time.time()
        for name in os.listdir(folder):
            if name.startswith(".tmp-") or name.endswith(".part"):
                path = os.path.join(folder, name)
                try:
                    if now - os.path.getmtime(path) > self.STALE_S:
                        os.unlink(path)
                except OSError:
                    pass

    def _json(self, key: str) -> str:
        return os.path.join(self.folder, f"{key}.json")

    def load(self, task: Task) -> dict | None:
        """The stored record of ``task`` (``result`` or, for a reference, ``meta``), or None."""
        path = self._json(task.key)
        try:
            with open(path, "rb") as f:
                rec = json.loads(f.read().decode("utf-8"))
        except FileNotFoundError:
            return None
        except (OSError, ValueError):
            return None
        if not isinstance(rec, dict) or rec.get("key") != task.key or rec.get("format") != FORMAT:
            return None
        if _key(rec.get("spec")) != task.key or _canonical(rec["spec"]) != _canonical(task.spec):
            return None
        if task.kind == "reference" and not os.path.exists(os.path.join(self.folder, f"{task.key}.npz")):
            return None
        return rec

    def load_reference(self, task: Task) -> dict | None:
        """A stored reference as a task result ``{"reference": Reference, ...}``, or None."""
        from reference import Reference, cache

        rec = self.load(task)
        if rec is None:
            return None
        hit = cache.load(task.key, self.folder)
        if hit is None:
            return None
        arrays, meta = hit
        ref = Reference(image=arrays["image"], variance=arrays.get("variance"), coverage=arrays["coverage"],
                        defined=arrays["defined"], objects=arrays["objects"], notes=tuple(meta.get("notes", ())),
                        cached=True, **{k: meta[k] for k in ("tier", "integrator", "spp", "samples", "seed",
                                                             "seconds", "mapping", "stderr", "key")})
        return {"kind": "reference", "key": task.key, "reference": ref, "versions": rec["versions"],
                "run": rec["run"]}

    def save(self, task: Task, result: dict, attempts: int) -> dict:
        """Store a finished task; returns its record."""
        from reference import cache

        rec = {"format": FORMAT, "key": task.key, "kind": task.kind, "spec": task.spec,
               "versions": result["versions"], "run": {**result["run"], "attempts": attempts,
                                                       "finished": time.strftime("%Y-%m-%dT%H:%M:%S%z")}}
        if task.kind == "reference":
            ref = result["reference"]
            cache.store(task.key, {"image": ref.image, "variance": ref.variance, "coverage": ref.coverage,
                                   "defined": ref.defined, "objects": ref.objects}, ref.meta(), self.folder)
            rec["result"] = _plain({**ref.meta(), "cached": ref.cached})
            rec["result"].pop("mapping", None)
            rec["mapping"] = _plain(ref.meta()["mapping"])
        else:
            rec["result"] = result["result"]
        _write_atomic(self._json(task.key), json.dumps(_plain(rec), indent=1, allow_nan=False,
                                                       default=_json_default).encode())
        return rec


# ---- Execution -------------------------------------------------------------------------

@dataclass
class _Outcome:
    records: dict = field(default_factory=dict)      # key → stored record
    reused: set = field(default_factory=set)
    computed: set = field(default_factory=set)
    failures: dict = field(default_factory=dict)     # key → [attempt errors]
    failed: dict = field(default_factory=dict)       # key → final error
    lost_workers: list = field(default_factory=list)
    interrupted: bool = False
    dashboard: str | None = None
    executor: str = ""
    workers: int = 0


def _check(task: Task, result: dict, versions: dict) -> str | None:
    """Why a worker's result cannot be stored under ``task.key`` (None: it can)."""
    theirs = {**result["versions"]}
    ours = {k: v for k, v in versions.items()}
    diff = [f"{k} {theirs.get(k)} (key: {ours[k]})" for k in ours if theirs.get(k) != ours[k]]
    if diff:
        return (f"worker {result['run'].get('worker') or result['run'].get('host')} runs other versions than the "
                f"study's key: {', '.join(diff)}")
    return None


def _error_text(exc) -> str:
    text = f"{type(exc).__name__}: {exc}"
    return text if len(text) < 2000 else text[:2000] + "…"


class _Bar:
    def __init__(self, total, initial, desc, enabled):
        self.bar = None
        if enabled:
            from tqdm import tqdm

            self.bar = tqdm(total=total, initial=initial, desc=desc, unit="task", dynamic_ncols=True)

    def update(self, n=1, **post):
        if self.bar is not None:
            if post:
                self.bar.set_postfix(post, refresh=False)
            self.bar.update(n)

    def close(self):
        if self.bar is not None:
            self.bar.close()


def _serial(plan: Plan, todo: list, store: ResultStore, out: _Outcome, given: dict, retries: int, cache_dir,
            trace, bar: _Bar) -> None:
    """Every task in this process, in plan order (no Dask)."""
    results = dict(given)      # key → result of a finished reference
    remaining = {}             # reference key → tasks still to run that use it
    for t in todo:
        for d in t.deps:
            remaining[d] = remaining.get(d, 0) + 1

    def release(task):
        for d in task.deps:
            remaining[d] -= 1
            if remaining[d] == 0:
                results.pop(d, None)

    for task in todo:
        if any(d in out.failed for d in task.deps):
            out.failed[task.key] = f"not run: its reference {next(d for d in task.deps if d in out.failed)[:12]} failed"
            release(task)
            bar.update(1, failed=len(out.failed))
            continue
        deps = []
        for d in task.deps:
            if d not in results:
                results[d] = store.load_reference(plan.tasks[d])
            deps.append(results[d])
        for attempt in range(1, retries + 2):
            try:
                res = _execute(task.payload, *deps, cache_dir=cache_dir, trace=trace)
                why = _check(task, res, plan.versions)
                if why:
                    raise RuntimeError(why)
            except (KeyboardInterrupt, SystemExit):
                raise
            except Exception as e:  # noqa: BLE001  (reported, then retried)
                out.failures.setdefault(task.key, []).append(_error_text(e))
                if attempt == retries + 1:
                    out.failed[task.key] = _error_text(e)
                continue
            out.records[task.key] = store.save(task, res, attempt)
            out.computed.add(task.key)
            if task.kind == "reference" and remaining.get(task.key):
                results[task.key] = res
            break
        release(task)
        bar.update(1, **({"failed": len(out.failed)} if out.failed else {}))


def _worker_plugin(variant: str, threads: int | None):
    from distributed.diagnostics.plugin import WorkerPlugin

    class StudyWorkerPlugin(WorkerPlugin):
        """Sets the study's Mitsuba variant once per worker process (before Dr.Jit is
        imported there) and, on a LocalCluster, shares the cores between workers."""

        name = "shadecmp-study"
        idempotent = False

        def __init__(self, variant, threads):
            self.variant, self.threads = variant, threads

        def setup(self, worker):
            _ensure_variant(self.variant)
            if self.threads:
                from localmodel._platform import dr

                dr.set_thread_count(self.threads)

    return StudyWorkerPlugin(variant, threads)


def _dask(plan: Plan, todo: list, store: ResultStore, out: _Outcome, given: dict, retries: int, cache_dir, trace,
          bar: _Bar, client) -> None:
    """Every task on a Dask cluster: references first, each evaluation submitted when its
    references are there; results gathered as they complete and stored by the client."""
    from distributed import as_completed

    token = os.urandom(4).hex()
    t_start = time.time()
    remaining = {}            # reference key → number of unfinished tasks that use it
    for t in todo:
        for d in t.deps:
            remaining[d] = remaining.get(d, 0) + 1
    ref_futures = {}          # reference key → future holding its result
    dask_keys = {}            # Dask key → our key
    attempts = {}
    ac = as_completed()

    def submit(task):
        attempts[task.key] = attempts.get(task.key, 0) + 1
        dkey = f"{task.kind}-{task.key[:16]}-{token}-{attempts[task.key]}"
        dask_keys[dkey] = task.key
        fut = client.submit(_execute, task.payload, *[ref_futures[d] for d in task.deps], cache_dir=cache_dir,
                            trace=trace, key=dkey, pure=False, retries=0)
        futures[fut.key] = (fut, task)
        ac.add(fut)

    futures = {}
    # references already finished in an earlier run, needed again
    for key, res in given.items():
        if remaining.get(key):
            fut = client.submit(_given, res, key=f"given-{key[:16]}-{token}", pure=False)
            ref_futures[key] = fut
    waiting = {}              # our key → task waiting for references
    for t in todo:
        if t.kind == "reference" or all(d in ref_futures for d in t.deps):
            submit(t)
        else:
            waiting[t.key] = t

    def finish(task):
        for d in task.deps:
            remaining[d] -= 1
            if remaining[d] == 0:
                ref_futures.pop(d, None)         # nothing else needs it: release it on the cluster

    def fail_dependents(ref_key):
        for k, t in list(waiting.items()):
            if ref_key in t.deps:
                del waiting[k]
                out.failed[k] = f"not run: its reference {ref_key[:12]} failed"
                finish(t)
                bar.update(1, failed=len(out.failed))

    for fut in ac:
        _, task = futures.pop(fut.key)
        ok = False
        if fut.status == "finished":
            try:
                res = fut.result()
                why = _check(task, res, plan.versions)
                if why:
                    raise RuntimeError(why)
                out.records[task.key] = store.save(task, res, attempts[task.key])
                out.computed.add(task.key)
                ok = True
            except Exception as e:  # noqa: BLE001  (stored as a failed attempt)
                err = _error_text(e)
        else:
            try:
                exc = fut.exception()
            except Exception as e:  # noqa: BLE001  (a cancelled future)
                exc = e
            err = _error_text(exc)
        if ok:
            if task.kind == "reference":
                ref_futures[task.key] = fut
                for k, t in list(waiting.items()):
                    if all(d in ref_futures for d in t.deps):
                        del waiting[k]
                        submit(t)
                if not remaining.get(task.key):
                    ref_futures.pop(task.key, None)
            finish(task)
            bar.update(1, **({"failed": len(out.failed)} if out.failed else {}))
        else:
            out.failures.setdefault(task.key, []).append(err)
            if attempts[task.key] <= retries:
                submit(task)               # a new attempt, reported
            else:
                out.failed[task.key] = err
                finish(task)
                bar.update(1, failed=len(out.failed))
                if task.kind == "reference":
                    fail_dependents(task.key)
        del fut
    for k, t in waiting.items():              # cannot happen unless a dependency never ran
        out.failed[k] = "not run: its references were not available"
    ref_futures.clear()
    futures.clear()

    # workers that left while the study ran, and what they held
    try:
        events = client.get_events("all")
    except Exception:  # noqa: BLE001  (events are a report, not a requirement)
        events = ()
    for stamp, msg in events:
        if isinstance(msg, dict) and msg.get("action") == "remove-worker" and stamp >= t_start \
                and not msg.get("expected", False):
            ours = lambda keys: sorted({dask_keys[k] for k in keys if k in dask_keys})
            out.lost_workers.append({"worker": msg.get("worker"), "time": stamp,
                                     "processing": ours(msg.get("processing-tasks", ())),
                                     "lost_results": ours(msg.get("lost-computed-tasks", ()))})


def run_study(study: Study | str | os.PathLike | Mapping, out: str | os.PathLike | None = None, *,
              workers: int | None = None, scheduler: str | None = None, client=None, variant: str = "llvm_ad_rgb",
              retries: int = 2, cache_dir: str | bool | None = None, trace: str | None = None,
              progress: bool | None = None, report: bool = True, command: str | None = None,
              dashboard_address: str | None = ":8787", log: Callable[[str], None] | None = print) -> dict:
    """Run a study and write its report and results table.

    Parameters
    ----------
    study
        A :class:`Study` or what :func:`load_study` takes.
    out
        The output folder (default ``reports/<study name>``): ``index.html``,
        ``results.csv``, ``results.json`` and ``tasks/`` (the finished tasks a restart reuses).
    workers
        Without ``scheduler`` or ``client``: the size of the ``LocalCluster`` started here
        (processes with one thread each; default :func:`default_workers`), or 0 to run in
        this process without Dask.
    scheduler
        The address of a running Dask scheduler (``"tcp://host:8786"``).
    client
        A ``distributed.Client`` to use as it is (it stays open).
    variant
        ``"llvm_ad_rgb"``, ``"cuda_ad_rgb"`` (when a CUDA device is available, else
        llvm with a note) or ``"auto"`` (:func:`resolve_variant`).
    retries
        How many times a task that raised is submitted again (each failure is reported).
        A task whose worker died is rescheduled by Dask itself.
    cache_dir
        The reference cache the workers use (None: their ``$SHADECMP_CACHE`` default; False:
        none). Give a folder every worker sees to share it.
    trace
        A file every worker can append to: one JSON line per task start and end.
    progress
        One progress bar for the study (default: when stderr is a terminal).

    Returns
    -------
    dict
        ``out``, ``page`` (the report or None), ``tasks`` (``total``, ``computed``,
        ``reused``, ``failed``, ``retried``), ``failures``, ``lost_workers``, ``variant``,
        ``rows`` (the results table as dicts) and ``seconds``.
    """
    t0 = time.perf_counter()
    log = log or (lambda s: None)
    if not isinstance(study, Study):
        study = load_study(study)
    if retries < 0:
        raise StudyError("--retries", "", f"must be >= 0 (got {retries})")
    if workers is not None and workers < 0:
        raise StudyError("--workers", "", f"must be >= 0 (got {workers})")
    if scheduler and client is not None:
        raise StudyError("--scheduler", "", "give a scheduler address or a client, not both")
    if workers is not None and (scheduler or client is not None):
        raise StudyError("--workers", "", "sizes a LocalCluster started here; with --scheduler the cluster "
                                          "has its own workers")
    out_dir = os.fspath(out) if out is not None else os.path.join("reports", study.name)
    if os.path.exists(out_dir) and not os.path.isdir(out_dir):
        raise StudyError(out_dir, "", "exists and is not a folder")
    if progress is None:
        progress = sys.stderr.isatty()
    if trace:
        trace = os.path.abspath(trace)
    if isinstance(cache_dir, (str, os.PathLike)):
        cache_dir = os.path.abspath(os.fspath(cache_dir))

    outcome = _Outcome()
    cluster = own_client = None
    try:
        # ---- Executor and variant ----
        serial = client is None and not scheduler and workers == 0
        if serial:
            used, why = resolve_variant(variant)
            try:
                _ensure_variant(used)
            except RuntimeError as e:
                raise StudyError("--variant", "", f"{e} (or run with --workers >= 1)") from None
            outcome.executor, outcome.workers = "this process (no Dask)", 1
        else:
            import distributed

            if client is None and not scheduler:
                n = workers or default_workers()
                used, why = resolve_variant(variant)
                cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
                cluster = distributed.LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                                                   env={"SHADECMP_VARIANT": used},
                                                   dashboard_address=dashboard_address)
                own_client = client = distributed.Client(cluster)
                threads = max(1, cores // n)
                outcome.executor = f"Dask LocalCluster, {n} worker processes × 1 thread (Dr.Jit {threads} thread" \
                                   f"{'s' if threads > 1 else ''} each)"
            else:
                if scheduler:
                    try:
                        own_client = client = distributed.Client(scheduler, timeout="30s")
                    except (OSError, TimeoutError) as e:
                        raise StudyError("--scheduler", "", f"cannot connect to {scheduler} ({e})") from None
                used, why = resolve_variant(variant, client)
                threads = None
                outcome.executor = f"Dask cluster at {client.scheduler.address}"
            try:
                res = client.register_plugin(_worker_plugin(used, threads))
            except Exception as e:  # noqa: BLE001  (a worker that cannot run the variant)
                raise StudyError("--variant", "", f"the workers cannot run {used}: {_error_text(e)}") from None
            bad = {w: r for w, r in (res or {}).items() if isinstance(r, dict) and r.get("status") != "OK"}
            if bad:
                w, r = next(iter(bad.items()))
                raise StudyError("--variant", "", f"worker {w} cannot run {used}: {r.get('exception') or r}")
            outcome.workers = len(client.scheduler_info().get("workers", {}))
            if client.scheduler_info().get("services", {}).get("dashboard"):
                outcome.dashboard = client.dashboard_link
                log(f"Dask dashboard: {outcome.dashboard}")
        plan = plan_study(study, used)          # every scene validated before anything is written
        os.makedirs(out_dir, exist_ok=True)

        # ---- What is finished already ----
        store = ResultStore(os.path.join(out_dir, "tasks"))
        finished = {}
        for task in plan.tasks.values():
            rec = store.load(task)
            if rec is not None:
                finished[task.key] = rec
        given = {}            # finished references that unfinished tasks need: loaded, not recomputed
        for task in plan.tasks.values():
            if task.key not in finished:
                for d in task.deps:
                    if d in finished and d not in given:
                        res = store.load_reference(plan.tasks[d])
                        if res is None:
                            del finished[d]          # its arrays are damaged: render it again
                        else:
                            given[d] = res
        todo = [t for t in plan.tasks.values() if t.key not in finished]
        outcome.records.update(finished)
        outcome.reused.update(finished)
        log(f"{study.name}: {len(plan)} tasks, {len(outcome.reused)} finished before, {len(todo)} to run; "
            f"{outcome.executor}; variant {used} ({why})")

        # ---- Run ----
        bar = _Bar(len(plan), len(outcome.reused), study.name, progress)
        try:
            if serial:
                _serial(plan, todo, store, outcome, given, retries, cache_dir, trace, bar)
            else:
                _dask(plan, todo, store, outcome, given, retries, cache_dir, trace, bar, client)
        except KeyboardInterrupt:
            outcome.interrupted = True
            raise
        finally:
            bar.close()
    finally:
        if own_client is not None:
            own_client.close()
        if cluster is not None:
            cluster.close()
        if outcome.interrupted:
            log(f"{study.name}: interrupted with {len(outcome.records)} tasks finished; run it again to continue")

    rows = _rows(plan, outcome)
    retried = {k for k, v in outcome.failures.items() if k not in outcome.failed}
    for lw in outcome.lost_workers:
        retried |= set(lw["processing"]) | set(lw["lost_results"])
    summary = {"out": out_dir, "page": None, "variant": {"requested": variant, "used": used, "why": why},
               "executor": outcome.executor, "dashboard": outcome.dashboard,
               "tasks": {"total": len(plan), "computed": len(outcome.computed), "reused": len(outcome.reused),
                         "failed": len(outcome.failed), "retried": len(retried)},
               "failures": [{"key": k, "task": plan.tasks[k].title, "errors": v, "final": k in outcome.failed,
                             "error": outcome.failed.get(k)} for k, v in outcome.failures.items()]
                           + [{"key": k, "task": plan.tasks[k].title, "errors": [], "final": True, "error": v}
                              for k, v in outcome.failed.items() if k not in outcome.failures],
               "lost_workers": outcome.lost_workers, "rows": rows, "seconds": time.perf_counter() - t0}
    _write_results(out_dir, plan, outcome, rows, summary, command)
    if report:
        summary["page"] = _write_report(out_dir, plan, outcome, rows, summary, command)
    summary["seconds"] = time.perf_counter() - t0
    log(f"{summary['page'] or out_dir}: {summary['tasks']['computed']} computed, {summary['tasks']['reused']} reused, "
        f"{summary['tasks']['failed']} failed, {summary['tasks']['retried']} retried, {summary['seconds']:.1f} s")
    return summary


# ---- Results table ---------------------------------------------------------------------

_CONTEXT = ("study", "scene", "scene_name", "kind", "tier", "mode", "level", "status", "error")
_TAIL = ("triangles", "precision", "samples", "runs", "pixels", "noise_rmse", "significant", "significant_share",
         "silhouette_pixels", "silhouette_share", "object_edge_pixels", "max_error_pixel")


def _rows(plan: Plan, out: _Outcome) -> list[dict]:
    """One row per evaluation and model error of the plan (in plan order), with the grid
    point as ``param:<name>`` columns; failed tasks keep a row with their error."""
    rows = []
    params = list(dict.fromkeys(n for sc in plan.study.scenes for n, _ in sc.grid))
    for task in plan.tasks.values():
        if task.kind == "reference":
            continue
        rec = out.records.get(task.key)
        for e in task.entries:
            row = {"study": plan.study.name, "scene": e["scene"], "scene_name": e["scene_name"], "kind": task.kind,
                   "tier": e["tier"], "mode": e.get("mode"), "level": e.get("level"),
                   "status": "done" if rec else "failed",
                   "error": None if rec else out.failed.get(task.key, "not run (interrupted)")}
            for n in params:
                v = e["point"].get(n)
                row[f"param:{n}"] = list(v) if isinstance(v, tuple) else v
            if rec:
                result = dict(rec["result"])
                for k in ("scene", "reference", "mode"):
                    result.pop(k, None)
                if task.kind == "evaluate":
                    row["level"] = result.pop("level", row["level"])
                row.update(result)
                run = rec["run"]
                row.update({"variant": rec["versions"].get("variant"), "host": run.get("host"),
                            "hardware": run.get("hardware"), "pid": run.get("pid"), "worker": run.get("worker"),
                            "threads": run.get("threads"), "attempts": run.get("attempts"),
                            "finished": run.get("finished"), "reused": task.key in out.reused})
            row["key"] = task.key
            row["reference_key"] = task.deps[0] if task.kind == "evaluate" else None
            rows.append(row)
    order = {sc.label: i for i, sc in enumerate(plan.study.scenes)}
    rows.sort(key=lambda r: (order[r["scene"]], r["kind"] != "evaluate"))     # stable: plan order within
    return rows


def _csv_cell(v):
    if v is None:
        return ""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (list, tuple, dict)):
        return json.dumps(v)
    return repr(v) if isinstance(v, float) else v


def _columns(rows: list[dict]) -> list[str]:
    seen = list(dict.fromkeys(k for r in rows for k in r))
    params = [k for k in seen if k.startswith("param:")]
    metrics = [k for k in METRICS if k in seen]
    timing = [k for k in TIMING_FIELDS if k in seen]
    run = ["variant"] + [k for k in RUN_FIELDS if k in seen]
    fixed = set(_CONTEXT) | set(params) | set(metrics) | set(timing) | set(run) | {"key", "reference_key"}
    tail = [k for k in _TAIL if k in seen]
    other = sorted(k for k in seen if k not in fixed and k not in tail)
    return [*_CONTEXT, *params, *metrics, *other, *tail, *timing, *run, "key", "reference_key"]


def _write_results(out_dir: str, plan: Plan, out: _Outcome, rows: list[dict], summary: dict, command) -> None:
    cols = _columns(rows)
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(cols)
    for r in rows:
        w.writerow([_csv_cell(r.get(c)) for c in cols])
    _write_atomic(os.path.join(out_dir, "results.csv"), buf.getvalue().encode())
    refs = []
    for task in plan.tasks.values():
        if task.kind != "reference":
            continue
        rec = out.records.get(task.key)
        for e in task.entries:
            refs.append({"scene": e["scene"], "tier": e["tier"], "point": _plain(e["point"]), "key": task.key,
                         "status": "done" if rec else "failed",
                         **({k: rec["result"].get(k) for k in ("integrator", "spp", "seconds", "cached", "notes")}
                            | {"stderr_rms": (rec["result"].get("stderr") or {}).get("rms")} if rec else
                            {"error": out.failed.get(task.key)})})
    sidecar = {
        "study": plan.study.settings(), "command": command, "versions": {**plan.versions, **_dask_versions()},
        "variant": summary["variant"], "executor": summary["executor"], "dashboard": summary["dashboard"],
        "machines": _machines(rows), "tasks": summary["tasks"], "failures": summary["failures"],
        "lost_workers": summary["lost_workers"], "references": refs,
        "columns": {"param:<name>": "the grid point's value of <name>",
                    **{k: "a measured time: differs between runs" for k in TIMING_FIELDS},
                    **{k: "where and when the task ran: differs between runs" for k in RUN_FIELDS},
                    "key": "the task's content key (DIR/tasks/<key>.json)",
                    "reference_key": "the key of the reference it was measured against"},
        "identical_across_runs": "every column except those in TIMING_FIELDS and RUN_FIELDS",
        "timing_fields": list(TIMING_FIELDS), "run_fields": list(RUN_FIELDS),
        "written": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
    }
    _write_atomic(os.path.join(out_dir, "results.json"),
                  json.dumps(_plain(sidecar), indent=1, allow_nan=False, default=_json_default).encode())


def _dask_versions() -> dict:
    out = {}
    for name in ("dask", "distributed"):
        try:
            out[name] = __import__(name).__version__
        except ImportError:
            pass
    return out


def _group(row: dict) -> str:
    """The machine and backend a row's timings come from: timings compare only within one."""
    return f"{row.get('variant')} on {row.get('host')} ({row.get('hardware')})"


def _machines(rows: list[dict]) -> list[dict]:
    out = {}
    for r in rows:
        if r.get("status") == "done" and r.get("host"):
            m = out.setdefault(_group(r), {"timing_group": _group(r), "variant": r.get("variant"),
                                           "host": r.get("host"), "hardware": r.get("hardware"), "processes": set(),
                                           "results": 0})
            m["processes"].add(r.get("pid"))
            m["results"] += 1
    return [{**m, "processes": len(m["processes"])} for m in out.values()]


# ---- Report ----------------------------------------------------------------------------

MODE_LABELS = {"flat": "Flat", "gouraud": "Gouraud", "phong": "Phong", "exact": "Exact (model error)"}


def _slug(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "-", str(text)).strip("-.").lower() or "x"


def _mean(xs):
    xs = [x for x in xs if x is not None and math.isfinite(x)]
    return sum(xs) / len(xs) if xs else None


def _aggregate(rows: list[dict], metric: str) -> list[dict]:
    """Per (mode, level): the metric's mean over the grid points, the median warm shading
    and frame time; the configurations a Pareto front compares."""
    groups: dict = {}
    for r in rows:
        groups.setdefault((r["mode"], r["level"]), []).append(r)
    out = []
    for (mode, level), rs in groups.items():
        m = _mean([r.get(metric) for r in rs])
        times = [r["shade_ms"] for r in rs if r.get("shade_ms") is not None]
        frames = [r["frame_ms"] for r in rs if r.get("frame_ms") is not None]
        if m is None or not times:
            continue
        out.append({"mode": mode, "level": level, "triangles": rs[0].get("triangles"), metric: m,
                    "shade_ms": statistics.median(times), "frame_ms": statistics.median(frames) if frames else None,
                    "points": len(rs)})
    return sorted(out, key=lambda r: (r["mode"], r["level"] or 0))


def _param_plot(rows, path, name, metric, title) -> str | None:
    """The metric against one grid parameter: a line per (mode, level), each point the
    mean over the other grid parameters."""
    from . import plots

    plt = plots.plt
    values = list(dict.fromkeys(_hashable(r[f"param:{name}"]) for r in rows))
    if len(values) < 2:
        return None
    numeric = all(isinstance(v, (int, float)) for v in values)
    xs = sorted(values) if numeric else values
    levels = sorted({r["level"] for r in rows if r["level"] is not None})
    fig, ax = plt.subplots(figsize=(6.4, 4.2))
    for mode in dict.fromkeys(r["mode"] for r in rows):
        for j, level in enumerate(levels or [None]):
            pts = []
            for k, v in enumerate(xs):
                m = _mean([r.get(metric) for r in rows if r["mode"] == mode and r["level"] == level
                           and _hashable(r[f"param:{name}"]) == v])
                if m is not None:
                    pts.append((v if numeric else k, m))
            if not pts:
                continue
            alpha = 0.35 + 0.65 * (j + 1) / max(1, len(levels or [None]))
            ax.plot(*zip(*pts), marker=plots.MARKERS.get(mode, "o"), color=plots.COLOURS.get(mode, "#333"),
                    alpha=alpha, label=f"{mode}" + (f" {level}" if level is not None else ""))
    if not numeric:
        ax.set_xticks(range(len(xs)))
        ax.set_xticklabels([_show(v) for v in xs], rotation=30, fontsize=7, ha="right")
    ys = [r.get(metric) for r in rows if r.get(metric) is not None and r.get(metric) > 0]
    if ys and max(ys) / min(ys) > 30:
        ax.set_yscale("log")
    ax.set_xlabel(name)
    ax.set_ylabel(plots.LABELS.get(metric, metric))
    ax.set_title(title, fontsize=10)
    ax.grid(True, which="both", alpha=0.25)
    ax.legend(frameon=False, fontsize=7, ncol=2)
    return plots._save(fig, path)


def _hashable(v):
    return tuple(v) if isinstance(v, list) else v


def _fmt(x) -> str:
    from .html import format_cell

    return format_cell(x)


def _write_report(out_dir: str, plan: Plan, out: _Outcome, rows: list[dict], summary: dict, command) -> str:
    """``out_dir/index.html`` through :func:`compare.html.write_report`."""
    from . import html, plots
    from . import study as study_mod
    from .timing import environment

    study = plan.study
    primary = study.metrics[0]
    rep = {"title": f"Study: {study.name}", "subtitle": study.description or None, "summary": [], "tables": [],
           "plots": [], "references": []}
    tk = summary["tasks"]
    rep["summary"].append(
        f"{len(study.scenes)} scene{'s' if len(study.scenes) > 1 else ''}, {tk['total']} tasks: {tk['computed']} "
        f"computed in this run, {tk['reused']} reused from earlier runs, {tk['failed']} failed, {tk['retried']} "
        f"retried. Executor: {summary['executor']}.")
    v = summary["variant"]
    rep["summary"].append(f"Mitsuba variant {v['used']} ({v['why']}).")
    machines = _machines(rows)
    if len(machines) > 1:
        rep["summary"].append(f"Timings come from {len(machines)} machine/variant combinations: "
                              + "; ".join(m["timing_group"] for m in machines)
                              + ". They are never plotted on one axis: each time plot and Pareto table is for one.")
    elif machines:
        rep["summary"].append(f"Timings: {machines[0]['timing_group']}, {machines[0]['processes']} worker process"
                              f"{'es' if machines[0]['processes'] > 1 else ''} running concurrently; times measured "
                              "while other tasks ran on the same cores.")
    if out.lost_workers:
        rep["summary"].append(f"{len(out.lost_workers)} worker{'s' if len(out.lost_workers) > 1 else ''} died during "
                              "the study; Dask ran their tasks again elsewhere (table 'Lost workers').")
    if out.failed:
        rep["summary"].append(f"{len(out.failed)} task{'s' if len(out.failed) > 1 else ''} failed after their "
                              "retries and are left out of the plots; the table 'Failures' says why, and running "
                              "the study again retries them.")

    # ---- Per scene ----
    done = [r for r in rows if r["status"] == "done"]
    for sc in study.scenes:
        srows = [r for r in done if r["scene"] == sc.label and r["kind"] == "evaluate"]
        if not srows:
            continue
        ptier = "exact" if "exact" in sc.tiers else sc.tiers[0]
        for tier in sc.tiers:
            trows = [r for r in srows if r["tier"] == tier]
            for metric in study.metrics:
                for name, values in sc.grid:
                    if len(values) < 2:
                        continue
                    fname = f"param-{_slug(sc.label)}-{tier}-{_slug(metric)}-{_slug(name)}.png"
                    what = "shading error (vs exact)" if tier == "exact" else "total error (vs physical)"
                    if _param_plot(trows, os.path.join(out_dir, fname), name, metric,
                                   f"{sc.label}: {what} per {name}"):
                        rep["plots"].append({"title": f"{sc.label}: {plots.LABELS.get(metric, metric)} against {name}"
                                                      f" ({tier} reference)", "file": fname,
                                             "caption": "Each point: the mean over the other grid parameters; one "
                                                        "line per mode and tessellation level (darker: finer)."})
                if len({r["level"] for r in trows}) > 1:
                    fname = f"tess-{_slug(sc.label)}-{tier}-{_slug(metric)}.png"
                    plots.error_vs_tessellation(_aggregate(trows, metric), os.path.join(out_dir, fname), metric,
                                                f"{sc.label}: mean over the grid, {tier} reference")
                    rep["plots"].append({"title": f"{sc.label}: {plots.LABELS.get(metric, metric)} against "
                                                  f"tessellation ({tier} reference)", "file": fname})
        # Pareto per timing group, on the primary metric and tier
        prows = [r for r in srows if r["tier"] == ptier]
        groups = list(dict.fromkeys(_group(r) for r in prows))
        for gi, g in enumerate(groups):
            agg = _aggregate([r for r in prows if _group(r) == g], primary)
            if not agg:
                continue
            front = study_mod.pareto_front(agg, cost="shade_ms", error=primary)
            fname = f"time-{_slug(sc.label)}-{gi}.png"
            plots.error_vs_time(agg, os.path.join(out_dir, fname), primary, front=front,
                                title=f"{sc.label}: timed with {g}\nlabels: tessellation level")
            caption = (f"Error averaged over the grid against the median warm shading time, {ptier} reference. "
                       f"Timings: {g}.")
            if len(groups) > 1:
                caption += (f" This scene's results were timed on {len(groups)} machine/variant combinations; each "
                            "has its own plot, as their times are not comparable.")
            rep["plots"].append({"title": f"{sc.label}: error against time with the Pareto front"
                                          + (f" ({g})" if len(groups) > 1 else ""), "file": fname,
                                 "caption": caption})
            rep["tables"].append({"title": f"{sc.label}: Pareto front ({plots.LABELS.get(primary, primary)} "
                                           f"averaged over {agg[0]['points']} grid point"
                                           f"{'s' if agg[0]['points'] > 1 else ''}, {ptier} reference; timed with "
                                           f"{g})",
                                  "columns": ["mode", "level", "triangles", "shade ms (median)", primary],
                                  "rows": [[MODE_LABELS.get(r["mode"], r["mode"]), r["level"], r["triangles"],
                                            r["shade_ms"], r[primary]] for r in front],
                                  "best": {3: "min", 4: "min"}})
            if study.thresholds:
                eq = study_mod.equal_quality(agg, thresholds=study.thresholds, error=primary)
                rep["tables"].append({"title": f"{sc.label}: equal quality, the cheapest level whose {primary} "
                                               f"averaged over the grid is at most the threshold (timed with {g})",
                                      "columns": ["mode", f"{primary} at most", "level", "triangles", "shade ms",
                                                  primary],
                                      "rows": [[MODE_LABELS.get(e["mode"], e["mode"]), e["threshold"],
                                                e["level"] if e["level"] is not None else "not reached",
                                                e["triangles"], e["shade_ms"], e["value"]] for e in eq],
                                      "best": {4: "min"}})
            if gi == 0:
                best = min(agg, key=lambda r: r[primary])
                rep["summary"].append(f"{sc.label}: the most accurate configuration, averaged over the grid, is "
                                      f"{MODE_LABELS.get(best['mode'], best['mode'])}"
                                      + (f" at level {best['level']}" if best["level"] is not None else "")
                                      + f" ({primary} {_fmt(best[primary])} against {ptier}, "
                                        f"{_fmt(best['shade_ms'])} ms).")
        mrows = [r for r in done if r["scene"] == sc.label and r["kind"] == "model_error"]
        if mrows:
            pnames = [n for n, _ in sc.grid]
            rep["tables"].append({"title": f"{sc.label}: model error (exact against physical) per grid point",
                                  "columns": [*pnames, "RMSE", "mean ΔE00", "significant"],
                                  "rows": [[_show(r[f"param:{n}"]) for n in pnames]
                                           + [r.get("rmse"), r.get("de2000_mean"), r.get("significant")]
                                           for r in mrows],
                                  "best": {len(pnames): "min", len(pnames) + 1: "min"}})

    # ---- Every result (small studies) ----
    erows = [r for r in rows if r["kind"] == "evaluate"]
    if 0 < len(erows) <= 400:
        pnames = list(dict.fromkeys(n for sc in study.scenes for n, _ in sc.grid))
        rep["tables"].append({"title": "Every evaluation", "note": "Also in results.csv, with every column.",
                              "columns": ["scene", *pnames, "tier", "mode", "level", *study.metrics, "shade ms",
                                          "status"],
                              "rows": [[r["scene"], *[_show(r[f"param:{n}"]) if r.get(f"param:{n}") is not None
                                                      else None for n in pnames], r["tier"], r["mode"], r["level"],
                                        *[r.get(m) for m in study.metrics], r.get("shade_ms"),
                                        r["status"] if r["status"] == "done" else f"failed: {r['error']}"]
                                       for r in erows]})
    if summary["failures"]:
        rep["tables"].append({"title": "Failures", "note": "Every failed attempt; a task that failed its last attempt "
                                                          "is left out of the plots and run again next time.",
                              "columns": ["task", "attempts failed", "final", "last error"],
                              "rows": [[f["task"], len(f["errors"]), "yes" if f["final"] else "no (then succeeded)",
                                        (f["errors"][-1] if f["errors"] else f["error"])[:300]]
                                       for f in summary["failures"]]})
    if out.lost_workers:
        rep["tables"].append({"title": "Lost workers", "note": "Workers that died while the study ran (not closed by "
                                                              "it). Dask ran their tasks, and recomputed the results "
                                                              "they held, on other workers.",
                              "columns": ["worker", "tasks it was running", "results it held"],
                              "rows": [[lw["worker"], ", ".join(plan.tasks[k].title for k in lw["processing"]) or "—",
                                        ", ".join(plan.tasks[k].title for k in lw["lost_results"]) or "—"]
                                       for lw in out.lost_workers]})

    # ---- References, one entry per scene and tier ----
    for sc in study.scenes:
        for tier in sc.tiers:
            recs = [out.records[t.key] for t in plan.tasks.values() if t.kind == "reference" and t.key in out.records
                    and any(e["scene"] == sc.label and e["tier"] == tier for e in t.entries)]
            if not recs:
                continue
            res = [r["result"] for r in recs]
            spps = sorted({x["spp"] for x in res if x.get("spp") is not None})
            errs = [(x.get("stderr") or {}).get("rms") for x in res if (x.get("stderr") or {}).get("rms") is not None]
            notes = list(dict.fromkeys(n for x in res for n in x.get("notes", [])))
            notes.insert(0, f"{len(res)} reference{'s' if len(res) > 1 else ''} ({sc.label}, one per grid point); "
                            "seconds: their total render time")
            if tier == "physical":
                q = study.quality
                notes.insert(1, f"asked: {q['spp']} spp" if "spp" in q else
                             f"asked: RMS standard error {q['stderr']} (max {q['max_spp']} spp)")
            rep["references"].append({
                "tier": tier, "integrator": ", ".join(sorted({x["integrator"] for x in res})),
                "spp": (f"{spps[0]}" if len(spps) == 1 else f"{spps[0]}–{spps[-1]}") if spps else None,
                "stderr": (f"{_fmt(min(errs))}–{_fmt(max(errs))} RMS" if len(errs) > 1 else f"{_fmt(errs[0])} RMS")
                if errs else None,
                "seconds": round(sum(x.get("seconds") or 0 for x in res), 3), "notes": notes})

    env = environment()
    machines_text = "; ".join(f"{m['timing_group']}: {m['processes']} processes, {m['results']} results"
                              for m in machines)
    rep["environment"] = {"hardware": f"client: {env['hardware']}" + (f"; results from {machines_text}"
                                                                     if machines_text else ""),
                          "backend": f"Mitsuba variant {v['used']} on the workers ({v['why']}); {summary['executor']}",
                          "versions": {**env["versions"], **_dask_versions()}}
    rep["reproduce"] = {"command": command or f"shadecmp study {shlex.quote(study.source)} -o {shlex.quote(out_dir)}",
                        "scene_text": study.text or json.dumps(study.settings(), indent=1, default=str)}
    rep["sections_order"] = ["summary", "tables", "plots"]
    return html.write_report(out_dir, rep)


# ---- Command line ----------------------------------------------------------------------

def add_parser(subparsers):
    """Add ``study`` to an ``argparse`` sub-parser set (``shadecmp study``); returns it."""
    p = subparsers.add_parser(
        "study", help="run a parameter study (TOML) here or on a Dask cluster: one report and a results table",
        description="Run a study: scenes × parameter grids × tessellations × modes × tiers, each cell a task on "
                    "Dask (a LocalCluster by default). Finished tasks are kept in DIR/tasks/ and reused when the "
                    "study runs again.")
    p.add_argument("study", metavar="STUDY.toml", help="the study description")
    p.add_argument("-o", "--output", metavar="DIR", help="output folder (default reports/<study name>)")
    p.add_argument("--scheduler", metavar="ADDRESS", help="a running Dask scheduler, e.g. tcp://10.0.0.5:8786")
    p.add_argument("--workers", type=int, metavar="N", help="worker processes of the LocalCluster started here "
                                                            "(default: one per core, memory permitting); 0: run "
                                                            "in this process without Dask")
    p.add_argument("--variant", choices=VARIANTS, default="llvm_ad_rgb",
                   help="Mitsuba variant of the workers: cuda_ad_rgb when a CUDA device is available "
                        "(else llvm_ad_rgb, and the report says so), auto, or llvm_ad_rgb (default)")
    p.add_argument("--retries", type=int, default=2, metavar="N", help="resubmissions of a task that raised "
                                                                       "(default 2)")
    p.add_argument("--cache", metavar="DIR", help="reference cache the workers use (a folder they all see; "
                                                  "default their $SHADECMP_CACHE)")
    p.add_argument("--no-cache", action="store_true", help="workers neither read nor write a reference cache")
    p.add_argument("--trace", metavar="FILE", help="append one JSON line per task start and end to FILE "
                                                   "(a file every worker can write)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=run)
    return p


def run(args) -> int:
    """``shadecmp study``: 0 when every task finished, 1 when some failed (the report says
    which), 2 on bad input (one line on stderr)."""
    command = _command(args)
    try:
        summary = run_study(args.study, args.output, workers=args.workers, scheduler=args.scheduler,
                            variant=args.variant, retries=args.retries,
                            cache_dir=False if args.no_cache else args.cache, trace=args.trace,
                            progress=False if args.no_progress else None, command=command)
    except ValueError as e:            # StudyError, or a SceneError from below
        if not isinstance(e, StudyError) and type(e).__name__ != "SceneError":
            raise
        print(f"shadecmp: error: {e}", file=sys.stderr)
        return 2
    return 1 if summary["tasks"]["failed"] else 0


def _command(args) -> str:
    """The command that reproduces this run (the parsed arguments, written out)."""
    parts = ["shadecmp", "study", args.study]
    for flag, value in (("-o", args.output), ("--scheduler", args.scheduler), ("--workers", args.workers),
                        ("--cache", args.cache), ("--trace", args.trace)):
        if value is not None:
            parts += [flag, str(value)]
    if args.variant != "llvm_ad_rgb":
        parts += ["--variant", args.variant]
    if args.retries != 2:
        parts += ["--retries", str(args.retries)]
    if args.no_cache:
        parts.append("--no-cache")
    return " ".join(shlex.quote(p) for p in parts)


def main(argv: list[str] | None = None) -> int:
    """``python -m compare.studies STUDY.toml [options]`` (the same as ``shadecmp study``)."""
    import argparse

    argv = list(sys.argv[1:] if argv is None else argv)
    parser = argparse.ArgumentParser(prog="python -m compare.studies")
    sub = parser.add_subparsers(dest="command", required=True)
    add_parser(sub)
    args = parser.parse_args(["study", *argv])
    try:
        return run(args)
    except KeyboardInterrupt:
        print("shadecmp: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
