"""Force control with vision-based feed-forward (thesis 2.4, eqs. 2.45-2.49).

Plain numpy, no Drake import. :class:`vfdrake.systems.ForceLaw` is the Drake system built on
:func:`force_law_screw`; the drawing supervisor (:class:`vfdrake.systems.DrawSupervisor`)
chooses the mode and owns the safety stop.

Sign convention
---------------
``F`` is the contact force magnitude along the pressing direction (N, >= 0 when pressing; the
thesis's ``F = k_z (Z - Z0)`` of eq. 2.46 with Z measured into the board). The pen presses along
the base z-axis with sign ``press_z``: -1 (default) for a board below the pen, pressed from
above. The force P loop of eq. (2.47), ``Zdot = K_F (F_r - F)`` along the pressing direction, is
therefore the base-frame z-velocity ``press_z * K_F (F_r - F)``.

Scalar types
------------
Every function here uses plain arithmetic and comparisons only (no ``float()``, ``np.linalg``
or ``np.clip``), so it accepts Python floats, numpy floats, ``fractions.Fraction`` and Drake
``AutoDiffXd`` scalars, as a templated Drake system needs for its linearization (DESIGN.md
section 5). The mode is a plain number (an input code), never differentiated.
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np

__all__ = ["FORCE_MODES", "ForceLawParameters", "force_rate", "combined_force_vision_velocity", "force_law_screw",
           "pressing_screw"]

#: Codes of the force law's ``force_mode`` input (set by the drawing supervisor).
FORCE_MODES = {0: "vision only", 1: "guarded approach", 2: "force control (2.49)", 3: "retract", 4: "stop"}


class ForceLawParameters(NamedTuple):
    """Parameters of :func:`force_law_screw` (SI units).

    Attributes
    ----------
    gain : float
        K_F of eq. 2.47, m/(N s).
    approach_speed : float
        Speed toward the board in the guarded approach, m/s.
    retract_speed : float
        Speed away from the board in a retract, m/s.
    max_press_speed : float
        Bound on the force loop's speed along the pressing direction, m/s (a safety bound, not
        in the thesis; inactive around the operating point).
    press_z : float
        +1 or -1: the sign of base z along which the pen presses.
    feed_forward : bool
        Keep the vision screw's z part, the plane feed-forward p1 Xdot + p2 Ydot of eq. 2.48
        (False: the ablation that leaves Z to the force loop alone).
    """

    gain: float = 0.005
    approach_speed: float = 0.006
    retract_speed: float = 0.03
    max_press_speed: float = 0.03
    press_z: float = -1.0
    feed_forward: bool = True


def force_rate(force_reference, force_measured, force_gain):
    """Proportional motion-rate force law ``Zdot = K_F (F_r - F)`` (eq. 2.47).

    Parameters
    ----------
    force_reference, force_measured : scalar
        N.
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
    (eqs. 2.23-2.25) and the z-part ``p1 Xdot + p2 Ydot`` is the feed-forward along the
    estimated plane (eq. 2.48). With ``F = F_r`` the velocity lies in the plane.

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
        +1 or -1 (module docstring).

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


def force_law_screw(vision_screw, force_measured, force_reference, mode, parameters=ForceLawParameters()):
    """The velocity screw the force law sends, per mode (thesis Fig. 2.4, eqs. 2.47-2.49).

    ``vision_screw`` is the plane-constrained IBVS screw, whose z part is already the
    feed-forward p1 Xdot + p2 Ydot of eq. 2.48 (:class:`vfdrake.control.ibvs.IbvsController`
    in plane mode). Per ``mode`` (:data:`FORCE_MODES`):

    * 0 vision only: the vision screw as it is;
    * 1 guarded approach: the vision X, Y motion, its Z replaced by ``approach_speed`` toward
      the board;
    * 2 force control: eq. 2.49, the vision screw plus ``press_z K_F (F_r - F)`` along base z,
      the force part bounded by ``max_press_speed`` (without feed-forward the vision Z is dropped);
    * 3 retract: straight away from the board at ``retract_speed``;
    * 4 (or anything else) stop: zero.

    Parameters
    ----------
    vision_screw : sequence of 6 scalars
        [T (m/s); Omega (rad/s)], base frame.
    force_measured, force_reference : scalar
        N along the pressing direction.
    mode : int
        A key of :data:`FORCE_MODES`.
    parameters : ForceLawParameters

    Returns
    -------
    list of 6 scalars
        The screw, same scalar type as the inputs.
    """
    p = parameters
    dz = 0.0 * vision_screw[0]
    if mode == 2:
        dz = force_rate(force_reference, force_measured, p.gain)     # eq. 2.47
        dz = min(max(dz, -p.max_press_speed), p.max_press_speed)
    return pressing_screw(vision_screw, dz, mode, p)


def pressing_screw(vision_screw, normal_rate, mode, parameters=ForceLawParameters()):
    """The screw of a force block per ``mode`` (:data:`FORCE_MODES`), given the force part: in
    mode 2 the vision screw plus ``press_z normal_rate`` along base z (eq. 2.49; without
    feed-forward the vision Z is dropped), the other modes as :func:`force_law_screw`. The P law
    passes ``K_F (F_r - F)`` (eq. 2.47), the impedance law (:mod:`vfdrake.control.impedance`) its
    admittance's velocity; ``parameters.gain`` is not used here.

    Parameters
    ----------
    vision_screw : sequence of 6 scalars
    normal_rate : scalar
        m/s toward the board, used in mode 2 only.
    mode : int
    parameters : ForceLawParameters

    Returns
    -------
    list of 6 scalars
    """
    p = parameters
    vision = list(vision_screw)
    zero = 0.0 * vision[0]
    if mode not in (0, 1, 2, 3):
        return [zero] * 6
    if mode == 3:
        return [zero, zero, zero - p.press_z * p.retract_speed, zero, zero, zero]
    screw = list(vision)
    if mode == 1:
        screw[2] = zero + p.press_z * p.approach_speed
    elif mode == 2:
        if not p.feed_forward:
            screw[2] = zero                                          # ablation: no eq. 2.48 term
        screw[2] = screw[2] + p.press_z * normal_rate                # eq. 2.49
    return screw
