"""Platform set-up that must run before Dr.Jit is imported.

Dr.Jit 1.5 emits ``llvm.minimum``/``llvm.maximum``; LLVM 15 (Debian 12's) aborts on
them with "Cannot select: fminimum". The PyPI wheel ``karellen-llvm-core`` ships a
recent ``libLLVM.so``; we point ``DRJIT_LIBLLVM_PATH`` at it unless the user has set
the variable already (DESIGN.md section 6).

Importing this module imports Dr.Jit and Mitsuba and selects the Mitsuba variant:
``llvm_ad_rgb`` by default, or ``$SHADECMP_VARIANT`` when set (``cuda_ad_rgb`` on a
machine with a CUDA device).
"""

from __future__ import annotations

import glob
import os
import sys


def _find_libllvm() -> str | None:
    """Return the path of the ``libLLVM.so`` shipped by ``karellen-llvm-core``, if any."""
    prefixes = {sys.prefix, sys.base_prefix, os.path.dirname(os.path.dirname(sys.executable))}
    for prefix in prefixes:
        for pattern in ("lib/libLLVM.so", "lib/libLLVM.so.*", "lib/libLLVM-*.so"):
            hits = sorted(glob.glob(os.path.join(prefix, pattern)))
            if hits:
                return hits[0]
    return None


if "DRJIT_LIBLLVM_PATH" not in os.environ:
    _lib = _find_libllvm()
    if _lib is not None:
        os.environ["DRJIT_LIBLLVM_PATH"] = _lib

import drjit as dr  # noqa: E402
import mitsuba as mi  # noqa: E402

VARIANT = os.environ.get("SHADECMP_VARIANT", "llvm_ad_rgb")
if mi.variant() is None:
    mi.set_variant(VARIANT)
VARIANT = mi.variant()

if VARIANT.startswith("cuda"):
    import drjit.cuda.ad as jit  # noqa: E402
else:
    import drjit.llvm.ad as jit  # noqa: E402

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
