"""CSV and TUM exports of a run's poses."""

from __future__ import annotations

import math

import pytest
from fastapi.testclient import TestClient

from groundgazer.poses import CSV_COLUMNS, read_poses_csv
from server.testing import fake_app, fake_pose, wait_for_status, write_rig_and_floor


@pytest.fixture(scope="module")
def finished_run(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("exports")
    rig, floor = write_rig_and_floor(tmp / "inputs")
    with TestClient(fake_app(tmp / "data")) as client:
        run_id = client.post(
            "/api/runs", json={"source": "fake:40:unreadable=3,17", "rig": rig, "floor": floor}
        ).json()["id"]
        wait_for_status(client, run_id)
        yield client, run_id, tmp


def test_csv_export_is_the_groundgazer_pose_file(finished_run):
    client, run_id, tmp = finished_run
    response = client.get(f"/api/runs/{run_id}/poses.csv")
    assert response.status_code == 200 and response.headers["content-type"].startswith("text/csv")
    assert f"run-{run_id}-poses.csv" in response.headers["content-disposition"]
    assert response.text.splitlines()[0] == ",".join(CSV_COLUMNS)
    path = tmp / "export.csv"
    path.write_text(response.text)
    poses = read_poses_csv(path)
    assert [p.frame for p in poses] == list(range(40))  # one row per frame, also unreadable ones
    assert poses[3].status == "unreadable" and not poses[3].has_pose
    expected = fake_pose(10, 1.0)
    assert poses[10].x_m == pytest.approx(expected.x_m, abs=1e-7)
    assert poses[10].theta_deg == pytest.approx(expected.theta_deg, abs=1e-5)
    assert poses[10].square == expected.square
    window = client.get(
        f"/api/runs/{run_id}/poses.csv", params={"start": 1.0, "end": 1.5}
    ).text.splitlines()
    assert len(window) == 1 + 6


def test_tum_export_has_eight_floats_per_line_for_frames_with_a_pose(finished_run):
    client, run_id, _ = finished_run
    text = client.get(f"/api/runs/{run_id}/poses.tum").text
    lines = [line for line in text.splitlines() if line and not line.startswith("#")]
    assert len(lines) == 38  # 40 frames, two unreadable
    rows = [[float(v) for v in line.split()] for line in lines]
    assert all(len(row) == 8 for row in rows)
    t, x, y, z, qx, qy, qz, qw = rows[10]
    expected = fake_pose(11, 1.1)  # frame 3 has no line
    assert (t, x, y, z, qx, qy) == pytest.approx(
        (1.1, expected.x_m, expected.y_m, 0, 0, 0), abs=1e-6
    )
    assert math.degrees(2 * math.atan2(qz, qw)) == pytest.approx(expected.theta_deg, abs=1e-5)


def test_large_exports_stream_every_row(tmp_path):
    from sqlmodel import Session

    from groundgazer.poses import Pose, PoseStatus
    from server import crud

    with TestClient(fake_app(tmp_path / "data")) as client:
        with Session(client.app.state.engine) as session:
            run_id = crud.create_run(session, source="push", status="stopped").id
            poses = [
                Pose(k, k / 30, k * 1e-3, 0.5, 10.0, PoseStatus.TRACKED) for k in range(12_345)
            ]
            crud.insert_poses(session, run_id=run_id, poses=poses)
        lines = client.get(f"/api/runs/{run_id}/poses.csv").text.splitlines()
        assert len(lines) == 12_346 and lines[-1].startswith("12344,")
