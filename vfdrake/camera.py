"""Pinhole camera model with lens distortion (thesis Appendix A, eq. A.1) on plain numpy arrays.

Lens distortion is OpenCV's five-coefficient model [k1, k2, p1, p2, k3] (radial k1, k2, k3 and
tangential p1, p2; :func:`distort_normalized`); fewer coefficients mean the rest are 0, so the
thesis's radial [k1, k2] is a prefix. "Ideal" pixels are those of the pinhole K without
distortion, "raw" pixels those of the lens's image (:func:`distort_pixels`, :func:`undistort_pixels`).

Pixel convention: OpenCV's, pixel centres at integer coordinates. Drake's renderer
puts pixel centres at i + 0.5, so a Drake ``CameraInfo`` with principal point
(cx, cy) is an OpenCV/vfdrake principal point (cx - 0.5, cy - 0.5); see
:func:`K_from_drake_intrinsics`.

Camera frame C: +z along the optical axis, +x right, +y down in the image (Drake and
OpenCV agree). ``X_WC`` is the camera pose in the world (or robot base) frame.
"""
from __future__ import annotations

import cv2
import numpy as np

from .geometry import invert_pose

__all__ = [
    "make_K", "K_parameters", "K_from_drake_intrinsics", "drake_intrinsics_from_K",
    "project_points", "project_pinhole", "normalize_pixels", "distortion_coefficients", "has_distortion", "distort_normalized",
    "undistort_normalized", "distort_pixels", "undistort_pixels", "distortion_max_displacement_px",
]


def make_K(alpha, beta, u0, v0, gamma=0.0):
    """Intrinsic matrix K (3, 3) with focal lengths alpha, beta (px), skew gamma, principal point."""
    return np.array([[alpha, gamma, u0], [0.0, beta, v0], [0.0, 0.0, 1.0]])


def K_parameters(K):
    """(alpha, beta, gamma, u0, v0) of an intrinsic matrix K (3, 3)."""
    K = np.asarray(K, dtype=float) / K[2, 2]
    return float(K[0, 0]), float(K[1, 1]), float(K[0, 1]), float(K[0, 2]), float(K[1, 2])


def K_from_drake_intrinsics(fx, fy, cx, cy):
    """OpenCV-convention K (3, 3) for Drake ``CameraInfo(width, height, fx, fy, cx, cy)``."""
    return make_K(fx, fy, cx - 0.5, cy - 0.5)


def drake_intrinsics_from_K(K):
    """(fx, fy, cx, cy) for Drake's ``CameraInfo`` from an OpenCV-convention K without skew."""
    alpha, beta, gamma, u0, v0 = K_parameters(K)
    if abs(gamma) > 1e-9:
        raise ValueError("Drake's CameraInfo has no skew parameter; gamma must be 0")
    return alpha, beta, u0 + 0.5, v0 + 0.5


def distortion_coefficients(dist=None):
    """OpenCV's five coefficients [k1, k2, p1, p2, k3] of ``dist`` (fewer given: the rest 0).

    Parameters
    ----------
    dist : sequence of float or None
        [k1, k2, p1, p2, k3] or a prefix of it ([k1, k2] is the radial model of thesis App. A);
        None or empty: an ideal pinhole.

    Returns
    -------
    numpy.ndarray, shape (5,)

    Raises
    ------
    ValueError
        More than 5 coefficients (OpenCV's rational and thin-prism terms are not modelled) or a
        non-finite one.
    """
    d = np.zeros(5)
    if dist is None:
        return d
    values = np.asarray(dist, dtype=float).ravel()
    if values.size > 5:
        raise ValueError(f"distortion: at most 5 coefficients [k1, k2, p1, p2, k3], got {values.size}")
    if not np.all(np.isfinite(values)):
        raise ValueError(f"distortion: coefficients must be finite, got {values.tolist()}")
    d[:values.size] = values
    return d


def has_distortion(dist=None):
    """True if ``dist`` has a non-zero coefficient (False for None, [] or all zeros)."""
    return dist is not None and bool(np.any(distortion_coefficients(dist) != 0.0))


def distort_normalized(xn, dist=None):
    """Apply lens distortion to normalized image coordinates (OpenCV's 5-coefficient model).

    With ``r^2 = x^2 + y^2`` and ``dist = [k1, k2, p1, p2, k3]`` (thesis Appendix A extended by the
    tangential terms of Brown's model, as ``cv2.projectPoints``)::

        x_d = x (1 + k1 r^2 + k2 r^4 + k3 r^6) + 2 p1 x y + p2 (r^2 + 2 x^2)
        y_d = y (1 + k1 r^2 + k2 r^4 + k3 r^6) + p1 (r^2 + 2 y^2) + 2 p2 x y

    Parameters
    ----------
    xn : array_like, shape (N, 2)
        Ideal (pinhole) normalized coordinates x = X/Z, y = Y/Z.
    dist : sequence of float, optional
        [k1, k2, p1, p2, k3] or a prefix (the rest 0); None or empty: no distortion.

    Returns
    -------
    numpy.ndarray, shape (N, 2)
        Distorted normalized coordinates (``xn`` itself when there is no distortion).
    """
    xn = np.asarray(xn, dtype=float)
    if dist is None or len(dist) == 0:
        return xn
    k1, k2, p1, p2, k3 = distortion_coefficients(dist)
    x, y = xn[..., 0], xn[..., 1]
    r2 = x * x + y * y
    radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
    xy = x * y
    return np.stack([x * radial + 2.0 * p1 * xy + p2 * (r2 + 2.0 * x * x),
                     y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * xy], axis=-1)


def undistort_normalized(xd, dist=None, iterations=20):
    """Invert :func:`distort_normalized` by fixed-point iteration: ``cv2.undistortPoints`` on
    normalized coordinates (identity camera matrix; OpenCV's own iteration).

    Iterates ``x <- (x_d - tangential(x)) / radial(x)`` from ``x = x_d``; 20 iterations reach
    1e-12 for the distortions of real lenses inside their image (|k1| <= 0.5 at r <= 0.5). (OpenCV's
    C++ loop costs about a twentieth of the same iteration in numpy on the few points of a control
    sample; the round trip with :func:`distort_normalized` is tested.)

    Parameters
    ----------
    xd : array_like, shape (..., 2)
        Distorted normalized coordinates (NaN rows stay NaN).
    dist : sequence of float, optional
        [k1, k2, p1, p2, k3] or a prefix; None or empty: no distortion.
    iterations : int

    Returns
    -------
    numpy.ndarray, shape (..., 2)
        Ideal (pinhole) normalized coordinates.
    """
    xd = np.asarray(xd, dtype=float)
    if dist is None or len(dist) == 0:
        return xd
    if xd.size == 0:
        return xd.copy()
    points = np.ascontiguousarray(xd.reshape(-1, 1, 2))
    x = cv2.undistortPoints(points, _IDENTITY, distortion_coefficients(dist), R=_IDENTITY, P=_IDENTITY,
                            criteria=(cv2.TERM_CRITERIA_COUNT, int(iterations), 0.0))
    return x.reshape(xd.shape)


_IDENTITY = np.eye(3)


def distort_pixels(K, dist, uv):
    """Where an ideal-pinhole pixel appears in the lens's (distorted) image: pixels in, pixels out.

    ``uv_d = K d(K^-1 uv)`` with ``d`` of :func:`distort_normalized` (thesis eq. A.1 with the lens
    model; skew honoured).

    Parameters
    ----------
    K : array_like, shape (3, 3)
        Intrinsics, OpenCV pixel convention.
    dist : sequence of float or None
        [k1, k2, p1, p2, k3] or a prefix; None or empty: the identity.
    uv : array_like, shape (N, 2)
        Ideal-pinhole pixels (NaN rows stay NaN).

    Returns
    -------
    numpy.ndarray, shape (N, 2)
        Distorted (raw image) pixels.
    """
    K = np.asarray(K, dtype=float)
    uv = np.atleast_2d(np.asarray(uv, dtype=float))
    if not has_distortion(dist):
        return uv.copy()
    xd = distort_normalized(normalize_pixels(K, uv), dist)
    return xd @ K[:2, :2].T + K[:2, 2]


def undistort_pixels(K, dist, uv, iterations=20):
    """The ideal-pinhole pixel of a raw (distorted) image pixel: pixels in, pixels out.

    ``uv = K d^-1(K^-1 uv_d)`` (:func:`undistort_normalized`); the inverse of :func:`distort_pixels`,
    as ``cv2.undistortPoints(uv_d, K, dist, P=K)``.

    Parameters
    ----------
    K : array_like, shape (3, 3)
    dist : sequence of float or None
    uv : array_like, shape (N, 2)
        Raw image pixels (NaN rows stay NaN).
    iterations : int

    Returns
    -------
    numpy.ndarray, shape (N, 2)
        Ideal-pinhole pixels.
    """
    K = np.asarray(K, dtype=float)
    uv = np.atleast_2d(np.asarray(uv, dtype=float))
    if not has_distortion(dist):
        return uv.copy()
    xn = undistort_normalized(normalize_pixels(K, uv), dist, iterations)
    return xn @ K[:2, :2].T + K[:2, 2]


def distortion_max_displacement_px(K, dist, image_size, step_px=1.0):
    """Largest displacement of the lens distortion over the image, pixels.

    ``max |distort_pixels(uv) - uv|`` over the ideal pixels of the image (a grid of ``step_px``
    including the border, where the largest values are); 0 for an ideal pinhole.

    Parameters
    ----------
    K : array_like, shape (3, 3)
    dist : sequence of float or None
    image_size : (int, int)
        (width, height), pixels.
    step_px : float
        Grid spacing, pixels.

    Returns
    -------
    float
    """
    if not has_distortion(dist):
        return 0.0
    width, height = int(image_size[0]), int(image_size[1])
    u = np.unique(np.append(np.arange(0.0, width - 1, step_px), width - 1.0))
    v = np.unique(np.append(np.arange(0.0, height - 1, step_px), height - 1.0))
    uv = np.stack(np.meshgrid(u, v), axis=-1).reshape(-1, 2)
    return float(np.max(np.linalg.norm(distort_pixels(K, dist, uv) - uv, axis=1)))


def project_points(K, X_WC, p_WQ, dist=None, return_depth=False):
    """Project world points into the image (thesis eq. A.1 / 2.8).

    Parameters
    ----------
    K : array_like, shape (3, 3)
        Intrinsics, OpenCV pixel convention.
    X_WC : array_like, shape (4, 4)
        Camera pose in the world frame.
    p_WQ : array_like, shape (N, 3)
        Points in the world frame, metres.
    dist : sequence of float, optional
        Lens distortion [k1, k2, p1, p2, k3] or a prefix of it (:func:`distort_normalized`);
        None or empty: an ideal pinhole.
    return_depth : bool
        Also return the depth Z (m) of each point in the camera frame.

    Returns
    -------
    uv : numpy.ndarray, shape (N, 2)
        Pixel coordinates. Points behind the camera get NaN.
    Z : numpy.ndarray, shape (N,), only if ``return_depth``.
    """
    K = np.asarray(K, dtype=float)
    X_CW = invert_pose(np.asarray(X_WC, dtype=float))
    p_WQ = np.atleast_2d(np.asarray(p_WQ, dtype=float))
    p_CQ = p_WQ @ X_CW[:3, :3].T + X_CW[:3, 3]
    Z = p_CQ[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        xn = p_CQ[:, :2] / Z[:, None]
    xn = distort_normalized(xn, dist)
    uv = xn @ K[:2, :2].T + K[:2, 2]
    uv[Z <= 0] = np.nan
    if return_depth:
        return uv, Z
    return uv


def project_pinhole(K, X_CW, p_W):
    """Pinhole images (N, 2) px of world points p_W (N, 3) with the camera's INVERTED pose
    ``X_CW`` (4, 4) precomputed (no distortion; NaN behind the camera): the hot-path form of
    :func:`project_points` for cameras whose pose does not change (the controller's calibration)."""
    p_C = p_W @ X_CW[:3, :3].T + X_CW[:3, 3]
    Z = p_C[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        xn = p_C[:, :2] / Z[:, None]
    uv = xn @ K[:2, :2].T + K[:2, 2]
    uv[Z <= 0] = np.nan
    return uv


def normalize_pixels(K, uv, dist=None):
    """Normalized image coordinates K^-1 [u v 1]^T (thesis, before eq. 2.10); uv (N, 2) -> (N, 2).

    With ``dist`` ([k1, k2, p1, p2, k3] or a prefix) the pixels are raw (distorted) image pixels
    and the result is undistorted (:func:`undistort_normalized`).
    """
    K = np.asarray(K, dtype=float)
    uv = np.atleast_2d(np.asarray(uv, dtype=float))
    y = (uv[:, 1] - K[1, 2]) / K[1, 1]
    x = (uv[:, 0] - K[0, 2] - K[0, 1] * y) / K[0, 0]
    return undistort_normalized(np.stack([x, y], axis=1), dist)
