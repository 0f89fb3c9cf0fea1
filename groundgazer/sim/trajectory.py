"""The robot's drive: a smooth, seeded closed loop inside the floor, driven forward.

The path is a closed curve c(phi) = centre + sum_k (a_k cos k phi + b_k sin k phi)
with a few random harmonics, scaled to keep ``edge_margin_m`` from the floor's
edges.  The robot follows it forward (heading = direction of travel, like an
Ackermann robot): the speed varies smoothly between the configured limits,
slows down where the curvature would exceed the turn-rate limit, and respects
the acceleration limit.  The loop repeats, so any time has a pose, and the pose
at time t never depends on how many frames are rendered.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np

from groundgazer.floor import FloorMap
from groundgazer.geometry import wrap_deg

log = logging.getLogger(__name__)

_HARMONICS = 3
_TABLE_POINTS = 20000  # per loop; about 0.3 mm of path per entry
_SHAPE_TRIES = 16
MIN_TURN_RADIUS_M = 0.3  # a small Ackermann robot (the paper's Picar-X turns on about 0.3 m)


@dataclass(frozen=True)
class DriveLimits:
    """Speed limits of the drive (m/s, deg/s, m/s^2)."""

    speed_max_mps: float
    speed_min_mps: float
    turn_rate_max_dps: float
    accel_max_mps2: float


@dataclass(frozen=True, eq=False)
class Trajectory:
    """A closed loop traversed at a varying speed.

    ``centre_m`` (2,), ``cos_m``/``sin_m`` (K, 2) Fourier coefficients of the
    curve; ``time_table_s``/``phi_table`` (N,) map time inside one loop to the
    curve parameter (monotonic, phi from phi_start to phi_start +- 2 pi).
    """

    centre_m: np.ndarray
    cos_m: np.ndarray
    sin_m: np.ndarray
    time_table_s: np.ndarray
    phi_table: np.ndarray

    @property
    def loop_time_s(self) -> float:
        return float(self.time_table_s[-1])

    def _phi(self, t: float) -> float:
        loops, t_in = divmod(t, self.loop_time_s)
        phi = float(np.interp(t_in, self.time_table_s, self.phi_table))
        return phi + loops * float(self.phi_table[-1] - self.phi_table[0])

    def point(self, phi: float | np.ndarray) -> np.ndarray:
        """Curve point(s) in W, metres: (2,) for a scalar phi, (N, 2) for an array."""
        phi = np.asarray(phi, dtype=np.float64)
        k = np.arange(1, len(self.cos_m) + 1)
        angles = np.multiply.outer(phi, k)
        return self.centre_m + np.cos(angles) @ self.cos_m + np.sin(angles) @ self.sin_m

    def tangent(self, phi: float | np.ndarray) -> np.ndarray:
        """dc/dphi, same shapes as ``point``."""
        phi = np.asarray(phi, dtype=np.float64)
        k = np.arange(1, len(self.cos_m) + 1)
        angles = np.multiply.outer(phi, k)
        return (-np.sin(angles) * k) @ self.cos_m + (np.cos(angles) * k) @ self.sin_m

    def pose(self, t: float) -> tuple[float, float, float]:
        """(x_m, y_m, theta_deg) of the robot origin at time t (seconds), theta wrapped to (-180, 180]."""
        phi = self._phi(t)
        position = self.point(phi)
        direction = self.tangent(phi) * np.sign(self.phi_table[-1] - self.phi_table[0])
        theta = math.degrees(math.atan2(direction[1], direction[0]))
        return float(position[0]), float(position[1]), float(wrap_deg(theta))

    def velocity(self, t: float, *, dt: float = 1e-4) -> tuple[float, float, float]:
        """(vx m/s, vy m/s, omega deg/s) at time t, by a central difference."""
        x0, y0, th0 = self.pose(t - dt)
        x1, y1, th1 = self.pose(t + dt)
        return (x1 - x0) / (2 * dt), (y1 - y0) / (2 * dt), float(wrap_deg(th1 - th0)) / (2 * dt)


def make_trajectory(
    floor: FloorMap, limits: DriveLimits, *, margin_m: float, seed: int
) -> Trajectory:
    """A seeded loop inside ``floor`` keeping ``margin_m`` from its edges (less if the floor is small).

    The smoothest of a few random loops (largest tightest-turn radius) is kept, stopping
    early at one that turns no tighter than ``MIN_TURN_RADIUS_M``.
    """
    rng = np.random.default_rng([int(seed), 0x7A11])
    width, height = floor.size_m
    margin = min(margin_m, 0.4 * width, 0.4 * height)
    if margin < margin_m:
        log.warning(
            "floor %.2fx%.2f m is small: keeping only %.2f m from its edges", width, height, margin
        )
    half = np.array([width / 2 - margin, height / 2 - margin])
    centre = np.array([width / 2, height / 2])
    phi = np.linspace(0.0, 2 * np.pi, _TABLE_POINTS + 1)
    coarse = phi[::10]
    best = _random_loop(rng, centre, half, coarse)
    best_radius = _min_turn_radius_m(best, coarse)
    for _ in range(_SHAPE_TRIES - 1):
        if best_radius >= MIN_TURN_RADIUS_M:
            break
        curve = _random_loop(rng, centre, half, coarse)
        radius = _min_turn_radius_m(curve, coarse)
        if radius > best_radius:
            best, best_radius = curve, radius
    if best_radius < MIN_TURN_RADIUS_M:
        log.warning(
            "no loop with a turn radius >= %.2f m fits the floor; using %.2f m",
            MIN_TURN_RADIUS_M,
            best_radius,
        )
    best = _fit_to_box(best, centre, half, phi)  # the search used a coarse grid: fit exactly
    offset, cos_m, sin_m = best.centre_m, best.cos_m, best.sin_m

    direction = 1.0 if rng.uniform() < 0.5 else -1.0
    phi_table = rng.uniform(0, 2 * np.pi) + direction * phi  # t = 0 at a random point of the loop
    time_table = _time_along(best, phi_table, limits, rng)
    return Trajectory(offset, cos_m, sin_m, time_table, phi_table)


def _random_loop(
    rng: np.random.Generator, centre: np.ndarray, half: np.ndarray, phi: np.ndarray
) -> Trajectory:
    """A random rounded loop (between an ellipse and a stadium) filling the box centre +- half.

    x = A (cos phi + p cos 3 phi), y = sin phi + q sin 3 phi flattens the sides and widens
    the ends, so the tightest turn stays near half the box's short side; a small second
    harmonic and a slight turn make each seed's loop its own.
    """
    long_axis = 0 if half[0] >= half[1] else 1
    aspect = max(1.0, (half.max() / half.min()) * rng.uniform(0.8, 1.0))
    cos_m = np.zeros((_HARMONICS, 2))
    sin_m = np.zeros((_HARMONICS, 2))
    cos_m[0, 0] = aspect
    sin_m[0, 1] = 1.0
    cos_m[2, 0] = aspect * rng.uniform(0.03, 0.15)
    sin_m[2, 1] = rng.uniform(0.05, 0.2)
    cos_m[1] = rng.normal(0.0, 0.04, 2)
    sin_m[1] = rng.normal(0.0, 0.04, 2)
    rotation = (
        rng.uniform(-0.2, 0.2)
        + (np.pi / 2 if long_axis == 1 else 0.0)
        + (np.pi if rng.uniform() < 0.5 else 0)
    )
    R = np.array([[np.cos(rotation), -np.sin(rotation)], [np.sin(rotation), np.cos(rotation)]])
    cos_m, sin_m = cos_m @ R.T, sin_m @ R.T
    unit = np.array([0.0, 1.0])
    return _fit_to_box(Trajectory(np.zeros(2), cos_m, sin_m, unit, unit), centre, half, phi)


def _fit_to_box(
    curve: Trajectory, centre: np.ndarray, half: np.ndarray, phi: np.ndarray
) -> Trajectory:
    """The curve scaled (uniformly) and moved to fill the box centre +- half, checked at ``phi``."""
    points = curve.point(phi)
    lo, hi = points.min(axis=0), points.max(axis=0)
    scale = np.min(2 * half / np.maximum(hi - lo, 1e-12))
    offset = centre - scale * ((lo + hi) / 2 - curve.centre_m)
    unit = np.array([0.0, 1.0])
    return Trajectory(offset, curve.cos_m * scale, curve.sin_m * scale, unit, unit)


def _min_turn_radius_m(curve: Trajectory, phi: np.ndarray) -> float:
    """Smallest radius of curvature along the curve (m); 0 for a curve with a cusp."""
    d1 = curve.tangent(phi)
    d2 = np.gradient(d1, phi, axis=0)
    speed = np.linalg.norm(d1, axis=1)
    cross = np.abs(d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0])
    with np.errstate(divide="ignore", invalid="ignore"):
        radius = np.where(cross > 0, speed**3 / cross, np.inf)
    return float(np.min(radius)) if np.all(speed > 1e-9) else 0.0


def _time_along(
    curve: Trajectory, phi_table: np.ndarray, limits: DriveLimits, rng: np.random.Generator
) -> np.ndarray:
    """Time (s) at each table entry under the speed, turn-rate and acceleration limits."""
    points = curve.point(phi_table)
    d1 = curve.tangent(phi_table)
    step = np.linalg.norm(np.diff(points, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(step)])
    length = s[-1]
    # Curvature from the analytic first and a numeric second derivative.
    heading = np.unwrap(np.arctan2(d1[:, 1], d1[:, 0]))
    curvature = np.abs(np.gradient(heading, s))
    # A smooth random speed wish along the loop, periodic in s.
    wish = np.full_like(s, 0.75)
    for k in (1, 2, 3):
        wish += (
            0.5
            / k
            * rng.uniform(-1, 1)
            * np.cos(2 * np.pi * k * s / length + rng.uniform(0, 2 * np.pi))
        )
    wish = np.clip(wish, 0.0, 1.0)
    speed = limits.speed_min_mps + (limits.speed_max_mps - limits.speed_min_mps) * wish
    turn_limit = np.deg2rad(limits.turn_rate_max_dps) / np.maximum(curvature, 1e-9)
    speed = np.minimum(speed, turn_limit)
    speed = np.maximum(speed, 0.01)
    # Acceleration limit: v(i)^2 <= v(j)^2 + 2 a |s(i) - s(j)| for all j -- a running minimum
    # forwards and backwards; over three laps so that the loop's seam is handled too.
    a2 = 2 * limits.accel_max_mps2
    v2 = np.tile(speed[:-1] ** 2, 3)
    s3 = np.concatenate([s[:-1], s[:-1] + length, s[:-1] + 2 * length])
    v2 = np.minimum(v2, np.minimum.accumulate(v2 - a2 * s3) + a2 * s3)
    v2 = np.minimum(v2, np.minimum.accumulate((v2 + a2 * s3)[::-1])[::-1] - a2 * s3)
    lap = v2[len(s) - 1 : 2 * (len(s) - 1) + 1]
    speed = np.sqrt(lap)
    mean_speed = 0.5 * (speed[1:] + speed[:-1])
    return np.concatenate([[0.0], np.cumsum(step / mean_speed)])
