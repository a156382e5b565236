"""compare.regression.testing and its pytest plugin: assert_image_close, --update-references and the
HTML failure page (docs/design.md §5, "Regression use"), run on a small suite of its own
through pytest's ``pytester``."""

from __future__ import annotations

import hashlib
import io
import json
import re
import shutil
import subprocess
import sys
from html.parser import HTMLParser

import numpy as np
import pytest

from cli_in_process import run_main
from compare.cli import main as shadecmp
from compare.regression import pytest_plugin, testing
from compare.regression.testing import ImageMismatch, ImageWarning, assert_image_close
from localmodel.imageio import read_image as load_image

pytest_plugins = ["pytester"]


@pytest.fixture(scope="module", autouse=True)
def _imports_outside_pytester(tmp_path_factory):
    """pytester's in-process runs put sys.modules back as it was when each run ends.
    Two things crash after that: C extensions imported again (matplotlib's Agg,
    markupsafe), and ``drjit.auto``, a module that replaces itself in sys.modules by the
    backend on first use, put back as the spent original (a segfault on its next
    attribute read, e.g. by ``inspect`` formatting a failure). So this module resolves
    ``drjit.auto`` and goes once through everything a failure imports (the failure
    images and the page) before the first run."""
    import sys

    import localmodel  # noqa: F401  (Dr.Jit and Mitsuba, which make drjit.auto)

    getattr(sys.modules["drjit.auto"], "__file__", None)        # resolve the alias now
    folder = tmp_path_factory.mktemp("warm")
    session = testing.ImageSession(update=False, folder=str(folder / "page"), rootdir=str(folder))
    token = testing.CURRENT.set(session)
    try:
        with pytest.raises(ImageMismatch):
            assert_image_close(image(0.1), image(0.0), variance=np.full((16, 16, 3), 1e-4))
    finally:
        testing.CURRENT.reset(token)
    assert pytest_plugin.write_failure_page(session) is not None

SUITE = '''
import os
import numpy as np
import pytest
from compare.regression.testing import assert_image_close

SHIFT = float(os.environ.get("IMAGE_SHIFT", "0"))


def image(shift):
    y, x = np.mgrid[0:16, 0:16]
    img = np.stack([x / 15, y / 15, np.full((16, 16), 0.5)], axis=2)
    img[4:8, 4:8] += shift
    return img


def test_gradient():
    assert_image_close(image(SHIFT), "refs/gradient.npy", fail=1e-3, warn=1e-4)


def test_stable():
    assert_image_close(image(0.0), "refs/stable.npy", fail=1e-3)


def test_a_caught_failure_is_not_on_the_page():
    with pytest.raises(AssertionError):
        assert_image_close(image(0.5), "refs/stable.npy", fail=1e-3, update=False, name="caught")


def test_fixture(update_references):
    assert update_references == (os.environ.get("EXPECT_UPDATE") == "1")
'''


def image(shift):
    y, x = np.mgrid[0:16, 0:16]
    img = np.stack([x / 15, y / 15, np.full((16, 16), 0.5)], axis=2)
    img[4:8, 4:8] += shift
    return img


@pytest.fixture
def suite(pytester, monkeypatch):
    # Load the plugin only through -p, even once its entry point is installed.
    monkeypatch.setenv("PYTEST_DISABLE_PLUGIN_AUTOLOAD", "1")
    monkeypatch.delenv("IMAGE_SHIFT", raising=False)
    monkeypatch.delenv("EXPECT_UPDATE", raising=False)
    monkeypatch.delenv("CI", raising=False)              # these runs are not CI's, even under .ci/run
    pytester.makepyfile(test_images=SUITE)
    return pytester


def run(pytester, *args):
    return pytester.runpytest("-p", "compare.regression.pytest_plugin", "-p", "no:cacheprovider",
                              "-W", "ignore::pytest.PytestAssertRewriteWarning", *args)


class _Page(HTMLParser):
    """The failure page's sections (in order), images and text."""

    def __init__(self):
        super().__init__()
        self.sections, self.sources, self.links, self.text = [], [], [], []

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if tag == "section":
            self.sections.append(a.get("class"))
        if tag == "img":
            self.sources.append(a["src"])
        if tag in ("a", "link", "script") and (a.get("href") or a.get("src")):
            self.links.append(a.get("href") or a.get("src"))

    def handle_data(self, data):
        self.text.append(data)


def read_page(path):
    page = _Page()
    page.feed(path.read_text(encoding="utf-8"))
    return page, "".join(page.text)


# ---- The helper on its own ----------------------------------------------------------------


@pytest.fixture
def no_plugin():
    """No plugin session, even when this suite itself runs with the plugin loaded."""
    token = testing.CURRENT.set(None)
    yield
    testing.CURRENT.reset(token)


def test_assert_image_close_passes_warns_and_fails_without_the_plugin(tmp_path, no_plugin):
    ref = tmp_path / "ref.npy"
    np.save(ref, image(0.0).astype(np.float32))
    result = assert_image_close(image(0.0), ref, fail=1e-3)
    assert result.status == "PASS"
    with pytest.warns(ImageWarning, match="over the warn threshold 0.0001"):
        assert_image_close(image(5e-4), ref, fail=1e-3, warn=1e-4)
    with pytest.raises(ImageMismatch, match=r"(?s)image differs from its reference.*16 pixels \(6\.25%\) over 0\.001"):
        assert_image_close(image(0.01), ref, fail=1e-3)
    with pytest.raises(ImageMismatch, match="does not exist; run `pytest --update-references`"):
        assert_image_close(image(0.0), tmp_path / "missing.npy")
    with pytest.raises(ImageMismatch, match="images differ in size"):
        assert_image_close(np.zeros((8, 8, 3)), ref)
    assert not (tmp_path / "missing.npy").exists()


def test_assert_image_close_with_a_variance_uses_the_z_test(tmp_path, no_plugin):
    rng = np.random.default_rng(4)
    ref = np.full((32, 32, 3), 0.5)
    var = np.full_like(ref, 1e-4)
    assert_image_close(ref + rng.normal(0, 0.01, ref.shape), ref, variance=var)   # no 1e-6 threshold
    with pytest.raises(ImageMismatch, match="z-test"):
        assert_image_close(ref + 0.03 + rng.normal(0, 0.01, ref.shape), ref, variance=var)


def test_update_false_never_writes(tmp_path, no_plugin):
    ref = tmp_path / "ref.npy"
    np.save(ref, image(0.0))
    before = ref.read_bytes()
    with pytest.raises(ImageMismatch):
        assert_image_close(image(0.2), ref, fail=1e-3, update=False)
    assert ref.read_bytes() == before


def test_update_rewrites_a_missing_failing_unreadable_or_resized_reference(tmp_path, no_plugin):
    ref = tmp_path / "refs" / "a.npy"                      # its folder is made
    assert assert_image_close(image(0.0), ref, update=True) is None
    np.testing.assert_array_equal(np.load(ref), image(0.0).astype(np.float32))
    result = assert_image_close(image(0.2), ref, fail=1e-3, update=True)
    assert result.status == "FAILURE"                     # what was found, before rewriting
    np.testing.assert_array_equal(np.load(ref), image(0.2).astype(np.float32))
    ref.write_bytes(b"garbage")
    assert assert_image_close(image(0.0), ref, update=True) is None
    assert assert_image_close(np.zeros((4, 4, 3)), ref, update=True) is None
    assert np.load(ref).shape == (4, 4, 3)
    with pytest.raises(ImageMismatch):                     # an array reference cannot be rewritten
        assert_image_close(image(0.3), image(0.0), fail=1e-3, update=True)
    np.save(tmp_path / "var.npy", np.full((4, 4, 3), 1e-4))
    with pytest.raises(ValueError, match="needs test_variance"):
        assert_image_close(np.ones((4, 4, 3)), ref, variance=tmp_path / "var.npy", update=True)
    assert_image_close(np.ones((4, 4, 3)), ref, variance=tmp_path / "var.npy", update=True,
                       test_variance=np.full((4, 4, 3), 4e-4))
    assert np.load(tmp_path / "var.npy")[0, 0, 0] == np.float32(4e-4) and np.load(ref)[0, 0, 0] == 1.0


# ---- The plugin ---------------------------------------------------------------------------


def test_missing_references_fail_then_update_references_creates_them(suite):
    r = run(suite)
    r.assert_outcomes(passed=2, failed=2)
    r.stdout.fnmatch_lines(["*refs/gradient.npy does not exist; run `pytest -p compare.regression.pytest_plugin "
                            "--update-references test_images.py::test_gradient` to create it*"])
    assert not (suite.path / "refs").exists()

    r = run(suite, "--update-references")
    r.assert_outcomes(passed=3, failed=1)                     # the fixture test expects EXPECT_UPDATE
    r.stdout.fnmatch_lines(["*rewrote refs/gradient.npy (test_images.py::test_gradient)*",
                            "*rewrote refs/stable.npy (test_images.py::test_stable)*"])
    np.testing.assert_array_equal(np.load(suite.path / "refs" / "gradient.npy"), image(0.0).astype(np.float32))
    assert np.load(suite.path / "refs" / "gradient.npy").dtype == np.float32

    r = run(suite)
    r.assert_outcomes(passed=4)


def test_fixture_says_whether_references_are_updated(suite, monkeypatch):
    monkeypatch.setenv("EXPECT_UPDATE", "1")
    run(suite, "--update-references", "-k", "fixture").assert_outcomes(passed=1)
    monkeypatch.delenv("EXPECT_UPDATE")
    run(suite, "-k", "fixture").assert_outcomes(passed=1)


def test_the_failure_page_lists_only_failures_with_their_images_and_the_command_that_approves_each(suite,
                                                                                                monkeypatch):
    run(suite, "--update-references", "-k", "not fixture")
    monkeypatch.setenv("IMAGE_SHIFT", "0.01")
    r = run(suite)
    r.assert_outcomes(passed=3, failed=1)
    r.stdout.fnmatch_lines(["*image differs from its reference*",
                            "*16 pixels (6.25%) over 0.001 (fail, 0% allowed)*",
                            "*to accept the new image: pytest -p compare.regression.pytest_plugin --update-references "
                            "test_images.py::test_gradient*",
                            "*image comparisons: 1 failed, 0 warned, 0 updated, 1 passed; page: *",
                            "*approve test_images.py::test_gradient: shadecmp approve reports/image-failures "
                            "test_images.py::test_gradient*",
                            "FAILED test_images.py::test_gradient*"])
    page_path = suite.path / "reports" / "image-failures" / "index.html"
    page, text = read_page(page_path)
    assert page.sections == ["FAILURE"]                      # the caught failure is left out
    assert "caught" not in text
    assert "test_stable" not in text and "stable.npy" not in text     # a pass is not listed
    assert "shadecmp approve reports/image-failures test_images.py::test_gradient" in text
    assert ("pytest -p compare.regression.pytest_plugin --shadecmp-approve=test_images.py::test_gradient "
            "test_images.py::test_gradient") in text
    folder = page_path.parent
    names = [re.sub(r".*/", "", s) for s in page.sources]
    assert names == ["test.png", "reference.png", "diff.png"]
    for src in page.sources:
        assert (folder / src).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert all(not s.startswith(("http:", "https:", "//")) for s in page.sources + page.links)
    manifest = json.loads((folder / "approve.json").read_text())
    assert [f["id"] for f in manifest["failures"]] == ["test_images.py::test_gradient"]
    # The page's own command repeats the comparison on the saved test image.
    command = re.search(r"shadecmp diff \S+ \S+ --fail 0\.001 --warn 0\.0001", text)
    assert command, text
    test_copy = command.group(0).split()[2]
    np.testing.assert_allclose(load_image(test_copy), image(0.01), atol=1e-6)
    # Nothing of the staging folder is left beside the page.
    assert [p.name for p in folder.parent.iterdir() if p.name != ".shadecmp"] == ["image-failures"]

    # A run whose comparisons all pass removes the stale page.
    monkeypatch.delenv("IMAGE_SHIFT")
    run(suite).assert_outcomes(passed=4)
    assert not (suite.path / "reports" / "image-failures").exists()


def test_update_references_rewrites_a_failing_reference_instead_of_failing(suite, monkeypatch):
    run(suite, "--update-references", "-k", "not fixture")
    stable = (suite.path / "refs" / "stable.npy").read_bytes()
    monkeypatch.setenv("IMAGE_SHIFT", "0.01")
    r = run(suite, "--update-references", "-k", "not fixture")
    r.assert_outcomes(passed=3)
    r.stdout.fnmatch_lines(["*1 updated*", "*rewrote refs/gradient.npy*"])
    np.testing.assert_array_equal(np.load(suite.path / "refs" / "gradient.npy"), image(0.01).astype(np.float32))
    assert (suite.path / "refs" / "stable.npy").read_bytes() == stable          # a passing one is left alone
    run(suite, "-k", "not fixture").assert_outcomes(passed=3)


def test_a_warning_passes_with_an_image_warning(suite, monkeypatch):
    run(suite, "--update-references", "-k", "not fixture")
    monkeypatch.setenv("IMAGE_SHIFT", "0.0005")
    r = run(suite, "-k", "not fixture")
    r.assert_outcomes(passed=3, warnings=1)
    r.stdout.fnmatch_lines(["*ImageWarning: gradient.npy: 16 pixels (6.25%) over the warn threshold 0.0001*"])
    assert not (suite.path / "reports" / "image-failures").exists()


def test_image_failures_option_puts_the_page_elsewhere(suite, monkeypatch):
    run(suite, "--update-references", "-k", "not fixture", "--image-failures", "out/pages")
    monkeypatch.setenv("IMAGE_SHIFT", "0.01")
    r = run(suite, "--image-failures", "out/pages", "-k", "gradient")
    r.assert_outcomes(failed=1)
    assert (suite.path / "out" / "pages" / "index.html").exists()
    assert not (suite.path / "reports").exists()


def test_a_folder_of_the_users_is_never_replaced(suite, monkeypatch):
    run(suite, "--update-references", "-k", "not fixture")
    mine = suite.path / "mine"
    mine.mkdir()
    (mine / "notes.txt").write_text("keep me")
    monkeypatch.setenv("IMAGE_SHIFT", "0.01")
    r = run(suite, "--image-failures", "mine", "-k", "gradient")
    r.assert_outcomes(failed=1)
    r.stdout.fnmatch_lines(["*no failure page: *mine exists and was not made by shadecmp; choose another "
                            "--image-failures or remove it*"])
    assert sorted(p.name for p in mine.iterdir()) == ["notes.txt"]


def test_a_failing_z_test_shows_its_p_value_map(pytester, monkeypatch):
    monkeypatch.setenv("PYTEST_DISABLE_PLUGIN_AUTOLOAD", "1")
    pytester.makepyfile(test_noise='''
import numpy as np
from compare.regression.testing import assert_image_close

def test_noisy_render():
    rng = np.random.default_rng(0)
    ref = np.full((24, 24, 3), 0.5)
    var = np.full_like(ref, 1e-4)
    np.save("ref.npy", ref)
    np.save("ref.variance.npy", var)
    test = ref + rng.normal(0.0, 0.01, ref.shape)
    test[5:9, 5:9] += 0.08
    assert_image_close(test, "ref.npy", variance="ref.variance.npy")
''')
    r = run(pytester)
    r.assert_outcomes(failed=1)
    r.stdout.fnmatch_lines(["*z-test: 576 pixels tested*", "*pixel(s) with p < *"])
    page, text = read_page(pytester.path / "reports" / "image-failures" / "index.html")
    assert [re.sub(r".*/", "", s) for s in page.sources] == ["test.png", "reference.png", "diff.png", "pvalue.png"]
    assert "--variance ref.variance.npy" in text
    # A reference with a variance file cannot be approved without the test's own variance.
    assert "Not approvable here: its reference has a variance file (ref.variance.npy)" in text
    r = run_main(shadecmp, ["approve", "reports/image-failures", "test_noise.py::test_noisy_render"], cwd=pytester.path)
    assert r.returncode == 2 and "cannot be approved: its reference has a variance file" in r.stderr


# ---- Approving one baseline: shadecmp approve and --shadecmp-approve ------------------------

APPROVE_SUITE = '''
import os
import numpy as np
from compare.regression.testing import assert_image_close


def image(shift):
    y, x = np.mgrid[0:16, 0:16]
    img = np.stack([x / 15, y / 15, np.full((16, 16), 0.5)], axis=2)
    img[4:8, 4:8] += shift
    return img


def test_gradient():
    assert_image_close(image(float(os.environ.get("IMAGE_SHIFT", "0"))), "refs/gradient.npy", fail=1e-3)


def test_tile():
    assert_image_close(image(float(os.environ.get("TILE_SHIFT", "0"))), "refs/tile.png", fail=0.02)


def test_stable():
    assert_image_close(image(0.0), "refs/stable.exr", fail=1e-3)
'''


@pytest.fixture
def baselines(pytester, monkeypatch):
    """A suite of three tests and their baselines (.npy, .png, .exr) in refs/, made by
    ``--update-references``; then the gradient and the tile drift."""
    monkeypatch.setenv("PYTEST_DISABLE_PLUGIN_AUTOLOAD", "1")
    for name in ("IMAGE_SHIFT", "TILE_SHIFT", "CI"):
        monkeypatch.delenv(name, raising=False)
    pytester.makepyfile(test_images=APPROVE_SUITE)
    run(pytester, "--update-references").assert_outcomes(passed=3)
    assert sorted(p.name for p in (pytester.path / "refs").iterdir()) == ["gradient.npy", "stable.exr", "tile.png"]
    monkeypatch.setenv("IMAGE_SHIFT", "0.01")
    monkeypatch.setenv("TILE_SHIFT", "0.2")
    return pytester


def snapshot(folder):
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def npy_bytes(a):
    """The bytes of ``a`` as float32 .npy, the way a .npy baseline is written (np.save)."""
    buf = io.BytesIO()
    np.save(buf, a.astype(np.float32))
    return buf.getvalue()


def sha12(data):
    return hashlib.sha256(data).hexdigest()[:12]


def approve(pytester, *args):
    return run_main(shadecmp, ["approve", "reports/image-failures", *args], cwd=pytester.path)


def test_approve_copies_one_failures_new_image_over_its_baseline_and_nothing_else(baselines):
    root = baselines.path
    run(baselines).assert_outcomes(passed=1, failed=2)
    results = root / "reports" / "image-failures"
    refs_before, results_before = snapshot(root / "refs"), snapshot(results)

    r = approve(baselines, "test_images.py::test_gradient")
    assert r.returncode == 0, r.stderr
    new = next(results.glob("*test_gradient*/new.npy"))
    old = refs_before["gradient.npy"]
    assert r.stdout.strip() == (f"replaced {root / 'refs' / 'gradient.npy'} ({len(old)} bytes, sha256 {sha12(old)}) "
                                f"with {new} ({new.stat().st_size} bytes, sha256 {sha12(new.read_bytes())})")
    refs_after = snapshot(root / "refs")
    assert refs_after["gradient.npy"] == npy_bytes(image(0.01))          # the new image, as --update-references writes it
    assert {k: v for k, v in refs_after.items() if k != "gradient.npy"} == \
        {k: v for k, v in refs_before.items() if k != "gradient.npy"}    # the tile and the stable one, byte for byte
    assert snapshot(results) == results_before                           # the results folder is only read

    again = approve(baselines, "test_images.py::test_gradient")          # approving twice changes nothing
    assert again.returncode == 0 and "already holds" in again.stdout
    assert snapshot(root / "refs") == refs_after

    r = subprocess.run([sys.executable, "-m", "compare.cli", "approve", "reports/image-failures",
                        "test_images.py::test_nothing"], capture_output=True, text=True, cwd=root)   # as a process
    assert r.returncode == 2 and r.stderr.count("\n") == 1
    assert "no such failure" in r.stderr and "test_images.py::test_gradient, test_images.py::test_tile" in r.stderr

    (root / "refs" / "tile.png").write_bytes(b"edited by hand since the run")
    r = approve(baselines, "test_images.py::test_tile")
    assert r.returncode == 2 and "refs/tile.png changed since the test failed" in r.stderr
    assert (root / "refs" / "tile.png").read_bytes() == b"edited by hand since the run"

    (root / "refs" / "tile.png").write_bytes(refs_before["tile.png"])
    r = approve(baselines, "test_images.py::test_tile")
    assert r.returncode == 0, r.stderr
    assert (root / "refs" / "tile.png").read_bytes() == next(results.glob("*test_tile*/new.png")).read_bytes()
    np.testing.assert_allclose(load_image(root / "refs" / "tile.png"), image(0.2).clip(0, 1), atol=0.01)  # 8-bit sRGB
    run(baselines).assert_outcomes(passed=3)                             # every test passes against the approved ones
    assert not results.exists()

    r = approve(baselines, "test_images.py::test_tile")                  # no page: not a results folder
    assert r.returncode == 2 and "expected a failure page folder" in r.stderr


def test_shadecmp_approve_rewrites_the_named_baselines_in_the_run(baselines):
    root = baselines.path
    before = snapshot(root / "refs")
    r = run(baselines, "--shadecmp-approve=test_images.py::test_gradient")
    r.assert_outcomes(passed=2, failed=1)                                # the gradient approved, the tile fails
    old = before["gradient.npy"]
    r.stdout.fnmatch_lines([f"*approved test_images.py::test_gradient: replaced refs/gradient.npy "
                            f"({len(old)} bytes, sha256 {sha12(old)})*"])
    after = snapshot(root / "refs")
    assert after["gradient.npy"] == npy_bytes(image(0.01))
    assert after["tile.png"] == before["tile.png"] and after["stable.exr"] == before["stable.exr"]

    r = run(baselines, "--shadecmp-approve=test_images.py::test_tile", "--shadecmp-approve=test_images.py::test_gone")
    r.assert_outcomes(passed=3)
    r.stdout.fnmatch_lines(["*approved test_images.py::test_tile: replaced refs/tile.png*",
                            "*--shadecmp-approve=test_images.py::test_gone: no image comparison of that id ran*"])
    assert snapshot(root / "refs")["stable.exr"] == before["stable.exr"]
    run(baselines).assert_outcomes(passed=3)


def test_a_missing_baseline_fails_in_ci_whatever_the_flags(baselines, monkeypatch):
    root = baselines.path
    shutil.rmtree(root / "refs")
    monkeypatch.setenv("CI", "true")
    for flags in (["--update-references"], ["--shadecmp-approve=test_images.py::test_stable"]):
        r = run(baselines, *flags, "-k", "stable")
        r.assert_outcomes(failed=1)
        r.stdout.fnmatch_lines(["*refs/stable.exr does not exist, and CI never creates one (CI is set)*"])
        assert not (root / "refs").exists()

    monkeypatch.delenv("CI")                                              # outside CI: the page offers to create it
    run(baselines, "-k", "stable").assert_outcomes(failed=1)
    _, text = read_page(root / "reports" / "image-failures" / "index.html")
    assert "MISSING" in text and "shadecmp approve reports/image-failures test_images.py::test_stable" in text
    r = approve(baselines, "test_images.py::test_stable")
    assert r.returncode == 0 and r.stdout.startswith(f"created {root / 'refs' / 'stable.exr'} (it did not exist)")
    np.testing.assert_allclose(load_image(root / "refs" / "stable.exr"), image(0.0), atol=1e-6)
    run(baselines, "-k", "stable").assert_outcomes(passed=1)
