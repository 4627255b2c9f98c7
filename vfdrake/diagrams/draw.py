"""The drawing diagram (thesis 2.4, 3.3-3.4): lines between the board dots at 2 N.

    cameras -> FeatureTracker (pen tip, 15x15 window + Kalman) -> IbvsControllerSystem (3-DOF /
    plane-constrained, eqs. 2.21-2.25) -> ForceLoop (eqs. 2.47-2.49) -> ScrewToJointTrajectory
    (2.26-2.31) -> station;  F/T -> ForcePipeline -> ForceLoop, PlaneEstimator (2.50-2.51),
    DrawSupervisor (phases, safety).

The board dots come from the images (full-frame detection in both cameras, stereo matching and
triangulation with the calibration), never from the scenario's list; ground truth is read only
by the recorders for the metrics.
"""
from __future__ import annotations

import dataclasses as dc
import time

import numpy as np
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource, LogVectorOutput

from ..camera import project_points
from ..control.plane_rls import plane_prior_from_dots, plane_slope_error_deg
from ..geometry import invert_pose, transform_points
from ..runio import progress
from ..station import build_station
from ..systems.drawing import (DRAW_PHASES, BoardNormalInSensorFrame, DrawSupervisor, ForceLoop, ForcePipeline,
                               PlaneEstimator)
from ..systems.feature_tracker import FeatureTracker
from ..systems.ibvs import IbvsControllerSystem, ScrewToJointTrajectory
from ..systems.image_mask import StaticDotMask
from ..tool_geometry import R_WG_drawing, X_PG_grasp, features, gripper_dots_G, marker_in_tool_frame, \
    marker_offset_while_pressing, marker_points_at_dots, pen_dots_P, tip_in_tool_frame, tool_pose_for_tip
from ..vision.detection import detect_blobs, match_to_predictions
from ..vision.triangulation import triangulate_points
from .common import TruthRecorder, camera_images, finish_run, servo_loggers

__all__ = ["DrawOptions", "DrawDiagram", "build_draw_diagram", "ready_configuration", "reorient_waypoints",
           "detect_board_dots", "first_target_outside_images", "run_draw"]

@dc.dataclass
class DrawOptions:
    """Controller settings of the drawing (defaults: the full method of the thesis)."""
    force_reference_N: float = 2.0
    force_gain: float = 0.008            # K_F, m/(N s)
    vision_gain: float = 1.5             # K_v, 1/s
    draw_speed: float = 0.02             # m/s, IBVS saturation while drawing
    approach_speed: float = 0.01         # m/s
    force_filter_hz: float = 8.0
    feed_forward: bool = True            # eq. 2.48 (the Z part of the constrained screw)
    estimate_plane: bool = True          # RLS (2.50); False: plane taken horizontal
    lookahead_rows: bool = True          # eq. 2.51
    lookahead_direction: str = "chord"   # "chord" (stereo displacement) or "jacobian" ([J_v^3]^-1 (y_r - y))
    plan_rows: bool = True               # eq. 2.51 on the planned segments between the detected dots
    plan_dot_std_m: float = 2e-3         # stereo error of a detected dot along the board normal, m
    force_limit_N: float = 15.0
    tare_seconds: float = 0.5            # F/T tare at rest before the transport (averaging time)
    force_along_normal: bool = True      # measure the force along the estimated board normal (else the pen axis)
    hover_height: float = 0.03           # m above the first dot before the guarded approach
    dark_threshold: float = 70.0         # I_t of the dot extraction, gray levels
    targets_on_plane: bool = True        # dot references recomputed on the estimated plane
    #: (frequencies Hz, amplitudes N) of a multisine added to the force reference once drawing
    #: starts (frequency analysis, :mod:`vfdrake.analysis.force_loop`); None: constant F_r.
    force_sweep: object = None


@dc.dataclass
class DrawDiagram:
    diagram: object
    station: object
    tracker: object
    ibvs: object
    force_loop: object
    pipeline: object
    estimator: object
    supervisor: object
    trajectory: object
    recorder: object
    loggers: dict
    calibration: dict
    options: DrawOptions
    period: float
    masks: list


def ready_configuration(station, q_reference=None):
    """Joint angles with the held pen pointing down, its tip at the taught ready point
    (``scenario.robot.draw_ready_tip_xyz``)."""
    s = station.scenario
    q_ref = np.radians(s.robot.q_initial_deg) if q_reference is None else q_reference
    p_tip = np.asarray(s.robot.draw_ready_tip_xyz, dtype=float)
    return station.kinematics.ik(tool_pose_for_tip(p_tip, R_WG_drawing()), q_ref)


def build_draw_diagram(scenario, calibration, options=None, meshcat=None):
    """Wire the drawing diagram; ``scenario.pen.start`` should be "gripper"."""
    options = options or DrawOptions()
    h = 1.0 / scenario.control.rate_hz
    station = build_station(scenario, meshcat=meshcat, reader_period=h)
    cam = scenario.cameras[0]
    sd = station.diagram
    builder = DiagramBuilder()
    builder.AddSystem(station.diagram)
    tip_G = tip_in_tool_frame()
    from ..vision.kalman import KalmanParameters
    tracker = builder.AddSystem(FeatureTracker(1, h, image_size=(cam.width, cam.height), image_type="grey",
                                               threshold=options.dark_threshold,
                                               kalman=KalmanParameters(period=h, max_misses=8)))
    tracker.set_name("pen_marker_tracker")
    ibvs = builder.AddSystem(IbvsControllerSystem(calibration, station.kinematics, marker_in_tool_frame()[None, :],
                                                  gain=options.vision_gain, max_translational_speed=0.1,
                                                  max_angular_speed=0.2, lookahead=options.lookahead_direction))
    ibvs.set_name("ibvs")
    pipeline = builder.AddSystem(ForcePipeline(h, pen_axis_S=[1.0, 0.0, 0.0], cutoff_hz=options.force_filter_hz))
    pipeline.set_name("ft_pipeline")
    loop = builder.AddSystem(ForceLoop(force_gain=options.force_gain, approach_speed=options.approach_speed,
                                       feed_forward=options.feed_forward))
    loop.set_name("force_loop")
    k_z = scenario.pen.tip_stiffness_N_per_m
    estimator = builder.AddSystem(PlaneEstimator(
        h, station.kinematics, tip_G, k_z, p_hat0=[0.0, 0.0, 0.0], use_lookahead_rows=options.lookahead_rows,
        tip_radius=features("pen")["tip_radius"], fixed=not options.estimate_plane))
    estimator.set_name("plane_rls")
    supervisor = builder.AddSystem(DrawSupervisor(h, force_limit=options.force_limit_N, tare_seconds=options.tare_seconds,
                                                  lookahead=options.lookahead_rows, draw_speed=options.draw_speed,
                                                  calibration=calibration if options.targets_on_plane else None))
    supervisor.set_name("draw_supervisor")
    q0 = np.radians(scenario.robot.q_initial_deg)
    trajectory = builder.AddSystem(ScrewToJointTrajectory(station.kinematics, h, q0,
                                                          max_joint_speed=np.radians([100, 100, 100, 250, 250, 300])))
    trajectory.set_name("screw_to_joint_trajectory")
    if options.force_sweep is None:
        force_ref = builder.AddSystem(ConstantVectorSource([options.force_reference_N]))
    else:
        from ..systems.force_loop_model import ForceReferenceSweep
        frequencies, amplitudes = options.force_sweep
        force_ref = builder.AddSystem(ForceReferenceSweep(h, options.force_reference_N, frequencies, amplitudes,
                                                          draw_phase_index=DRAW_PHASES.index("draw")))
    force_ref.set_name("force_reference")
    force_ref_port = force_ref.get_output_port(0)

    C = builder.Connect
    masks = []
    for i in (1, 2):
        mask = builder.AddSystem(StaticDotMask(cam.width, cam.height))
        mask.set_name(f"camera{i}_board_dot_mask")
        C(sd.GetOutputPort(f"camera{i}_image"), mask.get_input_port(0))
        C(mask.get_output_port(0), tracker.GetInputPort(f"camera{i}_image"))
        # A repeated frame (dropped by the grabber) is no new data: the tracker coasts on it.
        C(sd.GetOutputPort(f"camera{i}_capture_time"), tracker.GetInputPort(f"camera{i}_capture_time"))
        masks.append(mask)
    C(tracker.GetOutputPort("feature_status"), ibvs.GetInputPort("feature_status"))
    C(ibvs.GetOutputPort("predicted_image_velocity"), tracker.GetInputPort("predicted_image_velocity"))
    for name in ("feature_positions", "feature_valid"):
        C(tracker.GetOutputPort(name), ibvs.GetInputPort(name))
        C(tracker.GetOutputPort(name), supervisor.GetInputPort(name))
    C(supervisor.GetOutputPort("feature_reference"), ibvs.GetInputPort("feature_reference"))
    C(supervisor.GetOutputPort("lookahead_reference"), ibvs.GetInputPort("lookahead_reference"))
    C(supervisor.GetOutputPort("servo_mode"), ibvs.GetInputPort("servo_mode"))
    C(supervisor.GetOutputPort("speed_limit"), ibvs.GetInputPort("speed_limit"))
    C(sd.GetOutputPort("joint_position_measured"), ibvs.GetInputPort("joint_position_measured"))
    C(trajectory.GetOutputPort("commanded_screw"), ibvs.GetInputPort("commanded_screw"))
    C(estimator.GetOutputPort("plane_estimate"), ibvs.GetInputPort("plane_estimate"))
    C(sd.GetOutputPort("ft_wrench"), pipeline.GetInputPort("ft_wrench"))
    if options.force_along_normal:
        normal_axis = builder.AddSystem(BoardNormalInSensorFrame(station.kinematics))
        normal_axis.set_name("board_normal_in_sensor_frame")
        C(estimator.GetOutputPort("plane_estimate"), normal_axis.GetInputPort("plane_estimate"))
        C(sd.GetOutputPort("joint_position_measured"), normal_axis.GetInputPort("joint_position_measured"))
        C(normal_axis.GetOutputPort("force_axis_S"), pipeline.GetInputPort("force_axis_S"))
    C(ibvs.GetOutputPort("velocity_screw"), loop.GetInputPort("vision_screw"))
    C(pipeline.GetOutputPort("contact_force"), loop.GetInputPort("contact_force"))
    C(supervisor.GetOutputPort("force_mode"), loop.GetInputPort("force_mode"))
    C(force_ref_port, loop.GetInputPort("force_reference"))
    if options.force_sweep is not None:
        C(supervisor.GetOutputPort("phase"), force_ref.GetInputPort("phase"))
    C(loop.GetOutputPort("velocity_screw"), trajectory.GetInputPort("velocity_screw"))
    C(sd.GetOutputPort("joint_position_measured"), trajectory.GetInputPort("joint_position_measured"))
    C(trajectory.GetOutputPort("joint_position_command"), sd.GetInputPort("joint_position_command"))
    C(trajectory.GetOutputPort("joint_velocity_command"), sd.GetInputPort("joint_velocity_command"))
    C(sd.GetOutputPort("joint_position_measured"), estimator.GetInputPort("joint_position_measured"))
    C(tracker.GetOutputPort("feature_valid"), estimator.GetInputPort("feature_valid"))
    C(pipeline.GetOutputPort("pen_axis_force"), estimator.GetInputPort("contact_force"))     # the spring's force
    C(ibvs.GetOutputPort("lookahead_velocity"), estimator.GetInputPort("lookahead_velocity"))
    C(supervisor.GetOutputPort("estimator_enable"), estimator.GetInputPort("estimator_enable"))
    C(pipeline.GetOutputPort("contact_force"), supervisor.GetInputPort("contact_force"))
    C(ibvs.GetOutputPort("ibvs_status"), supervisor.GetInputPort("ibvs_status"))
    C(supervisor.GetOutputPort("ft_tare_request"), sd.GetInputPort("ft_tare_request"))
    C(supervisor.GetOutputPort("joint_waypoint"), trajectory.GetInputPort("joint_waypoint"))
    C(sd.GetOutputPort("joint_position_measured"), supervisor.GetInputPort("joint_position_measured"))
    C(estimator.GetOutputPort("plane_estimate"), supervisor.GetInputPort("plane_estimate"))
    C(estimator.GetOutputPort("plane_covariance"), supervisor.GetInputPort("plane_covariance"))
    gripper_closed = builder.AddSystem(ConstantVectorSource([1.0]))
    C(gripper_closed.get_output_port(), sd.GetInputPort("gripper_command"))

    plant = station.plant
    bodies = {"gripper_base": plant.GetBodyByName("gripper_base", station.gripper),
              "pen_body": plant.GetBodyByName("pen_body", station.pen),
              "pen_tip": plant.GetBodyByName("pen_tip", station.pen)}
    recorder = builder.AddSystem(TruthRecorder(plant, bodies, min(h, 1 / 60), sd.GetOutputPort("truth_body_poses").Allocate()))
    recorder.set_name("truth_recorder (evaluation only)")
    C(sd.GetOutputPort("truth_body_poses"), recorder.get_input_port(0))
    loggers = servo_loggers(builder, station, tracker, supervisor, trajectory, h)
    loggers.update({
        "force": LogVectorOutput(pipeline.GetOutputPort("contact_force"), builder, h),
        "force_raw": LogVectorOutput(pipeline.GetOutputPort("raw_contact_force"), builder, h),
        "plane": LogVectorOutput(estimator.GetOutputPort("plane_estimate"), builder, h),
        "truth_force_W": LogVectorOutput(sd.GetOutputPort("truth_tip_contact_force_W"), builder, 0.01),
        "force_reference": LogVectorOutput(force_ref_port, builder, h),
    })
    if options.force_sweep is not None:
        loggers["sweep_start"] = LogVectorOutput(force_ref.GetOutputPort("sweep_start_time"), builder, h)
    diagram = builder.Build()
    diagram.set_name("vfdrake_draw")
    return DrawDiagram(diagram, station, tracker, ibvs, loop, pipeline, estimator, supervisor, trajectory,
                       recorder, loggers, calibration, options, h, masks)


def detect_board_dots(station, calibration, context, threshold=70.0):
    """Board dots from the images: full-frame blobs minus the tool's own features, stereo-matched
    and triangulated with the calibration; ordered by nearest neighbour from the pen tip.

    Returns
    -------
    dict with ``tip_uv`` (2, 2), ``dots_B`` (n, 3) in drawing order, ``plane_fit`` (p1, p2, p4) of
    the triangulated dots, ``problems`` (list of str).
    """
    cal = calibration
    Ks, Xs = (cal["K1"], cal["K2"]), (cal["X_BC1"], cal["X_BC2"])
    images = camera_images(station, context)
    q = station.diagram.GetOutputPort("joint_position_measured").Eval(station.diagram.GetMyContextFromRoot(context))
    X_BG = station.kinematics.fk_tool(q)
    tool_points = np.vstack([transform_points(X_BG, gripper_dots_G()),
                             transform_points(X_BG @ invert_pose(X_PG_grasp()), pen_dots_P())])
    tip_B = transform_points(X_BG, tip_in_tool_frame()[None, :])
    marker_B = transform_points(X_BG, marker_in_tool_frame()[None, :])
    problems, tip_uv, candidates = [], np.full((2, 2), np.nan), []
    all_blobs = [detect_blobs(image, threshold=threshold) for image in images]
    for k, blobs in enumerate(all_blobs):
        match = match_to_predictions(blobs.uv, project_points(Ks[k], Xs[k], marker_B), gate_px=6.0,
                                     search_radius_px=25.0)
        if match.blob_index[0] < 0:
            problems.append(f"camera{k + 1}: pen marker not found ({match.reasons[0]})")
        tip_uv[k] = match.uv[0]
        # Blobs of the tool itself (gripper dots, pen dots, tip) are not board dots, nor are blobs
        # cut by the image border (a dark part of the arm at the edge; a board dot is whole).
        tool_uv = project_points(Ks[k], Xs[k], np.vstack([tool_points, tip_B]))
        height, width = np.asarray(images[k]).shape[:2]
        radius = np.sqrt(np.asarray(blobs.area, float) / np.pi)
        border = np.minimum.reduce([blobs.uv[:, 0], blobs.uv[:, 1], width - 1 - blobs.uv[:, 0],
                                    height - 1 - blobs.uv[:, 1]]) if len(blobs.uv) else np.zeros(0)
        keep = [uv for i, uv in enumerate(blobs.uv)
                if i != match.blob_index[0] and np.min(np.linalg.norm(tool_uv - uv, axis=1)) >= 8.0
                and border[i] > radius[i] + 2.0]
        candidates.append(np.array(keep).reshape(-1, 2))
    dots = stereo_match_coplanar(Ks, Xs, candidates[0], candidates[1], problems,
                                 z_range=(station.scenario.table.height - 0.05, station.scenario.table.height + 0.6),
                                 exclude_B=np.vstack([tool_points, tip_B, marker_B]))
    dots = np.array(dots).reshape(-1, 3)
    if len(dots) < 2:
        problems.append(f"only {len(dots)} board dot(s) found in both cameras")
        return {"tip_uv": tip_uv, "dots_B": dots, "plane_fit": None, "problems": problems}
    # Drawing order: nearest neighbour, starting from the dot nearest the pen tip.
    order = [int(np.argmin(np.linalg.norm(dots[:, :2] - tip_B[0, :2], axis=1)))]
    while len(order) < len(dots):
        rest = [i for i in range(len(dots)) if i not in order]
        order.append(rest[int(np.argmin(np.linalg.norm(dots[rest] - dots[order[-1]], axis=1)))])
    dots = dots[order]
    dots_uv = [project_points(Ks[k], Xs[k], dots) for k in range(2)]
    dots_radius_px = [np.full(len(dots), 3.5) for _ in range(2)]
    dots_uv_measured = [uv.copy() for uv in dots_uv]        # the blob centroids (reprojection if unmatched)
    for k, blobs in enumerate(all_blobs):
        for j, uv in enumerate(dots_uv[k]):
            d = np.linalg.norm(blobs.uv - uv, axis=1) if len(blobs.uv) else np.array([np.inf])
            if d.min() < 2.0:
                dots_radius_px[k][j] = float(np.sqrt(blobs.area[int(np.argmin(d))] / np.pi))
                dots_uv_measured[k][j] = blobs.uv[int(np.argmin(d))]
    A = np.column_stack([dots[:, 0], dots[:, 1], np.ones(len(dots))])
    plane_fit = np.linalg.lstsq(A, dots[:, 2], rcond=None)[0] if len(dots) >= 3 else np.array(
        [0.0, 0.0, dots[:, 2].mean()])
    return {"tip_uv": tip_uv, "dots_B": dots, "plane_fit": plane_fit, "problems": problems, "dots_uv": dots_uv,
            "dots_uv_measured": dots_uv_measured, "dots_radius_px": dots_radius_px}


def stereo_match_coplanar(Ks, Xs, uv1, uv2, problems, z_range, exclude_B=None, max_reprojection_px=2.0,
                          max_plane_rms_m=0.004, exclude_radius_m=0.06):
    """Which dot in camera 2 is which in camera 1: the assignment whose triangulated points are
    consistent (reprojection) and coplanar.

    The cameras' epipolar lines are nearly horizontal (thesis: v1 ~ v2), so dots on one image
    row are ambiguous pairwise; every one-to-one assignment (at most 7 dots) is scored by the
    summed reprojection error plus a penalty on the RMS distance of the points from their
    least-squares plane, and points near the tool are dropped.
    """
    import itertools
    n1, n2 = len(uv1), len(uv2)
    if n1 == 0 or n2 == 0:
        return np.zeros((0, 3))
    if max(n1, n2) > 7:
        problems.append(f"{n1} and {n2} dot candidates: too many to match (at most 7)")
        return np.zeros((0, 3))
    P = np.full((n1, n2, 3), np.nan)
    E = np.full((n1, n2), np.inf)
    for i in range(n1):
        tri = triangulate_points(Ks[0], Xs[0], np.repeat(uv1[i:i + 1], n2, 0), Ks[1], Xs[1], uv2)
        err = np.asarray(tri.reprojection_error_px).reshape(n2, -1).max(axis=1)
        for j in range(n2):
            p = np.asarray(tri.p_W[j])
            near_tool = exclude_B is not None and np.min(np.linalg.norm(exclude_B - p, axis=1)) < exclude_radius_m
            if err[j] < max_reprojection_px and z_range[0] < p[2] < z_range[1] and not near_tool:
                P[i, j], E[i, j] = p, err[j]
    best, best_cost = None, np.inf
    small, large = (range(n1), n2) if n1 <= n2 else (range(n2), n1)
    for perm in itertools.permutations(range(large), len(small)):
        pairs = [(i, j) if n1 <= n2 else (j, i) for i, j in zip(small, perm)]
        pairs = [(i, j) for i, j in pairs if np.isfinite(E[i, j])]
        if len(pairs) < 2:
            continue
        pts = np.array([P[i, j] for i, j in pairs])
        if len(pts) >= 3:
            A = np.column_stack([pts[:, 0], pts[:, 1], np.ones(len(pts))])
            residual = pts[:, 2] - A @ np.linalg.lstsq(A, pts[:, 2], rcond=None)[0]
            plane_rms = float(np.sqrt(np.mean(residual ** 2)))
        else:
            plane_rms = 0.0
        if plane_rms > max_plane_rms_m:
            continue
        # More dots is better; then low reprojection error and flatness.
        cost = -10.0 * len(pairs) + sum(E[i, j] for i, j in pairs) + plane_rms / 0.001
        if cost < best_cost:
            best, best_cost = pts, cost
    if best is None:
        problems.append("no consistent, coplanar stereo assignment of the board dots")
        return np.zeros((0, 3))
    return best


def tip_targets(calibration, dots_B, normal_B, hover_height, tip_radius, marker_offset_B):
    """Image references (n + 1, 4) of the pen's marker: tip above dot 1, then on each dot.

    ``marker_offset_B`` is the vector from the tip centre to the marker in the base frame (the
    drawing orientation is constant).
    """
    cal = calibration
    points = np.vstack([marker_points_at_dots(dots_B[:1], normal_B, tip_radius, marker_offset_B, hover_height),
                        marker_points_at_dots(dots_B, normal_B, tip_radius, marker_offset_B)])
    return np.hstack([project_points(cal["K1"], cal["X_BC1"], points), project_points(cal["K2"], cal["X_BC2"], points)])


def reorient_waypoints(station, q_now, q_ready, clearance_m=0.15):
    """Joint waypoints from the end of the grasp to the ready pose that keep the pen clear.

    A straight joint-space move from the grasp (pen lying across the gripper, low over the
    table) to the drawing orientation swings the pen through a large wrist rotation: on a
    randomized table layout its tip can strike the table or the board on the way (the sweep
    measured 11 N). The move goes instead: straight up from where the grasp ended, to
    ``clearance_m`` above the higher of that pose and the ready pose; across at that height
    turning the pen (the big wrist motion, far from anything); straight down to the ready pose.
    Waypoints that IK cannot reach are dropped (the move then degrades to the direct one).

    Returns
    -------
    numpy.ndarray, shape (n, 6), the last row ``q_ready``.
    """
    from ..kinematics import UnreachableError
    kin = station.kinematics
    X_now, X_ready = kin.fk_tool(q_now), kin.fk_tool(q_ready)
    z_safe = max(X_now[2, 3], X_ready[2, 3]) + float(clearance_m)
    waypoints, q_ref = [], np.asarray(q_now, float)
    for X in (X_now, X_ready):
        X_up = X.copy()
        X_up[2, 3] = z_safe
        try:
            q_ref = kin.ik(X_up, q_ref)
            waypoints.append(q_ref)
        except UnreachableError:
            continue
    waypoints.append(np.asarray(q_ready, float))
    return np.array(waypoints)


def first_target_outside_images(targets, width, height, margin_px=10.0):
    """Index of the first target row ([u1 v1 u2 v2], px) outside either image with
    ``margin_px`` of room (the tracking window), or None when all are inside."""
    targets = np.atleast_2d(np.asarray(targets, dtype=float))
    u, v = targets[:, 0::2], targets[:, 1::2]
    inside = np.all(np.isfinite(targets), axis=1) & np.all((u >= margin_px) & (u <= width - 1 - margin_px) &
                                                            (v >= margin_px) & (v <= height - 1 - margin_px), axis=1)
    return None if inside.all() else int(np.argmin(inside))


def run_draw(scenario, calibration, options=None, meshcat=None, sim_seconds=90.0, initial_state=None):
    """Simulate the drawing; returns (metrics, draw, context).

    Without ``initial_state`` the pen starts held in the nominal grasp at the ready pose (the
    ``vfdrake draw`` case). With ``initial_state`` (the plant state at the end of a grasp, same
    scenario) the arm first turns the held pen toward the board in joint space (``reorient``),
    carrying whatever grasp error the grasp left.
    """
    options = options or DrawOptions()
    probe = build_station(dc.replace(scenario, pen=dc.replace(scenario.pen, start="gripper")), cameras=False)
    if initial_state is None:
        scenario = dc.replace(scenario, pen=dc.replace(scenario.pen, start="gripper"))
        q_ready = ready_configuration(probe)
        scenario = dc.replace(scenario, robot=dc.replace(scenario.robot, q_initial_deg=list(np.degrees(q_ready))))
    else:
        q_now = np.asarray(initial_state)[:6]
        scenario = dc.replace(scenario, robot=dc.replace(scenario.robot, q_initial_deg=list(np.degrees(q_now))))
        q_ready = ready_configuration(probe, q_reference=q_now)
    draw = build_draw_diagram(scenario, calibration, options, meshcat=meshcat)
    simulator = Simulator(draw.diagram)
    context = simulator.get_mutable_context()
    draw.station.initialize(context)
    sup_context = draw.supervisor.GetMyMutableContextFromRoot(context)
    if initial_state is not None:
        plant = draw.station.plant
        plant.SetPositionsAndVelocities(plant.GetMyMutableContextFromRoot(context), np.asarray(initial_state))
        draw.supervisor.set_reorient(sup_context, reorient_waypoints(draw.station, q_now, q_ready))
    simulator.Initialize()
    visualizer = draw.station.visualizer
    if visualizer is not None:
        visualizer.StartRecording()
    start = time.perf_counter()
    simulator.AdvanceTo(0.3)
    while draw.supervisor.phase_name(sup_context) == "reorient" and context.get_time() < 30.0:
        simulator.AdvanceTo(context.get_time() + 0.5)
    if draw.supervisor.phase_name(sup_context) == "reorient":
        raise RuntimeError("the arm did not reach the ready pose within 30 s")
    if initial_state is not None:
        progress(f"draw: ready pose reached at t = {context.get_time():.1f} s")
        simulator.AdvanceTo(context.get_time() + 0.3)     # settle, fresh frames
    spec = detect_board_dots(draw.station, calibration, context)
    metrics = {"draw_detection_problems": "; ".join(spec["problems"]), "dots_detected": int(len(spec["dots_B"])),
               "dots_detected_B": np.asarray(spec["dots_B"]).tolist()}
    if spec["problems"]:
        progress("draw: detection problems: " + "; ".join(spec["problems"]))
    R_BG = draw.station.kinematics.fk_tool(q_ready)[:3, :3]
    marker_offset = marker_offset_while_pressing(R_BG, options.force_reference_N / scenario.pen.tip_stiffness_N_per_m)
    normal = np.array([0.0, 0.0, 1.0])
    if len(spec["dots_B"]) >= 2 and np.all(np.isfinite(spec["tip_uv"])):
        targets = tip_targets(calibration, spec["dots_B"], normal, options.hover_height, features("pen")["tip_radius"],
                              marker_offset)
        # The pen's marker must stay in both images (with room for the tracking window) at every
        # dot: the drawing stops before the first dot where it would not, and says so.
        first = first_target_outside_images(targets, scenario.cameras[0].width, scenario.cameras[0].height)
        if first is not None:
            where = "the hover point above dot 1" if first == 0 else f"dot {first}"
            message = (f"{where}: the pen's marker would leave a camera image there (reference "
                       f"{np.round(targets[first], 1).tolist()} px); drawing only the dots before it")
            spec["problems"].append(message)
            metrics["draw_detection_problems"] = "; ".join(spec["problems"])
            metrics["dots_unreachable"] = int(len(targets) - max(first, 1))
            progress(f"draw: {message}")
            keep = max(first - 1, 0)
            spec["dots_B"] = spec["dots_B"][:keep]
            spec["dots_uv_measured"] = [uv[:keep] for uv in spec["dots_uv_measured"]]
            targets = targets[:keep + 1]
    if len(spec["dots_B"]) >= 2 and np.all(np.isfinite(spec["tip_uv"])):
        fit = spec["plane_fit"]
        use_plan = options.estimate_plane and options.lookahead_rows and options.plan_rows
        p_hat0, P0 = plane_prior_from_dots(spec["dots_B"], options.plan_dot_std_m, use_segments=use_plan)
        if use_plan:
            metrics["plane_from_planned_segments"] = list(map(float, p_hat0))
        draw.estimator.reset(draw.estimator.GetMyMutableContextFromRoot(context), p_hat0, P0)
        draw.tracker.set_feature_positions(draw.tracker.GetMyMutableContextFromRoot(context), spec["tip_uv"])
        draw.supervisor.set_targets(sup_context, targets, dots_uv=np.hstack(spec["dots_uv_measured"]),
                                    marker_offset_B=marker_offset,
                                    tip_radius=features("pen")["tip_radius"])
        for k, mask in enumerate(draw.masks):
            uv = spec["dots_uv"][k]
            mask.set_dots(mask.GetMyMutableContextFromRoot(context), uv, spec["dots_radius_px"][k] + 1.0)
        metrics["plane_fit_from_dots"] = list(map(float, fit))
    t, last = context.get_time(), None
    while t < sim_seconds:
        t = min(sim_seconds, t + 1.0)
        simulator.AdvanceTo(t)
        phase = draw.supervisor.phase_name(sup_context)
        segment = int(draw.supervisor._x(sup_context)[1])
        if (phase, segment) != last:
            progress(f"draw: t = {t:.1f} s, phase {phase}, target {segment}")
            last = (phase, segment)
        if phase in ("done", "safety_stop", "wait", "ready"):
            if phase != "safety_stop" or t > draw.supervisor.log[-1][0] + 1.5:
                break
    wall = time.perf_counter() - start
    metrics.update(draw_metrics(draw, context, spec))
    finish_run(metrics, context, wall, visualizer, draw.supervisor.log, "draw_log")
    return metrics, draw, context


def draw_metrics(draw, context, spec):
    """Thesis 3.3-3.4 figures from the logs; forces from the TRUE contact force (ground truth)."""
    s = draw.station.scenario
    wb = s.whiteboard
    p_true = np.array([wb.p1, wb.p2, wb.p4])
    n_true = draw.station.X_WBoard[:3, 2]
    sup_ctx = draw.supervisor.GetMyContextFromRoot(context)
    m = {"draw_phase": draw.supervisor.phase_name(sup_ctx)}
    logs = {k: v.FindLog(context) for k, v in draw.loggers.items()}
    tf = logs["truth_force_W"].sample_times()
    F_true = logs["truth_force_W"].data().T @ n_true
    t_contact = draw.supervisor.first_contact_time(sup_ctx)
    phase_t = logs["phase"].sample_times()
    phase = logs["phase"].data()[0]
    draw_index = DRAW_PHASES.index("draw")
    drawing = phase == draw_index
    m["first_contact_s"] = t_contact if np.isfinite(t_contact) else None
    if np.isfinite(t_contact) and drawing.any():
        t_end = phase_t[drawing][-1]
        window = (tf >= t_contact + 0.5) & (tf <= t_end)
        after = (tf >= t_contact - 0.2) & (tf <= t_end)
        F_r = draw.options.force_reference_N
        m["force_rms_error_N"] = float(np.sqrt(np.mean((F_true[window] - F_r) ** 2))) if window.any() else None
        m["force_max_N"] = float(F_true[after].max()) if after.any() else None
        first = (tf >= t_contact - 0.2) & (tf <= t_contact + 1.5)
        m["force_overshoot_N"] = float(max(0.0, F_true[first].max() - F_r)) if first.any() else None
        seg = (tf >= t_contact + 0.2) & (tf <= t_end)
        dt = np.diff(tf).mean()
        m["contact_lost_s"] = float(np.sum(F_true[seg] < 0.05) * dt)
        m["drawing_seconds"] = float(t_end - t_contact)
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
    ink = ink_polyline(draw, context)
    m["ink_points"] = int(len(ink))
    true_dots = transform_points(draw.station.X_WBoard, [[d.x, d.y, 0.0] for d in wb.dots])
    m.update(line_metrics(ink, true_dots, spec.get("dots_B")))
    return m


def ink_polyline(draw, context, threshold_N=0.05, board_tolerance_m=0.003):
    """Tip contact points on the board (N, 3): while the true contact force on the tip exceeds
    ``threshold_N`` and the contact point lies on the board's surface (ground truth)."""
    X_WBoard = draw.station.X_WBoard
    n, origin = X_WBoard[:3, 2], X_WBoard[:3, 3]
    r = features("pen")["tip_radius"]
    logs = draw.loggers["truth_force_W"].FindLog(context)
    tf, F = logs.sample_times(), logs.data().T @ n
    points = []
    for t, poses in draw.recorder.samples:
        i = min(int(np.searchsorted(tf, t)), len(F) - 1)
        p = poses["pen_tip"][:3, 3] - r * n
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
