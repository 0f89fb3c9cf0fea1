"""``groundgazer localize SOURCE --rig R --floor F -o POSES.csv [--fps HZ] [--format csv|tum]``."""

from __future__ import annotations

import argparse
import logging
from pathlib import Path

from groundgazer.errors import SourceError
from groundgazer.floor import load_floor
from groundgazer.poses import PoseStatus, write_poses_csv, write_poses_tum
from groundgazer.rig import load_rig
from groundgazer.sources import FrameSource, ImageFolderSource, VideoFileSource

log = logging.getLogger(__name__)

EPILOG = """\
SOURCE is a folder of images (sorted by file name; t = frame / fps, fps 8.33 unless
--fps) or a video file (its own fps unless --fps).  Every frame gets a row; the
status column says measured (square identity from a marker in the frame),
tracked, predicted (constant velocity), lost or unreadable.  Poses before the
first marker are revised into the world once a marker is seen.
"""


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "localize",
        help="localize recorded frames (image folder or video) into a pose file",
        description="Estimate the crosshair pose (x, y, theta) of every frame of a recording.",
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("source", metavar="SOURCE", help="image folder or video file")
    parser.add_argument("--rig", required=True, help="rig.yaml (camera + top-down calibration)")
    parser.add_argument("--floor", required=True, help="floor.yaml (squares and markers)")
    parser.add_argument("-o", "--output", required=True, metavar="POSES", help="output pose file")
    parser.add_argument(
        "--fps", type=float, help="frame rate for timestamps (folders: 8.33; videos: the file's)"
    )
    parser.add_argument(
        "--format", choices=("csv", "tum"), default="csv", help="csv (default) or tum"
    )
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.set_defaults(func=run)


def open_recording(spec: str, *, fps: float | None) -> FrameSource:
    """An image folder or a video file; SourceError with a one-line reason otherwise."""
    path = Path(spec).expanduser()
    if fps is not None and not fps > 0:
        raise SourceError(f"--fps: expected a positive number, got {fps}")
    if path.is_dir():
        return ImageFolderSource(path, fps=fps)
    if path.is_file():
        return VideoFileSource(path, fps=fps)
    raise SourceError(f"{spec}: no such folder or video file")


def run(args: argparse.Namespace) -> int:
    from groundgazer.localize import Localizer

    rig = load_rig(args.rig)
    floor = load_floor(args.floor)
    localizer = Localizer(rig, floor)  # RigError without a top-down calibration
    with open_recording(args.source, fps=args.fps) as source:
        try:
            total = len(source)
        except TypeError:
            total = None
        frames = source.frames()
        if not args.no_progress:
            from tqdm import tqdm

            frames = tqdm(frames, total=total, desc="localize", unit="frame")
        for frame in frames:
            if frame.image is None and frame.error:
                log.warning("frame %d: %s", frame.index, frame.error)
            localizer.process(
                frame.decoded(localizer.wanted_region()), t=frame.t, frame=frame.index
            )
    poses = localizer.revised_poses()
    if args.format == "tum":
        write_poses_tum(args.output, poses)
    else:
        write_poses_csv(args.output, poses)
    counts: dict[str, int] = {}
    for pose in poses:
        counts[str(pose.status)] = counts.get(str(pose.status), 0) + 1
    summary = ", ".join(f"{counts[s]} {s}" for s in map(str, PoseStatus) if s in counts)
    print(f"wrote {args.output}: {len(poses)} frames ({summary})")
    return 0
