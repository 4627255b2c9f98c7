"""The simulation station: rendered features, pen contact force and sign, servo, bad input."""
import dataclasses as dc

import cv2
import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.trajectories import PiecewisePolynomial

from vfdrake.camera import project_points
from vfdrake.geometry import transform_points
from vfdrake.scenario import ScenarioError, load_scenario
from vfdrake.station import add_joint_trajectory_source, build_station, identify_servo_time_constant, start_simulation
from vfdrake.tool_geometry import R_WG_drawing, X_PG_grasp, features, pen_dots_P, tool_pose_for_tip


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


def render_default():
    s = load_scenario()
    station = build_station(s)
    simulator = Simulator(station.diagram)
    context = simulator.get_mutable_context()
    station.initialize(context)
    q0 = np.radians(s.robot.q_initial_deg)
    station.diagram.GetInputPort("joint_position_command").FixValue(context, q0)
    station.diagram.GetInputPort("joint_velocity_command").FixValue(context, np.zeros(6))
    station.diagram.GetInputPort("gripper_command").FixValue(context, [0.0])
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
    s = load_scenario()
    s = dc.replace(s, pen=dc.replace(s.pen, start="gripper"),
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
