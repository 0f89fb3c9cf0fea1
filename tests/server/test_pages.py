"""The pages router: the dashboard at ``/``, the run's floor map as JSON, where the 3D view is."""

from __future__ import annotations

import time

import pytest
from fastapi.testclient import TestClient

from groundgazer.floor import default_floor
from server.app import create_app
from server.settings import Settings
from server.testing import FakeLocalizer, fake_source_factory, free_port, write_rig_and_floor


@pytest.fixture
def rig_floor(tmp_path):
    return write_rig_and_floor(tmp_path / "inputs")


def make_client(tmp_path, **settings) -> TestClient:
    settings.setdefault("viser_enabled", False)
    app = create_app(
        Settings(data_dir=tmp_path / "data", pose_flush_interval_s=0.05, **settings),
        localizer_factory=FakeLocalizer.factory(),
        source_factory=fake_source_factory,
    )
    return TestClient(app)


def finished_run(client, rig_floor) -> int:
    rig, floor = rig_floor
    response = client.post("/api/runs", json={"source": "fake:5", "rig": rig, "floor": floor})
    assert response.status_code == 201, response.text
    run_id = response.json()["id"]
    deadline = time.monotonic() + 20
    while client.get(f"/api/runs/{run_id}").json()["status"] == "running":
        assert time.monotonic() < deadline, "the fake run did not finish"
        time.sleep(0.05)
    return run_id


def test_dashboard_is_served_at_the_root_with_its_modules(tmp_path):
    with make_client(tmp_path) as client:
        page = client.get("/")
        assert page.status_code == 200 and page.headers["content-type"].startswith("text/html")
        assert '<script type="module" src="/static/dashboard.js">' in page.text
        for asset in (
            "/static/dashboard.js",
            "/static/dashboard.css",
            "/static/js/floorplot.js",
            "/static/js/live.js",
        ):
            assert client.get(asset).status_code == 200, asset


def test_floor_of_a_run_is_its_floor_map(tmp_path, rig_floor):
    with make_client(tmp_path) as client:
        run_id = finished_run(client, rig_floor)
        floor = client.get(f"/api/runs/{run_id}/floor").json()
        expected = default_floor()
        assert (floor["columns"], floor["rows"], floor["even_color"]) == (
            expected.columns,
            expected.rows,
            "blue",
        )
        assert floor["square_size_m"] == pytest.approx(expected.square_size_m)
        assert floor["size_m"] == pytest.approx(list(expected.size_m))
        assert [m["payload"] for m in floor["markers"]] == [m.payload for m in expected.markers]
        assert floor["markers"][0]["square"] == list(expected.markers[0].square)


def test_floor_of_an_unknown_run_is_404_with_a_reason(tmp_path):
    with make_client(tmp_path) as client:
        response = client.get("/api/runs/999/floor")
        assert response.status_code == 404 and "999" in response.json()["detail"]


def test_viser_info_says_where_the_3d_view_is(tmp_path):
    with make_client(tmp_path) as client:
        assert client.get("/api/viser").json()["enabled"] is False
    port = free_port()
    with make_client(tmp_path, viser_enabled=True, viser_port=port) as client:
        info = client.get("/api/viser").json()
        assert info == {"enabled": True, "port": port, "configured": True}
