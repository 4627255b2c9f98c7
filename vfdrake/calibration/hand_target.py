"""Hand-target (and hand-eye) calibration by Tsai-Lenz, AX = XB (thesis section 2.2, step 2).

Implements eqs. (2.5)-(2.7) of the thesis. Both robot setups are one equation. Write the
projection chain as ``X_CT_i = X_CR A_i X_ST`` (see :mod:`vfdrake.calibration.observations`):

* eye-to-hand (the thesis: cameras fixed, target on the gripper): ``A_i = X_BG_i``, ``X_ST = X_GT``,
  ``X_RC = X_BC``;
* eye-in-hand (camera on the gripper, target fixed): ``A_i = X_GB_i = X_BG_i^-1``, ``X_ST = X_BT``,
  ``X_RC = X_GC`` (the classic hand-eye transform).

Since ``X_RC = A_i X_ST X_TC_i`` is the same for all views i, any two views give
``(A_j^-1 A_i) X_ST = X_ST (X_CT_j^-1 X_CT_i)``, i.e. eq. (2.5) ``A X = X B`` with the robot motion
as A, the measured target motion as B and ``X = X_ST``. (The thesis writes the same relation
for ``X = T_g^t = X_TG`` with the roles of A and B exchanged, eq. 2.6.)

The rotation part uses Tsai and Lenz's modified Rodrigues vectors ``P = 2 sin(theta/2) n``
(eq. 2.7 and the equation below it) and is hand-written because the thesis contributes it;
OpenCV's ``cv2.calibrateHandEye`` / ``cv2.calibrateRobotWorldHandEye`` are used for comparison in
:mod:`vfdrake.calibration.opencv_reference`.
"""
from __future__ import annotations

import numpy as np

from ..geometry import (invert_pose, make_pose, orthonormalize, rotation_from_rotvec,
                        rotvec_from_rotation, skew)
from .observations import NotEnoughViewsError, ObservationFormatError, RankDeficientPosesError

__all__ = [
    "tsai_lenz", "check_rotation_diversity", "average_poses", "hand_target_calibration",
    "eye_to_hand_calibration", "eye_in_hand_calibration",
]


def _modified_rodrigues(R):
    """Tsai-Lenz vector P = 2 sin(theta/2) n (3,) of a rotation matrix (3, 3)."""
    rotvec = rotvec_from_rotation(R)
    theta = np.linalg.norm(rotvec)
    if theta < 1e-12:
        return np.zeros(3)
    return 2.0 * np.sin(theta / 2.0) * rotvec / theta


def check_rotation_diversity(relative_rotations, min_rotation_deg=2.0, min_axis_angle_deg=5.0,
                             name="robot poses"):
    """Raise :class:`RankDeficientPosesError` unless the motions have >= 2 non-parallel rotation axes.

    AX = XB determines X only if at least two relative rotations have non-parallel axes
    (thesis, after eq. 2.7: "at least two such equations are needed").

    Parameters
    ----------
    relative_rotations : array_like, shape (P, 3, 3)
        Relative rotations between pairs of views (e.g. of the gripper).
    min_rotation_deg : float
        Rotations smaller than this carry no axis information and are ignored.
    min_axis_angle_deg : float
        Two axes count as non-parallel when they differ by at least this angle.

    Returns
    -------
    float
        The spread of the axes in degrees (the angle of two axes with the same scatter).
    """
    axes = []
    for R in np.asarray(relative_rotations, dtype=float):
        rotvec = rotvec_from_rotation(R)
        theta = np.linalg.norm(rotvec)
        if np.degrees(theta) >= min_rotation_deg:
            axes.append(rotvec / theta)
    if len(axes) < 2:
        raise RankDeficientPosesError(
            f"{name}: poses without enough rotation diversity: {len(axes)} relative rotation(s) "
            f"larger than {min_rotation_deg} deg; AX = XB needs at least 2 with non-parallel axes. "
            "Rotate the gripper (about at least two different axes) between views.")
    axes = np.array(axes)
    scatter = axes.T @ axes
    eigenvalues = np.sort(np.linalg.eigvalsh(scatter))[::-1]
    # Two unit axes at angle phi give eigenvalues 1 +- cos(phi): ratio tan^2(phi/2).
    ratio = max(eigenvalues[1], 0.0) / eigenvalues[0]
    spread_deg = float(np.degrees(2.0 * np.arctan(np.sqrt(ratio))))
    if spread_deg < min_axis_angle_deg:
        raise RankDeficientPosesError(
            f"{name}: poses without enough rotation diversity: all relative rotation axes are "
            f"parallel to within {spread_deg:.2f} deg (need >= {min_axis_angle_deg} deg, i.e. fewer "
            "than 2 non-parallel axes), so AX = XB is rank deficient. Add poses rotated about a "
            "different axis.")
    return spread_deg


def _tsai_lenz_once(A, B):
    rows, rhs = [], []
    for A_k, B_k in zip(A, B):
        Pa = _modified_rodrigues(A_k[:3, :3])
        Pb = _modified_rodrigues(B_k[:3, :3])
        # R_X Pb = Pa and the Cayley form of R_X give Pa - Pb = g x (Pa + Pb),
        # g = tan(theta_x / 2) n_x, i.e. skew(Pa + Pb) g = Pb - Pa.
        rows.append(skew(Pa + Pb))
        rhs.append(Pb - Pa)
    g, *_ = np.linalg.lstsq(np.vstack(rows), np.concatenate(rhs), rcond=None)
    norm_g = np.linalg.norm(g)
    rotvec = np.zeros(3) if norm_g < 1e-15 else 2.0 * np.arctan(norm_g) * g / norm_g
    R_X = rotation_from_rotvec(rotvec)
    rows, rhs = [], []
    for A_k, B_k in zip(A, B):
        rows.append(A_k[:3, :3] - np.eye(3))
        rhs.append(R_X @ B_k[:3, 3] - A_k[:3, 3])
    t_X, *_ = np.linalg.lstsq(np.vstack(rows), np.concatenate(rhs), rcond=None)
    return make_pose(R_X, t_X)


def tsai_lenz(A, B, check_diversity=True, name="robot poses"):
    """Solve ``A_k X = X B_k`` for a rigid X by Tsai and Lenz's method (thesis eqs. 2.5-2.7).

    Rotation: least squares on ``skew(Pa + Pb) g = Pb - Pa`` with the modified Rodrigues
    vectors ``P = 2 sin(theta/2) n`` and ``g = tan(theta_x/2) n_x``. Translation: least squares on
    ``(R_A - I) t_x = R_x t_B - t_A``. The Gibbs vector g is singular at theta_x = 180 deg, so the
    problem is also solved for ``X' = X Q^-1`` (``A X' = X' (Q B Q^-1)``) with Q a half turn about
    x, y or z, and finally about the best estimate so far; the solution with the smallest
    rotation residual ``sum |R_A R_X - R_X R_B|`` is returned.

    Parameters
    ----------
    A, B : array_like, shape (P, 4, 4)
        Corresponding motions; P >= 2 with non-parallel rotation axes.
    check_diversity : bool
        Check the rotation axes of A first (raises :class:`RankDeficientPosesError`).

    Returns
    -------
    numpy.ndarray, shape (4, 4)
    """
    A = np.asarray(A, dtype=float)
    B = np.asarray(B, dtype=float)
    if A.shape != B.shape or A.ndim != 3 or A.shape[1:] != (4, 4):
        raise ObservationFormatError(f"AX = XB: A and B must both be (P, 4, 4), got {A.shape}, {B.shape}")
    if check_diversity:
        check_rotation_diversity(A[:, :3, :3], name=name)
    # The Gibbs vector g = tan(theta_x / 2) n_x is infinite at theta_x = 180 deg. Solve for
    # X' = X Q^-1 with Q in {I, 180 deg about x, y, z} (A X' = X' Q B Q^-1); one of them keeps
    # X' at most ~110 deg from the identity. Keep the solution with the smallest residual.
    best, best_residual = None, np.inf
    for Q_rotvec in ([0, 0, 0], [np.pi, 0, 0], [0, np.pi, 0], [0, 0, np.pi], None):
        if Q_rotvec is None:  # polish around the best solution found so far
            Q = make_pose(best[:3, :3])
        else:
            Q = make_pose(rotation_from_rotvec(Q_rotvec))
        B_prime = np.einsum("ij,pjk,kl->pil", Q, B, invert_pose(Q))
        X = _tsai_lenz_once(A, B_prime) @ Q
        residual = sum(np.linalg.norm(A_k[:3, :3] @ X[:3, :3] - X[:3, :3] @ B_k[:3, :3])
                       for A_k, B_k in zip(A, B))
        if residual < best_residual:
            best, best_residual = X, residual
    return best


def average_poses(poses):
    """Chordal mean of rigid poses (P, 4, 4): SVD-projected mean rotation, mean translation."""
    poses = np.asarray(poses, dtype=float)
    return make_pose(orthonormalize(poses[:, :3, :3].sum(axis=0)), poses[:, :3, 3].mean(axis=0))


def hand_target_calibration(X_CT, X_robot, name="robot poses"):
    """Initial ``X_ST`` and ``X_RC`` of one camera from per-view ``X_CT`` and robot motions ``A_i``.

    Parameters
    ----------
    X_CT : array_like, shape (N, 4, 4)
        Target pose in the camera per view (Zhang extrinsics); NaN rows are skipped.
    X_robot : array_like, shape (N, 4, 4)
        ``A_i`` of the chain ``X_CT_i = X_CR A_i X_ST``: ``X_BG_i`` (eye-to-hand) or ``X_GB_i``
        (eye-in-hand).

    Returns
    -------
    X_ST : numpy.ndarray, shape (4, 4)
        Target in its support frame (X_GT or X_BT).
    X_RC : numpy.ndarray, shape (4, 4)
        Camera in the reference frame (X_BC or X_GC), the chordal mean over the views.
    """
    X_CT = np.asarray(X_CT, dtype=float)
    X_robot = np.asarray(X_robot, dtype=float)
    if X_CT.shape != X_robot.shape:
        raise ObservationFormatError(
            f"hand-target: {len(X_CT)} camera poses but {len(X_robot)} robot poses")
    views = [i for i in range(len(X_CT)) if np.all(np.isfinite(X_CT[i]))]
    if len(views) < 3:
        raise NotEnoughViewsError(
            f"hand-target: {len(views)} usable views; AX = XB needs at least 3 robot poses")
    A, B = [], []
    for a in range(len(views)):
        for b in range(a + 1, len(views)):
            i, j = views[b], views[a]
            A.append(invert_pose(X_robot[j]) @ X_robot[i])
            B.append(invert_pose(X_CT[j]) @ X_CT[i])
    X_ST = tsai_lenz(np.array(A), np.array(B), name=name)
    X_RC = average_poses([X_robot[i] @ X_ST @ invert_pose(X_CT[i]) for i in views])
    return X_ST, X_RC


def eye_to_hand_calibration(X_CT, X_BG):
    """Target in gripper ``X_GT`` and camera in base ``X_BC`` (the thesis setup).

    Parameters
    ----------
    X_CT : array_like, shape (N, 4, 4)
        Target pose in the (fixed) camera per view.
    X_BG : array_like, shape (N, 4, 4)
        Gripper pose in the base per view.

    Returns
    -------
    (X_GT, X_BC) : two (4, 4) arrays
    """
    return hand_target_calibration(X_CT, X_BG, name="X_BG (eye-to-hand)")


def eye_in_hand_calibration(X_CT, X_BG):
    """Camera in gripper ``X_GC`` and target in base ``X_BT`` (camera on the gripper).

    Parameters
    ----------
    X_CT : array_like, shape (N, 4, 4)
        Target pose in the (moving) camera per view.
    X_BG : array_like, shape (N, 4, 4)
        Gripper pose in the base per view.

    Returns
    -------
    (X_GC, X_BT) : two (4, 4) arrays
    """
    X_BT, X_GC = hand_target_calibration(X_CT, invert_pose(np.asarray(X_BG, dtype=float)),
                                         name="X_BG (eye-in-hand)")
    return X_GC, X_BT
