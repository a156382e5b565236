"""pytest configuration of shadecmp's tests."""

from __future__ import annotations

import os

import pytest

# ---- CI: the real-GL and browser tests may not skip ---------------------------------------
# Under CI=1 (.ci/run sets it) a skip of the OpenGL conformance tests or of the browser tests
# fails the run: there, "not checked" must not pass for "checked". A skipped test is reported
# as failed with the skip's reason; a module skipped as a whole (no GL context at import) is
# listed at the end and fails the session. Expected failures (xfail) are not skips.

CI_MUST_RUN = ("test_conformance_gl.py", "test_opengl.py", "test_report_html.py")
"""Test files whose skips fail a CI=1 run."""


def _ci() -> bool:
    return os.environ.get("CI", "").strip().lower() not in ("", "0", "false", "no")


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
    if _ci() and report.skipped and not hasattr(report, "wasxfail") and _must_run(item.path):
        report.outcome = "failed"
        report.longrepr = (f"CI=1: {item.nodeid} may not skip in CI (a skip here means it was NOT checked): "
                           f"{_reason(report.longrepr)}")


def pytest_collectreport(report):
    if _ci() and report.skipped and _must_run(report.nodeid.split("::")[0]):
        _ci_skipped.append(f"{report.nodeid}: {_reason(report.longrepr)}")


def pytest_sessionfinish(session, exitstatus):
    if _ci_skipped and session.exitstatus in (pytest.ExitCode.OK, pytest.ExitCode.NO_TESTS_COLLECTED):
        session.exitstatus = pytest.ExitCode.TESTS_FAILED


def pytest_terminal_summary(terminalreporter, exitstatus, config):
    if _ci_skipped:
        terminalreporter.section("CI=1: skipped test modules fail this run", sep="!", red=True, bold=True)
        for line in _ci_skipped:
            terminalreporter.line(f"NOT CHECKED: {line}", red=True)
