"""Frequency analysis of the force loop (thesis 2.4, eqs. 2.45-2.47; Fig. 2.4).

Two views of the same loop, at the controller rates 15 and 30 Hz:

* **Linear model from the diagram.** The force loop cut from the task or drawing diagram being
  analysed (:func:`vfdrake.diagrams.force_loop.build_force_loop_cut`: a copy of that diagram's
  own force law and F/T pipeline, the station along the pressing direction as a sampled model
  with the T_rob identified from a step, eq. 2.45), linearized by Drake's
  ``FirstOrderTaylorApproximation`` (:func:`vfdrake.systems.linearization.linearize_discrete`).
  Bode plot, gain and phase margins (open loop broken at the force measurement) and closed-loop
  bandwidth follow. A swapped-in force law is the one analysed.
* **Measured response of the full nonlinear diagram.** The drawing diagram (cameras, vision,
  plane RLS, multibody contact) draws the default scenario's lines while a multisine is added
  to the force reference (:class:`~vfdrake.systems.force_loop_model.ForceReferenceSweep`); the
  true contact force (ground truth, evaluation only) and the reference are fitted at each
  excited frequency (:func:`measured_frequency_response`, on the logs of a finished run;
  :mod:`vfdrake.runs.force_loop` runs it).
"""
from __future__ import annotations

import math

import numpy as np

from ..control.force_loop_dynamics import (closed_loop_bandwidth, estimate_frequency_response, frequency_response,
                                           stability_margins)
from ..diagrams.draw import controller_pen_stiffness
from ..diagrams.force_loop import build_force_loop_cut, operating_context, sensor_delay_s
from ..systems.draw_supervisor import DRAW_PHASES
from ..systems.linearization import linearize_discrete

__all__ = ["SWEEP_FREQUENCIES_HZ", "SWEEP_AMPLITUDES_N", "sensor_delay_s", "linear_force_loop_analysis",
           "linearized_force_loop", "measured_frequency_response", "compare_responses", "plot_bode"]

#: Excited lines of the measured response (multiples of 0.1 Hz: the multisine repeats every 10 s).
SWEEP_FREQUENCIES_HZ = (0.1, 0.2, 0.3, 0.5, 0.7, 1.0, 1.5, 2.0, 3.0)
#: Amplitude per line, N (larger above the loop's bandwidth, where the response is small). At the
#: thesis's F/T noise (0.4 N at each read) the loop's own noise-driven force, ~0.08 N RMS in
#: 0.2-0.5 Hz, put the 0.3 Hz line 7.5 dB off at 0.1 N; 0.2 N below the crossover and a longer
#: window (:func:`vfdrake.runs.force_loop.measure_force_frequency_response` draws at half speed)
#: bring every line to within 1.3 dB.
SWEEP_AMPLITUDES_N = (0.2, 0.2, 0.2, 0.2, 0.15, 0.15, 0.2, 0.25, 0.3)


def linearized_force_loop(source, loop="closed", servo_time_constant=None, servo_dead_time=None):
    """(A, B, C, D, period) of the force loop of ``source`` (a TaskDiagram or DrawDiagram), by
    Drake's ``FirstOrderTaylorApproximation`` of its cut (:func:`build_force_loop_cut`) at the
    operating point F = F_r."""
    cut = build_force_loop_cut(source, loop, servo_time_constant, servo_dead_time=servo_dead_time)
    linear = linearize_discrete(cut, operating_context(cut, source.draw_options.force_reference_N))
    return linear.A(), linear.B(), linear.C(), linear.D(), float(linear.time_period())


def linear_force_loop_analysis(source, servo_time_constant=None, frequencies_hz=None, servo_dead_time=None):
    """Linearize the force loop of ``source`` at its controller rate: Bode data, margins, bandwidth.

    Parameters
    ----------
    source : vfdrake.diagrams.task.TaskDiagram or vfdrake.diagrams.draw.DrawDiagram
    servo_time_constant, servo_dead_time : float, optional
        T_rob and the robot's dead time, s (default the controller's model: ``control.T_rob_s``,
        ``control.servo_dead_time_s``).
    frequencies_hz : array_like, optional

    Returns
    -------
    dict with ``rate_hz``, ``period_s``, ``frequencies_hz`` (F,), ``closed_loop`` (F, complex:
    F / F_r), ``loop`` (F, complex: L), ``margins`` (:class:`Margins`), ``bandwidth_hz``,
    ``closed_loop_pole_magnitudes``, ``matrices`` (A, B, C, D of the closed loop),
    ``sensor_delay_s``, ``servo_time_constant_s``, ``stiffness_N_per_m``, ``force_gain``
    (the analysed law's ``gain`` attribute, when it has one).
    """
    scenario = source.station.scenario
    h = float(source.period)
    nyquist = 0.5 / h
    f = np.geomspace(0.01, 0.999 * nyquist, 600) if frequencies_hz is None else np.asarray(frequencies_hz, float)
    A, B, C, D, period = linearized_force_loop(source, "closed", servo_time_constant, servo_dead_time)
    Ao, Bo, Co, Do, _ = linearized_force_loop(source, "open", servo_time_constant, servo_dead_time)
    T = frequency_response(A, B, C, D, period, f)
    L = -frequency_response(Ao, Bo, Co, Do, period, f)
    poles = np.linalg.eigvals(A)
    T_v = scenario.control.T_rob_s if servo_time_constant is None else servo_time_constant
    return {"rate_hz": 1.0 / period, "period_s": period, "frequencies_hz": f, "closed_loop": T, "loop": L,
            "margins": stability_margins(L, f), "bandwidth_hz": closed_loop_bandwidth(T, f),
            "closed_loop_pole_magnitudes": np.sort(np.abs(poles)), "matrices": (A, B, C, D),
            "sensor_delay_s": sensor_delay_s(scenario, h), "servo_time_constant_s": float(T_v),
            "servo_dead_time_s": float(scenario.control.servo_dead_time_s if servo_dead_time is None
                                       else servo_dead_time),
            "stiffness_N_per_m": float(controller_pen_stiffness(scenario, source.draw_options)),
            "force_gain": getattr(source.force_law, "gain", None)}


def measured_frequency_response(loggers, context, station, frequencies_hz=SWEEP_FREQUENCIES_HZ):
    """Frequency response F_true / F_r of a finished drawing run with a multisine on the force
    reference (``DrawOptions(force_sweep=...)``).

    The response is fitted on the samples after the sweep's 1 s fade-in up to the end of the
    drawing phase, on the TRUE contact force along the board normal (ground truth, evaluation
    only) at the controller's sample times.

    Returns
    -------
    dict with ``frequencies_hz``, ``response`` (complex), ``fit_residual_rms_N``,
    ``window_s`` (start, end), ``time_s``, ``force_reference_N``, ``force_true_N``.

    Raises
    ------
    RuntimeError
        The drawing never reached force control, or drew too briefly for the lowest line.
    """
    log_ref = loggers["force_reference"].FindLog(context)
    t, F_r = log_ref.sample_times(), log_ref.data()[0]
    start = loggers["sweep_start"].FindLog(context).data()[0]
    start = float(start[np.isfinite(start)][0]) if np.isfinite(start).any() else math.nan
    phase_log = loggers["phase"].FindLog(context)
    in_draw = phase_log.data()[0] == DRAW_PHASES.index("draw")
    t_phase = phase_log.sample_times()
    if not np.isfinite(start) or not in_draw.any():
        raise RuntimeError("the drawing never reached force control; no frequency response measured")
    end = float(t_phase[in_draw][-1])
    t0 = start + 1.0
    n = station.X_WBoard[:3, 2]
    log_F = loggers["truth_force_W"].FindLog(context)
    F_true = np.interp(t, log_F.sample_times(), log_F.data().T @ n)
    window = (t >= t0) & (t <= end)
    if window.sum() < 4 * len(frequencies_hz) + 10 or end - t0 < 1.0 / min(frequencies_hz):
        raise RuntimeError(f"drawing window {t0:.1f}-{end:.1f} s too short for {min(frequencies_hz)} Hz")
    response, residual = estimate_frequency_response(t[window], F_r[window], F_true[window], frequencies_hz)
    return {"frequencies_hz": np.asarray(frequencies_hz, float), "response": response,
            "fit_residual_rms_N": residual, "window_s": (t0, end), "time_s": t[window],
            "force_reference_N": F_r[window], "force_true_N": F_true[window]}


def compare_responses(linear, measured, up_to_hz):
    """Magnitude (dB) and phase (deg) differences measured - linear at the measured lines.

    Returns dict with per-line arrays and the maxima over lines at or below ``up_to_hz``.
    """
    f = np.asarray(measured["frequencies_hz"], float)
    A, B, C, D = linear["matrices"]
    T_lin = frequency_response(A, B, C, D, linear["period_s"], f)
    T_meas = np.asarray(measured["response"])
    d_mag = 20 * np.log10(np.abs(T_meas)) - 20 * np.log10(np.abs(T_lin))
    d_phase = np.degrees(np.angle(T_meas / T_lin))
    below = f <= up_to_hz * (1 + 1e-9)
    return {"frequencies_hz": f, "linear": T_lin, "measured": T_meas, "magnitude_diff_db": d_mag,
            "phase_diff_deg": d_phase,
            "max_abs_magnitude_diff_db_to_crossover": float(np.max(np.abs(d_mag[below]))) if below.any() else math.nan,
            "max_abs_phase_diff_deg_to_crossover": float(np.max(np.abs(d_phase[below]))) if below.any() else math.nan,
            "lines_compared": int(below.sum())}


def plot_bode(analyses, measurements, path):
    """Bode plot (closed loop F / F_r and loop L) of the linear models, measured points overlaid."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(11, 6.5))
    axes = fig.subplots(2, 2, sharex="col")
    colors = {15.0: "tab:blue", 30.0: "tab:orange"}
    for lin in analyses:
        c = colors.get(lin["rate_hz"], None)
        f = lin["frequencies_hz"]
        label = f"linear {lin['rate_hz']:g} Hz"
        axes[0, 0].semilogx(f, 20 * np.log10(np.abs(lin["closed_loop"])), color=c, label=label)
        axes[1, 0].semilogx(f, np.degrees(np.unwrap(np.angle(lin["closed_loop"]))), color=c)
        m = lin["margins"]
        axes[0, 1].semilogx(f, 20 * np.log10(np.abs(lin["loop"])), color=c,
                            label=f"L {lin['rate_hz']:g} Hz: PM {m.phase_margin_deg:.0f} deg, GM {m.gain_margin_db:.1f} dB")
        axes[1, 1].semilogx(f, np.degrees(np.unwrap(np.angle(lin["loop"]))), color=c)
        if math.isfinite(m.gain_crossover_hz):
            for ax in axes[:, 0]:
                ax.axvline(m.gain_crossover_hz, color=c, ls=":", lw=0.8)
    for meas in measurements:
        c = colors.get(meas["rate_hz"], None)
        f, T = meas["frequencies_hz"], meas["response"]
        axes[0, 0].semilogx(f, 20 * np.log10(np.abs(T)), "o", color=c, label=f"measured {meas['rate_hz']:g} Hz "
                            "(full diagram, sine sweep while drawing)")
        phase = np.degrees(np.angle(T))
        for lin in analyses:                     # the branch of the linear model's unwrapped phase
            if lin["rate_hz"] == meas["rate_hz"]:
                ref = np.interp(f, lin["frequencies_hz"], np.degrees(np.unwrap(np.angle(lin["closed_loop"]))))
                phase = phase + 360.0 * np.round((ref - phase) / 360.0)
        axes[1, 0].semilogx(f, phase, "o", color=c)
    axes[0, 1].axhline(0, color="k", lw=0.6)
    axes[1, 1].axhline(-180, color="k", lw=0.6)
    axes[0, 0].set_ylabel("|F / F_r| (dB)")
    axes[1, 0].set_ylabel("phase (deg)")
    axes[0, 1].set_ylabel("|L| (dB)")
    axes[1, 1].set_ylabel("phase L (deg)")
    for ax in axes[1]:
        ax.set_xlabel("frequency (Hz)")
    axes[0, 0].set_title("closed loop: true contact force / force reference")
    axes[0, 1].set_title("loop transfer function (broken at the force measurement)")
    axes[0, 0].legend(fontsize=7)
    axes[0, 1].legend(fontsize=7)
    for ax in axes.ravel():
        ax.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
