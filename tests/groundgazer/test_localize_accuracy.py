"""Accuracy on fixed-seed drives of the realistic presets, against the bars of docs/benchmarks.md.

Short versions of ``groundgazer bench`` (the same code: ``bench.run_preset``),
so that every test run sees an accuracy regression: 30 ``paper`` frames and 8
``hard`` ones in the default suite (about 20 s of rendering, cached between
runs in pytest's cache dir); a longer ``hard`` drive is marked slow.  The full
200-frame benchmark is ``groundgazer bench``.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import pytest

from groundgazer.bench import PresetResult, run_preset


@dataclass(frozen=True)
class Bars:
    """The most a preset may show (mm for x and y, deg for theta); None where there is no bar."""

    mae_mm: float
    p99_mm: float
    max_mm: float | None
    theta_mae_deg: float
    theta_p99_deg: float | None
    min_coverage: float


# docs/benchmarks.md and docs/localizer.md, "bar (brief)"; never a wrong square on either.
BARS = {
    "paper": Bars(
        mae_mm=0.2, p99_mm=1.0, max_mm=2.0, theta_mae_deg=0.05, theta_p99_deg=0.2, min_coverage=1.0
    ),
    "hard": Bars(
        mae_mm=0.5,
        p99_mm=2.5,
        max_mm=None,
        theta_mae_deg=0.15,
        theta_p99_deg=None,
        min_coverage=0.99,
    ),
}


@pytest.fixture
def one_cv2_thread():
    """``run_preset`` times on one core (``cv2.setNumThreads(1)``); give the other tests theirs back."""
    threads = cv2.getNumThreads()
    yield
    cv2.setNumThreads(threads)


@pytest.mark.parametrize(
    ("preset", "frames"),
    [
        ("paper", 30),
        ("hard", 8),
        pytest.param("hard", 30, marks=pytest.mark.slow),
    ],
)
def test_preset_drive_meets_the_bars(preset, frames, rendered_drive, one_cv2_thread) -> None:
    folder = rendered_drive(preset, frames=frames, seed=0)
    result = run_preset(preset, frames=frames, seed=0, cache_dir=folder.parent, progress=False)
    table, bars = result.table, BARS[preset]
    report = describe(result)
    assert table.n_frames == frames, report
    assert table.wrong_squares == 0, report
    assert table.coverage >= bars.min_coverage, report
    for axis in (table.x_mm, table.y_mm):
        assert axis.mae <= bars.mae_mm, report
        assert axis.p99 <= bars.p99_mm, report
        assert bars.max_mm is None or axis.max <= bars.max_mm, report
    assert table.theta_deg.mae <= bars.theta_mae_deg, report
    assert bars.theta_p99_deg is None or table.theta_deg.p99 <= bars.theta_p99_deg, report


def describe(result: PresetResult) -> str:
    """The bench's table and statuses, shown when a bar is missed."""
    statuses = ", ".join(f"{name} {n}" for name, n in sorted(result.status_counts.items()))
    title = f"preset {result.preset}, {result.frames} frames, seed {result.seed}"
    return "\n" + result.table.format(title=title) + f"\nstatuses: {statuses}"
