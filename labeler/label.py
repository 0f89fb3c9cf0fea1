"""The labeler's entry point: clicks + rig + floor (+ estimate) -> LabelPose, and its sensitivity to the clicks."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from groundgazer.floor import FloorMap
from groundgazer.geometry import wrap_deg
from groundgazer.poses import Pose
from groundgazer.rig import Rig
from labeler.geometry import (
    LabelPose,
    LabelTolerances,
    clicks_array,
    measure_floor_clicks,
    pose_from_identity,
    square_residual_mm,
)
from labeler.identity import resolve_identity

DEFAULT_TOLERANCES = LabelTolerances()
# Loose enough that a 0.01 px step never trips the shape checks in ``label_jacobian``.
_NO_CHECKS = LabelTolerances(side_rel=10.0, side_ratio=10.0, angle_deg=89.0, crosshair_margin=1e6)


def label_pose(
    crosshair_px: Sequence[float] | np.ndarray,
    corners_px: Sequence[Sequence[float]] | np.ndarray,
    *,
    rig: Rig,
    floor: FloorMap,
    estimate: Pose | None = None,
    square: Sequence[int] | None = None,
    corners_world_m: Sequence[Sequence[float]] | np.ndarray | None = None,
    tolerances: LabelTolerances = DEFAULT_TOLERANCES,
) -> LabelPose:
    """The label pose from the clicked crosshair centre P5 and corners P1, P2, P3 (raw pixels).

    ``crosshair_px``: [u, v]; ``corners_px``: [[u, v]] x 3 in the order P1, P2,
    P3.  The world naming of the corners comes from ``corners_world_m``, else
    ``square`` + the estimate's heading, else the estimate's square and
    heading (``labeler.identity``).  Raises ``LabelRejected`` (a
    GroundGazerError) with the reason a person can act on.
    """
    clicks = clicks_array(crosshair_px, corners_px)
    floor_clicks = measure_floor_clicks(clicks, rig=rig, floor=floor, tolerances=tolerances)
    identity, mode, count = resolve_identity(
        floor_clicks, floor=floor, estimate=estimate, square=square, corners_world_m=corners_world_m
    )
    x, y, theta = pose_from_identity(floor_clicks, identity.corners_world_m)
    return LabelPose(
        x_m=x,
        y_m=y,
        theta_deg=theta,
        square=identity.square,
        corners_world_m=identity.corners_world_m,
        crosshair_uv=floor_clicks.crosshair_uv,
        residual_mm=square_residual_mm(floor_clicks, square_size_m=floor.square_size_m),
        side_lengths_m=floor_clicks.side_lengths_m,
        corner_angle_deg=floor_clicks.corner_angle_deg,
        identity=mode,
        p2_along=identity.p2_along,
        candidates=count,
    )


def label_jacobian(
    crosshair_px: Sequence[float] | np.ndarray,
    corners_px: Sequence[Sequence[float]] | np.ndarray,
    *,
    rig: Rig,
    floor: FloorMap,
    corners_world_m: Sequence[Sequence[float]] | np.ndarray,
    step_px: float = 0.01,
) -> np.ndarray:
    """d(x_m, y_m, theta_deg) / d(clicks): (3, 8), columns P5u, P5v, P1u, P1v, P2u, P2v, P3u, P3v.

    Central differences of the label with the corner naming held fixed (a
    click error never changes which corner was meant).
    """
    clicks = clicks_array(crosshair_px, corners_px)
    jacobian = np.zeros((3, 8))
    for column in range(8):
        delta = np.zeros(8)
        delta[column] = step_px
        plus = _label_values(
            clicks + delta.reshape(4, 2), rig=rig, floor=floor, corners_world_m=corners_world_m
        )
        minus = _label_values(
            clicks - delta.reshape(4, 2), rig=rig, floor=floor, corners_world_m=corners_world_m
        )
        difference = plus - minus
        difference[2] = wrap_deg(difference[2])
        jacobian[:, column] = difference / (2 * step_px)
    return jacobian


def _label_values(clicks: np.ndarray, *, rig: Rig, floor: FloorMap, corners_world_m) -> np.ndarray:
    floor_clicks = measure_floor_clicks(clicks, rig=rig, floor=floor, tolerances=_NO_CHECKS)
    return np.array(pose_from_identity(floor_clicks, np.asarray(corners_world_m, dtype=np.float64)))


def propagate_uncertainty(
    jacobian: np.ndarray, point_covariances_px2: Sequence[np.ndarray] | np.ndarray
) -> tuple[float, float, float]:
    """Standard deviation (x mm, y mm, theta deg) of a label whose four points P5, P1, P2, P3 have
    independent errors with the given (2, 2) covariances in px^2 (first-order: J C J^T)."""
    J = np.asarray(jacobian, dtype=np.float64)
    C = np.asarray(point_covariances_px2, dtype=np.float64)
    if J.shape != (3, 8):
        raise ValueError(f"jacobian: expected shape (3, 8), got {J.shape}")
    if C.shape != (4, 2, 2):
        raise ValueError(f"point_covariances_px2: expected shape (4, 2, 2), got {C.shape}")
    block = np.zeros((8, 8))
    for k in range(4):
        block[2 * k : 2 * k + 2, 2 * k : 2 * k + 2] = C[k]
    sigma = np.sqrt(np.maximum(np.diag(J @ block @ J.T), 0.0))
    return float(sigma[0] * 1000.0), float(sigma[1] * 1000.0), float(sigma[2])


def click_uncertainty(jacobian: np.ndarray, *, sigma_px: float = 1.0) -> tuple[float, float, float]:
    """Standard deviation (x mm, y mm, theta deg) of a label whose 8 click coordinates each have
    independent Gaussian noise of ``sigma_px`` pixels (first-order propagation)."""
    J = np.asarray(jacobian, dtype=np.float64)
    if J.shape != (3, 8):
        raise ValueError(f"jacobian: expected shape (3, 8), got {J.shape}")
    sigma = np.sqrt(np.sum(J**2, axis=1)) * sigma_px
    return float(sigma[0] * 1000.0), float(sigma[1] * 1000.0), float(sigma[2])
