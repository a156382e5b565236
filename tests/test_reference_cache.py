"""The reference disk cache and ``shadecmp reference`` (docs/design.md §4, caching)."""

from __future__ import annotations

import hashlib
import json
import os
import pickle
import shutil
import subprocess
import sys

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
    return sorted(f for f in os.listdir(folder) if f.endswith(".entry"))


MAGIC = b"\x93shadecmp-cache\n"


def layout(path):
    """An entry's bytes, header and where its arrays start, read as reference/cache.py's
    docstring lays the file out (16 bytes of magic, the header's length, its SHA-256, the
    JSON header, the arrays from the next multiple of 64)."""
    data = open(path, "rb").read()
    assert data[:16] == MAGIC
    n = int.from_bytes(data[16:24], "little")
    text = data[56:56 + n]
    assert hashlib.sha256(text).digest() == data[24:56]
    return data, json.loads(text), -(-(56 + n) // 64) * 64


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


@pytest.mark.parametrize("damage", ["truncate", "garbage", "header", "empty"])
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
    elif damage == "header":   # one byte of the header's JSON
        i = 56 + data[56:].index(b'"tier"') + 2
        data = data[:i] + bytes([data[i] ^ 0x01]) + data[i + 1:]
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
    """Put ``arrays`` in place of the stored ones in the entry at ``path``, byte for byte
    at their offsets: the file stays whole, its header (key, the SHA-256 of each array)
    unchanged and matching its own checksum."""
    data, header, start = layout(path)
    data = bytearray(data)
    for name, a in arrays.items():
        spec = header["arrays"][name]
        raw = np.ascontiguousarray(a, dtype=spec["dtype"]).tobytes()
        assert len(raw) == spec["nbytes"]
        data[start + spec["offset"]:start + spec["offset"] + len(raw)] = raw
    open(path, "wb").write(bytes(data))
    assert layout(path)[1] == header


def test_an_entry_whose_arrays_do_not_match_its_checksums_is_rendered_again(cache):
    scene = lm.load_scene(SMALL)
    a = reference.render(scene, "exact", cache_dir=cache)
    (name,) = entries(cache)
    forged = a.image.copy()
    forged[a.coverage > 0] += 0.25                     # a plausible image, not the one its header describes
    forge(os.path.join(cache, name), image=forged)
    b = reference.render(scene, "exact", cache_dir=cache)
    with pytest.warns(UserWarning, match=r"corrupt reference cache entry .*checksum mismatch in 'image'"):
        image = b.image                                # read, checked, rejected: rendered again
    np.testing.assert_array_equal(image, a.image)
    assert entries(cache) == [name]                    # stored again, whole
    c = reference.render(scene, "exact", cache_dir=cache)
    assert c.cached
    np.testing.assert_array_equal(c.image, a.image)


def test_an_array_nobody_uses_is_never_read(cache):
    """Arrays are read and checked when first used: a forged variance goes unnoticed while
    only the image is used, and is rejected (the reference rendered again) once it is."""
    scene = lm.load_scene(SMALL)
    a = reference.render(scene, "physical", spp=8, cache_dir=cache, progress=False)
    (name,) = entries(cache)
    forge(os.path.join(cache, name), variance=a.variance * 2)
    b = reference.render(scene, "physical", spp=8, cache_dir=cache, progress=False)
    assert b.cached
    np.testing.assert_array_equal(b.image, a.image)                # no warning: the image is whole
    assert entries(cache) == [name]
    with pytest.warns(UserWarning, match=r"checksum mismatch in 'variance'"):
        variance = b.variance
    np.testing.assert_array_equal(variance, a.variance)            # the new render's, not the forged one
    np.testing.assert_array_equal(b.coverage, a.coverage)


def test_a_cached_reference_pickles_with_all_its_arrays(cache):
    scene = lm.load_scene(SMALL)
    a = reference.render(scene, "physical", spp=8, cache_dir=cache, progress=False)
    b = reference.render(scene, "physical", spp=8, cache_dir=cache, progress=False)
    data = pickle.dumps(b)                                  # reads every array now
    for name in entries(cache):
        os.unlink(os.path.join(cache, name))                # nothing left to read from
    c = pickle.loads(data)
    for k in ("image", "variance", "coverage", "defined", "objects"):
        np.testing.assert_array_equal(getattr(c, k), getattr(a, k))
    assert c.meta() == a.meta() and c.cached


def test_an_entry_written_for_another_key_is_rendered_again(cache):
    one = lm.load_scene(SMALL)
    other = lm.load_scene({**SMALL, "light_model": {"ambient": [0.1, 0.1, 0.1]}})
    a = reference.render(one, "exact", cache_dir=cache)
    b = reference.render(other, "exact", cache=False)
    assert a.key != b.key and not np.array_equal(a.image, b.image)
    # a's entry, whole and with matching checksums, under b's name
    shutil.copy(os.path.join(cache, f"{a.key}.entry"), os.path.join(cache, f"{b.key}.entry"))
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
    assert entries(cache) == sorted([f"{key}.entry", f"{ours.key}.entry"])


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


# ---- Its size: shadecmp cache list / size / clear / prune, and SHADECMP_CACHE_MAX ----------

def ambient(a):
    return lm.load_scene({**SMALL, "light_model": {"ambient": [a, a, a]}, "name": f"ambient-{a}"})


def plant(folder):
    """Files the cache did not write: a note, a file named like an entry that is not one, a
    sub-folder with a file. Returns their bytes by path."""
    os.makedirs(folder / "mine", exist_ok=True)
    files = {folder / "notes.txt": b"keep me",
             folder / ("0" * 64 + ".entry"): b"not an entry of the cache",
             folder / ("1" * 64 + ".npz"): b"not a zip either",
             folder / "mine" / "data.bin": os.urandom(64)}
    for path, data in files.items():
        path.write_bytes(data)
    return files


def assert_untouched(files):
    for path, data in files.items():
        assert path.read_bytes() == data, path


def cli(*args, env):
    from compare.cli import main

    with pytest.MonkeyPatch.context() as mp:
        for k, v in env.items():
            mp.setenv(k, v)
        return run_main(main, ["cache", *args])


def test_cache_commands_list_size_prune_and_clear_only_the_caches_entries(tmp_path):
    folder = tmp_path / "cache"
    refs = [reference.render(ambient(a), "exact", cache_dir=str(folder)) for a in (0.1, 0.2, 0.3)]
    planted = plant(folder)
    paths = [folder / f"{r.key}.entry" for r in refs]
    for age, path in zip((3000, 2000, 1000), paths):          # refs[0] the least recently used
        os.utime(path, (path.stat().st_atime, path.stat().st_mtime - age))
    sizes = [p.stat().st_size for p in paths]
    env = {"SHADECMP_CACHE": str(folder)}

    r = cli("list", env=env)
    assert r.returncode == 0, r.stderr
    lines = r.stdout.splitlines()
    assert lines[0].startswith(f"{folder}: 3 entries, ")
    assert [line.split()[-1] for line in lines[2:]] == [r.key[:12] for r in reversed(refs)]   # newest first
    assert [line.split()[-2] for line in lines[2:]] == ["ambient-0.3", "ambient-0.2", "ambient-0.1"]
    assert all(" exact " in line and " - " in line for line in lines[2:])                      # tier, no spp
    assert [line.split()[0:2] for line in lines[2:]] == [["17", "min"], ["33", "min"], ["50", "min"]]
    assert reference.cache.total_size(str(folder)) == sum(sizes)
    assert cli("size", env=env).stdout.startswith(f"{folder}: 3 entries, ")
    assert_untouched(planted)

    r = cli("prune", "--max-size", str(sizes[1] + sizes[2]), env=env)
    assert r.returncode == 0, r.stderr
    assert "removed 1 entries" in r.stdout and "2 left" in r.stdout
    assert [p.exists() for p in paths] == [False, True, True]            # the oldest went
    assert_untouched(planted)

    assert cli("prune", env=env).returncode == 2                         # no size given
    assert cli("prune", "--max-size", "two", env=env).returncode == 2

    r = run("cache", "clear", env=env)                                # the entry point, as a process
    assert r.returncode == 0 and "removed 2 entries" in r.stdout and "0 left" in r.stdout
    assert not any(p.exists() for p in paths)
    assert_untouched(planted)
    assert (folder / ".shadecmp").is_file()                              # still the cache's folder
    assert reference.cache.entries(str(folder)) == []


def test_cache_commands_refuse_a_folder_the_cache_did_not_make(tmp_path):
    folder = tmp_path / "mine"
    planted = plant(folder)
    for action in ("list", "size", "clear", "prune"):
        r = cli(action, "--max-size", "1", env={"SHADECMP_CACHE": str(folder)}) if action == "prune" else \
            cli(action, "--cache", str(folder), env={})
        assert r.returncode == 4, (action, r.stdout, r.stderr)
        assert "was not made by shadecmp" in r.stderr and r.stderr.count("\n") == 1
    assert_untouched(planted)
    assert sorted(p.name for p in folder.iterdir()) == sorted(["mine", "notes.txt", "0" * 64 + ".entry",
                                                               "1" * 64 + ".npz"])


def test_the_size_cap_removes_the_least_recently_used_entries_when_storing(tmp_path, monkeypatch):
    folder = tmp_path / "cache"
    first = reference.render(ambient(0.1), "exact", cache_dir=str(folder))
    planted = plant(folder)
    size = (folder / f"{first.key}.entry").stat().st_size
    monkeypatch.setenv("SHADECMP_CACHE_MAX", str(int(2.5 * size)))
    keys = [first.key]
    for a in (0.2, 0.3, 0.4):
        keys.append(reference.render(ambient(a), "exact", cache_dir=str(folder)).key)
        kept = [e.key for e in reference.cache.entries(str(folder))]
        assert kept == keys[-2:] if len(keys) > 2 else keys               # the two newest fit under the cap
        assert reference.cache.total_size(str(folder)) <= 2.5 * size
    assert reference.render(ambient(0.4), "exact", cache_dir=str(folder)).cached
    assert_untouched(planted)
    monkeypatch.setenv("SHADECMP_CACHE_MAX", "1")                          # smaller than one entry:
    keys.append(reference.render(ambient(0.5), "exact", cache_dir=str(folder)).key)
    assert [e.key for e in reference.cache.entries(str(folder))] == keys[-1:]   # the new one stays
    monkeypatch.setenv("SHADECMP_CACHE_MAX", "lots")
    with pytest.warns(UserWarning, match="SHADECMP_CACHE_MAX: expected a size"):
        assert reference.cache.max_size() is None
    assert_untouched(planted)


@pytest.mark.parametrize("text, size", [("2G", 2 << 30), ("1.5GB", 3 << 29), ("500M", 500 << 20), ("800k", 800 << 10),
                                        ("2 GiB", 2 << 30), ("123456", 123456), ("0", 0)])
def test_sizes_are_read_in_units_of_1024(text, size):
    assert reference.cache.parse_size(text) == size


@pytest.mark.parametrize("text", ["", "two", "2X", "-1G", "1e3"])
def test_a_size_that_is_not_one_is_refused(text):
    with pytest.raises(ValueError, match="a size such as 2G"):
        reference.cache.parse_size(text)


def test_an_entry_removed_before_its_arrays_are_read_is_rendered_again(cache):
    scene = lm.load_scene(SMALL)
    a = reference.render(scene, "exact", cache_dir=cache)
    b = reference.render(scene, "exact", cache_dir=cache)
    assert b.cached
    reference.cache.clear(cache)                             # another process clears the cache
    with pytest.warns(UserWarning, match="was removed before 'image' was read"):
        np.testing.assert_array_equal(b.image, a.image)
    assert entries(cache) == [f"{a.key}.entry"]               # rendered and stored again
