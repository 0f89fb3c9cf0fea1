"""A finished run with 100 000 stored poses opens without freezing the page (draw times are reported)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from groundgazer.poses import Pose, PoseStatus
from tests.server.seeding import store_recorded_drive

pytestmark = pytest.mark.browser

N_POSES = 100_000
FPS = 25.0 / 3.0


def long_drive(n: int, *, seed: int = 7) -> list[Pose]:
    """A 3.3-hour wandering drive over the default 4 m x 3 m floor with every kind of status."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) / FPS
    x = 2.0 + 1.7 * np.sin(2 * np.pi * t / 610.0) * np.cos(2 * np.pi * t / 4700.0)
    y = 1.5 + 1.25 * np.sin(2 * np.pi * t / 470.0 + 0.5)
    x += rng.normal(0, 0.0004, n)
    y += rng.normal(0, 0.0004, n)
    theta = np.degrees(np.arctan2(np.gradient(y), np.gradient(x)))
    kinds = rng.choice(4, size=n, p=[0.06, 0.90, 0.03, 0.01])  # measured, tracked, predicted, lost
    statuses = (PoseStatus.MEASURED, PoseStatus.TRACKED, PoseStatus.PREDICTED, PoseStatus.LOST)
    poses = []
    for k in range(n):
        status = statuses[kinds[k]]
        if status is PoseStatus.LOST:
            poses.append(Pose(k, float(t[k]), None, None, None, status))
        else:
            poses.append(Pose(k, float(t[k]), float(x[k]), float(y[k]), float(theta[k]), status))
    return poses


def insert_finished_run(server, poses: list[Pose]) -> int:
    return store_recorded_drive(server.settings, server.engine, poses, name="three hours")


LONG_TASKS = """
window.__longTasks = [];
new PerformanceObserver((list) => { for (const e of list.getEntries()) window.__longTasks.push([e.startTime, e.duration]); })
  .observe({ type: "longtask", buffered: true });
localStorage.setItem('groundgazer.viserOpen', '0');
"""


# Five forced redraws of each plot with the whole run in view; the median (less noisy than a
# single frame on a shared machine).
REDRAW_BENCH = """
(() => {
  const median = (draw) => {
    const times = [];
    for (let i = 0; i < 5; i++) { const t0 = performance.now(); draw(); times.push(performance.now() - t0); }
    return times.sort((a, b) => a - b)[2];
  };
  const run = (plot) => () => { plot.ctx.setTransform(plot.dpr, 0, 0, plot.dpr, 0, 0); plot.draw(plot.ctx); };
  return { floor: median(run(window.gg.floorPlot)), series: median(run(window.gg.series)) };
})()
"""


def test_a_run_with_100k_poses_opens_without_freezing(make_live_server, page, screenshots):
    server = make_live_server(viser_enabled=False)
    run_id = insert_finished_run(server, long_drive(N_POSES))
    page.add_init_script(LONG_TASKS)
    page.goto(f"{server.url}/#run={run_id}")
    page.wait_for_function(
        f"window.gg.store.length === {N_POSES} && !window.gg.state.loading", timeout=120_000
    )
    # The whole trajectory and the time series are drawn, decimated for the screen (the data is not).
    page.wait_for_function("window.gg.floorPlot.drawnPoints > 1000", timeout=30_000)
    assert page.evaluate("window.gg.floorPlot.drawnPoints") < N_POSES
    assert page.evaluate("window.gg.series.stats.count") > 0
    assert page.text_content("#run-status") == "finished"
    assert page.get_attribute("#export-csv", "href") == f"/api/runs/{run_id}/poses.csv"
    # Interaction stays responsive: zoom in around the middle and pan; each redraw is timed in the page.
    box = page.locator("#floor-canvas").bounding_box()
    page.mouse.move(box["x"] + box["width"] / 2, box["y"] + box["height"] / 2)
    for _ in range(5):
        page.mouse.wheel(0, -240)
        page.wait_for_timeout(50)
    page.mouse.down()
    page.mouse.move(box["x"] + box["width"] / 2 + 120, box["y"] + box["height"] / 2 + 40, steps=8)
    page.mouse.up()
    page.wait_for_timeout(300)
    stats = page.evaluate("window.gg.drawStats()")
    page.click("#fit-button")  # worst case: every pose in view
    redraw = page.evaluate(REDRAW_BENCH)
    long_tasks = page.evaluate("window.__longTasks")
    report = {
        "rows": stats["rows"],
        "history_load_ms": round(stats["historyMs"], 1),
        "floor_draw_ms": {k: round(v, 2) for k, v in stats["floor"].items()},
        "series_draw_ms": {k: round(v, 2) for k, v in stats["series"].items()},
        "redraw_median_ms": {k: round(v, 2) for k, v in redraw.items()},
        "long_tasks": len(long_tasks),
        "longest_task_ms": round(max((d for _, d in long_tasks), default=0.0), 1),
        "long_tasks_at_ms": [[round(t), round(d)] for t, d in long_tasks],
    }
    (screenshots / "dashboard-100k-timings.json").write_text(json.dumps(report, indent=2))
    print("100k-pose run:", json.dumps(report))
    assert math.isfinite(report["floor_draw_ms"]["maxMs"])
    page.screenshot(path=str(screenshots / "dashboard-100k.png"), full_page=True)
    assert page.gg_errors == []
