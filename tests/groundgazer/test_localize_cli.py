"""``groundgazer localize`` end to end, bad inputs, and the offline helper ``localize_frames``."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from groundgazer.cli import main
from groundgazer.errors import RigError
from groundgazer.floor import load_floor
from groundgazer.localize import Localizer, localize_frames
from groundgazer.poses import PoseStatus, read_poses_csv
from groundgazer.rig import load_rig, save_rig
from groundgazer.sim import preset, write_dataset

FRAMES = 4


@pytest.fixture(scope="module")
def clip(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A short simulated clip, with one frame replaced by random bytes and one truncated PNG added."""
    out = tmp_path_factory.mktemp("clip")
    write_dataset(
        out, replace(preset("paper"), supersampling=2), frames=FRAMES, seed=4, progress=False
    )
    frames = out / "frames"
    (frames / "000001.png").write_bytes(np.random.default_rng(0).bytes(5000))
    good = (frames / "000002.png").read_bytes()
    (frames / "000004.png").write_bytes(good[: len(good) // 3])
    return out


def test_localize_command_writes_one_row_per_frame(
    clip: Path, tmp_path: Path, capsys: pytest.CaptureFixture
) -> None:
    out = tmp_path / "poses.csv"
    code = main(
        [
            "localize",
            str(clip / "frames"),
            "--rig",
            str(clip / "rig.yaml"),
            "--floor",
            str(clip / "floor.yaml"),
            "-o",
            str(out),
            "--no-progress",
        ]
    )
    assert code == 0
    poses = read_poses_csv(out)
    assert [p.frame for p in poses] == list(range(FRAMES + 1))
    status = {p.frame: p.status for p in poses}
    assert status[1] == PoseStatus.UNREADABLE and status[4] == PoseStatus.UNREADABLE
    assert status[0] == PoseStatus.MEASURED and status[2] in (
        PoseStatus.MEASURED,
        PoseStatus.TRACKED,
    )
    truth = {p.frame: p for p in read_poses_csv(clip / "ground_truth.csv")}
    for pose in poses:
        if pose.has_pose:
            assert (
                abs(pose.x_m - truth[pose.frame].x_m) < 5e-4
                and abs(pose.y_m - truth[pose.frame].y_m) < 5e-4
            )
    assert pytest.approx(poses[3].t) == 3 / (25 / 3)  # default 8.33 frames/s for folders
    assert "wrote" in capsys.readouterr().out


def test_localize_command_tum_and_fps(clip: Path, tmp_path: Path) -> None:
    out = tmp_path / "poses.tum"
    assert (
        main(
            [
                "localize",
                str(clip / "frames"),
                "--rig",
                str(clip / "rig.yaml"),
                "--floor",
                str(clip / "floor.yaml"),
                "-o",
                str(out),
                "--format",
                "tum",
                "--fps",
                "10",
                "--no-progress",
            ]
        )
        == 0
    )
    lines = [line for line in out.read_text().splitlines() if not line.startswith("#")]
    assert len(lines) == 3  # the two unreadable frames have no pose
    assert float(lines[1].split()[0]) == pytest.approx(0.2)


@pytest.mark.parametrize(
    "change, message",
    [
        ("no-topdown", "calibrate topdown"),
        ("missing-floor", "file not found"),
        ("empty-folder", "no images"),
        ("bad-video", "cannot open"),
    ],
)
def test_localize_command_bad_inputs_give_one_line(
    clip: Path, tmp_path: Path, capsys: pytest.CaptureFixture, change: str, message: str
) -> None:
    rig, floor, source = clip / "rig.yaml", clip / "floor.yaml", clip / "frames"
    if change == "no-topdown":
        rig = tmp_path / "rig.yaml"
        save_rig(replace(load_rig(clip / "rig.yaml"), topdown=None), rig)
    elif change == "missing-floor":
        floor = tmp_path / "nope.yaml"
    elif change == "empty-folder":
        source = tmp_path / "empty"
        source.mkdir()
    elif change == "bad-video":
        source = tmp_path / "clip.mp4"
        source.write_bytes(b"not a video at all")
    code = main(
        [
            "localize",
            str(source),
            "--rig",
            str(rig),
            "--floor",
            str(floor),
            "-o",
            str(tmp_path / "o.csv"),
            "--no-progress",
        ]
    )
    err = capsys.readouterr().err.strip()
    assert code == 2
    assert len(err.splitlines()) == 1 and message in err


def test_localizer_without_topdown_raises_rig_error(clip: Path) -> None:
    rig = replace(load_rig(clip / "rig.yaml"), topdown=None)
    with pytest.raises(RigError, match="calibrate topdown"):
        Localizer(rig, load_floor(clip / "floor.yaml"))


def test_localize_frames_returns_revised_poses(clip: Path) -> None:
    import cv2

    rig, floor = load_rig(clip / "rig.yaml"), load_floor(clip / "floor.yaml")
    paths = sorted((clip / "frames").glob("*.png"))
    frames = ((k, k * 0.12, cv2.imread(str(p))) for k, p in enumerate(paths))
    poses = localize_frames(frames, rig, floor)
    assert len(poses) == len(paths)
    assert all(p.anchored for p in poses)
    assert [p.status for p in poses][1] == PoseStatus.UNREADABLE


def test_localize_command_reads_a_video(clip: Path, tmp_path: Path) -> None:
    import cv2

    video = tmp_path / "drive.avi"
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"MJPG"), 5.0, (1920, 1200))
    assert writer.isOpened()
    for k in (0, 2, 3):
        writer.write(cv2.imread(str(clip / "frames" / f"{k:06d}.png")))
    writer.release()
    out = tmp_path / "video.csv"
    assert (
        main(
            [
                "localize",
                str(video),
                "--rig",
                str(clip / "rig.yaml"),
                "--floor",
                str(clip / "floor.yaml"),
                "-o",
                str(out),
                "--no-progress",
            ]
        )
        == 0
    )
    poses = read_poses_csv(out)
    assert len(poses) == 3 and all(p.has_pose for p in poses)
    assert poses[1].t == pytest.approx(0.2)  # the video's own 5 frames/s
