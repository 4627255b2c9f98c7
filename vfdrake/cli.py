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


def main(argv=None):
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 0
    return int(args.func(args) or 0)


if __name__ == "__main__":
    sys.exit(main())
