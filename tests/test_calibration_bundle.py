"""Tests of the joint least squares of eq. (2.8), its Jacobian, standard deviations and the CRB."""

import numpy as np
import pytest

from vfdrake.calibration.bundle import BundleProblem, bundle_adjust, cramer_rao_bound
from vfdrake.calibration.observations import CalibrationObservations
from vfdrake.calibration.pipeline import initial_estimate, make_synthetic_dataset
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
    observations, truth, _ = make_synthetic_dataset(8, 0.1, seed=7)
    rng = np.random.default_rng(7)
    image_points = observations.image_points.copy()
    bad = rng.choice(48, 6, replace=False)
    image_points[0, 1, bad] += rng.uniform(15, 25, (6, 2))
    corrupted = CalibrationObservations(observations.object_points, image_points, observations.image_size,
                                        observations.X_BG)
    start = _perturbed(truth, rng)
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
