"""The world a ``SimConfig`` describes, built once per simulator: the floor as laid, the drive,
the mat, the print, the laser, the lamps and the robot's shadow.

Each builder returns None (or the plain thing) when its faults are off, so the presets
without them build exactly what they always did.  Lengths are in map units where the
print's scale error asks for it (``map_per_m`` = 1 / (1 + print_scale_error), see
``simulator``).
"""

from __future__ import annotations

import numpy as np

from groundgazer.floor import FloorMap, default_floor
from groundgazer.sim.laser import LaserSpec
from groundgazer.sim.layout import hand_printed, layout_floor
from groundgazer.sim.lighting import Lamps, RobotShadow
from groundgazer.sim.mat import MatShape, MatSurface
from groundgazer.sim.presets import SimConfig
from groundgazer.sim.printing import PrintErrors
from groundgazer.sim.shading import PAD_SQUARES, MarkerPrint
from groundgazer.sim.trajectory import (
    DriveLimits,
    Loop,
    make_trajectory,
    make_waypoint_trajectory,
)
from groundgazer.sim.waypoints import feature_waypoints


def laid_floor(cfg: SimConfig, *, seed: int) -> tuple[FloorMap, tuple[MarkerPrint, ...] | None]:
    """The floor map (layout, printed sizes) and where its markers really lie (None: on the map)."""
    floor = cfg.floor if cfg.floor is not None else default_floor()
    if cfg.marker_layout is not None:
        floor = layout_floor(floor, cfg.marker_layout, size=cfg.marker_layout_size)
    if cfg.marker_size_range is None and cfg.marker_turn_deg <= 0 and cfg.marker_offset <= 0:
        return floor, None
    return hand_printed(
        floor,
        size_range=cfg.marker_size_range,
        turn_deg=cfg.marker_turn_deg,
        offset=cfg.marker_offset,
        seed=seed,
    )


def drive(cfg: SimConfig, floor: FloorMap, *, sheet_centres_m: np.ndarray, seed: int) -> Loop:
    """The seeded loop, or with ``drive="features"`` the spline through the hard places along it."""
    limits = DriveLimits(
        cfg.speed_max_mps, cfg.speed_min_mps, cfg.turn_rate_max_dps, cfg.accel_max_mps2
    )
    loop = make_trajectory(floor, limits, margin_m=cfg.edge_margin_m, seed=seed)
    if cfg.drive != "features":
        return loop
    waypoints = feature_waypoints(
        floor, loop, sheet_centres_m=sheet_centres_m, spacing_m=cfg.feature_spacing_m, seed=seed
    )
    return make_waypoint_trajectory(waypoints, limits, frame_period_s=1.0 / cfg.fps, seed=seed)


def mat(
    cfg: SimConfig, floor: FloorMap, trajectory: Loop, map_per_m: float, *, seed: int
) -> MatSurface | None:
    """The mat's height field (None: flat); its fold lies across the drive 2 s in."""
    if cfg.mat_wave_amplitude_m <= 0 and cfg.mat_fold_height_m <= 0:
        return None
    shape = MatShape.random(
        floor,
        amplitude_m=cfg.mat_wave_amplitude_m * map_per_m,
        wavelength_m=cfg.mat_wavelength_m,
        fold_height_m=cfg.mat_fold_height_m * map_per_m,
        fold_sigma_m=cfg.mat_fold_width_m,
        fold_through=trajectory.pose(2.0),
        seed=seed,
    )
    return MatSurface(shape, floor)


def print_errors(cfg: SimConfig, floor: FloorMap, *, seed: int) -> PrintErrors | None:
    """The print's edge errors (None: a perfect print)."""
    if cfg.print_bleed_m <= 0 and cfg.print_edge_error_m <= 0 and cfg.print_edge_rag_m <= 0:
        return None
    return PrintErrors.random(
        floor,
        bleed_m=cfg.print_bleed_m,
        edge_error_m=cfg.print_edge_error_m,
        rag_m=cfg.print_edge_rag_m,
        rag_length_m=cfg.print_edge_rag_length_m,
        pad=PAD_SQUARES,
        seed=seed,
    )


def laser(cfg: SimConfig, map_per_m: float) -> LaserSpec | None:
    """The crosshair's light in map units (None: no laser, a virtual crosshair)."""
    if not cfg.laser:
        return None
    curvature = cfg.laser_curvature_per_m  # 1/length: the other way round
    return LaserSpec(
        cfg.laser_sigma_white_m * map_per_m,
        cfg.laser_sigma_blue_m * map_per_m,
        cfg.laser_arm_m * map_per_m,
        cfg.laser_fade_m * map_per_m,
        arm_deg=(float(cfg.laser_arm_deg[0]), float(cfg.laser_arm_deg[1])),
        curvature_per_m=(curvature[0] / map_per_m, curvature[1] / map_per_m),
        gain=(float(cfg.laser_arm_gain[0]), float(cfg.laser_arm_gain[1])),
        gradient=(float(cfg.laser_gain_gradient[0]), float(cfg.laser_gain_gradient[1])),
    )


def lamps(cfg: SimConfig, floor: FloorMap, *, seed: int) -> Lamps | None:
    """The ceiling lamps a glossy mat mirrors (None: no glare)."""
    if cfg.glare_peak_dn <= 0:
        return None
    return Lamps.over(
        floor,
        spacing_m=cfg.lamp_spacing_m,
        height_m=cfg.lamp_height_m,
        peak_dn=cfg.glare_peak_dn,
        lobe_deg=cfg.glare_lobe_deg,
        seed=seed,
    )


def shadow(cfg: SimConfig) -> RobotShadow | None:
    """The robot's shadow (None: none)."""
    if cfg.shadow_depth <= 0:
        return None
    return RobotShadow(cfg.shadow_box_robot_m, cfg.shadow_depth, cfg.shadow_penumbra_m)
