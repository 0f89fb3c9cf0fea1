"""CSV and TUM exports of a run's poses."""

from __future__ import annotations

import math

import numpy as np
import pytest
from fastapi.testclient import TestClient

from groundgazer.poses import CSV_COLUMNS, read_poses_csv
from server.testing import fake_app, fake_pose, wait_for_status, write_rig_and_floor

pytestmark = pytest.mark.usefixtures("database")  # SQLite and PostgreSQL: tests/server/conftest.py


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


# --- the fast paths against the stored rows ---------------------------------------------------


def _varied_poses(count: int, *, seed: int) -> list:
    """Poses of every status, with and without a pose / square / anchor, gaps in the frame
    numbers, awkward floats, and t running backwards once (a restarted drive)."""
    from groundgazer.poses import Pose, PoseStatus

    rng = np.random.default_rng(seed)
    statuses = list(PoseStatus)
    poses, frame = [], 0
    for k in range(count):
        frame += 1 + int(rng.integers(0, 3) == 0)  # some frame numbers are skipped
        t = (k if k < 700 else k - 650) / 30 + 1e-4 * rng.random()  # back in time at k = 700
        status = statuses[k % len(statuses)]
        anchored = bool(rng.integers(0, 2))
        if not status.has_pose:
            poses.append(Pose(frame, t, None, None, None, status, anchored))
            continue
        x_m, y_m = rng.normal(0, 20, 2)
        theta_deg = float(rng.uniform(-180, 180))
        if k % 11 == 0:
            x_m, y_m, theta_deg = 1e-9, -1234.56789012345, 180.0
        square = None if k % 7 == 0 else (int(rng.integers(-3, 40)), int(rng.integers(-3, 40)))
        poses.append(Pose(frame, t, float(x_m), float(y_m), theta_deg, status, anchored, square))
    return poses


@pytest.fixture(scope="module")
def stored_history(tmp_path_factory):
    """A stopped run of 1000 varied pose rows beside another run, and its rows read back through
    the ORM (the slow path the fast one must equal)."""
    from sqlmodel import Session, col, select

    from server import crud
    from server.models import PoseRow

    tmp = tmp_path_factory.mktemp("history")
    with TestClient(fake_app(tmp / "data")) as client:
        with Session(client.app.state.engine) as session:
            other = crud.create_run(session, source="push", status="stopped").id
            run_id = crud.create_run(session, source="push", status="stopped").id
            crud.insert_poses(session, run_id=other, poses=_varied_poses(300, seed=1))
            crud.insert_poses(session, run_id=run_id, poses=_varied_poses(1000, seed=0))
            # a row only an outside writer could make: one square column NULL, the other not
            session.add(PoseRow(run_id=run_id, frame=5000, t=3.5, status="tracked", square_i=4))
            session.commit()
            rows = session.exec(
                select(PoseRow).where(PoseRow.run_id == run_id).order_by(col(PoseRow.frame))
            ).all()
            stored = [{field: getattr(row, field) for field in CSV_COLUMNS} for row in rows]
        yield client, run_id, stored, tmp


RANGES = [
    {},
    {"start": 10.0},
    {"end": 5.0},
    {"start": 1.0, "end": 4.0},  # also holds rows from after the jump back in time
    {"start": 20.0, "end": 21.0},
    {"start": 99.0},
]


def _in_range(stored: list[dict], params: dict) -> list[dict]:
    start, end = params.get("start", -math.inf), params.get("end", math.inf)
    return [row for row in stored if start <= row["t"] <= end]


def _pose(row: dict):
    from groundgazer.poses import Pose

    return Pose.from_values([row[field] for field in CSV_COLUMNS])


@pytest.mark.parametrize("params", RANGES)
def test_pose_pages_return_exactly_the_stored_values_in_time_order(stored_history, params):
    client, run_id, stored, _ = stored_history
    expected = sorted(_in_range(stored, params), key=lambda row: (row["t"], row["frame"]))
    if params == {"start": 1.0, "end": 4.0}:
        assert any(row["frame"] > 1000 for row in expected)  # the window spans the jump
    url = f"/api/runs/{run_id}/poses"
    pages, offset = [], 0
    while True:
        page = client.get(url, params={**params, "limit": 97, "offset": offset}).json()
        assert page["count"] == len(expected)
        pages += page["data"]
        if len(page["data"]) < 97:
            break
        offset += 97
    assert pages == expected  # same fields, same order, floats equal to the last bit, NULL -> null
    whole = client.get(url, params={**params, "limit": 100_000}).json()
    assert whole == {"data": expected, "count": len(expected)}
    assert client.get(url, params={**params, "limit": 0}).json() == {
        "data": [],
        "count": len(expected),
    }


@pytest.mark.parametrize("batch", [7, 5000])
@pytest.mark.parametrize("params", RANGES)
def test_exports_are_exactly_the_pose_files_of_the_stored_rows(
    stored_history, params, batch, monkeypatch
):
    from groundgazer.poses import write_poses_csv, write_poses_tum
    from server.routes import poses as pose_routes

    monkeypatch.setattr(pose_routes, "EXPORT_BATCH_ROWS", batch)  # 7: many keyset pages
    client, run_id, stored, tmp = stored_history
    expected = [_pose(row) for row in _in_range(stored, params)]  # frame order
    assert any(not p.has_pose for p in expected) or not expected
    write_poses_csv(tmp / "expected.csv", expected)
    write_poses_tum(tmp / "expected.tum", expected)
    csv_text = client.get(f"/api/runs/{run_id}/poses.csv", params=params).text
    tum_text = client.get(f"/api/runs/{run_id}/poses.tum", params=params).text
    # write_poses_csv ends lines with \r\n (csv module default), the export with \n
    assert csv_text == (tmp / "expected.csv").read_bytes().decode().replace("\r\n", "\n")
    assert tum_text == (tmp / "expected.tum").read_bytes().decode()
    assert [p.frame for p in read_poses_csv(tmp / "expected.csv")] == [p.frame for p in expected]
