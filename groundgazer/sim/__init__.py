"""The GroundGazer simulator: what the robot's camera sees, with exact ground truth.

    from groundgazer.sim import preset, Simulator, write_dataset
    sim = Simulator(preset("paper"), seed=0, frames=200)
    image = sim.render(0)        # (1200, 1920, 3) uint8 BGR
    pose = sim.truth(0)          # the robot pose at t = 0 / fps
    sim.rig                      # the true calibration (save_rig writes it)

Modules: ``presets`` (SimConfig, preset), ``trajectory`` (the drive),
``waypoints`` (a drive through markers, corners and edges), ``layout`` (marker
layouts, sheets taped by hand), ``shading`` (floor surfaces), ``printing`` (the
print's edge errors), ``mat`` (a mat that is not flat), ``rays`` (viewing rays,
sample patterns), ``laser`` (the crosshair's light and its faults), ``render``
(ray casting with supersampling), ``occlusion`` (objects, intruders),
``lighting`` (lamp glare, the robot's shadow), ``debris`` (dust and hairs),
``effects`` (light, lens, sensor, JPEG), ``simulator`` (Simulator, FrameTruth),
``dataset`` (write_dataset).  docs/simulator.md describes every fault.
"""

from __future__ import annotations

from groundgazer.sim.dataset import write_dataset
from groundgazer.sim.presets import (
    PRESET_NAMES,
    SimConfig,
    SimConfigError,
    default_camera,
    default_mount,
    pinhole_rig,
    preset,
)
from groundgazer.sim.simulator import FrameTruth, Simulator
from groundgazer.sim.trajectory import StandStill

__all__ = [
    "PRESET_NAMES",
    "FrameTruth",
    "SimConfig",
    "SimConfigError",
    "Simulator",
    "StandStill",
    "default_camera",
    "default_mount",
    "pinhole_rig",
    "preset",
    "write_dataset",
]
