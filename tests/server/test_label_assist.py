"""Assisted labelling over HTTP: click refinement, labels from refined points with their expected
error, and frames marked as impossible to label (fixtures: tests/server/conftest.py).

The run's kept frames are rendered by the simulator (``paper`` preset without mount vibration,
so the rig's nominal calibration is the truth and the clicks' true pixels follow by projection).
"""

from __future__ import annotations

import csv
import io
from functools import cache

import numpy as np
import pytest
from sqlmodel import Session, select

from groundgazer.sim import Simulator, preset
from groundgazer.sim.presets import with_overrides
from groundgazer.views import ViewMap
from labeler.synthetic import true_clicks
from server.label_models import LabelPoint
from tests.server.seeding import estimate_from, store_finished_run

KEPT = (8, 120, 152)
OFF = np.array([[2.0, -1.5], [-1.8, 1.6], [1.7, 1.9], [-2.0, -1.2]])  # each click ~2.5 px off


@cache
def simulator() -> tuple[Simulator, dict[int, np.ndarray]]:
    cfg = with_overrides(
        preset("paper"), vibration_pitch_deg=0.0, vibration_roll_deg=0.0, vibration_height_m=0.0
    )
    sim = Simulator(cfg, seed=21, frames=200)
    return sim, {k: sim.render(k) for k in KEPT}


@pytest.fixture
def sim_run(client):
    sim, frames = simulator()
    run_id = store_finished_run(
        client.app.state.settings,
        client.app.state.engine,
        rig=sim.rig,
        floor=sim.floor,
        poses=[estimate_from(sim.truth(k), (0.0008, -0.0004, 0.2)) for k in range(max(KEPT) + 1)],
        kept=frames,
        source="sim",
        name="assisted",
        jpeg_quality=92,
    )
    return run_id, sim


def exact_points(sim: Simulator, frame: int) -> np.ndarray:
    clicks = true_clicks(sim.render_truth(frame), floor=sim.floor)
    return np.vstack([clicks.crosshair_px[None], clicks.corners_px])


def test_a_click_is_refined_to_the_corner_or_the_laser_crossing(client, sim_run):
    run_id, sim = sim_run
    frame = KEPT[1]
    truth = exact_points(sim, frame)
    url = f"/api/runs/{run_id}/frames/{frame}/refine"
    for name, point, off in zip(("P5", "P1", "P2", "P3"), truth, OFF, strict=True):
        response = client.post(url, json={"point": name, "px": (point + off).tolist()})
        assert response.status_code == 200, response.text
        data = response.json()
        assert np.hypot(*(np.array(data["refined_px"]) - point)) < 0.5, name
        assert data["shift_px"] == pytest.approx(np.hypot(*off), abs=0.5)
        assert 0 < data["sigma_px"] < 0.5
    # in the top-down view: the click and the answer in that view, the refinement in raw pixels
    topdown = ViewMap("topdown", sim.rig)
    shown = topdown.from_raw(truth[1:2] + [1.0, 1.0])[0]
    data = client.post(
        url, json={"point": "corner", "px": shown.tolist(), "view": "topdown"}
    ).json()
    assert np.hypot(*(np.array(data["refined_px"]) - truth[1])) < 0.3
    assert np.allclose(data["refined_view_px"], topdown.from_raw(np.array([data["refined_px"]]))[0])


def test_nothing_refinable_is_a_422_with_the_reason(client, sim_run):
    run_id, sim = sim_run
    frame = KEPT[0]
    truth = exact_points(sim, frame)
    url = f"/api/runs/{run_id}/frames/{frame}/refine"
    middle_of_square = (truth[1] + truth[2] + truth[3] - truth[1]) / 2  # no corner, no laser there
    response = client.post(url, json={"point": "corner", "px": (truth[2] + [15.0, 15.0]).tolist()})
    assert response.status_code == 422
    assert "no chessboard" in response.json()["detail"] and response.json()["field"] == "px"
    assert (
        client.post(url, json={"point": "crosshair", "px": middle_of_square.tolist()}).status_code
        == 422
    )
    assert client.post(url, json={"point": "elbow", "px": [1.0, 2.0]}).status_code == 422
    assert (
        client.post(
            f"/api/runs/{run_id}/frames/9/refine", json={"point": "P1", "px": [1.0, 1.0]}
        ).status_code
        == 404
    )


def assisted_body(sim: Simulator, frame: int, **placement) -> dict:
    clicks = exact_points(sim, frame) + OFF
    zooms = [3.1, 2.5, 4.0, 8.0]
    return {
        "crosshair_px": clicks[0].tolist(),
        "corners_px": clicks[1:].tolist(),
        "annotator": "ana",
        "zoom": 1.0,  # the zoom at submit time: no longer what a point was placed at
        "points": [{"use": "refined", "zoom": z, "view": "raw", **placement} for z in zooms],
    }


def test_refined_points_give_a_label_within_a_tenth_of_a_millimetre(client, sim_run):
    run_id, sim = sim_run
    frame = KEPT[1]
    response = client.post(
        f"/api/runs/{run_id}/frames/{frame}/labels", json=assisted_body(sim, frame)
    )
    assert response.status_code == 201, response.text
    data = response.json()
    truth = sim.truth(frame)
    assert abs(data["pose"]["x_m"] - truth.x_m) < 1.0e-4
    assert abs(data["pose"]["y_m"] - truth.y_m) < 1.0e-4
    assert abs(data["pose"]["theta_deg"] - truth.theta_deg) < 0.02
    # the expected error of the refined label, next to what 1 px clicks would give
    expected, one_px = data["expected"], data["uncertainty"]
    assert one_px["sigma_px"] == 1.0
    assert expected["x_mm"] < one_px["x_mm"] / 3 and expected["theta_deg"] < one_px["theta_deg"] / 3
    points = data["points"]
    assert [p["point"] for p in points] == ["P5", "P1", "P2", "P3"]
    assert [p["zoom"] for p in points] == [3.1, 2.5, 4.0, 8.0]
    assert all(p["used"] == "refined" and p["used_px"] == p["refined_px"] for p in points)
    assert np.allclose([p["click_px"] for p in points], exact_points(sim, frame) + OFF)
    # stored: the label's clicks stay the clicks, its points and expected error come along
    label = client.get(f"/api/labels/{data['label']['id']}").json()
    assert label["crosshair_px"] == pytest.approx((exact_points(sim, frame)[0] + OFF[0]).tolist())
    assert label["points"] == points and label["expected"]["x_mm"] == expected["x_mm"]
    with Session(client.app.state.engine) as session:
        assert len(session.exec(select(LabelPoint)).all()) == 4
    rows = list(csv.DictReader(io.StringIO(client.get(f"/api/runs/{run_id}/labels.csv").text)))
    assert rows[0]["refined_points"] == "P5 P1 P2 P3"
    assert float(rows[0]["expected_x_mm"]) == pytest.approx(expected["x_mm"], abs=1e-3)
    assert float(rows[0]["used_p5_u"]) == pytest.approx(points[0]["refined_px"][0], abs=1e-3)


def test_a_point_can_keep_its_raw_click(client, sim_run):
    run_id, sim = sim_run
    frame = KEPT[2]
    body = assisted_body(sim, frame)
    body["points"][2]["use"] = "click"
    data = client.post(f"/api/runs/{run_id}/frames/{frame}/labels", json=body).json()
    p2 = data["points"][2]
    assert p2["used"] == "click" and p2["used_px"] == p2["click_px"]
    assert p2["refined_px"] is not None  # refined all the same, and stored
    assert data["expected"]["theta_deg"] > 0.05  # a 1 px click at P2 moves the heading


def test_a_refined_point_that_cannot_be_refined_is_refused_by_name(client, sim_run):
    run_id, sim = sim_run
    frame = KEPT[0]
    body = assisted_body(sim, frame)
    body["corners_px"][1] = (np.array(body["corners_px"][1]) + [20.0, 20.0]).tolist()
    response = client.post(f"/api/runs/{run_id}/frames/{frame}/labels", json=body)
    assert response.status_code == 422
    assert response.json()["detail"].startswith("P2 cannot be refined")
    assert response.json()["field"] == "corners_px"
    body["points"][0]["use"] = "sideways"
    assert client.post(f"/api/runs/{run_id}/frames/{frame}/labels", json=body).status_code == 422


def test_a_frame_marked_unlabelable_is_offered_to_nobody_and_counted(client, sim_run):
    run_id, _ = sim_run
    next_url = f"/api/runs/{run_id}/labeling/next"
    first = client.get(next_url, params={"annotator": "ana"}).json()
    assert first["focus"]["raw"]["box"][0] < first["focus"]["raw"]["crosshair"][0]
    frame = first["frame"]
    url = f"/api/runs/{run_id}/frames/{frame}/unlabelable"
    assert client.post(url, json={"reason": "smudged", "annotator": "ana"}).status_code == 422
    assert client.post(url, json={"reason": "blurred", "annotator": ""}).status_code == 422
    marked = client.post(url, json={"reason": "blurred", "annotator": "ana", "note": "motion"})
    assert marked.status_code == 201 and marked.json()["counts"]["frames"] == 1
    for annotator in ("ana", "ben"):
        offered, skip = [], []
        while (
            offer := client.get(
                next_url, params={"annotator": annotator, "skip": ",".join(skip)}
            ).json()
        )["frame"] is not None:
            offered.append(offer["frame"])
            skip.append(str(offer["frame"]))
        assert frame not in offered and len(offered) == len(KEPT) - 1
        assert offer["counts"]["unlabelable"] == 1
    score = client.get(f"/api/runs/{run_id}/score").json()
    assert score["unlabelable"] == {
        "frames": 1,
        "by_reason": {"laser_invisible": 0, "blurred": 1, "occluded": 0, "other": 0},
    }
    assert (
        client.get(f"/api/runs/{run_id}/labeling/frames/{frame}").json()["unlabelable"][0]["reason"]
        == "blurred"
    )
    assert client.delete(url).status_code == 200
    assert client.delete(url).status_code == 404
    assert client.get(f"/api/runs/{run_id}/unlabelable").json()["count"] == 0
    assert client.get(next_url, params={"annotator": "ben"}).json()["frame"] == frame
