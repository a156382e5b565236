"""``shadecmp doctor``: what this machine gives shadecmp, and what to do about what it lacks.

    result = diagnose()                     # plain data: {"status", "exit_code", "checks": [...]}
    print(format_text(result))              # a few lines per check, a fix for each problem

Each check is one dict: ``name``, ``title``, ``status`` (``"ok"``, ``"warn"`` or
``"fail"``), ``lines`` (what was found, in words), ``fix`` (one sentence, None when ok),
``needed`` (whether a report needs it) and ``data`` (the facts, as plain data):

=========  ==========================================================================
versions   shadecmp, Dr.Jit, Mitsuba, numpy, colour-science, flip-evaluator, Python
llvm       the libLLVM Dr.Jit loaded (file, version) and why: ``DRJIT_LIBLLVM_PATH``
           set before start (by the user), by shadecmp's start-up hook
           ``shadecmp-llvm.pth``, by localmodel on import, or the system's search
mitsuba    the variants compiled into Mitsuba, the one shadecmp runs in, CUDA or not
opengl     OpenGL through EGL (vendor, renderer, version), or why not
browser    chromium, chromedriver and selenium, which the browser tests use
cache      the reference cache: path, entries, size, writable
cpu        the processor, its cores, and the SIMD width and target of Dr.Jit's LLVM
           kernels (read from the IR of a small kernel it compiles and runs)
output     the report folder (default ``reports``): writable or not
=========  ==========================================================================

The exit status (:func:`exit_code`) follows ``shadecmp diff``'s (idiff's) pass, warning,
failure: **0** when everything is there; **1** when only something optional is missing
(OpenGL: a report then leaves out OpenGL's own times; the browser: only the browser tests
need it; the cache: references are rendered every time), so that a report still works;
**2** when something a report needs is missing or unusable (a package, Dr.Jit with an
LLVM it can run, Mitsuba's variant, a writable output folder).

The report's environment section shows the same checks (:func:`compare.timing.environment`
calls :func:`diagnose` without the browser and output checks).

This module imports the standard library only: Dr.Jit, Mitsuba and the rest are imported
inside :func:`diagnose`, one check at a time, so that a broken one is reported, not raised.
"""

from __future__ import annotations

import functools
import importlib
import importlib.metadata
import os
import platform
import re
import shutil
import subprocess
import sys
import tempfile

__all__ = ["CHECKS", "STATUS_EXIT", "cpu_count", "cpu_name", "diagnose", "exit_code", "format_text"]

CHECKS = ("versions", "llvm", "mitsuba", "opengl", "browser", "cache", "cpu", "output")
STATUS_EXIT = {"ok": 0, "warn": 1, "fail": 2}
"""The exit status of the worst check's status."""

_PACKAGES = (("shadecmp", "shadecmp"), ("Dr.Jit", "drjit"), ("Mitsuba", "mitsuba"), ("numpy", "numpy"),
             ("colour", "colour-science"), ("flip", "flip-evaluator"))
_MODULES = {"numpy": "numpy", "colour-science": "colour", "flip-evaluator": "flip_evaluator"}
"""Imported by the versions check; Dr.Jit and Mitsuba are imported by the llvm check, through
localmodel (which sets up LLVM first)."""


def _check(name, title, status="ok", lines=(), fix=None, needed=True, **data) -> dict:
    return {"name": name, "title": title, "status": status, "lines": [str(s) for s in lines], "fix": fix,
            "needed": needed, "data": data}


def _one_line(e: BaseException) -> str:
    return " ".join(str(e).split()) or type(e).__name__


# ---- The machine ---------------------------------------------------------------------------

def cpu_name() -> str:
    """The processor's model name (``/proc/cpuinfo``, else ``platform``)."""
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def cpu_count() -> int:
    """The cores this process may run on (its affinity mask where the OS has one)."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)


# ---- Versions ------------------------------------------------------------------------------

def _versions() -> dict:
    found, missing = {}, []
    for label, dist in _PACKAGES:
        try:
            found[label] = importlib.metadata.version(dist)
        except importlib.metadata.PackageNotFoundError:
            found[label] = None
        if dist in _MODULES:
            try:
                importlib.import_module(_MODULES[dist])
            except ImportError as e:
                missing.append(f"{dist} ({_one_line(e)})")
    found["Python"] = platform.python_version()
    from localmodel.lod import simplifier_version      # numpy only; after the packages are found

    found["simplifier"] = simplifier_version()        # the mesh levels' (localmodel.lod)
    text = ", ".join(f"{k} {v}" if v else f"{k} (not installed)" for k, v in found.items())
    if found["shadecmp"] is None:
        text = text.replace("shadecmp (not installed)", "shadecmp (a source tree, not installed)")
    if missing:
        return _check("versions", "Versions", "fail", [text, "cannot import: " + "; ".join(missing)],
                      "Install shadecmp's dependencies: pip install . (or pip install shadecmp) in this environment.",
                      versions=found, missing=missing)
    return _check("versions", "Versions", "ok", [text], versions=found)


# ---- LLVM, Dr.Jit and Mitsuba --------------------------------------------------------------

def _llvm_module():
    """localmodel._llvm (standard library only), also when ``import localmodel`` failed."""
    mod = sys.modules.get("localmodel._llvm")
    if mod is not None:
        return mod
    import importlib.util

    spec = importlib.util.find_spec("localmodel")
    path = os.path.join(list(spec.submodule_search_locations)[0], "_llvm.py")
    mod = importlib.util.module_from_spec(importlib.util.spec_from_file_location("_shadecmp_doctor_llvm", path))
    mod.__spec__.loader.exec_module(mod)
    return mod


def _llvm_why(llvm, platform_module) -> str:
    """Why Dr.Jit loaded the libLLVM it did, in one sentence."""
    env, bundled = llvm.ENV, llvm.bundled_libllvm()
    value, before = os.environ.get(env), getattr(platform_module, "_ENV_BEFORE", os.environ.get(env))
    if getattr(platform_module, "_USER_LIBLLVM", None) is not None:
        return (f"{env}={value} was set before shadecmp started (by you or your environment); "
                "shadecmp never overrides it")
    if getattr(platform_module, "_DRJIT_IMPORTED_BEFORE", False) and before is None:
        return f"drjit was imported before localmodel and {env} was unset: Dr.Jit searched the system's library path"
    if value is None:
        return f"{env} is unset and karellen-llvm-core is not installed: Dr.Jit searched the system's library path"
    if before is None:
        return (f"{env} was unset at start-up (no start-up hook ran: python -S, or shadecmp is not installed in "
                "this environment); localmodel set it to karellen-llvm-core's libLLVM on import")
    hook = llvm.hook_file() if hasattr(llvm, "hook_file") else None
    if hook:
        return f"{env} was set at start-up by shadecmp's hook {hook} to karellen-llvm-core's libLLVM"
    return f"{env} was set before shadecmp started to karellen-llvm-core's libLLVM ({bundled})"


@functools.lru_cache(maxsize=1)
def _probe_kernel() -> dict:
    """Compile and run a small kernel (once per process); its IR says the vector width and
    the target CPU Dr.Jit's LLVM backend chose for this machine."""
    from localmodel._platform import dr, jit

    with dr.scoped_set_flag(dr.JitFlag.KernelHistory, True):
        dr.kernel_history()                                 # clear
        x = dr.arange(jit.Float, 37) * 2.0 + 1.0
        dr.eval(x)
        dr.sync_thread()
        history = dr.kernel_history()
    values = [float(v) for v in x]
    right = values == [2.0 * i + 1.0 for i in range(37)]
    ir = ""
    for entry in history:
        text = entry.get("ir")
        ir += text.getvalue() if hasattr(text, "getvalue") else str(text or "")
    widths = sorted({int(w) for w in re.findall(r"<(\d+) x (?:float|i32)>", ir)})
    cpu = re.search(r'"target-cpu"="([^"]+)"', ir)
    return {"runs": right, "vector_width": widths[-1] if widths else None, "target_cpu": cpu.group(1) if cpu else None}


def _jit_checks() -> tuple[dict, dict, dict]:
    """The llvm, mitsuba and cpu checks: all three need localmodel (Dr.Jit and Mitsuba)."""
    cores = cpu_count()
    cpu_line = f"{cpu_name()}, {cores} core{'s' if cores != 1 else ''} for this process " \
               f"({os.cpu_count()} in the machine), {platform.system()} {platform.machine()}"
    try:
        import localmodel  # noqa: F401  (its _platform sets up LLVM and the variant, or says why not)
        from localmodel import _platform
    except Exception as e:  # noqa: BLE001  (an old LLVM, a missing package, a foreign variant)
        why = _one_line(e)
        lines = [why]
        try:
            llvm = _llvm_module()
            loaded = llvm.loaded_libllvms()
            lines.append(f"libLLVM files mapped in this process: {', '.join(loaded) or 'none'}")
            lines.append(f"{llvm.ENV}={os.environ.get(llvm.ENV, '(unset)')}")
        except Exception:  # noqa: BLE001
            loaded = []
        # localmodel's own errors end in ": <what to do>."; anything else: reinstall.
        fix = why.rsplit(": ", 1)[1] if ": " in why and why.endswith(".") else "pip install . (or pip install " \
            "shadecmp) in this environment, so that Dr.Jit, Mitsuba and karellen-llvm-core are installed."
        fix = fix[0].upper() + fix[1:]
        blocked = "not checked: localmodel (Dr.Jit and Mitsuba) did not import; see LLVM"
        return (_check("llvm", "LLVM", "fail", lines, fix, error=why, loaded=loaded),
                _check("mitsuba", "Mitsuba", "fail", [blocked], "Fix the LLVM problem first (above).", error=why),
                _check("cpu", "CPU", "ok", [cpu_line], cores=cores, machine_cores=os.cpu_count(),
                       model=cpu_name(), vector_width=None, target_cpu=None))
    dr, mi, variant = _platform.dr, _platform.mi, _platform.VARIANT
    from localmodel import _llvm as llvm

    # ---- LLVM ----
    version = tuple(dr.detail.llvm_version())
    if variant.startswith("llvm") and version[0] >= 0:
        path = llvm.loaded_libllvm(version)
        llvm_check = _check("llvm", "LLVM", "ok", [f"LLVM {'.'.join(map(str, version))}: {path or '(file not found)'}",
                                                   "why: " + _llvm_why(llvm, _platform)],
                            version=list(version), path=path, why=_llvm_why(llvm, _platform),
                            variable=os.environ.get(llvm.ENV))
    else:
        llvm_check = _check("llvm", "LLVM", "ok", [f"not used: shadecmp runs in {variant}"], version=None, path=None)

    # ---- Mitsuba ----
    compiled = list(mi.variants())
    cuda = bool(dr.has_backend(dr.JitBackend.CUDA))
    if cuda:
        cuda_text = "CUDA: present (SHADECMP_VARIANT=cuda_ad_rgb runs on it)"
    else:
        driver = _cuda_driver()
        cuda_text = "CUDA: none (" + (f"driver {driver} found, but Dr.Jit found no CUDA device" if driver
                                      else "no CUDA driver: libcuda.so not found") + ")"
    usable = [v for v in _platform.VARIANTS if v in compiled and (cuda or not v.startswith("cuda"))]
    ours = [v for v in compiled if v in _platform.VARIANTS]
    lines = [f"runs in {variant}; shadecmp's variants usable here: {', '.join(usable) or 'none'}",
             f"compiled into Mitsuba {mi.__version__}: {', '.join(ours) or 'neither of ' + ', '.join(_platform.VARIANTS)}"
             + (f" and {len(compiled) - len(ours)} others (scalar, mono, spectral, polarized)"
                if len(compiled) > len(ours) else ""), cuda_text]
    status, fix = "ok", None
    if variant not in compiled:
        status, fix = "fail", f"Install a Mitsuba wheel that has {variant} (pip install mitsuba), or set SHADECMP_VARIANT."
    mitsuba_check = _check("mitsuba", "Mitsuba", status, lines, fix, variant=variant, compiled=compiled,
                           usable=usable, cuda=cuda)

    # ---- CPU: the kernel's vector width ----
    probe = {"runs": None, "vector_width": None, "target_cpu": None}
    if variant.startswith("llvm"):
        try:
            probe = dict(_probe_kernel())
        except Exception as e:  # noqa: BLE001
            probe["error"] = _one_line(e)
    lines = [cpu_line]
    if probe["vector_width"]:
        lines.append(f"Dr.Jit's LLVM kernels: {probe['vector_width']} lanes of float32 "
                     f"({32 * probe['vector_width']}-bit SIMD), target CPU {probe['target_cpu']}")
    cpu_check = _check("cpu", "CPU", "ok", lines, cores=cores, machine_cores=os.cpu_count(), model=cpu_name(),
                       vector_width=probe["vector_width"], target_cpu=probe["target_cpu"])
    if probe["runs"] is False or "error" in probe:
        llvm_check.update(status="fail", fix="Dr.Jit's kernel gave wrong values or failed: point DRJIT_LIBLLVM_PATH "
                                             "at the libLLVM.so of an LLVM >= 17 (pip install karellen-llvm-core).")
        llvm_check["lines"].append("a test kernel " + (f"failed: {probe['error']}" if "error" in probe
                                                       else "gave wrong values"))
    return llvm_check, mitsuba_check, cpu_check


# ---- OpenGL and the browser ----------------------------------------------------------------

def _opengl() -> dict:
    try:
        from . import opengl
    except ImportError as e:
        return _check("opengl", "OpenGL", "warn", [f"not available: {_one_line(e)}"],
                      'Install PyOpenGL (pip install "shadecmp[gl]"); without it a report leaves out OpenGL\'s times.',
                      needed=False, available=False, why=_one_line(e))
    ok, why = opengl.available()
    if not ok:
        return _check("opengl", "OpenGL", "warn", [why, "a report leaves out OpenGL's own times (--no-opengl)"],
                      "Install Mesa's EGL driver (Debian: apt-get install libegl1 libegl-mesa0 libgl1-mesa-dri), "
                      "or pass --no-opengl to shadecmp report.", needed=False, available=False, why=why)
    info = opengl.info()
    return _check("opengl", "OpenGL", "ok", [f"EGL: {info['vendor']}, {info['renderer']}",
                                             f"GL {info['version']}, GLSL {info['shading_language']}"],
                  needed=False, available=True, **info)


def _program_version(path: str) -> str:
    try:
        out = subprocess.run([path, "--version"], capture_output=True, text=True, timeout=20)
        return " ".join((out.stdout or out.stderr).split()) or "(no version)"
    except (OSError, subprocess.SubprocessError) as e:
        return f"(does not run: {_one_line(e)})"


def _browser() -> dict:
    chromium = next((p for p in map(shutil.which, ("chromium", "chromium-browser")) if p), None)
    driver = shutil.which("chromedriver")
    try:
        selenium = importlib.metadata.version("selenium")
    except importlib.metadata.PackageNotFoundError:
        selenium = None
    lines = [f"chromium: {chromium} ({_program_version(chromium)})" if chromium else "chromium: not on PATH",
             f"chromedriver: {driver} ({_program_version(driver).split(' (')[0]})" if driver
             else "chromedriver: not on PATH",
             f"selenium {selenium}" if selenium else "selenium: not installed"]
    missing = [n for n, v in (("chromium", chromium), ("chromedriver", driver), ("selenium", selenium)) if not v]
    fix = None
    if missing:
        fix = ("Install " + " and ".join(missing) + " (Debian: apt-get install chromium chromium-driver; "
               "pip install selenium): only the browser tests of the report need them.")
    return _check("browser", "Browser", "warn" if missing else "ok", lines, fix, needed=False, chromium=chromium,
                  chromedriver=driver, selenium=selenium, missing=missing)


# ---- Folders: the cache and the output -----------------------------------------------------

def _writable(path: str) -> tuple[bool, str]:
    """Whether ``path`` can be written (or made: its nearest existing parent is a folder
    that takes a file), and the folder that decides. Tried for real, with a temporary file
    removed at once: permission bits do not tell (root, read-only mounts, /proc)."""
    probe = os.path.abspath(path)
    while not os.path.exists(probe):
        parent = os.path.dirname(probe)
        if parent == probe:
            break
        probe = parent
    if not os.path.isdir(probe):
        return False, probe
    try:
        fd, tmp = tempfile.mkstemp(prefix=".shadecmp-doctor-", dir=probe)
    except OSError:
        return False, probe
    os.close(fd)
    os.remove(tmp)
    return True, probe


def _size_text(n: int) -> str:
    for unit in ("bytes", "kB", "MB", "GB", "TB"):
        if n < 1000 or unit == "TB":
            return f"{n:.0f} {unit}" if unit == "bytes" else f"{n:.1f} {unit}"
        n /= 1000.0
    return ""


def _cache() -> dict:
    try:
        from localmodel._files import is_ours
        from reference import cache
    except Exception:  # noqa: BLE001  (reference imports Dr.Jit and Mitsuba: the llvm check says why not)
        return _check("cache", "Reference cache", "warn", ["not checked: localmodel did not import (see LLVM)"],
                      "Fix the problems above first.", needed=False)
    folder = cache.cache_dir()
    where = "$SHADECMP_CACHE" if os.environ.get("SHADECMP_CACHE") else "the default"
    entries, size = 0, 0
    exists = os.path.isdir(folder)
    if exists:
        with os.scandir(folder) as it:
            for e in it:
                if cache._ENTRY.match(e.name) and e.is_file(follow_symlinks=False):
                    entries += 1
                    size += e.stat(follow_symlinks=False).st_size
    ok, decides = _writable(folder)
    ours = exists and is_ours(folder)
    foreign = exists and not ours and any(not cache._ENTRY.match(n) for n in os.listdir(folder))
    lines = [f"{folder} ({where})",
             (f"{entries} entr{'y' if entries == 1 else 'ies'}, {_size_text(size)}" if exists else "not made yet")
             + f"; {'writable' if ok else f'not writable ({decides})'}"]
    status, fix = "ok", None
    if not ok or foreign:
        status = "warn"
        lines.append("holds files shadecmp did not write: not used" if foreign else "references are not cached")
        fix = "Set SHADECMP_CACHE to a writable folder of your own; without the cache every reference is rendered anew."
    return _check("cache", "Reference cache", status, lines, fix, needed=False, path=folder, exists=exists,
                  entries=entries, bytes=size, writable=ok, ours=ours)


def _output(folder: str) -> dict:
    ok, decides = _writable(folder)
    path = os.path.abspath(folder)
    if os.path.exists(path) and not os.path.isdir(path):
        ok, decides = False, path
    if ok:
        return _check("output", "Output", "ok", [f"{path}: writable"], path=path, writable=True)
    return _check("output", "Output", "fail", [f"{path}: cannot be written ({decides} is not a writable folder)"],
                  "Run shadecmp report from a folder you can write, or give it -o DIR of a writable folder "
                  "(shadecmp doctor -o DIR checks that one).", path=path, writable=False)


# ---- All of them ---------------------------------------------------------------------------

def exit_code(checks) -> int:
    """0 all ok, 1 only optional things missing (``warn``), 2 something a report needs."""
    return max((STATUS_EXIT[c["status"]] for c in checks), default=0)


def _cuda_driver() -> str | None:
    """The CUDA driver library's name if the dynamic loader finds it, else None: a
    ``dlopen``, not :func:`ctypes.util.find_library`, which runs a C compiler (``gcc
    -Wl,-t``) to search, and a machine without a compiler must not need one."""
    import ctypes

    for name in ("libcuda.so.1", "libcuda.so", "nvcuda.dll", "libcuda.dylib"):
        try:
            ctypes.CDLL(name)
            return name
        except OSError:
            continue
    return None


def diagnose(output: str | None = "reports", *, browser: bool = True, opengl: bool = True) -> dict:
    """Check what shadecmp needs and uses on this machine.

    Parameters
    ----------
    output : str or None
        The report folder to check for writing (default ``reports``, ``shadecmp report``'s;
        None: no output check).
    browser, opengl : bool
        Whether to check chromium/chromedriver/selenium, and OpenGL through EGL (which
        creates this process's EGL context).

    Returns
    -------
    dict
        ``status`` (``"ok"``, ``"warn"``, ``"fail"``), ``exit_code`` (0, 1, 2) and
        ``checks`` (the list of this module's docstring, in :data:`CHECKS` order).
    """
    checks = [*_jit_checks(), _versions()]          # localmodel first: it sets up LLVM before drjit loads
    if opengl:
        checks.append(_opengl())
    if browser:
        checks.append(_browser())
    checks.append(_cache())
    if output is not None:
        checks.append(_output(output))
    checks.sort(key=lambda c: CHECKS.index(c["name"]))
    code = exit_code(checks)
    return {"status": {0: "ok", 1: "warn", 2: "fail"}[code], "exit_code": code, "checks": checks}


def format_text(result: dict) -> str:
    """The result as ``shadecmp doctor`` prints it: a verdict, then each check in a few lines."""
    checks = result["checks"]
    width = max(len(c["title"]) for c in checks)
    mark = {"ok": "ok  ", "warn": "warn", "fail": "FAIL"}
    counts = {s: sum(c["status"] == s for c in checks) for s in ("ok", "warn", "fail")}
    verdict = {0: "everything shadecmp uses is here",
               1: "a report works; something optional is missing (see its fix)",
               2: "a report cannot run here (see the fix of each FAIL)"}[result["exit_code"]]
    out = [f"shadecmp doctor: {verdict} ({counts['ok']} ok, {counts['warn']} warn, {counts['fail']} fail)"]
    for c in checks:
        pad = " " * (width + 7)
        for k, line in enumerate(c["lines"] or [""]):
            out.append(f"{mark[c['status']]}  {c['title']:<{width}} {line}" if k == 0 else pad + line)
        if c["fix"]:
            out.append(pad + "fix: " + c["fix"])
    return "\n".join(out)
