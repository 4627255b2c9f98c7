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
"""
from __future__ import annotations

import time
from pathlib import Path

from ..runio import RunRecorder, progress


def register(subparsers):
    p = subparsers.add_parser("bench", help="benchmarks (vision: the issue-4 figures on rendered images)",
                              description=__doc__.split("\n\n")[0])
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
    p.set_defaults(func=lambda args: (p.print_help(), 0)[1])


def run_calibration(args):
    """Median wall time of the joint least squares (thesis 2.8) on 8 stereo views x 48 corners,
    with OpenCV's stereoCalibrate on the same observations measured in the same run."""
    import numpy as np
    from ..calibration.bundle import bundle_adjust
    from ..calibration.opencv_reference import opencv_reference_calibration
    from ..calibration.pipeline import initial_estimate, make_synthetic_dataset
    with RunRecorder(args.out, "bench calibration") as rec:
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
    from ..commands.scene import simulate_scene
    from ..scenario import load_scenario
    from ..station import identify_servo_time_constant
    with RunRecorder(args.out, "bench station") as rec:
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
    from ..scenario import load_scenario, save_scenario
    from ..vision.rendered_bench import run_rendered_vision_benchmarks

    if args.poses < 2:
        raise SystemExit("vfdrake bench vision: --poses must be at least 2")
    with RunRecorder(args.out, "bench vision") as rec:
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
