"""Run outputs shared by the commands: the output folder, metrics.json, progress lines.

Every command writes to ``--out DIR``: ``metrics.json`` (flat keys, SI units in the names),
the resolved ``scenario.yaml``, PNG plots and ``replay.html``. A failed run still writes what
it measured: :class:`RunRecorder` keeps the metrics as they come and writes them (with an
``error`` key) even when the run raises.
"""
from __future__ import annotations

import json
import math
import sys
import time
import traceback
from pathlib import Path

import numpy as np

__all__ = ["RunRecorder", "progress", "to_jsonable"]


def to_jsonable(value):
    """numpy scalars/arrays and non-finite floats to JSON-safe values (NaN -> null)."""
    if isinstance(value, dict):
        return {str(k): to_jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [to_jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return to_jsonable(value.tolist())
    if isinstance(value, (np.floating, float)):
        v = float(value)
        return v if math.isfinite(v) else None
    if isinstance(value, (np.integer,)):
        return int(value)
    if isinstance(value, (np.bool_,)):
        return bool(value)
    return value


def progress(message, stream=None):
    """One progress line on stderr (so stdout stays machine-readable)."""
    print(f"[vfdrake] {message}", file=stream or sys.stderr, flush=True)


class RunRecorder:
    """Collects metrics for one run and writes ``metrics.json`` whatever happens.

    Use as a context manager::

        with RunRecorder(out_dir, command="scene") as run:
            run.metrics["sim_seconds"] = 3.0
            ...
    On an exception, metrics.json gets ``"error": "<type>: <message>"`` and the exception
    propagates.
    """

    def __init__(self, out_dir, command):
        self.out = Path(out_dir)
        self.out.mkdir(parents=True, exist_ok=True)
        self.metrics = {"command": command}
        self._start = time.perf_counter()

    def path(self, name):
        return self.out / name

    def write(self):
        self.metrics.setdefault("wall_seconds", time.perf_counter() - self._start)
        (self.out / "metrics.json").write_text(json.dumps(to_jsonable(self.metrics), indent=2, sort_keys=True))

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, tb):
        if exc is not None:
            self.metrics["error"] = f"{exc_type.__name__}: {exc}"
            self.metrics["traceback"] = "".join(traceback.format_exception(exc_type, exc, tb))[-4000:]
        self.write()
        return False
