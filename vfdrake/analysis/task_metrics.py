"""The thesis's figures of a grasp and a drawing (3.2-3.4), from the logs in a simulation's Context.

Everything here reads a finished simulation: the VectorLogSinks of the diagram and the
supervisors' and detectors' state. Forces, poses and the ink come from ground truth
(``truth_*`` logs), never from what the controller measured: these are evaluations.
"""
from __future__ import annotations

import numpy as np

from ..control.plane_rls import plane_slope_error_deg
from ..geometry import invert_pose, rotation_angle_deg, transform_points
from ..systems.draw_supervisor import DRAW_PHASES
from ..systems.truth import poses_from_vector
from ..tool_geometry import X_PG_grasp, features

__all__ = ["grasp_metrics", "draw_metrics", "ink_polyline", "line_metrics", "truth_pose_at", "imperfection_metrics",
           "kinematic_error_max_mm", "ft_noise_at_rest_N"]


def _logs(loggers, context):
    return {k: v.FindLog(context) for k, v in loggers.items()}


def truth_pose_at(truth_poses, log, t):
    """{body name: X_WB} of the truth pose sample nearest time ``t`` (ground truth)."""
    times = log.sample_times()
    i = int(np.argmin(np.abs(times - t)))
    return poses_from_vector(log.data()[:, i], truth_poses.names)


def grasp_metrics(blocks, loggers, context, station, truth_poses, prefix=""):
    """Metrics of thesis 3.2: image error at convergence, grasp pose error in the pen's frame
    (ground truth), success (lifted with the pen held), and what the detection found.

    Parameters
    ----------
    blocks : vfdrake.diagrams.grasp.GraspBlocks
    loggers : dict of VectorLogSink
        With ``{prefix}features``, ``{prefix}reference`` and ``truth_poses``.
    context : the root Context of the finished simulation
    station : vfdrake.station.Station
    truth_poses : vfdrake.systems.truth.TruthBodyPoses
    prefix : str
        Key prefix of the grasp's servo loggers ("grasp_" in the task diagram).
    """
    sup = blocks.supervisor
    t_conv = sup.convergence_time(context)
    phase = sup.phase_name(context)
    m = {"grasp_phase": phase, "grasp_converged_s": t_conv if np.isfinite(t_conv) else None}
    detector_context = blocks.detector.GetMyContextFromRoot(context)
    history = blocks.detector.history(detector_context)
    m["grasp_detection_problems"] = "; ".join(f"detection {i} at {t:.2f} s: " + "; ".join(p)
                                              for i, t, p in history if p)
    m["grasp_view_retry"] = bool(sup.clear_view_moves_used(context))
    reference_context = blocks.reference.GetMyContextFromRoot(context)
    _, detection, _ = blocks.detector.result(detector_context)
    corrections = blocks.reference.specify(reference_context)[2] if detection is not None else np.zeros(2)
    for k in range(2):
        rms = detection.gripper_prediction_rms_px[k] if detection is not None else np.nan
        m[f"camera{k + 1}_gripper_prediction_rms_px"] = float(rms)
        m[f"camera{k + 1}_rotation_correction_deg"] = float(corrections[k])
    logs = _logs(loggers, context)
    times = logs[f"{prefix}features"].sample_times()
    truth_log = logs["truth_poses"]
    if np.isfinite(t_conv):
        i = int(np.argmin(np.abs(times - t_conv)))
        y = logs[f"{prefix}features"].data()[:, i]
        y_r = logs[f"{prefix}reference"].data()[:, i]
        m["grasp_image_error_px"] = float(np.mean(np.abs(y - y_r)))
        truth = truth_pose_at(truth_poses, truth_log, t_conv)
        X_WG = truth["gripper_base"] @ station.X_FG
        X_PG = invert_pose(truth["pen_body"]) @ X_WG
        X_PG_des = X_PG_grasp()
        dp = X_PG[:3, 3] - X_PG_des[:3, 3]
        m["grasp_position_error_x_mm"] = float(abs(dp[0]) * 1000)
        m["grasp_position_error_y_mm"] = float(abs(dp[1]) * 1000)
        m["grasp_position_error_z_mm"] = float(abs(dp[2]) * 1000)
        m["grasp_rotation_error_deg"] = rotation_angle_deg(X_PG[:3, :3], X_PG_des[:3, :3])
    # Success: lifted with the pen held (ground truth, evaluation only), at the end of the grasp.
    done = [t for t, phase_name, _ in sup.messages(context) if phase_name == "done"]
    t_end = done[0] if done else float(context.get_time())
    first = truth_pose_at(truth_poses, truth_log, 0.0)
    last = truth_pose_at(truth_poses, truth_log, t_end)
    lift = last["pen_body"][2, 3] - first["pen_body"][2, 3]
    X_SP_end = invert_pose(last["gripper_base"]) @ last["pen_body"]
    slip = float("nan")
    if np.isfinite(t_conv):
        close = truth_pose_at(truth_poses, truth_log, t_conv + 1.0)
        X_SP_close = invert_pose(close["gripper_base"]) @ close["pen_body"]
        slip = float(np.linalg.norm(X_SP_end[:3, 3] - X_SP_close[:3, 3]))
    m["pen_lift_m"] = float(lift)
    m["pen_slip_in_gripper_mm"] = slip * 1000
    m["grasp_success"] = bool(phase == "done" and lift > 0.05 and slip < 0.005)
    m["grasp_log"] = [f"{t:.2f} s {p}: {msg}" for t, p, msg in sup.messages(context)]
    return m


def draw_metrics(blocks, loggers, context, station, truth_poses, options):
    """Thesis 3.3-3.4 figures from the logs; forces from the TRUE contact force (ground truth).

    Parameters
    ----------
    blocks : vfdrake.diagrams.draw.DrawBlocks
    loggers : dict of VectorLogSink (the drawing's, :func:`vfdrake.diagrams.draw.draw_loggers`,
        and ``truth_poses``)
    context : the root Context of the finished simulation
    station : vfdrake.station.Station
    truth_poses : vfdrake.systems.truth.TruthBodyPoses
    options : vfdrake.diagrams.draw.DrawOptions
    """
    s = station.scenario
    wb = s.whiteboard
    sup = blocks.supervisor
    p_true = np.array([wb.p1, wb.p2, wb.p4])
    n_true = station.X_WBoard[:3, 2]
    m = {"draw_phase": sup.phase_name(context)}
    detector_context = blocks.detector.GetMyContextFromRoot(context)
    _, dots, _ = blocks.detector.result(detector_context)
    plan_id, plan = blocks.planner.plan(blocks.planner.GetMyContextFromRoot(context))
    problems = list(dots.problems) if dots is not None else []
    if plan is not None:
        problems += [p for p in plan.problems if p not in problems]
    m["draw_detection_problems"] = "; ".join(problems)
    m["dots_detected"] = int(len(dots.dots_B)) if dots is not None else 0
    m["dots_detected_B"] = np.asarray(dots.dots_B).tolist() if dots is not None else []
    planned = plan.dots_B if plan is not None else np.zeros((0, 3))
    if plan is not None and plan.dots_unreachable:
        m["dots_unreachable"] = plan.dots_unreachable
    if dots is not None and dots.plane_fit is not None:
        m["plane_fit_from_dots"] = list(map(float, dots.plane_fit))
    if plan is not None and plan.drawable:
        m["plane_prior"] = list(map(float, plan.plane_prior[0]))
    logs = _logs(loggers, context)
    tf = logs["truth_force_W"].sample_times()
    F_true = logs["truth_force_W"].data().T @ n_true
    t_contact = sup.first_contact_time(context)
    phase_t = logs["phase"].sample_times()
    phase = logs["phase"].data()[0]
    drawing = phase == DRAW_PHASES.index("draw")
    m["first_contact_s"] = t_contact if np.isfinite(t_contact) else None
    m["contact_losses"] = sup.contact_losses(context)
    if np.isfinite(t_contact) and drawing.any():
        t_end = phase_t[drawing][-1]
        window = (tf >= t_contact + 0.5) & (tf <= t_end)
        after = (tf >= t_contact - 0.2) & (tf <= t_end)
        F_r = options.force_reference_N
        m["force_rms_error_N"] = float(np.sqrt(np.mean((F_true[window] - F_r) ** 2))) if window.any() else None
        m["force_max_N"] = float(F_true[after].max()) if after.any() else None
        first = (tf >= t_contact - 0.2) & (tf <= t_contact + 1.5)
        m["force_overshoot_N"] = float(max(0.0, F_true[first].max() - F_r)) if first.any() else None
        seg = (tf >= t_contact + 0.2) & (tf <= t_end)
        dt = np.diff(tf).mean()
        m["contact_lost_s"] = float(np.sum(F_true[seg] < 0.05) * dt)
        m["drawing_seconds"] = float(t_end - t_contact)
        m.update(pen_tilt_metrics(truth_poses, loggers, context, n_true, t_contact + 0.5, t_end))
    else:
        m["force_max_N"] = float(F_true.max()) if F_true.size else None
    # Plane estimate at the end, and when it converged (slope within 0.2 deg and stayed).
    plane = logs["plane"].data()
    p_hat = plane[:, -1]
    m["p_hat"] = list(map(float, p_hat))
    m["p_true"] = list(map(float, p_true))
    m["plane_slope_error_deg"] = float(plane_slope_error_deg(p_hat, p_true))
    cx, cy = wb.center_xy
    m["plane_offset_error_mm"] = float(abs((p_hat[0] - p_true[0]) * cx + (p_hat[1] - p_true[1]) * cy +
                                           p_hat[2] - p_true[2]) * 1000)
    errors = np.array([plane_slope_error_deg(plane[:, i], p_true) for i in range(plane.shape[1])])
    ok = errors <= 0.2
    converged = None
    if ok[-1]:
        bad = np.where(~ok)[0]
        converged = float(phase_t[bad[-1] + 1]) if bad.size else float(phase_t[0])
    m["plane_converged_s"] = converged
    # The plane error the feed-forward works with while drawing (RMS over the drawing phase).
    n = min(errors.size, drawing.size)             # the plane and phase loggers share the control rate
    during = errors[:n][drawing[:n]]
    m["plane_slope_error_rms_deg"] = float(np.sqrt(np.mean(during ** 2))) if during.size else None
    # Ink: tip contact points while in contact (ground truth), against the true dots.
    ink = ink_polyline(station, truth_poses, loggers, context)
    m["ink_points"] = int(len(ink))
    true_dots = transform_points(station.X_WBoard, [[d.x, d.y, 0.0] for d in wb.dots])
    m.update(line_metrics(ink, true_dots, planned if len(planned) else None))
    m["draw_log"] = [f"{t:.2f} s {p}: {msg}" for t, p, msg in sup.messages(context)]
    return m


def pen_tilt_metrics(truth_poses, loggers, context, normal_W, t_start, t_end):
    """The pen's tilt from the TRUE board normal (ground truth, evaluation only) between
    ``t_start`` and ``t_end``, s: ``pen_tilt_mean_deg``, ``pen_tilt_max_deg`` (the pen body's
    x axis, toward the tip, against the inward normal; :func:`vfdrake.control.pen_orientation.pen_tilt_deg`)."""
    from ..control.pen_orientation import pen_tilt_deg
    if "pen_body" not in truth_poses.names:
        return {}
    poses = loggers["truth_poses"].FindLog(context)
    k = truth_poses.names.index("pen_body")
    t = poses.sample_times()
    rows = poses.data().T[(t >= t_start) & (t <= t_end)]
    tilts = [pen_tilt_deg(row[12 * k:12 * k + 12].reshape(3, 4)[:, 0], normal_W) for row in rows]
    if not tilts:
        return {"pen_tilt_mean_deg": None, "pen_tilt_max_deg": None}
    return {"pen_tilt_mean_deg": float(np.mean(tilts)), "pen_tilt_max_deg": float(np.max(tilts))}


def ink_polyline(station, truth_poses, loggers, context, threshold_N=0.05, board_tolerance_m=0.003):
    """Tip contact points on the board (N, 3): while the true contact force on the tip exceeds
    ``threshold_N`` and the contact point lies on the board's surface (ground truth)."""
    X_WBoard = station.X_WBoard
    n, origin = X_WBoard[:3, 2], X_WBoard[:3, 3]
    r = features("pen")["tip_radius"]
    force = loggers["truth_force_W"].FindLog(context)
    tf, F = force.sample_times(), force.data().T @ n
    poses = loggers["truth_poses"].FindLog(context)
    tip = truth_poses.names.index("pen_tip")
    points = []
    for t, row in zip(poses.sample_times(), poses.data().T):
        i = min(int(np.searchsorted(tf, t)), len(F) - 1)
        X = row[12 * tip:12 * tip + 12].reshape(3, 4)
        p = X[:, 3] - r * n
        if len(F) and F[i] > threshold_N and abs((p - origin) @ n) < board_tolerance_m:
            points.append(p)
    return np.array(points).reshape(-1, 3)


def line_metrics(ink, true_dots, detected_dots):
    """Deviation of the ink from the straight segments between the true dots, and dot errors."""
    if len(ink) < 2 or detected_dots is None or len(detected_dots) < 2:
        return {"line_deviation_max_mm": None, "line_deviation_rms_mm": None, "dot_error_max_mm": None}
    # The true dots in the drawing order the controller chose (match detected -> true).
    order = [int(np.argmin(np.linalg.norm(true_dots - d, axis=1))) for d in detected_dots]
    dots = true_dots[order]

    def distance_to_segments(p):
        best = np.inf
        for a, b in zip(dots[:-1], dots[1:]):
            ab = b - a
            s = np.clip((p - a) @ ab / (ab @ ab), 0.0, 1.0)
            best = min(best, np.linalg.norm(p - (a + s * ab)))
        return best
    d = np.array([distance_to_segments(p) for p in ink])
    dot_errors = [np.min(np.linalg.norm(ink - dot, axis=1)) for dot in dots[1:]]
    return {"line_deviation_max_mm": float(d.max() * 1000), "line_deviation_rms_mm": float(np.sqrt(np.mean(d ** 2)) * 1000),
            "dot_error_max_mm": float(max(dot_errors) * 1000), "dot_errors_mm": [float(e * 1000) for e in dot_errors]}


def kinematic_error_max_mm(loggers, context, station, truth_poses, phase_codes=None):
    """Largest distance (mm) between the tool centre where the plant has it (ground truth) and
    where the controller's nominal kinematics put it (forward kinematics of the measured joints),
    over the samples whose drawing phase is in ``phase_codes`` (default: the drawing phase).

    Returns None when no sample qualifies."""
    q_log = loggers["q"].FindLog(context)
    phase_log = loggers["phase"].FindLog(context)
    codes = [DRAW_PHASES.index("draw")] if phase_codes is None else list(phase_codes)
    selected = np.isin(phase_log.data()[0], codes)
    if not selected.any():
        return None
    truth_log = loggers["truth_poses"].FindLog(context)
    worst = 0.0
    for t, q in zip(q_log.sample_times()[selected], q_log.data()[:, selected].T):
        X_WG_true = truth_pose_at(truth_poses, truth_log, t)["gripper_base"] @ station.X_FG
        worst = max(worst, float(np.linalg.norm(X_WG_true[:3, 3] - station.kinematics.fk_tool(q)[:3, 3])))
    return worst * 1000.0


def ft_noise_at_rest_N(loggers, context, phase_names=("ready", "detect", "tare", "transport")):
    """The F/T noise at the controller's read (N, one standard deviation), measured in free air
    before the approach (at rest, then the slow transport above the first dot): the unfiltered
    contact force the controller reads (``force_raw``), from its sample-to-sample differences
    (robust to the tare's offset step and to the transport's slow inertial forces: 1.4826
    MAD(diff) / sqrt(2)). None with fewer than 5 samples. (At rest alone, ~13 samples at 15 Hz,
    two runs of the default scenario read 0.31 and 0.40 N.)"""
    force = loggers["force_raw"].FindLog(context)
    phase = loggers["phase"].FindLog(context).data()[0]
    n = min(len(phase), force.data().shape[1])
    rest = np.isin(phase[:n], [DRAW_PHASES.index(p) for p in phase_names])
    values = force.data()[0, :n][rest]
    if values.size < 5:
        return None
    diff = np.diff(values)
    return float(1.4826 * np.median(np.abs(diff - np.median(diff))) / np.sqrt(2.0))


def imperfection_metrics(scenario, k_z_controller, loggers, context, station, truth_poses):
    """The imperfections a run had (issue 15): ``servo_delay_s`` (the robot's reference delay
    plus half its sample period), ``kinematic_error_max_mm`` (:func:`kinematic_error_max_mm`),
    ``tip_stiffness_error_pct`` (|plant k_z - controller k_z| / plant k_z, %),
    ``camera_distortion_max_px`` (the largest displacement the lens distortion makes in either
    image) and ``ft_noise_std_N`` (:func:`ft_noise_at_rest_N`)."""
    robot = scenario.robot
    k_plant = scenario.pen.tip_stiffness_N_per_m
    distortion = 0.0
    for camera in scenario.cameras:
        if camera.distortion:
            from ..camera import distortion_max_displacement_px
            from ..scenario import camera_intrinsics_and_pose
            K, _ = camera_intrinsics_and_pose(camera)
            distortion = max(distortion, distortion_max_displacement_px(K, camera.distortion,
                                                                        (camera.width, camera.height)))
    return {"servo_delay_s": float(robot.servo_delay_s + 0.5 * robot.servo_sample_period_s),
            "kinematic_error_max_mm": kinematic_error_max_mm(loggers, context, station, truth_poses),
            "tip_stiffness_error_pct": float(abs(k_plant - k_z_controller) / k_plant * 100.0),
            "camera_distortion_max_px": float(distortion),
            "ft_noise_std_N": ft_noise_at_rest_N(loggers, context)}
