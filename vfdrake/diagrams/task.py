"""The whole task of the thesis (chapter 3) as one Drake Diagram: grasp the pen, draw the lines.

    station -> [grasp: PenDetector, GraspReference, gripper-dot FeatureTracker, 4-DOF IBVS,
    GraspSupervisor] -> [draw: BoardDotDetector, DrawingPlanner, StaticDotMasks, pen-marker
    FeatureTracker, 3-DOF / plane IBVS, ForcePipeline, ForceLaw, PlaneEstimator,
    DrawSupervisor] -> PortSwitch (screw, joint waypoint: the active supervisor's) ->
    ScrewToJointTrajectory -> station;  TaskSequencer: the grasp, then the drawing;
    both trackers' window requests and both detectors' full-frame requests ->
    RenderWindowRequests -> the station's cameras (windowed rendering).

Wiring only: :func:`vfdrake.diagrams.grasp.add_grasp_blocks` and
:func:`vfdrake.diagrams.draw.add_draw_blocks` add the two sub-tasks' systems, which are the
same as in the grasp and draw diagrams. From a default context (the scenario's initial state
is the plant's default), ``Simulator(task.diagram).AdvanceTo(T)`` looks, detects the pen,
servoes to it in 4 DOF, closes the gripper, lifts, turns the pen toward the board, detects the
board's dots, plans, tares, approaches, draws every segment at the force reference while the
plane RLS runs, lifts and is done; nothing is written into a context by hand. The calibration
is an offline step before (thesis 3.1): ``vfdrake calibrate`` or ``vfdrake.load_calibration``.
"""
from __future__ import annotations

import dataclasses as dc

from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import LogVectorOutput, PortSwitch

from ..station import build_station
from ..systems.task_sequencer import TASK_PHASES, TaskSequencer
from .common import (add_camera_view_logger, add_truth_pose_logger, export_truth_ports, servo_loggers,
                     wire_render_windows)
from .draw import DrawOptions, add_draw_blocks, draw_loggers, draw_view_vectors
from .grasp import GraspOptions, add_grasp_blocks, add_trajectory_block, grasp_view_vectors

__all__ = ["TaskDiagram", "build_task_diagram", "TASK_PHASES"]


@dc.dataclass
class TaskDiagram:
    """What :func:`build_task_diagram` returns: the Diagram and handles into it."""
    diagram: object
    station: object
    grasp: object          # vfdrake.diagrams.grasp.GraspBlocks
    draw: object           # vfdrake.diagrams.draw.DrawBlocks
    sequencer: object
    trajectory: object
    loggers: dict
    calibration: dict
    period: float
    grasp_options: GraspOptions
    draw_options: DrawOptions
    truth_poses: object
    #: The CameraViewLogger (frames, grasp and drawing state at every camera frame: camera views and video).
    camera_views: object = None

    @property
    def force_law(self):
        return self.draw.force_law

    @property
    def force_pipeline(self):
        return self.draw.pipeline

    @property
    def plane_estimator(self):
        return self.draw.estimator


def build_task_diagram(scenario, calibration, *, grasp_options=None, draw_options=None, force_law=None,
                       plane_estimator=None, meshcat=None):
    """The whole task as one Diagram (see the module docstring).

    Parameters
    ----------
    scenario : vfdrake.scenario.Scenario
        The pen lies on the table (``pen.start: table``); the arm starts at ``robot.q_initial_deg``.
    calibration : dict
        ``K1``, ``K2``, ``X_BC1``, ``X_BC2`` (``vfdrake.load_calibration``), the only knowledge
        of the cameras the controller has.
    grasp_options : vfdrake.diagrams.grasp.GraspOptions, optional
    draw_options : vfdrake.diagrams.draw.DrawOptions, optional
    force_law : pydrake System, optional
        Any system with the ports of :class:`vfdrake.systems.ForceLaw` (see
        :mod:`vfdrake.systems.force_law`); default the law ``scenario.control.force_law``
        selects (:func:`vfdrake.diagrams.draw.default_force_law`: the P law ``ForceLaw`` or
        ``ImpedanceForceLaw``).
    plane_estimator : pydrake System, optional
        Any system with the ports of :class:`vfdrake.systems.PlaneEstimator`.
    meshcat : pydrake.geometry.Meshcat, optional
        For a replay.

    Returns
    -------
    TaskDiagram
        Exported outputs of ``.diagram``: ``task_phase`` (1: index into
        :data:`vfdrake.TASK_PHASES`), ``contact_force_measured`` (1, N: what the force law
        uses), ``plane_estimate`` (3: p1, p2, p4), ``image_error_px`` (1: RMS image error of the
        active servo's rows), ``gripper_command`` (1) and the station's ``truth_*`` ports
        (ground truth, evaluation only; e.g. ``truth_tip_contact_force_W``).
    """
    grasp_options = grasp_options or GraspOptions()
    draw_options = draw_options or DrawOptions()
    h = 1.0 / scenario.control.rate_hz
    station = build_station(scenario, meshcat=meshcat, reader_period=h)
    builder = DiagramBuilder()
    builder.AddSystem(station.diagram)
    sd = station.diagram
    C = builder.Connect
    trajectory = add_trajectory_block(builder, station, h)
    grasp = add_grasp_blocks(builder, station, calibration, trajectory, grasp_options, h)
    draw = add_draw_blocks(builder, station, calibration, trajectory, draw_options, h, force_law, plane_estimator)
    wire_render_windows(builder, station, [grasp.tracker, draw.tracker], [grasp.detector, draw.detector])
    sequencer = builder.AddSystem(TaskSequencer())
    sequencer.set_name("task_sequencer")
    C(grasp.supervisor.GetOutputPort("phase"), sequencer.GetInputPort("grasp_phase"))
    C(draw.supervisor.GetOutputPort("phase"), sequencer.GetInputPort("draw_phase"))
    C(sequencer.GetOutputPort("draw_start"), draw.supervisor.GetInputPort("start"))
    # The active supervisor drives the arm: the switches' input 1 is the grasp's, 2 the drawing's.
    switches = {}
    for name, size, sources in (
            ("velocity_screw", 6, (grasp.supervisor.GetOutputPort("velocity_screw"),
                                   draw.force_law.GetOutputPort("velocity_screw"))),
            ("joint_waypoint", 7, (grasp.supervisor.GetOutputPort("joint_waypoint"),
                                   draw.supervisor.GetOutputPort("joint_waypoint"))),
            ("image_error_px", 1, (grasp.ibvs.GetOutputPort("image_error_px"),
                                   draw.ibvs.GetOutputPort("image_error_px")))):
        switch = builder.AddSystem(PortSwitch(size))
        switch.set_name(f"{name}_switch")
        for index, (label, source) in enumerate(zip(("grasp", "draw"), sources), start=1):
            port = switch.DeclareInputPort(label)
            assert int(port.get_index()) == index, "PortSwitch: the selector is input 0, then the declared ones"
            C(source, port)
        C(sequencer.GetOutputPort("active_supervisor"), switch.get_port_selector_input_port())
        switches[name] = switch
    C(switches["velocity_screw"].get_output_port(), trajectory.GetInputPort("velocity_screw"))
    C(switches["joint_waypoint"].get_output_port(), trajectory.GetInputPort("joint_waypoint"))
    C(grasp.supervisor.GetOutputPort("gripper_command"), sd.GetInputPort("gripper_command"))
    builder.ExportOutput(sequencer.GetOutputPort("task_phase"), "task_phase")
    builder.ExportOutput(draw.pipeline.GetOutputPort("contact_force"), "contact_force_measured")
    builder.ExportOutput(draw.estimator.GetOutputPort("plane_estimate"), "plane_estimate")
    builder.ExportOutput(switches["image_error_px"].get_output_port(), "image_error_px")
    builder.ExportOutput(grasp.supervisor.GetOutputPort("gripper_command"), "gripper_command")
    export_truth_ports(builder, station)
    truth_poses, truth_log = add_truth_pose_logger(builder, station, min(h, 1 / 60))
    loggers = {f"grasp_{k}": v for k, v in servo_loggers(builder, station, grasp.tracker, grasp.supervisor,
                                                           trajectory, h).items()}
    loggers["grasp_q_command"] = LogVectorOutput(trajectory.GetOutputPort("joint_position_command"), builder, h)
    loggers.update(draw_loggers(builder, station, draw, trajectory, h))
    loggers["task_phase"] = LogVectorOutput(sequencer.GetOutputPort("task_phase"), builder, h)
    loggers["truth_poses"] = truth_log
    views = add_camera_view_logger(builder, station, {**grasp_view_vectors(grasp, "grasp_"), **draw_view_vectors(draw),
                                                      "task_phase": sequencer.GetOutputPort("task_phase")},
                                   reader_period=h)
    diagram = builder.Build()
    diagram.set_name("vfdrake_task")
    return TaskDiagram(diagram, station, grasp, draw, sequencer, trajectory, loggers, calibration, h, grasp_options,
                       draw_options, truth_poses, views)
