"""
pytest plugin for image regression tests (:mod:`compare.testing`)
=================================================================

Load it with ``pytest -p compare.pytest_plugin`` (or through its ``pytest11`` entry
point once shadecmp is installed with it). It adds:

``--update-references``
    :func:`compare.testing.assert_image_close` rewrites each reference file that is
    missing or fails instead of failing (the test passes and the terminal summary
    lists what was rewritten). Review the rewritten files before committing them.
``--image-failures DIR``
    Where the HTML failure page goes (default ``<rootdir>/reports/image-failures/``).
    At the end of a session with a failed image comparison (or a rewritten reference)
    the folder is replaced by a new page, ``index.html``: failures first, each with
    test / reference / error map (and the z-test's p-value map) side by side as PNG
    files beside it, the summary, the command that updates its reference and a
    ``shadecmp diff`` command that repeats the comparison; then warnings, updates and
    passes. A session whose comparisons all pass removes a page a previous run left.
    The page is generated output: open it from disk, do not commit it.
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
import tempfile

import pytest

from . import testing

__all__ = ["pytest_addoption", "pytest_configure", "pytest_unconfigure", "update_references",
           "write_failure_page"]

_MARKER = ".shadecmp-image-failures"
_KEY = pytest.StashKey[testing.ImageSession]()

_TEMPLATE = """<!DOCTYPE html>
<html lang="en">
<head>
<meta charset="utf-8">
<title>{{ title }}</title>
<style>
body { font-family: system-ui, sans-serif; margin: 1.5em; color: #222; background: #fafafa; }
h1 { font-size: 1.4em; } h2 { font-size: 1.1em; margin: 0 0 0.4em 0; }
section { background: #fff; border: 1px solid #ddd; border-left: 6px solid #999; padding: 0.8em 1em; margin: 1em 0; }
section.FAILURE, section.MISSING { border-left-color: #c62828; }
section.WARNING { border-left-color: #f9a825; } section.UPDATED { border-left-color: #1565c0; }
.row { display: flex; flex-wrap: wrap; gap: 1em; align-items: flex-start; }
figure { margin: 0; } figcaption { font-size: 0.85em; color: #555; text-align: center; }
img.pixels { width: 256px; image-rendering: pixelated; border: 1px solid #ccc; background: #888; }
img.plot { width: 320px; border: 1px solid #ccc; }
pre { background: #f3f3f3; padding: 0.6em; overflow-x: auto; font-size: 0.85em; }
code { background: #f3f3f3; padding: 0.1em 0.3em; }
table { border-collapse: collapse; } td, th { border: 1px solid #ddd; padding: 0.2em 0.6em; text-align: left; }
.status { font-weight: bold; }
</style>
</head>
<body>
<h1>{{ title }}</h1>
<p>{{ counts }}. Run {{ when }} in <code>{{ rootdir }}</code>; commands below run from there.</p>
{% for c in detailed %}
<section class="{{ c.status }}">
<h2><span class="status">{{ c.status }}</span> {{ c.name }} &mdash; <code>{{ c.nodeid or "(outside a test)" }}</code></h2>
{% if c.images %}<div class="row">
{% for label, file in c.images.items() if file.endswith(".png") %}
<figure><a href="{{ c.folder }}/{{ file }}"><img class="{{ 'plot' if label in ('diff', 'p-value') else 'pixels' }}" src="{{ c.folder }}/{{ file }}" alt="{{ label }}"></a><figcaption>{{ label }}</figcaption></figure>
{% endfor %}
</div>{% endif %}
<pre>{{ c.summary }}</pre>
{% if c.reference %}<p>Reference: <code>{{ c.reference }}</code></p>{% endif %}
{% if c.status in ("FAILURE", "MISSING") and c.reference %}<p>Accept the new image: <code>{{ update(c.nodeid) }}</code></p>{% endif %}
{% if c.command %}<p>Repeat the comparison: <code>{{ c.command }}</code></p>{% endif %}
</section>
{% endfor %}
{% if passed %}
<h2>Passed ({{ passed|length }})</h2>
<table><tr><th>test</th><th>image</th></tr>
{% for c in passed %}<tr><td><code>{{ c.nodeid or "(outside a test)" }}</code></td><td>{{ c.name }}</td></tr>
{% endfor %}</table>
{% endif %}
</body>
</html>
"""


def pytest_addoption(parser):
    group = parser.getgroup("shadecmp", "image regression tests (compare.testing)")
    group.addoption("--update-references", action="store_true", default=False,
                    help="rewrite reference images that are missing or fail instead of failing")
    group.addoption("--image-failures", metavar="DIR", default=None,
                    help="folder of the HTML page of failed image comparisons "
                         "(default: <rootdir>/reports/image-failures)")


def _plugin_args(config) -> list[str]:
    """``-p compare.pytest_plugin`` if this run loaded the plugin that way."""
    args = list(config.invocation_params.args)
    for i, a in enumerate(args):
        if a == "-p" and i + 1 < len(args) and args[i + 1] == __name__:
            return ["-p", __name__]
        if a == f"-p{__name__}":
            return ["-p", __name__]
    return []


def pytest_configure(config):
    folder = config.getoption("image_failures") or os.path.join(str(config.rootpath), "reports", "image-failures")
    session = testing.ImageSession(update=config.getoption("update_references"), folder=folder,
                                   rootdir=str(config.rootpath), pytest_args=_plugin_args(config))
    config.stash[_KEY] = session
    testing.begin_session(session)


def pytest_unconfigure(config):
    session = config.stash.get(_KEY, None)
    if session is None:
        return
    testing.end_session(session)
    if session.staging and os.path.isdir(session.staging):
        shutil.rmtree(session.staging, ignore_errors=True)


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_protocol(item, nextitem):
    session = item.config.stash.get(_KEY, None)
    if session is not None:
        session.current_nodeid = item.nodeid
    try:
        yield
    finally:
        if session is not None:
            session.current_nodeid = None


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item, call):
    outcome = yield
    session = item.config.stash.get(_KEY, None)
    report = outcome.get_result()
    if session is not None and report.failed:
        session.failed_nodeids.add(item.nodeid)


def write_failure_page(session: testing.ImageSession) -> str | None:
    """
    Write (or remove) the session's failure page; return its path, or None.

    The page is built in the staging folder and renamed onto ``session.folder``; an
    existing folder is replaced only when it is empty or an earlier page (it holds the
    marker file), so a folder of the user's is never deleted.
    """
    import jinja2

    listed = session.listed()
    detailed = [c for c in listed if c.status != "PASS"]
    shown_failures = [c for c in detailed if c.status in ("FAILURE", "MISSING")]
    updated = [c for c in detailed if c.status == "UPDATED"]
    ours = os.path.isdir(session.folder) and (
        os.path.exists(os.path.join(session.folder, _MARKER)) or not os.listdir(session.folder))
    if not shown_failures and not updated:
        if session.comparisons and ours:
            shutil.rmtree(session.folder, ignore_errors=True)   # a stale page of an earlier run
        return None
    if os.path.exists(session.folder) and not ours:
        raise RuntimeError(f"{session.folder}: exists and was not made by shadecmp's plugin; "
                           f"not replacing it (choose another --image-failures)")
    if session.staging is None:
        parent = os.path.dirname(session.folder)
        os.makedirs(parent, exist_ok=True)
        session.staging = tempfile.mkdtemp(prefix=f".{os.path.basename(session.folder)}-", dir=parent)
    keep = {c.folder for c in detailed if c.folder}
    for entry in os.listdir(session.staging):               # images of failures a test caught
        if entry not in keep:
            shutil.rmtree(os.path.join(session.staging, entry), ignore_errors=True)

    counts = [f"{len(shown_failures)} failed"] + [
        f"{n} {what}" for n, what in ((sum(c.status == "WARNING" for c in listed), "warned"),
                                      (len(updated), "updated"),
                                      (sum(c.status == "PASS" for c in listed), "passed")) if n]
    env = jinja2.Environment(autoescape=True, undefined=jinja2.StrictUndefined)
    html = env.from_string(_TEMPLATE).render(
        title=f"Image comparisons: {len(shown_failures)} failed", counts=", ".join(counts),
        when=datetime.datetime.now().isoformat(timespec="seconds"), rootdir=session.rootdir,
        detailed=detailed, passed=[c for c in listed if c.status == "PASS"], update=session.update_command)
    with open(os.path.join(session.staging, "index.html"), "w", encoding="utf-8") as f:
        f.write(html)
    open(os.path.join(session.staging, _MARKER), "w").close()
    os.chmod(session.staging, 0o755)

    # ---- Rename into place -------------------------------------------------------------
    old = None
    if os.path.exists(session.folder):
        old = session.folder + f".old-{os.getpid()}"
        os.replace(session.folder, old)
    os.replace(session.staging, session.folder)
    session.staging = None
    if old:
        shutil.rmtree(old, ignore_errors=True)
    return os.path.join(session.folder, "index.html")


def pytest_sessionfinish(session, exitstatus):
    state = session.config.stash.get(_KEY, None)
    if state is None:
        return
    try:
        state.page = write_failure_page(state)
    except (OSError, RuntimeError) as e:
        state.page, state.page_error = None, str(e)


def pytest_terminal_summary(terminalreporter, exitstatus, config):
    state = config.stash.get(_KEY, None)
    if state is None or not state.comparisons:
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


@pytest.fixture
def update_references(request) -> bool:
    """True when the run was started with ``--update-references``."""
    return bool(request.config.getoption("update_references"))
