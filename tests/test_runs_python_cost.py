"""The Python cost meter: exclusive time per block and per control sample (issue 16, item 3)."""
import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder, LeafSystem

from vfdrake.runs.python_cost import PythonCostMeter, block_group


class _FakeClock:
    """Seconds that advance only when a block "works" (deterministic timings)."""
    now = 0.0

    def __call__(self):
        return self.now


CLOCK = _FakeClock()


class _Slow(LeafSystem):
    """An output that works ``seconds`` on the fake clock and, when its input is connected,
    evaluates it first."""

    def __init__(self, seconds, with_input):
        super().__init__()
        self._seconds = seconds
        if with_input:
            self.DeclareVectorInputPort("u", 1)
        self.DeclareDiscreteState(1)
        self.DeclarePeriodicDiscreteUpdateEvent(0.1, 0.0, self._update)
        self.DeclareVectorOutputPort("y", 1, self._calc, prerequisites_of_calc={self.time_ticket()})

    def _calc(self, context, output):
        u = self.get_input_port(0).Eval(context)[0] if self.num_input_ports() else 0.0
        CLOCK.now += self._seconds
        output.SetAtIndex(0, u + 1.0)

    def _update(self, context, discrete_state):
        discrete_state.set_value(0, [self.get_output_port(0).Eval(context)[0]])


_Slow.__module__ = "vfdrake.systems.test_only"    # metered like the package's own blocks


def test_inner_time_goes_to_the_inner_block_and_each_sample_gets_its_own_bucket():
    meter = PythonCostMeter(0.1, clock=CLOCK)
    with meter:
        builder = DiagramBuilder()
        upstream = builder.AddSystem(_Slow(0.004, with_input=False))
        upstream.set_name("upstream")
        downstream = builder.AddSystem(_Slow(0.002, with_input=True))
        downstream.set_name("downstream")
        builder.Connect(upstream.get_output_port(0), downstream.get_input_port(0))
        diagram = builder.Build()
    simulator = Simulator(diagram)
    simulator.AdvanceTo(0.95)                 # samples at 0, 0.1, ..., 0.9: 10 buckets
    per_sample = meter.per_sample_ms()
    assert per_sample.size == 10, per_sample
    # Each sample: upstream's output (4 ms, evaluated once: its cache holds for the time step)
    # and downstream's (2 ms); nothing is counted twice although downstream calls upstream.
    np.testing.assert_allclose(per_sample, 6.0, atol=1e-9, err_msg="4 ms upstream + 2 ms downstream per sample")
    blocks = {name: ms for name, _, ms, _ in meter.by_block_ms()}
    assert blocks["upstream"] == pytest.approx(40.0) and blocks["downstream"] == pytest.approx(20.0), blocks
    summary = meter.summary()
    assert summary["control"]["samples"] == 10 and summary["sensors"]["samples"] == 0


def test_systems_built_outside_the_meter_are_not_metered_and_the_wrappers_come_off():
    from pydrake.systems.framework import LeafSystem as Leaf
    original = Leaf.DeclareVectorOutputPort
    meter = PythonCostMeter(0.1)
    with meter:
        assert Leaf.DeclareVectorOutputPort is not original
    assert Leaf.DeclareVectorOutputPort is original
    system = _Slow(0.0, with_input=False)
    Simulator(system).AdvanceTo(0.2)
    assert meter.per_sample_ms().size == 0


def test_groups_and_bad_period():
    from pydrake.common.value import AbstractValue
    from pydrake.multibody.plant import ContactResults
    from pydrake.multibody.tree import BodyIndex
    from vfdrake.systems.render_scene import GeometryPoseMirror
    from vfdrake.systems.station_sensors import TipContactForce
    assert block_group(_Slow(0.0, False)) == "control"
    assert block_group(TipContactForce(AbstractValue.Make(ContactResults()), BodyIndex(0))) == "truth"
    assert block_group(GeometryPoseMirror.__new__(GeometryPoseMirror)) == "sensors"
    with pytest.raises(ValueError, match="period must be > 0"):
        PythonCostMeter(0.0)
