"""Notebooks: the results of compare.analysis and a Reference show themselves in Jupyter
(a Reference's ``_repr_png_``: sRGB, exposure 0; a comparison through IPython's display
formatters, which compare.notebook registers: summary, picture and tables, offline),
``compare.show`` embeds the viewer, and the example notebook runs from top to bottom in a
real kernel (nbclient) without an error."""

from __future__ import annotations

import io
import os
import re

import numpy as np
import pytest

import localmodel as lm
import reference
from compare import notebook
from compare.analysis import ComparisonSettings, compare_scene
from localmodel.imageio import srgb8

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
NOTEBOOK = os.path.join(REPO, "examples", "notebooks", "gouraud_vs_phong.ipynb")


def png_pixels(data: bytes) -> np.ndarray:
    from PIL import Image

    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    with Image.open(io.BytesIO(data)) as im:
        return np.asarray(im.convert("RGB"))


def small_scene():
    scene = lm.load_scene("seed-example-2", slices=8, stacks=8)
    doc = scene.document
    doc["camera"]["width"], doc["camera"]["height"] = 40, 32
    return scene.edited(doc)


def test_a_reference_shows_its_image_srgb_encoded_at_exposure_0():
    exact = reference.render(small_scene(), "exact")
    np.testing.assert_array_equal(png_pixels(exact._repr_png_()), srgb8(exact.image))


def test_a_comparison_shows_its_summary_picture_and_tables_offline():
    c = compare_scene(small_scene(), ComparisonSettings(tiers=("exact",), levels=(4, 8)), progress=False)
    strip = png_pixels(notebook.comparison_png(c))
    assert strip.shape == (32, 4 * 40 + 3 * 4, 3)                 # exact, flat, Gouraud, Phong, 4 px apart
    np.testing.assert_array_equal(strip[:, :40], srgb8(c.images["exact"]))
    np.testing.assert_array_equal(strip[:, 88:128], srgb8(c.images["gouraud-own"]))
    assert (strip[:, 40:44] == 255).all()
    html = notebook.comparison_html(c)
    assert "shadecmp: seed-example-2" in html and "Shading error against the exact tier" in html
    assert "Equal quality" in html and "★" in html and "data:image/png;base64," in html
    assert not re.search(r"https?:", html) and "<script" not in html      # tables and a picture: no script needed

    # In an IPython shell, the registered formatters show it: the same HTML and picture
    from IPython.core.interactiveshell import InteractiveShell

    shell = InteractiveShell.instance()
    try:
        notebook.register(shell)
        data, _ = shell.display_formatter.format(c)
    finally:
        InteractiveShell.clear_instance()
    assert "shadecmp: seed-example-2" in data["text/html"] and "Equal quality" in data["text/html"]
    np.testing.assert_array_equal(png_pixels(data["image/png"]), strip)


def test_show_takes_arrays_references_and_comparisons_and_refuses_other_shapes():
    import compare

    exact = reference.render(small_scene(), "exact")
    v = compare.show(exact.image, exact, np.zeros((32, 40)), labels=["a", "b"])
    assert [im["label"] for im in v.images] == ["a", "b", "image 3"]
    assert len({im["key"] for im in v.images}) == 3
    html = v.html
    assert html.count("class=\"viewer-payload\" data-key=") == 3 and 'data-keys="focus"' in html
    assert not re.search(r"https?:", html)
    with pytest.raises(ValueError, match=r"expected linear RGB images of shape \(H, W, 3\) or \(H, W\), got shape \(2, 3, 4\)"):
        compare.show(np.zeros((2, 3, 4)))


def test_the_example_notebook_runs_in_a_real_kernel(tmp_path):
    nbformat = pytest.importorskip("nbformat")
    nbclient = pytest.importorskip("nbclient")
    import time

    nb = nbformat.read(NOTEBOOK, as_version=4)
    assert all(not c.get("outputs") for c in nb.cells if c.cell_type == "code"), "commit the notebook without outputs"
    t0 = time.perf_counter()
    nbclient.NotebookClient(nb, timeout=600, kernel_name="python3",
                            resources={"metadata": {"path": str(tmp_path)}}).execute()      # raises on any error
    print(f"\n{os.path.basename(NOTEBOOK)} executed in {time.perf_counter() - t0:.1f} s")
    outputs = [o for c in nb.cells if c.cell_type == "code" for o in c.outputs]
    assert not [o for o in outputs if o.output_type == "error"]
    rich = [o.data for o in outputs if o.output_type in ("display_data", "execute_result")]
    assert "image/png" in rich[0]                                   # the Reference
    html = [d["text/html"] for d in rich if "text/html" in d]
    assert any("shadecmp: seed-example-2" in h for h in html)       # the comparison
    assert any('class="viewer"' in h for h in html)                 # compare.show
    assert sum("image/png" in d for d in rich) >= 3                 # the reference and two plots
    text = "".join(o.get("text", "") for o in outputs if o.output_type == "stream")
    assert "steps along row" in text and "reaches mean ΔE00 ≤ 1" in text
