"""``vfdrake report``: run the thesis's experiments and write one report beside the thesis's numbers.

Writes to ``--out`` (default ``out/report``): ``report.md`` with every figure embedded and one
table ``quantity | thesis | vfdrake | note`` (calibration Tables 3.1-3.4, the grasp errors of
eq. 3.3, the stationary error estimate of eq. 2.44, the final plane estimate p-hat against the
truth, the force figures), the figures as PNG in sub-folders (``calibrate/``,
``calibration_montecarlo/``, ``grasp/``, ``draw/``, and those of the force-loop and stereo-error
sections), and ``metrics.json`` (each section's figures, ``report_missing_sections`` naming any
section that could not be imported or failed). ``--quick`` uses short settings (2 Monte Carlo
trials per noise level, a drawing cut at 16 s) for tests. The work is done by
:func:`vfdrake.runs.report.run_report`.
"""
from __future__ import annotations

from pathlib import Path


#: Example command lines shown under ``--help`` (vfdrake.cli adds them as the epilog).
EXAMPLES = [
    "vfdrake report --quick --out out/report_quick",
    "vfdrake report --out out/report",
]


def register(subparsers):
    p = subparsers.add_parser("report", help="run the thesis's experiments; write report.md with the thesis's numbers",
                              description=__doc__.split("\n\n")[0])
    p.add_argument("--out", type=Path, default=Path("out/report"), help="output folder (default out/report)")
    p.add_argument("--quick", action="store_true", help="short settings (few trials, a shortened drawing)")
    p.set_defaults(func=run)


def run(args):
    from ..runs.report import run_report
    return run_report(args.out, quick=args.quick)
