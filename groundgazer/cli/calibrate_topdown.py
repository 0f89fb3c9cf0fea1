"""``groundgazer calibrate topdown IMAGE [IMAGE...] --rig R --floor F -o R [--corners ...] [--virtual u,v]``."""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from groundgazer.errors import CalibrationError
from groundgazer.floor import FloorMap, load_floor
from groundgazer.rig import Rig, load_rig, save_rig
from groundgazer.sources import decode_image

EPILOG = """\
Take IMAGE with the robot standing at heading 90 deg (its forward axis along
the floor's +y, i.e. along the grid columns towards increasing rows), the laser
crosshair inside a square.  The command finds the crosshair and its square
itself, fits ~25 corners around it, and writes topdown.H_robot_normalized
(robot origin = crosshair centre, robot +x = world +y, robot +y = world -x),
crosshair.expected_px and the laser arms' directions and bows (section laser)
into the output rig; all other sections are kept.  It refuses, with the cause,
a frame its own numbers do not support (corners clipped by glare or on marker
ink, a corner fit worse than 2 px, an arm seen too little); another spot helps.

Every quantity a frame measures (camera height and tilt, each laser arm's
direction and bow) has an uncertainty; one above its threshold is not written
(the rig keeps what it had) and a note says so.  Several IMAGEs, the robot
standing at heading 90 deg at a different spot in each, help: their
measurements are combined, weighted by their uncertainties; a frame refused,
or one that disagrees with the others beyond the uncertainties (another rig,
not at heading 90), is named with the quantity and left out, and frames that
disagree with no majority refuse the run.

--corners u1,v1,u2,v2,u3,v3,u4,v4: the four corners of the crosshair's square
in raw-image pixels, in any order (they are sorted around their centre and
refined to sub-pixel); one IMAGE only.  --virtual u,v: a rig without laser;
the raw pixel (u, v) becomes the fixed crosshair position.
"""


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "topdown",
        help="calibrate the camera's view of the floor from frames at heading 90 deg",
        description="Find the crosshair's square in one frame (or several) and write the rig's "
        "top-down calibration.",
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument(
        "images",
        metavar="IMAGE",
        nargs="+",
        help="raw frames taken at heading 90 deg (one, or several at different spots)",
    )
    parser.add_argument("--rig", required=True, help="rig.yaml with the camera intrinsics")
    parser.add_argument("--floor", required=True, help="floor.yaml (square size, markers)")
    parser.add_argument(
        "-o", "--output", required=True, metavar="RIG", help="rig file to write (may be --rig)"
    )
    parser.add_argument(
        "--corners", metavar="u1,v1,...,u4,v4", help="the crosshair square's four corners by hand"
    )
    parser.add_argument(
        "--virtual", metavar="u,v", help="virtual crosshair at this raw pixel (no laser)"
    )
    parser.set_defaults(func=run)


def _numbers(text: str, count: int, name: str) -> np.ndarray:
    try:
        values = [float(v) for v in text.split(",")]
    except ValueError:
        raise CalibrationError(
            f"{name}: expected {count} comma-separated numbers, got {text!r}"
        ) from None
    if len(values) != count:
        raise CalibrationError(
            f"{name}: expected {count} comma-separated numbers, got {len(values)}"
        )
    return np.array(values)


def _read_image(name: str) -> np.ndarray:
    path = Path(name)
    if not path.is_file():
        raise CalibrationError(f"{path}: file not found")
    image = decode_image(path.read_bytes())
    if image is None:
        raise CalibrationError(f"{path}: not a decodable image")
    return image


def run(args: argparse.Namespace) -> int:
    from groundgazer.calibrate.topdown import calibrate_topdown

    rig = load_rig(args.rig)
    floor = load_floor(args.floor)
    if args.corners and len(args.images) > 1:
        raise CalibrationError(
            f"--corners gives one frame's square, but {len(args.images)} IMAGEs were given"
        )
    images = [_read_image(name) for name in args.images]
    corners = _numbers(args.corners, 8, "--corners").reshape(4, 2) if args.corners else None
    virtual = tuple(_numbers(args.virtual, 2, "--virtual")) if args.virtual else None
    if len(images) > 1:
        return _run_frames(args, images, rig, floor, virtual)
    result = calibrate_topdown(images[0], rig, floor, corners_px=corners, virtual_px=virtual)
    save_rig(result.rig, args.output)
    u, v = result.crosshair_px
    print(
        f"wrote {args.output}: crosshair at ({u:.2f}, {v:.2f}) px, {len(result.corners_px)} corners, "
        f"residual {result.residual_px:.3f} px, forward from {result.forward_from}; camera "
        f"{result.camera_height_m * 1000:.1f} mm over the floor, tilted {result.camera_tilt_deg:.2f} deg"
    )
    for note in result.notes:
        print(f"note: {note}")
    return 0


def _run_frames(
    args: argparse.Namespace,
    images: list[np.ndarray],
    rig: Rig,
    floor: FloorMap,
    virtual: tuple[float, ...] | None,
) -> int:
    from groundgazer.calibrate.topdown import calibrate_topdown_frames

    result = calibrate_topdown_frames(
        images,
        rig,
        floor,
        names=args.images,
        virtual_px=(virtual[0], virtual[1]) if virtual else None,
    )
    save_rig(result.rig, args.output)
    u, v = result.rig.crosshair.expected_px or (float("nan"), float("nan"))
    m = result.measured
    arms = ""
    if "x_arm_deg" in m and "y_arm_deg" in m:
        arms = (
            f"; laser arms {m['x_arm_deg'].value:.3f} +- {m['x_arm_deg'].sigma:.3f} and "
            f"{m['y_arm_deg'].value:.3f} +- {m['y_arm_deg'].sigma:.3f} deg"
        )
    print(
        f"wrote {args.output}: from {sum(result.used)} of {len(images)} frames, crosshair at "
        f"({u:.2f}, {v:.2f}) px; camera {m['height_mm'].value:.1f} +- {m['height_mm'].sigma:.1f} mm "
        f"over the floor, tilted {m['tilt_deg'].value:.2f} +- {m['tilt_deg'].sigma:.2f} deg{arms}"
    )
    for note in result.notes:
        print(f"note: {note}")
    return 0
