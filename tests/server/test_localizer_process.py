"""Each run's localizer in a process of its own: frames flow there and results come back as
before, a killed localizer is a run event (a new process, or after three deaths a failed run),
and no run, stop, delete or shutdown leaves a process behind.

The localizers here are the fakes of server.testing run through ``LocalizerProcess``, so the
process boundary is the real one while the vision costs nothing.  (SQLite only: the process
boundary does not depend on the database.)
"""

from __future__ import annotations

import functools
import os
import signal
import subprocess
import sys
import textwrap
import time
from dataclasses import replace
from pathlib import Path

import cv2
import httpx
import numpy as np
import pytest
from fastapi.testclient import TestClient

from groundgazer.sources import SourceFrame
from server.localizer_process import LocalizerDied, LocalizerProcess
from server.runner import process_localizer_factory
from server.testing import (
    DiesOnFrame,
    FakeLocalizer,
    PidFileLocalizer,
    fake_app,
    fake_image,
    fake_pose,
    free_port,
    small_rig,
    wait_for_status,
    wait_until,
    write_rig_and_floor,
)


def process_gone(pid: int) -> bool:
    """True once ``pid`` is no process (or only a zombie nobody will reap: counted as there)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    return False


def start(client: TestClient, source: str, rig_floor: tuple[str, str]) -> int:
    rig, floor = rig_floor
    response = client.post("/api/runs", json={"source": source, "rig": rig, "floor": floor})
    assert response.status_code == 201, response.text
    return response.json()["id"]


def localizer_pid(client: TestClient, run_id: int) -> int:
    active = client.app.state.manager.active(run_id)  # type: ignore[attr-defined]
    assert active is not None, f"run {run_id} is not active"
    pid = active.localizer.pid
    assert pid is not None
    return pid


def events(client: TestClient, run_id: int, kind: str) -> list[dict]:
    data = client.get(f"/api/runs/{run_id}/events").json()["data"]
    return [event for event in data if event["kind"] == kind]


@pytest.fixture
def rig_floor(tmp_path: Path) -> tuple[str, str]:
    return write_rig_and_floor(tmp_path / "inputs")


def test_a_runs_localizer_works_in_another_process_and_its_poses_are_stored_as_before(
    tmp_path: Path, rig_floor
):
    pid_dir = tmp_path / "pids"
    pid_dir.mkdir()
    factory = process_localizer_factory(functools.partial(PidFileLocalizer, pid_dir=pid_dir))
    with TestClient(fake_app(tmp_path / "data", localizer_factory=factory)) as client:
        run_id = start(client, "fake:12:unreadable=4", rig_floor)
        run = wait_for_status(client, run_id, timeout_s=60)
        poses = client.get(f"/api/runs/{run_id}/poses").json()["data"]
    assert run["status"] == "finished", run
    built_in = [int(p.name) for p in pid_dir.iterdir()]
    assert len(built_in) == 1 and built_in[0] != os.getpid()  # one process, not the server
    assert (run["frames"], run["poses"], run["unreadable"]) == (12, 11, 1)
    for pose in poses:
        k = pose["frame"]
        if k == 4:
            assert pose["status"] == "unreadable" and pose["x_m"] is None
            continue
        expected = fake_pose(k, k / 10)
        assert (pose["x_m"], pose["y_m"], pose["status"]) == (
            expected.x_m,
            expected.y_m,
            "measured",
        )
        # the frame's pixels crossed through shared memory: the child saw the same image
        assert pose["sigma_theta_deg"] == pytest.approx(float(fake_image(k).mean()))
    assert wait_until(lambda: process_gone(built_in[0]), timeout_s=10, what="the child to end")


def test_frames_with_only_their_encoded_bytes_are_decoded_in_the_child(tmp_path: Path):
    pid_dir = tmp_path / "pids"
    pid_dir.mkdir()
    image = fake_image(7)
    ok, png = cv2.imencode(".png", image)
    assert ok
    localizer = LocalizerProcess(PidFileLocalizer(pid_dir=pid_dir), small_rig())
    try:
        from_bytes = localizer.localize(SourceFrame(7, 0.7, None, encoded=png.tobytes()))
        from_pixels = localizer.localize(SourceFrame(8, 0.8, image))
        unreadable = localizer.localize(SourceFrame(9, 0.9, None, "gone"))
    finally:
        localizer.close()
    assert from_bytes.pose.sigma_theta_deg == pytest.approx(float(image.mean()))
    assert from_pixels.pose.sigma_theta_deg == pytest.approx(float(image.mean()))
    assert unreadable.pose.status == "unreadable"


def png_bytes(index: int) -> bytes:
    ok, png = cv2.imencode(".png", fake_image(index))  # lossless: the child sees these pixels
    assert ok
    return png.tobytes()


def cut_after_header(jpeg: bytes) -> bytes:
    """A JPEG whose header (size, tables) is fine and whose scan is missing: it cannot decode."""
    return jpeg[: jpeg.index(b"\xff\xda")]


def undecodable(jpeg: bytes) -> bytes:
    """A whole JPEG (header, scan, end marker) that cannot decode: its first component names a
    quantization table (3) that the file does not define."""
    at = jpeg.index(b"\xff\xc0") + 2 + 2 + 1 + 2 + 2 + 1  # SOF0: length, P, Y, X, Nf
    broken = bytearray(jpeg)
    broken[at + 2] = 3  # component 1: C, H/V, Tq
    assert cv2.imdecode(np.frombuffer(bytes(broken), np.uint8), cv2.IMREAD_COLOR) is None
    return bytes(broken)


def test_a_frame_decoded_ahead_is_the_frame_localized(tmp_path: Path):
    # The reader thread's prefetch starts the decode in the child; the frame's localize then
    # uses those pixels (the fake puts their mean into sigma_theta_deg).  A prefetched frame
    # that is never localized (dropped) costs nothing later, and bytes that do not decode are
    # an unreadable frame, prefetched or not.
    pid_dir = tmp_path / "pids"
    pid_dir.mkdir()
    localizer = LocalizerProcess(PidFileLocalizer(pid_dir=pid_dir), small_rig())
    frames = [SourceFrame(k, k / 10, None, encoded=png_bytes(k)) for k in range(4)]
    corrupt = cv2.imencode(".jpg", fake_image(5))[1].tobytes()
    broken = SourceFrame(5, 0.5, None, encoded=cut_after_header(corrupt))
    try:
        localizer.localize(SourceFrame(9, 0.0, fake_image(9)))  # (ready: prefetch needs it)
        for frame in frames:
            localizer.prefetch(frame)
        results = [localizer.localize(frame) for frame in (frames[1], frames[3])]  # 0, 2 dropped
        localizer.prefetch(broken)
        broken_ahead = localizer.localize(broken)
        broken_inline = localizer.localize(replace(broken, index=6))
    finally:
        localizer.close()
    means = [result.pose.sigma_theta_deg for result in results]
    assert means == [pytest.approx(float(fake_image(k).mean())) for k in (1, 3)]
    assert broken_ahead.pose.status == broken_inline.pose.status == "unreadable"


def test_a_pushed_frame_corrupt_after_its_header_is_an_unreadable_frame_with_a_reason(
    tmp_path: Path, rig_floor
):
    # The push route reads only the header and the end marker (202); the run's localizer
    # process finds the data does not decode: an unreadable pose row, counted, one 'unreadable' event saying why, and
    # the frames around it get their poses on the WebSocket as before.
    pid_dir = tmp_path / "pids"
    pid_dir.mkdir()
    factory = process_localizer_factory(functools.partial(PidFileLocalizer, pid_dir=pid_dir))
    good = cv2.imencode(".jpg", fake_image(0))[1].tobytes()
    with TestClient(fake_app(tmp_path / "data", localizer_factory=factory)) as client:
        run_id = start(client, "push", rig_floor)
        with client.websocket_connect(f"/ws/poses?run={run_id}") as ws:
            bodies = [good, undecodable(good), png_bytes(2), undecodable(good)]
            statuses: dict[int, dict] = {}
            for body in bodies:
                response = client.post(f"/api/push/{run_id}/frames", content=body)
                assert response.status_code == 202, response.text
                frame = response.json()["frame"]
                while frame not in statuses:  # one frame at a time: none is dropped
                    message = ws.receive_json()
                    if message["type"] == "pose":
                        statuses[message["frame"]] = message
        live_jpeg = client.get(f"/api/runs/{run_id}/live.jpg")
        run = client.post(f"/api/runs/{run_id}/stop").json()
        poses = client.get(f"/api/runs/{run_id}/poses").json()["data"]
        unreadable_events = events(client, run_id, "unreadable")
    assert [statuses[k]["status"] for k in (1, 3)] == ["unreadable", "unreadable"]
    assert statuses[0]["x_m"] is not None and statuses[2]["x_m"] is not None
    assert statuses[2]["sigma_theta_deg"] == pytest.approx(float(fake_image(2).mean()))
    assert (run["frames"], run["poses"], run["unreadable"], run["dropped"]) == (4, 2, 2, 0)
    assert [p["status"] for p in poses][1::2] == ["unreadable", "unreadable"]
    assert len(unreadable_events) == 1 and unreadable_events[0]["frame"] == 1
    assert "does not decode" in unreadable_events[0]["message"]
    # live.jpg decodes the newest readable frame (the server itself decoded none of them)
    assert live_jpeg.status_code == 200 and live_jpeg.content[:2] == b"\xff\xd8"


def test_kill_9_of_a_runs_localizer_is_an_event_and_a_new_process_takes_over(
    tmp_path: Path, rig_floor
):
    factory = process_localizer_factory(FakeLocalizer)
    with TestClient(fake_app(tmp_path / "data", localizer_factory=factory)) as client:
        run_id = start(client, "fakelive:0:20", rig_floor)
        wait_until(
            lambda: client.get(f"/api/runs/{run_id}").json()["poses"] >= 3,
            timeout_s=60,
            what="first poses",
        )
        first_pid = localizer_pid(client, run_id)
        os.kill(first_pid, signal.SIGKILL)
        died = wait_until(
            lambda: events(client, run_id, "localizer_died"), timeout_s=20, what="the event"
        )
        assert f"localizer process {first_pid} was killed by SIGKILL" in died[0]["message"]
        assert "a new localizer process starts" in died[0]["message"]
        poses_then = client.get(f"/api/runs/{run_id}").json()["poses"]
        wait_until(
            lambda: client.get(f"/api/runs/{run_id}").json()["poses"] >= poses_then + 3,
            timeout_s=60,
            what="poses from the new process",
        )
        second_pid = localizer_pid(client, run_id)
        assert second_pid != first_pid
        assert client.get(f"/api/runs/{run_id}").json()["status"] == "running"
        stopped = client.post(f"/api/runs/{run_id}/stop").json()
    assert stopped["status"] == "stopped"
    assert process_gone(first_pid) and process_gone(second_pid)


def test_a_localizer_that_keeps_dying_fails_the_run_with_the_reason(tmp_path: Path, rig_floor):
    factory = process_localizer_factory(functools.partial(DiesOnFrame, die_at=3))
    with TestClient(fake_app(tmp_path / "data", localizer_factory=factory)) as client:
        run_id = start(client, "fake:10", rig_floor)
        run = wait_for_status(client, run_id, timeout_s=120)
        died = events(client, run_id, "localizer_died")
        poses = client.get(f"/api/runs/{run_id}/poses").json()["data"]
    assert run["status"] == "failed"
    assert "killed by SIGKILL" in run["error"]
    assert len(died) == 3 and "the run ends" in died[-1]["message"]
    # frames 0-2 localized; 3 and 4 cost a process each (stored lost); 5 the third: the end
    assert [p["status"] for p in poses] == ["measured"] * 3 + ["lost"] * 2


def test_stop_delete_and_shutdown_leave_no_localizer_process(tmp_path: Path, rig_floor):
    factory = process_localizer_factory(FakeLocalizer)
    with TestClient(fake_app(tmp_path / "data", localizer_factory=factory)) as client:
        runs = [start(client, "fakelive:0:20", rig_floor) for _ in range(3)]
        for run_id in runs:
            wait_until(
                lambda run_id=run_id: client.get(f"/api/runs/{run_id}").json()["poses"] >= 2,
                timeout_s=60,
                what=f"run {run_id} poses",
            )
        pids = [localizer_pid(client, run_id) for run_id in runs]
        assert len(set(pids)) == 3 and os.getpid() not in pids
        assert client.post(f"/api/runs/{runs[0]}/stop").status_code == 200
        assert process_gone(pids[0])
        assert client.delete(f"/api/runs/{runs[1]}").status_code == 204
        assert process_gone(pids[1])
        assert not process_gone(pids[2])
    # the server shut down with the third run still running
    assert process_gone(pids[2])


class SpinningLocalizer(FakeLocalizer):
    """A FakeLocalizer that holds its interpreter for ``spin_s`` per frame (pure Python, the
    GIL held), as a busy localizer does between its OpenCV calls."""

    def __init__(self, rig=None, floor=None, *, spin_s: float):
        super().__init__(rig, floor)
        self.spin_s = spin_s

    def process(self, image, *, t: float, frame: int):
        until = time.thread_time() + self.spin_s
        while time.thread_time() < until:
            pass
        return super().process(image, t=t, frame=frame)


def test_two_busy_runs_both_progress_and_the_server_answers(tmp_path: Path, rig_floor):
    factory = process_localizer_factory(functools.partial(SpinningLocalizer, spin_s=0.05))
    with TestClient(fake_app(tmp_path / "data", localizer_factory=factory)) as client:
        runs = [start(client, "fakelive:0:30", rig_floor) for _ in range(2)]
        for run_id in runs:
            wait_until(
                lambda run_id=run_id: client.get(f"/api/runs/{run_id}").json()["poses"] >= 10,
                timeout_s=90,
                what=f"run {run_id} poses",
            )
        assert client.get("/health").json()["runs_active"] == 2
        counts = [client.get(f"/api/runs/{run_id}").json()["poses"] for run_id in runs]
        wait_until(
            lambda: all(
                client.get(f"/api/runs/{run_id}").json()["poses"] > count
                for run_id, count in zip(runs, counts, strict=True)
            ),
            timeout_s=60,
            what="both runs to go on",
        )
        assert len({localizer_pid(client, run_id) for run_id in runs}) == 2


def test_a_closed_localizer_process_refuses_frames_with_the_reason():
    localizer = LocalizerProcess(FakeLocalizer(), small_rig())
    pid = localizer.pid
    localizer.close()
    assert pid is not None and process_gone(pid)
    with pytest.raises(LocalizerDied, match="closed"):
        localizer.localize(SourceFrame(0, 0.0, fake_image(0)))


SERVER_SCRIPT = textwrap.dedent(
    """
    import sys, uvicorn
    from server.runner import process_localizer_factory
    from server.testing import FakeLocalizer, fake_app
    app = fake_app(sys.argv[1], localizer_factory=process_localizer_factory(FakeLocalizer))
    uvicorn.run(app, host="127.0.0.1", port=int(sys.argv[2]), log_level="warning")
    """
)


def descendants(pid: int) -> list[int]:
    """Processes whose parent is ``pid``, and theirs (from /proc)."""
    direct = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            parent = int((entry / "stat").read_text().rsplit(")", 1)[1].split()[1])
        except (OSError, IndexError, ValueError):
            continue
        if parent == pid:
            direct.append(int(entry.name))
    return direct + [grandchild for child in direct for grandchild in descendants(child)]


def test_a_server_killed_with_sigkill_leaves_no_localizer_process(tmp_path: Path, rig_floor):
    port = free_port()
    url = f"http://127.0.0.1:{port}"
    server = subprocess.Popen(
        [sys.executable, "-c", SERVER_SCRIPT, str(tmp_path / "data"), str(port)]
    )
    try:
        wait_until(lambda: _answers(f"{url}/health"), timeout_s=60, what="the server")
        rig, floor = rig_floor
        run_id = httpx.post(
            f"{url}/api/runs", json={"source": "fakelive:0:20", "rig": rig, "floor": floor}
        ).json()["id"]
        wait_until(
            lambda: httpx.get(f"{url}/api/runs/{run_id}").json()["poses"] >= 3,
            timeout_s=60,
            what="poses",
        )
        left = descendants(server.pid)
        assert left  # the fork server, the localizer process (and multiprocessing's tracker)
        server.send_signal(signal.SIGKILL)
        server.wait(10)
    finally:
        if server.poll() is None:
            server.kill()
    wait_until(lambda: all(process_gone(pid) for pid in left), timeout_s=20, what="no process left")


def _answers(url: str) -> bool:
    try:
        return httpx.get(url, timeout=1).status_code == 200
    except httpx.TransportError:
        return False
