"""Tests of ``vfdrake calibrate`` (vfdrake/commands/calibrate.py)."""
import json
from pathlib import Path

import numpy as np
import yaml

from vfdrake.calibration.io import save_corners_npz
from vfdrake.calibration.observations import CalibrationObservations
from vfdrake.calibration.pipeline import make_synthetic_dataset
from vfdrake.cli import main


def test_corners_mode_writes_the_three_files(tmp_path):
    observations, _, _ = make_synthetic_dataset(8, 0.1, seed=0)
    save_corners_npz(tmp_path / "in.npz", observations)
    out = tmp_path / "out"
    assert main(["calibrate", "--corners", str(tmp_path / "in.npz"), "--out", str(out)]) == 0
    metrics = json.loads((out / "metrics.json").read_text())
    assert {"rms_px", "solve_wall_seconds", "wall_seconds"} <= set(metrics) and "error" not in metrics
    assert abs(metrics["rms_px"] - 0.1 * np.sqrt(2)) < 0.03
    assert (out / "calibration.yaml").is_file() and (out / "corners.npz").is_file()


def test_montecarlo_mode(tmp_path, capsys):
    out = tmp_path / "mc"
    assert main(["calibrate", "--montecarlo", "--trials", "2", "--sigmas", "0.1,0.5", "--out", str(out)]) == 0
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["X_BC1_translation_error_mm"] < 20 and metrics["montecarlo_sigma_px"] == 0.1
    assert (out / "fig3_5_X_GT.png").is_file() and (out / "montecarlo.json").is_file()
    assert "sigma 0.5 px" in capsys.readouterr().err, "progress lines expected on stderr"


def test_bad_input_exits_2_and_writes_metrics_with_error(tmp_path, capsys):
    out = tmp_path / "bad"
    assert main(["calibrate", "--corners", str(tmp_path / "missing.npz"), "--out", str(out)]) == 2
    metrics = json.loads((out / "metrics.json").read_text())
    assert "missing.npz" in metrics["error"] and "file not found" in metrics["error"]
    assert "vfdrake calibrate: error: " in capsys.readouterr().err
    assert main(["calibrate", "--images", str(tmp_path), "--out", str(out)]) == 2
    assert "--pattern" in json.loads((out / "metrics.json").read_text())["error"]


def test_corners_file_with_a_non_rigid_robot_pose_is_named(tmp_path, capsys):
    observations, _, _ = make_synthetic_dataset(5, 0.1, seed=0)
    observations.X_BG[3, :3, :3] *= 1.001  # a scaled rotation: not a rigid pose
    np.savez(tmp_path / "in.npz", object_points=observations.object_points, image_points=observations.image_points,
             image_size=[320, 240], X_BG=observations.X_BG)
    assert main(["calibrate", "--corners", str(tmp_path / "in.npz"), "--out", str(tmp_path / "out")]) == 2
    message = capsys.readouterr().err
    assert "in.npz" in message and "X_BG[3]" in message and "non-rigid" in message, message



def test_export_writes_opencv_and_ros_files_and_reports_the_skew(tmp_path, capsys):
    observations, _, _ = make_synthetic_dataset(8, 0.1, seed=0)
    save_corners_npz(tmp_path / "in.npz", observations)
    out = tmp_path / "out"
    assert main(["calibrate", "--corners", str(tmp_path / "in.npz"), "--out", str(out), "--export", "opencv,ros"]) == 0
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["exported_files"] == ["opencv/camera1.yml", "ros/camera1.yaml", "opencv/camera2.yml",
                                         "ros/camera2.yaml"]
    assert all((out / name).is_file() for name in metrics["exported_files"])
    assert len(metrics["export_warnings"]) == 2, "the default calibration has skew: the export says it drops it"
    assert "warning: camera1" in capsys.readouterr().err
    assert main(["calibrate", "--corners", str(tmp_path / "in.npz"), "--out", str(out), "--export", "matlab"]) == 2
    assert "--export" in json.loads((out / "metrics.json").read_text())["error"]


REAL_IMAGES = Path(__file__).resolve().parent / "data" / "opencv_stereo"  # OpenCV's stereo samples, 9x6


def test_readme_real_data_command_takes_the_square_in_board_units(tmp_path, capsys):
    # README's (and issue 17's) command as written: --square 1 (OpenCV's samples) for camera-only.
    out = tmp_path / "real"
    argv = ["calibrate", "--images", str(REAL_IMAGES), "--pattern", "9x6", "--square", "1", "--setup", "camera-only"]
    assert main(argv + ["--out", str(out)]) == 0, capsys.readouterr().err[-2000:]
    err = capsys.readouterr().err
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["length_unit"] == "units of one square (not metres)" and metrics["square"] == 1.0
    assert "not metres" in err and "units of one square" in err
    assert "length_unit: units of one square" in (out / "calibration.yaml").read_text()
    for camera in ("cam1", "cam2"):
        coverage = metrics["coverage"][camera]
        assert 0.43 < coverage["hull_fraction"] < 0.50, f"{camera}: {coverage} (measured 46 %)"
        assert f"{camera}: corners cover 46 % of the 640x480 image" in err
    assert metrics["warnings"] == [], "the pinhole model estimates no distortion coefficient"


def test_compare_opencv_prints_and_records_both_calibrations(tmp_path, capsys):
    out = tmp_path / "real5"
    argv = ["calibrate", "--images", str(REAL_IMAGES), "--pattern", "9x6", "--square", "1", "--setup", "camera-only",
            "--distortion", "opencv5", "--no-skew", "--compare-opencv", "--out", str(out)]
    assert main(argv) == 0
    err = capsys.readouterr().err
    comparison = json.loads((out / "metrics.json").read_text())["opencv_comparison"]
    assert comparison["distortion_model"] == "opencv5" and not comparison["skew_estimated"]
    assert comparison["focal_length_max_difference_pct"] < 0.5 and comparison["rms_above_opencv_pct"] < 2.0
    assert "OpenCV (stereoCalibrate, opencv5 lens model, 13 views): RMS ours 0.2150 px, OpenCV 0.2150 px" in err, err
    warnings = json.loads((out / "metrics.json").read_text())["warnings"]
    assert any(w.startswith("cam1: k3 not determined") for w in warnings), warnings
    dist = yaml.safe_load((out / "calibration.yaml").read_text())["cameras"][0]["dist"]
    assert len(dist) == 5 and abs(dist[2] - 1.21e-3) < 2e-5, f"calibration.yaml dist {dist} (p1 ~ 1.21e-3)"


def test_compare_opencv_needs_a_camera_only_calibration(tmp_path, capsys):
    observations, _, _ = make_synthetic_dataset(8, 0.1, seed=0)
    save_corners_npz(tmp_path / "in.npz", observations)
    out = tmp_path / "out"
    assert main(["calibrate", "--corners", str(tmp_path / "in.npz"), "--compare-opencv", "--out", str(out)]) == 2
    assert "--setup camera-only" in json.loads((out / "metrics.json").read_text())["error"]
    assert main(["calibrate", "--corners", str(tmp_path / "in.npz"), "--setup", "camera-only", "--compare-opencv",
                 "--no-skew", "--out", str(out)]) == 0
    comparison = json.loads((out / "metrics.json").read_text())["opencv_comparison"]
    assert comparison["focal_length_max_difference_pct"] < 1e-3, comparison


def test_metrics_name_the_outlier_views_and_the_plot_is_written(tmp_path, capsys):
    """One view of camera 2 at 1 px noise (the others 0.1 px): metrics.json has the RMS of every
    camera and view, names that view as an outlier (RMS > 3 x the median view RMS), the run
    prints it, and view_rms.png is in the output folder."""
    observations, _, _ = make_synthetic_dataset(8, 0.1, seed=11)
    image_points = observations.image_points.copy()
    image_points[1, 3] += np.random.default_rng(11).standard_normal(image_points[1, 3].shape)
    observations = CalibrationObservations(observations.object_points, image_points, observations.image_size,
                                           observations.X_BG, view_names=[f"pose{i}" for i in range(8)],
                                           camera_names=["camera1", "camera2"])
    save_corners_npz(tmp_path / "in.npz", observations)
    out = tmp_path / "out"
    assert main(["calibrate", "--corners", str(tmp_path / "in.npz"), "--out", str(out)]) == 0
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["outlier_views"] == ["camera2/pose3"], metrics["view_rms_px"]
    assert sorted(metrics["view_rms_px"]) == ["camera1", "camera2"]
    assert len(metrics["view_rms_px"]["camera1"]) == 8 and metrics["view_rms_px"]["camera2"]["pose3"] > 1.2
    assert "3 x the median view RMS" in metrics["outlier_view_rule"] and metrics["undetermined_parameters"] == []
    assert metrics["view_rms_plot"] == "view_rms.png" and (out / "view_rms.png").stat().st_size > 5000
    err = capsys.readouterr().err
    assert "outlier views (view RMS > 3 x the median view RMS" in err and "camera2/pose3 1." in err, err


def test_std_check_prints_the_ratios(tmp_path, capsys):
    out = tmp_path / "std"
    assert main(["calibrate", "--montecarlo", "--std-check", "5", "--out", str(out)]) == 0
    err = capsys.readouterr().err
    assert "std check, cauchy loss with outliers, 5 draws: reported std / Monte Carlo spread" in err, err
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["std_check_draws"] == 5 and 0.2 < metrics["std_check_cauchy_rotation_ratio"] < 5
    document = json.loads((out / "std_check.json").read_text())
    assert set(document["cases"]) == {"cauchy", "linear_clean", "linear"} and len(document["parameter_names"]) == 28
