"""A localizer fed only the region it asks for gives the poses of whole frames.

JPEG frames of short fixed-seed drives: one localizer on whole decodes, one on crops of
``wanted_region()`` (forced even where a whole decode would be faster), pose for pose.
"""

from __future__ import annotations

import math
from pathlib import Path

import cv2
import numpy as np
import pytest

from groundgazer import jpeg
from groundgazer.floor import load_floor
from groundgazer.jpeg import PixelBox, decode_jpeg, decode_jpeg_region
from groundgazer.localize import Localizer
from groundgazer.rig import load_rig

pytestmark = pytest.mark.skipif(
    jpeg.jpeg_backend() != "turbojpeg", reason="PyTurboJPEG or libturbojpeg not installed"
)


def jpeg_frames(folder: Path, frames: int) -> list[bytes]:
    paths = sorted((folder / "frames").iterdir())[:frames]
    return [
        cv2.imencode(".jpg", cv2.imread(str(p)), [cv2.IMWRITE_JPEG_QUALITY, 90])[1].tobytes()
        for p in paths
    ]


def assert_same_poses(whole: Localizer, region: Localizer) -> None:
    for a, b in zip(whole.revised_poses(), region.revised_poses(), strict=True):
        assert (a.frame, a.status, a.anchored, a.reason) == (
            b.frame,
            b.status,
            b.anchored,
            b.reason,
        )
        if a.x_m is None:
            assert b.x_m is None
            continue
        assert b.x_m is not None and b.y_m is not None and b.theta_deg is not None
        assert abs(a.x_m - b.x_m) <= 1e-6 and abs(a.y_m - b.y_m) <= 1e-6  # 0.001 mm
        assert abs(math.remainder(a.theta_deg - b.theta_deg, 360.0)) <= 1e-4


@pytest.mark.parametrize(("preset", "frames"), [("paper", 30), ("hard", 8), ("real", 8)])
def test_region_decodes_give_the_poses_of_whole_frames(
    preset: str, frames: int, rendered_drive
) -> None:
    folder = rendered_drive(preset, frames=30 if preset == "paper" else 8, seed=0)
    rig, floor = load_rig(folder / "rig.yaml"), load_floor(folder / "floor.yaml")
    whole, region = Localizer(rig, floor), Localizer(rig, floor)
    cropped = 0
    for k, data in enumerate(jpeg_frames(folder, frames)):
        t = k / 8.33
        whole.process(decode_jpeg(data), t=t, frame=k)
        decoded = decode_jpeg_region(
            data, region.wanted_region(), frame_size=rig.camera.size, crop_pays_fraction=1.0
        )
        assert decoded is not None
        cropped += not decoded.is_whole
        region.process(decoded, t=t, frame=k)
    assert cropped >= frames // 2  # the regions were really used, not whole frames throughout
    assert_same_poses(whole, region)


def test_a_region_missing_what_a_stage_reads_decodes_the_frame_whole(
    rendered_drive,
) -> None:
    """A region that does not hold the windows: the frame is decoded whole, same poses."""
    folder = rendered_drive("paper", frames=30, seed=0)
    rig, floor = load_rig(folder / "rig.yaml"), load_floor(folder / "floor.yaml")
    whole, region = Localizer(rig, floor), Localizer(rig, floor)
    for k, data in enumerate(jpeg_frames(folder, 3)):
        whole.process(decode_jpeg(data), t=k / 8.33, frame=k)
        corner = decode_jpeg_region(
            data, PixelBox(0, 0, 64, 64), frame_size=rig.camera.size, crop_pays_fraction=1.0
        )
        assert corner is not None and not corner.is_whole
        result = region.process(corner, t=k / 8.33, frame=k)
        assert "whole_decode" in result.timings_ms
    assert_same_poses(whole, region)


def test_wanted_region_is_the_whole_frame_first_and_after_a_loss(rendered_drive) -> None:
    folder = rendered_drive("paper", frames=30, seed=0)
    rig, floor = load_rig(folder / "rig.yaml"), load_floor(folder / "floor.yaml")
    localizer = Localizer(rig, floor)
    assert localizer.wanted_region() is None
    data = jpeg_frames(folder, 2)
    localizer.process(decode_jpeg(data[0]), t=0.0, frame=0)
    box = localizer.wanted_region()
    assert box is not None and box != PixelBox.whole(rig.camera.size)
    localizer.process(np.zeros((rig.camera.height, rig.camera.width, 3), np.uint8), t=0.12, frame=1)
    assert localizer.wanted_region() is None  # a blank frame measured nothing
