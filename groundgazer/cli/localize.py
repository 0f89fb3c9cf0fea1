"""``groundgazer localize SOURCE... --rig R --floor F -o POSES [--fps HZ] [--format csv|tum] [--jobs N]``.

One source: ``-o`` is the pose file, as it always was.  Several: ``-o`` is a folder and every
source gets ``OUT/<its name>.csv`` (``.tum``), the drives localized in parallel, one process
each (``--jobs``, default: the machine's cores).  Either way a source is read and decoded in a
thread ahead of the localizer (``groundgazer.readahead``): another core, the same poses.
"""

from __future__ import annotations

import argparse
import logging
import multiprocessing
import os
from concurrent.futures import Future, ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path

from groundgazer.errors import GroundGazerError, SourceError
from groundgazer.floor import FloorMap, load_floor
from groundgazer.poses import Pose, PoseStatus, write_poses_csv, write_poses_tum
from groundgazer.readahead import read_ahead
from groundgazer.rig import Rig, load_rig
from groundgazer.sources import FrameSource, ImageFolderSource, VideoFileSource
from groundgazer.tuning import tune_process

log = logging.getLogger(__name__)

READ_AHEAD_FRAMES = 4  # decoded frames waiting for the localizer: ~28 MB at 1920x1200

EPILOG = """\
SOURCE is a folder of images (sorted by file name; t = frame / fps, fps 8.33 unless
--fps) or a video file (its own fps unless --fps).  Every frame gets a row; the
status column says measured (square identity from a marker in the frame),
tracked, predicted (constant velocity), lost or unreadable.  Poses before the
first marker are revised into the world once a marker is seen.

Several sources: -o is a folder (made if missing); each source's poses go to
OUT/NAME.csv (NAME: the folder's name or the video's name without its suffix), and
up to --jobs drives are localized at once, one process each.  Frames are read and
decoded in a thread ahead of the localizer (--read-ahead 0: in the same thread).
"""


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "localize",
        help="localize recorded frames (image folders or videos) into pose files",
        description="Estimate the crosshair pose (x, y, theta) of every frame of a recording.",
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument(
        "source", metavar="SOURCE", nargs="+", help="image folder or video file (or several)"
    )
    parser.add_argument("--rig", required=True, help="rig.yaml (camera + top-down calibration)")
    parser.add_argument("--floor", required=True, help="floor.yaml (squares and markers)")
    parser.add_argument(
        "-o",
        "--output",
        required=True,
        metavar="POSES",
        help="output pose file; with several sources a folder (one file per source)",
    )
    parser.add_argument(
        "--fps", type=float, help="frame rate for timestamps (folders: 8.33; videos: the file's)"
    )
    parser.add_argument(
        "--format", choices=("csv", "tum"), default="csv", help="csv (default) or tum"
    )
    parser.add_argument(
        "--jobs",
        type=int,
        metavar="N",
        help="drives localized at once with several sources (default: the machine's cores)",
    )
    parser.add_argument(
        "--read-ahead",
        type=int,
        default=READ_AHEAD_FRAMES,
        metavar="N",
        help=f"frames decoded ahead in a reader thread (default {READ_AHEAD_FRAMES}; 0: none)",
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


def localize_recording(
    spec: str,
    rig: Rig,
    floor: FloorMap,
    *,
    fps: float | None = None,
    read_ahead_frames: int = READ_AHEAD_FRAMES,
    progress: bool = False,
) -> list[Pose]:
    """The revised poses of every frame of ``spec`` (folder or video), one per frame.
    ``read_ahead_frames`` > 0: read and decoded in a thread that far ahead (same poses)."""
    from groundgazer.localize import Localizer

    localizer = Localizer(rig, floor)  # RigError without a top-down calibration
    with open_recording(spec, fps=fps) as source:
        try:
            total = len(source)
        except TypeError:
            total = None
        frames = source.frames()
        if read_ahead_frames > 0:
            frames = read_ahead(frames, depth=read_ahead_frames)
        if progress:
            from tqdm import tqdm

            frames = tqdm(frames, total=total, desc="localize", unit="frame")
        for frame in frames:
            if frame.image is None and frame.error:
                log.warning("frame %d: %s", frame.index, frame.error)
            localizer.process(
                frame.decoded(localizer.wanted_region()), t=frame.t, frame=frame.index
            )
    return localizer.revised_poses()


def write_poses(path: str | Path, poses: list[Pose], *, fmt: str) -> str:
    """Write ``poses`` as ``fmt`` (csv | tum); the one-line summary of what was written."""
    if fmt == "tum":
        write_poses_tum(path, poses)
    else:
        write_poses_csv(path, poses)
    counts: dict[str, int] = {}
    for pose in poses:
        counts[str(pose.status)] = counts.get(str(pose.status), 0) + 1
    summary = ", ".join(f"{counts[s]} {s}" for s in map(str, PoseStatus) if s in counts)
    return f"wrote {path}: {len(poses)} frames ({summary})"


def run(args: argparse.Namespace) -> int:
    if args.read_ahead < 0:
        raise SourceError(f"--read-ahead: expected 0 or more frames, got {args.read_ahead}")
    if args.jobs is not None and args.jobs < 1:
        raise SourceError(f"--jobs: expected at least 1, got {args.jobs}")
    rig = load_rig(args.rig)
    floor = load_floor(args.floor)
    rig.require_topdown()  # before any frame is read
    if len(args.source) > 1:
        return _run_several(args, rig, floor)
    poses = localize_recording(
        args.source[0],
        rig,
        floor,
        fps=args.fps,
        read_ahead_frames=args.read_ahead,
        progress=not args.no_progress,
    )
    print(write_poses(args.output, poses, fmt=args.format))
    return 0


# --- several drives ---------------------------------------------------------------------------


@dataclass(frozen=True)
class Drive:
    """One source of several and the pose file it goes to."""

    source: str
    output: Path


def plan_drives(sources: list[str], out_dir: str, *, fmt: str, fps: float | None) -> list[Drive]:
    """One Drive per source into the folder ``out_dir``; SourceError with the reason for a
    source that cannot be opened, an ``out_dir`` that is a file, or two sources of one name."""
    folder = Path(out_dir).expanduser()
    if folder.exists() and not folder.is_dir():
        raise SourceError(
            f"-o {out_dir}: with several sources -o is a folder (one pose file per source), "
            "and this is a file"
        )
    if not folder.exists() and folder.suffix.lower() in (".csv", ".tum"):
        raise SourceError(
            f"-o {out_dir}: with several sources -o is a folder (one pose file per source), "
            "not a pose file"
        )
    drives: list[Drive] = []
    by_name: dict[str, str] = {}
    for spec in sources:
        with open_recording(spec, fps=fps):  # every source opens before any work starts
            pass
        path = Path(spec).expanduser()
        name = path.name if path.is_dir() else path.stem
        name = name or path.resolve().name
        if name in by_name:
            raise SourceError(
                f"{by_name[name]} and {spec} would both write {name}.{fmt}: "
                "give sources of different names"
            )
        by_name[name] = spec
        drives.append(Drive(spec, folder / f"{name}.{fmt}"))
    return drives


def _run_several(args: argparse.Namespace, rig: Rig, floor: FloorMap) -> int:
    drives = plan_drives(args.source, args.output, fmt=args.format, fps=args.fps)
    Path(args.output).expanduser().mkdir(parents=True, exist_ok=True)
    jobs = min(args.jobs or os.cpu_count() or 1, len(drives))
    failed = 0
    # spawn, not fork: a forked copy of a process with threads (tqdm's, OpenCV's) can hang
    context = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(
        max_workers=jobs, mp_context=context, initializer=tune_process
    ) as pool:
        futures: dict[Future[str], Drive] = {
            pool.submit(
                localize_drive,
                drive,
                rig,
                floor,
                fps=args.fps,
                fmt=args.format,
                read_ahead_frames=args.read_ahead,
            ): drive
            for drive in drives
        }
        done = as_completed(futures)
        say = print
        if not args.no_progress:
            from tqdm import tqdm

            done = tqdm(done, total=len(futures), desc="localize", unit="drive")
            say = tqdm.write  # (lines above the bar)
        for future in done:
            drive = futures[future]
            try:
                say(future.result())
            except GroundGazerError as exc:
                failed += 1
                say(f"groundgazer localize: error: {drive.source}: {exc}")
    if failed:
        print(f"groundgazer localize: {failed} of {len(drives)} sources failed")
        return 2
    return 0


def localize_drive(
    drive: Drive, rig: Rig, floor: FloorMap, *, fps: float | None, fmt: str, read_ahead_frames: int
) -> str:
    """Localize one drive into its pose file (run in a worker process); the summary line."""
    poses = localize_recording(
        drive.source, rig, floor, fps=fps, read_ahead_frames=read_ahead_frames
    )
    return write_poses(drive.output, poses, fmt=fmt)
