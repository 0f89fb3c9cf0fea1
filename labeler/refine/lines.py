"""Two straight floor lines near a point, fitted in the raw frame, and where they cross.

Shared by the crosshair (two laser lines: light ridges) and the chessboard corner (two grid
lines through an X-corner: intensity edges).  A line that is straight on the floor has its
viewing rays in one plane through the camera centre, whatever the lens distortion, so each
line is that plane, fitted by total least squares to sub-pixel centres measured on
cross-sections ("stations") along both arms; the point is where the two planes meet,
projected back to raw pixels.  Without a camera model, straight lines in pixels.

The caller gives, per line, a profile image whose cross-sections peak on the line (laser
light for a laser line; the intensity derivative across the line for an edge) and,
optionally, the surface brightness, to tell centres beside a blue/white edge (see
``line_centres``).

How sure: each line's offset at the crossing is a least-squares intercept, its variance the
centres' residual variance (px) times ``[(S^T S)^-1]_00`` for the stations ``S = [1, s]``,
counting one independent centre per ``correlation_px`` of line; the two offsets along the
lines' normals give the point's covariance.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from groundgazer.camera import CameraModel
from labeler.refine.patch import Patch, sample


@dataclass(frozen=True)
class LineFit:
    """How lines are measured: sizes in raw-frame pixels, peaks in the profile image's units."""

    reach_px: float = 48.0  # how far along each arm the line centres are measured
    inner_px: float = 7.0  # centres closer than this to the crossing are left out
    profile_half_px: float = 9.0  # half length of each cross-section
    station_step_px: float = 2.0
    min_peak: float = 20.0  # a cross-section's peak must stand out by this much
    min_stations: int = 8  # centres per line
    min_clean_stations: int = 5  # centres away from blue/white edges that are enough
    edge_contrast: float = 40.0  # surface brightness step beside a line that marks an edge
    edge_sigma_px: float = 1.0  # the one-sigma error of a line that runs along an edge
    iterations: int = 3
    # Residuals along a line are not independent (blur, JPEG blocks, a line running along a
    # blue/white edge bends the centres over tens of pixels): the offset's variance counts one
    # independent centre per ``correlation_px`` of line, and never less than ``sigma_floor_px``.
    correlation_px: float = 10.0
    sigma_floor_px: float = 0.05


@dataclass(frozen=True)
class FittedLine:
    """One fitted line: its direction and normal at the crossing (unit, patch px), its centres
    (N, 2) patch px, their stations s (N,) and clean flags, the plane of its rays, whether it ran
    along an edge."""

    direction: np.ndarray
    normal: np.ndarray
    centres: np.ndarray
    stations: np.ndarray
    clean: np.ndarray  # (N,) bool: centres not beside a blue/white edge
    plane: np.ndarray
    along_edge: bool


@dataclass(frozen=True)
class Crossing:
    """Where two fitted lines cross: ``center`` (patch px), its covariance (2, 2) px^2, the RMS of
    the centres' distances from their lines (px), the lines, and the angle between them (deg)."""

    center: np.ndarray
    covariance_px2: np.ndarray
    residual_px: float
    lines: tuple[FittedLine, FittedLine]
    angle_deg: float


def line_centres(
    light: np.ndarray,
    surface: np.ndarray | None,
    center: np.ndarray,
    direction: np.ndarray,
    config: LineFit,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Sub-pixel centres (N, 2) of the laser line through ``center`` along ``direction`` (patch
    px), their stations s (N,), and which are clean (N,) bool: not beside a blue/white edge.

    Where the line runs along a blue/white edge (the ``surface`` brightness differs by more
    than ``edge_contrast`` just beside the line's light), half of its light merges into the
    white square and its centre is pulled sideways by a pixel or two: such centres are not
    clean (``_fit_line`` fits their offset)."""
    normal = np.array([-direction[1], direction[0]])
    outer = np.arange(config.inner_px, config.reach_px + 1e-9, config.station_step_px)
    stations = np.concatenate([-outer[::-1], outer])
    offsets = np.arange(-config.profile_half_px, config.profile_half_px + 1e-9, 0.5)
    grid = (
        center[None, None, :]
        + stations[:, None, None] * direction[None, None, :]
        + offsets[None, :, None] * normal[None, None, :]
    )
    profiles = sample(light, grid).astype(np.float64)  # (stations, offsets)
    beside = None if surface is None else sample(surface, grid).astype(np.float64)
    peak_at = np.argmax(np.nan_to_num(profiles, nan=-1.0), axis=1)
    peak = profiles[np.arange(len(stations)), peak_at]
    # no line here (faded arm, occlusion), or it runs off the cross-section
    usable = (
        np.all(np.isfinite(profiles), axis=1)
        & (peak >= config.min_peak)
        & (peak_at >= 3)
        & (peak_at <= len(offsets) - 4)
    )
    centres, kept, clean = [], [], []
    for index in np.flatnonzero(usable):
        level = 0.25 * peak[index]
        lobe = peak_lobe(profiles[index], int(peak_at[index]), level)
        if lobe is None:
            continue  # the line's light runs off the cross-section: no clean centre
        weights = np.zeros_like(offsets)
        weights[lobe] = profiles[index][lobe] - 0.25 * peak[index]
        offset = float(weights @ offsets / np.sum(weights))
        centres.append(center + stations[index] * direction + offset * normal)
        kept.append(stations[index])
        left, right = max(lobe.start - 8, 0), min(lobe.stop + 7, len(offsets) - 1)
        clean.append(
            beside is None
            or abs(beside[index, left] - beside[index, right]) <= config.edge_contrast
        )
    centres_array = np.asarray(centres, dtype=np.float64).reshape(-1, 2)
    stations_array = np.asarray(kept, dtype=np.float64)
    return centres_array, stations_array, np.asarray(clean, dtype=bool)


def peak_lobe(profile: np.ndarray, peak_at: int, level: float) -> slice | None:
    """The contiguous run of ``profile`` above ``level`` around ``peak_at`` (so a second bright
    thing beside the line does not pull its centre), or None if it touches either end."""
    below = profile <= level
    left = peak_at - int(np.argmax(below[peak_at::-1])) if below[: peak_at + 1].any() else -1
    right = peak_at + int(np.argmax(below[peak_at:])) if below[peak_at:].any() else len(profile)
    if left < 0 or right >= len(profile):
        return None
    return slice(left + 1, right)


def _fit_plane(rays: np.ndarray) -> np.ndarray:
    """Unit normal of the plane through the origin closest to the unit rays (N, 3) (total least squares)."""
    _, _, vt = np.linalg.svd(rays, full_matrices=False)
    return vt[-1]


class RayGeometry:
    """Pixels <-> the space where laser lines are straight: viewing rays through a calibrated
    camera, or homogeneous pixels (u, v, 1) without one."""

    def __init__(self, camera: CameraModel | None, patch: Patch) -> None:
        self.camera, self.patch = camera, patch

    def rays(self, points_patch: np.ndarray) -> np.ndarray:
        frame = self.patch.to_frame(points_patch)
        if self.camera is not None:
            return self.camera.pixel_rays(frame)
        rays = np.hstack([frame, np.ones((len(frame), 1))])
        return rays / np.linalg.norm(rays, axis=1, keepdims=True)

    def pixels(self, rays: np.ndarray) -> np.ndarray:
        rays = np.asarray(rays, dtype=np.float64).reshape(-1, 3)
        if self.camera is None:
            return self.patch.to_patch(rays[:, :2] / rays[:, 2:3])
        return self.patch.to_patch(self.camera.project(rays))

    def on_plane(self, points_patch: np.ndarray, plane: np.ndarray) -> np.ndarray:
        """The points moved onto the fitted line (patch px): their rays projected onto the plane."""
        rays = self.rays(points_patch)
        return self.pixels(rays - np.outer(rays @ plane, plane))


def fit_line(
    geometry: RayGeometry,
    centres: np.ndarray,
    stations: np.ndarray,
    clean: np.ndarray,
    normal: np.ndarray,
    *,
    config: LineFit,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, bool] | None:
    """The plane of one line's viewing rays, the centres (moved, see below), stations and clean
    flags of the centres that fit it, and whether its offset rests on centres beside an edge.  None with too few centres.

    Centres beside a blue/white edge are pulled sideways by about the same amount all along
    the edge, so they still tell the line's direction: when there are at least
    ``min_clean_stations`` clean centres, the edge centres' common offset from the line (the
    median difference of their residuals from the clean ones') is taken out and every centre
    fits the line; with fewer, the line rests on the edge centres as they are.  A line whose
    centres are mostly beside an edge is marked (its offset is less sure)."""
    if len(centres) < 3:
        return None
    corrected = centres.copy()
    has_clean = int(clean.sum()) >= config.min_clean_stations
    if has_clean and not clean.all():
        for _ in range(2):
            fitted = _robust_plane(geometry, corrected)
            if fitted is None:
                return None
            plane, _ = fitted
            offset = (corrected - geometry.on_plane(corrected, plane)) @ normal
            shift = float(np.median(offset[~clean]) - np.median(offset[clean]))
            corrected[~clean] -= shift * normal
    fitted = _robust_plane(geometry, corrected)
    if fitted is None:
        return None
    plane, keep = fitted
    # mostly beside an edge: the edge need not run parallel to the line, so the offset taken
    # out is only approximate and the line may still be off by a pixel or so
    return plane, corrected[keep], stations[keep], clean[keep], bool(clean.mean() < 0.5)


def _robust_plane(
    geometry: RayGeometry, centres: np.ndarray
) -> tuple[np.ndarray, np.ndarray] | None:
    """Tukey-weighted total least squares plane of the centres' rays (from a least-median start,
    so a few far centres do not tilt it), and the centres within 3 robust sigmas of it."""
    rays = geometry.rays(centres)
    weights = np.ones(len(centres))
    plane = _least_median_plane(rays)
    for _ in range(4):
        residual = np.abs(rays @ plane)  # radians off the plane: the same scale for every centre
        sigma = 1.4826 * float(np.median(residual[weights > 0])) + 1e-9
        weights = np.clip(1.0 - (residual / (4.685 * sigma)) ** 2, 0.0, None) ** 2
        if np.count_nonzero(weights) < 3:
            return None
        plane = _fit_plane(rays * np.sqrt(weights)[:, None])
    residual = np.abs(rays @ plane)
    keep = residual <= 3.0 * (1.4826 * float(np.median(residual)) + 1e-9) + 1e-5
    return plane, keep


def _least_median_plane(rays: np.ndarray) -> np.ndarray:
    """The plane through two of the rays (every pair) with the least median residual (LMedS):
    right while fewer than half the centres are off the line."""
    i, j = np.triu_indices(len(rays), k=1)
    normals = np.cross(rays[i], rays[j])
    length = np.linalg.norm(normals, axis=1)
    good = length > 1e-12
    if not good.any():
        return _fit_plane(rays)
    normals = normals[good] / length[good, None]
    medians = np.median(np.abs(normals @ rays.T), axis=1)
    return normals[int(np.argmin(medians))]


def offset_variance(residual_px: np.ndarray, stations: np.ndarray, *, config: LineFit) -> float:
    """Variance (px^2) of a least-squares line's offset at s = 0 from its centres' residuals,
    with one independent centre per ``config.correlation_px`` of line."""
    S = np.column_stack([np.ones_like(stations), stations])
    dof = max(len(stations) - 2, 1)
    sigma2 = float(np.sum(residual_px**2)) / dof
    correlated = max(config.correlation_px / config.station_step_px, 1.0)
    variance = sigma2 * float(np.linalg.inv(S.T @ S)[0, 0]) * correlated
    return max(variance, config.sigma_floor_px**2)


def fit_crossing(
    profiles: tuple[np.ndarray, np.ndarray],
    surface: np.ndarray | None,
    center: np.ndarray,
    directions: list[np.ndarray],
    geometry: RayGeometry,
    config: LineFit,
) -> Crossing | str:
    """Fit the two lines through ``center`` (patch px) along ``directions`` (unit, patch px), each
    on its profile image, from their crossing again (``config.iterations`` times); the Crossing,
    or the reason it cannot be fitted."""
    lines: list[FittedLine] = []
    for _ in range(config.iterations):
        lines = []
        for profile, direction in zip(profiles, directions, strict=True):
            normal = np.array([-direction[1], direction[0]])
            centres, stations, clean = line_centres(profile, surface, center, direction, config)
            fitted = fit_line(geometry, centres, stations, clean, normal, config=config)
            if fitted is None or len(fitted[1]) < config.min_stations:
                return f"too short or faint to fit ({len(centres)} centres)"
            plane, centres, stations, clean, along_edge = fitted
            lines.append(FittedLine(direction, normal, centres, stations, clean, plane, along_edge))
        ray = np.cross(lines[0].plane, lines[1].plane)
        if np.linalg.norm(ray) < 1e-12:
            return "parallel"
        ray = ray / np.linalg.norm(ray)
        if ray @ geometry.rays(center[None])[0] < 0:
            ray = -ray
        new_center = geometry.pixels(ray)[0]
        if not np.all(np.isfinite(new_center)):
            return "crossing outside the frame"
        directions = []  # each line's local direction at the new crossing
        for line in lines:
            along = np.cross(line.plane, ray)
            step = geometry.pixels(ray + 1e-4 * along / np.linalg.norm(along))[0] - new_center
            directions.append(step / np.linalg.norm(step))
        moved = float(np.hypot(*(new_center - center)))
        center = new_center
        if moved < 1e-3:
            break
    angle = float(np.degrees(np.arccos(min(1.0, abs(float(directions[0] @ directions[1]))))))
    variances: list[float] = []
    residuals: list[np.ndarray] = []
    for line, direction in zip(lines, directions, strict=True):
        residual = np.hypot(*(geometry.on_plane(line.centres, line.plane) - line.centres).T)
        variance = offset_variance(residual, (line.centres - center) @ direction, config=config)
        variances.append(variance + (config.edge_sigma_px**2 if line.along_edge else 0.0))
        residuals.append(residual)
    normals = np.array([[-d[1], d[0]] for d in directions])
    inverse = np.linalg.inv(normals)
    covariance = inverse @ np.diag(variances) @ inverse.T
    rms = float(np.sqrt(np.mean(np.concatenate(residuals) ** 2)))
    return Crossing(center, covariance, rms, (lines[0], lines[1]), angle)
