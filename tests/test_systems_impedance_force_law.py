"""systems/impedance_force_law.py: the impedance block in the force-law slot: ports, state update,
AutoDiff conversion, selection from the scenario, and (slow) the drawing holding 2 N with it."""
import dataclasses as dc

import numpy as np
import pytest

from vfdrake.control.impedance import ImpedanceParameters, impedance_update
from vfdrake.systems import FORCE_LAW_INPUTS, FORCE_LAW_OUTPUTS, ImpedanceForceLaw

PERIOD = 1 / 15


def fixed_context(law, mode, F, vision=(0.01, 0.0, 0.001, 0, 0, 0), F_r=2.0, state=(0.0, 0.0)):
    context = law.CreateDefaultContext()
    law.GetInputPort("vision_screw").FixValue(context, np.array(vision, float))
    law.GetInputPort("contact_force").FixValue(context, [F])
    law.GetInputPort("force_mode").FixValue(context, [mode])
    law.GetInputPort("force_reference").FixValue(context, [F_r])
    context.SetDiscreteState(np.array(state, float))
    return context


def test_ports_and_parameters():
    law = ImpedanceForceLaw(PERIOD, stiffness=80.0, damping=300.0)
    assert [(p, law.GetInputPort(p).size()) for p, _ in FORCE_LAW_INPUTS] == list(FORCE_LAW_INPUTS)
    assert [(p, law.GetOutputPort(p).size()) for p, _ in FORCE_LAW_OUTPUTS] == list(FORCE_LAW_OUTPUTS)
    assert law.gain == pytest.approx(1 / 300.0), "the force-error gain 1/D"
    with pytest.raises(ValueError, match="damping"):
        ImpedanceForceLaw(PERIOD, damping=0.0)


def test_output_and_update_are_the_core_law():
    law = ImpedanceForceLaw(PERIOD, stiffness=100.0, damping=250.0, pen_stiffness=400.0)
    context = fixed_context(law, 2, 1.5, state=(0.003, 0.0))
    expected_velocity, expected_state = impedance_update([0.003, 0.0], 1.5, 2.0, 2, PERIOD,
                                                         ImpedanceParameters(100.0, 250.0, 0.0, 400.0))
    screw = law.GetOutputPort("velocity_screw").Eval(context)
    assert screw[2] == pytest.approx(0.001 - expected_velocity), "vision z (feed-forward) + press_z * x_dot"
    assert screw[0] == pytest.approx(0.01), "the vision's X motion is kept"
    updated = law.EvalUniquePeriodicDiscreteUpdate(context).get_vector().CopyToVector()
    assert np.allclose(updated, expected_state)
    approach = fixed_context(law, 1, 0.4)
    assert law.GetOutputPort("velocity_screw").Eval(approach)[2] == pytest.approx(-0.006), "guarded approach down"
    assert np.allclose(law.EvalUniquePeriodicDiscreteUpdate(approach).get_vector().CopyToVector(), [0.001, 0.0]), \
        "in the approach the state follows the contact, F / k_z"
    assert law.GetOutputPort("velocity_screw").Eval(fixed_context(law, 3, 5.0))[2] > 0, "retract: up"


def test_converts_to_autodiff_with_its_parameters_and_period():
    law = ImpedanceForceLaw(PERIOD, stiffness=60.0, damping=210.0, inertia=30.0)
    back = law.ToAutoDiffXd().ToScalarType[float]()
    assert back.parameters == law.parameters and back.period == law.period
    a, b = fixed_context(law, 2, 1.0, state=(0.001, 0.002)), fixed_context(back, 2, 1.0, state=(0.001, 0.002))
    assert np.allclose(law.GetOutputPort("velocity_screw").Eval(a), back.GetOutputPort("velocity_screw").Eval(b))


def test_the_scenario_selects_the_law_and_the_force_loop_linearizes_it():
    from vfdrake.analysis.force_loop import linear_force_loop_analysis
    from vfdrake.diagrams.draw import DrawOptions, default_force_law
    from vfdrake.diagrams.force_loop import build_force_loop_cut
    from vfdrake.scenario import ScenarioError, load_scenario, validate_scenario
    s = load_scenario()
    assert type(default_force_law(s, DrawOptions(), PERIOD)).__name__.startswith("ForceLaw")
    s_imp = dc.replace(s, control=dc.replace(s.control, force_law="impedance", impedance_stiffness_N_per_m=100.0))
    law = default_force_law(s_imp, DrawOptions(), PERIOD)
    assert isinstance(law, ImpedanceForceLaw) and law.parameters.pen_stiffness == 400.0, "the controller's k_z"
    with pytest.raises(ScenarioError, match="control.force_law"):
        validate_scenario(dc.replace(s, control=dc.replace(s.control, force_law="pid")))

    class Source:          # what build_force_loop_cut reads of a DrawDiagram
        force_law = law
        period = PERIOD

    from vfdrake.diagrams.draw import DrawOptions as Options
    from vfdrake.systems.force_sensing import ForcePipeline
    Source.force_pipeline = ForcePipeline(PERIOD, pen_axis_S=[1.0, 0.0, 0.0], cutoff_hz=2.0)
    Source.draw_options = Options()
    Source.station = type("Station", (), {"scenario": s_imp})()
    assert build_force_loop_cut(Source()).num_input_ports() == 1
    analysis = linear_force_loop_analysis(Source())
    poles = analysis["closed_loop_pole_magnitudes"]
    # Two poles on the unit circle, neither reached from F_r: the station model's position
    # integrator (the P law's loop has it too) and the offset between the law's displacement and
    # the commanded position (both integrate the same velocity). Every other pole is inside.
    assert np.sum(poles > 1.0 - 1e-9) == 2 and np.all(poles < 1.0 + 1e-9), poles
    assert np.all(poles[poles < 1.0 - 1e-9] < 0.8), poles
    dc_gain = abs(analysis["closed_loop"][0])
    assert dc_gain == pytest.approx(1.0, abs=0.02), f"|F/F_r| at 0.01 Hz = {dc_gain:.3f}: F_r held"
    assert analysis["margins"].phase_margin_deg > 45, analysis["margins"]


@pytest.mark.slow
def test_the_drawing_holds_2_N_with_the_impedance_law():
    """Closed loop: the default scenario's short drawing (2 dots, 5 cm), projected features.
    Measured: true-force RMS error 0.081 N (the P law 0.076 N), first-contact overshoot 0.04 N,
    lines within 0.30 mm (the controller's k_z is 400 N/m, the pen's 450: 11 % off)."""
    from vfdrake.runs.calibration import calibration_from_station
    from vfdrake.runs.task import run_draw
    from vfdrake.scenario import BoardDot, load_scenario, with_features
    from vfdrake.station import build_station
    s = with_features(load_scenario(), "projected")
    s = dc.replace(s, whiteboard=dc.replace(s.whiteboard, dots=[BoardDot(-0.09, 0.06), BoardDot(-0.04, 0.06)]),
                   control=dc.replace(s.control, force_law="impedance"))
    run = run_draw(s, calibration_from_station(build_station(s, cameras=False)), sim_seconds=30.0)
    m = run.metrics
    assert m["draw_phase"] == "done", m["draw_log"]
    assert m["contact_lost_s"] == 0.0, m
    assert m["force_rms_error_N"] < 0.1, m["force_rms_error_N"]
    assert m["force_overshoot_N"] < 0.15, m["force_overshoot_N"]
    assert m["line_deviation_max_mm"] < 0.5, m["line_deviation_max_mm"]
