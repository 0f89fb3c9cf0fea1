"""``groundgazer demo [--port P] [--data-dir D]``: the server plus a looping simulated drive.

No camera needed: a ``sim`` run starts with the server and loops.  The drive's
frames are rendered once into ``DATA_DIR/sim-cache`` (about 0.5-2 s per 1920x1200
frame, so the first lap runs at render speed) and then replayed at the simulator's
8.33 frames/s; a later demo on the same data dir starts at full speed at once.
Opens nothing: it prints the URL of the dashboard.
"""

from __future__ import annotations

import argparse

from groundgazer.cli.serve import add_server_arguments, serve, settings_from_args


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
        f"  frames are rendered once into {settings.sim_cache_dir} (first lap at render speed)",
    ]
    if settings.viser_enabled:
        lines.append(f"  3D view: http://{settings.host}:{settings.viser_port}/")
    lines.append("  Ctrl+C stops it")
    return serve(settings, banner="\n".join(lines))
