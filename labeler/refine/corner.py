"""A clicked chessboard corner -> the X-corner's saddle point, sub-pixel, in the raw frame.

Written for the labeler on its own (labels must stay an independent check of
the localizer, so nothing here comes from ``groundgazer.localize``):

1. **Channel.** The red or blue channel, whichever has more contrast in the
   window: the laser is green, so a laser arm crossing a corner barely
   shows in them, and a blue/white or black/white floor shows fully.
2. **Coarse.** The strongest saddle within ``search_px`` of the click: the
   most negative Hessian determinant of the Gaussian-smoothed window
   (an X-corner is a saddle of the intensity surface; an edge or a flat area
   is not).
3. **Sub-pixel.** ``cv2.cornerSubPix`` from there: the point q where every
   gradient in the window is orthogonal to (x - q) (Foerstner's operator; an
   X-corner's edges all run through it).
4. **Is it an X-corner?** On a ring around q the intensity of an X-corner
   alternates twice per turn (dark, light, dark, light): its second circular
   harmonic must dominate the first (which an edge or a single square's corner
   has) and have a real contrast.
5. **How sure.** The same orthogonality equations, ``g_i . (x_i - q) = 0``,
   solved as weighted least squares give the covariance of q from their
   residuals (the sandwich estimator, so it needs no noise model).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np

from groundgazer.camera import CameraModel
from labeler.refine.crosshair import laser_light
from labeler.refine.lines import Crossing, LineFit, RayGeometry, fit_crossing
from labeler.refine.patch import Patch, cut_patch, sample
from labeler.refine.result import Refinement, refused


@dataclass(frozen=True)
class CornerConfig:
    """Sizes in raw-frame pixels; contrasts in 8-bit grey levels."""

    search_px: float = 6.0  # the corner must lie within this distance of the click
    window_half_px: int = 8  # the fit's window: (2 h + 1)^2 pixels (measured: 5 -> 0.07 px MAE, 9 -> 0.045 on `paper`)
    smooth_sigma_px: float = 1.2  # for the coarse saddle search and the ring test
    edge_lines: bool = True  # refine the saddle further as the crossing of the two grid lines
    edge_sigma_px: float = 1.0  # smoothing before the edges' derivatives
    edge_agree_px: float = 1.5  # the grid lines' crossing must lie this close to the saddle
    # the saddle and the grid lines' crossing are two estimates of one corner: the crossing is
    # taken no surer than this share of their distance (isotropic), which brings RMS(error /
    # sigma) of the simulator's corners from 1.8-2.2 to 0.9-1.1 (seeds 21 and 3, 120 corners
    # each); without it a crossing 0.5 px off carried a 0.03 px sigma
    disagreement_share: float = 0.35
    lines: LineFit = field(
        default_factory=lambda: LineFit(
            reach_px=24.0,
            inner_px=3.5,
            profile_half_px=4.0,
            station_step_px=1.0,
            min_peak=8.0,
            min_stations=8,
            correlation_px=4.0,
            sigma_floor_px=0.02,
        )
    )
    fit_sigma_px: float = 0.8  # smoothing before the sub-pixel fit (Bayer demosaicing zips edges)
    ring_px: float = 3.5  # radius of the ring of the X-corner test
    min_contrast: float = 12.0  # amplitude of the ring's second harmonic (grey levels)
    harmonic_ratio: float = 1.5  # second harmonic at least this times the first
    max_laser_share: float = 0.15  # of the window under the laser, else the red/blue channel


def laser_mask(patch: np.ndarray, *, ridge_px: int = 15, threshold: float = 15.0) -> np.ndarray:
    """(h, w) bool: pixels of a BGR patch under the green laser (``laser_light`` of the crosshair
    refiner above ``threshold``: green ridges on blue, saturating ones on white), widened by 2 px."""
    light, _ = laser_light(patch, ridge_px=ridge_px)
    ridge = (light > threshold).astype(np.uint8)
    opened = cv2.morphologyEx(ridge, cv2.MORPH_OPEN, np.ones((2, 2), np.uint8))  # specks go
    return cv2.dilate(opened, np.ones((5, 5), np.uint8)).astype(bool)


def _corner_channel(
    patch: np.ndarray, near: np.ndarray, *, config: CornerConfig
) -> tuple[np.ndarray, np.ndarray | None, str]:
    """The channel to refine a corner in, the pixels to leave out, and its name.

    Grey (full resolution behind a Bayer filter) with the laser's pixels left out; where the
    laser covers much of the saddle fit's window around ``near`` (patch px), the red or blue
    channel (more contrast wins), where a green laser barely shows."""
    if patch.ndim == 2:
        return patch, None, "grey"
    grey = cv2.cvtColor(patch, cv2.COLOR_BGR2GRAY)
    laser = laser_mask(patch)
    reach = int(np.ceil(config.search_px + config.window_half_px))
    cu, cv = int(round(near[0])), int(round(near[1]))
    window = laser[max(cv - reach, 0) : cv + reach + 1, max(cu - reach, 0) : cu + reach + 1]
    if window.size and window.mean() < config.max_laser_share:
        return grey, (laser if laser.any() else None), "grey"
    blue, red = patch[..., 0], patch[..., 2]
    return (red, None, "red") if float(red.std()) >= float(blue.std()) else (blue, None, "blue")


def _saddle_strength(smoothed: np.ndarray) -> np.ndarray:
    """-det(Hessian): positive at saddles, the stronger the more X-like."""
    ixx = cv2.Sobel(smoothed, cv2.CV_32F, 2, 0, ksize=3)
    iyy = cv2.Sobel(smoothed, cv2.CV_32F, 0, 2, ksize=3)
    ixy = cv2.Sobel(smoothed, cv2.CV_32F, 1, 1, ksize=3)
    return ixy * ixy - ixx * iyy


def ring_harmonics(smoothed: np.ndarray, center: np.ndarray, radius: float) -> tuple[float, float]:
    """Amplitudes (grey levels) of the first and second circular harmonics of the intensity on a
    ring of ``radius`` px around ``center`` (patch coordinates)."""
    angles = np.linspace(0.0, 2.0 * np.pi, 48, endpoint=False)
    ring = center + radius * np.stack([np.cos(angles), np.sin(angles)], axis=1)
    values = sample(smoothed, ring).astype(np.float64)
    if not np.all(np.isfinite(values)):
        return 0.0, 0.0
    values -= values.mean()
    first = 2.0 * abs(np.mean(values * np.exp(-1j * angles)))
    second = 2.0 * abs(np.mean(values * np.exp(-2j * angles)))
    return float(first), float(second)


@dataclass(frozen=True)
class OrthogonalityFit:
    """The corner q (patch px), its covariance (2, 2) px^2 and the RMS residual (px)."""

    q: np.ndarray
    covariance_px2: np.ndarray
    rms_px: float
    support: float  # sum of the weights that took part (0..(2 h + 1)^2)


def fit_orthogonality(
    channel: np.ndarray,
    start: np.ndarray,
    *,
    half: int,
    ignore: np.ndarray | None = None,
    iterations: int = 30,
) -> OrthogonalityFit | None:
    """Foerstner's corner: the q with ``g_i . (x_i - q) = 0`` for the gradients g_i at the pixels x_i of
    the (2 half + 1)^2 window around q (Gaussian weights; pixels where ``ignore`` is true left out),
    iterated from ``start`` as cv2.cornerSubPix does.  The covariance comes from the equations'
    residuals (sandwich estimator); the RMS residual in px is the residual over the mean gradient.
    None when the window leaves the patch or the gradients do not pin a point down."""
    h, w = channel.shape
    gx = cv2.Sobel(channel, cv2.CV_64F, 1, 0, ksize=3) / 8.0
    gy = cv2.Sobel(channel, cv2.CV_64F, 0, 1, ksize=3) / 8.0
    sigma = half / 2.0 + 0.5
    q = np.asarray(start, dtype=np.float64).copy()
    for _ in range(iterations):
        cu, cv = int(round(q[0])), int(round(q[1]))
        if cu - half - 1 < 0 or cv - half - 1 < 0 or cu + half + 2 > w or cv + half + 2 > h:
            return None
        ys, xs = np.mgrid[cv - half : cv + half + 1, cu - half : cu + half + 1]
        g = np.stack([gx[ys, xs].ravel(), gy[ys, xs].ravel()], axis=1)
        x = np.stack([xs.ravel(), ys.ravel()], axis=1).astype(np.float64)
        weights = np.exp(-np.sum((x - q) ** 2, axis=1) / (2.0 * sigma**2))
        if ignore is not None:
            weights = weights * ~ignore[ys, xs].ravel()
        b = np.sum(g * x, axis=1)
        normal = (g * weights[:, None]).T @ g
        if np.linalg.cond(normal) > 1e8:
            return None
        previous, q = q, np.linalg.solve(normal, (g * weights[:, None]).T @ b)
        if not np.all(np.isfinite(q)):
            return None
        if np.hypot(*(q - previous)) < 1e-4:
            break
    residual = b - g @ q
    inverse = np.linalg.inv(normal)
    scores = g * (weights * residual)[:, None]
    used = int(np.count_nonzero(weights > 1e-3))
    covariance = inverse @ (scores.T @ scores) @ inverse * (used / max(used - 2, 1))
    gradient = float(np.average(np.hypot(g[:, 0], g[:, 1]), weights=weights))
    rms = float(np.sqrt(np.average(residual**2, weights=weights))) / max(gradient, 1e-9)
    support = float(weights.sum())
    return OrthogonalityFit(q, covariance, rms, support)


def edge_directions(smoothed: np.ndarray, q: np.ndarray, radius: float) -> list[np.ndarray] | None:
    """Unit directions (patch px) of the two grid lines through the X-corner q: on a ring around
    it the intensity changes sign four times (at both ends of both lines); opposite crossings
    make one line.  None unless there are exactly four."""
    angles = np.linspace(0.0, 2.0 * np.pi, 180, endpoint=False)
    ring = q + radius * np.stack([np.cos(angles), np.sin(angles)], axis=1)
    values = sample(smoothed, ring).astype(np.float64)
    if not np.all(np.isfinite(values)):
        return None
    values -= (values.max() + values.min()) / 2.0  # mid-level: sectors need not be equal
    following = np.roll(values, -1)
    where = np.flatnonzero(np.sign(values) != np.sign(following))
    if len(where) != 4:
        return None
    step = angles[1] - angles[0]
    fraction = values[where] / (values[where] - following[where])  # linear zero crossing
    crossing = angles[where] + fraction * step
    units = np.stack([np.cos(crossing), np.sin(crossing)], axis=1)
    directions = []
    for a, b in ((0, 2), (1, 3)):
        direction = units[a] - units[b]  # the two ends of one line point opposite ways
        directions.append(direction / np.linalg.norm(direction))
    return directions


def _edge_crossing(
    channel: np.ndarray,
    ignore: np.ndarray | None,
    q: np.ndarray,
    patch: Patch,
    camera: CameraModel | None,
    config: CornerConfig,
) -> Crossing | None:
    """The X-corner as the crossing of its two grid lines, each fitted to the edge along it (the
    intensity derivative across the line) over ``config.lines.reach_px`` on both sides."""
    smoothed = cv2.GaussianBlur(channel, (0, 0), config.edge_sigma_px)
    directions = edge_directions(smoothed, q, config.ring_px + 1.5)
    if directions is None:
        return None
    gx = cv2.Sobel(smoothed, cv2.CV_32F, 1, 0, ksize=3) / 8.0
    gy = cv2.Sobel(smoothed, cv2.CV_32F, 0, 1, ksize=3) / 8.0
    keep = 1.0 if ignore is None else (~ignore).astype(np.float32)  # no edge under the laser
    profiles = tuple((np.abs(gx * -d[1] + gy * d[0]) * keep).astype(np.float32) for d in directions)
    crossing = fit_crossing(
        (profiles[0], profiles[1]), None, q, directions, RayGeometry(camera, patch), config.lines
    )
    if isinstance(crossing, str) or np.hypot(*(crossing.center - q)) > config.edge_agree_px:
        return None
    return crossing


def refine_corner(
    image: np.ndarray,
    click_px,
    *,
    camera: CameraModel | None = None,
    config: CornerConfig | None = None,
) -> Refinement:
    """The X-corner nearest the click, refined to sub-pixel (raw-frame pixels), or the reason
    there is none.  ``image``: the raw frame, BGR (h, w, 3) or grey (h, w), uint8; ``camera``:
    the rig's camera model, so the grid lines are fitted where they are straight."""
    config = config or CornerConfig()
    click = np.asarray(click_px, dtype=np.float64).reshape(2)
    radius = int(
        np.ceil(
            config.search_px
            + max(
                config.window_half_px + 3 * config.smooth_sigma_px,
                config.lines.reach_px + config.lines.profile_half_px,
            )
            + 4
        )
    )
    patch = cut_patch(image, click, radius)
    if patch is None:
        return refused("corner", click, "the click is outside the frame")
    channel, ignore, channel_name = _corner_channel(
        patch.pixels, patch.to_patch(click), config=config
    )
    channel = np.ascontiguousarray(channel, dtype=np.float32)
    smoothed = cv2.GaussianBlur(channel, (0, 0), config.smooth_sigma_px)
    strength = _saddle_strength(smoothed)
    if ignore is not None:
        strength = np.where(ignore, 0.0, strength)
    local = patch.to_patch(click)
    ys, xs = np.mgrid[0 : channel.shape[0], 0 : channel.shape[1]]
    distance = np.hypot(xs - local[0], ys - local[1])
    masked = np.where(distance <= config.search_px, strength, -np.inf)
    strongest = float(masked.max())
    if not np.isfinite(strongest) or strongest <= 0:
        return refused(
            "corner", click, f"no chessboard corner within {config.search_px:g} px of the click"
        )
    # the saddle nearest the click among the strong ones: on small squares a neighbouring
    # corner may be the strongest within reach, but the person clicked this one
    peaks = (masked == cv2.dilate(masked, np.ones((3, 3)))) & (masked >= 0.3 * strongest)
    candidates = np.flatnonzero(peaks)
    nearest = candidates[int(np.argmin(distance.ravel()[candidates]))]
    best = np.unravel_index(int(nearest), masked.shape)
    fitted_channel = (
        cv2.GaussianBlur(channel, (0, 0), config.fit_sigma_px)
        if config.fit_sigma_px > 0
        else channel
    )
    fit = fit_orthogonality(
        fitted_channel.astype(np.float64),
        np.array([best[1], best[0]], dtype=np.float64),
        half=config.window_half_px,
        ignore=ignore,
    )
    if fit is None:
        return refused(
            "corner",
            click,
            f"no chessboard corner within {config.search_px:g} px of the click that a sub-pixel fit can pin down",
        )
    q = fit.q
    shift = float(np.hypot(*(q - local)))
    if shift > config.search_px + 1.0:
        return refused(
            "corner",
            click,
            f"no chessboard corner within {config.search_px:g} px of the click (the nearest saddle is {shift:.1f} px away)",
        )
    first, second = ring_harmonics(smoothed, q, config.ring_px)
    if second < config.min_contrast or second < config.harmonic_ratio * first:
        what = "too little contrast" if second < config.min_contrast else "an edge, not an X-corner"
        return refused(
            "corner",
            click,
            f"no chessboard X-corner near the click ({what}: ring contrast {second:.0f}, edge share {first:.0f})",
            contrast=round(second, 1),
            edge=round(first, 1),
        )
    details = {"channel": channel_name, "contrast": round(second, 1), "edge": round(first, 1)}
    crossing = (
        _edge_crossing(fitted_channel, ignore, q, patch, camera, config)
        if config.edge_lines
        else None
    )
    if crossing is None:
        return Refinement(
            "corner",
            click,
            patch.to_frame(q),
            fit.covariance_px2,
            fit.rms_px,
            details={**details, "method": "saddle"},
        )
    disagreement = config.disagreement_share * float(np.hypot(*(crossing.center - q)))
    return Refinement(
        "corner",
        click,
        patch.to_frame(crossing.center),
        crossing.covariance_px2 + disagreement**2 * np.eye(2),
        crossing.residual_px,
        details={
            **details,
            "method": "grid lines",
            "centres": [int(len(line.centres)) for line in crossing.lines],
            "angle_deg": round(crossing.angle_deg, 2),
        },
    )
