"""The docstrings' ``>>>`` examples run (issue 23: an example nothing runs is a claim nobody
checks). Every module of the three packages whose source holds an example is collected here,
so that a new example is run without being listed; ``doctest`` compares its printed output.

An example that needs a renderer imports it itself; numbers are printed at a precision the
float32 and float64 paths both give.
"""

from __future__ import annotations

import doctest
import importlib
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
PACKAGES = ("localmodel", "reference", "compare")


def _modules_with_examples() -> list[str]:
    names = []
    for package in PACKAGES:
        for path in sorted((REPO / package).rglob("*.py")):
            if ">>> " in path.read_text(encoding="utf-8"):
                parts = path.relative_to(REPO).with_suffix("").parts
                names.append(".".join(parts[:-1] if parts[-1] == "__init__" else parts))
    return names


MODULES = _modules_with_examples()


def test_the_collection_finds_examples():
    """The collection itself can fail: the packages hold examples, and it finds them."""
    assert "compare.stats" in MODULES and len(MODULES) >= 5


@pytest.mark.parametrize("name", MODULES)
def test_docstring_examples_run(name):
    module = importlib.import_module(name)
    result = doctest.testmod(module, optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE, verbose=False,
                             report=False)
    assert result.attempted > 0, f"{name}: its '>>> ' is not in a docstring doctest finds"
    assert result.failed == 0, f"{name}: {result.failed} of {result.attempted} examples failed (run " \
                               f"python -m doctest -v on it)"
