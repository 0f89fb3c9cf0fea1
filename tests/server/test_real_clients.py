"""Behaviour a real client sees over real HTTP (uvicorn in a thread, the ``websockets`` and
``httpx`` clients): a refused push WebSocket gets its close code and reason, and the push
token never reaches a log line (issue 10, defects 8 and 9)."""

from __future__ import annotations

import logging

import pytest
from websockets.exceptions import ConnectionClosed
from websockets.sync.client import connect

from server.testing import ServerThread, fake_app, write_rig_and_floor

TOKEN = "do-not-log-me-4711"


class Collect(logging.Handler):
    def __init__(self) -> None:
        super().__init__()
        self.lines: list[str] = []

    def emit(self, record: logging.LogRecord) -> None:
        self.lines.append(record.getMessage())


@pytest.fixture
def served(tmp_path):
    rig, floor = write_rig_and_floor(tmp_path / "inputs")
    app = fake_app(tmp_path / "data", api_token=TOKEN)
    collect = Collect()
    with ServerThread(app, log_level="info") as url:
        for name in ("uvicorn.access", "uvicorn.error"):
            logging.getLogger(name).addHandler(collect)
        try:
            yield url, rig, floor, collect
        finally:
            for name in ("uvicorn.access", "uvicorn.error"):
                logging.getLogger(name).removeHandler(collect)


def push_run(url, rig, floor) -> int:
    import httpx

    response = httpx.post(
        f"{url}/api/runs",
        json={"source": "push", "rig": rig, "floor": floor},
        headers={"Authorization": f"Bearer {TOKEN}"},
    )
    assert response.status_code == 201, response.text
    return response.json()["id"]


@pytest.mark.parametrize(
    ("path", "reason"),
    [
        ("/ws/push/{run}", "token"),
        ("/ws/push/{run}?token=wrong", "wrong API token"),
        ("/ws/push/999?token=" + TOKEN, "run 999 is not running"),
        ("/ws/push/99999999999999999999?token=" + TOKEN, "less than or equal"),
    ],
)
def test_a_refused_push_websocket_gets_1008_and_the_reason(served, path, reason):
    url, rig, floor, _ = served
    run_id = push_run(url, rig, floor)
    ws_url = url.replace("http://", "ws://") + path.format(run=run_id)
    with pytest.raises(ConnectionClosed) as closed, connect(ws_url, open_timeout=10) as ws:
        ws.recv(timeout=10)
    assert closed.value.rcvd is not None, "closed without a close frame (a bare HTTP 403?)"
    assert closed.value.rcvd.code == 1008 and reason in closed.value.rcvd.reason


def test_the_push_token_is_not_written_to_the_access_log(served):
    url, rig, floor, collect = served
    run_id = push_run(url, rig, floor)
    ws_url = url.replace("http://", "ws://") + f"/ws/push/{run_id}?token={TOKEN}"
    with connect(ws_url, open_timeout=10) as ws:
        ws.send(b"not an image")
        assert "not a JPEG/PNG image" in ws.recv(timeout=10)
    import httpx

    httpx.get(f"{url}/api/runs?token={TOKEN}&limit=5")
    lines = "\n".join(collect.lines)
    assert f"/ws/push/{run_id}" in lines and "/api/runs?" in lines  # the lines were logged
    assert TOKEN not in lines
    assert "token=[redacted]" in lines


def test_frame_pushes_taken_are_not_access_logged_and_refused_ones_are(served):
    """30 frames/s per robot would be 30 access lines a second; a refused push still shows."""
    import cv2
    import httpx

    from server.testing import fake_image

    url, rig, floor, collect = served
    run_id = push_run(url, rig, floor)
    headers = {"Authorization": f"Bearer {TOKEN}"}
    frame = cv2.imencode(".jpg", fake_image(0))[1].tobytes()
    push = f"{url}/api/push/{run_id}/frames"
    assert httpx.post(push, content=frame, headers=headers).status_code == 202
    assert httpx.post(push, content=b"GIF89a", headers=headers).status_code == 400
    assert httpx.get(f"{url}/api/runs/{run_id}", headers=headers).status_code == 200
    lines = [line for line in collect.lines if f"/api/push/{run_id}/frames" in line]
    assert len(lines) == 1 and "400" in lines[0]
    assert any(f"/api/runs/{run_id} " in line for line in collect.lines)  # others still are
