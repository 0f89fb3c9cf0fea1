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


def localize_args(clip: Path, *sources: Path | str, out: Path, extra: tuple[str, ...] = ()):
    return [
        "localize",
        *map(str, sources),
        "--rig",
        str(clip / "rig.yaml"),
        "--floor",
        str(clip / "floor.yaml"),
        "-o",
        str(out),
        "--no-progress",
        *extra,
    ]


def test_localize_command_writes_one_row_per_frame(
    clip: Path, tmp_path: Path, capsys: pytest.CaptureFixture
) -> None:
    out = tmp_path / "poses.csv"
    code = main(localize_args(clip, clip / "frames", out=out))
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
            localize_args(clip, clip / "frames", out=out, extra=("--format", "tum", "--fps", "10"))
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
    assert main(localize_args(clip, video, out=out)) == 0
    poses = read_poses_csv(out)
    assert len(poses) == 3 and all(p.has_pose for p in poses)
    assert poses[1].t == pytest.approx(0.2)  # the video's own 5 frames/s


def test_reading_ahead_in_a_thread_writes_the_same_csv_as_reading_in_line(
    clip: Path, tmp_path: Path
) -> None:
    in_line, ahead = tmp_path / "in_line.csv", tmp_path / "ahead.csv"
    assert main(localize_args(clip, clip / "frames", out=in_line, extra=("--read-ahead", "0"))) == 0
    assert main(localize_args(clip, clip / "frames", out=ahead, extra=("--read-ahead", "2"))) == 0
    assert ahead.read_bytes() == in_line.read_bytes()


def test_several_drives_are_localized_in_parallel_into_one_csv_each(
    clip: Path, tmp_path: Path, capsys: pytest.CaptureFixture
) -> None:
    import shutil

    short = tmp_path / "short"  # a second drive: the clip's first three frames
    short.mkdir()
    for k in range(3):
        shutil.copy(clip / "frames" / f"{k:06d}.png", short)
    alone = {}
    for name, source in (("frames", clip / "frames"), ("short", short)):
        alone[name] = tmp_path / f"alone-{name}.csv"
        assert main(localize_args(clip, source, out=alone[name])) == 0
    capsys.readouterr()
    out_dir = tmp_path / "poses"
    code = main(localize_args(clip, clip / "frames", short, out=out_dir, extra=("--jobs", "2")))
    printed = capsys.readouterr().out
    assert code == 0
    assert sorted(p.name for p in out_dir.iterdir()) == ["frames.csv", "short.csv"]
    for name, path in alone.items():
        assert (out_dir / f"{name}.csv").read_bytes() == path.read_bytes(), name
    assert printed.count("wrote ") == 2 and "(3 frames" not in printed  # summaries per drive
    assert len(read_poses_csv(out_dir / "short.csv")) == 3


@pytest.mark.parametrize(
    "case, message",
    [
        ("output-is-a-file", "with several sources -o is a folder"),
        ("output-names-a-csv", "not a pose file"),
        ("same-names", "would both write frames.csv"),
        ("one-missing", "no such folder or video file"),
        ("jobs-zero", "--jobs: expected at least 1"),
    ],
)
def test_several_sources_bad_combinations_give_one_line_and_write_nothing(
    clip: Path, tmp_path: Path, capsys: pytest.CaptureFixture, case: str, message: str
) -> None:
    sources: list[Path | str] = [clip / "frames", tmp_path / "other"]
    (tmp_path / "other").mkdir()
    (tmp_path / "other" / "000000.png").write_bytes((clip / "frames" / "000000.png").read_bytes())
    out, extra = tmp_path / "out", ()
    if case == "output-is-a-file":
        out.write_text("keep me")
    elif case == "output-names-a-csv":
        out = tmp_path / "poses.csv"
    elif case == "same-names":
        (tmp_path / "b" / "frames").mkdir(parents=True)
        shutil_copy = (clip / "frames" / "000000.png").read_bytes()
        (tmp_path / "b" / "frames" / "000000.png").write_bytes(shutil_copy)
        sources[1] = tmp_path / "b" / "frames"
    elif case == "one-missing":
        sources[1] = tmp_path / "missing"
    elif case == "jobs-zero":
        extra = ("--jobs", "0")
    code = main(localize_args(clip, *sources, out=out, extra=extra))
    err = capsys.readouterr().err.strip()
    assert code == 2
    assert len(err.splitlines()) == 1 and message in err, err
    if case == "output-is-a-file":
        assert out.read_text() == "keep me"
    else:
        assert not out.exists()
