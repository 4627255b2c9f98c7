import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.signal import dlsim

from vfdrake.control.force_loop_dynamics import (closed_loop_bandwidth, estimate_frequency_response,
                                                 first_order_loop_crossover, frequency_response, schroeder_multisine,
                                                 servo_axis_step_matrices, stability_margins)


def test_servo_step_matrices_match_the_continuous_cascade_integrated_over_one_sample():
    h, T_v, K_p = 1 / 15, 0.1, 5.0
    A, B = servo_axis_step_matrices(h, T_v, K_p)
    rng = np.random.default_rng(0)
    x0, v = rng.normal(size=4), 0.3
    q_c = x0[3] + h * v / 2

    def ode(t, y):
        q_s, v_s, p = y
        inner = v + K_p * (q_c - p)
        return [v_s, (inner - v_s) / T_v, inner]

    sol = solve_ivp(ode, (0, h), x0[:3], rtol=1e-11, atol=1e-12)
    expected = np.concatenate([sol.y[:, -1], [x0[3] + h * v]])
    assert np.allclose(A @ x0 + B * v, expected, atol=1e-9), (A @ x0 + B * v, expected)


def test_consistent_velocity_step_gives_the_first_order_response_with_T_v():
    h, T_v = 0.01, 0.1
    A, B = servo_axis_step_matrices(h, T_v, 5.0)
    x = np.zeros(4)
    velocities = []
    for _ in range(100):
        x = A @ x + B * 1.0
        velocities.append(x[1])
    t = h * np.arange(1, 101)
    assert np.allclose(velocities, 1 - np.exp(-t / T_v), atol=2e-3), "not first order with T_v"


@pytest.mark.parametrize("delay", [0.0145, 0.09])
def test_delayed_servo_step_matrices_match_the_continuous_cascade_on_delayed_references(delay):
    """References sent at each sample reach the servo ``delay`` later (less and more than a sample)."""
    h, T_v, K_p = 1 / 15, 0.1, 5.0
    A, B = servo_axis_step_matrices(h, T_v, K_p, reference_delay=delay)
    m = int(delay // h)
    assert A.shape == (4 + m + 1, 4 + m + 1) and B.shape == (4 + m + 1,)
    rng = np.random.default_rng(2)
    v = rng.normal(0.0, 0.3, 12)
    r = np.concatenate([[0.0], np.cumsum(h * v)])              # integral of the references sent

    def reference_at(t):
        """(q_c, v_c) the servo receives at time t: sample floor((t - delay) / h)'s (rest before)."""
        k = int(np.floor((t - delay) / h + 1e-12))
        return (0.0, 0.0) if k < 0 else (r[k] + h * v[k] / 2, v[k])

    def ode(t, y, q_c, v_c):
        q_s, v_s, p = y
        inner = v_c + K_p * (q_c - p)
        return [v_s, (inner - v_s) / T_v, inner]

    edges = sorted(set(np.concatenate([np.arange(len(v) + 1) * h, np.arange(len(v)) * h + delay])))
    y = np.zeros(3)
    x = np.zeros(len(B))
    for k in range(len(v)):
        x = A @ x + B * v[k]
        for t0, t1 in zip(edges[:-1], edges[1:]):
            if k * h - 1e-12 <= t0 and t1 <= (k + 1) * h + 1e-12:
                q_c, v_c = reference_at(0.5 * (t0 + t1))
                y = solve_ivp(ode, (t0, t1), y, args=(q_c, v_c), rtol=1e-11, atol=1e-12).y[:, -1]
        assert np.allclose(x[:3], y, atol=1e-9), (k, x[:3], y)
        assert x[3] == pytest.approx(r[k + 1])


def test_a_delayed_consistent_velocity_step_is_the_first_order_response_shifted_by_the_delay():
    h, T_v, delay = 0.01, 0.1, 0.035
    A, B = servo_axis_step_matrices(h, T_v, 5.0, reference_delay=delay)
    x = np.zeros(len(B))
    velocities = []
    for _ in range(100):
        x = A @ x + B * 1.0
        velocities.append(x[1])
    t = h * np.arange(1, 101)
    expected = np.where(t > delay, 1 - np.exp(-np.maximum(t - delay, 0.0) / T_v), 0.0)
    assert np.allclose(velocities, expected, atol=2e-3), "not first order with T_v after the delay"
    with pytest.raises(ValueError, match="reference_delay"):
        servo_axis_step_matrices(h, T_v, 5.0, reference_delay=-0.01)


def test_margins_of_a_sampled_integrator_loop_with_one_sample_delay_are_the_textbook_values():
    # L(z) = g h / (z (z - 1)): |L| = g h / (2 sin(w h / 2)), phase -90 deg - 1.5 w h.
    h, g = 0.01, 2.0
    f = np.geomspace(0.01, 49.0, 4000)
    L = frequency_response([[1.0, 0.0], [1.0, 0.0]], [[1.0], [0.0]], [[0.0, g * h]], [[0.0]], h, f)
    m = stability_margins(L, f)
    w_c = 2 * math.asin(g * h / 2) / h
    assert 2 * math.pi * m.gain_crossover_hz == pytest.approx(w_c, rel=1e-3)
    assert m.phase_margin_deg == pytest.approx(90.0 - math.degrees(1.5 * w_c * h), abs=0.05)
    assert m.phase_crossover_hz == pytest.approx(1 / (6 * h), rel=1e-3)
    assert m.gain_margin_db == pytest.approx(-20 * math.log10(g * h), abs=0.05)
    T = L / (1 + L)
    assert closed_loop_bandwidth(T, f) == pytest.approx(g / (2 * math.pi), rel=0.1)
    assert first_order_loop_crossover(g, 1.0, 0.0) == pytest.approx(g / (2 * math.pi))


def test_multisine_response_estimate_recovers_a_known_filter_under_noise_and_drift():
    h = 1 / 15
    t = np.arange(0, 30, h)
    freqs = np.array([0.1, 0.3, 0.5, 1.0, 2.0])
    u = schroeder_multisine(freqs, 0.2, t)
    a = 0.7                                           # y[k+1] = a y[k] + (1 - a) u[k]
    _, y = dlsim(([1 - a], [1, -a], h), u)
    rng = np.random.default_rng(1)
    y = y.ravel() + rng.normal(0, 0.02, len(t)) + 0.05 * (t / t[-1]) ** 2
    H, residual = estimate_frequency_response(t, u, y, freqs)
    H_true = frequency_response([[a]], [[1 - a]], [[1.0]], [[0.0]], h, freqs)
    assert np.max(np.abs(20 * np.log10(np.abs(H / H_true)))) < 0.5
    assert np.max(np.abs(np.degrees(np.angle(H / H_true)))) < 3.0
    assert residual == pytest.approx(0.02, rel=0.3)
    with pytest.raises(ValueError, match="enough samples"):
        estimate_frequency_response(t[:5], u[:5], y[:5], freqs)


def test_bad_servo_parameters_raise():
    with pytest.raises(ValueError, match="T_v > 0"):
        servo_axis_step_matrices(0.1, 0.0, 5.0)
