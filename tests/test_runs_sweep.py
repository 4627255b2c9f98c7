"""Tests of vfdrake.runs.sweep and ``vfdrake sweep``: sampling, trial rows, engines, outputs."""
import csv
import io
import json
import math

import numpy as np
import pytest

from vfdrake.runs import sweep
from vfdrake.runs.sweep import (CSV_COLUMNS, NOMINAL_RANGES, QUICK_DOT_DISTANCE_M, ProgressBar, SweepWriter,
                                apply_calibration_error, check_trial_geometry, make_spec, run_sweep, run_trial,
                                sample_trial)
from vfdrake.scenario import load_scenario, validate_scenario

SEEDS = range(40)


@pytest.fixture(scope="module")
def base():
    return load_scenario()


def _tilt_deg(wb):
    return math.degrees(math.atan(math.hypot(wb.p1, wb.p2)))


def test_sampling_is_seeded(base):
    a = sample_trial(7, base)
    b = sample_trial(7, base)
    c = sample_trial(8, base)
    assert a[2] == b[2] and a[1] == b[1], "the same seed must give the same trial"
    assert a[0].whiteboard == b[0].whiteboard and a[0].pen == b[0].pen
    assert a[2] != c[2], "different seeds gave the same parameters"
    assert a[0].seed == 7, "the simulation noise must be seeded by the trial seed"


def test_every_imperfection_is_sampled_within_its_range_each_camera_its_own(base):
    r = NOMINAL_RANGES
    delays, stiffness_errors, k1 = [], [], []
    for seed in SEEDS:
        scenario, error, params = sample_trial(seed, base)
        robot = scenario.robot
        assert r["servo_delay_s"][0] <= robot.servo_delay_s <= r["servo_delay_s"][1]
        delays.append(robot.servo_delay_s)
        assert len(robot.link_length_error_m) == 5 and len(robot.joint_offset_error_deg) == 6
        assert max(map(abs, robot.link_length_error_m)) <= r["link_length_error_m"]
        assert max(map(abs, robot.joint_offset_error_deg)) <= r["joint_offset_error_deg"]
        k_c, k_p = scenario.control.pen_stiffness_N_per_m, scenario.pen.tip_stiffness_N_per_m
        assert k_c == base.control.pen_stiffness_N_per_m, "the controller keeps its nominal k_z"
        assert r["pen_stiffness_error_rel"][0] - 1e-12 <= k_p / k_c - 1 <= r["pen_stiffness_error_rel"][1] + 1e-12
        stiffness_errors.append(k_p / k_c - 1)
        lenses = [c.distortion for c in scenario.cameras]
        assert lenses[0] != lenses[1], f"seed {seed}: each camera has its own lens"
        for d in lenses:
            assert r["distortion_k1"][0] <= d[0] <= r["distortion_k1"][1] and abs(d[2]) <= r["distortion_tangential"]
            k1.append(d[0])
        assert r["image_read_noise_gray"][0] <= scenario.image.read_noise_gray <= r["image_read_noise_gray"][1]
        assert np.linalg.norm(scenario.pen.grasp_offset_m) <= r["grasp_offset_m"] + 1e-12
        assert len(error["camera_rotation_deg"]) == 2 and error["camera_rotation_deg"][0] != error["camera_rotation_deg"][1]
        assert max(error["camera_rotation_deg"]) <= r["calibration_camera_rotation_error_deg"][1]
        assert params["pen_stiffness_error_pct"] == pytest.approx(abs(k_p - k_c) / k_p * 100)
    assert max(delays) > 0.02 and min(delays) < 0.01, "the servo delay spans its range"
    assert max(stiffness_errors) > 0.2 and min(stiffness_errors) < -0.2, "k_z errors up to +-30 %"
    assert min(k1) < -0.3 and max(k1) > -0.1


def test_a_seeds_geometry_does_not_depend_on_the_imperfection_ranges(base):
    a = sample_trial(4265, base)
    b = sample_trial(4265, base, ranges={"servo_delay_s": (0.0, 0.0), "distortion_k1": (0.0, 0.0)})
    assert a[0].whiteboard == b[0].whiteboard and a[0].pen.x == b[0].pen.x, "same board and pen"
    assert a[2]["board_tilt_deg"] == pytest.approx(2.0769, abs=1e-4), "trial 4265: the board of the issue"
    assert b[0].robot.servo_delay_s == 0.0 and a[0].robot.servo_delay_s > 0.0


def test_sampled_trials_lie_within_the_documented_ranges_and_are_valid(base):
    r = NOMINAL_RANGES
    tilts, counts = [], set()
    for seed in SEEDS:
        scenario, calibration_error, params = sample_trial(seed, base)
        wb = scenario.whiteboard
        tilt = _tilt_deg(wb)
        tilts.append(tilt)
        assert tilt <= r["board_tilt_deg"][1] + 1e-9, f"seed {seed}: board tilted {tilt:.2f} deg > 10 deg"
        assert tilt == pytest.approx(params["board_tilt_deg"], abs=1e-9)
        for axis, i in (("x", 0), ("y", 1)):
            offset = wb.center_xy[i] - base.whiteboard.center_xy[i]
            assert r["board_offset_xy_m"][0] <= offset <= r["board_offset_xy_m"][1], \
                f"seed {seed}: {axis} offset {offset}"
        assert r["pen_x_m"][0] <= scenario.pen.x <= r["pen_x_m"][1]
        assert r["pen_y_m"][0] <= scenario.pen.y <= r["pen_y_m"][1]
        assert r["pen_yaw_deg"][0] <= scenario.pen.yaw_deg <= r["pen_yaw_deg"][1]
        dots = np.array([[d.x, d.y] for d in wb.dots])
        counts.add(len(dots))
        assert r["dot_count"][0] <= len(dots) <= r["dot_count"][1]
        assert np.all(np.abs(dots) <= np.array(r["dot_region_half_size_m"]) + 1e-12), f"seed {seed}: dot off the region"
        spacing = min(np.linalg.norm(p - q) for i, p in enumerate(dots) for q in dots[i + 1:])
        assert spacing >= r["dot_min_spacing_m"], f"seed {seed}: dots only {spacing * 100:.1f} cm apart"
        assert params["dot_path_m"] <= r["dot_path_max_m"]
        assert r["image_noise_sigma_gray"][0] <= scenario.image.noise_sigma_gray <= r["image_noise_sigma_gray"][1]
        assert r["force_noise_std_N"][0] <= scenario.force_sensor.noise_std_N <= r["force_noise_std_N"][1]
        for camera in scenario.cameras:
            assert 0.0 <= camera.capture_offset_s < 0.95 / camera.frame_rate_hz
        assert calibration_error["focal_rel"] <= r["calibration_focal_error_pct"][1] / 100
        assert calibration_error["translation_m"] <= r["calibration_translation_error_mm"][1] / 1000
        assert calibration_error["rotation_deg"] <= r["calibration_rotation_error_deg"][1]
        validate_scenario(scenario, f"seed {seed}")
        assert check_trial_geometry(scenario) == [], f"seed {seed} passed sampling but fails its checks"
        assert set(params) == set(sweep.PARAM_COLUMNS) - {"calibration_source"}
    # The ranges are used, not just bounded.
    assert max(tilts) > 7.0 and min(tilts) < 2.0, f"tilts span only {min(tilts):.1f}-{max(tilts):.1f} deg"
    assert counts == {2, 3, 4, 5}


def test_sampled_scenario_round_trips_through_the_loader(base, tmp_path):
    from vfdrake.scenario import save_scenario
    scenario, _, _ = sample_trial(3, base)
    save_scenario(scenario, tmp_path / "scenario.yaml")
    loaded = load_scenario(tmp_path / "scenario.yaml")
    assert loaded.whiteboard == scenario.whiteboard and loaded.cameras == scenario.cameras


def test_quick_trials_hold_the_pen_and_have_two_close_dots(base):
    for seed in range(20):
        scenario, _, params = sample_trial(seed, base, quick=True)
        assert scenario.pen.start == "gripper"
        a, b = [np.array([d.x, d.y]) for d in scenario.whiteboard.dots]
        assert QUICK_DOT_DISTANCE_M[0] <= np.linalg.norm(a - b) <= QUICK_DOT_DISTANCE_M[1] + 1e-12
        assert np.all(np.abs([a, b]) <= np.array(NOMINAL_RANGES["dot_region_half_size_m"]) + 1e-12)


def test_unknown_range_is_rejected(base):
    with pytest.raises(ValueError, match="board_tilt"):
        sample_trial(0, base, ranges={"board_tilt": (0, 5)})


def test_calibration_error_is_the_sampled_rig_error_then_each_cameras_own(base):
    from vfdrake.geometry import invert_pose, rotation_angle_deg
    scenario, error, _ = sample_trial(5, base)
    cams = sweep._true_cameras(scenario)
    truth = {"K1": cams[0][0], "K2": cams[1][0], "X_BC1": cams[0][1], "X_BC2": cams[1][1],
             "dist1": np.array([-0.3, 0.0, 0.0, 0.0, 0.0]), "dist2": np.zeros(5)}
    rig_only = {k: v for k, v in error.items() if k not in ("camera_translation_m", "camera_rotation_deg", "k1_error")}
    perturbed, info = apply_calibration_error(truth, rig_only)
    for k in (1, 2):
        scale = perturbed[f"K{k}"][0, 0] / truth[f"K{k}"][0, 0]
        assert abs(scale - 1) == pytest.approx(error["focal_rel"], rel=1e-9)
        angle = rotation_angle_deg(perturbed[f"X_BC{k}"][:3, :3], truth[f"X_BC{k}"][:3, :3])
        assert angle == pytest.approx(error["rotation_deg"], abs=1e-6)
    X_C1C2 = invert_pose(truth["X_BC1"]) @ truth["X_BC2"]
    X_C1C2_perturbed = invert_pose(perturbed["X_BC1"]) @ perturbed["X_BC2"]
    np.testing.assert_allclose(X_C1C2_perturbed, X_C1C2, atol=1e-9, err_msg="a rig error must keep X_C1C2")
    # With each camera's own error the stereo geometry changes by about the sampled amounts.
    full, info = apply_calibration_error(truth, error)
    X = invert_pose(full["X_BC1"]) @ full["X_BC2"]
    relative = rotation_angle_deg(X[:3, :3], X_C1C2[:3, :3])
    own = error["camera_rotation_deg"]
    assert abs(own[0] - own[1]) - 1e-9 <= relative <= own[0] + own[1] + 1e-9, (relative, own)
    for k in (1, 2):
        assert info[f"own_camera{k}_rotation_error_deg"] == pytest.approx(own[k - 1], abs=1e-9)
        assert info[f"own_camera{k}_centre_shift_m"] == pytest.approx(error["camera_translation_m"][k - 1], abs=1e-12)
        assert full[f"dist{k}"][0] == pytest.approx(truth[f"dist{k}"][0] + error["k1_error"][k - 1])
    assert 0 < max(own) <= NOMINAL_RANGES["calibration_camera_rotation_error_deg"][1]


def test_true_cameras_are_the_stations_cameras(base):
    from vfdrake.runs.calibration import calibration_from_station
    from vfdrake.station import build_station
    truth = calibration_from_station(build_station(base, cameras=False))
    for k, (K, X_WC, camera) in enumerate(sweep._true_cameras(base), start=1):
        np.testing.assert_allclose(K, truth[f"K{k}"], err_msg=f"{camera.name}: K differs from the station's")
        np.testing.assert_allclose(X_WC, truth[f"X_BC{k}"], atol=1e-12, err_msg=f"{camera.name}: pose differs")


class _Log:
    def __init__(self, times, data):
        self.times, self.values = np.asarray(times, float), np.asarray(data, float)

    def sample_times(self):
        return self.times

    def data(self):
        return self.values


class _Logger:
    def __init__(self, log):
        self.log = log

    def FindLog(self, context):
        return self.log


def test_true_force_max_is_the_normal_force_from_the_drawings_start():
    """A 5 N push on the table during the grasp (t < 2 s) is not a force on the board: only the
    samples from the drawing's start count, projected on the board's normal."""
    import types
    from vfdrake.systems.task_sequencer import TASK_PHASES
    times = [0.0, 1.0, 2.0, 3.0, 4.0]
    normal = np.array([0.0, np.sin(0.1), np.cos(0.1)])
    F = np.outer(normal, [0.0, 5.0, 0.0, 2.5, 2.0]) + np.outer([1.0, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0, 0.0])
    phases = [TASK_PHASES.index(p) for p in ("look", "close", "reorient", "draw", "done")]
    X_WBoard = np.eye(4)
    X_WBoard[:3, 2] = normal
    built = types.SimpleNamespace(loggers={"truth_force_W": _Logger(_Log(times, F)),
                                           "task_phase": _Logger(_Log(times, [phases]))},
                                  station=types.SimpleNamespace(X_WBoard=X_WBoard))
    t_from = sweep._drawing_start_time(built, None)
    assert t_from == 2.0
    force, norm, when = sweep._true_force_max(built, None, t_from)
    assert force == pytest.approx(2.5) and when == 3.0
    assert norm == pytest.approx(np.hypot(2.5, 1.0)), "the largest |F| includes the tangential part"
    assert sweep._true_force_max(built, None, 0.0)[0] == pytest.approx(5.0)
    assert sweep._true_force_max(built, None, 9.0) == (0.0, 0.0, None)
    built.loggers["task_phase"] = _Logger(_Log(times, [[0, 1, 2, 3, 3]]))
    assert sweep._drawing_start_time(built, None) is None, "no drawing without a finished grasp"


def test_a_row_takes_the_true_force_max_and_the_drawings_own_as_draw_force_max():
    metrics = {"grasp_success": True, "grasp_phase": "done", "draw_phase": "done", "force_max_N": 2.4,
               "force_max_whole_run_N": 2.6, "realtime_factor": 0.5, "p_hat": [0.0, 0.0, 0.8], "draw_log": ["a"]}
    row = sweep._row_from_metrics({}, metrics, quick=False)
    assert row["force_max_N"] == 2.6 and row["draw_force_max_N"] == 2.4 and row["success"] is True
    assert "p_hat" not in row and "draw_log" not in row, "a row holds scalars only"
    assert sweep._row_from_metrics({}, {**metrics, "grasp_success": False}, quick=False)["success"] is False
    assert sweep._row_from_metrics({}, {"draw_phase": "done"}, quick=True)["success"] is True


def test_the_sweep_job_keeps_its_rows_when_interrupted(tmp_path, monkeypatch):
    from vfdrake.errors import RunInterrupted

    def interrupted(specs, on_row, engine, workers, scheduler, **kwargs):
        on_row(sweep.failed_row(specs[0], "boom"))
        raise RunInterrupted("SIGTERM")
    monkeypatch.setattr(sweep, "run_sweep", interrupted)
    with pytest.raises(RunInterrupted) as stopped:
        sweep.run_sweep_job(3, out=tmp_path, first_seed=5, workers=1, quick=True)
    assert stopped.value.exit_code == 143, "the command exits 143 after SIGTERM"
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["interrupted"] is True and summary["trials"] == 1 and summary["first_seed"] == 5
    assert summary["interrupted_by"] == "SIGTERM"
    assert [r["seed"] for r in csv.DictReader(open(tmp_path / "trials.csv"))] == ["5"]


def test_the_sweep_job_names_a_bad_base_scenario_before_any_trial(tmp_path):
    from vfdrake.errors import BadInputError
    with pytest.raises(BadInputError, match="no_such.yaml"):
        sweep.run_sweep_job(2, out=tmp_path / "o", scenario_path=tmp_path / "no_such.yaml")
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("argv, message", [
    (["--trials", "0"], "vfdrake sweep: error: --trials must be at least 1, got 0"),
    (["--workers", "0"], "vfdrake sweep: error: --workers must be at least 1, got 0"),
    (["--scheduler", "tcp://x:1"], "vfdrake sweep: error: --scheduler needs --engine dask"),
])
def test_bad_options_stop_the_command_with_their_message(tmp_path, capsys, argv, message):
    """An option check is bad input like any other: one line, exit 2, metrics.json with the error."""
    from vfdrake.cli import main
    assert main(["sweep", "--out", str(tmp_path / "o")] + argv) == 2
    assert message in capsys.readouterr().err
    metrics = json.loads((tmp_path / "o" / "metrics.json").read_text())
    assert metrics["command"] == "sweep" and message.split("error: ")[1] in metrics["error"]


def test_a_trial_that_raises_becomes_a_failed_row(tmp_path, monkeypatch):
    def broken_task(scenario, calibration, quick, metrics):
        raise RuntimeError("simulated failure inside the task")
    monkeypatch.setattr(sweep, "_run_task", broken_task)
    row = run_trial(make_spec(11, tmp_path, quick=True))
    assert row["success"] is False
    assert "RuntimeError: simulated failure inside the task" in row["error"]
    assert row["rerun"] == "vfdrake sweep --trials 1 --seed 11 --quick --out out/sweep_rerun_11"
    assert row["board_tilt_deg"] is not None, "the sampled parameters belong in a failed row too"
    record = json.loads((tmp_path / "trials" / "11" / "metrics.json").read_text())
    assert "simulated failure" in record["error"] and "Traceback" in record["traceback"]
    assert (tmp_path / "trials" / "11" / "scenario.yaml").is_file()


def test_a_projected_features_trial_runs_its_task_without_rendering(tmp_path, monkeypatch):
    seen = {}

    def task(scenario, calibration, quick, metrics):
        seen["features"] = scenario.image.features
        return ""
    monkeypatch.setattr(sweep, "_run_task", task)
    row = run_trial(make_spec(11, tmp_path, quick=True, features="projected"))
    assert seen["features"] == "projected", "the trial's scenario must have the sweep's --features"
    assert row["rerun"] == "vfdrake sweep --trials 1 --seed 11 --quick --features projected --out out/sweep_rerun_11"
    assert "features: projected" in (tmp_path / "trials" / "11" / "scenario.yaml").read_text()


def test_worker_error_is_a_row_and_the_sweep_writes_its_outputs(tmp_path):
    """Through the spawned process pool: a bad base scenario fails the trial, not the sweep."""
    missing = tmp_path / "no_such_scenario.yaml"
    specs = [make_spec(s, tmp_path, scenario_path=missing, quick=True) for s in (0, 1)]
    writer = SweepWriter(tmp_path, info={"engine": "local", "workers": 2})
    used = run_sweep(specs, writer.add, engine="local", workers=8)
    summary = writer.close()
    assert used == 2, f"two trials start two of the 8 workers asked for, not {used}"
    rows = list(csv.DictReader(open(tmp_path / "trials.csv")))
    assert [r["seed"] for r in rows] == ["0", "1"]
    assert all(r["success"] == "False" and "no_such_scenario.yaml" in r["error"] for r in rows), rows
    assert summary["success_rate"] == 0.0 and len(summary["failures"]) == 2
    assert "no_such_scenario.yaml" in (tmp_path / "summary.md").read_text()


def test_rerun_commands_are_shell_quoted():
    import shlex
    path = "/data/my scenarios/lab $HOME;rm.yaml"
    command = sweep.rerun_command(4, scenario_path=path, quick=True)
    assert shlex.split(command) == ["vfdrake", "sweep", "--trials", "1", "--seed", "4", "--scenario", path, "--quick",
                                    "--out", "out/sweep_rerun_4"], command


def test_a_sweep_into_the_same_out_keeps_the_earlier_trials(tmp_path):
    """The earlier trials.csv becomes trials.previous.csv (not emptied, not mixed into the new
    summary); a header-only trials.csv (a sweep stopped before its first row) replaces nothing."""
    def row(seed):
        return {"seed": seed, "success": True, "force_max_N": 2.0, "error": "", "wall_seconds": 1.0,
                "rerun": sweep.rerun_command(seed)}

    def seeds(name):
        return [r["seed"] for r in csv.DictReader(open(tmp_path / name))]
    first = SweepWriter(tmp_path)
    assert first.previous is None
    for seed in (0, 1):
        first.add(row(seed))
    first.close()
    second = SweepWriter(tmp_path)
    assert second.previous == tmp_path / "trials.previous.csv"
    assert seeds("trials.previous.csv") == ["0", "1"] and seeds("trials.csv") == []
    second.close()                                  # stopped before its first trial: header only
    third = SweepWriter(tmp_path)
    assert third.previous is None, "a header-only trials.csv must not replace the earlier rows"
    third.add(row(7))
    assert seeds("trials.previous.csv") == ["0", "1"] and seeds("trials.csv") == ["7"]
    assert third.close()["trials"] == 1


def test_the_sweep_records_the_workers_it_started_not_the_ones_asked_for(tmp_path, monkeypatch):
    seen = {}

    def fake_run_sweep(specs, on_row, engine, workers, scheduler, **kwargs):
        seen["workers"] = workers
        for spec in specs:
            on_row(sweep.failed_row(spec, "not run"))
        return workers
    monkeypatch.setattr(sweep, "run_sweep", fake_run_sweep)
    sweep.run_sweep_job(3, out=tmp_path, workers=100, quick=True)
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    assert seen["workers"] == 3 and metrics["workers"] == 3 and metrics["workers_requested"] == 100, metrics


def test_summary_percentiles_and_worst_trials(tmp_path):
    writer = SweepWriter(tmp_path, info={"engine": "local"})
    for seed in range(10):
        writer.add({"seed": seed, "success": seed != 3, "force_max_N": 2.0 + 0.1 * seed, "error": "",
                    "wall_seconds": 1.0, "rerun": f"vfdrake sweep --trials 1 --seed {seed}",
                    "line_deviation_max_mm": 10.0 - seed})
        # Written incrementally: the CSV grows with each trial.
        assert len(list(csv.DictReader(open(tmp_path / "trials.csv")))) == seed + 1
    summary = writer.close()
    assert summary["success_rate"] == pytest.approx(0.9)
    assert summary["metrics"]["force_max_N"]["max"] == pytest.approx(2.9)
    assert summary["metrics"]["force_max_N"]["p50"] == pytest.approx(2.45)
    assert [w["seed"] for w in summary["worst"]["force_max_N"]] == [9, 8, 7, 6, 5]
    assert [w["seed"] for w in summary["worst"]["line_deviation_max_mm"]] == [0, 1, 2, 3, 4]
    assert summary["failures"][0]["seed"] == 3
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    assert metrics["success_rate"] == pytest.approx(0.9) and metrics["force_max_N_max"] == pytest.approx(2.9)
    assert "vfdrake sweep --trials 1 --seed 9" in (tmp_path / "summary.md").read_text()


def test_progress_bar_updates_one_line_on_a_terminal():
    class Tty(io.StringIO):
        def isatty(self):
            return True
    tty, plain = Tty(), io.StringIO()
    for stream in (tty, plain):
        bar = ProgressBar(2, stream=stream)
        bar.update(1, 1, {"seed": 0, "success": True})
        bar.update(2, 1, {"seed": 1, "success": False, "error": "boom"})
    assert tty.getvalue().count("\r") == 2 and tty.getvalue().count("\n") == 1
    assert "2/2 done, 1 succeeded" in tty.getvalue()
    assert plain.getvalue().count("\n") == 2 and "seed 1: FAILED, boom" in plain.getvalue()


# ------------------------------------------------------------------------ closed loop (slow)
@pytest.fixture(scope="module")
def quick_local_sweep(tmp_path_factory):
    from vfdrake.cli import main
    out = tmp_path_factory.mktemp("sweep_local")
    code = main(["sweep", "--trials", "2", "--workers", "2", "--seed", "0", "--quick", "--out", str(out)])
    rows = list(csv.DictReader(open(out / "trials.csv")))
    return out, code, rows


@pytest.mark.slow
def test_quick_sweep_with_two_local_workers(quick_local_sweep):
    out, code, rows = quick_local_sweep
    assert len(rows) == 2 and [r["seed"] for r in rows] == ["0", "1"]
    assert list(rows[0].keys()) == CSV_COLUMNS
    for row in rows:
        assert row["success"] == "True", f"seed {row['seed']} failed: {row['error']} (draw phase {row['draw_phase']})"
        assert 1.0 < float(row["force_max_N"]) < 10.0, f"seed {row['seed']}: true force max {row['force_max_N']} N"
        assert row["blas_threads"] == "1", "spawned workers must run one BLAS thread"
        assert (out / "trials" / row["seed"] / "metrics.json").is_file()
    assert code == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["success_rate"] == 1.0 and summary["trials"] == 2
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["workers"] == 2 and metrics["trials"] == 2


@pytest.mark.slow
def test_dask_local_cluster_gives_the_same_rows(quick_local_sweep, tmp_path):
    pytest.importorskip("dask.distributed")
    out, _, local_rows = quick_local_sweep
    specs = [make_spec(seed, tmp_path, quick=True) for seed in (0, 1)]
    rows = []
    used = run_sweep(specs, rows.append, engine="dask", workers=2)
    assert used == 2
    writer = SweepWriter(tmp_path)
    for row in rows:
        writer.add(row)
    writer.close()
    dask_rows = {r["seed"]: r for r in csv.DictReader(open(tmp_path / "trials.csv"))}
    skip = {"wall_seconds", "simulation_wall_seconds", "realtime_factor"}
    for local in local_rows:
        other = dask_rows[local["seed"]]
        differing = {k: (local[k], other[k]) for k in CSV_COLUMNS if k not in skip and local[k] != other[k]}
        assert not differing, f"seed {local['seed']}: dask and local rows differ: {differing}"


@pytest.mark.parametrize("address, problem", [
    ("127.0.0.1:8786", "scheme missing"),
    ("http://127.0.0.1:8786", "scheme 'http'"),
    ("tcp://127.0.0.1", "expected tcp://HOST:PORT"),
    ("tcp://127.0.0.1:99999", "expected tcp://HOST:PORT"),
])
def test_a_bad_scheduler_address_is_named(address, problem):
    from vfdrake.errors import BadInputError
    with pytest.raises(BadInputError, match=problem):
        sweep.check_scheduler_address(address)
    assert sweep.check_scheduler_address("tls://node7:8786", {"tls_ca_file": "ca.pem"}) == "tls://node7:8786"
    with pytest.raises(BadInputError, match="need a tls:// address"):
        sweep.check_scheduler_address("tcp://node7:8786", {"tls_ca_file": "ca.pem"})


def test_an_unreachable_scheduler_fails_quickly_with_one_line(tmp_path, capsys):
    """Nothing listens on port 1: the connect times out (SCHEDULER_CONNECT_TIMEOUT_S), bad input."""
    pytest.importorskip("dask.distributed")
    import time as clock
    from vfdrake.cli import main
    started = clock.perf_counter()
    code = main(["sweep", "--trials", "1", "--quick", "--engine", "dask", "--scheduler", "tcp://127.0.0.1:1",
                 "--out", str(tmp_path / "o")])
    seconds = clock.perf_counter() - started
    err = capsys.readouterr().err
    assert code == 2 and "vfdrake sweep: error: --scheduler tcp://127.0.0.1:1: no dask scheduler answered" in err
    assert seconds < sweep.SCHEDULER_CONNECT_TIMEOUT_S + 15, f"took {seconds:.0f} s"
    assert "Traceback" not in err
