"""Tests of chessboard detection and the corner-order disambiguation (corners.py)."""
from pathlib import Path

import numpy as np
import pytest
import cv2

from vfdrake.calibration.corners import (candidate_orders, detect_chessboard_corners, largest_pattern_found,
                                         order_transform, render_chessboard_image, resolve_corner_order,
                                         resolve_orders_with_robot_poses)
from vfdrake.calibration.observations import ObservationFormatError
from vfdrake.calibration.pipeline import make_synthetic_dataset, synthetic_target_poses, thesis_like_rig
from vfdrake.camera import project_points
from vfdrake.geometry import invert_pose, transform_points

REAL_IMAGES = Path(__file__).resolve().parent / "data" / "opencv_stereo"  # OpenCV sample photographs


@pytest.fixture(scope="module")
def rendered_views():
    """The 8 thesis-like views of camera 1 at 320x240 (squares ~7 px) with intensity noise."""
    rig = thesis_like_rig()
    views = []
    for i, X_BT in enumerate(synthetic_target_poses(rig, 8)):
        X_CT = invert_pose(rig.X_BC[0]) @ X_BT
        image = render_chessboard_image(rig.truth.K[0], X_CT, rig.pattern, rig.square, rig.image_size,
                                        noise_std=0.01, rng=np.random.default_rng(i))
        truth = project_points(rig.truth.K[0], invert_pose(X_CT), rig.object_points)
        views.append((image, truth))
    return rig, views


def test_small_rendered_boards_are_found_with_subpixel_accuracy(rendered_views):
    rig, views = rendered_views
    errors = []
    for n, (image, truth) in enumerate(views):
        corners = detect_chessboard_corners(image, rig.pattern)
        assert corners is not None, f"view {n}: 8x6 board of ~7 px squares not found at 320x240"
        corners, _ = resolve_corner_order(corners, rig.pattern, predicted=truth)
        errors.append(np.linalg.norm(corners - truth, axis=1))
    rms = np.sqrt(np.mean(np.concatenate(errors) ** 2))
    assert rms < 0.15, f"corner RMS error {rms:.3f} px on rendered 320x240 boards"


def test_no_board_returns_none_and_bad_input_raises():
    blank = np.full((240, 320), 128, np.uint8)
    assert detect_chessboard_corners(blank, (8, 6)) is None
    with pytest.raises(ObservationFormatError, match="image"):
        detect_chessboard_corners(np.zeros((4, 4, 4, 4)), (8, 6))


def test_order_transform_is_the_board_symmetry():
    rig = thesis_like_rig()
    for perm in candidate_orders(rig.pattern):
        X = order_transform(rig.object_points, perm)
        assert np.allclose(transform_points(X, rig.object_points), rig.object_points[perm], atol=1e-12)
    assert len(candidate_orders((5, 5))) == 4 and len(candidate_orders((8, 6))) == 2


def test_prediction_and_image_rule_resolve_a_half_turn():
    rig = thesis_like_rig()
    observations, _, _ = make_synthetic_dataset(8, 0.0, seed=0)
    truth = observations.image_points[0, 0]
    flipped = truth[::-1]
    fixed, index = resolve_corner_order(flipped, rig.pattern, predicted=truth + 0.5)
    assert index == 1 and np.allclose(fixed, truth)
    first, _ = resolve_corner_order(truth, rig.pattern)
    second, _ = resolve_corner_order(flipped, rig.pattern)
    assert np.allclose(first, second), "image rule must give the same order for both detector orders"
    row = first.reshape(6, 8, 2)
    assert (row[:, -1] - row[:, 0]).mean(axis=0)[0] > 0, "first row must run left to right"
    # Camera 2 follows camera 1 of the same view whatever the board's orientation.
    cam2 = observations.image_points[1, 0]
    following, _ = resolve_corner_order(cam2[::-1], rig.pattern, reference=truth)
    assert np.allclose(following, cam2)


def test_robot_motion_fixes_random_half_turns_in_both_cameras():
    observations, _, _ = make_synthetic_dataset(8, 0.1, seed=1)
    rng = np.random.default_rng(1)
    scrambled = observations.image_points.copy()
    flips = rng.integers(0, 2, size=(2, 8))
    flips[0, 0] = 0
    for k in range(2):
        for i in range(8):
            if flips[k, i]:
                scrambled[k, i] = scrambled[k, i][::-1]
    fixed, choice = resolve_orders_with_robot_poses(scrambled, observations.object_points, (8, 6),
                                                    observations.X_BG, image_size=observations.image_size)
    # Without a prediction only the relative labels are observable: all views must agree, either
    # with the truth or all with its half turn (the same target frame for every view and camera).
    same = np.abs(fixed - observations.image_points).max(axis=(2, 3)) < 1.0
    turned = np.abs(fixed[:, :, ::-1] - observations.image_points).max(axis=(2, 3)) < 1.0
    assert same.all() or turned.all(), f"inconsistent labels: same {same.tolist()}, turned {turned.tolist()}"
    # The global choice keeps the detector's order for most views: with 2 of 16 turned, the truth.
    few = observations.image_points.copy()
    few[0, 3] = few[0, 3][::-1]
    few[1, 6] = few[1, 6][::-1]
    fixed, choice = resolve_orders_with_robot_poses(few, observations.object_points, (8, 6),
                                                    observations.X_BG, image_size=observations.image_size)
    assert np.abs(fixed - observations.image_points).max() < 1e-9, f"choices {choice.tolist()}"
    assert choice[0, 3] == 1 and choice[1, 6] == 1 and choice.sum() == 2


def test_real_photograph_corners():
    image = cv2.imread(str(REAL_IMAGES / "cam1" / "left01.jpg"), cv2.IMREAD_GRAYSCALE)
    corners = detect_chessboard_corners(image, (9, 6))
    assert corners is not None and corners.shape == (54, 2)
    grid = corners.reshape(6, 9, 2)
    spacing = np.linalg.norm(np.diff(grid, axis=1), axis=2)
    assert 15 < spacing.mean() < 60, f"implausible square size {spacing.mean():.1f} px"


@pytest.mark.parametrize("asked, expected", [((8, 6), (9, 6)), ((7, 6), (9, 6)), ((7, 5), (9, 6)), ((9, 6), None)])
def test_a_sub_grid_of_the_board_is_told_the_largest_grid_found(asked, expected):
    # findChessboardCorners "finds" 8x6 in a 9x6 board; the check names the real board.
    image = cv2.imread(str(REAL_IMAGES / "cam1" / "left02.jpg"), cv2.IMREAD_GRAYSCALE)
    assert detect_chessboard_corners(image, asked) is not None, f"{asked} not found at all"
    assert largest_pattern_found(image, asked) == expected, f"--pattern {asked[0]}x{asked[1]} on the 9x6 board"


def test_the_rendered_thesis_board_is_not_taken_for_a_larger_one(rendered_views):
    rig, views = rendered_views
    assert largest_pattern_found(views[0][0], rig.pattern) is None
