"""Tests of the observation container's validation (errors name the field)."""
import numpy as np
import pytest

from vfdrake.calibration.observations import CalibrationObservations, ObservationFormatError
from vfdrake.calibration.pipeline import make_synthetic_dataset


def test_valid_observations_and_subsets():
    observations, _, _ = make_synthetic_dataset(8, 0.0, seed=0)
    assert (observations.num_cameras, observations.num_views, observations.num_corners) == (2, 8, 48)
    subset = observations.subset([0, 2, 4])
    assert subset.num_views == 3 and np.allclose(subset.X_BG, observations.X_BG[[0, 2, 4]])
    assert observations.cameras([1]).camera_names == ["cam2"]


@pytest.mark.parametrize("change,match", [
    (dict(object_points=np.zeros((48, 2))), "object_points"),
    (dict(image_points=np.zeros((2, 8, 47, 2))), "47 corners"),
    (dict(image_size=(320,)), "image_size"),
    (dict(setup="robot"), "setup"),
    (dict(X_BG=np.tile(np.eye(4), (7, 1, 1))), "7 robot poses"),
    (dict(X_BG=None), "needs robot poses"),
])
def test_bad_fields_are_named(change, match):
    observations, _, _ = make_synthetic_dataset(8, 0.0, seed=0)
    fields = dict(object_points=observations.object_points, image_points=observations.image_points,
                  image_size=observations.image_size, X_BG=observations.X_BG, setup="eye-to-hand")
    fields.update(change)
    with pytest.raises(ObservationFormatError, match=match):
        CalibrationObservations(**fields)


def test_non_rigid_robot_pose_is_named():
    observations, _, _ = make_synthetic_dataset(4, 0.0, seed=0)
    X_BG = observations.X_BG.copy()
    X_BG[2, 0, 0] = 2.0
    with pytest.raises(ValueError, match=r"X_BG\[2\]"):
        CalibrationObservations(observations.object_points, observations.image_points, (320, 240), X_BG)
