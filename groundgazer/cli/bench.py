"""``groundgazer bench``: accuracy and speed on the simulator's presets, beside the paper's Table I."""

from __future__ import annotations

import argparse
import datetime
import json
from pathlib import Path


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "bench",
        help="accuracy and speed benchmark on simulated drives, paper table side by side",
        description="Render fixed-seed drives of the simulator presets (cached), localize every frame on one core, "
        "print each error table beside the paper's Table I, frames/s and the time per stage.",
    )
    from groundgazer.sim.presets import PRESET_NAMES

    parser.add_argument(
        "--presets",
        default="paper,hard",
        help=f"comma-separated presets of {', '.join(PRESET_NAMES)} (default: paper,hard)",
    )
    parser.add_argument("--frames", type=int, default=200, help="frames per preset (default 200)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--cache",
        type=Path,
        help="where rendered drives are kept (default ~/.cache/groundgazer/bench)",
    )
    parser.add_argument(
        "--json", type=Path, metavar="OUT.json", help="also write the results as JSON"
    )
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from groundgazer.bench import machine_description, run_benchmark
    from groundgazer.errors import GroundGazerError

    if args.frames < 2:
        raise GroundGazerError(f"--frames: expected at least 2, got {args.frames}")
    from groundgazer.sim.presets import PRESET_NAMES

    presets = [name.strip() for name in args.presets.split(",") if name.strip()]
    unknown = [name for name in presets if name not in PRESET_NAMES]
    if unknown or not presets:
        raise GroundGazerError(
            f"--presets: unknown {', '.join(unknown) or '(none given)'}; expected some of {', '.join(PRESET_NAMES)}"
        )
    results = run_benchmark(presets, frames=args.frames, seed=args.seed, cache_dir=args.cache)
    print(f"machine: {machine_description()}; {datetime.date.today().isoformat()}")
    for result in results:
        print()
        print(result.format())
    if args.json:
        args.json.write_text(json.dumps([r.to_json() for r in results], indent=2))
    return 0
