"""Where and when the renderer looks: each pixel's viewing ray, and the samples inside a pixel.

``ray_field`` computes ``CameraModel.pixel_rays`` at every pixel centre once per
camera (about a second for 1920x1200) and shares it between simulators and
threads.  ``ExposureSamples`` places a pixel's samples in space (an n-rooks
pattern, point-symmetric about the pixel centre) and in time (stratified over
the exposure).
"""

from __future__ import annotations

import threading
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from groundgazer.camera import CameraModel

_RAY_CACHE: dict[tuple, RayField] = {}
_RAY_LOCK = threading.Lock()


@dataclass(frozen=True, eq=False)
class RayField:
    """Unit viewing rays in C at every pixel centre, planar: ``rays`` float32 ``(3, H, W)``.

    ``jitter`` float32 ``(H, W)``: a fixed uniform [0, 1) value per pixel (time jitter seed).
    """

    rays: np.ndarray
    jitter: np.ndarray

    @property
    def cos_off_axis(self) -> np.ndarray:
        """Cosine of each pixel's angle from the optical axis, float32 ``(H, W)``."""
        return self.rays[2]


def ray_field(camera: CameraModel) -> RayField:
    """The camera's rays, computed on first use and shared by every simulator with the same camera."""
    key = (camera.model, camera.width, camera.height, camera.K.tobytes(), camera.D.tobytes())
    with _RAY_LOCK:
        cached = _RAY_CACHE.get(key)
        if cached is None:
            cached = _compute_rays(camera)
            if len(_RAY_CACHE) >= 4:
                _RAY_CACHE.pop(next(iter(_RAY_CACHE)))
            _RAY_CACHE[key] = cached
    return cached


def _compute_rays(camera: CameraModel) -> RayField:
    width, height = camera.size
    rays = np.empty((3, height, width), dtype=np.float32)
    u = np.arange(width, dtype=np.float64)
    for r0 in range(0, height, 128):
        rows = np.arange(r0, min(height, r0 + 128), dtype=np.float64)
        uu, vv = np.meshgrid(u, rows)
        chunk = camera.pixel_rays(np.stack([uu.ravel(), vv.ravel()], axis=1))
        rays[:, r0 : r0 + len(rows)] = chunk.T.reshape(3, len(rows), width)
    if camera.model == "pinhole":
        rays[:, ~np.isfinite(rays).all(axis=0)] = 0.0
    jitter = np.random.default_rng(0x5EED).random((height, width), dtype=np.float32)
    for array in (rays, jitter):
        array.flags.writeable = False
    return RayField(rays, jitter)


@dataclass(frozen=True)
class ExposureSamples:
    """Where and when a pixel is sampled: ``offsets_px`` (n, 2) sub-pixel (du, dv), ``times_s`` (n,) from the frame time."""

    offsets_px: np.ndarray
    times_s: np.ndarray
    exposure_s: float

    def __post_init__(self) -> None:
        if self.offsets_px.shape != (len(self.times_s), 2):
            raise ValueError(
                f"offsets_px: expected ({len(self.times_s)}, 2), got {self.offsets_px.shape}"
            )

    @property
    def count(self) -> int:
        return len(self.times_s)

    @property
    def stratum_s(self) -> float:
        """Length of one time stratum (s): the span of the per-pixel time jitter."""
        return self.exposure_s / self.count

    @property
    def max_offset_px(self) -> float:
        return float(np.abs(self.offsets_px).max())

    @classmethod
    def stratified(cls, per_axis: int, exposure_s: float) -> ExposureSamples:
        """n = S^2 samples in an n-rooks pattern, point-symmetric about the pixel centre.

        Each sample has its own column and row stratum of width 1/n px, so an edge at any
        angle -- also the near-axis-aligned chessboard edges -- is resolved in steps of
        about 1/n px instead of 1/S; the point symmetry keeps the mean offset exactly zero
        (features do not move).  The n time strata of the exposure are dealt out by a
        fixed permutation.
        """
        n = per_axis * per_axis
        rows = _symmetric_rooks(n).copy()
        steps = (np.arange(n) + 0.5) / n - 0.5
        offsets = np.stack([steps, steps[rows]], axis=1)
        order = np.random.default_rng(20240607).permutation(n)
        times = ((order + 0.5) / n - 0.5) * exposure_s
        return cls(offsets_px=offsets, times_s=times, exposure_s=float(exposure_s))


@lru_cache(maxsize=16)
def _symmetric_rooks(n: int) -> np.ndarray:
    """A permutation p of 0..n-1 with p[n-1-k] = n-1-p[k] whose points (k, p[k]) are well spread.

    Deterministic: the best of a fixed set of random candidates by nearest-neighbour distance.
    """
    if n == 1:
        return np.zeros(1, dtype=np.int64)
    rng = np.random.default_rng(0x600D)
    best, best_score = np.arange(n), -1.0
    half = n // 2
    for _ in range(400):
        # Pair the columns k and n-1-k with the rows v and n-1-v, picked in random order.
        values = rng.permutation(half)
        flips = rng.integers(0, 2, half)
        p = np.empty(n, dtype=np.int64)
        for k in range(half):
            v = values[k] if flips[k] == 0 else n - 1 - values[k]
            p[k], p[n - 1 - k] = v, n - 1 - v
        if n % 2:
            p[half] = half
        points = np.stack([np.arange(n), p], axis=1).astype(np.float64)
        gaps = np.linalg.norm(points[:, None] - points[None], axis=2) + np.eye(n) * 1e9
        score = gaps.min()
        if score > best_score:
            best, best_score = p, score
    return best
