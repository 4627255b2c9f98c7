"""The calibration target carried by the gripper: its features, the rig's truth, the poses, the corners.

The pure half of ``vfdrake calibrate --simulate`` (issue 3); the simulation itself (the station
rendering both cameras while the arm carries the target) is :mod:`vfdrake.runs.calibration`. No
station, systems or diagrams import here (only ``pydrake.math``, for the scenario's roll-pitch-yaw
mount in :func:`X_GT_of_scenario`): the functions that take a ``station`` only read its
attributes ``scenario``, ``camera_K`` (list of 3x3, OpenCV convention), ``camera_poses`` (list of
X_WC 4x4) and ``kinematics`` (:class:`vfdrake.kinematics.ArmKinematics`), as
:class:`vfdrake.station.Station` has them.

The target is ``scenario.calibration_target`` (thesis 3.1: 8 x 6 = 48 inner corners of 16.5 mm),
welded to the gripper at X_GT.

1. **Poses** (:func:`plan_target_poses`). The target moves about a nominal pose that faces both
   cameras (board centre ``NOMINAL_BOARD_CENTRE_W``, about 1.7 m from each camera) by tilts of
   15-30 degrees about different axes of the board (its rows, its columns, its normal, and
   combinations: the rotation diversity Tsai-Lenz needs, thesis 2.5-2.7) plus translations of
   up to 0.18 m across the images and 0.25 m in depth (the spread fixes the focal lengths and
   principal points). A pose is kept only if the IK solution is within the joint limits and the
   whole board (its border included) projects inside both images, at most 50 degrees from
   facing each camera and 1.5-2 m away; otherwise it is shrunk toward the nominal pose. (The
   planner uses the scenario's camera poses, as an operator jogging the robot while watching
   the images would; the estimation never does.)
2. **Corners** (:func:`detect_views`). :func:`~vfdrake.calibration.corners.detect_chessboard_corners`
   on the noisy 320x240 gray images; a camera view without the board is named and skipped
   (NaN). The 180-degree label ambiguity of the 8x6 board (DESIGN.md section 5) is resolved by
   the robot motion (:func:`resolve_orders`, with
   :func:`~vfdrake.calibration.corners.resolve_orders_with_robot_poses`: consistent labels over
   all views from the AX = XB rotation angles), and the one remaining global choice per camera
   (which physical corner is number 0) by the kinematic prediction of the design rig (the
   scenario's nominal camera and mount poses: only the sign of a 180-degree flip is taken from
   it).
3. **Truth** (:func:`calibration_truth`): K1, K2 (``station.camera_K``, OpenCV convention), X_BC1
   and X_C1C2 (``station.camera_poses``), X_GT (the scenario's mount, moved to the corner plane,
   see :func:`corner_plane_offset_m`), for :func:`vfdrake.calibration.pipeline.compare_with_truth`.

:func:`error_std_metrics` gives each error's standard deviation as the final optimization
reports it (from its covariance, :func:`~vfdrake.calibration.bundle.robust_covariance`) and the ratio error / std;
``max_error_over_std`` is the largest ratio.
"""
from __future__ import annotations

import dataclasses as dc
import xml.etree.ElementTree as ElementTree

import numpy as np

from ..camera import K_parameters, project_points
from ..geometry import invert_pose, make_pose, rotation_from_rotvec, transform_points
from .corners import detect_chessboard_corners, resolve_corner_order, resolve_orders_with_robot_poses
from .observations import CalibrationError, NotEnoughViewsError

__all__ = [
    "NOMINAL_BOARD_CENTRE_W", "POSE_PERTURBATIONS", "calibration_scenario", "X_GT_of_scenario",
    "corner_plane_offset_m", "target_features", "board_outline_T", "calibration_truth", "nominal_target_pose",
    "board_visibility", "view_axes", "plan_target_poses", "detect_views", "resolve_orders", "error_std_metrics",
]

#: Where the board centre sits in the nominal pose (world = robot base frame), m: above the
#: whiteboard, near the image centres, about 1.7 m from each camera.
NOMINAL_BOARD_CENTRE_W = (1.13, 0.0, 0.99)

#: Pose perturbations about the nominal pose: (rotation vector in the board frame T [deg],
#: translation of the board centre [m] along (image right, image up, toward the cameras), see
#: :func:`view_axes`). Tilts of 15-30 degrees about the board's rows (x_T), columns (y_T),
#: normal (z_T) and combinations, so that the relative motions rotate about well-spread axes
#: (Tsai-Lenz, thesis 2.6); translations spread the board over the images and over 0.4 m in
#: depth (1.5-2 m from the cameras). The first N are used; more poses are drawn at random (seeded).
POSE_PERTURBATIONS = [
    ((0.0, 0.0, 0.0), (0.0, 0.0, 0.0)),
    ((25.0, 0.0, 0.0), (-0.18, 0.10, -0.22)),
    ((0.0, 25.0, 0.0), (0.16, -0.08, 0.16)),
    ((-22.0, 0.0, 12.0), (0.18, 0.10, -0.25)),
    ((0.0, -25.0, 0.0), (-0.16, -0.08, 0.18)),
    ((0.0, 0.0, 30.0), (0.0, 0.12, 0.12)),
    ((17.0, 17.0, -15.0), (0.18, -0.02, -0.12)),
    ((-17.0, 17.0, 15.0), (-0.18, 0.02, 0.08)),
]


# ------------------------------------------------------------------------------ scenario and truth
def calibration_scenario(scenario):
    """The scenario with the calibration target mounted on the gripper (a copy)."""
    target = dc.replace(scenario.calibration_target, mounted=True)
    return dc.replace(scenario, calibration_target=target)


def X_GT_of_scenario(scenario):
    """The mount X_GT (4, 4) of the target frame T in the tool frame G, from the scenario."""
    from pydrake.math import RigidTransform, RollPitchYaw

    ct = scenario.calibration_target
    return RigidTransform(RollPitchYaw(np.radians(ct.rpy_deg_GT)), ct.xyz_GT).GetAsMatrix4()


def _target_model_path(scenario):
    from ..scenario import resolve_model_path
    return resolve_model_path(scenario.calibration_target.model)


def target_features(scenario):
    """(pattern (cols, rows), square m) of the target model (``features.yaml`` next to it)."""
    import yaml
    path = _target_model_path(scenario).parent / "features.yaml"
    if not path.is_file():
        raise CalibrationError(f"calibration target features file not found: {path}")
    features = yaml.safe_load(path.read_text())
    cols, rows = (int(v) for v in features["pattern_inner_corners"])
    return (cols, rows), float(features["square"])


def corner_plane_offset_m(scenario):
    """z_T of the plane the rendered corners lie in, m (negative: toward the camera).

    The model's frame T has its origin at the first inner corner with +z into the plate; the
    black squares are thin boxes (0.4 mm in the default model) standing on the plate's front
    face. A camera sees a square's outline at the top of the box on the far side and at its
    foot (the visible side wall is black too) on the near side, so the corners the detector
    finds lie, on average, at the boxes' mid-thickness: ``z_T = pose_z`` of the square visuals
    (-0.2 mm for the default model). The truth X_GT of the corner plane (the frame the
    estimation recovers) is the mount moved by this offset along z_T.
    """
    root = ElementTree.parse(_target_model_path(scenario)).getroot()
    centres = []
    for visual in root.iter("visual"):
        if visual.get("name", "").startswith("square"):
            centres.append(float(visual.findtext("pose", "0 0 0 0 0 0").split()[2]))
    return float(np.median(centres)) if centres else 0.0


def board_outline_T(scenario):
    """Corners of the printed board's white border (4, 3) in T, m: the area that must be visible."""
    (cols, rows), square = target_features(scenario)
    margin = 1.7 * square  # one square beyond the last inner corner plus the white border
    x0, x1 = -margin, (cols - 1) * square + margin
    y0, y1 = -margin, (rows - 1) * square + margin
    return np.array([[x0, y0, 0.0], [x1, y0, 0.0], [x1, y1, 0.0], [x0, y1, 0.0]])


def calibration_truth(station):
    """Ground truth of the rig as a dict for :func:`~vfdrake.calibration.pipeline.compare_with_truth`.

    ``K`` (list of 3x3, OpenCV convention), ``X_BC1``, ``X_C1C2`` (from the station's camera
    poses; the base frame B is the world) and ``X_GT`` (the scenario's mount moved to the corner
    plane, :func:`corner_plane_offset_m`).
    """
    s = station.scenario
    X_GT = X_GT_of_scenario(s) @ make_pose(None, [0.0, 0.0, corner_plane_offset_m(s)])
    truth = {"K": [np.array(K, dtype=float) for K in station.camera_K],
             "X_BC1": np.array(station.camera_poses[0], dtype=float), "X_GT": X_GT}
    for k in range(1, len(station.camera_poses)):
        truth[f"X_C1C{k + 1}"] = invert_pose(station.camera_poses[0]) @ station.camera_poses[k]
    return truth


# ------------------------------------------------------------------------------ poses
def nominal_target_pose(station):
    """Nominal target pose X_WT (4, 4): board centre at ``NOMINAL_BOARD_CENTRE_W``, tool pointing down.

    The tool points straight down with yaw 0 (:func:`vfdrake.tool_geometry.R_WG_pointing_down`);
    the mount X_GT then decides where the printed face looks (the default mount: toward the
    cameras, 60 degrees up from the +x side).
    """
    from ..tool_geometry import R_WG_pointing_down

    s = station.scenario
    X_GT = X_GT_of_scenario(s)
    centre_T = board_outline_T(s).mean(axis=0)
    R_WT = R_WG_pointing_down(0.0) @ X_GT[:3, :3]
    p_WT = np.asarray(NOMINAL_BOARD_CENTRE_W, dtype=float) - R_WT @ centre_T
    return make_pose(R_WT, p_WT)


def board_visibility(station, X_WT, margin_px=4.0, max_obliquity_deg=50.0, distance_range_m=(1.5, 2.0)):
    """Whether the whole board is in view of every camera at target pose X_WT.

    Returns
    -------
    (ok, reason, info)
        ``reason`` names the camera and the failed condition; ``info`` has per-camera
        ``distance_m``, ``obliquity_deg`` (angle between the face normal and the line of sight)
        and ``margin_px`` (smallest distance of the board outline to the image border).
    """
    s = station.scenario
    outline_W = transform_points(X_WT, board_outline_T(s))
    centre_W = outline_W.mean(axis=0)
    face_normal_W = -X_WT[:3, 2]  # the printed face looks along -z_T
    info = {"distance_m": [], "obliquity_deg": [], "margin_px": []}
    reason = None
    for c, X_WC, K in zip(s.cameras, station.camera_poses, station.camera_K):
        to_camera = X_WC[:3, 3] - centre_W
        distance = float(np.linalg.norm(to_camera))
        obliquity = float(np.degrees(np.arccos(np.clip(face_normal_W @ to_camera / distance, -1.0, 1.0))))
        uv = project_points(K, X_WC, outline_W)
        margin = float(np.min(np.concatenate([uv[:, 0], c.width - 1 - uv[:, 0], uv[:, 1],
                                              c.height - 1 - uv[:, 1]]))) if np.all(np.isfinite(uv)) else -np.inf
        info["distance_m"].append(distance)
        info["obliquity_deg"].append(obliquity)
        info["margin_px"].append(margin)
        if reason is None:
            if obliquity > max_obliquity_deg:
                reason = f"{c.name}: the board is {obliquity:.0f} deg from facing the camera"
            elif margin < margin_px:
                reason = f"{c.name}: the board is not fully inside the image (margin {margin:.1f} px)"
            elif not distance_range_m[0] <= distance <= distance_range_m[1]:
                reason = f"{c.name}: the board is {distance:.2f} m away"
    return reason is None, reason, info


def view_axes(station):
    """Unit vectors (3, 3) in W, rows: image right, image up, toward the cameras (from the nominal centre)."""
    centre = np.asarray(NOMINAL_BOARD_CENTRE_W, dtype=float)
    toward = np.mean([X[:3, 3] for X in station.camera_poses], axis=0) - centre
    toward /= np.linalg.norm(toward)
    right = np.cross([0.0, 0.0, 1.0], toward)
    right /= np.linalg.norm(right)
    return np.array([right, np.cross(toward, right), toward])


def _perturbed_pose(X_WT0, centre_T, rotvec_deg_T, translation_W):
    """X_WT rotated about the board centre by a rotation vector given in T, then translated in W."""
    centre_T = np.asarray(centre_T, dtype=float).reshape(3)
    R = X_WT0[:3, :3] @ rotation_from_rotvec(np.radians(rotvec_deg_T))
    centre_W = transform_points(X_WT0, centre_T)[0] + np.asarray(translation_W, dtype=float)
    return make_pose(R, centre_W - R @ centre_T)


def plan_target_poses(station, num_poses, seed=0, max_tries=2000):
    """N target poses in view of both cameras, reachable, with rotation diversity.

    The first ones come from :data:`POSE_PERTURBATIONS`; further ones are random tilts of
    15-30 degrees about random axes plus translations of up to 0.12 m (seeded). A perturbation
    that is not in view or not reachable is shrunk (rotation and translation scaled by 0.8, up
    to 4 times) before it is given up.

    Returns
    -------
    list of dict
        ``name``, ``X_WT``, ``X_WG`` (commanded, 4x4), ``q`` (6, rad), ``rotvec_deg_T``,
        ``translation_V`` (image right, up, toward the cameras; m), ``visibility`` (see
        :func:`board_visibility`).
    """
    from ..kinematics import UnreachableError

    if num_poses < 3:
        raise NotEnoughViewsError(f"--poses: the calibration needs at least 3 poses, got {num_poses}")
    s = station.scenario
    kin = station.kinematics
    X_GT = X_GT_of_scenario(s)
    X_TG = invert_pose(X_GT)
    X_WT0 = nominal_target_pose(station)
    centre_T = board_outline_T(s).mean(axis=0)
    axes = view_axes(station)
    rng = np.random.default_rng(seed)
    q_reference = np.radians(s.robot.q_initial_deg)
    poses = []
    candidates = iter(POSE_PERTURBATIONS)
    tries = 0
    while len(poses) < num_poses:
        tries += 1
        if tries > max_tries:
            raise CalibrationError(f"could only plan {len(poses)} of {num_poses} poses with the board in view "
                                   "of both cameras")
        perturbation = next(candidates, None)
        if perturbation is None:
            axis = rng.normal(size=3)
            axis /= np.linalg.norm(axis)
            perturbation = (tuple(axis * rng.uniform(15.0, 30.0)), tuple(rng.uniform(-0.12, 0.12, size=3)))
        rotvec, translation = (np.asarray(v, dtype=float) for v in perturbation)
        for _ in range(5):
            X_WT = _perturbed_pose(X_WT0, centre_T, rotvec, translation @ axes)
            ok, _, info = board_visibility(station, X_WT)
            q = None
            if ok:
                try:
                    q = kin.ik(X_WT @ X_TG, q_reference)
                except UnreachableError:
                    q = None
            if q is not None:
                break
            rotvec, translation = 0.8 * rotvec, 0.8 * translation
        if q is None:
            continue
        poses.append({"name": f"pose{len(poses)}", "X_WT": X_WT, "X_WG": X_WT @ X_TG, "q": q,
                      "rotvec_deg_T": rotvec, "translation_V": translation, "visibility": info})
        q_reference = q
    return poses



# ------------------------------------------------------------------------------ corners
def detect_views(images, pattern, view_names, camera_names, progress=None):
    """Chessboard corners in every rendered image (detector order; NaN where not found).

    Returns
    -------
    (image_points (C, N, M, 2), skipped list of "view camera: reason" strings)
    """
    images = np.asarray(images)
    N, C = images.shape[:2]
    M = pattern[0] * pattern[1]
    image_points = np.full((C, N, M, 2), np.nan)
    skipped = []
    for i in range(N):
        for k in range(C):
            corners = detect_chessboard_corners(images[i, k], pattern, name=f"{view_names[i]} {camera_names[k]}")
            if corners is None:
                skipped.append(f"{view_names[i]} {camera_names[k]}: board not found")
                if progress is not None:
                    progress(f"corners: {view_names[i]}: {camera_names[k]}: board not found, view skipped")
                continue
            image_points[k, i] = corners
        if progress is not None:
            found = [camera_names[k] for k in range(C) if np.isfinite(image_points[k, i, 0, 0])]
            progress(f"corners: {view_names[i]}: {M} corners found in {', '.join(found) if found else 'no camera'}")
    return image_points, skipped


def resolve_orders(image_points, object_points, pattern, X_BG, image_size, camera_names, prior=None):
    """Consistent corner labels (8x6 board: 180-degree ambiguity) from the robot poses.

    :func:`~vfdrake.calibration.corners.resolve_orders_with_robot_poses` makes the labels of all
    views consistent with the robot motion; with ``prior`` (dict with ``K`` list, ``X_BC`` list,
    ``X_GT``: a rough design rig) each camera's labels are then flipped as a whole if most views
    agree better with the prior's kinematic prediction (which physical corner is first is a
    convention only the mount's design knows).

    Returns
    -------
    (image_points, info) with ``info["prediction_agreement"]`` (fraction of views whose label also
    matches the per-view prediction) and ``info["flipped_cameras"]``.
    """
    from .corners import candidate_orders

    image_points, _ = resolve_orders_with_robot_poses(image_points, object_points, pattern, X_BG,
                                                      image_size=image_size, camera_names=camera_names)
    info = {"flipped_cameras": [], "prediction_agreement": None}
    if prior is None:
        return image_points, info
    orders = candidate_orders(pattern)
    agree, total = 0, 0
    for k in range(image_points.shape[0]):
        votes = np.zeros(len(orders))
        for i in range(image_points.shape[1]):
            if not np.all(np.isfinite(image_points[k, i])):
                continue
            p_W = transform_points(X_BG[i] @ prior["X_GT"], object_points)
            predicted = project_points(prior["K"][k], prior["X_BC"][k], p_W)
            _, index = resolve_corner_order(image_points[k, i], pattern, predicted=predicted)
            votes[index] += 1
        best = int(np.argmax(votes))
        agree += votes[best]
        total += votes.sum()
        if best != 0:
            info["flipped_cameras"].append(camera_names[k])
            for i in range(image_points.shape[1]):
                if np.all(np.isfinite(image_points[k, i])):
                    image_points[k, i] = image_points[k, i][orders[best]]
    info["prediction_agreement"] = float(agree / total) if total else None
    return image_points, info


# ------------------------------------------------------------------------------ error / std
def error_std_metrics(result, errors):
    """Reported standard deviation of each error metric and the ratio error / std.

    The std of a scalar parameter (alpha, beta in % of the estimate; gamma in pixels) is its
    square root of the covariance diagonal; for a 2- or 3-vector error (principal point,
    translation, rotation vector of a pose in the local parameterization) the std of its norm is
    ``sqrt(trace)`` of the covariance block, the RMS length of the error vector the covariance
    predicts.

    Parameters
    ----------
    result : CalibrationResult
    errors : dict
        Output of :func:`~vfdrake.calibration.pipeline.compare_with_truth`.

    Returns
    -------
    dict
        For each error key ``<name>_error...`` present: ``<name>_std_<unit>`` and
        ``<name>_error_over_std``; ``max_error_over_std`` and ``max_error_over_std_key``.
    """
    problem = result.bundle.problem
    covariance = result.bundle.covariance
    index = {name: n for n, name in enumerate(problem.parameter_names)}

    def block_std(names):
        ids = [index[name] for name in names if name in index]
        if len(ids) != len(names):
            return None
        return float(np.sqrt(max(np.trace(covariance[np.ix_(ids, ids)]), 0.0)))

    metrics = {}

    def add(base, error_key, std, unit):
        if error_key not in errors or std is None:
            return
        metrics[f"{base}_std_{unit}"] = std
        metrics[f"{base}_error_over_std"] = float(errors[error_key] / std) if std > 0 else float("inf")

    for k in range(problem.num_cameras):
        cam = f"cam{k + 1}"
        alpha, beta = K_parameters(result.final.K[k])[:2]
        s_alpha, s_beta = block_std([f"{cam}_alpha"]), block_std([f"{cam}_beta"])
        add(f"{cam}_alpha_rel", f"{cam}_alpha_rel_error_pct", None if s_alpha is None else 100 * s_alpha / alpha, "pct")
        add(f"{cam}_beta_rel", f"{cam}_beta_rel_error_pct", None if s_beta is None else 100 * s_beta / beta, "pct")
        add(f"{cam}_gamma", f"{cam}_gamma_abs_error", block_std([f"{cam}_gamma"]), "px")
        add(f"{cam}_principal_point", f"{cam}_principal_point_error_px", block_std([f"{cam}_u0", f"{cam}_v0"]), "px")
    for name in problem.pose_blocks:
        if name.startswith("X_C1T["):
            continue
        s_t = block_std([f"{name}_t{a}" for a in "xyz"])
        s_r = block_std([f"{name}_r{a}" for a in "xyz"])
        add(f"{name}_translation", f"{name}_translation_error_mm", None if s_t is None else 1000.0 * s_t, "mm")
        add(f"{name}_rotation", f"{name}_rotation_error_deg", None if s_r is None else float(np.degrees(s_r)), "deg")
    ratios = {key: value for key, value in metrics.items() if key.endswith("_error_over_std")}
    if ratios:
        worst = max(ratios, key=ratios.get)
        metrics["max_error_over_std"] = ratios[worst]
        metrics["max_error_over_std_key"] = worst[:-len("_error_over_std")]
    return metrics
