"""``vfdrake demo``: the whole task of the thesis on the built-in default scenario.

1. calibrate the camera rig and the robot from rendered images of the chessboard carried by the
   gripper (``calibrate/``; thesis 3.1, an offline step);
2. grasp the pen at its (unknown) pose on the table by 4-DOF visual servoing, turn it toward the
   board and draw straight lines between the board's dots at 2 N while estimating the board's
   plane: one simulation of the task diagram (``vfdrake.build_task_diagram``), ``grasp/`` and
   ``draw/`` plots and metrics, ``replay.html``.

Writes ``metrics.json`` at the top of ``--out`` (default ``out/demo``) with the key figures of
each stage and ``task_success``.
"""
from __future__ import annotations

from pathlib import Path


#: Example command lines shown under ``--help`` (vfdrake.cli adds them as the epilog).
EXAMPLES = [
    "vfdrake demo --out out/demo",
    "vfdrake demo --features projected --no-replay --out out/demo_fast",
    "vfdrake demo --scenario models/scenarios/ideal.yaml --out out/demo_ideal",
]


def register(subparsers):
    p = subparsers.add_parser("demo", help="the whole task: calibrate, grasp the pen, draw on the board",
                              description=__doc__.split("\n\n")[0])
    p.add_argument("--scenario", type=Path, default=None, help="scenario YAML (default: the built-in thesis setup)")
    p.add_argument("--seed", type=int, default=None, help="override the scenario's seed (image and force noise)")
    p.add_argument("--out", type=Path, default=Path("out/demo"), help="output folder (default out/demo)")
    p.add_argument("--no-replay", action="store_true", help="no Meshcat replay.html")
    p.add_argument("--no-undistort", action="store_true",
                   help="ablation: the controller ignores the calibration's lens model (tracker, IBVS, "
                        "triangulation and detections use the distorted pixels)")
    p.add_argument("--features", choices=("rendered", "projected"), default=None,
                   help="how the cameras measure: rendered images (the scenario's default) or the known "
                        "dots projected through the true camera models, without rendering (fast)")
    p.set_defaults(func=run)


def run(args):
    from ..runs.jobs import run_demo
    return run_demo(args.scenario, args.out, seed=args.seed, replay=not args.no_replay, undistort=not args.no_undistort,
                    features=args.features)
