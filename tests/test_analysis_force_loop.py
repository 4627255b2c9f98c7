"""The force-loop frequency analysis: the loop cut from the drawing diagram, Drake's linearization."""
import dataclasses as dc

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import InputPortIndex, OutputPortIndex
from pydrake.systems.primitives import Linearize

from vfdrake.analysis.force_loop import linear_force_loop_analysis, linearized_force_loop
from vfdrake.diagrams.draw import DrawOptions, build_draw_diagram
from vfdrake.diagrams.force_loop import build_force_loop_cut, operating_context, sensor_delay_s
from vfdrake.runs.calibration import calibration_from_station
from vfdrake.scenario import load_scenario
from vfdrake.station import build_station
from vfdrake.systems import ForceLaw
from vfdrake.systems.force_loop_model import NormalAxisStationModel
from vfdrake.systems.linearization import linearize_discrete


@pytest.fixture(scope="module")
def scenario():
    return load_scenario()


@pytest.fixture(scope="module")
def calibration(scenario):
    return calibration_from_station(build_station(scenario, cameras=False))


def draw_at(scenario, calibration, rate_hz=15.0, **kwargs):
    s = dc.replace(scenario, control=dc.replace(scenario.control, rate_hz=rate_hz))
    return build_draw_diagram(s, calibration, **kwargs)


@pytest.fixture(scope="module")
def draw15(scenario, calibration):
    return draw_at(scenario, calibration, 15.0)


def test_linearize_discrete_is_drakes_linearize_on_a_single_group_system():
    model = NormalAxisStationModel(1 / 15, 0.1, 5.0, 400.0, 2.0, sensor_delay=0.018)
    context = model.CreateDefaultContext()
    model.get_input_port(0).FixValue(context, np.zeros(6))
    drake = Linearize(model, context, input_port_index=InputPortIndex(0), output_port_index=OutputPortIndex(1))
    ours = linearize_discrete(model, context, input_port_index=0, output_port_index=1)
    assert ours.time_period() == pytest.approx(drake.time_period())
    for a, b in ((ours.A(), drake.A()), (ours.B(), drake.B()), (ours.C(), drake.C()), (ours.D(), drake.D())):
        assert np.allclose(a, b, atol=1e-12), (a, b)


def test_the_cut_holds_the_drawing_diagrams_own_force_law(draw15):
    cut = build_force_loop_cut(draw15)
    law = cut.GetSubsystemByName("force_law")
    assert type(law).__name__.startswith("ForceLaw_") and law.gain == draw15.force_law.gain
    assert law is not draw15.force_law, "a copy: a System belongs to one Diagram"
    assert cut.GetUniquePeriodicDiscreteUpdateAttribute().period_sec() == pytest.approx(1 / 15)


def test_linear_model_predicts_the_simulated_step_of_the_cut(draw15):
    cut = build_force_loop_cut(draw15, loop="closed")
    context = operating_context(cut, 2.0)
    A, B, C, D, h = linearized_force_loop(draw15, "closed")
    simulator = Simulator(cut, context)
    cut.get_input_port(0).FixValue(context, [2.1])        # a 0.1 N step from the operating point
    x = np.zeros(A.shape[0])
    predicted, simulated = [], []
    for k in range(31):
        predicted.append((C @ x + D[:, 0] * 0.1)[0])
        x = A @ x + B[:, 0] * 0.1
    for k in range(30):
        simulator.AdvanceTo(k * h + 1e-9)           # the update at t = k h has been applied
        simulated.append(cut.get_output_port(0).Eval(context)[0] - 2.0)
    assert np.allclose(predicted[1:], simulated, atol=1e-9), np.c_[predicted[1:], simulated]
    assert simulated[-1] == pytest.approx(0.1, abs=0.005), "the force loop should settle on the reference"


def test_force_loop_is_stable_with_margins_at_15_and_30_hz(scenario, calibration, draw15):
    for draw in (draw15, draw_at(scenario, calibration, 30.0)):
        a = linear_force_loop_analysis(draw)
        m = a["margins"]
        assert np.all(a["closed_loop_pole_magnitudes"] <= 1.0 + 1e-9), a["closed_loop_pole_magnitudes"]
        assert m.phase_margin_deg > 55.0 and m.gain_margin_db > 12.0, (a["rate_hz"], m)
        # The loop is the thesis's first-order picture: crossover near K_F k / (2 pi).
        K_F, k = scenario.control.force_gain_m_per_Ns, scenario.pen.tip_stiffness_N_per_m
        assert m.gain_crossover_hz == pytest.approx(K_F * k / (2 * np.pi), rel=0.15), m
        assert abs(a["closed_loop"][0]) == pytest.approx(1.0, abs=1e-3), "no static force error (integrating loop)"


def test_a_swapped_force_law_is_the_one_analysed(scenario, calibration, draw15):
    base = linear_force_loop_analysis(draw15)
    stiff = linear_force_loop_analysis(draw_at(scenario, calibration, force_law=ForceLaw(gain=0.02)))
    slow = linear_force_loop_analysis(draw15, servo_time_constant=0.2)
    assert stiff["force_gain"] == 0.02 and base["force_gain"] == scenario.control.force_gain_m_per_Ns
    assert stiff["margins"].gain_crossover_hz > 2.0 * base["margins"].gain_crossover_hz, "K_F 2.5x: crossover up"
    assert stiff["margins"].phase_margin_deg < base["margins"].phase_margin_deg - 5.0
    assert slow["margins"].phase_margin_deg < base["margins"].phase_margin_deg


def test_open_and_closed_loop_models_are_consistent(draw15):
    a = linear_force_loop_analysis(draw15)
    # T = L / (1 + L) up to the sensor filter/delay in the feedback path: compare |T| at low frequency.
    low = a["frequencies_hz"] < 0.05
    assert np.allclose(np.abs(a["closed_loop"][low]), np.abs(a["loop"][low] / (1 + a["loop"][low])), rtol=0.02)


def test_linearizing_the_multi_rate_drawing_diagram_raises_instead_of_aborting(draw15):
    context = draw15.diagram.CreateDefaultContext()
    with pytest.raises(ValueError, match="abstract state|one period"):
        linearize_discrete(draw15.diagram, context)
    station = build_station(load_scenario(), cameras=False)
    station_context = station.diagram.CreateDefaultContext()
    for name in ("joint_position_command", "joint_velocity_command"):
        station.diagram.GetInputPort(name).FixValue(station_context, np.zeros(6))
    station.diagram.GetInputPort("gripper_command").FixValue(station_context, [0.0])
    with pytest.raises(ValueError, match="one period"):
        linearize_discrete(station.diagram, station_context)


def test_a_force_law_without_autodiff_is_refused_with_its_name():
    from pydrake.systems.framework import LeafSystem

    class FloatOnlyLaw(LeafSystem):
        def __init__(self):
            super().__init__()
            self.DeclareDiscreteState(1)
            self.DeclarePeriodicDiscreteUpdateEvent(0.1, 0.0, lambda context, state: None)
            self.DeclareVectorInputPort("u", 1)
            self.DeclareVectorOutputPort("y", 1, lambda context, output: output.SetFromVector([0.0]))

    law = FloatOnlyLaw()
    law.set_name("my_law")
    context = law.CreateDefaultContext()
    law.get_input_port(0).FixValue(context, [0.0])
    with pytest.raises(ValueError, match="my_law.*AutoDiffXd"):
        linearize_discrete(law, context)


def test_sensor_delay_and_bad_arguments(scenario, draw15):
    lag = 1.0 / (2 * np.pi * scenario.force_sensor.lowpass_cutoff_hz)
    # A 30 Hz sensor on its own schedule (267 raw samples: 33.375 ms, drifting against the
    # controller) is seen half a period late on average; its average is half a period old; plus
    # the JR3 filter's lag.
    fs = dc.replace(scenario.force_sensor, sample_period_s=1 / 30, average_samples=True, synchronized=False)
    assert sensor_delay_s(dc.replace(scenario, force_sensor=fs), 1 / 15) == pytest.approx(1 / 60 + 1 / 60 + lag,
                                                                                          abs=2e-3)
    fs = dc.replace(fs, average_samples=False, synchronized=True)
    assert sensor_delay_s(dc.replace(scenario, force_sensor=fs), 1 / 15) == pytest.approx(scenario.time_step + lag), \
        "read at the control instant: one plant step and the filter's lag"
    with pytest.raises(ValueError, match="loop must be"):
        build_force_loop_cut(draw15, loop="half")
    with pytest.raises(TypeError, match="TaskDiagram or DrawDiagram"):
        build_force_loop_cut(scenario)
    with pytest.raises(ValueError, match="sensor_delay"):
        NormalAxisStationModel(0.1, 0.1, 5.0, 400.0, 2.0, sensor_delay=0.5)


def test_force_loop_command_writes_margins(tmp_path):
    import json

    from vfdrake.cli import main
    assert main(["force-loop", "--no-measure", "--rates", "15,30", "--out", str(tmp_path)]) == 0
    m = json.loads((tmp_path / "metrics.json").read_text())
    for key in ("rate15_phase_margin_deg", "rate30_phase_margin_deg", "rate15_gain_margin_db", "rate30_bandwidth_hz"):
        assert np.isfinite(m[key]), key
    assert 0.08 <= m["servo_time_constant_s"] <= 0.12
    assert (tmp_path / "force_loop_bode.png").stat().st_size > 10_000


@pytest.mark.slow
def test_measured_response_of_the_drawing_diagram_matches_the_linear_model_to_crossover(scenario, calibration, draw15):
    from vfdrake.analysis.force_loop import compare_responses
    from vfdrake.runs.force_loop import measure_force_frequency_response
    from vfdrake.systems.linearization import clone_system

    linear = linear_force_loop_analysis(draw15)
    measured = measure_force_frequency_response(scenario, calibration, 15.0, force_law=clone_system(draw15.force_law))
    cmp = compare_responses(linear, measured, linear["margins"].gain_crossover_hz)
    assert cmp["lines_compared"] >= 3
    assert cmp["max_abs_magnitude_diff_db_to_crossover"] <= 1.5, cmp["magnitude_diff_db"]
    assert cmp["max_abs_phase_diff_deg_to_crossover"] <= 10.0, cmp["phase_diff_deg"]
    assert measured["draw_metrics"]["contact_lost_s"] == 0.0, "the sweep must not lift the pen off the board"
