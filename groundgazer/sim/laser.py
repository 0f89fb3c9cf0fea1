"""The laser crosshair as light on the floor, in the robot frame.

Two lines through the robot origin, each with a Gaussian cross-section (wider on
white, which scatters the light, than on blue) and arms that fade out smoothly
at their ends.  The laser is rigid on the robot body: it moves with the robot,
not with the vibrating camera.

An ideal laser's lines run along R's x and y axes.  A real one (``LaserSpec``
faults, all off by default):

- ``arm_deg``: the directions of the two arms at the centre (deg CCW from R's
  x), e.g. (0.2, 90.7): not quite perpendicular, and turned against the body;
- ``curvature_per_m``: each arm is bowed, a parabola tangent to its direction
  at the centre: across offset = curvature / 2 * along^2 (towards the arm's
  left); a sagitta S over a chord L centred on the crosshair is a curvature of
  8 S / L^2;
- ``gain``: each arm's brightness (one arm at 0.5-0.7 of the other is usual);
- ``gradient``: brightness changing linearly along an arm, by the factor
  1 + gradient * along / arm_m (so +-gradient at the arm's two ends).

Both arms pass through the robot origin whatever the faults, so the crosshair
centre (the intersection of the two arms) stays the robot origin: the truth.
The light is modelled as two vertical planes (fans) through the robot axes:
on a mat that is not flat a line still lies above the same floor points.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

_BAND_SLACK = 1.05  # the bowed arm's across offset is measured vertically: a safe bound


@dataclass(frozen=True)
class LaserSpec:
    """The crosshair light: sigma per surface (m), arm length and fade (m), in the robot frame; faults."""

    sigma_white_m: float
    sigma_blue_m: float
    arm_m: float
    fade_m: float
    arm_deg: tuple[float, float] = (0.0, 90.0)
    curvature_per_m: tuple[float, float] = (0.0, 0.0)
    gain: tuple[float, float] = (1.0, 1.0)
    gradient: tuple[float, float] = (0.0, 0.0)

    @property
    def ideal(self) -> bool:
        """Two straight, perpendicular, evenly bright lines along R's axes."""
        return (
            tuple(self.arm_deg) == (0.0, 90.0)
            and tuple(self.curvature_per_m) == (0.0, 0.0)
            and tuple(self.gain) == (1.0, 1.0)
            and tuple(self.gradient) == (0.0, 0.0)
        )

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
        if self.ideal:
            across_x, across_y = np.exp(y_m * y_m * inv), np.exp(x_m * x_m * inv)
            return self.arm_factor(x_m) * across_x + self.arm_factor(y_m) * across_y
        total = np.zeros(np.shape(x_m), dtype=np.float32)
        for arm in (0, 1):
            along, across = self.arm_coordinates(arm, x_m, y_m)
            total += self.brightness(arm, along) * np.exp(across * across * inv)
        return total

    def arm_factor(self, along_m: np.ndarray) -> np.ndarray:
        """Share of a line's light at ``along_m`` from the centre: 1, fading to 0 at the arm's end."""
        flat = self.arm_m - self.fade_m
        if self.fade_m <= 0:
            return (np.abs(along_m) <= self.arm_m).astype(np.float32)
        x = np.minimum(np.maximum((np.abs(along_m) - flat) / self.fade_m, 0.0), 1.0)
        return (0.5 + 0.5 * np.cos(np.float32(np.pi) * x)).astype(np.float32)

    # ------------------------------------------------------------ faults
    def axes(self, arm: int) -> tuple[np.float32, np.float32]:
        """(cos, sin) of arm ``arm``'s direction at the centre (0: the x arm, 1: the y arm)."""
        angle = math.radians(self.arm_deg[arm])
        return np.float32(math.cos(angle)), np.float32(math.sin(angle))

    def arm_coordinates(
        self, arm: int, x_m: np.ndarray, y_m: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """(along, across) of robot-frame points relative to arm ``arm``'s (bowed) line, metres."""
        c, s = self.axes(arm)
        along = c * x_m + s * y_m
        across = c * y_m - s * x_m
        k = self.curvature_per_m[arm]
        if k:
            across = across - np.float32(0.5 * k) * along * along
        return along, across

    def brightness(self, arm: int, along_m: np.ndarray) -> np.ndarray:
        """Relative line brightness along arm ``arm``: gain, gradient and the fade at its end."""
        factor = self.arm_factor(along_m)
        gain, gradient = self.gain[arm], self.gradient[arm]
        if gradient:
            factor = factor * (
                np.float32(gain) + np.float32(gain * gradient / self.arm_m) * along_m
            )
        elif gain != 1.0:
            factor = factor * np.float32(gain)
        return factor.astype(np.float32)

    def near_lines(self, x_m: np.ndarray, y_m: np.ndarray, band_m: np.ndarray) -> np.ndarray:
        """Which robot-frame points lie within ``band_m`` (per point) of a line, inside its arm."""
        if self.ideal:
            arm = np.float32(self.arm_m) + band_m
            return ((np.abs(y_m) < band_m) & (np.abs(x_m) < arm)) | (
                (np.abs(x_m) < band_m) & (np.abs(y_m) < arm)
            )
        # First the cheap test of the ideal lines, widened by how far the real ones stray from them.
        reach = self.arm_m
        stray = max(
            reach * abs(math.sin(math.radians(self.arm_deg[0])))
            + 0.5 * abs(self.curvature_per_m[0]) * reach**2,
            reach * abs(math.cos(math.radians(self.arm_deg[1])))
            + 0.5 * abs(self.curvature_per_m[1]) * reach**2,
        )
        wide = band_m * np.float32(_BAND_SLACK) + np.float32(stray)
        arm_reach = np.float32(reach) + wide
        maybe = np.flatnonzero(
            ((np.abs(y_m) < wide) & (np.abs(x_m) < arm_reach))
            | ((np.abs(x_m) < wide) & (np.abs(y_m) < arm_reach))
        )
        near = np.zeros(np.shape(x_m), dtype=bool)
        x, y, band = x_m.take(maybe), y_m.take(maybe), band_m.take(maybe) * np.float32(_BAND_SLACK)
        hit = np.zeros(maybe.size, dtype=bool)
        for index in (0, 1):
            along, across = self.arm_coordinates(index, x, y)
            hit |= (np.abs(across) < band) & (np.abs(along) < np.float32(self.arm_m) + band)
        near[maybe[hit]] = True
        return near


class LaserSamples:
    """Accumulates the laser light that each sample of the lit pixels receives, per surface.

    ``x``, ``y`` (float32 (N,)): the lit pixels' floor points in R (m); ``ju_*``,
    ``jv_*``: their change per pixel step in u and v; samples sit at
    (x, y) + du ju + dv jv.  ``under`` codes give the surface each sample fell on.
    """

    def __init__(
        self,
        laser: LaserSpec,
        lit: np.ndarray,
        x: np.ndarray,
        y: np.ndarray,
        ju: tuple[np.ndarray, np.ndarray],
        jv: tuple[np.ndarray, np.ndarray],
        surface_codes: tuple[float, float, float, float],
    ) -> None:
        self.laser = laser
        self.lit = lit
        self.surface_codes = surface_codes  # blue, white, ink, object
        self.light = np.zeros((lit.size, 4), dtype=np.float32)
        if laser.ideal:
            self.x, self.y = x, y
            self.ju_x, self.ju_y = ju
            self.jv_x, self.jv_y = jv
            # The arms fade over centimetres: their factor is constant over a pixel.
            self.arm_x, self.arm_y = laser.arm_factor(self.x), laser.arm_factor(self.y)
            return
        # Per arm: along/across (straight part) at the pixel and their pixel-step derivatives.
        self.arms = []
        for arm in (0, 1):
            c, s = laser.axes(arm)
            along, straight = c * x + s * y, c * y - s * x
            steps = [(c * jx + s * jy, c * jy - s * jx) for jx, jy in (ju, jv)]
            brightness = laser.brightness(arm, along)
            self.arms.append((along, straight, steps, brightness))

    def add(self, du: float, dv: float, code: np.ndarray) -> None:
        """Add the light at sample offset (du, dv) px, landing on surfaces ``code`` (all pixels)."""
        laser = self.laser
        blue = self.surface_codes[0]
        under = code.take(self.lit)
        exponent = np.where(under == blue, laser.exponent_blue, laser.exponent_white)
        if laser.ideal:
            x_r = self.x + self.ju_x * np.float32(du) + self.jv_x * np.float32(dv)
            y_r = self.y + self.ju_y * np.float32(du) + self.jv_y * np.float32(dv)
            irradiance = self.arm_x * np.exp(y_r * y_r * exponent) + self.arm_y * np.exp(
                x_r * x_r * exponent
            )
        else:
            irradiance = np.zeros(self.lit.size, dtype=np.float32)
            du32, dv32 = np.float32(du), np.float32(dv)
            for arm, (along, straight, steps, brightness) in enumerate(self.arms):
                (a_u, c_u), (a_v, c_v) = steps
                a = along + a_u * du32 + a_v * dv32
                across = straight + c_u * du32 + c_v * dv32
                k = laser.curvature_per_m[arm]
                if k:
                    across -= np.float32(0.5 * k) * a * a
                irradiance += brightness * np.exp(across * across * exponent)
        for column, surface_code in enumerate(self.surface_codes):
            self.light[:, column] += np.where(under == surface_code, irradiance, np.float32(0.0))
