"""The grasp diagram (thesis 2.3, 3.2): look, detect the pen, specify y_r, 4-DOF IBVS, close, lift.

    station cameras (rendered images, or projected dots: ``image.features``) -> PenDetector (full frame, on request) -> GraspReference (y_r, eqs.
    2.32-2.33) -> GraspSupervisor;  cameras -> FeatureTracker (15x15 windows + Kalman) ->
    IbvsControllerSystem (4-DOF stereo Jacobian, eqs. 2.18-2.25) -> GraspSupervisor ->
    ScrewToJointTrajectory (2.26-2.31) -> station joint servo -> plant

Wiring only. The controller sees only the calibration (K1, K2, X_BC1, X_BC2), the joint
measurements and the images; ground truth goes only to the evaluation loggers and the exported
``truth_*`` ports. ``Simulator(grasp.diagram).AdvanceTo(T)`` runs the whole grasp from a
default context.
"""
from __future__ import annotations

import dataclasses as dc

import numpy as np
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import LogVectorOutput

from ..geometry import transform_points
from ..station import build_station
from ..systems.detectors import PenDetector
from ..systems.feature_tracker import FeatureTracker
from ..systems.grasp_reference import GraspReference
from ..systems.grasp_supervisor import CLEAR_VIEW_MOVES, GRASP_PHASES, GraspSupervisor
from ..systems.ibvs import IbvsControllerSystem, ScrewToJointTrajectory
from ..tool_geometry import X_PG_grasp, gripper_dots_G, pen_dots_P
from .common import (add_camera_view_logger, add_truth_pose_logger, camera_port, detector_measurement,
                     export_truth_ports, servo_loggers,
                     tracker_measurement, wire_render_windows, wire_servo)

__all__ = ["GraspOptions", "GraspBlocks", "GraspDiagram", "build_grasp_diagram", "add_grasp_blocks",
           "add_trajectory_block", "grasp_model_points", "PREGRASP_HEIGHT", "GRASP_PHASES"]

#: Height of the pre-grasp pose above the grasp pose, m (along -z_G, i.e. up).
PREGRASP_HEIGHT = 0.06
#: Joint speed limits of the trajectory block, rad/s.
MAX_JOINT_SPEED = np.radians([100, 100, 100, 250, 250, 300])


@dc.dataclass
class GraspOptions:
    """Controller settings of the grasp (defaults: the thesis's method, 3.2)."""
    gain: float = 1.5                    # K_v, 1/s
    max_speed: float = 0.08              # m/s
    max_angular_speed: float = 0.4       # rad/s
    detection_threshold: float = 100.0   # I_t of the full-frame detection, gray levels
    refine_camera_above_px: object = 1.0  # re-estimate a camera from the gripper dots above this RMS (None: never)
    clear_view_moves: tuple = CLEAR_VIEW_MOVES
    #: Undistort the images' features with the calibration's lens model (``dist1``, ``dist2``);
    #: False ignores it (the ablation that shows the undistortion matters).
    undistort: bool = True
    #: An injected end-point specification error, px on every y_r point (0: none); the report's
    #: measure of the thesis's own grasp-error cause (its ~1.7-2 px, sec. 3.2).
    specification_error_px: float = 0.0
    #: Seed of that error's directions (one per point and camera).
    specification_error_seed: int = 0


@dc.dataclass
class GraspBlocks:
    """The grasp's systems inside a diagram."""
    detector: object
    reference: object
    tracker: object
    ibvs: object
    supervisor: object


@dc.dataclass
class GraspDiagram:
    """What :func:`build_grasp_diagram` returns: the Diagram and handles into it."""
    diagram: object
    station: object
    blocks: GraspBlocks
    trajectory: object
    loggers: dict
    calibration: dict
    period: float
    options: GraspOptions
    truth_poses: object
    #: The CameraViewLogger (every camera frame and the tracking state, for the camera views and video).
    camera_views: object = None

    @property
    def tracker(self):
        return self.blocks.tracker

    @property
    def ibvs(self):
        return self.blocks.ibvs

    @property
    def supervisor(self):
        return self.blocks.supervisor

    @property
    def detector(self):
        return self.blocks.detector


def grasp_model_points():
    """The pen's top-face pattern (N, 2) in its plane O, and the gripper dots of the aligned grasp
    and of the pre-grasp pose in O ((8, 3): grasp first), m (thesis 2.32: T_g^o)."""
    pen_top = pen_dots_P()
    X_OP = np.eye(4)
    X_OP[2, 3] = -pen_top[0, 2]             # O: the pen's top face (the z = 0 plane of the homography)
    X_PG = X_PG_grasp()
    X_PG_pre = X_PG.copy()
    X_PG_pre[:3, 3] += PREGRASP_HEIGHT * np.array([0.0, 0.0, 1.0])
    gripper_O = np.vstack([transform_points(X_OP @ X_PG, gripper_dots_G()),
                           transform_points(X_OP @ X_PG_pre, gripper_dots_G())])
    return pen_top[:, :2], gripper_O


def add_trajectory_block(builder, station, period):
    """The screw-to-joint-trajectory block wired to the station's joint servo."""
    sd = station.diagram
    q0 = np.radians(station.scenario.robot.q_initial_deg)
    trajectory = builder.AddSystem(ScrewToJointTrajectory(station.kinematics, period, q0,
                                                          max_joint_speed=MAX_JOINT_SPEED))
    trajectory.set_name("screw_to_joint_trajectory")
    builder.Connect(sd.GetOutputPort("joint_position_measured"), trajectory.GetInputPort("joint_position_measured"))
    builder.Connect(trajectory.GetOutputPort("joint_position_command"), sd.GetInputPort("joint_position_command"))
    builder.Connect(trajectory.GetOutputPort("joint_velocity_command"), sd.GetInputPort("joint_velocity_command"))
    return trajectory


def add_grasp_blocks(builder, station, calibration, trajectory, options, period):
    """Add the grasp's systems and wire them to the station, to each other and to the
    trajectory block's ``commanded_screw``. Left for the caller: the supervisor's ``start``,
    ``velocity_screw``, ``joint_waypoint`` and ``gripper_command``."""
    sd = station.diagram
    cam = station.scenario.cameras[0]
    size = (cam.width, cam.height)
    model_xy, gripper_O = grasp_model_points()
    detector = builder.AddSystem(PenDetector(
        calibration, station.kinematics, gripper_dots_G(), model_xy, period, size,
        threshold=options.detection_threshold,
        dist=[calibration.get(f"dist{k}", np.zeros(5)) for k in (1, 2)] if options.undistort else None,
        **detector_measurement(station)))
    detector.set_name("pen_detector")
    reference = builder.AddSystem(GraspReference(
        model_xy, gripper_O, num_cameras=2, K=[calibration["K1"], calibration["K2"]], method="stereo",
        X_BC=[calibration["X_BC1"], calibration["X_BC2"]], normal_prior_W=[0.0, 0.0, 1.0],
        kinematics=station.kinematics, robot_points_G=gripper_dots_G(),
        refine_camera_above_px=options.refine_camera_above_px,
        specification_error_px=options.specification_error_px,
        specification_error_seed=options.specification_error_seed))
    reference.set_name("grasp_reference")
    n = len(gripper_dots_G())
    from ..vision.kalman import KalmanParameters
    tracker = builder.AddSystem(FeatureTracker(
        n, period, image_size=size, image_type="grey", K=[calibration["K1"], calibration["K2"]],
        kalman=KalmanParameters(period=period, robot_time_constant=station.scenario.control.T_rob_s),
        dist=[calibration.get(f"dist{k}", np.zeros(5)) for k in (1, 2)] if options.undistort else None,
        compensate_capture_time=station.scenario.control.timestamp_compensation, **tracker_measurement(station)))
    tracker.set_name("gripper_dot_tracker")
    ibvs = builder.AddSystem(IbvsControllerSystem(calibration, station.kinematics, gripper_dots_G(), gain=options.gain,
                                                  max_translational_speed=options.max_speed,
                                                  max_angular_speed=options.max_angular_speed))
    ibvs.set_name("grasp_ibvs")
    supervisor = builder.AddSystem(GraspSupervisor(period, n, kinematics=station.kinematics,
                                                   clear_view_moves=options.clear_view_moves))
    supervisor.set_name("grasp_supervisor")
    C = builder.Connect
    for i in (1, 2):
        C(sd.GetOutputPort(camera_port(station, i)), detector.GetInputPort(camera_port(station, i)))
        C(sd.GetOutputPort(camera_port(station, i)), tracker.GetInputPort(camera_port(station, i)))
    C(sd.GetOutputPort("joint_position_measured"), detector.GetInputPort("joint_position_measured"))
    C(supervisor.GetOutputPort("detect_request"), detector.GetInputPort("detect_request"))
    C(detector.GetOutputPort("pen_features"), reference.GetInputPort("object_feature_positions"))
    C(detector.GetOutputPort("pen_features_valid"), reference.GetInputPort("object_feature_valid"))
    C(detector.GetOutputPort("gripper_features"), reference.GetInputPort("robot_feature_positions"))
    C(detector.GetOutputPort("detection_joint_position"), reference.GetInputPort("joint_position_measured"))
    C(detector.GetOutputPort("detection_status"), supervisor.GetInputPort("detection_status"))
    C(reference.GetOutputPort("grasp_reference"), supervisor.GetInputPort("grasp_reference"))
    C(reference.GetOutputPort("grasp_reference_valid"), supervisor.GetInputPort("grasp_reference_valid"))
    C(detector.GetOutputPort("gripper_track_init"), tracker.GetInputPort("track_initialization"))
    wire_servo(builder, station, tracker, ibvs, supervisor, trajectory)
    C(sd.GetOutputPort("joint_position_measured"), supervisor.GetInputPort("joint_position_measured"))
    C(ibvs.GetOutputPort("velocity_screw"), supervisor.GetInputPort("ibvs_screw"))
    return GraspBlocks(detector, reference, tracker, ibvs, supervisor)


def grasp_view_vectors(blocks, prefix=""):
    """What the camera views draw of the grasp (name -> output port): the tracked gripper dots,
    their validity and references y_r, and the detected pen dots (all ideal px)."""
    return {f"{prefix}features": blocks.tracker.GetOutputPort("feature_positions"),
            f"{prefix}valid": blocks.tracker.GetOutputPort("feature_valid"),
            f"{prefix}reference": blocks.supervisor.GetOutputPort("feature_reference"),
            f"{prefix}pen_features": blocks.detector.GetOutputPort("pen_features")}


def build_grasp_diagram(scenario, calibration, options=None, meshcat=None):
    """The grasp as a Diagram that runs on its own: ``Simulator(grasp.diagram).AdvanceTo(30)``.

    Parameters
    ----------
    scenario : vfdrake.scenario.Scenario
        ``pen.start`` should be "table".
    calibration : dict
        ``K1``, ``K2``, ``X_BC1``, ``X_BC2`` (``vfdrake.load_calibration``).
    options : GraspOptions, optional
    meshcat : pydrake.geometry.Meshcat, optional
        For a replay (the station adds a MeshcatVisualizer).

    Returns
    -------
    GraspDiagram
        Exported outputs: ``grasp_phase`` (1: index into ``GRASP_PHASES``), ``image_error_px``
        (1), ``gripper_command`` (1) and the station's ``truth_*`` ports (evaluation only).
    """
    options = options or GraspOptions()
    h = 1.0 / scenario.control.rate_hz
    station = build_station(scenario, meshcat=meshcat, reader_period=h)
    builder = DiagramBuilder()
    builder.AddSystem(station.diagram)
    sd = station.diagram
    trajectory = add_trajectory_block(builder, station, h)
    blocks = add_grasp_blocks(builder, station, calibration, trajectory, options, h)
    wire_render_windows(builder, station, [blocks.tracker], [blocks.detector])
    supervisor = blocks.supervisor
    builder.Connect(supervisor.GetOutputPort("velocity_screw"), trajectory.GetInputPort("velocity_screw"))
    builder.Connect(supervisor.GetOutputPort("joint_waypoint"), trajectory.GetInputPort("joint_waypoint"))
    builder.Connect(supervisor.GetOutputPort("gripper_command"), sd.GetInputPort("gripper_command"))
    builder.ExportOutput(supervisor.GetOutputPort("phase"), "grasp_phase")
    builder.ExportOutput(blocks.ibvs.GetOutputPort("image_error_px"), "image_error_px")
    builder.ExportOutput(supervisor.GetOutputPort("gripper_command"), "gripper_command")
    export_truth_ports(builder, station)
    truth_poses, truth_log = add_truth_pose_logger(builder, station, h)
    loggers = servo_loggers(builder, station, blocks.tracker, supervisor, trajectory, h)
    loggers["q_command"] = LogVectorOutput(trajectory.GetOutputPort("joint_position_command"), builder, h)
    loggers["truth_poses"] = truth_log
    views = add_camera_view_logger(builder, station, grasp_view_vectors(blocks), reader_period=h)
    diagram = builder.Build()
    diagram.set_name("vfdrake_grasp")
    return GraspDiagram(diagram, station, blocks, trajectory, loggers, calibration, h, options, truth_poses, views)
