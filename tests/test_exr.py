"""images.exr: each report folder's one multi-layer OpenEXR (float32, ZIP) with every image,
the physical variance and every error map. It is written by the OpenEXR library; the
values are read back by Mitsuba's Bitmap (an independent implementation of the format) and
the channel list and header by the OpenEXR package.

Layer names: ``exact``, ``physical``, ``physical variance`` and ``<mode> <N>x<N>`` hold
channels R, G, B (linear RGB); ``<image> dE2000``, ``<image> FLIP``, ``<image> relative`` and
``exact vs physical <kind>`` hold Y; ``highlight region`` is 1 inside, 0 outside.
"""

from __future__ import annotations

import os
import stat

import numpy as np
import pytest

import localmodel as lm
from compare.analysis import ComparisonSettings, compare_scene
from compare.comparison import SceneComparison
from compare.report import write_scene
from localmodel.errors import FileError
from localmodel.imageio import read_exr_layers, write_exr_layers

import OpenEXR


def exr_channels(path) -> tuple[dict, dict]:
    """``(channels, header)`` as the OpenEXR package reads them: name → (H, W) array."""
    f = OpenEXR.File(str(path), separate_channels=True)
    return {name: ch.pixels for name, ch in f.channels().items()}, f.header()


def test_layers_become_named_float32_channels_in_a_zip_compressed_file(tmp_path):
    rng = np.random.default_rng(3)
    rgb = rng.normal(0.3, 0.2, (37, 53, 3)).astype(np.float32)        # negative values too
    rgb[0, 0] = [np.nan, np.inf, -np.inf]
    err = rng.random((37, 53)).astype(np.float32)
    err[5:9, 7] = np.nan
    long = "gouraud 16x16 signed relative error of luminance"             # > 31 bytes: EXR's long names
    half = err.astype(np.float16)
    path = write_exr_layers(tmp_path / "x.exr", {"exact": rgb, "gouraud 16x16 dE2000": err, long: err[..., None],
                                                 "half": half}, metadata={"note": "hello", "data": {"a": [1, 2]}})
    channels, header = exr_channels(path)
    assert sorted(channels) == sorted(["exact.R", "exact.G", "exact.B", "gouraud 16x16 dE2000.Y", f"{long}.Y", "half.Y"])
    assert header["compression"] == OpenEXR.ZIP_COMPRESSION
    assert header["note"] == "hello" and header["data"] == '{"a":[1,2]}'
    for c, ch in enumerate("RGB"):
        assert channels[f"exact.{ch}"].dtype == np.float32 and channels[f"exact.{ch}"].shape == (37, 53)
        np.testing.assert_array_equal(channels[f"exact.{ch}"], rgb[..., c])          # bit for bit, row 0 on top
    np.testing.assert_array_equal(channels["gouraud 16x16 dE2000.Y"], err)
    np.testing.assert_array_equal(channels[f"{long}.Y"], err)
    assert channels["half.Y"].dtype == np.float16                          # float16 stays half
    np.testing.assert_array_equal(channels["half.Y"], half)

    layers, meta = read_exr_layers(path)                                  # read back, float32
    np.testing.assert_array_equal(layers["exact"], rgb)
    np.testing.assert_array_equal(layers["half"], half.astype(np.float32))
    np.testing.assert_array_equal(layers["gouraud 16x16 dE2000"], err)
    assert meta["note"] == "hello"

    # another reader (Mitsuba's Bitmap, as a renderer would open it) finds the same channels;
    # with a half channel in the file it reads every channel as half
    import mitsuba as mi
    bmp = mi.Bitmap(str(path))
    names = [f.name for f in bmp.struct_()]
    assert sorted(names) == sorted(channels)
    values = np.array(bmp, copy=False).reshape(37, 53, len(names))
    np.testing.assert_allclose(values[..., names.index("exact.G")][1:], rgb[1:, :, 1], rtol=1e-3, atol=1e-6)


def test_the_file_takes_the_users_umask_and_bad_layers_are_refused(tmp_path):
    old = os.umask(0o027)
    try:
        path = write_exr_layers(tmp_path / "m.exr", {"a": np.zeros((4, 4))})
    finally:
        os.umask(old)
    assert stat.S_IMODE(os.stat(path).st_mode) == 0o640
    with pytest.raises(FileError, match=r"layer 'b': every layer must be \(4, 4\)"):
        write_exr_layers(tmp_path / "n.exr", {"a": np.zeros((4, 4)), "b": np.zeros((5, 4, 3))})
    with pytest.raises(FileError, match=r"layer 'c': expected \(H, W, 3\) or \(H, W\)"):
        write_exr_layers(tmp_path / "n.exr", {"c": np.zeros((4, 4, 2))})
    assert not (tmp_path / "n.exr").exists()


def small_scene():
    scene = lm.load_scene("seed-example-2", slices=10, stacks=10)
    doc = scene.document
    doc["camera"]["width"], doc["camera"]["height"] = 48, 36
    return scene.edited(doc)


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    comparison = compare_scene(small_scene(), ComparisonSettings(tiers=("exact",), levels=(4, 8)), progress=False)
    folder = tmp_path_factory.mktemp("report") / "seed-example-2"
    write_scene(comparison, folder)
    return comparison, folder


def test_the_report_folder_holds_every_image_and_error_map_under_readable_names(report):
    c, folder = report
    channels, header = exr_channels(folder / "images.exr")
    assert header["compression"] == OpenEXR.ZIP_COMPRESSION
    layers = {name.rpartition(".")[0] for name in channels}
    own, coarse = c.level, c.coarse_level
    assert own == 10 and coarse in (4, 8)
    images = {"exact", *(f"{m} {n}x{n}" for m in ("flat", "gouraud", "phong") for n in (own, coarse))}
    maps = {f"{m} {own}x{own} {k}" for m in ("flat", "gouraud", "phong") for k in ("dE2000", "FLIP", "relative")}
    maps |= {f"{m} {coarse}x{coarse} {k}" for m in ("flat", "gouraud", "phong") for k in ("dE2000", "relative")}
    assert layers == images | maps | {"highlight region"}
    for name in images:
        assert {f"{name}.R", f"{name}.G", f"{name}.B"} <= set(channels)
    for name in maps:
        assert f"{name}.Y" in channels

    # the images are the comparison's arrays as float32; maps and regions as half floats
    np.testing.assert_array_equal(np.stack([channels[f"exact.{ch}"] for ch in "RGB"], -1),
                                  c.images["exact"].astype(np.float32))
    np.testing.assert_array_equal(np.stack([channels[f"gouraud {coarse}x{coarse}.{ch}"] for ch in "RGB"], -1),
                                  c.images[f"gouraud-{coarse}"].astype(np.float32))
    np.testing.assert_array_equal(channels[f"gouraud {own}x{own} dE2000.Y"],
                                  c.maps["gouraud-own:de2000"].astype(np.float16).astype(np.float32))
    assert channels[f"gouraud {own}x{own} dE2000.Y"].dtype == np.float16 and channels["exact.R"].dtype == np.float32
    np.testing.assert_array_equal(channels["highlight region.Y"], c.regions["highlight"].astype(np.float32))


def test_a_report_read_back_has_its_arrays_again(report):
    c, folder = report
    back = SceneComparison.load(folder)
    assert set(back.images) == set(c.images) and set(back.maps) == set(c.maps)
    for key, image in c.images.items():
        np.testing.assert_array_equal(back.images[key], image.astype(np.float32))
    for key, values in c.maps.items():
        np.testing.assert_array_equal(back.maps[key], values.astype(np.float16).astype(np.float32))
    np.testing.assert_array_equal(back.regions["highlight"], c.regions["highlight"])
    assert SceneComparison.load(folder, arrays=False).images == {}


@pytest.mark.slow
def test_seed_example_2s_default_report_is_at_most_8_mb_and_its_exr_holds_physics_too(tmp_path):
    """`shadecmp report seed-example-2`, default settings: the whole folder ≤ 8 MB (printed)."""
    from cli_in_process import run_main
    from compare.cli import main

    r = run_main(main, ["report", "seed-example-2", "-o", str(tmp_path)], tmp_path)
    assert r.returncode == 0, r.stderr[-3000:]
    folder = tmp_path / "seed-example-2"
    files = [p for p in folder.rglob("*") if p.is_file()]
    size = sum(p.stat().st_size for p in files)
    exr = (folder / "images.exr").stat().st_size
    print(f"\nseed-example-2 report: {size / 1e6:.2f} MB in {len(files)} files (images.exr {exr / 1e6:.2f} MB, "
          f"viewer payloads {sum(p.stat().st_size for p in folder.glob('images/*.js')) / 1e6:.2f} MB)")
    assert size <= 8_000_000
    channels, _ = exr_channels(folder / "images.exr")
    for name in ("physical", "physical variance"):
        assert {f"{name}.R", f"{name}.G", f"{name}.B"} <= set(channels)
    assert {"exact vs physical dE2000.Y", "exact vs physical relative.Y"} <= set(channels)
    back = SceneComparison.load(folder)
    assert (back.variances["physical"] >= 0).all()
    np.testing.assert_array_equal(back.variances["physical"][..., 1], channels["physical variance.G"])
