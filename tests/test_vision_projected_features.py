"""Tests of vfdrake/vision/projected_features.py: the projection with its visibility test, the
windowed association on projected points and the blobs of a projected frame."""
import numpy as np
import pytest

from vfdrake.camera import make_K
from vfdrake.vision.projected_features import (POINT_REASON_BAD_PREDICTION, POINT_REASON_NONE_IN_WINDOW,
                                               POINT_REASON_OK, blobs_from_points, noisy_measurement,
                                               points_in_windows, project_features)

K = make_K(816.0, 854.0, 159.5, 119.5)


def test_a_dot_is_seen_up_to_the_view_angle_and_a_sphere_from_anywhere():
    p_W = np.array([[0.0, 0.0, 1.5]] * 3)
    angle = np.radians([70.0, 80.0, 0.0])
    n_W = np.column_stack([np.sin(angle), np.zeros(3), -np.cos(angle)])
    n_W[2] = np.nan
    uv, radius_px, visible = project_features(K, None, np.eye(4), p_W, n_W, 0.008, (320, 240),
                                              max_view_angle_deg=75.0)
    np.testing.assert_array_equal(visible, [True, False, True], err_msg="the facing test at 75 deg")
    np.testing.assert_allclose(uv[0], K[:2, 2])
    assert np.isnan(uv[1]).all() and np.isnan(radius_px[1])


def test_the_windowed_association_takes_the_nearest_point_inside_the_window():
    measurement = np.array([[100.0, 100.0, 4.0], [104.0, 100.0, 4.0], [np.nan, np.nan, np.nan], [150.0, 50.0, 4.0]])
    result = points_in_windows(measurement, [[103.2, 100.4], [120.0, 100.0], [np.nan, 1.0], [157.4, 50.0]], 15)
    np.testing.assert_allclose(result.uv[0], [104.0, 100.0])
    np.testing.assert_array_equal(result.valid, [True, False, False, True])
    assert result.reasons == [POINT_REASON_OK, POINT_REASON_NONE_IN_WINDOW, POINT_REASON_BAD_PREDICTION,
                              POINT_REASON_OK]


def test_the_blobs_of_a_projected_frame_are_its_visible_dots():
    measurement = np.array([[10.0, 20.0, 4.0], [np.nan] * 3, [30.5, 40.5, 3.0]])
    blobs = blobs_from_points(measurement.ravel())
    np.testing.assert_allclose(blobs.uv, [[10.0, 20.0], [30.5, 40.5]])
    np.testing.assert_array_equal(blobs.area, [50, 28])


def test_the_noisy_measurement_keeps_invisible_points_invalid():
    uv = np.array([[1.0, 2.0], [np.nan, np.nan]])
    m = noisy_measurement(uv, [3.0, np.nan], 0.1, np.random.default_rng(0))
    assert np.isfinite(m[0]).all() and np.isnan(m[1]).all()
    assert m[0, 2] == pytest.approx(3.0)


def _occluders(kind, size, xyz):
    from vfdrake.vision.projected_features import Occluders
    X = np.eye(4)
    X[:3, 3] = xyz
    return Occluders(X[None], np.array([kind]), np.array([size], float))


@pytest.mark.parametrize("kind, size", [(0, [0.05, 0.05, 0.01]), (1, [0.05, 0.05, 0.01]), (2, [0.05, 0.0, 0.0])])
def test_a_shape_between_the_dot_and_the_camera_hides_it(kind, size):
    from vfdrake.vision.projected_features import occluded
    p_W = np.array([[0.0, 0.0, 1.5], [0.3, 0.0, 1.5], [0.0, 0.0, 0.5]])   # behind, beside, in front of the shape
    blocked = occluded(p_W, [0.0, 0.0, 0.0], _occluders(kind, size, [0.0, 0.0, 1.0]))
    np.testing.assert_array_equal(blocked, [True, False, False], err_msg=f"shape kind {kind}")


def test_a_dot_on_its_own_carrier_is_not_hidden_by_it():
    from vfdrake.vision.projected_features import occluded
    box = _occluders(0, [0.05, 0.05, 0.01], [0.0, 0.0, 1.51])       # the dot lies on its face z = 1.5
    p_W = np.array([[0.0, 0.0, 1.5]])
    assert not occluded(p_W, [0.3, 0.0, 0.0], box)[0], "the carrier hid its own dot"
    uv, _, visible = project_features(K, None, np.eye(4), p_W, [[0.0, 0.0, -1.0]], 0.008, (320, 240),
                                      occluders=_occluders(2, [0.02, 0, 0], [0.0, 0.0, 1.0]))
    assert not visible[0] and np.isnan(uv).all(), "project_features ignores an occluder"
