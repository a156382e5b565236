"""The one lighting function: OpenGL 2.1's fixed-function lighting (section 2.14.1).

Eye space throughout; u⊙v = max(u·v, 0). For a point V with normal n and material m::

    c = e_m + a_m·a_global
        + Σ_i att_i · spot_i · [ a_m·a_i + (n⊙L_i)·d_m·d_i + f_i·(n⊙h_i)^s · s_m·s_i ]

- positional light (w ≠ 0): L_i = normalize(P_i − V), d = |P_i − V|,
  att_i = 1 / (k0 + k1·d + k2·d²); directional (w = 0): L_i = normalize(P_i.xyz), att_i = 1;
- spot_i = 1 if cutoff = 180, else (−L_i·ŝ_i)^e if −L_i·ŝ_i ≥ cos(cutoff), else 0
  (applied to directional lights too, as Mesa does);
- f_i = 1 if n·L_i > 0 else 0; Blinn (OpenGL): h_i = normalize(L_i + E) with E = (0, 0, 1),
  or normalize(−V) with a local viewer; Phong (the seed): (R_i⊙E)^s, R_i = 2(n·L_i)n − L_i;
- 0⁰ = 1 (shininess 0, spot exponent 0);
- separate specular: the specular sum is a second colour, clamped on its own.

Singular points (the light at the point, L = −E, a point at the eye, a zero normal under
GL_NORMALIZE, a zero spot axis) and values beyond the precision's range have defined,
documented results, never NaN for a valid scene: see :func:`light`, Notes. Where float32
loses precision and why is measured by ``compare.stability``.

Colours are linear RGB (alpha is not carried). The kernel is *traced from the scene*:
a term the scene cannot use (no spotlight, black specular, no attenuation, no local
viewer, ...) is not in it, and every number that may change between frames of a sweep is
an opaque Dr.Jit variable, so a sweep reuses one compiled kernel. With
``LightingSetup(..., packed=True)`` those numbers are instead slots of one array uploaded
per frame (:meth:`LightingSetup.constants`, read by :meth:`LightingSetup.bound`), and the
setup's :meth:`~LightingSetup.signature` names everything the trace depends on: what
``localmodel.shade`` needs to replay a frozen frame (``dr.freeze``) for any values.

References: OpenGL 2.1 specification, section 2.14.1 and table 2.11; Mesa's
``src/mesa/main/ffvertex_prog.c``; B. T. Phong, "Illumination for computer generated
pictures", CACM 18(6), 1975; J. F. Blinn, "Models of light reflection for computer
synthesized pictures", SIGGRAPH 1977.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass, fields
from types import SimpleNamespace
from typing import Any, Sequence

import numpy as np

from ._platform import dr, jit, to_jit
from .scene import Light, Material, Scene

__all__ = ["Precision", "precision_types", "MaterialArrays", "LightingSetup", "light", "color_sum",
           "unit_normal", "cos_cutoff", "spot_cone", "NARROW_CUTOFF", "normal_bound"]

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


def cos_cutoff(cutoff_degrees: float) -> float:
    """cos(cutoff) as sin(90° − cutoff): exactly 0 at 90° and 1 at 0°.

    ``cos(radians(90))`` is 6.1e-17, which would put the points exactly perpendicular to
    the spot axis (−L·ŝ = 0) outside a 90° cone; GL 2.1's rule (spot_i = 0 only where
    −L·ŝ < cos(cutoff)) puts them inside.
    """
    return math.sin(math.radians(90.0 - cutoff_degrees))


NARROW_CUTOFF = 1.0
"""Cutoffs (degrees) below this are tested on 1 − cos(angle) instead of the cosine."""


def spot_cone(cutoff_degrees: float) -> tuple[bool, float]:
    """The spotlight's cone test, one rule for every tier (GL 2.1 §2.14.1).

    A point is inside the cone, and lit with (−L·ŝ)^e, where −L·ŝ ≥ cos(cutoff): the
    boundary is inside. Returns ``(narrow, threshold)``:

    - ``narrow`` False: test the cosine, −L·ŝ ≥ ``threshold`` = :func:`cos_cutoff`
      (exactly 0 at 90°, so the points perpendicular to the axis are lit);
    - ``narrow`` True (cutoff below :data:`NARROW_CUTOFF`): test 1 − cos(angle),
      computed without cancellation as |L + ŝ|²/2, against ``threshold`` =
      1 − cos(cutoff) = 2 sin²(cutoff/2). −L·ŝ rounds to 1 within 3.4e-4 rad in float32,
      so the cosine test would make a 0° cone light a finite one.

    Used by :func:`light` (the local model and the exact tier) and by the physical tier's
    ``glspot`` emitter (``reference.plugins.glspot``).
    """
    if cutoff_degrees < NARROW_CUTOFF:
        return True, 2.0 * math.sin(math.radians(cutoff_degrees) / 2.0) ** 2
    return False, cos_cutoff(cutoff_degrees)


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


def _dot(u, v):
    """u·v as a plain sum of products, without fused multiply-add.

    ``dr.dot`` contracts to FMA, which turns an exact cancellation into a product's
    rounding error: n = (a, 0, a) against L = (−b, b, b) gives ±6e-10 instead of 0, and
    the gate f_i = [n·L > 0] flips where GL (Mesa's DP3) gives exactly 0.
    """
    return u.x * v.x + u.y * v.y + u.z * v.z


def _unit(v):
    """v / |v|, and (0, 0, 0) for the zero vector (``dr.normalize(0)`` is NaN).

    Used for the light vector, the eye vector and the half vector, whose singular cases
    (light at the point, point at the eye, L = −E) are documented in :func:`light`.
    """
    sq = dr.squared_norm(v)
    return dr.select(sq > 0.0, v * dr.rsqrt(sq), 0.0)


def unit_normal(n, T):
    """n / |n| for normals of any length, (0, 0, 0) for the zero normal.

    Scale-robust: n is first divided by its largest component (clamped to the smallest
    normal float, so the reciprocal stays finite), so normals whose squared length would
    under- or overflow the precision (|n| below 1e-19 or above 1e19 in float32, as after
    ``glScalef(1e20)``) still come out unit to rounding. A zero normal (a vertex whose
    adjacent face normals cancel, or a degenerate face) stays zero: it is lit by emission
    and ambient only.
    """
    big = dr.maximum(dr.maximum(dr.abs(n.x), dr.abs(n.y)), dr.abs(n.z))
    u = n * dr.rcp(dr.maximum(big, float(np.finfo(T.np).tiny)))
    return dr.select(big > 0.0, u * dr.rsqrt(dr.squared_norm(u)), 0.0)


_EXP2_LOW = {"float32": -126.0, "float64": -1022.0}
"""Below 2^this a power is 0: the precision's normal range ends there (Dr.Jit flushes
subnormals to zero on its worker threads), and Dr.Jit 1.5's float64 ``exp2`` returns
−∞ for arguments in [−1024, −1023.5) (so ``dr.power`` does: (1.5e-31)^10 = −∞)."""


def _exp2(t, T):
    """2^t, 0 below the normal range (see ``_EXP2_LOW``)."""
    return dr.select(t < _EXP2_LOW[T.name], 0.0, dr.exp2(t))


def _power(x, e, zero_possible: bool, T):
    """x^e for x ≥ 0 with OpenGL's 0⁰ = 1 (``dr.power(0, 0)`` is NaN).

    As ``dr.power`` (2^(e·log2 x)), but results below the normal range are 0 instead of
    Dr.Jit's float64 −∞ near 2^-1024.
    """
    p = _exp2(e * dr.log2(x), T)
    return dr.select(e == 0, 1.0, p) if zero_possible else p


def _power_in_range(x, e, zero_possible: bool, T):
    """x^e for finite x ≥ 0 and results within range, as :func:`_power` but in float32
    without the special-value branches of ``dr.log2``/``dr.exp2`` that such inputs never
    take (x < 0, x = ∞, NaN, 2^t beyond the range): Dr.Jit 1.5's own polynomials
    (Cephes: log(1 + z) = z − z²/2 + z³·P(z) on [√½, √2), 2^w on [−½, ½]) and exponent
    handling, so the results are the same bit for bit. x = 0 (and subnormal x, which the
    parallel launches treat as 0) gives 0; results below 2^-126 are 0 (``_EXP2_LOW``).
    """
    if T.name != "float32":
        return _power(x, e, zero_possible, T)
    UInt32, Int32, Float = jit.UInt32, jit.Int32, T.Float
    # ---- log2(x) = k + ln(1 + z)·log2(e), x = m·2^k, 1 + z = m ∈ [√½, √2) ----
    bits = dr.reinterpret_array(UInt32, x)
    m = dr.reinterpret_array(Float, (bits & 0x807FFFFF) | 0x3F000000)      # [0.5, 1)
    big = m >= 0.7071067690849304
    z = m + (dr.select(big, 0.0, m) - 1.0)
    z2 = z * z
    z4 = z2 * z2
    z8 = z4 * z4
    P = dr.fma(z8, 0.07037683576345444,
               dr.fma(z4, dr.fma(z2, dr.fma(z, -0.11514610052108765, 0.11676998436450958),
                                 dr.fma(z, -0.12420140951871872, 0.14249323308467865)),
                      dr.fma(z2, dr.fma(z, -0.16668057441711426, 0.2000071406364441),
                             dr.fma(z, -0.24999994039535522, 0.3333333134651184))))
    ln1p = z + dr.fma(-0.5, z2, P * (z * z2))
    k = Float(Int32((bits & 0x7F800000) >> 23) - 127)
    lg = dr.fma(ln1p, 1.4426950216293335, dr.select(big, k + 1.0, k))
    # ---- 2^t = 2^n · 2^w, t = n + w, w ∈ (−½, ½] ----
    t = e * lg
    fl = dr.floor(t)
    w = t - fl
    up = w > 0.5
    w = dr.select(up, w - 1.0, w)
    w2 = w * w
    w4 = w2 * w2
    q = dr.fma(w, dr.fma(w4, dr.fma(w, 1.5353361959569156e-4, 1.3398873852565885e-3),
                         dr.fma(w2, dr.fma(w, 9.61843691766262e-3, 5.5503323674201965e-2),
                                dr.fma(w, 0.24022647738456726, 0.6931471824645996))), 1.0)
    n = Int32(dr.select(up, fl + 1.0, fl))
    p = q * dr.reinterpret_array(Float, UInt32(n + 127) << 23)
    p = dr.select((x > 0.0) & (t >= _EXP2_LOW[T.name]), p, 0.0)
    return dr.select(e == 0, 1.0, p) if zero_possible else p


def _may_overflow(scene: Scene, mats: Sequence[Material], normal_length: float, max_value: float) -> bool:
    """Whether any term of the equation can leave the precision's range (a scene fact).

    A bound on every product: |material| · |light| · att_max · max(1, |n|, b^s), with
    att_max = 1/k0 (infinite when k0 = 0) and b the power's largest base (|n| for Blinn,
    |R| for Phong), summed over the terms, against the largest finite value with a
    margin of 16.
    """
    def mag(v):
        return max(abs(float(x)) for x in v[:3])

    with np.errstate(over="ignore", divide="ignore", invalid="ignore"):
        c_m = max([mag(getattr(m, k)) for m in mats for k in ("ambient", "diffuse", "specular", "emission")] + [0.0])
        s_max = max([m.shininess for m in mats] + [0.0])
        n = np.float64(normal_length)
        # the power's base: n·h ≤ |n| (Blinn); R·E ≤ |R| = √(4(n·L)²(|n|² − 1) + 1) (Phong)
        base = n if scene.options.specular == "blinn" else np.sqrt(4.0 * n * n * max(n * n - 1.0, 0.0) + 1.0)
        geom = max(1.0, float(n), float(np.power(base, s_max)) if base > 1 else 1.0)
        total = c_m * (1.0 + mag(scene.light_model.ambient))
        for li in scene.lights:
            k0, k1, k2 = li.attenuation
            positional = li.position[3] != 0.0
            attenuated = positional and (k1 != 0.0 or k2 != 0.0)
            if attenuated:
                att = math.inf if k0 == 0.0 else 1.0 / k0
                c_l = max(mag(li.ambient), mag(li.diffuse), mag(li.specular))
            else:
                c_l = max(mag(li.ambient), mag(li.diffuse), mag(li.specular)) / (k0 if positional else 1.0)
                att = 1.0
            total += 3.0 * float(np.float64(c_m) * np.float64(c_l) * np.float64(att) * np.float64(geom))
    return not (total < max_value / 16.0)


def _sat(x, setup: LightingSetup):
    """Saturate at ± the largest finite value (traced only where the scene can overflow)."""
    return dr.clip(x, -setup.max_value, setup.max_value) if setup.saturate else x


def _delta(a, b, check_a: bool, check_b: bool):
    """δ = 1 − a·b for unit vectors a, b, as |a − b|²/2 (no cancellation near a = b).

    A zero a or b (the documented singular cases) gives a·b = 0, δ = 1.
    """
    delta = 0.5 * dr.squared_norm(a - b)
    ok = None
    for v, check in ((a, check_a), (b, check_b)):
        if check:
            nz = dr.squared_norm(v) > 0.0
            ok = nz if ok is None else ok & nz
    return delta if ok is None else dr.select(ok, delta, 1.0)


def light(V, n, m: MaterialArrays, setup: LightingSetup, unit_normals: bool = False):
    """Lit colour at eye-space points: the equation in this module's docstring.

    Parameters
    ----------
    V : Array3 (float32 or float64)
        Points, eye space (the eye at the origin looking down −z).
    n : Array3
        Normals, eye space, used as given (unit only when the caller normalised them, as
        with ``GL_NORMALIZE``).
    m : MaterialArrays
        Material at each point (front, or back with ``-n`` for two-sided back faces).
    setup : LightingSetup
        The scene's lights and light model.
    unit_normals : bool
        The caller has normalised ``n`` (Phong shading): lets shininess above 128 use
        the accurate form of the power (below).

    Returns
    -------
    (primary, secondary) : (Array3, Array3 or None)
        Linear RGB. ``secondary`` is the specular sum when the scene uses
        ``separate_specular``, else ``None`` (specular is in ``primary``). Each is clamped
        to [0, 1] when ``options.clamp`` (GL's vertex colour clamp).

    Notes
    -----
    Singular and extreme cases have defined results, never NaN for a valid scene:

    - **Light at the point** (P = V, d = 0): the light direction is undefined; L = 0, so
      n·L = 0 (no diffuse, f_i = 0: no specular) and −L·ŝ = 0 for a spotlight. What
      remains is the ambient term att·a_m·a_i (zero behind a spot cone narrower than 90°).
      A light nearer to the point than the precision resolves eye-space positions
      (about |V|·6e-8 in float32) is the same case.
    - **Light at the point with k0 = 0**: att = 1/(k1·d + k2·d²) is infinite, so the
      attenuation is capped at the largest finite value of the precision (3.4e38 in
      float32, 1.8e308 in float64) and every product saturates there (below): the light's
      ambient term comes out as that value times a_m·a_i (so 1, or 0 where a_m·a_i ≤ 0,
      after clamping), its diffuse and specular terms are 0 (L = 0). An infinitely
      bright light saturates; it does not make NaN or ∞.
    - **L + E = 0** (Blinn; the light exactly behind the point as seen from the eye):
      the half vector is undefined; h = 0, so (n⊙h)^s = 0, or 1 for shininess 0.
    - **V = 0 with a local viewer** (a point at the eye): E = 0.
    - **n = 0 with GL_NORMALIZE** (a vertex whose face normals cancel, a degenerate
      face): n stays 0; lit by emission and ambient only. Normals of any other length
      normalise to unit length, however short or long (:func:`unit_normal`).
    - **Spot direction of zero length in eye space** (a light transform that scales by 0;
      a zero ``spot_direction`` itself is refused when the scene is loaded): ŝ = 0, so
      −L·ŝ = 0: every point is 90° off the axis (lit only by a 90° cone, with 0^e).
    - **Spot cutoff 90**: cos(cutoff) is exactly 0 (:func:`cos_cutoff`), so points
      exactly 90° off the axis are inside. **Cutoffs below 1°** test 1 − cos(angle) =
      |L + ŝ|²/2 against 2·sin²(cutoff/2) (−L·ŝ rounds to 1 within 3.4e-4 rad in
      float32), so a 0° cone lights its axis alone.
    - **Out of range**: where the scene can exceed the precision's range (colours, 1/k0,
      k0 = 0, or normals longer than 1 raised to the shininess; decided when the scene
      is traced), every product and sum saturates at ± the largest finite value instead
      of overflowing to ±∞, so no ∞·0 or ∞ − ∞ can make NaN. Values beyond the range
      come out as ± that value (±1 after clamping). Scenes within range trace none of it.
    - **A light farther than 2^60 (float32) or 2^500 (float64)** (w → 0) is kept as a
      direction and a distance, so |P − V|² does not overflow.
    - **Below the normal range**: powers under 2^-126 (float32) or 2^-1022 (float64) are
      0 (Dr.Jit 1.5's float64 ``exp2``, hence ``dr.power``, returns −∞ for results in
      [2^-1024, 2^-1023.5): (n·h)^128 at n·h ≈ 2^-8 was −∞, a black ring in float64
      images). Dr.Jit's LLVM backend flushes subnormals to zero in its parallel launches,
      so float32's working range is [1.2e-38, 3.4e38]: a normal shorter than 1.2e-38 is
      the zero normal there. A shininess that rounds to 0 in the precision counts as 0.

    Precision: the lighting runs in eye space on relative vectors (P − V); cone tests
    compare cosines (no acos). Shininess above 128 with unit normals (GL_NORMALIZE or
    Phong shading) and spot exponents above 128 compute the power from δ = 1 − cos as
    |a − b|²/2 and ln(1 − δ) without cancellation, keeping about √(2s·δ)·ε relative
    instead of s·ε (1e-2 at s = 1e5 in float32). With raw normals (flat and Gouraud
    without GL_NORMALIZE), GL's (n·h)^s is computed as given: the float32 rounding of a
    unit normal (|n| = 1 ± 6e-8) is amplified s-fold there.
    """
    T = setup.T
    zero = T.Array3(0.0)
    c = zero
    spec_sum = zero
    if m.emission is not None:
        c = c + m.emission
    if setup.global_ambient is not None and m.ambient is not None:
        c = _sat(c + _sat(m.ambient * setup.global_ambient, setup), setup)
    if setup.normalize:
        n = unit_normal(n, T)
        unit_normals = True
    precise = setup.precise_specular and unit_normals
    # a zero normal (face normals that cancel) makes the accurate form's δ = 1 explicitly
    check_n = True

    # ---- Eye vector: constant (infinite viewer) or per point (local viewer) ----
    if setup.any_specular:
        E = _unit(-V) if setup.local_viewer else T.Array3(0.0, 0.0, 1.0)
    # Scenes within range (no saturating arithmetic) take the short forms below: the same
    # equation, with what is per point computed once for all lights (n·E) and the products
    # of light and material colours written so that, for a uniform material, the compiler
    # hoists them out of the per-point loop (they are kernel constants).
    fast = not setup.saturate
    blinn_fast = fast and not precise and setup.model == "blinn"
    if setup.any_specular and blinn_fast:
        nE = _dot(n, E)

    for t in setup.lights:
        if fast and not t.far:
            c, spec_sum = _light_term(t, V, n, m, setup, c, spec_sum, E if setup.any_specular else None,
                                      nE if (setup.any_specular and blinn_fast) else None, precise, check_n)
            continue
        # ---- Light vector and distance attenuation ----
        att = None
        if t.positional:
            if t.far:
                VP = t.P - V * t.inv_sigma
                L = _unit(VP)
                d = dr.minimum(dr.norm(VP) * t.sigma, setup.max_value)
                if t.attenuated:
                    att = dr.rcp(t.k[0] + d * (t.k[1] + t.k[2] * d))
            else:
                VP = t.P - V
                d2 = dr.squared_norm(VP)
                if setup.saturate:
                    d2 = dr.minimum(d2, setup.max_value)
                d = dr.sqrt(d2)
                L = dr.select(d2 > 0.0, VP / d, 0.0)
                if t.attenuated:
                    att = dr.rcp(t.k[0] + t.k[1] * d + t.k[2] * d2)
            if att is not None and (t.k0_zero or setup.saturate):
                att = dr.minimum(att, setup.max_value)
        else:
            L = t.L

        # ---- Spotlight: (−L·ŝ)^e inside the cone, 0 outside ----
        if t.spot:
            spot = _spot_factor(t, L, T)
            att = spot if att is None else att * spot

        # ---- Ambient + diffuse: scalar factors first, so an exact 0 stays 0 ----
        nL = _dot(n, L)
        term = None
        if t.has_ambient and m.ambient is not None:
            term = _sat((m.ambient if att is None else _sat(att * m.ambient, setup)) * t.ambient, setup)
        if t.has_diffuse:
            g = dr.maximum(nL, 0.0)
            if att is not None:
                g = _sat(att * g, setup)
            diff = _sat(_sat(g * m.diffuse, setup) * t.diffuse, setup)
            term = diff if term is None else _sat(term + diff, setup)

        # ---- Specular: f_i · (n⊙h)^s (Blinn) or f_i · (R⊙E)^s (Phong) ----
        spec = None
        if t.has_specular and setup.any_specular:
            cos_s, delta = _specular_cosine(n, L, E, nL, setup, precise, check_n)
            if setup.shininess_zero:
                power = T.Float(1.0)
            elif precise:
                power = _power_near_one(delta, m.shininess, T)
            else:
                power = _power(dr.maximum(cos_s, 0.0), m.shininess, setup.shininess_mixed, T)
                if setup.saturate:
                    power = dr.minimum(power, setup.max_value)
            g = dr.select(nL > 0.0, power, 0.0)
            if att is not None:
                g = _sat(att * g, setup)
            spec = _sat(_sat(g * m.specular, setup) * t.specular, setup)

        # ---- Accumulate: att_i · spot_i · [...] (att already in each term) ----
        if spec is not None and not setup.separate_specular:
            term = spec if term is None else _sat(term + spec, setup)
            spec = None
        if term is not None:
            c = _sat(c + term, setup)
        if spec is not None:
            spec_sum = _sat(spec_sum + spec, setup)

    secondary = spec_sum if setup.separate_specular else None
    if setup.clamp:
        c = dr.clip(c, 0.0, 1.0)
        if secondary is not None:
            secondary = dr.clip(secondary, 0.0, 1.0)
    return c, secondary


def _specular_cosine(n, L, E, nL, setup: "LightingSetup", precise: bool, check_n: bool):
    """``(cos, delta)`` of the specular term: n·h (Blinn, h = (L + E)/|L + E|) or R·E
    (Phong, R = 2(n·L)n − L); with ``precise`` only δ = 1 − cos, without cancellation
    (:func:`_delta`), and ``cos`` None."""
    if setup.model == "blinn":
        h = _unit(L + E)
        return (None, _delta(n, h, check_n, True)) if precise else (_dot(n, h), None)
    R = 2.0 * nL * n - L
    return (None, _delta(R, E, True, setup.local_viewer)) if precise else (_dot(R, E), None)


def _spot_factor(t: _LightTerms, L, T):
    """OpenGL's spotlight factor (−L·ŝ)^e inside the cone, 0 outside (GL 2.1 §2.14.1),
    with the cone test of :func:`spot_cone` and, for exponents beyond 128, the power from
    1 − cos (``precise_spot``)."""
    cos_angle = -_dot(L, t.s_hat)
    if t.narrow:
        inside = _delta(-L, t.s_hat, True, True) <= t.delta_cutoff
    else:
        inside = cos_angle >= t.cos_cutoff
    if t.spot_exp is None:
        return dr.select(inside, 1.0, 0.0)
    if t.precise_spot:
        return dr.select(inside, _power_near_one(_delta(-L, t.s_hat, True, True), t.spot_exp, T), 0.0)
    return dr.select(inside, _power(dr.maximum(cos_angle, 0.0), t.spot_exp, True, T), 0.0)


def _light_term(t: _LightTerms, V, n, m: MaterialArrays, setup: LightingSetup, c, spec_sum, E, nE,
                precise: bool, check_n: bool):
    """One light's att_i · spot_i · [a_m·a_i + (n⊙L_i)·d_m·d_i + f_i·(n⊙h_i)^s·s_m·s_i],
    added to ``c`` (and to ``spec_sum`` with separate specular), for scenes within range.

    The same equation as the general loop of :func:`light`, arranged for speed:
    L = (P − V)·(1/|P − V|) with one select (|P − V| = 0 gives L = 0), n·h as
    (n·L + n·E)/|L + E| from the per-point n·E (|L + E| = 0 gives h = 0), and each colour
    product (a_m·a_i, d_m·d_i, s_m·s_i) formed before it meets the per-point factors.
    """
    T = setup.T
    # ---- Light vector and distance attenuation ----
    att = None
    if t.positional:
        VP = t.P - V
        d2 = dr.squared_norm(VP)
        inv_d = dr.select(d2 > 0.0, dr.rsqrt(d2), 0.0)
        L = VP * inv_d
        if t.attenuated:
            # 1/x as rsqrt(x)² (x ≥ 0): a fast reciprocal square root and a multiply
            # instead of a division (about 2 ulp instead of ½; 1/0 = ∞ as before)
            r = dr.rsqrt(t.k[0] + t.k[1] * (d2 * inv_d) + t.k[2] * d2)
            att = r * r
            if t.k0_zero:
                att = dr.minimum(att, setup.max_value)
    else:
        L = t.L

    # ---- Spotlight: (−L·ŝ)^e inside the cone, 0 outside ----
    if t.spot:
        spot = _spot_factor(t, L, T)
        att = spot if att is None else att * spot

    # ---- The bracket, scalar factors times constant colours ----
    nL = _dot(n, L)
    inner = None
    if t.has_ambient and m.ambient is not None:
        inner = m.ambient * t.ambient
    if t.has_diffuse:
        diff_colour = m.diffuse * t.diffuse
        g = dr.maximum(nL, 0.0)
        inner = g * diff_colour if inner is None else dr.fma(g, diff_colour, inner)

    # ---- Specular: f_i · (n⊙h)^s (Blinn) or f_i · (R⊙E)^s (Phong) ----
    spec = None
    if t.has_specular and setup.any_specular:
        if nE is not None:
            H = L + E
            sq = dr.squared_norm(H)
            cos_s, delta = (nL + nE) * dr.select(sq > 0.0, dr.rsqrt(sq), 0.0), None
        else:
            cos_s, delta = _specular_cosine(n, L, E, nL, setup, precise, check_n)
        if setup.shininess_zero:
            power = T.Float(1.0)
        elif precise:
            power = _power_near_one(delta, m.shininess, T)
        else:
            power = _power_in_range(dr.maximum(cos_s, 0.0), m.shininess, setup.shininess_mixed, T)
        g = dr.select(nL > 0.0, power, 0.0)
        spec_colour = m.specular * t.specular
        if setup.separate_specular:
            spec = (g if att is None else att * g) * spec_colour
        else:
            inner = g * spec_colour if inner is None else dr.fma(g, spec_colour, inner)

    # ---- Accumulate: att_i · spot_i · [...] ----
    if inner is not None:
        c = c + (inner if att is None else att * inner)
    if spec is not None:
        spec_sum = spec_sum + spec
    return c, spec_sum


def _power_near_one(delta, e, T):
    """(1 − δ)^e for δ ≥ 0, accurate where δ is small (a narrow highlight or cone).

    ``dr.power(1 − δ, e)`` inherits the relative rounding error e·ε of 1 − δ (1e-2 in
    float32 at e = 1e5); from δ it keeps about √(2e·δ)·ε. ln(1 − δ) is computed as
    ln(u)·δ/(1 − u) with u = fl(1 − δ) (Goldberg's log1p), −δ where u rounds to 1.
    δ ≥ 1 (cosine ≤ 0) gives 0, and 1 when e = 0 (0⁰ = 1).
    """
    u = 1.0 - delta
    lg = dr.select(u == 1.0, -delta * 1.4426950408889634, dr.log2(u) * (delta / (1.0 - u)))
    p = _exp2(e * lg, T)
    return dr.select(delta >= 1.0, dr.select(e == 0, 1.0, 0.0), dr.select(e == 0, 1.0, p))


def color_sum(primary, secondary, clamp: bool, limit: float | None = None):
    """GL's colour sum (section 3.9): primary + secondary, clamped like a fixed-point buffer.

    ``limit``: saturate the unclamped sum at ±limit (the setup's largest finite value
    when it traces saturating arithmetic), so it cannot overflow to ±∞.
    """
    c = primary if secondary is None else primary + secondary
    if clamp and secondary is not None:
        return dr.clip(c, 0.0, 1.0)
    if limit is not None and secondary is not None:
        return dr.clip(c, -limit, limit)
    return c
