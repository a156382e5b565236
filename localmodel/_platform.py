"""Platform set-up that must run before Dr.Jit is imported, and the checks after it.

Dr.Jit 1.5 emits ``llvm.minimum``/``llvm.maximum``; LLVM 15 (Debian 12's) aborts on
them with "Cannot select: fminimum". :mod:`localmodel._llvm` points
``DRJIT_LIBLLVM_PATH`` at the recent ``libLLVM.so`` of the PyPI wheel
``karellen-llvm-core`` unless the user has set the variable already (docs/design.md §6);
shadecmp's start-up hook ``shadecmp-llvm.pth`` does the same when Python starts, so that
the order of ``import drjit``/``import mitsuba``/``import localmodel`` does not matter.
Where Dr.Jit nevertheless loaded an LLVM older than 17 (it was imported first, without the
hook), loading the renderer (this module: imported by ``reference``, and by localmodel on
the first use of ``render``, ``shade``, ``visibility`` and the other renderer names) raises an
:class:`ImportError` that says how to fix it, instead of letting the first kernel abort the
interpreter. ``import localmodel`` alone loads neither Dr.Jit nor Mitsuba.

Importing this module imports Dr.Jit and Mitsuba and selects the Mitsuba variant:
``llvm_ad_rgb`` by default, or ``$SHADECMP_VARIANT`` when set (``cuda_ad_rgb`` on a
machine with a CUDA device). A variant the user selected before the renderer was loaded is
kept when it is one of :data:`VARIANTS`; any other (``scalar_rgb``, spectral, mono) gives an
:class:`ImportError`: localmodel's arrays are Dr.Jit JIT arrays and its references are RGB.
Selecting another variant after importing localmodel (``mi.set_variant``) changes what
``mitsuba``'s names mean for localmodel too; use ``mi.variant_context(...)`` for code of
one's own that needs another variant.
"""

from __future__ import annotations

import os
import sys

from . import _llvm

VARIANTS = ("llvm_ad_rgb", "cuda_ad_rgb")
"""The Mitsuba variants localmodel and reference run in."""

_DRJIT_IMPORTED_BEFORE = "drjit" in sys.modules
_ENV_BEFORE = os.environ.get(_llvm.ENV)          # as the start-up hook or the user left it (shadecmp doctor)
_USER_LIBLLVM = os.environ.get(_llvm.ENV) if _llvm.bundled_libllvm() != os.environ.get(_llvm.ENV) else None
_llvm.configure()

import drjit as dr  # noqa: E402
import mitsuba as mi  # noqa: E402

_chosen = mi.variant()
VARIANT = _chosen or os.environ.get("SHADECMP_VARIANT", "llvm_ad_rgb")
if VARIANT not in VARIANTS:
    raise ImportError(
        f"localmodel runs in Mitsuba's {' or '.join(VARIANTS)} variant, but "
        + (f"mitsuba's variant is {VARIANT!r}, selected before localmodel's renderer was loaded: call "
           "mi.set_variant('llvm_ad_rgb') before using localmodel (or load its renderer first: import "
           "localmodel.shading), and use mi.variant_context(...) for code of your own that needs another variant."
           if _chosen else f"SHADECMP_VARIANT={VARIANT!r}: set it to one of them or unset it."))
if VARIANT.startswith("llvm"):
    _version = tuple(dr.detail.llvm_version())
    _problem = _llvm.problem(_version if _version[0] >= 0 else None, _DRJIT_IMPORTED_BEFORE, _USER_LIBLLVM)
    if _problem:
        raise ImportError(_problem)
if _chosen is None:
    mi.set_variant(VARIANT)

if VARIANT.startswith("cuda"):
    import drjit.cuda.ad as jit
else:
    import drjit.llvm.ad as jit

__all__ = ["dr", "mi", "jit", "VARIANT"]


def to_jit(Type, array):
    """A Dr.Jit array of ``Type`` holding a copy of ``array``, 64-byte aligned.

    Dr.Jit maps numpy memory without copying and bakes the pointer's alignment into the
    kernel's IR, so the same computation on an unaligned numpy buffer compiles a new
    kernel. Copying into an aligned buffer first keeps one kernel across a sweep.
    """
    import numpy as np

    dtype = {jit.Float: np.float32, jit.Float64: np.float64, jit.UInt32: np.uint32, jit.Bool: np.bool_}[Type]
    a = np.asarray(array, dtype=dtype).ravel()
    buf = np.empty(a.size + 64 // a.itemsize, dtype)
    off = (-buf.ctypes.data % 64) // a.itemsize
    out = buf[off:off + a.size]
    out[...] = a
    return Type(out)


__all__.append("to_jit")
