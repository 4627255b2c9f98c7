"""Image Jacobians for two fixed cameras watching the end effector (thesis 2.3, eqs. 2.10-2.23).

Plain numpy, no Drake import.

Conventions
-----------
* Velocity screws are ``[T (m/s, 3); Omega (rad/s, 3)]``, translation first (thesis order).
* A *base-frame screw referenced at a point R* (``p_BR``, metres, base frame B) means: ``Omega``
  is the angular velocity of the end effector expressed in B, and ``T`` is the velocity, expressed
  in B, of the end-effector point that currently coincides with R. Every body point Q then moves
  with ``pdot_BQ = T + Omega x (p_BQ - p_BR)``. The thesis's screw (eq. 2.17) is referenced at the
  base origin (``p_BR = 0``); referencing it at the gripper/tool origin (``p_BR = p_BG``) makes
  ``omega_z`` spin the gripper about its own vertical axis and ``T`` the gripper's own velocity,
  which is what the 4-DOF grasp servo (eq. 2.20) needs.
* A *camera-frame screw* (eqs. 2.11-2.16) is expressed in the camera frame C and referenced at the
  camera origin.
* Pixel coordinates follow OpenCV; the thesis's ``T_b^c`` is ``X_CB`` here, so ``R_b^c`` and
  ``t_b^c`` are ``X_CB[:3, :3]`` and ``X_CB[:3, 3]``.
* Lens distortion is not part of these Jacobians: the rows are those of the distortion-free
  pinhole model (thesis Appendix A, eq. A.1) evaluated at the undistorted normalized coordinates.
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np

from ..camera import normalize_pixels, project_pinhole
from ..geometry import check_pose, invert_pose, skew

__all__ = [
    "DOF_COLUMNS", "point_jacobian", "point_jacobian_pixels", "screw_transform",
    "depths_from_points", "camera_jacobian", "stereo_jacobian", "stack_stereo_features",
    "select_dof", "expand_screw", "plane_constrained_jacobian", "PinvResult", "damped_pinv",
    "StereoJacobian", "StereoCameras",
]

#: Columns of the 6-DOF Jacobian kept by each reduced variant (0-based):
#: 4-DOF keeps T_x, T_y, T_z, omega_z (eq. 2.20), 3-DOF keeps T_x, T_y, T_z.
DOF_COLUMNS = {6: (0, 1, 2, 3, 4, 5), 4: (0, 1, 2, 5), 3: (0, 1, 2)}

_DOF_ALIASES = {"6dof": 6, "4dof": 4, "3dof": 3, 6: 6, 4: 4, 3: 3}


def _dof_count(dof):
    try:
        return _DOF_ALIASES[dof]
    except (KeyError, TypeError):
        raise ValueError(
            f"dof must be one of 6, 4, 3 (or '6dof', '4dof', '3dof'), got {dof!r}") from None


def point_jacobian(u, v, Z):
    """Normalized-coordinate image Jacobian of one point moving with the end effector.

    Implements eq. (2.16): ``(udot, vdot) = J(u, v, Z) rdot_c`` for a point with normalized image
    coordinates ``(u, v) = K^-1 x`` (eq. 2.10) and depth ``Z``, rigidly attached to a body moving
    with the camera-frame screw ``rdot_c = [T; Omega]`` (expressed in the camera frame, referenced at
    the camera origin; eqs. 2.11-2.13). This is the negative of the textbook interaction matrix
    ``L_x`` (Chaumette & Hutchinson 2006), which describes a camera moving past a fixed point.

    Parameters
    ----------
    u, v : float or array_like, shape (n,)
        Normalized image coordinates (dimensionless).
    Z : float or array_like, shape (n,)
        Depth of the point along the optical axis, metres, must be > 0.

    Returns
    -------
    numpy.ndarray, shape (2, 6) for scalar input or (n, 2, 6)
        Units: 1/m for the T columns, 1/rad for the Omega columns.

    Raises
    ------
    ValueError
        For a non-positive or non-finite depth or non-finite coordinates.
    """
    u_arr, v_arr, z_arr = np.broadcast_arrays(
        np.asarray(u, dtype=float), np.asarray(v, dtype=float), np.asarray(Z, dtype=float))
    if not (np.all(np.isfinite(u_arr)) and np.all(np.isfinite(v_arr)) and np.all(np.isfinite(z_arr))):
        raise ValueError("point_jacobian: u, v and Z must be finite")
    if np.any(z_arr <= 0.0):
        raise ValueError(f"point_jacobian: depth Z must be positive (point in front of the camera), "
                         f"got min Z = {z_arr.min():.6g} m")
    inv_z = 1.0 / z_arr
    zeros = np.zeros_like(u_arr)
    row_u = np.stack([inv_z, zeros, -u_arr * inv_z, -u_arr * v_arr, 1.0 + u_arr ** 2, -v_arr], axis=-1)
    row_v = np.stack([zeros, inv_z, -v_arr * inv_z, -1.0 - v_arr ** 2, u_arr * v_arr, u_arr], axis=-1)
    return np.stack([row_u, row_v], axis=-2)


def point_jacobian_pixels(K, uv, Z):
    """Pixel-coordinate image Jacobian of points moving with the end effector.

    Chain rule on eq. (2.16): pixels are ``x = K[:2, :2] (u, v) + K[:2, 2]``, so
    ``J_pixel = K[:2, :2] J(u, v, Z)``; the 2x2 block ``[[alpha, gamma], [0, beta]]`` includes the
    skew ``gamma``.

    Parameters
    ----------
    K : array_like, shape (3, 3)
        Intrinsic matrix (OpenCV pixel convention).
    uv : array_like, shape (n, 2) or (2,)
        Pixel coordinates of the points.
    Z : float or array_like, shape (n,)
        Depths in metres.

    Returns
    -------
    numpy.ndarray, shape (n, 2, 6)
        Pixel velocity per unit camera-frame screw (px/m, px/rad).
    """
    K = np.asarray(K, dtype=float)
    if K.shape != (3, 3) or not np.all(np.isfinite(K)):
        raise ValueError(f"K must be a finite 3x3 matrix, got shape {K.shape}")
    K = K / K[2, 2]
    normalized = normalize_pixels(K, uv)
    J_normalized = point_jacobian(normalized[:, 0], normalized[:, 1], np.broadcast_to(
        np.asarray(Z, dtype=float), normalized.shape[:1]))
    return np.einsum("ij,njk->nik", K[:2, :2], J_normalized)


def screw_transform(X_CB, p_BR=None):
    """Map a base-frame screw to the camera-frame screw of eq. (2.16): ``rdot_c = M rdot_b``.

    Implements eq. (2.17), generalized to a base-frame screw referenced at a point R::

        M = [[R_CB, S(p_CR) R_CB],
             [0,    R_CB       ]],   p_CR = R_CB p_BR + p_CB  (R expressed in the camera frame)

    Derivation: the camera-frame screw needs the velocity of the body point at the camera origin,
    ``T_c = R_CB (T_b + Omega_b x (p_BCo - p_BR))`` with ``p_BCo = -R_CB^T p_CB``; rotating the cross
    product into C gives ``T_c = R_CB T_b + p_CR x (R_CB Omega_b)``. With ``p_BR = None`` (the base
    origin) ``p_CR = t_b^c`` and this is exactly the thesis's ``M_b^c``.

    Parameters
    ----------
    X_CB : array_like, shape (4, 4)
        Pose of the base in the camera frame (the thesis's ``T_b^c``), i.e. ``inv(X_BC)``.
    p_BR : array_like, shape (3,), optional
        Reference point of the base-frame screw, metres in B. ``None`` is the base origin.

    Returns
    -------
    numpy.ndarray, shape (6, 6)
    """
    X_CB = check_pose(X_CB, "X_CB")
    R_CB = X_CB[:3, :3]
    p_CR = X_CB[:3, 3].copy()
    if p_BR is not None:
        p_BR = np.asarray(p_BR, dtype=float).reshape(3)
        if not np.all(np.isfinite(p_BR)):
            raise ValueError("screw_transform: p_BR must be finite")
        p_CR = p_CR + R_CB @ p_BR
    M = np.zeros((6, 6))
    M[:3, :3] = R_CB
    M[:3, 3:] = skew(p_CR) @ R_CB
    M[3:, 3:] = R_CB
    return M


def depths_from_points(p_BQ, X_BC):
    """Depths Z (m) of base-frame points in a camera, from kinematics and calibration.

    The thesis estimates the unknown depths of eq. (2.18) "from the measurements of the robot
    end-effector pose and the calibration": ``p_BQ`` comes from forward kinematics and the known
    feature positions on the gripper, ``X_BC`` from the calibration.

    Parameters
    ----------
    p_BQ : array_like, shape (n, 3) or (3,)
        Points in the base frame, metres.
    X_BC : array_like, shape (4, 4)
        Camera pose in the base frame.

    Returns
    -------
    numpy.ndarray, shape (n,)
        Depth along the optical axis, metres (negative behind the camera).
    """
    X_BC = check_pose(X_BC, "X_BC")
    p_BQ = np.atleast_2d(np.asarray(p_BQ, dtype=float))
    # Z = z-row of R_CB (p_BQ - p_BC) = R_BC[:, 2] . (p_BQ - p_BC)
    return (p_BQ - X_BC[:3, 3]) @ X_BC[:3, 2]


def camera_jacobian(points_uv, depths, K, X_BC, p_BR=None):
    """Pixel Jacobian of n points in one camera w.r.t. a base-frame screw (one block of eq. 2.18).

    Rows ``J_pixel(u_i, v_i, Z_i) M_b^c`` for i = 1..n, ordered u1, v1, u2, v2, ...

    Parameters
    ----------
    points_uv : array_like, shape (n, 2)
        Current (measured) pixel coordinates.
    depths : array_like, shape (n,)
        Depths in metres (:func:`depths_from_points`).
    K : array_like, shape (3, 3)
    X_BC : array_like, shape (4, 4)
        Camera pose in the base frame (from the calibration).
    p_BR : array_like, shape (3,), optional
        Reference point of the base-frame screw (see the module docstring).

    Returns
    -------
    numpy.ndarray, shape (2 n, 6)
        px/(m/s) and px/(rad/s).
    """
    X_BC = check_pose(X_BC, "X_BC")
    X_CB = invert_pose(X_BC)
    points_uv = np.atleast_2d(np.asarray(points_uv, dtype=float))
    if points_uv.shape[0] == 0:
        return np.zeros((0, 6))
    J_points = point_jacobian_pixels(K, points_uv, depths)
    M = screw_transform(X_CB, p_BR)
    return (J_points @ M).reshape(-1, 6)


class StereoCameras:
    """The two calibrated cameras of the servo, prepared once for the per-sample Jacobian.

    The calibration does not change between control samples: the poses are checked and
    inverted once here, and :meth:`jacobian_rows` forms both cameras' pixel Jacobians
    (eqs. 2.16-2.18, the rows of :func:`camera_jacobian`) in one numpy pass, with the same
    arithmetic, per point, as :func:`camera_jacobian`; :meth:`depths` and :meth:`project` are
    :func:`depths_from_points` and :func:`vfdrake.camera.project_points` (no lens model) of
    both cameras.

    Parameters
    ----------
    K1, K2 : array_like, shape (3, 3)
        Intrinsics (OpenCV pixel convention).
    X_BC1, X_BC2 : array_like, shape (4, 4)
        Camera poses in the base frame.

    Raises
    ------
    ValueError
        A non-finite or badly shaped K, or a non-rigid pose.
    """

    def __init__(self, K1, K2, X_BC1, X_BC2):
        Ks = []
        for name, K in (("K1", K1), ("K2", K2)):
            K = np.asarray(K, dtype=float)
            if K.shape != (3, 3) or not np.all(np.isfinite(K)):
                raise ValueError(f"{name} must be a finite 3x3 matrix, got shape {K.shape}")
            Ks.append(K)
        self.K = tuple(Ks)
        self.X_BC = (check_pose(X_BC1, "X_BC1").copy(), check_pose(X_BC2, "X_BC2").copy())
        self.X_CB = tuple(invert_pose(X_BC) for X_BC in self.X_BC)
        K_unit = [K / K[2, 2] for K in self.K]          # as point_jacobian_pixels scales K
        self._K_stack = np.stack(K_unit)
        self._R_CB = np.stack([X_CB[:3, :3] for X_CB in self.X_CB])          # (2, 3, 3)
        self._p_CB = np.stack([X_CB[:3, 3] for X_CB in self.X_CB])           # (2, 3)

    def depths(self, p_BQ):
        """Depths (2, n) of base-frame points p_BQ (n, 3) in camera 1 and 2, m."""
        p_BQ = np.atleast_2d(np.asarray(p_BQ, dtype=float))
        return np.stack([(p_BQ - X_BC[:3, 3]) @ X_BC[:3, 2] for X_BC in self.X_BC])

    def project(self, p_BQ):
        """Images (uv1 (n, 2), uv2 (n, 2)) of base-frame points p_BQ (n, 3), px (NaN behind a camera)."""
        p_BQ = np.atleast_2d(np.asarray(p_BQ, dtype=float))
        return tuple(project_pinhole(K, X_CB, p_BQ) for K, X_CB in zip(self.K, self.X_CB))

    def screw_transforms(self, p_BR=None):
        """M (2, 6, 6) of :func:`screw_transform` for camera 1 and 2 (``p_BR`` finite or None)."""
        p_CR = self._p_CB
        if p_BR is not None:
            p_CR = p_CR + self._R_CB @ np.asarray(p_BR, dtype=float).reshape(3)
        S = np.zeros((2, 3, 3))                                    # skew(p_CR) of each camera
        S[:, 0, 1], S[:, 0, 2], S[:, 1, 2] = -p_CR[:, 2], p_CR[:, 1], -p_CR[:, 0]
        S[:, 1, 0], S[:, 2, 0], S[:, 2, 1] = p_CR[:, 2], -p_CR[:, 1], p_CR[:, 0]
        M = np.zeros((2, 6, 6))
        M[:, :3, :3] = self._R_CB
        M[:, 3:, 3:] = self._R_CB
        M[:, :3, 3:] = S @ self._R_CB
        return M

    def jacobian_rows(self, points_uv, depths, p_BR=None):
        """Pixel Jacobian rows of n points in both cameras w.r.t. a base-frame screw.

        Parameters
        ----------
        points_uv : array_like, shape (2, n, 2)
            Pixel coordinates in camera 1 and 2.
        depths : array_like, shape (2, n)
            Depths, m.
        p_BR : array_like, shape (3,), optional
            Reference point of the base-frame screw (finite), m.

        Returns
        -------
        J : numpy.ndarray, shape (2, n, 2, 6)
            ``J[c, i]`` the (u, v) rows of point i in camera c + 1 (:func:`camera_jacobian`), NaN
            where the point is not usable (non-finite pixel or depth, depth <= 0).
        usable : numpy.ndarray of bool, shape (2, n)
        """
        uv = np.asarray(points_uv, dtype=float)
        n = uv.shape[1]
        Z = np.broadcast_to(np.asarray(depths, dtype=float), (2, n))
        usable = np.isfinite(uv).all(axis=2) & np.isfinite(Z) & (Z > 0.0)
        J = np.full((2, n, 2, 6), np.nan)
        if not usable.any():
            return J, usable
        M = self.screw_transforms(p_BR)
        # Both cameras in one pass: the normalized coordinates (normalize_pixels), the rows of
        # eq. 2.16 (point_jacobian), K's 2x2 block and M per point, element by element as
        # camera_jacobian does (the unusable points' rows are NaN and not returned as usable).
        K = self._K_stack                                          # (2, 3, 3), K / K[2, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            v = (uv[..., 1] - K[:, 1, 2, None]) / K[:, 1, 1, None]
            u = (uv[..., 0] - K[:, 0, 2, None] - K[:, 0, 1, None] * v) / K[:, 0, 0, None]
            inv_z = 1.0 / Z
        J_normalized = np.zeros(u.shape + (2, 6))
        J_normalized[..., 0, 0] = inv_z
        J_normalized[..., 0, 2] = -u * inv_z
        J_normalized[..., 0, 3] = -u * v
        J_normalized[..., 0, 4] = 1.0 + u ** 2
        J_normalized[..., 0, 5] = -v
        J_normalized[..., 1, 1] = inv_z
        J_normalized[..., 1, 2] = -v * inv_z
        J_normalized[..., 1, 3] = -1.0 - v ** 2
        J_normalized[..., 1, 4] = u * v
        J_normalized[..., 1, 5] = u
        J_points = np.einsum("cij,cnjk->cnik", K[:, :2, :2], J_normalized)
        J_all = J_points @ M[:, None]                              # (2, n, 2, 6)
        J[usable] = J_all[usable]
        return J, usable


class StereoJacobian(NamedTuple):
    """Result of :func:`stereo_jacobian`.

    Attributes
    ----------
    J : numpy.ndarray, shape (k, 6)
        Stacked pixel Jacobian (eq. 2.18) with only the kept rows.
    kept_rows : numpy.ndarray of int, shape (k,)
        Index of each kept row in the full feature vector
        ``[cam1 u1 v1 ... un1 vn1, cam2 u1 v1 ... un2 vn2]`` (length 2 n1 + 2 n2), see
        :func:`stack_stereo_features`; the matching error vector is ``e_full[kept_rows]``.
    """

    J: np.ndarray
    kept_rows: np.ndarray


def stack_stereo_features(points_uv_cam1, points_uv_cam2):
    """Full feature vector ``[cam1 u1 v1 ..., cam2 u1 v1 ...]`` (eq. 2.19, left side).

    Returns
    -------
    numpy.ndarray, shape (2 n1 + 2 n2,)
    """
    a = np.atleast_2d(np.asarray(points_uv_cam1, dtype=float)).reshape(-1)
    b = np.atleast_2d(np.asarray(points_uv_cam2, dtype=float)).reshape(-1)
    return np.concatenate([a, b])


def stereo_jacobian(points_uv_cam1, points_uv_cam2, depths1, depths2, K1, K2, X_BC1, X_BC2,
                    p_BR=None, remove_epipolar=True, valid_cam1=None, valid_cam2=None):
    """Stacked two-camera image Jacobian in the base frame (eqs. 2.18-2.19), pixel units.

    Rows are ordered ``[cam1 u1 v1 ... un vn, cam2 u1 v1 ... un vn]``. With ``remove_epipolar`` the
    v-row of camera 2 of every point is deleted ("every fourth row", thesis after eq. 2.19): for the
    thesis's side-by-side rig the epipolar constraint is approximately ``v1 = v2``, so that row is
    redundant -- as long as camera 1 sees the point: a point camera 1 lost keeps camera 2's v row
    (the servo then runs on camera 2 alone). Rows of invalid features (mask False, or non-finite
    pixel or depth) are dropped too.

    Parameters
    ----------
    points_uv_cam1, points_uv_cam2 : array_like, shape (n1, 2), (n2, 2)
        Measured pixel coordinates in each camera (normally the same n points in both).
    depths1, depths2 : array_like, shape (n1,), (n2,)
        Depths in metres in each camera.
    K1, K2 : array_like, shape (3, 3)
    X_BC1, X_BC2 : array_like, shape (4, 4)
        Camera poses in the base frame.
    p_BR : array_like, shape (3,), optional
        Reference point of the base-frame screw (None: base origin, the thesis's form).
    remove_epipolar : bool
        Delete camera 2's v rows.
    valid_cam1, valid_cam2 : array_like of bool, shape (n1,), (n2,), optional
        Feature validity (e.g. tracker lost the dot). Default all valid.

    Returns
    -------
    StereoJacobian
        ``J`` (k, 6) and ``kept_rows`` (k,), indices into the full feature vector.
    """
    blocks, kept, masks = [], [], []
    offset = 0
    for camera_index, (uv, Z, K, X_BC, valid) in enumerate(
            ((points_uv_cam1, depths1, K1, X_BC1, valid_cam1),
             (points_uv_cam2, depths2, K2, X_BC2, valid_cam2))):
        uv = np.atleast_2d(np.asarray(uv, dtype=float)).reshape(-1, 2)
        n = uv.shape[0]
        Z = np.broadcast_to(np.asarray(Z, dtype=float), (n,))
        mask = np.ones(n, dtype=bool) if valid is None else np.asarray(valid, dtype=bool).reshape(n)
        mask = mask & np.all(np.isfinite(uv), axis=1) & np.isfinite(Z) & (Z > 0.0)
        J_cam = np.full((2 * n, 6), np.nan)
        if np.any(mask):
            J_cam[np.repeat(mask, 2)] = camera_jacobian(uv[mask], Z[mask], K, X_BC, p_BR)
        keep = np.repeat(mask, 2)
        if remove_epipolar and camera_index == 1:
            # v2 is redundant only given v1: a point camera 1 lost keeps its camera-2 v row.
            seen_by_cam1 = masks[0] if len(masks[0]) == n else np.ones(n, dtype=bool)
            keep[1::2] &= ~seen_by_cam1
        masks.append(mask)
        blocks.append(J_cam[keep])
        kept.append(offset + np.flatnonzero(keep))
        offset += 2 * n
    return StereoJacobian(np.vstack(blocks), np.concatenate(kept).astype(int))


def stack_jacobian_rows(rows, usable, valid_cam1=None, valid_cam2=None, remove_epipolar=True):
    """The :func:`stereo_jacobian` of n points seen by both cameras from their rows.

    Parameters
    ----------
    rows, usable : numpy.ndarray, shapes (2, n, 2, 6), (2, n)
        :meth:`StereoCameras.jacobian_rows`.
    valid_cam1, valid_cam2 : array_like of bool, shape (n,), optional
        Feature validity. Default all valid.
    remove_epipolar : bool
        Delete camera 2's v rows of the points camera 1 keeps.

    Returns
    -------
    StereoJacobian
        Equal to :func:`stereo_jacobian` with the same arguments.
    """
    n = usable.shape[1]
    masks = usable.copy()
    for c, valid in enumerate((valid_cam1, valid_cam2)):
        if valid is not None:
            masks[c] &= np.asarray(valid, dtype=bool).reshape(n)
    keep = np.repeat(masks, 2, axis=1)                     # (2, 2 n), rows u, v of each point
    if remove_epipolar:
        keep[1, 1::2] &= ~masks[0]
    keep = keep.reshape(-1)
    return StereoJacobian(rows.reshape(-1, 6)[keep], np.flatnonzero(keep))


def select_dof(J, dof):
    """Columns of the 6-DOF Jacobian used by a reduced servo.

    ``dof`` 6: all; 4: columns 1, 2, 3, 6 (T_x, T_y, T_z, omega_z; eq. 2.20, gripper kept
    pointing down); 3: columns 1-3 (orientation constant, ``J_v^3``).

    Parameters
    ----------
    J : array_like, shape (k, 6)
    dof : {6, 4, 3, '6dof', '4dof', '3dof'}

    Returns
    -------
    numpy.ndarray, shape (k, dof)
    """
    J = np.asarray(J, dtype=float)
    if J.ndim != 2 or J.shape[1] != 6:
        raise ValueError(f"select_dof: expected a (k, 6) Jacobian, got shape {J.shape}")
    return J[:, list(DOF_COLUMNS[_dof_count(dof)])]


def expand_screw(reduced_screw, dof):
    """Put a reduced screw (dof,) back into a 6-vector ``[T; Omega]`` with the unused DOF zero."""
    columns = DOF_COLUMNS[_dof_count(dof)]
    reduced_screw = np.asarray(reduced_screw, dtype=float).reshape(-1)
    if reduced_screw.size != len(columns):
        raise ValueError(f"expand_screw: expected {len(columns)} values for dof {dof!r}, "
                         f"got {reduced_screw.size}")
    screw = np.zeros(6)
    screw[list(columns)] = reduced_screw
    return screw


def plane_constrained_jacobian(J3, p1, p2):
    """Image Jacobian for translation constrained to the plane Z = p1 X + p2 Y + p4 (eq. 2.23).

    With ``Zdot = p1 Xdot + p2 Ydot`` (eq. 2.22), ``ydot = [J_1 + p1 J_3, J_2 + p2 J_3] (Xdot, Ydot)``
    where ``J_i`` is column i of the unconstrained 3-DOF Jacobian ``J_v^3``.

    Parameters
    ----------
    J3 : array_like, shape (k, 3)
    p1, p2 : float
        Plane slopes (dimensionless).

    Returns
    -------
    numpy.ndarray, shape (k, 2)
    """
    J3 = np.asarray(J3, dtype=float)
    if J3.ndim != 2 or J3.shape[1] != 3:
        raise ValueError(f"plane_constrained_jacobian: expected a (k, 3) Jacobian, got {J3.shape}")
    if not (np.isfinite(p1) and np.isfinite(p2)):
        raise ValueError("plane_constrained_jacobian: plane slopes must be finite")
    return np.column_stack([J3[:, 0] + p1 * J3[:, 2], J3[:, 1] + p2 * J3[:, 2]])


class PinvResult(NamedTuple):
    """Result of :func:`damped_pinv`.

    Attributes
    ----------
    pinv : numpy.ndarray, shape (m, k)
    status : str
        ``"ok"`` (plain Moore-Penrose inverse), ``"damped"`` (condition number above
        ``cond_limit``: damped least squares) or ``"singular"`` (rank deficient, fewer rows than
        columns, or condition number above ``singular_cond_limit``; a damped inverse is still
        returned but callers should not move on it).
    condition_number : float
        sigma_max / sigma_min of J (inf when rank deficient).
    """

    pinv: np.ndarray
    status: str
    condition_number: float


def damped_pinv(J, damping=0.05, cond_limit=1e3, singular_cond_limit=1e8):
    """Pseudo-inverse with damped least squares near a singularity (for eq. 2.25).

    Undamped ``J^+ = V diag(1/s) U^T`` while ``cond(J) <= cond_limit``; beyond it the damped
    inverse ``J^T (J J^T + lambda^2 I)^-1 = V diag(s / (s^2 + lambda^2)) U^T`` with
    ``lambda = damping * s_max`` (relative damping, so the result does not depend on the pixel
    scale). The SVD is numpy's; only the status logic is ours. Note the condition number of an
    image Jacobian mixes px/m and px/rad columns, so ``cond_limit`` depends on the column units.

    Parameters
    ----------
    J : array_like, shape (k, m)
    damping : float
        Relative damping lambda / s_max, > 0.
    cond_limit : float
        Condition number above which damping is applied.
    singular_cond_limit : float
        Condition number above which the matrix is reported singular.

    Returns
    -------
    PinvResult
    """
    J = np.asarray(J, dtype=float)
    if J.ndim != 2:
        raise ValueError(f"damped_pinv: expected a 2-D matrix, got shape {J.shape}")
    if not np.all(np.isfinite(J)):
        raise ValueError("damped_pinv: the Jacobian contains NaN or infinite values")
    if not damping > 0.0:
        raise ValueError(f"damped_pinv: damping must be positive, got {damping}")
    k, m = J.shape
    if k == 0 or m == 0:
        return PinvResult(np.zeros((m, k)), "singular", float("inf"))
    U, s, Vt = np.linalg.svd(J, full_matrices=False)
    s_max = s[0]
    if s_max == 0.0:
        return PinvResult(np.zeros((m, k)), "singular", float("inf"))
    rank_tolerance = max(k, m) * np.finfo(float).eps * s_max
    if k < m or s[-1] <= rank_tolerance:
        condition_number = float("inf")
    else:
        condition_number = float(s_max / s[-1])
    if condition_number <= cond_limit:
        return PinvResult((Vt.T / s) @ U.T, "ok", condition_number)
    lam = damping * s_max
    pinv = (Vt.T * (s / (s ** 2 + lam ** 2))) @ U.T
    status = "damped" if condition_number <= singular_cond_limit else "singular"
    return PinvResult(pinv, status, condition_number)
