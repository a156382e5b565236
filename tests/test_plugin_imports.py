"""The pytest plugin costs a session that compares no image nothing (docs/regression.md):
pytest loads it through its entry point in every session of an environment where
shadecmp is installed, so at load time it imports pytest and the standard library only,
as pytest-mpl's does, and the renderer comes when a test first compares an image."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap

RENDERER = ("drjit", "mitsuba", "matplotlib", "colour")
"""Top-level modules a session that compares no image must not load."""


def environment() -> dict:
    env = {k: v for k, v in os.environ.items() if k not in ("PYTEST_DISABLE_PLUGIN_AUTOLOAD", "PYTEST_ADDOPTS",
                                                              "PYTEST_PLUGINS")}
    return env


def loaded(program: str) -> list[str]:
    """The renderer's modules in ``sys.modules`` after ``program`` runs in a fresh interpreter."""
    check = f"{program}\nimport json, sys\nprint(json.dumps(sorted({{m.split('.')[0] for m in sys.modules}} & {set(RENDERER)!r})))"
    r = subprocess.run([sys.executable, "-c", check], capture_output=True, text=True, env=environment(), timeout=120)
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout.strip().splitlines()[-1])


def test_importing_the_plugin_loads_no_renderer():
    assert loaded("import compare.regression.pytest_plugin") == []


def test_the_check_sees_a_renderer_when_one_is_loaded():
    """The probe above can fail: the same check after importing the references' package."""
    assert {"drjit", "mitsuba"} <= set(loaded("import reference"))


UNRELATED = '''
import json
import sys

RENDERER = {renderer!r}


def test_arithmetic():
    assert 1 + 1 == 2


def test_no_renderer_was_loaded(request, tmp_path_factory):
    plugin = request.config.pluginmanager.get_plugin("shadecmp")
    found = sorted({{m.split(".")[0] for m in sys.modules}} & set(RENDERER))
    with open({out!r}, "w") as f:
        json.dump({{"plugin": getattr(plugin, "__name__", None),
                   "registered": request.config.pluginmanager.get_plugin("shadecmp-images") is not None,
                   "renderer": found}}, f)
    assert found == []
'''


def test_an_unrelated_pytest_session_loads_no_renderer(tmp_path):
    """Two tests that know nothing of shadecmp, in a folder of their own, run by this
    interpreter with the plugin loaded by its entry point (autoload on)."""
    project = tmp_path / "unrelated"
    project.mkdir()
    out = tmp_path / "seen.json"
    (project / "test_unrelated.py").write_text(textwrap.dedent(UNRELATED.format(renderer=RENDERER, out=str(out))))
    r = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "-p", "no:randomly",
                        str(project)], capture_output=True, text=True, cwd=project, env=environment(), timeout=300)
    seen = json.loads(out.read_text())
    assert seen["plugin"] == "compare.regression.pytest_plugin" and seen["registered"], seen   # the plugin was active
    assert seen["renderer"] == [], r.stdout
    assert r.returncode == 0 and "2 passed" in r.stdout, r.stdout + r.stderr
