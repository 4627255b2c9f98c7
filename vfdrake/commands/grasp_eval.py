"""``vfdrake grasp-eval``: the grasp studies (noise, coarse calibration, pen poses, speed).

``vfdrake grasp-eval --study {noise,coarse,poses,timing} [--trials N] [--out DIR]
[--calibration FILE] [--scenario FILE] [--mode independent|rig]`` runs N grasps (default 10,
~10-15 s each) and writes ``metrics.json`` (success count, mean and max of every error, the
thesis comparison, ``pass``, and the control-sample timing), ``trials.csv`` (one row per grasp)
and the resolved ``scenario.yaml`` to ``--out`` (default ``out/grasp_eval/<study>``). The noise
and poses studies use the calibration from ``vfdrake calibrate --simulate``: ``--calibration
FILE``, else ``--out/calibrate/calibration.yaml`` (computed there once from the scenario, ~20 s,
when missing). The coarse study perturbs the TRUE camera parameters (K off by 5 %, X_BC by 2 cm
and 2 degrees). ``timing`` only measures one control sample. The run is
:func:`vfdrake.runs.grasp_eval.run_grasp_eval`.
"""
from __future__ import annotations

from pathlib import Path

from ..errors import check_count, check_sim_seconds
from ..runio import RunRecorder


#: Example command lines shown under ``--help`` (vfdrake.cli adds them as the epilog).
EXAMPLES = [
    "vfdrake grasp-eval --study noise --trials 5",
    "vfdrake grasp-eval --study timing --out out/grasp_timing",
]


def register(subparsers):
    p = subparsers.add_parser("grasp-eval", help="grasp studies: noise, coarse calibration, pen poses, speed",
                              description=__doc__.split("\n\n")[0])
    p.add_argument("--study", choices=("noise", "coarse", "poses", "timing"), required=True,
                   help="noise: image noise; coarse: a perturbed calibration; poses: random pen poses; "
                        "timing: one control sample's cost")
    p.add_argument("--trials", type=int, default=10, help="grasps in the study (default 10)")
    p.add_argument("--scenario", type=Path, default=None, help="scenario YAML (default: the built-in thesis setup)")
    p.add_argument("--calibration", type=Path, default=None,
                   help="calibration.yaml (noise, poses; default: OUT/calibrate/calibration.yaml, made when missing)")
    p.add_argument("--mode", choices=("independent", "rig"), default="independent",
                   help="coarse: perturb each camera's X_BC independently (default) or the rig as one body")
    p.add_argument("--seed", type=int, default=0, help="first noise / perturbation / pose seed (default 0)")
    p.add_argument("--sim-seconds", type=float, default=30.0, help="time limit per grasp, s (default 30)")
    p.add_argument("--out", type=Path, default=None, help="output folder (default out/grasp_eval/STUDY)")
    p.set_defaults(func=run)


def run(args):
    from ..runs.grasp_eval import run_grasp_eval

    out = args.out or Path("out/grasp_eval") / args.study
    with RunRecorder(out, f"grasp-eval --study {args.study}") as rec:
        check_count(args.trials, "--trials", 1)
        check_count(args.seed, "--seed", 0)
        check_sim_seconds(args.sim_seconds)
        run_grasp_eval(args.study, rec.out, trials=args.trials, scenario=args.scenario,
                       calibration_path=args.calibration, mode=args.mode, seed=args.seed,
                       sim_seconds=args.sim_seconds, metrics=rec.metrics)
    return 0 if rec.metrics.get("pass") else 1
