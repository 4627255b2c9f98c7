"""``vfdrake calibrate --simulate``: calibration on images rendered in the Drake station (issue 3).

This module imports Drake (unlike the rest of :mod:`vfdrake.calibration`): it builds the station
of :mod:`vfdrake.station` with the chessboard target welded to the gripper
(``scenario.calibration_target``, thesis 3.1: 8 x 6 = 48 inner corners of 16.5 mm), drives the
arm through N poses, renders both cameras and calibrates from the corners found in the rendered
images, then compares the result with the scenario's ground truth.

Steps of :func:`run_simulated_calibration`:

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
2. **Simulation** (:func:`simulate_views`). A cubic joint trajectory (zero velocity at every
   waypoint) drives the station's joint servo through the poses; each pose is held
   ``HOLD_SECONDS`` so the arm settles and both cameras (30 Hz, unsynchronized) capture a frame
   of the still arm. The gripper pose X_BG of a view is the forward kinematics of the
   *measured* joint angles at the capture (what a robot controller reports).
3. **Corners** (:func:`detect_views`). :func:`~vfdrake.calibration.corners.detect_chessboard_corners`
   on the noisy 320x240 gray images; a camera view without the board is named and skipped
   (NaN), a pose no camera sees is dropped. The 180-degree label ambiguity of the 8x6 board
   (DESIGN.md section 5) is resolved by the robot motion
   (:func:`~vfdrake.calibration.corners.resolve_orders_with_robot_poses`: consistent labels over
   all views from the AX = XB rotation angles), and the one remaining global choice per camera
   (which physical corner is number 0) by the kinematic prediction of the design rig (the
   scenario's nominal camera and mount poses: only the sign of a 180-degree flip is taken from
   it). Optional extra white noise ``--sigma`` (pixels) is added to the detected corners.
   The renderer does not anti-alias, so the corners of the ~8 px squares are found to only
   ~0.2 px RMS (0.35 px when the board's edges run along the pixel grid, hence the default
   mount turns the rows 30 degrees in the board plane); ``corner_error_vs_truth_rms_px``
   reports it.
4. **Calibration**: :func:`vfdrake.calibration.pipeline.calibrate` (Zhang, Tsai-Lenz, joint least
   squares; thesis 2.2), and the comparison with the truth: K1, K2 (``station.camera_K``,
   OpenCV convention), X_BC1 and X_C1C2 (``station.camera_poses``), X_GT (the scenario's mount,
   moved to the corner plane, see :func:`corner_plane_offset_m`).

Besides the error metrics of issue 3 (``compare_with_truth``), :func:`error_std_metrics` gives
each error's standard deviation as the final optimization reports it (from its covariance
``s^2 (J'J)^-1``) and the ratio error / std; ``max_error_over_std`` is the largest ratio.
"""
from __future__ import annotations

import dataclasses as dc
import time
import xml.etree.ElementTree as ElementTree
from pathlib import Path

import numpy as np

from ..camera import K_parameters, project_points
from ..geometry import invert_pose, make_pose, rotation_from_rotvec, transform_points
from .corners import detect_chessboard_corners, resolve_corner_order, resolve_orders_with_robot_poses
from .observations import CalibrationError, CalibrationObservations, NotEnoughViewsError
from .pipeline import calibrate, chessboard_object_points, compare_with_truth

__all__ = [
    "NOMINAL_BOARD_CENTRE_W", "HOLD_SECONDS", "POSE_PERTURBATIONS", "calibration_scenario", "X_GT_of_scenario",
    "corner_plane_offset_m", "target_features", "board_outline_T", "calibration_truth", "nominal_target_pose",
    "board_visibility", "view_axes", "plan_target_poses", "simulate_views", "detect_views", "resolve_orders",
    "error_std_metrics", "SimulatedCalibration", "simulated_calibration", "run_simulated_calibration",
]

#: Where the board centre sits in the nominal pose (world = robot base frame), m: above the
#: whiteboard, near the image centres, about 1.7 m from each camera.
NOMINAL_BOARD_CENTRE_W = (1.13, 0.0, 0.99)

#: Time each pose is held before its images are taken, s: the servo (T_rob = 0.1 s, outer
#: position loop 5/s) settles to ~0.01 deg, so the arm moves < 0.05 mm between the two cameras'
#: unsynchronized frames.
HOLD_SECONDS = 0.6

#: Fastest joint speed of the moves between poses, rad/s (sets each move's duration).
MAX_JOINT_SPEED = 1.2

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


# ------------------------------------------------------------------------------ simulation
def simulate_views(station, joint_waypoints, hold_seconds=HOLD_SECONDS, progress=None, names=None):
    """Drive the station through joint waypoints and capture both cameras at each.

    Parameters
    ----------
    station : vfdrake.station.Station
        Built with cameras.
    joint_waypoints : array_like, shape (N, 6)
        Joint angles of the poses, rad (the move starts from the scenario's initial joints).
    hold_seconds : float
        Time each pose is held before the capture.

    Returns
    -------
    dict
        ``images`` (N, C, H, W) uint8, ``capture_times`` (N, C) s (each camera's frame),
        ``q_at_frames`` (N, C, 6) rad (measured joints at each frame's capture, interpolated in
        the 1 kHz log), ``q_measured`` and ``qdot_measured`` (N, 6) at the end of each hold,
        ``times`` (N,) s, ``sim_seconds``, ``wall_seconds``.
    """
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.primitives import LogVectorOutput
    from pydrake.trajectories import PiecewisePolynomial

    from ..station import add_joint_trajectory_source, start_simulation

    start = time.perf_counter()
    s = station.scenario
    waypoints = np.atleast_2d(np.asarray(joint_waypoints, dtype=float))
    q0 = np.radians(s.robot.q_initial_deg)
    frame_period = max(1.0 / c.frame_rate_hz for c in s.cameras)
    hold = max(float(hold_seconds), 0.2 + frame_period)
    breaks, knots, capture_times = [0.0, 0.1], [q0, q0], []
    t, q_prev = 0.1, q0
    for q in waypoints:
        move = max(0.5, 1.5 * np.max(np.abs(q - q_prev)) / MAX_JOINT_SPEED)  # cubic: peak speed 1.5 d/T
        t += move
        breaks.append(t)
        knots.append(q)
        t += hold
        breaks.append(t)
        knots.append(q)
        capture_times.append(t)
        q_prev = q
    samples = np.column_stack(knots)
    trajectory = PiecewisePolynomial.CubicHermite(np.array(breaks), samples, np.zeros_like(samples))

    builder = DiagramBuilder()
    builder.AddSystem(station.diagram)
    add_joint_trajectory_source(builder, station, trajectory, "calibration_joint_trajectory")
    q_logger = LogVectorOutput(station.diagram.GetOutputPort("joint_position_measured"), builder, s.time_step)
    simulator, context, station_context = start_simulation(builder.Build(), station)
    for capture in station.captures:
        capture.set_read_times(context, capture_times)     # render only the frames read below
    simulator.Initialize()
    num_cameras = len(s.cameras)
    images = np.zeros((len(waypoints), num_cameras, s.cameras[0].height, s.cameras[0].width), dtype=np.uint8)
    stamps = np.full((len(waypoints), num_cameras), np.nan)
    q_measured = np.zeros((len(waypoints), 6))
    q_at_frames = np.zeros((len(waypoints), num_cameras, 6))
    qdot_measured = np.zeros((len(waypoints), 6))
    for i, t_capture in enumerate(capture_times):
        simulator.AdvanceTo(t_capture)
        for k in range(num_cameras):
            image = station.diagram.GetOutputPort(f"camera{k + 1}_image").Eval(station_context)
            images[i, k] = np.asarray(image.data)[:, :, 0]
            stamps[i, k] = station.diagram.GetOutputPort(f"camera{k + 1}_capture_time").Eval(station_context)[0]
        q_measured[i] = station.diagram.GetOutputPort("joint_position_measured").Eval(station_context)
        qdot_measured[i] = station.diagram.GetOutputPort("joint_velocity_measured").Eval(station_context)
        if progress is not None:
            name = names[i] if names else f"pose{i}"
            progress(f"simulate: {name} ({i + 1}/{len(waypoints)}) held at t = {t_capture:.2f} s, "
                     f"joint error {np.degrees(np.abs(q_measured[i] - waypoints[i]).max()):.3f} deg, "
                     f"frames at t = {', '.join(f'{v:.3f}' for v in stamps[i])} s")
    log = q_logger.FindLog(context)
    log_times, log_q = log.sample_times(), log.data()
    for i in range(len(waypoints)):
        for k in range(num_cameras):
            q_at_frames[i, k] = [np.interp(stamps[i, k], log_times, log_q[j]) for j in range(6)]
    return {"images": images, "capture_times": stamps, "q_measured": q_measured, "q_at_frames": q_at_frames,
            "qdot_measured": qdot_measured,
            "times": np.array(capture_times), "sim_seconds": float(capture_times[-1]),
            "wall_seconds": time.perf_counter() - start}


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


# ------------------------------------------------------------------------------ the whole run
@dc.dataclass
class SimulatedCalibration:
    """What :func:`simulated_calibration` returns."""
    observations: CalibrationObservations
    result: object
    truth: dict
    metrics: dict
    images: np.ndarray          # (N, C, H, W) uint8, views as simulated (before any skipping)
    poses: list                 # planned poses (see plan_target_poses)
    scenario: object
    station: object


def simulated_calibration(scenario, num_poses=8, sigma_px=0.0, skew=True, distortion="none", loss="linear",
                          seed=None, progress=None, metrics=None):
    """Plan, simulate, detect and calibrate (steps 1-4 of the module docstring).

    Parameters
    ----------
    scenario : Scenario
        The target is mounted on the gripper whatever ``calibration_target.mounted`` says.
    num_poses : int
    sigma_px : float
        Extra white noise added to the detected corners, pixels per coordinate.
    seed : int, optional
        Seed of the extra noise and of any random poses (default: ``scenario.seed``).
    metrics : dict, optional
        Filled in place as the run goes (so a failure still leaves what was measured).

    Returns
    -------
    SimulatedCalibration
    """
    from ..station import build_station

    say = progress or (lambda message: None)
    metrics = {} if metrics is None else metrics
    start = time.perf_counter()
    scenario = calibration_scenario(scenario)
    seed = scenario.seed if seed is None else int(seed)
    pattern, square = target_features(scenario)
    object_points = chessboard_object_points(pattern, square)
    station = build_station(scenario, cameras=True)
    metrics["build_seconds"] = time.perf_counter() - start
    poses = plan_target_poses(station, num_poses, seed=seed)
    names = [p["name"] for p in poses]
    for p in poses:
        vis = p["visibility"]
        say(f"plan: {p['name']}: tilt {np.linalg.norm(p['rotvec_deg_T']):.0f} deg about T axis "
            f"{np.round(p['rotvec_deg_T'] / max(np.linalg.norm(p['rotvec_deg_T']), 1e-9), 2).tolist()}, "
            f"board {', '.join(f'{d:.2f}' for d in vis['distance_m'])} m from the cameras, "
            f"{', '.join(f'{a:.0f}' for a in vis['obliquity_deg'])} deg oblique")
    metrics["planned_poses"] = len(poses)
    metrics["board_distance_m_min"] = float(min(min(p["visibility"]["distance_m"]) for p in poses))
    metrics["board_distance_m_max"] = float(max(max(p["visibility"]["distance_m"]) for p in poses))
    metrics["board_obliquity_deg_max"] = float(max(max(p["visibility"]["obliquity_deg"]) for p in poses))
    metrics["pose_tilt_deg"] = [float(np.linalg.norm(p["rotvec_deg_T"])) for p in poses]

    sim = simulate_views(station, np.array([p["q"] for p in poses]), progress=say, names=names)
    metrics["sim_seconds"] = sim["sim_seconds"]
    metrics["simulation_wall_seconds"] = sim["wall_seconds"]
    metrics["max_joint_speed_at_capture_rad_per_s"] = float(np.abs(sim["qdot_measured"]).max())
    metrics["max_joint_tracking_error_at_capture_deg"] = float(
        np.degrees(np.abs(sim["q_measured"] - np.array([p["q"] for p in poses])).max()))
    # X_BG of a view: forward kinematics of the measured joints at camera 1's frame; the tool
    # motion between the cameras' frames of the same view (the arm is held still) is reported.
    X_BG = np.array([station.kinematics.fk_tool(q) for q in sim["q_at_frames"][:, 0]])
    motion = [np.linalg.norm(station.kinematics.fk_tool(q_k)[:3, 3] - X[:3, 3]) for q_views, X in
              zip(sim["q_at_frames"], X_BG) for q_k in q_views]
    metrics["max_tool_motion_between_frames_mm"] = 1000.0 * float(max(motion))

    t0 = time.perf_counter()
    camera_names = list(station.names)
    image_points, skipped = detect_views(sim["images"], pattern, names, camera_names, progress=say)
    metrics["skipped_views"] = skipped
    seen = np.isfinite(image_points[..., 0, 0]).any(axis=0)
    if not seen.all():
        dropped = [names[i] for i in np.flatnonzero(~seen)]
        say(f"corners: no camera found the board in {', '.join(dropped)}; these poses are dropped")
    keep = np.flatnonzero(seen)
    if len(keep) < 3:
        raise NotEnoughViewsError(f"the board was found in only {len(keep)} of {len(names)} poses "
                                  f"({'; '.join(skipped)}); the calibration needs at least 3")
    image_points, X_BG_kept = image_points[:, keep], X_BG[keep]
    kept_names = [names[i] for i in keep]
    image_size = (scenario.cameras[0].width, scenario.cameras[0].height)
    truth = calibration_truth(station)
    prior = {"K": truth["K"], "X_BC": list(station.camera_poses), "X_GT": X_GT_of_scenario(scenario)}
    image_points, order_info = resolve_orders(image_points, object_points, pattern, X_BG_kept, image_size,
                                              camera_names, prior=prior)
    metrics["corner_order_prediction_agreement"] = order_info["prediction_agreement"]
    metrics["corner_order_flipped_cameras"] = order_info["flipped_cameras"]
    if sigma_px > 0:
        rng = np.random.default_rng([seed, 3])
        image_points = image_points + sigma_px * rng.standard_normal(image_points.shape)
    metrics["added_corner_noise_px"] = float(sigma_px)
    metrics["detection_wall_seconds"] = time.perf_counter() - t0
    # Corner accuracy of the detector on the rendered images (truth projection; evaluation only).
    residuals = []
    for k in range(image_points.shape[0]):
        for a, i in enumerate(keep):
            if np.all(np.isfinite(image_points[k, a])):
                p_W = transform_points(X_BG_kept[a] @ truth["X_GT"], object_points)
                residuals.append(image_points[k, a] - project_points(truth["K"][k], station.camera_poses[k], p_W))
    if residuals:
        residuals = np.concatenate(residuals)
        metrics["corner_error_vs_truth_rms_px"] = float(np.sqrt((residuals ** 2).sum(axis=1).mean()))
        metrics["corner_error_vs_truth_mean_px"] = residuals.mean(axis=0).tolist()
    observations = CalibrationObservations(object_points=object_points, image_points=image_points,
                                           image_size=image_size, X_BG=X_BG_kept, setup="eye-to-hand",
                                           view_names=kept_names, camera_names=camera_names)
    result = calibrate(observations, skew=skew, distortion=distortion, loss=loss)
    errors = compare_with_truth(result, truth)
    metrics.update(errors)
    metrics.update(error_std_metrics(result, errors))
    metrics["calibration_wall_seconds"] = result.wall_seconds
    metrics["num_views"] = observations.num_views
    metrics["total_wall_seconds"] = time.perf_counter() - start
    say(f"calibrated from {observations.num_views} poses: RMS {result.rms_px:.3f} px, X_BC1 "
        f"{errors['X_BC1_translation_error_mm']:.2f} mm / {errors['X_BC1_rotation_error_deg']:.3f} deg, "
        f"alpha1 {errors['cam1_alpha_rel_error_pct']:.3f} %, largest error/std "
        f"{metrics.get('max_error_over_std', float('nan')):.2f} ({metrics.get('max_error_over_std_key')})")
    return SimulatedCalibration(observations=observations, result=result, truth=truth, metrics=metrics,
                                images=sim["images"], poses=poses, scenario=scenario, station=station)


def _save_first_view_images(out, run):
    """The first calibrated view's images as PNG: raw and with the detected corners drawn."""
    import cv2

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    obs = run.observations
    first = obs.view_names[0]
    i_sim = [p["name"] for p in run.poses].index(first)
    pattern = target_features(run.scenario)[0]
    written = []
    for k, name in enumerate(obs.camera_names):
        image = run.images[i_sim, k]
        cv2.imwrite(str(out / f"{name}_{first}.png"), image)
        written.append(f"{name}_{first}.png")
        corners = obs.image_points[k, 0]
        if np.all(np.isfinite(corners)):
            color = cv2.cvtColor(image, cv2.COLOR_GRAY2BGR)
            cv2.drawChessboardCorners(color, pattern, corners.astype(np.float32).reshape(-1, 1, 2), True)
            cv2.imwrite(str(out / f"{name}_{first}_corners.png"), color)
            written.append(f"{name}_{first}_corners.png")
    return written


def run_simulated_calibration(args, metrics=None):
    """The ``vfdrake calibrate --simulate`` mode (see the module docstring).

    Parameters
    ----------
    args : argparse.Namespace
        ``scenario`` (path or None), ``poses`` (default 8), ``sigma`` (px, default 0), ``out``;
        optional ``no_skew``, ``distortion``, ``loss``.
    metrics : dict, optional
        Filled in place with the run's measurements (the command passes its metrics.json dict).

    Writes ``scenario.yaml`` (resolved, target mounted) and the first view's images
    (``camera1_pose0.png``, ``camera1_pose0_corners.png``, ...) to ``args.out``; the caller writes
    ``calibration.yaml``, ``corners.npz`` and ``metrics.json``.

    Returns
    -------
    (observations, result, truth)
        As :func:`vfdrake.commands.calibrate._run_simulate` expects.
    """
    from ..runio import progress
    from ..scenario import load_scenario, save_scenario

    metrics = {} if metrics is None else metrics
    out = Path(getattr(args, "out", None) or "out/calibrate")
    out.mkdir(parents=True, exist_ok=True)
    scenario = calibration_scenario(load_scenario(getattr(args, "scenario", None)))
    save_scenario(scenario, out / "scenario.yaml")
    num_poses = int(getattr(args, "poses", 8))
    sigma = float(getattr(args, "sigma", 0.0) or 0.0)
    progress(f"calibrate --simulate: scenario '{scenario.name}', {num_poses} poses, extra corner noise "
             f"{sigma} px, image noise {scenario.image.noise_sigma_gray} gray levels")
    run = simulated_calibration(scenario, num_poses=num_poses, sigma_px=sigma,
                                skew=not getattr(args, "no_skew", False),
                                distortion=getattr(args, "distortion", "none") or "none",
                                loss=getattr(args, "loss", "linear") or "linear", progress=progress,
                                metrics=metrics)
    metrics["images_written"] = _save_first_view_images(out, run)
    return run.observations, run.result, run.truth
