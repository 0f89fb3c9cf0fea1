"""``groundgazer calibrate intrinsics IMAGES... --board COLSxROWS --square-mm MM --model fisheye|pinhole -o RIG``."""

from __future__ import annotations

import argparse
import re
from pathlib import Path

from groundgazer.calibrate.intrinsics import (
    IntrinsicsResult,
    calibrate_intrinsics,
    update_rig_camera,
)
from groundgazer.errors import CalibrationError
from groundgazer.sources import IMAGE_SUFFIXES, VIDEO_SUFFIXES

EPILOG = """\
The board is given as INNER corners, the points where four squares meet (OpenCV's
convention): a printed board of 10x7 squares is --board 9x6.  Take 15-30 sharp
photos from varied angles and distances, with the board reaching every edge and
corner of the image (a fisheye's distortion is strongest there).  A video works
too (--video or a video file among IMAGES): sharp, distinct frames are picked.

The camera section of RIG is written (a new file gets the camera and a default
crosshair; an existing file keeps its other sections).  An existing calibration
with a lower RMS error is kept unless --force.
"""


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "intrinsics",
        help="calibrate the camera's lens from chessboard photos or a video",
        description="Calibrate camera intrinsics (K, D) from photos or a video of a printed chessboard.",
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument(
        "images", nargs="*", metavar="IMAGES", help="image files, folders of images, or video files"
    )
    parser.add_argument(
        "--video",
        action="append",
        default=[],
        metavar="FILE",
        help="a calibration video (repeatable)",
    )
    parser.add_argument(
        "--board", required=True, metavar="COLSxROWS", help="inner corners, e.g. 9x6"
    )
    parser.add_argument(
        "--square-mm",
        required=True,
        type=float,
        metavar="MM",
        help="printed square edge in millimetres",
    )
    parser.add_argument("--model", required=True, choices=("fisheye", "pinhole"), help="lens model")
    parser.add_argument(
        "-o", "--output", required=True, metavar="RIG", help="rig.yaml to write or update"
    )
    parser.add_argument(
        "--force",
        action="store_true",
        help="replace an existing calibration even if it had a lower RMS",
    )
    parser.add_argument(
        "--max-edge-width",
        type=float,
        default=5.0,
        metavar="PX",
        help="reject images whose board edges are blurred wider than this (default 5 px)",
    )
    parser.add_argument(
        "--video-frames",
        type=int,
        default=40,
        metavar="N",
        help="frames to pick from each video (default 40)",
    )
    parser.set_defaults(func=run)


def parse_board(text: str) -> tuple[int, int]:
    """``"9x6"`` -> (9, 6); CalibrationError for anything else."""
    match = re.fullmatch(r"\s*(\d+)\s*[xX*]\s*(\d+)\s*", text)
    if not match:
        raise CalibrationError(
            f"--board: expected inner corners as COLSxROWS (e.g. 9x6), got {text!r}"
        )
    return int(match.group(1)), int(match.group(2))


def expand_inputs(entries: list[str]) -> list[Path]:
    """Files as given; a folder becomes its images and videos sorted by name."""
    paths: list[Path] = []
    for entry in entries:
        path = Path(entry).expanduser()
        if path.is_dir():
            found = sorted(
                p for p in path.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES + VIDEO_SUFFIXES
            )
            if not found:
                raise CalibrationError(f"{path}: no images or videos in this folder")
            paths.extend(found)
        elif path.is_file():
            paths.append(path)
        else:
            raise CalibrationError(f"{path}: no such file or folder")
    return paths


def run(args: argparse.Namespace) -> int:
    board = parse_board(args.board)
    if not args.square_mm > 0:
        raise CalibrationError(f"--square-mm: expected a positive length, got {args.square_mm}")
    if args.video_frames < 3:
        raise CalibrationError(f"--video-frames: expected at least 3, got {args.video_frames}")
    paths = expand_inputs(list(args.images) + list(args.video))
    if not paths:
        raise CalibrationError("no images given (pass image files, a folder, or --video FILE)")
    result = calibrate_intrinsics(
        paths,
        board=board,
        square_m=args.square_mm / 1000.0,
        model=args.model,
        max_edge_width_px=args.max_edge_width,
        video_max_frames=args.video_frames,
        progress=True,
    )
    print(format_report(result))
    update_rig_camera(result, args.output, force=args.force)
    print(f"wrote the camera section of {args.output}")
    return 0


def format_report(result: IntrinsicsResult) -> str:
    """The per-image table, the solution and the warnings, as printed by the command."""
    camera = result.camera
    width = max([len(Path(r.name).name) for r in result.images] + [5])
    lines = [f"{'image':<{width}}  {'used':<4}  {'error px':>8}  {'edge px':>7}  note"]
    for report in result.images:
        error = f"{report.error_px:8.3f}" if report.error_px is not None else f"{'-':>8}"
        edge = f"{report.edge_width_px:7.2f}" if report.edge_width_px is not None else f"{'-':>7}"
        lines.append(
            f"{Path(report.name).name:<{width}}  {'yes' if report.used else 'no':<4}  {error}  {edge}  {report.reason or ''}"
        )
    K = camera.K
    lines += [
        "",
        f"model {camera.model}, {camera.width}x{camera.height}, {len(result.used)} of {len(result.images)} images used",
        f"RMS reprojection error {result.rms_px:.3f} px",
        f"fx {K[0, 0]:.2f}  fy {K[1, 1]:.2f}  cx {K[0, 2]:.2f}  cy {K[1, 2]:.2f}",
        "D " + " ".join(f"{v:+.6f}" for v in camera.D),
        f"coverage {result.coverage.fraction:.0%} of the image ({result.coverage.cells[0]}x{result.coverage.cells[1]} cells), "
        f"border {result.coverage.border_fraction:.0%}",
    ]
    lines += [f"warning: {message}" for message in result.warnings]
    return "\n".join(lines)
