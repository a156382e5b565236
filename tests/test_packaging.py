"""The package list in pyproject.toml holds every package of the source tree.

``pip install .`` (the README's first command) installs only the listed packages, while the
editable install the tests run from finds every folder: a package missing from the list
passes every other test and breaks the first command.
"""

from __future__ import annotations

import os

import pytest

tomllib = pytest.importorskip("tomllib")          # Python 3.11+

ROOT = os.path.join(os.path.dirname(__file__), "..")


def test_every_package_with_an_init_is_installed():
    with open(os.path.join(ROOT, "pyproject.toml"), "rb") as f:
        listed = set(tomllib.load(f)["tool"]["setuptools"]["packages"])
    found = set()
    for top in ("localmodel", "reference", "compare"):
        for folder, _, files in os.walk(os.path.join(ROOT, top)):
            if "__init__.py" in files and "__pycache__" not in folder:
                found.add(os.path.relpath(folder, ROOT).replace(os.sep, "."))
    assert found <= listed, f"packages missing from pyproject.toml: {sorted(found - listed)}"
