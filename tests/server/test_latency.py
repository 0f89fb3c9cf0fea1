"""The live latency window: the percentiles a run's stats report (``server.latency``)."""

from __future__ import annotations

import pytest

from server.latency import LatencyWindow


def test_percentiles_of_known_latencies():
    window = LatencyWindow(size=300)
    for ms in range(1, 101):  # 1, 2, ..., 100 ms, in shuffled order
        window.add(float((ms * 37) % 100 + 1))
    stats = window.percentiles()
    assert stats is not None
    # linear interpolation between the nearest ranks: rank 0.5 * 99 = 49.5 -> 50.5 ms
    assert (stats.p50_ms, stats.p95_ms, stats.p99_ms, stats.frames) == (50.5, 95.05, 99.01, 100)


def test_two_slow_frames_in_a_hundred_show_in_the_p99_not_in_the_p95():
    window = LatencyWindow()
    for ms in [20.0] * 49 + [400.0] + [20.0] * 49 + [400.0]:
        window.add(ms)
    stats = window.percentiles()
    assert stats is not None
    assert (stats.p50_ms, stats.p95_ms, stats.p99_ms) == (20.0, 20.0, 400.0)


def test_the_window_keeps_only_the_newest_latencies():
    window = LatencyWindow(size=10)
    for _ in range(50):
        window.add(500.0)  # an old slow stretch, e.g. the first frame's search
    for _ in range(10):
        window.add(15.0)
    stats = window.percentiles()
    assert stats is not None and len(window) == 10
    assert (stats.p50_ms, stats.p99_ms) == (15.0, 15.0)


def test_empty_window_has_no_percentiles_and_bad_size_is_refused():
    assert LatencyWindow().percentiles() is None
    with pytest.raises(ValueError, match="at least 1"):
        LatencyWindow(size=0)
