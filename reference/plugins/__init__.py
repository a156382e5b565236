"""Mitsuba 3 plugins of the *physical* reference tier, one per file.

- :mod:`~reference.plugins.glphong`: ``glphong``, OpenGL's material as a normalised,
  importance-sampled Phong / Blinn–Phong BSDF (:class:`~reference.plugins.glphong.GLPhongBSDF`).
- :mod:`~reference.plugins.glspot`: ``glspot``, OpenGL's spotlight (cosᵉα inside the
  cutoff) as a point emitter (:class:`~reference.plugins.glspot.GLSpotEmitter`).
- :mod:`~reference.plugins.glterms`: ``glterms``, OpenGL's diffuse and specular terms in
  Mitsuba's BSDF interface (not physical: the GL side of the model-error decomposition,
  :class:`~reference.plugins.glterms.GLTermsBSDF`).
- :mod:`~reference.plugins.glpath`: ``glpath``, Mitsuba's path tracer with next-event
  estimation to every light at every vertex, as OpenGL sums over its lights
  (:class:`~reference.plugins.glpath.GLPathIntegrator`).
- :mod:`~reference.plugins.common`: the helpers they share.

Importing the package registers the plugins with Mitsuba, so ``mi.load_dict`` knows
``{"type": "glphong", ...}``, ``{"type": "glspot", ...}``, ``{"type": "glterms", ...}`` and
``{"type": "glpath", ...}``. What has a built-in
equivalent uses Mitsuba's own plugins instead (``diffuse``, ``point``, ``directional``,
``constant``, ``area``; :func:`reference.physical.mitsuba_scene`).
"""

from . import glpath, glphong, glspot, glterms  # each registers its plugin

__all__ = ["glphong", "glspot", "glterms", "glpath"]
