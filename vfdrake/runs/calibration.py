"""Calibration runs: the simulated calibration, the ``vfdrake calibrate`` modes, the controller's calibration.

**Simulated calibration** (``vfdrake calibrate --simulate``, issue 3): the station of
:mod:`vfdrake.station` is built with the chessboard target welded to the gripper
(``scenario.calibration_target``, thesis 3.1: 8 x 6 = 48 inner corners of 16.5 mm); the arm is
driven through N poses, both cameras are rendered and the rig is calibrated from the corners
found in the rendered images, then compared with the scenario's ground truth. Steps of
:func:`simulated_calibration` (the pure steps are :mod:`vfdrake.calibration.target_views`):

1. **Poses**: :func:`~vfdrake.calibration.target_views.plan_target_poses`.
2. **Simulation** (:func:`simulate_views`). A cubic joint trajectory (zero velocity at every
   waypoint) drives the station's joint servo through the poses; each pose is held
   ``HOLD_SECONDS`` so the arm settles and both cameras (30 Hz, unsynchronized) capture a frame
   of the still arm. The gripper pose X_BG of a view is the forward kinematics of the
   *measured* joint angles at the capture (what a robot controller reports).
3. **Corners**: :func:`~vfdrake.calibration.target_views.detect_views` and
   :func:`~vfdrake.calibration.target_views.resolve_orders`; a pose no camera sees is dropped.
   Optional extra white noise ``sigma_px`` (pixels) is added to the detected corners. The
   renderer does not anti-alias, so the corners of the ~8 px squares are found to only ~0.2 px
   RMS (0.35 px when the board's edges run along the pixel grid, hence the default mount turns
   the rows 30 degrees in the board plane); ``corner_error_vs_truth_rms_px`` reports it.
4. **Calibration**: :func:`vfdrake.calibration.pipeline.calibrate` (Zhang, Tsai-Lenz, joint least
   squares; thesis 2.2), the comparison with the truth
   (:func:`~vfdrake.calibration.target_views.calibration_truth`) and each error over its
   reported standard deviation (:func:`~vfdrake.calibration.target_views.error_std_metrics`).

**The calibrate modes** (each writes ``calibration.yaml``, ``corners.npz``, the metrics and the
per-view RMS plot ``view_rms.png``, :func:`write_calibration_outputs`): :func:`calibrate_from_corners`,
:func:`calibrate_from_images`, :func:`calibrate_monte_carlo`, :func:`calibrate_simulated`; ``--export`` is
:func:`export_calibration`; ``--montecarlo --std-check N`` is :func:`calibrate_std_check`.

**The controller's calibration** (K1, K2, X_BC1, X_BC2 and ``source``, the dict the grasp and
draw diagrams take): :func:`obtain_calibration` (ideal, from a file checked against the
scenario's cameras by :func:`calibration_for_scenario`, or a fresh simulated calibration) and
:func:`calibration_from_station` (the true parameters).
"""
from __future__ import annotations

import dataclasses as dc
import json
import time
from pathlib import Path

import numpy as np

from ..calibration.io import EXPORT_FORMATS
from ..calibration.observations import CalibrationObservations, NotEnoughViewsError
from ..calibration.pipeline import calibrate, chessboard_object_points, compare_with_truth
from ..calibration.target_views import (X_GT_of_scenario, calibration_scenario, calibration_truth, detect_views,
                                        error_std_metrics, plan_target_poses, resolve_orders, target_features)
from ..camera import project_points
from ..errors import BadInputError
from ..geometry import transform_points
from ..runio import progress as print_progress, to_jsonable
from ..scenario import Scenario, load_scenario, with_features

__all__ = [
    "HOLD_SECONDS", "MAX_JOINT_SPEED", "simulate_views", "SimulatedCalibration", "simulated_calibration",
    "save_view_images", "VIEW_IMAGE_SCALE", "run_simulated_calibration", "write_calibration_outputs",
    "record_view_rms", "calibrate_from_corners", "calibrate_from_images", "image_folder_setup", "report_coverage",
    "compare_calibration_with_opencv", "calibrate_monte_carlo", "calibrate_std_check", "calibrate_simulated",
    "EXPORT_FORMATS", "export_calibration",
    "calibration_from_station", "calibration_for_scenario", "obtain_calibration",
]

#: Time each pose is held before its images are taken, s: the servo (T_rob = 0.1 s, outer
#: position loop 5/s) settles to ~0.01 deg, so the arm moves < 0.05 mm between the two cameras'
#: unsynchronized frames.
HOLD_SECONDS = 0.6

#: Fastest joint speed of the moves between poses, rad/s (sets each move's duration).
MAX_JOINT_SPEED = 1.2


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
    if station.visualizer is not None:
        station.visualizer.StartRecording()            # the calibration replay (calibrate/replay.html)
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
    if station.visualizer is not None:
        station.visualizer.StopRecording()
        station.visualizer.PublishRecording()
    log = q_logger.FindLog(context)
    log_times, log_q = log.sample_times(), log.data()
    for i in range(len(waypoints)):
        for k in range(num_cameras):
            q_at_frames[i, k] = [np.interp(stamps[i, k], log_times, log_q[j]) for j in range(6)]
    return {"images": images, "capture_times": stamps, "q_measured": q_measured, "q_at_frames": q_at_frames,
            "qdot_measured": qdot_measured,
            "times": np.array(capture_times), "sim_seconds": float(capture_times[-1]),
            "wall_seconds": time.perf_counter() - start}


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
                          seed=None, progress=None, metrics=None, meshcat=None):
    """Plan, simulate, detect and calibrate (steps 1-4 of the module docstring; no files written).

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
    meshcat : pydrake.geometry.Meshcat, optional
        Records the calibration's motion for a replay.

    Returns
    -------
    SimulatedCalibration
    """
    from ..station import build_station

    say = progress or (lambda message: None)
    metrics = {} if metrics is None else metrics
    start = time.perf_counter()
    # The calibration reads the chessboard's corners from rendered images, whatever the run's
    # ``image.features`` (projected dots have no chessboard). Nothing draws: no ink dashes (their
    # presence alone changes a few far pixels of VTK's render, corners by up to 0.47 px).
    scenario = with_features(calibration_scenario(scenario), "rendered")
    scenario = dc.replace(scenario, image=dc.replace(scenario.image, ink_visible=False))
    seed = scenario.seed if seed is None else int(seed)
    pattern, square = target_features(scenario)
    object_points = chessboard_object_points(pattern, square)
    station = build_station(scenario, cameras=True, meshcat=meshcat)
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
    metrics["solve_wall_seconds"] = result.wall_seconds
    metrics["num_views"] = observations.num_views
    say(f"calibrated from {observations.num_views} poses: RMS {result.rms_px:.3f} px, X_BC1 "
        f"{errors['X_BC1_translation_error_mm']:.2f} mm / {errors['X_BC1_rotation_error_deg']:.3f} deg, "
        f"alpha1 {errors['cam1_alpha_rel_error_pct']:.3f} %, largest error/std "
        f"{metrics.get('max_error_over_std', float('nan')):.2f} ({metrics.get('max_error_over_std_key')})")
    return SimulatedCalibration(observations=observations, result=result, truth=truth, metrics=metrics,
                                images=sim["images"], poses=poses, scenario=scenario, station=station)




#: How much the calibration's corner images are enlarged for reading (320 x 240 -> 960 x 720).
VIEW_IMAGE_SCALE = 3


def save_view_images(out, run, scale=VIEW_IMAGE_SCALE):
    """Every view's images as PNG: the first view raw, and each view of each camera with the
    detected corners drawn, enlarged ``scale`` times for reading.

    Parameters
    ----------
    out : path
        Folder (created).
    run : SimulatedCalibration
    scale : int
        Enlargement of the corner images (nearest-neighbour, so the pixels stay visible; the
        corners are drawn at their sub-pixel positions on the enlarged image).

    Returns
    -------
    list of str
        The file names written (``camera1_pose0.png``, ``camera1_pose0_corners.png``,
        ``camera1_pose1_corners.png``, ...); a view in which the camera found no board gets its
        image with "board not found" on it.
    """
    import cv2

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    obs = run.observations
    names = [p["name"] for p in run.poses]
    first = obs.view_names[0]
    pattern = target_features(run.scenario)[0]
    scale = max(int(scale), 1)
    written = []
    for k, camera in enumerate(obs.camera_names):
        cv2.imwrite(str(out / f"{camera}_{first}.png"), run.images[names.index(first), k])
        written.append(f"{camera}_{first}.png")
        for i_sim, view in enumerate(names):
            image = run.images[i_sim, k]
            color = cv2.cvtColor(cv2.resize(image, None, fx=scale, fy=scale, interpolation=cv2.INTER_NEAREST),
                                 cv2.COLOR_GRAY2BGR)
            corners = obs.image_points[k, obs.view_names.index(view)] if view in obs.view_names else None
            if corners is not None and np.all(np.isfinite(corners)):
                enlarged = (corners + 0.5) * scale - 0.5          # pixel centres at integers (OpenCV)
                cv2.drawChessboardCorners(color, pattern, enlarged.astype(np.float32).reshape(-1, 1, 2), True)
                label = f"{camera} {view}: {len(corners)} corners"
            else:
                label = f"{camera} {view}: board not found"
            cv2.putText(color, label, (10, 30), cv2.FONT_HERSHEY_SIMPLEX, 0.8, (0, 0, 200), 2, cv2.LINE_AA)
            cv2.imwrite(str(out / f"{camera}_{view}_corners.png"), color)
            written.append(f"{camera}_{view}_corners.png")
    return written


def _scenario(scenario):
    """A Scenario as given, or loaded from a YAML path (None: the default scenario)."""
    return scenario if isinstance(scenario, Scenario) else load_scenario(scenario)


def run_simulated_calibration(scenario=None, *, poses=8, sigma_px=0.0, out="out/calibrate", seed=None, skew=True,
                              distortion="none", loss="linear", metrics=None, progress=print_progress, replay=False):
    """The ``vfdrake calibrate --simulate`` run (see the module docstring).

    Parameters
    ----------
    scenario : Scenario, path or None
        The rig; a path is loaded, None is the default scenario. The target is mounted on the
        gripper whatever ``calibration_target.mounted`` says.
    poses : int
        Robot poses (views), at least 3.
    sigma_px : float
        Extra white noise added to the detected corners, pixels per coordinate.
    out : path
        Output folder (created).
    seed : int, optional
        Seed of the extra corner noise and of any random poses beyond the planned eight (default:
        the scenario's ``seed``; the station's image noise always uses the scenario's ``seed``).
    skew, distortion, loss
        Model and loss of the calibration (:func:`vfdrake.calibration.pipeline.calibrate`);
        ``distortion="auto"``: ``"k1"`` when the scenario's cameras have a lens distortion, else
        ``"none"`` (recorded as ``metrics["distortion_model"]``).
    metrics : dict, optional
        Filled in place with the run's measurements (the command passes its metrics.json dict).
    progress : callable(str), optional
        Progress lines (default: :func:`vfdrake.runio.progress`, on stderr).
    replay : bool
        Also write ``replay.html``: the calibration's robot poses with the target (Meshcat,
        localhost only), with the cameras' frustums.

    Writes ``scenario.yaml`` (resolved, target mounted), the first view's images and every view's
    corners, enlarged (``camera1_pose0.png``, ``camera1_pose0_corners.png``, ...,
    :func:`save_view_images`) to ``out``; the caller writes
    ``calibration.yaml``, ``corners.npz`` and ``metrics.json`` (:func:`calibrate_simulated` does).

    Returns
    -------
    (observations, result, truth)
        CalibrationObservations, CalibrationResult and the truth dict of
        :func:`~vfdrake.calibration.target_views.calibration_truth`.
    """
    from ..scenario import save_scenario

    metrics = {} if metrics is None else metrics
    out = Path(out or "out/calibrate")
    out.mkdir(parents=True, exist_ok=True)
    scenario = with_features(calibration_scenario(_scenario(scenario)), "rendered")     # its images are rendered
    save_scenario(scenario, out / "scenario.yaml")
    if distortion == "auto":
        from ..camera import has_distortion
        distortion = "k1" if any(has_distortion(c.distortion) for c in scenario.cameras) else "none"
    metrics["distortion_model"] = distortion or "none"
    num_poses = int(poses)
    sigma = float(sigma_px or 0.0)
    say = progress or (lambda message: None)
    say(f"calibrate --simulate: scenario '{scenario.name}', {num_poses} poses, extra corner noise "
        f"{sigma} px, image noise {scenario.image.noise_sigma_gray} gray levels")
    meshcat = None
    if replay:
        from pydrake.geometry import Meshcat, MeshcatParams
        meshcat = Meshcat(MeshcatParams(host="localhost"))
    run = simulated_calibration(scenario, num_poses=num_poses, sigma_px=sigma, skew=skew,
                                distortion=distortion or "none", loss=loss or "linear", seed=seed, progress=say,
                                metrics=metrics, meshcat=meshcat)
    if meshcat is not None:
        from .replay import add_camera_frustums, set_close_camera
        set_close_camera(meshcat, run.station.X_WBoard[:3, 3], offset_W=(-0.8, -0.7, 0.6))
        add_camera_frustums(meshcat, scenario)
        (out / "replay.html").write_text(meshcat.StaticHtml())
        metrics["replay"] = "replay.html"
    metrics["images_written"] = save_view_images(out, run)
    from ..analysis.task_views import write_calibration_views
    metrics["camera_views"] = write_calibration_views(out, run.images, run.observations.image_points,
                                                      run.observations.view_names, [p["name"] for p in run.poses])
    return run.observations, run.result, run.truth


# ------------------------------------------------------------------------------ the calibrate modes
def image_folder_setup(directory, setup=None):
    """The setup of an image folder (:func:`vfdrake.calibration.io.image_folder_setup`)."""
    from ..calibration.io import image_folder_setup as setup_of_folder

    return setup_of_folder(directory, setup)


def report_coverage(metrics, observations, result, progress=print_progress):
    """Corner coverage per camera and the undetermined distortion coefficients, printed and in ``metrics``.

    ``metrics["coverage"]`` gets :func:`~vfdrake.calibration.diagnostics.corner_coverage` (per
    camera: ``hull_fraction`` of the image, ``u_range_px``, ``v_range_px``); ``metrics["warnings"]``
    (a list, created if needed) gets one line per estimated distortion coefficient whose standard
    deviation exceeds its magnitude
    (:func:`~vfdrake.calibration.diagnostics.undetermined_distortion_warnings`).
    """
    from ..calibration.diagnostics import coverage_summary, corner_coverage, undetermined_distortion_warnings

    coverage = corner_coverage(observations)
    metrics["coverage"] = coverage
    for line in coverage_summary(coverage, observations.image_size):
        progress(line)
    warnings = undetermined_distortion_warnings(result.final, result.std, list(observations.camera_names))
    for warning in warnings:
        progress(f"warning: {warning}")
    metrics.setdefault("warnings", []).extend(warnings)
    return metrics


def _check_opencv_comparison(observations):
    from ..errors import BadInputError

    if observations.setup != "camera-only":
        raise BadInputError(f"--compare-opencv: compares camera-only calibrations with cv2.stereoCalibrate; this "
                            f"one is {observations.setup} (pass --setup camera-only)")


def compare_calibration_with_opencv(metrics, observations, result, progress=print_progress):
    """``--compare-opencv``: the result against ``cv2.stereoCalibrate`` on the same problem, printed and
    in ``metrics["opencv_comparison"]`` (:func:`vfdrake.calibration.opencv_reference.compare_with_opencv`).

    Raises
    ------
    BadInputError
        Not a camera-only calibration (with robot poses OpenCV solves another problem).
    """
    from ..calibration.opencv_reference import compare_with_opencv

    _check_opencv_comparison(observations)
    comparison = compare_with_opencv(result, observations)
    metrics["opencv_comparison"] = comparison
    cameras = ", ".join(
        f"cam{k + 1} fx {comparison[f'cam{k + 1}_fx']:.2f} / {comparison[f'cam{k + 1}_opencv_fx']:.2f}, "
        f"fy {comparison[f'cam{k + 1}_fy']:.2f} / {comparison[f'cam{k + 1}_opencv_fy']:.2f}"
        for k in range(observations.num_cameras))
    progress(f"OpenCV ({'stereoCalibrate' if observations.num_cameras > 1 else 'calibrateCamera'}, "
             f"{comparison['distortion_model']} lens model, {comparison['opencv_views']} views): RMS ours "
             f"{comparison['rms_px']:.4f} px, OpenCV {comparison['opencv_rms_px']:.4f} px "
             f"({comparison['rms_above_opencv_pct']:+.2f} %); focal lengths ours / OpenCV: {cameras} px "
             f"(largest difference {comparison['focal_length_max_difference_pct']:.3f} %)")
    if comparison["skew_estimated"]:
        progress("note: ours estimated the skew, OpenCV has none: --no-skew compares the same model")
    return comparison


def write_calibration_outputs(out, metrics, observations, result, truth=None, extra=None, progress=print_progress):
    """``corners.npz``, ``calibration.yaml`` and the result's metrics (into ``metrics``, in place).

    Parameters
    ----------
    out : path
        Output folder (exists).
    metrics : dict
        Gets ``rms_px``, ``before_rms_px``, ``solve_wall_seconds`` (the calibration's solve),
        ``joint_optimization_seconds``, ``num_views``, ``num_cameras``, ``setup``, ``cam<k>_rms_px``,
        the per-view RMS and outlier views of :func:`record_view_rms` (which writes
        ``view_rms.png`` to ``out``) and, with ``truth``, the errors of
        :func:`~vfdrake.calibration.pipeline.compare_with_truth`.
    observations : CalibrationObservations
    result : CalibrationResult
    truth : dict, optional
    """
    from ..calibration.io import save_corners_npz, write_calibration_yaml

    out = Path(out)
    save_corners_npz(out / "corners.npz", observations)
    write_calibration_yaml(out / "calibration.yaml", result, extra=extra)
    if truth is not None:
        metrics.update(compare_with_truth(result, truth))
    metrics["rms_px"] = result.rms_px
    metrics["before_rms_px"] = result.initial_rms_px
    metrics["solve_wall_seconds"] = result.wall_seconds
    metrics["joint_optimization_seconds"] = result.step_seconds.get("joint_optimization_seconds")
    metrics["num_views"] = observations.num_views
    metrics["num_cameras"] = observations.num_cameras
    metrics["setup"] = result.setup
    for k, rms in enumerate(result.bundle.per_camera_rms_px):
        metrics[f"cam{k + 1}_rms_px"] = rms
    report_coverage(metrics, observations, result, progress=progress)
    record_view_rms(out, metrics, result)
    return metrics


def record_view_rms(out, metrics, result, progress=print_progress):
    """Per-view reprojection RMS, outlier views and undetermined parameters into ``metrics``, and the plot.

    Parameters
    ----------
    out : path
        Output folder (exists): gets ``view_rms.png`` (:func:`vfdrake.calibration.report.plot_view_rms`).
    metrics : dict
        Gets the keys of :func:`vfdrake.calibration.report.view_rms_report` (``view_rms_px``,
        ``outlier_views``, ...), ``view_rms_plot`` and ``undetermined_parameters`` (names whose
        std is reported as inf).
    result : CalibrationResult
    progress : callable(str)
        Prints the outlier views and the undetermined parameters.
    """
    from ..calibration.report import plot_view_rms, view_rms_report

    report = view_rms_report(result)
    metrics.update(report)
    metrics["view_rms_plot"] = plot_view_rms(report, Path(out) / "view_rms.png").name
    metrics["undetermined_parameters"] = list(result.bundle.undetermined)
    if report["outlier_views"]:
        progress(f"outlier views ({report['outlier_view_rule']}): " + ", ".join(
            f"{name} {rms:.3f} px" for name, rms in report["outlier_view_rms_px"].items()))
    if result.bundle.undetermined:
        progress("warning: the data do not determine " + ", ".join(result.bundle.undetermined)
                 + " (std reported as inf)")
    return report


def calibrate_from_corners(corners, out, *, setup=None, distortion="none", skew=True, loss="linear", metrics=None,
                           compare_opencv=False, progress=print_progress):
    """``vfdrake calibrate --corners``: calibrate from saved observations (``corners.npz``, DESIGN.md 4).

    Parameters
    ----------
    corners : path
        The observations file.
    out : path
        Output folder (exists): ``corners.npz``, ``calibration.yaml``.
    setup : {"eye-to-hand", "eye-in-hand", "camera-only"}, optional
        Default: the file's.
    distortion, skew, loss
        As :func:`vfdrake.calibration.pipeline.calibrate`.
    metrics : dict, optional
        Filled in place (:func:`write_calibration_outputs`).
    compare_opencv : bool
        Also :func:`compare_calibration_with_opencv` (camera-only).

    Returns
    -------
    dict
        ``metrics``.
    """
    from ..calibration.io import load_corners_npz

    metrics = {} if metrics is None else metrics
    observations = load_corners_npz(corners, setup=setup)
    if compare_opencv and observations.setup != "camera-only":
        _check_opencv_comparison(observations)  # before the calibration's work
    result = calibrate(observations, distortion=distortion, skew=skew, loss=loss)
    write_calibration_outputs(out, metrics, observations, result, progress=progress)
    progress(f"calibrated {observations.num_cameras} camera(s) from {observations.num_views} views: "
             f"RMS {result.rms_px:.3f} px")
    if compare_opencv:
        compare_calibration_with_opencv(metrics, observations, result, progress=progress)
    return metrics


def calibrate_from_images(images, out, *, pattern, square, square_in_metres=True, pose_units="m", setup=None,
                          distortion="none", skew=True, loss="linear", metrics=None, compare_opencv=False,
                          progress=print_progress):
    """``vfdrake calibrate --images``: photographs of a real rig (``DIR/cam1``, ``DIR/cam2``, ``DIR/poses.txt``).

    Parameters
    ----------
    images : path
        The image folder (DESIGN.md section 4).
    out : path
        Output folder (exists): ``corners.npz`` (written as soon as the corners are found, kept
        when the calibration then fails), ``calibration.yaml``.
    pattern : (int, int)
        Inner corners (cols, rows).
    square : float
        Square size, m; for camera-only any length unit (``square_in_metres`` False).
    square_in_metres : bool
        False: ``square`` is a board unit (OpenCV's samples use 1, one square), not metres; the
        translations have that unit: said in the output, ``metrics["length_unit"]`` and
        calibration.yaml's ``length_unit``.
    pose_units : {"m", "mm"}
        Translation units of ``poses.txt``.
    setup, distortion, skew, loss, compare_opencv
        As :func:`calibrate_from_corners`.
    metrics : dict, optional
        Filled in place: ``skipped_images``, ``usable_views``, ``image_size``,
        ``<camera>_views_with_board`` (also when too few views are usable), ``square``,
        ``length_unit`` and the result's keys.

    Returns
    -------
    dict
        ``metrics``.
    """
    from ..calibration.io import load_image_folder, save_corners_npz
    from ..calibration.observations import CalibrationError

    metrics = {} if metrics is None else metrics

    def record(report):
        metrics["skipped_images"] = [f"{name}: {reason}" for name, reason in report.skipped]
        metrics["usable_views"] = list(report.used_views)
        metrics["image_size"] = report.image_size
        for name, count in report.boards_found.items():
            metrics[f"{name}_views_with_board"] = count

    try:
        observations, report = load_image_folder(images, pattern, square, pose_units=pose_units, setup=setup,
                                                 progress=progress)
    except CalibrationError as error:
        if getattr(error, "report", None) is not None:
            record(error.report)  # the failed run still says what it read and why images were skipped
        raise
    save_corners_npz(Path(out) / "corners.npz", observations)  # kept even if the calibration fails
    for name, reason in report.skipped:
        progress(f"skipped {name}: {reason}")
    record(report)
    metrics["num_views"] = observations.num_views
    metrics["num_cameras"] = observations.num_cameras
    metrics["square"] = float(square)
    extra = None
    if square_in_metres:
        metrics["length_unit"] = "m"
    else:
        unit = "units of one square" if float(square) == 1.0 else f"the unit --square {float(square):g} was given in"
        metrics["length_unit"] = f"{unit} (not metres)"
        extra = {"length_unit": metrics["length_unit"]}
        progress(f"--square {float(square):g}: taken as a board length, not metres: the translations "
                 f"(X_C1C2, target poses) are in {unit}")
    if compare_opencv and observations.setup != "camera-only":
        _check_opencv_comparison(observations)  # before the calibration's work
    result = calibrate(observations, distortion=distortion, skew=skew, loss=loss)
    write_calibration_outputs(out, metrics, observations, result, extra=extra, progress=progress)
    progress(f"calibrated {observations.num_cameras} camera(s) from {observations.num_views} views "
             f"({len(report.skipped)} images skipped): RMS {result.rms_px:.3f} px")
    if compare_opencv:
        compare_calibration_with_opencv(metrics, observations, result, progress=progress)
    return metrics


def calibrate_monte_carlo(out, *, sigmas, trials=10, num_poses=8, setup=None, skew=True, metrics=None,
                          progress=print_progress):
    """``vfdrake calibrate --montecarlo``: thesis Figures 3.1-3.5 and Tables 3.1-3.4 on synthetic data.

    Parameters
    ----------
    out : path
        Output folder (exists): the figures and tables of
        :func:`~vfdrake.calibration.montecarlo.write_monte_carlo_outputs`, ``corners.npz`` and
        ``calibration.yaml`` of the noise level nearest 0.1 px.
    sigmas : sequence of float
        Pixel noise levels, px.
    trials : int
        Noise draws per level.
    num_poses : int
        Robot poses (views) of the synthetic rig.
    setup : str, optional
        Default ``"eye-to-hand"``.
    skew : bool
    metrics : dict, optional
        Filled in place: the result's keys with the truth's errors and ``montecarlo_*``.

    Returns
    -------
    dict
        ``metrics``.
    """
    from ..calibration.montecarlo import run_monte_carlo, subset_comparison, write_monte_carlo_outputs
    from ..calibration.pipeline import make_synthetic_dataset

    metrics = {} if metrics is None else metrics
    sigmas = list(sigmas)
    setup = setup or "eye-to-hand"
    results = run_monte_carlo(sigmas=sigmas, trials=trials, num_poses=num_poses, setup=setup, skew=skew,
                              progress=progress)
    reference_sigma = min(sigmas, key=lambda s: abs(s - 0.1))
    observations, truth, _ = make_synthetic_dataset(num_poses=num_poses, sigma_px=reference_sigma, seed=0,
                                                    setup=setup)
    subsets = subset_comparison(observations, skew=skew)
    write_monte_carlo_outputs(results, Path(out), subsets=subsets)
    result = calibrate(observations, skew=skew)
    write_calibration_outputs(out, metrics, observations, result, truth)
    index = sigmas.index(reference_sigma)
    for key, values in results["metrics"].items():
        metrics[f"montecarlo_mean_{key}"] = values[index]
    for key, values in results["crb"].items():
        metrics[f"montecarlo_crb_{key}"] = values[index]
    metrics["montecarlo_sigma_px"] = reference_sigma
    metrics["montecarlo_trials"] = trials
    metrics["montecarlo_wall_seconds"] = results["wall_seconds"]
    return metrics


def calibrate_std_check(out, *, draws=100, metrics=None, progress=print_progress):
    """``vfdrake calibrate --montecarlo --std-check N``: reported std against the Monte Carlo spread.

    Runs :func:`vfdrake.calibration.montecarlo.std_check` on the outlier case (Cauchy loss with the
    outliers, linear loss without and with them), prints the ratios reported std / spread and
    writes them to ``out/std_check.json``.

    Parameters
    ----------
    out : path
        Output folder (exists).
    draws : int
        Seeded re-draws of the noise and the outliers per case.
    metrics : dict, optional
        Filled in place: ``std_check_<case>_min_ratio``, ``_max_ratio`` and
        ``_<class>_ratio`` (median of intrinsics, rotation, translation), ``std_check_draws``.

    Returns
    -------
    dict
        ``metrics``.
    """
    from ..calibration.montecarlo import std_check

    metrics = {} if metrics is None else metrics
    document = std_check(draws, progress=progress)
    (Path(out) / "std_check.json").write_text(json.dumps(to_jsonable(document), indent=2))
    metrics["std_check_draws"] = int(draws)
    for key, case in document["cases"].items():
        metrics[f"std_check_{key}_min_ratio"] = case["min_ratio"]
        metrics[f"std_check_{key}_max_ratio"] = case["max_ratio"]
        for name, ratio in case["class_ratio"].items():
            metrics[f"std_check_{key}_{name}_ratio"] = ratio
    return metrics


def calibrate_simulated(out, *, scenario=None, poses=8, sigma_px=0.0, seed=None, skew=True, distortion="none",
                        loss="linear", metrics=None, progress=print_progress):
    """``vfdrake calibrate --simulate``: :func:`run_simulated_calibration` and its outputs.

    Writes ``scenario.yaml``, every view's corner images (enlarged 3x), ``corners.npz`` and ``calibration.yaml``
    to ``out`` and fills ``metrics`` in place (the simulation's measurements, the errors against
    the truth and the result's keys of :func:`write_calibration_outputs`).

    Returns
    -------
    dict
        ``metrics``.
    """
    metrics = {} if metrics is None else metrics
    observations, result, truth = run_simulated_calibration(
        scenario, poses=poses, sigma_px=sigma_px, out=out, seed=seed, skew=skew, distortion=distortion, loss=loss,
        metrics=metrics, progress=progress)   # fills metrics as it goes
    write_calibration_outputs(out, metrics, observations, result, truth)
    return metrics


def export_calibration(out, formats, *, metrics=None, progress=print_progress):
    """``vfdrake calibrate --export``: ``out/calibration.yaml`` as OpenCV and ROS camera files.

    Parameters
    ----------
    out : path
        The run's folder with ``calibration.yaml``; gets ``opencv/cameraN.yml`` and/or
        ``ros/cameraN.yaml`` (:func:`vfdrake.calibration.io.export_camera_files`).
    formats : sequence of {"opencv", "ros"}
    metrics : dict, optional
        Gets ``exported_files`` (paths relative to ``out``) and ``export_warnings`` (the dropped
        skew of each camera that has one).

    Returns
    -------
    dict
        ``files`` and ``warnings`` of :func:`~vfdrake.calibration.io.export_camera_files`.
    """
    from ..calibration.io import check_exported_files, export_camera_files

    out = Path(out)
    exported = export_camera_files(out / "calibration.yaml", out, formats=formats)
    for warning in exported["warnings"]:
        progress(f"warning: {warning}")
    round_trip = check_exported_files(out / "calibration.yaml", exported["files"])
    worst = max(round_trip.values()) if round_trip else float("nan")
    if metrics is not None:
        metrics["exported_files"] = [str(path.relative_to(out)) for path in exported["files"]]
        metrics["export_warnings"] = list(exported["warnings"])
        metrics["export_round_trip_px"] = round_trip
        metrics["export_round_trip_max_px"] = worst
    progress(f"exported {', '.join(formats)} camera files: "
             + ", ".join(str(path.relative_to(out)) for path in exported["files"]))
    progress(f"round trip: each file read back (cv2.FileStorage / yaml) and projected by cv2.projectPoints is within "
             f"{worst:.1e} px of vfdrake's projection (skew 0)")
    return exported


# ------------------------------------------------------------------------------ the controller's calibration
def calibration_from_station(station):
    """The TRUE camera parameters of the station (ground truth; only for ``--ideal`` runs).

    Returns
    -------
    dict
        ``K1``, ``K2`` (3x3, OpenCV convention), ``dist1``, ``dist2`` (5,: the cameras' lens
        distortion [k1, k2, p1, p2, k3], zeros for a pinhole), ``X_BC1``, ``X_BC2`` (4x4; base =
        world) and ``source`` ("ground truth (ideal)").
    """
    from ..camera import distortion_coefficients
    cameras = station.scenario.cameras
    return {"K1": station.camera_K[0], "K2": station.camera_K[1],
            "dist1": distortion_coefficients(cameras[0].distortion),
            "dist2": distortion_coefficients(cameras[1].distortion),
            "X_BC1": station.camera_poses[0], "X_BC2": station.camera_poses[1], "source": "ground truth (ideal)"}


def calibration_for_scenario(path, scenario, option="--calibration"):
    """The controller's calibration from ``calibration.yaml``, checked against the scenario's cameras.

    Parameters
    ----------
    path : path
        A ``calibration.yaml`` written by ``vfdrake calibrate``.
    scenario : Scenario
        Its cameras' image sizes must be the calibrated ones.
    option : str
        The command-line option named in the errors.

    Returns
    -------
    dict
        ``K1``, ``K2``, ``dist1``, ``dist2``, ``X_BC1``, ``X_BC2``
        (:func:`vfdrake.calibration.io.load_calibration`) and ``source`` ``"file: PATH"``.

    Raises
    ------
    BadInputError
        Missing or malformed file (named field), not an eye-to-hand stereo calibration, or
        calibrated for another image size than the scenario's cameras capture.
    """
    from ..calibration.io import check_calibration_for_cameras, load_calibration, read_calibration_yaml

    path = Path(path)
    if not path.is_file():
        raise BadInputError(f"{option} {path}: calibration file not found (run `vfdrake calibrate --simulate` "
                            "first, pass --calibration FILE, or use --ideal)")
    check_calibration_for_cameras(path, read_calibration_yaml(path),
                                  [(c.width, c.height) for c in scenario.cameras])
    return {**load_calibration(path), "source": f"file: {path}"}


def obtain_calibration(scenario, out_dir, *, ideal=False, calibration_path=None, scenario_path=None, replay=False):
    """The calibration the controller uses: ideal, a file, or a fresh simulated calibration.

    Parameters
    ----------
    scenario : Scenario
        The run's scenario.
    out_dir : path
        The run's output folder; a fresh calibration goes to ``out_dir/calibrate``.
    ideal : bool
        The true camera parameters (:func:`calibration_from_station`).
    calibration_path : path, optional
        A ``calibration.yaml``, checked against the scenario's cameras (:func:`calibration_for_scenario`).
    scenario_path : path, optional
        The scenario file a fresh calibration loads (as ``vfdrake calibrate --simulate --scenario
        PATH``: the run's changes to ``scenario``, e.g. ``--seed`` or ``--rate``, do not reach it);
        default: ``scenario`` itself.
    replay : bool
        A fresh calibration also writes ``replay.html`` (its robot poses with the target).

    Without ``ideal`` or ``calibration_path``: :func:`run_simulated_calibration` (8 poses, no extra
    corner noise) into ``out_dir/calibrate``, which gets ``scenario.yaml``, the views' corner
    images, ``calibration.yaml``, ``corners.npz`` and ``metrics.json`` (``command``
    ``calibrate --simulate``, the stage's ``wall_seconds``, the simulation's measurements and the
    errors against the truth). When a camera of the scenario has a lens
    distortion, the calibration estimates the first radial coefficient k1 of each camera
    (``distortion="k1"``: the views of the thesis's rig cover only the image's centre, where k1 and
    k2 trade off and neither is determined when both are free; k2, p1, p2, k3 are left 0), and
    ``metrics.json`` gets ``cam<k>_k1``, ``cam<k>_k2`` and the true
    ``cam<k>_k1_true``, ``cam<k>_k2_true``.

    Returns
    -------
    dict
        ``K1``, ``K2``, ``dist1``, ``dist2``, ``X_BC1``, ``X_BC2`` and ``source``, where the
        calibration came from (for the run's print-out and ``metrics.json``): ``"ground truth
        (ideal)"``, ``"file: PATH"`` or ``"calibrated: rendered images, N views (PATH)"``.
    """
    from ..calibration.io import load_calibration, save_corners_npz, write_calibration_yaml
    from ..camera import distortion_coefficients, has_distortion

    if ideal:
        from ..station import build_station
        return calibration_from_station(build_station(scenario, cameras=False))
    if calibration_path is not None:
        return calibration_for_scenario(calibration_path, scenario)
    cal_dir = Path(out_dir) / "calibrate"
    cal_dir.mkdir(parents=True, exist_ok=True)
    print_progress(f"calibrating the rig first (vfdrake calibrate --simulate --out {cal_dir})")
    started = time.perf_counter()
    metrics = {"command": "calibrate --simulate"}
    calibrated = _scenario(scenario_path if scenario_path is not None else scenario)
    distorted = any(has_distortion(c.distortion) for c in calibrated.cameras)
    observations, result, _ = run_simulated_calibration(calibrated, poses=8, sigma_px=0.0, out=cal_dir,
                                                        distortion="k1" if distorted else "none", metrics=metrics,
                                                        replay=replay)
    if distorted:
        for k, c in enumerate(calibrated.cameras):
            true, estimated = distortion_coefficients(c.distortion), distortion_coefficients(result.final.dist[k])
            metrics.update({f"cam{k + 1}_k1": float(estimated[0]), f"cam{k + 1}_k2": float(estimated[1]),
                            f"cam{k + 1}_k1_true": float(true[0]), f"cam{k + 1}_k2_true": float(true[1])})
        print_progress("calibrated lens distortion: " + ", ".join(
            f"camera{k + 1} k1 {metrics[f'cam{k + 1}_k1']:.4f} (true {metrics[f'cam{k + 1}_k1_true']:.4f}), "
            f"k2 {metrics[f'cam{k + 1}_k2']:.4f} (true {metrics[f'cam{k + 1}_k2_true']:.4f})"
            for k in range(len(calibrated.cameras))))
    write_calibration_yaml(cal_dir / "calibration.yaml", result)
    save_corners_npz(cal_dir / "corners.npz", observations)
    record_view_rms(cal_dir, metrics, result)
    metrics["wall_seconds"] = time.perf_counter() - started
    (cal_dir / "metrics.json").write_text(json.dumps(to_jsonable(metrics), indent=2, sort_keys=True))
    return {**load_calibration(cal_dir / "calibration.yaml"),
            "source": f"calibrated: rendered images, {observations.num_views} views ({cal_dir / 'calibration.yaml'})"}
