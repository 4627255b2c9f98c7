"""``vfdrake draw``: draw lines between the board's dots at 2 N (thesis 2.4, 3.3-3.4).

Starts with the pen held at the ready pose. Writes to ``--out`` (default ``out/draw``):
``metrics.json`` (``force_rms_error_N``, ``force_max_N``, ``force_overshoot_N``,
``contact_lost_s``, ``line_deviation_max_mm``, ``line_deviation_rms_mm``, ``dot_error_max_mm``,
``plane_slope_error_deg``, ``plane_offset_error_mm``, ``p_hat``, ``plane_converged_s``,
``sim_seconds``, ``simulation_wall_seconds``, ``realtime_factor``), the plots of thesis Figs.
3.10-3.15, ``replay.html`` (with the ink) and ``scenario.yaml``. ``--compare`` runs the ablations
(no feed-forward; no RLS with the plane taken as horizontal; RLS without the look-ahead rows of
eq. 2.51; look-ahead rows only while moving, without the planned segments; look-ahead along
``[J_v^3]^-1 (y_r - y)`` instead of the stereo chord; the force along the pen axis (the
thesis's F_z) instead of the estimated board normal; 15 Hz against 30 Hz) and writes
``compare.md`` and ``compare.json``.

The calibration is obtained as ``vfdrake grasp`` obtains it (``--calibration FILE``, ``--ideal``, or
the rig calibrated first from rendered images into ``OUT/calibrate``); where it came from is printed
and in ``metrics.json`` as ``calibration_source``.
"""
from __future__ import annotations

from pathlib import Path


#: Example command lines shown under ``--help`` (vfdrake.cli adds them as the epilog).
EXAMPLES = [
    "vfdrake draw --out out/draw",
    "vfdrake draw --calibration out/calibrate/calibration.yaml --rate 30 --out out/draw30",
    "vfdrake draw --ideal --compare --out out/draw_compare",
    "vfdrake draw --orientation normal --out out/draw_6dof",
]


def register(subparsers):
    p = subparsers.add_parser("draw", help="draw lines between the board dots under force control",
                              description=__doc__.split("\n\n")[0])
    p.add_argument("--scenario", type=Path, default=None, help="scenario YAML (default: the built-in thesis setup)")
    p.add_argument("--seed", type=int, default=None, help="override the scenario's seed (image and force noise)")
    p.add_argument("--calibration", type=Path, default=None,
                   help="calibration.yaml (default: calibrate from rendered images first, as vfdrake calibrate --simulate, into OUT/calibrate)")
    p.add_argument("--ideal", action="store_true", help="true camera parameters instead of a calibration")
    p.add_argument("--out", type=Path, default=Path("out/draw"), help="output folder (default out/draw)")
    p.add_argument("--no-replay", action="store_true", help="no Meshcat replay.html")
    p.add_argument("--rate", type=float, choices=[15.0, 30.0], default=None, help="controller rate, Hz")
    p.add_argument("--compare", action="store_true", help="run the ablations and write one table")
    p.add_argument("--features", choices=("rendered", "projected"), default=None,
                   help="how the cameras measure: rendered images (the scenario's default) or the known "
                        "dots projected through the true camera models, without rendering (fast)")
    p.add_argument("--orientation", choices=("fixed", "normal"), default=None,
                   help="the pen's orientation while drawing: fixed (the thesis, 3-DOF translation) or turned "
                        "toward the estimated board normal (6-DOF; default: the scenario's control.draw_orientation)")
    p.set_defaults(func=run)


def run(args):
    from ..runs.jobs import run_draw_job
    return run_draw_job(args.scenario, args.out, seed=args.seed, rate_hz=args.rate, ideal=args.ideal,
                        calibration_path=args.calibration, replay=not args.no_replay, compare=args.compare,
                        features=args.features, orientation=args.orientation)
