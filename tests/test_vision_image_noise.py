"""Tests of the image noise / blur model and the sensor model (shot and read noise, quantization)."""
import numpy as np
import pytest
from scipy.stats import norm

from vfdrake.vision.image_noise import add_image_noise


def test_noise_statistics_and_reproducibility():
    image = np.full((240, 320), 128, np.uint8)
    noisy = add_image_noise(image, 2.0, np.random.default_rng(0))
    difference = noisy.astype(float) - 128
    assert noisy.dtype == np.uint8 and noisy.shape == image.shape
    # Rounding adds 1/12 gray level^2 of variance.
    assert abs(difference.std() - np.sqrt(4 + 1 / 12)) < 0.05, f"noise std {difference.std():.3f}"
    assert abs(difference.mean()) < 0.05
    assert np.array_equal(noisy, add_image_noise(image, 2.0, 0)), "same seed must give the same image"
    assert not np.array_equal(noisy, add_image_noise(image, 2.0, 1))


def test_clipping_instead_of_wraparound():
    black = add_image_noise(np.zeros((100, 100), np.uint8), 5.0, 2)
    white = add_image_noise(np.full((100, 100), 255, np.uint8), 5.0, 3)
    assert black.max() < 40 and black.min() == 0, "dark pixels wrapped around to bright values"
    assert white.min() > 215 and white.max() == 255


def test_blur_and_identity():
    image = np.zeros((40, 40), np.uint8)
    image[:, 20:] = 200
    assert np.array_equal(add_image_noise(image, 0.0, 0), image)
    blurred = add_image_noise(image, 0.0, 0, blur_sigma_px=1.0)
    # A step at u = 19.5 blurred by a unit Gaussian: 200 * Phi(u - 19.5).
    expected = 200 * norm.cdf(np.arange(17, 23) - 19.5)
    assert np.abs(blurred[20, 17:23] - expected).max() < 3, f"{blurred[20, 17:23]} vs {expected.round(1)}"
    assert blurred[20, 0] == 0 and blurred[20, 39] == 200


def test_rgba_alpha_untouched():
    image = np.zeros((10, 12, 4), np.uint8)
    image[..., :3] = 100
    image[..., 3] = 255
    noisy = add_image_noise(image, 3.0, 4, blur_sigma_px=0.5)
    assert np.all(noisy[..., 3] == 255) and noisy[..., :3].std() > 1


@pytest.mark.parametrize("kwargs", [dict(sigma_gray=-1.0), dict(sigma_gray=np.nan),
                                    dict(sigma_gray=1.0, blur_sigma_px=-0.5),
                                    dict(sigma_gray=1.0, full_well_electrons=-5.0),
                                    dict(sigma_gray=1.0, read_noise_gray=np.inf)])
def test_bad_parameters_raise(kwargs):
    with pytest.raises(ValueError):
        add_image_noise(np.zeros((4, 4), np.uint8), rng=0, **kwargs)


def test_bad_image_raises():
    with pytest.raises(ValueError, match="image"):
        add_image_noise(np.zeros((0, 0), np.uint8), 1.0, 0)


QUANTIZATION_VARIANCE = 1.0 / 12.0      # gray levels^2 of the 8-bit rounding (signal uniform over a level)


@pytest.mark.parametrize("fast", [False, True])
def test_shot_noise_variance_is_proportional_to_the_signal(fast):
    # N_fw = 2000 electrons at gray 255: variance I 255 / N_fw gray levels^2 at gray level I.
    full_well = 2000.0
    levels = np.array([20.0, 60.0, 120.0, 200.0])
    variances = []
    for k, level in enumerate(levels):
        image = np.full((240, 320), level, np.float32) + 0.5 * np.random.default_rng(k).random((240, 320))
        noisy = add_image_noise(image, 0.0, np.random.default_rng(10 + k), fast=fast, full_well_electrons=full_well)
        variances.append(float(np.var(noisy.astype(float) - image)))
    variances = np.array(variances) - QUANTIZATION_VARIANCE
    expected = (levels + 0.25) * 255.0 / full_well
    assert np.allclose(variances, expected, rtol=0.05), f"variances {variances.round(3)} vs {expected.round(3)}"
    slope = np.polyfit(levels, variances, 1)
    assert slope[0] == pytest.approx(255.0 / full_well, rel=0.05) and abs(slope[1]) < 0.3, \
        f"variance = {slope[0]:.4f} I + {slope[1]:.3f}: proportional to the signal"


def test_read_noise_adds_to_the_additive_noise_in_quadrature_and_the_mean_is_kept():
    image = np.full((240, 320), 100.0, np.float32) + 0.5 * np.random.default_rng(3).random((240, 320))
    noisy = add_image_noise(image, 2.0, np.random.default_rng(4), read_noise_gray=1.5)
    difference = noisy.astype(float) - image
    assert difference.var() - QUANTIZATION_VARIANCE == pytest.approx(2.0 ** 2 + 1.5 ** 2, rel=0.03)
    assert abs(difference.mean()) < 0.05
    both = add_image_noise(image, 0.0, np.random.default_rng(5), full_well_electrons=1000.0, read_noise_gray=3.0)
    expected = 9.0 + 100.25 * 255.0 / 1000.0
    assert (both.astype(float) - image).var() - QUANTIZATION_VARIANCE == pytest.approx(expected, rel=0.04)


def test_without_a_sensor_model_the_frames_are_the_additive_model_bit_for_bit():
    image = np.random.default_rng(6).integers(0, 256, (240, 320)).astype(np.uint8)
    for fast in (False, True):
        plain = add_image_noise(image, 2.0, np.random.default_rng(7), blur_sigma_px=0.7, fast=fast)
        with_zeros = add_image_noise(image, 2.0, np.random.default_rng(7), blur_sigma_px=0.7, fast=fast,
                                     full_well_electrons=0.0, read_noise_gray=0.0)
        assert np.array_equal(plain, with_zeros)


def test_a_float_image_is_quantized_once_and_clipped():
    image = np.array([[-3.0, 0.4, 0.6, 254.6, 300.0]], np.float32)
    assert add_image_noise(image, 0.0, 0).tolist() == [[0, 0, 1, 255, 255]]
    dark = add_image_noise(np.zeros((100, 100), np.float32), 0.0, 1, full_well_electrons=500.0)
    assert dark.max() == 0, "no shot noise without signal"


@pytest.mark.parametrize("fast", [True, False])
def test_a_crop_gets_the_noise_the_full_image_gets_there(fast):
    image = np.random.default_rng(3).uniform(20, 230, (60, 80)).astype(np.float32)
    settings = dict(blur_sigma_px=1.0, fast=fast, full_well_electrons=5000.0, read_noise_gray=1.0)
    full = add_image_noise(image, 1.5, np.random.default_rng([7, 1, 4]), **settings)
    rows, cols = slice(10, 45), slice(0, 50)          # touching the full image's left border
    crop = add_image_noise(image[rows, cols], 1.5, np.random.default_rng([7, 1, 4]), crop_of=(10, 0, 60, 80),
                           **settings)
    support = 5                                       # the blur's: exact away from the crop's inner edges
    np.testing.assert_array_equal(crop[support:-support, :-support], full[10 + support:45 - support, 0:50 - support])
    with pytest.raises(ValueError, match="crop_of"):
        add_image_noise(image[:30, :30], 1.0, 0, crop_of=(40, 0, 60, 80))
