"""The re-shade's ``resolve``: the image stays on the device until numpy asks for it.

``shade`` puts its colour in memory numpy can read (on the LLVM backend, three planes of
one buffer); ``resolve`` hands numpy a view of it instead of a copy. These tests compare
that view with the interleaved transfer it replaces, bit for bit, and check that it is a
view, that it outlives the colour, and that any other colour still resolves by transfer.
"""

from __future__ import annotations

import gc

import numpy as np
import pytest

import localmodel as lm
from localmodel._platform import VARIANT, dr


def scene_of(size=(37, 23)):
    return lm.load_scene({"camera": {"width": size[0], "height": size[1]},
                          "lights": [{"position": [1.0, 2.0, 2.0, 1.0], "diffuse": [0.9, 0.8, 0.6], "specular": [0.8, 0.8, 0.8]}],
                          "objects": [{"shape": "sphere", "slices": 12, "stacks": 9,
                                       "transform": [{"translate": [0.2, 0.0, -3.5]}],
                                       "material": {"diffuse": [0.7, 0.4, 0.2], "specular": [0.6, 0.6, 0.6], "shininess": 30.0}}]})


def transferred(vis, colour):
    """The image as one interleaved transfer and a box filter (what resolve did before)."""
    k2 = vis.samples ** 2
    img = np.array(dr.ravel(colour)).reshape(vis.height, vis.width, k2, 3)
    return img[:, :, 0, :] if k2 == 1 else img.mean(axis=2)


@pytest.mark.parametrize("precision", ["float32", "float64"])
@pytest.mark.parametrize("samples", [1, 2])
@pytest.mark.parametrize("mode", lm.MODES)
def test_the_resolved_image_is_the_transferred_image(mode, samples, precision):
    scene = scene_of()
    vis = lm.visibility(scene, samples)
    colour = lm.shade(scene, vis, mode, precision)
    img = lm.resolve(vis, colour)
    assert img.shape == (23, 37, 3) and img.dtype == np.dtype(precision)
    np.testing.assert_array_equal(img, transferred(vis, colour))
    assert (img > 0).any() and (img[..., 0] != img[..., 2]).any()      # the channels differ


@pytest.mark.skipif(not VARIANT.startswith("llvm"), reason="the colour is host memory on the LLVM backend only")
def test_one_sample_per_pixel_resolves_to_a_view_of_the_colour():
    scene = scene_of()
    vis = lm.visibility(scene)
    colour = lm.shade(scene, vis, "phong")
    img = lm.resolve(vis, colour)
    assert all(np.shares_memory(img, np.asarray(colour[k])) for k in range(3))
    expected = img.copy()
    del colour
    gc.collect()
    for _ in range(3):                                  # new colours do not reuse its memory
        np.asarray(lm.resolve(vis, lm.shade(scene, vis, "gouraud")))
    np.testing.assert_array_equal(img, expected)


def test_a_colour_not_from_shade_is_transferred():
    scene = scene_of()
    vis = lm.visibility(scene)
    colour = lm.shade(scene, vis, "flat") * 0.5         # a new array: no planes behind it
    img = lm.resolve(vis, colour)
    assert not np.shares_memory(img, np.asarray(colour[0]))
    np.testing.assert_array_equal(img, transferred(vis, colour))
