"""Pinhole camera model (thesis Appendix A, eq. A.1) on plain numpy arrays.

Pixel convention: OpenCV's, pixel centres at integer coordinates. Drake's renderer
puts pixel centres at i + 0.5, so a Drake ``CameraInfo`` with principal point
(cx, cy) is an OpenCV/vfdrake principal point (cx - 0.5, cy - 0.5); see
:func:`K_from_drake_intrinsics`.

Camera frame C: +z along the optical axis, +x right, +y down in the image (Drake and
OpenCV agree). ``X_WC`` is the camera pose in the world (or robot base) frame.
"""
from __future__ import annotations

import numpy as np

from .geometry import invert_pose

__all__ = [
    "make_K", "K_parameters", "K_from_drake_intrinsics", "drake_intrinsics_from_K",
    "project_points", "normalize_pixels", "distort_normalized", "undistort_normalized",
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


def distort_normalized(xn, dist=None):
    """Apply radial distortion (k1, k2) to normalized coordinates xn (N, 2)."""
    xn = np.asarray(xn, dtype=float)
    if dist is None or len(dist) == 0:
        return xn
    k1 = float(dist[0])
    k2 = float(dist[1]) if len(dist) > 1 else 0.0
    r2 = np.sum(xn ** 2, axis=-1, keepdims=True)
    return xn * (1.0 + k1 * r2 + k2 * r2 ** 2)


def undistort_normalized(xd, dist=None, iterations=20):
    """Invert :func:`distort_normalized` by fixed-point iteration; xd (N, 2)."""
    xd = np.asarray(xd, dtype=float)
    if dist is None or len(dist) == 0:
        return xd
    x = xd.copy()
    for _ in range(iterations):
        r2 = np.sum(x ** 2, axis=-1, keepdims=True)
        x = xd / (1.0 + dist[0] * r2 + (dist[1] if len(dist) > 1 else 0.0) * r2 ** 2)
    return x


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
        Radial distortion (k1, k2).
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


def normalize_pixels(K, uv, dist=None):
    """Normalized image coordinates K^-1 [u v 1]^T (thesis, before eq. 2.10); uv (N, 2) -> (N, 2)."""
    K = np.asarray(K, dtype=float)
    uv = np.atleast_2d(np.asarray(uv, dtype=float))
    y = (uv[:, 1] - K[1, 2]) / K[1, 1]
    x = (uv[:, 0] - K[0, 2] - K[0, 1] * y) / K[0, 0]
    return undistort_normalized(np.stack([x, y], axis=1), dist)
