"""The grasp diagram (thesis 2.3, 3.2): detect the pen, specify y_r, 4-DOF IBVS, close, lift.

    station cameras -> FeatureTracker (15x15 windows + Kalman) -> IbvsControllerSystem (4-DOF
    stereo Jacobian, eqs. 2.18-2.25) -> GraspSupervisor -> ScrewToJointTrajectory (2.26-2.31)
    -> station joint servo -> plant

The controller sees only the calibration (``calibration`` dict: K1, K2, X_BC1, X_BC2), the
joint measurements and the images. Ground truth is read only by :class:`TruthRecorder` for the
metrics.
"""
from __future__ import annotations

import dataclasses as dc
import time

import numpy as np
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import LogVectorOutput

from ..camera import project_points
from ..geometry import invert_pose, rotation_angle_deg, transform_points
from ..runio import progress
from ..station import build_station
from ..systems.feature_tracker import FeatureTracker
from ..systems.ibvs import IbvsControllerSystem, ScrewToJointTrajectory
from ..systems.supervisor import GraspSupervisor
from ..tool_geometry import X_PG_grasp, gripper_dots_G, pen_dots_P
from ..vision.detection import detect_blobs, match_to_predictions, order_planar_pattern
from .common import TruthRecorder, camera_images, finish_run, servo_loggers

__all__ = ["GraspDiagram", "build_grasp_diagram", "detect_and_specify", "clear_view_configuration", "run_grasp",
           "PREGRASP_HEIGHT"]

#: Height of the pre-grasp pose above the grasp pose, m (along -z_G, i.e. up).
PREGRASP_HEIGHT = 0.06


@dc.dataclass
class GraspDiagram:
    diagram: object
    station: object
    tracker: object
    ibvs: object
    supervisor: object
    trajectory: object
    recorder: object
    loggers: dict
    calibration: dict
    period: float


def build_grasp_diagram(scenario, calibration, meshcat=None, gain=1.5, max_speed=0.08):
    """Wire station, tracker, IBVS, supervisor and trajectory block (see module docstring)."""
    h = 1.0 / scenario.control.rate_hz
    station = build_station(scenario, meshcat=meshcat, reader_period=h)
    cam = scenario.cameras[0]
    builder = DiagramBuilder()
    builder.AddSystem(station.diagram)
    sd = station.diagram
    n = 4
    tracker = builder.AddSystem(FeatureTracker(n, h, image_size=(cam.width, cam.height), image_type="grey"))
    tracker.set_name("feature_tracker")
    ibvs = builder.AddSystem(IbvsControllerSystem(calibration, station.kinematics, gripper_dots_G(), gain=gain,
                                                  max_translational_speed=max_speed, max_angular_speed=0.4))
    ibvs.set_name("ibvs")
    supervisor = builder.AddSystem(GraspSupervisor(h, n))
    supervisor.set_name("grasp_supervisor")
    q0 = np.radians(scenario.robot.q_initial_deg)
    trajectory = builder.AddSystem(ScrewToJointTrajectory(station.kinematics, h, q0,
                                                          max_joint_speed=np.radians([100, 100, 100, 250, 250, 300])))
    trajectory.set_name("screw_to_joint_trajectory")
    builder.Connect(sd.GetOutputPort("camera1_image"), tracker.GetInputPort("camera1_image"))
    builder.Connect(sd.GetOutputPort("camera2_image"), tracker.GetInputPort("camera2_image"))
    builder.Connect(ibvs.GetOutputPort("predicted_image_velocity"), tracker.GetInputPort("predicted_image_velocity"))
    for name in ("feature_positions", "feature_valid"):
        builder.Connect(tracker.GetOutputPort(name), ibvs.GetInputPort(name))
        builder.Connect(tracker.GetOutputPort(name), supervisor.GetInputPort(name))
    builder.Connect(supervisor.GetOutputPort("feature_reference"), ibvs.GetInputPort("feature_reference"))
    builder.Connect(supervisor.GetOutputPort("servo_mode"), ibvs.GetInputPort("servo_mode"))
    builder.Connect(sd.GetOutputPort("joint_position_measured"), ibvs.GetInputPort("joint_position_measured"))
    builder.Connect(trajectory.GetOutputPort("commanded_screw"), ibvs.GetInputPort("commanded_screw"))
    builder.Connect(ibvs.GetOutputPort("velocity_screw"), supervisor.GetInputPort("ibvs_screw"))
    builder.Connect(ibvs.GetOutputPort("ibvs_status"), supervisor.GetInputPort("ibvs_status"))
    builder.Connect(supervisor.GetOutputPort("velocity_screw"), trajectory.GetInputPort("velocity_screw"))
    builder.Connect(sd.GetOutputPort("joint_position_measured"), trajectory.GetInputPort("joint_position_measured"))
    builder.Connect(trajectory.GetOutputPort("joint_position_command"), sd.GetInputPort("joint_position_command"))
    builder.Connect(trajectory.GetOutputPort("joint_velocity_command"), sd.GetInputPort("joint_velocity_command"))
    builder.Connect(supervisor.GetOutputPort("gripper_command"), sd.GetInputPort("gripper_command"))
    plant = station.plant
    bodies = {"gripper_base": plant.GetBodyByName("gripper_base", station.gripper),
              "pen_body": plant.GetBodyByName("pen_body", station.pen)}
    recorder = builder.AddSystem(TruthRecorder(plant, bodies, h, sd.GetOutputPort("truth_body_poses").Allocate()))
    recorder.set_name("truth_recorder (evaluation only)")
    builder.Connect(sd.GetOutputPort("truth_body_poses"), recorder.get_input_port(0))
    loggers = servo_loggers(builder, station, tracker, supervisor, trajectory, h)
    loggers["q_command"] = LogVectorOutput(trajectory.GetOutputPort("joint_position_command"), builder, h)
    diagram = builder.Build()
    diagram.set_name("vfdrake_grasp")
    return GraspDiagram(diagram, station, tracker, ibvs, supervisor, trajectory, recorder, loggers, calibration, h)


def detect_and_specify(grasp, context, threshold=100.0, refine_camera_above_px=1.0):
    """Full-frame detection and the grasp end point (thesis 2.3), on the station's images.

    Gripper dots: blobs matched to their prediction from the measured joints, the kinematics
    and the calibration (a coarse guess: a common image offset is estimated). Pen dots: the
    planar pattern ordered by homography consistency (eq. 2.33), without any prediction. y_r:
    the pen's pose from its dots in both calibrated cameras (normal fixed to the table's up
    direction), then the gripper dots in the aligned (and pre-grasp) pose projected into each
    camera with the calibration (thesis 2.32).

    Coarse calibration: when the detected gripper dots lie more than ``refine_camera_above_px``
    (RMS) from their prediction, that camera's orientation (about its calibrated centre) and its
    fx, fy are re-estimated so that the gripper dots (forward kinematics of the measured joints,
    the robot as its own target) project onto their detections (:func:`_refine_camera`, 5
    parameters from 8 coordinates), and y_r is computed with the corrected cameras. Without this,
    a camera turned by 2 degrees (~30 px) makes the stereo pen fit spread the broken epipolar
    geometry (~25 px in camera 2's v, the rows the 4-DOF servo does not use) into the servoed
    rows: grasp errors of 2-5 cm (``vfdrake grasp-eval --study coarse``, K off by 5 %, each X_BC
    by 2 cm and 2 degrees). A good calibration (RMS below the threshold) is used as it is (the
    re-estimate would only add the centroid noise). ``None`` disables it. The servo's Jacobian
    keeps the calibration as given.

    Returns
    -------
    dict with ``gripper_uv`` (2, 4, 2), ``pen_uv`` (2, 5, 2), ``y_r_grasp``, ``y_r_pregrasp``
    (2, 4, 2), ``gripper_prediction_rms_px`` (2,), ``camera_rotation_correction_deg`` (2,; 0 when not
    refined) and ``problems`` (list of str; empty when everything was found).
    """
    from ..vision.grasp_spec import grasp_reference_stereo
    cal = grasp.calibration
    station = grasp.station
    images = camera_images(grasp.station, context)
    q = station.diagram.GetOutputPort("joint_position_measured").Eval(station.diagram.GetMyContextFromRoot(context))
    X_BG = station.kinematics.fk_tool(q)
    p_B_dots = transform_points(X_BG, gripper_dots_G())
    pen_top = pen_dots_P()
    h_top = pen_top[0, 2]
    model_xy = pen_top[:, :2]
    X_OP = np.eye(4)
    X_OP[2, 3] = -h_top                      # O: the pen's top face (z = 0 plane of the homography)
    X_PG = X_PG_grasp()
    X_PG_pre = X_PG.copy()
    X_PG_pre[:3, 3] += PREGRASP_HEIGHT * np.array([0.0, 0.0, 1.0])
    out = {"gripper_uv": np.full((2, 4, 2), np.nan), "pen_uv": np.full((2, len(model_xy), 2), np.nan),
           "y_r_grasp": np.full((2, 4, 2), np.nan), "y_r_pregrasp": np.full((2, 4, 2), np.nan), "problems": [],
           "gripper_prediction_rms_px": np.full(2, np.nan), "camera_rotation_correction_deg": np.zeros(2)}
    Ks, Xs = (cal["K1"], cal["K2"]), (cal["X_BC1"], cal["X_BC2"])
    Ks_spec, Xs_spec = list(Ks), list(Xs)
    reasons, ties = [None, None], [[], []]
    for k, (image, K, X_BC) in enumerate(zip(images, Ks, Xs)):
        blobs = detect_blobs(image, threshold=threshold)
        predicted = project_points(K, X_BC, p_B_dots)
        match = match_to_predictions(blobs.uv, predicted, gate_px=5.0, search_radius_px=40.0)
        out["gripper_uv"][k] = match.uv
        if np.any(match.blob_index < 0):
            out["problems"].append(f"camera{k + 1}: gripper dots not all found ({match.reasons})")
        found = np.isfinite(match.uv).all(axis=1)
        if found.any():
            out["gripper_prediction_rms_px"][k] = float(np.sqrt(np.mean((match.uv[found] - predicted[found]) ** 2)))
        if refine_camera_above_px is not None and out["gripper_prediction_rms_px"][k] > refine_camera_above_px:
            Ks_spec[k], Xs_spec[k], out["camera_rotation_correction_deg"][k] = _refine_camera(K, X_BC, p_B_dots,
                                                                                              match.uv)
        others = np.setdiff1d(np.arange(len(blobs.uv)), match.blob_index[match.blob_index >= 0])
        pen_uv, reason, ties[k] = _find_pen_pattern(blobs.uv[others], model_xy)
        if pen_uv is None:
            reasons[k] = reason
            continue
        out["pen_uv"][k] = pen_uv
    for k in range(2):
        other = 1 - k
        if reasons[k] is not None and ties[k] and np.all(np.isfinite(out["pen_uv"][other])):
            # Tied orderings in one camera (a nearby blob that fits the pattern too): the other
            # camera's identified dots decide, by stereo consistency.
            resolved = _resolve_with_other_camera(Ks[k], Xs[k], ties[k], Ks[other], Xs[other], out["pen_uv"][other])
            if resolved is not None:
                out["pen_uv"][k] = resolved
                reasons[k] = None
                out["pen_ambiguity_resolved_by_stereo"] = f"camera{k + 1}"
        if reasons[k] is not None:
            out["problems"].append(f"camera{k + 1}: pen dots not identified ({reasons[k]})")
    if np.all(np.isfinite(out["pen_uv"])):
        # y_r from the pen pose fitted in both calibrated cameras, its normal fixed to the table's
        # up direction (the pen lies on the table): the 12 x 2 cm dot pattern alone leaves the
        # tilt, which the 13 cm lever arm to the gripper dots would magnify, poorly determined.
        gripper_O = np.vstack([transform_points(X_OP @ X_PG, gripper_dots_G()),
                               transform_points(X_OP @ X_PG_pre, gripper_dots_G())])
        y_r, X_WO = grasp_reference_stereo(Ks_spec, Xs_spec, np.column_stack([model_xy, np.zeros(len(model_xy))]),
                                           out["pen_uv"], gripper_O, normal_prior_W=[0.0, 0.0, 1.0])
        out["y_r_grasp"], out["y_r_pregrasp"] = y_r[:, :4], y_r[:, 4:]
        out["X_BO"] = X_WO
    return out


def _refine_camera(K, X_BC, p_B, uv):
    """K and X_BC re-estimated so that the points p_B (n, 3) project onto uv (n, 2; NaN rows
    skipped): R_BC' = dR R_BC (the centre kept) and fx, fy scaled (principal point and skew
    kept), by least squares on the pixel error. With 2 points only dR; with fewer, unchanged.
    Returns (K', X_BC', angle of dR in degrees)."""
    from scipy.optimize import least_squares
    from ..geometry import make_pose, rotation_from_rotvec
    ok = np.isfinite(uv).all(axis=1)
    if ok.sum() < 2:
        return K, X_BC, 0.0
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


def _find_pen_pattern(blob_uv, model_xy, link_px=30.0):
    """The pen's dot pattern among the blobs: clusters of nearby blobs (the pen is compact, the
    board's dots are far apart), each ordered by homography consistency (eq. 2.33); the valid
    ordering with the lowest reprojection error wins.

    Returns (uv (N, 2) or None, reason, tied candidates: list of (N, 2) arrays when the
    orderings of a cluster tie, e.g. the pen's nib blob next to its dots, for
    :func:`_resolve_with_other_camera`)."""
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
        # The top face (z_O up) faces the camera: det H < 0 (no mirror orderings).
        order = order_planar_pattern(blob_uv[members], model_xy, orientation=-1)
        if order.valid and order.rms_px < best_rms:
            best, best_rms = blob_uv[members][order.blob_index], order.rms_px
        elif not order.valid:
            reasons.append(order.reason)
            ties += [blob_uv[members][c] for c in order.candidates]
    if best is None:
        return None, "; ".join(reasons) or "no cluster of blobs large enough for the pen pattern", ties
    return best, "", []


def _resolve_with_other_camera(K, X_BC, candidates, K_other, X_BC_other, uv_other, ratio=3.0):
    """Among tied orderings of the pen dots in one camera, the one consistent with the other
    camera's identified dots (stereo reprojection of the triangulated dots); None unless it is
    clearly best (``ratio`` times below the runner-up)."""
    from ..vision.triangulation import triangulate_points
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


#: Tool displacements (base frame, m) tried, in order, when the arm hides the pen from a camera.
CLEAR_VIEW_MOVES = ((0.0, 0.0, 0.10), (0.0, 0.10, 0.05), (0.0, -0.10, 0.05))


def clear_view_configuration(station, context, move_B):
    """Joint angles with the tool moved by ``move_B`` (m, base frame), same orientation; None if
    unreachable."""
    from ..kinematics import UnreachableError
    sd = station.diagram
    q = sd.GetOutputPort("joint_position_measured").Eval(sd.GetMyContextFromRoot(context))
    X = station.kinematics.fk_tool(q)
    X_clear = X.copy()
    X_clear[:3, 3] += np.asarray(move_B, float)
    try:
        return station.kinematics.ik(X_clear, q)
    except UnreachableError:
        return None


def _joint_move(grasp, simulator, context, q_target, timeout_s=6.0):
    """Drive the arm to ``q_target`` in joint space through the trajectory block's waypoint
    input, then hold, and wait for fresh camera frames."""
    trajectory_context = grasp.trajectory.GetMyMutableContextFromRoot(context)
    port = grasp.trajectory.GetInputPort("joint_waypoint")
    port.FixValue(trajectory_context, np.concatenate([[1.0], q_target]))
    sd = grasp.station.diagram
    t_end = context.get_time() + timeout_s
    while context.get_time() < t_end:
        simulator.AdvanceTo(context.get_time() + 0.1)
        q = sd.GetOutputPort("joint_position_measured").Eval(sd.GetMyContextFromRoot(context))
        if np.max(np.abs(q - q_target)) < 2e-3:
            break
    port.FixValue(trajectory_context, np.concatenate([[0.0], q_target]))
    simulator.AdvanceTo(context.get_time() + 0.3)


def run_grasp(scenario, calibration, sim_seconds=25.0, meshcat=None, out_dir=None):
    """Simulate the whole grasp; returns (metrics dict, GraspDiagram, context)."""
    grasp = build_grasp_diagram(scenario, calibration, meshcat=meshcat)
    simulator = Simulator(grasp.diagram)
    context = simulator.get_mutable_context()
    grasp.station.initialize(context)
    simulator.Initialize()
    visualizer = grasp.station.visualizer
    if visualizer is not None:
        visualizer.StartRecording()
    start = time.perf_counter()
    simulator.AdvanceTo(0.1)                # first frames of both cameras
    spec = detect_and_specify(grasp, context)
    retried = False
    sd = grasp.station.diagram
    q_start = sd.GetOutputPort("joint_position_measured").Eval(sd.GetMyContextFromRoot(context)).copy()
    for move in CLEAR_VIEW_MOVES:
        if not spec["problems"]:
            break
        # The arm itself can hide a pen dot from a camera (the gripper's dot plate over the pen):
        # look again from a pose moved aside, as an operator would.
        progress("grasp: " + "; ".join(spec["problems"]) + f": moving the tool by {list(move)} m and looking again")
        _joint_move(grasp, simulator, context, q_start)
        q_clear = clear_view_configuration(grasp.station, context, move)
        if q_clear is None:
            continue
        _joint_move(grasp, simulator, context, q_clear)
        spec = detect_and_specify(grasp, context)
        retried = True
    metrics = {"grasp_detection_problems": "; ".join(spec["problems"]), "grasp_view_retry": retried}
    for k in range(2):
        metrics[f"camera{k + 1}_gripper_prediction_rms_px"] = float(spec["gripper_prediction_rms_px"][k])
        metrics[f"camera{k + 1}_rotation_correction_deg"] = float(spec["camera_rotation_correction_deg"][k])
    if spec["problems"]:
        progress("grasp: detection problems: " + "; ".join(spec["problems"]))
    tracker_context = grasp.tracker.GetMyMutableContextFromRoot(context)
    grasp.tracker.set_feature_positions(tracker_context, spec["gripper_uv"])
    if np.all(np.isfinite(spec["y_r_grasp"])):
        grasp.supervisor.set_references(grasp.supervisor.GetMyMutableContextFromRoot(context),
                                        spec["y_r_pregrasp"].ravel(), spec["y_r_grasp"].ravel())
    supervisor_context = grasp.supervisor.GetMyContextFromRoot(context)
    t = context.get_time()
    last_phase = None
    while t < sim_seconds:
        t = min(sim_seconds, t + 1.0)
        simulator.AdvanceTo(t)
        phase = grasp.supervisor.phase_name(supervisor_context)
        if phase != last_phase:
            progress(f"grasp: t = {t:.1f} s, phase {phase}")
            last_phase = phase
        if phase in ("done", "abort", "wait"):
            break
    wall = time.perf_counter() - start
    metrics.update(grasp_metrics(grasp, context, spec))
    finish_run(metrics, context, wall, visualizer, grasp.supervisor.log, "grasp_log")
    metrics["trajectory_log"] = [f"{t_:.2f} s {s}: {m}" for t_, s, m in grasp.trajectory.log[:20]]
    return metrics, grasp, context


def grasp_metrics(grasp, context, spec):
    """Metrics of thesis 3.2-3.3 from the logs and the ground-truth recorder."""
    sup = grasp.supervisor
    sc = sup.GetMyContextFromRoot(context)
    t_conv = sup.convergence_time(sc)
    phase = sup.phase_name(sc)
    m = {"grasp_phase": phase, "grasp_converged_s": t_conv if np.isfinite(t_conv) else None}
    logs = {k: v.FindLog(context) for k, v in grasp.loggers.items()}
    times = logs["features"].sample_times()
    if np.isfinite(t_conv):
        i = int(np.argmin(np.abs(times - t_conv)))
        y = logs["features"].data()[:, i]
        y_r = logs["reference"].data()[:, i]
        m["grasp_image_error_px"] = float(np.mean(np.abs(y - y_r)))
        truth = grasp.recorder.at(t_conv)
        X_WS, X_WP = truth["gripper_base"], truth["pen_body"]
        X_WG = X_WS @ grasp.station.X_FG
        X_PG = invert_pose(X_WP) @ X_WG
        X_PG_des = X_PG_grasp()
        dp = X_PG[:3, 3] - X_PG_des[:3, 3]
        m["grasp_position_error_x_mm"] = float(abs(dp[0]) * 1000)
        m["grasp_position_error_y_mm"] = float(abs(dp[1]) * 1000)
        m["grasp_position_error_z_mm"] = float(abs(dp[2]) * 1000)
        m["grasp_rotation_error_deg"] = rotation_angle_deg(X_PG[:3, :3], X_PG_des[:3, :3])
    # Success: lifted with the pen held (ground truth, evaluation only).
    first, last = grasp.recorder.samples[0][1], grasp.recorder.samples[-1][1]
    lift = last["pen_body"][2, 3] - first["pen_body"][2, 3]
    X_SP_end = invert_pose(last["gripper_base"]) @ last["pen_body"]
    X_SP_close = None
    if np.isfinite(t_conv):
        close = grasp.recorder.at(t_conv + 1.0)
        X_SP_close = invert_pose(close["gripper_base"]) @ close["pen_body"]
    slip = float(np.linalg.norm(X_SP_end[:3, 3] - X_SP_close[:3, 3])) if X_SP_close is not None else float("nan")
    m["pen_lift_m"] = float(lift)
    m["pen_slip_in_gripper_mm"] = slip * 1000
    m["grasp_success"] = bool(phase == "done" and lift > 0.05 and slip < 0.005)
    return m
