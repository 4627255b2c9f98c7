"""Drake systems for the frequency analysis of the force loop (thesis 2.4, eqs. 2.45-2.47).

* :class:`NormalAxisStationModel_` (templated): the station seen by the force loop along the
  pen axis, sampled at the controller period: the joint servo driven by the screw-to-trajectory
  references (exact sampling of the station's cascade,
  :func:`vfdrake.control.force_loop_dynamics.servo_axis_step_matrices`), the pen-and-board
  stiffness, and the F/T sensor's sampling delay. Wired with the real, templated
  :class:`~vfdrake.systems.force_sensing.ForcePipeline_` and :class:`~vfdrake.systems.force_law.ForceLaw_`
  it forms a one-rate diagram that Drake linearizes (AutoDiffXd).
* :class:`ForceReferenceSweep`: the force reference of the nonlinear drawing diagram with a
  multisine added once drawing has started (the measured frequency response).
"""
from __future__ import annotations

import numpy as np
from pydrake.systems.framework import LeafSystem, LeafSystem_
from pydrake.autodiffutils import AutoDiffXd
from pydrake.systems.scalar_conversion import TemplateSystem

from ..control.force_loop_dynamics import schroeder_multisine, servo_axis_step_matrices

__all__ = ["NormalAxisStationModel_", "NormalAxisStationModel", "ForceReferenceSweep"]


@TemplateSystem.define("NormalAxisStationModel_", T_list=(float, AutoDiffXd))
def NormalAxisStationModel_(T):

    class Impl(LeafSystem_[T]):
        """The station along the pressing direction, at the controller period (a model).

        State ``[q_s, v_s, p, r, (v_(k-1), ..., v_(k-n_d),) dF_prev]``: the servo's position (m,
        along the pressing direction, 0 at the operating point) and velocity, its interpolated
        reference, the integral of the references, with a ``servo_delay`` the n_d past pressing
        velocities still on their way to the servo
        (:func:`~vfdrake.control.force_loop_dynamics.servo_axis_step_matrices`), and the contact
        force at the previous sample minus F_0.

        * Input ``velocity_screw`` (6): the force loop's screw; its base-z part times
          ``press_z`` is the pressing velocity v (m/s), held over the sample (eq. 2.31).
        * Output ``ft_wrench`` (6): what the F/T sensor reports, ``-F_meas`` along the pen axis
          in the sensor frame (the environment's push on the tool), where ``F_meas`` is the
          contact force ``sensor_delay`` seconds ago (linear interpolation between this sample
          and the previous one: the sensor samples at its own rate, unsynchronized with the
          controller, so the reading is on average half a sensor period old).
        * Output ``truth_contact_force`` (1): ``F_0 + k q_s`` (N).

        Parameters
        ----------
        period : float
            Controller period h, s.
        servo_time_constant, servo_position_gain : float
            T_rob (s), the robot's first-order time constant as identified from a step (eq.
            2.45: :func:`vfdrake.station.identify_servo_time_constant`, or the controller's
            model ``scenario.control.T_rob_s``), and K_p (1/s) of the servo's position loop.
        stiffness : float
            Combined pen spring and board stiffness k_z, N/m (eq. 2.46).
        force_operating_point : float
            F_0, N (the force reference).
        sensor_delay : float
            Age of the F/T reading at the controller's sample, s (0 <= delay <= h).
        servo_delay : float
            The robot's dead time, s (>= 0): its references reach the servo this much later (the
            identified ``servo_dead_time_s``; 0: none).
        """

        def _construct(self, period, servo_time_constant, servo_position_gain, stiffness, force_operating_point,
                       sensor_delay=0.0, press_z=-1.0, pen_axis_S=(1.0, 0.0, 0.0), servo_delay=0.0, converter=None):
            LeafSystem_[T].__init__(self, converter)
            self._args = (period, servo_time_constant, servo_position_gain, stiffness, force_operating_point,
                          sensor_delay, press_z, tuple(pen_axis_S), float(servo_delay))
            h = float(period)
            if not 0.0 <= sensor_delay <= h:
                raise ValueError(f"sensor_delay must be in [0, period = {h}] s, got {sensor_delay}")
            self._A, self._B = servo_axis_step_matrices(h, servo_time_constant, servo_position_gain,
                                                        reference_delay=servo_delay)
            self._n = len(self._B)
            self._k, self._F0 = float(stiffness), float(force_operating_point)
            self._alpha = float(sensor_delay) / h
            self._press = float(press_z)
            axis = np.asarray(pen_axis_S, float)
            self._axis = axis / np.linalg.norm(axis)
            self.DeclareVectorInputPort("velocity_screw", 6)
            self._state = self.DeclareDiscreteState(self._n + 1)        # zero: at the operating point
            self.DeclarePeriodicDiscreteUpdateEvent(h, 0.0, self._update)
            state_only = {self.xd_ticket()}            # no feedthrough: the outputs depend on the state
            self.DeclareVectorOutputPort("ft_wrench", 6, self._calc_wrench, prerequisites_of_calc=state_only)
            self.DeclareVectorOutputPort("truth_contact_force", 1, self._calc_force, prerequisites_of_calc=state_only)

        def _construct_copy(self, other, converter=None):
            Impl._construct(self, *other._args, converter=converter)

        def _x(self, context):
            return context.get_discrete_state(self._state).CopyToVector()

        def _force(self, x):
            return self._F0 + self._k * x[0]

        def _calc_force(self, context, output):
            output.SetAtIndex(0, self._force(self._x(context)))

        def _calc_wrench(self, context, output):
            x = self._x(context)
            measured = (1.0 - self._alpha) * self._force(x) + self._alpha * (self._F0 + x[self._n])
            output.SetFromVector(np.array([-measured * a for a in self._axis] + [0.0 * measured] * 3))

        def _update(self, context, discrete_state):
            x = self._x(context)
            v = self._press * self.get_input_port(0).Eval(context)[2]
            n = self._n
            servo = [sum(self._A[i, j] * x[j] for j in range(n)) + self._B[i] * v for i in range(n)]
            discrete_state.get_mutable_vector(self._state).SetFromVector(np.array(servo + [self._k * x[0]]))

    return Impl


NormalAxisStationModel = NormalAxisStationModel_[None]


class ForceReferenceSweep(LeafSystem):
    """Force reference F_r plus a multisine once the drawing has started.

    Input ``phase`` (2: the drawing supervisor's [phase index, segment]); the excitation starts
    ``start_delay_s`` after the first sample in phase ``draw_phase_index`` and fades in over
    ``ramp_s`` (a raised-cosine window, so that the start is no step). Output
    ``force_reference`` (1, N); ``sweep_start_time`` (1, s; NaN until started).
    """

    def __init__(self, period, force_reference, frequencies_hz, amplitudes_N, draw_phase_index,
                 start_delay_s=0.5, ramp_s=1.0):
        super().__init__()
        self._F_r = float(force_reference)
        self._f = np.asarray(frequencies_hz, float)
        self._a = np.broadcast_to(np.asarray(amplitudes_N, float), self._f.shape).copy()
        self._draw = int(draw_phase_index)
        self._delay, self._ramp = float(start_delay_s), float(ramp_s)
        self.DeclareVectorInputPort("phase", 2)
        self._state = self.DeclareDiscreteState([np.nan])
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._update)
        self.DeclareVectorOutputPort("force_reference", 1, self._calc,
                                     prerequisites_of_calc={self.xd_ticket(), self.time_ticket()})
        self.DeclareVectorOutputPort("sweep_start_time", 1, lambda c, o: o.SetFromVector(
            c.get_discrete_state(self._state).get_value()), prerequisites_of_calc={self.xd_ticket()})

    def excitation(self, t_since_start):
        """The added multisine (N) at times since the sweep's start (the window included)."""
        tau = np.asarray(t_since_start, float)
        window = np.where(tau < self._ramp, 0.5 - 0.5 * np.cos(np.pi * np.clip(tau, 0, None) / self._ramp), 1.0)
        return np.where(tau >= 0, window * schroeder_multisine(self._f, self._a, tau), 0.0)

    def _update(self, context, discrete_state):
        start = context.get_discrete_state(self._state).get_value()[0]
        phase = self.get_input_port(0).Eval(context)[0]
        if np.isnan(start) and int(round(phase)) == self._draw:
            discrete_state.get_mutable_vector(self._state).SetAtIndex(0, context.get_time() + self._delay)

    def _calc(self, context, output):
        start = context.get_discrete_state(self._state).get_value()[0]
        value = self._F_r
        if np.isfinite(start):
            value += float(self.excitation(context.get_time() - start))
        output.SetAtIndex(0, value)
