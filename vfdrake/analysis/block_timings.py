"""Per-block timings of the control loop and their comparisons, measured on the same input.

Used by ``vfdrake bench`` (:mod:`vfdrake.runs.bench`). Each ``time_*`` function runs the
numerical core of one thesis block, the function its Drake LeafSystem calls every sample, and
the comparison on the SAME input in the same call, and returns a :class:`BlockTiming`. Every
timing is the median of ``repeats`` wall-clock measurements (``time.perf_counter``) after one
untimed warm-up call.

* dot extraction (2.3): :func:`~vfdrake.vision.dots.extract_dots` (batched), 4 dots x 2 cameras in
  15 x 15 windows, vs full-frame OpenCV detection (threshold + ``cv2.connectedComponentsWithStats``
  of both frames), interleaved with the per-window reference
  :func:`~vfdrake.vision.dots.extract_dots_per_window` (:func:`interleaved_median_ms`);
* Kalman tracking (2.37-2.39): :func:`~vfdrake.vision.kalman.tracker_step`, 8 points, vs
  ``cv2.KalmanFilter`` (one block-diagonal filter, correct + predict, :func:`opencv_kalman_filter`);
* IBVS Jacobian and solve (2.18-2.25): :meth:`~vfdrake.control.ibvs.IbvsController.step` in 4-DOF
  mode, 8 points; no comparison;
* inverse kinematics (2.30): the closed form :meth:`~vfdrake.kinematics.ArmKinematics.ik` vs
  Drake's numerical ``InverseKinematics`` (arm-only plant, ``Solve`` only);
* plane RLS (2.50-2.51): one :class:`~vfdrake.systems.plane_estimator.PlaneEstimator` sample (PlaneRls from
  the state, a contact row, a look-ahead row) vs a batch weighted least-squares refit of all rows
  (``numpy.linalg.lstsq``);
* calibration (2.8, 3.1): :func:`~vfdrake.calibration.bundle.bundle_adjust` from the closed-form
  start, and closed form + joint, vs OpenCV's chain
  (:func:`~vfdrake.calibration.opencv_reference.opencv_reference_calibration`: calibrateCamera per
  camera, stereoCalibrate, calibrateRobotWorldHandEye);
* render: both ``RgbdSensor`` cameras of the station (:func:`time_render`); no comparison;
* windowed render (:func:`time_render_window`): the window a tracker of the gripper dots asks
  for, rendered as the station's cameras do, vs the full frames, in the same run;
* the real-time factors of the diagrams are measured by :func:`vfdrake.runs.bench.realtime_factor`
  (it runs them); :func:`block_table` and :func:`flat_metrics` report them with the timings.

The comparison functions also report how close the comparison's answer is to vfdrake's
(``checks``: the OpenCV Kalman prediction, the RLS and the batch estimate, Drake's IK and the
closed form), so a table row never compares two different computations by accident.

Plain numpy / scipy / OpenCV at import; the render timing and Drake's IK use Drake
(:func:`time_render` on the scene it is given, :func:`time_drake_ik`); nothing here builds the
station or a diagram.
"""
from __future__ import annotations

import dataclasses as dc
import math
import time

import cv2
import numpy as np

__all__ = [
    "BlockTiming", "median_ms", "interleaved_median_ms", "time_extraction", "time_tracking", "opencv_kalman_filter",
    "time_ibvs", "time_ik", "time_drake_ik", "plane_rls_samples", "time_rls", "time_calibration", "time_render",
    "time_render_window",
    "block_table", "flat_metrics",
]


@dc.dataclass
class BlockTiming:
    """One row of the bench table.

    Attributes
    ----------
    key : str
        Metrics prefix of the vfdrake timing (``<key>_ms_median``), e.g. ``"extraction_windowed"``.
    block : str
        Table label.
    median_ms : float
        Median wall time of vfdrake's block, ms.
    repeats : int
    what : str
        What was timed, and on which input.
    comparison_key, comparison, comparison_median_ms, comparison_repeats
        The comparison measured on the same input (None when the block has none).
    checks : dict
        Agreement of the two answers and other measured facts (flat metrics keys).
    """

    key: str
    block: str
    median_ms: float
    repeats: int
    what: str
    comparison_key: str | None = None
    comparison: str | None = None
    comparison_median_ms: float | None = None
    comparison_repeats: int | None = None
    checks: dict = dc.field(default_factory=dict)

    @property
    def ratio(self):
        """Comparison time over vfdrake time (> 1: vfdrake is faster); None without comparison."""
        if self.comparison_median_ms is None:
            return None
        return self.comparison_median_ms / self.median_ms


def median_ms(function, repeats, warmup=1):
    """Median wall time (ms) of ``function()`` over ``repeats`` calls after ``warmup`` untimed calls."""
    repeats = int(repeats)
    if repeats < 1:
        raise ValueError(f"repeats must be at least 1, got {repeats}")
    for _ in range(warmup):
        function()
    times = np.empty(repeats)
    clock = time.perf_counter
    for i in range(repeats):
        start = clock()
        function()
        times[i] = clock() - start
    return float(np.median(times) * 1e3)


def interleaved_median_ms(functions, repeats, warmup=1, block=50):
    """Median wall times (ms) of several functions measured in alternating blocks of calls.

    See :func:`vfdrake.vision.bench.interleaved_median_ms` (this is that function).
    """
    from ..vision.bench import interleaved_median_ms as interleaved
    return interleaved(functions, repeats, warmup=warmup, block=block)


# ----------------------------------------------------------------------------- vision

def time_extraction(grays, predicted_uv, repeats=1000, window=None, threshold=None, weighting=None):
    """Windowed dot extraction of one control sample vs full-frame OpenCV detection.

    Parameters
    ----------
    grays : sequence of numpy.ndarray, shape (H, W) uint8
        One frame per camera (the station's rendered, noisy images).
    predicted_uv : array_like, shape (n_cameras, N, 2)
        Window centres (the tracker's prediction), px.
    repeats : int

    Returns
    -------
    BlockTiming
        ``checks``: ``extraction_windowed_valid`` (dots found), ``extraction_fullframe_components``
        (connected components of the last frame, background included),
        ``extraction_per_window_ms_median`` (the per-window reference, timed in the same rounds)
        and ``extraction_batched_vs_per_window_max_px`` (largest centroid difference of the two
        paths; infinite if their validity or reasons differ).
    """
    from ..vision.dots import (DEFAULT_THRESHOLD, DEFAULT_WEIGHTING, DEFAULT_WINDOW, extract_dots,
                               extract_dots_per_window)
    from ..vision.bench import batched_vs_per_window_max_px
    window = DEFAULT_WINDOW if window is None else window
    threshold = DEFAULT_THRESHOLD if threshold is None else threshold
    weighting = DEFAULT_WEIGHTING if weighting is None else weighting
    predicted_uv = np.asarray(predicted_uv, dtype=float)
    if len(grays) != predicted_uv.shape[0]:
        raise ValueError(f"{len(grays)} frames but predictions for {predicted_uv.shape[0]} cameras")

    def windowed(extract=extract_dots):
        return [extract(g, p, window, threshold, weighting, border_retry_window=2 * window + 1)
                for g, p in zip(grays, predicted_uv)]

    def per_window():
        return windowed(extract_dots_per_window)

    def fullframe():
        return [cv2.connectedComponentsWithStats((g < threshold).view(np.uint8), connectivity=4)
                for g in grays]

    n_points = predicted_uv.shape[0] * predicted_uv.shape[1]
    h, w = grays[0].shape
    batched_ms, per_window_ms, fullframe_ms = interleaved_median_ms((windowed, per_window, fullframe), repeats)
    timing = BlockTiming(
        "extraction_windowed", "dot extraction (2.3)", batched_ms, repeats,
        f"extract_dots, windows batched: {n_points} dots in {window}x{window} windows, {len(grays)} frames {w}x{h}; "
        f"the per-window loop {per_window_ms:.3g} ms in the same rounds",
        "extraction_fullframe_opencv", "full-frame OpenCV: threshold + connectedComponentsWithStats",
        fullframe_ms, repeats)
    batched, reference = windowed(), per_window()
    difference = batched_vs_per_window_max_px(zip(batched, reference))
    timing.checks["extraction_windowed_valid"] = int(sum(int(r.valid.sum()) for r in batched))
    timing.checks["extraction_windowed_dots"] = int(n_points)
    timing.checks["extraction_fullframe_components"] = int(fullframe()[-1][0])
    timing.checks["extraction_per_window_ms_median"] = per_window_ms
    timing.checks["extraction_batched_vs_per_window_max_px"] = difference
    return timing


def opencv_kalman_filter(x, cov, params):
    """``cv2.KalmanFilter`` equivalent to :func:`~vfdrake.vision.kalman.tracker_step` for P points.

    One filter with the 4P states (point, coordinate, position/velocity) stacked, block-diagonal
    transition ``A``, control ``B`` (one input per coordinate), measurement of the positions,
    process noise ``R1`` and measurement noise ``R2`` (thesis eqs. 2.34-2.36; ``R12`` must be 0,
    as in the thesis). OpenCV's ``correct(y(k))`` then ``predict(u(k))`` gives the thesis's
    predictor-form ``xhat(k+1 | k)`` (eqs. 2.37-2.39) without the innovation gate.

    Parameters
    ----------
    x : array_like, shape (P, 2, 2)
        xhat(k | k-1), px and px/s.
    cov : array_like, shape (P, 2, 2, 2)
    params : KalmanParameters

    Returns
    -------
    (cv2.KalmanFilter, statePre (4P, 1), errorCovPre (4P, 4P))
        The filter and its initial arrays (reassign them before each timed step).
    """
    from ..vision.kalman import transition_matrices
    if np.any(np.asarray(params.R12, dtype=float) != 0.0):
        raise ValueError("opencv_kalman_filter: cv2.KalmanFilter has no cross covariance R12; it must be 0")
    x = np.asarray(x, dtype=float)
    cov = np.asarray(cov, dtype=float)
    m = 2 * x.shape[0]                                   # coordinates
    A, B = transition_matrices(params.period, params.robot_time_constant, params.discretization)
    eye = np.eye(m)
    kf = cv2.KalmanFilter(2 * m, m, m, cv2.CV_64F)
    kf.transitionMatrix = np.kron(eye, A)
    kf.controlMatrix = np.kron(eye, B.reshape(2, 1))
    kf.measurementMatrix = np.kron(eye, np.array([[1.0, 0.0]]))
    kf.processNoiseCov = np.kron(eye, np.asarray(params.R1, dtype=float))
    kf.measurementNoiseCov = float(params.R2) * eye
    state = x.reshape(2 * m, 1).copy()
    covariance = np.zeros((2 * m, 2 * m))
    for i, block in enumerate(cov.reshape(m, 2, 2)):
        covariance[2 * i:2 * i + 2, 2 * i:2 * i + 2] = block
    return kf, state, covariance


def time_tracking(measured_uv, valid, params, repeats=1000, prediction_offset_px=1.0, image_velocity=None):
    """One Kalman tracker step for P points (thesis 2.37-2.39) vs ``cv2.KalmanFilter``.

    Both start every repetition from the same prediction (``measured_uv`` + ``prediction_offset_px``,
    the initial covariance of ``params``) and take the same measurement and image-velocity command.

    Parameters
    ----------
    measured_uv : array_like, shape (P, 2)
        Measured points y(k), px (e.g. the extraction's output).
    valid : array_like of bool, shape (P,)
    params : KalmanParameters
    image_velocity : array_like, shape (P, 2), optional
        u(k), px/s (default 20 px/s in u).

    Returns
    -------
    BlockTiming
        ``checks``: ``tracking_opencv_max_difference_px`` (largest difference of the two
        predictions xhat(k+1 | k)).
    """
    from ..vision.kalman import initial_state, tracker_step
    y = np.asarray(measured_uv, dtype=float).reshape(-1, 2)
    count = y.shape[0]
    valid = np.asarray(valid, dtype=bool).reshape(count)
    if not valid.all():
        raise ValueError(f"time_tracking needs every point measured (valid: {valid.tolist()}): the "
                         f"OpenCV filter has no per-point miss handling")
    u = np.tile([20.0, 0.0], (count, 1)) if image_velocity is None else np.asarray(image_velocity, float)
    x0, cov0 = initial_state(y + prediction_offset_px, params)
    misses, status = np.zeros(count, int), np.zeros(count, int)

    def vfdrake_step():
        return tracker_step(x0, cov0, misses, status, y, valid, u, params)

    kf, state0, covariance0 = opencv_kalman_filter(x0, cov0, params)
    y_column = y.reshape(-1, 1)
    u_column = u.reshape(-1, 1)

    def opencv_step():
        kf.statePre = state0.copy()
        kf.errorCovPre = covariance0.copy()
        kf.correct(y_column)
        return kf.predict(u_column)

    timing = BlockTiming(
        "tracking_kalman", "Kalman tracking (2.37-2.39)", median_ms(vfdrake_step, repeats), repeats,
        f"tracker_step: {count} points (u, v), gate and miss handling", "tracking_opencv_kalman",
        "cv2.KalmanFilter correct + predict (one block-diagonal filter)", median_ms(opencv_step, repeats),
        repeats)
    ours = vfdrake_step().x.reshape(-1)
    theirs = opencv_step().reshape(-1)
    timing.checks["tracking_opencv_max_difference_px"] = float(np.abs(ours - theirs).max())
    timing.checks["tracking_points"] = int(count)
    return timing


# ----------------------------------------------------------------------------- control, kinematics

def time_ibvs(controller, y, y_r, depths, p_BR, valid, repeats=1000):
    """One IBVS sample: stacked stereo Jacobian, damped pseudo-inverse, screw (eqs. 2.18-2.25).

    Parameters
    ----------
    controller : IbvsController
    y, y_r : array_like, shape (2, N, 2)
        Measured and reference features per camera, px.
    depths : array_like, shape (2, N)
        Feature depths per camera, m.
    p_BR : array_like, shape (3,)
        Reference point of the screw (the tool origin), m.
    valid : array_like of bool, shape (2, N)

    Returns
    -------
    BlockTiming
        ``checks``: ``ibvs_status``, ``ibvs_condition_number``.
    """
    y, y_r = np.asarray(y, float), np.asarray(y_r, float)

    def step():
        return controller.step(y[0], y[1], y_r[0], y_r[1], depths[0], depths[1], p_BR=p_BR,
                               valid_cam1=valid[0], valid_cam2=valid[1])

    timing = BlockTiming("ibvs_jacobian_solve", "IBVS Jacobian + solve (2.18-2.25)", median_ms(step, repeats),
                         repeats, f"IbvsController.step, mode {controller.mode}, {y.shape[0] * y.shape[1]} points")
    result = step()
    timing.checks["ibvs_status"] = result.status
    timing.checks["ibvs_condition_number"] = float(result.condition_number)
    return timing


def time_ik(kinematics, X_BT, q_reference, repeats=1000):
    """Closed-form IK (thesis 2.30), the branch nearest ``q_reference``; returns (BlockTiming, q)."""
    q = kinematics.ik(X_BT, q_reference)
    timing = BlockTiming("ik", "inverse kinematics (2.30)", median_ms(lambda: kinematics.ik(X_BT, q_reference),
                                                                          repeats),
                         repeats, "ArmKinematics.ik: closed form, nearest branch within limits")
    timing.checks["ik_fk_error_m"] = float(np.linalg.norm(kinematics.fk_tool(q)[:3, 3] - X_BT[:3, 3]))
    return timing, q


def time_drake_ik(timing, model_path, X_FT, X_BT, q_reference, q_closed_form, repeats=50):
    """Add Drake's numerical ``InverseKinematics`` on the same target as the comparison of ``timing``.

    An arm-only ``MultibodyPlant`` from ``model_path`` (base welded to the world, which is the
    kinematics' base frame B); three points of the tool frame ``X_FT`` (in the flange) at their
    target positions (exact constraints: the full pose), initial guess ``q_reference``. The
    program is built once; each repetition is one ``Solve``.

    Returns
    -------
    BlockTiming
        ``timing`` with the comparison and ``checks``: ``ik_drake_solver``, ``ik_drake_success``,
        ``ik_drake_vs_closed_form_max_rad``.
    """
    from pydrake.multibody.inverse_kinematics import InverseKinematics
    from pydrake.multibody.parsing import Parser
    from pydrake.multibody.plant import MultibodyPlant
    from pydrake.solvers import Solve

    plant = MultibodyPlant(0.0)
    Parser(plant).AddModels(str(model_path))
    plant.WeldFrames(plant.world_frame(), plant.GetFrameByName("base_link"))
    plant.Finalize()
    context = plant.CreateDefaultContext()
    flange = plant.GetFrameByName("flange")
    X_FT, X_BT = np.asarray(X_FT, float), np.asarray(X_BT, float)
    ik = InverseKinematics(plant, context)
    # The pose as three exact point constraints (the tool origin and 0.1 m along its x and y axes):
    # AddOrientationConstraint with a zero angle bound has a zero gradient at the solution and
    # SNOPT stops ~1 mm / 1 mrad away; the points converge to 1e-9.
    for p_T in ([0.0, 0.0, 0.0], [0.1, 0.0, 0.0], [0.0, 0.1, 0.0]):
        p_F = X_FT[:3, :3] @ np.asarray(p_T) + X_FT[:3, 3]
        p_B = X_BT[:3, :3] @ np.asarray(p_T) + X_BT[:3, 3]
        ik.AddPositionConstraint(flange, p_F, plant.world_frame(), p_B, p_B)
    program = ik.prog()
    program.SetInitialGuess(ik.q(), np.asarray(q_reference, float))
    result = Solve(program)
    timing.comparison_key = "ik_drake_numerical"
    timing.comparison = f"Drake InverseKinematics + Solve ({result.get_solver_id().name()})"
    timing.comparison_median_ms = median_ms(lambda: Solve(program), repeats)
    timing.comparison_repeats = int(repeats)
    timing.checks["ik_drake_solver"] = result.get_solver_id().name()
    timing.checks["ik_drake_success"] = bool(result.is_success())
    q_drake = result.GetSolution(ik.q())
    timing.checks["ik_drake_vs_closed_form_max_rad"] = float(np.abs(q_drake - np.asarray(q_closed_form)).max())
    return timing


# ----------------------------------------------------------------------------- plane RLS

def plane_rls_samples(count, rng, plane=(0.05, -0.03, 0.80), contact_std_m=5e-4, k_z=1000.0, force_N=2.0):
    """Drawing samples on the plane Z = p1 X + p2 Y + p4: kinematic tip, force, look-ahead velocity.

    The tip moves along a closed square path (+-0.1 m) pressing with ``force_N`` through a spring
    ``k_z`` (the kinematic tip lies ``force_N / k_z`` below the surface) with ``contact_std_m``
    noise in height; the look-ahead velocity points along the plane to the next corner, with a
    1 % direction noise.

    Returns
    -------
    list of (p_tip (3,), force, velocity (3,))
    """
    p1, p2, p4 = plane
    corners = np.array([[-0.1, -0.1], [0.1, -0.1], [0.1, 0.1], [-0.1, 0.1], [-0.1, -0.1]])
    s = np.linspace(0.0, 4.0, count, endpoint=False)
    leg = np.minimum(s.astype(int), 3)
    frac = (s - leg)[:, None]
    xy = corners[leg] * (1 - frac) + corners[leg + 1] * frac
    z = p1 * xy[:, 0] + p2 * xy[:, 1] + p4 - force_N / k_z + rng.normal(0.0, contact_std_m, count)
    direction = corners[leg + 1] - corners[leg]
    v = np.column_stack([direction, p1 * direction[:, 0] + p2 * direction[:, 1]])
    v = v / np.linalg.norm(v, axis=1, keepdims=True) * 0.02 + rng.normal(0.0, 2e-4, v.shape)
    return [(np.array([x, y, zz]), force_N, vel) for (x, y), zz, vel in zip(xy, z, v)]


def time_rls(samples, k_z=1000.0, p_hat0=(0.0, 0.0, 0.8), P0=(4e-3, 4e-3, 4e-4), contact_std_m=5e-4,
             lookahead_std=0.02, batch_repeats=200):
    """Plane RLS per sample (eqs. 2.50-2.51) vs a batch weighted least-squares refit of all rows.

    The RLS sample is what :class:`~vfdrake.systems.plane_estimator.PlaneEstimator` computes each control
    sample: a :class:`~vfdrake.control.plane_rls.PlaneRls` from the stored (p_hat, P), one contact
    row (eq. 2.50) and one look-ahead row (eq. 2.51). Each of the ``len(samples)`` consecutive
    samples is timed once (the repeat count). The batch comparison solves the same rows (prior
    rows for ``p_hat0``, ``P0`` plus both rows of every sample) in one ``numpy.linalg.lstsq``:
    the cost of re-estimating from the whole history at the last sample.

    Returns
    -------
    BlockTiming
        ``checks``: ``rls_batch_rows``, ``rls_vs_batch_max_difference`` (largest difference of
        (p1, p2, p4), the RLS after all samples against the batch solution).
    """
    from ..control.plane_rls import PlaneRls, contact_point_height
    options = dict(contact_std_m=contact_std_m, lookahead_std=lookahead_std, keep_history=False,
                   max_covariance_trace=float(np.sum(P0)), min_lookahead_speed=1e-4)
    theta, P = np.asarray(p_hat0, float), np.diag(P0)
    times = np.empty(len(samples))
    clock = time.perf_counter
    for i, (p_tip, force, velocity) in enumerate(samples):
        start = clock()
        rls = PlaneRls(p_hat0=theta, P0=P, **options)
        rls.add_contact(p_tip, force, k_z, press_direction_z=-1.0)
        rls.add_lookahead(velocity)
        theta, P = rls.theta, rls.P
        times[i] = clock() - start
    rows, targets = [np.diag(1.0 / np.sqrt(P0))], [np.asarray(p_hat0, float) / np.sqrt(P0)]
    for p_tip, force, velocity in samples:
        z = contact_point_height(p_tip[2], force, k_z, -1.0)
        rows.append(np.array([[p_tip[0], p_tip[1], 1.0]]) / contact_std_m)
        targets.append(np.array([z / contact_std_m]))
        v = np.asarray(velocity, float) / np.linalg.norm(velocity)
        rows.append(np.array([[v[0], v[1], 0.0]]) / lookahead_std)
        targets.append(np.array([v[2] / lookahead_std]))
    A, b = np.vstack(rows), np.concatenate(targets)

    def batch():
        return np.linalg.lstsq(A, b, rcond=None)[0]

    timing = BlockTiming(
        "rls_update", "plane RLS update (2.50-2.51)", float(np.median(times) * 1e3), len(samples),
        "PlaneEstimator sample: PlaneRls from state + contact row + look-ahead row",
        "rls_batch_lstsq", f"batch weighted least squares of all {A.shape[0]} rows (numpy lstsq)",
        median_ms(batch, batch_repeats), batch_repeats)
    timing.checks["rls_batch_rows"] = int(A.shape[0])
    timing.checks["rls_vs_batch_max_difference"] = float(np.abs(batch() - theta).max())
    return timing


# ----------------------------------------------------------------------------- calibration

def time_calibration(observations, repeats=10):
    """Joint least squares (eq. 2.8) and the whole chain vs OpenCV's chain, on the same corners.

    Returns
    -------
    list of BlockTiming
        ``calibration_joint`` (:func:`~vfdrake.calibration.bundle.bundle_adjust` from the
        closed-form start) and ``calibration_pipeline`` (closed-form start + joint), both against
        ``calibration_opencv`` (:func:`~vfdrake.calibration.opencv_reference.opencv_reference_calibration`,
        per-camera calibrateCamera, stereoCalibrate, calibrateRobotWorldHandEye), timed once.
        ``checks``: ``calibration_joint_rms_px``, ``calibration_opencv_stereo_rms_px``.
    """
    from ..calibration.bundle import bundle_adjust
    from ..calibration.opencv_reference import opencv_reference_calibration
    from ..calibration.pipeline import initial_estimate

    start, _ = initial_estimate(observations)
    joint_ms = median_ms(lambda: bundle_adjust(observations, start), repeats)
    pipeline_ms = median_ms(lambda: bundle_adjust(observations, initial_estimate(observations)[0]), repeats)
    opencv_ms = median_ms(lambda: opencv_reference_calibration(observations, distortion="none"), repeats)
    views = f"{observations.num_views} views x {observations.num_cameras} cameras x " \
            f"{len(observations.object_points)} corners"
    opencv = "OpenCV chain: calibrateCamera x 2, stereoCalibrate, calibrateRobotWorldHandEye"
    joint = BlockTiming("calibration_joint", "calibration: joint least squares (2.8)", joint_ms, repeats,
                        f"bundle_adjust from the closed-form start, {views}", "calibration_opencv", opencv,
                        opencv_ms, repeats)
    pipeline = BlockTiming("calibration_pipeline", "calibration: closed form + joint (3.1)", pipeline_ms, repeats,
                           f"initial_estimate + bundle_adjust, {views}", "calibration_opencv", opencv,
                           opencv_ms, repeats)
    result = bundle_adjust(observations, start)
    _, details = opencv_reference_calibration(observations, distortion="none")
    joint.checks["calibration_joint_rms_px"] = float(result.rms_px)
    joint.checks["calibration_opencv_stereo_rms_px"] = float(np.max(details["stereo_rms_px"]))
    return [joint, pipeline]


# ----------------------------------------------------------------------------- Drake: render

def time_render(scene, q, repeats=30, step_rad=1e-4):
    """Render both RgbdSensor cameras of the station once (colour image output evaluation).

    Each repetition moves joint 1 by +-``step_rad`` (which invalidates the cached images; the
    time includes the pose update of the scene graph) and evaluates every camera's colour port.

    Parameters
    ----------
    scene : vfdrake.runs.vision_bench.RenderedScene
    q : array_like, shape (6,)
        Arm configuration, rad.
    """
    q = np.asarray(q, dtype=float)
    ports = [scene.station.diagram.GetOutputPort(f"truth_camera{c + 1}_color") for c in range(scene.num_cameras)]
    state = {"k": 0}

    def render():
        state["k"] += 1
        scene.set_arm(q + np.array([step_rad * (state["k"] % 2), 0, 0, 0, 0, 0]))
        return [port.Eval(scene.context) for port in ports]

    image = render()[0]
    timing = BlockTiming("render", "render, both cameras (RgbdSensor, VTK)", median_ms(render, repeats), repeats,
                         f"{scene.num_cameras} x RgbdSensor colour {image.width()}x{image.height()}")
    scene.set_arm(q)
    return timing


def time_render_window(scene, q, uv, repeats=30, step_rad=1e-4, half_px=16.0, full=None):
    """Windowed rendering against full frames, both cameras, in the same run and scene.

    Each repetition moves joint 1 by +-``step_rad`` (so the time includes the scene graph's pose
    update, as in :func:`time_render`) and renders every camera once: the window a tracker of the
    features ``uv`` would request (:func:`vfdrake.vision.render_window.tracking_window` with the
    border retry's half window, 1 px of prediction noise), rendered as the station's
    ``CameraCapture`` does (its render region through the lens table, the edge pad, the
    principal point), against the RgbdSensor's full frame.

    Parameters
    ----------
    scene : vfdrake.runs.vision_bench.RenderedScene
        Built from a scenario with ``image.windowed_rendering`` on.
    q : array_like, shape (6,)
        Arm configuration, rad.
    uv : array_like, shape (C, n, 2)
        The tracked features in each camera's raw image, px.
    full : BlockTiming, optional
        The full frames' :func:`time_render` of the same run (timed here when not given).

    Returns
    -------
    BlockTiming
        ``render_window`` against ``render_full``; ``checks``: the window and render-region
        sizes (``render_window_pixels_camera<k>``, ``render_window_region_pixels_camera<k>``).
    """
    from ..vision.render_window import tracking_window

    q = np.asarray(q, dtype=float)
    captures = scene.station.captures
    if not captures or not all(capture.renders_windows for capture in captures):
        raise ValueError("time_render_window: the scene's cameras do not render windows "
                         "(scenario.image.windowed_rendering is off)")
    contexts = [capture.GetMyContextFromRoot(scene.context) for capture in captures]
    boxes, checks = [], {}
    for k, (capture, points) in enumerate(zip(captures, np.asarray(uv, float)), start=1):
        window = tracking_window(points, capture.image_size, half_px, sigma_px=1.0)
        output_box, render_box = capture.window_boxes(window)
        boxes.append(render_box)
        checks[f"render_window_pixels_camera{k}"] = (output_box[2] - output_box[0]) * (output_box[3] - output_box[1])
        checks[f"render_window_region_pixels_camera{k}"] = \
            (render_box[2] - render_box[0]) * (render_box[3] - render_box[1])
    full = time_render(scene, q, repeats, step_rad) if full is None else full
    state = {"k": 0}

    def windows():
        state["k"] += 1
        scene.set_arm(q + np.array([step_rad * (state["k"] % 2), 0, 0, 0, 0, 0]))
        return [capture.render_window_image(context, box) for capture, context, box in zip(captures, contexts, boxes)]

    window_ms = median_ms(windows, repeats)
    sizes = ", ".join(f"{b[2] - b[0]}x{b[3] - b[1]}" for b in boxes)
    timing = BlockTiming("render_window", "render: windows around the tracked dots, both cameras", window_ms,
                         repeats, f"{len(boxes)} x window render ({sizes} px, QueryObject.RenderColorImage)",
                         "render_full", full.what, full.median_ms, full.repeats)
    timing.checks.update(checks)
    scene.set_arm(q)
    return timing


# ----------------------------------------------------------------------------- outputs

def _fmt_ms(value):
    if value is None or not math.isfinite(value):
        return "-"
    return f"{value:.3g} ms" if value < 100 else f"{value:.0f} ms"


def block_table(timings, realtime=None, errors=None):
    """The Markdown table ``block | vfdrake | comparison | ratio`` (ratio = comparison / vfdrake time).

    Parameters
    ----------
    timings : list of BlockTiming
    realtime : dict, optional
        {diagram: :func:`vfdrake.runs.bench.realtime_factor` output}; the plant + servo alone is each
        diagram's comparison (ratio = diagram real-time factor / plant + servo real-time factor, i.e. its
        cost ratio).
    errors : dict, optional
        {block label: error text} of blocks that failed.
    """
    lines = ["| block | vfdrake | comparison | ratio |", "|---|---|---|---|"]
    for t in timings:
        ours = f"{_fmt_ms(t.median_ms)} (median of {t.repeats}; {t.what})"
        if t.comparison_median_ms is None:
            theirs, ratio = "-", "-"
        else:
            theirs = f"{_fmt_ms(t.comparison_median_ms)} (median of {t.comparison_repeats}; {t.comparison})"
            ratio = f"{t.ratio:.3g}"
        lines.append(f"| {t.block} | {ours} | {theirs} | {ratio} |")
    realtime = realtime or {}
    base = realtime.get("plant_servo")
    for key, r in realtime.items():
        ours = f"{r['realtime_factor']:.3g}x real time ({r['window']}, {r['wall_seconds']:.1f} s wall)"
        if key == "plant_servo" or base is None:
            theirs, ratio = "-", "-"
        else:
            theirs = f"{base['realtime_factor']:.3g}x (plant + servo alone)"
            ratio = f"{r['realtime_factor'] / base['realtime_factor']:.3g}"
        lines.append(f"| real-time factor: {r['label']} | {ours} | {theirs} | {ratio} |")
    for label, message in (errors or {}).items():
        lines.append(f"| {label} | FAILED: {message} | - | - |")
    return "\n".join(lines) + "\n"


def flat_metrics(timings, realtime=None):
    """Flat ``metrics.json`` keys: ``<key>_ms_median``, ``<key>_repeats``, the comparison's keys,
    ``<key>_ratio``, the checks, and ``realtime_factor_<diagram>`` (+ ``_sim_seconds``, ``_wall_seconds``)."""
    out = {}
    for t in timings:
        out[f"{t.key}_ms_median"] = t.median_ms
        out[f"{t.key}_repeats"] = t.repeats
        if t.comparison_key is not None:
            out[f"{t.comparison_key}_ms_median"] = t.comparison_median_ms
            out[f"{t.comparison_key}_repeats"] = t.comparison_repeats
            out[f"{t.key}_vs_{t.comparison_key}_ratio"] = t.ratio
        out.update(t.checks)
    for key, r in (realtime or {}).items():
        out[f"realtime_factor_{key}"] = r["realtime_factor"]
        out[f"realtime_factor_{key}_sim_seconds"] = r["sim_seconds"]
        out[f"realtime_factor_{key}_wall_seconds"] = r["wall_seconds"]
    return out
