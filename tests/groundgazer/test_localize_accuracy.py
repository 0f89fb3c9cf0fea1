"""Accuracy on fixed seeds of the realistic presets (slow: run with ``pytest -m slow``).

The full 200-frame benchmark is ``groundgazer bench``; these are its short,
asserted versions with the brief's bars (docs/localizer.md has the numbers).
"""

from __future__ import annotations

import numpy as np
import pytest

from groundgazer.geometry import wrap_deg
from groundgazer.localize import Localizer
from groundgazer.sim import Simulator, preset


def run(name: str, frames: int, seed: int) -> tuple[np.ndarray, int, int]:
    sim = Simulator(preset(name), seed=seed, frames=frames)
    localizer = Localizer(sim.rig, sim.floor)
    for k in range(frames):
        localizer.process(sim.render(k), t=k / sim.fps, frame=k)
    errors, missing, wrong = [], 0, 0
    s = sim.floor.square_size_m
    for pose in localizer.revised_poses():
        truth = sim.truth(pose.frame)
        if not pose.has_pose:
            missing += 1
            continue
        e = [
            (pose.x_m - truth.x_m) * 1000,
            (pose.y_m - truth.y_m) * 1000,
            wrap_deg(pose.theta_deg - truth.theta_deg),
        ]
        errors.append(e)
        # a wrong square is a wrong identity, not a boundary case: the estimate is then a square away
        if pose.square != truth.square and max(abs(e[0]), abs(e[1])) > 0.5 * s * 1000:
            wrong += 1
    return np.abs(np.array(errors)), missing, wrong


@pytest.mark.slow
def test_paper_preset_30_frames() -> None:
    e, missing, wrong = run("paper", 30, seed=0)
    assert missing == 0 and wrong == 0
    assert e[:, 0].mean() < 0.2 and e[:, 1].mean() < 0.2  # mm
    assert e[:, :2].max() < 1.0
    assert e[:, 2].mean() < 0.05  # deg


@pytest.mark.slow
def test_hard_preset_30_frames() -> None:
    e, missing, wrong = run("hard", 30, seed=0)
    assert missing == 0 and wrong == 0
    assert e[:, 0].mean() < 0.5 and e[:, 1].mean() < 0.5
    assert e[:, 2].mean() < 0.15
