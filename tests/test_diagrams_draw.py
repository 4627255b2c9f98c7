"""The drawing diagram in closed loop (slow): the default drawing, a board shift, and the faults.

Each test runs ``vfdrake.runs.task.run_draw``: one ``Simulator.AdvanceTo`` of the drawing diagram
from its default context (the pen held at the ready pose).
"""
import dataclasses as dc

import numpy as np
import pytest

from vfdrake.analysis.task_metrics import truth_pose_at
from vfdrake.runs.task import run_draw
from vfdrake.scenario import load_scenario
from vfdrake.systems.draw_supervisor import DRAW_PHASES


def ideal_calibration(scenario):
    from vfdrake.runs.calibration import calibration_from_station
    from vfdrake.station import build_station
    return calibration_from_station(build_station(scenario, cameras=False))


@pytest.mark.slow
def test_drawing_the_default_dots_at_2_N():
    s = load_scenario()
    run = run_draw(s, ideal_calibration(s), sim_seconds=60.0)
    metrics = run.metrics
    assert metrics["draw_phase"] == "done", metrics["draw_log"]
    assert metrics["dots_detected"] == 4
    # Thesis conditions (default.yaml: the F/T read at the control instant, 0.4 N of noise): 0.104 N.
    assert metrics["force_rms_error_N"] < 0.13, metrics
    assert metrics["contact_lost_s"] == 0.0, metrics
    assert metrics["dot_error_max_mm"] < 2.0, metrics
    assert metrics["line_deviation_max_mm"] < 2.5, metrics
    assert metrics["plane_slope_error_deg"] < 0.2, metrics
    # The planned segments' look-ahead rows see the slope across the first segment before any
    # contact row does: without them the plane error while drawing is about 1.5 deg (the tilt
    # across segment 1 until segment 2 starts), with them about 0.15 deg.
    assert metrics["plane_slope_error_rms_deg"] < 0.5, metrics["plane_slope_error_rms_deg"]


@pytest.mark.slow
def test_a_board_shift_past_the_force_limit_stops_and_retracts():
    s = load_scenario()
    s = dc.replace(s, faults=dc.replace(s.faults, board_shift_m=0.045, board_shift_time_s=12.0))
    run = run_draw(s, ideal_calibration(s), sim_seconds=20.0)
    assert run.metrics["draw_phase"] == "safety_stop", run.metrics["draw_log"]
    stop = [entry for entry in run.built.supervisor.messages(run.context) if entry[1] == "safety_stop"]
    assert stop and "limit" in stop[0][2] and stop[0][0] >= 12.0, stop
    t, F = true_normal_force(run)
    assert F[(t > 12.0) & (t < stop[0][0] + 0.3)].max() > 15.0, "the shift drove the force past the limit"
    assert np.all(F[t > stop[0][0] + 1.4] < 0.05), "retracted: the pen has left the board"


def short_drawing_scenario(**faults):
    """The default scenario with two dots 5 cm apart (about 12 s of simulation) and the given faults."""
    from vfdrake.scenario import BoardDot
    s = load_scenario()
    s = dc.replace(s, whiteboard=dc.replace(s.whiteboard, dots=[BoardDot(-0.09, 0.06), BoardDot(-0.04, 0.06)]))
    return dc.replace(s, faults=dc.replace(s.faults, **faults))


def true_normal_force(run):
    log = run.built.loggers["truth_force_W"].FindLog(run.context)
    return log.sample_times(), log.data().T @ run.built.station.X_WBoard[:3, 2]


def drawing_window(run):
    log = run.built.loggers["phase"].FindLog(run.context)
    t = log.sample_times()[log.data()[0] == DRAW_PHASES.index("draw")]
    return t[0], t[-1]


@pytest.mark.slow
def test_dropped_frames_a_delayed_camera_and_force_spikes_carry_on():
    """Carry on: 20 % dropped frames in both cameras (the Kalman coasts), camera 2 two frame
    periods late, and 10 N x 30 ms F/T spikes twice a second along the pen axis (the sensor is
    read at the control instant: a read inside a spike sees it whole, for one sample; the force
    law has no outlier rejection, so each one it sees pulls the pen back by ~1 mm)."""
    s = short_drawing_scenario(frame_drop_probability=[0.2, 0.2], camera_delay_s=2 / 30, ft_spike_rate_per_s=2.0,
                               ft_spike_magnitude_N=10.0, ft_spike_duration_s=0.03, ft_fault_axis_S=[1.0, 0.0, 0.0])
    run = run_draw(s, ideal_calibration(s), sim_seconds=16.0)
    metrics, draw, context = run.metrics, run.built, run.context
    assert metrics["draw_phase"] == "done", metrics["draw_log"]
    t0, t1 = drawing_window(run)
    valid = draw.loggers["valid"].FindLog(context)
    during = (valid.sample_times() > t0) & (valid.sample_times() < t1)
    missed = 1.0 - valid.data()[:, during].mean(axis=1)
    # The 30 Hz cameras are read at 15 Hz: a read misses only when both frames since the last read
    # were dropped (0.2^2 = 4 %; else it gets the one before the dropped frame, 33 ms older).
    assert np.all((missed > 0.0) & (missed < 0.15)), f"the drops happened ({missed}) and only they were missed"
    force = draw.loggers["force"].FindLog(context)
    t, F = true_normal_force(run)
    F_true_at = np.interp(force.sample_times(), t, F)
    measured_excess = force.data()[0] - F_true_at
    spikes = (force.sample_times() > t0) & (force.sample_times() < t1) & (np.abs(measured_excess) > 1.0)
    assert spikes.sum() >= 1, "the spikes reached the force loop"
    # Measured: 0.55 N RMS (without faults 0.11 N), no contact loss, true force at most 3.4 N.
    assert metrics["force_rms_error_N"] < 0.65 and metrics["contact_lost_s"] == 0.0, metrics
    assert metrics["force_max_N"] < 4.0, metrics
    assert metrics["dot_error_max_mm"] < 2.0 and metrics["line_deviation_max_mm"] < 2.0, metrics


@pytest.mark.slow
def test_a_blinded_camera_and_a_drifting_force_sensor_degrade_without_acting_on_garbage():
    """Degrade: camera 2 saturated white for 1 s while drawing (camera 1 alone keeps the
    plane-constrained servo going; camera 2's track is not re-acquired), and a 0.5 N/s F/T drift
    along the pen axis from then on (the true force grows by drift x time; stays below the limit).
    The drawing's first contact is at 8.8 s in the default scenario (a 5 s guarded approach)."""
    drift, t_drift = 0.5, 8.9
    s = short_drawing_scenario(blinded_camera="camera2", blind_start_s=t_drift, blind_duration_s=1.0,
                               ft_drift_N_per_s=drift, ft_drift_start_s=t_drift, ft_fault_axis_S=[1.0, 0.0, 0.0])
    run = run_draw(s, ideal_calibration(s), sim_seconds=16.0)
    metrics, draw, context = run.metrics, run.built, run.context
    assert metrics["draw_phase"] == "done", metrics["draw_log"]
    t0, t1 = drawing_window(run)
    assert t0 < t_drift and t1 > t_drift + 1.5, f"the blinding fell inside the drawing ({t0:.2f}-{t1:.2f} s)"
    valid = draw.loggers["valid"].FindLog(context)
    tv, v = valid.sample_times(), valid.data()
    # (the logger samples the tracker before its update at the same time: one sample later)
    blind = (tv > t_drift + 1 / 15 + 1e-3) & (tv < t_drift + 1.0)
    assert np.all(v[1, blind] == 0.0), "no feature is measured in a saturated image"
    assert np.all(v[0, (tv > t0) & (tv < t1)] == 1.0), "camera 1 keeps tracking"
    assert np.all(v[1, (tv > t_drift + 1.2) & (tv < t1)] == 0.0), \
        "camera 2's lost track is not re-acquired: camera 1 alone"
    t, F = true_normal_force(run)
    for a in (t_drift + 0.5, t_drift + 1.5, t1 - 0.5):
        window = (t >= a) & (t < a + 0.4)
        expected = 2.0 + drift * (a + 0.2 - t_drift)
        assert F[window].mean() == pytest.approx(expected, abs=0.35), \
            f"true force at {a:.1f} s: F_r + drift x time since the drift began"
    assert metrics["force_max_N"] < 15.0 and metrics["contact_lost_s"] == 0.0, metrics
    assert metrics["dot_error_max_mm"] < 2.0 and metrics["line_deviation_max_mm"] < 5.0, metrics


@pytest.mark.slow
def test_a_pen_slipping_in_the_gripper_while_drawing_carries_on():
    """Carry on: a 52 N x 20 ms pull on the pen slips it ~2 mm toward its tip in the gripper;
    the force loop re-finds 2 N and the camera, tracking the pen's own marker, still ends on the dot."""
    s = short_drawing_scenario(pen_slip_force_N=52.0, pen_slip_time_s=9.9, pen_slip_duration_s=0.02)
    run = run_draw(s, ideal_calibration(s), sim_seconds=16.0)
    metrics, draw, context = run.metrics, run.built, run.context
    assert metrics["draw_phase"] == "done", metrics["draw_log"]

    def pen_in_gripper(time):
        poses = truth_pose_at(draw.truth_poses, draw.loggers["truth_poses"].FindLog(context), time)
        return np.linalg.inv(poses["gripper_base"]) @ poses["pen_body"]

    before, after = pen_in_gripper(9.8), pen_in_gripper(10.9)
    slip = (after[:3, 3] - before[:3, 3]) @ before[:3, 0]
    assert 0.001 < slip < 0.01, f"the pen slipped {slip * 1000:.2f} mm along its axis (measured: 2.2 mm)"
    t, F = true_normal_force(run)
    _, t1 = drawing_window(run)
    settled = (t > 10.9) & (t < t1)
    assert abs(F[settled].mean() - 2.0) < 0.3, f"2 N re-found after the slip: {F[settled].mean():.2f} N"
    assert metrics["force_max_N"] < 15.0 and metrics["contact_lost_s"] == 0.0, metrics
    assert metrics["dot_error_max_mm"] < 2.0, metrics


def test_the_camera_views_log_every_delivered_frame_and_the_video_has_one_frame_per_camera_frame(tmp_path):
    """A short drawing run: the CameraViewLogger holds a sample per frame camera 1 delivered (the
    station renders the frames the 15 Hz controller may read: every other frame of the 30 Hz
    cameras, and with the 2 ms capture jitter sometimes its neighbour too), each camera's rendered
    crop, a full frame at least once a second; the video has as many frames as camera 1
    delivered, at their mean rate."""
    import cv2

    from vfdrake.analysis.task_views import write_camera_views
    s = short_drawing_scenario()
    calibration = ideal_calibration(s)
    run = run_draw(s, calibration, sim_seconds=2.1)
    logger = run.built.camera_views
    samples = logger.samples(run.context)
    frames = logger.frames(run.context)
    assert frames[0] == len(samples) and min(frames) >= 31, f"frames {frames}, {len(samples)} samples"
    steps = np.diff([sample.capture_times[0] for sample in samples])
    assert np.all((steps > 0.02) & (steps < 0.11)), f"a sample per delivered frame of camera 1 (1-3 frame periods): {steps}"
    full = [sample.time for sample in samples
            if all(image is not None and image.shape == (240, 320) for image in sample.images)]
    assert full and max(np.diff([0.0] + full + [2.1])) <= 1.2, f"full frames at {full}"
    crops = [image.size for sample in samples for image in sample.images if image is not None and image.size < 76800]
    assert crops and np.median(crops) <= 100 * 100, f"windowed frames log their crop only ({np.median(crops)} px)"
    tracked = [sample for sample in samples if sample.vectors["valid"].min() > 0.5]
    assert tracked, "the pen marker is tracked in the logged samples"
    info = write_camera_views(logger, run.context, run.built.station, calibration, tmp_path, stages={"draw": tmp_path})
    capture = cv2.VideoCapture(str(tmp_path / info["video"]))
    assert int(capture.get(cv2.CAP_PROP_FRAME_COUNT)) == frames[0] == info["video_frames"] == info["camera_frames"]
    duration = samples[-1].capture_times[0] - samples[0].capture_times[0]
    assert info["video_fps"] == pytest.approx((len(samples) - 1) / duration), "real-time playback"
    assert capture.get(cv2.CAP_PROP_FPS) == pytest.approx(info["video_fps"], rel=0.01)
    assert info["camera_views"] and all((tmp_path / name).exists() for name in info["camera_views"])


@pytest.mark.slow
def test_the_6dof_drawing_holds_the_pen_along_the_normal_of_a_10_degree_board():
    """Thesis 5.2 (future work): the pen turned toward the estimated board normal while drawing
    (``DrawOptions(orientation="normal")``) on a board tilted 10 deg; projected features (fast)."""
    from vfdrake.diagrams.draw import DrawOptions
    from vfdrake.scenario import models_dir, with_features
    s = with_features(load_scenario(models_dir() / "scenarios" / "board_tilt_10deg.yaml"), "projected")
    run = run_draw(s, ideal_calibration(s), sim_seconds=60.0, options=DrawOptions(orientation="normal"))
    metrics = run.metrics
    assert metrics["draw_phase"] == "done", metrics["draw_log"]
    # Measured (README, status "6-DOF drawing"): the tilt from the TRUE normal 0.70 deg mean,
    # 1.16 deg at most (segment 1, while the plane RLS still converges; 10.5 / 11.2 deg with the
    # orientation fixed); force RMS error 0.097 N (fixed 0.106), lines within 1.78 mm (1.94),
    # dots within 1.17 mm (1.00).
    assert metrics["pen_tilt_mean_deg"] < 1.0, metrics["pen_tilt_mean_deg"]
    assert metrics["pen_tilt_max_deg"] < 1.4, metrics["pen_tilt_max_deg"]
    assert metrics["force_rms_error_N"] < 0.12, metrics
    assert metrics["contact_lost_s"] == 0.0, metrics
    assert metrics["line_deviation_max_mm"] < 2.2, metrics
    assert metrics["dot_error_max_mm"] < 1.5, metrics
