"""A laser arm that runs along a blue/white edge: its white half saturates under the laser, so
its line centres are pulled towards the blue side (0.5-1.2 mm).  The crosshair must still be
measured within the accuracy bar, and its sigma must say how sure it is."""

from __future__ import annotations

from dataclasses import replace
from functools import lru_cache

import numpy as np
import pytest

from groundgazer.geometry import apply_homography
from groundgazer.localize import LocalizerConfig
from groundgazer.localize.measure import RigRegions, measure_frame
from groundgazer.sim import Simulator, StandStill, preset


@lru_cache(maxsize=4)
def along_edge(
    column: float, row: int, offset_mm: float, heading_deg: float
) -> tuple[Simulator, np.ndarray]:
    """The `hard` preset with a white that saturates under the laser (a bright lab, the
    exposure set for the blue), the robot standing with its x arm ``offset_mm`` beside the
    edge at the bottom of square row ``row``, at ``column`` squares."""
    sim = Simulator(
        replace(preset("hard"), supersampling=2, white_bgr=(250.0, 250.0, 250.0)),
        seed=0,
        frames=1,
    )
    s = sim.floor.square_size_m
    sim.trajectory = StandStill(column * s, row * s + offset_mm / 1000.0, heading_deg)
    return sim, sim.render(0)


@pytest.mark.parametrize("spot", [(7.45, 6, -0.4, 0.2), (10.3, 8, 0.0, -0.8), (5.2, 4, -0.2, 0.0)])
def test_a_laser_arm_along_an_edge_is_measured_within_the_bar_with_an_honest_sigma(
    spot: tuple[float, int, float, float],
) -> None:
    sim, image = along_edge(*spot)
    config = LocalizerConfig()
    regions = RigRegions.build(sim.rig, sim.floor, config)
    m = measure_frame(image, sim.rig, regions, config, square_m=sim.floor.square_size_m)
    assert m.crosshair_source == "laser" and m.crosshair is not None
    assert m.homography is not None and m.centre_lattice is not None and m.cov_lattice is not None
    samples = m.crosshair.samples
    assert samples is not None and samples[0].lopsided_share > 0.8  # the case this test is for
    truth = sim.render_truth(0)
    normalized = sim.rig.camera.undistort_normalized(truth.crosshair_px[None])
    true_lattice = apply_homography(m.homography.H_lattice_normalized, normalized)[0]
    square_mm = sim.floor.square_size_m * 1000.0
    error_mm = (m.centre_lattice - true_lattice) * square_mm
    sigma_mm = np.sqrt(np.diag(m.cov_lattice)) * square_mm
    # the case this test is for: the arm's own line centres miss the crosshair
    laser_only_mm = (m.crosshair.centre_lattice - true_lattice) * square_mm
    assert np.abs(laser_only_mm).max() > 0.25
    assert np.abs(error_mm).max() < 0.2
    assert np.all(np.abs(error_mm) <= 2.5 * sigma_mm)
