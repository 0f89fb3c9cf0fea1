"""``groundgazer calibrate topdown|intrinsics``: a parent command whose subcommands live in their own modules."""

from __future__ import annotations

import argparse
import importlib

SUBCOMMAND_MODULES = ("calibrate_intrinsics", "calibrate_topdown")


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("calibrate", help="calibrate the camera (intrinsics) and its view of the floor (topdown)")
    children = parser.add_subparsers(dest="calibrate_command", metavar="WHAT")
    for name in SUBCOMMAND_MODULES:
        try:
            module = importlib.import_module(f"groundgazer.cli.{name}")
        except ModuleNotFoundError as exc:
            if exc.name == f"groundgazer.cli.{name}":
                continue
            raise
        module.register(children)
    parser.set_defaults(func=lambda args: (parser.print_help(), 2)[1])
