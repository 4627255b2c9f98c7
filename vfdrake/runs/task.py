"""Running the task diagrams: the whole task, the grasp and the drawing, with metrics.

Each run builds its Diagram, creates a ``Simulator`` and calls ``AdvanceTo`` once: the
simulation runs from the default context to the end (done, or a stop and its retract, or the
time limit). A monitor reads the phase to print progress and to end the run early; nothing is
written into a context. The figures are computed afterwards from the logs in the Context
(:mod:`vfdrake.analysis.task_metrics`).
"""
from __future__ import annotations

import dataclasses as dc
import time

from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import EventStatus

from ..analysis.task_metrics import draw_metrics, grasp_metrics, imperfection_metrics
from ..diagrams.draw import build_draw_diagram, controller_pen_stiffness
from ..diagrams.grasp import build_grasp_diagram
from ..diagrams.task import build_task_diagram
from ..errors import note_interrupt, pending_interrupt, raise_if_interrupted
from ..runio import checkpoint_active_run
from ..runio import progress as default_progress
from ..systems.task_sequencer import task_phase_name

__all__ = ["Run", "simulate_until", "run_task", "run_grasp", "run_draw"]


@dc.dataclass
class Run:
    """A finished simulation: its metrics, the diagram object (handles and loggers) and the
    simulator (``simulator.get_context()`` holds every log and state)."""
    metrics: dict
    built: object
    simulator: object

    @property
    def context(self):
        return self.simulator.get_context()


def simulate_until(diagram, phase_of, sim_seconds, label, stop_phases=("done",), retract_phases=("safety_stop",),
                   retract_seconds=1.5, progress=default_progress, visualizer=None, check_period=1.0 / 15.0):
    """Simulate ``diagram`` from its default context: one ``AdvanceTo(sim_seconds)`` that a monitor
    ends early when ``phase_of(root context)`` is in ``stop_phases``, or ``retract_seconds`` after
    it entered one of ``retract_phases`` (the retract). Prints a line at each phase change.

    A SIGINT or SIGTERM (:class:`vfdrake.errors.RunInterrupted`) during the simulation ends it
    where it is, returning normally with the interrupt noted
    (:func:`vfdrake.errors.note_interrupt`): the caller evaluates the logs so far and the
    command's :class:`vfdrake.runio.RunRecorder` re-raises it after writing them. With an
    interrupt already noted, it raises at once (a stopped run starts no new simulation).

    Returns
    -------
    simulator : pydrake Simulator (its context holds the logs)
    wall_seconds : float
        Wall time of the simulation alone.
    """
    simulator = Simulator(diagram)
    watch = {"next": 0.0, "phase": None, "stop_at": None}

    def monitor(context):
        t = context.get_time()
        if t < watch["next"]:
            return EventStatus.DidNothing()
        watch["next"] = t + check_period
        phase = phase_of(context)
        if phase != watch["phase"]:
            progress(f"{label}: t = {t:.1f} s, phase {phase}")
            checkpoint_active_run(f"{label}: phase {phase} at t = {t:.1f} s")
            watch["phase"] = phase
        if phase in stop_phases:
            return EventStatus.ReachedTermination(diagram, f"{label}: {phase}")
        if phase in retract_phases:
            if watch["stop_at"] is None:
                watch["stop_at"] = t + retract_seconds
            elif t >= watch["stop_at"]:
                return EventStatus.ReachedTermination(diagram, f"{label}: {phase}, retracted")
        return EventStatus.Succeeded()

    raise_if_interrupted()
    simulator.set_monitor(monitor)
    simulator.Initialize()
    if visualizer is not None:
        visualizer.StartRecording()
    start = time.perf_counter()
    try:
        simulator.AdvanceTo(float(sim_seconds))
    except KeyboardInterrupt as interrupt:
        # SIGINT / SIGTERM (vfdrake.cli): end here; the logs up to now stay in the context and the
        # run evaluates and writes them before the command exits (RunRecorder re-raises).
        name = note_interrupt(interrupt)
        progress(f"{label}: interrupted by {name} at t = {simulator.get_context().get_time():.2f} s; "
                 "keeping what was measured")
    wall = time.perf_counter() - start
    if visualizer is not None:
        visualizer.StopRecording()
        visualizer.PublishRecording()
    return simulator, wall


def _timing(metrics, simulator, wall, station):
    """The run's timing and how its cameras measured (``rendering``: True for rendered images,
    False for projected dots, ``image.features``)."""
    t = float(simulator.get_context().get_time())
    metrics.update({"sim_seconds": t, "simulation_wall_seconds": wall, "realtime_factor": t / wall if wall else None,
                    "rendering": station.features == "rendered"})
    if pending_interrupt() is not None:
        metrics.update({"interrupted": True, "interrupted_by": pending_interrupt()})
    return metrics


def run_task(scenario, calibration, *, sim_seconds=120.0, grasp_options=None, draw_options=None, force_law=None,
             plane_estimator=None, meshcat=None, progress=default_progress):
    """The whole task (grasp, then draw) in one simulation of :func:`vfdrake.build_task_diagram`.

    Returns
    -------
    Run
        ``metrics``: every grasp metric (``grasp_*``, :func:`~vfdrake.analysis.task_metrics.grasp_metrics`),
        every drawing metric (:func:`~vfdrake.analysis.task_metrics.draw_metrics`), ``task_phase``,
        ``task_success`` (the grasp succeeded and the drawing reached done), ``sim_seconds``,
        ``simulation_wall_seconds``, ``realtime_factor`` and ``rendering`` (False with projected
        features, ``scenario.image.features``).
    """
    task = build_task_diagram(scenario, calibration, grasp_options=grasp_options, draw_options=draw_options,
                              force_law=force_law, plane_estimator=plane_estimator, meshcat=meshcat)
    port = task.diagram.GetOutputPort("task_phase")
    simulator, wall = simulate_until(task.diagram, lambda c: task_phase_name(port.Eval(c)[0]), sim_seconds, "task",
                                     progress=progress, visualizer=task.station.visualizer)
    context = simulator.get_context()
    metrics = {"task_phase": task_phase_name(port.Eval(context)[0])}
    metrics.update(grasp_metrics(task.grasp, task.loggers, context, task.station, task.truth_poses, prefix="grasp_"))
    metrics.update(draw_metrics(task.draw, task.loggers, context, task.station, task.truth_poses, task.draw_options))
    metrics.update(imperfection_metrics(scenario, controller_pen_stiffness(scenario, task.draw_options), task.loggers,
                                        context, task.station, task.truth_poses))
    metrics["task_success"] = bool(metrics["grasp_success"] and metrics["draw_phase"] == "done")
    return Run(_timing(metrics, simulator, wall, task.station), task, simulator)


def run_grasp(scenario, calibration, *, sim_seconds=30.0, options=None, meshcat=None, progress=default_progress):
    """The grasp alone (:func:`vfdrake.build_grasp_diagram`); metrics as :func:`run_task`'s ``grasp_*``."""
    grasp = build_grasp_diagram(scenario, calibration, options=options, meshcat=meshcat)
    supervisor = grasp.supervisor
    simulator, wall = simulate_until(grasp.diagram, supervisor.phase_name, sim_seconds, "grasp",
                                     stop_phases=("done", "abort"), progress=progress,
                                     visualizer=grasp.station.visualizer)
    metrics = grasp_metrics(grasp.blocks, grasp.loggers, simulator.get_context(), grasp.station, grasp.truth_poses)
    return Run(_timing(metrics, simulator, wall, grasp.station), grasp, simulator)


def run_draw(scenario, calibration, *, sim_seconds=90.0, options=None, force_law=None, plane_estimator=None,
             meshcat=None, progress=default_progress):
    """The drawing alone, the pen held at the ready pose (:func:`vfdrake.build_draw_diagram`)."""
    draw = build_draw_diagram(scenario, calibration, options=options, meshcat=meshcat, force_law=force_law,
                              plane_estimator=plane_estimator)
    simulator, wall = simulate_until(draw.diagram, draw.supervisor.phase_name, sim_seconds, "draw", progress=progress,
                                     visualizer=draw.station.visualizer)
    context = simulator.get_context()
    metrics = draw_metrics(draw.blocks, draw.loggers, context, draw.station, draw.truth_poses, draw.options)
    metrics.update(imperfection_metrics(draw.station.scenario, controller_pen_stiffness(draw.station.scenario,
                                                                                        draw.options),
                                        draw.loggers, context, draw.station, draw.truth_poses))
    return Run(_timing(metrics, simulator, wall, draw.station), draw, simulator)
