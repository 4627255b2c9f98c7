"""Velocity screw -> one-sample joint trajectory segment (thesis 2.3, eqs. 2.26-2.31).

Plain numpy, no Drake import.

The screw ``[T; Omega]`` (m/s, rad/s, base frame B) is referenced at a point R (see
:mod:`vfdrake.control.image_jacobian`). Over one sample h the end effector rotates by the
angle-axis vector ``K = h Omega`` (eq. 2.26; rotation matrix eq. 2.27 from scipy through
:func:`vfdrake.geometry.rotation_from_rotvec`) about an axis through R, and R's body point
translates by ``t = h T`` (eq. 2.28). As a left-multiplied step (eqs. 2.29-2.30)::

    X_BG(t+h) = S X_BG(t),   S = [[R_Omega, p_BR - R_Omega p_BR + h T], [0, 1]]

* Referenced at the gripper/tool origin (``p_BR = p_BG``, this package's default for the servo):
  ``R_new = R_Omega R_BG`` and ``p_new = p_BG + h T``.
* Referenced at the base origin (``p_BR = 0``): ``S`` is exactly the thesis's ``T_t^{t+h}`` of
  eq. (2.29) and ``p_new = R_Omega p_BG + h T`` (eq. 2.30).

The two agree when the screws are converted into each other with ``T_G = T_0 + Omega x p_BG``
(the velocity of the gripper origin); they differ only at second order in h.
"""
from __future__ import annotations

from typing import NamedTuple, Protocol, runtime_checkable

import numpy as np

from ..geometry import check_pose, rotation_from_rotvec

__all__ = [
    "ToolKinematics", "screw_step_transform", "integrate_screw", "JointTrajectoryStep",
    "ScrewTrajectoryGenerator", "joint_move_velocity",
]


@runtime_checkable
class ToolKinematics(Protocol):
    """What :class:`ScrewTrajectoryGenerator` needs from the arm's kinematics.

    ``vfdrake.kinematics.ArmKinematics`` provides these (with an extra optional ``X_FT``
    argument). ``ik`` must raise a ``ValueError`` (or subclass, e.g.
    ``vfdrake.kinematics.UnreachableError``) when the pose cannot be reached.
    """

    def fk_tool(self, q) -> np.ndarray:
        """Tool pose X_BT (4, 4) for joint positions q (n,), rad."""
        ...

    def ik(self, X_BT, q_reference) -> np.ndarray:
        """Joint positions q (n,) reaching X_BT, the solution branch nearest q_reference."""
        ...


def _check_screw(screw):
    screw = np.asarray(screw, dtype=float).reshape(-1)
    if screw.size != 6:
        raise ValueError(f"velocity screw must have 6 entries [T; Omega], got {screw.size}")
    return screw


def screw_step_transform(screw, h, p_BR=None):
    """One-sample displacement ``S`` (4, 4) with ``X_BG(t+h) = S X_BG(t)`` (eqs. 2.26-2.29).

    Parameters
    ----------
    screw : array_like, shape (6,)
        ``[T (m/s); Omega (rad/s)]`` in the base frame, referenced at ``p_BR``.
    h : float
        Sample period, s.
    p_BR : array_like, shape (3,), optional
        Reference point (m, base frame); None = base origin (the thesis's eq. 2.29 exactly).

    Returns
    -------
    numpy.ndarray, shape (4, 4)
    """
    screw = _check_screw(screw)
    if not np.all(np.isfinite(screw)):
        raise ValueError("screw_step_transform: velocity screw contains NaN or infinite values")
    R_omega = rotation_from_rotvec(h * screw[3:])          # eqs. 2.26-2.27
    translation = h * screw[:3]                            # eq. 2.28
    if p_BR is not None:
        p_BR = np.asarray(p_BR, dtype=float).reshape(3)
        translation = translation + p_BR - R_omega @ p_BR  # rotation about an axis through R
    S = np.eye(4)
    S[:3, :3] = R_omega
    S[:3, 3] = translation
    return S


def integrate_screw(X_BG, screw, h, p_BR=None):
    """Pose after one sample under a constant screw: ``S X_BG`` (eq. 2.30).

    Parameters
    ----------
    X_BG : array_like, shape (4, 4)
        Current end-effector (gripper/tool) pose in the base frame.
    screw : array_like, shape (6,)
    h : float
        Sample period, s.
    p_BR : array_like, shape (3,) or the string ``"tool"``, optional
        Reference point of the screw; ``"tool"`` uses ``X_BG``'s origin (so
        ``p_new = p_BG + h T``); None is the base origin.

    Returns
    -------
    numpy.ndarray, shape (4, 4)
    """
    X_BG = check_pose(X_BG, "X_BG")
    if isinstance(p_BR, str):
        if p_BR != "tool":
            raise ValueError(f"p_BR must be a point, None or 'tool', got {p_BR!r}")
        p_BR = X_BG[:3, 3]
    X_new = screw_step_transform(screw, h, p_BR) @ X_BG
    X_new[3] = (0.0, 0.0, 0.0, 1.0)
    return X_new


class JointTrajectoryStep(NamedTuple):
    """Output of :meth:`ScrewTrajectoryGenerator.step`.

    Attributes
    ----------
    q_reference : numpy.ndarray, shape (n,)
        Joint position reference q(t+h), rad (equal to q(t) on hold).
    qdot_reference : numpy.ndarray, shape (n,)
        Constant joint velocity (q(t+h) - q(t)) / h over the segment, rad/s (eq. 2.31).
    status : str
        ``"ok"``, ``"scaled"`` (joint speed limit: step shortened along the same screw) or
        ``"hold"`` (no motion; see ``message``).
    message : str
        Human-readable reason (empty when ``"ok"``).
    X_BT_target : numpy.ndarray, shape (4, 4)
        Tool pose the step aims at (the current pose on hold).
    scale : float
        Fraction of the requested step that is executed (1 ok, in (0, 1) scaled, 0 hold).
    """

    q_reference: np.ndarray
    qdot_reference: np.ndarray
    status: str
    message: str
    X_BT_target: np.ndarray
    scale: float


class ScrewTrajectoryGenerator:
    """Turn a velocity screw into a one-sample joint trajectory segment (eqs. 2.26-2.31).

    Each :meth:`step` measures the current tool pose with forward kinematics, applies the
    angle-axis step (eqs. 2.26-2.30), solves the closed-form IK near the current joints and
    returns ``q(t+h)`` and the constant velocity ``(q(t+h) - q(t)) / h`` (eq. 2.31). Safety logic
    (hand-written, not in the thesis): a non-finite screw or an unreachable pose gives a hold
    (``q(t)``, zero velocity) with the reason; a joint-speed limit shortens the step along the
    same screw; an IK solution that jumps to another branch (still too fast after shortening)
    is held as well.

    Parameters
    ----------
    kinematics : ToolKinematics
        Object with ``fk_tool(q)`` and ``ik(X_BT, q_reference)``.
    period : float
        Sample period h, s.
    max_joint_speed : float or array_like, shape (n,), optional
        Joint speed limit, rad/s (None: unlimited).
    reference : {"tool", "base"}
        Reference point of incoming screws: the tool origin (default; matches an
        :class:`~vfdrake.control.ibvs.IbvsController` called with ``p_BR = p_BT``) or the base
        origin (the thesis's eq. 2.30).
    """

    def __init__(self, kinematics, period, max_joint_speed=None, reference="tool"):
        if not (np.isfinite(period) and period > 0.0):
            raise ValueError(f"period must be a positive number of seconds, got {period}")
        if reference not in ("tool", "base"):
            raise ValueError(f"reference must be 'tool' or 'base', got {reference!r}")
        if max_joint_speed is not None:
            max_joint_speed = np.asarray(max_joint_speed, dtype=float)
            if np.any(~(max_joint_speed > 0.0)):
                raise ValueError("max_joint_speed must be positive")
        self.kinematics = kinematics
        self.period = float(period)
        self.max_joint_speed = max_joint_speed
        self.reference = reference

    def _target(self, X_BT, screw, scale):
        p_BR = X_BT[:3, 3] if self.reference == "tool" else None
        return integrate_screw(X_BT, scale * screw, self.period, p_BR)

    def _solve(self, X_target, q_current):
        try:
            q = np.asarray(self.kinematics.ik(X_target, q_current), dtype=float).reshape(-1)
        except ValueError as error:  # includes vfdrake.kinematics.UnreachableError
            return None, f"{type(error).__name__}: {error}"
        if q.shape != q_current.shape or not np.all(np.isfinite(q)):
            return None, "IK returned an invalid joint vector"
        return q, ""

    def _speed_ratio(self, dq):
        if self.max_joint_speed is None:
            return 0.0
        return float(np.max(np.abs(dq) / (self.period * self.max_joint_speed)))

    def step(self, q_current, screw, X_BT_current=None):
        """Joint references for the next sample.

        Parameters
        ----------
        q_current : array_like, shape (n,)
            Measured joint positions q(t), rad.
        screw : array_like, shape (6,)
            ``[T (m/s); Omega (rad/s)]`` in the base frame, referenced as set by ``reference``.
        X_BT_current : array_like, shape (4, 4), optional
            Current tool pose; computed with ``fk_tool(q_current)`` when omitted.

        Returns
        -------
        JointTrajectoryStep
        """
        q_current = np.asarray(q_current, dtype=float).reshape(-1)
        zero = np.zeros_like(q_current)
        if not np.all(np.isfinite(q_current)):
            raise ValueError("q_current contains NaN or infinite values")
        X_BT = check_pose(self.kinematics.fk_tool(q_current) if X_BT_current is None
                          else X_BT_current, "X_BT_current")

        def hold(reason):
            return JointTrajectoryStep(q_current.copy(), zero.copy(), "hold", reason, X_BT.copy(), 0.0)

        screw = _check_screw(screw)
        if not np.all(np.isfinite(screw)):
            return hold("velocity screw contains NaN or infinite values")
        if not np.any(screw):
            return JointTrajectoryStep(q_current.copy(), zero.copy(), "ok", "", X_BT.copy(), 1.0)

        X_target = self._target(X_BT, screw, 1.0)
        q_next, error = self._solve(X_target, q_current)
        if q_next is None:
            return hold(f"unreachable step: {error}")
        scale, status, message = 1.0, "ok", ""
        ratio = self._speed_ratio(q_next - q_current)
        if ratio > 1.0:
            # Shorten the step along the same screw and re-solve the IK.
            scale = 0.999 / ratio
            X_target = self._target(X_BT, screw, scale)
            q_next, error = self._solve(X_target, q_current)
            if q_next is None:
                return hold(f"unreachable shortened step: {error}")
            ratio = self._speed_ratio(q_next - q_current)
            if ratio > 1.1:
                return hold(f"IK solution jumps (joint speed {ratio:.1f} x the limit after "
                            f"shortening the step; branch switch or singularity)")
            if ratio > 1.0:  # residual nonlinearity: final linear shortening in joint space
                q_next = q_current + (q_next - q_current) / ratio
                scale /= ratio
            status = "scaled"
            message = f"joint speed limit: step scaled to {scale:.3f}"
        qdot = (q_next - q_current) / self.period                       # eq. 2.31
        return JointTrajectoryStep(q_next, qdot, status, message, X_target, float(scale))


def joint_move_velocity(q_reference, v_previous, q_goal, speed_limit, period, ramp_seconds=0.4):
    """One control sample of a joint-space move to ``q_goal``: a synchronized trapezoidal profile.

    The move is planned on the position *reference* (the integral of the velocity references
    sent so far), not on the measured joints: the servo follows a consistent reference with its
    lag and no overshoot. Closing the loop on the measured joints at the control rate instead
    (``v = (q_goal - q) / h``, a gain of 1 / h = 15 / s against the servo's 0.1 s lag and 15 ms
    dead time) overshot the ready pose by 38 mm at the end of the reorient in sweep seeds 38 and
    43 (the tip then brushed the board's edge under it). Written here because it is a few lines
    on the controller's own state; it is a standard trapezoidal velocity profile.

    All joints move along the straight line in joint space (they start and arrive together); the
    joint with the longest time at its speed limit sets the pace. The speed fraction ``s``
    (of the limit) rises by ``period / ramp_seconds`` per sample, falls by about as much (the
    largest fraction that can still brake in such steps within ``D``, the remaining time at
    full speed), and the last sample lands exactly on ``q_goal``.

    Parameters
    ----------
    q_reference : array_like, shape (n,)
        Where the position reference is at the start of this sample, rad.
    v_previous : array_like, shape (n,)
        The velocity reference of the previous sample, rad/s (sets where the ramp-up is).
    q_goal : array_like, shape (n,)
        The move's end, rad.
    speed_limit : array_like, shape (n,)
        Joint speeds of the move, rad/s (> 0).
    period : float
        Control period h, s.
    ramp_seconds : float
        Time from rest to the speed limit and back, s.

    Returns
    -------
    numpy.ndarray, shape (n,)
        The velocity reference for this sample, rad/s (zero at the goal).
    """
    q_reference = np.asarray(q_reference, float)
    error = np.asarray(q_goal, float) - q_reference
    limit = np.broadcast_to(np.asarray(speed_limit, float), error.shape)
    h, ramp = float(period), float(ramp_seconds)
    if not (h > 0.0 and ramp > 0.0 and np.all(limit > 0.0)):
        raise ValueError(f"period {h}, ramp_seconds {ramp} and speed_limit {limit} must be positive")
    remaining = float(np.max(np.abs(error) / limit))          # s at full speed, the slowest joint
    if remaining < 1e-12:
        return np.zeros_like(error)
    fraction_before = float(np.max(np.abs(np.asarray(v_previous, float)) / limit))
    # Braking in steps of h / ramp from fraction f covers h (f^2 ramp / h + f) / 2 of the
    # remaining time at full speed: the largest f that still stops on the goal.
    braking = (np.sqrt(0.25 * h * h + 2.0 * ramp * remaining) - 0.5 * h) / ramp
    fraction = min(1.0, fraction_before + h / ramp, braking, remaining / h)
    return error / remaining * fraction
