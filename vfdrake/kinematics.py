"""Forward and inverse kinematics of the IRB-2000-like arm in ``models/irb2000`` (no Drake import).

The thesis (Olsson 2001, Sections 1 and 2.6) uses the robot kinematics twice: forward
kinematics gives the gripper pose ``T_g^b`` from the measured joint angles, and the inverse
kinematics turns the desired pose ``T_g^b(t + h)`` of the visual servo into joint angles
``j(t + h)`` (Section 2.6). This module provides both for the arm model of
``models/irb2000/irb2000.urdf``.

Geometry (base frame B = world, z up; all link frames parallel to B at q = 0)::

    joint1  about +z through (0, 0, 0)
    joint2  about +y through (0, 0, d1)                 shoulder, no offset (a1 = 0)
    joint3  about +y through (0, 0, d1 + a2)            elbow, upper arm vertical at q = 0
    wrist centre at (d4, 0, d1 + a2 + a3)               forearm along +x, elbow offset a3 up
    joint4  about +x, joint5 about +y, joint6 about +x  all through the wrist centre
    flange  at wrist centre + (d6, 0, 0), R_B_flange = RotY(+90 deg) at q = 0
            (flange +z = tool axis = +x_B, flange +x = -z_B, flange +y = +y_B)

so that::

    X_BF(q) = Tz(d1) Rz(q1) Ry(q2) Tz(a2) Ry(q3) T(d4, 0, a3) Rx(q4) Ry(q5) Rx(q6) T(d6, 0, 0) Ry(pi/2)

Positive angles are right-handed about the stated axes: positive q2 leans the upper arm toward
+x, positive q3 tilts the forearm down.

A tool frame T rigidly attached to the flange is described by ``X_FT`` (tool in flange);
every method takes an optional ``X_FT`` overriding the instance's default (identity: the tool
frame is the flange frame). ``X_BT = X_BF @ X_FT``.

The inverse kinematics is a hand-written closed form (Pieper decomposition: the wrist centre
gives q1, q2, q3 by plane geometry; the wrist rotation ``R_36 = Rx(q4) Ry(q5) Rx(q6)`` gives
q4, q5, q6 as X-Y-X Euler angles). It is specific to this arm's geometry, which is why it is
written out here rather than taken from a general numerical solver: it is exact, returns all
(up to 8) solutions and costs microseconds.
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np

from .geometry import check_pose, invert_pose

__all__ = [
    "UnreachableError", "IkSolutions", "ArmKinematics", "DEFAULT_ARM", "JOINT_NAMES",
    "rot_x", "rot_y", "rot_z",
]

JOINT_NAMES = ("joint1", "joint2", "joint3", "joint4", "joint5", "joint6")

_TWO_PI = 2.0 * np.pi


class UnreachableError(ValueError):
    """No inverse-kinematics solution: target out of reach or every solution outside joint limits."""


class IkSolutions(NamedTuple):
    """All closed-form IK solutions of one target pose.

    Attributes
    ----------
    q : numpy.ndarray, shape (k, 6)
        Joint angles in rad, each wrapped to (-pi, pi]. Rows are ordered by branch
        (shoulder front/back, elbow up/down, wrist no-flip/flip); k <= 8 (0 if the wrist
        centre is out of reach).
    within_limits : numpy.ndarray of bool, shape (k,)
        Whether each row (or a 2*pi equivalent of it) lies inside the joint limits.
    """

    q: np.ndarray
    within_limits: np.ndarray


def rot_x(angle):
    """Rotation matrix (3, 3) about +x by ``angle`` rad (right-handed)."""
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_y(angle):
    """Rotation matrix (3, 3) about +y by ``angle`` rad (right-handed)."""
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_z(angle):
    """Rotation matrix (3, 3) about +z by ``angle`` rad (right-handed)."""
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _wrap(angle):
    """Wrap angles (rad) to (-pi, pi]."""
    wrapped = np.mod(np.asarray(angle, dtype=float) + np.pi, _TWO_PI) - np.pi
    return np.where(wrapped <= -np.pi, wrapped + _TWO_PI, wrapped)


# R_{link6, flange}: flange +z = link6 +x (the tool axis).
_R_6F = rot_y(np.pi / 2.0)


class ArmKinematics:
    """Closed-form kinematics of the 6-DOF anthropomorphic arm with a spherical wrist.

    Parameters
    ----------
    d1 : float
        Height of the shoulder axis (joint 2) above the base origin, m.
    a2 : float
        Upper-arm length, joint 2 to joint 3, m (vertical at q = 0).
    a3 : float
        Elbow offset, height of the forearm axis above joint 3 at q = 0, m.
    d4 : float
        Forearm length, joint 3 to the wrist centre along +x at q = 0, m.
    d6 : float
        Wrist centre to flange along the tool axis, m.
    q_lower, q_upper : array_like, shape (6,), optional
        Joint limits in rad. Defaults: q1 +/-170, q2 [-90, 110], q3 [-110, 90], q4 +/-180,
        q5 +/-125, q6 +/-270 deg (the URDF's limits).
    X_FT : array_like, shape (4, 4), optional
        Default tool frame T in the flange frame F; identity when omitted.
    wrist_singular_tolerance : float
        ``|sin q5|`` below which the wrist counts as singular (joint 4 and joint 6 axes aligned);
        there q4 is kept at the reference value and only q4 + q6 (or q4 - q6) is solved.
    """

    def __init__(self, d1=0.75, a2=0.71, a3=0.125, d4=0.85, d6=0.10, q_lower=None, q_upper=None,
                 X_FT=None, wrist_singular_tolerance=1e-9):
        self.d1 = float(d1)
        self.a2 = float(a2)
        self.a3 = float(a3)
        self.d4 = float(d4)
        self.d6 = float(d6)
        for name in ("d1", "a2", "d4"):
            if not (np.isfinite(getattr(self, name)) and getattr(self, name) > 0.0):
                raise ValueError(f"{name} must be a positive finite length in m, got {getattr(self, name)}")
        for name in ("a3", "d6"):
            if not np.isfinite(getattr(self, name)):
                raise ValueError(f"{name} must be finite, got {getattr(self, name)}")
        if q_lower is None:
            q_lower = np.radians([-170.0, -90.0, -110.0, -180.0, -125.0, -270.0])
        if q_upper is None:
            q_upper = np.radians([170.0, 110.0, 90.0, 180.0, 125.0, 270.0])
        self.q_lower = np.asarray(q_lower, dtype=float).reshape(6)
        self.q_upper = np.asarray(q_upper, dtype=float).reshape(6)
        if np.any(self.q_lower > self.q_upper):
            raise ValueError("joint limits: q_lower must not exceed q_upper")
        self.X_FT = np.eye(4) if X_FT is None else check_pose(X_FT, "X_FT").copy()
        self.wrist_singular_tolerance = float(wrist_singular_tolerance)
        # Forearm from joint 3 to the wrist centre, polar form: a3 cos q3 - d4 sin q3 = rho cos(q3 + phi).
        self._rho = float(np.hypot(self.a3, self.d4))
        self._phi = float(np.arctan2(self.d4, self.a3))

    # ------------------------------------------------------------------ helpers
    @property
    def max_wrist_reach(self):
        """Largest shoulder-to-wrist-centre distance a2 + sqrt(a3^2 + d4^2), m (elbow stretched)."""
        return self.a2 + self._rho

    @property
    def min_wrist_reach(self):
        """Smallest shoulder-to-wrist-centre distance |a2 - sqrt(a3^2 + d4^2)|, m (elbow folded)."""
        return abs(self.a2 - self._rho)

    @property
    def max_flange_reach(self):
        """Largest shoulder-to-flange distance max_wrist_reach + |d6|, m."""
        return self.max_wrist_reach + abs(self.d6)

    @property
    def elbow_singular_q3(self):
        """q3 (rad) at which the arm is stretched (elbow singularity): -atan2(d4, a3)."""
        return -self._phi

    def _tool(self, X_FT):
        return self.X_FT if X_FT is None else check_pose(X_FT, "X_FT")

    @staticmethod
    def _check_q(q, name="q"):
        q = np.asarray(q, dtype=float)
        if q.shape != (6,):
            raise ValueError(f"{name}: expected 6 joint angles, got shape {q.shape}")
        if not np.all(np.isfinite(q)):
            raise ValueError(f"{name}: joint angles contain NaN or infinite values")
        return q

    def _frames(self, q):
        """Joint axes, points on them and the flange pose, all in B.

        Returns
        -------
        axes : numpy.ndarray, shape (6, 3)
        points : numpy.ndarray, shape (6, 3)
        X_BF : numpy.ndarray, shape (4, 4)
        """
        q1, q2, q3, q4, q5, q6 = q
        R1 = rot_z(q1)
        R2 = R1 @ rot_y(q2)
        R3 = R2 @ rot_y(q3)
        R4 = R3 @ rot_x(q4)
        R5 = R4 @ rot_y(q5)
        R6 = R5 @ rot_x(q6)
        p_shoulder = np.array([0.0, 0.0, self.d1])
        p_elbow = p_shoulder + R2 @ np.array([0.0, 0.0, self.a2])
        p_wrist = p_elbow + R3 @ np.array([self.d4, 0.0, self.a3])
        axes = np.array([R1[:, 2], R2[:, 1], R3[:, 1], R3[:, 0], R4[:, 1], R5[:, 0]])
        points = np.array([np.zeros(3), p_shoulder, p_elbow, p_wrist, p_wrist, p_wrist])
        X_BF = np.eye(4)
        X_BF[:3, :3] = R6 @ _R_6F
        X_BF[:3, 3] = p_wrist + self.d6 * R6[:, 0]
        return axes, points, X_BF

    # ------------------------------------------------------------ forward kinematics
    def fk(self, q):
        """Flange pose in the base frame.

        Parameters
        ----------
        q : array_like, shape (6,)
            Joint angles, rad.

        Returns
        -------
        X_BF : numpy.ndarray, shape (4, 4)
            Pose of the flange frame F in B (the thesis's ``T_g^b`` when the gripper frame is the flange).
        """
        return self._flange_pose(self._check_q(q))

    def _flange_pose(self, q):
        """X_BF of :meth:`_frames` alone (the same operations, without the joint axes and
        points): forward kinematics runs several times per control sample."""
        q1, q2, q3, q4, q5, q6 = q
        R2 = rot_z(q1) @ rot_y(q2)
        R3 = R2 @ rot_y(q3)
        R6 = R3 @ rot_x(q4) @ rot_y(q5) @ rot_x(q6)
        p_elbow = np.array([0.0, 0.0, self.d1]) + R2 @ np.array([0.0, 0.0, self.a2])
        p_wrist = p_elbow + R3 @ np.array([self.d4, 0.0, self.a3])
        X_BF = np.eye(4)
        X_BF[:3, :3] = R6 @ _R_6F
        X_BF[:3, 3] = p_wrist + self.d6 * R6[:, 0]
        return X_BF

    def fk_tool(self, q, X_FT=None):
        """Tool pose ``X_BT = X_BF(q) @ X_FT`` in the base frame, shape (4, 4).

        Parameters
        ----------
        q : array_like, shape (6,)
            Joint angles, rad.
        X_FT : array_like, shape (4, 4), optional
            Tool in flange; the instance's ``X_FT`` when omitted.
        """
        return self.fk(q) @ self._tool(X_FT)

    def wrist_center(self, q):
        """Wrist centre (intersection of joint axes 4, 5, 6) in B, shape (3,), m."""
        return self._frames(self._check_q(q))[1][3].copy()

    def jacobian(self, q, X_FT=None):
        """Geometric Jacobian of the tool frame, shape (6, 6).

        ``V_BT_B = J(q) @ qdot`` with the spatial velocity ordered [angular; linear]: rows 0-2 are
        the angular velocity of T in B, rows 3-5 the translational velocity of the tool origin
        T_o in B, both expressed in base axes (Drake's ``CalcJacobianSpatialVelocity`` with
        ``JacobianWrtVariable.kQDot``, frame_A = frame_E = B, point p_TTo = 0).
        Column i is [a_i; a_i x (p_BTo - p_i)] for joint axis a_i through point p_i.

        Parameters
        ----------
        q : array_like, shape (6,)
            Joint angles, rad.
        X_FT : array_like, shape (4, 4), optional
            Tool in flange; the instance's ``X_FT`` when omitted.
        """
        axes, points, X_BF = self._frames(self._check_q(q))
        p_BTo = (X_BF @ self._tool(X_FT))[:3, 3]
        J = np.empty((6, 6))
        J[:3] = axes.T
        J[3:] = np.cross(axes, p_BTo - points).T
        return J

    def within_limits(self, q, tolerance=1e-12):
        """True when every joint angle (rad) lies within [q_lower - tol, q_upper + tol]."""
        q = self._check_q(q)
        return bool(np.all(q >= self.q_lower - tolerance) and np.all(q <= self.q_upper + tolerance))

    # ------------------------------------------------------------ inverse kinematics
    def _flange_target(self, X_BT, X_FT):
        X_BT = check_pose(X_BT, "X_BT")
        return X_BT @ invert_pose(self._tool(X_FT))

    def _wrist_target(self, X_BF):
        # The flange +z is link6 +x, so the wrist centre lies d6 behind the flange along it.
        return X_BF[:3, 3] - self.d6 * X_BF[:3, 2]

    def _arm_solutions(self, p_wrist, q1_reference):
        """(q1, q2, q3) branches placing the wrist centre at p_wrist; list of tuples."""
        x, y, z = p_wrist
        radius = float(np.hypot(x, y))
        height = float(z - self.d1)
        if radius < 1e-12:     # shoulder singularity: wrist on the joint-1 axis, keep q1
            q1_options = [(q1_reference, 0.0), (q1_reference + np.pi, 0.0)]
        else:
            q1_front = float(np.arctan2(y, x))
            q1_options = [(q1_front, radius), (q1_front + np.pi, -radius)]
        distance_squared = radius ** 2 + height ** 2
        cos_elbow = (distance_squared - self.a2 ** 2 - self._rho ** 2) / (2.0 * self.a2 * self._rho)
        if abs(cos_elbow) > 1.0 + 1e-12:
            return []
        elbow = float(np.arccos(min(max(cos_elbow, -1.0), 1.0)))     # np.clip's result, without its overhead
        solutions = []
        for q1, signed_radius in q1_options:
            for q3 in (-self._phi + elbow, -self._phi - elbow):   # elbow up, elbow down
                s3, c3 = np.sin(q3), np.cos(q3)
                # Wrist centre in the arm plane before the shoulder rotation Ry(q2).
                m_x = self.d4 * c3 + self.a3 * s3
                m_z = self.a2 - self.d4 * s3 + self.a3 * c3
                q2 = float(np.arctan2(m_z, m_x) - np.arctan2(height, signed_radius))
                solutions.append((q1, q2, q3))
        return solutions

    def _wrist_solutions(self, R_36, q4_reference):
        """[(q4, q5, q6), (q4', q5', q6')] with R_36 = Rx(q4) Ry(q5) Rx(q6), no-flip then flip."""
        sin_q5 = float(np.hypot(R_36[1, 0], R_36[2, 0]))
        cos_q5 = float(R_36[0, 0])
        if sin_q5 < self.wrist_singular_tolerance:
            # Joint 4 and joint 6 axes aligned: only q4 +/- q6 is defined. Keep q4 = reference.
            q4 = float(q4_reference)
            M = rot_x(-q4) @ R_36       # = Ry(q5) Rx(q6) with q5 ~ 0 or ~ pi
            q5 = float(np.arctan2(-M[2, 0], M[0, 0]))
            q6 = float(np.arctan2(-M[1, 2], M[1, 1]))
            return [(q4, q5, q6)]
        q5 = float(np.arctan2(sin_q5, cos_q5))
        q4 = float(np.arctan2(R_36[1, 0], -R_36[2, 0]))
        q6 = float(np.arctan2(R_36[0, 1], R_36[0, 2]))
        return [(q4, q5, q6), (q4 + np.pi, -q5, q6 + np.pi)]

    def _candidates(self, q):
        """Every 2*pi equivalent of each angle of the rows ``q`` (k, 6): (values (k, 6, 5), within
        the joint's limits (k, 6, 5) bool); :meth:`_candidate_values` for all at once."""
        base = _wrap(q)[..., None] + _TWO_PI * np.arange(-2, 3)
        within = (base >= self.q_lower[:, None] - 1e-12) & (base <= self.q_upper[:, None] + 1e-12)
        return base, within

    def _candidate_values(self, joint, angle):
        """All 2*pi equivalents of ``angle`` within the limits of ``joint`` (may be empty)."""
        low, high = self.q_lower[joint], self.q_upper[joint]
        base = float(_wrap(angle))
        values = [base + k * _TWO_PI for k in range(-2, 3)]
        return [v for v in values if low - 1e-12 <= v <= high + 1e-12]

    def ik_all(self, X_BT, X_FT=None, q_reference=None):
        """All closed-form inverse-kinematics solutions of a tool pose.

        Parameters
        ----------
        X_BT : array_like, shape (4, 4)
            Desired tool pose in B (rigid; checked).
        X_FT : array_like, shape (4, 4), optional
            Tool in flange; the instance's ``X_FT`` when omitted.
        q_reference : array_like, shape (6,), optional
            Used only at singularities: q1 when the wrist centre is on the joint-1 axis, q4 when
            q5 = 0 (wrist singular). Zeros when omitted.

        Returns
        -------
        IkSolutions
            ``q`` (k, 6) in rad wrapped to (-pi, pi], k <= 8 (shoulder front/back x elbow
            up/down x wrist no-flip/flip; fewer at a wrist singularity, none out of reach), and
            ``within_limits`` (k,) bool.

        Raises
        ------
        ValueError
            ``X_BT`` or ``X_FT`` is not a finite rigid pose.
        """
        X_BF = self._flange_target(X_BT, X_FT)
        q_reference = np.zeros(6) if q_reference is None else self._check_q(q_reference, "q_reference")
        q, _, within = self._flange_solutions(X_BF, q_reference)
        return IkSolutions(q, within.any(axis=2).all(axis=1))

    def _flange_solutions(self, X_BF, q_reference):
        """The branches of a checked flange pose X_BF: (q (k, 6) wrapped, and :meth:`_candidates`
        of them: values (k, 6, 5), within (k, 6, 5)); :meth:`ik_all` without the argument checks."""
        R_BF = X_BF[:3, :3]
        R_B6 = R_BF @ _R_6F.T
        rows = []
        for q1, q2, q3 in self._arm_solutions(self._wrist_target(X_BF), q_reference[0]):
            R_B3 = rot_z(q1) @ rot_y(q2 + q3)
            for q4, q5, q6 in self._wrist_solutions(R_B3.T @ R_B6, q_reference[3]):
                rows.append((q1, q2, q3, q4, q5, q6))
        q = _wrap(np.array(rows, dtype=float).reshape(-1, 6))
        values, within = self._candidates(q)
        return q, values, within

    def ik(self, X_BT, q_reference, X_FT=None):
        """The inverse-kinematics solution within limits nearest a reference configuration.

        Implements the pose-to-joint conversion of thesis Section 2.6 (``T_g^b(t+h) -> j(t+h)``).
        Among all branches (see :meth:`ik_all`) and the 2*pi equivalents of every joint that lie
        within limits (relevant for q4 at +/-180 deg and q6 with +/-270 deg), it returns the one
        with the smallest Euclidean distance to ``q_reference``. At the wrist singularity
        (q5 = 0) q4 stays at ``q_reference[3]`` and q6 takes up the rest of the rotation.

        Parameters
        ----------
        X_BT : array_like, shape (4, 4)
            Desired tool pose in B.
        q_reference : array_like, shape (6,)
            Reference joint angles (typically the current ones), rad.
        X_FT : array_like, shape (4, 4), optional
            Tool in flange; the instance's ``X_FT`` when omitted.

        Returns
        -------
        q : numpy.ndarray, shape (6,)
            Joint angles in rad, within limits.

        Raises
        ------
        UnreachableError
            The wrist centre is out of reach (message gives distance and reach), or every
            solution violates a joint limit (message names the joint(s) of the solution
            closest to the limits).
        ValueError
            A non-rigid, non-finite or badly shaped pose or reference.
        """
        q_reference = self._check_q(q_reference, "q_reference")
        X_BF = self._flange_target(X_BT, X_FT)
        # This runs every control sample: the flange pose is checked once, the candidates formed once.
        q_solutions, values, within = self._flange_solutions(X_BF, q_reference)
        if len(q_solutions) == 0:
            p_wrist = self._wrist_target(X_BF)
            distance = float(np.linalg.norm(p_wrist - [0.0, 0.0, self.d1]))
            if distance > self.max_wrist_reach:
                raise UnreachableError(
                    f"target out of reach: the wrist centre would be {distance:.4f} m from the "
                    f"shoulder (joint 2), beyond the maximum reach of {self.max_wrist_reach:.4f} m "
                    f"(flange {self.max_flange_reach:.4f} m)")
            raise UnreachableError(
                f"target out of reach: the wrist centre would be {distance:.4f} m from the "
                f"shoulder (joint 2), closer than the minimum reach of {self.min_wrist_reach:.4f} m")
        # For each branch, each joint's 2*pi equivalent within limits nearest the reference;
        # then the branch nearest the reference (all at once: this runs every control sample).
        gap = np.where(within, np.abs(values - q_reference[:, None]), np.inf)
        pick = np.argmin(gap, axis=2)
        chosen = np.take_along_axis(values, pick[..., None], axis=2)[..., 0]
        usable = within.any(axis=2).all(axis=1)
        if not usable.any():
            raise UnreachableError(self._limit_message(q_solutions))
        distance = np.where(usable, np.linalg.norm(chosen - q_reference, axis=1), np.inf)
        return chosen[int(np.argmin(distance))]

    def _limit_message(self, q_solutions):
        """Describe the joint-limit violations of the solution closest to the limits."""
        def violations(row):
            found = []
            for j in range(6):
                if self._candidate_values(j, row[j]):
                    continue
                excess = max(self.q_lower[j] - row[j], row[j] - self.q_upper[j])
                found.append((j, float(excess)))
            return found

        best = min(q_solutions, key=lambda row: sum(e for _, e in violations(row)))
        parts = [f"{JOINT_NAMES[j]} = {np.degrees(best[j]):.1f} deg outside "
                 f"[{np.degrees(self.q_lower[j]):.0f}, {np.degrees(self.q_upper[j]):.0f}] deg"
                 for j, _ in violations(best)]
        return (f"outside joint limits: all {len(q_solutions)} IK solutions violate a joint limit; "
                f"the closest needs " + ", ".join(parts))


DEFAULT_ARM = ArmKinematics()
