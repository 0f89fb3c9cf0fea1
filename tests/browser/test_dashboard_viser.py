"""The viser 3D view: its own page connects and shows the run; the dashboard embeds it."""

from __future__ import annotations

import pytest

pytestmark = pytest.mark.browser

WEBGL_SCREENSHOT_TIMEOUT_MS = (
    120_000  # software WebGL (SwiftShader) on a busy machine is slow to paint
)


def test_viser_page_connects_and_shows_the_scene(live_server, page, screenshots):
    run = live_server.start_run("fakelive:0:10", name="seen in 3D")
    handle = live_server.app.state.viser
    assert (
        handle is not None
        and live_server.viser_url == f"http://127.0.0.1:{live_server.settings.viser_port}"
    )
    page.set_viewport_size({"width": 1100, "height": 720})
    page.goto(live_server.viser_url + "/")
    page.wait_for_selector("canvas", timeout=30_000)
    # The GUI panel is sent by the server over viser's WebSocket: seeing the run's line proves the connection.
    page.get_by_text(f"#{run['id']} seen in 3D").first.wait_for(timeout=30_000)
    page.get_by_text("live, running").first.wait_for(timeout=30_000)
    live_server.wait_for(
        lambda: handle.server.get_clients(), what="the browser to register as a viser client"
    )
    scene = handle.follower.scene
    live_server.wait_for(lambda: scene.segment_count > 5, what="trajectory segments in the scene")
    assert {
        "/floor/blue",
        "/floor/white",
        "/floor/markers",
        "/robot",
        "/robot/heading",
        "/robot/footprint",
    } <= set(scene.nodes)
    page.wait_for_timeout(1500)
    page.screenshot(path=str(screenshots / "viser.png"), timeout=WEBGL_SCREENSHOT_TIMEOUT_MS)
    assert page.gg_errors == []


def test_dashboard_embeds_the_3d_view_with_a_link_to_open_it_alone(live_server, page):
    page.goto(live_server.url + "/")
    frame = page.wait_for_selector("#viser-wrap iframe", state="attached", timeout=15_000)
    assert frame.get_attribute("src") == live_server.viser_url + "/"
    assert page.get_attribute("#viser-open", "href") == live_server.viser_url + "/"
    page.click("#viser-toggle")  # hide: remembered for the next visit
    assert page.is_hidden("#viser-wrap")
    page.reload()
    page.wait_for_selector("#viser-toggle:text('Show')", timeout=15_000)
    assert page.is_hidden("#viser-wrap")
    page.click("#viser-toggle")
    assert page.is_visible("#viser-wrap")
    assert page.gg_errors == []


@pytest.mark.slow
def test_dashboard_with_the_3d_view_loaded(live_server, page, screenshots):
    """A screenshot of the embedded viser view, painted (software WebGL: slow)."""
    live_server.start_run("fakelive:0:10")
    page.goto(live_server.url + "/")
    card = page.locator("#viser-card")
    card.scroll_into_view_if_needed()  # the iframe loads lazily, when near the viewport
    page.frame_locator("#viser-wrap iframe").get_by_text("live, running").first.wait_for(
        timeout=60_000
    )
    page.wait_for_timeout(1500)
    # An element shot: a full-page one leaves the cross-origin iframe blank below the viewport.
    card.screenshot(
        path=str(screenshots / "dashboard-3d-card.png"), timeout=WEBGL_SCREENSHOT_TIMEOUT_MS
    )
    assert page.gg_errors == []


def test_two_browsers_follow_two_runs_in_the_3d_view(live_server, page, browser):
    first = live_server.start_run("fake:30", name="first drive")
    live_server.wait_for(
        lambda: live_server.run(first["id"])["status"] == "finished", what="the first run to end"
    )
    second = live_server.start_run("fakelive:0:10", name="second drive")
    handle = live_server.app.state.viser
    page.goto(live_server.viser_url + "/")
    other_context = browser.new_context(viewport={"width": 1100, "height": 720})
    other = other_context.new_page()
    other.goto(live_server.viser_url + "/")
    live_server.wait_for(
        lambda: len(handle.followers.followers) == 2, what="two viser clients with a follower each"
    )
    a, b = handle.followers.followers
    assert a.run_dropdown is not b.run_dropdown  # each browser has its own controls
    a.choose(first["id"])  # as if the first browser picked the finished run in its Run menu
    live_server.wait_for(
        lambda: a.state.run is not None and a.state.run.id == first["id"], what="A on run 1"
    )
    live_server.wait_for(
        lambda: b.state.run is not None and b.state.run.id == second["id"], what="B on run 2"
    )
    assert a.scene is not b.scene and len(a.scene.track) == 30

    # each page shows its own run in its own panel (which page is A depends on which connected first)
    def shown() -> list[tuple[int, int]]:
        return [
            (p.get_by_text("(replay, finished)").count(), p.get_by_text("(live, running)").count())
            for p in (page, other)
        ]

    live_server.wait_for(
        lambda: sorted(shown()) == [(0, 1), (1, 0)] or None,
        timeout_s=60.0,
        what="one page replaying run 1, the other following run 2",
    )
    other_context.close()
    live_server.wait_for(
        lambda: len(handle.followers.followers) == 1, what="the closed browser's follower to go"
    )
