"""Grasp: the supervisor's and the IBVS block's defined behaviour on bad input, the coarse-calibration
helpers, and one closed-loop ideal grasp (slow)."""
import dataclasses as dc

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator

from vfdrake.scenario import load_scenario
from vfdrake.systems.supervisor import GraspSupervisor

H = 1.0 / 15.0
Y_R = np.tile([100.0, 100.0, 120.0, 100.0, 120.0, 120.0, 100.0, 120.0], 2)   # 4 dots, 2 cameras


class Stepper:
    """Runs exactly ``count`` more periodic updates of a system in a Simulator."""

    def __init__(self, simulator):
        self.simulator, self.done = simulator, 0

    def __call__(self, count=1):
        self.done += count
        self.simulator.AdvanceTo((self.done - 0.5) * H)


def grasp_supervisor(**kwargs):
    """A GraspSupervisor in pregrasp with every input fixed to a 'moving' servo; returns
    (supervisor, stepper, context)."""
    sup = GraspSupervisor(H, 4, **kwargs)
    simulator = Simulator(sup)
    context = simulator.get_mutable_context()
    sup.set_references(context, Y_R + 5.0, Y_R)
    sup.GetInputPort("ibvs_screw").FixValue(context, [0.01, 0.0, -0.01, 0.0, 0.0, 0.05])
    sup.GetInputPort("ibvs_status").FixValue(context, [0.0, 10.0, 5.0, 12.0])
    sup.GetInputPort("feature_positions").FixValue(context, Y_R)
    sup.GetInputPort("feature_valid").FixValue(context, np.ones(8))
    return sup, Stepper(simulator), context


def test_supervisor_passes_the_ibvs_screw_while_servoing():
    sup, step, context = grasp_supervisor()
    assert sup.phase_name(context) == "pregrasp"
    assert np.allclose(sup.GetOutputPort("velocity_screw").Eval(context), [0.01, 0, -0.01, 0, 0, 0.05])
    assert sup.GetOutputPort("servo_mode").Eval(context)[0] == 4.0
    assert np.allclose(sup.GetOutputPort("feature_reference").Eval(context), Y_R + 5.0), "pre-grasp y_r first"


def test_a_feature_lost_in_both_cameras_aborts_with_a_reason_and_zero_screw():
    sup, step, context = grasp_supervisor(lost_samples=10)
    valid = np.ones(8)
    valid[[2, 6]] = 0.0                                    # feature 3 invalid in camera 1 AND camera 2
    sup.GetInputPort("feature_valid").FixValue(context, valid)
    step(9)
    assert sup.phase_name(context) == "pregrasp", "9 < 10 lost samples: still servoing"
    step(1)
    assert sup.phase_name(context) == "abort"
    t, phase, message = sup.log[-1]
    assert phase == "abort" and "lost in both cameras for 10 samples" in message, sup.log
    assert np.array_equal(sup.GetOutputPort("velocity_screw").Eval(context), np.zeros(6)), "abort holds the arm"
    assert sup.GetOutputPort("servo_mode").Eval(context)[0] == 0.0
    step(20)
    assert sup.phase_name(context) == "abort", "abort is final"


def test_a_feature_lost_in_one_camera_only_does_not_abort():
    sup, step, context = grasp_supervisor(lost_samples=10)
    valid = np.ones(8)
    valid[2] = 0.0                                         # camera 2 still sees feature 3
    sup.GetInputPort("feature_valid").FixValue(context, valid)
    step(30)
    assert sup.phase_name(context) == "pregrasp"


def test_an_ibvs_hold_gives_zero_screw_and_never_counts_as_converged():
    sup, step, context = grasp_supervisor(phase_timeout_s=2.0)
    sup.GetInputPort("ibvs_screw").FixValue(context, np.zeros(6))
    sup.GetInputPort("ibvs_status").FixValue(context, [3.0, np.inf, np.nan, 0.0])   # IBVS "hold" (singular)
    step(20)
    assert sup.phase_name(context) == "pregrasp", "a held servo (zero screw) is not a settled servo"
    assert np.array_equal(sup.GetOutputPort("velocity_screw").Eval(context), np.zeros(6))
    step(15)
    assert sup.phase_name(context) == "abort" and "did not converge" in sup.log[-1][2], sup.log


def test_a_chattering_servo_about_its_optimum_counts_as_settled():
    """Residual error above converge_px (y_r not exactly reachable in 4 DOF) and a screw that flips
    sign every few samples (quantized centroids): the mean screw is ~0, so the phase ends."""
    sup, step, context = grasp_supervisor()
    sup.GetInputPort("ibvs_status").FixValue(context, [0.0, 10.0, 0.7, 12.0])        # used-row RMS 0.7 px
    for k in range(60):
        sign = 1.0 if (k // 6) % 2 == 0 else -1.0
        sup.GetInputPort("ibvs_screw").FixValue(context, sign * np.array([1.2e-3, 0, 1e-3, 0, 0, 7e-3]))
        step()
        if sup.phase_name(context) != "pregrasp":
            break
    assert sup.phase_name(context) == "descend", "chatter about the optimum must end the phase"
    assert "pre-grasp reached" in sup.log[-1][2]


def test_a_slow_steady_drift_is_not_settled():
    sup, step, context = grasp_supervisor(phase_timeout_s=3.0)
    sup.GetInputPort("ibvs_status").FixValue(context, [0.0, 10.0, 0.7, 12.0])
    sup.GetInputPort("ibvs_screw").FixValue(context, [1.5e-3, 0, 0, 0, 0, 0])          # 1.5 mm/s, one way
    step(40)
    assert sup.phase_name(context) == "pregrasp"


# ------------------------------------------------------------------------------------ IBVS block
@pytest.fixture(scope="module")
def station_geometry():
    from vfdrake.diagrams.common import calibration_from_station
    from vfdrake.station import build_station
    scenario = load_scenario()
    station = build_station(scenario, cameras=False)
    return scenario, station, calibration_from_station(station)


def ibvs_output(station_geometry, features, valid, mode=4.0, reference_offset=10.0, model_points_G=None):
    from vfdrake.systems.ibvs import IbvsControllerSystem
    from vfdrake.tool_geometry import gripper_dots_G
    scenario, station, calibration = station_geometry
    model_points_G = gripper_dots_G() if model_points_G is None else model_points_G
    ibvs = IbvsControllerSystem(calibration, station.kinematics, model_points_G, gain=1.5,
                                max_translational_speed=0.08, max_angular_speed=0.4)
    context = ibvs.CreateDefaultContext()
    features = np.asarray(features, float)
    ibvs.GetInputPort("feature_positions").FixValue(context, features)
    ibvs.GetInputPort("feature_valid").FixValue(context, np.asarray(valid, float))
    ibvs.GetInputPort("feature_reference").FixValue(context, np.nan_to_num(features) + reference_offset)
    ibvs.GetInputPort("joint_position_measured").FixValue(context, np.radians(scenario.robot.q_initial_deg))
    ibvs.GetInputPort("commanded_screw").FixValue(context, np.zeros(6))
    ibvs.GetInputPort("servo_mode").FixValue(context, [mode])
    return ibvs.GetOutputPort("velocity_screw").Eval(context), ibvs.GetOutputPort("ibvs_status").Eval(context)


def true_gripper_features(station_geometry):
    from vfdrake.camera import project_points
    from vfdrake.geometry import transform_points
    from vfdrake.tool_geometry import gripper_dots_G
    scenario, station, cal = station_geometry
    p_B = transform_points(station.kinematics.fk_tool(np.radians(scenario.robot.q_initial_deg)), gripper_dots_G())
    return np.concatenate([project_points(cal["K1"], cal["X_BC1"], p_B).ravel(),
                           project_points(cal["K2"], cal["X_BC2"], p_B).ravel()])


def test_ibvs_block_moves_on_good_input(station_geometry):
    screw, status = ibvs_output(station_geometry, true_gripper_features(station_geometry), np.ones(8))
    assert status[0] in (0.0, 1.0) and np.linalg.norm(screw) > 0, (status, screw)
    assert np.allclose(screw[[3, 4]], 0.0), "4-DOF: no rotation about x, y"


def test_ibvs_block_singular_jacobian_gives_zero_screw(station_geometry):
    """Four features that coincide (in the model and the images): the stacked Jacobian has rank 3
    (u1, v1, u2 of one point) for 4 unknowns, so it is singular and the block holds."""
    from vfdrake.tool_geometry import gripper_dots_G
    y = true_gripper_features(station_geometry).reshape(2, 4, 2)
    y[:] = y[:, :1]
    one_point = np.tile(gripper_dots_G()[:1], (4, 1))
    screw, status = ibvs_output(station_geometry, y.ravel(), np.ones(8), model_points_G=one_point)
    assert status[0] == 3.0, f"singular Jacobian must hold (status {status})"
    assert np.array_equal(screw, np.zeros(6))


@pytest.mark.parametrize("case", ["all invalid", "NaN features", "servo mode 0"])
def test_ibvs_block_holds_on_bad_input(station_geometry, case):
    y = true_gripper_features(station_geometry)
    valid, mode = np.ones(8), 4.0
    if case == "all invalid":
        valid = np.zeros(8)
    elif case == "NaN features":
        y = np.full(16, np.nan)
    else:
        mode = 0.0
    screw, status = ibvs_output(station_geometry, y, valid, mode=mode)
    assert status[0] == 3.0 and np.array_equal(screw, np.zeros(6)), (case, status, screw)


# ------------------------------------------------------------------------------------ coarse calibration
def test_perturb_calibration_has_the_requested_size(station_geometry):
    from vfdrake.diagrams.grasp_eval import perturb_calibration
    from vfdrake.geometry import invert_pose, rotation_angle_deg
    _, _, cal = station_geometry
    for mode in ("independent", "rig"):
        bad, info = perturb_calibration(cal, np.random.default_rng(3), mode=mode)
        for k in (1, 2):
            scale = np.diag(bad[f"K{k}"])[:2] / np.diag(cal[f"K{k}"])[:2]
            assert np.allclose(np.abs(scale - 1.0), 0.05)
            assert rotation_angle_deg(bad[f"X_BC{k}"][:3, :3], cal[f"X_BC{k}"][:3, :3]) == pytest.approx(2.0)
        if mode == "independent":
            for k in (1, 2):
                assert np.linalg.norm(bad[f"X_BC{k}"][:3, 3] - cal[f"X_BC{k}"][:3, 3]) == pytest.approx(0.02)
        else:
            X_12 = invert_pose(cal["X_BC1"]) @ cal["X_BC2"]
            assert np.allclose(invert_pose(bad["X_BC1"]) @ bad["X_BC2"], X_12), "a rigid rig error keeps X_C1C2"


def test_refine_camera_recovers_a_turned_camera(station_geometry):
    """detect_and_specify's coarse-calibration step: a camera turned by 2 degrees and with fx, fy
    off by 5 % is re-estimated from the gripper dots at their forward-kinematics positions."""
    from vfdrake.camera import project_points
    from vfdrake.diagrams.grasp import _refine_camera
    from vfdrake.diagrams.grasp_eval import perturb_calibration
    from vfdrake.geometry import rotation_angle_deg, transform_points
    from vfdrake.tool_geometry import gripper_dots_G
    scenario, station, cal = station_geometry
    bad, _ = perturb_calibration(cal, np.random.default_rng(0), translation_m=0.0)
    p_B = transform_points(station.kinematics.fk_tool(np.radians(scenario.robot.q_initial_deg)), gripper_dots_G())
    uv = project_points(cal["K1"], cal["X_BC1"], p_B)
    K, X, angle = _refine_camera(bad["K1"], bad["X_BC1"], p_B, uv)
    assert angle == pytest.approx(2.0, abs=0.3)
    assert rotation_angle_deg(X[:3, :3], cal["X_BC1"][:3, :3]) < 0.3
    assert np.allclose(np.diag(K)[:2], np.diag(cal["K1"])[:2], rtol=0.01)
    assert np.abs(project_points(K, X, p_B) - uv).max() < 0.05


# ------------------------------------------------------------------------------------ closed loop
@pytest.mark.slow
def test_ideal_grasp_converges_and_lifts_the_pen():
    """Noise-free images and the true calibration (``vfdrake grasp --ideal``)."""
    from vfdrake.diagrams.common import calibration_from_station
    from vfdrake.diagrams.grasp import run_grasp
    from vfdrake.station import build_station
    s = load_scenario()
    s = dc.replace(s, image=dc.replace(s.image, noise_sigma_gray=0.0, blur_sigma_px=0.0))
    metrics, _, _ = run_grasp(s, calibration_from_station(build_station(s, cameras=False)), sim_seconds=30.0)
    assert metrics["grasp_success"], (metrics["grasp_phase"], metrics["grasp_log"], metrics.get("pen_lift_m"),
                                      metrics.get("pen_slip_in_gripper_mm"))
    assert metrics["grasp_image_error_px"] < 0.5, metrics["grasp_image_error_px"]
    for axis in "xyz":
        assert metrics[f"grasp_position_error_{axis}_mm"] < 2.0, (axis, metrics[f"grasp_position_error_{axis}_mm"])
    assert metrics["grasp_rotation_error_deg"] < 1.0


def test_tied_pen_orderings_in_one_camera_are_resolved_by_the_other_camera():
    from vfdrake.camera import project_points
    from vfdrake.diagrams.grasp import _resolve_with_other_camera
    from vfdrake.geometry import make_pose, transform_points
    from vfdrake.station import build_station
    from vfdrake.tool_geometry import pen_dots_P
    station = build_station(load_scenario(), cameras=False)
    K1, K2 = station.camera_K
    X1, X2 = station.camera_poses
    p_B = transform_points(make_pose(p=[1.0, 0.15, 0.75]), pen_dots_P())
    uv1, uv2 = project_points(K1, X1, p_B), project_points(K2, X2, p_B)
    wrong = uv1[[1, 0, 2, 3, 4]]                     # two dots swapped: fits no stereo pair
    assert np.allclose(_resolve_with_other_camera(K1, X1, [wrong, uv1], K2, X2, uv2), uv1)
    # Two candidates that both fit the other camera (the same one twice): undecided, never a guess.
    assert _resolve_with_other_camera(K1, X1, [uv1, uv1.copy()], K2, X2, uv2) is None
