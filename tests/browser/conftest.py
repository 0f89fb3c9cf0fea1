"""Fixtures for browser tests: Debian's chromium through Playwright, a live server, a screenshots folder.

- ``browser`` (session): headless chromium at /usr/bin/chromium.  Skips loudly
  when it is missing; with the environment variable ``CI`` set it fails instead.
- ``page``: a fresh 1440x1000 page; ``page.gg_errors`` collects console errors
  and uncaught exceptions (assert it is empty at the end of a test).
- ``make_live_server(**settings)``: a real uvicorn serving
  ``create_app(Settings(data_dir=tmp, port=free, viser_port=free, ...))`` on
  127.0.0.1 in a thread; returns a ``LiveServer`` (``url``, ``viser_url``,
  ``api()``, ``start_run()``, ``run()``, ``stored_poses()``, ``wait_for()``).  Fake localizer and sources by
  default (``fake=False`` for the real localizer and simulator).  Stopped
  cleanly (every run stopped, poses flushed, viser down) after the test.
- ``live_server``: ``make_live_server()`` with the defaults.
- ``screenshots``: ``artifacts/screenshots/`` (gitignored); save PNGs there and look at them.

Fake sources (``server.testing``): ``fakelive:0:10`` is an endless live source at
10 frames/s, ``fake:N`` N recorded frames; the fake localizer's pose of frame k
is x = 1 + 0.01 k m, y = 2 - 0.005 k m, theta = 3 k deg.  With ``fake=True`` the
settings' ``default_rig`` / ``default_floor`` are set, so a run needs only a source.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import httpx
import pytest

CHROMIUM = Path("/usr/bin/chromium")
CHROMIUM_ARGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]
PROJECT_ROOT = Path(__file__).resolve().parents[2]
SCREENSHOTS = PROJECT_ROOT / "artifacts" / "screenshots"


@pytest.fixture(
    scope="package"
)  # package: Playwright's sync loop ends with tests/browser, so later asyncio.run() works
def browser():
    """Headless Debian chromium (Playwright); skips loudly where it is missing, fails in CI."""
    if not CHROMIUM.is_file():
        message = f"browser tests need Debian's chromium at {CHROMIUM} (apt-get install chromium); NOT RUN"
        if os.environ.get("CI"):
            pytest.fail(message)
        pytest.skip(message)
    from playwright.sync_api import sync_playwright

    with sync_playwright() as playwright:
        browser = playwright.chromium.launch(executable_path=str(CHROMIUM), args=CHROMIUM_ARGS)
        yield browser
        browser.close()


@pytest.fixture
def page(browser):
    """A fresh page (own context: own storage) with ``page.gg_errors``: console errors and page exceptions."""
    context = browser.new_context(viewport={"width": 1440, "height": 1000})
    page = context.new_page()
    errors: list[str] = []

    def on_console(message) -> None:
        if message.type == "error":
            where = (message.location or {}).get("url", "")
            errors.append(f"console: {message.text}" + (f" ({where})" if where else ""))

    page.on("console", on_console)
    page.on("pageerror", lambda error: errors.append(f"page error: {error}"))
    page.gg_errors = errors
    yield page
    context.close()


@pytest.fixture(scope="session")
def screenshots() -> Path:
    """``artifacts/screenshots/`` under the project root (gitignored)."""
    SCREENSHOTS.mkdir(parents=True, exist_ok=True)
    return SCREENSHOTS


@dataclass
class LiveServer:
    """A running server: base ``url`` (``http://127.0.0.1:PORT``), ``viser_url`` (None when viser is off)."""

    url: str
    viser_url: str | None
    app: Any
    settings: Any
    rig_path: str
    floor_path: str

    def api(self, method: str, path: str, **kwargs) -> httpx.Response:
        """One HTTP request to the server (``path`` starts with ``/``)."""
        return httpx.request(method, self.url + path, timeout=30.0, **kwargs)

    def start_run(self, source: str, **fields) -> dict:
        """``POST /api/runs``; the created run (fails the test on a 4xx/5xx)."""
        response = self.api("POST", "/api/runs", json={"source": source, **fields})
        assert response.status_code == 201, response.text
        return response.json()

    def run(self, run_id: int) -> dict:
        return self.api("GET", f"/api/runs/{run_id}").json()

    def wait_for(
        self, check: Callable[[], Any], *, timeout_s: float = 30.0, what: str = "condition"
    ) -> Any:
        """Poll ``check()`` until it returns something truthy; that value (fails after ``timeout_s``)."""
        from server.testing import wait_until

        return wait_until(check, timeout_s=timeout_s, what=what, poll_s=0.1)

    def stored_poses(self, run_id: int, *, timeout_s: float = 30.0) -> list[dict]:
        """The pose rows of an ended run, once all are written (the recorder flushes in batches)."""

        def complete() -> list[dict] | None:
            run = self.run(run_id)
            rows = self.api("GET", f"/api/runs/{run_id}/poses?limit=100000").json()["data"]
            return rows if run["status"] != "running" and len(rows) == run["frames"] else None

        return self.wait_for(complete, timeout_s=timeout_s, what=f"run {run_id}'s rows on disk")

    @property
    def manager(self):
        return self.app.state.manager

    @property
    def engine(self):
        return self.app.state.engine


@pytest.fixture
def make_live_server(tmp_path) -> Iterator[Callable[..., LiveServer]]:
    """Factory: ``make_live_server(fake=True, **settings) -> LiveServer`` (stopped after the test)."""
    from server.app import create_app
    from server.settings import Settings
    from server.testing import (
        FakeLocalizer,
        ServerThread,
        fake_source_factory,
        free_port,
        write_rig_and_floor,
    )

    started: list[ServerThread] = []

    def make(*, fake: bool = True, **overrides) -> LiveServer:
        index = len(started)
        rig_path, floor_path = write_rig_and_floor(tmp_path / f"inputs{index}")
        fields: dict[str, Any] = dict(
            data_dir=tmp_path / f"data{index}",
            port=free_port(),
            viser_port=free_port(),
            pose_flush_interval_s=0.2,
        )
        if fake:  # the fake sources need a rig and floor; the simulator brings its own
            fields.update(default_rig=rig_path, default_floor=floor_path)
        fields.update(overrides)
        settings = Settings(**fields)
        factories = (
            dict(localizer_factory=FakeLocalizer.factory(), source_factory=fake_source_factory)
            if fake
            else {}
        )
        app = create_app(settings, **factories)
        thread = ServerThread(app, port=settings.port)
        url = thread.__enter__()
        started.append(thread)
        handle = app.state.viser
        viser_url = handle.url if handle is not None else None
        return LiveServer(url, viser_url, app, settings, rig_path, floor_path)

    yield make
    for thread in reversed(started):
        thread.__exit__(None, None, None)


@pytest.fixture
def live_server(make_live_server) -> LiveServer:
    """A server with the fake localizer and sources, viser on, default rig and floor set."""
    return make_live_server()
