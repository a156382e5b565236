"""Which OBJ reader: tinyobjloader (through localmodel.wavefront) or trimesh, on the cases
that tell them apart, side by side in one run.

Each case is a small OBJ written here with its expected triangles (the corner positions
of each face, written out in the positive-index form); a reader's answer is ``right``
(the same triangles, in any vertex numbering), ``refused`` (an error: right only for a
malformed file), ``wrong`` (other triangles) or ``crash`` (an exception that is not a
clean refusal of a malformed file). trimesh is not a dependency of shadecmp:

    pip install trimesh
    python benchmarks/obj_readers.py
"""

from __future__ import annotations

import os
import sys
import tempfile

import numpy as np

from localmodel import wavefront

# (name, OBJ text, expected triangles as corner positions, or None: malformed, must be refused)
BLOCKS = [((0, 0, 0), (1, 0, 0), (0, 1, 0)), ((0, 0, 2), (1, 0, 2), (0, 1, 2)), ((0, 0, 4), (1, 0, 4), (0, 1, 4))]
CASES = [
    ("relative indices after each block of v (the Cornell box's layout)",
     "".join("".join(f"v {x} {y} {z}\n" for x, y, z in b) + "f -3 -2 -1\n" for b in BLOCKS), BLOCKS),
    ("relative normal indices (f -3//-1 -2//-1 -1//-1)",
     "".join("".join(f"v {x} {y} {z}\n" for x, y, z in b) + "vn 0 0 1\nf -3//-1 -2//-1 -1//-1\n" for b in BLOCKS),
     BLOCKS),
    ("positive indices", "".join(f"v {x} {y} {z}\n" for b in BLOCKS for x, y, z in b)
     + "".join(f"f {3 * k + 1} {3 * k + 2} {3 * k + 3}\n" for k in range(3)), BLOCKS),
    ("index 0 (f 0 1 2: malformed)", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 0 1 2\n", None),
    ("corners with and without a normal (f 1//1 2 3)", "v 0 0 0\nv 1 0 0\nv 0 1 0\nvn 0 0 1\nf 1//1 2 3\n",
     [BLOCKS[0]]),
]


def tinyobjloader_(path: str):
    obj = wavefront.read_obj(path)
    starts = np.concatenate([[0], np.cumsum(obj.face_sizes)[:-1]])
    return [tuple(map(tuple, obj.positions[obj.corners[s:s + 3]])) for s in starts]


def trimesh_(path: str):
    import trimesh
    m = trimesh.load(path, force="mesh", process=False, maintain_order=True)
    return [tuple(map(tuple, m.vertices[f])) for f in m.faces]


def _key(tri) -> tuple:
    """A triangle up to a rotation of its corners (the winding kept)."""
    tri = [tuple(float(c) for c in p) for p in tri]
    k = tri.index(min(tri))
    return tuple(tri[k:] + tri[:k])


def verdict(reader, text: str, expected) -> str:
    with tempfile.TemporaryDirectory() as d:
        path = os.path.join(d, "case.obj")
        with open(path, "w") as fh:
            fh.write(text)
        try:
            got = reader(path)
        except wavefront.ObjSyntaxError as e:
            return "refused" + ("" if expected is None else f" ({e.rule})")
        except Exception as e:  # noqa: BLE001 - what a reader raises is what is measured
            return f"{'refused' if expected is None else 'crash'} ({type(e).__name__}: {str(e)[:60]})"
    if expected is None:
        return "wrong (read a malformed file)"
    return "right" if sorted(map(_key, got)) == sorted(map(_key, expected)) else f"wrong ({len(got)} faces)"


def main() -> int:
    readers = [("tinyobjloader", tinyobjloader_)]
    try:
        import trimesh
        readers.append((f"trimesh {trimesh.__version__}", trimesh_))
    except ImportError:
        print("trimesh is not installed (pip install trimesh): tinyobjloader alone", file=sys.stderr)
    for name, text, expected in CASES:
        print(name)
        for rname, reader in readers:
            print(f"  {rname:16s} {verdict(reader, text, expected)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
