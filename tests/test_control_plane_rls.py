"""Tests for vfdrake.control.plane_rls (thesis eqs. 2.50-2.51) on a simulated drawing."""
import numpy as np
import pytest

from vfdrake.control.plane_rls import (
    PlaneRls, contact_point_height, convergence_time, plane_offset_error_m, plane_prior_at, plane_prior_from_dots,
    plane_slope_error_deg,
)

PERIOD = 1.0 / 30.0
P_TRUE = np.array([0.04, -0.025, 0.20])          # about 2.7 degrees tilt
DOTS_XY = np.array([[0.50, -0.10], [0.65, -0.10], [0.65, 0.05], [0.50, 0.05]])
K_Z = 400.0


def on_plane(xy, p=P_TRUE):
    return np.array([xy[0], xy[1], p[0] * xy[0] + p[1] * xy[1] + p[2]])


def draw(rls, seed, contact_noise_m=0.5e-3, direction_noise=0.005, speed=0.03, gain=2.0):
    """Pen on the board moving dot to dot (straight lines, as the IBVS does); feed RLS each sample.

    Returns the segment start times.
    """
    rng = np.random.default_rng(seed)
    p = on_plane(DOTS_XY[0])
    t, segment_starts = 0.0, []
    for target_xy in DOTS_XY[1:]:
        target = on_plane(target_xy)
        segment_starts.append(t)
        while np.linalg.norm(target - p) > 1e-3:
            v = gain * (target - p)
            v *= min(1.0, speed / np.linalg.norm(v))
            # vision look-ahead velocity (eq. 2.51) with image-noise-like direction errors
            rls.add_lookahead(v + direction_noise * np.linalg.norm(v) * rng.normal(size=3), t=t)
            # contact point (eq. 2.50): kinematic tip below the surface by F/k_z, force noise
            force = 2.0 + rng.normal(0, 0.2)
            tip = p - np.array([0.0, 0.0, 2.0 / K_Z])
            z_contact = contact_point_height(tip[2], force, K_Z) + rng.normal(0, contact_noise_m)
            rls.add_contact_point(tip[0], tip[1], z_contact, t=t)
            p = p + PERIOD * v
            t += PERIOD
    return segment_starts


def make_rls(**kwargs):
    options = dict(p_hat0=(0.0, 0.0, 0.19), P0=(0.05 ** 2, 0.05 ** 2, 0.02 ** 2),
                   contact_std_m=1e-3, lookahead_std=0.01)
    options.update(kwargs)
    return PlaneRls(**options)


def test_slope_and_offset_error_helpers():
    assert plane_slope_error_deg(P_TRUE, P_TRUE) == pytest.approx(0.0, abs=1e-12)
    expected = np.degrees(np.arctan(0.04))
    assert plane_slope_error_deg((0.04, 0.0, 1.0), (0.0, 0.0, 0.0)) == pytest.approx(expected, rel=1e-12)
    assert plane_offset_error_m((0.0, 0.0, 0.201), (0.0, 0.0, 0.2), [0, 1], [0, 1]) == pytest.approx(1e-3)
    assert plane_offset_error_m((0.01, 0.0, 0.2), (0.0, 0.0, 0.2), [0.5, -1.0], [0, 0]) == pytest.approx(0.01)
    assert contact_point_height(0.1, 2.0, 400.0) == pytest.approx(0.105), "board below: Z_m + F/k_z"
    assert convergence_time([0, 1, 2, 3], [1.0, 0.1, 0.5, 0.1], 0.2) == 3
    assert convergence_time([0, 1, 2], [1.0, 0.1, 0.5], 0.2) is None


def test_rls_converges_from_noisy_contact_points():
    rls = make_rls(use_lookahead_rows=False)
    draw(rls, seed=1)
    slope = plane_slope_error_deg(rls.p_hat, P_TRUE)
    offset = plane_offset_error_m(rls.p_hat, P_TRUE, DOTS_XY[:, 0], DOTS_XY[:, 1])
    assert slope < 0.2, f"slope error {slope:.3f} deg (thesis: 0.2 deg)"
    assert offset < 1e-3, f"offset error {offset * 1e3:.2f} mm"
    assert rls.n_lookahead_rows == 0 and rls.n_contact_rows > 100


def test_lookahead_rows_speed_up_convergence():
    times = {}
    for use_lookahead in (False, True):
        results = []
        for seed in range(3):
            rls = make_rls(use_lookahead_rows=use_lookahead)
            starts = draw(rls, seed=seed)
            converged = rls.convergence_time(P_TRUE, tolerance_deg=0.2)
            assert converged is not None, f"look-ahead={use_lookahead}, seed {seed}: never converged"
            results.append(converged)
        times[use_lookahead] = np.mean(results)
    # The slope across segment 1 is unobservable until segment 2 starts (both variants); measure
    # the time from then on. Seeded figures: ~0.1 s with look-ahead rows against ~1.8 s without.
    after_second_start = {key: value - starts[1] for key, value in times.items()}
    assert after_second_start[True] < 0.3 * after_second_start[False], \
        f"convergence time after the second segment starts (s), without/with look-ahead: {after_second_start}"


def test_forgetting_factor_and_switches():
    rls = make_rls(forgetting_factor=0.99)
    draw(rls, seed=4)
    assert plane_slope_error_deg(rls.p_hat, P_TRUE) < 0.3
    assert np.trace(rls.P) <= rls.max_covariance_trace * (1 + 1e-12), "covariance capped"
    # look-ahead rows alone see the slope but not the offset p4 (stays at its prior)
    only_vision = make_rls(use_contact_rows=False)
    draw(only_vision, seed=5)
    assert plane_slope_error_deg(only_vision.p_hat, P_TRUE) < 0.2
    assert only_vision.p_hat[2] == pytest.approx(0.19, abs=1e-12)
    assert only_vision.add_contact_point(0.5, 0.0, 0.2) is False
    assert only_vision.add_lookahead([0.0, 0.0, 0.0]) is False, "zero velocity has no direction"
    assert make_rls().add_contact_point(np.nan, 0.0, 0.2) is False
    with pytest.raises(ValueError, match="forgetting"):
        PlaneRls(forgetting_factor=1.5)
    with pytest.raises(ValueError, match="positive definite"):
        PlaneRls(P0=(1.0, 0.0, 1.0))


def height_at(theta, xy):
    return theta[0] * xy[0] + theta[1] * xy[1] + theta[2]


def test_prior_stated_at_the_board_tilts_about_the_board():
    center = np.array([0.58, -0.02, 0.2])
    tilt = (1.0, 0.0, 0.05)                     # a look-ahead row: slope 0.05 along X
    centred = PlaneRls(*plane_prior_at(center), lookahead_std=0.01)
    at_origin = PlaneRls((0.0, 0.0, 0.2), (4e-3, 4e-3, 4e-4), lookahead_std=0.01)
    for rls in (centred, at_origin):
        rls.add_lookahead(tilt)
    assert centred.p_hat[0] > 0.04 and at_origin.p_hat[0] > 0.04, "the row must tilt both priors"
    shift = abs(height_at(centred.p_hat, center) - 0.2)
    assert shift < 1e-12, f"a slope row must not move the centred prior at the board, moved {shift * 1e3:.3f} mm"
    drop = abs(height_at(at_origin.p_hat, center) - 0.2)
    assert drop > 0.02, f"a prior stated at the base origin tilts about it: {drop * 1e3:.1f} mm at the board"


def test_prior_from_planned_segments_sees_the_slope_across_every_segment():
    rng = np.random.default_rng(3)
    errors, mahalanobis = [], []
    for _ in range(200):
        dots = np.array([on_plane(xy) for xy in DOTS_XY])
        dots[:, 2] += rng.normal(0.0, 1e-3, len(dots))       # stereo error along the normal, 1 mm
        planned, P = plane_prior_from_dots(dots, dot_std_m=1e-3)
        errors.append(plane_slope_error_deg(planned, P_TRUE))
        delta = planned[:2] - P_TRUE[:2]
        mahalanobis.append(delta @ np.linalg.solve(P[:2, :2], delta))
        assert abs(height_at(planned, dots[:, :2].mean(axis=0)) - dots[:, 2].mean()) < 1e-12, \
            "the segments carry no height: the prior stays at the dots' mean height"
    horizontal_error = plane_slope_error_deg((0.0, 0.0, 0.0), P_TRUE)
    median = float(np.median(errors))
    assert median < 0.25 * horizontal_error, \
        f"three 15 cm chords with 1 mm dot errors: median slope error {median:.2f} deg (horizontal: {horizontal_error:.2f})"
    # The covariance is honest: the slope error's squared Mahalanobis norm averages 2 (two slopes).
    assert 1.5 < np.mean(mahalanobis) < 2.5, f"mean squared Mahalanobis norm {np.mean(mahalanobis):.2f}, expected 2"
    horizontal, P_h = plane_prior_from_dots(dots, dot_std_m=1e-3, use_segments=False)
    assert np.allclose(horizontal[:2], 0.0) and np.allclose(P_h, plane_prior_at(dots.mean(axis=0))[1]), \
        "without the segments the prior is the horizontal one"
    with pytest.raises(ValueError, match="dots_B"):
        plane_prior_from_dots(np.full((2, 3), np.nan))
