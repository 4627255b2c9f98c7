"""``vfdrake bench``: benchmarks (numbers, not tests): ``vision``, ``calibration``, ``station``.

``vfdrake bench vision [--out DIR] [--scenario FILE]`` (default ``out/bench_vision``) renders the
station's cameras and writes ``metrics.json`` and the resolved ``scenario.yaml``. The work is
done by :func:`vfdrake.runs.vision_bench.run_rendered_vision_benchmarks`; the keys:

* ``extract_4dots_median_ms``, ``extract_4dots_per_window_median_ms``, ``fullframe_cc_median_ms``,
  ``fullframe_cc_over_extract_4dots_ratio`` (windowed extraction of the gripper's four dots, batched
  and one window at a time, vs one full-frame connected-components pass, interleaved on the same
  rendered 320 x 240 frame in the same run; ``extract_4dots_after_fullframe_median_ms``: batched,
  each call right after a full-frame pass, i.e. with cold caches);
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

The runs are :mod:`vfdrake.runs.bench` (``run_all_blocks``, ``run_vision_bench``,
``run_calibration_bench``, ``run_station_bench``); this module parses and checks the options.
"""
from __future__ import annotations

from pathlib import Path

from ..errors import BadInputError, check_count, check_sim_seconds
from ..runio import RunRecorder


#: Example command lines shown under ``--help`` of each parser (vfdrake.cli adds them as the epilog).
EXAMPLES = {
    "bench": ["vfdrake bench --quick --out out/bench_quick", "vfdrake bench --out out/bench"],
    "bench vision": ["vfdrake bench vision --out out/bench_vision", "vfdrake bench vision --poses 6 --seed 1"],
    "bench calibration": ["vfdrake bench calibration --repeats 5 --out out/bench_calibration"],
    "bench station": ["vfdrake bench station --sim-seconds 2 --out out/bench_station"],
}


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
                            description="Measure the vision figures (dot extraction, tracking, grasp end point) on images rendered by the station "
                                        "and write metrics.json and scenario.yaml to --out.")
    vision.add_argument("--out", type=Path, default=Path("out/bench_vision"),
                        help="output folder (default out/bench_vision)")
    vision.add_argument("--scenario", type=Path, default=None,
                        help="scenario YAML (default: models/scenarios/default.yaml)")
    vision.add_argument("--poses", type=int, default=12, help="arm / pen poses for the centroid and grasp figures")
    vision.add_argument("--seed", type=int, default=0, help="random seed (poses, noise, window offsets)")
    vision.set_defaults(func=run_vision)
    cal = sub.add_parser("calibration", help="joint calibration optimization speed (8 stereo views) vs OpenCV")
    cal.add_argument("--out", type=Path, default=Path("out/bench_calibration"),
                     help="output folder (default out/bench_calibration)")
    cal.add_argument("--repeats", type=int, default=20, help="timed repeats of each optimization (default 20)")
    cal.set_defaults(func=run_calibration)
    station = sub.add_parser("station", help="real-time factors: plant + servo alone, and with both cameras")
    station.add_argument("--out", type=Path, default=Path("out/bench_station"),
                         help="output folder (default out/bench_station)")
    station.add_argument("--scenario", type=Path, default=None,
                         help="scenario YAML (default: models/scenarios/default.yaml)")
    station.add_argument("--sim-seconds", type=float, default=4.0, help="simulated time of each motion, s (default 4)")
    station.set_defaults(func=run_station)
    p.set_defaults(func=run_all)


def _sub_bench_arguments_check(args):
    if getattr(args, "bench_out", None) is not None or getattr(args, "bench_quick", False):
        raise BadInputError(f"give --out after the sub-bench name "
                            f"(vfdrake bench {args.bench} --out DIR); --quick is for the all-blocks bench")


def run_calibration(args):
    """``vfdrake bench calibration``: :func:`vfdrake.runs.bench.run_calibration_bench`."""
    _sub_bench_arguments_check(args)
    from ..runs.bench import run_calibration_bench

    with RunRecorder(args.out, "bench calibration") as rec:
        check_count(args.repeats, "--repeats", 1)
        run_calibration_bench(rec.out, repeats=args.repeats, metrics=rec.metrics)
    return 0


def run_station(args):
    """``vfdrake bench station``: :func:`vfdrake.runs.bench.run_station_bench`."""
    _sub_bench_arguments_check(args)
    from ..runs.bench import run_station_bench

    with RunRecorder(args.out, "bench station") as rec:
        check_sim_seconds(args.sim_seconds)
        run_station_bench(args.scenario, rec.out, sim_seconds=args.sim_seconds, metrics=rec.metrics)
    return 0


def run_vision(args):
    """``vfdrake bench vision``: :func:`vfdrake.runs.bench.run_vision_bench`."""
    _sub_bench_arguments_check(args)
    from ..runs.bench import run_vision_bench

    with RunRecorder(args.out, "bench vision") as rec:
        check_count(args.poses, "--poses", 2)
        check_count(args.seed, "--seed", 0)
        run_vision_bench(args.scenario, rec.out, poses=args.poses, seed=args.seed, metrics=rec.metrics)
    return 0


def run_all(args):
    """``vfdrake bench [--quick]``: :func:`vfdrake.runs.bench.run_all_blocks`; exit code 1 if a block failed."""
    from ..runs.bench import run_all_blocks

    out = args.bench_out if args.bench_out is not None else Path("out/bench")
    with RunRecorder(out, "bench") as rec:
        result = run_all_blocks(args.bench_scenario, rec.out, quick=args.bench_quick, metrics=rec.metrics)
    return 1 if result["errors"] else 0
