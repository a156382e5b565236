"""
Image regression tests in pytest
================================

Helpers for a renderer's test suite that must fail when an image drifts from its
reference (docs/design.md §5, "Regression use"):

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
that is missing or fails instead of failing, ``--shadecmp-approve=TEST_ID`` only those of
one failure, and a failing comparison leaves its test, reference, error map (and p-value
map) as PNG files and its new image in the baseline's format for the HTML failure page
written at the end of the session (``shadecmp approve RESULTS_DIR TEST_ID`` copies it over
the baseline). Under CI a missing reference fails whatever the flags. Without the plugin
the helpers work the same, without updates and without the page.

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

import os
import shlex
import warnings

import numpy as np

from localmodel.errors import FileError, NotOurs
from localmodel.imageio import read_image, write_image

from ..metrics import METRICS
from .diff import EXIT_FAIL, EXIT_WARN, DiffResult, SizeMismatch, diff_images
from .session import CURRENT, Comparison, ImageSession, active_session, file_sha256, file_summary, update_requested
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


def _failure_files(session: ImageSession, nodeid, name, test, ref, result: DiffResult | None, ref_path, var_path,
                   test_variance) -> dict:
    """Write a failure's files for the page: test / reference / diff (/ p-value) PNGs and
    the new image as ``--update-references`` would write the baseline (``new.npy``,
    ``new.exr`` or ``new.png``, and ``new.variance.*`` for a variance file), so that
    ``shadecmp approve`` copies it. Returns the :class:`Comparison` fields they fill, and
    ``test_file``: an image of the test for the ``shadecmp diff`` command (None: none)."""
    from ..report.plots import error_map

    try:
        folder, rel = session.new_folder(nodeid, name)
    except NotOurs as e:                   # the page cannot be written: say so at the end
        session.page_error = str(NotOurs(e.path, "--image-failures"))
        return {"test_file": None}
    except FileError as e:
        session.page_error = str(e)
        return {"test_file": None}
    images = {}

    def attempt(label, filename, write):
        try:
            write(os.path.join(folder, filename))
            images[label] = filename
            return True
        except (OSError, ValueError):
            return False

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

    # ---- The new baseline, for `shadecmp approve` ----
    fields, baselines = {"folder": rel, "images": images}, []
    ext = os.path.splitext(ref_path)[1].lower() if ref_path else None
    if ref_path is not None and attempt("new baseline", "new" + ext, lambda p: write_reference(p, test)):
        baselines.append({"baseline": os.path.abspath(ref_path), "new": f"{rel}/new{ext}",
                          "sha256": file_sha256(ref_path), "new_sha256": file_sha256(os.path.join(folder, "new" + ext))})
        if var_path is not None:
            var_ext = os.path.splitext(var_path)[1].lower()
            if test_variance is None:
                fields["refused"] = (f"its reference has a variance file ({var_path}) and the test gives no "
                                     "test_variance (the new image's variance) to write there")
            elif attempt("new variance", "new.variance" + var_ext,
                         lambda p: write_reference(p, _load("test_variance", test_variance)[0])):
                baselines.append({"baseline": os.path.abspath(var_path), "new": f"{rel}/new.variance{var_ext}",
                                  "sha256": file_sha256(var_path),
                                  "new_sha256": file_sha256(os.path.join(folder, "new.variance" + var_ext))})
            else:
                fields["refused"] = "its new variance could not be written"
    elif ref_path is None:
        fields["refused"] = "its reference is an array, not a file"
    else:
        fields["refused"] = "its new image could not be written"
    fields["baselines"] = baselines if "refused" not in fields else []
    if ext in (".npy", ".exr") and "new baseline" in images:
        fields["test_file"] = os.path.join(session.folder, rel, images["new baseline"])
    else:                                  # no baseline file, or a PNG (8-bit): the test image as it is
        test3 = test if test.ndim == 3 else test[..., None]
        name = "test" + (".exr" if test3.shape[2] in (1, 3) else ".npy")
        ok = attempt("test image", name, lambda p: write_image(p, test3))
        fields["test_file"] = os.path.join(session.folder, rel, name) if ok else None
    return fields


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
    nodeid = session.current_nodeid if session else None
    test, test_file = _load("image", image)
    ref_path = os.fspath(reference) if isinstance(reference, (str, os.PathLike)) else None
    var_path = os.fspath(variance) if isinstance(variance, (str, os.PathLike)) else None
    name = name or (os.path.basename(ref_path) if ref_path else "image")
    approved = update is None and session is not None and session.approves(nodeid, name)
    flagged = update is None and session is not None and (session.update or approved)   # by the run's flags
    update = flagged if update is None else bool(update)
    hint = session.update_command(nodeid) if session else "pytest --update-references"

    def record(status, summary, **extra):
        if session is not None:
            session.comparisons.append(Comparison(nodeid, name, status, summary, reference=ref_path, **extra))

    def failure_files(ref_image, result) -> tuple[dict, str | None]:
        if session is None:
            return {}, None
        fields = _failure_files(session, nodeid, name, test, ref_image, result, ref_path, var_path, test_variance)
        return fields, fields.pop("test_file")

    def rewrite(summary):
        replaced = file_summary(ref_path)
        if var_path is not None:
            if test_variance is None:
                raise ValueError(f"{name}: updating a reference with a variance ({var_path}) needs "
                                 f"test_variance, the new image's variance")
            write_reference(var_path, _load("test_variance", test_variance)[0])
        write_reference(ref_path, test)
        record("UPDATED", summary, replaced=replaced, approved=approved)

    # ---- A missing reference ------------------------------------------------------------
    if ref_path is not None and not os.path.exists(ref_path):
        in_ci = flagged and session.ci
        if update and not in_ci:
            rewrite(f"{ref_path}: created (it did not exist)")
            return None
        if in_ci:
            message = (f"{name}: reference {ref_path} does not exist, and CI never creates one (CI is set): "
                       f"create it outside CI (`{hint}`) and commit it")
        else:
            message = f"{name}: reference {ref_path} does not exist; run `{hint}` to create it"
        fields, _ = failure_files(None, None)
        record("MISSING", message, **fields)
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
        fields, _ = failure_files(None, None)
        record("FAILURE", message, **fields)
        raise ImageMismatch(message) from None

    summary = result.summary()
    if result.exit_code == EXIT_FAIL:
        if update and ref_path is not None:
            rewrite(summary)
            return result
        fields, test_copy = failure_files(ref, result)
        command = None
        if test_copy is not None:
            shown = {**options}
            if var_path:
                shown["variance"] = var_path
            command = _diff_command(test_copy, ref_path, shown)
        record("FAILURE", summary, command=command, **fields)
        where = (f"\nimages: {os.path.join(session.folder, fields['folder'])} (page written at the end of the "
                 f"session)") if fields.get("folder") else ""
        update_hint = f"\nto accept the new image: {hint}" if ref_path is not None else ""
        raise ImageMismatch(f"{name}: image differs from its reference\n{summary}{where}{update_hint}", result)
    if result.exit_code == EXIT_WARN:
        record("WARNING", summary)
        warnings.warn(ImageWarning(f"{name}: {result.reasons[0]}\n{summary}"), stacklevel=2)
    else:
        record("PASS", summary)
    return result
