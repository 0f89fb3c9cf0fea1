"""One frame's measurement without any prior: lattice, corners, homography, crosshair.

``measure_frame`` is pure (arrays + precomputed regions + config in, a
``FrameMeasurement`` out); tracking and square identity live in
``localizer.Localizer``.
"""

from __future__ import annotations

import functools
import time
from dataclasses import dataclass, field
from functools import cached_property

import cv2
import numpy as np

from groundgazer.floor import FloorMap
from groundgazer.geometry import apply_homography
from groundgazer.jpeg import PixelBox
from groundgazer.localize.config import LocalizerConfig
from groundgazer.localize.corners import (
    QUADRANT_OFFSET,
    LatticeHomography,
    RefinedCorners,
    corner_and_quadrant_points,
    grow_corners,
    refiner,
)
from groundgazer.localize.crosshair import (
    DEFAULT_FLOOR_BGR,
    ArmSamples,
    CrosshairFit,
    fit_crosshair,
    line_centres,
)
from groundgazer.localize.lattice import LatticeEstimate, estimate_lattice, lattice_mask
from groundgazer.localize.masking import MarkerMask, marker_mask
from groundgazer.localize.regions import (
    FloorWindow,
    arm_strip,
    require_inside,
    square_window,
    stack_windows,
)
from groundgazer.localize.uncertainty import (
    Surface,
    crosshair_covariance,
    fuse,
    homography_uncertainty,
    laser_heading_sigma_deg,
)
from groundgazer.localize.vibration import VibrationModel
from groundgazer.markers import marker_modules
from groundgazer.poses import PoseReason
from groundgazer.rig import Rig

# Why a frame was not measured (the pose's ``reason``): nothing grid-like in the lattice window,
# a grid but too few corners for the local homography, or the lattice but no crosshair.
NO_FLOOR, NO_LATTICE, NO_LASER = PoseReason.NO_FLOOR, PoseReason.NO_LATTICE, PoseReason.NO_LASER

CORNER_REACH_SQUARES = 0.24  # a corner's test points and window, from its centre
NEAR_QUADRANT_OFFSET = 0.08  # test points of a corner next to a sheet (0.11 squares out) ...
NEAR_CORNER_REACH_SQUARES = 0.13  # ... and what they and the window reach

LASER_SIGMA_M = (
    0.0012  # typical laser line sigma on the floor (only sets smoothing and centroid windows)
)
# How far an arm's offset is pulled when its whole line runs along a blue/white edge: the white
# half saturates under the laser and only the blue half is seen (0.5-1.2 mm measured on the
# hard preset's frames 96, 97 and 115), and the most the laser and the vibrated origin may
# disagree (in their combined sigmas) before the origin is ignored.
LOPSIDED_BIAS_M = 0.0008
FUSE_MAX_SIGMAS = 4.0
FUSE_MIN_RATIO = 2.0  # a laser this many times surer than the origin goes alone


@dataclass(frozen=True)
class RigRegions:
    """Everything precomputed once per rig: the coarse lattice window, the marker view, the laser strips."""

    lattice: FloorWindow
    lattice_mask: np.ndarray | None
    markers: FloorWindow
    arms: FloorWindow  # profiles across the x arm (first half of the rows), then the y arm
    stations_m: np.ndarray  # (rows/2,) station of each profile along its arm
    laser_angles_deg: tuple[float, float]
    laser_curvatures_per_m: tuple[float, float]  # each arm's calibrated bow (rig.yaml laser)
    square_m: float
    vibration: VibrationModel | None
    sheet_grow_m: float  # how far a marker's sheet reaches beyond its ink (masking.py)

    @cached_property
    def windows_box(self) -> PixelBox | None:
        """The raw pixels the lattice window and the arm strips read (not the marker view)."""
        boxes = [b for b in (self.lattice.pixel_box(), self.arms.pixel_box()) if b is not None]
        return functools.reduce(PixelBox.union, boxes) if boxes else None

    @classmethod
    def build(cls, rig: Rig, floor: FloorMap, config: LocalizerConfig) -> RigRegions:
        s = floor.square_size_m
        lattice = square_window(
            rig,
            side_m=config.lattice_window_squares * s,
            m_per_px=config.lattice_m_per_px,
            top_down=False,
        )
        laser = rig.crosshair.mode == "laser"
        mask = lattice_mask(
            lattice,
            laser_half_width_m=0.015 if laser else 0.0,
            laser_reach_m=config.arm_range_m[1] + config.laser_clearance_m,
        )
        markers = square_window(
            rig, side_m=config.marker_view_m, m_per_px=config.marker_m_per_px, top_down=True
        )
        strips = [
            arm_strip(
                rig,
                axis=axis,
                arm_range_m=config.arm_range_m,
                station_step_m=config.station_step_m,
                across_half_m=config.across_half_m,
                across_step_m=config.across_step_m,
            )
            for axis in (0, 1)
        ]
        arms = stack_windows(strips[0][0], strips[1][0])
        section = rig.extra.get("laser")
        calibrated: dict = section if isinstance(section, dict) else {}
        angles = (float(calibrated.get("x_arm_deg", 0.0)), float(calibrated.get("y_arm_deg", 90.0)))
        bows = (
            float(calibrated.get("x_arm_curvature_per_m", 0.0)),
            float(calibrated.get("y_arm_curvature_per_m", 0.0)),
        )
        return cls(
            lattice,
            mask,
            markers,
            arms,
            strips[0][1],
            angles,
            bows,
            s,
            VibrationModel.from_rig(rig),
            _sheet_grow_m(floor),
        )


def _sheet_grow_m(floor: FloorMap) -> float:
    """The widest quiet zone of the floor's markers plus 5 mm (blur, paper margin)."""
    widest = 0.0
    for marker in floor.markers:
        grid = marker_modules(marker)
        dark_rows = np.flatnonzero(grid.any(axis=1))
        quiet = (
            min(int(dark_rows[0]), grid.shape[0] - 1 - int(dark_rows[-1])) if len(dark_rows) else 0
        )
        widest = max(widest, quiet * floor.marker_size_m(marker) / grid.shape[0])
    return widest + 0.005


@dataclass(frozen=True)
class FrameMeasurement:
    """What one frame shows, in its own lattice frame L (see ``lattice.LatticeEstimate``).

    ``centre_lattice``: the crosshair (None if not found); ``crosshair_source``:
    laser | virtual | recent | none; ``heading_lattice_deg``: heading of robot +x
    in L by the configured method (laser arms or chessboard), with
    ``heading_chessboard_deg`` / ``heading_laser_deg`` both kept for analysis;
    ``origin_dark``: lattice square (0, 0) is blue (None: no vote).
    ``cov_lattice`` (2,2): one-sigma covariance of ``centre_lattice`` (squares^2) and
    ``sigma_heading_deg`` of the heading, from the measurement (``uncertainty.py``).
    ``failure``: why nothing was measured (``FAILURES``), "" when measured.
    ``marker_mask``: marker sheets masked in the lattice window (None: none seen).
    ``surface``: how uneven the floor looked to the corners (``uncertainty.Surface``), part of
    ``cov_lattice`` and of the chessboard heading's sigma.
    """

    lattice: LatticeEstimate | None = None
    corners: RefinedCorners | None = None
    homography: LatticeHomography | None = None
    crosshair: CrosshairFit | None = None
    centre_lattice: np.ndarray | None = None
    crosshair_source: str = "none"
    heading_lattice_deg: float | None = None
    heading_chessboard_deg: float | None = None
    heading_laser_deg: float | None = None
    origin_dark: bool | None = None
    cov_lattice: np.ndarray | None = None
    sigma_heading_deg: float | None = None
    surface: Surface = Surface.PLANE
    failure: PoseReason = PoseReason.NONE
    marker_mask: MarkerMask | None = None
    timings_ms: dict[str, float] = field(default_factory=dict)

    @property
    def measured(self) -> bool:
        """A crosshair position and heading in the frame's lattice."""
        return (
            self.centre_lattice is not None
            and self.heading_lattice_deg is not None
            and self.homography is not None
        )


def measure_frame(
    image: np.ndarray,
    rig: Rig,
    regions: RigRegions,
    config: LocalizerConfig,
    *,
    square_m: float,
    fallback_crosshair_px: np.ndarray | None = None,
    readable: PixelBox | None = None,
) -> FrameMeasurement:
    """Lattice + corners + homography + crosshair for one BGR frame (no prior).

    ``readable``: the only pixels of ``image`` that were decoded (None: the whole frame); a
    stage that would read outside raises ``regions.OutsideRegion`` before reading them."""
    timings: dict[str, float] = {}
    if readable is not None and regions.windows_box is not None:
        # a bilinear read one past the frame's last pixel is the border constant either way
        require_inside(readable, regions.windows_box.clipped((image.shape[1], image.shape[0])))
    start = time.perf_counter()
    window = regions.lattice.sample(image)
    red = window[..., 2]
    sheets = marker_mask(
        window, regions.lattice, m_per_px=config.lattice_m_per_px, grow_m=regions.sheet_grow_m
    )
    gradient_mask = (
        regions.lattice_mask if sheets is None else sheets.gradient_weights(regions.lattice_mask)
    )
    estimate = (
        estimate_lattice(red, regions.lattice, square_m=square_m, mask=gradient_mask)
        if _has_contrast(red, regions.lattice.valid, config.saddle_min_contrast)
        else None
    )
    timings["lattice"] = _ms(start)
    if estimate is None:
        return FrameMeasurement(failure=NO_FLOOR, marker_mask=sheets, timings_ms=timings)

    start = time.perf_counter()
    corners, homography = _corners_and_homography(
        image,
        rig,
        estimate,
        config,
        square_m=square_m,
        sheets=sheets,
        window=regions.lattice,
        readable=readable,
    )
    timings["corners"] = _ms(start)
    if homography is None or corners is None:
        return FrameMeasurement(
            lattice=estimate,
            corners=corners,
            failure=NO_LATTICE,
            marker_mask=sheets,
            timings_ms=timings,
        )

    start = time.perf_counter()
    H_lattice_robot = homography.H_lattice_normalized @ rig.require_topdown().H_normalized_robot
    heading_chessboard = _robot_x_angle_in_lattice(H_lattice_robot)
    origin_dark = bool(corners.dark_vote.sum() > 0) if len(corners.dark_vote) else None
    fit = None
    centre = None
    cov_point = None
    source = "none"
    if rig.crosshair.mode == "virtual":
        # the paper's fixed pixel, or (default) that pixel moved by this frame's camera vibration
        point = (
            _vibrated_origin_px(rig, regions, homography, square_m)
            if config.compensate_vibration
            else None
        )
        if point is None and rig.crosshair.expected_px is not None:
            point = np.asarray(rig.crosshair.expected_px, dtype=np.float64)
        if point is not None:
            centre = _lattice_from_px(point, rig, homography)
            source = "virtual"
    else:
        blue, white = _floor_colours(corners)
        fit = _fit_laser(image, regions, config, H_lattice_robot, (blue, white))
        if fit is not None and _plausible(fit.centre_lattice, H_lattice_robot, rig):
            source = "laser"
            centre, cov_point = _with_vibrated_origin(
                fit, rig, regions, homography, config, square_m=square_m
            )
        else:
            fit = None
            if config.crosshair_fallback == "vibration":
                point = _vibrated_origin_px(rig, regions, homography, square_m)
                if point is not None:
                    centre = _lattice_from_px(point, rig, homography)
                    source = "vibration"
            elif config.crosshair_fallback == "recent" and fallback_crosshair_px is not None:
                centre = _lattice_from_px(fallback_crosshair_px, rig, homography)
                source = "recent"
    if centre is not None and not np.isfinite(centre).all():
        centre, source = None, "none"
    heading_laser = fit.heading_lattice_deg if fit is not None else None
    use_laser_heading = uses_laser_heading(config, fit)
    heading = heading_laser if use_laser_heading else heading_chessboard
    cov = sigma_heading = None
    surface = Surface.PLANE
    if centre is not None:
        cov, sigma_heading, surface = _uncertainty(
            corners,
            homography,
            rig,
            fit,
            cov_point,
            centre,
            config,
            square_m=square_m,
            laser_heading=use_laser_heading,
            forward_lattice_deg=heading_chessboard,
        )
    timings["crosshair"] = _ms(start)
    return FrameMeasurement(
        lattice=estimate,
        corners=corners,
        homography=homography,
        crosshair=fit,
        centre_lattice=centre,
        crosshair_source=source,
        heading_lattice_deg=heading,
        heading_chessboard_deg=heading_chessboard,
        heading_laser_deg=heading_laser,
        origin_dark=origin_dark,
        cov_lattice=cov,
        sigma_heading_deg=sigma_heading,
        surface=surface,
        failure=PoseReason.NONE if centre is not None else NO_LASER,
        marker_mask=sheets,
        timings_ms=timings,
    )


def uses_laser_heading(config: LocalizerConfig, fit: CrosshairFit | None) -> bool:
    """The pose's heading is the laser arms' (configured, and the arms were fitted); else the
    chessboard's, whose sigma holds the floor's unevenness."""
    return config.heading_source == "laser" and fit is not None


def _uncertainty(
    corners: RefinedCorners,
    homography: LatticeHomography,
    rig: Rig,
    fit: CrosshairFit | None,
    cov_point: np.ndarray | None,
    centre: np.ndarray,
    config: LocalizerConfig,
    *,
    square_m: float,
    laser_heading: bool,
    forward_lattice_deg: float,
) -> tuple[np.ndarray, float, Surface]:
    """One-sigma covariance of the crosshair (squares^2) and of the heading (deg), and the
    floor's unevenness they hold (``homography_uncertainty``);
    ``cov_point``: that of the crosshair's point before the homography (None: a crosshair
    from the vibration model, recent pixels or a virtual one)."""
    cov_h, sigma_rot, surface = homography_uncertainty(
        corners, homography, rig.camera, centre, forward_lattice_deg=forward_lattice_deg
    )
    if cov_point is None:
        cov_point = np.eye(2) * (config.sigma_virtual_m / square_m) ** 2
    cov = cov_h + cov_point + np.eye(2) * (config.sigma_floor_m / square_m) ** 2
    if laser_heading and fit is not None:
        heading = laser_heading_sigma_deg(fit)
    else:
        heading = float(np.rad2deg(sigma_rot))
    return cov, float(np.hypot(heading, config.sigma_floor_deg)), surface


def _has_contrast(channel: np.ndarray, valid: np.ndarray, min_contrast: float) -> bool:
    """A chessboard in view: blue and white differ by far more than ``min_contrast`` DN in red,
    so the window's spread is large; a blank, dark or covered view has none."""
    _, std = cv2.meanStdDev(channel, mask=valid.astype(np.uint8))
    return bool(std[0, 0] >= 0.25 * min_contrast)


def _ms(start: float) -> float:
    return (time.perf_counter() - start) * 1000.0


def _corners_and_homography(
    image: np.ndarray,
    rig: Rig,
    estimate: LatticeEstimate,
    config: LocalizerConfig,
    *,
    square_m: float,
    sheets: MarkerMask | None,
    window: FloorWindow,
    readable: PixelBox | None,
) -> tuple[RefinedCorners | None, LatticeHomography | None]:
    """Every corner of the window clear of the laser and of marker sheets, from the coarse
    lattice, grown through the local homography (``corners.grow_corners``)."""
    radius = 0.5 * config.lattice_window_squares * square_m
    lattice_idx = estimate.corners_within(radius)
    robot = estimate.robot_from_lattice(lattice_idx)
    clear = _clear_of_laser(robot, rig, config)
    offsets = np.full(len(lattice_idx), QUADRANT_OFFSET)
    if sheets is not None:
        # A corner whose test points (0.21 squares out) could reach a marker's sheet is tested
        # closer in (0.11 squares out); one that even those would reach is not used.
        per_square = square_m / config.lattice_m_per_px
        at = window.window_from_robot(robot)
        near = ~sheets.clear(at, CORNER_REACH_SQUARES * per_square)
        clear &= sheets.clear(at, NEAR_CORNER_REACH_SQUARES * per_square)
        offsets[near] = NEAR_QUADRANT_OFFSET
    lattice_idx, offsets = lattice_idx[clear], offsets[clear]
    if len(lattice_idx) < config.min_corners:
        return None, None
    points = corner_and_quadrant_points(lattice_idx, offsets)
    coarse_px = rig.pixels_from_robot(estimate.robot_from_lattice(points)).reshape(-1, 5, 2)

    refine = refiner(
        image,
        rig.camera,
        window_frac=config.corner_window_frac,
        window_px=config.corner_window_px,
        min_contrast=config.saddle_min_contrast,
        readable=readable,
    )
    corners, homography = grow_corners(
        lattice_idx,
        coarse_px,
        refine,
        rig.camera,
        min_corners=config.min_corners,
        outlier_px=config.corner_outlier_px,
        first_shift_frac=config.corner_max_shift_frac,
        offsets=offsets,
    )
    return corners, homography


def _clear_of_laser(points_m: np.ndarray, rig: Rig, config: LocalizerConfig) -> np.ndarray:
    """Corners not under a laser arm (robot frame, nominal); all of them in virtual mode."""
    if rig.crosshair.mode == "virtual":
        return np.ones(len(points_m), dtype=bool)
    c = config.laser_clearance_m
    reach = config.arm_range_m[1] + c
    x, y = points_m[:, 0], points_m[:, 1]
    under_x_arm = (np.abs(y) < c) & (np.abs(x) < reach)
    under_y_arm = (np.abs(x) < c) & (np.abs(y) < reach)
    return ~(under_x_arm | under_y_arm)


def _vibrated_origin_px(
    rig: Rig, regions: RigRegions, homography: LatticeHomography, square_m: float
) -> np.ndarray | None:
    if regions.vibration is None:
        return None
    return regions.vibration.origin_px(rig, homography.H_normalized_lattice, square_m)


def _with_vibrated_origin(
    fit: CrosshairFit,
    rig: Rig,
    regions: RigRegions,
    homography: LatticeHomography,
    config: LocalizerConfig,
    *,
    square_m: float,
) -> tuple[np.ndarray, np.ndarray]:
    """The laser crosshair (lattice squares) and its covariance before the homography, combined
    with the robot origin's pixel moved by this frame's camera vibration where the vibration
    model is on and agrees (``uncertainty.fuse``).  Where both arms are clean the laser is
    several times surer and the origin hardly counts; where an arm lies along a blue/white
    edge (``LOPSIDED_BIAS_M``) the origin gives the position across it."""
    centre = fit.centre_lattice
    cov = crosshair_covariance(fit, lopsided_bias=LOPSIDED_BIAS_M / square_m)
    sigma_origin = config.sigma_virtual_m / square_m
    if not config.compensate_vibration or np.sqrt(np.linalg.eigvalsh(cov)[-1]) < (
        sigma_origin / FUSE_MIN_RATIO
    ):
        return centre, cov  # the origin would weigh under a fifth: not worth its 0.4 ms
    point = _vibrated_origin_px(rig, regions, homography, square_m)
    if point is None:
        return centre, cov
    origin = _lattice_from_px(point, rig, homography)
    if not np.isfinite(origin).all():
        return centre, cov
    cov_origin = np.eye(2) * sigma_origin**2
    return fuse(centre, cov, origin, cov_origin, max_sigmas=FUSE_MAX_SIGMAS)


def _robot_x_angle_in_lattice(H_lattice_robot: np.ndarray) -> float:
    """Direction of robot +x at the robot origin, in lattice coordinates (deg)."""
    pts = apply_homography(H_lattice_robot, np.array([[-0.01, 0.0], [0.01, 0.0]]))
    d = pts[1] - pts[0]
    return float(np.rad2deg(np.arctan2(d[1], d[0])))


def _lattice_from_px(px: np.ndarray, rig: Rig, homography: LatticeHomography) -> np.ndarray:
    normalized = rig.camera.undistort_normalized(np.asarray(px, dtype=np.float64).reshape(1, 2))
    return apply_homography(homography.H_lattice_normalized, normalized)[0]


def _plausible(centre_lattice: np.ndarray, H_lattice_robot: np.ndarray, rig: Rig) -> bool:
    """The laser centre must be near the robot origin of the nominal calibration (vibration moves it a few mm)."""
    robot = apply_homography(np.linalg.inv(H_lattice_robot), np.asarray(centre_lattice)[None])[0]
    return bool(np.isfinite(robot).all() and np.hypot(*robot) < 0.02)


def _floor_colours(corners: RefinedCorners) -> tuple[np.ndarray, np.ndarray]:
    """This frame's blue and white (BGR): medians of the corners' dark and bright quadrants."""
    if len(corners.lattice) < 3:
        return DEFAULT_FLOOR_BGR
    return np.median(corners.dark_bgr, axis=0), np.median(corners.bright_bgr, axis=0)


def _fit_laser(
    image: np.ndarray,
    regions: RigRegions,
    config: LocalizerConfig,
    H_lattice_robot: np.ndarray,
    floor_bgr: tuple[np.ndarray, np.ndarray],
) -> CrosshairFit | None:
    """Line centres along both arms, down-weighted where the profile is lopsided, then the crosshair fit.

    Lopsided profiles: the line core on marker ink, or straddling a chessboard
    edge (the laser looks different on blue and white, so such a profile is not
    symmetric about the line).  They keep 5 % weight, so that an arm lying
    along an edge still counts.
    """
    strip = regions.arms
    samples = strip.sample(image)
    across, weights, on_ink = line_centres(
        samples,
        strip.valid,
        floor_bgr=floor_bgr,
        across_step_m=config.across_step_m,
        across_half_m=config.across_half_m,
        laser_sigma_m=LASER_SIGMA_M,
        min_snr=config.min_laser_snr,
    )
    n = len(regions.stations_m)
    stations = regions.stations_m
    arms = []
    for axis in (0, 1):
        rows = slice(axis * n, (axis + 1) * n)
        a, w = across[rows], weights[rows].copy()
        # the calibrated bow out: a parabola tangent at the crosshair, towards the arm's left
        # (+y for the x arm, -x for the y arm), so that the arm fits a straight line
        bow = 0.5 * regions.laser_curvatures_per_m[axis] * stations * stations
        if axis == 0:
            points = np.column_stack([stations, a - bow])
            core = np.array([0.0, 2.5 * LASER_SIGMA_M])
        else:
            points = np.column_stack([a + bow, stations])
            core = np.array([2.5 * LASER_SIGMA_M, 0.0])
        ends = np.floor(
            apply_homography(H_lattice_robot, np.vstack([points - core, points + core]))
        )
        straddle = np.any(ends[:n] != ends[n:], axis=1)
        lopsided = straddle | on_ink[rows]
        w[lopsided] *= 0.05
        arms.append(ArmSamples(points, w, stations, lopsided))
    return fit_crosshair(
        arms[0],
        arms[1],
        H_lattice_robot,
        min_stations=config.min_stations,
        max_sigma=config.max_arm_sigma_m / regions.square_m,
        arm_angles_deg=regions.laser_angles_deg,
    )
