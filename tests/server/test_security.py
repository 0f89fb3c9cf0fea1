"""The API token: state-changing requests need it (401 without, 403 wrong), reads stay open."""

from __future__ import annotations

import pytest
from fastapi.testclient import TestClient
from starlette.websockets import WebSocketDisconnect

from server.testing import fake_app, fake_image, wait_for_status

pytestmark = pytest.mark.usefixtures("database")  # SQLite and PostgreSQL: tests/server/conftest.py

TOKEN = "s3cret-token"


@pytest.fixture
def client(tmp_path):
    with TestClient(fake_app(tmp_path / "data", api_token=TOKEN)) as client:
        yield client


@pytest.fixture
def run_body(rig_floor):
    rig, floor = rig_floor
    return {"source": "fake:5", "rig": rig, "floor": floor}


def auth(token=TOKEN) -> dict:
    return {"Authorization": f"Bearer {token}"}


def test_starting_a_run_needs_the_token(client, run_body):
    missing = client.post("/api/runs", json=run_body)
    assert missing.status_code == 401 and "token" in missing.json()["detail"]
    assert missing.headers["www-authenticate"] == "Bearer"
    wrong = client.post("/api/runs", json=run_body, headers=auth("nope"))
    assert wrong.status_code == 403 and "wrong" in wrong.json()["detail"]
    assert client.get("/api/runs").json()["count"] == 0  # nothing was started
    ok = client.post("/api/runs", json=run_body, headers=auth())
    assert ok.status_code == 201


def test_reads_stay_open_and_writes_need_the_token(client, run_body):
    run_id = client.post("/api/runs", json=run_body, headers=auth()).json()["id"]
    wait_for_status(client, run_id)
    for url in (
        "/health",
        "/api/runs",
        f"/api/runs/{run_id}",
        f"/api/runs/{run_id}/poses",
        f"/api/runs/{run_id}/poses.csv",
    ):
        assert client.get(url).status_code == 200, url
    assert client.post(f"/api/runs/{run_id}/stop").status_code == 401
    assert client.delete(f"/api/runs/{run_id}").status_code == 401
    assert client.post("/api/push/1/frames", content=b"x").status_code == 401
    # the labeler's POSTs are covered by the app-wide check as well
    labels = client.post(f"/api/runs/{run_id}/frames/0/labels", json={})
    assert labels.status_code == 401
    assert client.get(f"/api/runs/{run_id}").status_code == 200  # the run is still there
    assert client.delete(f"/api/runs/{run_id}", headers=auth()).status_code == 204


def test_push_websocket_needs_the_token(client, rig_floor):
    rig, floor = rig_floor
    run_id = client.post(
        "/api/runs", json={"source": "push", "rig": rig, "floor": floor}, headers=auth()
    ).json()["id"]
    with (
        pytest.raises(WebSocketDisconnect) as refused,
        client.websocket_connect(f"/ws/push/{run_id}") as ws,
    ):
        ws.send_bytes(b"\xff\xd8\xff")
        ws.receive_text()
    assert refused.value.code == 1008 and "token" in refused.value.reason
    import cv2

    jpeg = cv2.imencode(".jpg", fake_image(1))[1].tobytes()
    with client.websocket_connect(f"/ws/push/{run_id}?token={TOKEN}") as ws:
        ws.send_bytes(jpeg)
        ws.send_bytes(b"not an image")
        assert ws.receive_json() == {"type": "error", "detail": "not a JPEG/PNG image"}
    stopped = client.post(f"/api/runs/{run_id}/stop", headers=auth()).json()
    assert stopped["frames"] + stopped["dropped"] == 1


def test_no_token_configured_means_no_check(tmp_path, run_body):
    with TestClient(fake_app(tmp_path / "open")) as client:
        assert client.post("/api/runs", json=run_body).status_code == 201
