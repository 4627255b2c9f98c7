"""Tests of the joint least squares of eq. (2.8), its Jacobian, standard deviations and the CRB."""

import warnings

import numpy as np
import pytest

from vfdrake.calibration.bundle import (LOSSES, BundleProblem, UndeterminedParametersWarning, bundle_adjust,
                                        cramer_rao_bound, loss_derivatives)
from vfdrake.calibration.montecarlo import outlier_observations
from vfdrake.calibration.observations import CalibrationError, CalibrationObservations
from vfdrake.calibration.pipeline import (initial_estimate, make_synthetic_dataset, synthetic_observations,
                                          synthetic_target_poses)
from vfdrake.geometry import make_pose, pose_error, rotation_from_rotvec


def _central_differences(function, x, step=1e-6):
    columns = []
    for n in range(len(x)):
        dx = np.zeros_like(x)
        dx[n] = step * max(1.0, abs(x[n]))
        columns.append((function(x + dx) - function(x - dx)) / (2 * dx[n]))
    return np.column_stack(columns)


def _perturbed(truth, rng):
    start = truth.copy()
    for K in start.K:
        K[0, 0] *= 1.03
        K[1, 1] *= 0.98
        K[:2, 2] += rng.normal(0, 5, 2)
    jitter = lambda X: X @ make_pose(rotation_from_rotvec(rng.normal(0, 0.02, 3)), rng.normal(0, 0.01, 3))
    start.X_C1C = np.array([start.X_C1C[0]] + [jitter(X) for X in start.X_C1C[1:]])
    if start.X_RC1 is not None:
        start.X_RC1, start.X_ST = jitter(start.X_RC1), jitter(start.X_ST)
    if start.X_C1T is not None:
        start.X_C1T = np.array([jitter(X) for X in start.X_C1T])
    return start


#: Lenses of the Jacobian and projection tests: OpenCV's five coefficients (k1, k2, p1, p2, k3).
LENSES = [np.array([-0.2, 0.05, 1.5e-3, -8e-4, 0.02]), np.array([0.1, -0.02, -6e-4, 1.2e-3, -0.05])]


@pytest.mark.parametrize("setup,distortion", [("eye-to-hand", "radial"), ("eye-in-hand", "none"),
                                              ("camera-only", "radial"), ("eye-to-hand", "opencv5"),
                                              ("camera-only", "opencv5"), ("eye-in-hand", "k1")])
def test_analytic_jacobian_matches_finite_differences(setup, distortion):
    observations, truth, _ = make_synthetic_dataset(6, 0.1, seed=1, setup=setup)
    if setup == "camera-only":
        truth.X_C1T = initial_estimate(observations)[0].X_C1T
    # The coefficients a model does not estimate are held at these values (tangential terms too).
    truth.dist = [d.copy() for d in LENSES]
    problem = BundleProblem(observations, truth, skew=True, distortion=distortion)
    x = problem.pack(truth) + 1e-3 * np.random.default_rng(0).normal(size=problem.num_parameters)
    J = problem.jacobian(x)
    J_numeric = _central_differences(problem.residuals, x)
    error = np.abs(J - J_numeric).max() / np.abs(J).max()
    assert error < 1e-6, f"{setup}: analytic Jacobian differs from finite differences by {error:.2e} (relative)"
    sparsity = problem.sparsity().toarray()
    assert np.all(sparsity[np.abs(J) > 1e-12] == 1), "sparsity pattern misses non-zero Jacobian entries"


@pytest.mark.parametrize("distortion", ["none", "k1", "radial", "opencv5"])
def test_projection_is_opencvs_project_points(distortion):
    import cv2

    observations, truth, _ = make_synthetic_dataset(6, 0.0, seed=1, setup="camera-only", dist=LENSES)
    truth.X_C1T = initial_estimate(observations)[0].X_C1T
    truth.K = [K.copy() for K in truth.K]
    truth.K[0][0, 1] = 0.0  # OpenCV's K has no skew
    problem = BundleProblem(observations, truth, skew=False, distortion=distortion)
    x = problem.pack(truth)
    predicted = (problem.residuals(x).reshape(-1, 2) + problem.uv_observed)
    estimate = problem.unpack(x)
    worst = 0.0
    for k in range(2):
        assert estimate.dist[k].shape == (5,), f"camera {k + 1}: dist {estimate.dist[k]} is not OpenCV's 5-vector"
        np.testing.assert_allclose(estimate.dist[k], LENSES[k], err_msg="the lens model lost coefficients")
        for i in range(observations.num_views):
            rows = (problem.k_index == k) & (problem.i_index == i)
            if not rows.any():
                continue
            X_CkT = np.linalg.inv(truth.X_C1C[k]) @ truth.X_C1T[i]
            uv, _ = cv2.projectPoints(problem.p_T[rows], cv2.Rodrigues(X_CkT[:3, :3])[0], X_CkT[:3, 3],
                                      estimate.K[k], estimate.dist[k])
            worst = max(worst, float(np.abs(uv.reshape(-1, 2) - predicted[rows]).max()))
    assert worst < 1e-9, f"{distortion}: our projection differs from cv2.projectPoints by {worst:.2e} px"


def test_five_coefficient_lens_is_recovered_from_exact_views():
    observations, truth, _ = make_synthetic_dataset(10, 0.0, seed=3, setup="camera-only", dist=LENSES)
    truth.X_C1T = initial_estimate(observations)[0].X_C1T
    start = truth.copy()
    start.dist = [np.zeros(2) for _ in start.dist]  # a 2-vector start: p1, p2, k3 must still be estimated
    result = bundle_adjust(observations, start, distortion="opencv5")
    assert result.rms_px < 1e-6, f"five-coefficient fit RMS {result.rms_px:.2e} px on exact data"
    for k in range(2):
        np.testing.assert_allclose(result.estimate.dist[k][:4], LENSES[k][:4], atol=1e-6,
                                   err_msg=f"camera {k + 1}: k1, k2, p1, p2 not recovered")
        assert abs(result.estimate.dist[k][4] - LENSES[k][4]) < 1e-4, f"camera {k + 1}: k3 {result.estimate.dist[k][4]}"
    assert {f"cam1_{c}" for c in ("k1", "k2", "p1", "p2", "k3")} <= set(result.std), "std misses a coefficient"


@pytest.mark.parametrize("setup", ["eye-to-hand", "eye-in-hand", "camera-only"])
def test_noise_free_converges_to_truth_from_perturbed_start(setup):
    observations, truth, _ = make_synthetic_dataset(8, 0.0, seed=0, setup=setup)
    rng = np.random.default_rng(2)
    if setup == "camera-only":
        truth.X_C1T = initial_estimate(observations)[0].X_C1T
    result = bundle_adjust(observations, _perturbed(truth, rng))
    assert result.rms_px < 1e-6, f"{setup}: residual RMS {result.rms_px} px on exact data"
    for name, X in truth.named_poses().items():
        dt, dr = pose_error(result.estimate.named_poses()[name], X)
        assert dt < 1e-6 and dr < 1e-5, f"{setup}: {name} off by {dt} m, {dr} deg"


def test_missing_corners_and_views_are_tolerated():
    observations, truth, _ = make_synthetic_dataset(8, 0.0, seed=0)
    image_points = observations.image_points.copy()
    image_points[1, 2] = np.nan  # camera 2 misses view 3
    image_points[0, 4, :10] = np.nan  # camera 1 misses 10 corners of view 5
    partial = CalibrationObservations(observations.object_points, image_points, observations.image_size,
                                      observations.X_BG, setup="eye-to-hand")
    result = bundle_adjust(partial, _perturbed(truth, np.random.default_rng(3)))
    assert result.problem.num_observations == 2 * 8 * 48 - 48 - 10
    assert pose_error(result.estimate.X_BC1, truth.X_RC1)[0] < 1e-6


def test_finite_difference_mode_with_sparsity_agrees():
    observations, truth, _ = make_synthetic_dataset(8, 0.1, seed=4)
    start = _perturbed(truth, np.random.default_rng(4))
    analytic = bundle_adjust(observations, start)
    numeric = bundle_adjust(observations, start, jacobian="2-point")
    assert abs(analytic.rms_px - numeric.rms_px) < 1e-5 * analytic.rms_px, (analytic.rms_px, numeric.rms_px)
    std = np.sqrt(np.diag(analytic.covariance))
    worst = np.max(np.abs(analytic.x - numeric.x) / std)
    assert worst < 0.02, f"finite-difference solution differs by {worst:.3f} standard deviations"


def test_eight_stereo_views_optimize_from_the_closed_form_start():
    # The speed (median ~14 ms here) is a benchmark figure, not a timed test: see
    # `vfdrake bench calibration`.
    observations, truth, _ = make_synthetic_dataset(8, 0.1, seed=5)
    start, _ = initial_estimate(observations)
    result = bundle_adjust(observations, start)
    assert result.success


def test_standard_deviations_match_the_spread_over_noise_draws():
    truth_std, errors = None, []
    for seed in range(40):
        observations, truth, _ = make_synthetic_dataset(8, 0.2, seed=100 + seed)
        result = bundle_adjust(observations, truth)
        errors.append(result.estimate.K[0][0, 0] - truth.K[0][0, 0])
        truth_std = result.std["cam1_alpha"] if truth_std is None else truth_std
        assert abs(result.sigma_px / 0.2 - 1) < 0.1, f"residual sigma {result.sigma_px:.3f} px for 0.2 px noise"
    spread = np.std(errors)
    assert 0.7 < spread / truth_std < 1.4, f"alpha spread {spread:.3f} px vs reported std {truth_std:.3f} px"


def test_cramer_rao_bound_scales_with_sigma_and_matches_reported_std():
    observations, truth, _ = make_synthetic_dataset(8, 0.1, seed=6)
    crb_1 = cramer_rao_bound(observations, truth, 0.1, samples=20000)
    crb_2 = cramer_rao_bound(observations, truth, 0.2, samples=20000)
    assert np.isclose(crb_2.std["cam1_alpha"], 2 * crb_1.std["cam1_alpha"])
    fitted = bundle_adjust(observations, truth)
    ratio = fitted.std["X_BC1_tx"] / crb_1.std["X_BC1_tx"]
    assert 0.8 < ratio < 1.25, f"fitted std / CRB std of X_BC1 t_x = {ratio:.2f}"
    expected = 100 * np.sqrt(2 / np.pi) * crb_1.std["cam1_alpha"] / truth.K[0][0, 0]
    assert np.isclose(crb_1.mean_abs_errors["cam1_alpha_rel_error_pct"], expected, rtol=0.02)


def test_robust_loss_resists_outliers():
    corrupted, truth = outlier_observations(7)  # 6 corners of camera 1's second view 15-25 px off
    start = _perturbed(truth, np.random.default_rng(7))
    plain = bundle_adjust(corrupted, start)
    robust = bundle_adjust(corrupted, start, loss="cauchy", f_scale_px=0.5)
    error_plain = pose_error(plain.estimate.X_BC1, truth.X_RC1)[0]
    error_robust = pose_error(robust.estimate.X_BC1, truth.X_RC1)[0]
    assert error_robust < 0.5 * error_plain, (
        f"robust loss: X_BC1 error {1000 * error_robust:.1f} mm vs {1000 * error_plain:.1f} mm without")


@pytest.mark.parametrize("length", [0, 1, 2, 3, 4, 5])
def test_initial_lenses_of_any_length_keep_their_coefficients(length):
    # dist may be any prefix of [k1, k2, p1, p2, k3]: the missing ones are 0, none is dropped or repeated.
    observations, truth, _ = make_synthetic_dataset(4, 0.0, seed=1, setup="eye-to-hand")
    truth.dist = [d[:length].copy() for d in LENSES]
    for distortion in ("none", "k1", "radial", "opencv5"):
        estimate = BundleProblem(observations, truth, distortion=distortion).unpack(
            BundleProblem(observations, truth, distortion=distortion).pack(truth))
        for k in range(2):
            expected = np.concatenate([LENSES[k][:length], np.zeros(5 - length)])
            np.testing.assert_array_equal(estimate.dist[k], expected, err_msg=f"{distortion}, {length} coefficients")


@pytest.mark.parametrize("loss", LOSSES)
def test_loss_derivatives_are_scipys_weights(loss):
    """psi = rho'(f^2) f and psi' = rho' + 2 rho'' f^2 (scipy's J_scale^2) of scipy's own losses."""
    from scipy.optimize._lsq.least_squares import construct_loss_function  # scipy's private helper

    f = np.array([-30.0, -2.0, -0.3, 0.0, 0.1, 0.49, 0.51, 1.5, 20.0])
    psi, slope, weight = loss_derivatives(f, loss, 0.5)
    if loss == "linear":
        rho = np.vstack([f ** 2, np.ones_like(f), np.zeros_like(f)])
    else:
        rho = construct_loss_function(len(f), loss, 0.5)(f)
    np.testing.assert_allclose(psi, rho[1] * f, atol=1e-12, err_msg=f"{loss}: psi")
    np.testing.assert_allclose(slope, rho[1] + 2 * rho[2] * f ** 2, atol=1e-12, err_msg=f"{loss}: psi'")
    np.testing.assert_allclose(weight, rho[1], atol=1e-12, err_msg=f"{loss}: IRLS weight")
    with pytest.raises(CalibrationError, match="loss: expected one of"):
        loss_derivatives(f, "l1")


def test_cauchy_std_is_not_inflated_by_the_outliers():
    """The outlier case: the robust std is about the clean data's (it was 18.5x too large when
    the covariance used the unweighted residuals and Jacobian)."""
    corrupted, truth = outlier_observations(7)
    clean, _ = outlier_observations(7, outliers=False)
    robust = bundle_adjust(corrupted, truth, loss="cauchy", f_scale_px=0.5)
    reference = bundle_adjust(clean, truth)
    ratios = np.array([robust.std[name] / reference.std[name] for name in robust.problem.parameter_names])
    assert 0.97 < ratios.min() and ratios.max() < 1.08, (
        f"Cauchy std / clean linear std {ratios.min():.3f}-{ratios.max():.3f} (measured 1.003-1.023)")
    assert abs(robust.sigma_px / 0.1 - 1) < 0.05, f"equivalent noise {robust.sigma_px:.3f} px for 0.1 px"


def test_a_camera_that_sees_nothing_is_undetermined_and_named():
    """Camera 2 sees no corner: its intrinsics and X_C1C2 get inf std and a warning names them;
    the rest is the mono calibration's, exactly."""
    observations, truth, _ = make_synthetic_dataset(8, 0.1, seed=8)
    image_points = observations.image_points.copy()
    image_points[1] = np.nan
    blind = CalibrationObservations(observations.object_points, image_points, observations.image_size,
                                    observations.X_BG)
    with pytest.warns(UndeterminedParametersWarning, match="cam2_alpha, cam2_beta.*X_C1C2_tz"):
        result = bundle_adjust(blind, truth)
    expected = [n for n in result.problem.parameter_names if n.startswith(("cam2_", "X_C1C2_"))]
    assert result.undetermined == expected, result.undetermined
    assert all(np.isinf(result.std[n]) for n in expected)
    mono_truth = truth.copy()
    mono_truth.K, mono_truth.dist, mono_truth.X_C1C = truth.K[:1], truth.dist[:1], truth.X_C1C[:1]
    mono = bundle_adjust(observations.cameras([0]), mono_truth)
    for name, std in mono.std.items():
        assert np.isclose(result.std[name], std, rtol=1e-6), f"{name}: {result.std[name]} vs mono {std}"


def test_a_robot_motion_without_rotation_leaves_the_translations_undetermined():
    """All views with one board orientation (eye-to-hand): X_BC1's and X_GT's translations trade
    off (a shift d of X_GT is a shift R d of the camera); their std is inf, not a small number."""
    observations, truth, rig = make_synthetic_dataset(8, 0.1, seed=9)
    X_BT = synthetic_target_poses(rig, 8)
    X_BT[:, :3, :3] = X_BT[0, :3, :3]
    translated = synthetic_observations(rig, X_BT, 0.1, np.random.default_rng(9))
    with pytest.warns(UndeterminedParametersWarning) as record:
        result = bundle_adjust(translated, truth)
    expected = [f"{pose}_t{axis}" for pose in ("X_BC1", "X_GT") for axis in "xyz"]
    assert result.undetermined == expected and all(name in str(record[0].message) for name in expected)
    finite = [n for n in result.problem.parameter_names if n not in expected]
    assert all(0 < result.std[n] < np.inf for n in finite), {n: result.std[n] for n in finite}
    assert np.isfinite(result.covariance[np.ix_([1, 2], [1, 2])]).all()
    crb = cramer_rao_bound(translated, truth, 0.1, samples=2000)
    assert np.isinf(crb.mean_abs_errors["X_BC1_translation_error_mm"])
    assert np.isfinite(crb.mean_abs_errors["X_BC1_rotation_error_deg"])


def test_the_thesis_geometry_warns_about_nothing():
    observations, truth, _ = make_synthetic_dataset(8, 0.1, seed=10)
    with warnings.catch_warnings():
        warnings.simplefilter("error", UndeterminedParametersWarning)
        result = bundle_adjust(observations, truth, distortion="radial")
    assert result.undetermined == [] and np.isfinite(list(result.std.values())).all()


def test_per_view_rms_of_every_camera_and_view():
    corrupted, truth = outlier_observations(7)
    result = bundle_adjust(corrupted, truth, loss="cauchy", f_scale_px=0.5)
    per_view = result.per_view_rms_px
    assert per_view.shape == (2, 8) and np.isfinite(per_view).all()
    worst = np.unravel_index(np.argmax(per_view), per_view.shape)
    assert worst == (0, 1), f"the outliers are in camera 1's second view, the largest RMS is at {worst}"
    others = np.delete(per_view.ravel(), 1)
    assert per_view[0, 1] > 10 * np.median(others) and others.max() < 0.2, per_view.round(3)
