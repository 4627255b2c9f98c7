"""The thesis's experiments in one report: every figure and the thesis's numbers beside ours.

:func:`build_report` runs a list of *sections*. Each section is a callable
``section(out_dir: pathlib.Path, quick: bool) -> dict`` returning

* ``title``: the section heading;
* ``markdown``: its text, with figures embedded by paths relative to ``out_dir``;
* ``thesis_rows``: a list of ``(quantity, thesis, vfdrake, note)`` string tuples for the one
  side-by-side table at the top of the report;
* optionally ``metrics``: a flat dict merged into ``metrics.json`` (prefixed by the section key).

The sections here are the calibration (thesis 3.1: Tables 3.1-3.4 on rendered images, Figures
3.1-3.5 by Monte Carlo), the grasp (3.2: eq. 3.3, Figures 3.6-3.9; one simulation of the grasp
diagram, :func:`vfdrake.runs.task.run_grasp`) and the drawing (3.3-3.4: the final plane estimate
p-hat, the force plot, Figures 3.10-3.15; one simulation of the drawing diagram from the pen held
at the ready pose, :func:`vfdrake.runs.task.run_draw`). The two are separate runs, as the thesis
reports them: each section stands on its own (a failed grasp still leaves a drawing section) and
the quick report stays short; ``vfdrake demo`` runs them as one task. The force-loop section (the
frequency analysis) and the stereo-error section (the stationary error estimates of 3.3, eq.
2.44) come from :mod:`vfdrake.runs.force_loop` and :mod:`vfdrake.analysis.stereo_error`,
imported when the report runs; a section that cannot be imported or that raises is named in the
report and in ``metrics.json`` (``report_missing_sections``) and the rest of the report is still
written.

The thesis text has no page numbers, so its numbers are cited by table, equation and section.
"""
from __future__ import annotations

import importlib
import json
import time
import traceback
from pathlib import Path

import numpy as np

from ..analysis.thesis_numbers import THESIS, draw_rows, grasp_rows
from ..analysis.thesis_numbers import format_value as _fmt
from ..errors import note_interrupt
from ..runio import RunRecorder, progress, to_jsonable

__all__ = [
    "THESIS", "build_report", "run_report", "default_sections", "markdown_table", "calibration_rows", "grasp_rows",
    "draw_rows", "subset_tables_markdown", "tables_truth", "station_truth", "calibration_section", "grasp_section",
    "draw_section", "ensure_calibration", "subset_spread", "thesis_figures", "imperfections_section",
    "calibration_spread_metrics", "thesis_calibration_spreads", "CALIBRATION_SPREAD_FIGURES",
]

# The thesis's numbers (THESIS) and the grasp and drawing rows beside ours (grasp_rows, draw_rows)
# are in vfdrake.analysis.thesis_numbers, shared with each run's index.html.
_SUBSETS = ("images 1-8", "odd images", "even images")


# ---------------------------------------------------------------------------------------------
# Formatting
# ---------------------------------------------------------------------------------------------
def _cell(text):
    return str(text).replace("|", "\\|").replace("\n", " ")


def markdown_table(rows, header=("quantity", "thesis", "vfdrake", "note")):
    """A Markdown table of string rows (the ``|`` in cells escaped)."""
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(_cell(c) for c in row) + " |" for row in rows]
    return "\n".join(lines) + "\n"


def _figure(out_dir, path, caption):
    rel = Path(path).resolve().relative_to(Path(out_dir).resolve()).as_posix()
    return f"![{caption}]({rel})\n\n*{caption}*\n"


# ---------------------------------------------------------------------------------------------
# Calibration (thesis 3.1)
# ---------------------------------------------------------------------------------------------
def ensure_calibration(out_dir, scenario=None, fresh=False):
    """The rig calibrated from rendered images, shared by the sections through ``out_dir/calibrate``.

    Runs the ``vfdrake calibrate --simulate`` pipeline (8 poses of the chessboard carried by the
    gripper, rendered by the station's cameras) into ``out_dir/calibrate`` unless its
    ``calibration.yaml`` is already there (``fresh=True``: always, after removing the old file, so
    a failed calibration never leaves a stale one for the later sections).

    Returns
    -------
    dict
        The controller calibration (``K1``, ``K2``, ``X_BC1``, ``X_BC2``, ``source``).
    """
    from ..calibration.io import load_calibration
    from ..scenario import load_scenario
    from .calibration import obtain_calibration

    path = Path(out_dir) / "calibrate" / "calibration.yaml"
    if fresh:
        path.unlink(missing_ok=True)
    elif path.is_file():
        return load_calibration(path)
    return obtain_calibration(scenario or load_scenario(None), out_dir)


def tables_truth(K1, K2, X_BC1, X_BC2):
    """True values in the terms of Tables 3.1-3.4 (evaluation only).

    Parameters
    ----------
    K1, K2 : array_like, shape (3, 3)
        Intrinsic matrices (OpenCV convention).
    X_BC1, X_BC2 : array_like, shape (4, 4)
        Camera poses in the robot base frame.

    Returns
    -------
    dict
        ``cam1`` / ``cam2``: (alpha, beta, gamma, u0, v0) px; ``T_b^c1`` (= X_C1B) and ``T_c2^c1``
        (= X_C1C2): (tx, ty, tz) m + roll-pitch-yaw deg.
    """
    from ..camera import K_parameters
    from ..geometry import invert_pose, rpy_deg_from_rotation

    X_C1B = invert_pose(np.asarray(X_BC1, float))
    X_C1C2 = X_C1B @ np.asarray(X_BC2, float)
    return {"cam1": K_parameters(K1), "cam2": K_parameters(K2),
            "T_b^c1": tuple(X_C1B[:3, 3]) + tuple(rpy_deg_from_rotation(X_C1B[:3, :3])),
            "T_c2^c1": tuple(X_C1C2[:3, 3]) + tuple(rpy_deg_from_rotation(X_C1C2[:3, :3]))}


def station_truth(scenario=None):
    """:func:`tables_truth` of the station's true cameras (default scenario unless given)."""
    from ..scenario import load_scenario
    from ..station import build_station

    station = build_station(scenario or load_scenario(None), cameras=False)
    return tables_truth(station.camera_K[0], station.camera_K[1], station.camera_poses[0], station.camera_poses[1])


def _subset_values(entry, key):
    """(alpha, beta, gamma, u0, v0) or (tx, ty, tz, rx, ry, rz) of one subset of subset_comparison."""
    if "error" in entry or key not in entry:
        return None
    value = entry[key]
    if key.startswith("cam"):
        return tuple(value[name] for name in ("alpha", "beta", "gamma", "u0", "v0"))
    return tuple(value["t_m"]) + tuple(value["rpy_deg"])


def subset_spread(values_by_subset):
    """Largest minus smallest value over the calibration subsets, per component (None if any failed)."""
    values = [v for v in values_by_subset.values()]
    if not values or any(v is None for v in values):
        return None
    array = np.asarray(values, float)
    spread = array.max(axis=0) - array.min(axis=0)
    if array.shape[1] == 6:  # angles may wrap at +-180 deg
        angles = array[:, 3:]
        wrapped = (angles - angles[:1] + 180.0) % 360.0 - 180.0
        spread[3:] = wrapped.max(axis=0) - wrapped.min(axis=0)
    return tuple(spread)


#: Scalar calibration figures the ablations explain: (metric key, label, table, component slice,
#: scale to the metric's unit).
CALIBRATION_SPREAD_FIGURES = (
    ("cal_cam_focal_spread_px", "Tables 3.1-3.2: spread of alpha, beta over images 1-8 / odd / even, larger camera (px)",
     ("table_3_1", "table_3_2"), slice(0, 2), 1.0),
    ("cal_cam_principal_point_spread_px", "Tables 3.1-3.2: spread of u0, v0, larger camera (px)",
     ("table_3_1", "table_3_2"), slice(3, 5), 1.0),
    ("cal_X_C1B_translation_spread_mm", "Table 3.3: spread of T_b^c1's translation, largest component (mm)",
     ("table_3_3",), slice(0, 3), 1000.0),
    ("cal_X_C1B_rotation_spread_deg", "Table 3.3: spread of T_b^c1's Euler angles, largest (deg)",
     ("table_3_3",), slice(3, 6), 1.0),
    ("cal_X_C1C2_translation_spread_mm", "Table 3.4: spread of T_c2^c1's translation, largest component (mm)",
     ("table_3_4",), slice(0, 3), 1000.0),
    ("cal_X_C1C2_rotation_spread_deg", "Table 3.4: spread of T_c2^c1's Euler angles, largest (deg)",
     ("table_3_4",), slice(3, 6), 1.0),
)
_TABLE_KEYS = {"table_3_1": "cam1", "table_3_2": "cam2", "table_3_3": "T_b^c1", "table_3_4": "T_c2^c1"}


def _largest_spread(values_by_table, tables, components, scale):
    spreads = [subset_spread(values_by_table[t]) for t in tables]
    if any(sp is None for sp in spreads):
        return None
    return float(max(np.max(np.abs(np.asarray(sp)[components])) for sp in spreads) * scale)


def calibration_spread_metrics(subsets):
    """The scalar spreads of :data:`CALIBRATION_SPREAD_FIGURES` of one
    :func:`~vfdrake.calibration.montecarlo.subset_comparison` ({metric key: value or None})."""
    values = {table: {name: _subset_values(subsets.get(name, {"error": "missing"}), key) for name in _SUBSETS}
              for table, key in _TABLE_KEYS.items()}
    return {key: _largest_spread(values, tables, components, scale)
            for key, _, tables, components, scale in CALIBRATION_SPREAD_FIGURES}


def thesis_calibration_spreads():
    """The same spreads of the thesis's Tables 3.1-3.4."""
    return {key: _largest_spread(THESIS, tables, components, scale)
            for key, _, tables, components, scale in CALIBRATION_SPREAD_FIGURES}


def calibration_rows(subsets, truth, montecarlo_metrics, sigma_px):
    """Side-by-side rows for Tables 3.1-3.4 and the chapter-4 Monte Carlo figures.

    Parameters
    ----------
    subsets : dict
        :func:`vfdrake.calibration.montecarlo.subset_comparison` of the rendered-image calibration.
    truth : dict
        The station's true values (``cam1``, ``cam2``, ``T_b^c1``, ``T_c2^c1``).
    montecarlo_metrics : dict
        {metric key: mean value} of the Monte Carlo at ``sigma_px``.
    """
    rows = []
    tables = (("table_3_1", "cam1", "Table 3.1 camera 1 (alpha, beta, gamma, u0, v0), px", 2),
              ("table_3_2", "cam2", "Table 3.2 camera 2 (alpha, beta, gamma, u0, v0), px", 2),
              ("table_3_3", "T_b^c1", "Table 3.3 T_b^c1 = X_C1B (t m; Euler deg)", 4),
              ("table_3_4", "T_c2^c1", "Table 3.4 T_c2^c1 = X_C1C2 (t m; Euler deg)", 4))
    for table, key, label, digits in tables:
        ours = {name: _subset_values(subsets.get(name, {"error": "missing"}), key) for name in _SUBSETS}
        thesis = THESIS[table]
        note = f"ours: rendered images, 8 poses; station truth {_fmt(truth[key], digits + 2)}"
        if key.startswith("T_"):
            note += " (lab layouts differ: compare with the truth and the subset spread)"
        else:
            note += " (thesis u0, v0 from its lab cameras)"
        rows.append((f"{label}, images 1-8", _fmt(thesis["images 1-8"], digits + 2),
                     _fmt(ours["images 1-8"], digits + 2), note))
        spread_thesis = subset_spread(thesis)
        spread_ours = subset_spread(ours)
        rows.append((f"{label}: spread over images 1-8 / odd / even (max - min)", _fmt(spread_thesis, 2),
                     _fmt(spread_ours, 2), f"{label.split(' ')[0]} {label.split(' ')[1]}: odd = views 1, 3, 5, 7; "
                                           f"even = 2, 4, 6, 8"))
    m = montecarlo_metrics
    alpha_beta = [m.get(f"cam{k}_{p}_rel_error_pct") for k in (1, 2) for p in ("alpha", "beta")]
    alpha_beta = [v for v in alpha_beta if v is not None and np.isfinite(v)]
    rows.append((f"relative error of alpha, beta at sigma = {sigma_px:g} px (%)",
                 f"~{THESIS['alpha_beta_rel_error_pct']:g} (ch. 4 on Figs. 3.1-3.2)",
                 _fmt(max(alpha_beta) if alpha_beta else None),
                 "ours: Monte Carlo mean abs error, largest of the 4, after the final step"))
    u0v0 = [np.hypot(*truth[f"cam{k}"][3:5]) for k in (1, 2)]
    pp = [m.get(f"cam{k}_principal_point_error_px") for k in (1, 2)]
    pp_rel = [100.0 * e / n for e, n in zip(pp, u0v0) if e is not None and np.isfinite(e)]
    rows.append((f"relative error of the principal point at sigma = {sigma_px:g} px (%)",
                 f"~{THESIS['principal_point_rel_error_pct']:g} (ch. 4 on Figs. 3.1-3.2)",
                 _fmt(max(pp_rel) if pp_rel else None),
                 "ours: |error (u0, v0)| / |(u0, v0)|, the larger camera"))
    for name, figure in (("X_C1C2", "3.3"), ("X_BC1", "3.4")):
        t = m.get(f"{name}_translation_error_mm")
        r = m.get(f"{name}_rotation_error_deg")
        rows.append((f"{name} error at sigma = {sigma_px:g} px (mm; deg)",
                     f"< {THESIS['pose_translation_error_below_mm']:g} mm; "
                     f"< {THESIS['pose_rotation_error_below_deg']:g}"
                     f" deg (ch. 4 on Fig. {figure})", f"{_fmt(t)} mm; {_fmt(r)} deg",
                     "ours: Monte Carlo mean of the error norms"))
    return rows


def subset_tables_markdown(subsets, truth):
    """The four subset tables (Tables 3.1-3.4 analogues) with a truth row, as Markdown."""
    lines = []
    for key, title, names in (("cam1", "camera 1 (Table 3.1 analogue), px", ("alpha", "beta", "gamma", "u0", "v0")),
                              ("cam2", "camera 2 (Table 3.2 analogue), px", ("alpha", "beta", "gamma", "u0", "v0")),
                              ("T_b^c1", "T_b^c1 = X_C1B (Table 3.3 analogue)",
                               ("t_x m", "t_y m", "t_z m", "theta_x deg", "theta_y deg", "theta_z deg")),
                              ("T_c2^c1", "T_c2^c1 = X_C1C2 (Table 3.4 analogue)",
                               ("t_x m", "t_y m", "t_z m", "theta_x deg", "theta_y deg", "theta_z deg"))):
        digits = 6 if key.startswith("cam") else 5
        rows = []
        for name in _SUBSETS:
            entry = subsets.get(name, {"error": "missing"})
            values = _subset_values(entry, key)
            views = ", ".join(str(v) for v in entry.get("views", []))
            label = f"{name} ({views})"
            rows.append([label] + ([_fmt(v, digits) for v in values] if values else [entry.get("error", "n/a")] +
                                   [""] * (len(names) - 1)))
        rows.append(["station truth"] + [_fmt(v, digits) for v in truth[key]])
        lines.append(f"**{title}**\n\n" + markdown_table(rows, header=("calibration",) + names))
    return "\n".join(lines)


def calibration_section(out_dir, quick):
    """Thesis 3.1: Tables 3.1-3.4 on rendered images; Figures 3.1-3.5 by Monte Carlo (eqs. 3.1-3.2)."""
    from ..calibration.io import load_corners_npz
    from ..calibration.montecarlo import run_monte_carlo, subset_comparison, write_monte_carlo_outputs

    out_dir = Path(out_dir)
    progress("report: calibration from rendered images (Tables 3.1-3.4 analogues)")
    ensure_calibration(out_dir, fresh=True)
    cal_dir = out_dir / "calibrate"
    observations = load_corners_npz(cal_dir / "corners.npz")
    cal_metrics = json.loads((cal_dir / "metrics.json").read_text())
    # The subsets with the same lens model as the calibration itself (k1 on the thesis conditions).
    subsets = subset_comparison(observations, distortion=cal_metrics.get("distortion_model", "none"))
    truth = station_truth()

    sigmas = (0.05, 0.1, 0.5, 1.0) if quick else (0.05, 0.1, 0.2, 0.5, 1.0)
    trials = 2 if quick else THESIS["montecarlo_trials"]
    progress(f"report: calibration Monte Carlo, sigmas {sigmas} px, {trials} trials each (Figures 3.1-3.5)")
    results = run_monte_carlo(sigmas=sigmas, trials=trials, progress=progress)
    mc_dir = out_dir / "calibration_montecarlo"
    paths = write_monte_carlo_outputs(results, mc_dir, subsets=subsets)
    index = sigmas.index(THESIS["montecarlo_sigma_px"])
    mc_at = {key: values[index] for key, values in results["metrics"].items()}
    rows = calibration_rows(subsets, truth, mc_at, THESIS["montecarlo_sigma_px"])

    md = [f"Calibration of the stereo rig and the robot (Zhang, Tsai-Lenz, joint least squares, eqs. 2.1-2.8) "
          f"from {observations.num_views} views of the chessboard carried by the gripper, rendered by the "
          f"station's two cameras (`vfdrake calibrate --simulate`): final reprojection RMS "
          f"{_fmt(cal_metrics.get('rms_px'))} px; X_BC1 error "
          f"{_fmt(cal_metrics.get('X_BC1_translation_error_mm'))} mm / "
          f"{_fmt(cal_metrics.get('X_BC1_rotation_error_deg'))} deg against the station's truth.\n",
          "As in the thesis, the rig is also calibrated from the odd and from the even views only; the "
          "spread between the three results shows how well 4 views determine each parameter.\n",
          subset_tables_markdown(subsets, truth)]
    for name in ("camera1_pose0_corners.png", "camera2_pose0_corners.png"):
        if (cal_dir / name).is_file():
            md.append(_figure(out_dir, cal_dir / name, f"First calibration view with the detected corners ({name})"))
    md.append(f"**Error analysis (Figures 3.1-3.5).** Virtual images of the thesis-like rig (eqs. 3.1-3.2) with "
              f"white pixel noise sigma, {trials} calibrations per level (the thesis used 10); mean absolute "
              f"errors before (dashed, steps 1-2) and after (solid, step 3) the final optimization, with the "
              f"Cramer-Rao bound dotted. Failures per level: {results['failures']}.\n")
    captions = {"fig3_1": "Figure 3.1 analogue: intrinsic errors, camera 1",
                "fig3_2": "Figure 3.2 analogue: intrinsic errors, camera 2",
                "fig3_3": "Figure 3.3 analogue: errors in T_c2^c1 (X_C1C2)",
                "fig3_4": "Figure 3.4 analogue: errors in T_b^c1 (X_BC1)",
                "fig3_5": "Figure 3.5 analogue: errors in T_g^t (X_GT)"}
    for path in paths:
        if path.suffix == ".png":
            md.append(_figure(out_dir, path, captions.get(path.stem[:6], path.stem)))
    metrics = {"rendered_rms_px": cal_metrics.get("rms_px"),
               "rendered_X_BC1_translation_error_mm": cal_metrics.get("X_BC1_translation_error_mm"),
               "rendered_X_BC1_rotation_error_deg": cal_metrics.get("X_BC1_rotation_error_deg"),
               "montecarlo_trials": trials, "montecarlo_sigmas_px": list(sigmas),
               "montecarlo_failures": results["failures"]}
    metrics.update({f"montecarlo_sigma0.1_{k}": v for k, v in mc_at.items()})
    for name in _SUBSETS:
        entry = subsets.get(name, {})
        metrics[f"subset_{name.replace(' ', '_')}_rms_px"] = entry.get("rms_px")
    return {"title": "Calibration (thesis 3.1, Tables 3.1-3.4, Figures 3.1-3.5)", "markdown": "\n".join(md),
            "thesis_rows": rows, "metrics": metrics}


# ---------------------------------------------------------------------------------------------
# Grasp (thesis 3.2)
# ---------------------------------------------------------------------------------------------
def grasp_section(out_dir, quick):
    """Thesis 3.2: pick up the pen by 4-DOF IBVS with the rendered-image calibration; Figs. 3.6-3.9.

    One simulation of the grasp diagram (:func:`vfdrake.runs.task.run_grasp`) from the scenario's
    start (the pen on the table); figures and ``grasp/metrics.json`` in ``out_dir/grasp``.
    """
    from ..analysis.task_plots import grasp_plots
    from ..scenario import load_scenario
    from .task import run_grasp

    out_dir = Path(out_dir)
    calibration = ensure_calibration(out_dir)
    scenario = load_scenario(None)
    progress("report: grasp (thesis 3.2), one simulation of the grasp diagram")
    run = run_grasp(scenario, calibration, sim_seconds=25.0 if quick else 40.0)
    metrics = run.metrics
    grasp_dir = out_dir / "grasp"
    grasp_dir.mkdir(parents=True, exist_ok=True)
    grasp_plots(run.built.loggers, run.context, run.built.station, grasp_dir)
    (grasp_dir / "metrics.json").write_text(json.dumps(to_jsonable({"command": "report", "stage": "grasp", **metrics}),
                                                   indent=2, sort_keys=True))
    md = [f"4-DOF image-based visual servoing of the gripper's four dots (eqs. 2.20-2.32) to the grasp end point "
          f"specified from the pen's image (eq. 2.32), with the calibration above: one simulation of the grasp "
          f"diagram from the pen lying on the table (`vfdrake grasp`); phase `{metrics.get('grasp_phase')}`, "
          f"realtime factor {_fmt(metrics.get('realtime_factor'))}.\n"]
    for name, caption in (("image_trajectories.png", "Figure 3.6 analogue: image space trajectories, camera 1 and 2"),
                          ("features.png", "Figure 3.7 analogue: image feature positions and references"),
                          ("joints.png", "Figure 3.8 analogue: joint space trajectories"),
                          ("cartesian.png", "Figure 3.9 analogue: Cartesian position / orientation of the gripper")):
        md.append(_figure(out_dir, grasp_dir / name, caption))
    keys = ("grasp_success", "grasp_image_error_px", "grasp_position_error_x_mm", "grasp_position_error_y_mm",
            "grasp_position_error_z_mm", "grasp_rotation_error_deg", "grasp_converged_s", "realtime_factor")
    return {"title": "Picking up the pen (thesis 3.2, eq. 3.3, Figures 3.6-3.9)", "markdown": "\n".join(md),
            "thesis_rows": grasp_rows(metrics), "metrics": {k: metrics.get(k) for k in keys}}


# ---------------------------------------------------------------------------------------------
# Drawing and the plane estimate (thesis 3.3-3.4)
# ---------------------------------------------------------------------------------------------
def draw_section(out_dir, quick):
    """Thesis 3.3-3.4: draw at 2 N with the plane RLS, pen held at the start; Figs. 3.10-3.15.

    One simulation of the drawing diagram (:func:`vfdrake.runs.task.run_draw`) from the pen held
    in the nominal grasp at the ready pose; figures and ``draw/metrics.json`` in ``out_dir/draw``.
    """
    from ..analysis.task_plots import draw_plots
    from ..scenario import load_scenario
    from .task import run_draw

    out_dir = Path(out_dir)
    calibration = ensure_calibration(out_dir)
    scenario = load_scenario(None)
    sim_seconds = 16.0 if quick else 90.0
    progress(f"report: drawing (thesis 3.3-3.4), one simulation of the drawing diagram, up to {sim_seconds:g} s")
    run = run_draw(scenario, calibration, sim_seconds=sim_seconds)
    draw, metrics = run.built, run.metrics
    options = draw.options
    metrics["force_reference_N"] = options.force_reference_N
    draw_dir = out_dir / "draw"
    draw_dir.mkdir(parents=True, exist_ok=True)
    draw_plots(draw.loggers, run.context, draw.station, draw.truth_poses, draw_dir, options, metrics)
    (draw_dir / "metrics.json").write_text(json.dumps(to_jsonable({"command": "report", "stage": "draw", **metrics}),
                                                  indent=2, sort_keys=True))
    md = [f"The pen held in the gripper draws straight lines between the board's dots at F_r = "
          f"{options.force_reference_N:g} N (force P loop with the vision feed-forward, eq. 2.49) while the "
          f"plane is estimated online by RLS (eqs. 2.50-2.51): one simulation of the drawing diagram from the pen "
          f"held in the nominal grasp at the ready pose (`vfdrake draw`; `vfdrake demo` draws after a real grasp in "
          f"one task); phase `{metrics.get('draw_phase')}` after {_fmt(metrics.get('sim_seconds'))} s simulated"
          + (" (quick mode: the run is cut short)" if quick else "") + ".\n"]
    for name, caption in (("pen_image_trajectories.png", "Figures 3.10-3.11 analogue: pen marker in camera 1 and 2"),
                          ("pen_cartesian.png", "Figure 3.12 analogue: pen trajectory in Cartesian space (ink)"),
                          ("velocity_screw.png", "Figure 3.13 analogue: 3-DOF velocity screw"),
                          ("force.png", "Figure 3.14 analogue: measured force F and reference F_r = 2 N"),
                          ("plane.png", "Figure 3.15 analogue: plane parameters p1, p2 and p4")):
        md.append(_figure(out_dir, draw_dir / name, caption))
    keys = ("draw_phase", "force_rms_error_N", "force_max_N", "force_overshoot_N", "contact_lost_s", "p_hat",
            "p_true", "plane_slope_error_deg", "plane_offset_error_mm", "plane_converged_s", "first_contact_s",
            "line_deviation_max_mm", "dot_error_max_mm", "sim_seconds", "realtime_factor")
    return {"title": "Drawing on the board and the plane estimate (thesis 3.3-3.4, Figures 3.10-3.15)",
            "markdown": "\n".join(md), "thesis_rows": draw_rows(metrics), "metrics": {k: metrics.get(k) for k in keys}}


# ---------------------------------------------------------------------------------------------
# The imperfections: which one causes which figure (issue 15)
# ---------------------------------------------------------------------------------------------
def thesis_figures():
    """(metric key, label, thesis value, the thesis's own explanation) of the figures the
    imperfection ablations explain."""
    from ..control.plane_rls import plane_slope_error_deg

    tp_hat, tp_true = THESIS["p_hat"], THESIS["p_true"]
    slope = plane_slope_error_deg([tp_hat[0], tp_hat[1], tp_hat[3]], [tp_true[0], tp_true[1], tp_true[3]])
    spec = "image-space errors of almost 2 px in the end point's specification (sec. 3.2, ch. 4)"
    tx, ty, tz = THESIS["grasp_error_mm"]
    return [
        ("grasp_image_error_px", "grasp: mean image error at convergence (px)", THESIS["grasp_image_error_px"], spec),
        ("grasp_position_error_x_mm", "grasp dX (mm)", tx, spec),
        ("grasp_position_error_y_mm", "grasp dY (mm)", ty, spec),
        ("grasp_position_error_z_mm", "grasp dZ (mm)", tz, spec + "; small in depth thanks to the baseline"),
        ("grasp_rotation_error_deg", "grasp orientation (deg)", THESIS["grasp_rotation_error_deg"], spec),
        ("force_overshoot_N", "first-contact force overshoot (N)",
         THESIS["overshoot_reference_error_mm"] * 1e-3 * THESIS["combined_stiffness_N_per_m"],
         "the plane estimate not yet converged at the first contact: a 1.5 mm reference error (ch. 4)"),
        ("plane_slope_error_deg", "plane slope error of the final p-hat (deg)", slope,
         "the final p-hat of sec. 3.4 against the plane measured with the robot"),
    ]


def _section_metrics(out_dir, name):
    path = Path(out_dir) / name / "metrics.json"
    return json.loads(path.read_text()) if path.is_file() else None


#: Noise seeds of the extra drawing runs of the default (the default's own seed is 0): a single
#: run's plane slope or overshoot is one draw of the sensors' noise, and the thesis reports one run.
REPORT_NOISE_SEEDS = (1, 2, 3, 4)


def imperfections_section(out_dir, quick, runner=None):
    """Which imperfection causes which figure: each group of the default scenario's
    imperfections removed in turn (:mod:`vfdrake.runs.ablation`), the grasp and the drawing run
    again, and every figure that differs from the thesis by more than 2x named with its measured
    cause. The default's own figures are those of the grasp and draw sections (same scenario,
    same seeds), and the drawing is run again with :data:`REPORT_NOISE_SEEDS` (the spread of one run's
    figures, :func:`vfdrake.runs.ablation.explain_differences`); ``--quick`` runs no ablation. ``runner`` replaces
    :func:`vfdrake.runs.ablation.run_imperfection_ablations` (tests)."""
    from ..scenario import load_scenario
    from ..station import build_station
    from ..calibration.io import load_corners_npz
    from ..calibration.montecarlo import subset_comparison
    from .ablation import (CONTROLLER_ABLATIONS, DRAW_FIGURES, GRASP_FIGURES, IMPERFECTION_GROUPS, NOISE_DRAW,
                           explain_differences, removal_label, run_imperfection_ablations)
    from .calibration import calibration_from_station

    out_dir = Path(out_dir)
    scenario = load_scenario(None)
    calibration = ensure_calibration(out_dir)
    base = {**(_section_metrics(out_dir, "grasp") or {}), **(_section_metrics(out_dir, "draw") or {})}
    cal_base = dict(_section_metrics(out_dir, "calibrate") or {})
    # Tables 3.1-3.4's subsets: those the calibration section computed and saved, else computed here.
    saved = out_dir / "calibration_montecarlo" / "montecarlo.json"
    subsets = json.loads(saved.read_text()).get("subset_comparison") if saved.is_file() else None
    corners = out_dir / "calibrate" / "corners.npz"
    if subsets is None and corners.is_file():
        subsets = subset_comparison(load_corners_npz(corners), distortion=cal_base.get("distortion_model", "none"))
    if subsets is not None:
        cal_base.update(calibration_spread_metrics(subsets))
    ablations, cal_ablations, noise_draws = {}, {}, {}
    if not quick:
        truth = calibration_from_station(build_station(scenario, cameras=False))
        progress(f"report: imperfection ablations ({len(IMPERFECTION_GROUPS) + len(CONTROLLER_ABLATIONS)} runs of "
                 f"the grasp and the drawing, {len(REPORT_NOISE_SEEDS)} noise draws of the drawing, 2 workers)")
        results = (runner or run_imperfection_ablations)(
            scenario, calibration, truth, kinds=("grasp", "draw", "calibrate"), workers=2,
            out_dir=out_dir / "ablations", on_progress=progress, noise_seeds=REPORT_NOISE_SEEDS)
        for name, runs in results.items():
            if name.startswith(NOISE_DRAW):
                noise_draws[name] = runs.get("draw", {})
                continue
            ablations[name] = {**runs.get("grasp", {}), **runs.get("draw", {})}
            if "calibrate" in runs:
                cal_ablations[name] = runs["calibrate"]
    thesis_spreads = thesis_calibration_spreads()
    views = "the thesis's 8 lab views: how well 4 of them determine each parameter (Tables 3.1-3.4)"
    figures = thesis_figures() + [(key, label, thesis_spreads[key], views)
                                  for key, label, *_ in CALIBRATION_SPREAD_FIGURES]
    spread_keys = [key for key, *_ in CALIBRATION_SPREAD_FIGURES]
    base_all = {**base, **{k: cal_base.get(k) for k in spread_keys}}
    ablations_all = {name: {**values, **{k: cal_ablations.get(name, {}).get(k) for k in spread_keys}}
                     for name, values in ablations.items()}
    spread = {key: [m.get(key) for m in noise_draws.values() if "error" not in m and m.get(key) is not None]
              for key, _ in DRAW_FIGURES}
    explained = explain_differences(figures, base_all, ablations_all, spread=spread)
    md = ["The default scenario is the thesis's lab with a real lab's imperfections; each group is removed in "
          "turn (the plant made equal to the controller's model in that respect) and the grasp and the drawing "
          "are run again with the same seeds. Three rows change the controller instead: the true camera "
          "parameters for the rendered-image calibration, the undistortion switched off, and the thesis's own "
          "cause of its grasp error added (a 1.7 px error on the grasp's end point, in 3 seeded directions: "
          "each figure the mean of its size). The last rows are the default again with other noise seeds "
          "(the sensors' noise, jitter and faults; the plant is the same): the run-to-run spread a single "
          "run's figure is weighed against.\n"]
    md.append(f"The default's imperfections as the drawing run measured them: servo transport delay "
              f"{_fmt(base.get('servo_delay_s'))} s, largest tool position difference between plant and controller "
              f"model {_fmt(base.get('kinematic_error_max_mm'))} mm, controller k_z "
              f"{_fmt(base.get('tip_stiffness_error_pct'))} % off the plant's, lens distortion up to "
              f"{_fmt(base.get('camera_distortion_max_px'))} px, F/T noise {_fmt(base.get('ft_noise_std_N'))} N at "
              f"the controller's read.\n")
    if quick:
        md.append("*Quick mode: no ablation was run; the causes below are not measured.*\n")
    header = ("run",) + tuple(label for _, label in GRASP_FIGURES + DRAW_FIGURES)
    keys = [k for k, _ in GRASP_FIGURES + DRAW_FIGURES]
    table = [["default (thesis conditions)"] + [_fmt(base.get(k)) for k in keys]]
    for name, values in ablations.items():
        label = removal_label(name)
        table.append([label] + [_fmt(values.get(k)) if "error" not in values else values["error"][:60] for k in keys])
    for name, values in noise_draws.items():
        table.append([f"default, {name}"] + [_fmt(values.get(k)) if k in values else
                                             (values["error"][:60] if "error" in values else "") for k in keys])
    md.append(markdown_table(table, header=header))
    descriptions = {**IMPERFECTION_GROUPS, **CONTROLLER_ABLATIONS}
    md.append("\n".join(f"- **{name}**: {descriptions[name][0]}" for name in ablations) + "\n")
    if cal_ablations:
        cal_keys = ["X_BC1_translation_error_mm", "X_BC1_rotation_error_deg", "X_C1C2_translation_error_mm",
                    "rms_px"] + spread_keys
        rows = [["thesis (Tables 3.1-3.4; ch. 4: below 1 cm, 1 deg)", "< 10", "< 1", "< 10", "n/a"]
                + [_fmt(thesis_spreads[k]) for k in spread_keys]]
        rows.append(["default (thesis conditions)"] + [_fmt(cal_base.get(k)) for k in cal_keys])
        rows += [[removal_label(name)] + [_fmt(m.get(k)) if "error" not in m else m["error"][:40] for k in cal_keys]
                 for name, m in cal_ablations.items()]
        md.append("**The rendered-image calibration without each imperfection that reaches it**, with the "
                  "spreads of Tables 3.1-3.4 (largest component, over images 1-8 / odd / even, each subset "
                  "calibrated with the same lens model)\n\n" + markdown_table(
                      rows, header=("calibration", "X_BC1 error (mm)", "X_BC1 error (deg)", "X_C1C2 error (mm)",
                                    "RMS (px)", "alpha, beta spread (px)", "u0, v0 spread (px)",
                                    "T_b^c1 t spread (mm)", "T_b^c1 angle spread (deg)", "T_c2^c1 t spread (mm)",
                                    "T_c2^c1 angle spread (deg)")))
    md.append("**Figures beyond 2x of the thesis, and their measured cause**\n\n" + "\n".join(
        f"- {r['label']}: ours {_fmt(r['ours'])}, thesis {_fmt(r['thesis'])}: {r['text']}" for r in explained) + "\n")
    thesis_rows = [(f"{r['label']}: ours against the thesis", _fmt(r["thesis"]), _fmt(r["ours"]),
                    r["text"] if (ablations or not r["differs"]) else "beyond 2x; cause not measured (--quick)")
                   for r in explained]
    metrics = {"figures": [{k: r[k] for k in ("key", "thesis", "ours", "ratio", "differs", "cause", "without",
                                              "explained")} for r in explained],
               "ablations": ablations, "calibration_ablations": cal_ablations, "noise_draws": noise_draws}
    return {"title": "Which imperfection causes which figure (ablations of the thesis conditions)",
            "markdown": "\n".join(md), "thesis_rows": thesis_rows, "metrics": metrics}


# ---------------------------------------------------------------------------------------------
# The report
# ---------------------------------------------------------------------------------------------
def default_sections():
    """(key, section callable or "module:function") in report order."""
    return [("calibration", calibration_section), ("grasp", grasp_section), ("draw", draw_section),
            ("imperfections", imperfections_section),
            ("force_loop", "vfdrake.runs.force_loop:report_section"),
            ("stereo_error", "vfdrake.analysis.stereo_error:report_section")]


def _resolve(section):
    if callable(section):
        return section
    module_name, function_name = section.split(":")
    return getattr(importlib.import_module(module_name), function_name)


def _check_result(result):
    if not isinstance(result, dict):
        raise TypeError(f"a section must return a dict, got {type(result).__name__}")
    missing = [k for k in ("title", "markdown", "thesis_rows") if k not in result]
    if missing:
        raise KeyError(f"section result lacks {missing}")
    rows = []
    for row in result["thesis_rows"]:
        row = tuple(row)
        if len(row) != 4:
            raise ValueError(f"thesis_rows entries must be (quantity, thesis, vfdrake, note), got {row!r}")
        rows.append(tuple(str(c) for c in row))
    return rows


def build_report(out_dir, quick=False, sections=None):
    """Run the sections and write ``report.md``, the figures and ``metrics.json`` into ``out_dir``.

    Parameters
    ----------
    out_dir : path-like
        Output folder (created).
    quick : bool
        Short settings (few Monte Carlo trials, a shortened drawing) for tests.
    sections : list of (key, callable or "module:function"), optional
        Default :func:`default_sections`.

    Returns
    -------
    dict
        The metrics written to ``metrics.json`` (``report_sections``, ``report_missing_sections``,
        ``report_thesis_rows``, each section's metrics under ``<key>_...``).
    """
    out_dir = Path(out_dir)
    sections = default_sections() if sections is None else sections
    with RunRecorder(out_dir, "report") as run:
        run.metrics["quick"] = bool(quick)
        done, missing, all_rows, bodies = [], [], [], []
        for key, section in sections:
            started = time.perf_counter()
            try:
                function = _resolve(section)
            except Exception as error:  # noqa: BLE001 - an unavailable module is reported, never silent
                missing.append(f"section {key}: not available ({type(error).__name__}: {error})")
                progress(missing[-1])
                continue
            try:
                result = function(out_dir, quick)
                rows = _check_result(result)
            except KeyboardInterrupt as interrupt:
                # SIGINT / SIGTERM: the report of the sections done so far, then the command stops.
                missing.append(f"section {key}: interrupted by {note_interrupt(interrupt)}")
                progress(f"report: {missing[-1]}; writing the sections done")
                break
            except Exception as error:  # noqa: BLE001 - a failed section is reported and the rest still runs
                missing.append(f"section {key}: failed ({type(error).__name__}: {error})")
                run.metrics[f"{key}_traceback"] = traceback.format_exc()[-3000:]
                progress(missing[-1])
                continue
            seconds = time.perf_counter() - started
            done.append(key)
            all_rows.extend(rows)
            bodies.append((result["title"], result["markdown"]))
            for name, value in (result.get("metrics") or {}).items():
                run.metrics[f"{key}_{name}"] = value
            run.metrics[f"{key}_wall_seconds"] = seconds
            run.checkpoint(f"section {key}")
            progress(f"report: section {key} done in {seconds:.1f} s")
        run.metrics["report_sections"] = done
        run.metrics["report_missing_sections"] = missing
        run.metrics["report_thesis_rows"] = len(all_rows)
        text = ["# vfdrake report: the thesis's experiments beside the simulation\n",
                f"Olsson, *Vision Guided Force Control in Robotics* (Lund 2001), chapter 3, reproduced in the "
                f"Drake station by `vfdrake report`{' --quick' if quick else ''} on "
                f"{time.strftime('%Y-%m-%d %H:%M')}. The thesis's numbers are quoted with their table, "
                f"equation or section (the thesis text has no page numbers); ours are measured in this run.\n"]
        if missing:
            text.append("## Sections not in this report\n\n" + "\n".join(f"- {m}" for m in missing) + "\n")
        text.append("## The thesis's numbers beside ours\n\n" + markdown_table(all_rows))
        for title, body in bodies:
            text.append(f"## {title}\n\n{body}\n")
        (out_dir / "report.md").write_text("\n".join(text))
        run.metrics["report_md"] = str(out_dir / "report.md")
        run.metrics["wall_seconds"] = time.perf_counter() - run._start
        progress(f"report: wrote {out_dir / 'report.md'} ({len(done)} sections, {len(all_rows)} thesis rows"
                 f"{', missing: ' + '; '.join(missing) if missing else ''})")
        return dict(run.metrics)


def run_report(out_dir="out/report", quick=False):
    """``vfdrake report``: :func:`build_report` with the default sections.

    Returns
    -------
    int
        1 when a section failed, else 0 (a section not available in this checkout is named in
        ``report.md`` and does not fail the run).
    """
    metrics = build_report(out_dir, quick=quick)
    missing = metrics.get("report_missing_sections", [])
    failed = [m for m in missing if ": failed (" in m]
    unavailable = [m for m in missing if ": not available (" in m]
    if unavailable:
        progress(f"report: {len(unavailable)} section(s) not available in this checkout (named in report.md)")
    return 1 if failed else 0
