"""The impedance force law: an alternative block for the force-law slot (thesis 5.2, ref. [10]).

A thin wrapper over :mod:`vfdrake.control.impedance` with the ports of
:mod:`vfdrake.systems.force_law` (``vision_screw``, ``contact_force``, ``force_mode``,
``force_reference`` -> ``velocity_screw``), so ``build_draw_diagram(..., force_law=
ImpedanceForceLaw(period))`` and ``build_task_diagram`` take it; the scenario selects it with
``control.force_law: impedance``. Its state, the virtual displacement beyond the surface and its
rate, is one discrete group updated at the controller period, and it converts to AutoDiffXd, so
the force-loop analysis (``vfdrake force-loop``) linearizes it as it does the P law.
"""
from __future__ import annotations

import numpy as np
from pydrake.autodiffutils import AutoDiffXd
from pydrake.systems.framework import LeafSystem_
from pydrake.systems.scalar_conversion import TemplateSystem

from ..control.impedance import ImpedanceParameters, check_impedance_parameters, impedance_screw, impedance_update
from .force_law import FORCE_LAW_INPUTS, scalar_value

__all__ = ["ImpedanceForceLaw", "ImpedanceForceLaw_"]


@TemplateSystem.define("ImpedanceForceLaw_", T_list=(float, AutoDiffXd))
def ImpedanceForceLaw_(T):

    class Impl(LeafSystem_[T]):
        """Target impedance (K, D, M) along the pressing direction with the vision feed-forward.

        Implements eqs. I.1-I.2 of :mod:`vfdrake.control.impedance` in place of eq. 2.47 in
        eq. 2.49; the guarded approach and retract modes are the P law's. Ports: see
        :mod:`vfdrake.systems.force_law`.

        State (one discrete group, updated every ``period``): ``[x (m), x_dot (m/s)]``, the
        virtual displacement of the pen holder beyond the surface along the pressing direction.
        The output ``velocity_screw`` at a sample is the one the update integrates at that sample
        (:func:`~vfdrake.control.impedance.impedance_update` on the state and inputs).

        Parameters
        ----------
        period : float
            The controller period, s.
        stiffness : float
            K, N/m (default 50).
        damping : float
            D, N s/m (default 225: on the 400 N/m pen tau = D / (K + k_z) = 0.5 s, the P law's
            1 / (K_F k_z) at K_F = 0.005).
        inertia : float
            M, kg (0: first order).
        pen_stiffness : float
            k_z, the controller's nominal pen stiffness, N/m.
        approach_speed, retract_speed, max_press_speed : float
            m/s.
        press_z : float
            -1: the pen presses down along base z.
        feed_forward : bool
            Keep the plane feed-forward of eq. 2.48.
        contact_lag : float
            s, the command's lead over the measured contact in the approach
            (:class:`~vfdrake.control.impedance.ImpedanceParameters`).

        Raises
        ------
        ValueError
            A parameter out of range (:func:`~vfdrake.control.impedance.check_impedance_parameters`).
        """

        def _construct(self, period, stiffness=50.0, damping=225.0, inertia=0.0, pen_stiffness=400.0,
                       approach_speed=0.006, retract_speed=0.03, max_press_speed=0.03, press_z=-1.0,
                       feed_forward=True, contact_lag=0.0, converter=None):
            LeafSystem_[T].__init__(self, converter)
            self.period = float(period)
            self.parameters = ImpedanceParameters(float(stiffness), float(damping), float(inertia),
                                                  float(pen_stiffness), float(approach_speed), float(retract_speed),
                                                  float(max_press_speed), float(press_z), bool(feed_forward),
                                                  float(contact_lag))
            check_impedance_parameters(self.parameters, self.period)
            for name, size in FORCE_LAW_INPUTS:
                self.DeclareVectorInputPort(name, size)
            self.DeclareDiscreteState(2)
            self.DeclarePeriodicDiscreteUpdateEvent(self.period, 0.0, self._update)
            self.DeclareVectorOutputPort("velocity_screw", 6, self._calc,
                                         prerequisites_of_calc={self.all_input_ports_ticket(), self.xd_ticket()})
            self._input_ports = {name: self.GetInputPort(name) for name, _ in FORCE_LAW_INPUTS}

        def _construct_copy(self, other, converter=None):
            Impl._construct(self, other.period, *other.parameters, converter=converter)

        @property
        def gain(self):
            """1 / D, m/(N s): the force-error gain, eq. 2.47's K_F (what the force-loop report lists)."""
            return 1.0 / self.parameters.damping

        def _step(self, context):
            mode = int(round(scalar_value(self._input_ports["force_mode"].Eval(context)[0])))
            F = self._input_ports["contact_force"].Eval(context)[0]
            F_r = self._input_ports["force_reference"].Eval(context)[0]
            state = context.get_discrete_state_vector().CopyToVector()
            velocity, next_state = impedance_update(state, F, F_r, mode, self.period, self.parameters)
            return mode, velocity, next_state

        def _update(self, context, discrete_state):
            _, _, next_state = self._step(context)
            discrete_state.get_mutable_vector().SetFromVector(np.array(next_state))

        def _calc(self, context, output):
            mode, velocity, _ = self._step(context)
            vision = self._input_ports["vision_screw"].Eval(context)
            output.SetFromVector(np.array(impedance_screw(vision, velocity, mode, self.parameters)))

    return Impl


ImpedanceForceLaw = ImpedanceForceLaw_[None]
