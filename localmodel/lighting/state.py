"""What the lighting needs from a scene, prepared once: :class:`LightingSetup`.

GL 2.1 §2.14.1's state (table 2.11: each light's position, colours, attenuation and spot
parameters; the light model; the materials) as the kernel reads it:

- :func:`precision_types`: the Dr.Jit types of ``"float32"`` or ``"float64"``;
- :class:`MaterialArrays`: the material terms at the shaded points;
- ``_LightTerms``: one light in eye space (position or direction, a light farther than
  ``_FAR`` kept as direction and distance, attenuation, the cone test of
  :func:`~localmodel.lighting.spot_cone`), with the facts that decide which code is traced;
- :func:`normal_bound`: the longest eye-space normal a scene can give the kernel;
- :class:`LightingSetup`: the scene's lights, light model and materials, and which terms the
  kernel traces.

The kernel is *traced from the scene*: a term the scene cannot use (no spotlight, black
specular, no attenuation, no local viewer, ...) is not in it, and every number that may
change between frames of a sweep is an opaque Dr.Jit variable, so a sweep reuses one
compiled kernel. With ``LightingSetup(..., packed=True)`` those numbers are instead slots
(``_Slot``, ``_Table``) of one array uploaded per frame (:meth:`LightingSetup.constants`,
read by :meth:`LightingSetup.bound`), and the setup's :meth:`~LightingSetup.signature` names
everything the trace depends on: what ``localmodel.shade`` needs to replay a frozen frame
(``dr.freeze``) for any values.

Frames and units: eye space (positions and spot directions transformed by the camera's view
and the light's transform, :meth:`localmodel.scene.Light.eye_position`), scene units;
colours linear RGB (alpha is not carried); attenuation k0 unitless, k1 per scene unit, k2
per square unit; shininess and spot exponents unitless.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass, fields
from types import SimpleNamespace
from typing import Any, Sequence

import numpy as np

from .._platform import dr, jit, to_jit
from ..scene import Light, Material, Scene
from .cone import spot_cone
from .numerics import _may_overflow

__all__ = ["Precision", "precision_types", "MaterialArrays", "LightingSetup", "normal_bound"]

Precision = str  # "float32" | "float64"


def precision_types(precision: Precision) -> SimpleNamespace:
    """Dr.Jit types for ``"float32"`` or ``"float64"``: Float, Array3, UInt32, Bool."""
    if precision == "float32":
        return SimpleNamespace(name=precision, Float=jit.Float, Array3=jit.Array3f, UInt32=jit.UInt32,
                               Bool=jit.Bool, np=np.float32)
    if precision == "float64":
        return SimpleNamespace(name=precision, Float=jit.Float64, Array3=jit.Array3f64, UInt32=jit.UInt32,
                               Bool=jit.Bool, np=np.float64)
    raise ValueError(f"precision must be 'float32' or 'float64' (got {precision!r})")


def _opaque3(T, v: Sequence[float]):
    return T.Array3(*(dr.opaque(T.Float, float(x)) for x in v[:3]))


@dataclass(frozen=True)
class _Slot:
    """A constant's place in a packed setup's constant array: ``size`` (1 or 3) values
    from ``index``."""

    index: int
    size: int


@dataclass(frozen=True)
class _Table:
    """A table of ``rows`` × ``stride`` constants (one row per object or material), at
    ``base`` of the packed constant array, or in ``data`` (its own uploaded array)."""

    base: int
    rows: int
    stride: int
    data: Any = None


def _nonzero(v: Sequence[float]) -> bool:
    return any(float(x) != 0.0 for x in v[:3])


@dataclass
class MaterialArrays:
    """Material terms at the shaded points: Array3 (linear RGB) ``ambient``, ``diffuse``,
    ``specular``, ``emission``, and Float ``shininess``. Either one opaque value for all
    points or gathered per point; ``None`` marks a term that is zero for every object.
    """

    ambient: Any
    diffuse: Any
    specular: Any
    emission: Any
    shininess: Any


class _LightTerms:
    """One light in eye space, with the facts that decide which code is traced."""

    def __init__(self, light: Light, view: np.ndarray, T, any_ambient: bool, any_specular: bool,
                 saturate_colours: bool, const: "LightingSetup"):
        scalar, vec3 = const._scalar, const._vec3
        p = light.eye_position(view)
        self.positional = p[3] != 0.0
        k0, k1, k2 = light.attenuation
        # A constant attenuation alone is a constant factor: fold it into the colours.
        self.attenuated = self.positional and (k1 != 0.0 or k2 != 0.0)
        self.k0_zero = self.attenuated and k0 == 0.0
        scale = 1.0 / k0 if (self.positional and not self.attenuated) else 1.0
        self.has_ambient = any_ambient and _nonzero(light.ambient)
        self.has_diffuse = _nonzero(light.diffuse)
        self.has_specular = any_specular and _nonzero(light.specular)
        self.far = False
        if self.positional:
            # P = xyz / w; a light so far away that |P − V|² would leave the precision's
            # range is kept as a unit direction P̂ and a distance σ: P − V = σ (P̂ − V / σ).
            xyz = np.asarray(p[:3], dtype=np.float64)
            big = float(np.max(np.abs(xyz)))
            unit = xyz / big if big > 0 else xyz
            with np.errstate(over="ignore", divide="ignore"):
                sigma = big / abs(p[3]) * float(np.linalg.norm(unit))
            if sigma > _FAR[T.name]:
                self.far = True
                direction = unit / np.linalg.norm(unit) * np.sign(p[3])
                self.P = vec3(direction)
                self.sigma = scalar(min(sigma, float(np.finfo(T.np).max)))
                self.inv_sigma = scalar(1.0 / sigma)
            else:
                self.P = vec3(xyz / p[3])
        else:
            d = p[:3]
            length = np.linalg.norm(d)
            self.L = vec3(d / length if length > 0 else d)
        if self.attenuated:
            self.k = [scalar(k) for k in (k0, k1, k2)]

        def colour(c):
            v = np.multiply(c[:3], scale)
            if saturate_colours:    # a folded 1/k0 may leave the precision's range
                m = float(np.finfo(T.np).max)
                v = np.clip(v, -m, m)
            return vec3(v)

        self.ambient = colour(light.ambient) if self.has_ambient else None
        self.diffuse = colour(light.diffuse) if self.has_diffuse else None
        self.specular = colour(light.specular) if self.has_specular else None
        self.spot = light.is_spot
        if self.spot:
            s = light.eye_spot_direction(view)
            length = np.linalg.norm(s)
            self.s_hat = vec3(s / length if length > 0 else s)
            # The cone test of spot_cone: −L·ŝ ≥ cos(cutoff), or for a cone narrower than
            # 1° 1 − cos(angle) = |L + ŝ|²/2 ≤ 2 sin²(cutoff/2).
            self.narrow, threshold = spot_cone(light.spot_cutoff)
            if self.narrow:
                self.delta_cutoff = scalar(threshold)
            else:
                self.cos_cutoff = scalar(threshold)
            self.spot_exp = scalar(light.spot_exponent) if light.spot_exponent != 0.0 else None
            self.precise_spot = light.spot_exponent > 128.0


_FAR = {"float32": 2.0 ** 60, "float64": 2.0 ** 500}
"""Distance |P| beyond which a positional light is kept as direction and distance."""


def normal_bound(scene: Scene) -> float:
    """The largest eye-space vertex normal length of the scene's lit objects (float64).

    GLUT solids have unit object-space normals; a mesh's are measured. The normal matrix
    (inverse transpose of the modelview's upper 3x3) scales them by at most its largest
    singular value.
    """
    view = scene.camera.view
    bound = 0.0
    for o in scene.objects:
        if not o.lit:
            continue
        mv = o.modelview(view)[:3, :3]
        try:
            scale = float(np.linalg.norm(np.linalg.inv(mv), 2))
        except np.linalg.LinAlgError:
            return math.inf
        length = 1.0
        if o.mesh_data is not None and len(o.mesh_data.normals):
            length = float(np.max(np.linalg.norm(o.mesh_data.normals, axis=1)))
        bound = max(bound, scale * length)
    return bound


class LightingSetup:
    """Everything the lighting function needs from a scene, in eye space, as Dr.Jit values.

    Build once per scene and precision; :func:`light` traces only the terms it flags.

    Parameters
    ----------
    scene : Scene
    T : precision_types(...)
    max_normal_length : float, optional
        Bound on the length of the normals :func:`light` will be given (default: the
        scene's own vertex normals, :func:`normal_bound`; 1 with ``options.normalize``).
        Decides, with the colours and attenuations, whether the saturating arithmetic
        described in :func:`light` is traced.
    packed : bool
        Keep every number (light positions and colours, attenuations, cone cosines, the
        materials of :meth:`uniform_material` and the tables of :meth:`table`) as a slot
        of one constant array instead of an opaque variable each: upload
        :meth:`constants` once and light with :meth:`bound` (a frozen frame replays with
        new values; ``localmodel.shade``). Unpacked (the default), the setup is ready to use.
    """

    def __init__(self, scene: Scene, T, max_normal_length: float | None = None, packed: bool = False):
        self.T = T
        self._packed: list[float] | None = [] if packed else None
        self.buf = None
        lit = [o for o in scene.objects if o.lit]
        mats = [m for o in lit for m in ((o.material, o.back_material) if scene.light_model.two_side else (o.material,))]
        self.any_ambient = any(_nonzero(m.ambient) for m in mats)
        self.any_specular = any(_nonzero(m.specular) for m in mats)
        self.any_emission = any(_nonzero(m.emission) for m in mats)
        # a shininess is 0 where it rounds to 0 in the precision (1e-50 is 0 in float32)
        zero = lambda s: T.np(s) == 0  # noqa: E731
        shiny = {zero(m.shininess) for m in mats if _nonzero(m.specular)}
        self.shininess_zero = shiny == {True}     # every visible power is 0⁰ = 1: no power at all
        # 0⁰ needs a guard wherever any material has shininess 0, specular or not: a black
        # specular times NaN is still NaN
        self.shininess_mixed = not self.shininess_zero and any(zero(m.shininess) for m in mats)
        # Shininess beyond GL's 128 (options.extended): the power from 1 − cos, see light()
        self.precise_specular = any(m.shininess > 128.0 for m in mats)
        self.normalize = scene.options.normalize
        self.max_value = float(np.finfo(T.np).max)
        if max_normal_length is None:
            max_normal_length = 1.0 if self.normalize else normal_bound(scene)
        self.saturate = _may_overflow(scene, mats, 1.0 if self.normalize else max_normal_length, self.max_value)
        view = scene.camera.view
        self.lights = [_LightTerms(li, view, T, self.any_ambient, self.any_specular, self.saturate, self)
                       for li in scene.lights]
        self.any_specular = self.any_specular and any(t.has_specular for t in self.lights)
        g = scene.light_model.ambient
        self.global_ambient = self._colour(g) if (self.any_ambient and _nonzero(g)) else None
        self.local_viewer = scene.light_model.local_viewer
        self.separate_specular = scene.light_model.separate_specular
        self.model = scene.options.specular
        self.clamp = scene.options.clamp

    # ---- Constants: opaque variables, or slots of the packed array ----

    def _scalar(self, x: float):
        if self._packed is None:
            return dr.opaque(self.T.Float, float(x))
        self._packed.append(float(x))
        return _Slot(len(self._packed) - 1, 1)

    def _vec3(self, v: Sequence[float]):
        if self._packed is None:
            return _opaque3(self.T, v)
        self._packed.extend(float(x) for x in v[:3])
        return _Slot(len(self._packed) - 3, 3)

    def _colour(self, c):
        if self.saturate:
            c = np.clip(np.asarray(c[:3], np.float64), -self.max_value, self.max_value)
        return self._vec3(c)

    def table(self, rows: np.ndarray) -> _Table:
        """A table of constants, ``rows`` (n, k) float64, read with :meth:`lookup`: in the
        packed array, or uploaded on its own."""
        rows = np.atleast_2d(np.asarray(rows, np.float64))
        n, k = rows.shape
        if self._packed is None:
            with np.errstate(over="ignore"):
                return _Table(0, n, k, to_jit(self.T.Float, rows.astype(self.T.np).ravel()))
        base = len(self._packed)
        self._packed.extend(rows.ravel().tolist())
        return _Table(base, n, k)

    def lookup(self, table: _Table, index, column: int):
        """``table[index, column]`` for a UInt32 ``index`` per point (Float)."""
        data = self.buf if table.data is None else table.data
        if data is None:
            raise RuntimeError("a packed LightingSetup is read through bound(constants)")
        return dr.gather(self.T.Float, data, table.base + table.stride * index + column)

    def constants(self) -> np.ndarray:
        """The packed constants, in the setup's precision (values beyond its range are ±∞,
        as ``dr.opaque`` would make them), to upload once and pass to :meth:`bound`."""
        if self._packed is None:
            raise ValueError("constants() is for a LightingSetup(..., packed=True)")
        with np.errstate(over="ignore"):
            return np.asarray(self._packed, dtype=np.float64).astype(self.T.np)

    def bound(self, buf, *extra):
        """A copy of this packed setup whose constants are read from ``buf`` (the uploaded
        :meth:`constants`, a Float array), and ``extra`` (material arrays, lists of them)
        with their slots read from it too: ``(setup, *extra)`` when ``extra`` is given."""
        T = self.T
        made = []

        def value(x):
            if isinstance(x, _Slot):
                v = [dr.gather(T.Float, buf, x.index + k) for k in range(x.size)]
                made.extend(v)
                return v[0] if x.size == 1 else T.Array3(*v)
            if isinstance(x, list):
                return [value(v) for v in x]
            if isinstance(x, MaterialArrays):
                return MaterialArrays(*(value(getattr(x, f.name)) for f in fields(x)))
            if isinstance(x, _LightTerms):
                t = copy.copy(x)
                t.__dict__ = {k: value(v) for k, v in vars(x).items()}
                return t
            return x

        new = copy.copy(self)
        new.__dict__ = {k: value(v) for k, v in vars(self).items()}
        new.buf, new._packed = buf, None
        bound_extra = [value(x) for x in extra]
        # The constants as evaluated scalars, in one kernel of one lane: a kernel reads an
        # evaluated scalar once, where an unevaluated gather would be repeated in every lane.
        if made:
            dr.eval(*made)
        return (new, *bound_extra) if extra else new

    def signature(self, *extra) -> tuple:
        """Everything the traced kernel depends on, as a hashable tuple: every flag, the
        precision, and where each constant sits (its value is not in it): two packed
        setups with the same signature trace the same code, for any constants. ``extra``:
        more of what the caller traces from (material arrays, tables, flags)."""
        def sig(x):
            if x is None or isinstance(x, (bool, int, float, str, _Slot)):
                return x
            if isinstance(x, np.generic):        # a numpy bool or number
                return x.item()
            if isinstance(x, _Table):
                return ("table", x.base, x.rows, x.stride)
            if isinstance(x, (list, tuple)):
                return tuple(sig(v) for v in x)
            if isinstance(x, MaterialArrays):
                return ("material", *(sig(getattr(x, f.name)) for f in fields(x)))
            if isinstance(x, _LightTerms):
                return ("light", *sorted((k, sig(v)) for k, v in vars(x).items()))
            if isinstance(x, SimpleNamespace):
                return x.name
            # a Dr.Jit value here would be baked into the signature's kernel unseen
            raise TypeError(f"LightingSetup.signature: no signature for {type(x).__name__}")

        if self._packed is None:
            raise ValueError("signature() is for a LightingSetup(..., packed=True)")
        own = tuple(sorted((k, sig(v)) for k, v in vars(self).items() if k not in ("_packed", "buf")))
        return own + (len(self._packed),) + sig(extra)

    # ---- Materials ----

    def uniform_material(self, m: Material) -> MaterialArrays:
        """One material for every point, as constants."""
        return MaterialArrays(
            ambient=self._colour(m.ambient) if self.any_ambient else None,
            diffuse=self._colour(m.diffuse),
            specular=self._colour(m.specular) if self.any_specular else None,
            emission=self._colour(m.emission) if self.any_emission else None,
            shininess=self._scalar(m.shininess) if self.any_specular and not self.shininess_zero else None,
        )

    def material_table(self, materials: Sequence[Material]) -> _Table:
        """The materials as a :meth:`table` of rows (ambient, diffuse, specular, emission:
        linear RGB; shininess), colours saturated where the setup saturates."""
        rows = np.array([[*m.ambient[:3], *m.diffuse[:3], *m.specular[:3], *m.emission[:3], m.shininess]
                         for m in materials], dtype=np.float64)
        if self.saturate:
            rows[:, :12] = np.clip(rows[:, :12], -self.max_value, self.max_value)
        return self.table(rows)

    def gathered_material(self, materials: Sequence[Material] | _Table, index) -> MaterialArrays:
        """Per-point materials: ``materials[index]`` for a UInt32 ``index`` per point
        (``materials``: a list, or its :meth:`material_table`)."""
        table = materials if isinstance(materials, _Table) else self.material_table(materials)

        def colour(k):
            return self.T.Array3(*(self.lookup(table, index, 3 * k + c) for c in range(3)))

        return MaterialArrays(
            ambient=colour(0) if self.any_ambient else None,
            diffuse=colour(1),
            specular=colour(2) if self.any_specular else None,
            emission=colour(3) if self.any_emission else None,
            shininess=self.lookup(table, index, 12) if self.any_specular and not self.shininess_zero else None,
        )
