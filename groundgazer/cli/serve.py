"""``groundgazer serve [--source S] [--rig R --floor F] [--host H] [--port P] [--data-dir D]``.

Runs the web server (``server.app.create_app``) with uvicorn.  With ``--source`` a run
starts with the server (``sim`` needs no rig or floor: the simulator's true ones are
used and saved in the run's folder).  Settings not given here come from ``GG_*``
environment variables (``docs/server.md``).  Binds 127.0.0.1 unless ``--host`` says
otherwise.  The server modules are imported only when the command runs, so the
library keeps working without the web stack.
"""

from __future__ import annotations

import argparse
import logging
from pathlib import Path
from typing import Any

from groundgazer.errors import GroundGazerError

log = logging.getLogger(__name__)


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "serve",
        help="run the web server: live poses, pose history, frames, dashboard",
        description="Run the GroundGazer server. With --source, a run starts at once "
        "(S: sim | sim:PRESET | camera:N | push | a video file | an image folder).",
    )
    parser.add_argument(
        "--source",
        metavar="S",
        help="start a run on this source (sim, camera:N, push, video, folder)",
    )
    parser.add_argument("--rig", metavar="R", help="rig.yaml for the run (not needed for sim)")
    parser.add_argument("--floor", metavar="F", help="floor.yaml for the run (not needed for sim)")
    add_server_arguments(parser)
    parser.set_defaults(func=run)


def add_server_arguments(
    parser: argparse.ArgumentParser, *, default_port: int | None = None
) -> None:
    """--host, --port, --data-dir, --viser-port, --no-viser (shared with ``demo``)."""
    parser.add_argument("--host", help="address to bind (default 127.0.0.1, or GG_HOST)")
    parser.add_argument(
        "--port", type=int, default=default_port, help="HTTP port (default 8000, or GG_PORT)"
    )
    parser.add_argument(
        "--data-dir",
        metavar="D",
        help="data directory: database, runs (default ./groundgazer-data)",
    )
    parser.add_argument("--viser-port", type=int, help="port of the viser 3D view (default 8081)")
    parser.add_argument("--no-viser", action="store_true", help="do not start the viser 3D view")
    parser.add_argument(
        "--insecure",
        action="store_true",
        help="allow --host beyond 127.0.0.1 without GG_API_TOKEN (anyone reaching it may write)",
    )


def make_settings(**overrides: Any):
    """``Settings`` from the environment with ``overrides``; a refused value is a one-line
    GroundGazerError naming the setting."""
    from pydantic import ValidationError

    from server.settings import Settings

    try:
        return Settings(**overrides)
    except ValidationError as exc:
        first = exc.errors()[0]
        where = ".".join(str(p) for p in first["loc"])
        raise GroundGazerError(f"setting {where}: {first['msg']}") from None


def settings_from_args(args: argparse.Namespace, **extra: Any):
    """``Settings`` from the environment, overridden by the given command-line options."""
    overrides: dict[str, Any] = dict(extra)
    if args.host:
        overrides["host"] = args.host
    if args.port is not None:
        overrides["port"] = args.port
    if args.data_dir:
        overrides["data_dir"] = Path(args.data_dir)
    if args.viser_port is not None:
        overrides["viser_port"] = args.viser_port
    if args.no_viser:
        overrides["viser_enabled"] = False
    if args.insecure:
        overrides["insecure"] = True
    return make_settings(**overrides)


def check_start_inputs(settings) -> None:
    """Fail before the server starts when ``--source`` / ``--rig`` / ``--floor`` cannot work."""
    from groundgazer.floor import load_floor
    from groundgazer.rig import load_rig
    from server.runner import is_path_spec
    from server.security import checked_path

    source = settings.start_source
    if source is None:
        return
    if is_path_spec(source):
        checked_path(source, kind="any", what="--source", settings=settings)
    needs_calibration = not (source == "sim" or source.startswith("sim:"))
    for what, path, load in (
        ("--rig", settings.default_rig, load_rig),
        ("--floor", settings.default_floor, load_floor),
    ):
        if path is None:
            if needs_calibration:
                raise GroundGazerError(
                    f"{what}: needed with --source {source} (only sim brings its own)"
                )
            continue
        load(checked_path(str(path), kind="file", what=what, settings=settings))


def serve(settings, *, banner: str | None = None) -> int:
    """Run uvicorn on ``create_app(settings)`` until interrupted; refuses (GroundGazerError) to
    listen beyond loopback without a token unless ``settings.insecure``."""
    import uvicorn

    from server.app import create_app
    from server.security import exposure_error

    refused = exposure_error(settings)
    if refused is not None:
        raise GroundGazerError(refused)
    if settings.insecure and settings.api_token is None:
        log.warning(
            "serving %s without an API token (--insecure): anyone who reaches it may write",
            settings.host,
        )

    app = create_app(settings)
    if banner:
        print(banner, flush=True)
    uvicorn.run(app, host=settings.host, port=settings.port, log_level="info", lifespan="on")
    return 0


def run(args: argparse.Namespace) -> int:
    extra: dict[str, Any] = {}
    if args.source:
        extra["start_source"] = args.source
    if args.rig:
        extra["default_rig"] = Path(args.rig)
    if args.floor:
        extra["default_floor"] = Path(args.floor)
    settings = settings_from_args(args, **extra)
    check_start_inputs(settings)
    url = f"http://{settings.host}:{settings.port}/"
    return serve(
        settings, banner=f"GroundGazer server on {url} (API docs: {url}docs); Ctrl+C stops it"
    )
