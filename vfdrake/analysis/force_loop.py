"""Frequency analysis of the force loop (thesis 2.4, eqs. 2.45-2.47; Fig. 2.4).

Two views of the same loop, at the controller rates 15 and 30 Hz:

* **Linear model from the diagram.** The real, templated force blocks of the drawing diagram
  (:class:`~vfdrake.systems.drawing.ForceLoop_`, :class:`~vfdrake.systems.drawing.ForcePipeline_`)
  wired in a DiagramBuilder with :class:`~vfdrake.systems.force_loop_model.NormalAxisStationModel_`
  (the station along the pen axis: the joint servo with the time constant T_rob identified from
  a step response (eq. 2.45, :func:`vfdrake.station.identify_servo_time_constant`), the pen's
  stiffness, the F/T sensor's sampling delay), all at one discrete rate. The diagram is
  converted to AutoDiffXd and its one-sample update differentiated
  (:func:`linearize_sampled_diagram`): Drake's ``Linearize`` asks for a single discrete state
  group, and a diagram has one group per stateful block, so the same first-order Taylor
  expansion is taken through ``EvalUniquePeriodicDiscreteUpdate`` (it is checked against
  ``Linearize`` on a single-group system in the tests). Bode plot, gain and phase margins
  (open loop broken at the force measurement) and closed-loop bandwidth follow.
* **Measured response of the full nonlinear diagram.** The drawing diagram (cameras, vision,
  plane RLS, multibody contact) draws the default scenario's lines while a multisine is added
  to the force reference (:class:`~vfdrake.systems.force_loop_model.ForceReferenceSweep`); the
  true contact force (ground truth, evaluation only) and the reference are fitted at each
  excited frequency (:func:`vfdrake.control.force_loop_dynamics.estimate_frequency_response`).
"""
from __future__ import annotations

import dataclasses as dc
import math
from pathlib import Path

import numpy as np

from ..control.force_loop_dynamics import (closed_loop_bandwidth, estimate_frequency_response, frequency_response,
                                           stability_margins)
from ..runio import progress

__all__ = ["SWEEP_FREQUENCIES_HZ", "sensor_delay_s", "build_linear_force_loop", "operating_context", "linearize_sampled_diagram",
           "linear_force_loop_analysis", "measure_force_frequency_response", "compare_responses",
           "analyse_force_loop",
           "plot_bode", "report_section"]

#: Excited lines of the measured response (multiples of 0.1 Hz: the multisine repeats every 10 s).
SWEEP_FREQUENCIES_HZ = (0.1, 0.2, 0.3, 0.5, 0.7, 1.0, 1.5, 2.0, 3.0)
#: Amplitude per line, N (larger above the loop's bandwidth, where the response is small).
SWEEP_AMPLITUDES_N = (0.1, 0.1, 0.1, 0.1, 0.12, 0.15, 0.2, 0.25, 0.3)


def sensor_delay_s(scenario, period):
    """Mean age (s) of the F/T reading at a controller sample.

    The sensor updates every ``sample_period_s`` (its 8 kHz samples averaged), not synchronized
    with the controller: the latest reading is on average half a sensor period old, plus the
    lag ``1 / (2 pi f_c)`` of the JR3's internal low-pass. Capped at one controller period.
    """
    fs = scenario.force_sensor
    n_sub = max(1, int(round(fs.sample_period_s * fs.raw_rate_hz)))
    delay = 0.5 * n_sub / fs.raw_rate_hz + 1.0 / (2.0 * math.pi * fs.lowpass_cutoff_hz)
    return min(delay, period)


def build_linear_force_loop(scenario, rate_hz, options=None, servo_time_constant=None, loop="closed"):
    """The force loop as a one-rate Drake diagram of templated systems.

    Parameters
    ----------
    scenario : vfdrake.scenario.Scenario
    rate_hz : float
        Controller rate (15 or 30 Hz in the thesis).
    options : vfdrake.diagrams.draw.DrawOptions, optional
        The drawing's force gain, reference and filter (defaults: the drawing's defaults).
    servo_time_constant : float, optional
        T_rob (s); default the scenario's servo time constant.
    loop : {"closed", "open"}
        "closed": input ``force_reference`` (N) -> output ``truth_contact_force`` (N).
        "open": the loop broken at the force measurement: input ``measured_force_in`` (N, fed
        to the F/T pipeline) -> output ``measured_force_out`` (N, what the sensor would read);
        the loop transfer function is L = -(out / in).

    Returns
    -------
    diagram : pydrake Diagram (float), with ``force_loop``, ``ft_pipeline``,
    ``station_normal_axis`` subsystems.
    """
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.primitives import ConstantVectorSource, MatrixGain

    from ..diagrams.draw import DrawOptions
    from ..systems.drawing import ForceLoop, ForcePipeline
    from ..systems.force_loop_model import NormalAxisStationModel

    if loop not in ("closed", "open"):
        raise ValueError(f"loop must be 'closed' or 'open', got {loop!r}")
    if not rate_hz > 0:
        raise ValueError(f"rate_hz must be > 0, got {rate_hz}")
    options = options or DrawOptions()
    h = 1.0 / float(rate_hz)
    robot = scenario.robot
    T_v = robot.servo_velocity_time_constant_s if servo_time_constant is None else float(servo_time_constant)
    axis_S = np.array([1.0, 0.0, 0.0])          # the pen axis in the sensor frame (draw diagram)
    builder = DiagramBuilder()
    force_loop = builder.AddSystem(ForceLoop(force_gain=options.force_gain, approach_speed=options.approach_speed,
                                             feed_forward=options.feed_forward))
    force_loop.set_name("force_loop")
    pipeline = builder.AddSystem(ForcePipeline(h, pen_axis_S=axis_S, cutoff_hz=options.force_filter_hz))
    pipeline.set_name("ft_pipeline")
    model = builder.AddSystem(NormalAxisStationModel(
        h, T_v, robot.servo_position_gain, scenario.pen.tip_stiffness_N_per_m, options.force_reference_N,
        sensor_delay=sensor_delay_s(scenario, h), pen_axis_S=axis_S))
    model.set_name("station_normal_axis")
    vision = builder.AddSystem(ConstantVectorSource(np.zeros(6)))
    vision.set_name("vision_screw (held still)")
    mode = builder.AddSystem(ConstantVectorSource([2.0]))
    mode.set_name("force_mode (2: force control)")
    C = builder.Connect
    C(vision.get_output_port(), force_loop.GetInputPort("vision_screw"))
    C(mode.get_output_port(), force_loop.GetInputPort("force_mode"))
    C(pipeline.GetOutputPort("contact_force"), force_loop.GetInputPort("contact_force"))
    C(force_loop.GetOutputPort("velocity_screw"), model.GetInputPort("velocity_screw"))
    if loop == "closed":
        C(model.GetOutputPort("ft_wrench"), pipeline.GetInputPort("ft_wrench"))
        builder.ExportInput(force_loop.GetInputPort("force_reference"), "force_reference")
        builder.ExportOutput(model.GetOutputPort("truth_contact_force"), "truth_contact_force")
    else:
        reference = builder.AddSystem(ConstantVectorSource([options.force_reference_N]))
        C(reference.get_output_port(), force_loop.GetInputPort("force_reference"))
        to_wrench = builder.AddSystem(MatrixGain(np.concatenate([-axis_S, np.zeros(3)]).reshape(6, 1)))
        to_wrench.set_name("force_to_wrench")
        C(to_wrench.get_output_port(), pipeline.GetInputPort("ft_wrench"))
        builder.ExportInput(to_wrench.get_input_port(), "measured_force_in")
        from_wrench = builder.AddSystem(MatrixGain(np.concatenate([-axis_S, np.zeros(3)]).reshape(1, 6)))
        from_wrench.set_name("wrench_to_force")
        C(model.GetOutputPort("ft_wrench"), from_wrench.get_input_port())
        builder.ExportOutput(from_wrench.get_output_port(), "measured_force_out")
    diagram = builder.Build()
    diagram.set_name(f"linear_force_loop_{loop}_{rate_hz:g}Hz")
    return diagram


def linearize_sampled_diagram(diagram, context, input_port_index=0, output_port_index=0):
    """First-order Taylor expansion of a one-rate discrete diagram: x+ = A x + B u, y = C x + D u.

    Unlike ``pydrake.systems.primitives.Linearize`` this accepts several discrete state groups
    (one per stateful block), as long as all update at one period with one offset: the diagram
    is scalar-converted to AutoDiffXd and the derivatives of ``EvalUniquePeriodicDiscreteUpdate``
    and of the output with respect to [state, input] are read off.

    Parameters
    ----------
    diagram : pydrake System (float) whose blocks support AutoDiffXd (templated systems).
    context : its Context at the operating point (state and the fixed input value).
    input_port_index, output_port_index : int

    Returns
    -------
    A, B, C, D : numpy.ndarray, shapes (n, n), (n, m), (p, n), (p, m)
    period : float, s
    """
    from pydrake.autodiffutils import ExtractGradient, InitializeAutoDiff

    attribute = diagram.GetUniquePeriodicDiscreteUpdateAttribute()
    if attribute is None:
        raise ValueError(f"{diagram.get_name()}: no unique periodic discrete update (several rates?); "
                         "the force loop must run at one controller rate")
    if context.num_continuous_states() > 0:
        raise ValueError(f"{diagram.get_name()}: continuous states present; use Drake's Linearize")
    groups = [context.get_discrete_state(i).CopyToVector() for i in range(context.num_discrete_state_groups())]
    x0 = np.concatenate(groups) if groups else np.zeros(0)
    in_port = diagram.get_input_port(input_port_index)
    u0 = in_port.Eval(context)
    n, m = len(x0), len(u0)
    ad = diagram.ToAutoDiffXd()
    ad_context = ad.CreateDefaultContext()
    ad_context.SetTimeStateAndParametersFrom(context)
    z = InitializeAutoDiff(np.concatenate([x0, u0]))[:, 0]
    offset = 0
    for i, g in enumerate(groups):
        ad_context.SetDiscreteState(i, z[offset:offset + len(g)])
        offset += len(g)
    ad.get_input_port(input_port_index).FixValue(ad_context, z[n:])
    for i in range(diagram.num_input_ports()):
        if i != input_port_index and diagram.get_input_port(i).HasValue(context):
            ad.get_input_port(i).FixValue(ad_context, diagram.get_input_port(i).Eval(context))
    update = ad.EvalUniquePeriodicDiscreteUpdate(ad_context)
    x1 = np.concatenate([update.get_vector(i).CopyToVector() for i in range(update.num_groups())]) \
        if n else np.zeros(0, dtype=object)
    y = ad.get_output_port(output_port_index).Eval(ad_context)

    def gradient(values, rows):
        G = ExtractGradient(values) if len(values) else np.zeros((0, n + m))
        return G.reshape(rows, -1) if G.size else np.zeros((rows, n + m))

    Gx, Gy = gradient(x1, n), gradient(y, len(y))
    if Gx.shape[1] < n + m:                     # constant entries carry no derivatives
        Gx = np.pad(Gx, ((0, 0), (0, n + m - Gx.shape[1])))
    if Gy.shape[1] < n + m:
        Gy = np.pad(Gy, ((0, 0), (0, n + m - Gy.shape[1])))
    return Gx[:, :n], Gx[:, n:], Gy[:, :n], Gy[:, n:], float(attribute.period_sec())


def operating_context(diagram, force_reference):
    """Context of a :func:`build_linear_force_loop` diagram at its equilibrium: pressing at
    F_r with the F/T pipeline's filter settled on F_r (the station model starts there)."""
    context = diagram.CreateDefaultContext()
    pipeline = diagram.GetSubsystemByName("ft_pipeline")
    pipeline.GetMyMutableContextFromRoot(context).SetDiscreteState([float(force_reference)] * 2)
    diagram.get_input_port(0).FixValue(context, [float(force_reference)])
    return context


def linear_force_loop_analysis(scenario, rate_hz, options=None, servo_time_constant=None, frequencies_hz=None):
    """Linearize the force loop at ``rate_hz``: Bode data, margins, bandwidth.

    Returns
    -------
    dict with ``rate_hz``, ``period_s``, ``frequencies_hz`` (F,), ``closed_loop`` (F, complex:
    F / F_r), ``loop`` (F, complex: L), ``margins`` (:class:`Margins`), ``bandwidth_hz``,
    ``closed_loop_poles`` (|z| of each), ``matrices`` (A, B, C, D of the closed loop),
    ``sensor_delay_s``, ``servo_time_constant_s``, ``stiffness_N_per_m``.
    """
    from ..diagrams.draw import DrawOptions

    options = options or DrawOptions()
    h = 1.0 / float(rate_hz)
    nyquist = 0.5 / h
    f = np.geomspace(0.01, 0.999 * nyquist, 600) if frequencies_hz is None else np.asarray(frequencies_hz, float)
    closed = build_linear_force_loop(scenario, rate_hz, options, servo_time_constant, loop="closed")
    A, B, C, D, period = linearize_sampled_diagram(closed, operating_context(closed, options.force_reference_N))
    opened = build_linear_force_loop(scenario, rate_hz, options, servo_time_constant, loop="open")
    Ao, Bo, Co, Do, _ = linearize_sampled_diagram(opened, operating_context(opened, options.force_reference_N))
    T = frequency_response(A, B, C, D, period, f)
    L = -frequency_response(Ao, Bo, Co, Do, period, f)
    poles = np.linalg.eigvals(A)
    T_v = scenario.robot.servo_velocity_time_constant_s if servo_time_constant is None else servo_time_constant
    return {"rate_hz": float(rate_hz), "period_s": period, "frequencies_hz": f, "closed_loop": T, "loop": L,
            "margins": stability_margins(L, f), "bandwidth_hz": closed_loop_bandwidth(T, f),
            "closed_loop_pole_magnitudes": np.sort(np.abs(poles)), "matrices": (A, B, C, D),
            "sensor_delay_s": sensor_delay_s(scenario, h), "servo_time_constant_s": float(T_v),
            "stiffness_N_per_m": float(scenario.pen.tip_stiffness_N_per_m)}


def measure_force_frequency_response(scenario, calibration, rate_hz, options=None,
                                     frequencies_hz=SWEEP_FREQUENCIES_HZ, amplitudes_N=SWEEP_AMPLITUDES_N,
                                     sim_seconds=60.0):
    """Frequency response F_true / F_r of the full nonlinear drawing diagram (a sine sweep).

    Runs :func:`vfdrake.diagrams.draw.run_draw` on the scenario (pen held, cameras rendering,
    vision, RLS, contact) with the multisine added to the force reference from 0.5 s after the
    first contact; the response is fitted on the samples after the 1 s fade-in up to the end
    of the drawing phase, on the TRUE contact force along the board normal (ground truth,
    evaluation only) at the controller's sample times.

    Returns
    -------
    dict with ``frequencies_hz``, ``response`` (complex), ``fit_residual_rms_N``,
    ``window_s`` (start, end), ``draw_metrics`` (the run's metrics).
    """
    from ..diagrams.draw import DrawOptions, run_draw
    from ..systems.drawing import DRAW_PHASES

    options = dc.replace(options or DrawOptions(), force_sweep=(tuple(frequencies_hz), tuple(amplitudes_N)))
    scenario = dc.replace(scenario, control=dc.replace(scenario.control, rate_hz=float(rate_hz)))
    metrics, draw, context = run_draw(scenario, calibration, options, sim_seconds=sim_seconds)
    log_ref = draw.loggers["force_reference"].FindLog(context)
    t, F_r = log_ref.sample_times(), log_ref.data()[0]
    start = draw.loggers["sweep_start"].FindLog(context).data()[0]
    start = float(start[np.isfinite(start)][0]) if np.isfinite(start).any() else math.nan
    phase_log = draw.loggers["phase"].FindLog(context)
    in_draw = phase_log.data()[0] == DRAW_PHASES.index("draw")
    t_phase = phase_log.sample_times()
    if not np.isfinite(start) or not in_draw.any():
        raise RuntimeError(f"the drawing never reached force control (phase {metrics.get('draw_phase')}); "
                           "no frequency response measured")
    end = float(t_phase[in_draw][-1])
    t0 = start + 1.0
    n = draw.station.X_WBoard[:3, 2]
    log_F = draw.loggers["truth_force_W"].FindLog(context)
    F_true = np.interp(t, log_F.sample_times(), log_F.data().T @ n)
    window = (t >= t0) & (t <= end)
    if window.sum() < 4 * len(frequencies_hz) + 10 or end - t0 < 1.0 / min(frequencies_hz):
        raise RuntimeError(f"drawing window {t0:.1f}-{end:.1f} s too short for {min(frequencies_hz)} Hz")
    response, residual = estimate_frequency_response(t[window], F_r[window], F_true[window], frequencies_hz)
    return {"frequencies_hz": np.asarray(frequencies_hz, float), "response": response,
            "fit_residual_rms_N": residual, "window_s": (t0, end), "draw_metrics": metrics,
            "time_s": t[window], "force_reference_N": F_r[window], "force_true_N": F_true[window]}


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
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 2, figsize=(11, 6.5), sharex="col")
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
    plt.close(fig)


def analyse_force_loop(scenario, rates_hz, calibration=None, on_progress=progress):
    """T_rob from a step, the linear analysis at each rate, and with ``calibration`` the
    measured response of the full drawing diagram at each rate compared with it.

    Returns
    -------
    dict with ``step`` (:func:`vfdrake.station.identify_servo_time_constant`), ``analyses``
    (list of :func:`linear_force_loop_analysis` results), ``measurements`` and ``comparisons``
    (lists, empty without ``calibration``; each measurement has ``rate_hz``).
    """
    from ..station import identify_servo_time_constant

    on_progress("force-loop: identifying T_rob from a joint velocity step (eq. 2.45)")
    step = identify_servo_time_constant(scenario)
    T_rob = step["servo_time_constant_s"]
    on_progress(f"force-loop: T_rob = {T_rob * 1000:.1f} ms")
    analyses, measurements, comparisons = [], [], []
    for r in rates_hz:
        a = linear_force_loop_analysis(scenario, r, servo_time_constant=T_rob)
        m = a["margins"]
        on_progress(f"force-loop: {r:g} Hz linear model: crossover {m.gain_crossover_hz:.2f} Hz, phase margin "
                    f"{m.phase_margin_deg:.1f} deg, gain margin {m.gain_margin_db:.1f} dB, bandwidth "
                    f"{a['bandwidth_hz']:.2f} Hz")
        analyses.append(a)
    if calibration is not None:
        for r, a in zip(rates_hz, analyses):
            on_progress(f"force-loop: {r:g} Hz: drawing with a multisine on the force reference "
                        "(the full diagram, cameras rendering)")
            meas = measure_force_frequency_response(scenario, calibration, r)
            meas["rate_hz"] = r
            cmp = compare_responses(a, meas, a["margins"].gain_crossover_hz)
            on_progress(f"force-loop: {r:g} Hz measured vs linear up to the crossover: "
                        f"{cmp['max_abs_magnitude_diff_db_to_crossover']:.2f} dB, "
                        f"{cmp['max_abs_phase_diff_deg_to_crossover']:.1f} deg ({cmp['lines_compared']} lines)")
            measurements.append(meas)
            comparisons.append(cmp)
    return {"step": step, "analyses": analyses, "measurements": measurements, "comparisons": comparisons}


def report_section(out_dir, quick):
    """Section of ``vfdrake report``: margins at 15 and 30 Hz, T_rob, and (unless quick) the
    measured response overlaid on the linear model."""
    from ..diagrams.common import calibration_from_station
    from ..scenario import load_scenario
    from ..station import build_station

    out_dir = Path(out_dir)
    scenario = load_scenario()
    calibration = None if quick else calibration_from_station(build_station(scenario, cameras=False))
    result = analyse_force_loop(scenario, (15.0, 30.0), calibration)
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
    markdown = ("The force loop (eqs. 2.45-2.47) linearized from a one-rate diagram of the drawing's templated "
                "force blocks and a sampled model of the station along the pen axis; the points are the full "
                "nonlinear diagram's response to a multisine on the force reference while drawing.\n\n"
                + "\n".join(lines) + "\n\n![Bode plot](force_loop_bode.png)\n")
    return {"title": "Force-loop dynamics", "markdown": markdown, "thesis_rows": rows}
