"""What the Python LeafSystems cost in the closed loop, per control sample (issue 16, item 3).

:class:`PythonCostMeter` is a context manager: diagrams built inside it get every callback of a
vfdrake Python ``LeafSystem`` (output-port calculations, periodic discrete and unrestricted update
events) wrapped in a stopwatch (the thread's CPU time by default). The time is *exclusive*: when one block's callback evaluates
another block's output, the inner callback's time goes to the inner block and not twice to the
outer one; C++ work done inside a callback (a plant output evaluated on demand, a render) stays
with the block that asked for it. Each callback's time is put in the bucket of its context's
simulated time at the control period (``floor(t / period)``), so the cost of one control sample
is the sum of its bucket.

Nothing here is a Drake feature: Drake's systems have no per-callback profiler, and ``cProfile``
counts the C++ work below a Python call to whichever Python frame is on top and inflates Python
code several-fold. The meter wraps the ``LeafSystem.Declare*`` methods for the duration of the
``with`` block only (the systems built outside it are untouched and pay nothing).

Blocks are grouped: ``control`` (the controller's blocks: tracker, IBVS, force law, plane
estimator, supervisors, detectors, planners), ``sensors`` (the station's simulated cameras and
F/T sensor, render posing: what hardware would do) and ``truth`` (evaluation-only loggers).
"""
from __future__ import annotations

import math
import time
from collections import defaultdict

import numpy as np

__all__ = ["PythonCostMeter", "block_group"]

#: Modules whose systems simulate the station's hardware (cameras, F/T sensor, render posing).
SENSOR_MODULES = ("vfdrake.systems.station_sensors", "vfdrake.systems.render_scene", "vfdrake.station")
#: Modules and classes of evaluation-only (ground-truth) systems.
TRUTH_MODULES = ("vfdrake.systems.truth",)
TRUTH_CLASSES = ("TipContactForce",)

_WRAPPED = {
    # method name: (positional index of the callback, keyword name)
    "DeclareVectorOutputPort": (2, "calc"),
    "DeclareAbstractOutputPort": (2, "calc"),
    "DeclarePeriodicDiscreteUpdateEvent": (2, "update"),
    "DeclarePeriodicUnrestrictedUpdateEvent": (2, "update"),
    "DeclarePeriodicPublishEvent": (2, "publish"),
}


def block_group(system) -> str:
    """``"control"``, ``"sensors"`` or ``"truth"`` for a vfdrake system (see the module docstring)."""
    cls = type(system)
    if cls.__name__ in TRUTH_CLASSES or cls.__module__.startswith(TRUTH_MODULES):
        return "truth"
    if cls.__module__.startswith(SENSOR_MODULES):
        return "sensors"
    return "control"


class PythonCostMeter:
    """Exclusive wall time of vfdrake's Python LeafSystem callbacks, bucketed per control sample.

    Parameters
    ----------
    period : float
        The control period, s (the buckets' width).
    clock : callable, optional
        Seconds now. Default ``time.thread_time``: the CPU time of the simulating thread, so that
        the figure does not depend on what else the machine runs (a wall clock,
        ``time.perf_counter``, adds the time the thread waited for a core); the tests pass a
        fake clock.

    Use
    ---
    ``with PythonCostMeter(1 / 15) as meter: diagram = build_task_diagram(...)``, then simulate
    (inside or after the ``with``: the wrappers stay in the built systems), then
    :meth:`per_sample_ms` and :meth:`by_block_ms`.
    """

    def __init__(self, period: float, clock=time.thread_time):
        if not (np.isfinite(period) and period > 0):
            raise ValueError(f"PythonCostMeter: period must be > 0 s, got {period}")
        self.period = float(period)
        self._clock = clock
        self._stack = []                               # [start, time of the children] per open callback
        self._buckets = defaultdict(lambda: defaultdict(float))   # group -> bucket -> seconds
        self._blocks = defaultdict(float)              # (system, group) -> seconds
        self._calls = defaultdict(int)
        self._systems = []
        self._originals = {}

    # ------------------------------------------------------------------ installing the wrappers
    def __enter__(self):
        from pydrake.systems.framework import LeafSystem
        for name, (index, keyword) in _WRAPPED.items():
            original = getattr(LeafSystem, name)
            self._originals[name] = original
            setattr(LeafSystem, name, self._declaring(original, index, keyword))
        return self

    def __exit__(self, *exc):
        from pydrake.systems.framework import LeafSystem
        for name, original in self._originals.items():
            setattr(LeafSystem, name, original)
        self._originals.clear()
        return False

    def _declaring(self, original, index, keyword):
        meter = self

        def declare(system, *args, **kwargs):
            if type(system).__module__.startswith("vfdrake"):
                if keyword in kwargs and callable(kwargs[keyword]):
                    kwargs[keyword] = meter._timed(system, kwargs[keyword])
                elif len(args) > index and callable(args[index]):
                    args = args[:index] + (meter._timed(system, args[index]),) + args[index + 1:]
            return original(system, *args, **kwargs)
        return declare

    def _timed(self, system, callback):
        if system not in self._systems:
            self._systems.append(system)
        group = block_group(system)
        key = (self._systems.index(system), group)
        stack, buckets, blocks, calls, period = self._stack, self._buckets[group], self._blocks, self._calls, self.period
        clock = self._clock

        def timed(context, *args):
            frame = [clock(), 0.0]
            stack.append(frame)
            try:
                return callback(context, *args)
            finally:
                stack.pop()
                elapsed = clock() - frame[0]
                own = elapsed - frame[1]
                if stack:
                    stack[-1][1] += elapsed
                buckets[math.floor(context.get_time() / period + 1e-9)] += own
                blocks[key] += own
                calls[key] += 1
        return timed

    # ------------------------------------------------------------------ results
    def per_sample_ms(self, group: str = "control", start_time: float = 0.0) -> np.ndarray:
        """Cost of each control sample from ``start_time`` on (the buckets with any callback of
        ``group``), ms, in time order."""
        buckets = self._buckets.get(group, {})
        first = math.floor(start_time / self.period + 1e-9)
        return np.array([buckets[k] * 1e3 for k in sorted(buckets) if k >= first])

    def summary(self, start_time: float = 0.0) -> dict:
        """Median, 90th percentile and mean per sample of each group, ms, and the sample count."""
        out = {}
        for group in ("control", "sensors", "truth"):
            values = self.per_sample_ms(group, start_time)
            out[group] = {"median_ms": float(np.median(values)) if values.size else float("nan"),
                          "p90_ms": float(np.percentile(values, 90)) if values.size else float("nan"),
                          "mean_ms": float(values.mean()) if values.size else float("nan"),
                          "samples": int(values.size)}
        return out

    def by_block_ms(self) -> list:
        """(block name, group, total ms, calls), most expensive first."""
        rows = [(self._systems[i].get_name() or type(self._systems[i]).__name__, group, seconds * 1e3,
                 self._calls[(i, group)]) for (i, group), seconds in self._blocks.items()]
        return sorted(rows, key=lambda row: -row[2])
