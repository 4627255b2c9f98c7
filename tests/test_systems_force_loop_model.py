import numpy as np
import pytest
from pydrake.systems.analysis import Simulator

from vfdrake.systems.draw_supervisor import DRAW_PHASES
from vfdrake.systems.force_loop_model import ForceReferenceSweep, NormalAxisStationModel


def test_station_model_presses_with_the_stiffness_and_reports_the_environment_sign():
    h = 0.05
    model = NormalAxisStationModel(h, 0.1, 5.0, 400.0, 2.0, sensor_delay=0.0)
    simulator = Simulator(model)
    context = simulator.get_mutable_context()
    screw = np.zeros(6)
    screw[2] = -0.001                                  # 1 mm/s down (press_z = -1): pressing
    model.get_input_port(0).FixValue(context, screw)
    simulator.AdvanceTo(2.0)
    x = context.get_discrete_state(0).CopyToVector()
    F = model.GetOutputPort("truth_contact_force").Eval(context)[0]
    assert F == pytest.approx(2.0 + 400.0 * x[0])
    assert x[0] > 0.0015, "pressing velocity should push the pen into the board"
    wrench = model.GetOutputPort("ft_wrench").Eval(context)
    assert wrench[0] == pytest.approx(-F) and np.allclose(wrench[1:], 0.0), "board pushes back along -x_S"


def test_sweep_starts_only_in_the_draw_phase_and_fades_in():
    h = 1 / 15
    sweep = ForceReferenceSweep(h, 2.0, [0.5], [0.3], draw_phase_index=DRAW_PHASES.index("draw"),
                                start_delay_s=0.5, ramp_s=1.0)
    simulator = Simulator(sweep)
    context = simulator.get_mutable_context()
    sweep.get_input_port(0).FixValue(context, [DRAW_PHASES.index("approach"), 0])
    simulator.AdvanceTo(2.0)
    assert sweep.get_output_port(0).Eval(context)[0] == 2.0, "no excitation before drawing"
    assert np.isnan(sweep.GetOutputPort("sweep_start_time").Eval(context)[0])
    sweep.get_input_port(0).FixValue(context, [DRAW_PHASES.index("draw"), 1])
    simulator.AdvanceTo(2.1)
    start = sweep.GetOutputPort("sweep_start_time").Eval(context)[0]
    assert start == pytest.approx(2.0 + h + 0.5, abs=h + 1e-9)
    values = []
    for t in np.arange(start + 1.0, start + 5.0, h):
        simulator.AdvanceTo(t)
        values.append(sweep.get_output_port(0).Eval(context)[0] - 2.0)
    assert max(values) == pytest.approx(0.3, abs=0.01) and min(values) == pytest.approx(-0.3, abs=0.01)
    assert abs(float(sweep.excitation(0.01))) < 0.3 * 0.01, "the window starts the sine smoothly"


def test_station_model_with_a_servo_delay_presses_later_and_converts_to_autodiff():
    h = 0.05
    forces = {}
    for delay in (0.0, 0.07):
        model = NormalAxisStationModel(h, 0.1, 5.0, 400.0, 2.0, servo_delay=delay)
        assert model.ToAutoDiffXd() is not None, "the linearization needs the AutoDiffXd version"
        simulator = Simulator(model)
        context = simulator.get_mutable_context()
        assert context.get_discrete_state(0).size() == (5 if delay == 0.0 else 7), "2 references on their way"
        screw = np.zeros(6)
        screw[2] = -0.001
        model.get_input_port(0).FixValue(context, screw)
        forces[delay] = []
        for k in range(1, 41):
            simulator.AdvanceTo(k * h)
            forces[delay].append(model.GetOutputPort("truth_contact_force").Eval(context)[0] - 2.0)
    assert forces[0.07][0] == 0.0 and forces[0.0][0] > 0.0, "nothing reaches the servo in the first 0.05 s"
    # Later on, the delayed response is the undelayed one 0.07 s late: 0.001 m/s * 400 N/m * 0.07 s behind.
    assert forces[0.0][-1] - forces[0.07][-1] == pytest.approx(400.0 * 0.001 * 0.07, rel=0.02)
