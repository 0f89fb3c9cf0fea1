"""``groundgazer demo [--port P] [--data-dir D]``: the server plus a looping simulated drive.

No camera needed: a ``sim`` run starts with the server and loops.  The drive's
frames are rendered once into ``DATA_DIR/sim-cache`` by a worker process, which starts
before the server does: first every frame as a half-resolution draft (~0.1 s of CPU
each, enlarged when played: the first lap plays at the simulator's 8.33 frames/s on a
free core), then the full frames (~0.4 s each) at a lower priority, which replace the
drafts as they land; a later demo on the same data dir plays full frames at once.
Opens nothing: it prints the URL of the dashboard.
"""

from __future__ import annotations

import argparse
from typing import TYPE_CHECKING

from groundgazer.cli.serve import add_server_arguments, serve, settings_from_args

if TYPE_CHECKING:
    from groundgazer.sources import FrameSource


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "demo",
        help="the server with a simulated drive: the main job on a fresh machine, no camera needed",
        description="Start the server and a looping simulated drive; prints the dashboard's URL.",
    )
    add_server_arguments(parser)
    from groundgazer.sim.presets import PRESET_NAMES

    parser.add_argument(
        "--preset",
        default=None,
        help=f"simulator preset ({', '.join(PRESET_NAMES)}; default paper)",
    )
    parser.add_argument(
        "--frames", type=int, default=None, help="frames in the drive before it loops (default 240)"
    )
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    extra = {"start_source": "sim", "start_name": "demo drive", "sim_loop": True}
    if args.preset:
        extra["sim_preset"] = args.preset
    if args.frames is not None:
        extra["sim_frames"] = args.frames
    settings = settings_from_args(args, **extra)
    url = f"http://{settings.host}:{settings.port}/"
    lines = [
        f"GroundGazer demo: open {url}",
        f"  simulated drive: preset {settings.sim_preset}, {settings.sim_frames} frames, looping",
        f"  frames are rendered once into {settings.sim_cache_dir}, by another process;",
        "  the first lap plays half-resolution drafts while the full frames render behind them"
        if settings.sim_cache and settings.sim_drafts
        else "  the first lap plays at render speed",
    ]
    if settings.viser_enabled:
        lines.append(f"  3D view: http://{settings.host}:{settings.viser_port}/")
    lines.append("  Ctrl+C stops it")
    ahead = render_ahead(settings)
    try:
        return serve(settings, banner="\n".join(lines))
    finally:
        if ahead is not None:
            ahead.close()


def render_ahead(settings) -> FrameSource | None:
    """Open the demo drive's frame cache now, so its frames render while the server starts
    (seconds on a loaded machine; the server's modules are not imported yet); the run opens
    the same cache (``SimFrameCache.shared``)."""
    if not settings.sim_cache:
        return None
    from groundgazer.sources import open_source

    return open_source("sim", **settings.sim_source_options())
