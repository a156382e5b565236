"""
pytest plugin for image regression tests (:mod:`compare.regression.testing`)
=============================================================================

Installed with shadecmp (its ``pytest11`` entry point), or ``pytest -p
compare.regression.pytest_plugin``. As pytest-mpl does, its state lives in one plugin
object (:class:`ImagePlugin`) registered in ``pytest_configure``. It adds:

``--update-references``
    :func:`compare.regression.testing.assert_image_close` rewrites each reference file
    that is missing or fails instead of failing (the test passes and the terminal
    summary lists what was rewritten). Review the rewritten files before committing them.
``--image-failures DIR``
    Where the HTML failure page goes (default ``<rootdir>/reports/image-failures/``).
    At the end of a session with a failed image comparison (or a rewritten reference)
    the folder is replaced by a new page, ``index.html`` (the template
    ``compare/report/templates/image_failures.html.j2``): failures first, each with
    test / reference / error map (and the z-test's p-value map) side by side as PNG
    files beside it, the summary, the command that updates its reference and a
    ``shadecmp diff`` command that repeats the comparison; then warnings, updates and
    passes. A session whose comparisons all pass removes a page a previous run left.
    A folder shadecmp did not make is never replaced. The page is generated output: open
    it from disk, do not commit it.
``update_references`` (fixture)
    True when the run was started with ``--update-references`` (for tests that keep
    other kinds of reference data).

A comparison that fails inside a test that catches it (``pytest.raises``) and passes is
left off the page. Under pytest-xdist each worker would write its own page; run image
tests without it, or give each worker its own ``--image-failures``.
"""

from __future__ import annotations

import datetime
import os
import shutil

import pytest

from localmodel._files import atomic_write, is_ours
from localmodel.errors import NotOurs

from .testing import CURRENT, ImageSession

__all__ = ["ImagePlugin", "pytest_addoption", "pytest_configure", "update_references"]

_NAME = "shadecmp-images"


def pytest_addoption(parser):
    group = parser.getgroup("shadecmp", "image regression tests (compare.regression.testing)")
    group.addoption("--update-references", action="store_true", default=False,
                    help="rewrite reference images that are missing or fail instead of failing")
    group.addoption("--image-failures", metavar="DIR", default=None,
                    help="folder of the HTML page of failed image comparisons "
                         "(default: <rootdir>/reports/image-failures)")


def _plugin_args(config) -> list[str]:
    """``-p compare.regression.pytest_plugin`` if this run loaded the plugin that way."""
    args = list(config.invocation_params.args)
    for i, a in enumerate(args):
        if (a == "-p" and i + 1 < len(args) and args[i + 1] == __name__) or a == f"-p{__name__}":
            return ["-p", __name__]
    return []


def pytest_configure(config):
    folder = config.getoption("image_failures") or os.path.join(str(config.rootpath), "reports", "image-failures")
    session = ImageSession(update=config.getoption("update_references"), folder=folder,
                           rootdir=str(config.rootpath), pytest_args=_plugin_args(config))
    config.pluginmanager.register(ImagePlugin(session), _NAME)


class ImagePlugin:
    """The image comparisons of one pytest session: sets the current test for
    :func:`~compare.regression.testing.assert_image_close`, remembers which tests failed,
    writes the failure page at the end and reports in the terminal summary."""

    def __init__(self, session: ImageSession):
        self.session = session

    @pytest.hookimpl(hookwrapper=True)
    def pytest_runtest_protocol(self, item, nextitem):
        token = CURRENT.set(self.session)
        self.session.current_nodeid = item.nodeid
        try:
            yield
        finally:
            self.session.current_nodeid = None
            CURRENT.reset(token)

    @pytest.hookimpl(hookwrapper=True)
    def pytest_runtest_makereport(self, item, call):
        outcome = yield
        if outcome.get_result().failed:
            self.session.failed_nodeids.add(item.nodeid)

    def pytest_sessionfinish(self, session, exitstatus):
        try:
            self.session.page = write_failure_page(self.session)
        except (OSError, RuntimeError) as e:
            self.session.page, self.session.page_error = None, str(e)

    def pytest_terminal_summary(self, terminalreporter, exitstatus, config):
        state = self.session
        if not state.comparisons:
            return
        listed = state.listed()
        n = {s: sum(c.status == s for c in listed) for s in ("FAILURE", "MISSING", "WARNING", "UPDATED", "PASS")}
        text = (f"image comparisons: {n['FAILURE'] + n['MISSING']} failed, {n['WARNING']} warned, "
                f"{n['UPDATED']} updated, {n['PASS']} passed")
        if state.page:
            text += f"; page: {state.page}"
        terminalreporter.write_sep("-", "shadecmp images")
        terminalreporter.write_line(text)
        for c in listed:
            if c.status == "UPDATED":
                terminalreporter.write_line(f"  rewrote {c.reference} ({c.nodeid})")
        if state.page_error:
            terminalreporter.write_line(f"  no failure page: {state.page_error}")

    def pytest_unconfigure(self, config):
        if self.session.build is not None:
            self.session.build.abort()
            self.session.build = None


def write_failure_page(session: ImageSession) -> str | None:
    """
    Write (or remove) the session's failure page; return its path, or None.

    The page is built in the folder the session's failures were written into and swapped
    onto ``session.folder``; an existing folder is replaced only when shadecmp made it
    (:func:`localmodel._files.check_replaceable`), so a folder of the user's is never
    deleted.
    """
    from ..report.html import _jinja

    listed = session.listed()
    detailed = [c for c in listed if c.status != "PASS"]
    shown_failures = [c for c in detailed if c.status in ("FAILURE", "MISSING")]
    updated = [c for c in detailed if c.status == "UPDATED"]
    if not shown_failures and not updated:
        if session.build is not None:
            session.build.abort()
            session.build = None
        if session.comparisons and is_ours(session.folder):
            shutil.rmtree(session.folder, ignore_errors=True)   # a stale page of an earlier run
        return None
    try:
        session.open_page()
    except NotOurs as e:
        raise RuntimeError(str(NotOurs(e.path, "--image-failures"))) from None
    keep = {c.folder for c in detailed if c.folder}
    for entry in os.listdir(session.staging):               # images of failures a test caught
        full = os.path.join(session.staging, entry)
        if os.path.isdir(full) and entry not in keep:
            shutil.rmtree(full, ignore_errors=True)
    counts = [f"{len(shown_failures)} failed"] + [
        f"{n} {what}" for n, what in ((sum(c.status == "WARNING" for c in listed), "warned"),
                                      (len(updated), "updated"),
                                      (sum(c.status == "PASS" for c in listed), "passed")) if n]
    html = _jinja().get_template("image_failures.html.j2").render(
        title=f"Image comparisons: {len(shown_failures)} failed", counts=", ".join(counts),
        when=datetime.datetime.now().isoformat(timespec="seconds"), rootdir=session.rootdir,
        detailed=detailed, passed=[c for c in listed if c.status == "PASS"], update=session.update_command)
    atomic_write(os.path.join(session.staging, "index.html"), html)
    try:
        session.build.commit()
    except NotOurs as e:
        raise RuntimeError(str(NotOurs(e.path, "--image-failures"))) from None
    finally:
        session.build = None
    return os.path.join(session.folder, "index.html")


@pytest.fixture
def update_references(request) -> bool:
    """True when the run was started with ``--update-references``."""
    return bool(request.config.getoption("update_references"))
