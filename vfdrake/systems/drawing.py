"""Drake systems of the drawing task (thesis 2.4, 3.3-3.4).

* :class:`ForcePipeline`: F/T wrench -> contact force along the pen axis, low-passed.
* :class:`ForceLoop`: the force P loop (eq. 2.47) added to the vision screw with its plane
  feed-forward (eq. 2.49), or the guarded approach.
* :class:`PlaneEstimator`: recursive least squares of the board plane (eqs. 2.50-2.51).
* :class:`DrawSupervisor`: transport, guarded approach, one segment per dot pair, lift; the
  safety stop (force limit, lost feature) with a retract.

All run at the controller rate; the math is in :mod:`vfdrake.control.force_law` and
:mod:`vfdrake.control.plane_rls`.
"""
from __future__ import annotations

import math

import numpy as np
from pydrake.systems.framework import LeafSystem, LeafSystem_
from pydrake.autodiffutils import AutoDiffXd
from pydrake.systems.scalar_conversion import TemplateSystem

from ..control.force_law import force_rate
from ..control.plane_rls import PlaneRls, plane_normal
from ..geometry import transform_points

__all__ = ["ForcePipeline", "ForcePipeline_", "BoardNormalInSensorFrame", "ForceLoop", "ForceLoop_", "PlaneEstimator",
           "DrawSupervisor", "DRAW_PHASES", "FORCE_MODES"]

#: ``force_mode`` codes of :class:`ForceLoop`.
FORCE_MODES = {0: "vision only", 1: "guarded approach", 2: "force control (2.49)", 3: "retract", 4: "stop"}
DRAW_PHASES = ("wait", "transport", "approach", "draw", "lift", "done", "safety_stop", "reorient", "ready", "tare")


def _scalar_value(x):
    """Float value of a float or AutoDiffXd scalar (for branching on an input)."""
    return float(x.value()) if hasattr(x, "value") else float(x)


@TemplateSystem.define("ForcePipeline_", T_list=(float, AutoDiffXd))
def ForcePipeline_(T):

    class Impl(LeafSystem_[T]):
        """Contact force from the (tared) F/T wrench along a measuring axis, with a first-order low-pass.

        F = -(f_S . a_S), where a_S is the measuring axis in the sensor frame, pointing into the
        board (default the pen axis toward the tip, the thesis's F_z): positive when the board
        pushes the pen back (thesis 2.46). The force along the pen axis is filtered alongside:
        it is the spring's force, whose compression F / k_z the plane estimate corrects for
        (eq. 2.50), while the force loop wants the normal force. The discrete low-pass
        ``F[k+1] = b F[k] + (1 - b) F_raw`` with ``b = exp(-2 pi f_c h)`` trades noise for lag
        (thesis 2.4: at 1-3 N the signal-to-noise ratio is low).

        Templated on the scalar type (``ForcePipeline = ForcePipeline_[None]`` is the float
        system) so that the force loop can be linearized (:mod:`vfdrake.analysis.force_loop`).

        Inputs: ft_wrench (6, [F; M] in S); force_axis_S (3, optional: the measuring direction in
        S, e.g. into the estimated board from :class:`BoardNormalInSensorFrame`; unconnected or
        not finite: ``pen_axis_S``; taken as a constant in a linearization). Outputs:
        contact_force (1, N, along the measuring axis), raw_contact_force (1, N, the same
        unfiltered), pen_axis_force (1, N, filtered, along the pen axis).
        """

        def _construct(self, period, pen_axis_S, cutoff_hz=6.0, converter=None):
            LeafSystem_[T].__init__(self, converter)
            self._period, self._cutoff = float(period), float(cutoff_hz)
            self._axis = np.asarray(pen_axis_S, dtype=float) / np.linalg.norm(pen_axis_S)
            self._b = math.exp(-2.0 * math.pi * cutoff_hz * period) if cutoff_hz > 0 else 0.0
            self.DeclareVectorInputPort("ft_wrench", 6)
            self.DeclareVectorInputPort("force_axis_S", 3)
            self._state = self.DeclareDiscreteState(2)      # filtered [measuring axis, pen axis]
            self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._update)
            self.DeclareVectorOutputPort("contact_force", 1, self._calc_filtered)
            self.DeclareVectorOutputPort("raw_contact_force", 1, self._calc_raw)
            self.DeclareVectorOutputPort("pen_axis_force", 1, self._calc_pen_axis)

        def _construct_copy(self, other, converter=None):
            Impl._construct(self, other._period, other._axis, other._cutoff, converter=converter)

        def _measuring_axis(self, context):
            port = self.GetInputPort("force_axis_S")
            if port.HasValue(context):
                a = np.array([_scalar_value(x) for x in port.Eval(context)], dtype=float)
                norm = float(np.linalg.norm(a))
                if np.all(np.isfinite(a)) and norm > 0.0:
                    return a / norm
            return self._axis

        def _raw(self, context, a=None):
            f = self.get_input_port(0).Eval(context)
            a = self._measuring_axis(context) if a is None else a
            return -(f[0] * a[0] + f[1] * a[1] + f[2] * a[2])

        def _filtered(self, context, index=0):
            previous = context.get_discrete_state(self._state).GetAtIndex(index)
            raw = self._raw(context) if index == 0 else self._raw(context, self._axis)
            return self._b * previous + (1.0 - self._b) * raw

        def _update(self, context, discrete_state):
            state = discrete_state.get_mutable_vector(self._state)
            state.SetAtIndex(0, self._filtered(context, 0))
            state.SetAtIndex(1, self._filtered(context, 1))

        def _calc_pen_axis(self, context, output):
            output.SetAtIndex(0, self._filtered(context, 1))

        def _calc_filtered(self, context, output):
            # The estimate including this sample (direct feedthrough: no extra delay).
            output.SetAtIndex(0, self._filtered(context))

        def _calc_raw(self, context, output):
            output.SetAtIndex(0, self._raw(context))

    return Impl


ForcePipeline = ForcePipeline_[None]


class BoardNormalInSensorFrame(LeafSystem):
    """The direction into the estimated board, in the F/T sensor frame S (for :class:`ForcePipeline`).

    ``a_S = R_BS(q)^T (-n_B)`` with ``n_B = (-p1, -p2, 1) / |.|`` the estimated plane's upward
    normal and ``R_BS`` the sensor's orientation from the measured joints. The thesis controls
    the force along the gripper's z axis (the pen axis, eq. 2.47); along the board normal the
    measured force leaves out the friction's share ``mu F sin(angle between pen and normal)``,
    which changes sign with the direction of the stroke (default board, 2.7 deg along X: about
    0.03 N of the sensor-minus-true offset while drawing along X). Our addition; it needs the
    plane estimate, which the drawing has.

    Inputs: plane_estimate (3: p1, p2, p4), joint_position_measured (6). Output: force_axis_S (3).
    ``R_GS`` is the sensor's orientation in the tool frame (identity on this station: the sensor
    frame is the flange's, and the tool frame only moves along its z).
    """

    def __init__(self, kinematics, R_GS=np.eye(3)):
        super().__init__()
        self._kin, self._R_GS = kinematics, np.asarray(R_GS, float)
        self.DeclareVectorInputPort("plane_estimate", 3)
        self.DeclareVectorInputPort("joint_position_measured", 6)
        self.DeclareVectorOutputPort("force_axis_S", 3, self._calc)

    def _calc(self, context, output):
        p_hat = self.GetInputPort("plane_estimate").Eval(context)
        R_BS = self._kin.fk_tool(self.GetInputPort("joint_position_measured").Eval(context))[:3, :3] @ self._R_GS
        output.SetFromVector(R_BS.T @ -plane_normal(p_hat))


@TemplateSystem.define("ForceLoop_", T_list=(float, AutoDiffXd))
def ForceLoop_(T):

    class Impl(LeafSystem_[T]):
        """Force control with vision feed-forward (thesis Fig. 2.4, eqs. 2.47-2.49).

        Inputs: vision_screw (6: the plane-constrained IBVS screw, whose Z part is the
        feed-forward p1 Xdot + p2 Ydot of eq. 2.48), contact_force (1, N), force_mode (1, see
        ``FORCE_MODES``), force_reference (1, N). Output: velocity_screw (6).

        ``feed_forward=False`` (an ablation) drops the vision Z (p1 Xdot + p2 Ydot, eq. 2.48) in
        mode 2, leaving Z to the force loop alone.

        Mode 2 adds ``press_z * K_F (F_r - F)`` along the base z axis (eq. 2.49; the thesis's
        gripper z points down onto the board, press_z = -1); mode 1 (guarded approach) keeps the
        vision X and Y motion and replaces its Z by the approach speed toward the board; mode 3
        retracts straight up; mode 4 stops. Stateless; templated on the scalar type for the
        linearization of the force loop (the saturation at ``max_press_speed`` is inactive
        around the operating point).
        """

        def _construct(self, force_gain=0.01, approach_speed=0.01, retract_speed=0.03, max_press_speed=0.03,
                       press_z=-1.0, feed_forward=True, converter=None):
            LeafSystem_[T].__init__(self, converter)
            self._feed_forward = bool(feed_forward)
            self._K_F, self._v_app, self._v_ret = float(force_gain), float(approach_speed), float(retract_speed)
            self._v_max, self._press = float(max_press_speed), float(press_z)
            self.DeclareVectorInputPort("vision_screw", 6)
            self.DeclareVectorInputPort("contact_force", 1)
            self.DeclareVectorInputPort("force_mode", 1)
            self.DeclareVectorInputPort("force_reference", 1)
            self.DeclareVectorOutputPort("velocity_screw", 6, self._calc)

        def _construct_copy(self, other, converter=None):
            Impl._construct(self, other._K_F, other._v_app, other._v_ret, other._v_max, other._press,
                            other._feed_forward, converter=converter)

        def _calc(self, context, output):
            vision = list(self.GetInputPort("vision_screw").Eval(context))
            mode = int(round(_scalar_value(self.GetInputPort("force_mode").Eval(context)[0])))
            zero = 0.0 * vision[0]
            screw = list(vision) if mode in (0, 1, 2) else [zero] * 6
            if mode == 1:
                screw[2] = zero + self._press * self._v_app
            elif mode == 2:
                if not self._feed_forward:
                    screw[2] = zero                                   # ablation: no eq. 2.48 term
                F = self.GetInputPort("contact_force").Eval(context)[0]
                F_r = self.GetInputPort("force_reference").Eval(context)[0]
                dz = force_rate(F_r, F, self._K_F)                     # eq. 2.47
                dz = min(max(dz, -self._v_max), self._v_max)
                screw[2] = screw[2] + self._press * dz                # eq. 2.49
            elif mode == 3:
                screw = [zero] * 6
                screw[2] = zero - self._press * self._v_ret
            output.SetFromVector(np.array(screw))

    return Impl


ForceLoop = ForceLoop_[None]


class PlaneEstimator(LeafSystem):
    """Recursive least-squares estimate of the board plane Z = p1 X + p2 Y + p4 (eqs. 2.50-2.51).

    In contact it adds a contact row from the pen tip's kinematic position (forward kinematics
    of the measured joints and the nominal grasp) corrected by the spring compression F / k_z,
    and, while the pen moves toward the next dot, a look-ahead row from the unconstrained 3-DOF
    vision velocity (the "look-ahead" of the vision system).

    Inputs: joint_position_measured (6), contact_force (1, N, along the pen axis: the spring's
    force), lookahead_velocity (3), estimator_enable (1: 0 off, 1 contact rows only, 2 contact +
    look-ahead), feature_valid (2).

    Contact rows are added only in contact (F above ``contact_force_min``). A look-ahead row
    v / |v| is added only when both cameras measured the pen this sample; its standard deviation
    grows as the remaining distance |v| shrinks (``depth_std_m / |v|``): its slope comes from the
    stereo depth, which a 1 px disparity error changes by about 13 mm at 2 m (depth_std_m 2 cm:
    trusted more, the rows disturbed the plane, and the force, right after the first contact).
    The look-ahead points at the target dot as its own stereo images place it (the
    supervisor's ``lookahead_reference``), never at the servo's reference, which lies on the
    plane estimate and would only echo the estimate back. Look-ahead rows start
    ``lookahead_after_contact_s`` after the first contact row (our choice; the thesis does not
    say): until the contact rows anchor the plane at the pen, rows toward the first dot, which
    carry that dot's stereo depth error, tilt the plane the force loop is settling on (default
    scenario: first-contact overshoot 0.15 N with them from the start, 0.07 N without).
    The drawing starts it (:meth:`reset`) from
    :func:`~vfdrake.control.plane_rls.plane_prior_from_dots`: horizontal at the detected dots,
    its uncertainty stated at the board, tilted by the look-ahead rows of the planned segments.
    Outputs: plane_estimate (3: p1, p2, p4), plane_covariance (9: P row-major, the RLS's
    covariance of p_hat). The state holds p_hat (3), P (9), the first contact row's time
    (1, NaN before) and the cap on trace(P) (1: trace(P0)).
    """

    def __init__(self, period, kinematics, tip_G, k_z, p_hat0, P0=(4e-3, 4e-3, 4e-4), forgetting_factor=1.0,
                 use_contact_rows=True, use_lookahead_rows=True, contact_std_m=5e-4, lookahead_std=0.02,
                 tip_radius=0.0, fixed=False, contact_force_min=0.5, depth_std_m=0.02, min_lookahead_m=0.02,
                 lookahead_after_contact_s=1.0):
        super().__init__()
        self._kin, self._tip_G, self._k = kinematics, np.asarray(tip_G, float), float(k_z)
        self._r = float(tip_radius)
        self._options = dict(forgetting_factor=forgetting_factor, use_contact_rows=use_contact_rows,
                             use_lookahead_rows=use_lookahead_rows, contact_std_m=contact_std_m,
                             lookahead_std=lookahead_std, keep_history=False)
        self._fixed = bool(fixed)
        self._F_min, self._depth_std, self._min_v = float(contact_force_min), float(depth_std_m), float(min_lookahead_m)
        self._lookahead_delay = float(lookahead_after_contact_s)
        self.DeclareVectorInputPort("joint_position_measured", 6)
        self.DeclareVectorInputPort("contact_force", 1)
        self.DeclareVectorInputPort("lookahead_velocity", 3)
        self.DeclareVectorInputPort("estimator_enable", 1)
        self.DeclareVectorInputPort("feature_valid", 2)
        self._state = self.DeclareDiscreteState(self._initial_state(p_hat0, P0))
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._update)
        self.DeclareVectorOutputPort("plane_estimate", 3, self._calc, prerequisites_of_calc={self.xd_ticket()})
        self.DeclareVectorOutputPort("plane_covariance", 9, lambda context, output: output.SetFromVector(
            context.get_discrete_state(self._state).get_value()[3:12]), prerequisites_of_calc={self.xd_ticket()})

    @staticmethod
    def _initial_state(p_hat0, P0):
        P0 = np.asarray(P0, float)
        P0 = np.diag(P0) if P0.shape == (3,) else P0.reshape(3, 3)
        return np.concatenate([np.asarray(p_hat0, float).reshape(3), P0.ravel(), [np.nan, np.trace(P0)]])

    def reset(self, context, p_hat0, P0):
        """Restart the estimate at ``p_hat0`` (3,) with covariance ``P0`` ((3,) diagonal or (3, 3));
        the covariance-trace cap (anti wind-up under forgetting) becomes trace(P0)."""
        context.get_mutable_discrete_state(self._state).set_value(self._initial_state(p_hat0, P0))

    def _calc(self, context, output):
        output.SetFromVector(context.get_discrete_state(self._state).get_value()[:3])

    def _update(self, context, discrete_state):
        x = context.get_discrete_state(self._state).get_value()
        enable = int(round(self.GetInputPort("estimator_enable").Eval(context)[0]))
        if self._fixed or enable == 0:
            return
        rls = PlaneRls(p_hat0=x[:3], P0=x[3:12].reshape(3, 3), max_covariance_trace=x[13], **self._options)
        q = self.GetInputPort("joint_position_measured").Eval(context)
        F = self.GetInputPort("contact_force").Eval(context)[0]
        p_tip = transform_points(self._kin.fk_tool(q), self._tip_G[None, :])[0] - np.array([0, 0, self._r])
        t_contact = x[12]
        if F > self._F_min:
            rls.add_contact(p_tip, F, self._k, press_direction_z=-1.0, t=context.get_time())
            if not np.isfinite(t_contact):
                t_contact = context.get_time()
        valid_port = self.GetInputPort("feature_valid")
        measured = (not valid_port.HasValue(context)) or bool(np.all(valid_port.Eval(context) > 0.5))
        if enable >= 2 and measured and context.get_time() >= t_contact + self._lookahead_delay:
            v = np.asarray(self.GetInputPort("lookahead_velocity").Eval(context), float)
            speed = float(np.linalg.norm(v)) if np.all(np.isfinite(v)) else 0.0
            if speed > self._min_v:
                rls.lookahead_std = max(self._options["lookahead_std"], self._depth_std / speed)
                rls.add_lookahead(v, t=context.get_time())
        discrete_state.get_mutable_vector(self._state).set_value(
            np.concatenate([rls.theta, rls.P.ravel(), [t_contact, x[13]]]))


class DrawSupervisor(LeafSystem):
    """Sequences the drawing (thesis 3.3): transport, guarded approach, segments, lift; safety.

    References (camera-major [u1 v1 u2 v2] of the pen tip per target) are set from outside
    after the board dots are detected in the images (:meth:`set_targets`): target 0 is the
    pre-contact point above the first dot, targets 1..n the dots in drawing order.

    Inputs: contact_force (1), feature_positions (4), feature_valid (2), ibvs_status (4).
    Outputs: servo_mode (1), feature_reference (4), force_mode (1), estimator_enable (1),
    ft_tare_request (1), speed_limit (1, m/s: transport or drawing speed), joint_waypoint (7:
    [active, q]), phase (2: [phase index, segment index]), lookahead_reference (4: while drawing,
    the current dot's references from its stereo images alone, for the look-ahead rows; NaN
    otherwise).

    Optional first phase ``reorient`` (:meth:`set_reorient`): a joint-space move to the ready
    pose (the held pen turned toward the board), then ``ready`` until the targets are set.
    """

    def __init__(self, period, max_targets=16, contact_threshold=0.5, loss_threshold=0.1, force_limit=15.0,
                 segment_done_px=0.25, segment_done_samples=3, transport_done_px=1.0, timeout_s=40.0,
                 lost_samples=8, lift_seconds=1.5, lookahead=True, settle_seconds=0.4, transport_speed=0.08,
                 draw_speed=0.02, calibration=None, force_limit_samples=2, hard_force_limit=None,
                 stall_seconds=2.0, stall_px=1.0, tare_seconds=0.5, contact_samples=2):
        super().__init__()
        # The guarded approach declares contact after contact_samples consecutive samples above
        # contact_threshold: in free air the filtered F/T noise has a std of about 0.15 N (the
        # thesis's low signal-to-noise ratio), so single samples reach 0.5 N (a sweep trial went
        # into force control 2 s before touching the board); the board adds about 0.27 N per
        # sample at the approach speed, so the second sample costs little overshoot.
        self._contact_samples = max(1, int(contact_samples))
        # The tare averages the sensor over tare_seconds at rest: its error is a force bias for
        # the whole drawing (default F/T noise, 200 seeds: std 0.022 N over 0.5 s, 0.011 N over
        # 2 s). Force RMS with 2 s against 0.5 s, seeds 0 / 1 / 2: 0.034 / 0.046 / 0.040 N against
        # 0.040 / 0.039 / 0.044 N (no consistent gain; other per-run offsets of ~0.02 N remain).
        self._tare_seconds = float(tare_seconds)
        # Force safety stop: above force_limit for force_limit_samples consecutive samples, or
        # above hard_force_limit (default 2 x force_limit) once. A spike shorter than one F/T
        # sample period (the controller reads every other 30 Hz sample) shows in one controller
        # sample only, so a glitch below the hard limit never stops the task; an impact (a board
        # shift reads ~43 N) still stops at once.
        self._limit_samples = max(1, int(force_limit_samples))
        self._hard_limit = 2.0 * float(force_limit) if hard_force_limit is None else float(hard_force_limit)
        # [samples above the force limit, samples the visual servo has been holding] (faults),
        # [smallest image error of the segment, time it was reached] (stall detection)
        self._counts = self.DeclareDiscreteState([0.0, 0.0, np.inf, 0.0])
        # A segment also ends when its image error is below stall_px and has not improved for
        # stall_seconds: the plane-constrained servo has come as close as its constraint allows
        # (a residual disparity from the plane estimate's error at the dot is not reachable).
        self._stall_s, self._stall_px = float(stall_seconds), float(stall_px)
        self._h = float(period)
        self._max = int(max_targets)
        self._contact, self._loss, self._limit = float(contact_threshold), float(loss_threshold), float(force_limit)
        self._seg_px, self._seg_n, self._transport_px = float(segment_done_px), int(segment_done_samples), \
            float(transport_done_px)
        self._timeout, self._lost_samples, self._lift = float(timeout_s), int(lost_samples), float(lift_seconds)
        self._lookahead, self._settle = bool(lookahead), float(settle_seconds)
        self._speeds = (float(transport_speed), float(draw_speed))
        self.DeclareVectorInputPort("contact_force", 1)
        self.DeclareVectorInputPort("feature_positions", 4)
        self.DeclareVectorInputPort("feature_valid", 2)
        self.DeclareVectorInputPort("ibvs_status", 4)
        # state: phase, segment, phase start, count, lost count, n_targets, first contact time,
        #        tare flag, targets (4 * max)
        self._T0 = 8
        self._W0 = self._T0 + 4 * self._max          # reorient waypoints q (6 * MAX_WAYPOINTS), count, index
        self._G0 = self._W0 + 6 * self.MAX_WAYPOINTS + 2   # dot images (4 * max), marker offset (3), radius
        self._calibration = calibration
        self._plane_std_floor = 5e-4      # m: the contact rows' own scatter (kinematics, spring)
        self.DeclareVectorInputPort("joint_position_measured", 6)
        self.DeclareVectorInputPort("plane_estimate", 3)
        self.DeclareVectorInputPort("plane_covariance", 9)
        self._state = self.DeclareDiscreteState(np.concatenate([[0, 0, 0, 0, 0, 0, np.nan, 0],
                                                                np.full(4 * self._max, np.nan),
                                                                np.zeros(6 * self.MAX_WAYPOINTS + 2),
                                                                np.full(4 * self._max + 4, np.nan)]))
        self.DeclarePeriodicDiscreteUpdateEvent(self._h, 0.0, self._update)
        tick = {self.xd_ticket()}
        self.DeclareVectorOutputPort("servo_mode", 1, self._calc_mode, prerequisites_of_calc=tick)
        self.DeclareVectorOutputPort("feature_reference", 4, self._calc_reference, prerequisites_of_calc=tick)
        self.DeclareVectorOutputPort("lookahead_reference", 4, self._calc_lookahead_reference,
                                     prerequisites_of_calc=tick)
        self.DeclareVectorOutputPort("force_mode", 1, self._calc_force_mode, prerequisites_of_calc=tick)
        self.DeclareVectorOutputPort("estimator_enable", 1, self._calc_estimator, prerequisites_of_calc=tick)
        self.DeclareVectorOutputPort("ft_tare_request", 1, self._calc_tare, prerequisites_of_calc=tick)
        self.DeclareVectorOutputPort("speed_limit", 1, self._calc_speed, prerequisites_of_calc=tick)
        self.DeclareVectorOutputPort("joint_waypoint", 7, self._calc_waypoint, prerequisites_of_calc=tick)
        self.DeclareVectorOutputPort("phase", 2, self._calc_phase, prerequisites_of_calc=tick)
        self.log = []

    #: Joint-space waypoints of the ``reorient`` phase at most.
    MAX_WAYPOINTS = 4

    def set_reorient(self, context, q_waypoints):
        """Start with joint-space moves through ``q_waypoints`` ((n, 6) or (6,), the last one the
        ready pose; phase ``reorient``), then wait in ``ready``."""
        q_waypoints = np.atleast_2d(np.asarray(q_waypoints, float))
        if q_waypoints.shape[1] != 6 or not 1 <= len(q_waypoints) <= self.MAX_WAYPOINTS:
            raise ValueError(f"set_reorient: need 1 to {self.MAX_WAYPOINTS} waypoints of 6 joints, got shape "
                             f"{q_waypoints.shape}")
        if not np.all(np.isfinite(q_waypoints)):
            raise ValueError("set_reorient: waypoints must be finite")
        x = context.get_discrete_state(self._state).get_value().copy()
        x[self._W0:self._W0 + q_waypoints.size] = q_waypoints.ravel()
        x[self._W0 + 6 * self.MAX_WAYPOINTS:self._W0 + 6 * self.MAX_WAYPOINTS + 2] = [len(q_waypoints), 0]
        x[0], x[2] = DRAW_PHASES.index("reorient"), context.get_time()
        context.get_mutable_discrete_state(self._state).set_value(x)

    def _current_waypoint(self, x):
        k = int(x[self._W0 + 6 * self.MAX_WAYPOINTS + 1])
        return x[self._W0 + 6 * k:self._W0 + 6 * k + 6]

    def _calc_waypoint(self, context, output):
        x = self._x(context)
        active = 1.0 if DRAW_PHASES[int(x[0])] == "reorient" else 0.0
        output.SetFromVector(np.concatenate([[active], self._current_waypoint(x)]))

    def set_targets(self, context, targets, dots_uv=None, marker_offset_B=None, tip_radius=0.0):
        """targets: (n, 4) tip image references; row 0 above the first dot, then the dots.

        With ``dots_uv`` (n - 1, 4: each dot's measured image position [u1 v1 u2 v2]), the
        marker offset (tip centre -> tracked marker, base frame) and the calibration given at
        construction, the references of the dots are recomputed every sample on the plane
        estimate: the dot is re-triangulated from its two images with the estimated plane as a
        prior weighted by the plane's height uncertainty there (the RLS covariance, input
        ``plane_covariance``; :func:`vfdrake.vision.triangulation.triangulate_with_plane_prior`;
        without that input, on the plane), and the reference is the marker's image with the tip
        there (thesis 2.21-2.23). The constrained servo's target
        then lies on its constraint surface (a target 1 mm off that surface would leave a depth
        residual the 2-DOF solve turns into an error of ~2 mm along the board), and the dot's
        stereo depth error, larger than its error across the rays, no longer shifts the dot
        along the board. The point's X, Y come from that fit and its Z from the estimated plane,
        so that the reference is reachable by the plane-constrained servo.
        """
        targets = np.asarray(targets, float).reshape(-1, 4)
        if targets.shape[0] > self._max:
            raise ValueError(f"at most {self._max - 1} dots, got {targets.shape[0] - 1}")
        x = context.get_discrete_state(self._state).get_value().copy()
        x[self._T0:self._T0 + targets.size] = targets.ravel()
        if dots_uv is not None and self._calibration is not None:
            dots_uv = np.asarray(dots_uv, float).reshape(-1, 4)
            x[self._G0:self._G0 + dots_uv.size] = dots_uv.ravel()
            x[self._G0 + 4 * self._max:self._G0 + 4 * self._max + 3] = marker_offset_B
            x[self._G0 + 4 * self._max + 3] = tip_radius
        x[5] = targets.shape[0]
        # Tare the F/T sensor first, with the arm at rest (a tare while the arm accelerates would
        # put the tool's inertial force into the offset), then transport.
        x[0], x[1], x[2] = DRAW_PHASES.index("tare"), 0, context.get_time()
        context.get_mutable_discrete_state(self._state).set_value(x)

    def _x(self, context):
        return context.get_discrete_state(self._state).get_value()

    def phase_name(self, context):
        return DRAW_PHASES[int(self._x(context)[0])]

    def first_contact_time(self, context):
        return float(self._x(context)[6])

    def _calc_phase(self, context, output):
        output.SetFromVector(self._x(context)[:2])

    def _calc_mode(self, context, output):
        phase = DRAW_PHASES[int(self._x(context)[0])]
        # The approach servoes in 3 DOF on the hover target: its X, Y are unbiased by the
        # descent (the 3-DOF solve attributes the height difference to Z, which the force loop
        # replaces by the approach speed).
        output.SetAtIndex(0, {"transport": 3.0, "approach": 3.0, "draw": 2.0}.get(phase, 0.0))

    def _calc_reference(self, context, output):
        x = self._x(context)
        k = int(x[1])
        ref = x[self._T0 + 4 * k:self._T0 + 4 * k + 4]
        phase = DRAW_PHASES[int(x[0])]
        if phase == "draw" and k >= 1 and np.isfinite(x[self._G0 + 4 * (k - 1)]):
            port = self.GetInputPort("plane_estimate")
            if port.HasValue(context):
                cov = self.GetInputPort("plane_covariance")
                P = np.asarray(cov.Eval(context)).reshape(3, 3) if cov.HasValue(context) else None
                ref = self._reference_on_plane(x, k - 1, port.Eval(context), P)
        output.SetFromVector(np.where(np.isfinite(ref), ref, 0.0))

    def _calc_lookahead_reference(self, context, output):
        """While drawing toward dot k: the dot's own references, from its stereo images alone
        (set_targets' rows; the look-ahead of eq. 2.51 must not see the plane estimate)."""
        x = self._x(context)
        k = int(x[1])
        if DRAW_PHASES[int(x[0])] == "draw" and k >= 1:
            output.SetFromVector(x[self._T0 + 4 * k:self._T0 + 4 * k + 4])
        else:
            output.SetFromVector(np.full(4, np.nan))

    def _reference_on_plane(self, x, j, p_hat, P=None):
        from ..camera import project_points
        from ..tool_geometry import marker_points_at_dots
        from ..vision.triangulation import triangulate_on_plane, triangulate_points, triangulate_with_plane_prior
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
            free = triangulate_points(*args).p_W[0]
            phi = np.array([free[0], free[1], 1.0])
            sigma = math.sqrt(max(float(phi @ P @ phi), 0.0)) + self._plane_std_floor
            p_contact = triangulate_with_plane_prior(*args, p_hat, sigma)[0]
            # On the estimated plane at that X, Y: the plane-constrained servo can reach it.
            p_contact[2] = p_hat[0] * p_contact[0] + p_hat[1] * p_contact[1] + p_hat[2]
        p_marker = marker_points_at_dots(p_contact, n, r, offset)[0]
        uv1 = project_points(cal["K1"], cal["X_BC1"], p_marker[None, :])[0]
        uv2 = project_points(cal["K2"], cal["X_BC2"], p_marker[None, :])[0]
        return np.concatenate([uv1, uv2])

    def _calc_force_mode(self, context, output):
        phase = DRAW_PHASES[int(self._x(context)[0])]
        output.SetAtIndex(0, {"transport": 0.0, "approach": 1.0, "draw": 2.0, "lift": 3.0,
                              "safety_stop": 3.0}.get(phase, 4.0))

    def _calc_estimator(self, context, output):
        phase = DRAW_PHASES[int(self._x(context)[0])]
        output.SetAtIndex(0, (2.0 if self._lookahead else 1.0) if phase == "draw" else 0.0)

    def _calc_speed(self, context, output):
        phase = DRAW_PHASES[int(self._x(context)[0])]
        output.SetAtIndex(0, self._speeds[0] if phase == "transport" else self._speeds[1])

    def _calc_tare(self, context, output):
        output.SetAtIndex(0, self._x(context)[7])

    def _update(self, context, discrete_state):
        x = self._x(context).copy()
        t = context.get_time()
        phase = DRAW_PHASES[int(x[0])]
        F = self.GetInputPort("contact_force").Eval(context)[0]
        valid = self.GetInputPort("feature_valid").Eval(context) > 0.5
        x[7] = 0.0

        def go(new_phase, message=""):
            x[0], x[2], x[3] = DRAW_PHASES.index(new_phase), t, 0
            self.log.append((t, new_phase, message))

        if phase in ("transport", "approach", "draw"):
            x[4] = x[4] + 1 if not valid.any() else 0
            counts = context.get_discrete_state(self._counts).get_value().copy()
            counts[0] = counts[0] + 1 if F > self._limit else 0
            # IBVS holding (status 3: too few feature rows, e.g. one camera lost in the 3-DOF phases).
            counts[1] = counts[1] + 1 if self.GetInputPort("ibvs_status").Eval(context)[0] == 3 else 0
            discrete_state.get_mutable_vector(self._counts).set_value(counts)
            if F > self._hard_limit:
                go("safety_stop", f"force {F:.1f} N above the hard {self._hard_limit:.0f} N limit: stop and retract")
            elif counts[0] >= self._limit_samples:
                go("safety_stop", f"force {F:.1f} N above the {self._limit:.0f} N limit for {int(counts[0])} "
                                  "samples: stop and retract")
            elif x[4] >= self._lost_samples:
                go("safety_stop", f"pen tip lost in both cameras for {int(x[4])} samples: stop and retract")
            elif counts[1] >= self._lost_samples:
                go("safety_stop", f"visual servo holding (too few valid feature rows) for {int(counts[1])} "
                                  "samples: stop and retract")
            elif t - x[2] > self._timeout:
                go("safety_stop", f"{phase} took longer than {self._timeout:.0f} s: stop and retract")
        phase = DRAW_PHASES[int(x[0])]
        k = int(x[1])
        # Image error of the rows the IBVS uses (camera 2's v row is the redundant epipolar one).
        status = self.GetInputPort("ibvs_status").Eval(context)
        err_max = float(status[2]) if np.isfinite(status[2]) and status[0] != 3 else np.inf
        if phase == "tare":
            x[7] = 1.0                                           # request: tare in free space, at rest
            if t - x[2] >= self._tare_seconds:
                x[7] = 0.0
                go("transport", "F/T sensor tared at rest")
        elif phase == "transport":
            x[3] = x[3] + 1 if err_max < self._transport_px else 0
            if x[3] >= 3 and t - x[2] > self._settle:
                go("approach", f"above the first dot (|e| {err_max:.2f} px): guarded approach")
        elif phase == "approach":
            x[3] = x[3] + 1 if F > self._contact else 0
            if x[3] >= self._contact_samples:
                x[6] = t - (self._contact_samples - 1) * self._h     # the first sample above
                x[1] = 2 if int(x[5]) > 2 else 1
                go("draw", f"contact at {F:.2f} N ({int(x[3])} samples above {self._contact:.2f} N): "
                           "drawing segment 1")
        elif phase == "draw":
            x[3] = x[3] + 1 if err_max < self._seg_px else 0
            counts = discrete_state.get_mutable_vector(self._counts).get_value().copy()
            if err_max < 0.95 * counts[2]:                          # progress (inf at a segment's start)
                counts[2], counts[3] = err_max, t
            stalled = err_max < self._stall_px and t - counts[3] > self._stall_s
            if x[3] >= self._seg_n or stalled:
                how = (f"|e| {err_max:.2f} px" if not stalled or x[3] >= self._seg_n else
                       f"|e| {err_max:.2f} px, no progress for {t - counts[3]:.1f} s: as close as the "
                       "plane-constrained servo gets")
                if k + 1 < int(x[5]):
                    x[1] = k + 1
                    self.log.append((t, "draw", f"dot {k} reached ({how}): segment {k}"))
                    x[3] = 0
                    x[2] = t
                    counts[2], counts[3] = np.inf, t
                else:
                    go("lift", f"last dot reached ({how}): lift")
            discrete_state.get_mutable_vector(self._counts).set_value(counts)
        elif phase == "lift" and t - x[2] > self._lift:
            go("done")
        elif phase == "reorient":
            q = self.GetInputPort("joint_position_measured").Eval(context)
            count_at = self._W0 + 6 * self.MAX_WAYPOINTS
            if np.max(np.abs(q - self._current_waypoint(x))) < 2e-3:
                if x[count_at + 1] + 1 < x[count_at]:
                    x[count_at + 1] += 1                                # on to the next waypoint
                else:
                    go("ready", "ready pose reached: detecting the board dots")
        discrete_state.get_mutable_vector(self._state).set_value(x)
