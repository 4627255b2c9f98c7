"""Tests of vfdrake.kinematics: closed-form FK/IK of the IRB-2000-like arm, against Drake's plant."""
from pathlib import Path

import numpy as np
import pytest

from vfdrake.geometry import make_pose, rotation_from_rotvec, rotvec_from_rotation
from vfdrake.kinematics import (
    DEFAULT_ARM, JOINT_NAMES, ArmKinematics, UnreachableError, rot_x, rot_y, rot_z,
)

URDF_PATH = Path(__file__).resolve().parents[1] / "models" / "irb2000" / "irb2000.urdf"
TWO_PI = 2.0 * np.pi


def angle_difference(a, b):
    """Element-wise difference a - b wrapped to (-pi, pi]."""
    return np.mod(np.asarray(a) - np.asarray(b) + np.pi, TWO_PI) - np.pi


def pose_errors(X_a, X_b):
    """(translation error in m, rotation error in rad) without arccos precision loss."""
    translation = float(np.linalg.norm(X_a[:3, 3] - X_b[:3, 3]))
    rotation = float(np.linalg.norm(rotvec_from_rotation(X_a[:3, :3].T @ X_b[:3, :3])))
    return translation, rotation


def random_regular_configurations(arm, count, seed):
    """Configurations inside limits away from wrist, elbow and shoulder singularities."""
    rng = np.random.default_rng(seed)
    configurations = []
    while len(configurations) < count:
        q = rng.uniform(arm.q_lower, arm.q_upper)
        if abs(np.sin(q[4])) < 1e-3:
            continue
        if abs(q[2] - arm.elbow_singular_q3) < 0.02:
            continue
        if np.hypot(*arm.wrist_center(q)[:2]) < 1e-3:
            continue
        configurations.append(q)
    return np.array(configurations)


def random_tool(seed):
    rng = np.random.default_rng(seed)
    return make_pose(rotation_from_rotvec(rng.normal(size=3)), rng.uniform(-0.1, 0.2, size=3))


def test_zero_configuration_matches_the_fixed_geometry():
    X_BF = DEFAULT_ARM.fk(np.zeros(6))
    np.testing.assert_allclose(DEFAULT_ARM.wrist_center(np.zeros(6)), [0.85, 0.0, 0.75 + 0.71 + 0.125],
                               atol=1e-15, err_msg="wrist centre at q = 0")
    np.testing.assert_allclose(X_BF[:3, 3], [0.95, 0.0, 1.585], atol=1e-15, err_msg="flange origin at q = 0")
    np.testing.assert_allclose(X_BF[:3, :3], rot_y(np.pi / 2), atol=1e-15,
                               err_msg="flange orientation at q = 0 must be RotY(+90 deg)")
    # Positive q2 leans the upper arm toward +x; positive q3 tilts the forearm down.
    assert DEFAULT_ARM.wrist_center([0, 0.1, 0, 0, 0, 0])[0] > 0.85 + 1e-3, "q2 > 0 must move the wrist to +x"
    assert DEFAULT_ARM.wrist_center([0, 0, 0.1, 0, 0, 0])[2] < 1.585 - 1e-3, "q3 > 0 must lower the wrist"


def test_ik_round_trip_over_1000_random_configurations():
    arm = DEFAULT_ARM
    X_FT = random_tool(7)
    configurations = random_regular_configurations(arm, 1000, seed=1)
    rng = np.random.default_rng(2)
    worst_translation, worst_rotation, worst_q = 0.0, 0.0, 0.0
    for q in configurations:
        X_BT = arm.fk_tool(q, X_FT)
        solutions = arm.ik_all(X_BT, X_FT)
        match = np.abs(angle_difference(solutions.q, q)).max(axis=1)
        assert match.min() < 1e-7, f"original q {q} not among ik_all solutions (closest {match.min():.2e} rad)"
        assert solutions.within_limits[np.argmin(match)], f"in-limits q {q} flagged outside limits"
        q_reference = q + rng.normal(scale=0.05, size=6)
        q_ik = arm.ik(X_BT, q_reference, X_FT)
        assert arm.within_limits(q_ik), f"ik returned {q_ik} outside limits"
        translation, rotation = pose_errors(arm.fk_tool(q_ik, X_FT), X_BT)
        worst_translation = max(worst_translation, translation)
        worst_rotation = max(worst_rotation, rotation)
        # Every ik_all row must reproduce the pose too.
        for row in solutions.q:
            t, r = pose_errors(arm.fk_tool(row, X_FT), X_BT)
            assert t < 1e-9 and r < 1e-9, f"ik_all row {row} misses the pose by {t:.1e} m, {r:.1e} rad"
        worst_q = max(worst_q, np.abs(q_ik - q).max())
    assert worst_translation < 1e-9, f"IK->FK translation error {worst_translation:.2e} m"
    assert worst_rotation < 1e-9, f"IK->FK rotation error {worst_rotation:.2e} rad"
    assert worst_q < 1e-7, f"ik with a nearby reference should return the original q (max {worst_q:.2e} rad)"


def test_ik_picks_nearest_solution_and_2pi_equivalents():
    arm = DEFAULT_ARM
    q = np.radians([20.0, 30.0, 10.0, 40.0, 60.0, 200.0])   # q6 beyond 180 deg
    X_BF = arm.fk(q)
    np.testing.assert_allclose(arm.ik(X_BF, q), q, atol=1e-9,
                               err_msg="with the solution as reference, ik must return it (q6 = 200 deg)")
    q_near_minus = q.copy()
    q_near_minus[5] -= TWO_PI
    np.testing.assert_allclose(arm.ik(X_BF, q_near_minus), q_near_minus, atol=1e-9,
                               err_msg="reference near q6 = -160 deg must give -160 deg")
    flipped = np.array([q[0], q[1], q[2], q[3] - np.pi, -q[4], q[5] - np.pi])
    result = arm.ik(X_BF, flipped + 0.01)
    np.testing.assert_allclose(result, flipped, atol=1e-9, err_msg="reference near the wrist flip must give it")
    assert pose_errors(arm.fk(result), X_BF)[0] < 1e-12


def test_wrist_singularity_keeps_q4_reference():
    arm = DEFAULT_ARM
    q = np.array([0.2, 0.3, 0.1, 0.7, 0.0, 0.4])
    X_BF = arm.fk(q)
    q_reference = np.array([0.2, 0.3, 0.1, 1.0, 0.05, 0.0])
    result = arm.ik(X_BF, q_reference)
    assert result[3] == pytest.approx(1.0, abs=1e-12), f"q4 must stay at the reference, got {result[3]}"
    assert result[5] == pytest.approx(0.7 + 0.4 - 1.0, abs=1e-9), f"q6 must take q4 + q6 - q4_ref, got {result[5]}"
    translation, rotation = pose_errors(arm.fk(result), X_BF)
    assert translation < 1e-12 and rotation < 1e-12, f"singular-wrist IK misses by {translation} m, {rotation} rad"


def test_shoulder_singularity_keeps_q1_reference():
    arm = DEFAULT_ARM
    q2 = -np.arctan2(arm.d4, arm.a2 + arm.a3)    # wrist centre on the joint-1 axis with q3 = 0
    q = np.array([0.5, q2, 0.0, 0.3, 0.8, -0.2])
    assert np.hypot(*arm.wrist_center(q)[:2]) < 1e-12
    result = arm.ik(arm.fk(q), np.array([0.5, 0.0, 0.0, 0.0, 0.5, 0.0]))
    assert result[0] == pytest.approx(0.5, abs=1e-12), f"q1 must stay at the reference, got {result[0]}"
    assert pose_errors(arm.fk(result), arm.fk(q))[0] < 1e-12


def test_jacobian_matches_finite_differences():
    arm = ArmKinematics(X_FT=random_tool(11))
    step = 1e-6
    for q in random_regular_configurations(arm, 20, seed=4):
        J = arm.jacobian(q)
        X = arm.fk_tool(q)
        J_numeric = np.empty((6, 6))
        for i in range(6):
            dq = np.zeros(6)
            dq[i] = step
            X_plus, X_minus = arm.fk_tool(q + dq), arm.fk_tool(q - dq)
            omega_skew = (X_plus[:3, :3] - X_minus[:3, :3]) / (2 * step) @ X[:3, :3].T
            J_numeric[:3, i] = [omega_skew[2, 1], omega_skew[0, 2], omega_skew[1, 0]]
            J_numeric[3:, i] = (X_plus[:3, 3] - X_minus[:3, 3]) / (2 * step)
        np.testing.assert_allclose(J, J_numeric, atol=1e-7, err_msg=f"Jacobian vs finite differences, q={q}")


def test_unreachable_pose_says_reach():
    X_far = make_pose(rot_y(np.pi), [3.0, 0.0, 1.0])
    with pytest.raises(UnreachableError, match="reach") as info:
        DEFAULT_ARM.ik(X_far, np.zeros(6))
    assert "1.569" in str(info.value), f"message should give the max reach: {info.value}"
    assert isinstance(info.value, ValueError)
    assert len(DEFAULT_ARM.ik_all(X_far).q) == 0


def test_pose_outside_joint_limits_names_the_joint():
    arm = DEFAULT_ARM
    X_BF = arm.fk(np.radians([0.0, 30.0, 10.0, 0.0, 150.0, 0.0]))   # q5 beyond +/-125 deg in every branch
    solutions = arm.ik_all(X_BF)
    assert len(solutions.q) == 8 and not solutions.within_limits.any()
    with pytest.raises(UnreachableError, match="joint5"):
        arm.ik(X_BF, np.zeros(6))
    X_behind = make_pose(rot_y(np.pi), [-1.0, 0.0, 1.0])             # needs q1 = 180 deg
    with pytest.raises(UnreachableError, match="joint1"):
        arm.ik(X_behind, np.zeros(6))


def test_bad_inputs_raise_value_error():
    X_nan = np.eye(4)
    X_nan[0, 3] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        DEFAULT_ARM.ik(X_nan, np.zeros(6))
    X_sheared = np.eye(4)
    X_sheared[0, 1] = 0.3
    with pytest.raises(ValueError, match="non-rigid"):
        DEFAULT_ARM.ik_all(X_sheared)
    with pytest.raises(ValueError, match="X_FT"):
        DEFAULT_ARM.fk_tool(np.zeros(6), X_FT=2 * np.eye(4))
    with pytest.raises(ValueError, match="6 joint angles"):
        DEFAULT_ARM.fk(np.zeros(5))
    with pytest.raises(ValueError, match="q_reference"):
        DEFAULT_ARM.ik(DEFAULT_ARM.fk(np.zeros(6)), [0, 0, np.nan, 0, 0, 0])
    assert not DEFAULT_ARM.within_limits(np.radians([175.0, 0, 0, 0, 0, 0]))
    assert DEFAULT_ARM.within_limits(np.radians([169.0, 100, -100, 179, 120, 260]))


def test_drawing_workspace_is_reachable():
    """Box x in [0.8, 1.3], y in [-0.4, 0.4]: flange down for z in [0.85, 1.25] and yaw +/-90 deg;
    flange toward +x for z in [0.8, 1.1] and roll +/-90 deg."""
    arm = DEFAULT_ARM
    failures = []
    q_down = np.radians([0.0, 20.0, 0.0, 0.0, 70.0, 0.0])
    for x in (0.8, 1.05, 1.3):
        for y in (-0.4, 0.0, 0.4):
            for z in (0.85, 1.05, 1.25):
                for yaw in np.radians([-90.0, -45.0, 0.0, 45.0, 90.0]):
                    try:
                        arm.ik(make_pose(rot_z(yaw) @ rot_y(np.pi), [x, y, z]), q_down)
                    except UnreachableError as error:
                        failures.append(("down", x, y, z, np.degrees(yaw), str(error)))
            for z in (0.8, 0.95, 1.1):
                for roll in np.radians([-90.0, 0.0, 90.0]):
                    try:
                        arm.ik(make_pose(rot_x(roll) @ rot_y(np.pi / 2), [x, y, z]), np.zeros(6))
                    except UnreachableError as error:
                        failures.append(("toward +x", x, y, z, np.degrees(roll), str(error)))
    assert not failures, f"{len(failures)} workspace poses unreachable, e.g. {failures[:3]}"


def _drake_plant():
    from pydrake.multibody.parsing import Parser
    from pydrake.multibody.plant import MultibodyPlant

    plant = MultibodyPlant(time_step=0.0)
    Parser(plant).AddModels(str(URDF_PATH))
    plant.WeldFrames(plant.world_frame(), plant.GetFrameByName("base_link"))
    plant.Finalize()
    return plant


def test_urdf_matches_closed_form_in_drake():
    from pydrake.multibody.tree import JacobianWrtVariable

    plant = _drake_plant()
    arm = DEFAULT_ARM
    assert plant.num_positions() == 6 and plant.num_actuators() == 6
    assert [plant.get_joint_actuator(i).name() for i in plant.GetJointActuatorIndices()] == list(JOINT_NAMES)
    np.testing.assert_allclose(plant.GetPositionLowerLimits(), arm.q_lower, atol=1e-12,
                               err_msg="URDF lower limits differ from ArmKinematics.q_lower")
    np.testing.assert_allclose(plant.GetPositionUpperLimits(), arm.q_upper, atol=1e-12,
                               err_msg="URDF upper limits differ from ArmKinematics.q_upper")
    context = plant.CreateDefaultContext()
    flange = plant.GetFrameByName("flange")
    world = plant.world_frame()
    rng = np.random.default_rng(5)
    worst = 0.0
    for index in range(100):
        q = rng.uniform(arm.q_lower, arm.q_upper)
        plant.SetPositions(context, q)
        X_WF_drake = plant.CalcRelativeTransform(context, world, flange).GetAsMatrix4()
        worst = max(worst, np.abs(X_WF_drake - arm.fk(q)).max())
        if index < 10:
            J_drake = plant.CalcJacobianSpatialVelocity(context, JacobianWrtVariable.kQDot, flange,
                                                        np.zeros(3), world, world)
            np.testing.assert_allclose(arm.jacobian(q), J_drake, atol=1e-9,
                                       err_msg=f"Jacobian differs from Drake's at q = {q}")
    assert worst < 1e-9, f"closed-form FK differs from Drake's by {worst:.2e}"


def test_forward_kinematics_fast_path_equals_the_frames_to_the_last_bit():
    """fk's flange pose without the joint axes (issue 16 item 3) is _frames's, bit for bit."""
    from vfdrake.kinematics import DEFAULT_ARM
    rng = np.random.default_rng(2)
    for _ in range(200):
        q = rng.uniform(DEFAULT_ARM.q_lower, DEFAULT_ARM.q_upper)
        assert np.array_equal(DEFAULT_ARM.fk(q), DEFAULT_ARM._frames(q)[2])
