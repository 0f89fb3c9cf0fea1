"""A small window of the raw frame around a click, and sub-pixel sampling in it.

The refiners work on a float32 patch cut around the click (a few dozen pixels),
never on the whole frame: a click costs well under a millisecond of pixel work
after the frame is decoded.  Coordinates in and out are RAW-frame pixels
(OpenCV convention: the centre of the top-left pixel is (0, 0)).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np


@dataclass(frozen=True)
class Patch:
    """``pixels`` (h, w) or (h, w, c) float32 cut from a frame; frame pixel (u, v) is patch
    pixel (u - origin[0], v - origin[1])."""

    pixels: np.ndarray
    origin: tuple[int, int]

    def to_patch(self, points_px: np.ndarray) -> np.ndarray:
        return np.asarray(points_px, dtype=np.float64) - np.asarray(self.origin, dtype=np.float64)

    def to_frame(self, points_patch: np.ndarray) -> np.ndarray:
        return np.asarray(points_patch, dtype=np.float64) + np.asarray(
            self.origin, dtype=np.float64
        )

    def contains(self, points_patch: np.ndarray, *, margin: float = 1.0) -> np.ndarray:
        """(N,) bool: patch points at least ``margin`` px inside the patch."""
        p = np.asarray(points_patch, dtype=np.float64).reshape(-1, 2)
        h, w = self.pixels.shape[:2]
        return (
            (p[:, 0] >= margin)
            & (p[:, 1] >= margin)
            & (p[:, 0] <= w - 1 - margin)
            & (p[:, 1] <= h - 1 - margin)
        )


def cut_patch(image: np.ndarray, center_px: np.ndarray, radius_px: int) -> Patch | None:
    """The window of ``image`` within ``radius_px`` of ``center_px`` (clipped at the frame's
    border), as float32; None when the centre is outside the frame."""
    h, w = image.shape[:2]
    u, v = (float(x) for x in center_px)
    if not (np.isfinite(u) and np.isfinite(v)) or not (
        -0.5 <= u <= w - 0.5 and -0.5 <= v <= h - 0.5
    ):
        return None
    cu, cv = int(round(u)), int(round(v))
    x0, y0 = max(0, cu - radius_px), max(0, cv - radius_px)
    x1, y1 = min(w, cu + radius_px + 1), min(h, cv + radius_px + 1)
    return Patch(np.ascontiguousarray(image[y0:y1, x0:x1], dtype=np.float32), (x0, y0))


def sample(pixels: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Bilinear samples of a single-channel float32 image at (..., 2) sub-pixel points, shape (...).
    Points outside the image read as NaN."""
    pts = np.asarray(points, dtype=np.float32)
    shape = pts.shape[:-1]
    flat = pts.reshape(-1, 1, 2)
    values = cv2.remap(
        pixels,
        flat[..., 0],
        flat[..., 1],
        cv2.INTER_LINEAR,
        borderMode=cv2.BORDER_CONSTANT,
        borderValue=float("nan"),
    )
    return values.reshape(shape)
