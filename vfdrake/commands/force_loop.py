"""``vfdrake force-loop``: frequency analysis of the force loop (thesis 2.4, eqs. 2.45-2.47).

Identifies T_rob from a joint velocity step (eq. 2.45), linearizes the force loop cut from the
drawing diagram (its own force law and F/T pipeline, the station along the pen axis as a sampled
model) with Drake's FirstOrderTaylorApproximation at each rate (Bode plot, gain and phase
margins, closed-loop bandwidth), measures the full nonlinear drawing diagram's response to a
multisine on the force reference while it draws, and overlays the two.

Writes ``metrics.json`` (``rate<R>_phase_margin_deg``, ``rate<R>_gain_margin_db``,
``rate<R>_gain_crossover_hz``, ``rate<R>_bandwidth_hz``, and with the measurement
``rate<R>_max_magnitude_diff_db_to_crossover``, ``rate<R>_max_phase_diff_deg_to_crossover``,
per-line tables), ``force_loop_bode.png`` and ``force_sweep_<R>Hz.png``.
"""
from __future__ import annotations

from pathlib import Path

from ..errors import BadInputError


#: Example command lines shown under ``--help`` (vfdrake.cli adds them as the epilog).
EXAMPLES = [
    "vfdrake force-loop --out out/force_loop",
    "vfdrake force-loop --rates 15 --no-measure --out out/force_loop_linear",
]


def register(subparsers):
    p = subparsers.add_parser("force-loop", help="force-loop frequency analysis: linearized Bode, margins, "
                                                 "measured sine-sweep response, T_rob",
                              description=__doc__.split("\n\n")[0])
    p.add_argument("--scenario", type=Path, default=None, help="scenario YAML (default: the built-in thesis setup)")
    p.add_argument("--rates", default="15,30", help="controller rates, Hz, comma-separated (default 15,30)")
    p.add_argument("--no-measure", action="store_true",
                   help="linear analysis only (skip the sine sweep of the nonlinear diagram)")
    p.add_argument("--calibration", type=Path, default=None,
                   help="calibration.yaml for the drawing's vision (default: the station's true cameras; "
                        "the force loop itself does not use the cameras)")
    p.add_argument("--out", type=Path, default=Path("out/force_loop"), help="output folder (default out/force_loop)")
    p.set_defaults(func=run)


def _parse_rates(text):
    try:
        rates = [float(r) for r in str(text).split(",") if r.strip()]
    except ValueError:
        raise BadInputError(f"--rates must be numbers like 15,30, got {text!r}") from None
    if not rates or any(not r > 0 for r in rates):
        raise BadInputError(f"--rates must be positive, got {text!r}")
    return rates


def run(args):
    from ..runs.force_loop import run_force_loop_job
    return run_force_loop_job(args.scenario, args.out, rates_hz=_parse_rates(args.rates), measure=not args.no_measure,
                              calibration_path=args.calibration)
