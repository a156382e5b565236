"""A study's plan: every task with its content key (:mod:`compare.studies`).

A task is one unit a worker can redo on its own: one ``reference`` (exact or physical) of
one scene at one grid point, one ``evaluate`` (one mode at one tessellation level against
one reference) or one ``model_error`` (exact against physical at one grid point). Its key
is the content key (:func:`localmodel._files.content_key`) of everything that affects its
result: the scene's :meth:`~localmodel.Scene.to_dict` without its ``source``, the mode,
level, tier, the reference's key and quality settings, precision, samples, timing runs,
and :func:`reference.cache.versions` with the variant the workers run.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field

from localmodel import lod
from localmodel._files import content_key

from ..analysis import with_level
from .description import Study, StudyError, apply_point

__all__ = ["FORMAT", "Plan", "Task", "plan_study", "show", "scene_content", "scene_recipe"]

FORMAT = 2
"""Bumped whenever a task's stored result changes meaning (part of every key)."""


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
            parts.append(", ".join(f"{k}={show(v)}" for k, v in point.items()))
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


def show(v) -> str:
    """A grid value as text: ``0.5`` → ``"0.5"``, ``[0, 1]`` → ``"(0, 1)"``."""
    if isinstance(v, (list, tuple)):
        return "(" + ", ".join(show(x) for x in v) + ")"
    return f"{v:g}" if isinstance(v, float) else str(v)


def scene_content(scene) -> dict:
    """The scene's :meth:`to_dict` without ``source``: its content, not where it was read
    from (a study file moved elsewhere keeps its results)."""
    d = scene.to_dict()
    d.pop("source", None)
    return d


def scene_recipe(scene) -> dict:
    """What a worker needs to build ``scene`` again: its document, parameter values and,
    for a built-in, its name; for a file that is its own physical truth (a Mitsuba XML
    scene), the file (``file``: the worker reads it with the parameter values and applies
    the document, so that its physical tier renders the file); mesh paths made absolute
    for the rest."""
    doc = scene.document
    doc.setdefault("name", scene.name)
    truth = scene.origin.physical
    if truth is not None and "mitsuba" in truth:
        return {"builtin": None, "file": truth["mitsuba"], "document": doc, "parameters": dict(scene.parameters)}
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

    vers = {**_versions(), "simplifier": lod.simplifier_version(), "variant": variant, "study_format": FORMAT}
    tasks: dict[str, Task] = {}

    def add(kind, spec, payload, deps, entry):
        spec = {"kind": kind, **spec, "versions": vers}
        key = content_key(spec)
        if key not in tasks:
            tasks[key] = Task(key=key, kind=kind, spec=spec, payload={"kind": kind, "key": key, "variant": variant,
                                                                      **payload}, deps=tuple(deps))
        tasks[key].entries.append(entry)
        return key

    for sc in study.scenes:
        for point in sc.points():
            where = f"{sc.label} at " + (", ".join(f"{k}={show(v)}" for k, v in point.items()) or "its own settings")
            scene = apply_point(sc.scene, point, sc.targets, study.source, where) if point else sc.scene
            content, recipe = scene_content(scene), scene_recipe(scene)
            base = {"scene": sc.label, "scene_name": scene.name, "point": point}
            refs = {}
            for tier in sc.tiers:
                refs[tier] = add("reference", {"scene": content, "tier": tier, "quality": _quality(study, tier),
                                               "samples": study.samples},
                                 {"recipe": recipe, "level": None, "scene_hash": content_key(content), "tier": tier,
                                  "quality": _quality(study, tier), "samples": study.samples},
                                 (), {**base, "tier": tier})
            if set(sc.tiers) == {"exact", "physical"}:
                add("model_error", {"exact": refs["exact"], "physical": refs["physical"]},
                    {"clamped": scene.options.clamp, "tier": "physical"}, (refs["exact"], refs["physical"]),
                    {**base, "tier": "physical", "mode": "exact"})
            for level in sc.levels:
                if level is None:
                    lv_scene = scene
                else:
                    try:
                        lv_scene = with_level(scene, level)
                    except ValueError as e:  # a SceneError: e.g. a level a $parameter cannot take
                        raise StudyError(study.source, f"{where}, tessellation {level}", str(e)) from None
                lv_content = scene_content(lv_scene)
                for tier in sc.tiers:
                    for mode in sc.modes:
                        add("evaluate", {"scene": lv_content, "mode": mode, "level": level, "tier": tier,
                                         "reference": refs[tier], "precision": study.precision,
                                         "samples": study.samples, "runs": study.runs, "flip": study.flip,
                                         "opengl": study.opengl},
                            {"recipe": recipe, "level": level, "scene_hash": content_key(lv_content), "tier": tier,
                             "mode": mode, "precision": study.precision, "samples": study.samples,
                             "runs": study.runs, "flip": study.flip, "opengl": study.opengl},
                            (refs[tier],), {**base, "tier": tier, "mode": mode, "level": level})
    # references first, then what uses them (the dict keeps that order within each kind)
    order = {"reference": 0, "model_error": 1, "evaluate": 2}
    ordered = dict(sorted(tasks.items(), key=lambda kv: order[kv[1].kind]))
    return Plan(study=study, variant=variant, versions=vers, tasks=ordered)


