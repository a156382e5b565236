"""The shadecmp command line: render and scenes (exit 2 with one line on bad input).

``run`` starts ``python -m compare.cli``; ``run_here`` calls ``compare.cli.main`` in this
process (tests/cli_in_process.py), for the variants of a behaviour a process has shown."""

from __future__ import annotations

import subprocess
import sys

import numpy as np

from cli_in_process import run_main
from localmodel.imageio import read_image


def run(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "compare.cli", *args], capture_output=True, text=True, cwd=cwd)


def run_here(*args, cwd=None):
    from compare.cli import main

    return run_main(main, args, cwd)


def test_render_writes_a_linear_exr_and_an_srgb_png(tmp_path):
    exr, png = tmp_path / "a.exr", tmp_path / "a.png"
    r = run("render", "seed-example-2", "--mode", "gouraud", "--set", "slices=24", "--set", "stacks=24", "-o", str(exr))
    assert r.returncode == 0, r.stderr
    r = run_here("render", "seed-example-2", "--mode", "gouraud", "--set", "slices=24", "--set", "stacks=24", "-o",
                 str(png))
    assert r.returncode == 0, r.stderr
    lin, dec = read_image(str(exr)), read_image(str(png))   # dec: the PNG decoded to linear
    assert lin.shape == dec.shape == (500, 500, 3)
    assert lin.max() > 0.5

    def srgb(x):  # IEC 61966-2-1 encoding
        x = np.clip(x, 0, 1)
        return np.where(x <= 0.0031308, 12.92 * x, 1.055 * x ** (1 / 2.4) - 0.055)

    # the PNG holds the sRGB encoding of the linear image, rounded to 8 bits
    assert np.abs(srgb(lin) * 255 - srgb(dec) * 255).max() <= 1.0
    # and not the linear values themselves
    assert np.abs(lin - dec).max() < 0.01 and np.abs(srgb(lin) - lin).max() > 0.1


def test_bad_parameter_exits_2_without_traceback(tmp_path):
    r = run("render", "seed-example-2", "--set", "spin_angel=3", "-o", str(tmp_path / "x.png"))
    assert r.returncode == 2
    assert "Traceback" not in r.stderr
    assert "parameters.spin_angel" in r.stderr and "spin_angle" in r.stderr
    assert not (tmp_path / "x.png").exists()


def test_unwritable_output_exits_2(tmp_path):
    r = run_here("render", "seed-example-2", "-o", str(tmp_path / "missing" / "x.png"))
    assert r.returncode == 2 and "does not exist" in r.stderr


def test_scenes_lists_the_builtins_with_parameters():
    r = run_here("scenes")
    assert r.returncode == 0
    for name in ("seed-example-1", "seed-example-2", "seed-coefficients", "seed-light-frames"):
        assert name in r.stdout
    assert "spin_angle=0" in r.stdout


def test_version_prints_the_installed_version_through_the_console_script_and_python_m_compare():
    import os
    from importlib.metadata import version

    want = f"shadecmp {version('shadecmp')}"
    script = os.path.join(os.path.dirname(sys.executable), "shadecmp")
    assert os.path.isfile(script), f"the console script is not beside {sys.executable}"
    for argv in ([script, "--version"], [sys.executable, "-m", "compare", "--version"]):
        r = subprocess.run(argv, capture_output=True, text=True)
        assert r.returncode == 0, r.stderr
        assert r.stdout.strip() == want, argv


def test_python_m_compare_runs_the_same_command_line_with_its_exit_statuses():
    r = subprocess.run([sys.executable, "-m", "compare", "scenes"], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert "seed-example-2" in r.stdout and "seed-light-frames" in r.stdout
    r = subprocess.run([sys.executable, "-m", "compare", "render", "no-such-scene", "-o", "x.png"],
                       capture_output=True, text=True)
    assert r.returncode == 2 and "Traceback" not in r.stderr and "no-such-scene" in r.stderr
