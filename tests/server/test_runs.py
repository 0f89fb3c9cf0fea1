"""Runs end to end with the fake localizer: start, stream, store, query, export, stop, delete."""

from __future__ import annotations

import time

import pytest
from fastapi.testclient import TestClient

from groundgazer.geometry import wrap_deg
from server import crud
from server.app import create_app
from server.settings import Settings
from server.testing import (
    FAKE_CORRECTION,
    FakeSource,
    fake_app,
    fake_pose,
    fake_source_factory,
    wait_for_status,
)

pytestmark = pytest.mark.usefixtures("database")  # SQLite and PostgreSQL: tests/server/conftest.py


class BurstThenIdleSource(FakeSource):
    """A live source that delivers ``count`` frames at ``fps`` and then stays open without new
    frames (a camera whose picture stopped coming), so the run is active and its counts are still."""

    def frames(self):
        yield from super().frames()
        self._stop.wait()  # until the run is stopped (close)


def source_factory(spec: str, **kwargs):
    """``burst:N:HZ`` (BurstThenIdleSource), else the fake sources."""
    kind, _, rest = spec.partition(":")
    if kind == "burst":
        count, hz = rest.split(":")
        return BurstThenIdleSource(int(count), live=True, fps=float(hz))
    return fake_source_factory(spec, **kwargs)


def make_client(tmp_path, **settings) -> TestClient:
    """The fake app (``server.testing.fake_app``) with the ``burst:`` source as well."""
    return TestClient(fake_app(tmp_path / "data", source_factory=source_factory, **settings))


def wait_until(read, done, *, timeout=60.0, what="the condition"):
    """``read()`` again and again until ``done(value)``; that value (AssertionError after ``timeout`` s)."""
    deadline = time.monotonic() + timeout
    while True:
        value = read()
        if done(value):
            return value
        if time.monotonic() > deadline:
            raise AssertionError(f"{what} not reached after {timeout} s: {value}")
        time.sleep(0.05)


def start(client, source, rig_floor, **extra):
    rig, floor = rig_floor
    response = client.post(
        "/api/runs", json={"source": source, "rig": rig, "floor": floor, **extra}
    )
    assert response.status_code == 201, response.text
    return response.json()


def test_recorded_run_stores_one_pose_per_frame_and_finishes(tmp_path, rig_floor):
    with make_client(tmp_path) as client:
        run = start(client, "fake:25:unreadable=4", rig_floor, name="bench drive")
        assert run["status"] == "running" and run["name"] == "bench drive"
        done = wait_for_status(client, run["id"])
        assert done["status"] == "finished"
        assert (done["frames"], done["poses"], done["unreadable"]) == (25, 24, 1)

        page = client.get(f"/api/runs/{run['id']}/poses", params={"limit": 100}).json()
        assert page["count"] == 25
        frames = [p["frame"] for p in page["data"]]
        assert frames == list(range(25))
        row = page["data"][7]
        expected = fake_pose(7, 0.7)
        assert row["x_m"] == pytest.approx(expected.x_m) and row["theta_deg"] == pytest.approx(
            expected.theta_deg
        )
        assert row["status"] == "measured" and row["square_i"] == expected.square[0]
        assert page["data"][4]["status"] == "unreadable" and page["data"][4]["x_m"] is None

        listed = client.get("/api/runs").json()
        assert listed["count"] == 1 and listed["data"][0]["id"] == run["id"]
        # the run's inputs are copied into its folder
        run_dir = tmp_path / "data" / "runs" / str(run["id"])
        assert (run_dir / "rig.yaml").is_file() and (run_dir / "floor.yaml").is_file()


def test_pose_paging_and_time_ranges(tmp_path, rig_floor):
    with make_client(tmp_path) as client:
        run = start(client, "fake:50", rig_floor)
        wait_for_status(client, run["id"])
        url = f"/api/runs/{run['id']}/poses"
        window = client.get(url, params={"start": 1.0, "end": 2.0}).json()  # t = k / 10
        assert [p["frame"] for p in window["data"]] == list(range(10, 21))
        assert window["count"] == 11
        page = client.get(url, params={"start": 1.0, "limit": 5, "offset": 10}).json()
        assert [p["frame"] for p in page["data"]] == list(range(20, 25))
        assert page["count"] == 40
        assert client.get(url, params={"start": 99}).json() == {"data": [], "count": 0}


@pytest.mark.parametrize(
    ("params", "code"),
    [
        ({"start": "abc"}, 422),
        ({"start": 2.0, "end": 1.0}, 400),
        ({"limit": -1}, 422),
        ({"limit": 100_001}, 422),
        ({"offset": -5}, 422),
        ({"start": "nan"}, 422),
        ({"end": "inf"}, 422),
        ({"start": 1e300}, 422),
    ],
)
def test_malformed_pose_queries_are_refused_with_a_reason(tmp_path, rig_floor, params, code):
    with make_client(tmp_path) as client:
        run = start(client, "fake:3", rig_floor)
        wait_for_status(client, run["id"])
        response = client.get(f"/api/runs/{run['id']}/poses", params=params)
        assert response.status_code == code
        assert response.json()["detail"]


def test_unknown_run_is_404_everywhere(tmp_path):
    with make_client(tmp_path) as client:
        for method, url in [
            ("get", "/api/runs/42"),
            ("get", "/api/runs/42/poses"),
            ("get", "/api/runs/42/poses.csv"),
            ("get", "/api/runs/42/poses.tum"),
            ("get", "/api/runs/42/frames"),
            ("get", "/api/runs/42/frames/0.jpg"),
            ("get", "/api/runs/42/events"),
            ("get", "/api/runs/42/live.jpg"),
            ("post", "/api/runs/42/stop"),
            ("delete", "/api/runs/42"),
        ]:
            response = getattr(client, method)(url)
            assert response.status_code == 404, (url, response.text)
            assert "42" in response.json()["detail"]


def test_anchor_correction_revises_earlier_poses_and_is_announced(tmp_path, rig_floor):
    with make_client(tmp_path, anchor_at=5) as client:
        run = start(client, "fake:12", rig_floor)
        done = wait_for_status(client, run["id"])
        assert done["anchored_at_frame"] == 5
        poses = client.get(f"/api/runs/{run['id']}/poses").json()["data"]
        assert all(p["anchored"] for p in poses)
        for k in (0, 4):
            raw = fake_pose(k, k / 10)
            x_m, y_m = FAKE_CORRECTION.apply([[raw.x_m, raw.y_m]])[0]
            assert poses[k]["x_m"] == pytest.approx(x_m) and poses[k]["y_m"] == pytest.approx(y_m)
            assert poses[k]["theta_deg"] == pytest.approx(wrap_deg(raw.theta_deg + 90.0))
        assert poses[6]["x_m"] == pytest.approx(
            fake_pose(6, 0.6).x_m
        )  # after the anchor: untouched
        events = client.get(f"/api/runs/{run['id']}/events").json()["data"]
        assert [e["kind"] for e in events] == ["started", "reanchored", "finished"]


def test_stop_keeps_every_pose_and_delete_removes_files(tmp_path, rig_floor):
    with make_client(tmp_path) as client:
        run = start(client, "fakelive:0:50", rig_floor)
        wait_until(
            lambda: client.get(f"/api/runs/{run['id']}").json(),
            lambda r: r["frames"] >= 5,
            what="5 frames localized",
        )
        stopped = client.post(f"/api/runs/{run['id']}/stop").json()
        assert stopped["status"] == "stopped" and stopped["frames"] > 0
        assert client.get(f"/api/runs/{run['id']}/poses").json()["count"] == stopped["frames"]
        run_dir = tmp_path / "data" / "runs" / str(run["id"])
        assert run_dir.is_dir()
        assert client.delete(f"/api/runs/{run['id']}").status_code == 204
        assert not run_dir.exists()
        assert client.get(f"/api/runs/{run['id']}").status_code == 404
        assert client.get("/api/runs").json()["count"] == 0


def test_push_run_stats_carry_the_arrival_to_broadcast_percentiles(tmp_path, rig_floor):
    # Every pushed frame's time from its request to its pose's broadcast includes the fake
    # localizer's 50 ms of work, so all three percentiles are at least that, in order.
    import cv2

    from server.testing import fake_image

    with make_client(tmp_path, delay_s=0.05) as client:
        run = start(client, "push", rig_floor)
        url = f"/api/runs/{run['id']}"
        before = client.get(f"{url}/stats").json()
        assert before["arrival_to_broadcast_p50_ms"] is None  # no frame yet: nothing to show
        for k in range(4):
            data = cv2.imencode(".jpg", fake_image(k))[1].tobytes()
            response = client.post(f"/api/push/{run['id']}/frames", content=data, params={"t": k})
            assert response.status_code == 202
            time.sleep(0.12)  # more than the localizer's time: the frames do not queue
        done = wait_until(
            lambda: client.get(url).json(),
            lambda r: r["frames"] + r["dropped"] == 4,
            what="every pushed frame localized or dropped",
        )
        live = done["live"]
        percentiles = [live[f"arrival_to_broadcast_p{q}_ms"] for q in (50, 95, 99)]
        assert 50 <= percentiles[0] <= percentiles[1] <= percentiles[2]
        assert live["latency_ms"] >= 50  # the localizer's own time keeps its meaning
        assert client.get(f"{url}/stats").json()["arrival_to_broadcast_p99_ms"] >= 50
        client.post(f"{url}/stop")


def test_live_run_reports_stats_and_counts_drops(tmp_path, rig_floor):
    # A 20 frames/s localizer behind a burst of 200 frames at 200 frames/s: most are dropped.
    # Once the burst is through, the run is still active but its counters stand still, so the
    # run's counts and its live stats can be compared exactly (while frames keep coming, the
    # two are read a moment apart and a loaded machine lets drops happen in between).
    with make_client(tmp_path, delay_s=0.05) as client:
        run = start(client, "burst:200:200", rig_floor)
        url = f"/api/runs/{run['id']}"
        live = wait_until(  # the last frame is never dropped (nothing newer replaces it)
            lambda: client.get(url).json(),
            lambda r: (
                r["live"] is not None
                and r["frames"] + r["dropped"] == 200
                and r["live"]["last_frame"] == 199
            ),
            what="every frame of the burst localized or dropped",
        )
        assert live["status"] == "running"
        assert live["live"]["frames_per_s"] > 0 and live["live"]["latency_ms"] >= 50
        assert live["live"]["dropped"] > 0 and live["dropped"] == live["live"]["dropped"]
        stats = client.get(f"{url}/stats").json()
        assert stats["dropped"] == live["live"]["dropped"]
        assert client.get("/health").json()["runs_active"] == 1
        stopped = client.post(f"{url}/stop").json()
        assert (stopped["status"], stopped["dropped"], stopped["frames"]) == (
            "stopped",
            live["dropped"],
            live["frames"],
        )
        assert client.get(f"{url}/stats").status_code == 404


def test_crud_functions_work_without_http(tmp_path, rig_floor):
    with make_client(tmp_path) as client:
        run = start(client, "fake:30", rig_floor)
        wait_for_status(client, run["id"])
        engine = client.app.state.engine
        from sqlmodel import Session

        with Session(engine) as session:
            rows, count = crud.query_poses(session, crud.PoseQuery(run["id"], 0.5, 0.9))
            assert count == 5 and [r.frame for r in rows] == [5, 6, 7, 8, 9]
            assert crud.count_poses(session, run_id=run["id"]) == 30
            assert [
                p.frame for p in crud.iter_poses(session, crud.PoseQuery(run["id"]), batch=7)
            ] == list(range(30))


def test_camera_disconnects_are_recorded_as_run_events(tmp_path, rig_floor):
    with make_client(tmp_path) as client:
        run = start(client, "fakecam:5", rig_floor)
        deadline = time.monotonic() + 20
        while True:
            kinds = [e["kind"] for e in client.get(f"/api/runs/{run['id']}/events").json()["data"]]
            if "reconnected" in kinds or time.monotonic() > deadline:
                break
            time.sleep(0.05)
        with client.websocket_connect(f"/ws/poses?run={run['id']}") as ws:
            assert ws.receive_json()["type"] == "run"
            assert ws.receive_json()["type"] == "pose"  # frames flow again after the reconnect
        client.post(f"/api/runs/{run['id']}/stop")
        events = client.get(f"/api/runs/{run['id']}/events").json()["data"]
        assert [e["kind"] for e in events] == ["started", "disconnected", "reconnected", "stopped"]
        assert "camera:0" in events[1]["message"] and events[1]["frame"] is not None


def test_a_rig_without_topdown_calibration_is_refused_by_the_real_localizer(tmp_path):
    from dataclasses import replace

    from groundgazer.floor import default_floor, save_floor
    from groundgazer.rig import save_rig
    from server.testing import small_rig

    save_rig(replace(small_rig(), topdown=None), tmp_path / "rig.yaml")
    save_floor(default_floor(), tmp_path / "floor.yaml")
    app = create_app(
        Settings(data_dir=tmp_path / "data", viser_enabled=False),
        source_factory=fake_source_factory,
    )
    with TestClient(app) as client:
        response = client.post(
            "/api/runs",
            json={
                "source": "fake:3",
                "rig": str(tmp_path / "rig.yaml"),
                "floor": str(tmp_path / "floor.yaml"),
            },
        )
        assert response.status_code == 400 and "topdown" in response.json()["detail"]
        assert client.get("/api/runs").json()["count"] == 0


def test_an_image_folder_is_processed_frame_by_frame_and_finishes(tmp_path, rig_floor):
    import cv2

    from server.testing import fake_image

    folder = tmp_path / "frames"
    folder.mkdir()
    for k in range(5):
        cv2.imwrite(str(folder / f"{k:04d}.png"), fake_image(k))
    (folder / "0005.png").write_bytes(b"truncated")
    with make_client(tmp_path) as client:
        run = start(client, str(folder), rig_floor)
        assert run["name"] == "frames" and "6 images" in run["description"]
        done = wait_for_status(client, run["id"])
        assert (done["status"], done["frames"], done["unreadable"], done["dropped"]) == (
            "finished",
            6,
            1,
            0,
        )
        poses = client.get(f"/api/runs/{run['id']}/poses").json()["data"]
        assert [p["status"] for p in poses] == ["measured"] * 5 + ["unreadable"]
        assert poses[1]["t"] == pytest.approx(1 / 8.333333, rel=1e-5)
