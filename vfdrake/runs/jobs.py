"""The task's command-line jobs: ``vfdrake demo``, ``vfdrake grasp``, ``vfdrake draw`` (and its
``--compare``). Each composes the scenario, the calibration and a run of :mod:`vfdrake.runs.task`
and writes its outputs (``metrics.json``, ``scenario.yaml``, plots, ``replay.html``, camera views and
``camera_views.mp4``) to ``out``;
a failed run still writes the metrics it measured (:class:`vfdrake.runio.RunRecorder`).
"""
from __future__ import annotations

import dataclasses as dc
import json
from pathlib import Path

import numpy as np

from ..analysis.run_page import figure_notes
from ..analysis.task_metrics import ink_polyline
from ..analysis.task_plots import draw_plots, grasp_plots
from ..analysis.task_views import write_camera_views
from ..diagrams.draw import DrawOptions
from ..diagrams.grasp import GraspOptions
from ..errors import check_count, check_sim_seconds
from ..runio import RunRecorder, progress, to_jsonable
from ..scenario import ScenarioError, load_scenario, save_scenario, with_features
from .calibration import obtain_calibration
from .replay import add_camera_frustums, add_detected_dots, add_estimated_plane, add_thick_polyline, set_close_camera
from .task import run_draw, run_grasp, run_task

__all__ = ["run_demo", "close_with_page", "run_grasp_job", "run_draw_job", "run_draw_compare", "start_meshcat", "GRASP_KEYS",
           "DRAW_KEYS", "IMPERFECTION_KEYS", "ABLATIONS", "COMPARE_KEYS", "SEEDED_COMPARISONS", "SEEDED_KEYS",
           "run_seeded_compare", "seeded_summary"]

GRASP_KEYS = ["grasp_success", "grasp_image_error_px", "grasp_position_error_x_mm", "grasp_position_error_y_mm",
              "grasp_position_error_z_mm", "grasp_rotation_error_deg", "grasp_converged_s"]
#: The imperfections a run had (issue 15), recorded with its figures.
IMPERFECTION_KEYS = ["servo_delay_s", "kinematic_error_max_mm", "tip_stiffness_error_pct", "camera_distortion_max_px",
                     "ft_noise_std_N"]
DRAW_KEYS = ["draw_phase", "force_rms_error_N", "force_max_N", "force_overshoot_N", "contact_lost_s",
             "line_deviation_max_mm", "line_deviation_rms_mm", "dot_error_max_mm", "plane_slope_error_deg",
             "plane_offset_error_mm", "p_hat", "plane_converged_s", "plane_slope_error_rms_deg"]


def start_meshcat():
    """A Meshcat server for a replay, listening on localhost only (127.0.0.1: nothing on the
    machine's other addresses); its URL goes to the log. The replay is also saved as
    ``replay.html``, which needs no server."""
    from pydrake.geometry import Meshcat, MeshcatParams
    meshcat = Meshcat(MeshcatParams(host="localhost"))
    progress(f"meshcat: live view at {meshcat.web_url()} (this machine only)")
    return meshcat


def scenario_for_run(scenario_path=None, seed=None, rate_hz=None, ideal_images=False, features=None, cameras=2):
    """The scenario of a run: loaded (None: the built-in default), with the command's overrides
    (``--seed`` must be a non-negative integer: a numpy seed; ``--features`` sets
    ``image.features``, "rendered" or "projected"); ``cameras``: how many the run needs (the
    stereo servo of grasp, draw and demo: 2)."""
    if seed is not None:
        check_count(seed, "--seed", 0)
    scenario = load_scenario(scenario_path)
    if len(scenario.cameras) < cameras:
        raise ScenarioError(f"{scenario_path or 'the default scenario'}: scenario.cameras: this command needs "
                            f"{cameras} cameras (the stereo servo), the scenario has {len(scenario.cameras)}")
    if seed is not None:
        scenario = dc.replace(scenario, seed=int(seed))
    if rate_hz is not None:
        scenario = dc.replace(scenario, control=dc.replace(scenario.control, rate_hz=float(rate_hz)))
    if ideal_images:
        scenario = dc.replace(scenario, image=dc.replace(scenario.image, noise_sigma_gray=0.0, blur_sigma_px=0.0))
    return with_features(scenario, features)


def _write_metrics(path, metrics):
    Path(path).write_text(json.dumps(to_jsonable(metrics), indent=2, sort_keys=True))


def add_ink_to_meshcat(meshcat, station, truth_poses, loggers, context, metrics=None):
    """The replay's extras (:mod:`vfdrake.runs.replay`): the view close to the tool, the ink
    (ground truth) as a thick dark line, the cameras' frustums and, from the drawing's
    ``metrics``, the detected board dots and the final plane estimate."""
    if meshcat is None:
        return
    s = station.scenario
    set_close_camera(meshcat, station.X_WBoard[:3, 3])
    add_camera_frustums(meshcat, s)
    ink = ink_polyline(station, truth_poses, loggers, context) if loggers is not None else np.zeros((0, 3))
    if len(ink) >= 2:
        add_thick_polyline(meshcat, "ink", ink + 0.0008 * station.X_WBoard[:3, 2])
    metrics = metrics or {}
    if metrics.get("dots_detected_B"):
        add_detected_dots(meshcat, metrics["dots_detected_B"])
    if metrics.get("p_hat") is not None:
        add_estimated_plane(meshcat, metrics["p_hat"], s.whiteboard.center_xy, s.whiteboard.half_size)


def _replays(out):
    """The replays a run wrote (paths relative to ``out``): its own and its calibration's."""
    return [name for name in ("replay.html", "calibrate/replay.html") if (Path(out) / name).exists()]


def _camera_views(built, context, calibration, out, stages, undistort, metrics):
    """Write the run's annotated camera views and video (:func:`vfdrake.analysis.task_views.write_camera_views`)
    and record their names (relative to ``out``) in ``metrics`` as ``camera_views`` (with those of
    the calibration the run made first, ``calibrate/camera_views/*.png``) and ``video``."""
    if getattr(built, "camera_views", None) is None:
        return
    info = write_camera_views(built.camera_views, context, built.station, calibration, out, stages=stages,
                              undistort=undistort)
    metrics.update({k: info.get(k) for k in ("camera_views", "video", "video_frames", "video_fps", "video_frame_stride",
                                             "camera_frames", "camera_frame_rate_hz", "camera_view_samples_dropped",
                                             "camera_view_log_MB")})
    calibrate = Path(out) / "calibrate" / "metrics.json"         # a calibration the run made first
    if calibrate.exists():
        calibrated = json.loads(calibrate.read_text()).get("camera_views") or []
        metrics["camera_views"] = [f"calibrate/{name}" for name in calibrated] + metrics["camera_views"]
    progress(f"camera views: {len(info['camera_views'])} images and {info['video']} ({info['video_frames']} frames)")


def run_demo(scenario_path=None, out="out/demo", *, seed=None, replay=True, sim_seconds=120.0, undistort=True,
             features=None):
    """The whole task on a scenario: calibrate the rig from rendered images (``calibrate/``), then
    grasp and draw in one simulation of the task diagram (``grasp/`` and ``draw/`` plots and
    metrics, ``replay.html``, the annotated camera views ``<stage>/camera_views/*.png`` and
    ``camera_views.mp4``, listed in ``metrics.json`` as ``camera_views`` and ``video``,
    :func:`vfdrake.analysis.task_views.write_camera_views`); top-level ``metrics.json`` with each stage's figures, the
    real-time factor over all simulated time and ``task_success``. ``undistort=False`` is the
    ablation of the lens model: the controller uses the distorted pixels as they are.
    ``features="projected"``: the task's cameras project the known dots instead of rendering
    (``image.features``; the calibration still renders its chessboard images); ``rendering`` in
    ``metrics.json`` says which, ``realtime_factor_task`` is the task simulation's own.

    Returns
    -------
    int
        0 when the task succeeded, 1 otherwise.
    """
    with RunRecorder(out, "demo") as rec:
        scenario = scenario_for_run(scenario_path, seed, features=features)
        save_scenario(scenario, rec.path("scenario.yaml"))
        rec.metrics["rendering"] = scenario.image.features == "rendered"
        calibration = obtain_calibration(scenario, rec.out, scenario_path=scenario_path, replay=replay)
        rec.metrics["calibration_source"] = calibration["source"]
        progress(f"demo: calibration from {calibration['source']}")
        cal_metrics = json.loads((rec.out / "calibrate" / "metrics.json").read_text())
        for key in ("X_BC1_translation_error_mm", "X_BC1_rotation_error_deg", "X_C1C2_translation_error_mm",
                    "cam1_alpha_rel_error_pct", "cam2_alpha_rel_error_pct", "rms_px"):
            rec.metrics[f"calibration_{key}"] = cal_metrics.get(key)
        sim_total = float(cal_metrics.get("sim_seconds", 0.0))
        wall_total = float(cal_metrics.get("simulation_wall_seconds", 0.0))
        rec.metrics["realtime_factor_calibration"] = sim_total / wall_total if wall_total else None
        rec.checkpoint("calibrate")
        meshcat = start_meshcat() if replay else None
        progress("demo: the task (grasp the pen, draw on the board) in one simulation"
                 + ("" if undistort else " (ablation: no undistortion)"))
        rec.metrics["undistort"] = bool(undistort)
        rec.metrics["windowed_rendering"] = bool(scenario.image.windowed_rendering
                                                 and scenario.image.features == "rendered")
        run = run_task(scenario, calibration, meshcat=meshcat, sim_seconds=sim_seconds,
                       grasp_options=GraspOptions(undistort=bool(undistort)),
                       draw_options=DrawOptions(undistort=bool(undistort)))
        task, context, metrics = run.built, run.context, run.metrics
        for stage in ("grasp", "draw"):
            (rec.out / stage).mkdir(exist_ok=True)
        grasp_end = metrics.get("grasp_converged_s")
        grasp_plots(task.loggers, context, task.station, rec.out / "grasp", prefix="grasp_",
                    t_end=None if grasp_end is None else grasp_end + 4.0)
        draw_plots(task.loggers, context, task.station, task.truth_poses, rec.out / "draw", task.draw_options, metrics)
        _write_metrics(rec.out / "grasp" / "metrics.json",
                       {"command": "demo", "stage": "grasp",
                        **{k: v for k, v in metrics.items() if k.startswith(("grasp", "camera", "pen_"))}})
        _write_metrics(rec.out / "draw" / "metrics.json",
                       {"command": "demo", "stage": "draw",
                        **{k: v for k, v in metrics.items() if not k.startswith(("grasp", "camera"))}})
        _camera_views(task, context, calibration, rec.out, {"grasp": rec.out / "grasp", "draw": rec.out / "draw"},
                      bool(undistort), rec.metrics)
        if meshcat is not None:
            add_ink_to_meshcat(meshcat, task.station, task.truth_poses, task.loggers, context, metrics)
            rec.path("replay.html").write_text(meshcat.StaticHtml())
        rec.metrics["replays"] = _replays(rec.out)
        rec.metrics.update({k: metrics.get(k) for k in GRASP_KEYS + DRAW_KEYS + IMPERFECTION_KEYS})
        rec.metrics["task_phase"] = metrics["task_phase"]
        rec.metrics["realtime_factor_task"] = metrics["realtime_factor"]
        sim_total += metrics["sim_seconds"]
        wall_total += metrics["simulation_wall_seconds"]
        rec.metrics["sim_seconds"] = sim_total
        rec.metrics["simulation_wall_seconds"] = wall_total
        rec.metrics["realtime_factor"] = sim_total / wall_total
        rec.metrics["task_success"] = metrics["task_success"]
        if not metrics["grasp_success"]:
            progress(f"demo: the grasp failed (phase {metrics['grasp_phase']}): " + "; ".join(metrics["grasp_log"][-2:]))
        progress(f"demo: task success {metrics['task_success']}; realtime factor {rec.metrics['realtime_factor']:.2f}; "
                 f"wrote {rec.out}")
    close_with_page(rec, "demo")
    return 0 if rec.metrics.get("task_success") else 1


def close_with_page(rec, command):
    """The closing note of a run: each figure, what it shows and the thesis figure it stands for
    (progress lines), then the path of the run's page ``index.html`` on stdout (its last line)."""
    if rec.page is None:
        return
    for line in figure_notes(rec.out):
        progress(f"{command}: {line}")
    print(f"{command}: open {rec.page} (the run's page: figures, metrics beside the thesis's, replays)", flush=True)


def run_grasp_job(scenario_path=None, out="out/grasp", *, seed=None, ideal=False, calibration_path=None,
                  sim_seconds=30.0, replay=True, features=None):
    """``vfdrake grasp``: the grasp alone; metrics, the plots of thesis Figs. 3.6-3.9, replay
    (``features``: the cameras' ``image.features``, None: the scenario's).

    Without ``ideal`` or ``calibration_path``, the rig is calibrated first (into ``out/calibrate``),
    as ``vfdrake draw`` does (both call :func:`~vfdrake.runs.calibration.obtain_calibration`); the
    calibration's ``source`` is printed and recorded as ``calibration_source``. Returns 0 when the
    pen was grasped and lifted, else 1.
    """
    with RunRecorder(out, "grasp") as rec:
        check_sim_seconds(sim_seconds)
        scenario = scenario_for_run(scenario_path, seed, ideal_images=ideal, features=features)
        save_scenario(scenario, rec.path("scenario.yaml"))
        calibration = obtain_calibration(scenario, rec.out, ideal=ideal, calibration_path=calibration_path,
                                         scenario_path=scenario_path, replay=replay)
        rec.metrics["calibration_source"] = calibration["source"]
        meshcat = start_meshcat() if replay else None
        progress(f"grasp: scenario '{scenario.name}', calibration from {calibration['source']}")
        run = run_grasp(scenario, calibration, sim_seconds=sim_seconds, meshcat=meshcat)
        rec.metrics.update(run.metrics)
        grasp_plots(run.built.loggers, run.context, run.built.station, rec.out)
        _camera_views(run.built, run.context, calibration, rec.out, {"grasp": rec.out}, run.built.options.undistort,
                      rec.metrics)
        if meshcat is not None:
            add_ink_to_meshcat(meshcat, run.built.station, None, None, None)
            rec.path("replay.html").write_text(meshcat.StaticHtml())
        rec.metrics["replays"] = _replays(rec.out)
        progress(f"grasp: success {run.metrics['grasp_success']}, image error "
                 f"{run.metrics.get('grasp_image_error_px')} px; wrote {rec.out}")
    return 0 if rec.metrics.get("grasp_success") else 1


def _draw_outputs(run, out, meshcat=None):
    draw = run.built
    draw_plots(draw.loggers, run.context, draw.station, draw.truth_poses, out, draw.options, run.metrics)
    add_ink_to_meshcat(meshcat, draw.station, draw.truth_poses, draw.loggers, run.context, run.metrics)


def run_draw_job(scenario_path=None, out="out/draw", *, seed=None, rate_hz=None, ideal=False, calibration_path=None,
                 replay=True, compare=False, sim_seconds=90.0, features=None, orientation=None):
    """``vfdrake draw``: the drawing alone, the pen held at the ready pose; metrics, the plots of
    thesis Figs. 3.10-3.15, replay; with ``compare`` the ablations instead (:func:`run_draw_compare`);
    ``features``: the cameras' ``image.features`` (None: the scenario's); ``orientation``: the
    scenario's ``control.draw_orientation`` ("fixed" or "normal"; None: the scenario's).
    Returns 0 when the drawing reached done, else 1."""
    with RunRecorder(out, "draw") as rec:
        scenario = scenario_for_run(scenario_path, seed, rate_hz, features=features)
        if orientation is not None:
            scenario = dc.replace(scenario, control=dc.replace(scenario.control, draw_orientation=str(orientation)))
        save_scenario(scenario, rec.path("scenario.yaml"))
        calibration = obtain_calibration(scenario, rec.out, ideal=ideal, calibration_path=calibration_path,
                                         scenario_path=scenario_path, replay=replay)
        rec.metrics["calibration_source"] = calibration["source"]
        progress(f"draw: calibration from {calibration['source']}")
        if compare:
            rec.metrics.update(run_draw_compare(scenario, calibration, rec.out))
            return 0
        meshcat = start_meshcat() if replay else None
        progress(f"draw: scenario '{scenario.name}' at {scenario.control.rate_hz:g} Hz")
        run = run_draw(scenario, calibration, sim_seconds=sim_seconds, meshcat=meshcat)
        rec.metrics.update(run.metrics)
        _draw_outputs(run, rec.out, meshcat)
        _camera_views(run.built, run.context, calibration, rec.out, {"draw": rec.out}, run.built.options.undistort,
                      rec.metrics)
        if meshcat is not None:
            rec.path("replay.html").write_text(meshcat.StaticHtml())
        rec.metrics["replays"] = _replays(rec.out)
        slope = run.metrics.get("plane_slope_error_deg")
        progress(f"draw: force RMS error {run.metrics.get('force_rms_error_N')} N, line deviation max "
                 f"{run.metrics.get('line_deviation_max_mm')} mm, plane slope error "
                 f"{slope if slope is None else round(slope, 3)} deg; wrote {rec.out}")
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
COMPARE_KEYS = ["draw_phase", "force_rms_error_N", "force_max_N", "force_overshoot_N", "contact_lost_s",
                "plane_slope_error_deg", "plane_slope_error_rms_deg", "plane_offset_error_mm", "plane_converged_s",
                "line_deviation_max_mm", "dot_error_max_mm", "realtime_factor"]


#: Blocks beyond the thesis (issue 20) against its method, each run on several seeds: a row's
#: ``control`` changes on top of :data:`SEEDED_BASELINE` (the thesis's method).
SEEDED_BASELINE = {"timestamp_compensation": False, "force_law": "p"}
SEEDED_COMPARISONS = {
    "thesis method (P law, no time-stamp compensation)": {},
    "time-stamp compensation on": {"timestamp_compensation": True},
    "impedance force law": {"force_law": "impedance"},
}
#: The figures of the seeded rows (mean and spread over the seeds).
SEEDED_KEYS = ["force_rms_error_N", "force_overshoot_N", "line_deviation_max_mm", "dot_error_max_mm",
               "contact_lost_s", "plane_slope_error_deg"]


def seeded_summary(runs_by_seed, keys=SEEDED_KEYS):
    """Mean, standard deviation (ddof 1), min and max over seeds of each figure, and how many
    seeds reached done: ``{key: {"mean", "std", "min", "max"}, "seeds", "done"}``; a figure a run
    did not measure (None) is left out of its statistics."""
    summary = {"seeds": len(runs_by_seed), "done": sum(m.get("draw_phase") == "done" for m in runs_by_seed)}
    for key in keys:
        values = np.array([m[key] for m in runs_by_seed if isinstance(m.get(key), (int, float))], float)
        summary[key] = None if values.size == 0 else {
            "mean": float(values.mean()), "std": float(values.std(ddof=1)) if values.size > 1 else 0.0,
            "min": float(values.min()), "max": float(values.max())}
    return summary


def seeded_table(summaries, features, seeds, keys=SEEDED_KEYS):
    """Markdown table of :func:`seeded_summary` rows: each cell ``mean ± sd`` over the seeds."""
    lines = [f"Beyond the thesis (issue 20), image.features = {features}, seeds {list(seeds)}: mean ± sd over the seeds",
             "", "| run | done/seeds | " + " | ".join(keys) + " |", "|---" * (len(keys) + 2) + "|"]
    for name, row in summaries.items():
        cells = ["-" if row[k] is None else f"{row[k]['mean']:.3f} ± {row[k]['std']:.3f}" for k in keys]
        lines.append(f"| {name} | {row['done']}/{row['seeds']} | " + " | ".join(cells) + " |")
    return lines


def run_seeded_compare(scenario, calibration, out, comparisons=None, n_seeds=3, features="projected"):
    """Each of ``comparisons`` (default :data:`SEEDED_COMPARISONS`) on ``n_seeds`` seeds (the
    scenario's and the next ones) with ``image.features = features`` (projected: fast; the
    controller is the same); one sub-folder per run under ``out/seeded``. Returns
    ``({name: seeded_summary}, markdown lines)``."""
    comparisons = SEEDED_COMPARISONS if comparisons is None else comparisons
    base = with_features(scenario, features)
    seeds = [base.seed + i for i in range(n_seeds)]
    summaries = {}
    for name, changes in comparisons.items():
        control = dc.replace(base.control, **{**SEEDED_BASELINE, **changes})
        metrics = []
        for seed in seeds:
            progress(f"draw --compare: {name}, seed {seed}")
            sub = Path(out) / "seeded" / (_folder_name(name) + f"_seed{seed}")
            sub.mkdir(parents=True, exist_ok=True)
            run = run_draw(dc.replace(base, control=control, seed=seed), calibration)
            _draw_outputs(run, sub)
            _write_metrics(sub / "metrics.json", {"command": "draw --compare", "stage": name, "seed": seed, **run.metrics})
            metrics.append(run.metrics)
        summaries[name] = seeded_summary(metrics)
    return summaries, seeded_table(summaries, features, seeds)


def _folder_name(name):
    return name.replace(" ", "_").replace(",", "").replace("(", "").replace(")", "").replace(".", "")


def run_draw_compare(scenario, calibration, out):
    """The ablations at the scenario's rate and the full method at 15 and 30 Hz, then the blocks
    beyond the thesis on three seeds (:func:`run_seeded_compare`); ``compare.md``,
    ``compare.json`` and one sub-folder per run. Returns ``{"compare": rows, "compare_seeded": ...}``."""
    rows = {}
    runs = [(name, scenario, DrawOptions(**changes)) for name, changes in ABLATIONS.items()]
    other = 30.0 if scenario.control.rate_hz == 15.0 else 15.0
    runs.append((f"full method at {other:g} Hz", dc.replace(scenario, control=dc.replace(scenario.control, rate_hz=other)),
                 DrawOptions()))
    for name, sc, options in runs:
        progress(f"draw --compare: {name}")
        sub = Path(out) / name.replace(" ", "_").replace(",", "").replace("(", "").replace(")", "").replace(".", "")
        sub.mkdir(parents=True, exist_ok=True)
        run = run_draw(sc, calibration, options=options)
        _draw_outputs(run, sub)
        rows[name] = {k: run.metrics.get(k) for k in COMPARE_KEYS}
        rows[name]["rate_hz"] = sc.control.rate_hz
        _write_metrics(sub / "metrics.json", {"command": "draw --compare", "stage": name, **run.metrics})
    lines = ["| run | rate Hz | " + " | ".join(COMPARE_KEYS) + " |", "|---" * (len(COMPARE_KEYS) + 2) + "|"]
    for name, row in rows.items():
        cells = [f"{row[k]:.3f}" if isinstance(row[k], float) else str(row[k]) for k in COMPARE_KEYS]
        lines.append(f"| {name} | {row['rate_hz']:g} | " + " | ".join(cells) + " |")
    seeded, seeded_lines = run_seeded_compare(scenario, calibration, out)
    lines += [""] + seeded_lines
    (Path(out) / "compare.md").write_text("\n".join(lines) + "\n")
    (Path(out) / "compare.json").write_text(json.dumps(to_jsonable({**rows, "seeded": seeded}), indent=2))
    progress("draw --compare: wrote compare.md")
    return {"compare": rows, "compare_seeded": seeded}
