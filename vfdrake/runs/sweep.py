"""Randomized robustness sweep of the whole task (issue 8, "sweep"; ``vfdrake sweep``).

Each trial draws a randomized scenario from a seed (:func:`sample_trial`, plain numpy, no Drake),
then a worker runs the whole task on it (:func:`run_trial`: one simulation of the task diagram,
:func:`vfdrake.runs.task.run_task`, which grasps the pen by visual servoing and then draws between
the board's dots, exactly as ``vfdrake demo`` does, without Meshcat) and returns one flat row.
:func:`run_sweep` runs the trials in parallel worker processes
(``concurrent.futures.ProcessPoolExecutor``, "spawn" start method: Drake is not fork-safe) or on a
Dask cluster, and :class:`SweepWriter` writes ``trials.csv``, ``summary.json``, ``summary.md`` and
``metrics.json`` after every finished trial, so an interrupted sweep keeps what it measured. A
sweep into an ``--out`` that holds an earlier sweep's ``trials.csv`` with rows first moves that
file to ``trials.previous.csv`` (one generation is kept; the summaries describe the new sweep).
:func:`run_sweep_job` is the whole ``vfdrake sweep`` run (specs, writer, progress bar, SIGTERM as
Ctrl-C, the summary lines).

Seeds
-----
Trial ``i`` of a sweep started with ``--seed S`` has seed ``S + i``. The seed alone fixes the
trial: the sampled parameters (``numpy.random.default_rng([seed, 0])``; the station's
imperfections from ``default_rng([seed, 2])``, so a seed's geometry does not depend on them), the
calibration error (``default_rng([seed, 1])``) and the simulation's image and force noise (``scenario.seed = seed``,
which the station's cameras and F/T sensor seed their noise from). ``vfdrake sweep --trials 1
--seed <seed>`` (with the same ``--scenario``/``--quick``/``--calibrate``) reruns that trial alone.

Nominal randomization (:data:`NOMINAL_RANGES`; written to the summary)
----------------------------------------------------------------------
* board tilt: angle uniform in [0, 10] degrees from horizontal, about a horizontal axis of
  uniform azimuth; the board plane ``Z = p1 X + p2 Y + p4`` follows from the tilted normal
  (thesis eq. 2.21);
* board offset: its centre moved by uniform [-3, 3] cm in X and Y and [-1, 3] cm in height
  (the default board centre is only 4.8 cm above the table: a 10 degree tilt of the 50 x 40 cm
  plate lowers a corner by up to 5.6 cm);
* pen pose on the table: x in [0.93, 1.10] m, y in [0.10, 0.22] m, yaw in [150, 210] degrees
  (the region :mod:`vfdrake.runs.grasp_eval` verified the grasp on);
* dots: 2-5 dots (uniform count), uniform in |x| <= 0.12 m, |y| <= 0.08 m board coordinates, at
  least 8 cm apart, the nearest-neighbour drawing path at most 0.5 m long;
* image noise sigma uniform in [1, 4] gray levels; F/T raw force noise in [0.75, 3] N (the
  torque noise scaled with it);
* camera timing: each camera's capture offset uniform within 95 % of its frame period;
* calibration error: fx and fy of each camera off by up to 0.5 % (uniform magnitude, random
  signs per camera) and the rig's pose in the robot frame off by a rigid motion of up to 2 mm
  and 0.2 degrees (both cameras moved together, ``mode="rig"`` of
  :func:`vfdrake.runs.grasp_eval.perturb_calibration`: the joint calibration determines the
  cameras' relative pose from the images themselves, so its error is mostly in X_BC, not in
  X_C1C2). The magnitudes are about those of the simulated calibration (``vfdrake calibrate
  --simulate``: 0.5 mm, 0.11 degrees, 0.5 %) and this error STANDS IN for the calibration step:
  it is applied to the TRUE camera parameters. ``--calibrate`` runs the simulated calibration per
  trial instead (slower, about 20 s a trial). Measured while choosing the model: independent
  errors of 0.2 degrees per camera break the stereo consistency by up to 2 px, the gate of the
  board-dot matching (:func:`vfdrake.vision.board_dots.stereo_match_coplanar`), and the drawing finds
  no dots;
* each camera's own calibration error on top of the rig's: its centre moved up to 0.5 mm and
  turned up to 0.03 degrees (up to ~0.6 px of epipolar error between the two), and its k1 off
  by up to 0.04 (the simulated calibration's k1 came out 0.035 / 0.046 off on the default lab);

The station's imperfections (issue 15; the base scenario's own values are replaced):

* servo transport delay uniform in [0, 30] ms (the robot's sample period, limits and friction
  stay the base scenario's);
* kinematic error: each link length [d1, a2, a3, d4, d6] off by up to 1 mm and each joint zero by
  up to 0.05 degrees (uniform, random signs): 1-3 mm of tool position error, an uncalibrated
  arm's absolute accuracy;
* the plant's pen stiffness the controller's nominal k_z times 1 + u, u uniform in [-0.3, 0.3];
* each camera's lens: k1 in [-0.4, 0], k2 in [-0.1, 0.1], p1 and p2 within +/- 5e-4 (up to ~5 px
  at the corners), and its capture jitter in [0, 3] ms;
* the image sensor: read noise in [0, 2] gray levels and full well in [5000, 20000] electrons
  (shot noise), besides the additive noise above;
* grasp offset (the pen starting in the gripper, quick mode): up to 1 mm in a random direction
  and up to 1 degree about the pen's axis.

A draw is kept only if it satisfies the geometric checks of :func:`check_trial_geometry`
(nothing measured by the controller; the checks choose the experiment): the board's corners
stay above the table; the taught ready point
(``robot.draw_ready_tip_xyz``) stays beside the board (at most 5 mm inside its footprint) and 4 cm
above it; the pen lies clear of the board's
footprint and all its dots project into both images and are not hidden by the board; every
board dot projects 10 px inside both images, is not behind the held pen or the gripper at the
ready pose, and is 6 cm from the pen's dots. Otherwise the draw is repeated (the count is in
the parameters, ``redraws``).

Quick mode (tests): the pen starts held in the nominal grasp at the ready pose (no grasp: the
drawing diagram alone, :func:`vfdrake.runs.task.run_draw`), two dots 8-12 cm apart, and the
drawing's time limit is 40 s.

Row (one per trial; :data:`CSV_COLUMNS`, a failed trial is a row too): ``seed``, ``success``
(grasped, and drawn to phase ``done``: no safety stop), ``force_max_N`` (the largest TRUE normal
contact force of the pen tip on the board over the whole drawing part of the task: from the end
of the grasp to the end of the simulation, from the task's ``truth_force_W`` log; the grasp is
left out because the tip's contact with the table is not a force on the board), ``error`` (text,
empty when the trial ran), ``wall_seconds``, ``rerun`` (the command that reruns it, shell-quoted), the sampled
parameters and every scalar metric of the task (:mod:`vfdrake.analysis.task_metrics`; the
drawing's own ``force_max_N`` is the column ``draw_force_max_N``). The trial's own
``DIR/trials/<seed>/metrics.json`` holds the full metrics (lists and logs too) and its
``scenario.yaml``.
"""
from __future__ import annotations

import contextlib
import csv
import dataclasses as dc
import json
import math
import os
import shlex
import sys
import time
import traceback
from pathlib import Path

import numpy as np

from ..errors import BadInputError, RunInterrupted
from ..geometry import invert_pose, transform_points
from ..runio import progress, to_jsonable, write_page
from ..scenario import BoardDot, ScenarioError, camera_intrinsics_and_pose, plane_pose, validate_scenario

__all__ = ["NOMINAL_RANGES", "QUICK_DOT_DISTANCE_M", "sample_trial", "check_trial_geometry",
           "apply_calibration_error", "trial_seeds", "make_spec", "run_trial", "failed_row", "run_sweep",
           "run_sweep_job", "SweepWriter", "summarize", "CSV_COLUMNS", "PARAM_COLUMNS", "METRIC_COLUMNS",
           "ProgressBar"]

#: Nominal randomization ranges (see the module docstring); units in the names.
NOMINAL_RANGES = {
    "board_tilt_deg": (0.0, 10.0),
    "board_offset_xy_m": (-0.03, 0.03),
    "board_offset_z_m": (-0.01, 0.03),
    "pen_x_m": (0.93, 1.10),
    "pen_y_m": (0.10, 0.22),
    "pen_yaw_deg": (150.0, 210.0),
    "dot_count": (2, 5),
    "dot_region_half_size_m": (0.12, 0.08),
    "dot_min_spacing_m": 0.08,
    "dot_path_max_m": 0.5,
    "image_noise_sigma_gray": (1.0, 4.0),
    "force_noise_std_N": (0.75, 3.0),
    "capture_offset_fraction_of_frame": (0.0, 0.95),
    "calibration_focal_error_pct": (0.0, 0.5),
    "calibration_translation_error_mm": (0.0, 2.0),
    "calibration_rotation_error_deg": (0.0, 0.2),
    # the station's imperfections (issue 15), drawn from their own stream default_rng([seed, 2])
    "servo_delay_s": (0.0, 0.03),
    "link_length_error_m": 0.001,
    "joint_offset_error_deg": 0.05,
    "pen_stiffness_error_rel": (-0.3, 0.3),
    "distortion_k1": (-0.4, 0.0),
    "distortion_k2": (-0.1, 0.1),
    "distortion_tangential": 5e-4,
    "capture_jitter_s": (0.0, 0.003),
    "image_read_noise_gray": (0.0, 2.0),
    "image_full_well_electrons": (5000.0, 20000.0),
    "grasp_offset_m": 0.001,
    "grasp_offset_deg": 1.0,
    "calibration_camera_translation_error_mm": (0.0, 0.5),
    "calibration_camera_rotation_error_deg": (0.0, 0.03),
    "calibration_k1_error": (0.0, 0.04),
    # the board's flexibility: tilt stiffness about its stand (log-uniform), N m/rad, and the
    # stand's distance from the board centre, m (a random direction in the board's plane)
    "board_tilt_stiffness_Nm_per_rad": (150.0, 3000.0),
    "board_support_offset_m": 0.2,
}

#: Distance range of the two dots in quick mode, m.
QUICK_DOT_DISTANCE_M = (0.08, 0.12)

#: Time limits, s: the whole task in one simulation (the grasp's former 40 s and the drawing's
#: 90 s), and the drawing alone in quick mode.
TASK_SIM_SECONDS = 130.0
QUICK_DRAW_SIM_SECONDS = 40.0

MAX_DRAWS = 500

PARAM_COLUMNS = [
    "board_tilt_deg", "board_tilt_azimuth_deg", "board_offset_x_m", "board_offset_y_m", "board_offset_z_m",
    "board_p1", "board_p2", "board_p4", "pen_x_m", "pen_y_m", "pen_yaw_deg", "dot_count", "dots_board_xy_m",
    "dot_path_m", "image_noise_sigma_gray", "force_noise_std_N", "camera1_capture_offset_s",
    "camera2_capture_offset_s", "calibration_focal_error_pct", "calibration_translation_error_mm",
    "calibration_rotation_error_deg", "calibration_source", "redraws",
    "servo_delay_s", "link_length_error_max_mm", "joint_offset_error_max_deg", "pen_stiffness_plant_N_per_m",
    "pen_stiffness_controller_N_per_m", "pen_stiffness_error_pct", "camera1_distortion", "camera2_distortion",
    "camera1_capture_jitter_s", "camera2_capture_jitter_s", "image_read_noise_gray", "image_full_well_electrons",
    "grasp_offset_mm", "grasp_offset_deg", "calibration_camera1_translation_error_mm",
    "calibration_camera2_translation_error_mm", "calibration_camera1_rotation_error_deg",
    "calibration_camera2_rotation_error_deg", "calibration_camera1_k1_error", "calibration_camera2_k1_error",
    "board_tilt_stiffness_Nm_per_rad", "board_support_xy_m",
]

METRIC_COLUMNS = [
    # the task (vfdrake.runs.task.run_task; empty in quick mode)
    "task_phase",
    # grasp (vfdrake.analysis.task_metrics.grasp_metrics)
    "grasp_success", "grasp_phase", "grasp_image_error_px", "grasp_position_error_x_mm",
    "grasp_position_error_y_mm", "grasp_position_error_z_mm", "grasp_rotation_error_deg", "grasp_converged_s",
    "pen_lift_m", "pen_slip_in_gripper_mm", "camera1_gripper_prediction_rms_px",
    "camera2_gripper_prediction_rms_px", "camera1_rotation_correction_deg", "camera2_rotation_correction_deg",
    # draw (vfdrake.analysis.task_metrics.draw_metrics)
    "draw_phase", "dots_detected", "first_contact_s", "force_rms_error_N", "draw_force_max_N",
    "force_max_norm_N", "force_max_time_s", "force_overshoot_N", "contact_lost_s", "drawing_seconds",
    "line_deviation_max_mm", "line_deviation_rms_mm", "dot_error_max_mm", "plane_slope_error_deg",
    "plane_offset_error_mm", "plane_converged_s", "ink_points",
    # the one simulation (grasp and draw together; the drawing alone in quick mode)
    "sim_seconds", "simulation_wall_seconds", "realtime_factor", "rendering",
    "grasp_detection_problems", "draw_detection_problems", "blas_threads",
]

CSV_COLUMNS = ["seed", "success", "force_max_N", "error", "wall_seconds", "rerun"] + PARAM_COLUMNS + METRIC_COLUMNS

#: Metrics whose largest values the summary lists with their seeds.
WORST_BY = ("force_max_N", "line_deviation_max_mm")


# ----------------------------------------------------------------------------------- sampling
def _true_cameras(scenario):
    """Ground-truth (K (3, 3), X_WC (4, 4), camera config) of each camera, by
    :func:`vfdrake.scenario.camera_intrinsics_and_pose` (the rule the station uses)."""
    return [(*camera_intrinsics_and_pose(c), c) for c in scenario.cameras]


def _inside_image(uv, camera, margin_px):
    return bool(np.all(np.isfinite(uv)) and np.all(uv[:, 0] >= margin_px) and np.all(uv[:, 1] >= margin_px)
                and np.all(uv[:, 0] <= camera.width - 1 - margin_px)
                and np.all(uv[:, 1] <= camera.height - 1 - margin_px))


def _segment_distance(a0, a1, b0, b1):
    """Smallest distance between the segments a0-a1 and b0-b1 (3,), by sampling one densely."""
    s = np.linspace(0.0, 1.0, 60)[:, None]
    points = a0 + s * (a1 - a0)
    d = b1 - b0
    t = np.clip((points - b0) @ d / max(d @ d, 1e-12), 0.0, 1.0)
    return float(np.min(np.linalg.norm(points - (b0 + t[:, None] * d), axis=1)))


def _footprint_distance(p_xy, corners_xy):
    """Signed XY distance of a point from a convex polygon (negative inside)."""
    n = len(corners_xy)
    inside = True
    best = np.inf
    area = 0.5 * sum(corners_xy[i, 0] * corners_xy[(i + 1) % n, 1] - corners_xy[(i + 1) % n, 0] * corners_xy[i, 1]
                     for i in range(n))
    for i in range(n):
        a, b = corners_xy[i], corners_xy[(i + 1) % n]
        cross = (b[0] - a[0]) * (p_xy[1] - a[1]) - (b[1] - a[1]) * (p_xy[0] - a[0])
        if cross * area < 0:
            inside = False
        t = np.clip((p_xy - a) @ (b - a) / ((b - a) @ (b - a)), 0.0, 1.0)
        best = min(best, float(np.linalg.norm(p_xy - (a + t * (b - a)))))
    return -best if inside else best


def _pen_points_W(scenario):
    """World points (5 dots, grasp point) of the pen lying on the table; same pose as the station."""
    from ..tool_geometry import features, pen_dots_P
    pen = features("pen")
    yaw = math.radians(scenario.pen.yaw_deg)
    X = np.eye(4)
    X[:3, :3] = [[math.cos(yaw), -math.sin(yaw), 0.0], [math.sin(yaw), math.cos(yaw), 0.0], [0.0, 0.0, 1.0]]
    X[:3, 3] = [scenario.pen.x, scenario.pen.y, scenario.table.height + pen["rest_height_above_table"] + 1e-4]
    return transform_points(X, pen_dots_P()), transform_points(X, np.array([pen["grasp_point"]]))[0]


def _ready_tool_segments(scenario):
    """Segments (pairs of (3,) points) of the held pen and the gripper at the drawing ready pose."""
    from ..tool_geometry import R_WG_drawing, tool_pose_for_tip
    tip = np.asarray(scenario.robot.draw_ready_tip_xyz, dtype=float)
    X_WG = tool_pose_for_tip(tip, R_WG_drawing())
    centre = X_WG[:3, 3]
    flange = centre - 0.30 * X_WG[:3, 2]          # gripper, F/T sensor and wrist along -z_G
    top = tip + np.array([0.0, 0.0, 0.16])         # the held pen above its tip
    return [(tip, top), (centre, flange)]


def _marker_targets_W(scenario, X_WBoard, dots_W, force_reference_N=2.0, hover_height_m=0.03):
    """Where the drawing will servo the pen's marker: at each dot while pressing, and at the
    hover point above each (any dot can be the first one)."""
    from ..tool_geometry import R_WG_drawing, features, marker_offset_while_pressing, marker_points_at_dots
    offset = marker_offset_while_pressing(R_WG_drawing(), force_reference_N / scenario.pen.tip_stiffness_N_per_m)
    n, r = X_WBoard[:3, 2], features("pen")["tip_radius"]
    return np.vstack([marker_points_at_dots(dots_W, n, r, offset), marker_points_at_dots(dots_W, n, r, offset,
                                                                                          hover_height_m)])


def check_trial_geometry(scenario, quick=False):
    """Geometric checks of a sampled scenario (see the module docstring); a list of problems.

    Ground truth chooses the experiment here; the controller never sees it.
    """
    problems = []
    wb = scenario.whiteboard
    X_WBoard = plane_pose(wb.p1, wb.p2, wb.p4, wb.center_xy, wb.yaw_deg)
    hx, hy = wb.half_size
    corners = transform_points(X_WBoard, [[sx * hx, sy * hy, 0.0] for sx, sy in ((-1, -1), (1, -1), (1, 1), (-1, 1))])
    if corners[:, 2].min() < scenario.table.height + 0.005:
        problems.append(f"a board corner at Z = {corners[:, 2].min():.3f} m, in the table")
    tip = np.asarray(scenario.robot.draw_ready_tip_xyz, dtype=float)
    tip_Board = transform_points(invert_pose(X_WBoard), tip[None, :])[0]
    if abs(tip_Board[0]) < hx + 0.03 and abs(tip_Board[1]) < hy + 0.03 and tip_Board[2] < 0.04:
        problems.append(f"ready tip only {tip_Board[2] * 100:.1f} cm above the board")
    # The ready point is taught beside the board: with the board under it, the turn of the held
    # pen toward it (reorient) hit the board (measured: 25 N, sweep seed 1 before this check).
    if _footprint_distance(tip[:2], corners[:, :2]) < -0.005:
        problems.append("the ready tip lies over the board (more than 5 mm inside its footprint)")
    cameras = _true_cameras(scenario)
    dots_W = transform_points(X_WBoard, [[d.x, d.y, 0.0] for d in wb.dots])
    pen_dots, grasp_point = _pen_points_W(scenario)
    segments = _ready_tool_segments(scenario)
    for K, X_WC, camera in cameras:
        from ..camera import project_points
        if not _inside_image(project_points(K, X_WC, dots_W), camera, 10.0):
            problems.append(f"{camera.name}: a board dot lies outside the image (10 px margin)")
        if not _inside_image(project_points(K, X_WC, _marker_targets_W(scenario, X_WBoard, dots_W)), camera, 12.0):
            # The drawing tracks the pen's marker, ~6 cm up the pen from the tip: at a dot near
            # the image's top edge it leaves the image (sweep seed 18: lost in both cameras).
            problems.append(f"{camera.name}: the pen's marker would leave the image at a dot (12 px margin)")
        centre = X_WC[:3, 3]
        for j, p in enumerate(dots_W):
            if min(_segment_distance(p, centre, a, b) for a, b in segments) < 0.05:
                problems.append(f"{camera.name}: board dot {j} behind the held pen or gripper at the ready pose")
        if not quick:
            if not _inside_image(project_points(K, X_WC, pen_dots), camera, 8.0):
                problems.append(f"{camera.name}: a pen dot lies outside the image (8 px margin)")
            for j, p in enumerate(pen_dots):
                # Does the ray from the pen dot to the camera cross the board plate?
                n, o = X_WBoard[:3, 2], X_WBoard[:3, 3]
                d = centre - p
                denom = d @ n
                if abs(denom) > 1e-9:
                    t = (o - p) @ n / denom
                    if 0.0 < t < 1.0:
                        q = transform_points(invert_pose(X_WBoard), (p + t * d)[None, :])[0]
                        if abs(q[0]) < hx + 0.02 and abs(q[1]) < hy + 0.02:
                            problems.append(f"{camera.name}: pen dot {j} hidden by the board")
    if not quick:
        corners_xy = corners[:, :2]
        if _footprint_distance(grasp_point[:2], corners_xy) < 0.06:
            problems.append("the pen's grasp point is within 6 cm of the board's footprint")
        if min(_footprint_distance(p[:2], corners_xy) for p in pen_dots) < 0.03:
            problems.append("a pen dot is within 3 cm of the board's footprint")
        if np.min(np.linalg.norm(dots_W[:, None] - pen_dots[None], axis=2)) < 0.06:
            problems.append("a board dot is within 6 cm of a pen dot")
    return problems


def _nearest_neighbour_path(points_xy, start_xy):
    """Length of the nearest-neighbour path through the points from the one nearest start_xy."""
    rest = list(range(len(points_xy)))
    i = int(np.argmin(np.linalg.norm(points_xy - start_xy, axis=1)))
    rest.remove(i)
    length = 0.0
    while rest:
        j = rest[int(np.argmin(np.linalg.norm(points_xy[rest] - points_xy[i], axis=1)))]
        length += float(np.linalg.norm(points_xy[j] - points_xy[i]))
        rest.remove(j)
        i = j
    return length


def _sample_dots(rng, quick, ranges):
    if quick:
        hx, hy = ranges["dot_region_half_size_m"]
        for _ in range(200):
            a = rng.uniform([-hx, -hy], [hx, hy])
            distance = rng.uniform(*QUICK_DOT_DISTANCE_M)
            angle = rng.uniform(0.0, 2.0 * math.pi)
            b = a + distance * np.array([math.cos(angle), math.sin(angle)])
            if abs(b[0]) <= hx and abs(b[1]) <= hy:
                break
        return np.array([a, b])
    count = int(rng.integers(ranges["dot_count"][0], ranges["dot_count"][1] + 1))
    hx, hy = ranges["dot_region_half_size_m"]
    dots = []
    for _ in range(200):
        p = rng.uniform([-hx, -hy], [hx, hy])
        if all(np.linalg.norm(p - q) >= ranges["dot_min_spacing_m"] for q in dots):
            dots.append(p)
            if len(dots) == count:
                break
    return np.array(dots)


def sample_trial(seed, base_scenario, quick=False, ranges=None):
    """The randomized scenario of one trial (see the module docstring for the ranges).

    Parameters
    ----------
    seed : int
        The trial's seed; it alone fixes the draw (``default_rng([seed, 0])``), the calibration
        error and the simulation's noise (``scenario.seed = seed``).
    base_scenario : vfdrake.scenario.Scenario
        The scenario to randomize (cameras, robot, table and the rest are kept).
    quick : bool
        Quick mode: the pen starts in the gripper, two dots 8-12 cm apart.
    ranges : dict, optional
        Overrides of :data:`NOMINAL_RANGES`.

    Returns
    -------
    (Scenario, dict, dict)
        The trial's scenario (validated like :func:`vfdrake.scenario.load_scenario` does), the
        calibration error (``focal_rel``, ``translation_m``, ``rotation_deg``, ``seed``; for
        :func:`apply_calibration_error`) and the flat parameters (:data:`PARAM_COLUMNS`).

    Raises
    ------
    ScenarioError
        If no draw in :data:`MAX_DRAWS` passes :func:`check_trial_geometry` (ranges too wide for
        the base scenario), or a sampled scenario fails validation.
    """
    ranges = {**NOMINAL_RANGES, **(ranges or {})}
    unknown = set(ranges) - set(NOMINAL_RANGES)
    if unknown:
        raise ValueError(f"unknown randomization range(s) {sorted(unknown)}; known: {sorted(NOMINAL_RANGES)}")
    seed = int(seed)
    rng = np.random.default_rng([seed, 0])
    base = base_scenario
    wb0 = base.whiteboard
    z0 = wb0.p1 * wb0.center_xy[0] + wb0.p2 * wb0.center_xy[1] + wb0.p4
    problems = []
    for draw in range(MAX_DRAWS):
        tilt = rng.uniform(*ranges["board_tilt_deg"])
        azimuth = rng.uniform(0.0, 360.0)
        # The normal tilted by `tilt` toward the azimuth direction; plane slopes from it (eq. 2.21).
        n = np.array([math.sin(math.radians(tilt)) * math.cos(math.radians(azimuth)),
                      math.sin(math.radians(tilt)) * math.sin(math.radians(azimuth)), math.cos(math.radians(tilt))])
        p1, p2 = -n[0] / n[2], -n[1] / n[2]
        dx, dy = rng.uniform(*ranges["board_offset_xy_m"], size=2)
        dz = rng.uniform(*ranges["board_offset_z_m"])
        cx, cy = wb0.center_xy[0] + dx, wb0.center_xy[1] + dy
        p4 = z0 + dz - p1 * cx - p2 * cy
        pen_x = rng.uniform(*ranges["pen_x_m"])
        pen_y = rng.uniform(*ranges["pen_y_m"])
        pen_yaw = rng.uniform(*ranges["pen_yaw_deg"])
        dots = _sample_dots(rng, quick, ranges)
        sigma = rng.uniform(*ranges["image_noise_sigma_gray"])
        force_noise = rng.uniform(*ranges["force_noise_std_N"])
        fractions = rng.uniform(*ranges["capture_offset_fraction_of_frame"], size=len(base.cameras))
        focal_pct = rng.uniform(*ranges["calibration_focal_error_pct"])
        translation_mm = rng.uniform(*ranges["calibration_translation_error_mm"])
        rotation_deg = rng.uniform(*ranges["calibration_rotation_error_deg"])
        if not quick and len(dots) < ranges["dot_count"][0]:
            problems = [f"only {len(dots)} dots fit at {ranges['dot_min_spacing_m']} m spacing"]
            continue
        tip_xy = np.asarray(base.robot.draw_ready_tip_xyz[:2])
        path = _nearest_neighbour_path(dots, tip_xy - np.array([cx, cy])) if len(dots) > 1 else 0.0
        if not quick and path > ranges["dot_path_max_m"]:
            problems = [f"dot path {path:.2f} m longer than {ranges['dot_path_max_m']} m"]
            continue
        wb = dc.replace(wb0, p1=float(p1), p2=float(p2), p4=float(p4), center_xy=[float(cx), float(cy)],
                        dots=[BoardDot(float(x), float(y)) for x, y in dots])
        cameras = [dc.replace(c, capture_offset_s=float(f / c.frame_rate_hz)) for c, f in zip(base.cameras, fractions)]
        fs = base.force_sensor
        scale = force_noise / fs.noise_std_N if fs.noise_std_N > 0 else 1.0
        scenario = dc.replace(
            base, name=f"{base.name}_sweep_{seed}", seed=seed, whiteboard=wb, cameras=cameras,
            image=dc.replace(base.image, noise_sigma_gray=float(sigma)),
            force_sensor=dc.replace(fs, noise_std_N=float(force_noise), noise_std_Nm=float(fs.noise_std_Nm * scale)),
            pen=dc.replace(base.pen, x=float(pen_x), y=float(pen_y), yaw_deg=float(pen_yaw),
                           start="gripper" if quick else "table"))
        problems = check_trial_geometry(scenario, quick=quick)
        if problems:
            continue
        scenario, calibration_error, imperfections = _sample_imperfections(seed, scenario, ranges)
        validate_scenario(scenario, f"sweep trial seed {seed}")
        calibration_error.update({"focal_rel": focal_pct / 100.0, "translation_m": translation_mm / 1000.0,
                                  "rotation_deg": float(rotation_deg), "seed": [seed, 1]})
        params = {
            "board_tilt_deg": float(tilt), "board_tilt_azimuth_deg": float(azimuth),
            "board_offset_x_m": float(dx), "board_offset_y_m": float(dy), "board_offset_z_m": float(dz),
            "board_p1": float(p1), "board_p2": float(p2), "board_p4": float(p4),
            "pen_x_m": float(pen_x), "pen_y_m": float(pen_y), "pen_yaw_deg": float(pen_yaw),
            "dot_count": int(len(dots)),
            "dots_board_xy_m": " ".join(f"{x:.4f},{y:.4f}" for x, y in dots),
            "dot_path_m": float(path), "image_noise_sigma_gray": float(sigma), "force_noise_std_N": float(force_noise),
            "calibration_focal_error_pct": float(focal_pct), "calibration_translation_error_mm": float(translation_mm),
            "calibration_rotation_error_deg": float(rotation_deg), "redraws": draw,
        }
        for i, c in enumerate(cameras):
            params[f"camera{i + 1}_capture_offset_s"] = c.capture_offset_s
        params.update(imperfections)
        return scenario, calibration_error, params
    raise ScenarioError(f"sweep trial seed {seed}: no randomized scenario passed the geometric checks in "
                        f"{MAX_DRAWS} draws (last: {'; '.join(problems)}); narrow the ranges")


def _sample_imperfections(seed, scenario, ranges):
    """The station's imperfections of a trial (issue 15), from ``default_rng([seed, 2])`` (so
    the geometry of a seed does not depend on them): (scenario with them, the per-camera part
    of the calibration error, flat parameters).

    The plant's pen stiffness is the controller's nominal k_z (``control.pen_stiffness_N_per_m``,
    else the plant's base value, which then becomes the controller's) times 1 + u; the grasp
    offset acts only when the pen starts in the gripper (quick mode; the whole task grasps it
    physically); each camera gets its own lens and its own calibration error on top of the
    rig's common one (``calibration_error``: ``camera_translation_m``, ``camera_rotation_deg``,
    ``k1_error``, two values each).
    """
    rng = np.random.default_rng([int(seed), 2])
    r = scenario.robot
    delay = float(rng.uniform(*ranges["servo_delay_s"]))
    links = rng.uniform(-1.0, 1.0, 5) * ranges["link_length_error_m"]
    offsets = rng.uniform(-1.0, 1.0, 6) * ranges["joint_offset_error_deg"]
    k_control = scenario.control.pen_stiffness_N_per_m or scenario.pen.tip_stiffness_N_per_m
    u = float(rng.uniform(*ranges["pen_stiffness_error_rel"]))
    k_plant = k_control * (1.0 + u)
    cameras, params, k1_errors, translations, rotations = [], {}, [], [], []
    for i, c in enumerate(scenario.cameras):
        distortion = [float(rng.uniform(*ranges["distortion_k1"])), float(rng.uniform(*ranges["distortion_k2"])),
                      *map(float, rng.uniform(-1.0, 1.0, 2) * ranges["distortion_tangential"]), 0.0]
        jitter = float(rng.uniform(*ranges["capture_jitter_s"]))
        cameras.append(dc.replace(c, distortion=distortion, capture_jitter_s=min(jitter, 0.45 / c.frame_rate_hz)))
        k1_errors.append(float(rng.choice([-1.0, 1.0]) * rng.uniform(*ranges["calibration_k1_error"])))
        translations.append(float(rng.uniform(*ranges["calibration_camera_translation_error_mm"])) / 1000.0)
        rotations.append(float(rng.uniform(*ranges["calibration_camera_rotation_error_deg"])))
        params[f"camera{i + 1}_distortion"] = " ".join(f"{v:.5f}" for v in distortion)
        params[f"camera{i + 1}_capture_jitter_s"] = cameras[-1].capture_jitter_s
        params[f"calibration_camera{i + 1}_translation_error_mm"] = translations[-1] * 1000.0
        params[f"calibration_camera{i + 1}_rotation_error_deg"] = rotations[-1]
        params[f"calibration_camera{i + 1}_k1_error"] = k1_errors[-1]
    read_noise = float(rng.uniform(*ranges["image_read_noise_gray"]))
    full_well = float(rng.uniform(*ranges["image_full_well_electrons"]))
    direction = rng.standard_normal(3)
    grasp_offset = direction / np.linalg.norm(direction) * rng.uniform(0.0, ranges["grasp_offset_m"])
    grasp_deg = float(rng.uniform(-1.0, 1.0) * ranges["grasp_offset_deg"])
    # Drawn last, so that the draws above (and earlier sweeps' trials) do not move.
    low, high = ranges["board_tilt_stiffness_Nm_per_rad"]
    tilt_stiffness = float(np.exp(rng.uniform(np.log(low), np.log(high))))
    angle, radius = rng.uniform(0.0, 2.0 * np.pi), ranges["board_support_offset_m"] * np.sqrt(rng.uniform())
    half = np.asarray(scenario.whiteboard.half_size, dtype=float)
    support = np.clip(radius * np.array([np.cos(angle), np.sin(angle)]), -half, half)
    scenario = dc.replace(
        scenario, cameras=cameras,
        whiteboard=dc.replace(scenario.whiteboard, tilt_stiffness_Nm_per_rad=tilt_stiffness,
                              support_xy=list(map(float, support))),
        robot=dc.replace(r, servo_delay_s=delay, link_length_error_m=list(map(float, links)),
                         joint_offset_error_deg=list(map(float, offsets))),
        pen=dc.replace(scenario.pen, tip_stiffness_N_per_m=float(k_plant), grasp_offset_m=list(map(float, grasp_offset)),
                       grasp_offset_deg=grasp_deg),
        control=dc.replace(scenario.control, pen_stiffness_N_per_m=float(k_control)),
        image=dc.replace(scenario.image, read_noise_gray=read_noise, full_well_electrons=full_well))
    params.update({
        "servo_delay_s": delay, "link_length_error_max_mm": float(np.max(np.abs(links)) * 1000.0),
        "joint_offset_error_max_deg": float(np.max(np.abs(offsets))), "pen_stiffness_plant_N_per_m": float(k_plant),
        "pen_stiffness_controller_N_per_m": float(k_control),
        "pen_stiffness_error_pct": float(abs(k_plant - k_control) / k_plant * 100.0),
        "image_read_noise_gray": read_noise, "image_full_well_electrons": full_well,
        "grasp_offset_mm": float(np.linalg.norm(grasp_offset) * 1000.0), "grasp_offset_deg": grasp_deg,
        "board_tilt_stiffness_Nm_per_rad": tilt_stiffness,
        "board_support_xy_m": " ".join(f"{v:.4f}" for v in support)})
    error = {"camera_translation_m": translations, "camera_rotation_deg": rotations, "k1_error": k1_errors}
    return scenario, error, params


def apply_calibration_error(calibration, calibration_error):
    """The calibration the controller gets: ``calibration`` (K1, K2, X_BC1, X_BC2, dist1, dist2;
    the truth) with the sampled error, by :func:`vfdrake.runs.grasp_eval.perturb_calibration`:
    first one rigid motion of both cameras (``mode="rig"``; focal signs per camera; the random
    signs, axis and direction from ``calibration_error["seed"]``), then, when the error has them,
    each camera's own pose error (``camera_translation_m``, ``camera_rotation_deg``: two values,
    ``mode="independent"``; they break the stereo geometry as a real calibration's residual
    does) and its own k1 error (``k1_error``, added to ``dist1``/``dist2``)."""
    from .grasp_eval import perturb_calibration
    rng = np.random.default_rng(calibration_error["seed"])
    out, info = perturb_calibration(calibration, rng, focal_rel=calibration_error["focal_rel"],
                                    translation_m=calibration_error["translation_m"],
                                    rotation_deg=calibration_error["rotation_deg"], mode="rig")
    text = ""
    if "camera_translation_m" in calibration_error:
        out, own = perturb_calibration(out, rng, focal_rel=0.0, translation_m=calibration_error["camera_translation_m"],
                                       rotation_deg=calibration_error["camera_rotation_deg"], mode="independent")
        info.update({f"own_{k}": v for k, v in own.items() if k != "mode"})
        text = (f"; each camera's own {own['camera1_centre_shift_m'] * 1000:.2f} / "
                f"{own['camera2_centre_shift_m'] * 1000:.2f} mm, {own['camera1_rotation_error_deg']:.3f} / "
                f"{own['camera2_rotation_error_deg']:.3f} deg")
    for k, dk1 in zip((1, 2), calibration_error.get("k1_error", ())):
        if f"dist{k}" in out:
            dist = np.array(out[f"dist{k}"], float)
            dist[0] += dk1
            out[f"dist{k}"] = dist
    out["source"] = (f"true camera parameters with a sampled calibration error "
                     f"(fx, fy {calibration_error['focal_rel']:.2%}, "
                     f"rig X_BC {calibration_error['translation_m'] * 1000:.2f} mm, "
                     f"{calibration_error['rotation_deg']:.3f} deg{text})")
    return out, info


# ----------------------------------------------------------------------------------- one trial
def trial_seeds(first_seed, trials):
    """Seeds of a sweep: trial i has seed first_seed + i."""
    return [int(first_seed) + i for i in range(int(trials))]


def rerun_command(seed, scenario_path=None, quick=False, calibrate=False, features=None):
    """The command that reruns one trial alone (into ``out/sweep_rerun_<seed>``), shell-quoted
    (``shlex.join``: a scenario path with spaces or shell characters is one argument)."""
    parts = ["vfdrake", "sweep", "--trials", "1", "--seed", str(seed)]
    if scenario_path:
        parts += ["--scenario", str(scenario_path)]
    if quick:
        parts.append("--quick")
    if calibrate:
        parts.append("--calibrate")
    if features:
        parts += ["--features", str(features)]
    parts += ["--out", f"out/sweep_rerun_{seed}"]        # not over the sweep's own outputs
    return shlex.join(parts)


def make_spec(seed, out_dir, scenario_path=None, quick=False, calibrate=False, ranges=None, features=None):
    """What a worker needs for one trial (a plain, picklable dict); ``features``: the cameras'
    ``image.features`` ("rendered" or "projected"; None: the scenario's)."""
    return {"seed": int(seed), "out_dir": str(out_dir), "scenario_path": str(scenario_path) if scenario_path else None,
            "quick": bool(quick), "calibrate": bool(calibrate), "ranges": dict(ranges or {}),
            "features": features, "rerun": rerun_command(seed, scenario_path, quick, calibrate, features)}


def failed_row(spec, error, wall_seconds=float("nan")):
    """The row of a trial that did not run to the end (``error`` text)."""
    return {"seed": spec["seed"], "success": False, "force_max_N": None, "error": str(error)[:2000],
            "wall_seconds": wall_seconds, "rerun": spec["rerun"]}


@contextlib.contextmanager
def _output_to(path):
    """Send this process's stdout and stderr (Python and the C++ file descriptors) to ``path``."""
    sys.stdout.flush()
    sys.stderr.flush()
    with open(path, "a") as log:
        saved = os.dup(1), os.dup(2)
        os.dup2(log.fileno(), 1)
        os.dup2(log.fileno(), 2)
        try:
            with contextlib.redirect_stdout(log), contextlib.redirect_stderr(log):
                yield
        finally:
            sys.stdout.flush()
            sys.stderr.flush()
            os.dup2(saved[0], 1)
            os.dup2(saved[1], 2)
            os.close(saved[0])
            os.close(saved[1])


def _scalars(metrics):
    return {k: v for k, v in metrics.items() if isinstance(v, (bool, int, float, str, np.floating, np.integer,
                                                                np.bool_)) or v is None}


def _true_force_max(built, context, t_from=0.0):
    """The largest TRUE normal contact force of the pen tip on the board from ``t_from`` on.

    From the diagram's ``truth_force_W`` log (the force on the tip, world frame, ground truth)
    projected on the board's normal, as :func:`vfdrake.analysis.task_metrics.draw_metrics` does.

    Parameters
    ----------
    built : TaskDiagram or DrawDiagram
        Its ``loggers["truth_force_W"]`` and ``station.X_WBoard``.
    context : the root Context of the finished simulation
    t_from : float
        Start of the window, s (simulation clock).

    Returns
    -------
    (float, float, float or None)
        The largest normal force (N), the largest |F| (N) and the time of the first (s,
        simulation clock); (0, 0, None) when the window has no sample.
    """
    log = built.loggers["truth_force_W"].FindLog(context)
    keep = log.sample_times() >= t_from
    F, times = log.data()[:, keep], log.sample_times()[keep]
    if F.size == 0:
        return 0.0, 0.0, None
    F_normal = F.T @ built.station.X_WBoard[:3, 2]
    i = int(np.argmax(F_normal))
    return float(F_normal[i]), float(np.max(np.linalg.norm(F, axis=0))), float(times[i])


def _drawing_start_time(task, context):
    """When the task's drawing part began (the first ``task_phase`` sample past the grasp), s;
    None when the grasp never finished (the drawing never started)."""
    from ..systems.task_sequencer import TASK_PHASES
    log = task.loggers["task_phase"].FindLog(context)
    drawing = np.round(log.data()[0]) >= TASK_PHASES.index("reorient")
    return float(log.sample_times()[np.argmax(drawing)]) if drawing.any() else None


def _run_task(scenario, calibration, quick, metrics):
    """The task on one scenario in one simulation, like ``vfdrake demo`` (without Meshcat); quick
    mode: the drawing alone, the pen held. Fills ``metrics`` (flat, every metric of the run, and
    ``force_max_whole_run_N``, ``force_max_norm_N``, ``force_max_time_s`` of :func:`_true_force_max`
    over the drawing part). Returns the trial's error text ("" when the grasp did not fail)."""
    from .task import run_draw, run_task
    if quick:
        run = run_draw(scenario, calibration, sim_seconds=QUICK_DRAW_SIM_SECONDS)
        t_from = 0.0
    else:
        run = run_task(scenario, calibration, sim_seconds=TASK_SIM_SECONDS)
        t_from = _drawing_start_time(run.built, run.context) if run.metrics.get("grasp_phase") == "done" else None
    metrics.update(run.metrics)
    if t_from is not None:
        (metrics["force_max_whole_run_N"], metrics["force_max_norm_N"],
         metrics["force_max_time_s"]) = _true_force_max(run.built, run.context, t_from)
    if not quick and not metrics.get("grasp_success"):
        return f"the grasp failed (phase {metrics.get('grasp_phase')})"
    return ""


def _row_from_metrics(row, metrics, quick):
    m = _scalars(metrics)
    if "force_max_N" in m:
        row["draw_force_max_N"] = m.pop("force_max_N")
    row.update(m)
    row["force_max_N"] = m.get("force_max_whole_run_N")
    grasped = True if quick else bool(m.get("grasp_success"))
    row["success"] = bool(grasped and m.get("draw_phase") == "done")
    return row


def _trial_calibration(spec, scenario, trial_dir, calibration_error):
    """The controller's calibration of a trial and its source text: the simulated calibration
    (``spec["calibrate"]``, into ``trial_dir/calibrate``) or the truth with the sampled error."""
    from .calibration import calibration_from_station, obtain_calibration
    if spec.get("calibrate"):
        calibration = obtain_calibration(scenario, trial_dir, scenario_path=trial_dir / "scenario.yaml")
        return calibration, "simulated calibration (vfdrake calibrate --simulate)"
    from ..station import build_station
    truth = calibration_from_station(build_station(scenario, cameras=False))
    calibration, _ = apply_calibration_error(truth, calibration_error)
    return calibration, "true parameters + sampled error"


def run_trial(spec):
    """Run one trial in this process (a worker); returns its row (never raises).

    Samples the trial (:func:`sample_trial`), writes and reloads its ``scenario.yaml`` (the
    loader's checks), obtains the calibration (the TRUE camera parameters with the sampled
    error, or with ``spec["calibrate"]`` the simulated calibration ``vfdrake calibrate
    --simulate`` on the trial's scenario), runs the whole task in one simulation (grasp, then
    draw; quick mode: only the draw, pen held), and writes the trial's ``metrics.json`` under
    ``out_dir/trials/<seed>/`` (the row and every metric of the run, with an ``error`` and a
    ``traceback`` on failure). The worker's console output goes to ``log.txt`` there.
    """
    start = time.perf_counter()
    seed = spec["seed"]
    trial_dir = Path(spec["out_dir"]) / "trials" / str(seed)
    trial_dir.mkdir(parents=True, exist_ok=True)
    row = {"seed": seed, "success": False, "force_max_N": None, "error": "", "rerun": spec["rerun"],
           "blas_threads": os.environ.get("OPENBLAS_NUM_THREADS", "unset")}
    metrics = {}
    failure = None
    try:
        with _output_to(trial_dir / "log.txt"):
            from ..scenario import load_scenario, save_scenario, with_features
            base = with_features(load_scenario(spec.get("scenario_path")), spec.get("features"))
            scenario, calibration_error, params = sample_trial(seed, base, quick=spec["quick"],
                                                               ranges=spec.get("ranges"))
            row.update(params)
            save_scenario(scenario, trial_dir / "scenario.yaml")
            scenario = load_scenario(trial_dir / "scenario.yaml")
            calibration, row["calibration_source"] = _trial_calibration(spec, scenario, trial_dir, calibration_error)
            row["error"] = _run_task(scenario, calibration, spec["quick"], metrics)
            _row_from_metrics(row, metrics, spec["quick"])
    except Exception as error:  # noqa: BLE001 - a failed trial is a row, never the end of the sweep
        row["error"] = f"{type(error).__name__}: {error}"
        failure = traceback.format_exc()[-4000:]
        if metrics:
            _row_from_metrics(row, metrics, spec["quick"])
        row["success"] = False
    row["wall_seconds"] = time.perf_counter() - start
    record = {"command": "sweep trial", **row}
    for key, value in metrics.items():
        record.setdefault(key, value)
    if failure is not None:
        record["traceback"] = failure
    (trial_dir / "metrics.json").write_text(json.dumps(to_jsonable(record), indent=2, sort_keys=True))
    return to_jsonable(row)


# ----------------------------------------------------------------------------------- engines
class ProgressBar:
    """One updating line on a terminal (done/total, successes, elapsed, ETA); plain lines otherwise."""

    def __init__(self, total, stream=None, width=24):
        self.total, self.stream, self.width = total, stream or sys.stderr, width
        self.start = time.perf_counter()
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())

    def update(self, done, successes, last_row=None):
        elapsed = time.perf_counter() - self.start
        eta = elapsed / done * (self.total - done) if done else float("nan")
        filled = int(self.width * done / max(self.total, 1))
        bar = "#" * filled + "-" * (self.width - filled)
        eta_text = f"{eta:.0f} s" if math.isfinite(eta) else "?"
        text = f"sweep [{bar}] {done}/{self.total} done, {successes} succeeded, {elapsed:.0f} s elapsed, ETA {eta_text}"
        if self.tty:
            print("\r" + text, end="\n" if done >= self.total else "", file=self.stream, flush=True)
        else:
            if last_row is not None:
                text += (f" (seed {last_row['seed']}: {'ok' if last_row['success'] else 'FAILED'}"
                         f"{', ' + str(last_row['error'])[:120] if last_row.get('error') else ''})")
            print(f"[vfdrake] {text}", file=self.stream, flush=True)


def run_sweep(specs, on_row, engine="local", workers=None, scheduler=None, *, scratch_dir=None, security=None):
    """Run the trials in parallel and call ``on_row(row)`` in this process as each finishes.

    Parameters
    ----------
    specs : list of dict
        From :func:`make_spec`.
    on_row : callable
        Called with each row (in completion order).
    engine : {"local", "dask"}
        ``local``: a ``ProcessPoolExecutor`` of ``workers`` processes ("spawn"). ``dask``:
        ``dask.distributed`` on the cluster at ``scheduler`` (``Client(scheduler)``), or on a
        ``LocalCluster(n_workers=workers, threads_per_worker=1, processes=True)`` without one.
    workers : int, optional
        Worker processes (default: the number of CPUs). Ignored with a scheduler address.
    scheduler : str, optional
        ``tcp://HOST:PORT`` or ``tls://HOST:PORT`` (:func:`check_scheduler_address`); the
        connection times out after ``SCHEDULER_CONNECT_TIMEOUT_S``.
    scratch_dir : path, optional
        The local dask cluster's scratch folder (the sweep's ``--out``/dask-scratch, not dask's
        shared default in the system temporary folder).
    security : dict, optional
        TLS files for the scheduler: ``tls_ca_file``, ``tls_client_cert``, ``tls_client_key``
        (``distributed.security.Security``, encryption required).

    Returns
    -------
    int
        The number of worker processes started: at most ``workers`` and at most one per trial
        (for a remote cluster, the workers it had).
    """
    workers = int(workers or os.cpu_count() or 1)
    if workers < 1:
        raise ValueError(f"--workers must be at least 1, got {workers}")
    if engine == "local":
        return _run_local(specs, on_row, workers)
    if engine == "dask":
        return _run_dask(specs, on_row, workers, scheduler, scratch_dir=scratch_dir, security=security)
    raise ValueError(f"--engine must be 'local' or 'dask', got {engine!r}")


def _worker_environment():
    return {name: os.environ.get(name, "1") for name in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")}


def _run_local(specs, on_row, workers):
    import concurrent.futures as cf
    import multiprocessing
    # Spawned workers inherit this environment: set the one-BLAS-thread default before they start.
    for name, value in _worker_environment().items():
        os.environ.setdefault(name, value)
    pool = cf.ProcessPoolExecutor(max_workers=min(workers, max(len(specs), 1)),
                                  mp_context=multiprocessing.get_context("spawn"))
    try:
        futures = {pool.submit(run_trial, spec): spec for spec in specs}
        # The pool starts a process per submitted trial while it has fewer than max_workers
        # ("spawn": processes are started on demand), so this is the number that ran.
        started = len(getattr(pool, "_processes", None) or {}) or min(workers, max(len(specs), 1))
        for future in cf.as_completed(futures):
            spec = futures[future]
            try:
                row = future.result()
            except Exception as error:  # noqa: BLE001 - e.g. a worker process that died
                row = failed_row(spec, f"worker failed: {type(error).__name__}: {error}")
            on_row(row)
    except BaseException:
        # Interrupted (Ctrl-C, or SIGTERM turned into KeyboardInterrupt by the command): drop the
        # queue and stop the running trials too, so that no orphaned worker keeps simulating.
        processes = list(getattr(pool, "_processes", {}).values())
        pool.shutdown(wait=False, cancel_futures=True)
        for process in processes:
            if process.is_alive():
                process.terminate()
        raise
    pool.shutdown()
    return started


#: How long the sweep waits for a dask scheduler to answer, s.
SCHEDULER_CONNECT_TIMEOUT_S = 10.0
#: Schemes of a dask scheduler address the sweep accepts (dask's TCP and TLS transports).
SCHEDULER_SCHEMES = ("tcp", "tls")


def check_scheduler_address(address, security=None):
    """The dask scheduler address ``--scheduler``, checked: ``tcp://HOST:PORT`` or
    ``tls://HOST:PORT`` with a port in 1-65535; TLS files (``security``) only with ``tls://``.

    Raises
    ------
    BadInputError
        Naming the option and what was expected.
    """
    from urllib.parse import urlsplit

    text = str(address)
    expected = "expected tcp://HOST:PORT or tls://HOST:PORT"
    parts = urlsplit(text)
    if parts.scheme not in SCHEDULER_SCHEMES:
        scheme = f"scheme {parts.scheme!r}" if parts.scheme else "scheme missing"
        raise BadInputError(f"--scheduler {text!r}: {expected} ({scheme})")
    try:
        port = parts.port
    except ValueError:
        port = None
    if not parts.hostname or port is None or not 1 <= port <= 65535 or parts.path not in ("", "/"):
        raise BadInputError(f"--scheduler {text!r}: {expected}")
    if security and parts.scheme != "tls":
        raise BadInputError(f"--scheduler {text!r}: the TLS files (--tls-*) need a tls:// address")
    return text


def _run_dask(specs, on_row, workers, scheduler, scratch_dir=None, security=None):
    try:
        from dask.distributed import Client, LocalCluster, as_completed
    except ImportError:
        raise RuntimeError("--engine dask needs dask.distributed: pip install 'vfdrake[dask]'") from None
    cluster = None
    if scheduler:
        check_scheduler_address(scheduler, security)
        kwargs = {"timeout": f"{SCHEDULER_CONNECT_TIMEOUT_S:g}s"}
        if security:
            from distributed.security import Security
            kwargs["security"] = Security(require_encryption=True, **security)
        try:
            client = Client(scheduler, **kwargs)
        except (OSError, TimeoutError) as error:
            raise BadInputError(f"--scheduler {scheduler}: no dask scheduler answered within "
                                f"{SCHEDULER_CONNECT_TIMEOUT_S:g} s ({type(error).__name__})") from None
        used = len(client.scheduler_info().get("workers", {})) or workers
    else:
        local = {} if scratch_dir is None else {"local_directory": str(scratch_dir)}
        cluster = LocalCluster(n_workers=min(workers, max(len(specs), 1)), threads_per_worker=1, processes=True,
                               dashboard_address=None, host="127.0.0.1", env=_worker_environment(), **local)
        client = Client(cluster)
        used = len(cluster.workers)
    try:
        futures = client.map(run_trial, specs, key=[f"vfdrake-trial-{s['seed']}-{time.time_ns()}" for s in specs],
                             pure=False)
        by_key = {f.key: spec for f, spec in zip(futures, specs)}
        for future in as_completed(futures):
            spec = by_key[future.key]
            try:
                row = future.result()
            except Exception as error:  # noqa: BLE001 - a worker that died or lost the task
                row = failed_row(spec, f"worker failed: {type(error).__name__}: {error}")
            on_row(row)
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
    return used


# ----------------------------------------------------------------------------------- outputs
def _finite(values):
    out = []
    for v in values:
        if isinstance(v, bool) or v is None:
            continue
        if isinstance(v, (int, float)) and math.isfinite(v):
            out.append(float(v))
    return out


def summarize(rows, ranges=None, info=None):
    """Summary of the rows: success rate, p5/p50/p95/max of each numeric column, the 5 worst
    trials by :data:`WORST_BY` with their seeds and rerun commands, the failures."""
    rows = sorted(rows, key=lambda r: r["seed"])
    n = len(rows)
    successes = sum(bool(r.get("success")) for r in rows)
    summary = {"trials": n, "successes": successes, "success_rate": successes / n if n else None,
               "ranges": ranges or NOMINAL_RANGES, **(info or {})}
    stats = {}
    for key in ["force_max_N", "wall_seconds"] + METRIC_COLUMNS:
        values = _finite(r.get(key) for r in rows)
        if values and key not in ("blas_threads", "rendering"):
            a = np.asarray(values)
            stats[key] = {"count": len(values), "p5": float(np.percentile(a, 5)), "p50": float(np.percentile(a, 50)),
                          "p95": float(np.percentile(a, 95)), "max": float(a.max())}
    summary["metrics"] = stats
    worst = {}
    for key in WORST_BY:
        ranked = sorted((r for r in rows if _finite([r.get(key)])), key=lambda r: -float(r[key]))[:5]
        worst[key] = [{"seed": r["seed"], key: r[key], "success": r["success"], "rerun": r["rerun"]} for r in ranked]
    summary["worst"] = worst
    summary["failures"] = [{"seed": r["seed"], "error": r.get("error") or
                            f"draw phase {r.get('draw_phase')}, grasp phase {r.get('grasp_phase')}",
                            "rerun": r["rerun"]} for r in rows if not r.get("success")]
    fmax = stats.get("force_max_N", {}).get("max")
    summary["force_max_N_max"] = fmax
    summary["trials_over_10_N"] = [r["seed"] for r in rows
                                   if _finite([r.get("force_max_N")]) and r["force_max_N"] > 10.0]
    return summary


def _summary_markdown(summary):
    lines = [f"# vfdrake sweep: {summary['successes']}/{summary['trials']} trials succeeded "
             f"({100 * (summary['success_rate'] or 0):.1f} %)", ""]
    for key in ("engine", "workers", "wall_seconds", "first_seed", "quick", "calibrate", "scenario", "features",
                "rendering"):
        if key in summary:
            lines.append(f"- {key}: {summary[key]}")
    lines.append(f"- largest true contact force: {summary['force_max_N_max']} N; trials above 10 N: "
                 f"{summary['trials_over_10_N'] or 'none'}")
    lines += ["", "## Randomization (nominal ranges)", ""]
    lines += [f"- {k}: {v}" for k, v in summary["ranges"].items()]
    lines += ["", "## Metrics", "", "| metric | count | p5 | p50 | p95 | max |", "|---|---|---|---|---|---|"]
    for key, s in summary["metrics"].items():
        lines.append(f"| {key} | {s['count']} | {s['p5']:.4g} | {s['p50']:.4g} | {s['p95']:.4g} | {s['max']:.4g} |")
    for key, worst in summary["worst"].items():
        lines += ["", f"## Worst 5 by {key}", "", f"| seed | {key} | success | rerun |", "|---|---|---|---|"]
        lines += [f"| {w['seed']} | {w[key]:.4g} | {w['success']} | `{w['rerun']}` |" for w in worst]
    lines += ["", "## Failures", ""]
    lines += [f"- seed {f['seed']}: {f['error']} (`{f['rerun']}`)" for f in summary["failures"]] or ["- none"]
    return "\n".join(lines) + "\n"


class SweepWriter:
    """Writes ``trials.csv``, ``summary.json``, ``summary.md`` and ``metrics.json`` in ``out``.

    :meth:`add` appends the row to ``trials.csv`` and rewrites the summaries (an interrupted
    sweep keeps every finished trial); :meth:`close` rewrites ``trials.csv`` sorted by seed.

    An earlier sweep's ``trials.csv`` in ``out`` that has rows is moved to
    ``trials.previous.csv`` first (replacing an older one): appending would mix two sweeps'
    rows (other seeds, scenario or options) under one summary, and emptying it lost them. A
    header-only file (a sweep stopped before its first trial) is not kept, so that it never
    replaces the rows of the sweep before.
    """

    def __init__(self, out, info=None, ranges=None):
        self.out = Path(out)
        self.out.mkdir(parents=True, exist_ok=True)
        self.info = dict(info or {})
        self.ranges = ranges or NOMINAL_RANGES
        self.rows = []
        self.start = time.perf_counter()
        self.previous = self._keep_previous_trials()
        self._write_csv([])

    def _keep_previous_trials(self):
        """Move an earlier ``trials.csv`` with rows to ``trials.previous.csv``; its path or None."""
        current = self.out / "trials.csv"
        try:
            with open(current, newline="") as f:
                has_rows = sum(1 for _ in csv.reader(f)) > 1
        except OSError:
            return None
        if not has_rows:
            return None
        previous = self.out / "trials.previous.csv"
        os.replace(current, previous)
        return previous

    def _write_csv(self, rows, mode="w"):
        with open(self.out / "trials.csv", mode, newline="") as f:
            writer = csv.DictWriter(f, fieldnames=CSV_COLUMNS, extrasaction="ignore")
            if mode == "w":
                writer.writeheader()
            for row in rows:
                writer.writerow({k: ("" if row.get(k) is None else row.get(k)) for k in CSV_COLUMNS})

    def add(self, row):
        self.rows.append(row)
        self._write_csv([row], mode="a")
        self.write_summary()

    def write_summary(self):
        info = {"wall_seconds": time.perf_counter() - self.start, **self.info}
        summary = summarize(self.rows, self.ranges, info)
        (self.out / "summary.json").write_text(json.dumps(to_jsonable(summary), indent=2))
        (self.out / "summary.md").write_text(_summary_markdown(summary))
        metrics = {"command": "sweep", "trials": summary["trials"], "successes": summary["successes"],
                   "success_rate": summary["success_rate"], "force_max_N_max": summary["force_max_N_max"],
                   "trials_over_10_N": len(summary["trials_over_10_N"]),
                   "failures": len(summary["failures"]), **{k: v for k, v in info.items() if not isinstance(v, dict)}}
        for key, s in summary["metrics"].items():
            for stat in ("p50", "p95", "max"):
                metrics[f"{key}_{stat}"] = s[stat]
        if summary["trials"]:
            metrics["wall_seconds_per_trial_mean"] = float(np.mean(_finite(r.get("wall_seconds") for r in self.rows)
                                                                   or [float("nan")]))
        (self.out / "metrics.json").write_text(json.dumps(to_jsonable(metrics), indent=2, sort_keys=True))
        return summary

    def close(self):
        """trials.csv sorted by seed, the summaries, and the run's page ``index.html``."""
        self._write_csv(sorted(self.rows, key=lambda r: r["seed"]))
        summary = self.write_summary()
        write_page(self.out)
        return summary


# ----------------------------------------------------------------------------------- the run
def run_sweep_job(trials=50, *, out="out/sweep", first_seed=0, workers=None, scenario_path=None, quick=False,
                  calibrate=False, engine="local", scheduler=None, command_line=None, features=None, tls=None):
    """``vfdrake sweep``: ``trials`` randomized trials in parallel, their outputs in ``out``.

    Loads the base scenario (a bad file fails here, naming the file and the field), makes one
    spec per seed (``first_seed + i``), runs them on the engine (:func:`run_sweep`) with a
    :class:`ProgressBar` and writes every row as it finishes (:class:`SweepWriter`). SIGTERM
    stops the sweep like Ctrl-C (the running workers too); an interrupted sweep keeps its rows
    (``interrupted`` in the summary), writes its summary and then raises
    :class:`vfdrake.errors.RunInterrupted` (the command exits 130 / 143).

    Parameters
    ----------
    trials : int
        Number of trials (at least 1; the command checks its option).
    out : path
        Output folder: ``trials.csv``, ``summary.json``, ``summary.md``, ``metrics.json``,
        ``trials/<seed>/``.
    first_seed : int
        Seed of the first trial.
    workers : int, optional
        Worker processes (default: the number of CPUs).
    scenario_path : path, optional
        Base scenario to randomize (default: the default scenario).
    quick, calibrate : bool
        Quick trials (the drawing alone, pen held, two dots); the simulated calibration per trial.
    engine : {"local", "dask"}
    scheduler : str, optional
        Address of a dask scheduler (:func:`check_scheduler_address`).
    tls : dict, optional
        TLS files for a ``tls://`` scheduler (``security`` of :func:`run_sweep`).
    command_line : str, optional
        The command line, written to the summary.
    features : {"rendered", "projected"}, optional
        The cameras' ``image.features`` of every trial (None: the base scenario's); projected
        features need no rendering (the trials' ``rendering`` is False).

    Returns
    -------
    int
        0 when every trial ran and succeeded, else 1.
    """
    from ..scenario import load_scenario

    load_scenario(scenario_path)            # a bad base scenario fails here, naming the file and field
    if scheduler:
        check_scheduler_address(scheduler, tls)
    scenario_path = Path(scenario_path).resolve() if scenario_path else None
    requested = workers or os.cpu_count() or 1
    seeds = trial_seeds(first_seed, trials)
    workers = requested if scheduler else min(requested, len(seeds))  # no more processes than trials
    out = Path(out)
    specs = [make_spec(seed, out.resolve(), scenario_path, quick, calibrate, features=features) for seed in seeds]
    features = features or load_scenario(scenario_path).image.features
    info = {"engine": engine, "workers": workers, "workers_requested": requested, "first_seed": first_seed,
            "quick": quick,
            "calibrate": calibrate, "scenario": str(scenario_path or "default"), "command_line": command_line,
            "features": features, "rendering": features == "rendered"}
    if scheduler:
        info["scheduler"] = scheduler
    writer = SweepWriter(out, info=info)
    if writer.previous is not None:
        progress(f"sweep: the earlier trials.csv in {out} is kept as {writer.previous.name}")
    bar = ProgressBar(len(specs))
    fewer = f" (--workers {requested}: one per trial)" if workers < requested else ""
    progress(f"sweep: {len(specs)} trials (seeds {seeds[0]}-{seeds[-1]}) on {engine} with {workers} "
             f"worker(s){fewer}; writing {out}")
    started = time.perf_counter()
    successes = 0

    def on_row(row):
        nonlocal successes
        successes += bool(row.get("success"))
        writer.add(row)
        bar.update(len(writer.rows), successes, row)

    import signal

    def terminate(signum, frame):                # `kill` stops the sweep like Ctrl-C: workers too
        raise RunInterrupted("SIGTERM")
    previous = signal.signal(signal.SIGTERM, terminate)
    interrupted = None
    try:
        used = run_sweep(specs, on_row, engine=engine, workers=workers, scheduler=scheduler,
                         scratch_dir=out.resolve() / "dask-scratch", security=tls)
        writer.info["workers"] = used
    except KeyboardInterrupt as interrupt:
        interrupted = getattr(interrupt, "signal_name", "SIGINT")
        writer.info["interrupted"] = True
        writer.info["interrupted_by"] = interrupted
        progress(f"sweep: interrupted by {interrupted} after {len(writer.rows)} of {len(specs)} trials")
    except Exception as error:
        writer.info["error"] = f"{type(error).__name__}: {error}"
        raise
    finally:
        signal.signal(signal.SIGTERM, previous)
        writer.info["wall_seconds"] = time.perf_counter() - started
        summary = writer.close()
    rate = summary["success_rate"]
    progress(f"sweep: {summary['successes']}/{summary['trials']} succeeded"
             f"{f' ({100 * rate:.1f} %)' if rate is not None else ''}, largest true contact force "
             f"{summary['force_max_N_max']} N, {writer.info['wall_seconds']:.1f} s; wrote {out}")
    for failure in summary["failures"][:10]:
        progress(f"sweep: seed {failure['seed']} failed: {failure['error'][:200]} (rerun: {failure['rerun']})")
    if interrupted is not None:
        raise RunInterrupted(interrupted)
    return 0 if summary["successes"] == summary["trials"] == len(specs) else 1
