"""A simulated drive end to end with the real simulator and localizer (small frames, few of them):
every streamed pose is in the history with the same values, and the poses follow the truth."""

from __future__ import annotations

import pytest
from fastapi.testclient import TestClient

from groundgazer.poses import read_poses_csv
from server.app import create_app
from server.settings import Settings

pytestmark = pytest.mark.usefixtures("database")  # SQLite and PostgreSQL: tests/server/conftest.py

SMALL_SIM = {"image_size": [640, 400], "supersampling": 2}
FRAMES = 10


@pytest.fixture(scope="module")
def sim_run(tmp_path_factory):
    data = tmp_path_factory.mktemp("sim") / "data"
    settings = Settings(
        data_dir=data,
        viser_enabled=False,
        sim_frames=FRAMES,
        sim_overrides=SMALL_SIM,
        keep_every_n_frames=4,
        pose_flush_interval_s=0.1,
    )
    with TestClient(create_app(settings)) as client:
        run = client.post("/api/runs", json={"source": "sim", "name": "sim e2e"}).json()
        streamed = []
        with client.websocket_connect(f"/ws/poses?run={run['id']}") as ws:
            while len(streamed) < FRAMES + 4:  # past the end of the drive: it loops
                message = ws.receive_json()
                if message["type"] == "pose":
                    streamed.append(message)
        live_jpeg = client.get(f"/api/runs/{run['id']}/live.jpg")
        stopped = client.post(f"/api/runs/{run['id']}/stop").json()
        history = client.get(f"/api/runs/{run['id']}/poses", params={"limit": 1000}).json()
        yield client, run, streamed, stopped, history, data, live_jpeg


def test_streamed_poses_are_stored_with_the_same_values(sim_run):
    _, run, streamed, stopped, history, _, _ = sim_run
    assert stopped["status"] == "stopped" and history["count"] == stopped["frames"] >= len(streamed)
    stored = {p["frame"]: p for p in history["data"]}
    for pose in streamed:
        assert pose["run_id"] == run["id"]
        row = stored[pose["frame"]]
        if pose["anchored"]:  # unanchored ones were revised later (a 'reanchor' message says how)
            assert {k: row[k] for k in row} == {k: pose[k] for k in row}


def test_poses_follow_the_simulators_truth(sim_run):
    _, run, _, _, history, data, _ = sim_run
    truth = read_poses_csv(data / "runs" / str(run["id"]) / "ground_truth.csv")
    assert len(truth) == FRAMES
    # (predicted poses extrapolate over frames dropped while the machine was busy: not compared)
    measured = [
        p for p in history["data"] if p["status"] in ("measured", "tracked") and p["anchored"]
    ]
    assert len(measured) >= FRAMES // 2
    # The localizer's accuracy is measured by its own benchmark; here: the stored poses are the
    # drive's (within 2 cm on these small 640x400 frames), lap after lap.
    for pose in measured:
        true = truth[pose["frame"] % FRAMES]
        assert abs(pose["x_m"] - true.x_m) < 0.02 and abs(pose["y_m"] - true.y_m) < 0.02


def test_the_sim_run_keeps_its_rig_floor_and_frames(sim_run):
    client, run, _, stopped, _, data, live_jpeg = sim_run
    run_dir = data / "runs" / str(run["id"])
    assert (run_dir / "rig.yaml").is_file() and (run_dir / "floor.yaml").is_file()
    frames = client.get(f"/api/runs/{run['id']}/frames").json()["data"]
    assert frames[0]["frame"] == 0 and (frames[0]["width"], frames[0]["height"]) == (640, 400)
    assert (
        client.get(f"/api/runs/{run['id']}/frames/4.jpg", params={"view": "topdown"}).status_code
        == 200
    )
    # the live frame with the detection overlay, downscaled for the dashboard
    assert live_jpeg.status_code == 200 and live_jpeg.headers["content-type"] == "image/jpeg"
    assert live_jpeg.content[:3] == b"\xff\xd8\xff"
    # the drive's frames were rendered once into the cache and replayed from there
    cached = list((data / "sim-cache").glob("*/*.jpg"))
    assert len(cached) == FRAMES
