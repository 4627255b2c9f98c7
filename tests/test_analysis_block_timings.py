"""Tests of vfdrake/analysis/block_timings.py: the comparisons compute what vfdrake's blocks compute."""
import numpy as np
import pytest

from vfdrake.analysis import block_timings as bt
from vfdrake.control.plane_rls import plane_slope_error_deg
from vfdrake.vision.kalman import KalmanParameters, initial_state, tracker_step


def test_opencv_kalman_follows_the_thesis_filter_over_a_sequence():
    rng = np.random.default_rng(3)
    params = KalmanParameters(period=1 / 15, robot_time_constant=0.1)
    truth = np.array([[100.0, 120.0], [140.0, 121.0], [101.0, 160.0], [141.0, 161.0]])
    x, cov = initial_state(truth + 1.0, params)
    kf, state, covariance = bt.opencv_kalman_filter(x, cov, params)
    kf.statePre, kf.errorCovPre = state, covariance
    misses, status = np.zeros(4, int), np.zeros(4, int)
    worst = 0.0
    for k in range(30):
        truth = truth + [3.0, -1.0]
        y = truth + rng.normal(0, 0.3, truth.shape)
        u = np.tile([45.0, -15.0], (4, 1))
        step = tracker_step(x, cov, misses, status, y, np.ones(4, bool), u, params)
        x, cov, misses, status = step.x, step.cov, step.misses, step.status
        kf.correct(y.reshape(-1, 1))
        predicted = kf.predict(u.reshape(-1, 1)).reshape(x.shape)
        worst = max(worst, float(np.abs(predicted - x).max()))
    assert (status == 0).all(), "every point should stay measured (no gating) on this smooth motion"
    assert worst < 1e-9, f"cv2.KalmanFilter and tracker_step differ by {worst:.3g} (px, px/s)"


def test_opencv_kalman_rejects_a_cross_covariance():
    params = KalmanParameters(period=1 / 15, R12=(0.1, 0.0))
    x, cov = initial_state(np.zeros((1, 2)), params)
    with pytest.raises(ValueError, match="R12"):
        bt.opencv_kalman_filter(x, cov, params)


def test_extraction_is_timed_against_the_full_frame_and_the_per_window_loop_on_the_same_frames():
    from vfdrake.vision.bench import render_dots
    centres = np.array([[100.3, 100.7], [140.2, 101.1], [100.9, 141.4], [141.5, 139.8]])
    grays = [render_dots(centres, 4.0), render_dots(centres + [20.0, -5.0], 4.0)]
    predicted = np.stack([centres + 0.8, centres + [20.0, -5.0] - 0.7])
    timing = bt.time_extraction(grays, predicted, repeats=30)
    assert timing.checks["extraction_windowed_valid"] == timing.checks["extraction_windowed_dots"] == 8
    assert timing.checks["extraction_batched_vs_per_window_max_px"] < 1e-9, "batched and per-window disagree"
    assert timing.median_ms > 0 and timing.comparison_median_ms > 0
    assert timing.checks["extraction_per_window_ms_median"] > 0
    assert "per-window loop" in timing.what and timing.repeats == timing.comparison_repeats == 30


def test_interleaved_median_ms_times_the_functions_in_alternating_blocks():
    calls = []
    medians = bt.interleaved_median_ms([lambda: calls.append("a"), lambda: calls.append("b")], 5, warmup=1, block=2)
    assert "".join(calls) == "ab" + "aabb" * 2 + "ab" and len(medians) == 2 and all(m >= 0 for m in medians)
    with pytest.raises(ValueError, match="repeats"):
        bt.interleaved_median_ms([lambda: None], 0)


def test_rls_recovers_the_plane_and_equals_the_batch_solution():
    plane = (0.05, -0.03, 0.80)
    samples = bt.plane_rls_samples(200, np.random.default_rng(0), plane=plane)
    timing = bt.time_rls(samples, batch_repeats=3)
    assert timing.repeats == 200 and timing.median_ms > 0 and timing.comparison_median_ms > 0
    assert timing.checks["rls_batch_rows"] == 3 + 2 * 200
    assert timing.checks["rls_vs_batch_max_difference"] < 1e-9, "RLS is not the batch least-squares solution"


def test_plane_rls_samples_lie_on_the_plane_within_the_noise():
    plane = np.array([0.05, -0.03, 0.80])
    samples = bt.plane_rls_samples(400, np.random.default_rng(2), plane=plane, contact_std_m=5e-4, k_z=1000.0,
                                   force_N=2.0)
    p = np.array([s[0] for s in samples])
    residual = p[:, 2] + 2.0 / 1000.0 - (plane[0] * p[:, 0] + plane[1] * p[:, 1] + plane[2])
    assert abs(residual.std() - 5e-4) < 1e-4 and abs(residual.mean()) < 1e-4
    fit = np.linalg.lstsq(np.column_stack([p[:, :2], np.ones(len(p))]), p[:, 2] + 2e-3, rcond=None)[0]
    assert plane_slope_error_deg(fit, plane) < 0.05


def test_table_rows_ratio_and_failures():
    rows = [bt.BlockTiming("a", "block a", 2.0, 10, "a on x", "b", "comparison b", 6.0, 5),
            bt.BlockTiming("c", "block c", 1.0, 3, "c alone")]
    realtime = {"plant_servo": {"realtime_factor": 8.0, "label": "plant", "window": "t = 0 - 1 s", "wall_seconds": 0.1,
                                "sim_seconds": 1.0},
                "grasp": {"realtime_factor": 2.0, "label": "grasp", "window": "t = 0 - 1 s", "wall_seconds": 0.5,
                          "sim_seconds": 1.0}}
    table = bt.block_table(rows, realtime, {"block d": "ValueError: boom"})
    lines = table.splitlines()
    assert lines[0] == "| block | vfdrake | comparison | ratio |"
    assert rows[0].ratio == pytest.approx(3.0) and lines[2].endswith("| 3 |")
    assert lines[3].endswith("| - | - |"), "a block without comparison has no ratio"
    assert "| real-time factor: grasp |" in table and lines[5].endswith("| 0.25 |")
    assert "FAILED: ValueError: boom" in lines[6]
    flat = bt.flat_metrics(rows, realtime)
    assert flat["a_ms_median"] == 2.0 and flat["b_ms_median"] == 6.0 and flat["c_repeats"] == 3
    assert flat["realtime_factor_grasp"] == 2.0 and "c_vs_" not in "".join(flat)


def test_median_ms_needs_repeats():
    with pytest.raises(ValueError, match="repeats"):
        bt.median_ms(lambda: None, 0)
    assert bt.median_ms(lambda: sum(range(1000)), 5) > 0
