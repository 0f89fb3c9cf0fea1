"""Pose files: the exact bytes ``groundgazer localize`` writes (CSV and TUM), pinned by golden files.

The golden files in ``tests/groundgazer/golden/`` were written by this module from
``golden_poses()`` (``GG_UPDATE_GOLDEN=1 scripts/test tests/groundgazer/test_poses.py``);
a change to them is a change of the file format that scripts read.
"""

from __future__ import annotations

import math
import os
import random
from pathlib import Path

import pytest

from groundgazer.poses import Pose, PoseStatus, write_poses_csv, write_poses_tum

GOLDEN = Path(__file__).parent / "golden"


def assert_golden(name: str, data: bytes) -> None:
    """``data`` equals the golden file ``name`` byte for byte (``GG_UPDATE_GOLDEN=1`` rewrites it)."""
    path = GOLDEN / name
    if os.environ.get("GG_UPDATE_GOLDEN"):
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(data)
    assert path.is_file(), f"{path} missing: run with GG_UPDATE_GOLDEN=1 once"
    assert data == path.read_bytes(), f"{name} differs from its golden file"


def golden_poses() -> list[Pose]:
    """Every status, with and without a pose / square / anchor, signed zeros, awkward and
    non-finite floats, then 200 seeded random poses (``random.Random``: stable across versions)."""
    S = PoseStatus
    poses = [
        Pose(0, 0.0, 0.0, 0.0, 0.0, S.MEASURED, True, (0, 0)),
        Pose(1, 0.12, -0.0, -0.0, -0.0, S.TRACKED, True, (-1, 0)),
        Pose(2, 0.25, -1.2345678951, 2.5e-8, -179.999995, S.PREDICTED, True, (-1, -3)),
        Pose(3, 0.37, None, None, None, S.LOST, True),
        Pose(4, 0.5, None, None, None, S.UNREADABLE, False),
        Pose(5, 0.62, 1e-9, 1e16, 180.0, S.MEASURED, False),
        Pose(6, 0.75, 0.1 + 0.2, -123456.789, 1e-300, S.TRACKED, False, (7, 11)),
        Pose(7, 1e9 + 0.5, 5e-324, -5e-324, -0.000004999, S.PREDICTED, True, (23, 17)),
        Pose(8, -0.5, 0.00000005, 0.00000015, 0.000005, S.TRACKED, True, (0, 1)),
        Pose(9, 1.0, math.inf, 1.0, 2.0, S.TRACKED, True, (3, 4)),
        Pose(10, 1.1, 1.0, -math.inf, 2.0, S.MEASURED, True, (3, 4)),
        Pose(11, 1.2, 1.0, 2.0, math.nan, S.PREDICTED, False),
        Pose(12, 1.3, None, 2.0, 3.0, S.LOST, False),
        Pose(14, 1.5, 12.3456789, 0.987654321, -90.0, S.MEASURED, True, (74, 5)),
    ]
    rng = random.Random(13)
    statuses = list(PoseStatus)
    for frame in range(20, 220):
        status = statuses[frame % len(statuses)]
        anchored = rng.random() < 0.7
        t = frame / 8.33 + rng.uniform(-1e-3, 1e-3)
        if not status.has_pose:
            poses.append(Pose(frame, t, None, None, None, status, anchored))
            continue
        x_m, y_m = rng.uniform(-5, 25), rng.uniform(-5, 25)
        theta_deg = rng.uniform(-180, 180)
        square = (math.floor(x_m * 6), math.floor(y_m * 6)) if anchored else None
        poses.append(Pose(frame, t, x_m, y_m, theta_deg, status, anchored, square))
    return poses


def test_pose_csv_bytes_are_unchanged(tmp_path):
    write_poses_csv(tmp_path / "poses.csv", golden_poses())
    assert_golden("poses.csv", (tmp_path / "poses.csv").read_bytes())


def test_pose_tum_bytes_are_unchanged(tmp_path):
    write_poses_tum(tmp_path / "poses.tum", golden_poses())
    assert_golden("poses.tum", (tmp_path / "poses.tum").read_bytes())


def test_golden_csv_reads_back_as_the_poses_it_was_written_from(tmp_path):
    from groundgazer.poses import read_poses_csv

    poses = golden_poses()
    back = read_poses_csv(GOLDEN / "poses.csv")
    assert [p.frame for p in back] == [p.frame for p in poses]
    assert [p.status for p in back] == [p.status for p in poses]
    assert [p.square for p in back] == [p.square for p in poses]
    assert back[14].x_m == pytest.approx(poses[14].x_m, abs=1e-7)


# --- the codec ----------------------------------------------------------------------------------


def test_every_pose_converts_to_values_and_back_in_field_order():
    from groundgazer.poses import POSE_FIELD_NAMES, POSE_FIELDS, csv_cells

    assert POSE_FIELD_NAMES[:6] == ("frame", "t", "x_m", "y_m", "theta_deg", "status")
    for pose in golden_poses():
        values = pose.to_values()
        assert len(values) == len(POSE_FIELDS)
        # (compared as repr: NaN != NaN, and -0.0 == 0.0)
        assert repr(Pose.from_values(values).to_values()) == repr(values)
        assert repr(pose.to_json()) == repr(dict(zip(POSE_FIELD_NAMES, values, strict=True)))
        assert list(pose.to_row()) == list(POSE_FIELD_NAMES)
        assert list(pose.to_row().values()) == csv_cells(values)


def test_one_square_column_without_the_other_is_no_square():
    no_sigma = (None, None, None, "")
    pose = Pose.from_values((3, 0.5, 1.0, 2.0, 3.0, "tracked", 1, 4, None, *no_sigma))
    assert pose.square is None and pose.anchored is True
    assert pose.to_row()["square_i"] == "" and pose.to_json()["square_i"] is None
    with pytest.raises(ValueError):
        Pose.from_values((3, 0.5, 1.0, 2.0, 3.0, "sideways", 1, None, None, *no_sigma))


def _floor():
    from groundgazer.floor import FloorMap

    return FloorMap(square_size_m=0.5, columns=4, rows=3)


QUARTER_TURN = ((1.0, -0.5), 90.0)  # T_world_start: start-frame (x, y) -> (1 - y, x - 0.5)


@pytest.mark.parametrize(
    "pose, expected",
    [
        # inside the floor: moved, turned, anchored, square recomputed
        (
            Pose(1, 0.1, 0.2, 0.3, 10.0, PoseStatus.TRACKED, False),
            Pose(1, 0.1, 0.7, -0.3, 100.0, PoseStatus.TRACKED, True, (1, -1)),
        ),
        # the heading wraps to (-180, 180]
        (
            Pose(2, 0.2, 0.0, 1.0, 170.0, PoseStatus.MEASURED, False),
            Pose(2, 0.2, 0.0, -0.5, -100.0, PoseStatus.MEASURED, True, (0, -1)),
        ),
        # off the mapped grid: the square is still named (the lattice goes on)
        (
            Pose(3, 0.3, 3.0, -2.0, 0.0, PoseStatus.PREDICTED, False),
            Pose(3, 0.3, 3.0, 2.5, 90.0, PoseStatus.PREDICTED, True, (6, 5)),
        ),
        # no pose: only anchored
        (
            Pose(4, 0.4, None, None, None, PoseStatus.LOST, False),
            Pose(4, 0.4, None, None, None, PoseStatus.LOST, True),
        ),
        # already anchored: unchanged, square and all
        (
            Pose(5, 0.5, 9.0, 9.0, 5.0, PoseStatus.MEASURED, True, (18, 18)),
            Pose(5, 0.5, 9.0, 9.0, 5.0, PoseStatus.MEASURED, True, (18, 18)),
        ),
    ],
)
def test_anchored_by_moves_an_unanchored_pose_into_the_world(pose, expected):
    from groundgazer.geometry import SE2

    got = pose.anchored_by(SE2(*QUARTER_TURN), _floor())
    assert got.square == expected.square and got.anchored is True and got.status == pose.status
    assert (got.frame, got.t) == (expected.frame, expected.t)
    if expected.has_pose:
        assert (got.x_m, got.y_m, got.theta_deg) == pytest.approx(
            (expected.x_m, expected.y_m, expected.theta_deg), abs=1e-12
        )
        assert all(type(v) is float for v in (got.x_m, got.y_m, got.theta_deg))
    else:
        assert not got.has_pose
