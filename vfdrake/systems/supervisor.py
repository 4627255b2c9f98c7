"""Task supervisor for the grasp (thesis 2.3, 3.2): phases, references, gripper and safety.

A discrete state machine at the controller rate. It does not compute control: it chooses the
IBVS mode and reference y_r per phase, passes the IBVS screw to the trajectory block (or its own
screw while lifting), commands the gripper, and holds the robot on a lost feature.

Phases: ``wait`` (references not set) -> ``pregrasp`` (4-DOF servo to y_r 6 cm above the grasp)
-> ``descend`` (4-DOF servo to the grasp y_r) -> ``close`` (gripper) -> ``lift`` (straight up)
-> ``done``; ``abort`` on a lost feature or a timeout (hold, logged).
"""
from __future__ import annotations

import numpy as np
from pydrake.systems.framework import LeafSystem

__all__ = ["GraspSupervisor", "GRASP_PHASES"]

GRASP_PHASES = ("wait", "pregrasp", "descend", "close", "lift", "done", "abort")


class GraspSupervisor(LeafSystem):
    """Sequences the grasp.

    Parameters
    ----------
    period : float
        Controller period h, s.
    num_features : int
        Gripper features per camera (4).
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

    Input ports: ibvs_screw (6), ibvs_status (4), feature_positions (4n), feature_valid (2n).
    Output ports: servo_mode (1), feature_reference (4n), gripper_command (1), velocity_screw (6),
    phase (1: index into ``GRASP_PHASES``).

    The references are set from outside (after the full-frame detection of the pen) with
    :meth:`set_references`.
    """

    def __init__(self, period, num_features=4, converge_px=0.3, converge_samples=8, lift_speed=0.06,
                 lift_height=0.20, close_seconds=0.8, phase_timeout_s=20.0, lost_samples=10,
                 settle_speed=5e-4, settle_rate=5e-3, settle_filter_samples=12, settle_peak=10.0):
        super().__init__()
        n = num_features
        self._n = n
        self._h = float(period)
        self._converge_px, self._converge_samples = float(converge_px), int(converge_samples)
        self._settle_speed, self._settle_rate = float(settle_speed), float(settle_rate)
        self._settle_alpha, self._settle_peak = 1.0 / max(1.0, float(settle_filter_samples)), float(settle_peak)
        self._lift_speed, self._lift_height = float(lift_speed), float(lift_height)
        self._close_seconds, self._timeout = float(close_seconds), float(phase_timeout_s)
        self._lost_samples = int(lost_samples)
        self.DeclareVectorInputPort("ibvs_screw", 6)
        self.DeclareVectorInputPort("ibvs_status", 4)
        self.DeclareVectorInputPort("feature_positions", 4 * n)
        self.DeclareVectorInputPort("feature_valid", 2 * n)
        # state: phase, phase start time, converged count, lost count, convergence time, gripper,
        #        y_r pregrasp (4n), y_r grasp (4n), averaged IBVS screw (6, NaN = restart at the next sample)
        self._layout = {"phase": 0, "start": 1, "count": 2, "lost": 3, "converged_at": 4, "gripper": 5}
        self._refs = 6
        self._mean_screw = 6 + 8 * n
        initial = np.concatenate([[0.0, 0.0, 0.0, 0.0, np.nan, 0.0], np.full(8 * n, np.nan), np.full(6, np.nan)])
        self._state = self.DeclareDiscreteState(initial)
        self.DeclarePeriodicDiscreteUpdateEvent(self._h, 0.0, self._update)
        self.DeclareVectorOutputPort("servo_mode", 1, self._calc_mode, prerequisites_of_calc={self.xd_ticket()})
        self.DeclareVectorOutputPort("feature_reference", 4 * n, self._calc_reference,
                                     prerequisites_of_calc={self.xd_ticket()})
        self.DeclareVectorOutputPort("gripper_command", 1, self._calc_gripper, prerequisites_of_calc={self.xd_ticket()})
        self.DeclareVectorOutputPort("velocity_screw", 6, self._calc_screw)
        self.DeclareVectorOutputPort("phase", 1, self._calc_phase, prerequisites_of_calc={self.xd_ticket()})
        self.log = []

    # ---------------------------------------------------------------- configuration
    def set_references(self, context, y_r_pregrasp, y_r_grasp):
        """Store y_r (4n each, camera-major) in the supervisor's context and start the servo."""
        x = context.get_discrete_state(self._state).get_value().copy()
        n4 = 4 * self._n
        x[self._refs:self._refs + n4] = np.asarray(y_r_pregrasp, dtype=float).ravel()
        x[self._refs + n4:self._refs + 2 * n4] = np.asarray(y_r_grasp, dtype=float).ravel()
        x[0], x[1] = 1.0, context.get_time()
        x[self._mean_screw:self._mean_screw + 6] = np.nan
        context.get_mutable_discrete_state(self._state).set_value(x)

    def phase_name(self, context):
        return GRASP_PHASES[int(context.get_discrete_state(self._state).get_value()[0])]

    def convergence_time(self, context):
        return float(context.get_discrete_state(self._state).get_value()[4])

    # ---------------------------------------------------------------- outputs
    def _x(self, context):
        return context.get_discrete_state(self._state).get_value()

    def _calc_phase(self, context, output):
        output.SetAtIndex(0, self._x(context)[0])

    def _calc_mode(self, context, output):
        phase = GRASP_PHASES[int(self._x(context)[0])]
        output.SetAtIndex(0, 4.0 if phase in ("pregrasp", "descend") else 0.0)

    def _calc_reference(self, context, output):
        x = self._x(context)
        n4 = 4 * self._n
        phase = GRASP_PHASES[int(x[0])]
        start = self._refs + (n4 if phase != "pregrasp" else 0)
        ref = x[start:start + n4]
        output.SetFromVector(np.where(np.isfinite(ref), ref, 0.0))

    def _calc_gripper(self, context, output):
        output.SetAtIndex(0, self._x(context)[5])

    def _calc_screw(self, context, output):
        phase = GRASP_PHASES[int(self._x(context)[0])]
        if phase in ("pregrasp", "descend"):
            output.SetFromVector(self.GetInputPort("ibvs_screw").Eval(context))
        elif phase == "lift":
            output.SetFromVector([0.0, 0.0, self._lift_speed, 0.0, 0.0, 0.0])
        else:
            output.SetFromVector(np.zeros(6))

    # ---------------------------------------------------------------- state machine
    def _update(self, context, discrete_state):
        x = self._x(context).copy()
        t = context.get_time()
        phase = GRASP_PHASES[int(x[0])]
        elapsed = t - x[1]

        def go(new_phase, message=""):
            x[0], x[1], x[2] = GRASP_PHASES.index(new_phase), t, 0.0
            x[self._mean_screw:self._mean_screw + 6] = np.nan
            self.log.append((t, new_phase, message))

        if phase in ("pregrasp", "descend"):
            n = self._n
            valid = self.GetInputPort("feature_valid").Eval(context).reshape(2, n) > 0.5
            lost_both = ~valid.any(axis=0)
            x[3] = x[3] + 1 if lost_both.any() else 0.0
            status = self.GetInputPort("ibvs_status").Eval(context)
            screw = self.GetInputPort("ibvs_screw").Eval(context)
            y = self.GetInputPort("feature_positions").Eval(context)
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
                go("abort", f"feature lost in both cameras for {int(x[3])} samples during {phase}: hold")
            elif x[2] >= self._converge_samples:
                if phase == "pregrasp":
                    go("descend", f"pre-grasp reached (mean |e| {mean_abs:.2f} px)")
                else:
                    x[4] = t
                    go("close", f"grasp pose reached (mean |e| {mean_abs:.2f} px)")
                    x[5] = 1.0
            elif elapsed > self._timeout:
                go("abort", f"{phase} did not converge in {self._timeout:.0f} s (mean |e| {mean_abs:.2f} px, "
                            f"IBVS status {int(status[0])})")
        elif phase == "close" and elapsed >= self._close_seconds:
            go("lift")
        elif phase == "lift" and elapsed >= self._lift_height / self._lift_speed:
            go("done")
        discrete_state.get_mutable_vector(self._state).set_value(x)
