"""Other rigs: pinhole lens, tilt 0 and 45 deg, heights 0.10 and 0.40 m, virtual crosshair.

Three frames each of the paper preset (supersampling 2 to keep it quick).
Tolerances: the paper bar with margin (0.3 mm, 0.1 deg per frame).  The
virtual crosshair is a fixed image point that camera vibration (0.12 deg
pitch/roll, 1 mm height on this preset) moves on the floor by ~1-2 mm; the
localizer moves it back with the vibration seen in the frame's homography
(0.5 mm tolerance), and the paper's uncorrected fixed point is shown to be
worse.  Slow accuracy runs are in test_localize_accuracy.py.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from groundgazer.geometry import wrap_deg
from groundgazer.localize import Localizer, LocalizerConfig
from groundgazer.rig import Mount
from groundgazer.sim import Simulator, pinhole_rig, preset

RIGS = {
    "pinhole": (pinhole_rig(), 0.3),
    "tilt 0": (dict(mount=Mount((0.0, 0.0, 0.22), tilt_deg=0.0)), 0.3),
    "tilt 45": (dict(mount=Mount((-0.2, 0.0, 0.22), tilt_deg=45.0)), 0.3),
    "height 0.10": (dict(mount=Mount((-0.08, 0.0, 0.10), tilt_deg=33.0)), 0.3),
    "height 0.40": (dict(mount=Mount((-0.30, 0.0, 0.40), tilt_deg=33.0)), 0.3),
    "virtual": (dict(laser=False), 0.5),
}


@pytest.mark.parametrize("name", list(RIGS))
def test_rig_localizes(name: str) -> None:
    overrides, tolerance_mm = RIGS[name]
    sim = Simulator(replace(preset("paper"), supersampling=2, **overrides), seed=1, frames=20)
    assert sim.rig.crosshair.mode == ("virtual" if name == "virtual" else "laser")
    localizer = Localizer(sim.rig, sim.floor)
    for k in range(3):
        localizer.process(sim.render(k), t=k / sim.fps, frame=k)
    for pose in localizer.revised_poses():
        truth = sim.truth(pose.frame)
        assert pose.has_pose and pose.anchored
        assert pose.square == truth.square
        assert np.hypot(pose.x_m - truth.x_m, pose.y_m - truth.y_m) * 1000 < tolerance_mm
        assert abs(wrap_deg(pose.theta_deg - truth.theta_deg)) < 0.1


def test_virtual_crosshair_vibration_compensation_beats_the_fixed_pixel() -> None:
    sim = Simulator(replace(preset("paper"), supersampling=2, laser=False), seed=7, frames=20)
    frames = [sim.render(k) for k in range(4)]
    mean_error = {}
    for compensate in (True, False):
        localizer = Localizer(
            sim.rig, sim.floor, config=LocalizerConfig(compensate_vibration=compensate)
        )
        for k, image in enumerate(frames):
            localizer.process(image, t=k / sim.fps, frame=k)
        errors = [
            np.hypot(p.x_m - sim.truth(p.frame).x_m, p.y_m - sim.truth(p.frame).y_m) * 1000
            for p in localizer.revised_poses()
        ]
        mean_error[compensate] = float(np.mean(errors))
    assert mean_error[True] < 0.3
    assert mean_error[True] < 0.5 * mean_error[False]
