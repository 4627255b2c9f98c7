"""Windowed sub-pixel extraction of black dots (thesis section 2.3, "Image feature detection/extraction").

The thesis method, step by step:

1. the tracker predicts where the dot will be in the new frame (see :mod:`vfdrake.vision.kalman`);
2. in a ``window x window`` search window (15 x 15 px in the thesis) centred there, the dark pixel
   (``I < I_t``) nearest to the prediction is selected;
3. all dark pixels 4-connected to it form the dot's region (here: ``cv2.connectedComponents``
   with connectivity 4 on the thresholded window, which measured faster than ``cv2.floodFill``
   on 15 x 15 windows because flood fill needs a freshly zeroed (h+2, w+2) mask per call);
4. the sub-pixel position is the weighted centroid of the region (the unnumbered equation after
   "mass center" in section 2.3).

The thesis weights each pixel by its intensity ``I`` (``weighting="intensity"``). For a *black*
dot that favours the lighter, partially covered edge pixels, so the estimate is pulled towards
the brighter side of the dot whenever the edge is not perfectly symmetric (anti-aliasing at a
sub-pixel position, a brightness gradient across the dot). Two alternatives are offered:

* ``"darkness"`` (``DEFAULT_WEIGHTING``): weights ``I_t - I`` over the region, which grow with the
  pixel's dot coverage (linearly above the coverage that reaches the threshold);
* ``"background"``: weights ``I_b - I`` over the region grown by one pixel (8-neighbourhood),
  ``I_b`` being the mean of the window's light pixels outside it. These weights are
  proportional to coverage for every rim pixel, including those lighter than ``I_t``, which
  removes most of the remaining anti-aliasing bias (3x smaller RMS error on synthetic dots) at
  ~50 % more time per dot.

On the station's *rendered* images the advantage disappears: the renderer's edge smoothing is
not proportional to coverage, and near the pen's edge the window's light pixels mix the pen
top (~170), its side (~134) and the table (~107), which biases ``I_b``. ``vfdrake bench vision``
(12 arm / pen poses, 276 dots) measured RMS errors of 0.143 px (darkness), 0.152 px (intensity)
and 0.152 px (background), 0.155 / 0.179 px on the pen dots (darkness / background): so
``"darkness"`` stays the default.

``tests/test_vision_dots.py`` measures the three.

Two implementations of the N-dot call give the same results: :func:`extract_dots` processes all
windows of a frame at once (one gather of the windows, one ``cv2.connectedComponents`` call over
the windows stacked with a light row between them, array operations for the seeds, weights and
moments), :func:`extract_dots_per_window` is the one-window-at-a-time reference (a loop over the
method of :func:`extract_dot`). Per window, each 15 x 15 window costs ~15-20 us, nearly all of it
Python and small-array overhead; batched, the four gripper dots of a rendered frame cost about
as much as two per-window dots (``vfdrake bench vision``, medians of 3 runs on a busy 2-core
machine: 0.038 ms batched, 0.076 ms per window, 0.48 ms for the full-frame OpenCV pass, on the
same frame in the same run).

Pixel coordinates follow OpenCV: ``(u, v)`` = (column, row), pixel centres at integers.

Bad input never raises: an empty or non-2-D image, an image of the wrong size, a NaN
prediction, a window leaving the image or a window without a dark pixel each give
``valid=False`` and a ``reason`` (one of the ``REASON_*`` constants). Only programming errors
(an even window size, an unknown weighting) raise ``ValueError``.
"""
from __future__ import annotations

import math
from typing import NamedTuple

import cv2
import numpy as np

__all__ = [
    "DEFAULT_THRESHOLD", "DEFAULT_WINDOW", "DEFAULT_WEIGHTING", "DotResult", "DotsResult",
    "extract_dot", "extract_dots", "extract_dots_per_window",
    "REASON_OK", "REASON_TOUCHES_BORDER", "REASON_ZERO_WEIGHT", "REASON_BAD_IMAGE",
    "REASON_WRONG_SIZE", "REASON_BAD_PREDICTION", "REASON_WINDOW_OUTSIDE", "REASON_NO_DARK_PIXEL",
    "DOT_REASONS",
]

#: Default dark threshold ``I_t`` in gray levels: black dots (~0-60) on a light surface (~150-255).
DEFAULT_THRESHOLD = 100.0
#: Search window side in pixels (thesis: 15 x 15).
DEFAULT_WINDOW = 15
#: Centroid weighting used when none is given (see the module docstring).
DEFAULT_WEIGHTING = "darkness"

REASON_OK = "ok"
REASON_TOUCHES_BORDER = "dot region touches the search-window border (centroid may be biased)"
REASON_ZERO_WEIGHT = "all region pixels have zero intensity weight; unweighted centroid used"
REASON_BAD_IMAGE = "image is not a non-empty 2-D numeric array"
REASON_WRONG_SIZE = "image size differs from the expected size"
REASON_BAD_PREDICTION = "predicted position is NaN, infinite or malformed"
REASON_WINDOW_OUTSIDE = "search window leaves the image"
REASON_NO_DARK_PIXEL = "no dark pixel (I < threshold) in the search window"

#: All reasons :func:`extract_dot` can give, in a fixed order (index = numeric reason code).
DOT_REASONS = (REASON_OK, REASON_TOUCHES_BORDER, REASON_ZERO_WEIGHT, REASON_BAD_IMAGE,
               REASON_WRONG_SIZE, REASON_BAD_PREDICTION, REASON_WINDOW_OUTSIDE, REASON_NO_DARK_PIXEL)

_NAN2 = (float("nan"), float("nan"))
_WEIGHTINGS = ("darkness", "intensity", "background")
_DARKNESS, _INTENSITY, _BACKGROUND = range(3)
_KERNEL_3X3 = np.ones((3, 3), dtype=np.uint8)
# Pixel types OpenCV's functions accept.
_IMAGE_DTYPES = tuple(np.dtype(t) for t in (np.uint8, np.int8, np.uint16, np.int16, np.int32,
                                            np.float32, np.float64))
_WINDOW_CACHE: dict = {}


class DotResult(NamedTuple):
    """Result of one windowed dot extraction.

    Attributes
    ----------
    uv : numpy.ndarray, shape (2,)
        Sub-pixel centroid (u, v) in pixels, NaN when not valid.
    valid : bool
        True when a dot region was found.
    reason : str
        ``REASON_OK`` or why the result is invalid or possibly biased.
    n_pixels : int
        Number of pixels in the dot's 4-connected region (0 when not valid).
    """

    uv: np.ndarray
    valid: bool
    reason: str
    n_pixels: int


class DotsResult(NamedTuple):
    """Results of :func:`extract_dots` for N dots.

    Attributes
    ----------
    uv : numpy.ndarray, shape (N, 2)
        Centroids in pixels, NaN rows where not valid.
    valid : numpy.ndarray of bool, shape (N,)
    reasons : list of str, length N
    n_pixels : numpy.ndarray of int, shape (N,)
    """

    uv: np.ndarray
    valid: np.ndarray
    reasons: list
    n_pixels: np.ndarray


def _window_tables(height, width):
    """Cached per-window-shape tables: coordinate vectors, moment basis (3, h*w), border mask."""
    key = (height, width)
    tables = _WINDOW_CACHE.get(key)
    if tables is None:
        rows = np.arange(height, dtype=float)
        cols = np.arange(width, dtype=float)
        grid_v, grid_u = np.meshgrid(rows, cols, indexing="ij")
        basis = np.stack([np.ones(height * width), grid_u.ravel(), grid_v.ravel()])
        border = np.ones((height, width), dtype=bool)
        border[1:-1, 1:-1] = False
        tables = _WINDOW_CACHE[key] = (rows, cols, basis, border)
    return tables


def _check_config(window, weighting):
    if int(window) != window or window < 3 or window % 2 == 0:
        raise ValueError(f"window must be an odd integer >= 3 (pixels), got {window!r}")
    if weighting not in _WEIGHTINGS:
        raise ValueError(f"weighting must be one of {_WEIGHTINGS}, got {weighting!r}")


def _image_problem(gray, expected_shape):
    """Reason string when ``gray`` is unusable, else None."""
    if (not isinstance(gray, np.ndarray) or gray.ndim != 2 or gray.size == 0
            or gray.dtype not in _IMAGE_DTYPES):
        return REASON_BAD_IMAGE
    if expected_shape is not None and gray.shape != tuple(expected_shape):
        return REASON_WRONG_SIZE
    return None


def _invalid(reason):
    return DotResult(np.array(_NAN2), False, reason, 0)


def _extract(gray, u, v, half, threshold, mode, clip_window):
    """Extraction on a validated image and finite prediction (u, v); see :func:`extract_dot`."""
    height, width = gray.shape
    iu = math.floor(u + 0.5)
    iv = math.floor(v + 0.5)
    u0, u1, v0, v1 = iu - half, iu + half + 1, iv - half, iv + half + 1
    if u0 < 0 or v0 < 0 or u1 > width or v1 > height:
        if not clip_window:
            return _invalid(REASON_WINDOW_OUTSIDE)
        u0, v0, u1, v1 = max(u0, 0), max(v0, 0), min(u1, width), min(v1, height)
        if u1 - u0 < 1 or v1 - v0 < 1:
            return _invalid(REASON_WINDOW_OUTSIDE)
    win = gray[v0:v1, u0:u1]
    dark = win < threshold
    if not dark.any():
        return _invalid(REASON_NO_DARK_PIXEL)
    rows, cols, basis, border = _window_tables(v1 - v0, u1 - u0)
    # Step 2: the dark pixel nearest to the (sub-pixel) prediction. The pixel containing the
    # prediction is the nearest pixel of all, so the distance search runs only when it is light.
    if u0 <= iu < u1 and v0 <= iv < v1 and dark[iv - v0, iu - u0]:
        seed = (iv - v0) * (u1 - u0) + (iu - u0)
    else:
        dist2 = (cols - (u - u0)) ** 2 + ((rows - (v - v0)) ** 2)[:, None]
        seed = int(np.where(dark, dist2, np.inf).argmin())
    # Step 3: its 4-connected dark region inside the window.
    _, labels = cv2.connectedComponents(dark.view(np.uint8), connectivity=4, ltype=cv2.CV_16U)
    region = labels == labels.flat[seed]
    # Step 4: weighted centroid from the moments (sum w, sum w u, sum w v).
    if mode == _DARKNESS:
        weights = (threshold - win) * region
    elif mode == _INTENSITY:
        weights = win * region
    else:
        # Local background level minus I over the region grown by one pixel (8-neighbourhood),
        # so the partially covered rim pixels above the threshold count too.
        grown = cv2.dilate(region.view(np.uint8), _KERNEL_3X3).view(bool)
        # Mean over light pixels outside the grown region; cv2.mean gives 0 for an empty mask,
        # then (dot filling the window) the threshold stands in for the background level.
        level = cv2.mean(win, mask=(~(grown | dark)).view(np.uint8))[0]
        level = level if level >= threshold else threshold
        weights = np.maximum(level - win.astype(float), 0.0) * grown
    moments = basis @ weights.ravel()
    reason = REASON_OK
    if not moments[0] > 0.0:
        moments = basis @ region.ravel()
        reason = REASON_ZERO_WEIGHT
    uv = np.array([moments[1] / moments[0] + u0, moments[2] / moments[0] + v0])
    n_pixels = int(np.count_nonzero(region))
    if reason == REASON_OK and (region & border).any():
        reason = REASON_TOUCHES_BORDER
    return DotResult(uv, True, reason, n_pixels)


def _extract_with_retry(gray, u, v, half, threshold, mode, clip_window, retry_half):
    result = _extract(gray, u, v, half, threshold, mode, clip_window)
    if retry_half and result.reason == REASON_TOUCHES_BORDER:
        retry = _extract(gray, u, v, retry_half, threshold, mode, clip_window)
        if retry.valid:
            return retry
    return result


def _retry_half(border_retry_window, window):
    if border_retry_window is None:
        return 0
    _check_config(border_retry_window, _WEIGHTINGS[0])
    if border_retry_window <= window:
        raise ValueError(f"border_retry_window ({border_retry_window}) must exceed window ({window})")
    return int(border_retry_window) // 2


def extract_dot(gray, predicted_uv, window=DEFAULT_WINDOW, threshold=DEFAULT_THRESHOLD,
                weighting=None, expected_shape=None, clip_window=False, border_retry_window=None):
    """Extract one black dot near a predicted position (thesis section 2.3).

    Parameters
    ----------
    gray : numpy.ndarray, shape (H, W)
        Grayscale image, normally uint8 (u/int8, u/int16, int32, float32/64 also work), gray levels.
    predicted_uv : array_like, shape (2,)
        Predicted dot position (u, v) in pixels, e.g. the Kalman prediction.
    window : int
        Odd side of the square search window in pixels (thesis: 15), centred on the pixel
        nearest to the prediction.
    threshold : float
        Dark threshold ``I_t`` in gray levels: a pixel is dark when ``I < I_t``.
    weighting : {"darkness", "intensity", "background"}, optional
        Centroid weights (default ``DEFAULT_WEIGHTING``): ``I_t - I`` over the region
        ("darkness"), the thesis's ``I`` ("intensity"), or ``I_b - I`` over the region grown by one
        pixel, with ``I_b`` the mean of the window's light pixels outside it ("background").
    expected_shape : tuple of int, optional
        (H, W) the image must have; another size gives ``REASON_WRONG_SIZE``.
    clip_window : bool
        If False (default) a window that leaves the image gives ``REASON_WINDOW_OUTSIDE``;
        if True the window is clipped to the image (a dot cut by the image border is biased).
    border_retry_window : int, optional
        If given (odd, > ``window``), a region that touches the window border is extracted again
        in a window of this size at the same prediction, so that the centroid is that of the
        whole blob (a tracker needs this to gate a foreign blob at its true distance). If the
        retry fails (e.g. it would leave the image) the first result is kept.

    Returns
    -------
    DotResult
        ``uv`` (2,) px, ``valid``, ``reason``, ``n_pixels``. A region touching the window border
        is still reported (valid) with ``REASON_TOUCHES_BORDER``.
    """
    weighting = DEFAULT_WEIGHTING if weighting is None else weighting
    _check_config(window, weighting)
    problem = _image_problem(gray, expected_shape)
    if problem is not None:
        return _invalid(problem)
    try:
        prediction = np.asarray(predicted_uv, dtype=float).reshape(2)
    except (TypeError, ValueError):
        return _invalid(REASON_BAD_PREDICTION)
    u, v = float(prediction[0]), float(prediction[1])
    if not (np.isfinite(u) and np.isfinite(v)):
        return _invalid(REASON_BAD_PREDICTION)
    return _extract_with_retry(gray, u, v, int(window) // 2, float(threshold), _WEIGHTINGS.index(weighting),
                               clip_window, _retry_half(border_retry_window, window))


# ----------------------------------------------------------------------------- batched path
# The same method as _extract, for all windows of one image at once (issue 16: the per-window
# path spends ~15-20 us per dot in Python and small-array overhead, which ate the point of the
# thesis's 15 x 15 windows). The windows are gathered into one (M, side^2) array by one `take`,
# thresholded into a stack of windows with a light separator row between them (4-connectivity
# cannot cross it) and labelled by ONE cv2.connectedComponents call; the seeds, regions,
# weights and moments are then array operations over all windows. Labels are 16-bit while
# they fit (measured 2x faster than 32-bit on these small images).
_OK, _TOUCHES, _ZERO, _BAD_IMAGE, _WRONG_SIZE, _BAD_PREDICTION, _OUTSIDE, _NO_DARK = range(len(DOT_REASONS))
_BATCH_CACHE: dict = {}
_MAX_16U_LABELS = 65535


def _batch_tables(side, shape):
    """Cached tables for ``side x side`` windows in an image of ``shape`` (H, W).

    Returns ``(limits, row_step, offsets, steps, basis_t, region_basis_t)``: the exclusive upper
    bounds (u, v) of ``prediction + 0.5`` for a window inside the image (a tuple), the flat-index step
    ``[1, W]`` (2,), the flat offsets (side^2,) of a window's pixels from its top-left pixel, the
    float steps (side,), the moment basis (side^2, 3) ``[1, u, v]`` and the region basis
    (side^2, 4) ``[1, on the border ring, u, v]``.
    """
    key = (side, shape)
    tables = _BATCH_CACHE.get(key)
    if tables is None:
        height, width = shape
        half = side // 2
        _, _, basis, border = _window_tables(side, side)
        offsets = (np.arange(side)[:, None] * width + np.arange(side)).ravel()
        region_basis = np.stack([basis[0], border.ravel().astype(float), basis[1], basis[2]])
        tables = _BATCH_CACHE[key] = (
            (float(width - half), float(height - half)), np.array([1, width]), offsets,
            np.arange(side, dtype=float), np.ascontiguousarray(basis.T), np.ascontiguousarray(region_basis.T))
    return tables


def _extract_windows(gray, predictions, shifted, half, threshold, mode):
    """:func:`_extract` for M windows that lie inside the image, in array operations.

    Parameters
    ----------
    gray : numpy.ndarray, shape (H, W)
    predictions : numpy.ndarray, shape (M, 2)
        Finite predictions (u, v), px.
    shifted : numpy.ndarray, shape (M, 2)
        ``predictions + 0.5`` (its floor is the pixel nearest to the prediction, the window's
        centre), each coordinate in ``[half, size - half)``.

    Returns
    -------
    uv : (M, 2) px (NaN where invalid), codes : (M,) index into DOT_REASONS, n_pixels : (M,) int
    """
    count, side = len(predictions), 2 * half + 1
    size, centre = side * side, half * side + half
    _, row_step, offsets, steps, basis_t, region_basis_t = _batch_tables(side, gray.shape)
    corner = (shifted - half).astype(np.intp)        # top-left pixel (u, v): floor, as shifted >= half
    windows = gray.ravel().take((corner @ row_step)[:, None] + offsets)          # (M, side^2)
    stacked = np.zeros((count, (side + 1) * side), dtype=bool)                    # + a light row
    np.less(windows, threshold, out=stacked[:, :size])
    ltype = cv2.CV_16U if stacked.size // 2 + 1 < _MAX_16U_LABELS else cv2.CV_32S
    _, labels = cv2.connectedComponents(stacked.view(np.uint8).reshape(-1, side), connectivity=4, ltype=ltype)
    labels = labels.reshape(count, (side + 1) * side)[:, :size]
    # Step 2: the seed is the window's centre pixel (the pixel containing the prediction) when it
    # is dark (label > 0), else the first minimum of the squared distance in row-major order.
    seed_label = labels[:, centre]
    light_centre = None
    if 0 in seed_label.tolist():              # (Python scans of these few values beat numpy's reductions)
        light_centre = np.flatnonzero(seed_label == 0)
        local = predictions[light_centre] - corner[light_centre]
        du, dv = steps - local[:, :1], steps - local[:, 1:]
        dist2 = du[:, None, :] ** 2 + (dv ** 2)[:, :, None]
        dark = stacked[light_centre, :size].reshape(-1, side, side)
        seed = np.where(dark, dist2, np.inf).reshape(light_centre.size, size).argmin(axis=1)
        seed_label = seed_label.copy()
        seed_label[light_centre] = labels[light_centre, seed]    # still 0 where no pixel is dark
    # Step 3: the seed's 4-connected region; step 4: its weighted moments (sum w, sum w u, sum w v).
    region = labels == seed_label[:, None]                                         # (M, side^2)
    if mode == _DARKNESS:
        weights = np.zeros((count, size))
        np.subtract(threshold, windows, out=weights, where=region)
    elif mode == _INTENSITY:
        weights = windows * region
    else:
        grown_stack = np.zeros((count, (side + 1) * side), dtype=np.uint8)
        grown_stack[:, :size] = region
        grown = cv2.dilate(grown_stack.reshape(-1, side), _KERNEL_3X3).reshape(count, -1)[:, :size].view(bool)
        light = ~(grown | stacked[:, :size])
        n_light = np.count_nonzero(light, axis=1)
        level = np.zeros(count)
        np.divide(np.where(light, windows, 0).sum(axis=1, dtype=float), n_light, out=level, where=n_light > 0)
        level = np.where(level >= threshold, level, threshold)
        weights = np.maximum(level[:, None] - windows.astype(float), 0.0) * grown
    moments = weights @ basis_t                                                   # (M, 3)
    counts = region @ region_basis_t                  # (M, 4): pixels, border pixels, sum u, sum v
    codes = (counts[:, 1] > 0.0).astype(np.intp)                                  # _OK or _TOUCHES
    if not all(weight > 0.0 for weight in moments[:, 0].tolist()):
        zero = ~(moments[:, 0] > 0.0)
        moments[zero] = counts[zero][:, [0, 2, 3]]                     # the unweighted centroid
        codes[zero] = _ZERO
    uv = moments[:, 1:] / moments[:, :1] + corner
    n_pixels = counts[:, 0].astype(int)
    if light_centre is not None:
        none = seed_label == 0
        uv[none], codes[none], n_pixels[none] = np.nan, _NO_DARK, 0
    return uv, codes, n_pixels


def _extract_many(gray, predictions, half, threshold, mode, clip_window):
    """:func:`_extract` for M predictions (M, 2): (uv (M, 2), codes (M,), n_pixels (M,)).

    Rows that are not finite get ``REASON_BAD_PREDICTION``; windows cut by the image border
    ``REASON_WINDOW_OUTSIDE`` or, with ``clip_window``, the per-window path's clipped result.
    """
    shifted = predictions + 0.5                # floor(shifted): the pixel containing the prediction
    limit_u, limit_v = _batch_tables(2 * half + 1, gray.shape)[0]
    if all(half <= u < limit_u and half <= v < limit_v for u, v in shifted.tolist()):      # False for NaN
        return _extract_windows(gray, predictions, shifted, half, threshold, mode)
    inside = ((shifted >= half) & (shifted < (limit_u, limit_v))).all(axis=1)
    count = len(predictions)
    uv = np.full((count, 2), np.nan)
    finite = np.isfinite(predictions).all(axis=1)
    codes = np.where(finite, _OUTSIDE, _BAD_PREDICTION)
    n_pixels = np.zeros(count, dtype=int)
    rows = np.flatnonzero(inside)
    if rows.size:
        uv[rows], codes[rows], n_pixels[rows] = _extract_windows(gray, predictions[rows], shifted[rows], half,
                                                                 threshold, mode)
    if clip_window:
        for i in np.flatnonzero(finite & ~inside):   # windows cut by the image border: the per-window path
            result = _extract(gray, float(predictions[i, 0]), float(predictions[i, 1]), half, threshold, mode, True)
            codes[i] = DOT_REASONS.index(result.reason)
            if result.valid:
                uv[i], n_pixels[i] = result.uv, result.n_pixels
    return uv, codes, n_pixels


def extract_dots(gray, predicted_uvs, window=DEFAULT_WINDOW, threshold=DEFAULT_THRESHOLD,
                 weighting=None, expected_shape=None, clip_window=False, border_retry_window=None):
    """Extract N dots in one image, each in its own window (see :func:`extract_dot`), all at once.

    The windows are processed together (one gather, one ``cv2.connectedComponents`` call over the
    stacked windows, array operations for the seeds, weights and moments); the results are those
    of :func:`extract_dots_per_window`, the one-window-at-a-time reference: the same validity,
    reasons and pixel counts, centroids equal to within floating-point rounding (the moments are
    summed in another order). Windows cut by the image border with ``clip_window=True`` go
    through the per-window path.

    Parameters
    ----------
    gray : numpy.ndarray, shape (H, W)
    predicted_uvs : array_like, shape (N, 2)
        Predicted positions in pixels; NaN rows give ``REASON_BAD_PREDICTION`` for that dot.
    window, threshold, weighting, expected_shape, clip_window, border_retry_window
        As in :func:`extract_dot`.

    Returns
    -------
    DotsResult
        ``uv`` (N, 2), ``valid`` (N,), ``reasons`` (N,), ``n_pixels`` (N,).

    Raises
    ------
    ValueError
        If ``predicted_uvs`` cannot be read as an (N, 2) array (a programming error, not data).
    """
    weighting = DEFAULT_WEIGHTING if weighting is None else weighting
    _check_config(window, weighting)
    predictions = np.asarray(predicted_uvs, dtype=float)
    if predictions.ndim != 2 or predictions.shape[1] != 2:
        predictions = predictions.reshape(-1, 2)
    count = predictions.shape[0]
    problem = _image_problem(gray, expected_shape)
    if problem is not None:
        return DotsResult(np.full((count, 2), np.nan), np.zeros(count, dtype=bool), [problem] * count,
                          np.zeros(count, dtype=int))
    retry_half = _retry_half(border_retry_window, window)
    if count == 0:
        return DotsResult(np.full((0, 2), np.nan), np.zeros(0, dtype=bool), [], np.zeros(0, dtype=int))
    half, threshold, mode = int(window) // 2, float(threshold), _WEIGHTINGS.index(weighting)
    uv, codes, n_pixels = _extract_many(gray, predictions, half, threshold, mode, clip_window)
    code_list = codes.tolist()
    if retry_half and _TOUCHES in code_list:
        again = np.flatnonzero(codes == _TOUCHES)
        uv_retry, codes_retry, n_retry = _extract_many(gray, predictions[again], retry_half, threshold, mode,
                                                       clip_window)
        better = codes_retry <= _ZERO                          # the retry found a region: keep it
        rows = again[better]
        uv[rows], codes[rows], n_pixels[rows] = uv_retry[better], codes_retry[better], n_retry[better]
        code_list = codes.tolist()
    return DotsResult(uv, codes <= _ZERO, [DOT_REASONS[code] for code in code_list], n_pixels)


def extract_dots_per_window(gray, predicted_uvs, window=DEFAULT_WINDOW, threshold=DEFAULT_THRESHOLD,
                            weighting=None, expected_shape=None, clip_window=False, border_retry_window=None):
    """Reference for :func:`extract_dots`: the N dots one window at a time (a loop over :func:`extract_dot`).

    Same parameters, results and errors as :func:`extract_dots` (centroids equal to within floating
    point rounding, ~1e-12 px: the moments are summed in another order); about 3x slower for four
    dots. Kept as the readable statement of the method and for the tests that compare the two.

    Parameters
    ----------
    gray, predicted_uvs, window, threshold, weighting, expected_shape, clip_window, border_retry_window
        As in :func:`extract_dots`.

    Returns
    -------
    DotsResult
    """
    weighting = DEFAULT_WEIGHTING if weighting is None else weighting
    _check_config(window, weighting)
    predictions = np.asarray(predicted_uvs, dtype=float)
    if predictions.ndim != 2 or predictions.shape[1] != 2:
        predictions = predictions.reshape(-1, 2)
    count = predictions.shape[0]
    uv = np.full((count, 2), np.nan)
    valid = np.zeros(count, dtype=bool)
    n_pixels = np.zeros(count, dtype=int)
    problem = _image_problem(gray, expected_shape)
    if problem is not None:
        return DotsResult(uv, valid, [problem] * count, n_pixels)
    reasons = []
    half, threshold, mode = int(window) // 2, float(threshold), _WEIGHTINGS.index(weighting)
    retry_half = _retry_half(border_retry_window, window)
    finite = np.isfinite(predictions).all(axis=1)
    for i in range(count):
        if not finite[i]:
            reasons.append(REASON_BAD_PREDICTION)
            continue
        result = _extract_with_retry(gray, predictions[i, 0], predictions[i, 1], half, threshold, mode,
                                     clip_window, retry_half)
        reasons.append(result.reason)
        if result.valid:
            uv[i] = result.uv
            valid[i] = True
            n_pixels[i] = result.n_pixels
    return DotsResult(uv, valid, reasons, n_pixels)
