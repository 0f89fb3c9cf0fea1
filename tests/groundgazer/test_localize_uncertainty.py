"""The reported sigma where one frame's own statistics cannot see the error: an uneven floor."""

from __future__ import annotations

import numpy as np
import pytest

from groundgazer.geometry import wrap_deg
from groundgazer.localize import Localizer
from groundgazer.localize.config import LocalizerConfig
from groundgazer.localize.uncertainty import SurfaceMemory
from groundgazer.sim import Simulator, preset


def test_surface_memory_lends_the_unevenness_seen_nearby_in_the_same_frame_of_reference() -> None:
    memory = SurfaceMemory(reach_m=0.1, frames=3)
    segment = (0, True)
    assert memory.extra(segment, np.array([1.0, 1.0]), 0.04) == 0.0  # nothing seen before
    assert memory.extra(segment, np.array([1.05, 1.0]), 0.01) == pytest.approx(0.03)
    assert memory.extra(segment, np.array([1.3, 1.0]), 0.0) == 0.0  # too far from both
    assert memory.extra(segment, np.array([1.02, 1.0]), 0.05) == 0.0  # this frame saw more
    # three frames remembered: the first (0.04) is forgotten, the 0.05 just seen is not
    assert memory.extra(segment, np.array([1.0, 1.0]), 0.0) == pytest.approx(0.05)
    # another segment's positions are in another frame of reference: nothing carries over
    assert memory.extra((1, False), np.array([1.0, 1.0]), 0.0) == 0.0


@pytest.fixture(scope="module")
def real_fold_frames() -> tuple[Simulator, dict[int, np.ndarray]]:
    """`real` seed 0, frames 150-166: the crosshair nears the mat's fold while the lamps' glare
    and the robot's shadow take corners; at frame 165 seven corners are left and their fit
    residual (0.43 px) no longer shows the unevenness the frames before showed (0.85-0.97 px)."""
    sim = Simulator(preset("real"), seed=0, frames=240)
    return sim, {k: sim.render(k) for k in range(150, 167)}


def _worst_z(sim: Simulator, frames: dict[int, np.ndarray], reach_m: float) -> dict[int, float]:
    """Per frame, the largest |error| / sigma of x, y and heading."""
    localizer = Localizer(sim.rig, sim.floor, config=LocalizerConfig(surface_reach_m=reach_m))
    for k, image in frames.items():
        localizer.process(image, t=sim.truth(k).t, frame=k)
    worst = {}
    for pose in localizer.revised_poses():
        assert pose.x_m is not None and pose.y_m is not None and pose.anchored
        assert pose.sigma_x_mm and pose.sigma_y_mm and pose.sigma_theta_deg
        assert pose.theta_deg is not None
        truth = sim.truth(pose.frame)
        z_x = abs(pose.x_m - truth.x_m) * 1000 / pose.sigma_x_mm
        z_y = abs(pose.y_m - truth.y_m) * 1000 / pose.sigma_y_mm
        z_theta = abs(float(wrap_deg(pose.theta_deg - truth.theta_deg))) / pose.sigma_theta_deg
        worst[pose.frame] = max(z_x, z_y, z_theta)
    return worst


def test_a_frame_whose_corners_miss_the_uneven_mat_keeps_the_sigma_its_neighbours_measured(
    real_fold_frames: tuple[Simulator, dict[int, np.ndarray]],
) -> None:
    sim, frames = real_fold_frames
    alone = _worst_z(sim, frames, reach_m=0.0)
    # each frame on its own: 1.9 mm off at a sigma of 0.24 / 0.48 mm, 0.2 deg at 0.04 deg
    assert alone[165] > 5.0
    remembered = _worst_z(sim, frames, reach_m=LocalizerConfig().surface_reach_m)
    assert remembered[165] < 3.5
    assert max(remembered.values()) < 3.5
    # the memory only widens sigma: no frame claims more certainty than on its own
    assert all(remembered[k] <= alone[k] + 1e-9 for k in alone)
