"""Stereo triangulation of image points (depths Z for the image Jacobian, and metrics).

Linear (DLT) triangulation with ``cv2.triangulatePoints`` on undistorted normalised image
coordinates (projection matrices ``[R | t]`` of ``X_CW``, which keeps the linear system well
conditioned), optionally refined per point by Gauss-Newton on the pixel reprojection error of
both cameras. The refinement is hand-written because it is a batch of independent 3-parameter
problems (vectorised over all points; the Jacobian by central differences through
:func:`vfdrake.camera.project_points`, so the whole lens model [k1, k2, p1, p2, k3] is honoured).
"""
from __future__ import annotations

from typing import NamedTuple

import cv2
import numpy as np

from ..camera import normalize_pixels, project_pinhole, project_points
from ..geometry import check_pose, invert_pose

__all__ = ["Triangulation", "StereoTriangulator", "triangulate_points", "triangulate_on_plane",
           "triangulate_with_plane_prior"]


class Triangulation(NamedTuple):
    """Triangulated points.

    Attributes
    ----------
    p_W : numpy.ndarray, shape (N, 3)
        Points in the world frame, metres (NaN where not valid).
    reprojection_error_px : numpy.ndarray, shape (N, 2)
        Distance between the reprojection and the measurement in camera 1 and camera 2, pixels.
    depth : numpy.ndarray, shape (N, 2)
        Depth Z (m) of each point in camera 1 and camera 2.
    valid : numpy.ndarray of bool, shape (N,)
        Finite measurements in both cameras and positive depth in both.
    """

    p_W: np.ndarray
    reprojection_error_px: np.ndarray
    depth: np.ndarray
    valid: np.ndarray


def _views(K1, X_WC1, uv1, K2, X_WC2, uv2):
    """Per camera: (R_CW (3, 3), t_CW (3,), normalized image points (N, 2), f_x) of the stereo pair."""
    views = []
    for K, X_WC, uv in ((K1, X_WC1, uv1), (K2, X_WC2, uv2)):
        X_CW = invert_pose(np.asarray(X_WC, float))
        views.append((X_CW[:3, :3], X_CW[:3, 3], normalize_pixels(K, uv), float(np.asarray(K)[0, 0])))
    return views


def _depths(X_WC, p_W):
    X_CW = invert_pose(X_WC)
    return p_W @ X_CW[2, :3] + X_CW[2, 3]


def _linear_triangulation(P1, P2, uv1, uv2, normalize1, normalize2):
    """The linear (DLT) step shared by :func:`triangulate_points` and :class:`StereoTriangulator`:
    ``cv2.triangulatePoints`` on the normalised image points of the rows finite in both cameras.

    Returns (uv1 (N, 2), uv2 (N, 2), finite (N,) bool, p_W (N, 3) with NaN in the other rows).
    """
    uv1 = np.atleast_2d(np.asarray(uv1, dtype=float))
    uv2 = np.atleast_2d(np.asarray(uv2, dtype=float))
    if uv1.shape != uv2.shape or uv1.shape[-1] != 2:
        raise ValueError(f"uv1 and uv2 must both have shape (N, 2), got {uv1.shape} and {uv2.shape}")
    finite = np.isfinite(uv1).all(axis=1) & np.isfinite(uv2).all(axis=1)
    p_W = np.full((uv1.shape[0], 3), np.nan)
    if finite.any():
        x1, x2 = normalize1(uv1[finite]), normalize2(uv2[finite])
        homogeneous = cv2.triangulatePoints(P1, P2, x1.T.copy(), x2.T.copy())
        with np.errstate(divide="ignore", invalid="ignore"):
            p_W[finite] = (homogeneous[:3] / homogeneous[3]).T
    return uv1, uv2, finite, p_W


def triangulate_points(K1, X_WC1, uv1, K2, X_WC2, uv2, dist1=None, dist2=None, refine=False,
                       iterations=5):
    """Triangulate N stereo correspondences.

    Parameters
    ----------
    K1, K2 : array_like, shape (3, 3)
        Intrinsics of camera 1 and 2 (OpenCV pixel convention).
    X_WC1, X_WC2 : array_like, shape (4, 4)
        Camera poses in the world (robot base) frame.
    uv1, uv2 : array_like, shape (N, 2)
        Corresponding image points, pixels; NaN rows give invalid points.
    dist1, dist2 : sequence of float, optional
        Lens distortion [k1, k2, p1, p2, k3] (or a prefix; None: an ideal pinhole) of each camera;
        the image points are raw (distorted) pixels, undistorted with the whole vector.
    refine : bool
        Gauss-Newton refinement of the pixel reprojection error in both images.
    iterations : int
        Gauss-Newton iterations when refining.

    Returns
    -------
    Triangulation

    Raises
    ------
    ValueError
        On a non-rigid pose or mismatched point arrays (configuration errors).
    """
    X_WC1 = check_pose(X_WC1, "X_WC1")
    X_WC2 = check_pose(X_WC2, "X_WC2")
    uv1, uv2, finite, p_W = _linear_triangulation(
        invert_pose(X_WC1)[:3], invert_pose(X_WC2)[:3], uv1, uv2,
        lambda uv: normalize_pixels(K1, uv, dist1), lambda uv: normalize_pixels(K2, uv, dist2))
    count = uv1.shape[0]
    if refine and finite.any():
        p = p_W[finite]
        measured = np.concatenate([uv1[finite], uv2[finite]], axis=1)          # (n, 4)

        def residual(points):
            return np.concatenate([project_points(K1, X_WC1, points, dist1),
                                   project_points(K2, X_WC2, points, dist2)], axis=1) - measured

        for _ in range(int(iterations)):
            r = residual(p)
            step = 1e-6 * np.maximum(1.0, np.abs(p))
            J = np.empty(r.shape + (3,))
            for axis in range(3):
                delta = np.zeros_like(p)
                delta[:, axis] = step[:, axis]
                J[:, :, axis] = (residual(p + delta) - residual(p - delta)) / (2 * step[:, axis:axis + 1])
            ok = np.isfinite(r).all(axis=1) & np.isfinite(J).all(axis=(1, 2))
            if not ok.any():
                break
            JtJ = np.einsum("nki,nkj->nij", J[ok], J[ok])
            Jtr = np.einsum("nki,nk->ni", J[ok], r[ok])
            try:
                p[ok] -= np.linalg.solve(JtJ, Jtr[..., None])[..., 0]
            except np.linalg.LinAlgError:
                break
        p_W[finite] = p
    depth = np.column_stack([_depths(X_WC1, p_W), _depths(X_WC2, p_W)])
    with np.errstate(invalid="ignore"):
        valid = finite & np.isfinite(p_W).all(axis=1) & (depth > 0).all(axis=1)
    p_W[~valid] = np.nan
    error = np.full((count, 2), np.nan)
    if valid.any():
        error[valid, 0] = np.linalg.norm(project_points(K1, X_WC1, p_W[valid], dist1) - uv1[valid], axis=1)
        error[valid, 1] = np.linalg.norm(project_points(K2, X_WC2, p_W[valid], dist2) - uv2[valid], axis=1)
    return Triangulation(p_W, error, depth, valid)


class StereoTriangulator:
    """:func:`triangulate_points` of one fixed, distortion-free stereo rig, for the control loop.

    The poses are checked and inverted once at construction (a calibration does not change
    between control samples); :meth:`triangulate` then runs the same linear triangulation and
    reprojection as :func:`triangulate_points` (``refine=False``, no lens model), with identical
    arithmetic, on the points of any number of stereo pairs at once (one ``cv2.triangulatePoints``
    call: its points are independent).

    Parameters
    ----------
    K1, K2 : array_like, shape (3, 3)
        Intrinsics (OpenCV pixel convention).
    X_WC1, X_WC2 : array_like, shape (4, 4)
        Camera poses in the world (robot base) frame.

    Raises
    ------
    ValueError
        On a non-rigid pose.
    """

    def __init__(self, K1, X_WC1, K2, X_WC2):
        self.K1, self.K2 = np.asarray(K1, dtype=float), np.asarray(K2, dtype=float)
        self.X_WC1, self.X_WC2 = check_pose(X_WC1, "X_WC1").copy(), check_pose(X_WC2, "X_WC2").copy()
        self._X_CW = (invert_pose(self.X_WC1), invert_pose(self.X_WC2))
        self._P = tuple(X_CW[:3].copy() for X_CW in self._X_CW)

    def _project(self, camera, p_W):
        """:func:`vfdrake.camera.project_points` without distortion, with the inverted pose."""
        return project_pinhole((self.K1, self.K2)[camera], self._X_CW[camera], p_W)

    def triangulate(self, uv1, uv2, reprojection=True):
        """Triangulate N stereo correspondences (as :func:`triangulate_points` without refinement).

        Parameters
        ----------
        uv1, uv2 : array_like, shape (N, 2)
            Corresponding image points, px; NaN rows give invalid points.
        reprojection : bool
            Compute ``reprojection_error_px`` (False: left NaN, which saves two projections).

        Returns
        -------
        Triangulation
        """
        uv1, uv2, finite, p_W = _linear_triangulation(self._P[0], self._P[1], uv1, uv2,
                                                      lambda uv: normalize_pixels(self.K1, uv),
                                                      lambda uv: normalize_pixels(self.K2, uv))
        count = uv1.shape[0]
        X_CW1, X_CW2 = self._X_CW
        depth = np.column_stack([p_W @ X_CW1[2, :3] + X_CW1[2, 3], p_W @ X_CW2[2, :3] + X_CW2[2, 3]])
        with np.errstate(invalid="ignore"):
            valid = finite & np.isfinite(p_W).all(axis=1) & (depth > 0).all(axis=1)
        p_W[~valid] = np.nan
        error = self.reprojection_error(p_W, uv1, uv2, valid) if reprojection else np.full((count, 2), np.nan)
        return Triangulation(p_W, error, depth, valid)

    def reprojection_error(self, p_W, uv1, uv2, rows):
        """Distances (N, 2) between the images of ``p_W[rows]`` and ``uv1[rows]``, ``uv2[rows]``
        in camera 1 and 2, px; NaN in the other rows. (The projections of a set of points are
        computed together, as :func:`triangulate_points` does for its valid points: the same
        rows give the same values to the last bit.)"""
        error = np.full((len(p_W), 2), np.nan)
        if rows.any():
            error[rows, 0] = np.linalg.norm(self._project(0, p_W[rows]) - uv1[rows], axis=1)
            error[rows, 1] = np.linalg.norm(self._project(1, p_W[rows]) - uv2[rows], axis=1)
        return error


def triangulate_on_plane(K1, X_WC1, uv1, K2, X_WC2, uv2, plane, iterations=2):
    """Points on a known plane seen in both cameras (least squares over both views).

    The stereo point constrained to the plane ``Z = p1 X + p2 Y + p4`` (thesis 2.50): two
    unknowns (X, Y) and four image equations. Each camera contributes the linear equations
    ``(x_n r3 - r1) . (p - c) = 0`` and ``(y_n r3 - r2) . (p - c) = 0`` (normalised image
    coordinates, rows r_i of R_CW, centre c), divided by the point's depth so that they are
    normalised image errors; the depth weights are refreshed ``iterations`` times. Where the
    plane is better known than the depth along the rays (a plane estimated from contact, dots
    triangulated with a calibrated baseline), this removes the depth error from the point's
    position along the plane.

    Parameters
    ----------
    K1, K2 : array_like, shape (3, 3)
    X_WC1, X_WC2 : array_like, shape (4, 4)
    uv1, uv2 : array_like, shape (N, 2)
        Image points, pixels (no distortion).
    plane : array_like, shape (3,)
        (p1, p2, p4) in the world frame, Z = p1 X + p2 Y + p4 (m).

    Returns
    -------
    numpy.ndarray, shape (N, 3)
        Points on the plane, metres; NaN rows where a measurement is not finite.
    """
    p1, p2, p4 = (float(v) for v in plane)
    uv1, uv2 = np.atleast_2d(np.asarray(uv1, float)), np.atleast_2d(np.asarray(uv2, float))
    # p = M [X, Y, 1]: the plane's parametrisation.
    M = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [p1, p2, p4]])
    out = np.full((len(uv1), 3), np.nan)
    views = [view[:3] for view in _views(K1, X_WC1, uv1, K2, X_WC2, uv2)]
    for i in range(len(uv1)):
        if not (np.all(np.isfinite(uv1[i])) and np.all(np.isfinite(uv2[i]))):
            continue
        weights = [1.0, 1.0]
        for _ in range(iterations + 1):
            rows, rhs = [], []
            for (R, t, xn), w in zip(views, weights):
                for a in (0, 1):
                    g = (xn[i, a] * R[2] - R[a]) / w        # g . (R p + t) = 0, p = M [X Y 1]
                    row = g @ M
                    rows.append(row[:2])
                    rhs.append(-(row[2] + (xn[i, a] * t[2] - t[a]) / w))
            XY = np.linalg.lstsq(np.array(rows), np.array(rhs), rcond=None)[0]
            p = M @ np.array([XY[0], XY[1], 1.0])
            weights = [max(float(R[2] @ p + t[2]), 1e-6) for R, t, _ in views]
        out[i] = p
    return out


def triangulate_with_plane_prior(K1, X_WC1, uv1, K2, X_WC2, uv2, plane, plane_std_m, pixel_std_px=0.3,
                                 iterations=2):
    """Stereo points with a soft plane constraint weighted by the plane's uncertainty.

    Weighted linear least squares over (X, Y, Z): the four image equations of
    :func:`triangulate_on_plane` (normalised image errors, weight ``f / pixel_std_px``) and the
    plane equation ``p1 X + p2 Y + p4 - Z = 0`` with weight ``1 / plane_std_m``, where
    ``plane_std_m`` is the standard deviation of the plane's height at the point (e.g.
    sqrt(phi' P phi) of the plane RLS, phi = [X, Y, 1]). A well-known plane pulls the point onto
    it (removing the stereo depth error, which leaks into X, Y through oblique rays); an
    uncertain one leaves the free stereo point (a plane extrapolated from one contact must not
    drag a distant dot along the rays).

    Parameters
    ----------
    K1, X_WC1, uv1, K2, X_WC2, uv2 : as :func:`triangulate_on_plane`
    plane : array_like, shape (3,)
        (p1, p2, p4), m.
    plane_std_m : float or array_like, shape (N,)
        Height standard deviation of the plane at each point, m (> 0).
    pixel_std_px : float
        Image point standard deviation, px.

    Returns
    -------
    numpy.ndarray, shape (N, 3)
    """
    p1, p2, p4 = (float(v) for v in plane)
    uv1, uv2 = np.atleast_2d(np.asarray(uv1, float)), np.atleast_2d(np.asarray(uv2, float))
    sigma_plane = np.broadcast_to(np.asarray(plane_std_m, float), (len(uv1),))
    if np.any(~(sigma_plane > 0)):
        raise ValueError(f"plane_std_m must be > 0, got {plane_std_m}")
    views = _views(K1, X_WC1, uv1, K2, X_WC2, uv2)
    out = np.full((len(uv1), 3), np.nan)
    plane_row = np.array([p1, p2, -1.0])
    for i in range(len(uv1)):
        if not (np.all(np.isfinite(uv1[i])) and np.all(np.isfinite(uv2[i]))):
            continue
        depths = [1.0, 1.0]
        for _ in range(iterations + 1):
            rows, rhs = [], []
            for (R, t, xn, f), w in zip(views, depths):
                scale = f / (pixel_std_px * w)
                for a in (0, 1):
                    g = xn[i, a] * R[2] - R[a]
                    rows.append(g * scale)
                    rhs.append(-(xn[i, a] * t[2] - t[a]) * scale)
            rows.append(plane_row / sigma_plane[i])
            rhs.append(-p4 / sigma_plane[i])
            p = np.linalg.lstsq(np.array(rows), np.array(rhs), rcond=None)[0]
            depths = [max(float(R[2] @ p + t[2]), 1e-6) for R, t, _, _ in views]
        out[i] = p
    return out
