"""Tests for vfdrake.control.screw_trajectory (thesis eqs. 2.26-2.31) with a fake SCARA IK."""
import numpy as np
import pytest

from vfdrake.control.screw_trajectory import (
    ScrewTrajectoryGenerator, ToolKinematics, integrate_screw, screw_step_transform,
)
from vfdrake.geometry import make_pose, pose_error, rotation_from_rotvec

PERIOD = 1.0 / 30.0
DOWN = rotation_from_rotvec([np.pi, 0.0, 0.0])


class FakeUnreachableError(ValueError):
    """Stands in for vfdrake.kinematics.UnreachableError."""


def rot_z(angle):
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def wrap_near(angle, reference):
    return reference + (angle - reference + np.pi) % (2 * np.pi) - np.pi


class FakeScara:
    """Closed-form SCARA: q = (shoulder, elbow, z slide, wrist yaw); tool points straight down."""

    def __init__(self, l1=0.4, l2=0.3):
        self.l1, self.l2 = l1, l2

    def fk_tool(self, q):
        q1, q2, z, q4 = q
        x = self.l1 * np.cos(q1) + self.l2 * np.cos(q1 + q2)
        y = self.l1 * np.sin(q1) + self.l2 * np.sin(q1 + q2)
        return make_pose(rot_z(q1 + q2 + q4) @ DOWN, [x, y, z])

    def ik(self, X_BT, q_reference):
        M = X_BT[:3, :3] @ DOWN.T
        if abs(M[2, 2] - 1.0) > 1e-9:
            raise FakeUnreachableError("tool must point straight down")
        phi = np.arctan2(M[1, 0], M[0, 0])
        x, y, z = X_BT[:3, 3]
        c2 = (x * x + y * y - self.l1 ** 2 - self.l2 ** 2) / (2 * self.l1 * self.l2)
        if abs(c2) > 1.0:
            raise FakeUnreachableError(f"point at radius {np.hypot(x, y):.3f} m out of reach")
        q2 = np.arccos(c2) * (1.0 if q_reference[1] >= 0 else -1.0)
        q1 = np.arctan2(y, x) - np.arctan2(self.l2 * np.sin(q2), self.l1 + self.l2 * np.cos(q2))
        q1 = wrap_near(q1, q_reference[0])
        q4 = wrap_near(phi - q1 - q2, q_reference[3])
        return np.array([q1, q2, z, q4])


class FlippingScara(FakeScara):
    """Returns the other elbow branch: a jump the generator must refuse."""

    def ik(self, X_BT, q_reference):
        q_flipped = np.array(q_reference, float)
        q_flipped[1] = -q_flipped[1]
        return super().ik(X_BT, q_flipped)


def test_protocol_and_fake_ik_round_trip():
    arm = FakeScara()
    assert isinstance(arm, ToolKinematics)
    rng = np.random.default_rng(0)
    for _ in range(10):
        q = np.array([rng.uniform(-2, 2), rng.uniform(0.3, 2.5), rng.uniform(0, 0.3), rng.uniform(-2, 2)])
        np.testing.assert_allclose(arm.ik(arm.fk_tool(q), q), q, atol=1e-9)


def test_step_transform_is_thesis_form_and_angle_axis():
    rng = np.random.default_rng(1)
    screw = rng.normal(0, 0.5, 6)
    S = screw_step_transform(screw, PERIOD)
    K = PERIOD * screw[3:]                                 # eq. 2.26
    theta = np.linalg.norm(K)
    kx, ky, kz = K / theta
    s, c, v = np.sin(theta), np.cos(theta), 1 - np.cos(theta)
    R_227 = np.array([[kx * kx * v + c, kx * ky * v - kz * s, kx * kz * v + ky * s],
                      [kx * ky * v + kz * s, ky * ky * v + c, ky * kz * v - kx * s],
                      [kx * kz * v - ky * s, ky * kz * v + kx * s, kz * kz * v + c]])
    np.testing.assert_allclose(S[:3, :3], R_227, atol=1e-14, err_msg="eq. 2.27")
    np.testing.assert_allclose(S[:3, 3], PERIOD * screw[:3], atol=1e-15, err_msg="eq. 2.28-2.29")


def test_tool_reference_and_base_reference_agree_to_second_order():
    rng = np.random.default_rng(2)
    X_BG = make_pose(rotation_from_rotvec(rng.normal(0, 1, 3)), rng.normal(0, 0.5, 3))
    screw_tool = rng.normal(0, 0.2, 6)
    X_tool = integrate_screw(X_BG, screw_tool, PERIOD, "tool")
    np.testing.assert_allclose(X_tool[:3, 3], X_BG[:3, 3] + PERIOD * screw_tool[:3], atol=1e-15,
                               err_msg="tool reference: p_new = p_BG + h T")
    np.testing.assert_allclose(X_tool[:3, :3], rotation_from_rotvec(PERIOD * screw_tool[3:]) @ X_BG[:3, :3],
                               atol=1e-14)
    # the same motion as a base-origin screw: T_0 = T_G - Omega x p_BG
    screw_base = screw_tool.copy()
    screw_base[:3] -= np.cross(screw_tool[3:], X_BG[:3, 3])
    differences = []
    for h in (PERIOD, PERIOD / 10):
        X_base = integrate_screw(X_BG, screw_base, h)
        X_tool = integrate_screw(X_BG, screw_tool, h, "tool")
        np.testing.assert_allclose(X_base[:3, :3], X_tool[:3, :3], atol=1e-14)
        differences.append(np.linalg.norm(X_base[:3, 3] - X_tool[:3, 3]))
        bound = 0.5 * np.linalg.norm(screw_tool[3:]) ** 2 * np.linalg.norm(X_BG[:3, 3]) * h ** 2
        assert differences[-1] <= bound, f"h={h}: differ by {differences[-1]:.2e} m > {bound:.2e} m"
    ratio = differences[0] / differences[1]
    assert 90 < ratio < 110, f"difference must shrink like h^2 (ratio {ratio:.1f} for h/10)"


def test_generator_step_reaches_pose_and_constant_velocity():
    arm = FakeScara()
    generator = ScrewTrajectoryGenerator(arm, PERIOD)
    q = np.array([0.3, 1.2, 0.1, -0.4])
    screw = np.array([0.05, -0.03, 0.02, 0.0, 0.0, 0.3])
    result = generator.step(q, screw)
    assert result.status == "ok" and result.scale == 1.0
    expected = integrate_screw(arm.fk_tool(q), screw, PERIOD, "tool")
    dt, dr = pose_error(arm.fk_tool(result.q_reference), expected)
    assert dt < 1e-12 and dr < 1e-9, "q(t+h) must reach the stepped pose (eq. 2.30)"
    np.testing.assert_allclose(result.qdot_reference, (result.q_reference - q) / PERIOD, atol=1e-12)


def test_base_reference_generator_uses_eq_2_30():
    arm = FakeScara()
    generator = ScrewTrajectoryGenerator(arm, PERIOD, reference="base")
    q = np.array([0.3, 1.2, 0.1, -0.4])
    screw = np.array([0.05, -0.03, 0.02, 0.0, 0.0, 0.3])
    result = generator.step(q, screw)
    X = arm.fk_tool(q)
    S = screw_step_transform(screw, PERIOD)
    dt, dr = pose_error(arm.fk_tool(result.q_reference), S @ X)
    assert dt < 1e-12 and dr < 1e-9


def test_straight_line_over_many_steps():
    arm = FakeScara()
    generator = ScrewTrajectoryGenerator(arm, PERIOD, max_joint_speed=3.0)
    q = np.array([0.2, 1.4, 0.05, 0.0])
    start = arm.fk_tool(q)[:3, 3]
    screw = np.array([0.03, 0.04, 0.0, 0.0, 0.0, 0.2])
    for _ in range(30):
        result = generator.step(q, screw)
        assert result.status == "ok", result.message
        q = result.q_reference
    end = arm.fk_tool(q)[:3, 3]
    np.testing.assert_allclose(end - start, 1.0 * screw[:3], atol=1e-9,
                               err_msg="tool-referenced screw moves the tool origin in a straight line")


def test_unreachable_step_holds_with_reason():
    arm = FakeScara()
    generator = ScrewTrajectoryGenerator(arm, PERIOD)
    q = np.array([0.0, 0.02, 0.1, 0.0])                    # almost stretched: radius ~0.7 m
    outward = np.array([1.0, 0.0, 0.0, 0.0, 0.0, 0.0])     # 33 mm outward in one sample
    result = generator.step(q, outward)
    assert result.status == "hold" and "out of reach" in result.message
    np.testing.assert_array_equal(result.q_reference, q)
    np.testing.assert_array_equal(result.qdot_reference, np.zeros(4))
    tilted = np.array([0.0, 0.0, 0.0, 0.5, 0.0, 0.0])      # omega_x: orientation unreachable
    assert generator.step(np.array([0.3, 1.2, 0.1, 0.0]), tilted).status == "hold"
    bad = generator.step(q, [np.nan, 0, 0, 0, 0, 0])
    assert bad.status == "hold" and "NaN" in bad.message


def test_joint_speed_limit_scales_step_along_screw():
    arm = FakeScara()
    limit = np.array([0.5, 0.5, 0.5, 0.5])
    generator = ScrewTrajectoryGenerator(arm, PERIOD, max_joint_speed=limit)
    q = np.array([0.3, 1.2, 0.1, -0.4])
    screw = np.array([0.2, -0.1, 0.05, 0.0, 0.0, 1.0])
    result = generator.step(q, screw)
    assert result.status == "scaled" and 0.0 < result.scale < 1.0, result
    assert np.all(np.abs(result.qdot_reference) <= limit + 1e-9), result.qdot_reference
    expected = integrate_screw(arm.fk_tool(q), result.scale * screw, PERIOD, "tool")
    dt, dr = pose_error(arm.fk_tool(result.q_reference), expected)
    assert dt < 1e-5 and dr < 1e-3, f"scaled step must lie along the same screw ({dt:.2e} m)"


def test_branch_jump_is_held():
    generator = ScrewTrajectoryGenerator(FlippingScara(), PERIOD, max_joint_speed=2.0)
    q = np.array([0.3, 1.2, 0.1, -0.4])
    result = generator.step(q, np.array([0.01, 0.0, 0.0, 0.0, 0.0, 0.0]))
    assert result.status == "hold" and "jumps" in result.message, result


def test_bad_configuration_rejected():
    with pytest.raises(ValueError, match="period"):
        ScrewTrajectoryGenerator(FakeScara(), 0.0)
    with pytest.raises(ValueError, match="reference"):
        ScrewTrajectoryGenerator(FakeScara(), PERIOD, reference="world")
    with pytest.raises(ValueError, match="6 entries"):
        screw_step_transform(np.zeros(4), PERIOD)


def test_joint_space_shortening_reports_the_executed_fraction():
    # Near the stretched elbow the joint step is not proportional to the Cartesian one: after
    # shortening the step to 0.999 / ratio the re-solved IK still exceeds the limit (by ~6 % here),
    # so the generator shortens it linearly in joint space and must divide `scale` by that ratio
    # too. Then the binding joint sits exactly at its limit and fk(q) is the pose `scale` of the
    # way along the screw (measured 1.1e-5 m off, second order; a stale scale is 0.8 mm off).
    arm = FakeScara()
    limit = 1.0
    generator = ScrewTrajectoryGenerator(arm, PERIOD, max_joint_speed=limit)
    q = np.array([0.0, 0.317, 0.1, 0.0])
    screw = np.array([-0.221, 0.868, 0.0, 0.0, 0.0, 0.0])
    X = arm.fk_tool(q)
    first_ratio = np.abs(arm.ik(integrate_screw(X, screw, PERIOD, "tool"), q) - q).max() / (PERIOD * limit)
    shortened = integrate_screw(X, 0.999 / first_ratio * screw, PERIOD, "tool")
    second_ratio = np.abs(arm.ik(shortened, q) - q).max() / (PERIOD * limit)
    assert 1.0 < second_ratio < 1.1, f"the case must need the joint-space shortening, ratio {second_ratio:.4f}"
    result = generator.step(q, screw)
    assert result.status == "scaled", result
    assert np.abs(result.qdot_reference).max() == pytest.approx(limit, rel=1e-12), result.qdot_reference
    dt, _ = pose_error(arm.fk_tool(result.q_reference), integrate_screw(X, result.scale * screw, PERIOD, "tool"))
    assert dt < 2e-5, f"executed pose {dt * 1e3:.3f} mm from the reported fraction of the screw step"


def run_joint_move(q0, goal, limit, h=1.0 / 15.0, ramp=0.4, samples=200):
    from vfdrake.control.screw_trajectory import joint_move_velocity
    q, v, path, speeds = np.asarray(q0, float), np.zeros(len(q0)), [], []
    for _ in range(samples):
        v = joint_move_velocity(q, v, goal, limit, h, ramp)
        q = q + h * v
        path.append(q.copy())
        speeds.append(v.copy())
    return np.array(path), np.array(speeds)


def test_joint_move_lands_on_the_goal_synchronized_with_bounded_speed_and_acceleration():
    q0, goal = np.array([0.0, 0.2, -0.1, 0.0, 1.0, 0.0]), np.array([0.5, 0.1, -0.1, -0.8, 0.2, 0.3])
    limit, h, ramp = np.array([0.9, 0.9, 0.9, 2.2, 2.2, 2.6]), 1.0 / 15.0, 0.4
    path, speeds = run_joint_move(q0, goal, limit, h, ramp)
    np.testing.assert_allclose(path[-1], goal, atol=1e-12, err_msg="the move ends exactly on the goal")
    # Synchronized: every sample lies on the straight joint-space line from q0 to the goal,
    # never beyond it (no overshoot of the reference).
    s = (path - q0) @ (goal - q0) / ((goal - q0) @ (goal - q0))
    np.testing.assert_allclose(path, q0 + s[:, None] * (goal - q0), atol=1e-12)
    assert np.all(np.diff(s) >= -1e-12) and s.max() <= 1.0 + 1e-12, "monotonic, never past the goal"
    fraction = np.max(np.abs(speeds) / limit, axis=1)
    assert fraction.max() <= 1.0 + 1e-12, "no joint above its limit"
    assert np.isclose(fraction.max(), 1.0), "a long move reaches the speed limit"
    # Ramps: the speed fraction changes by h / ramp per sample (braking: within 3 %), except
    # on the last sample, which lands on the goal.
    moving = np.flatnonzero(fraction > 0)
    steps = np.abs(np.diff(fraction[:moving[-1]]))
    assert steps.max() <= 1.03 * h / ramp, f"largest change of the speed fraction {steps.max():.4f} per sample"


def test_joint_move_short_move_and_at_the_goal():
    from vfdrake.control.screw_trajectory import joint_move_velocity
    limit = np.full(6, 1.0)
    np.testing.assert_array_equal(joint_move_velocity(np.ones(6), np.zeros(6), np.ones(6), limit, 0.1), np.zeros(6))
    path, _ = run_joint_move(np.zeros(6), np.full(6, 1e-3), limit, h=0.1, ramp=0.4, samples=20)
    np.testing.assert_allclose(path[-1], 1e-3, atol=1e-15)
    with pytest.raises(ValueError, match="speed_limit"):
        joint_move_velocity(np.zeros(6), np.zeros(6), np.ones(6), np.zeros(6), 0.1)
