"""Golden images of shadecmp's built-in scenes, checked by ``tests/test_golden.py``.

Each built-in scene at 40x40 pixels (same fovy and aspect, so the same framing) and at
reduced tessellation, rendered flat, Gouraud and Phong (``localmodel.render``, float32,
pixel centres) and as the exact reference (``reference.render(scene, "exact")``, float64
stored as float32): 20 float32 ``.npy`` files of 19 KB, about 390 KB in all. ``.npy``
rather than EXR because the repository's ``.gitignore`` ignores ``*.exr``.

Regenerate all of them::

    python tests/golden/make_golden.py

``pytest -p compare.regression.pytest_plugin --update-references tests/test_golden.py`` rewrites
the ones that fail with the same bytes (both write with
:func:`compare.regression.testing.write_reference` the image :func:`render` returns).
"""

from __future__ import annotations

import os
import sys

import numpy as np

import localmodel as lm
import reference
from compare.regression.testing import write_reference

FOLDER = os.path.dirname(os.path.abspath(__file__))
SIZE = 40
MODES = ("flat", "gouraud", "phong", "exact")

TESSELLATION = {
    "seed-example-1": {"sides": 24.0, "rings": 24.0},        # torus, 800x800 in the scene
    "seed-example-2": {"slices": 16.0, "stacks": 16.0},      # sphere, 400x400
    "seed-coefficients": {"slices": 12.0, "stacks": 12.0},   # nine spheres, 48x48
    "seed-light-frames": {},                                 # its sphere's 64x64 is no parameter: edited below
    "teapot": {"grid": 8.0},                                 # glutSolidTeapot, freeglut's grid (3,136 triangles)
}
"""``$parameter`` values of each built-in scene; scenes without a tessellation parameter
have their literal ``slices``/``stacks`` above 16 set to 16 in the document."""

CASES = [(scene, mode) for scene in sorted(TESSELLATION) for mode in MODES]


def golden_scene(name: str) -> lm.Scene:
    """The built-in scene ``name`` at SIZE x SIZE pixels and reduced tessellation."""
    scene = lm.load_scene(name, **TESSELLATION[name])
    doc = scene.document
    doc["camera"]["width"] = doc["camera"]["height"] = SIZE
    for obj in doc.get("objects", []):
        for key in ("slices", "stacks", "sides", "rings"):
            if isinstance(obj.get(key), (int, float)) and obj[key] > 16:
                obj[key] = 16
    return scene.edited(doc)


def render(name: str, mode: str) -> np.ndarray:
    """The golden image of ``name`` in ``mode`` (flat, gouraud, phong or exact), float32."""
    scene = golden_scene(name)
    if mode == "exact":
        image = reference.render(scene, "exact", cache=False).image
    else:
        image = lm.render(scene, mode=mode)
    return np.asarray(image, dtype=np.float32)


def path(name: str, mode: str) -> str:
    """Where the golden image of ``name`` in ``mode`` lives."""
    return os.path.join(FOLDER, f"{name}-{mode}.npy")


def main(argv: list[str] | None = None) -> int:
    total = 0
    for name, mode in CASES:
        write_reference(path(name, mode), render(name, mode))
        size = os.path.getsize(path(name, mode))
        total += size
        print(f"{path(name, mode)}: {size} bytes")
    print(f"{len(CASES)} files, {total / 1024:.0f} KiB")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
