"""The force loop cut from a task or drawing diagram (thesis Fig. 2.4, eqs. 2.45-2.47), for its
frequency analysis.

The cut keeps the blocks the loop runs through in the diagram it comes from: a copy of its
force law (whatever law was swapped in) and of its F/T pipeline, with the vision screw held
still and the mode at force control; the station (multibody plant, contact, joint servo, F/T
sensor) is replaced along the pressing direction by
:class:`~vfdrake.systems.force_loop_model.NormalAxisStationModel` (the servo with T_rob, the
controller's nominal pen stiffness, the sensor's sampling delay: the designer's model, which the
measured response of the full diagram checks). Everything runs at the controller period, so the
cut is a one-rate discrete diagram that :func:`vfdrake.systems.linearization.linearize_discrete`
hands to Drake's ``FirstOrderTaylorApproximation``. Wiring only.
"""
from __future__ import annotations

import math

import numpy as np
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource, MatrixGain

from ..systems.force_loop_model import NormalAxisStationModel
from ..systems.linearization import clone_system
from .draw import controller_pen_stiffness

__all__ = ["build_force_loop_cut", "sensor_delay_s", "operating_context"]


def sensor_delay_s(scenario, period):
    """Mean age (s) of the F/T reading the controller uses at its samples (period ``period``).

    Three parts, from the station's schedule (:func:`vfdrake.station.build_station`): the time
    since the sensor's last sample strictly before the controller's (a sample at the same
    instant is not seen: Drake's discrete updates at one time all read the state before them),
    averaged over the controller's samples; half the sensor's period when it averages its
    filtered signal over each period (``average_samples``); and the lag ``1 / (2 pi f_c)`` of the
    JR3's internal first-order low-pass. A sensor read at the controller's samples
    (``synchronized``) samples one plant step before each.
    """
    fs = scenario.force_sensor
    if fs.synchronized:
        sensor_period, offset = float(period), float(period) - scenario.time_step
    else:
        n_sub = max(1, int(round(fs.sample_period_s * fs.raw_rate_hz)))
        sensor_period, offset = n_sub / fs.raw_rate_hz, 0.0
    reads = np.arange(1, 1 + max(1, int(round(60.0 / period)))) * float(period)     # a minute of samples
    last = offset + np.floor((reads - offset - 1e-9) / sensor_period) * sensor_period
    hold = float(np.mean(reads - last))
    averaging = 0.5 * sensor_period if fs.average_samples else 0.0
    return hold + averaging + 1.0 / (2.0 * math.pi * fs.lowpass_cutoff_hz)


def _blocks_of(source):
    """(force law, F/T pipeline, scenario, period, draw options) of a Task- or DrawDiagram."""
    try:
        return (source.force_law, source.force_pipeline, source.station.scenario, float(source.period),
                source.draw_options)
    except AttributeError as error:
        raise TypeError(f"build_force_loop_cut needs a TaskDiagram or DrawDiagram (vfdrake.build_task_diagram / "
                        f"build_draw_diagram), got {type(source).__name__}") from error


def build_force_loop_cut(source, loop="closed", servo_time_constant=None, pen_axis_S=(1.0, 0.0, 0.0),
                         servo_dead_time=None):
    """The force loop of ``source`` as a one-rate Drake diagram (see the module docstring).

    Parameters
    ----------
    source : vfdrake.diagrams.task.TaskDiagram or vfdrake.diagrams.draw.DrawDiagram
        The diagram whose force law and F/T pipeline are analysed.
    loop : {"closed", "open"}
        "closed": input ``force_reference`` (N) -> output ``truth_contact_force`` (N).
        "open": the loop broken at the force measurement: input ``measured_force_in`` (N, fed
        to the F/T pipeline) -> output ``measured_force_out`` (N, what the sensor would read);
        the loop transfer function is L = -(out / in).
    servo_time_constant : float, optional
        T_rob (s), e.g. identified from a step (:func:`vfdrake.station.identify_servo_time_constant`);
        default the controller's model, ``scenario.control.T_rob_s``.
    pen_axis_S : array_like, shape (3,)
        The pressing direction in the sensor frame (the pipeline's measuring axis, taken as a
        constant: the board normal's small tilt from the pen axis is left out).
    servo_dead_time : float, optional
        The robot's dead time (s), e.g. identified with T_rob; default the controller's model,
        ``scenario.control.servo_dead_time_s``.

    Returns
    -------
    pydrake Diagram (float), with subsystems ``force_law``, ``ft_pipeline``, ``station_normal_axis``.
    """
    if loop not in ("closed", "open"):
        raise ValueError(f"loop must be 'closed' or 'open', got {loop!r}")
    force_law, pipeline, scenario, h, options = _blocks_of(source)
    robot = scenario.robot
    T_v = scenario.control.T_rob_s if servo_time_constant is None else float(servo_time_constant)
    dead_time = scenario.control.servo_dead_time_s if servo_dead_time is None else float(servo_dead_time)
    # The reading's age enters the model as the sensor's delay up to one period, beyond it as
    # loop dead time (a delay anywhere in the loop costs the same phase).
    age = sensor_delay_s(scenario, h)
    sensor_delay, dead_time = min(age, h), dead_time + max(0.0, age - h)
    axis_S = np.asarray(pen_axis_S, float)
    k_z = controller_pen_stiffness(scenario, options)      # the designer's model, not the plant's spring
    builder = DiagramBuilder()
    law = builder.AddSystem(clone_system(force_law))
    law.set_name("force_law")
    sensing = builder.AddSystem(clone_system(pipeline))
    sensing.set_name("ft_pipeline")
    model = builder.AddSystem(NormalAxisStationModel(h, T_v, robot.servo_position_gain, k_z, options.force_reference_N,
                                                     sensor_delay=sensor_delay, pen_axis_S=axis_S,
                                                     servo_delay=dead_time))
    model.set_name("station_normal_axis")
    vision = builder.AddSystem(ConstantVectorSource(np.zeros(6)))
    vision.set_name("vision_screw (held still)")
    mode = builder.AddSystem(ConstantVectorSource([2.0]))
    mode.set_name("force_mode (2: force control)")
    C = builder.Connect
    C(vision.get_output_port(), law.GetInputPort("vision_screw"))
    C(mode.get_output_port(), law.GetInputPort("force_mode"))
    C(sensing.GetOutputPort("contact_force"), law.GetInputPort("contact_force"))
    C(law.GetOutputPort("velocity_screw"), model.GetInputPort("velocity_screw"))
    if loop == "closed":
        C(model.GetOutputPort("ft_wrench"), sensing.GetInputPort("ft_wrench"))
        builder.ExportInput(law.GetInputPort("force_reference"), "force_reference")
        builder.ExportOutput(model.GetOutputPort("truth_contact_force"), "truth_contact_force")
    else:
        reference = builder.AddSystem(ConstantVectorSource([options.force_reference_N]))
        C(reference.get_output_port(), law.GetInputPort("force_reference"))
        to_wrench = builder.AddSystem(MatrixGain(np.concatenate([-axis_S, np.zeros(3)]).reshape(6, 1)))
        to_wrench.set_name("force_to_wrench")
        C(to_wrench.get_output_port(), sensing.GetInputPort("ft_wrench"))
        builder.ExportInput(to_wrench.get_input_port(), "measured_force_in")
        from_wrench = builder.AddSystem(MatrixGain(np.concatenate([-axis_S, np.zeros(3)]).reshape(1, 6)))
        from_wrench.set_name("wrench_to_force")
        C(model.GetOutputPort("ft_wrench"), from_wrench.get_input_port())
        builder.ExportOutput(from_wrench.get_output_port(), "measured_force_out")
    diagram = builder.Build()
    diagram.set_name(f"force_loop_cut_{loop}_{1.0 / h:g}Hz")
    return diagram


def operating_context(cut, force_reference):
    """Context of a :func:`build_force_loop_cut` diagram at its equilibrium: pressing at F_r with
    the F/T pipeline's filter settled on F_r (the station model starts there), the input at it."""
    context = cut.CreateDefaultContext()
    pipeline = cut.GetSubsystemByName("ft_pipeline")
    pipeline.GetMyMutableContextFromRoot(context).SetDiscreteState([float(force_reference)] * 2)
    cut.get_input_port(0).FixValue(context, [float(force_reference)])
    return context
