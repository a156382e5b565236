"""Installing shadecmp needs no compiler: the README's first command on a machine with Python
and pip but no C or C++ compiler.

A fresh virtualenv; ``CC``, ``CXX`` and ``cc``, ``gcc``, ``g++``, ``c++``, ``clang``,
``clang++`` on ``PATH`` all point to a program that logs its call and fails. Every
dependency (with the ``test`` and ``docs`` extras: the README's second command) is
downloaded with ``--only-binary=:all:``, so a dependency without a wheel for this platform
fails the download; the project is installed from those wheels offline (``--no-index``),
itself built from this source tree (pure Python, no extension). Then the installed
``shadecmp`` writes the report of a small mesh, whose levels of detail the default
simplifier (fast-simplification) makes, and the report's environment section names it.

The download is the slow part (about 200 MB; pip's HTTP cache is used where the index
allows it). ``SHADECMP_TEST_WHEELS=DIR`` keeps the wheels in DIR between runs, so that a
second run downloads only what changed.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys

import pytest

from meshes import bumpy, write_ply

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
COMPILERS = ("cc", "gcc", "g++", "c++", "clang", "clang++")
SOURCE_IGNORE = shutil.ignore_patterns(".git", ".venv", "venv", "build", "dist", "*.egg-info", "__pycache__",
                                       ".pytest_cache", ".hypothesis", "_build", "_artifacts", "reports")

SCENE = """
name = "ball"
[camera]
eye = [0.0, 1.0, 3.5]
center = [0.0, 0.0, 0.0]
width = 64
height = 64
[[lights]]
position = [1.0, 1.0, 2.0, 0.0]
specular = [1.0, 1.0, 1.0]
[[objects]]
shape = "mesh"
path = "ball.ply"
material = { specular = [0.5, 0.5, 0.5], shininess = 40.0 }
"""


def _run(args, env, cwd, timeout=900):
    p = subprocess.run(args, env=env, cwd=cwd, capture_output=True, text=True, timeout=timeout)
    assert p.returncode == 0, f"{' '.join(map(str, args))} exited {p.returncode}:\n{p.stdout[-3000:]}\n{p.stderr[-3000:]}"
    return p


@pytest.mark.slow
def test_installs_without_a_compiler_and_writes_a_mesh_report(tmp_path):
    # ---- A machine without a compiler ----
    shims = tmp_path / "no-compiler"
    shims.mkdir()
    calls = tmp_path / "compiler-calls.log"
    fail = shims / "fail"
    fail.write_text(f'#!/bin/sh\necho "$0 $*" >> "{calls}"\necho "no C/C++ compiler on this machine" >&2\nexit 1\n')
    fail.chmod(0o755)
    for name in COMPILERS:
        (shims / name).symlink_to(fail)
    env = {k: v for k, v in os.environ.items()
           if k not in ("PYTHONPATH", "PYTHONHOME", "VIRTUAL_ENV", "DRJIT_LIBLLVM_PATH", "SHADECMP_SIMPLIFIER")}
    env.update(PATH=f"{shims}{os.pathsep}{env.get('PATH', '/usr/bin:/bin')}", CC=str(fail), CXX=str(fail),
               SHADECMP_CACHE=str(tmp_path / "reference-cache"))
    # ---- A copy of this source tree, so that building it writes nothing here ----
    src = tmp_path / "src"
    shutil.copytree(ROOT, src, ignore=SOURCE_IGNORE)

    # ---- Wheels for everything, then an offline install ----
    venv = tmp_path / "venv"
    _run([sys.executable, "-m", "venv", str(venv)], env, tmp_path)
    pip = [str(venv / "bin" / "python"), "-m", "pip"]
    wheels = os.environ.get("SHADECMP_TEST_WHEELS") or str(tmp_path / "wheels")
    _run([*pip, "download", "-q", "--only-binary=:all:", "--find-links", wheels, "-d", wheels,
          f"{src}[test,docs]", "setuptools>=77"], env, tmp_path)
    _run([*pip, "install", "-q", "--no-compile", "--no-index", "--find-links", wheels, "--only-binary=:all:", str(src)],
         env, tmp_path)
    assert not calls.exists(), f"a compiler was called: {calls.read_text()}"
    found = _run([str(venv / "bin" / "python"), "-c",
                  "import importlib.util as u; print(u.find_spec('meshoptimizer') is None, "
                  "u.find_spec('fast_simplification') is not None)"], env, tmp_path)
    assert found.stdout.split() == ["True", "True"]          # the lod extra is not installed

    # ---- A mesh report with the installed shadecmp ----
    work = tmp_path / "work"
    work.mkdir()
    P, F = bumpy(2)                                          # 320 triangles
    write_ply(work / "ball.ply", P, F)
    (work / "ball.toml").write_text(SCENE)
    _run([str(venv / "bin" / "shadecmp"), "report", "ball.toml", "--quick", "--tier", "exact", "--no-opengl",
          "-o", "out"], env, work)
    assert not calls.exists(), f"a compiler was called: {calls.read_text()}"
    results = json.loads((work / "out" / "ball" / "results.json").read_text())
    simplifier = results["environment"]["versions"]["simplifier"]
    assert simplifier.startswith("fast-simplification ") and simplifier.split()[1][0].isdigit()
    levels = sorted({(r["level"], r["triangles"]) for r in results["sweep"]})
    assert results["level_name"] == "triangles" and len(levels) >= 4 and levels[-1] == (len(F), len(F))
    for level, triangles in levels[:-1]:                     # each level simplified to its count
        assert 0.9 * level <= triangles <= level < len(F), levels
    page = (work / "out" / "ball" / "index.html").read_text()
    assert f"simplifier {simplifier}" in page
