"""Tracking, anchoring and failure handling of the Localizer on a short simulated drive."""

from __future__ import annotations

from dataclasses import replace
from functools import lru_cache

import numpy as np
import pytest

from groundgazer.geometry import wrap_deg
from groundgazer.localize import Localizer, LocalizerConfig
from groundgazer.localize import localizer as localizer_module
from groundgazer.localize import measure as measure_module
from groundgazer.poses import PoseStatus
from groundgazer.sim import Simulator, preset

FRAMES = 10


@lru_cache(maxsize=1)
def drive() -> Simulator:
    # supersampling 2 keeps rendering fast; everything else is the paper preset
    return Simulator(replace(preset("paper"), supersampling=2), seed=2, frames=40)


@lru_cache(maxsize=FRAMES)
def frame(k: int) -> np.ndarray:
    return drive().render(k)


def error_mm(pose, k: int) -> float:
    truth = drive().truth(k)
    return float(np.hypot(pose.x_m - truth.x_m, pose.y_m - truth.y_m) * 1000)


def test_tracking_follows_square_jumps_without_markers(monkeypatch: pytest.MonkeyPatch) -> None:
    sim = drive()
    squares = {sim.truth(k).square for k in range(FRAMES)}
    assert len(squares) >= 2, "the drive should cross a square boundary in these frames"
    real_detect = localizer_module.detect_markers
    calls = []

    def first_frame_only(image, **kwargs):
        calls.append(1)
        return real_detect(image, **kwargs) if len(calls) == 1 else []

    monkeypatch.setattr(localizer_module, "detect_markers", first_frame_only)
    localizer = Localizer(sim.rig, sim.floor, config=LocalizerConfig(marker_every=1000))
    for k in range(FRAMES):
        result = localizer.process(frame(k), t=k / sim.fps, frame=k)
        assert result.pose.status == (PoseStatus.MEASURED if k == 0 else PoseStatus.TRACKED)
        assert result.pose.square == sim.truth(k).square
        assert error_mm(result.pose, k) < 1.0


def test_anchoring_revises_the_poses_before_the_first_marker(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    sim = drive()
    real_detect = localizer_module.detect_markers
    seen = {"n": 0}

    def blind_for_three_frames(image, **kwargs):
        seen["n"] += 1
        return [] if seen["n"] <= 3 else real_detect(image, **kwargs)

    monkeypatch.setattr(localizer_module, "detect_markers", blind_for_three_frames)
    localizer = Localizer(sim.rig, sim.floor)
    results = [localizer.process(frame(k), t=k / sim.fps, frame=k) for k in range(5)]
    for r in results[:3]:
        assert not r.pose.anchored and r.pose.square is None and r.anchor_correction is None
        assert r.pose.status == PoseStatus.TRACKED
    # the first pose is in the start frame: within a square of its origin, heading within 45 deg
    first = results[0].pose
    s = sim.floor.square_size_m
    assert 0 <= first.x_m < s and 0 <= first.y_m < s and abs(first.theta_deg) <= 45
    correction = results[3].anchor_correction
    assert correction is not None and results[3].pose.anchored
    assert correction.angle_deg % 90 == pytest.approx(0.0, abs=1e-9)
    assert np.allclose(
        np.asarray(correction.translation_m) / s, np.round(np.asarray(correction.translation_m) / s)
    )
    assert results[4].anchor_correction is None
    revised = localizer.revised_poses()
    for k, pose in enumerate(revised):
        assert pose.anchored and pose.square == sim.truth(k).square
        assert error_mm(pose, k) < 1.0
        assert abs(wrap_deg(pose.theta_deg - sim.truth(k).theta_deg)) < 0.1


@pytest.mark.parametrize(
    "fallback, status, source, tolerance_mm",
    [
        # the robot origin's pixel moved by this frame's camera vibration (from the homography)
        ("vibration", PoseStatus.TRACKED, "vibration", 0.5),
        # the paper's mean of recent crosshair pixels: off by the vibration, a few mm
        ("recent", PoseStatus.TRACKED, "recent", 5.0),
        # constant velocity: drifts with the robot's acceleration
        ("predict", PoseStatus.PREDICTED, "none", 5.0),
    ],
)
def test_crosshair_hidden_falls_back(
    monkeypatch: pytest.MonkeyPatch,
    fallback: str,
    status: PoseStatus,
    source: str,
    tolerance_mm: float,
) -> None:
    sim = drive()
    real_fit = measure_module._fit_laser
    hidden = {4}
    state = {"k": -1}

    def laser_hidden(*args, **kwargs):
        return None if state["k"] in hidden else real_fit(*args, **kwargs)

    monkeypatch.setattr(measure_module, "_fit_laser", laser_hidden)
    localizer = Localizer(sim.rig, sim.floor, config=LocalizerConfig(crosshair_fallback=fallback))
    for k in range(6):
        state["k"] = k
        result = localizer.process(frame(k), t=k / sim.fps, frame=k)
        if k in hidden:
            assert result.pose.status == status
            assert result.crosshair_source == source
            assert error_mm(result.pose, k) < tolerance_mm
        else:
            assert result.crosshair_source == "laser"


def test_nothing_visible_predicts_then_is_lost_then_recovers() -> None:
    sim = drive()
    # predictions for up to three frame times after the last measured pose
    config = LocalizerConfig(max_predict_s=3.5 / sim.fps)
    localizer = Localizer(sim.rig, sim.floor, config=config)
    grey = np.full((sim.rig.camera.height, sim.rig.camera.width, 3), 128, np.uint8)
    results = [localizer.process(frame(k), t=k / sim.fps, frame=k) for k in range(2)]
    for k in range(2, 7):
        results.append(localizer.process(grey, t=k / sim.fps, frame=k))
    results.append(localizer.process(None, t=7 / sim.fps, frame=7))
    back = localizer.process(frame(8), t=8 / sim.fps, frame=8)
    statuses = [r.pose.status for r in results]
    assert statuses == [PoseStatus.MEASURED, PoseStatus.TRACKED] + [PoseStatus.PREDICTED] * 3 + [
        PoseStatus.LOST
    ] * 2 + [PoseStatus.UNREADABLE]
    for k, r in enumerate(results[2:7], start=2):
        assert r.pose.reason == "no_floor"  # a grey frame shows no chessboard
        if r.pose.status == PoseStatus.PREDICTED:
            # a prediction says how far off it may be, and is no further off than that
            p = r.pose
            assert p.sigma_x_mm is not None and p.sigma_y_mm is not None
            assert p.sigma_theta_deg is not None
            assert error_mm(p, k) <= 2 * max(p.sigma_x_mm, p.sigma_y_mm)
    # back on the floor: the same square, whether the motion bound or a marker settled it
    assert back.pose.status in (PoseStatus.MEASURED, PoseStatus.TRACKED)
    assert back.pose.anchored and back.pose.square == sim.truth(8).square
    assert error_mm(back.pose, 8) < 1.0
    assert len(localizer.revised_poses()) == 9


def test_unreadable_and_wrong_size_frames_get_a_row() -> None:
    sim = drive()
    localizer = Localizer(sim.rig, sim.floor)
    assert localizer.process(None, t=0.0, frame=0).pose.status == PoseStatus.UNREADABLE
    small = np.zeros((10, 10, 3), np.uint8)
    assert localizer.process(small, t=0.1, frame=1).pose.status == PoseStatus.UNREADABLE
    assert [p.frame for p in localizer.revised_poses()] == [0, 1]
