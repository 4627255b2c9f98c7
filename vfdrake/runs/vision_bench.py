"""Vision benchmarks of issue 4 on images RENDERED by the Drake station (``vfdrake bench vision``).

This run builds the station (:func:`vfdrake.station.build_station`), poses its bodies, renders its
cameras and, for the tracking figures, simulates a scripted arm motion with the
:class:`vfdrake.systems.feature_tracker.FeatureTracker` in the loop. Ground truth (the true dot
centres) comes from the plant's body poses projected with the TRUE camera parameters
(``station.camera_K``, ``station.camera_poses``); the vision code under test
(:mod:`vfdrake.vision`) only sees pixels.

Figures (keys of :func:`run_rendered_vision_benchmarks`):

* speed - :func:`vfdrake.vision.bench.extraction_speed` on a rendered 320 x 240 frame (camera 1,
  arm at home, the scenario's noise; the gripper's four dots, windows within +-2 px of the true
  centres, the tracker's settings): the batched extraction, the per-window reference and the
  full-frame OpenCV pass, interleaved on that same frame in this run;
* centroid accuracy - :func:`centroid_errors_rendered`: every visible gripper, pen and board dot
  in both cameras over varied arm (and pen) poses, noise-free and with gray-level noise
  sigma = 2 added the way the station's camera capture adds it
  (:func:`vfdrake.vision.image_noise.add_image_noise` with ``fast=True``);
* tracking - :func:`tracking_rendered`: the FeatureTracker (four gripper dots, both cameras,
  15 x 15 windows) during a scripted tool motion at 0.2 m/s, at 15 Hz and 30 Hz, Kalman
  prediction against "previous position", for the thesis's eq. 2.35 (``kalman_*``) and for
  its exact zero-order-hold discretisation (``kalman_*_zoh``) side by side in one simulation;
* grasp end point - :func:`grasp_reference_rendered`: y_r of the gripper dots in the aligned grasp
  pose above the pen, from the rendered pen dots, against their true projection, for every
  method of :data:`~vfdrake.vision.grasp_methods.GRASP_METHODS`; the issue-4 keys report
  :data:`~vfdrake.vision.grasp_methods.RECOMMENDED_GRASP_METHOD` (see
  :mod:`vfdrake.vision.grasp_spec` for why).

The whole set takes ~12 s on one core (``vfdrake bench vision``: :func:`vfdrake.runs.bench.run_vision_bench`).
"""
from __future__ import annotations

import dataclasses as dc
import math
import time

import cv2
import numpy as np

from ..camera import project_points
from ..geometry import make_pose, rotation_from_rotvec, transform_points
from ..vision.dots import DEFAULT_THRESHOLD, DEFAULT_WEIGHTING, DEFAULT_WINDOW, extract_dots
from ..vision.grasp_methods import GRASP_METHODS, RECOMMENDED_GRASP_METHOD, grasp_y_r
from ..vision.kalman import KalmanParameters

__all__ = [
    "RenderedScene", "random_tool_poses", "centroid_errors_rendered", "DEFAULT_TRACKING_LEGS",
    "scripted_tool_motion", "tracking_rendered", "pen_poses_on_table", "grasp_reference_rendered",
    "run_rendered_vision_benchmarks",
]


class RenderedScene:
    """A station with cameras and one context in which bodies are posed and cameras rendered.

    No simulation: :meth:`set_arm` / :meth:`set_pen` write the plant's positions and
    :meth:`gray` evaluates the camera's colour port (rendering on demand) and converts it to
    gray as the station's ``CameraCapture`` does (``cv2.cvtColor`` RGBA -> gray, the lens's
    remap of the margin-enlarged render when the camera has a distortion
    (:mod:`vfdrake.vision.lens`), then :func:`~vfdrake.vision.image_noise.add_image_noise`
    (``fast=True``) when ``noise_sigma`` > 0). :meth:`project` gives the true pixels in those
    images: the pinhole projection through the camera's lens model.
    """

    def __init__(self, scenario=None, station=None):
        from ..scenario import load_scenario
        from ..station import build_station

        if station is None:
            scenario = load_scenario() if scenario is None else scenario
            station = build_station(scenario)
        self.station = station
        self.scenario = station.scenario
        self.context = station.diagram.CreateDefaultContext()      # the scenario's initial state
        self.plant = station.plant
        self.plant_context = self.plant.GetMyMutableContextFromRoot(self.context)
        self._sensors = [station.diagram.GetSubsystemByName(f"{name}_sensor") for name in station.names]
        self._gripper_base = self.plant.GetBodyByName("gripper_base", station.gripper)
        self._pen_body = self.plant.GetBodyByName("pen_body", station.pen)
        from ..tool_geometry import features, pen_dots_P
        self.gripper_dots_S = np.asarray(features("gripper")["dots_in_sensor_frame"], dtype=float)
        self.gripper_dot_radius = float(features("gripper")["dot_radius"])
        self.pen_dots_P = pen_dots_P()
        self.pen_dot_radius = float(features("pen")["dot_radius"])
        wb = self.scenario.whiteboard
        self.board_dots_W = transform_points(station.X_WBoard, [[d.x, d.y, 0.0] for d in wb.dots])
        self.board_dot_radius = float(wb.dot_radius)
        from ..camera import distortion_coefficients, has_distortion
        from ..vision.lens import lens_remap, render_margin_px
        self.distortion = [distortion_coefficients(c.distortion) for c in self.scenario.cameras]
        self._margins, self._remaps = [], []
        for c, K, dist in zip(self.scenario.cameras, station.camera_K, self.distortion):
            lens = has_distortion(dist)
            margin = render_margin_px(K, dist, (c.width, c.height)) if lens else (0, 0)
            self._margins.append(margin)
            self._remaps.append(lens_remap(K, dist, (c.width, c.height), margin) if lens else None)

    @property
    def num_cameras(self):
        return len(self._sensors)

    def set_arm(self, q):
        """Arm joint angles q (6,) rad."""
        self.plant.SetPositions(self.plant_context, self.station.arm, np.asarray(q, dtype=float))

    def set_pen(self, X_WP):
        """Pen pose X_WP (4, 4)."""
        from pydrake.math import RigidTransform
        self.plant.SetFreeBodyPose(self.plant_context, self._pen_body, RigidTransform(np.asarray(X_WP, float)))

    def X_WS(self):
        """Gripper base (sensor frame S) pose (4, 4)."""
        return self.plant.EvalBodyPoseInWorld(self.plant_context, self._gripper_base).GetAsMatrix4()

    def X_WP(self):
        """Pen body pose (4, 4)."""
        return self.plant.EvalBodyPoseInWorld(self.plant_context, self._pen_body).GetAsMatrix4()

    def dots_W(self):
        """Ground-truth dot centres {group: ((N, 3) world points, radius m)}."""
        return {"gripper": (transform_points(self.X_WS(), self.gripper_dots_S), self.gripper_dot_radius),
                "pen": (transform_points(self.X_WP(), self.pen_dots_P), self.pen_dot_radius),
                "board": (self.board_dots_W, self.board_dot_radius)}

    def project(self, camera, p_W, return_depth=False):
        """True projection (OpenCV pixels) of world points into ``camera`` (0-based) as its
        images show them (through the lens model, if any)."""
        return project_points(self.station.camera_K[camera], self.station.camera_poses[camera], p_W,
                              dist=self.distortion[camera], return_depth=return_depth)

    def gray(self, camera, noise_sigma=0.0, rng=None):
        """Rendered gray image (H, W) uint8 of ``camera`` (0-based), optionally with noise."""
        from ..vision.image_noise import add_image_noise
        from ..vision.lens import apply_lens
        color = self.station.diagram.GetOutputPort(f"truth_camera{camera + 1}_color").Eval(self.context)
        gray = cv2.cvtColor(np.asarray(color.data), cv2.COLOR_RGBA2GRAY)
        if self._remaps[camera] is not None:
            gray = np.clip(np.rint(apply_lens(gray.astype(np.float32), self._remaps[camera])), 0, 255).astype(np.uint8)
        if noise_sigma > 0:
            gray = add_image_noise(gray, float(noise_sigma), np.random.default_rng(rng), fast=True)
        return gray

    def depth(self, camera):
        """Rendered depth image (H, W) float32, metres along the optical axis, in the camera's
        image (through the lens's remap, bilinear, if any)."""
        sensor = self._sensors[camera]
        sensor_context = sensor.GetMyContextFromRoot(self.context)
        depth = np.asarray(sensor.depth_image_32F_output_port().Eval(sensor_context).data)[:, :, 0].copy()
        remap = self._remaps[camera]
        if remap is not None:
            depth = cv2.remap(depth, remap.map_x, remap.map_y, interpolation=cv2.INTER_LINEAR,
                              borderMode=cv2.BORDER_REPLICATE)
        return depth

    def visible_dots(self, camera, depth=None, margin_px=8.0, depth_tolerance=0.002, separation_px=3.0):
        """True dot centres that are fully visible and isolated in ``camera``.

        A dot counts when its image lies ``margin_px`` inside the image, the rendered depth over
        its disk (pixel centres within the dot radius) is one smooth surface through the dot centre (inverse
        depth, exactly affine in (u, v) for a plane, fitted by least squares; every residual and
        the centre's offset within ``depth_tolerance``: no occluder and no edge of the dotted
        face), and no other dot's footprint comes within ``separation_px``.

        Returns
        -------
        dict {group: (uv (N, 2) true centres, visible (N,) bool, radius_px (N,))}
        """
        depth = self.depth(camera) if depth is None else depth
        height, width = depth.shape
        K = self.station.camera_K[camera]
        out, all_uv, all_r = {}, [], []
        for group, (p_W, radius) in self.dots_W().items():
            uv, Z = self.project(camera, p_W, return_depth=True)
            r_px = K[0, 0] * radius / Z
            ok = (np.isfinite(uv).all(axis=1) & (uv[:, 0] >= margin_px) & (uv[:, 0] <= width - 1 - margin_px)
                  & (uv[:, 1] >= margin_px) & (uv[:, 1] <= height - 1 - margin_px))
            for j in np.flatnonzero(ok):
                ok[j] = _smooth_surface_at(depth, uv[j], r_px[j], Z[j], depth_tolerance)
            out[group] = (uv, ok, r_px)
            all_uv.append(uv)
            all_r.append(r_px)
        all_uv, all_r = np.concatenate(all_uv), np.concatenate(all_r)
        start = 0
        for group, (uv, ok, r_px) in out.items():
            for j in range(len(uv)):
                gap = np.linalg.norm(all_uv - uv[j], axis=1) - all_r - r_px[j]
                gap[start + j] = np.inf
                if np.nanmin(gap) < separation_px:
                    ok[j] = False
            start += len(uv)
        return out


def _smooth_surface_at(depth, uv, reach, Z, tolerance):
    """True when the depth image around ``uv`` (radius ``reach`` px) is one plane through depth Z."""
    v0, v1 = int(math.floor(uv[1] - reach)), int(math.ceil(uv[1] + reach)) + 1
    u0, u1 = int(math.floor(uv[0] - reach)), int(math.ceil(uv[0] + reach)) + 1
    vv, uu = np.mgrid[v0:v1, u0:u1]
    inside = (uu - uv[0]) ** 2 + (vv - uv[1]) ** 2 <= reach ** 2
    d = depth[v0:v1, u0:u1][inside].astype(float)
    if not (np.isfinite(d).all() and (d > 0).all()):
        return False
    A = np.column_stack([np.ones(d.size), uu[inside] - uv[0], vv[inside] - uv[1]])
    coef, *_ = np.linalg.lstsq(A, 1.0 / d, rcond=None)
    fitted = 1.0 / (A @ coef)
    return bool(np.abs(fitted - d).max() <= tolerance and abs(1.0 / coef[0] - Z) <= tolerance)


def random_tool_poses(station, count, rng, position_range=(0.08, 0.08, 0.06), angle_range_deg=10.0,
                      q_reference=None):
    """``count`` joint configurations (K, 6) whose tool poses scatter around the home pose."""
    kin = station.kinematics
    q_home = np.radians(station.scenario.robot.q_initial_deg) if q_reference is None else q_reference
    X_home = kin.fk_tool(q_home)
    poses = []
    while len(poses) < count:
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        R = rotation_from_rotvec(axis * math.radians(rng.uniform(-angle_range_deg, angle_range_deg)))
        X = make_pose(R @ X_home[:3, :3], X_home[:3, 3] + rng.uniform(-1, 1, 3) * np.asarray(position_range))
        try:
            poses.append(kin.ik(X, q_home))
        except ValueError:
            continue
    return np.array(poses)


def centroid_errors_rendered(scene, arm_poses, pen_poses=None, noise_sigma=0.0, noise_draws=1, seed=0,
                             prediction_error_px=2.0, window=DEFAULT_WINDOW, threshold=DEFAULT_THRESHOLD,
                             weighting=None, groups=("gripper", "pen", "board"), blur_sigma_px=0.0):
    """Centroid errors (extracted minus true projected centre, px) on rendered station images.

    Parameters
    ----------
    scene : RenderedScene
    arm_poses : array_like, shape (K, 6)
        Arm configurations, rad.
    pen_poses : sequence of (4, 4), optional
        Pen pose per arm configuration (default: the pen stays where it is).
    noise_sigma : float
        Gray-level noise (station capture model); ``noise_draws`` noisy copies per render.
    blur_sigma_px : float
        Gaussian blur of the noisy copies (station capture model; the scenario's default is 0).
    prediction_error_px : float
        Windows are placed at the true centre plus a uniform error of +- this (px).

    Returns
    -------
    errors : numpy.ndarray, shape (M, 2)
        Errors of the valid extractions.
    groups_of : numpy.ndarray of str, shape (M,)
        Dot group of each error.
    n_invalid : int
        Visible dots that were not extracted.
    n_dots : int
        Visible dots tried (per noise draw).
    """
    from ..vision.image_noise import add_image_noise
    weighting = DEFAULT_WEIGHTING if weighting is None else weighting
    rng = np.random.default_rng(seed)
    errors, labels, n_invalid, n_dots = [], [], 0, 0
    for k, q in enumerate(np.asarray(arm_poses, dtype=float)):
        scene.set_arm(q)
        if pen_poses is not None:
            scene.set_pen(pen_poses[k])
        for camera in range(scene.num_cameras):
            truth = scene.visible_dots(camera)
            clean = scene.gray(camera)
            true_uv = np.concatenate([truth[g][0][truth[g][1]] for g in groups])
            names = np.concatenate([[g] * int(truth[g][1].sum()) for g in groups])
            for _ in range(noise_draws if noise_sigma > 0 else 1):
                gray = (add_image_noise(clean, float(noise_sigma), rng, float(blur_sigma_px), fast=True)
                        if noise_sigma > 0 else clean)
                predicted = true_uv + rng.uniform(-prediction_error_px, prediction_error_px, true_uv.shape)
                result = extract_dots(gray, predicted, window, threshold, weighting,
                                      border_retry_window=2 * window + 1)
                errors.append(result.uv[result.valid] - true_uv[result.valid])
                labels.append(names[result.valid])
                n_invalid += int((~result.valid).sum())
                n_dots += len(true_uv)
    return np.concatenate(errors), np.concatenate(labels), n_invalid, n_dots


# ----------------------------------------------------------------------------- tracking

#: Default scripted tool displacements (m, world frame) for the tracking figures: a closed loop
#: (8 cm away from the cameras, 10 cm sideways while rising 4 cm, back, and down to the start)
#: that keeps the gripper's dots >= 15 px clear of the pen and board dots in both images.
DEFAULT_TRACKING_LEGS = ((-0.08, 0.0, 0.0), (0.0, 0.10, 0.04), (0.08, 0.0, 0.0), (0.0, -0.10, -0.04))


def scripted_tool_motion(station, speed=0.2, legs=DEFAULT_TRACKING_LEGS, blend_s=0.1, hold_s=0.3, dt=0.005):
    """A joint trajectory moving the tool along straight legs at ``speed`` (m/s), orientation fixed.

    The tool velocity is piecewise constant (``speed`` along each leg, at rest for ``hold_s``
    before and after), blended linearly over ``blend_s`` at every change (a moving average),
    which is the kind of command the thesis's screw-to-trajectory block sends; positions are
    its integral (numerical, on a grid 10x finer than ``dt``). Joint positions come from the
    closed-form IK every ``dt`` and are splined (C2 cubic).

    Returns
    -------
    trajectory : pydrake.trajectories.PiecewisePolynomial
        Joint positions (6,), rad; its derivative gives the joint velocity references.
    times : numpy.ndarray, shape (K,)
    p_WG : numpy.ndarray, shape (K, 3)
        Commanded tool positions, m.
    """
    from pydrake.trajectories import PiecewisePolynomial

    kin = station.kinematics
    q_home = np.radians(station.scenario.robot.q_initial_deg)
    X_home = kin.fk_tool(q_home)
    legs = np.asarray(legs, dtype=float)
    durations = np.linalg.norm(legs, axis=1) / speed
    edges = hold_s + np.concatenate([[0.0], np.cumsum(durations)])
    total = edges[-1] + hold_s
    times = np.arange(0.0, total + 0.5 * dt, dt)

    def velocity_steps(t):
        v = np.zeros((len(t), 3))
        for leg, (t0, t1) in zip(legs, zip(edges[:-1], edges[1:])):
            v[(t >= t0) & (t < t1)] = leg / (t1 - t0)
        return v

    # Moving average of the step velocity over blend_s: integrate the steps on a fine grid.
    fine_dt = dt / 10.0
    fine = np.arange(-blend_s, total + dt, fine_dt)
    p_steps = np.concatenate([np.zeros((1, 3)), np.cumsum(velocity_steps(fine)[:-1] * fine_dt, axis=0)])

    def p_steps_at(t):
        return np.column_stack([np.interp(t, fine, p_steps[:, k]) for k in range(3)])

    # Position of the blended motion: (1 / blend) * integral_{t - blend}^{t} p_steps(s) ds.
    sub = np.linspace(-blend_s, 0.0, 41)
    p = np.mean([p_steps_at(times + s) for s in sub], axis=0)
    p_WG = X_home[:3, 3] + p
    q, q_prev = [], q_home
    for position in p_WG:
        q_prev = kin.ik(make_pose(X_home[:3, :3], position), q_prev)
        q.append(q_prev)
    q = np.array(q)
    trajectory = PiecewisePolynomial.CubicWithContinuousSecondDerivatives(times, q.T, np.zeros(6), np.zeros(6))
    return trajectory, times, p_WG


def _gripper_dots_uv(station, q, dots_S):
    """True image points (C, F, 2) of the gripper dots for joint angles q (FK; X_FS = identity)."""
    p_W = transform_points(station.kinematics.fk(q), dots_S)
    return np.stack([project_points(K, X_WC, p_W) for K, X_WC in zip(station.camera_K, station.camera_poses)])


def tracking_rendered(scenario=None, rates_hz=(15.0, 30.0), speed=0.2, legs=DEFAULT_TRACKING_LEGS,
                      tracker_offset_s=0.015, window=DEFAULT_WINDOW, weighting=None, discretizations=("thesis",)):
    """Track the gripper's four dots in both rendered camera images during a scripted motion.

    One simulation of the station (plant, servo, both cameras with the scenario's image noise)
    follows :func:`scripted_tool_motion`; one :class:`~vfdrake.systems.feature_tracker.FeatureTracker`
    per rate (15 x 15 windows, thesis Kalman parameters, first update ``tracker_offset_s``
    after t = 0 so that each update sees the frames of both cameras captured just before) reads
    the camera image ports. Its ``predicted_image_velocity`` input is J'' rdot: the image
    velocity of the dots under the *commanded* motion (finite differences of the projected
    forward kinematics), taken at the middle of the interval between the frames that the
    update and the next use (the command held over that interval).

    Ground truth: the true projection of the dots at the capture time of each frame used
    (plant state recorded at every capture). The trackers start from the true image positions at
    t = 0 (what full-frame detection gives, to ~0.15 px); the arm rests for the first 0.3 s.

    ``discretizations`` lists the Kalman models run side by side (``KalmanParameters.discretization``);
    the first is reported under the plain rate key, the others under ``(rate_hz, name)``.

    Returns
    -------
    dict {rate_hz: dict}
        ``kalman_rms_px`` (prediction xhat(k|k-1) against the truth of frame k),
        ``previous_rms_px`` (last measured position against the truth of frame k),
        ``n_updates``, ``n_invalid`` (feature-updates without an accepted measurement),
        ``all_tracked`` (every dot accepted in every update in both cameras),
        ``max_image_speed_px_s``; plus key ``"sim"`` with ``sim_seconds``, ``wall_seconds``,
        ``tool_speed_max_m_s``.
    """
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.primitives import TrajectorySource
    from pydrake.trajectories import PiecewisePolynomial

    from ..scenario import load_scenario
    from ..station import add_joint_trajectory_source, build_station, start_simulation
    from ..systems.feature_tracker import FeatureTracker
    from ..tool_geometry import features

    scenario = load_scenario() if scenario is None else scenario
    station = build_station(scenario)
    dots_S = np.asarray(features("gripper")["dots_in_sensor_frame"], dtype=float)
    trajectory, times, p_WG = scripted_tool_motion(station, speed, legs)
    duration = float(times[-1])
    builder = DiagramBuilder()
    builder.AddSystem(station.diagram)
    add_joint_trajectory_source(builder, station, trajectory, "scripted_tool_motion")

    # Commanded image velocity J'' rdot per camera, on the trajectory's grid.
    eps = 1e-3
    uv_plus = np.stack([_gripper_dots_uv(station, trajectory.value(min(t + eps, duration)).ravel(), dots_S)
                        for t in times])
    uv_minus = np.stack([_gripper_dots_uv(station, trajectory.value(max(t - eps, 0.0)).ravel(), dots_S)
                         for t in times])
    span = np.minimum(times + eps, duration) - np.maximum(times - eps, 0.0)
    image_velocity = (uv_plus - uv_minus) / span[:, None, None, None]            # (K, C, F, 2)
    num_cameras, num_features = image_velocity.shape[1], image_velocity.shape[2]
    capture_offsets = [c.capture_offset_s for c in scenario.cameras]
    frame_periods = [1.0 / c.frame_rate_hz for c in scenario.cameras]
    uv0 = _gripper_dots_uv(station, trajectory.value(0.0).ravel(), dots_S)
    trackers = {}
    variants = [(rate, name) for rate in rates_hz for name in discretizations]
    for rate, name in variants:
        key = rate if name == discretizations[0] else (rate, name)
        h = 1.0 / rate
        shifted = np.empty((len(times), num_cameras, num_features, 2))
        for c in range(num_cameras):
            # Frame used at an update at t was captured at t - delay; the command of step k
            # is the commanded image velocity half-way to the next frame used.
            delay = (tracker_offset_s - capture_offsets[c]) % frame_periods[c]
            query = np.clip(times - delay + 0.5 * h, 0.0, duration)
            for f in range(num_features):
                for k in range(2):
                    shifted[:, c, f, k] = np.interp(query, times, image_velocity[:, c, f, k])
        command = builder.AddSystem(TrajectorySource(PiecewisePolynomial.FirstOrderHold(
            times, shifted.reshape(len(times), -1).T)))
        tracker = builder.AddSystem(FeatureTracker(
            num_features, h, initial_positions=uv0, num_cameras=num_cameras, image_type="grey",
            window=window, weighting=weighting, offset=tracker_offset_s,
            kalman=KalmanParameters(period=h, discretization=name)))
        tracker.set_name(f"feature_tracker_{rate:g}hz_{name}")
        for c in range(num_cameras):
            builder.Connect(station.diagram.GetOutputPort(f"camera{c + 1}_image"),
                            tracker.GetInputPort(f"camera{c + 1}_image"))
        builder.Connect(command.get_output_port(), tracker.GetInputPort("predicted_image_velocity"))
        trackers[key] = (tracker, rate)
    simulator, context, station_context = start_simulation(builder.Build(), station)
    plant = station.plant
    plant_context = plant.GetMyContextFromRoot(context)
    gripper_base = plant.GetBodyByName("gripper_base", station.gripper)
    simulator.Initialize()

    # Event grid: every capture (record the truth there, at the capture's jittered time when the
    # scenario gives the camera a capture jitter) and every tracker update (read after).
    captures = [station.diagram.GetSubsystemByName(f"{c.name}_capture") for c in scenario.cameras]
    events = []
    for c in range(num_cameras):
        for frame in range(len(np.arange(capture_offsets[c], duration, frame_periods[c]))):
            events.append((float(captures[c].capture_time_of(frame)), "capture", c))
    for key, (_, rate) in trackers.items():
        for t in np.arange(tracker_offset_s, duration, 1.0 / rate):
            events.append((float(t) + 1e-4, "update", key))
    events.sort(key=lambda e: e[0])
    truth = [dict() for _ in range(num_cameras)]
    logs = {key: [] for key in trackers}
    start = time.perf_counter()
    for t, kind, which in events:
        simulator.AdvanceTo(t)
        if kind == "capture":
            X_WS = plant.EvalBodyPoseInWorld(plant_context, gripper_base).GetAsMatrix4()
            p_W = transform_points(X_WS, dots_S)
            truth[which][round(t, 6)] = project_points(station.camera_K[which], station.camera_poses[which], p_W)
            continue
        tracker = trackers[which][0]
        tracker_context = tracker.GetMyContextFromRoot(context)
        capture_times = [round(float(station.diagram.GetOutputPort(f"camera{c + 1}_capture_time")
                                     .Eval(station_context)[0]), 6) for c in range(num_cameras)]
        logs[which].append({
            "truth": np.concatenate([truth[c][capture_times[c]] for c in range(num_cameras)]),
            "measured": tracker.GetOutputPort("feature_positions").Eval(tracker_context).reshape(-1, 2).copy(),
            "valid": tracker.GetOutputPort("feature_valid").Eval(tracker_context) > 0.5,
            "predicted": tracker.GetOutputPort("predicted_feature_positions").Eval(tracker_context)
            .reshape(-1, 2).copy()})
    wall = time.perf_counter() - start
    speeds = np.linalg.norm(np.diff(p_WG, axis=0), axis=1) / np.diff(times)
    others = [transform_points(plant.EvalBodyPoseInWorld(plant_context, plant.GetBodyByName("pen_body", station.pen))
                               .GetAsMatrix4(), features("pen")["dots_top_face"]),
              transform_points(station.X_WBoard, [[d.x, d.y, 0.0] for d in scenario.whiteboard.dots])]
    clearance = np.inf
    for c in range(num_cameras):
        other_uv = project_points(station.camera_K[c], station.camera_poses[c], np.concatenate(others))
        for uv in truth[c].values():
            clearance = min(clearance, float(np.linalg.norm(uv[:, None] - other_uv[None], axis=2).min()))
    results = {"sim": {"sim_seconds": duration, "wall_seconds": wall, "tool_speed_max_m_s": float(speeds.max()),
                       "min_clearance_to_other_dots_px": clearance}}
    for key, log in logs.items():
        rate = trackers[key][1]
        kalman, previous, n_invalid = [], [], 0
        last = log[0]["measured"].copy()
        for k in range(1, len(log)):
            kalman.append(log[k - 1]["predicted"] - log[k]["truth"])
            previous.append(last - log[k]["truth"])
            n_invalid += int((~log[k]["valid"]).sum())
            last = np.where(log[k]["valid"][:, None], log[k]["measured"], last)
        n_invalid += int((~log[0]["valid"]).sum())
        truth_uv = np.stack([entry["truth"] for entry in log])
        image_speed = np.linalg.norm(np.diff(truth_uv, axis=0), axis=2) * rate
        results[key] = {"kalman_rms_px": _rms(kalman), "previous_rms_px": _rms(previous),
                         "kalman_max_px": float(np.max(np.linalg.norm(np.concatenate(kalman), axis=1))),
                         "previous_max_px": float(np.max(np.linalg.norm(np.concatenate(previous), axis=1))),
                         "n_updates": len(log), "n_invalid": n_invalid, "all_tracked": n_invalid == 0,
                         "max_image_speed_px_s": float(image_speed.max())}
    return results


def _rms(errors):
    errors = np.concatenate([np.asarray(e, dtype=float).reshape(-1, 2) for e in errors])
    return float(np.sqrt(np.mean(np.sum(errors ** 2, axis=1)))) if len(errors) else float("nan")


# ----------------------------------------------------------------------------- grasp end point

def pen_poses_on_table(scene, count, rng, dx=0.04, dy=(-0.02, 0.05), dyaw_deg=30.0, max_tries=200):
    """``count`` pen poses X_WP on the table (the scenario's first), every pen dot visible in every camera."""
    from ..station import pen_table_pose
    from ..tool_geometry import features

    s = scene.scenario
    poses, tries = [], 0
    while len(poses) < count and tries < max_tries:
        tries += 1
        pen = s.pen if not poses and tries == 1 else dc.replace(
            s.pen, x=s.pen.x + rng.uniform(-dx, dx), y=s.pen.y + rng.uniform(*dy),
            yaw_deg=s.pen.yaw_deg + rng.uniform(-dyaw_deg, dyaw_deg))
        X_WP = pen_table_pose(dc.replace(s, pen=pen), features("pen"))
        scene.set_pen(X_WP)
        if all(scene.visible_dots(c)["pen"][1].all() for c in range(scene.num_cameras)):
            poses.append(X_WP)
    return poses


def grasp_reference_rendered(scene, pen_poses, noise_sigma=2.0, noise_draws=10, seed=0, methods=GRASP_METHODS,
                             prediction_error_px=2.0, window=DEFAULT_WINDOW, threshold=DEFAULT_THRESHOLD,
                             weighting=None, blur_sigma_px=0.0):
    """y_r errors (px) of the gripper dots in the aligned grasp pose above the pen, rendered images.

    For each pen pose: both cameras are rendered (arm as it is in ``scene``), the pen's four dots
    extracted (windows at the true centre +- ``prediction_error_px``, as a detection gives),
    y_r computed by every method (:func:`grasp_y_r`, true calibration) and compared with the
    true projection of the gripper dots placed at X_WG = X_WP X_PG (``X_PG_grasp()``). The noisy
    set adds ``noise_sigma`` gray levels (and ``blur_sigma_px`` blur) with the station's capture
    model, ``noise_draws`` times per image.

    Returns
    -------
    dict {method: {"noise_free": (K,) errors, "noisy": (K',) errors}}
        Euclidean error of every gripper point in every camera (and noise draw); NaN where the
        pen dots were not all extracted or the method failed.
    """
    from ..vision.image_noise import add_image_noise
    from ..tool_geometry import X_PG_grasp, gripper_dots_G, pen_dots_P

    weighting = DEFAULT_WEIGHTING if weighting is None else weighting
    rng = np.random.default_rng(seed)
    st = scene.station
    C = scene.num_cameras
    errors = {m: {"noise_free": [], "noisy": []} for m in methods}
    for X_WP in pen_poses:
        scene.set_pen(X_WP)
        p_W_gripper = transform_points(X_WP @ X_PG_grasp(), gripper_dots_G())
        truth = np.stack([scene.project(c, p_W_gripper) for c in range(C)])
        pen_uv = [scene.project(c, transform_points(X_WP, pen_dots_P())) for c in range(C)]
        clean = [scene.gray(c) for c in range(C)]
        for key, sigma, draws in (("noise_free", 0.0, 1), ("noisy", noise_sigma, noise_draws)):
            for _ in range(draws):
                uv, ok = [], True
                for c in range(C):
                    gray = (add_image_noise(clean[c], float(sigma), rng, float(blur_sigma_px), fast=True) if sigma > 0
                            else clean[c])
                    result = extract_dots(gray, pen_uv[c] + rng.uniform(-prediction_error_px, prediction_error_px,
                                                                        pen_uv[c].shape),
                                          window, threshold, weighting, border_retry_window=2 * window + 1)
                    ok &= bool(result.valid.all())
                    uv.append(result.uv)
                for m in methods:
                    try:
                        y_r = grasp_y_r(m, st.camera_K, st.camera_poses, uv) if ok else None
                    except (ValueError, np.linalg.LinAlgError):
                        y_r = None
                    e = (np.linalg.norm(y_r - truth, axis=2).ravel() if y_r is not None
                         else np.full(C * len(p_W_gripper), np.nan))
                    errors[m][key].append(e)
    return {m: {k: np.concatenate(v) for k, v in d.items()} for m, d in errors.items()}


# ----------------------------------------------------------------------------- all

def _rms_norm(errors):
    errors = np.asarray(errors, dtype=float)
    return float(np.sqrt(np.nanmean(errors ** 2))) if errors.size else float("nan")


def run_rendered_vision_benchmarks(scenario=None, n_poses=12, repeats=1000, seed=0, weighting=None,
                                   grasp_noise_draws=10, progress=None):
    """All issue-4 figures on rendered station images, as a flat dict (``metrics.json`` keys).

    Parameters
    ----------
    scenario : Scenario, optional
        Default: the thesis scenario (``load_scenario()``).
    n_poses : int
        Arm poses (tool scattered +-8 cm, +-10 deg around home, plus home) and pen poses on the
        table for the centroid and grasp figures.
    repeats : int
        Timing repeats of the speed figures.
    seed : int
    weighting : str, optional
        Centroid weighting under test (default ``DEFAULT_WEIGHTING``); the centroid figures of
        all three weightings are reported too (``centroid_rms_px_noise_free_<weighting>``).
    grasp_noise_draws : int
        Noisy copies of each grasp image.
    progress : callable(str), optional
        Progress messages.
    """
    from ..vision import bench
    from ..scenario import load_scenario
    from ..vision.image_noise import add_image_noise
    from ..tool_geometry import X_PG_grasp

    say = progress or (lambda message: None)
    weighting = DEFAULT_WEIGHTING if weighting is None else weighting
    scenario = load_scenario() if scenario is None else scenario
    rng = np.random.default_rng(seed)
    blur = float(scenario.image.blur_sigma_px)
    metrics = {"centroid_weighting": weighting, "image_source": "rendered station images (Drake VTK)",
               "scenario_noise_sigma_gray": scenario.image.noise_sigma_gray,
               "noisy_figures_blur_sigma_px": blur}
    scene = RenderedScene(scenario)
    q_home = np.radians(scenario.robot.q_initial_deg)

    # --- speed, on camera 1's frame at home with the scenario's noise --------------------------
    say("speed: windowed extraction of the four gripper dots (batched and per window) vs full-frame "
        "connected components, interleaved on one rendered frame")
    scene.set_arm(q_home)
    truth = scene.visible_dots(0)["gripper"][0]
    frame = add_image_noise(scene.gray(0), float(scenario.image.noise_sigma_gray), rng, fast=True)
    windows = truth + rng.uniform(-2.0, 2.0, truth.shape)
    metrics.update(bench.extraction_speed(frame, windows, repeats, weighting=weighting,
                                          border_retry_window=2 * DEFAULT_WINDOW + 1))
    metrics["extraction_speed_input"] = (f"camera 1 rendered at home, {frame.shape[1]}x{frame.shape[0]}, noise "
                                         f"sigma {scenario.image.noise_sigma_gray:g}, {len(windows)} gripper dots")

    # --- centroid accuracy over varied poses ---------------------------------------------------
    arm_poses = np.vstack([q_home, random_tool_poses(scene.station, n_poses - 1, rng)])
    pen_poses = pen_poses_on_table(scene, n_poses, rng)
    pen_poses += pen_poses[:1] * (n_poses - len(pen_poses))
    say(f"centroids: {n_poses} arm/pen poses x {scene.num_cameras} cameras, three weightings, noise 0 and 2")
    for w in ("darkness", "intensity", "background"):
        for key, sigma, draws in (("noise_free", 0.0, 1), ("noise2", 2.0, 3)):
            e, groups, n_invalid, n_dots = centroid_errors_rendered(
                scene, arm_poses, pen_poses, noise_sigma=sigma, noise_draws=draws, seed=seed, weighting=w,
                blur_sigma_px=blur)
            norm = np.linalg.norm(e, axis=1)
            metrics[f"centroid_rms_px_{key}_{w}"] = _rms_norm(norm)
            if w == weighting:
                metrics[f"centroid_rms_px_{key}"] = _rms_norm(norm)
                metrics[f"centroid_max_px_{key}"] = float(norm.max())
                metrics[f"centroid_n_dots_{key}"] = n_dots
                metrics[f"centroid_n_invalid_{key}"] = n_invalid
                for g in ("gripper", "pen", "board"):
                    metrics[f"centroid_rms_px_{key}_{g}_dots"] = _rms_norm(norm[groups == g])
    scene.set_arm(q_home)

    # --- grasp end point -----------------------------------------------------------------------
    say(f"grasp end point: y_r above {len(pen_poses)} pen poses, methods {', '.join(GRASP_METHODS)}")
    grasp = grasp_reference_rendered(scene, pen_poses, noise_sigma=2.0, noise_draws=grasp_noise_draws,
                                     seed=seed, weighting=weighting, blur_sigma_px=blur)
    metrics["grasp_method"] = RECOMMENDED_GRASP_METHOD
    metrics["grasp_n_pen_poses"] = len(pen_poses)
    for m, d in grasp.items():
        metrics[f"grasp_reference_error_px_noise_free_{m}"] = float(np.max(d["noise_free"]))
        metrics[f"grasp_reference_error_px_noisy_{m}"] = float(np.max(d["noisy"]))
        metrics[f"grasp_reference_rms_px_noisy_{m}"] = _rms_norm(d["noisy"])
    best = grasp[RECOMMENDED_GRASP_METHOD]
    metrics["grasp_reference_error_px_noise_free"] = float(np.max(best["noise_free"]))
    metrics["grasp_reference_error_px_noisy"] = float(np.max(best["noisy"]))
    metrics["grasp_reference_rms_px_noisy"] = _rms_norm(best["noisy"])
    # Cross-check of the ground truth: the rendered gripper in the aligned pose above the pen.
    scene.set_pen(pen_poses[0])
    try:
        scene.set_arm(scene.station.kinematics.ik(pen_poses[0] @ X_PG_grasp(), q_home))
        errors = []
        for c in range(scene.num_cameras):
            uv, visible, _ = scene.visible_dots(c)["gripper"]
            result = extract_dots(scene.gray(c), uv[visible], weighting=weighting)
            errors.append(np.linalg.norm(result.uv[result.valid] - uv[visible][result.valid], axis=1))
        errors = np.concatenate(errors)
        metrics["grasp_pose_rendered_gripper_dots_max_px"] = float(errors.max()) if errors.size else float("nan")
        metrics["grasp_pose_rendered_gripper_dots_seen"] = int(errors.size)
    except ValueError as error:
        metrics["grasp_pose_rendered_gripper_dots_max_px"] = float("nan")
        metrics["grasp_pose_rendered_check_error"] = str(error)
    scene.set_arm(q_home)

    # --- tracking during a scripted motion -----------------------------------------------------
    say("tracking: scripted 0.2 m/s tool motion, FeatureTracker at 15 Hz and 30 Hz (one simulation)")
    tracking = tracking_rendered(scenario, rates_hz=(15.0, 30.0), weighting=weighting,
                                 discretizations=("thesis", "zoh"))
    metrics["kalman_discretization"] = "thesis"
    for rate in (15.0, 30.0):
        run = tracking[rate]
        suffix = "" if rate == 15.0 else "_30hz"
        zoh = tracking[(rate, "zoh")]
        metrics["kalman_prediction_rms_px" + suffix + "_zoh"] = zoh["kalman_rms_px"]
        metrics["kalman_prediction_max_px" + suffix + "_zoh"] = zoh["kalman_max_px"]
        metrics[f"tracking_all_tracked_{rate:g}hz_zoh"] = zoh["all_tracked"]
        metrics["kalman_prediction_rms_px" + suffix] = run["kalman_rms_px"]
        metrics["previous_position_prediction_rms_px" + suffix] = run["previous_rms_px"]
        metrics["kalman_prediction_max_px" + suffix] = run["kalman_max_px"]
        metrics["previous_position_prediction_max_px" + suffix] = run["previous_max_px"]
        metrics[f"previous_over_kalman_rms_ratio_{rate:g}hz"] = run["previous_rms_px"] / run["kalman_rms_px"]
        metrics[f"tracking_all_tracked_{rate:g}hz"] = run["all_tracked"]
        metrics[f"tracking_n_updates_{rate:g}hz"] = run["n_updates"]
        metrics[f"tracking_n_invalid_{rate:g}hz"] = run["n_invalid"]
        metrics[f"tracking_max_image_speed_px_per_s_{rate:g}hz"] = run["max_image_speed_px_s"]
    metrics["tracking_tool_speed_m_per_s"] = tracking["sim"]["tool_speed_max_m_s"]
    metrics["tracking_sim_seconds"] = tracking["sim"]["sim_seconds"]
    metrics["tracking_wall_seconds"] = tracking["sim"]["wall_seconds"]
    metrics["tracking_min_clearance_to_other_dots_px"] = tracking["sim"]["min_clearance_to_other_dots_px"]
    metrics["tracking_noise_sigma_gray"] = scenario.image.noise_sigma_gray
    return metrics
