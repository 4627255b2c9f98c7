"""The whole task as one diagram: exported ports, swappable blocks, all state in the Context, and
(slow) the task end to end with no truth in the loop."""
import dataclasses as dc
from pathlib import Path

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator

import vfdrake
from vfdrake.scenario import load_scenario
from vfdrake.systems import ForceLaw, PlaneEstimator

DATA = Path(__file__).parent / "data"


@pytest.fixture(scope="module")
def scenario():
    return load_scenario()


@pytest.fixture(scope="module")
def ideal(scenario):
    from vfdrake.runs.calibration import calibration_from_station
    return calibration_from_station(vfdrake.build_station(scenario, cameras=False))


@pytest.fixture(scope="module")
def task(scenario, ideal):
    return vfdrake.build_task_diagram(scenario, ideal)


def test_the_task_diagram_exports_its_ports_and_starts_from_the_scenario(task, scenario):
    diagram = task.diagram
    for name, size in (("task_phase", 1), ("contact_force_measured", 1), ("plane_estimate", 3), ("image_error_px", 1),
                       ("truth_tip_contact_force_W", 3)):
        assert diagram.HasOutputPort(name) and diagram.GetOutputPort(name).size() == size, name
    assert diagram.num_input_ports() == 0, "nothing to feed from outside: the diagram runs on its own"
    context = diagram.CreateDefaultContext()
    assert vfdrake.TASK_PHASES[int(diagram.GetOutputPort("task_phase").Eval(context)[0])] == "look"
    plant = task.station.plant
    q = plant.GetPositions(plant.GetMyContextFromRoot(context), task.station.arm)
    assert np.allclose(np.degrees(q), scenario.robot.q_initial_deg), "the arm starts at the scenario's joints"
    X_WP = plant.EvalBodyPoseInWorld(plant.GetMyContextFromRoot(context),
                                     plant.GetBodyByName("pen_body", task.station.pen)).translation()
    assert np.allclose(X_WP[:2], [scenario.pen.x, scenario.pen.y]), "the pen lies on the table at its pose"


def test_window_requests_are_wired_with_rendered_features_and_absent_with_projected(task, scenario, ideal):
    """Windowed rendering needs rendered images: the rendered task wires the trackers' and
    detectors' requests to the cameras; the projected task has no window ports and still servos."""
    from vfdrake.scenario import with_features
    connected = {(dst[0].get_name(), dst[0].get_input_port(dst[1]).get_name())
                 for dst in task.diagram.connection_map()}
    station_name = task.station.diagram.get_name()
    assert {(station_name, f"camera{k}_render_window") for k in (1, 2)} <= connected
    for system in (task.grasp.tracker, task.draw.tracker, task.grasp.detector, task.draw.detector):
        assert (system.get_name(), "camera1_rendered_window") in connected, system.get_name()
    projected = vfdrake.build_task_diagram(with_features(scenario, "projected"), ideal)
    names = [system.get_name() for system in projected.diagram.GetSystems()]
    assert "render_window_requests" not in names
    sd = projected.station.diagram
    assert not any("render" in sd.get_input_port(i).get_name() for i in range(sd.num_input_ports()))
    simulator = Simulator(projected.diagram)
    simulator.AdvanceTo(1.2)
    assert projected.grasp.supervisor.phase_name(simulator.get_context()) == "pregrasp", \
        projected.grasp.supervisor.messages(simulator.get_context())


def test_blocks_are_swapped_through_keywords_and_checked(scenario, ideal):
    law, estimator = ForceLaw(gain=0.012), None
    task = vfdrake.build_task_diagram(scenario, ideal, force_law=law)
    assert task.force_law is law and task.diagram.GetSubsystemByName(law.get_name()) is law
    with pytest.raises(ValueError, match=r"force_law .*no input port 'force_mode'"):
        vfdrake.build_task_diagram(scenario, ideal, force_law=PlaneEstimator(1 / 15, None, np.zeros(3), 400.0,
                                                                             p_hat0=np.zeros(3)))
    from vfdrake.station import tool_kinematics
    estimator = PlaneEstimator(1 / 15, tool_kinematics(), np.zeros(3), 300.0, p_hat0=np.zeros(3))
    task = vfdrake.build_task_diagram(scenario, ideal, plane_estimator=estimator)
    assert task.plane_estimator is estimator


def test_two_simulators_on_one_diagram_stepped_alternately_give_identical_logs(task):
    """No state outside the Context: interleaving two simulations changes neither."""
    simulators = [Simulator(task.diagram), Simulator(task.diagram)]
    for simulator in simulators:
        simulator.Initialize()
    for k in range(1, 13):
        for simulator in simulators:
            simulator.AdvanceTo(0.1 * k)
    contexts = [simulator.get_context() for simulator in simulators]
    sup = task.grasp.supervisor
    assert [sup.phase_name(c) for c in contexts] == ["pregrasp", "pregrasp"], sup.messages(contexts[0])
    for name, logger in task.loggers.items():
        a, b = (logger.FindLog(c).data() for c in contexts)
        assert a.shape == b.shape and np.array_equal(a, b, equal_nan=True), f"log {name} differs"
    for i in range(contexts[0].num_discrete_state_groups()):
        a, b = (c.get_discrete_state(i).CopyToVector() for c in contexts)
        assert np.array_equal(a, b, equal_nan=True), f"discrete state group {i} differs"
    plant = task.station.plant
    a, b = (plant.GetPositionsAndVelocities(plant.GetMyContextFromRoot(c)) for c in contexts)
    assert np.array_equal(a, b), "the plant states differ"
    assert sup.messages(contexts[0]) == sup.messages(contexts[1])
    moved = task.loggers["grasp_screw"].FindLog(contexts[0]).data()
    assert np.abs(moved).max() > 1e-3, "the servo was moving the arm in the compared window"


@pytest.mark.slow
def test_the_whole_task_with_no_truth_in_the_loop(scenario):
    """Calibration estimated from rendered images (tests/data/calibration_rendered.yaml), the pen
    grasped physically (the drawing starts from the grasp's result), and the controller's pen
    stiffness 30 % off the plant's: one AdvanceTo of the task diagram."""
    from vfdrake.runs.task import run_task
    calibration = vfdrake.load_calibration(DATA / "calibration_rendered.yaml")
    assert "ground truth" not in calibration["source"]
    k_plant = scenario.pen.tip_stiffness_N_per_m
    options = vfdrake.diagrams.draw.DrawOptions(pen_stiffness_N_per_m=1.3 * k_plant)
    run = run_task(scenario, calibration, draw_options=options)
    m = run.metrics
    assert m["task_success"], (m["grasp_log"], m["draw_log"])
    assert m["grasp_position_error_x_mm"] < 1.0 and m["grasp_rotation_error_deg"] < 0.5, m
    assert m["force_rms_error_N"] < 0.1 and m["contact_lost_s"] == 0.0, m
    # Measured on the thesis conditions: lines 2.06 mm, dots 2.07 mm (the default scenario's
    # demo, k_z 11 % off: 1.70 / 1.63 mm; the sweep's p95 over 50 trials: 2.4 / 2.6 mm).
    assert m["line_deviation_max_mm"] < 2.5 and m["dot_error_max_mm"] < 2.5, m
    assert m["plane_slope_error_deg"] < 0.2, m
