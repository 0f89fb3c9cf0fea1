"""Camera models: OpenCV fisheye (4 coefficients) and OpenCV pinhole (0/4/5/8 coefficients).

Camera frame C: x right, y down, z along the optical axis (OpenCV).  Pixels
follow OpenCV: the centre of the top-left pixel is (0, 0).

Projection is written in numpy so that forward and inverse are exact inverses
and so that fisheye rays beyond 90 degrees from the axis are handled (OpenCV's
``fisheye.projectPoints`` uses atan(r) of X/Z and so breaks for Z <= 0).  For
points in front of the camera both agree with OpenCV to 1e-9 px (tested).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from groundgazer.cvcompat import as_cv_points, points2
from groundgazer.errors import RigError

CAMERA_MODELS = ("fisheye", "pinhole")


@dataclass(frozen=True)
class CameraModel:
    """Intrinsics of one camera.  ``K`` is 3x3, ``D`` the distortion coefficients."""

    model: str
    width: int
    height: int
    K: np.ndarray
    D: np.ndarray

    def __post_init__(self) -> None:
        K = np.asarray(self.K, dtype=np.float64)
        D = np.asarray(self.D, dtype=np.float64).reshape(-1)
        if self.model not in CAMERA_MODELS:
            raise RigError(f"camera.model: expected fisheye or pinhole, got {self.model!r}")
        if K.shape != (3, 3):
            raise RigError(f"camera.K: expected a 3x3 matrix, got shape {K.shape}")
        if self.model == "fisheye" and D.size != 4:
            raise RigError(f"camera.D: a fisheye camera needs 4 coefficients, got {D.size}")
        if self.model == "pinhole" and D.size not in (0, 4, 5, 8):
            raise RigError(
                f"camera.D: a pinhole camera needs 0, 4, 5 or 8 coefficients, got {D.size}"
            )
        if self.width <= 0 or self.height <= 0:
            raise RigError(
                f"camera.width/height: expected positive integers, got {self.width}x{self.height}"
            )
        object.__setattr__(self, "K", K)
        object.__setattr__(self, "D", D)

    @property
    def size(self) -> tuple[int, int]:
        """(width, height) in pixels, the order OpenCV takes sizes in."""
        return (self.width, self.height)

    # ----------------------------------------------------------------- forward
    def project(self, points_camera: np.ndarray) -> np.ndarray:
        """Project ``(N,3)`` points in C to ``(N,2)`` pixels.

        Points behind a pinhole camera (z <= 0) or more than 180 deg from a
        fisheye axis come back as NaN.
        """
        P = np.asarray(points_camera, dtype=np.float64).reshape(-1, 3)
        X, Y, Z = P[:, 0], P[:, 1], P[:, 2]
        if self.model == "fisheye":
            r_xy = np.hypot(X, Y)
            theta = np.arctan2(r_xy, Z)
            k1, k2, k3, k4 = self.D
            t2 = theta * theta
            theta_d = theta * (1 + t2 * (k1 + t2 * (k2 + t2 * (k3 + t2 * k4))))
            with np.errstate(invalid="ignore", divide="ignore"):
                scale = np.where(
                    r_xy > 1e-12,
                    theta_d / np.maximum(r_xy, 1e-300),
                    1.0 / np.where(Z > 0, Z, np.nan),
                )
            xd, yd = X * scale, Y * scale
        else:
            with np.errstate(invalid="ignore", divide="ignore"):
                z = np.where(Z > 1e-12, Z, np.nan)
            xd, yd = self._distort_pinhole(X / z, Y / z)
        return self._to_pixels(xd, yd)

    def distort_normalized(self, normalized: np.ndarray) -> np.ndarray:
        """Undistorted normalized coordinates (x/z, y/z), ``(N,2)`` -> ``(N,2)`` pixels."""
        n = points2(normalized)
        return self.project(np.hstack([n, np.ones((len(n), 1))]))

    def _distort_pinhole(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        coeffs = np.zeros(8)
        coeffs[: self.D.size] = self.D
        k1, k2, p1, p2, k3, k4, k5, k6 = coeffs
        r2 = x * x + y * y
        radial = (1 + r2 * (k1 + r2 * (k2 + r2 * k3))) / (1 + r2 * (k4 + r2 * (k5 + r2 * k6)))
        xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
        yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
        return xd, yd

    def _to_pixels(self, xd: np.ndarray, yd: np.ndarray) -> np.ndarray:
        K = self.K
        u = K[0, 0] * xd + K[0, 1] * yd + K[0, 2]
        v = K[1, 1] * yd + K[1, 2]
        return np.stack([u, v], axis=-1)

    # ----------------------------------------------------------------- inverse
    def pixel_rays(self, pixels: np.ndarray) -> np.ndarray:
        """Unit viewing rays in C, ``(N,3)``, for ``(N,2)`` pixels (fisheye: valid beyond 90 deg)."""
        px = points2(pixels)
        K = self.K
        yd = (px[:, 1] - K[1, 2]) / K[1, 1]
        xd = (px[:, 0] - K[0, 2] - K[0, 1] * yd) / K[0, 0]
        if self.model == "fisheye":
            theta_d = np.hypot(xd, yd)
            theta = _solve_fisheye_theta(theta_d, self.D)
            with np.errstate(invalid="ignore", divide="ignore"):
                scale = np.where(theta_d > 1e-12, np.sin(theta) / np.maximum(theta_d, 1e-300), 1.0)
            rays = np.stack([xd * scale, yd * scale, np.cos(theta)], axis=-1)
        else:
            normalized = self.undistort_normalized(px)
            rays = np.hstack([normalized, np.ones((len(px), 1))])
        return rays / np.linalg.norm(rays, axis=1, keepdims=True)

    def undistort_normalized(self, pixels: np.ndarray) -> np.ndarray:
        """``(N,2)`` pixels -> ``(N,2)`` undistorted normalized coordinates (x/z, y/z).

        Only meaningful for rays in front of the camera (less than 90 deg off axis).
        """
        px = points2(pixels)
        if len(px) == 0:
            return px
        if self.model == "fisheye":
            rays = self.pixel_rays(px)
            with np.errstate(invalid="ignore", divide="ignore"):
                z = np.where(rays[:, 2] > 1e-9, rays[:, 2], np.nan)
            return rays[:, :2] / z[:, None]
        if self.D.size == 0 or not np.any(self.D):
            K = self.K
            yn = (px[:, 1] - K[1, 2]) / K[1, 1]
            xn = (px[:, 0] - K[0, 2] - K[0, 1] * yn) / K[0, 0]
            return np.stack([xn, yn], axis=-1)
        criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-12)
        return points2(
            cv2.undistortPoints(as_cv_points(px), self.K, self.D, None, None, None, criteria)
        )

    def scaled(self, factor: float) -> CameraModel:
        """The same lens at ``factor`` times the resolution (for reduced-size processing)."""
        K = self.K.copy()
        K[0, :] *= factor
        K[1, :] *= factor
        # OpenCV pixel centres: (0,0) is the centre of the top-left pixel, so the
        # principal point moves by (factor - 1) / 2.
        K[0, 2] += (factor - 1) / 2
        K[1, 2] += (factor - 1) / 2
        return CameraModel(
            self.model, round(self.width * factor), round(self.height * factor), K, self.D.copy()
        )

    def to_dict(self) -> dict:
        return {
            "model": self.model,
            "width": int(self.width),
            "height": int(self.height),
            "K": [[float(v) for v in row] for row in self.K],
            "D": [float(v) for v in self.D],
        }


def _solve_fisheye_theta(theta_d: np.ndarray, D: np.ndarray) -> np.ndarray:
    """Invert theta_d = theta (1 + k1 theta^2 + k2 theta^4 + k3 theta^6 + k4 theta^8) by Newton steps."""
    k1, k2, k3, k4 = D
    theta = theta_d.copy()
    for _ in range(20):
        t2 = theta * theta
        f = theta * (1 + t2 * (k1 + t2 * (k2 + t2 * (k3 + t2 * k4)))) - theta_d
        df = 1 + t2 * (3 * k1 + t2 * (5 * k2 + t2 * (7 * k3 + t2 * 9 * k4)))
        step = f / np.where(np.abs(df) > 1e-12, df, 1e-12)
        theta = theta - step
        if np.nanmax(np.abs(step), initial=0.0) < 1e-14:
            break
    return theta
