"""evo (from PyPI, in a venv of its own) reads the exported rosbag2 as it reads the TUM export:
``evo_traj bag2 BAG /groundgazer/pose`` reports the same number of poses and path length as
``evo_traj tum FILE``.  Slow (installs evo); ``.ci/run`` runs it."""

from __future__ import annotations

import math
import re
import subprocess
import sys
from pathlib import Path

import pytest
from fastapi.testclient import TestClient
from sqlmodel import Session

from groundgazer.cli import main
from groundgazer.poses import Pose, PoseStatus
from groundgazer.rosbag import POSE_TOPIC
from server import crud
from server.app import create_app
from server.settings import Settings

pytestmark = pytest.mark.slow
INFOS = re.compile(r"(\d+) poses, ([0-9.]+)m path length")


@pytest.fixture(scope="module")
def evo_bin(tmp_path_factory) -> Path:
    venv = tmp_path_factory.mktemp("evo") / "venv"
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True)
    subprocess.run([str(venv / "bin" / "python"), "-m", "pip", "install", "-q", "evo"], check=True)
    return venv / "bin"


def evo_traj(evo_bin: Path, *args: str, home: Path) -> tuple[int, float]:
    """(poses, path length in m) of ``evo_traj ARGS`` (its "infos" line)."""
    result = subprocess.run(
        [str(evo_bin / "evo_traj"), *args],
        capture_output=True,
        text=True,
        env={"HOME": str(home), "PATH": f"{evo_bin}:/usr/bin:/bin", "MPLBACKEND": "Agg"},
        timeout=300,
    )
    assert result.returncode == 0, result.stdout + result.stderr
    (match,) = INFOS.findall(result.stdout)
    return int(match[0]), float(match[1])


def test_evo_reads_the_bag_with_the_poses_and_path_length_of_the_tum_export(evo_bin, tmp_path):
    data_dir = tmp_path / "data"
    poses = [  # a 1.5 m circle of 300 frames at 30 Hz, every 23rd frame lost
        Pose(k, 1765000000 + k / 30, None, None, None, PoseStatus.LOST)
        if k % 23 == 11
        else Pose(k, 1765000000 + k / 30, 2 + 1.5 * math.cos(k / 60), 1.5 + 1.5 * math.sin(k / 60),
                  math.degrees(k / 60) + 90 - 360 * (k >= 270), PoseStatus.MEASURED)
        for k in range(300)
    ]  # fmt: skip
    app = create_app(Settings(data_dir=data_dir, viser_enabled=False))
    with TestClient(app), Session(app.state.engine) as session:
        run_id = crud.create_run(session, source="test").id
        crud.insert_poses(session, run_id=run_id, poses=poses)
    bag, tum = tmp_path / "drive", tmp_path / "drive.tum"
    common = [str(run_id), "--data-dir", str(data_dir), "-o"]
    assert main(["export", "--format", "mcap", *common, str(bag)]) == 0
    assert main(["export", "--format", "tum", *common, str(tum)]) == 0
    from_bag = evo_traj(evo_bin, "bag2", str(bag), POSE_TOPIC, home=tmp_path)
    from_tum = evo_traj(evo_bin, "tum", str(tum), home=tmp_path)
    with_pose = sum(pose.has_pose for pose in poses)
    assert from_bag[0] == from_tum[0] == with_pose
    assert from_bag[1] == pytest.approx(from_tum[1], abs=1e-3) and from_bag[1] > 4.0
