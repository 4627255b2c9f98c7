"""``vfdrake bench``: benchmarks (numbers, not tests): ``vision``, ``calibration``, ``station``.

``vfdrake bench vision [--out DIR] [--scenario FILE]`` (default ``out/bench_vision``) renders the
station's cameras and writes ``metrics.json`` and the resolved ``scenario.yaml``. The work is
done by :func:`vfdrake.vision.rendered_bench.run_rendered_vision_benchmarks`; the keys:

* ``extract_4dots_median_ms``, ``fullframe_cc_median_ms``, ``fullframe_cc_over_extract_4dots_ratio``
  (windowed extraction of the gripper's four dots vs one full-frame connected-components pass, on
  a rendered 320 x 240 frame);
* ``centroid_rms_px_noise_free``, ``centroid_rms_px_noise2`` (every visible gripper, pen and board
  dot in both cameras over varied arm and pen poses, against the true projected centre; also per
  weighting and per dot group);
* ``kalman_prediction_rms_px``, ``previous_position_prediction_rms_px`` (15 Hz; ``_30hz`` at 30 Hz;
  ``tracking_all_tracked_15hz`` / ``_30hz``) during a scripted 0.2 m/s tool motion;
* ``grasp_reference_error_px_noise_free``, ``grasp_reference_error_px_noisy`` (largest y_r error of
  the gripper dots in the aligned grasp pose, method ``grasp_method``; every method's figures
  under ``..._<method>``).

``vfdrake bench [--out DIR] [--quick] [--scenario FILE]`` (no sub-bench; default ``out/bench``) runs
every block once, each against its comparison measured in the same run on the same input
(:mod:`vfdrake.analysis.block_timings`): render (both RgbdSensor cameras), dot extraction
(vs full-frame OpenCV detection), Kalman tracking (vs ``cv2.KalmanFilter``), IBVS Jacobian and
solve, IK (vs Drake's ``InverseKinematics``), plane RLS (vs a batch least-squares refit),
calibration (vs OpenCV's chain), and the real-time factors of plant + servo, the station with
both cameras at 30 Hz, the grasp and the draw diagrams over short simulated windows. Writes
``bench.json`` (rows with repeat counts, inputs, checks, machine), ``metrics.json`` (flat keys:
``<block>_ms_median``, ``<block>_repeats``, ``<comparison>_ms_median``, ``realtime_factor_<diagram>``)
and ``bench.md`` (the table ``block | vfdrake | comparison | ratio``, also printed to stdout).
``--quick`` cuts repeats and windows (for the test). A block that fails is reported in the table,
``metrics.json`` (``<block>_error``) and the exit code (1) while the other blocks still run.
"""
from __future__ import annotations

import dataclasses
import json
import time
from pathlib import Path

from ..errors import check_count, check_positive
from ..runio import RunRecorder, progress


def register(subparsers):
    p = subparsers.add_parser("bench", help="benchmarks: every block and diagram timed against its comparison "
                                            "(or one sub-bench: vision, calibration, station)",
                              description=__doc__.split("\n\n")[0] + " Without BENCH: every block against its "
                              "comparison, measured in one run; writes bench.json, bench.md, metrics.json.")
    # dest names differ from the sub-benches' --out/--scenario (a sub-parser's defaults would override them).
    p.add_argument("--out", dest="bench_out", type=Path, default=None,
                   help="output folder of the all-blocks bench (default out/bench)")
    p.add_argument("--quick", dest="bench_quick", action="store_true",
                   help="few repeats and sub-second simulated windows (a smoke run; figures are rough)")
    p.add_argument("--scenario", dest="bench_scenario", type=Path, default=None,
                   help="scenario YAML (default: models/scenarios/default.yaml)")
    sub = p.add_subparsers(dest="bench", metavar="BENCH")
    vision = sub.add_parser("vision", help="dot extraction, tracking and grasp end point on rendered images",
                            description="Measure the issue-4 vision figures on images rendered by the station "
                                        "and write metrics.json and scenario.yaml to --out.")
    vision.add_argument("--out", type=Path, default=Path("out/bench_vision"),
                        help="output folder (default out/bench_vision)")
    vision.add_argument("--scenario", type=Path, default=None,
                        help="scenario YAML (default: models/scenarios/default.yaml)")
    vision.add_argument("--poses", type=int, default=12, help="arm / pen poses for the centroid and grasp figures")
    vision.add_argument("--seed", type=int, default=0, help="random seed (poses, noise, window offsets)")
    vision.set_defaults(func=run_vision)
    cal = sub.add_parser("calibration", help="joint calibration optimization speed (8 stereo views) vs OpenCV")
    cal.add_argument("--out", type=Path, default=Path("out/bench_calibration"))
    cal.add_argument("--repeats", type=int, default=20)
    cal.set_defaults(func=run_calibration)
    station = sub.add_parser("station", help="real-time factors: plant + servo alone, and with both cameras")
    station.add_argument("--out", type=Path, default=Path("out/bench_station"))
    station.add_argument("--scenario", type=Path, default=None)
    station.add_argument("--sim-seconds", type=float, default=4.0)
    station.set_defaults(func=run_station)
    p.set_defaults(func=run_all)


def run_calibration(args):
    """Median wall time of the joint least squares (thesis 2.8) on 8 stereo views x 48 corners,
    with OpenCV's stereoCalibrate on the same observations measured in the same run."""
    _sub_bench_arguments_check(args)
    import numpy as np
    from ..calibration.bundle import bundle_adjust
    from ..calibration.opencv_reference import opencv_reference_calibration
    from ..calibration.pipeline import initial_estimate, make_synthetic_dataset
    with RunRecorder(args.out, "bench calibration") as rec:
        check_count(args.repeats, "--repeats", 1)
        observations, _, _ = make_synthetic_dataset(8, 0.1, seed=5)
        start, _ = initial_estimate(observations)
        bundle_adjust(observations, start)
        times = []
        for _ in range(args.repeats):
            t0 = time.perf_counter()
            bundle_adjust(observations, start)
            times.append(time.perf_counter() - t0)
        rec.metrics["joint_optimization_8_stereo_views_median_s"] = float(np.median(times))
        t0 = time.perf_counter()
        opencv_reference_calibration(observations, distortion="none")
        rec.metrics["opencv_reference_chain_s"] = time.perf_counter() - t0
        progress(f"bench calibration: joint optimization median {np.median(times) * 1000:.1f} ms "
                 f"(OpenCV chain {rec.metrics['opencv_reference_chain_s'] * 1000:.1f} ms); wrote {rec.out}")
    return 0


def run_station(args):
    """Real-time factors of the station: plant + servo alone and with both cameras at 30 Hz."""
    _sub_bench_arguments_check(args)
    from ..commands.scene import simulate_scene
    from ..scenario import load_scenario
    from ..station import identify_servo_time_constant
    with RunRecorder(args.out, "bench station") as rec:
        check_positive(args.sim_seconds, "--sim-seconds", "s")
        scenario = load_scenario(args.scenario)
        simulate_scene(scenario, 0.5, cameras=False)       # warm-up: first-use initialization
        plain, _, _ = simulate_scene(scenario, args.sim_seconds, cameras=False)
        rec.metrics["realtime_factor_plant_servo"] = plain["realtime_factor"]
        cams, _, _ = simulate_scene(scenario, args.sim_seconds, cameras=True)
        rec.metrics["realtime_factor_cameras_30hz"] = cams["realtime_factor"]
        rec.metrics["servo_time_constant_s"] = identify_servo_time_constant(scenario)["servo_time_constant_s"]
        progress(f"bench station: plant + servo {plain['realtime_factor']:.1f}x real time, with both cameras "
                 f"at 30 Hz {cams['realtime_factor']:.2f}x; wrote {rec.out}")
    return 0


def run_vision(args):
    _sub_bench_arguments_check(args)
    from ..scenario import load_scenario, save_scenario
    from ..vision.rendered_bench import run_rendered_vision_benchmarks

    with RunRecorder(args.out, "bench vision") as rec:
        check_count(args.poses, "--poses", 2)
        check_count(args.seed, "--seed", 0)
        scenario = load_scenario(args.scenario)
        save_scenario(scenario, rec.path("scenario.yaml"))
        progress(f"bench vision: scenario '{scenario.name}', rendered station images")
        metrics = run_rendered_vision_benchmarks(scenario, n_poses=args.poses, seed=args.seed,
                                                 progress=lambda message: progress(f"bench vision: {message}"))
        rec.metrics.update(metrics)
        rec.metrics["wall_seconds"] = time.perf_counter() - rec._start
        m = rec.metrics
        progress(f"bench vision: extract 4 dots {m['extract_4dots_median_ms']:.3f} ms "
                 f"(full frame {m['fullframe_cc_median_ms']:.3f} ms); centroid RMS "
                 f"{m['centroid_rms_px_noise_free']:.3f} / {m['centroid_rms_px_noise2']:.3f} px; Kalman "
                 f"{m['kalman_prediction_rms_px']:.2f} px vs previous {m['previous_position_prediction_rms_px']:.2f}"
                 f" px at 15 Hz; y_r {m['grasp_reference_error_px_noise_free']:.2f} / "
                 f"{m['grasp_reference_error_px_noisy']:.2f} px; wrote {rec.out}")
    return 0


#: Repeats and simulated windows (s) of ``vfdrake bench`` and ``vfdrake bench --quick``.
ALL_BLOCKS_SETTINGS = {
    "full": {"render": 30, "fast": 1000, "drake_ik": 50, "rls_samples": 900, "rls_batch": 200, "calibration": 10,
             "windows": {"plant_servo": 4.0, "station_cameras_30hz": 4.0, "grasp": 3.0, "draw": 4.0}},
    "quick": {"render": 3, "fast": 30, "drake_ik": 3, "rls_samples": 30, "rls_batch": 10, "calibration": 1,
              "windows": {"plant_servo": 0.5, "station_cameras_30hz": 0.3, "grasp": 0.4, "draw": 0.5}},
}


def _sub_bench_arguments_check(args):
    if getattr(args, "bench_out", None) is not None or getattr(args, "bench_quick", False):
        raise SystemExit(f"vfdrake bench {args.bench}: give --out after the sub-bench name "
                         f"(vfdrake bench {args.bench} --out DIR); --quick is for the all-blocks bench")


def _machine():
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


def run_all(args):
    """Every block against its comparison and the diagrams' real-time factors, in one run."""
    import numpy as np
    from ..analysis import block_timings as bt
    from ..calibration.pipeline import make_synthetic_dataset
    from ..control.ibvs import IbvsController
    from ..control.image_jacobian import depths_from_points
    from ..diagrams.common import calibration_from_station
    from ..geometry import make_pose, rotation_from_rotvec, transform_points
    from ..scenario import load_scenario, resolve_model_path, save_scenario
    from ..tool_geometry import gripper_dots_G
    from ..vision.dots import extract_dots
    from ..vision.kalman import KalmanParameters
    from ..vision.rendered_bench import RenderedScene

    mode = "quick" if args.bench_quick else "full"
    settings = ALL_BLOCKS_SETTINGS[mode]
    out = args.bench_out if args.bench_out is not None else Path("out/bench")
    timings, errors, realtime, state = [], {}, {}, {}

    def say(message):
        progress(f"bench: {message}")

    with RunRecorder(out, "bench") as rec:
        def block(label, key, function):
            """Run one block; a failure is recorded (table, metrics, exit code) and the others go on."""
            start = time.perf_counter()
            say(f"{label} ...")
            try:
                result = function()
            except Exception as error:          # noqa: BLE001 - reported, the bench goes on
                errors[label] = f"{type(error).__name__}: {error}"
                rec.metrics[f"{key}_error"] = errors[label]
                say(f"{label} FAILED: {errors[label]}")
                return None
            for t in result if isinstance(result, list) else [result] if isinstance(result, bt.BlockTiming) else []:
                timings.append(t)
                rec.metrics.update(bt.flat_metrics([t]))
                other = "" if t.comparison_median_ms is None else \
                    f", {t.comparison}: {t.comparison_median_ms:.4g} ms (ratio {t.ratio:.3g})"
                say(f"{t.block}: {t.median_ms:.4g} ms (median of {t.repeats}){other}")
            say(f"{label} done in {time.perf_counter() - start:.1f} s")
            return result

        def write_outputs():
            table = bt.block_table(timings, realtime, errors)
            rec.path("bench.md").write_text(
                f"# vfdrake bench ({mode})\n\nratio = comparison time / vfdrake time (> 1: vfdrake faster); for the "
                f"real-time factors, the diagram's real-time factor over that of the plant + servo alone.\n\n"
                + table)
            document = {"command": "bench", "mode": mode, "settings": settings, "machine_at_start": machine_at_start,
                        "machine_at_end": _machine(),
                        "scenario": state.get("scenario_name"),
                        "blocks": [dict(dataclasses.asdict(t), ratio=t.ratio) for t in timings],
                        "realtime_factors": realtime, "errors": errors, "table_markdown": table}
            from ..runio import to_jsonable
            rec.path("bench.json").write_text(json.dumps(to_jsonable(document), indent=2))
            return table

        machine_at_start = _machine()
        rec.metrics.update({"bench_mode": mode, "bench_settings": json.dumps(settings),
                            "load_average_1min_at_start": machine_at_start.get("load_average_1min")})
        try:
            scenario = load_scenario(args.bench_scenario)
            state["scenario_name"] = scenario.name
            save_scenario(scenario, rec.path("scenario.yaml"))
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

            block("render", "render", lambda: bt.time_render(scene, q_home, settings["render"]))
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

            say("grasp and draw controllers use the station's true camera parameters (the --ideal calibration)")
            rec.metrics["realtime_factor_calibration"] = calibration["source"]
            for n, (key, seconds) in enumerate(settings["windows"].items()):
                def diagram(key=key, seconds=seconds, first=n == 0):
                    r = bt.realtime_factor(scenario, key, seconds, calibration, warm_up=first)
                    realtime[key] = r
                    rec.metrics.update(bt.flat_metrics([], {key: r}))
                    rec.metrics[f"realtime_factor_{key}_window"] = r["window"]
                    say(f"real-time factor, {r['label']}: {r['realtime_factor']:.3g}x ({r['window']}, "
                        f"{r['wall_seconds']:.1f} s wall)")
                block(f"real-time factor: {bt.DIAGRAMS[key][0]}", f"realtime_factor_{key}", diagram)
        finally:
            table = write_outputs()
        print(table, end="", flush=True)
        rec.metrics["bench_failed_blocks"] = sorted(errors)
        say(f"{len(timings)} block timings, {len(realtime)} real-time factors, {len(errors)} failed; wrote {rec.out}")
    return 1 if errors else 0
