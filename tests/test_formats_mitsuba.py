"""Mitsuba 3 XML scenes (docs/format-mitsuba.md): read by Mitsuba's parser, turned into GL by
the rules of the mapping table, rendered in the physical tier as the file itself.

The scenes are small XML files written here, their mesh generated (tests/meshes.py). The
oracles are Mitsuba itself (its sensor's rays, its emitters and BSDFs evaluated directly,
``mi.render(mi.load_file(xml))``, a shadow-ray pass with ``ray_test``) and closed forms
written here, never the reader's own arithmetic.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest

import localmodel
import reference
from localmodel import SceneError
from localmodel._platform import dr, mi
from reference import scene_file
from reference.physical import render_physical

from meshes import icosphere, write_ply

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)

KEY, FILL = (1.5, 3.0, 2.0), (-2.5, 1.5, 1.0)
"""The two point lights of the lights scene (world space)."""

LIGHTS = """<scene version="3.0.0">
  <default name="spp" value="64"/>
  <default name="lx" value="1.5"/>
  <integrator type="direct"/>
  <sensor type="perspective">
    <float name="fov" value="40"/>
    <transform name="to_world"><lookat origin="0.3, 1.8, 4.2" target="0, -0.1, 0" up="0, 1, 0"/></transform>
    <sampler type="independent"><integer name="sample_count" value="$spp"/></sampler>
    <film type="hdrfilm"><integer name="width" value="64"/><integer name="height" value="48"/>
      <rfilter type="box"/></film>
  </sensor>
  <shape type="ply" id="blob"><string name="filename" value="blob.ply"/>
    <transform name="to_world"><translate y="0.1"/></transform>
    <bsdf type="diffuse"><rgb name="reflectance" value="0.7, 0.5, 0.3"/></bsdf></shape>
  <shape type="rectangle" id="floor">
    <transform name="to_world"><scale value="2.5"/><rotate x="1" angle="-90"/><translate y="-0.7"/></transform>
    <bsdf type="diffuse"><rgb name="reflectance" value="0.4, 0.6, 0.5"/></bsdf></shape>
  <emitter type="point" id="key"><point name="position" x="$lx" y="3" z="2"/><rgb name="intensity" value="8, 7, 6"/></emitter>
  <emitter type="point" id="fill"><point name="position" x="-2.5" y="1.5" z="1"/><rgb name="intensity" value="2, 2.5, 3"/></emitter>
</scene>
"""
"""A diffuse mesh (an icosphere with its vertex normals) on a diffuse floor, two point
lights, Mitsuba's ``direct`` integrator, a box pixel filter."""

BOX = """<scene version="3.0.0">
  <integrator type="path"><integer name="max_depth" value="5"/></integrator>
  <sensor type="perspective">
    <float name="fov" value="42"/>
    <transform name="to_world"><lookat origin="0, 0, 3.6" target="0, 0, 0" up="0, 1, 0"/></transform>
    <film type="hdrfilm"><integer name="width" value="40"/><integer name="height" value="40"/>
      <rfilter type="box"/></film>
  </sensor>
  <bsdf type="diffuse" id="white"><rgb name="reflectance" value="0.7, 0.7, 0.7"/></bsdf>
  <bsdf type="diffuse" id="red"><rgb name="reflectance" value="0.65, 0.08, 0.06"/></bsdf>
  <bsdf type="diffuse" id="green"><rgb name="reflectance" value="0.12, 0.55, 0.1"/></bsdf>
  <shape type="rectangle" id="floor"><transform name="to_world"><rotate x="1" angle="-90"/><translate y="-1"/></transform><ref id="white"/></shape>
  <shape type="rectangle" id="ceiling"><transform name="to_world"><rotate x="1" angle="90"/><translate y="1"/></transform><ref id="white"/></shape>
  <shape type="rectangle" id="back"><transform name="to_world"><translate z="-1"/></transform><ref id="white"/></shape>
  <shape type="rectangle" id="left"><transform name="to_world"><rotate y="1" angle="90"/><translate x="-1"/></transform><ref id="red"/></shape>
  <shape type="rectangle" id="right"><transform name="to_world"><rotate y="1" angle="-90"/><translate x="1"/></transform><ref id="green"/></shape>
  <shape type="rectangle" id="lamp">
    <transform name="to_world"><scale value="0.25"/><rotate x="1" angle="90"/><translate y="0.99"/></transform>
    <bsdf type="diffuse"><rgb name="reflectance" value="0"/></bsdf>
    <emitter type="area"><rgb name="radiance" value="12, 11, 9"/></emitter></shape>
  <shape type="sphere" id="ball"><point name="center" x="0.35" y="-0.6" z="0.1"/><float name="radius" value="0.4"/><ref id="white"/></shape>
  <shape type="cube" id="block"><transform name="to_world"><scale value="0.3"/><rotate y="1" angle="25"/>
    <translate x="-0.4" y="-0.7" z="-0.35"/></transform><ref id="white"/></shape>
</scene>
"""
"""A box with coloured walls, an area light under its ceiling, a sphere and a cube,
Mitsuba's ``path`` integrator (max_depth 5), a box pixel filter."""

CBOX = """<scene version="3.0.0">
  <default name="spp" value="64"/>
  <default name="res" value="256"/>
  <default name="max_depth" value="8"/>
  <integrator type="path"><integer name="max_depth" value="$max_depth"/></integrator>
  <sensor type="perspective">
    <string name="fov_axis" value="smaller"/>
    <float name="fov" value="39.3077"/>
    <float name="near_clip" value="0.001"/>
    <float name="far_clip" value="100"/>
    <transform name="to_world"><lookat origin="0, 0, 3.9" target="0, 0, 0" up="0, 1, 0"/></transform>
    <sampler type="independent"><integer name="sample_count" value="$spp"/></sampler>
    <film type="hdrfilm"><integer name="width" value="$res"/><integer name="height" value="$res"/>
      <rfilter type="gaussian"/></film>
  </sensor>
  <bsdf type="diffuse" id="white"><rgb name="reflectance" value="0.885809, 0.698859, 0.666422"/></bsdf>
  <bsdf type="diffuse" id="green"><rgb name="reflectance" value="0.105421, 0.37798, 0.076425"/></bsdf>
  <bsdf type="diffuse" id="red"><rgb name="reflectance" value="0.570068, 0.0430135, 0.0443706"/></bsdf>
  <shape type="rectangle" id="light">
    <transform name="to_world"><rotate x="1" angle="90"/><scale x="0.23" y="0.19" z="0.19"/><translate y="0.99" z="0.01"/></transform>
    <ref id="white"/>
    <emitter type="area"><rgb name="radiance" value="18.387, 13.9873, 6.75357"/></emitter>
  </shape>
  <shape type="rectangle" id="floor"><transform name="to_world"><rotate x="1" angle="-90"/><translate y="-1"/></transform><ref id="white"/></shape>
  <shape type="rectangle" id="ceiling"><transform name="to_world"><rotate x="1" angle="90"/><translate y="1"/></transform><ref id="white"/></shape>
  <shape type="rectangle" id="back"><transform name="to_world"><translate z="-1"/></transform><ref id="white"/></shape>
  <shape type="rectangle" id="green-wall"><transform name="to_world"><rotate y="1" angle="-90"/><translate x="1"/></transform><ref id="green"/></shape>
  <shape type="rectangle" id="red-wall"><transform name="to_world"><rotate y="1" angle="90"/><translate x="-1"/></transform><ref id="red"/></shape>
  <shape type="cube" id="small-box">
    <transform name="to_world"><scale value="0.3"/><rotate y="1" angle="-17"/><translate x="0.335" y="-0.7" z="0.38"/></transform>
    <ref id="white"/></shape>
  <shape type="cube" id="large-box">
    <transform name="to_world"><scale x="0.3" y="0.61" z="0.3"/><rotate y="1" angle="18.25"/><translate x="-0.33" y="-0.4" z="-0.28"/></transform>
    <ref id="white"/></shape>
</scene>
"""
"""The classic Cornell box as Mitsuba 3's own example scene (``mi.cornell_box()``) builds it,
written as a user's XML file: five walls and an area light as rectangles, two boxes as
cubes, three diffuse BSDFs, the ``path`` integrator (max_depth 8), a perspective sensor
with ``fov_axis`` smaller, the default Gaussian pixel filter, the film size a ``<default>``."""


def write(folder, name: str, text: str) -> str:
    path = os.path.join(str(folder), name)
    with open(path, "w", encoding="utf-8") as f:
        f.write(textwrap.dedent(text))
    return path


@pytest.fixture(scope="module")
def lights_xml(tmp_path_factory) -> str:
    folder = tmp_path_factory.mktemp("lights")
    P, F = icosphere(3, 0.8)
    write_ply(folder / "blob.ply", P, F, P / np.linalg.norm(P, axis=1, keepdims=True))
    return write(folder, "lights.xml", LIGHTS)


@pytest.fixture(scope="module")
def box_xml(tmp_path_factory) -> str:
    return write(tmp_path_factory.mktemp("box"), "box.xml", BOX)


def scene_with(tmp_path, body: str, sensor: str | None = None, name: str = "s.xml") -> str:
    """A file with a 32×24 perspective sensor (or ``sensor``) and ``body``."""
    sensor = sensor or """<sensor type="perspective"><float name="fov" value="45"/>
        <transform name="to_world"><lookat origin="0, 0, 4" target="0, 0, 0" up="0, 1, 0"/></transform>
        <film type="hdrfilm"><integer name="width" value="32"/><integer name="height" value="24"/></film></sensor>"""
    return write(tmp_path, name, f'<scene version="3.0.0">\n{sensor}\n{body}\n</scene>\n')


def rows(scene, kind: str) -> list[dict]:
    return [dict(r) for r in scene.origin.mapping if r["element"].startswith(kind)]


def interior(objects: np.ndarray) -> np.ndarray:
    """Pixels whose 3×3 neighbourhood shows one object: away from silhouettes and edges,
    where a pixel filter averages two surfaces."""
    same = objects >= 0
    for dy in (-1, 0, 1):
        for dx in (-1, 0, 1):
            same &= np.roll(np.roll(objects, dy, 0), dx, 1) == objects
    same[[0, -1], :] = same[:, [0, -1]] = False
    return same


def mitsuba_renders(xml: str, renders: int, spp: int) -> tuple[np.ndarray, np.ndarray]:
    """Mean and variance of the mean over ``renders`` independent ``mi.render`` of the file."""
    scene = mi.load_file(xml)
    imgs = np.stack([np.array(mi.render(scene, seed=17 + k, spp=spp), dtype=np.float64)[..., :3]
                     for k in range(renders)])
    return imgs.mean(axis=0), imgs.var(axis=0, ddof=1) / renders


def pixel_centre_rays(mscene):
    """Mitsuba's own camera rays through every pixel centre (world space), row by row."""
    film = mscene.sensors()[0].film()
    W, H = (int(x) for x in film.size())
    y, x = np.mgrid[0:H, 0:W]
    pos = mi.Point2f(mi.Float(((x + 0.5) / W).ravel()), mi.Float(((y + 0.5) / H).ravel()))
    ray, _ = mscene.sensors()[0].sample_ray(0.0, 0.0, pos, mi.Point2f(0.5, 0.5))
    return ray, W, H


def cast_shadows(xml: str, lights) -> tuple[np.ndarray, np.ndarray]:
    """A shadow-ray pass of this test's own, in the file's Mitsuba scene: per pixel centre,
    whether some light is occluded (``ray_test`` towards it), and whether it is occluded
    while the surface faces it (a cast shadow, not the surface turned away)."""
    mscene = mi.load_file(xml)
    ray, W, H = pixel_centre_rays(mscene)
    si = mscene.ray_intersect(ray)
    occluded = np.zeros(W * H, bool)
    cast = np.zeros(W * H, bool)
    for p in lights:
        blocked = np.array(mscene.ray_test(si.spawn_ray_to(mi.Point3f(*p))) & si.is_valid())
        facing = np.array(dr.dot(si.sh_frame.n, mi.Point3f(*p) - si.p) > 0)
        occluded |= blocked
        cast |= blocked & facing
    return occluded.reshape(H, W), cast.reshape(H, W)


# ---- Reading the file ------------------------------------------------------------------------

def test_reading_a_scene_imports_no_renderer_until_an_xml_file_is_read():
    code = ("import sys, localmodel, localmodel.scene.mitsuba; localmodel.load_scene('seed-example-1'); "
            "print('mitsuba' in sys.modules, 'drjit' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT,
                         env={**os.environ, "PYTHONPATH": ROOT}, timeout=120)
    assert out.stdout.split() == ["False", "False"], out.stderr


def test_every_shape_of_the_file_stays_an_object_of_its_own(box_xml):
    """Mitsuba ≥ 3.7 merges meshes with equal BSDFs when it loads a file; the reader keeps
    them apart (the five walls share two BSDFs)."""
    scene = localmodel.load_scene(box_xml)
    assert [o.shape for o in scene.objects].count("rectangle") == 6 and len(scene.objects) == 8
    assert scene.origin.format == "mitsuba" and scene.origin.physical["mitsuba"] == box_xml


def test_the_mapping_table_has_a_row_for_every_emitter_bsdf_shape_and_the_sensor(box_xml, lights_xml):
    scene = localmodel.load_scene(box_xml)
    kinds = [r["element"].split(" ")[0] for r in scene.origin.mapping]
    assert kinds.count("shape") == 8 and kinds.count("emitter") == 1 and kinds.count("sensor") == 1
    assert {r["element"] for r in rows(scene, "bsdf")} >= {"bsdf 'white' (diffuse, line 9)",
                                                           "bsdf 'red' (diffuse, line 10)"}
    for r in scene.origin.mapping:
        assert set(r) == {"element", "gl", "rule", "exact"} and all(isinstance(r[k], str) for k in ("gl", "rule"))
    assert len(rows(localmodel.load_scene(lights_xml), "emitter")) == 2


# ---- The sensor ----------------------------------------------------------------------------------

@pytest.mark.parametrize("fov_axis, size, lookat", [
    ("x", (40, 30), "0.5, 1, 4 | 0, 0, 0 | 0, 1, 0"),
    ("y", (30, 40), "-2, 0.5, 1 | 0.2, 0, -0.3 | 0, 1, 0"),
    ("diagonal", (48, 20), "0, 3, 0.01 | 0, 0, 0 | 0, 0, -1"),
    ("smaller", (20, 36), "1, 1, 1 | 0, 0, 0 | 1, 1, 0"),
])
def test_perspective_sensor_becomes_lookat_and_perspective_whose_rays_are_mitsubas(tmp_path, fov_axis, size,
                                                                                  lookat):
    """The rule's oracle is Mitsuba's own sensor: GL's ray through each pixel centre
    (gluLookAt + gluPerspective, eye space, mapped to the world by the inverse view)
    points where Mitsuba's camera ray through that pixel centre points."""
    origin, target, up = lookat.split(" | ")
    sensor = f"""<sensor type="perspective"><float name="fov" value="37"/><string name="fov_axis" value="{fov_axis}"/>
        <float name="near_clip" value="0.05"/><float name="far_clip" value="80"/>
        <transform name="to_world"><lookat origin="{origin}" target="{target}" up="{up}"/></transform>
        <film type="hdrfilm"><integer name="width" value="{size[0]}"/><integer name="height" value="{size[1]}"/></film></sensor>"""
    xml = scene_with(tmp_path, '<shape type="sphere"/>', sensor)
    scene = localmodel.load_scene(xml)
    cam = scene.camera
    assert (cam.width, cam.height, cam.near, cam.far) == (size[0], size[1], pytest.approx(0.05), 80.0)
    from localmodel.visibility import pixel_rays
    _o, d, _t = pixel_rays(cam, 1)
    d = np.stack(np.broadcast_arrays(*(np.array(d[k], dtype=np.float64) for k in range(3))), axis=1)
    d = d @ np.linalg.inv(cam.view)[:3, :3].T
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    ray, W, H = pixel_centre_rays(mi.load_file(xml))
    want = np.stack([np.array(ray.d[k], dtype=np.float64) for k in range(3)], axis=1)
    np.testing.assert_allclose(d, want, atol=2e-6)
    eye = np.array([float(x) for x in origin.split(",")])
    np.testing.assert_allclose(cam.eye, eye, atol=1e-6)


@pytest.mark.parametrize("sensor, said", [
    ('<sensor type="orthographic"><film type="hdrfilm"/></sensor>', "sensor plugin 'orthographic'"),
    ('<sensor type="perspective"><transform name="to_world"><scale x="-1"/></transform><film type="hdrfilm"/></sensor>',
     "mirrors the image"),
    ('<sensor type="perspective"><float name="principal_point_offset_x" value="0.1"/><film type="hdrfilm"/></sensor>',
     "principal point offset"),
])
def test_sensors_gl_cannot_express_are_refused_in_one_line(tmp_path, sensor, said):
    xml = scene_with(tmp_path, '<shape type="sphere"/>', sensor)
    with pytest.raises(SceneError) as e:
        localmodel.load_scene(xml)
    assert said in str(e.value) and "\n" not in str(e.value) and "line 2" in str(e.value)


# ---- Point lights, diffuse, radiometry: Phong against the physical tier -----------------------------

def test_point_lights_become_positional_lights_of_I_over_pi_and_diffuse_becomes_kd(lights_xml):
    scene = localmodel.load_scene(lights_xml)
    key, fill = scene.lights
    np.testing.assert_allclose(key.position, [*KEY, 1.0])
    np.testing.assert_allclose(key.diffuse[:3], np.array([8, 7, 6]) / math.pi, rtol=1e-6)
    np.testing.assert_allclose(fill.specular[:3], np.array([2, 2.5, 3]) / math.pi, rtol=1e-6)
    assert key.attenuation == fill.attenuation == (0.0, 0.0, 1.0) and key.frame == "world"
    assert key.ambient[:3] == (0.0, 0.0, 0.0) and scene.light_model.ambient[:3] == (0.0, 0.0, 0.0)
    blob, floor = scene.objects
    np.testing.assert_allclose(blob.material.diffuse[:3], [0.7, 0.5, 0.3], rtol=1e-6)
    assert blob.material.specular[:3] == (0.0, 0.0, 0.0) and blob.shape == "mesh" and blob.surface == "mesh"
    assert all(r["exact"] for r in rows(scene, "emitter") + rows(scene, "bsdf"))


def test_phong_at_the_meshs_own_tessellation_is_the_physical_tier_wherever_no_shadow_falls(lights_xml):
    """GL's Ld = I/π with Kd = ρ: on a diffuse mesh under two point lights with ``direct``,
    Phong (per-pixel normals interpolated on the mesh's own triangles) is the light
    transport except where a light is occluded. The occluded pixels come from a
    shadow-ray pass of this test's own (:func:`cast_shadows`), named below; on the rest
    Phong equals the physical tier within its standard error (here the float32 floor:
    ``glpath`` is deterministic for delta lights under ``direct``)."""
    scene = localmodel.load_scene(lights_xml)
    phys = reference.render(scene, "physical", spp=16)
    phong = np.asarray(localmodel.render(scene, mode="phong"), dtype=np.float64)[..., :3]
    occluded, cast = cast_shadows(lights_xml, (KEY, FILL))
    covered = phys.objects >= 0
    lit = covered & ~occluded
    assert lit.sum() > 800 and (covered & cast).sum() > 100       # both sets are large enough to mean something
    z = np.abs(phong - phys.image)[lit] / np.sqrt(phys.variance[lit])
    assert float(z.max()) < 4.0, f"largest |z| {z.max():.3g} off the shadows"
    assert float(np.abs(phong - phys.image)[lit].max()) < 1e-5
    # The named shadowed pixels: where a light the surface faces is occluded, the physical
    # tier is darker than Phong (GL has no shadows) by more than its noise.
    shadow = covered & cast
    darker = (phong - phys.image)[shadow].max(axis=1) > 4.0 * np.sqrt(phys.variance[shadow]).max(axis=1)
    assert darker.mean() > 0.99, f"{(~darker).sum()} of {shadow.sum()} shadowed pixels are not darker"


# ---- The physical tier is the file as Mitsuba renders it ---------------------------------------------

@pytest.mark.parametrize("which, estimator, samples, spp", [("lights", "glpath", 4, 2), ("box", "integrator", 2, 48)])
def test_the_physical_tier_equals_mi_render_of_the_file_within_noise(lights_xml, box_xml, which, estimator,
                                                                    samples, spp):
    """The physical reference against ``mi.render(mi.load_file(xml))`` (16 renders, their
    spread the variance), a z-test per pixel and channel: with the variance estimated from
    16 renders, z follows Student's t with 15 degrees of freedom where the tier's own
    variance is small (E z² = 15/13 ≈ 1.15). Mitsuba averages each pixel
    with the file's box filter (uniform positions over the pixel); the tier averages
    k×k stratified rays (GL's strata, box filtered): the same pixel integral, up to the
    strata's quadrature error, which is smooth (second order) on a surface and large only
    where the radiance jumps inside a pixel. So the test compares pixels whose 3×3
    neighbourhood is one object, which leaves out silhouettes and edges."""
    xml = lights_xml if which == "lights" else box_xml
    scene = localmodel.load_scene(xml)
    phys = reference.render(scene, "physical", spp=spp, samples=samples, seed=3)
    assert phys.mapping["estimator"] == estimator
    mean, var = mitsuba_renders(xml, 16, 64 if which == "box" else 32)
    keep = interior(phys.objects)
    if which == "lights":                   # hard shadow edges are jumps inside a pixel too
        occluded, _ = cast_shadows(xml, (KEY, FILL))
        keep &= interior(np.where(occluded, 99, phys.objects))
    den = np.sqrt(var + phys.variance)
    flat = den[keep] == 0                  # no noise in either (the lamp seen directly): equal to rounding
    assert np.allclose(phys.image[keep][flat], mean[keep][flat], rtol=1e-5, atol=1e-7)
    z = np.where(den > 0, phys.image - mean, 0.0) / np.where(den > 0, den, 1.0)
    assert keep.sum() > 300
    assert 0.7 < float(np.mean(z[keep] ** 2)) < 1.35, f"mean z² {np.mean(z[keep] ** 2):.3f}"
    assert float(np.mean(np.abs(z[keep]) > 5.0)) < 2e-3
    assert abs(float(np.mean(z[keep]))) < 0.2


def test_glpath_where_chosen_has_the_expectation_of_the_files_own_integrator(lights_xml):
    """The choice made for the lights scene (glpath, every light at every vertex) against
    the choice not made (the file's ``direct`` integrator called per path): the same
    expectation, a z-test on every covered pixel."""
    scene = localmodel.load_scene(lights_xml)
    surfs = reference.surfaces(scene)
    hits = reference.trace(scene, 1, surfs)
    mapping = scene_file.file_mapping(scene)
    assert mapping["estimator"] == "glpath" and "direct" in mapping["why"]
    chosen = render_physical(scene, surfs, hits, mapping, spp=4, transport=scene_file.transport(scene, mapping))
    other = dict(mapping, estimator="integrator")
    own = render_physical(scene, surfs, hits, other, spp=256, transport=scene_file.transport(scene, other))
    lit = chosen.lit_pixels.reshape(-1)
    den = np.sqrt(chosen.variance + own.variance)[lit]
    diff = (chosen.mean - own.mean)[lit]
    dark = den == 0                       # both lights occluded: both estimators are 0 on every path
    assert dark.any() and not diff[dark].any() and not chosen.mean[lit][dark].any()
    z = diff[~dark] / den[~dark]
    assert z.size > 1000
    assert 0.7 < float(np.mean(z ** 2)) < 1.4 and float(np.abs(z).max()) < 6.0
    assert float(np.median(own.variance.reshape(-1, 3)[lit])) > 100 * float(np.median(chosen.variance.reshape(-1, 3)[lit]))


def test_area_emitters_and_environment_maps_keep_the_files_own_integrator(tmp_path, box_xml):
    assert scene_file.file_mapping(localmodel.load_scene(box_xml))["estimator"] == "integrator"
    xml = scene_with(tmp_path, '<integrator type="path"><boolean name="hide_emitters" value="true"/></integrator>'
                               '<shape type="sphere"/><emitter type="point"/>')
    assert scene_file.file_mapping(localmodel.load_scene(xml))["estimator"] == "integrator"
    xml = scene_with(tmp_path, '<integrator type="volpath"/><shape type="sphere"/><emitter type="constant"/>', name="v.xml")
    assert scene_file.file_mapping(localmodel.load_scene(xml))["estimator"] == "integrator"
    xml = scene_with(tmp_path, '<integrator type="path"><integer name="max_depth" value="3"/></integrator>'
                               '<shape type="sphere"/><emitter type="point"/><emitter type="constant"/>', name="c.xml")
    m = scene_file.file_mapping(localmodel.load_scene(xml))
    assert m["estimator"] == "glpath" and "max_depth 3" in m["why"]


# ---- Spot, directional, area, environment --------------------------------------------------------------

def test_spot_becomes_a_spotlight_with_its_falloff_fitted_and_the_residual_in_the_table(tmp_path):
    """The oracle is Mitsuba's own spot emitter: its radiant intensity at angles θ from
    the axis (``sample_direction`` at unit distance), fitted here by a brute-force search
    over cosᵉθ weighted by solid angle."""
    body = """<shape type="sphere"/>
      <emitter type="spot"><transform name="to_world"><lookat origin="1, 2, 3" target="0, 0, 0" up="0, 1, 0"/></transform>
        <rgb name="intensity" value="5, 4, 3"/><float name="cutoff_angle" value="35"/><float name="beam_width" value="10"/></emitter>"""
    scene = localmodel.load_scene(scene_with(tmp_path, body))
    (light,) = scene.lights
    axis = -np.array([1.0, 2.0, 3.0]) / math.sqrt(14.0)
    np.testing.assert_allclose(light.position, [1, 2, 3, 1]) and np.testing.assert_allclose(light.spot_direction, axis, atol=1e-6)
    assert light.spot_cutoff == 35.0
    np.testing.assert_allclose(light.diffuse[:3], np.array([5, 4, 3]) / math.pi, rtol=1e-6)
    spot = mi.load_dict({"type": "spot", "cutoff_angle": 35.0, "beam_width": 10.0})
    theta = (np.arange(700) + 0.5) / 700 * math.radians(35.0)
    it = dr.zeros(mi.Interaction3f, len(theta))
    it.p = mi.Point3f(mi.Float(np.sin(theta)), 0.0, mi.Float(np.cos(theta)))
    profile = np.array(spot.sample_direction(it, mi.Point2f(0.5))[1][0], dtype=np.float64)
    w = np.sin(theta)
    grid = np.linspace(0.0, 128.0, 128001)
    err = [float(np.sum(w * (profile - np.cos(theta) ** e) ** 2)) for e in grid[::100]]
    e0 = grid[::100][int(np.argmin(err))]
    fine = grid[(grid > e0 - 0.2) & (grid < e0 + 0.2)]
    best = fine[int(np.argmin([np.sum(w * (profile - np.cos(theta) ** e) ** 2) for e in fine]))]
    assert light.spot_exponent == pytest.approx(best, abs=0.01)
    (r,) = rows(scene, "emitter")
    assert "residual RMS" in r["gl"] and not r["exact"]
    rms = math.sqrt(np.sum(w * (profile - np.cos(theta) ** best) ** 2) / np.sum(w))
    assert f"residual RMS {rms:.3g}" in r["gl"]


def test_a_spot_wider_than_90_degrees_is_refused(tmp_path):
    xml = scene_with(tmp_path, '<shape type="sphere"/><emitter type="spot"><float name="cutoff_angle" value="120"/></emitter>')
    with pytest.raises(SceneError, match=r"line \d+.*emitter plugin 'spot'.*cutoff_angle 120"):
        localmodel.load_scene(xml)


def test_directional_becomes_a_w0_light_of_E_over_pi_and_matches_the_physical_tier(tmp_path):
    body = """<integrator type="direct"/>
      <shape type="rectangle"><transform name="to_world"><scale value="3"/></transform>
        <bsdf type="diffuse"><rgb name="reflectance" value="0.6, 0.4, 0.2"/></bsdf></shape>
      <emitter type="directional"><vector name="direction" x="0.3" y="-0.2" z="-1"/><rgb name="irradiance" value="2, 1.5, 1"/></emitter>"""
    scene = localmodel.load_scene(scene_with(tmp_path, body))
    (light,) = scene.lights
    d = np.array([0.3, -0.2, -1.0]) / np.linalg.norm([0.3, -0.2, -1.0])
    np.testing.assert_allclose(light.position, [*(-d), 0.0], atol=1e-6)
    np.testing.assert_allclose(light.diffuse[:3], np.array([2, 1.5, 1]) / math.pi, rtol=1e-6)
    phys = reference.render(scene, "physical", spp=4)
    phong = np.asarray(localmodel.render(scene, mode="phong"), dtype=np.float64)[..., :3]
    lit = phys.objects >= 0
    # ρ/π · E · cosθ, by hand
    np.testing.assert_allclose(phys.image[lit], np.broadcast_to(np.array([0.6, 0.4, 0.2]) / math.pi
                                                                 * np.array([2, 1.5, 1]) * -d[2], (lit.sum(), 3)),
                               rtol=1e-5)
    np.testing.assert_allclose(phong[lit], phys.image[lit], rtol=1e-5)


def test_area_emitters_become_gl_lights_carrying_their_power_and_glow_by_emission(tmp_path, box_xml):
    """A planar emitter of radiance Le and area A radiates π·Le·A; its GL spotlights
    (exponent 1, cutoff 90°: a cosine lobe, ∫cos dω = π) of diffuse d_i radiate
    Σ π·(π·d_i). A sphere's becomes one positional light of the same power."""
    scene = localmodel.load_scene(box_xml)
    lamp = mi.load_file(box_xml)
    area = [s for s in lamp.shapes() if s.emitter() is not None][0].surface_area()[0]
    Le = np.array([12, 11, 9])
    assert len(scene.lights) == 4
    power = sum(math.pi * math.pi * np.array(li.diffuse[:3]) for li in scene.lights)
    np.testing.assert_allclose(power, math.pi * Le * area, rtol=1e-5)
    for li in scene.lights:
        assert (li.spot_cutoff, li.spot_exponent, li.attenuation) == (90.0, 1.0, (0.0, 0.0, 1.0))
        np.testing.assert_allclose(li.spot_direction, [0, -1, 0], atol=1e-6)
        assert abs(li.position[1] - 0.99) < 1e-6
    glowing = [o for o in scene.objects if any(o.material.emission[:3])]
    assert len(glowing) == 1
    np.testing.assert_allclose(glowing[0].material.emission[:3], Le, rtol=1e-6)
    (row,) = rows(scene, "emitter")
    assert not row["exact"] and "4 GL spotlights" in row["gl"]
    assert any("GL has no area lights" in n for n in scene.origin.notes)
    body = """<shape type="sphere"><float name="radius" value="0.5"/><emitter type="area"><rgb name="radiance" value="3"/></emitter></shape>"""
    ball = localmodel.load_scene(scene_with(tmp_path, body))
    (li,) = ball.lights
    assert li.spot_cutoff == 180.0
    # far field of a sphere emitter: I = Le·π·r² (W/sr), so diffuse = Le·r², to the GL mesh's area
    np.testing.assert_allclose(li.diffuse[:3], [3 * 0.25] * 3, rtol=0.03)


def test_constant_and_environment_map_become_global_ambient(tmp_path):
    from localmodel.imageio import write_image

    img = np.zeros((16, 32, 3), np.float32)
    img[:8] = (2.0, 1.0, 0.5)          # the upper hemisphere of a lat-long map: half the solid angle
    write_image(str(tmp_path / "sky.exr"), img)
    xml = scene_with(tmp_path, '<shape type="sphere"/><emitter type="envmap"><string name="filename" value="sky.exr"/>'
                               '</emitter>')
    scene = localmodel.load_scene(xml)
    np.testing.assert_allclose(scene.light_model.ambient[:3], [1.0, 0.5, 0.25], rtol=0.02)
    (env,) = rows(scene, "emitter")
    assert not env["exact"] and "mean radiance" in env["rule"]
    xml = scene_with(tmp_path, '<shape type="sphere"/><emitter type="constant"><rgb name="radiance" value="0.1, 0.2, 0.3"/>'
                               '</emitter>', name="c.xml")
    scene = localmodel.load_scene(xml)
    np.testing.assert_allclose(scene.light_model.ambient[:3], [0.1, 0.2, 0.3], rtol=1e-6)
    (const,) = rows(scene, "emitter")
    assert const["exact"] and any("global ambient stands for it" in n for n in scene.origin.notes)
    assert scene.objects[0].material.ambient == scene.objects[0].material.diffuse     # Ka = Kd + Ks, Ks = 0


# ---- BSDFs ---------------------------------------------------------------------------------------------

def fresnel_dielectric(cos_i: float, eta: float) -> float:
    """Unpolarised Fresnel reflectance of a dielectric interface (relative IOR ``eta``)."""
    sin_t2 = (1.0 - cos_i * cos_i) / (eta * eta)
    if sin_t2 >= 1.0:
        return 1.0
    cos_t = math.sqrt(1.0 - sin_t2)
    rs = (cos_i - eta * cos_t) / (cos_i + eta * cos_t)
    rp = (eta * cos_i - cos_t) / (eta * cos_i + cos_t)
    return 0.5 * (rs * rs + rp * rp)


def material_of(tmp_path, bsdf: str, name: str = "m.xml"):
    scene = localmodel.load_scene(scene_with(tmp_path, f'<shape type="sphere">{bsdf}</shape><emitter type="point"/>',
                                             name=name))
    return scene, scene.objects[0].material


def test_smooth_plastic_maps_to_its_fresnel_weighted_diffuse_and_a_sharpest_lobe(tmp_path):
    """Kd = ρ·(1 − F₀)²/(η²·(1 − F_dr)), F_dr the internal diffuse Fresnel reflectance
    (integrated here from Fresnel's equations), Ks = F₀, shininess 128."""
    eta = 1.5
    scene, m = material_of(tmp_path, f'<bsdf type="plastic"><rgb name="diffuse_reflectance" value="0.5, 0.3, 0.1"/>'
                                     f'<float name="int_ior" value="{eta}"/><float name="ext_ior" value="1"/></bsdf>')
    F0 = ((eta - 1) / (eta + 1)) ** 2
    mu = (np.arange(20000) + 0.5) / 20000
    F_dr = float(np.sum([fresnel_dielectric(c, 1.0 / eta) for c in mu] * mu) * 2.0 / len(mu))
    want = np.array([0.5, 0.3, 0.1]) * (1 - F0) ** 2 / (eta * eta * (1 - F_dr))
    np.testing.assert_allclose(m.diffuse[:3], want, rtol=5e-3)
    np.testing.assert_allclose(m.specular[:3], [F0] * 3, rtol=1e-4)
    assert m.shininess == 128.0
    np.testing.assert_allclose(m.ambient[:3], np.array(m.diffuse[:3]) + m.specular[:3], rtol=1e-12)
    assert any("drawn at 128" in n for n in scene.origin.notes)


def test_rough_lobes_take_shininess_by_peak_matching(tmp_path):
    """α = √(2/(n + 2)): n = 2/α² − 2; anisotropic α by √(α_u·α_v); Ks of a rough
    dielectric coating within a few % of F₀ (its microfacet albedo at normal incidence)."""
    _, m = material_of(tmp_path, '<bsdf type="roughplastic"><float name="alpha" value="0.25"/>'
                                 '<string name="distribution" value="ggx"/></bsdf>')
    assert m.shininess == pytest.approx(2 / 0.25 ** 2 - 2, rel=1e-5)
    F0 = ((1.49 - 1.000277) / (1.49 + 1.000277)) ** 2
    np.testing.assert_allclose(m.specular[:3], [F0] * 3, rtol=0.05)
    assert 0 < m.diffuse[0] < 0.5
    _, m = material_of(tmp_path, '<bsdf type="roughconductor"><float name="alpha_u" value="0.1"/>'
                                 '<float name="alpha_v" value="0.4"/></bsdf>', "a.xml")
    assert m.shininess == pytest.approx(2 / (0.1 * 0.4) - 2, rel=1e-5) and m.diffuse[:3] == (0.0, 0.0, 0.0)
    _, m = material_of(tmp_path, '<bsdf type="roughconductor"><float name="alpha" value="0.05"/></bsdf>', "b.xml")
    assert m.shininess == 128.0                                        # 2/α² − 2 = 798: GL's largest


def test_a_conductor_reflects_its_fresnel_reflectance_at_normal_incidence(tmp_path):
    eta, k = np.array([0.2, 0.9, 1.1]), np.array([3.9, 2.4, 1.6])
    _, m = material_of(tmp_path, f'<bsdf type="conductor"><rgb name="eta" value="{", ".join(map(str, eta))}"/>'
                                 f'<rgb name="k" value="{", ".join(map(str, k))}"/></bsdf>')
    F0 = ((eta - 1) ** 2 + k ** 2) / ((eta + 1) ** 2 + k ** 2)
    np.testing.assert_allclose(m.specular[:3], F0, rtol=1e-4)
    assert m.diffuse[:3] == (0.0, 0.0, 0.0) and m.shininess == 128.0


def test_principled_maps_by_its_closed_form(tmp_path):
    scene, m = material_of(tmp_path, '<bsdf type="principled"><rgb name="base_color" value="0.5, 0.25, 1.0"/>'
                                     '<float name="metallic" value="0.5"/><float name="roughness" value="0.5"/>'
                                     '<float name="clearcoat" value="0.3"/></bsdf>')
    base = np.array([0.5, 0.25, 1.0])
    np.testing.assert_allclose(m.diffuse[:3], 0.5 * base, rtol=1e-5)
    np.testing.assert_allclose(m.specular[:3], 0.5 * 0.08 * 0.5 + 0.5 * base, rtol=1e-5)
    assert m.shininess == pytest.approx(2 / 0.25 ** 2 - 2, rel=1e-5)        # α = roughness²
    assert any("clearcoat" in n for n in scene.origin.notes)


def test_twosided_turns_on_two_sided_lighting_and_one_sided_bsdfs_get_a_black_back(tmp_path):
    body = """<shape type="rectangle"><bsdf type="twosided"><bsdf type="diffuse"><rgb name="reflectance" value="0.3, 0.4, 0.5"/></bsdf></bsdf></shape>
      <shape type="sphere"><bsdf type="diffuse"/></shape><emitter type="point"/>"""
    scene = localmodel.load_scene(scene_with(tmp_path, body))
    assert scene.light_model.two_side
    sheet, ball = scene.objects
    np.testing.assert_allclose(sheet.back_material.diffuse[:3], [0.3, 0.4, 0.5], rtol=1e-6)
    assert ball.back_material.diffuse[:3] == (0.0, 0.0, 0.0) and ball.back_material.ambient[:3] == (0.0, 0.0, 0.0)
    one = localmodel.load_scene(scene_with(tmp_path, '<shape type="sphere"/><emitter type="point"/>', name="o.xml"))
    assert not one.light_model.two_side and one.objects[0].back is None


def test_textures_are_replaced_by_their_mean_and_dielectrics_by_their_reflection(tmp_path):
    scene, m = material_of(tmp_path, '<bsdf type="diffuse"><texture type="checkerboard" name="reflectance">'
                                     '<rgb name="color0" value="0.8"/><rgb name="color1" value="0.2"/></texture></bsdf>')
    np.testing.assert_allclose(m.diffuse[:3], [0.5] * 3, rtol=1e-6)
    assert any("checkerboard" in n and "mean" in n for n in scene.origin.notes)
    assert not rows(scene, "bsdf")[0]["exact"]
    scene, m = material_of(tmp_path, '<bsdf type="dielectric"><float name="int_ior" value="1.5"/><float name="ext_ior" value="1"/></bsdf>', "d.xml")
    np.testing.assert_allclose(m.specular[:3], [0.04] * 3, rtol=1e-4)
    assert m.diffuse[:3] == (0.0, 0.0, 0.0) and any("reflection only" in n for n in scene.origin.notes)


@pytest.mark.parametrize("body, said", [
    ('<shape type="sphere"><bsdf type="hair"/></shape>', "bsdf plugin 'hair'"),
    ('<shape type="sphere"><bsdf type="null"/></shape>', "bsdf plugin 'null'"),
    ('<shape type="sphere"><medium type="homogeneous" name="interior"/></shape>', "medium plugin 'homogeneous'"),
    ('<shape type="shapegroup" id="g"><shape type="sphere"/></shape><shape type="instance"><ref id="g"/></shape>',
     "instancing is not flattened"),
    ('<shape type="sphere"><boolean name="flip_normals" value="true"/></shape>', "flip_normals"),
    ('<shape type="sphere"/><emitter type="projector"/>', "emitter plugin 'projector'"),
])
def test_plugins_gl_cannot_express_are_refused_in_one_line_naming_them(tmp_path, body, said):
    with pytest.raises(SceneError) as e:
        localmodel.load_scene(scene_with(tmp_path, body))
    assert said in str(e.value) and "\n" not in str(e.value) and "line " in str(e.value)


# ---- Shapes --------------------------------------------------------------------------------------------

def test_meshes_come_from_mitsubas_buffers_in_world_space(tmp_path):
    P, F = icosphere(1)
    write_ply(tmp_path / "m.ply", P, F)                     # no normals: Mitsuba computes its own
    body = """<shape type="ply"><string name="filename" value="m.ply"/>
        <transform name="to_world"><scale value="0.5"/><translate x="0.25" y="-0.5"/></transform></shape>
      <shape type="ply"><string name="filename" value="m.ply"/><boolean name="face_normals" value="true"/></shape>"""
    scene = localmodel.load_scene(scene_with(tmp_path, body))
    a, b = scene.objects
    tri = a.mesh.positions[a.mesh.faces]
    want = (P * 0.5 + [0.25, -0.5, 0.0])[F]
    assert a.transform == () and len(a.mesh.faces) == len(F) and a.surface == "mesh"
    np.testing.assert_allclose(np.sort(tri.reshape(-1, 9), axis=0), np.sort(want.reshape(-1, 9), axis=0), atol=1e-6)
    own = [s for s in mi.load_file(scene.source).shapes() if s.has_vertex_normals()][0]
    np.testing.assert_allclose(a.mesh.normals, np.array(mi.traverse(own)["vertex_normals"]).reshape(-1, 3), atol=1e-7)
    # face_normals: Mitsuba shades by the face's normal, GL gets one vertex per corner with it
    want = P[F]
    n = np.cross(want[:, 1] - want[:, 0], want[:, 2] - want[:, 0])
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    assert len(b.mesh.faces) == len(F) and len(b.mesh.positions) == 3 * len(F)
    np.testing.assert_allclose(b.mesh.normals[b.mesh.faces], np.repeat(n[:, None], 3, axis=1), atol=1e-5)


def test_analytic_shapes_are_tessellated_on_mitsubas_surfaces_and_exact_in_the_exact_tier(tmp_path):
    """Each GL shape's vertices (its object-space mesh through its matrix) lie on the
    surface the file describes (written here from the file's parameters), and the exact
    tier's hits lie on it to float64 rounding."""
    body = """<shape type="sphere"><point name="center" x="-1" y="0.5" z="0"/><float name="radius" value="0.6"/></shape>
      <shape type="disk"><transform name="to_world"><scale value="0.7"/><rotate x="1" angle="-60"/><translate x="1" y="0.6"/></transform></shape>
      <shape type="cylinder"><point name="p0" x="0.8" y="-1.2" z="-0.5"/><point name="p1" x="1.2" y="-0.2" z="-0.6"/><float name="radius" value="0.3"/></shape>
      <shape type="rectangle"><transform name="to_world"><scale x="0.5" y="0.3"/><rotate y="1" angle="30"/><translate x="-0.7" y="-0.8"/></transform></shape>
      <shape type="cube"><transform name="to_world"><scale value="0.25"/><rotate z="1" angle="20"/><translate y="-0.1" z="0.5"/></transform></shape>
      <emitter type="point"><point name="position" x="0" y="2" z="3"/></emitter>"""
    xml = scene_with(tmp_path, body, """<sensor type="perspective"><float name="fov" value="60"/>
        <transform name="to_world"><lookat origin="0, 0.5, 4" target="0, 0, 0" up="0, 1, 0"/></transform>
        <film type="hdrfilm"><integer name="width" value="80"/><integer name="height" value="60"/></film></sensor>""")
    scene = localmodel.load_scene(xml)
    world = lambda o: o.mesh.positions @ o.modelview(np.eye(4))[:3, :3].T + o.modelview(np.eye(4))[:3, 3]  # noqa: E731
    sphere, disk, cyl, rect, cube = scene.objects
    assert [o.shape for o in scene.objects] == ["sphere", "disk", "cylinder", "rectangle", "cube"]
    np.testing.assert_allclose(np.linalg.norm(world(sphere) - [-1, 0.5, 0], axis=1), 0.6, rtol=1e-6)
    a = math.radians(-60)
    n = np.array([0, -math.sin(a), math.cos(a)])         # the disk's +z after rotate x -60
    p = world(disk) - [1, 0.6, 0]
    assert np.abs(p @ n).max() < 1e-6 and np.linalg.norm(p, axis=1).max() == pytest.approx(0.7, rel=1e-6)
    p0, p1 = np.array([0.8, -1.2, -0.5]), np.array([1.2, -0.2, -0.6])
    u = (p1 - p0) / np.linalg.norm(p1 - p0)
    q = world(cyl) - p0
    radial = q - np.outer(q @ u, u)
    np.testing.assert_allclose(np.linalg.norm(radial, axis=1), 0.3, rtol=1e-5)
    assert (q @ u).min() > -1e-6 and (q @ u).max() == pytest.approx(np.linalg.norm(p1 - p0), rel=1e-6)
    cube_buf = [s for s in mi.load_file(xml).shapes() if s.class_name() == "Cube"][0]
    want = np.unique(np.round(np.array(mi.traverse(cube_buf)["vertex_positions"]).reshape(-1, 3), 5), axis=0)
    corner = (np.abs(np.abs(cube.mesh.positions) - 1) < 1e-9).all(axis=1)     # GL's [-1, 1]³ corners
    assert len(want) == 8
    np.testing.assert_allclose(np.unique(np.round(world(cube)[corner], 5), axis=0), want, atol=2e-5)
    assert dict(rect.params) == {"width": 2.0, "height": 2.0, "divisions": 16}
    ex = reference.render(scene, "exact")
    kinds = [s["kind"] for s in ex.mapping["surfaces"]]
    assert kinds == ["sphere", "disk", "cylinder", "planar", "planar"]
    for k in ("1", "2"):
        assert ex.mapping["residual"][k]["after"] < 1e-12
    assert ex.mapping["unconverged"] == 0


def test_the_tessellation_is_the_sweeps_level(box_xml):
    from compare.analysis import level_name, scene_level, tessellated_objects, with_tessellation

    scene = localmodel.load_scene(box_xml)
    assert len(tessellated_objects(scene)) == 8 and scene_level(scene) == 16
    assert "divisions" in level_name(scene)
    coarse = with_tessellation(scene, 2)
    assert dict(coarse.objects[0].params)["divisions"] == 2 and dict(coarse.objects[6].params)["stacks"] == 2
    assert dict(coarse.objects[6].params)["slices"] == 3                     # a sphere's least
    assert coarse.origin == scene.origin


# ---- Parameters ----------------------------------------------------------------------------------------

def test_set_changes_the_files_defaults_and_with_parameters_reads_the_file_again(lights_xml):
    scene = localmodel.load_scene(lights_xml)
    assert dict(scene.parameters) == {"spp": 64.0, "lx": 1.5}
    moved = localmodel.load_scene(lights_xml, lx=-1.0)
    assert moved.lights[0].position[0] == -1.0 and moved.origin.physical["parameters"]["lx"] == -1.0
    again = scene.with_parameters(lx=-1.0)
    assert again.lights[0].position == moved.lights[0].position and again.content_hash() == moved.content_hash()
    assert again.content_hash() != scene.content_hash()
    with pytest.raises(SceneError, match=r"'ly' is not a numeric <default> of the file \(its numeric defaults: spp, lx\)"):
        localmodel.load_scene(lights_xml, ly=1.0)
    with pytest.raises(SceneError, match="keeps its file's <default> values"):
        scene.edited(scene.document, lx=3.0)


# ---- Bad input -----------------------------------------------------------------------------------------

@pytest.mark.parametrize("text, said", [
    ('<scene version="3.0.0">\n  <shape type="sphere">\n  </shap>\n</scene>\n', "line 3, col 5: malformed XML"),
    ('<scene version="3.0.0">\n  <shape type="spheer"/>\n</scene>\n', 'line 2, col 4: failed to instantiate shape '
                                                                     'plugin of type "spheer"'),
    ('<scene version="3.0.0">\n<shape type="sphere"><float name="radius" value="abc"/></shape>\n</scene>\n',
     'line 2, col 23: could not parse floating point value "abc"'),
])
def test_malformed_files_are_one_line_with_the_file_the_line_and_the_rule(tmp_path, text, said):
    path = write(tmp_path, "bad.xml", text)
    with pytest.raises(SceneError) as e:
        localmodel.load_scene(path)
    assert str(e.value).startswith(f"{path}: {said}") and "\n" not in str(e.value) and ".cpp" not in str(e.value)


def test_the_command_line_refuses_a_bad_file_with_exit_2_and_writes_nothing(tmp_path):
    path = write(tmp_path, "bad.xml", '<scene version="3.0.0">\n  <shape type="sphere"/>\n  <emitter type="spot">'
                                      '<float name="cutoff_angle" value="100"/></emitter>\n  <sensor type="perspective"/>\n'
                                      '</scene>\n')
    out = tmp_path / "report"
    run = subprocess.run([sys.executable, "-m", "compare.cli", "report", path, "-o", str(out), "--quick"],
                         capture_output=True, text=True, cwd=ROOT, env={**os.environ, "PYTHONPATH": ROOT}, timeout=300)
    assert run.returncode == 2 and not out.exists()
    lines = run.stderr.strip().splitlines()
    assert len(lines) == 1 and "bad.xml: line 3" in lines[0] and "emitter plugin 'spot'" in lines[0], run.stderr


# ---- The report ----------------------------------------------------------------------------------------

def test_shadecmp_report_of_an_xml_scene_writes_a_full_report_with_the_mapping_table(lights_xml, tmp_path):
    out = tmp_path / "report"
    run = subprocess.run([sys.executable, "-m", "compare.cli", "report", lights_xml, "-o", str(out), "--quick",
                          "--no-opengl"], capture_output=True, text=True, cwd=ROOT,
                         env={**os.environ, "PYTHONPATH": ROOT}, timeout=900)
    assert run.returncode == 0, run.stderr[-2000:]
    folder = out / "lights"
    with open(folder / "results.json", encoding="utf-8") as f:
        results = json.load(f)
    assert {m["mode"] for m in results["modes"]} == {"flat", "gouraud", "phong"}
    assert {r["tier"] for r in results["references"]} == {"exact", "physical"}
    origin = results["scene"]["origin"]
    assert origin["format"] == "mitsuba" and len(origin["mapping"]) == len(localmodel.load_scene(lights_xml).origin.mapping)
    assert results["scene"]["text"].splitlines()[1].startswith("<scene")
    html = (folder / "index.html").read_text(encoding="utf-8")
    assert "How the Mitsuba XML file became OpenGL" in html and "positional" in html


def test_a_cornell_box_as_a_user_writes_it_reports_end_to_end_with_its_mapping_table(tmp_path):
    """``shadecmp report cbox.xml --set res=24``, in this process: the film size comes from
    the file's ``<default>`` as set, all three modes and both tiers are in results.json,
    the physical tier is the file's own ``path`` integrator (its area light needs the
    file's emitter sampling), and the report's table has one row for the sensor, the
    integrator, each of the 8 shapes, each of the 3 BSDFs, the area emitter and the light
    model."""
    from PIL import Image

    from cli_in_process import run_main
    from compare.cli import main

    xml = write(tmp_path, "cbox.xml", CBOX)
    out = tmp_path / "report"
    run = run_main(main, ["report", xml, "--set", "res=24", "-o", out, "--quick", "--no-opengl"])
    assert run.returncode == 0, run.stderr[-2000:]
    folder = out / "cbox"
    with open(folder / "results.json", encoding="utf-8") as f:
        results = json.load(f)
    assert {m["mode"] for m in results["modes"]} == {"flat", "gouraud", "phong"}
    refs = {r["tier"]: r for r in results["references"]}
    assert set(refs) == {"exact", "physical"} and "path" in refs["physical"]["integrator"]
    assert "the file's path integrator" in refs["physical"]["mapping_why"]
    assert results["scene"]["parameters"] == {"spp": 64.0, "res": 24.0, "max_depth": 8.0}
    assert Image.open(folder / "images" / "physical.png").size == (24, 24)
    origin = results["scene"]["origin"]
    elements = [r["element"] for r in origin["mapping"]]
    assert len(elements) == 15 and elements[-1] == "light model"
    assert [e.split(" ")[0] for e in elements].count("shape") == 8
    for name in ("light", "floor", "ceiling", "back", "green-wall", "red-wall", "small-box", "large-box"):
        assert sum(f"shape '{name}' (" in e for e in elements) == 1, name
    for name in ("white", "green", "red"):
        assert sum(f"bsdf '{name}' (diffuse" in e for e in elements) == 1, name
    (area,) = [r for r in origin["mapping"] if r["element"].startswith("emitter")]
    assert not area["exact"] and "GL_LIGHT0–3" in area["gl"]
    assert any("GaussianFilter" in n for n in origin["notes"])
    html = (folder / "index.html").read_text(encoding="utf-8")
    assert "How the Mitsuba XML file became OpenGL" in html and "small-box" in html and "area → GL lights" in html


# ---- Studies ---------------------------------------------------------------------------------------------

def test_a_study_grids_the_files_defaults_and_its_physical_tier_renders_the_file(lights_xml, tmp_path):
    """A study's grid over an XML ``<default>`` reads the file again per value, in the
    worker too (its recipe is the file): each physical reference of the study is the one
    ``reference.render`` gives of ``load_scene(xml, lx=value)`` (``glpath`` is
    deterministic for point lights under ``direct``), and moving the light changes it."""
    from compare.studies import StudyError, run_study

    study = write(tmp_path, "study.toml", f"""
        name = "xml"
        modes = ["phong"]
        tiers = ["exact", "physical"]
        [reference]
        spp = 4

        [[scenes]]
        scene = "{lights_xml}"
        grid = {{ lx = [1.5, -1.0] }}
        """)
    summary = run_study(study, tmp_path / "out", workers=0, cache_dir=False, progress=False, log=None, report=False)
    assert summary["tasks"]["failed"] == 0
    with open(tmp_path / "out" / "results.json", encoding="utf-8") as f:
        refs = [r for r in json.load(f)["references"] if r["tier"] == "physical"]
    assert sorted(r["point"]["lx"] for r in refs) == [-1.0, 1.5]
    images = {}
    for r in refs:
        with open(tmp_path / "out" / "tasks" / f"{r['key']}.json", encoding="utf-8") as f:
            assert json.load(f)["mapping"]["source"] == lights_xml
        got = reference.cache.load(r["key"], str(tmp_path / "out" / "tasks"))["image"]      # the study's entry
        want = reference.render(localmodel.load_scene(lights_xml, lx=r["point"]["lx"]), "physical", spp=4,
                                cache=False, progress=False)
        np.testing.assert_allclose(got, want.image, rtol=1e-6, atol=1e-9)
        images[r["point"]["lx"]] = got
    assert np.abs(images[1.5] - images[-1.0]).max() > 0.05
    edited = write(tmp_path, "edited.toml", f"""
        name = "xml"
        [[scenes]]
        scene = "{lights_xml}"
        edit = {{ "camera.width" = 32 }}
        grid = {{ lx = [1.5, -1.0] }}
        """)
    with pytest.raises(StudyError, match=r"scenes\[0\]\.edit: scene lights is read again from its file"):
        run_study(edited, tmp_path / "out2", workers=0, cache_dir=False, progress=False, log=None, report=False)
