"""Tests of the feature Kalman tracker (thesis eqs. 2.34-2.39)."""
import numpy as np
import pytest
from scipy.linalg import solve_discrete_are

from vfdrake.vision import bench
from vfdrake.vision.dots import extract_dots
from vfdrake.vision.kalman import (ImageFeatureKalman, KalmanParameters, TRACK_GATED, TRACK_LOST,
                                   TRACK_MEASURED, TRACK_MISSED, TRACK_REASONS, TRACK_UNINITIALIZED,
                                   gate_threshold, tracker_step, transition_matrices)


def test_thesis_pole_and_matrices():
    params = KalmanParameters(period=1 / 15)
    assert params.a == pytest.approx(0.5134, abs=1e-4), "a = exp(-h/T_rob) should match the thesis's 0.5134"
    A, B = transition_matrices(1 / 15, 0.1)
    assert np.allclose(A, [[1, 1 / 15], [0, 0.5134]], atol=1e-4) and np.allclose(B, [0, 1 - 0.5134], atol=1e-4)
    assert gate_threshold(0.99) == pytest.approx(9.2103, abs=1e-3)  # chi2.ppf(0.99, 2)


def test_zoh_discretization_is_exact_for_first_order_robot():
    h, T, command = 1 / 15, 0.1, 85.0
    A, B = transition_matrices(h, T, "zoh")
    # Fine-step integration of pdot = v, vdot = (u - v) / T from rest over one period.
    p, v, dt = 0.0, 0.0, 1e-6
    for _ in range(int(round(h / dt))):
        p, v = p + v * dt, v + (command - v) / T * dt
    x = A @ [0.0, 0.0] + B * command
    assert np.allclose(x, [p, v], rtol=1e-4), f"zoh step {x} vs integrated {[p, v]}"


def reference_predictor(y, u, params, x0, P0):
    """Textbook scalar-coordinate predictor-form Kalman filter written out from eqs. 2.37-2.39."""
    A, B = transition_matrices(params.period, params.robot_time_constant)
    C = np.array([[1.0, 0.0]])
    R1, R2, R12 = np.array(params.R1), params.R2, np.array(params.R12).reshape(2, 1)
    x, P = np.array(x0, float).reshape(2, 1), np.array(P0, float)
    out = []
    for yk, uk in zip(y, u):
        K = (A @ P @ C.T + R12) @ np.linalg.inv(R2 + C @ P @ C.T)
        x = A @ x + B.reshape(2, 1) * uk + K @ (np.array([[yk]]) - C @ x)
        P = A @ P @ A.T + R1 - K @ (C @ P @ A.T + R12.T)
        out.append((x.ravel().copy(), P.copy()))
    return out


def test_vectorized_filter_matches_written_out_equations():
    rng = np.random.default_rng(0)
    params = KalmanParameters(period=1 / 30, gate_probability=1 - 1e-12)
    tracker = ImageFeatureKalman(3, params)
    tracker.initialize(rng.uniform(50, 100, (3, 2)))
    x0, P0 = tracker.x.copy(), tracker.cov.copy()
    y = x0[:, :, 0][None] + np.cumsum(rng.normal(0, 1, (20, 3, 2)), axis=0)
    u = rng.normal(0, 30, (20, 3, 2))
    for k in range(20):
        tracker.update(y[k], np.ones(3, bool), u[k])
    for point in range(3):
        for coord in range(2):
            expected = reference_predictor(y[:, point, coord], u[:, point, coord], params,
                                           x0[point, coord], P0[point, coord])[-1]
            assert np.allclose(tracker.x[point, coord], expected[0], atol=1e-9)
            assert np.allclose(tracker.cov[point, coord], expected[1], atol=1e-9)


def test_covariance_converges_to_riccati_solution():
    params = KalmanParameters(period=1 / 15)
    tracker = ImageFeatureKalman(1, params)
    tracker.initialize([[100.0, 100.0]])
    for _ in range(200):
        tracker.update([[100.0, 100.0]], [True])
    A, _ = transition_matrices(params.period, params.robot_time_constant)
    P_are = solve_discrete_are(A.T, np.array([[1.0], [0.0]]), np.array(params.R1), np.array([[params.R2]]))
    assert np.allclose(tracker.cov[0, 0], P_are, rtol=1e-6), f"{tracker.cov[0, 0]} vs Riccati {P_are}"


@pytest.mark.parametrize("rate_hz", [15.0, 30.0])
def test_prediction_beats_previous_position_during_motion(rate_hz):
    run = bench.tracking_prediction_errors(rate_hz=rate_hz, seed=4)
    assert run["all_tracked"], f"dots lost or missed at {rate_hz} Hz: {run}"
    assert run["kalman_rms_px"] * 2.0 <= run["previous_rms_px"], (
        f"Kalman prediction {run['kalman_rms_px']:.2f} px not 2x better than previous position "
        f"{run['previous_rms_px']:.2f} px at {rate_hz} Hz")


def moving_dot_frames(rate_hz, n_frames, hidden=(), intruder=None):
    """Dot moving at 85 px/s along u (steady, so the command equals the velocity)."""
    h = 1.0 / rate_hz
    for k in range(n_frames):
        centre = np.array([60.0 + 85.0 * h * k, 120.0])
        centres = [] if k in hidden else [centre]
        if intruder is not None and k in hidden:
            centres.append(centre + intruder)
        image = bench.render_dots(np.array(centres).reshape(-1, 2), 4.0) if centres else bench.render_dots(
            np.zeros((0, 2)), 4.0)
        yield image, centre


def run_track(rate_hz, n_frames, hidden=(), intruder=None):
    params = KalmanParameters(period=1.0 / rate_hz)
    tracker = ImageFeatureKalman(1, params)
    statuses, errors, variances = [], [], []
    for k, (image, centre) in enumerate(moving_dot_frames(rate_hz, n_frames, hidden, intruder)):
        if k == 0:
            tracker.initialize([centre], velocity=[[85.0, 0.0]])
        variances.append(tracker.predicted_variance[0, 0])
        result = extract_dots(image, tracker.predicted_uv, border_retry_window=31)
        errors.append(np.linalg.norm(tracker.predicted_uv[0] - centre))
        tracker.update(result.uv, result.valid, [[85.0, 0.0]])
        statuses.append(TRACK_REASONS[tracker.status[0]])
    return statuses, errors, variances


def test_hidden_three_frames_is_coasted_and_reacquired():
    statuses, errors, variances = run_track(15.0, 20, hidden=range(8, 11))
    assert statuses[8:11] == [TRACK_MISSED] * 3, statuses
    assert statuses[11:] == [TRACK_MEASURED] * 9, f"not reacquired after the occlusion: {statuses}"
    assert variances[9] < variances[10] < variances[11], f"covariance did not grow while coasting: {variances}"
    assert max(errors[8:12]) < 2.0, f"coasted prediction drifted: {errors[8:12]}"


def test_hidden_longer_than_max_misses_is_reported_lost():
    statuses, _, _ = run_track(15.0, 20, hidden=range(8, 16))
    assert statuses[8:12] == [TRACK_MISSED] * 4
    assert statuses[12:] == [TRACK_LOST] * 8, f"expected lost after 5 misses, and to stay lost: {statuses}"


@pytest.mark.parametrize("rate_hz", [15.0, 30.0])
def test_gate_rejects_another_blob_instead_of_locking_on(rate_hz):
    # While the dot is hidden, another dot of the same size appears 8 px away (its rim inside the
    # 15x15 window, so the extractor finds it); the gate must reject it in all three frames.
    statuses, errors, _ = run_track(rate_hz, 16, hidden=range(8, 11), intruder=np.array([0.0, 8.0]))
    assert statuses[8:11] == [TRACK_GATED] * 3, statuses
    assert statuses[11:] == [TRACK_MEASURED] * 5, statuses
    assert max(errors) < 1.0, f"prediction was pulled towards the intruder: {max(errors):.2f} px"


def test_lost_and_uninitialized_points_are_frozen():
    tracker = ImageFeatureKalman(2, KalmanParameters(period=1 / 15, max_misses=2))
    assert tracker.reasons == [TRACK_UNINITIALIZED] * 2
    tracker.initialize([[10.0, 10.0]], indices=[0])
    for _ in range(3):
        tracker.update(np.full((2, 2), np.nan), [False, False], [[100.0, 0.0], [100.0, 0.0]])
    assert tracker.reasons == [TRACK_LOST, TRACK_UNINITIALIZED]
    frozen = tracker.x.copy()
    tracker.update([[10.0, 10.0], [5.0, 5.0]], [True, True])
    assert np.array_equal(tracker.x, frozen) and tracker.lost.tolist() == [True, False]
    tracker.initialize([[12.0, 10.0]], indices=[0])
    tracker.update([[12.0, 10.0], [0.0, 0.0]], [True, True])
    assert tracker.reasons[0] == TRACK_MEASURED


def test_nan_command_and_measurement_do_not_propagate():
    tracker = ImageFeatureKalman(1, KalmanParameters(period=1 / 15))
    tracker.initialize([[50.0, 50.0]])
    tracker.update([[np.nan, 50.0]], [True], [[np.nan, np.inf]])
    assert np.isfinite(tracker.x).all() and tracker.reasons == [TRACK_MISSED]


@pytest.mark.parametrize("kwargs", [dict(period=0.0), dict(period=1 / 15, R2=0.0),
                                    dict(period=1 / 15, R1=((1, 2), (3, 4))),
                                    dict(period=1 / 15, max_misses=0),
                                    dict(period=1 / 15, gate_probability=1.0),
                                    dict(period=1 / 15, discretization="euler")])
def test_parameter_validation(kwargs):
    with pytest.raises(ValueError):
        KalmanParameters(**kwargs)


def test_filter_with_correlated_noise_matches_written_out_equations():
    # The thesis's R12 = 0 and diagonal R1 hide the R12 terms of eqs. 2.37 and 2.39; with a
    # correlated (still positive definite) noise model the filter must follow them exactly.
    rng = np.random.default_rng(5)
    params = KalmanParameters(period=1 / 15, R1=((0.5, 0.3), (0.3, 10.0)), R2=0.5, R12=(0.2, 1.0),
                              gate_probability=1 - 1e-12)
    joint = np.block([[np.array(params.R1), np.array(params.R12)[:, None]],
                      [np.array(params.R12)[None, :], np.array([[params.R2]])]])
    assert np.linalg.eigvalsh(joint).min() > 0, "test noise model must be a covariance"
    tracker = ImageFeatureKalman(2, params)
    tracker.initialize(rng.uniform(50, 100, (2, 2)), velocity=rng.normal(0, 20, (2, 2)))
    x0, P0 = tracker.x.copy(), tracker.cov.copy()
    y = x0[:, :, 0][None] + np.cumsum(rng.normal(0, 1, (15, 2, 2)), axis=0)
    u = rng.normal(0, 30, (15, 2, 2))
    for k in range(15):
        tracker.update(y[k], np.ones(2, bool), u[k])
    assert tracker.reasons == [TRACK_MEASURED] * 2
    for point in range(2):
        for coord in range(2):
            x_ref, P_ref = reference_predictor(y[:, point, coord], u[:, point, coord], params,
                                               x0[point, coord], P0[point, coord])[-1]
            np.testing.assert_allclose(tracker.x[point, coord], x_ref, rtol=0, atol=1e-9,
                                       err_msg=f"state, point {point}, coordinate {coord}")
            np.testing.assert_allclose(tracker.cov[point, coord], P_ref, rtol=0, atol=1e-9,
                                       err_msg=f"covariance, point {point}, coordinate {coord}")


def one_step(innovation, params=None):
    """One tracker step from a fresh point at (100, 100) with a measurement ``innovation`` px away.

    Returns
    -------
    step : TrackStep
        With the measurement.
    coasted : TrackStep
        The same step without a measurement.
    """
    params = KalmanParameters(period=1 / 15) if params is None else params
    tracker = ImageFeatureKalman(1, params)
    tracker.initialize([[100.0, 100.0]])
    state = (tracker.x.copy(), tracker.cov.copy(), tracker.misses.copy(), tracker.status.copy())
    step = tracker_step(*state, np.array([[100.0, 100.0]]) + innovation, [True], np.zeros((1, 2)), params)
    coasted = tracker_step(*state, np.full((1, 2), np.nan), [False], np.zeros((1, 2)), params)
    return step, coasted


def test_gate_is_the_two_degree_of_freedom_sum_of_normalised_innovations():
    # After initialise: P_uu = P_vv = 1 px^2, so S = R2 + P_uu = 1.5 px^2 per axis and the gate
    # (p = 0.9999) is d^2 = (du^2 + dv^2) / 1.5 < 18.42: (3.5, 3.5) px passes, (4, 4) px does not
    # although each axis alone (10.7) is well inside.
    threshold = gate_threshold(0.9999)
    assert threshold == pytest.approx(18.4207, abs=1e-4)
    accepted, _ = one_step(np.array([3.5, 3.5]))
    assert accepted.mahalanobis2[0] == pytest.approx(2 * 3.5 ** 2 / 1.5, rel=1e-12)
    assert TRACK_REASONS[accepted.status[0]] == TRACK_MEASURED
    rejected, _ = one_step(np.array([4.0, 4.0]))
    assert rejected.mahalanobis2[0] == pytest.approx(2 * 4.0 ** 2 / 1.5, rel=1e-12)
    assert TRACK_REASONS[rejected.status[0]] == TRACK_GATED, f"d^2 = {rejected.mahalanobis2[0]:.2f} > {threshold:.2f}"


def test_a_gated_measurement_is_a_miss_for_state_and_covariance():
    # A rejected measurement must leave the filter exactly as if nothing had been measured
    # (K = 0): same prediction, same grown covariance A P A' + R1, one more miss.
    rejected, coasted = one_step(np.array([0.0, 6.0]))
    assert TRACK_REASONS[rejected.status[0]] == TRACK_GATED
    np.testing.assert_array_equal(rejected.x, coasted.x)
    np.testing.assert_array_equal(rejected.cov, coasted.cov)
    assert rejected.misses.tolist() == coasted.misses.tolist() == [1]
    params = KalmanParameters(period=1 / 15)
    A, _ = transition_matrices(params.period, params.robot_time_constant)
    P0 = np.diag([params.initial_position_variance, params.initial_velocity_variance])
    np.testing.assert_allclose(coasted.cov[0, 0], A @ P0 @ A.T + np.array(params.R1), rtol=1e-14)


def test_displacement_over_is_the_model_integrated_exactly():
    """The capture-to-control correction: zero at age 0, v tau at constant velocity, and equal to
    a fine numerical integration of pdot = v, vdot = (u - v) / T_rob with the command held."""
    from vfdrake.vision.kalman import displacement_over
    v = np.array([[40.0, -10.0], [0.0, 0.0], [120.0, 5.0]])
    u = np.array([[40.0, -10.0], [60.0, 0.0], [0.0, -30.0]])
    assert np.array_equal(displacement_over(0.0, v, u), np.zeros((3, 2)))
    tau = np.array([0.011, 0.033, 0.05])
    got = displacement_over(tau, v, u, robot_time_constant=0.1)
    np.testing.assert_allclose(got[0], v[0] * tau[0], rtol=1e-12, err_msg="constant velocity: v tau")
    for i in range(3):
        p, vel, dt = np.zeros(2), v[i].copy(), tau[i] / 20000
        for _ in range(20000):
            vel_mid = vel + 0.5 * dt * (u[i] - vel) / 0.1
            p += dt * vel_mid
            vel += dt * (u[i] - vel_mid) / 0.1
        np.testing.assert_allclose(got[i], p, atol=1e-6, err_msg=f"feature {i}: exact integral")
    np.testing.assert_array_equal(displacement_over([np.nan, 0.0, 0.0], v, u)[0], [0.0, 0.0])
    with pytest.raises(ValueError, match="age_s must be >= 0"):
        displacement_over(-0.01, v, u)
