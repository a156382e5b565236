"""Flat, Gouraud and Phong over one visibility buffer (docs/design.md §3, shading modes)."""

from __future__ import annotations

import numpy as np
import pytest

import localmodel as lm

from numpy_model import gl_color, object_modelview, shade_visibility, sphere_hits


def sphere_scene(slices, stacks, size=(112, 80), **light):
    """A lit unit sphere in a non-square image (so that the aspect ratio counts)."""
    return lm.load_scene({
        "camera": {"width": size[0], "height": size[1], "fovy": 30.0},
        "lights": [{"position": [2.0, 2.0, 1.0, 1.0], "diffuse": [0.8, 0.7, 0.6], "specular": [1, 1, 1],
                    "ambient": [0.1, 0.1, 0.1], **light}],
        "objects": [{"shape": "sphere", "radius": 1.0, "slices": slices, "stacks": stacks,
                     "transform": [{"translate": [0.0, 0.0, -4.0]}, {"rotate": [70.0, 1.0, 0.3, 0.0]}],
                     "material": {"diffuse": [0.7, 0.6, 0.5], "specular": [0.8, 0.8, 0.8], "shininess": 40.0}}],
    })


def exact_sphere(scene):
    """Exact hits and colours of the sphere, placed by the numpy model's own matrices."""
    hit, P, N = sphere_hits(scene.camera, object_modelview(scene)[:3, 3], 1.0)
    img = np.zeros(P.shape)
    img[hit] = gl_color(P[hit], N[hit], scene.objects[0].material, scene)
    return hit, img


def test_phong_converges_to_the_per_pixel_evaluation_on_the_exact_sphere():
    levels = [6, 12, 24, 48, 96]
    errors = []
    for k in levels:
        scene = sphere_scene(k, k)
        img = lm.render(scene, "phong", precision="float64")
        hit, ref = exact_sphere(scene)
        covered = hit & (lm.visibility(scene).coverage > 0)
        errors.append(np.abs(img - ref)[covered].mean())
    assert all(b < a for a, b in zip(errors, errors[1:])), f"not decreasing: {errors}"
    assert errors[-1] < 0.1 * errors[0], errors
    assert errors[-1] < 2e-3, errors


def test_gouraud_misses_the_highlight_that_phong_keeps_at_low_tessellation():
    # light and view both along the z axis of a coarse sphere: the highlight falls inside a face
    scene = lm.load_scene({
        "camera": {"width": 128, "height": 128, "fovy": 30.0},
        "lights": [{"position": [0.0, 0.0, 1.0, 0.0], "specular": [1, 1, 1]}],
        # stacks = 5 puts the equator mid-band, the z turn by half a slice puts it mid-face
        "objects": [{"shape": "sphere", "slices": 8, "stacks": 5,
                     "transform": [{"translate": [0.0, 0.0, -4.0]}, {"rotate": [90.0, 1.0, 0.0, 0.0]},
                                   {"rotate": [22.5, 0.0, 0.0, 1.0]}],
                     "material": {"diffuse": [0.3, 0.3, 0.3], "specular": [1, 1, 1], "shininess": 100.0}}],
    })
    phong, gouraud = lm.render(scene, "phong"), lm.render(scene, "gouraud")
    hit, ref = exact_sphere(scene)
    centre = (slice(60, 68), slice(60, 68))
    assert ref[centre].max() > 0.95                       # the true highlight is there
    assert phong[centre].max() > 0.95                      # per-pixel lighting keeps it
    assert gouraud[centre].max() < 0.7                     # vertex lighting misses it


def test_flat_provoking_takes_the_last_vertex_colour_of_each_face():
    scene = sphere_scene(10, 8)
    vis = lm.visibility(scene)
    flat = lm.resolve(vis, lm.shade(scene, vis, "flat"))
    geo = vis.geometry
    vcol = gl_color(geo.positions, geo.normals, scene.objects[0].material, scene)
    prim = np.asarray(vis.prim).reshape(scene.camera.height, scene.camera.width)
    covered = vis.coverage > 0
    expected = vcol[geo.faces[prim[covered], 2]]
    np.testing.assert_allclose(flat[covered], expected, atol=2e-5)
    # and it is not the first vertex's colour (the test can tell the difference)
    first = vcol[geo.faces[prim[covered], 0]]
    assert np.abs(flat[covered] - first).max() > 0.05


def test_flat_centroid_lights_the_face_centre_with_the_face_normal():
    d = sphere_scene(10, 8).document
    d["options"] = {"flat": "centroid"}
    scene = lm.load_scene(d)
    vis = lm.visibility(scene)
    flat = lm.resolve(vis, lm.shade(scene, vis, "flat", "float64"))
    geo = vis.geometry
    centroids = geo.positions[geo.faces].mean(axis=1)
    fcol = gl_color(centroids, geo.face_normals, scene.objects[0].material, scene)
    prim = np.asarray(vis.prim).reshape(scene.camera.height, scene.camera.width)
    covered = vis.coverage > 0
    np.testing.assert_allclose(flat[covered], fcol[prim[covered]], atol=1e-9)


def test_one_visibility_buffer_serves_every_mode_and_many_reshades():
    scene = sphere_scene(16, 12)
    vis = lm.visibility(scene)
    images = {}
    for shininess in (5.0, 40.0):
        d = scene.document
        d["objects"][0]["material"]["shininess"] = shininess
        s = lm.load_scene(d)
        for mode in lm.MODES:
            images[mode, shininess] = lm.resolve(vis, lm.shade(s, vis, mode))
            np.testing.assert_allclose(images[mode, shininess], shade_visibility(s, vis, mode),
                                       atol=2e-5, err_msg=f"{mode}, shininess {shininess}")
    assert np.abs(images["phong", 5.0] - images["phong", 40.0]).max() > 0.1     # the reshade did change it


def test_shade_refuses_a_visibility_buffer_of_another_geometry():
    vis = lm.visibility(sphere_scene(16, 12))
    with pytest.raises(ValueError, match="another geometry or camera"):
        lm.shade(sphere_scene(17, 12), vis, "phong")


def test_render_returns_height_width_3_linear_rgb_row_0_at_the_top():
    scene = lm.load_scene({
        "camera": {"width": 40, "height": 30},
        "objects": [{"shape": "cube", "size": 0.5, "lit": False, "color": [0.25, 0.5, 0.75],
                     "transform": [{"translate": [0.0, 0.6, -3.0]}]}],
    })
    img = lm.render(scene, "gouraud")
    assert img.shape == (30, 40, 3) and img.dtype == np.float32
    rows = np.nonzero(img.any(axis=(1, 2)))[0]
    assert rows.max() < 15                                  # the cube is above the centre: top rows
    np.testing.assert_allclose(img[rows[0] + 1, 20], [0.25, 0.5, 0.75])  # linear, not sRGB-encoded


@pytest.mark.parametrize("k", [2, 3])
def test_supersampling_box_filters_a_stratified_grid(k):
    """samples = k puts k×k samples at (i + (a + 0.5)/k, j + (b + 0.5)/k) and averages them:
    the pixel centres of the same view at k times the width and height, box filtered."""
    W, H = 56, 40
    scene = sphere_scene(24, 16, size=(W, H))
    fine = lm.render(sphere_scene(24, 16, size=(k * W, k * H)), "phong", samples=1)
    expected = fine.reshape(H, k, W, k, 3).mean(axis=(1, 3))
    image = lm.render(scene, "phong", samples=k)
    vis = lm.visibility(scene, samples=k)
    edge = (vis.coverage > 0) & (vis.coverage < 1)
    assert edge.sum() > 20                                  # the rim is partly covered
    # a sample within rounding of a triangle edge may land on the neighbour: a few pixels
    close = np.abs(image - expected).max(axis=2) < 1e-5
    assert close.mean() > 0.995, np.argwhere(~close)[:10]
    np.testing.assert_allclose(vis.coverage, (fine.max(axis=2) > 0).reshape(H, k, W, k).mean(axis=(1, 3)),
                               atol=2 / k ** 2 + 1e-12)


def test_two_sided_lighting_uses_the_back_material_and_the_flipped_normal():
    sheet = {"shape": "mesh", "positions": [[-1, -1, 0], [1, -1, 0], [1, 1, 0], [-1, 1, 0]],
             "faces": [[0, 1, 2], [0, 2, 3]], "normals": [[0, 0, 1]] * 4,
             "transform": [{"translate": [0, 0, -3]}, {"rotate": [180.0, 0, 1, 0]}],
             "material": {"diffuse": [1, 0, 0]}, "back": {"diffuse": [0, 0, 1]}}
    base = {"camera": {"width": 16, "height": 16}, "light_model": {"ambient": [0, 0, 0]},
            "lights": [{"position": [0, 0, 1, 0]}], "objects": [sheet]}
    one = lm.render(base, "phong")
    two = lm.render({**base, "light_model": {"ambient": [0, 0, 0], "two_side": True}}, "phong")
    assert one[8, 8].max() == 0.0                              # back face, front normal points away
    np.testing.assert_allclose(two[8, 8], [0, 0, 1.0], atol=1e-6)  # back material, n flipped


@pytest.mark.parametrize("mode", lm.MODES)
def test_unlit_objects_take_their_colour(mode):
    scene = lm.load_scene("seed-example-2", slices=24, stacks=24)
    img = lm.render(scene, mode)
    np.testing.assert_allclose(img[250, 250], [0.9, 0.9, 0.9], atol=1e-6)  # the marker, in front


@pytest.mark.parametrize("mode", lm.MODES)
def test_a_black_specular_with_shininess_0_beside_a_shiny_object_stays_finite(mode):
    # the default material (specular 0, shininess 0) gathered beside a shiny one: 0⁰ must
    # not become NaN (NaN · 0 is NaN)
    scene = lm.load_scene({
        "camera": {"width": 48, "height": 48},
        "lights": [{"position": [0.0, 0.0, 1.0, 0.0]}],
        "objects": [{"shape": "sphere", "radius": 0.5, "transform": [{"translate": [-0.6, 0, -3]}],
                     "material": {"specular": [1, 1, 1], "shininess": 30.0}},
                    {"shape": "sphere", "radius": 0.5, "transform": [{"translate": [0.6, 0, -3]}]}]})
    img = lm.render(scene, mode)
    assert np.isfinite(img).all()
    assert img[24, 36].max() > 0 and img[24, 12].max() > 0
