"""Re-processing speed of ``groundgazer localize``: in line, read ahead, several drives at once.

    python bench/localize_bench.py DRIVE [DRIVE2] --rig R --floor F [--repeats 1]

Runs the command (a subprocess each time) on DRIVE with ``--read-ahead 0`` (read and decode in
the localizer's thread, as before), with the default read-ahead thread, and, given DRIVE2,
on both drives at once (``--jobs 2``, one process per drive).  Prints per mode the wall time,
the CPU seconds of the command and its processes, frames per second (all drives' frames over
the wall time) and the load average before each run: on a shared machine compare the modes of
one invocation, as ratios.
"""

from __future__ import annotations

import argparse
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg")


def frame_count(drive: str) -> int:
    return sum(1 for p in Path(drive).iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)


def timed(command: list[str]) -> tuple[float, float]:
    """(wall s, CPU s of the command and its children)"""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    started = time.perf_counter()
    subprocess.run(command, check=True, stdout=subprocess.DEVNULL)
    wall = time.perf_counter() - started
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return wall, cpu


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("drives", nargs="+", metavar="DRIVE")
    parser.add_argument("--rig", required=True)
    parser.add_argument("--floor", required=True)
    parser.add_argument("--repeats", type=int, default=1)
    args = parser.parse_args()
    base = [str(Path(sys.executable).parent / "groundgazer"), "localize"]  # the venv's command
    common = ["--rig", args.rig, "--floor", args.floor, "--no-progress"]
    out = Path(tempfile.mkdtemp(prefix="gg-localize-bench-"))
    first = args.drives[0]
    modes = [
        ("in line (--read-ahead 0)", [first], ["-o", str(out / "a.csv"), "--read-ahead", "0"]),
        ("read ahead (default)", [first], ["-o", str(out / "b.csv")]),
    ]
    if len(args.drives) > 1:
        modes.append(
            (
                f"{len(args.drives)} drives, --jobs {len(args.drives)}",
                args.drives,
                ["-o", str(out / "many"), "--jobs", str(len(args.drives))],
            )
        )
    print(f"{os.cpu_count()} cores; {frame_count(first)} frames per drive ({first})")
    for name, drives, extra in modes:
        frames = sum(frame_count(d) for d in drives)
        for _ in range(args.repeats):
            load = os.getloadavg()[0]
            wall, cpu = timed([*base, *drives, *common, *extra])
            print(
                f"  {name:28s} wall {wall:6.1f} s  CPU {cpu:6.1f} s  "
                f"{frames / wall:5.2f} frames/s  (load before {load:.2f})"
            )
    same = (out / "a.csv").read_bytes() == (out / "b.csv").read_bytes()
    print(f"  in-line and read-ahead CSVs identical: {same}")


if __name__ == "__main__":
    main()
