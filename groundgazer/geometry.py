"""Small planar geometry helpers shared by the localizer, simulator, labeler and scoring.

Angles in degrees unless a name says ``_rad``; frames as in ``docs/conventions.md``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


def wrap_deg(angle_deg: np.ndarray | float) -> np.ndarray | float:
    """Wrap angles to (-180, 180] degrees."""
    wrapped = -((-np.asarray(angle_deg, dtype=np.float64) + 180.0) % 360.0) + 180.0
    if np.ndim(wrapped) == 0:
        return float(wrapped)
    return wrapped


def apply_homography(H: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Map ``(N,2)`` points through a 3x3 homography; returns ``(N,2)`` float64."""
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    homogeneous = np.hstack([pts, np.ones((len(pts), 1))]) @ np.asarray(H, dtype=np.float64).T
    return homogeneous[:, :2] / homogeneous[:, 2:3]


def rotation_2d(angle_deg: float) -> np.ndarray:
    """2x2 counter-clockwise rotation matrix."""
    a = np.deg2rad(angle_deg)
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s], [s, c]])


@dataclass(frozen=True)
class SE2:
    """A planar rigid transform ``T_a_b``: maps points in frame b to frame a.

    ``translation_m`` is the origin of b in a; ``angle_deg`` the rotation of b's
    x axis from a's x axis, counter-clockwise.
    """

    translation_m: tuple[float, float]
    angle_deg: float

    @classmethod
    def identity(cls) -> SE2:
        return cls((0.0, 0.0), 0.0)

    @classmethod
    def from_matrix(cls, T: np.ndarray) -> SE2:
        T = np.asarray(T, dtype=np.float64)
        return cls(
            (float(T[0, 2]), float(T[1, 2])), float(np.rad2deg(np.arctan2(T[1, 0], T[0, 0])))
        )

    def as_matrix(self) -> np.ndarray:
        T = np.eye(3)
        T[:2, :2] = rotation_2d(self.angle_deg)
        T[:2, 2] = self.translation_m
        return T

    def apply(self, points: np.ndarray) -> np.ndarray:
        """Map ``(N,2)`` points from frame b to frame a."""
        pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        return pts @ rotation_2d(self.angle_deg).T + np.asarray(self.translation_m)

    def __matmul__(self, other: SE2) -> SE2:
        return SE2.from_matrix(self.as_matrix() @ other.as_matrix())

    def inverse(self) -> SE2:
        return SE2.from_matrix(np.linalg.inv(self.as_matrix()))
