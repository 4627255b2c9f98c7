"""Evaluation of the grasp servo (issue 5 "must show"; ``vfdrake grasp-eval``): noise, coarse
calibration, pen poses, speed.

Every study runs the whole grasp diagram of :mod:`vfdrake.diagrams.grasp` (detection, y_r,
4-DOF IBVS, close, lift) once per trial, in one simulation (:func:`vfdrake.runs.task.run_grasp`),
and reads the figures of thesis 3.2-3.3 from :func:`vfdrake.analysis.task_metrics.grasp_metrics`
(``grasp_image_error_px``, position errors in the pen frame, rotation error, ``grasp_success`` =
lifted >= 5 cm with < 5 mm slip, from ground truth). :func:`run_grasp_eval` is the whole
``vfdrake grasp-eval`` run (calibration, study, ``trials.csv``, timing).

Studies (:func:`run_study`):

* ``noise`` (:func:`noise_study`): the scenario's image noise (default sigma 2 gray levels), the
  calibration from ``vfdrake calibrate --simulate``, the scenario's pen pose, trial k with image
  noise seed k. Compared with the thesis's eq. (3.3) and its 1.7 px (:data:`THESIS_GRASP`): the
  study passes when every trial grasps and the largest error of each kind over the trials is at
  most the thesis's figure.
* ``coarse`` (:func:`coarse_study`): the IBVS claim of thesis 2.3 that a coarse calibration
  suffices. The TRUE camera parameters, perturbed by :func:`perturb_calibration`: fx and fy of
  each camera scaled by 1 +/- 5 % (independent random signs), and each camera's X_BC moved by
  2 cm along a random direction and turned 2 degrees about a random axis through its own centre,
  independently per camera (``mode="independent"``, the default: this also breaks the stereo
  pair's relative pose, which a rigid error of the whole rig, ``mode="rig"``, would not); trial k
  uses perturbation seed 1000 + k and image noise seed k. Passes when every trial grasps.
* ``poses`` (:func:`poses_study`): random pen poses x in [0.93, 1.10] m, y in [0.10, 0.22] m,
  yaw 180 +/- 30 degrees (the tip toward the robot), with the scenario's noise and the
  simulated calibration. A drawn pose is kept only if all five pen dots are visible in both
  cameras with the arm in its initial pose (:func:`pen_pose_visible`: rendered depth, no
  occlusion, 8 px inside the image, separated from the other dots); otherwise it is redrawn and
  counted. Passes when at least 9 of 10 grasp (the fraction 0.9 for other trial counts).

Speed: :func:`control_sample_timing` times one control sample outside Drake on two rendered,
noisy frames (windowed extraction of 4 dots in both images, Kalman step, stereo Jacobian and
damped solve of the 4-DOF IBVS, forward kinematics for the depths, the screw step and IK).
"""
from __future__ import annotations

import csv
import dataclasses as dc
import math
import time
import traceback
from pathlib import Path

import numpy as np

from ..geometry import make_pose, rotation_angle_deg, rotation_from_rotvec
from ..runio import progress as print_progress

__all__ = ["THESIS_GRASP", "POSE_REGION", "perturb_calibration", "pen_pose_visible", "draw_pen_poses",
           "grasp_trial", "summarize_trials", "noise_study", "coarse_study", "poses_study", "run_study",
           "control_sample_timing", "write_trials_csv", "run_grasp_eval", "STUDIES", "CSV_COLUMNS"]

#: The thesis's grasp figures (eq. 3.3 and the text before it): errors in the pen's frame.
THESIS_GRASP = {"grasp_position_error_x_mm": 3.0, "grasp_position_error_y_mm": 1.0,
                "grasp_position_error_z_mm": 2.0, "grasp_rotation_error_deg": 5.0,
                "grasp_image_error_px": 1.7}

#: Pen region of the ``poses`` study: x, y (m) and yaw (deg) ranges on the table.
POSE_REGION = {"x": (0.93, 1.10), "y": (0.10, 0.22), "yaw_deg": (150.0, 210.0)}

STUDIES = ("noise", "coarse", "poses")

ERROR_KEYS = ("grasp_image_error_px", "grasp_position_error_x_mm", "grasp_position_error_y_mm",
              "grasp_position_error_z_mm", "grasp_rotation_error_deg")

CSV_COLUMNS = ("trial", "seed", "pen_x_m", "pen_y_m", "pen_yaw_deg", "grasp_success", "grasp_phase",
               "grasp_image_error_px", "grasp_position_error_x_mm", "grasp_position_error_y_mm",
               "grasp_position_error_z_mm", "grasp_rotation_error_deg", "grasp_converged_s", "pen_lift_m",
               "pen_slip_in_gripper_mm", "camera1_gripper_prediction_rms_px", "camera2_gripper_prediction_rms_px",
               "camera1_rotation_correction_deg", "camera2_rotation_correction_deg", "wall_seconds", "perturbation",
               "problems")


# ------------------------------------------------------------------------------- perturbation
def _unit(rng):
    v = rng.standard_normal(3)
    return v / np.linalg.norm(v)


def perturb_calibration(calibration, rng, focal_rel=0.05, translation_m=0.02, rotation_deg=2.0,
                        mode="independent"):
    """A coarse calibration: ``calibration`` (K1, K2, X_BC1, X_BC2) with known errors.

    K: fx and fy of each camera times ``1 + s focal_rel``, s = +/-1 drawn per entry (principal
    point and skew kept). X_BC: ``mode="independent"``: each camera's centre moved by
    ``translation_m`` along its own random direction and its orientation turned by
    ``rotation_deg`` about its own random axis through the camera centre (R_BC' = R(a) R_BC);
    in this mode each of the two may be a pair (one value per camera);
    ``mode="rig"``: one rigid motion of the whole rig (both cameras turned ``rotation_deg`` about
    one random axis through the midpoint of their centres, then moved ``translation_m``), which
    keeps X_C1C2 exact.

    Returns
    -------
    (dict, dict)
        The perturbed calibration (same keys, ``source`` describing the perturbation) and a
        description: per camera the focal scale factors, the centre displacement (m) and the
        rotation error (deg) actually applied.
    """
    if mode not in ("independent", "rig"):
        raise ValueError(f"mode must be 'independent' or 'rig', got {mode!r}")
    out = dict(calibration)
    info = {"mode": mode}
    translations = np.broadcast_to(np.asarray(translation_m, float), (2,))
    angles = np.radians(np.broadcast_to(np.asarray(rotation_deg, float), (2,)))
    if mode == "rig" and (np.ptp(translations) > 0 or np.ptp(angles) > 0):
        raise ValueError("mode='rig' moves both cameras together: one translation_m and one rotation_deg")
    angle = float(angles[0])
    if mode == "rig":
        axis, direction = _unit(rng), _unit(rng)
        R = rotation_from_rotvec(angle * axis)
        centre = 0.5 * (np.asarray(calibration["X_BC1"])[:3, 3] + np.asarray(calibration["X_BC2"])[:3, 3])
        delta = make_pose(R, centre - R @ centre + translation_m * direction)
    for k in (1, 2):
        K = np.array(calibration[f"K{k}"], dtype=float)
        signs = rng.choice([-1.0, 1.0], size=2)
        scale = 1.0 + focal_rel * signs
        K[0, 0] *= scale[0]
        K[1, 1] *= scale[1]
        X = np.array(calibration[f"X_BC{k}"], dtype=float)
        if mode == "independent":
            R = rotation_from_rotvec(angles[k - 1] * _unit(rng))
            X_new = make_pose(R @ X[:3, :3], X[:3, 3] + translations[k - 1] * _unit(rng))
        else:
            X_new = delta @ X
        out[f"K{k}"], out[f"X_BC{k}"] = K, X_new
        info[f"camera{k}_fx_scale"], info[f"camera{k}_fy_scale"] = float(scale[0]), float(scale[1])
        info[f"camera{k}_centre_shift_m"] = float(np.linalg.norm(X_new[:3, 3] - X[:3, 3]))
        info[f"camera{k}_rotation_error_deg"] = rotation_angle_deg(X_new[:3, :3], X[:3, :3])
    out["source"] = (f"{calibration.get('source', 'calibration')} perturbed ({mode}: fx/fy x "
                     f"{info['camera1_fx_scale']:.2f}/{info['camera1_fy_scale']:.2f}, "
                     f"{info['camera2_fx_scale']:.2f}/{info['camera2_fy_scale']:.2f}; X_BC "
                     f"{np.max(translations) * 100:.0f} cm, {np.degrees(np.max(angles)):.0f} deg)")
    return out, info


def _perturbation_text(info):
    if not info:
        return ""
    return (f"{info['mode']}: fx,fy x ({info['camera1_fx_scale']:.2f},{info['camera1_fy_scale']:.2f}) / "
            f"({info['camera2_fx_scale']:.2f},{info['camera2_fy_scale']:.2f}); shift "
            f"{info['camera1_centre_shift_m'] * 1000:.1f}/{info['camera2_centre_shift_m'] * 1000:.1f} mm; rot "
            f"{info['camera1_rotation_error_deg']:.2f}/{info['camera2_rotation_error_deg']:.2f} deg")


# ------------------------------------------------------------------------------- pen poses
def pen_pose_visible(scene, scenario):
    """Are all five pen dots visible in both cameras (arm in its initial pose)?

    ``scene`` is a :class:`vfdrake.runs.vision_bench.RenderedScene`; the pen is put at the
    scenario's (x, y, yaw) on the table and both cameras' depth images are rendered (ground truth:
    this chooses the experiment, the controller never sees it).

    Returns
    -------
    (bool, str)
        Visible, and the reason when not.
    """
    from ..station import pen_table_pose
    from ..tool_geometry import features
    scene.set_arm(np.radians(scenario.robot.q_initial_deg))
    scene.set_pen(pen_table_pose(scenario, features("pen")))
    problems = []
    for camera in range(scene.num_cameras):
        _, ok, _ = scene.visible_dots(camera)["pen"]
        if not ok.all():
            problems.append(f"camera{camera + 1}: pen dots {np.flatnonzero(~ok).tolist()} not visible")
    return not problems, "; ".join(problems)


def draw_pen_poses(scenario, count, rng, region=POSE_REGION, scene=None, max_draws=None, log=None):
    """``count`` random visible pen poses in ``region``.

    Returns
    -------
    (list of (x, y, yaw_deg), int, list of str)
        The poses, the number of redrawn (invisible) draws and their reasons.
    """
    from .vision_bench import RenderedScene
    scene = RenderedScene(scenario) if scene is None else scene
    max_draws = 20 * count if max_draws is None else max_draws
    poses, rejected = [], []
    for _ in range(max_draws):
        if len(poses) == count:
            break
        x = float(rng.uniform(*region["x"]))
        y = float(rng.uniform(*region["y"]))
        yaw = float(rng.uniform(*region["yaw_deg"]))
        candidate = dc.replace(scenario, pen=dc.replace(scenario.pen, x=x, y=y, yaw_deg=yaw))
        ok, reason = pen_pose_visible(scene, candidate)
        if ok:
            poses.append((x, y, yaw))
        else:
            rejected.append(f"x {x:.3f} y {y:.3f} yaw {yaw:.1f}: {reason}")
            if log:
                log(f"redraw pen pose x {x:.3f} y {y:.3f} yaw {yaw:.1f} ({reason})")
    if len(poses) < count:
        raise RuntimeError(f"only {len(poses)} of {count} visible pen poses in {max_draws} draws")
    return poses, len(rejected), rejected


# ------------------------------------------------------------------------------- one trial
def grasp_trial(scenario, calibration, sim_seconds=30.0, trial=0, perturbation=None):
    """Run one grasp; a flat row (keys :data:`CSV_COLUMNS`). Never raises: an exception is a
    failed trial with the error in ``problems``."""
    from .task import run_grasp
    row = {"trial": trial, "seed": scenario.seed, "pen_x_m": scenario.pen.x, "pen_y_m": scenario.pen.y,
           "pen_yaw_deg": scenario.pen.yaw_deg, "perturbation": _perturbation_text(perturbation),
           "grasp_success": False, "grasp_phase": "error", "problems": ""}
    start = time.perf_counter()
    try:
        metrics = run_grasp(scenario, calibration, sim_seconds=sim_seconds).metrics
        for key in CSV_COLUMNS:
            if key in metrics:
                row[key] = metrics[key]
        problems = [metrics.get("grasp_detection_problems") or ""]
        if metrics.get("grasp_phase") == "abort":
            problems += [m for m in metrics.get("grasp_log", []) if "abort" in m]
        row["problems"] = "; ".join(p for p in problems if p)
        row["grasp_log"] = metrics.get("grasp_log", [])
    except Exception as error:  # noqa: BLE001 - one failed trial must not end the study
        row["problems"] = f"{type(error).__name__}: {error}"
        row["traceback"] = traceback.format_exc()[-2000:]
    row["wall_seconds"] = time.perf_counter() - start
    return row


def _row_text(row):
    def f(key, fmt):
        v = row.get(key)
        return format(v, fmt) if isinstance(v, (int, float)) and v is not None and math.isfinite(v) else "-"
    text = (f"success {row['grasp_success']} ({row.get('grasp_phase')}), image {f('grasp_image_error_px', '.2f')} px, "
            f"dx/dy/dz {f('grasp_position_error_x_mm', '.2f')}/{f('grasp_position_error_y_mm', '.2f')}/"
            f"{f('grasp_position_error_z_mm', '.2f')} mm, rot {f('grasp_rotation_error_deg', '.2f')} deg, "
            f"{f('wall_seconds', '.1f')} s")
    if row.get("problems"):
        text += f" [{row['problems']}]"
    return text


def summarize_trials(rows, prefix=""):
    """Flat metrics over the trials: success count, and mean / max of every error (over the
    trials that converged)."""
    m = {f"{prefix}trials": len(rows), f"{prefix}success_count": int(sum(bool(r["grasp_success"]) for r in rows))}
    m[f"{prefix}success_rate"] = m[f"{prefix}success_count"] / len(rows) if rows else float("nan")
    for key in ERROR_KEYS + ("grasp_converged_s",):
        values = np.array([r[key] for r in rows if isinstance(r.get(key), (int, float)) and r.get(key) is not None],
                          dtype=float)
        name = key.replace("grasp_", "", 1)
        m[f"{prefix}{name}_mean"] = float(values.mean()) if values.size else float("nan")
        m[f"{prefix}{name}_max"] = float(values.max()) if values.size else float("nan")
        m[f"{prefix}{name}_count"] = int(values.size)
    return m


# ------------------------------------------------------------------------------- studies
def _log(progress, study):
    return (lambda message: progress(f"grasp-eval {study}: {message}")) if progress else (lambda message: None)


def _run_trials(study, scenarios, calibrations, sim_seconds, progress, perturbations=None):
    log = _log(progress, study)
    rows = []
    for k, (scenario, calibration) in enumerate(zip(scenarios, calibrations)):
        info = perturbations[k] if perturbations else None
        row = grasp_trial(scenario, calibration, sim_seconds=sim_seconds, trial=k, perturbation=info)
        rows.append(row)
        log(f"trial {k + 1}/{len(scenarios)} (seed {scenario.seed}, pen {scenario.pen.x:.3f} "
            f"{scenario.pen.y:.3f} {scenario.pen.yaw_deg:.1f} deg): {_row_text(row)}")
    return rows


def noise_study(scenario, calibration, trials=10, sim_seconds=30.0, progress=None, first_seed=0):
    """Realistic noise + simulated calibration at the scenario's pen pose; see the module docstring."""
    scenarios = [dc.replace(scenario, seed=first_seed + k) for k in range(trials)]
    rows = _run_trials("noise", scenarios, [calibration] * trials, sim_seconds, progress)
    m = summarize_trials(rows)
    m["image_noise_sigma_gray"] = scenario.image.noise_sigma_gray
    for key, thesis in THESIS_GRASP.items():
        name = key.replace("grasp_", "", 1)
        m[f"thesis_{name}"] = thesis
        m[f"{name}_no_worse_than_thesis"] = bool(m[f"{name}_max"] <= thesis)
    m["pass"] = bool(m["success_count"] == trials and all(m[f"{k.replace('grasp_', '', 1)}_no_worse_than_thesis"]
                                                           for k in THESIS_GRASP))
    return rows, m


def coarse_study(scenario, calibration, trials=10, sim_seconds=30.0, progress=None, mode="independent",
                 focal_rel=0.05, translation_m=0.02, rotation_deg=2.0, first_seed=0):
    """Coarse calibration (``calibration`` perturbed, see :func:`perturb_calibration`)."""
    scenarios, calibrations, infos = [], [], []
    for k in range(trials):
        seed = first_seed + k
        cal, info = perturb_calibration(calibration, np.random.default_rng(1000 + seed), focal_rel=focal_rel,
                                        translation_m=translation_m, rotation_deg=rotation_deg, mode=mode)
        scenarios.append(dc.replace(scenario, seed=seed))
        calibrations.append(cal)
        infos.append(info)
    rows = _run_trials("coarse", scenarios, calibrations, sim_seconds, progress, perturbations=infos)
    m = summarize_trials(rows)
    m.update({"perturbation_mode": mode, "perturbation_focal_rel": focal_rel,
              "perturbation_translation_m": translation_m, "perturbation_rotation_deg": rotation_deg,
              "image_noise_sigma_gray": scenario.image.noise_sigma_gray,
              "pass": bool(m["success_count"] == trials)})
    return rows, m


def poses_study(scenario, calibration, trials=10, sim_seconds=30.0, progress=None, seed=0, region=POSE_REGION,
                required_fraction=0.9):
    """Random visible pen poses; see the module docstring."""
    log = _log(progress, "poses")
    poses, redrawn, rejected = draw_pen_poses(scenario, trials, np.random.default_rng(seed), region=region, log=log)
    log(f"{trials} visible poses drawn ({redrawn} redrawn)")
    scenarios = [dc.replace(scenario, seed=seed + k, pen=dc.replace(scenario.pen, x=x, y=y, yaw_deg=yaw))
                 for k, (x, y, yaw) in enumerate(poses)]
    rows = _run_trials("poses", scenarios, [calibration] * trials, sim_seconds, progress)
    m = summarize_trials(rows)
    m.update({"poses_redrawn": redrawn, "poses_redrawn_reasons": rejected, "pose_seed": seed,
              "region_x_m": list(region["x"]), "region_y_m": list(region["y"]),
              "region_yaw_deg": list(region["yaw_deg"]),
              "required_success_count": int(math.ceil(required_fraction * trials - 1e-9)),
              "image_noise_sigma_gray": scenario.image.noise_sigma_gray})
    m["pass"] = bool(m["success_count"] >= m["required_success_count"])
    return rows, m


def run_study(study, scenario, calibration, trials=10, sim_seconds=30.0, progress=None, **kwargs):
    """Dispatch to :func:`noise_study`, :func:`coarse_study` or :func:`poses_study`."""
    functions = {"noise": noise_study, "coarse": coarse_study, "poses": poses_study}
    if study not in functions:
        raise ValueError(f"study must be one of {STUDIES}, got {study!r}")
    if trials < 1:
        raise ValueError(f"trials must be at least 1, got {trials}")
    return functions[study](scenario, calibration, trials=trials, sim_seconds=sim_seconds, progress=progress,
                            **kwargs)


# ------------------------------------------------------------------------------- speed
def control_sample_timing(scenario=None, repeats=500, seed=0, frames=None):
    """Median wall time of one control sample outside Drake, on two rendered, noisy frames.

    One sample: :func:`~vfdrake.vision.dots.extract_dots` of the four gripper dots (15 x 15
    windows at the Kalman prediction) in both 320 x 240 images,
    :func:`~vfdrake.vision.kalman.tracker_step` (8 points), forward kinematics and the depths,
    :meth:`~vfdrake.control.ibvs.IbvsController.step` in 4-DOF mode (stereo Jacobian with the
    epipolar rows removed, damped pseudo-inverse, gain, saturation) and
    :meth:`~vfdrake.control.screw_trajectory.ScrewTrajectoryGenerator.step` (angle-axis step,
    closed-form IK, joint-speed check). The frames (the arm at its initial pose, the scenario's
    image noise) are rendered once by the station; every repetition starts from the same
    tracker state, with predictions 1 px off the true dot centres and y_r 10 px from y, so each
    sample does the full work (a non-zero screw, an IK solve).

    Parameters
    ----------
    frames : (gray1, gray2, q, true_uv (2, 4, 2)), optional
        Use these instead of rendering.

    Returns
    -------
    dict with ``control_sample_median_ms``, ``control_sample_p90_ms``, ``control_sample_min_ms``
    and the median of each part (``..._extract_ms``, ``_kalman_ms``, ``_ibvs_ms``, ``_ik_ms``),
    ``control_sample_repeats``, ``control_sample_valid_features``.
    """
    from ..control.ibvs import IbvsController
    from ..control.image_jacobian import depths_from_points
    from ..control.screw_trajectory import ScrewTrajectoryGenerator
    from ..geometry import transform_points
    from ..scenario import load_scenario
    from ..tool_geometry import gripper_dots_G
    from ..vision.dots import DEFAULT_THRESHOLD, DEFAULT_WEIGHTING, DEFAULT_WINDOW, extract_dots
    from ..vision.kalman import KalmanParameters, initial_state, tracker_step
    from .calibration import calibration_from_station

    scenario = load_scenario() if scenario is None else scenario
    if frames is None:
        from .vision_bench import RenderedScene
        scene = RenderedScene(scenario)
        q = np.radians(scenario.robot.q_initial_deg)
        scene.set_arm(q)
        rng = np.random.default_rng(seed)
        grays = [scene.gray(c, noise_sigma=scenario.image.noise_sigma_gray, rng=rng) for c in (0, 1)]
        true_uv = np.stack([scene.project(c, scene.dots_W()["gripper"][0]) for c in (0, 1)])
        station = scene.station
    else:
        from ..station import build_station
        grays, q, true_uv = list(frames[:2]), np.asarray(frames[2], float), np.asarray(frames[3], float)
        station = build_station(scenario, cameras=False)
    cal = calibration_from_station(station)
    kin = station.kinematics
    h = 1.0 / scenario.control.rate_hz
    params = KalmanParameters(period=h, robot_time_constant=scenario.control.T_rob_s)
    controller = IbvsController(cal["K1"], cal["K2"], cal["X_BC1"], cal["X_BC2"], mode="4dof", gain=1.5,
                                max_translational_speed=0.08, max_angular_speed=0.4)
    generator = ScrewTrajectoryGenerator(kin, h, max_joint_speed=np.radians([100, 100, 100, 250, 250, 300]),
                                         reference="tool")
    points_G = gripper_dots_G()
    P = 8
    x0, cov0 = initial_state(true_uv.reshape(P, 2) + 1.0, params)
    misses0, status0 = np.zeros(P, int), np.zeros(P, int)
    command = np.zeros((P, 2))
    y_r = true_uv + 10.0
    parts = {"extract": [], "kalman": [], "ibvs": [], "ik": []}
    totals = []
    clock = time.perf_counter
    valid_count = 0
    for _ in range(int(repeats)):
        t0 = clock()
        prediction = x0[:, :, 0]
        measured = np.empty((P, 2))
        valid = np.empty(P, bool)
        for c in (0, 1):
            res = extract_dots(grays[c], prediction[4 * c:4 * c + 4], DEFAULT_WINDOW, DEFAULT_THRESHOLD,
                               DEFAULT_WEIGHTING, border_retry_window=2 * DEFAULT_WINDOW + 1)
            measured[4 * c:4 * c + 4], valid[4 * c:4 * c + 4] = res.uv, res.valid
        t1 = clock()
        step = tracker_step(x0, cov0, misses0, status0, measured, valid, command, params)
        y = np.where(valid[:, None], measured, step.x[:, :, 0]).reshape(2, 4, 2)
        t2 = clock()
        X_BG = kin.fk_tool(q)
        p_B = transform_points(X_BG, points_G)
        Z1, Z2 = depths_from_points(p_B, cal["X_BC1"]), depths_from_points(p_B, cal["X_BC2"])
        res = controller.step(y[0], y[1], y_r[0], y_r[1], Z1, Z2, p_BR=X_BG[:3, 3],
                              valid_cam1=valid[:4], valid_cam2=valid[4:])
        t3 = clock()
        generator.step(q, res.screw, X_BT_current=X_BG)
        t4 = clock()
        totals.append(t4 - t0)
        for name, dt in zip(parts, (t1 - t0, t2 - t1, t3 - t2, t4 - t3)):
            parts[name].append(dt)
        valid_count = int(valid.sum())
    ms = 1000.0 * np.asarray(totals)
    out = {"control_sample_median_ms": float(np.median(ms)), "control_sample_p90_ms": float(np.percentile(ms, 90)),
           "control_sample_min_ms": float(ms.min()), "control_sample_repeats": int(repeats),
           "control_sample_valid_features": valid_count, "control_sample_ibvs_status": res.status}
    for name, values in parts.items():
        out[f"control_sample_{name}_ms"] = float(1000.0 * np.median(values))
    out["control_sample_target_ms"] = 2.0
    out["control_sample_pass"] = bool(out["control_sample_median_ms"] <= 2.0)
    return out


# ------------------------------------------------------------------------------- the run
def write_trials_csv(path, rows):
    """``trials.csv``: one row per grasp, the columns :data:`CSV_COLUMNS` (missing values empty)."""
    with open(path, "w", newline="") as stream:
        writer = csv.DictWriter(stream, fieldnames=list(CSV_COLUMNS), extrasaction="ignore")
        writer.writeheader()
        for row in rows:
            writer.writerow({k: ("" if row.get(k) is None else row.get(k)) for k in CSV_COLUMNS})


def _study_calibration(study, scenario, out, calibration_path=None, scenario_path=None):
    """The controller's calibration of a study: the TRUE camera parameters (``coarse``, which
    perturbs them), else ``calibration_path``, else ``out/calibrate/calibration.yaml`` from the
    simulated calibration of the scenario (made there when missing, reused when present)."""
    from .calibration import calibration_for_scenario, calibration_from_station, obtain_calibration
    if study == "coarse":
        from ..station import build_station
        return calibration_from_station(build_station(scenario, cameras=False))
    if calibration_path is None:
        calibration_path = Path(out) / "calibrate" / "calibration.yaml"
        if not calibration_path.is_file():
            print_progress("grasp-eval: no calibration given: the simulated calibration into "
                           f"{calibration_path.parent}")
            obtain_calibration(scenario, out, scenario_path=scenario_path)
    return calibration_for_scenario(calibration_path, scenario)


def run_grasp_eval(study, out, *, trials=10, scenario=None, calibration_path=None, mode="independent", seed=0,
                   sim_seconds=30.0, metrics=None, progress=print_progress):
    """``vfdrake grasp-eval``: one study of the grasp and the control-sample timing.

    Parameters
    ----------
    study : {"noise", "coarse", "poses", "timing"}
        The study (module docstring); ``timing`` only times one control sample.
    out : path
        Output folder (exists): ``scenario.yaml``, ``trials.csv`` and, when the simulated
        calibration is made, ``calibrate/``.
    trials : int
        Grasps in the study (at least 1).
    scenario : Scenario, path or None
        A path is loaded; None is the default scenario.
    calibration_path : path, optional
        ``calibration.yaml`` of the noise and poses studies (default ``out/calibrate/calibration.yaml``,
        made by the simulated calibration of the scenario when missing); ``coarse`` perturbs the TRUE
        camera parameters instead.
    mode : {"independent", "rig"}
        ``coarse``: each camera's X_BC perturbed on its own, or the rig as one body.
    seed : int
        First noise / perturbation / pose seed.
    sim_seconds : float
        Time limit of each grasp, s.
    metrics : dict, optional
        Filled in place (``study``, ``calibration_source``, the study's summary with ``pass``,
        ``trial_problems``, the timing keys of :func:`control_sample_timing`).
    progress : callable(str), optional

    Returns
    -------
    dict
        ``metrics``.
    """
    from ..scenario import Scenario, load_scenario, save_scenario

    metrics = {} if metrics is None else metrics
    out = Path(out)
    scenario_path = None if isinstance(scenario, Scenario) else scenario
    scenario = scenario if isinstance(scenario, Scenario) else load_scenario(scenario)
    save_scenario(scenario, out / "scenario.yaml")
    metrics["study"] = study
    if study != "timing":
        calibration = _study_calibration(study, scenario, out, calibration_path, scenario_path)
        metrics["calibration_source"] = calibration["source"]
        progress(f"grasp-eval {study}: {trials} trials, scenario '{scenario.name}', calibration "
                 f"{calibration['source']}")
        kwargs = {"mode": mode, "first_seed": seed} if study == "coarse" else (
            {"seed": seed} if study == "poses" else {"first_seed": seed})
        rows, summary = run_study(study, scenario, calibration, trials=trials, sim_seconds=sim_seconds,
                                  progress=progress, **kwargs)
        metrics.update(summary)
        metrics["trial_problems"] = [f"trial {r['trial']}: {r['problems']}" for r in rows if r.get("problems")]
        write_trials_csv(out / "trials.csv", rows)
        progress(f"grasp-eval {study}: {summary['success_count']}/{summary['trials']} grasped; image "
                 f"{summary['image_error_px_mean']:.2f} (max {summary['image_error_px_max']:.2f}) px; dx/dy/dz max "
                 f"{summary['position_error_x_mm_max']:.2f}/{summary['position_error_y_mm_max']:.2f}/"
                 f"{summary['position_error_z_mm_max']:.2f} mm; rot max {summary['rotation_error_deg_max']:.2f} "
                 f"deg; pass {summary['pass']}")
    timing = control_sample_timing(scenario)
    metrics.update(timing)
    if study == "timing":
        metrics["pass"] = timing["control_sample_pass"]
    progress(f"grasp-eval: control sample median {timing['control_sample_median_ms']:.2f} ms "
             f"(extract {timing['control_sample_extract_ms']:.2f}, Kalman {timing['control_sample_kalman_ms']:.2f},"
             f" IBVS {timing['control_sample_ibvs_ms']:.2f}, IK {timing['control_sample_ik_ms']:.2f}); wrote {out}")
    return metrics
