"""Run outputs shared by the commands: the output folder, metrics.json, progress lines.

Every command writes to ``--out DIR``: ``metrics.json`` (flat keys, SI units in the names),
the resolved ``scenario.yaml``, PNG plots and ``replay.html``. A failed run still writes what
it measured: :class:`RunRecorder` keeps the metrics as they come and writes them (with an
``error`` key, the traceback of an unexpected failure in ``error.log`` beside it) even when the
run raises, and with ``interrupted: true`` when SIGINT or SIGTERM stopped it. Then it writes
the run's page, ``index.html`` (:func:`write_page`, :mod:`vfdrake.analysis.run_page`): a page
that fails is a warning, never a lost ``metrics.json``.
"""
from __future__ import annotations

import json
import math
import sys
import time
import traceback
from pathlib import Path

import numpy as np

from .errors import BadInputError, RunInterrupted, interrupt_behind, one_line, pending_interrupt

__all__ = ["RunRecorder", "progress", "to_jsonable", "checkpoint_active_run", "write_page"]

#: The RunRecorders of the runs in progress, innermost last.
_active_runs = []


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


def write_page(out_dir):
    """The run folder's ``index.html`` (:func:`vfdrake.analysis.run_page.write_run_page`).

    Guarded: a failure prints one warning line and returns None (the run's metrics.json, written
    before, stays as it is).

    Returns
    -------
    pathlib.Path or None
        The page, or None when it could not be written.
    """
    try:
        from .analysis.run_page import write_run_page
        return write_run_page(out_dir)
    except Exception as error:  # noqa: BLE001 - a page is never worth a run's results
        progress(f"warning: {Path(out_dir) / 'index.html'} not written ({type(error).__name__}: {one_line(error)})")
        return None


class RunRecorder:
    """Collects metrics for one run and writes ``metrics.json`` whatever happens.

    Use as a context manager::

        with RunRecorder(out_dir, command="scene") as run:
            run.metrics["sim_seconds"] = 3.0
            ...
    On an exception, metrics.json gets ``"error": "<type>: <message>"`` (one line) and the
    exception propagates; an unexpected one (not :class:`~vfdrake.errors.BadInputError`) also
    writes its traceback to ``error.log`` in the folder (``error_log`` in metrics.json). A
    SIGINT / SIGTERM (a KeyboardInterrupt, :class:`~vfdrake.errors.RunInterrupted`) gives
    ``interrupted: true`` and ``interrupted_by``; one that stopped a simulation orderly
    (:func:`~vfdrake.errors.note_interrupt`) is re-raised here once the metrics are written.
    :meth:`checkpoint` writes the metrics so far during a long run. On exit, once metrics.json
    is written, the run's page ``index.html`` is written (:func:`write_page`; ``page`` in
    metrics.json names it, ``page_error`` says why it is missing); ``self.page`` is its path.
    """

    def __init__(self, out_dir, command):
        self.out = Path(out_dir)
        self.out.mkdir(parents=True, exist_ok=True)
        self.metrics = {"command": command}
        self._start = time.perf_counter()
        self.page = None

    def path(self, name):
        return self.out / name

    def write(self):
        """metrics.json with ``wall_seconds``: the whole run so far (every command's meaning)."""
        self.metrics["wall_seconds"] = time.perf_counter() - self._start
        (self.out / "metrics.json").write_text(json.dumps(to_jsonable(self.metrics), indent=2, sort_keys=True))

    def checkpoint(self, stage):
        """Write the metrics measured so far (``in_progress``: the stage just finished), so that
        a run killed without warning still leaves them."""
        self.metrics["in_progress"] = stage
        try:
            self.metrics["wall_seconds_so_far"] = time.perf_counter() - self._start
            (self.out / "metrics.json").write_text(json.dumps(to_jsonable(self.metrics), indent=2, sort_keys=True))
        finally:
            self.metrics.pop("in_progress")
            self.metrics.pop("wall_seconds_so_far")

    def __enter__(self):
        _active_runs.append(self)
        return self

    def __exit__(self, exc_type, exc, tb):
        if self in _active_runs:
            _active_runs.remove(self)
        interrupt = interrupt_behind(exc) if exc is not None else None
        if interrupt is not None:
            self.metrics.update({"interrupted": True, "interrupted_by": getattr(interrupt, "signal_name", "SIGINT")})
        elif exc is not None:
            self.metrics["error"] = f"{exc_type.__name__}: {one_line(exc)}"
            if not isinstance(exc, BadInputError):
                log = self.out / "error.log"
                log.write_text(f"vfdrake {self.metrics.get('command', '')}\n"
                               + "".join(traceback.format_exception(exc_type, exc, tb)))
                self.metrics["error_log"] = log.name
        elif pending_interrupt() is not None:
            self.metrics.update({"interrupted": True, "interrupted_by": pending_interrupt()})
            self._write_with_page(announce=False)
            raise RunInterrupted(pending_interrupt())
        self._write_with_page(announce=exc is None)
        return False

    def _write_with_page(self, announce=True):
        """metrics.json, then index.html; metrics.json again with ``page`` or ``page_error``.
        ``announce``: a progress line names the page (not after an error or an interrupt, whose
        one line is the command's last word)."""
        self.write()
        self.page = write_page(self.out)
        if self.page is not None:
            self.metrics["page"] = self.page.name
            if announce:
                progress(f"{self.metrics.get('command', 'run')}: the run's page is {self.page}")
        else:
            self.metrics["page_error"] = "index.html could not be written (see the run's log)"
        try:
            self.write()
        except Exception:  # noqa: BLE001 - the first metrics.json stands
            pass


def checkpoint_active_run(stage):
    """:meth:`RunRecorder.checkpoint` of the innermost run in progress, if any (a long
    simulation calls it at each phase change, so that its run's metrics.json says how far it got)."""
    if _active_runs:
        _active_runs[-1].checkpoint(stage)
