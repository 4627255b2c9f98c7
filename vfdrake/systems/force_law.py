"""The force law block of the drawing (thesis Fig. 2.4, eqs. 2.47-2.49): a swappable Drake system.

:class:`ForceLaw` is the default; ``vfdrake.build_task_diagram(..., force_law=MyLaw())`` (and
``build_draw_diagram``) accept any System with the same ports:

Input ports
    ``vision_screw`` (6: [T m/s; Omega rad/s] in the base frame, the plane-constrained IBVS
    screw whose z part is the feed-forward of eq. 2.48), ``contact_force`` (1, N, along the
    pressing direction, positive when pressing), ``force_mode`` (1: a key of
    :data:`vfdrake.control.force_law.FORCE_MODES`, from the drawing supervisor),
    ``force_reference`` (1, N).
Output port
    ``velocity_screw`` (6), to the screw-to-joint-trajectory block.

For the force-loop frequency analysis (:mod:`vfdrake.analysis.force_loop`) the law must also
convert to AutoDiffXd (``TemplateSystem``, as here) and be stateless or single-rate at the
controller period.
"""
from __future__ import annotations

import numpy as np
from pydrake.autodiffutils import AutoDiffXd
from pydrake.systems.framework import LeafSystem_
from pydrake.systems.scalar_conversion import TemplateSystem

from ..control.force_law import ForceLawParameters, force_law_screw

__all__ = ["ForceLaw", "ForceLaw_", "FORCE_LAW_INPUTS", "FORCE_LAW_OUTPUTS"]

#: Ports every force law block has (name, size).
FORCE_LAW_INPUTS = (("vision_screw", 6), ("contact_force", 1), ("force_mode", 1), ("force_reference", 1))
FORCE_LAW_OUTPUTS = (("velocity_screw", 6),)


def scalar_value(x):
    """Float value of a float or AutoDiffXd scalar (for branching on an input)."""
    return float(x.value()) if hasattr(x, "value") else float(x)


@TemplateSystem.define("ForceLaw_", T_list=(float, AutoDiffXd))
def ForceLaw_(T):

    class Impl(LeafSystem_[T]):
        """Force P loop with the vision feed-forward, or the guarded approach (eqs. 2.47-2.49).

        Stateless: ``velocity_screw = force_law_screw(vision_screw, contact_force,
        force_reference, force_mode)`` (:func:`vfdrake.control.force_law.force_law_screw`), so
        its only dynamics are the loop's. Ports: see :mod:`vfdrake.systems.force_law`.

        Parameters
        ----------
        gain : float
            K_F, m/(N s) (default 0.005: on the 400 N/m pen a loop crossover K_F k_z of 2 rad/s, 0.32 Hz).
        approach_speed, retract_speed, max_press_speed : float
            m/s.
        press_z : float
            -1: the pen presses down along base z.
        feed_forward : bool
            Keep the plane feed-forward of eq. 2.48 (False: the ablation).
        """

        def _construct(self, gain=0.005, approach_speed=0.006, retract_speed=0.03, max_press_speed=0.03,
                       press_z=-1.0, feed_forward=True, converter=None):
            LeafSystem_[T].__init__(self, converter)
            self.parameters = ForceLawParameters(float(gain), float(approach_speed), float(retract_speed),
                                                 float(max_press_speed), float(press_z), bool(feed_forward))
            for name, size in FORCE_LAW_INPUTS:
                self.DeclareVectorInputPort(name, size)
            self.DeclareVectorOutputPort("velocity_screw", 6, self._calc,
                                         prerequisites_of_calc={self.all_input_ports_ticket()})
            # The input ports, looked up once (the callback runs every control sample).
            self._input_ports = {name: self.GetInputPort(name) for name, _ in FORCE_LAW_INPUTS}

        def _construct_copy(self, other, converter=None):
            Impl._construct(self, *other.parameters, converter=converter)

        @property
        def gain(self):
            """K_F, m/(N s)."""
            return self.parameters.gain

        def _calc(self, context, output):
            vision = self._input_ports["vision_screw"].Eval(context)
            mode = int(round(scalar_value(self._input_ports["force_mode"].Eval(context)[0])))
            F = self._input_ports["contact_force"].Eval(context)[0]
            F_r = self._input_ports["force_reference"].Eval(context)[0]
            output.SetFromVector(np.array(force_law_screw(vision, F, F_r, mode, self.parameters)))

    return Impl


ForceLaw = ForceLaw_[None]
