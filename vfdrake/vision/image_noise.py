"""Image realism: optional Gaussian blur (optics), a sensor model and gray-level Gaussian noise.

Drake's renderer gives noise-free, sharp images (DESIGN.md section 5); real cameras do not.
:func:`add_image_noise` blurs first (``cv2.GaussianBlur``, the optics), then applies the sensor:

* shot noise: a pixel of gray level I collects ``e = I N_fw / 255`` electrons (``N_fw`` the
  full-well capacity, at gray 255) with Poisson standard deviation ``sqrt(e)``, i.e. a gray-level
  variance ``I 255 / N_fw`` proportional to the signal (the Gaussian approximation of the Poisson
  count, good above ~10 electrons; the scenario requires ``N_fw >= 100``);
* read noise, ``read_noise_gray`` gray levels, signal independent, and the additive white noise
  ``sigma_gray`` on top (the two are one Gaussian of ``hypot(sigma_gray, read_noise_gray)``);
* 8-bit quantization: round and clip to [0, 255].
"""
from __future__ import annotations

import cv2
import numpy as np

__all__ = ["add_image_noise"]

_NOISE_BANK = {}


def _noise_field(shape, rng, bank_size=32, bank_seed=12345, crop=None):
    """A unit-variance Gaussian noise field: one of a bank of precomputed fields, rolled by a
    random 2-D offset (a fresh 320x240 field costs ~1 ms per frame; this ~0.1 ms). ``crop``
    (row0, col0, rows, cols): only that part of the field (the same draws)."""
    key = tuple(shape)
    if key not in _NOISE_BANK:
        _NOISE_BANK[key] = np.random.default_rng(bank_seed).standard_normal((bank_size,) + key, dtype=np.float32)
    bank = _NOISE_BANK[key]
    i, dy, dx = rng.integers(len(bank)), rng.integers(shape[0]), rng.integers(shape[1])
    if crop is None:
        return np.roll(bank[i], (int(dy), int(dx)), axis=(0, 1))
    row0, col0, rows, cols = crop
    # roll(field, (dy, dx))[r, c] = field[(r - dy) % H, (c - dx) % W]
    r = (np.arange(row0, row0 + rows) - int(dy)) % shape[0]
    c = (np.arange(col0, col0 + cols) - int(dx)) % shape[1]
    return bank[i][np.ix_(r, c)]


def add_image_noise(image, sigma_gray, rng, blur_sigma_px=0.0, fast=False, full_well_electrons=0.0,
                    read_noise_gray=0.0, crop_of=None):
    """Return a noisy uint8 copy of ``image`` (blur, shot noise, read + additive noise, quantization).

    Parameters
    ----------
    image : numpy.ndarray, shape (H, W) or (H, W, C), uint8 or float
        Gray or colour image, gray levels (a float image, e.g. a remapped render, is quantized
        only once, here). With 4 channels (RGBA) the alpha channel is left unchanged.
    sigma_gray : float
        Standard deviation of the additive noise in gray levels (>= 0).
    rng : numpy.random.Generator or int
        Random generator (or a seed for a new one), so runs are reproducible.
    blur_sigma_px : float
        Standard deviation in pixels of a Gaussian blur applied before the noise (0: none).
    fast : bool
        Draw the noise field from a bank of 32 precomputed fields, each rolled by a random offset
        (what the station's cameras use at 30 frames/s), instead of a fresh draw.
    full_well_electrons : float
        Full-well capacity, electrons at gray level 255: shot noise of variance ``I 255 / N_fw``
        gray levels^2 at gray level I (0: no shot noise).
    read_noise_gray : float
        Read noise, gray levels (standard deviation; 0: none).
    crop_of : (int, int, int, int), optional
        (row0, col0, height, width): ``image`` is the crop at (row0, col0) of a (height, width)
        image, and gets the noise that image would get there, from the same draws of ``rng``
        (so a windowed frame's pixels equal the full frame's; the blur is the crop's, exact
        where its support stays inside the crop or reaches the full image's border).

    Returns
    -------
    numpy.ndarray
        Same shape as ``image``, uint8.

    Raises
    ------
    ValueError
        On a negative sigma, full well or read noise, or a non-image input.
    """
    image = np.asarray(image)
    if image.ndim not in (2, 3) or image.size == 0:
        raise ValueError(f"image must be a non-empty (H, W) or (H, W, C) array, got shape {image.shape}")
    if not (np.isfinite(sigma_gray) and sigma_gray >= 0):
        raise ValueError(f"sigma_gray must be a finite value >= 0 (gray levels), got {sigma_gray!r}")
    if not (np.isfinite(blur_sigma_px) and blur_sigma_px >= 0):
        raise ValueError(f"blur_sigma_px must be a finite value >= 0 (pixels), got {blur_sigma_px!r}")
    if not (np.isfinite(full_well_electrons) and full_well_electrons >= 0):
        raise ValueError(f"full_well_electrons must be a finite value >= 0 (electrons), got {full_well_electrons!r}")
    if not (np.isfinite(read_noise_gray) and read_noise_gray >= 0):
        raise ValueError(f"read_noise_gray must be a finite value >= 0 (gray levels), got {read_noise_gray!r}")
    if not isinstance(rng, np.random.Generator):
        rng = np.random.default_rng(rng)
    color = image.ndim == 3 and image.shape[2] == 4
    work = image[..., :3] if color else image
    result = work.astype(np.float32)
    if blur_sigma_px > 0:
        result = cv2.GaussianBlur(result, (0, 0), sigmaX=float(blur_sigma_px), sigmaY=float(blur_sigma_px),
                                  borderType=cv2.BORDER_REPLICATE)
    # Read noise and the additive noise: one Gaussian (with no read noise exactly the additive one).
    sigma = float(np.hypot(sigma_gray, read_noise_gray)) if read_noise_gray > 0 else float(sigma_gray)
    signal = result
    if crop_of is None:
        full_shape, crop = result.shape, None
    else:
        row0, col0 = int(crop_of[0]), int(crop_of[1])
        full_shape = (int(crop_of[2]), int(crop_of[3])) + result.shape[2:]
        crop = (row0, col0, result.shape[0], result.shape[1])
        if row0 < 0 or col0 < 0 or row0 + crop[2] > full_shape[0] or col0 + crop[3] > full_shape[1]:
            raise ValueError(f"crop_of: a {crop[2]}x{crop[3]} crop at ({row0}, {col0}) leaves the "
                             f"{full_shape[0]}x{full_shape[1]} image")

    def cropped(field):
        return field if crop is None else field[crop[0]:crop[0] + crop[2], crop[1]:crop[1] + crop[3]]

    if sigma > 0 and fast:
        result = result + _noise_field(full_shape, rng, crop=crop) * np.float32(sigma)
    elif sigma > 0:
        result = result + cropped(rng.normal(0.0, sigma, size=full_shape).astype(np.float32))
    if full_well_electrons > 0:
        # Shot noise, std sqrt(I 255 / N_fw) gray levels at gray level I (of the blurred signal).
        shot_std = np.sqrt(np.maximum(signal, 0.0) * np.float32(255.0 / full_well_electrons))
        unit = (_noise_field(full_shape, rng, crop=crop) if fast
                else cropped(rng.standard_normal(size=full_shape, dtype=np.float32)))
        result = result + shot_std * unit
    noisy = np.clip(np.rint(result), 0, 255).astype(np.uint8)
    if color:
        out = image.astype(np.uint8, copy=True)
        out[..., :3] = noisy
        return out
    return noisy
