"""``vfdrake grasp-eval``: the issue-5 grasp studies (noise, coarse calibration, pen poses, speed).

``vfdrake grasp-eval --study {noise,coarse,poses,timing} [--trials N] [--out DIR]
[--calibration FILE] [--scenario FILE] [--mode independent|rig]`` runs N grasps (default 10,
~10-15 s each) and writes ``metrics.json`` (success count, mean and max of every error, the
thesis comparison, ``pass``, and the control-sample timing), ``trials.csv`` (one row per grasp)
and the resolved ``scenario.yaml`` to ``--out`` (default ``out/grasp_eval/<study>``). The noise
and poses studies use the calibration from ``vfdrake calibrate --simulate``: ``--calibration
FILE``, else ``--out/calibrate/calibration.yaml`` (computed there once, ~20 s, when missing).
The coarse study perturbs the TRUE camera parameters (K off by 5 %, X_BC by 2 cm and 2 degrees;
see :mod:`vfdrake.diagrams.grasp_eval`). ``timing`` only measures one control sample.
"""
from __future__ import annotations

import csv
from pathlib import Path

from ..errors import check_count, check_positive
from ..runio import RunRecorder, progress


def register(subparsers):
    p = subparsers.add_parser("grasp-eval", help="grasp studies: noise, coarse calibration, pen poses, speed",
                              description=__doc__.split("\n\n")[0])
    p.add_argument("--study", choices=("noise", "coarse", "poses", "timing"), required=True)
    p.add_argument("--trials", type=int, default=10, help="grasps in the study (default 10)")
    p.add_argument("--scenario", type=Path, default=None)
    p.add_argument("--calibration", type=Path, default=None,
                   help="calibration.yaml (noise, poses; default: OUT/calibrate/calibration.yaml, made when missing)")
    p.add_argument("--mode", choices=("independent", "rig"), default="independent",
                   help="coarse: perturb each camera's X_BC independently (default) or the rig as one body")
    p.add_argument("--seed", type=int, default=0, help="first noise / perturbation / pose seed (default 0)")
    p.add_argument("--sim-seconds", type=float, default=30.0, help="time limit per grasp, s (default 30)")
    p.add_argument("--out", type=Path, default=None, help="output folder (default out/grasp_eval/STUDY)")
    p.set_defaults(func=run)


def _simulated_calibration(out):
    """OUT/calibrate/calibration.yaml from ``vfdrake calibrate --simulate`` (made when missing)."""
    path = Path(out) / "calibrate" / "calibration.yaml"
    if not path.is_file():
        from ..cli import main
        progress(f"grasp-eval: no calibration given: running vfdrake calibrate --simulate --out {path.parent}")
        if main(["calibrate", "--simulate", "--out", str(path.parent)]) != 0 or not path.is_file():
            raise RuntimeError(f"vfdrake calibrate --simulate failed (see {path.parent / 'metrics.json'})")
    return path


def write_csv(path, rows):
    from ..diagrams.grasp_eval import CSV_COLUMNS
    with open(path, "w", newline="") as stream:
        writer = csv.DictWriter(stream, fieldnames=list(CSV_COLUMNS), extrasaction="ignore")
        writer.writeheader()
        for row in rows:
            writer.writerow({k: ("" if row.get(k) is None else row.get(k)) for k in CSV_COLUMNS})


def run(args):
    from ..diagrams.common import calibration_from_station
    from ..diagrams.grasp_eval import control_sample_timing, run_study
    from ..scenario import load_scenario, save_scenario
    from ..station import build_station

    out = args.out or Path("out/grasp_eval") / args.study
    from .draw import calibration_for_scenario

    with RunRecorder(out, f"grasp-eval --study {args.study}") as rec:
        check_count(args.trials, "--trials", 1)
        check_count(args.seed, "--seed", 0)
        check_positive(args.sim_seconds, "--sim-seconds", "s")
        scenario = load_scenario(args.scenario)
        save_scenario(scenario, rec.path("scenario.yaml"))
        rec.metrics["study"] = args.study
        if args.study != "timing":
            if args.study == "coarse":
                calibration = calibration_from_station(build_station(scenario, cameras=False))
            else:
                path = args.calibration or _simulated_calibration(rec.out)
                calibration = calibration_for_scenario(path, scenario)
            rec.metrics["calibration_source"] = calibration["source"]
            progress(f"grasp-eval {args.study}: {args.trials} trials, scenario '{scenario.name}', calibration "
                     f"{calibration['source']}")
            kwargs = {"mode": args.mode, "first_seed": args.seed} if args.study == "coarse" else (
                {"seed": args.seed} if args.study == "poses" else {"first_seed": args.seed})
            rows, metrics = run_study(args.study, scenario, calibration, trials=args.trials,
                                      sim_seconds=args.sim_seconds, progress=progress, **kwargs)
            rec.metrics.update(metrics)
            rec.metrics["trial_problems"] = [f"trial {r['trial']}: {r['problems']}" for r in rows if r.get("problems")]
            write_csv(rec.path("trials.csv"), rows)
            progress(f"grasp-eval {args.study}: {metrics['success_count']}/{metrics['trials']} grasped; image "
                     f"{metrics['image_error_px_mean']:.2f} (max {metrics['image_error_px_max']:.2f}) px; "
                     f"dx/dy/dz max {metrics['position_error_x_mm_max']:.2f}/{metrics['position_error_y_mm_max']:.2f}/"
                     f"{metrics['position_error_z_mm_max']:.2f} mm; rot max {metrics['rotation_error_deg_max']:.2f} "
                     f"deg; pass {metrics['pass']}")
        timing = control_sample_timing(scenario)
        rec.metrics.update(timing)
        if args.study == "timing":
            rec.metrics["pass"] = timing["control_sample_pass"]
        progress(f"grasp-eval: control sample median {timing['control_sample_median_ms']:.2f} ms "
                 f"(extract {timing['control_sample_extract_ms']:.2f}, Kalman {timing['control_sample_kalman_ms']:.2f},"
                 f" IBVS {timing['control_sample_ibvs_ms']:.2f}, IK {timing['control_sample_ik_ms']:.2f}); wrote {rec.out}")
    return 0 if rec.metrics.get("pass") else 1
