"""The laser crosshair: sub-pixel line centres along both arms, robust line fits in LATTICE coordinates.

The paper masks green pixels (low-green removal, HSV saturation/hue/value
masks) and intersects Hough lines in the top-down view (section "Crosshair
detection").  Here, because the laser is rigid on the robot, each arm is
sampled by fixed profiles across it (one small remap, ``regions.arm_strip``);
each profile gives one line-centre sample with a centroid of a background-free
laser signal; the samples are mapped into lattice coordinates through this
frame's corner homography (floor lines are straight there, whatever the lens
and the camera's vibration), each arm is fitted with a robust total-least-
squares line, and the two lines are intersected.

Laser signal: S = G - a R - b B with (a, b) chosen so that S = 0 on both
floor colours (and therefore on any mix or shade of them, e.g. blurred edges
and vignetting, since S is linear): the chessboard disappears and only the
green light is left.  (a, b) come from the colours of this frame's squares.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from groundgazer.geometry import apply_homography

DEFAULT_FLOOR_BGR = (np.array([170.0, 95.0, 40.0]), np.array([225.0, 225.0, 225.0]))


@dataclass(frozen=True)
class ArmSamples:
    """Line-centre samples of one arm in robot coordinates (nominal): ``points_m`` (N,2),
    ``weights`` (N,), ``stations_m`` (N,) signed distance along the arm; ``lopsided`` (N,)
    bool: the profile straddles a blue/white edge or lies on marker ink, so its centre may be
    pulled off the line (None: none is)."""

    points_m: np.ndarray
    weights: np.ndarray
    stations_m: np.ndarray
    lopsided: np.ndarray | None = None

    def __post_init__(self) -> None:
        n = len(self.points_m)
        if (
            self.points_m.shape != (n, 2)
            or self.weights.shape != (n,)
            or self.stations_m.shape != (n,)
            or (self.lopsided is not None and self.lopsided.shape != (n,))
        ):
            raise ValueError(
                "ArmSamples: points_m (N,2), weights (N,), stations_m (N,), lopsided (N,)"
            )

    @property
    def lopsided_share(self) -> float:
        """The share of the arm's weight on lopsided profiles (0: none, 1: all of it)."""
        if self.lopsided is None:
            return 0.0
        usable = np.isfinite(self.points_m).all(axis=1) & (self.weights > 0)
        total = float(self.weights[usable].sum())
        return float(self.weights[usable & self.lopsided].sum()) / total if total > 0 else 0.0


@dataclass(frozen=True)
class LineFit:
    """A line ``point + t * direction`` (unit direction, oriented towards increasing station)."""

    point: np.ndarray
    direction: np.ndarray
    sigma: float  # robust residual scale, same units as the points
    used: int
    angle_sigma_rad: float  # standard error of the direction

    @property
    def angle_deg(self) -> float:
        return float(np.rad2deg(np.arctan2(self.direction[1], self.direction[0])))

    @property
    def normal(self) -> np.ndarray:
        return np.array([-self.direction[1], self.direction[0]])


@dataclass(frozen=True)
class CrosshairFit:
    """The crosshair in lattice coordinates: centre (2,), both arm lines, and the
    heading of the laser's x arm in the lattice frame (deg) with its standard error;
    ``samples``: the arms' line centres as fitted (robot frame, nominal calibration)."""

    centre_lattice: np.ndarray
    arm_x: LineFit
    arm_y: LineFit
    heading_lattice_deg: float
    heading_sigma_deg: float
    samples: tuple[ArmSamples, ArmSamples] | None = None


def laser_coefficients(blue_bgr: np.ndarray, white_bgr: np.ndarray) -> tuple[float, float]:
    """(a, b) with G - a R - b B = 0 for both floor colours (BGR, any brightness)."""
    A = np.array([[blue_bgr[2], blue_bgr[0]], [white_bgr[2], white_bgr[0]]], dtype=np.float64)
    rhs = np.array([blue_bgr[1], white_bgr[1]], dtype=np.float64)
    try:
        a, b = np.linalg.solve(A, rhs)
    except np.linalg.LinAlgError:
        return laser_coefficients(*DEFAULT_FLOOR_BGR)
    if not (np.isfinite(a) and np.isfinite(b)) or abs(a) > 3 or abs(b) > 3:
        return laser_coefficients(*DEFAULT_FLOOR_BGR)
    return float(a), float(b)


def line_centres(
    strip_bgr: np.ndarray,
    valid: np.ndarray,
    *,
    floor_bgr: tuple[np.ndarray, np.ndarray],
    across_step_m: float,
    across_half_m: float,
    laser_sigma_m: float,
    min_snr: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Laser line centre in every profile (row) of a strip.

    ``floor_bgr``: this frame's (blue, white) colours.  Returns ``across_m``
    (rows,) signed offset of the centre from the nominal arm (NaN where no line
    was found), ``weights`` (rows,) (SNR^2, capped) and ``on_ink`` (rows,) bool:
    the line core lies on marker ink there (the laser hardly shows on ink, so
    such a profile is lopsided).
    """
    blue, white = floor_bgr
    a, b = laser_coefficients(blue, white)
    transform = np.array([[-b, 1.0, -a]], dtype=np.float32)  # S = G - a R - b B on BGR
    strip = strip_bgr.astype(np.float32)
    signal = cv2.transform(strip, transform).reshape(strip_bgr.shape[:2])
    rows, cols = strip_bgr.shape[:2]
    end = max(3, cols // 5)
    signal += _white_excess(strip, end=end, blue=blue, white=white)
    # Background and noise from both ends of each profile (the line is near the
    # middle; S is ~0 on any floor colour, so the ends are a fair sample).
    ends = np.concatenate([signal[:, :end], signal[:, -end:]], axis=1)
    background = ends.mean(axis=1, keepdims=True)
    s = signal - background
    noise = 1.25 * np.abs(ends - background).mean(axis=1) + 0.5
    # Smoothed peak position: wide enough to merge the two shoulders of a line
    # whose core saturated to white (S dips there, symmetrically).
    half = max(1, int(round(2.0 * laser_sigma_m / across_step_m)))
    smooth = cv2.blur(s, (2 * half + 1, 1), borderType=cv2.BORDER_REPLICATE)
    peak_index = np.argmax(smooth, axis=1)
    peak = smooth[np.arange(rows), peak_index]
    w = max(2, int(round(3.0 * laser_sigma_m / across_step_m)))
    offsets = np.arange(-w, w + 1)
    flat = np.maximum(s, 0.0).ravel()
    row_start = (np.arange(rows) * cols)[:, None]
    centre = peak_index.astype(np.float64)
    idx = np.clip(peak_index[:, None] + offsets[None, :], 0, cols - 1)
    for _ in range(3):
        idx = np.clip(np.round(centre).astype(np.int64)[:, None] + offsets[None, :], 0, cols - 1)
        vals = flat[row_start + idx]
        total = vals.sum(axis=1)
        centre = np.where(
            total > 0, (vals * idx).sum(axis=1) / np.where(total > 0, total, 1.0), peak_index
        )
    # ink: dark in red AND in blue (blue squares are dark in red only)
    ink = (strip[..., 2] < 0.5 * float(white[2])) & (strip[..., 0] < 0.5 * float(blue[0]))
    on_ink = ink.reshape(-1)[row_start + idx].any(axis=1)
    snr = peak / noise
    ok = (centre - w >= 0) & (centre + w <= cols - 1) & valid.all(axis=1) & (snr >= min_snr)
    across = np.where(ok, -across_half_m + centre * across_step_m, np.nan)
    weights = np.where(ok, np.minimum(snr, 50.0) ** 2, 0.0)
    return across, weights, on_ink


def _white_excess(
    strip: np.ndarray, *, end: int, blue: np.ndarray, white: np.ndarray
) -> np.ndarray:
    """Laser light on WHITE squares, where S fails: the core saturates to white (S ~ 0 there).

    The darkest channel of a pixel rises above the local white only under the
    laser; on blue, ink and blurred edges it is far below white, so this signal
    is zero there.  Local white per profile: the mean darkest channel of the
    white pixels at the profile's ends (the frame's white where the ends are blue).
    """
    darkest = np.minimum(
        np.minimum(strip[..., 0], strip[..., 1]), strip[..., 2]
    )  # (much faster than min(axis=2))
    threshold = 0.5 * (float(np.min(blue)) + float(np.min(white)))
    ends = np.concatenate([darkest[:, :end], darkest[:, -end:]], axis=1)
    is_white = ends > threshold
    count = is_white.sum(axis=1)
    local = np.where(
        count > 0, (ends * is_white).sum(axis=1) / np.maximum(count, 1), float(np.min(white))
    )
    return np.maximum(darkest - (local[:, None] + 4.0), 0.0)


TUKEY_C = 4.685  # Tukey's biweight constant: 95 % efficiency for Gaussian residuals


def tukey_reweight(
    residual: np.ndarray, base_weights: np.ndarray, weights: np.ndarray
) -> tuple[np.ndarray, float]:
    """One iteratively-reweighted least-squares step of Tukey's biweight.

    The scale is the MAD of the residuals that still have weight; returns the new weights
    (``base_weights`` times the biweight of residual / (c * scale)) and the scale.
    """
    sigma = 1.4826 * float(np.median(np.abs(residual[weights > 0]))) + 1e-12
    u = residual / (TUKEY_C * sigma)
    return base_weights * np.where(np.abs(u) < 1, (1 - u * u) ** 2, 0.0), sigma


def fit_line(
    points: np.ndarray,
    weights: np.ndarray,
    stations: np.ndarray,
    *,
    min_points: int,
    iterations: int = 4,
) -> LineFit | None:
    """Weighted total-least-squares line with Tukey reweighting; None with too few inliers."""
    ok = np.isfinite(points).all(axis=1) & (weights > 0)
    if ok.sum() < min_points:
        return None
    p, w0, t_station = points[ok], weights[ok], stations[ok]
    w = w0
    centre = direction = None
    sigma = np.inf
    for _ in range(iterations):
        total = w.sum()
        if (w > 0).sum() < min_points or total <= 0:
            return None
        centre = (w @ p) / total
        d = p - centre
        sxx = float(w @ (d[:, 0] * d[:, 0]))
        syy = float(w @ (d[:, 1] * d[:, 1]))
        sxy = float(w @ (d[:, 0] * d[:, 1]))
        angle = 0.5 * np.arctan2(2 * sxy, sxx - syy)  # principal axis of the 2x2 scatter
        direction = np.array([np.cos(angle), np.sin(angle)])
        residual = d[:, 1] * direction[0] - d[:, 0] * direction[1]
        w, sigma = tukey_reweight(residual, w0, w)
    if centre is None or direction is None:
        return None
    along = (p - centre) @ direction
    if np.sum(w * along * t_station) < 0:  # orient along increasing station
        direction = -direction
        along = -along
    used = int((w > 0).sum())
    total = w.sum()
    spread = float(np.sqrt((w @ (along * along)) / total)) if total > 0 else 0.0
    angle_sigma = sigma / (spread * np.sqrt(max(used, 1))) if spread > 0 else np.inf
    return LineFit(centre, direction, float(sigma), used, float(angle_sigma))


def intersect(a: LineFit, b: LineFit) -> np.ndarray | None:
    """Intersection point (2,) of two lines, None when (nearly) parallel."""
    A = np.column_stack([a.direction, -b.direction])
    if abs(np.linalg.det(A)) < 1e-6:
        return None
    t = np.linalg.solve(A, b.point - a.point)
    return a.point + t[0] * a.direction


def fit_line_along(
    points: np.ndarray,
    weights: np.ndarray,
    stations: np.ndarray,
    direction: np.ndarray,
    *,
    min_points: int,
    iterations: int = 4,
) -> LineFit | None:
    """A line of known ``direction`` (unit, oriented): only its offset is fitted (Tukey-reweighted)."""
    ok = np.isfinite(points).all(axis=1) & (weights > 0)
    if ok.sum() < min_points:
        return None
    p, w0 = points[ok], weights[ok]
    normal = np.array([-direction[1], direction[0]])
    offsets = p @ normal
    offset = float(np.median(offsets))
    w = w0
    sigma = np.inf
    for _ in range(iterations):
        w, sigma = tukey_reweight(offsets - offset, w0, w)
        if w.sum() <= 0 or (w > 0).sum() < min_points:
            return None
        offset = float(w @ offsets / w.sum())
    along = float(w @ (p @ direction) / w.sum())
    point = along * np.asarray(direction) + offset * normal
    return LineFit(
        point, np.asarray(direction, dtype=np.float64), float(sigma), int((w > 0).sum()), np.inf
    )


LINE_SAMPLE_CORRELATION = 5.0  # profiles per independent line-centre sample (uncertainty.py)


def arm_curvature(
    stations_m: np.ndarray, across_m: np.ndarray, weights: np.ndarray
) -> tuple[float, float] | None:
    """A laser arm's bow from its line centres: the curvature (1/m) of the parabola
    across = a + b s + (k / 2) s^2 through the samples (station s along the arm from the
    crosshair, ``across`` its offset towards the arm's left, both metres), with its standard
    error (neighbouring profiles correlated by ``LINE_SAMPLE_CORRELATION``); Tukey-weighted.
    None with too few samples.

    The bow belongs to the laser's optics, not to a frame: ``calibrate topdown`` measures it
    once (rig.yaml ``laser``), and the localizer takes it out of every frame's samples.
    """
    ok = np.isfinite(across_m) & np.isfinite(stations_m) & (weights > 0)
    if ok.sum() < 12:
        return None
    s, r, w0 = stations_m[ok], across_m[ok], weights[ok]
    A = np.column_stack([np.ones_like(s), s, 0.5 * s * s])
    w = w0.copy()
    theta = np.zeros(3)
    for _ in range(4):
        sw = np.sqrt(w)
        theta, *_ = np.linalg.lstsq(A * sw[:, None], r * sw, rcond=None)
        w, _sigma = tukey_reweight(r - A @ theta, w0, w)
    used = w > 0
    n = int(used.sum())
    if n < 12:
        return None
    wn = w[used] / w[used].mean()
    e = r[used] - A[used] @ theta
    s2 = float(wn @ (e * e)) / (n - 3)
    try:
        cov = s2 * LINE_SAMPLE_CORRELATION * np.linalg.inv((A[used] * wn[:, None]).T @ A[used])
    except np.linalg.LinAlgError:
        return None
    return float(theta[2]), float(np.sqrt(max(cov[2, 2], 0.0)))


def fit_crosshair(
    arm_x: ArmSamples,
    arm_y: ArmSamples,
    H_lattice_robot: np.ndarray,
    *,
    min_stations: int,
    max_sigma: float,
    arm_angles_deg: tuple[float, float] = (0.0, 90.0),
) -> CrosshairFit | None:
    """Fit both arms in lattice coordinates and intersect them.

    ``arm_angles_deg``: the calibrated directions of the laser's x and y arms
    in the robot frame (ideally 0 and 90); the heading of robot +x in the
    lattice frame is the weighted mean of both arms' estimates.  An arm that
    fits badly (residual scale above ``max_sigma``, lattice units) or
    contradicts the other arm's direction is refitted with its direction fixed
    by the other arm (the laser's arms are rigid): a weak arm still gives the
    crosshair's position along the strong one.  (A bowed arm is straightened before: the
    samples' robot-frame offsets lose the calibrated bow, ``measure._fit_laser``.)
    """
    arms = (arm_x, arm_y)
    lattice = [
        apply_homography(H_lattice_robot, a.points_m) if len(a.points_m) else a.points_m
        for a in arms
    ]
    fits = [
        fit_line(pts, a.weights, a.stations_m, min_points=min_stations)
        for pts, a in zip(lattice, arms, strict=True)
    ]
    good = [f is not None and f.sigma <= max_sigma for f in fits]
    spread = arm_angles_deg[1] - arm_angles_deg[0]
    if good[0] and good[1]:
        fx, fy = fits
        assert fx is not None and fy is not None
        deviation = (fy.angle_deg - fx.angle_deg - spread + 180.0) % 360.0 - 180.0
        tolerance = 3.0 * np.rad2deg(np.hypot(fx.angle_sigma_rad, fy.angle_sigma_rad)) + 0.3
        if abs(deviation) > tolerance:
            good[int(np.argmax([fx.angle_sigma_rad, fy.angle_sigma_rad]))] = False
    if not any(good):
        return None
    strong = 0 if good[0] else 1
    reference = fits[strong]
    assert reference is not None
    if not all(good):
        weak = 1 - strong
        turn = np.deg2rad(spread if weak == 1 else -spread)
        c, s_ = np.cos(turn), np.sin(turn)
        direction = np.array(
            [
                c * reference.direction[0] - s_ * reference.direction[1],
                s_ * reference.direction[0] + c * reference.direction[1],
            ]
        )
        fits[weak] = fit_line_along(
            lattice[weak],
            arms[weak].weights,
            arms[weak].stations_m,
            direction,
            min_points=max(8, min_stations // 2),
        )
        if fits[weak] is None:
            return None
    fx, fy = fits
    assert fx is not None and fy is not None
    centre = intersect(fx, fy)
    if centre is None:
        return None
    hx = fx.angle_deg - arm_angles_deg[0]
    hy = fy.angle_deg - arm_angles_deg[1]
    hy = hx + ((hy - hx + 180.0) % 360.0 - 180.0)
    vx, vy = fx.angle_sigma_rad**2, fy.angle_sigma_rad**2
    if not np.isfinite(vx) or not np.isfinite(vy):
        heading = hx if np.isfinite(vx) else hy
        sigma = np.rad2deg(np.sqrt(min(vx, vy)))
    else:
        heading = (hx / vx + hy / vy) / (1 / vx + 1 / vy)
        sigma = np.rad2deg(np.sqrt(1 / (1 / vx + 1 / vy)))
    return CrosshairFit(centre, fx, fy, float(heading), float(sigma), (arm_x, arm_y))
