"""Tests of the corner coverage report and the undetermined-distortion warnings (diagnostics.py)."""
import numpy as np
import pytest

from vfdrake.calibration.diagnostics import corner_coverage, coverage_summary, undetermined_distortion_warnings
from vfdrake.calibration.observations import CalibrationEstimate, CalibrationObservations
from vfdrake.calibration.pipeline import calibrate, make_synthetic_dataset


@pytest.fixture(scope="module")
def thesis_views():
    observations, truth, _ = make_synthetic_dataset(8, 0.1, seed=0)
    return observations


def test_coverage_of_the_thesis_geometry_is_the_image_centre(thesis_views):
    # Issue 17: on the thesis geometry the corners cover u 91-226, v 60-178 of 320x240.
    coverage = corner_coverage(thesis_views)
    assert set(coverage) == {"cam1", "cam2"}
    camera2 = coverage["cam2"]
    assert camera2["corners"] == 8 * 48
    assert camera2["u_range_px"] == pytest.approx([90.9, 226.4], abs=0.1), camera2["u_range_px"]
    assert camera2["v_range_px"] == pytest.approx([60.2, 177.6], abs=0.1), camera2["v_range_px"]
    for name, c in coverage.items():
        assert 0.12 < c["hull_fraction"] < 0.17, (
            f"{name}: hull covers {100 * c['hull_fraction']:.1f} % (measured 14-15 %)")
    lines = coverage_summary(coverage, thesis_views.image_size)
    assert lines[1].startswith("cam2: corners cover 14 % of the 320x240 image (u 91-226, v 60-178 px)"), lines[1]


def test_hull_fraction_of_a_known_square_and_of_a_line():
    square = np.array([[0.0, 0.0], [160.0, 0.0], [0.0, 120.0], [160.0, 120.0]])
    line = np.array([[0.0, 0.0], [10.0, 10.0], [20.0, 20.0], [30.0, 30.0]])
    image_points = np.stack([square[None], line[None]])  # (2 cameras, 1 view, 4 corners, 2)
    image_points = np.concatenate([image_points, image_points + 1.0, image_points + 2.0], axis=1)  # 3 views
    object_points = np.column_stack([[0, 1, 0, 1], [0, 0, 1, 1], np.zeros(4)]).astype(float)
    observations = CalibrationObservations(object_points=object_points, image_points=image_points,
                                           image_size=(320, 240), setup="camera-only")
    coverage = corner_coverage(observations)
    # The three shifted squares' hull: 162 x 122 px less two 2 x 2 px corner triangles.
    assert coverage["cam1"]["hull_fraction"] == pytest.approx((162.0 * 122.0 - 4.0) / (320 * 240))
    assert coverage["cam2"]["hull_fraction"] == 0.0, "collinear corners cover no area"
    assert coverage["cam1"]["u_range_px"] == [0.0, 162.0]


def test_k2_of_the_thesis_geometry_is_reported_undetermined(thesis_views):
    # No distortion in the data, (k1, k2) free: the centre-only views cannot tell k2 from 0.
    result = calibrate(thesis_views, distortion="radial")
    warnings = undetermined_distortion_warnings(result.final, result.std, list(thesis_views.camera_names))
    assert any(w.startswith("cam1: k2 not determined by these views: ") for w in warnings), warnings
    assert not any(" p1 " in w for w in warnings), "p1 was not estimated: no warning for it"


def test_determined_and_unestimated_coefficients_give_no_warning():
    estimate = CalibrationEstimate(setup="camera-only", K=[np.eye(3)],
                                   dist=[np.array([-0.29, 0.1, 0.0, 0.0, 0.5])], X_C1C=np.eye(4)[None])
    std = {"cam1_k1": 0.002, "cam1_k2": 0.008}  # k3 = 0.5 held fixed: no std, no warning
    assert undetermined_distortion_warnings(estimate, std) == []
    std.update({"cam1_k2": 0.06, "cam1_p1": float("inf")})
    warnings = undetermined_distortion_warnings(estimate, std)
    assert [w.split(":")[1].strip() for w in warnings] == ["k2 not determined by these views",
                                                           "p1 not determined by these views"]
    assert "0.1 +- 0.06" in warnings[0], warnings[0]
    # The example, -56 +- 33, is within 2 std of 0.
    estimate.dist = [np.array([0.0, -56.0])]
    assert len(undetermined_distortion_warnings(estimate, {"cam1_k2": 33.0})) == 1
