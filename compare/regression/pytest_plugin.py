"""
pytest plugin for image regression tests (:mod:`compare.regression.testing`)
=============================================================================

Installed with shadecmp (its ``pytest11`` entry point), or ``pytest -p
compare.regression.pytest_plugin``. As pytest-mpl's, it imports only pytest and the
standard library when pytest loads it, so a session that compares no image pays nothing
for it: the renderer comes with a test's own ``import compare.regression.testing``, and
the page's writers only when an image has failed. Its state lives in one plugin object
(:class:`ImagePlugin`, holding a :class:`~compare.regression.session.ImageSession`)
registered in ``pytest_configure``. It adds:

``--update-references``
    :func:`compare.regression.testing.assert_image_close` rewrites each reference file
    that is missing or fails instead of failing (the test passes and the terminal
    summary lists what was rewritten). Review the rewritten files before committing them.
``--shadecmp-approve=TEST_ID`` (repeatable)
    The same for the failures of one test only (the ids the failure page lists: a node
    id, or ``NODEID::NAME``); the summary says what each replaced.
``--image-failures DIR``
    Where the HTML failure page goes (default ``<rootdir>/reports/image-failures/``).
    At the end of a session with a failed image comparison the folder is replaced by a
    new page, ``index.html`` (the template
    ``compare/report/templates/image_failures.html.j2``) that lists the failures only,
    each with test / reference / error map (and the z-test's p-value map) side by side as
    PNG files beside it, the summary, the command that approves that one baseline
    (``shadecmp approve DIR TEST_ID``, which copies the new image kept beside it, listed
    in ``approve.json``, over the baseline) and a ``shadecmp diff`` command that repeats
    the comparison. A session with no failure removes a page a previous run left. A
    folder shadecmp did not make is never replaced. The page is generated output: open
    it from disk, do not commit it.
``update_references`` (fixture)
    True when the run was started with ``--update-references`` (for tests that keep
    other kinds of reference data).

Under CI (``CI`` set to 1, true or yes) a missing baseline fails, whatever the flags.
A comparison that fails inside a test that catches it (``pytest.raises``) and passes is
left off the page. Under pytest-xdist each worker would write its own page; run image
tests without it, or give each worker its own ``--image-failures``.
"""

from __future__ import annotations

import datetime
import json
import os
import shutil

import pytest

from .session import CURRENT, MANIFEST, ImageSession

__all__ = ["ImagePlugin", "pytest_addoption", "pytest_configure", "update_references", "write_failure_page"]

_NAME = "shadecmp-images"


def pytest_addoption(parser):
    group = parser.getgroup("shadecmp", "image regression tests (compare.regression.testing)")
    group.addoption("--update-references", action="store_true", default=False,
                    help="rewrite reference images that are missing or fail instead of failing")
    group.addoption("--shadecmp-approve", action="append", default=[], metavar="TEST_ID",
                    help="rewrite the reference images of this failure only (an id of the failure page: "
                         "a test's node id, or NODEID::NAME); repeatable")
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
                           rootdir=str(config.rootpath), pytest_args=_plugin_args(config),
                           approve=config.getoption("shadecmp_approve"))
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
        if not state.comparisons and not state.approve:
            return
        listed = state.listed()
        n = {s: sum(c.status == s for c in state.comparisons) for s in ("WARNING", "UPDATED", "PASS")}
        text = f"image comparisons: {len(listed)} failed, {n['WARNING']} warned, {n['UPDATED']} updated, {n['PASS']} passed"
        if state.page:
            text += f"; page: {state.page}"
        terminalreporter.write_sep("-", "shadecmp images")
        terminalreporter.write_line(text)
        for c in state.comparisons:
            if c.status == "UPDATED":
                what = f"replaced {c.reference} ({c.replaced})" if c.replaced else f"created {c.reference}"
                if c.approved:
                    terminalreporter.write_line(f"  approved {c.nodeid or c.name}: {what}")
                else:
                    terminalreporter.write_line(f"  rewrote {c.reference} ({c.nodeid})")
        for test_id in state.unmatched_approvals():
            terminalreporter.write_line(f"  --shadecmp-approve={test_id}: no image comparison of that id ran")
        if state.page:
            for c in listed:
                if c.baselines:
                    terminalreporter.write_line(f"  approve {c.id}: {state.approve_command(c.id)}")
        if state.page_error:
            terminalreporter.write_line(f"  no failure page: {state.page_error}")

    def pytest_unconfigure(self, config):
        if self.session.build is not None:
            self.session.build.abort()
            self.session.build = None


def _manifest(session: ImageSession, failures) -> str:
    """``approve.json``: each failure's id and the baselines approving it replaces."""
    return json.dumps({"made_by": "shadecmp", "kind": "image-failures", "format": 1, "rootdir": session.rootdir,
                       "failures": [{"id": c.id, "nodeid": c.nodeid, "name": c.name, "status": c.status,
                                     "refused": c.refused, "baselines": c.baselines} for c in failures]},
                      indent=1) + "\n"


def write_failure_page(session: ImageSession) -> str | None:
    """
    Write (or remove) the session's failure page; return its path, or None.

    The page lists the session's failures only. It is built in the folder the session's
    failures were written into, with ``approve.json`` (what ``shadecmp approve`` copies
    for each failure), and swapped onto ``session.folder``; an existing folder is
    replaced only when shadecmp made it (:func:`localmodel._files.check_replaceable`), so
    a folder of the user's is never deleted. A session without comparisons imports
    nothing.
    """
    if not session.comparisons:
        return None
    from localmodel._files import atomic_write, is_ours
    from localmodel.errors import NotOurs

    from ..report.html import _jinja

    failures = session.listed()
    if not failures:
        if session.build is not None:
            session.build.abort()
            session.build = None
        if is_ours(session.folder):
            shutil.rmtree(session.folder, ignore_errors=True)   # a stale page of an earlier run
        return None
    try:
        session.open_page()
    except NotOurs as e:
        raise RuntimeError(str(NotOurs(e.path, "--image-failures"))) from None
    keep = {c.folder for c in failures if c.folder}
    for entry in os.listdir(session.staging):               # images of failures a test caught
        full = os.path.join(session.staging, entry)
        if os.path.isdir(full) and entry not in keep:
            shutil.rmtree(full, ignore_errors=True)
    counts = [f"{len(failures)} failed"] + [
        f"{n} {what}" for n, what in ((sum(c.status == "WARNING" for c in session.comparisons), "warned"),
                                      (sum(c.status == "UPDATED" for c in session.comparisons), "updated"),
                                      (sum(c.status == "PASS" for c in session.comparisons), "passed")) if n]
    html = _jinja().get_template("image_failures.html.j2").render(
        title=f"Image comparisons: {len(failures)} failed", counts=", ".join(counts),
        when=datetime.datetime.now().isoformat(timespec="seconds"), rootdir=session.rootdir,
        failures=failures, approve=session.approve_command, rerun=session.rerun_command,
        update=session.update_command)
    atomic_write(os.path.join(session.staging, MANIFEST), _manifest(session, failures))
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
