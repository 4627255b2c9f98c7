"""``vfdrake stereo-error``: eq. (2.44) against a Monte Carlo of the servo converging (thesis 2.3).

Runs the 3-DOF IBVS closed loop on a point seen by two cameras with a constant random image error
(std ``--sigma`` px) on the measured features, for the parallel rig of Fig. 2.3 and a toed-in rig
over a grid of baselines and distances, and on the default scenario's camera rig (goal at the board
centre). Writes to ``--out`` (default ``out/stereo_error``): ``metrics.json`` (``cells``: per cell
the MC RMS dX, dY, dZ, the predictions ``first_order`` (2.44), ``exact`` (2.43 solve),
``rig_linear`` (the rig's own linearization), ``sigma_formula`` and the ratios MC/prediction;
``max_ratio_deviation`` over the grid against (2.44); per rig summaries; ``station_*`` keys),
``stereo_error.png`` (predicted and MC dX, dZ against distance per baseline), ``scenario.yaml``.
"""
from __future__ import annotations

import math
from pathlib import Path

from ..runio import RunRecorder, progress


def _parse_list(text, option):
    from ..errors import BadInputError, check_positive
    try:
        values = [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise BadInputError(f"{option}: expected comma-separated numbers (m), got {text!r}") from None
    if not values:
        raise BadInputError(f"{option}: give at least one value")
    return tuple(check_positive(v, option, "m") for v in values)


def register(subparsers):
    p = subparsers.add_parser("stereo-error", help="stereo error analysis (2.40-2.44) against a servo Monte Carlo",
                              description=__doc__.split("\n\n")[0])
    p.add_argument("--out", type=Path, default=Path("out/stereo_error"), help="output folder")
    p.add_argument("--trials", type=int, default=50, help="servo runs per cell (default 50)")
    p.add_argument("--sigma", type=float, default=0.5, help="image error std per coordinate, px (default 0.5)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--baselines", type=str, default="0.2,0.35,0.5,0.7,1.0", help="b values, m")
    p.add_argument("--distances", type=str, default="1.0,1.5,2.0,2.5", help="D values, m")
    p.add_argument("--gain", type=float, default=1.5, help="K_v, 1/s (default the drawing servo's 1.5)")
    p.add_argument("--rate", type=float, default=None, help="controller rate, Hz (default the scenario's)")
    p.add_argument("--scenario", type=Path, default=None, help="scenario for the station cell (default: default.yaml)")
    p.set_defaults(func=run)


def run(args):
    from ..analysis.stereo_error import (
        THESIS_FOCAL_LENGTH_PX, plot_grid, run_cell, run_grid, station_rig, summarize_grid,
        worst_case_servo_errors, parallel_rig,
    )
    from ..errors import check_count, check_output_dir, check_positive
    from ..scenario import load_scenario, save_scenario

    check_output_dir(args.out)
    with RunRecorder(args.out, "stereo_error") as rec:
        m = rec.metrics
        check_positive(args.sigma, "--sigma", "px")
        check_count(args.trials, "--trials", 2)
        check_positive(args.gain, "--gain", "1/s")
        baselines = _parse_list(args.baselines, "--baselines")
        distances = _parse_list(args.distances, "--distances")
        scenario = load_scenario(args.scenario)
        save_scenario(scenario, rec.path("scenario.yaml"))
        rate = check_positive(args.rate if args.rate is not None else scenario.control.rate_hz, "--rate", "Hz")
        servo = {"gain": args.gain, "time_step": 1.0 / rate}
        m.update({"sigma_px": args.sigma, "trials_per_cell": args.trials, "seed": args.seed,
                  "baselines_m": list(baselines), "distances_m": list(distances),
                  "focal_length_px": THESIS_FOCAL_LENGTH_PX, "servo_gain_per_s": args.gain,
                  "servo_time_step_s": 1.0 / rate, "scenario": scenario.name,
                  "sigma_formula_ratio_sampling_std": 1.0 / math.sqrt(2.0 * args.trials)})
        progress(f"stereo-error: {2 * len(baselines) * len(distances)} cells x {args.trials} servo runs, "
                 f"sigma {args.sigma} px, K_v {args.gain}/s at {rate:g} Hz")
        m["cells"] = []              # filled cell by cell: a failed run still writes the cells it measured
        cells = run_grid(args.sigma, args.trials, args.seed, baselines, distances, progress=progress,
                         on_cell=lambda cell: m["cells"].append(cell.flat()), **servo)
        m.update(summarize_grid(cells))
        rig = station_rig(scenario)
        progress(f"stereo-error: station cell (scenario '{scenario.name}', b = {rig.baseline:.3f} m, "
                 f"D = {rig.distance:.3f} m, goal at the board centre)")
        station = run_cell(rig, args.sigma, args.trials, args.seed, **servo)
        m.update({f"station_{k}": v for k, v in station.flat().items()})
        m["station_goal_B_m"] = rig.p_BGoal.tolist()
        m["station_within_tolerance_first_order"] = station.max_ratio_deviation("first_order") <= 0.2
        thesis_dX, thesis_dZ = worst_case_servo_errors(parallel_rig(0.7, 2.0, THESIS_FOCAL_LENGTH_PX), 1.0, **servo)
        station_dX, station_dZ = worst_case_servo_errors(rig, 1.0, **servo)
        m.update({"worst_case_servo_dX_thesis_rig_m": thesis_dX, "worst_case_servo_dZ_thesis_rig_m": thesis_dZ,
                  "worst_case_servo_dX_station_m": station_dX, "worst_case_servo_dZ_station_m": station_dZ})
        plot_grid(rec.path("stereo_error.png"), cells, station)
        progress(f"stereo-error: max |MC/(2.44) - 1| = {m['max_ratio_deviation']:.3f} over the grid "
                 f"(parallel {m['max_ratio_deviation_parallel_first_order']:.4f}, "
                 f"toed-in {m['max_ratio_deviation_toed_in_first_order']:.3f}; "
                 f"toed-in against its own linearization {m['max_ratio_deviation_toed_in_rig_linear']:.4f})")
        for line in m.get("toed_in_cells_outside_tolerance", []):
            progress(f"stereo-error: toed-in cell outside 20 %: {line}")
        progress(f"stereo-error: station RMS dX {station.mc_rms_m['dX'] * 1e3:.2f} mm, "
                 f"dY {station.mc_rms_m['dY'] * 1e3:.2f} mm, dZ {station.mc_rms_m['dZ'] * 1e3:.2f} mm "
                 f"(MC/(2.44) {station.ratio['first_order']['dX']:.3f}, {station.ratio['first_order']['dY']:.3f}, "
                 f"{station.ratio['first_order']['dZ']:.3f}); worst case |du| = 1 px: thesis rig "
                 f"dX {thesis_dX * 1e3:.2f} mm, dZ {thesis_dZ * 1e3:.2f} mm; wrote {rec.out}")
    return 0
