"""Test-session set-up: the reference cache in a temporary folder; slow tests run only when
asked (``--run-slow``) or under CI (``CI=1``); under CI, a skip of the real-GL or browser
tests fails the run."""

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
        # Timings in the tests need their statistics, not their precision: each measurement
        # stops after a tenth of a second (compare.timing.budget), for subprocesses too.
        mp.setenv("SHADECMP_TIMING_BUDGET", "0.1")
        yield str(folder)


# ---- Hypothesis: examples are a function of the test, not of what ran before ----------------
# Recent hypothesis (6.177 here) draws some numbers, with a chance of 5-15 % each, from a pool of
# "local constants": the literals of every module in sys.modules outside site-packages and
# test folders, re-read whenever sys.modules grows. A derandomized test's examples then depend
# on which modules earlier tests imported: tests/test_stability.py's battery imports
# reference.* (reference/tiers.py's DEFAULT_STDERR = 0.005, reference/subdivision.py's 0.125,
# ...), and with those two literals in the pool tests/test_properties.py drew other scenes and
# passed, while alone it failed. The pool is pinned empty for the session, so that the examples
# are a function of the test and of hypothesis's version alone, in any order
# (tests/test_properties.py checks it).

def pin_hypothesis_local_constants() -> bool:
    """Pin hypothesis's pool of local constants to an empty one; False where this hypothesis
    has no such pool (older than 6.131) or keeps it elsewhere."""
    try:
        from hypothesis.internal.conjecture import providers
        from hypothesis.internal.constants_ast import Constants
    except ImportError:
        return False
    if not hasattr(providers, "_get_local_constants"):
        return False
    empty = Constants()
    providers._get_local_constants = lambda: empty
    providers.CONSTANTS_CACHE.cache.clear()
    return True


def pytest_configure(config):
    pin_hypothesis_local_constants()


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


# ---- CI: the real-GL and browser tests may not skip ---------------------------------------
# Under CI=1 (.ci/run sets it) a skip of the OpenGL conformance tests or of the browser tests
# fails the run: there, "not checked" must not pass for "checked". A skipped test is reported
# as failed with the skip's reason; a module skipped as a whole (no GL context at import) is
# listed at the end and fails the session. Expected failures (xfail) are not skips.

CI_MUST_RUN = ("test_conformance_gl.py", "test_conformance_teapot.py", "test_opengl.py", "test_report_html.py")
"""Test files whose skips fail a CI=1 run."""


def _must_run(path) -> bool:
    return os.path.basename(str(path)) in CI_MUST_RUN


def _reason(longrepr) -> str:
    if isinstance(longrepr, tuple) and len(longrepr) == 3:       # (path, line, "Skipped: why")
        return str(longrepr[2]).removeprefix("Skipped: ")
    return " ".join(str(longrepr).split())


_ci_skipped: list[str] = []


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item, call):
    outcome = yield
    report = outcome.get_result()
    if _in_ci() and report.skipped and not hasattr(report, "wasxfail") and _must_run(item.path):
        report.outcome = "failed"
        report.longrepr = (f"CI=1: {item.nodeid} may not skip in CI (a skip here means it was NOT checked): "
                           f"{_reason(report.longrepr)}")


def pytest_collectreport(report):
    if _in_ci() and report.skipped and _must_run(report.nodeid.split("::")[0]):
        _ci_skipped.append(f"{report.nodeid}: {_reason(report.longrepr)}")


def pytest_sessionfinish(session, exitstatus):
    if _ci_skipped and session.exitstatus in (pytest.ExitCode.OK, pytest.ExitCode.NO_TESTS_COLLECTED):
        session.exitstatus = pytest.ExitCode.TESTS_FAILED


def pytest_terminal_summary(terminalreporter, exitstatus, config):
    if _ci_skipped:
        terminalreporter.section("CI=1: skipped test modules fail this run", sep="!", red=True, bold=True)
        for line in _ci_skipped:
            terminalreporter.line(f"NOT CHECKED: {line}", red=True)
