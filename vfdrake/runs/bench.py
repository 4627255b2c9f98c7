"""The benchmarks of ``vfdrake bench`` (numbers, not tests): every block, the calibration, the station, vision.

* :func:`run_all_blocks` (``vfdrake bench [--quick]``): every block once, each against its comparison
  measured in the same run on the same input (:mod:`vfdrake.analysis.block_timings`): render (both
  RgbdSensor cameras), dot extraction (vs full-frame OpenCV detection), Kalman tracking (vs
  ``cv2.KalmanFilter``), IBVS Jacobian and solve, IK (vs Drake's ``InverseKinematics``), plane RLS
  (vs a batch least-squares refit), calibration (vs OpenCV's chain), and the real-time factors
  (:func:`realtime_factor`) of plant + servo, the station with both cameras at 30 Hz, the grasp and
  the draw diagrams over short simulated windows. Writes ``bench.json`` (rows with repeat counts,
  inputs, checks, machine), ``bench.md`` (the table ``block | vfdrake | comparison | ratio``, also
  printed to stdout) and the flat metrics (``<block>_ms_median``, ``<block>_repeats``,
  ``<comparison>_ms_median``, ``realtime_factor_<diagram>``). A block that fails is reported in the
  table and the metrics (``<block>_error``) while the other blocks still run.
* :func:`run_calibration_bench` (``vfdrake bench calibration``): the joint least squares (thesis 2.8)
  on 8 stereo views against OpenCV's chain.
* :func:`run_station_bench` (``vfdrake bench station``): real-time factors of the station.
* :func:`run_vision_bench` (``vfdrake bench vision``): the issue-4 vision figures on rendered images
  (:func:`vfdrake.runs.vision_bench.run_rendered_vision_benchmarks`).

Each takes an output folder ``out`` (exists) and fills a ``metrics`` dict in place.
"""
from __future__ import annotations

import dataclasses
import json
import time
from pathlib import Path

from ..runio import progress, to_jsonable
from ..scenario import Scenario, load_scenario

__all__ = [
    "ALL_BLOCKS_SETTINGS", "DIAGRAMS", "machine_info", "realtime_factor", "run_all_blocks", "run_calibration_bench",
    "run_station_bench", "run_vision_bench", "task_cost",
]


def run_calibration_bench(out, *, repeats=20, metrics=None):
    """Median wall time of the joint least squares (thesis 2.8) on 8 stereo views x 48 corners,
    with OpenCV's stereoCalibrate on the same observations measured in the same run.

    Parameters
    ----------
    out : path
        Output folder (named in the progress line only).
    repeats : int
        Timed repeats (>= 1).
    metrics : dict, optional
        Filled in place: ``joint_optimization_8_stereo_views_median_s``, ``opencv_reference_chain_s``.

    Returns
    -------
    dict
        ``metrics``.
    """
    import numpy as np

    from ..calibration.bundle import bundle_adjust
    from ..calibration.opencv_reference import opencv_reference_calibration
    from ..calibration.pipeline import initial_estimate, make_synthetic_dataset

    metrics = {} if metrics is None else metrics
    observations, _, _ = make_synthetic_dataset(8, 0.1, seed=5)
    start, _ = initial_estimate(observations)
    bundle_adjust(observations, start)
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        bundle_adjust(observations, start)
        times.append(time.perf_counter() - t0)
    metrics["joint_optimization_8_stereo_views_median_s"] = float(np.median(times))
    t0 = time.perf_counter()
    opencv_reference_calibration(observations, distortion="none")
    metrics["opencv_reference_chain_s"] = time.perf_counter() - t0
    progress(f"bench calibration: joint optimization median {np.median(times) * 1000:.1f} ms "
             f"(OpenCV chain {metrics['opencv_reference_chain_s'] * 1000:.1f} ms); wrote {out}")
    return metrics


def run_station_bench(scenario=None, out="out/bench_station", *, sim_seconds=4.0, metrics=None):
    """Real-time factors of the station: plant + servo alone and with both cameras at 30 Hz.

    Parameters
    ----------
    scenario : Scenario, path or None
        A path is loaded; None is the default scenario.
    out : path
        Output folder (named in the progress line only).
    sim_seconds : float
        Simulated time of each motion (:func:`vfdrake.runs.scene.simulate_scene`), s.
    metrics : dict, optional
        Filled in place: ``realtime_factor_plant_servo``, ``realtime_factor_cameras_30hz``,
        ``servo_time_constant_s``.

    Returns
    -------
    dict
        ``metrics``.
    """
    from ..station import identify_servo_time_constant
    from .scene import simulate_scene

    metrics = {} if metrics is None else metrics
    scenario = scenario if isinstance(scenario, Scenario) else load_scenario(scenario)
    simulate_scene(scenario, 0.5, cameras=False)       # warm-up: first-use initialization
    plain, _, _ = simulate_scene(scenario, sim_seconds, cameras=False)
    metrics["realtime_factor_plant_servo"] = plain["realtime_factor"]
    cams, _, _ = simulate_scene(scenario, sim_seconds, cameras=True)
    metrics["realtime_factor_cameras_30hz"] = cams["realtime_factor"]
    metrics["servo_time_constant_s"] = identify_servo_time_constant(scenario)["servo_time_constant_s"]
    progress(f"bench station: plant + servo {plain['realtime_factor']:.1f}x real time, with both cameras "
             f"at 30 Hz {cams['realtime_factor']:.2f}x; wrote {out}")
    return metrics


def run_vision_bench(scenario=None, out="out/bench_vision", *, poses=12, seed=0, metrics=None):
    """The issue-4 vision figures on images rendered by the station (``vfdrake bench vision``).

    Parameters
    ----------
    scenario : Scenario, path or None
        A path is loaded; None is the default scenario.
    out : path
        Output folder (exists): ``scenario.yaml``.
    poses : int
        Arm / pen poses for the centroid and grasp figures (>= 2).
    seed : int
        Random seed (poses, noise, window offsets).
    metrics : dict, optional
        Filled in place with the keys of
        :func:`vfdrake.runs.vision_bench.run_rendered_vision_benchmarks` and ``wall_seconds``.

    Returns
    -------
    dict
        ``metrics``.
    """
    from ..scenario import save_scenario
    from .vision_bench import run_rendered_vision_benchmarks

    start = time.perf_counter()
    metrics = {} if metrics is None else metrics
    out = Path(out)
    scenario = scenario if isinstance(scenario, Scenario) else load_scenario(scenario)
    save_scenario(scenario, out / "scenario.yaml")
    progress(f"bench vision: scenario '{scenario.name}', rendered station images")
    metrics.update(run_rendered_vision_benchmarks(scenario, n_poses=poses, seed=seed,
                                                  progress=lambda message: progress(f"bench vision: {message}")))
    metrics["wall_seconds"] = time.perf_counter() - start
    m = metrics
    progress(f"bench vision: extract 4 dots {m['extract_4dots_median_ms']:.4f} ms batched (per window "
             f"{m['extract_4dots_per_window_median_ms']:.4f} ms), full frame {m['fullframe_cc_median_ms']:.4f} ms "
             f"on the same frame: {m['fullframe_cc_over_extract_4dots_ratio']:.1f}x; centroid RMS "
             f"{m['centroid_rms_px_noise_free']:.3f} / {m['centroid_rms_px_noise2']:.3f} px; Kalman "
             f"{m['kalman_prediction_rms_px']:.2f} px vs previous {m['previous_position_prediction_rms_px']:.2f}"
             f" px at 15 Hz; y_r {m['grasp_reference_error_px_noise_free']:.2f} / "
             f"{m['grasp_reference_error_px_noisy']:.2f} px; wrote {out}")
    return metrics


#: Repeats and simulated windows (s) of ``vfdrake bench`` and ``vfdrake bench --quick``.
ALL_BLOCKS_SETTINGS = {
    "full": {"render": 30, "fast": 1000, "drake_ik": 50, "rls_samples": 900, "rls_batch": 200, "calibration": 10,
             "windows": {"plant_servo": 4.0, "plant_servo_2ms": 4.0, "station_cameras_30hz": 4.0, "grasp": 3.0,
                         "draw": 4.0},
             "task_seconds": 130.0},
    "quick": {"render": 3, "fast": 30, "drake_ik": 3, "rls_samples": 30, "rls_batch": 10, "calibration": 1,
              "windows": {"plant_servo": 0.5, "plant_servo_2ms": 0.5, "station_cameras_30hz": 0.3, "grasp": 0.4,
                          "draw": 0.5},
              "task_seconds": 1.0},
}


def task_cost(scenario, calibration, sim_seconds=130.0, progress_lines=None):
    """The whole task in one simulation with its Python LeafSystems metered
    (:class:`vfdrake.runs.python_cost.PythonCostMeter`): what the controller's Python costs per
    control sample in the closed loop, and the task's real-time factor.

    Parameters
    ----------
    scenario : Scenario
    calibration : dict
        The controller's calibration (K1, K2, X_BC1, X_BC2, dist1, dist2).
    sim_seconds : float
        Longest simulated time, s (the task ends earlier when it is done).
    progress_lines : callable, optional
        Receives the task's phase lines.

    Returns
    -------
    dict
        ``control_ms_median``, ``control_ms_p90``, ``control_ms_mean``, ``control_samples``, the
        same for ``sensors`` and ``truth``, ``blocks`` ([name, group, total ms, calls], most
        expensive first), ``realtime_factor``, ``sim_seconds``, ``wall_seconds``, ``task_phase``.
    """
    from ..diagrams.task import build_task_diagram
    from ..systems.task_sequencer import task_phase_name
    from .python_cost import PythonCostMeter
    from .task import simulate_until

    meter = PythonCostMeter(1.0 / scenario.control.rate_hz)
    with meter:
        task = build_task_diagram(scenario, calibration)
    port = task.diagram.GetOutputPort("task_phase")
    simulator, wall = simulate_until(task.diagram, lambda c: task_phase_name(port.Eval(c)[0]), float(sim_seconds),
                                     "task", progress=progress_lines or (lambda *a, **k: None))
    t_end = simulator.get_context().get_time()
    out = {"realtime_factor": t_end / wall if wall > 0 else float("nan"), "sim_seconds": t_end, "wall_seconds": wall,
           "task_phase": task_phase_name(port.Eval(simulator.get_context())[0])}
    for group, figures in meter.summary().items():
        out.update({f"{group}_ms_median": figures["median_ms"], f"{group}_ms_p90": figures["p90_ms"],
                    f"{group}_ms_mean": figures["mean_ms"], f"{group}_samples": figures["samples"]})
    out["blocks"] = [[name, group, round(ms, 1), calls] for name, group, ms, calls in meter.by_block_ms()]
    return out


def machine_info():
    """CPU count, platform and library versions, OMP_NUM_THREADS and the 1-minute load average."""
    import os
    import platform
    from importlib import metadata
    import cv2
    import numpy as np
    info = {"cpu_count": os.cpu_count(), "platform": platform.platform(), "python": platform.python_version(),
            "numpy": np.__version__, "opencv": cv2.__version__}
    try:
        info["drake"] = metadata.version("drake")
    except metadata.PackageNotFoundError:
        info["drake"] = "unknown"
    info["omp_num_threads"] = os.environ.get("OMP_NUM_THREADS")
    if hasattr(os, "getloadavg"):
        info["load_average_1min"] = os.getloadavg()[0]   # other work on the machine inflates the timings
    return info


#: The diagrams of :func:`realtime_factor`: key -> (label, what the window covers).
DIAGRAMS = {
    "plant_servo": ("plant + joint servo alone", "scripted joint motion"),
    "plant_servo_2ms": ("plant + joint servo alone at a 2 ms plant step", "scripted joint motion"),
    "station_cameras_30hz": ("station, both cameras at 30 Hz", "scripted joint motion"),
    "grasp": ("grasp diagram (IBVS, 15 Hz)", "pen detection and approach"),
    "draw": ("draw diagram (force + IBVS + RLS, 15 Hz)", "tare, board-dot detection and transport"),
}


def realtime_factor(scenario, diagram, sim_seconds, calibration=None, warm_up=True):
    """Real-time factor of one diagram over its first ``sim_seconds`` of simulated time.

    Parameters
    ----------
    scenario : Scenario
    diagram : {"plant_servo", "plant_servo_2ms", "station_cameras_30hz", "grasp", "draw"}
        Plant + servo and the station with both cameras run
        :func:`vfdrake.runs.scene.simulate_scene` (the scripted motion; ``warm_up`` first runs
        0.5 s of plant + servo untimed, the first-use initialisation); the grasp runs
        :func:`vfdrake.runs.task.run_grasp` and the draw :func:`vfdrake.runs.task.run_draw`
        from their start, each timed the way its command times it (wall time of the whole
        simulation, including the full-frame detection inside it).
    sim_seconds : float
    calibration : dict, optional
        K1, K2, X_BC1, X_BC2 for the grasp and draw controllers (required for those).

    Returns
    -------
    dict
        ``realtime_factor``, ``sim_seconds``, ``wall_seconds``, ``label``, ``window`` (text).
    """
    if diagram not in DIAGRAMS:
        raise ValueError(f"diagram must be one of {sorted(DIAGRAMS)}, got {diagram!r}")
    label, what = DIAGRAMS[diagram]
    if diagram in ("plant_servo", "plant_servo_2ms", "station_cameras_30hz"):
        from .scene import simulate_scene
        if warm_up:
            simulate_scene(scenario, 0.5, cameras=False)
        if diagram == "plant_servo_2ms":
            scenario = dataclasses.replace(scenario, time_step=0.002)
        metrics, _, _ = simulate_scene(scenario, float(sim_seconds), cameras=diagram == "station_cameras_30hz")
    else:
        if calibration is None:
            raise ValueError(f"the {diagram} diagram needs a calibration (K1, K2, X_BC1, X_BC2)")
        from .task import run_draw, run_grasp
        run = run_grasp if diagram == "grasp" else run_draw
        metrics = run(scenario, calibration, sim_seconds=float(sim_seconds)).metrics
    return {"realtime_factor": metrics["realtime_factor"], "sim_seconds": metrics["sim_seconds"],
            "wall_seconds": metrics["simulation_wall_seconds"], "label": label,
            "window": f"t = 0 - {metrics['sim_seconds']:g} s, {what}"}


def run_all_blocks(scenario=None, out="out/bench", *, quick=False, metrics=None):
    """Every block against its comparison and the diagrams' real-time factors, in one run.

    Parameters
    ----------
    scenario : Scenario, path or None
        A path is loaded; None is the default scenario.
    out : path
        Output folder (exists): ``scenario.yaml``, ``bench.json``, ``bench.md`` (written even when
        the run fails part-way).
    quick : bool
        Few repeats and sub-second simulated windows (:data:`ALL_BLOCKS_SETTINGS`; a smoke run).
    metrics : dict, optional
        Filled in place with the flat keys of the module docstring.

    Prints the table to stdout.

    Returns
    -------
    dict
        ``table`` (Markdown), ``errors`` ({block label: error text} of the blocks that failed),
        ``timings`` (list of BlockTiming), ``realtime`` ({diagram: :func:`realtime_factor` output}).
    """
    import numpy as np
    from ..analysis import block_timings as bt
    from ..calibration.pipeline import make_synthetic_dataset
    from ..control.ibvs import IbvsController
    from ..control.image_jacobian import depths_from_points
    from ..geometry import make_pose, rotation_from_rotvec, transform_points
    from ..scenario import resolve_model_path, save_scenario
    from ..tool_geometry import gripper_dots_G
    from ..vision.dots import extract_dots
    from ..vision.kalman import KalmanParameters
    from .calibration import calibration_from_station
    from .vision_bench import RenderedScene

    metrics = {} if metrics is None else metrics
    out = Path(out)
    mode = "quick" if quick else "full"
    settings = ALL_BLOCKS_SETTINGS[mode]
    timings, errors, realtime, state = [], {}, {}, {}

    def say(message):
        progress(f"bench: {message}")

    def block(label, key, function):
        """Run one block; a failure is recorded (table, metrics, exit code) and the others go on."""
        start = time.perf_counter()
        say(f"{label} ...")
        try:
            result = function()
        except Exception as error:          # noqa: BLE001 - reported, the bench goes on
            errors[label] = f"{type(error).__name__}: {error}"
            metrics[f"{key}_error"] = errors[label]
            say(f"{label} FAILED: {errors[label]}")
            return None
        for t in result if isinstance(result, list) else [result] if isinstance(result, bt.BlockTiming) else []:
            timings.append(t)
            metrics.update(bt.flat_metrics([t]))
            other = "" if t.comparison_median_ms is None else \
                f", {t.comparison}: {t.comparison_median_ms:.4g} ms (ratio {t.ratio:.3g})"
            say(f"{t.block}: {t.median_ms:.4g} ms (median of {t.repeats}){other}")
        say(f"{label} done in {time.perf_counter() - start:.1f} s")
        return result

    def write_outputs():
        table = bt.block_table(timings, realtime, errors)
        (out / "bench.md").write_text(
            f"# vfdrake bench ({mode})\n\nratio = comparison time / vfdrake time (> 1: vfdrake faster); for the "
            f"real-time factors, the diagram's real-time factor over that of the plant + servo alone.\n\n"
            + table)
        document = {"command": "bench", "mode": mode, "settings": settings, "machine_at_start": machine_at_start,
                    "machine_at_end": machine_info(),
                    "scenario": state.get("scenario_name"),
                    "blocks": [dict(dataclasses.asdict(t), ratio=t.ratio) for t in timings],
                    "realtime_factors": realtime, "errors": errors, "table_markdown": table}
        (out / "bench.json").write_text(json.dumps(to_jsonable(document), indent=2))
        return table

    machine_at_start = machine_info()
    metrics.update({"bench_mode": mode, "bench_settings": json.dumps(settings),
                    "load_average_1min_at_start": machine_at_start.get("load_average_1min")})
    try:
        scenario = scenario if isinstance(scenario, Scenario) else load_scenario(scenario)
        state["scenario_name"] = scenario.name
        save_scenario(scenario, out / "scenario.yaml")
        say(f"scenario '{scenario.name}', {mode} settings; rendering the station's cameras at the home pose")
        scene = RenderedScene(scenario)
        station, kin = scene.station, scene.station.kinematics
        q_home = np.radians(scenario.robot.q_initial_deg)
        scene.set_arm(q_home)
        rng = np.random.default_rng(0)
        grays = [scene.gray(c, noise_sigma=scenario.image.noise_sigma_gray, rng=rng) for c in (0, 1)]
        true_uv = np.stack([scene.project(c, scene.dots_W()["gripper"][0]) for c in (0, 1)])   # (2, 4, 2)
        predicted = true_uv + rng.uniform(-1.0, 1.0, true_uv.shape)
        fast = settings["fast"]
        h = 1.0 / scenario.control.rate_hz
        calibration = calibration_from_station(station)

        render = block("render", "render", lambda: bt.time_render(scene, q_home, settings["render"]))
        block("render: windows vs full frames", "render_window",
              lambda: bt.time_render_window(scene, q_home, true_uv, settings["render"], full=render))
        block("extraction", "extraction_windowed", lambda: bt.time_extraction(grays, predicted, fast))
        measured = [extract_dots(g, p, border_retry_window=31) for g, p in zip(grays, predicted)]
        y = np.stack([m.uv for m in measured])
        valid = np.stack([m.valid for m in measured])
        params = KalmanParameters(period=h, robot_time_constant=scenario.control.T_rob_s)
        block("tracking", "tracking_kalman",
              lambda: bt.time_tracking(y.reshape(-1, 2), valid.reshape(-1), params, fast))

        def ibvs():
            controller = IbvsController(calibration["K1"], calibration["K2"], calibration["X_BC1"],
                                        calibration["X_BC2"], mode="4dof", gain=1.5,
                                        max_translational_speed=0.08, max_angular_speed=0.4)
            X_BG = kin.fk_tool(q_home)
            p_B = transform_points(X_BG, gripper_dots_G())
            depths = np.stack([depths_from_points(p_B, calibration[f"X_BC{c}"]) for c in (1, 2)])
            return bt.time_ibvs(controller, y, true_uv + 10.0, depths, X_BG[:3, 3], valid, fast)
        block("IBVS Jacobian and solve", "ibvs_jacobian_solve", ibvs)

        def ik():
            # One control step of the servo: 5 mm and 0.5 degrees from the home pose.
            X_home = kin.fk_tool(q_home)
            R_step = rotation_from_rotvec(np.radians(0.5) * np.array([0.0, 0.6, 0.8]))
            X_target = make_pose(R_step @ X_home[:3, :3], X_home[:3, 3] + [0.003, -0.004, 0.0])
            timing, q_closed = bt.time_ik(kin, X_target, q_home, fast)
            return bt.time_drake_ik(timing, resolve_model_path(scenario.robot.model), station.X_FG, X_target,
                                    q_home, q_closed, settings["drake_ik"])
        block("inverse kinematics", "ik", ik)
        block("plane RLS", "rls_update", lambda: bt.time_rls(
            bt.plane_rls_samples(settings["rls_samples"], np.random.default_rng(1),
                                 k_z=scenario.pen.tip_stiffness_N_per_m),
            k_z=scenario.pen.tip_stiffness_N_per_m, batch_repeats=settings["rls_batch"]))
        block("calibration", "calibration_joint", lambda: bt.time_calibration(
            make_synthetic_dataset(8, 0.1, seed=5)[0], settings["calibration"]))

        def control_cost():
            cost = task_cost(scenario, calibration, settings["task_seconds"])
            state["task_cost"] = cost
            for key, value in cost.items():
                if key != "blocks":
                    metrics[f"task_{key}"] = value
            metrics["task_python_blocks"] = json.dumps(cost["blocks"][:12])
            say(f"the whole task ({cost['sim_seconds']:.1f} s simulated, phase {cost['task_phase']}): "
                f"{cost['realtime_factor']:.2f}x real time; Python per 15 Hz sample: controller "
                f"{cost['control_ms_median']:.2f} ms median (p90 {cost['control_ms_p90']:.2f}), station sensors "
                f"{cost['sensors_ms_median']:.2f} ms, truth loggers {cost['truth_ms_median']:.2f} ms; most expensive controller "
                "blocks (mean per sample): " + ", ".join(
                    f"{name} {ms / max(cost['control_samples'], 1):.2f} ms"
                    for name, group, ms, _ in [b for b in cost["blocks"] if b[1] == "control"][:4]))
            return bt.BlockTiming(
                "python_control_per_sample", "Python control blocks per control sample (whole task, closed loop)",
                cost["control_ms_median"], cost["control_samples"],
                "median over the task's control samples of the exclusive CPU time of every controller "
                "LeafSystem callback (vfdrake.runs.python_cost)",
                checks={"python_control_per_sample_ms_p90": cost["control_ms_p90"],
                        "python_sensors_per_sample_ms_median": cost["sensors_ms_median"],
                        "python_truth_per_sample_ms_median": cost["truth_ms_median"],
                        "task_realtime_factor": cost["realtime_factor"]})
        say("grasp and draw controllers use the station's true camera parameters (the --ideal calibration)")
        block("Python control cost", "python_control_per_sample", control_cost)

        def task_speed():
            # The whole task's wall time per simulated second in three camera models, each run once on
            # the same scenario: windowed rendering (the default; the metered run above), full
            # frames (its baseline) and projected features (whose baseline is the windowed run).
            from ..scenario import with_features
            windowed = state["task_cost"]
            runs = {"full frames": dataclasses.replace(
                        scenario, image=dataclasses.replace(scenario.image, windowed_rendering=False)),
                    "projected features": with_features(scenario, "projected")}
            speed = {"windowed rendering": windowed}
            for label, variant in runs.items():
                speed[label] = task_cost(variant, calibration, settings["task_seconds"])
                say(f"the whole task with {label}: {speed[label]['realtime_factor']:.2f}x real time "
                    f"({speed[label]['sim_seconds']:.1f} s simulated, phase {speed[label]['task_phase']})")
            for label, r in speed.items():
                key = label.replace(" ", "_")
                metrics[f"task_realtime_factor_{key}"] = r["realtime_factor"]
                metrics[f"task_phase_{key}"] = r["task_phase"]
            per_second = {label: 1000.0 * r["wall_seconds"] / max(r["sim_seconds"], 1e-9) for label, r in speed.items()}
            what = "wall time per simulated second of the whole task (one run each, same scenario and seeds)"
            return [
                bt.BlockTiming("task_windowed_rendering", "whole task, cameras rendering windows (default)",
                               per_second["windowed rendering"], 1, what, "task_full_frames",
                               "the same task rendering full frames", per_second["full frames"], 1,
                               {"task_realtime_factor_windowed_rendering": speed["windowed rendering"]["realtime_factor"],
                                "task_realtime_factor_full_frames": speed["full frames"]["realtime_factor"]}),
                bt.BlockTiming("task_projected_features", "whole task, projected features (no rendering)",
                               per_second["projected features"], 1, what, "task_windowed_rendering_baseline",
                               "the same task rendering windows", per_second["windowed rendering"], 1,
                               {"task_realtime_factor_projected_features":
                                speed["projected features"]["realtime_factor"]}),
            ]
        if "task_cost" in state:
            block("whole-task speed", "task_speed", task_speed)
        metrics["realtime_factor_calibration"] = calibration["source"]
        for n, (key, seconds) in enumerate(settings["windows"].items()):
            def diagram(key=key, seconds=seconds, first=n == 0):
                r = realtime_factor(scenario, key, seconds, calibration, warm_up=first)
                realtime[key] = r
                metrics.update(bt.flat_metrics([], {key: r}))
                metrics[f"realtime_factor_{key}_window"] = r["window"]
                say(f"real-time factor, {r['label']}: {r['realtime_factor']:.3g}x ({r['window']}, "
                    f"{r['wall_seconds']:.1f} s wall)")
            block(f"real-time factor: {DIAGRAMS[key][0]}", f"realtime_factor_{key}", diagram)
    finally:
        table = write_outputs()
    print(table, end="", flush=True)
    metrics["bench_failed_blocks"] = sorted(errors)
    say(f"{len(timings)} block timings, {len(realtime)} real-time factors, {len(errors)} failed; wrote {out}")
    return {"table": table, "errors": errors, "timings": timings, "realtime": realtime}
