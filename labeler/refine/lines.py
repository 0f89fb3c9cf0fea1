"""Two straight floor lines near a point, fitted in the raw frame, and where they cross.

Shared by the crosshair (two laser lines: light ridges) and the chessboard corner (two grid
lines through an X-corner: intensity edges).  A line that is straight on the floor has its
viewing rays in one plane through the camera centre, whatever the lens distortion, so each
line is that plane, fitted by total least squares to sub-pixel centres measured on
cross-sections ("stations") along both arms; the point is where the two planes meet,
projected back to raw pixels.  Without a camera model, straight lines in pixels.

The caller gives, per line, a profile image whose cross-sections peak on the line (laser
light for a laser line; the intensity derivative across the line for an edge) and,
optionally, the ``Surface`` (the red and green channels), to tell centres beside a
blue/white edge and to measure them without the edge's pull (see ``line_centres``).

How sure: each line's offset at the crossing is a least-squares intercept, its variance the
centres' residual variance (px) times ``[(S^T S)^-1]_00`` for the stations ``S = [1, s]``,
counting one independent centre per ``correlation_px`` of line, plus ``edge_sigma_px`` for
a line along a blue/white step and half of what its two arms miss each other by beyond
``arm_gap_px`` (``arm_gap``); the two offsets along the lines' normals give the point's
covariance.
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
    edge_sigma_px: float = 0.5  # the one-sigma error of a line that runs along a blue/white step
    arm_gap_px: float = 1.0  # two arms of one line may miss each other by this much (see arm_gap)
    iterations: int = 3
    # Residuals along a line are not independent (blur, JPEG blocks, a line running along a
    # blue/white edge bends the centres over tens of pixels): the offset's variance counts one
    # independent centre per ``correlation_px`` of line, and never less than ``sigma_floor_px``.
    correlation_px: float = 10.0
    sigma_floor_px: float = 0.05


@dataclass(frozen=True)
class Surface:
    """The smoothed blue, green and red channels of a colour patch (h, w) float32: red tells
    the floor's blue/white step (the green laser adds little red: 6 of 255 on blue in the
    simulator), green carries the laser's light, blue tells a blue square from black print."""

    blue: np.ndarray
    green: np.ndarray
    red: np.ndarray


def is_blue_white_step(blue: np.ndarray, red: np.ndarray) -> bool:
    """Whether a cross-section's blue and red samples (N,) run from a blue square to a white
    one (either way): blue has much more blue than red, white about as much and is bright.
    Print (QR codes, black on white) is not: its edges are not the floor's blue/white steps."""
    ends = max(len(blue) // 12, 2)
    sides = [(float(np.median(blue[:ends])), float(np.median(red[:ends])))]
    sides.append((float(np.median(blue[-ends:])), float(np.median(red[-ends:]))))
    is_blue = [b - r > 60.0 for b, r in sides]
    is_white = [r > 120.0 and abs(b - r) < 50.0 for b, r in sides]
    return (is_blue[0] and is_white[1]) or (is_white[0] and is_blue[1])


def edge_free_centre(green: np.ndarray, red: np.ndarray, offsets: np.ndarray) -> float | None:
    """The laser line's centre (in ``offsets``' units) on one cross-section that crosses a
    blue/white step, from the green and red samples along it (N,), or None when no ridge is left.

    Beside the step, the light a top-hat measures mixes the line with the white square (and
    the demosaicing's colour fringes along the step), which pulled centres 1-6 px.  Here the
    surface's green is predicted from red, the channel the laser hardly lights on blue: the
    step scaled from red's levels to green's at the two ends of the cross-section; what green
    has above that is the laser's light, and its centroid over the contiguous lobe above a
    quarter of its peak is the centre.  Where that lobe is saturated green on the white side
    (the line lies on white, beside the step), green's flat top says little and the laser's
    red is used instead: what red has above the white square's level, if its lobe stays clear
    of the step.  Measured on the simulator's ``paper`` frames (seed 3, 307 cross-sections
    within 4 px of a step): 0.54 px mean |error| per cross-section, 0.35 px RMS per line."""
    ends = max(len(offsets) // 12, 2)
    red_left, red_right = float(np.median(red[:ends])), float(np.median(red[-ends:]))
    green_left, green_right = float(np.median(green[:ends])), float(np.median(green[-ends:]))
    if abs(red_right - red_left) < 1e-6:
        return None
    step = np.clip((red - red_left) / (red_right - red_left), 0.0, 1.0)
    centre = _lobe_centroid(green - (green_left + (green_right - green_left) * step), offsets)
    if centre is None:
        return None
    white_right = red_right > red_left
    at = int(np.argmin(np.abs(offsets - centre)))
    if green[at] >= SATURATED and step[at] > 0.5:  # saturated, on the white side
        white = red_right if white_right else red_left
        excess = red - white
        on_red = _lobe_centroid(excess, offsets)
        step_at = float(offsets[int(np.argmin(np.abs(step - 0.5)))])
        if on_red is not None and abs(on_red - step_at) > RED_CLEAR_PX:
            return on_red
    return centre


SATURATED = 248.0  # green (smoothed) at or above this is the sensor's ceiling, not the light
RED_CLEAR_PX = 4.0  # the laser's red lobe must be this far from the step to be its own


def _lobe_centroid(added: np.ndarray, offsets: np.ndarray) -> float | None:
    """Centroid (offsets' units) of the contiguous lobe of ``added`` above a quarter of its
    peak, around the peak; None if there is no positive peak or the lobe runs off an end."""
    peak_at = int(np.argmax(added))
    if added[peak_at] <= 0:
        return None
    level = 0.25 * float(added[peak_at])
    lobe = peak_lobe(added, peak_at, level)
    if lobe is None:
        return None
    weights = added[lobe] - level
    return float(weights @ offsets[lobe] / np.sum(weights))


@dataclass(frozen=True)
class FittedLine:
    """One fitted line: its direction and normal at the crossing (unit, patch px), its centres
    (N, 2) patch px, their stations s (N,) and clean flags, the plane of its rays, whether it ran
    along an edge that pulls its centres, which centres were beside a blue/white step and
    whether most were."""

    direction: np.ndarray
    normal: np.ndarray
    centres: np.ndarray
    stations: np.ndarray
    clean: np.ndarray  # (N,) bool: centres no edge pulled (none beside, or measured edge-free)
    plane: np.ndarray
    along_edge: bool  # mostly beside an edge that pulls its centres (print)
    stepped: np.ndarray  # (N,) bool: centres beside a blue/white step, measured edge-free
    along_step: bool  # mostly beside a blue/white step: its offset is less sure


@dataclass(frozen=True)
class Crossing:
    """Where two fitted lines cross: ``center`` (patch px), its covariance (2, 2) px^2, the RMS of
    the centres' distances from their lines (px), the lines, the angle between them (deg), and
    how far each line's two arms, fitted apart, miss each other at the crossing (px)."""

    center: np.ndarray
    covariance_px2: np.ndarray
    residual_px: float
    lines: tuple[FittedLine, FittedLine]
    angle_deg: float
    arm_gaps_px: tuple[float, float] = (0.0, 0.0)  # per line, see ``arm_gap``


def line_centres(
    light: np.ndarray,
    surface: Surface | None,
    center: np.ndarray,
    direction: np.ndarray,
    config: LineFit,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Sub-pixel centres (N, 2) of the laser line through ``center`` along ``direction`` (patch
    px), their stations s (N,), which are clean (N,) bool: not pulled by an edge beside them,
    and which of those are beside a blue/white step (N,) bool (measured by ``edge_free_centre``).

    Where the line runs along a blue/white edge (the ``surface``'s red differs by more than
    ``edge_contrast`` just beside the line's light), half of its light merges into the white
    square and the light's centroid is pulled sideways by 1-6 px: such centres are measured by
    ``edge_free_centre`` instead (from the green and red channels).  Beside other edges (print:
    QR codes) the centroid is kept and the centre is not clean."""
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
    # (3, stations, offsets): blue, green, red on the same cross-sections
    channels = (
        None
        if surface is None
        else np.stack([sample(c, grid) for c in (surface.blue, surface.green, surface.red)]).astype(
            np.float64
        )
    )
    peak_at = np.argmax(np.nan_to_num(profiles, nan=-1.0), axis=1)
    peak = profiles[np.arange(len(stations)), peak_at]
    # no line here (faded arm, occlusion), or it runs off the cross-section
    usable = (
        np.all(np.isfinite(profiles), axis=1)
        & (peak >= config.min_peak)
        & (peak_at >= 3)
        & (peak_at <= len(offsets) - 4)
    )
    centres, kept, clean, stepped = [], [], [], []
    for index in np.flatnonzero(usable):
        level = 0.25 * peak[index]
        lobe = peak_lobe(profiles[index], int(peak_at[index]), level)
        if lobe is None:
            continue  # the line's light runs off the cross-section: no clean centre
        weights = np.zeros_like(offsets)
        weights[lobe] = profiles[index][lobe] - 0.25 * peak[index]
        offset = float(weights @ offsets / np.sum(weights))
        left, right = max(lobe.start - 8, 0), min(lobe.stop + 7, len(offsets) - 1)
        is_clean = (
            channels is None
            or abs(channels[2, index, left] - channels[2, index, right]) <= config.edge_contrast
        )
        is_step = False
        if (
            channels is not None
            and not is_clean
            and is_blue_white_step(channels[0, index], channels[2, index])
        ):
            measured = edge_free_centre(channels[1, index], channels[2, index], offsets)
            if measured is None:
                continue
            offset, is_step = measured, True
        centres.append(center + stations[index] * direction + offset * normal)
        kept.append(stations[index])
        clean.append(is_clean or is_step)
        stepped.append(is_step)
    centres_array = np.asarray(centres, dtype=np.float64).reshape(-1, 2)
    stations_array = np.asarray(kept, dtype=np.float64)
    return (
        centres_array,
        stations_array,
        np.asarray(clean, dtype=bool),
        np.asarray(stepped, dtype=bool),
    )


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
    direction: np.ndarray,
    centres: np.ndarray,
    stations: np.ndarray,
    clean: np.ndarray,
    stepped: np.ndarray,
    *,
    config: LineFit,
) -> FittedLine | None:
    """The plane of one line's viewing rays and the centres that fit it (``_robust_plane``), as
    a FittedLine along ``direction``; None with fewer than ``min_stations`` centres."""
    if len(centres) < 3:
        return None
    fitted = _robust_plane(geometry, centres)
    if fitted is None or int(fitted[1].sum()) < config.min_stations:
        return None
    plane, keep = fitted
    return FittedLine(
        direction,
        np.array([-direction[1], direction[0]]),
        centres[keep],
        stations[keep],
        clean[keep],
        plane,
        along_edge=bool(clean.mean() < 0.5),
        stepped=stepped[keep],
        along_step=bool(stepped.mean() >= 0.5),
    )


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
    surface: Surface | None,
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
            centres, stations, clean, stepped = line_centres(
                profile, surface, center, direction, config
            )
            fitted = fit_line(geometry, direction, centres, stations, clean, stepped, config=config)
            if fitted is None:
                return f"too short or faint to fit ({len(centres)} centres)"
            lines.append(fitted)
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
    gaps: list[float] = []
    for line, direction in zip(lines, directions, strict=True):
        residual = np.hypot(*(geometry.on_plane(line.centres, line.plane) - line.centres).T)
        variance = offset_variance(residual, (line.centres - center) @ direction, config=config)
        gap = arm_gap(geometry, line, center, direction)
        # two arms that disagree by more than their noise (up to ``arm_gap_px`` on the
        # simulator's correct lines): the line's offset is no surer than half the excess
        excess = max(gap - config.arm_gap_px, 0.0)
        variances.append(
            variance + (config.edge_sigma_px**2 if line.along_step else 0.0) + (excess / 2.0) ** 2
        )
        residuals.append(residual)
        gaps.append(gap)
    normals = np.array([[-d[1], d[0]] for d in directions])
    inverse = np.linalg.inv(normals)
    covariance = inverse @ np.diag(variances) @ inverse.T
    rms = float(np.sqrt(np.mean(np.concatenate(residuals) ** 2)))
    return Crossing(center, covariance, rms, (lines[0], lines[1]), angle, (gaps[0], gaps[1]))


def arm_gap(
    geometry: RayGeometry, line: FittedLine, center: np.ndarray, direction: np.ndarray
) -> float:
    """How far apart (px, along the line's normal) the line's two arms, each fitted on its own,
    pass the crossing ``center``: a line that is one straight laser line has a gap of its
    centres' noise (0.1-0.3 px); one whose arms locked onto different features (a grid line
    on one side, the laser on the other; print) has a gap of pixels.  0 when an arm has fewer
    than 4 centres (nothing to compare)."""
    side = (line.centres - center) @ direction
    normal = np.array([-direction[1], direction[0]])
    offsets = []
    for arm in (side < 0, side > 0):
        if int(arm.sum()) < 4:
            return 0.0
        fitted = _robust_plane(geometry, line.centres[arm])
        if fitted is None:
            return 0.0
        offsets.append(float((geometry.on_plane(center[None], fitted[0])[0] - center) @ normal))
    return abs(offsets[0] - offsets[1])
