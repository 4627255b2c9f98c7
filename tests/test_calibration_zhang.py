"""Tests of Zhang's closed form (thesis 2.2, eqs. 2.1-2.4)."""
import numpy as np
import pytest

from vfdrake.calibration.observations import DegenerateViewsError, NotEnoughViewsError
from vfdrake.calibration.pipeline import make_synthetic_dataset
from vfdrake.calibration.zhang import (estimate_homography, extrinsics_from_homography,
                                       intrinsics_from_homographies, zhang_calibrate)
from vfdrake.camera import K_parameters, make_K, project_points
from vfdrake.geometry import invert_pose, make_pose, pose_error, rotation_from_rotvec


def _views(n=5, seed=0):
    rng = np.random.default_rng(seed)
    K = make_K(800.0, 780.0, 330.0, 235.0, gamma=2.5)
    grid = np.stack(np.meshgrid(np.arange(9), np.arange(6)), -1).reshape(-1, 2) * 0.03
    object_points = np.column_stack([grid, np.zeros(len(grid))])
    X_CT = []
    for _ in range(n):
        R = rotation_from_rotvec(rng.uniform(-0.6, 0.6, 3))
        X_CT.append(make_pose(R, [rng.uniform(-0.1, 0.1), rng.uniform(-0.1, 0.1), rng.uniform(0.6, 1.0)]))
    uv = np.array([project_points(K, invert_pose(X), object_points) for X in X_CT])
    return K, object_points, np.array(X_CT), uv


def test_homography_maps_board_points_exactly():
    K, object_points, X_CT, uv = _views(1)
    H = estimate_homography(object_points[:, :2], uv[0], refine=False)
    q = np.column_stack([object_points[:, :2], np.ones(len(object_points))]) @ H.T
    error = np.abs(q[:, :2] / q[:, 2:] - uv[0]).max()
    assert error < 1e-8, f"normalized DLT reprojects with {error} px error on exact data"


def test_noise_free_recovers_K_with_skew_and_extrinsics():
    K, object_points, X_CT, uv = _views(5)
    result = zhang_calibrate(object_points, uv, image_size=(640, 480), skew=True)
    assert np.allclose(result.K, K, atol=1e-6), f"K\n{result.K}\nexpected\n{K}"
    for i in range(5):
        dt, dr = pose_error(result.X_CT[i], X_CT[i])
        assert dt < 1e-9 and dr < 1e-5, f"view {i}: pose error {dt} m, {dr} deg"
    assert result.rms_px < 1e-6 and result.model == "skew"


def test_zero_skew_option_forces_gamma_zero():
    K, object_points, X_CT, uv = _views(5)
    result = zhang_calibrate(object_points, uv, image_size=(640, 480), skew=False)
    assert K_parameters(result.K)[2] == 0.0
    # The true camera has gamma = 2.5 px; forcing 0 must still give focal lengths within 1 %.
    assert abs(result.K[0, 0] / K[0, 0] - 1) < 0.01


def test_extrinsics_are_rotations_and_in_front():
    K, object_points, X_CT, uv = _views(3)
    H = estimate_homography(object_points[:, :2], uv[0] + np.random.default_rng(1).normal(0, 0.5, uv[0].shape))
    X = extrinsics_from_homography(K, -H)  # the sign of H is arbitrary
    R = X[:3, :3]
    assert np.allclose(R.T @ R, np.eye(3), atol=1e-12) and np.linalg.det(R) > 0
    assert X[2, 3] > 0, "target must lie in front of the camera"


def test_thesis_like_data_with_noise_is_close():
    observations, truth, _ = make_synthetic_dataset(8, sigma_px=0.1, seed=3)
    result = zhang_calibrate(observations.object_points, observations.image_points[0], observations.image_size)
    relative = abs(result.K[0, 0] / truth.K[0][0, 0] - 1)
    assert relative < 0.1, f"closed-form alpha off by {100 * relative:.1f} % on thesis-like data"


def test_errors_for_too_few_and_parallel_views():
    K, object_points, X_CT, uv = _views(2)
    with pytest.raises(NotEnoughViewsError, match="at least 3"):
        zhang_calibrate(object_points, uv, skew=True, camera_name="cam9")
    parallel = np.array([project_points(K, invert_pose(make_pose(np.eye(3), [0.01 * i, 0, 0.8])), object_points)
                         for i in range(4)])
    with pytest.raises(DegenerateViewsError):
        intrinsics_from_homographies([estimate_homography(object_points[:, :2], p) for p in parallel])


def test_implausible_intrinsics_are_named():
    from vfdrake.calibration.zhang import implausible_intrinsics

    assert implausible_intrinsics(make_K(800, 820, 160, 120), (320, 240)) is None
    assert "aspect" in implausible_intrinsics(make_K(800, 300, 160, 120))
    assert "principal point" in implausible_intrinsics(make_K(800, 820, 2400, 120), (320, 240))
    assert "skew" in implausible_intrinsics(make_K(800, 820, 160, 120, gamma=300))
