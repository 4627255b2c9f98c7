"""The simulation station: plant, scene graph, cameras, F/T sensor, joint servo, gripper.

:func:`build_station` turns a :class:`vfdrake.scenario.Scenario` into a Drake ``Diagram``
whose ports are the ones a hardware station of the thesis's lab would offer (thesis 1.2):

Inputs
    ``joint_position_command`` (6, rad) and ``joint_velocity_command`` (6, rad/s): the
    trajectory references of the IRB's cascaded joint servo (thesis Fig. 1.2, eq. 2.31).
    ``gripper_command`` (1): 0 = open, 1 = closed (position-controlled jaws squeeze the object).
    ``ft_tare_request`` (1, optional): > 0.5 at a sensor sample tares the F/T sensor.
    ``camera1_render_window``, ``camera2_render_window`` (5, optional): ``[use_window, u_min,
    v_min, u_max, v_max]`` px: while ``use_window`` > 0.5 the camera renders only that window
    (``image.windowed_rendering``; :class:`vfdrake.systems.RenderWindowRequests` combines the
    trackers' and detectors' requests); unconnected: full frames. Not with ``image.features:
    projected`` (nothing is rendered).
Outputs
    ``joint_position_measured`` (6, rad), ``joint_velocity_measured`` (6, rad/s),
    ``gripper_width_measured`` (1, m, distance between the pads),
    ``camera1_image``, ``camera2_image`` (ImageGrey8U, noisy, captured at the camera's frame
    rate with its own offset) and ``camera1_capture_time``, ``camera2_capture_time`` (s),
    ``camera1_rendered_window``, ``camera2_rendered_window`` (4, px: [u0, v0, u1, v1], exclusive
    ends, the rendered pixels of the delivered frame; the rest is white, ``NOT_RENDERED_GRAY``);
    with ``image.features: projected`` no image and no rendered window but ``camera1_features``,
    ``camera2_features`` (3 N: ``[u, v, radius]`` px of the N known dots, :class:`KnownFeaturePoints`,
    projected through the camera's true model with centroid noise, NaN where not visible;
    ``Station.features`` says which),
    ``ft_wrench`` (6: [Fx Fy Fz Mx My Mz] in the sensor frame S, N and N m; the wrench the
    environment exerts on the tool, after the tare),
Ground truth (evaluation only, never for control)
    ``truth_plant_state``, ``truth_body_poses``, ``truth_contact_results``,
    ``truth_tip_contact_force_W`` (3, N, the force on the pen tip), ``truth_ft_wrench``
    (6, the noise-free untared sensor wrench), ``truth_camera1_color`` / ``truth_camera2_color``.

Faults (``scenario.faults``, :class:`vfdrake.scenario.FaultConfig`) are injected here: dropped
and blinded camera frames and a delayed camera (in ``CameraCapture``), F/T drift and spikes (in
the sensor model), a board shift (the board's stiff prismatic mount) and a pen slip (a force on
the pen body, the slip through the gripper's contact).

The joint servo models the IRB's cascade (thesis Fig. 1.2) at the plant rate in C++ primitives:
the references reach it through a transport delay (``robot.servo_delay_s``) and are sampled
and held at the robot's own period (``robot.servo_sample_period_s``); an outer position loop
around an inner velocity loop with a first-order lag T_v (:func:`_servo_system`, a
``LinearSystem``), with joint speed and acceleration limits on its reference when the scenario
sets them (:func:`_limited_servo_system`); the plant's stiff implicit joint PD then tracks the
servo's output, against the joints' Coulomb and viscous friction. The response to a consistent
velocity step is first order with T_rob ~ 0.1 s after a dead time (thesis 2.34, 2.45;
:func:`identify_servo_time_constant` measures both: T_rob is what the controller's model,
``control.T_rob_s``, should be). The numbers and their sources: the comment block above
:func:`_limited_servo_system`. With every imperfection off (the default) the servo is the
linear cascade alone.
"""
from __future__ import annotations

import dataclasses as dc
import math

import numpy as np
from pydrake.geometry import (ClippingRange, ColorRenderCamera, DepthRange, DepthRenderCamera,
                              LightParameter, MakeRenderEngineVtk, RenderCameraCore, RenderEngineVtkParams,
                              Cylinder)
from pydrake.geometry import Role
from pydrake.math import RigidTransform, RotationMatrix, RollPitchYaw
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import AddMultibodyPlant, MultibodyPlantConfig
from pydrake.multibody.tree import (BodyIndex, FixedOffsetFrame, PdControllerGains, PrismaticSpring, RevoluteJoint,
                                    RevoluteSpring, SpatialInertia, UnitInertia, WeldJoint)
from pydrake.systems.framework import DiagramBuilder
from pydrake.symbolic import MakeVectorVariable, tanh as symbolic_tanh
from pydrake.systems.primitives import (AffineSystem, Demultiplexer, DiscreteTimeDelay, LinearSystem, MatrixGain,
                                        Multiplexer, Saturation, SymbolicVectorSystem, ZeroOrderHold)
from pydrake.systems.sensors import CameraInfo, RgbdSensor

from .camera import project_points
from .errors import one_line
from .kinematics import ArmKinematics
from .scenario import Scenario, ScenarioError, camera_intrinsics_and_pose, check_model_path, plane_pose
from .sensor_models import CameraFaultModel, ForceTorqueSensorModel
from .tool_geometry import X_PG_grasp, features as load_features
from .vision.lens import render_margin_px
from .vision.projected_features import BOX, CYLINDER, SPHERE
from .systems.render_scene import add_render_scene_graph
from .systems.station_sensors import (CameraCapture, ForceTorqueSensor, PenSlipForce, ProjectedFeatureCapture,
                                      TipContactForce)

__all__ = ["Station", "build_station", "KnownFeaturePoints", "FeatureOccluders", "known_feature_points",
           "KNOWN_FEATURE_PREFIXES", "tool_kinematics", "workspace_points", "identify_servo_time_constant",
           "pen_table_pose", "add_joint_trajectory_source", "start_simulation", "used_frame_schedule",
           "ARM_JOINTS"]

ARM_JOINTS = ("joint1", "joint2", "joint3", "joint4", "joint5", "joint6")


@dc.dataclass
class Station:
    """What :func:`build_station` returns: the diagram and handles into it."""
    diagram: object
    plant: object
    scene_graph: object
    scenario: Scenario
    arm: object                    # model instance
    gripper: object
    pen: object
    kinematics: ArmKinematics      # the arm's closed-form kinematics with the tool frame G
    X_FG: np.ndarray               # tool centre G in the flange frame F (4, 4)
    X_WBoard: np.ndarray           # board surface frame in the world (4, 4)
    camera_poses: list             # X_WC (4, 4) per camera (ground truth)
    camera_K: list                 # K (3, 3) per camera, OpenCV convention (ground truth)
    servo: object
    ft_sensor: object
    captures: list
    names: list                    # camera names
    #: How the cameras measure: "rendered" (ports ``cameraN_image``), "projected" (ports
    #: ``cameraN_features``: :class:`KnownFeaturePoints` projected) or "none" (no cameras).
    features: str = "rendered"
    known_features: object = None  # KnownFeaturePoints in projected mode

    @property
    def num_feature_points(self):
        """Known points per camera in projected mode (``cameraN_features`` has 3 x this), else 0."""
        return 0 if self.known_features is None else len(self.known_features.names)

    # A default context holds the scenario's initial state (the plant's and the servo's defaults).


def pen_table_pose(scenario, features):
    """Pose X_WP (4, 4) of the pen lying on the table at the scenario's (x, y, yaw)."""
    s = scenario
    z = s.table.height + features["rest_height_above_table"] + 1e-4
    X = np.eye(4)
    X[:3, :3] = RotationMatrix.MakeZRotation(math.radians(s.pen.yaw_deg)).matrix()
    X[:3, 3] = [s.pen.x, s.pen.y, z]
    return X


def workspace_points(scenario):
    """World points (N, 3) that each camera must see: the board's dots and corners, the pen."""
    wb = scenario.whiteboard
    X_WBoard = plane_pose(wb.p1, wb.p2, wb.p4, wb.center_xy, wb.yaw_deg)
    hx, hy = wb.half_size
    board = [[d.x, d.y, 0.0] for d in wb.dots] + [[sx * hx, sy * hy, 0.0] for sx in (-1, 1) for sy in (-1, 1)]
    p = (np.asarray(board) @ X_WBoard[:3, :3].T) + X_WBoard[:3, 3]
    pen = [[scenario.pen.x, scenario.pen.y, scenario.table.height + 0.012]]
    return np.vstack([p, pen])


def _add_dot(plant, body, name, X_BodyDot, radius, rgba=(0.03, 0.03, 0.03, 1.0)):
    shape = Cylinder(radius, 0.0004)
    X = RigidTransform(X_BodyDot)
    plant.RegisterVisualGeometry(body, X, shape, name, np.array(rgba))


def _servo_system(dt, T_v, K_p, n=6):
    """Discrete cascaded joint servo as a C++ LinearSystem at the plant rate.

    Input u = [q_cmd; v_cmd] (rad, rad/s), state x = [q_s; v_s; p], output y = [q_s; v_s]
    (the reference the plant's stiff joint PD tracks). ``p`` is the servo's interpolated
    reference position: its outer position loop (gain K_p, 1/s) corrects any inconsistency
    between the position and velocity references, p' = v_cmd + K_p (q_cmd - p), and the inner
    velocity loop follows v_inner = v_cmd + K_p (q_cmd - p) with a first-order lag T_v:
    v_s' = (v_inner - v_s) / T_v, q_s' = v_s. For consistent references (q_cmd = integral of
    v_cmd, as eq. 2.31 sends) the velocity response is exactly first order with T_v (thesis
    2.45) and the joint ends where the references end.
    """
    a = math.exp(-dt / T_v)
    I, Z = np.eye(n), np.zeros((n, n))
    c = (1.0 - a) * K_p
    A = np.block([[I, dt * a * I, -dt * c * I],
                  [Z, a * I, -c * I],
                  [Z, Z, (1.0 - dt * K_p) * I]])
    B = np.block([[dt * c * I, dt * (1.0 - a) * I],
                  [c * I, (1.0 - a) * I],
                  [dt * K_p * I, dt * I]])
    C = np.hstack([np.eye(2 * n), np.zeros((2 * n, n))])
    return LinearSystem(A, B, C, np.zeros((2 * n, 2 * n)), dt)


# --- The IRB 2000's joint servo as the external controller sees it (issue 15, item 1) ---------
# Every number of the servo model comes from the scenario (``scenario.robot``); the values
# recommended for the thesis's robot, and where each comes from:
#
# Published figures
#   * Structure: one built-in cascaded PID controller per joint, an outer position loop around an
#     inner velocity loop; the robot is driven from Matlab/Simulink by trajectories of position
#     and velocity references sent over the network (thesis 1.2, Fig. 1.2), here at the
#     controller rate of 15 or 30 Hz (ScrewToJointTrajectory, eq. 2.31).
#   * T_rob: "the robot dynamics can be described as a first order system with a time-constant of
#     around 100 ms" (thesis 2.3, with eq. 2.34), "estimated from a simple step response
#     experiment" (thesis 2.4, eq. 2.45): servo_velocity_time_constant_s = 0.100 s.
#   * Joint speed limits [115, 115, 115, 280, 300, 400] deg/s: about those of the IRB 2000
#     product specification, rounded (models/irb2000/README.md; the URDF's velocity limits).
#   * ABB S4 controller generation: a 4 ms servo (axis computer) cycle and a 24 ms path
#     interpolation cycle are the commonly published figures. The IRB 2000 of the thesis ran on
#     the earlier S3 controller, whose cycles we assume to be of the same order.
# Our assumptions (no published figure for the thesis's robot and interface)
#   * servo_sample_period_s = 0.004 s: the joint controllers sample and hold the external
#     references at the S4's 4 ms servo cycle.
#   * servo_delay_s = 0.012 s: transport delay of the references from the external computer to
#     the joint controllers (network, reception, one buffering/interpolation step of the robot
#     controller): three 4 ms servo cycles, half the 24 ms interpolation cycle. With the hold the
#     references take effect 0.012 + 0.004 / 2 = 0.014 s late on average.
#   * joint_acceleration_limit_deg_s2 = [1150, 1150, 1150, 2800, 3000, 4000]: the rated speed
#     divided by T_rob, i.e. the largest acceleration of the 100 ms first-order response to a
#     step from rest to the rated speed (the servo then follows the thesis's model up to its
#     rated speed and is limited beyond it; ABB publishes no joint accelerations).
#   * joint_coulomb_friction_Nm = [40, 40, 25, 5, 5, 3] and joint_viscous_friction_Nms =
#     [30, 30, 20, 2, 2, 1]: joint-side friction of a 10 kg-payload arm of this size, a few
#     percent of the ~1 kN m the main axes hold against gravity in this model. Against the
#     plant's stiff joint PD (robot.joint_pd_stiffness, 1e7 N m/rad: the servo's position loop
#     rejects load torques) 40 N m moves a joint by only 4 micro-radians.
#   * Smoothing velocity of the Coulomb law, COULOMB_SMOOTHING_RAD_S below (a local default: the
#     scenario has no field for it).
# Everything below runs at the plant rate and is built of Drake's C++ primitives (DESIGN.md 2).

#: Velocity scale v_c of the smooth Coulomb law tau = -F_c tanh(v / v_c), rad/s: full Coulomb
#: friction above ~3 v_c; explicit in the plant step, stable next to the stiff implicit joint PD.
COULOMB_SMOOTHING_RAD_S = 0.01
#: Natural frequency (rad/s, critically damped) with which a limited servo's reference catches up
#: with the unlimited response once a speed or acceleration limit lets go of it.
LIMITED_SERVO_CATCH_UP_RAD_S = 20.0


def _limited_servo_system(dt, T_v, K_p, q0, speed_limit, acceleration_limit):
    """The cascaded joint servo of :func:`_servo_system` with joint speed and acceleration limits.

    A Diagram of Drake primitives at the plant rate (a LinearSystem core, Saturation, MatrixGain,
    Multiplexer). State per joint ``[q_s, v_s, p, w, y]``:

    * ``p``, the interpolated reference, follows the references through the outer position loop
      with its speed limited: ``u = sat_V(v_cmd + K_p (q_cmd - p))``, ``p' = u``;
    * ``(y, w)`` is the unlimited first-order velocity response to ``u`` (lag T_v, exactly the
      ``(q_s, v_s)`` of :func:`_servo_system`);
    * ``(q_s, v_s)``, the servo's output (the reference the plant's joint PD tracks), follows
      ``(y, w)`` with the acceleration ``a = sat_A(w' + K_1 (y - q_s) + K_2 (w - v_s))``:
      ``v_s+ = sat_V(v_s + dt a)``, ``q_s+ = q_s + dt v_s+``, so that ``|v_s'| <= A`` and
      ``|v_s| <= V``.

    While no limit binds, ``q_s = y`` and ``v_s = w`` (to rounding): the servo is the linear
    one. Once a limit lets go, the position loop on ``y - q_s`` (gains K_1 = w_n^2, K_2 = 2 w_n,
    w_n = LIMITED_SERVO_CATCH_UP_RAD_S) brings the joint back onto the unlimited response, and
    ``p`` catches up with the references through the outer loop: consistent references still
    end where they end.

    Parameters
    ----------
    dt : float
        Plant step, s.
    T_v, K_p : float
        Velocity-loop time constant (s) and position-loop gain (1/s).
    q0 : array_like, shape (6,)
        Initial joint positions, rad (the servo's default state: at rest there).
    speed_limit, acceleration_limit : array_like, shape (6,)
        V (rad/s) and A (rad/s^2) per joint; ``inf`` where there is none.

    Returns
    -------
    pydrake.systems.framework.Diagram
        Input ``reference`` (12: [q_cmd (rad), v_cmd (rad/s)]), output ``servo_reference``
        (12: [q_s (rad), v_s (rad/s)]).
    """
    n = 6
    a = math.exp(-dt / T_v)
    I, Z = np.eye(n), np.zeros((n, n))
    # x = [q_s, v_s, p, w, y]; core input [u, v_new]: v_s+ = v_new, q_s+ = q_s + dt v_new.
    A = np.block([[I, Z, Z, Z, Z],
                  [Z, Z, Z, Z, Z],
                  [Z, Z, I, Z, Z],
                  [Z, Z, Z, a * I, Z],
                  [Z, Z, Z, dt * a * I, I]])
    B = np.block([[Z, dt * I],
                  [Z, I],
                  [dt * I, Z],
                  [(1.0 - a) * I, Z],
                  [dt * (1.0 - a) * I, Z]])
    V = np.broadcast_to(np.asarray(speed_limit, float), (n,)).copy()
    A_max = np.broadcast_to(np.asarray(acceleration_limit, float), (n,)).copy()
    w_n = LIMITED_SERVO_CATCH_UP_RAD_S
    k1, k2 = w_n * w_n, 2.0 * w_n
    builder = DiagramBuilder()

    def add(system, name):
        system = builder.AddSystem(system)
        system.set_name(name)
        return system

    core = add(LinearSystem(A, B, np.eye(5 * n), np.zeros((5 * n, 2 * n)), dt), "servo_core")
    core.configure_default_state(np.concatenate([q0, np.zeros(n), q0, np.zeros(n), q0]))
    # u = sat_V(v_cmd + K_p (q_cmd - p)), from [q_cmd, v_cmd, x]
    reference_and_state = add(Multiplexer([2 * n, 5 * n]), "reference_and_state")
    position_loop = add(MatrixGain(np.hstack([K_p * I, I, Z, Z, -K_p * I, Z, Z])), "position_loop")
    speed_of_reference = add(Saturation(-V, V), "speed_limit_of_reference")
    # acceleration = w' + K_1 (y - q_s) + K_2 (w - v_s), w' = (1 - a) / dt (u - w), from [u, x]
    u_and_state = add(Multiplexer([n, 5 * n]), "u_and_state")
    g = (1.0 - a) / dt
    catch_up = add(MatrixGain(np.hstack([g * I, -k1 * I, -k2 * I, Z, (k2 - g) * I, k1 * I])), "catch_up_loop")
    acceleration_limit = add(Saturation(-A_max, A_max), "acceleration_limit")
    # v_new = sat_V(v_s + dt acceleration), from [acceleration, x]
    acceleration_and_state = add(Multiplexer([n, 5 * n]), "acceleration_and_state")
    integrate = add(MatrixGain(np.hstack([dt * I, Z, I, Z, Z, Z])), "velocity_step")
    speed_limit = add(Saturation(-V, V), "speed_limit")
    core_input = add(Multiplexer([n, n]), "core_input")
    output = add(MatrixGain(np.eye(2 * n, 5 * n)), "servo_output")
    C = builder.Connect
    C(core.get_output_port(), reference_and_state.get_input_port(1))
    C(reference_and_state.get_output_port(0), position_loop.get_input_port())
    C(position_loop.get_output_port(), speed_of_reference.get_input_port())
    C(speed_of_reference.get_output_port(), u_and_state.get_input_port(0))
    C(core.get_output_port(), u_and_state.get_input_port(1))
    C(u_and_state.get_output_port(0), catch_up.get_input_port())
    C(catch_up.get_output_port(), acceleration_limit.get_input_port())
    C(acceleration_limit.get_output_port(), acceleration_and_state.get_input_port(0))
    C(core.get_output_port(), acceleration_and_state.get_input_port(1))
    C(acceleration_and_state.get_output_port(0), integrate.get_input_port())
    C(integrate.get_output_port(), speed_limit.get_input_port())
    C(speed_of_reference.get_output_port(), core_input.get_input_port(0))
    C(speed_limit.get_output_port(), core_input.get_input_port(1))
    C(core_input.get_output_port(0), core.get_input_port())
    C(core.get_output_port(), output.get_input_port())
    builder.ExportInput(reference_and_state.get_input_port(0), "reference")
    builder.ExportOutput(output.get_output_port(), "servo_reference")
    diagram = builder.Build()
    return diagram
    diagram = builder.Build()
    diagram.set_name("joint_servo")
    return diagram


def _mount_board(plant, board, wb, X_WBoard):
    """Weld the board to the world, or, with ``wb.tilt_stiffness_Nm_per_rad`` > 0, hang it on two
    revolute joints about its in-plane axes through the support point ``wb.support_xy`` with a
    :class:`RevoluteSpring` each (the thesis's flexible board, 3.4). The rest pose is the
    scenario's plane either way; under the pen's force the board tilts about its support."""
    mount = plant.GetFrameByName("board_mount", board)
    if wb.tilt_stiffness_Nm_per_rad <= 0.0:
        plant.WeldFrames(plant.world_frame(), mount, RigidTransform(X_WBoard))
        return
    X_WBoard = RigidTransform(X_WBoard)
    X_BoardSupport = RigidTransform([wb.support_xy[0], wb.support_xy[1], 0.0])
    X_WSupport = X_WBoard @ X_BoardSupport
    support = plant.AddFrame(FixedOffsetFrame("board_support", plant.world_frame(), X_WSupport, board))
    # A light link between the two joints (its inertia is negligible beside the plate's).
    link = plant.AddRigidBody("board_tilt_link", board, SpatialInertia(
        0.01, np.zeros(3), UnitInertia.SolidSphere(0.01)))
    damping = wb.tilt_damping_Nms_per_rad
    tilt_x = plant.AddJoint(RevoluteJoint("board_tilt_x", support, link.body_frame(), [1.0, 0.0, 0.0], damping))
    mount_on_support = plant.AddFrame(FixedOffsetFrame("board_mount_at_support", mount, X_BoardSupport, board))
    tilt_y = plant.AddJoint(RevoluteJoint("board_tilt_y", link.body_frame(), mount_on_support, [0.0, 1.0, 0.0],
                                          damping))
    # The stand carries the board's weight at the rest pose: each spring's nominal angle is
    # preloaded by the gravity torque about its axis there (small angles), so that the board
    # rests in the scenario's plane and only the pen's force tilts it.
    g_W = plant.gravity_field().gravity_vector()
    torque_W = np.zeros(3)
    for name in ("board_mount", "board_surface"):
        body = plant.GetBodyByName(name, board)
        p_WCom = X_WBoard.multiply(np.asarray(body.default_com()).reshape(3))
        torque_W += np.cross(p_WCom - X_WSupport.translation(), body.default_mass() * g_W)
    R_WBoard = X_WBoard.rotation().matrix()
    for joint, axis in ((tilt_x, R_WBoard[:, 0]), (tilt_y, R_WBoard[:, 1])):
        nominal = -float(torque_W @ axis) / wb.tilt_stiffness_Nm_per_rad
        plant.AddForceElement(RevoluteSpring(joint, nominal, wb.tilt_stiffness_Nm_per_rad))


def _offset_system(offset):
    """Stateless y = u + offset (C++ AffineSystem)."""
    offset = np.asarray(offset, float)
    m = len(offset)
    return AffineSystem(A=np.zeros((0, 0)), B=np.zeros((0, m)), f0=np.zeros(0), C=np.zeros((m, 0)),
                        D=np.eye(m), y0=offset)


def _servo_delay_steps(scenario):
    """The reference delay ``robot.servo_delay_s`` in whole plant steps (rounded)."""
    return int(round(scenario.robot.servo_delay_s / scenario.time_step))


def _add_joint_servo(builder, s, plant, arm, q0):
    """The robot's joint servo between the station's command inputs and the plant's desired state.

    joint_position_command, joint_velocity_command -> [transport delay ``robot.servo_delay_s``
    (DiscreteTimeDelay at the plant step, rounded to whole steps)] -> [sample and hold at
    ``robot.servo_sample_period_s`` (ZeroOrderHold)] -> cascaded servo (:func:`_servo_system`,
    or :func:`_limited_servo_system` with ``robot.joint_speed_limit_deg_s`` /
    ``robot.joint_acceleration_limit_deg_s2``) -> the plant's stiff joint PD. The delay and the
    hold work on the references' deviation from rest at q0 (their default state, zero, is then
    the arm at rest at q0 before t = 0). With every imperfection off (0, []) only the linear
    servo is built: the station of before issue 15.

    Parameters
    ----------
    builder : DiagramBuilder
        The station's builder (the plant is finalized).
    s : Scenario
    plant, arm
        The MultibodyPlant and the arm's model instance.
    q0 : numpy.ndarray, shape (6,)
        Initial joint positions, rad.

    Returns
    -------
    (servo, command_mux)
        The servo system (input 0: [q_cmd, v_cmd] after delay and hold; output 0: the desired
        arm state) and the Multiplexer whose inputs are the station's command inputs.

    Notes
    -----
    Values for the thesis's IRB 2000 (reasons in the comment block above
    :func:`_limited_servo_system`):

    * ``servo_velocity_time_constant_s`` 0.100 s: published (thesis 2.3, 2.45, "around 100 ms");
    * ``servo_sample_period_s`` 0.004 s: the ABB S4's published servo cycle, assumed for the
      IRB 2000's controller;
    * ``servo_delay_s`` 0.012 s: assumption (three 4 ms servo cycles, half the S4's published
      24 ms interpolation cycle);
    * ``joint_speed_limit_deg_s`` [115, 115, 115, 280, 300, 400]: published (IRB 2000 product
      specification, rounded);
    * ``joint_acceleration_limit_deg_s2`` [1150, 1150, 1150, 2800, 3000, 4000]: assumption
      (rated speed / T_rob);
    * ``joint_coulomb_friction_Nm`` [40, 40, 25, 5, 5, 3], ``joint_viscous_friction_Nms``
      [30, 30, 20, 2, 2, 1]: assumption.

    With these :func:`identify_servo_time_constant` finds T_rob = 99.9 ms and a dead time of
    14.6 ms (the delay, on average half the hold and the plant's one-step pipeline of 1 ms).
    """
    r = s.robot
    dt = s.time_step
    command_mux = builder.AddSystem(Multiplexer([6, 6]))
    command_mux.set_name("joint_command_mux")
    reference = command_mux.get_output_port(0)
    steps = _servo_delay_steps(s)
    hold = r.servo_sample_period_s > 0.0
    if steps > 0 or hold:
        rest = np.concatenate([q0, np.zeros(6)])
        to_deviation = builder.AddSystem(_offset_system(-rest))
        to_deviation.set_name("servo_reference_from_rest")
        builder.Connect(reference, to_deviation.get_input_port())
        reference = to_deviation.get_output_port()
        # Each sampled block delays by one plant step more than its own count (the servo reads
        # its output at the next step): DiscreteTimeDelay(dt, k) by k + 1 steps, a hold by one.
        # The delay block takes what the hold does not.
        remaining = steps - (1 if hold else 0)
        if remaining > 0:
            delay = builder.AddSystem(DiscreteTimeDelay(dt, remaining - 1, 12) if remaining > 1
                                      else ZeroOrderHold(dt, 12))
            delay.set_name("servo_reference_delay")
            builder.Connect(reference, delay.get_input_port())
            reference = delay.get_output_port()
        if hold:
            sampler = builder.AddSystem(ZeroOrderHold(r.servo_sample_period_s, 12))
            sampler.set_name("servo_reference_hold")
            builder.Connect(reference, sampler.get_input_port())
            reference = sampler.get_output_port()
        from_deviation = builder.AddSystem(_offset_system(rest))
        from_deviation.set_name("servo_reference")
        builder.Connect(reference, from_deviation.get_input_port())
        reference = from_deviation.get_output_port()
    T_v, K_p = r.servo_velocity_time_constant_s, r.servo_position_gain
    if r.joint_speed_limit_deg_s or r.joint_acceleration_limit_deg_s2:
        speed = np.radians(r.joint_speed_limit_deg_s) if r.joint_speed_limit_deg_s else np.full(6, np.inf)
        acceleration = (np.radians(r.joint_acceleration_limit_deg_s2) if r.joint_acceleration_limit_deg_s2
                        else np.full(6, np.inf))
        servo = builder.AddSystem(_limited_servo_system(dt, T_v, K_p, q0, speed, acceleration))
    else:
        servo = builder.AddSystem(_servo_system(dt, T_v, K_p))
        servo.configure_default_state(np.concatenate([q0, np.zeros(6), q0]))     # at rest at q0
    servo.set_name("joint_servo")
    builder.Connect(reference, servo.get_input_port(0))
    builder.Connect(servo.get_output_port(0), plant.get_desired_state_input_port(arm))
    return servo, command_mux


def _set_joint_viscous_friction(plant, s, arm):
    """Viscous joint friction ``robot.joint_viscous_friction_Nms`` as the arm joints' damping (the
    plant treats it implicitly). Call before ``Finalize``."""
    for name, b in zip(ARM_JOINTS, s.robot.joint_viscous_friction_Nms):
        plant.GetJointByName(name, arm).set_default_damping(float(b))


def _add_joint_coulomb_friction(builder, plant, s, arm):
    """Coulomb joint friction ``robot.joint_coulomb_friction_Nm`` on the arm's actuation input
    (added to the joint PD's torque): tau_i = -F_c,i tanh(v_i / COULOMB_SMOOTHING_RAD_S), a
    C++ SymbolicVectorSystem of the arm's joint velocities. Returns the system or None."""
    F_c = np.asarray(s.robot.joint_coulomb_friction_Nm, float)
    if F_c.size == 0 or not np.any(F_c > 0.0):
        return None
    x = MakeVectorVariable(12, "x")
    law = [-float(F_c[i]) * symbolic_tanh(x[6 + i] / COULOMB_SMOOTHING_RAD_S) for i in range(6)]
    friction = builder.AddSystem(SymbolicVectorSystem(input=x, output=law))
    friction.set_name("joint_coulomb_friction")
    builder.Connect(plant.get_state_output_port(arm), friction.get_input_port())
    builder.Connect(friction.get_output_port(), plant.get_actuation_input_port(arm))
    return friction


def used_frame_schedule(frame_period, offset, reader_period):
    """(period, offset) rendering only the camera frames a reader sampling at ``reader_period``
    uses: the last frame completed strictly before each of its samples.

    A controller at 15 Hz reading a 30 Hz camera uses every other frame; rendering only those
    gives it identical images at half the rendering cost. Without a slower reader (or when the
    periods are not integer multiples) the camera's own schedule is returned.
    """
    ratio = reader_period / frame_period
    if ratio < 1.5 or abs(ratio - round(ratio)) > 1e-9:
        return frame_period, offset
    # Frames at offset + j * frame_period; the reader at k * reader_period uses the latest frame
    # with time < k * reader_period, i.e. (k * reader_period - frame_period) + offset.
    return reader_period, (reader_period - frame_period + offset) % reader_period


def build_station(scenario: Scenario, cameras=True, meshcat=None, check_visibility=True, reader_period=None):
    """Build the station diagram for ``scenario``.

    Parameters
    ----------
    scenario : Scenario
    cameras : bool
        Add the two cameras: RgbdSensors rendering on demand at their frame rates, or with
        ``scenario.image.features == "projected"`` a :class:`ProjectedFeatureCapture` each (no
        rendering, no render SceneGraph).
    meshcat : pydrake.geometry.Meshcat, optional
        If given, a MeshcatVisualizer (illustration role, 30 Hz) is added; its handle is
        stored as ``station.visualizer``.
    check_visibility : bool
        Raise ScenarioError naming the camera if a camera sees none of the workspace.
    reader_period : float, optional
        Period of the only consumer of the images (a controller): render only the frames it
        uses (:func:`used_frame_schedule`). Default: every frame at the camera's rate.

    Returns
    -------
    Station
    """
    s = scenario
    builder = DiagramBuilder()
    # Point contact, "lagged" SAP approximation (DESIGN.md section 5). The near-rigid
    # regularization is off: our contacts (1e5-1e6 N/m) and joint PDs are stiff but well resolved
    # at 1 ms, and the regularized solve costs about 1.5x with the pen held.
    config = MultibodyPlantConfig(time_step=s.time_step, contact_model="point",
                                  discrete_contact_approximation="lagged", sap_near_rigid_threshold=0.0,
                                  use_sampled_output_ports=False)
    plant, scene_graph = AddMultibodyPlant(config, builder)
    parser = Parser(plant)

    def add(rel, field):
        path = check_model_path(rel, f"scenario.{field}")
        try:
            return parser.AddModels(str(path))[0]
        except RuntimeError as error:
            raise ScenarioError(f"scenario.{field}: {path}: Drake cannot parse the model "
                                f"({one_line(error)[:300]})") from None

    if s.robot.link_length_error_m or s.robot.joint_offset_error_deg:
        # The plant's kinematics differ from the controller's nominal model (vfdrake/arm_model.py).
        from .arm_model import arm_model_with_error
        path = check_model_path(s.robot.model, "scenario.robot.model")
        arm = parser.AddModelsFromString(arm_model_with_error(path, s.robot.link_length_error_m,
                                                              s.robot.joint_offset_error_deg), "urdf")[0]
    else:
        arm = add(s.robot.model, "robot.model")
    gripper = add(s.robot.gripper_model, "robot.gripper_model")
    pen = add(s.pen.model, "pen.model")
    table = add(s.table.model, "table.model")
    board = add(s.whiteboard.model, "whiteboard.model")
    plant.WeldFrames(plant.world_frame(), plant.GetFrameByName("base_link", arm))
    flange = plant.GetFrameByName("flange", arm)
    plant.AddJoint(WeldJoint("ft_sensor_weld", flange, plant.GetFrameByName("gripper_base", gripper),
                             RigidTransform()))
    X_WTable = RigidTransform([s.table.center_xy[0], s.table.center_xy[1], s.table.height])
    plant.WeldFrames(plant.world_frame(), plant.GetFrameByName("table_top", table), X_WTable)
    wb = s.whiteboard
    X_WBoard = plane_pose(wb.p1, wb.p2, wb.p4, wb.center_xy, wb.yaw_deg)
    board_body = plant.GetBodyByName("board_surface", board)
    _mount_board(plant, board, wb, X_WBoard)
    for j, dot in enumerate(wb.dots):
        X = np.eye(4)
        X[:3, 3] = [dot.x, dot.y, 0.0002]
        _add_dot(plant, board_body, f"board_dot_{j}", X, wb.dot_radius)
    if s.calibration_target.mounted:
        target = add(s.calibration_target.model, "calibration_target.model")
        ct = s.calibration_target
        X_GT = RigidTransform(RollPitchYaw(np.radians(ct.rpy_deg_GT)), ct.xyz_GT)
        plant.WeldFrames(plant.GetFrameByName("tool_center", gripper), plant.GetFrameByName("target", target), X_GT)
    plant.AddForceElement(PrismaticSpring(plant.GetJointByName("pen_tip_slide", pen), 0.0,
                                          s.pen.tip_stiffness_N_per_m))
    kp = s.robot.joint_pd_stiffness
    for name in ARM_JOINTS:
        plant.GetJointActuatorByName(name, arm).set_controller_gains(
            PdControllerGains(p=kp, d=2.0 * math.sqrt(kp * 20.0)))
    for name in ("left_finger_slide", "right_finger_slide"):
        plant.GetJointActuatorByName(name, gripper).set_controller_gains(
            PdControllerGains(p=s.robot.gripper_pd_stiffness, d=s.robot.gripper_pd_damping))
    # The board's normal joint: held at 0 by a very stiff PD (1e7 N/m: the board is rigid), or
    # moved by the board-shift fault.
    plant.GetJointActuatorByName("board_shift", board).set_controller_gains(PdControllerGains(p=1e7, d=2e4))
    _set_joint_viscous_friction(plant, s, arm)
    plant.Finalize()
    kinematics = tool_kinematics()
    X_FG = kinematics.X_FT
    q0 = np.radians(s.robot.q_initial_deg)
    _set_initial_state(plant, s, arm, gripper, pen, kinematics, q0)

    # --- joint servo: reference delay and hold, cascaded servo with limits; joint friction (C++,
    # plant rate; the numbers and their sources: the comment block above _limited_servo_system) ---
    servo, command_mux = _add_joint_servo(builder, s, plant, arm, q0)
    builder.ExportInput(command_mux.get_input_port(0), "joint_position_command")
    builder.ExportInput(command_mux.get_input_port(1), "joint_velocity_command")
    _add_joint_coulomb_friction(builder, plant, s, arm)

    # --- gripper: 0 = open, 1 = closed (target slightly past the centre: the jaws squeeze) ---
    open_q, closed_q = 0.045, -0.005
    gripper_map = builder.AddSystem(AffineSystem(
        A=np.zeros((0, 0)), B=np.zeros((0, 1)), f0=np.zeros(0), C=np.zeros((4, 0)),
        D=np.array([[closed_q - open_q], [closed_q - open_q], [0.0], [0.0]]),
        y0=np.array([open_q, open_q, 0.0, 0.0])))
    gripper_map.set_name("gripper_command_map")
    builder.Connect(gripper_map.get_output_port(), plant.get_desired_state_input_port(gripper))
    builder.ExportInput(gripper_map.get_input_port(), "gripper_command")

    # --- the board's position (a fault source; C++, constant unless a shift is scheduled) ---
    from pydrake.systems.primitives import TrajectorySource
    from pydrake.trajectories import PiecewisePolynomial
    shift, t_shift = s.faults.board_shift_m, s.faults.board_shift_time_s
    if shift != 0.0 and t_shift >= 0.0:
        board_traj = PiecewisePolynomial.FirstOrderHold([0.0, t_shift, t_shift + 0.05, t_shift + 1e4],
                                                        [[0.0, 0.0, shift, shift], [0.0, 0.0, 0.0, 0.0]])
    else:
        board_traj = PiecewisePolynomial(np.zeros((2, 1)))
    board_source = builder.AddSystem(TrajectorySource(board_traj))
    board_source.set_name("board_position (fault injection)")
    builder.Connect(board_source.get_output_port(), plant.get_desired_state_input_port(board))

    # --- measured joints ---
    demux = builder.AddSystem(Demultiplexer([6, 6]))
    demux.set_name("arm_state_demux")
    builder.Connect(plant.get_state_output_port(arm), demux.get_input_port())
    builder.ExportOutput(demux.get_output_port(0), "joint_position_measured")
    builder.ExportOutput(demux.get_output_port(1), "joint_velocity_measured")
    width = builder.AddSystem(MatrixGain(np.array([[1.0, 1.0, 0.0, 0.0]])))
    width.set_name("gripper_width")
    builder.Connect(plant.get_state_output_port(gripper), width.get_input_port())
    builder.ExportOutput(width.get_output_port(), "gripper_width_measured")

    # --- F/T sensor on the weld ---
    fs = s.force_sensor
    weld = plant.GetJointByName("ft_sensor_weld")
    ft_period, ft_offset, raw_dt = fs.sample_period_s, 0.0, 1.0 / fs.raw_rate_hz
    if fs.synchronized and reader_period is not None:
        # Read at the controller's samples (one plant step before each): the sensor's period is
        # the controller's, with a whole number of raw samples in it (the raw rate rounded).
        ft_period, ft_offset = float(reader_period), float(reader_period) - s.time_step
        raw_dt = ft_period / max(1, round(ft_period * fs.raw_rate_hz))
    model = ForceTorqueSensorModel(
        dt=raw_dt, sample_period=ft_period, cutoff_hz=fs.lowpass_cutoff_hz,
        noise_std=[fs.noise_std_N] * 3 + [fs.noise_std_Nm] * 3, bias=fs.bias,
        drift_per_s=[fs.bias_drift_N_per_s] * 3 + [0.0] * 3, seed=s.seed, average=fs.average_samples,
        **_ft_fault_arguments(s.faults))
    ft = builder.AddSystem(ForceTorqueSensor(plant.get_reaction_forces_output_port().Allocate(),
                                             weld.index(), model, tare_time=fs.tare_time_s, offset=ft_offset))
    ft.set_name("ft_sensor")
    builder.Connect(plant.get_reaction_forces_output_port(), ft.get_input_port(0))
    builder.ExportInput(ft.get_input_port(1), "ft_tare_request")
    builder.ExportOutput(ft.get_output_port(0), "ft_wrench")
    builder.ExportOutput(ft.GetOutputPort("true_wrench"), "truth_ft_wrench")

    f = s.faults
    if f.pen_slip_force_N != 0.0:
        slip = builder.AddSystem(PenSlipForce(plant, plant.GetBodyByName("pen_body", pen), f.pen_slip_force_N,
                                              f.pen_slip_time_s, f.pen_slip_duration_s))
        slip.set_name("pen_slip_force (fault injection)")
        builder.Connect(plant.get_body_poses_output_port(), slip.get_input_port(0))
        builder.Connect(slip.get_output_port(0), plant.get_applied_spatial_force_input_port())

    tip = TipContactForce(plant.get_contact_results_output_port().Allocate(),
                          plant.GetBodyByName("pen_tip", pen).index())
    tip = builder.AddSystem(tip)
    tip.set_name("truth_tip_contact")
    builder.Connect(plant.get_contact_results_output_port(), tip.get_input_port(0))
    builder.ExportOutput(tip.get_output_port(0), "truth_tip_contact_force_W")
    builder.ExportOutput(plant.get_state_output_port(), "truth_plant_state")
    builder.ExportOutput(plant.get_body_poses_output_port(), "truth_body_poses")
    builder.ExportOutput(plant.get_contact_results_output_port(), "truth_contact_results")

    # --- cameras ---
    camera_poses, camera_K, captures = [], [], []
    render_scene_graph, ink = None, None
    projected = cameras and s.image.features == "projected"
    known = known_feature_points(plant, scene_graph) if projected else None
    if cameras and not projected:
        # The cameras look into a render-only SceneGraph posed on demand (systems/render_scene.py):
        # a renderer in the plant's SceneGraph would be re-posed at every 1 ms contact query.
        render_scene_graph, _ = add_render_scene_graph(builder, scene_graph, plant.get_geometry_pose_output_port(),
                                                       "vtk", MakeRenderEngineVtk(render_params()))
        if s.image.ink_visible:
            ink = _add_ink(builder, s, plant, pen, tip, render_scene_graph, X_WBoard)
    for i, c in enumerate(s.cameras):
        K, X_WC = camera_intrinsics_and_pose(c)
        u0, v0 = K[0, 2], K[1, 2]
        camera_poses.append(X_WC)
        camera_K.append(K)
        if not cameras:
            continue
        period, offset = 1.0 / c.frame_rate_hz, c.capture_offset_s
        latency = s.faults.camera_delay_s if c.name == s.faults.delayed_camera else 0.0
        if reader_period is not None:
            # Render only the frames the reader uses: those delivered (captured + latency) last
            # before each of its samples.
            period, offset = used_frame_schedule(period, offset + latency, reader_period)
            offset = (offset - latency) % period
        schedule = dict(period=period, offset=offset, seed=s.seed, camera_index=i, faults=_camera_faults(s, i),
                        latency=latency, capture_jitter_s=c.capture_jitter_s, jitter_resolution_s=s.time_step,
                        frame_period=1.0 / c.frame_rate_hz, frame_offset=c.capture_offset_s,
                        reader_period=reader_period)
        if projected:
            # No rendering: the known dots projected through the camera's true model (the
            # sensor's simulation), measured with the extraction's centroid noise.
            capture = builder.AddSystem(ProjectedFeatureCapture(
                plant.get_body_poses_output_port().Allocate(), known.body_indices, known.p_BF, known.n_BF,
                known.radius_m, K=K, X_WC=X_WC, distortion=c.distortion, image_size=(c.width, c.height),
                centroid_sigma_px=s.image.projected_centroid_sigma_px,
                edge_margin_px=s.image.projected_edge_margin_px,
                max_view_angle_deg=s.image.projected_max_view_angle_deg, occluders=known.occluders, **schedule))
            capture.set_name(f"{c.name}_projected_features")
            builder.Connect(plant.get_body_poses_output_port(), capture.GetInputPort("body_poses"))
            builder.ExportOutput(capture.GetOutputPort("features"), f"camera{i + 1}_features")
            builder.ExportOutput(capture.GetOutputPort("capture_time"), f"camera{i + 1}_capture_time")
            captures.append(capture)
            continue
        # With a lens, render a margin around the image so that the distortion's remap samples
        # real scene at the edges (vfdrake/vision/lens.py).
        mx, my = render_margin_px(K, c.distortion, (c.width, c.height)) if c.distortion else (0, 0)
        info = CameraInfo(c.width + 2 * mx, c.height + 2 * my, c.fx, c.fy, u0 + 0.5 + mx, v0 + 0.5 + my)
        core = RenderCameraCore("vtk", info, ClippingRange(0.05, 10.0), RigidTransform())
        color_camera = ColorRenderCamera(core, False)
        sensor = builder.AddSystem(RgbdSensor(
            render_scene_graph.world_frame_id(), RigidTransform(X_WC), color_camera,
            DepthRenderCamera(core, DepthRange(0.06, 10.0))))
        sensor.set_name(f"{c.name}_sensor")
        builder.Connect(render_scene_graph.get_query_output_port(), sensor.query_object_input_port())
        capture = builder.AddSystem(CameraCapture(
            c.width, c.height, noise_sigma=s.image.noise_sigma_gray, blur_sigma=s.image.blur_sigma_px,
            K=K, distortion=c.distortion, full_well_electrons=s.image.full_well_electrons,
            read_noise_gray=s.image.read_noise_gray, render_margin_px=(mx, my),
            # Windowed rendering: the capture renders the requested windows itself, with the
            # sensor's camera and pose (the RgbdSensor keeps the full frames and the truth port).
            render_camera=(color_camera, render_scene_graph.world_frame_id(), RigidTransform(X_WC))
            if s.image.windowed_rendering else None, **schedule))
        capture.set_name(f"{c.name}_capture")
        builder.Connect(sensor.color_image_output_port(), capture.get_input_port(0))
        if s.image.windowed_rendering:
            builder.Connect(render_scene_graph.get_query_output_port(), capture.GetInputPort("geometry_query"))
        builder.ExportInput(capture.GetInputPort("render_window"), f"camera{i + 1}_render_window")
        builder.ExportOutput(capture.GetOutputPort("image"), f"camera{i + 1}_image")
        builder.ExportOutput(capture.GetOutputPort("capture_time"), f"camera{i + 1}_capture_time")
        builder.ExportOutput(capture.GetOutputPort("rendered_window"), f"camera{i + 1}_rendered_window")
        builder.ExportOutput(sensor.color_image_output_port(), f"truth_camera{i + 1}_color")
        captures.append(capture)
    if check_visibility:
        _check_cameras_see_workspace(s, camera_poses, camera_K)

    visualizer = None
    if meshcat is not None:
        from pydrake.geometry import MeshcatVisualizer, MeshcatVisualizerParams
        params = MeshcatVisualizerParams(publish_period=1.0 / 30.0, role=Role.kIllustration)
        visualizer = MeshcatVisualizer.AddToBuilder(builder, scene_graph, meshcat, params)

    diagram = builder.Build()
    diagram.set_name("vfdrake_station")
    station = Station(diagram=diagram, plant=plant, scene_graph=scene_graph, scenario=s, arm=arm,
                      gripper=gripper, pen=pen, kinematics=kinematics, X_FG=X_FG,
                      X_WBoard=X_WBoard, camera_poses=camera_poses, camera_K=camera_K, servo=servo,
                      ft_sensor=ft, captures=captures, names=[c.name for c in s.cameras],
                      features=s.image.features if cameras else "none", known_features=known)
    station.visualizer = visualizer
    station.ink = ink
    return station


def _add_ink(builder, s, plant, pen, tip, render_scene_graph, X_WBoard, spacing_m=0.004, length_m=0.005):
    """The ink the cameras see (:mod:`vfdrake.systems.ink`): dashes ``length_m`` long every
    ``spacing_m`` (at 320x240 a pixel spans about 2.4 mm of the board: a continuous line),
    registered in the render SceneGraph, enough for the scenario's dots' path 1.2 times over plus
    10, laid by an :class:`~vfdrake.systems.ink.InkDashes` from the true tip pose and contact
    force. Each registered dash costs the renderer about 0.05 ms per render, laid or not
    (measured: a 40x40 window render 4 ms without dashes, 7-9 ms with 200, 27-33 ms with 480)."""
    from .systems.ink import InkDashes, register_ink_dashes
    dots = np.array([[d.x, d.y] for d in s.whiteboard.dots]).reshape(-1, 2)
    length = float(np.sum(np.linalg.norm(np.diff(dots, axis=0), axis=1))) if len(dots) > 1 else 0.0
    count = int(np.ceil(1.2 * length / spacing_m)) + 10
    source_id, frames = register_ink_dashes(render_scene_graph, count, length_m=length_m)
    ink = builder.AddSystem(InkDashes(frames, plant.get_body_poses_output_port().Allocate(),
                                      plant.GetBodyByName("pen_tip", pen).index(), load_features("pen")["tip_radius"],
                                      X_WBoard, period=1.0 / 30.0, spacing_m=spacing_m))
    ink.set_name("ink_dashes (the world's ink, seen by the cameras)")
    builder.Connect(plant.get_body_poses_output_port(), ink.GetInputPort("body_poses"))
    builder.Connect(tip.get_output_port(0), ink.GetInputPort("tip_force_W"))
    builder.Connect(ink.GetOutputPort("dash_poses"), render_scene_graph.get_source_pose_port(source_id))
    builder.ExportOutput(ink.GetOutputPort("ink_status"), "truth_ink_status")
    return ink


#: The visual geometries that are the cameras' known feature points in projected mode (name
#: prefixes of the models' and the board's dots), with the sign of the outward normal along the
#: geometry's z axis: the pen's tracking marker sits on the pen's bottom face with its disk's axis
#: pointing into the pen. Spheres (the pen tip) have no normal.
KNOWN_FEATURE_PREFIXES = {"gripper_dot_": 1.0, "pen_dot_": 1.0, "pen_tracking_marker": -1.0, "pen_tip_visual": 0.0,
                          "board_dot_": 1.0}


@dc.dataclass
class KnownFeaturePoints:
    """The dots a projected camera images: per point its name, body, centre and outward normal in
    the body frame (m; NaN normal for a sphere) and radius (m). Read from the plant's visual
    geometries (:data:`KNOWN_FEATURE_PREFIXES`), so they are the dots the renderer would draw."""
    names: list
    body_indices: np.ndarray     # (N,) int
    p_BF: np.ndarray             # (N, 3)
    n_BF: np.ndarray             # (N, 3)
    radius_m: np.ndarray         # (N,)
    occluders: object = None     # FeatureOccluders


@dc.dataclass
class FeatureOccluders:
    """The shapes that can hide a known point from a projected camera: the models' other visual
    boxes, cylinders and spheres (``vfdrake.vision.projected_features.Occluders`` once posed)."""
    body_indices: np.ndarray     # (M,) int
    X_BS: np.ndarray             # (M, 4, 4) shape frame in its body
    kind: np.ndarray             # (M,) BOX, CYLINDER or SPHERE
    size: np.ndarray             # (M, 3) half extents / (radius, radius, half length) / (radius, 0, 0), m


def known_feature_points(plant, scene_graph):
    """The :class:`KnownFeaturePoints` of a finalized plant (its visual dots, markers and tip) and
    the :class:`FeatureOccluders` (every other visual box, cylinder and sphere)."""
    from pydrake.geometry import Box, Cylinder as CylinderShape, Sphere
    inspector = scene_graph.model_inspector()
    names, bodies, points, normals, radii = [], [], [], [], []
    occluder_bodies, X_BS, kinds, sizes = [], [], [], []
    for index in range(plant.num_bodies()):
        body = plant.get_body(BodyIndex(index))
        for geometry in plant.GetVisualGeometriesForBody(body):
            name = inspector.GetName(geometry).split("::")[-1]
            sign = next((v for k, v in KNOWN_FEATURE_PREFIXES.items() if name.startswith(k)), None)
            shape = inspector.GetShape(geometry)
            X_BG = inspector.GetPoseInFrame(geometry)
            if sign is None:
                if isinstance(shape, Box):
                    kind, size = BOX, 0.5 * np.array([shape.width(), shape.depth(), shape.height()])
                elif isinstance(shape, CylinderShape):
                    kind, size = CYLINDER, np.array([shape.radius(), shape.radius(), 0.5 * shape.length()])
                elif isinstance(shape, Sphere):
                    kind, size = SPHERE, np.array([shape.radius(), 0.0, 0.0])
                else:
                    continue                     # meshes and other shapes hide nothing (not modelled)
                occluder_bodies.append(int(body.index()))
                X_BS.append(X_BG.GetAsMatrix4())
                kinds.append(kind)
                sizes.append(size)
                continue
            if not isinstance(shape, (CylinderShape, Sphere)):
                continue
            names.append(name)
            bodies.append(int(body.index()))
            points.append(X_BG.translation())
            normals.append(sign * X_BG.rotation().col(2) if isinstance(shape, CylinderShape) and sign
                           else np.full(3, np.nan))
            radii.append(shape.radius())
    if not names:
        raise ScenarioError("projected features: the models have no known dots (visual geometries named "
                            + ", ".join(KNOWN_FEATURE_PREFIXES) + ")")
    occluders = FeatureOccluders(np.array(occluder_bodies, int), np.array(X_BS).reshape(-1, 4, 4),
                                 np.array(kinds, int), np.array(sizes).reshape(-1, 3))
    return KnownFeaturePoints(names, np.array(bodies, int), np.array(points), np.array(normals), np.array(radii),
                              occluders)


def tool_kinematics():
    """The arm's closed-form kinematics with the tool frame G of the default gripper (the tool
    centre between the jaws; ``models/gripper/features.yaml``)."""
    X_FG = np.eye(4)
    X_FG[2, 3] = load_features("gripper")["tool_center_in_sensor_frame"][2]
    return ArmKinematics(X_FT=X_FG)


def _set_initial_state(plant, s, arm, gripper, pen, kinematics, q0):
    """The scenario's initial state as the plant's defaults: the arm at rest at q0, the pen on the
    table at its pose (gripper open) or held in the nominal grasp (``pen.start: gripper``)."""
    features = load_features("pen")
    plant.SetDefaultPositions(arm, q0)
    if s.pen.start == "gripper":
        X_PG = X_PG_grasp()
        if s.pen.grasp_offset_m or s.pen.grasp_offset_deg:
            # Held off the nominal grasp (how a physical grasp leaves it): shifted in the pen's
            # frame and turned about the gripper's axis z_G.
            X_PG = X_PG.copy()
            X_PG[:3, 3] += np.resize(np.asarray(s.pen.grasp_offset_m, float), 3) if s.pen.grasp_offset_m else 0.0
            X_PG[:3, :3] = X_PG[:3, :3] @ RotationMatrix.MakeZRotation(math.radians(s.pen.grasp_offset_deg)).matrix()
        X_WP = kinematics.fk_tool(q0) @ np.linalg.inv(X_PG)
        width = features["size"][1]
        squeeze = 3e-4       # start with the grip force already built up (no initial slip)
        plant.SetDefaultPositions(gripper, [width / 2 - squeeze, width / 2 - squeeze])
    else:
        X_WP = pen_table_pose(s, features)
        plant.SetDefaultPositions(gripper, [0.045, 0.045])
    plant.SetDefaultFloatingBaseBodyPose(plant.GetBodyByName("pen_body", pen), RigidTransform(X_WP))


def _ft_fault_arguments(faults):
    """The F/T fault arguments of :class:`ForceTorqueSensorModel` from ``scenario.faults``."""
    axis = np.asarray(faults.ft_fault_axis_S, dtype=float)
    axis = axis / np.linalg.norm(axis)
    return dict(fault_drift_per_s=np.concatenate([faults.ft_drift_N_per_s * axis, np.zeros(3)]),
                fault_drift_start=faults.ft_drift_start_s, spike_rate_per_s=faults.ft_spike_rate_per_s,
                spike_magnitude=np.concatenate([faults.ft_spike_magnitude_N * axis, np.zeros(3)]),
                spike_duration=faults.ft_spike_duration_s)


def _camera_faults(s, index):
    """The :class:`CameraFaultModel` of camera ``index``, or None without camera faults."""
    f = s.faults
    drop = f.frame_drop_probability[index] if f.frame_drop_probability else 0.0
    blinded = f.blinded_camera == s.cameras[index].name
    model = CameraFaultModel(drop_probability=drop, blind_start=f.blind_start_s if blinded else 0.0,
                             blind_duration=f.blind_duration_s if blinded else 0.0,
                             blind_level=f.blind_gray_level, seed=s.seed, camera_index=index)
    return model if model.active else None


def render_params():
    """Renderer: diffuse lab lighting, a ceiling light plus three horizontal side lights 120
    degrees apart, so that no face of a light object renders nearly as dark as a black dot
    (with the renderer's default headlight alone, faces seen at grazing angles turn black).
    Four lights keep a 320x240 render near 7 ms."""
    lights = [LightParameter(type="directional", frame="world", direction=[0.0, 0.0, -1.0], intensity=0.75)]
    for k in range(3):
        angle = 2.0 * math.pi * k / 3.0 + math.pi / 6.0
        lights.append(LightParameter(type="directional", frame="world",
                                     direction=[math.cos(angle), math.sin(angle), 0.0], intensity=0.6))
    return RenderEngineVtkParams(lights=lights)


def _check_cameras_see_workspace(s, camera_poses, camera_K):
    points = workspace_points(s)
    for c, X_WC, K in zip(s.cameras, camera_poses, camera_K):
        uv = project_points(K, X_WC, points)
        inside = np.isfinite(uv[:, 0]) & (uv[:, 0] >= 0) & (uv[:, 0] <= c.width - 1) & \
            (uv[:, 1] >= 0) & (uv[:, 1] <= c.height - 1)
        if not inside.any():
            raise ScenarioError(f"camera '{c.name}' sees none of the workspace (board, dots, pen): check "
                                f"scenario.cameras[{c.name}].position/look_at (position {c.position}, "
                                f"look_at {c.look_at})")


def add_joint_trajectory_source(builder, station, trajectory, name="joint_trajectory"):
    """Drive the station's joint servo from a joint trajectory (positions and their derivative).

    ``station.diagram`` must already be in ``builder``. Returns the TrajectorySource.
    """
    from pydrake.systems.primitives import TrajectorySource
    source = builder.AddSystem(TrajectorySource(trajectory, output_derivative_order=1))
    source.set_name(name)
    split = builder.AddSystem(Demultiplexer([6, 6]))
    split.set_name(f"{name}_split")
    builder.Connect(source.get_output_port(), split.get_input_port())
    builder.Connect(split.get_output_port(0), station.diagram.GetInputPort("joint_position_command"))
    builder.Connect(split.get_output_port(1), station.diagram.GetInputPort("joint_velocity_command"))
    return source


def add_joint_velocity_profile(builder, station, q0, joint, times, velocities):
    """Drive one joint of the station's servo with a piecewise-constant velocity reference.

    ``station.diagram`` must already be in ``builder``. The velocity reference of ``joint`` is
    ``velocities[i]`` from ``times[i]`` (zero-order hold; the last value holds at ``times[-1]``),
    the position reference its integral from ``q0`` (first-order hold), so that the two agree as
    an external controller's would; the other joints hold ``q0``.

    Parameters
    ----------
    q0 : array_like, shape (6,)
        Joint positions the references start from, rad.
    joint : int
        The joint that moves (0-5).
    times : array_like, shape (n,)
        Increasing instants, s.
    velocities : array_like, shape (n,)
        The velocity reference from each instant on, rad/s.

    Returns
    -------
    numpy.ndarray, shape (6, n)
        The position reference at ``times``, rad.
    """
    from pydrake.systems.primitives import TrajectorySource
    from pydrake.trajectories import PiecewisePolynomial
    times = np.asarray(times, float)
    velocities = np.asarray(velocities, float)
    v = np.zeros((6, len(times)))
    v[joint] = velocities
    q = np.tile(np.asarray(q0, float)[:, None], (1, len(times)))
    q[joint] += np.concatenate([[0.0], np.cumsum(velocities[:-1] * np.diff(times))])
    qs = builder.AddSystem(TrajectorySource(PiecewisePolynomial.FirstOrderHold(times, q)))
    vs = builder.AddSystem(TrajectorySource(PiecewisePolynomial.ZeroOrderHold(times, v)))
    builder.Connect(qs.get_output_port(), station.diagram.GetInputPort("joint_position_command"))
    builder.Connect(vs.get_output_port(), station.diagram.GetInputPort("joint_velocity_command"))
    return q


def start_simulation(diagram, station, gripper_command=0.0):
    """Simulator of ``diagram`` (containing ``station``) in the scenario's initial state, with the
    gripper command fixed; returns (simulator, root context, station context)."""
    from pydrake.systems.analysis import Simulator
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    station_context = station.diagram.GetMyMutableContextFromRoot(context)
    station.diagram.GetInputPort("gripper_command").FixValue(station_context, [gripper_command])
    return simulator, context, station_context


def identify_servo_time_constant(scenario, joint=0, step_rad_per_s=0.2, steps=4, step_window_s=0.5):
    """Identify T_rob and the dead time from velocity steps on one joint (thesis 2.45), plant + servo alone.

    The thesis: "T_rob can be estimated from a simple step response experiment". The joint's
    velocity reference steps ``steps`` times, alternately up to ``step_rad_per_s`` and back to 0,
    ``step_window_s`` apart, with the consistent position reference (its integral, as the
    screw-to-trajectory block sends). The step instants are spread over one servo sample period
    (``robot.servo_sample_period_s``, in ``steps`` equal parts) so that, as in repeated
    experiments on a robot whose sampling phase is unknown, the hold adds half its period on
    average. The measured joint velocity (1 kHz) is fitted by least squares with the
    superposition of first-order responses with a dead time,
    ``v(t) = sum_k dv_k (1 - exp(-(t - t_k - t_d) / T))`` for ``t > t_k + t_d``.

    Parameters
    ----------
    scenario : Scenario
    joint : int
        Joint index 0-5.
    step_rad_per_s : float
        Velocity step, rad/s (small: no limit binds).
    steps : int
        Number of steps (>= 1).
    step_window_s : float
        Time between steps, s (several T_rob).

    Returns
    -------
    dict
        ``servo_time_constant_s`` (T, s), ``servo_dead_time_s`` (t_d, s: the reference delay,
        on average half the hold period and the plant's one-step pipeline of ~1 ms),
        ``fit_rms_rad_per_s``, ``steps``, ``wall_seconds``, ``realtime_factor`` (plant + servo
        alone).
    """
    import time
    from scipy.optimize import least_squares
    from pydrake.systems.analysis import Simulator
    from pydrake.systems.primitives import LogVectorOutput

    s = scenario
    steps = int(steps)
    if steps < 1:
        raise ValueError(f"steps must be >= 1, got {steps}")
    station = build_station(s, cameras=False, check_visibility=False)
    builder = DiagramBuilder()
    builder.AddSystem(station.diagram)
    q0 = np.radians(s.robot.q_initial_deg)
    # Step instants spread over one hold period, on the plant's steps (1e-7 s before one, so that
    # the servo's update at that step sees the new references).
    phase = s.robot.servo_sample_period_s / steps
    dt = s.time_step
    t_steps = np.round((0.1 + np.arange(steps) * (step_window_s + phase)) / dt) * dt - 1e-7
    dv = step_rad_per_s * np.where(np.arange(steps) % 2 == 0, 1.0, -1.0)
    duration = float(t_steps[-1] + step_window_s)
    times = np.concatenate([[0.0], t_steps, [duration]])
    velocity = np.concatenate([[0.0], np.cumsum(dv), [np.sum(dv)]])
    add_joint_velocity_profile(builder, station, q0, joint, times, velocity)
    logger = LogVectorOutput(station.diagram.GetOutputPort("joint_velocity_measured"), builder, s.time_step)
    diagram = builder.Build()
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    station.diagram.GetInputPort("gripper_command").FixValue(
        station.diagram.GetMyMutableContextFromRoot(context), [0.0])
    simulator.Initialize()
    start = time.perf_counter()
    simulator.AdvanceTo(duration)
    wall = time.perf_counter() - start
    log = logger.FindLog(context)
    t = log.sample_times()
    w = log.data()[joint]
    mask = t >= t_steps[0]
    t_fit, w_fit = t[mask], w[mask]

    def model(T, dead_time):
        tau = np.maximum(t_fit[:, None] - t_steps[None, :] - dead_time, 0.0)
        return ((1.0 - np.exp(-tau / T)) * dv[None, :]).sum(axis=1)

    def residual(x):
        return model(*x) - w_fit

    # Initial guess from the first step's data: dead time where 5 % of the step is reached,
    # T from the 63 % point.
    first = t_fit < t_steps[0] + step_window_s
    rise = (t_fit[first] - t_steps[0])[w_fit[first] / step_rad_per_s > 0.05]
    t_5 = float(rise[0]) if rise.size else 0.0
    rise = (t_fit[first] - t_steps[0])[w_fit[first] / step_rad_per_s > 0.632]
    t_63 = float(rise[0]) if rise.size else t_5 + 0.1
    dead_guess = max(t_5 - 0.05 * max(t_63 - t_5, 1e-3), 0.0)
    guess = [min(max(t_63 - dead_guess, 2e-3), 0.9), min(dead_guess, 0.29)]
    fit = least_squares(residual, guess, bounds=([1e-3, 0.0], [1.0, 0.3]))
    return {"servo_time_constant_s": float(fit.x[0]), "servo_dead_time_s": float(fit.x[1]),
            "fit_rms_rad_per_s": float(np.sqrt(np.mean(fit.fun ** 2))), "steps": steps, "wall_seconds": wall,
            "realtime_factor": duration / wall}
