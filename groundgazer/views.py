"""The three ways a frame is shown: raw, undistorted and top-down, with exact point mappings.

``ViewMap`` maps between view pixels and raw-frame pixels both ways
analytically (through the camera model and the rig's top-down homography), so
a point clicked in any view is stored exactly in raw pixels; ``render`` warps
a raw frame into the view with precomputed remap tables.

- raw:         the camera frame itself.
- undistorted: a pinhole view of the same camera (same size, focal length
               scaled by ``undistorted_focal_scale`` so most of the fisheye's
               view fits).
- topdown:     the floor seen from above in the robot frame, forward up, at
               ``rig.topdown.px_per_m`` (needs the rig's top-down section).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import cv2
import numpy as np

from groundgazer.cvcompat import points2
from groundgazer.geometry import apply_homography
from groundgazer.rig import Rig

VIEW_NAMES = ("raw", "undistorted", "topdown")


@dataclass(frozen=True)
class ViewMap:
    """Mapping between one view's pixels and raw-frame pixels for a rig."""

    name: str
    rig: Rig
    undistorted_focal_scale: float = 0.5
    _cache: dict = field(default_factory=dict, compare=False, repr=False)

    def __post_init__(self) -> None:
        if self.name not in VIEW_NAMES:
            raise ValueError(f"view must be one of {', '.join(VIEW_NAMES)}, got {self.name!r}")
        if self.name == "topdown":
            self.rig.require_topdown()

    @property
    def size(self) -> tuple[int, int]:
        """(width, height) of the view image."""
        if self.name == "topdown":
            assert self.rig.topdown is not None
            return self.rig.topdown.size_px
        return self.rig.camera.size

    @cached_property
    def K_undistorted(self) -> np.ndarray:
        camera = self.rig.camera
        K = camera.K.copy()
        K[0, 0] *= self.undistorted_focal_scale
        K[1, 1] *= self.undistorted_focal_scale
        K[0, 1] *= self.undistorted_focal_scale
        return K

    def _view_to_normalized(self, points: np.ndarray) -> np.ndarray:
        if self.name == "topdown":
            topdown = self.rig.topdown
            assert topdown is not None
            robot = apply_homography(np.linalg.inv(topdown.H_topdown_robot), points)
            return topdown.normalized_from_robot(robot)
        return apply_homography(np.linalg.inv(self.K_undistorted), points)

    def _normalized_to_view(self, normalized: np.ndarray) -> np.ndarray:
        if self.name == "topdown":
            topdown = self.rig.topdown
            assert topdown is not None
            return apply_homography(
                topdown.H_topdown_robot, topdown.robot_from_normalized(normalized)
            )
        return apply_homography(self.K_undistorted, normalized)

    def to_raw(self, points_view: np.ndarray) -> np.ndarray:
        """``(N,2)`` view pixels -> ``(N,2)`` raw-frame pixels (NaN where the view shows no camera pixel)."""
        points = points2(points_view)
        if self.name == "raw":
            return points.copy()
        return self.rig.camera.distort_normalized(self._view_to_normalized(points))

    def from_raw(self, points_raw: np.ndarray) -> np.ndarray:
        """``(N,2)`` raw-frame pixels -> ``(N,2)`` view pixels."""
        points = points2(points_raw)
        if self.name == "raw":
            return points.copy()
        return self._normalized_to_view(self.rig.camera.undistort_normalized(points))

    def remap_tables(self) -> tuple[np.ndarray, np.ndarray]:
        """Fixed-point remap tables (cv2.convertMaps) from view pixels to raw pixels, computed once."""
        if "tables" not in self._cache:
            w, h = self.size
            u, v = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
            raw = self.to_raw(np.stack([u.ravel(), v.ravel()], axis=1))
            raw = np.where(np.isfinite(raw), raw, -1.0)
            map_x = raw[:, 0].reshape(h, w).astype(np.float32)
            map_y = raw[:, 1].reshape(h, w).astype(np.float32)
            self._cache["tables"] = cv2.convertMaps(map_x, map_y, cv2.CV_16SC2)
        return self._cache["tables"]

    def render(self, image: np.ndarray) -> np.ndarray:
        """Warp a raw frame into this view (bilinear); pixels outside the camera's view are black."""
        if self.name == "raw":
            return image
        map1, map2 = self.remap_tables()
        return cv2.remap(image, map1, map2, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)
