"""The station moving through a few poses with both cameras on (``vfdrake scene``).

:func:`run_scene` writes ``camera1_first.png``, ``camera1_last.png``, ``camera2_first.png``,
``camera2_last.png``, ``replay.html`` (Meshcat), the resolved ``scenario.yaml`` and the metrics
``sim_seconds``, ``wall_seconds``, ``realtime_factor`` (plant + servo + both cameras rendering at
30 Hz), ``realtime_factor_plant_servo`` (the same motion without cameras) and
``servo_time_constant_s`` and ``servo_dead_time_s`` (T_rob and the robot's dead time, identified
from velocity steps, thesis 2.45: :func:`vfdrake.station.identify_servo_time_constant`).
:func:`simulate_scene` is the scripted motion alone (also timed by ``vfdrake bench``).
"""
from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from ..runio import progress
from ..scenario import Scenario, load_scenario

__all__ = ["scripted_waypoints", "simulate_scene", "run_scene"]


def scripted_waypoints(station):
    """Joint waypoints (k, 6), rad: home, above the pen, above the board centre, home.

    The tool keeps its home orientation; "above" is 0.12 m over the table at the pen and 0.14 m
    over the board's centre (the closed-form IK of ``station.kinematics``, each from the last).
    """
    s = station.scenario
    kin = station.kinematics
    q_home = np.radians(s.robot.q_initial_deg)
    X_WG_home = kin.fk_tool(q_home)
    R_down = X_WG_home[:3, :3]
    waypoints = [q_home]
    q = q_home
    targets = [[s.pen.x, s.pen.y, s.table.height + 0.12],
               [station.X_WBoard[0, 3], station.X_WBoard[1, 3], station.X_WBoard[2, 3] + 0.14]]
    for p in targets:
        X = np.eye(4)
        X[:3, :3] = R_down
        X[:3, 3] = p
        q = kin.ik(X, q)
        waypoints.append(q)
    waypoints.append(q_home)
    return np.array(waypoints)


def simulate_scene(scenario, sim_seconds, cameras=True, meshcat=None, out=None):
    """Run the scripted motion (:func:`scripted_waypoints`, C2 cubic spline) in the station.

    Parameters
    ----------
    scenario : Scenario
    sim_seconds : float
        Simulated time, s.
    cameras : bool
        Build the station with both cameras rendering (30 Hz).
    meshcat : pydrake.geometry.Meshcat, optional
        Records the motion for a replay.
    out : path, optional
        Folder for ``camera<k>_first.png`` (t = 0.02 s) and ``camera<k>_last.png`` (with cameras).

    Returns
    -------
    (metrics, station, context)
        ``metrics``: ``sim_seconds``, ``simulation_wall_seconds``, ``realtime_factor``,
        ``final_joint_error_rad``; the station and the simulator's root context.
    """
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.trajectories import PiecewisePolynomial
    import cv2

    from ..station import add_joint_trajectory_source, build_station, start_simulation

    station = build_station(scenario, cameras=cameras, meshcat=meshcat)
    builder = DiagramBuilder()
    builder.AddSystem(station.diagram)
    waypoints = scripted_waypoints(station)
    times = np.linspace(0.3, max(sim_seconds - 0.3, 0.6), len(waypoints))
    trajectory = PiecewisePolynomial.CubicWithContinuousSecondDerivatives(
        np.concatenate([[0.0], times]), np.column_stack([waypoints[0], waypoints.T]),
        np.zeros(6), np.zeros(6))
    add_joint_trajectory_source(builder, station, trajectory, "scripted_joint_trajectory")
    simulator, context, station_context = start_simulation(builder.Build(), station)
    simulator.Initialize()
    if station.visualizer is not None:
        station.visualizer.StartRecording()
    start = time.perf_counter()

    def save_frames(tag):
        if out is None or not cameras:
            return
        for i in range(len(station.captures)):
            image = station.diagram.GetOutputPort(f"camera{i + 1}_image").Eval(station_context)
            cv2.imwrite(str(Path(out) / f"camera{i + 1}_{tag}.png"), np.asarray(image.data)[:, :, 0])

    first_frame = 0.02
    simulator.AdvanceTo(min(first_frame, sim_seconds))
    save_frames("first")
    steps = max(1, int(np.ceil(sim_seconds)))
    for k in range(1, steps + 1):
        simulator.AdvanceTo(min(sim_seconds, k * sim_seconds / steps))
        progress(f"scene{' (cameras on)' if cameras else ''}: t = {context.get_time():.1f} / {sim_seconds:.1f} s")
    wall = time.perf_counter() - start
    save_frames("last")
    if station.visualizer is not None:
        station.visualizer.StopRecording()
        station.visualizer.PublishRecording()
    q_end = station.diagram.GetOutputPort("joint_position_measured").Eval(station_context)
    metrics = {"sim_seconds": float(sim_seconds), "simulation_wall_seconds": wall,
               "realtime_factor": float(sim_seconds) / wall,
               "final_joint_error_rad": float(np.abs(q_end - trajectory.value(sim_seconds).ravel()).max())}
    return metrics, station, context


def run_scene(scenario=None, out="out/scene", *, sim_seconds=4.0, replay=True, metrics=None):
    """``vfdrake scene``: the scripted motion with cameras, without, and the servo step test.

    Parameters
    ----------
    scenario : Scenario, path or None
        A path is loaded; None is the default scenario.
    out : path
        Output folder (exists): ``scenario.yaml``, the first and last camera frames,
        ``replay.html`` (with ``replay``).
    sim_seconds : float
        Simulated time of each motion, s (> 0).
    replay : bool
        Record the motion with cameras in Meshcat and write ``replay.html``.
    metrics : dict, optional
        Filled in place (the keys of the module docstring, ``servo_fit_rms_rad_per_s``).

    Returns
    -------
    dict
        ``metrics``.
    """
    from ..scenario import save_scenario
    from ..station import identify_servo_time_constant

    start = time.perf_counter()
    metrics = {} if metrics is None else metrics
    out = Path(out)
    scenario = scenario if isinstance(scenario, Scenario) else load_scenario(scenario)
    save_scenario(scenario, out / "scenario.yaml")
    meshcat = None
    if replay:
        from .jobs import start_meshcat
        meshcat = start_meshcat()
    progress(f"scene: scenario '{scenario.name}', {sim_seconds} s with both cameras rendering")
    with_cameras, _, _ = simulate_scene(scenario, sim_seconds, cameras=True, meshcat=meshcat, out=out)
    metrics.update(with_cameras)
    if meshcat is not None:
        (out / "replay.html").write_text(meshcat.StaticHtml())
    progress("scene: the same motion without cameras (plant + servo speed)")
    plain, _, _ = simulate_scene(scenario, sim_seconds, cameras=False)
    metrics["realtime_factor_plant_servo"] = plain["realtime_factor"]
    progress("scene: identifying the servo time constant from a velocity step")
    servo = identify_servo_time_constant(scenario)
    metrics["servo_time_constant_s"] = servo["servo_time_constant_s"]
    metrics["servo_dead_time_s"] = servo["servo_dead_time_s"]
    metrics["servo_fit_rms_rad_per_s"] = servo["fit_rms_rad_per_s"]
    metrics["wall_seconds"] = time.perf_counter() - start
    progress(f"scene: realtime factor {metrics['realtime_factor']:.2f} with cameras, "
             f"{plain['realtime_factor']:.1f} plant+servo; T_rob = {servo['servo_time_constant_s']:.3f} s, "
             f"dead time {servo['servo_dead_time_s'] * 1000:.1f} ms; "
             f"wrote {out}")
    return metrics
