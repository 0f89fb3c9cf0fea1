"""The ``groundgazer`` command line: a thin layer over the library.

Each command lives in its own module with ``register(subparsers)``, which adds
its parser and sets ``func`` (a callable taking the parsed args and returning
an exit code).  Library errors become one line on stderr and exit code 2.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import sys
from collections.abc import Sequence

from groundgazer import __version__
from groundgazer.errors import GroundGazerError
from groundgazer.tuning import tune_process

# Order is the order of ``groundgazer --help``.
COMMAND_MODULES = (
    "demo",
    "serve",
    "simulate",
    "localize",
    "score",
    "export",
    "calibrate",
    "floor",
    "check",
    "bench",
)


def register_commands(subparsers: argparse._SubParsersAction, module_names: Sequence[str]) -> None:
    """Let each ``groundgazer.cli.<name>`` module add its parser."""
    for name in module_names:
        importlib.import_module(f"groundgazer.cli.{name}").register(subparsers)


def build_parser(commands: Sequence[str] = COMMAND_MODULES) -> argparse.ArgumentParser:
    """The parser of ``commands`` (each module's imports come with it: see ``main``)."""
    parser = argparse.ArgumentParser(
        prog="groundgazer",
        description="Millimetre planar localization from a ground-facing camera, a chessboard floor and a laser crosshair.",
    )
    parser.add_argument("--version", action="version", version=f"groundgazer {__version__}")
    parser.add_argument("-v", "--verbose", action="store_true", help="log debug messages")
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND")
    register_commands(subparsers, commands)
    return parser


def command_named(argv: Sequence[str]) -> str | None:
    """The command ``argv`` runs, when its first word names one (``groundgazer demo ...``)."""
    return argv[0] if argv and argv[0] in COMMAND_MODULES else None


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    tune_process()
    # Only the command that runs is registered: the others' imports (matplotlib for the
    # floor's sheets, the overlays of check) cost seconds a demo's first frames should have.
    command = command_named(argv)
    parser = build_parser((command,) if command else COMMAND_MODULES)
    args = parser.parse_args(argv)
    logging.basicConfig(
        level=logging.DEBUG if args.verbose else logging.INFO,
        format="%(levelname)s %(name)s: %(message)s",
    )
    # Alembic says "Context impl ..." at every server start; server.db logs what changed itself.
    logging.getLogger("alembic").setLevel(logging.WARNING)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except GroundGazerError as exc:
        print(f"groundgazer {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"groundgazer {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
