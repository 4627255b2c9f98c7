"""The plane estimator of the drawing (thesis 2.4, eqs. 2.50-2.51): recursive least squares of
the board's plane, a swappable Drake system.

``vfdrake.build_task_diagram(..., plane_estimator=...)`` accepts any System with the ports of
:class:`PlaneEstimator`.
"""
from __future__ import annotations

import numpy as np
from pydrake.systems.framework import LeafSystem

from ..control.plane_rls import PlaneRls
from ..geometry import transform_points

__all__ = ["PlaneEstimator"]


class PlaneEstimator(LeafSystem):
    """Recursive least-squares estimate of the board plane Z = p1 X + p2 Y + p4 (eqs. 2.50-2.51).

    In contact it adds a contact row from the pen tip's kinematic position (forward kinematics
    of the measured joints and the nominal grasp) corrected by the spring compression F / k_z,
    and, while the pen moves toward the next dot, a look-ahead row from the unconstrained 3-DOF
    vision velocity (the "look-ahead" of the vision system).

    Inputs: joint_position_measured (6, rad), contact_force (1, N, along the pen axis: the
    spring's force), lookahead_velocity (3, m: the look-ahead direction, eq. 2.51),
    estimator_enable (1: 0 off, 1 contact rows only, 2 contact + look-ahead), feature_valid (2,
    0/1), plane_prior (13, optional: [prior id, p_hat0 (3), P0 (9, row-major)]; when the id
    exceeds the one last applied the estimate restarts from that prior at the next update),
    tip_G (3, m, optional: the pen tip's centre in the tool frame as the cameras saw the grasp
    hold it; unconnected or NaN: the constructor's ``tip_G``, the nominal grasp).

    Contact rows are added only in contact (F above ``contact_force_min`` for
    ``contact_settle_s``). When the force comes through a low-pass (``contact_filter_hz``, the
    ForcePipeline's ``pen_axis_force``), the estimator passes the kinematic tip position through
    the same first-order filter, so that a row pairs the filtered force with the tip where the
    filtered force was measured: the contact height Z_tip - F / k_z is linear in both, so the
    filtered row lies on the plane wherever the raw ones do. Only the contact's onset mixes in
    the approach (tip above the board, F = 0): rows start ``contact_settle_s`` (default three
    filter time constants) after F exceeds ``contact_force_min``. (Found on
    models/scenarios/ideal.yaml: the force filtered at 1 Hz with an unfiltered tip tilted the plane
    by 2.1 deg in the first second of contact, slope error RMS 0.51 deg over the drawing.) A look-ahead row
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
    The drawing starts it (input ``plane_prior``, from :class:`~vfdrake.systems.DrawingPlanner`)
    from :func:`~vfdrake.control.plane_rls.plane_prior_from_dots`: horizontal at the detected
    dots, its uncertainty stated at the board, tilted by the look-ahead rows of the planned
    segments. Outputs: plane_estimate (3: p1, p2, p4; ``p_hat0`` until a prior is given),
    plane_covariance (9: P row-major, the RLS's covariance of p_hat). The state holds p_hat (3),
    P (9), the first contact row's time (1, NaN before), the cap on trace(P) (1: trace(P0)) and
    the id of the prior applied last (1), the filtered tip position (3, m, base frame; NaN
    before the first update) and the time the force last rose above ``contact_force_min`` (1,
    NaN while below).
    """

    def __init__(self, period, kinematics, tip_G, k_z, p_hat0, P0=(4e-3, 4e-3, 4e-4), forgetting_factor=1.0,
                 use_contact_rows=True, use_lookahead_rows=True, contact_std_m=5e-4, lookahead_std=0.02,
                 tip_radius=0.0, fixed=False, contact_force_min=0.5, depth_std_m=0.02, min_lookahead_m=0.02,
                 lookahead_after_contact_s=1.0, contact_filter_hz=None, contact_settle_s=None):
        super().__init__()
        self._period = float(period)
        self._b = 0.0 if not contact_filter_hz else float(np.exp(-2.0 * np.pi * float(contact_filter_hz) * period))
        if contact_settle_s is None:
            contact_settle_s = 3.0 / (2.0 * np.pi * float(contact_filter_hz)) if contact_filter_hz else 0.0
        self._settle = float(contact_settle_s)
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
        self.DeclareVectorInputPort("plane_prior", 13)
        self.DeclareVectorInputPort("tip_G", 3)
        self._state = self.DeclareDiscreteState(self._initial_state(p_hat0, P0, 0.0))
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._update)
        self.DeclareVectorOutputPort("plane_estimate", 3, self._calc, prerequisites_of_calc={self.xd_ticket()})
        self.DeclareVectorOutputPort("plane_covariance", 9, lambda context, output: output.SetFromVector(
            context.get_discrete_state(self._state).get_value()[3:12]), prerequisites_of_calc={self.xd_ticket()})
        # The input ports by name, looked up once (the callbacks run every control sample).
        self._input_ports = {self.get_input_port(i).get_name(): self.get_input_port(i)
                             for i in range(self.num_input_ports())}

    @staticmethod
    def _initial_state(p_hat0, P0, prior_id):
        """State of an estimate restarted at ``p_hat0`` (3,) with covariance ``P0`` ((3,) diagonal
        or (3, 3)); the covariance-trace cap (anti wind-up under forgetting) becomes trace(P0)."""
        P0 = np.asarray(P0, float)
        P0 = np.diag(P0) if P0.shape == (3,) else P0.reshape(3, 3)
        return np.concatenate([np.asarray(p_hat0, float).reshape(3), P0.ravel(), [np.nan, np.trace(P0), prior_id],
                               np.full(4, np.nan)])

    @staticmethod
    def prior_vector(prior_id, p_hat0, P0):
        """The ``plane_prior`` input value (13,) for a prior (p_hat0 (3,), P0 (3, 3)) with an id > 0."""
        return np.concatenate([[float(prior_id)], np.asarray(p_hat0, float).reshape(3),
                               np.asarray(P0, float).reshape(9)])

    def _tip(self, context):
        """The tip centre in G: the input ``tip_G`` when connected and finite, else the constructor's."""
        port = self._input_ports["tip_G"]
        if port.HasValue(context):
            tip = np.asarray(port.Eval(context), float)
            if np.all(np.isfinite(tip)):
                return tip
        return self._tip_G

    def _calc(self, context, output):
        output.SetFromVector(context.get_discrete_state(self._state).get_value()[:3])

    def _update(self, context, discrete_state):
        x = context.get_discrete_state(self._state).get_value()
        prior_port = self._input_ports["plane_prior"]
        if prior_port.HasValue(context):
            prior = prior_port.Eval(context)
            if prior[0] > x[14] and np.all(np.isfinite(prior[1:])):
                x = np.concatenate([self._initial_state(prior[1:4], prior[4:13].reshape(3, 3), prior[0])[:15],
                                    x[15:]])
        x = x.copy()
        t = context.get_time()
        q = self._input_ports["joint_position_measured"].Eval(context)
        F = self._input_ports["contact_force"].Eval(context)[0]
        p_tip = transform_points(self._kin.fk_tool(q), self._tip(context)[None, :])[0] - np.array([0, 0, self._r])
        # The tip through the force's filter (it runs whether or not the rows are enabled).
        x[15:18] = p_tip if not np.all(np.isfinite(x[15:18])) else self._b * x[15:18] + (1.0 - self._b) * p_tip
        if F > self._F_min:
            x[18] = t if not np.isfinite(x[18]) else x[18]
        else:
            x[18] = np.nan
        enable = int(round(self._input_ports["estimator_enable"].Eval(context)[0]))
        if self._fixed or enable == 0:
            discrete_state.get_mutable_vector(self._state).set_value(x)
            return
        rls = PlaneRls(p_hat0=x[:3], P0=x[3:12].reshape(3, 3), max_covariance_trace=x[13], **self._options)
        t_contact = x[12]
        if np.isfinite(x[18]) and t - x[18] >= self._settle - 1e-9:
            rls.add_contact(x[15:18], F, self._k, press_direction_z=-1.0, t=t)
            if not np.isfinite(t_contact):
                t_contact = t
        valid_port = self._input_ports["feature_valid"]
        measured = (not valid_port.HasValue(context)) or bool(np.all(valid_port.Eval(context) > 0.5))
        if enable >= 2 and measured and context.get_time() >= t_contact + self._lookahead_delay:
            v = np.asarray(self._input_ports["lookahead_velocity"].Eval(context), float)
            speed = float(np.linalg.norm(v)) if np.all(np.isfinite(v)) else 0.0
            if speed > self._min_v:
                rls.lookahead_std = max(self._options["lookahead_std"], self._depth_std / speed)
                rls.add_lookahead(v, t=context.get_time())
        discrete_state.get_mutable_vector(self._state).set_value(
            np.concatenate([rls.theta, rls.P.ravel(), [t_contact, x[13], x[14]], x[15:]]))
