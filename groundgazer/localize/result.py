"""``FrameResult``: everything the localizer found in one frame (the server, labeler, check view and bench read it)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from groundgazer.geometry import SE2
from groundgazer.localize.markers import MarkerDetection
from groundgazer.poses import Pose


@dataclass(frozen=True)
class FrameResult:
    """One frame's result.  Pixels are raw-frame pixels (OpenCV convention).

    ``pose``: the pose (status, anchored, square).
    ``crosshair_px`` (2,): raw pixel of the crosshair centre used (None without one).
    ``corners_px`` (N,2) / ``corners_world_m`` (N,2): the corners used in the fit and
    their world positions (in the start frame while not anchored).
    ``square_corners_px`` (4,2): the crosshair square's corners, counter-clockwise
    from its (i*s, j*s) corner.
    ``markers``: decoded markers (empty when no search ran this frame).
    ``anchor_correction``: set on the frame that first anchored: T_world_start,
    to apply to the earlier, unanchored poses.
    ``crosshair_arms_px``: sampled points of the two fitted laser lines, for drawing.
    ``timings_ms``: per stage, plus ``total``.
    """

    pose: Pose
    crosshair_px: np.ndarray | None = None
    corners_px: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    corners_world_m: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    square_corners_px: np.ndarray | None = None
    markers: tuple[MarkerDetection, ...] = ()
    anchor_correction: SE2 | None = None
    crosshair_arms_px: tuple[np.ndarray, ...] = ()
    crosshair_source: str = "none"
    residual_px: float | None = None
    timings_ms: dict[str, float] = field(default_factory=dict)

    def __post_init__(self) -> None:
        corners = np.asarray(self.corners_px, dtype=np.float64).reshape(-1, 2)
        world = np.asarray(self.corners_world_m, dtype=np.float64).reshape(-1, 2)
        if len(corners) != len(world):
            raise ValueError(
                f"corners_px and corners_world_m must have the same length, got {len(corners)} and {len(world)}"
            )
        object.__setattr__(self, "corners_px", corners)
        object.__setattr__(self, "corners_world_m", world)
        if self.crosshair_px is not None:
            px = np.asarray(self.crosshair_px, dtype=np.float64)
            if px.shape != (2,):
                raise ValueError(f"crosshair_px: expected shape (2,), got {px.shape}")
            object.__setattr__(self, "crosshair_px", px)
        if self.square_corners_px is not None:
            sq = np.asarray(self.square_corners_px, dtype=np.float64)
            if sq.shape != (4, 2):
                raise ValueError(f"square_corners_px: expected shape (4,2), got {sq.shape}")
            object.__setattr__(self, "square_corners_px", sq)
