"""The force-loop analysis run (``vfdrake force-loop``, the report's section; thesis 2.45-2.47).

For each controller rate it builds the drawing diagram (the one the task runs, with the force
law to analyse), identifies T_rob from a joint velocity step of the station (eq. 2.45),
linearizes the force loop cut from that diagram (:mod:`vfdrake.analysis.force_loop`), and
optionally measures the full diagram's response to a multisine on the force reference while it
draws, with the same force law.
"""
from __future__ import annotations

import dataclasses as dc
import time
from pathlib import Path

import numpy as np

from ..analysis.force_loop import (SWEEP_AMPLITUDES_N, SWEEP_FREQUENCIES_HZ, compare_responses,
                                   linear_force_loop_analysis, measured_frequency_response, plot_bode)
from ..diagrams.draw import DrawOptions, build_draw_diagram
from ..runio import RunRecorder, progress
from ..scenario import load_scenario, save_scenario
from ..station import build_station, identify_servo_time_constant
from ..systems.linearization import clone_system
from .calibration import calibration_from_station, obtain_calibration
from .task import run_draw

__all__ = ["analyse_force_loop", "measure_force_frequency_response", "report_section", "run_force_loop_job",
           "plot_sweep"]


def _at_rate(scenario, rate_hz):
    return dc.replace(scenario, control=dc.replace(scenario.control, rate_hz=float(rate_hz)))


def measure_force_frequency_response(scenario, calibration, rate_hz, options=None, force_law=None,
                                     frequencies_hz=SWEEP_FREQUENCIES_HZ, amplitudes_N=SWEEP_AMPLITUDES_N,
                                     sim_seconds=120.0, draw_speed=None):
    """Frequency response F_true / F_r of the full nonlinear drawing diagram (a sine sweep).

    Runs :func:`vfdrake.runs.task.run_draw` on the scenario at ``rate_hz`` (pen held, cameras
    rendering, vision, RLS, contact) with the multisine added to the force reference from 0.5 s
    after the first contact, and ``force_law`` (a copy of the analysed diagram's, default the
    drawing's); :func:`vfdrake.analysis.force_loop.measured_frequency_response` fits it. The
    drawing moves at ``draw_speed`` (m/s; None: half the options' ``draw_speed``, 0.01 by
    default): the window is the drawing, and a window twice as long halves the noise's power on
    each line (default scenario: 43 s).

    Returns
    -------
    dict: the fit's keys, ``rate_hz`` and ``draw_metrics`` (the run's metrics).
    """
    options = options or DrawOptions()
    speed = 0.5 * options.draw_speed if draw_speed is None else float(draw_speed)
    options = dc.replace(options, force_sweep=(tuple(frequencies_hz), tuple(amplitudes_N)), draw_speed=speed)
    run = run_draw(_at_rate(scenario, rate_hz), calibration, options=options, force_law=force_law,
                   sim_seconds=sim_seconds)
    result = measured_frequency_response(run.built.loggers, run.context, run.built.station, frequencies_hz)
    result.update(rate_hz=float(rate_hz), draw_metrics=run.metrics)
    return result


def analyse_force_loop(scenario, rates_hz, calibration=None, measure=True, options=None, force_law=None,
                       on_progress=progress):
    """T_rob from a step, the linear analysis of the drawing diagram's force loop at each rate,
    and (``measure``) the full diagram's measured response compared with it.

    Parameters
    ----------
    scenario : vfdrake.scenario.Scenario
    rates_hz : sequence of float
    calibration : dict, optional
        The drawing's vision calibration (default: the station's true cameras; the force loop
        itself does not use the cameras).
    measure : bool
    options : vfdrake.diagrams.draw.DrawOptions, optional
    force_law : pydrake System, optional
        The force law to analyse (a templated system); a copy goes into each rate's diagram.

    Returns
    -------
    dict with ``step`` (:func:`vfdrake.station.identify_servo_time_constant`), ``analyses``
    (list of :func:`~vfdrake.analysis.force_loop.linear_force_loop_analysis` results),
    ``measurements`` and ``comparisons`` (lists, empty without ``measure``).
    """
    options = options or DrawOptions()
    if calibration is None:
        calibration = calibration_from_station(build_station(scenario, cameras=False))
    on_progress("force-loop: identifying T_rob from a joint velocity step (eq. 2.45)")
    step = identify_servo_time_constant(scenario)
    T_rob = step["servo_time_constant_s"]
    on_progress(f"force-loop: T_rob = {T_rob * 1000:.1f} ms, dead time {step['servo_dead_time_s'] * 1000:.1f} ms "
                f"(the controller's model control.T_rob_s = {scenario.control.T_rob_s * 1000:.1f} ms)")
    if abs(scenario.control.T_rob_s - T_rob) > 0.1 * T_rob:
        on_progress(f"force-loop: warning: the controller's T_rob_s ({scenario.control.T_rob_s:.3f} s) is not the "
                    f"identified {T_rob:.3f} s: set control.T_rob_s to it")
    analyses, measurements, comparisons = [], [], []
    for r in rates_hz:
        law = None if force_law is None else clone_system(force_law)
        draw = build_draw_diagram(_at_rate(scenario, r), calibration, options=options, force_law=law)
        a = linear_force_loop_analysis(draw, servo_time_constant=T_rob, servo_dead_time=step["servo_dead_time_s"])
        m = a["margins"]
        on_progress(f"force-loop: {r:g} Hz linear model of {draw.force_law.get_name()}: crossover "
                    f"{m.gain_crossover_hz:.2f} Hz, phase margin {m.phase_margin_deg:.1f} deg, gain margin "
                    f"{m.gain_margin_db:.1f} dB, bandwidth {a['bandwidth_hz']:.2f} Hz")
        analyses.append(a)
        if measure:
            on_progress(f"force-loop: {r:g} Hz: drawing with a multisine on the force reference "
                        "(the full diagram, cameras rendering)")
            meas = measure_force_frequency_response(scenario, calibration, r, options,
                                                    force_law=clone_system(draw.force_law))
            cmp = compare_responses(a, meas, m.gain_crossover_hz)
            on_progress(f"force-loop: {r:g} Hz measured vs linear up to the crossover: "
                        f"{cmp['max_abs_magnitude_diff_db_to_crossover']:.2f} dB, "
                        f"{cmp['max_abs_phase_diff_deg_to_crossover']:.1f} deg ({cmp['lines_compared']} lines)")
            measurements.append(meas)
            comparisons.append(cmp)
    return {"step": step, "analyses": analyses, "measurements": measurements, "comparisons": comparisons}


def plot_sweep(measured, rate_hz, path):
    """The force reference (multisine) and the true contact force while drawing."""
    from matplotlib.figure import Figure
    fig = Figure(figsize=(9, 3.5))
    ax = fig.subplots()
    ax.plot(measured["time_s"], measured["force_reference_N"], label="force reference F_r (multisine)")
    ax.plot(measured["time_s"], measured["force_true_N"], label="true contact force")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("contact force (N)")
    ax.set_title(f"sine sweep while drawing, {rate_hz:g} Hz controller")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def run_force_loop_job(scenario_path=None, out="out/force_loop", *, rates_hz=(15.0, 30.0), measure=True,
                       calibration_path=None):
    """``vfdrake force-loop``: writes ``metrics.json`` (per rate ``rate<R>_phase_margin_deg``,
    ``rate<R>_gain_margin_db``, ``rate<R>_gain_crossover_hz``, ``rate<R>_bandwidth_hz`` and,
    measured, ``rate<R>_max_magnitude_diff_db_to_crossover``, ``rate<R>_max_phase_diff_deg_to_crossover``
    with per-line tables), ``force_loop_bode.png`` and ``force_sweep_<R>Hz.png``. Returns 0."""
    with RunRecorder(out, "force-loop") as rec:
        started = time.perf_counter()
        scenario = load_scenario(scenario_path)
        save_scenario(scenario, rec.path("scenario.yaml"))
        calibration = None
        if measure:
            calibration = obtain_calibration(scenario, rec.out, ideal=calibration_path is None,
                                             calibration_path=calibration_path, scenario_path=scenario_path)
            rec.metrics["calibration_source"] = calibration.get("source", str(calibration_path))
        result = analyse_force_loop(scenario, rates_hz, calibration, measure=measure)
        step = result["step"]
        rec.metrics.update({"servo_time_constant_s": step["servo_time_constant_s"],
                            "servo_dead_time_s": step["servo_dead_time_s"],
                            "controller_T_rob_s": scenario.control.T_rob_s,
                            "servo_step_fit_rms_rad_per_s": step["fit_rms_rad_per_s"]})
        for r, a in zip(rates_hz, result["analyses"]):
            m, key = a["margins"], f"rate{r:g}"
            rec.metrics.update({f"{key}_gain_crossover_hz": m.gain_crossover_hz,
                                f"{key}_phase_margin_deg": m.phase_margin_deg,
                                f"{key}_phase_crossover_hz": m.phase_crossover_hz,
                                f"{key}_gain_margin_db": m.gain_margin_db,
                                f"{key}_bandwidth_hz": a["bandwidth_hz"],
                                f"{key}_sensor_delay_s": a["sensor_delay_s"],
                                f"{key}_force_gain": a["force_gain"]})
        for r, meas, cmp in zip(rates_hz, result["measurements"], result["comparisons"]):
            key = f"rate{r:g}"
            rec.metrics.update({
                f"{key}_max_magnitude_diff_db_to_crossover": cmp["max_abs_magnitude_diff_db_to_crossover"],
                f"{key}_max_phase_diff_deg_to_crossover": cmp["max_abs_phase_diff_deg_to_crossover"],
                f"{key}_lines_to_crossover": cmp["lines_compared"],
                f"{key}_sweep_frequencies_hz": cmp["frequencies_hz"].tolist(),
                f"{key}_measured_magnitude_db": (20 * np.log10(np.abs(cmp["measured"]))).tolist(),
                f"{key}_measured_phase_deg": np.degrees(np.angle(cmp["measured"])).tolist(),
                f"{key}_linear_magnitude_db": (20 * np.log10(np.abs(cmp["linear"]))).tolist(),
                f"{key}_linear_phase_deg": np.degrees(np.angle(cmp["linear"])).tolist(),
                f"{key}_sweep_fit_residual_rms_N": meas["fit_residual_rms_N"],
                f"{key}_sweep_window_s": list(meas["window_s"]),
                f"{key}_sweep_force_max_N": meas["draw_metrics"].get("force_max_N"),
                f"{key}_sweep_contact_lost_s": meas["draw_metrics"].get("contact_lost_s"),
            })
            plot_sweep(meas, r, rec.path(f"force_sweep_{r:g}Hz.png"))
        plot_bode(result["analyses"], result["measurements"], rec.path("force_loop_bode.png"))
        rec.metrics["wall_seconds"] = time.perf_counter() - started
    return 0


def report_section(out_dir, quick):
    """Section of ``vfdrake report``: margins at 15 and 30 Hz, T_rob, and (unless quick) the
    measured response overlaid on the linear model."""
    out_dir = Path(out_dir)
    scenario = load_scenario()
    result = analyse_force_loop(scenario, (15.0, 30.0), measure=not quick)
    step, analyses = result["step"], result["analyses"]
    plot_bode(analyses, result["measurements"], out_dir / "force_loop_bode.png")
    rows = [("T_rob from a velocity step (2.45)", "about 0.1 s", f"{step['servo_time_constant_s']:.3f} s",
             "first-order fit of the plant's joint velocity")]
    lines = ["| rate | gain crossover | phase margin | gain margin | closed-loop bandwidth |",
             "|---|---|---|---|---|"]
    for a in analyses:
        m = a["margins"]
        lines.append(f"| {a['rate_hz']:g} Hz | {m.gain_crossover_hz:.2f} Hz | {m.phase_margin_deg:.1f} deg | "
                     f"{m.gain_margin_db:.1f} dB | {a['bandwidth_hz']:.2f} Hz |")
    for cmp, a in zip(result["comparisons"], analyses):
        lines.append(f"\nMeasured at {a['rate_hz']:g} Hz: within {cmp['max_abs_magnitude_diff_db_to_crossover']:.2f} dB "
                     f"and {cmp['max_abs_phase_diff_deg_to_crossover']:.1f} deg of the linear model up to the "
                     f"crossover ({cmp['lines_compared']} lines).")
    markdown = ("The force loop (eqs. 2.45-2.47) cut from the drawing diagram (its force law and F/T pipeline, the "
                "station along the pen axis as a sampled model) and linearized by Drake's "
                "FirstOrderTaylorApproximation; the points are the full nonlinear diagram's response to a multisine "
                "on the force reference while drawing.\n\n" + "\n".join(lines) + "\n\n![Bode plot](force_loop_bode.png)\n")
    return {"title": "Force-loop dynamics", "markdown": markdown, "thesis_rows": rows}
