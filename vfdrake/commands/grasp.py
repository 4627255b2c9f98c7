"""``vfdrake grasp``: grasp the pen by 4-DOF image-based visual servoing (thesis 2.3, 3.2).

Writes to ``--out`` (default ``out/grasp``): ``metrics.json`` (``grasp_image_error_px``,
``grasp_position_error_{x,y,z}_mm`` in the pen's frame, ``grasp_rotation_error_deg``,
``grasp_converged_s``, ``grasp_success``, ``realtime_factor``, ...), the plots of thesis Figs.
3.6-3.9 (``image_trajectories.png``, ``features.png``, ``joints.png``, ``cartesian.png``),
``replay.html`` and the resolved ``scenario.yaml``.

The controller uses the calibration file given with ``--calibration``; without it the rig is
calibrated first from rendered images into ``OUT/calibrate`` (as ``vfdrake draw`` does);
``--ideal`` uses noise-free images and the true camera parameters instead (the noise-free figures).
Where the calibration came from is printed and in ``metrics.json`` as ``calibration_source``
(``"file: PATH"``, ``"calibrated: rendered images, N views (PATH)"`` or ``"ground truth (ideal)"``).
"""
from __future__ import annotations

from pathlib import Path


#: Example command lines shown under ``--help`` (vfdrake.cli adds them as the epilog).
EXAMPLES = [
    "vfdrake grasp --out out/grasp",
    "vfdrake grasp --ideal --features projected --out out/grasp_ideal",
]


def register(subparsers):
    p = subparsers.add_parser("grasp", help="grasp the pen by visual servoing; metrics, plots, replay",
                              description=__doc__.split("\n\n")[0])
    p.add_argument("--scenario", type=Path, default=None, help="scenario YAML (default: the built-in thesis setup)")
    p.add_argument("--seed", type=int, default=None, help="override the scenario's seed (image/force noise)")
    p.add_argument("--ideal", action="store_true", help="noise-free images and the true calibration")
    p.add_argument("--calibration", type=Path, default=None,
                   help="calibration.yaml (default: calibrate from rendered images first, as vfdrake calibrate --simulate, into OUT/calibrate)")
    p.add_argument("--sim-seconds", type=float, default=30.0, help="time limit, s (default 30)")
    p.add_argument("--out", type=Path, default=Path("out/grasp"), help="output folder (default out/grasp)")
    p.add_argument("--no-replay", action="store_true", help="no Meshcat replay.html")
    p.add_argument("--features", choices=("rendered", "projected"), default=None,
                   help="how the cameras measure: rendered images (the scenario's default) or the known "
                        "dots projected through the true camera models, without rendering (fast)")
    p.set_defaults(func=run)


def run(args):
    from ..runs.jobs import run_grasp_job
    return run_grasp_job(args.scenario, args.out, seed=args.seed, ideal=args.ideal,
                         calibration_path=args.calibration, sim_seconds=args.sim_seconds, replay=not args.no_replay,
                         features=args.features)
