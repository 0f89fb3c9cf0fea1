"""Square identity: which world squares the local lattice is, from markers or from tracking.

The lattice fixes position modulo one square and heading modulo 90 deg.  A
``GridAlignment`` is the missing part, a symmetry of the grid:
world_squares = R(90 deg * quarter_turns) @ lattice + offset.  It comes from
a marker (payload -> square, top edge -> rotation) or from the constant-velocity
prediction of the pose (the paper's nearest-neighbour choice of the four
angles and its square jumps, done in one step).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from groundgazer.camera import CameraModel
from groundgazer.floor import FloorMap
from groundgazer.geometry import SE2, apply_homography, wrap_deg
from groundgazer.localize.markers import MarkerDetection

_QUARTER = np.array(
    [[[1, 0], [0, 1]], [[0, -1], [1, 0]], [[-1, 0], [0, -1]], [[0, 1], [-1, 0]]], dtype=np.float64
)


@dataclass(frozen=True)
class GridAlignment:
    """world (squares) = R(90 * quarter_turns) @ lattice + offset."""

    quarter_turns: int
    offset: tuple[int, int]

    @property
    def rotation(self) -> np.ndarray:
        return _QUARTER[self.quarter_turns % 4]

    def world_from_lattice(self, lattice: np.ndarray, square_m: float) -> np.ndarray:
        """``(N,2)`` lattice coordinates -> ``(N,2)`` world metres."""
        pts = np.asarray(lattice, dtype=np.float64).reshape(-1, 2)
        return (pts @ self.rotation.T + np.asarray(self.offset, dtype=np.float64)) * square_m

    def lattice_from_world(self, points_m: np.ndarray, square_m: float) -> np.ndarray:
        pts = np.asarray(points_m, dtype=np.float64).reshape(-1, 2) / square_m - np.asarray(
            self.offset, dtype=np.float64
        )
        return pts @ self.rotation  # R^-1 = R^T; row vectors: x R^T^T

    def heading_deg(self, heading_lattice_deg: float) -> float:
        return float(wrap_deg(90.0 * self.quarter_turns + heading_lattice_deg))

    def correction_to(self, other: GridAlignment, square_m: float) -> SE2:
        """T_other_self: maps this alignment's frame to ``other``'s (a grid symmetry)."""
        turns = (other.quarter_turns - self.quarter_turns) % 4
        R = _QUARTER[turns]
        t = (
            np.asarray(other.offset, dtype=np.float64)
            - R @ np.asarray(self.offset, dtype=np.float64)
        ) * square_m
        return SE2((float(t[0]), float(t[1])), 90.0 * turns if turns != 3 else -90.0)


@dataclass(frozen=True)
class PredictionMatch:
    """The alignment nearest a predicted pose and how far the measurement is from it."""

    alignment: GridAlignment
    residual_squares: float  # distance of the measured position from the prediction, in squares
    residual_deg: float


def align_to_prediction(
    centre_lattice: np.ndarray,
    heading_lattice_deg: float,
    *,
    predicted_m: np.ndarray,
    predicted_deg: float,
    square_m: float,
) -> PredictionMatch:
    """Choose the rotation (k * 90 deg) and integer offset that put the measurement nearest the prediction."""
    turns = int(np.round((predicted_deg - heading_lattice_deg) / 90.0)) % 4
    residual_deg = float(wrap_deg(90.0 * turns + heading_lattice_deg - predicted_deg))
    rotated = _QUARTER[turns] @ np.asarray(centre_lattice, dtype=np.float64)
    raw_offset = np.asarray(predicted_m, dtype=np.float64) / square_m - rotated
    offset = np.round(raw_offset)
    residual = float(np.linalg.norm(raw_offset - offset))
    return PredictionMatch(
        GridAlignment(turns, (int(offset[0]), int(offset[1]))), residual, residual_deg
    )


def parity_alternatives(
    match: PredictionMatch, centre_lattice: np.ndarray, *, predicted_m: np.ndarray, square_m: float
) -> list[tuple[float, GridAlignment]]:
    """The four one-square neighbours of a match's offset, with their distance from the prediction (squares)."""
    rotated = match.alignment.rotation @ np.asarray(centre_lattice, dtype=np.float64)
    raw_offset = np.asarray(predicted_m, dtype=np.float64) / square_m - rotated
    out = []
    for d in ((1, 0), (-1, 0), (0, 1), (0, -1)):
        offset = np.asarray(match.alignment.offset) + d
        out.append(
            (
                float(np.linalg.norm(raw_offset - offset)),
                GridAlignment(match.alignment.quarter_turns, (int(offset[0]), int(offset[1]))),
            )
        )
    return sorted(out, key=lambda item: item[0])


def square_is_dark(floor: FloorMap, square: tuple[int, int]) -> bool:
    return floor.square_color(*square) == "blue"


def crosshair_square(
    alignment: GridAlignment, centre_lattice: np.ndarray, floor: FloorMap
) -> tuple[int, int]:
    world = alignment.world_from_lattice(np.asarray(centre_lattice)[None], floor.square_size_m)[0]
    return floor.square_of(world)


def align_to_marker(
    detection: MarkerDetection,
    *,
    H_lattice_normalized: np.ndarray,
    camera: CameraModel,
    floor: FloorMap,
    max_centre_error: float = 0.25,
    max_angle_error_deg: float = 20.0,
) -> GridAlignment | None:
    """The alignment a decoded marker implies, or None if it does not sit in one lattice square.

    The marker's centre in lattice coordinates names its lattice square; its
    top edge (corners 0-1) faces ``up_deg`` in the world, which fixes the
    quarter turns; payload -> world square fixes the offset.
    """
    marker = detection.marker
    if marker is None or detection.square is None:
        return None
    normalized = camera.undistort_normalized(detection.corners_px)
    if not np.isfinite(normalized).all():
        return None
    corners = apply_homography(H_lattice_normalized, normalized)
    centre = corners.mean(axis=0)
    cell = np.floor(centre)
    if np.any(np.abs(centre - cell - 0.5) > max_centre_error):
        return None
    up = 0.5 * (corners[0] + corners[1]) - 0.5 * (corners[2] + corners[3])
    up_lattice_deg = float(np.rad2deg(np.arctan2(up[1], up[0])))
    turns = int(np.round((marker.up_deg - up_lattice_deg) / 90.0)) % 4
    if abs(float(wrap_deg(90.0 * turns + up_lattice_deg - marker.up_deg))) > max_angle_error_deg:
        return None
    R = _QUARTER[turns]
    world_centre = np.asarray(marker.square, dtype=np.float64) + 0.5
    offset = np.round(world_centre - R @ (cell + 0.5))
    return GridAlignment(turns, (int(offset[0]), int(offset[1])))


def vote_alignment(alignments: list[GridAlignment]) -> tuple[GridAlignment | None, int, int]:
    """The most common alignment, its votes, and the number of dissenting markers."""
    if not alignments:
        return None, 0, 0
    counts: dict[GridAlignment, int] = {}
    for a in alignments:
        counts[a] = counts.get(a, 0) + 1
    best = max(counts, key=lambda a: counts[a])
    return best, counts[best], len(alignments) - counts[best]
