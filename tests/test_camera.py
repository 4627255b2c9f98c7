"""Tests of vfdrake.camera: the pinhole model with lens distortion (thesis Appendix A, eq. A.1;
OpenCV's 5-coefficient model [k1, k2, p1, p2, k3])."""
import cv2
import numpy as np
import pytest

from vfdrake.camera import (K_from_drake_intrinsics, distort_normalized, distort_pixels, distortion_coefficients,
                            distortion_max_displacement_px, drake_intrinsics_from_K, has_distortion, make_K,
                            normalize_pixels, project_points, undistort_normalized, undistort_pixels)
from vfdrake.geometry import make_pose, rotation_from_rotvec

K = make_K(850.0, 845.0, 159.5, 119.5)
DIST = (-0.25, 0.08)
#: A full 5-coefficient lens (radial, tangential and k3), of the size of a real 1/3" lens.
DIST5 = (-0.25, 0.1, 5e-4, -5e-4, 0.02)
UNDISTORT_CRITERIA = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-15)


def points_in_view(rng, count=50):
    """Points 1.5-2.5 m in front of a camera at the origin, up to ~0.4 rad off its axis."""
    z = rng.uniform(1.5, 2.5, count)
    return np.column_stack([rng.uniform(-0.4, 0.4, count) * z, rng.uniform(-0.3, 0.3, count) * z, z])


def test_projection_with_distortion_matches_opencv():
    # OpenCV's model with (k1, k2, p1, p2, k3) = (k1, k2, 0, 0, 0): x_d = x (1 + k1 r^2 + k2 r^4).
    rng = np.random.default_rng(0)
    X_WC = make_pose(rotation_from_rotvec([0.1, -0.2, 0.05]), [0.3, -0.1, 0.2])
    p_W = points_in_view(rng) @ X_WC[:3, :3].T + X_WC[:3, 3]
    X_CW = np.linalg.inv(X_WC)
    expected, _ = cv2.projectPoints(p_W, cv2.Rodrigues(X_CW[:3, :3])[0], X_CW[:3, 3], K,
                                    np.array([DIST[0], DIST[1], 0.0, 0.0, 0.0]))
    np.testing.assert_allclose(project_points(K, X_WC, p_W, DIST), expected.reshape(-1, 2), rtol=0, atol=1e-9,
                               err_msg="project_points must match cv2.projectPoints")


def test_distortion_is_the_written_out_polynomial_and_undistortion_inverts_it():
    rng = np.random.default_rng(1)
    xn = rng.uniform(-0.4, 0.4, (50, 2))
    r2 = np.sum(xn ** 2, axis=1, keepdims=True)
    np.testing.assert_allclose(distort_normalized(xn, DIST), xn * (1 + DIST[0] * r2 + DIST[1] * r2 ** 2),
                               rtol=1e-15, atol=0)
    np.testing.assert_allclose(undistort_normalized(distort_normalized(xn, DIST), DIST), xn, rtol=0, atol=1e-10,
                               err_msg="20 fixed-point iterations must invert the distortion at r < 0.6")
    expected = cv2.undistortPoints(distort_normalized(xn, DIST).reshape(-1, 1, 2), np.eye(3),
                                   np.array([DIST[0], DIST[1], 0.0, 0.0, 0.0]),
                                   criteria=(cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-15))
    np.testing.assert_allclose(undistort_normalized(distort_normalized(xn, DIST), DIST), expected.reshape(-1, 2),
                               rtol=0, atol=1e-9, err_msg="undistortion must agree with cv2.undistortPoints")


def test_normalize_pixels_is_K_inverse_with_skew():
    rng = np.random.default_rng(2)
    K_skew = make_K(830.0, 840.0, 155.0, 125.0, gamma=2.5)
    uv = rng.uniform([0, 0], [320, 240], (20, 2))
    expected = np.linalg.solve(K_skew, np.column_stack([uv, np.ones(20)]).T).T[:, :2]
    np.testing.assert_allclose(normalize_pixels(K_skew, uv), expected, rtol=0, atol=1e-14)
    np.testing.assert_allclose(normalize_pixels(K_skew, expected @ K_skew[:2, :2].T + K_skew[:2, 2]), expected,
                               rtol=0, atol=1e-14, err_msg="normalize_pixels must invert the pixel map")


def test_drake_intrinsics_shift_the_principal_point_by_half_a_pixel():
    # Drake puts pixel centres at i + 0.5, OpenCV at i: cx_drake = u0 + 0.5.
    K_cv = K_from_drake_intrinsics(850.0, 845.0, 160.0, 120.0)
    np.testing.assert_array_equal(K_cv, make_K(850.0, 845.0, 159.5, 119.5))
    assert drake_intrinsics_from_K(K_cv) == pytest.approx((850.0, 845.0, 160.0, 120.0), abs=1e-12)
    with pytest.raises(ValueError, match="skew"):
        drake_intrinsics_from_K(make_K(850.0, 845.0, 159.5, 119.5, gamma=1.0))


def camera_pose_and_points(seed):
    rng = np.random.default_rng(seed)
    X_WC = make_pose(rotation_from_rotvec([0.1, -0.2, 0.05]), [0.3, -0.1, 0.2])
    return X_WC, points_in_view(rng) @ X_WC[:3, :3].T + X_WC[:3, 3]


@pytest.mark.parametrize("dist", [DIST5, DIST5[:4], (0.0, 0.0, 1e-3, 2e-3), (0.3, -0.2, 0.0, 0.0, 0.5)])
def test_projection_with_the_full_model_matches_opencv(dist):
    X_WC, p_W = camera_pose_and_points(3)
    X_CW = np.linalg.inv(X_WC)
    expected, _ = cv2.projectPoints(p_W, cv2.Rodrigues(X_CW[:3, :3])[0], X_CW[:3, 3], K, np.array(dist, float))
    np.testing.assert_allclose(project_points(K, X_WC, p_W, dist), expected.reshape(-1, 2), rtol=0, atol=1e-9,
                               err_msg=f"project_points must match cv2.projectPoints for dist {dist}")


def test_fewer_coefficients_mean_the_rest_are_zero_and_none_is_a_pinhole():
    assert distortion_coefficients([-0.2, 0.1]).tolist() == [-0.2, 0.1, 0.0, 0.0, 0.0]
    assert distortion_coefficients(None).tolist() == [0.0] * 5 == distortion_coefficients([]).tolist()
    assert not has_distortion(None) and not has_distortion([]) and not has_distortion(np.zeros(5))
    assert has_distortion([0.0, 0.0, 1e-4])
    xn = np.random.default_rng(4).uniform(-0.3, 0.3, (20, 2))
    np.testing.assert_array_equal(distort_normalized(xn, [-0.2, 0.1]), distort_normalized(xn, [-0.2, 0.1, 0, 0, 0]))
    np.testing.assert_array_equal(distort_normalized(xn, None), xn)
    np.testing.assert_array_equal(undistort_normalized(xn, []), xn)
    with pytest.raises(ValueError, match="at most 5 coefficients"):
        distortion_coefficients([0.1] * 6)
    with pytest.raises(ValueError, match="finite"):
        distortion_coefficients([np.nan])


def test_tangential_and_k3_terms_are_the_written_out_polynomial():
    k1, k2, p1, p2, k3 = DIST5
    xn = np.random.default_rng(5).uniform(-0.4, 0.4, (50, 2))
    x, y = xn.T
    r2 = x * x + y * y
    radial = 1 + k1 * r2 + k2 * r2 ** 2 + k3 * r2 ** 3
    expected = np.column_stack([x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x),
                                y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y])
    np.testing.assert_allclose(distort_normalized(xn, DIST5), expected, rtol=1e-14, atol=1e-16)


def test_undistortion_inverts_the_full_model_and_agrees_with_opencv():
    xn = np.random.default_rng(6).uniform(-0.4, 0.4, (200, 2))
    xd = distort_normalized(xn, DIST5)
    np.testing.assert_allclose(undistort_normalized(xd, DIST5), xn, rtol=0, atol=1e-10,
                               err_msg="20 fixed-point iterations must invert the distortion at r < 0.6")
    expected = cv2.undistortPoints(xd.reshape(-1, 1, 2), np.eye(3), np.array(DIST5), criteria=UNDISTORT_CRITERIA)
    np.testing.assert_allclose(undistort_normalized(xd, DIST5), expected.reshape(-1, 2), rtol=0, atol=1e-9,
                               err_msg="undistortion must agree with cv2.undistortPoints")


def test_pixels_in_pixels_out_agree_with_opencv_and_round_trip():
    uv = np.random.default_rng(7).uniform([0, 0], [319, 239], (200, 2))
    # distort_pixels: the ideal pixel's ray projected with the lens (cv2.projectPoints of K^-1 uv).
    rays = np.column_stack([normalize_pixels(K, uv), np.ones(len(uv))])
    expected, _ = cv2.projectPoints(rays, np.zeros(3), np.zeros(3), K, np.array(DIST5))
    np.testing.assert_allclose(distort_pixels(K, DIST5, uv), expected.reshape(-1, 2), rtol=0, atol=1e-9)
    # undistort_pixels: cv2.undistortPoints back into pixels (P = K).
    raw = distort_pixels(K, DIST5, uv)
    expected = cv2.undistortPoints(raw.reshape(-1, 1, 2), K, np.array(DIST5), P=K, criteria=UNDISTORT_CRITERIA)
    np.testing.assert_allclose(undistort_pixels(K, DIST5, raw), expected.reshape(-1, 2), rtol=0, atol=1e-7)
    np.testing.assert_allclose(undistort_pixels(K, DIST5, raw), uv, rtol=0, atol=1e-8)
    K_skew = make_K(830.0, 840.0, 155.0, 125.0, gamma=2.5)
    np.testing.assert_allclose(undistort_pixels(K_skew, DIST5, distort_pixels(K_skew, DIST5, uv)), uv, rtol=0,
                               atol=1e-8, err_msg="the round trip honours the skew")
    # No distortion: the identity, NaN rows stay NaN.
    np.testing.assert_array_equal(distort_pixels(K, None, uv), uv)
    np.testing.assert_array_equal(undistort_pixels(K, np.zeros(5), uv), uv)
    assert np.isnan(distort_pixels(K, DIST5, [[np.nan, np.nan]])).all()
    assert np.isnan(undistort_pixels(K, DIST5, [[np.nan, 1.0]])).all()


def test_the_largest_distortion_displacement_is_at_the_farthest_corner():
    size = (320, 240)
    assert distortion_max_displacement_px(K, None, size) == 0.0
    # Pure radial: the displacement r k1 r_n^2 grows with the radius, largest at the farthest corner.
    corners = np.array([[0.0, 0.0], [319.0, 0.0], [0.0, 239.0], [319.0, 239.0]])
    expected = np.max(np.linalg.norm(distort_pixels(K, [-0.25], corners) - corners, axis=1))
    assert distortion_max_displacement_px(K, [-0.25], size) == pytest.approx(expected, rel=1e-12)
    # The station's distortion of the issue-15 measurement: ~2.9 px at 320x240, f = 816/854 px.
    K_station = make_K(816.0, 854.0, 159.5, 119.5)
    lens = [-0.25, 0.1, 5e-4, -5e-4]
    assert distortion_max_displacement_px(K_station, lens, size) == pytest.approx(2.913, abs=0.01)


def test_project_pinhole_is_project_points_with_the_pose_inverted_once():
    from vfdrake.camera import project_pinhole, project_points
    from vfdrake.geometry import invert_pose, make_pose, rotation_from_rotvec
    rng = np.random.default_rng(4)
    K = np.array([[816.0, 0.0, 160.0], [0.0, 854.0, 120.0], [0.0, 0.0, 1.0]])
    X_WC = make_pose(rotation_from_rotvec([0.2, -0.1, 0.05]), [0.1, -0.2, -2.0])
    p_W = rng.uniform(-0.3, 0.3, (40, 3))
    p_W[0] = X_WC[:3, 3] - 0.5 * X_WC[:3, 2]                  # behind the camera
    uv = project_pinhole(K, invert_pose(X_WC), p_W)
    reference = project_points(K, X_WC, p_W)
    np.testing.assert_allclose(uv[1:], reference[1:], atol=1e-9)
    assert np.isnan(uv[0]).all(), "a point behind the camera has no image"
