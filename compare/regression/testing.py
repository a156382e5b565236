"""
Image regression tests in pytest
================================

Helpers for a renderer's test suite that must fail when an image drifts from its
reference (DESIGN.md section 5, "Regression use"):

-   :func:`assert_image_close`: compare an image (array or file) with a
    reference file (or array) by :func:`compare.regression.diff.diff_images`: idiff's thresholds,
    or the z-test when the reference has a variance. Raises :class:`ImageMismatch` (an
    ``AssertionError``) on failure, warns :class:`ImageWarning` on a warning.
-   :func:`write_reference`: write a reference file the way
    ``--update-references`` does (``.npy`` and ``.exr`` float32, ``.png`` sRGB 8-bit).
-   :func:`update_requested`: whether this pytest run asked for
    ``--update-references``.

With the pytest plugin :mod:`compare.regression.pytest_plugin` (its entry point once
shadecmp is installed, or ``-p compare.regression.pytest_plugin``), ``pytest --update-references`` rewrites each reference
that is missing or fails instead of failing, and a failing comparison leaves its test,
reference, error map (and p-value map) as PNG files for the HTML failure page written at
the end of the session. Without the plugin the helpers work the same, without updates
and without the page.

Example
-------
::

    from compare.regression.testing import assert_image_close

    def test_phong_sphere(tmp_path):
        image = my_renderer.render("sphere.toml")                   # (H, W, 3) linear
        assert_image_close(image, "tests/references/sphere.npy",    # fails, or rewrites
                           fail=1e-3, failpercent=0.5)              # with --update-references
"""

from __future__ import annotations

import contextvars
import os
import shlex
import warnings
from dataclasses import dataclass, field

import numpy as np

from localmodel._files import FolderBuild, safe_name
from localmodel.errors import FileError, NotOurs
from localmodel.imageio import read_image, write_image

from ..metrics import METRICS
from .diff import EXIT_FAIL, EXIT_WARN, DiffResult, SizeMismatch, diff_images
from .ztest import DEFAULT_ALPHA, DEFAULT_PASS_RATE, DEFAULT_Z_BOUND, pvalue_display

__all__ = [
    "Comparison",
    "ImageMismatch",
    "ImageSession",
    "ImageWarning",
    "CURRENT",
    "active_session",
    "assert_image_close",
    "update_requested",
    "write_reference",
]


class ImageMismatch(AssertionError):
    """An image failed its comparison. ``result`` is the :class:`compare.regression.diff.DiffResult`
    (None when the reference file is missing or differs in size)."""

    def __init__(self, message: str, result: DiffResult | None = None):
        super().__init__(message)
        self.result = result


class ImageWarning(UserWarning):
    """An image passed its failure tests but is over the warn threshold."""


# ---- Session state (kept by the plugin object) --------------------------------------------


@dataclass
class Comparison:
    """One call of :func:`assert_image_close`, as the failure page lists it.

    ``status``: "FAILURE", "MISSING" (no reference), "WARNING", "PASS" or "UPDATED";
    ``folder``: the sub-folder of the page's folder holding ``images`` (label -> file
    name), or None; ``command``: a ``shadecmp diff`` command that repeats the comparison.
    """

    nodeid: str | None
    name: str
    status: str
    summary: str
    reference: str | None = None
    folder: str | None = None
    images: dict = field(default_factory=dict)
    command: str | None = None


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
    """

    def __init__(self, *, update: bool, folder: str, rootdir: str, pytest_args=()):
        self.update = bool(update)
        self.folder = os.path.abspath(folder)
        self.rootdir = os.path.abspath(rootdir)
        self.pytest_args = list(pytest_args)
        self.current_nodeid: str | None = None
        self.failed_nodeids: set[str] = set()
        self.comparisons: list[Comparison] = []
        self.build: FolderBuild | None = None   # the failure page's folder, while it is built
        self.page: str | None = None            # the failure page written at the end, if any
        self.page_error: str | None = None      # why it could not be written
        self._count = 0

    def update_command(self, nodeid: str | None) -> str:
        """The command that rewrites the references of ``nodeid`` (run from the rootdir)."""
        args = ["pytest", *self.pytest_args, "--update-references"] + ([nodeid] if nodeid else [])
        return " ".join(shlex.quote(a) for a in args)

    @property
    def staging(self) -> str | None:
        """The folder being built, or None before the first failure."""
        return self.build.path if self.build is not None else None

    def open_page(self) -> str:
        """Start building the page's folder (once); return its path. Raises
        :class:`~localmodel.errors.FileError` when ``folder`` is not shadecmp's."""
        if self.build is None:
            build = FolderBuild(self.folder, "image-failures")
            build.open()
            self.build = build
        return self.build.path

    def new_folder(self, nodeid: str | None, name: str) -> tuple[str, str]:
        """A fresh sub-folder of the page's folder being built: (absolute path, name)."""
        self.open_page()
        self._count += 1
        label = f"{nodeid or 'image'}-{name}"
        rel = f"{self._count:03d}-{safe_name(label, 'image', 120)}"
        path = os.path.join(self.build.path, rel)
        os.makedirs(path)
        return path, rel

    def listed(self) -> list[Comparison]:
        """What the page shows, failures first: failures of tests that failed (a failure
        a test expects and catches is left out), warnings, updates, passes."""
        def shown_failure(c):
            return c.status in ("FAILURE", "MISSING") and (c.nodeid is None or c.nodeid in self.failed_nodeids)

        order = {"FAILURE": 0, "MISSING": 0, "WARNING": 1, "UPDATED": 2, "PASS": 3}
        kept = [c for c in self.comparisons if shown_failure(c) or c.status in ("WARNING", "UPDATED", "PASS")]
        return sorted(kept, key=lambda c: order[c.status])


CURRENT: contextvars.ContextVar[ImageSession | None] = contextvars.ContextVar("shadecmp_image_session",
                                                                              default=None)
"""The session of the test running now: set by the plugin around each test, so that
:func:`assert_image_close` finds it (nested pytest runs set their own)."""


def active_session() -> ImageSession | None:
    """The plugin's session during a test, or None without the plugin."""
    return CURRENT.get()


def update_requested() -> bool:
    """Whether this pytest run was started with ``--update-references``."""
    session = active_session()
    return bool(session and session.update)


# ---- Files --------------------------------------------------------------------------------


def write_reference(path, image) -> None:
    """
    Write a reference file as ``--update-references`` does, atomically.

    Parameters
    ----------
    path
        ``.npy`` (float32, as given: C kept), ``.exr`` (linear float32 RGB) or ``.png``
        (sRGB 8-bit: quantised, for references where 1/255 is enough). Its folder is
        made if missing.
    image
        (H, W) or (H, W, C) linear values.
    """
    os.makedirs(os.path.dirname(os.path.abspath(os.fspath(path))), exist_ok=True)
    write_image(path, image)


def _load(what: str, a):
    if isinstance(a, (str, os.PathLike)):
        return read_image(a), os.fspath(a)
    return np.asarray(a, dtype=np.float64), None


def _failure_images(session: ImageSession, nodeid, name, test, ref, result: DiffResult | None):
    """Write test / reference / diff (/ p-value) PNGs and the test image for the page."""
    from ..report.plots import error_map

    try:
        folder, rel = session.new_folder(nodeid, name)
    except NotOurs as e:                   # the page cannot be written: say so at the end
        session.page_error = str(NotOurs(e.path, "--image-failures"))
        return None, {}
    except FileError as e:
        session.page_error = str(e)
        return None, {}
    images = {}

    def attempt(label, filename, write):
        try:
            write(os.path.join(folder, filename))
            images[label] = filename
        except (OSError, ValueError):
            pass

    def png(a):
        a = a if a.ndim == 3 else a[..., None]

        def write(path):
            if a.shape[2] not in (1, 3):
                raise ValueError(f"no PNG of a {a.shape[2]}-channel image")
            write_image(path, a)
        return write

    attempt("test", "test.png", png(test))
    if ref is not None:
        attempt("reference", "reference.png", png(ref))
    if result is not None:
        attempt("diff", "diff.png", lambda p: error_map(
            p, result.error_map, title=f"{result.metric} error", label=METRICS[result.metric].label))
        z = result.ztest
        if z is not None and not z.passed:
            attempt("p-value", "pvalue.png", lambda p: error_map(
                p, pvalue_display(z.p_map), title=f"-log10 p (Sidak level {z.alpha_pixel:.2g})", label="-log10 p"))
    test3 = test if test.ndim == 3 else test[..., None]
    ext = ".exr" if test3.shape[2] in (1, 3) else ".npy"
    attempt("test image", "test" + ext, lambda p: write_image(p, test3))
    return rel, images


def _diff_command(test_file: str | None, ref_path: str | None, options: dict) -> str | None:
    if test_file is None or ref_path is None:
        return None
    args = ["shadecmp", "diff", test_file, ref_path]
    defaults = {"metric": "rmse", "failpercent": 0.0, "warnpercent": 0.0, "alpha": DEFAULT_ALPHA,
                "z_bound": DEFAULT_Z_BOUND, "pass_rate": DEFAULT_PASS_RATE, "variance_floor": 0.0}
    for key, value in options.items():
        if value is None or (key in defaults and value == defaults[key]):
            continue
        args += ["--" + key.replace("_", "-"), f"{value:g}" if isinstance(value, float) else str(value)]
    return " ".join(shlex.quote(a) for a in args)


# ---- The assertion ----------------------------------------------------------------------


def assert_image_close(image, reference, *, variance=None, test_variance=None, metric: str = "rmse",
                       fail: float | None = None, failpercent: float = 0.0, hardfail: float | None = None,
                       warn: float | None = None, warnpercent: float = 0.0, alpha: float = DEFAULT_ALPHA,
                       z_bound: float = DEFAULT_Z_BOUND, pass_rate: float = DEFAULT_PASS_RATE,
                       variance_floor: float = 0.0, mask=None, hdr: bool | None = None,
                       name: str | None = None, update: bool | None = None) -> DiffResult | None:
    """
    Assert that ``image`` matches ``reference`` (:func:`compare.regression.diff.diff_images`).

    Parameters
    ----------
    image
        The image under test: an (H, W[, C]) array of linear values, or an image file
        (:func:`localmodel.imageio.read_image`).
    reference
        The reference: a file (``.npy``, ``.exr``, ``.png``; rewritten by
        ``--update-references``) or an array (never rewritten).
    variance, test_variance
        The reference's (and the test's) variance, arrays or files: the z-test decides
        (:func:`compare.regression.ztest.z_test`); with ``--update-references`` and a variance
        file, ``test_variance`` is written to it along with the image.
    metric, fail, failpercent, hardfail, warn, warnpercent, alpha, z_bound, pass_rate, variance_floor, mask, hdr
        As :func:`compare.regression.diff.diff_images` (idiff's defaults: fail = warn = 1e-6, or
        off with a variance).
    name
        The comparison's name on the failure page (default: the reference file's name).
    update
        Rewrite the reference instead of failing. Default None: what the session asked
        (``--update-references``); pass False in a test that expects a failure.

    Returns
    -------
    :class:`compare.regression.diff.DiffResult` or None
        The result (also when the reference was rewritten); None when a missing
        reference was created.

    Raises
    ------
    ImageMismatch
        The comparison failed, the sizes differ, or the reference file is missing
        (and no update was asked).
    localmodel.errors.FileError
        A file cannot be read (a reference that cannot is rewritten under an update).
    """
    session = active_session()
    update = (session.update if session else False) if update is None else bool(update)
    nodeid = session.current_nodeid if session else None
    test, test_file = _load("image", image)
    ref_path = os.fspath(reference) if isinstance(reference, (str, os.PathLike)) else None
    var_path = os.fspath(variance) if isinstance(variance, (str, os.PathLike)) else None
    name = name or (os.path.basename(ref_path) if ref_path else "image")
    hint = session.update_command(nodeid) if session else "pytest --update-references"

    def record(status, summary, **extra):
        if session is not None:
            session.comparisons.append(Comparison(nodeid, name, status, summary, reference=ref_path, **extra))

    def rewrite(summary):
        if var_path is not None:
            if test_variance is None:
                raise ValueError(f"{name}: updating a reference with a variance ({var_path}) needs "
                                 f"test_variance, the new image's variance")
            write_reference(var_path, _load("test_variance", test_variance)[0])
        write_reference(ref_path, test)
        record("UPDATED", summary)

    # ---- A missing reference ------------------------------------------------------------
    if ref_path is not None and not os.path.exists(ref_path):
        if update:
            rewrite(f"{ref_path}: created (it did not exist)")
            return None
        message = f"{name}: reference {ref_path} does not exist; run `{hint}` to create it"
        rel, images = _failure_images(session, nodeid, name, test, None, None) if session else (None, {})
        record("MISSING", message, folder=rel, images=images)
        raise ImageMismatch(message)

    try:
        ref = read_image(ref_path) if ref_path is not None else np.asarray(reference, dtype=np.float64)
    except FileError as e:
        if not update:
            raise
        rewrite(f"{ref_path}: rewritten ({e})")
        return None
    options = dict(metric=metric, fail=fail, failpercent=failpercent, hardfail=hardfail, warn=warn,
                   warnpercent=warnpercent, alpha=alpha, z_bound=z_bound, pass_rate=pass_rate,
                   variance_floor=variance_floor)
    var = _load("variance", variance)[0] if variance is not None else None
    tvar = _load("test_variance", test_variance)[0] if test_variance is not None else None
    try:
        result = diff_images(test, ref, variance=var, test_variance=tvar, mask=mask, hdr=hdr,
                             test_name=test_file or "test image", reference_name=ref_path or "reference array",
                             **options)
    except SizeMismatch as e:
        if update and ref_path is not None:
            rewrite(f"{ref_path}: rewritten ({e})")
            return None
        message = f"{name}: {e}"
        rel, images = _failure_images(session, nodeid, name, test, None, None) if session else (None, {})
        record("FAILURE", message, folder=rel, images=images)
        raise ImageMismatch(message) from None

    summary = result.summary()
    if result.exit_code == EXIT_FAIL:
        if update and ref_path is not None:
            rewrite(summary)
            return result
        rel, images, command = None, {}, None
        if session is not None:
            rel, images = _failure_images(session, nodeid, name, test, ref, result)
            test_copy = next((f for label, f in images.items() if label == "test image"), None)
            if test_copy is not None:
                shown = {**options}
                if var_path:
                    shown["variance"] = var_path
                command = _diff_command(os.path.join(session.folder, rel, test_copy), ref_path, shown)
        record("FAILURE", summary, folder=rel, images=images, command=command)
        where = f"\nimages: {os.path.join(session.folder, rel)} (page written at the end of the session)" \
            if session is not None and rel else ""
        update_hint = f"\nto accept the new image: {hint}" if ref_path is not None else ""
        raise ImageMismatch(f"{name}: image differs from its reference\n{summary}{where}{update_hint}", result)
    if result.exit_code == EXIT_WARN:
        record("WARNING", summary)
        warnings.warn(ImageWarning(f"{name}: {result.reasons[0]}\n{summary}"), stacklevel=2)
    else:
        record("PASS", summary)
    return result
