"""The dashboard at ``/`` in a real browser: live poses, the trajectory plot, the run form, bad input."""

from __future__ import annotations

import contextlib
import re

import pytest
from playwright.sync_api import TimeoutError as PlaywrightTimeout

pytestmark = pytest.mark.browser


def open_dashboard(page, url: str, *, run_id: int | None = None, viser: bool = False) -> None:
    """Open the dashboard; the 3D card starts collapsed unless ``viser`` (software WebGL is slow here)."""
    if not viser:
        page.add_init_script("localStorage.setItem('groundgazer.viserOpen', '0')")
    page.goto(url + "/" + (f"#run={run_id}" if run_id is not None else ""))


def rows(page) -> int:
    return page.evaluate("window.gg.store.length")


def drawn_points(page) -> int:
    return page.evaluate("window.gg.floorPlot.drawnPoints")


def assert_page_has_the_stored_history(page, stored: list[dict]) -> None:
    """The page's rows are the stored rows (frames and positions): nothing missed, nothing twice."""
    expected = [p["frame"] for p in stored]
    with contextlib.suppress(PlaywrightTimeout):  # then the comparison below shows what differs
        page.wait_for_function(f"window.gg.store.length === {len(expected)}", timeout=15_000)
    frames = page.evaluate("Array.from(window.gg.store.frame.subarray(0, window.gg.store.length))")
    assert frames == expected
    xs = page.evaluate("Array.from(window.gg.store.x.subarray(0, window.gg.store.length))")
    assert xs == pytest.approx([p["x_m"] for p in stored])


def test_live_run_shows_changing_poses_and_a_growing_trajectory(live_server, page, screenshots):
    run = live_server.start_run("fakelive:0:10", name="live drive")
    open_dashboard(page, live_server.url)
    page.wait_for_function(
        "document.getElementById('run-title').textContent.includes('live drive')"
    )
    page.wait_for_function("document.getElementById('v-x').textContent !== '—'", timeout=10_000)
    first_x = page.text_content("#v-x")
    first_points = drawn_points(page)
    page.wait_for_function(
        f"document.getElementById('v-x').textContent !== {first_x!r}", timeout=10_000
    )
    page.wait_for_function(f"window.gg.floorPlot.drawnPoints > {first_points} + 5", timeout=10_000)
    assert page.text_content("#v-status") == "measured"
    # every pose says how sure it is
    assert page.text_content("#v-sigma-x") == "mm ± 0.050"
    assert page.text_content("#v-sigma-theta") == "deg ± 0.010"
    assert page.get_attribute("#conn", "data-state") == "open"
    assert page.get_attribute("#run-status", "data-status") == "running"
    # the latest camera frame is shown and refreshed
    page.wait_for_selector("#live-image:not([hidden])", timeout=10_000)
    first_src = page.get_attribute("#live-image", "src")
    page.wait_for_function(
        f"document.getElementById('live-image').getAttribute('src') !== {first_src!r}",
        timeout=10_000,
    )
    # live stats arrive from GET /api/runs/{id}
    page.wait_for_function("document.getElementById('v-fps').textContent !== '—'", timeout=10_000)
    # the localizer's time and, beside it, each frame's arrival-to-pose percentiles
    page.wait_for_function("document.getElementById('v-path').textContent !== '—'", timeout=10_000)
    assert float(page.text_content("#v-path")) >= 0
    assert re.fullmatch(r"p95 \d+ · p99 \d+ ms", page.text_content("#v-path-tail"))
    assert re.fullmatch(r"ms · p95 \d+\.\d", page.text_content("#v-latency-p95"))
    # the time series and export links
    assert page.get_attribute("#export-csv", "href") == f"/api/runs/{run['id']}/poses.csv"
    assert page.get_attribute("#export-tum", "href") == f"/api/runs/{run['id']}/poses.tum"
    page.screenshot(path=str(screenshots / "dashboard-live.png"), full_page=True)
    assert page.gg_errors == []


def test_starting_and_stopping_a_run_from_the_form(live_server, page, screenshots):
    open_dashboard(page, live_server.url)
    page.fill("#source-input", "fakelive:0:10")
    page.fill("input[name=name]", "from the form")
    page.click("#start-button")
    item = page.locator("#runs-list li", has_text="from the form")
    item.wait_for(timeout=10_000)
    page.wait_for_function(
        "document.getElementById('run-title').textContent.includes('from the form')"
    )
    page.wait_for_function("window.gg.store.length > 3", timeout=10_000)
    assert item.locator(".badge").text_content() == "running"
    run_id = int(item.get_attribute("data-run-id"))
    assert live_server.run(run_id)["status"] == "running"

    page.click("#stop-button")
    page.wait_for_function(
        "document.getElementById('run-status').textContent === 'stopped'", timeout=15_000
    )
    assert live_server.run(run_id)["status"] == "stopped"
    page.wait_for_function(
        "document.querySelector('#runs-list li .badge').textContent === 'stopped'", timeout=10_000
    )
    assert page.is_hidden("#stop-button")
    assert_page_has_the_stored_history(page, live_server.stored_poses(run_id))
    page.screenshot(path=str(screenshots / "dashboard-stopped.png"), full_page=True)
    assert page.gg_errors == []


def test_bad_input_shows_the_servers_reason_and_the_running_run_continues(
    live_server, page, screenshots, tmp_path
):
    run = live_server.start_run("fakelive:0:10", name="keeps going")
    open_dashboard(page, live_server.url, run_id=run["id"])
    page.wait_for_function("window.gg.store.length > 3", timeout=10_000)
    broken_video = tmp_path / "broken.mp4"
    broken_video.write_bytes(b"this is not a video" * 100)
    for source in ("/no/such/drive.mp4", str(broken_video)):
        expected = live_server.api("POST", "/api/runs", json={"source": source})
        assert expected.status_code == 400
        reason = expected.json()["detail"]
        page.fill("#source-input", source)
        page.click("#start-button")
        page.wait_for_function(
            f"document.getElementById('form-error').textContent === {reason!r}", timeout=10_000
        )
        assert page.is_visible("#form-error")
    page.screenshot(path=str(screenshots / "dashboard-bad-input.png"), full_page=True)
    # nothing else happened: still the one run, still running, still streaming to the page
    runs = live_server.api("GET", "/api/runs").json()
    assert runs["count"] == 1 and runs["data"][0]["status"] == "running"
    before = rows(page)
    page.wait_for_function(f"window.gg.store.length > {before} + 5", timeout=10_000)
    assert page.get_attribute("#run-status", "data-status") == "running"
    # 400 responses are logged by the browser as failed loads; nothing else may be
    assert [e for e in page.gg_errors if "400 (Bad Request)" not in e] == []


def test_the_page_reconnects_and_refetches_what_it_missed(live_server, page):
    run = live_server.start_run("fakelive:0:10")
    open_dashboard(page, live_server.url, run_id=run["id"])
    page.wait_for_function("window.gg.store.length > 3", timeout=10_000)
    # Drop the stream the way a restart does; the page must come back by itself and fill the gap.
    page.evaluate("window.gg.socket.ws.close()")
    page.wait_for_function(
        "document.getElementById('conn').dataset.state !== 'open'", timeout=5_000
    )
    page.wait_for_function(
        "document.getElementById('conn').dataset.state === 'open'", timeout=15_000
    )
    before = rows(page)
    page.wait_for_function(f"window.gg.store.length > {before} + 5", timeout=10_000)
    # Once the run ends the page holds exactly the stored history: nothing missed, nothing twice.
    live_server.api("POST", f"/api/runs/{run['id']}/stop")

    assert_page_has_the_stored_history(page, live_server.stored_poses(run["id"]))


def test_several_tabs_follow_the_same_run(live_server, browser):
    run = live_server.start_run("fakelive:0:10")
    context = browser.new_context(viewport={"width": 1280, "height": 900})
    context.add_init_script("localStorage.setItem('groundgazer.viserOpen', '0')")
    try:
        tabs = [context.new_page() for _ in range(3)]
        for tab in tabs:
            tab.goto(f"{live_server.url}/#run={run['id']}")
        for tab in tabs:
            tab.wait_for_function("window.gg.store.length > 3", timeout=15_000)
        live_server.wait_for(
            lambda: live_server.run(run["id"])["live"]["ws_clients"] == 3, what="three live viewers"
        )
        counts = [rows(tab) for tab in tabs]
        for tab, count in zip(tabs, counts, strict=True):
            tab.wait_for_function(f"window.gg.store.length > {count} + 5", timeout=15_000)
    finally:
        context.close()


def test_a_stored_run_s_sigmas_and_reasons_reach_the_page_past_its_first_thousand_rows(
    make_live_server, page
):
    """The history arrives in pages into a store that grows; every column must come along (the
    sigmas and reasons once stayed in the first 1,024 rows, and the tiles then showed none)."""
    from groundgazer.poses import Pose, PoseReason, PoseStatus
    from tests.server.seeding import store_recorded_drive

    server = make_live_server(viser_enabled=False)
    n = 5000
    poses = [
        Pose(
            k,
            k / 8.33,
            1.0 + 0.0002 * k,
            1.5,
            0.0,
            PoseStatus.PREDICTED if k % 7 == 0 else PoseStatus.TRACKED,
            sigma_x_mm=0.01 + k * 1e-5,
            sigma_y_mm=0.02,
            sigma_theta_deg=0.003,
            reason=PoseReason.NO_LASER if k % 7 == 0 else PoseReason.NONE,
        )
        for k in range(n)
    ]
    run_id = store_recorded_drive(server.settings, server.engine, poses, name="with sigmas")
    open_dashboard(page, server.url, run_id=run_id)
    page.wait_for_function(
        f"window.gg.store.length === {n} && !window.gg.state.loading", timeout=30_000
    )
    sigmas = page.evaluate("Array.from(window.gg.store.sigmaX.subarray(0, window.gg.store.length))")
    assert sigmas == pytest.approx([p.sigma_x_mm for p in poses])
    reasons = page.evaluate(
        "Array.from({length: window.gg.store.length}, (_, i) => window.gg.store.reasonName(i))"
    )
    assert reasons == [str(p.reason) for p in poses]
    assert page.text_content("#v-sigma-x") == f"mm ± {poses[-1].sigma_x_mm:.3f}"
