"""Kept frames: which are kept, serving them in every view, and the live frame."""

from __future__ import annotations

import time

import cv2
import numpy as np
import pytest
from fastapi.testclient import TestClient

from server.testing import fake_app, wait_for_status, write_rig_and_floor

pytestmark = pytest.mark.usefixtures("database")  # SQLite and PostgreSQL: tests/server/conftest.py


def decode(content: bytes) -> np.ndarray:
    image = cv2.imdecode(np.frombuffer(content, np.uint8), cv2.IMREAD_COLOR)
    assert image is not None
    return image


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("frames")
    rig, floor = write_rig_and_floor(tmp / "inputs")
    with TestClient(fake_app(tmp / "data", keep_every_n_frames=10)) as client:
        run_id = client.post(
            "/api/runs", json={"source": "fake:25:unreadable=10", "rig": rig, "floor": floor}
        ).json()["id"]
        wait_for_status(client, run_id)
        yield client, run_id, tmp


def test_first_and_every_nth_readable_frame_are_kept(run):
    client, run_id, tmp = run
    frames = client.get(f"/api/runs/{run_id}/frames").json()
    assert [(f["frame"], f["reason"]) for f in frames["data"]] == [
        (0, "first"),
        (20, "every_n"),
    ]  # 10 was unreadable
    assert frames["data"][0]["url"] == f"/api/runs/{run_id}/frames/0.jpg"
    assert (frames["data"][0]["width"], frames["data"][0]["height"]) == (64, 48)
    assert (tmp / "data" / "runs" / str(run_id) / "frames" / "000020.jpg").is_file()
    assert client.get(f"/api/runs/{run_id}").json()["kept_frames"] == 2


@pytest.mark.parametrize(
    ("view", "size"), [("raw", (64, 48)), ("undistorted", (64, 48)), ("topdown", (64, 64))]
)
def test_kept_frames_are_served_in_each_view(run, view, size):
    client, run_id, _ = run
    response = client.get(f"/api/runs/{run_id}/frames/20.jpg", params={"view": view})
    assert response.status_code == 200 and response.headers["content-type"] == "image/jpeg"
    image = decode(response.content)
    assert (image.shape[1], image.shape[0]) == size


def test_frames_that_were_not_kept_or_odd_names_are_not_served(run):
    client, run_id, _ = run
    missing = client.get(f"/api/runs/{run_id}/frames/5.jpg")
    assert missing.status_code == 404 and "not kept" in missing.json()["detail"]
    assert (
        client.get(f"/api/runs/{run_id}/frames/0.jpg", params={"view": "sideways"}).status_code
        == 422
    )
    for path in ("frames/..%2F..%2Fgroundgazer.db.jpg", "frames/-1.jpg", "frames/0.png"):
        assert client.get(f"/api/runs/{run_id}/{path}").status_code in (404, 422), path


def test_live_frame_of_a_running_run_and_of_a_finished_one(tmp_path):
    rig, floor = write_rig_and_floor(tmp_path / "inputs")
    with TestClient(fake_app(tmp_path / "data")) as client:
        run_id = client.post(
            "/api/runs", json={"source": "fakelive:0:30", "rig": rig, "floor": floor}
        ).json()["id"]
        deadline = time.monotonic() + 10
        while (response := client.get(f"/api/runs/{run_id}/live.jpg")).status_code != 200:
            assert time.monotonic() < deadline
            time.sleep(0.05)
        assert (
            response.headers["content-type"] == "image/jpeg"
            and response.headers["cache-control"] == "no-store"
        )
        assert decode(response.content).shape[:2] == (48, 64)
        client.post(f"/api/runs/{run_id}/stop")
        after = client.get(f"/api/runs/{run_id}/live.jpg")  # the newest kept frame
        assert after.status_code == 200 and decode(after.content).shape[:2] == (48, 64)
        other = client.post(
            "/api/runs", json={"source": "fake:1:unreadable=0", "rig": rig, "floor": floor}
        ).json()["id"]
        wait_for_status(client, other)
        assert client.get(f"/api/runs/{other}/live.jpg").status_code == 404
