"""The ``vfdrake`` console command.

Each sub-command lives in :mod:`vfdrake.commands` as a module with a
``register(subparsers)`` function that adds its parser and sets ``func`` (a callable
taking the parsed arguments and returning an exit code).
"""
from __future__ import annotations

import argparse
import importlib
import json
import os
import re
import signal
import sys
import tempfile
import threading
import time
import traceback
from pathlib import Path

# Sub-command modules in the order ``vfdrake --help`` lists them.
COMMAND_MODULES = [
    "scene",
    "calibrate",
    "grasp",
    "grasp_eval",
    "draw",
    "demo",
    "bench",
    "force_loop",
    "stereo_error",
    "sweep",
    "report",
]


def build_parser():
    parser = argparse.ArgumentParser(
        prog="vfdrake",
        description="Vision guided force control in Drake: calibrate a stereo rig, grasp a pen by "
                    "visual servoing, draw on an unknown whiteboard under force control.",
        epilog="examples:\n  vfdrake demo --out out/demo\n  vfdrake COMMAND --help\n"
               "Each run writes OUT/index.html: its figures, metrics beside the thesis's numbers, replays.",
        formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMAND_MODULES:
        try:
            module = importlib.import_module(f"vfdrake.commands.{name}")
        except ModuleNotFoundError as error:
            if error.name == f"vfdrake.commands.{name}":
                continue  # not yet available in this checkout
            raise
        before = set(sub.choices)
        module.register(sub)
        for command_name in sorted(set(sub.choices) - before):
            _finish_help(sub.choices[command_name], command_name, getattr(module, "EXAMPLES", None))
    return parser


def plain_help_text(text):
    """A docstring's reST as plain help text: ``code`` and :role:`name` lose their markup."""
    text = re.sub(r":[a-z]+:`~?([^`]+)`", r"\1", text or "")
    return text.replace("``", "").replace("`", "")


def _finish_help(parser, name, examples):
    """A command's parser (and its sub-commands') with plain descriptions kept as written
    (RawDescriptionHelpFormatter) and its examples as the epilog; ``examples`` is a list of
    command lines or {"bench vision": [...], ...} by parser name."""
    parser.formatter_class = argparse.RawDescriptionHelpFormatter
    parser.description = plain_help_text(parser.description)
    lines = examples.get(name, []) if isinstance(examples, dict) else (examples or [])
    if lines:
        parser.epilog = "examples:\n" + "\n".join(f"  {line}" for line in lines)
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for sub_name, sub_parser in action.choices.items():
                _finish_help(sub_parser, f"{name} {sub_name}", examples)


#: Exit code for bad input (the code argparse uses for bad options); a run that fails is 1.
EXIT_BAD_INPUT = 2


#: Exit code of a run that failed unexpectedly (an error that is not bad input).
EXIT_FAILED = 1


def _raise_interrupt(signum, frame):
    from .errors import RunInterrupted
    raise RunInterrupted(signal.Signals(signum).name)


def _install_interrupt_handlers():
    """SIGINT and SIGTERM raise :class:`vfdrake.errors.RunInterrupted` (the main thread only,
    where Python delivers signals); returns the previous handlers."""
    if threading.current_thread() is not threading.main_thread():
        return {}
    previous = {}
    for signum in (signal.SIGINT, signal.SIGTERM):
        previous[signum] = signal.signal(signum, _raise_interrupt)
    return previous


def _error_log_path(args, command):
    """Where an unexpected failure's traceback goes: ``error.log`` in ``--out`` (written by the
    run's RunRecorder), else a file in the temporary folder (written here)."""
    out = getattr(args, "out", None)
    if out is not None and (Path(out) / "error.log").is_file():
        return Path(out) / "error.log"
    log = Path(tempfile.gettempdir()) / f"vfdrake-{command.replace(' ', '-')}-{os.getpid()}.log"
    log.write_text(f"vfdrake {command}\n" + traceback.format_exc())
    return log


def _record_early_error(args, command, started, error):
    """metrics.json for a failure before the command's RunRecorder wrote one (an option check):
    every failed run leaves one in ``--out``."""
    out = getattr(args, "out", None)
    if out is None:
        return
    metrics = Path(out) / "metrics.json"
    try:
        if metrics.is_file() and metrics.stat().st_mtime >= started:
            return
        metrics.parent.mkdir(parents=True, exist_ok=True)
        metrics.write_text(json.dumps({"command": command, "error": error}, indent=2, sort_keys=True))
    except OSError:
        pass  # the folder itself is the problem (check_output_dir said so)


def main(argv=None):
    """Run one sub-command; returns its exit code.

    One error path for every command:

    - bad input (:class:`vfdrake.errors.BadInputError`: a scenario, calibration, corner, pose or
      image file, a model file, an option or the output folder) prints one line
      ``vfdrake <command>: error: <message>`` on stderr and returns 2 (the code argparse uses for
      bad options); the command's ``metrics.json`` has recorded the error and what was measured
      before it;
    - SIGINT (Ctrl-C) and SIGTERM stop the run orderly (:class:`vfdrake.errors.RunInterrupted`):
      metrics.json with what was measured and ``interrupted: true``, the plots of what ran, one
      line, exit code 130 / 143;
    - any other exception prints one line with the path of a log file holding its traceback
      (``error.log`` in ``--out``) and returns 1.
    """
    from .errors import BadInputError, check_output_dir, clear_pending_interrupt, interrupt_behind, one_line

    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 0
    command = " ".join(str(v) for v in (args.command, getattr(args, "bench", None)) if v)
    out = getattr(args, "out", None)
    started = time.time() - 1.0  # file times are coarse on some file systems
    previous = _install_interrupt_handlers()
    try:
        if out is not None:
            check_output_dir(out)
        return int(args.func(args) or 0)
    except BadInputError as error:
        print(f"vfdrake {command}: error: {one_line(error)}", file=sys.stderr, flush=True)
        _record_early_error(args, command, started, f"{type(error).__name__}: {one_line(error)}")
        return EXIT_BAD_INPUT
    except Exception as error:  # noqa: BLE001 - the one line for an unexpected failure
        interrupt = interrupt_behind(error)
        if interrupt is None:
            log = _error_log_path(args, command)
            _record_early_error(args, command, started, f"{type(error).__name__}: {one_line(error)}")
            print(f"vfdrake {command}: error: unexpected {type(error).__name__}: {one_line(error)} "
                  f"(traceback in {log})", file=sys.stderr, flush=True)
            return EXIT_FAILED
        return _report_interrupt(command, out, interrupt)
    except KeyboardInterrupt as interrupt:
        return _report_interrupt(command, out, interrupt)
    finally:
        clear_pending_interrupt()
        for signum, handler in previous.items():
            signal.signal(signum, handler)


def _report_interrupt(command, out, interrupt):
    """One line for a run stopped by SIGINT / SIGTERM; its exit code (130 / 143)."""
    from .errors import RunInterrupted
    name = getattr(interrupt, "signal_name", "SIGINT")
    kept = Path(out) / "metrics.json" if out is not None else None
    where = f"; what was measured is in {kept}" if kept is not None and kept.is_file() else ""
    print(f"vfdrake {command}: interrupted by {name}{where}", file=sys.stderr, flush=True)
    return RunInterrupted(name).exit_code


if __name__ == "__main__":
    sys.exit(main())
