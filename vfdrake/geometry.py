"""Rigid-body geometry on plain numpy arrays (no Drake import).

Poses are 4x4 homogeneous matrices in Drake's monogram notation: ``X_AB`` is the
pose of frame B in frame A, mapping B-coordinates to A-coordinates
(``p_AQ = X_AB @ p_BQ``). The thesis writes the same map as ``T_b^a`` (Appendix B),
so ``T_b^c1`` of the thesis is ``X_C1B`` here.

Rotation vectors ("angle-axis", thesis eq. 2.26) are 3-vectors ``theta * k_hat``.

Plane-to-image homographies (:func:`fit_homography`, :func:`fit_homography_batch`,
:func:`apply_homography`) live here too: the one solver of the calibration (thesis eq. 2.2) and
of the grasp specification (eqs. 2.32-2.33), both core layers that may import this module.
"""
from __future__ import annotations

import math

import numpy as np
from scipy.optimize import least_squares
from scipy.spatial.transform import Rotation

__all__ = [
    "skew", "make_pose", "invert_pose", "transform_points", "rotation_from_rotvec",
    "rotvec_from_rotation", "pose_from_rotvec_translation", "rotvec_translation_from_pose",
    "rotation_angle_deg", "pose_error", "orthonormalize", "check_pose", "check_rotation",
    "rpy_deg_from_rotation", "fit_homography", "fit_homography_batch", "apply_homography",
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


# ------------------------------------------------------------------------------ plane-to-image homographies
#: Relative singular-value level below which point sets and DLT systems count as degenerate.
HOMOGRAPHY_DEGENERATE_RTOL = 1e-9


def _normalizing_similarity(points):
    """Similarity T (..., 3, 3) moving points (..., N, 2) to zero mean and mean distance sqrt(2)
    (Hartley's normalisation; coincident points get scale 1 and are flagged degenerate elsewhere)."""
    mean = points.mean(axis=-2)
    distance = np.linalg.norm(points - mean[..., None, :], axis=-1).mean(axis=-1)
    scale = np.sqrt(2.0) / np.where(distance > 0, distance, 1.0)
    T = np.zeros(points.shape[:-2] + (3, 3))
    T[..., 0, 0] = scale
    T[..., 1, 1] = scale
    T[..., 0, 2] = -scale * mean[..., 0]
    T[..., 1, 2] = -scale * mean[..., 1]
    T[..., 2, 2] = 1.0
    return T


def _apply_similarity(T, points):
    """Apply similarity transforms T (..., 3, 3) to points (..., N, 2)."""
    return points @ np.swapaxes(T[..., :2, :2], -1, -2) + T[..., None, :2, 2]


def _collinear(points):
    """True where the points (..., N, 2) are (numerically) collinear or coincident."""
    centred = points - points.mean(axis=-2, keepdims=True)
    s = np.linalg.svd(centred, compute_uv=False)
    return s[..., 1] <= HOMOGRAPHY_DEGENERATE_RTOL ** 0.5 * np.maximum(s[..., 0], 1e-300)


def fit_homography_batch(source_xy, target_uv):
    """Normalised DLT homographies for one source point set and B target point sets.

    The linear system of thesis eq. 2.33 (two rows ``[X' 0 -u X'; 0 X' -v X'] h = 0`` per point of
    ``lambda [u v 1]' = H [x y 1]'``, eq. 2.32; eq. 2.2 for the calibration's target plane), after
    Hartley's normalisation of both point sets (zero mean, mean distance sqrt(2)), solved by the
    SVD: ``h`` is the right singular vector of the smallest singular value. Batched because the
    dot detection fits one homography per candidate point order.

    Parameters
    ----------
    source_xy : array_like, shape (N, 2)
        Planar source points (x, y) (a target or object plane, z = 0), any unit (m).
    target_uv : array_like, shape (B, N, 2)
        Target (image) points, pixels, row i corresponding to source point i; N >= 4.

    Returns
    -------
    H : numpy.ndarray, shape (B, 3, 3)
        Homographies mapping homogeneous source points to target points, scaled to unit Frobenius
        norm with the sign that makes the homogeneous scale w of the source points' images
        positive on average.
    degenerate : numpy.ndarray of bool, shape (B,)
        True where the solution is not unique (collinear or coincident points, three of four
        collinear, ...).
    """
    source_xy = np.asarray(source_xy, dtype=float)
    target_uv = np.asarray(target_uv, dtype=float)
    count = source_xy.shape[0]
    T_source = _normalizing_similarity(source_xy)
    T_target = _normalizing_similarity(target_uv)
    m = _apply_similarity(T_source, source_xy)                 # (N, 2)
    p = _apply_similarity(T_target, target_uv)                 # (B, N, 2)
    batch = target_uv.shape[0]
    X = np.concatenate([m, np.ones((count, 1))], axis=1)        # (N, 3)
    A = np.zeros((batch, 2 * count, 9))
    # Eq. 2.33: [X' 0 -u X'; 0 X' -v X'] h = 0 for each point.
    A[:, 0::2, 0:3] = X
    A[:, 0::2, 6:9] = -p[..., 0:1] * X
    A[:, 1::2, 3:6] = X
    A[:, 1::2, 6:9] = -p[..., 1:2] * X
    _, s, Vt = np.linalg.svd(A)
    H_normalized = Vt[:, -1, :].reshape(batch, 3, 3)
    H = np.linalg.solve(T_target, H_normalized @ T_source)     # T_target^-1 Hn T_source
    H /= np.linalg.norm(H, axis=(1, 2), keepdims=True)
    w = np.concatenate([source_xy, np.ones((count, 1))], axis=1) @ np.swapaxes(H[:, 2:3, :], 1, 2)
    H *= np.where(w.mean(axis=(1, 2)) < 0, -1.0, 1.0)[:, None, None]
    # Unique solution <=> a one-dimensional null space: the 8th singular value is not ~0
    # (for N = 4 the 9th is exactly 0; with collinear points the 8th vanishes too).
    degenerate = s[:, 7] <= HOMOGRAPHY_DEGENERATE_RTOL ** 0.5 * s[:, 0]
    # A (near-)singular H maps the plane onto a line: e.g. three collinear image points of four.
    h_singular = np.linalg.svd(H_normalized, compute_uv=False)
    degenerate |= h_singular[:, 2] <= HOMOGRAPHY_DEGENERATE_RTOL ** 0.5 * h_singular[:, 0]
    degenerate |= _collinear(target_uv)
    degenerate |= bool(_collinear(source_xy))
    return H, degenerate


def fit_homography(source_xy, target_uv, refine=False, error=ValueError):
    """The homography H (3, 3) with ``lambda [u v 1]' = H [x y 1]'`` from N >= 4 correspondences.

    The one homography solver of the package: the calibration's plane-to-image homography of
    Zhang's closed form (thesis section 2.2, eq. 2.2, ``H = l K [r1 r2 t]``; the thesis estimates
    it "by the method described in [15]", Zhang's: the DLT, then the maximum-likelihood
    refinement) and the grasp specification's object-to-image homography (section 2.3, eqs.
    2.32-2.33, which gives the pen's end point y_r; results in section 3.2). The normalised DLT
    is :func:`fit_homography_batch`; ``refine`` then minimises the geometric error in the target
    (image) plane, ``sum |apply_homography(H, x_i) - u_i|^2``, by Levenberg-Marquardt over the
    8 entries of H with ``H[2, 2] = 1`` (what ``cv2.findHomography(..., 0)`` computes; the
    tests compare the two).

    Parameters
    ----------
    source_xy : array_like, shape (N, 2)
        Planar source points, any unit (m).
    target_uv : array_like, shape (N, 2)
        Corresponding target (image) points, pixels.
    refine : bool
        Refine on the geometric error (Zhang's maximum-likelihood H; exact data are already exact).
    error : type
        The exception raised for bad input (e.g. the calibration's ``DegenerateViewsError``).

    Returns
    -------
    numpy.ndarray, shape (3, 3)
        H of unit Frobenius norm, its sign such that w > 0 on the source points on average.

    Raises
    ------
    error
        Mismatched shapes, fewer than 4 points, non-finite values, or a degenerate (collinear,
        coincident) configuration whose homography is not unique.
    """
    source_xy = np.asarray(source_xy, dtype=float)
    target_uv = np.asarray(target_uv, dtype=float)
    if source_xy.ndim != 2 or source_xy.shape[1] != 2:
        raise error(f"homography: source points must have shape (N, 2), got {source_xy.shape}")
    if target_uv.shape != source_xy.shape:
        raise error(f"homography: target points must have shape {source_xy.shape} to match the source points, "
                    f"got {target_uv.shape}")
    if source_xy.shape[0] < 4:
        raise error(f"homography: needs at least 4 point correspondences, got {source_xy.shape[0]}")
    if not (np.isfinite(source_xy).all() and np.isfinite(target_uv).all()):
        raise error("homography: the points must be finite (no NaN: drop missing points first)")
    H, degenerate = fit_homography_batch(source_xy, target_uv[None])
    if degenerate[0]:
        raise error("homography: degenerate point configuration: the points are collinear or coincide (or three "
                    "of four are), so the homography is not unique")
    H = H[0]
    if refine and abs(H[2, 2]) > 1e-12:
        def residual(h):
            return (apply_homography(np.append(h, 1.0).reshape(3, 3), source_xy) - target_uv).ravel()
        solution = least_squares(residual, (H / H[2, 2]).ravel()[:8], method="lm", xtol=1e-12, ftol=1e-12)
        if np.all(np.isfinite(solution.x)):
            H_refined = np.append(solution.x, 1.0).reshape(3, 3)
            H_refined /= np.linalg.norm(H_refined)
            w = np.column_stack([source_xy, np.ones(len(source_xy))]) @ H_refined[2]
            H = -H_refined if w.mean() < 0 else H_refined
    return H


def apply_homography(H, xy):
    """Map planar points xy (M, 2) through H (3, 3) (eq. 2.32); returns (M, 2), NaN where w = 0."""
    xy = np.atleast_2d(np.asarray(xy, dtype=float))
    q = np.concatenate([xy, np.ones((xy.shape[0], 1))], axis=1) @ np.asarray(H, dtype=float).T
    with np.errstate(divide="ignore", invalid="ignore"):
        uv = q[:, :2] / q[:, 2:3]
    uv[~np.isfinite(uv).all(axis=1)] = np.nan
    return uv
