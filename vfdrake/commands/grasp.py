"""``vfdrake grasp``: grasp the pen by 4-DOF image-based visual servoing (thesis 2.3, 3.2).

Writes to ``--out`` (default ``out/grasp``): ``metrics.json`` (``grasp_image_error_px``,
``grasp_position_error_{x,y,z}_mm`` in the pen's frame, ``grasp_rotation_error_deg``,
``grasp_converged_s``, ``grasp_success``, ``realtime_factor``, ...), the plots of thesis Figs.
3.6-3.9 (``image_trajectories.png``, ``features.png``, ``joints.png``, ``cartesian.png``),
``replay.html`` and the resolved ``scenario.yaml``.

The controller uses the calibration file (``--calibration``, default
``out/calibrate/calibration.yaml`` from ``vfdrake calibrate --simulate``); ``--ideal`` uses
noise-free images and the true camera parameters instead (for the noise-free figures).
"""
from __future__ import annotations

import dataclasses as dc
from pathlib import Path

import numpy as np

from ..errors import check_positive
from ..runio import RunRecorder, progress


def register(subparsers):
    p = subparsers.add_parser("grasp", help="grasp the pen by visual servoing; metrics, plots, replay",
                              description=__doc__.split("\n\n")[0])
    p.add_argument("--scenario", type=Path, default=None)
    p.add_argument("--seed", type=int, default=None, help="override the scenario's seed (image/force noise)")
    p.add_argument("--ideal", action="store_true", help="noise-free images and the true calibration")
    p.add_argument("--calibration", type=Path, default=Path("out/calibrate/calibration.yaml"),
                   help="calibration.yaml from vfdrake calibrate (default: out/calibrate/calibration.yaml)")
    p.add_argument("--sim-seconds", type=float, default=30.0, help="time limit, s (default 30)")
    p.add_argument("--out", type=Path, default=Path("out/grasp"))
    p.add_argument("--no-replay", action="store_true")
    p.set_defaults(func=run)


def grasp_plots(grasp, context, out):
    from ..analysis.plots import (plot_cartesian, plot_features_vs_time, plot_image_trajectories,
                                  plot_joint_trajectories)
    logs = {k: v.FindLog(context) for k, v in grasp.loggers.items()}
    t = logs["features"].sample_times()
    feats, refs = logs["features"].data(), logs["reference"].data()
    start = np.argmax(np.any(refs != 0, axis=0)) if np.any(refs) else 0
    plot_image_trajectories(Path(out) / "image_trajectories.png", t[start:], feats[:, start:], refs[:, start:], 4)
    plot_features_vs_time(Path(out) / "features.png", t[start:], feats[:, start:], refs[:, start:], 4)
    plot_joint_trajectories(Path(out) / "joints.png", logs["q"].sample_times(), logs["q"].data(),
                            logs["q_command"].data())
    kin = grasp.station.kinematics
    X = [kin.fk_tool(q) for q in logs["q"].data().T]
    plot_cartesian(Path(out) / "cartesian.png", logs["q"].sample_times(), X)


def run(args):
    from ..diagrams.common import calibration_from_station
    from ..diagrams.grasp import run_grasp
    from ..scenario import load_scenario, save_scenario
    from ..station import build_station

    from .draw import calibration_for_scenario, check_common_arguments

    with RunRecorder(args.out, "grasp") as rec:
        check_common_arguments(args)
        check_positive(args.sim_seconds, "--sim-seconds", "s")
        scenario = load_scenario(args.scenario)
        if args.seed is not None:
            scenario = dc.replace(scenario, seed=args.seed)
        if args.ideal:
            scenario = dc.replace(scenario, image=dc.replace(scenario.image, noise_sigma_gray=0.0, blur_sigma_px=0.0))
        save_scenario(scenario, rec.path("scenario.yaml"))
        if args.ideal:
            calibration = calibration_from_station(build_station(scenario, cameras=False))
        else:
            calibration = calibration_for_scenario(args.calibration, scenario)
        rec.metrics["calibration_source"] = calibration["source"]
        meshcat = None
        if not args.no_replay:
            from pydrake.geometry import StartMeshcat
            meshcat = StartMeshcat()
        progress(f"grasp: scenario '{scenario.name}', calibration from {calibration['source']}")
        metrics, grasp, context = run_grasp(scenario, calibration, sim_seconds=args.sim_seconds, meshcat=meshcat)
        rec.metrics.update(metrics)
        grasp_plots(grasp, context, rec.out)
        if meshcat is not None:
            rec.path("replay.html").write_text(meshcat.StaticHtml())
        progress(f"grasp: success {metrics['grasp_success']}, image error "
                 f"{metrics.get('grasp_image_error_px')} px; wrote {rec.out}")
    return 0 if rec.metrics.get("grasp_success") else 1
