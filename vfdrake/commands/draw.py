"""``vfdrake draw``: draw lines between the board's dots at 2 N (thesis 2.4, 3.3-3.4).

Starts with the pen held. Writes to ``--out`` (default ``out/draw``): ``metrics.json``
(``force_rms_error_N``, ``force_max_N``, ``force_overshoot_N``, ``contact_lost_s``,
``line_deviation_max_mm``, ``line_deviation_rms_mm``, ``dot_error_max_mm``,
``plane_slope_error_deg``, ``plane_offset_error_mm``, ``p_hat``, ``plane_converged_s``,
``sim_seconds``, ``wall_seconds``, ``realtime_factor``), the plots of thesis Figs. 3.10-3.15,
``replay.html`` (with the ink) and ``scenario.yaml``. ``--compare`` runs the ablations (no
feed-forward; no RLS with the plane taken as horizontal; RLS without the look-ahead rows of
eq. 2.51; look-ahead rows only while moving, without the planned segments; look-ahead along
``[J_v^3]^-1 (y_r - y)`` instead of the stereo chord; the force along the pen axis (the
thesis's F_z) instead of the estimated board normal; 15 Hz against 30 Hz) and writes
``compare.md`` and ``compare.json``.
"""
from __future__ import annotations

import dataclasses as dc
import json
from pathlib import Path

import numpy as np

from ..errors import BadInputError, check_count
from ..runio import RunRecorder, progress, to_jsonable


def register(subparsers):
    p = subparsers.add_parser("draw", help="draw lines between the board dots under force control",
                              description=__doc__.split("\n\n")[0])
    add_common_arguments(p, default_out="out/draw")
    p.add_argument("--rate", type=float, choices=[15.0, 30.0], default=None, help="controller rate, Hz")
    p.add_argument("--compare", action="store_true", help="run the ablations and write one table")
    p.set_defaults(func=run)


def add_common_arguments(p, default_out):
    p.add_argument("--scenario", type=Path, default=None)
    p.add_argument("--seed", type=int, default=None)
    p.add_argument("--calibration", type=Path, default=None,
                   help="calibration.yaml (default: run `vfdrake calibrate --simulate` into OUT/calibrate)")
    p.add_argument("--ideal", action="store_true", help="true camera parameters instead of a calibration")
    p.add_argument("--out", type=Path, default=Path(default_out))
    p.add_argument("--no-replay", action="store_true")


def calibration_for_scenario(path, scenario, option="--calibration"):
    """The controller's calibration from ``calibration.yaml``, checked against the scenario's cameras.

    Raises
    ------
    BadInputError
        Missing or malformed file (named field), not an eye-to-hand stereo calibration, or
        calibrated for another image size than the scenario's cameras capture.
    """
    from ..calibration.io import check_calibration_for_cameras, read_calibration_yaml
    from ..diagrams.common import calibration_from_file
    path = Path(path)
    if not path.is_file():
        raise BadInputError(f"{option} {path}: calibration file not found (run `vfdrake calibrate --simulate` "
                            "first, pass --calibration FILE, or use --ideal)")
    check_calibration_for_cameras(path, read_calibration_yaml(path),
                                  [(c.width, c.height) for c in scenario.cameras])
    return calibration_from_file(path)


def check_common_arguments(args):
    """--seed >= 0 (a numpy seed)."""
    if getattr(args, "seed", None) is not None:
        check_count(args.seed, "--seed", 0)


def obtain_calibration(args, scenario, out_dir):
    """The calibration the controller uses: --ideal, --calibration FILE, or a fresh simulated one."""
    from ..diagrams.common import calibration_from_file, calibration_from_station
    from ..station import build_station
    if args.ideal:
        return calibration_from_station(build_station(scenario, cameras=False))
    if args.calibration is not None:
        return calibration_for_scenario(args.calibration, scenario)
    import argparse
    from ..calibration.simulate import run_simulated_calibration
    from ..calibration.io import save_corners_npz, write_calibration_yaml
    cal_dir = Path(out_dir) / "calibrate"
    cal_dir.mkdir(parents=True, exist_ok=True)
    progress(f"calibrating the rig first (vfdrake calibrate --simulate --out {cal_dir})")
    cal_args = argparse.Namespace(scenario=args.scenario, poses=8, sigma=0.0, out=cal_dir, seed=scenario.seed)
    metrics = {}
    observations, result, truth = run_simulated_calibration(cal_args, metrics=metrics)
    write_calibration_yaml(cal_dir / "calibration.yaml", result)
    save_corners_npz(cal_dir / "corners.npz", observations)
    (cal_dir / "metrics.json").write_text(json.dumps(to_jsonable(metrics), indent=2, sort_keys=True))
    return calibration_from_file(cal_dir / "calibration.yaml")


def draw_plots(draw, context, out, metrics):
    from ..analysis.plots import (plot_force, plot_image_trajectories, plot_pen_cartesian, plot_plane, plot_screw)
    from ..diagrams.draw import ink_polyline
    from ..geometry import transform_points
    logs = {k: v.FindLog(context) for k, v in draw.loggers.items()}
    t = logs["features"].sample_times()
    feats, refs = logs["features"].data(), logs["reference"].data()
    active = np.any(refs != 0, axis=0)
    start = int(np.argmax(active)) if active.any() else 0
    plot_image_trajectories(Path(out) / "pen_image_trajectories.png", t[start:], feats[:, start:], refs[:, start:], 1,
                            title="Pen marker trajectory in camera 1 and 2 (thesis Figs. 3.10-3.11)")
    wb = draw.station.scenario.whiteboard
    true = transform_points(draw.station.X_WBoard, [[d.x, d.y, 0.0] for d in wb.dots])
    plot_pen_cartesian(Path(out) / "pen_cartesian.png", ink_polyline(draw, context), true, metrics.get("dots_detected_B"))
    plot_screw(Path(out) / "velocity_screw.png", logs["screw"].sample_times(), logs["screw"].data())
    n = draw.station.X_WBoard[:3, 2]
    tf, tm = logs["truth_force_W"].sample_times(), logs["force"].sample_times()
    t0 = t[start]                     # from the tare on (before it the sensor reads the tool's weight)
    plot_force(Path(out) / "force.png", tf[tf >= t0], (logs["truth_force_W"].data().T @ n)[tf >= t0],
               tm[tm >= t0], logs["force"].data()[0][tm >= t0], draw.options.force_reference_N)
    plot_plane(Path(out) / "plane.png", logs["plane"].sample_times(), logs["plane"].data(), [wb.p1, wb.p2, wb.p4])


def add_ink_to_meshcat(meshcat, draw, context):
    from ..diagrams.draw import ink_polyline
    ink = ink_polyline(draw, context)
    if meshcat is None or len(ink) < 2:
        return
    from pydrake.geometry import Rgba
    meshcat.SetLine("ink", ink.T + np.array([[0.0], [0.0], [0.0005]]), 3.0, Rgba(0.1, 0.1, 0.8, 1.0))


def run_one(scenario, calibration, options, out, meshcat=None, initial_state=None, label="draw"):
    from ..diagrams.draw import run_draw
    metrics, draw, context = run_draw(scenario, calibration, options, meshcat=meshcat, initial_state=initial_state)
    draw_plots(draw, context, out, metrics)
    add_ink_to_meshcat(meshcat, draw, context)
    return metrics, draw, context


def run(args):
    from ..diagrams.draw import DrawOptions
    from ..scenario import load_scenario, save_scenario
    with RunRecorder(args.out, "draw") as rec:
        check_common_arguments(args)
        scenario = load_scenario(args.scenario)
        if args.seed is not None:
            scenario = dc.replace(scenario, seed=args.seed)
        if args.rate is not None:
            scenario = dc.replace(scenario, control=dc.replace(scenario.control, rate_hz=args.rate))
        save_scenario(scenario, rec.path("scenario.yaml"))
        calibration = obtain_calibration(args, scenario, rec.out)
        rec.metrics["calibration_source"] = calibration["source"]
        if args.compare:
            rec.metrics.update(run_compare(scenario, calibration, rec.out))
            return 0
        meshcat = None
        if not args.no_replay:
            from pydrake.geometry import StartMeshcat
            meshcat = StartMeshcat()
        progress(f"draw: scenario '{scenario.name}' at {scenario.control.rate_hz:g} Hz")
        metrics, draw, context = run_one(scenario, calibration, DrawOptions(), rec.out, meshcat)
        rec.metrics.update(metrics)
        if meshcat is not None:
            rec.path("replay.html").write_text(meshcat.StaticHtml())
        progress(f"draw: force RMS error {metrics.get('force_rms_error_N')} N, line deviation max "
                 f"{metrics.get('line_deviation_max_mm')} mm, plane slope error "
                 f"{metrics.get('plane_slope_error_deg'):.3f} deg; wrote {rec.out}")
    return 0 if rec.metrics.get("draw_phase") == "done" else 1


ABLATIONS = {
    "full method": {},
    "no feed-forward (2.48)": {"feed_forward": False},
    "no RLS, plane horizontal": {"estimate_plane": False},
    "RLS without look-ahead rows (2.51)": {"lookahead_rows": False},
    "look-ahead rows while moving only (no planned segments)": {"plan_rows": False},
    "look-ahead along the Jacobian, not the stereo chord": {"lookahead_direction": "jacobian"},
    "force measured along the pen axis, not the board normal": {"force_along_normal": False},
}
COMPARE_KEYS = ["draw_phase", "force_rms_error_N", "force_max_N", "force_overshoot_N", "contact_lost_s", "plane_slope_error_deg",
                "plane_slope_error_rms_deg",
                "plane_offset_error_mm", "plane_converged_s", "line_deviation_max_mm", "dot_error_max_mm",
                "realtime_factor"]


def run_compare(scenario, calibration, out):
    """Run the ablations at the scenario's rate and the full method at 15 and 30 Hz."""
    from ..diagrams.draw import DrawOptions
    rows = {}
    runs = [(name, scenario, DrawOptions(**changes)) for name, changes in ABLATIONS.items()]
    other = 30.0 if scenario.control.rate_hz == 15.0 else 15.0
    runs.append((f"full method at {other:g} Hz", dc.replace(scenario, control=dc.replace(scenario.control, rate_hz=other)),
                 DrawOptions()))
    for name, sc, options in runs:
        progress(f"draw --compare: {name}")
        sub = Path(out) / name.replace(" ", "_").replace(",", "").replace("(", "").replace(")", "").replace(".", "")
        sub.mkdir(parents=True, exist_ok=True)
        metrics, _, _ = run_one(sc, calibration, options, sub)
        rows[name] = {k: metrics.get(k) for k in COMPARE_KEYS}
        rows[name]["rate_hz"] = sc.control.rate_hz
        (sub / "metrics.json").write_text(json.dumps(to_jsonable(metrics), indent=2, sort_keys=True))
    lines = ["| run | rate Hz | " + " | ".join(COMPARE_KEYS) + " |", "|---" * (len(COMPARE_KEYS) + 2) + "|"]
    for name, row in rows.items():
        cells = [f"{row[k]:.3f}" if isinstance(row[k], float) else str(row[k]) for k in COMPARE_KEYS]
        lines.append(f"| {name} | {row['rate_hz']:g} | " + " | ".join(cells) + " |")
    (Path(out) / "compare.md").write_text("\n".join(lines) + "\n")
    (Path(out) / "compare.json").write_text(json.dumps(to_jsonable(rows), indent=2))
    progress("draw --compare: wrote compare.md")
    return {"compare": rows}
