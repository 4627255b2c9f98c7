"""Drake systems of the visual servo: the IBVS controller and the screw-to-joint-trajectory block.

Thin wrappers over :class:`vfdrake.control.ibvs.IbvsController` (thesis eqs. 2.16-2.25) and
:class:`vfdrake.control.screw_trajectory.ScrewTrajectoryGenerator` (eqs. 2.26-2.31). Both run at
the controller rate: the IBVS block is a pure function of its inputs (evaluated only when the
trajectory block samples it), the trajectory block holds its references between samples.

Port layouts (camera-major, like :class:`vfdrake.systems.feature_tracker.FeatureTracker`):
feature vectors are ``[cam1 u1 v1 ... un vn, cam2 u1 v1 ...]`` (px), validity ``[cam1 f1..fn,
cam2 f1..fn]`` (0/1). Screws are ``[T (m/s); Omega (rad/s)]`` in the robot base frame B,
referenced at the tool origin (the gripper's tool centre G), so that omega_z turns the gripper
about its own vertical axis.
"""
from __future__ import annotations

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import LeafSystem, ValueProducer

from ..control.ibvs import IBVS_MODES, IbvsController, IbvsResult, saturate_screw
from ..control.pen_orientation import (ORIENTATION_MODES, marker_shift_B, normal_alignment_rate,
                                      screw_about_tip_at_reference, shift_image_references)
from ..control.screw_trajectory import ScrewTrajectoryGenerator, joint_move_velocity
from ..geometry import transform_points
from ..vision.triangulation import StereoTriangulator
from ..vision.kalman import TRACK_GATED, TRACK_MISSED, TRACK_REASONS

__all__ = ["IbvsControllerSystem", "ScrewToJointTrajectory", "SERVO_MODE_CODES", "IBVS_STATUS_CODES"]

#: Codes of the ``servo_mode`` input (a 1-vector): 0 = hold (zero screw).
SERVO_MODE_CODES = {0: "hold", 6: "6dof", 4: "4dof", 3: "3dof", 2: "plane"}
#: Codes of the first entry of ``ibvs_status``.
IBVS_STATUS_CODES = {0: "ok", 1: "saturated", 2: "damped", 3: "hold"}
#: A joint move restarts its reference from the measured joints when they are further than this
#: from it, rad (the lag of a move at the wrist's speed is up to 0.3 rad).
JOINT_MOVE_RESET_RAD = 0.5
_STATUS_TO_CODE = {v: k for k, v in IBVS_STATUS_CODES.items()}
_COASTING_CODES = [TRACK_REASONS.index(TRACK_MISSED), TRACK_REASONS.index(TRACK_GATED)]


class IbvsControllerSystem(LeafSystem):
    """Image-based visual servo (thesis Fig. 2.2): image error -> velocity screw.

    Parameters
    ----------
    calibration : dict
        ``K1``, ``K2`` (3, 3) and ``X_BC1``, ``X_BC2`` (4, 4): from the calibration file, never
        from the scenario's ground truth (except in an explicitly "ideal" run).
    kinematics : vfdrake.kinematics.ArmKinematics
        With the tool frame G set (``fk_tool``): depths and the screw reference point come from
        forward kinematics of the measured joints (thesis after eq. 2.19).
    model_points_G : array_like, shape (n, 3)
        The tracked features in the tool frame G, m (gripper dots, or the pen tip).
    gain : float
        K_v, 1/s (eq. 2.24).
    max_translational_speed, max_angular_speed : float
        Saturation, m/s and rad/s.

    Input ports
    -----------
    feature_positions (4n, px), feature_valid (2n, 0/1), feature_reference (4n, px: y_r),
    joint_position_measured (6, rad), commanded_screw (6: the screw last sent to the robot, for
    the tracker's prediction), servo_mode (1: a key of ``SERVO_MODE_CODES``),
    plane_estimate (3: p1, p2, p4 of Z = p1 X + p2 Y + p4; read in plane mode, and in 3-DOF mode
    with ``orientation="normal"``),
    speed_limit (1, m/s, optional: a lower translational speed limit than the parameter, e.g.
    while drawing), feature_status (2n, optional: the tracker's track status codes; when
    connected, a feature the tracker coasts through a short occlusion counts as usable, at its
    Kalman prediction, and only lost or uninitialised tracks are dropped),
    lookahead_reference (4n, px, optional: the references the look-ahead velocity points to,
    e.g. the images of the target dot itself when the servo's reference is placed on the
    estimated plane; NaN or unconnected: feature_reference).

    Output ports
    ------------
    velocity_screw (6), predicted_image_velocity (4n, px/s: J rdot for the Kalman input,
    eq. 2.35), ibvs_status (4: [status code, condition number, image error RMS px, valid rows]),
    image_error_px (1: the RMS image error of the rows the servo uses, px; NaN when holding),
    lookahead_velocity (3: in plane mode the look-ahead direction of eq. 2.51 toward y_r, the
    look-ahead reference if any, for the plane RLS: the triangulated displacement, m, or
    [J_v^3]^+ (y_r - y) with ``lookahead="jacobian"``; NaN otherwise, and while the stereo check
    drops a feature), stereo_residual_px (n: per feature seen by both cameras, how far the pair
    is from the images of one point, px; NaN otherwise), rejected_features (2n, 0/1,
    camera-major like feature_valid: the features the stereo check dropped this sample).

    The stereo check (``stereo_gate_px``, :class:`~vfdrake.control.ibvs.IbvsController`) tells
    the cameras apart by the model points' images predicted from the forward kinematics of the
    measured joints through the calibration: a camera's feature that is not the image of the
    point the other camera sees, and is far from its prediction while the other is not, is
    dropped (the servo goes on with the other camera's rows).

    6-DOF drawing (``orientation="normal"``, thesis 5.2; :mod:`vfdrake.control.pen_orientation`):
    in the 3-DOF and plane modes the angular part of the screw turns the pen axis toward the
    estimated board normal (``plane_estimate``; gain ``orientation_gain`` 1/s, at most
    ``max_orientation_rate`` rad/s) about the pen tip, while the translational part stays the
    (plane-constrained) IBVS, which then servoes the tip: the references, planned for the
    nominal orientation ``R_BG_nominal``, are shifted by the marker's displacement
    ``(R_BG - R_BG_nominal) w_G`` (R_BG from the measured joints), ``w_G`` the tip-to-marker
    vector: ``marker_from_tip_G`` while pressing (plane mode), ``marker_free_from_tip_G`` in the
    air (3-DOF mode: transport, approach; default the same). The references are planned with the
    spring compressed; in the air the marker sits that much further up the pen axis, which,
    tilted, would also shift the tip along the board (0.9 mm at 10 deg and 5 mm). The IBVS uses
    only the translational Jacobian columns there, which do not depend on the screw's reference
    point; the output screw is referred from the tip to the tool origin (like every screw of
    this block, and the tracker's prediction).
    """

    def __init__(self, calibration, kinematics, model_points_G, gain=1.0, max_translational_speed=0.1,
                 max_angular_speed=0.5, damping=0.05, cond_limit=1e3, lookahead="chord", stereo_gate_px=3.0,
                 orientation="fixed", pen_axis_G=None, tip_G=None, marker_from_tip_G=None, R_BG_nominal=None,
                 orientation_gain=1.0, max_orientation_rate=0.1, marker_free_from_tip_G=None):
        super().__init__()
        if orientation not in ORIENTATION_MODES:
            raise ValueError(f"IbvsControllerSystem: orientation must be one of {ORIENTATION_MODES}, "
                             f"got {orientation!r}")
        self._orientation = orientation
        if orientation == "normal":
            missing = [name for name, value in (("pen_axis_G", pen_axis_G), ("tip_G", tip_G),
                                                ("marker_from_tip_G", marker_from_tip_G),
                                                ("R_BG_nominal", R_BG_nominal)) if value is None]
            if missing:
                raise ValueError(f"IbvsControllerSystem: orientation 'normal' needs {', '.join(missing)}")
            self._pen_axis_G = np.asarray(pen_axis_G, float).reshape(3)
            self._tip_G = np.asarray(tip_G, float).reshape(3)
            self._marker_from_tip_G = {"plane": np.asarray(marker_from_tip_G, float).reshape(3)}
            self._marker_from_tip_G["3dof"] = self._marker_from_tip_G["plane"] if marker_free_from_tip_G is None \
                else np.asarray(marker_free_from_tip_G, float).reshape(3)
            self._R_BG_nominal = np.asarray(R_BG_nominal, float).reshape(3, 3)
            self._orientation_gain = float(orientation_gain)
            self._max_orientation_rate = float(max_orientation_rate)
            if not (self._orientation_gain >= 0 and self._max_orientation_rate > 0):
                raise ValueError(f"IbvsControllerSystem: orientation_gain {orientation_gain} must be >= 0 and "
                                 f"max_orientation_rate {max_orientation_rate} > 0")
        self._K1, self._K2 = np.asarray(calibration["K1"]), np.asarray(calibration["K2"])
        self._X_BC1, self._X_BC2 = np.asarray(calibration["X_BC1"]), np.asarray(calibration["X_BC2"])
        self._kin = kinematics
        self._points = np.atleast_2d(np.asarray(model_points_G, dtype=float))
        n = self._points.shape[0]
        self._n = n
        self._controllers = {mode: IbvsController(self._K1, self._K2, self._X_BC1, self._X_BC2, mode=mode,
                                                  gain=gain, max_translational_speed=max_translational_speed,
                                                  max_angular_speed=max_angular_speed, damping=damping,
                                                  cond_limit=cond_limit, lookahead=lookahead,
                                                  stereo_gate_px=stereo_gate_px)
                             for mode in IBVS_MODES}
        # The port objects are kept: the hot paths do not look them up by name.
        self._input_ports = {name: self.DeclareVectorInputPort(name, size) for name, size in (
            ("feature_positions", 4 * n), ("feature_valid", 2 * n), ("feature_reference", 4 * n),
            ("joint_position_measured", 6), ("commanded_screw", 6), ("servo_mode", 1),
            ("plane_estimate", 3), ("speed_limit", 1), ("feature_status", 2 * n),
            ("lookahead_reference", 4 * n))}
        # The calibration's cameras, checked and inverted once (the same for every mode).
        self._cameras = self._controllers["6dof"].cameras
        self._triangulator = StereoTriangulator(self._K1, self._X_BC1, self._K2, self._X_BC2)
        # The geometry of the measured joints (tool pose, depths, the model points' images),
        # the Jacobian rows at the measured features (for the tracker's prediction and the
        # solve) and one solve per sample serve every output: cache entries in the Context.
        joints = self._input_ports["joint_position_measured"].ticket()
        self._geometry_cache = self.DeclareCacheEntry("ibvs geometry", ValueProducer(
            allocate=lambda: AbstractValue.Make(None), calc=lambda context, value: value.set_value(
                self._calc_geometry(context))), {joints})
        features = self._input_ports["feature_positions"].ticket()
        self._jacobian_cache = self.DeclareCacheEntry("ibvs jacobian rows", ValueProducer(
            allocate=lambda: AbstractValue.Make(None), calc=lambda context, value: value.set_value(
                self._calc_jacobian_rows(context))), {features, self._geometry_cache.ticket()})
        self._solve = self.DeclareCacheEntry("ibvs solve", ValueProducer(
            allocate=lambda: AbstractValue.Make(None), calc=lambda context, value: value.set_value(
                self._result(context))), {self.all_input_ports_ticket(), self._geometry_cache.ticket(),
                                          self._jacobian_cache.ticket()})
        after = {self._solve.ticket()}
        self.DeclareVectorOutputPort("velocity_screw", 6, self._calc_screw, prerequisites_of_calc=after)
        self.DeclareVectorOutputPort("predicted_image_velocity", 4 * n, self._calc_predicted,
                                     prerequisites_of_calc={self._input_ports["commanded_screw"].ticket(),
                                                            self._jacobian_cache.ticket()})
        self.DeclareVectorOutputPort("ibvs_status", 4, self._calc_status, prerequisites_of_calc=after)
        self.DeclareVectorOutputPort("image_error_px", 1, self._calc_image_error, prerequisites_of_calc=after)
        self.DeclareVectorOutputPort("lookahead_velocity", 3, self._calc_lookahead, prerequisites_of_calc=after)
        self.DeclareVectorOutputPort("stereo_residual_px", n, self._calc_stereo_residual, prerequisites_of_calc=after)
        self.DeclareVectorOutputPort("rejected_features", 2 * n, self._calc_rejected, prerequisites_of_calc=after)

    def _calc_geometry(self, context):
        q = self._input_ports["joint_position_measured"].Eval(context)
        X_BG = self._kin.fk_tool(q)
        p_B = transform_points(X_BG, self._points)
        # Where the model points should appear (forward kinematics through the calibration):
        # the stereo check's tie-break between the cameras.
        predicted = self._cameras.project(p_B)
        Z = self._cameras.depths(p_B)
        return X_BG, Z[0], Z[1], predicted

    def _calc_jacobian_rows(self, context):
        """The 6-DOF Jacobian rows at the measured features, both cameras
        (:meth:`~vfdrake.control.ibvs.IbvsController.jacobian_rows`), or None when a feature
        is not finite."""
        y = self._input_ports["feature_positions"].Eval(context).reshape(2, self._n, 2)
        if not np.all(np.isfinite(y)):
            return None
        X_BG, Z1, Z2 = self._geometry(context)
        return self._cameras.jacobian_rows(y, np.stack([Z1, Z2]), X_BG[:3, 3])

    def _geometry(self, context, predicted=False):
        """(X_BG, depths camera 1, depths camera 2[, the model points' predicted images]) of the
        measured joints (a cache entry: one forward kinematics per sample)."""
        geometry = self._geometry_cache.Eval(context)
        return geometry if predicted else geometry[:3]

    def result(self, context):
        """The :class:`vfdrake.control.ibvs.IbvsResult` for the current inputs (cached in the
        Context: the several output ports of one sample share one solve)."""
        return self._solve.Eval(context)

    def _result(self, context):
        n, port = self._n, self._input_ports
        code = int(round(port["servo_mode"].Eval(context)[0]))
        mode = SERVO_MODE_CODES.get(code, "hold")
        if mode == "hold":           # nothing else to evaluate (the other servo may be driving)
            return IbvsResult(np.zeros(6), "hold", "hold: servo mode 0", np.zeros(0), np.zeros(0, int),
                              float("nan"), 1.0, None)
        y = port["feature_positions"].Eval(context).reshape(2, n, 2)
        valid = port["feature_valid"].Eval(context).reshape(2, n) > 0.5
        status_port = port["feature_status"]
        if status_port.HasValue(context):
            status = np.rint(status_port.Eval(context)).astype(int).reshape(2, n)
            valid = valid | (status == _COASTING_CODES[0]) | (status == _COASTING_CODES[1])   # coasting
        y_r = port["feature_reference"].Eval(context).reshape(2, n, 2)
        X_BG, Z1, Z2, predicted = self._geometry(context, predicted=True)
        plane_port = port["plane_estimate"]
        p_hat = None
        if mode == "plane":
            p_hat = plane_port.Eval(context) if plane_port.HasValue(context) else None
        lookahead = None
        lookahead_port = port["lookahead_reference"]
        if mode == "plane" and lookahead_port.HasValue(context):
            y_la = lookahead_port.Eval(context).reshape(2, n, 2)
            lookahead = (y_la[0], y_la[1]) if np.all(np.isfinite(y_la)) else None
        omega = None
        if self._orientation == "normal" and mode in ("plane", "3dof") and plane_port.HasValue(context):
            plane = plane_port.Eval(context)
            if np.all(np.isfinite(plane[:2])):
                omega = normal_alignment_rate(X_BG[:3, :3], self._pen_axis_G, plane, self._orientation_gain,
                                              self._max_orientation_rate)
                # The references of the tip's targets, shifted to where the marker sits with the
                # pen as it is now (the tip fixed): the image error is the tip's error.
                shift = marker_shift_B(X_BG[:3, :3], self._R_BG_nominal, self._marker_from_tip_G[mode])
                y_r = np.stack(shift_image_references(self._cameras, self._triangulator,
                                                      y_r[0], y_r[1], shift))
                if lookahead is not None:
                    lookahead = shift_image_references(self._cameras, self._triangulator,
                                                       lookahead[0], lookahead[1], shift)
        # The Jacobian rows cached for the tracker's prediction serve the solve too (all
        # features finite; otherwise the controller forms them itself).
        rows = self._jacobian_cache.Eval(context)
        res = self._controllers[mode].step(y[0], y[1], y_r[0], y_r[1], Z1, Z2, p_BR=X_BG[:3, 3], p_hat=p_hat,
                                           valid_cam1=valid[0], valid_cam2=valid[1],
                                           lookahead_references=lookahead, predicted_features=predicted,
                                           jacobian_rows=rows)
        limit_port = port["speed_limit"]
        if limit_port.HasValue(context) and res.status != "hold":
            limit = float(limit_port.Eval(context)[0])
            if np.isfinite(limit) and limit > 0:
                screw, scale = saturate_screw(res.screw, limit, np.inf)
                if scale < 1.0:
                    res = res._replace(screw=screw, status="saturated" if res.status == "ok" else res.status,
                                       saturation_scale=res.saturation_scale * scale)
        if omega is not None and res.status != "hold":
            # The translation is the tip's (a translation moves every point alike); the turn is
            # about the tip, referred to the tool origin the trajectory block integrates.
            p_B_tip = X_BG[:3, :3] @ self._tip_G + X_BG[:3, 3]
            res = res._replace(screw=screw_about_tip_at_reference(res.screw[:3], omega, p_B_tip, X_BG[:3, 3]))
        return res

    def _calc_screw(self, context, output):
        output.SetFromVector(self.result(context).screw)

    def _status(self, context):
        res = self.result(context)
        rms = float(np.sqrt(np.mean(res.error ** 2))) if res.error.size else float("nan")
        return [_STATUS_TO_CODE.get(res.status, 3), res.condition_number, rms, res.kept_rows.size]

    def _calc_status(self, context, output):
        output.SetFromVector(self._status(context))

    def _calc_image_error(self, context, output):
        status = self._status(context)
        output.SetAtIndex(0, status[2] if status[0] != 3 else np.nan)

    def _calc_lookahead(self, context, output):
        v = self.result(context).unconstrained_translation
        output.SetFromVector(np.full(3, np.nan) if v is None else v)

    def _calc_stereo_residual(self, context, output):
        residual = self.result(context).stereo_residual
        output.SetFromVector(np.full(self._n, np.nan) if residual is None else residual)

    def _calc_rejected(self, context, output):
        rejected = self.result(context).rejected
        output.SetFromVector(np.zeros(2 * self._n) if rejected is None else rejected.astype(float).ravel())

    def _calc_predicted(self, context, output):
        n = self._n
        port = self._input_ports["commanded_screw"]
        screw = port.Eval(context) if port.HasValue(context) else np.zeros(6)
        if not np.any(screw):
            output.SetFromVector(np.zeros(4 * n))
            return
        rows = self._jacobian_cache.Eval(context)
        if rows is None or not rows[1].all():     # a feature not finite, or not in front of a camera
            output.SetFromVector(np.zeros(4 * n))
            return
        output.SetFromVector(rows[0].reshape(-1, 6) @ screw)


class ScrewToJointTrajectory(LeafSystem):
    """Velocity screw -> one-sample joint trajectory (thesis eqs. 2.26-2.31), held between samples.

    At each sample (period h) it measures q(t), forms X_BG(t+h) = step * X_BG(t), solves the
    closed-form IK and holds the constant joint velocity (q(t+h) - q(t)) / h (eq. 2.31). The
    position reference is the integral of the velocity references sent so far (what the servo's
    interpolator integrates, so the two are consistent) taken at the segment's midpoint,
    q_ref + h v / 2: the servo's outer position loop then sees zero mean error over the segment,
    the linear interpolation of eq. 2.31 on average, without evaluating anything at the plant
    rate. (A position reference built from the measured q(t) would lag the servo's own reference
    by T_rob v and its position loop would slow the arm down.)

    Input ports: velocity_screw (6), joint_position_measured (6), joint_waypoint (7, optional:
    [active flag, q (6)]: while the flag is > 0.5 the block moves the arm straight to q in joint
    space at the joint speed limit instead, e.g. to turn the held pen toward the board).
    Output ports: joint_position_command (6), joint_velocity_command (6), commanded_screw (6:
    the screw actually executed after saturation/holds), trajectory_status (2: [code 0 ok /
    1 scaled / 2 hold, scale]).
    """

    def __init__(self, kinematics, period, q_initial, max_joint_speed=None):
        super().__init__()
        self._generator = ScrewTrajectoryGenerator(kinematics, period, max_joint_speed=max_joint_speed,
                                                   reference="tool")
        self._h = float(period)
        self.DeclareVectorInputPort("velocity_screw", 6)
        self.DeclareVectorInputPort("joint_position_measured", 6)
        self.DeclareVectorInputPort("joint_waypoint", 7)
        self._max_speed = None if max_joint_speed is None else np.broadcast_to(
            np.asarray(max_joint_speed, float), (6,)).copy()
        q0 = np.asarray(q_initial, dtype=float)
        # state: q_command (6), v_command (6), commanded screw (6), status code, scale,
        #        q_reference at the start of the current segment (6)
        self._state = self.DeclareDiscreteState(np.concatenate([q0, np.zeros(6), np.zeros(6), [0.0, 1.0], q0]))
        self.DeclarePeriodicDiscreteUpdateEvent(self._h, 0.0, self._update)
        self.DeclareStateOutputPort("trajectory_state", self._state)  # full state, for logging
        self.DeclareVectorOutputPort("joint_position_command", 6, self._out(0, 6),
                                     prerequisites_of_calc={self.xd_ticket()})
        self.DeclareVectorOutputPort("joint_velocity_command", 6, self._out(6, 12),
                                     prerequisites_of_calc={self.xd_ticket()})
        self.DeclareVectorOutputPort("commanded_screw", 6, self._out(12, 18),
                                     prerequisites_of_calc={self.xd_ticket()})
        self.DeclareVectorOutputPort("trajectory_status", 2, self._out(18, 20),
                                     prerequisites_of_calc={self.xd_ticket()})
        # The input ports by name, looked up once (the callbacks run every control sample).
        self._input_ports = {self.get_input_port(i).get_name(): self.get_input_port(i)
                             for i in range(self.num_input_ports())}

    def _out(self, a, b):
        def calc(context, output):
            output.SetFromVector(context.get_discrete_state(self._state).get_value()[a:b])
        return calc

    def _segment_start(self, context, q):
        """Position reference at the start of this segment: the end of the previous one (the
        integral of the velocity references), or q itself when that is far from the arm (after a
        reset)."""
        x = context.get_discrete_state(self._state).get_value()
        q_reference = x[20:26] + self._h * x[6:12]
        return q.copy() if np.max(np.abs(q_reference - q)) > 0.05 else q_reference

    def _joint_move(self, context, q):
        """(velocity, reference at the segment's start) of a joint-space move toward the
        waypoint (:func:`~vfdrake.control.screw_trajectory.joint_move_velocity`, at half the
        joint speed limit), or None when no waypoint is active."""
        port = self._input_ports["joint_waypoint"]
        if not port.HasValue(context):
            return None
        waypoint = port.Eval(context)
        if waypoint[0] <= 0.5:
            return None
        limit = (self._max_speed if self._max_speed is not None else np.full(6, 1.0)) * 0.5
        x = context.get_discrete_state(self._state).get_value()
        # The move's own reference, kept while the arm lags it (T_rob plus the dead time times
        # the move's speed: up to 0.3 rad at the wrist); restarted from the arm only when far
        # from it (after a reset).
        q_reference = x[20:26] + self._h * x[6:12]
        if np.max(np.abs(q_reference - q)) > JOINT_MOVE_RESET_RAD:
            q_reference, v_previous = q.copy(), np.zeros(6)
        else:
            v_previous = x[6:12]
        return joint_move_velocity(q_reference, v_previous, waypoint[1:], limit, self._h), q_reference

    def _update(self, context, discrete_state):
        q = self._input_ports["joint_position_measured"].Eval(context)
        move = self._joint_move(context, q)
        if move is not None:
            qdot, q_reference = move
            discrete_state.get_mutable_vector(self._state).set_value(
                np.concatenate([q_reference + 0.5 * self._h * qdot, qdot, np.zeros(6), [0.0, 1.0], q_reference]))
            return
        screw = self._input_ports["velocity_screw"].Eval(context)
        step = self._generator.step(q, screw)
        code = {"ok": 0.0, "scaled": 1.0, "hold": 2.0}[step.status]
        executed = screw * step.scale if step.status != "hold" else np.zeros(6)
        q_reference = self._segment_start(context, q)
        q_mid = q_reference + 0.5 * self._h * step.qdot_reference
        discrete_state.get_mutable_vector(self._state).set_value(
            np.concatenate([q_mid, step.qdot_reference, executed, [code, step.scale], q_reference]))
