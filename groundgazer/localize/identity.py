"""Square identity: which world squares the local lattice is, from markers or from tracking.

The lattice fixes position modulo one square and heading modulo 90 deg.  A
``GridAlignment`` is the missing part, a symmetry of the grid:
world_squares = R(90 deg * quarter_turns) @ lattice + offset.  It comes from
a marker (payload -> square, top edge -> rotation) or from tracking: the
paper's nearest of four angles and its square jumps, made safe by asking which
symmetries the robot's motion since the last pose allows at all
(``candidate_alignments``): only a single one is taken.  The colour of the
crosshair's square (``ColourRule``, ``colour_matches``) halves the candidates.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from groundgazer.camera import CameraModel
from groundgazer.floor import FloorMap
from groundgazer.geometry import SE2, apply_homography, wrap_deg
from groundgazer.localize.markers import MarkerDetection

MAX_CANDIDATE_SQUARES = 6  # candidate_alignments lists offsets this far from the prediction at most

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
class Observation:
    """What identity needs of one frame's measurement, in the frame's own lattice L:
    the crosshair ``centre_lattice`` (2,) squares, the heading of robot +x
    ``heading_lattice_deg``, and ``origin_dark``: lattice square (0, 0) looked blue
    (None: no colour vote)."""

    centre_lattice: np.ndarray
    heading_lattice_deg: float
    origin_dark: bool | None = None

    @property
    def cell(self) -> tuple[int, int]:
        """The lattice square the crosshair lies in."""
        i, j = np.floor(np.asarray(self.centre_lattice, dtype=np.float64)).astype(int)
        return int(i), int(j)

    @property
    def cell_dark(self) -> bool | None:
        """Is the crosshair's lattice square blue (from the corners' colour vote)?"""
        if self.origin_dark is None:
            return None
        i, j = self.cell
        return self.origin_dark == ((i + j) % 2 == 0)


@dataclass(frozen=True)
class ColourRule:
    """Which squares of a frame of reference are blue: the floor map's rule (the world),
    or, in a relative segment, the colour of the segment's square (0, 0) (None: not known)."""

    floor: FloorMap | None = None
    origin_dark: bool | None = None

    def dark(self, square: tuple[int, int]) -> bool | None:
        if self.floor is not None:
            return self.floor.square_color(*square) == "blue"
        if self.origin_dark is None:
            return None
        return self.origin_dark == ((square[0] + square[1]) % 2 == 0)


def square_of(
    alignment: GridAlignment, centre_lattice: np.ndarray, square_m: float
) -> tuple[int, int]:
    """The square (of the alignment's frame of reference) the crosshair lies in."""
    world = alignment.world_from_lattice(np.asarray(centre_lattice)[None], square_m)[0]
    i, j = np.floor(world / square_m).astype(int)
    return int(i), int(j)


def colour_matches(
    observation: Observation, alignment: GridAlignment, rule: ColourRule, square_m: float
) -> bool:
    """The square colour this alignment implies agrees with the colour measured (True when
    either is unknown).  A wrong square by one (along a grid axis) always fails this."""
    measured = observation.cell_dark
    if measured is None:
        return True
    expected = rule.dark(square_of(alignment, observation.centre_lattice, square_m))
    return expected is None or expected == measured


def origin_dark_of(
    observation: Observation, alignment: GridAlignment, square_m: float
) -> bool | None:
    """The colour of square (0, 0) of the alignment's frame implied by this observation (the
    colour rule a new relative segment starts with)."""
    measured = observation.cell_dark
    if measured is None:
        return None
    i, j = square_of(alignment, observation.centre_lattice, square_m)
    return measured == ((i + j) % 2 == 0)


@dataclass(frozen=True)
class Candidate:
    """An alignment the motion bound allows: the measured position is ``distance_m`` from the
    prediction, the heading ``turn_error_deg``."""

    alignment: GridAlignment
    distance_m: float
    turn_error_deg: float


def candidate_alignments(
    observation: Observation,
    *,
    predicted_m: np.ndarray,
    predicted_deg: float,
    reach_m: float,
    reach_deg: float,
    square_m: float,
    rule: ColourRule,
    floor: FloorMap | None = None,
) -> list[Candidate]:
    """Every grid symmetry that puts this measurement within the motion bound of the
    prediction, nearest first: the quarter turns whose heading is within ``reach_deg``,
    the whole-square offsets whose position is within ``reach_m``, of the colour the
    corners measured, and (``floor`` given: the world) on the floor map.

    One candidate: the square identity is certain.  More: the motion since the last pose
    allows several squares and nearest-neighbour would be a guess.  None: the
    measurement contradicts the motion the robot can do.
    """
    centre = np.asarray(observation.centre_lattice, dtype=np.float64)
    predicted = np.asarray(predicted_m, dtype=np.float64) / square_m
    radius = reach_m / square_m
    measured_dark = observation.cell_dark
    # A bound of many squares is ambiguous anyway: list the nearest ones only (enough to say so).
    span = min(radius, MAX_CANDIDATE_SQUARES)
    out: list[Candidate] = []
    for turns in range(4):
        turn_error = float(wrap_deg(90.0 * turns + observation.heading_lattice_deg - predicted_deg))
        if abs(turn_error) > reach_deg:
            continue
        rotated = _QUARTER[turns] @ centre
        raw = predicted - rotated
        lo = np.ceil(raw - span).astype(int)
        hi = np.floor(raw + span).astype(int)
        grid_x, grid_y = np.meshgrid(np.arange(lo[0], hi[0] + 1), np.arange(lo[1], hi[1] + 1))
        ox, oy = grid_x.ravel(), grid_y.ravel()
        distance = np.hypot(ox - raw[0], oy - raw[1]) * square_m
        keep = distance <= reach_m
        # the crosshair's square in the candidate frame: floor(R c + offset)
        si = np.floor(rotated[0] + ox).astype(int)
        sj = np.floor(rotated[1] + oy).astype(int)
        if measured_dark is not None:
            expected = _dark_squares(rule, si, sj)
            if expected is not None:
                keep &= expected == measured_dark
        if floor is not None:
            keep &= (si >= 0) & (si < floor.columns) & (sj >= 0) & (sj < floor.rows)
        for k in np.flatnonzero(keep):
            alignment = GridAlignment(turns, (int(ox[k]), int(oy[k])))
            out.append(Candidate(alignment, float(distance[k]), turn_error))
    out.sort(key=lambda c: (c.distance_m, abs(c.turn_error_deg)))
    return out


def _dark_squares(rule: ColourRule, i: np.ndarray, j: np.ndarray) -> np.ndarray | None:
    """``rule.dark`` for arrays of squares (None when the rule does not know the colours)."""
    if rule.floor is not None:
        even_dark = rule.floor.even_color == "blue"
        return ((i + j) % 2 == 0) == even_dark
    if rule.origin_dark is None:
        return None
    return ((i + j) % 2 == 0) == rule.origin_dark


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
    normalized = (
        detection.corners_normalized
        if detection.corners_normalized is not None
        else camera.undistort_normalized(detection.corners_px)
    )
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
