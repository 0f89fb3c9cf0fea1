"""``groundgazer simulate -o DIR [--frames N] [--preset NAME] [--seed K] [--floor F]``: a simulated drive on disk."""

from __future__ import annotations

import argparse
import dataclasses

from groundgazer.floor import load_floor
from groundgazer.sim import PRESET_NAMES, preset, write_dataset
from groundgazer.sim.presets import SimConfigError


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "simulate",
        help="render a simulated drive with exact ground truth",
        description="Render frames of a seeded drive over the chessboard floor and write DIR/frames/*.png, "
        "DIR/ground_truth.csv, DIR/rig.yaml (the true calibration) and DIR/floor.yaml.",
    )
    parser.add_argument("-o", "--output", required=True, metavar="DIR", help="output directory")
    parser.add_argument(
        "--frames", type=int, default=200, metavar="N", help="number of frames (default 200)"
    )
    parser.add_argument(
        "--preset",
        default="paper",
        metavar="NAME",
        help=f"realism preset: {' | '.join(PRESET_NAMES)} (default paper)",
    )
    parser.add_argument(
        "--seed", type=int, default=0, metavar="K", help="drive and noise seed (default 0)"
    )
    parser.add_argument(
        "--floor", metavar="F", help="floor.yaml to drive on (default: the built-in floor)"
    )
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    if args.frames <= 0:
        raise SimConfigError(f"--frames: expected a positive number, got {args.frames}")
    cfg = preset(args.preset)
    if args.floor:
        cfg = dataclasses.replace(cfg, floor=load_floor(args.floor))
    out = write_dataset(args.output, cfg, frames=args.frames, seed=args.seed, progress=True)
    print(f"wrote {args.frames} frames ({cfg.name}, seed {args.seed}) to {out}")
    return 0
