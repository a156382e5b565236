"""compare.regression.testing and its pytest plugin: assert_image_close, --update-references and the
HTML failure page (DESIGN.md section 5, "Regression use"), run on a small suite of its own
through pytest's ``pytester``."""

from __future__ import annotations

import re
from html.parser import HTMLParser

import numpy as np
import pytest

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


def test_a_failure_writes_the_page_failures_first_with_images_and_the_update_command(suite, monkeypatch):
    run(suite, "--update-references", "-k", "not fixture")
    monkeypatch.setenv("IMAGE_SHIFT", "0.01")
    r = run(suite)
    r.assert_outcomes(passed=3, failed=1)
    r.stdout.fnmatch_lines(["*image differs from its reference*",
                            "*16 pixels (6.25%) over 0.001 (fail, 0% allowed)*",
                            "*to accept the new image: pytest -p compare.regression.pytest_plugin --update-references "
                            "test_images.py::test_gradient*",
                            "*image comparisons: 1 failed, 0 warned, 0 updated, 1 passed; page: *",
                            "FAILED test_images.py::test_gradient*"])
    page_path = suite.path / "reports" / "image-failures" / "index.html"
    page, text = read_page(page_path)
    assert page.sections == ["FAILURE"]                      # the caught failure is left out
    assert "caught" not in text
    assert "pytest -p compare.regression.pytest_plugin --update-references test_images.py::test_gradient" in text
    assert text.index("test_gradient") < text.index("Passed (1)") < text.index("test_stable")
    folder = page_path.parent
    names = [re.sub(r".*/", "", s) for s in page.sources]
    assert names == ["test.png", "reference.png", "diff.png"]
    for src in page.sources:
        assert (folder / src).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert all(not s.startswith(("http:", "https:", "//")) for s in page.sources + page.links)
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
