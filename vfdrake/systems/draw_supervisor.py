"""The drawing supervisor (thesis 3.3): a state machine in the Context that sequences the drawing.

Phases (:data:`DRAW_PHASES`): ``wait`` (until ``start``) -> ``reorient`` (joint-space moves that
turn the held pen toward the board, :func:`vfdrake.control.drawing_plan.reorient_waypoints`;
skipped when the arm is already at the ready pose) -> ``ready`` (settle, fresh frames) ->
``detect`` (request the board-dot detection, take the plan) -> ``tare`` (F/T tare at rest) ->
``transport`` (3-DOF servo above the first dot) -> ``approach`` (guarded move until contact)
-> ``draw`` (one segment per dot: plane-constrained servo + force control, eq. 2.49) ->
``lift`` -> ``done``; ``safety_stop`` (force limit, lost pen, servo holding, a segment stuck
short of its dot, timeout, nothing to draw: stop and retract).

The supervisor does not compute control: it chooses the IBVS and force-law modes and the image
reference per phase, asks for the detection, enables the plane estimator and the tare, and
owns the safety stop. Its whole state, the event log included, is discrete state.
"""
from __future__ import annotations

import math

import numpy as np
from pydrake.systems.framework import LeafSystem

from ..control.drawing_plan import reorient_waypoints
from ..control.image_jacobian import StereoCameras
from ..control.plane_rls import plane_normal
from ..vision.triangulation import StereoTriangulator
from .drawing_planner import unpack_drawing_plan
from .events import EventLog

__all__ = ["DrawSupervisor", "DRAW_PHASES"]

DRAW_PHASES = ("wait", "reorient", "ready", "detect", "tare", "transport", "approach", "draw", "lift", "done",
               "safety_stop")
_P = {name: i for i, name in enumerate(DRAW_PHASES)}

# Event codes of the log.
(_E_START, _E_AT_READY, _E_READY, _E_DETECT, _E_PLAN, _E_NO_PLAN, _E_TARED, _E_ABOVE, _E_CONTACT, _E_DOT,
 _E_DOT_STALLED, _E_LAST, _E_LAST_STALLED, _E_DONE, _E_HARD, _E_LIMIT, _E_LOST, _E_HOLD, _E_TIMEOUT,
 _E_UNREACHABLE, _E_CONTACT_LOST, _E_CONTACT_BACK, _E_STUCK) = range(1, 24)


class DrawSupervisor(LeafSystem):
    """Sequences the drawing (see the module docstring).

    Parameters
    ----------
    period : float
        Controller period h, s.
    kinematics : vfdrake.kinematics.ArmKinematics, optional
        With the tool frame G; needed for ``reorient`` (IK of the ready pose).
    ready_pose : array_like, shape (4, 4), optional
        X_BG of the ready pose (the held pen pointing down, its tip at the taught ready point);
        None: no reorient (the drawing starts where the arm is).
    calibration : dict, optional
        ``K1``, ``K2``, ``X_BC1``, ``X_BC2``: with it the dot references are re-placed on the
        estimated plane every sample (see :meth:`_reference_on_plane`); None: the planned
        references as they are.
    max_targets : int
        Size of the plan (the planner's ``max_dots``).
    contact_threshold, loss_threshold : float
        N: contact is declared after ``contact_samples`` consecutive samples above the first
        (raised after the tare, see ``contact_noise_factor``); while drawing, ``loss_samples``
        consecutive samples below the second log a contact loss (the force law then brings the pen back: with F = 0 it presses at K_F F_r).
    force_limit, hard_force_limit, force_limit_samples
        Safety stop: above ``force_limit`` for ``force_limit_samples`` consecutive samples, or
        above ``hard_force_limit`` (default 2 x force_limit) once.
    segment_done_px, segment_done_samples, stall_seconds, stall_px
        A segment ends when the image error of the used rows stays below ``segment_done_px``
        for ``segment_done_samples`` samples, or is below ``stall_px`` and has not improved for
        ``stall_seconds`` (as close as the plane-constrained servo gets).
    contact_noise_factor, max_contact_threshold : float
        At the approach the contact threshold becomes max(contact_threshold,
        contact_noise_factor x the RMS of the force read in free air, from the tare's second
        half to the end of the transport), at most max_contact_threshold (N): the guarded
        approach adapts to the sensor it reads. The consecutive samples above it must not fall
        by more than 2 noise RMS from one to the next (a contact's force rises; a glitch's tail
        through the low-pass decays).
    stuck_seconds : float
        A segment whose image error is at or above ``stall_px`` and has not improved for this
        long stops safely (inf: only the timeout ends it). The servo has settled short of its
        dot, where no plane-constraint residual explains the error: sweep seed 4265 at
        c95737b (a camera's track on the wrong blob) sat still at 1.7 px for 32 s, from 27 s
        to the 40 s timeout; with 6 s it stops at 32.5 s. Normal segments never pause above
        1 px (the error falls 5 % in 0.03-0.2 s; no such pause of even 3 s in the drawings
        measured).
    transport_done_px, settle_seconds
        The transport ends after 3 samples below ``transport_done_px`` and ``settle_seconds``.
    timeout_s : float
        A phase (reorient, transport, approach, draw segment) longer than this stops safely.
    lost_samples : int
        Samples with the pen lost in both cameras (or the servo holding) before stopping.
    lift_seconds, tare_seconds, ready_seconds : float
        Durations of the lift, the tare and the settling before the detection, s.
    lookahead : bool
        Enable the plane estimator's look-ahead rows (eq. 2.51) while drawing.
    transport_speed, draw_speed : float
        The IBVS's translational speed limit in transport and in the other phases, m/s.

    Input ports
    -----------
    start (1, optional: > 0.5 starts; unconnected: starts at once), contact_force (1, N),
    feature_positions (4, px), feature_valid (2), ibvs_status (4), joint_position_measured (6),
    plane_estimate (3), plane_covariance (9), drawing_plan (from
    :class:`~vfdrake.systems.DrawingPlanner`).

    Output ports
    ------------
    servo_mode (1), feature_reference (4, px), lookahead_reference (4, px: while drawing, the
    current dot's references from its stereo images alone; NaN otherwise), force_mode (1),
    estimator_enable (1), ft_tare_request (1), speed_limit (1, m/s), joint_waypoint (7:
    [active, q]), detect_request (1: request id), phase (2: [phase index, segment index]).
    """

    #: Joint-space waypoints of the ``reorient`` phase at most.
    MAX_WAYPOINTS = 4

    def __init__(self, period, kinematics=None, ready_pose=None, calibration=None, max_targets=16,
                 contact_threshold=0.5, loss_threshold=0.1, loss_samples=3, force_limit=15.0, segment_done_px=0.25,
                 segment_done_samples=3, transport_done_px=1.0, timeout_s=40.0, lost_samples=8, lift_seconds=1.5,
                 lookahead=True, settle_seconds=0.4, transport_speed=0.08, draw_speed=0.02, force_limit_samples=2,
                 hard_force_limit=None, stall_seconds=2.0, stall_px=1.0, tare_seconds=0.5, contact_samples=2,
                 ready_seconds=0.3, reorient_clearance_m=0.15, stuck_seconds=6.0, contact_noise_factor=4.0,
                 max_contact_threshold=1.5):
        super().__init__()
        # The guarded approach declares contact after contact_samples consecutive samples above
        # contact_threshold: in free air the filtered F/T noise has a std of about 0.15 N (the
        # thesis's low signal-to-noise ratio), so single samples reach 0.5 N (a sweep trial went
        # into force control 2 s before touching the board); the board adds about 0.27 N per
        # sample at the approach speed, so the second sample costs little overshoot.
        self._contact_samples = max(1, int(contact_samples))
        # The contact threshold follows the sensor: from the tare's second half to the end of the
        # transport (the arm in free air) the supervisor takes the RMS of the force it reads, and
        # the approach's threshold is max(contact_threshold, contact_noise_factor x RMS), at most
        # max_contact_threshold. Read as the thesis did (the 125 Hz-filtered JR3 signal at the
        # control instant, 0.3 N of noise after the low-pass), a fixed 0.5 N declared contact in
        # free air (default scenario: "contact at 0.63 N" 1.2 s before touching, then a contact
        # loss and 0.34 N force RMS). The tare alone is too short to measure the noise: its 4-8
        # samples put the estimate anywhere between 0.5 and 1.5 times the true value.
        self._noise_factor = float(contact_noise_factor)
        self._max_contact = float(max_contact_threshold)
        # The tare averages the sensor over tare_seconds at rest: its error is a force bias for
        # the whole drawing. It reads the sensor's mean over each of its own periods (not the
        # controller's 125 Hz-filtered sample), so the tare is as good as the averaged read
        # (measured with the averaged read, 200 seeds: std 0.022 N over 0.5 s, 0.011 N over 2 s;
        # force RMS with 2 s against 0.5 s, seeds 0 / 1 / 2: 0.034 / 0.046 / 0.040 N against
        # 0.040 / 0.039 / 0.044 N: no consistent gain from a longer tare).
        self._tare_seconds = float(tare_seconds)
        # Force safety stop: above force_limit for force_limit_samples consecutive samples, or
        # above hard_force_limit (default 2 x force_limit) once. A spike shorter than one F/T
        # sample period (the controller reads every other 30 Hz sample) shows in one controller
        # sample only, so a glitch below the hard limit never stops the task; an impact (a board
        # shift reads ~43 N) still stops at once.
        self._limit_samples = max(1, int(force_limit_samples))
        self._hard_limit = 2.0 * float(force_limit) if hard_force_limit is None else float(hard_force_limit)
        self._stall_s, self._stall_px = float(stall_seconds), float(stall_px)
        self._stuck_s = float(stuck_seconds)
        self._h = float(period)
        self._max = int(max_targets)
        self._contact, self._loss, self._limit = float(contact_threshold), float(loss_threshold), float(force_limit)
        self._loss_samples = max(1, int(loss_samples))
        self._seg_px, self._seg_n, self._transport_px = float(segment_done_px), int(segment_done_samples), \
            float(transport_done_px)
        self._timeout, self._lost_samples, self._lift = float(timeout_s), int(lost_samples), float(lift_seconds)
        self._lookahead, self._settle = bool(lookahead), float(settle_seconds)
        self._ready_seconds, self._clearance = float(ready_seconds), float(reorient_clearance_m)
        self._speeds = (float(transport_speed), float(draw_speed))
        self._kin = kinematics
        self._ready_pose = None if ready_pose is None else np.asarray(ready_pose, float)
        if self._ready_pose is not None and kinematics is None:
            raise ValueError("DrawSupervisor: a ready_pose needs the kinematics (for its IK)")
        self._calibration = calibration
        # The calibration's cameras, checked and inverted once (the plane references re-use them
        # every drawing sample).
        self._triangulator = None if calibration is None else StereoTriangulator(
            calibration["K1"], calibration["X_BC1"], calibration["K2"], calibration["X_BC2"])
        self._cameras = None if calibration is None else StereoCameras(
            calibration["K1"], calibration["K2"], calibration["X_BC1"], calibration["X_BC2"])
        self._plane_std_floor = 5e-4      # m: the contact rows' own scatter (kinematics, spring)
        self.DeclareVectorInputPort("start", 1)
        self.DeclareVectorInputPort("contact_force", 1)
        self.DeclareVectorInputPort("feature_positions", 4)
        self.DeclareVectorInputPort("feature_valid", 2)
        self.DeclareVectorInputPort("ibvs_status", 4)
        self.DeclareVectorInputPort("joint_position_measured", 6)
        plane = self.DeclareVectorInputPort("plane_estimate", 3)
        covariance = self.DeclareVectorInputPort("plane_covariance", 9)
        self.DeclareVectorInputPort("drawing_plan", 2 + 8 * self._max + 4)
        # state: phase, segment, phase start, count, lost count, n_targets, first contact time,
        #        tare flag, detection request id, targets (4 * max), reorient waypoints (6 *
        #        MAX_WAYPOINTS, count, index), dot images (4 * max), marker offset (3), tip radius
        self._T0 = 9
        self._W0 = self._T0 + 4 * self._max
        self._G0 = self._W0 + 6 * self.MAX_WAYPOINTS + 2
        self._state = self.DeclareDiscreteState(np.concatenate([[0, 0, 0, 0, 0, 0, np.nan, 0, 0],
                                                                np.full(4 * self._max, np.nan),
                                                                np.zeros(6 * self.MAX_WAYPOINTS + 2),
                                                                np.full(4 * self._max + 4, np.nan)]))
        # [samples above the force limit, samples the visual servo has been holding,
        #  smallest image error of the segment, time it was reached, samples below the loss
        #  threshold, contact lost (0/1), contact losses so far, free-air force samples, their
        #  sum, their sum of squares, contact threshold in use, free-air force RMS, the last
        #  approach sample]
        self._counts = self.DeclareDiscreteState([0.0, 0.0, np.inf, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,
                                                  float(contact_threshold), 0.0, 0.0])
        self._events = EventLog(self, self._templates(), DRAW_PHASES)
        self.DeclarePeriodicDiscreteUpdateEvent(self._h, 0.0, self._update)
        tick = {self.xd_ticket()}
        self.DeclareVectorOutputPort("servo_mode", 1, self._calc_mode, prerequisites_of_calc=tick)
        # The dot references lie on the plane estimate: they depend on it, not only on the state.
        self.DeclareVectorOutputPort("feature_reference", 4, self._calc_reference, prerequisites_of_calc={
            self.xd_ticket(), self.input_port_ticket(plane.get_index()),
            self.input_port_ticket(covariance.get_index())})
        self.DeclareVectorOutputPort("lookahead_reference", 4, self._calc_lookahead_reference,
                                     prerequisites_of_calc=tick)
        self.DeclareVectorOutputPort("force_mode", 1, self._calc_force_mode, prerequisites_of_calc=tick)
        self.DeclareVectorOutputPort("estimator_enable", 1, self._calc_estimator, prerequisites_of_calc=tick)
        self.DeclareVectorOutputPort("ft_tare_request", 1, self._calc_tare, prerequisites_of_calc=tick)
        self.DeclareVectorOutputPort("speed_limit", 1, self._calc_speed, prerequisites_of_calc=tick)
        self.DeclareVectorOutputPort("joint_waypoint", 7, self._calc_waypoint, prerequisites_of_calc=tick)
        self.DeclareVectorOutputPort("detect_request", 1, lambda context, output: output.SetAtIndex(
            0, self._x(context)[8]), prerequisites_of_calc=tick)
        self.DeclareVectorOutputPort("phase", 2, self._calc_phase, prerequisites_of_calc=tick)
        # The input ports by name, looked up once (the callbacks run every control sample).
        self._input_ports = {self.get_input_port(i).get_name(): self.get_input_port(i)
                             for i in range(self.num_input_ports())}

    def _templates(self):
        limit, hard = self._limit, self._hard_limit
        stall = f"no progress for {self._stall_s:.1f} s: as close as the plane-constrained servo gets"
        return {
            _E_START: "drawing started: turning the pen toward the board through {a:.0f} joint waypoint(s)",
            _E_AT_READY: "drawing started at the ready pose",
            _E_READY: "ready pose reached: settling before the board-dot detection",
            _E_DETECT: "detecting the board dots (request {a:.0f})",
            _E_PLAN: "{a:.0f} dot(s) planned: taring the F/T sensor at rest",
            _E_NO_PLAN: "nothing to draw ({a:.0f} dot(s) planned from the detection): stop",
            _E_TARED: "F/T sensor tared at rest",
            _E_ABOVE: "above the first dot (|e| {a:.2f} px): guarded approach, contact threshold {b:.2f} N "
                      "(from the force noise read in free air)",
            _E_CONTACT: "contact at {a:.2f} N (" + f"{self._contact_samples}" + " samples above {b:.2f} N): drawing segment 1",
            _E_DOT: "dot {a:.0f} reached (|e| {b:.2f} px): segment {a:.0f}",
            _E_DOT_STALLED: "dot {a:.0f} reached (|e| {b:.2f} px, " + stall + "): segment {a:.0f}",
            _E_LAST: "last dot reached (|e| {b:.2f} px): lift",
            _E_LAST_STALLED: "last dot reached (|e| {b:.2f} px, " + stall + "): lift",
            _E_DONE: "lifted: done",
            _E_HARD: "force {a:.1f} N above the hard " + f"{hard:.0f} N limit: stop and retract",
            _E_LIMIT: "force {a:.1f} N above the " + f"{limit:.0f} N limit" + " for {b:.0f} samples: stop and retract",
            _E_LOST: "pen tip lost in both cameras for {b:.0f} samples: stop and retract",
            _E_HOLD: "visual servo holding (too few valid feature rows) for {b:.0f} samples: stop and retract",
            _E_TIMEOUT: lambda a, b: f"{DRAW_PHASES[int(a)]} took longer than {self._timeout:.0f} s: stop and retract",
            _E_UNREACHABLE: "the ready pose is out of reach: stop",
            _E_CONTACT_LOST: "contact lost ({a:.2f} N for {b:.0f} samples): the force loop returns to the board",
            _E_CONTACT_BACK: "contact regained at {a:.2f} N",
            _E_STUCK: "dot {a:.0f} not reached: the servo settled at |e| {b:.2f} px, above " + f"{self._stall_px:g} "
                      f"px, with no progress for {self._stuck_s:.1f} s: stop and retract",
        }

    # ------------------------------------------------------------------ reading the context
    def _x(self, context):
        return context.get_discrete_state(self._state).get_value()

    def phase_name(self, context):
        """The current phase's name in ``context`` (this system's or the root context)."""
        return DRAW_PHASES[int(self._x(self._mine(context))[0])]

    def first_contact_time(self, context):
        """Time of the first sample above the contact threshold (NaN before), s."""
        return float(self._x(self._mine(context))[6])

    def messages(self, context):
        """The event log: list of (t, phase after the event, message), oldest first."""
        return self._events.messages(self._mine(context))

    def contact_losses(self, context):
        """Contact losses logged while drawing."""
        return int(self._mine(context).get_discrete_state(self._counts).get_value()[6])

    def _mine(self, context):
        """This system's context from the root context (or ``context`` itself when it is ours)."""
        try:
            return self.GetMyContextFromRoot(context)
        except RuntimeError:
            return context

    # ------------------------------------------------------------------ outputs
    def _current_waypoint(self, x):
        k = int(x[self._W0 + 6 * self.MAX_WAYPOINTS + 1])
        return x[self._W0 + 6 * k:self._W0 + 6 * k + 6]

    def _calc_waypoint(self, context, output):
        x = self._x(context)
        active = 1.0 if int(x[0]) == _P["reorient"] else 0.0
        output.SetFromVector(np.concatenate([[active], self._current_waypoint(x)]))

    def _calc_phase(self, context, output):
        output.SetFromVector(self._x(context)[:2])

    def _calc_mode(self, context, output):
        phase = DRAW_PHASES[int(self._x(context)[0])]
        # The approach servoes in 3 DOF on the hover target: its X, Y are unbiased by the
        # descent (the 3-DOF solve attributes the height difference to Z, which the force law
        # replaces by the approach speed).
        output.SetAtIndex(0, {"transport": 3.0, "approach": 3.0, "draw": 2.0}.get(phase, 0.0))

    def _calc_reference(self, context, output):
        x = self._x(context)
        k = int(x[1])
        ref = x[self._T0 + 4 * k:self._T0 + 4 * k + 4]
        if int(x[0]) == _P["draw"] and k >= 1 and np.isfinite(x[self._G0 + 4 * (k - 1)]):
            port = self._input_ports["plane_estimate"]
            if port.HasValue(context):
                cov = self._input_ports["plane_covariance"]
                P = np.asarray(cov.Eval(context)).reshape(3, 3) if cov.HasValue(context) else None
                ref = self._reference_on_plane(x, k - 1, port.Eval(context), P)
        output.SetFromVector(np.where(np.isfinite(ref), ref, 0.0))

    def _calc_lookahead_reference(self, context, output):
        """While drawing toward dot k: the dot's own references, from its stereo images alone
        (the planned rows; the look-ahead of eq. 2.51 must not see the plane estimate)."""
        x = self._x(context)
        k = int(x[1])
        if int(x[0]) == _P["draw"] and k >= 1:
            output.SetFromVector(x[self._T0 + 4 * k:self._T0 + 4 * k + 4])
        else:
            output.SetFromVector(np.full(4, np.nan))

    def _reference_on_plane(self, x, j, p_hat, P=None):
        """The marker's image references with the tip on dot j placed on the plane estimate.

        The dot is re-triangulated from its two measured images with the estimated plane as a
        prior weighted by the plane's height uncertainty there (the RLS covariance;
        :func:`vfdrake.vision.triangulation.triangulate_with_plane_prior`; without it, on the
        plane), and the reference is the marker's image with the tip there (thesis
        2.21-2.23). The constrained servo's target then lies on its constraint surface (a target
        1 mm off that surface would leave a depth residual the 2-DOF solve turns into an error
        of ~2 mm along the board), and the dot's stereo depth error, larger than its error
        across the rays, no longer shifts the dot along the board. The point's X, Y come from
        that fit and its Z from the estimated plane, so that the plane-constrained servo can
        reach it.
        """
        from ..vision.triangulation import triangulate_on_plane, triangulate_with_plane_prior
        uv = x[self._G0 + 4 * j:self._G0 + 4 * j + 4]
        offset = x[self._G0 + 4 * self._max:self._G0 + 4 * self._max + 3]
        r = x[self._G0 + 4 * self._max + 3]
        n = plane_normal(p_hat)
        cal = self._calibration
        args = (cal["K1"], cal["X_BC1"], uv[None, :2], cal["K2"], cal["X_BC2"], uv[None, 2:])
        if P is None:
            p_contact = triangulate_on_plane(*args, p_hat)[0]
        else:
            # The plane's height uncertainty at the dot (RLS covariance): far from any contact
            # the estimate is an extrapolation and must not drag the dot along the rays.
            free = self._triangulator.triangulate(args[2], args[5], reprojection=False).p_W[0]
            phi = np.array([free[0], free[1], 1.0])
            sigma = math.sqrt(max(float(phi @ P @ phi), 0.0)) + self._plane_std_floor
            p_contact = triangulate_with_plane_prior(*args, p_hat, sigma)[0]
            p_contact[2] = p_hat[0] * p_contact[0] + p_hat[1] * p_contact[1] + p_hat[2]
        p_marker = p_contact + r * n + offset
        uv1, uv2 = self._cameras.project(p_marker[None, :])
        return np.concatenate([uv1[0], uv2[0]])

    def _calc_force_mode(self, context, output):
        phase = DRAW_PHASES[int(self._x(context)[0])]
        output.SetAtIndex(0, {"transport": 0.0, "approach": 1.0, "draw": 2.0, "lift": 3.0,
                              "safety_stop": 3.0}.get(phase, 4.0))

    def _calc_estimator(self, context, output):
        # Off while the contact is lost: rows taken with the pen in the air would bend the plane.
        drawing = int(self._x(context)[0]) == _P["draw"]
        lost = context.get_discrete_state(self._counts).get_value()[5] > 0.5
        output.SetAtIndex(0, (2.0 if self._lookahead else 1.0) if drawing and not lost else 0.0)

    def _calc_speed(self, context, output):
        output.SetAtIndex(0, self._speeds[0] if int(self._x(context)[0]) == _P["transport"] else self._speeds[1])

    def _calc_tare(self, context, output):
        output.SetAtIndex(0, self._x(context)[7])

    # ------------------------------------------------------------------ the state machine
    def _started(self, context):
        port = self._input_ports["start"]
        return (not port.HasValue(context)) or port.Eval(context)[0] > 0.5

    def _take_plan(self, x, plan):
        """Latch the plan's targets into the state x; returns the number of targets (0: none)."""
        _, targets, dots_uv, offset, radius = unpack_drawing_plan(plan, self._max)
        if len(targets) < 2:
            return 0
        x[self._T0:self._T0 + 4 * self._max] = np.nan
        x[self._T0:self._T0 + targets.size] = targets.ravel()
        x[self._G0:self._G0 + 4 * self._max + 4] = np.nan
        if self._calibration is not None:
            x[self._G0:self._G0 + dots_uv.size] = dots_uv.ravel()
            x[self._G0 + 4 * self._max:self._G0 + 4 * self._max + 3] = offset
            x[self._G0 + 4 * self._max + 3] = radius
        x[5] = len(targets)
        return len(targets)

    def _update(self, context, discrete_state):
        x = self._x(context).copy()
        t = context.get_time()
        phase = DRAW_PHASES[int(x[0])]
        F = self._input_ports["contact_force"].Eval(context)[0]
        valid = self._input_ports["feature_valid"].Eval(context) > 0.5
        counts = context.get_discrete_state(self._counts).get_value().copy()
        x[7] = 0.0
        log = self._events

        def go(new_phase, code, a=math.nan, b=math.nan):
            x[0], x[2], x[3] = _P[new_phase], t, 0
            log.record(discrete_state, t, x[0], code, a, b)

        if phase in ("reorient", "detect") and t - x[2] > self._timeout:
            go("safety_stop", _E_TIMEOUT, _P[phase])
        elif phase in ("transport", "approach", "draw"):
            x[4] = x[4] + 1 if not valid.any() else 0
            counts[0] = counts[0] + 1 if F > self._limit else 0
            # IBVS holding (status 3: too few feature rows, e.g. one camera lost in the 3-DOF phases).
            counts[1] = counts[1] + 1 if self._input_ports["ibvs_status"].Eval(context)[0] == 3 else 0
            if F > self._hard_limit:
                go("safety_stop", _E_HARD, F)
            elif counts[0] >= self._limit_samples:
                go("safety_stop", _E_LIMIT, F, counts[0])
            elif x[4] >= self._lost_samples:
                go("safety_stop", _E_LOST, b=x[4])
            elif counts[1] >= self._lost_samples:
                go("safety_stop", _E_HOLD, b=counts[1])
            elif t - x[2] > self._timeout:
                go("safety_stop", _E_TIMEOUT, _P[phase])
        phase = DRAW_PHASES[int(x[0])]
        k = int(x[1])
        # Image error of the rows the IBVS uses (camera 2's v row is the redundant epipolar one).
        status = self._input_ports["ibvs_status"].Eval(context)
        err_max = float(status[2]) if np.isfinite(status[2]) and status[0] != 3 else np.inf
        if phase == "wait":
            if self._started(context):
                self._start(context, x, go)
        elif phase == "reorient":
            q = self._input_ports["joint_position_measured"].Eval(context)
            count_at = self._W0 + 6 * self.MAX_WAYPOINTS
            if np.max(np.abs(q - self._current_waypoint(x))) < 2e-3:
                if x[count_at + 1] + 1 < x[count_at]:
                    x[count_at + 1] += 1                                # on to the next waypoint
                else:
                    go("ready", _E_READY)
        elif phase == "ready":
            if t - x[2] >= self._ready_seconds - 1e-9:
                x[8] += 1                                               # ask for a detection
                go("detect", _E_DETECT, x[8])
        elif phase == "detect":
            plan = self._input_ports["drawing_plan"].Eval(context)
            if int(plan[0]) == int(x[8]):
                n = self._take_plan(x, plan)
                if n >= 2:
                    # Tare the F/T sensor first, with the arm at rest (a tare while the arm
                    # accelerates would put the tool's inertial force into the offset).
                    x[1] = 0
                    go("tare", _E_PLAN, n - 1)
                else:
                    go("safety_stop", _E_NO_PLAN, 0)
        elif phase == "tare":
            x[7] = 1.0                                           # request: tare in free space, at rest
            # The noise statistics skip the tare's first half: the force law's low-pass still
            # carries the untared reading (the tool's weight in the new pose) at its start.
            if t - x[2] >= 0.5 * self._tare_seconds - 1e-9:
                counts[7:10] += [1.0, F, F * F]
            if t - x[2] >= self._tare_seconds - 1e-9:
                x[7] = 0.0
                go("transport", _E_TARED)
        elif phase == "transport":
            counts[7:10] += [1.0, F, F * F]
            x[3] = x[3] + 1 if err_max < self._transport_px else 0
            if x[3] >= 3 and t - x[2] > self._settle:
                counts[11] = self._noise_rms(counts)
                counts[10] = min(self._max_contact, max(self._contact, self._noise_factor * counts[11]))
                counts[12] = F
                go("approach", _E_ABOVE, err_max, counts[10])
        elif phase == "approach":
            # A contact's force rises (0.2 N a sample at the default approach); a glitch decays
            # through the force law's low-pass (a 25 N one-sample F/T spike reads 17.9, 5.1, 1.5
            # N), so a sample that falls more than 2 noise RMS below the one before starts the
            # count again.
            rising = F >= counts[12] - max(2.0 * counts[11], 0.05)
            x[3] = (x[3] + 1 if (rising or x[3] == 0) else 1) if F > counts[10] else 0
            counts[12] = F
            if x[3] >= self._contact_samples:
                x[6] = t - (self._contact_samples - 1) * self._h     # the first sample above
                x[1] = 2 if int(x[5]) > 2 else 1
                go("draw", _E_CONTACT, F, counts[10])
                counts[4], counts[5] = 0, 0
        elif phase == "draw":
            self._watch_contact(t, F, counts, discrete_state, x)
            x[3] = x[3] + 1 if err_max < self._seg_px else 0
            if err_max < 0.95 * counts[2]:                          # progress (inf at a segment's start)
                counts[2], counts[3] = err_max, t
            stalled = err_max < self._stall_px and t - counts[3] > self._stall_s
            if x[3] >= self._seg_n or stalled:
                plain = not stalled or x[3] >= self._seg_n
                if k + 1 < int(x[5]):
                    x[1] = k + 1
                    log.record(discrete_state, t, x[0], _E_DOT if plain else _E_DOT_STALLED, k, err_max)
                    x[3] = 0
                    x[2] = t
                    counts[2], counts[3] = np.inf, t
                else:
                    go("lift", _E_LAST if plain else _E_LAST_STALLED, k, err_max)
            elif np.isfinite(err_max) and err_max >= self._stall_px and t - counts[3] > self._stuck_s:
                go("safety_stop", _E_STUCK, k, err_max)
        elif phase == "lift" and t - x[2] > self._lift:
            go("done", _E_DONE)
        discrete_state.get_mutable_vector(self._counts).set_value(counts)
        discrete_state.get_mutable_vector(self._state).set_value(x)

    def _watch_contact(self, t, F, counts, discrete_state, x):
        """Log a contact loss after ``loss_samples`` samples below the loss threshold, and its end."""
        if counts[5] == 0:
            counts[4] = counts[4] + 1 if F < self._loss else 0
            if counts[4] >= self._loss_samples:
                counts[5], counts[6] = 1, counts[6] + 1
                self._events.record(discrete_state, t, x[0], _E_CONTACT_LOST, F, counts[4])
        elif F > counts[10]:
            counts[4], counts[5] = 0, 0
            self._events.record(discrete_state, t, x[0], _E_CONTACT_BACK, F)

    @staticmethod
    def _noise_rms(counts):
        """RMS of the force read in free air (tare's second half and transport), N (0: none)."""
        n, _, squares = counts[7:10]
        return float(np.sqrt(squares / n)) if n >= 1 else 0.0

    def free_air_force_rms(self, context):
        """RMS of the force read in free air so far (tare's second half and transport), N."""
        return self._noise_rms(context.get_discrete_state(self._counts).get_value())

    def contact_threshold(self, context):
        """The guarded approach's contact threshold, N: ``contact_threshold`` until the
        approach starts, then adapted to the noise read in free air."""
        return float(context.get_discrete_state(self._counts).get_value()[10])

    def _start(self, context, x, go):
        """Leave ``wait``: to ``reorient`` through the waypoints to the ready pose, or to ``ready``."""
        from ..kinematics import UnreachableError
        q = np.array(self._input_ports["joint_position_measured"].Eval(context), float)
        if self._ready_pose is None:
            go("ready", _E_AT_READY)
            return
        try:
            q_ready = self._kin.ik(self._ready_pose, q)
        except UnreachableError:
            go("safety_stop", _E_UNREACHABLE)
            return
        if np.max(np.abs(q_ready - q)) < 2e-3:
            go("ready", _E_AT_READY)
            return
        waypoints = reorient_waypoints(self._kin, q, q_ready, self._clearance)[-self.MAX_WAYPOINTS:]
        x[self._W0:self._W0 + waypoints.size] = waypoints.ravel()
        x[self._W0 + 6 * self.MAX_WAYPOINTS:self._W0 + 6 * self.MAX_WAYPOINTS + 2] = [len(waypoints), 0]
        go("reorient", _E_START, len(waypoints))
