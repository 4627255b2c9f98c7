"""Tests for vfdrake.control.ibvs (thesis eqs. 2.24-2.25) on a pure kinematic simulation."""
import numpy as np
import pytest

from vfdrake.camera import make_K, project_points
from vfdrake.control.ibvs import IbvsController, saturate_screw
from vfdrake.control.image_jacobian import (
    depths_from_points, expand_screw, plane_constrained_jacobian, select_dof, stereo_jacobian,
)
from vfdrake.control.screw_trajectory import integrate_screw
from vfdrake.geometry import make_pose, pose_error, rotation_from_rotvec, transform_points

PERIOD = 1.0 / 30.0
GAIN = 2.0
P_TRUE = np.array([0.05, -0.03, 0.25])           # plane Z = p1 X + p2 Y + p4 (about 3.4 deg tilt)
GRIPPER_POINTS = np.array([[0.03, 0.02, 0.0], [-0.03, 0.025, 0.01], [0.025, -0.02, 0.02],
                           [-0.02, -0.03, -0.01]])
DOWN = rotation_from_rotvec([np.pi, 0.0, 0.0])   # gripper z-axis pointing down


def look_at(eye, target):
    eye = np.asarray(eye, float)
    z = np.asarray(target, float) - eye
    z /= np.linalg.norm(z)
    down = np.array([0.0, 0.0, -1.0])
    y = down - (down @ z) * z
    y /= np.linalg.norm(y)
    return make_pose(np.column_stack([np.cross(y, z), y, z]), eye)


TARGET = np.array([0.6, 0.0, 0.3])
X_BC1 = look_at([2.2, 0.35, 1.2], TARGET)        # ~1.8 m away, 0.7 m baseline
X_BC2 = look_at([2.2, -0.35, 1.2], TARGET)
K1 = make_K(850.0, 845.0, 160.0, 120.0)
K2 = make_K(830.0, 840.0, 155.0, 125.0, gamma=2.5)


def observe(X_BG, p_GQ):
    p_BQ = transform_points(X_BG, p_GQ)
    return (project_points(K1, X_BC1, p_BQ), project_points(K2, X_BC2, p_BQ),
            depths_from_points(p_BQ, X_BC1), depths_from_points(p_BQ, X_BC2))


def simulate(controller, X_start, X_goal, p_GQ, seconds=3.0, p_hat=None):
    """Integrate the tool pose with the screw (identity 'IK' on poses), return times, |e|, pose."""
    ref1, ref2, _, _ = observe(X_goal, p_GQ)
    X = X_start.copy()
    times, norms, statuses = [], [], []
    for k in range(int(round(seconds / PERIOD))):
        uv1, uv2, Z1, Z2 = observe(X, p_GQ)
        result = controller.step(uv1, uv2, ref1, ref2, Z1, Z2, p_BR=X[:3, 3], p_hat=p_hat)
        times.append(k * PERIOD)
        norms.append(np.linalg.norm(result.error))
        statuses.append(result.status)
        X = integrate_screw(X, result.screw, PERIOD, "tool")
    return np.array(times), np.array(norms), statuses, X


def decay_rate(times, norms, t1=0.5, t2=2.5):
    i1, i2 = np.searchsorted(times, [t1, t2])
    return -(np.log(norms[i2]) - np.log(norms[i1])) / (times[i2] - times[i1])


def start_goal(mode, rng):
    goal_p = TARGET + rng.uniform(-0.05, 0.05, 3)
    if mode == "6dof":
        R_goal = rotation_from_rotvec(rng.normal(0, 0.1, 3)) @ DOWN
        R_start = rotation_from_rotvec(rng.normal(0, 0.08, 3)) @ R_goal
    elif mode == "4dof":
        R_goal = rotation_from_rotvec([0, 0, rng.uniform(-0.5, 0.5)]) @ DOWN
        R_start = rotation_from_rotvec([0, 0, 0.15]) @ R_goal
    else:
        R_goal = R_start = DOWN
    start_p = goal_p + rng.uniform(-0.04, 0.04, 3)
    if mode == "plane":
        for p in (goal_p, start_p):
            p[2] = P_TRUE[0] * p[0] + P_TRUE[1] * p[1] + P_TRUE[2]
    return make_pose(R_start, start_p), make_pose(R_goal, goal_p)


@pytest.mark.parametrize("mode", ["6dof", "4dof", "3dof", "plane"])
def test_ibvs_converges_exponentially_at_rate_gain(mode):
    rng = np.random.default_rng({"6dof": 1, "4dof": 2, "3dof": 3, "plane": 4}[mode])
    p_GQ = np.zeros((1, 3)) if mode in ("3dof", "plane") else GRIPPER_POINTS
    controller = IbvsController(K1, K2, X_BC1, X_BC2, mode=mode, gain=GAIN)
    X_start, X_goal = start_goal(mode, rng)
    times, norms, statuses, X_end = simulate(controller, X_start, X_goal, p_GQ,
                                             p_hat=P_TRUE if mode == "plane" else None)
    assert set(statuses) == {"ok"}, f"{mode}: unexpected statuses {set(statuses)}"
    rate = decay_rate(times, norms)
    discrete_rate = -np.log(1 - GAIN * PERIOD) / PERIOD         # Euler step of eq. 2.24
    assert rate == pytest.approx(discrete_rate, rel=0.05), \
        f"{mode}: image error decays at {rate:.3f}/s, expected ~K_v = {GAIN}/s ({discrete_rate:.3f} discrete)"
    dt, dr = pose_error(X_end, X_goal)
    assert norms[-1] < 1e-2 * norms[0] and dt < 2e-3, f"{mode}: not converged ({dt * 1e3:.2f} mm)"
    if mode == "plane":
        p = X_end[:3, 3]
        assert abs(P_TRUE[0] * p[0] + P_TRUE[1] * p[1] + P_TRUE[2] - p[2]) < 1e-9, "left the plane"
    if mode in ("4dof", "3dof", "plane"):
        assert abs(X_end[2, 2] + 1.0) < 1e-12, f"{mode}: gripper must stay pointing down"


def test_saturation_scales_whole_screw_and_keeps_direction():
    rng = np.random.default_rng(10)
    X_start, X_goal = start_goal("6dof", rng)
    X_start[:3, 3] += [0.2, -0.1, 0.1]
    ref1, ref2, _, _ = observe(X_goal, GRIPPER_POINTS)
    uv1, uv2, Z1, Z2 = observe(X_start, GRIPPER_POINTS)
    free = IbvsController(K1, K2, X_BC1, X_BC2, mode="6dof", gain=GAIN)
    limited = IbvsController(K1, K2, X_BC1, X_BC2, mode="6dof", gain=GAIN,
                             max_translational_speed=0.05, max_angular_speed=0.1)
    a = free.step(uv1, uv2, ref1, ref2, Z1, Z2, p_BR=X_start[:3, 3])
    b = limited.step(uv1, uv2, ref1, ref2, Z1, Z2, p_BR=X_start[:3, 3])
    assert a.status == "ok" and b.status == "saturated", (a.status, b.status, b.message)
    assert np.linalg.norm(b.screw[:3]) <= 0.05 + 1e-12 and np.linalg.norm(b.screw[3:]) <= 0.1 + 1e-12
    assert max(np.linalg.norm(b.screw[:3]) / 0.05, np.linalg.norm(b.screw[3:]) / 0.1) == pytest.approx(1.0)
    np.testing.assert_allclose(b.screw, a.screw * b.saturation_scale, atol=1e-12,
                               err_msg="saturation must preserve the screw direction")
    screw, scale = saturate_screw(np.array([0.3, 0.4, 0, 0, 0, 0.0]), 0.1, 1.0)
    assert scale == pytest.approx(0.2) and np.linalg.norm(screw) == pytest.approx(0.1)


def test_too_few_features_and_singular_jacobian_hold():
    rng = np.random.default_rng(11)
    X_start, X_goal = start_goal("6dof", rng)
    controller = IbvsController(K1, K2, X_BC1, X_BC2, mode="6dof", gain=GAIN)
    ref1, ref2, _, _ = observe(X_goal, GRIPPER_POINTS)
    uv1, uv2, Z1, Z2 = observe(X_start, GRIPPER_POINTS)
    # three features lost in both cameras: 3 rows for 6 unknowns
    lost = np.array([True, False, False, False])
    result = controller.step(uv1, uv2, ref1, ref2, Z1, Z2, X_start[:3, 3], valid_cam1=lost, valid_cam2=lost)
    assert result.status == "hold" and "too few" in result.message and not np.any(result.screw)
    # two points: rotation about the line through them is unobservable
    two = np.array([True, True, False, False])
    result = controller.step(uv1, uv2, ref1, ref2, Z1, Z2, X_start[:3, 3], valid_cam1=two, valid_cam2=two)
    assert result.status == "hold" and "singular" in result.message and not np.any(result.screw), result
    # three nearly collinear points: ill-conditioned -> damped, bounded motion
    collinear = np.array([[0.0, 0.0, 0.0], [0.03, 0.0, 0.0], [0.06, 0.001, 0.0]])
    r1, r2, _, _ = observe(X_goal, collinear)
    u1, u2, z1, z2 = observe(X_start, collinear)
    result = controller.step(u1, u2, r1, r2, z1, z2, X_start[:3, 3])
    assert result.status == "damped" and result.condition_number > controller.cond_limit, result
    assert np.all(np.isfinite(result.screw)) and np.linalg.norm(result.screw[3:]) < 1.0, result.screw
    # plane mode without a plane estimate; non-finite inputs
    plane = IbvsController(K1, K2, X_BC1, X_BC2, mode="plane", gain=GAIN)
    assert plane.step(uv1, uv2, ref1, ref2, Z1, Z2, X_start[:3, 3]).status == "hold"
    assert controller.step(uv1, uv2, ref1, ref2, Z1, Z2, [np.nan, 0, 0]).status == "hold"
    with pytest.raises(ValueError, match="mode"):
        IbvsController(K1, K2, X_BC1, X_BC2, mode="5dof")


def test_invalid_features_are_dropped_not_used():
    rng = np.random.default_rng(12)
    X_start, X_goal = start_goal("4dof", rng)
    controller = IbvsController(K1, K2, X_BC1, X_BC2, mode="4dof", gain=GAIN)
    ref1, ref2, _, _ = observe(X_goal, GRIPPER_POINTS)
    uv1, uv2, Z1, Z2 = observe(X_start, GRIPPER_POINTS)
    masked = controller.step(uv1, uv2, ref1, ref2, Z1, Z2, X_start[:3, 3],
                             valid_cam1=[True, True, False, True])
    uv1_nan = uv1.copy()
    uv1_nan[2] = [np.nan, np.nan]
    garbage = uv1.copy()
    garbage[2] = [1e6, -1e6]
    nan_result = controller.step(uv1_nan, uv2, ref1, ref2, Z1, Z2, X_start[:3, 3])
    garbage_masked = controller.step(garbage, uv2, ref1, ref2, Z1, Z2, X_start[:3, 3],
                                     valid_cam1=[True, True, False, True])
    # 3 rows per point; the lost cam1 point loses 2 and gains camera 2's v row.
    assert masked.status == "ok" and masked.kept_rows.size == 3 * 4 - 2 + 1
    np.testing.assert_allclose(nan_result.screw, masked.screw, atol=1e-12)
    np.testing.assert_allclose(garbage_masked.screw, masked.screw, atol=1e-12,
                               err_msg="a feature marked invalid must not influence the screw")
    assert np.all(nan_result.screw[3:5] == 0.0), "4-DOF screw must have omega_x = omega_y = 0"


def plane_servo_setup(seed):
    """A plane-mode controller, a start and goal pose, and the point's images at both."""
    X_start, X_goal = start_goal("plane", np.random.default_rng(seed))
    controller = IbvsController(K1, K2, X_BC1, X_BC2, mode="plane", gain=GAIN)
    ref1, ref2, _, _ = observe(X_goal, np.zeros((1, 3)))
    uv1, uv2, Z1, Z2 = observe(X_start, np.zeros((1, 3)))
    return controller, X_start, X_goal, ref1, ref2, uv1, uv2, Z1, Z2


def test_plane_mode_returns_lookahead_velocity_toward_target():
    controller, X_start, X_goal, ref1, ref2, uv1, uv2, Z1, Z2 = plane_servo_setup(13)
    result = controller.step(uv1, uv2, ref1, ref2, Z1, Z2, X_start[:3, 3], p_hat=P_TRUE)
    direction = X_goal[:3, 3] - X_start[:3, 3]
    v = result.unconstrained_translation
    cosine = v @ direction / np.linalg.norm(v) / np.linalg.norm(direction)
    assert cosine > 0.99, f"look-ahead velocity should point at the target, cos = {cosine:.4f}"
    normal = np.array([P_TRUE[0], P_TRUE[1], -1.0])
    assert abs(result.screw[:3] @ normal) < 1e-12, "plane-mode screw must lie in the plane"


def test_lookahead_references_steer_only_the_lookahead_velocity():
    controller, X_start, X_goal, ref1, ref2, uv1, uv2, Z1, Z2 = plane_servo_setup(15)
    # The servo's reference is lifted 20 mm off the goal (as a reference on a wrong plane estimate
    # would be); the look-ahead references are the goal's own images.
    X_off = X_goal.copy()
    X_off[2, 3] += 0.02
    off1, off2, _, _ = observe(X_off, np.zeros((1, 3)))
    plain = controller.step(uv1, uv2, off1, off2, Z1, Z2, X_start[:3, 3], p_hat=P_TRUE)
    steered = controller.step(uv1, uv2, off1, off2, Z1, Z2, X_start[:3, 3], p_hat=P_TRUE,
                              lookahead_references=(ref1, ref2))
    np.testing.assert_allclose(steered.screw, plain.screw, atol=1e-12,
                               err_msg="the look-ahead references must not change the servo's screw")
    direction = X_goal[:3, 3] - X_start[:3, 3]
    for name, result, expect in (("servo reference", plain, X_off[:3, 3] - X_start[:3, 3]),
                                 ("look-ahead reference", steered, direction)):
        v = result.unconstrained_translation
        cosine = v @ expect / np.linalg.norm(v) / np.linalg.norm(expect)
        assert cosine > 0.999, f"with the {name}, the look-ahead velocity should point at it (cos = {cosine:.5f})"


def test_plane_mode_keeps_servoing_on_camera_2_alone_when_camera_1_loses_the_point():
    controller, X_start, _, ref1, ref2, uv1, uv2, Z1, Z2 = plane_servo_setup(14)
    both = controller.step(uv1, uv2, ref1, ref2, Z1, Z2, X_start[:3, 3], p_hat=P_TRUE)
    alone = controller.step(uv1, uv2, ref1, ref2, Z1, Z2, X_start[:3, 3], p_hat=P_TRUE, valid_cam1=[False])
    assert alone.status == "ok" and alone.kept_rows.tolist() == [2, 3], alone
    cosine = alone.screw[:3] @ both.screw[:3] / np.linalg.norm(alone.screw[:3]) / np.linalg.norm(both.screw[:3])
    assert cosine > 0.95, f"camera 2 alone should move the point the same way (cos = {cosine:.3f})"


def test_chord_lookahead_is_the_stereo_displacement_and_the_jacobian_one_its_linearization():
    controller, X_start, X_goal, ref1, ref2, uv1, uv2, Z1, Z2 = plane_servo_setup(16)
    linear = IbvsController(K1, K2, X_BC1, X_BC2, mode="plane", gain=GAIN, lookahead="jacobian")
    direction = X_goal[:3, 3] - X_start[:3, 3]
    chord = controller.step(uv1, uv2, ref1, ref2, Z1, Z2, X_start[:3, 3], p_hat=P_TRUE).unconstrained_translation
    np.testing.assert_allclose(chord, direction, atol=1e-9,
                               err_msg="the chord look-ahead is the triangulated displacement itself")
    normal = np.array([P_TRUE[0], P_TRUE[1], -1.0]) / np.linalg.norm([P_TRUE[0], P_TRUE[1], -1.0])
    v = linear.step(uv1, uv2, ref1, ref2, Z1, Z2, X_start[:3, 3], p_hat=P_TRUE).unconstrained_translation
    out_of_plane = np.degrees(np.arcsin(abs(v @ normal) / np.linalg.norm(v)))
    assert 1e-3 < out_of_plane < 10.0, \
        f"[J_v^3]^-1 (y_r - y) over a finite move is only nearly in the plane: {out_of_plane:.4f} deg"
    with pytest.raises(ValueError, match="lookahead"):
        IbvsController(K1, K2, X_BC1, X_BC2, mode="plane", lookahead="exact")


@pytest.mark.parametrize("mode", ["6dof", "4dof", "3dof", "plane"])
def test_screw_is_gain_times_pseudo_inverse_of_the_image_error(mode):
    # Eqs. 2.24-2.25 written out with numpy's pinv on the stacked Jacobian (eq. 2.18, camera 2's
    # v rows removed), at a large image error (tens of px per row) where any per-row clipping or
    # gain slip would show.
    rng = np.random.default_rng(30)
    X_start, X_goal = start_goal("6dof" if mode != "plane" else "plane", rng)
    X_start[:3, 3] += [0.12, -0.08, 0.06]
    if mode == "plane":
        X_start[2, 3] = P_TRUE[0] * X_start[0, 3] + P_TRUE[1] * X_start[1, 3] + P_TRUE[2]
    p_GQ = np.zeros((1, 3)) if mode == "plane" else GRIPPER_POINTS
    ref1, ref2, _, _ = observe(X_goal, p_GQ)
    uv1, uv2, Z1, Z2 = observe(X_start, p_GQ)
    p_BR = X_start[:3, 3]
    result = IbvsController(K1, K2, X_BC1, X_BC2, mode=mode, gain=GAIN).step(
        uv1, uv2, ref1, ref2, Z1, Z2, p_BR=p_BR, p_hat=P_TRUE)
    assert result.status == "ok", (result.status, result.message)
    J6, kept = stereo_jacobian(uv1, uv2, Z1, Z2, K1, K2, X_BC1, X_BC2, p_BR)
    error = (np.concatenate([ref1.ravel(), ref2.ravel()]) - np.concatenate([uv1.ravel(), uv2.ravel()]))[kept]
    assert np.abs(error).max() > 30.0, f"the test needs a large image error, got {np.abs(error).max():.1f} px"
    np.testing.assert_allclose(result.error, error, rtol=0, atol=1e-12, err_msg="e = y_r - y on the kept rows")
    if mode == "plane":
        reduced = GAIN * np.linalg.pinv(plane_constrained_jacobian(select_dof(J6, 3), *P_TRUE[:2])) @ error
        expected = np.array([reduced[0], reduced[1], P_TRUE[0] * reduced[0] + P_TRUE[1] * reduced[1], 0, 0, 0])
    else:
        dof = int(mode[0])
        expected = expand_screw(GAIN * np.linalg.pinv(select_dof(J6, dof)) @ error, dof)
    difference = np.abs(result.screw - expected).max() / np.abs(expected).max()
    assert difference < 1e-12, f"{mode}: screw differs from K_v J^+ (y_r - y) by {difference:.2e} (relative)"


# ------------------------------------------------------------------ stereo consistency check
# Sweep seed 4265 at commit c95737b: while drawing toward dot 3, the pen's marker crossed the
# masked image of that dot in camera 2; its track coasted for 4 samples and came back on the pen
# tip's blob, 11 px away. The two cameras' features were then no image of one point: the
# plane-constrained servo settled on the least-squares compromise (rows u1, v1, u2 at +2.0,
# -0.4, -2.1 px, 1.7 px RMS) with the pen 5.8 mm from the dot, above the segment's 0.25 px and
# the stall rule's 1 px, until the 40 s timeout. TIP_OFFSET: the other blob seen from the
# tracked point, chosen so that in camera 2 of this rig it lies (-5.3, -9.4) px away (the tip
# from the marker's true image there: (5.2, 10.3) px).
TIP_OFFSET = np.array([-0.005, 0.011, -0.022])


def simulate_switched_track(controller, seconds=6.0, predicted_error_px=(0.8, -0.6)):
    """Plane servo of a point (the marker) to a goal on the plane while camera 2's track is on
    another point of the tool (marker + TIP_OFFSET). The prediction (forward kinematics) is the
    marker's images off by ``predicted_error_px`` (model error). Returns the final result, the
    final distance to the goal (m) and the per-sample results."""
    X, X_goal = start_goal("plane", np.random.default_rng(41))
    point = np.zeros((1, 3))
    ref1, ref2, _, _ = observe(X_goal, point)
    results = []
    for _ in range(int(round(seconds / PERIOD))):
        uv1, _, Z1, Z2 = observe(X, point)
        _, tip2, _, _ = observe(X, TIP_OFFSET[None, :])
        m1, m2, _, _ = observe(X, point)
        predicted = (m1 + predicted_error_px, m2 + predicted_error_px)
        result = controller.step(uv1, tip2, ref1, ref2, Z1, Z2, p_BR=X[:3, 3], p_hat=P_TRUE,
                                 predicted_features=predicted)
        results.append(result)
        X = integrate_screw(X, result.screw, PERIOD, "tool")
    return results[-1], float(np.linalg.norm(X[:3, 3] - X_goal[:3, 3])), results


def test_a_track_on_another_blob_in_one_camera_leaves_a_residual_the_servo_cannot_remove():
    """The failure class without the check: the servo converges (its step vanishes) off the goal,
    with an image error above the supervisor's segment (0.25 px) and stall (1 px) limits."""
    unchecked = IbvsController(K1, K2, X_BC1, X_BC2, mode="plane", gain=GAIN, stereo_gate_px=np.inf)
    last, miss, _ = simulate_switched_track(unchecked)
    rms = float(np.sqrt(np.mean(last.error ** 2)))
    assert np.linalg.norm(last.screw[:3]) < 1e-4, "the servo has settled (its least-squares optimum)"
    assert rms > 1.0 and miss > 3e-3, f"expected a stuck servo: {rms:.2f} px RMS, {miss * 1e3:.1f} mm off"
    assert last.unconstrained_translation is not None and last.rejected is None


def test_stereo_check_drops_the_camera_whose_track_left_the_point_and_the_servo_reaches_the_goal():
    checked = IbvsController(K1, K2, X_BC1, X_BC2, mode="plane", gain=GAIN)
    assert checked.stereo_gate_px == 3.0
    last, miss, results = simulate_switched_track(checked)
    assert all(r.rejected.tolist() == [[False], [True]] for r in results), "camera 2's feature, every sample"
    assert last.kept_rows.tolist() == [0, 1], "the servo runs on camera 1's rows (and the plane)"
    assert last.stereo_residual[0] > 5.0, last.stereo_residual            # seed 4265: 7.3 px
    assert np.sqrt(np.mean(last.error ** 2)) < 0.25 and miss < 1e-4, (last.error, miss)
    assert last.unconstrained_translation is None, "no look-ahead from a pair that does not locate the point"
    assert "camera 2's feature dropped" in last.message and last.status == "ok"


def test_stereo_check_without_prediction_or_with_both_cameras_off_drops_nothing():
    controller, X_start, _, ref1, ref2, uv1, uv2, Z1, Z2 = plane_servo_setup(17)
    _, tip2, _, _ = observe(X_start, TIP_OFFSET[None, :])
    unchecked = IbvsController(K1, K2, X_BC1, X_BC2, mode="plane", gain=GAIN, stereo_gate_px=np.inf)
    plain = unchecked.step(uv1, tip2, ref1, ref2, Z1, Z2, X_start[:3, 3], p_hat=P_TRUE)
    for predicted in (None, (uv1 + 20.0, uv2 + 20.0)):
        result = controller.step(uv1, tip2, ref1, ref2, Z1, Z2, X_start[:3, 3], p_hat=P_TRUE,
                                 predicted_features=predicted)
        assert not result.rejected.any() and result.stereo_residual[0] > 5.0
        np.testing.assert_array_equal(result.screw, plain.screw)
        assert "kept" in result.message
    with pytest.raises(ValueError, match="stereo_gate_px"):
        IbvsController(K1, K2, X_BC1, X_BC2, stereo_gate_px=0.0)


@pytest.mark.parametrize("mode", ["4dof", "3dof", "plane"])
def test_stereo_check_leaves_true_pairs_alone(mode):
    """Features of the true points with 0.3 px noise and a prediction 2 px off (the drawing's
    measured floor: 0.05 px median, 1.0 px at most): same screw as without the check."""
    rng = np.random.default_rng(50)
    X_start, X_goal = start_goal(mode, rng)
    p_GQ = np.zeros((1, 3)) if mode in ("3dof", "plane") else GRIPPER_POINTS
    ref1, ref2, _, _ = observe(X_goal, p_GQ)
    uv1, uv2, Z1, Z2 = observe(X_start, p_GQ)
    uv1, uv2 = uv1 + rng.normal(0, 0.3, uv1.shape), uv2 + rng.normal(0, 0.3, uv2.shape)
    args = (uv1, uv2, ref1, ref2, Z1, Z2, X_start[:3, 3])
    kwargs = {"p_hat": P_TRUE, "predicted_features": (uv1 + [1.5, -1.3], uv2 - [1.2, 1.5])}
    checked = IbvsController(K1, K2, X_BC1, X_BC2, mode=mode, gain=GAIN).step(*args, **kwargs)
    plain = IbvsController(K1, K2, X_BC1, X_BC2, mode=mode, gain=GAIN, stereo_gate_px=np.inf).step(*args, **kwargs)
    assert not checked.rejected.any() and np.nanmax(checked.stereo_residual) < 3.0
    np.testing.assert_array_equal(checked.screw, plain.screw)
    assert checked.message == plain.message


def test_stereo_residual_is_zero_for_the_images_of_a_point_and_grows_off_the_epipolar_line():
    from vfdrake.control.ibvs import stereo_residual_px
    p = TARGET + np.array([[0.0, 0.0, 0.0], [0.02, -0.03, 0.01]])
    uv1, uv2 = project_points(K1, X_BC1, p), project_points(K2, X_BC2, p)
    assert np.all(stereo_residual_px(K1, X_BC1, uv1, K2, X_BC2, uv2) < 1e-6)
    moved = uv2 + [0.0, 5.0]                          # 5 px across the (nearly horizontal) epipolar lines
    assert np.all(stereo_residual_px(K1, X_BC1, uv1, K2, X_BC2, moved) > 2.0)
    uv1[1] = np.nan
    assert np.isnan(stereo_residual_px(K1, X_BC1, uv1, K2, X_BC2, uv2)[1])


def test_one_triangulation_per_step_gives_the_separate_computations_values():
    """The step triangulates the features once for the stereo check and the look-ahead chord
    (and the chord's targets in the same call; issue 16 item 3): the residuals equal
    stereo_residual_px of the pairs both cameras see, and the chord the mean displacement
    between the separately triangulated features and targets, to the last bit."""
    from vfdrake.control.ibvs import stereo_residual_px
    from vfdrake.vision.triangulation import triangulate_points
    controller = IbvsController(K1, K2, X_BC1, X_BC2, mode="plane", gain=GAIN)
    rng = np.random.default_rng(8)
    checked = 0
    for trial in range(100):
        X_BG = make_pose(DOWN, TARGET + rng.uniform(-0.1, 0.1, 3))
        uv1, uv2, Z1, Z2 = observe(X_BG, GRIPPER_POINTS[:2])
        uv1, uv2 = uv1 + rng.normal(0, 0.3, uv1.shape), uv2 + rng.normal(0, 0.3, uv2.shape)
        valid2 = rng.random(2) > 0.3
        ref1, ref2 = uv1 + rng.normal(0, 8, uv1.shape), uv2 + rng.normal(0, 8, uv2.shape)
        ahead = (uv1 + rng.normal(0, 15, uv1.shape), uv2 + rng.normal(0, 15, uv2.shape))
        result = controller.step(uv1, uv2, ref1, ref2, Z1, Z2, p_BR=X_BG[:3, 3], p_hat=P_TRUE,
                                 valid_cam2=valid2, lookahead_references=ahead)
        both = np.where(valid2[:, None], uv2, np.nan)
        expected = stereo_residual_px(K1, X_BC1, np.where(valid2[:, None], uv1, np.nan), K2, X_BC2, both)
        assert np.array_equal(result.stereo_residual, expected, equal_nan=True), f"trial {trial}: residuals differ"
        if result.unconstrained_translation is not None:
            points = [triangulate_points(K1, X_BC1, a, K2, X_BC2, b).p_W for a, b in ((uv1, uv2), ahead)]
            assert np.array_equal(result.unconstrained_translation, np.mean(points[1] - points[0], axis=0))
            checked += 1
    assert checked > 20, f"only {checked} trials formed a look-ahead chord"
