"""Force control with vision-based feed-forward (thesis 2.4, eqs. 2.45-2.49).

Plain numpy, no Drake import.

Sign convention
---------------
``F`` is the contact force magnitude along the pressing direction (N, >= 0 when pressing; the
thesis's ``F = k_z (Z - Z0)`` of eq. 2.46 with Z measured into the board). The pen presses along
the base z-axis with sign ``press_direction_z``: -1 (default) for a board below the pen, pressed
from above by a gripper pointing down. The force P loop of eq. (2.47), ``Zdot = K_F (F_r - F)``
along the pressing direction, is therefore the base-frame z-velocity
``press_direction_z * K_F (F_r - F)``.

Scalar types
------------
:func:`force_rate` and :func:`combined_force_vision_velocity` use plain arithmetic only (no
``float()``, ``np.linalg``, ``np.clip`` or comparisons), so they accept Python floats, numpy
floats, and Drake ``AutoDiffXd`` / ``Expression`` scalars or object arrays of them, as needed by a
templated Drake system for linearization (DESIGN.md section 5). The state machine
:class:`ForceController` is float-only (it branches on the force).
"""
from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

__all__ = [
    "force_rate", "combined_force_vision_velocity", "ContactMode", "ForceControllerConfig",
    "ForceStepResult", "ForceController",
]


def force_rate(force_reference, force_measured, force_gain):
    """Proportional motion-rate force law ``Zdot = K_F (F_r - F)`` (eq. 2.47).

    Parameters
    ----------
    force_reference, force_measured : scalar
        N (floats or AutoDiffXd).
    force_gain : scalar
        K_F, m/(N s).

    Returns
    -------
    scalar
        Velocity along the pressing direction, m/s.
    """
    return force_gain * (force_reference - force_measured)


def combined_force_vision_velocity(vision_xy_velocity, p_hat, force_measured, force_reference,
                                   force_gain, press_direction_z=-1.0):
    """Combined force/vision translational velocity ``rdot_H`` (eq. 2.49).

    ``rdot_H = (0, 0, s K_F (F_r - F)) + (Xdot, Ydot, p1 Xdot + p2 Ydot)`` where
    ``(Xdot, Ydot) = K_v [J_v,c^3]^+ (y_r - y)`` is the plane-constrained vision velocity
    (eqs. 2.23-2.25, e.g. from ``IbvsController(mode="plane")``) and the z-part
    ``p1 Xdot + p2 Ydot`` is the feed-forward along the estimated plane (eq. 2.48). With
    ``F = F_r`` the velocity lies in the plane (``(p1, p2, -1) . rdot_H = 0``).

    Parameters
    ----------
    vision_xy_velocity : sequence of 2 scalars
        (Xdot, Ydot), m/s, base frame.
    p_hat : sequence of 2 or 3 scalars
        Plane estimate (p1, p2[, p4]) of Z = p1 X + p2 Y + p4.
    force_measured, force_reference : scalar
        N along the pressing direction.
    force_gain : scalar
        K_F, m/(N s).
    press_direction_z : float
        +1 or -1, sign of base z along which the pen presses (module docstring).

    Returns
    -------
    numpy.ndarray, shape (3,)
        (Xdot, Ydot, Zdot) in m/s, base frame; dtype object for non-float scalars.
    """
    x_dot = vision_xy_velocity[0]
    y_dot = vision_xy_velocity[1]
    z_dot = p_hat[0] * x_dot + p_hat[1] * y_dot \
        + press_direction_z * force_rate(force_reference, force_measured, force_gain)
    return np.array([x_dot, y_dot, z_dot])


class ContactMode:
    """States of :class:`ForceController`."""

    APPROACH = "approach"          # guarded move toward the board at a set speed
    CONTACT = "contact"            # force control (eq. 2.49)
    CONTACT_LOST = "contact_lost"  # vision holds the position, force loop brings the pen back
    STOPPED = "stopped"            # safety stop: zero velocity, retract requested (latched)


class ForceControllerConfig(NamedTuple):
    """Parameters of :class:`ForceController` (SI units).

    Attributes
    ----------
    force_reference : float
        F_r, N (thesis: about 2 N).
    force_gain : float
        K_F, m/(N s).
    approach_speed : float
        Speed toward the board during the guarded approach, m/s.
    contact_threshold : float
        Force (N) above which contact is declared (approach -> contact, lost -> contact).
    loss_threshold : float
        Force (N) below which contact counts as lost (hysteresis: < contact_threshold).
    loss_samples : int
        Consecutive samples below ``loss_threshold`` before declaring contact lost.
    force_limit : float
        Safety limit, N (default 15 N): above it the controller stops and requests a retract.
    max_press_speed : float
        Bound on the force-loop velocity along the pressing direction, m/s (safety, not in the
        thesis; inf disables it).
    press_direction_z : float
        +1 or -1 (module docstring).
    """

    force_reference: float = 2.0
    force_gain: float = 0.01
    approach_speed: float = 0.01
    contact_threshold: float = 0.5
    loss_threshold: float = 0.1
    loss_samples: int = 3
    force_limit: float = 15.0
    max_press_speed: float = 0.05
    press_direction_z: float = -1.0


class ForceStepResult(NamedTuple):
    """Output of :meth:`ForceController.step`.

    Attributes
    ----------
    velocity : numpy.ndarray, shape (3,)
        Translational velocity (Xdot, Ydot, Zdot), m/s, base frame (zero when stopped).
    mode : str
        A :class:`ContactMode` value after this sample.
    message : str
        Transition / safety log line (empty when nothing happened).
    retract_requested : bool
        True once the safety stop has fired (latched until :meth:`ForceController.reset`).
    """

    velocity: np.ndarray
    mode: str
    message: str
    retract_requested: bool


class ForceController:
    """Guarded approach, force/vision control (eq. 2.49), contact-loss handling and safety stop.

    Hand-written supervisory logic around the thesis's law:

    * ``approach``: vision velocity in the plane (with the plane feed-forward) plus
      ``approach_speed`` toward the board, until ``F >= contact_threshold``.
    * ``contact``: the combined law (eq. 2.49), the force-loop part bounded by ``max_press_speed``.
    * ``contact_lost`` (``F < loss_threshold`` for ``loss_samples`` samples): same law; with
      ``F = 0`` the force loop moves the pen toward the board at ``K_F F_r`` while vision keeps the
      in-plane position; back to ``contact`` when ``F >= contact_threshold``.
    * ``stopped``: ``F > force_limit`` or a non-finite force: zero velocity and
      ``retract_requested`` (latched).
    """

    def __init__(self, config=None, **overrides):
        config = ForceControllerConfig() if config is None else config
        config = config._replace(**overrides)
        if not config.loss_threshold < config.contact_threshold < config.force_limit:
            raise ValueError(
                "need loss_threshold < contact_threshold < force_limit, got "
                f"{config.loss_threshold}, {config.contact_threshold}, {config.force_limit}")
        if config.press_direction_z not in (-1.0, 1.0):
            raise ValueError(f"press_direction_z must be +1 or -1, got {config.press_direction_z}")
        if not (config.force_gain > 0 and config.approach_speed > 0 and config.max_press_speed > 0):
            raise ValueError("force_gain, approach_speed and max_press_speed must be positive")
        self.config = config
        self.reset()

    def reset(self, mode=ContactMode.APPROACH):
        """Restart in ``mode`` (clears the safety latch and the contact-loss counter)."""
        self.mode = mode
        self.retract_requested = False
        self._samples_below = 0
        self.first_contact_time = None

    def step(self, force_measured, vision_xy_velocity=(0.0, 0.0), p_hat=(0.0, 0.0, 0.0), t=None):
        """One control sample.

        Parameters
        ----------
        force_measured : float
            Contact force along the pressing direction, N (filtered sensor value).
        vision_xy_velocity : sequence of 2 floats
            Plane-constrained vision velocity (Xdot, Ydot), m/s.
        p_hat : sequence of 2 or 3 floats
            Plane estimate (p1, p2[, p4]).
        t : float, optional
            Time, s (recorded as ``first_contact_time``).

        Returns
        -------
        ForceStepResult
        """
        c = self.config
        force = float(force_measured)
        xy = np.asarray(vision_xy_velocity, dtype=float).reshape(2)
        p = np.asarray(p_hat, dtype=float).reshape(-1)
        message = ""
        if self.mode == ContactMode.STOPPED:
            return ForceStepResult(np.zeros(3), self.mode, "stopped (retract requested)", True)
        if not math.isfinite(force) or not np.all(np.isfinite(xy)) or not np.all(np.isfinite(p[:2])):
            return self._stop("invalid input (non-finite force, vision velocity or plane estimate)")
        if force > c.force_limit:
            return self._stop(f"force {force:.2f} N above the limit {c.force_limit:.2f} N")

        if self.mode == ContactMode.APPROACH:
            if force >= c.contact_threshold:
                self.mode = ContactMode.CONTACT
                self.first_contact_time = t
                message = f"contact at {force:.2f} N: switching to force control"
            else:
                z_dot = p[0] * xy[0] + p[1] * xy[1] + c.press_direction_z * c.approach_speed
                return ForceStepResult(np.array([xy[0], xy[1], z_dot]), self.mode, message, False)
        elif self.mode == ContactMode.CONTACT:
            self._samples_below = self._samples_below + 1 if force < c.loss_threshold else 0
            if self._samples_below >= c.loss_samples:
                self.mode = ContactMode.CONTACT_LOST
                message = f"contact lost ({force:.2f} N): vision holds, force loop returns"
        elif self.mode == ContactMode.CONTACT_LOST:
            if force >= c.contact_threshold:
                self.mode = ContactMode.CONTACT
                self._samples_below = 0
                message = f"contact regained at {force:.2f} N"
        press_speed = force_rate(c.force_reference, force, c.force_gain)      # eq. 2.47
        press_speed = min(max(press_speed, -c.max_press_speed), c.max_press_speed)
        z_dot = p[0] * xy[0] + p[1] * xy[1] + c.press_direction_z * press_speed   # eq. 2.49
        return ForceStepResult(np.array([xy[0], xy[1], z_dot]), self.mode, message, False)

    def _stop(self, reason):
        self.mode = ContactMode.STOPPED
        self.retract_requested = True
        return ForceStepResult(np.zeros(3), self.mode, f"safety stop: {reason}; retract requested", True)
