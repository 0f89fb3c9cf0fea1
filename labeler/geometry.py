"""Clicked points -> label pose: the paper's hand-labelling procedure (section "Experiments").

A person clicks, in RAW-frame pixels (float, OpenCV convention: the centre of
the top-left pixel is (0, 0)), whatever view the browser showed:

- P5, the crosshair centre,
- P1, a corner of the crosshair's square,
- P2, the next corner along one edge (the x-direction line),
- P3, the next corner along the other edge.

The clicks go through the camera model (undistortion) and the rig's top-down
homography ``H_robot_normalized`` onto the floor, in the robot frame R
(origin = the crosshair centre by calibration, x forward, y left; metres).
On the floor the square is a true square, so its shape can be checked, and
the crosshair's place in the square's own coordinates (u, v) is an affine
solve: ``Q5 = Q1 + u (Q2 - Q1) + v (Q3 - Q1)``.  Which world corners P1, P2,
P3 are is a discrete choice (``labeler.identity``); with it the label is

    position  = C1 + u (C2 - C1) + v (C3 - C1)                  (W, metres)
    heading   = angle_W(C2 - C1) - angle_R(Q2 - Q1)             (degrees)

i.e. the direction of the edge P1->P2 on the floor against the robot's
calibrated forward axis.  The label's position comes from the clicks alone;
the estimate (if used) only picks the discrete identity.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from groundgazer.errors import GroundGazerError
from groundgazer.floor import FloorMap
from groundgazer.geometry import wrap_deg
from groundgazer.poses import Pose, PoseStatus
from groundgazer.rig import Rig

log = logging.getLogger(__name__)

POINT_NAMES = ("P5", "P1", "P2", "P3")  # order of the rows of ``clicks_px`` below


class LabelRejected(GroundGazerError):
    """Clicks that cannot make a label; the message is the reason for the person.

    ``field`` names the input at fault (``crosshair_px``, ``corners_px``,
    ``square``, ``corners_world_m``, ``estimate``), for forms and HTTP 422 bodies.
    """

    def __init__(self, message: str, *, field: str = "corners_px") -> None:
        super().__init__(message)
        self.field = field


@dataclass(frozen=True)
class LabelTolerances:
    """How far clicked corners may be from a true square on the floor.

    The top-down calibration and the clicks are not perfect; these defaults
    accept 1-2 px click errors and a few percent of calibration error while
    catching a wrong corner (a skipped corner is 41% too long, a neighbour's
    corner 100%).
    """

    side_rel: float = 0.15  # each clicked side within +-15% of floor.square_size_m
    side_ratio: float = 0.12  # |P1P2| / |P1P3| within 1 +- 0.12
    angle_deg: float = 8.0  # angle P2-P1-P3 within 90 +- 8 deg
    crosshair_margin: float = 0.5  # crosshair within [-margin, 1 + margin] in square units


@dataclass(frozen=True)
class FloorClicks:
    """The clicks mapped onto the floor in the robot frame R (metres), with the square's shape.

    ``points_robot_m``: (4, 2) rows P5, P1, P2, P3.  ``crosshair_uv``: the
    crosshair in the clicked square's coordinates (P1 = (0, 0), P2 = (1, 0),
    P3 = (0, 1)).  ``handedness``: +1 when P1->P2->P3 turns counter-clockwise
    seen from above, -1 clockwise.
    """

    points_robot_m: np.ndarray
    crosshair_uv: tuple[float, float]
    side_lengths_m: tuple[float, float]
    corner_angle_deg: float
    handedness: int

    def __post_init__(self) -> None:
        points = np.asarray(self.points_robot_m, dtype=np.float64)
        if points.shape != (4, 2):
            raise ValueError(
                f"FloorClicks.points_robot_m: expected shape (4, 2), got {points.shape}"
            )
        object.__setattr__(self, "points_robot_m", points)

    @property
    def edge_x_robot_m(self) -> np.ndarray:
        """Q2 - Q1, the clicked edge P1->P2 on the floor in R, shape (2,)."""
        return self.points_robot_m[2] - self.points_robot_m[1]


@dataclass(frozen=True)
class LabelPose:
    """A label computed from clicks: the crosshair centre in W and the robot heading.

    ``x_m``, ``y_m``: metres in W; ``theta_deg``: heading, CCW from +x,
    wrapped to (-180, 180].  ``square``: (i, j) of the clicked square;
    ``corners_world_m``: world corners of P1, P2, P3, (3, 2) metres.
    ``residual_mm``: RMS distance of the clicked corners on the floor from the
    best-fitting true square (rigid fit at the floor's square size) — the
    clicks' own consistency.  ``identity``: how the corners were named
    (``estimate``, ``square`` or ``corners``).  ``p2_along``: which world line
    P1->P2 follows (``x`` as the prompt asks, or ``y``).
    """

    x_m: float
    y_m: float
    theta_deg: float
    square: tuple[int, int]
    corners_world_m: np.ndarray
    crosshair_uv: tuple[float, float]
    residual_mm: float
    side_lengths_m: tuple[float, float]
    corner_angle_deg: float
    identity: str
    p2_along: str = "x"
    candidates: int = field(default=1, compare=False)

    def __post_init__(self) -> None:
        corners = np.asarray(self.corners_world_m, dtype=np.float64)
        if corners.shape != (3, 2):
            raise ValueError(
                f"LabelPose.corners_world_m: expected shape (3, 2), got {corners.shape}"
            )
        object.__setattr__(self, "corners_world_m", corners)
        if self.identity not in ("estimate", "square", "corners"):
            raise ValueError(
                f"LabelPose.identity: expected estimate, square or corners, got {self.identity!r}"
            )

    @property
    def position_m(self) -> np.ndarray:
        return np.array([self.x_m, self.y_m])

    def to_pose(self, frame: int, t: float, *, floor: FloorMap) -> Pose:
        """The label as a ground-truth Pose (square = the square that contains the position)."""
        return Pose(
            frame,
            t,
            self.x_m,
            self.y_m,
            self.theta_deg,
            PoseStatus.MEASURED,
            True,
            floor.square_of(self.position_m),
        )

    def to_json(self) -> dict:
        return {
            "x_m": self.x_m,
            "y_m": self.y_m,
            "theta_deg": self.theta_deg,
            "square": [int(self.square[0]), int(self.square[1])],
            "corners_world_m": [[float(v) for v in row] for row in self.corners_world_m],
            "crosshair_uv": [float(v) for v in self.crosshair_uv],
            "residual_mm": self.residual_mm,
            "side_lengths_m": [float(v) for v in self.side_lengths_m],
            "corner_angle_deg": self.corner_angle_deg,
            "identity": self.identity,
            "p2_along": self.p2_along,
        }


# --------------------------------------------------------------------------- inputs
def clicks_array(
    crosshair_px: Sequence[float] | np.ndarray, corners_px: Sequence[Sequence[float]] | np.ndarray
) -> np.ndarray:
    """Stack the clicks as (4, 2) float64 rows P5, P1, P2, P3; raises LabelRejected on bad shapes."""
    try:
        crosshair = np.asarray(crosshair_px, dtype=np.float64)
    except (TypeError, ValueError):
        raise LabelRejected(
            f"crosshair_px: expected [u, v] numbers, got {crosshair_px!r}", field="crosshair_px"
        ) from None
    try:
        corners = np.asarray(corners_px, dtype=np.float64)
    except (TypeError, ValueError):
        raise LabelRejected(
            f"corners_px: expected three [u, v] pairs, got {corners_px!r}", field="corners_px"
        ) from None
    if crosshair.shape != (2,):
        raise LabelRejected(
            f"crosshair_px: expected [u, v], got shape {crosshair.shape}", field="crosshair_px"
        )
    if corners.shape != (3, 2):
        raise LabelRejected(
            f"corners_px: expected three [u, v] pairs (P1, P2, P3), got shape {corners.shape}",
            field="corners_px",
        )
    return np.vstack([crosshair[None, :], corners])


def check_in_image(clicks_px: np.ndarray, *, width: int, height: int) -> None:
    """Raise LabelRejected if a click is not a finite pixel inside the raw frame."""
    for name, (u, v) in zip(POINT_NAMES, clicks_px, strict=True):
        where = "crosshair_px" if name == "P5" else "corners_px"
        if not (np.isfinite(u) and np.isfinite(v)):
            raise LabelRejected(f"{name} is not a finite pixel position: ({u}, {v})", field=where)
        if not (-0.5 <= u <= width - 0.5 and -0.5 <= v <= height - 0.5):
            raise LabelRejected(
                f"{name} ({u:.1f}, {v:.1f}) is outside the {width}x{height} image", field=where
            )


# --------------------------------------------------------------------------- floor
def floor_points(clicks_px: np.ndarray, *, rig: Rig) -> np.ndarray:
    """(N, 2) raw pixels -> (N, 2) floor points in R (metres) through the rig's calibration.

    Raises LabelRejected for a click whose ray misses the floor (beyond 90 deg
    off a fisheye axis, or above the horizon of the top-down homography).
    """
    topdown = rig.require_topdown()
    normalized = rig.camera.undistort_normalized(clicks_px)
    H = topdown.H_robot_normalized
    homogeneous = np.hstack([normalized, np.ones((len(normalized), 1))]) @ H.T
    # Every floor point the camera sees has the same sign of w (its depth in
    # the camera up to the homography's scale); the expected crosshair pixel
    # (or the principal point) is on the floor by construction.
    reference_px = rig.crosshair.expected_px or (rig.camera.K[0, 2], rig.camera.K[1, 2])
    reference_w = (
        H @ np.append(rig.camera.undistort_normalized(np.asarray([reference_px]))[0], 1.0)
    )[2]
    for index, w in enumerate(homogeneous[:, 2]):
        if not np.isfinite(w) or np.sign(w) != np.sign(reference_w) or abs(w) < 1e-12:
            name = POINT_NAMES[index] if len(clicks_px) == 4 else f"point {index}"
            raise LabelRejected(
                f"{name} does not look at the floor (beyond the horizon of the top-down calibration)"
            )
    return homogeneous[:, :2] / homogeneous[:, 2:3]


def measure_floor_clicks(
    clicks_px: np.ndarray, *, rig: Rig, floor: FloorMap, tolerances: LabelTolerances | None = None
) -> FloorClicks:
    """Map the (4, 2) clicks P5, P1, P2, P3 onto the floor and check that P1, P2, P3 form the square.

    Raises LabelRejected with the reason (too short/long a side, not a right
    angle, sides of different lengths, crosshair far outside the square).
    """
    tolerances = tolerances or LabelTolerances()
    check_in_image(clicks_px, width=rig.camera.width, height=rig.camera.height)
    points = floor_points(clicks_px, rig=rig)
    crosshair, p1, p2, p3 = points
    e12, e13 = p2 - p1, p3 - p1
    side = floor.square_size_m
    lengths = (float(np.hypot(*e12)), float(np.hypot(*e13)))
    for name, length in zip(("P1-P2", "P1-P3"), lengths, strict=True):
        if abs(length / side - 1.0) > tolerances.side_rel:
            raise LabelRejected(
                f"{name} is {length * 100:.2f} cm on the floor, but a square side is {side * 100:.2f} cm "
                f"(+-{tolerances.side_rel:.0%}): click neighbouring corners of the crosshair's own square"
            )
    ratio = lengths[0] / lengths[1]
    if abs(ratio - 1.0) > tolerances.side_ratio:
        raise LabelRejected(
            f"the sides P1-P2 and P1-P3 differ ({lengths[0] * 100:.2f} vs {lengths[1] * 100:.2f} cm): "
            "the three corners do not form a square"
        )
    cross = float(e12[0] * e13[1] - e12[1] * e13[0])
    angle = float(np.degrees(np.arctan2(abs(cross), float(e12 @ e13))))
    if abs(angle - 90.0) > tolerances.angle_deg:
        raise LabelRejected(
            f"the corner angle at P1 is {angle:.1f} deg, expected 90 (+-{tolerances.angle_deg:g}): "
            "P2 and P3 must be the two corners next to P1"
        )
    u, v = np.linalg.solve(np.column_stack([e12, e13]), crosshair - p1)
    margin = tolerances.crosshair_margin
    if not (-margin <= u <= 1 + margin and -margin <= v <= 1 + margin):
        raise LabelRejected(
            f"the crosshair is at ({u:.2f}, {v:.2f}) in the clicked square's coordinates, far outside it: "
            "click the corners of the square that holds the crosshair",
            field="crosshair_px",
        )
    return FloorClicks(
        points_robot_m=points,
        crosshair_uv=(float(u), float(v)),
        side_lengths_m=lengths,
        corner_angle_deg=angle,
        handedness=1 if cross > 0 else -1,
    )


def square_residual_mm(floor_clicks: FloorClicks, *, square_size_m: float) -> float:
    """RMS distance (mm) of the clicked corners from the best rigid fit of a true square's corners.

    The ideal corners are (0, 0), (s, 0), (0, +-s) (sign = the clicks'
    handedness); the fit is the 2D Procrustes rotation + translation.
    """
    s = square_size_m
    ideal = np.array([[0.0, 0.0], [s, 0.0], [0.0, s * floor_clicks.handedness]])
    clicked = floor_clicks.points_robot_m[1:]
    a, b = ideal - ideal.mean(axis=0), clicked - clicked.mean(axis=0)
    angle = np.arctan2(np.sum(a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]), np.sum(a * b))
    c, si = np.cos(angle), np.sin(angle)
    fitted = a @ np.array([[c, -si], [si, c]]).T
    return float(np.sqrt(np.mean(np.sum((fitted - b) ** 2, axis=1))) * 1000.0)


def pose_from_identity(
    floor_clicks: FloorClicks, corners_world_m: np.ndarray
) -> tuple[float, float, float]:
    """(x_m, y_m, theta_deg) of the crosshair given the world corners (3, 2) of P1, P2, P3."""
    c1, c2, c3 = np.asarray(corners_world_m, dtype=np.float64)
    u, v = floor_clicks.crosshair_uv
    position = c1 + u * (c2 - c1) + v * (c3 - c1)
    edge_world = c2 - c1
    edge_robot = floor_clicks.edge_x_robot_m
    theta = wrap_deg(
        np.degrees(
            np.arctan2(edge_world[1], edge_world[0]) - np.arctan2(edge_robot[1], edge_robot[0])
        )
    )
    return float(position[0]), float(position[1]), float(theta)
