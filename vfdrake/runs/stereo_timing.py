"""Time-stamped stereo (thesis 5.2, future work) measured in the drawing diagram.

"By including time-stamping and synchronization ... we can compensate for the time delays and the
asynchronous nature of the cameras." The station's cameras run at 30 Hz, camera 2 ``offset`` after
camera 1, and the 15 Hz controller reads each camera's newest frame: its features are images of
two earlier, different instants. With ``control.timestamp_compensation`` the pen-marker tracker
predicts each camera's measurement from its capture time to the control instant
(:func:`vfdrake.vision.kalman.displacement_over`).

:func:`run_stereo_timing` runs the drawing (the pen's transport to the board, the approach, the
drawing) with projected features and the true camera models (so that what remains is the timing
and the centroid noise, not the calibration's error), at camera-2 offsets and tool speeds, each
with and without the compensation, and measures the triangulated marker position against the
truth at the control instants (:func:`marker_stereo_errors`), by phase.
"""
from __future__ import annotations

import dataclasses as dc
import json
from pathlib import Path

import numpy as np

from ..analysis.task_metrics import _logs
from ..geometry import transform_points
from ..runio import progress as print_progress
from ..runio import to_jsonable
from ..systems.draw_supervisor import DRAW_PHASES
from ..systems.truth import poses_from_vector
from ..tool_geometry import pen_marker_P
from ..vision.triangulation import triangulate_points

__all__ = ["DEFAULT_OFFSETS_S", "DEFAULT_SPEED_FACTORS", "marker_stereo_errors", "run_stereo_timing"]

#: Camera 2's capture offsets after camera 1, s (0, the default scenario's 11 ms, a whole frame).
DEFAULT_OFFSETS_S = (0.0, 0.011, 0.033)
#: Tool speeds as multiples of the drawing's defaults (transport 0.08 m/s, drawing 0.02 m/s).
DEFAULT_SPEED_FACTORS = (1.0, 2.0)


def marker_stereo_errors(draw, context, calibration, phases=("transport", "draw")):
    """The pen marker triangulated from the tracker's two features against the truth.

    Parameters
    ----------
    draw : DrawDiagram
        A simulated drawing (:func:`vfdrake.runs.task.run_draw`); its ``features``, ``valid``,
        ``phase`` and ``truth_poses`` logs.
    context : Context
        The simulator's context (holds the logs).
    calibration : dict
        ``K1``, ``K2``, ``X_BC1``, ``X_BC2`` the features are triangulated with (the tracker's
        features are ideal-pinhole pixels).
    phases : sequence of str
        Drawing phases to report.

    Returns
    -------
    dict
        Per phase ``{"rms_mm", "max_mm", "samples", "speed_mm_s"}``: the distance between the
        triangulated marker and the true marker (pen pose x ``pen_marker_P``) at the control
        instants where both cameras measured it (the logged features of the update at each
        control instant), and the true marker's mean speed there.
    """
    logs = _logs(draw.loggers, context)
    # A log sample at t holds what the update at t - h computed (Drake publishes a step's end
    # before the next step's discrete updates): the features belong to the control instant t - h.
    times = logs["features"].sample_times() - draw.period
    features = logs["features"].data().T.reshape(-1, 2, 2)            # (samples, camera, uv)
    valid = logs["valid"].data().T.reshape(-1, 2) > 0.5
    phase_t, phase = logs["phase"].sample_times(), logs["phase"].data()[0]
    truth = logs["truth_poses"]
    truth_t = truth.sample_times()
    names = draw.truth_poses.names
    marker = pen_marker_P()

    def marker_at(t):
        i = int(np.argmin(np.abs(truth_t - t)))
        return transform_points(poses_from_vector(truth.data()[:, i], names)["pen_body"], marker[None, :])[0]

    both = valid.all(axis=1) & np.isfinite(features).all(axis=(1, 2))
    estimated = triangulate_points(calibration["K1"], calibration["X_BC1"], features[:, 0],
                                   calibration["K2"], calibration["X_BC2"], features[:, 1]).p_W
    true = np.array([marker_at(t) for t in times])
    error = np.linalg.norm(estimated - true, axis=1)
    phase_at = np.array([DRAW_PHASES[int(phase[min(int(np.searchsorted(phase_t, t, side="right")) - 1,
                                                   len(phase) - 1)])] for t in times])
    speed = np.r_[np.nan, np.linalg.norm(np.diff(true, axis=0), axis=1) / np.diff(times)]
    out = {}
    for name in phases:
        rows = both & (phase_at == name) & np.isfinite(error)
        out[name] = {"rms_mm": float(1000 * np.sqrt(np.mean(error[rows] ** 2))) if rows.any() else None,
                     "max_mm": float(1000 * error[rows].max()) if rows.any() else None,
                     "samples": int(rows.sum()),
                     "speed_mm_s": float(1000 * np.nanmean(speed[rows])) if rows.any() else None}
    return out


def run_stereo_timing(scenario_path=None, out="out/stereo_timing", *, offsets_s=DEFAULT_OFFSETS_S,
                      speed_factors=DEFAULT_SPEED_FACTORS, sim_seconds=40.0, metrics=None, progress=print_progress):
    """The time-stamped stereo's effect: every (offset, speed) with and without compensation.

    Parameters
    ----------
    scenario_path : path, optional
        Base scenario (default: the default scenario); its features are projected.
    out : path
        Gets ``stereo_timing.json`` (every run's figures) and ``stereo_timing.md`` (the table).
    offsets_s : sequence of float
        Camera 2's ``capture_offset_s``, s (each below one frame period).
    speed_factors : sequence of float
        Multiples of :class:`~vfdrake.diagrams.draw.DrawOptions`' ``transport_speed`` and ``draw_speed``.
    sim_seconds : float
        Each drawing's simulated time, s.
    metrics : dict, optional
        Gets ``stereo_timing_rows`` and, per (offset, speed), the error ratio off/on
        ``stereo_timing_<offset ms>ms_x<speed>_<phase>_ratio``.

    Returns
    -------
    list of dict
        One row per run.
    """
    from ..diagrams.draw import DrawOptions
    from ..scenario import load_scenario, with_features
    from ..station import build_station
    from .calibration import calibration_from_station
    from .task import run_draw

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    base = with_features(load_scenario(scenario_path), "projected")
    calibration = calibration_from_station(build_station(base, cameras=False))
    defaults = DrawOptions()
    period = 1.0 / base.cameras[1].frame_rate_hz
    for offset in offsets_s:
        if not 0.0 <= offset < period:
            from ..errors import BadInputError
            raise BadInputError(f"camera 2's capture offset {1000 * offset:g} ms: must lie within one frame period "
                                f"(0-{1000 * period:.1f} ms at {base.cameras[1].frame_rate_hz:g} Hz)")
    rows = []
    for factor in speed_factors:
        for offset in offsets_s:
            for compensate in (False, True):
                cameras = list(base.cameras)
                cameras[1] = dc.replace(cameras[1], capture_offset_s=float(offset))
                scenario = dc.replace(base, cameras=cameras,
                                      control=dc.replace(base.control, timestamp_compensation=compensate))
                options = DrawOptions(transport_speed=defaults.transport_speed * factor,
                                      draw_speed=defaults.draw_speed * factor)
                run = run_draw(scenario, calibration, sim_seconds=sim_seconds, options=options,
                               progress=lambda *a, **k: None)
                errors = marker_stereo_errors(run.built, run.context, calibration)
                row = {"offset_ms": 1000 * offset, "speed_factor": factor, "compensation": compensate,
                       "transport_rms_mm": errors["transport"]["rms_mm"],
                       "transport_speed_mm_s": errors["transport"]["speed_mm_s"],
                       "draw_rms_mm": errors["draw"]["rms_mm"], "draw_speed_mm_s": errors["draw"]["speed_mm_s"],
                       "line_deviation_max_mm": run.metrics.get("line_deviation_max_mm"),
                       "force_rms_error_N": run.metrics.get("force_rms_error_N"),
                       "draw_phase": run.metrics.get("draw_phase")}
                rows.append(row)
                progress(f"stereo timing: camera 2 {row['offset_ms']:.0f} ms late, speed x{factor:g}, compensation "
                         f"{'on' if compensate else 'off'}: marker error transport {row['transport_rms_mm']:.2f} mm "
                         f"RMS, drawing {row['draw_rms_mm'] if row['draw_rms_mm'] is None else round(row['draw_rms_mm'], 2)} mm")
    lines = ["| camera 2 offset | speed | phase | marker error RMS, off | on | off / on |", "|---|---|---|---|---|---|"]
    for factor in speed_factors:
        for offset in offsets_s:
            off, on = [r for r in rows if r["offset_ms"] == 1000 * offset and r["speed_factor"] == factor]
            for phase in ("transport", "draw"):
                a, b = off[f"{phase}_rms_mm"], on[f"{phase}_rms_mm"]
                ratio = a / b if a is not None and b else None
                if metrics is not None:
                    metrics[f"stereo_timing_{1000 * offset:.0f}ms_x{factor:g}_{phase}_ratio"] = ratio
                lines.append(f"| {1000 * offset:.0f} ms | x{factor:g} | {phase} | {a if a is None else round(a, 2)} mm | "
                             f"{b if b is None else round(b, 2)} mm | {ratio if ratio is None else round(ratio, 2)} |")
    (out / "stereo_timing.json").write_text(json.dumps(to_jsonable(rows), indent=2))
    (out / "stereo_timing.md").write_text("\n".join(lines) + "\n")
    if metrics is not None:
        metrics["stereo_timing_rows"] = rows
    for line in lines:
        progress(line)
    return rows
