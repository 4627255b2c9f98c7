"""Grasp end-point specification y_r in image space (thesis section 2.3, eqs. 2.32-2.33).

The thesis computes the image-space goal ``y_r`` of the gripper features from planar models of
the object and of the gripper *in the aligned (grasp) pose*, both in one object-centred frame O:

1. the homography ``H`` that maps the object's planar model points (x, y, z = 0) to their measured
   image points, ``lambda x_i = H X_i`` (eq. 2.32), by the linear system of eq. 2.33 solved with
   the SVD (here the *normalised* DLT: both point sets are first moved to zero mean and mean
   distance sqrt(2), which makes the SVD well conditioned);
2. the gripper's model points mapped through the same ``H``: their images are ``y_r``.

This is :func:`grasp_reference_planar`. It is exact only when the gripper's points lie in the
object's plane z = 0. When they lie in a parallel plane offset along z (a gripper face in front
of the pen's marker plane) or anywhere else in 3-D, use :func:`grasp_reference_from_pose`: it
decomposes ``H`` with the intrinsics K into the object pose X_CO (as in Zhang's calibration,
thesis section 2.2), optionally refines it by minimising the reprojection error
(``cv2.solvePnP``), and projects the 3-D gripper model points with the camera model.

Conditioning: both methods extrapolate from the object's points, so y_r errors grow with the
distance of the gripper points from the object pattern. The pose method also needs the plane's
tilt, which a small, distant pattern fixes poorly: with a 6 x 5 cm pattern at 1.8 m and 0.1 px
image noise, some noisy views flip to the mirror tilt and a 2 cm off-plane point moves by up
to ~7 px; at 1 m with 12 x 10 cm it stays within ~0.5 px. Prefer the planar method whenever the
gripper points are (nearly) in the object plane.

The DLT is written by hand because it is the thesis's eq. 2.33 and because
:mod:`vfdrake.vision.detection` needs it batched over many candidate point orders;
``tests/test_vision_grasp_spec.py`` cross-checks it against ``cv2.findHomography``.
"""
from __future__ import annotations

import cv2
import numpy as np

from ..camera import normalize_pixels, project_points
from ..geometry import invert_pose, make_pose, orthonormalize

__all__ = [
    "fit_homography", "fit_homography_batch", "apply_homography", "homography_rms_px",
    "pose_from_homography", "planar_orientation", "grasp_reference_planar",
    "grasp_reference_from_pose",
]

# Relative singular-value level below which point sets / DLT systems count as degenerate.
_DEGENERATE_RTOL = 1e-9


def _normalizing_transform(points):
    """Similarity T (..., 3, 3) moving points (..., N, 2) to zero mean and mean distance sqrt(2)."""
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


def _apply(T, points):
    """Apply similarity transforms T (..., 3, 3) to points (..., N, 2)."""
    return points @ np.swapaxes(T[..., :2, :2], -1, -2) + T[..., None, :2, 2]


def _collinear(points):
    """True where the points (..., N, 2) are (numerically) collinear or coincident."""
    centred = points - points.mean(axis=-2, keepdims=True)
    s = np.linalg.svd(centred, compute_uv=False)
    return s[..., 1] <= _DEGENERATE_RTOL ** 0.5 * np.maximum(s[..., 0], 1e-300)


def fit_homography_batch(model_xy, image_uv):
    """Normalised DLT homographies (eq. 2.33) for one model and B candidate image point sets.

    Parameters
    ----------
    model_xy : array_like, shape (N, 2)
        Planar model points (x, y) in the object frame (z = 0), metres (any unit works).
    image_uv : array_like, shape (B, N, 2)
        Image points in pixels, row i corresponding to model point i.

    Returns
    -------
    H : numpy.ndarray, shape (B, 3, 3)
        Homographies mapping homogeneous model points to image points, scaled to unit Frobenius
        norm with the sign that makes the homogeneous scale w of the model points' images
        positive on average.
    degenerate : numpy.ndarray of bool, shape (B,)
        True where the solution is not unique (collinear points, three of four collinear, ...).
    """
    model_xy = np.asarray(model_xy, dtype=float)
    image_uv = np.asarray(image_uv, dtype=float)
    count = model_xy.shape[0]
    T_model = _normalizing_transform(model_xy)
    T_image = _normalizing_transform(image_uv)
    m = _apply(T_model, model_xy)                          # (N, 2)
    p = _apply(T_image, image_uv)                          # (B, N, 2)
    batch = image_uv.shape[0]
    X = np.concatenate([m, np.ones((count, 1))], axis=1)   # (N, 3)
    A = np.zeros((batch, 2 * count, 9))
    # Eq. 2.33: [X' 0 -u X'; 0 X' -v X'] h = 0 for each point.
    A[:, 0::2, 0:3] = X
    A[:, 0::2, 6:9] = -p[..., 0:1] * X
    A[:, 1::2, 3:6] = X
    A[:, 1::2, 6:9] = -p[..., 1:2] * X
    _, s, Vt = np.linalg.svd(A)
    H_normalized = Vt[:, -1, :].reshape(batch, 3, 3)
    H = np.linalg.solve(T_image, H_normalized @ T_model)   # T_image^-1 Hn T_model
    H /= np.linalg.norm(H, axis=(1, 2), keepdims=True)
    w = np.concatenate([model_xy, np.ones((count, 1))], axis=1) @ np.swapaxes(H[:, 2:3, :], 1, 2)
    H *= np.where(w.mean(axis=(1, 2)) < 0, -1.0, 1.0)[:, None, None]
    # Unique solution <=> a one-dimensional null space: the 8th singular value is not ~0
    # (for N = 4 the 9th is exactly 0; with collinear points the 8th vanishes too).
    degenerate = s[:, 7] <= _DEGENERATE_RTOL ** 0.5 * s[:, 0]
    # A (near-)singular H maps the plane onto a line: e.g. three collinear image points of four.
    h_singular = np.linalg.svd(H_normalized, compute_uv=False)
    degenerate |= h_singular[:, 2] <= _DEGENERATE_RTOL ** 0.5 * h_singular[:, 0]
    degenerate |= _collinear(image_uv)
    degenerate |= bool(_collinear(model_xy))
    return H, degenerate


def fit_homography(model_xy, image_uv):
    """Homography H (3, 3) from planar model points to image points, normalised DLT (eq. 2.33).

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
    model_xy = _planar_model(model_xy, "model_xy")
    image_uv = np.asarray(image_uv, dtype=float)
    if image_uv.ndim != 2 or image_uv.shape[1] != 2 or image_uv.shape[0] != model_xy.shape[0]:
        raise ValueError(f"image_uv must have shape ({model_xy.shape[0]}, 2) to match model_xy, "
                         f"got {image_uv.shape}")
    if model_xy.shape[0] < 4:
        raise ValueError(f"a homography needs at least 4 point correspondences, got {model_xy.shape[0]}")
    if not (np.isfinite(model_xy).all() and np.isfinite(image_uv).all()):
        raise ValueError("model_xy and image_uv must be finite (no NaN: drop missing points first)")
    H, degenerate = fit_homography_batch(model_xy, image_uv[None])
    if degenerate[0]:
        raise ValueError("degenerate point configuration: the points are collinear (or three of "
                         "four are), so the homography is not unique")
    return H[0]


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


def apply_homography(H, xy):
    """Map planar points xy (M, 2) through H (3, 3) (eq. 2.32); returns (M, 2), NaN where w = 0."""
    xy = np.atleast_2d(np.asarray(xy, dtype=float))
    q = np.concatenate([xy, np.ones((xy.shape[0], 1))], axis=1) @ np.asarray(H, dtype=float).T
    with np.errstate(divide="ignore", invalid="ignore"):
        uv = q[:, :2] / q[:, 2:3]
    uv[~np.isfinite(uv).all(axis=1)] = np.nan
    return uv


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


def grasp_reference_from_pose(K, object_model_xy, object_image_uv, gripper_model_points, dist=None,
                              refine=True):
    """y_r of 3-D gripper points via the object pose estimated from the homography, one camera.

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
        Radial distortion (k1, k2); image points are undistorted before the homography.
    refine : bool
        Refine X_CO by Levenberg-Marquardt on the pixel reprojection error (``cv2.solvePnP``
        from the homography's pose). Without it the pose comes from the linear decomposition.

    Returns
    -------
    y_r : numpy.ndarray, shape (M, 2)
        Gripper points projected into the image, pixels.
    X_CO : numpy.ndarray, shape (4, 4)
        Estimated object pose in the camera frame.
    """
    K = np.asarray(K, dtype=float)
    model_xy = _planar_model(object_model_xy, "object_model_xy")
    image_uv = np.asarray(object_image_uv, dtype=float)
    gripper = np.asarray(gripper_model_points, dtype=float)
    if gripper.ndim != 2 or gripper.shape[1] != 3:
        raise ValueError(f"gripper_model_points must have shape (M, 3), got {gripper.shape}")
    normalized = normalize_pixels(K, image_uv, dist)
    H_normalized = fit_homography(model_xy, normalized)
    X_CO = pose_from_homography(np.eye(3), H_normalized)
    if refine:
        object_points = np.column_stack([model_xy, np.zeros(len(model_xy))])
        rvec, _ = cv2.Rodrigues(X_CO[:3, :3])
        dist_coeffs = np.zeros(4)
        if dist is not None:
            dist_coeffs[:min(len(dist), 2)] = np.asarray(dist, dtype=float)[:2]
        ok, rvec, tvec = cv2.solvePnP(object_points, image_uv.reshape(-1, 1, 2), K, dist_coeffs,
                                      rvec=rvec, tvec=X_CO[:3, 3].reshape(3, 1).copy(),
                                      useExtrinsicGuess=True, flags=cv2.SOLVEPNP_ITERATIVE)
        if ok and np.isfinite(rvec).all() and np.isfinite(tvec).all():
            X_CO = make_pose(cv2.Rodrigues(rvec)[0], tvec.ravel())
    y_r = project_points(K, invert_pose(X_CO), gripper, dist=dist)
    return y_r, X_CO
