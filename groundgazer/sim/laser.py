"""The laser crosshair as light on the floor, in the robot frame.

Two lines through the robot origin along R's x and y axes, each with a Gaussian
cross-section (wider on white, which scatters the light, than on blue) and arms
that fade out smoothly at their ends.  The laser is rigid on the robot body: it
moves with the robot, not with the vibrating camera.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class LaserSpec:
    """The crosshair light: sigma per surface (m), arm length and fade (m), in the robot frame."""

    sigma_white_m: float
    sigma_blue_m: float
    arm_m: float
    fade_m: float

    @property
    def reach_m(self) -> float:
        """Half width of the band around each line where the light matters."""
        return 5.0 * max(self.sigma_white_m, self.sigma_blue_m)

    @property
    def exponent_white(self) -> np.float32:
        """-1 / (2 sigma^2) on white (1/m^2), the Gaussian cross-section's exponent factor."""
        return np.float32(-0.5 / self.sigma_white_m**2)

    @property
    def exponent_blue(self) -> np.float32:
        return np.float32(-0.5 / self.sigma_blue_m**2)

    def intensity(self, x_m: np.ndarray, y_m: np.ndarray, sigma_m: float) -> np.ndarray:
        """Irradiance (1 at a line's core) at robot-frame floor points (m), float32, same shape."""
        inv = np.float32(-0.5 / sigma_m**2)
        across_x, across_y = np.exp(y_m * y_m * inv), np.exp(x_m * x_m * inv)
        return self.arm_factor(x_m) * across_x + self.arm_factor(y_m) * across_y

    def arm_factor(self, along_m: np.ndarray) -> np.ndarray:
        """Share of a line's light at ``along_m`` from the centre: 1, fading to 0 at the arm's end."""
        flat = self.arm_m - self.fade_m
        if self.fade_m <= 0:
            return (np.abs(along_m) <= self.arm_m).astype(np.float32)
        x = np.minimum(np.maximum((np.abs(along_m) - flat) / self.fade_m, 0.0), 1.0)
        return (0.5 + 0.5 * np.cos(np.float32(np.pi) * x)).astype(np.float32)
