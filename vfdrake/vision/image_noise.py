"""Image realism: optional Gaussian blur (optics) and gray-level Gaussian noise (sensor).

Drake's renderer gives noise-free, sharp images (DESIGN.md section 5); real cameras do not.
:func:`add_image_noise` blurs first (``cv2.GaussianBlur``) and then adds zero-mean Gaussian noise
of ``sigma_gray`` gray levels, rounds and clips to [0, 255].
"""
from __future__ import annotations

import cv2
import numpy as np

__all__ = ["add_image_noise"]

_NOISE_BANK = {}


def _noise_field(shape, rng, bank_size=32, bank_seed=12345):
    """A unit-variance Gaussian noise field: one of a bank of precomputed fields, rolled by a
    random 2-D offset (a fresh 320x240 field costs ~1 ms per frame; this ~0.1 ms)."""
    key = tuple(shape)
    if key not in _NOISE_BANK:
        _NOISE_BANK[key] = np.random.default_rng(bank_seed).standard_normal((bank_size,) + key, dtype=np.float32)
    bank = _NOISE_BANK[key]
    i, dy, dx = rng.integers(len(bank)), rng.integers(shape[0]), rng.integers(shape[1])
    return np.roll(bank[i], (int(dy), int(dx)), axis=(0, 1))


def add_image_noise(image, sigma_gray, rng, blur_sigma_px=0.0, fast=False):
    """Return a noisy uint8 copy of ``image``.

    Parameters
    ----------
    image : numpy.ndarray, shape (H, W) or (H, W, C), uint8
        Gray or colour image. With 4 channels (RGBA) the alpha channel is left unchanged.
    sigma_gray : float
        Standard deviation of the additive noise in gray levels (>= 0).
    rng : numpy.random.Generator or int
        Random generator (or a seed for a new one), so runs are reproducible.
    blur_sigma_px : float
        Standard deviation in pixels of a Gaussian blur applied before the noise (0: none).
    fast : bool
        Draw the noise field from a bank of 32 precomputed fields, each rolled by a random offset
        (what the station's cameras use at 30 frames/s), instead of a fresh draw.

    Returns
    -------
    numpy.ndarray
        Same shape as ``image``, uint8.

    Raises
    ------
    ValueError
        On a negative sigma or a non-image input.
    """
    image = np.asarray(image)
    if image.ndim not in (2, 3) or image.size == 0:
        raise ValueError(f"image must be a non-empty (H, W) or (H, W, C) array, got shape {image.shape}")
    if not (np.isfinite(sigma_gray) and sigma_gray >= 0):
        raise ValueError(f"sigma_gray must be a finite value >= 0 (gray levels), got {sigma_gray!r}")
    if not (np.isfinite(blur_sigma_px) and blur_sigma_px >= 0):
        raise ValueError(f"blur_sigma_px must be a finite value >= 0 (pixels), got {blur_sigma_px!r}")
    if not isinstance(rng, np.random.Generator):
        rng = np.random.default_rng(rng)
    color = image.ndim == 3 and image.shape[2] == 4
    work = image[..., :3] if color else image
    result = work.astype(np.float32)
    if blur_sigma_px > 0:
        result = cv2.GaussianBlur(result, (0, 0), sigmaX=float(blur_sigma_px), sigmaY=float(blur_sigma_px),
                                  borderType=cv2.BORDER_REPLICATE)
    if sigma_gray > 0 and fast:
        result = result + _noise_field(result.shape, rng) * np.float32(sigma_gray)
    elif sigma_gray > 0:
        result = result + rng.normal(0.0, float(sigma_gray), size=result.shape).astype(np.float32)
    noisy = np.clip(np.rint(result), 0, 255).astype(np.uint8)
    if color:
        out = image.astype(np.uint8, copy=True)
        out[..., :3] = noisy
        return out
    return noisy
