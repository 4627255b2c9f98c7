"""``vfdrake calibrate``: calibrate the camera rig and the robot (thesis 2.2, 3.1; issue 3).

Modes (exactly one):

* ``--corners FILE.npz``: saved observations (DESIGN.md section 4).
* ``--images DIR --pattern COLSxROWS --square METRES [--pose-units m|mm]``: photographs of a
  real rig (``DIR/cam1``, optional ``DIR/cam2``, optional ``DIR/poses.txt``).
* ``--montecarlo [--trials T] [--sigmas 0.05,0.1,0.2,0.5,1]``: thesis Figures 3.1-3.5 and
  Tables 3.1-3.4 on synthetic thesis-like data.
* ``--simulate [--scenario FILE] [--poses N] [--sigma PX]``: rendered images in the Drake
  station, via ``vfdrake.calibration.simulate.run_simulated_calibration(args, metrics=...)``,
  which adds its measurements to the run's metrics dict as it goes, writes ``scenario.yaml`` and
  the first view's PNG images, and returns ``(observations, result, truth)`` (truth may be None)
  or a metrics dict it has written itself.

Each writes ``--out DIR`` (default ``out/calibrate``): ``calibration.yaml``, ``corners.npz``,
``metrics.json`` (issue-3 keys where the truth is known, always ``rms_px`` and ``wall_seconds``);
a failed run still writes ``metrics.json`` with an ``error`` key.
"""
from __future__ import annotations

import time
from pathlib import Path

from ..errors import BadInputError, check_count, check_positive, millimetre_hint
from ..runio import RunRecorder, progress

#: Largest plausible chessboard square, m (a larger --square was given in millimetres).
MAX_SQUARE_M = 0.5


def _pattern(text):
    try:
        cols, rows = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise BadInputError(f"--pattern: expected COLSxROWS inner corners like 8x6, got {text!r}") from None
    if cols < 2 or rows < 2:
        raise BadInputError(f"--pattern: needs at least 2x2 inner corners, got {text!r}")
    return cols, rows


def _square(value):
    check_positive(value, "--square", "m")
    if value > MAX_SQUARE_M:
        raise BadInputError(f"--square: {value:g} m is implausible for a chessboard square, expected up to "
                            f"{MAX_SQUARE_M:g} m{millimetre_hint(value, MAX_SQUARE_M)}")
    return float(value)


def _sigmas(text):
    try:
        values = [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise BadInputError(f"--sigmas: expected comma-separated pixel noise levels, got {text!r}") from None
    if not values:
        raise BadInputError("--sigmas: no values")
    for value in values:
        check_positive(value, "--sigmas", "px")
    return values


def check_arguments(args):
    """Option checks of every mode (BadInputError naming the option)."""
    if args.montecarlo or args.simulate:
        check_count(args.poses, "--poses", 3)
    if args.montecarlo:
        check_count(args.trials, "--trials", 1)
        _sigmas(args.sigmas)
    if args.simulate:
        check_positive(args.sigma, "--sigma", "px", inclusive=True)
    if args.images is not None:
        if args.pattern is None or args.square is None:
            raise BadInputError("--images needs --pattern COLSxROWS and --square METRES")
        _pattern(args.pattern)
        _square(args.square)


def register(subparsers):
    p = subparsers.add_parser("calibrate", help="calibrate cameras + robot (Zhang, Tsai-Lenz, joint least squares)",
                              description=__doc__.split("\n\n")[0])
    mode = p.add_mutually_exclusive_group(required=True)
    mode.add_argument("--corners", type=Path, help="observations file corners.npz")
    mode.add_argument("--images", type=Path, help="image folder DIR with cam1/, [cam2/], [poses.txt]")
    mode.add_argument("--montecarlo", action="store_true", help="thesis Figures 3.1-3.5 on synthetic data")
    mode.add_argument("--simulate", action="store_true", help="rendered images in the Drake station")
    p.add_argument("--out", type=Path, default=Path("out/calibrate"), help="output folder (default out/calibrate)")
    p.add_argument("--pattern", type=str, default=None, help="inner corners COLSxROWS, e.g. 8x6 (--images)")
    p.add_argument("--square", type=float, default=None, help="square size in metres (--images)")
    p.add_argument("--pose-units", choices=("m", "mm"), default="m", help="translation units in poses.txt")
    p.add_argument("--setup", choices=("eye-to-hand", "eye-in-hand", "camera-only"), default=None,
                   help="default: from the file / eye-to-hand with poses, camera-only without")
    p.add_argument("--distortion", choices=("none", "radial"), default="none", help="lens model of the final step")
    p.add_argument("--no-skew", action="store_true", help="force gamma = 0 (OpenCV's model)")
    p.add_argument("--loss", default="linear", choices=("linear", "huber", "soft_l1", "cauchy"),
                   help="least-squares loss (default linear)")
    p.add_argument("--trials", type=int, default=10, help="Monte Carlo noise draws per sigma (default 10)")
    p.add_argument("--sigmas", type=str, default="0.05,0.1,0.2,0.5,1", help="Monte Carlo pixel noise levels")
    p.add_argument("--scenario", type=Path, default=None, help="scenario YAML (--simulate)")
    p.add_argument("--poses", type=int, default=8, help="robot poses (--simulate, --montecarlo; default 8)")
    p.add_argument("--sigma", type=float, default=0.0, help="added pixel noise (--simulate)")
    p.set_defaults(func=run)


def _write_result(run, observations, result, truth=None):
    from ..calibration.io import save_corners_npz, write_calibration_yaml
    from ..calibration.pipeline import compare_with_truth

    save_corners_npz(run.path("corners.npz"), observations)
    write_calibration_yaml(run.path("calibration.yaml"), result)
    if truth is not None:
        run.metrics.update(compare_with_truth(result, truth))
    run.metrics["rms_px"] = result.rms_px
    run.metrics["before_rms_px"] = result.initial_rms_px
    run.metrics["wall_seconds"] = result.wall_seconds
    run.metrics["joint_optimization_seconds"] = result.step_seconds.get("joint_optimization_seconds")
    run.metrics["num_views"] = observations.num_views
    run.metrics["num_cameras"] = observations.num_cameras
    run.metrics["setup"] = result.setup
    for k, rms in enumerate(result.bundle.per_camera_rms_px):
        run.metrics[f"cam{k + 1}_rms_px"] = rms


def _run_corners(args, run):
    from ..calibration.io import load_corners_npz
    from ..calibration.pipeline import calibrate

    observations = load_corners_npz(args.corners, setup=args.setup)
    result = calibrate(observations, distortion=args.distortion, skew=not args.no_skew, loss=args.loss)
    _write_result(run, observations, result)
    progress(f"calibrated {observations.num_cameras} camera(s) from {observations.num_views} views: "
             f"RMS {result.rms_px:.3f} px")


def _run_images(args, run):
    from ..calibration.io import load_image_folder, save_corners_npz
    from ..calibration.pipeline import calibrate

    from ..calibration.observations import CalibrationError

    def record(report):
        run.metrics["skipped_images"] = [f"{name}: {reason}" for name, reason in report.skipped]
        run.metrics["usable_views"] = list(report.used_views)
        run.metrics["image_size"] = report.image_size
        for name, count in report.boards_found.items():
            run.metrics[f"{name}_views_with_board"] = count

    try:
        observations, report = load_image_folder(args.images, _pattern(args.pattern), _square(args.square),
                                                 pose_units=args.pose_units, setup=args.setup, progress=progress)
    except CalibrationError as error:
        if getattr(error, "report", None) is not None:
            record(error.report)  # the failed run still says what it read and why images were skipped
        raise
    save_corners_npz(run.path("corners.npz"), observations)  # kept even if the calibration fails
    for name, reason in report.skipped:
        progress(f"skipped {name}: {reason}")
    record(report)
    run.metrics["num_views"] = observations.num_views
    run.metrics["num_cameras"] = observations.num_cameras
    result = calibrate(observations, distortion=args.distortion, skew=not args.no_skew, loss=args.loss)
    _write_result(run, observations, result)
    progress(f"calibrated {observations.num_cameras} camera(s) from {observations.num_views} views "
             f"({len(report.skipped)} images skipped): RMS {result.rms_px:.3f} px")


def _run_montecarlo(args, run):
    from ..calibration.montecarlo import run_monte_carlo, subset_comparison, write_monte_carlo_outputs
    from ..calibration.pipeline import calibrate, make_synthetic_dataset

    sigmas = _sigmas(args.sigmas)
    setup = args.setup or "eye-to-hand"
    results = run_monte_carlo(sigmas=sigmas, trials=args.trials, num_poses=args.poses, setup=setup,
                              skew=not args.no_skew, progress=progress)
    reference_sigma = min(sigmas, key=lambda s: abs(s - 0.1))
    observations, truth, _ = make_synthetic_dataset(num_poses=args.poses, sigma_px=reference_sigma, seed=0,
                                                    setup=setup)
    subsets = subset_comparison(observations, skew=not args.no_skew)
    write_monte_carlo_outputs(results, run.out, subsets=subsets)
    result = calibrate(observations, skew=not args.no_skew)
    _write_result(run, observations, result, truth)
    index = sigmas.index(reference_sigma)
    for key, values in results["metrics"].items():
        run.metrics[f"montecarlo_mean_{key}"] = values[index]
    for key, values in results["crb"].items():
        run.metrics[f"montecarlo_crb_{key}"] = values[index]
    run.metrics["montecarlo_sigma_px"] = reference_sigma
    run.metrics["montecarlo_trials"] = args.trials
    run.metrics["montecarlo_wall_seconds"] = results["wall_seconds"]


def _run_simulate(args, run):
    try:
        from ..calibration.simulate import run_simulated_calibration
    except ModuleNotFoundError as error:
        if error.name and error.name.endswith("calibration.simulate"):
            raise RuntimeError("vfdrake calibrate --simulate: vfdrake.calibration.simulate is not available in "
                               "this checkout yet (it renders the station's cameras)") from None
        raise
    outcome = run_simulated_calibration(args, metrics=run.metrics)  # fills run.metrics as it goes
    if isinstance(outcome, dict):
        run.metrics.update(outcome)
        return
    observations, result, truth = outcome
    _write_result(run, observations, result, truth)


def run(args):
    start = time.perf_counter()
    modes = {"corners": _run_corners, "images": _run_images, "montecarlo": _run_montecarlo,
             "simulate": _run_simulate}
    mode = next(name for name in modes if getattr(args, name))
    try:
        with RunRecorder(args.out, command=f"calibrate --{mode}") as run_recorder:
            check_arguments(args)
            modes[mode](args, run_recorder)
            run_recorder.metrics["run_wall_seconds"] = time.perf_counter() - start
    except BadInputError:
        raise  # vfdrake.cli prints it and exits 2; metrics.json has the error
    except (ValueError, RuntimeError) as error:  # CalibrationError is a ValueError
        progress(f"calibrate failed: {error} (see {args.out / 'metrics.json'})")
        return 1
    progress(f"wrote {args.out}")
    return 0
