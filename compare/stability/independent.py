"""An independent evaluation of the local model, in float64, extended precision or mpmath.

Written from the specification (OpenGL 2.1 section 2.14.1, docs/design.md §3), not
from ``localmodel/lighting.py``: vectorised over points, every term evaluated, no term
left out. The transforms it needs (``gluLookAt``, ``glTranslate/Rotate/Scale``, the
normal matrix) are computed here as well, from the scene's raw numbers, in the same
arithmetic, so an error in localmodel's float64 transforms shows up too.

Arithmetics (:class:`Arithmetic`):

- ``"float64"``: numpy float64;
- ``"longdouble"``: numpy's ``longdouble`` (the x87 80-bit format on x86-64: a 64-bit
  significand, ε = 1.1e-19, exponent range ±16382), the default reference;
- ``"mpmath"``: numpy object arrays of ``mpmath.mpf`` at ``digits`` decimal digits
  (default 40), for the stiff cases (a light 1e-20 from a point at distance 1, powers
  of 1e5, ...). Optional: needs the ``mpmath`` package.

Singular points (where the equation is undefined) get shadecmp's documented results
(``localmodel.lighting.light``, Notes), and are returned in a mask so that a caller can
tell "agrees with the mathematics" from "agrees with the documented convention":

- the light at the point (d = 0): L = 0; with k0 = 0 also att = ``att_cap``;
- L + E = 0 (Blinn): h = 0; a point at the eye with a local viewer: E = 0;
- a zero normal under GL_NORMALIZE (or renormalisation): n = 0;
- a zero spot direction in eye space: ŝ = 0.

Colours are linear RGB; points and normals eye space unless said otherwise.

References: OpenGL 2.1 specification, section 2.14.1 and tables 2.10/2.11; GLU 1.3,
section 4.2 (gluLookAt); OpenGL 2.1, section 2.11.2 (glRotate, glTranslate, glScale).
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from typing import Sequence

import numpy as np

__all__ = ["Arithmetic", "light", "color", "eye_lights", "object_to_eye", "view_matrix", "compose"]


class Arithmetic:
    """Elementwise arithmetic on numpy arrays of one kind: float64, longdouble or mpmath.

    ``A.array(x)`` converts float64 data exactly; the functions ``sqrt``, ``power``,
    ``sin``, ``cos`` work elementwise; ``A.pi`` is π in this arithmetic.
    """

    def __init__(self, name: str = "longdouble", digits: int = 40):
        self.name = name
        if name in ("float64", "longdouble"):
            self.dtype = np.float64 if name == "float64" else np.longdouble
            self.pi = self.dtype(np.pi) if name == "float64" else np.longdouble("3.14159265358979323846264338327950288")
            self.sqrt, self.sin, self.cos = np.sqrt, np.sin, np.cos
            self.power = np.power
        elif name == "mpmath":
            import mpmath

            self.mp = mpmath.mp.clone() if hasattr(mpmath.mp, "clone") else mpmath.mp
            self.mp.dps = digits
            ctx = self.mp
            self.dtype = object
            self.pi = ctx.pi
            self.sqrt = np.frompyfunc(ctx.sqrt, 1, 1)
            self.sin = np.frompyfunc(ctx.sin, 1, 1)
            self.cos = np.frompyfunc(ctx.cos, 1, 1)
            self.power = np.frompyfunc(ctx.power, 2, 1)
            self._mpf = ctx.mpf
        else:
            raise ValueError(f"arithmetic must be 'float64', 'longdouble' or 'mpmath' (got {name!r})")

    def array(self, x) -> np.ndarray:
        """An array of this arithmetic holding ``x`` (float64 or exact Python numbers) exactly."""
        if self.dtype is object:
            if isinstance(x, np.ndarray) and x.dtype == object:
                return x
            a = np.asarray(x, dtype=np.float64)
            out = np.empty(a.shape, dtype=object)
            out.flat[:] = [self._mpf(float(v)) for v in a.flat]
            return out
        return np.asarray(x, dtype=np.float64).astype(self.dtype)

    def scalar(self, x):
        """One number of this arithmetic (from a float64 value, exactly)."""
        if self.dtype is object:
            return self._mpf(float(x))
        return self.dtype(x)

    def to_longdouble(self, a) -> np.ndarray:
        """The values as numpy longdouble (mpmath values rounded to 20 significant digits)."""
        if self.dtype is object:
            def one(v):
                v = self._mpf(v)
                if not self.mp.isfinite(v):
                    return np.longdouble(float(v))
                return np.longdouble(self.mp.nstr(v, 21, min_fixed=1, max_fixed=0))
            with warnings.catch_warnings():     # values beyond longdouble's range round to 0 or ±inf
                warnings.simplefilter("ignore", RuntimeWarning)
                return np.asarray(np.frompyfunc(one, 1, 1)(a), dtype=object).astype(np.longdouble)
        return np.asarray(a).astype(np.longdouble)


# ---- Transforms (GL 2.1 section 2.11.2, GLU 1.3 section 4.2), in the arithmetic A ------

def _eye(A):
    m = np.empty((4, 4), dtype=A.dtype)
    for i in range(4):
        for j in range(4):
            m[i, j] = A.scalar(1.0 if i == j else 0.0)
    return m


def _matmul(a, b):
    return np.dot(a, b) if a.dtype != object else np.array(np.dot(a, b), dtype=object)


def _rotate(A, angle, x, y, z):
    axis = A.array([x, y, z])
    length = _norm3(A, axis)
    m = _eye(A)
    if length == 0:
        return m
    x, y, z = axis / length
    a = A.scalar(angle) * A.pi / 180
    c = A.cos(np.array([a], dtype=A.dtype))[0]
    s = A.sin(np.array([a], dtype=A.dtype))[0]
    rows = [[x * x * (1 - c) + c, x * y * (1 - c) - z * s, x * z * (1 - c) + y * s],
            [y * x * (1 - c) + z * s, y * y * (1 - c) + c, y * z * (1 - c) - x * s],
            [x * z * (1 - c) - y * s, y * z * (1 - c) + x * s, z * z * (1 - c) + c]]
    for i in range(3):
        for j in range(3):
            m[i, j] = rows[i][j]
    return m


def compose(ops, A) -> np.ndarray:
    """The product T0 · T1 · … of a transform list (call order), in arithmetic A."""
    m = _eye(A)
    for op in ops:
        (kind, args), = op.items()
        t = _eye(A)
        if kind == "translate":
            t[:3, 3] = A.array(args)
        elif kind == "scale":
            for k in range(3):
                t[k, k] = A.scalar(args[k])
        elif kind == "matrix":
            for i in range(4):
                for j in range(4):
                    t[i, j] = A.scalar(args[4 * i + j])
        else:
            t = _rotate(A, *args)
        m = _matmul(m, t)
    return m


def _norm3(A, v):
    s = v[0] * v[0] + v[1] * v[1] + v[2] * v[2]
    return A.sqrt(np.array([s], dtype=A.dtype))[0]


def _cross(a, b):
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]],
                    dtype=a.dtype)


def view_matrix(camera, A) -> np.ndarray:
    """gluLookAt(eye, center, up) in arithmetic A."""
    eye, center, up = (A.array(v) for v in (camera.eye, camera.center, camera.up))
    f = center - eye
    f = f / _norm3(A, f)
    s = _cross(f, up / _norm3(A, up))
    s = s / _norm3(A, s)
    u = _cross(s, f)
    m = _eye(A)
    m[0, :3], m[1, :3], m[2, :3] = s, u, -f
    t = _eye(A)
    t[:3, 3] = -eye
    return _matmul(m, t)


def _inverse3(m):
    """Inverse of a 3x3 matrix by cofactors (works for any element type)."""
    c = np.empty((3, 3), dtype=m.dtype)
    for i in range(3):
        for j in range(3):
            r = [k for k in range(3) if k != i]
            s = [k for k in range(3) if k != j]
            minor = m[r[0], s[0]] * m[r[1], s[1]] - m[r[0], s[1]] * m[r[1], s[0]]
            c[i, j] = minor if (i + j) % 2 == 0 else -minor
    det = m[0, 0] * c[0, 0] + m[0, 1] * c[0, 1] + m[0, 2] * c[0, 2]
    return c.T / det


def object_to_eye(scene, k: int, P, N, A):
    """Object-space points P and normals N (float64, (M, 3)) of object ``k`` to eye space,
    in arithmetic A: V = MV·P, n = MV⁻ᵀ·N (not renormalised)."""
    mv = _matmul(view_matrix(scene.camera, A), compose(scene.objects[k].transform, A))
    P, N = A.array(P), A.array(N)
    V = _matmul(P, mv[:3, :3].T) + mv[:3, 3]
    n = _matmul(N, _inverse3(mv[:3, :3]))
    return V, n


# ---- Lights in eye space ------------------------------------------------------------

@dataclass
class EyeLight:
    """One light in eye space (arithmetic A): position or direction, spot axis, colours."""

    positional: bool
    P: np.ndarray            # (3,) eye-space position (positional) or direction xyz (w = 0)
    s: np.ndarray | None     # (3,) spot direction, not normalised, or None (cutoff 180)
    cos_cutoff: object
    exponent: float
    k: tuple
    ambient: np.ndarray
    diffuse: np.ndarray
    specular: np.ndarray


def eye_lights(scene, A) -> list[EyeLight]:
    """The scene's lights in eye space: modelview = view · T (world frame) or T (eye frame)."""
    view = view_matrix(scene.camera, A)
    out = []
    for li in scene.lights:
        T = compose(li.transform, A)
        mv = _matmul(view, T) if li.frame == "world" else T
        p = _matmul(mv, A.array(li.position))
        positional = p[3] != 0
        P = p[:3] / p[3] if positional else p[:3]
        s = None
        cos_c = None
        if li.spot_cutoff != 180.0:
            s = _matmul(mv[:3, :3], A.array(li.spot_direction))
            # cos(cutoff) as sin(90° − cutoff): exactly 0 at 90°, 1 at 0°
            cos_c = A.sin(np.array([A.scalar(90.0 - li.spot_cutoff) * A.pi / 180], dtype=A.dtype))[0]
        out.append(EyeLight(positional, P, s, cos_c, li.spot_exponent, tuple(li.attenuation),
                            A.array(li.ambient[:3]), A.array(li.diffuse[:3]), A.array(li.specular[:3])))
    return out


# ---- The equation ---------------------------------------------------------------------

def _dot(a, b):
    return a[:, 0] * b[:, 0] + a[:, 1] * b[:, 1] + a[:, 2] * b[:, 2]


def _unit(A, v):
    """(v/|v|, zero mask); the zero vector stays zero."""
    sq = _dot(v, v)
    zero = sq == 0
    length = A.sqrt(np.where(zero, A.scalar(1.0), sq).astype(A.dtype))
    return np.where(zero[:, None], A.scalar(0.0), v / length[:, None]).astype(A.dtype), zero


def _pow(A, x, e: float):
    """x^e for x ≥ 0 with 0⁰ = 1."""
    if e == 0:
        return np.full(len(x), A.scalar(1.0), dtype=A.dtype)
    return A.power(x, A.scalar(e)).astype(A.dtype)


def _max0(A, x):
    return np.where(x > 0, x, A.scalar(0.0)).astype(A.dtype)


def light(V, n, material, scene, A: Arithmetic | None = None, *, delta=None, normalize: bool | None = None,
          att_cap=np.inf, lights: Sequence[EyeLight] | None = None, peak: bool = False):
    """Primary and secondary colours, unclamped, at eye-space points, and the singular mask.

    Parameters
    ----------
    V, n : (N, 3) float64, or arrays of A
        Eye-space points and normals; ``n`` used as given unless ``normalize`` (default:
        the scene's ``options.normalize``).
    material : localmodel.Material
    scene : localmodel.Scene
        Its lights, light model and options.
    A : Arithmetic, default longdouble
    delta : (N, 3) float64, optional
        Added to V in arithmetic A (a point a tiny offset from a representable one).
    att_cap : float
        The attenuation where k0 = 0 and d = 0 (shadecmp: the precision's largest value).
    peak : bool
        Also return, per point, the largest magnitude of any quantity the equation forms
        on the way (the attenuation, att·spot, the power (n·h)^s, each light's weighted
        terms, the running sums): what :func:`compare.stability.bounds.beyond_range`
        holds against a precision's range.

    Returns
    -------
    (primary, secondary, singular) : arrays of A, (N, 3), (N, 3), and bool (N,)
        ``secondary`` is the specular sum with ``separate_specular``, else zeros.
        ``singular`` marks points where the equation is undefined and the documented
        convention was used. With ``peak``, a fourth item: (N,) array of A.
    """
    A = A or Arithmetic()
    with np.errstate(invalid="ignore", over="ignore", divide="ignore"):
        out = _light(V, n, material, scene, A, delta, normalize, att_cap, lights)
    return out if peak else out[:3]


def _magnitude(x):
    """|x| per point: the largest over channels of an (N, 3) array, or |x| of an (N,) one."""
    a = np.abs(x)
    return a.max(axis=1) if a.ndim == 2 else a


def _light(V, n, material, scene, A, delta, normalize, att_cap, lights):
    V = A.array(V) if not (isinstance(V, np.ndarray) and V.dtype == A.dtype) else V
    n = A.array(n) if not (isinstance(n, np.ndarray) and n.dtype == A.dtype) else n
    if delta is not None:
        V = V + A.array(delta)
    N = len(V)
    singular = np.zeros(N, dtype=bool)
    if normalize is None:
        normalize = scene.options.normalize
    if normalize:
        n, zero = _unit(A, n)
        singular |= zero
    a_m, d_m, s_m, e_m = (A.array(getattr(material, k)[:3]) for k in ("ambient", "diffuse", "specular", "emission"))
    shin = material.shininess
    spec_used = bool(np.any(s_m != 0))
    c = np.tile(e_m + a_m * A.array(scene.light_model.ambient[:3]), (N, 1)).astype(A.dtype)
    spec_total = np.full((N, 3), A.scalar(0.0), dtype=A.dtype)
    peak = _magnitude(c)
    if scene.light_model.local_viewer:
        E, v_zero = _unit(A, -V)
        if spec_used and shin != 0:
            singular |= v_zero
    else:
        E = np.tile(A.array([0.0, 0.0, 1.0]), (N, 1)).astype(A.dtype)
    for li in (lights if lights is not None else eye_lights(scene, A)):
        lit_terms = bool(np.any(li.diffuse != 0) or np.any(li.specular != 0))
        k0, k1, k2 = (A.scalar(k) for k in li.k)
        if li.positional:
            VP = li.P[None, :] - V
            d2 = _dot(VP, VP)
            d = A.sqrt(d2).astype(A.dtype)
            L, at_point = _unit(A, VP)
            if lit_terms or li.s is not None:
                singular |= at_point
            den = k0 + k1 * d + k2 * d2
            at_zero = den == 0
            singular |= at_zero
            att = np.where(at_zero, A.scalar(att_cap) if att_cap != np.inf else A.scalar(np.inf),
                           A.scalar(1.0) / np.where(at_zero, A.scalar(1.0), den)).astype(A.dtype)
        else:
            L, _ = _unit(A, np.tile(li.P, (N, 1)).astype(A.dtype))
            att = np.full(N, A.scalar(1.0), dtype=A.dtype)
        if li.s is not None:
            s_hat, s_zero = _unit(A, li.s[None, :].astype(A.dtype))
            if s_zero[0]:
                singular |= True
            cos_a = -_dot(L, np.tile(s_hat[0], (N, 1)).astype(A.dtype))
            inside = cos_a >= li.cos_cutoff
            spot = np.where(inside, _pow(A, _max0(A, cos_a), li.exponent), A.scalar(0.0)).astype(A.dtype)
        else:
            spot = np.full(N, A.scalar(1.0), dtype=A.dtype)
        nL = _dot(n, L)
        if scene.options.specular == "blinn":
            h, h_zero = _unit(A, L + E)
            cos_s = _max0(A, _dot(n, h))
            if spec_used and shin != 0:
                singular |= h_zero & (nL > 0)
        else:
            R = (2 * nL)[:, None] * n - L
            cos_s = _max0(A, _dot(R, E))
        power = _pow(A, cos_s, shin)
        f = nL > 0
        w = (att * spot)[:, None]
        amb_diff = a_m * li.ambient + _max0(A, nL)[:, None] * d_m * li.diffuse
        spec = np.where(f, power, A.scalar(0.0))[:, None] * s_m * li.specular
        c = c + w * amb_diff
        spec_total = spec_total + w * spec
        for x in (att, w[:, 0], power, w * amb_diff, w * spec, c, spec_total):
            peak = np.maximum(peak, _magnitude(x))
    if scene.light_model.separate_specular:
        return c, spec_total, singular, peak
    total = c + spec_total
    return total, np.full((N, 3), A.scalar(0.0), dtype=A.dtype), singular, np.maximum(peak, _magnitude(total))


def color(V, n, material, scene, A: Arithmetic | None = None, *, delta=None, normalize=None,
          att_cap=np.inf, limit=None, lights=None, peak: bool = False):
    """Final colour with GL's clamps (vertex colour clamp, then the colour sum), and the
    singular mask: ``(colour (N, 3) of A, singular (N,) bool)``.

    ``limit``: clip the unclamped colour to ±limit (shadecmp's saturation at the
    precision's largest finite value). ``peak``: also return the largest magnitude formed
    on the way, per point (:func:`light`; the unclamped sum included).
    """
    A = A or Arithmetic()
    p, s, singular, top = light(V, n, material, scene, A, delta=delta, normalize=normalize, att_cap=att_cap,
                                lights=lights, peak=True)
    top = np.maximum(top, _magnitude(p + s))
    if scene.options.clamp:
        p = np.clip(p, 0, 1)
        s = np.clip(s, 0, 1)
        c = np.clip(p + s, 0, 1).astype(A.dtype)
    else:
        c = p + s
        if limit is not None:
            c = np.clip(c, -limit, limit)
        c = c.astype(A.dtype)
    return (c, singular, top) if peak else (c, singular)
