"""A person's labelling session in Debian's chromium (fixtures: tests/browser/conftest.py).

A finished run is seeded with simulated frames (``paper`` preset: noise, blur, Bayer, JPEG,
speckle; no mount vibration, so the rig's nominal calibration is the truth and a label's
error is the clicks' alone) and estimates = truth + a known error.  The person clicks each
point 2 px off where the simulator says it is, without zooming: the page opens each frame
on the crosshair's square and refines every click.  Inputs per frame are counted by the page
(``window.labelerStats.inputsPerFrame``) and written to
``artifacts/screenshots/labeler-inputs.json``; screenshots go to ``artifacts/screenshots/``.
"""

from __future__ import annotations

import json
from functools import cache

import numpy as np
import pytest

from groundgazer.geometry import wrap_deg
from groundgazer.sim import Simulator, preset
from groundgazer.sim.presets import with_overrides
from groundgazer.views import ViewMap
from labeler.synthetic import true_clicks
from tests.server.seeding import estimate_from, store_finished_run

pytestmark = pytest.mark.browser

KEPT = (8, 120, 152)  # rendering is the slow part: three frames are enough for a session
ESTIMATE_ERROR = (0.0012, -0.0007, 0.3)  # m, m, deg
NAME = "Ana Tester"
# each click 2 px off the true point, in a different direction per point
OFF_PX = 2.0 * np.array([[np.cos(a), np.sin(a)] for a in np.deg2rad([30.0, 150.0, 250.0, 320.0])])


@cache
def simulated() -> tuple[Simulator, dict[int, np.ndarray]]:
    cfg = with_overrides(
        preset("paper"), vibration_pitch_deg=0.0, vibration_roll_deg=0.0, vibration_height_m=0.0
    )
    sim = Simulator(cfg, seed=21, frames=max(KEPT) + 1)
    return sim, {k: sim.render(k) for k in KEPT}


def seed_sim_run(server) -> tuple[int, Simulator]:
    """A finished run whose kept frames are rendered by the simulator; poses = truth + ESTIMATE_ERROR."""
    sim, frames = simulated()
    run_id = store_finished_run(
        server.settings,
        server.engine,
        rig=sim.rig,
        floor=sim.floor,
        poses=[estimate_from(sim.truth(k), ESTIMATE_ERROR) for k in range(len(sim))],
        kept=frames,
        source="sim",
        name="labeler session",
        jpeg_quality=92,
    )
    for view in (
        "undistorted",
        "topdown",
    ):  # the server builds each view's remap tables once per run: not now
        response = server.api(
            "GET", f"/api/runs/{run_id}/frames/{KEPT[0]}.jpg", params={"view": view}
        )
        assert response.status_code == 200
    return run_id, sim


def true_points(sim: Simulator, frame: int) -> np.ndarray:
    """(4, 2) raw pixels of P5, P1, P2, P3 on a simulated frame."""
    clicks = true_clicks(sim.render_truth(frame), floor=sim.floor)
    return np.vstack([clicks.crosshair_px[None], clicks.corners_px])


def screen_of(page, point_view: np.ndarray) -> tuple[float, float]:
    """Page coordinates of a view pixel (OpenCV convention) under the labeler's current zoom and pan."""
    transform = page.evaluate("window.labeler.transform()")
    box = page.locator("#canvas").bounding_box()
    u, v = point_view
    return (
        box["x"] + transform["tx"] + (u + 0.5) * transform["scale"],
        box["y"] + transform["ty"] + (v + 0.5) * transform["scale"],
    )


def start(page, server, run_id: int, name: str = NAME) -> int:
    page.goto(f"{server.url}/label?run={run_id}")
    page.wait_for_selector("#annotator")
    page.fill("#annotator", name)
    page.locator("#annotator").press("Tab")  # change -> remembered, first frame offered
    page.wait_for_function("window.labeler.transform().frame !== null")
    return page.evaluate("window.labeler.transform().frame")


def click_points(page, points_view: np.ndarray) -> None:
    """Click P5, P1, P2, P3 where given (view pixels), as they are on screen now: no zoom, no pan."""
    prompts = ["(P5)", "(P1)", "(P2)", "(P3)"]
    for prompt, point in zip(prompts, points_view, strict=True):
        assert prompt in page.locator("#prompt").inner_text()
        page.mouse.click(*screen_of(page, point))
    page.wait_for_function("!window.labeler.busy()")


def label_error(label: dict, sim: Simulator, frame: int) -> tuple[float, float, float]:
    truth = sim.truth(frame)
    return (
        abs(label["x_m"] - truth.x_m) * 1000.0,
        abs(label["y_m"] - truth.y_m) * 1000.0,
        abs(float(wrap_deg(label["theta_deg"] - truth.theta_deg))),
    )


def test_four_rough_clicks_and_enter_give_a_label_within_a_tenth_of_a_millimetre(
    make_live_server, page, screenshots
):
    server = make_live_server(viser_enabled=False)
    run_id, sim = seed_sim_run(server)
    first = start(page, server, run_id)
    assert first == KEPT[1]  # the middle of the run first
    # the frame opens on the crosshair's square: all four points on screen, zoomed in from the fit
    scale = page.evaluate("window.labeler.transform().scale")
    assert scale > 1.1 * 1440 / 1920
    truth = true_points(sim, first)
    click_points(page, truth + OFF_PX)
    points = page.evaluate("window.labeler.points()")
    assert all(p["use"] == "refined" and p["refined"] is not None for p in points), points
    assert (
        max(np.hypot(*(np.array(p["refined"]) - t)) for p, t in zip(points, truth, strict=True))
        < 0.5
    )
    assert "moved" in page.locator("#points li").first.inner_text()  # the shift is shown
    page.screenshot(path=str(screenshots / "labeler-refined.png"))
    page.keyboard.press("Enter")
    page.wait_for_function(f"window.labeler.transform().frame !== {first}")

    inputs = page.evaluate("window.labelerStats.inputsPerFrame")
    assert inputs == [{"frame": first, "clicks": 4, "keys": 1, "wheel": 0, "drags": 0}]
    (screenshots / "labeler-inputs.json").write_text(json.dumps(inputs, indent=2))
    labels = server.api("GET", f"/api/runs/{run_id}/labels").json()["data"]
    assert len(labels) == 1 and labels[0]["annotator"] == NAME
    dx, dy, dtheta = label_error(labels[0], sim, first)
    print(
        f"\nlabel from 4 clicks 2 px off: |dx| {dx:.3f} mm, |dy| {dy:.3f} mm, |dtheta| {dtheta:.4f} deg"
    )
    assert dx < 0.1 and dy < 0.1 and dtheta < 0.02
    # both the clicks and the refined points are stored, with the zoom each point was placed at
    stored = labels[0]["points"]
    assert [p["used"] for p in stored] == ["refined"] * 4
    assert np.allclose([p["click_px"] for p in stored], truth + OFF_PX, atol=0.05)
    assert all(p["zoom"] == pytest.approx(scale, rel=1e-3) for p in stored)
    # the result: the expected error of the refined label beside the 1 px figure
    result = page.locator("#result-pose").inner_text()
    assert "expected error" in result and "±1 px clicks" in result
    assert not page.locator("#reveal").is_visible()  # blind: the estimate stays hidden
    page.keyboard.press("r")
    assert "Δx" in page.locator("#result-diff").inner_text()
    assert not page.gg_errors, page.gg_errors


def test_keep_a_raw_click_and_a_refusal_that_goes_when_its_point_moves(make_live_server, page):
    server = make_live_server(viser_enabled=False)
    run_id, sim = seed_sim_run(server)
    frame = start(page, server, run_id)
    truth = true_points(sim, frame)
    # P2 clicked on the diagonal corner: refined there, refused at submit (a square side is too long)
    q1, q2, q3 = sim.rig.robot_from_pixels(truth[1:])
    diagonal = sim.rig.pixels_from_robot(np.array([q2 + q3 - q1]))[0]
    click_points(page, np.vstack([truth[0], truth[1], diagonal, truth[3]]) + OFF_PX)
    page.keyboard.press("Enter")
    page.wait_for_selector("#message.error")
    assert "a square side is 16.67 cm" in page.locator("#message").inner_text()
    page.keyboard.press("1")  # P5 moves: the refusal is about P1-P2, it stays
    page.mouse.click(*screen_of(page, truth[0] + [0.5, 0.5]))
    page.wait_for_function("!window.labeler.busy()")
    assert page.locator("#message").is_visible()
    page.keyboard.press("3")  # P2 moves to the right corner: the refusal goes
    page.mouse.click(*screen_of(page, truth[2] + OFF_PX[2]))
    page.wait_for_function("!window.labeler.busy()")
    assert not page.locator("#message").is_visible()
    # K keeps P2's raw click; K again takes the refined point
    page.keyboard.press("k")
    assert page.evaluate("window.labeler.points()[2].use") == "click"
    assert "raw click" in page.locator("#points li").nth(2).inner_text()
    page.keyboard.press("k")
    assert page.evaluate("window.labeler.points()[2].use") == "refined"
    page.keyboard.press("k")
    page.keyboard.press("Enter")
    page.wait_for_function(f"window.labeler.transform().frame !== {frame}")
    stored = server.api("GET", f"/api/runs/{run_id}/labels").json()["data"][0]["points"]
    assert [p["used"] for p in stored] == ["refined", "refined", "click", "refined"]
    assert stored[2]["used_px"] == stored[2]["click_px"]
    errors = [e for e in page.gg_errors if "status of 422" not in e]  # the refused submit
    assert not errors, errors


def test_previous_frame_by_key_and_browser_back_stay_in_the_labeler(make_live_server, page):
    server = make_live_server(viser_enabled=False)
    run_id, sim = seed_sim_run(server)
    first = start(page, server, run_id)
    click_points(page, true_points(sim, first) + OFF_PX)
    page.keyboard.press("Enter")
    page.wait_for_function(f"window.labeler.transform().frame !== {first}")
    second = page.evaluate("window.labeler.transform().frame")
    page.keyboard.press("n")
    page.wait_for_function(f"![{first}, {second}].includes(window.labeler.transform().frame)")
    third = page.evaluate("window.labeler.transform().frame")
    page.keyboard.press("p")  # previous: the second frame
    page.wait_for_function(f"window.labeler.transform().frame === {second}")
    page.click("#prev-btn")  # previous again: the first, with my label loaded for editing
    page.wait_for_function(f"window.labeler.transform().frame === {first}")
    assert "Editing your label (version 1)" in page.locator("#prompt").inner_text()
    assert page.evaluate("window.labeler.points()[0].use") == "refined"
    assert page.locator("#prev-btn").is_disabled()
    page.go_forward()  # the browser's Forward and Back move through the same frames
    page.wait_for_function(f"window.labeler.transform().frame === {second}")
    page.go_forward()
    page.wait_for_function(f"window.labeler.transform().frame === {third}")
    page.go_back()
    page.wait_for_function(f"window.labeler.transform().frame === {second}")
    assert page.url.endswith(f"/label?run={run_id}&frame={second}")
    assert not page.gg_errors, page.gg_errors


def test_a_frame_marked_not_labelable_is_offered_to_no_annotator_again(
    make_live_server, page, browser
):
    server = make_live_server(viser_enabled=False)
    run_id, _ = seed_sim_run(server)
    marked = start(page, server, run_id)
    page.keyboard.press("u")
    assert page.locator("#mark-menu").is_visible()
    page.keyboard.press("2")  # blurred
    page.wait_for_function(f"window.labeler.transform().frame !== {marked}")
    assert "marked as not labelable" in page.locator("#message").inner_text()
    marks = server.api("GET", f"/api/runs/{run_id}/unlabelable").json()
    assert marks["count"] == 1 and marks["data"][0]["reason"] == "blurred"
    assert marks["data"][0]["frame"] == marked and marks["data"][0]["annotator"] == NAME
    # another annotator, in another browser, goes through every frame: never the marked one
    context = browser.new_context(viewport={"width": 1440, "height": 1000})
    other = context.new_page()
    offered = [start(other, server, run_id, name="Ben Other")]
    while True:
        other.keyboard.press("s")
        other.wait_for_function(
            f"window.labeler.transform().frame !== {offered[-1]} || document.getElementById('prompt').textContent.includes('Nothing left')"
        )
        frame = other.evaluate("window.labeler.transform().frame")
        if frame is None:
            break
        offered.append(frame)
    assert marked not in offered and sorted(offered) == sorted(set(KEPT) - {marked})
    assert "1 marked not labelable" in other.locator("#prompt").inner_text()
    context.close()
    score = server.api("GET", f"/api/runs/{run_id}/score").json()
    assert score["unlabelable"]["frames"] == 1 and score["unlabelable"]["by_reason"]["blurred"] == 1
    assert not page.gg_errors, page.gg_errors


def test_labelling_in_the_top_down_view_stores_raw_pixels_and_the_score_page_follows(
    make_live_server, page, screenshots
):
    server = make_live_server(viser_enabled=False)
    run_id, sim = seed_sim_run(server)
    frame = start(page, server, run_id)
    page.keyboard.press("v")
    page.keyboard.press("v")
    page.wait_for_function("window.labeler.transform().view === 'topdown'")
    page.wait_for_timeout(200)
    topdown = ViewMap("topdown", sim.rig)
    truth = true_points(sim, frame)
    shown = topdown.from_raw(truth) + OFF_PX
    click_points(page, shown)
    # the loupe shows the cursor's neighbourhood in a corner, away from the cursor
    page.keyboard.press("1")
    x, y = screen_of(page, shown[0])
    x, y = x + 25, y + 25  # beside P5: placing it again (over it the cursor would drag it)
    page.mouse.move(x, y)
    page.wait_for_timeout(50)
    if page.evaluate("window.labeler.transform().scale") < 6:
        loupe = page.locator("#loupe").bounding_box()
        assert loupe is not None
        assert not (
            loupe["x"] <= x <= loupe["x"] + loupe["width"]
            and loupe["y"] <= y <= loupe["y"] + loupe["height"]
        )
    page.screenshot(path=str(screenshots / "labeler-topdown-loupe.png"))
    page.keyboard.press("Enter")
    page.wait_for_function(f"window.labeler.transform().frame !== {frame}")
    stored = server.api("GET", f"/api/runs/{run_id}/labels").json()["data"][0]
    assert stored["view"] == "topdown" and stored["points"][0]["view"] == "topdown"
    assert np.hypot(*(np.array(stored["points"][0]["refined_px"]) - truth[0])) < 0.5  # raw pixels
    dx, dy, dtheta = label_error(stored, sim, frame)
    assert dx < 0.2 and dy < 0.2 and dtheta < 0.05
    score_page = page.context.new_page()
    score_page.goto(f"{server.url}/score?run={run_id}")
    score_page.wait_for_function("document.getElementById('stat-frames').textContent === '1'")
    score_page.wait_for_function(
        "document.querySelectorAll('#figures img').length === 2 && [...document.querySelectorAll('#figures img')].every(i => i.complete && i.naturalWidth > 0)"
    )
    score_page.screenshot(path=str(screenshots / "score-one-label.png"), full_page=True)
    assert not page.gg_errors, page.gg_errors
