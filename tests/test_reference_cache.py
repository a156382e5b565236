"""The reference disk cache and ``shadecmp reference`` (DESIGN.md section 4, caching)."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import zipfile

import numpy as np
import pytest

import localmodel as lm
import reference
from cli_in_process import run_main
from localmodel.imageio import read_image

SMALL = {"camera": {"width": 24, "height": 24, "fovy": 35.0},
         "light_model": {"ambient": [0.3, 0.3, 0.3]},
         "lights": [{"position": [1.0, 1.0, 1.0, 0.0], "diffuse": [0.8, 0.8, 0.8]}],
         "objects": [{"shape": "sphere", "radius": 1.0, "transform": [{"translate": [0, 0, -4]}]}]}


@pytest.fixture()
def cache(tmp_path):
    return str(tmp_path / "cache")


def entries(folder):
    return sorted(f for f in os.listdir(folder) if f.endswith(".npz"))


def test_second_render_comes_from_the_cache_unchanged(cache):
    scene = lm.load_scene(SMALL)
    a = reference.render(scene, "physical", spp=8, cache_dir=cache, progress=False)
    b = reference.render(scene, "physical", spp=8, cache_dir=cache, progress=False)
    assert not a.cached and b.cached
    np.testing.assert_array_equal(a.image, b.image)
    np.testing.assert_array_equal(a.variance, b.variance)
    assert a.meta() == b.meta() and a.notes == b.notes
    assert len(entries(cache)) == 1


@pytest.mark.parametrize("change", [
    {"seed": 1}, {"spp": 16}, {"samples": 2}, {"tier": "exact", "spp": None},
    {"scene": {"lights": [{"position": [1.0, 1.0, 1.0, 0.0], "diffuse": [0.8, 0.8, 0.81]}]}},
])
def test_anything_that_changes_the_image_changes_the_key(cache, change):
    base = {"tier": "physical", "spp": 8, "seed": 0, "samples": 1}
    a = reference.render(lm.load_scene(SMALL), cache_dir=cache, progress=False, **base)
    doc = {**SMALL, **change.pop("scene", {})}
    b = reference.render(lm.load_scene(doc), cache_dir=cache, progress=False, **{**base, **change})
    assert a.key != b.key and not b.cached


@pytest.mark.parametrize("damage", ["truncate", "garbage", "flip", "empty"])
def test_a_corrupt_entry_is_rendered_again_never_returned(cache, damage):
    scene = lm.load_scene(SMALL)
    a = reference.render(scene, "exact", cache_dir=cache)
    (name,) = entries(cache)
    path = os.path.join(cache, name)
    data = open(path, "rb").read()
    if damage == "truncate":
        data = data[: len(data) // 2]
    elif damage == "garbage":
        data = os.urandom(len(data))
    elif damage == "flip":   # one byte inside the stored image: the zip still opens
        i = data.index(b"image.npy") + 200
        data = data[:i] + bytes([data[i] ^ 0xFF]) + data[i + 1:]
    else:
        data = b""
    open(path, "wb").write(data)
    with pytest.warns(UserWarning, match="corrupt reference cache entry"):
        b = reference.render(scene, "exact", cache_dir=cache)
    assert not b.cached
    np.testing.assert_array_equal(a.image, b.image)
    c = reference.render(scene, "exact", cache_dir=cache)      # stored again, whole
    assert c.cached


def forge(path, **arrays):
    """Rewrite the entry at ``path`` as a whole, valid zip (every CRC-32 right) holding its
    own header (``__meta__``: key and SHA-256 of each array) and ``arrays`` in place of the
    stored ones."""
    with np.load(path, allow_pickle=False) as z:
        stored = {name: z[name] for name in z.files}
    stored.update(arrays)
    with open(path, "wb") as f:
        np.savez(f, **stored)
    with zipfile.ZipFile(path) as z:
        assert z.testzip() is None                      # zipfile finds nothing wrong


def test_an_entry_whose_arrays_do_not_match_its_checksums_is_rendered_again(cache):
    scene = lm.load_scene(SMALL)
    a = reference.render(scene, "exact", cache_dir=cache)
    (name,) = entries(cache)
    forged = a.image.copy()
    forged[a.coverage > 0] += 0.25                     # a plausible image, not the one its header describes
    forge(os.path.join(cache, name), image=forged)
    with pytest.warns(UserWarning, match=r"corrupt reference cache entry .*checksum mismatch in 'image'"):
        b = reference.render(scene, "exact", cache_dir=cache)
    assert not b.cached
    np.testing.assert_array_equal(b.image, a.image)
    assert reference.render(scene, "exact", cache_dir=cache).cached       # stored again, whole


def test_an_entry_written_for_another_key_is_rendered_again(cache):
    one = lm.load_scene(SMALL)
    other = lm.load_scene({**SMALL, "light_model": {"ambient": [0.1, 0.1, 0.1]}})
    a = reference.render(one, "exact", cache_dir=cache)
    b = reference.render(other, "exact", cache=False)
    assert a.key != b.key and not np.array_equal(a.image, b.image)
    # a's entry, whole and with matching checksums, under b's name
    shutil.copy(os.path.join(cache, f"{a.key}.npz"), os.path.join(cache, f"{b.key}.npz"))
    with pytest.warns(UserWarning, match=r"corrupt reference cache entry .*another key"):
        c = reference.render(other, "exact", cache_dir=cache)
    assert not c.cached
    np.testing.assert_array_equal(c.image, b.image)


def copy_code(folder):
    """The installed ``reference`` and ``localmodel`` sources, copied under ``folder``."""
    for package in reference.cache.CODE_PACKAGES:
        source = os.path.dirname(__import__(package).__file__)
        shutil.copytree(source, folder / package, ignore=shutil.ignore_patterns("__pycache__"))
    return tuple(str(folder / p) for p in reference.cache.CODE_PACKAGES)


@pytest.mark.parametrize("edited", ["reference/physical.py", "reference/exact.py", "localmodel/lighting/kernel.py",
                                    "localmodel/scene/validate.py", "localmodel/transforms.py"])
def test_the_code_hash_covers_the_code_that_makes_a_reference(tmp_path, edited):
    folders = copy_code(tmp_path)
    assert (tmp_path / edited).is_file(), f"{edited} is not in the copied code: a renamed module?"
    assert reference.cache.code_hash(folders) == reference.cache.code_hash()     # content, not location
    assert reference.cache.versions()["code"] == reference.cache.code_hash()
    with open(tmp_path / edited, "a") as f:
        f.write("\n# edited\n")
    assert reference.cache.code_hash(folders) != reference.cache.code_hash()


def test_a_reference_made_by_other_code_is_not_found(tmp_path, cache):
    """The key of the same scene and settings, computed by a copy of the code with one
    comment added to reference/physical.py, differs from this code's key."""
    copy_code(tmp_path)
    with open(tmp_path / "reference" / "physical.py", "a") as f:
        f.write("\n# edited\n")
    program = ("import json, sys, localmodel as lm, reference; "
               "print(reference.__file__); "
               "print(reference.render(lm.load_scene(json.loads(sys.argv[1])), 'exact', cache_dir=sys.argv[2]).key)")
    r = subprocess.run([sys.executable, "-c", program, json.dumps(SMALL), cache], capture_output=True, text=True,
                       cwd=tmp_path, env={**os.environ, "PYTHONPATH": str(tmp_path)})
    assert r.returncode == 0, r.stderr
    where, key = r.stdout.split()
    assert where.startswith(str(tmp_path))                   # the copy ran, not the installed code
    ours = reference.render(lm.load_scene(SMALL), "exact", cache_dir=cache)
    assert key != ours.key and not ours.cached                # its entry is not ours
    assert entries(cache) == sorted([f"{key}.npz", f"{ours.key}.npz"])


def test_tests_keep_references_in_a_temporary_folder(reference_cache_in_a_temporary_folder):
    folder = reference.cache.cache_dir()
    assert folder == reference_cache_in_a_temporary_folder == os.environ["SHADECMP_CACHE"]
    home = os.path.join(os.path.expanduser("~"), ".cache")
    assert not os.path.abspath(folder).startswith(os.path.abspath(home) + os.sep)


def test_no_cache_neither_reads_nor_writes(cache):
    scene = lm.load_scene(SMALL)
    reference.render(scene, "exact", cache=False, cache_dir=cache)
    assert not os.path.exists(cache) or entries(cache) == []


def run(*args, env=None):
    return subprocess.run([sys.executable, "-m", "compare.cli", *args], capture_output=True, text=True,
                          env={**os.environ, **(env or {})})


def test_cli_reference_writes_image_variance_and_metadata(tmp_path, cache):
    scene_file = tmp_path / "ball.toml"
    scene_file.write_text(
        '[camera]\nwidth = 24\nheight = 24\nfovy = 35.0\n[light_model]\nambient = [0.3, 0.3, 0.3]\n'
        '[[lights]]\nposition = [1.0, 1.0, 1.0, 0.0]\ndiffuse = [0.8, 0.8, 0.8]\n'
        '[[objects]]\nshape = "sphere"\ntransform = [{translate = [0.0, 0.0, -4.0]}]\n')
    out = tmp_path / "ref.exr"
    r = run("reference", str(scene_file), "--tier", "physical", "--spp", "8", "-o", str(out),
            env={"SHADECMP_CACHE": cache})
    assert r.returncode == 0, r.stderr
    assert "physical (direct)" in r.stdout and "8 spp" in r.stdout
    img, var = read_image(str(out)), read_image(str(tmp_path / "ref.variance.exr"))
    meta = json.loads((tmp_path / "ref.json").read_text())
    assert img.shape == var.shape == (24, 24, 3)
    assert meta["tier"] == "physical" and meta["spp"] == 8 and meta["mapping"]["integrator"] == "direct"
    direct = reference.render(lm.load_scene(str(scene_file)), "physical", spp=8, cache_dir=cache)
    assert direct.cached                                     # the CLI stored it
    np.testing.assert_allclose(img, direct.image, rtol=1e-6)  # EXR is float32
    r = run("reference", str(scene_file), "-o", str(tmp_path / "exact.exr"), env={"SHADECMP_CACHE": cache})
    assert r.returncode == 0 and not (tmp_path / "exact.variance.exr").exists()


@pytest.mark.parametrize("args, message", [
    (["--tier", "physical", "--spp", "1"], "--spp must be >= 2"),
    (["--tier", "physical", "--stderr", "0"], "--stderr must be > 0"),
    (["--spp", "8"], "physical tier only"),
    (["-o", "/nonexistent/ref.exr"], "does not exist"),
    (["-o", "ref.jpg"], "must end in .png"),
])
def test_cli_reference_refuses_bad_arguments_in_one_line(args, message):
    from compare.cli import main      # in this process; the test above runs the process

    r = run_main(main, ["reference", "seed-example-2", *args])
    assert r.returncode == 2 and message in r.stderr
    assert r.stderr.count("\n") == 1 and "Traceback" not in r.stderr
