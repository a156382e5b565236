"""Where the model error comes from, as the comparison stores it and the report shows it
(issue 25's presentation): ``results.json["model_error"]`` with its parts, total and order,
``results.json["materials"]``, the page's section, its summary sentence, and a comparison read
back from disk that presents itself without renderers.

The scene is seed-example-2 made small (64×48, a 24×24 sphere). Expected values are derived
from the scene or from the definitions, not from the code under test: the shares of
Σ‖part‖² sum to one; GL's constant attenuation (1, 0, 0) against 1/d² makes the falloff the
largest part; one convex sphere casts no shadow and reflects no light onto itself; the
closed-form α is √(2/(n+2)) of the scene's own shininess.
"""

from __future__ import annotations

import copy
import json
import math

import numpy as np
import pytest

import localmodel as lm
import reference
from compare.analysis import ComparisonSettings, compare_scene
from compare.comparison import SceneComparison
from compare.report import write_scene

KEYS = {"part", "rmse", "rmse_noise", "de2000_mean", "mean_luminance_change", "share"}


def small_seed_example_2() -> lm.Scene:
    s = lm.load_scene("seed-example-2")
    doc = copy.deepcopy(s.document)
    doc.setdefault("camera", {}).update(width=64, height=48)
    for o in doc["objects"]:
        if "slices" in o:
            o["slices"] = o["stacks"] = 24
    return lm.load_scene(doc)


@pytest.fixture(scope="module")
def written(tmp_path_factory):
    scene = small_seed_example_2()
    c = compare_scene(scene, ComparisonSettings(levels=(8, 16), opengl=False), progress=False)
    folder = tmp_path_factory.mktemp("report") / "seed"
    write_scene(c, folder)
    return scene, c, folder


def test_results_json_holds_the_parts_in_order_with_their_statistics(written):
    scene, c, folder = written
    me = json.loads((folder / "results.json").read_text())["model_error"]
    assert me["order"] == [p["part"] for p in me["parts"]] == list(c.model_error["order"])
    assert me["order"][-2:] == ["shadows", "interreflection"]            # the geometry's effects come last
    for p in me["parts"]:
        assert KEYS <= set(p), p["part"]
        assert p["rmse"] >= 0 and p["rmse_noise"] >= 0 and 0 <= p["share"] <= 1
        assert p["de2000_mean"] is not None and p["de2000_mean"] >= 0
    assert math.isclose(sum(p["share"] for p in me["parts"]), 1.0, rel_tol=1e-9)
    assert {"rmse", "rmse_noise", "mean_luminance_change", "de2000_mean"} <= set(me["total"])

    parts = {p["part"]: p for p in me["parts"]}
    assert max(parts.values(), key=lambda p: p["share"])["part"] == "falloff"     # attenuation (1, 0, 0) vs 1/d²
    assert all(scene.lights[i].attenuation == (1.0, 0.0, 0.0) for i in range(len(scene.lights)))
    assert parts["falloff"]["mean_luminance_change"] != 0
    for effect in ("shadows", "interreflection"):                               # one convex lit sphere
        assert parts[effect]["within_noise"] and parts[effect]["share"] < 1e-3, effect


def test_the_parts_telescope_in_the_stored_luminance_maps(written):
    """The part maps (signed luminance of each part) add up to the chain's total change of
    mean luminance, which is the sum of the parts' mean changes."""
    _, c, _ = written
    keys = [m["key"] for m in c.map_index if m["kind"] == "part"]
    assert [m["part"] for m in c.map_index if m["kind"] == "part"] == list(c.model_error["order"])
    stack = np.stack([c.maps[k] for k in keys])
    mask = np.all(np.isfinite(stack), axis=0)
    assert mask.sum() > 100
    total = stack[:, mask].sum(axis=0).mean()
    assert total == pytest.approx(c.model_error["total"]["mean_luminance_change"], rel=1e-6, abs=1e-9)
    assert total == pytest.approx(sum(p["mean_luminance_change"] for p in c.model_error["parts"]), rel=1e-6)


def test_materials_table_has_the_closed_form_and_the_fits(written):
    scene, c, folder = written
    materials = json.loads((folder / "results.json").read_text())["materials"]
    lit = [k for k, o in enumerate(scene.objects) if o.lit]
    assert [m["object"] for m in materials] == lit
    for m in materials:
        n = scene.objects[m["object"]].material.shininess
        assert m["shininess"] == n and m["alpha_closed_form"] == pytest.approx(math.sqrt(2 / (n + 2)), rel=1e-12)
        assert set(m["fits"]) == {"ggx", "beckmann"}
        for f in m["fits"].values():
            assert 0 < f["alpha"] < 1 and f["converged"]
            assert f["residual_lobe"] <= f["residual_lobe_closed_form"] + 1e-9   # the fit starts from the closed form


def test_the_page_has_the_section_its_figures_and_the_summary_sentence(written):
    _, c, folder = written
    page = (folder / "index.html").read_text()
    section = page[page.index('<section id="model_error">'):]
    section = section[:section.index("</section>")]
    assert "Where the model error comes from" in section
    for p in c.model_error["parts"]:
        assert p["sentence"].split(":")[0].replace("'", "&#39;") in section
    assert "model-error-parts.png" in section and "model-error-part-maps.png" in section
    assert (folder / "model-error-parts.png").stat().st_size > 1000
    assert "Fitted physical materials" in section and "√(2/(n+2))" in section
    assert "It comes from GL&#39;s attenuation → 1/d²" in page                  # the summary names the main part


def test_a_comparison_read_back_presents_its_decomposition(written, tmp_path):
    _, c, folder = written
    back = SceneComparison.load(folder, arrays=False)
    assert back.model_error["parts"] == json.loads(json.dumps(c.model_error["parts"]))
    assert back.materials == json.loads(json.dumps(c.materials))
    write_scene(back, tmp_path / "again")
    page = (tmp_path / "again" / "index.html").read_text()
    assert '<section id="model_error">' in page and "model-error-parts.png" in page
    assert "model-error-part-maps.png" not in page                          # no arrays: no part images


def test_without_the_decomposition_there_is_no_section(tmp_path):
    scene = small_seed_example_2()
    c = compare_scene(scene, ComparisonSettings(levels=(8,), opengl=False, decompose=False, quick=True),
                      progress=False)
    assert "parts" not in c.model_error and c.materials == []
    write_scene(c, tmp_path / "r")
    assert '<section id="model_error">' not in (tmp_path / "r" / "index.html").read_text()


def test_decompose_is_cached_like_a_reference(tmp_path):
    scene = small_seed_example_2()
    first = reference.decompose(scene, stderr=0.05, fit_materials=False, cache_dir=str(tmp_path))
    again = reference.decompose(scene, stderr=0.05, fit_materials=False, cache_dir=str(tmp_path))
    assert again.to_dict() == first.to_dict() and again.timings == {}        # from the cache: no timings
    for a, b in zip(first.part_images, again.part_images):
        np.testing.assert_array_equal(a, b)
    other = reference.decompose(scene, stderr=0.05, seed=1, fit_materials=False, cache_dir=str(tmp_path))
    assert other.total["rmse"] != first.total["rmse"]                         # the seed is in the key
