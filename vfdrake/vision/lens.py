"""Lens distortion applied to rendered images (thesis Appendix A; OpenCV's 5-coefficient model).

Drake renders ideal pinhole images; a real lens bends the rays. The lens's image at raw pixel
``(u, v)`` shows what the pinhole image shows at the ideal pixel ``undistort(u, v)``
(:func:`vfdrake.camera.undistort_pixels`): so a point the pinhole images at ``uv`` appears at
``distort(uv)`` (:func:`vfdrake.camera.distort_pixels`, as ``cv2.projectPoints``). The map is
built once per camera (:func:`lens_remap`) and applied to every frame with ``cv2.remap``
(bilinear, :func:`apply_lens`).

Border: barrel distortion (k1 < 0) samples the pinhole image beyond its edge near the corners
(about 3 px at the corners for k1 = -0.25 at 320x240, f = 816 px). Rendered with a margin
(:func:`render_margin_px`: a larger render whose principal point is shifted by the margin) the
remap has real scene there; without one, the edge pixels are replicated (``BORDER_REPLICATE``:
no black border, whose dark band a dot detector would take for a blob).

Plain numpy/OpenCV, no Drake import.
"""
from __future__ import annotations

from typing import NamedTuple

import cv2
import numpy as np

from ..camera import has_distortion, normalize_pixels, undistort_normalized

__all__ = ["LensRemap", "lens_remap", "apply_lens", "render_margin_px", "render_intrinsics"]


class LensRemap(NamedTuple):
    """A remap table of one camera (:func:`lens_remap`).

    Attributes
    ----------
    map_x, map_y : numpy.ndarray, shape (H, W), float32
        For each raw output pixel, the pixel of the rendered (pinhole) image it samples, in the
        render's pixel coordinates (OpenCV convention, pixel centres at integers).
    inside : bool
        Every sample lies inside the render (no replicated border).
    """

    map_x: np.ndarray
    map_y: np.ndarray
    inside: bool


def render_intrinsics(K, margin_px):
    """K of a render enlarged by ``margin_px`` = (mx, my) pixels on each side: the principal point
    shifted by the margin, the focal lengths unchanged. (3, 3) array."""
    K_render = np.array(K, dtype=float)
    K_render[0, 2] += float(margin_px[0])
    K_render[1, 2] += float(margin_px[1])
    return K_render


def lens_remap(K, dist, image_size, margin_px=(0, 0)):
    """The remap table that turns a pinhole render into the lens's image.

    Parameters
    ----------
    K : array_like, shape (3, 3)
        The camera's intrinsics (OpenCV convention), of the output image.
    dist : sequence of float
        [k1, k2, p1, p2, k3] or a prefix (:func:`vfdrake.camera.distort_normalized`).
    image_size : (int, int)
        (width, height) of the output image, pixels.
    margin_px : (int, int)
        (mx, my): the render is (width + 2 mx) x (height + 2 my) pixels with intrinsics
        :func:`render_intrinsics` (K, margin).

    Returns
    -------
    LensRemap
    """
    width, height = int(image_size[0]), int(image_size[1])
    mx, my = int(margin_px[0]), int(margin_px[1])
    if mx < 0 or my < 0:
        raise ValueError(f"lens_remap: margins must be >= 0 pixels, got {margin_px}")
    v, u = np.indices((height, width), dtype=float)
    uv = np.column_stack([u.ravel(), v.ravel()])
    if has_distortion(dist):
        xn = undistort_normalized(normalize_pixels(K, uv), dist, iterations=30)
        ideal = xn @ np.asarray(K, float)[:2, :2].T + np.asarray(K, float)[:2, 2]
    else:
        ideal = uv
    map_x = (ideal[:, 0] + mx).reshape(height, width).astype(np.float32)
    map_y = (ideal[:, 1] + my).reshape(height, width).astype(np.float32)
    inside = bool(map_x.min() >= 0 and map_y.min() >= 0 and map_x.max() <= width + 2 * mx - 1
                  and map_y.max() <= height + 2 * my - 1)
    return LensRemap(map_x, map_y, inside)


def render_margin_px(K, dist, image_size):
    """(mx, my): the smallest render margin, pixels per side, with which :func:`lens_remap`'s
    bilinear samples all fall inside the render (0, 0 for a pinhole or pincushion distortion
    that stays inside)."""
    remap = lens_remap(K, dist, image_size)
    width, height = int(image_size[0]), int(image_size[1])
    over_x = max(-float(remap.map_x.min()), float(remap.map_x.max()) - (width - 1), 0.0)
    over_y = max(-float(remap.map_y.min()), float(remap.map_y.max()) - (height - 1), 0.0)
    return int(np.ceil(over_x - 1e-6)), int(np.ceil(over_y - 1e-6))


def apply_lens(image, remap: LensRemap):
    """The lens's image of a pinhole render: ``cv2.remap`` with bilinear interpolation.

    Parameters
    ----------
    image : numpy.ndarray, shape (H + 2 my, W + 2 mx) or with channels
        The render (any dtype ``cv2.remap`` takes; float32 keeps the interpolation unrounded).
    remap : LensRemap

    Returns
    -------
    numpy.ndarray, shape (H, W) (+ channels), the input's dtype
        Samples outside the render replicate its edge pixels.
    """
    return cv2.remap(image, remap.map_x, remap.map_y, interpolation=cv2.INTER_LINEAR,
                     borderMode=cv2.BORDER_REPLICATE)
