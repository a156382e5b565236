"""Test-session set-up: the reference cache in a temporary folder, and slow tests run only
when asked (``--run-slow``) or under CI (``CI=1``)."""

from __future__ import annotations

import os

import pytest


# ---- The reference cache: never the user's ------------------------------------------------

@pytest.fixture(scope="session", autouse=True)
def reference_cache_in_a_temporary_folder(tmp_path_factory):
    """``SHADECMP_CACHE`` points at a folder of this test session, for this process and
    every subprocess and Dask worker it starts: no test reads references from, or writes
    them to, ``~/.cache/shadecmp`` (stale entries there could make a test pass)."""
    folder = tmp_path_factory.mktemp("reference-cache")
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("SHADECMP_CACHE", str(folder))
        yield str(folder)


# ---- Slow tests ------------------------------------------------------------------------------

def _in_ci() -> bool:
    return os.environ.get("CI", "").strip().lower() in ("1", "true", "yes")


def pytest_addoption(parser):
    parser.addoption("--run-slow", action="store_true", default=False,
                     help="also run the tests marked slow (always run when CI=1 is set)")


def pytest_collection_modifyitems(config, items):
    """Deselect the tests marked ``slow`` unless ``--run-slow`` is given or ``CI=1`` is set."""
    if config.getoption("--run-slow") or _in_ci():
        return
    slow = [item for item in items if item.get_closest_marker("slow") is not None]
    if slow:
        config.hook.pytest_deselected(items=slow)
        items[:] = [item for item in items if item.get_closest_marker("slow") is None]
