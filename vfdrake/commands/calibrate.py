"""``vfdrake calibrate``: calibrate the camera rig and the robot (thesis 2.2, 3.1).

Modes (exactly one):

* ``--corners FILE.npz``: saved observations (DESIGN.md section 4).
* ``--images DIR --pattern COLSxROWS --square METRES [--pose-units m|mm]``: photographs of a
  real rig (``DIR/cam1``, optional ``DIR/cam2``, optional ``DIR/poses.txt``). Camera-only takes
  ``--square`` in any length unit (OpenCV's samples use 1: translations in squares); robot setups
  in metres (the robot's poses fix the unit).
* ``--montecarlo [--trials T] [--sigmas 0.05,0.1,0.2,0.5,1]``: thesis Figures 3.1-3.5 and
  Tables 3.1-3.4 on synthetic thesis-like data; ``--montecarlo --std-check N`` instead compares
  the reported standard deviations with the spread over N seeded re-draws of the tests' outlier
  case (Cauchy and linear loss) and prints the ratios (``std_check.json``).
* ``--simulate [--scenario FILE] [--poses N] [--sigma PX]``: rendered images in the Drake
  station; also writes ``scenario.yaml``, the first view's PNG images and every view's corners, enlarged.

Each writes ``--out DIR`` (default ``out/calibrate``): ``calibration.yaml``, ``corners.npz``,
``metrics.json`` (the errors against the truth where it is known, always ``rms_px``,
``solve_wall_seconds`` (the calibration's solve) and ``wall_seconds`` (the whole run));
a failed run still writes ``metrics.json`` with an ``error`` key. ``--export opencv,ros`` also
writes each camera as ``opencv/cameraN.yml`` and ``ros/cameraN.yaml``
(:func:`vfdrake.calibration.io.export_camera_files`); a ``calibration.yaml`` camera may take its
intrinsics from such a file (``intrinsics_file``, schema in :mod:`vfdrake.calibration.io`).

Each mode is one function of :mod:`vfdrake.runs.calibration` (``calibrate_from_corners``,
``calibrate_from_images``, ``calibrate_monte_carlo``, ``calibrate_simulated``); this module parses
and checks the options.
"""
from __future__ import annotations

from pathlib import Path

from ..errors import BadInputError, check_count, check_positive, millimetre_hint
from ..runio import RunRecorder, progress

#: Largest plausible chessboard square of a robot setup, m (larger: --square was not given in metres).
MAX_SQUARE_M = 0.5
#: Smallest plausible chessboard square, m: a --square over MAX_SQUARE_M gets the millimetre hint
#: only if it is at least this many millimetres.
MIN_SQUARE_M = 0.002


def _pattern(text):
    try:
        cols, rows = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise BadInputError(f"--pattern: expected COLSxROWS inner corners like 8x6, got {text!r}") from None
    if cols < 2 or rows < 2:
        raise BadInputError(f"--pattern: needs at least 2x2 inner corners, got {text!r}")
    return cols, rows


def _square(value, setup):
    """``--square``: finite and positive; in metres (at most MAX_SQUARE_M) for a robot setup.

    Camera-only accepts any length unit (the translations then have it, :func:`square_in_metres`).
    """
    check_positive(value, "--square", "m (camera-only: any length unit)")
    if setup != "camera-only" and value > MAX_SQUARE_M:
        hint = millimetre_hint(value, MAX_SQUARE_M) if value >= 1000.0 * MIN_SQUARE_M else ""
        raise BadInputError(f"--square: {value:g} m is implausible for a chessboard square, expected up to "
                            f"{MAX_SQUARE_M:g} m: the {setup} setup's robot poses are in metres, so the "
                            f"square must be too{hint}")
    return float(value)


def square_in_metres(value):
    """Whether a camera-only ``--square`` reads as metres (False: a board unit such as OpenCV's 1)."""
    return float(value) <= MAX_SQUARE_M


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


def _export_formats(text):
    """``--export opencv,ros`` as a tuple of formats (None: no export)."""
    from ..runs.calibration import EXPORT_FORMATS

    if text is None:
        return None
    formats = tuple(v.strip().lower() for v in text.split(",") if v.strip())
    unknown = [f for f in formats if f not in EXPORT_FORMATS]
    if unknown or not formats:
        raise BadInputError(f"--export: expected a comma-separated subset of {','.join(EXPORT_FORMATS)}, "
                            f"got {text!r}")
    return tuple(dict.fromkeys(formats))


def check_arguments(args):
    """Option checks of every mode (BadInputError naming the option)."""
    if args.montecarlo or args.simulate:
        check_count(args.poses, "--poses", 3)
    if args.std_check is not None:
        if not args.montecarlo:
            raise BadInputError("--std-check N: only with --montecarlo")
        check_count(args.std_check, "--std-check", 3)
        if args.export is not None:
            raise BadInputError("--export: --montecarlo --std-check writes no calibration to export")
    if args.montecarlo:
        check_count(args.trials, "--trials", 1)
        _sigmas(args.sigmas)
    if args.simulate:
        check_positive(args.sigma, "--sigma", "px", inclusive=True)
    _export_formats(args.export)
    if args.compare_opencv and not (args.images is not None or args.corners is not None):
        raise BadInputError("--compare-opencv: compares a calibration of --images or --corners with OpenCV's")
    if args.images is not None:
        if args.pattern is None or args.square is None:
            raise BadInputError("--images needs --pattern COLSxROWS and --square METRES")
        _pattern(args.pattern)
        _square(args.square, _images_setup(args))


def _images_setup(args):
    from ..runs.calibration import image_folder_setup

    return image_folder_setup(args.images, args.setup)


#: Example command lines shown under ``--help`` (vfdrake.cli adds them as the epilog).
EXAMPLES = [
    "vfdrake calibrate --simulate --out out/calibrate",
    "vfdrake calibrate --images tests/data/opencv_stereo --pattern 9x6 --square 1 --setup camera-only --out out/calibrate_photos",
    "vfdrake calibrate --montecarlo --trials 10 --out out/calibrate_mc",
]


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
    p.add_argument("--square", type=float, default=None,
                   help="square size (--images): metres with robot poses; camera-only any unit, e.g. 1 (one square)")
    p.add_argument("--pose-units", choices=("m", "mm"), default="m", help="translation units in poses.txt")
    p.add_argument("--setup", choices=("eye-to-hand", "eye-in-hand", "camera-only"), default=None,
                   help="default: from the file / eye-to-hand with poses, camera-only without")
    p.add_argument("--distortion", choices=("auto", "none", "k1", "radial", "opencv5"), default="auto",
                   help="lens model of the final step: none, k1 (radial, first term), radial (k1, k2), opencv5 "
                        "(OpenCV's k1, k2, p1, p2, k3); auto (default): k1 for --simulate on a scenario whose cameras "
                        "have a lens distortion, none otherwise")
    p.add_argument("--no-skew", action="store_true", help="force gamma = 0 (OpenCV's model)")
    p.add_argument("--loss", default="linear", choices=("linear", "huber", "soft_l1", "cauchy"),
                   help="least-squares loss (default linear)")
    p.add_argument("--export", type=str, default=None, metavar="opencv,ros",
                   help="also write each camera as OpenCV (opencv/cameraN.yml, cv::FileStorage) and/or ROS "
                        "camera_info (ros/cameraN.yaml) files next to calibration.yaml; a dropped skew is reported")
    p.add_argument("--compare-opencv", action="store_true",
                   help="camera-only (--images, --corners): also calibrate with cv2.stereoCalibrate (same views, same "
                        "lens model, all intrinsics free) and print/record the focal lengths and RMS of both")
    p.add_argument("--trials", type=int, default=10, help="Monte Carlo noise draws per sigma (default 10)")
    p.add_argument("--std-check", type=int, default=None, metavar="N",
                   help="with --montecarlo: reported std / Monte Carlo spread over N re-draws of the outlier case")
    p.add_argument("--sigmas", type=str, default="0.05,0.1,0.2,0.5,1", help="Monte Carlo pixel noise levels")
    p.add_argument("--scenario", type=Path, default=None, help="scenario YAML (--simulate)")
    p.add_argument("--poses", type=int, default=8, help="robot poses (--simulate, --montecarlo; default 8)")
    p.add_argument("--sigma", type=float, default=0.0, help="added pixel noise (--simulate)")
    p.set_defaults(func=run)


def _run_mode(mode, args, out, metrics):
    """Call the mode's function of :mod:`vfdrake.runs.calibration` with the parsed options."""
    from ..runs import calibration as runs

    # auto: resolved by calibrate_simulated from the scenario's lenses; none for real data.
    distortion = "none" if args.distortion == "auto" and mode != "simulate" else args.distortion
    model = {"distortion": distortion, "skew": not args.no_skew, "loss": args.loss}
    if mode == "corners":
        runs.calibrate_from_corners(args.corners, out, setup=args.setup, metrics=metrics,
                                    compare_opencv=args.compare_opencv, **model)
    elif mode == "images":
        square = _square(args.square, _images_setup(args))
        runs.calibrate_from_images(args.images, out, pattern=_pattern(args.pattern), square=square,
                                   square_in_metres=square_in_metres(square), pose_units=args.pose_units,
                                   setup=args.setup, metrics=metrics, compare_opencv=args.compare_opencv, **model)
    elif mode == "montecarlo" and args.std_check is not None:
        runs.calibrate_std_check(out, draws=args.std_check, metrics=metrics)
    elif mode == "montecarlo":
        runs.calibrate_monte_carlo(out, sigmas=_sigmas(args.sigmas), trials=args.trials, num_poses=args.poses,
                                   setup=args.setup, skew=not args.no_skew, metrics=metrics)
    else:
        runs.calibrate_simulated(out, scenario=args.scenario, poses=args.poses, sigma_px=args.sigma,
                                 metrics=metrics, **model)
    if args.export is not None:
        runs.export_calibration(out, _export_formats(args.export), metrics=metrics)


def run(args):
    mode = next(name for name in ("corners", "images", "montecarlo", "simulate") if getattr(args, name))
    # Bad input and every CalibrationError (an expected failure of these data) propagate:
    # vfdrake.cli prints one line and exits 2 (metrics.json has the error); anything else is a
    # bug: one line and error.log's traceback, exit 1.
    with RunRecorder(args.out, command=f"calibrate --{mode}") as run_recorder:
        check_arguments(args)
        _run_mode(mode, args, run_recorder.out, run_recorder.metrics)
    progress(f"wrote {args.out}")
    return 0
