"""The score of a run: its labels against its estimates (fixtures: tests/server/conftest.py)."""

from __future__ import annotations

import csv
import io

import pytest

from tests.server.seeding import ESTIMATE_ERROR, SeededRun


def label(client, seeded: SeededRun, frame: int, annotator: str, *, nudge_px: float = 0.0) -> dict:
    body = seeded.body(frame, annotator)
    body["crosshair_px"][0] += nudge_px
    response = client.post(f"/api/runs/{seeded.run_id}/frames/{frame}/labels", json=body)
    assert response.status_code == 201, response.text
    return response.json()


def test_a_run_without_labels_scores_empty_and_has_no_figures(client, seeded):
    score = client.get(f"/api/runs/{seeded.run_id}/score").json()
    assert score["n_labeled_frames"] == 0 and score["n_labels"] == 0
    assert score["table"]["rows"]["x"]["mae"] is None
    assert score["links"]["cdf_png"] is None
    assert client.get(f"/api/runs/{seeded.run_id}/score/cdf.png").status_code == 404
    assert client.get("/api/runs/999/score").status_code == 404


def test_the_table_shows_the_estimates_known_error_against_the_labels(client, seeded):
    for frame in seeded.kept[:5]:
        label(client, seeded, frame, "ana")
    score = client.get(f"/api/runs/{seeded.run_id}/score").json()
    rows = score["table"]["rows"]
    assert score["n_labeled_frames"] == 5 and score["table"]["coverage"] == 1.0
    assert rows["x"]["bias"] == pytest.approx(ESTIMATE_ERROR[0] * 1000, abs=1e-3)  # mm
    assert rows["y"]["mae"] == pytest.approx(abs(ESTIMATE_ERROR[1]) * 1000, abs=1e-3)
    assert rows["theta"]["max"] == pytest.approx(ESTIMATE_ERROR[2], abs=1e-4)  # deg
    assert score["table"]["wrong_squares"] == 0
    assert score["paper"]["x"]["mae"] == 0.92
    assert len(score["frames"]) == 5
    assert score["frames"][0]["e_pos_mm"] == pytest.approx(
        float((0.8**2 + 0.4**2) ** 0.5), abs=1e-3
    )
    worst = score["worst"][0]
    assert worst["label_url"] == f"/label?run={seeded.run_id}&frame={worst['frame']}"


def test_more_labels_change_the_table_and_annotators_are_averaged(client, seeded):
    frame = seeded.kept[2]
    label(client, seeded, frame, "ana")
    before = client.get(f"/api/runs/{seeded.run_id}/score").json()
    label(client, seeded, frame, "ben", nudge_px=4.0)  # ben's label sits about 2 mm away
    after = client.get(f"/api/runs/{seeded.run_id}/score").json()
    assert after["n_labels"] == 2 and after["n_labeled_frames"] == 1  # one truth pose per frame
    assert after["table"]["rows"]["x"]["mae"] != before["table"]["rows"]["x"]["mae"]
    assert after["agreement"]["n_pairs"] == 1
    assert 1.0 < after["agreement"]["pairwise"]["distance_mm"]["mean"] < 4.0


def test_errors_csv_and_figures(client, seeded):
    for frame in seeded.kept[:4]:
        label(client, seeded, frame, "ana")
    response = client.get(f"/api/runs/{seeded.run_id}/errors.csv")
    rows = list(csv.DictReader(io.StringIO(response.text)))
    assert [int(r["frame"]) for r in rows] == seeded.kept[:4]
    assert float(rows[0]["e_x_mm"]) == pytest.approx(0.8, abs=1e-3)
    for name in ("cdf", "errors"):
        png = client.get(f"/api/runs/{seeded.run_id}/score/{name}.png")
        assert png.status_code == 200 and png.headers["content-type"] == "image/png"
        assert png.content.startswith(b"\x89PNG")


def test_figures_are_drawn_once_per_version_of_the_errors(client, seeded, monkeypatch):
    from groundgazer import plots

    drawn: list[int] = []
    real = plots.cdf_png_bytes

    def counting(errors):
        drawn.append(len(errors.frame))
        return real(errors)

    monkeypatch.setattr(plots, "cdf_png_bytes", counting)
    for frame in seeded.kept[:2]:
        label(client, seeded, frame, "ana")
    first = client.get(f"/api/runs/{seeded.run_id}/score").json()
    url = first["links"]["cdf_png"]
    assert url.endswith(f"?v={first['figures_version']}")
    one = client.get(url)
    two = client.get(url)
    assert one.status_code == two.status_code == 200 and one.content == two.content
    assert (
        one.headers["content-type"] == "image/png" and "immutable" in one.headers["cache-control"]
    )
    assert drawn == [2]  # the second request came from the cache
    label(client, seeded, seeded.kept[2], "ana")  # a new label: a new version, drawn again
    second = client.get(f"/api/runs/{seeded.run_id}/score").json()
    assert second["figures_version"] != first["figures_version"]
    assert client.get(second["links"]["cdf_png"]).status_code == 200 and drawn == [2, 3]
    stale = client.get(url)  # the old URL still answers, with today's figure, not cached for long
    assert stale.headers["cache-control"] == "no-cache" and drawn == [2, 3]
