"""Tests of stereo triangulation."""
import numpy as np
import pytest
from scipy.optimize import least_squares

from vfdrake.camera import make_K, project_points
from vfdrake.geometry import invert_pose, transform_points
from vfdrake.vision.bench import look_at_pose
from vfdrake.vision.triangulation import StereoTriangulator, triangulate_on_plane, triangulate_points

K1 = make_K(850.0, 850.0, 159.5, 119.5)
K2 = make_K(840.0, 845.0, 162.0, 118.0)
# The thesis's rig: baseline ~0.7 m, ~2 m from the work space.
X_WC1 = look_at_pose([-0.35, -0.3, 2.0], [0.0, 0.0, 0.0], up_W=(0.0, 1.0, 0.0))
X_WC2 = look_at_pose([0.35, -0.3, 2.0], [0.0, 0.0, 0.0], up_W=(0.0, 1.0, 0.0))


def scene_points(rng, count=30):
    return rng.uniform([-0.15, -0.1, -0.1], [0.15, 0.1, 0.1], (count, 3))


def test_exact_points_are_recovered():
    rng = np.random.default_rng(0)
    p_W = scene_points(rng)
    dist = (-0.1, 0.02)
    result = triangulate_points(K1, X_WC1, project_points(K1, X_WC1, p_W, dist), K2, X_WC2,
                                project_points(K2, X_WC2, p_W), dist1=dist)
    assert result.valid.all()
    assert np.abs(result.p_W - p_W).max() < 1e-9, "noise-free triangulation not exact"
    assert result.reprojection_error_px.max() < 1e-6
    assert np.all((result.depth > 1.8) & (result.depth < 2.3))


def test_refinement_minimises_reprojection_error_and_depth_error_is_small():
    rng = np.random.default_rng(1)
    p_W = scene_points(rng, 200)
    uv1 = project_points(K1, X_WC1, p_W) + rng.normal(0, 0.5, (200, 2))
    uv2 = project_points(K2, X_WC2, p_W) + rng.normal(0, 0.5, (200, 2))
    linear = triangulate_points(K1, X_WC1, uv1, K2, X_WC2, uv2)
    refined = triangulate_points(K1, X_WC1, uv1, K2, X_WC2, uv2, refine=True)
    cost = lambda r: np.sum(r.reprojection_error_px ** 2, axis=1)  # noqa: E731
    assert np.all(cost(refined) <= cost(linear) + 1e-9), "refinement increased a reprojection error"
    assert cost(refined).sum() < cost(linear).sum()
    # Thesis error analysis: dZ ~ Z^2 du / (b f) ~ 4 * 0.5 / (0.7 * 850) ~ 3.4 mm per 0.5 px.
    error = np.linalg.norm(refined.p_W - p_W, axis=1)
    assert np.sqrt(np.mean(error ** 2)) < 0.006, f"3-D RMS error {np.sqrt(np.mean(error ** 2)):.4f} m"


def test_invalid_rows_and_points_behind_the_cameras():
    p_W = np.array([[0.0, 0.0, 0.0], [0.05, 0.02, 0.0], [0.0, 0.0, 0.0]])
    uv1 = project_points(K1, X_WC1, p_W)
    uv2 = project_points(K2, X_WC2, p_W)
    uv1[1] = np.nan
    # A point 3 m behind both cameras projects to finite pixels with negative depth.
    behind = np.array([[0.0, -0.6, 4.0]])
    p_C1 = transform_points(invert_pose(X_WC1), behind)
    uv1[2] = K1[:2, :2] @ (p_C1[0, :2] / p_C1[0, 2]) + K1[:2, 2]
    p_C2 = transform_points(invert_pose(X_WC2), behind)
    uv2[2] = K2[:2, :2] @ (p_C2[0, :2] / p_C2[0, 2]) + K2[:2, 2]
    result = triangulate_points(K1, X_WC1, uv1, K2, X_WC2, uv2, refine=True)
    assert result.valid.tolist() == [True, False, False]
    assert np.isnan(result.p_W[1:]).all() and np.isnan(result.reprojection_error_px[1:]).all()


def test_configuration_errors_raise():
    uv = np.zeros((2, 2))
    with pytest.raises(ValueError, match="X_WC2"):
        triangulate_points(K1, X_WC1, uv, K2, 2.0 * X_WC2, uv)
    with pytest.raises(ValueError, match="shape"):
        triangulate_points(K1, X_WC1, uv, K2, X_WC2, np.zeros((3, 2)))


def test_points_on_a_known_plane_are_exact_and_keep_noise_out_of_depth():
    rng = np.random.default_rng(3)
    plane = (-0.0478, 0.0155, 0.02)
    XY = rng.uniform(-0.15, 0.15, (40, 2))
    p_W = np.column_stack([XY, plane[0] * XY[:, 0] + plane[1] * XY[:, 1] + plane[2]])
    uv1, uv2 = project_points(K1, X_WC1, p_W), project_points(K2, X_WC2, p_W)
    exact = triangulate_on_plane(K1, X_WC1, uv1, K2, X_WC2, uv2, plane)
    assert np.abs(exact - p_W).max() < 1e-9, "noise-free points on the plane not recovered"
    # With 0.3 px noise the plane-constrained point is closer to the truth along the plane than
    # the free stereo point (whose depth error leaks into X, Y through the oblique rays).
    n1, n2 = uv1 + rng.normal(0, 0.3, uv1.shape), uv2 + rng.normal(0, 0.3, uv2.shape)
    on_plane = triangulate_on_plane(K1, X_WC1, n1, K2, X_WC2, n2, plane)
    free = triangulate_points(K1, X_WC1, n1, K2, X_WC2, n2).p_W
    err_plane = np.linalg.norm(on_plane - p_W, axis=1)
    err_free = np.linalg.norm(free - p_W, axis=1)
    assert np.allclose(on_plane[:, 2], plane[0] * on_plane[:, 0] + plane[1] * on_plane[:, 1] + plane[2])
    assert np.sqrt(np.mean(err_plane ** 2)) < 0.5 * np.sqrt(np.mean(err_free ** 2)), (err_plane, err_free)
    nan_row = triangulate_on_plane(K1, X_WC1, [[np.nan, 1.0]], K2, X_WC2, uv2[:1], plane)
    assert np.isnan(nan_row).all()


def test_plane_prior_interpolates_between_the_free_and_the_constrained_point():
    from vfdrake.vision.triangulation import triangulate_with_plane_prior
    rng = np.random.default_rng(4)
    plane = (0.05, -0.03, 0.01)
    XY = rng.uniform(-0.15, 0.15, (20, 2))
    p_W = np.column_stack([XY, plane[0] * XY[:, 0] + plane[1] * XY[:, 1] + plane[2]])
    n1 = project_points(K1, X_WC1, p_W) + rng.normal(0, 0.3, (20, 2))
    n2 = project_points(K2, X_WC2, p_W) + rng.normal(0, 0.3, (20, 2))
    hard = triangulate_on_plane(K1, X_WC1, n1, K2, X_WC2, n2, plane)
    free = triangulate_points(K1, X_WC1, n1, K2, X_WC2, n2).p_W
    tight = triangulate_with_plane_prior(K1, X_WC1, n1, K2, X_WC2, n2, plane, 1e-7)
    loose = triangulate_with_plane_prior(K1, X_WC1, n1, K2, X_WC2, n2, plane, 10.0)
    assert np.abs(tight - hard).max() < 1e-4, "a certain plane gives the constrained point (to the camera weighting)"
    assert np.abs(loose - free).max() < 1e-4, "an unknown plane gives the free stereo point (to the weighting)"
    # A plane 10 mm off: with its honest 10 mm uncertainty the point moves much less than with a hard constraint.
    wrong = (plane[0], plane[1], plane[2] + 0.01)
    hard_wrong = triangulate_on_plane(K1, X_WC1, n1, K2, X_WC2, n2, wrong)
    soft_wrong = triangulate_with_plane_prior(K1, X_WC1, n1, K2, X_WC2, n2, wrong, 0.01)
    lateral = lambda q: np.linalg.norm((q - p_W)[:, :2], axis=1).max()
    assert lateral(soft_wrong) < 0.5 * lateral(hard_wrong), (lateral(soft_wrong), lateral(hard_wrong))
    with pytest.raises(ValueError, match="plane_std_m"):
        triangulate_with_plane_prior(K1, X_WC1, n1, K2, X_WC2, n2, plane, 0.0)


def reprojection_minimiser(residual, start):
    """Minimiser of ``|residual(x)|^2`` by scipy's Levenberg-Marquardt at tight tolerances.

    Parameters
    ----------
    residual : callable
        ``x (n,) -> r (k,)``.
    start : array_like, shape (n,)

    Returns
    -------
    numpy.ndarray, shape (n,)
    """
    return least_squares(residual, start, method="lm", xtol=1e-15, ftol=1e-15, gtol=1e-15).x


def test_refinement_converges_to_the_reprojection_error_minimiser():
    # Gauss-Newton must land on the minimiser of the pixel reprojection error of both cameras
    # (radial distortion in camera 1), not merely lower the error: 2 px noise puts the linear
    # (DLT) point ~0.5 mm from it; the refined one is within 10 nm (measured 0.3 nm).
    rng = np.random.default_rng(21)
    dist1 = (-0.2, 0.05)
    p_W = scene_points(rng, 10)
    uv1 = project_points(K1, X_WC1, p_W, dist1) + rng.normal(0, 2.0, (10, 2))
    uv2 = project_points(K2, X_WC2, p_W) + rng.normal(0, 2.0, (10, 2))
    linear = triangulate_points(K1, X_WC1, uv1, K2, X_WC2, uv2, dist1=dist1)
    refined = triangulate_points(K1, X_WC1, uv1, K2, X_WC2, uv2, dist1=dist1, refine=True)
    best = np.array([reprojection_minimiser(
        lambda p, i=i: np.concatenate([project_points(K1, X_WC1, p[None], dist1)[0] - uv1[i],
                                       project_points(K2, X_WC2, p[None])[0] - uv2[i]]), linear.p_W[i])
        for i in range(10)])
    assert np.abs(linear.p_W - best).max() > 1e-4, "the test needs the DLT point away from the minimiser"
    distance = np.abs(refined.p_W - best).max()
    assert distance < 1e-8, f"refined points are {distance:.2e} m from the reprojection-error minimiser"


def test_points_on_a_plane_minimise_the_depth_normalised_image_error():
    # triangulate_on_plane divides each camera's linear equations by the point's depth (refreshed
    # `iterations` times), i.e. it minimises the normalised image error. With one camera at ~1.1 m
    # and the other at ~3.7 m an unweighted solve lands millimetres off; the weighted one is
    # within 10 um of the exact minimiser (measured 0.7 um at 1 px noise: the fixed point of the
    # reweighting, not the exact minimiser).
    near = look_at_pose([-0.3, -0.3, 1.0], [0.0, 0.0, 0.0], up_W=(0.0, 1.0, 0.0))
    far = look_at_pose([1.2, -0.6, 3.5], [0.0, 0.0, 0.0], up_W=(0.0, 1.0, 0.0))
    rng = np.random.default_rng(5)
    plane = (0.05, -0.03, 0.01)
    XY = rng.uniform(-0.1, 0.1, (10, 2))
    p_W = np.column_stack([XY, plane[0] * XY[:, 0] + plane[1] * XY[:, 1] + plane[2]])
    uv1 = project_points(K1, near, p_W) + rng.normal(0, 1.0, (10, 2))
    uv2 = project_points(K2, far, p_W) + rng.normal(0, 1.0, (10, 2))

    def on_plane(xy):
        return np.array([[xy[0], xy[1], plane[0] * xy[0] + plane[1] * xy[1] + plane[2]]])

    def normalised_error(xy, i):
        errors = []
        for K, X_WC, uv in ((K1, near, uv1), (K2, far, uv2)):
            p_C = transform_points(invert_pose(X_WC), on_plane(xy))[0]
            errors.append(p_C[:2] / p_C[2] - np.linalg.solve(K, [uv[i, 0], uv[i, 1], 1.0])[:2])
        return np.concatenate(errors)

    best = np.array([on_plane(reprojection_minimiser(lambda xy, i=i: normalised_error(xy, i), XY[i]))[0]
                     for i in range(10)])
    unweighted = triangulate_on_plane(K1, near, uv1, K2, far, uv2, plane, iterations=0)
    assert np.abs(unweighted - best).max() > 1e-3, "the rig must make the depth weighting matter"
    distance = np.abs(triangulate_on_plane(K1, near, uv1, K2, far, uv2, plane) - best).max()
    assert distance < 1e-5, f"on-plane points are {distance * 1e6:.1f} um from the normalised-error minimiser"


def test_raw_pixels_of_a_five_coefficient_lens_are_undistorted_as_opencv_does():
    """Triangulation from raw pixels (cv2.projectPoints through [k1, k2, p1, p2, k3]): the points
    are exact, and their ideal pixels are cv2.undistortPoints' (issue 17 item 3)."""
    import cv2
    dist5 = [np.array([-0.25, 0.1, 2e-3, -1.5e-3, 0.05]), np.array([-0.2, 0.06, -1e-3, 2e-3, -0.03])]
    criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-15)
    p_W = scene_points(np.random.default_rng(5)) * 4.0          # spread over the image: r up to ~0.35
    raw, ideal = [], []
    for K, X_WC, d in ((K1, X_WC1, dist5[0]), (K2, X_WC2, dist5[1])):
        X_CW = invert_pose(X_WC)
        rvec = cv2.Rodrigues(X_CW[:3, :3])[0]
        uv, _ = cv2.projectPoints(p_W, rvec, X_CW[:3, 3], K, d)
        raw.append(uv.reshape(-1, 2))
        ideal.append(cv2.undistortPoints(uv, K, d, P=K, criteria=criteria).reshape(-1, 2))
    result = triangulate_points(K1, X_WC1, raw[0], K2, X_WC2, raw[1], dist5[0], dist5[1], refine=True)
    assert result.valid.all()
    assert np.abs(result.p_W - p_W).max() < 1e-9, "noise-free triangulation through the full lens not exact"
    for k, (K, X_WC) in enumerate(((K1, X_WC1), (K2, X_WC2))):
        error = np.abs(project_points(K, X_WC, result.p_W) - ideal[k]).max()
        assert error < 1e-6, f"camera {k + 1}: ideal pixels {error:.2e} px from cv2.undistortPoints"
    truncated = triangulate_points(K1, X_WC1, raw[0], K2, X_WC2, raw[1], dist5[0][:2], dist5[1][:2])
    assert np.abs(truncated.p_W - p_W).max() > 1e-4, "p1, p2, k3 should matter here"


def test_stereo_triangulator_matches_triangulate_points_to_the_last_bit():
    """The control loop's triangulator (poses inverted once, any number of pairs in one call)
    gives triangulate_points's values (issue 16 item 3: the closed loop must not change)."""
    rng = np.random.default_rng(5)
    triangulator = StereoTriangulator(K1, X_WC1, K2, X_WC2)
    for trial in range(100):
        p_W = scene_points(rng, int(rng.integers(1, 9)))
        uv1 = project_points(K1, X_WC1, p_W) + rng.normal(0, 0.5, (len(p_W), 2))
        uv2 = project_points(K2, X_WC2, p_W) + rng.normal(0, 0.5, (len(p_W), 2))
        uv1[rng.random(len(p_W)) < 0.2] = np.nan
        fast = triangulator.triangulate(uv1, uv2)
        reference = triangulate_points(K1, X_WC1, uv1, K2, X_WC2, uv2)
        for name in fast._fields:
            assert np.array_equal(getattr(fast, name), getattr(reference, name), equal_nan=True), \
                f"trial {trial}: {name} differs"
        # Points are triangulated independently: a subset gives the same points.
        keep = rng.random(len(p_W)) < 0.5
        if keep.any():
            subset = triangulator.triangulate(uv1[keep], uv2[keep], reprojection=False)
            assert np.array_equal(subset.p_W, fast.p_W[keep], equal_nan=True)
            assert np.all(np.isnan(subset.reprojection_error_px))
