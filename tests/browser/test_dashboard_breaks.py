"""The dashboard's plots with a looping drive and a few wild poses: the trajectory breaks at the
restart (no line across the floor), the time series keep their scale (the wild values are marked
off scale and counted, not allowed to flatten the rest), tick labels stay inside the canvas."""

from __future__ import annotations

import contextlib

import pytest
from playwright.sync_api import TimeoutError as PlaywrightTimeout

from groundgazer.floor import default_floor
from groundgazer.poses import Pose, PoseStatus
from server.models import utc_now
from server.testing import small_rig
from tests.server.seeding import store_finished_run

pytestmark = pytest.mark.browser

WILD = (30, 31, 32)  # frames with a pose 40 m off the floor


def looping_drive() -> list[Pose]:
    """Two laps of the same 3 m straight line at 0.3 m/s and 10 frames/s (the second starts over
    at frame 100), with three wild poses in the first lap."""
    poses = []
    for k in range(200):
        lap_k = k % 100
        y = 40.0 if k in WILD else 1.5 + 0.0005 * lap_k
        poses.append(Pose(k, k / 10.0, 0.5 + 0.03 * lap_k, y, 0.0, PoseStatus.MEASURED, True))
    return poses


def test_a_restart_breaks_the_trajectory_and_wild_poses_do_not_flatten_the_series(
    live_server, page, screenshots
):
    run_id = store_finished_run(
        live_server.settings,
        live_server.engine,
        rig=small_rig(),
        floor=default_floor(),
        poses=looping_drive(),
        source="sim",
        name="two laps",
        source_fps=10.0,
        stopped_at=utc_now(),
    )
    page.add_init_script("localStorage.setItem('groundgazer.viserOpen', '0')")
    page.goto(f"{live_server.url}/#run={run_id}")
    page.wait_for_function("window.gg.store.length === 200", timeout=15_000)
    page.wait_for_function("window.gg.floorPlot.segments > 0")
    page.evaluate("window.gg.floorPlot.fit && window.gg.floorPlot.fit()")
    # on the floor: lap 1 before the wild poses, lap 1 after them, lap 2 after the restart (the
    # wild poses make a fourth piece, 38 m off the floor, out of view once the fitted view is
    # drawn: waited for, not slept for, as a loaded machine draws it late)
    with contextlib.suppress(PlaywrightTimeout):
        page.wait_for_function("window.gg.floorPlot.segments === 3", timeout=5_000)
    assert page.evaluate("window.gg.floorPlot.segments") == 3
    breaks = page.evaluate("Array.from(window.gg.store.segmentBreaks())")
    assert [i for i, b in enumerate(breaks) if b] == [30, 33, 100]
    # y: the three wild poses are off scale, counted; the rest keeps a millimetre scale
    page.wait_for_function("window.gg.series.clipped && window.gg.series.clipped.y === 3")
    assert page.evaluate("window.gg.series.clipped.x") == 0
    assert page.evaluate("window.gg.series.left") >= 64  # the margin fits the widest label
    page.locator("#series-canvas").scroll_into_view_if_needed()
    page.screenshot(path=str(screenshots / "dashboard-breaks.png"), full_page=True)
    assert not page.gg_errors, page.gg_errors
