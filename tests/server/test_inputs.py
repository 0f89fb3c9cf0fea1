"""Bad input gets a 4xx with a reason, and nothing stored is lost (a running run goes on)."""

from __future__ import annotations

import time

import cv2
import pytest
from fastapi.testclient import TestClient

from server.testing import fake_app, fake_image, write_rig_and_floor

pytestmark = pytest.mark.usefixtures("database")  # SQLite and PostgreSQL: tests/server/conftest.py


@pytest.fixture
def inputs(tmp_path):
    rig, floor = write_rig_and_floor(tmp_path / "inputs")
    folder = tmp_path / "empty-folder"
    folder.mkdir()
    broken_video = tmp_path / "broken.mp4"
    broken_video.write_bytes(b"this is not a video" * 100)
    image = tmp_path / "one.png"
    cv2.imwrite(str(image), fake_image(0))
    bad_rig = tmp_path / "bad-rig.yaml"
    bad_rig.write_text("camera: [1, 2\n")
    return {
        "rig": rig,
        "floor": floor,
        "folder": str(folder),
        "video": str(broken_video),
        "image": str(image),
        "bad_rig": str(bad_rig),
    }


@pytest.fixture
def client(tmp_path):
    with TestClient(fake_app(tmp_path / "data", max_upload_bytes=20_000)) as client:
        yield client


def jpeg(index=0) -> bytes:
    return cv2.imencode(".jpg", fake_image(index))[1].tobytes()


@pytest.mark.parametrize(
    ("body", "reason"),
    [
        ({"source": "{tmp}/missing-folder"}, "no such file or folder"),
        ({"source": "{folder}"}, "no images"),
        ({"source": "{video}"}, "cannot open as a video"),
        ({"source": "{image}"}, "a single image is not a source"),
        ({"source": "camera:x"}, "camera:N"),
        ({"source": "fake:3", "rig": "{tmp}/nope/rig.yaml"}, "rig: "),
        ({"source": "fake:3", "rig": "{folder}"}, "not a file"),
        ({"source": "fake:3", "rig": "{bad_rig}"}, "bad-rig.yaml"),
        ({"source": "fake:3", "floor": "{tmp}/nope.yaml"}, "floor: "),
        ({"source": "fake:3", "rig": None}, "rig: needed"),
        ({"source": ""}, None),
    ],
)
def test_bad_run_requests_get_400_with_the_reason_and_the_live_run_goes_on(
    client, inputs, tmp_path, body, reason
):
    live = client.post(
        "/api/runs",
        json={"source": "fakelive:0:50", "rig": inputs["rig"], "floor": inputs["floor"]},
    ).json()
    values = {**inputs, "tmp": str(tmp_path)}
    request = {"rig": inputs["rig"], "floor": inputs["floor"]}
    request.update({k: (v.format(**values) if isinstance(v, str) else v) for k, v in body.items()})
    request = {k: v for k, v in request.items() if v is not None}
    response = client.post("/api/runs", json=request)
    assert response.status_code in (400, 422), response.text
    detail = response.json()["detail"]
    if reason is not None:
        assert reason in detail
    runs = client.get("/api/runs").json()
    assert runs["count"] == 1 and runs["data"][0]["status"] == "running"
    before = client.get(f"/api/runs/{live['id']}").json()["frames"]
    time.sleep(0.3)
    assert client.get(f"/api/runs/{live['id']}").json()["frames"] > before
    assert client.post(f"/api/runs/{live['id']}/stop").json()["status"] == "stopped"


def test_allowed_roots_restrict_paths(tmp_path, inputs):
    with TestClient(fake_app(tmp_path / "data2", allowed_roots=[tmp_path / "inputs"])) as client:
        outside = client.post(
            "/api/runs",
            json={"source": inputs["folder"], "rig": inputs["rig"], "floor": inputs["floor"]},
        )
        assert (
            outside.status_code == 400 and "outside the allowed folders" in outside.json()["detail"]
        )
        sneaky = client.post(
            "/api/runs",
            json={
                "source": "fake:2",
                "rig": inputs["rig"] + "/../../bad-rig.yaml",
                "floor": inputs["floor"],
            },
        )
        assert sneaky.status_code == 400
        assert (
            client.post(
                "/api/runs",
                json={"source": "fake:2", "rig": inputs["rig"], "floor": inputs["floor"]},
            ).status_code
            == 201
        )


def test_pushed_frames_are_validated_and_size_limited(client, inputs):
    run_id = client.post(
        "/api/runs", json={"source": "push", "rig": inputs["rig"], "floor": inputs["floor"]}
    ).json()["id"]
    url = f"/api/push/{run_id}/frames"
    accepted = client.post(url, content=jpeg(0), headers={"Content-Type": "image/jpeg"})
    assert accepted.status_code == 202 and accepted.json()["frame"] == 0
    files = {"frame": ("f.jpg", jpeg(1), "image/jpeg")}
    assert client.post(url, files=files, params={"t": 12.5}).status_code == 202
    corrupt = client.post(url, content=b"GIF89a not what we take")
    assert corrupt.status_code == 400 and corrupt.json()["detail"] == "not a JPEG/PNG image"
    truncated = client.post(url, content=jpeg(2)[:40])
    assert truncated.status_code == 400 and "not a JPEG/PNG image" in truncated.json()["detail"]
    # its header whole but its scan cut off in transfer: refused, so the robot can send it again
    cut_off = client.post(url, content=jpeg(2)[: len(jpeg(2)) - 50])
    assert cut_off.status_code == 400 and "cut off" in cut_off.json()["detail"]
    # a whole JPEG followed by the zero padding some cameras add is taken
    assert client.post(url, content=jpeg(3) + bytes(16)).status_code == 202
    oversize = client.post(url, content=b"\xff\xd8\xff" + bytes(30_000))
    assert oversize.status_code == 413 and "limit" in oversize.json()["detail"]
    oversize_multipart = client.post(
        url, files={"frame": ("big.jpg", b"\xff\xd8\xff" + bytes(30_000), "image/jpeg")}
    )
    assert oversize_multipart.status_code == 413
    time.sleep(0.2)
    stopped = client.post(f"/api/runs/{run_id}/stop").json()
    assert stopped["frames"] + stopped["dropped"] == 3 and stopped["unreadable"] == 0
    poses = client.get(f"/api/runs/{run_id}/poses").json()["data"]
    assert 12.5 in [p["t"] for p in poses] or stopped["dropped"] > 0


def test_pushing_to_a_run_that_takes_no_frames_is_refused(client, inputs):
    run_id = client.post(
        "/api/runs",
        json={"source": "fakelive:0:20", "rig": inputs["rig"], "floor": inputs["floor"]},
    ).json()["id"]
    response = client.post(f"/api/push/{run_id}/frames", content=jpeg())
    assert (
        response.status_code == 400 and "does not take pushed frames" in response.json()["detail"]
    )
    assert (
        client.post("/api/push/999/frames", content=jpeg()).json()["detail"]
        == "run 999 is not running"
    )
    client.post(f"/api/runs/{run_id}/stop")


def test_bad_run_body_is_422(client):
    assert client.post("/api/runs", json={"rig": "x"}).status_code == 422
    assert (
        client.post(
            "/api/runs", content=b"{not json", headers={"Content-Type": "application/json"}
        ).status_code
        == 422
    )
