"""A study description: the TOML file, validated (:func:`load_study`).

The study file (TOML; every field but ``scenes`` optional)::

    name = "sphere-shininess"             # the report's title (default: the file's stem)
    description = "..."
    modes = ["flat", "gouraud", "phong"]   # default: all three
    tiers = ["exact"]                      # "exact" and/or "physical" (default ["exact"])
    tessellation = [8, 16, 32]             # levels of every lit sphere/torus/teapot, or the triangle count
                                           # of its lit meshes (default: the scene's own)
    metrics = ["de2000_mean", "rmse"]      # reported and plotted; the first (an error: lower is
                                           # better) ranks the Pareto front
    thresholds = [1.0, 2.3]                # equal-quality table on the first metric (default: [1.0,
                                           # 2.3] for de2000_*, none otherwise)
    precision = "float32"                  # or "float64"
    samples = 1                            # k×k sample rays per pixel everywhere
    runs = 10                              # a fixed number of warm timing runs per evaluation (default:
                                           # repeated until the 95 % interval is within 5 %, compare.timing)
    opengl = true                          # also time each evaluation in real OpenGL, where a context exists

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

from __future__ import annotations

import difflib
import itertools
import math
import os
import re
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

from localmodel.scene.toml import tomllib

from ..analysis import TESSELLATION, level_kind, parse_range, tessellated_objects
from ..comparison import MODES, TIERS
from ..metrics import METRICS

__all__ = ["MATERIAL_FIELDS", "Study", "StudyError", "StudyScene", "load_study", "apply_point"]

MATERIAL_FIELDS = ("shininess", "ambient", "diffuse", "specular", "emission")
_TOP_KEYS = ["name", "description", "modes", "tiers", "tessellation", "metrics", "thresholds", "precision",
             "samples", "runs", "opengl", "reference", "grid", "scenes"]
_SCENE_KEYS = ["scene", "label", "set", "edit", "grid", "modes", "tiers", "tessellation"]
_REFERENCE_KEYS = ["spp", "stderr", "max_spp", "min_spp", "seed"]
_SEGMENT = re.compile(r"^([A-Za-z_][A-Za-z0-9_]*)((?:\[\d+\])*)$")
_STUDY_METRICS = tuple(m.name for m in METRICS.values() if m.scalar)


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
    runs: int | None
    quality: Mapping
    opengl: bool = True

    @property
    def flip(self) -> bool:
        """Whether the evaluations compute FLIP and SSIM (the slowest metrics)."""
        return any(m in ("flip_mean", "ssim") for m in self.metrics)

    def settings(self) -> dict:
        """The study as plain data (the results sidecar records it)."""
        return {"name": self.name, "description": self.description, "source": self.source,
                "metrics": list(self.metrics), "thresholds": list(self.thresholds), "precision": self.precision,
                "samples": self.samples, "runs": self.runs, "opengl": self.opengl, "reference": dict(self.quality),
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
            values = parse_range(raw)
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


def _target(scene, name: str) -> str:
    if name in scene.parameters:
        return "parameter"
    if name in MATERIAL_FIELDS:
        return "material"
    if "." in name or "[" in name:
        return "path"
    return ""


def apply_point(scene, values: Mapping, targets: Mapping, source: str, where: str):
    """``scene`` with ``values`` (name → value) applied through their targets; a new,
    validated Scene. Loading errors become StudyErrors naming ``where``.

    The ``$parameters`` are set first (:meth:`~localmodel.Scene.with_parameters`: a
    Mitsuba XML scene reads its file again with the new ``<default>`` values), then the
    document paths and material fields are edited on that scene's document (of an XML
    scene they change the GL scene; its physical tier stays the file)."""
    import localmodel as lm

    def fail(rule):
        raise StudyError(source, where, rule)

    params = {}
    for name, value in values.items():
        if targets[name] == "parameter":
            if not _is_number(value):
                fail(f"{name}: a $parameter takes a number (got {value!r})")
            params[name] = float(value)
    try:
        if params:
            scene = scene.with_parameters(**params)
    except lm.SceneError as e:
        raise StudyError(source, where, str(e)) from None
    edits = {k: v for k, v in values.items() if targets[k] != "parameter"}
    if not edits:
        return scene
    doc = scene.document
    for name, value in edits.items():
        kind = targets[name]
        if kind == "material":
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
        return scene.edited(doc)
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
    modes = _choices(src, "modes", doc.get("modes", list(MODES)), MODES)
    tiers = _choices(src, "tiers", doc.get("tiers", ["exact"]), TIERS)
    levels = _levels(src, "tessellation", doc["tessellation"]) if "tessellation" in doc else (None,)
    metrics = _choices(src, "metrics", doc.get("metrics", ["de2000_mean", "rmse"]), _STUDY_METRICS)
    if METRICS[metrics[0]].better != "lower":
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
    runs = _integer(src, "runs", doc["runs"], 1) if "runs" in doc else None
    opengl = doc.get("opengl", True)
    if not isinstance(opengl, bool):
        raise StudyError(src, "opengl", f"must be true or false (got {opengl!r})")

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
            scene = apply_point(scene, edit, targets, src, f"{where}.edit")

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
        if edit and scene.origin.physical is not None and any(t == "parameter" for t in targets.values()):
            raise StudyError(src, f"{where}.edit", f"scene {scene.name} is read again from its file for each "
                                                   "value of its grid's parameters, which would drop the edit: "
                                                   "give the edited fields in the grid, or the file its own values")
        s_modes = _choices(src, f"{where}.modes", entry["modes"], MODES) if "modes" in entry else modes
        s_tiers = _choices(src, f"{where}.tiers", entry["tiers"], TIERS) if "tiers" in entry else tiers
        s_levels = _levels(src, f"{where}.tessellation", entry["tessellation"]) if "tessellation" in entry \
            else levels
        if s_levels != (None,):
            lit = tessellated_objects(scene)
            if level_kind(scene) is None:
                raise StudyError(src, f"{where}.tessellation" if "tessellation" in entry else "tessellation",
                                 f"scene {scene.name} has no lit sphere, torus, teapot or mesh to tessellate")
            doc = scene.document
            for k in lit:
                for key in TESSELLATION[scene.objects[k].shape]:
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
                 metrics=metrics, thresholds=thresholds, precision=precision, samples=samples, runs=runs, opengl=opengl,
                 quality=quality)


