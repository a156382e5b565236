"""The comparison metrics (docs/design.md §5), one test per rule.

Hand-computed cases use a 4 x 4 grey reference (0.5 everywhere) and an image that differs
at two pixels: [1, 2] red +0.4 and [3, 0] all channels -0.1. Over the 16 pixels x 3
channels (48 values): Σd² = 0.4² + 3·0.1² = 0.19 and Σ|d| = 0.4 + 3·0.1 = 0.7.
"""

from __future__ import annotations

import json
import math

import colour
import flip_evaluator
import numpy as np
import pytest
from colour_by_hand import de2000_by_hand

from compare.metrics import colour_difference as cd
from compare.metrics import (
    SRGB_COLOURSPACE,
    compared_mask,
    error_maps,
    finite_pixels,
    metrics,
    metrics_and_maps,
    silhouette,
)

D65 = colour.CCS_ILLUMINANTS["CIE 1931 2 Degree Standard Observer"]["D65"]


def two_pixel_case() -> tuple[np.ndarray, np.ndarray]:
    reference = np.full((4, 4, 3), 0.5)
    image = reference.copy()
    image[1, 2, 0] = 0.9
    image[3, 0, :] = 0.4
    return image, reference


def plain(value) -> bool:
    """Only JSON's own types (and inf) all the way down."""
    if isinstance(value, dict):
        return all(isinstance(k, str) and plain(v) for k, v in value.items())
    if isinstance(value, list):
        return all(plain(v) for v in value)
    return value is None or type(value) in (bool, int, float, str)


# ---- Pointwise errors, hand-computed ----------------------------------------------------


def test_rmse_mae_relmse_smape_psnr_are_the_formulas_of_section_5():
    image, reference = two_pixel_case()
    result = metrics(image, reference)
    assert result["pixels"] == 16
    assert abs(result["rmse"] - math.sqrt(0.19 / 48)) < 1e-12
    assert abs(result["mae"] - 0.7 / 48) < 1e-12
    # relMSE = mean(d² / (r² + ε)), r = 0.5, ε = 1e-2
    assert abs(result["relmse"] - 0.19 / (0.25 + 0.01) / 48) < 1e-12
    # SMAPE = mean(2|d| / (|x| + |r| + ε))
    smape = (2 * 0.4 / (0.9 + 0.5 + 0.01) + 3 * 2 * 0.1 / (0.4 + 0.5 + 0.01)) / 48
    assert abs(result["smape"] - smape) < 1e-12
    assert abs(result["psnr"] - 20 * math.log10(1.0 / math.sqrt(0.19 / 48))) < 1e-9
    assert result["constants"]["peak"] == 1.0 and result["constants"]["data_range"] == 1.0


def test_max_error_and_its_pixel():
    image, reference = two_pixel_case()
    result = metrics(image, reference)
    assert abs(result["max_error"] - 0.4) < 1e-12
    assert result["max_error_pixel"] == [1, 2]


def test_eps_is_a_parameter_and_is_reported():
    image, reference = two_pixel_case()
    result = metrics(image, reference, eps=0.0)
    assert abs(result["relmse"] - 0.19 / 0.25 / 48) < 1e-12
    assert result["constants"]["eps"] == 0.0


def test_mask_restricts_every_metric_to_the_compared_pixels():
    image, reference = two_pixel_case()
    mask = np.ones((4, 4), bool)
    mask[1, 2] = False
    result = metrics(image, reference, mask=mask)
    assert result["pixels"] == 15
    assert abs(result["rmse"] - math.sqrt(0.03 / 45)) < 1e-12
    assert abs(result["mae"] - 0.3 / 45) < 1e-12
    assert abs(result["max_error"] - 0.1) < 1e-12
    assert result["max_error_pixel"] == [3, 0]


def test_nan_in_the_reference_is_always_excluded():
    image, reference = two_pixel_case()
    reference[1, 2, 1] = np.nan          # one channel undefined: the whole pixel goes
    image[0, 0] = np.nan                 # undefined in the image too, but also masked off
    mask = np.ones((4, 4), bool)
    mask[0, 0] = False
    result = metrics(image, reference, mask=mask)  # the mask still includes [1, 2]
    assert result["pixels"] == 14
    assert abs(result["rmse"] - math.sqrt(0.03 / 42)) < 1e-12
    assert result["max_error_pixel"] == [3, 0]
    assert all(math.isfinite(result[k]) for k in ("ssim", "de2000_mean", "flip_mean"))


def test_identical_images_give_zero_error_and_infinite_psnr():
    _, reference = two_pixel_case()
    result = metrics(reference, reference)
    assert result["rmse"] == 0.0 and result["mae"] == 0.0 and result["max_error"] == 0.0
    assert result["psnr"] == float("inf")
    assert result["de2000_mean"] == 0.0 and result["flip_mean"] == 0.0


def test_hdr_peak_defaults_to_the_references_maximum():
    image, reference = two_pixel_case()
    reference[2, 2] = image[2, 2] = 4.0
    result = metrics(image, reference, clamped=False)
    assert result["constants"]["peak"] == 4.0
    assert abs(result["psnr"] - 20 * math.log10(4.0 / math.sqrt(0.19 / 48))) < 1e-9
    assert abs(metrics(image, reference, clamped=False, peak=2.0)["psnr"]
               - 20 * math.log10(2.0 / math.sqrt(0.19 / 48))) < 1e-9


def test_result_is_plain_json():
    image, reference = two_pixel_case()
    result = metrics(image, reference, variance=np.full((4, 4, 3), 1e-4))
    assert plain(result)
    json.dumps(result)
    assert set(result["constants"]) >= {"eps", "peak", "data_range", "white_point", "white_Y",
                                        "jnd", "flip_mode", "exposure"}
    assert result["constants"]["white_point"] == "D65" and result["constants"]["jnd"] == 2.3


# ---- Significance against the reference's noise -----------------------------------------


def test_error_above_three_sigma_of_the_reference_is_significant():
    image, reference = two_pixel_case()
    result = metrics(image, reference, variance=np.full((4, 4, 3), 0.01**2))
    assert abs(result["noise_rmse"] - 0.01) < 1e-12
    assert result["significant"] is True                # rmse 0.0629 > 0.03
    assert result["significant_share"] == 2 / 16        # 0.4 and 0.1 both exceed 0.03


def test_error_below_three_sigma_of_the_reference_is_not_significant():
    image, reference = two_pixel_case()
    result = metrics(image, reference, variance=np.full((4, 4, 3), 0.05**2))
    assert abs(result["noise_rmse"] - 0.05) < 1e-12
    assert result["significant"] is False               # rmse 0.0629 < 0.15
    assert result["significant_share"] == 1 / 16        # 0.4 > 0.15; 0.1 is not


def test_significant_pixels_compare_each_channel_with_its_own_sigma():
    image, reference = two_pixel_case()
    variance = np.full((4, 4, 3), 1e-6)
    variance[1, 2, 0] = 0.2**2            # red's +0.4 at [1, 2] is within 3σ = 0.6 there
    result = metrics(image, reference, variance=variance)
    assert result["significant_share"] == 1 / 16        # only [3, 0]


def test_without_variance_the_significance_keys_are_none():
    image, reference = two_pixel_case()
    result = metrics(image, reference)
    assert result["noise_rmse"] is None
    assert result["significant"] is None and result["significant_share"] is None


# ---- Errors -----------------------------------------------------------------------------


def test_different_shapes_are_an_error_naming_both():
    with pytest.raises(ValueError, match=r"\(4, 4, 3\).*\(4, 5, 3\)"):
        metrics(np.zeros((4, 4, 3)), np.zeros((4, 5, 3)))


def test_no_compared_pixel_is_an_error():
    with pytest.raises(ValueError, match="no pixels to compare"):
        metrics(np.zeros((4, 4, 3)), np.full((4, 4, 3), np.nan))
    with pytest.raises(ValueError, match="no pixels to compare"):
        metrics(np.zeros((4, 4, 3)), np.zeros((4, 4, 3)), mask=np.zeros((4, 4), bool))


def test_a_non_finite_image_value_at_a_compared_pixel_is_an_error():
    image, reference = two_pixel_case()
    image[2, 1, 1] = np.inf
    with pytest.raises(ValueError, match=r"\[2, 1\]"):
        metrics(image, reference)


# ---- Silhouette -------------------------------------------------------------------------


def coverages() -> tuple[np.ndarray, np.ndarray]:
    """Columns: rendered 1, 0.5, 0, 0; reference 1, 1, 0.25, 0."""
    coverage = np.zeros((4, 4))
    coverage[:, 0], coverage[:, 1] = 1.0, 0.5
    reference_coverage = np.zeros((4, 4))
    reference_coverage[:, 0], reference_coverage[:, 1], reference_coverage[:, 2] = 1.0, 1.0, 0.25
    return coverage, reference_coverage


def test_silhouette_counts_pixels_covered_in_exactly_one():
    result = silhouette(*coverages())
    assert result["mismatch_pixels"] == 4              # column 2
    assert result["mismatch_share"] == 4 / 12          # of columns 0-2
    assert result["partial_pixels"] == 8               # column 1 (rendered), 2 (reference)
    assert plain(result)


def test_silhouette_of_empty_coverages_is_zero():
    result = silhouette(np.zeros((2, 2)), np.zeros((2, 2)))
    assert result["mismatch_pixels"] == 0 and result["mismatch_share"] == 0.0


def test_compared_mask_is_full_coverage_in_both_and_a_defined_reference():
    reference = np.zeros((4, 4, 3))
    reference[0, 0, 2] = np.nan
    mask = compared_mask(*coverages(), reference)
    expected = np.zeros((4, 4), bool)
    expected[1:, 0] = True
    assert mask.dtype == bool and np.array_equal(mask, expected)


# ---- CIEDE2000 --------------------------------------------------------------------------

# Sharma, Wu & Dalal (2005), Table 1: pair, L*a*b* 1, L*a*b* 2, published ΔE00; the same
# data as colour-science's colour/difference/tests/test_delta_e.py.
SHARMA_2005 = np.array([
    [1, 50.0000, 2.6772, -79.7751, 50.0000, 0.0000, -82.7485, 2.0425],
    [2, 50.0000, 3.1571, -77.2803, 50.0000, 0.0000, -82.7485, 2.8615],
    [3, 50.0000, 2.8361, -74.0200, 50.0000, 0.0000, -82.7485, 3.4412],
    [4, 50.0000, -1.3802, -84.2814, 50.0000, 0.0000, -82.7485, 1.0000],
    [5, 50.0000, -1.1848, -84.8006, 50.0000, 0.0000, -82.7485, 1.0000],
    [6, 50.0000, -0.9009, -85.5211, 50.0000, 0.0000, -82.7485, 1.0000],
    [7, 50.0000, 0.0000, 0.0000, 50.0000, -1.0000, 2.0000, 2.3669],
    [8, 50.0000, -1.0000, 2.0000, 50.0000, 0.0000, 0.0000, 2.3669],
    [9, 50.0000, 2.4900, -0.0010, 50.0000, -2.4900, 0.0009, 7.1792],
    [10, 50.0000, 2.4900, -0.0010, 50.0000, -2.4900, 0.0010, 7.1792],
    [11, 50.0000, 2.4900, -0.0010, 50.0000, -2.4900, 0.0011, 7.2195],
    [12, 50.0000, 2.4900, -0.0010, 50.0000, -2.4900, 0.0012, 7.2195],
    [13, 50.0000, -0.0010, 2.4900, 50.0000, 0.0009, -2.4900, 4.8045],
    [14, 50.0000, -0.0010, 2.4900, 50.0000, 0.0010, -2.4900, 4.8045],
    [15, 50.0000, -0.0010, 2.4900, 50.0000, 0.0011, -2.4900, 4.7461],
    [16, 50.0000, 2.5000, 0.0000, 50.0000, 0.0000, -2.5000, 4.3065],
    [17, 50.0000, 2.5000, 0.0000, 73.0000, 25.0000, -18.0000, 27.1492],
    [18, 50.0000, 2.5000, 0.0000, 61.0000, -5.0000, 29.0000, 22.8977],
    [19, 50.0000, 2.5000, 0.0000, 56.0000, -27.0000, -3.0000, 31.9030],
    [20, 50.0000, 2.5000, 0.0000, 58.0000, 24.0000, 15.0000, 19.4535],
    [21, 50.0000, 2.5000, 0.0000, 50.0000, 3.1736, 0.5854, 1.0000],
    [22, 50.0000, 2.5000, 0.0000, 50.0000, 3.2972, 0.0000, 1.0000],
    [23, 50.0000, 2.5000, 0.0000, 50.0000, 1.8634, 0.5757, 1.0000],
    [24, 50.0000, 2.5000, 0.0000, 50.0000, 3.2592, 0.3350, 1.0000],
    [25, 60.2574, -34.0099, 36.2677, 60.4626, -34.1751, 39.4387, 1.2644],
    [26, 63.0109, -31.0961, -5.8663, 62.8187, -29.7946, -4.0864, 1.2630],
    [27, 61.2901, 3.7196, -5.3901, 61.4292, 2.2480, -4.9620, 1.8731],
    [28, 35.0831, -44.1164, 3.7933, 35.0232, -40.0716, 1.5901, 1.8645],
    [29, 22.7233, 20.0904, -46.6940, 23.0331, 14.9730, -42.5619, 2.0373],
    [30, 36.4612, 47.8580, 18.3852, 36.2715, 50.5065, 21.2231, 1.4146],
    [31, 90.8027, -2.0831, 1.4410, 91.1528, -1.6435, 0.0447, 1.4441],
    [32, 90.9257, -0.5406, -0.9208, 88.6381, -0.8985, -0.7239, 1.5381],
    [33, 6.7747, -0.2908, -2.4247, 5.8714, -0.0985, -2.2286, 0.6377],
    [34, 2.0776, 0.0795, -1.1350, 0.9033, -0.0636, -0.5514, 0.9082],
])

# Pair 14's hue difference is exactly 180°, where CIEDE2000's mean hue jumps by 180°:
# which side a computation lands on depends on the last bit of arctan2 (colour-science
# leaves this pair out of its own test for that reason), and the round trip through RGB
# moves Lab by ~1e-14. It is checked neither here nor there.
SHARMA_UNSTABLE = {14}


def Lab_to_linear_sRGB(Lab: np.ndarray) -> np.ndarray:
    """colour's inverse of the metric's path: Lab (D65) -> XYZ -> linear sRGB, no encoding."""
    return colour.XYZ_to_RGB(colour.Lab_to_XYZ(Lab, D65), SRGB_COLOURSPACE,
                             apply_cctf_encoding=False)


def sharma_pairs_in_sRGB_gamut() -> list[tuple[int, np.ndarray, np.ndarray, float]]:
    pairs = []
    for number, *values, delta_E in SHARMA_2005:
        RGB_1 = Lab_to_linear_sRGB(np.array(values[:3]))
        RGB_2 = Lab_to_linear_sRGB(np.array(values[3:]))
        if all(np.all((c >= 0.0) & (c <= 1.0)) for c in (RGB_1, RGB_2)):
            pairs.append((int(number), RGB_1, RGB_2, float(delta_E)))
    return pairs


def test_sharma_2005_pairs_inside_the_sRGB_gamut():
    # Pairs 1-6 (saturated blue, b* ≈ -80 at L* 50) and 28 (green, L* 35) fall outside.
    assert [p[0] for p in sharma_pairs_in_sRGB_gamut()] == [7, 8, *range(9, 28), *range(29, 35)]


def test_de2000_of_the_sharma_2005_pairs_matches_the_published_values():
    checked = 0
    for number, RGB_1, RGB_2, delta_E in sharma_pairs_in_sRGB_gamut():
        if number in SHARMA_UNSTABLE:
            continue
        result = metrics(RGB_2.reshape(1, 1, 3), RGB_1.reshape(1, 1, 3))
        assert abs(result["de2000_mean"] - delta_E) < 1e-4, (number, result["de2000_mean"])
        checked += 1
    assert checked == 26


def test_de2000_of_identical_colours_is_zero_and_of_white_against_black_is_100():
    for RGB in ([0.2, 0.5, 0.8], [1.0, 1.0, 1.0], [0.0, 0.0, 0.0]):
        pixel = np.array(RGB).reshape(1, 1, 3)
        assert metrics(pixel, pixel)["de2000_mean"] == 0.0
    # White is L*a*b* (100, 0, 0) and black (0, 0, 0): ΔE00 = ΔL* / S_L, S_L = 1 at L̄ = 50.
    white, black = np.ones((1, 1, 3)), np.zeros((1, 1, 3))
    assert abs(metrics(white, black)["de2000_mean"] - 100.0) < 1e-9


def test_de2000_of_two_greys_is_the_lightness_term_alone():
    # Neutral greys: a* = b* = 0, so ΔE00 = |ΔL*| / S_L (Sharma et al. 2005, eq. 17).
    Y_1, Y_2 = 0.18, 0.20
    L_1, L_2 = 116 * Y_1 ** (1 / 3) - 16, 116 * Y_2 ** (1 / 3) - 16
    L_bar = (L_1 + L_2) / 2
    S_L = 1 + 0.015 * (L_bar - 50) ** 2 / math.sqrt(20 + (L_bar - 50) ** 2)
    result = metrics(np.full((1, 1, 3), Y_2), np.full((1, 1, 3), Y_1))
    assert abs(result["de2000_mean"] - abs(L_2 - L_1) / S_L) < 1e-9


def test_de2000_percentile_and_share_above_one_jnd():
    reference = np.zeros((4, 5, 3))
    image = reference.copy()
    image[2, 3] = 1.0                     # one pixel of 20 at ΔE00 = 100, the rest at 0
    result = metrics(image, reference)
    assert abs(result["de2000_mean"] - 100 / 20) < 1e-9
    # numpy's linear interpolation: rank 0.95 · 19 = 18.05 lies 5 % of the way to 100
    assert abs(result["de2000_p95"] - 5.0) < 1e-9
    assert result["de2000_above_jnd"] == 1 / 20


# ---- SSIM and FLIP ----------------------------------------------------------------------


def random_image(shape=(16, 16, 3), seed=0) -> np.ndarray:
    return np.random.default_rng(seed).random(shape)


def test_ssim_of_identical_images_is_one_and_of_different_images_less():
    reference = random_image()
    assert abs(metrics(reference, reference)["ssim"] - 1.0) < 1e-12
    assert metrics(np.clip(reference + 0.2, 0, 1), reference)["ssim"] < 0.95


def test_flip_of_identical_images_is_zero_and_of_very_different_images_above_half():
    reference = random_image()
    assert metrics(reference, reference)["flip_mean"] == 0.0
    result = metrics(np.zeros_like(reference), np.ones_like(reference))
    assert result["flip_mean"] > 0.5
    assert result["constants"]["flip_mode"] == "LDR"


def test_ldr_flip_reads_the_images_as_linear():
    # FLIP on the sRGB-encoded images with inputsRGB=True must give the same map as
    # metrics() on linear ones; passing linear values as sRGB would not (~0.1 apart).
    rng = np.random.default_rng(3)
    reference = random_image(seed=3)
    image = np.clip(reference + 0.1 * rng.standard_normal(reference.shape), 0, 1)
    def encode(a):
        return colour.cctf_encoding(a, function="sRGB").astype(np.float32)

    flip_map, _, _ = flip_evaluator.evaluate(encode(reference), encode(image), "LDR",
                                             inputsRGB=True, applyMagma=False)
    assert abs(metrics(image, reference)["flip_mean"] - float(flip_map.mean())) < 1e-4
    assert np.max(np.abs(error_maps(image, reference)["flip"] - flip_map[..., 0])) < 1e-4


def test_ldr_flip_clips_to_the_display_range():
    reference = random_image()
    image = reference.copy()
    image[4:8, 4:8] = 1.0
    brighter = image.copy()
    brighter[4:8, 4:8] = 3.0
    assert metrics(brighter, reference)["flip_mean"] == metrics(image, reference)["flip_mean"]


def test_hdr_case_accepts_values_above_one():
    reference = 8.0 * random_image()
    image = reference * 1.1
    same = metrics(reference, reference, clamped=False)
    result = metrics(image, reference, clamped=False)
    assert same["flip_mean"] == 0.0 and abs(same["ssim"] - 1.0) < 1e-12
    assert 0.0 < result["flip_mean"] < 1.0
    assert result["constants"]["flip_mode"] == "HDR"
    assert result["constants"]["peak"] == float(reference.max())
    assert abs(result["max_error"] - 0.1 * reference.max()) < 1e-9
    assert all(math.isfinite(result[k]) for k in ("psnr", "ssim", "de2000_mean", "de2000_p95"))


# ---- Error maps -------------------------------------------------------------------------


def test_error_maps_have_the_image_shape_and_nan_outside_the_mask():
    reference = random_image((6, 5, 3))
    image = np.clip(reference + 0.05, 0, 1)
    mask = np.ones((6, 5), bool)
    mask[0, :] = False
    maps = error_maps(image, reference, mask)
    assert sorted(maps) == ["de2000", "flip", "relative"]
    for name, values in maps.items():
        assert values.shape == (6, 5), name
        assert np.all(np.isnan(values[0])), name
        assert np.all(np.isfinite(values[1:])), name
    result = metrics(image, reference, mask=mask)
    assert abs(np.nanmean(maps["de2000"]) - result["de2000_mean"]) < 1e-12
    assert abs(np.nanmean(maps["flip"]) - result["flip_mean"]) < 1e-12


def test_metrics_and_maps_of_one_pair_are_the_two_functions_results(monkeypatch):
    """One validation and each per-pixel error once: the same numbers as metrics() and
    error_maps() called apart, with FLIP evaluated once instead of twice."""
    reference = random_image((7, 9, 3))
    image = np.clip(reference + 0.03 * np.sin(np.arange(7 * 9 * 3)).reshape(7, 9, 3), 0, 1)
    mask = np.ones((7, 9), bool)
    mask[3, 4] = False
    alone_m, alone_maps = metrics(image, reference, mask=mask), error_maps(image, reference, mask)
    calls = []
    real = flip_evaluator.evaluate
    monkeypatch.setattr(flip_evaluator, "evaluate", lambda *a, **k: calls.append(1) or real(*a, **k))
    m, maps = metrics_and_maps(image, reference, mask=mask)
    assert json.dumps(m, sort_keys=True) == json.dumps(alone_m, sort_keys=True)
    assert sorted(maps) == sorted(alone_maps)
    for k in maps:
        np.testing.assert_array_equal(maps[k], alone_maps[k])
    assert len(calls) == 1


def test_relative_map_is_signed_luminance_error():
    reference = np.full((4, 4, 3), 0.6)
    image = reference.copy()
    image[:2] = 0.5                       # darker on top, brighter below
    image[2:] = 0.7
    relative = error_maps(image, reference)["relative"]
    assert np.all(relative[:2] < 0) and np.all(relative[2:] > 0)
    # Grey: Y = the grey value (the matrix's middle row sums to 1)
    assert abs(relative[0, 0] - (0.5 - 0.6) / (0.6 + 0.01)) < 1e-9


@pytest.mark.parametrize("n", [1, cd.MIN_BLOCK - 1, 2 * cd.MIN_BLOCK + 1, 5 * cd.MIN_BLOCK + 3])
def test_de2000_in_blocks_on_threads_gives_the_bits_of_one_call(n, monkeypatch):
    rng = np.random.default_rng(n)
    a, b = rng.uniform(0, 1.5, (n, 3)), rng.uniform(0, 1.5, (n, 3))
    monkeypatch.setattr(cd, "cpu_count", lambda: 4)          # four blocks where n allows, on any machine
    blocks = cd._blocks(n)
    assert len(blocks) == max(1, min(4, n // cd.MIN_BLOCK))
    assert blocks[0].start == 0 and blocks[-1].stop == n
    assert all(x.stop == y.start for x, y in zip(blocks, blocks[1:]))
    threaded = cd.delta_E_CIE2000(a, b)
    with colour.domain_range_scale("reference"):              # one call over the whole array
        whole = np.asarray(colour.delta_E(cd.RGB_to_Lab(a), cd.RGB_to_Lab(b), method="CIE 2000"))
    assert threaded.shape == (n,) and threaded.dtype == np.float64
    np.testing.assert_array_equal(threaded, whole)
    np.testing.assert_allclose(threaded, de2000_by_hand(a, b), rtol=1e-9, atol=1e-12)
    image = cd.delta_E_CIE2000(a[: n - n % 7].reshape(7, -1, 3), b[: n - n % 7].reshape(7, -1, 3))
    np.testing.assert_array_equal(image.ravel(), whole[: n - n % 7])


def test_de2000_keeps_a_scale_the_caller_set_and_computes_in_the_reference_scale():
    a, b = np.full((3 * cd.MIN_BLOCK, 3), 0.2), np.full((3 * cd.MIN_BLOCK, 3), 0.3)
    want = cd.delta_E_CIE2000(a, b)
    with colour.domain_range_scale("1"):
        got = cd.delta_E_CIE2000(a, b)
        assert colour.get_domain_range_scale() == "1"
    np.testing.assert_array_equal(got, want)


def test_finite_pixels_is_every_channel_finite():
    rng = np.random.default_rng(3)
    for channels in (1, 3, 4):
        a = rng.uniform(-1, 1, (5, 7, channels))
        a[rng.random(a.shape) < 0.2] = np.nan
        a[rng.random(a.shape) < 0.1] = -np.inf
        a[2, 3] = 1e308                        # finite, large: a sum over channels would overflow
        want = np.array([[all(np.isfinite(a[i, j, c]) for c in range(channels)) for j in range(7)]
                         for i in range(5)])
        got = finite_pixels(a)
        assert got.dtype == np.bool_ and got.shape == (5, 7)
        np.testing.assert_array_equal(got, want)
        assert got[2, 3]


def test_a_region_measured_from_the_image_pair_equals_measuring_it_alone():
    rng = np.random.default_rng(5)
    reference = rng.uniform(0, 1, (23, 31, 3))
    reference[0, :4] = np.nan                                   # undefined, never compared
    image = np.clip(reference + rng.normal(0, 0.05, reference.shape), 0, None)
    image[0, :4] = 0.3
    variance = rng.uniform(0, 1e-3, reference.shape)
    mask = rng.random((23, 31)) < 0.8
    region = np.zeros((23, 31), bool)
    region[5:17, 3:20] = True
    empty = np.zeros((23, 31), bool)
    empty[0, :4] = True                                         # only undefined pixels
    for clamped in (True, False):
        got = metrics(image, reference, variance, mask, clamped=clamped, flip=False, ssim=False,
                      regions={"r": region, "empty": empty, "all": np.ones((23, 31), bool)})
        alone = metrics(image, reference, variance, mask & region, clamped=clamped, flip=False, ssim=False)
        assert got["regions"]["r"] == alone                     # exactly: the same per-pixel values
        assert got["regions"]["empty"] is None
        assert got["regions"]["all"] == {k: v for k, v in got.items() if k != "regions"}
        assert got["regions"]["r"]["pixels"] == int((mask & region & np.isfinite(reference).all(axis=2)).sum())
    assert "regions" not in metrics(image, reference, variance, mask)
    m, maps = metrics_and_maps(image, reference, variance, mask, flip=False, ssim=False, regions={"r": region})
    alone = metrics(image, reference, variance, mask & region, flip=False, ssim=False)
    assert m["regions"]["r"] == alone and np.nanmean(maps["de2000"][mask & region]) == alone["de2000_mean"]
    with pytest.raises(ValueError, match="region: expected a bool array of shape"):
        metrics(image, reference, regions={"r": region[:, :5]})


def test_the_regions_reuse_the_images_per_pixel_colour_difference(monkeypatch):
    calls = []
    real = cd.delta_E_CIE2000
    monkeypatch.setattr(cd, "delta_E_CIE2000", lambda a, b: calls.append(len(a)) or real(a, b))
    image, reference = two_pixel_case()
    regions = {"left": np.zeros((4, 4), bool), "top": np.zeros((4, 4), bool)}
    regions["left"][:, :2] = True
    regions["top"][:2] = True
    result = metrics(image, reference, flip=False, ssim=False, regions=regions)
    assert calls == [16]                                    # once, over every compared pixel
    assert result["regions"]["top"]["de2000_mean"] > 0 and result["regions"]["left"]["pixels"] == 8


def test_de2000_takes_rgb_triples_only():
    with pytest.raises(ValueError, match=r"shape \(\.\.\., 3\), found \(6, 2\)"):
        cd.delta_E_CIE2000(np.zeros((6, 2)), np.ones((6, 2)))
    assert cd.delta_E_CIE2000(np.ones(3), np.ones(3)).shape == ()
    np.testing.assert_array_equal(cd.delta_E_CIE2000(np.full((2, 3), 0.5), np.array([0.5, 0.5, 0.5])), [0.0, 0.0])


def _three_images():
    rng = np.random.default_rng(11)
    reference = rng.uniform(0.05, 0.9, (240, 320, 3))
    return reference, [np.clip(reference + rng.normal(0, s, reference.shape), 0, 1) for s in (0.02, 0.05, 0.1)]


def test_colour_differences_on_several_threads_keep_the_reference_scale_while_the_caller_has_another(monkeypatch):
    """colour's domain-range scale is one global: threads that set and restore it at once
    could leave one of them computing under the caller's scale. Every block is computed
    with the scale's lock held (a race made visible), and the values are the same."""
    from concurrent.futures import ThreadPoolExecutor

    reference, images = _three_images()
    want = [cd.delta_E_CIE2000(img, reference) for img in images]
    held, real = [], cd._delta_E
    monkeypatch.setattr(cd, "_delta_E", lambda *args: held.append(cd._SCALE.locked()) or real(*args))
    previous = colour.get_domain_range_scale()
    colour.set_domain_range_scale("1")
    try:
        for _ in range(3):
            with ThreadPoolExecutor(2) as pool:
                got = list(pool.map(lambda img: cd.delta_E_CIE2000(img, reference), images))
            for g, w in zip(got, want):
                np.testing.assert_array_equal(g, w)
        assert colour.get_domain_range_scale() == "1"
    finally:
        colour.set_domain_range_scale(previous)
    assert len(held) >= 2 * 3 * len(images) and all(held)
