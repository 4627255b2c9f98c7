"""Wiring shared by the task diagrams: loggers, the ground-truth pose logger, exported ports,
and the port check of a swapped-in block."""
from __future__ import annotations

import math

from pydrake.systems.primitives import LogVectorOutput

from ..systems.camera_view_logger import CameraViewLogger, FullFrameClock
from ..systems.render_windows import RenderWindowRequests
from ..systems.truth import TruthBodyPoses

__all__ = ["servo_loggers", "add_truth_pose_logger", "export_truth_ports", "check_block_ports", "wire_servo",
           "camera_port", "tracker_measurement", "detector_measurement", "wire_render_windows",
           "add_camera_view_logger", "camera_view_frame_stride", "camera_view_poll_period", "CAMERA_VIEW_FULL_FRAME_PERIOD_S"]

#: Without windowed rendering: at most this many bytes of full frames per this many seconds of
#: a run (else the video subsamples the frames, :func:`camera_view_frame_stride`).
CAMERA_VIEW_BUDGET_BYTES = 100e6
CAMERA_VIEW_BUDGET_SECONDS = 60.0
#: The camera views' log holds at most this many bytes (later samples are counted, not kept).
CAMERA_VIEW_MAX_BYTES = 200e6
#: With windowed rendering, a full frame this often (s) for the camera views' background.
CAMERA_VIEW_FULL_FRAME_PERIOD_S = 1.0


def camera_port(station, i):
    """Name of camera ``i``'s (1-based) measurement port, on the station and on its consumers:
    ``camera{i}_image`` (rendered images) or ``camera{i}_features`` (projected dots,
    ``scenario.image.features: projected``)."""
    return f"camera{i}_features" if station.features == "projected" else f"camera{i}_image"


def tracker_measurement(station):
    """The FeatureTracker keyword arguments for the station's cameras (none for images)."""
    if station.features == "projected":
        return dict(measurement="points", num_points=station.num_feature_points)
    return {}


def detector_measurement(station):
    """The detectors' keyword arguments for the station's cameras (none for images)."""
    return dict(num_points=station.num_feature_points) if station.features == "projected" else {}


def wire_render_windows(builder, station, trackers, detectors, full_frame_period=None):
    """Windowed rendering: the trackers' window requests and the detectors' full-frame requests
    -> one :class:`~vfdrake.systems.RenderWindowRequests` -> the station's
    ``camera<k>_render_window`` inputs; the station's ``camera<k>_rendered_window`` -> every
    tracker and detector (a tracker's uniform test and search windows, a detection's wait for
    full frames). With ``full_frame_period`` (s; None: :data:`CAMERA_VIEW_FULL_FRAME_PERIOD_S`; 0: never) a
    :class:`~vfdrake.systems.camera_view_logger.FullFrameClock` also asks for full frames once a
    period, for the camera views (the trackers measure the same). Returns the
    RenderWindowRequests system; None with projected features (nothing is rendered: the
    station, the trackers and the detectors then have no window ports)."""
    if station.features == "projected":
        return None
    sd = station.diagram
    cameras = len(station.names)
    clock = None
    if full_frame_period is None:
        full_frame_period = CAMERA_VIEW_FULL_FRAME_PERIOD_S
    if full_frame_period:
        # Just over one capture period of the slowest schedule (the station renders only the
        # frames the controller reads, at least 15 Hz): one full frame per camera and period.
        frame_period = max([1.0 / c.frame_rate_hz for c in station.scenario.cameras] + [1.0 / 15.0])
        clock = builder.AddSystem(FullFrameClock(full_frame_period, hold=min(1.1 * frame_period,
                                                                             0.5 * full_frame_period)))
        clock.set_name("camera_view_full_frames")
    requests = builder.AddSystem(RenderWindowRequests(cameras, len(trackers), len(detectors) + (clock is not None)))
    requests.set_name("render_window_requests")
    if clock is not None:
        builder.Connect(clock.get_output_port(), requests.GetInputPort(f"full_frame_request{len(detectors) + 1}"))
    for j, tracker in enumerate(trackers, start=1):
        builder.Connect(tracker.GetOutputPort("render_window_request"), requests.GetInputPort(f"tracker{j}_request"))
    for m, detector in enumerate(detectors, start=1):
        builder.Connect(detector.GetOutputPort("full_frame_request"), requests.GetInputPort(f"full_frame_request{m}"))
    for k in range(1, cameras + 1):
        builder.Connect(requests.GetOutputPort(f"camera{k}_render_window"), sd.GetInputPort(f"camera{k}_render_window"))
        for system in list(trackers) + list(detectors):
            builder.Connect(sd.GetOutputPort(f"camera{k}_rendered_window"),
                            system.GetInputPort(f"camera{k}_rendered_window"))
    return requests


def wire_servo(builder, station, tracker, ibvs, supervisor, trajectory):
    """The visual servo's loop: tracker -> IBVS (and the supervisor), the supervisor's reference and
    mode -> IBVS, the measured joints and the executed screw -> IBVS, IBVS -> the tracker's
    prediction (eq. 2.35) and its status -> the supervisor."""
    C = builder.Connect
    C(ibvs.GetOutputPort("predicted_image_velocity"), tracker.GetInputPort("predicted_image_velocity"))
    for name in ("feature_positions", "feature_valid"):
        C(tracker.GetOutputPort(name), ibvs.GetInputPort(name))
        C(tracker.GetOutputPort(name), supervisor.GetInputPort(name))
    for name in ("feature_reference", "servo_mode"):
        C(supervisor.GetOutputPort(name), ibvs.GetInputPort(name))
    C(station.diagram.GetOutputPort("joint_position_measured"), ibvs.GetInputPort("joint_position_measured"))
    C(trajectory.GetOutputPort("commanded_screw"), ibvs.GetInputPort("commanded_screw"))
    C(ibvs.GetOutputPort("ibvs_status"), supervisor.GetInputPort("ibvs_status"))


def servo_loggers(builder, station, tracker, supervisor, trajectory, period, prefix=""):
    """Controller-rate loggers of a servo: features, validity, references, phase, commanded screw
    and measured joints (a dict of VectorLogSink; their logs live in the Context)."""
    return {
        f"{prefix}features": LogVectorOutput(tracker.GetOutputPort("feature_positions"), builder, period),
        f"{prefix}valid": LogVectorOutput(tracker.GetOutputPort("feature_valid"), builder, period),
        f"{prefix}reference": LogVectorOutput(supervisor.GetOutputPort("feature_reference"), builder, period),
        f"{prefix}phase": LogVectorOutput(supervisor.GetOutputPort("phase"), builder, period),
        f"{prefix}screw": LogVectorOutput(trajectory.GetOutputPort("commanded_screw"), builder, period),
        f"{prefix}q": LogVectorOutput(station.diagram.GetOutputPort("joint_position_measured"), builder, period),
    }


def add_truth_pose_logger(builder, station, period, bodies=("gripper_base", "pen_body", "pen_tip")):
    """Ground truth (evaluation only): the poses of the named bodies logged at ``period``.

    Returns (the :class:`~vfdrake.systems.truth.TruthBodyPoses` system, its VectorLogSink)."""
    plant = station.plant
    models = {"gripper_base": station.gripper, "pen_body": station.pen, "pen_tip": station.pen}
    system = builder.AddSystem(TruthBodyPoses({name: plant.GetBodyByName(name, models[name]) for name in bodies},
                                              station.diagram.GetOutputPort("truth_body_poses").Allocate()))
    system.set_name("truth_body_poses (evaluation only)")
    builder.Connect(station.diagram.GetOutputPort("truth_body_poses"), system.get_input_port(0))
    return system, LogVectorOutput(system.get_output_port(0), builder, period)


def export_truth_ports(builder, station):
    """Export every ``truth_*`` output of the station under its own name (evaluation only)."""
    diagram = station.diagram
    for i in range(diagram.num_output_ports()):
        name = diagram.get_output_port(i).get_name()
        if name.startswith("truth_"):
            builder.ExportOutput(diagram.get_output_port(i), name)


def check_block_ports(system, inputs, outputs, role):
    """Raise ValueError naming what is missing when a swapped-in ``system`` lacks a port.

    ``inputs`` and ``outputs`` are sequences of (name, size) that the slot ``role`` wires."""
    problems = []
    for kind, wanted, has, get in (("input", inputs, system.HasInputPort, system.GetInputPort),
                                   ("output", outputs, system.HasOutputPort, system.GetOutputPort)):
        for name, size in wanted:
            if not has(name):
                problems.append(f"no {kind} port '{name}' ({size})")
            elif get(name).size() != size:
                problems.append(f"{kind} port '{name}' has size {get(name).size()}, the slot needs {size}")
    if problems:
        raise ValueError(f"{role} {system.get_name()!r} ({type(system).__name__}) does not fit the slot: "
                         + "; ".join(problems))


def camera_view_frame_stride(station, reader_period=None, budget_bytes=CAMERA_VIEW_BUDGET_BYTES,
                             budget_seconds=CAMERA_VIEW_BUDGET_SECONDS):
    """Every how many delivered frames of camera 1 the camera views log a sample: 1 (every frame)
    with windowed rendering (a crop per frame, full frames once a second) or projected features;
    without windowed rendering (full frames at the camera rate, W H bytes per camera and frame)
    the smallest stride that keeps ``budget_seconds`` of frames under ``budget_bytes``.

    ``reader_period`` (s): the controller's period the station renders for (it then delivers only
    the frames the controller reads, :func:`vfdrake.station.used_frame_schedule`)."""
    from ..station import used_frame_schedule
    s = station.scenario
    if station.features == "projected" or s.image.windowed_rendering:
        return 1
    cam = s.cameras[0]
    period = 1.0 / cam.frame_rate_hz
    if reader_period is not None:
        period = used_frame_schedule(period, cam.capture_offset_s, reader_period)[0]
    frame_bytes = sum(c.width * c.height for c in s.cameras)
    return max(1, int(math.ceil(frame_bytes * budget_seconds / period / budget_bytes - 1e-9)))


def camera_view_poll_period(station):
    """The camera views' poll period, s: a whole fraction of the fastest camera's frame period P,
    short enough that no two frames are delivered within one poll (capture jitter bounded by
    min(3 sigma, 0.45 P), as :class:`~vfdrake.systems.CameraCapture` bounds it, brings two frames
    as close as P - 2 bound): P without jitter, P / 2 for the default 2 ms."""
    periods = []
    for c in station.scenario.cameras:
        P = 1.0 / c.frame_rate_hz
        closest = P - 2.0 * min(3.0 * c.capture_jitter_s, 0.45 * P)
        periods.append(P / math.ceil(P / closest - 1e-9))
    return min(periods)


def add_camera_view_logger(builder, station, vectors, reader_period=None, max_bytes=CAMERA_VIEW_MAX_BYTES):
    """A :class:`~vfdrake.systems.CameraViewLogger` of the station's cameras (every frame they
    deliver: its capture time and, with images, its rendered pixels; subsampled by
    :func:`camera_view_frame_stride`) and of the ``vectors`` (dict name -> output port: the
    tracking state to draw), polled at :func:`camera_view_poll_period`. ``reader_period``: as
    :func:`camera_view_frame_stride`. Returns the logger; its samples live in the Context
    (``logger.samples(root_context)``)."""
    cameras = len(station.names)
    rendered = station.features != "projected"
    cam = station.scenario.cameras[0]
    period = camera_view_poll_period(station)
    logger = builder.AddSystem(CameraViewLogger(period, cameras, (cam.width, cam.height) if rendered else None,
                                                {name: port.size() for name, port in vectors.items()},
                                                frame_stride=camera_view_frame_stride(station, reader_period),
                                                max_bytes=max_bytes))
    logger.set_name("camera_view_logger")
    sd = station.diagram
    for k in range(1, cameras + 1):
        builder.Connect(sd.GetOutputPort(f"camera{k}_capture_time"), logger.GetInputPort(f"camera{k}_capture_time"))
        if rendered:
            builder.Connect(sd.GetOutputPort(f"camera{k}_image"), logger.GetInputPort(f"camera{k}_image"))
            builder.Connect(sd.GetOutputPort(f"camera{k}_rendered_window"),
                            logger.GetInputPort(f"camera{k}_rendered_window"))
    for name, port in vectors.items():
        builder.Connect(port, logger.GetInputPort(name))
    return logger
