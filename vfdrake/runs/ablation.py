"""Which imperfection causes which figure: ablations of the station's imperfections (issue 15).

The default scenario (``models/scenarios/default.yaml``) is the thesis's lab with the
imperfections a real one has; :data:`IMPERFECTION_GROUPS` names them in groups, and
:func:`without_imperfection` returns the scenario with one group removed (the plant made equal to
the controller's model in that respect only). :func:`run_imperfection_ablations` runs the grasp
(:func:`vfdrake.runs.task.run_grasp`) and the drawing (:func:`vfdrake.runs.task.run_draw`) on
each, in worker processes, and :func:`explain_differences` names, for each figure that differs
from the thesis's by more than a factor, the group whose removal moves it most (the measured
cause), or says that none of the modelled imperfections accounts for the gap. ``vfdrake report``
uses them (its ``imperfections`` section).

Two ablations are of the controller rather than the plant: ``calibration`` (the true camera
parameters instead of the rendered-image calibration) and ``undistortion off`` (the lens stays,
the controller ignores the calibration's lens model; not an imperfection removed, a method removed).
"""
from __future__ import annotations

import concurrent.futures as cf
import dataclasses as dc
import math
import multiprocessing as mp
from pathlib import Path

import numpy as np

__all__ = ["IMPERFECTION_GROUPS", "CONTROLLER_ABLATIONS", "without_imperfection", "ablation_calibration",
           "run_imperfection_ablations", "explain_differences", "removal_label", "GRASP_FIGURES", "DRAW_FIGURES", "mean_of_draws", "with_seed",
           "NOISE_DRAW", "THESIS_SPECIFICATION_SEEDS"]

#: Groups of the station's imperfections: name -> (what is removed, the runs it affects).
IMPERFECTION_GROUPS = {
    "servo": ("the servo's transport delay, its 4 ms sample hold, joint speed and acceleration limits and "
              "joint friction (and the controller's dead time)", ("grasp", "draw", "calibrate")),
    "kinematics": ("the plant's link-length and joint-offset errors (the controller's nominal kinematics become "
                   "exact)", ("grasp", "draw", "calibrate")),
    "pen stiffness": ("the 11 % error of the controller's nominal k_z (it gets the plant's)", ("draw",)),
    "lens": ("the lens distortion (pinhole cameras; the calibration's lens model zeroed)", ("grasp", "draw", "calibrate")),
    "image sensor": ("shot and read noise and the capture-time jitter (the additive noise stays)",
                     ("grasp", "draw", "calibrate")),
    "F/T read": ("reading the 125 Hz-filtered F/T signal at the control instant (averaged over each sample "
                 "instead, on the sensor's own 30 Hz schedule)", ("draw",)),
    "grasp offset": ("the pen's offset from the nominal grasp when the drawing starts with it held", ("draw",)),
    "board flexibility": ("the board's tilt about its stand under the pen's force (a rigid, welded board)",
                          ("draw",)),
}

#: Ablations of the controller: name -> (what changes, the runs it affects).
CONTROLLER_ABLATIONS = {
    "calibration": ("the rendered-image calibration (the true camera parameters instead)", ("grasp", "draw")),
    "undistortion off": ("the controller's undistortion (the lens stays; tracker, IBVS, triangulation and "
                         "detections use the distorted pixels)", ("grasp", "draw")),
    "thesis end-point error": ("an error added, not removed: a constant 1.7 px on every grasp end point y_r in "
                               "a seeded direction (the thesis's own cause of its grasp error, 'image-space "
                               "errors of almost 2 px' in the specification, sec. 3.2); each figure is the mean "
                               "of its size over 3 seeds of the directions (one draw's split among the axes is "
                               "that draw's direction)", ("grasp",)),
}

#: Runs that add the thesis's own cause of a figure instead of removing one of ours.
ADDED_CAUSES = ("thesis end-point error",)

#: The injected end-point specification error of the ``thesis end-point error`` run, px (the
#: thesis's mean image error at convergence, sec. 3.2).
THESIS_SPECIFICATION_ERROR_PX = 1.7

#: Seeds of the injected error's directions; the ``thesis end-point error`` figures are the mean
#: of their sizes over these draws (the thesis's object-frame axes and the direction of its error
#: are not given, so one direction would decide which axis gets the error).
THESIS_SPECIFICATION_SEEDS = (0, 1, 2)

#: Prefix of the noise-draw runs: the default scenario with another ``seed`` (the sensors' noise,
#: jitter and faults only; the plant's imperfections are the scenario's own numbers).
NOISE_DRAW = "noise seed"

#: Figures of each run the ablations report: (metric key, label).
GRASP_FIGURES = (("grasp_image_error_px", "grasp image error (px)"),
                 ("grasp_position_error_x_mm", "grasp dX (mm)"), ("grasp_position_error_y_mm", "grasp dY (mm)"),
                 ("grasp_position_error_z_mm", "grasp dZ (mm)"), ("grasp_rotation_error_deg", "grasp rotation (deg)"))
DRAW_FIGURES = (("force_overshoot_N", "first-contact overshoot (N)"),
                ("plane_slope_error_deg", "plane slope error (deg)"),
                ("force_rms_error_N", "force RMS error (N)"), ("line_deviation_max_mm", "line deviation max (mm)"))


def without_imperfection(scenario, name):
    """The scenario with one group of :data:`IMPERFECTION_GROUPS` removed (``name``).

    Controller ablations (:data:`CONTROLLER_ABLATIONS`) leave the scenario as it is.

    Raises
    ------
    KeyError
        For an unknown name (the message lists the known ones).
    """
    if name in CONTROLLER_ABLATIONS:
        return scenario
    if name not in IMPERFECTION_GROUPS:
        raise KeyError(f"unknown imperfection {name!r}; known: {sorted(IMPERFECTION_GROUPS) + sorted(CONTROLLER_ABLATIONS)}")
    r, c = scenario.robot, scenario.control
    if name == "servo":
        return dc.replace(scenario, robot=dc.replace(r, servo_delay_s=0.0, servo_sample_period_s=0.0,
                                                     joint_speed_limit_deg_s=[], joint_acceleration_limit_deg_s2=[],
                                                     joint_coulomb_friction_Nm=[], joint_viscous_friction_Nms=[]),
                          control=dc.replace(c, servo_dead_time_s=0.0))
    if name == "kinematics":
        return dc.replace(scenario, robot=dc.replace(r, link_length_error_m=[], joint_offset_error_deg=[]))
    if name == "pen stiffness":
        return dc.replace(scenario, control=dc.replace(c, pen_stiffness_N_per_m=scenario.pen.tip_stiffness_N_per_m))
    if name == "lens":
        return dc.replace(scenario, cameras=[dc.replace(cam, distortion=[]) for cam in scenario.cameras])
    if name == "image sensor":
        return dc.replace(scenario, cameras=[dc.replace(cam, capture_jitter_s=0.0) for cam in scenario.cameras],
                          image=dc.replace(scenario.image, full_well_electrons=0.0, read_noise_gray=0.0))
    if name == "board flexibility":
        return dc.replace(scenario, whiteboard=dc.replace(scenario.whiteboard, tilt_stiffness_Nm_per_rad=0.0))
    if name == "F/T read":
        return dc.replace(scenario, force_sensor=dc.replace(scenario.force_sensor, average_samples=True,
                                                            synchronized=False))
    return dc.replace(scenario, pen=dc.replace(scenario.pen, grasp_offset_m=[], grasp_offset_deg=0.0))


def ablation_calibration(name, calibration, true_calibration):
    """The controller's calibration in ablation ``name``: the truth for ``calibration``, the lens
    model zeroed for ``lens``, else ``calibration`` itself."""
    if name == "calibration":
        return dict(true_calibration)
    if name == "lens":
        out = dict(calibration)
        out["dist1"], out["dist2"] = np.zeros(5), np.zeros(5)
        return out
    return calibration


def removal_label(name):
    """How a run of ablation ``name`` reads in a sentence: ``without servo``, ``with the true
    calibration``, ``with undistortion off``."""
    if name == "calibration":
        return "with the true calibration"
    if name == "thesis end-point error":
        return "with the thesis's 1.7 px end-point error added"
    if name in CONTROLLER_ABLATIONS or name.startswith(NOISE_DRAW):
        return f"with {name}"
    return f"without {name}"


def _job(spec):
    """One ablation run in a worker process: (name, kind, metrics or {"error": text})."""
    name, kind, scenario, calibration, out_dir = spec
    try:
        if kind == "calibrate":
            import json
            from pathlib import Path
            from .calibration import obtain_calibration
            from ..calibration.io import load_corners_npz
            from ..calibration.montecarlo import subset_comparison
            from .report import calibration_spread_metrics
            obtain_calibration(scenario, out_dir)
            cal_dir = Path(out_dir) / "calibrate"
            metrics = json.loads((cal_dir / "metrics.json").read_text())
            out = {k: metrics.get(k) for k in ("X_BC1_translation_error_mm", "X_BC1_rotation_error_deg",
                                               "X_C1C2_translation_error_mm", "rms_px")}
            # Tables 3.1-3.4's spreads over images 1-8 / odd / even, with the calibration's lens model.
            subsets = subset_comparison(load_corners_npz(cal_dir / "corners.npz"),
                                        distortion=metrics.get("distortion_model", "none"))
            out.update(calibration_spread_metrics(subsets))
            return name, kind, out
        from ..diagrams.draw import DrawOptions
        from ..diagrams.grasp import GraspOptions
        from .task import run_draw, run_grasp
        undistort = name != "undistortion off"
        if kind == "grasp":
            keys = [k for k, _ in GRASP_FIGURES] + ["grasp_success", "grasp_phase"]
            if name == "thesis end-point error":
                draws = [run_grasp(scenario, calibration, sim_seconds=40.0, progress=lambda *a, **k: None,
                                   options=GraspOptions(specification_error_px=THESIS_SPECIFICATION_ERROR_PX,
                                                        specification_error_seed=seed)).metrics
                         for seed in THESIS_SPECIFICATION_SEEDS]
                return name, kind, mean_of_draws(draws, keys)
            run = run_grasp(scenario, calibration, sim_seconds=40.0, options=GraspOptions(undistort=undistort),
                            progress=lambda *a, **k: None)
        else:
            run = run_draw(scenario, calibration, options=DrawOptions(undistort=undistort),
                           progress=lambda *a, **k: None)
            keys = [k for k, _ in DRAW_FIGURES] + ["draw_phase", "contact_lost_s"]
        return name, kind, {k: run.metrics.get(k) for k in keys}
    except Exception as error:  # noqa: BLE001 - one failed ablation is reported, the others still run
        return name, kind, {"error": f"{type(error).__name__}: {error}"}


def mean_of_draws(draws, keys):
    """One run's metrics from several draws: each numeric figure the mean of its size (the
    draws' values in ``<key>_draws``), ``grasp_success`` true only when every draw succeeded,
    other keys from the first draw.

    Parameters
    ----------
    draws : sequence of dict
        The draws' metrics.
    keys : sequence of str
    """
    out = {}
    for key in keys:
        values = [d.get(key) for d in draws]
        if key == "grasp_success":
            out[key] = all(bool(v) for v in values)
        elif all(isinstance(v, (int, float)) and not isinstance(v, bool) and np.isfinite(v) for v in values):
            out[key] = float(np.mean(np.abs(values)))
            out[f"{key}_draws"] = [float(v) for v in values]
        else:
            out[key] = values[0]
    return out


def with_seed(scenario, seed):
    """The scenario with another noise ``seed`` (sensor noise, jitter, faults; nothing else)."""
    return dc.replace(scenario, seed=int(seed))


def run_imperfection_ablations(scenario, calibration, true_calibration, names=None, kinds=("grasp", "draw"),
                               workers=2, out_dir=None, on_progress=None, noise_seeds=()):
    """Run each ablation's affected runs; ``{name: {"grasp": metrics, "draw": metrics, ...}}``.

    Parameters
    ----------
    scenario : Scenario
        The default (thesis conditions).
    calibration, true_calibration : dict
        The controller's calibration of the default, and the station's true camera parameters.
    names : sequence of str, optional
        Default: every group of :data:`IMPERFECTION_GROUPS` and :data:`CONTROLLER_ABLATIONS`.
    kinds : sequence of str
        Which runs: ``"grasp"``, ``"draw"``, ``"calibrate"`` (the rendered-image calibration of
        the ablated scenario, into ``out_dir/<name>/``; needs ``out_dir``).
    workers : int
        Worker processes ("spawn": Drake is not fork-safe); 1 runs in this process.
    noise_seeds : sequence of int
        Extra drawing runs of the unchanged scenario with these noise seeds (:func:`with_seed`),
        in the same pool: ``results["noise seed <k>"]["draw"]``; the run-to-run spread that
        :func:`explain_differences` weighs a single run's figure against.
    """
    groups = {**IMPERFECTION_GROUPS, **CONTROLLER_ABLATIONS}
    names = list(groups) if names is None else list(names)
    specs = []
    for name in names:
        affected = groups[name][1]
        for kind in kinds:
            if kind not in affected:
                continue
            sub = None if out_dir is None else str(Path(out_dir) / name.replace(" ", "_").replace("/", ""))
            specs.append((name, kind, without_imperfection(scenario, name),
                          ablation_calibration(name, calibration, true_calibration), sub))
    for seed in noise_seeds:
        specs.append((f"{NOISE_DRAW} {int(seed)}", "draw", with_seed(scenario, seed), calibration, None))
    results = {name: {} for name in names}
    results.update({f"{NOISE_DRAW} {int(seed)}": {} for seed in noise_seeds})
    if workers <= 1:
        done = map(_job, specs)
    else:
        pool = cf.ProcessPoolExecutor(max_workers=int(workers), mp_context=mp.get_context("spawn"))
        done = pool.map(_job, specs)
    try:
        for i, (name, kind, metrics) in enumerate(done):
            results[name][kind] = metrics
            if on_progress is not None:
                on_progress(f"ablation {i + 1}/{len(specs)}: {removal_label(name)}, {kind}"
                            + (f": {metrics['error']}" if "error" in metrics else ""))
    finally:
        if workers > 1:
            pool.shutdown()
    return results


def explain_differences(figures, base, ablations, factor=2.0, spread=None):
    """For each figure that differs from the thesis by more than ``factor``, its measured cause.

    Parameters
    ----------
    figures : sequence of (key, label, thesis value, thesis's own explanation)
    base : dict
        The default run's metrics (all keys of ``figures``).
    ablations : dict
        {ablation name: {metric key: value}} (the runs' metrics merged per ablation).
    factor : float
    spread : dict, optional
        {metric key: [the figure in other noise draws of the same scenario]}: a figure beyond
        ``factor`` in this run whose median over this run and the draws is within ``factor`` of
        the thesis is explained by the draw (``cause`` "noise draw"); otherwise the spread is
        quoted in the text.

    Returns
    -------
    list of dict
        One per figure: ``key``, ``label``, ``thesis``, ``ours``, ``ratio`` (ours / thesis),
        ``differs`` (beyond ``factor`` either way), ``cause`` (ours above the thesis: the ablation
        whose run lowers the figure most; otherwise the one that moves it furthest; None without
        ablation runs), ``without`` (the figure in that run), ``explained`` (that run closes at
        least half of the gap on a log scale: ours above the thesis, a removal that lowers it; ours
        below, a run that adds the thesis's own cause, e.g. ``thesis end-point error``) and
        ``text`` (one line for the report).
    """
    rows = []
    for key, label, thesis, thesis_cause in figures:
        ours = base.get(key)
        row = {"key": key, "label": label, "thesis": thesis, "ours": ours, "ratio": None, "differs": False,
               "cause": None, "without": None, "explained": False, "text": ""}
        if ours is None or thesis is None or not np.isfinite(ours) or thesis <= 0:
            row["text"] = "not measured"
            rows.append(row)
            continue
        ratio = abs(ours) / thesis if thesis else math.inf
        row["ratio"] = ratio
        row["differs"] = bool(ratio > factor or ratio < 1.0 / factor)
        effects = {name: m.get(key) for name, m in ablations.items()
                   if m.get(key) is not None and np.isfinite(m.get(key))}
        if effects:
            name = max(effects, key=lambda n: abs(effects[n] - ours))
            row["cause"], row["without"] = name, effects[name]
        if not row["differs"]:
            row["text"] = f"within {factor:g}x of the thesis"
        elif ratio > factor:
            lowest = min(effects, key=effects.get) if effects else None
            if lowest is not None and effects[lowest] < ours:
                row["cause"], row["without"] = lowest, effects[lowest]
                gap = math.log(ratio)
                closed = gap - math.log(max(abs(effects[lowest]), 1e-12) / thesis)
                row["explained"] = bool(closed >= 0.5 * gap)
                row["text"] = (f"{ratio:.1f}x the thesis; {removal_label(lowest)}: {_num(effects[lowest])}"
                               + ("" if row["explained"] else " (the rest of the gap: none of the modelled imperfections)"))
            else:
                row["text"] = f"{ratio:.1f}x the thesis; no removal of a modelled imperfection lowers it"
        else:
            # Below the thesis: removing an imperfection cannot explain it; a run that adds the
            # thesis's own cause can (the one that comes closest to the thesis's figure).
            closest = min(effects, key=lambda n: abs(math.log(max(abs(effects[n]), 1e-12) / thesis))) \
                if effects else None
            gap = -math.log(ratio)
            closed = gap - abs(math.log(max(abs(effects[closest]), 1e-12) / thesis)) if closest else 0.0
            if closest is not None and effects[closest] > ours and closed >= 0.5 * gap:
                row["cause"], row["without"], row["explained"] = closest, effects[closest], True
                own = (f"the thesis's own cause, measured: {thesis_cause}" if closest in ADDED_CAUSES else
                       f"the thesis's own cause, not modelled: {thesis_cause}")
                row["text"] = (f"{1.0 / ratio:.1f}x smaller than the thesis; {removal_label(closest)}: "
                               f"{_num(effects[closest])} (closes {closed / gap * 100:.0f} % of the gap on a log "
                               f"scale); {own}")
            else:
                largest = (f"; the largest effect of a modelled imperfection: {removal_label(row['cause'])} "
                           f"{_num(ours)} -> {_num(row['without'])}") if row["cause"] else ""
                row["text"] = (f"{1.0 / ratio:.1f}x smaller than the thesis: not from an imperfection we model"
                               f"{largest}; the thesis's own cause: {thesis_cause}")
        draws = [v for v in (spread or {}).get(key, []) if v is not None and np.isfinite(v)]
        if row["differs"] and draws:
            values = np.abs([ours] + draws)
            median = float(np.median(values))
            within = 1.0 / factor <= median / thesis <= factor
            text = (f"over this run and {len(draws)} other noise seeds of the same lab {_num(values.min())} to "
                    f"{_num(values.max())}, median {_num(median)}")
            if within and not row["explained"]:
                row["cause"], row["without"], row["explained"] = "noise draw", median, True
                row["text"] = (f"{ratio:.2g}x the thesis in this run; {text}: within {factor:g}x of the thesis "
                               f"(the difference is this run's noise draw; the thesis reports one run)")
            else:
                row["text"] += f" ({text})"
        rows.append(row)
    return rows


def _num(value):
    return "n/a" if value is None else f"{value:.3g}"
