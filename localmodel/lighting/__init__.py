"""The one lighting function: OpenGL 2.1's fixed-function lighting (section 2.14.1), in Dr.Jit.

:func:`light` evaluates GL's lighting equation at eye-space points, for every mode of the
local model (flat, Gouraud and Phong: ``localmodel.shading``) and for the exact tier
(``reference.exact``)::

    c = e_m + a_m·a_global
        + Σ_i att_i · spot_i · [ a_m·a_i + (n⊙L_i)·d_m·d_i + f_i·(n⊙h_i)^s · s_m·s_i ]

The equation in full, its singular points and its precision are in
:mod:`~localmodel.lighting.kernel`'s docstring and :func:`light`'s Notes. The package is cut
by stage; each module imports only the ones above it:

- :mod:`~localmodel.lighting.numerics`: the power x^e and its accurate form near 1, 2^t, the
  dot product without FMA, unit vectors, saturation, δ = 1 − cos, and the overflow bound
  that decides whether saturation is traced;
- :mod:`~localmodel.lighting.cone`: the spotlight's cone rule (:func:`cos_cutoff`,
  :func:`spot_cone`) and the spotlight factor, one rule for every tier;
- :mod:`~localmodel.lighting.state`: a scene's lights, light model and materials in eye
  space, prepared once (:class:`LightingSetup`, :class:`MaterialArrays`, the per-light
  terms, :func:`precision_types`), with the constant packing and signature of frozen kernels;
- :mod:`~localmodel.lighting.kernel`: :func:`light` (the general loop and the fast
  per-light term), the specular cosine and GL's colour sum (:func:`color_sum`).

Frames and units: eye space throughout (the eye at the origin looking down −z), scene units;
colours linear RGB (alpha is not carried).

Every public name is importable from here (``from localmodel.lighting import light``).
"""

from __future__ import annotations

from .cone import NARROW_CUTOFF, cos_cutoff, spot_cone
from .kernel import color_sum, light
from .numerics import unit_normal
from .state import LightingSetup, MaterialArrays, Precision, normal_bound, precision_types

__all__ = ["Precision", "precision_types", "MaterialArrays", "LightingSetup", "light", "color_sum",
           "unit_normal", "cos_cutoff", "spot_cone", "NARROW_CUTOFF", "normal_bound"]
