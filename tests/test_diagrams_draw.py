"""Drawing: the force loop, the supervisor's safety stop, and the closed-loop drawing."""
import dataclasses as dc

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator

from vfdrake.scenario import load_scenario
from vfdrake.systems.drawing import DrawSupervisor, ForceLoop


def force_loop_output(mode, F, vision=(0.01, 0.0, 0.001, 0, 0, 0), F_r=2.0, feed_forward=True):
    loop = ForceLoop(force_gain=0.01, approach_speed=0.01, feed_forward=feed_forward)
    context = loop.CreateDefaultContext()
    loop.GetInputPort("vision_screw").FixValue(context, np.array(vision, float))
    loop.GetInputPort("contact_force").FixValue(context, [F])
    loop.GetInputPort("force_mode").FixValue(context, [mode])
    loop.GetInputPort("force_reference").FixValue(context, [F_r])
    return loop.GetOutputPort("velocity_screw").Eval(context)


def test_force_loop_is_eq_2_49_with_the_vision_feed_forward():
    at_reference = force_loop_output(2, 2.0)
    assert np.allclose(at_reference, [0.01, 0.0, 0.001, 0, 0, 0]), "F = F_r: only the vision screw (with its p1 X' + p2 Y')"
    too_light = force_loop_output(2, 1.0)
    assert too_light[2] == pytest.approx(0.001 - 0.01 * 1.0), "F < F_r: press toward the board (down), K_F (F_r - F)"
    approach = force_loop_output(1, 0.0)
    assert approach[2] == pytest.approx(-0.01) and approach[0] == pytest.approx(0.01), "approach: vision X, Y; Z down"
    ablated = force_loop_output(2, 2.0, feed_forward=False)
    assert ablated[2] == 0.0 and ablated[0] == pytest.approx(0.01), "without feed-forward Z is the force loop's alone"
    retract = force_loop_output(3, 20.0)
    assert retract[2] > 0 and np.allclose(retract[[0, 1, 3, 4, 5]], 0), "retract: straight up only"


def test_supervisor_stops_and_retracts_above_the_force_limit():
    sup = DrawSupervisor(1 / 15, force_limit=15.0)
    simulator = Simulator(sup)
    context = simulator.get_mutable_context()
    sup.set_targets(context, np.tile([100.0, 100.0, 120.0, 100.0], (3, 1)))
    sup.GetInputPort("feature_positions").FixValue(context, [100.0, 100.0, 120.0, 100.0])
    sup.GetInputPort("feature_valid").FixValue(context, [1.0, 1.0])
    sup.GetInputPort("ibvs_status").FixValue(context, [0.0, 10.0, 5.0, 3.0])
    sup.GetInputPort("joint_position_measured").FixValue(context, np.zeros(6))
    sup.GetInputPort("contact_force").FixValue(context, [2.0])
    simulator.AdvanceTo(1.0)
    assert sup.phase_name(context) != "safety_stop"
    sup.GetInputPort("contact_force").FixValue(context, [16.0])
    simulator.AdvanceTo(1.2)
    assert sup.phase_name(context) == "safety_stop"
    assert "above the 15 N limit" in sup.log[-1][2]
    assert sup.GetOutputPort("force_mode").Eval(context)[0] == 3.0, "the force loop retracts"
    assert sup.GetOutputPort("servo_mode").Eval(context)[0] == 0.0, "the visual servo holds"


def test_supervisor_stops_on_a_lost_pen():
    sup = DrawSupervisor(1 / 15, lost_samples=5)
    simulator = Simulator(sup)
    context = simulator.get_mutable_context()
    sup.set_targets(context, np.tile([100.0, 100.0, 120.0, 100.0], (3, 1)))
    sup.GetInputPort("feature_positions").FixValue(context, [100.0, 100.0, 120.0, 100.0])
    sup.GetInputPort("feature_valid").FixValue(context, [0.0, 0.0])
    sup.GetInputPort("ibvs_status").FixValue(context, [3.0, np.nan, np.nan, 0.0])
    sup.GetInputPort("joint_position_measured").FixValue(context, np.zeros(6))
    sup.GetInputPort("contact_force").FixValue(context, [0.0])
    simulator.AdvanceTo(1.0)
    assert sup.phase_name(context) == "safety_stop" and "lost" in sup.log[-1][2]


def ideal_calibration(scenario):
    from vfdrake.diagrams.common import calibration_from_station
    from vfdrake.station import build_station
    return calibration_from_station(build_station(scenario, cameras=False))


@pytest.mark.slow
def test_drawing_the_default_dots_at_2_N():
    from vfdrake.diagrams.draw import run_draw
    s = load_scenario()
    metrics, _, _ = run_draw(s, ideal_calibration(s), sim_seconds=60.0)
    assert metrics["draw_phase"] == "done", metrics["draw_log"]
    assert metrics["dots_detected"] == 4
    assert metrics["force_rms_error_N"] < 0.3, metrics
    assert metrics["contact_lost_s"] == 0.0, metrics
    assert metrics["dot_error_max_mm"] < 3.0, metrics
    assert metrics["plane_slope_error_deg"] < 0.2, metrics


@pytest.mark.slow
def test_a_board_shift_past_the_force_limit_stops_and_retracts():
    from vfdrake.diagrams.draw import run_draw
    s = load_scenario()
    s = dc.replace(s, faults=dc.replace(s.faults, board_shift_m=0.045, board_shift_time_s=12.0))
    metrics, draw, context = run_draw(s, ideal_calibration(s), sim_seconds=20.0)
    assert metrics["draw_phase"] == "safety_stop", metrics["draw_log"]
    stop = [entry for entry in draw.supervisor.log if entry[1] == "safety_stop"]
    assert stop and "limit" in stop[0][2] and stop[0][0] >= 12.0, stop
    log = draw.loggers["truth_force_W"].FindLog(context)
    t, F = log.sample_times(), log.data().T @ draw.station.X_WBoard[:3, 2]
    assert F[(t > 12.0) & (t < stop[0][0] + 0.3)].max() > 15.0, "the shift drove the force past the limit"
    assert np.all(F[t > stop[0][0] + 1.5] < 0.05), "retracted: the pen has left the board"
