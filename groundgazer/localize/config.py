"""``LocalizerConfig``: every tunable of the localizer in one frozen dataclass.

Lengths are metres on the floor unless a name says ``_px``; defaults were
measured on the simulator's ``paper`` and ``hard`` presets (docs/localizer.md).
"""

from __future__ import annotations

from dataclasses import dataclass, field

from groundgazer.localize.motion import MotionLimits

HEADING_SOURCES = ("laser", "chessboard")
CROSSHAIR_FALLBACKS = ("vibration", "recent", "predict")


@dataclass(frozen=True)
class LocalizerConfig:
    # --- coarse lattice window (robot frame, nominal calibration), no prior
    lattice_window_squares: float = (
        4.0  # side of the square window around the crosshair, in squares
    )
    lattice_m_per_px: float = 0.004  # sampling of the coarse window
    # --- sub-pixel corners in the raw image
    corner_window_frac: float = 0.08  # cornerSubPix half window = this x local square size in px
    corner_window_px: tuple[int, int] = (4, 20)  # clamp of the half window (wide: motion blur)
    corner_max_shift_frac: float = (
        1.0  # first pass: reject a corner that moved more than this x half window
    )
    saddle_min_contrast: float = 25.0  # red-channel DN between the quadrant colour classes
    laser_clearance_m: float = 0.010  # corners closer than this to a laser arm are not used
    min_corners: int = 6
    corner_outlier_px: float = 0.8  # floor of the robust reprojection-residual threshold
    # --- laser crosshair
    arm_range_m: tuple[float, float] = (
        0.012,
        0.15,
    )  # |distance| of the sampled stations from the centre
    station_step_m: float = 0.0015
    across_half_m: float = (
        0.016  # half width of each station profile (camera vibration moves the lines ~1 cm)
    )
    across_step_m: float = 0.0003
    min_stations: int = 25  # per arm
    min_laser_snr: float = 4.0  # peak / profile noise for a station to count
    max_arm_sigma_m: float = (
        0.0006  # an arm whose line-centre scatter exceeds this is refitted along the other
    )
    heading_source: str = (
        "chessboard"  # chessboard lines vs the calibration (measured best), or the laser arms
    )
    # laser not found: the robot origin's pixel corrected for this frame's camera vibration
    # (vibration.py), the mean of recent crosshair pixels (the paper's), or constant velocity
    crosshair_fallback: str = "vibration"
    compensate_vibration: bool = (
        True  # virtual crosshair: move expected_px with the camera vibration
    )
    recent_crosshair_frames: int = 8
    # --- square identity
    marker_every: int = 10  # frames between marker checks while tracking is certain
    marker_view_m: float = 0.9  # side of the top-down marker-search view
    marker_m_per_px: float = 0.0015
    use_parity: bool = True  # the colour of the crosshair's square must match the square chosen
    # what the robot can do (a rig's ``motion`` section overrides it): bounds the square choice
    motion: MotionLimits = field(default_factory=MotionLimits)
    # --- failures: a prediction is reported (status predicted) for at most this long after
    # the last measured pose, and only while its one-sigma position error stays below the cap
    max_predict_s: float = 1.0
    max_predicted_sigma_m: float = 0.02
    # --- uncertainty (one sigma) of a measured pose: what the statistics of one frame cannot
    # see (print and calibration limits, residual bias), added in quadrature (docs/localizer.md)
    sigma_floor_m: float = 0.000008
    sigma_floor_deg: float = 0.002
    sigma_virtual_m: float = 0.0001  # crosshair from the vibration model / a fixed pixel
    # an uneven floor seen by the corners of recent frames this close counts for this frame too
    # (its corners may miss it: uncertainty.SurfaceMemory); 0 turns that off
    surface_reach_m: float = 0.1

    def __post_init__(self) -> None:
        if self.heading_source not in HEADING_SOURCES:
            raise ValueError(
                f"heading_source: expected one of {HEADING_SOURCES}, got {self.heading_source!r}"
            )
        if self.crosshair_fallback not in CROSSHAIR_FALLBACKS:
            raise ValueError(
                f"crosshair_fallback: expected one of {CROSSHAIR_FALLBACKS}, got {self.crosshair_fallback!r}"
            )
        if self.min_corners < 4:
            raise ValueError(
                f"min_corners: a homography needs at least 4 corners, got {self.min_corners}"
            )
        if not self.max_predict_s >= 0 or not self.max_predicted_sigma_m >= 0:
            raise ValueError(
                f"max_predict_s/max_predicted_sigma_m: expected >= 0, got {self.max_predict_s}, {self.max_predicted_sigma_m}"
            )
        if self.marker_every < 1:
            raise ValueError(f"marker_every: expected >= 1, got {self.marker_every}")
        if not self.surface_reach_m >= 0:
            raise ValueError(f"surface_reach_m: expected >= 0, got {self.surface_reach_m}")
