"""reference.decompose: the model error as parts that add up (docs/tiers.md, "Where the model
error comes from"), and the glpath / glspot / glterms switches it renders with.

The rules:

- the parts sum to the total per pixel;
- the machinery step (GL's equations through the physical tier's first hits, emitters and
  next-event estimation) is the exact tier to float32 rounding;
- the last step is the physical tier (same expectation: z-test), with the GL material and
  with the fitted one;
- a single convex object lit from the front has no shadow and no interreflection part; a
  diffuse object under point lights with 1/d² attenuation and no ambient light has only a
  shadow part;
- every valid order of the middle effects gives parts whose mean luminance changes add up
  (the Shapley values sum to the total);
- each part's ΔE00 is that of its two neighbouring steps (``with_de2000``, given
  ``compare``'s per-pixel ΔE00); the fitted-materials table is plain data;
- ``glpath``'s switches imitate Mitsuba's integrators: ``visibility = false`` is Mitsuba's
  ``direct`` without the occluders, and ``sample_beyond_split``'s three values are those of
  the three configurations on the same random numbers (``max_depth = 2`` against Mitsuba's
  ``direct`` and unbounded against ``path``: tests/test_physical_plugins.py);
- ``glspot``'s OpenGL attenuation and ``glterms``'s GL terms against numpy.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from compare.metrics import pixel_errors
from compare.regression.ztest import z_test
from localmodel import load_scene
from localmodel._platform import dr, mi
import reference
from reference import decomposition
from reference.decomposition import ORDERABLE, decompose, valid_order


# --------------------------------------------------------------------------------------
# Scenes
# --------------------------------------------------------------------------------------

def scene_of(objects, lights, width=40, ambient=(0.2, 0.2, 0.2), camera=None, **top):
    doc = {"name": "test", "camera": camera or {"eye": [0, 0, 0], "center": [0, 0, -1], "fovy": 40.0,
                                                 "width": width, "height": width},
           "light_model": {"ambient": list(ambient)}, "lights": lights, "objects": objects, **top}
    return load_scene(doc)


def sphere(centre, radius=1.0, **material):
    m = {"ambient": [0.3, 0.3, 0.3], "diffuse": [0.6, 0.5, 0.4], "specular": [0.5, 0.5, 0.5], "shininess": 30.0}
    return {"shape": "sphere", "radius": radius, "slices": 48, "stacks": 48,
            "transform": [{"translate": list(centre)}], "material": m | material}


def convex_front():
    """One glossy sphere, a point light between it and the eye (GL's default attenuation),
    ambient light."""
    return scene_of([sphere([0, 0, -5])],
                    [{"position": [0.6, 0.8, -2.0, 1.0], "diffuse": [0.9, 0.8, 0.7], "specular": [1, 1, 1],
                      "ambient": [0.2, 0.2, 0.2]}])


def diffuse_shadowed():
    """A diffuse floor (a flat cube) under two point lights with 1/d² attenuation, no
    ambient light, and a black sphere between the lights and the floor: shadows, nothing
    else (the sphere reflects nothing, the floor is convex)."""
    floor = {"shape": "cube", "size": 1.0, "transform": [{"translate": [0, -1, -6]}, {"scale": [5.0, 0.2, 5.0]}],
             "material": {"ambient": [0, 0, 0], "diffuse": [0.7, 0.6, 0.5], "specular": [0, 0, 0]}}
    black = sphere([0.0, -0.2, -5.6], 0.4, ambient=[0, 0, 0], diffuse=[0, 0, 0], specular=[0, 0, 0])
    lights = [{"position": [0.3, 2.0, -5.6, 1.0], "diffuse": [2.0, 2.0, 1.8], "attenuation": [0.0, 0.0, 1.0]},
              {"position": [-1.5, 1.5, -4.5, 1.0], "diffuse": [1.0, 1.2, 1.4], "attenuation": [0.0, 0.0, 1.0]}]
    camera = {"eye": [0, 1.0, 0], "center": [0, -1.0, -6], "fovy": 40.0, "width": 40, "height": 40}
    return scene_of([floor, black], lights, ambient=(0, 0, 0), camera=camera, options={"normalize": True})


def two_spheres():
    """Two glossy spheres side by side: light reflects between them."""
    return scene_of([sphere([-0.9, 0, -5], 0.8), sphere([0.9, 0, -5], 0.8, diffuse=[0.3, 0.6, 0.8])],
                    [{"position": [0.0, 2.0, -3.5, 1.0], "diffuse": [1, 1, 1], "specular": [1, 1, 1]}], width=32)


def gl_zoo():
    """What the machinery step must reproduce: a spot with GL attenuation, a directional
    spot (Mesa applies its constant factor), a light with a specular colour of its own,
    Phong's R·E with a local viewer, two-sided lighting."""
    lights = [{"position": [1.0, 1.0, -3.0, 1.0], "spot_direction": [-0.4, -0.4, -1.0], "spot_cutoff": 30.0,
               "spot_exponent": 3.0, "diffuse": [0.9, 0.7, 0.6], "specular": [0.3, 0.9, 0.2],
               "attenuation": [0.5, 0.2, 0.05], "ambient": [0.1, 0.1, 0.1]},
              {"position": [-1.0, 0.5, 1.0, 0.0], "spot_direction": [1.0, -1.0, -0.3], "spot_cutoff": 60.0,
               "spot_exponent": 2.0, "diffuse": [0.5, 0.5, 0.6], "specular": [1, 1, 1]},
              {"position": [0.0, -1.0, -4.0, 1.0], "diffuse": [0.0, 0.0, 0.0], "specular": [0.8, 0.8, 0.8]}]
    objs = [sphere([0.0, 0.0, -5.0], 1.0, shininess=12.0, emission=[0.05, 0.0, 0.02])]
    return load_scene({"name": "zoo", "camera": {"fovy": 40.0, "width": 40, "height": 40},
                       "light_model": {"ambient": [0.1, 0.1, 0.1], "local_viewer": True, "two_side": True},
                       "options": {"specular": "phong"}, "lights": lights, "objects": objs})


def part(d, name):
    return next(p for p in d.parts if p["part"] == name)


# --------------------------------------------------------------------------------------
# The chain
# --------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def convex():
    return decompose(convex_front(), stderr=0.003, seed=3, fit_materials=False, progress=False)


def test_parts_add_up_to_the_total(convex):
    d = convex
    total = d.step_images[-1] - d.step_images[0]
    parts = np.sum(d.part_images, axis=0)
    assert len(d.part_images) == len(d.order) == len(d.step_images) - 1
    scale = np.maximum(np.abs(d.step_images).max(axis=0), 1.0)
    assert np.all(np.abs(parts - total) <= 2.0 ** -23 * scale)
    assert np.abs(total).max() > 0.1
    shares = [p["share"] for p in d.parts]
    assert sum(shares) == pytest.approx(1.0)


def test_convex_object_lit_from_the_front_has_no_shadows_and_no_interreflection(convex):
    d = convex
    assert part(d, "shadows")["within_noise"] and part(d, "interreflection")["within_noise"]
    assert "convex" in part(d, "shadows")["sentence"] and "convex" in part(d, "interreflection")["sentence"]
    # Their noise is that of the per-path differences (zero: the paths escape), not the
    # sum of the neighbouring steps' noises.
    assert part(d, "shadows")["rmse_noise"] < 0.1 * part(d, "ambient")["rmse_noise"]
    # ... but the model does change: the lobe, the falloff and the ambient light.
    for name in ("lobe", "falloff", "ambient"):
        assert not part(d, name)["within_noise"], part(d, name)
    assert part(d, "machinery")["within_noise"]
    assert d.total["rmse"] > 10 * d.total["rmse_noise"]


def test_diffuse_object_under_point_lights_without_ambient_has_only_shadows():
    d = decompose(diffuse_shadowed(), stderr=0.003, seed=5, fit_materials=False, progress=False)
    shadows = part(d, "shadows")
    assert not shadows["within_noise"] and shadows["mean_luminance_change"] < 0, shadows
    assert shadows["share"] > 0.999
    for p in d.parts:
        if p["part"] != "shadows":
            assert p["within_noise"], p
    assert "no ambient light" in part(d, "ambient")["sentence"]
    assert "1/d²" in part(d, "falloff")["sentence"]


@pytest.mark.parametrize("make", [convex_front, gl_zoo, diffuse_shadowed], ids=["sphere", "zoo", "floor"])
def test_machinery_step_is_the_exact_tier_to_float32_rounding(make):
    """GL's diffuse and specular terms through glterms, glspot's GL attenuation, the
    directional spot factor and Mitsuba's first hits against the exact tier's float64
    evaluation of the same equations (localmodel's lighting function), unclamped."""
    d = decompose(make(), spp=2, order=None, fit_materials=False, orders=False, progress=False)
    exact_unclamped, machinery = d.step_images[1], d.step_images[2]
    m = d.mask
    assert m.sum() > 100
    assert np.abs(exact_unclamped[m]).max() > 0.1
    err = np.abs(machinery - exact_unclamped)[m]
    assert err.max() <= 2.0 ** -16 * max(1.0, float(np.abs(exact_unclamped[m]).max())), err.max()
    assert part(d, "machinery")["within_noise"]


def test_last_step_is_the_physical_tier():
    scene = two_spheres()
    d = decompose(scene, spp=96, seed=11, fit_materials=False, orders=False, progress=False)
    ref = reference.render(scene, tier="physical", spp=96, seed=12, cache=False, progress=False)
    assert ref.integrator == "path"
    assert part(d, "interreflection")["rmse"] > 3 * part(d, "interreflection")["rmse_noise"]
    r = z_test(d.step_images[-1], ref.image, ref.variance, d.step_variances[-1], mask=d.mask)
    assert r.passed, r.summary_lines()


def test_fitted_material_adds_the_microfacet_step_and_ends_at_the_fitted_tier():
    scene = convex_front()
    d = decompose(scene, spp=64, seed=2, material="fitted", fit_materials=True, orders=False, progress=False)
    assert d.order[-1] == "microfacet" and d.material == "fitted"
    micro = part(d, "microfacet")
    assert not micro["within_noise"]
    # Paired paths (the same random numbers, turned into directions by two BSDFs): the
    # part's noise is that of the per-path difference, no more than the two steps' together.
    assert micro["rmse_noise"] <= math.sqrt(np.mean((d.step_variances[-1] + d.step_variances[-2])[d.mask]))
    ref = reference.render(scene, tier="physical", spp=64, seed=9, material="fitted", cache=False, progress=False)
    r = z_test(d.step_images[-1], ref.image, ref.variance, d.step_variances[-1], mask=d.mask)
    assert r.passed, r.summary_lines()
    m = d.materials[0]
    assert m["lobe"] == "blinn" and set(m["fits"]) == {"ggx", "beckmann"}
    assert m["alpha_closed_form"] == pytest.approx(math.sqrt(2 / 32))
    rows = json.loads(json.dumps(d.to_dict()["materials"]))
    assert rows == d.materials.to_dict() and len(rows) == len(d.materials) == 1
    for f in rows[0]["fits"].values():
        assert {"alpha", "residual_lobe", "residual_lobe_closed_form", "residual", "residual_closed_form"} <= set(f)
        assert 0 < f["residual_lobe"] <= f["residual_lobe_closed_form"] + 1e-9    # the fit beats its start


def test_materials_table_of_a_scene_without_specular_has_no_fits():
    table = decomposition.materials_table(diffuse_shadowed())
    assert [r["object"] for r in table] == [0, 1]
    assert all(r["lobe"] is None and r["fits"] == {} for r in table)
    assert table.to_dict()[0]["shininess"] == 0.0 and table.to_dict()[0]["shape"] == "cube"


def test_de2000_of_each_part_is_between_its_neighbouring_steps(convex):
    def de2000(x, r, m):
        return pixel_errors(x, r, "de2000", m)

    d = convex.with_de2000(de2000)
    assert all(p["de2000_mean"] is None for p in convex.parts)        # a copy: the original unchanged
    m = d.mask
    for k, p in enumerate(d.parts):
        want = np.mean(de2000(d.step_images[k + 1], d.step_images[k], m)[m])
        assert p["de2000_mean"] == pytest.approx(want, rel=1e-12)
    assert d.total["de2000_mean"] == pytest.approx(np.mean(de2000(d.step_images[-1], d.step_images[0], m)[m]))
    assert part(d, "falloff")["de2000_mean"] > 1.0 > part(d, "shadows")["de2000_mean"]
    json.dumps(d.to_dict())


def test_orders_and_their_shapley_values(convex):
    d = convex
    orders = decomposition._orders()
    assert len(orders) == 12 and all(o.index("lobe") < o.index("ambient") for o in orders)
    fixed = sum(p["mean_luminance_change"] for p in d.parts if p["part"] not in ORDERABLE)
    shapley = sum(p["orders"]["shapley_mean_luminance_change"] for p in d.parts if p["part"] in ORDERABLE)
    assert fixed + shapley == pytest.approx(d.total["mean_luminance_change"], rel=1e-9, abs=1e-12)
    for p in d.parts:
        if p["part"] in ORDERABLE:
            lo, hi = p["orders"]["rmse"]
            assert lo <= p["rmse"] * (1 + 1e-12) and p["rmse"] <= hi * (1 + 1e-12)
    # The light's falloff scales what the lobe changes: its part depends on the order.
    lo, hi = part(d, "lobe")["orders"]["rmse"]
    assert hi > 1.05 * lo


def test_order_rules():
    assert valid_order(decomposition.DEFAULT_ORDER) == decomposition.DEFAULT_ORDER
    ok = ("clamp", "machinery", "falloff", "shadows", "lobe", "ambient", "interreflection")
    assert valid_order(ok) == ok
    for bad, word in ((("machinery", "clamp") + decomposition.DEFAULT_ORDER[2:], "start"),
                      (("clamp", "machinery", "ambient", "lobe", "falloff", "shadows", "interreflection"), "lobe"),
                      (("clamp", "machinery", "lobe", "falloff", "interreflection", "ambient", "shadows"),
                       "interreflection"),
                      (decomposition.DEFAULT_ORDER[:-1], "once")):
        with pytest.raises(ValueError, match=word):
            valid_order(bad)
    with pytest.raises(ValueError, match="once"):
        valid_order(decomposition.DEFAULT_ORDER + ("microfacet",))          # not with material "gl"


def test_to_dict_is_plain_data(convex):
    data = convex.to_dict()
    json.dumps(data)
    me = data["model_error"]
    assert [p["part"] for p in me["parts"]] == list(convex.order) == me["order"]
    for p in me["parts"]:
        assert {"part", "rmse", "rmse_noise", "de2000_mean", "mean_luminance_change", "share", "within_noise",
                "sentence"} <= set(p)
        assert p["de2000_mean"] is None
    assert {"rmse", "rmse_noise", "mean_luminance_change"} <= set(me["total"])
    assert data["materials"] == []


# --------------------------------------------------------------------------------------
# glpath's switches against Mitsuba's integrators
# --------------------------------------------------------------------------------------

def occluded_scene(integrator, for_glpath, occluder=True, wall=False, width=24):
    """A glossy floor under a point light and a small emissive panel, in a uniform
    environment, with a box above it, out of the camera's view, that shadows the floor
    from the light, the panel and part of the sky; with ``wall``, a lit diffuse wall
    behind, which the floor sees (light reflected at the paths' second vertex)."""
    w = 0.0 if for_glpath else 1.0
    T = mi.ScalarTransform4f
    d = {
        "type": "scene", "integrator": integrator,
        "sensor": {"type": "perspective", "fov": 35.0,
                   "to_world": T().look_at(origin=[0, 1.0, 3.0], target=[0, 0, 0], up=[0, 1, 0]),
                   "film": {"type": "hdrfilm", "width": width, "height": width, "pixel_format": "rgb",
                            "rfilter": {"type": "box"}},
                   "sampler": {"type": "independent"}},
        "floor": {"type": "rectangle", "to_world": T().rotate([1, 0, 0], -90) @ T().scale(2.0),
                  "bsdf": {"type": "glphong", "diffuse": [0.5, 0.4, 0.3], "specular": 0.3, "shininess": 15.0}},
        "panel": {"type": "rectangle", "to_world": T().translate([0.8, 1.6, -0.8]) @ T().rotate([1, 0, 0], 90)
                  @ T().scale(0.25),
                  "bsdf": {"type": "diffuse"},
                  "emitter": {"type": "area", "radiance": {"type": "rgb", "value": [4.0, 3.0, 2.0]}}},
        "point": {"type": "point", "position": [-0.3, 2.2, -0.2], "intensity": {"type": "rgb", "value": 4.0},
                  "sampling_weight": w},
        "sky": {"type": "constant", "radiance": {"type": "rgb", "value": [0.2, 0.25, 0.3]}, "sampling_weight": 0.0},
    }
    if wall:
        d["wall"] = {"type": "rectangle", "to_world": T().translate([0.0, 1.0, -1.5]) @ T().scale([2.0, 1.0, 1.0]),
                     "bsdf": {"type": "diffuse", "reflectance": {"type": "rgb", "value": [0.8, 0.7, 0.6]}}}
    if occluder:
        d["box"] = {"type": "cube", "to_world": T().translate([0.0, 1.3, -0.4]) @ T().scale([0.9, 0.05, 0.9]),
                    "bsdf": {"type": "diffuse"}}
    return mi.load_dict(d)


def repeated(scene, spp, k):
    imgs = np.stack([np.array(mi.render(scene, spp=spp, seed=s), dtype=np.float64) for s in range(k)])
    return imgs.mean(axis=0), imgs.var(axis=0, ddof=1) / k


def test_glpath_without_visibility_is_direct_lighting_without_the_occluder():
    ours = occluded_scene({"type": "glpath", "max_depth": 2, "visibility": False}, for_glpath=True)
    theirs = occluded_scene({"type": "direct"}, for_glpath=False, occluder=False)
    shadowed = occluded_scene({"type": "glpath", "max_depth": 2}, for_glpath=True)
    # 64 renders each: the variances are estimated from 64 values (Student's t with 63
    # degrees of freedom, near enough to the z-test's normal)
    m_ours, v_ours = repeated(ours, 16, 64)
    m_theirs, v_theirs = repeated(theirs, 16, 64)
    r = z_test(m_ours, m_theirs, v_theirs, v_ours)
    assert r.passed, r.summary_lines()
    # ... and the occluder does shadow the floor when visibility is on (the test can fail).
    m_shadow, v_shadow = repeated(shadowed, 16, 16)
    assert m_shadow.mean() < 0.9 * m_ours.mean()
    assert not z_test(m_shadow, m_theirs, v_theirs, v_shadow).passed


def test_split_path_is_each_configuration_on_the_same_random_numbers():
    scene = occluded_scene({"type": "glpath"}, for_glpath=True, wall=True)
    sensor = scene.sensors()[0]
    n = 24 * 24
    idx = dr.arange(mi.UInt32, n)
    pos = mi.Point2f(mi.Float(idx % 24) + 0.5, mi.Float(idx // 24) + 0.5) / 24.0
    ray, _ = sensor.sample_ray(0.0, 0.5, pos, mi.Point2f(0.5))
    si = scene.ray_intersect(ray, ray_flags=mi.RayFlags.All, coherent=True)
    configs = {"unoccluded": {"max_depth": 2, "visibility": False}, "direct": {"max_depth": 2}, "full": {"max_depth": -1}}

    def one_path(integrator, split=False):
        sampler = mi.load_dict({"type": "independent"})
        sampler.seed(17, n)
        f = integrator.sample_beyond_split if split else integrator.sample_beyond
        return f(scene, sampler, ray, si)

    split = one_path(mi.load_dict({"type": "glpath", "max_depth": -1}), split=True)
    for value, name in zip(split, configs):
        alone = one_path(mi.load_dict({"type": "glpath", **configs[name]}))
        a, b = np.array(value), np.array(alone)
        assert np.abs(a).max() > 0.01, name
        np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-7, err_msg=name)
    # The three differ where the box shadows and where light bounces.
    assert np.abs(np.array(split[0]) - np.array(split[1])).max() > 0.01
    assert np.abs(np.array(split[2]) - np.array(split[1])).max() > 0.01


def test_glpath_visibility_validation():
    with pytest.raises(RuntimeError, match="visibility"):
        mi.load_dict({"type": "glpath", "max_depth": -1, "visibility": False})
    with pytest.raises(ValueError, match="visibility"):
        mi.load_dict({"type": "glpath", "max_depth": 2, "visibility": False}).sample_beyond_split(None, None, None, None)


# --------------------------------------------------------------------------------------
# glspot's GL attenuation and glterms against numpy
# --------------------------------------------------------------------------------------

def test_glspot_opengl_attenuation_and_no_cone():
    k = (0.5, 0.3, 0.2)
    p = np.array([0.2, 1.0, -0.5])
    em = mi.load_dict({"type": "glspot", "position": list(p), "cutoff": 180.0, "exponent": 7.0,
                       "intensity": [2.0, 1.0, 0.5], "attenuation": list(k)})
    rng = np.random.default_rng(4)
    x = rng.normal(size=(200, 3)) * 2.0
    it = dr.zeros(mi.Interaction3f, len(x))
    it.p = mi.Point3f(np.ascontiguousarray(x.T, np.float32))
    _, w = em.sample_direction(it, mi.Point2f(0.5))
    d = np.linalg.norm(p - x, axis=1)
    want = np.array([2.0, 1.0, 0.5])[None, :] / (k[0] + k[1] * d + k[2] * d * d)[:, None]   # spot = 1 everywhere
    np.testing.assert_allclose(np.array(w).T, want, rtol=2e-6)
    with pytest.raises(ValueError, match="attenuation"):
        em.sample_ray(0.0, 0.5, mi.Point2f(0.5), mi.Point2f(0.5))
    for bad in ({"attenuation": [0.0, 0.0, 0.0]}, {"attenuation": [-1.0, 0.0, 1.0]}, {"cutoff": 120.0}):
        with pytest.raises(RuntimeError, match="attenuation|cutoff"):
            mi.load_dict({"type": "glspot", **bad})
    # Without a cone and attenuation: a point light (1/d²); light tracing samples the sphere.
    plain = mi.load_dict({"type": "glspot", "position": list(p), "cutoff": 180.0, "intensity": 1.0})
    _, w = plain.sample_direction(it, mi.Point2f(0.5))
    np.testing.assert_allclose(np.array(w)[0], 1.0 / d ** 2, rtol=2e-6)
    ray, flux = plain.sample_ray(0.0, 0.5, mi.Point2f(0.5), mi.Point2f(0.3, 0.7))
    np.testing.assert_allclose(np.array(flux)[:, 0], 4 * math.pi, rtol=1e-6)


@pytest.mark.parametrize("lobe", ["blinn", "phong"])
@pytest.mark.parametrize("viewer", [None, [0.2, -0.3, 0.9]])
def test_glterms_is_opengls_diffuse_and_specular_terms(lobe, viewer):
    rng = np.random.default_rng(8)
    n = 400
    v = rng.normal(size=(n, 3))
    v[:, 2] = np.abs(v[:, 2])
    wi = v / np.linalg.norm(v, axis=1, keepdims=True)
    wo = rng.normal(size=(n, 3))
    wo /= np.linalg.norm(wo, axis=1, keepdims=True)               # lights on both sides of the surface
    d_m, s_m, s = np.array([0.7, 0.5, 0.2]), np.array([0.3, 0.6, 0.9]), 9.0
    props = {"type": "glterms", "diffuse": list(d_m), "specular": list(s_m), "shininess": s, "lobe": lobe}
    if viewer is not None:
        props["viewer"] = viewer
    b = mi.load_dict(props)
    si = dr.zeros(mi.SurfaceInteraction3f, n)
    si.wi = mi.Vector3f(np.ascontiguousarray(wi.T, np.float32))
    si.sh_frame = mi.Frame3f(mi.Vector3f(0.0, 0.0, 1.0))        # local = world
    got = np.array(b.eval(mi.BSDFContext(), si, mi.Vector3f(np.ascontiguousarray(wo.T, np.float32)))).T
    E = wi if viewer is None else np.broadcast_to(np.asarray(viewer) / np.linalg.norm(viewer), wi.shape)
    nl = wo[:, 2]
    if lobe == "blinn":
        h = wo + E
        c = h[:, 2] / np.linalg.norm(h, axis=1)
    else:
        R = 2 * nl[:, None] * np.array([0, 0, 1.0]) - wo
        c = np.einsum("ij,ij->i", R, E)
    want = (d_m[None] * np.maximum(nl, 0)[:, None] + (nl > 0)[:, None] * s_m[None] * np.maximum(c, 0)[:, None] ** s) / math.pi
    np.testing.assert_allclose(got, want, rtol=1e-4, atol=1e-6)
