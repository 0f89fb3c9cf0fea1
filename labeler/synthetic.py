"""Clicks a perfect (or a noisy, seeded) annotator would make on a simulated frame.

For tests, benchmarks and demo data: the simulator knows the true camera pose
of every frame (``Simulator.render_truth(k)``: ``pose``, ``crosshair_px``,
``T_world_camera``, ``camera``), so the true pixel positions of the
crosshair centre and of its square's corners follow by projection.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from groundgazer.camera import CameraModel
from groundgazer.floor import FloorMap
from groundgazer.geometry import rotation_2d
from groundgazer.poses import Pose
from groundgazer.rig import Rig


class FrameTruthLike(Protocol):
    """What this module needs of ``groundgazer.sim``'s FrameTruth."""

    pose: Pose
    crosshair_px: np.ndarray  # (2,) raw pixels
    T_world_camera: np.ndarray  # (4, 4)
    camera: CameraModel


@dataclass(frozen=True)
class Clicks:
    """Raw-pixel clicks: ``crosshair_px`` (2,), ``corners_px`` (3, 2) rows P1, P2, P3, and the corners' world names (3, 2)."""

    crosshair_px: np.ndarray
    corners_px: np.ndarray
    corners_world_m: np.ndarray

    def __post_init__(self) -> None:
        for name, shape in (
            ("crosshair_px", (2,)),
            ("corners_px", (3, 2)),
            ("corners_world_m", (3, 2)),
        ):
            value = np.asarray(getattr(self, name), dtype=np.float64)
            if value.shape != shape:
                raise ValueError(f"Clicks.{name}: expected shape {shape}, got {value.shape}")
            object.__setattr__(self, name, value)

    def to_request(self) -> dict:
        """The body of ``POST /api/runs/{id}/frames/{frame}/labels`` (without annotator)."""
        return {"crosshair_px": self.crosshair_px.tolist(), "corners_px": self.corners_px.tolist()}


def project_world(
    points_world_m: np.ndarray, *, T_world_camera: np.ndarray, camera: CameraModel
) -> np.ndarray:
    """(N, 2) floor points (z = 0) in W -> (N, 2) raw pixels through the true camera pose."""
    points = np.asarray(points_world_m, dtype=np.float64).reshape(-1, 2)
    homogeneous = np.hstack([points, np.zeros((len(points), 1)), np.ones((len(points), 1))])
    in_camera = (np.linalg.inv(np.asarray(T_world_camera, dtype=np.float64)) @ homogeneous.T).T[
        :, :3
    ]
    return camera.project(in_camera)


def true_clicks(
    truth: FrameTruthLike, *, floor: FloorMap, p1_corner: int = 0, p2_along: str = "x"
) -> Clicks:
    """The exact clicks for a simulated frame.

    P1 is corner ``p1_corner`` (0..3, counter-clockwise from (i*s, j*s)) of the
    square that holds the true crosshair; P2 its neighbour along the world
    ``p2_along`` line (``x`` as the labeler asks, ``y`` for a person who
    followed the other line), P3 the other neighbour.
    """
    if p2_along not in ("x", "y"):
        raise ValueError(f"p2_along: expected 'x' or 'y', got {p2_along!r}")
    square = floor.square_of(np.array([truth.pose.x_m, truth.pose.y_m]))
    ccw = floor.square_corners_m(*square)
    c1 = ccw[p1_corner % 4]
    neighbours = (ccw[(p1_corner + 1) % 4], ccw[(p1_corner - 1) % 4])
    along_x = [n for n in neighbours if abs(n[1] - c1[1]) < 1e-12]
    along_y = [n for n in neighbours if abs(n[0] - c1[0]) < 1e-12]
    p2, p3 = (along_x[0], along_y[0]) if p2_along == "x" else (along_y[0], along_x[0])
    corners_world = np.vstack([c1, p2, p3])
    corners_px = project_world(
        corners_world, T_world_camera=truth.T_world_camera, camera=truth.camera
    )
    return Clicks(
        np.asarray(truth.crosshair_px, dtype=np.float64).reshape(2), corners_px, corners_world
    )


def noisy_clicks(clicks: Clicks, *, sigma_px: float, seed: int) -> Clicks:
    """The same clicks with independent Gaussian noise of ``sigma_px`` per coordinate (seeded)."""
    rng = np.random.default_rng(seed)
    return Clicks(
        clicks.crosshair_px + rng.normal(0.0, sigma_px, 2),
        clicks.corners_px + rng.normal(0.0, sigma_px, (3, 2)),
        clicks.corners_world_m,
    )


@dataclass(frozen=True)
class MountTruth:
    """A FrameTruthLike for a rig whose mount is the truth (no vibration): what the simulator's
    ``clean`` preset gives, without rendering.  ``crosshair_px``: the robot origin's pixel."""

    pose: Pose
    crosshair_px: np.ndarray
    T_world_camera: np.ndarray
    camera: CameraModel


def mount_truth(pose: Pose, *, rig: Rig) -> MountTruth:
    """The true camera pose and crosshair pixel of ``pose`` for a rig with a ``mount`` section."""
    if rig.mount is None:
        raise ValueError("mount_truth: the rig has no mount section")
    if pose.x_m is None or pose.y_m is None or pose.theta_deg is None:
        raise ValueError(f"mount_truth: frame {pose.frame} has no pose")
    T_world_robot = np.eye(4)
    T_world_robot[:2, :2] = rotation_2d(pose.theta_deg)
    T_world_robot[:2, 3] = (pose.x_m, pose.y_m)
    crosshair_px = rig.camera.project(
        (np.linalg.inv(rig.mount.T_robot_camera()) @ [0.0, 0.0, 0.0, 1.0])[None, :3]
    )[0]
    return MountTruth(pose, crosshair_px, T_world_robot @ rig.mount.T_robot_camera(), rig.camera)
