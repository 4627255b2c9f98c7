"""Tests of the per-view reprojection RMS report and its plot (vfdrake/calibration/report.py)."""
import numpy as np
import pytest

from vfdrake.calibration.montecarlo import outlier_observations
from vfdrake.calibration.observations import CalibrationObservations
from vfdrake.calibration.pipeline import calibrate, make_synthetic_dataset
from vfdrake.calibration.report import OUTLIER_VIEW_FACTOR, plot_view_rms, view_rms_report


def noisy_view(view=3, sigma_px=1.0, seed=11):
    """Thesis-like stereo data (0.1 px) with one view of camera 2 at 1 px noise."""
    observations, truth, _ = make_synthetic_dataset(8, 0.1, seed=seed)
    image_points = observations.image_points.copy()
    image_points[1, view] += sigma_px * np.random.default_rng(seed).standard_normal(image_points[1, view].shape)
    return CalibrationObservations(observations.object_points, image_points, observations.image_size,
                                   observations.X_BG, view_names=[f"pose{i}" for i in range(8)],
                                   camera_names=["camera1", "camera2"]), truth


def test_a_noisy_view_is_named_and_the_others_are_not(tmp_path):
    observations, _ = noisy_view()
    report = view_rms_report(calibrate(observations))
    assert report["outlier_views"] == ["camera2/pose3"], report["view_rms_px"]
    rms = report["view_rms_px"]
    assert 1.2 < rms["camera2"]["pose3"] < 1.6, f"1 px per coordinate: RMS ~1.41 px, got {rms['camera2']['pose3']}"
    others = [v for cam, views in rms.items() for name, v in views.items() if (cam, name) != ("camera2", "pose3")]
    assert len(others) == 15 and max(others) < 0.25, others
    assert np.isclose(report["outlier_view_threshold_px"], OUTLIER_VIEW_FACTOR * report["median_view_rms_px"])
    assert "3 x the median view RMS" in report["outlier_view_rule"]
    path = plot_view_rms(report, tmp_path / "view_rms.png")
    assert path.is_file() and path.stat().st_size > 5000


def test_the_outlier_case_without_rejection_names_camera_1s_second_view():
    corrupted, _ = outlier_observations(7)
    report = view_rms_report(calibrate(corrupted, loss="cauchy", f_scale_px=0.5, reject_outliers=False))
    assert report["outlier_views"] == ["cam1/view 1"], report["outlier_view_rms_px"]
    assert report["outlier_view_rms_px"]["cam1/view 1"] > 9.0


def test_a_view_a_camera_misses_is_none_not_an_outlier(tmp_path):
    observations, _ = noisy_view(sigma_px=0.0)
    image_points = observations.image_points.copy()
    image_points[0, 5] = np.nan
    partial = CalibrationObservations(observations.object_points, image_points, observations.image_size,
                                      observations.X_BG, view_names=observations.view_names,
                                      camera_names=observations.camera_names)
    report = view_rms_report(calibrate(partial))
    assert report["view_rms_px"]["camera1"]["pose5"] is None and report["outlier_views"] == []
    assert plot_view_rms(report, tmp_path / "plot.png").is_file()
