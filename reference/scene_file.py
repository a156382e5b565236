"""The physical tier of a scene that is its own physical truth: a Mitsuba 3 XML file.

A scene read from a Mitsuba XML file (:mod:`localmodel.scene.mitsuba`) names the file in
``scene.origin.physical`` (``{"mitsuba": path, "parameters": ..., "sha256": ...,
"integrator": ...}``). Its physical reference is the file as Mitsuba renders it: the
user's shapes, BSDFs, emitters and integrator, loaded by ``mi.load_file`` with the same
``<default>`` values, traced along GL's sample rays (the exact tier's, mapped from GL's eye
space to the file's world space by the inverse of the view matrix, which the reader took
from the sensor), with the same adaptive spp and noise statistics as every physical
reference (:func:`reference.physical.render_physical`).

The estimator (:func:`estimator`):

- ``glpath`` with the file's ``max_depth`` and ``rr_depth`` where its expectation is the
  file integrator's: a ``path`` or ``direct`` integrator (``direct`` is ``max_depth`` 2)
  that does not hide emitters, in a scene whose emitters are delta lights (point, spot,
  directional) and uniform ``constant`` environments. ``glpath`` is ``path``'s loop with
  every delta light sampled at every vertex instead of one chosen at random, so the
  expectation is the same and the variance lower (zero for delta lights under ``direct``),
  and the first hits and their direct light are computed once per ray;
- the file's own integrator (``integrator.sample``, the estimator ``mi.render`` uses, one
  call per path) everywhere else: area emitters (whose shapes the scene's emitter sampling
  would also pick delta lights against, which ``glpath`` would count twice), environment
  maps (which ``glpath`` reaches by BSDF sampling alone), and every other integrator.

tests/test_formats_mitsuba.py checks both against ``mi.render(mi.load_file(xml))``.
"""

from __future__ import annotations

import numpy as np

from localmodel import Scene
from localmodel._platform import mi

from .physical import Transport, glpath_transport

__all__ = ["is_file_scene", "file_mapping", "transport", "estimator", "forget"]

_LAST: dict = {}
"""The last file loaded, by path, content hash and parameters: the references of one
scene (pilot, reference, the path tracer's curve) share it."""


def forget() -> None:
    """Drop the loaded file kept by :func:`transport`."""
    _LAST.clear()


def is_file_scene(scene: Scene) -> bool:
    """Whether ``scene`` is its own physical truth (a Mitsuba XML file)."""
    return scene.origin.physical is not None and "mitsuba" in scene.origin.physical


def _text(v: float) -> str:
    return str(int(v)) if float(v).is_integer() else repr(float(v))


def _load(scene: Scene):
    truth = scene.origin.physical
    params = dict(truth["parameters"])
    key = (truth["mitsuba"], truth["sha256"], tuple(sorted(params.items())))
    if _LAST.get("key") != key:
        _LAST.clear()
        _LAST.update(key=key, scene=mi.load_file(truth["mitsuba"], **{k: _text(v) for k, v in params.items()}))
    return _LAST["scene"]


def _is_delta(e) -> bool:
    return mi.has_flag(e.flags(), mi.EmitterFlags.DeltaPosition) or mi.has_flag(e.flags(), mi.EmitterFlags.DeltaDirection)


def estimator(settings: dict, mscene) -> tuple[str, str]:
    """``("glpath", why)`` or ``("integrator", why)`` for the file's integrator settings
    (``type``, ``max_depth``, ``rr_depth``, ``hide_emitters``) and its loaded scene (see the
    module notes)."""
    kind = settings["type"]
    if kind not in ("path", "direct") or settings["hide_emitters"]:
        return "integrator", f"the file's {kind} integrator, called per path (integrator.sample)"
    if kind == "path" and settings["max_depth"] == 0:
        return "integrator", "the file's path integrator with max_depth 0, called per path"
    others = [e.class_name() for e in mscene.emitters()
              if not _is_delta(e) and e.class_name() != "ConstantBackgroundEmitter"]
    if others:
        return "integrator", (f"the file's {kind} integrator, called per path (integrator.sample): its "
                              f"{', '.join(sorted(set(others)))} need its own emitter sampling")
    depth = 2 if kind == "direct" else settings["max_depth"]
    return "glpath", (f"glpath with the file's depth ({'unbounded' if depth == -1 else f'max_depth {depth}'}): the "
                      f"expectation of its {kind} integrator, every delta light sampled at every vertex")


def file_mapping(scene: Scene) -> dict:
    """The physical reference's mapping for a file scene: what is rendered and how, and
    the file's mapping table (``table``) as plain data. The keys of
    :func:`reference.physical.physical_mapping` that describe a mapped GL scene (lights,
    materials, environment) are empty: nothing is mapped."""
    truth = scene.origin.physical
    settings = dict(truth["integrator"])
    choice, why = estimator(settings, _load(scene))
    depth = settings["max_depth"]
    return {"source": truth["mitsuba"], "parameters": dict(truth["parameters"]),
            "integrator": settings["type"], "max_depth": depth, "estimator": choice,
            "why": f"the Mitsuba file itself: {why}", "lights": [], "materials": [], "environment": [0.0, 0.0, 0.0],
            "two_sided": bool(scene.light_model.two_side), "unlit": [], "tessellation": [],
            "table": [dict(r) for r in scene.origin.mapping], "approximations": []}


def transport(scene: Scene, mapping: dict) -> Transport:
    """What the physical tier traces for a file scene: the loaded file in its world frame,
    by :func:`estimator`'s choice."""
    mscene = _load(scene)
    to_world = np.linalg.inv(scene.camera.view)
    settings = dict(scene.origin.physical["integrator"])
    label = f"{settings['type']} of {scene.name}"
    if mapping["estimator"] == "glpath":
        depth = 2 if settings["type"] == "direct" else settings["max_depth"]
        integrator = mi.load_dict({"type": "glpath", "max_depth": depth, "rr_depth": settings["rr_depth"]})
        return glpath_transport(mscene, integrator, to_world, label)
    integrator = mscene.integrator()

    def path(sampler, ray, si):
        return integrator.sample(mscene, sampler, mi.RayDifferential3f(ray))[0]

    return Transport(mscene, path, None, to_world, False, label)
