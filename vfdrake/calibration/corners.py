"""Chessboard corner detection and corner-order disambiguation (OpenCV; no Drake import).

Detection: ``cv2.findChessboardCorners`` (adaptive threshold + normalization) with
``cv2.findChessboardCornersSB`` as fallback, refined by ``cv2.cornerSubPix`` with a window
sized to the squares. Small images (the thesis's 320x240, squares ~6-8 px) are upscaled for the
detection (default 2x below 640 px; at 1x the quad detector misses tilted 7 px boards), the
corners are mapped back (``x = (x_up + 0.5) / s - 0.5``) and refined in the original image with
a half-window of half a square. Corners are returned as (M, 2) arrays in the OpenCV pixel
convention (pixel centres at integers), row-major: corner ``j = r * cols + c`` corresponds to
``object_points(pattern=(cols, rows), square)[j] = (c * square, r * square, 0)``.

Corner order. A chessboard whose inner-corner counts are both even (the thesis's 8x6 = 48) is
symmetric under a 180-degree rotation about its normal, and a square board under 90 degrees, so a
detector cannot know which physical corner is number 0. The candidate orders are the board's
symmetries (:func:`candidate_orders`); each equals a fixed change of target frame
(:func:`order_transform`). This module resolves them

* with a prediction (robot poses + an initial calibration, or a nominal rig): pick the candidate
  closest to the predicted corner projection (:func:`resolve_corner_order` with ``predicted``);
* without one, by a consistent image rule (:func:`resolve_corner_order` without ``predicted``):
  in camera 1 the candidate whose first row runs most nearly left-to-right in the image (largest
  ``+u`` component of the mean row direction; mono calibration does not care which physical
  corner is first, as every view has its own target pose), and in every further camera of the
  same view the candidate whose first row points most nearly like camera 1's (``reference``),
  which keeps a roughly upright stereo pair consistent whatever the board's orientation.
  Asymmetric boards (odd x even) keep the detector's order, which OpenCV fixes by the colours;
* with robot poses but no prediction, by the invariants of AX = XB
  (:func:`resolve_orders_with_robot_poses`): for any two views the rotation angle of the target
  motion seen by the camera equals that of the robot motion, which a wrong label breaks; the
  labels are chosen to satisfy this over all view pairs (iterated conditional modes), the
  global choice keeps the detector's order for most views, and every further camera is aligned
  to camera 1 through its hand-target estimate.
"""
from __future__ import annotations

import numpy as np
import cv2

from ..geometry import invert_pose, make_pose, orthonormalize, rotvec_from_rotation
from .observations import CalibrationError, ObservationFormatError

__all__ = [
    "detect_chessboard_corners", "candidate_orders", "order_transform", "is_symmetric_pattern",
    "resolve_corner_order", "resolve_orders_with_robot_poses", "render_chessboard_image",
    "to_gray_uint8", "largest_pattern_found",
]


#: Largest cornerSubPix half-window (pixels); OpenCV's samples use 5 (an 11x11 window).
HALF_WINDOW_MAX = 5


def to_gray_uint8(image, name="image"):
    """8-bit grayscale copy of an image (H, W), (H, W, 3) BGR/RGB or (H, W, 4), uint8 or float [0, 1]."""
    image = np.asarray(image)
    if image.ndim == 3 and image.shape[2] in (3, 4):
        if image.dtype != np.uint8:
            image = np.clip(image * (255.0 if image.max() <= 1.0 else 1.0), 0, 255).astype(np.uint8)
        image = cv2.cvtColor(image[:, :, :3], cv2.COLOR_BGR2GRAY)
    elif image.ndim == 3 and image.shape[2] == 1:
        image = image[:, :, 0]
    if image.ndim != 2:
        raise ObservationFormatError(f"{name}: expected a 2-D gray or 3-channel color image, got {image.shape}")
    if image.dtype != np.uint8:
        image = np.asarray(image, dtype=float)
        if not np.all(np.isfinite(image)):
            raise ObservationFormatError(f"{name}: image contains NaN or infinite values")
        image = np.clip(image * (255.0 if image.max() <= 1.0 else 1.0), 0, 255).astype(np.uint8)
    return image


def _square_size_px(corners, pattern):
    cols, rows = pattern
    grid = corners.reshape(rows, cols, 2)
    distances = np.concatenate([np.linalg.norm(np.diff(grid, axis=1), axis=2).ravel(),
                                np.linalg.norm(np.diff(grid, axis=0), axis=2).ravel()])
    return float(np.percentile(distances, 10))


def detect_chessboard_corners(image, pattern, upscale="auto", use_sb_fallback=True, name="image"):
    """Inner chessboard corners of an image, or None if the board is not found.

    Parameters
    ----------
    image : array_like
        Gray or color image (uint8, or float in [0, 1]).
    pattern : (int, int)
        Inner corners (cols, rows) as in OpenCV's ``patternSize``.
    upscale : "auto" or int
        Upscale factor before detection; "auto" is 2 for images smaller than 640 px on their
        long side, else 1. Corners are mapped back: ``x = (x_up + 0.5) / s - 0.5``.
    use_sb_fallback : bool
        Try ``cv2.findChessboardCornersSB`` when the classic detector fails.

    Returns
    -------
    numpy.ndarray, shape (cols * rows, 2), or None
        Pixel coordinates in the OpenCV convention, detector order (see
        :func:`resolve_corner_order`).
    """
    gray = to_gray_uint8(image, name=name)
    cols, rows = (int(n) for n in pattern)
    if cols < 2 or rows < 2:
        raise CalibrationError(f"pattern: need at least 2x2 inner corners, got {cols}x{rows}")
    if upscale == "auto":
        scale = 2 if max(gray.shape) < 640 else 1
    else:
        scale = int(upscale)
        if scale < 1:
            raise CalibrationError(f"upscale: must be 'auto' or an integer >= 1, got {upscale}")
    big = cv2.resize(gray, None, fx=scale, fy=scale, interpolation=cv2.INTER_CUBIC) if scale > 1 else gray
    flags = cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE
    found, corners = cv2.findChessboardCorners(big, (cols, rows), flags=flags)
    refine = True
    if not found and use_sb_fallback:
        found, corners = cv2.findChessboardCornersSB(
            big, (cols, rows), flags=cv2.CALIB_CB_NORMALIZE_IMAGE | cv2.CALIB_CB_EXHAUSTIVE | cv2.CALIB_CB_ACCURACY)
        refine = False  # the SB detector is already sub-pixel accurate
    if not found or corners is None:
        return None
    corners = np.asarray(corners, dtype=float).reshape(-1, 2)
    if len(corners) != cols * rows:
        return None
    if scale > 1:
        corners = (corners + 0.5) / scale - 0.5
    if refine:
        # Refine in the original image: a window of half the (foreshortened) square size
        # measured best on rendered 320x240 boards (~0.05 px RMS).
        square = _square_size_px(corners, (cols, rows))
        half_window = int(np.clip(np.floor(0.5 * square), 2, HALF_WINDOW_MAX))
        criteria = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 100, 1e-5)
        corners = cv2.cornerSubPix(gray, corners.astype(np.float32).reshape(-1, 1, 2),
                                   (half_window, half_window), (-1, -1), criteria).reshape(-1, 2)
    return corners.astype(float)


def largest_pattern_found(image, pattern, upscale="auto", name="image", max_extra=4):
    """The largest chessboard grid the image holds that contains ``pattern``, or None.

    ``cv2.findChessboardCorners`` also "finds" a sub-grid: ``--pattern 8x6`` on a 9x6 board is
    found in most views, but which 8 of the 9 columns it takes differs between views, so the
    corners do not match the target's points consistently (fx came out 2.5 % off on OpenCV's
    sample photographs, with no other sign). This tries one more column, then one more row
    (the classic detector only, so a miss costs ~0.1 s on 640x480), growing while either is found.

    Parameters
    ----------
    image : array_like
        An image in which ``pattern`` was found.
    pattern : (int, int)
        Inner corners (cols, rows) asked for.
    max_extra : int
        Bounds the growth to ``2 * max_extra`` steps.

    Returns
    -------
    (int, int) or None
        A found grid larger than ``pattern`` (cols', rows' >= cols, rows), None if neither
        (cols + 1, rows) nor (cols, rows + 1) is found.
    """
    cols, rows = (int(n) for n in pattern)
    best = None
    for _ in range(2 * max_extra):
        for candidate in ((cols + 1, rows), (cols, rows + 1)):
            if detect_chessboard_corners(image, candidate, upscale=upscale, use_sb_fallback=False,
                                         name=name) is not None:
                best = cols, rows = candidate
                break
        else:
            break
    return best


# ------------------------------------------------------------------------------ corner order
def is_symmetric_pattern(pattern):
    """True if the board looks the same after a rotation (both counts even, or square)."""
    cols, rows = pattern
    return (cols % 2 == 0 and rows % 2 == 0) or cols == rows


def candidate_orders(pattern):
    """Index permutations of the board's symmetries; ``corners[perm]`` relabels a view.

    Always the identity and the 180-degree rotation (reversal); for square boards also the
    90- and 270-degree rotations.
    """
    cols, rows = pattern
    M = cols * rows
    orders = [np.arange(M), np.arange(M)[::-1].copy()]
    if cols == rows:
        grid = np.arange(M).reshape(rows, cols)
        orders += [np.rot90(grid, 1).ravel().copy(), np.rot90(grid, 3).ravel().copy()]
    return orders


def order_transform(object_points, perm):
    """Target-frame change ``X_TT'`` (4, 4) of a relabelling: ``object_points[perm] = X_TT' object_points``.

    If a view's corners are relabelled by ``perm`` the target frame of that view becomes T' with
    ``X_CT' = X_CT X_TT'``.
    """
    P = np.asarray(object_points, dtype=float)
    Q = P[perm]
    P_mean, Q_mean = P.mean(axis=0), Q.mean(axis=0)
    U, _, Vt = np.linalg.svd((Q - Q_mean).T @ (P - P_mean))
    R = orthonormalize(U @ Vt)
    return make_pose(R, Q_mean - R @ P_mean)


def _row_direction(corners, pattern):
    cols, rows = pattern
    grid = corners.reshape(rows, cols, 2)
    return (grid[:, -1] - grid[:, 0]).mean(axis=0)


def resolve_corner_order(corners, pattern, predicted=None, reference=None):
    """Choose the order of one view's corners among the board's symmetries.

    Parameters
    ----------
    corners : array_like, shape (M, 2)
        Detected corners (pixels).
    pattern : (int, int)
    predicted : array_like, shape (M, 2), optional
        Predicted projection of ``object_points`` (row-major) in this view, e.g. from robot
        poses and an initial calibration. NaN rows are ignored.
    reference : array_like, shape (M, 2), optional
        The same view's corners, already ordered, in another camera of a roughly upright rig
        (e.g. camera 1 of a stereo pair): the candidate whose first row points most nearly in the
        reference's first-row direction is chosen. Ignored when ``predicted`` is given.

    Without ``predicted`` and ``reference`` the image rule applies: the candidate whose first row
    runs most nearly left-to-right (largest +u component of the mean row direction).

    Returns
    -------
    corners : numpy.ndarray, shape (M, 2)
        Reordered to match ``object_points``.
    index : int
        Index of the chosen candidate in :func:`candidate_orders` (0 = detector order kept).
    """
    corners = np.asarray(corners, dtype=float)
    cols, rows = pattern
    if corners.shape != (cols * rows, 2):
        raise ObservationFormatError(f"corners: expected shape ({cols * rows}, 2), got {corners.shape}")
    orders = candidate_orders(pattern)
    if predicted is not None:
        predicted = np.asarray(predicted, dtype=float)
        if predicted.shape != corners.shape:
            raise ObservationFormatError(f"predicted: expected shape {corners.shape}, got {predicted.shape}")
        scores = [np.nanmean(np.linalg.norm(corners[perm] - predicted, axis=1)) for perm in orders]
        index = int(np.nanargmin(scores))
    else:
        if reference is not None:
            reference = np.asarray(reference, dtype=float)
            if reference.shape != corners.shape:
                raise ObservationFormatError(f"reference: expected shape {corners.shape}, got {reference.shape}")
            target = _row_direction(reference, pattern)
        else:
            target = np.array([1.0, 1e-3])  # left-to-right; the tiny v term breaks a vertical tie
        target = target / np.linalg.norm(target)
        scores = []
        for perm in orders:
            direction = _row_direction(corners[perm], pattern)
            norm = np.linalg.norm(direction)
            scores.append(direction @ target / norm if norm > 0 else -np.inf)
        index = int(np.argmax(scores))
    return corners[orders[index]], index


def _rotation_angle(R):
    return float(np.linalg.norm(rotvec_from_rotation(R)))


def resolve_orders_with_robot_poses(image_points, object_points, pattern, X_robot, image_size=None,
                                    camera_names=None, max_sweeps=10):
    """Consistent corner labels for every view of every camera from the robot motion (no prediction).

    Parameters
    ----------
    image_points : array_like, shape (C, N, M, 2)
        Detected corners (NaN for missing views); all corners of a view present or none.
    object_points : array_like, shape (M, 3)
    pattern : (int, int)
    X_robot : array_like, shape (N, 4, 4)
        ``A_i`` of the projection chain (``X_BG`` eye-to-hand, ``X_BG^-1`` eye-in-hand).

    Returns
    -------
    image_points : numpy.ndarray, shape (C, N, M, 2)
        Relabelled copy.
    choice : numpy.ndarray of int, shape (C, N)
        Candidate index applied per view (-1 where the view is missing).

    Notes
    -----
    For views i, j of camera k the angle of ``X_CT_j^-1 X_CT_i`` equals the angle of
    ``A_j^-1 A_i`` (eq. 2.5 is a similarity). Each view's candidate labels change ``X_CT_i`` to
    ``X_CT_i X_TT'_c`` (:func:`order_transform`); the candidates are chosen to minimize the sum of
    the angle mismatches over all pairs. Zhang's K does not depend on the labels, so it is computed
    once per camera.
    """
    from .hand_target import hand_target_calibration
    from .zhang import zhang_calibrate

    image_points = np.array(image_points, dtype=float)
    object_points = np.asarray(object_points, dtype=float)
    X_robot = np.asarray(X_robot, dtype=float)
    C, N = image_points.shape[:2]
    orders = candidate_orders(pattern)
    transforms = [order_transform(object_points, perm) for perm in orders]
    choice = np.full((C, N), -1)
    X_ST_per_camera = []
    for k in range(C):
        name = camera_names[k] if camera_names else f"cam{k + 1}"
        zhang = zhang_calibrate(object_points, image_points[k], image_size=image_size, camera_name=name)
        views = [i for i in zhang.views]
        n = len(views)
        candidates = np.array([[zhang.X_CT[i] @ F for F in transforms] for i in views])  # (n, c, 4, 4)
        robot_angles = np.array([[_rotation_angle(invert_pose(X_robot[j])[:3, :3] @ X_robot[i][:3, :3])
                                  for j in views] for i in views])
        n_c = len(orders)
        # cost[a, b, ca, cb]: mismatch of the pair (views[a] with candidate ca, views[b] with cb).
        cost = np.zeros((n, n, n_c, n_c))
        for a in range(n):
            for b in range(n):
                if a == b:
                    continue
                for ca in range(n_c):
                    for cb in range(n_c):
                        R = candidates[b, cb][:3, :3].T @ candidates[a, ca][:3, :3]
                        cost[a, b, ca, cb] = abs(_rotation_angle(R) - robot_angles[a, b])
        labels = np.zeros(n, dtype=int)
        labels = np.array([int(np.argmin(cost[a, 0, :, 0])) if a else 0 for a in range(n)])
        for _ in range(max_sweeps):
            changed = False
            for a in range(n):
                totals = [sum(cost[a, b, ca, labels[b]] for b in range(n) if b != a) for ca in range(n_c)]
                best = int(np.argmin(totals))
                if best != labels[a]:
                    labels[a] = best
                    changed = True
            if not changed:
                break
        # A global change of all labels by the same symmetry is also consistent; keep the
        # detector's order for most views (composition of symmetries: compare relabelled perms).
        def compose(first, second):
            perm = orders[first][orders[second]]
            return next(c for c, p in enumerate(orders) if np.array_equal(p, perm))
        best_global, best_kept = 0, -1
        for g in range(n_c):
            kept = sum(compose(labels[a], g) == 0 for a in range(n))
            if kept > best_kept:
                best_global, best_kept = g, kept
        labels = np.array([compose(labels[a], best_global) for a in range(n)])
        for a, i in enumerate(views):
            choice[k, i] = labels[a]
            image_points[k, i] = image_points[k, i][orders[labels[a]]]
        if C > 1:
            X_CT = np.full((N, 4, 4), np.nan)
            for a, i in enumerate(views):
                X_CT[i] = zhang.X_CT[i] @ transforms[labels[a]]
            X_ST_per_camera.append(hand_target_calibration(X_CT, X_robot, name=f"X_BG ({name})")[0])
    # Align every further camera with camera 1: relabelling all views of camera k by candidate c
    # turns its hand-target estimate X_ST into X_ST X_TT'_c.
    for k in range(1, C):
        errors = [_rotation_angle((X_ST_per_camera[k] @ F)[:3, :3].T @ X_ST_per_camera[0][:3, :3])
                  for F in transforms]
        c = int(np.argmin(errors))
        if c != 0:
            for i in range(N):
                if choice[k, i] >= 0:
                    image_points[k, i] = image_points[k, i][orders[c]]
                    perm = orders[choice[k, i]][orders[c]]
                    choice[k, i] = next(m for m, p in enumerate(orders) if np.array_equal(p, perm))
    return image_points, choice


# ------------------------------------------------------------------------------ synthetic images
def render_chessboard_image(K, X_CT, pattern, square, image_size, dark=0.1, light=0.9, background=0.5,
                            margin_squares=1.0, supersampling=4, noise_std=0.0, rng=None):
    """Render a chessboard seen by a pinhole camera, anti-aliased (for tests and demos).

    The board has ``(cols + 1) x (rows + 1)`` squares; the inner corner ``(c, r)`` sits at
    ``(c * square, r * square, 0)`` in the target frame T, as :func:`object_points`-style arrays
    expect, with a white border of ``margin_squares`` squares. Each pixel averages
    ``supersampling^2`` samples (OpenCV convention: pixel (u, v) covers [u - 0.5, u + 0.5]).

    Parameters
    ----------
    K : array_like, shape (3, 3)
    X_CT : array_like, shape (4, 4)
        Target pose in the camera.
    pattern : (int, int)
    square : float
        Square size, metres.
    image_size : (int, int)
        (width, height).
    noise_std : float
        Gaussian intensity noise (fraction of full scale).

    Returns
    -------
    numpy.ndarray, shape (height, width), uint8
    """
    cols, rows = pattern
    w, h = image_size
    X_CT = np.asarray(X_CT, dtype=float)
    H = np.asarray(K, dtype=float) @ np.column_stack([X_CT[:3, 0], X_CT[:3, 1], X_CT[:3, 3]])
    H_inverse = np.linalg.inv(H)
    offsets = (np.arange(supersampling) + 0.5) / supersampling - 0.5
    image = np.empty((h, w))
    block = max(1, 200000 // max(1, w * supersampling ** 2))
    for row0 in range(0, h, block):
        row1 = min(h, row0 + block)
        u = np.arange(w)[None, :, None, None] + offsets[None, None, None, :]
        v = np.arange(row0, row1)[:, None, None, None] + offsets[None, None, :, None]
        u, v = np.broadcast_arrays(u, v)
        q = [H_inverse[r, 0] * u + H_inverse[r, 1] * v + H_inverse[r, 2] for r in range(3)]
        with np.errstate(divide="ignore", invalid="ignore"):
            X = q[0] / q[2]
            Y = q[1] / q[2]
        a = np.floor(X / square)
        b = np.floor(Y / square)
        inside_squares = (a >= -1) & (a <= cols - 1) & (b >= -1) & (b <= rows - 1)
        inside_board = ((X >= -(1 + margin_squares) * square) & (X <= (cols + margin_squares) * square)
                        & (Y >= -(1 + margin_squares) * square) & (Y <= (rows + margin_squares) * square))
        value = np.full(X.shape, background)
        value[inside_board] = light
        value[inside_squares & (((a + b) % 2) == 0)] = dark
        value[~np.isfinite(X) | ~np.isfinite(Y) | (q[2] <= 0)] = background
        image[row0:row1] = value.mean(axis=(2, 3))
    if noise_std > 0:
        rng = np.random.default_rng() if rng is None else rng
        image = image + noise_std * rng.standard_normal(image.shape)
    return np.clip(np.round(image * 255.0), 0, 255).astype(np.uint8)
