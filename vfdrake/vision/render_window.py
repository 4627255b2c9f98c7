"""Windowed rendering: the image region a tracker needs and the render region that gives it.

What the thesis does in software (15x15 windows around the predicted features, sec. 2.3), the
simulated cameras do in the renderer: while tracking, a camera renders only one bounding window
around the predicted features instead of the whole frame (a 320x240 VTK render costs ~10 ms,
a window around four dots ~2-3 ms, DESIGN.md sec. 5).

Three steps, each a pure function here (no Drake):

1. :func:`tracking_window`: the output-image rectangle the tracker's next extraction reads: the
   bounding box of its (border-retry) search windows at the predicted features, padded by the
   motion of one period and three standard deviations of the prediction (a frame captured a
   period early still covers the windows).
2. :func:`merge_windows`: the union of several consumers' rectangles (one bounding box).
3. :func:`render_region`: the region of the (margin-enlarged) pinhole render that the output
   rectangle is computed from: through the lens's remap table (bilinear: two samples per axis),
   widened by the blur's support and by :data:`EDGE_PAD_PX` (the renderer's FXAA smooths edges
   within a few pixels of the window border, so those pixels differ from the full render's),
   and containing the principal point (Drake's ``CameraInfo`` requires
   ``0 < center_x < width``, ``0 < center_y < height``), its size rounded up to a multiple of
   :data:`SIZE_QUANTUM_PX`.

Outside the delivered rectangle a windowed frame is :data:`NOT_RENDERED_GRAY` (white: no dark
blob for a dot detector); the camera reports the rectangle with the frame.

Conventions: output and render pixels in OpenCV's convention (centres at integers); a
rectangle ``[u_min, v_min, u_max, v_max]`` of floats covers the pixel centres in it; an integer
box ``(u0, v0, u1, v1)`` has exclusive ends (``image[v0:v1, u0:u1]``).
"""
from __future__ import annotations

import math

import numpy as np

__all__ = ["NOT_RENDERED_GRAY", "EDGE_PAD_PX", "SIZE_QUANTUM_PX", "tracking_window", "merge_windows", "render_region",
           "blur_support_px", "support_box", "box_contains"]

#: Gray level of the pixels a windowed frame did not render (white: no dark blob).
NOT_RENDERED_GRAY = 255
#: Pixels a window render is widened by on each side against the renderer's edge effects (FXAA):
#: measured in the station's scene, 4 px left differences up to 10 gray levels, 8 px one gray
#: level, 12 px none.
EDGE_PAD_PX = 12
#: Render boxes have widths and heights in multiples of this, px: the renderer reallocates its
#: buffers when the image size changes (measured: ~1 ms more per render than a repeated size).
SIZE_QUANTUM_PX = 16


def tracking_window(uv, image_size, half_px, speed_px_per_s=0.0, period_s=0.0, sigma_px=0.0, slack_px=2.0):
    """The output-image rectangle an extraction at ``uv`` reads, padded for one period's motion.

    Parameters
    ----------
    uv : array_like, shape (n, 2)
        Predicted feature positions in the camera's output (raw) image, px; NaN rows are ignored.
    image_size : (int, int)
        (width, height) of the output image, px.
    half_px : float
        Half side of the largest search window the extraction may use, px (the border retry's).
    speed_px_per_s : float or array_like, shape (n,)
        Predicted image speed of each feature, px/s.
    period_s : float
        How much earlier than the extraction's prediction a frame may be captured, s (one
        control period).
    sigma_px : float or array_like, shape (n,)
        Standard deviation of each prediction, px (three of them are added).
    slack_px : float
        Extra pixels on each side.

    Returns
    -------
    numpy.ndarray, shape (4,), or None
        ``[u_min, v_min, u_max, v_max]`` px clipped to the image; None when no prediction is
        finite or every padded window lies outside the image.
    """
    uv = np.asarray(uv, dtype=float).reshape(-1, 2)
    finite = np.isfinite(uv).all(axis=1)
    if not finite.any():
        return None
    if not (np.isfinite(half_px) and half_px >= 0):
        raise ValueError(f"tracking_window: half_px must be >= 0 pixels, got {half_px!r}")
    speed = np.broadcast_to(np.nan_to_num(np.asarray(speed_px_per_s, float), nan=0.0), (len(uv),))[finite]
    sigma = np.broadcast_to(np.nan_to_num(np.asarray(sigma_px, float), nan=0.0), (len(uv),))[finite]
    reach = float(half_px) + np.abs(speed) * float(period_s) + 3.0 * np.abs(sigma) + float(slack_px)
    lo = uv[finite] - reach[:, None]
    hi = uv[finite] + reach[:, None]
    width, height = int(image_size[0]), int(image_size[1])
    window = np.array([max(lo[:, 0].min(), 0.0), max(lo[:, 1].min(), 0.0),
                       min(hi[:, 0].max(), width - 1.0), min(hi[:, 1].max(), height - 1.0)])
    if window[2] < window[0] or window[3] < window[1]:
        return None
    return window


def merge_windows(windows):
    """The bounding box ``[u_min, v_min, u_max, v_max]`` of the rectangles that are not None
    (None when all are)."""
    boxes = [np.asarray(w, float) for w in windows if w is not None]
    if not boxes:
        return None
    boxes = np.stack(boxes)
    return np.array([boxes[:, 0].min(), boxes[:, 1].min(), boxes[:, 2].max(), boxes[:, 3].max()])


def blur_support_px(blur_sigma_px):
    """Half width of OpenCV's Gaussian kernel for ``sigma`` (``ksize = round(8 sigma + 1) | 1``
    for float images), px, plus one; 0 without blur."""
    if blur_sigma_px <= 0:
        return 0
    return int(round(8.0 * float(blur_sigma_px) + 1.0)) // 2 + 1


def box_contains(outer, inner):
    """Whether the integer box ``inner`` (u0, v0, u1, v1) lies inside ``outer``."""
    return outer[0] <= inner[0] and outer[1] <= inner[1] and inner[2] <= outer[2] and inner[3] <= outer[3]


def _grow_to_quantum(lo, hi, quantum, limit):
    """(lo, hi) widened to a multiple of ``quantum`` (toward ``limit``, then back from it)."""
    size = hi - lo
    wanted = min(-(-size // quantum) * quantum, limit)
    hi = min(lo + wanted, limit)
    return max(hi - wanted, 0), hi


def support_box(output_box, blur_sigma_px, image_size):
    """The output pixels whose values enter those of ``output_box`` = (u0, v0, u1, v1) (exclusive
    ends): the box grown by the blur's support (:func:`blur_support_px`)
    and clipped to the image (W, H)."""
    u0, v0, u1, v1 = output_box
    support = blur_support_px(blur_sigma_px)
    return (max(u0 - support, 0), max(v0 - support, 0),
            min(u1 + support, int(image_size[0])), min(v1 + support, int(image_size[1])))


def render_region(window, image_size, render_size, principal_point, margin_px=(0, 0), remap=None,
                  blur_sigma_px=0.0, pad_px=EDGE_PAD_PX, size_quantum_px=SIZE_QUANTUM_PX):
    """The output box a windowed frame delivers and the render box it is computed from.

    Parameters
    ----------
    window : array_like, shape (4,)
        ``[u_min, v_min, u_max, v_max]``: the output pixels wanted, px.
    image_size : (int, int)
        (W, H) of the output image, px.
    render_size : (int, int)
        (W + 2 mx, H + 2 my) of the full render, px.
    principal_point : (float, float)
        The full render's principal point in Drake's convention (``CameraInfo.center_x/y``:
        pixel centres at i + 0.5), px.
    margin_px : (int, int)
        The render's margin (mx, my) (no lens: output pixel (u, v) is render pixel (u + mx, v + my)).
    remap : vfdrake.vision.lens.LensRemap, optional
        The lens's table (output pixel -> render pixel it samples); None: no lens.
    blur_sigma_px : float
        The optics' blur applied to the output image (its support widens the region).
    pad_px : int
        Render pixels added on each side against edge effects (:data:`EDGE_PAD_PX`).
    size_quantum_px : int
        The render box's width and height are rounded up to multiples of this
        (:data:`SIZE_QUANTUM_PX`; 1: none), so that consecutive windows mostly keep their size.

    Returns
    -------
    output_box : tuple of int
        (u0, v0, u1, v1), exclusive ends: the output pixels the frame delivers (the window rounded
        out to whole pixels, clipped to the image).
    render_box : tuple of int
        (x0, y0, x1, y1), exclusive ends, in render pixels: the region to render, with
        ``x0 < center_x < x1`` and ``y0 < center_y < y1``, clipped to the render.
    """
    window = np.asarray(window, dtype=float).reshape(4)
    if not np.all(np.isfinite(window)) or window[2] < window[0] or window[3] < window[1]:
        raise ValueError(f"render_region: window must be a finite [u_min, v_min, u_max, v_max] with min <= max, "
                         f"got {window.tolist()}")
    width, height = int(image_size[0]), int(image_size[1])
    render_w, render_h = int(render_size[0]), int(render_size[1])
    u0 = min(max(int(math.floor(window[0])), 0), width - 1)
    v0 = min(max(int(math.floor(window[1])), 0), height - 1)
    u1 = max(min(int(math.ceil(window[2])) + 1, width), u0 + 1)
    v1 = max(min(int(math.ceil(window[3])) + 1, height), v0 + 1)
    bu0, bv0, bu1, bv1 = support_box((u0, v0, u1, v1), blur_sigma_px, (width, height))
    if remap is not None:
        xs, ys = remap.map_x[bv0:bv1, bu0:bu1], remap.map_y[bv0:bv1, bu0:bu1]
        x0, y0 = int(math.floor(float(xs.min()))), int(math.floor(float(ys.min())))
        x1, y1 = int(math.floor(float(xs.max()))) + 2, int(math.floor(float(ys.max()))) + 2   # bilinear
    else:
        mx, my = int(margin_px[0]), int(margin_px[1])
        x0, y0, x1, y1 = bu0 + mx, bv0 + my, bu1 + mx, bv1 + my
    x0, y0, x1, y1 = x0 - int(pad_px), y0 - int(pad_px), x1 + int(pad_px), y1 + int(pad_px)
    cx, cy = float(principal_point[0]), float(principal_point[1])
    x0, x1 = min(x0, int(math.ceil(cx)) - 1), max(x1, int(math.floor(cx)) + 1)
    y0, y1 = min(y0, int(math.ceil(cy)) - 1), max(y1, int(math.floor(cy)) + 1)
    x0, y0, x1, y1 = max(x0, 0), max(y0, 0), min(x1, render_w), min(y1, render_h)
    quantum = int(size_quantum_px)
    if quantum < 1:
        raise ValueError(f"render_region: size_quantum_px must be >= 1, got {size_quantum_px!r}")
    x0, x1 = _grow_to_quantum(x0, x1, quantum, render_w)
    y0, y1 = _grow_to_quantum(y0, y1, quantum, render_h)
    return (u0, v0, u1, v1), (x0, y0, x1, y1)
