"""Tests for vfdrake.control.force_law (thesis eqs. 2.46-2.49) on a 1-D spring contact model."""
from fractions import Fraction

import numpy as np
import pytest

from vfdrake.control.force_law import (
    ContactMode, ForceController, combined_force_vision_velocity, force_rate,
)

PERIOD = 1.0 / 30.0
K_Z = 400.0                       # N/m, thesis's pen/environment stiffness
P_TRUE = (0.05, -0.03, 0.20)      # board Z = p1 X + p2 Y + p4


def board_force(p_tip, board_shift=0.0, p=P_TRUE):
    """Eq. 2.46 for a board below the pen: F = k_z * penetration (>= 0)."""
    surface = p[0] * p_tip[0] + p[1] * p_tip[1] + p[2] + board_shift
    return K_Z * max(0.0, surface - p_tip[2])


def run(controller, p_tip, steps, vision_xy=(0.0, 0.0), p_hat=P_TRUE, board_shift=lambda k: 0.0):
    forces, modes, p_tip = [], [], np.array(p_tip, float)
    for k in range(steps):
        force = board_force(p_tip, board_shift(k))
        result = controller.step(force, vision_xy, p_hat, t=k * PERIOD)
        forces.append(force)
        modes.append(result.mode)
        p_tip = p_tip + PERIOD * result.velocity
    return np.array(forces), modes, p_tip, result


def test_force_rate_and_combined_law_signs():
    assert force_rate(2.0, 1.5, 0.01) == pytest.approx(0.005)
    v = combined_force_vision_velocity((0.02, -0.01), P_TRUE, 2.0, 2.0, 0.01)
    normal = np.array([P_TRUE[0], P_TRUE[1], -1.0])
    assert abs(normal @ v) < 1e-15, "F = F_r: the combined velocity must stay in the plane (eq. 2.48)"
    np.testing.assert_allclose(v[:2], (0.02, -0.01))
    too_light = combined_force_vision_velocity((0.02, -0.01), P_TRUE, 1.0, 2.0, 0.01)
    assert too_light[2] < v[2], "too little force: move down into a board below the pen"
    too_hard = combined_force_vision_velocity((0.0, 0.0), P_TRUE, 3.0, 2.0, 0.01, press_direction_z=1.0)
    assert too_hard[2] == pytest.approx(-0.01), "pressing along +z: too much force moves -z"


def test_force_law_is_generic_over_scalar_types():
    exact = combined_force_vision_velocity((Fraction(1, 50), Fraction(0)), (Fraction(1, 20), 0),
                                           Fraction(3, 2), Fraction(2), Fraction(1, 100), press_direction_z=-1)
    assert exact.dtype == object and exact[2] == Fraction(1, 1000) - Fraction(1, 200)
    autodiff = pytest.importorskip("pydrake.autodiffutils")
    AutoDiffXd = autodiff.AutoDiffXd
    force = AutoDiffXd(1.5, np.array([1.0]))
    v = combined_force_vision_velocity((0.02, 0.0), P_TRUE, force, 2.0, 0.01)
    assert v[2].value() == pytest.approx(P_TRUE[0] * 0.02 - 0.005)
    assert v[2].derivatives()[0] == pytest.approx(0.01), "d Zdot / d F = -press_direction * K_F"


def test_guarded_approach_then_force_regulation():
    controller = ForceController(force_gain=0.01, approach_speed=0.02)
    start = np.array([0.5, 0.1, 0.0])
    start[2] = P_TRUE[0] * 0.5 + P_TRUE[1] * 0.1 + P_TRUE[2] + 0.01      # 10 mm above the board
    forces, modes, _, _ = run(controller, start, 150)
    first_contact = modes.index(ContactMode.CONTACT)
    assert set(modes[:first_contact]) == {ContactMode.APPROACH}
    assert 0.4 < first_contact * PERIOD < 0.7, "10 mm at 20 mm/s takes ~0.5 s"
    assert controller.first_contact_time == pytest.approx(first_contact * PERIOD)
    assert abs(forces[-1] - 2.0) < 0.01, f"force should settle at F_r = 2 N, got {forces[-1]:.3f} N"
    assert max(forces) < 15.0


def test_feed_forward_keeps_force_on_a_tilted_board():
    errors = {}
    for name, p_hat in (("feed-forward", P_TRUE), ("none", (0.0, 0.0, 0.0))):
        controller = ForceController(force_gain=0.01)
        controller.reset(ContactMode.CONTACT)
        start = np.array([0.5, 0.1, 0.0])
        start[2] = P_TRUE[0] * 0.5 + P_TRUE[1] * 0.1 + P_TRUE[2] - 2.0 / K_Z   # 2 N
        forces, modes, _, _ = run(controller, start, 120, vision_xy=(0.04, 0.0), p_hat=p_hat)
        errors[name] = np.max(np.abs(forces[60:] - 2.0))
        assert set(modes) == {ContactMode.CONTACT}
    assert errors["feed-forward"] < 1e-9, errors
    assert errors["none"] > 0.1, f"without feed-forward the tilt (p1 = 0.05) should cost force: {errors}"


def test_contact_loss_vision_holds_and_force_loop_returns():
    controller = ForceController(force_gain=0.01)
    controller.reset(ContactMode.CONTACT)
    start = np.array([0.5, 0.1, P_TRUE[0] * 0.5 + P_TRUE[1] * 0.1 + P_TRUE[2] - 2.0 / K_Z])
    drop = lambda k: -0.01 if k >= 10 else 0.0                           # board drops 10 mm
    forces, modes, end, _ = run(controller, start, 240, board_shift=drop)
    assert ContactMode.CONTACT_LOST in modes, "a 10 mm drop must be detected as contact loss"
    lost_at = modes.index(ContactMode.CONTACT_LOST)
    assert modes[-1] == ContactMode.CONTACT and abs(forces[-1] - 2.0) < 0.05, (modes[-1], forces[-1])
    np.testing.assert_allclose(end[:2], start[:2], atol=1e-12, err_msg="vision keeps the XY position")
    assert lost_at <= 10 + controller.config.loss_samples


def test_safety_stop_on_force_limit_and_bad_input():
    controller = ForceController()
    controller.reset(ContactMode.CONTACT)
    start = np.array([0.5, 0.1, P_TRUE[0] * 0.5 + P_TRUE[1] * 0.1 + P_TRUE[2] - 2.0 / K_Z])
    shift = lambda k: 0.05 if k >= 5 else 0.0                             # board jumps up 50 mm
    forces, modes, _, result = run(controller, start, 20, vision_xy=(0.02, 0.0), board_shift=shift)
    assert modes[5] == ContactMode.STOPPED, f"20 N must trip the 15 N limit, modes {modes[:7]}"
    assert result.retract_requested and not np.any(result.velocity)
    assert set(modes[5:]) == {ContactMode.STOPPED}, "stop is latched"
    controller.reset()
    assert controller.mode == ContactMode.APPROACH and not controller.retract_requested
    result = controller.step(float("nan"))
    assert result.mode == ContactMode.STOPPED and "invalid" in result.message
    with pytest.raises(ValueError, match="threshold"):
        ForceController(contact_threshold=0.05, loss_threshold=0.1)
