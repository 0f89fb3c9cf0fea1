"""``groundgazer calibrate topdown|intrinsics``: a parent command whose subcommands live in their own modules."""

from __future__ import annotations

import argparse

from groundgazer.cli import register_commands

SUBCOMMAND_MODULES = ("calibrate_intrinsics", "calibrate_topdown")


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "calibrate", help="calibrate the camera (intrinsics) and its view of the floor (topdown)"
    )
    children = parser.add_subparsers(dest="calibrate_command", metavar="WHAT")
    register_commands(children, SUBCOMMAND_MODULES)
    parser.set_defaults(func=lambda args: (parser.print_help(), 2)[1])
