"""systems/force_law.py: the default ForceLaw block, its ports, gain and AutoDiff conversion."""
import numpy as np
import pytest

from vfdrake.systems import FORCE_LAW_INPUTS, FORCE_LAW_OUTPUTS, ForceLaw


def law_output(law, mode, F, vision=(0.01, 0.0, 0.001, 0, 0, 0), F_r=2.0):
    context = law.CreateDefaultContext()
    law.GetInputPort("vision_screw").FixValue(context, np.array(vision, float))
    law.GetInputPort("contact_force").FixValue(context, [F])
    law.GetInputPort("force_mode").FixValue(context, [mode])
    law.GetInputPort("force_reference").FixValue(context, [F_r])
    return law.GetOutputPort("velocity_screw").Eval(context)


def test_default_law_and_gain():
    law = ForceLaw()
    assert law.gain == 0.005, "the drawing's K_F"
    assert ForceLaw(gain=0.02).gain == 0.02
    assert [(p, law.GetInputPort(p).size()) for p, _ in FORCE_LAW_INPUTS] == list(FORCE_LAW_INPUTS)
    assert [(p, law.GetOutputPort(p).size()) for p, _ in FORCE_LAW_OUTPUTS] == list(FORCE_LAW_OUTPUTS)


def test_force_law_is_eq_2_49_with_the_vision_feed_forward():
    law = ForceLaw(gain=0.01, approach_speed=0.01)
    assert np.allclose(law_output(law, 2, 2.0), [0.01, 0.0, 0.001, 0, 0, 0]), "F = F_r: the vision screw alone"
    assert law_output(law, 2, 1.0)[2] == pytest.approx(0.001 - 0.01), "F < F_r: press down, K_F (F_r - F)"
    assert law_output(law, 2, -30.0)[2] == pytest.approx(0.001 - 0.03), "clamped at max_press_speed"
    assert law_output(law, 1, 0.0)[2] == pytest.approx(-0.01), "approach: Z down at the approach speed"
    ablated = law_output(ForceLaw(gain=0.01, feed_forward=False), 2, 2.0)
    assert ablated[2] == 0.0 and ablated[0] == pytest.approx(0.01)
    assert law_output(law, 3, 20.0)[2] > 0, "retract: up"


def test_force_law_converts_to_autodiff_with_its_parameters():
    law = ForceLaw(gain=0.013)
    autodiff = law.ToAutoDiffXd()
    assert autodiff.gain == 0.013
    back = autodiff.ToScalarType[float]()
    assert back.gain == 0.013 and np.allclose(law_output(back, 2, 1.0), law_output(law, 2, 1.0))
