"""Tests of Tsai-Lenz AX = XB and the hand-target / hand-eye wrappers (thesis eqs. 2.5-2.7)."""
import numpy as np
import pytest

from vfdrake.calibration.hand_target import (check_rotation_diversity, eye_in_hand_calibration,
                                             eye_to_hand_calibration, tsai_lenz)
from vfdrake.calibration.observations import NotEnoughViewsError, RankDeficientPosesError
from vfdrake.geometry import invert_pose, make_pose, pose_error, rotation_from_rotvec


def _random_pose(rng, scale=0.5, angle=None):
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    angle = rng.uniform(0.2, 3.0) if angle is None else angle
    return make_pose(rotation_from_rotvec(axis * angle), rng.normal(size=3) * scale)


@pytest.mark.parametrize("angle", [0.3, 2.0, np.pi - 1e-6, np.pi])
def test_tsai_lenz_exact_including_half_turns(angle):
    rng = np.random.default_rng(1)
    X = _random_pose(rng, 0.2, angle)
    B = np.array([_random_pose(rng) for _ in range(5)])
    A = np.array([X @ b @ invert_pose(X) for b in B])
    dt, dr = pose_error(tsai_lenz(A, B), X)
    assert dt < 1e-9 and dr < 1e-5, f"X rotated {np.degrees(angle):.1f} deg: error {dt} m, {dr} deg"


def test_eye_to_hand_and_eye_in_hand_recover_truth():
    rng = np.random.default_rng(2)
    X_GT, X_BC = _random_pose(rng, 0.1), _random_pose(rng, 1.5)
    X_BG = np.array([_random_pose(rng) for _ in range(6)])
    X_CT = np.array([invert_pose(X_BC) @ X @ X_GT for X in X_BG])
    gt, bc = eye_to_hand_calibration(X_CT, X_BG)
    assert max(pose_error(gt, X_GT)[0], pose_error(bc, X_BC)[0]) < 1e-9
    X_GC, X_BT = _random_pose(rng, 0.1), _random_pose(rng, 1.0)
    X_CT = np.array([invert_pose(X_GC) @ invert_pose(X) @ X_BT for X in X_BG])
    gc, bt = eye_in_hand_calibration(X_CT, X_BG)
    assert pose_error(gc, X_GC)[0] < 1e-9 and pose_error(bt, X_BT)[1] < 1e-5


def test_noisy_camera_poses_give_close_estimate():
    rng = np.random.default_rng(3)
    X_GT, X_BC = _random_pose(rng, 0.1), _random_pose(rng, 1.5)
    X_BG = np.array([_random_pose(rng) for _ in range(10)])
    X_CT = []
    for X in X_BG:
        noise = make_pose(rotation_from_rotvec(rng.normal(0, 1e-3, 3)), rng.normal(0, 1e-3, 3))
        X_CT.append(invert_pose(X_BC) @ X @ X_GT @ noise)
    gt, _ = eye_to_hand_calibration(np.array(X_CT), X_BG)
    dt, dr = pose_error(gt, X_GT)
    assert dt < 0.01 and dr < 0.5, f"1 mrad / 1 mm noise gave {1000 * dt:.1f} mm, {dr:.2f} deg"


def test_rotations_about_one_axis_are_rank_deficient():
    rng = np.random.default_rng(4)
    X_GT, X_BC = _random_pose(rng, 0.1), _random_pose(rng, 1.5)
    X_BG = np.array([make_pose(rotation_from_rotvec([0, 0, a]), rng.normal(size=3)) for a in (0, 0.4, 0.9, 1.3)])
    X_CT = np.array([invert_pose(X_BC) @ X @ X_GT for X in X_BG])
    with pytest.raises(RankDeficientPosesError, match="rotation diversity"):
        eye_to_hand_calibration(X_CT, X_BG)
    translations_only = np.array([make_pose(np.eye(3), rng.normal(size=3)) for _ in range(4)])
    with pytest.raises(RankDeficientPosesError, match="fewer than 2|0 relative"):
        check_rotation_diversity(np.array([X[:3, :3] for X in translations_only]))


def test_fewer_than_three_views_is_an_error():
    rng = np.random.default_rng(5)
    X_BG = np.array([_random_pose(rng) for _ in range(2)])
    with pytest.raises(NotEnoughViewsError, match="at least 3"):
        eye_to_hand_calibration(X_BG, X_BG)


def _eye_in_hand_views(seed, rotation_noise_deg=0.0, translation_noise_m=0.0, views=10):
    rng = np.random.default_rng(seed)
    X_GC, X_BT = _random_pose(rng, 0.1), _random_pose(rng, 1.0)
    X_BG = np.array([_random_pose(rng) for _ in range(views)])
    X_CT = np.array([invert_pose(X_GC) @ invert_pose(X) @ X_BT @ make_pose(
        rotation_from_rotvec(rng.normal(0, np.radians(rotation_noise_deg), 3) if rotation_noise_deg else np.zeros(3)),
        rng.normal(0, translation_noise_m, 3) if translation_noise_m else np.zeros(3)) for X in X_BG])
    return X_GC, X_BG, X_CT


def _opencv_tsai(X_BG, X_CT):
    import cv2
    R, t = cv2.calibrateHandEye([X[:3, :3] for X in X_BG], [X[:3, 3] for X in X_BG],
                                [X[:3, :3] for X in X_CT], [X[:3, 3] for X in X_CT], method=cv2.CALIB_HAND_EYE_TSAI)
    return make_pose(R, t.ravel())


def test_tsai_lenz_equals_opencvs_tsai_on_exact_motions():
    """cv2.calibrateHandEye(CALIB_HAND_EYE_TSAI) on the same eye-in-hand motions gives the same X_GC."""
    X_GC, X_BG, X_CT = _eye_in_hand_views(5)
    ours, _ = eye_in_hand_calibration(X_CT, X_BG)
    dt, dr = pose_error(ours, _opencv_tsai(X_BG, X_CT))
    assert dt < 1e-9 and dr < 1e-5, f"ours vs OpenCV's Tsai: {dt:.1e} m, {dr:.1e} deg"


def test_tsai_lenz_is_no_worse_than_opencvs_on_noisy_motions():
    """20 seeded rigs, camera poses with 0.05 deg / 0.5 mm noise: our Tsai-Lenz (every pair of
    views, the half-turn re-solves) against OpenCV's on the same motions. Measured:
    ours 0.61 mm / 0.032 deg mean error, OpenCV 0.88 mm / 0.043 deg."""
    ours, opencv = [], []
    for seed in range(20):
        X_GC, X_BG, X_CT = _eye_in_hand_views(100 + seed, 0.05, 0.0005)
        ours.append(pose_error(eye_in_hand_calibration(X_CT, X_BG)[0], X_GC))
        opencv.append(pose_error(_opencv_tsai(X_BG, X_CT), X_GC))
    ours, opencv = np.mean(ours, axis=0), np.mean(opencv, axis=0)
    assert np.all(ours <= 0.8 * opencv), (
        f"mean X_GC error ours {1000 * ours[0]:.2f} mm / {ours[1]:.3f} deg, OpenCV's Tsai "
        f"{1000 * opencv[0]:.2f} mm / {opencv[1]:.3f} deg")
    assert ours[0] < 0.0007 and ours[1] < 0.036, f"ours {1000 * ours[0]:.2f} mm / {ours[1]:.3f} deg"
