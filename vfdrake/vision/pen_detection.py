"""Full-frame detection of the gripper's dots and the pen's dot pattern (thesis 2.3, 3.2).

Plain numpy/scipy/OpenCV, no Drake import. The grasp starts from one look at the scene with the
arm at rest: every dark blob of both images is found (:func:`vfdrake.vision.detection.detect_blobs`),
the gripper's four dots are matched to their prediction from the measured joints and the
calibration, and the pen's pattern is found among the remaining blobs by homography consistency
(eq. 2.33), without any prediction. :class:`vfdrake.systems.PenDetector` runs this inside the
diagram; :class:`vfdrake.systems.GraspReference` turns its result into the grasp end point y_r.

Vector layout: camera-major, ``(C, N, 2)`` pixels, NaN where a point was not found.

Lens distortion (``dists``, the calibration's [k1, k2, p1, p2, k3] per camera): the blob
centroids of the raw images are undistorted (:func:`vfdrake.camera.undistort_pixels`) before
any matching, so every result is in ideal-pinhole pixels (those of the calibration's K).
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np

from ..camera import project_points
from .detection import blobs_in, match_to_predictions, order_planar_pattern, undistorted_blobs

__all__ = ["PenDetection", "detect_gripper_and_pen", "find_pen_pattern", "resolve_with_other_camera",
           "refine_camera"]


class PenDetection(NamedTuple):
    """What :func:`detect_gripper_and_pen` found in the images of one look.

    Attributes
    ----------
    gripper_uv : numpy.ndarray, shape (C, 4, 2)
        The gripper's dots, px (NaN where not matched).
    gripper_prediction_rms_px : numpy.ndarray, shape (C,)
        RMS distance of the matched gripper dots from their prediction (calibration + forward
        kinematics): large when the calibration is coarse.
    pen_uv : numpy.ndarray, shape (C, N, 2)
        The pen's dots in model order, px (NaN for a camera where the pattern was not found).
    problems : tuple of str
        One line per thing not found, naming the camera; empty when everything was found.
    ambiguity_resolved_by : str
        The camera whose tied pen orderings the other camera decided ("" when none).
    """

    gripper_uv: np.ndarray
    gripper_prediction_rms_px: np.ndarray
    pen_uv: np.ndarray
    problems: tuple
    ambiguity_resolved_by: str

    @property
    def ok(self):
        return not self.problems


def detect_gripper_and_pen(images, Ks, X_BCs, p_B_gripper_dots, pen_model_xy, threshold=100.0, dists=None):
    """Gripper dots (matched to a prediction) and pen dots (pattern search) in every image.

    Parameters
    ----------
    images : sequence of numpy.ndarray, each shape (H, W), or of Blobs
        Grayscale frames of one look, camera 1 first (or their dots already extracted: a
        projected camera's, raw image px).
    Ks, X_BCs : sequences of (3, 3) and (4, 4) arrays
        The calibration: intrinsics (OpenCV convention) and camera poses in the base frame.
    p_B_gripper_dots : array_like, shape (4, 3)
        The gripper's dots in the base frame from forward kinematics of the measured joints, m.
    pen_model_xy : array_like, shape (N, 2)
        The pen's dot pattern in its top-face plane, m (N >= 4).
    threshold : float
        Dark threshold of the blob detection, gray levels.
    dists : sequence of sequences of float, optional
        Per camera the lens distortion [k1, k2, p1, p2, k3] (or a prefix; None, empty or zeros:
        none): the blob centroids are undistorted first and every result is in ideal pixels.

    Returns
    -------
    PenDetection
        Pixel positions in ideal-pinhole pixels.
    """
    p_B = np.asarray(p_B_gripper_dots, dtype=float)
    model_xy = np.asarray(pen_model_xy, dtype=float)
    C = len(images)
    gripper_uv = np.full((C, len(p_B), 2), np.nan)
    rms = np.full(C, np.nan)
    pen_uv = np.full((C, len(model_xy), 2), np.nan)
    problems, reasons, ties = [], [None] * C, [[] for _ in range(C)]
    for k, image in enumerate(images):
        blobs = undistorted_blobs(blobs_in(image, threshold=threshold), Ks[k],
                                  None if dists is None else dists[k])
        predicted = project_points(Ks[k], X_BCs[k], p_B)
        match = match_to_predictions(blobs.uv, predicted, gate_px=5.0, search_radius_px=40.0)
        gripper_uv[k] = match.uv
        if np.any(match.blob_index < 0):
            problems.append(f"camera{k + 1}: gripper dots not all found ({match.reasons})")
        found = np.isfinite(match.uv).all(axis=1)
        if found.any():
            rms[k] = float(np.sqrt(np.mean((match.uv[found] - predicted[found]) ** 2)))
        others = np.setdiff1d(np.arange(len(blobs.uv)), match.blob_index[match.blob_index >= 0])
        uv, reason, ties[k] = find_pen_pattern(blobs.uv[others], model_xy)
        if uv is None:
            reasons[k] = reason
        else:
            pen_uv[k] = uv
    resolved = ""
    for k in range(C):
        other = 1 - k if C == 2 else None
        if (reasons[k] is not None and ties[k] and other is not None and np.all(np.isfinite(pen_uv[other]))):
            # Tied orderings in one camera (a nearby blob that fits the pattern too, e.g. the
            # nib beside the dots): the other camera's identified dots decide, by stereo consistency.
            uv = resolve_with_other_camera(Ks[k], X_BCs[k], ties[k], Ks[other], X_BCs[other], pen_uv[other])
            if uv is not None:
                pen_uv[k], reasons[k], resolved = uv, None, f"camera{k + 1}"
        if reasons[k] is not None:
            problems.append(f"camera{k + 1}: pen dots not identified ({reasons[k]})")
    return PenDetection(gripper_uv, rms, pen_uv, tuple(problems), resolved)


def find_pen_pattern(blob_uv, model_xy, link_px=30.0):
    """The pen's dot pattern among the blobs.

    Clusters of nearby blobs (the pen is compact, the board's dots are far apart), each ordered
    by homography consistency (eq. 2.33, :func:`~vfdrake.vision.detection.order_planar_pattern`
    with the top face toward the camera, det H < 0); the valid ordering with the lowest
    reprojection error wins.

    Returns
    -------
    uv : numpy.ndarray, shape (N, 2), or None
    reason : str
        Why nothing was found ("" when found).
    ties : list of numpy.ndarray, each shape (N, 2)
        Tied candidate orderings of a cluster (for :func:`resolve_with_other_camera`).
    """
    from scipy.sparse import csr_matrix
    from scipy.sparse.csgraph import connected_components
    n = len(model_xy)
    if len(blob_uv) < n:
        return None, f"only {len(blob_uv)} candidate blobs for {n} pen dots", []
    d = np.linalg.norm(blob_uv[:, None] - blob_uv[None], axis=2)
    _, labels = connected_components(csr_matrix(d < link_px), directed=False)
    best, best_rms, reasons, ties = None, np.inf, [], []
    for label in np.unique(labels):
        members = np.where(labels == label)[0]
        if len(members) < n:
            continue
        order = order_planar_pattern(blob_uv[members], model_xy, orientation=-1)
        if order.valid and order.rms_px < best_rms:
            best, best_rms = blob_uv[members][order.blob_index], order.rms_px
        elif not order.valid:
            reasons.append(order.reason)
            ties += [blob_uv[members][c] for c in order.candidates]
    if best is None:
        return None, "; ".join(reasons) or "no cluster of blobs large enough for the pen pattern", ties
    return best, "", []


def resolve_with_other_camera(K, X_BC, candidates, K_other, X_BC_other, uv_other, ratio=3.0):
    """Among tied orderings of the pen dots in one camera, the one consistent with the other
    camera's identified dots (largest stereo reprojection error of the triangulated dots); None
    unless it is clearly best (``ratio`` times below the runner-up)."""
    from .triangulation import triangulate_points
    errors = []
    for uv in candidates:
        tri = triangulate_points(K, X_BC, uv, K_other, X_BC_other, uv_other)
        errors.append(float(np.nanmax(tri.reprojection_error_px)) if tri.valid.all() else np.inf)
    order = np.argsort(errors)
    if not len(order) or not np.isfinite(errors[order[0]]):
        return None
    if len(order) > 1 and errors[order[1]] < ratio * errors[order[0]]:
        return None
    return candidates[order[0]]


def refine_camera(K, X_BC, p_B, uv):
    """A camera re-estimated from points it sees whose base-frame positions are known.

    ``R_BC' = dR R_BC`` (the camera centre kept) and fx, fy scaled (principal point and skew
    kept), by least squares on the pixel error of ``p_B`` (n, 3) projected onto ``uv`` (n, 2;
    NaN rows skipped): 5 parameters from at least 3 points; with 2 points only dR; with fewer,
    unchanged. The robot serves as its own calibration target (the gripper dots from forward
    kinematics): with a coarse calibration, a camera turned by 2 degrees (~30 px) would otherwise
    make the stereo pen fit spread the broken epipolar geometry into the servoed rows.

    Returns
    -------
    K_new : numpy.ndarray, shape (3, 3)
    X_BC_new : numpy.ndarray, shape (4, 4)
    angle_deg : float
        Angle of dR, degrees.
    """
    from scipy.optimize import least_squares
    from ..geometry import make_pose, rotation_from_rotvec
    p_B, uv = np.asarray(p_B, float), np.asarray(uv, float)
    ok = np.isfinite(uv).all(axis=1)
    if ok.sum() < 2:
        return np.asarray(K, float), np.asarray(X_BC, float), 0.0
    focal = ok.sum() >= 3

    def camera(x):
        K_new = np.array(K, dtype=float)
        if focal:
            K_new[0, 0] *= 1.0 + x[3]
            K_new[1, 1] *= 1.0 + x[4]
        return K_new, make_pose(rotation_from_rotvec(x[:3]) @ X_BC[:3, :3], X_BC[:3, 3])

    def residual(x):
        return (project_points(*camera(x), p_B[ok]) - uv[ok]).ravel()

    x = least_squares(residual, np.zeros(5 if focal else 3)).x
    return (*camera(x), float(np.degrees(np.linalg.norm(x[:3]))))
