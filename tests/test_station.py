"""The simulation station: rendered features, pen contact force and sign, servo, bad input."""
import dataclasses as dc
import math

import cv2
import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.trajectories import PiecewisePolynomial

from vfdrake.camera import project_points
from vfdrake.geometry import transform_points
from vfdrake.scenario import ScenarioError, default_scenario_path, load_scenario
from vfdrake.station import add_joint_trajectory_source, add_joint_velocity_profile, build_station, identify_servo_time_constant, start_simulation
from vfdrake.tool_geometry import R_WG_drawing, X_PG_grasp, features, pen_dots_P, tool_pose_for_tip

#: The matched lab (no servo imperfections): the servo tests add exactly the one they test.
IDEAL = default_scenario_path().parent / "ideal.yaml"


def feature_points_W(station, context):
    """Ground-truth world positions of every dot (evaluation of the rendered images only)."""
    plant = station.plant
    pc = plant.GetMyContextFromRoot(context)
    X_WS = plant.EvalBodyPoseInWorld(pc, plant.GetBodyByName("gripper_base", station.gripper)).GetAsMatrix4()
    X_WP = plant.EvalBodyPoseInWorld(pc, plant.GetBodyByName("pen_body", station.pen)).GetAsMatrix4()
    gripper = transform_points(X_WS, features("gripper")["dots_in_sensor_frame"])
    pen = transform_points(X_WP, pen_dots_P())
    board = transform_points(station.X_WBoard, [[d.x, d.y, 0.0] for d in station.scenario.whiteboard.dots])
    return {"gripper": gripper, "pen": pen, "board": board}


@pytest.fixture(scope="module")
def rendered():
    return render_default()


def station_at_rest(s, **build_kwargs):
    """(station, simulator, context) of the station holding the scenario's initial pose."""
    station = build_station(s, **build_kwargs)
    simulator = Simulator(station.diagram)
    context = simulator.get_mutable_context()
    q0 = np.radians(s.robot.q_initial_deg)
    station.diagram.GetInputPort("joint_position_command").FixValue(context, q0)
    station.diagram.GetInputPort("joint_velocity_command").FixValue(context, np.zeros(6))
    station.diagram.GetInputPort("gripper_command").FixValue(context, [0.0])
    return station, simulator, context


def render_default():
    s = load_scenario()
    station, simulator, context = station_at_rest(s)
    simulator.AdvanceTo(0.05)           # both cameras have captured a frame
    images = [np.asarray(station.diagram.GetOutputPort(f"camera{i}_image").Eval(context).data)[:, :, 0].copy()
              for i in (1, 2)]
    return station, context, images


def test_default_images_show_every_dot_separably(rendered):
    station, context, images = rendered
    points = feature_points_W(station, context)
    for k, (image, K, X_WC) in enumerate(zip(images, station.camera_K, station.camera_poses)):
        assert image.shape == (240, 320) and image.dtype == np.uint8
        _, labels, stats, centroids = cv2.connectedComponentsWithStats((image < 60).astype(np.uint8), connectivity=4)
        blobs = [(c, st[cv2.CC_STAT_AREA]) for c, st in zip(centroids[1:], stats[1:])]
        used = set()
        for group, p_W in points.items():
            uv = project_points(K, X_WC, p_W)
            for j, target in enumerate(uv):
                d = [np.linalg.norm(c - target) for c, _ in blobs]
                i = int(np.argmin(d))
                assert d[i] < 1.5, f"camera{k + 1}: {group} dot {j} not found near {target.round(1)} (nearest blob " \
                                   f"{d[i]:.1f} px away)"
                assert blobs[i][1] >= 20, f"camera{k + 1}: {group} dot {j} covers only {blobs[i][1]} px"
                assert i not in used, f"camera{k + 1}: {group} dot {j} merges with another dot"
                used.add(i)


def test_dots_are_at_least_3_px_in_radius(rendered):
    station, context, images = rendered
    points = feature_points_W(station, context)
    for K, X_WC in zip(station.camera_K, station.camera_poses):
        for group, p_W in points.items():
            radius = features("gripper")["dot_radius"] if group != "board" else station.scenario.whiteboard.dot_radius
            _, depth = project_points(K, X_WC, p_W, return_depth=True)
            r_px = K[0, 0] * radius / depth
            assert r_px.min() >= 3.0, f"{group} dots image at {r_px.min():.2f} px radius"


def press_scenario():
    s = load_scenario(IDEAL)                  # the 400 N/m pen (default.yaml's plant pen is 450 N/m)
    s = dc.replace(s, pen=dc.replace(s.pen, start="gripper", grasp_offset_m=[], grasp_offset_deg=0.0),
                   force_sensor=dc.replace(s.force_sensor, noise_std_N=0.0, noise_std_Nm=0.0, tare_time_s=0.3),
                   image=dc.replace(s.image, noise_sigma_gray=0.0))
    return s


def run_press(s, press_depth):
    """Hold the pen 10 mm above the board, tare, then move down to press_depth into it."""
    from vfdrake.tool_geometry import features as feat
    station0 = build_station(s, cameras=False)
    kin = station0.kinematics
    r_tip = feat("pen")["tip_radius"]
    X_WBoard = station0.X_WBoard
    p_surface = X_WBoard[:3, 3]
    n = X_WBoard[:3, 2]
    q_home = np.radians(s.robot.q_initial_deg)
    heights = {"start": 0.010, "press": -press_depth}
    q = {}
    for key, h in heights.items():
        # Tip sphere centre so that its lowest point is h above the (locally flat) board, vertically.
        p_tip = p_surface + np.array([0.0, 0.0, r_tip / n[2] + h / n[2] * 1.0])
        q[key] = kin.ik(tool_pose_for_tip(p_tip, R_WG_drawing()), q_home)
    s = dc.replace(s, robot=dc.replace(s.robot, q_initial_deg=list(np.degrees(q["start"]))))
    station = build_station(s, cameras=False)
    builder = DiagramBuilder()
    builder.AddSystem(station.diagram)
    times = [0.0, 0.5, 1.5, 3.0]
    Q = np.column_stack([q["start"], q["start"], q["press"], q["press"]])
    traj = PiecewisePolynomial.CubicShapePreserving(times, Q, zero_end_point_derivatives=True)
    add_joint_trajectory_source(builder, station, traj)
    simulator, context, sc = start_simulation(builder.Build(), station, gripper_command=1.0)
    simulator.AdvanceTo(0.45)
    before = station.diagram.GetOutputPort("ft_wrench").Eval(sc).copy()
    simulator.AdvanceTo(3.0)
    wrench_S = station.diagram.GetOutputPort("ft_wrench").Eval(sc).copy()
    tip_W = station.diagram.GetOutputPort("truth_tip_contact_force_W").Eval(sc).copy()
    plant = station.plant
    pc = plant.GetMyContextFromRoot(context)
    X_WS = plant.EvalBodyPoseInWorld(pc, plant.GetBodyByName("gripper_base", station.gripper)).GetAsMatrix4()
    slide = plant.GetJointByName("pen_tip_slide").get_translation(pc)
    X_WP = plant.EvalBodyPoseInWorld(pc, plant.GetBodyByName("pen_body", station.pen)).GetAsMatrix4()
    X_WG = plant.CalcRelativeTransform(pc, plant.world_frame(), plant.GetFrameByName("tool_center", station.gripper))
    pen_slip = (np.linalg.inv(X_WG.GetAsMatrix4()) @ X_WP @ X_PG_grasp())[:3, 3]
    return before, wrench_S, X_WS, tip_W, slide, pen_slip


@pytest.mark.slow
def test_pressing_the_pen_5_mm_into_the_board_reads_2_N_with_the_environment_sign():
    before, wrench_S, X_WS, tip_W, slide, pen_slip = run_press(press_scenario(), 0.005)
    assert np.linalg.norm(pen_slip) < 2e-4, f"pen slipped {pen_slip * 1000} mm in the gripper"
    assert np.abs(before[:3]).max() < 0.05, f"tared reading before contact should be ~0, got {before[:3]}"
    F_W = X_WS[:3, :3] @ wrench_S[:3]
    # Sign convention: the board pushes the tool UP (+z world); the sensor reports that force.
    assert F_W[2] == pytest.approx(2.0, abs=0.1), f"F/T force in world {F_W.round(3)} N (sensor frame " \
                                                  f"{wrench_S[:3].round(3)})"
    assert tip_W[2] == pytest.approx(F_W[2], abs=0.05), "sensor agrees with the true tip contact force"
    assert slide == pytest.approx(-0.005, abs=0.0005), f"tip spring compressed {slide * 1000:.2f} mm"
    # In the sensor frame the pen axis is +x_S (pointing down), so the push is along -x_S.
    assert wrench_S[0] == pytest.approx(-2.0, abs=0.1)


def test_servo_velocity_step_is_first_order_with_T_rob_about_100_ms():
    result = identify_servo_time_constant(load_scenario())
    assert 0.08 <= result["servo_time_constant_s"] <= 0.12, result
    assert result["fit_rms_rad_per_s"] < 0.02, f"response not close to first order: {result}"


# --- the robot's servo (issue 15, item 1): delay, hold, limits, friction ---

#: Values of the kind recommended for the thesis's IRB 2000 (vfdrake/station.py, the comment
#: block above _limited_servo_system).
SERVO_DELAY_S, SERVO_SAMPLE_PERIOD_S = 0.012, 0.004
SPEED_LIMIT_DEG_S = [115.0, 115.0, 115.0, 280.0, 300.0, 400.0]
ACCELERATION_LIMIT_DEG_S2 = [1150.0, 1150.0, 1150.0, 2800.0, 3000.0, 4000.0]
COULOMB_NM, VISCOUS_NMS = [40.0, 40.0, 25.0, 5.0, 5.0, 3.0], [30.0, 30.0, 20.0, 2.0, 2.0, 1.0]


def with_robot(s, **robot):
    return dc.replace(s, robot=dc.replace(s.robot, **robot))


def joint_response(s, times, velocities, joint=0, duration=None):
    """(t, q, v, q_end) of ``joint`` (rad, rad/s; 1 kHz) under a piecewise-constant velocity
    reference (``velocities[i]`` from ``times[i]``; 0 before) with its consistent position ramp;
    ``q_end`` is where the position reference ends."""
    from pydrake.systems.primitives import LogVectorOutput
    station = build_station(s, cameras=False, check_visibility=False)
    builder = DiagramBuilder()
    builder.AddSystem(station.diagram)
    q0 = np.radians(s.robot.q_initial_deg)
    velocity = np.concatenate([velocities, [velocities[-1]]])
    q = add_joint_velocity_profile(builder, station, q0, joint, times, velocity)
    q_log = LogVectorOutput(station.diagram.GetOutputPort("joint_position_measured"), builder, s.time_step)
    v_log = LogVectorOutput(station.diagram.GetOutputPort("joint_velocity_measured"), builder, s.time_step)
    simulator, context, _ = start_simulation(builder.Build(), station)
    simulator.AdvanceTo(times[-1] if duration is None else duration)
    return (q_log.FindLog(context).sample_times(), q_log.FindLog(context).data()[joint],
            v_log.FindLog(context).data()[joint], q[joint, -1])


def test_with_every_servo_imperfection_off_the_servo_is_the_linear_cascade_of_before():
    from pydrake.systems.primitives import LinearSystem
    from vfdrake.station import _servo_system
    s = load_scenario(IDEAL)
    r = s.robot
    assert (r.servo_delay_s, r.servo_sample_period_s) == (0.0, 0.0) and not (
        r.joint_speed_limit_deg_s or r.joint_acceleration_limit_deg_s2 or r.joint_coulomb_friction_Nm
        or r.joint_viscous_friction_Nms), "ideal.yaml's servo imperfections are off (else update this test)"
    station = build_station(s, cameras=False)
    names = {station.diagram.GetSystems()[i].get_name() for i in range(len(station.diagram.GetSystems()))}
    assert not names & {"servo_reference_delay", "servo_reference_hold", "joint_coulomb_friction"}, names
    servo = station.diagram.GetSubsystemByName("joint_servo")
    reference = _servo_system(s.time_step, r.servo_velocity_time_constant_s, r.servo_position_gain)
    assert isinstance(servo, LinearSystem)
    for name in ("A", "B", "C", "D"):
        assert np.array_equal(getattr(servo, name)(), getattr(reference, name)()), f"servo matrix {name} changed"
    context = station.plant.CreateDefaultContext()
    assert all(station.plant.GetJointByName(j, station.arm).GetDamping(context) == 0.0 for j in
               ("joint1", "joint6")), "no joint damping without viscous friction"
    # The figures the station gave before issue 15: T = 99.94 ms and a 1.04 ms dead time (the
    # plant's one-step pipeline), a near-perfect first-order fit.
    result = identify_servo_time_constant(s)
    assert result["servo_time_constant_s"] == pytest.approx(0.09994, abs=2e-5), result
    assert result["servo_dead_time_s"] == pytest.approx(0.00104, abs=5e-5), result
    assert result["fit_rms_rad_per_s"] < 1e-4, result


def test_the_reference_delay_and_hold_show_in_the_step_response_as_a_dead_time():
    s = load_scenario(IDEAL)
    base = identify_servo_time_constant(s)
    delayed = identify_servo_time_constant(with_robot(s, servo_delay_s=SERVO_DELAY_S))
    assert delayed["servo_dead_time_s"] - base["servo_dead_time_s"] == pytest.approx(SERVO_DELAY_S, abs=1e-4), \
        f"a pure delay of {SERVO_DELAY_S} s adds exactly that: {delayed}"
    both = identify_servo_time_constant(with_robot(s, servo_delay_s=SERVO_DELAY_S,
                                                   servo_sample_period_s=SERVO_SAMPLE_PERIOD_S))
    expected = SERVO_DELAY_S + SERVO_SAMPLE_PERIOD_S / 2
    assert both["servo_dead_time_s"] == pytest.approx(expected, abs=2e-3), \
        f"dead time {both['servo_dead_time_s'] * 1e3:.2f} ms, expected delay + half the hold {expected * 1e3:.1f} ms"
    for result in (delayed, both):
        assert result["servo_time_constant_s"] == pytest.approx(0.1, abs=1e-3), "the lag is still T_v"
        assert result["fit_rms_rad_per_s"] < 1e-3, f"still a good first-order-plus-dead-time fit: {result}"


def test_the_servo_samples_and_holds_its_references_at_its_own_period():
    s = with_robot(load_scenario(IDEAL), servo_sample_period_s=0.01)
    station = build_station(s, cameras=False)
    builder = DiagramBuilder()
    builder.AddSystem(station.diagram)
    q0 = np.radians(s.robot.q_initial_deg)
    ramp = PiecewisePolynomial.FirstOrderHold([0.0, 1.0], np.column_stack([q0, q0 + 0.1]))
    add_joint_trajectory_source(builder, station, ramp)
    simulator, context, _ = start_simulation(builder.Build(), station)
    hold = station.diagram.GetSubsystemByName("servo_reference_hold")
    hold_context = hold.GetMyContextFromRoot(context)
    held = []
    for k in range(1, 61):
        simulator.AdvanceTo(k * s.time_step)
        held.append(hold.get_output_port().Eval(hold_context)[0])      # q_cmd - q0 of joint 1
    held = np.array(held)
    changes = np.nonzero(np.diff(held))[0] + 2                          # plant steps where the held value changed
    assert list(changes) == [11, 21, 31, 41, 51], f"the references change only every 10 ms: at steps {changes}"
    assert held[10] == pytest.approx(0.1 * 0.01), "each hold samples the reference at its instant"


def test_speed_and_acceleration_limits_bind_on_a_fast_reference_and_the_joint_ends_where_it_is_sent():
    s = load_scenario(IDEAL)
    limited = with_robot(s, joint_speed_limit_deg_s=SPEED_LIMIT_DEG_S,
                         joint_acceleration_limit_deg_s2=ACCELERATION_LIMIT_DEG_S2)
    V, A = math.radians(SPEED_LIMIT_DEG_S[0]), math.radians(ACCELERATION_LIMIT_DEG_S2[0])
    # 3 rad/s for 0.6 s, 1.5 times the joint's rated speed.
    for scenario, binds in ((s, False), (limited, True)):
        t, q, v, q_end = joint_response(scenario, [0.0, 0.1, 0.7, 3.5], [0.0, 3.0, 0.0])
        if binds:
            assert V * 0.995 < v.max() <= V * 1.001, f"joint 1 at {v.max():.4f} rad/s, its limit is {V:.4f}"
            assert abs(q[-1] - q_end) < 1e-5, f"the limited joint ends {q[-1] - q_end:.2e} rad off the reference"
        else:
            assert v.max() > 2.9, "without limits the joint follows the fast reference"
    # A reversal from +1.5 to -1.5 rad/s (within the speed limit): 30 rad/s^2 in the first-order response.
    for scenario, binds in ((s, False), (limited, True)):
        t, q, v, q_end = joint_response(scenario, [0.0, 0.1, 0.6, 1.1, 3.0], [0.0, 1.5, -1.5, 0.0])
        acceleration = np.abs(np.diff(v) / np.diff(t)).max()
        if binds:
            assert 0.98 * A < acceleration < 1.08 * A, \
                f"joint 1 accelerates at {acceleration:.2f} rad/s^2, its limit is {A:.2f}"
            assert abs(q[-1] - q_end) < 1e-5, f"the limited joint ends {q[-1] - q_end:.2e} rad off the reference"
        else:
            assert acceleration > 1.4 * A


def test_the_limits_do_not_bind_in_the_task_motions():
    """The largest velocity steps the task's trajectory block sends (from rest to its joint speed
    limits and back: joint moves, screws saturated at those limits) leave the limited servo
    identical to the linear one. (A full reversal at those limits, never sent, would bind.)"""
    from pydrake.systems.primitives import LinearSystem, LogVectorOutput, Multiplexer, TrajectorySource
    from vfdrake.diagrams.grasp import MAX_JOINT_SPEED
    from vfdrake.station import _limited_servo_system, _servo_system
    dt, T_v, K_p = 0.001, 0.1, 5.0
    q0 = np.radians([0.0, 15.0, 10.0, 0.0, 65.0, 0.0])
    assert np.all(np.degrees(MAX_JOINT_SPEED) <= np.asarray(SPEED_LIMIT_DEG_S)), "the block's limits are below"
    times = np.array([0.0, 0.1, 0.4, 0.7, 1.0, 1.3, 1.6, 2.0])
    speeds = np.column_stack([np.zeros(6), MAX_JOINT_SPEED, np.zeros(6), -MAX_JOINT_SPEED, np.zeros(6),
                              0.5 * MAX_JOINT_SPEED, np.zeros(6), np.zeros(6)])
    positions = q0[:, None] + np.concatenate([np.zeros((6, 1)), np.cumsum(speeds[:, :-1] * np.diff(times), axis=1)],
                                             axis=1)
    outputs = []
    for servo in (_servo_system(dt, T_v, K_p), _limited_servo_system(dt, T_v, K_p, q0, np.radians(SPEED_LIMIT_DEG_S),
                                                                     np.radians(ACCELERATION_LIMIT_DEG_S2))):
        if isinstance(servo, LinearSystem):
            servo.configure_default_state(np.concatenate([q0, np.zeros(6), q0]))
        builder = DiagramBuilder()
        builder.AddSystem(servo)
        q_source = builder.AddSystem(TrajectorySource(PiecewisePolynomial.FirstOrderHold(times, positions)))
        v_source = builder.AddSystem(TrajectorySource(PiecewisePolynomial.ZeroOrderHold(times, speeds)))
        mux = builder.AddSystem(Multiplexer([6, 6]))
        builder.Connect(q_source.get_output_port(), mux.get_input_port(0))
        builder.Connect(v_source.get_output_port(), mux.get_input_port(1))
        builder.Connect(mux.get_output_port(0), servo.get_input_port(0))
        log = LogVectorOutput(servo.get_output_port(0), builder, dt)
        simulator = Simulator(builder.Build())
        simulator.AdvanceTo(times[-1])
        outputs.append(log.FindLog(simulator.get_context()).data())
    linear, limited = outputs
    change = np.abs(limited - linear).max()
    assert change < 1e-9, f"the limits changed the servo's reference by {change:.2e}"
    acceleration = np.abs(np.diff(linear[6:], axis=1)).max(axis=1) / dt
    assert np.all(acceleration < 0.95 * np.radians(ACCELERATION_LIMIT_DEG_S2)), np.degrees(acceleration)


def test_joint_friction_slows_a_joint_as_its_law_says():
    """Coulomb (smooth, tanh) and viscous friction against the stiff joint PD: at a constant
    joint speed v the joint lags its reference by (F_c tanh(v / v_c) + b v) / k_p more."""
    from vfdrake.station import COULOMB_SMOOTHING_RAD_S
    s = load_scenario(IDEAL)
    rough = with_robot(s, joint_coulomb_friction_Nm=COULOMB_NM, joint_viscous_friction_Nms=VISCOUS_NMS)
    times, speeds = [0.0, 0.1, 0.8, 1.5, 2.2], [0.0, 0.1, 0.3, -0.2]
    t, q_free, _, _ = joint_response(s, times, speeds)
    _, q_rough, _, _ = joint_response(rough, times, speeds)
    k_p = s.robot.joint_pd_stiffness
    for end, v in zip(times[2:], speeds[1:]):
        i = np.searchsorted(t, end - 0.002)
        law = (COULOMB_NM[0] * math.tanh(v / COULOMB_SMOOTHING_RAD_S) + VISCOUS_NMS[0] * v) / k_p
        lag = q_free[i] - q_rough[i]
        assert lag == pytest.approx(law, rel=2e-3), \
            f"at {v} rad/s the joint lags {lag:.3e} rad more, the law says {law:.3e} rad"


def test_camera_that_sees_none_of_the_workspace_is_named():
    s = load_scenario()
    blind = dc.replace(s.cameras[1], look_at=[1.98, 3.0, 2.4], up=[0.0, 0.0, 1.0])
    s = dc.replace(s, cameras=[s.cameras[0], blind])
    with pytest.raises(ScenarioError, match="camera 'camera2' sees none of the workspace"):
        build_station(s, cameras=False)


def test_station_ports_are_the_hardware_set_plus_named_truth():
    s = load_scenario()
    station = build_station(s, cameras=False)
    d = station.diagram
    inputs = {d.get_input_port(i).get_name() for i in range(d.num_input_ports())}
    outputs = {d.get_output_port(i).get_name() for i in range(d.num_output_ports())}
    assert inputs == {"joint_position_command", "joint_velocity_command", "gripper_command", "ft_tare_request"}
    hardware = {o for o in outputs if not o.startswith("truth_")}
    assert hardware == {"joint_position_measured", "joint_velocity_measured", "gripper_width_measured", "ft_wrench"}


def capture_log(capture, times, color=None):
    """(capture_time, image) of a CameraCapture fed a fixed mid-gray image, at the given times."""
    from pydrake.systems.sensors import ImageRgba8U
    simulator = Simulator(capture)
    context = simulator.get_mutable_context()
    image = ImageRgba8U(32, 24)
    image.mutable_data[:] = 128 if color is None else color
    capture.get_input_port(0).FixValue(context, image)
    log = []
    for t in times:
        simulator.AdvanceTo(t)
        log.append((capture.GetOutputPort("capture_time").Eval(context)[0],
                    np.asarray(capture.GetOutputPort("image").Eval(context).data)[:, :, 0].copy()))
    return log


def test_a_dropped_frame_repeats_the_previous_image_and_its_capture_time():
    from vfdrake.sensor_models import CameraFaultModel
    from vfdrake.systems.station_sensors import CameraCapture
    faults = CameraFaultModel(drop_probability=0.3, seed=1)
    capture = CameraCapture(32, 24, 0.1, 0.0, noise_sigma=2.0, faults=faults)
    log = capture_log(capture, np.arange(40) * 0.1 + 0.05)
    dropped = [faults.dropped(k) for k in range(40)]
    assert 5 <= sum(dropped) <= 20, "the seeded drops happen"
    for k in range(1, 40):
        if dropped[k]:
            assert log[k][0] == log[k - 1][0] and np.array_equal(log[k][1], log[k - 1][1]), \
                f"frame {k} dropped: the grabber must report the previous frame and its capture time"
        else:
            assert log[k][0] == pytest.approx(0.1 * k) and not np.array_equal(log[k][1], log[k - 1][1]), \
                f"frame {k}: a new frame (new noise) at its own capture time"


def test_a_blinded_camera_delivers_new_saturated_frames_only_during_the_interval():
    from vfdrake.sensor_models import CameraFaultModel
    from vfdrake.systems.station_sensors import CameraCapture
    capture = CameraCapture(32, 24, 0.1, 0.0, noise_sigma=2.0,
                            faults=CameraFaultModel(blind_start=1.0, blind_duration=1.0))
    log = capture_log(capture, np.arange(30) * 0.1 + 0.05)
    for k, (time, image) in enumerate(log):
        assert time == pytest.approx(0.1 * k), "blinded frames are new frames"
        if 10 <= k < 20:
            assert np.all(image == 255), f"frame {k} inside the blinding must be saturated white"
        else:
            assert abs(image.mean() - 128) < 3, f"frame {k} outside the blinding must be the scene"


def test_a_delayed_camera_delivers_each_frame_its_latency_after_capture():
    from vfdrake.systems.station_sensors import CameraCapture
    capture = CameraCapture(32, 24, 1 / 30, 0.011, latency=0.0667)
    times = np.arange(1, 40) * (1 / 15)
    log = capture_log(capture, times)
    for t, (capture_time, _) in zip(times, log):
        expected = 0.011 + np.floor((t - 0.0667 - 0.011) / (1 / 30) + 1e-9) * (1 / 30)
        if expected < 0.011:
            assert np.isnan(capture_time), "nothing delivered yet"
        else:
            assert capture_time == pytest.approx(expected), f"at t = {t:.3f} s"
            assert 0.0667 <= t - capture_time < 0.0667 + 1 / 30 + 1e-9


def test_with_read_times_the_reads_see_the_same_frames_and_unread_frames_are_not_rendered():
    from pydrake.common.value import AbstractValue
    from pydrake.systems.framework import DiagramBuilder as Builder, LeafSystem
    from pydrake.systems.sensors import ImageRgba8U
    from vfdrake.systems.station_sensors import CameraCapture

    class CountingRenderer(LeafSystem):
        """A mid-gray 'camera' that counts its renders (output evaluations)."""
        def __init__(self):
            super().__init__()
            self.renders = 0
            self.DeclareAbstractOutputPort("color", lambda: AbstractValue.Make(ImageRgba8U(32, 24)), self._calc,
                                           prerequisites_of_calc={self.time_ticket()})

        def _calc(self, context, output):
            self.renders += 1
            output.get_mutable_value().mutable_data[:] = 128

    reads = [0.25, 0.5, 1.0 / 30 * 20 + 0.011 + 0.02, 1.3]    # the third exactly at a frame's delivery
    logs, renders = {}, {}
    for gated in (False, True):
        builder = Builder()
        source = builder.AddSystem(CountingRenderer())
        capture = builder.AddSystem(CameraCapture(32, 24, 1 / 30, 0.011, noise_sigma=2.0, latency=0.02))
        builder.Connect(source.get_output_port(0), capture.get_input_port(0))
        simulator = Simulator(builder.Build())
        context = simulator.get_mutable_context()
        if gated:
            capture.set_read_times(context, reads)
        logs[gated] = []
        capture_context = capture.GetMyContextFromRoot(context)
        for t in reads:
            simulator.AdvanceTo(t)
            logs[gated].append((capture.GetOutputPort("capture_time").Eval(capture_context)[0],
                                np.asarray(capture.GetOutputPort("image").Eval(capture_context).data)[:, :, 0].copy()))
        renders[gated] = source.renders
    for (t_all, image_all), (t_gated, image_gated), t in zip(logs[False], logs[True], reads):
        assert t_gated == pytest.approx(t_all), f"read at {t:.3f} s: frame of {t_gated} s instead of {t_all} s"
        assert np.array_equal(image_all, image_gated), f"read at {t:.3f} s: a different image (noise) was delivered"
    assert renders[True] <= 2 * len(reads) and renders[False] >= 35, \
        f"{renders[True]} renders for {len(reads)} reads (every frame: {renders[False]})"


def test_read_times_render_only_the_frames_next_to_each_read():
    from vfdrake.systems.station_sensors import CameraCapture
    capture = CameraCapture(32, 24, 0.1, 0.0, latency=0.0)
    reads = np.array([0.55, 1.0])
    frames = np.arange(0, 16) * 0.1
    used = [capture._read(t, reads) for t in frames]
    assert [round(t, 1) for t, u in zip(frames, used) if u] == [0.5, 0.9, 1.0], \
        "the frame before 0.55 s, and both neighbours of the read at the frame instant 1.0 s"


def slip_of_a_held_pen(peak_force_N, duration_s=0.02):
    """Axial slip (m, + toward the tip) of the held pen in the gripper after a force pulse, the arm held still."""
    from pydrake.systems.primitives import ConstantVectorSource
    s = load_scenario()
    s = dc.replace(s, pen=dc.replace(s.pen, start="gripper", grasp_offset_m=[], grasp_offset_deg=0.0),
                   faults=dc.replace(s.faults, pen_slip_force_N=peak_force_N, pen_slip_time_s=0.3,
                                     pen_slip_duration_s=duration_s))
    station = build_station(s, cameras=False, check_visibility=False)
    builder = DiagramBuilder()
    builder.AddSystem(station.diagram)
    q0 = np.radians(s.robot.q_initial_deg)
    for name, value in (("joint_position_command", q0), ("joint_velocity_command", np.zeros(6))):
        builder.Connect(builder.AddSystem(ConstantVectorSource(value)).get_output_port(),
                        station.diagram.GetInputPort(name))
    simulator, context, _ = start_simulation(builder.Build(), station, gripper_command=1.0)
    plant = station.plant
    pc = plant.GetMyContextFromRoot(context)
    pen, gripper = plant.GetBodyByName("pen_body", station.pen), plant.GetBodyByName("gripper_base", station.gripper)

    def pen_in_gripper():
        return (plant.EvalBodyPoseInWorld(pc, gripper).inverse() @ plant.EvalBodyPoseInWorld(pc, pen)).GetAsMatrix4()

    simulator.AdvanceTo(0.29)
    before = pen_in_gripper()
    simulator.AdvanceTo(0.8)
    after = pen_in_gripper()
    return float((after[:3, 3] - before[:3, 3]) @ before[:3, 0])


def test_the_pen_slips_in_the_gripper_only_when_the_force_beats_the_pads_friction():
    held = slip_of_a_held_pen(35.0)
    slipped = slip_of_a_held_pen(52.0)
    assert abs(held) < 5e-5, f"35 N is below the grip's friction: the pen moved {held * 1000:.3f} mm"
    assert 0.002 < slipped < 0.01, f"52 N for 20 ms slips the pen a few mm toward its tip, got {slipped * 1000:.2f} mm"


def test_station_delays_camera2_by_the_fault_while_rendering_only_the_frames_a_15_Hz_reader_uses():
    s = load_scenario()
    delay = 2 / 30
    s = dc.replace(s, faults=dc.replace(s.faults, camera_delay_s=delay))
    h = 1 / 15
    station, simulator, context = station_at_rest(s, reader_period=h)
    ages = []
    for k in range(3, 10):
        simulator.AdvanceTo(k * h - 1e-6)           # just before the reader's sample
        t = context.get_time()
        ages.append([t - station.diagram.GetOutputPort(f"camera{i}_capture_time").Eval(context)[0] for i in (1, 2)])
    ages = np.array(ages)
    # Without the fault a 15 Hz reader sees the frame completed last before its sample: at most one
    # 30 Hz period old; the delayed camera's frames are `delay` older.
    assert np.all((ages[:, 0] > 0) & (ages[:, 0] <= 1 / 30 + 1e-5)), ages[:, 0]
    assert np.all((ages[:, 1] >= delay - 1e-5) & (ages[:, 1] <= delay + 1 / 30 + 1e-5)), ages[:, 1]
    image = np.asarray(station.diagram.GetOutputPort("camera2_image").Eval(context).data)
    assert image.std() > 5, "camera 2 delivers rendered frames, not the blank start image"


def test_projected_features_are_where_the_rendered_images_show_the_dots(rendered):
    """``image.features: projected``: no rendering, and every dot of the rendered images (gripper,
    pen, board) is a visible projected point within 1 px of its blob, through the same lens."""
    from vfdrake.scenario import with_features
    station_r, _, images = rendered
    station, simulator, context = station_at_rest(with_features(load_scenario(), "projected"))
    simulator.AdvanceTo(0.05)
    names = [station.diagram.get_output_port(i).get_name() for i in range(station.diagram.num_output_ports())]
    assert "camera1_features" in names and not any(n.startswith(("camera1_image", "truth_camera")) for n in names)
    known = station.known_features
    groups = {"gripper_dot_": 4, "pen_dot_": 5, "board_dot_": 4}
    for prefix, count in groups.items():
        assert sum(n.startswith(prefix) for n in known.names) == count, f"known {prefix}* dots: {known.names}"
    for k, image in enumerate(images):
        measured = station.diagram.GetOutputPort(f"camera{k + 1}_features").Eval(context).reshape(-1, 3)
        _, _, stats, centroids = cv2.connectedComponentsWithStats((image < 60).astype(np.uint8), connectivity=4)
        centroids = centroids[1:][stats[1:, cv2.CC_STAT_AREA] >= 9]
        for name, (u, v, radius) in zip(known.names, measured):
            if not name.startswith(tuple(groups)):
                continue
            assert np.isfinite(u), f"camera{k + 1}: {name} is visible in the render but not projected"
            d = np.min(np.linalg.norm(centroids - [u, v], axis=1))
            assert d < 1.0, f"camera{k + 1}: {name} projected {d:.2f} px from its rendered blob"
            assert 3.0 < radius < 5.0, f"camera{k + 1}: {name} radius {radius:.2f} px"


def test_the_flexible_board_rests_in_its_plane_and_tilts_about_its_stand_as_F_r2_over_k():
    """Thesis 3.4's flexible board: under gravity alone the board rests in the scenario's plane
    (the stand's springs are preloaded by its weight); a 2 N push into the surface at r from the
    stand lowers that point by F r^2 / k (both tilt axes have stiffness k)."""
    from pydrake.common.value import AbstractValue
    from pydrake.multibody.math import SpatialForce
    from pydrake.multibody.parsing import Parser
    from pydrake.multibody.plant import AddMultibodyPlant, ExternallyAppliedSpatialForce, MultibodyPlantConfig
    from pydrake.multibody.tree import PdControllerGains
    from pydrake.systems.analysis import Simulator
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.primitives import ConstantValueSource

    from vfdrake.scenario import WhiteboardConfig, plane_pose, resolve_model_path
    from vfdrake.station import _mount_board

    k = 300.0
    wb = WhiteboardConfig(tilt_stiffness_Nm_per_rad=k, support_xy=[-0.15, 0.0])
    X_WBoard = plane_pose(wb.p1, wb.p2, wb.p4, wb.center_xy, wb.yaw_deg)
    p_BoardQ = np.array([0.09, 0.06, 0.0])
    deflections = []
    for push_N in (0.0, 2.0):
        builder = DiagramBuilder()
        plant, _ = AddMultibodyPlant(MultibodyPlantConfig(time_step=1e-3, discrete_contact_approximation="lagged"),
                                     builder)
        board, = Parser(plant).AddModels(str(resolve_model_path(wb.model)))
        _mount_board(plant, board, wb, X_WBoard)
        plant.GetJointActuatorByName("board_shift", board).set_controller_gains(PdControllerGains(p=1e7, d=2e4))
        plant.Finalize()
        surface = plant.GetBodyByName("board_surface", board)
        push = ExternallyAppliedSpatialForce()
        push.body_index, push.p_BoBq_B = surface.index(), p_BoardQ
        push.F_Bq_W = SpatialForce(np.zeros(3), -push_N * X_WBoard[:3, 2])
        source = builder.AddSystem(ConstantValueSource(AbstractValue.Make([push])))
        builder.Connect(source.get_output_port(), plant.get_applied_spatial_force_input_port())
        diagram = builder.Build()
        context = diagram.CreateDefaultContext()
        plant_context = plant.GetMyContextFromRoot(context)
        plant.get_desired_state_input_port(board).FixValue(plant_context, np.zeros(2))
        Simulator(diagram, context).AdvanceTo(3.0)
        X_WS = surface.EvalPoseInWorld(plant_context).GetAsMatrix4()
        p_WQ = X_WS[:3, :3] @ p_BoardQ + X_WS[:3, 3]
        p_WQ_rest = X_WBoard[:3, :3] @ p_BoardQ + X_WBoard[:3, 3]
        deflections.append(float((p_WQ_rest - p_WQ) @ X_WBoard[:3, 2]))
    r2 = (p_BoardQ[0] - wb.support_xy[0]) ** 2 + (p_BoardQ[1] - wb.support_xy[1]) ** 2
    assert abs(deflections[0]) < 2e-6, f"the board sags {deflections[0] * 1e3:.3f} mm under its own weight"
    expected = 2.0 * r2 / k
    assert deflections[1] == pytest.approx(expected, rel=0.02), \
        f"2 N at {np.sqrt(r2):.3f} m from the stand: {deflections[1] * 1e3:.3f} mm, F r^2/k = {expected * 1e3:.3f} mm"


def windowed_and_full_frames(s, windows, t=0.05):
    """Images and rendered boxes at ``t`` of two stations at rest: one whose cameras render the
    fixed ``windows`` (per camera [u_min, v_min, u_max, v_max]), one rendering full frames."""
    frames = []
    for request in (windows, None):
        station, simulator, context = station_at_rest(s)
        for i, window in enumerate(windows, start=1):
            port = station.diagram.GetInputPort(f"camera{i}_render_window")
            port.FixValue(context, np.concatenate([[1.0], window]) if request is not None else np.zeros(5))
        simulator.AdvanceTo(t)
        frames.append([(np.asarray(station.diagram.GetOutputPort(f"camera{i}_image").Eval(context).data)[:, :, 0].copy(),
                        station.diagram.GetOutputPort(f"camera{i}_rendered_window").Eval(context).astype(int))
                       for i in (1, 2)])
    return station, frames


@pytest.mark.parametrize("blur_sigma_px", [0.0, 1.0])
def test_a_windowed_frame_equals_the_full_frame_inside_its_window_and_is_white_outside(blur_sigma_px):
    s = load_scenario()         # a lens, shot, read and additive noise, capture jitter
    s = dc.replace(s, image=dc.replace(s.image, blur_sigma_px=blur_sigma_px))
    station, simulator, context = station_at_rest(s)
    points = feature_points_W(station, context)["gripper"]
    windows = []
    for K, X_WC, dist in zip(station.camera_K, station.camera_poses, [c.distortion for c in s.cameras]):
        uv = project_points(K, X_WC, points, dist)
        windows.append(np.concatenate([uv.min(axis=0) - 18.0, uv.max(axis=0) + 18.0]))
    station, (windowed, full) = windowed_and_full_frames(s, windows)
    for camera, ((image_w, box_w), (image_f, box_f), window) in enumerate(zip(windowed, full, windows), start=1):
        u0, v0, u1, v1 = box_w
        assert list(box_f) == [0, 0, 320, 240], f"camera{camera}: a full frame reports the whole image"
        assert u0 <= window[0] and v0 <= window[1] and u1 > window[2] and v1 > window[3], \
            f"camera{camera}: the rendered box {box_w} does not contain the requested window {window}"
        assert (u1 - u0) * (v1 - v0) < 0.3 * 320 * 240, f"camera{camera}: window {box_w} is not small"
        inside = np.abs(image_w[v0:v1, u0:u1].astype(int) - image_f[v0:v1, u0:u1])
        assert inside.max() <= 1, f"camera{camera}: windowed and full frames differ by up to {inside.max()} " \
                                  f"gray levels inside the window ({np.count_nonzero(inside)} pixels)"
        assert np.count_nonzero(inside) <= 5, f"camera{camera}: {np.count_nonzero(inside)} pixels differ"
        outside = np.ones_like(image_w, bool)
        outside[v0:v1, u0:u1] = False
        assert np.all(image_w[outside] == 255), f"camera{camera}: the pixels outside the window are not white"
        assert image_f[v0:v1, u0:u1].min() < 80, f"camera{camera}: the window shows no dark dot"
