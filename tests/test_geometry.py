"""Pose and rotation checks of vfdrake/geometry.py: what is accepted and how a bad pose is named."""
import numpy as np
import pytest

import vfdrake.geometry as g
from vfdrake.errors import BadInputError
from vfdrake.geometry import check_pose, check_rotation, make_pose, orthonormalize, rotation_from_rotvec


def random_pose(rng):
    return make_pose(rotation_from_rotvec(rng.normal(size=3)), rng.normal(size=3))


def test_rigid_poses_pass_and_come_back_as_float_arrays():
    rng = np.random.default_rng(0)
    for _ in range(20):
        X = random_pose(rng)
        assert np.array_equal(check_pose(X.tolist(), "X"), X)


@pytest.mark.parametrize("damage, expected", [
    (lambda X: X.__setitem__((slice(0, 3), slice(0, 3)), 1.01 * X[:3, :3]),
     r"non-rigid pose: max \|R\^T R - I\| = 0\.02"),
    (lambda X: X.__setitem__((slice(0, 3), 0), -X[:3, 0]), r"det R = -1"),
    (lambda X: X.__setitem__((1, 3), np.nan), "NaN or infinite"),
    (lambda X: X.__setitem__((3, 0), 0.5), r"last row must be \[0, 0, 0, 1\]"),
])
def test_bad_poses_are_named_with_the_measured_problem(damage, expected):
    X = random_pose(np.random.default_rng(1))
    damage(X)
    with pytest.raises(ValueError, match=rf"^calibration\.yaml: X_BC1: .*{expected}"):
        check_pose(X, "calibration.yaml: X_BC1")


def test_wrong_shape_and_error_type():
    with pytest.raises(BadInputError, match=r"X_GT: expected a 4x4 pose, got shape \(3, 4\)"):
        check_pose(np.eye(4)[:3], "X_GT", error=BadInputError)
    with pytest.raises(BadInputError, match="expected a 4x4 pose of numbers"):
        check_pose([["a"] * 4] * 4, "X_GT", error=BadInputError)


def test_rotation_tolerance_separates_print_rounding_from_a_wrong_matrix():
    R = rotation_from_rotvec([0.3, -0.2, 0.5])
    rounded = np.round(R, 7)
    assert np.array_equal(check_rotation(rounded, "R", tol=1e-5), rounded)
    with pytest.raises(ValueError, match="R: rotation part is not orthonormal"):
        check_rotation(rounded, "R", tol=1e-9)
    with pytest.raises(ValueError, match="expected a 3x3 rotation"):
        check_rotation(np.eye(4), "R")


def test_orthonormalize_returns_the_nearest_rotation_never_a_reflection():
    R = rotation_from_rotvec([0.3, -0.2, 0.5])
    noisy = R + np.random.default_rng(3).normal(0, 1e-3, (3, 3))
    fixed = orthonormalize(noisy)
    np.testing.assert_allclose(fixed.T @ fixed, np.eye(3), atol=1e-14)
    assert np.abs(fixed - R).max() < 3e-3
    # diag(3, 2, -1) has det < 0: the nearest rotation (Kabsch, det forced to +1) is the identity,
    # the nearest orthogonal matrix diag(1, 1, -1) is a reflection.
    np.testing.assert_allclose(orthonormalize(np.diag([3.0, 2.0, -1.0])), np.eye(3), atol=1e-15)
    M = R @ np.diag([3.0, 2.0, -1.0])
    np.testing.assert_allclose(orthonormalize(M), R, atol=1e-14)
    assert np.linalg.det(orthonormalize(M)) == pytest.approx(1.0, abs=1e-14)


# ------------------------------------------------------------------------------ the homography solver
def _board_views(count, seed, sigma_px, as_float32=True):
    """A 9x6 board (25 mm squares) seen from ``count`` random poses 0.6-1 m away; the image points
    with white noise, rounded to float32 (what cv2.findHomography computes with, so both solvers
    get the same numbers) unless ``as_float32`` is False."""
    import vfdrake.camera as camera
    K = camera.make_K(850.0, 845.0, 159.5, 119.5)
    board = (np.stack(np.meshgrid(np.arange(9), np.arange(6)), -1).reshape(-1, 2) * 0.025).astype(np.float32)
    board = board.astype(float)
    rng = np.random.default_rng(seed)
    for _ in range(count):
        X_CT = g.make_pose(g.rotation_from_rotvec(rng.uniform(-0.5, 0.5, 3)),
                           [rng.uniform(-0.1, 0.0), rng.uniform(-0.1, 0.0), rng.uniform(0.6, 1.0)])
        uv = camera.project_points(K, g.invert_pose(X_CT), np.column_stack([board, np.zeros(len(board))]))
        uv = uv + rng.normal(0.0, sigma_px, uv.shape)
        yield board, uv.astype(np.float32).astype(float) if as_float32 else uv


def test_homography_on_exact_data_is_exact_and_equals_opencvs():
    import cv2
    # Four correspondences in general position determine H exactly (cv2 fits them without refinement).
    source = np.array([[0.0, 0.0], [0.5, 0.0], [0.5, 0.25], [0.0, 0.375]])
    target = np.array([[100.0, 80.0], [220.5, 90.25], [210.0, 170.0], [95.5, 160.125]])
    H_cv, _ = cv2.findHomography(source, target, 0)
    probe = np.random.default_rng(0).uniform(-0.1, 0.6, (20, 2))
    for refine in (False, True):
        H = g.fit_homography(source, target, refine=refine)
        assert np.abs(g.apply_homography(H, source) - target).max() < 1e-9, "the four points are not reproduced"
        difference = np.abs(g.apply_homography(H, probe) - g.apply_homography(H_cv, probe)).max()
        assert difference < 1e-9, f"refine={refine}: {difference:.1e} px from cv2.findHomography"
        assert abs(np.linalg.norm(H) - 1.0) < 1e-12
    # A whole board seen in perspective, noise-free (in float64, which OpenCV would round to float32):
    # reprojected exactly, with and without the refinement.
    for board, uv in _board_views(3, seed=2, sigma_px=0.0, as_float32=False):
        for refine in (False, True):
            error = np.abs(g.apply_homography(g.fit_homography(board, uv, refine=refine), board) - uv).max()
            assert error < 1e-9, f"refine={refine}: exact corners reprojected {error:.1e} px off"


def test_refined_homography_on_noisy_data_is_opencvs_and_fits_at_least_as_well():
    """0.5 px noise on 54 corners, 10 views: the refined H maps the board within 2e-5 px of
    cv2.findHomography(..., 0)'s (measured up to 8e-6 px) at a cost no higher than OpenCV's; the plain
    DLT (the algebraic, not the geometric, least squares) lies ~1e-2 px away."""
    import cv2
    for board, uv in _board_views(10, seed=1, sigma_px=0.5):
        H_cv, _ = cv2.findHomography(board, uv, 0)
        H = g.fit_homography(board, uv, refine=True)
        difference = np.abs(g.apply_homography(H, board) - g.apply_homography(H_cv, board)).max()
        assert difference < 2e-5, f"{difference:.1e} px from cv2.findHomography"
        cost, cost_cv = (np.sum((g.apply_homography(h, board) - uv) ** 2) for h in (H, H_cv))
        assert cost <= cost_cv + 1e-9, f"sum of squares {cost:.9f} above OpenCV's {cost_cv:.9f} px^2"
        dlt = np.abs(g.apply_homography(g.fit_homography(board, uv), board) - g.apply_homography(H_cv, board)).max()
        assert 1e-3 < dlt < 0.1, f"the DLT alone {dlt:.1e} px from the geometric optimum"


def test_homography_bad_input_names_the_problem_with_the_callers_error():
    class ViewError(ValueError):
        pass
    square = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
    line = np.column_stack([np.arange(5.0), 2.0 * np.arange(5.0)])
    for source, target, match in ((square[:3], square[:3], "at least 4"), (square, square[:3], "shape"),
                                  (square, np.full((4, 2), np.nan), "finite"), (line, line, "degenerate"),
                                  (square, np.zeros((4, 2)), "degenerate")):
        with pytest.raises(ViewError, match=match):
            g.fit_homography(source, target, error=ViewError)
    H, degenerate = g.fit_homography_batch(square, np.stack([square * 2.0, np.zeros((4, 2))]))
    assert degenerate.tolist() == [False, True] and H.shape == (2, 3, 3)
