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
    sup, simulator, context = supervisor_in_draw()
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
    # The planned segments' look-ahead rows see the slope across the first segment before any
    # contact row does: without them the plane error while drawing is about 1.5 deg (the tilt
    # across segment 1 until segment 2 starts), with them about 0.15 deg.
    assert metrics["plane_slope_error_rms_deg"] < 0.5, metrics["plane_slope_error_rms_deg"]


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


def supervisor_in_draw(force_limit_samples=2):
    """A supervisor past its tare, in transport, with steady valid features."""
    sup = DrawSupervisor(1 / 15, force_limit=15.0, force_limit_samples=force_limit_samples)
    simulator = Simulator(sup)
    context = simulator.get_mutable_context()
    sup.set_targets(context, np.tile([100.0, 100.0, 120.0, 100.0], (3, 1)))
    sup.GetInputPort("feature_positions").FixValue(context, [100.0, 100.0, 120.0, 100.0])
    sup.GetInputPort("feature_valid").FixValue(context, [1.0, 1.0])
    sup.GetInputPort("ibvs_status").FixValue(context, [0.0, 10.0, 5.0, 3.0])
    sup.GetInputPort("joint_position_measured").FixValue(context, np.zeros(6))
    sup.GetInputPort("contact_force").FixValue(context, [2.0])
    simulator.AdvanceTo(1.0 + 0.5 / 15)                              # between two samples
    return sup, simulator, context


def test_the_guarded_approach_needs_two_samples_above_the_contact_threshold():
    sup, simulator, context = supervisor_in_draw()
    sup.GetInputPort("contact_force").FixValue(context, [0.0])
    sup.GetInputPort("ibvs_status").FixValue(context, [0.0, 10.0, 0.1, 3.0])   # above the first dot
    simulator.AdvanceTo(context.get_time() + 1.0)
    assert sup.phase_name(context) == "approach", sup.log
    sup.GetInputPort("contact_force").FixValue(context, [0.6])                # one noisy sample in the air
    simulator.AdvanceTo(context.get_time() + 1 / 15)
    sup.GetInputPort("contact_force").FixValue(context, [0.1])
    simulator.AdvanceTo(context.get_time() + 0.5)
    assert sup.phase_name(context) == "approach", f"one sample above 0.5 N declared contact: {sup.log[-1]}"
    sup.GetInputPort("contact_force").FixValue(context, [0.6])
    first = np.ceil(context.get_time() * 15 - 1e-9) / 15                     # the next sample instant
    simulator.AdvanceTo(context.get_time() + 2 / 15)
    assert sup.phase_name(context) == "draw" and "2 samples" in sup.log[-1][2], sup.log[-1]
    assert sup.first_contact_time(context) == pytest.approx(first, abs=1e-9), \
        "the first contact time is that of the first sample above the threshold"


def test_a_single_force_spike_above_the_limit_does_not_stop_two_samples_do():
    """15 N limit: one sample at 25 N (a spike) is tolerated, two at 16 N or one above 30 N stop."""
    sup, simulator, context = supervisor_in_draw()
    sup.GetInputPort("contact_force").FixValue(context, [25.0])     # one controller sample
    simulator.AdvanceTo(context.get_time() + 1 / 15)
    sup.GetInputPort("contact_force").FixValue(context, [2.0])
    simulator.AdvanceTo(1.5)
    assert sup.phase_name(context) == "transport", f"a single-sample spike stopped the task: {sup.log[-1]}"
    sup.GetInputPort("contact_force").FixValue(context, [16.0])
    simulator.AdvanceTo(context.get_time() + 2 / 15)
    assert sup.phase_name(context) == "safety_stop" and "for 2 samples" in sup.log[-1][2], sup.log[-1]
    sup, simulator, context = supervisor_in_draw()
    sup.GetInputPort("contact_force").FixValue(context, [31.0])
    simulator.AdvanceTo(context.get_time() + 1 / 15)
    assert sup.phase_name(context) == "safety_stop" and "hard 30 N limit" in sup.log[-1][2], sup.log


def test_a_visual_servo_holding_for_lost_samples_stops_safely():
    """One camera lost in a 3-DOF phase: the IBVS holds (too few rows); the supervisor stops."""
    sup, simulator, context = supervisor_in_draw()
    sup.GetInputPort("feature_valid").FixValue(context, [1.0, 0.0])
    sup.GetInputPort("ibvs_status").FixValue(context, [3.0, np.nan, np.nan, 2.0])
    simulator.AdvanceTo(context.get_time() + 7 / 15)
    assert sup.phase_name(context) == "transport", "7 samples of holding are tolerated"
    simulator.AdvanceTo(context.get_time() + 2 / 15)
    assert sup.phase_name(context) == "safety_stop" and "visual servo holding" in sup.log[-1][2], sup.log
    assert sup.GetOutputPort("force_mode").Eval(context)[0] == 3.0, "the force loop retracts"


def short_drawing_scenario(**faults):
    """The default scenario with two dots 5 cm apart (about 12 s of simulation) and the given faults."""
    from vfdrake.scenario import BoardDot
    s = load_scenario()
    s = dc.replace(s, whiteboard=dc.replace(s.whiteboard, dots=[BoardDot(-0.09, 0.06), BoardDot(-0.04, 0.06)]))
    return dc.replace(s, faults=dc.replace(s.faults, **faults))


def true_normal_force(draw, context):
    log = draw.loggers["truth_force_W"].FindLog(context)
    return log.sample_times(), log.data().T @ draw.station.X_WBoard[:3, 2]


def drawing_window(draw, context):
    from vfdrake.systems.drawing import DRAW_PHASES
    log = draw.loggers["phase"].FindLog(context)
    t = log.sample_times()[log.data()[0] == DRAW_PHASES.index("draw")]
    return t[0], t[-1]


@pytest.mark.slow
def test_dropped_frames_a_delayed_camera_and_force_spikes_carry_on():
    """Carry on: 20 % dropped frames in both cameras (the Kalman coasts), camera 2 two frame
    periods late, and 100 N x 1 ms F/T spikes twice a second along the pen axis."""
    from vfdrake.diagrams.draw import run_draw
    s = short_drawing_scenario(frame_drop_probability=[0.2, 0.2], camera_delay_s=2 / 30, ft_spike_rate_per_s=2.0,
                               ft_spike_magnitude_N=100.0, ft_fault_axis_S=[1.0, 0.0, 0.0])
    metrics, draw, context = run_draw(s, ideal_calibration(s), sim_seconds=13.0)
    assert metrics["draw_phase"] == "done", metrics["draw_log"]
    t0, t1 = drawing_window(draw, context)
    valid = draw.loggers["valid"].FindLog(context)
    during = (valid.sample_times() > t0) & (valid.sample_times() < t1)
    missed = 1.0 - valid.data()[:, during].mean(axis=1)
    assert np.all((missed > 0.08) & (missed < 0.35)), f"the drops happened ({missed}) and only they were missed"
    force = draw.loggers["force"].FindLog(context)
    t, F = true_normal_force(draw, context)
    F_true_at = np.interp(force.sample_times(), t, F)
    measured_excess = force.data()[0] - F_true_at
    spikes = (force.sample_times() > t0) & (force.sample_times() < t1) & (np.abs(measured_excess) > 1.0)
    assert spikes.sum() >= 1, "the spikes reached the force loop"
    assert metrics["force_rms_error_N"] < 0.35 and metrics["contact_lost_s"] == 0.0, metrics
    assert metrics["force_max_N"] < 4.0, metrics
    assert metrics["dot_error_max_mm"] < 2.0 and metrics["line_deviation_max_mm"] < 2.0, metrics


@pytest.mark.slow
def test_a_blinded_camera_and_a_drifting_force_sensor_degrade_without_acting_on_garbage():
    """Degrade: camera 2 saturated white for 1 s while drawing (camera 1 alone keeps the
    plane-constrained servo going; camera 2's track is not re-acquired), and a 0.5 N/s F/T drift
    along the pen axis from t = 7 s (the true force grows by drift x time; stays below the limit)."""
    from vfdrake.diagrams.draw import run_draw
    drift, t_drift = 0.5, 7.0
    s = short_drawing_scenario(blinded_camera="camera2", blind_start_s=7.0, blind_duration_s=1.0,
                               ft_drift_N_per_s=drift, ft_drift_start_s=t_drift, ft_fault_axis_S=[1.0, 0.0, 0.0])
    metrics, draw, context = run_draw(s, ideal_calibration(s), sim_seconds=13.0)
    assert metrics["draw_phase"] == "done", metrics["draw_log"]
    t0, t1 = drawing_window(draw, context)
    assert t0 < 7.0 and t1 > 8.5, f"the blinding fell inside the drawing ({t0:.2f}-{t1:.2f} s)"
    valid = draw.loggers["valid"].FindLog(context)
    tv, v = valid.sample_times(), valid.data()
    # (the logger samples the tracker before its update at the same time: one sample later)
    blind = (tv > 7.0 + 1 / 15 + 1e-3) & (tv < 8.0)
    assert np.all(v[1, blind] == 0.0), "no feature is measured in a saturated image"
    assert np.all(v[0, (tv > t0) & (tv < t1)] == 1.0), "camera 1 keeps tracking"
    assert np.all(v[1, (tv > 8.2) & (tv < t1)] == 0.0), "camera 2's lost track is not re-acquired: camera 1 alone"
    t, F = true_normal_force(draw, context)
    for a in (7.5, 8.5, t1 - 0.5):
        window = (t >= a) & (t < a + 0.4)
        expected = 2.0 + drift * (a + 0.2 - t_drift)
        assert F[window].mean() == pytest.approx(expected, abs=0.35), \
            f"true force at {a:.1f} s: F_r + drift x time since the drift began"
    assert metrics["force_max_N"] < 15.0 and metrics["contact_lost_s"] == 0.0, metrics
    assert metrics["dot_error_max_mm"] < 2.0 and metrics["line_deviation_max_mm"] < 5.0, metrics


@pytest.mark.slow
def test_a_pen_slipping_in_the_gripper_while_drawing_carries_on():
    """Carry on: a 52 N x 20 ms pull on the pen slips it ~2 mm toward its tip in the gripper;
    the force loop re-finds 2 N and the camera, tracking the pen's own marker, still ends on the dot."""
    from vfdrake.diagrams.draw import run_draw
    s = short_drawing_scenario(pen_slip_force_N=52.0, pen_slip_time_s=8.0, pen_slip_duration_s=0.02)
    metrics, draw, context = run_draw(s, ideal_calibration(s), sim_seconds=13.0)
    assert metrics["draw_phase"] == "done", metrics["draw_log"]

    def pen_in_gripper(time):
        _, poses = min(draw.recorder.samples, key=lambda sample: abs(sample[0] - time))
        return np.linalg.inv(poses["gripper_base"]) @ poses["pen_body"]

    before, after = pen_in_gripper(7.9), pen_in_gripper(9.0)
    slip = (after[:3, 3] - before[:3, 3]) @ before[:3, 0]
    assert 0.001 < slip < 0.01, f"the pen slipped {slip * 1000:.2f} mm along its axis (measured: 2.2 mm)"
    t, F = true_normal_force(draw, context)
    _, t1 = drawing_window(draw, context)
    settled = (t > 9.0) & (t < t1)
    assert abs(F[settled].mean() - 2.0) < 0.3, f"2 N re-found after the slip: {F[settled].mean():.2f} N"
    assert metrics["force_max_N"] < 15.0 and metrics["contact_lost_s"] == 0.0, metrics
    assert metrics["dot_error_max_mm"] < 2.0, metrics


def test_reorient_goes_up_turns_the_pen_high_and_comes_down_to_the_ready_pose():
    from vfdrake.diagrams.draw import ready_configuration, reorient_waypoints
    from vfdrake.station import build_station
    s = load_scenario()
    station = build_station(dc.replace(s, pen=dc.replace(s.pen, start="gripper")), cameras=False)
    kin = station.kinematics
    # The end of a grasp: gripper pointing down 0.2 m above the table, wrist far from the drawing pose.
    q_grasp = np.radians([7.8, 15.5, 7.5, 0.0, 67.0, 3.1])
    q_ready = ready_configuration(station, q_reference=q_grasp)
    W = reorient_waypoints(station, q_grasp, q_ready, clearance_m=0.15)
    assert W.shape == (3, 6) and np.allclose(W[-1], q_ready)
    z_grasp, z_ready = kin.fk_tool(q_grasp)[2, 3], kin.fk_tool(q_ready)[2, 3]
    for q in W[:2]:
        assert kin.fk_tool(q)[2, 3] == pytest.approx(max(z_grasp, z_ready) + 0.15, abs=1e-6)
    assert np.allclose(kin.fk_tool(W[0])[:3, :3], kin.fk_tool(q_grasp)[:3, :3]), "the lift keeps the grasp orientation"
    assert np.allclose(kin.fk_tool(W[1])[:3, :3], kin.fk_tool(q_ready)[:3, :3]), "the pen is turned high up"


def test_supervisor_walks_the_reorient_waypoints_in_order():
    sup = DrawSupervisor(1 / 15)
    context = sup.CreateDefaultContext()
    W = np.array([[0.1] * 6, [0.2] * 6, [0.3] * 6])
    sup.set_reorient(context, W)
    for port, value in (("contact_force", [0.0]), ("feature_positions", [0.0] * 4), ("feature_valid", [1, 1]),
                        ("ibvs_status", [0, 0, 0, 0])):
        sup.GetInputPort(port).FixValue(context, value)
    reached = []
    for q in W:
        sup.GetInputPort("joint_position_measured").FixValue(context, q)
        reached.append(sup.GetOutputPort("joint_waypoint").Eval(context)[1:].copy())
        state = sup.EvalUniquePeriodicDiscreteUpdate(context)
        for i in range(state.num_groups()):
            context.SetDiscreteState(i, state.get_vector(i).CopyToVector())
    assert np.allclose(reached, W), "waypoints must be commanded one after another"
    assert sup.phase_name(context) == "ready"
    with pytest.raises(ValueError, match="waypoints"):
        sup.set_reorient(context, np.zeros((5, 6)))


def test_a_segment_that_stalls_close_to_its_dot_is_accepted_and_logged():
    sup, simulator, context = supervisor_in_draw()
    # Jump to drawing segment 1 (approach done), with an image error stuck at 0.5 px (a residual
    # the plane-constrained servo cannot remove).
    x = context.get_discrete_state(sup._state).get_value().copy()
    from vfdrake.systems.drawing import DRAW_PHASES
    x[0], x[1], x[2] = DRAW_PHASES.index("draw"), 1, context.get_time()
    context.SetDiscreteState(sup._state, x)
    sup.GetInputPort("ibvs_status").FixValue(context, [0.0, 10.0, 0.5, 3.0])
    t0 = context.get_time()
    simulator.AdvanceTo(t0 + 1.5)
    assert sup.phase_name(context) == "draw", "no stall before stall_seconds"
    simulator.AdvanceTo(t0 + 3.0)
    assert context.get_discrete_state(sup._state).get_value()[1] == 2, f"next segment expected: {sup.log[-3:]}"
    assert "as close as the plane-constrained servo gets" in sup.log[-1][2]
    # A large stuck error is not accepted (it would be a real failure: the timeout stops it).
    sup2, sim2, ctx2 = supervisor_in_draw()
    x = ctx2.get_discrete_state(sup2._state).get_value().copy()
    x[0], x[1], x[2] = DRAW_PHASES.index("draw"), 1, ctx2.get_time()
    ctx2.SetDiscreteState(sup2._state, x)
    sup2.GetInputPort("ibvs_status").FixValue(ctx2, [0.0, 10.0, 3.0, 3.0])
    sim2.AdvanceTo(ctx2.get_time() + 5.0)
    assert sup2.phase_name(ctx2) == "draw"


def test_first_target_outside_the_images_is_found_with_the_tracking_margin():
    from vfdrake.diagrams.draw import first_target_outside_images
    inside = [[100, 100, 120, 100], [150, 120, 170, 118]]
    assert first_target_outside_images(inside, 320, 240) is None
    assert first_target_outside_images(inside + [[174.6, -8.4, 216.8, -10.6]], 320, 240) == 2
    assert first_target_outside_images([[5.0, 100, 120, 100]] + inside, 320, 240) == 0, "within the margin"
    assert first_target_outside_images([[np.nan, 100, 120, 100]], 320, 240) == 0
