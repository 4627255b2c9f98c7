"""Tests of vfdrake/runs/bench.py: the all-blocks run in quick mode (``vfdrake bench --quick``)."""
import json
import math

import pytest

from vfdrake.runio import RunRecorder
from vfdrake.runs.bench import run_all_blocks

#: metrics.json timing keys (ms) the issue asks for, each a median over stated repeats.
TIMING_KEYS = [
    "render", "extraction_windowed", "extraction_fullframe_opencv", "tracking_kalman", "tracking_opencv_kalman",
    "ibvs_jacobian_solve", "ik", "ik_drake_numerical", "rls_update", "rls_batch_lstsq", "calibration_joint",
    "calibration_pipeline", "calibration_opencv", "python_control_per_sample", "render_window", "render_full",
    "task_windowed_rendering", "task_full_frames", "task_projected_features",
]
DIAGRAMS = ["plant_servo", "plant_servo_2ms", "station_cameras_30hz", "grasp", "draw"]
TABLE_ROWS = [
    "render, both cameras", "render: windows around the tracked dots, both cameras", "dot extraction", "Kalman tracking", "IBVS Jacobian + solve", "inverse kinematics",
    "plane RLS update", "calibration: joint least squares", "calibration: closed form + joint",
    "real-time factor: plant + joint servo alone", "real-time factor: plant + joint servo alone at a 2 ms plant step",
    "real-time factor: station, both cameras at 30 Hz",
    "real-time factor: grasp diagram", "real-time factor: draw diagram",
]


@pytest.fixture(scope="module")
def quick_run(tmp_path_factory):
    """run_all_blocks(quick=True) with a RunRecorder as the command has it: (exit code, out, stdout, stderr)."""
    out = tmp_path_factory.mktemp("bench")
    import contextlib
    import io
    stdout, stderr = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(stdout), contextlib.redirect_stderr(stderr):
        with RunRecorder(out, "bench") as rec:
            result = run_all_blocks(None, rec.out, quick=True, metrics=rec.metrics)
    code = 1 if result["errors"] else 0
    return code, out, stdout.getvalue(), stderr.getvalue()


def test_quick_run_measures_every_block_and_diagram(quick_run):
    code, out, _, _ = quick_run
    metrics = json.loads((out / "metrics.json").read_text())
    failed = {k: v for k, v in metrics.items() if k.endswith("_error") or k == "error"}
    assert code == 0 and not failed, f"bench failed: {failed}"
    for key in TIMING_KEYS:
        value = metrics.get(f"{key}_ms_median")
        assert value is not None and math.isfinite(value) and value > 0, f"{key}_ms_median = {value!r}"
        assert metrics[f"{key}_repeats"] >= 1, f"{key}_repeats missing"
    for diagram in DIAGRAMS:
        rtf = metrics.get(f"realtime_factor_{diagram}")
        assert rtf is not None and math.isfinite(rtf) and rtf > 0, f"realtime_factor_{diagram} = {rtf!r}"
        assert metrics[f"realtime_factor_{diagram}_sim_seconds"] > 0, f"{diagram}: no simulated window"
    # The comparisons compute the same thing as vfdrake's blocks.
    assert metrics["tracking_opencv_max_difference_px"] < 1e-6, "cv2.KalmanFilter predicts differently"
    assert metrics["rls_vs_batch_max_difference"] < 1e-9, "RLS and batch least squares disagree"
    assert metrics["ik_drake_success"] and metrics["ik_drake_vs_closed_form_max_rad"] < 1e-6, \
        f"Drake IK found another solution ({metrics['ik_drake_vs_closed_form_max_rad']:.3g} rad away)"
    assert metrics["extraction_windowed_valid"] == metrics["extraction_windowed_dots"] == 8, \
        "the windowed extraction did not find the 8 gripper dots in the rendered frames"
    assert metrics["extraction_batched_vs_per_window_max_px"] < 1e-9, "batched and per-window extraction disagree"
    assert metrics["extraction_per_window_ms_median"] > 0, "the per-window reference is timed in the same run"
    # The whole task's Python cost: every 15 Hz sample of the (1 s quick) task is metered.
    assert metrics["task_control_samples"] >= 14, metrics["task_control_samples"]
    assert metrics["task_realtime_factor"] > 0, metrics["task_realtime_factor"]
    assert "ibvs" in metrics["task_python_blocks"], metrics["task_python_blocks"]
    assert metrics["render_window_vs_render_full_ratio"] > 1.2, \
        f"a window render is not cheaper than a full frame: {metrics['render_window_ms_median']:.3g} ms " \
        f"against {metrics['render_full_ms_median']:.3g} ms"
    assert metrics["render_window_pixels_camera1"] < 0.2 * 320 * 240, "the gripper dots' window is small"


def test_quick_run_writes_bench_json_and_the_table(quick_run):
    _, out, stdout, stderr = quick_run
    document = json.loads((out / "bench.json").read_text())
    assert document["mode"] == "quick" and not document["errors"]
    compared = [b for b in document["blocks"] if b["comparison"] is not None]
    assert len(compared) >= 6, "every block but render and IBVS has a measured comparison"
    for row in compared:
        assert row["ratio"] > 0 and row["comparison_repeats"] >= 1, row["block"]
    assert set(document["realtime_factors"]) == set(DIAGRAMS)
    table = (out / "bench.md").read_text()
    assert "| block | vfdrake | comparison | ratio |" in table and "| block | vfdrake | comparison | ratio |" in stdout
    for row in TABLE_ROWS:
        assert f"| {row}" in table, f"table row '{row}' missing"
        assert f"| {row}" in stdout, f"table row '{row}' not printed"
    assert "median of" in table, "repeat counts must be stated"
    assert "[vfdrake] bench: render" in stderr, "progress lines expected on stderr"
