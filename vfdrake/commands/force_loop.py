"""``vfdrake force-loop``: frequency analysis of the force loop (thesis 2.4, eqs. 2.45-2.47).

Identifies T_rob from a joint velocity step (eq. 2.45), linearizes the force loop from a
one-rate diagram of the drawing's templated force blocks at each rate (Bode plot, gain and
phase margins, closed-loop bandwidth), measures the full nonlinear drawing diagram's response
to a multisine on the force reference while it draws, and overlays the two.

Writes ``metrics.json`` (``rate<R>_phase_margin_deg``, ``rate<R>_gain_margin_db``,
``rate<R>_gain_crossover_hz``, ``rate<R>_bandwidth_hz``, and with the measurement
``rate<R>_max_magnitude_diff_db_to_crossover``, ``rate<R>_max_phase_diff_deg_to_crossover``,
per-line tables), ``force_loop_bode.png`` and ``force_sweep_<R>Hz.png``.
"""
from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from ..runio import RunRecorder


def register(subparsers):
    p = subparsers.add_parser("force-loop", help="force-loop frequency analysis: linearized Bode, margins, "
                                                 "measured sine-sweep response, T_rob",
                              description=__doc__.split("\n\n")[0])
    p.add_argument("--scenario", type=Path, default=None)
    p.add_argument("--rates", default="15,30", help="controller rates, Hz, comma-separated (default 15,30)")
    p.add_argument("--no-measure", action="store_true",
                   help="linear analysis only (skip the sine sweep of the nonlinear diagram)")
    p.add_argument("--calibration", type=Path, default=None,
                   help="calibration.yaml for the drawing's vision (default: the station's true cameras; "
                        "the force loop itself does not use the cameras)")
    p.add_argument("--out", type=Path, default=Path("out/force_loop"))
    p.set_defaults(func=run)


def _parse_rates(text):
    try:
        rates = [float(r) for r in str(text).split(",") if r.strip()]
    except ValueError:
        raise SystemExit(f"vfdrake force-loop: error: --rates must be numbers like 15,30, got {text!r}")
    if not rates or any(not r > 0 for r in rates):
        raise SystemExit(f"vfdrake force-loop: error: --rates must be positive, got {text!r}")
    return rates


def plot_sweep(measured, rate_hz, path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(9, 3.5))
    ax.plot(measured["time_s"], measured["force_reference_N"], label="force reference F_r (multisine)")
    ax.plot(measured["time_s"], measured["force_true_N"], label="true contact force")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("N")
    ax.set_title(f"sine sweep while drawing, {rate_hz:g} Hz controller")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def run(args):
    from ..analysis.force_loop import analyse_force_loop, plot_bode
    from ..scenario import load_scenario, save_scenario
    from ..station import build_station

    rates = _parse_rates(args.rates)
    with RunRecorder(args.out, "force-loop") as rec:
        started = time.perf_counter()
        scenario = load_scenario(args.scenario)
        save_scenario(scenario, rec.path("scenario.yaml"))
        calibration = None
        if not args.no_measure:
            if args.calibration is not None:
                import argparse
                from ..commands.draw import obtain_calibration
                calibration = obtain_calibration(argparse.Namespace(ideal=False, calibration=args.calibration,
                                                                    scenario=args.scenario), scenario, rec.out)
            else:
                from ..diagrams.common import calibration_from_station
                calibration = calibration_from_station(build_station(scenario, cameras=False))
            rec.metrics["calibration_source"] = calibration.get("source", str(args.calibration))
        result = analyse_force_loop(scenario, rates, calibration)
        step = result["step"]
        rec.metrics.update({"servo_time_constant_s": step["servo_time_constant_s"],
                            "servo_step_fit_rms_rad_per_s": step["fit_rms_rad_per_s"]})
        for r, a in zip(rates, result["analyses"]):
            m, key = a["margins"], f"rate{r:g}"
            rec.metrics.update({f"{key}_gain_crossover_hz": m.gain_crossover_hz,
                                f"{key}_phase_margin_deg": m.phase_margin_deg,
                                f"{key}_phase_crossover_hz": m.phase_crossover_hz,
                                f"{key}_gain_margin_db": m.gain_margin_db,
                                f"{key}_bandwidth_hz": a["bandwidth_hz"],
                                f"{key}_sensor_delay_s": a["sensor_delay_s"]})
        for r, meas, cmp in zip(rates, result["measurements"], result["comparisons"]):
            key = f"rate{r:g}"
            rec.metrics.update({
                f"{key}_max_magnitude_diff_db_to_crossover": cmp["max_abs_magnitude_diff_db_to_crossover"],
                f"{key}_max_phase_diff_deg_to_crossover": cmp["max_abs_phase_diff_deg_to_crossover"],
                f"{key}_lines_to_crossover": cmp["lines_compared"],
                f"{key}_sweep_frequencies_hz": cmp["frequencies_hz"].tolist(),
                f"{key}_measured_magnitude_db": (20 * np.log10(np.abs(cmp["measured"]))).tolist(),
                f"{key}_measured_phase_deg": np.degrees(np.angle(cmp["measured"])).tolist(),
                f"{key}_linear_magnitude_db": (20 * np.log10(np.abs(cmp["linear"]))).tolist(),
                f"{key}_linear_phase_deg": np.degrees(np.angle(cmp["linear"])).tolist(),
                f"{key}_sweep_fit_residual_rms_N": meas["fit_residual_rms_N"],
                f"{key}_sweep_window_s": list(meas["window_s"]),
                f"{key}_sweep_force_max_N": meas["draw_metrics"].get("force_max_N"),
                f"{key}_sweep_contact_lost_s": meas["draw_metrics"].get("contact_lost_s"),
            })
            plot_sweep(meas, r, rec.path(f"force_sweep_{r:g}Hz.png"))
        plot_bode(result["analyses"], result["measurements"], rec.path("force_loop_bode.png"))
        rec.metrics["wall_seconds"] = time.perf_counter() - started
    return 0
