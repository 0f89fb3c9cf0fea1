"""A mat that is not flat: a smooth height field over the floor, and viewing rays cut with it.

The surface is ``z = h(x, y)`` (metres, W): three plane waves (random directions
and phases, wavelengths in ``mat_wavelength_m``, each of amplitude A / 3, so the
waves never lift the mat more than A = ``mat_wave_amplitude_m``; rms A / sqrt(6))
plus, optionally, a fold: a ridge with a Gaussian profile (height
``mat_fold_height_m``, sigma ``mat_fold_width_m``) along a straight line that
the drive crosses (through its position at t = 2 s, at least 30 deg off its
heading there).

The print lies on the mat by vertical projection: the map point (x, y) is seen
at (x, y, h(x, y)).  (A real mat keeps arc length; for a 1.5 mm wave over
0.3 m the difference is below 0.01 mm, and it is not what any localizer
measures.)  Because the laser planes are vertical through the robot axes
(``laser.py``), the crosshair centre lies at (x0, y0, h(x0, y0)) above the
robot origin: its floor coordinates stay the truth whatever the height.

``h`` is defined as the bilinear interpolation of a table at ``_TABLE_STEP_M``
(2.5 mm; built from the analytic shape, which it follows within 5 um on a fold's
crest and 0.3 um rms: the table is the mat, the truth uses it too).  The renderer reads it with ``cv2.remap`` (float32) and
the truth with ``height`` (float64); the two agree to well below a micrometre.

A ray from the camera centre c along d meets z = 0 at p0; it meets the mat at
p = p0 - h(p) g with g = d_xy / (-d_z).  ``intersect`` solves this by
fixed-point iteration from h(p0) (three table reads): each step shrinks the
error by |grad h . g| (0.01-0.06 for the slopes here, times g ~ 0.5-2 near the
crosshair); Aitken's extrapolation of the three iterates removes the error's
linear part, which leaves well under a micrometre (tested against a solve to
convergence in float64).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from groundgazer.floor import FloorMap

_TABLE_STEP_M = 0.0025
_TABLE_MARGIN_M = 0.3  # beyond the floor the table's border is repeated
_TABLE_MAX_ENTRIES = 1 << 24
_WAVE_TRAINS = 3
RAY_ITERATIONS = 3


@dataclass(frozen=True, eq=False)
class MatShape:
    """The analytic shape: waves ``wave_k`` (n, 2) rad/m, ``wave_phase`` (n,), ``wave_amplitude_m``
    (n,); a fold along the line ``fold_normal . p = fold_offset_m`` (unit normal (2,))."""

    wave_k: np.ndarray
    wave_phase: np.ndarray
    wave_amplitude_m: np.ndarray
    fold_normal: np.ndarray
    fold_offset_m: float
    fold_height_m: float
    fold_sigma_m: float

    @classmethod
    def random(
        cls,
        floor: FloorMap,
        *,
        amplitude_m: float,
        wavelength_m: tuple[float, float],
        fold_height_m: float,
        fold_sigma_m: float,
        fold_through: tuple[float, float, float],
        seed: int,
    ) -> MatShape:
        """A seeded mat: waves of ``amplitude_m`` and a fold through ``fold_through`` (x m, y m,
        heading deg of the drive there), crossing that heading at 30-150 deg."""
        rng = np.random.default_rng([int(seed), 0x3A7])
        directions = rng.uniform(0.0, 2 * np.pi, _WAVE_TRAINS)
        lengths = rng.uniform(*wavelength_m, _WAVE_TRAINS)
        k = (2 * np.pi / lengths)[:, None] * np.stack([np.cos(directions), np.sin(directions)], 1)
        phase = rng.uniform(0.0, 2 * np.pi, _WAVE_TRAINS)
        amplitude = np.full(_WAVE_TRAINS, amplitude_m / _WAVE_TRAINS)
        x, y, heading_deg = fold_through
        # The normal of a line at 30-150 deg to the heading is at -60..60 deg to it.
        angle = math.radians(heading_deg + rng.uniform(-60.0, 60.0))
        normal = np.array([math.cos(angle), math.sin(angle)])
        through = np.array([x, y])
        return cls(
            wave_k=k,
            wave_phase=phase,
            wave_amplitude_m=amplitude,
            fold_normal=normal,
            fold_offset_m=float(normal @ through),
            fold_height_m=float(fold_height_m),
            fold_sigma_m=float(fold_sigma_m),
        )

    def height(self, x_m: np.ndarray, y_m: np.ndarray) -> np.ndarray:
        """The analytic height (m), float64, same shape as ``x_m``."""
        x = np.asarray(x_m, dtype=np.float64)
        y = np.asarray(y_m, dtype=np.float64)
        h = np.zeros(np.broadcast(x, y).shape)
        for (kx, ky), phase, amplitude in zip(
            self.wave_k, self.wave_phase, self.wave_amplitude_m, strict=True
        ):
            h += amplitude * np.cos(kx * x + ky * y + phase)
        if self.fold_height_m > 0:
            d = (self.fold_normal[0] * x + self.fold_normal[1] * y - self.fold_offset_m) / (
                self.fold_sigma_m
            )
            h += self.fold_height_m * np.exp(-0.5 * d * d)
        return h

    def gradient(self, x_m: np.ndarray, y_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(dh/dx, dh/dy) of the analytic shape, float64 (the slope that bends reflections)."""
        x = np.asarray(x_m, dtype=np.float64)
        y = np.asarray(y_m, dtype=np.float64)
        gx = np.zeros(np.broadcast(x, y).shape)
        gy = np.zeros_like(gx)
        for (kx, ky), phase, amplitude in zip(
            self.wave_k, self.wave_phase, self.wave_amplitude_m, strict=True
        ):
            slope = -amplitude * np.sin(kx * x + ky * y + phase)
            gx += kx * slope
            gy += ky * slope
        if self.fold_height_m > 0:
            d = (self.fold_normal[0] * x + self.fold_normal[1] * y - self.fold_offset_m) / (
                self.fold_sigma_m
            )
            slope = -self.fold_height_m * d * np.exp(-0.5 * d * d) / self.fold_sigma_m
            gx += slope * self.fold_normal[0]
            gy += slope * self.fold_normal[1]
        return gx, gy


class MatSurface:
    """The mat as rendered: ``MatShape`` tabulated at 2.5 mm over the floor, read bilinearly."""

    def __init__(self, shape: MatShape, floor: FloorMap) -> None:
        self.shape = shape
        width, height = floor.size_m
        step = _TABLE_STEP_M
        extent = (width + 2 * _TABLE_MARGIN_M, height + 2 * _TABLE_MARGIN_M)
        while extent[0] * extent[1] / step**2 > _TABLE_MAX_ENTRIES or max(extent) / step > 32000:
            step *= 2  # very large floors: a coarser table (still smooth at wavelengths of 0.3 m)
        self.step_m = step
        self.origin_m = (-_TABLE_MARGIN_M, -_TABLE_MARGIN_M)
        columns = int(math.ceil((width + 2 * _TABLE_MARGIN_M) / step)) + 1
        rows = int(math.ceil((height + 2 * _TABLE_MARGIN_M) / step)) + 1
        x = self.origin_m[0] + step * np.arange(columns)
        y = self.origin_m[1] + step * np.arange(rows)
        table = shape.height(x[None, :], y[:, None])
        self.table64 = table
        self.table = table.astype(np.float32)
        self.table.flags.writeable = False
        self.max_height_m = float(np.abs(table).max())

    # ------------------------------------------------------------ the truth (float64)
    def height(self, x_m: np.ndarray, y_m: np.ndarray) -> np.ndarray:
        """h (m) at world points, float64, same shape: bilinear in the table, border repeated."""
        x = np.asarray(x_m, dtype=np.float64)
        y = np.asarray(y_m, dtype=np.float64)
        rows, columns = self.table64.shape
        u = np.clip((x - self.origin_m[0]) / self.step_m, 0.0, columns - 1.0)
        v = np.clip((y - self.origin_m[1]) / self.step_m, 0.0, rows - 1.0)
        u0 = np.minimum(np.floor(u).astype(np.int64), columns - 2)
        v0 = np.minimum(np.floor(v).astype(np.int64), rows - 2)
        fu, fv = u - u0, v - v0
        t = self.table64
        top = t[v0, u0] * (1 - fu) + t[v0, u0 + 1] * fu
        bottom = t[v0 + 1, u0] * (1 - fu) + t[v0 + 1, u0 + 1] * fu
        return top * (1 - fv) + bottom * fv

    def floor_points(self, points_m: np.ndarray) -> np.ndarray:
        """Map points ``(N, 2)`` -> the points of the mat above them ``(N, 3)`` (m)."""
        points = np.asarray(points_m, dtype=np.float64).reshape(-1, 2)
        z = self.height(points[:, 0], points[:, 1])
        return np.column_stack([points, z])

    def intersect_exact(
        self, camera_m: np.ndarray, directions: np.ndarray, *, tol_m: float = 1e-12
    ) -> np.ndarray:
        """Where rays from ``camera_m`` (3,) along ``directions`` (N, 3) (going down) meet the mat:
        (N, 3), by fixed-point iteration in float64 until it moves less than ``tol_m`` (tests)."""
        c = np.asarray(camera_m, dtype=np.float64)
        d = np.asarray(directions, dtype=np.float64).reshape(-1, 3)
        run = d[:, :2] / (-d[:, 2:3])  # horizontal distance per metre of descent
        p0 = c[:2] + c[2] * run
        eta = self.height(p0[:, 0], p0[:, 1])
        for _ in range(200):
            p = p0 - eta[:, None] * run
            new = self.height(p[:, 0], p[:, 1])
            if np.max(np.abs(new - eta)) < tol_m:
                eta = new
                break
            eta = new
        p = p0 - eta[:, None] * run
        return np.column_stack([p, eta])

    # ------------------------------------------------------------ the renderer (float32)
    def padded_reader(self, square_size_m: float, pad_squares: int) -> PaddedHeights:
        """A reader of heights at padded square coordinates (the renderer's), heights in squares."""
        # table column = (x_m - origin) / step with x_m = (X - pad) * s
        scale = square_size_m / self.step_m
        return PaddedHeights(
            table_squares=np.ascontiguousarray(self.table / np.float32(square_size_m)),
            scale=np.float32(scale),
            offset_u=np.float32(-(pad_squares * square_size_m + self.origin_m[0]) / self.step_m),
            offset_v=np.float32(-(pad_squares * square_size_m + self.origin_m[1]) / self.step_m),
        )


@dataclass(frozen=True, eq=False)
class PaddedHeights:
    """Heights (in squares) at padded square coordinates, read with ``cv2.remap`` (float32, 2D)."""

    table_squares: np.ndarray
    scale: np.float32
    offset_u: np.float32
    offset_v: np.float32

    def heights(self, X: np.ndarray, Y: np.ndarray) -> np.ndarray:
        u = X * self.scale
        u += self.offset_u
        v = Y * self.scale
        v += self.offset_v
        return np.asarray(
            cv2.remap(self.table_squares, u, v, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        )

    def intersect(self, X: np.ndarray, Y: np.ndarray, gx: np.ndarray, gy: np.ndarray) -> None:
        """Move the plane cuts ``X``, ``Y`` (float32 2D, padded squares) onto the mat, in place.

        ``gx``, ``gy``: each ray's horizontal run per unit of descent (dimensionless).
        """
        X0, Y0 = X.copy(), Y.copy()
        iterates = [self.heights(X0, Y0)]  # eta_{k+1} = h(p0 - eta_k g) from eta_0 = 0
        for _ in range(RAY_ITERATIONS - 1):
            np.multiply(iterates[-1], gx, out=X)
            np.subtract(X0, X, out=X)
            np.multiply(iterates[-1], gy, out=Y)
            np.subtract(Y0, Y, out=Y)
            iterates.append(self.heights(X, Y))
        eta = _aitken(*iterates[-3:])
        np.multiply(eta, gx, out=X)
        np.subtract(X0, X, out=X)
        np.multiply(eta, gy, out=Y)
        np.subtract(Y0, Y, out=Y)


def _aitken(first: np.ndarray, second: np.ndarray, third: np.ndarray) -> np.ndarray:
    """Aitken's extrapolation of three fixed-point iterates: removes the error's linear part.

    With steps d1, d2 and ratio r = d2 / d1 the limit is third + d2 r / (1 - r); it is used
    where |r| <= 0.5 (a correction no larger than the last step), else the last iterate.
    """
    d1 = second - first
    d2 = third - second
    bend = d2 - d1
    safe = np.where(bend == 0, np.float32(1.0), bend)
    correction = d2 * d2 / safe
    ok = (bend != 0) & (np.abs(correction) <= np.abs(d2))
    return np.where(ok, third - correction, third)
