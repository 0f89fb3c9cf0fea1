"""Reopening the data dir: earlier runs and their poses are there; a run killed with the server
is marked interrupted and keeps what was written before the crash."""

from __future__ import annotations

import os
import signal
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


def test_a_killed_server_loses_at_most_the_last_second(tmp_path):
    rig, floor = write_rig_and_floor(tmp_path / "inputs")
    data, port = tmp_path / "data", free_port()
    process = subprocess.Popen([sys.executable, "-c", SERVER_SCRIPT, str(data), str(port)])
    try:
        url = f"http://127.0.0.1:{port}"
        deadline = time.monotonic() + 60
        while True:
            try:
                httpx.get(f"{url}/health", timeout=1)
                break
            except httpx.TransportError:
                if time.monotonic() > deadline or process.poll() is not None:
                    raise
                time.sleep(0.1)
        run_id = httpx.post(
            f"{url}/api/runs", json={"source": "fakelive:0:50", "rig": rig, "floor": floor}
        ).json()["id"]
        time.sleep(2.0)
        frames_before_kill = httpx.get(f"{url}/api/runs/{run_id}").json()["frames"]
        os.kill(process.pid, signal.SIGKILL)
        process.wait(10)
    finally:
        if process.poll() is None:
            process.kill()
    with TestClient(fake_app(data)) as client:
        run = client.get(f"/api/runs/{run_id}").json()
        assert run["status"] == "interrupted"
        stored = client.get(f"/api/runs/{run_id}/poses").json()["count"]
        assert stored >= frames_before_kill - 50  # at most one second of poses at 50 frames/s
        assert stored > 0
