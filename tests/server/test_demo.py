"""``groundgazer demo`` on a fresh data dir, as a user runs it: a real uvicorn on a free port.

The page at / loads, live poses arrive over the WebSocket, and the same poses come back
from /api/runs/{id}/poses.  (Small simulated frames through GG_SIM_OVERRIDES keep it short.)
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time

import httpx
import pytest

from server.testing import free_port


@pytest.mark.slow
def test_demo_serves_the_dashboard_and_streams_poses_that_are_stored(tmp_path):
    from websockets.sync.client import connect

    port, viser_port = free_port(), free_port()
    env = {
        **os.environ,
        "GG_SIM_OVERRIDES": json.dumps({"image_size": [640, 400], "supersampling": 2}),
        "GG_POSE_FLUSH_INTERVAL_S": "0.1",
        "OMP_NUM_THREADS": "1",
    }
    command = [
        sys.executable,
        "-m",
        "groundgazer",
        "demo",
        "--port",
        str(port),
        "--viser-port",
        str(viser_port),
        "--data-dir",
        str(tmp_path / "fresh"),
        "--frames",
        "8",
    ]
    process = subprocess.Popen(
        command, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True
    )
    url = f"http://127.0.0.1:{port}"
    try:
        banner = process.stdout.readline()
        assert f"open {url}/" in banner
        deadline = time.monotonic() + 90
        while True:
            try:
                if httpx.get(f"{url}/health", timeout=2).json()["runs_active"] == 1:
                    break
            except httpx.TransportError:
                pass
            assert process.poll() is None and time.monotonic() < deadline, (
                "the demo did not come up"
            )
            time.sleep(0.2)
        page = httpx.get(f"{url}/")
        assert page.status_code == 200 and "<html" in page.text.lower()
        run = httpx.get(f"{url}/api/runs").json()["data"][0]
        assert run["source"] == "sim" and run["status"] == "running"
        streamed = []
        with connect(f"ws://127.0.0.1:{port}/ws/poses") as ws:  # no run: the newest running run
            while len(streamed) < 10:
                message = json.loads(ws.recv(timeout=60))
                if message["type"] == "pose":
                    streamed.append(message)
        time.sleep(0.5)  # two flush intervals
        stored = httpx.get(f"{url}/api/runs/{run['id']}/poses", params={"limit": 10_000}).json()[
            "data"
        ]
        by_frame = {p["frame"]: p for p in stored}
        for pose in streamed:
            assert pose["run_id"] == run["id"]
            if pose["anchored"]:
                assert {k: by_frame[pose["frame"]][k] for k in by_frame[pose["frame"]]} == {
                    k: pose[k] for k in by_frame[pose["frame"]]
                }
        assert any(p["x_m"] is not None for p in streamed)
    finally:
        process.terminate()  # SIGTERM: uvicorn shuts down cleanly
        output = process.communicate(timeout=60)[0]
    # uvicorn re-raises the SIGTERM it handled, after a clean shutdown
    assert process.returncode in (0, -15), output
    assert "run 1 stopped" in output and "Application shutdown complete" in output
