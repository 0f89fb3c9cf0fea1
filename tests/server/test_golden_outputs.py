"""The server's pose outputs, byte for byte: the REST JSON pages, the CSV / TUM exports and the
WebSocket messages as a client receives them, pinned by golden files.

The golden files in ``tests/server/golden/`` were written by this module
(``GG_UPDATE_GOLDEN=1 scripts/test tests/server/test_golden_outputs.py``) from the stored poses
of ``golden_rows()`` and from a run of the fake localizer (``golden_run``); a change to them is
a change of what clients read.
"""

from __future__ import annotations

import math
import os
import random
from pathlib import Path

import pytest
from fastapi.testclient import TestClient
from sqlmodel import Session

from groundgazer.poses import Pose, PoseStatus
from server import crud
from server.app import create_app
from server.settings import Settings
from server.testing import (
    FakeLocalizer,
    fake_app,
    fake_source_factory,
    wait_for_status,
    write_rig_and_floor,
)

pytestmark = pytest.mark.usefixtures("database")  # SQLite and PostgreSQL: tests/server/conftest.py

GOLDEN = Path(__file__).parent / "golden"


def assert_golden(name: str, data: bytes) -> None:
    """``data`` equals the golden file ``name`` byte for byte (``GG_UPDATE_GOLDEN=1`` rewrites it)."""
    path = GOLDEN / name
    if os.environ.get("GG_UPDATE_GOLDEN"):
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(data)
    assert path.is_file(), f"{path} missing: run with GG_UPDATE_GOLDEN=1 once"
    assert data == path.read_bytes(), f"{name} differs from its golden file"


def golden_rows() -> list[Pose]:
    """Stored poses of every status, with and without a pose / square / anchor, signed zeros,
    awkward floats, t out of frame order, then 150 seeded random poses."""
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
        Pose(9, 1.3, None, 2.0, 3.0, S.LOST, False),
        Pose(10, 1.4, 1.0, 2.0, math.nan, S.PREDICTED, False),  # SQLite stores NaN as NULL
        Pose(12, 1.5, 12.3456789, 0.987654321, -90.0, S.MEASURED, True, (74, 5)),
    ]
    rng = random.Random(17)
    statuses = list(PoseStatus)
    for frame in range(20, 170):
        status = statuses[frame % len(statuses)]
        anchored = rng.random() < 0.7
        t = frame / 8.33 + rng.uniform(-1e-3, 1e-3) - (5.0 if frame >= 120 else 0.0)
        if not status.has_pose:
            poses.append(Pose(frame, t, None, None, None, status, anchored))
            continue
        x_m, y_m = rng.uniform(-5, 25), rng.uniform(-5, 25)
        theta_deg = rng.uniform(-180, 180)
        square = (math.floor(x_m * 6), math.floor(y_m * 6)) if anchored else None
        poses.append(Pose(frame, t, x_m, y_m, theta_deg, status, anchored, square))
    return poses


def non_finite_rows() -> list[Pose]:
    """Infinite positions (SQLite keeps them): the CSV empties their cells, TUM writes inf.
    (An infinite heading fails the TUM export: ``math.sin(inf)``; not pinned here.)"""
    S = PoseStatus
    return [
        Pose(0, 0.5, math.inf, 1.0, 2.0, S.TRACKED, True, (3, 4)),
        Pose(1, 0.6, 1.0, -math.inf, 2.0, S.MEASURED, False),
        Pose(3, 0.8, 1.0, 2.0, 3.0, S.TRACKED, True, (6, 12)),
    ]


@pytest.fixture(scope="module")
def stored(tmp_path_factory):
    """A client on a database with the golden rows in one run and the non-finite ones in another."""
    tmp = tmp_path_factory.mktemp("golden")
    with TestClient(fake_app(tmp / "data")) as client:
        with Session(client.app.state.engine) as session:
            run_id = crud.create_run(session, source="push", status="stopped").id
            crud.insert_poses(session, run_id=run_id, poses=golden_rows())
            odd_id = crud.create_run(session, source="push", status="stopped").id
            crud.insert_poses(session, run_id=odd_id, poses=non_finite_rows())
        yield client, run_id, odd_id


PAGES = {
    "all": {"limit": 100_000},
    "default": {},
    "window": {"start": 1.0, "end": 12.0, "limit": 25, "offset": 10},
    "open-end": {"start": 14.0},
    "empty": {"start": 1e6},
}


@pytest.mark.parametrize("name", PAGES)
def test_pose_page_json_bytes_are_unchanged(stored, name):
    client, run_id, _ = stored
    response = client.get(f"/api/runs/{run_id}/poses", params=PAGES[name])
    assert response.status_code == 200
    assert response.headers["content-type"] == "application/json"
    assert_golden(f"poses-{name}.json", response.content)


@pytest.mark.parametrize("suffix", ["csv", "tum"])
@pytest.mark.parametrize("params", [{}, {"start": 1.0, "end": 12.0}], ids=["all", "window"])
def test_export_bytes_are_unchanged(stored, suffix, params):
    client, run_id, odd_id = stored
    name = "all" if not params else "window"
    response = client.get(f"/api/runs/{run_id}/poses.{suffix}", params=params)
    assert response.status_code == 200
    assert_golden(f"poses-{name}.{suffix}", response.content)
    if not params:
        odd = client.get(f"/api/runs/{odd_id}/poses.{suffix}")
        assert_golden(f"non-finite.{suffix}", odd.content)


class FailsOnFrame9(FakeLocalizer):
    """FakeLocalizer that raises on frame 9 (a ``localizer_error`` event with non-ASCII text)."""

    def process(self, image, *, t: float, frame: int):
        if frame == 9:
            raise ValueError("zu dunkel – Überbelichtung")
        return super().process(image, t=t, frame=frame)


@pytest.fixture(scope="module")
def golden_run(tmp_path_factory):
    """A recorded run of 14 frames (3 and 8 unreadable, anchored at frame 5, the localizer failing
    on frame 9) followed from before its start: (client, run id, the texts received)."""
    tmp = tmp_path_factory.mktemp("golden-run")
    rig, floor = write_rig_and_floor(tmp / "inputs")
    settings = Settings(data_dir=tmp / "data", viser_enabled=False, pose_flush_interval_s=0.05)
    app = create_app(
        settings,
        localizer_factory=FailsOnFrame9.factory(anchor_at=5),
        source_factory=fake_source_factory,
    )
    with TestClient(app) as client:
        texts: list[str] = []
        with client.websocket_connect("/ws/poses") as ws:
            run_id = client.post(
                "/api/runs",
                json={"source": "fake:14:unreadable=3,8", "rig": rig, "floor": floor},
            ).json()["id"]
            while True:
                texts.append(ws.receive_text())
                if texts[-1].startswith('{"type":"run"') and '"status":"running"' not in texts[-1]:
                    break
        wait_for_status(client, run_id)
        yield client, run_id, texts


def test_websocket_messages_are_unchanged(golden_run):
    """pose, run, reanchor and event messages, exactly as a client receives them."""
    _, _, texts = golden_run
    kinds = {text.split('"', 4)[3] for text in texts}
    assert kinds == {"run", "pose", "reanchor", "event"}
    assert_golden("ws-follow-next-run.jsonl", "".join(t + "\n" for t in texts).encode())


def test_websocket_first_message_of_a_known_run_is_unchanged(golden_run):
    client, run_id, _ = golden_run
    with client.websocket_connect(f"/ws/poses?run={run_id}") as ws:
        first = ws.receive_text()
    assert_golden("ws-first-message.json", first.encode())


def test_revised_history_bytes_are_unchanged(golden_run):
    """The run's stored poses after the anchor correction revised frames 0-4."""
    client, run_id, _ = golden_run
    assert_golden("run-poses.json", client.get(f"/api/runs/{run_id}/poses").content)
    assert_golden("run-poses.csv", client.get(f"/api/runs/{run_id}/poses.csv").content)
