"""Figures of a grasp (thesis Figs. 3.6-3.9) and a drawing (Figs. 3.10-3.15) from a finished
simulation's logs."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from ..geometry import transform_points
from .plots import (plot_cartesian, plot_features_vs_time, plot_force, plot_image_trajectories, plot_joint_trajectories,
                    plot_pen_cartesian, plot_plane, plot_screw)
from .task_metrics import ink_polyline

__all__ = ["grasp_plots", "draw_plots"]


def _window(t, references, t_from=None, t_to=None):
    """Samples from the first non-zero reference (or t_from) up to t_to."""
    keep = np.ones(len(t), dtype=bool)
    if t_to is not None:
        keep &= t <= t_to
    active = np.any(references != 0, axis=0) & keep
    start = int(np.argmax(active)) if active.any() else 0
    if t_from is not None:
        start = max(start, int(np.searchsorted(t, t_from)))
    return np.arange(start, len(t))[keep[start:]]


def grasp_plots(loggers, context, station, out, prefix="", t_end=None):
    """image_trajectories.png, features.png, joints.png, cartesian.png of the grasp (up to ``t_end``)."""
    out = Path(out)
    logs = {k: v.FindLog(context) for k, v in loggers.items()}
    t = logs[f"{prefix}features"].sample_times()
    feats, refs = logs[f"{prefix}features"].data(), logs[f"{prefix}reference"].data()
    i = _window(t, refs, t_to=t_end)
    plot_image_trajectories(out / "image_trajectories.png", t[i], feats[:, i], refs[:, i], 4)
    plot_features_vs_time(out / "features.png", t[i], feats[:, i], refs[:, i], 4)
    tq = logs[f"{prefix}q"].sample_times()
    j = tq <= (t_end if t_end is not None else np.inf)
    plot_joint_trajectories(out / "joints.png", tq[j], logs[f"{prefix}q"].data()[:, j],
                            logs[f"{prefix}q_command"].data()[:, j])
    kin = station.kinematics
    plot_cartesian(out / "cartesian.png", tq[j], [kin.fk_tool(q) for q in logs[f"{prefix}q"].data()[:, j].T])


def draw_plots(loggers, context, station, truth_poses, out, options, metrics):
    """pen_image_trajectories.png, pen_cartesian.png (board frame, mm), velocity_screw.png, force.png,
    plane.png (from the first estimate), each from the tare on (before it the sensor reads the
    tool's weight; force.png marks the filter's settling right after it)."""
    out = Path(out)
    logs = {k: v.FindLog(context) for k, v in loggers.items()}
    t = logs["features"].sample_times()
    feats, refs = logs["features"].data(), logs["reference"].data()
    i = _window(t, refs)
    plot_image_trajectories(out / "pen_image_trajectories.png", t[i], feats[:, i], refs[:, i], 1,
                            title="Figs. 3.10-3.11: pen trajectory, camera 1 and 2")
    wb = station.scenario.whiteboard
    true = transform_points(station.X_WBoard, [[d.x, d.y, 0.0] for d in wb.dots])
    plot_pen_cartesian(out / "pen_cartesian.png", ink_polyline(station, truth_poses, loggers, context), true,
                       metrics.get("dots_detected_B"), X_WBoard=station.X_WBoard, board_half_size=wb.half_size)
    ts = logs["screw"].sample_times()
    t0 = t[i[0]] if len(i) else 0.0      # from the tare on (before it the sensor reads the tool's weight)
    plot_screw(out / "velocity_screw.png", ts[ts >= t0], logs["screw"].data()[:, ts >= t0])
    n = station.X_WBoard[:3, 2]
    tf, tm = logs["truth_force_W"].sample_times(), logs["force"].sample_times()
    plot_force(out / "force.png", tf[tf >= t0], (logs["truth_force_W"].data().T @ n)[tf >= t0],
               tm[tm >= t0], logs["force"].data()[0][tm >= t0], options.force_reference_N)
    tp = logs["plane"].sample_times()
    plot_plane(out / "plane.png", tp[tp >= t0], logs["plane"].data()[:, tp >= t0], [wb.p1, wb.p2, wb.p4])
