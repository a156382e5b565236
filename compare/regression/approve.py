"""
``shadecmp approve RESULTS_DIR TEST_ID``: one failed baseline replaced by its new image
========================================================================================

The failure page's folder (``reports/image-failures/`` by default, written by
:mod:`compare.regression.pytest_plugin`) holds, for each failure, the new image written
as ``--update-references`` would write the baseline, and ``approve.json`` listing each
failure's id, its baselines (the reference file and its variance file, if any) and their
SHA-256 when the test failed. :func:`approve` copies the new files of one failure over
its baselines, each atomically (:func:`localmodel._files.atomic_write`), and says what
each replaced. It refuses, changing nothing, when a baseline is no longer the file the
test compared (edited or approved since), when a new file does not match what the page
recorded, or when the failure cannot be approved (an array reference, a variance file
without the test's variance). Approving again what is already there changes nothing.
The results folder itself is never written.
"""

from __future__ import annotations

import hashlib
import json
import os
from dataclasses import dataclass

from localmodel._files import atomic_write, is_ours

from .session import MANIFEST, file_sha256, file_summary

__all__ = ["ApproveError", "Approval", "approve", "failure_ids"]


class ApproveError(ValueError):
    """What ``approve`` was asked cannot be done: one line saying what was expected and found."""


@dataclass(frozen=True)
class Approval:
    """One baseline approved: ``baseline`` (its path), ``new`` (the file copied over it),
    ``replaced`` (what it held: :func:`~compare.regression.session.file_summary`, None when
    it did not exist), ``written`` (False: it already held the new image)."""

    baseline: str
    new: str
    replaced: str | None
    written: bool

    def __str__(self) -> str:
        new = f"{self.new} ({file_summary(self.new)})"
        if not self.written:
            return f"{self.baseline} already holds {new}: nothing to do"
        if self.replaced is None:
            return f"created {self.baseline} (it did not exist) from {new}"
        return f"replaced {self.baseline} ({self.replaced}) with {new}"


def _manifest(results_dir: str) -> dict:
    if not is_ours(results_dir):
        raise ApproveError(f"{results_dir}: expected a failure page folder of shadecmp's pytest plugin "
                           "(reports/image-failures); it is not one")
    path = os.path.join(results_dir, MANIFEST)
    try:
        with open(path, encoding="utf-8") as f:
            manifest = json.load(f)
    except FileNotFoundError:
        raise ApproveError(f"{results_dir}: no {MANIFEST} (a page written by an older shadecmp, or not a "
                           "failure page); run the tests again") from None
    except (OSError, ValueError) as e:
        raise ApproveError(f"{path}: cannot be read ({e})") from None
    if not isinstance(manifest, dict) or manifest.get("format") != 1 or not isinstance(manifest.get("failures"), list):
        raise ApproveError(f"{path}: expected format 1 with a list of failures")
    return manifest


def failure_ids(results_dir: str | os.PathLike) -> list[str]:
    """The ids of the failures listed in ``results_dir``."""
    return [f["id"] for f in _manifest(os.fspath(results_dir))["failures"]]


def approve(results_dir: str | os.PathLike, test_id: str) -> list[Approval]:
    """
    Copy the new image(s) of the failure ``test_id`` over its baseline(s).

    Parameters
    ----------
    results_dir
        The failure page's folder.
    test_id
        A failure's id as the page lists it (a node id, ``NODEID::NAME``, or a name
        outside a test); a node id also selects every failure of that test.

    Returns
    -------
    list of :class:`Approval`
        One per baseline, in the order the page lists them.

    Raises
    ------
    ApproveError
        No such failure, a failure that cannot be approved, a baseline that changed since
        the run, or a new file that does not match the page; nothing is written then.
    localmodel.errors.FileError
        A baseline cannot be written.
    """
    results_dir = os.path.abspath(os.fspath(results_dir))
    failures = _manifest(results_dir)["failures"]
    chosen = [f for f in failures if f.get("id") == test_id] or [f for f in failures if f.get("nodeid") == test_id]
    if not chosen:
        known = ", ".join(f["id"] for f in failures) or "none"
        raise ApproveError(f"{test_id}: no such failure in {results_dir} (its failures: {known})")
    plan = []
    for f in chosen:
        if f.get("refused") or not f.get("baselines"):
            raise ApproveError(f"{f['id']}: cannot be approved: {f.get('refused') or 'it has no new image'}")
        for b in f["baselines"]:
            new = os.path.normpath(os.path.join(results_dir, b["new"]))
            if os.path.commonpath([new, results_dir]) != results_dir:
                raise ApproveError(f"{f['id']}: its new image {b['new']} lies outside {results_dir}")
            try:
                with open(new, "rb") as fh:
                    data = fh.read()
            except OSError as e:
                raise ApproveError(f"{f['id']}: its new image {new} cannot be read ({e.strerror or e})") from None
            if hashlib.sha256(data).hexdigest() != b.get("new_sha256"):
                raise ApproveError(f"{f['id']}: its new image {new} is not the one the test wrote "
                                   "(changed since); run the test again")
            baseline, now = b["baseline"], file_sha256(b["baseline"])
            if now == b["new_sha256"]:
                plan.append((Approval(baseline, new, file_summary(baseline), False), None))
            elif now != b["sha256"]:
                was = "did not exist" if b["sha256"] is None else f"had sha256 {b['sha256'][:12]}"
                is_ = "is missing" if now is None else f"has sha256 {now[:12]}"
                raise ApproveError(f"{f['id']}: {baseline} changed since the test failed (it {was}, and now {is_}); "
                                   "run the test again")
            else:
                plan.append((Approval(baseline, new, file_summary(baseline), True), data))
    for approval, data in plan:
        if data is not None:
            os.makedirs(os.path.dirname(approval.baseline) or ".", exist_ok=True)
            atomic_write(approval.baseline, data)
    return [a for a, _ in plan]
