"""One-sigma uncertainty of one frame's measurement, from the measurement itself.

Two independent parts, both in lattice units (squares) at the crosshair:

- the **local homography** (corners -> lattice): the corners' reprojection
  residuals give the per-corner noise; the crosshair's leverage in the corner
  layout (an affine least-squares fit: 1/N + d' S^-1 d, d = crosshair minus the
  corners' centroid, S their scatter) says how much of it reaches the
  crosshair.  Residuals beyond cornerSubPix's own noise say the floor is not
  flat (or the lens model is off): that error is shared by neighbouring points,
  does not average down, and is added whole.  The same fit gives the noise of the local grid direction, which is
  the chessboard heading's error.
- the **laser lines**: each arm's line-centre scatter and sample count give the
  error of its offset at its centroid and of its direction; the offset error at
  the crosshair adds the direction error times the distance along the arm;
  intersecting two lines combines them through their normals.

Line centres of neighbouring profiles are not independent (speckle, JPEG
blocks and the laser's own width span several profiles) and a homography has
more freedom than the affine model: the factors below were fitted on the
simulator's drives (paper, hard, real, real-layout, 200 frames each, and the
real preset's faults one at a time) so that |error| <= 2 sigma holds for 92-98 %
of frames on each (docs/localizer.md, "Uncertainty").  What one frame cannot see (print and
calibration limits, small biases) is ``LocalizerConfig.sigma_floor_m`` /
``sigma_floor_deg``, added in quadrature.  A frame whose corners miss an unevenness its
neighbours saw keeps theirs (``SurfaceMemory``, kept by the localizer).
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from groundgazer.camera import CameraModel
from groundgazer.geometry import apply_homography
from groundgazer.localize.corners import LatticeHomography, RefinedCorners
from groundgazer.localize.crosshair import LINE_SAMPLE_CORRELATION, CrosshairFit, LineFit

LINE_CORRELATION = LINE_SAMPLE_CORRELATION  # profiles per independent line-centre sample
HOMOGRAPHY_FACTOR = 3.0  # variance of a homography fit relative to the affine model ...
ROTATION_FACTOR = 4.0  # ... and of its local direction
# Corner residuals beyond cornerSubPix's own noise mean the floor is no plane (a wavy mat, a
# fold) or the lens model is off: an error that is the same for neighbouring points, so it
# does not average down over the corners and reaches the crosshair about as large.
# The camera looks at the crosshair from behind, so a height error moves it mostly forward
# (about 0.8 of the height on the paper's mount) and hardly sideways; the heading turns with
# the local slope.  Factors measured on the real preset's wavy mat (docs/localizer.md).
CORNER_NOISE_PX = 0.25
SURFACE_FORWARD, SURFACE_SIDEWAYS, SURFACE_TURN = 2.0, 0.3, 0.6


def homography_uncertainty(
    corners: RefinedCorners,
    homography: LatticeHomography,
    camera: CameraModel,
    point_lattice: np.ndarray,
    *,
    forward_lattice_deg: float,
) -> tuple[np.ndarray, float, Surface]:
    """(2x2 covariance of ``point_lattice`` mapped through the fit, squares^2; one-sigma
    error of the local grid direction, rad; the floor's unevenness the corners saw, part of
    both), from the inlier corners' residuals.
    ``forward_lattice_deg``: the robot's forward direction in the lattice (the camera looks
    along it, so an uneven floor moves the crosshair along it)."""
    lattice = np.asarray(corners.lattice, dtype=np.float64)
    n = len(lattice)
    dof = 2 * n - 8
    if n < 5 or dof <= 0:
        return np.eye(2) * 1e-4, 1e-2, Surface(0.0, 0.0, forward_lattice_deg)
    # per-coordinate pixel noise from the RMS of the 2-D residuals, corrected for the 8 parameters
    sigma_px2 = n * homography.residual_px**2 / dof
    point = np.asarray(point_lattice, dtype=np.float64).reshape(2)
    H = homography.H_normalized_lattice
    probe = camera.distort_normalized(
        apply_homography(H, np.array([point, point + (1e-3, 0.0), point + (0.0, 1e-3)]))
    )
    J = np.column_stack([probe[1] - probe[0], probe[2] - probe[0]]) / 1e-3  # px per square
    if not np.isfinite(J).all() or abs(np.linalg.det(J)) < 1e-9:
        return np.eye(2) * 1e-4, 1e-2, Surface(0.0, 0.0, forward_lattice_deg)
    J_inv = np.linalg.inv(J)
    noise = sigma_px2 * (J_inv @ J_inv.T)  # per-corner noise in squares^2 near the crosshair
    centred = lattice - lattice.mean(axis=0)
    S = centred.T @ centred
    if abs(np.linalg.det(S)) < 1e-9:
        return np.eye(2) * 1e-4, 1e-2, Surface(0.0, 0.0, forward_lattice_deg)
    S_inv = np.linalg.inv(S)
    d = point - lattice.mean(axis=0)
    leverage = 1.0 / n + float(d @ S_inv @ d)
    cov = HOMOGRAPHY_FACTOR * leverage * noise
    # rotation of an affine fit x = A l + b: (dA10 - dA01) / 2, var(A_ij) = sigma^2 (S^-1)_jj
    scalar = 0.5 * float(np.trace(noise))
    sigma_rot = float(np.sqrt(ROTATION_FACTOR * scalar * (S_inv[0, 0] + S_inv[1, 1]) / 4.0))
    excess_px2 = max(0.0, homography.residual_px**2 - CORNER_NOISE_PX**2)
    surface = Surface(
        excess_px2 * 0.5 * float(np.trace(J_inv @ J_inv.T)),
        float(np.trace(S)) / n,
        forward_lattice_deg,
    )
    if surface.excess2 > 0:  # not a plane: shared by neighbouring points, added whole
        cov = cov + surface.covariance(surface.excess2)
        sigma_rot = float(np.hypot(sigma_rot, surface.turn_rad(surface.excess2)))
    return cov, sigma_rot, surface


@dataclass(frozen=True)
class Surface:
    """How uneven the floor looked to one frame's corners: ``excess2``, squares^2 at the
    crosshair (0: a plane); ``lever2``, the corners' mean squared distance from their centroid
    (squares^2); ``forward_lattice_deg``, the robot's forward direction in the lattice.  Its
    methods say what an unevenness of ``excess2`` adds to this frame's position and grid
    direction (``SurfaceMemory`` may lend a frame more than its own corners saw)."""

    excess2: float
    lever2: float
    forward_lattice_deg: float

    PLANE: ClassVar[Surface]  # nothing measured

    def covariance(self, excess2: float) -> np.ndarray:
        """2x2 covariance (squares^2) of the crosshair, mostly along the robot's forward
        direction."""
        a = np.deg2rad(self.forward_lattice_deg)
        forward = np.array([np.cos(a), np.sin(a)])
        sideways = np.array([-forward[1], forward[0]])
        return excess2 * (
            SURFACE_FORWARD**2 * np.outer(forward, forward)
            + SURFACE_SIDEWAYS**2 * np.outer(sideways, sideways)
        )

    def turn_rad(self, excess2: float) -> float:
        """One-sigma turn of the local grid direction (rad)."""
        return SURFACE_TURN * float(np.sqrt(excess2 / self.lever2)) if self.lever2 > 0 else 0.0


Surface.PLANE = Surface(0.0, 0.0, 0.0)


class SurfaceMemory:
    """The floor's unevenness recently seen near the crosshair, for the frames that cannot see it.

    A wavy mat is as wavy whether or not this frame's corners show it: glare, shadow or a
    marker sheet takes the corners that would (``real`` frame 165: seven corners left, a fit
    residual of 0.43 px against 0.85-0.97 px on the frames before, 1.9 mm off at a sigma of
    0.24 / 0.48 mm).  So a measured frame's surface term is at least the largest its recent
    neighbours measured within ``reach_m`` of its position (the mat's waves are 0.3-0.6 m
    long), over the last ``frames``; positions are compared within one frame of reference
    (tracking segment) only.  It raises the reported sigma, never moves the pose.
    """

    def __init__(self, *, reach_m: float, frames: int):
        self.reach_m = reach_m
        self._seen: deque[tuple[float, float, float]] = deque(maxlen=frames)  # x, y, excess2
        self._frame_of_reference: object = None

    def extra(self, frame_of_reference: object, xy_m: np.ndarray, excess2: float) -> float:
        """How much larger (squares^2) the unevenness seen near ``xy_m`` was than this frame's
        ``excess2``; the frame is then remembered."""
        if frame_of_reference != self._frame_of_reference:
            self._seen.clear()
            self._frame_of_reference = frame_of_reference
        x, y = float(xy_m[0]), float(xy_m[1])
        reach2 = self.reach_m**2
        near = [e for px, py, e in self._seen if (px - x) ** 2 + (py - y) ** 2 <= reach2]
        self._seen.append((x, y, excess2))
        return max(0.0, max(near, default=0.0) - excess2)


def crosshair_covariance(fit: CrosshairFit, *, lopsided_bias: float = 0.0) -> np.ndarray:
    """2x2 covariance (squares^2) of the intersection of the two arm lines.

    ``lopsided_bias`` (squares): how far an arm's offset may be pulled when all its profiles
    are lopsided (``ArmSamples.lopsided``: the line along a blue/white edge, on white
    that saturates under the laser, shows only its blue half); an arm counts the share of
    its weight on such profiles times this, a bias that no number of profiles averages."""
    arms = (fit.arm_x, fit.arm_y)
    shares = (
        [samples.lopsided_share for samples in fit.samples]
        if fit.samples is not None
        else [0.0, 0.0]
    )
    angle_sigmas = [_angle_sigma(a) for a in arms]
    information = np.zeros((2, 2))
    for k, arm in enumerate(arms):
        angle_sigma = angle_sigmas[k]
        if not np.isfinite(angle_sigma):  # direction fixed by the other arm (fit_line_along)
            angle_sigma = angle_sigmas[1 - k]
        if not np.isfinite(angle_sigma):
            angle_sigma = 0.01
        along = float((fit.centre_lattice - arm.point) @ arm.direction)
        offset_var = (
            arm.sigma**2 * LINE_CORRELATION / max(arm.used, 1)
            + (along * angle_sigma) ** 2
            + (shares[k] * lopsided_bias) ** 2
        )
        normal = np.array([-arm.direction[1], arm.direction[0]])
        information += np.outer(normal, normal) / max(offset_var, 1e-18)
    if abs(np.linalg.det(information)) < 1e-30:
        return np.eye(2) * 1e-4
    return np.linalg.inv(information)


def fuse(
    a: np.ndarray, cov_a: np.ndarray, b: np.ndarray, cov_b: np.ndarray, *, max_sigmas: float
) -> tuple[np.ndarray, np.ndarray]:
    """Two independent estimates of one point combined by their covariances (the best linear
    estimate and its covariance); ``a`` alone where they disagree by more than ``max_sigmas``
    (Mahalanobis distance of the difference): one of them is then wrong, and ``a`` is the
    measurement."""
    difference = np.asarray(b, dtype=np.float64) - np.asarray(a, dtype=np.float64)
    total = cov_a + cov_b
    if abs(np.linalg.det(total)) < 1e-30:
        return a, cov_a
    if float(difference @ np.linalg.solve(total, difference)) > max_sigmas**2:
        return a, cov_a
    gain = cov_a @ np.linalg.inv(total)
    return a + gain @ difference, cov_a - gain @ cov_a


def laser_heading_sigma_deg(fit: CrosshairFit) -> float:
    """One-sigma error of the laser heading, with the profiles' correlation."""
    return float(fit.heading_sigma_deg * np.sqrt(LINE_CORRELATION))


def _angle_sigma(arm: LineFit) -> float:
    return float(arm.angle_sigma_rad * np.sqrt(LINE_CORRELATION))
