"""Issue 10: every class of bad input, as a hostile client sends it, gets a 4xx with a reason,
costs no other run anything and alters nothing stored.  One test (or table) per class; the
table in docs/server.md ("Bad input") names them.
"""

from __future__ import annotations

import json
import math
import struct
import time
import zlib

import cv2
import pytest
from fastapi.routing import APIRoute
from fastapi.testclient import TestClient
from pydantic import BaseModel
from sqlalchemy import text
from starlette.websockets import WebSocketDisconnect

from groundgazer.errors import ImageTooLarge
from groundgazer.sources import VideoFileSource, image_size
from server.app import ROUTERS
from server.params import RequestModel
from server.security import exposure_error
from server.settings import Settings
from server.testing import fake_app, fake_image, wait_for_status, wait_until, write_rig_and_floor
from tests.server.seeding import seed_run

HUGE = "99999999999999999999"  # beyond 64 bits
TOKEN = "t0ken"


@pytest.fixture
def inputs(tmp_path):
    rig, floor = write_rig_and_floor(tmp_path / "inputs")
    return {"rig": rig, "floor": floor, "root": tmp_path / "inputs"}


@pytest.fixture
def client(tmp_path):
    with TestClient(fake_app(tmp_path / "data")) as client:
        yield client


def start(client, source, inputs, **headers):
    response = client.post(
        "/api/runs",
        json={"source": source, "rig": inputs["rig"], "floor": inputs["floor"]},
        headers=headers,
    )
    assert response.status_code == 201, response.text
    return response.json()["id"]


def jpeg(image=None) -> bytes:
    return cv2.imencode(".jpg", fake_image(0) if image is None else image)[1].tobytes()


def assert_reason(response, code: int) -> str:
    assert response.status_code == code, response.text
    detail = response.json()["detail"]
    assert isinstance(detail, str) and detail  # one shape: a string reason, also for 422s
    return detail


# --- ids, frames, offsets, limits ----------------------------------------------------------------


@pytest.mark.parametrize(
    ("method", "url"),
    [
        ("get", f"/api/runs/{HUGE}"),
        ("get", f"/api/runs/{HUGE}/poses"),
        ("get", "/api/runs/1/poses?offset=" + HUGE),
        ("get", "/api/runs/1/frames?offset=" + HUGE),
        ("get", "/api/runs/1/events?offset=" + HUGE),
        ("get", "/api/runs?offset=" + HUGE),
        ("get", f"/api/runs/1/frames/{HUGE}.jpg"),
        ("get", f"/api/runs/{HUGE}/labels"),
        ("get", f"/api/labels/{HUGE}"),
        ("get", f"/api/runs/1/labeling/frames/{HUGE}"),
        ("post", f"/api/runs/{HUGE}/stop"),
        ("delete", f"/api/runs/{HUGE}"),
        ("get", f"/api/runs/{HUGE}/errors.csv"),
        ("post", f"/api/push/{HUGE}/frames"),
        ("get", "/api/runs/0"),
        ("get", "/api/runs/-1"),
        ("get", "/api/runs/1/poses?limit=" + HUGE),
    ],
)
def test_numbers_beyond_64_bits_or_out_of_range_are_422(client, method, url):
    """Defect 1: these were 500s (OverflowError in the SQLite driver)."""
    detail = assert_reason(client.request(method, url), 422)
    assert "less than" in detail or "greater than" in detail


def test_every_integer_and_number_parameter_is_bounded_in_the_document(client):
    """The class, not the examples: a route added with a bare ``int`` / ``float`` fails here."""
    unbounded = []
    for path, item in client.app.openapi()["paths"].items():
        for method, operation in item.items():
            for parameter in operation.get("parameters", []):
                schema = parameter["schema"]
                for option in schema.get("anyOf", [schema]):
                    if option.get("type") in ("integer", "number") and not (
                        "maximum" in option and "minimum" in option
                    ):
                        unbounded.append(f"{method.upper()} {path} {parameter['name']}")
    assert unbounded == []


def _models(annotation) -> list[type[BaseModel]]:
    found = []
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        found.append(annotation)
        for field in annotation.model_fields.values():
            found += _models(field.annotation)
    for argument in getattr(annotation, "__args__", ()) or ():
        found += _models(argument)
    return found


def test_every_request_body_refuses_non_finite_numbers():
    """Every body model (and every model inside one) derives from RequestModel."""
    bodies = {}

    def walk(routes) -> None:
        for route in routes:
            included = getattr(route, "original_router", None)  # a router included in a router
            if included is not None:
                walk(included.routes)
            elif isinstance(route, APIRoute) and route.body_field is not None:
                for model in _models(route.body_field.field_info.annotation):
                    bodies[model.__name__] = model

    for router in ROUTERS:
        walk(router.routes)
    assert {"RunCreate", "LabelCreate", "PointsIn", "RefineIn", "FrameMarkCreate"} <= bodies.keys()
    assert [name for name, model in bodies.items() if not issubclass(model, RequestModel)] == []


@pytest.mark.parametrize("number", [HUGE, "-1", "x", "1.5", "٣", "00000000000000001"])
def test_camera_numbers_that_are_not_a_device_are_400(client, inputs, number):
    """Defect 1: ``camera:99999999999999999999`` was an OpenCV OverflowError, a 500."""
    response = client.post(
        "/api/runs",
        json={"source": f"camera:{number}", "rig": inputs["rig"], "floor": inputs["floor"]},
    )
    assert "camera:N" in assert_reason(response, 400)
    assert client.get("/api/runs").json()["count"] == 0


# --- floats ---------------------------------------------------------------------------------------


@pytest.mark.parametrize("value", ["1e999", "-1e999", "NaN", "Infinity"])
def test_non_finite_numbers_in_a_label_are_422_and_nothing_is_stored(client, value):
    """Defect 2: ``"zoom": 1e999`` was stored, answered 500, and the frame never opened again."""
    seeded = seed_run(client)
    frame = seeded.kept[1]
    body = json.dumps(seeded.body(frame, "ana", zoom=16.0)).replace("16.0", value)
    response = client.post(
        f"/api/runs/{seeded.run_id}/frames/{frame}/labels",
        content=body,
        headers={"Content-Type": "application/json"},
    )
    assert assert_reason(response, 422).startswith("body.zoom")
    assert response.json()["field"] == "zoom"
    assert client.get(f"/api/runs/{seeded.run_id}/labels").json()["count"] == 0
    assert client.get(f"/api/runs/{seeded.run_id}/labeling/frames/{frame}").status_code == 200


def test_a_stored_non_finite_value_never_makes_a_route_fail(client):
    """Rows written before the server refused them (or by an older version) still read."""
    seeded = seed_run(client)
    frame = seeded.kept[1]
    label = client.post(
        f"/api/runs/{seeded.run_id}/frames/{frame}/labels", json=seeded.body(frame, "ana")
    ).json()["label"]
    with client.app.state.engine.begin() as connection:
        connection.execute(text("UPDATE label SET zoom = 9e999, residual_mm = 9e999"))
        connection.execute(
            text("UPDATE pose SET x_m = 9e999, sigma_x_mm = -9e999 WHERE frame IN (1, 5)")
        )
        connection.execute(text("UPDATE pose SET t = 9e999 WHERE frame = 2"))
    base = f"/api/runs/{seeded.run_id}"
    for url in (
        f"{base}/labels",
        f"{base}/labels.csv",
        f"/api/labels/{label['id']}",
        f"{base}/labeling/frames/{frame}",
        f"{base}/labeling/next?annotator=ben",
        f"{base}/frames/{frame}/labels",
        f"{base}/poses",
        f"{base}/poses.csv",
        f"{base}/poses.tum",
        f"{base}/score",
        f"{base}/errors.csv",
        f"{base}/agreement",
    ):
        response = client.get(url)
        assert response.status_code == 200, (url, response.text)
    page = client.get(f"{base}/poses").json()["data"]
    assert page[1]["x_m"] is None or page[0]["x_m"] is None  # written as null, not a 500
    assert client.get(f"/api/labels/{label['id']}").json()["zoom"] is None


@pytest.mark.parametrize("t", ["nan", "inf", "-inf", "-1", "1e300", "1e11"])
def test_a_push_with_an_unusable_time_is_422_and_costs_no_run_anything(client, inputs, t):
    """Defect 3: ``?t=nan`` was accepted, violated NOT NULL and lost a batch of another run's
    poses; ``?t=inf`` failed every later frame of the run and its history for good."""
    other = start(client, "fakelive:0:50", inputs)
    pushed = start(client, "push", inputs)
    url = f"/api/push/{pushed}/frames"
    assert client.post(url, content=jpeg(), params={"t": 1.5}).status_code == 202
    refused = client.post(url, content=jpeg(), params={"t": t})
    assert assert_reason(refused, 422).startswith("query.t")
    assert client.post(url, content=jpeg(), params={"t": 2.5}).status_code == 202
    time.sleep(0.3)
    stopped = client.post(f"/api/runs/{pushed}/stop").json()
    assert stopped["status"] == "stopped" and stopped["not_stored"] == 0
    poses = client.get(f"/api/runs/{pushed}/poses").json()
    assert poses["count"] == stopped["frames"] and {p["t"] for p in poses["data"]} <= {1.5, 2.5}
    live = client.post(f"/api/runs/{other}/stop").json()
    assert (
        live["frames"] > 0
        and client.get(f"/api/runs/{other}/poses").json()["count"] == live["frames"]
    )


# --- decompression bombs --------------------------------------------------------------------------


def png_bomb(width: int, height: int) -> bytes:
    """A real PNG of ``width`` x ``height`` black grey pixels: tiny file, huge image."""

    def chunk(kind: bytes, data: bytes) -> bytes:
        body = kind + data
        return struct.pack(">I", len(data)) + body + struct.pack(">I", zlib.crc32(body))

    compressor = zlib.compressobj(9)
    row = bytes(width + 1)  # filter byte + grey values
    data = b"".join(compressor.compress(row) for _ in range(height)) + compressor.flush()
    header = struct.pack(">IIBBBBB", width, height, 8, 0, 0, 0, 0)
    return (
        b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", header) + chunk(b"IDAT", data) + chunk(b"IEND", b"")
    )


def jpeg_declaring(width: int, height: int) -> bytes:
    """A JPEG whose frame header (SOF0) declares ``width`` x ``height``; no scan follows."""
    sof = struct.pack(">BBHBHHB", 0xFF, 0xC0, 11, 8, height, width, 1) + b"\x01\x11\x00"
    return b"\xff\xd8" + b"\xff\xe0\x00\x10JFIF\x00\x01\x01\x00\x00\x01\x00\x01\x00\x00" + sof


def test_image_headers_are_read_without_decoding():
    assert image_size(png_bomb(300, 200)) == (300, 200)
    assert image_size(jpeg_declaring(64000, 48000)) == (64000, 48000)
    assert image_size(jpeg(fake_image(0, width=80, height=60))) == (80, 60)
    assert image_size(cv2.imencode(".png", fake_image(1))[1].tobytes()) == (64, 48)
    assert image_size(cv2.imencode(".bmp", fake_image(1))[1].tobytes()) == (64, 48)
    assert image_size(b"\xff\xd8\xff") is None and image_size(b"GIF89a") is None


@pytest.mark.parametrize(
    ("data", "code"),
    [
        (png_bomb(8000, 8000), 413),  # 64 Mpx in 70 KB: over the hard cap and the camera's
        (jpeg_declaring(65000, 65000), 413),
        (png_bomb(200, 200), 413),  # 40 kpx: over 4x this run's 64x48 camera
        (jpeg_declaring(64, 48)[:12], 400),  # no frame header at all
    ],
)
def test_pushed_frames_declaring_too_many_pixels_are_refused_before_decoding(
    client, inputs, monkeypatch, data, code
):
    """Defect 4: a 249 KB PNG of 16000 x 16000 px was decoded in full (4.7 GB for three)."""
    run_id = start(client, "push", inputs)
    decoded = []
    original = cv2.imdecode
    monkeypatch.setattr(cv2, "imdecode", lambda *a: decoded.append(1) or original(*a))
    response = client.post(f"/api/push/{run_id}/frames", content=data)
    assert_reason(response, code)
    assert decoded == []
    assert client.post(f"/api/push/{run_id}/frames", content=jpeg()).status_code == 202
    stopped = client.post(f"/api/runs/{run_id}/stop").json()
    assert stopped["frames"] + stopped["dropped"] == 1


def test_a_bomb_in_an_image_folder_is_an_unreadable_frame(client, inputs, tmp_path):
    folder = tmp_path / "frames"
    folder.mkdir()
    for k in range(4):
        cv2.imwrite(str(folder / f"{k:03d}.png"), fake_image(k))
    (folder / "002.png").write_bytes(png_bomb(8000, 8000))
    run = wait_for_status(client, start(client, str(folder), inputs))
    assert run["status"] == "finished" and run["frames"] == 4 and run["unreadable"] == 1


def test_a_video_whose_frames_are_too_large_is_refused_at_open(tmp_path, monkeypatch):
    path = tmp_path / "v.avi"
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 10, (64, 48))
    for k in range(3):
        writer.write(fake_image(k))
    writer.release()
    monkeypatch.setattr("groundgazer.sources.MAX_FRAME_PIXELS", 64 * 48 - 1)
    with pytest.raises(ImageTooLarge, match="64x48"):
        VideoFileSource(path)


# --- an open server by accident, paths --------------------------------------------------------------


@pytest.mark.parametrize(
    ("host", "token", "insecure", "refused"),
    [
        ("127.0.0.1", None, False, False),
        ("localhost", None, False, False),
        ("::1", None, False, False),
        ("127.0.0.2", None, False, False),
        ("0.0.0.0", None, False, True),
        ("::", None, False, True),
        ("192.0.2.10", None, False, True),
        ("lab-server.example", None, False, True),
        ("0.0.0.0", "secret", False, False),
        ("0.0.0.0", None, True, False),
    ],
)
def test_listening_beyond_loopback_needs_a_token_or_insecure(host, token, insecure, refused):
    settings = Settings(host=host, api_token=token, insecure=insecure)
    error = exposure_error(settings)
    assert (error is not None) == refused
    if refused:
        assert "GG_API_TOKEN" in error and "--insecure" in error and "\n" not in error


def test_serve_on_all_interfaces_without_a_token_refuses_in_one_line(tmp_path, monkeypatch, capsys):
    from groundgazer.cli import main

    monkeypatch.delenv("GG_API_TOKEN", raising=False)
    monkeypatch.delenv("GG_INSECURE", raising=False)
    code = main(["serve", "--host", "0.0.0.0", "--data-dir", str(tmp_path / "d"), "--no-viser"])
    error = capsys.readouterr().err.strip()
    assert code != 0 and "GG_API_TOKEN" in error and len(error.splitlines()) == 1
    assert not (tmp_path / "d").exists()  # nothing started


def test_path_errors_say_nothing_about_files_outside_the_allowed_roots(tmp_path, inputs):
    secret = tmp_path / "secret"
    secret.mkdir()
    (secret / "passwords.yaml").write_text("x: 1\n")
    with TestClient(fake_app(tmp_path / "data", allowed_roots=[inputs["root"]])) as client:
        answers = []
        for path in ("secret/passwords.yaml", "secret/nothing.yaml", "secret", "nowhere/x"):
            response = client.post(
                "/api/runs",
                json={"source": "fake:1", "rig": str(tmp_path / path), "floor": inputs["floor"]},
            )
            detail = assert_reason(response, 400)
            answers.append(detail.replace(str(tmp_path / path), "PATH"))
        assert len(set(answers)) == 1 and "outside the allowed folders" in answers[0]


# --- origins --------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("headers", "allowed"),
    [
        ({}, True),  # curl, scripts, robots
        ({"Origin": "http://testserver"}, True),  # the server's own pages
        ({"Origin": "http://testserver", "Sec-Fetch-Site": "same-origin"}, True),
        ({"Sec-Fetch-Site": "none"}, True),  # typed or bookmarked by the user
        ({"Origin": "https://lab.example"}, True),  # listed in allowed_origins
        ({"Origin": "http://evil.example"}, False),
        ({"Origin": "http://evil.example", "Content-Type": "text/plain"}, False),
        ({"Origin": "null"}, False),  # sandboxed frames, file:// pages
        ({"Origin": "http://testserver:8081"}, False),  # another port is another origin
        ({"Sec-Fetch-Site": "cross-site"}, False),
        ({"Sec-Fetch-Site": "same-site"}, False),
    ],
)
def test_state_changing_requests_from_other_sites_are_refused(tmp_path, inputs, headers, allowed):
    """Defect 6: a foreign page could stop a run with a text/plain POST."""
    app = fake_app(tmp_path / "data", allowed_origins=["https://lab.example"])
    with TestClient(app) as client:
        run_id = start(client, "fakelive:0:50", inputs)
        response = client.post(f"/api/runs/{run_id}/stop", content=b"{}", headers=headers)
        if allowed:
            assert response.status_code == 200 and response.json()["status"] == "stopped"
        else:
            assert "cross-site" in assert_reason(response, 403)
            assert client.get(f"/api/runs/{run_id}").json()["status"] == "running"
            client.post(f"/api/runs/{run_id}/stop")


def test_a_foreign_origin_still_needs_nothing_more_than_the_token_without_origin(tmp_path, inputs):
    with TestClient(fake_app(tmp_path / "data", api_token=TOKEN)) as client:
        auth = {"Authorization": f"Bearer {TOKEN}"}
        run_id = start(client, "fakelive:0:50", inputs, **auth)
        foreign = client.post(
            f"/api/runs/{run_id}/stop", headers={**auth, "Origin": "http://evil.example"}
        )
        assert foreign.status_code == 403  # the token does not make a cross-site write fine
        assert client.post(f"/api/runs/{run_id}/stop", headers=auth).status_code == 200


def test_websockets_from_other_sites_are_closed_with_the_reason(client, inputs):
    run_id = start(client, "push", inputs)
    for url in (f"/ws/poses?run={run_id}", f"/ws/push/{run_id}"):
        with (
            pytest.raises(WebSocketDisconnect) as refused,
            client.websocket_connect(url, headers={"Origin": "http://evil.example"}) as ws,
        ):
            ws.receive_text()
        assert refused.value.code == 1008 and "cross-site" in refused.value.reason
    with client.websocket_connect(
        f"/ws/poses?run={run_id}", headers={"Origin": "http://testserver"}
    ) as ws:
        assert ws.receive_json()["type"] == "run"
    client.post(f"/api/runs/{run_id}/stop")


# --- sources that disappear, frames of the wrong size ------------------------------------------------


def test_a_folder_removed_during_its_run_ends_failed_with_an_event(tmp_path, inputs):
    folder = tmp_path / "frames"
    folder.mkdir()
    for k in range(40):
        cv2.imwrite(str(folder / f"{k:03d}.png"), fake_image(k))
    with TestClient(fake_app(tmp_path / "data", delay_s=0.02)) as client:
        run_id = start(client, str(folder), inputs)
        wait_until(lambda: client.get(f"/api/runs/{run_id}").json()["frames"] >= 3)
        for path in folder.iterdir():
            path.unlink()
        folder.rmdir()
        run = wait_for_status(client, run_id)
        assert run["status"] == "failed" and "folder is gone" in run["error"]
        events = client.get(f"/api/runs/{run_id}/events").json()["data"]
        assert events[-1]["kind"] == "failed" and "folder is gone" in events[-1]["message"]
        assert run["frames"] < 40


def test_a_video_cut_short_ends_failed(tmp_path, inputs):
    path = tmp_path / "drive.avi"
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 10, (64, 48))
    for k in range(60):
        writer.write(fake_image(k))
    writer.release()
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])  # the recording stopped half way
    with TestClient(fake_app(tmp_path / "data")) as client:
        response = client.post(
            "/api/runs", json={"source": str(path), "rig": inputs["rig"], "floor": inputs["floor"]}
        )
        if response.status_code == 400:  # OpenCV may refuse the damaged file at once: also fine
            assert "video" in response.json()["detail"]
            return
        run = wait_for_status(client, response.json()["id"])
        assert run["status"] == "failed" and "cut short" in run["error"], run


def test_frames_of_the_wrong_size_are_counted_unreadable_with_an_event(client, inputs):
    """Defect 10: frames that decode but are not the rig's camera size were not counted."""
    run_id = start(client, "push", inputs)
    url = f"/api/push/{run_id}/frames"
    assert client.post(url, content=jpeg(fake_image(0, width=32, height=24))).status_code == 202
    time.sleep(0.2)
    assert client.post(url, content=jpeg()).status_code == 202
    time.sleep(0.2)
    run = client.post(f"/api/runs/{run_id}/stop").json()
    assert run["frames"] == 2 and run["unreadable"] == 1 and run["poses"] == 1
    events = client.get(f"/api/runs/{run_id}/events").json()["data"]
    wrong = [e for e in events if e["kind"] == "wrong_size"]
    assert len(wrong) == 1 and "32x24" in wrong[0]["message"] and "64x48" in wrong[0]["message"]


# --- many runs, methods ---------------------------------------------------------------------------


def test_runs_beyond_the_cap_are_429_and_the_running_ones_go_on(tmp_path, inputs):
    with TestClient(fake_app(tmp_path / "data", max_active_runs=2)) as client:
        first, second = (start(client, "fakelive:0:50", inputs) for _ in range(2))
        third = client.post(
            "/api/runs",
            json={"source": "fakelive:0:50", "rig": inputs["rig"], "floor": inputs["floor"]},
        )
        assert "GG_MAX_ACTIVE_RUNS" in assert_reason(third, 429)
        assert client.get("/api/runs").json()["count"] == 2
        client.post(f"/api/runs/{first}/stop")
        assert start(client, "fake:2", inputs) > second  # a place is free again
        client.post(f"/api/runs/{second}/stop")


def test_options_and_405_list_every_method_of_the_path(client):
    options = client.options("/api/runs/1")
    assert options.status_code == 204 and options.headers["allow"] == "DELETE, GET, OPTIONS"
    patch = client.patch("/api/runs/1")
    assert_reason(patch, 405)
    assert patch.headers["allow"] == "DELETE, GET, OPTIONS"
    assert client.options("/api/runs").headers["allow"] == "GET, OPTIONS, POST"


def test_a_malformed_body_is_422_with_a_string_reason(client):
    response = client.post(
        "/api/runs", content=b"{not json", headers={"Content-Type": "application/json"}
    )
    assert_reason(response, 422)
    response = client.post("/api/runs", json={"source": 3})
    assert assert_reason(response, 422).startswith("body.source")
    assert response.json()["errors"][0]["loc"] == ["body", "source"]


def test_non_finite_math_of_stored_values_is_null_in_json():
    from server.errors import finite_json

    assert finite_json({"a": [1.0, math.inf, {"b": math.nan}]}) == '{"a":[1.0,null,{"b":null}]}'
