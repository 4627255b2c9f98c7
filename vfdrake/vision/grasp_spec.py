"""Grasp end-point specification y_r in image space (thesis section 2.3, eqs. 2.32-2.33).

The thesis computes the image-space goal ``y_r`` of the gripper features from planar models of
the object and of the gripper *in the aligned (grasp) pose*, both in one object-centred frame O:

1. the homography ``H`` that maps the object's planar model points (x, y, z = 0) to their measured
   image points, ``lambda x_i = H X_i`` (eq. 2.32), by the linear system of eq. 2.33 solved with
   the SVD (here the *normalised* DLT: both point sets are first moved to zero mean and mean
   distance sqrt(2), which makes the SVD well conditioned);
2. the gripper's model points mapped through the same ``H``: their images are ``y_r``.

This is :func:`grasp_reference_planar`. It is exact only when the gripper's points lie in the
object's plane z = 0. When they lie off it (the default models: the gripper's dots in the aligned
grasp pose are 12-14 cm above the pen's dotted top face) the object pose is needed, and the
gripper's 3-D model points are projected with the camera model:

* :func:`grasp_reference_from_pose` (one camera): the object pose X_CO from the homography and K
  (the decomposition of Zhang's method, thesis section 2.2), refined on the reprojection error.
  With ``normal_prior_C`` it instead takes both planar pose solutions
  (:func:`planar_pose_candidates`, IPPE: the true pose and its mirror tilt) and keeps the one
  whose normal agrees with the prior (:func:`select_pose_by_normal`); with
  ``constrain_normal=True`` it takes the normal as known and fits only the rotation about it
  and the translation.
* :func:`grasp_reference_stereo` (both calibrated cameras, :func:`fit_object_pose_stereo`):
  triangulation of the object points, Kabsch fit of the model in the base frame, LM refinement
  on the reprojection error in both images; ``normal_prior_W`` again fixes the normal.

Conditioning, and which to use: a small, distant pattern fixes its tilt poorly, and the lever
arm of off-plane gripper points amplifies the tilt error. For the pen (4 dots over 12.5 x 1.8 cm,
~2 m from the cameras) with ~0.15 px centroid errors, measured on rendered station images
(``vfdrake bench vision``, 12 pen poses, largest error over gripper points and cameras): the
homography pose flips to the mirror tilt (up to ~70 px); the normal prior alone removes the
flips but leaves ~5 px of tilt error; stereo without the prior ~2.7 px; with the normal
constrained to the table's up direction: one camera <= ~0.5 px, stereo <= ~0.23 px (noise-free
and with sigma = 2 gray levels alike). **The grasp should use** :func:`grasp_reference_stereo`
with ``normal_prior_W`` = the table's up direction in the base frame (the pen lies flat on the
calibrated table); :func:`grasp_reference_from_pose` with ``normal_prior_C = R_CB @ up_B`` and
``constrain_normal=True`` is the one-camera fallback. The planar method remains right whenever
the gripper points are (nearly) in the object plane.

The DLT is written by hand because it is the thesis's eq. 2.33 and because
:mod:`vfdrake.vision.detection` needs it batched over many candidate point orders; it is the
package's one homography solver, :func:`vfdrake.geometry.fit_homography` (shared with Zhang's
calibration; ``fit_homography_batch`` and ``apply_homography`` are re-exported here), and
``tests/test_geometry.py`` checks it against ``cv2.findHomography``.
"""
from __future__ import annotations

from typing import NamedTuple

import cv2
import numpy as np
from scipy.optimize import least_squares
from scipy.spatial.transform import Rotation

from ..camera import distortion_coefficients, normalize_pixels, project_points
from ..geometry import (HOMOGRAPHY_DEGENERATE_RTOL, apply_homography, fit_homography_batch, invert_pose, make_pose,
                        orthonormalize, transform_points)
from ..geometry import fit_homography as _fit_homography

__all__ = [
    "fit_homography", "fit_homography_batch", "apply_homography", "homography_rms_px",
    "pose_from_homography", "planar_orientation", "grasp_reference_planar",
    "grasp_reference_from_pose", "PoseCandidate", "planar_pose_candidates", "select_pose_by_normal",
    "fit_object_pose_stereo", "grasp_reference_stereo",
]

#: Relative singular-value level below which point sets count as degenerate (the homography's).
_DEGENERATE_RTOL = HOMOGRAPHY_DEGENERATE_RTOL


def fit_homography(model_xy, image_uv):
    """Homography H (3, 3) from planar model points to image points, normalised DLT (eq. 2.33).

    :func:`vfdrake.geometry.fit_homography` (the package's one homography solver, shared with
    the calibration) after the planar model check.

    Parameters
    ----------
    model_xy : array_like, shape (N, 2) or (N, 3)
        Planar model points; with 3 columns the z column must be 0 (object plane, eq. 2.32).
    image_uv : array_like, shape (N, 2)
        Corresponding image points, pixels.

    Returns
    -------
    numpy.ndarray, shape (3, 3)
        H with ``lambda [u v 1]' = H [x y 1]'``, unit Frobenius norm, w > 0 on the model points.

    Raises
    ------
    ValueError
        Fewer than 4 points, mismatched shapes, non-finite values, or a degenerate
        (collinear) configuration.
    """
    return _fit_homography(_planar_model(model_xy, "model_xy"), image_uv)


def _planar_model(points, name):
    points = np.asarray(points, dtype=float)
    if points.ndim != 2 or points.shape[1] not in (2, 3):
        raise ValueError(f"{name} must have shape (N, 2) or (N, 3), got {points.shape}")
    if points.shape[1] == 3:
        if np.abs(points[:, 2]).max(initial=0.0) > 1e-12:
            raise ValueError(f"{name} has points off the plane z = 0; the homography method "
                             "(eq. 2.32) needs planar points: use grasp_reference_from_pose with K")
        points = points[:, :2]
    return points


def homography_rms_px(H, model_xy, image_uv):
    """RMS reprojection distance (px) of model points through H against image points (N, 2)."""
    residual = apply_homography(H, _planar_model(model_xy, "model_xy")) - np.asarray(image_uv, float)
    return float(np.sqrt(np.mean(np.sum(residual ** 2, axis=1))))


def planar_orientation(X_CO):
    """Sign of det(H) for an object pose X_CO (4, 4): +1 if the object's z axis points away from
    the camera (r3 . t > 0), -1 if towards it (e.g. a board frame whose z is the outward normal)."""
    X_CO = np.asarray(X_CO, dtype=float)
    return 1 if float(X_CO[:3, 2] @ X_CO[:3, 3]) > 0 else -1


def pose_from_homography(K, H):
    """Object pose X_CO (4, 4) from a plane-to-image homography and intrinsics K (3, 3).

    Uses ``K^-1 H = lambda [r1 r2 t]`` (the decomposition of Zhang's method, thesis section 2.2),
    with ``lambda`` fixed by ``|r1| = 1`` and the sign that puts the object in front of the
    camera (t_z > 0); the rotation is projected onto SO(3) with the SVD.
    """
    M = np.linalg.solve(np.asarray(K, dtype=float), np.asarray(H, dtype=float))
    scale = 2.0 / (np.linalg.norm(M[:, 0]) + np.linalg.norm(M[:, 1]))
    M = M * scale
    if M[2, 2] < 0:
        M = -M
    r1, r2, t = M[:, 0], M[:, 1], M[:, 2]
    R = orthonormalize(np.column_stack([r1, r2, np.cross(r1, r2)]))
    return make_pose(R, t)


def grasp_reference_planar(object_model_xy, object_image_uv, gripper_model_xy):
    """Image-space goal y_r of planar gripper points (thesis eqs. 2.32-2.33), one camera.

    Parameters
    ----------
    object_model_xy : array_like, shape (N, 2) or (N, 3) with z = 0
        Object model points in the object-centred frame O, metres, N >= 4.
    object_image_uv : array_like, shape (N, 2)
        Their measured image points, pixels.
    gripper_model_xy : array_like, shape (M, 2) or (M, 3) with z = 0
        Gripper feature points in the aligned pose, expressed in O, in the object's plane.

    Returns
    -------
    numpy.ndarray, shape (M, 2)
        y_r for this camera, pixels.

    Raises
    ------
    ValueError
        See :func:`fit_homography`; also when a gripper point is off the plane z = 0.
    """
    H = fit_homography(object_model_xy, object_image_uv)
    return apply_homography(H, _planar_model(gripper_model_xy, "gripper_model_xy"))


class PoseCandidate(NamedTuple):
    """One pose hypothesis of a planar object in a camera.

    Attributes
    ----------
    X_CO : numpy.ndarray, shape (4, 4)
        Object frame O in the camera frame C.
    rms_px : float
        RMS reprojection error of the object's model points, pixels.
    """

    X_CO: np.ndarray
    rms_px: float


def _dist_coeffs(dist):
    """OpenCV's 5-vector [k1, k2, p1, p2, k3] of ``dist`` (any prefix; None: zeros), for ``cv2.solvePnP*``."""
    return distortion_coefficients(dist)


def _rms_px(K, X_CO, points_O, image_uv, dist):
    residual = project_points(K, invert_pose(X_CO), points_O, dist=dist) - image_uv
    return float(np.sqrt(np.mean(np.sum(residual ** 2, axis=1))))


def _unit(vector, name):
    n = np.asarray(vector, dtype=float).reshape(3)
    norm = np.linalg.norm(n)
    if not (np.isfinite(n).all() and norm > 0):
        raise ValueError(f"{name} must be a finite non-zero 3-vector, got {vector!r}")
    return n / norm


def _frame_with_z(normal, x_hint):
    """Rotation (3, 3) whose z column is ``normal`` and whose x column is ``x_hint`` made
    perpendicular to it (any perpendicular direction if ``x_hint`` is parallel to ``normal``)."""
    z = _unit(normal, "normal")
    x = np.asarray(x_hint, dtype=float) - (np.asarray(x_hint, dtype=float) @ z) * z
    if np.linalg.norm(x) < 1e-9:
        x = np.cross(z, [1.0, 0.0, 0.0] if abs(z[0]) < 0.9 else [0.0, 1.0, 0.0])
    x /= np.linalg.norm(x)
    return np.column_stack([x, np.cross(z, x), z])


def _fit_pose_with_normal(X_AO, normal_A, residual_of_pose):
    """Least-squares pose X_AO with its z axis fixed to ``normal_A``: 4 parameters (rotation
    about the normal, translation), Levenberg-Marquardt from the given pose."""
    R0 = _frame_with_z(normal_A, X_AO[:3, 0])
    t0 = X_AO[:3, 3].copy()

    def pose(x):
        c, s = np.cos(x[0]), np.sin(x[0])
        Rz = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        return make_pose(R0 @ Rz, t0 + x[1:])

    fit = least_squares(lambda x: residual_of_pose(pose(x)), np.zeros(4), method="lm",
                        x_scale=np.array([1e-2, 1e-3, 1e-3, 1e-3]))
    return pose(fit.x) if np.isfinite(fit.x).all() else pose(np.zeros(4))


def _check_points(K, object_model_xy, object_image_uv, gripper_model_points):
    K = np.asarray(K, dtype=float)
    model_xy = _planar_model(object_model_xy, "object_model_xy")
    image_uv = np.asarray(object_image_uv, dtype=float)
    if gripper_model_points is None:
        return K, model_xy, image_uv, None
    gripper = np.asarray(gripper_model_points, dtype=float)
    if gripper.ndim != 2 or gripper.shape[1] != 3:
        raise ValueError(f"gripper_model_points must have shape (M, 3), got {gripper.shape}")
    return K, model_xy, image_uv, gripper


def planar_pose_candidates(K, object_model_xy, object_image_uv, dist=None, refine=True):
    """Both pose solutions X_CO of a planar object seen by one camera (IPPE), best fit first.

    A planar pattern in one image is explained almost equally well by the true pose and by its
    *mirror tilt* (the plane tilted the other way about an axis parallel to the image plane);
    under weak perspective the two are exactly equivalent, so for a small or distant pattern
    image noise decides between them. ``cv2.solvePnPGeneric`` with ``SOLVEPNP_IPPE`` returns
    both; each is then refined by Levenberg-Marquardt on the pixel reprojection error
    (``cv2.solvePnPRefineLM``). Pick one with :func:`select_pose_by_normal`.

    Parameters
    ----------
    K : array_like, shape (3, 3)
    object_model_xy : array_like, shape (N, 2) or (N, 3) with z = 0
        Planar object model points in O, metres, N >= 4.
    object_image_uv : array_like, shape (N, 2)
        Measured image points, pixels.
    dist : sequence of float, optional
        Lens distortion [k1, k2, p1, p2, k3] (or a prefix; None: an ideal pinhole), the whole
        vector used: the image points are raw (distorted) pixels.
    refine : bool

    Returns
    -------
    list of PoseCandidate
        Usually two, sorted by ``rms_px``.

    Raises
    ------
    ValueError
        As :func:`fit_homography` (too few, non-finite or collinear points).
    """
    K, model_xy, image_uv, _ = _check_points(K, object_model_xy, object_image_uv, None)
    fit_homography(model_xy, normalize_pixels(K, image_uv, dist))   # validates the point sets
    object_points = np.column_stack([model_xy, np.zeros(len(model_xy))])
    coeffs = _dist_coeffs(dist)
    uv = image_uv.reshape(-1, 1, 2)
    _, rvecs, tvecs, _ = cv2.solvePnPGeneric(object_points, uv, K, coeffs, flags=cv2.SOLVEPNP_IPPE)
    candidates = []
    for rvec, tvec in zip(rvecs, tvecs):
        rvec, tvec = np.asarray(rvec, float).reshape(3, 1), np.asarray(tvec, float).reshape(3, 1)
        if refine:
            rvec, tvec = cv2.solvePnPRefineLM(object_points, uv, K, coeffs, rvec.copy(), tvec.copy())
        if not (np.isfinite(rvec).all() and np.isfinite(tvec).all()):
            continue
        X_CO = make_pose(cv2.Rodrigues(rvec)[0], tvec.ravel())
        candidates.append(PoseCandidate(X_CO, _rms_px(K, X_CO, object_points, image_uv, dist)))
    if not candidates:  # not expected; fall back on the homography decomposition
        X_CO = pose_from_homography(np.eye(3), fit_homography(model_xy, normalize_pixels(K, image_uv, dist)))
        candidates.append(PoseCandidate(X_CO, _rms_px(K, X_CO, object_points, image_uv, dist)))
    return sorted(candidates, key=lambda c: c.rms_px)


def select_pose_by_normal(candidates, normal_prior_C):
    """Index of the candidate whose object normal z_O (``X_CO[:3, 2]``) is closest to a prior.

    For a pen lying on the table the prior is the table's up direction in the camera frame from
    the calibration, ``R_CB @ [0, 0, 1]`` (``R_CB = X_BC[:3, :3].T``), with O's z axis the
    outward normal of the pen's dotted top face.
    """
    n = _unit(normal_prior_C, "normal_prior_C")
    return int(np.argmax([c.X_CO[:3, 2] @ n for c in candidates]))


def grasp_reference_from_pose(K, object_model_xy, object_image_uv, gripper_model_points, dist=None,
                              refine=True, normal_prior_C=None, constrain_normal=False):
    """y_r of 3-D gripper points via the object pose estimated in one camera.

    Parameters
    ----------
    K : array_like, shape (3, 3)
        Intrinsics (OpenCV pixel convention).
    object_model_xy : array_like, shape (N, 2) or (N, 3) with z = 0
        Planar object model points in O, metres, N >= 4.
    object_image_uv : array_like, shape (N, 2)
        Measured image points, pixels.
    gripper_model_points : array_like, shape (M, 3)
        Gripper feature points in the aligned pose, expressed in O, metres; they may lie off the
        object's plane (e.g. in a parallel plane z = const).
    dist : sequence of float, optional
        Lens distortion [k1, k2, p1, p2, k3] (or a prefix; None: an ideal pinhole); the image
        points are undistorted with all of it before the homography.
    refine : bool
        Refine X_CO by Levenberg-Marquardt on the pixel reprojection error. Without it the pose
        comes from the linear decomposition of the homography (or the raw IPPE solution).
    normal_prior_C : array_like, shape (3,), optional
        Prior direction of the object's normal z_O in the camera frame. Without it the pose is
        the decomposition of the homography, refined; with it both planar solutions
        (:func:`planar_pose_candidates`) are considered and the one whose normal agrees with
        the prior is used (:func:`select_pose_by_normal`), which removes the mirror-tilt flips
        of small, distant patterns.
    constrain_normal : bool
        With ``normal_prior_C``: take the normal as known (e.g. a pen lying flat on a calibrated
        table) and fit only the rotation about it and the translation (4 parameters, LM on the
        reprojection error). This removes the poorly observed tilt, whose error the lever arm
        of off-plane gripper points amplifies.

    Returns
    -------
    y_r : numpy.ndarray, shape (M, 2)
        Gripper points projected into the image, pixels.
    X_CO : numpy.ndarray, shape (4, 4)
        Estimated object pose in the camera frame.
    """
    K, model_xy, image_uv, gripper = _check_points(K, object_model_xy, object_image_uv, gripper_model_points)
    if constrain_normal and normal_prior_C is None:
        raise ValueError("constrain_normal needs normal_prior_C")
    if normal_prior_C is not None:
        candidates = planar_pose_candidates(K, model_xy, image_uv, dist, refine)
        X_CO = candidates[select_pose_by_normal(candidates, normal_prior_C)].X_CO
        if constrain_normal:
            object_points = np.column_stack([model_xy, np.zeros(len(model_xy))])
            X_CO = _fit_pose_with_normal(
                X_CO, normal_prior_C,
                lambda X: (project_points(K, invert_pose(X), object_points, dist=dist) - image_uv).ravel())
        return project_points(K, invert_pose(X_CO), gripper, dist=dist), X_CO
    normalized = normalize_pixels(K, image_uv, dist)
    H_normalized = fit_homography(model_xy, normalized)
    X_CO = pose_from_homography(np.eye(3), H_normalized)
    if refine:
        object_points = np.column_stack([model_xy, np.zeros(len(model_xy))])
        rvec, _ = cv2.Rodrigues(X_CO[:3, :3])
        ok, rvec, tvec = cv2.solvePnP(object_points, image_uv.reshape(-1, 1, 2), K, _dist_coeffs(dist),
                                      rvec=rvec, tvec=X_CO[:3, 3].reshape(3, 1).copy(),
                                      useExtrinsicGuess=True, flags=cv2.SOLVEPNP_ITERATIVE)
        if ok and np.isfinite(rvec).all() and np.isfinite(tvec).all():
            X_CO = make_pose(cv2.Rodrigues(rvec)[0], tvec.ravel())
    y_r = project_points(K, invert_pose(X_CO), gripper, dist=dist)
    return y_r, X_CO


def _as_list(value, count, name):
    if value is None:
        return [None] * count
    if len(value) != count:
        raise ValueError(f"{name} must have one entry per camera ({count}), got {len(value)}")
    return list(value)


def fit_object_pose_stereo(K, X_WC, object_model_points, image_uv, dist=None, refine=True,
                           normal_prior_W=None):
    """Object pose X_WO from its points seen by two (or more) calibrated cameras.

    1. Triangulate every model point measured in cameras 1 and 2
       (:func:`vfdrake.vision.triangulation.triangulate_points`, Gauss-Newton refined);
    2. fit the rigid pose of the model onto the triangulated points (Kabsch / orthogonal
       Procrustes, ``scipy.spatial.transform.Rotation.align_vectors``);
    3. optionally refine the pose by Levenberg-Marquardt (``scipy.optimize.least_squares``) on
       the pixel reprojection error of the model points in every camera (NaN rows skipped).

    Unlike one camera, two views fix the object's tilt by triangulation, so there is no
    mirror-tilt ambiguity and the model need not be planar.

    Parameters
    ----------
    K : sequence of (3, 3)
        Intrinsics per camera (C >= 2).
    X_WC : sequence of (4, 4)
        Camera poses in the world / robot base frame (from the calibration).
    object_model_points : array_like, shape (N, 3)
        Object model points in O, metres (N >= 3, not collinear).
    image_uv : sequence of (N, 2)
        Measured image points per camera, pixels; NaN rows for points not measured.
    dist : sequence of sequences of float, optional
        Per camera the lens distortion [k1, k2, p1, p2, k3] (or a prefix; None: an ideal pinhole).
    refine : bool
    normal_prior_W : array_like, shape (3,), optional
        If given, the object's z axis is taken as known in the world frame (e.g. the table's up
        direction for a pen lying on it) and only the rotation about it and the translation are
        fitted (4 parameters, LM on the reprojection error in every camera, whatever ``refine``),
        starting from the Kabsch pose.

    Returns
    -------
    X_WO : numpy.ndarray, shape (4, 4)
    rms_px : float
        RMS reprojection error over every measured point in every camera.

    Raises
    ------
    ValueError
        Fewer than two cameras, mismatched shapes, or fewer than 3 non-collinear points
        triangulated.
    """
    from .triangulation import triangulate_points

    count = len(K)
    if count < 2 or len(X_WC) != count or len(image_uv) != count:
        raise ValueError(f"need K, X_WC and image_uv for the same C >= 2 cameras, got {len(K)}, "
                         f"{len(X_WC)}, {len(image_uv)}")
    dist = _as_list(dist, count, "dist")
    model = np.asarray(object_model_points, dtype=float)
    if model.ndim != 2 or model.shape[1] != 3:
        raise ValueError(f"object_model_points must have shape (N, 3), got {model.shape}")
    uv = [np.asarray(u, dtype=float).reshape(-1, 2) for u in image_uv]
    if any(u.shape != (model.shape[0], 2) for u in uv):
        raise ValueError(f"every image_uv must have shape ({model.shape[0]}, 2)")
    K = [np.asarray(k, dtype=float) for k in K]
    X_WC = [np.asarray(x, dtype=float) for x in X_WC]
    tri = triangulate_points(K[0], X_WC[0], uv[0], K[1], X_WC[1], uv[1], dist[0], dist[1], refine=True)
    use = tri.valid
    if use.sum() < 3:
        raise ValueError(f"only {int(use.sum())} object points triangulated; need >= 3")
    centred = model[use] - model[use].mean(axis=0)
    s = np.linalg.svd(centred, compute_uv=False)
    if s[1] <= _DEGENERATE_RTOL ** 0.5 * max(s[0], 1e-300):
        raise ValueError("the triangulated object points are collinear: the pose is not unique")
    p_W = tri.p_W[use]
    rotation, _ = Rotation.align_vectors(p_W - p_W.mean(axis=0), centred)
    R = rotation.as_matrix()
    X_WO = make_pose(R, p_W.mean(axis=0) - R @ model[use].mean(axis=0))

    def residual_of_pose(X):
        p = transform_points(X, model)
        return np.concatenate([(project_points(k, x_wc, p, dist=d) - u)[np.isfinite(u).all(axis=1)].ravel()
                               for k, x_wc, u, d in zip(K, X_WC, uv, dist)])

    def perturbed(x):
        return make_pose(Rotation.from_rotvec(x[:3]).as_matrix() @ X_WO[:3, :3], X_WO[:3, 3] + x[3:])

    if normal_prior_W is not None:
        X_WO = _fit_pose_with_normal(X_WO, normal_prior_W, residual_of_pose)
    elif refine:
        fit = least_squares(lambda x: residual_of_pose(perturbed(x)), np.zeros(6), method="lm",
                            x_scale=np.array([1e-2] * 3 + [1e-3] * 3))
        if np.isfinite(fit.x).all():
            X_WO = perturbed(fit.x)
    r = residual_of_pose(X_WO)
    return X_WO, float(np.sqrt(2.0 * np.mean(r ** 2)))


def grasp_reference_stereo(K, X_WC, object_model_points, image_uv, gripper_model_points, dist=None,
                           refine=True, normal_prior_W=None):
    """y_r in every camera from the object pose fitted in both calibrated cameras.

    The object pose X_WO comes from :func:`fit_object_pose_stereo`; the gripper's aligned-pose
    points (in O) are mapped to the world and projected with each camera's calibration.

    Parameters
    ----------
    K, X_WC, object_model_points, image_uv, dist, refine, normal_prior_W
        As in :func:`fit_object_pose_stereo`.
    gripper_model_points : array_like, shape (M, 3)
        Gripper feature points in the aligned pose, expressed in O, metres.

    Returns
    -------
    y_r : numpy.ndarray, shape (C, M, 2)
        Pixels, per camera.
    X_WO : numpy.ndarray, shape (4, 4)
    """
    gripper = np.asarray(gripper_model_points, dtype=float)
    if gripper.ndim != 2 or gripper.shape[1] != 3:
        raise ValueError(f"gripper_model_points must have shape (M, 3), got {gripper.shape}")
    X_WO, _ = fit_object_pose_stereo(K, X_WC, object_model_points, image_uv, dist, refine, normal_prior_W)
    p_W = transform_points(X_WO, gripper)
    dist = _as_list(dist, len(K), "dist")
    y_r = np.stack([project_points(np.asarray(k, float), np.asarray(x, float), p_W, dist=d)
                    for k, x, d in zip(K, X_WC, dist)])
    return y_r, X_WO
