"""Coarse chessboard lattice in the robot frame, from one small window, without a prior.

Replaces the paper's Canny + Hough + contour chain (section "Chessboard square
detection"): in a low-resolution window around the crosshair (robot frame,
nominal calibration),

- the grid angle (mod 90 deg) is the argument of the gradient-energy weighted
  mean of exp(4 i phi) (phi = gradient direction; the four edge directions of a
  chessboard coincide after multiplying angles by four), and
- the grid phase along each grid axis is the argument of the weighted mean of
  exp(2 pi i u / s) over the pixels whose gradient points along that axis
  (edges sit at u = phase + k s).

That predicts every corner in the window to a few millimetres, which is all
the sub-pixel stage needs.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from groundgazer.localize.regions import FloorWindow


@dataclass(frozen=True)
class LatticeEstimate:
    """The grid seen in robot coordinates (nominal calibration).

    Local lattice frame L: origin at the corner ``origin_m``, axis p along
    ``axis_p`` (the grid direction within 45 deg of robot +x), axis q = axis p
    turned +90 deg; unit = one square.  ``angle_deg`` = angle of axis p from
    robot +x, in (-45, 45].  ``coherence`` in [0, 1]: how grid-like the
    gradients are (1 = perfect chessboard).
    """

    angle_deg: float
    origin_m: np.ndarray  # (2,) robot metres of lattice corner (0, 0)
    square_m: float
    coherence: float
    phase_strength: tuple[float, float]

    @property
    def axis_p(self) -> np.ndarray:
        a = np.deg2rad(self.angle_deg)
        return np.array([np.cos(a), np.sin(a)])

    @property
    def axis_q(self) -> np.ndarray:
        a = np.deg2rad(self.angle_deg)
        return np.array([-np.sin(a), np.cos(a)])

    def robot_from_lattice(self, lattice: np.ndarray) -> np.ndarray:
        """``(N,2)`` lattice coordinates (squares) -> ``(N,2)`` robot metres (nominal)."""
        pq = np.asarray(lattice, dtype=np.float64).reshape(-1, 2) * self.square_m
        return self.origin_m + pq[:, :1] * self.axis_p + pq[:, 1:2] * self.axis_q

    def lattice_from_robot(self, points_m: np.ndarray) -> np.ndarray:
        d = np.asarray(points_m, dtype=np.float64).reshape(-1, 2) - self.origin_m
        return np.column_stack([d @ self.axis_p, d @ self.axis_q]) / self.square_m

    def corners_within(self, radius_m: float) -> np.ndarray:
        """Integer lattice indices ``(N,2)`` of the corners within ``radius_m`` (box) of the robot origin."""
        centre = self.lattice_from_robot(np.zeros((1, 2)))[0]
        r = radius_m / self.square_m
        ps = np.arange(np.ceil(centre[0] - r * 1.5), np.floor(centre[0] + r * 1.5) + 1)
        qs = np.arange(np.ceil(centre[1] - r * 1.5), np.floor(centre[1] + r * 1.5) + 1)
        P, Q = np.meshgrid(ps, qs)
        idx = np.column_stack([P.ravel(), Q.ravel()])
        robot = self.robot_from_lattice(idx)
        inside = np.all(np.abs(robot) <= radius_m, axis=1)
        return idx[inside].astype(np.int64)


def estimate_lattice(
    channel: np.ndarray,
    window: FloorWindow,
    *,
    square_m: float,
    mask: np.ndarray | None = None,
    min_coherence: float = 0.15,
) -> LatticeEstimate | None:
    """Grid angle and phase from a window sampled with ``window`` (columns along robot +x, rows along +y).

    ``channel``: (rows, cols) uint8/float window image; ``mask``: float32
    (rows, cols) gradient weights (see ``lattice_mask``; None = all valid
    pixels).  Returns None when the window shows no grid (coherence below
    ``min_coherence``).
    """
    if window.step_col_m[1] != 0 or window.step_row_m[0] != 0:
        raise ValueError(
            "estimate_lattice needs an axis-aligned window (columns along robot +x, rows along +y)"
        )
    # Blur before the gradients: the window samples the raw image at points far
    # apart, so edges come out jagged, and the angle of jagged edges is biased
    # towards the window axes (0.6 deg mean at 6 mm/px; 0.2 deg at 4 mm/px with this blur).
    img = cv2.GaussianBlur(channel.astype(np.float32), (0, 0), 1.0)
    # Scharr: far more isotropic than Sobel 3x3, which biases angles by ~1 deg (x4 here)
    gx = cv2.Scharr(img, cv2.CV_32F, 1, 0)
    gy = cv2.Scharr(img, cv2.CV_32F, 0, 1)
    if mask is None and not window.valid.all():
        mask = lattice_mask(window)
    if mask is not None:
        gx *= mask
        gy *= mask
    g2 = gx * gx + gy * gy
    total = float(g2.sum())
    if total <= 0:
        return None
    # |g|^2 e^{4 i phi} = (gx + i gy)^4 / |g|^2
    c2 = gx * gx - gy * gy  # |g|^2 cos 2phi
    s2 = 2 * gx * gy  # |g|^2 sin 2phi
    inv = 1.0 / np.maximum(g2, 1e-6)
    c4 = float(((c2 * c2 - s2 * s2) * inv).sum())
    s4 = float((2 * c2 * s2 * inv).sum())
    coherence = float(np.hypot(c4, s4) / total)
    if coherence < min_coherence:
        return None
    angle = 0.25 * np.arctan2(s4, c4)  # (-45, 45] deg, in radians
    ca, sa = float(np.cos(angle)), float(np.sin(angle))
    gu = gx * ca + gy * sa
    gv = gy * ca - gx * sa
    gu2, gv2 = gu * gu, gv * gv
    wu = np.maximum(gu2 - 3 * gv2, 0.0)  # gradient within 30 deg of axis u: an edge of constant u
    wv = np.maximum(gv2 - 3 * gu2, 0.0)
    su, sv = float(wu.sum()), float(wv.sum())
    if su <= 0 or sv <= 0:
        return None
    # exp(i k u) with u = x ca + y sa separates into column and row factors.
    k = 2 * np.pi / square_m
    rows, cols = window.shape
    x = window.origin_m[0] + np.arange(cols) * window.step_col_m[0]
    y = window.origin_m[1] + np.arange(rows) * window.step_row_m[1]
    zu = _phasor_sum(wu, np.exp(1j * k * sa * y), np.exp(1j * k * ca * x))
    zv = _phasor_sum(wv, np.exp(1j * k * ca * y), np.exp(-1j * k * sa * x))
    phase_u = np.angle(zu) / k  # edges at u = phase_u + n s
    phase_v = np.angle(zv) / k
    # Lattice corner (0, 0): the corner at or below the robot origin along both
    # axes, so that the crosshair lies in lattice square (0, 0).
    u0 = phase_u + np.floor(-phase_u / square_m) * square_m
    v0 = phase_v + np.floor(-phase_v / square_m) * square_m
    origin = u0 * np.array([ca, sa]) + v0 * np.array([-sa, ca])
    return LatticeEstimate(
        angle_deg=float(np.rad2deg(angle)),
        origin_m=origin,
        square_m=square_m,
        coherence=coherence,
        phase_strength=(abs(zu) / su, abs(zv) / sv),
    )


def _phasor_sum(weights: np.ndarray, row_factor: np.ndarray, col_factor: np.ndarray) -> complex:
    """sum_{r,c} w[r,c] row_factor[r] col_factor[c], without building the full complex image."""
    per_row = weights @ col_factor.astype(np.complex64)
    return complex(per_row @ row_factor.astype(np.complex64))


def lattice_mask(
    window: FloorWindow, *, laser_half_width_m: float = 0.0, laser_reach_m: float = 0.0
) -> np.ndarray | None:
    """float32 gradient weights: 0 near the window's invalid border and, if asked, on the laser arms.

    The laser lines lie along robot x and y; in the red channel they are bright
    on white squares, and their gradients (angle 0/90 in the robot frame)
    would pull the grid angle towards the robot axes.
    """
    mask = cv2.erode(window.valid.astype(np.uint8), np.ones((5, 5), np.uint8)).astype(np.float32)
    if laser_half_width_m > 0:
        rows, cols = window.shape
        c, r = np.meshgrid(np.arange(cols, dtype=np.float64), np.arange(rows, dtype=np.float64))
        robot = window.robot_from_window(np.column_stack([c.ravel(), r.ravel()])).reshape(
            rows, cols, 2
        )
        x, y = robot[..., 0], robot[..., 1]
        on_arm = ((np.abs(y) < laser_half_width_m) & (np.abs(x) < laser_reach_m)) | (
            (np.abs(x) < laser_half_width_m) & (np.abs(y) < laser_reach_m)
        )
        mask[on_arm] = 0.0
    if mask.min() >= 1.0:
        return None
    return mask
