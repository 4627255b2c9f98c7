"""Errors for bad user input (no Drake import).

Everything a user hands to ``vfdrake`` -- command-line options, scenario YAML, calibration
files, corner files, image folders, pose files, model files, the output folder -- is checked
where it is read. A problem raises :class:`BadInputError` (a ``ValueError``) with a one-line
message naming the file, the field (or option, or view) and what was expected. The console
command (:func:`vfdrake.cli.main`) prints ``vfdrake <command>: error: <message>`` on stderr and
exits with code 2, the code argparse uses for bad options; the command's
:class:`vfdrake.runio.RunRecorder` has already written ``metrics.json`` with the ``error`` and
whatever was measured before.
"""
from __future__ import annotations

import math
import os
import tempfile
from pathlib import Path

__all__ = ["BadInputError", "one_line", "check_output_dir", "check_positive", "check_count",
           "millimetre_hint", "RunInterrupted", "note_interrupt", "pending_interrupt", "clear_pending_interrupt",
           "raise_if_interrupted", "interrupt_behind", "MAX_SIM_SECONDS", "check_sim_seconds"]


class BadInputError(ValueError):
    """A user-supplied file, field, option or image is invalid; the message names it."""


class RunInterrupted(KeyboardInterrupt):
    """The run was stopped by SIGINT (Ctrl-C) or SIGTERM.

    The console command (:func:`vfdrake.cli.main`) turns both signals into this exception; a
    simulation it stops ends orderly (:func:`note_interrupt`), the run writes its metrics (with
    ``interrupted: true``) and plots of what ran, and the command exits with ``exit_code``
    (130 for SIGINT, 143 for SIGTERM: 128 + the signal number, the shell's convention).

    Parameters
    ----------
    signal_name : {"SIGINT", "SIGTERM"}
    """

    EXIT_CODES = {"SIGINT": 130, "SIGTERM": 143}

    def __init__(self, signal_name: str = "SIGINT"):
        super().__init__(signal_name)
        self.signal_name = signal_name if signal_name in self.EXIT_CODES else "SIGINT"

    @property
    def exit_code(self) -> int:
        return self.EXIT_CODES[self.signal_name]


#: The signal that stopped a simulation orderly, until the command has written its outputs
#: (signals are process-wide, so is this note).
_pending_interrupt = []


def note_interrupt(error: BaseException) -> str:
    """Record that ``error`` (a KeyboardInterrupt) stopped a simulation, which then ended
    orderly so that its logs can still be evaluated; the run's :class:`vfdrake.runio.RunRecorder`
    re-raises it once its outputs are written. Returns the signal's name."""
    name = getattr(error, "signal_name", "SIGINT")
    if not _pending_interrupt:
        _pending_interrupt.append(name)
    return name


def pending_interrupt():
    """The signal name of an interrupt noted by :func:`note_interrupt`, or None."""
    return _pending_interrupt[0] if _pending_interrupt else None


def clear_pending_interrupt():
    """Forget a noted interrupt (the command has reported it)."""
    _pending_interrupt.clear()


def interrupt_behind(error: BaseException):
    """The KeyboardInterrupt (SIGINT / SIGTERM) that caused ``error``, or None: a signal that
    arrives while an extension module initializes surfaces as ``ImportError: initialization
    failed`` with the interrupt as its context."""
    seen = set()
    while error is not None and id(error) not in seen:
        if isinstance(error, KeyboardInterrupt):
            return error
        seen.add(id(error))
        error = error.__cause__ or error.__context__
    return None


def raise_if_interrupted():
    """Raise :class:`RunInterrupted` when an interrupt is pending: a run stopped by a signal
    starts no further simulation."""
    name = pending_interrupt()
    if name is not None:
        raise RunInterrupted(name)


def one_line(text):
    """``text`` folded to one line (multi-line library messages joined with ``; ``)."""
    return "; ".join(part.strip() for part in str(text).splitlines() if part.strip())


def millimetre_hint(value_m, plausible_max_m):
    """`` (did you give millimetres? ...)`` when ``value_m / 1000`` would be plausible, else ``""``.

    Parameters
    ----------
    value_m : float
        The value as given, supposed to be metres.
    plausible_max_m : float
        Largest plausible magnitude of the field, m.
    """
    value_m = float(value_m)
    if math.isfinite(value_m) and abs(value_m) > plausible_max_m and abs(value_m) / 1000.0 <= plausible_max_m:
        return f" (did you give millimetres? {value_m:g} mm is {value_m / 1000.0:g} m)"
    return ""


def check_output_dir(path, option="--out"):
    """Create the output folder ``path`` if needed and make sure a file can be written in it.

    The write test creates a new file of a random name (``tempfile.mkstemp``: ``O_CREAT |
    O_EXCL``, so it never opens an existing file or follows a symbolic link planted there) and
    removes it.

    Raises
    ------
    BadInputError
        ``path`` is an existing file, or the folder cannot be created or written to.
    """
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise BadInputError(f"{option} {path}: exists and is not a folder")
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        raise BadInputError(f"{option} {path}: cannot create the output folder ({error.strerror or error})") from None
    try:
        descriptor, probe = tempfile.mkstemp(prefix=".vfdrake_write_test_", dir=path)
        os.close(descriptor)
        os.unlink(probe)
    except OSError as error:
        raise BadInputError(f"{option} {path}: the output folder is not writable ({error.strerror or error})") from None
    return path


def check_positive(value, option, unit="", minimum=0.0, inclusive=False):
    """Raise BadInputError unless ``value`` is a finite number above ``minimum`` (or equal if inclusive)."""
    ok = value is not None and math.isfinite(float(value)) and (
        float(value) >= minimum if inclusive else float(value) > minimum)
    if not ok:
        relation = ">=" if inclusive else ">"
        raise BadInputError(f"{option}: must be a finite number {relation} {minimum:g}{(' ' + unit) if unit else ''}, "
                            f"got {value}")
    return float(value)


def check_count(value, option, minimum):
    """Raise BadInputError unless the integer ``value`` is at least ``minimum``."""
    if value is None or int(value) < minimum:
        raise BadInputError(f"{option}: must be at least {minimum}, got {value}")
    return int(value)


#: Longest simulated time a command accepts, s (the whole task takes about 50 s; a sweep's trial 120 s).
MAX_SIM_SECONDS = 3600.0


def check_sim_seconds(value, option="--sim-seconds"):
    """A simulated duration, s: finite, positive and at most :data:`MAX_SIM_SECONDS`."""
    value = check_positive(value, option, "s")
    if value > MAX_SIM_SECONDS:
        raise BadInputError(f"{option}: {value:g} s is more than the {MAX_SIM_SECONDS:g} s a run may simulate")
    return value
