"""The ``vfdrake`` console command.

Each sub-command lives in :mod:`vfdrake.commands` as a module with a
``register(subparsers)`` function that adds its parser and sets ``func`` (a callable
taking the parsed arguments and returning an exit code).
"""
from __future__ import annotations

import argparse
import importlib
import sys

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
                    "visual servoing, draw on an unknown whiteboard under force control.")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMAND_MODULES:
        try:
            module = importlib.import_module(f"vfdrake.commands.{name}")
        except ModuleNotFoundError as error:
            if error.name == f"vfdrake.commands.{name}":
                continue  # not yet available in this checkout
            raise
        module.register(sub)
    return parser


#: Exit code for bad input (the code argparse uses for bad options); a run that fails is 1.
EXIT_BAD_INPUT = 2


def main(argv=None):
    """Run one sub-command; returns its exit code.

    Bad input (:class:`vfdrake.errors.BadInputError`: a scenario, calibration, corner, pose or
    image file, a model file, an option or the output folder) prints one line
    ``vfdrake <command>: error: <message>`` on stderr and returns 2 instead of a traceback; the
    command's ``metrics.json`` has recorded the error and what was measured before it.
    """
    from .errors import BadInputError, check_output_dir, one_line

    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 0
    command = " ".join(str(v) for v in (args.command, getattr(args, "bench", None)) if v)
    try:
        if getattr(args, "out", None) is not None:
            check_output_dir(args.out)
        return int(args.func(args) or 0)
    except BadInputError as error:
        print(f"vfdrake {command}: error: {one_line(error)}", file=sys.stderr, flush=True)
        return EXIT_BAD_INPUT


if __name__ == "__main__":
    sys.exit(main())
