"""Online estimation of the board plane by recursive least squares (thesis 2.4, eqs. 2.50-2.51).

Plain numpy, no Drake import.

The plane is ``Z = p1 X + p2 Y + p4`` in the base frame, i.e. ``p_hat^T (X, Y, Z, 1) = 0`` with
``p_hat = (p1, p2, -1, p4)`` (eq. 2.21); the estimated parameter vector is ``theta = (p1, p2, p4)``.
Two kinds of regressor rows, each switchable:

* contact rows (eq. 2.50): the contact point ``(X_m, Y_m, Z_c)`` with ``Z_c`` the kinematic tip
  height corrected by the spring compression ``F / k_z``, giving ``Z_c = (X_m, Y_m, 1) . theta``;
* vision "look-ahead" rows (eq. 2.51): the unconstrained 3-DOF vision velocity
  ``v = [J_v^3]^+ (y_r - y)`` (or the stereo displacement it linearizes) is parallel to the
  plane, ``(p1, p2, -1) . v = 0``, i.e. ``v_z = (v_x, v_y, 0) . theta``; each row is normalized
  by ``|v|``. :func:`plane_prior_from_dots` applies the same row to each planned segment between
  the dots before the drawing starts.

Rows are divided by their noise standard deviations (``contact_std_m``, ``lookahead_std``) so
that P is the parameter covariance and ``P0`` a prior. The RLS recursion with forgetting factor
is the textbook one (hand-written because it is three lines); the covariance-trace cap against
wind-up under forgetting is our addition.
"""
from __future__ import annotations

import numpy as np

__all__ = [
    "PlaneRls", "plane_prior_at", "plane_prior_from_dots", "contact_point_height", "plane_normal",
    "plane_slope_error_deg", "plane_offset_error_m", "convergence_time",
]


def plane_normal(p_hat):
    """Unit normal (3,) of the plane Z = p1 X + p2 Y + p4, oriented with a positive z-component."""
    p = np.asarray(p_hat, dtype=float).reshape(-1)
    n = np.array([-p[0], -p[1], 1.0])
    return n / np.linalg.norm(n)


def plane_slope_error_deg(p_hat, p_true):
    """Angle between the normals of two planes (p1, p2[, p4]), degrees."""
    n1, n2 = plane_normal(p_hat), plane_normal(p_true)
    return float(np.degrees(np.arctan2(np.linalg.norm(np.cross(n1, n2)), abs(n1 @ n2))))


def plane_offset_error_m(p_hat, p_true, X, Y):
    """Largest vertical distance |Z_hat - Z_true| (m) between two planes over points (X, Y).

    Parameters
    ----------
    p_hat, p_true : array_like, (p1, p2, p4)
    X, Y : float or array_like, shape (n,)
        Evaluation points in the base frame, m (e.g. the board's dots).
    """
    a = np.asarray(p_hat, dtype=float).reshape(3)
    b = np.asarray(p_true, dtype=float).reshape(3)
    X = np.asarray(X, dtype=float)
    Y = np.asarray(Y, dtype=float)
    return float(np.max(np.abs((a[0] - b[0]) * X + (a[1] - b[1]) * Y + (a[2] - b[2]))))


def plane_prior_at(center_xyz, slope_variance=4e-3, height_variance=4e-4):
    """Horizontal-plane prior (theta, P) whose uncertainty is stated at a point of the board.

    ``theta = (0, 0, Z_c)``; P is the covariance of (p1, p2, p4) for independent slopes (variance
    ``slope_variance`` each) and height at ``(X_c, Y_c)`` (``height_variance``, m^2): since
    ``p4 = Z_c - p1 X_c - p2 Y_c``, a slope tilts the prior plane about the board's centre, not
    about the base origin (which is a metre away and would move the plane at the board by
    centimetres for a degree of tilt).

    Returns
    -------
    theta : numpy.ndarray, shape (3,)
    P : numpy.ndarray, shape (3, 3)
    """
    X_c, Y_c, Z_c = np.asarray(center_xyz, dtype=float).reshape(3)
    A = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [-X_c, -Y_c, 1.0]])
    P = A @ np.diag([slope_variance, slope_variance, height_variance]) @ A.T
    return np.array([0.0, 0.0, Z_c]), P


def plane_prior_from_dots(dots_B, dot_std_m=2e-3, use_segments=True, slope_variance=4e-3,
                          height_variance=4e-4):
    """Prior (theta, P) for the drawing from the board dots found by stereo, before any contact.

    Horizontal at the dots' mean height (:func:`plane_prior_at`); with ``use_segments`` one
    look-ahead row (eq. 2.51) per planned segment, i.e. the chord from each dot to the next in
    drawing order: the vision system will move the pen along it, so it lies in the plane. This
    is eq. 2.51 applied to the whole plan at once rather than sample by sample (our extension):
    the slope across the first segment, which no contact row sees until the second segment
    starts, is known from the start.

    Parameters
    ----------
    dots_B : array_like, shape (n, 3)
        Triangulated dots in drawing order, m, base frame.
    dot_std_m : float
        Stereo error of a dot along the board normal, m (a chord of length L has a slope
        standard deviation ``sqrt(2) dot_std_m / L``). The default rig measures about 1.2 mm.
    use_segments : bool
        False: the horizontal prior alone (the ablation without look-ahead rows).

    Returns
    -------
    theta : numpy.ndarray, shape (3,)
    P : numpy.ndarray, shape (3, 3)
    """
    dots = np.asarray(dots_B, dtype=float).reshape(-1, 3)
    if len(dots) == 0 or not np.all(np.isfinite(dots)):
        raise ValueError(f"dots_B must be finite points (n, 3) with n >= 1, got {dots.tolist()}")
    if not dot_std_m > 0.0:
        raise ValueError(f"dot_std_m must be positive, got {dot_std_m}")
    theta, P = plane_prior_at(dots.mean(axis=0), slope_variance, height_variance)
    if not use_segments:
        return theta, P
    rls = PlaneRls(theta, P, keep_history=False, max_covariance_trace=np.inf, min_lookahead_speed=1e-6)
    for start, end in zip(dots[:-1], dots[1:]):
        length = float(np.linalg.norm(end - start))
        if length > 1e-6:
            rls.lookahead_std = np.sqrt(2.0) * dot_std_m / length
            rls.add_lookahead(end - start)
    return rls.theta, rls.P


def contact_point_height(Z_m, force, k_z, press_direction_z=-1.0):
    """Height of the contact point from the kinematic tip height (eq. 2.50's ``Z_m - F_z / k_z``).

    A pen pressed with force ``F`` (N, >= 0) on a spring of stiffness ``k_z`` (N/m) is compressed
    by ``F / k_z``: the real tip is that far behind the kinematic (uncompressed) tip along the
    pressing direction, ``Z_c = Z_m - press_direction_z * F / k_z`` (for a board below the pen,
    ``Z_c = Z_m + F / k_z``). The thesis writes ``Z_m - F_z / k_z`` in its own sign convention.
    """
    return Z_m - press_direction_z * force / k_z


def convergence_time(times, slope_errors_deg, tolerance_deg):
    """First time after which the slope error stays within the tolerance (None if never).

    Parameters
    ----------
    times : array_like, shape (n,)
    slope_errors_deg : array_like, shape (n,)
    tolerance_deg : float
    """
    times = np.asarray(times, dtype=float)
    errors = np.asarray(slope_errors_deg, dtype=float)
    if times.size == 0 or not errors[-1] <= tolerance_deg:
        return None
    outside = np.flatnonzero(~(errors <= tolerance_deg))
    return float(times[0] if outside.size == 0 else times[outside[-1] + 1])


class PlaneRls:
    """Recursive least squares for the board plane ``theta = (p1, p2, p4)`` (eqs. 2.50-2.51).

    Parameters
    ----------
    p_hat0 : array_like, shape (3,)
        Initial estimate (p1, p2, p4); e.g. (0, 0, nominal board height).
    P0 : array_like, shape (3,) or (3, 3)
        Initial covariance (diagonal or full), units of theta squared.
    forgetting_factor : float
        lambda in (0, 1]; 1 = no forgetting.
    use_contact_rows, use_lookahead_rows : bool
        Switch each regressor type on or off (rows of a switched-off type are ignored).
    contact_std_m : float
        Standard deviation of a contact-point height, m (row weighting).
    lookahead_std : float
        Standard deviation of the normalized look-ahead residual (a slope, rad-like).
    min_lookahead_speed : float
        Look-ahead rows with ``|v|`` below this (m/s, or the units of v) are skipped: near
        convergence the direction of v is noise.
    max_covariance_trace : float
        Cap on trace(P) (anti wind-up with forgetting); default: trace(P0).
    keep_history : bool
        Record (t, theta) after each accepted row for :meth:`convergence_time`.
    """

    def __init__(self, p_hat0=(0.0, 0.0, 0.0), P0=(0.01, 0.01, 0.01), forgetting_factor=1.0,
                 use_contact_rows=True, use_lookahead_rows=True, contact_std_m=1e-3,
                 lookahead_std=1e-2, min_lookahead_speed=1e-4, max_covariance_trace=None,
                 keep_history=True):
        theta = np.asarray(p_hat0, dtype=float).reshape(3)
        P0 = np.asarray(P0, dtype=float)
        P0 = np.diag(P0) if P0.shape == (3,) else P0.reshape(3, 3)
        if not (np.all(np.isfinite(theta)) and np.all(np.isfinite(P0))):
            raise ValueError("p_hat0 and P0 must be finite")
        if np.any(np.linalg.eigvalsh(0.5 * (P0 + P0.T)) <= 0.0):
            raise ValueError("P0 must be symmetric positive definite")
        if not 0.0 < forgetting_factor <= 1.0:
            raise ValueError(f"forgetting_factor must be in (0, 1], got {forgetting_factor}")
        if not (contact_std_m > 0.0 and lookahead_std > 0.0):
            raise ValueError("row standard deviations must be positive")
        self.theta = theta
        self.P = 0.5 * (P0 + P0.T)
        self.forgetting_factor = float(forgetting_factor)
        self.use_contact_rows = bool(use_contact_rows)
        self.use_lookahead_rows = bool(use_lookahead_rows)
        self.contact_std_m = float(contact_std_m)
        self.lookahead_std = float(lookahead_std)
        self.min_lookahead_speed = float(min_lookahead_speed)
        self.max_covariance_trace = float(np.trace(self.P) if max_covariance_trace is None
                                          else max_covariance_trace)
        self.keep_history = bool(keep_history)
        self.history_t = []
        self.history_theta = []
        self.n_contact_rows = 0
        self.n_lookahead_rows = 0

    @property
    def p_hat(self):
        """Current estimate (p1, p2, p4), shape (3,)."""
        return self.theta.copy()

    def _update(self, phi, y, t):
        """One RLS step for the scalar measurement ``y = phi . theta + noise`` (unit variance)."""
        lam = self.forgetting_factor
        P_phi = self.P @ phi
        gain = P_phi / (lam + phi @ P_phi)
        self.theta = self.theta + gain * (y - phi @ self.theta)
        P = (self.P - np.outer(gain, P_phi)) / lam
        P = 0.5 * (P + P.T)
        trace = np.trace(P)
        if trace > self.max_covariance_trace:
            P *= self.max_covariance_trace / trace
        self.P = P
        if self.keep_history:
            self.history_t.append(np.nan if t is None else float(t))
            self.history_theta.append(self.theta.copy())

    def add_contact_point(self, X, Y, Z_contact, t=None):
        """Contact row (eq. 2.50) from a contact point already corrected for the spring.

        Parameters
        ----------
        X, Y, Z_contact : float
            Contact point in the base frame, m (see :func:`contact_point_height`).
        t : float, optional
            Time stamp, s.

        Returns
        -------
        bool
            True if the row was used (False when contact rows are off or the input is not finite).
        """
        if not self.use_contact_rows or not np.all(np.isfinite([X, Y, Z_contact])):
            return False
        phi = np.array([X, Y, 1.0]) / self.contact_std_m
        self._update(phi, Z_contact / self.contact_std_m, t)
        self.n_contact_rows += 1
        return True

    def add_contact(self, p_B_tip_kinematic, force, k_z, press_direction_z=-1.0, t=None):
        """Contact row (eq. 2.50) from the kinematic tip position and the measured force.

        Parameters
        ----------
        p_B_tip_kinematic : array_like, shape (3,)
            Pen tip from forward kinematics (uncompressed spring), m, base frame.
        force : float
            Contact force along the pressing direction, N.
        k_z : float
            Pen/environment stiffness, N/m (a rough value suffices, thesis after eq. 2.51).
        """
        X, Y, Z = np.asarray(p_B_tip_kinematic, dtype=float).reshape(3)
        return self.add_contact_point(X, Y, contact_point_height(Z, force, k_z, press_direction_z), t)

    def add_lookahead(self, velocity, t=None):
        """Look-ahead row (eq. 2.51) from the unconstrained 3-DOF vision velocity.

        Parameters
        ----------
        velocity : array_like, shape (3,)
            ``[J_v^3]^+ (y_r - y)`` (any positive scale; the row is normalized by ``|v|``), base
            frame, toward a target that lies on the board.

        Returns
        -------
        bool
            True if the row was used.
        """
        if not self.use_lookahead_rows:
            return False
        v = np.asarray(velocity, dtype=float).reshape(3)
        speed = np.linalg.norm(v)
        if not np.isfinite(speed) or speed < self.min_lookahead_speed:
            return False
        v = v / speed
        phi = np.array([v[0], v[1], 0.0]) / self.lookahead_std
        self._update(phi, v[2] / self.lookahead_std, t)
        self.n_lookahead_rows += 1
        return True

    def slope_errors_deg(self, p_true):
        """Slope error after each recorded update (for evaluation), shape (n,)."""
        return np.array([plane_slope_error_deg(theta, p_true) for theta in self.history_theta])

    def convergence_time(self, p_true, tolerance_deg=0.2):
        """First recorded time after which the slope error stays within ``tolerance_deg``.

        ``p_true`` is the ground truth, for evaluation only. None if not (yet) converged.
        """
        return convergence_time(self.history_t, self.slope_errors_deg(p_true), tolerance_deg)
