import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import InputPortIndex, OutputPortIndex
from pydrake.systems.primitives import Linearize

from vfdrake.analysis.force_loop import (build_linear_force_loop, linear_force_loop_analysis, operating_context,
                                         linearize_sampled_diagram, sensor_delay_s)
from vfdrake.control.force_loop_dynamics import frequency_response
from vfdrake.diagrams.draw import DrawOptions
from vfdrake.scenario import load_scenario
from vfdrake.systems.force_loop_model import NormalAxisStationModel


def test_autodiff_linearization_equals_drakes_linearize_on_a_single_group_system():
    model = NormalAxisStationModel(1 / 15, 0.1, 5.0, 400.0, 2.0, sensor_delay=0.018)
    context = model.CreateDefaultContext()
    model.get_input_port(0).FixValue(context, np.zeros(6))
    drake = Linearize(model, context, input_port_index=InputPortIndex(0), output_port_index=OutputPortIndex(1))
    A, B, C, D, h = linearize_sampled_diagram(model, context, input_port_index=0, output_port_index=1)
    assert h == pytest.approx(drake.time_period())
    for ours, theirs in ((A, drake.A()), (B, drake.B()), (C, drake.C()), (D, drake.D())):
        assert np.allclose(ours, theirs, atol=1e-12), (ours, theirs)


def test_linear_model_predicts_the_simulated_step_of_the_templated_diagram():
    scenario = load_scenario()
    diagram = build_linear_force_loop(scenario, 15.0, loop="closed")
    context = operating_context(diagram, 2.0)
    A, B, C, D, h = linearize_sampled_diagram(diagram, context)
    simulator = Simulator(diagram, context)
    diagram.get_input_port(0).FixValue(context, [2.1])        # a 0.1 N step from the operating point
    x = np.zeros(A.shape[0])
    predicted, simulated = [], []
    for k in range(31):
        predicted.append((C @ x + D[:, 0] * 0.1)[0])
        x = A @ x + B[:, 0] * 0.1
    for k in range(30):
        simulator.AdvanceTo(k * h + 1e-9)           # the update at t = k h has been applied
        simulated.append(diagram.get_output_port(0).Eval(context)[0] - 2.0)
    assert np.allclose(predicted[1:], simulated, atol=1e-9), np.c_[predicted[1:], simulated]
    assert simulated[-1] == pytest.approx(0.1, abs=0.005), "the force loop should settle on the reference"


def test_force_loop_is_stable_with_margins_at_15_and_30_hz():
    scenario = load_scenario()
    for rate in (15.0, 30.0):
        a = linear_force_loop_analysis(scenario, rate)
        m = a["margins"]
        assert np.all(a["closed_loop_pole_magnitudes"] <= 1.0 + 1e-9), a["closed_loop_pole_magnitudes"]
        assert m.phase_margin_deg > 45.0 and m.gain_margin_db > 10.0, (rate, m)
        # The loop is the thesis's first-order picture: crossover near K_F k / (2 pi).
        K_F, k = DrawOptions().force_gain, scenario.pen.tip_stiffness_N_per_m
        assert m.gain_crossover_hz == pytest.approx(K_F * k / (2 * np.pi), rel=0.15), m
        assert abs(a["closed_loop"][0]) == pytest.approx(1.0, abs=1e-3), "no static force error (integrating loop)"
    # A higher gain loses phase margin, a slower robot too.
    base = linear_force_loop_analysis(scenario, 15.0)["margins"].phase_margin_deg
    stiff = linear_force_loop_analysis(scenario, 15.0, options=DrawOptions(force_gain=0.02))["margins"].phase_margin_deg
    slow = linear_force_loop_analysis(scenario, 15.0, servo_time_constant=0.2)["margins"].phase_margin_deg
    assert stiff < base and slow < base


def test_open_and_closed_loop_models_are_consistent():
    scenario = load_scenario()
    a = linear_force_loop_analysis(scenario, 15.0)
    # T = L / (1 + L) up to the sensor filter/delay in the feedback path: compare |T| at low frequency.
    low = a["frequencies_hz"] < 0.05
    assert np.allclose(np.abs(a["closed_loop"][low]), np.abs(a["loop"][low] / (1 + a["loop"][low])), rtol=0.02)


def test_sensor_delay_and_bad_arguments():
    scenario = load_scenario()
    assert 0.0 < sensor_delay_s(scenario, 1 / 15) < 1 / 30
    with pytest.raises(ValueError, match="loop must be"):
        build_linear_force_loop(scenario, 15.0, loop="half")
    with pytest.raises(ValueError, match="rate_hz"):
        build_linear_force_loop(scenario, 0.0)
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
def test_measured_response_of_the_drawing_diagram_matches_the_linear_model_to_crossover():
    from vfdrake.analysis.force_loop import compare_responses, measure_force_frequency_response
    from vfdrake.diagrams.common import calibration_from_station
    from vfdrake.station import build_station

    scenario = load_scenario()
    linear = linear_force_loop_analysis(scenario, 15.0)
    measured = measure_force_frequency_response(scenario, calibration_from_station(build_station(scenario, cameras=False)),
                                                15.0)
    cmp = compare_responses(linear, measured, linear["margins"].gain_crossover_hz)
    assert cmp["lines_compared"] >= 3
    assert cmp["max_abs_magnitude_diff_db_to_crossover"] <= 2.0, cmp["magnitude_diff_db"]
    assert cmp["max_abs_phase_diff_deg_to_crossover"] <= 15.0, cmp["phase_diff_deg"]
    assert measured["draw_metrics"]["contact_lost_s"] == 0.0, "the sweep must not lift the pen off the board"
