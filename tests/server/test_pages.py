"""The pages router: the dashboard at ``/``, the run's floor map as JSON, where the 3D view is."""

from __future__ import annotations

import pytest
from fastapi.testclient import TestClient

from groundgazer.floor import default_floor
from server.testing import fake_app, free_port, wait_for_status

pytestmark = pytest.mark.usefixtures("database")  # SQLite and PostgreSQL: tests/server/conftest.py


def make_client(tmp_path, **settings) -> TestClient:
    return TestClient(fake_app(tmp_path / "data", **settings))


def finished_run(client, rig_floor) -> int:
    rig, floor = rig_floor
    response = client.post("/api/runs", json={"source": "fake:5", "rig": rig, "floor": floor})
    assert response.status_code == 201, response.text
    return wait_for_status(client, response.json()["id"])["id"]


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
