"""Impedance (admittance) force control with visual servoing: the thesis's future work (5.2, ref. [10]).

Plain numpy, no Drake import. :class:`vfdrake.systems.ImpedanceForceLaw` is the Drake system
built on :func:`impedance_update`; it replaces the P force law of eqs. 2.47-2.49
(:mod:`vfdrake.control.force_law`) in the force-law slot of the drawing.

"In some tasks, an interesting alternative to direct force control would be to use impedance
control in combination with visual servoing, see [10]" (thesis 5.2; the thesis text at hand has no
reference list, so [10] is cited as the thesis cites it). The target impedance is Hogan's
(Impedance control, ASME J. Dyn. Sys. 1985), in the admittance form a velocity-controlled robot
needs (the textbook indirect force control with the reference inside the surface, Siciliano and
Villani, Robot Force Control, 1999, ch. 3).

The law, along the pressing direction (the direction the P law presses along: base z with sign
``press_z``; the plane-constrained vision screw moves the pen along the estimated plane, eq. 2.48)
----------------------------------------------------------------------------------------------
``x`` is the virtual displacement of the pen holder along the pressing direction, measured from
the board surface where the pen tip touched it, m (positive into the board); it is the law's
discrete state, the integral of the normal velocity it commands. The target impedance of the pen
tip, with its reference placed ``F_r / K`` inside the surface, is

    M x_ddot + D x_dot + K (x - x_ref) = -F,    x_ref = F_r / K + F_r / k_z,          (I.1)

where ``F`` (N, >= 0 when pressing) is the measured contact force, ``K`` (N/m) the target
stiffness, ``D`` (N s/m) the damping, ``M`` (kg) the optional inertia and ``k_z`` the controller's
nominal pen stiffness (eq. 2.46): the holder sits ``F / k_z`` beyond the tip, so the tip's
reference ``F_r / K`` inside the surface is the holder's ``F_r / K + F_r / k_z``. Rewritten,

    M x_ddot + D x_dot = (F_r - F) + K (F_r / k_z - x),                                 (I.2)

the force error plus a virtual spring toward the holder position at which the pen holds F_r.
The commanded normal velocity ``x_dot`` replaces eq. 2.47's ``K_F (F_r - F)`` in eq. 2.49; the
vision screw with the plane feed-forward (eq. 2.48) is kept. With ``K = 0, M = 0`` (I.2) is the
P law of eq. 2.47 with ``K_F = 1 / D``.

On a spring plant ``F = k (x - x_s)`` with a robot that follows the command, ``M = 0``:
``tau = D / (K + k)`` (the step response's time constant, k_eff = K + k in parallel) and the
steady force ``F_r (1 + K / k_z) / (1 + K / k)``, exactly F_r when k = k_z. Unlike the P law's
integral action the spring anchors the holder to where the law believes the surface is: a
surface ``delta`` (m) nearer than where the law holds it (a plane-estimate error under the
feed-forward) raises the steady force by ``K k / (K + k) delta``; that is the compliance the impedance
buys, and the price in force accuracy.

Modes (``force_mode``, :data:`vfdrake.control.force_law.FORCE_MODES`) are the P law's: 1 the
guarded approach, 3 retract, 0 vision only and 4 stop as :func:`~vfdrake.control.force_law.force_law_screw`;
only in 2 (force control) does (I.2) act. Outside mode 2 the state follows the contact,
``x = F / k_z`` (0 off the board), so the impedance starts from the contact the approach made.

Scalar types: plain arithmetic and comparisons only, as in :mod:`vfdrake.control.force_law`,
so Drake's ``AutoDiffXd`` passes through for the force-loop linearization.
"""
from __future__ import annotations

from typing import NamedTuple

from .force_law import ForceLawParameters, pressing_screw

__all__ = ["ImpedanceParameters", "impedance_reference", "impedance_time_constant",
           "impedance_steady_state_force", "impedance_update", "impedance_screw"]

#: The force-control mode code (:data:`vfdrake.control.force_law.FORCE_MODES`).
FORCE_CONTROL_MODE = 2


class ImpedanceParameters(NamedTuple):
    """Parameters of the impedance law (SI units; module docstring, eqs. I.1-I.2).

    Attributes
    ----------
    stiffness : float
        K, the target stiffness, N/m (>= 0; 0 with inertia 0 is the P law with K_F = 1/D).
    damping : float
        D, N s/m (> 0).
    inertia : float
        M, kg (0: the first-order admittance; > 0 needs ``period * damping / inertia < 2`` and
        ``period**2 * (stiffness + pen_stiffness) / inertia < 1`` for the explicit update).
    pen_stiffness : float
        k_z, the controller's nominal pen stiffness, N/m (eq. 2.46).
    approach_speed, retract_speed, max_press_speed : float
        m/s, as :class:`~vfdrake.control.force_law.ForceLawParameters` (the press speed bounds x_dot).
    press_z : float
        +1 or -1: the sign of base z along which the pen presses.
    feed_forward : bool
        Keep the vision screw's z part (the plane feed-forward, eq. 2.48).
    contact_lag : float
        How long the measured contact trails the command, s (the servo's T_rob and dead time, the
        F/T reading's age and filter lag): in the guarded approach the holder's commanded position
        is ``approach_speed * contact_lag`` deeper than the measured force shows, and the state
        starts there (0: no correction; the spring would then push that much further).
    """

    stiffness: float = 50.0
    damping: float = 225.0
    inertia: float = 0.0
    pen_stiffness: float = 400.0
    approach_speed: float = 0.006
    retract_speed: float = 0.03
    max_press_speed: float = 0.03
    press_z: float = -1.0
    feed_forward: bool = True
    contact_lag: float = 0.0


def check_impedance_parameters(parameters: ImpedanceParameters, period: float) -> None:
    """Raise ValueError naming the parameter that makes the law meaningless or its update unstable."""
    p = parameters
    if not p.damping > 0:
        raise ValueError(f"impedance damping must be > 0 N s/m, got {p.damping}")
    if not p.stiffness >= 0:
        raise ValueError(f"impedance stiffness must be >= 0 N/m, got {p.stiffness}")
    if not p.inertia >= 0:
        raise ValueError(f"impedance inertia must be >= 0 kg, got {p.inertia}")
    if not p.pen_stiffness > 0:
        raise ValueError(f"impedance pen_stiffness (k_z) must be > 0 N/m, got {p.pen_stiffness}")
    if not p.contact_lag >= 0:
        raise ValueError(f"impedance contact_lag must be >= 0 s, got {p.contact_lag}")
    if not period > 0:
        raise ValueError(f"impedance period must be > 0 s, got {period}")
    if p.inertia > 0:
        if period * p.damping / p.inertia >= 2.0 or period ** 2 * (p.stiffness + p.pen_stiffness) / p.inertia >= 1.0:
            raise ValueError(f"impedance inertia {p.inertia} kg is too small for the explicit update at period "
                             f"{period} s (needs period*D/M < 2 and period^2 (K + k_z)/M < 1); use 0 or a larger M")


def impedance_reference(force_reference, parameters: ImpedanceParameters):
    """The holder's steady displacement beyond the surface at F_r, F_r / k_z (eq. I.2), m; the
    tip's reference F_r / K inside the surface of eq. I.1 is x_ref - F_r / k_z."""
    return force_reference / parameters.pen_stiffness


def impedance_time_constant(parameters: ImpedanceParameters, plant_stiffness: float) -> float:
    """tau = D / (K + k) (s) of eq. I.2 with M = 0 on a spring plant of stiffness k, N/m, followed
    exactly by the robot."""
    return parameters.damping / (parameters.stiffness + plant_stiffness)


def impedance_steady_state_force(force_reference: float, parameters: ImpedanceParameters, plant_stiffness: float,
                                 surface_offset: float = 0.0) -> float:
    """The steady contact force (N) of eq. I.2 on a spring plant of stiffness k (N/m) whose
    surface lies ``surface_offset`` (m) nearer than the law's contact point (module docstring)."""
    K, k, k_z = parameters.stiffness, plant_stiffness, parameters.pen_stiffness
    return k * (force_reference + K * force_reference / k_z + K * surface_offset) / (K + k)


def _clamp(value, bound):
    return min(max(value, -bound), bound)


def impedance_update(state, force_measured, force_reference, mode, period, parameters: ImpedanceParameters):
    """One controller sample of the impedance law: (commanded normal velocity, next state).

    Parameters
    ----------
    state : sequence of 2 scalars
        (x, x_dot): the virtual displacement beyond the surface (m) and its rate (m/s) at this sample.
    force_measured, force_reference : scalar
        F and F_r, N along the pressing direction.
    mode : int
        A key of :data:`vfdrake.control.force_law.FORCE_MODES`.
    period : float
        The controller period h, s.
    parameters : ImpedanceParameters

    Returns
    -------
    (scalar, list of 2 scalars)
        The normal velocity into the board for this sample (m/s; used only in mode 2) and the
        state at the next sample. M = 0: ``x_dot = [(F_r - F) + K (F_r/k_z - x)] / D``; M > 0:
        ``x_dot += h [(F_r - F) + K (F_r/k_z - x) - D x_dot] / M`` (semi-implicit Euler); both
        bounded by ``max_press_speed``, then ``x += h x_dot``. Other modes: ``x = F / k_z``
        (``F`` clipped at 0), plus ``approach_speed * contact_lag`` in the guarded approach
        (mode 1) once in contact (F > 0); ``x_dot = 0``.
    """
    p = parameters
    x, x_dot = state[0], state[1]
    zero = 0.0 * x
    if mode != FORCE_CONTROL_MODE:
        contact = max(force_measured, zero)
        x_next = contact / p.pen_stiffness
        if mode == 1 and contact > 0:
            x_next = x_next + p.approach_speed * p.contact_lag
        return zero, [x_next, zero]
    drive = (force_reference - force_measured) + p.stiffness * (impedance_reference(force_reference, p) - x)
    if p.inertia > 0:
        velocity = x_dot + period * (drive - p.damping * x_dot) / p.inertia
    else:
        velocity = drive / p.damping
    velocity = _clamp(velocity, p.max_press_speed)
    return velocity, [x + period * velocity, velocity]


def impedance_screw(vision_screw, normal_velocity, mode, parameters: ImpedanceParameters):
    """The velocity screw of the impedance law: eq. 2.49 with its force part ``K_F (F_r - F)``
    replaced by the impedance's normal velocity in mode 2; the P law's screw in the other modes.

    Parameters
    ----------
    vision_screw : sequence of 6 scalars
        [T (m/s); Omega (rad/s)], base frame, the plane-constrained IBVS screw.
    normal_velocity : scalar
        From :func:`impedance_update`, m/s into the board.
    mode : int
    parameters : ImpedanceParameters

    Returns
    -------
    list of 6 scalars
    """
    p = parameters
    law = ForceLawParameters(0.0, p.approach_speed, p.retract_speed, p.max_press_speed, p.press_z, p.feed_forward)
    return pressing_screw(vision_screw, normal_velocity, mode, law)
