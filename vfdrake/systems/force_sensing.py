"""Force sensing of the drawing (thesis 2.4): the F/T wrench as a contact force.

* :class:`ForcePipeline`: F/T wrench -> contact force along a measuring axis, low-passed.
* :class:`BoardNormalInSensorFrame`: the estimated board normal in the sensor frame, the
  measuring axis of the pipeline while drawing.
"""
from __future__ import annotations

import math

import numpy as np
from pydrake.autodiffutils import AutoDiffXd
from pydrake.systems.framework import LeafSystem, LeafSystem_
from pydrake.systems.scalar_conversion import TemplateSystem

from ..control.pen_orientation import tool_weight_change_S
from ..control.plane_rls import plane_normal
from .force_law import scalar_value as _scalar_value

__all__ = ["ForcePipeline", "ForcePipeline_", "BoardNormalInSensorFrame", "ToolWeightCompensation"]


@TemplateSystem.define("ForcePipeline_", T_list=(float, AutoDiffXd))
def ForcePipeline_(T):

    class Impl(LeafSystem_[T]):
        """Contact force from the (tared) F/T wrench along a measuring axis, with a first-order low-pass.

        F = -(f_S . a_S), where a_S is the measuring axis in the sensor frame, pointing into the
        board (default the pen axis toward the tip, the thesis's F_z): positive when the board
        pushes the pen back (thesis 2.46). The force along the pen axis is filtered alongside:
        it is the spring's force, whose compression F / k_z the plane estimate corrects for
        (eq. 2.50), while the force loop wants the normal force. The discrete low-pass
        ``F[k+1] = b F[k] + (1 - b) F_raw`` with ``b = exp(-2 pi f_c h)`` trades noise for lag
        (thesis 2.4: at 1-3 N the signal-to-noise ratio is low). The pen-axis force has its own
        cut-off ``pen_axis_cutoff_hz`` (default: the same): it feeds no loop, only the plane's
        contact rows, where the force noise enters each row as sigma_F / k_z and a slower filter
        costs nothing but lag.

        Templated on the scalar type (``ForcePipeline = ForcePipeline_[None]`` is the float
        system) so that the force loop can be linearized (:mod:`vfdrake.analysis.force_loop`).

        Inputs: ft_wrench (6, [F; M] in S); force_axis_S (3, optional: the measuring direction in
        S, e.g. into the estimated board from :class:`BoardNormalInSensorFrame`; unconnected or
        not finite: ``pen_axis_S``; taken as a constant in a linearization). Outputs:
        contact_force (1, N, along the measuring axis), raw_contact_force (1, N, the same
        unfiltered), pen_axis_force (1, N, filtered, along the pen axis).
        """

        def _construct(self, period, pen_axis_S, cutoff_hz=6.0, pen_axis_cutoff_hz=None, converter=None):
            LeafSystem_[T].__init__(self, converter)
            self._period, self._cutoff = float(period), float(cutoff_hz)
            self._pen_cutoff = self._cutoff if pen_axis_cutoff_hz is None else float(pen_axis_cutoff_hz)
            self._axis = np.asarray(pen_axis_S, dtype=float) / np.linalg.norm(pen_axis_S)
            self._b = math.exp(-2.0 * math.pi * cutoff_hz * period) if cutoff_hz > 0 else 0.0
            self._b_pen = math.exp(-2.0 * math.pi * self._pen_cutoff * period) if self._pen_cutoff > 0 else 0.0
            self.DeclareVectorInputPort("ft_wrench", 6)
            self.DeclareVectorInputPort("force_axis_S", 3)
            self._state = self.DeclareDiscreteState(2)      # filtered [measuring axis, pen axis]
            self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._update)
            after = {self.xd_ticket(), self.all_input_ports_ticket()}
            self.DeclareVectorOutputPort("contact_force", 1, self._calc_filtered, prerequisites_of_calc=after)
            self.DeclareVectorOutputPort("raw_contact_force", 1, self._calc_raw,
                                         prerequisites_of_calc={self.all_input_ports_ticket()})
            self.DeclareVectorOutputPort("pen_axis_force", 1, self._calc_pen_axis, prerequisites_of_calc=after)
            self._axis_port = self.GetInputPort("force_axis_S")    # looked up once: read every sample

        def _construct_copy(self, other, converter=None):
            Impl._construct(self, other._period, other._axis, other._cutoff, other._pen_cutoff, converter=converter)

        def _measuring_axis(self, context):
            port = self._axis_port
            if port.HasValue(context):
                a = np.array([_scalar_value(x) for x in port.Eval(context)], dtype=float)
                norm = float(np.linalg.norm(a))
                if np.all(np.isfinite(a)) and norm > 0.0:
                    return a / norm
            return self._axis

        def _raw(self, context, a=None):
            f = self.get_input_port(0).Eval(context)
            a = self._measuring_axis(context) if a is None else a
            return -(f[0] * a[0] + f[1] * a[1] + f[2] * a[2])

        def _filtered(self, context, index=0):
            previous = context.get_discrete_state(self._state).GetAtIndex(index)
            raw = self._raw(context) if index == 0 else self._raw(context, self._axis)
            b = self._b if index == 0 else self._b_pen
            return b * previous + (1.0 - b) * raw

        def _update(self, context, discrete_state):
            state = discrete_state.get_mutable_vector(self._state)
            state.SetAtIndex(0, self._filtered(context, 0))
            state.SetAtIndex(1, self._filtered(context, 1))

        def _calc_pen_axis(self, context, output):
            output.SetAtIndex(0, self._filtered(context, 1))

        def _calc_filtered(self, context, output):
            # The estimate including this sample (direct feedthrough: no extra delay).
            output.SetAtIndex(0, self._filtered(context))

        def _calc_raw(self, context, output):
            output.SetAtIndex(0, self._raw(context))

    return Impl


ForcePipeline = ForcePipeline_[None]


class BoardNormalInSensorFrame(LeafSystem):
    """The direction into the estimated board, in the F/T sensor frame S (for :class:`ForcePipeline`).

    ``a_S = R_BS(q)^T (-n_B)`` with ``n_B = (-p1, -p2, 1) / |.|`` the estimated plane's upward
    normal and ``R_BS`` the sensor's orientation from the measured joints. The thesis controls
    the force along the gripper's z axis (the pen axis, eq. 2.47); along the board normal the
    measured force leaves out the friction's share ``mu F sin(angle between pen and normal)``,
    which changes sign with the direction of the stroke (default board, 2.7 deg along X: about
    0.03 N of the sensor-minus-true offset while drawing along X). Our addition; it needs the
    plane estimate, which the drawing has.

    Inputs: plane_estimate (3: p1, p2, p4), joint_position_measured (6). Output: force_axis_S (3).
    ``R_GS`` is the sensor's orientation in the tool frame (identity on this station: the sensor
    frame is the flange's, and the tool frame only moves along its z).
    """

    def __init__(self, kinematics, R_GS=np.eye(3)):
        super().__init__()
        self._kin, self._R_GS = kinematics, np.asarray(R_GS, float)
        self.DeclareVectorInputPort("plane_estimate", 3)
        self.DeclareVectorInputPort("joint_position_measured", 6)
        self.DeclareVectorOutputPort("force_axis_S", 3, self._calc,
                                     prerequisites_of_calc={self.all_input_ports_ticket()})
        # The input ports by name, looked up once (the callbacks run every control sample).
        self._input_ports = {self.get_input_port(i).get_name(): self.get_input_port(i)
                             for i in range(self.num_input_ports())}

    def _calc(self, context, output):
        p_hat = self._input_ports["plane_estimate"].Eval(context)
        R_BS = self._kin.fk_tool(self._input_ports["joint_position_measured"].Eval(context))[:3, :3] @ self._R_GS
        output.SetFromVector(R_BS.T @ -plane_normal(p_hat))


class ToolWeightCompensation(LeafSystem):
    """The tared F/T wrench with the change of the tool's weight since the tare removed.

    The sensor is tared once, at the ready pose; the 6-DOF drawing then turns the tool (toward
    the board normal), and the tool's weight in the sensor frame turns with it:
    :func:`vfdrake.control.pen_orientation.tool_weight_change_S` is subtracted from the force
    (the torque is passed on as it is: nothing downstream reads it). ``R_BS`` comes from the
    measured joints; the orientation at the tare is kept in the state, sampled while
    ``tare_request`` is raised (the tool at rest). Before any tare the wrench passes unchanged.

    Parameters
    ----------
    kinematics : vfdrake.kinematics.ArmKinematics
        With the tool frame G (``fk_tool``).
    period : float
        s, the controller's period (the tare request's rate).
    tool_mass_kg : float
        The tool's mass below the sensor (gripper and pen), kg: the controller's load model.
    g_B : array_like, shape (3,)
        Gravity in the base frame, m/s^2.
    R_GS : array_like, shape (3, 3)
        The sensor's orientation in G (identity on this station).

    Inputs: ft_wrench (6, N and N m, sensor frame S), joint_position_measured (6, rad),
    tare_request (1, optional). Output: ft_wrench_compensated (6).
    """

    def __init__(self, kinematics, period, tool_mass_kg, g_B=(0.0, 0.0, -9.81), R_GS=np.eye(3)):
        super().__init__()
        if not (math.isfinite(tool_mass_kg) and tool_mass_kg >= 0):
            raise ValueError(f"ToolWeightCompensation: tool_mass_kg must be finite and >= 0, got {tool_mass_kg}")
        self._kin, self._m = kinematics, float(tool_mass_kg)
        self._g = np.asarray(g_B, float).reshape(3)
        self._R_GS = np.asarray(R_GS, float).reshape(3, 3)
        self._input_ports = {name: self.DeclareVectorInputPort(name, size) for name, size in (
            ("ft_wrench", 6), ("joint_position_measured", 6), ("tare_request", 1))}
        self._state = self.DeclareDiscreteState(np.full(9, np.nan))     # R_BS at the tare, row-major
        self.DeclarePeriodicDiscreteUpdateEvent(float(period), 0.0, self._update)
        self.DeclareVectorOutputPort("ft_wrench_compensated", 6, self._calc,
                                     prerequisites_of_calc={self.xd_ticket(), self.all_input_ports_ticket()})

    def _R_BS(self, context):
        return self._kin.fk_tool(self._input_ports["joint_position_measured"].Eval(context))[:3, :3] @ self._R_GS

    def _update(self, context, discrete_state):
        port = self._input_ports["tare_request"]
        if port.HasValue(context) and port.Eval(context)[0] > 0.5:
            discrete_state.get_mutable_vector(self._state).set_value(self._R_BS(context).ravel())

    def _calc(self, context, output):
        wrench = np.array(self._input_ports["ft_wrench"].Eval(context), float)
        R_tare = context.get_discrete_state(self._state).get_value()
        if np.all(np.isfinite(R_tare)):
            wrench[:3] -= tool_weight_change_S(self._R_BS(context), R_tare.reshape(3, 3), self._m, self._g)
        output.SetFromVector(wrench)
