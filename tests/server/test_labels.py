"""Labels over HTTP: clicks to a pose, validation, versions, the token (fixtures: tests/server/conftest.py)."""

from __future__ import annotations

import csv
import io
import threading

import numpy as np
import pytest
from sqlmodel import Session, select

from groundgazer.views import ViewMap
from server.label_models import Label
from tests.server.seeding import ESTIMATE_ERROR, SeededRun, seed_run


def post_label(client, seeded: SeededRun, frame: int, annotator: str, **kwargs):
    return client.post(
        f"/api/runs/{seeded.run_id}/frames/{frame}/labels",
        json=seeded.body(frame, annotator, **kwargs),
    )


def test_true_clicks_give_the_true_pose_and_the_estimates_difference(client, seeded):
    frame = seeded.kept[2]
    response = post_label(client, seeded, frame, "ana", view="topdown", zoom=16)
    assert response.status_code == 201, response.text
    data = response.json()
    truth = seeded.truth[frame]
    assert data["pose"]["x_m"] == pytest.approx(truth.x_m, abs=5e-8)
    assert data["pose"]["y_m"] == pytest.approx(truth.y_m, abs=5e-8)
    assert data["pose"]["theta_deg"] == pytest.approx(truth.theta_deg, abs=1e-6)
    assert data["label"]["version"] == 1 and data["label"]["status"] == "active"
    assert data["label"]["view"] == "topdown" and data["label"]["zoom"] == 16
    assert data["label"]["crosshair_px"] == pytest.approx(
        seeded.clicks(frame).crosshair_px.tolist()
    )
    # the estimate is truth + ESTIMATE_ERROR: the difference shows it
    assert data["difference"]["dx_mm"] == pytest.approx(ESTIMATE_ERROR[0] * 1000, abs=1e-3)
    assert data["difference"]["dy_mm"] == pytest.approx(ESTIMATE_ERROR[1] * 1000, abs=1e-3)
    assert data["difference"]["dtheta_deg"] == pytest.approx(ESTIMATE_ERROR[2], abs=1e-4)
    # about 0.5 mm per pixel near the crosshair; heading from a 300 px edge
    assert 0.2 < data["uncertainty"]["x_mm"] < 1.5 and 0.05 < data["uncertainty"]["theta_deg"] < 0.5
    assert response.headers["etag"] == '"1"'
    listed = client.get(f"/api/runs/{seeded.run_id}/labels").json()
    assert listed["count"] == 1 and listed["data"][0]["frame"] == frame


def test_unknown_run_and_frames_that_were_not_kept_are_404_with_a_reason(client, seeded):
    not_kept = seeded.kept[1] + 1
    response = post_label(client, seeded, not_kept, "ana")
    assert response.status_code == 404
    assert "not a kept frame" in response.json()["detail"]
    response = client.post("/api/runs/999/frames/0/labels", json=seeded.body(0, "ana"))
    assert response.status_code == 404
    assert client.get("/api/runs/999/labels").status_code == 404


@pytest.mark.parametrize(
    ("change", "reason", "field"),
    [
        (
            lambda b: b.update(crosshair_px=[2500.0, 100.0]),
            "outside the 1920x1200 image",
            "crosshair_px",
        ),
        (lambda b: b["corners_px"][1].__setitem__(1, -3.0), "P2 (", "corners_px"),
        (lambda b: b.update(annotator="  "), "annotator", "annotator"),
        (lambda b: b.update(square=[99, 0]), "off the 24x18 floor", "square"),
    ],
)
def test_clicks_that_cannot_be_a_label_are_422_with_the_reason(
    client, seeded, change, reason, field
):
    body = seeded.body(seeded.kept[0], "ana")
    change(body)
    response = client.post(f"/api/runs/{seeded.run_id}/frames/{seeded.kept[0]}/labels", json=body)
    assert response.status_code == 422, response.text
    assert reason in response.json()["detail"]
    assert response.json()["field"] == field
    assert client.get(f"/api/runs/{seeded.run_id}/labels").json()["count"] == 0


def test_a_corner_of_the_wrong_square_is_refused_with_the_side_length(client, seeded):
    frame = seeded.kept[0]
    clicks = seeded.clicks(frame)
    q1, q2, q3 = seeded.rig.robot_from_pixels(clicks.corners_px)
    body = {**clicks.to_request(), "annotator": "ana"}
    body["corners_px"][1] = seeded.rig.pixels_from_robot(np.array([q2 + q3 - q1]))[
        0
    ].tolist()  # the diagonal corner
    response = client.post(f"/api/runs/{seeded.run_id}/frames/{frame}/labels", json=body)
    assert response.status_code == 422
    assert "a square side is 16.67 cm" in response.json()["detail"]


def test_p2_along_the_other_line_still_gives_the_true_heading(client, seeded):
    frame = seeded.kept[1]
    body = {**seeded.clicks(frame, p2_along="y").to_request(), "annotator": "ana"}
    response = client.post(f"/api/runs/{seeded.run_id}/frames/{frame}/labels", json=body)
    assert response.status_code == 201
    assert response.json()["pose"]["p2_along"] == "y"
    assert response.json()["pose"]["theta_deg"] == pytest.approx(
        seeded.truth[frame].theta_deg, abs=1e-6
    )


def test_two_annotators_on_one_frame_both_count_and_their_agreement_is_reported(client, seeded):
    frame = seeded.kept[3]
    assert post_label(client, seeded, frame, "ana").status_code == 201
    body = seeded.body(frame, "ben")
    body["crosshair_px"][0] += 2.0  # ben clicks 2 px to the right
    assert (
        client.post(f"/api/runs/{seeded.run_id}/frames/{frame}/labels", json=body).status_code
        == 201
    )
    labels = client.get(f"/api/runs/{seeded.run_id}/frames/{frame}/labels").json()
    assert sorted(label["annotator"] for label in labels["data"]) == ["ana", "ben"]
    result = client.get(f"/api/runs/{seeded.run_id}/agreement").json()
    assert result["n_pairs"] == 1 and result["annotators"] == ["ana", "ben"]
    assert 0.5 < result["pairwise"]["distance_mm"]["mean"] < 2.5  # 2 px at about 0.55 mm/px
    assert result["frames"][0]["frame"] == frame


def test_resubmitting_needs_the_current_version_and_keeps_the_history(client, seeded):
    frame = seeded.kept[4]
    first = post_label(client, seeded, frame, "ana").json()["label"]
    again = post_label(client, seeded, frame, "ana")
    assert again.status_code == 409  # a second tab that did not know about the first label
    assert again.json()["current"]["id"] == first["id"]
    second = post_label(client, seeded, frame, "ana", expected_version=1)
    assert second.status_code == 201 and second.json()["label"]["version"] == 2
    stale = client.post(
        f"/api/runs/{seeded.run_id}/frames/{frame}/labels",
        json=seeded.body(frame, "ana"),
        headers={"If-Match": '"1"'},
    )
    assert stale.status_code == 409 and "expected version 1" in stale.json()["detail"]
    history = client.get(f"/api/labels/{second.json()['label']['id']}/history").json()["data"]
    assert [(h["version"], h["status"]) for h in history] == [(1, "superseded"), (2, "active")]
    assert (
        history[0]["superseded_by_id"] == history[1]["id"]
        and history[1]["supersedes_id"] == history[0]["id"]
    )
    assert client.get(f"/api/runs/{seeded.run_id}/labels").json()["count"] == 1


def test_edit_and_delete_keep_every_row(client, seeded):
    frame = seeded.kept[5]
    label_id = post_label(client, seeded, frame, "ana").json()["label"]["id"]
    body = seeded.body(frame, "ana")
    body["crosshair_px"][1] += 1.0
    edited = client.put(f"/api/labels/{label_id}", json=body)
    assert edited.status_code == 200, edited.text
    new = edited.json()["label"]
    assert new["version"] == 2 and new["annotator"] == "ana" and new["supersedes_id"] == label_id
    assert (
        client.put(f"/api/labels/{label_id}", json=body).status_code == 409
    )  # the old id is stale now
    assert client.put(f"/api/labels/{new['id']}", json=seeded.body(frame, "ben")).status_code == 403
    delete = f"/api/labels/{new['id']}?annotator=ana"
    assert client.delete(delete, headers={"If-Match": '"1"'}).status_code == 409
    deleted = client.delete(delete, headers={"If-Match": '"2"'})
    assert deleted.status_code == 200 and deleted.json()["status"] == "deleted"
    assert client.get(f"/api/runs/{seeded.run_id}/labels").json()["count"] == 0
    everything = client.get(f"/api/runs/{seeded.run_id}/labels", params={"history": True}).json()
    assert [row["status"] for row in everything["data"]] == ["superseded", "deleted"]
    # labelling the frame again continues the version count
    assert post_label(client, seeded, frame, "ana").json()["label"]["version"] == 3
    with Session(client.app.state.engine) as session:
        assert len(session.exec(select(Label)).all()) == 3


def test_two_tabs_racing_leave_exactly_one_active_label(client, seeded):
    frame = seeded.kept[6]
    barrier = threading.Barrier(4)
    codes: list[int] = []

    def submit():
        barrier.wait()
        codes.append(post_label(client, seeded, frame, "ana").status_code)

    threads = [threading.Thread(target=submit) for _ in range(4)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    assert sorted(codes) == [201, 409, 409, 409]
    assert client.get(f"/api/runs/{seeded.run_id}/frames/{frame}/labels").json()["count"] == 1


def test_state_changing_label_routes_need_the_token(make_client):
    client = make_client(api_token="s3cret")
    seeded = seed_run(client)
    url = f"/api/runs/{seeded.run_id}/frames/{seeded.kept[0]}/labels"
    assert client.post(url, json=seeded.body(seeded.kept[0], "ana")).status_code == 401
    assert (
        client.post(
            url, json=seeded.body(seeded.kept[0], "ana"), headers={"Authorization": "Bearer nope"}
        ).status_code
        == 403
    )
    ok = client.post(
        url, json=seeded.body(seeded.kept[0], "ana"), headers={"Authorization": "Bearer s3cret"}
    )
    assert ok.status_code == 201
    label_id = ok.json()["label"]["id"]
    assert client.delete(f"/api/labels/{label_id}?annotator=ana").status_code == 401
    assert client.get(f"/api/runs/{seeded.run_id}/labels").status_code == 200  # reads stay open


def test_labels_csv_has_one_row_per_active_label(client, seeded):
    for frame in seeded.kept[:3]:
        post_label(client, seeded, frame, 'ana "the, first"')
    response = client.get(f"/api/runs/{seeded.run_id}/labels.csv")
    assert response.status_code == 200 and response.headers["content-type"].startswith("text/csv")
    rows = list(csv.DictReader(io.StringIO(response.text)))
    assert [int(r["frame"]) for r in rows] == seeded.kept[:3]
    assert rows[0]["annotator"] == 'ana "the, first"'
    assert float(rows[1]["x_m"]) == pytest.approx(seeded.truth[seeded.kept[1]].x_m, abs=1e-6)


def test_the_next_frame_spreads_over_the_run_and_honours_skips(client, seeded):
    url = f"/api/runs/{seeded.run_id}/labeling/next"
    first = client.get(url, params={"annotator": "ana"}).json()
    middle = seeded.kept[(len(seeded.kept) - 1) // 2]
    assert first["frame"] == middle and first["reason"] == "unlabeled"
    assert first["image_url"] == f"/api/runs/{seeded.run_id}/frames/{middle}.jpg"
    assert first["views"] == {
        "raw": [1920, 1200],
        "undistorted": [1920, 1200],
        "topdown": [900, 900],
    }
    assert first["counts"]["kept"] == len(seeded.kept)
    post_label(client, seeded, middle, "ana")
    second = client.get(url, params={"annotator": "ana"}).json()
    assert second["frame"] != middle and second["counts"]["labeled_by_annotator"] == 1
    skipped = client.get(url, params={"annotator": "ana", "skip": f"{second['frame']}"}).json()
    assert skipped["frame"] not in (middle, second["frame"])
    assert client.get(url, params={"annotator": "ana", "skip": "x"}).status_code == 422
    done = client.get(
        url, params={"annotator": "ana", "skip": ",".join(map(str, seeded.kept))}
    ).json()
    assert done["frame"] is None and done["reason"] == "done"


@pytest.mark.parametrize("view", ["undistorted", "topdown"])
def test_clicks_in_other_views_convert_exactly_to_raw_pixels(client, seeded, view):
    raw = seeded.clicks(seeded.kept[0]).corners_px
    view_map = ViewMap(view, seeded.rig)
    in_view = view_map.from_raw(raw)
    response = client.post(
        f"/api/runs/{seeded.run_id}/views/{view}/to-raw", json={"points": in_view.tolist()}
    )
    assert response.status_code == 200
    assert np.allclose(response.json()["points"], raw, atol=1e-6)
    back = client.post(
        f"/api/runs/{seeded.run_id}/views/{view}/from-raw", json={"points": raw.tolist()}
    ).json()
    assert np.allclose(back["points"], in_view, atol=1e-6)
    assert (
        client.post(
            f"/api/runs/{seeded.run_id}/views/sideways/to-raw", json={"points": []}
        ).status_code
        == 404
    )


@pytest.mark.parametrize("acting", [None, "", "   ", "ben", "Ana", "ana2"])
def test_only_the_labels_annotator_may_change_or_delete_it(client, seeded, acting):
    """Issue 10, defect 7: a PUT with the annotator empty or missing overwrote the label under its
    annotator's name, and DELETE checked nobody.  The same rule now holds on both routes."""
    frame = seeded.kept[2]
    label = post_label(client, seeded, frame, "ana").json()["label"]
    body = seeded.body(frame, "ana")
    body["crosshair_px"][0] += 2.0
    if acting is None:
        del body["annotator"]
        delete = f"/api/labels/{label['id']}"
    else:
        body["annotator"] = acting
        delete = f"/api/labels/{label['id']}?annotator={acting}"
    expected = 422 if acting is None or not acting.strip() else 403
    put = client.put(f"/api/labels/{label['id']}", json=body)
    assert put.status_code == expected, put.text
    assert isinstance(put.json()["detail"], str) and put.json()["detail"]
    removed = client.delete(delete)
    assert removed.status_code == expected, removed.text
    # nothing changed: the label is ana's, active, version 1, with its clicks
    assert client.get(f"/api/labels/{label['id']}").json() == label
    history = client.get(f"/api/labels/{label['id']}/history").json()
    assert history["count"] == 1
