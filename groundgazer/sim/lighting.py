"""Room light that is not even: ceiling-lamp glare on a glossy mat, and the robot's own shadow.

Both are smooth, so they are computed on a coarse grid of viewing rays (240
columns: every 8th pixel of a 1920-wide frame, the exact rays of those pixel
positions) and resized to the frame; neither moves any feature, so neither
touches the truth.

Glare (``Lamps``): lamps hang at fixed places in the room (a grid of
``lamp_spacing_m`` over the floor, randomly shifted, at ``lamp_height_m``).  A
glossy mat mirrors them: a pixel sees lamp L where its viewing ray, reflected
at the mat (the mat's own normal, so the waves bend the glare), points at L.
The reflection is a lobe exp(-a^2 / 2 sigma^2) in the angle a between the
reflected ray and the direction to L (sigma = ``glare_lobe_deg``), of
``glare_peak_dn`` DN (added to every channel, so its core saturates and its
edge is soft).  The patch lies where the floor is between camera and lamp, so it
moves over the floor as the robot drives (a lamp ~2.2 m ahead of a camera at
0.22 m puts it on the crosshair).

Shadow (``RobotShadow``): the robot's body keeps part of the room light off the
floor: a box fixed in R (``shadow_box_robot_m``), darkened by ``shadow_depth``
with a soft edge of ``shadow_penumbra_m``; it acts on the room light only (not
on the laser).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from groundgazer.camera import CameraModel
from groundgazer.floor import FloorMap
from groundgazer.sim.mat import MatShape

COARSE_COLUMNS = 240


@dataclass(frozen=True, eq=False)
class CoarseRays:
    """Unit viewing rays in C (3, h, w) at pixels (step k + (step - 1) / 2), and the frame size."""

    rays: np.ndarray
    size: tuple[int, int]
    step: int

    @classmethod
    def of(cls, camera: CameraModel) -> CoarseRays:
        width, height = camera.size
        step = max(1, width // COARSE_COLUMNS)
        w, h = math.ceil(width / step), math.ceil(height / step)
        u = step * np.arange(w) + (step - 1) / 2
        v = step * np.arange(h) + (step - 1) / 2
        uu, vv = np.meshgrid(u, v)
        rays = camera.pixel_rays(np.stack([uu.ravel(), vv.ravel()], axis=1)).T.reshape(3, h, w)
        rays = np.where(np.isfinite(rays), rays, 0.0)
        return cls(rays=rays, size=(width, height), step=step)

    def floor_points(
        self, R_world_camera: np.ndarray, camera_m: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(world directions (3, n), floor points (2, n) on z = 0, rays that go down (n,) bool)."""
        d = R_world_camera @ self.rays.reshape(3, -1)
        down = d[2] < -1e-3
        scale = np.where(down, camera_m[2] / np.where(down, -d[2], 1.0), 0.0)
        points = camera_m[:2, None] + scale * d[:2]
        return d, points, down

    def upsample(self, coarse: np.ndarray) -> np.ndarray:
        """A coarse field (h, w) at the frame's size, float32 (H, W)."""
        width, height = self.size
        w, h = coarse.shape[1], coarse.shape[0]
        # Coarse sample k sits at pixel step k + (step - 1) / 2: a plain resize of the padded grid
        # puts it there.
        field = cv2.resize(
            coarse.astype(np.float32),
            (w * self.step, h * self.step),
            interpolation=cv2.INTER_LINEAR,
        )
        return np.ascontiguousarray(field[:height, :width])


@dataclass(frozen=True, eq=False)
class Lamps:
    """Ceiling lamps ``positions_m`` (N, 3) in W, their reflection's peak (DN) and lobe (rad)."""

    positions_m: np.ndarray
    peak_dn: float
    lobe_rad: float

    @classmethod
    def over(
        cls,
        floor: FloorMap,
        *,
        spacing_m: float,
        height_m: float,
        peak_dn: float,
        lobe_deg: float,
        seed: int,
    ) -> Lamps:
        """A grid of lamps over the floor (and 2 m beyond), shifted and jittered by the seed."""
        rng = np.random.default_rng([int(seed), 0x1A3B])
        width, height = floor.size_m
        shift = rng.uniform(0.0, spacing_m, 2)
        xs = np.arange(-2.0 + shift[0], width + 2.0, spacing_m)
        ys = np.arange(-2.0 + shift[1], height + 2.0, spacing_m)
        grid = np.array([(x, y) for x in xs for y in ys])
        grid += rng.uniform(-0.15, 0.15, grid.shape) * spacing_m
        positions = np.column_stack([grid, np.full(len(grid), height_m)])
        return cls(positions_m=positions, peak_dn=float(peak_dn), lobe_rad=math.radians(lobe_deg))

    def glare(
        self,
        rays: CoarseRays,
        R_world_camera: np.ndarray,
        camera_m: np.ndarray,
        mat: MatShape | None,
    ) -> np.ndarray | None:
        """DN of lamp light mirrored into each pixel, float32 (H, W); None if no lamp shows."""
        d, points, down = rays.floor_points(R_world_camera, camera_m)
        normal = np.zeros_like(d)
        normal[2] = 1.0
        if mat is not None:
            gx, gy = mat.gradient(points[0], points[1])
            normal = np.stack([-gx, -gy, np.ones_like(gx)])
            normal /= np.linalg.norm(normal, axis=0)
        reflected = d - 2.0 * np.sum(d * normal, axis=0) * normal
        total = np.zeros(d.shape[1])
        floor_points = np.vstack([points, np.zeros(points.shape[1])])
        limit = 5.0 * self.lobe_rad
        for lamp in self.positions_m:
            towards = lamp[:, None] - floor_points
            towards /= np.linalg.norm(towards, axis=0)
            cos_angle = np.clip(np.sum(reflected * towards, axis=0), -1.0, 1.0)
            near = down & (cos_angle > math.cos(limit))
            if not near.any():
                continue
            angle = np.arccos(cos_angle[near])
            total[near] += self.peak_dn * np.exp(-0.5 * (angle / self.lobe_rad) ** 2)
        if not total.any():
            return None
        return rays.upsample(total.reshape(rays.rays.shape[1:]))


@dataclass(frozen=True)
class RobotShadow:
    """A soft dark box fixed in R: ``box_robot_m`` (x0, x1, y0, y1), ``depth`` 0..1, ``penumbra_m``."""

    box_robot_m: tuple[float, float, float, float]
    depth: float
    penumbra_m: float

    def factor(
        self,
        rays: CoarseRays,
        R_world_camera: np.ndarray,
        camera_m: np.ndarray,
        robot_xy_m: np.ndarray,
        theta_rad: float,
    ) -> np.ndarray:
        """Share of the room light that reaches each pixel's floor point, float32 (H, W) in (0, 1]."""
        _, points, down = rays.floor_points(R_world_camera, camera_m)
        c, s = math.cos(theta_rad), math.sin(theta_rad)
        dx, dy = points[0] - robot_xy_m[0], points[1] - robot_xy_m[1]
        x, y = c * dx + s * dy, c * dy - s * dx
        x0, x1, y0, y1 = self.box_robot_m
        inside = _soft_interval(x, x0, x1, self.penumbra_m) * _soft_interval(
            y, y0, y1, self.penumbra_m
        )
        inside[~down] = 0.0
        return rays.upsample((1.0 - self.depth * inside).reshape(rays.rays.shape[1:]))


def _soft_interval(x: np.ndarray, lo: float, hi: float, width: float) -> np.ndarray:
    """1 inside [lo, hi], 0 outside, a smoothstep of ``width`` centred on each end."""

    def step(t: np.ndarray) -> np.ndarray:
        t = np.clip(t / max(width, 1e-9) + 0.5, 0.0, 1.0)
        return t * t * (3.0 - 2.0 * t)

    return step(x - lo) * step(hi - x)
