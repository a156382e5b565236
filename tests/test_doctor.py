"""shadecmp doctor: what the machine gives shadecmp, and a fix for what it lacks (issue 27).

Each test runs ``python -m compare doctor`` in a process of its own (what it finds depends on
the environment a process starts with: the LLVM Dr.Jit loads, EGL's vendor files, PATH) and
checks its findings against facts read here another way: package metadata, this process's
own mapped libLLVM, /proc/cpuinfo's SIMD flags, the files in the cache folder.
"""

from __future__ import annotations

import glob
import importlib.metadata
import json
import os
import re
import shutil
import subprocess
import sys

import numpy as np
import pytest

MESA_EGL = glob.glob("/usr/share/glvnd/egl_vendor.d/*mesa*.json")
CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
CHROMEDRIVER = shutil.which("chromedriver")


def doctor(*args, env=None, cwd=None):
    """``shadecmp doctor ARGS`` as a process; its JSON when ``--json`` is given."""
    run_env = dict(os.environ)
    run_env.update(env or {})
    p = subprocess.run([sys.executable, "-m", "compare", "doctor", *map(str, args)], capture_output=True, text=True,
                       env=run_env, cwd=cwd, timeout=300)
    return p, (json.loads(p.stdout) if "--json" in args and p.stdout.strip() else None)


def by_name(result) -> dict:
    return {c["name"]: c for c in result["checks"]}


def simd_lanes_from_cpuinfo() -> int:
    """float32 lanes of the widest vector unit /proc/cpuinfo lists (Dr.Jit's choice)."""
    with open("/proc/cpuinfo") as f:
        flags = set(next(line for line in f if line.startswith(("flags", "Features"))).split(":", 1)[1].split())
    return 16 if "avx512f" in flags else 8 if "avx" in flags else 4


def mapped_libllvm_of_this_process(version) -> str:
    with open("/proc/self/maps") as f:
        files = {m for m in re.findall(r"/\S*libLLVM\S*\.so\S*", f.read())}
    return next(f for f in sorted(files) if re.search(rf"libLLVM(-{version[0]}\b|\.so\.{version[0]}\b)", f))


@pytest.fixture
def cache_with_two_entries(tmp_path):
    from reference import cache

    folder = tmp_path / "cache"
    for k in range(2):
        assert cache.store(f"{k:064x}", {"image": np.full((3 + k, 4, 3), k, np.float32)}, {"tier": "exact"},
                           str(folder))
    return folder


def test_doctor_on_this_machine_finds_everything_and_exits_0(tmp_path, cache_with_two_entries):
    if not (MESA_EGL and CHROMIUM and CHROMEDRIVER):
        pytest.skip(f"this test needs Mesa's EGL and chromium with chromedriver (found EGL {MESA_EGL}, "
                    f"chromium {CHROMIUM}, chromedriver {CHROMEDRIVER})")
    import drjit
    import localmodel  # noqa: F401  (this process's Dr.Jit set up as shadecmp sets it up)

    p, result = doctor("--json", "-o", tmp_path / "out", env={"SHADECMP_CACHE": str(cache_with_two_entries)})
    assert p.returncode == 0, p.stdout + p.stderr
    checks = by_name(result)
    assert result["status"] == "ok" and list(checks) == ["versions", "llvm", "mitsuba", "opengl", "browser",
                                                          "cache", "cpu", "output"]
    assert all(c["status"] == "ok" and c["fix"] is None for c in result["checks"])

    versions = checks["versions"]["data"]["versions"]
    for label, dist in (("Dr.Jit", "drjit"), ("Mitsuba", "mitsuba"), ("numpy", "numpy"), ("colour", "colour-science"),
                        ("flip", "flip-evaluator"), ("shadecmp", "shadecmp")):
        assert versions[label] == importlib.metadata.version(dist), label

    llvm = checks["llvm"]["data"]
    version = tuple(drjit.detail.llvm_version())
    assert tuple(llvm["version"]) == version and version[0] >= 17
    assert os.path.realpath(llvm["path"]) == os.path.realpath(mapped_libllvm_of_this_process(version))
    hook = [os.path.join(d, "shadecmp-llvm.pth") for d in sys.path if os.path.isfile(os.path.join(d, "shadecmp-llvm.pth"))]
    wheel = [f.locate() for f in importlib.metadata.files("karellen-llvm-core") or () if "libLLVM" in f.name]
    if hook and os.path.realpath(os.environ.get("DRJIT_LIBLLVM_PATH", "")) in map(os.path.realpath, map(str, wheel)):
        assert f"by shadecmp's hook {hook[0]}" in llvm["why"], llvm["why"]   # as this process started too

    mitsuba = checks["mitsuba"]["data"]
    assert mitsuba["variant"] == "llvm_ad_rgb" and "llvm_ad_rgb" in mitsuba["compiled"]
    assert mitsuba["cuda"] == (shutil.which("nvidia-smi") is not None)

    gl = checks["opengl"]["data"]
    assert gl["available"] and "Mesa" in gl["vendor"] + gl["version"] and gl["renderer"]
    browser = checks["browser"]["data"]
    assert (browser["chromium"], browser["chromedriver"]) == (CHROMIUM, CHROMEDRIVER) and browser["selenium"]

    cache = checks["cache"]["data"]
    files = sorted(cache_with_two_entries.glob("*.entry"))
    assert len(files) == 2 and cache["entries"] == 2 and cache["writable"] and cache["ours"]
    assert cache["bytes"] == sum(f.stat().st_size for f in files) and cache["path"] == str(cache_with_two_entries)

    cpu = checks["cpu"]["data"]
    assert cpu["vector_width"] == simd_lanes_from_cpuinfo() and cpu["target_cpu"]
    assert cpu["cores"] == len(os.sched_getaffinity(0))
    assert checks["output"]["data"]["writable"] and not (tmp_path / "out").exists()   # checked, not made
    assert not [f for f in tmp_path.iterdir() if f.name.startswith(".shadecmp-doctor")]

    text, _ = doctor("-o", tmp_path / "out", env={"SHADECMP_CACHE": str(cache_with_two_entries)})
    assert text.returncode == 0 and text.stdout.startswith("shadecmp doctor: everything shadecmp uses is here")
    for title in ("Versions", "LLVM", "Mitsuba", "OpenGL", "Browser", "Reference cache", "CPU", "Output"):
        assert re.search(rf"^ok    {re.escape(title)} ", text.stdout, re.MULTILINE), title
    assert f"{simd_lanes_from_cpuinfo()} lanes of float32" in text.stdout and "2 entries" in text.stdout
    assert len(text.stdout.splitlines()) <= 30 and "fix:" not in text.stdout


def test_with_egl_and_chromium_hidden_it_names_both_with_fixes_and_exits_1(tmp_path):
    """No EGL vendor files (the EGL loader finds no driver) and a PATH without chromium and
    chromedriver: both are named with a fix, and the exit status is 1 (optional things
    missing: a report still works), not 0 and not 2."""
    empty = tmp_path / "no-egl-vendors"
    empty.mkdir()
    env = {"__EGL_VENDOR_LIBRARY_DIRS": str(empty), "PATH": os.path.dirname(sys.executable)}
    assert shutil.which("chromium", path=env["PATH"]) is None and shutil.which("chromedriver", path=env["PATH"]) is None
    p, result = doctor("--json", "-o", tmp_path / "out", env=env)
    assert p.returncode == 1, p.stdout + p.stderr
    checks = by_name(result)
    assert result["status"] == "warn"
    assert checks["opengl"]["status"] == "warn" and not checks["opengl"]["data"]["available"]
    assert "EGL" in checks["opengl"]["fix"] and "--no-opengl" in checks["opengl"]["fix"]
    assert checks["browser"]["status"] == "warn" and checks["browser"]["data"]["missing"][:2] == ["chromium",
                                                                                                  "chromedriver"]
    assert "chromium" in checks["browser"]["fix"] and "browser tests" in checks["browser"]["fix"]
    for name in ("versions", "llvm", "mitsuba", "cpu", "output"):
        assert checks[name]["status"] == "ok", checks[name]
    text, _ = doctor("-o", tmp_path / "out", env=env)
    assert text.returncode == 1
    assert re.search(r"^warn  OpenGL .*no OpenGL context", text.stdout, re.MULTILINE), text.stdout
    assert re.search(r"^warn  Browser .*chromium: not on PATH", text.stdout, re.MULTILINE), text.stdout
    assert text.stdout.count("fix: ") == 2 and "a report works" in text.stdout.splitlines()[0]


def test_an_llvm_dr_jit_cannot_run_fails_with_exit_2_and_the_fix(tmp_path):
    """DRJIT_LIBLLVM_PATH pointing at the system's old LLVM (Debian 12's 15, which aborts
    on Dr.Jit 1.5's kernels): LLVM fails, with the variable to set, and nothing crashes."""
    old = sorted(f for f in glob.glob("/usr/lib/*/libLLVM-1[0-6].so.1") + glob.glob("/usr/lib/llvm-1[0-6]/lib/libLLVM*.so*"))
    if not old:
        pytest.skip("no LLVM older than 17 on this machine to point Dr.Jit at")
    p, result = doctor("--json", "-o", tmp_path, env={"DRJIT_LIBLLVM_PATH": old[0]})
    assert p.returncode == 2, p.stdout + p.stderr
    checks = by_name(result)
    assert result["status"] == "fail" and checks["llvm"]["status"] == "fail"
    assert "needs LLVM >= 17" in checks["llvm"]["lines"][0] and old[0] in checks["llvm"]["lines"][0]
    assert checks["llvm"]["fix"].startswith("Set DRJIT_LIBLLVM_PATH=") and checks["llvm"]["fix"].endswith(".")
    assert checks["mitsuba"]["status"] == "fail" and checks["output"]["status"] == "ok"


def test_an_output_folder_that_cannot_be_written_fails_and_a_cache_that_cannot_warns(tmp_path):
    blocker = tmp_path / "a-file"
    blocker.write_text("not a folder")
    p, result = doctor("--json", "-o", blocker / "reports", env={"SHADECMP_CACHE": str(blocker / "cache")})
    assert p.returncode == 2, p.stdout
    checks = by_name(result)
    assert checks["output"]["status"] == "fail" and "-o DIR" in checks["output"]["fix"]
    assert checks["cache"]["status"] == "warn" and not checks["cache"]["data"]["writable"]
    assert "SHADECMP_CACHE" in checks["cache"]["fix"]
    assert checks["llvm"]["status"] == "ok"


def test_the_reports_environment_section_shows_doctors_checks(tmp_path):
    """compare.timing.environment (what a report stores) holds diagnose's checks, and the
    page shows each of their lines."""
    from compare.doctor import diagnose
    from compare.report.html import write_report
    from compare.timing import environment

    env = environment()
    expected = diagnose(None, browser=False)["checks"]
    assert [c["title"] for c in env["checks"]] == [c["title"] for c in expected]
    assert {"hardware", "backend", "opengl", "versions"} <= set(env)
    assert env["versions"]["drjit"] == importlib.metadata.version("drjit")
    write_report(tmp_path, {"title": "t", "environment": env})
    html = (tmp_path / "index.html").read_text("utf-8")
    section = html[html.index('<section id="environment">'):]
    import html as html_module

    for c in env["checks"]:
        assert f"<dt>{html_module.escape(c['title'])}" in section
        for line in c["lines"]:
            assert html_module.escape(line, quote=True).replace("&#x27;", "&#39;") in section, line
