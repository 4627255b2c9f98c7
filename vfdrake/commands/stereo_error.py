"""``vfdrake stereo-error``: eq. (2.44) against a Monte Carlo of the servo converging (thesis 2.3).

Runs the 3-DOF IBVS closed loop on a point seen by two cameras with a constant random image error
(std ``--sigma`` px) on the measured features, for the parallel rig of Fig. 2.3 and a toed-in rig
over a grid of baselines and distances, and on the default scenario's camera rig (goal at the board
centre). Writes to ``--out`` (default ``out/stereo_error``): ``metrics.json`` (``cells``: per cell
the MC RMS dX, dY, dZ, the predictions ``first_order`` (2.44), ``exact`` (2.43 solve),
``rig_linear`` (the rig's own linearization), ``sigma_formula`` and the ratios MC/prediction;
``max_ratio_deviation`` over the grid against (2.44); per rig summaries; ``station_*`` keys),
``stereo_error.png`` (predicted and MC dX, dZ against distance per baseline), ``scenario.yaml``.
The run is :func:`vfdrake.runs.stereo_error.run_stereo_error`.
"""
from __future__ import annotations

from pathlib import Path

from ..runio import RunRecorder


def _parse_list(text, option):
    from ..errors import BadInputError, check_positive
    try:
        values = [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise BadInputError(f"{option}: expected comma-separated numbers (m), got {text!r}") from None
    if not values:
        raise BadInputError(f"{option}: give at least one value")
    return tuple(check_positive(v, option, "m") for v in values)


#: Example command lines shown under ``--help`` (vfdrake.cli adds them as the epilog).
EXAMPLES = [
    "vfdrake stereo-error --out out/stereo_error",
    "vfdrake stereo-error --trials 10 --sigma 1 --out out/stereo_error_1px",
    "vfdrake stereo-error --timing --offsets-ms 0,33 --speeds 2 --out out/stereo_timing",
]


def _parse_numbers(text, option, minimum=None):
    from ..errors import BadInputError
    try:
        values = tuple(float(v) for v in text.split(",") if v.strip())
    except ValueError:
        raise BadInputError(f"{option}: expected comma-separated numbers, got {text!r}") from None
    if not values or any(not (v > 0 if minimum is None else v >= minimum) for v in values):
        raise BadInputError(f"{option}: expected {'positive' if minimum is None else 'non-negative'} numbers, "
                            f"got {text!r}")
    return values


def register(subparsers):
    p = subparsers.add_parser("stereo-error", help="stereo error analysis (2.40-2.44) against a servo Monte Carlo",
                              description=__doc__.split("\n\n")[0])
    p.add_argument("--out", type=Path, default=Path("out/stereo_error"), help="output folder (default out/stereo_error)")
    p.add_argument("--trials", type=int, default=50, help="servo runs per cell (default 50)")
    p.add_argument("--sigma", type=float, default=0.5, help="image error std per coordinate, px (default 0.5)")
    p.add_argument("--seed", type=int, default=0, help="random seed of the image errors (default 0)")
    p.add_argument("--baselines", type=str, default="0.2,0.35,0.5,0.7,1.0", help="b values, m")
    p.add_argument("--distances", type=str, default="1.0,1.5,2.0,2.5", help="D values, m")
    p.add_argument("--gain", type=float, default=1.5, help="K_v, 1/s (default the drawing servo's 1.5)")
    p.add_argument("--rate", type=float, default=None, help="controller rate, Hz (default the scenario's)")
    p.add_argument("--scenario", type=Path, default=None, help="scenario for the station cell (default: default.yaml)")
    p.add_argument("--timing", action="store_true",
                   help="instead: time-stamped stereo (thesis 5.2) in the drawing diagram: the triangulated pen "
                        "marker's error against the truth with and without control.timestamp_compensation, per "
                        "camera-2 offset and tool speed (stereo_timing.md, stereo_timing.json)")
    p.add_argument("--offsets-ms", type=str, default="0,11,33", help="with --timing: camera 2's capture offsets, ms")
    p.add_argument("--speeds", type=str, default="1,2", help="with --timing: tool speeds, multiples of the defaults")
    p.add_argument("--sim-seconds", type=float, default=40.0, help="with --timing: each drawing's simulated time, s")
    p.set_defaults(func=run)


def run(args):
    from ..errors import check_count, check_output_dir, check_positive
    from ..runs.stereo_error import run_stereo_error

    check_output_dir(args.out)
    if args.timing:
        from ..errors import check_sim_seconds
        from ..runs.stereo_timing import run_stereo_timing
        with RunRecorder(args.out, "stereo-error --timing") as rec:
            offsets = tuple(v / 1000.0 for v in _parse_numbers(args.offsets_ms, "--offsets-ms", minimum=0.0))
            speeds = _parse_numbers(args.speeds, "--speeds")
            run_stereo_timing(args.scenario, rec.out, offsets_s=offsets, speed_factors=speeds,
                              sim_seconds=check_sim_seconds(args.sim_seconds), metrics=rec.metrics)
        return 0
    with RunRecorder(args.out, "stereo-error") as rec:
        check_positive(args.sigma, "--sigma", "px")
        check_count(args.trials, "--trials", 2)
        check_positive(args.gain, "--gain", "1/s")
        baselines = _parse_list(args.baselines, "--baselines")
        distances = _parse_list(args.distances, "--distances")
        run_stereo_error(args.scenario, rec.out, sigma_px=args.sigma, trials=args.trials, seed=args.seed,
                         baselines=baselines, distances=distances, gain=args.gain, rate_hz=args.rate,
                         metrics=rec.metrics)
    return 0
