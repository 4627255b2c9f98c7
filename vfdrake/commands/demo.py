"""``vfdrake demo``: the whole task of the thesis on the built-in default scenario.

1. calibrate the camera rig and the robot from rendered images of the chessboard carried by the
   gripper (``calibrate/``);
2. grasp the pen at its (unknown) pose on the table by 4-DOF visual servoing, with that
   calibration (``grasp/``);
3. turn the held pen toward the board and draw straight lines between the board's dots at 2 N
   while estimating the board's plane (``draw/``), starting from the state the grasp left.

Writes ``metrics.json`` at the top of ``--out`` (default ``out/demo``) with the key figures of
each stage, their sub-folders with plots, and ``replay_grasp.html`` / ``replay_draw.html``.
"""
from __future__ import annotations

import dataclasses as dc
import json
import time
from pathlib import Path

from ..runio import RunRecorder, progress, to_jsonable


def register(subparsers):
    p = subparsers.add_parser("demo", help="the whole task: calibrate, grasp the pen, draw on the board",
                              description=__doc__.split("\n\n")[0])
    p.add_argument("--scenario", type=Path, default=None)
    p.add_argument("--seed", type=int, default=None)
    p.add_argument("--out", type=Path, default=Path("out/demo"))
    p.add_argument("--no-replay", action="store_true")
    p.set_defaults(func=run)


GRASP_KEYS = ["grasp_success", "grasp_image_error_px", "grasp_position_error_x_mm", "grasp_position_error_y_mm",
              "grasp_position_error_z_mm", "grasp_rotation_error_deg", "grasp_converged_s"]
DRAW_KEYS = ["draw_phase", "force_rms_error_N", "force_max_N", "force_overshoot_N", "contact_lost_s",
             "line_deviation_max_mm", "line_deviation_rms_mm", "dot_error_max_mm", "plane_slope_error_deg",
             "plane_offset_error_mm", "p_hat", "plane_converged_s", "plane_slope_error_rms_deg"]


def run(args):
    import argparse
    from ..commands.draw import add_ink_to_meshcat, draw_plots, obtain_calibration
    from ..commands.grasp import grasp_plots
    from ..diagrams.draw import DrawOptions, run_draw
    from ..diagrams.grasp import run_grasp
    from ..scenario import load_scenario, save_scenario

    from ..commands.draw import check_common_arguments

    with RunRecorder(args.out, "demo") as rec:
        check_common_arguments(args)
        scenario = load_scenario(args.scenario)
        if args.seed is not None:
            scenario = dc.replace(scenario, seed=args.seed)
        save_scenario(scenario, rec.path("scenario.yaml"))
        started = time.perf_counter()
        # 1. calibration from rendered images
        cal_args = argparse.Namespace(ideal=False, calibration=None, scenario=args.scenario)
        calibration = obtain_calibration(cal_args, scenario, rec.out)
        cal_metrics = json.loads((rec.out / "calibrate" / "metrics.json").read_text())
        for key in ("X_BC1_translation_error_mm", "X_BC1_rotation_error_deg", "X_C1C2_translation_error_mm",
                    "cam1_alpha_rel_error_pct", "cam2_alpha_rel_error_pct", "rms_px"):
            rec.metrics[f"calibration_{key}"] = cal_metrics.get(key)
        # The real-time factor covers the simulation of all three stages (the robot carrying the
        # chessboard through its poses, the grasp, the drawing), not the building or the plots.
        sim_total = float(cal_metrics.get("sim_seconds", 0.0))
        wall_sim_total = float(cal_metrics.get("simulation_wall_seconds", 0.0))
        rec.metrics["realtime_factor_calibration"] = sim_total / wall_sim_total if wall_sim_total else None
        # 2. grasp
        meshcat = None
        if not args.no_replay:
            from pydrake.geometry import StartMeshcat
            meshcat = StartMeshcat()
        progress("demo: grasping the pen")
        grasp_dir = rec.out / "grasp"
        grasp_dir.mkdir(exist_ok=True)
        g_metrics, grasp, g_context = run_grasp(scenario, calibration, sim_seconds=40.0, meshcat=meshcat)
        grasp_plots(grasp, g_context, grasp_dir)
        (grasp_dir / "metrics.json").write_text(json.dumps(to_jsonable(g_metrics), indent=2, sort_keys=True))
        rec.metrics.update({k: g_metrics.get(k) for k in GRASP_KEYS})
        sim_total += g_metrics["sim_seconds"]
        wall_sim_total += g_metrics["wall_seconds_sim"]
        rec.metrics["realtime_factor_grasp"] = g_metrics["realtime_factor"]
        if meshcat is not None:
            rec.path("replay_grasp.html").write_text(meshcat.StaticHtml())
            meshcat.Delete()
        if not g_metrics.get("grasp_success"):
            raise RuntimeError(f"the grasp failed (phase {g_metrics.get('grasp_phase')}): "
                               f"{'; '.join(g_metrics.get('grasp_log', []))}")
        # 3. draw, from the state the grasp left (pen as held, arm where the lift ended)
        plant = grasp.station.plant
        state = plant.GetPositionsAndVelocities(plant.GetMyContextFromRoot(g_context)).copy()
        progress("demo: drawing")
        draw_dir = rec.out / "draw"
        draw_dir.mkdir(exist_ok=True)
        if meshcat is not None:
            meshcat.Delete()
        d_metrics, draw, d_context = run_draw(scenario, calibration, DrawOptions(), meshcat=meshcat, initial_state=state)
        draw_plots(draw, d_context, draw_dir, d_metrics)
        add_ink_to_meshcat(meshcat, draw, d_context)
        (draw_dir / "metrics.json").write_text(json.dumps(to_jsonable(d_metrics), indent=2, sort_keys=True))
        if meshcat is not None:
            rec.path("replay_draw.html").write_text(meshcat.StaticHtml())
        rec.metrics.update({k: d_metrics.get(k) for k in DRAW_KEYS})
        sim_total += d_metrics["sim_seconds"]
        wall_sim_total += d_metrics["wall_seconds_sim"]
        rec.metrics["realtime_factor_draw"] = d_metrics["realtime_factor"]
        rec.metrics["sim_seconds"] = sim_total
        rec.metrics["wall_seconds_simulation"] = wall_sim_total
        rec.metrics["realtime_factor"] = sim_total / wall_sim_total
        rec.metrics["wall_seconds"] = time.perf_counter() - started
        rec.metrics["task_success"] = bool(g_metrics.get("grasp_success") and d_metrics.get("draw_phase") == "done")
        progress(f"demo: task success {rec.metrics['task_success']}; realtime factor "
                 f"{rec.metrics['realtime_factor']:.2f}; wrote {rec.out}")
    return 0 if rec.metrics.get("task_success") else 1
