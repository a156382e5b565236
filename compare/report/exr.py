"""A comparison's ``images.exr``: which array becomes which layer, and in what precision.

Written by :func:`localmodel.imageio.write_exr_layers` (``compare.report.write_scene``) and
read back by :meth:`compare.comparison.SceneComparison.read_images` through the layer index
in the file's header.
"""

from __future__ import annotations

import numpy as np

from ..comparison import SceneComparison

__all__ = ["EXR_MAP_NAMES", "exr_layer_name", "exr_layers"]


EXR_MAP_NAMES = {"de2000": "dE2000", "flip": "FLIP", "relative": "relative"}
"""An error map's kind as it ends its layer's name in ``images.exr``."""


def exr_layer_name(entry: dict, own_level=None) -> str:
    """The ``images.exr`` layer of an ``image_index`` entry: the tier (``exact``,
    ``physical``) or ``<mode> <N>x<N>`` (``gouraud 16x16``; the mode alone without a
    tessellation), ASCII so that every EXR tool shows it."""
    if entry["kind"] == "reference":
        return entry["tier"]
    level = own_level if entry.get("own") else entry.get("level")
    return entry["mode"] if level is None else f"{entry['mode']} {level}x{level}"


def exr_layers(c: SceneComparison) -> tuple[dict, dict]:
    """``(layers, metadata)`` of a comparison's ``images.exr``
    (:func:`localmodel.imageio.write_exr_layers`): every image (``exact``, ``physical``,
    ``gouraud 16x16``: linear RGB), the physical variance (``physical variance``, per
    channel), every error map (``<image> dE2000``, ``<image> FLIP``, ``<image> relative``:
    the signed relative error of luminance; the model error's ``exact vs physical dE2000``,
    ...: one channel Y, half float: three significant digits, what a map is read for) and
    every region (``highlight region``: 1 inside, 0 outside, half float). Images and
    variances stay float32.
    ``metadata["shadecmp"]``: layer → ``{"array", "key"}``, the comparison's dict and key
    each layer holds (what :meth:`SceneComparison.read_images` reads back)."""
    images = {e["key"]: e for e in c.image_index}
    layers, index = {}, {}

    def add(name, array, where, key):
        layers[name] = array
        index[name] = {"array": where, "key": key}

    for e in c.image_index:
        if e["key"] in c.images:
            add(exr_layer_name(e, c.level), c.images[e["key"]], "images", e["key"])
    for key, v in getattr(c, "variances", {}).items():
        add(f"{key} variance", v, "variances", key)
    for m in c.map_index:
        if m["key"] in c.maps:
            image = "exact vs physical" if m["against"] == "physical" else exr_layer_name(images[m["image"]], c.level)
            add(f"{image} {EXR_MAP_NAMES.get(m['kind'], m['kind'])}", _half(c.maps[m["key"]]), "maps", m["key"])
    for name, mask in c.regions.items():
        add(f"{name} region", np.asarray(mask, np.float16), "regions", name)
    return layers, {"shadecmp": {"scene": c.name, "layers": index}}


def _half(values: np.ndarray) -> np.ndarray:
    """``values`` as float16: finite magnitudes beyond half's range clipped to ±65504, NaN
    and ±Inf kept."""
    a = np.asarray(values, np.float32)
    return np.where(np.isfinite(a), np.clip(a, -65504.0, 65504.0), a).astype(np.float16)
