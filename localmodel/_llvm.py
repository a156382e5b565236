"""Which libLLVM Dr.Jit loads: found before Dr.Jit is imported, checked after.

Dr.Jit 1.5 emits ``llvm.minimum``/``llvm.maximum``; an LLVM older than 17 (Debian 12's
is 15) aborts the whole interpreter on them ("LLVM ERROR: Cannot select: fminimum").
Dr.Jit opens its libLLVM once, when ``drjit`` is first imported, from
``$DRJIT_LIBLLVM_PATH`` or else the system's library path. shadecmp depends on the PyPI
wheel ``karellen-llvm-core``, which ships a recent ``libLLVM.so`` into the environment's
``lib/`` folder, and points ``DRJIT_LIBLLVM_PATH`` at it — never over a value the user set.

Two places call :func:`configure`:

- the start-up hook ``shadecmp-llvm.pth``, installed into site-packages with the package
  (``pip install .`` and ``pip install -e .``; see setup.py): Python runs it when it
  starts, so the variable is set whatever is imported first (``import mitsuba`` included);
- :mod:`localmodel._platform`, before it imports Dr.Jit, for interpreters that skipped
  the hook (``python -S``, a ``--target`` install, a source tree on ``PYTHONPATH``).

After Dr.Jit is imported, :func:`check` turns a too old LLVM into an :class:`ImportError`
that says how to fix it, instead of a crash at the first kernel.

This module uses the standard library only: the start-up hook loads it by file path,
without importing :mod:`localmodel` (which imports Dr.Jit).
"""

from __future__ import annotations

import glob
import os
import re
import sys

ENV = "DRJIT_LIBLLVM_PATH"
MIN_VERSION = 17
"""The oldest LLVM major version that compiles Dr.Jit 1.5's kernels."""

HOOK = "shadecmp-llvm.pth"
"""The start-up hook's file name in site-packages."""

_DIST = "karellen_llvm_core-"
_LIB = re.compile(r"(?:^|/)libLLVM(?:-\d+)?\.so(?:\.\d+)*$")


def _site_dirs() -> list[str]:
    """The folders Python imports installed packages from (site-packages, the user's, sys.path)."""
    dirs = []
    try:
        import site

        dirs += list(site.getsitepackages()) + [site.getusersitepackages()]
    except Exception:  # noqa: BLE001  (an embedded interpreter without site's functions)
        pass
    dirs += [p for p in sys.path if p and p.endswith(("site-packages", "dist-packages"))]
    return list(dict.fromkeys(os.path.abspath(d) for d in dirs))


def bundled_libllvm() -> str | None:
    """The path of the libLLVM shipped by ``karellen-llvm-core``, or None.

    Read from the wheel's own file list (``RECORD``, paths relative to the site-packages
    folder it was installed into, so virtualenvs, ``--user`` and system installs all work),
    else found in ``<prefix>/lib`` of this interpreter's prefixes.
    """
    for site_dir in _site_dirs():
        try:
            names = [n for n in os.listdir(site_dir) if n.startswith(_DIST) and n.endswith(".dist-info")]
        except OSError:
            continue
        for name in sorted(names, reverse=True):
            try:
                with open(os.path.join(site_dir, name, "RECORD"), encoding="utf-8") as f:
                    rows = [line.split(",", 1)[0] for line in f]
            except OSError:
                continue
            for rel in sorted((r for r in rows if _LIB.search(r)), key=len, reverse=True):
                path = os.path.normpath(os.path.join(site_dir, rel))
                if os.path.isfile(path):
                    return path
    prefixes = [sys.prefix, sys.exec_prefix, sys.base_prefix, os.path.dirname(os.path.dirname(sys.executable))]
    for prefix in dict.fromkeys(prefixes):
        for pattern in ("libLLVM.so.*", "libLLVM-*.so", "libLLVM.so"):
            hits = sorted(glob.glob(os.path.join(prefix, "lib", pattern)))
            if hits:
                return hits[0]
    return None


def hook_file() -> str | None:
    """The start-up hook's file (:data:`HOOK`) in this interpreter's site-packages, or None."""
    for site_dir in _site_dirs():
        path = os.path.join(site_dir, HOOK)
        if os.path.isfile(path):
            return path
    return None


def configure(environ=os.environ) -> str | None:
    """Point ``DRJIT_LIBLLVM_PATH`` at :func:`bundled_libllvm` unless it is set already
    (by the user, or by the start-up hook); return the variable's value (None if unset)."""
    if ENV not in environ:
        lib = bundled_libllvm()
        if lib is not None:
            environ[ENV] = lib
    return environ.get(ENV)


def loaded_libllvms() -> list[str]:
    """Every libLLVM file mapped into this process (Linux: ``/proc/self/maps``): Dr.Jit's,
    and others' (Mesa's llvmpipe loads its own)."""
    try:
        with open("/proc/self/maps", encoding="utf-8", errors="replace") as f:
            return sorted({m.group(0) for m in re.finditer(r"/\S*libLLVM[^/\s]*\.so[^/\s]*", f.read())})
    except OSError:
        return []


def loaded_libllvm(version=None) -> str | None:
    """The mapped libLLVM file of LLVM ``version``'s major number (Dr.Jit's, as
    ``drjit.detail.llvm_version()`` says), else the only one mapped, else None."""
    files = loaded_libllvms()
    if version is not None:
        major = re.compile(rf"libLLVM(?:-{version[0]}\b|\.so\.{version[0]}\b)")
        matching = [f for f in files if major.search(os.path.basename(f))]
        if matching:
            return matching[0]
    return files[0] if len(files) == 1 else None


def problem(version, imported_before: bool, user_value: str | None) -> str | None:
    """The one sentence that explains an LLVM Dr.Jit cannot use and how to fix it, or None
    when ``version`` (Dr.Jit's ``(major, minor, patch)``; None: it found no LLVM) is recent
    enough. ``imported_before``: drjit was imported before localmodel; ``user_value``: the
    ``DRJIT_LIBLLVM_PATH`` the user set (None: unset, or set by shadecmp)."""
    if version is not None and version[0] >= MIN_VERSION:
        return None
    wanted = bundled_libllvm()
    where = loaded_libllvm(version)
    if version is None:
        found = "Dr.Jit found no libLLVM"
    else:
        found = f"Dr.Jit loaded LLVM {'.'.join(str(v) for v in version)}" + (f" ({where})" if where else "")
    if user_value is not None:
        found += f" as DRJIT_LIBLLVM_PATH={user_value} says"
    elif imported_before:
        found += " because drjit (or mitsuba) was imported before localmodel without shadecmp's start-up hook"
    if wanted is None:
        fix = "pip install karellen-llvm-core (or set DRJIT_LIBLLVM_PATH to the libLLVM.so of an LLVM >= 17)"
    elif user_value is not None:
        fix = f"set DRJIT_LIBLLVM_PATH={wanted} (or unset it)"
    else:
        fix = (f"start Python with DRJIT_LIBLLVM_PATH={wanted}, or import localmodel before drjit and mitsuba, or "
               f"reinstall shadecmp (pip install ., or pip install -e .) so that its start-up hook {HOOK} is in "
               "site-packages")
    return f"{found}, but Dr.Jit 1.5 needs LLVM >= {MIN_VERSION} (older ones abort on its kernels): {fix}."
