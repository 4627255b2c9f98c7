"""The drawing diagram (thesis 2.4, 3.3-3.4): lines between the board dots at 2 N.

    cameras (rendered images, or projected dots: ``image.features``) -> BoardDotDetector (full frame, on request) -> DrawingPlanner (targets, plane
    prior) -> DrawSupervisor;  cameras -> StaticDotMask -> FeatureTracker (pen marker, 15x15
    window + Kalman) -> IbvsControllerSystem (3-DOF / plane-constrained, eqs. 2.21-2.25) ->
    ForceLaw (eqs. 2.47-2.49) -> ScrewToJointTrajectory (2.26-2.31) -> station;
    F/T -> ForcePipeline -> ForceLaw, PlaneEstimator (2.50-2.51), DrawSupervisor (phases, safety).

Wiring only. The board dots come from the images (full-frame detection in both cameras, stereo
matching and triangulation with the calibration), never from the scenario's list; ground truth
is read only by the evaluation loggers. ``Simulator(draw.diagram).AdvanceTo(T)`` runs the whole
drawing from a default context, the pen held in the gripper at the ready pose.
"""
from __future__ import annotations

import dataclasses as dc

import numpy as np
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource, LogVectorOutput

from ..station import build_station, tool_kinematics
from ..systems.detectors import BoardDotDetector, tool_dots_in_tool_frame
from ..systems.draw_supervisor import DRAW_PHASES, DrawSupervisor
from ..systems.drawing_planner import DrawingPlanner
from ..systems.feature_tracker import FeatureTracker
from ..systems.force_law import FORCE_LAW_INPUTS, FORCE_LAW_OUTPUTS, ForceLaw
from ..systems.force_sensing import BoardNormalInSensorFrame, ForcePipeline, ToolWeightCompensation
from ..systems.impedance_force_law import ImpedanceForceLaw
from ..systems.ibvs import IbvsControllerSystem
from ..systems.image_mask import StaticDotMask, StaticFeatureMask
from ..systems.plane_estimator import PlaneEstimator
from ..tool_geometry import (R_WG_drawing, X_PG_grasp, features, gripper_dots_G, marker_in_tool_frame,
                             marker_offset_while_pressing, pen_dots_P, tip_in_tool_frame, tool_pose_for_tip)
from .common import (add_camera_view_logger, add_truth_pose_logger, camera_port, check_block_ports,
                     detector_measurement, export_truth_ports,
                     servo_loggers, tracker_measurement, wire_render_windows, wire_servo)
from .grasp import add_trajectory_block

__all__ = ["DrawOptions", "DrawBlocks", "DrawDiagram", "build_draw_diagram", "add_draw_blocks", "ready_pose",
           "PLANE_ESTIMATOR_INPUTS", "PLANE_ESTIMATOR_OUTPUTS", "DRAW_PHASES"]

#: Ports a plane estimator block has (name, size).
PLANE_ESTIMATOR_INPUTS = (("joint_position_measured", 6), ("contact_force", 1), ("lookahead_velocity", 3),
                          ("estimator_enable", 1), ("feature_valid", 2), ("plane_prior", 13))
PLANE_ESTIMATOR_OUTPUTS = (("plane_estimate", 3), ("plane_covariance", 9))


@dc.dataclass
class DrawOptions:
    """Controller settings of the drawing (defaults: the full method of the thesis)."""
    force_reference_N: float = 2.0
    #: K_F of eq. 2.47, m/(N s), of the default force law; None: the scenario's
    #: ``control.force_gain_m_per_Ns`` (tuned to the lab's F/T noise, see there).
    force_gain: object = None
    vision_gain: float = 1.5             # K_v, 1/s
    draw_speed: float = 0.02             # m/s, IBVS saturation while drawing
    transport_speed: float = 0.08        # m/s, the supervisor's speed limit of the pen's transport
    #: m/s toward the board in the guarded approach; None: the scenario's
    #: ``control.approach_speed_m_per_s``. The contact is declared two samples above a threshold
    #: of 4 noise std (~1 N at the thesis's noise), so the speed sets the first-contact overshoot.
    approach_speed: object = None
    #: Cut-off of the force law's first-order low-pass on the measured force, Hz (must lie below
    #: the controller's Nyquist frequency); None: designed for the rate, a fifth of it (3 Hz at
    #: 15 Hz, 6 Hz at 30 Hz: coefficient exp(-2 pi / 5) = 0.28, the noise's std at the force law
    #: x0.75 for ~6 deg of phase at the 0.31 Hz crossover of K_F 0.005; :mod:`vfdrake.analysis.force_loop`
    #: models it as it is in the diagram).
    force_filter_hz: object = None
    #: Cut-off of the low-pass on the spring's force for the plane's contact rows (F / k_z in eq.
    #: 2.50), Hz: no loop runs through it, so it can be slow (the thesis's F/T noise, 0.3 N at
    #: the read, would add 0.7 mm of noise to each row).
    plane_force_filter_hz: float = 1.0
    feed_forward: bool = True            # eq. 2.48 (the Z part of the constrained screw)
    estimate_plane: bool = True          # RLS (2.50); False: plane taken horizontal
    lookahead_rows: bool = True          # eq. 2.51
    lookahead_direction: str = "chord"   # "chord" (stereo displacement) or "jacobian" ([J_v^3]^-1 (y_r - y))
    plan_rows: bool = True               # eq. 2.51 on the planned segments between the detected dots
    plan_dot_std_m: float = 2e-3         # stereo error of a detected dot along the board normal, m
    force_limit_N: float = 15.0
    tare_seconds: float = 0.5            # F/T tare at rest before the transport (averaging time)
    force_along_normal: bool = True      # measure the force along the estimated board normal (else the pen axis)
    hover_height: float = 0.03           # m above the first dot before the guarded approach
    dark_threshold: float = 70.0         # I_t of the dot extraction, gray levels
    targets_on_plane: bool = True        # dot references recomputed on the estimated plane
    #: The controller's nominal pen stiffness k_z, N/m (eqs. 2.46, 2.50); None: the scenario's
    #: ``control.pen_stiffness_N_per_m`` (0 there: the plant's). The plant's spring is
    #: ``pen.tip_stiffness_N_per_m``, whatever the controller assumes.
    pen_stiffness_N_per_m: object = None
    #: (frequencies Hz, amplitudes N) of a multisine added to the force reference once drawing
    #: starts (frequency analysis, :mod:`vfdrake.analysis.force_loop`); None: constant F_r.
    force_sweep: object = None
    #: Undistort the images' features with the calibration's lens model (``dist1``, ``dist2``);
    #: False ignores it (the ablation that shows the undistortion matters).
    undistort: bool = True
    #: 6-DOF drawing (thesis 5.2): "fixed" (the thesis: the pen keeps the drawing orientation)
    #: or "normal" (the pen turned about its tip toward the estimated board normal, in transport,
    #: approach and drawing; :mod:`vfdrake.control.pen_orientation`); None: the scenario's
    #: ``control.draw_orientation``.
    orientation: object = None
    orientation_gain: float = 1.0          # K_w of the orientation law, 1/s
    orientation_rate_limit: float = 0.1    # rad/s (5.7 deg/s)
    #: The controller's tool load (gripper and pen below the F/T sensor), kg, for the weight
    #: compensation of the turned tool (orientation "normal" only); None: the models' masses.
    tool_mass_kg: object = None


@dc.dataclass
class DrawBlocks:
    """The drawing's systems inside a diagram."""
    detector: object
    planner: object
    masks: list
    tracker: object
    ibvs: object
    pipeline: object
    force_law: object
    estimator: object
    supervisor: object
    force_reference: object


@dc.dataclass
class DrawDiagram:
    """What :func:`build_draw_diagram` returns: the Diagram and handles into it."""
    diagram: object
    station: object
    blocks: DrawBlocks
    trajectory: object
    loggers: dict
    calibration: dict
    options: DrawOptions
    period: float
    truth_poses: object
    #: The CameraViewLogger (every camera frame and the tracking state, for the camera views and video).
    camera_views: object = None

    @property
    def force_pipeline(self):
        return self.blocks.pipeline

    @property
    def draw_options(self):
        return self.options

    def __getattr__(self, name):
        blocks = self.__dict__.get("blocks")
        if blocks is not None and name in DrawBlocks.__dataclass_fields__:
            return getattr(blocks, name)
        raise AttributeError(name)


def ready_pose(scenario):
    """X_BG (4, 4) of the drawing's ready pose: the held pen pointing down, its tip at the taught
    ready point (``scenario.robot.draw_ready_tip_xyz``)."""
    return tool_pose_for_tip(np.asarray(scenario.robot.draw_ready_tip_xyz, dtype=float), R_WG_drawing())


def force_filter_cutoff_hz(options, period):
    """The force law's low-pass cut-off, Hz: ``options.force_filter_hz``, or a fifth of the
    controller rate; a cut-off at or above the Nyquist frequency is refused (it would filter
    nothing: 8 Hz at 15 Hz has the coefficient 0.035)."""
    nyquist = 0.5 / float(period)
    cutoff = 0.2 / float(period) if options.force_filter_hz is None else float(options.force_filter_hz)
    if not 0.0 <= cutoff < nyquist:
        raise ValueError(f"DrawOptions.force_filter_hz: {cutoff:g} Hz must lie below the controller's Nyquist "
                         f"frequency {nyquist:g} Hz (0: no filter)")
    return cutoff


def controller_pen_stiffness(scenario, options):
    """The controller's nominal k_z, N/m: ``options.pen_stiffness_N_per_m``, else the scenario's
    ``control.pen_stiffness_N_per_m``, else (0) the plant's spring (a matched model)."""
    if options.pen_stiffness_N_per_m is not None:
        return float(options.pen_stiffness_N_per_m)
    if scenario.control.pen_stiffness_N_per_m > 0:
        return float(scenario.control.pen_stiffness_N_per_m)
    return float(scenario.pen.tip_stiffness_N_per_m)


def draw_orientation(scenario, options):
    """The drawing's orientation mode: ``options.orientation``, else the scenario's
    ``control.draw_orientation`` ("fixed" or "normal")."""
    mode = scenario.control.draw_orientation if options.orientation is None else options.orientation
    if mode not in ("fixed", "normal"):
        raise ValueError(f"DrawOptions.orientation: must be 'fixed' or 'normal', got {mode!r}")
    return mode


def tool_mass(station, options):
    """The controller's tool load below the F/T sensor, kg: ``options.tool_mass_kg``, else the
    masses of the gripper's and the pen's models (what a load identification would give)."""
    if options.tool_mass_kg is not None:
        return float(options.tool_mass_kg)
    plant = station.plant
    return float(sum(plant.get_body(index).default_mass() for model in (station.gripper, station.pen)
                     for index in plant.GetBodyIndices(model)))


def controller_force_gains(scenario, options):
    """(K_F m/(N s), approach speed m/s) of the default force law: ``options.force_gain`` and
    ``options.approach_speed``, else the scenario's ``control`` values."""
    gain = scenario.control.force_gain_m_per_Ns if options.force_gain is None else options.force_gain
    speed = scenario.control.approach_speed_m_per_s if options.approach_speed is None else options.approach_speed
    return float(gain), float(speed)


def default_force_law(scenario, options, period):
    """The force law ``control.force_law`` selects, named "force_law": the P law of eqs. 2.47-2.49
    (``"p"``, :class:`ForceLaw`) or the impedance law (``"impedance"``, :class:`ImpedanceForceLaw`
    with ``control.impedance_*``, the controller's k_z and, as its contact lag, the controller's
    model of the delay from command to measured force: T_rob, the dead time, the F/T reading's
    age and the force filter's first-order lag)."""
    gain, approach_speed = controller_force_gains(scenario, options)
    c = scenario.control
    if c.force_law == "impedance":
        from .force_loop import sensor_delay_s
        cutoff = force_filter_cutoff_hz(options, period)
        lag = c.T_rob_s + c.servo_dead_time_s + sensor_delay_s(scenario, period) \
            + (1.0 / (2.0 * np.pi * cutoff) if cutoff > 0 else 0.0)
        law = ImpedanceForceLaw(period, stiffness=c.impedance_stiffness_N_per_m, damping=c.impedance_damping_Ns_per_m,
                                inertia=c.impedance_inertia_kg, pen_stiffness=controller_pen_stiffness(scenario, options),
                                approach_speed=approach_speed, feed_forward=options.feed_forward, contact_lag=lag)
    elif c.force_law == "p":
        law = ForceLaw(gain=gain, approach_speed=approach_speed, feed_forward=options.feed_forward)
    else:
        raise ValueError(f"control.force_law must be 'p' or 'impedance', got {c.force_law!r}")
    law.set_name("force_law")
    return law


def add_draw_blocks(builder, station, calibration, trajectory, options, period, force_law=None,
                    plane_estimator=None):
    """Add the drawing's systems and wire them to the station, to each other and to the trajectory
    block's ``commanded_screw``. Left for the caller: the supervisor's ``start`` and
    ``joint_waypoint``, the force law's ``velocity_screw``."""
    sd = station.diagram
    s = station.scenario
    cam = s.cameras[0]
    size = (cam.width, cam.height)
    k_z = controller_pen_stiffness(s, options)
    tip_G, marker_G = tip_in_tool_frame(), marker_in_tool_frame()
    tip_radius = features("pen")["tip_radius"]
    C = builder.Connect
    from ..vision.kalman import KalmanParameters
    detector = builder.AddSystem(BoardDotDetector(
        calibration, station.kinematics, tool_dots_in_tool_frame(gripper_dots_G(), pen_dots_P(), X_PG_grasp()), tip_G,
        marker_G, (s.table.height - 0.05, s.table.height + 0.6), period, size, threshold=options.dark_threshold,
        dist=[calibration.get(f"dist{k}", np.zeros(5)) for k in (1, 2)] if options.undistort else None,
        **detector_measurement(station)))
    detector.set_name("board_dot_detector")
    use_plan = options.estimate_plane and options.lookahead_rows and options.plan_rows
    planner = builder.AddSystem(DrawingPlanner(
        calibration, size, marker_offset_while_pressing(R_WG_drawing(), options.force_reference_N / k_z), tip_radius,
        hover_height=options.hover_height, dot_std_m=options.plan_dot_std_m, use_planned_segments=use_plan,
        max_dots=detector.max_dots))
    planner.set_name("drawing_planner")
    tracker = builder.AddSystem(FeatureTracker(1, period, image_size=size, image_type="grey",
                                               threshold=options.dark_threshold,
                                               kalman=KalmanParameters(period=period, max_misses=8,
                                                                       robot_time_constant=s.control.T_rob_s),
                                               K=[calibration["K1"], calibration["K2"]],
                                               dist=[calibration.get(f"dist{k}", np.zeros(5)) for k in (1, 2)]
                                               if options.undistort else None,
                                               compensate_capture_time=s.control.timestamp_compensation,
                                               **tracker_measurement(station)))
    tracker.set_name("pen_marker_tracker")
    orientation = draw_orientation(s, options)
    ibvs = builder.AddSystem(IbvsControllerSystem(
        calibration, station.kinematics, marker_G[None, :], gain=options.vision_gain,
        max_translational_speed=max(0.1, options.transport_speed), max_angular_speed=0.2,
        lookahead=options.lookahead_direction, orientation=orientation, pen_axis_G=[1.0, 0.0, 0.0], tip_G=tip_G,
        # The tip-to-marker vector while pressing, in G (the planner's offset at R = I).
        marker_from_tip_G=marker_offset_while_pressing(np.eye(3), options.force_reference_N / k_z),
        marker_free_from_tip_G=marker_offset_while_pressing(np.eye(3), 0.0),
        R_BG_nominal=R_WG_drawing(), orientation_gain=options.orientation_gain,
        max_orientation_rate=options.orientation_rate_limit))
    ibvs.set_name("draw_ibvs")
    cutoff = force_filter_cutoff_hz(options, period)
    pen_axis_cutoff = cutoff if options.plane_force_filter_hz is None else float(options.plane_force_filter_hz)
    pipeline = builder.AddSystem(ForcePipeline(period, pen_axis_S=[1.0, 0.0, 0.0], cutoff_hz=cutoff,
                                               pen_axis_cutoff_hz=pen_axis_cutoff))
    pipeline.set_name("ft_pipeline")
    if force_law is None:
        force_law = default_force_law(s, options, period)
    check_block_ports(force_law, FORCE_LAW_INPUTS, FORCE_LAW_OUTPUTS, "force_law")
    builder.AddSystem(force_law)
    if plane_estimator is None:
        plane_estimator = PlaneEstimator(period, station.kinematics, tip_G, k_z, p_hat0=[0.0, 0.0, 0.0],
                                         use_lookahead_rows=options.lookahead_rows, tip_radius=tip_radius,
                                         fixed=not options.estimate_plane, contact_filter_hz=pen_axis_cutoff)
        plane_estimator.set_name("plane_rls")
    check_block_ports(plane_estimator, PLANE_ESTIMATOR_INPUTS, PLANE_ESTIMATOR_OUTPUTS, "plane_estimator")
    estimator = builder.AddSystem(plane_estimator)
    supervisor = builder.AddSystem(DrawSupervisor(
        period, kinematics=station.kinematics, ready_pose=ready_pose(s),
        calibration=calibration if options.targets_on_plane else None, max_targets=detector.max_dots,
        force_limit=options.force_limit_N, tare_seconds=options.tare_seconds, lookahead=options.lookahead_rows,
        transport_speed=options.transport_speed, draw_speed=options.draw_speed))
    supervisor.set_name("draw_supervisor")
    if options.force_sweep is None:
        force_reference = builder.AddSystem(ConstantVectorSource([options.force_reference_N]))
    else:
        from ..systems.force_loop_model import ForceReferenceSweep
        frequencies, amplitudes = options.force_sweep
        force_reference = builder.AddSystem(ForceReferenceSweep(period, options.force_reference_N, frequencies,
                                                                amplitudes, draw_phase_index=DRAW_PHASES.index("draw")))
        C(supervisor.GetOutputPort("phase"), force_reference.GetInputPort("phase"))
    force_reference.set_name("force_reference")

    q = sd.GetOutputPort("joint_position_measured")
    masks = []
    projected = station.features == "projected"
    for i in (1, 2):
        camera = camera_port(station, i)
        C(sd.GetOutputPort(camera), detector.GetInputPort(camera))
        if projected:
            mask = builder.AddSystem(StaticFeatureMask(station.num_feature_points, max_dots=detector.max_dots))
            C(sd.GetOutputPort(camera), mask.GetInputPort("features"))
        else:
            mask = builder.AddSystem(StaticDotMask(cam.width, cam.height, max_dots=detector.max_dots))
            C(sd.GetOutputPort(camera), mask.GetInputPort("image"))
        mask.set_name(f"camera{i}_board_dot_mask")
        C(detector.GetOutputPort(f"camera{i}_dot_mask"), mask.GetInputPort("dots"))
        C(mask.GetOutputPort("masked_features" if projected else "masked_image"), tracker.GetInputPort(camera))
        # A repeated frame (dropped by the grabber) is no new data: the tracker coasts on it.
        C(sd.GetOutputPort(f"camera{i}_capture_time"), tracker.GetInputPort(f"camera{i}_capture_time"))
        masks.append(mask)
    C(q, detector.GetInputPort("joint_position_measured"))
    C(supervisor.GetOutputPort("detect_request"), detector.GetInputPort("detect_request"))
    C(detector.GetOutputPort("board_dots"), planner.GetInputPort("board_dots"))
    C(planner.GetOutputPort("drawing_plan"), supervisor.GetInputPort("drawing_plan"))
    C(planner.GetOutputPort("plane_prior"), estimator.GetInputPort("plane_prior"))
    if estimator.HasInputPort("tip_G"):
        C(detector.GetOutputPort("held_pen_tip_G"), estimator.GetInputPort("tip_G"))
    C(detector.GetOutputPort("pen_marker_track_init"), tracker.GetInputPort("track_initialization"))
    wire_servo(builder, station, tracker, ibvs, supervisor, trajectory)
    C(tracker.GetOutputPort("feature_status"), ibvs.GetInputPort("feature_status"))
    for name in ("lookahead_reference", "speed_limit"):
        C(supervisor.GetOutputPort(name), ibvs.GetInputPort(name))
    C(estimator.GetOutputPort("plane_estimate"), ibvs.GetInputPort("plane_estimate"))
    if orientation == "normal":
        # The tool turns after the tare: its weight's change in the sensor frame is removed.
        weight = builder.AddSystem(ToolWeightCompensation(station.kinematics, period, tool_mass(station, options),
                                                          station.plant.gravity_field().gravity_vector()))
        weight.set_name("tool_weight_compensation")
        C(sd.GetOutputPort("ft_wrench"), weight.GetInputPort("ft_wrench"))
        C(q, weight.GetInputPort("joint_position_measured"))
        C(supervisor.GetOutputPort("ft_tare_request"), weight.GetInputPort("tare_request"))
        C(weight.GetOutputPort("ft_wrench_compensated"), pipeline.GetInputPort("ft_wrench"))
    else:
        C(sd.GetOutputPort("ft_wrench"), pipeline.GetInputPort("ft_wrench"))
    if options.force_along_normal:
        normal_axis = builder.AddSystem(BoardNormalInSensorFrame(station.kinematics))
        normal_axis.set_name("board_normal_in_sensor_frame")
        C(estimator.GetOutputPort("plane_estimate"), normal_axis.GetInputPort("plane_estimate"))
        C(q, normal_axis.GetInputPort("joint_position_measured"))
        C(normal_axis.GetOutputPort("force_axis_S"), pipeline.GetInputPort("force_axis_S"))
    C(ibvs.GetOutputPort("velocity_screw"), force_law.GetInputPort("vision_screw"))
    C(pipeline.GetOutputPort("contact_force"), force_law.GetInputPort("contact_force"))
    C(supervisor.GetOutputPort("force_mode"), force_law.GetInputPort("force_mode"))
    C(force_reference.get_output_port(0), force_law.GetInputPort("force_reference"))
    C(q, estimator.GetInputPort("joint_position_measured"))
    C(tracker.GetOutputPort("feature_valid"), estimator.GetInputPort("feature_valid"))
    C(pipeline.GetOutputPort("pen_axis_force"), estimator.GetInputPort("contact_force"))     # the spring's force
    C(ibvs.GetOutputPort("lookahead_velocity"), estimator.GetInputPort("lookahead_velocity"))
    C(supervisor.GetOutputPort("estimator_enable"), estimator.GetInputPort("estimator_enable"))
    C(pipeline.GetOutputPort("contact_force"), supervisor.GetInputPort("contact_force"))
    C(supervisor.GetOutputPort("ft_tare_request"), sd.GetInputPort("ft_tare_request"))
    C(q, supervisor.GetInputPort("joint_position_measured"))
    C(estimator.GetOutputPort("plane_estimate"), supervisor.GetInputPort("plane_estimate"))
    C(estimator.GetOutputPort("plane_covariance"), supervisor.GetInputPort("plane_covariance"))
    return DrawBlocks(detector, planner, masks, tracker, ibvs, pipeline, force_law, estimator, supervisor,
                      force_reference)


def draw_view_vectors(blocks, prefix=""):
    """What the camera views draw of the drawing (name -> output port): the tracked pen marker, its
    validity and reference y_r, the detected board dots and the plan (all ideal px)."""
    return {f"{prefix}features": blocks.tracker.GetOutputPort("feature_positions"),
            f"{prefix}valid": blocks.tracker.GetOutputPort("feature_valid"),
            f"{prefix}reference": blocks.supervisor.GetOutputPort("feature_reference"),
            f"{prefix}board_dots": blocks.detector.GetOutputPort("board_dots"),
            f"{prefix}drawing_plan": blocks.planner.GetOutputPort("drawing_plan")}


def draw_loggers(builder, station, blocks, trajectory, period):
    """The drawing's loggers (VectorLogSinks): servo, force, plane, reference and truth force."""
    loggers = servo_loggers(builder, station, blocks.tracker, blocks.supervisor, trajectory, period)
    sd = station.diagram
    loggers.update({
        "force": LogVectorOutput(blocks.pipeline.GetOutputPort("contact_force"), builder, period),
        "force_raw": LogVectorOutput(blocks.pipeline.GetOutputPort("raw_contact_force"), builder, period),
        "plane": LogVectorOutput(blocks.estimator.GetOutputPort("plane_estimate"), builder, period),
        # At the control rate like every other log (the contact results are solved again at each
        # read: at 100 Hz this logger cost more CPU than any control block). The first-contact
        # transient is slower than a sample (a 6 mm/s approach into 400 N/m).
        "truth_force_W": LogVectorOutput(sd.GetOutputPort("truth_tip_contact_force_W"), builder, period),
        "force_reference": LogVectorOutput(blocks.force_reference.get_output_port(0), builder, period),
    })
    if blocks.force_reference.HasOutputPort("sweep_start_time"):
        loggers["sweep_start"] = LogVectorOutput(blocks.force_reference.GetOutputPort("sweep_start_time"), builder,
                                                 period)
    return loggers


def build_draw_diagram(scenario, calibration, options=None, meshcat=None, force_law=None, plane_estimator=None):
    """The drawing as a Diagram that runs on its own: ``Simulator(draw.diagram).AdvanceTo(60)``.

    The pen starts held in the nominal grasp at the ready pose (``scenario.pen.start`` and the
    arm's initial joints are set so; the rest of the scenario is used as it is).

    Parameters
    ----------
    scenario : vfdrake.scenario.Scenario
    calibration : dict
        ``K1``, ``K2``, ``X_BC1``, ``X_BC2``.
    options : DrawOptions, optional
    meshcat : pydrake.geometry.Meshcat, optional
    force_law : pydrake System, optional
        Replaces the default (:func:`default_force_law`: :class:`vfdrake.systems.ForceLaw`, or
        :class:`vfdrake.systems.ImpedanceForceLaw` with ``control.force_law: impedance``; ports:
        see :mod:`vfdrake.systems.force_law`).
    plane_estimator : pydrake System, optional
        Replaces the default :class:`vfdrake.systems.PlaneEstimator` (same ports).

    Returns
    -------
    DrawDiagram
        Exported outputs: ``draw_phase`` (2: [index into ``DRAW_PHASES``, segment]),
        ``contact_force_measured`` (1, N), ``plane_estimate`` (3), ``image_error_px`` (1) and the
        station's ``truth_*`` ports (evaluation only).
    """
    options = options or DrawOptions()
    h = 1.0 / scenario.control.rate_hz
    scenario = scenario_at_ready_pose(scenario)
    station = build_station(scenario, meshcat=meshcat, reader_period=h)
    builder = DiagramBuilder()
    builder.AddSystem(station.diagram)
    sd = station.diagram
    trajectory = add_trajectory_block(builder, station, h)
    blocks = add_draw_blocks(builder, station, calibration, trajectory, options, h, force_law, plane_estimator)
    wire_render_windows(builder, station, [blocks.tracker], [blocks.detector])
    builder.Connect(blocks.force_law.GetOutputPort("velocity_screw"), trajectory.GetInputPort("velocity_screw"))
    builder.Connect(blocks.supervisor.GetOutputPort("joint_waypoint"), trajectory.GetInputPort("joint_waypoint"))
    gripper_closed = builder.AddSystem(ConstantVectorSource([1.0]))
    gripper_closed.set_name("gripper_closed")
    builder.Connect(gripper_closed.get_output_port(), sd.GetInputPort("gripper_command"))
    builder.ExportOutput(blocks.supervisor.GetOutputPort("phase"), "draw_phase")
    builder.ExportOutput(blocks.pipeline.GetOutputPort("contact_force"), "contact_force_measured")
    builder.ExportOutput(blocks.estimator.GetOutputPort("plane_estimate"), "plane_estimate")
    builder.ExportOutput(blocks.ibvs.GetOutputPort("image_error_px"), "image_error_px")
    export_truth_ports(builder, station)
    truth_poses, truth_log = add_truth_pose_logger(builder, station, min(h, 1 / 60))
    loggers = draw_loggers(builder, station, blocks, trajectory, h)
    loggers["truth_poses"] = truth_log
    views = add_camera_view_logger(builder, station, draw_view_vectors(blocks), reader_period=h)
    diagram = builder.Build()
    diagram.set_name("vfdrake_draw")
    return DrawDiagram(diagram, station, blocks, trajectory, loggers, calibration, options, h, truth_poses, views)


def scenario_at_ready_pose(scenario):
    """The scenario with the pen held in the nominal grasp and the arm at the ready pose (the IK
    solution nearest the scenario's initial joints)."""
    q_ready = tool_kinematics().ik(ready_pose(scenario), np.radians(scenario.robot.q_initial_deg))
    return dc.replace(scenario, pen=dc.replace(scenario.pen, start="gripper"),
                      robot=dc.replace(scenario.robot, q_initial_deg=[float(v) for v in np.degrees(q_ready)]))
