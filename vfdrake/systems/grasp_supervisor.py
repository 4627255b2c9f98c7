"""The grasp supervisor (thesis 2.3, 3.2): a state machine in the Context that sequences the grasp.

It does not compute control: it asks for the full-frame detection of the pen, takes the grasp
end point y_r (from :class:`~vfdrake.systems.GraspReference`), chooses the IBVS mode and
reference per phase, passes the IBVS screw to the trajectory block (or its own screw while
lifting), commands the gripper, moves the arm aside when it hides the pen from a camera, and
holds the robot on a lost feature.

Phases (:data:`GRASP_PHASES`): ``wait`` (until ``start``) -> ``look`` (fresh frames, request a
detection, wait for its answer) -> [``clear_view`` (joint moves: back to where it looked from,
then the tool moved by one of ``clear_view_moves``) -> ``look``]... -> ``pregrasp`` (4-DOF servo
to y_r 6 cm above the grasp) -> ``descend`` (4-DOF servo to the grasp y_r) -> ``close``
(gripper) -> ``lift`` (straight up) -> ``done``; ``abort`` (pen not found, a lost feature or a
timeout: hold, logged).
"""
from __future__ import annotations

import math

import numpy as np
from pydrake.systems.framework import LeafSystem

from .events import EventLog

__all__ = ["GraspSupervisor", "GRASP_PHASES", "CLEAR_VIEW_MOVES"]

GRASP_PHASES = ("wait", "look", "clear_view", "pregrasp", "descend", "close", "lift", "done", "abort")
_P = {name: i for i, name in enumerate(GRASP_PHASES)}

#: Tool displacements (base frame, m) tried, in order, when the arm hides the pen from a camera.
CLEAR_VIEW_MOVES = ((0.0, 0.0, 0.10), (0.0, 0.10, 0.05), (0.0, -0.10, 0.05))

(_E_LOOK, _E_FOUND, _E_MOVE, _E_NOT_FOUND, _E_PREGRASP, _E_GRASP, _E_LOST, _E_TIMEOUT, _E_CLOSED, _E_DONE,
 _E_NO_ANSWER) = range(1, 12)


class GraspSupervisor(LeafSystem):
    """Sequences the grasp (see the module docstring).

    Parameters
    ----------
    period : float
        Controller period h, s.
    num_features : int
        Gripper features per camera (4).
    kinematics : vfdrake.kinematics.ArmKinematics, optional
        With the tool frame G: IK of the clear-view poses. None: no clear-view retries.
    converge_px : float
        A servo phase ends when, for ``converge_samples`` samples, the RMS image error of the rows
        the IBVS uses stays below this, or the servo has settled: the error a rigid 4-DOF motion
        can remove is gone (thesis 3.2), i.e. its mean screw (an exponential average over
        ``settle_filter_samples`` samples, the net motion) is below ``settle_speed`` m/s and
        ``settle_rate`` rad/s, the screw itself below ``settle_peak`` times these and the IBVS
        not holding. The average, not the instantaneous screw: with a calibration error the
        reference y_r is not exactly reachable in 4 DOF and a residual stays in the used rows;
        the rendered dots' centroids then jump by ~0.1-0.3 px with sub-millimetre motions (no
        anti-aliasing) and the servo chatters about the least-squares optimum (~1 mm/s,
        ~7 mrad/s, period ~0.8 s, a ~0.3 mm limit cycle) without moving on average.
    lift_speed, lift_height : float
        m/s and m (0.2 m: high enough to turn the held pen toward the board without touching
        the table).
    close_seconds : float
        Time given to the gripper to close.
    phase_timeout_s : float
        A servo phase that has not converged by then aborts.
    lost_samples : int
        Consecutive samples with a feature invalid in both cameras before aborting.
    look_delay_s, clear_view_settle_s : float
        Waits before a detection: for the first frames, and after a clear-view move, s.
    clear_view_moves : sequence of (3,) tool displacements, m
        Tried in order when the detection misses something.
    clear_view_timeout_s : float
        Longest joint move toward one clear-view waypoint, s (then it looks anyway).

    Input ports
    -----------
    start (1, optional: > 0.5 starts; unconnected: at once), ibvs_screw (6), ibvs_status (4),
    feature_positions (4n, px), feature_valid (2n), joint_position_measured (6, rad),
    detection_status (3: from :class:`~vfdrake.systems.PenDetector`), grasp_reference (2 * 2n * 2,
    px: y_r of the grasp's n points then the pre-grasp's, per camera, from
    :class:`~vfdrake.systems.GraspReference`), grasp_reference_valid (2).

    Output ports
    ------------
    servo_mode (1), feature_reference (4n, px), gripper_command (1), velocity_screw (6),
    joint_waypoint (7: [active, q]), detect_request (1: request id), phase (1: index into
    ``GRASP_PHASES``).
    """

    def __init__(self, period, num_features=4, kinematics=None, converge_px=0.3, converge_samples=8,
                 lift_speed=0.06, lift_height=0.20, close_seconds=0.8, phase_timeout_s=20.0, lost_samples=10,
                 settle_speed=5e-4, settle_rate=5e-3, settle_filter_samples=12, settle_peak=10.0, look_delay_s=0.1,
                 clear_view_settle_s=0.3, clear_view_moves=CLEAR_VIEW_MOVES, clear_view_timeout_s=6.0,
                 look_timeout_s=5.0):
        super().__init__()
        n = num_features
        self._n = n
        self._h = float(period)
        self._kin = kinematics
        self._converge_px, self._converge_samples = float(converge_px), int(converge_samples)
        self._settle_speed, self._settle_rate = float(settle_speed), float(settle_rate)
        self._settle_alpha, self._settle_peak = 1.0 / max(1.0, float(settle_filter_samples)), float(settle_peak)
        self._lift_speed, self._lift_height = float(lift_speed), float(lift_height)
        self._close_seconds, self._timeout = float(close_seconds), float(phase_timeout_s)
        self._lost_samples = int(lost_samples)
        self._look_delay, self._clear_settle = float(look_delay_s), float(clear_view_settle_s)
        self._moves = np.asarray(clear_view_moves, float).reshape(-1, 3) if kinematics is not None else np.zeros((0, 3))
        self._clear_timeout, self._look_timeout = float(clear_view_timeout_s), float(look_timeout_s)
        self.DeclareVectorInputPort("start", 1)
        self.DeclareVectorInputPort("ibvs_screw", 6)
        self.DeclareVectorInputPort("ibvs_status", 4)
        self.DeclareVectorInputPort("feature_positions", 4 * n)
        self.DeclareVectorInputPort("feature_valid", 2 * n)
        self.DeclareVectorInputPort("joint_position_measured", 6)
        self.DeclareVectorInputPort("detection_status", 3)
        self.DeclareVectorInputPort("grasp_reference", 8 * n)
        self.DeclareVectorInputPort("grasp_reference_valid", 2)
        # state: phase, phase start, converged count, lost count, convergence time, gripper,
        #        detection request id, requested this look (0/1), clear-view moves used,
        #        waypoint index, q where it first looked (6), clear-view waypoints (2 x 6),
        #        y_r pregrasp (4n), y_r grasp (4n), averaged IBVS screw (6, NaN = restart)
        self._Q0, self._WP = 10, 16
        self._refs = 28
        self._mean_screw = self._refs + 8 * n
        initial = np.concatenate([[0.0, 0.0, 0.0, 0.0, np.nan, 0.0, 0.0, 0.0, 0.0, 0.0], np.full(6, np.nan),
                                  np.full(12, np.nan), np.full(8 * n, np.nan), np.full(6, np.nan)])
        self._state = self.DeclareDiscreteState(initial)
        self._events = EventLog(self, self._templates(), GRASP_PHASES)
        self.DeclarePeriodicDiscreteUpdateEvent(self._h, 0.0, self._update)
        tick = {self.xd_ticket()}
        self.DeclareVectorOutputPort("servo_mode", 1, self._calc_mode, prerequisites_of_calc=tick)
        self.DeclareVectorOutputPort("feature_reference", 4 * n, self._calc_reference, prerequisites_of_calc=tick)
        self.DeclareVectorOutputPort("gripper_command", 1, self._calc_gripper, prerequisites_of_calc=tick)
        self.DeclareVectorOutputPort("velocity_screw", 6, self._calc_screw)
        self.DeclareVectorOutputPort("joint_waypoint", 7, self._calc_waypoint, prerequisites_of_calc=tick)
        self.DeclareVectorOutputPort("detect_request", 1, lambda context, output: output.SetAtIndex(
            0, self._x(context)[6]), prerequisites_of_calc=tick)
        self.DeclareVectorOutputPort("phase", 1, self._calc_phase, prerequisites_of_calc=tick)
        # The input ports by name, looked up once (the callbacks run every control sample).
        self._input_ports = {self.get_input_port(i).get_name(): self.get_input_port(i)
                             for i in range(self.num_input_ports())}

    def _templates(self):
        timeout = self._timeout
        return {
            _E_LOOK: "looking for the pen (detection request {a:.0f})",
            _E_FOUND: "pen found (detection {a:.0f}): pre-grasp servo",
            _E_MOVE: lambda a, b: (f"detection {a:.0f} missed the pen or the gripper: moving the tool by "
                                   f"{[float(v) for v in self._moves[int(b)]]} m and looking again"),
            _E_NOT_FOUND: "pen not found after {a:.0f} look(s): hold",
            _E_PREGRASP: "pre-grasp reached (mean |e| {a:.2f} px)",
            _E_GRASP: "grasp pose reached (mean |e| {a:.2f} px)",
            _E_LOST: lambda a, b: f"feature lost in both cameras for {a:.0f} samples during {GRASP_PHASES[int(b)]}: hold",
            _E_TIMEOUT: lambda a, b: (f"{GRASP_PHASES[int(b) // 10]} did not converge in {timeout:.0f} s (mean |e| "
                                      f"{a:.2f} px, IBVS status {int(b) % 10})"),
            _E_CLOSED: "gripper closed: lift",
            _E_DONE: "lifted: done",
            _E_NO_ANSWER: "no detection answer within {a:.0f} s: hold",
        }

    # ---------------------------------------------------------------- reading the context
    def _x(self, context):
        return context.get_discrete_state(self._state).get_value()

    def _mine(self, context):
        """This system's context from the root context (or ``context`` itself when it is ours)."""
        try:
            return self.GetMyContextFromRoot(context)
        except RuntimeError:
            return context

    def phase_name(self, context):
        """The current phase's name in ``context`` (this system's or the root context)."""
        return GRASP_PHASES[int(self._x(self._mine(context))[0])]

    def convergence_time(self, context):
        """When the grasp pose was reached (NaN before), s."""
        return float(self._x(self._mine(context))[4])

    def clear_view_moves_used(self, context):
        return int(self._x(self._mine(context))[8])

    def messages(self, context):
        """The event log: list of (t, phase after the event, message), oldest first."""
        return self._events.messages(self._mine(context))

    # ---------------------------------------------------------------- outputs
    def _calc_phase(self, context, output):
        output.SetAtIndex(0, self._x(context)[0])

    def _calc_mode(self, context, output):
        output.SetAtIndex(0, 4.0 if int(self._x(context)[0]) in (_P["pregrasp"], _P["descend"]) else 0.0)

    def _calc_reference(self, context, output):
        x = self._x(context)
        n4 = 4 * self._n
        start = self._refs + (n4 if int(x[0]) != _P["pregrasp"] else 0)
        ref = x[start:start + n4]
        output.SetFromVector(np.where(np.isfinite(ref), ref, 0.0))

    def _calc_gripper(self, context, output):
        output.SetAtIndex(0, self._x(context)[5])

    def _calc_screw(self, context, output):
        phase = int(self._x(context)[0])
        if phase in (_P["pregrasp"], _P["descend"]):
            output.SetFromVector(self._input_ports["ibvs_screw"].Eval(context))
        elif phase == _P["lift"]:
            output.SetFromVector([0.0, 0.0, self._lift_speed, 0.0, 0.0, 0.0])
        else:
            output.SetFromVector(np.zeros(6))

    def _calc_waypoint(self, context, output):
        x = self._x(context)
        if int(x[0]) == _P["clear_view"]:
            k = int(x[9])
            output.SetFromVector(np.concatenate([[1.0], x[self._WP + 6 * k:self._WP + 6 * k + 6]]))
        else:
            output.SetFromVector(np.concatenate([[0.0], np.zeros(6)]))

    # ---------------------------------------------------------------- state machine
    def _update(self, context, discrete_state):
        x = self._x(context).copy()
        t = context.get_time()
        phase = GRASP_PHASES[int(x[0])]
        elapsed = t - x[1]
        log = self._events

        def go(new_phase, code, a=math.nan, b=math.nan):
            x[0], x[1], x[2] = _P[new_phase], t, 0.0
            x[self._mean_screw:self._mean_screw + 6] = np.nan
            log.record(discrete_state, t, x[0], code, a, b)

        if phase == "wait":
            port = self._input_ports["start"]
            if (not port.HasValue(context)) or port.Eval(context)[0] > 0.5:
                go("look", _E_LOOK, x[6] + 1)
        elif phase == "look":
            self._look(context, x, go, elapsed)
        elif phase == "clear_view":
            q = self._input_ports["joint_position_measured"].Eval(context)
            k = int(x[9])
            target = x[self._WP + 6 * k:self._WP + 6 * k + 6]
            if np.max(np.abs(q - target)) < 2e-3 or t - x[2] > self._clear_timeout:
                if k == 0:
                    x[9], x[2] = 1, t                  # x[2]: start of this waypoint's move
                else:
                    go("look", _E_LOOK, x[6] + 1)
        elif phase in ("pregrasp", "descend"):
            self._servo(context, x, go, phase, elapsed)
        elif phase == "close" and elapsed >= self._close_seconds:
            go("lift", _E_CLOSED)
        elif phase == "lift" and elapsed >= self._lift_height / self._lift_speed:
            go("done", _E_DONE)
        discrete_state.get_mutable_vector(self._state).set_value(x)

    def _look(self, context, x, go, elapsed):
        t = context.get_time()
        delay = self._look_delay if x[8] == 0 else self._clear_settle
        if x[7] == 0:
            if elapsed >= delay - 1e-9:
                x[6] += 1                                          # ask for a detection
                x[7] = 1
                if x[8] == 0:
                    x[self._Q0:self._Q0 + 6] = self._input_ports["joint_position_measured"].Eval(context)
            return
        status = self._input_ports["detection_status"].Eval(context)
        if int(status[0]) != int(x[6]):
            if elapsed > delay + self._look_timeout:
                x[7] = 0
                go("abort", _E_NO_ANSWER, self._look_timeout)
            return
        x[7] = 0
        y_r = np.asarray(self._input_ports["grasp_reference"].Eval(context), float)
        ok = self._input_ports["grasp_reference_valid"].Eval(context)
        if status[1] > 0.5 and np.all(ok > 0.5) and np.all(np.isfinite(y_r)):
            n = self._n
            y = y_r.reshape(2, 2 * n, 2)
            x[self._refs:self._refs + 4 * n] = y[:, n:].ravel()          # pre-grasp
            x[self._refs + 4 * n:self._refs + 8 * n] = y[:, :n].ravel()  # grasp
            go("pregrasp", _E_FOUND, x[6])
            return
        # The arm itself can hide a pen dot from a camera (the gripper's dot plate over the pen):
        # look again from a pose moved aside, as an operator would.
        from ..kinematics import UnreachableError
        q_start = x[self._Q0:self._Q0 + 6]
        while x[8] < len(self._moves):
            move = int(x[8])
            x[8] += 1
            X = self._kin.fk_tool(q_start)
            X[:3, 3] += self._moves[move]
            try:
                q_clear = self._kin.ik(X, q_start)
            except UnreachableError:
                continue
            x[self._WP:self._WP + 6], x[self._WP + 6:self._WP + 12] = q_start, q_clear
            x[9] = 0
            go("clear_view", _E_MOVE, x[6], move)
            x[2] = t                                   # start of the move toward waypoint 0
            return
        go("abort", _E_NOT_FOUND, x[6])

    def _servo(self, context, x, go, phase, elapsed):
        t = context.get_time()
        n = self._n
        valid = self._input_ports["feature_valid"].Eval(context).reshape(2, n) > 0.5
        lost_both = ~valid.any(axis=0)
        x[3] = x[3] + 1 if lost_both.any() else 0.0
        status = self._input_ports["ibvs_status"].Eval(context)
        screw = self._input_ports["ibvs_screw"].Eval(context)
        y = self._input_ports["feature_positions"].Eval(context)
        n4 = 4 * n
        start = self._refs + (n4 if phase == "descend" else 0)
        error = np.abs(x[start:start + n4] - y).reshape(2, n, 2)[valid]
        mean_abs = float(error.mean()) if error.size else np.inf
        rms_used = status[2] if np.isfinite(status[2]) else np.inf
        m = slice(self._mean_screw, self._mean_screw + 6)
        x[m] = x[m] + self._settle_alpha * (screw - x[m]) if np.all(np.isfinite(x[m])) else screw
        settled = (np.linalg.norm(x[m][:3]) < self._settle_speed and
                   np.linalg.norm(x[m][3:]) < self._settle_rate and
                   np.linalg.norm(screw[:3]) < self._settle_peak * self._settle_speed and
                   np.linalg.norm(screw[3:]) < self._settle_peak * self._settle_rate and status[0] != 3)
        x[2] = x[2] + 1 if (rms_used < self._converge_px or settled) else 0.0
        if self._lost_samples and x[3] >= self._lost_samples:
            go("abort", _E_LOST, x[3], _P[phase])
        elif x[2] >= self._converge_samples:
            if phase == "pregrasp":
                go("descend", _E_PREGRASP, mean_abs)
            else:
                x[4] = t
                go("close", _E_GRASP, mean_abs)
                x[5] = 1.0
        elif elapsed > self._timeout:
            # One event carries two small codes: 10 x the phase + the IBVS status code.
            go("abort", _E_TIMEOUT, mean_abs, 10 * _P[phase] + int(status[0]))
