"""systems/ibvs.py: the IBVS block's defined behaviour on good and bad input, and its one solve per
sample shared by its outputs (a cache entry in the Context)."""
import numpy as np
import pytest

from vfdrake.scenario import load_scenario


# ------------------------------------------------------------------------------------ IBVS block
@pytest.fixture(scope="module")
def station_geometry():
    from vfdrake.runs.calibration import calibration_from_station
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


def test_ibvs_outputs_share_one_cached_solve_that_follows_the_inputs(station_geometry):
    from vfdrake.systems.ibvs import IbvsControllerSystem
    from vfdrake.tool_geometry import gripper_dots_G
    scenario, station, calibration = station_geometry
    ibvs = IbvsControllerSystem(calibration, station.kinematics, gripper_dots_G(), gain=1.5)
    context = ibvs.CreateDefaultContext()
    y = true_gripper_features(station_geometry)
    for name, value in (("feature_positions", y), ("feature_valid", np.ones(8)), ("feature_reference", y + 10.0),
                        ("joint_position_measured", np.radians(scenario.robot.q_initial_deg)),
                        ("commanded_screw", np.zeros(6)), ("servo_mode", [4.0])):
        ibvs.GetInputPort(name).FixValue(context, value)
    first = ibvs.result(context)
    assert ibvs.result(context) is first, "one solve serves every output of a sample"
    status = ibvs.GetOutputPort("ibvs_status").Eval(context)
    assert ibvs.GetOutputPort("image_error_px").Eval(context)[0] == pytest.approx(status[2])
    ibvs.GetInputPort("feature_reference").FixValue(context, y + 20.0)
    second = ibvs.result(context)
    assert second is not first and not np.allclose(second.screw, first.screw), "a new input, a new solve"
    ibvs.GetInputPort("servo_mode").FixValue(context, [0.0])
    assert np.isnan(ibvs.GetOutputPort("image_error_px").Eval(context)[0]), "holding: no image error"


def test_ibvs_block_drops_the_camera_whose_feature_is_not_the_image_of_the_point_the_other_sees(station_geometry):
    """Sweep seed 4265 at c95737b, the pen marker tracked in plane mode: camera 2's track jumped to
    the pen tip's blob, (5.2, 10.3) px from the marker. The block finds the pair inconsistent,
    tells the cameras apart by the forward kinematics' prediction and drops camera 2's feature:
    the same screw as with camera 2 marked invalid, and no look-ahead velocity from the pair."""
    from vfdrake.camera import project_points
    from vfdrake.geometry import transform_points
    from vfdrake.systems.ibvs import IbvsControllerSystem
    from vfdrake.tool_geometry import marker_in_tool_frame
    scenario, station, cal = station_geometry
    q = np.radians(scenario.robot.q_initial_deg)
    p_B = transform_points(station.kinematics.fk_tool(q), marker_in_tool_frame()[None, :])
    marker = np.concatenate([project_points(cal["K1"], cal["X_BC1"], p_B).ravel(),
                             project_points(cal["K2"], cal["X_BC2"], p_B).ravel()])
    switched = marker + [0.4, -0.3, 5.2, 10.3]         # camera 1 on the marker (0.5 px noise), camera 2 on the tip

    def solve(features, valid):
        ibvs = IbvsControllerSystem(cal, station.kinematics, marker_in_tool_frame()[None, :], gain=1.5)
        context = ibvs.CreateDefaultContext()
        for name, value in (("feature_positions", features), ("feature_valid", valid),
                            ("feature_reference", marker + [-12.0, 8.0, -10.0, 8.0]),
                            ("joint_position_measured", q), ("commanded_screw", np.zeros(6)), ("servo_mode", [2.0]),
                            ("plane_estimate", [0.0, 0.0, p_B[0, 2] - 0.01]),
                            ("lookahead_reference", marker + [-12.0, 8.0, -10.0, 8.0])):
            ibvs.GetInputPort(name).FixValue(context, np.asarray(value, float))
        return {name: ibvs.GetOutputPort(name).Eval(context).copy() for name in
                ("velocity_screw", "ibvs_status", "stereo_residual_px", "rejected_features", "lookahead_velocity")}

    checked = solve(switched, [1.0, 1.0])
    camera1_alone = solve(switched, [1.0, 0.0])
    true_pair = solve(marker + [0.4, -0.3, -0.2, 0.3], [1.0, 1.0])
    assert checked["stereo_residual_px"][0] > 5.0, checked["stereo_residual_px"]
    assert checked["rejected_features"].tolist() == [0.0, 1.0]
    np.testing.assert_allclose(checked["velocity_screw"], camera1_alone["velocity_screw"], atol=1e-12)
    assert checked["ibvs_status"][3] == 2 and checked["ibvs_status"][0] != 3, checked["ibvs_status"]
    assert np.all(np.isnan(checked["lookahead_velocity"]))
    assert true_pair["stereo_residual_px"][0] < 1.0 and not true_pair["rejected_features"].any()
    assert np.all(np.isfinite(true_pair["lookahead_velocity"])) and true_pair["ibvs_status"][3] == 3


# ------------------------------------------------------------------- joint moves on the real servo
def test_joint_move_on_the_thesis_servo_lands_on_the_waypoint_without_undershoot():
    """The reorient's last leg (0.15 m straight down to the ready pose) on the default
    scenario's servo (12 ms delay, 4 ms hold, friction, the plant's own kinematics): the tool
    must not dip below the waypoint (measured: 0.03 mm, settled within 1 mm in 0.77 s). The
    move closed on the measured joints dipped 35 mm here and 38 mm in sweep seeds 38 and 43,
    where the pen tip brushed the board's edge under the ready pose."""
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.primitives import LogVectorOutput
    from vfdrake.diagrams.grasp import MAX_JOINT_SPEED
    from vfdrake.station import build_station, start_simulation
    from vfdrake.systems.ibvs import ScrewToJointTrajectory
    from vfdrake.tool_geometry import R_WG_drawing, tool_pose_for_tip
    scenario = load_scenario()
    station = build_station(scenario, cameras=False, check_visibility=False)
    kin = station.kinematics
    q_start = np.radians(scenario.robot.q_initial_deg)
    X_ready = tool_pose_for_tip(np.asarray(scenario.robot.draw_ready_tip_xyz), R_WG_drawing())
    X_above = X_ready.copy()
    X_above[2, 3] += 0.15
    q_above = kin.ik(X_above, q_start)
    q_ready = kin.ik(X_ready, q_above)
    builder = DiagramBuilder()
    builder.AddSystem(station.diagram)
    period = 1.0 / scenario.control.rate_hz
    trajectory = builder.AddSystem(ScrewToJointTrajectory(kin, period, q_start, max_joint_speed=MAX_JOINT_SPEED))
    for name in ("joint_position_command", "joint_velocity_command"):
        builder.Connect(trajectory.GetOutputPort(name), station.diagram.GetInputPort(name))
    builder.Connect(station.diagram.GetOutputPort("joint_position_measured"),
                    trajectory.GetInputPort("joint_position_measured"))
    log = LogVectorOutput(station.diagram.GetOutputPort("joint_position_measured"), builder, 0.01)
    diagram = builder.Build()
    simulator, context, _ = start_simulation(diagram, station)
    trajectory_context = trajectory.GetMyMutableContextFromRoot(context)
    trajectory.GetInputPort("velocity_screw").FixValue(trajectory_context, np.zeros(6))
    for q_goal, seconds in ((q_above, 4.0), (q_ready, 3.0)):
        start = simulator.get_context().get_time()
        trajectory.GetInputPort("joint_waypoint").FixValue(trajectory_context, np.concatenate([[1.0], q_goal]))
        simulator.AdvanceTo(start + seconds)
    data = log.FindLog(context)
    t, q = data.sample_times(), data.data().T
    # The tool where the plant has it: the plant's own kinematics differ from the controller's
    # by < 0.6 mm, so the nominal FK of the measured joints is within that of the truth.
    z = np.array([kin.fk_tool(qi)[2, 3] for qi in q])
    last_leg = t >= t[-1] - 3.0
    undershoot_mm = (X_ready[2, 3] - z[last_leg].min()) * 1000
    assert undershoot_mm < 0.2, f"the tool dipped {undershoot_mm:.1f} mm below the waypoint"
    assert np.max(np.abs(q[-1] - q_ready)) < 2e-3, "the arm settles on the waypoint"
    settle = t[last_leg][np.flatnonzero(np.abs(z[last_leg] - X_ready[2, 3]) > 1e-3)[-1]] - (t[-1] - 3.0)
    assert settle < 1.0, f"the 0.15 m leg took {settle:.2f} s to settle within 1 mm"


def test_the_ibvs_works_in_the_ideal_pixels_of_opencvs_undistortion(station_geometry):
    """Issue 17 item 3, the IBVS: it has no lens of its own, its camera model is the pinhole at the
    undistorted coordinates the tracker gives it. The gripper dots imaged through a
    [k1, k2, p1, p2, k3] lens and undistorted by cv2.undistortPoints give the IBVS the screw of the
    pinhole features (within 1e-9); the raw pixels would not."""
    import cv2
    from vfdrake.geometry import invert_pose, transform_points
    from vfdrake.tool_geometry import gripper_dots_G
    scenario, station, cal = station_geometry
    dist5 = np.array([-0.25, 0.1, 2e-3, -1.5e-3, 0.05])
    p_B = transform_points(station.kinematics.fk_tool(np.radians(scenario.robot.q_initial_deg)), gripper_dots_G())
    raw, undistorted = [], []
    for k in (1, 2):
        K, X_CB = cal[f"K{k}"], invert_pose(cal[f"X_BC{k}"])
        uv, _ = cv2.projectPoints(p_B, cv2.Rodrigues(X_CB[:3, :3])[0], X_CB[:3, 3], K, dist5)
        raw.append(uv.ravel())
        undistorted.append(cv2.undistortPoints(uv, K, dist5, P=K, criteria=(
            cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-15)).ravel())
    valid = np.ones(8)
    ideal = true_gripper_features(station_geometry)
    assert np.abs(np.concatenate(undistorted) - ideal).max() < 1e-6, "cv2's undistorted points are the pinhole's"
    screw_ideal, _ = ibvs_output(station_geometry, ideal, valid)
    screw, status = ibvs_output(station_geometry, np.concatenate(undistorted), valid)
    assert np.abs(screw - screw_ideal).max() < 1e-9, f"screw {screw} differs from the pinhole's {screw_ideal}"
    screw_raw, _ = ibvs_output(station_geometry, np.concatenate(raw), valid)
    # (ibvs_output puts the reference 10 px from the features, so the raw pixels change the screw only
    # through the Jacobian and the depths: measured 6e-6.)
    assert np.abs(screw_raw - screw_ideal).max() > 1e-6, "the raw pixels should give another screw"


# ------------------------------------------------------------------ 6-DOF drawing (orientation)
@pytest.mark.parametrize("orientation", ["fixed", "normal"])
def test_the_normal_orientation_turns_the_pen_about_its_tip_toward_the_estimated_normal(station_geometry,
                                                                                         orientation):
    from vfdrake.diagrams.draw import scenario_at_ready_pose
    from vfdrake.geometry import transform_points
    from vfdrake.systems.ibvs import IbvsControllerSystem
    from vfdrake.tool_geometry import R_WG_drawing, marker_in_tool_frame, marker_offset_while_pressing, \
        tip_in_tool_frame
    scenario, station, calibration = station_geometry
    q = np.radians(scenario_at_ready_pose(scenario).robot.q_initial_deg)      # the pen straight down
    marker_G, tip_G = marker_in_tool_frame(), tip_in_tool_frame()
    ibvs = IbvsControllerSystem(calibration, station.kinematics, marker_G[None, :], gain=1.5, orientation=orientation,
                                pen_axis_G=[1.0, 0.0, 0.0], tip_G=tip_G,
                                marker_from_tip_G=marker_offset_while_pressing(np.eye(3), 0.0),
                                R_BG_nominal=R_WG_drawing(), orientation_gain=1.0, max_orientation_rate=0.1)
    context = ibvs.CreateDefaultContext()
    X_BG = station.kinematics.fk_tool(q)
    uv1, uv2 = ibvs._cameras.project(transform_points(X_BG, marker_G[None, :]))
    y = np.concatenate([uv1.ravel(), uv2.ravel()])
    for name, value in (("feature_positions", y), ("feature_valid", np.ones(2)), ("feature_reference", y),
                        ("joint_position_measured", q), ("commanded_screw", np.zeros(6)), ("servo_mode", [2.0]),
                        ("plane_estimate", [np.tan(np.radians(5.0)), 0.0, 0.8])):
        ibvs.GetInputPort(name).FixValue(context, value)
    screw = ibvs.GetOutputPort("velocity_screw").Eval(context)
    p_tip, p_G = transform_points(X_BG, tip_G[None, :])[0], X_BG[:3, 3]
    v_tip = screw[:3] + np.cross(screw[3:], p_tip - p_G)
    assert np.linalg.norm(v_tip) < 1e-6, f"no image error: the tip stays ({v_tip} m/s)"
    if orientation == "fixed":
        assert np.allclose(screw[3:], 0.0), screw
    else:
        # 5 deg about -y (the board rises along +x), gain 1/s: 0.087 rad/s, under the 0.1 limit.
        assert np.allclose(screw[3:], [0.0, -np.radians(5.0), 0.0], atol=1e-9), screw
        assert np.linalg.norm(screw[:3]) > 0.01, "the tool origin swings about the tip"


def test_the_normal_orientation_needs_the_pen_geometry(station_geometry):
    from vfdrake.systems.ibvs import IbvsControllerSystem
    _, station, calibration = station_geometry
    with pytest.raises(ValueError, match="tip_G"):
        IbvsControllerSystem(calibration, station.kinematics, np.zeros((1, 3)), orientation="normal",
                             pen_axis_G=[1, 0, 0], marker_from_tip_G=[0, 0, 0], R_BG_nominal=np.eye(3))
    with pytest.raises(ValueError, match="orientation"):
        IbvsControllerSystem(calibration, station.kinematics, np.zeros((1, 3)), orientation="tilted")
