"""Rigid-body geometry on plain numpy arrays (no Drake import).

Poses are 4x4 homogeneous matrices in Drake's monogram notation: ``X_AB`` is the
pose of frame B in frame A, mapping B-coordinates to A-coordinates
(``p_AQ = X_AB @ p_BQ``). The thesis writes the same map as ``T_b^a`` (Appendix B),
so ``T_b^c1`` of the thesis is ``X_C1B`` here.

Rotation vectors ("angle-axis", thesis eq. 2.26) are 3-vectors ``theta * k_hat``.
"""
from __future__ import annotations

import math

import numpy as np
from scipy.spatial.transform import Rotation

__all__ = [
    "skew", "make_pose", "invert_pose", "transform_points", "rotation_from_rotvec",
    "rotvec_from_rotation", "pose_from_rotvec_translation", "rotvec_translation_from_pose",
    "rotation_angle_deg", "pose_error", "orthonormalize", "check_pose", "check_rotation",
    "rpy_deg_from_rotation",
]


def skew(t):
    """Skew-symmetric cross-product matrix S(t) with S(t) @ x = t x x (thesis eq. 2.17).

    Parameters
    ----------
    t : array_like, shape (3,)

    Returns
    -------
    numpy.ndarray, shape (3, 3)
    """
    t = np.asarray(t, dtype=float).reshape(3)
    return np.array([[0.0, -t[2], t[1]], [t[2], 0.0, -t[0]], [-t[1], t[0], 0.0]])


def make_pose(R=None, p=None):
    """Build a 4x4 pose from a rotation matrix (3, 3) and a translation (3,) in metres."""
    X = np.eye(4)
    if R is not None:
        X[:3, :3] = np.asarray(R, dtype=float)
    if p is not None:
        X[:3, 3] = np.asarray(p, dtype=float).reshape(3)
    return X


_LAST_ROW = np.array([0.0, 0.0, 0.0, 1.0])


def invert_pose(X_AB):
    """Return X_BA for a rigid pose X_AB, shape (4, 4) or (N, 4, 4)."""
    X_AB = np.asarray(X_AB, dtype=float)
    if X_AB.shape == (4, 4):                     # the common case, without einsum's overhead
        X_BA = np.empty((4, 4))
        Rt = X_AB[:3, :3].T
        X_BA[:3, :3] = Rt
        X_BA[:3, 3] = -(Rt @ X_AB[:3, 3])
        X_BA[3] = _LAST_ROW
        return X_BA
    R = X_AB[..., :3, :3]
    p = X_AB[..., :3, 3]
    Rt = np.swapaxes(R, -1, -2)
    X_BA = np.zeros_like(X_AB)
    X_BA[..., :3, :3] = Rt
    X_BA[..., :3, 3] = -np.einsum("...ij,...j->...i", Rt, p)
    X_BA[..., 3, 3] = 1.0
    return X_BA


def transform_points(X_AB, p_BQ):
    """Map points p_BQ (N, 3) in frame B to frame A: returns p_AQ (N, 3)."""
    p_BQ = np.atleast_2d(np.asarray(p_BQ, dtype=float))
    return p_BQ @ X_AB[:3, :3].T + X_AB[:3, 3]


def rotation_from_rotvec(k):
    """Rotation matrix of a rotation vector theta*k_hat (thesis eq. 2.27), shape (3, 3)."""
    return Rotation.from_rotvec(np.asarray(k, dtype=float).reshape(3)).as_matrix()


def rotvec_from_rotation(R):
    """Rotation vector theta*k_hat (3,) of a rotation matrix (3, 3), theta in [0, pi]."""
    return Rotation.from_matrix(np.asarray(R, dtype=float)).as_rotvec()


def pose_from_rotvec_translation(x):
    """Pose (4, 4) from a 6-vector [rotvec (rad), translation (m)]."""
    x = np.asarray(x, dtype=float)
    return make_pose(rotation_from_rotvec(x[:3]), x[3:6])


def rotvec_translation_from_pose(X):
    """6-vector [rotvec (rad), translation (m)] of a pose (4, 4)."""
    return np.concatenate([rotvec_from_rotation(X[:3, :3]), X[:3, 3]])


def rotation_angle_deg(R_a, R_b=None):
    """Angle in degrees of the rotation R_a (or of R_a^T R_b when R_b is given)."""
    R = np.asarray(R_a, dtype=float)
    if R_b is not None:
        R = R.T @ np.asarray(R_b, dtype=float)
    c = np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0)
    return float(np.degrees(np.arccos(c)))


def pose_error(X_est, X_true):
    """Translation error (m) and rotation error (deg) between two poses (4, 4)."""
    dt = float(np.linalg.norm(np.asarray(X_est)[:3, 3] - np.asarray(X_true)[:3, 3]))
    return dt, rotation_angle_deg(np.asarray(X_est)[:3, :3], np.asarray(X_true)[:3, :3])


def orthonormalize(R):
    """Nearest rotation matrix in the Frobenius norm (SVD, as after thesis eq. 2.4)."""
    U, _, Vt = np.linalg.svd(np.asarray(R, dtype=float))
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))])
    return U @ D @ Vt


def check_pose(X, name="pose", tol=1e-6, error=ValueError):
    """Raise ``error`` naming ``name`` unless X is a finite rigid 4x4 pose.

    Parameters
    ----------
    X : array_like, shape (4, 4)
    name : str
        What the pose is (file and field for user input), put at the start of the message.
    tol : float
        Largest accepted deviation of R^T R from I, of det R from 1 and of the last row.
    error : type
        Exception class to raise (e.g. :class:`vfdrake.errors.BadInputError` for a pose read
        from a user's file); default ValueError.

    Returns
    -------
    numpy.ndarray, shape (4, 4)
        The pose as a float array.
    """
    try:
        X = np.asarray(X, dtype=float)
    except (TypeError, ValueError):
        raise error(f"{name}: expected a 4x4 pose of numbers") from None
    if X.shape != (4, 4):
        raise error(f"{name}: expected a 4x4 pose, got shape {X.shape}")
    # The checks run on every control sample (poses from kinematics and the calibration): on
    # Python floats, a few microseconds; NaN fails every comparison below and is named first.
    values = X.ravel().tolist()
    ok_last_row = (abs(values[12]) <= tol and abs(values[13]) <= tol and abs(values[14]) <= tol
                   and abs(values[15] - 1.0) <= tol)
    ok_translation = all(abs(v) < math.inf for v in (values[3], values[7], values[11]))
    if not (ok_last_row and ok_translation and _is_rotation(values[0:3] + values[4:7] + values[8:11], tol)):
        if not np.all(np.isfinite(X)):
            raise error(f"{name}: pose contains NaN or infinite values")
        check_rotation(X[:3, :3], name, tol=tol, error=error)
        raise error(f"{name}: last row must be [0, 0, 0, 1], got {X[3].tolist()}")
    return X


def _is_rotation(r, tol):
    """Whether the 9 row-major floats ``r`` are a rotation (R^T R = I and det R = 1 within tol)."""
    a, b, c, d, e, f, g, h, i = r
    columns = ((a, d, g), (b, e, h), (c, f, i))
    for j in range(3):
        for k in range(j, 3):
            dot = columns[j][0] * columns[k][0] + columns[j][1] * columns[k][1] + columns[j][2] * columns[k][2]
            if not abs(dot - (1.0 if j == k else 0.0)) <= tol:
                return False
    det = a * (e * i - f * h) - b * (d * i - f * g) + c * (d * h - e * g)
    return abs(det - 1.0) <= tol


def check_rotation(R, name="rotation", tol=1e-6, error=ValueError):
    """Raise ``error`` naming ``name`` unless R (3, 3) is a finite rotation matrix (R^T R = I, det +1).

    The message gives the measured deviation, so that a scaled, sheared, mirrored or transposed-
    with-translation matrix is told apart from print rounding. Returns R as a float array.
    """
    R = np.asarray(R, dtype=float)
    if R.shape != (3, 3):
        raise error(f"{name}: expected a 3x3 rotation, got shape {R.shape}")
    if _is_rotation(R.ravel().tolist(), tol):
        return R
    if not np.all(np.isfinite(R)):
        raise error(f"{name}: rotation contains NaN or infinite values")
    deviation = float(np.abs(R.T @ R - np.eye(3)).max())
    det = float(np.linalg.det(R))
    if deviation > tol or abs(det - 1.0) > tol:
        raise error(f"{name}: rotation part is not orthonormal with det +1 (non-rigid pose: "
                    f"max |R^T R - I| = {deviation:.3g}, det R = {det:.6g}, tolerance {tol:g})")
    return R


def rpy_deg_from_rotation(R):
    """Roll-pitch-yaw (extrinsic x-y-z, degrees) of a rotation, as in thesis Tables 3.3-3.4."""
    return Rotation.from_matrix(np.asarray(R, dtype=float)).as_euler("xyz", degrees=True)
