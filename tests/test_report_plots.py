"""compare.report.plots: error maps with colour bars, written whole or not at all."""

from __future__ import annotations

import matplotlib.image
import numpy as np
import pytest

from compare.report.plots import error_map
from localmodel.errors import FileError


def test_error_map_writes_a_readable_png_with_grey_for_nan(tmp_path):
    values = np.random.default_rng(0).random((20, 20))
    holes = values.copy()
    holes[:, :10] = np.nan
    path = error_map(tmp_path / "holes.png", holes, title="ΔE00", label="ΔE00")
    assert path == str(tmp_path / "holes.png")
    full = error_map(tmp_path / "full.png", values, title="ΔE00", label="ΔE00")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["full.png", "holes.png"]

    def grey_pixels(png) -> int:
        rgb = matplotlib.image.imread(png)[..., :3]
        grey = np.all(np.abs(rgb - 0.5) < 0.01, axis=2)
        return int(grey.sum())

    image = matplotlib.image.imread(path)
    assert image.shape == (378, 504, 4)   # 5.6 x 4.2 in at 90 dpi
    # half the map is NaN: tens of thousands of grey pixels; without NaN only antialiased text
    assert grey_pixels(path) > 5000
    assert grey_pixels(full) < 500


def test_error_map_symmetric_draws_a_signed_map(tmp_path):
    values = np.linspace(-0.3, 0.1, 16).reshape(4, 4)
    path = error_map(tmp_path / "relative.png", values, title="relative luminance",
                           label="(Y − Y_ref) / (|Y_ref| + ε)", symmetric=True)
    assert matplotlib.image.imread(path).shape == (378, 504, 4)


def test_error_map_into_a_missing_folder_raises_and_leaves_nothing(tmp_path):
    with pytest.raises(FileError, match="No such file or directory"):
        error_map(tmp_path / "missing" / "map.png", np.zeros((4, 4)), title="t", label="l")
    assert list(tmp_path.iterdir()) == []


def test_error_map_that_fails_midway_leaves_no_partial_file(tmp_path, monkeypatch):
    from matplotlib.figure import Figure

    def fail(self, f, **kwargs):
        with open(f, "wb") as out:
            out.write(b"\x89PNG partial")
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(Figure, "savefig", fail)
    with pytest.raises(FileError, match=r"cannot write .*map.png: No space left on device"):
        error_map(tmp_path / "map.png", np.zeros((4, 4)), title="t", label="l")
    assert list(tmp_path.iterdir()) == []
