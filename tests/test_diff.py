"""shadecmp diff: idiff's summary and exit codes, the per-pixel metrics, and the z-test
against a physical reference's variance (docs/design.md §5, "Regression use")."""

from __future__ import annotations

import json
import math
import os
import re
import struct
import subprocess
import sys
import zlib

import numpy as np
import pytest
from scipy import stats

import localmodel as lm
import reference
from cli_in_process import run_main
from colour_by_hand import de2000_by_hand
from compare import metrics as cm
from compare.metrics import pixel_errors
from compare.regression.diff import EXIT_FAIL, EXIT_FILE, EXIT_PASS, EXIT_SIZE, EXIT_WARN, SizeMismatch, diff_images
from compare.regression.ztest import z_test
from localmodel.imageio import read_image as load_image
from localmodel.imageio import write_image as save_image


def run_process(*args, cwd=None):
    """``shadecmp diff ...`` (as ``python -m compare diff``), a process of its own."""
    return subprocess.run([sys.executable, "-m", "compare", "diff", *map(str, args)], capture_output=True,
                          text=True, cwd=cwd)


def run(*args, cwd=None):
    """``shadecmp diff ...`` through ``compare.cli.main`` in this process (tests/cli_in_process.py)."""
    from compare.cli import main

    return run_main(main, ["diff", *args], cwd)


def write_png(path, values, bitdepth):
    """A PNG written by hand (not by Mitsuba): 8- or 16-bit RGB of unsigned integers."""
    h, w, _ = values.shape
    dtype = ">u2" if bitdepth == 16 else "u1"
    raw = b"".join(b"\x00" + values[y].astype(dtype).tobytes() for y in range(h))

    def chunk(kind, data):
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)

    with open(path, "wb") as f:
        f.write(b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, bitdepth, 2, 0, 0, 0))
                + chunk(b"IDAT", zlib.compress(raw)) + chunk(b"IEND", b""))


def srgb_decode(encoded):
    """IEC 61966-2-1: encoded value in [0, 1] -> linear."""
    return np.where(encoded <= 0.04045, encoded / 12.92, ((encoded + 0.055) / 1.055) ** 2.4)


def ramp(h=16, w=16):
    y, x = np.mgrid[0:h, 0:w]
    return np.stack([x / (w - 1), y / (h - 1), 0.25 + 0.5 * (x + y) / (h + w - 2)], axis=2)


# ---- The summary and the per-pixel errors -----------------------------------------------


def test_summary_is_idiffs_mean_rms_psnr_and_max_error():
    """idiff's summary over every compared channel value: mean |d|, sqrt(mean d²),
    20·log10(1/RMS) and the largest |d| with its pixel (x, y), computed here by hand."""
    rng = np.random.default_rng(3)
    ref = ramp(16, 20)
    test = np.clip(ref + rng.normal(0.0, 0.01, ref.shape), 0.0, 1.0)
    test[5, 13, 1] = ref[5, 13, 1] + 0.2                  # the largest error, at x = 13, y = 5
    r = diff_images(test, ref)
    d = test - ref
    rms = math.sqrt(float(np.mean(d * d)))
    assert r.pixels == 320
    assert r.mean_error == pytest.approx(float(np.mean(np.abs(d))), rel=1e-12)
    assert r.rms_error == pytest.approx(rms, rel=1e-12)
    assert r.psnr == pytest.approx(20 * math.log10(1 / rms), rel=1e-12)
    assert r.max_error == pytest.approx(0.2, rel=1e-9)
    assert r.max_error_xy == [13, 5]                       # (x, y): column, then row
    text = r.summary().splitlines()
    assert text[0] == 'Comparing "test" and "reference"'
    assert f"  Mean error = {np.mean(np.abs(d)):.6g}" in text and f"  RMS error = {rms:.6g}" in text
    assert f"  Peak SNR = {20 * math.log10(1 / rms):.6g}" in text
    assert any(s.startswith(f"  Max error = {0.2:.6g} @ (13, 5, G)  values are ") for s in text), text
    assert text[-1] == "FAILURE"                           # idiff's default fail threshold is 1e-6


def test_rmse_error_of_a_pixel_is_its_largest_channel_difference():
    ref = np.zeros((3, 4, 3))
    test = ref.copy()
    test[1, 2] = [0.01, -0.05, 0.02]
    e = pixel_errors(test, ref, "rmse")
    assert e[1, 2] == pytest.approx(0.05) and np.count_nonzero(e) == 1
    r = diff_images(test, ref, fail=0.04)
    assert r.max_error_xy == [2, 1] and r.max_error_values == [[0.01, -0.05, 0.02], [0.0, 0.0, 0.0]]
    assert r.thresholds["fail"]["pixels"] == 1 and r.status == "FAILURE"
    assert diff_images(test, ref, fail=0.05, warn=0.05).status == "PASS"   # over means > T, as idiff


def test_relmse_smape_and_relative_errors_follow_their_formulas():
    eps = cm.EPSILON
    ref = np.array([[[0.5, 0.2, 0.1], [1.0, 1.0, 1.0]]])
    test = np.array([[[0.6, 0.2, 0.1], [1.0, 0.5, 1.0]]])
    assert pixel_errors(test, ref, "relmse")[0].tolist() == pytest.approx(
        [0.1**2 / (0.25 + eps), 0.5**2 / (1.0 + eps)])
    assert pixel_errors(test, ref, "smape")[0].tolist() == pytest.approx(
        [2 * 0.1 / (1.1 + eps), 2 * 0.5 / (1.5 + eps)])
    Y = cm.SRGB_COLOURSPACE.matrix_RGB_to_XYZ[1]
    rel = abs(test[0, 1] @ Y - ref[0, 1] @ Y) / (abs(ref[0, 1] @ Y) + eps)
    assert pixel_errors(test, ref, "relative")[0, 1] == pytest.approx(rel)


def flip_by_hand(test, ref, mode):
    """FLIP's map from NVIDIA's flip-evaluator itself (its implementation is FLIP's
    definition; there is no second one to check against): the reference first, linear
    input (inputsRGB False), LDR values clipped to [0, 1]."""
    import flip_evaluator

    if mode == "LDR":
        test, ref = np.clip(test, 0, 1), np.clip(ref, 0, 1)
    flip_map, _, _ = flip_evaluator.evaluate(np.ascontiguousarray(ref, np.float32),
                                             np.ascontiguousarray(test, np.float32), mode, inputsRGB=False,
                                             applyMagma=False, computeMeanError=False, parameters={})
    return np.asarray(flip_map, np.float64).reshape(ref.shape[:2])


def test_flip_and_de2000_errors_follow_their_definitions():
    rng = np.random.default_rng(5)
    ref = ramp(24, 28)
    test = np.clip(ref + rng.normal(0.0, 0.05, ref.shape), 0.0, 1.0)
    de = de2000_by_hand(test, ref)
    np.testing.assert_allclose(pixel_errors(test, ref, "de2000"), de, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(pixel_errors(test, ref, "flip"), flip_by_hand(test, ref, "LDR"), rtol=1e-6)
    r = diff_images(test, ref, metric="de2000", fail=cm.JND_CIEDE2000, failpercent=100.0)
    assert r.metric_mean == pytest.approx(np.mean(de), rel=1e-9)
    assert r.thresholds["fail"]["pixels"] == int(np.sum(de > 2.3)) > 0
    # HDR values switch FLIP to HDR-FLIP.
    np.testing.assert_allclose(pixel_errors(4 * test, 4 * ref, "flip"), flip_by_hand(4 * test, 4 * ref, "HDR"),
                               rtol=1e-6)


def test_failpercent_allows_exactly_that_share_and_hardfail_overrides_it():
    ref = np.zeros((10, 10, 3))
    test = ref.copy()
    test.reshape(-1, 3)[:5] = 0.1                           # 5 of 100 pixels off by 0.1
    assert diff_images(test, ref, fail=0.01, failpercent=5.0).status == "WARNING"   # idiff's warn=1e-6
    assert diff_images(test, ref, fail=0.01, failpercent=5.0, warn=0.5).status == "PASS"
    assert diff_images(test, ref, fail=0.01, failpercent=4.0).status == "FAILURE"
    r = diff_images(test, ref, fail=0.01, failpercent=5.0, hardfail=0.05)
    assert r.status == "FAILURE" and "hard limit" in r.reasons[0]
    w = diff_images(test, ref, fail=0.5, warn=0.01, warnpercent=4.0)
    assert (w.status, w.exit_code) == ("WARNING", EXIT_WARN)
    assert diff_images(test, ref, fail=0.5, warn=0.01, warnpercent=5.0).status == "PASS"


def test_nan_in_both_images_is_left_out_and_nan_in_one_is_a_failure():
    ref = ramp(8, 8)
    test = ref.copy()
    ref[0, 0] = test[0, 0] = np.nan                         # undefined in both: not compared
    r = diff_images(test, ref)
    assert (r.status, r.pixels, r.undefined_pixels) == ("PASS", 63, 1)
    test[3, 5, 1] = np.nan                                  # in only one
    r = diff_images(test, ref, fail=math.inf, warn=math.inf, failpercent=100.0)
    assert r.status == "FAILURE" and r.nonfinite_mismatch == 1 and r.nonfinite_first_xy == [5, 3]
    ref2 = ref.copy()
    ref2[6, 6, 2] = np.inf                                  # Inf counts the same way
    assert diff_images(ref.copy(), ref2, failpercent=100.0).nonfinite_mismatch == 1


def test_size_mismatch_is_its_own_error():
    with pytest.raises(SizeMismatch, match="16x16, 3 channels.*8x8, 3 channels"):
        diff_images(np.zeros((16, 16, 3)), np.zeros((8, 8, 3)))


# ---- The z-test: its arithmetic on Gaussian noise -----------------------------------------


def test_sidak_per_pixel_level_and_critical_z():
    ref = np.zeros((20, 50, 1))
    r = z_test(ref, ref, np.ones_like(ref), alpha=0.01)
    assert r.pixels_tested == 1000 and r.passed and r.p_value == 1.0
    assert r.alpha_pixel == pytest.approx(1 - 0.99 ** (1 / 1000), rel=1e-12)
    assert r.z_critical == pytest.approx(stats.norm.isf(r.alpha_pixel / 2), rel=1e-9)
    # A single pixel just over the critical z fails, one just under passes.
    for factor, passed in ((1.001, False), (0.999, True)):
        test = ref.copy()
        test[7, 9, 0] = factor * r.z_critical
        assert z_test(test, ref, np.ones_like(ref), alpha=0.01).passed is passed


def test_gaussian_noise_is_rejected_at_rate_alpha_for_one_channel_and_at_most_alpha_for_three():
    # The ideal case the test is built for: Gaussian errors of exactly the stated variance.
    rng = np.random.default_rng(11)
    trials, alpha = 1000, 0.1
    ref = np.zeros((16, 16, 3))
    var = np.full_like(ref, 0.04)
    independent = correlated = single = 0
    for _ in range(trials):
        noise = rng.normal(0.0, 0.2, ref.shape)
        single += not z_test(noise[..., :1], ref[..., :1], var[..., :1], alpha=alpha).passed
        independent += not z_test(noise, ref, var, alpha=alpha).passed
        shared = np.repeat(noise[..., :1], 3, axis=2)        # one error in all three channels
        correlated += not z_test(shared, ref, var, alpha=alpha).passed
    lo, hi = stats.binom.ppf([0.0005, 0.9995], trials, alpha)
    assert lo <= single <= hi and lo <= independent <= hi, (single, independent)
    # Fully correlated channels: Šidák over them is conservative, 1 - (1 - α)^(1/3).
    p = 1 - (1 - alpha) ** (1 / 3)
    lo, hi = stats.binom.ppf([0.0005, 0.9995], trials, p)
    assert lo <= correlated <= hi, correlated


def test_zero_variance_equal_passes_unequal_fails_and_neither_is_a_random_test():
    ref = np.full((4, 4, 3), 0.5)
    var = np.full_like(ref, 1e-4)
    var[0, 0] = 0.0                                         # e.g. an unlit marker
    r = z_test(ref.copy(), ref, var)
    assert r.passed and r.pixels_tested == 15 and r.zero_variance_pixels == 1
    test = ref.copy()
    test[0, 0, 2] += 1e-6
    r = z_test(test, ref, var)
    assert not r.passed and r.zero_variance_unequal == 1 and r.min_p == 0.0 and r.min_p_xy == [0, 0]
    assert r.p_map[0, 0] == 0.0 and "variance is 0" in r.reasons[0]
    # A floor makes the difference a random one again (and a tiny one).
    assert z_test(test, ref, var, variance_floor=1e-10).passed


def test_zero_variance_values_are_equal_to_float32_precision():
    # A reference stored as float32 (EXR, .npy) still matches the float64 render it was
    # written from where nothing is random (an unlit marker's 0.9), and nowhere else.
    render = np.full((4, 4, 3), 0.9)
    var = np.zeros_like(render)
    var[1:, 1:] = 1e-6
    stored = render.astype(np.float32)
    assert z_test(render, stored, var).passed
    moved = render.copy()
    moved[0, 0, 0] = 0.9 * (1 + 2.0**-20)
    assert not z_test(moved, stored, var).passed


def test_pass_rate_fails_a_widespread_shift_no_single_pixel_reveals():
    ref = np.zeros((20, 50, 1))
    var = np.ones_like(ref)
    test = ref.copy()
    test.reshape(-1)[::10] = 3.5                            # 10 % of pixels at z = 3.5
    r = z_test(test, ref, var)
    assert r.min_p > r.alpha_pixel                          # no pixel is significant on its own
    assert r.pass_rate == pytest.approx(0.9) and not r.passed and "pass rate" in r.reasons[0]
    assert z_test(test, ref, var, pass_rate=0.9).passed
    assert r.pass_rate_false_positive_bound < 1e-6          # at N = 1000 the criterion costs nothing


def test_the_test_images_variance_adds_to_the_references():
    ref = np.zeros((10, 10, 1))
    test = np.full_like(ref, 2.0)
    var = np.ones_like(ref)
    assert z_test(test, ref, var).max_abs_z == pytest.approx(2.0)
    assert z_test(test, ref, var, var).max_abs_z == pytest.approx(2.0 / math.sqrt(2.0))


def test_negative_or_nan_variance_is_refused():
    ref = np.zeros((2, 2, 3))
    var = np.ones_like(ref)
    var[1, 0, 1] = -1.0
    with pytest.raises(ValueError, match=r"variance: expected finite values >= 0.*\(0, 1\)"):
        z_test(ref, ref, var)


# ---- The z-test on Mitsuba references -----------------------------------------------------

Z_SPP = 64           # paths per pixel of the false-positive pairs
Z_PAIRS = 150        # independent pairs (300 renders, about 0.1 s each)
DETECT_SPP = 2048    # enough that a 1 % change of ρd stands out of the noise


def glossy_sphere(diffuse=0.6, size=24):
    """A sphere under a directional light and a uniform ambient: the ambient term, reached
    by sampling the diffuse + Phong BSDF, makes every lit pixel noisy (σ ≈ 0.007 at 64 spp)."""
    return lm.load_scene({
        "camera": {"width": size, "height": size, "fovy": 35.0},
        "light_model": {"ambient": [0.3, 0.3, 0.3]},
        "lights": [{"position": [1.0, 1.0, 1.0, 0.0], "diffuse": [0.8, 0.8, 0.8]}],
        "objects": [{"shape": "sphere", "radius": 1.0, "slices": 24, "stacks": 24,
                     "transform": [{"translate": [0.0, 0.0, -4.0]}],
                     "material": {"diffuse": [diffuse] * 3, "specular": [0.2] * 3, "shininess": 10.0}}]})


def physical(scene, spp, seed):
    return reference.render(scene, "physical", spp=spp, seed=seed, cache=False, progress=False)


@pytest.mark.slow
def test_z_test_false_positive_rate_is_at_most_alpha_on_independent_physical_references():
    """The long one (about 25 s): Z_PAIRS disjoint pairs of independent references of the
    same scene, tested against each other with both variances. The share of pairs the
    z-test rejects must not exceed α (a one-sided binomial bound at 0.1 %), at the
    default α = 0.01 and at α = 0.2, where 150 pairs can tell a rate from α; and it must
    not be vacuous: at α = 0.2 at least α/2 (a binomial bound at 0.1 % for α/2).

    Measured: these references' per-pixel z are N(0, 1) to |z| = 3 but about 15 % lighter
    than a Gaussian's at |z| ≈ 3.4 (bounded path weights), so one channel is rejected at
    about 0.8 α. RGB channels of a path tracer are fully correlated, which makes Šidák
    over them conservative: 1 - (1 - α)^(1/3)."""
    scene = glossy_sphere()
    rejected = {(ch, a): 0 for ch in ("R", "RGB") for a in (0.01, 0.2)}
    tested = []
    for k in range(Z_PAIRS):
        a, b = physical(scene, Z_SPP, 1000 + 2 * k), physical(scene, Z_SPP, 1001 + 2 * k)
        for ch, c in (("R", slice(0, 1)), ("RGB", slice(0, 3))):
            for alpha in (0.01, 0.2):
                r = z_test(a.image[..., c], b.image[..., c], a.variance[..., c], b.variance[..., c], alpha=alpha)
                rejected[ch, alpha] += not r.passed
                tested.append(r.pixels_tested)
    assert min(tested) > 250                                # the lit sphere; the background is not a test
    observed = {f"{ch} at alpha {a}": f"{n}/{Z_PAIRS}" for (ch, a), n in rejected.items()}
    for (_, alpha), n in rejected.items():
        assert n <= stats.binom.ppf(0.999, Z_PAIRS, alpha), observed
    assert rejected["R", 0.2] >= stats.binom.ppf(0.001, Z_PAIRS, 0.1), observed
    print(f"rejected pairs of {Z_PAIRS} at {Z_SPP} spp: {observed}")


def test_z_test_detects_a_one_percent_change_of_diffuse_reflectance():
    """ρd 0.6 -> 0.606 brightens lit pixels by up to about 0.0066 (0.01 · ρd · (0.8 cos θ
    + 0.3)). At 64 spp (σ ≈ 0.007 per image) that is lost in the noise; at DETECT_SPP
    paths per pixel (σ ≈ 0.0013 per image, z of the shift up to about 3.7) the z-test
    rejects the changed material by both criteria, while an independent render of the
    same material passes."""
    base = physical(glossy_sphere(0.6), DETECT_SPP, 1)
    same = physical(glossy_sphere(0.6), DETECT_SPP, 2)
    changed = physical(glossy_sphere(0.606), DETECT_SPP, 3)
    control = z_test(same.image, base.image, base.variance, same.variance)
    assert control.passed, control.reasons
    r = z_test(changed.image, base.image, base.variance, changed.variance)
    assert not r.passed
    assert r.p_value < 1e-4 and r.pass_rate < 0.9, (r.p_value, r.pass_rate)
    assert r.mean_z > 1.0                                   # brighter, everywhere: a systematic shift


# ---- The command: every exit code on crafted files -----------------------------------------


@pytest.fixture
def files(tmp_path):
    ref = ramp()
    save_image(tmp_path / "ref.exr", ref)
    save_image(tmp_path / "same.exr", ref)
    small = ref.copy()
    small[4, 9] += [0.0, 0.003, 0.0]                        # one pixel off by 0.003
    save_image(tmp_path / "small.exr", small)
    big = ref.copy()
    big[2, 3] += 0.2
    big[5, 6] += 0.05
    save_image(tmp_path / "big.exr", big)
    return tmp_path


def test_cli_exit_0_pass_prints_idiffs_summary(files):
    r = run_process(files / "same.exr", files / "ref.exr")
    assert r.returncode == EXIT_PASS, r.stdout + r.stderr
    lines = r.stdout.splitlines()
    assert lines[0] == f'Comparing "{files / "same.exr"}" and "{files / "ref.exr"}"'
    assert "  Mean error = 0" in lines and "  RMS error = 0" in lines and "  Peak SNR = inf" in lines
    assert "  0 pixels (0%) over 1e-06 (warn, 0% allowed)" in lines
    assert lines[-1] == "PASS"


def test_cli_exit_1_warning(files):
    r = run(files / "small.exr", files / "ref.exr", "--warn", "1e-3", "--fail", "0.01")
    assert r.returncode == EXIT_WARN, r.stdout + r.stderr
    assert r.stdout.splitlines()[-1] == "WARNING"
    assert "  1 pixels (0.3906%) over 0.001 (warn, 0% allowed)" in r.stdout
    assert re.search(r"Max error = 0\.003 @ \(9, 4, G\)|Max error = 0\.00299999 @ \(9, 4, G\)", r.stdout), r.stdout


def test_cli_exit_2_failure_writes_the_error_map(files):
    out = files / "diff.exr"
    r = run_process(files / "big.exr", files / "ref.exr", "--fail", "0.01", "--warn", "0.001", "-o", out)
    assert r.returncode == EXIT_FAIL, r.stdout + r.stderr
    assert r.stdout.splitlines()[-1] == "FAILURE"
    assert "  2 pixels (0.7812%) over 0.01 (fail, 0% allowed)" in r.stdout
    assert re.search(r"Max error = 0\.2 @ \(3, 2, [RGB]\)  values are ", r.stdout), r.stdout
    e = load_image(out)[..., 0]                             # the rmse map: largest channel |d|
    assert e[2, 3] == pytest.approx(0.2, abs=1e-6) and e[5, 6] == pytest.approx(0.05, abs=1e-6)
    assert np.count_nonzero(e > 1e-6) == 2
    # failpercent lets the two pixels through, hardfail does not.
    assert run(files / "big.exr", files / "ref.exr", "--fail", "0.01", "--failpercent", "1",
               "--warn", "1").returncode == EXIT_PASS
    r = run(files / "big.exr", files / "ref.exr", "--fail", "0.01", "--failpercent", "1", "--hardfail", "0.1",
            "-o", files / "diff.png")
    assert r.returncode == EXIT_FAIL and "hard limit 0.1" in r.stdout
    assert (files / "diff.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert not [p for p in files.iterdir() if p.name.startswith(".")]   # no temporary left


def test_cli_exit_2_nan_in_one_image_fails_whatever_failpercent(files):
    ref = ramp()
    test = ref.copy()
    test[7, 1, 0] = np.nan
    np.save(files / "nan.npy", test)
    r = run(files / "nan.npy", files / "ref.exr", "--fail", "1", "--failpercent", "100", "--warn", "1")
    assert r.returncode == EXIT_FAIL, r.stdout
    assert "1 pixels non-finite in only one image, the first @ (1, 7)" in r.stdout
    both = ref.copy()
    both[7, 1] = np.nan
    np.save(files / "nan-ref.npy", both)
    assert run(files / "nan.npy", files / "nan-ref.npy", "--fail", "1e-6").returncode == EXIT_PASS


def test_cli_z_test_fails_with_exit_2_and_writes_the_p_value_map(files):
    rng = np.random.default_rng(2)
    ref = np.full((32, 32, 3), 0.5)
    var = np.full_like(ref, 1e-4)
    np.save(files / "zref.npy", ref)
    np.save(files / "zref.variance.npy", var)
    np.save(files / "noisy.npy", ref + rng.normal(0.0, 0.01, ref.shape))
    shifted = ref + rng.normal(0.0, 0.01, ref.shape)
    shifted[10:14, 20:24] += 0.06                           # a 4x4 patch at 6 σ
    np.save(files / "shifted.npy", shifted)

    r = run(files / "noisy.npy", files / "zref.npy", "--variance", files / "zref.variance.npy")
    assert r.returncode == EXIT_PASS, r.stdout + r.stderr    # no 1e-6 thresholds with a variance
    assert "z-test: 1024 pixels tested" in r.stdout and not (files / "noisy.pvalue.exr").exists()

    r = run(files / "shifted.npy", files / "zref.npy", "--variance", files / "zref.variance.npy", "--json")
    assert r.returncode == EXIT_FAIL, r.stdout + r.stderr
    result = json.loads(r.stdout)
    assert result["result"] == "FAILURE" and not result["ztest"]["passed"]
    x, y = result["ztest"]["min_p_xy"]
    assert 20 <= x < 24 and 10 <= y < 14
    p = load_image(files / "shifted.pvalue.exr")[..., 0]    # beside the test image by default
    assert p[10:14, 20:24].max() < result["ztest"]["alpha_pixel"] < p.min(initial=1, where=p > 1e-3)
    r = run(files / "shifted.npy", files / "zref.npy", "--variance", files / "zref.variance.npy",
            "--pvalue-map", files / "p.npy")
    assert r.returncode == EXIT_FAIL and np.load(files / "p.npy").shape == (32, 32)


def test_cli_exit_3_size_or_channel_mismatch(files):
    save_image(files / "half.exr", ramp(8, 8))
    r = run(files / "half.exr", files / "ref.exr")
    assert r.returncode == EXIT_SIZE
    assert "images differ in size" in r.stderr and "8x8" in r.stderr and "16x16" in r.stderr
    np.save(files / "grey.npy", ramp()[..., 0])
    assert run(files / "grey.npy", files / "ref.exr").returncode == EXIT_SIZE
    np.save(files / "var8.npy", np.ones((8, 8, 3)))
    r = run(files / "same.exr", files / "ref.exr", "--variance", files / "var8.npy")
    assert r.returncode == EXIT_SIZE and "--variance" in r.stderr
    r = run(files / "half.exr", files / "ref.exr", "--json")
    assert r.returncode == EXIT_SIZE and json.loads(r.stdout)["result"] == "SIZE MISMATCH"


def test_cli_exit_4_file_errors(files):
    (files / "garbage.exr").write_bytes(b"not an image" * 20)
    np.save(files / "objects.npy", np.array([[{"a": 1}]], dtype=object), allow_pickle=True)
    np.save(files / "cube.npy", np.zeros((2, 2, 2, 2)))
    negative = np.ones((16, 16, 3))
    negative[3, 4, 0] = -1.0
    np.save(files / "negative.npy", negative)
    cases = [
        ((files / "missing.exr", files / "ref.exr"), "no such file"),
        ((files / "same.exr", files / "missing.exr"), "no such file"),
        ((files / "garbage.exr", files / "ref.exr"), "not an image"),
        ((files / "objects.npy", files / "ref.exr"), "not a numpy .npy array"),
        ((files / "cube.npy", files / "ref.exr"), "expected an (H, W) or (H, W, C)"),
        ((files, files / "ref.exr"), "is a folder"),
        ((files / "same.exr", files / "ref.exr", "-o", files / "no" / "d.png"), "does not exist"),
        ((files / "same.exr", files / "ref.exr", "-o", files / "d.tiff"), "output must end in"),
        ((files / "same.exr", files / "ref.exr", "--variance", files / "negative.npy"), "finite values >= 0"),
        ((files / "same.exr", files / "ref.exr", "--variance", files / "nope.npy"), "no such file"),
    ]
    for args, message in cases:
        r = run(*args)
        assert r.returncode == EXIT_FILE, (args, r.stdout, r.stderr)
        assert message in r.stderr and "Traceback" not in r.stderr, (args, r.stderr)
        assert len(r.stderr.strip().splitlines()) == 1, r.stderr


def test_cli_usage_errors_that_concern_no_file_exit_2_with_one_line(files):
    for args in (("--fail", "-1"), ("--failpercent", "101"), ("--alpha", "0"), ("--test-variance", "x.exr")):
        r = run(files / "same.exr", files / "ref.exr", *args)
        assert r.returncode == 2 and r.stdout == "", (args, r.stdout)
        assert r.stderr.startswith("shadecmp: error: ") and len(r.stderr.strip().splitlines()) == 1


def test_png_8_and_16_bit_are_decoded_to_linear(files):
    codes16 = (np.arange(16 * 16 * 3).reshape(16, 16, 3) * 211 % 65536).astype(np.uint16)
    codes8 = (codes16 >> 8).astype(np.uint8)
    write_png(files / "a16.png", codes16, 16)
    write_png(files / "a8.png", codes8, 8)
    np.save(files / "a16.npy", srgb_decode(codes16 / 65535.0))
    np.save(files / "a8.npy", srgb_decode(codes8 / 255.0))
    for png, npy in (("a16.png", "a16.npy"), ("a8.png", "a8.npy")):
        r = run(files / png, files / npy, "--fail", "1e-5", "--warn", "1e-5")
        assert r.returncode == EXIT_PASS, r.stdout + r.stderr
    # 16 bits carry more than 8: the 8-bit rounding of the same codes is far off.
    assert run(files / "a8.png", files / "a16.npy", "--fail", "1e-5").returncode == EXIT_FAIL


def test_cli_json_is_the_whole_result(files):
    r = run(files / "big.exr", files / "ref.exr", "--metric", "de2000", "--fail", "2.3", "--json")
    assert r.returncode == EXIT_FAIL
    result = json.loads(r.stdout)                           # strict JSON: inf is written as "inf"
    assert result["exit_code"] == 2 and result["metric"] == "de2000" and result["pixels"] == 256
    assert result["thresholds"]["fail"]["threshold"] == 2.3 and result["thresholds"]["fail"]["pixels"] >= 1
    assert result["max_error_xy"] == [3, 2] and result["ztest"] is None
    same = json.loads(run(files / "same.exr", files / "ref.exr", "--json").stdout)
    assert same["result"] == "PASS" and same["psnr"] == "inf"


# ---- idiff's -allowfailures, -q and the worst pixel (issue 27) ------------------------------

def three_bad_pixels():
    """A ramp and a copy with three pixels off: by 0.5 (R), 0.02 (B) and 0.011 (G)."""
    ref = ramp()
    test = ref.copy()
    test[2, 3, 0] += 0.5
    test[7, 11, 2] -= 0.02
    test[12, 1, 1] += 0.011
    return test, ref


def test_allowfailures_passes_up_to_n_pixels_over_fail_by_any_amount():
    test, ref = three_bad_pixels()
    over = int(np.sum(np.abs(test - ref).max(axis=2) > 0.01))          # counted here: 3
    assert over == 3
    for n, status in ((0, "FAILURE"), (2, "FAILURE"), (3, "PASS"), (10, "PASS")):
        r = diff_images(test, ref, fail=0.01, warn=1e-4, allowfailures=n)
        assert r.status == status, (n, r.summary())
        assert r.thresholds["fail"]["pixels"] == 3 and r.thresholds["fail"]["allowed_pixels"] == n
        assert r.allowed == (status == "PASS")
    # "by any amount": the hard limit is passed too, and (as idiff) the warning test.
    r = diff_images(test, ref, fail=0.01, hardfail=0.1, warn=1e-4, allowfailures=3)
    assert r.status == "PASS" and "within --allowfailures 3: the threshold tests pass" in r.summary()
    assert diff_images(test, ref, fail=0.01, hardfail=0.1, warn=1e-4, allowfailures=2).status == "FAILURE"
    # the departures: N = 0 is off (a warning stays a warning), a NaN in one image still fails
    assert diff_images(test, ref, fail=1.0, warn=1e-4).status == "WARNING"
    nan = test.copy()
    nan[0, 0, 0] = np.nan
    r = diff_images(nan, ref, fail=0.01, allowfailures=100)
    assert r.status == "FAILURE" and "non-finite in only one image" in r.reasons[0]
    with pytest.raises(ValueError, match="allowfailures: expected a count of pixels >= 0"):
        diff_images(test, ref, allowfailures=-1)


def test_allowfailures_does_not_excuse_a_failed_z_test():
    rng = np.random.default_rng(5)
    ref = np.full((24, 24, 3), 0.5)
    var = np.full_like(ref, 1e-4)
    test = ref + rng.normal(0.0, 0.01, ref.shape)
    test[3:7, 3:7] += 0.08                                  # 16 pixels at 8 σ
    r = diff_images(test, ref, variance=var, fail=0.05, allowfailures=16)
    assert r.thresholds["fail"]["pixels"] <= 16 and r.status == "FAILURE"
    assert any(s.startswith("z-test:") for s in r.reasons)


def test_the_worst_pixel_gives_its_position_channel_and_both_values_per_channel():
    test, ref = three_bad_pixels()
    r = diff_images(test, ref, fail=0.01)
    d = np.abs(test - ref)
    row, col, c = np.unravel_index(np.argmax(d), d.shape)            # by hand: (2, 3), R
    w = r.worst_pixel
    assert (w["x"], w["y"], w["channel"], w["channel_name"]) == (col, row, c, "R") == (3, 2, 0, "R")
    assert w["test"] == test[2, 3].tolist() and w["reference"] == ref[2, 3].tolist()
    assert w["difference"] == pytest.approx((test[2, 3] - ref[2, 3]).tolist(), abs=0)
    assert w["error"] == pytest.approx(0.5)
    line = next(s for s in r.summary().splitlines() if s.startswith("  Max error"))
    t, f = test[2, 3], ref[2, 3]
    assert line == (f"  Max error = {0.5:.6g} @ (3, 2, R)  values are {t[0]:.6g}, {t[1]:.6g}, {t[2]:.6g} "
                    f"vs {f[0]:.6g}, {f[1]:.6g}, {f[2]:.6g}")
    # a metric's own worst pixel: ΔE00 by hand picks it among the three
    e = de2000_by_hand(test, ref)
    row, col = np.unravel_index(np.argmax(e), e.shape)
    r = diff_images(test, ref, metric="de2000", fail=100)
    m = r.metric_worst_pixel
    assert (m["x"], m["y"]) == (col, row) and m["error"] == pytest.approx(e.max(), rel=1e-9)
    assert m["test"] == test[row, col].tolist() and m["reference"] == ref[row, col].tolist()
    assert f"values are {test[row, col][0]:.6g}" in r.summary()
    grey = diff_images(test[..., :1], ref[..., :1], fail=0.01).worst_pixel
    assert grey["channel_name"] == "Y" and len(grey["test"]) == 1


def test_cli_allowfailures_json_gives_the_worst_pixel(files):
    r = run(files / "big.exr", files / "ref.exr", "--fail", "0.01", "--allowfailures", "2", "--json")
    assert r.returncode == EXIT_PASS, r.stdout
    result = json.loads(r.stdout)
    assert result["allowed"] is True and result["thresholds"]["fail"]["allowed_pixels"] == 2
    w = result["worst_pixel"]
    ref, big = load_image(files / "ref.exr"), load_image(files / "big.exr")
    assert (w["x"], w["y"]) == (3, 2) and w["channel"] == int(np.argmax(np.abs(big[2, 3] - ref[2, 3])))
    assert w["test"] == big[2, 3].tolist() and w["reference"] == ref[2, 3].tolist()
    assert run(files / "big.exr", files / "ref.exr", "--fail", "0.01", "--allowfailures", "1").returncode == EXIT_FAIL
    r = run(files / "big.exr", files / "ref.exr", "--allowfailures", "-2")
    assert r.returncode == 2 and "--allowfailures: expected a count" in r.stderr


def test_cli_quiet_prints_nothing_and_keeps_every_exit_status(files):
    """idiff -q: nothing for a match or a warning, FAILURE on stderr for a failure; the
    exit status says it all, and an error still says what it is in one line."""
    save_image(files / "half.exr", ramp(8, 8))
    cases = [((files / "same.exr", files / "ref.exr"), EXIT_PASS, ""),
             ((files / "small.exr", files / "ref.exr", "--warn", "1e-3", "--fail", "0.01"), EXIT_WARN, ""),
             ((files / "big.exr", files / "ref.exr", "--fail", "0.01", "-o", files / "q.exr"), EXIT_FAIL, "FAILURE\n"),
             ((files / "half.exr", files / "ref.exr"), EXIT_SIZE, None),
             ((files / "missing.exr", files / "ref.exr"), EXIT_FILE, None)]
    for args, code, err in cases:
        for flag in ("-q", "--quiet"):
            r = run(*args, flag)
            assert r.returncode == code and r.stdout == "", (args, r.stdout, r.stderr)
            if err is not None:
                assert r.stderr == err, (args, r.stderr)
            else:
                assert r.stderr.startswith("shadecmp: error: ") and len(r.stderr.splitlines()) == 1
    assert (files / "q.exr").is_file()                      # -o is still written
    r = run(files / "same.exr", files / "ref.exr", "-q", "--json")
    assert r.returncode == 2 and r.stdout == "" and "not allowed with" in r.stderr
    p = run_process(files / "big.exr", files / "ref.exr", "-q")
    assert (p.returncode, p.stdout, p.stderr) == (EXIT_FAIL, "", "FAILURE\n")


# ---- OpenImageIO's idiff itself as the oracle -------------------------------------------------

def idiff_program():
    import shutil

    return shutil.which("idiff") or shutil.which("idiff", path=os.path.dirname(sys.executable))


@pytest.fixture
def idiff(tmp_path):
    """OpenImageIO's idiff, with ``t.exr`` and ``r.exr`` (:func:`three_bad_pixels`, float32)
    written in ``tmp_path`` for it and shadecmp diff to read."""
    program = idiff_program()
    if program is None:
        pytest.skip("OpenImageIO's idiff is not installed (pip install openimageio)")
    test, ref = three_bad_pixels()
    save_image(tmp_path / "t.exr", test.astype(np.float32))
    save_image(tmp_path / "r.exr", ref.astype(np.float32))
    return program


@pytest.mark.parametrize("options", [
    (), ("--fail", "0.01"), ("--fail", "0.01", "--warn", "1e-4"), ("--fail", "0.01", "--allowfailures", "2"),
    ("--fail", "0.01", "--allowfailures", "3"), ("--fail", "0.01", "--hardfail", "0.1", "--allowfailures", "3"),
    ("--fail", "0.01", "--failpercent", "2"), ("--fail", "0.01", "--failpercent", "1", "--warn", "1e-4"),
    ("--fail", "0.01", "--failpercent", "1", "--warn", "1e-4", "--warnpercent", "2"),
    ("--fail", "0.01", "--failpercent", "2", "--hardfail", "0.1"), ("-q",),
    ("-q", "--fail", "0.01", "--failpercent", "1.2", "--warn", "1e-4")])
def test_exit_status_quiet_output_and_worst_pixel_agree_with_idiff(tmp_path, idiff, options):
    """The same files through OpenImageIO's idiff (its PyPI wheel's program, the test
    extra) and shadecmp diff: the same exit status; with -q the same stdout (none) and
    stderr; otherwise idiff's "Max error" line (position, channel, values per channel) and
    its counts. Both images are float32 EXR, so both programs read the same values."""
    idiff_args = [("-" + o.lstrip("-")) if o.startswith("-") else o for o in options]
    theirs = subprocess.run([idiff, *idiff_args, "t.exr", "r.exr"], cwd=tmp_path, capture_output=True, text=True)
    ours = run("t.exr", "r.exr", *options, cwd=tmp_path)
    assert ours.returncode == theirs.returncode, (theirs.stdout, ours.stdout)
    if "-q" in options:
        assert (ours.stdout, ours.stderr) == (theirs.stdout, theirs.stderr) == ("", "FAILURE\n" * (ours.returncode == 2))
        return
    line = [s for s in theirs.stdout.splitlines() if "Max error" in s]
    if line:                                                # idiff prints details only when it does not pass
        got = next(s for s in ours.stdout.splitlines() if "Max error" in s)
        want = re.sub(r"Max error\s+=", "Max error =", line[0])
        assert re.sub(r"(\d\.\d{4})\d*", r"\1", got) == re.sub(r"(\d\.\d{4})\d*", r"\1", want), (got, want)
        for count in re.findall(r"  (\d+) pixels \([^)]*\) over (\S+)", theirs.stdout):
            assert re.search(rf"  {count[0]} pixels \([^)]*\) over {re.escape(count[1])} ", ours.stdout), ours.stdout


def test_the_one_departure_from_idiff_a_warning_without_failures_is_a_warning(tmp_path, idiff):
    """idiff (2.3.19 on) passes the threshold tests whenever the fail count is at most
    -allowfailures, also at its default 0: an image with pixels over -warn and none over
    -fail then passes. shadecmp keeps the warning (the allowance needs N >= 1)."""
    theirs = subprocess.run([idiff, "-fail", "0.6", "-warn", "1e-4", "t.exr", "r.exr"], cwd=tmp_path,
                            capture_output=True, text=True)
    assert theirs.returncode == EXIT_PASS
    assert run("t.exr", "r.exr", "--fail", "0.6", "--warn", "1e-4", cwd=tmp_path).returncode == EXIT_WARN
