"""The task sequencer: the grasp, then the drawing (thesis chapter 3), as one task phase.

Stateless: the task's phase is a function of the two supervisors' phases (their state machines
hold all the state). It starts the drawing supervisor when the grasp is done and tells the
switches in front of the trajectory block which supervisor drives the arm.
"""
from __future__ import annotations

from pydrake.common.value import AbstractValue
from pydrake.systems.framework import InputPortIndex, LeafSystem

from .draw_supervisor import DRAW_PHASES
from .grasp_supervisor import GRASP_PHASES

__all__ = ["TaskSequencer", "TASK_PHASES", "task_phase_name"]

#: Phases of the whole task, in code order (output ``task_phase``), ending in done and safety_stop.
TASK_PHASES = ("look", "clear_view", "pregrasp", "descend", "close", "lift_pen", "reorient", "ready",
               "detect_dots", "tare", "transport", "approach", "draw", "lift", "done", "safety_stop")

_FROM_GRASP = {"wait": "look", "look": "look", "clear_view": "clear_view", "pregrasp": "pregrasp",
               "descend": "descend", "close": "close", "lift": "lift_pen", "abort": "safety_stop"}
_FROM_DRAW = {"wait": "reorient", "reorient": "reorient", "ready": "ready", "detect": "detect_dots", "tare": "tare",
              "transport": "transport", "approach": "approach", "draw": "draw", "lift": "lift", "done": "done",
              "safety_stop": "safety_stop"}


def task_phase_name(code):
    """The name of a ``task_phase`` code."""
    return TASK_PHASES[int(round(float(code)))]


class TaskSequencer(LeafSystem):
    """Grasp first, then draw.

    Input ports
    -----------
    grasp_phase (1: index into ``GRASP_PHASES``), draw_phase (2: [index into ``DRAW_PHASES``,
    segment]).

    Output ports
    ------------
    task_phase (1: index into :data:`TASK_PHASES`), draw_start (1: 1 once the grasp is done),
    active_supervisor (abstract ``InputPortIndex``: 1 while grasping, 2 from the drawing on; for
    ``PortSwitch`` systems whose first declared input (index 1, after the selector at 0) is the
    grasp's and the second (index 2) the drawing's).
    """

    def __init__(self):
        super().__init__()
        self.DeclareVectorInputPort("grasp_phase", 1)
        self.DeclareVectorInputPort("draw_phase", 2)
        inputs = {self.all_input_ports_ticket()}
        self.DeclareVectorOutputPort("task_phase", 1, self._calc_phase, prerequisites_of_calc=inputs)
        self.DeclareVectorOutputPort("draw_start", 1, lambda context, output: output.SetAtIndex(
            0, 1.0 if self._grasped(context) else 0.0), prerequisites_of_calc=inputs)
        self.DeclareAbstractOutputPort("active_supervisor", lambda: AbstractValue.Make(InputPortIndex(1)),
                                       self._calc_active, prerequisites_of_calc=inputs)
        # The input ports by name, looked up once (the callbacks run every control sample).
        self._input_ports = {self.get_input_port(i).get_name(): self.get_input_port(i)
                             for i in range(self.num_input_ports())}

    def _grasp(self, context):
        return GRASP_PHASES[int(round(self._input_ports["grasp_phase"].Eval(context)[0]))]

    def _grasped(self, context):
        return self._grasp(context) == "done"

    def phase(self, context):
        """The task phase's name."""
        grasp = self._grasp(context)
        if grasp != "done":
            return _FROM_GRASP[grasp]
        return _FROM_DRAW[DRAW_PHASES[int(round(self._input_ports["draw_phase"].Eval(context)[0]))]]

    def _calc_phase(self, context, output):
        output.SetAtIndex(0, TASK_PHASES.index(self.phase(context)))

    def _calc_active(self, context, output):
        output.set_value(InputPortIndex(2 if self._grasped(context) else 1))
