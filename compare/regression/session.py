"""
The image comparisons of one pytest session, as the plugin keeps them
=====================================================================

:class:`ImageSession` is the state :mod:`compare.regression.pytest_plugin` registers in
``pytest_configure`` and :func:`compare.regression.testing.assert_image_close` records
into (found through :data:`CURRENT`). This module imports the standard library only, so
that the plugin, loaded by every pytest session in an environment where shadecmp is
installed, costs a session that compares no image nothing: shadecmp's files module, the
image writers and the renderer are imported by the methods that need them, when an image
first fails.

Approving one baseline
----------------------
Each failure listed on the page has an id: its test's node id (``test_x.py::test_y``),
or ``NODEID::NAME`` when one test has several failures listed, or the comparison's name
outside a test. ``shadecmp approve RESULTS_DIR ID`` (:mod:`compare.regression.approve`)
copies the new image of that failure over its baseline, and ``pytest
--shadecmp-approve=ID`` rewrites it in the run, as ``--update-references`` does for all.
Under CI (``CI`` set to 1, true or yes) a missing baseline fails whatever the flags: CI
never creates one.
"""

from __future__ import annotations

import contextvars
import hashlib
import os
import shlex
from dataclasses import dataclass, field

__all__ = ["Comparison", "ImageSession", "CURRENT", "active_session", "update_requested", "file_summary",
           "file_sha256", "in_ci", "MANIFEST"]

MANIFEST = "approve.json"
"""The file of the failure page's folder that lists each failure's baseline and new image
(what ``shadecmp approve`` reads)."""


def in_ci() -> bool:
    """Whether this process runs under CI (``CI`` set to 1, true or yes)."""
    return os.environ.get("CI", "").strip().lower() in ("1", "true", "yes")


def file_sha256(path: str) -> str | None:
    """The SHA-256 (hex) of the file at ``path``, or None if there is none."""
    try:
        with open(path, "rb") as f:
            return hashlib.sha256(f.read()).hexdigest()
    except FileNotFoundError:
        return None


def file_summary(path: str) -> str | None:
    """``"1152 bytes, sha256 3f2a1b0c4d5e"`` of the file at ``path``, or None if there is none."""
    digest = file_sha256(path)
    return None if digest is None else f"{os.path.getsize(path)} bytes, sha256 {digest[:12]}"


@dataclass
class Comparison:
    """One call of :func:`~compare.regression.testing.assert_image_close`, as the failure
    page lists it.

    ``status``: "FAILURE", "MISSING" (no reference), "WARNING", "PASS" or "UPDATED";
    ``folder``: the sub-folder of the page's folder holding ``images`` (label -> file
    name), or None; ``command``: a ``shadecmp diff`` command that repeats the comparison.
    ``baselines``: what approving it copies, ``{"baseline": absolute path, "new": the new
    file (relative to the page's folder, written as ``--update-references`` would write
    the baseline), "sha256": the baseline's when it failed (None: missing)}`` for the
    reference and its variance file; ``refused``: why it cannot be approved (None: it
    can, when ``baselines`` is set). ``replaced``: for an update, what the baseline held
    before (:func:`file_summary`; None: it did not exist); ``approved``: the update was
    asked by ``--shadecmp-approve``.
    """

    nodeid: str | None
    name: str
    status: str
    summary: str
    reference: str | None = None
    folder: str | None = None
    images: dict = field(default_factory=dict)
    command: str | None = None
    baselines: list = field(default_factory=list)
    refused: str | None = None
    replaced: str | None = None
    approved: bool = False
    id: str | None = None


class ImageSession:
    """The image comparisons of one pytest session, kept by the plugin object of
    :mod:`compare.regression.pytest_plugin`.

    Parameters
    ----------
    update
        ``--update-references``: rewrite failing or missing reference files.
    folder
        Where the failure page goes; failure images are written into a folder built
        beside it (made on the first failure, :class:`localmodel._files.FolderBuild`) and
        swapped onto it at the end of the session.
    rootdir
        pytest's rootdir (node ids are relative to it).
    pytest_args
        Extra arguments the update command needs (e.g. ``["-p", "compare.regression.pytest_plugin"]``).
    approve
        ``--shadecmp-approve`` ids: rewrite the baselines of these failures only.
    ci
        Whether a missing baseline always fails (default :func:`in_ci`).
    """

    def __init__(self, *, update: bool, folder: str, rootdir: str, pytest_args=(), approve=(), ci: bool | None = None):
        self.update = bool(update)
        self.folder = os.path.abspath(folder)
        self.rootdir = os.path.abspath(rootdir)
        self.pytest_args = list(pytest_args)
        self.approve = set(approve)
        self.ci = in_ci() if ci is None else bool(ci)
        self.current_nodeid: str | None = None
        self.failed_nodeids: set[str] = set()
        self.comparisons: list[Comparison] = []
        self.build = None                       # the failure page's FolderBuild, while it is built
        self.page: str | None = None            # the failure page written at the end, if any
        self.page_error: str | None = None      # why it could not be written
        self._count = 0

    # ---- Which baselines are rewritten ---------------------------------------------------

    def approves(self, nodeid: str | None, name: str) -> bool:
        """Whether ``--shadecmp-approve`` names this comparison (its test, or ``NODEID::NAME``)."""
        return bool(self.approve) and (nodeid in self.approve or f"{nodeid}::{name}" in self.approve
                                       or (nodeid is None and name in self.approve))

    def unmatched_approvals(self) -> list[str]:
        """``--shadecmp-approve`` ids that named no comparison of this session."""
        seen = set()
        for c in self.comparisons:
            seen |= {c.nodeid, f"{c.nodeid}::{c.name}"} if c.nodeid is not None else {c.name}
        return sorted(self.approve - seen)

    # ---- Commands a reader of the page runs ----------------------------------------------

    def _shown(self, path: str) -> str:
        rel = os.path.relpath(path, self.rootdir)
        return path if rel.startswith("..") else rel

    def update_command(self, nodeid: str | None) -> str:
        """The command that rewrites the references of ``nodeid`` (run from the rootdir)."""
        args = ["pytest", *self.pytest_args, "--update-references"] + ([nodeid] if nodeid else [])
        return " ".join(shlex.quote(a) for a in args)

    def approve_command(self, test_id: str) -> str:
        """``shadecmp approve RESULTS_DIR TEST_ID``: copies that failure's new image over its
        baseline (run from the rootdir, once the session has ended)."""
        return " ".join(shlex.quote(a) for a in ("shadecmp", "approve", self._shown(self.folder), test_id))

    def rerun_command(self, test_id: str, nodeid: str | None) -> str:
        """``pytest --shadecmp-approve=TEST_ID NODEID``: runs the test again, rewriting that baseline."""
        args = ["pytest", *self.pytest_args, f"--shadecmp-approve={test_id}"] + ([nodeid] if nodeid else [])
        return " ".join(shlex.quote(a) for a in args)

    # ---- The page's folder ---------------------------------------------------------------

    @property
    def staging(self) -> str | None:
        """The folder being built, or None before the first failure."""
        return self.build.path if self.build is not None else None

    def open_page(self) -> str:
        """Start building the page's folder (once); return its path. Raises
        :class:`~localmodel.errors.FileError` when ``folder`` is not shadecmp's."""
        if self.build is None:
            from localmodel._files import FolderBuild    # loaded at the first failure only

            build = FolderBuild(self.folder, "image-failures")
            build.open()
            self.build = build
        return self.build.path

    def new_folder(self, nodeid: str | None, name: str) -> tuple[str, str]:
        """A fresh sub-folder of the page's folder being built: (absolute path, name)."""
        from localmodel._files import safe_name

        self.open_page()
        self._count += 1
        label = f"{nodeid or 'image'}-{name}"
        rel = f"{self._count:03d}-{safe_name(label, 'image', 120)}"
        path = os.path.join(self.build.path, rel)
        os.makedirs(path)
        return path, rel

    def listed(self) -> list[Comparison]:
        """What the page lists: the failures of tests that failed (a failure a test expects
        and catches is left out), each with its :attr:`Comparison.id`."""
        shown = [c for c in self.comparisons if c.status in ("FAILURE", "MISSING")
                 and (c.nodeid is None or c.nodeid in self.failed_nodeids)]
        per_test: dict = {}
        for c in shown:
            per_test[c.nodeid] = per_test.get(c.nodeid, 0) + 1
        for c in shown:
            c.id = c.name if c.nodeid is None else (c.nodeid if per_test[c.nodeid] == 1 else f"{c.nodeid}::{c.name}")
        return shown


CURRENT: contextvars.ContextVar[ImageSession | None] = contextvars.ContextVar("shadecmp_image_session",
                                                                              default=None)
"""The session of the test running now: set by the plugin around each test, so that
:func:`~compare.regression.testing.assert_image_close` finds it (nested pytest runs set
their own)."""


def active_session() -> ImageSession | None:
    """The plugin's session during a test, or None without the plugin."""
    return CURRENT.get()


def update_requested() -> bool:
    """Whether this pytest run was started with ``--update-references``."""
    session = active_session()
    return bool(session and session.update)
