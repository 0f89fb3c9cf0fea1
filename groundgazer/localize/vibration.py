"""Camera vibration from the per-frame homography: where the robot origin really is in this frame.

A plane seen by a calibrated camera gives its pose up to nothing: the
homography H from floor metres to undistorted normalized coordinates is
lambda [r1 r2 t] (r1, r2: the floor axes in camera coordinates; t: the floor
origin in camera coordinates).  So each frame's lattice homography tells the
camera's tilt against the floor and its height, and the rig's nominal
``topdown.H_robot_normalized`` tells the same for the still robot.  Vibration
is modelled as the simulator and a shaking mount do: a rotation of the camera
about the robot's x and y axes (pitch, roll) plus a height change.  With it,
the robot origin (the crosshair centre) projects to a pixel that moves with the
vibration; the virtual crosshair and the laser-missing fallback use that pixel
instead of a fixed one.  Yaw of the camera against the body and horizontal
shifts are not observable this way.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from groundgazer.rig import Rig


@dataclass(frozen=True)
class PlanePose:
    """Camera pose against a floor plane: ``R_camera_floor`` (3x3), ``t_camera`` (3,) = floor origin in camera."""

    R_camera_floor: np.ndarray
    t_camera: np.ndarray

    @classmethod
    def from_homography(cls, H_normalized_floor: np.ndarray) -> PlanePose | None:
        """Decompose H (floor metres -> normalized) = lambda [r1 r2 t]; None if degenerate."""
        H = np.asarray(H_normalized_floor, dtype=np.float64)
        scale = 0.5 * (np.linalg.norm(H[:, 0]) + np.linalg.norm(H[:, 1]))
        if not np.isfinite(scale) or scale <= 0:
            return None
        H = H / scale
        r1, r2, t = H[:, 0], H[:, 1], H[:, 2]
        r3 = np.cross(r1, r2)
        if -(r3 @ t) < 0:  # the camera must be above the floor: flip lambda's sign
            r1, r2, t = -r1, -r2, -t
            r3 = np.cross(r1, r2)
        u, _, vt = np.linalg.svd(np.column_stack([r1, r2, r3]))
        R = u @ vt
        if np.linalg.det(R) < 0:
            return None
        return cls(R, t)

    @property
    def height_m(self) -> float:
        return float(-(self.R_camera_floor[:, 2] @ self.t_camera))

    @property
    def floor_up_in_camera(self) -> np.ndarray:
        return self.R_camera_floor[:, 2]


@dataclass(frozen=True)
class VibrationModel:
    """The nominal camera pose in the robot frame (from the rig's top-down calibration)."""

    R_robot_camera: np.ndarray
    camera_in_robot_m: np.ndarray

    @classmethod
    def from_rig(cls, rig: Rig) -> VibrationModel | None:
        pose = PlanePose.from_homography(rig.require_topdown().H_normalized_robot)
        if pose is None:
            return None
        R_rc = pose.R_camera_floor.T
        return cls(R_rc, -R_rc @ pose.t_camera)

    def origin_px(
        self, rig: Rig, H_normalized_lattice: np.ndarray, square_m: float
    ) -> np.ndarray | None:
        """Raw pixel (2,) of the robot origin in this frame, given the frame's lattice homography."""
        H_floor = np.asarray(H_normalized_lattice, dtype=np.float64) @ np.diag(
            [1.0 / square_m, 1.0 / square_m, 1.0]
        )
        pose = PlanePose.from_homography(H_floor)
        if pose is None:
            return None
        # floor up seen from the camera -> the vibration rotation Rv (pitch about y, roll about x)
        m = self.R_robot_camera @ pose.floor_up_in_camera  # = Rv^T e_z in robot coordinates
        roll = np.arcsin(np.clip(m[1], -1.0, 1.0))
        pitch = np.arctan2(-m[0], m[2])
        cr, sr, cp, sp = np.cos(roll), np.sin(roll), np.cos(pitch), np.sin(pitch)
        Rx = np.array([[1.0, 0.0, 0.0], [0.0, cr, -sr], [0.0, sr, cr]])
        Ry = np.array([[cp, 0.0, sp], [0.0, 1.0, 0.0], [-sp, 0.0, cp]])
        R_rc = Rx @ Ry @ self.R_robot_camera
        position = self.camera_in_robot_m.copy()
        position[2] = pose.height_m  # height change of the camera
        origin_camera = R_rc.T @ (np.zeros(3) - position)
        px = rig.camera.project(origin_camera[None])[0]
        return px if np.isfinite(px).all() else None
