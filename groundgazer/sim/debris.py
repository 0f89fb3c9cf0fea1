"""Dust and debris fixed on the floor: small specks and hairs, dark and light.

``scatter_debris`` places ``dust_per_m2`` particles per square metre over the
floor (seeded: the same floor in every frame):

- 60 % specks: irregular blobs 0.3-1.5 mm across (log-uniform), 70 % dark
  (grey-brown grit), 30 % light (lint, paper crumbs);
- 40 % hairs and fibres: 5-30 mm long, 0.05-0.1 mm wide, gently curved, 60 %
  dark (hair), 40 % light (textile fibres);
- opacity 0.6-0.95.

They are drawn in image space: each particle's outline (on the mat, with its
heights) is projected through the frame's true camera, filled at 4x the
resolution and area-averaged, then blended over the floor's colour before the
room light acts on it (so it takes the shadow and the light field, and the
laser light adds on top).  Dust is not motion blurred (4 ms at 0.3 m/s is
1.2 mm, about two pixels).  It hides a little of the floor; it never moves a
feature, so the truth is untouched.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import cv2
import numpy as np

from groundgazer.floor import FloorMap

DARK_BGR = (52.0, 58.0, 66.0)
LIGHT_BGR = (212.0, 214.0, 216.0)
_SUPER = 4


@dataclass(frozen=True, eq=False)
class Particle:
    """One piece of debris: ``outline_m`` (K, 2) in W (a speck's polygon, a hair's centre line),
    ``width_m`` (hairs; 0 for specks), colour and opacity."""

    outline_m: np.ndarray
    width_m: float
    bgr: tuple[float, float, float]
    opacity: float

    @property
    def is_hair(self) -> bool:
        return self.width_m > 0


def scatter_debris(floor: FloorMap, *, per_m2: float, seed: int) -> tuple[Particle, ...]:
    """Seeded debris over the whole floor, ``per_m2`` particles per square metre on average."""
    if per_m2 <= 0:
        return ()
    rng = np.random.default_rng([int(seed), 0xD057])
    width, height = floor.size_m
    count = int(rng.poisson(per_m2 * width * height))
    particles = []
    for _ in range(count):
        centre = rng.uniform([0.0, 0.0], [width, height])
        if rng.uniform() < 0.6:
            diameter = math.exp(rng.uniform(math.log(0.0003), math.log(0.0015)))
            angles = np.sort(rng.uniform(0.0, 2 * np.pi, 7))
            radii = 0.5 * diameter * rng.uniform(0.6, 1.0, 7)
            outline = centre + np.stack([radii * np.cos(angles), radii * np.sin(angles)], axis=1)
            dark = rng.uniform() < 0.7
            hair_width = 0.0
        else:
            length = rng.uniform(0.005, 0.030)
            direction = rng.uniform(0.0, 2 * np.pi)
            bend = rng.uniform(-0.4, 0.4)  # radians of turn over the hair's length
            t = np.linspace(-0.5, 0.5, 9)
            heading = direction + bend * t
            steps = np.stack([np.cos(heading), np.sin(heading)], axis=1) * (length / 8)
            outline = np.cumsum(steps, axis=0)
            outline += centre - outline.mean(axis=0)
            dark = rng.uniform() < 0.6
            hair_width = float(rng.uniform(0.00005, 0.0001))
        particles.append(
            Particle(
                outline_m=outline,
                width_m=hair_width,
                bgr=DARK_BGR if dark else LIGHT_BGR,
                opacity=float(rng.uniform(0.6, 0.95)),
            )
        )
    return tuple(particles)


def draw_debris(
    image: np.ndarray,
    particles: tuple[Particle, ...],
    project: Callable[[np.ndarray], np.ndarray],
    *,
    near_m: np.ndarray,
    radius_m: float = 3.0,
) -> None:
    """Blend ``particles`` within ``radius_m`` of ``near_m`` (2,) into float BGR ``image`` in place.

    ``project``: floor points (K, 2) in W -> raw pixels (K, 2) of this frame (NaN if unseen).
    """
    height, width = image.shape[:2]
    nearby = [p for p in particles if np.hypot(*(p.outline_m[0] - near_m)) <= radius_m]
    if not nearby:
        return
    # One projection for all outlines, then split back per particle.
    counts = np.cumsum([len(p.outline_m) for p in nearby])[:-1]
    projected = np.split(project(np.concatenate([p.outline_m for p in nearby])), counts)
    for particle, pixels in zip(nearby, projected, strict=True):
        if not np.all(np.abs(pixels) < 1e6):  # unseen, or beyond the horizon
            continue
        lo = np.floor(pixels.min(axis=0)).astype(int) - 2
        hi = np.ceil(pixels.max(axis=0)).astype(int) + 3
        if hi[0] <= 0 or hi[1] <= 0 or lo[0] >= width or lo[1] >= height:
            continue
        lo, hi = np.maximum(lo, 0), np.minimum(hi, [width, height])
        if np.any(hi - lo > 400):  # a hair seen at a grazing angle near the horizon: skip it
            continue
        coverage = _coverage(particle, pixels - lo, hi - lo)
        alpha = (coverage * np.float32(particle.opacity))[..., None]
        patch = image[lo[1] : hi[1], lo[0] : hi[0]]
        patch *= 1.0 - alpha
        patch += alpha * np.asarray(particle.bgr, dtype=np.float32)


def _coverage(particle: Particle, pixels: np.ndarray, size: np.ndarray) -> np.ndarray:
    """Share of each pixel (float32, size[1] x size[0]) the particle covers, from a 4x raster."""
    shift = 3
    scale = _SUPER * (1 << shift)
    # Pixel centres are at integer coordinates: their 4x4 block starts half a pixel before.
    points = np.round((pixels + 0.5) * scale - (1 << shift) / 2).astype(np.int32)
    raster = np.zeros((size[1] * _SUPER, size[0] * _SUPER), dtype=np.uint8)
    gain = 1.0
    if particle.is_hair:
        length_px = float(np.sum(np.linalg.norm(np.diff(pixels, axis=0), axis=1)))
        length_m = float(np.sum(np.linalg.norm(np.diff(particle.outline_m, axis=0), axis=1)))
        width_px = particle.width_m * length_px / max(length_m, 1e-9) * _SUPER
        thickness = max(1, round(width_px))
        gain = min(1.0, width_px / thickness)  # a hair thinner than a raster pixel: fainter
        cv2.polylines(raster, [points], False, 255, thickness, cv2.LINE_8, shift)
    else:
        cv2.fillPoly(raster, [points], 255, cv2.LINE_8, shift)
    coverage = cv2.resize(raster, (int(size[0]), int(size[1])), interpolation=cv2.INTER_AREA)
    return coverage.astype(np.float32) * np.float32(gain / 255.0)
