"""Fuzzing the scene and mesh loaders: random bytes and mutated valid files give only the
documented error (SceneError: one message naming the source, the field and the rule).

Deterministic: a seeded generator for the mutations, ``derandomize=True`` for hypothesis.
"""

from __future__ import annotations

import random
import re
import signal
import subprocess
import sys
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import plyfile
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as hs

import localmodel as lm
from localmodel import SceneError
from localmodel.geometry import load_mesh

SETTINGS = dict(derandomize=True, deadline=None, database=None, suppress_health_check=[HealthCheck.too_slow])
SCENES = Path(lm.__file__).parent / "scenes"

TETRA = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], float)
TETRA_FACES = [[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]]


def write_ply(path: Path, text: bool) -> bytes:
    v = np.empty(4, dtype=[("x", "f4"), ("y", "f4"), ("z", "f4")])
    v["x"], v["y"], v["z"] = TETRA.T
    f = np.empty(4, dtype=[("vertex_indices", "i4", (3,))])
    f["vertex_indices"] = TETRA_FACES
    plyfile.PlyData([plyfile.PlyElement.describe(v, "vertex"), plyfile.PlyElement.describe(f, "face")],
                    text=text).write(str(path))
    return path.read_bytes()


OBJ = b"# tetra\nv 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nvn 0 0 -1\nf 1//1 3//1 2//1\nf 1 2 4\nf 1 4 3\nf 2 3 4\n"
TOKENS = [b"nan", b"inf", b"-inf", b"1e400", b"-1", b"0", b"99999999999999999999999999", b"1e-320", b'"x"',
          b"[]", b"{}", b"true", b"1e308", b"4294967297", b"2147483648", b"-0"]


@contextmanager
def time_limit(seconds: int):
    """Fail (instead of hanging) when a loader takes too long on one input."""
    def handler(*_):
        raise TimeoutError(f"a loader took more than {seconds} s")
    old = signal.signal(signal.SIGALRM, handler)
    signal.alarm(seconds)
    try:
        yield
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old)


def mutate(rng: random.Random, data: bytes) -> bytes:
    out = bytearray(data)
    for _ in range(rng.randint(1, 4)):
        op = rng.randrange(7)
        if op == 0 and out:                                   # flip a byte
            out[rng.randrange(len(out))] = rng.randrange(256)
        elif op == 1 and out:                                 # truncate
            del out[rng.randrange(len(out)):]
        elif op == 2:                                         # replace a number by a nasty token
            nums = list(re.finditer(rb"-?\d+(\.\d+)?(e-?\d+)?", bytes(out)))
            if nums:
                m = rng.choice(nums)
                out[m.start():m.end()] = rng.choice(TOKENS)
        elif op == 3:                                         # insert random bytes
            i = rng.randrange(len(out) + 1)
            out[i:i] = bytes(rng.randrange(256) for _ in range(rng.randint(1, 8)))
        elif op in (4, 5):                                    # duplicate or delete a line
            lines = bytes(out).split(b"\n")
            i = rng.randrange(len(lines))
            if op == 4:
                lines.insert(i, lines[rng.randrange(len(lines))])
            elif len(lines) > 1:
                del lines[i]
            out = bytearray(b"\n".join(lines))
        elif out:                                             # overwrite a run of bytes
            i = rng.randrange(len(out))
            j = min(len(out), i + rng.randint(1, 20))
            out[i:j] = bytes(rng.randrange(256) for _ in range(j - i))
    return bytes(out)


def only_scene_errors(load, path: Path):
    """Run a loader; it may succeed or raise SceneError naming the file; nothing else."""
    try:
        with time_limit(10):
            load(str(path))
    except SceneError as e:
        assert str(e).startswith(str(path)) or str(e).startswith(e.source), str(e)
        assert e.rule and "\n" not in str(e).strip().split(": ", 1)[0]
        return e
    return None


@pytest.fixture(scope="module")
def seeds(tmp_path_factory):
    d = tmp_path_factory.mktemp("seeds")
    return {".ply": [write_ply(d / "a.ply", True), write_ply(d / "b.ply", False)], ".obj": [OBJ]}


@pytest.mark.parametrize("ext", [".ply", ".obj"])
def test_mutated_mesh_files_give_only_scene_errors(tmp_path, seeds, ext):
    rng = random.Random(f"mesh{ext}")
    errors = 0
    for k in range(300):
        path = tmp_path / f"m{k % 7}{ext}"
        path.write_bytes(mutate(rng, rng.choice(seeds[ext])))
        errors += only_scene_errors(load_mesh, path) is not None
    assert errors > 30          # the mutations do break files


def test_mutated_scene_files_give_only_scene_errors(tmp_path, seeds):
    (tmp_path / "a.ply").write_bytes(seeds[".ply"][0])
    (tmp_path / "c.obj").write_bytes(OBJ)
    texts = [p.read_bytes() for p in sorted(SCENES.glob("*.toml"))]
    texts += [b'[[lights]]\nposition = [1.0, 1.0, 1.0, 0.0]\nspot_cutoff = 30.0\nspot_direction = [0.0, 0.0, -1.0]\n'
              b'[[objects]]\nshape = "mesh"\npath = "a.ply"\n[[objects]]\nshape = "mesh"\npath = "c.obj"\n'
              b'transform = [{ scale = [2.0, 2.0, 2.0] }, { rotate = [30.0, 0.0, 1.0, 0.0] }]\n',
              b'[camera]\nwidth = 64\nheight = 48\n[options]\nextended = true\n[[objects]]\nshape = "torus"\n'
              b'sides = 8\nrings = 8\n[objects.material]\nshininess = 1000.0\n']
    rng = random.Random("scenes")
    errors = 0
    for k in range(400):
        path = tmp_path / "s.toml"
        path.write_bytes(mutate(rng, rng.choice(texts)))
        errors += only_scene_errors(lm.load_scene, path) is not None
    assert errors > 50


@settings(max_examples=150, **SETTINGS)
@given(data=hs.binary(max_size=400), ext=hs.sampled_from([".ply", ".obj", ".toml"]),
       ply_header=hs.booleans())
def test_random_bytes_give_only_scene_errors(tmp_path_factory, data, ext, ply_header):
    path = tmp_path_factory.mktemp("bytes") / f"x{ext}"
    if ext == ".ply" and ply_header:
        data = b"ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\n" + data
    path.write_bytes(data)
    only_scene_errors(lm.load_scene if ext == ".toml" else load_mesh, path)


VALUES = hs.one_of(hs.none(), hs.booleans(), hs.integers(-2 ** 70, 2 ** 70), hs.floats(allow_nan=True),
                   hs.text(max_size=5), hs.lists(hs.floats(-1e3, 1e3), max_size=5),
                   hs.dictionaries(hs.text(max_size=4), hs.integers(), max_size=2))


def _paths(node, prefix=()):
    if isinstance(node, dict):
        for k, v in node.items():
            yield prefix + (k,)
            yield from _paths(v, prefix + (k,))
    elif isinstance(node, list):
        for i, v in enumerate(node):
            yield prefix + (i,)
            yield from _paths(v, prefix + (i,))


@settings(max_examples=150, **SETTINGS)
@given(name=hs.sampled_from(sorted(p.stem for p in SCENES.glob("*.toml"))), pick=hs.integers(0, 10 ** 6),
       value=VALUES, delete=hs.booleans())
def test_mutated_scene_dicts_give_only_scene_errors(name, pick, value, delete):
    doc = lm.load_scene(name).document
    paths = list(_paths(doc))
    path = paths[pick % len(paths)]
    node = doc
    for k in path[:-1]:
        node = node[k]
    if delete and isinstance(node, dict):
        del node[path[-1]]
    else:
        node[path[-1]] = value
    try:
        with time_limit(10):
            lm.load_scene(doc)
    except SceneError as e:
        assert e.source == "<dict>" and e.rule


# ---- The bad inputs, one message each (source, field, rule) -------------------------------

def scene_file(tmp_path, text: str) -> Path:
    p = tmp_path / "scene.toml"
    p.write_text(text)
    return p


OBJ_SPHERE = '[[objects]]\nshape = "sphere"\n'
BAD = [
    ("malformed_toml", "[camera\nwidth = 3\n", "", "malformed TOML"),
    ("deeply_nested_toml", "a = " + "[" * 2000 + "]" * 2000 + "\n", "", "nested too deeply"),
    ("unknown_key", "[camera]\nwidht = 3\n" + OBJ_SPHERE, "camera.widht", "did you mean 'width'"),
    ("wrong_type", '[camera]\nwidth = "big"\n' + OBJ_SPHERE, "camera.width", "must be a number"),
    ("nan", "[camera]\nfovy = nan\n" + OBJ_SPHERE, "camera.fovy", "must be finite"),
    ("inf", "[[lights]]\nposition = [inf, 0.0, 1.0]\n" + OBJ_SPHERE, "lights[0].position[0]", "must be finite"),
    ("huge_integer", "[camera]\nwidth = 1" + "0" * 400 + "\n" + OBJ_SPHERE, "camera.width", "must be finite"),
    ("out_of_range", "[[lights]]\nspot_cutoff = 95.0\n" + OBJ_SPHERE, "lights[0].spot_cutoff", "[0, 90] or equal 180"),
    ("shininess_range", OBJ_SPHERE + "[objects.material]\nshininess = 129.0\n", "objects[0].material.shininess",
     "options.extended = true"),
    ("empty_scene", "[camera]\nwidth = 8\n", "objects", "at least one object"),
    ("zero_size_image", "[camera]\nwidth = 0\n" + OBJ_SPHERE, "camera.width", "in [1, 16384]"),
    ("zero_spot_direction", "[[lights]]\nspot_cutoff = 30.0\nspot_direction = [0.0, 0.0, 0.0]\n" + OBJ_SPHERE,
     "lights[0].spot_direction", "needs a nonzero direction"),
    ("zero_direction", "[[lights]]\nposition = [0.0, 0.0, 0.0, 0.0]\n" + OBJ_SPHERE, "lights[0].position",
     "needs a nonzero direction"),
    ("tessellation", OBJ_SPHERE + "slices = 100000\nstacks = 100000\n", "objects[0].slices", "at most 268435456"),
    ("singular_transform", OBJ_SPHERE + "transform = [{ scale = [1.0, 0.0, 1.0] }]\n", "objects[0].transform",
     "must be invertible"),
    ("extreme_scale", OBJ_SPHERE + "transform = [{ scale = [1e-30, 1e-30, 1e-30] }]\n", "objects[0].transform",
     "[2^-60, 2^60]"),
    ("too_far", OBJ_SPHERE + "transform = [{ translate = [1e30, 0.0, 0.0] }]\n", "objects[0]", "within 2^60"),
    ("all_zero_attenuation", "[[lights]]\nattenuation = [0.0, 0.0, 0.0]\n" + OBJ_SPHERE, "lights[0].attenuation",
     "must not all be zero"),
    ("missing_mesh", '[[objects]]\nshape = "mesh"\npath = "nope.ply"\n', "objects[0].path", "mesh file not found"),
]


@pytest.mark.parametrize("text, field, rule", [b[1:] for b in BAD], ids=[b[0] for b in BAD])
def test_bad_scene_files_get_one_message_naming_source_field_and_rule(tmp_path, text, field, rule):
    p = scene_file(tmp_path, text)
    with pytest.raises(SceneError) as info:
        lm.load_scene(str(p))
    e = info.value
    assert e.source == str(p) and e.field == field and rule in e.rule, str(e)
    assert str(e).count("\n") == 0


def _mesh_scene(tmp_path, data: bytes, ext=".ply") -> Path:
    (tmp_path / f"m{ext}").write_bytes(data)
    return scene_file(tmp_path, f'[[objects]]\nshape = "mesh"\npath = "m{ext}"\n')


def test_truncated_ply_names_the_file(tmp_path, seeds):
    p = _mesh_scene(tmp_path, seeds[".ply"][1][:-7])
    with pytest.raises(SceneError) as info:
        lm.load_scene(str(p))
    assert info.value.field == "objects[0].path" and "malformed mesh file" in info.value.rule
    assert str(tmp_path / "m.ply") in info.value.rule


def test_ply_declaring_more_rows_than_the_file_holds_is_refused_before_allocating(tmp_path):
    head = (b"ply\nformat binary_little_endian 1.0\nelement vertex 1000000000000\nproperty float x\n"
            b"property float y\nproperty float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n")
    p = _mesh_scene(tmp_path, head + b"\0" * 12)
    with pytest.raises(SceneError) as info:
        with time_limit(5):
            lm.load_scene(str(p))
    assert "declares 1000000000000 rows" in info.value.rule


def test_nan_vertices_and_out_of_range_faces_in_files_are_refused(tmp_path):
    p = _mesh_scene(tmp_path, b"v 0 0 0\nv nan 0 0\nv 0 1 0\nf 1 2 3\n", ".obj")
    with pytest.raises(SceneError) as info:
        lm.load_scene(str(p))
    assert "m.obj: line 2: a vertex needs 3 finite numbers" in info.value.rule
    p = _mesh_scene(tmp_path, b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 9\n", ".obj")
    with pytest.raises(SceneError) as info:
        lm.load_scene(str(p))
    assert "m.obj: line 4: a face names a vertex that no 'v' line defines" in info.value.rule
    p = _mesh_scene(tmp_path, b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 99999999999999999999999\n", ".obj")
    with pytest.raises(SceneError) as info:
        lm.load_scene(str(p))
    assert info.value.field == "objects[0].path"


def test_cli_bad_input_exits_2_without_traceback_and_leaves_no_output(tmp_path):
    p = scene_file(tmp_path, "[camera]\nwidth = 0\n" + OBJ_SPHERE)
    out = tmp_path / "x.png"
    r = subprocess.run([sys.executable, "-m", "compare.cli", "render", str(p), "-o", str(out)],
                       capture_output=True, text=True)
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert f"{p}: camera.width: must be an integer in [1, 16384] (got 0)" in r.stderr
    assert not out.exists()
