"""The robot's drive: a smooth, seeded closed loop inside the floor, driven forward.

The path is a closed curve c(phi) = centre + sum_k (a_k cos k phi + b_k sin k phi)
with a few random harmonics, scaled to keep ``edge_margin_m`` from the floor's
edges.  The robot follows it forward (heading = direction of travel, like an
Ackermann robot): the speed varies smoothly between the configured limits,
slows down where the curvature would exceed the turn-rate limit, and respects
the acceleration limit.  The loop repeats, so any time has a pose, and the pose
at time t never depends on how many frames are rendered.

``WaypointTrajectory`` is the other drive: a closed C2 cubic spline through
given waypoints (``waypoints.py`` picks them on marker sheets, beside them, on
lattice corners and along edges), with the same speed profile, and a frame
taken exactly at every waypoint.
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


class Loop:
    """A closed curve c(phi) traversed at a varying speed: ``time_table_s``/``phi_table`` (N,)
    map time inside one loop to the curve parameter (monotonic, over one period of the curve)."""

    time_table_s: np.ndarray
    phi_table: np.ndarray

    def point(self, phi: float | np.ndarray) -> np.ndarray:
        """Curve point(s) in W, metres: (2,) for a scalar phi, (N, 2) for an array."""
        raise NotImplementedError

    def tangent(self, phi: float | np.ndarray) -> np.ndarray:
        """dc/dphi, same shapes as ``point``."""
        raise NotImplementedError

    @property
    def loop_time_s(self) -> float:
        return float(self.time_table_s[-1])

    def _phi(self, t: float) -> float:
        loops, t_in = divmod(t, self.loop_time_s)
        phi = float(np.interp(t_in, self.time_table_s, self.phi_table))
        return phi + loops * float(self.phi_table[-1] - self.phi_table[0])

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


class StandStill(Loop):
    """The robot standing at one pose (``Simulator.trajectory = StandStill(x, y, theta)``): still
    frames for tests, calibration and spot surveys.  Its loop lasts one second."""

    def __init__(self, x_m: float, y_m: float, theta_deg: float) -> None:
        self._pose = (float(x_m), float(y_m), float(wrap_deg(theta_deg)))
        self.time_table_s = np.array([0.0, 1.0])
        self.phi_table = np.array([0.0, 1.0])

    def point(self, phi: float | np.ndarray) -> np.ndarray:
        position = np.array(self._pose[:2])
        return position if np.ndim(phi) == 0 else np.tile(position, (np.size(phi), 1))

    def tangent(self, phi: float | np.ndarray) -> np.ndarray:
        a = math.radians(self._pose[2])
        direction = np.array([math.cos(a), math.sin(a)])
        return direction if np.ndim(phi) == 0 else np.tile(direction, (np.size(phi), 1))

    def pose(self, t: float) -> tuple[float, float, float]:
        return self._pose

    def velocity(self, t: float, *, dt: float = 1e-4) -> tuple[float, float, float]:
        return (0.0, 0.0, 0.0)


@dataclass(frozen=True, eq=False)
class Trajectory(Loop):
    """A closed Fourier loop: ``centre_m`` (2,), ``cos_m``/``sin_m`` (K, 2) coefficients of the
    curve; phi runs from phi_start to phi_start +- 2 pi over one loop."""

    centre_m: np.ndarray
    cos_m: np.ndarray
    sin_m: np.ndarray
    time_table_s: np.ndarray
    phi_table: np.ndarray

    def point(self, phi: float | np.ndarray) -> np.ndarray:
        phi = np.asarray(phi, dtype=np.float64)
        k = np.arange(1, len(self.cos_m) + 1)
        angles = np.multiply.outer(phi, k)
        return self.centre_m + np.cos(angles) @ self.cos_m + np.sin(angles) @ self.sin_m

    def tangent(self, phi: float | np.ndarray) -> np.ndarray:
        phi = np.asarray(phi, dtype=np.float64)
        k = np.arange(1, len(self.cos_m) + 1)
        angles = np.multiply.outer(phi, k)
        return (-np.sin(angles) * k) @ self.cos_m + (np.cos(angles) * k) @ self.sin_m


@dataclass(frozen=True, eq=False)
class WaypointTrajectory(Loop):
    """A closed C2 cubic spline through ``waypoints_m`` (N, 2), parametrised by chord length.

    ``knots`` (N + 1,): phi at each waypoint (0 ... loop length); ``second`` (N, 2): the
    spline's second derivatives there.  The robot is at waypoint k exactly at a frame
    time (``make_waypoint_trajectory``).
    """

    waypoints_m: np.ndarray
    knots: np.ndarray
    second: np.ndarray
    time_table_s: np.ndarray
    phi_table: np.ndarray

    def _segment(self, phi: float | np.ndarray):
        phi = np.asarray(phi, dtype=np.float64)
        period = self.knots[-1]
        t = np.mod(phi, period)
        k = np.clip(np.searchsorted(self.knots, t, side="right") - 1, 0, len(self.waypoints_m) - 1)
        h = (self.knots[k + 1] - self.knots[k])[..., None]
        a = (self.knots[k + 1] - t)[..., None]
        b = (t - self.knots[k])[..., None]
        n = len(self.waypoints_m)
        p0, p1 = self.waypoints_m[k], self.waypoints_m[(k + 1) % n]
        m0, m1 = self.second[k], self.second[(k + 1) % n]
        return h, a, b, p0 / h - m0 * h / 6, p1 / h - m1 * h / 6, m0, m1

    def point(self, phi: float | np.ndarray) -> np.ndarray:
        h, a, b, c0, c1, m0, m1 = self._segment(phi)
        return m0 * a**3 / (6 * h) + m1 * b**3 / (6 * h) + c0 * a + c1 * b

    def tangent(self, phi: float | np.ndarray) -> np.ndarray:
        h, a, b, c0, c1, m0, m1 = self._segment(phi)
        return -m0 * a**2 / (2 * h) + m1 * b**2 / (2 * h) - c0 + c1


def make_waypoint_trajectory(
    waypoints_m: np.ndarray, limits: DriveLimits, *, frame_period_s: float, seed: int
) -> WaypointTrajectory:
    """A closed spline drive through ``waypoints_m`` (N >= 3, (N, 2) m, in driving order).

    Speed as for the loop (``_time_along``: the limits, a smooth random wish), then each
    stretch between two waypoints is slowed to a whole number of frame periods, so that
    a frame is taken exactly at every waypoint (a lattice corner, an edge, a marker).
    """
    points = np.asarray(waypoints_m, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 2 or len(points) < 3:
        raise ValueError(f"waypoints_m: expected (N >= 3, 2), got {points.shape}")
    rng = np.random.default_rng([int(seed), 0x3A79])
    chords = np.linalg.norm(np.roll(points, -1, axis=0) - points, axis=1)
    if np.any(chords < 1e-6):
        raise ValueError("waypoints_m: two consecutive waypoints coincide")
    knots = np.concatenate([[0.0], np.cumsum(chords)])
    second = _periodic_spline_second_derivatives(points, chords)
    unit = np.array([0.0, 1.0])
    curve = WaypointTrajectory(points, knots, second, unit, unit)
    # A table with every knot on it: about 0.3 mm of path per entry.
    per_segment = np.maximum(8, np.ceil(chords / 0.0003).astype(int))
    pieces = [
        np.linspace(knots[k], knots[k + 1], n, endpoint=False) for k, n in enumerate(per_segment)
    ]
    phi_table = np.concatenate([*pieces, [knots[-1]]])
    starts = np.concatenate([[0], np.cumsum(per_segment)])  # table index of each knot
    time = _time_along(curve, phi_table, limits, rng)
    frames = np.ceil(np.diff(time[starts]) / frame_period_s - 1e-9).astype(np.int64)
    frames = np.maximum(frames, 1)
    knot_frames = np.concatenate([[0], np.cumsum(frames)])
    fps = 1.0 / frame_period_s
    quantised = np.empty_like(time)
    for k in range(len(points)):
        a, b = starts[k], starts[k + 1]
        begin, end = knot_frames[k] / fps, knot_frames[k + 1] / fps
        quantised[a:b] = begin + (time[a:b] - time[a]) * (end - begin) / (time[b] - time[a])
    quantised[-1] = knot_frames[-1] / fps
    return WaypointTrajectory(points, knots, second, quantised, phi_table)


def _periodic_spline_second_derivatives(points: np.ndarray, chords: np.ndarray) -> np.ndarray:
    """Second derivatives (N, 2) of the closed C2 cubic spline through ``points`` with knot steps
    ``chords`` (h_k = t_{k+1} - t_k): the cyclic tridiagonal system, solved densely."""
    n = len(points)
    A = np.zeros((n, n))
    rhs = np.zeros((n, 2))
    for k in range(n):
        before, after = chords[k - 1], chords[k]
        A[k, (k - 1) % n] += before
        A[k, k] += 2 * (before + after)
        A[k, (k + 1) % n] += after
        rhs[k] = 6 * (
            (points[(k + 1) % n] - points[k]) / after - (points[k] - points[k - 1]) / before
        )
    return np.linalg.solve(A, rhs)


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
    curve: Loop, phi_table: np.ndarray, limits: DriveLimits, rng: np.random.Generator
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
