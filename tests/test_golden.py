"""Regression tests of shadecmp itself: golden images of the built-in scenes, flat, Gouraud,
Phong and exact, checked by compare.regression.testing (docs/design.md §5, "Regression use").

These are change detectors, not oracles: the golden images are shadecmp's own output, so
they say that an image changed, never that it is right (they would have kept a wrong
attenuation term as faithfully as a right one). Correctness is checked against real
OpenGL (test_conformance_gl.py), the numpy model (numpy_model.py: test_lighting,
test_modes, test_reference_exact) and the calibration of the physical tier
(test_reference_calibration.py).

The images are ``tests/golden/<scene>-<mode>.npy``, written by ``tests/golden/make_golden.py``
(40x40, reduced tessellation). After an intended change of the images, rewrite them with
``pytest -p compare.regression.pytest_plugin --update-references tests/test_golden.py`` (the same
bytes as the script) and review the difference before committing.
"""

from __future__ import annotations

import importlib.util
import os

import numpy as np
import pytest

from compare.regression.testing import ImageMismatch, assert_image_close

_spec = importlib.util.spec_from_file_location(
    "make_golden", os.path.join(os.path.dirname(__file__), "golden", "make_golden.py"))
make_golden = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(make_golden)

# Tolerances: any change of the lighting beyond 1e-4 (linear) on more than 1 % of the
# 1600 pixels fails; up to 16 pixels may differ more, for silhouette pixels whose centre
# lies within rounding of an edge on another CPU or backend; a drift beyond float32
# rounding (1e-6) anywhere warns.
TOLERANCE = {"fail": 1e-4, "failpercent": 1.0, "warn": 1e-6}


@pytest.mark.parametrize("scene, mode", make_golden.CASES, ids=[f"{s}-{m}" for s, m in make_golden.CASES])
def test_builtin_scene_matches_its_golden_image(scene, mode):
    assert_image_close(make_golden.render(scene, mode), make_golden.path(scene, mode), **TOLERANCE)


def test_golden_images_are_small_and_cover_every_builtin_scene_and_mode():
    import localmodel as lm

    assert sorted({s for s, _ in make_golden.CASES}) == lm.builtin_scenes()
    assert {m for _, m in make_golden.CASES} == {"flat", "gouraud", "phong", "exact"}
    sizes = [os.path.getsize(make_golden.path(s, m)) for s, m in make_golden.CASES]
    assert sum(sizes) < 400 * 1024
    for s, m in make_golden.CASES:
        image = np.load(make_golden.path(s, m))
        assert image.shape == (make_golden.SIZE, make_golden.SIZE, 3) and image.dtype == np.float32
        assert (image.max(axis=2) > 0.05).mean() > 0.1, (s, m)        # the scene is in view, lit


def test_the_golden_check_fails_when_a_material_changes():
    scene = make_golden.golden_scene("seed-example-2")
    doc = scene.document
    doc["objects"][0]["material"]["shininess"] = 26.0               # 25 in the scene
    import localmodel as lm

    changed = lm.render(scene.edited(doc), mode="phong")
    with pytest.raises(ImageMismatch, match="over the fail threshold 0.0001"):
        assert_image_close(changed, make_golden.path("seed-example-2", "phong"), update=False, **TOLERANCE)


def test_the_golden_check_fails_when_a_shading_mode_changes():
    gouraud = make_golden.render("seed-coefficients", "gouraud")
    with pytest.raises(ImageMismatch):
        assert_image_close(gouraud, make_golden.path("seed-coefficients", "phong"), update=False, **TOLERANCE)
