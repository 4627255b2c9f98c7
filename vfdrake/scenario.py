"""Scenario configuration: typed dataclasses loaded from YAML (no Drake import at module level).

A scenario file has one top-level key ``scenario``; every field below has a default, so a file
only states what differs from the built-in default (``models/scenarios/default.yaml`` is the
thesis setup). Loading uses ``pydrake.common.yaml.yaml_load_typed``: an unknown or mistyped key
fails with an error naming it. :func:`load_scenario` adds semantic checks with field names.

Units are SI (m, rad unless a name says ``_deg``, s, N); pixels for image quantities.
"""

import dataclasses as dc
import math
import re
from pathlib import Path
from typing import List

import numpy as np

from .errors import BadInputError, millimetre_hint, one_line

__all__ = [
    "RobotConfig", "CameraConfig", "ImageConfig", "ForceSensorConfig", "WhiteboardConfig",
    "PenConfig", "TableConfig", "CalibrationTargetConfig", "ControlConfig", "FaultConfig", "Scenario",
    "ScenarioError", "load_scenario", "save_scenario", "default_scenario_path", "models_dir",
    "plane_pose", "camera_pose", "camera_intrinsics_and_pose", "IMAGE_FEATURES", "with_features",
]


class ScenarioError(BadInputError):
    """A scenario file or value is invalid; the message names the file and the field."""


def models_dir() -> Path:
    """The ``models/`` folder (``$VFDRAKE_MODELS`` overrides; default: next to the package)."""
    import os
    env = os.environ.get("VFDRAKE_MODELS")
    path = Path(env) if env else Path(__file__).resolve().parent.parent / "models"
    if not path.is_dir():
        raise ScenarioError(f"models folder not found: {path} (set VFDRAKE_MODELS or install "
                            "the project from its checkout with `pip install -e .`)")
    return path


def default_scenario_path() -> Path:
    return models_dir() / "scenarios" / "default.yaml"


@dc.dataclass
class RobotConfig:
    """The arm (models/irb2000) and its joint servo (thesis 1.2, Fig. 1.2)."""
    model: str = "irb2000/irb2000.urdf"
    gripper_model: str = "gripper/gripper.sdf"
    #: Initial joint angles, degrees.
    q_initial_deg: List[float] = dc.field(default_factory=lambda: [0.0, 15.0, 10.0, 0.0, 65.0, 0.0])
    #: Where the held pen's tip waits before drawing, m (base frame): a taught ready point beside
    #: the board, clear of the cameras' view of its dots. The drawing finds the dots from there.
    draw_ready_tip_xyz: List[float] = dc.field(default_factory=lambda: [1.05, 0.08, 0.82])
    #: Inner velocity loop time constant of the cascaded joint servo (thesis: T_rob ~ 100 ms).
    servo_velocity_time_constant_s: float = 0.1
    #: Outer position-loop gain of the cascaded servo, 1/s (corrects position references that
    #: disagree with the integral of the velocity references).
    servo_position_gain: float = 5.0
    #: Stiffness of the plant's implicit joint PD that tracks the servo's reference, N m/rad.
    joint_pd_stiffness: float = 1.0e7
    gripper_pd_stiffness: float = 1500.0
    gripper_pd_damping: float = 30.0
    #: Transport delay of the external controller's references to the robot's servo, s (the
    #: network and the robot controller's interpolation; 0: none; rounded to whole plant steps).
    servo_delay_s: float = 0.0
    #: The robot controller's own sample period, s: it samples and holds the references (0: every
    #: plant step).
    servo_sample_period_s: float = 0.0
    #: Joint speed and acceleration limits of the servo per joint, deg/s and deg/s^2 ([]: none).
    joint_speed_limit_deg_s: List[float] = dc.field(default_factory=list)
    joint_acceleration_limit_deg_s2: List[float] = dc.field(default_factory=list)
    #: Joint friction of the plant per joint: Coulomb, N m, and viscous, N m s/rad ([]: none).
    joint_coulomb_friction_Nm: List[float] = dc.field(default_factory=list)
    joint_viscous_friction_Nms: List[float] = dc.field(default_factory=list)
    #: The plant's kinematic error from the controller's nominal model (a real arm's absolute
    #: accuracy): link length errors [d1, a2, a3, d4, d6], m, and joint zero offsets, deg, per
    #: joint ([]: none). The controller always uses the nominal model.
    link_length_error_m: List[float] = dc.field(default_factory=list)
    joint_offset_error_deg: List[float] = dc.field(default_factory=list)


@dc.dataclass
class CameraConfig:
    """A fixed camera (thesis 1.2: Sony DFW-V300, 30 frames/s, unsynchronized)."""
    name: str = "camera1"
    width: int = 320
    height: int = 240
    fx: float = 816.0
    fy: float = 854.0
    #: Principal point [u0, v0], OpenCV convention (pixel centres at integers); [] = image centre.
    principal_point: List[float] = dc.field(default_factory=list)
    #: Camera position in the world, m.
    position: List[float] = dc.field(default_factory=lambda: [1.98, -0.35, 2.425])
    #: Point the optical axis goes through, m.
    look_at: List[float] = dc.field(default_factory=lambda: [1.08, 0.0, 0.866])
    #: "Up" direction of the image (its -y axis is the component of this perpendicular to the
    #: optical axis). For a stereo pair use the same vector, perpendicular to the baseline, so
    #: that the cameras differ by a toe-in about their own y axes and not by a roll.
    up: List[float] = dc.field(default_factory=lambda: [-0.866, 0.0, 0.5])
    frame_rate_hz: float = 30.0
    #: Capture time offset within the frame period, s (the thesis's cameras were not synchronized).
    capture_offset_s: float = 0.0
    #: Standard deviation of each frame's capture time about its schedule, s (seeded; 0: none).
    capture_jitter_s: float = 0.0
    #: Lens distortion of the camera, OpenCV's [k1, k2, p1, p2, k3] (fewer: the rest 0; []: an
    #: ideal pinhole), applied to the rendered images.
    distortion: List[float] = dc.field(default_factory=list)


#: The values of ``image.features``.
IMAGE_FEATURES = ("rendered", "projected")


@dc.dataclass
class ImageConfig:
    """Image realism added to the rendered images."""
    #: Additive white noise, gray levels (on top of the sensor model below).
    noise_sigma_gray: float = 2.0
    blur_sigma_px: float = 0.0
    #: Sensor model: the full-well capacity, electrons, at gray level 255 (shot noise with
    #: sqrt(electrons); 0: no shot noise) and the read noise, gray levels; then 8-bit quantization.
    full_well_electrons: float = 0.0
    read_noise_gray: float = 0.0
    #: How the cameras make their measurements: "rendered" (the default: images rendered by
    #: Drake's VTK renderer through the lens and sensor models, dots extracted from the pixels) or
    #: "projected" (no rendering: the known dots projected through each camera's true model, with
    #: the centroid noise below and the same frame schedule, latency, drops and blinding; the
    #: tracker and the detectors take the projected centroids instead of extracting them;
    #: ``vfdrake demo --features projected``; :mod:`vfdrake.vision.projected_features`).
    features: str = "rendered"
    #: Projected mode: white centroid noise per image axis, px. Default 0.10 px: the windowed
    #: extraction's centroid error measured on rendered station images with the scenario's image
    #: noise, 0.14 px RMS of the 2-D error (README, `vfdrake bench vision`, ``centroid_rms_px``),
    #: i.e. 0.14 / sqrt(2) per axis.
    projected_centroid_sigma_px: float = 0.10
    #: Projected mode: free pixels required between a dot's image disk and the image border.
    projected_edge_margin_px: float = 2.0
    #: Projected mode: largest angle between a dot's outward normal and the line of sight, deg (the
    #: full-frame detection accepts blobs up to an axis ratio of 3, a disk seen at ~70 deg).
    projected_max_view_angle_deg: float = 75.0
    #: Simulation only: while features are tracked, each camera renders only a window around
    #: them (the pixels the tracker reads, identical to the full render's) and full frames when
    #: a detection needs them (:mod:`vfdrake.vision.render_window`); False: every frame is a
    #: full render. Rendered features only (projected features render nothing).
    windowed_rendering: bool = True
    #: Simulation only: the ink the pen leaves is visible to the cameras (thin dark boxes laid on
    #: the board along the true tip's path while it presses, :mod:`vfdrake.systems.ink`); False:
    #: the ink exists only in the replay, as before. Rendered features only.
    ink_visible: bool = True


@dc.dataclass
class ForceSensorConfig:
    """JR3-like six-axis force/torque sensor between flange and gripper (thesis 1.2, 2.4)."""
    #: White noise on the raw signal at the sensor's internal rate, N and N m (thesis 2.4: at
    #: 1-3 N the raw signal and its noise are of the same magnitude).
    noise_std_N: float = 1.5
    noise_std_Nm: float = 0.05
    #: Internal sample rate of the raw signal, Hz (the JR3 samples at 8 kHz).
    raw_rate_hz: float = 8000.0
    #: JR3 internal low-pass cut-off, Hz (the thesis used 125 Hz).
    lowpass_cutoff_hz: float = 125.0
    #: Constant offset [Fx, Fy, Fz, Mx, My, Mz] of the raw signal, N and N m.
    bias: List[float] = dc.field(default_factory=lambda: [0.0] * 6)
    #: Linear bias drift, N/s (all three force axes).
    bias_drift_N_per_s: float = 0.0
    #: The sensor tares itself at this time, s (negative: never; a tare input also exists).
    tare_time_s: float = 0.2
    #: Sample period of the sensor output, s (the filter runs at raw_rate_hz inside it).
    sample_period_s: float = 1.0 / 30.0
    #: Report the mean of the filtered signal over each sample period (the sensor's averaging
    #: of its filtered samples between two reads) rather than the last filtered value (off: read
    #: as the thesis did; on: 3-4x less noise at the read, models/scenarios/ideal.yaml).
    average_samples: bool = False
    #: The controller reads the sensor at its own samples (the thesis: the 125 Hz-filtered JR3
    #: signal read at the control instant): the sensor samples one plant step before each
    #: controller sample, and ``sample_period_s`` is the controller's period. False: the sensor
    #: samples at ``sample_period_s`` on its own schedule.
    synchronized: bool = True


@dc.dataclass
class BoardDot:
    """One of the user's dots, board coordinates in metres from the board centre."""
    x: float = 0.0
    y: float = 0.0


@dc.dataclass
class WhiteboardConfig:
    """Rigid whiteboard; plane Z = p1 X + p2 Y + p4 in the robot base frame (thesis 2.21)."""
    model: str = "whiteboard/whiteboard.sdf"
    p1: float = -0.0478
    p2: float = 0.0155
    p4: float = 0.8
    #: Board centre (X, Y) in the base frame, m; the surface height follows from the plane.
    center_xy: List[float] = dc.field(default_factory=lambda: [1.05, -0.12])
    #: Rotation of the board about its normal, degrees (board x axis from world x).
    yaw_deg: float = 0.0
    #: The user's dots, board coordinates (x, y) in metres from the board centre; drawn in order.
    dots: List[BoardDot] = dc.field(default_factory=lambda: [
        BoardDot(-0.09, 0.06), BoardDot(0.09, 0.06), BoardDot(0.09, -0.06), BoardDot(-0.09, -0.06)])
    dot_radius: float = 0.008
    #: Board plate half extents (must match the model file), m.
    half_size: List[float] = dc.field(default_factory=lambda: [0.25, 0.20])
    #: The board's flexibility (thesis 3.4: "the board is flexible, and is therefore deformed
    #: slightly by the contact forces"): the board tilts about its support at ``support_xy``
    #: (board coordinates, m) against this rotational stiffness about each in-plane axis, N m/rad;
    #: 0 (the default): rigid, welded. A pen force F at distance r from the support tilts it by
    #: F r / k and lowers the surface under the pen by F r^2 / k.
    tilt_stiffness_Nm_per_rad: float = 0.0
    support_xy: List[float] = dc.field(default_factory=lambda: [0.0, 0.0])
    #: Damping of that tilt, N m s/rad.
    tilt_damping_Nms_per_rad: float = 4.0


@dc.dataclass
class PenConfig:
    """The pen on the table (models/pen): a free body with a spring-mounted tip."""
    model: str = "pen/pen.sdf"
    #: Pen pose on the table: centre (X, Y) in m and yaw in degrees (pen axis, toward the tip).
    x: float = 1.00
    y: float = 0.15
    yaw_deg: float = 170.0
    #: Spring stiffness of the tip, N/m (thesis 2.4: pen and board together ~400 N/m).
    tip_stiffness_N_per_m: float = 400.0
    #: "table": lying on the table; "gripper": held in the closed gripper at the start.
    start: str = "table"
    #: With ``start: gripper``: the pen's offset from the nominal grasp, [dx, dy, dz] in the
    #: pen frame, m, and its turn about the gripper's axis, deg (how a physical grasp leaves it).
    grasp_offset_m: List[float] = dc.field(default_factory=list)
    grasp_offset_deg: float = 0.0


@dc.dataclass
class TableConfig:
    model: str = "table/table.sdf"
    center_xy: List[float] = dc.field(default_factory=lambda: [1.05, 0.0])
    height: float = 0.70


@dc.dataclass
class CalibrationTargetConfig:
    """Chessboard target; mounted on the gripper at X_GT in calibration scenarios."""
    model: str = "calibration_target/calibration_target.sdf"
    mounted: bool = False
    #: Target pose in the tool frame G: [roll, pitch, yaw] degrees (fixed axes) and xyz metres.
    #: Default: the printed face (-z_T) looks along (-0.5, 0, -0.866) in G, i.e. toward the
    #: cameras (60 degrees up, from the +x side) when the tool points down with yaw 0; the board
    #: centre (T at (0.05775, 0.04125, 0)) at (-0.155, 0, 0.055) in G: beside the tool axis on
    #: the cameras' side and beyond the finger tips, so that neither the fingers nor the dot
    #: plate hide it; the rows (x_T) turned 30 degrees in the board plane from y_G, so that the
    #: board's edges do not run along the image rows and columns (the renderer does not
    #: anti-alias: edges aligned with the pixel grid localize corners 2x worse).
    rpy_deg_GT: List[float] = dc.field(default_factory=lambda: [26.5651, -14.4775, 116.5651])
    xyz_GT: List[float] = dc.field(default_factory=lambda: [-0.09906, -0.02939, 0.0227])


#: Values of ``control.force_law``.
FORCE_LAW_CHOICES = ("p", "impedance")


@dc.dataclass
class ControlConfig:
    """Controller rates and gains used by the diagrams."""
    rate_hz: float = 15.0
    #: The controller's model of the robot: the first-order time constant T_rob (eqs. 2.34, 2.45)
    #: used by the Kalman filter and the force-loop analysis, s, and its dead time, s; both as a
    #: step response identifies them (``vfdrake scene``: servo_time_constant_s, servo_dead_time_s).
    T_rob_s: float = 0.1
    servo_dead_time_s: float = 0.0
    #: The controller's nominal pen stiffness k_z, N/m (eqs. 2.46, 2.50); 0: the plant's value
    #: (a matched model). The plant's spring is always ``pen.tip_stiffness_N_per_m``.
    pen_stiffness_N_per_m: float = 0.0
    #: The force law's K_F (eq. 2.47), m/(N s), and the guarded approach's speed, m/s: tuned to
    #: the lab's F/T noise (the thesis gives no values). Read as the thesis read the JR3 (0.3-0.4
    #: N at each read) the loop follows the noise below its crossover K_F k_z, and the approach
    #: speed sets the first-contact overshoot; default drawing, true-force RMS error / overshoot:
    #: 0.157 / 0.54 N at (0.008, 0.01), 0.114 / 0.17 N at (0.006, 0.006), 0.100 / 0.14 N at
    #: (0.005, 0.006). models/scenarios/ideal.yaml (averaged reads, 0.1 N) keeps (0.008, 0.01).
    force_gain_m_per_Ns: float = 0.005
    approach_speed_m_per_s: float = 0.006
    #: Time-stamped stereo (thesis 5.2, future work): the trackers predict each camera's
    #: measurement from its capture time to the control instant with the Kalman model and the
    #: commanded image velocity (:class:`vfdrake.systems.FeatureTracker` ``compensate_capture_time``).
    #: Off: the thesis's system (a measurement counts as taken at the control instant).
    timestamp_compensation: bool = False
    #: 6-DOF drawing (thesis 5.2, future work): "fixed" keeps the drawing orientation (the
    #: thesis: the servo translates the pen); "normal" turns the pen toward the estimated board
    #: normal while servoing (:mod:`vfdrake.control.pen_orientation`). ``vfdrake draw --orientation``.
    draw_orientation: str = "fixed"
    #: The drawing's force law (thesis 5.2, ref. [10]): "p", the thesis's P law with the vision
    #: feed-forward (eqs. 2.47-2.49, :class:`vfdrake.systems.ForceLaw`), or "impedance", a target
    #: stiffness and damping along the pressing direction in its admittance form
    #: (:class:`vfdrake.systems.ImpedanceForceLaw`, :mod:`vfdrake.control.impedance`).
    force_law: str = "p"
    #: The impedance law's target stiffness K (N/m), damping D (N s/m) and inertia M (kg, 0: first
    #: order). Defaults: tau = D / (K + k_z) = 0.5 s on the 400 N/m pen, the P law's 1 / (K_F k_z);
    #: tuned on ``vfdrake draw --features projected --no-replay`` (seed 0, true-force RMS error):
    #: K, D = 100, 250: 0.120 N; 50, 225: 0.095 N (the P law 0.101 N). A larger K holds the pen
    #: nearer the law's surface and costs force accuracy where the surface or k_z is off.
    impedance_stiffness_N_per_m: float = 50.0
    impedance_damping_Ns_per_m: float = 225.0
    impedance_inertia_kg: float = 0.0


@dc.dataclass
class FaultConfig:
    """Faults injected by the station (robustness tests); all off by default.

    YAML (``scenario: faults:``), with the defaults::

        faults:
          board_shift_m: 0.0                 # board jump along its normal, + toward the pen
          board_shift_time_s: -1.0           # negative: never
          frame_drop_probability: []         # per camera in the order of `cameras`, each in [0, 1)
          blinded_camera: ""                 # a camera name, or "" (none)
          blind_start_s: 0.0
          blind_duration_s: 0.0
          blind_gray_level: 255              # 255 saturated white, 0 black
          ft_drift_N_per_s: 0.0              # F/T bias drift along the sensor z
          ft_drift_start_s: 0.0
          ft_spike_rate_per_s: 0.0           # Poisson spikes along the sensor z, random sign
          ft_spike_magnitude_N: 0.0
          ft_spike_duration_s: 0.001
          ft_fault_axis_S: [0.0, 0.0, 1.0]   # drift/spike direction in the sensor frame
          pen_slip_force_N: 0.0              # half-sine force on the pen along its axis, + toward the tip
          pen_slip_time_s: 0.0
          pen_slip_duration_s: 0.02
          delayed_camera: camera2
          camera_delay_s: 0.0                # extra delivery delay of that camera's frames

    Documented behaviour of the drawing (``vfdrake draw``) under each fault, with its test
    (closed loop: ``tests/test_diagrams_draw.py``, a 2-dot, 5 cm drawing on the default scenario,
    first contact at 8.8 s; figures measured there; without faults that drawing holds 2 N with
    0.08 N RMS error, lines within 0.4 mm):

    ================  ===========  =========================================================
    fault             behaviour    what happens (measured)
    ================  ===========  =========================================================
    dropped frames    carry on     the grabber repeats the last image and its capture time;
                                   the tracker sees the same capture time and coasts on the
                                   Kalman prediction (8 in a row would lose the track). Read at
                                   15 Hz, a 30 Hz camera misses a read only when both frames
                                   since the last one were dropped (else the read gets the
                                   frame before the dropped one): 20 % in both cameras, 4-8 %
                                   of the reads missed (with the delay and spikes below):
                                   done, lines within 2 mm.
    blinded camera    degrade      a uniform frame (white or black) is never measured (the
                                   tracker rejects it); the track coasts 8 samples, is lost
                                   and not re-acquired. While drawing (2-DOF servo on the
                                   plane) the other camera alone keeps the servo going (no
                                   look-ahead rows): camera 2 white for 1 s: done, lines
                                   within 2.8 mm. In the 3-DOF phases (transport, approach)
                                   one camera is too few rows: the servo holds and the
                                   supervisor stops safely after 8 samples (0.53 s).
    F/T drift         degrade      not detectable by the F/T alone (tared once, before the
                                   transport): along the pen axis (sensor x) the true force
                                   is F_r + drift x (time since the drift began), within
                                   0.1 N (0.5 N/s: 3.4 N after 2.9 s); bounded by the 40 s
                                   phase timeout. Along the default sensor z it does not
                                   enter the contact force at all.
    F/T spikes        carry on     read at the control instant (the default) a spike is seen
                                   whole when a read falls inside it, not at all otherwise
                                   (with ``average_samples`` the read keeps magnitude x
                                   duration / 33 ms of it); the supervisor stops on force
                                   only after 2 samples above the limit (15 N) or 1 above
                                   the hard limit (30 N), and a glitch's decaying tail does
                                   not declare contact in the approach. The force law has no
                                   outlier rejection: 2 spikes/s of 10 N x 30 ms: done,
                                   0.55 N RMS, true force at most 3.4 N.
    board shift       stop safely  45 mm toward the pen: the true force peaks at ~45 N for
                                   ~70 ms and reads 43 N, above the hard limit: safety stop
                                   and retract (a shift reading 15-30 N for one sample only
                                   carries on: the force loop recovers 2 N).
    pen slip          carry on     52 N x 20 ms along the pen slips it 2.2 mm toward its tip
                                   through the pads' friction (35 N: no slip); force peak
                                   3.1 N, 2 N re-found, dot 0.4 mm (the camera tracks the
                                   pen's own marker); the plane estimate is biased by the
                                   slip (its contact rows assume the nominal grasp).
    camera delay      carry on     camera 2's frames 2 frame periods (67 ms) late, tested
                                   with the dropped frames and spikes above; larger delays
                                   are untested (validation allows up to 0.2 s).
    ================  ===========  =========================================================
    """
    #: The board jumps along its normal by this much (m, + = toward the pen) at board_shift_time_s.
    board_shift_m: float = 0.0
    board_shift_time_s: float = -1.0
    #: Probability that a camera frame is dropped, per camera in the order of ``cameras``
    #: ([] = none). Seeded by (scenario.seed, camera, frame index).
    frame_drop_probability: List[float] = dc.field(default_factory=list)
    #: Name of the camera blinded during [blind_start_s, blind_start_s + blind_duration_s) ("" = none).
    blinded_camera: str = ""
    blind_start_s: float = 0.0
    blind_duration_s: float = 0.0
    #: Gray level of the blinded camera's frames (255: saturated white, 0: black).
    blind_gray_level: int = 255
    #: F/T bias drift along the sensor z axis, N/s, from ft_drift_start_s on.
    ft_drift_N_per_s: float = 0.0
    ft_drift_start_s: float = 0.0
    #: F/T spikes in the raw signal along the sensor z: mean rate (1/s, Poisson, seeded),
    #: amplitude (N, random sign) and duration (s) of one rectangular spike.
    ft_spike_rate_per_s: float = 0.0
    ft_spike_magnitude_N: float = 0.0
    ft_spike_duration_s: float = 0.001
    #: Direction of the F/T drift and spikes in the sensor frame S (normalized). Default the
    #: sensor z (the gripper's approach axis); the held pen's axis, along which the drawing
    #: measures its contact force, is the sensor x: [1, 0, 0].
    ft_fault_axis_S: List[float] = dc.field(default_factory=lambda: [0.0, 0.0, 1.0])
    #: Peak of a half-sine force on the pen body along its axis (N, + toward the tip) from
    #: pen_slip_time_s for pen_slip_duration_s: the pen slips in the gripper if it beats the
    #: pads' friction (the slip is Drake's contact).
    pen_slip_force_N: float = 0.0
    pen_slip_time_s: float = 0.0
    pen_slip_duration_s: float = 0.02
    #: The frames of ``delayed_camera`` reach the controller camera_delay_s later (s, a delay
    #: between the two cameras on top of their capture offsets).
    delayed_camera: str = "camera2"
    camera_delay_s: float = 0.0


@dc.dataclass
class Scenario:
    name: str = "default"
    seed: int = 0
    time_step: float = 0.001
    robot: RobotConfig = dc.field(default_factory=RobotConfig)
    cameras: List[CameraConfig] = dc.field(default_factory=lambda: [
        CameraConfig(name="camera1", position=[1.98, -0.35, 2.425], capture_offset_s=0.0),
        CameraConfig(name="camera2", position=[1.98, 0.35, 2.425], capture_offset_s=0.011)])
    image: ImageConfig = dc.field(default_factory=ImageConfig)
    force_sensor: ForceSensorConfig = dc.field(default_factory=ForceSensorConfig)
    whiteboard: WhiteboardConfig = dc.field(default_factory=WhiteboardConfig)
    pen: PenConfig = dc.field(default_factory=PenConfig)
    table: TableConfig = dc.field(default_factory=TableConfig)
    calibration_target: CalibrationTargetConfig = dc.field(default_factory=CalibrationTargetConfig)
    control: ControlConfig = dc.field(default_factory=ControlConfig)
    faults: FaultConfig = dc.field(default_factory=FaultConfig)


def _check(condition, path, field, message):
    if not condition:
        raise ScenarioError(f"{path}: scenario.{field}: {message}")


def _validate_faults(s: Scenario, path):
    """Checks of ``scenario.faults``; each error names its field."""
    f = s.faults
    names = [c.name for c in s.cameras]
    _check(abs(f.board_shift_m) <= 0.1, path, "faults.board_shift_m", "at most 0.1 m")
    _check(len(f.frame_drop_probability) in (0, len(s.cameras)), path, "faults.frame_drop_probability",
           f"needs one probability per camera ({len(s.cameras)}: {names}) or [], got {f.frame_drop_probability}")
    for i, p in enumerate(f.frame_drop_probability):
        _check(0.0 <= p < 1.0, path, f"faults.frame_drop_probability[{i}]", f"must be in [0, 1), got {p}")
    for field in ("blind_start_s", "blind_duration_s", "ft_drift_start_s", "ft_spike_rate_per_s",
                  "ft_spike_magnitude_N", "pen_slip_time_s", "camera_delay_s"):
        value = getattr(f, field)
        _check(math.isfinite(value) and value >= 0.0, path, f"faults.{field}", f"must be >= 0, got {value}")
    _check(f.blinded_camera == "" or f.blinded_camera in names, path, "faults.blinded_camera",
           f"no camera named '{f.blinded_camera}' (cameras: {names}; \"\" for none)")
    _check(not (f.blind_duration_s > 0 and f.blinded_camera == ""), path, "faults.blinded_camera",
           "blind_duration_s > 0 needs the name of the camera to blind")
    _check(0 <= f.blind_gray_level <= 255, path, "faults.blind_gray_level", f"a gray level 0-255, got "
           f"{f.blind_gray_level}")
    _check(math.isfinite(f.ft_drift_N_per_s) and abs(f.ft_drift_N_per_s) <= 10.0, path, "faults.ft_drift_N_per_s",
           f"at most 10 N/s in magnitude, got {f.ft_drift_N_per_s}")
    _check(len(f.ft_fault_axis_S) == 3 and np.linalg.norm(f.ft_fault_axis_S) > 0, path, "faults.ft_fault_axis_S",
           f"needs a nonzero [x, y, z] direction, got {f.ft_fault_axis_S}")
    _check(0.0 < f.ft_spike_duration_s <= 0.1, path, "faults.ft_spike_duration_s",
           f"must be in (0, 0.1] s, got {f.ft_spike_duration_s}")
    _check(0.0 < f.pen_slip_duration_s <= 1.0, path, "faults.pen_slip_duration_s",
           f"must be in (0, 1] s, got {f.pen_slip_duration_s}")
    _check(math.isfinite(f.pen_slip_force_N) and abs(f.pen_slip_force_N) <= 500.0, path, "faults.pen_slip_force_N",
           f"at most 500 N in magnitude, got {f.pen_slip_force_N}")
    _check(f.camera_delay_s == 0.0 or f.delayed_camera in names, path, "faults.delayed_camera",
           f"no camera named '{f.delayed_camera}' (cameras: {names})")
    _check(f.camera_delay_s <= 0.2, path, "faults.camera_delay_s", f"at most 0.2 s, got {f.camera_delay_s}")


#: Margin of the pen's centre from the table top's edge, m (the pen is 0.15 m long).
PEN_TABLE_MARGIN_M = 0.08
#: Height of the pre-grasp point over the table, m (the motion of ``vfdrake scene`` and the grasp).
PEN_APPROACH_HEIGHT_M = 0.12


def _check_pen_on_table_and_in_reach(s: Scenario, path):
    """The pen lies on the table top (``table.center_xy`` and the top of models/table: 1.0 x 1.2 m)
    and the arm reaches the point above it with the gripper pointing down as at the home pose
    (closed-form IK of the nominal arm, :mod:`vfdrake.kinematics`)."""
    from .kinematics import ArmKinematics, UnreachableError
    from .tool_geometry import features
    half = (0.5 - PEN_TABLE_MARGIN_M, 0.6 - PEN_TABLE_MARGIN_M)
    dx, dy = s.pen.x - s.table.center_xy[0], s.pen.y - s.table.center_xy[1]
    _check(abs(dx) <= half[0] and abs(dy) <= half[1], path, "pen.x/pen.y",
           f"the pen at ({s.pen.x:g}, {s.pen.y:g}) m is not on the table top (centre {list(s.table.center_xy)}, "
           f"{2 * half[0]:g} x {2 * half[1]:g} m usable){millimetre_hint(max(abs(s.pen.x), abs(s.pen.y)), 3.0)}")
    X_FG = np.eye(4)
    X_FG[2, 3] = features("gripper")["tool_center_in_sensor_frame"][2]
    arm = ArmKinematics(X_FT=X_FG)
    q_home = np.radians(s.robot.q_initial_deg)
    X_BG = arm.fk_tool(q_home)
    X_BG[:3, 3] = [s.pen.x, s.pen.y, s.table.height + PEN_APPROACH_HEIGHT_M]
    try:
        arm.ik(X_BG, q_home)
    except UnreachableError as error:
        raise ScenarioError(f"{path}: scenario.pen.x/pen.y: the arm cannot reach the pen at ({s.pen.x:g}, "
                            f"{s.pen.y:g}) m (the point {PEN_APPROACH_HEIGHT_M:g} m above it: {one_line(error)})") from None


def validate_scenario(s: Scenario, path="<scenario>"):
    """Semantic checks; raises ScenarioError naming the file and the field."""
    _check(len(s.cameras) in (1, 2), path, "cameras", "one or two cameras")
    for i, c in enumerate(s.cameras):
        _check(16 <= c.width <= 4096 and 16 <= c.height <= 4096, path, f"cameras[{i}] ({c.name}).width/height",
               f"image size {c.width}x{c.height} px: width and height must be 16-4096 pixels")
    check_plausible(s, path)  # per-field ranges first: the relations below assume sane values
    _check(0 < s.time_step <= 0.005, path, "time_step", f"must be in (0, 0.005] s, got {s.time_step}")
    _check(len(s.robot.q_initial_deg) == 6, path, "robot.q_initial_deg", "needs 6 joint angles")
    _check(len(s.robot.draw_ready_tip_xyz) == 3, path, "robot.draw_ready_tip_xyz", "needs [x, y, z] in metres")
    _check(all(math.isfinite(v) for v in s.robot.q_initial_deg), path, "robot.q_initial_deg",
           "contains NaN or inf")
    _check(0.01 <= s.robot.servo_velocity_time_constant_s <= 1.0, path,
           "robot.servo_velocity_time_constant_s", "must be in [0.01, 1] s")
    names = [c.name for c in s.cameras]
    _check(len(set(names)) == len(names), path, "cameras", f"camera names must differ: {names}")
    for i, c in enumerate(s.cameras):
        f = f"cameras[{i}] ({c.name})"
        _check(c.fx > 0 and c.fy > 0, path, f + ".fx/fy", "focal lengths must be positive (pixels)")
        _check(len(c.position) == 3 and len(c.look_at) == 3 and len(c.up) == 3, path,
               f + ".position/look_at/up", "need 3 coordinates each")
        axis = np.subtract(c.look_at, c.position)
        _check(np.linalg.norm(np.cross(axis, c.up)) > 1e-3 * np.linalg.norm(axis) * np.linalg.norm(c.up),
               path, f + ".up", "must not be parallel to the optical axis")
        _check(np.linalg.norm(np.subtract(c.look_at, c.position)) > 0.1, path, f + ".look_at",
               "must be at least 0.1 m from the camera position")
        _check(len(c.principal_point) in (0, 2), path, f + ".principal_point", "needs [u0, v0] or []")
        _check(0 < c.frame_rate_hz <= 240, path, f + ".frame_rate_hz", "must be in (0, 240]")
        _check(0 <= c.capture_offset_s < 1.0 / c.frame_rate_hz, path, f + ".capture_offset_s",
               "must be within one frame period")
    _check(s.image.noise_sigma_gray >= 0, path, "image.noise_sigma_gray", "must be >= 0")
    _check(s.image.features in IMAGE_FEATURES, path, "image.features",
           f"must be one of {', '.join(IMAGE_FEATURES)}, got '{s.image.features}'")
    _check(s.image.projected_centroid_sigma_px >= 0, path, "image.projected_centroid_sigma_px", "must be >= 0 px")
    _check(s.image.projected_edge_margin_px >= 0, path, "image.projected_edge_margin_px", "must be >= 0 px")
    _check(0 < s.image.projected_max_view_angle_deg <= 90, path, "image.projected_max_view_angle_deg",
           "must be in (0, 90] deg")
    fs = s.force_sensor
    _check(len(fs.bias) == 6, path, "force_sensor.bias", "needs 6 values [Fx Fy Fz Mx My Mz]")
    _check(fs.lowpass_cutoff_hz > 0, path, "force_sensor.lowpass_cutoff_hz", "must be > 0 Hz")
    _check(fs.raw_rate_hz >= 2 * fs.lowpass_cutoff_hz, path, "force_sensor.raw_rate_hz",
           "must be at least twice the low-pass cut-off")
    _check(s.time_step <= fs.sample_period_s <= 0.2, path, "force_sensor.sample_period_s",
           "must be between the plant step and 0.2 s")
    wb = s.whiteboard
    _check(abs(wb.p4) < 5.0, path, "whiteboard.p4", f"plane offset {wb.p4:g} m is implausible, expected "
           f"|p4| < 5 m (p4 is metres){millimetre_hint(wb.p4, 5.0)}")
    z_centre = wb.p1 * wb.center_xy[0] + wb.p2 * wb.center_xy[1] + wb.p4
    _check(s.table.height + 0.03 <= z_centre <= s.table.height + 0.6, path, "whiteboard.p4",
           f"the board surface at its centre would be at Z = {z_centre:.3f} m; it must lie 0.03-0.6 m above "
           f"the table top (Z = {s.table.height} m)")
    _check(len(wb.dots) >= 2, path, "whiteboard.dots", "needs at least two dots to draw a line")
    from .vision.board_dots import MAX_MATCHED_DOTS
    _check(len(wb.dots) <= MAX_MATCHED_DOTS, path, "whiteboard.dots",
           f"{len(wb.dots)} dots: the stereo matcher pairs at most {MAX_MATCHED_DOTS} (it scores every assignment)")
    pen = s.pen
    _check(pen.start in ("table", "gripper"), path, "pen.start", f"'table' or 'gripper', got '{pen.start}'")
    if pen.start == "table":
        _check_pen_on_table_and_in_reach(s, path)
    _check(pen.tip_stiffness_N_per_m > 0, path, "pen.tip_stiffness_N_per_m", "must be > 0")
    _validate_faults(s, path)
    _check(s.control.draw_orientation in ("fixed", "normal"), path, "control.draw_orientation",
           f"must be 'fixed' or 'normal', got {s.control.draw_orientation!r}")
    _check(s.control.rate_hz in (15.0, 30.0) or 1 <= s.control.rate_hz <= 100, path, "control.rate_hz",
           "must be in [1, 100] Hz (the thesis: 15 or 30)")


def yaml_error_message(path, error):
    """One line for a YAML syntax error: ``FILE:LINE:COLUMN: YAML syntax error: <problem>``."""
    mark = getattr(error, "problem_mark", None)
    where = f"{path}:{mark.line + 1}:{mark.column + 1}" if mark is not None else f"{path}"
    problem = getattr(error, "problem", None) or str(error)
    context = getattr(error, "context", None)
    context_mark = getattr(error, "context_mark", None)
    if context and context_mark is not None:
        context += f" started at line {context_mark.line + 1}"
    text = f"{where}: YAML syntax error: {problem}" + (f" ({context})" if context else "")
    return " ".join(text.split())


#: Largest plausible distance of a workspace position from the robot base, m (the arm reaches
#: about 1.8 m; the cameras stand about 3 m away). A larger value is named, with a millimetre hint.
PLAUSIBLE_WORKSPACE_M = 6.0


def _check_vector(values, size, path, field, unit, plausible_max=None):
    """``values`` has ``size`` finite entries each at most ``plausible_max`` in magnitude."""
    _check(len(values) == size, path, field, f"needs {size} values ({unit}), got {len(values)}")
    _check(all(math.isfinite(v) for v in values), path, field, f"contains NaN or inf: {list(values)}")
    if plausible_max is not None:
        worst = max(values, key=abs)
        hint = millimetre_hint(worst, plausible_max) if unit == "m" else ""
        _check(abs(worst) <= plausible_max, path, field,
               f"{worst:g} {unit} is implausible, expected magnitudes up to {plausible_max:g} {unit}{hint}")


def _check_range(value, low, high, path, field, unit, hint=""):
    """``low <= value <= high`` (finite); the message gives the expected range and unit."""
    ok = math.isfinite(value) and low <= value <= high
    _check(ok, path, field, f"must be in [{low:g}, {high:g}] {unit}, got {value:g}{hint}")


def check_plausible(s: Scenario, path="<scenario>"):
    """Plausible ranges per field: NaN/inf, wrong sizes and wrong units (mm for m, degrees for
    slopes, metres for pixel focal lengths) are named with the field and what was expected."""
    from .kinematics import ArmKinematics
    _check(bool(s.name.strip()), path, "name", "must not be empty")
    _check(0 <= s.seed < 2 ** 32, path, "seed", f"must be in [0, 2^32) (a numpy seed), got {s.seed}")
    _check_vector(s.robot.q_initial_deg, 6, path, "robot.q_initial_deg", "deg")
    largest = max(abs(q) for q in s.robot.q_initial_deg)
    _check(not 0 < largest <= math.pi, path, "robot.q_initial_deg",
           f"every joint within {largest:.3g} deg of zero looks like radians (this field is degrees: "
           f"{[round(math.degrees(q), 1) for q in s.robot.q_initial_deg]} if they were radians)")
    arm = ArmKinematics()
    lower, upper = np.degrees(arm.q_lower), np.degrees(arm.q_upper)
    for j, q in enumerate(s.robot.q_initial_deg):
        _check(lower[j] <= q <= upper[j], path, f"robot.q_initial_deg[{j}]",
               f"joint {j + 1} at {q:g} deg is outside its limits [{lower[j]:g}, {upper[j]:g}] deg")
    _check_vector(s.robot.draw_ready_tip_xyz, 3, path, "robot.draw_ready_tip_xyz", "m", PLAUSIBLE_WORKSPACE_M)
    _check_range(s.robot.servo_position_gain, 0.0, 100.0, path, "robot.servo_position_gain", "1/s")
    _check(s.robot.servo_position_gain > 0, path, "robot.servo_position_gain", "must be > 0 1/s")
    for field in ("joint_pd_stiffness", "gripper_pd_stiffness", "gripper_pd_damping"):
        value = getattr(s.robot, field)
        _check(math.isfinite(value) and value > 0, path, f"robot.{field}", f"must be > 0, got {value:g}")
    for i, c in enumerate(s.cameras):
        f = f"cameras[{i}] ({c.name})"
        _check(bool(c.name.strip()), path, f"cameras[{i}].name", "must not be empty")
        for name in ("fx", "fy"):
            value = getattr(c, name)
            hint = (" (fx/fy are focal lengths in pixels, f / pixel pitch; the thesis's cameras have about 816 "
                    "and 854; did you give the focal length in metres or millimetres?)" if 0 < value < 10 else "")
            _check_range(value, 10.0, 100000.0, path, f"{f}.{name}", "px", hint)
        if len(c.principal_point) == 2:
            u0, v0 = c.principal_point
            _check(math.isfinite(u0) and math.isfinite(v0) and 0 <= u0 <= c.width and 0 <= v0 <= c.height,
                   path, f + ".principal_point", f"[{u0:g}, {v0:g}] px lies outside the {c.width}x{c.height} image")
        _check_vector(c.position, 3, path, f + ".position", "m", PLAUSIBLE_WORKSPACE_M)
        _check_vector(c.look_at, 3, path, f + ".look_at", "m", PLAUSIBLE_WORKSPACE_M)
        _check_vector(c.up, 3, path, f + ".up", "(direction)")
        _check(np.linalg.norm(c.up) > 1e-9, path, f + ".up", "must not be the zero vector")
    _check_range(s.image.noise_sigma_gray, 0.0, 128.0, path, "image.noise_sigma_gray", "gray levels")
    _check_range(s.image.blur_sigma_px, 0.0, 20.0, path, "image.blur_sigma_px", "px")
    fs = s.force_sensor
    _check_range(fs.noise_std_N, 0.0, 100.0, path, "force_sensor.noise_std_N", "N")
    _check_range(fs.noise_std_Nm, 0.0, 10.0, path, "force_sensor.noise_std_Nm", "N m")
    _check_vector(fs.bias, 6, path, "force_sensor.bias", "N and N m", 1000.0)
    _check_range(fs.bias_drift_N_per_s, -10.0, 10.0, path, "force_sensor.bias_drift_N_per_s", "N/s")
    _check(math.isfinite(fs.tare_time_s), path, "force_sensor.tare_time_s", "must be finite (negative: never)")
    wb = s.whiteboard
    for name in ("p1", "p2"):
        value = getattr(wb, name)
        hint = ""
        if 0.5 <= abs(value) <= 27.0:
            hint = (f"; {name} is the slope dZ/d{'X' if name == 'p1' else 'Y'} (dimensionless); if {value:g} is a "
                    f"tilt in degrees, the slope is {math.tan(math.radians(value)):.4f}")
        _check(abs(value) < 0.5, path, f"whiteboard.{name}",
               f"slope {value:g} is above 0.5 (about 27 degrees), which is not supported{hint}")
    _check_vector(wb.center_xy, 2, path, "whiteboard.center_xy", "m", PLAUSIBLE_WORKSPACE_M)
    _check_range(wb.yaw_deg, -360.0, 360.0, path, "whiteboard.yaw_deg", "deg")
    _check_range(wb.dot_radius, 0.001, 0.05, path, "whiteboard.dot_radius", "m", millimetre_hint(wb.dot_radius, 0.05))
    _check_vector(wb.half_size, 2, path, "whiteboard.half_size", "m", 2.0)
    _check(min(wb.half_size) > 0, path, "whiteboard.half_size", f"must be positive, got {wb.half_size}")
    _check(math.isfinite(wb.tilt_stiffness_Nm_per_rad) and (wb.tilt_stiffness_Nm_per_rad == 0.0
                                                           or wb.tilt_stiffness_Nm_per_rad >= 10.0),
           path, "whiteboard.tilt_stiffness_Nm_per_rad",
           f"must be 0 (a rigid board) or >= 10 N m/rad (softer tips over under the pen), "
           f"got {wb.tilt_stiffness_Nm_per_rad:g}")
    _check(math.isfinite(wb.tilt_damping_Nms_per_rad) and wb.tilt_damping_Nms_per_rad >= 0.0, path,
           "whiteboard.tilt_damping_Nms_per_rad", f"must be >= 0, got {wb.tilt_damping_Nms_per_rad:g}")
    _check_vector(wb.support_xy, 2, path, "whiteboard.support_xy", "m", 2.0)
    _check(abs(wb.support_xy[0]) <= wb.half_size[0] and abs(wb.support_xy[1]) <= wb.half_size[1], path,
           "whiteboard.support_xy", f"({wb.support_xy[0]:g}, {wb.support_xy[1]:g}) lies off the board "
           f"(board coordinates are metres from its centre)")
    for j, d in enumerate(wb.dots):
        _check(math.isfinite(d.x) and math.isfinite(d.y), path, f"whiteboard.dots[{j}]", "contains NaN or inf")
        _check(abs(d.x) + wb.dot_radius < wb.half_size[0] and abs(d.y) + wb.dot_radius < wb.half_size[1],
               path, f"whiteboard.dots[{j}]", f"({d.x:g}, {d.y:g}) lies off the {2 * wb.half_size[0]:g} x "
               f"{2 * wb.half_size[1]:g} m board (board coordinates are metres from its centre)"
               f"{millimetre_hint(max(abs(d.x), abs(d.y)), min(wb.half_size))}")
        if j > 0:
            gap = math.hypot(d.x - wb.dots[j - 1].x, d.y - wb.dots[j - 1].y)
            _check(gap > 2 * wb.dot_radius, path, f"whiteboard.dots[{j}]",
                   f"lies {gap:.4f} m from dots[{j - 1}]; a line needs dots more than two radii "
                   f"({2 * wb.dot_radius:g} m) apart")
    pen = s.pen
    for name in ("x", "y"):
        value = getattr(pen, name)
        _check(abs(value) <= PLAUSIBLE_WORKSPACE_M, path, f"pen.{name}",
               f"{value:g} m is implausible, expected up to {PLAUSIBLE_WORKSPACE_M:g} m from the robot base"
               f"{millimetre_hint(value, PLAUSIBLE_WORKSPACE_M)}")
    _check_range(pen.yaw_deg, -360.0, 360.0, path, "pen.yaw_deg", "deg")
    _check_range(pen.tip_stiffness_N_per_m, 1.0, 1.0e6, path, "pen.tip_stiffness_N_per_m", "N/m")
    _check_vector(s.table.center_xy, 2, path, "table.center_xy", "m", PLAUSIBLE_WORKSPACE_M)
    _check_range(s.table.height, 0.2, 1.5, path, "table.height", "m", millimetre_hint(s.table.height, 1.5))
    _check_imperfections(s, path)
    ct = s.calibration_target
    _check_vector(ct.rpy_deg_GT, 3, path, "calibration_target.rpy_deg_GT", "deg", 360.0)
    _check_vector(ct.xyz_GT, 3, path, "calibration_target.xyz_GT", "m", 0.5)
    _check_range(s.control.T_rob_s, 0.001, 1.0, path, "control.T_rob_s", "s")
    _check_range(s.control.servo_dead_time_s, 0.0, 0.2, path, "control.servo_dead_time_s", "s")
    _check_range(s.control.force_gain_m_per_Ns, 1e-4, 0.1, path, "control.force_gain_m_per_Ns", "m/(N s)")
    _check_range(s.control.approach_speed_m_per_s, 1e-4, 0.1, path, "control.approach_speed_m_per_s", "m/s",
                 millimetre_hint(s.control.approach_speed_m_per_s, 0.1))
    _check(s.control.force_law in FORCE_LAW_CHOICES, path, "control.force_law",
           f"one of {list(FORCE_LAW_CHOICES)}, got {s.control.force_law!r}")
    _check_range(s.control.impedance_stiffness_N_per_m, 0.0, 1.0e5, path, "control.impedance_stiffness_N_per_m", "N/m")
    _check_range(s.control.impedance_damping_Ns_per_m, 1.0, 1.0e5, path, "control.impedance_damping_Ns_per_m",
                 "N s/m")
    _check_range(s.control.impedance_inertia_kg, 0.0, 1.0e4, path, "control.impedance_inertia_kg", "kg")


def _check_optional_vector(values, size, path, field, unit, plausible_max, minimum=None):
    """An empty list (off) or ``size`` finite values, each at most ``plausible_max`` (and >= minimum)."""
    if len(values) == 0:
        return
    _check_vector(values, size, path, field, unit, plausible_max)
    if minimum is not None:
        _check(min(values) >= minimum, path, field, f"must be >= {minimum:g} {unit}, got {list(values)}")


def _check_imperfections(s: Scenario, path):
    """Ranges of the station's imperfections (servo, kinematics, cameras, sensor, grasp)."""
    r = s.robot
    _check_range(r.servo_delay_s, 0.0, 0.2, path, "robot.servo_delay_s", "s")
    _check_range(r.servo_sample_period_s, 0.0, 0.05, path, "robot.servo_sample_period_s", "s")
    steps = r.servo_sample_period_s / s.time_step
    _check(r.servo_sample_period_s == 0.0 or (steps >= 1.0 - 1e-9 and abs(steps - round(steps)) < 1e-6), path,
           "robot.servo_sample_period_s", f"must be 0 or a whole number of plant steps ({s.time_step:g} s), "
           f"got {r.servo_sample_period_s:g} s")
    _check_optional_vector(r.joint_speed_limit_deg_s, 6, path, "robot.joint_speed_limit_deg_s", "deg/s", 2000.0, 1.0)
    _check_optional_vector(r.joint_acceleration_limit_deg_s2, 6, path, "robot.joint_acceleration_limit_deg_s2",
                           "deg/s^2", 1e5, 1.0)
    _check_optional_vector(r.joint_coulomb_friction_Nm, 6, path, "robot.joint_coulomb_friction_Nm", "N m", 1000.0, 0.0)
    _check_optional_vector(r.joint_viscous_friction_Nms, 6, path, "robot.joint_viscous_friction_Nms", "N m s/rad",
                           1000.0, 0.0)
    _check_optional_vector(r.link_length_error_m, 5, path, "robot.link_length_error_m", "m", 0.02)
    _check_optional_vector(r.joint_offset_error_deg, 6, path, "robot.joint_offset_error_deg", "deg", 2.0)
    for i, c in enumerate(s.cameras):
        f = f"cameras[{i}] ({c.name})"
        _check(len(c.distortion) <= 5, path, f + ".distortion", "at most 5 coefficients [k1, k2, p1, p2, k3]")
        _check(all(math.isfinite(v) for v in c.distortion), path, f + ".distortion", "contains NaN or inf")
        _check(all(abs(v) <= 2.0 for v in c.distortion[:2]) and all(abs(v) <= 0.05 for v in c.distortion[2:4])
               and all(abs(v) <= 5.0 for v in c.distortion[4:]), path, f + ".distortion",
               f"{list(c.distortion)} is implausible (|k1|, |k2| <= 2, |p1|, |p2| <= 0.05, |k3| <= 5)")
        _check_range(c.capture_jitter_s, 0.0, 0.5 / c.frame_rate_hz, path, f + ".capture_jitter_s", "s")
    _check_range(s.image.full_well_electrons, 0.0, 1e7, path, "image.full_well_electrons", "electrons")
    _check(s.image.full_well_electrons == 0.0 or s.image.full_well_electrons >= 100.0, path,
           "image.full_well_electrons", "must be 0 (no shot noise) or at least 100 electrons")
    _check_range(s.image.read_noise_gray, 0.0, 64.0, path, "image.read_noise_gray", "gray levels")
    _check_optional_vector(s.pen.grasp_offset_m, 3, path, "pen.grasp_offset_m", "m", 0.02)
    _check_range(s.pen.grasp_offset_deg, -10.0, 10.0, path, "pen.grasp_offset_deg", "deg")
    _check(s.control.pen_stiffness_N_per_m == 0.0 or 1.0 <= s.control.pen_stiffness_N_per_m <= 1e6, path,
           "control.pen_stiffness_N_per_m", "must be 0 (the plant's) or in [1, 1e6] N/m")


def load_scenario(path=None) -> Scenario:
    """Load and validate a scenario YAML file (default: models/scenarios/default.yaml).

    Raises
    ------
    ScenarioError
        For a missing file, an unknown or mistyped key (named), or an invalid value (named).
    """
    from pydrake.common.yaml import yaml_load_typed
    import yaml
    path = Path(path) if path is not None else default_scenario_path()
    if not path.is_file():
        raise ScenarioError(f"scenario file not found: {path}")
    try:
        raw = yaml.safe_load(path.read_text())
    except yaml.YAMLError as error:
        raise ScenarioError(yaml_error_message(path, error)) from None
    except (OSError, UnicodeDecodeError) as error:
        raise ScenarioError(f"{path}: cannot read the scenario file ({error})") from None
    if not isinstance(raw, dict) or "scenario" not in raw:
        raise ScenarioError(f"{path}: the file must have one top-level key 'scenario'")
    unknown = set(raw) - {"scenario"}
    if unknown:
        raise ScenarioError(f"{path}: unknown top-level key(s) {sorted(unknown)}; only 'scenario' is allowed")
    _check_raw(raw["scenario"], Scenario, "scenario", path)
    try:
        scenario = yaml_load_typed(schema=Scenario, filename=str(path), child_name="scenario")
    except (RuntimeError, ValueError, TypeError) as error:
        raise ScenarioError(f"{path}: {error}") from None
    for field, rel in [("robot.model", scenario.robot.model), ("robot.gripper_model", scenario.robot.gripper_model),
                       ("whiteboard.model", scenario.whiteboard.model), ("pen.model", scenario.pen.model),
                       ("table.model", scenario.table.model),
                       ("calibration_target.model", scenario.calibration_target.model)]:
        check_model_path(rel, f"{path}: scenario.{field}")
    validate_scenario(scenario, path)
    return scenario


#: Suffixes of the model files a scenario may name (Drake's parser reads SDFormat and URDF).
MODEL_SUFFIXES = (".sdf", ".urdf")


def model_folders():
    """The folders model files may come from: ``models/`` and the folders listed in
    ``$VFDRAKE_MODEL_DIRS`` (separated like PATH), resolved."""
    import os
    folders = [models_dir().resolve()]
    for entry in os.environ.get("VFDRAKE_MODEL_DIRS", "").split(os.pathsep):
        if entry.strip():
            folders.append(Path(entry).expanduser().resolve())
    return folders


def check_model_path(rel, where) -> Path:
    """A scenario's model file: an ``.sdf`` or ``.urdf`` file under ``models/`` (relative paths
    resolve there) or under a folder of ``$VFDRAKE_MODEL_DIRS``; never any other file.

    Raises
    ------
    ScenarioError
        Naming ``where`` (file and field) and the rule.
    """
    path = resolve_model_path(rel).resolve()
    if path.suffix.lower() not in MODEL_SUFFIXES:
        raise ScenarioError(f"{where}: {rel!r} is not a model file (expected {' or '.join(MODEL_SUFFIXES)})")
    folders = model_folders()
    if not any(path.is_relative_to(folder) for folder in folders):
        raise ScenarioError(f"{where}: {rel!r} is outside the model folders ({', '.join(map(str, folders))}); "
                            "put the model under models/ or name its folder in VFDRAKE_MODEL_DIRS")
    if not path.is_file():
        raise ScenarioError(f"{where}: model file not found: {path}")
    return path


#: A number in any float form YAML readers disagree on (1e-3, +2E5, .5e1).
_FLOAT_TEXT = re.compile(r"[-+]?(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?")


def _check_raw(value, schema, where, path):
    """Walk raw YAML against the dataclass schema; name unknown keys and mistyped values."""
    import difflib
    import typing
    if dc.is_dataclass(schema):
        if value is None:
            return
        if not isinstance(value, dict):
            raise ScenarioError(f"{path}: {where}: expected a mapping of fields, got {value!r}")
        fields = {f.name: f for f in dc.fields(schema)}
        for key, item in value.items():
            if key not in fields:
                close = difflib.get_close_matches(str(key), fields, n=1)
                hint = f" (did you mean '{close[0]}'?)" if close else ""
                raise ScenarioError(f"{path}: unknown key '{where}.{key}'{hint}; known keys: "
                                    f"{', '.join(fields)}")
            _check_raw(item, fields[key].type, f"{where}.{key}", path)
        return
    origin = typing.get_origin(schema)
    if origin in (list, List):
        if not isinstance(value, list):
            raise ScenarioError(f"{path}: {where}: expected a list, got {value!r}")
        (item_type,) = typing.get_args(schema)
        for i, item in enumerate(value):
            _check_raw(item, item_type, f"{where}[{i}]", path)
        return
    if schema is float:
        if isinstance(value, str) and _FLOAT_TEXT.fullmatch(value.strip()):
            value = float(value)     # YAML 1.1 reads 1e-3 (no dot) as a string; Drake's loader reads a number
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ScenarioError(f"{path}: {where}: expected a number, got {value!r}")
        if not math.isfinite(value):
            raise ScenarioError(f"{path}: {where}: expected a finite number, got {value!r}")
    elif schema is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ScenarioError(f"{path}: {where}: expected an integer, got {value!r}")
    elif schema is bool:
        if not isinstance(value, bool):
            raise ScenarioError(f"{path}: {where}: expected true or false, got {value!r}")
    elif schema is str:
        if not isinstance(value, str):
            raise ScenarioError(f"{path}: {where}: expected a string, got {value!r}")


def resolve_model_path(rel) -> Path:
    """A model path relative to models/ (or absolute)."""
    p = Path(rel)
    return p if p.is_absolute() else models_dir() / p


def save_scenario(scenario: Scenario, path):
    """Write the resolved scenario (every field) as YAML."""
    from pydrake.common.yaml import yaml_dump_typed
    text = yaml_dump_typed(scenario, child_name="scenario")
    Path(path).write_text(text)


def with_features(scenario, features):
    """The scenario with ``image.features`` set (``"rendered"`` or ``"projected"``); None: as it is."""
    if features is None:
        return scenario
    if features not in IMAGE_FEATURES:
        raise ScenarioError(f"image.features must be one of {', '.join(IMAGE_FEATURES)}, got '{features}'")
    return dc.replace(scenario, image=dc.replace(scenario.image, features=str(features)))


def plane_pose(p1, p2, p4, center_xy, yaw_deg=0.0):
    """Pose X_WBoard (4, 4) of the board surface frame for the plane Z = p1 X + p2 Y + p4.

    Origin at (cx, cy, Z(cx, cy)); +z is the upward unit normal (-p1, -p2, 1)/norm; +x is the
    world x axis projected on the plane, then turned by ``yaw_deg`` about the normal.
    """
    n = np.array([-p1, -p2, 1.0])
    n /= np.linalg.norm(n)
    x = np.array([1.0, 0.0, 0.0]) - n[0] * n
    x /= np.linalg.norm(x)
    y = np.cross(n, x)
    c, s = math.cos(math.radians(yaw_deg)), math.sin(math.radians(yaw_deg))
    x, y = c * x + s * y, -s * x + c * y
    X = np.eye(4)
    X[:3, :3] = np.column_stack([x, y, n])
    cx, cy = center_xy
    X[:3, 3] = [cx, cy, p1 * cx + p2 * cy + p4]
    return X


def camera_pose(position, look_at, up=(0.0, 0.0, 1.0)):
    """Camera pose X_WC (4, 4): +z toward ``look_at``, +x (image right) = z x up, +y image down."""
    p = np.asarray(position, dtype=float)
    z = np.asarray(look_at, dtype=float) - p
    z /= np.linalg.norm(z)
    x = np.cross(z, np.asarray(up, dtype=float))
    if np.linalg.norm(x) < 1e-6:
        raise ScenarioError(f"camera up vector {list(up)} is parallel to the optical axis")
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    X = np.eye(4)
    X[:3, :3] = np.column_stack([x, y, z])
    X[:3, 3] = p
    return X


def camera_intrinsics_and_pose(camera):
    """The true intrinsics K and pose X_WC of a scenario camera: the one rule every user of a camera applies.

    Parameters
    ----------
    camera : CameraConfig
        ``fx``, ``fy`` (px), ``principal_point`` ([u0, v0] px, OpenCV convention; ``[]`` = the image
        centre ((width - 1) / 2, (height - 1) / 2)), ``position``, ``look_at``, ``up`` (m, world).

    Returns
    -------
    K : numpy.ndarray, shape (3, 3)
        ``[[fx, 0, u0], [0, fy, v0], [0, 0, 1]]`` in the OpenCV pixel convention (pixel centres at
        integers; Drake's ``CameraInfo`` takes ``(u0 + 0.5, v0 + 0.5)``, DESIGN.md section 2). No skew.
    X_WC : numpy.ndarray, shape (4, 4)
        Camera pose in the world (= robot base) frame, :func:`camera_pose`: +z the optical axis
        toward ``look_at``, +x image right, +y image down.
    """
    if camera.principal_point:
        u0, v0 = (float(v) for v in camera.principal_point)
    else:
        u0, v0 = (camera.width - 1) / 2, (camera.height - 1) / 2
    K = np.array([[float(camera.fx), 0.0, u0], [0.0, float(camera.fy), v0], [0.0, 0.0, 1.0]])
    return K, camera_pose(camera.position, camera.look_at, camera.up)
