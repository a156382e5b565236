"""Helpers shared by the physical tier's Mitsuba plugins (:mod:`reference.plugins`).

- Property readers that turn a plugin's ``mi.Properties`` into plain Python values with
  a clear error (``_prop_rgb``, ``_prop_vec3``, ``_prop_float``, ``_prop_bool``).
- :func:`pow0`: ``x**e`` with OpenGL's 0⁰ = 1 (``dr.power(0, 0)`` with an array
  exponent is NaN in Dr.Jit).
- :func:`mean3`: the mean of a colour's channels (linear RGB).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from localmodel._platform import dr, mi

__all__ = ["pow0", "mean3", "prop_rgb", "prop_vec3", "prop_float", "prop_bool"]


def pow0(x, e):
    """``x**e`` for ``x ≥ 0`` with OpenGL's 0⁰ = 1, NaN-free (also in AD).

    ``x`` and ``e`` are Dr.Jit arrays (``e`` may be a width-1 array). Lanes with x ≤ 0 give
    1 where e = 0 and 0 otherwise; the power itself only sees positive bases.
    """
    positive = x > 0.0
    p = dr.power(dr.select(positive, x, 1.0), e)
    return dr.select(positive, p, dr.select(e == 0.0, 1.0, 0.0))


def mean3(c):
    """Mean of an ``mi.Color3f``'s channels (a ``mi.Float``)."""
    return (c.x + c.y + c.z) * (1.0 / 3.0)


def prop_rgb(props, name: str, default: Sequence[float]) -> tuple[float, float, float]:
    """An RGB property (linear RGB) as three floats: a float (grey) or any 3-vector / colour."""
    if name not in props:
        return tuple(float(c) for c in default)
    v = props[name]
    if isinstance(v, mi.Object):
        raise TypeError(f"'{name}' must be a constant RGB value (float or 3-vector), "
                        f"not a {type(v).__name__} object")
    if isinstance(v, (int, float)):
        return (float(v),) * 3
    rgb = tuple(float(c) for c in v)
    if len(rgb) != 3:
        raise ValueError(f"'{name}' must have 3 components, got {len(rgb)}")
    return rgb


def prop_vec3(props, name: str, default: Sequence[float]) -> tuple[float, float, float]:
    """A 3-vector property (a position or direction) as three floats."""
    if name not in props:
        return tuple(float(c) for c in default)
    v = tuple(float(c) for c in props[name])
    if len(v) != 3:
        raise ValueError(f"'{name}' must have 3 components, got {len(v)}")
    return v


def prop_float(props, name: str, default: float) -> float:
    return float(props[name]) if name in props else float(default)


def prop_bool(props, name: str, default: bool) -> bool:
    return bool(props[name]) if name in props else bool(default)


LOBES = ("phong", "blinn")
"""The specular lobes of OpenGL's model: the lecture's R·V and GL's half vector."""


def gl_material_props(plugin: str, props, diffuse: Sequence[float], lobe: str) -> tuple:
    """``(diffuse, specular, shininess, lobe, two_sided)`` of a GL material given to the
    BSDF ``plugin`` (its ``diffuse`` and ``lobe`` defaults), checked: reflectances
    non-negative, shininess finite and ≥ 0, the lobe one of :data:`LOBES`."""
    d = prop_rgb(props, "diffuse", diffuse)
    s = prop_rgb(props, "specular", (0.0, 0.0, 0.0))
    shininess = prop_float(props, "shininess", 0.0)
    lobe = props.get("lobe", lobe)
    if lobe not in LOBES:
        raise ValueError(f"{plugin}: 'lobe' must be one of {LOBES}, got {lobe!r}")
    if min(d) < 0 or min(s) < 0:
        raise ValueError(f"{plugin}: 'diffuse' and 'specular' must be non-negative")
    if not (shininess >= 0.0 and math.isfinite(shininess)):
        raise ValueError(f"{plugin}: 'shininess' must be finite and >= 0, got {shininess}")
    return d, s, shininess, lobe, prop_bool(props, "two_sided", False)


def gl_reflection_flags(two_sided: bool) -> list:
    """The components of a GL material's BSDF, ``[diffuse, glossy]`` reflection flags, on
    the front side, and on the back side too when ``two_sided``."""
    sides = mi.BSDFFlags.FrontSide | (mi.BSDFFlags.BackSide if two_sided else mi.BSDFFlags.Empty)
    return [mi.BSDFFlags.DiffuseReflection | sides, mi.BSDFFlags.GlossyReflection | sides]
