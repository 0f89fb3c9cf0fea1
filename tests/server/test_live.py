"""The live stream: streamed poses equal the stored history, following the newest run,
bounded per-client queues (a slow client drops its oldest messages and slows nobody)."""

from __future__ import annotations

import asyncio
import json
import socket
import time

import pytest
from fastapi.testclient import TestClient
from starlette.websockets import WebSocketDisconnect

from groundgazer.geometry import SE2, wrap_deg
from groundgazer.poses import CSV_COLUMNS, Pose, PoseStatus
from server.live import LiveHub
from server.messages import EventMessage, PoseMessage
from server.testing import FakeLocalizer, ServerThread, fake_app

pytestmark = pytest.mark.usefixtures("database")  # SQLite and PostgreSQL: tests/server/conftest.py

POSE_FIELDS = CSV_COLUMNS  # the CSV fields every streamed pose carries


class AnchorsOnItsNthFrame(FakeLocalizer):
    """FakeLocalizer anchoring on the ``n``-th frame it is given, whatever that frame's number:
    a live source drops frames, so on a loaded machine the first frame the localizer sees may
    already be past a fixed frame number, and no unanchored pose would come before the anchor."""

    def __init__(self, rig=None, floor=None, *, n: int):
        super().__init__(rig, floor, anchor_at=10**9)  # unanchored until the n-th frame
        self.n = n

    def process(self, image, *, t: float, frame: int):
        if self.calls == self.n - 1:
            self.anchor_at = frame
        return super().process(image, t=t, frame=frame)


def start(client, source, rig_floor) -> int:
    rig, floor = rig_floor
    response = client.post("/api/runs", json={"source": source, "rig": rig, "floor": floor})
    assert response.status_code == 201, response.text
    return response.json()["id"]


def apply_reanchor(pose: dict, correction: SE2) -> dict:
    """What a client does with a pose it kept when a reanchor message comes (docs/server.md)."""
    x_m, y_m = correction.apply([[pose["x_m"], pose["y_m"]]])[0]
    quarter_turned = round(correction.angle_deg / 90.0) % 2 == 1  # the axes' sigmas swap
    sigmas = ("sigma_y_mm", "sigma_x_mm") if quarter_turned else ("sigma_x_mm", "sigma_y_mm")
    return {
        **pose,
        "x_m": x_m,
        "y_m": y_m,
        "theta_deg": wrap_deg(pose["theta_deg"] + correction.angle_deg),
        "anchored": True,
        "sigma_x_mm": pose[sigmas[0]],
        "sigma_y_mm": pose[sigmas[1]],
    }


def test_every_streamed_pose_is_in_the_history_with_the_same_values(tmp_path, rig_floor):
    # The 16th frame the localizer handles anchors (its number is >= 15; frames may be dropped).
    app = fake_app(tmp_path / "data", localizer_factory=AnchorsOnItsNthFrame.factory(n=16))
    with TestClient(app) as client:
        streamed, reanchor = [], None
        # Listening before the run starts (no run yet: the stream follows the next one) sees it all.
        with client.websocket_connect("/ws/poses") as ws:
            run_id = start(client, "fakelive:0:100", rig_floor)
            first = ws.receive_json()
            assert (
                first["type"] == "run"
                and first["run_id"] == run_id
                and first["status"] == "running"
            )
            while len(streamed) < 40:
                message = ws.receive_json()
                assert message["run_id"] == run_id
                if message["type"] == "pose":
                    assert set(POSE_FIELDS) <= set(message)
                    streamed.append(message)
                elif message["type"] == "reanchor":
                    reanchor = message
        client.post(f"/api/runs/{run_id}/stop")
        assert reanchor is not None and reanchor["frame"] >= 15  # (a live source may drop frames)
        assert any(not p["anchored"] for p in streamed) and streamed[-1]["anchored"]
        assert [p["anchored"] for p in streamed[:16]] == [False] * 15 + [True]
        assert reanchor["frame"] == streamed[15]["frame"]
        correction = SE2(tuple(reanchor["translation_m"]), reanchor["angle_deg"])
        stored_poses = client.get(f"/api/runs/{run_id}/poses", params={"limit": 100_000}).json()
        history = {p["frame"]: p for p in stored_poses["data"]}
        frames = [p["frame"] for p in streamed]
        assert frames == sorted(frames) and len(set(frames)) == len(frames)
        for pose in streamed:
            expected = apply_reanchor(pose, correction) if not pose["anchored"] else pose
            stored = history[pose["frame"]]
            for field in POSE_FIELDS:
                if isinstance(expected[field], float):
                    assert stored[field] == pytest.approx(expected[field], abs=1e-9), field
                elif field not in ("square_i", "square_j") or pose["anchored"]:
                    assert stored[field] == expected[field], field


def test_without_run_the_stream_follows_the_newest_running_run(tmp_path, rig_floor):
    with TestClient(fake_app(tmp_path / "data")) as client:
        old = start(client, "fake:3", rig_floor)
        newest = start(client, "fakelive:0:100", rig_floor)
        with client.websocket_connect("/ws/poses") as ws:
            first = ws.receive_json()
            assert first["type"] == "run" and first["run_id"] == newest
            for _ in range(5):
                message = ws.receive_json()
                assert message["run_id"] == newest and message["run_id"] != old
        client.post(f"/api/runs/{newest}/stop")


def test_unknown_run_stream_is_refused(tmp_path):
    with (
        TestClient(fake_app(tmp_path / "data")) as client,
        pytest.raises(WebSocketDisconnect) as refused,
        client.websocket_connect("/ws/poses?run=99") as ws,
    ):
        ws.receive_json()
    assert refused.value.code == 1008 and refused.value.reason == "no run 99"


def test_hub_drops_the_oldest_messages_of_a_slow_client_only():
    async def scenario():
        hub = LiveHub(queue_size=8)
        hub.bind(asyncio.get_running_loop())
        fast, slow = hub.subscribe(run_id=1), hub.subscribe(run_id=1)
        other = hub.subscribe(run_id=2)
        received = []

        async def consume():
            while len(received) < 200:
                received.append(json.loads(await fast.get())["frame"])

        consumer = asyncio.create_task(consume())

        def publish():  # a worker thread at 2 kHz
            for k in range(200):
                hub.publish(PoseMessage(1, Pose(k, k / 2000, 0.0, 0.0, 0.0, PoseStatus.TRACKED)))
                time.sleep(0.0005)

        await asyncio.to_thread(publish)
        await asyncio.wait_for(consumer, 10)
        slow_frames = [json.loads(await slow.get())["frame"] for _ in range(len(slow.queue))]
        return received, slow_frames, slow.dropped, len(other.queue), fast.dropped

    received, slow_frames, slow_dropped, other_queued, fast_dropped = asyncio.run(scenario())
    assert received == list(range(200)) and fast_dropped == 0
    assert slow_frames == list(range(192, 200)) and slow_dropped == 192
    assert other_queued == 0


def _stalled_websocket(port: int, path: str) -> socket.socket:
    """A WebSocket client that completes the handshake and then never reads (tiny receive buffer)."""
    sock = socket.socket()
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 2048)
    sock.connect(("127.0.0.1", port))
    sock.sendall(
        (
            f"GET {path} HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
            "Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\nSec-WebSocket-Version: 13\r\n\r\n"
        ).encode()
    )
    response = b""
    while b"\r\n\r\n" not in response:
        response += sock.recv(1)
    assert b" 101 " in response.split(b"\r\n")[0], response
    return sock


def test_a_stalled_websocket_client_does_not_slow_a_fast_one(tmp_path, rig_floor):
    from websockets.sync.client import connect

    app = fake_app(tmp_path / "data", ws_queue_size=64)
    server = ServerThread(app)
    with server as url:
        import httpx

        rig, floor = rig_floor
        run_id = httpx.post(
            f"{url}/api/runs", json={"source": "fakelive:0:200", "rig": rig, "floor": floor}
        ).json()["id"]
        stalled = _stalled_websocket(server.port, f"/ws/poses?run={run_id}")
        frames = []
        with connect(f"ws://127.0.0.1:{server.port}/ws/poses?run={run_id}") as fast:
            fast.recv(timeout=10)  # the run message
            while len(frames) < 600:  # 3 s of poses at 200 Hz
                message = json.loads(fast.recv(timeout=10))
                if message["type"] == "pose":
                    frames.append(message["frame"])
            queued = [len(s.queue) for s in app.state.hub._subscribers]
        httpx.post(f"{url}/api/runs/{run_id}/stop")
        stalled.close()
        window = {"start": frames[0] / 200, "end": frames[-1] / 200, "limit": 100_000}
        stored = [
            p["frame"]
            for p in httpx.get(f"{url}/api/runs/{run_id}/poses", params=window).json()["data"]
        ]
    assert frames == stored  # the fast client got every pose the run made meanwhile
    # The stalled client's backlog stays bounded on the server (the kernel's socket buffers absorb
    # the first few MB, so its drops show only in longer runs: see the hub test above and the bench).
    assert len(queued) == 2 and max(queued) <= 64


def test_listeners_share_each_typed_message_and_a_failing_one_is_removed():
    from server.live import Broadcaster

    broadcaster = Broadcaster(LiveHub())  # an unbound hub sends nothing
    received, failures = [], []

    def failing(message):
        failures.append(message)
        raise RuntimeError("a broken listener")

    broadcaster.add_listener(failing)
    remove = broadcaster.add_listener(received.append)
    first = PoseMessage(3, Pose(0, 0.0, 1.0, 2.0, 3.0, PoseStatus.MEASURED))
    second = EventMessage(3, "disconnected", "camera:0 stopped delivering frames", 0)
    broadcaster.publish(first)
    broadcaster.publish(second)
    assert received == [first, second] and received[0] is first
    assert failures == [first]  # removed after it failed; the others still got everything
    assert first.text is first.text  # one JSON text per message, shared
    remove()
    broadcaster.publish(first)
    assert len(received) == 2


def test_the_viser_buffer_keeps_live_poses_and_forgets_revised_ones():
    from groundgazer.geometry import SE2
    from server.messages import ReanchorMessage, RunMessage
    from server.viser.data import LiveBuffer

    buffer = LiveBuffer()
    poses = [Pose(k, k / 10, 0.1 * k, 0.0, 0.0, PoseStatus.TRACKED, k >= 3) for k in range(6)]
    for pose in poses:
        buffer(PoseMessage(7, pose))
    buffer(RunMessage(7, "running", None))
    assert buffer.since(7, -1) == (poses, True)
    buffer(ReanchorMessage(7, 3, SE2((1.0, 0.0), 90.0)))
    assert buffer.since(7, -1) == (poses[3:], False) and buffer.revision(7) == 1
    assert buffer.since(8, -1) == ([], False)
