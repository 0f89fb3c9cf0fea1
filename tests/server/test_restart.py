"""Reopening the data dir: earlier runs and their poses are there; a run killed with the server
is marked interrupted and keeps what was written before the crash."""

from __future__ import annotations

import os
import signal
import sqlite3
import subprocess
import sys
import textwrap
import time

import httpx
import pytest
from fastapi.testclient import TestClient
from sqlmodel import Session

from groundgazer.poses import Pose, PoseStatus
from server import crud
from server.db import create_db_engine, init_db
from server.settings import Settings
from server.testing import fake_app, free_port, wait_for_status, write_rig_and_floor

pytestmark = pytest.mark.usefixtures("database")  # SQLite and PostgreSQL: tests/server/conftest.py


def test_a_new_app_on_the_same_data_dir_shows_earlier_runs(tmp_path):
    rig, floor = write_rig_and_floor(tmp_path / "inputs")
    data = tmp_path / "data"
    with TestClient(fake_app(data)) as client:
        finished = client.post(
            "/api/runs", json={"source": "fake:30", "rig": rig, "floor": floor}
        ).json()["id"]
        wait_for_status(client, finished)
        live = client.post(
            "/api/runs", json={"source": "fakelive:0:50", "rig": rig, "floor": floor}
        ).json()["id"]
        time.sleep(0.3)
    # a clean shutdown stops the live run and writes every pose it made
    with TestClient(fake_app(data)) as client:
        runs = {r["id"]: r for r in client.get("/api/runs").json()["data"]}
        assert runs[finished]["status"] == "finished" and runs[live]["status"] == "stopped"
        assert client.get(f"/api/runs/{finished}/poses").json()["count"] == 30
        assert client.get(f"/api/runs/{live}/poses").json()["count"] == runs[live]["frames"] > 0
        # ids are never reused, even after deleting the newest run
        assert client.delete(f"/api/runs/{live}").status_code == 204
        again = client.post(
            "/api/runs", json={"source": "fake:1", "rig": rig, "floor": floor}
        ).json()["id"]
        assert again > live


def test_a_run_left_running_is_marked_interrupted(tmp_path):
    data = tmp_path / "data"
    engine = create_db_engine(Settings(data_dir=data).db_url)
    init_db(engine)
    with Session(engine) as session:  # what a crash leaves behind
        run_id = crud.create_run(session, source="camera:0", name="crashed").id
        crud.insert_poses(
            session,
            run_id=run_id,
            poses=[Pose(k, k * 0.1, 1.0, 2.0, 3.0, PoseStatus.MEASURED) for k in range(5)],
        )
    engine.dispose()
    with TestClient(fake_app(data)) as client:
        stored = client.get(f"/api/runs/{run_id}").json()
        assert (
            stored["status"] == "interrupted"
            and "stopped while this run was running" in stored["error"]
        )
        assert stored["stopped_at"] is not None
        assert client.get(f"/api/runs/{run_id}/poses").json()["count"] == 5
        assert [e["kind"] for e in client.get(f"/api/runs/{run_id}/events").json()["data"]] == [
            "interrupted"
        ]


SERVER_SCRIPT = textwrap.dedent(
    """
    import sys, uvicorn
    from server.testing import fake_app
    uvicorn.run(fake_app(sys.argv[1], pose_flush_interval_s=0.5), host="127.0.0.1", port=int(sys.argv[2]), log_level="warning")
    """
)


FLUSH_INTERVAL_S = 0.5
# A pose finished this long before the kill must be stored: the flush interval (the documented
# bound), plus what one flush takes to write and a loaded machine's scheduling.
STORED_AFTER_S = FLUSH_INTERVAL_S + 0.5
KILLS = 3


def start_server(data, port) -> subprocess.Popen:
    process = subprocess.Popen([sys.executable, "-c", SERVER_SCRIPT, str(data), str(port)])
    url = f"http://127.0.0.1:{port}"
    deadline = time.monotonic() + 60
    while True:
        try:
            httpx.get(f"{url}/health", timeout=1)
            return process
        except httpx.TransportError:
            if time.monotonic() > deadline or process.poll() is not None:
                process.kill()
                raise
            time.sleep(0.1)


def integrity(db_path) -> str:
    connection = sqlite3.connect(db_path)
    try:
        return connection.execute("PRAGMA integrity_check").fetchone()[0]
    finally:
        connection.close()


def test_kill_9_during_a_live_run_loses_no_pose_older_than_the_flush_interval(tmp_path):
    """Three times: a live run, kill -9 of the server, the database intact, the run
    ``interrupted`` with its event at the next start and every pose finished more than
    ``STORED_AFTER_S`` before the kill still there."""
    rig, floor = write_rig_and_floor(tmp_path / "inputs")
    data = tmp_path / "data"
    killed: list[tuple[int, int]] = []  # (run id, frames finished STORED_AFTER_S before the kill)
    for _ in range(KILLS):
        port = free_port()
        url = f"http://127.0.0.1:{port}"
        process = start_server(data, port)
        try:
            for run_id, must_have in killed[-1:]:  # the previous kill's run, seen by this server
                run = httpx.get(f"{url}/api/runs/{run_id}").json()
                assert run["status"] == "interrupted"
                stored = httpx.get(f"{url}/api/runs/{run_id}/poses?limit=1").json()["count"]
                assert stored >= must_have > 0
            run_id = httpx.post(
                f"{url}/api/runs", json={"source": "fakelive:0:50", "rig": rig, "floor": floor}
            ).json()["id"]
            samples: list[tuple[float, int]] = []  # (monotonic time, frames finished)
            until = time.monotonic() + 2.0
            while time.monotonic() < until:
                samples.append(
                    (time.monotonic(), httpx.get(f"{url}/api/runs/{run_id}").json()["frames"])
                )
                time.sleep(0.05)
            os.kill(process.pid, signal.SIGKILL)
            killed_at = time.monotonic()
            process.wait(10)
        finally:
            if process.poll() is None:
                process.kill()
        old_enough = [frames for at, frames in samples if at <= killed_at - STORED_AFTER_S]
        killed.append((run_id, max(old_enough)))
        assert integrity(data / "groundgazer.db") == "ok"
    with TestClient(fake_app(data)) as client:
        for run_id, must_have in killed:
            run = client.get(f"/api/runs/{run_id}").json()
            assert run["status"] == "interrupted" and run["stopped_at"] is not None
            events = client.get(f"/api/runs/{run_id}/events").json()["data"]
            assert [e["kind"] for e in events][0] == "started"
            assert events[-1]["kind"] == "interrupted"
            poses = client.get(f"/api/runs/{run_id}/poses", params={"limit": 100000}).json()
            assert poses["count"] >= must_have
            frames = [p["frame"] for p in poses["data"]]
            assert frames == sorted(set(frames))  # (live frames the localizer skipped leave gaps)
