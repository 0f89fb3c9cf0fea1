"""A person's labelling session end to end, in Debian's chromium (fixtures: tests/browser/conftest.py).

A finished run is seeded with real simulated frames (``paper`` preset: noise,
blur, JPEG) and estimates = truth + a known error.  The test zooms in, clicks
the four points where the simulator says they are, nudges one with the
keyboard, submits, sees the next frame, labels that one in the top-down view,
and watches the score page's table change.  Screenshots go to
``artifacts/screenshots/``; the page's "next frame shown" times are printed
and written to ``artifacts/screenshots/labeler-timings.json`` (not asserted).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from groundgazer.sim import Simulator, preset
from groundgazer.views import ViewMap
from labeler.synthetic import Clicks, true_clicks
from tests.server.seeding import estimate_from, store_finished_run

pytestmark = pytest.mark.browser

KEPT = (0, 12, 24)  # rendering is the slow part: three frames are enough for a session
ESTIMATE_ERROR = (0.0012, -0.0007, 0.3)  # m, m, deg
NAME = "Ana Tester"


def seed_sim_run(server) -> tuple[int, Simulator]:
    """A finished run whose kept frames are rendered by the simulator; poses = truth + ESTIMATE_ERROR."""
    sim = Simulator(preset("paper"), seed=5, frames=max(KEPT) + 1)
    run_id = store_finished_run(
        server.settings,
        server.engine,
        rig=sim.rig,
        floor=sim.floor,
        poses=[estimate_from(sim.truth(k), ESTIMATE_ERROR) for k in range(len(sim))],
        kept={k: sim.render(k) for k in KEPT},
        source="sim",
        name="labeler session",
        jpeg_quality=92,
    )
    for view in (
        "undistorted",
        "topdown",
    ):  # the server builds each view's remap tables once per run: not now
        assert (
            server.api(
                "GET", f"/api/runs/{run_id}/frames/{KEPT[0]}.jpg", params={"view": view}
            ).status_code
            == 200
        )
    return run_id, sim


def screen_of(page, point_view: np.ndarray) -> tuple[float, float]:
    """Page coordinates of a view pixel (OpenCV convention) under the labeler's current zoom and pan."""
    transform = page.evaluate("window.labeler.transform()")
    box = page.locator("#canvas").bounding_box()
    u, v = point_view
    return (
        box["x"] + transform["tx"] + (u + 0.5) * transform["scale"],
        box["y"] + transform["ty"] + (v + 0.5) * transform["scale"],
    )


def zoom_and_click(page, point_view: np.ndarray, *, min_scale: float = 32.0) -> float:
    """Zoom in around the point with the wheel until at least ``min_scale``, click it exactly; zoom back out."""
    page.keyboard.press("f")
    x, y = screen_of(page, point_view)
    page.mouse.move(x, y)
    for _ in range(30):
        if page.evaluate("window.labeler.transform().scale") >= min_scale:
            break
        page.mouse.wheel(0, -500)
        page.wait_for_timeout(30)
        x, y = screen_of(
            page, point_view
        )  # the wheel zooms about the cursor: the point stays under it
        page.mouse.move(x, y)
    scale = page.evaluate("window.labeler.transform().scale")
    page.mouse.click(*screen_of(page, point_view))
    return scale


def label_frame(page, clicks: Clicks, view: ViewMap | None, screenshots: Path, name: str) -> None:
    points = np.vstack([clicks.crosshair_px[None], clicks.corners_px])
    shown = points if view is None else view.from_raw(points)
    prompts = [
        "crosshair centre (P5)",
        "a corner of its square (P1)",
        "along the x-direction line (P2)",
        "along the other edge (P3)",
    ]
    for index, point in enumerate(shown):
        assert prompts[index] in page.locator("#prompt").inner_text()
        scale = zoom_and_click(page, point)
        assert scale >= 32.0
        if index == 0:
            page.screenshot(path=str(screenshots / f"{name}-zoomed.png"))
            page.keyboard.press("f")  # the loupe and the crosshair cursor over the next target
            page.mouse.move(*screen_of(page, shown[1]))
            page.wait_for_timeout(50)
            page.screenshot(path=str(screenshots / f"{name}-loupe.png"))
    page.wait_for_function("!window.labeler.busy()")
    assert "All four points placed" in page.locator("#prompt").inner_text()


def test_a_labelling_session_end_to_end(make_live_server, page, screenshots):
    server = make_live_server(viser_enabled=False)
    run_id, sim = seed_sim_run(server)
    page.goto(f"{server.url}/label?run={run_id}")
    page.wait_for_selector("#annotator")
    assert "Enter your name" in page.locator("#prompt").inner_text()
    page.fill("#annotator", NAME)
    page.locator("#annotator").press("Tab")  # change -> remembered, first frame offered

    # --- frame 1, raw view: zoom in, click P5, P1, P2, P3, nudge P5 with the keyboard, submit
    page.wait_for_function("window.labeler.transform().frame !== null")
    first = page.evaluate("window.labeler.transform().frame")
    assert first == KEPT[1]  # the middle of the run first
    clicks = true_clicks(sim.render_truth(first), floor=sim.floor)
    label_frame(page, clicks, None, screenshots, "labeler-raw")
    before = page.evaluate("window.labeler.rawPoints()[0]")
    page.keyboard.press("1")
    for _ in range(3):
        page.keyboard.press("ArrowRight")  # 0.1 px per press at this zoom
    page.wait_for_function("!window.labeler.busy()")
    after = page.evaluate("window.labeler.rawPoints()[0]")
    assert after[0] - before[0] == pytest.approx(0.3, abs=1e-6) and after[1] == pytest.approx(
        before[1]
    )
    page.screenshot(path=str(screenshots / "labeler-placed.png"))
    page.keyboard.press("Enter")
    page.wait_for_function(
        f"window.labeler.transform().frame !== null && window.labeler.transform().frame !== {first}"
    )
    assert page.locator("#result-card").is_visible()
    assert not page.locator("#reveal").is_visible()  # blind: the estimate stays hidden
    labels = server.api("GET", f"/api/runs/{run_id}/labels").json()["data"]
    assert len(labels) == 1 and labels[0]["annotator"] == NAME and labels[0]["view"] == "raw"
    truth = sim.truth(first)
    assert abs(labels[0]["x_m"] - truth.x_m) < 1.0e-3 and abs(labels[0]["y_m"] - truth.y_m) < 1.0e-3
    assert abs(labels[0]["theta_deg"] - truth.theta_deg) < 0.3
    page.keyboard.press("r")
    assert page.locator("#reveal").is_visible()
    assert "Δx" in page.locator("#result-diff").inner_text()
    page.screenshot(path=str(screenshots / "labeler-revealed.png"))

    # --- the score page shows one labelled frame
    score_page = page.context.new_page()
    score_page.goto(f"{server.url}/score?run={run_id}")
    score_page.wait_for_function("document.getElementById('stat-frames').textContent === '1'")
    mae_before = score_page.locator("#score-body tr[data-axis='x'] td").nth(2).inner_text()
    score_page.screenshot(path=str(screenshots / "score-one-label.png"), full_page=True)

    # --- frame 2 in the top-down view: clicks there are stored in raw pixels
    page.bring_to_front()  # input to a background tab waits for its (throttled) frames
    second = page.evaluate("window.labeler.transform().frame")
    page.keyboard.press("v")
    page.keyboard.press("v")
    page.wait_for_function("window.labeler.transform().view === 'topdown'")
    page.wait_for_timeout(200)
    clicks = true_clicks(sim.render_truth(second), floor=sim.floor)
    label_frame(page, clicks, ViewMap("topdown", sim.rig), screenshots, "labeler-topdown")
    page.keyboard.press("Enter")
    page.wait_for_function(f"window.labeler.transform().frame !== {second}")
    labels = server.api("GET", f"/api/runs/{run_id}/labels").json()["data"]
    stored = next(label for label in labels if label["frame"] == second)
    assert stored["view"] == "topdown"
    assert np.allclose(
        stored["crosshair_px"], clicks.crosshair_px, atol=0.15
    )  # raw pixels, not top-down ones
    truth = sim.truth(second)
    assert abs(stored["x_m"] - truth.x_m) < 1.0e-3 and abs(stored["y_m"] - truth.y_m) < 1.0e-3

    # --- the score page's table changes
    score_page.bring_to_front()
    score_page.click("#refresh-btn")
    score_page.wait_for_function("document.getElementById('stat-frames').textContent === '2'")
    assert score_page.locator("#score-body tr[data-axis='x'] td").nth(2).inner_text() != mae_before
    score_page.wait_for_function(
        "document.querySelectorAll('#figures img').length === 2 && [...document.querySelectorAll('#figures img')].every(i => i.complete && i.naturalWidth > 0)"
    )
    score_page.screenshot(path=str(screenshots / "score-two-labels.png"), full_page=True)

    # --- frame 3: a wrong corner is refused with the reason; undo and redo; skipping ends the session
    page.bring_to_front()
    third = page.evaluate("window.labeler.transform().frame")
    assert third not in (first, second)
    assert not page.locator("#reveal").is_visible()  # a new last label: hidden until revealed
    page.keyboard.press("r")
    assert page.locator("#reveal").is_visible()
    assert page.evaluate("window.labeler.transform().view") == "topdown"  # the view chosen stays
    page.keyboard.press("v")  # top-down -> raw
    page.wait_for_function("window.labeler.transform().view === 'raw'")
    clicks = true_clicks(sim.render_truth(third), floor=sim.floor)
    q1, q2, q3 = sim.rig.robot_from_pixels(clicks.corners_px)
    diagonal_px = sim.rig.pixels_from_robot(np.array([q2 + q3 - q1]))[0]
    for point in (clicks.crosshair_px, clicks.corners_px[0], diagonal_px, clicks.corners_px[2]):
        page.keyboard.press("f")
        page.mouse.click(*screen_of(page, point))
    page.wait_for_function("!window.labeler.busy()")
    page.keyboard.press("Enter")
    page.wait_for_selector("#message.error")
    assert "a square side is 16.67 cm" in page.locator("#message").inner_text()
    page.screenshot(path=str(screenshots / "labeler-refused.png"))
    assert page.evaluate("window.labeler.rawPoints()[3]") is not None
    page.keyboard.press("Control+z")
    assert page.evaluate("window.labeler.rawPoints()[3]") is None
    assert "other edge (P3)" in page.locator("#prompt").inner_text()
    page.keyboard.press("Control+Shift+z")
    assert page.evaluate("window.labeler.rawPoints()[3]") is not None
    page.keyboard.press("s")
    page.wait_for_function("window.labeler.transform().frame === null")
    assert "Nothing left to label" in page.locator("#prompt").inner_text()
    assert len(server.api("GET", f"/api/runs/{run_id}/labels").json()["data"]) == 2

    timings = page.evaluate("window.labelerStats")
    (screenshots / "labeler-timings.json").write_text(json.dumps(timings, indent=2))
    shown = ", ".join(f"{t:.0f}" for t in timings["nextFrameMs"])
    submits = ", ".join(f"{t:.0f}" for t in timings["submitMs"])
    print(f"\nlabeler: next frame shown after [{shown}] ms; submit [{submits}] ms")
    # the browser logs every 4xx response; the refused submit above is the only one expected
    errors = [
        e for e in page.gg_errors if not ("status of 422" in e and f"/frames/{third}/labels" in e)
    ]
    assert not errors, errors
