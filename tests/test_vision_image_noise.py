"""Tests of the image noise / blur model."""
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
                                    dict(sigma_gray=1.0, blur_sigma_px=-0.5)])
def test_bad_parameters_raise(kwargs):
    with pytest.raises(ValueError):
        add_image_noise(np.zeros((4, 4), np.uint8), rng=0, **kwargs)


def test_bad_image_raises():
    with pytest.raises(ValueError, match="image"):
        add_image_noise(np.zeros((0, 0), np.uint8), 1.0, 0)
