"""Mitsuba 3 plugins of the *physical* reference tier, one per file.

- :mod:`~reference.plugins.glphong`: ``glphong``, OpenGL's material as a normalised,
  importance-sampled Phong / Blinn–Phong BSDF (:class:`~reference.plugins.glphong.GLPhongBSDF`).
- :mod:`~reference.plugins.glspot`: ``glspot``, OpenGL's spotlight (cosᵉα inside the
  cutoff) as a point emitter (:class:`~reference.plugins.glspot.GLSpotEmitter`).
- :mod:`~reference.plugins.common`: the helpers they share.

Importing the package registers both plugins with Mitsuba, so ``mi.load_dict`` knows
``{"type": "glphong", ...}`` and ``{"type": "glspot", ...}``. What has a built-in
equivalent uses Mitsuba's own plugins instead (``diffuse``, ``point``, ``directional``,
``constant``, ``area``; :func:`reference.physical.components`).
"""

from . import glphong, glspot  # noqa: F401  (each registers its plugin)

__all__ = ["glphong", "glspot"]
