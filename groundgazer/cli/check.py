"""``groundgazer check IMAGE --rig R --floor F -o OUT.png``: see at a glance why a frame localizes or fails."""

from __future__ import annotations

import argparse
from pathlib import Path

import cv2

from groundgazer.check import CheckRenderer, describe
from groundgazer.errors import GroundGazerError, SourceError
from groundgazer.floor import load_floor
from groundgazer.rig import load_rig


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "check",
        help="localize one frame and draw why it works or fails (raw, undistorted, top-down views)",
        description=(
            "Localize one frame and write a figure with the raw frame and overlay, the undistorted view, "
            "the top-down view (detected squares, corners, crosshair, markers) and the pose and status."
        ),
    )
    parser.add_argument("image", metavar="IMAGE", help="one camera frame (PNG, JPEG, ...)")
    parser.add_argument("--rig", required=True, metavar="R", help="rig.yaml")
    parser.add_argument("--floor", required=True, metavar="F", help="floor.yaml")
    parser.add_argument(
        "-o", "--output", required=True, metavar="OUT.png", help="where to write the figure"
    )
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    rig = load_rig(args.rig)
    floor = load_floor(args.floor)
    path = Path(args.image)
    if not path.is_file():
        raise SourceError(f"{path}: file not found")
    image = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if image is None:
        raise SourceError(f"{path}: not a decodable image")
    if (image.shape[1], image.shape[0]) != rig.camera.size:
        raise SourceError(
            f"{path}: the image is {image.shape[1]}x{image.shape[0]} px but the rig's camera is "
            f"{rig.camera.width}x{rig.camera.height} (wrong rig, or a resized frame?)"
        )
    result = None
    try:
        from groundgazer.localize import Localizer

        result = Localizer(rig, floor).process(image, t=0.0, frame=0)
    except (
        GroundGazerError
    ) as exc:  # e.g. no topdown yet: the figure still shows raw and undistorted views
        print(f"localizer: {exc}")
    figure = CheckRenderer(rig).render(image, result)
    output = Path(args.output)
    output.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(output), figure):
        raise SourceError(f"{output}: cannot write the figure")
    lines, problems = describe(result, rig)
    for line in lines[:3] + problems:
        print(line)
    print(f"wrote {output}")
    return 0
