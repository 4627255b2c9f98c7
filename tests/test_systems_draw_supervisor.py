"""The drawing supervisor: its state machine driven through its phases with FixValue inputs."""
import numpy as np
import pytest
from pydrake.systems.analysis import Simulator

from vfdrake.systems.draw_supervisor import DRAW_PHASES, DrawSupervisor
from vfdrake.systems.drawing_planner import unpack_drawing_plan

H = 1 / 15
MAX = 16
TARGETS = np.array([[100.0, 100.0, 120.0, 100.0], [110.0, 100.0, 130.0, 100.0], [120.0, 100.0, 140.0, 100.0]])


def plan_vector(plan_id, targets=TARGETS, dots_uv=None, marker_offset=(0.0, 0.0, 0.0), tip_radius=0.0):
    """A ``drawing_plan`` input value (the planner's output layout)."""
    x = np.full(2 + 8 * MAX + 4, np.nan)
    x[0], x[1] = plan_id, len(targets)
    x[2:2 + targets.size] = np.asarray(targets).ravel()
    start = 2 + 4 * MAX
    if dots_uv is not None:
        x[start:start + np.size(dots_uv)] = np.asarray(dots_uv).ravel()
    x[start + 4 * MAX:start + 4 * MAX + 3] = marker_offset
    x[start + 4 * MAX + 3] = tip_radius
    return x


def test_plan_vector_round_trips_through_the_planners_layout():
    plan_id, targets, dots_uv, offset, radius = unpack_drawing_plan(plan_vector(3, dots_uv=TARGETS[1:],
                                                                                 tip_radius=0.005), MAX)
    assert plan_id == 3 and np.array_equal(targets, TARGETS) and np.array_equal(dots_uv, TARGETS[1:])
    assert radius == 0.005 and np.array_equal(offset, np.zeros(3))


def fix_inputs(sup, context, F=2.0, valid=(1.0, 1.0), status=(0.0, 10.0, 5.0, 3.0), plan=None):
    sup.GetInputPort("contact_force").FixValue(context, [F])
    sup.GetInputPort("feature_positions").FixValue(context, TARGETS[0])
    sup.GetInputPort("feature_valid").FixValue(context, list(valid))
    sup.GetInputPort("ibvs_status").FixValue(context, list(status))
    sup.GetInputPort("joint_position_measured").FixValue(context, np.zeros(6))
    sup.GetInputPort("plane_estimate").FixValue(context, [0.0, 0.0, 0.8])
    sup.GetInputPort("plane_covariance").FixValue(context, np.eye(3).ravel() * 1e-6)
    sup.GetInputPort("drawing_plan").FixValue(context, plan_vector(1) if plan is None else plan)


def in_transport(sup, plan=None):
    """(simulator, context) of ``sup`` started at its ready pose, past the detection and the tare."""
    simulator = Simulator(sup)
    context = simulator.get_mutable_context()
    fix_inputs(sup, context, F=0.0, plan=plan)                      # free air
    simulator.AdvanceTo(1.0 + 0.5 * H)                              # between two samples
    assert sup.phase_name(context) == "transport", sup.messages(context)
    return simulator, context


def supervisor_in_transport(**kwargs):
    """A supervisor in transport (see :func:`in_transport`)."""
    sup = DrawSupervisor(H, force_limit=15.0, **kwargs)
    return (sup, *in_transport(sup))


def last_message(sup, context):
    return sup.messages(context)[-1][2]


def step(simulator, context, samples=1):
    simulator.AdvanceTo(context.get_time() + samples * H)


def test_it_waits_for_start_then_detects_tares_and_transports():
    sup = DrawSupervisor(H)
    simulator = Simulator(sup)
    context = simulator.get_mutable_context()
    fix_inputs(sup, context, plan=plan_vector(0))          # no plan answered yet
    sup.GetInputPort("start").FixValue(context, [0.0])
    simulator.AdvanceTo(1.0)
    assert sup.phase_name(context) == "wait" and sup.GetOutputPort("detect_request").Eval(context)[0] == 0
    sup.GetInputPort("start").FixValue(context, [1.0])
    simulator.AdvanceTo(1.0 + 0.3 + 1.5 * H)
    assert sup.phase_name(context) == "detect", sup.messages(context)
    request = sup.GetOutputPort("detect_request").Eval(context)[0]
    assert request == 1, "one detection requested after the ready pose settled"
    simulator.AdvanceTo(context.get_time() + 1.0)
    assert sup.phase_name(context) == "detect", "it waits for the planner's answer to its request"
    sup.GetInputPort("drawing_plan").FixValue(context, plan_vector(1))
    step(simulator, context)
    assert sup.phase_name(context) == "tare" and "2 dot(s) planned" in last_message(sup, context)
    step(simulator, context)
    assert sup.GetOutputPort("ft_tare_request").Eval(context)[0] == 1.0, "tare requested at rest"
    simulator.AdvanceTo(context.get_time() + 0.55)
    assert sup.phase_name(context) == "transport"
    assert np.array_equal(sup.GetOutputPort("feature_reference").Eval(context), TARGETS[0]), "hover target first"
    assert sup.GetOutputPort("servo_mode").Eval(context)[0] == 3.0


def test_nothing_to_draw_stops_safely_and_says_why():
    sup = DrawSupervisor(H)
    simulator = Simulator(sup)
    context = simulator.get_mutable_context()
    fix_inputs(sup, context, plan=plan_vector(1, targets=np.zeros((0, 4))))
    simulator.AdvanceTo(1.0)
    assert sup.phase_name(context) == "safety_stop" and "nothing to draw" in last_message(sup, context)


def test_supervisor_stops_and_retracts_above_the_force_limit():
    sup, simulator, context = supervisor_in_transport()
    sup.GetInputPort("contact_force").FixValue(context, [16.0])
    simulator.AdvanceTo(context.get_time() + 0.2)
    assert sup.phase_name(context) == "safety_stop"
    assert "above the 15 N limit" in last_message(sup, context)
    assert sup.GetOutputPort("force_mode").Eval(context)[0] == 3.0, "the force law retracts"
    assert sup.GetOutputPort("servo_mode").Eval(context)[0] == 0.0, "the visual servo holds"


def test_supervisor_stops_on_a_lost_pen_after_lost_samples():
    sup, simulator, context = supervisor_in_transport(lost_samples=5)
    sup.GetInputPort("feature_valid").FixValue(context, [0.0, 0.0])
    step(simulator, context, 4)
    assert sup.phase_name(context) == "transport", "4 lost samples are tolerated"
    step(simulator, context)
    assert sup.phase_name(context) == "safety_stop" and "lost in both cameras for 5 samples" in last_message(
        sup, context)


def test_the_guarded_approach_needs_two_samples_above_the_contact_threshold():
    sup, simulator, context = supervisor_in_transport()
    sup.GetInputPort("contact_force").FixValue(context, [0.0])
    sup.GetInputPort("ibvs_status").FixValue(context, [0.0, 10.0, 0.1, 3.0])   # above the first dot
    simulator.AdvanceTo(context.get_time() + 1.0)
    assert sup.phase_name(context) == "approach", sup.messages(context)
    sup.GetInputPort("contact_force").FixValue(context, [0.6])                # one noisy sample in the air
    step(simulator, context)
    sup.GetInputPort("contact_force").FixValue(context, [0.1])
    simulator.AdvanceTo(context.get_time() + 0.5 + 0.5 * H)                  # between two samples
    assert sup.phase_name(context) == "approach", f"one sample above 0.5 N declared contact: {last_message(sup, context)}"
    sup.GetInputPort("contact_force").FixValue(context, [0.6])
    first = np.ceil(context.get_time() * 15 - 1e-9) / 15                     # the next sample instant
    step(simulator, context, 2)
    assert sup.phase_name(context) == "draw" and "2 samples" in last_message(sup, context)
    assert sup.first_contact_time(context) == pytest.approx(first, abs=1e-9), \
        "the first contact time is that of the first sample above the threshold"
    assert sup.GetOutputPort("estimator_enable").Eval(context)[0] == 2.0, "RLS with look-ahead rows while drawing"


def into_draw(sup, simulator, context):
    """From transport: above the first dot, a guarded approach, contact: drawing segment 1."""
    sup.GetInputPort("ibvs_status").FixValue(context, [0.0, 10.0, 0.1, 3.0])
    sup.GetInputPort("contact_force").FixValue(context, [0.0])
    simulator.AdvanceTo(context.get_time() + 1.0)
    sup.GetInputPort("contact_force").FixValue(context, [2.0])
    sup.GetInputPort("ibvs_status").FixValue(context, [0.0, 10.0, 5.0, 3.0])
    step(simulator, context, 2)
    assert sup.phase_name(context) == "draw", sup.messages(context)


def in_draw(**kwargs):
    sup, simulator, context = supervisor_in_transport(**kwargs)
    into_draw(sup, simulator, context)
    return sup, simulator, context


def test_a_single_force_spike_above_the_limit_does_not_stop_two_samples_do():
    """15 N limit: one sample at 25 N (a spike) is tolerated, two at 16 N or one above 30 N stop."""
    sup, simulator, context = supervisor_in_transport()
    sup.GetInputPort("contact_force").FixValue(context, [25.0])     # one controller sample
    step(simulator, context)
    sup.GetInputPort("contact_force").FixValue(context, [2.0])
    simulator.AdvanceTo(context.get_time() + 0.5)
    assert sup.phase_name(context) == "transport", f"a single-sample spike stopped the task: {last_message(sup, context)}"
    sup.GetInputPort("contact_force").FixValue(context, [16.0])
    step(simulator, context, 2)
    assert sup.phase_name(context) == "safety_stop" and "for 2 samples" in last_message(sup, context)
    sup, simulator, context = supervisor_in_transport()
    sup.GetInputPort("contact_force").FixValue(context, [31.0])
    step(simulator, context)
    assert sup.phase_name(context) == "safety_stop" and "hard 30 N limit" in last_message(sup, context)


def test_a_visual_servo_holding_for_lost_samples_stops_safely():
    """One camera lost in a 3-DOF phase: the IBVS holds (too few rows); the supervisor stops."""
    sup, simulator, context = supervisor_in_transport()
    sup.GetInputPort("feature_valid").FixValue(context, [1.0, 0.0])
    sup.GetInputPort("ibvs_status").FixValue(context, [3.0, np.nan, np.nan, 2.0])
    step(simulator, context, 7)
    assert sup.phase_name(context) == "transport", "7 samples of holding are tolerated"
    step(simulator, context, 2)
    assert sup.phase_name(context) == "safety_stop" and "visual servo holding" in last_message(sup, context)
    assert sup.GetOutputPort("force_mode").Eval(context)[0] == 3.0, "the force law retracts"


def test_the_phase_timeout_stops_and_names_the_phase():
    sup, simulator, context = supervisor_in_transport(timeout_s=3.0)
    start = context.get_time()
    simulator.AdvanceTo(start + 2.5)
    assert sup.phase_name(context) == "transport", "no stop before the timeout"
    simulator.AdvanceTo(start + 3.2)
    assert sup.phase_name(context) == "safety_stop"
    assert "transport took longer than 3 s" in last_message(sup, context), sup.messages(context)


def test_contact_loss_is_logged_after_exactly_loss_samples_and_its_end_too():
    sup, simulator, context = in_draw(loss_samples=3)
    sup.GetInputPort("contact_force").FixValue(context, [0.05])
    step(simulator, context, 2)
    assert sup.contact_losses(context) == 0, "2 samples below 0.1 N are not a loss"
    sup.GetInputPort("contact_force").FixValue(context, [2.0])
    step(simulator, context)
    sup.GetInputPort("contact_force").FixValue(context, [0.05])
    step(simulator, context, 3)
    assert sup.contact_losses(context) == 1, "the third sample in a row below 0.1 N is a loss"
    assert "contact lost (0.05 N for 3 samples)" in last_message(sup, context)
    assert sup.phase_name(context) == "draw", "the force law brings the pen back: no stop"
    step(simulator, context, 5)
    assert sup.contact_losses(context) == 1, "one loss, logged once"
    assert sup.GetOutputPort("estimator_enable").Eval(context)[0] == 0.0, "no plane rows with the pen in the air"
    sup.GetInputPort("contact_force").FixValue(context, [0.7])
    step(simulator, context)
    assert "contact regained at 0.70 N" in last_message(sup, context)
    assert sup.GetOutputPort("estimator_enable").Eval(context)[0] == 2.0, "the rows resume with the contact"


def approach_after_noise(noise_std, seed=0, transient=0.0, transport_seconds=3.0, **kwargs):
    """A supervisor that has read white force noise of ``noise_std`` (N, seeded) in free air,
    from the tare (plus ``transient`` N on its first sample, the filter's untared start) through
    ``transport_seconds`` of transport, now in the guarded approach; (sup, simulator, context)."""
    rng = np.random.default_rng(seed)
    sup = DrawSupervisor(H, **kwargs)
    simulator = Simulator(sup)
    context = simulator.get_mutable_context()
    fix_inputs(sup, context, F=0.0)
    simulator.AdvanceTo(0.4 + 0.5 * H)
    assert sup.phase_name(context) == "tare", sup.messages(context)
    sup.GetInputPort("contact_force").FixValue(context, [transient])
    step(simulator, context)
    t_end = context.get_time() + 0.5 + transport_seconds
    while context.get_time() < t_end:
        sup.GetInputPort("contact_force").FixValue(context, [rng.normal(0.0, noise_std)])
        step(simulator, context)
    sup.GetInputPort("ibvs_status").FixValue(context, [0.0, 10.0, 0.1, 3.0])     # above the first dot
    while sup.phase_name(context) == "transport":
        sup.GetInputPort("contact_force").FixValue(context, [rng.normal(0.0, noise_std)])
        step(simulator, context)
    assert sup.phase_name(context) == "approach", sup.messages(context)
    return sup, simulator, context


def test_the_contact_threshold_adapts_to_the_noise_read_in_free_air():
    quiet = approach_after_noise(0.05)
    assert quiet[0].contact_threshold(quiet[2]) == 0.5, "a quiet sensor keeps contact_threshold"
    rms = []
    for seed in range(20):
        sup, simulator, context = approach_after_noise(0.25, seed)
        rms.append(sup.contact_threshold(context) / 4.0)
        assert f"contact threshold {sup.contact_threshold(context):.2f} N" in last_message(sup, context)
    # ~55 samples (the tare's second half, 3 s of transport and its settling): ~10 % scatter.
    assert np.mean(rms) == pytest.approx(0.25, rel=0.05), rms
    assert min(rms) > 0.2 and max(rms) < 0.3, rms
    noisy = approach_after_noise(0.25, transient=5.0)
    assert noisy[0].contact_threshold(noisy[2]) < 1.3, "the tare's first half (the filter's transient) is skipped"
    capped = approach_after_noise(1.0, max_contact_threshold=1.5)
    assert capped[0].contact_threshold(capped[2]) == 1.5


def test_the_guarded_approach_uses_the_adapted_threshold():
    sup, simulator, context = approach_after_noise(0.25, seed=1)
    threshold = sup.contact_threshold(context)
    assert threshold > 0.8, threshold
    sup.GetInputPort("contact_force").FixValue(context, [0.75])       # above 0.5 N, within the noise
    step(simulator, context, 4)
    assert sup.phase_name(context) == "approach", f"noise declared contact: {last_message(sup, context)}"
    sup.GetInputPort("contact_force").FixValue(context, [threshold + 0.1])
    step(simulator, context, 2)
    assert sup.phase_name(context) == "draw" and f"above {threshold:.2f} N" in last_message(sup, context)


def test_a_segment_that_stalls_close_to_its_dot_is_accepted_and_logged():
    sup, simulator, context = in_draw()
    # An image error stuck at 0.5 px (a residual the plane-constrained servo cannot remove).
    sup.GetInputPort("ibvs_status").FixValue(context, [0.0, 10.0, 0.5, 3.0])
    t0 = context.get_time()
    simulator.AdvanceTo(t0 + 1.5)
    assert sup.GetOutputPort("phase").Eval(context)[1] == 2, "no stall before stall_seconds"
    simulator.AdvanceTo(t0 + 3.0)
    assert sup.phase_name(context) == "lift", sup.messages(context)
    assert "as close as the plane-constrained servo gets" in last_message(sup, context)
    # A large stuck error is not accepted (a real failure: stuck_seconds or the timeout stop it).
    sup2, sim2, ctx2 = in_draw()
    sup2.GetInputPort("ibvs_status").FixValue(ctx2, [0.0, 10.0, 3.0, 3.0])
    sim2.AdvanceTo(ctx2.get_time() + 5.0)
    assert sup2.phase_name(ctx2) == "draw"


def test_segments_end_on_the_image_error_then_lift_and_done():
    sup, simulator, context = in_draw()
    assert sup.GetOutputPort("phase").Eval(context)[1] == 2, "with a hover target and two dots: segment to target 2"
    sup.GetInputPort("ibvs_status").FixValue(context, [0.0, 10.0, 0.1, 3.0])
    step(simulator, context, 3)
    assert sup.phase_name(context) == "lift" and "last dot reached" in last_message(sup, context)
    simulator.AdvanceTo(context.get_time() + 1.7)
    assert sup.phase_name(context) == "done"


def test_feature_reference_follows_the_plane_estimate_in_one_context():
    """The reference on the estimated plane depends on the plane input (no stale cache)."""
    from vfdrake.camera import make_K, project_points
    from vfdrake.geometry import make_pose
    K = make_K(800.0, 800.0, 160.0, 120.0)
    R = np.array([[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]])      # looking straight down
    calibration = {"K1": K, "K2": K, "X_BC1": make_pose(R, [-0.1, 0.0, 2.0]), "X_BC2": make_pose(R, [0.1, 0.0, 2.0])}
    dot = np.array([[0.0, 0.05, 0.8]])
    dots_uv = np.hstack([project_points(K, calibration["X_BC1"], dot), project_points(K, calibration["X_BC2"], dot)])
    sup = DrawSupervisor(H, calibration=calibration)
    simulator, context = in_transport(sup, plan=plan_vector(1, targets=TARGETS[:2], dots_uv=dots_uv))
    into_draw(sup, simulator, context)
    references = []
    for p4 in (0.80, 0.75):
        sup.GetInputPort("plane_estimate").FixValue(context, [0.0, 0.0, p4])
        references.append(sup.GetOutputPort("feature_reference").Eval(context).copy())
    assert np.abs(references[0] - references[1]).max() > 1.0, \
        f"planes at 0.80 m and 0.75 m must give different references: {references}"
    expected = np.hstack([project_points(K, calibration["X_BC1"], [[0.0, 0.05, 0.75]]),
                          project_points(K, calibration["X_BC2"], [[0.0, 0.05, 0.75]])])[0]
    assert np.abs(references[1] - expected).max() < np.abs(references[0] - expected).max(), \
        "the 0.75 m plane pulls the dot's reference toward its image on that plane"


def test_supervisor_walks_the_reorient_waypoints_in_order():
    from vfdrake.control.drawing_plan import reorient_waypoints
    from vfdrake.station import tool_kinematics
    from vfdrake.tool_geometry import R_WG_drawing, tool_pose_for_tip
    kin = tool_kinematics()
    q_grasp = np.radians([7.8, 15.5, 7.5, 0.0, 67.0, 3.1])
    X_ready = tool_pose_for_tip([0.95, 0.0, 0.9], R_WG_drawing())
    sup = DrawSupervisor(H, kinematics=kin, ready_pose=X_ready)
    context = sup.CreateDefaultContext()
    fix_inputs(sup, context)
    sup.GetInputPort("joint_position_measured").FixValue(context, q_grasp)
    W = reorient_waypoints(kin, q_grasp, kin.ik(X_ready, q_grasp))
    reached = []

    def update():
        state = sup.EvalUniquePeriodicDiscreteUpdate(context)
        for i in range(state.num_groups()):
            context.SetDiscreteState(i, state.get_vector(i).CopyToVector())

    update()
    assert sup.phase_name(context) == "reorient" and "3 joint waypoint(s)" in sup.messages(context)[-1][2]
    for q in W:
        waypoint = sup.GetOutputPort("joint_waypoint").Eval(context)
        assert waypoint[0] == 1.0, "the waypoint is active while reorienting"
        reached.append(waypoint[1:].copy())
        sup.GetInputPort("joint_position_measured").FixValue(context, q)
        update()
    assert np.allclose(reached, W), "waypoints must be commanded one after another"
    assert sup.phase_name(context) == "ready" and sup.GetOutputPort("joint_waypoint").Eval(context)[0] == 0.0


def test_a_segment_stuck_above_the_stall_limit_stops_after_stuck_seconds_not_at_the_timeout():
    """Sweep seed 4265 at c95737b: the servo settled at 1.7 px RMS (a camera's track on the wrong
    blob) and the segment waited for the 40 s timeout. No progress for stuck_seconds (6 s) above
    stall_px (1 px) is a stuck segment: stop then; an error still falling is not."""
    sup, simulator, context = in_draw()
    sup.GetInputPort("ibvs_status").FixValue(context, [0.0, 10.0, 1.7, 3.0])
    t0 = context.get_time()
    simulator.AdvanceTo(t0 + 5.9)
    assert sup.phase_name(context) == "draw", "no stop before stuck_seconds"
    simulator.AdvanceTo(t0 + 6.2)
    assert sup.phase_name(context) == "safety_stop", sup.messages(context)
    assert "dot 2 not reached: the servo settled at |e| 1.70 px" in last_message(sup, context)
    assert "no progress for 6.0 s" in last_message(sup, context)
    # Slow but steady progress (5 % every 1.5 s) keeps the segment going.
    sup2, sim2, ctx2 = in_draw()
    error, t0 = 8.0, ctx2.get_time()
    while ctx2.get_time() < t0 + 15.0:
        sup2.GetInputPort("ibvs_status").FixValue(ctx2, [0.0, 10.0, error, 3.0])
        sim2.AdvanceTo(ctx2.get_time() + 1.5)
        error *= 0.94
    assert sup2.phase_name(ctx2) == "draw", sup2.messages(ctx2)
    # stuck_seconds = inf: only the timeout ends it.
    sup3, sim3, ctx3 = in_draw(stuck_seconds=np.inf, timeout_s=10.0)
    sup3.GetInputPort("ibvs_status").FixValue(ctx3, [0.0, 10.0, 1.7, 3.0])
    sim3.AdvanceTo(ctx3.get_time() + 9.0)
    assert sup3.phase_name(ctx3) == "draw"
    sim3.AdvanceTo(ctx3.get_time() + 1.5)
    assert "draw took longer than 10 s" in last_message(sup3, ctx3)
