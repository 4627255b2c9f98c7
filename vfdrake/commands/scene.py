"""``vfdrake scene``: simulate the station moving through a few poses with both cameras on.

Writes to ``--out`` (default ``out/scene``): ``camera1_first.png``, ``camera1_last.png``,
``camera2_first.png``, ``camera2_last.png``, ``replay.html`` (Meshcat), the resolved
``scenario.yaml`` and ``metrics.json`` with ``sim_seconds``, ``wall_seconds``,
``realtime_factor`` (plant + servo + both cameras rendering at 30 Hz),
``realtime_factor_plant_servo`` (the same motion without cameras) and
``servo_time_constant_s`` (identified from a velocity step, thesis 2.45). The run is
:func:`vfdrake.runs.scene.run_scene`.
"""
from __future__ import annotations

from pathlib import Path

from ..errors import check_sim_seconds
from ..runio import RunRecorder


#: Example command lines shown under ``--help`` (vfdrake.cli adds them as the epilog).
EXAMPLES = [
    "vfdrake scene --out out/scene",
    "vfdrake scene --sim-seconds 2 --no-replay --out out/scene_short",
]


def register(subparsers):
    p = subparsers.add_parser("scene", help="simulate the station through a few poses; write images, replay, metrics",
                              description=__doc__.split("\n\n")[0])
    p.add_argument("--scenario", type=Path, default=None, help="scenario YAML (default: models/scenarios/default.yaml)")
    p.add_argument("--out", type=Path, default=Path("out/scene"), help="output folder (default: out/scene)")
    p.add_argument("--sim-seconds", type=float, default=4.0, help="simulated time, s (default 4)")
    p.add_argument("--no-replay", action="store_true", help="skip the Meshcat replay.html")
    p.set_defaults(func=run)


def run(args):
    from ..runs.scene import run_scene

    with RunRecorder(args.out, "scene") as rec:
        check_sim_seconds(args.sim_seconds)
        run_scene(args.scenario, rec.out, sim_seconds=args.sim_seconds, replay=not args.no_replay,
                  metrics=rec.metrics)
    return 0
