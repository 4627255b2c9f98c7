"""The same calibration done with OpenCV, for comparison with vfdrake's (no Drake import).

Per camera ``cv2.calibrateCamera`` (pinhole, distortion fixed to zero, or k1, k2 free), then
``cv2.calibrateRobotWorldHandEye`` for the robot setups and ``cv2.stereoCalibrate`` (intrinsics
fixed) for the stereo pose. OpenCV has no skew parameter, so its K has gamma = 0.

Mapping onto OpenCV's robot-world/hand-eye problem ``cTw = cTg gTb bTw`` (camera on the gripper,
pattern in the world): for eye-to-hand feed ``X_BG_i`` as "base2gripper" (``gTb``) so that OpenCV's
"gripper2cam" (cTg) is ``X_CB`` and its "base2world" (wTb, the inverse of bTw) is ``X_TG``; for
eye-in-hand feed ``X_GB_i``, giving ``X_CG`` and ``X_TB``. Both cases are the chain ``X_CT_i = X_CR A_i X_ST`` of
:mod:`vfdrake.calibration.observations`.
"""
from __future__ import annotations

import time

import numpy as np
import cv2

from ..geometry import invert_pose, make_pose
from .observations import (CalibrationEstimate, CalibrationObservations, NotEnoughViewsError)

__all__ = ["opencv_flags", "opencv_calibrate_camera", "opencv_reference_calibration", "opencv_stereo_calibration",
           "compare_with_opencv"]


def opencv_flags(distortion="none"):
    """``cv2.calibrateCamera`` flags (by name, never as integers) for vfdrake's lens models.

    "none": all distortion coefficients fixed at zero; "k1": k1 free, the rest fixed at zero;
    "radial": k1, k2 free, k3 and the tangential terms fixed at zero; "opencv5": all five
    (k1, k2, p1, p2, k3) free (OpenCV's default model).
    """
    if distortion == "opencv5":
        return 0
    flags = cv2.CALIB_ZERO_TANGENT_DIST | cv2.CALIB_FIX_K3
    if distortion == "none":
        flags |= cv2.CALIB_FIX_K1 | cv2.CALIB_FIX_K2
    elif distortion == "k1":
        flags |= cv2.CALIB_FIX_K2
    elif distortion != "radial":
        raise ValueError(f"distortion: expected 'none', 'k1', 'radial' or 'opencv5', got {distortion!r}")
    return flags


def _views_with_all_corners(observations, camera):
    valid = observations.valid_mask()[camera]
    return [i for i in range(observations.num_views) if valid[i].sum() >= 6]


def opencv_calibrate_camera(observations: CalibrationObservations, camera=0, distortion="none"):
    """``cv2.calibrateCamera`` on one camera's observations.

    Returns
    -------
    dict
        ``K`` (3, 3), ``dist`` (5,) [k1, k2, p1, p2, k3], ``X_CT`` (N, 4, 4) (NaN for unused views), ``rms_px``
        (OpenCV's RMS, per corner over both coordinates, i.e. ``sqrt(mean(du^2 + dv^2))``),
        ``views`` (indices used).
    """
    views = _views_with_all_corners(observations, camera)
    if len(views) < 3:
        raise NotEnoughViewsError(
            f"{observations.camera_names[camera]}: {len(views)} usable views; OpenCV needs >= 3")
    object_list, image_list = [], []
    valid = observations.valid_mask()[camera]
    for i in views:
        object_list.append(observations.object_points[valid[i]].astype(np.float32))
        image_list.append(observations.image_points[camera, i, valid[i]].astype(np.float32))
    rms, K, dist, rvecs, tvecs = cv2.calibrateCamera(
        object_list, image_list, tuple(observations.image_size), None, None,
        flags=opencv_flags(distortion),
        criteria=(cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 200, 1e-12))
    X_CT = np.full((observations.num_views, 4, 4), np.nan)
    for i, rvec, tvec in zip(views, rvecs, tvecs):
        X_CT[i] = make_pose(cv2.Rodrigues(rvec)[0], np.asarray(tvec).ravel())
    dist = np.asarray(dist, dtype=float).ravel()
    return {"K": np.asarray(K, dtype=float), "dist": dist[:5].copy(), "dist_opencv": dist,
            "X_CT": X_CT, "rms_px": float(rms), "views": views}


def opencv_reference_calibration(observations: CalibrationObservations, distortion="none",
                                 robot_world_method="shah"):
    """OpenCV's calibration on the same observations, as a :class:`CalibrationEstimate`.

    Parameters
    ----------
    observations : CalibrationObservations
    distortion : {"none", "radial"}
    robot_world_method : {"shah", "li"}
        ``cv2.CALIB_ROBOT_WORLD_HAND_EYE_SHAH`` or ``..._LI``.

    Returns
    -------
    (CalibrationEstimate, dict)
        The estimate (X_RC1 from camera 1's robot-world/hand-eye solution, X_ST the mean rotation
        and translation over the cameras, X_C1Ck from ``cv2.stereoCalibrate`` with fixed
        intrinsics) and details (per-camera RMS, stereo RMS, wall seconds).
    """
    start = time.perf_counter()
    per_camera = [opencv_calibrate_camera(observations, k, distortion) for k in range(observations.num_cameras)]
    K = [c["K"] for c in per_camera]
    dist = [c["dist"] for c in per_camera]
    details = {"camera_rms_px": [c["rms_px"] for c in per_camera]}
    X_C1C = [np.eye(4)]
    stereo_rms = []
    for k in range(1, observations.num_cameras):
        valid = observations.valid_mask()
        views = [i for i in range(observations.num_views)
                 if valid[0, i].all() and valid[k, i].all()]
        if not views:
            raise NotEnoughViewsError(
                f"{observations.camera_names[k]}: stereoCalibrate needs views that both cameras see fully")
        object_list = [observations.object_points.astype(np.float32) for _ in views]
        points_1 = [observations.image_points[0, i].astype(np.float32) for i in views]
        points_k = [observations.image_points[k, i].astype(np.float32) for i in views]
        result = cv2.stereoCalibrate(
            object_list, points_1, points_k, K[0], per_camera[0]["dist_opencv"], K[k],
            per_camera[k]["dist_opencv"], tuple(observations.image_size), flags=cv2.CALIB_FIX_INTRINSIC,
            criteria=(cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 200, 1e-12))
        rms, R, T = result[0], result[5], result[6]
        stereo_rms.append(float(rms))
        X_CkC1 = make_pose(R, np.asarray(T).ravel())  # p_Ck = R p_C1 + T
        X_C1C.append(invert_pose(X_CkC1))
    details["stereo_rms_px"] = stereo_rms
    estimate = CalibrationEstimate(setup=observations.setup, K=K, dist=dist, X_C1C=np.array(X_C1C))
    if observations.setup != "camera-only":
        method = {"shah": cv2.CALIB_ROBOT_WORLD_HAND_EYE_SHAH, "li": cv2.CALIB_ROBOT_WORLD_HAND_EYE_LI}[
            robot_world_method]
        X_A = observations.X_robot()
        X_ST_list, X_RC_list = [], []
        for k, c in enumerate(per_camera):
            views = c["views"]
            R_world2cam = [c["X_CT"][i][:3, :3] for i in views]
            t_world2cam = [c["X_CT"][i][:3, 3].reshape(3, 1) for i in views]
            R_base2gripper = [X_A[i][:3, :3] for i in views]
            t_base2gripper = [X_A[i][:3, 3].reshape(3, 1) for i in views]
            R_bw, t_bw, R_cg, t_cg = cv2.calibrateRobotWorldHandEye(
                R_world2cam, t_world2cam, R_base2gripper, t_base2gripper, method=method)
            # OpenCV's "base2world" is wTb, the inverse of bTw in cTw = cTg gTb bTw.
            X_ST_list.append(invert_pose(make_pose(R_bw, np.asarray(t_bw).ravel())))
            X_CR = make_pose(R_cg, np.asarray(t_cg).ravel())
            X_RC_list.append(invert_pose(X_CR))
        from .hand_target import average_poses
        estimate.X_ST = average_poses(X_ST_list)
        estimate.X_RC1 = X_RC_list[0]
        details["X_RC_per_camera"] = X_RC_list
        details["X_ST_per_camera"] = X_ST_list
    details["wall_seconds"] = time.perf_counter() - start
    return estimate, details


def opencv_stereo_calibration(observations: CalibrationObservations, distortion="radial"):
    """OpenCV's camera-only calibration of the same problem as vfdrake's: ``cv2.stereoCalibrate``
    with every intrinsic free (one rigid camera-2-in-camera-1 pose, a target pose per view).

    The intrinsics start from ``cv2.calibrateCamera`` per camera (``CALIB_USE_INTRINSIC_GUESS``),
    the lens model is :func:`opencv_flags` ``(distortion)``; OpenCV has no skew, so compare with a
    vfdrake calibration without skew (``skew=False``). Only the views in which both cameras see
    every corner are used (stereoCalibrate's requirement); a single camera gets
    ``cv2.calibrateCamera`` alone.

    Parameters
    ----------
    observations : CalibrationObservations
    distortion : {"none", "k1", "radial", "opencv5"}

    Returns
    -------
    dict
        ``K`` (list of (3, 3)), ``dist`` (list of (5,) [k1, k2, p1, p2, k3]), ``X_C1C2`` (4, 4) or
        None, ``rms_px`` (OpenCV's RMS over both cameras' corners, ``sqrt(mean(du^2 + dv^2))``,
        vfdrake's ``rms_px``), ``views`` (indices used), ``wall_seconds``.
    """
    start = time.perf_counter()
    flags = opencv_flags(distortion)
    criteria = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 500, 1e-14)
    valid = observations.valid_mask()
    views = [i for i in range(observations.num_views) if valid[:, i].all()]
    if len(views) < 3:
        raise NotEnoughViewsError(f"OpenCV comparison: {len(views)} views in which every camera sees every corner; "
                                  "at least 3 are needed")
    size = tuple(int(v) for v in observations.image_size)
    objects = [observations.object_points.astype(np.float32) for _ in views]
    points = [[observations.image_points[k, i].astype(np.float32) for i in views]
              for k in range(observations.num_cameras)]
    mono = [cv2.calibrateCamera(objects, points[k], size, None, None, flags=flags, criteria=criteria)
            for k in range(observations.num_cameras)]
    if observations.num_cameras == 1:
        rms, K, dist = mono[0][0], [mono[0][1]], [mono[0][2]]
        X_C1C2 = None
    else:
        if observations.num_cameras > 2:
            raise ValueError("OpenCV comparison: stereoCalibrate takes two cameras")
        result = cv2.stereoCalibrate(objects, points[0], points[1], mono[0][1], mono[0][2], mono[1][1], mono[1][2],
                                     size, flags=flags | cv2.CALIB_USE_INTRINSIC_GUESS, criteria=criteria)
        rms, K, dist = result[0], [result[1], result[3]], [result[2], result[4]]
        X_C1C2 = invert_pose(make_pose(result[5], np.asarray(result[6]).ravel()))  # p_C2 = R p_C1 + T
    return {"K": [np.asarray(M, dtype=float) for M in K],
            "dist": [np.asarray(d, dtype=float).ravel()[:5].copy() for d in dist], "X_C1C2": X_C1C2,
            "rms_px": float(rms), "views": views, "wall_seconds": time.perf_counter() - start}


def compare_with_opencv(result, observations: CalibrationObservations):
    """vfdrake's camera-only calibration against :func:`opencv_stereo_calibration` on the same problem.

    Parameters
    ----------
    result : CalibrationResult
        vfdrake's calibration of ``observations`` (its ``options["distortion"]`` is the lens
        model given to OpenCV).
    observations : CalibrationObservations

    Returns
    -------
    dict
        ``opencv_rms_px``, ``rms_px`` (ours), ``rms_above_opencv_pct`` (``100 (ours / OpenCV - 1)``,
        negative: ours is lower), ``focal_length_max_difference_pct`` (largest ``|f / f_OpenCV - 1|``
        over fx, fy of every camera), per camera ``cam<k>_fx``, ``cam<k>_fy``, ``cam<k>_opencv_fx``,
        ``cam<k>_opencv_fy`` (px), ``cam<k>_dist``, ``cam<k>_opencv_dist`` ([k1, k2, p1, p2, k3]),
        ``opencv_views``, ``distortion_model``, ``skew_estimated`` (OpenCV has none: the same model
        needs ``--no-skew``) and ``opencv_wall_seconds``.
    """
    from ..camera import distortion_coefficients

    distortion = result.options.get("distortion", "none")
    reference = opencv_stereo_calibration(observations, distortion)
    comparison = {"distortion_model": distortion, "skew_estimated": bool(result.options.get("skew", True)),
                  "opencv_views": len(reference["views"]), "views": observations.num_views,
                  "rms_px": float(result.rms_px), "opencv_rms_px": reference["rms_px"],
                  "rms_above_opencv_pct": 100.0 * (float(result.rms_px) / reference["rms_px"] - 1.0),
                  "opencv_wall_seconds": reference["wall_seconds"]}
    worst = 0.0
    for k in range(observations.num_cameras):
        ours, theirs = result.final.K[k], reference["K"][k]
        for name, (r, c) in (("fx", (0, 0)), ("fy", (1, 1))):
            comparison[f"cam{k + 1}_{name}"] = float(ours[r, c])
            comparison[f"cam{k + 1}_opencv_{name}"] = float(theirs[r, c])
            worst = max(worst, abs(float(ours[r, c]) / float(theirs[r, c]) - 1.0))
        comparison[f"cam{k + 1}_dist"] = distortion_coefficients(result.final.dist[k]).tolist()
        comparison[f"cam{k + 1}_opencv_dist"] = reference["dist"][k].tolist()
    comparison["focal_length_max_difference_pct"] = 100.0 * worst
    return comparison
