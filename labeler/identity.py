"""Which world corners the clicked P1, P2, P3 are: a discrete choice, never a position.

A square has 4 corners and each corner 2 neighbours, so there are 8 ways to
name (P1, P2, P3); the clicks' handedness on the floor (P1->P2->P3 turning
counter-clockwise or clockwise seen from above) leaves 4, whose headings
differ by multiples of 90 deg.  Three ways to choose:

- ``corners_world_m`` given: checked (a grid square's corners, in the clicks'
  handedness) and used as is;
- ``square`` given: the 4 namings of that square, the one whose heading is
  nearest the estimate's heading;
- neither: the estimate's square and its 8 neighbours, the naming nearest the
  estimate's heading, then the square that puts the label nearest the
  estimate (so a crosshair just across a square border from the estimate
  still lands in the square the person clicked); refused when the estimate
  is not clearly nearer to one square's reading (an error of more than about
  a third of a square).

The estimate only picks among these; the position within the square always
comes from the clicks.  A person may follow a y-direction line for P2 by
mistake: the heading is still right (``p2_along`` says which line it was).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from groundgazer.floor import FloorMap
from groundgazer.geometry import wrap_deg
from groundgazer.poses import Pose
from labeler.geometry import FloorClicks, LabelRejected, pose_from_identity

HEADING_TOLERANCE_DEG = (
    30.0  # the estimate must be this close to a naming's heading (they are 90 apart)
)
AMBIGUITY_RATIO = (
    0.5  # ... and at most half as far from the chosen square's reading as from the next one
)


@dataclass(frozen=True)
class CornerIdentity:
    """World corners (3, 2) metres of P1, P2, P3, the square (i, j) they belong to, and P1->P2's line."""

    corners_world_m: np.ndarray
    square: tuple[int, int]
    p2_along: str

    def __post_init__(self) -> None:
        corners = np.asarray(self.corners_world_m, dtype=np.float64)
        if corners.shape != (3, 2):
            raise ValueError(
                f"CornerIdentity.corners_world_m: expected shape (3, 2), got {corners.shape}"
            )
        object.__setattr__(self, "corners_world_m", corners)


def square_namings(
    square: tuple[int, int], *, floor: FloorMap, handedness: int
) -> list[CornerIdentity]:
    """The 4 namings of square (i, j)'s corners as (P1, P2, P3) with the given handedness (+1 CCW, -1 CW)."""
    ccw = floor.square_corners_m(*square)  # counter-clockwise from (i*s, j*s)
    namings = []
    for k in range(4):
        ahead, behind = ccw[(k + 1) % 4], ccw[(k - 1) % 4]
        p2, p3 = (ahead, behind) if handedness > 0 else (behind, ahead)
        edge = p2 - ccw[k]
        namings.append(
            CornerIdentity(
                np.vstack([ccw[k], p2, p3]),
                (int(square[0]), int(square[1])),
                "x" if abs(edge[0]) > abs(edge[1]) else "y",
            )
        )
    return namings


def identity_from_corners(
    corners_world_m: Sequence[Sequence[float]] | np.ndarray, *, floor: FloorMap, handedness: int
) -> CornerIdentity:
    """Check explicit world corners of P1, P2, P3 (within 0.5 mm of grid corners) and snap them to the grid."""
    try:
        corners = np.asarray(corners_world_m, dtype=np.float64)
    except (TypeError, ValueError):
        raise LabelRejected(
            f"corners_world_m: expected three [x, y] pairs, got {corners_world_m!r}",
            field="corners_world_m",
        ) from None
    if corners.shape != (3, 2) or not np.all(np.isfinite(corners)):
        raise LabelRejected(
            f"corners_world_m: expected three finite [x, y] pairs in metres, got {corners.tolist()}",
            field="corners_world_m",
        )
    s = floor.square_size_m
    grid = np.round(corners / s)
    if np.max(np.abs(corners - grid * s)) > 5e-4:
        raise LabelRejected(
            f"corners_world_m: {corners.tolist()} are not chessboard corners (multiples of {s:.5f} m)",
            field="corners_world_m",
        )
    steps = grid[1:] - grid[0]  # in squares: must be unit steps along the two different axes
    cross = steps[0][0] * steps[1][1] - steps[0][1] * steps[1][0]
    if not all(np.sum(np.abs(step)) == 1 for step in steps) or cross == 0:
        raise LabelRejected(
            "corners_world_m: P2 and P3 must be the two corners next to P1 (one along x, one along y)",
            field="corners_world_m",
        )
    if np.sign(cross) != handedness:
        raise LabelRejected(
            "corners_world_m run the other way round than the clicks (a mirror image): check the order P1, P2, P3",
            field="corners_world_m",
        )
    square = (int(np.min(grid[:, 0])), int(np.min(grid[:, 1])))
    if not floor.contains_square(*square):
        raise LabelRejected(
            f"corners_world_m: square {list(square)} is off the {floor.columns}x{floor.rows} floor",
            field="corners_world_m",
        )
    return CornerIdentity(grid * s, square, "x" if steps[0][0] != 0 else "y")


def _usable_heading(estimate: Pose | None, *, need: str) -> float:
    """The estimate's heading (degrees), if it can name the corners."""
    if estimate is None or estimate.theta_deg is None or not np.isfinite(estimate.theta_deg):
        raise LabelRejected(
            f"the frame has no estimate to tell which corners were clicked; give {need}",
            field="estimate",
        )
    if not estimate.anchored:
        raise LabelRejected(
            f"the frame's estimate is not anchored to a marker yet, so its square and heading are only relative; give {need}",
            field="estimate",
        )
    return float(estimate.theta_deg)


def resolve_identity(
    floor_clicks: FloorClicks,
    *,
    floor: FloorMap,
    estimate: Pose | None = None,
    square: Sequence[int] | None = None,
    corners_world_m: Sequence[Sequence[float]] | np.ndarray | None = None,
) -> tuple[CornerIdentity, str, int]:
    """Name the clicked corners; returns (identity, mode, number of candidates considered).

    Mode is ``corners``, ``square`` or ``estimate`` (module docstring).  Raises
    LabelRejected when the choice cannot be made (no or unanchored estimate,
    estimate heading between two namings, estimate far from every candidate).
    """
    handedness = floor_clicks.handedness
    if corners_world_m is not None:
        return (
            identity_from_corners(corners_world_m, floor=floor, handedness=handedness),
            "corners",
            1,
        )
    if square is not None:
        if len(square) != 2 or not all(
            isinstance(v, int | np.integer) and not isinstance(v, bool) for v in square
        ):
            raise LabelRejected(f"square: expected [i, j] integers, got {square!r}", field="square")
        if not floor.contains_square(int(square[0]), int(square[1])):
            raise LabelRejected(
                f"square: {list(square)} is off the {floor.columns}x{floor.rows} floor",
                field="square",
            )
        heading = _usable_heading(estimate, need="corners_world_m")
        namings = square_namings(
            (int(square[0]), int(square[1])), floor=floor, handedness=handedness
        )
        return _nearest_heading(namings, floor_clicks, heading), "square", len(namings)

    heading = _usable_heading(estimate, need="square or corners_world_m")
    if estimate is None or estimate.x_m is None or estimate.y_m is None:
        raise LabelRejected(
            "the frame's estimate has no position; give square or corners_world_m", field="estimate"
        )
    ex, ey = float(estimate.x_m), float(estimate.y_m)
    centre = estimate.square or floor.square_of(np.array([ex, ey]))
    squares = [
        (centre[0] + di, centre[1] + dj)
        for dj in (-1, 0, 1)
        for di in (-1, 0, 1)
        if floor.contains_square(centre[0] + di, centre[1] + dj)
    ]
    if not squares:
        raise LabelRejected(
            f"the estimate's square {list(centre)} is off the floor; give square or corners_world_m",
            field="estimate",
        )
    best_direction = _nearest_heading(
        square_namings(squares[0], floor=floor, handedness=handedness), floor_clicks, heading
    )
    direction = best_direction.corners_world_m[1] - best_direction.corners_world_m[0]
    candidates = []
    for sq in squares:
        for naming in square_namings(sq, floor=floor, handedness=handedness):
            if np.allclose(naming.corners_world_m[1] - naming.corners_world_m[0], direction):
                x, y, _ = pose_from_identity(floor_clicks, naming.corners_world_m)
                candidates.append((float(np.hypot(x - ex, y - ey)), naming))
    candidates.sort(key=lambda item: item[0])
    (distance, chosen), runner_up = candidates[0], candidates[1] if len(candidates) > 1 else None
    if runner_up is not None and distance > AMBIGUITY_RATIO * runner_up[0]:
        raise LabelRejected(
            f"the estimate is {distance * 100:.1f} cm from the clicks read in square {list(chosen.square)} and "
            f"{runner_up[0] * 100:.1f} cm from square {list(runner_up[1].square)}: too far to tell which square "
            "was clicked; give square or corners_world_m",
            field="estimate",
        )
    return chosen, "estimate", len(squares) * 4


def _nearest_heading(
    namings: list[CornerIdentity], floor_clicks: FloorClicks, heading_deg: float
) -> CornerIdentity:
    differences = [
        abs(float(wrap_deg(pose_from_identity(floor_clicks, n.corners_world_m)[2] - heading_deg)))
        for n in namings
    ]
    best = int(np.argmin(differences))
    if differences[best] > HEADING_TOLERANCE_DEG:
        raise LabelRejected(
            f"the estimate's heading ({heading_deg:.1f} deg) is {differences[best]:.0f} deg from every reading of "
            "the clicks, too far to tell which corner P1 is; give corners_world_m",
            field="estimate",
        )
    return namings[best]
