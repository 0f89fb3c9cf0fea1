"""``FrameResult``: everything the localizer found in one frame (the server, labeler, check view and bench read it)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from groundgazer.geometry import SE2
from groundgazer.localize.identity import GridAlignment
from groundgazer.localize.markers import MarkerDetection
from groundgazer.localize.measure import FrameMeasurement
from groundgazer.poses import Pose


@dataclass(frozen=True)
class FrameResult:
    """One frame's result.  Pixels are raw-frame pixels (OpenCV convention).

    ``pose``: the pose (status, anchored, square, sigmas, reason).
    ``crosshair_px`` (2,): raw pixel of the crosshair centre used (None without one).
    ``corners_px`` (N,2) / ``corners_world_m`` (N,2): the corners used in the fit and
    their world positions (in the segment's frame while not anchored).
    ``markers``: decoded markers (empty when no search ran this frame).
    ``anchor_correction``: set on the frame that anchored a relative segment: T_world_segment,
    to apply to that segment's earlier, unanchored poses, i.e. those of frames
    ``anchor_from_frame`` (None: all earlier unanchored ones) up to this one.
    ``measurement`` / ``alignment``: the frame's measurement in its own lattice and the grid
    symmetry that put it into the world (what ``overlay.overlay_geometry`` draws from).
    ``events``: things a user should hear about (e.g. a marker contradicting the track).
    ``timings_ms``: per stage, plus ``total``.
    """

    pose: Pose
    crosshair_px: np.ndarray | None = None
    corners_px: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    corners_world_m: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    markers: tuple[MarkerDetection, ...] = ()
    anchor_correction: SE2 | None = None
    anchor_from_frame: int | None = None
    measurement: FrameMeasurement | None = None
    alignment: GridAlignment | None = None
    events: tuple[str, ...] = ()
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

    @property
    def crosshair_source(self) -> str:
        """laser | vibration | recent | virtual | none: where the crosshair came from."""
        return self.measurement.crosshair_source if self.measurement is not None else "none"

    @property
    def residual_px(self) -> float | None:
        """RMS reprojection residual of the corners in the local homography (px)."""
        m = self.measurement
        return m.homography.residual_px if m is not None and m.homography is not None else None
