"""The API docs (``/docs``, ``/redoc``, the top bar's "API" link) render with no network.

Every request that does not go to the local server is aborted (a lab without internet);
the pages must still show the API, and must not even have tried a CDN.
"""

from __future__ import annotations

from urllib.parse import urlparse

import pytest

pytestmark = pytest.mark.browser

LOCAL_HOSTS = {"127.0.0.1", "localhost"}


def offline(page) -> list[str]:
    """Abort every request to another host; the aborted URLs."""
    blocked: list[str] = []

    def handle(route) -> None:
        if urlparse(route.request.url).hostname in LOCAL_HOSTS:
            route.continue_()
        else:
            blocked.append(route.request.url)
            route.abort()

    page.route("**/*", handle)
    return blocked


def test_swagger_ui_and_redoc_render_offline(live_server, page, screenshots):
    blocked = offline(page)
    page.goto(f"{live_server.url}/docs")
    title = page.locator(".swagger-ui .info .title")
    title.wait_for(timeout=20_000)
    assert "GroundGazer" in title.inner_text()
    page.locator(".opblock-tag", has_text="labels").first.wait_for()
    page.screenshot(path=str(screenshots / "docs-offline.png"))

    page.goto(f"{live_server.url}/redoc")
    heading = page.locator("h1", has_text="GroundGazer")
    heading.wait_for(timeout=30_000)
    assert page.get_by_text("Refine Click").count() > 0  # the operations are there
    page.screenshot(path=str(screenshots / "redoc-offline.png"))
    assert not blocked, f"the docs pages asked the network for {blocked}"
    assert not page.gg_errors, page.gg_errors


def test_the_top_bar_api_link_opens_the_docs_offline(live_server, page):
    blocked = offline(page)
    page.goto(f"{live_server.url}/label")
    with page.context.expect_page() as opened:
        page.click("nav.topnav a[href='/docs']")
    docs = opened.value
    offline(docs)
    docs.locator(".swagger-ui .info .title").wait_for(timeout=20_000)
    assert "GroundGazer" in docs.locator(".swagger-ui .info .title").inner_text()
    assert not blocked, blocked
