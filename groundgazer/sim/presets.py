"""Simulator settings: ``SimConfig`` (every parameter in one frozen dataclass) and the presets.

``preset("clean")`` is exact geometry without any realism (tests of exactness),
``preset("paper")`` a drive like the paper's (8.33 frames/s, up to 0.3 m/s,
moderate noise, slight blur, JPEG, mild vibration, occasional occlusion),
``preset("hard")`` close to the sampling limit (half a square per frame) with
strong blur, vibration, noise, uneven light and frequent occlusion,
``preset("real")`` a floor as a lab lays it and a rig as it is built: hand-taped
markers in a dense layout, a drive over and beside them and through lattice
corners, a wavy mat, print errors, an imperfect laser, lamp glare, the robot's
shadow and dust, on top of ``paper``'s camera (docs/simulator.md has each fault
with its magnitude).  ``preset("real-layout")`` is ``clean`` with only ``real``'s
markers and drive: what markers near the crosshair cost, without image faults.

Every fault is a field, off by default, so one can be switched on alone.

Change anything with ``dataclasses.replace(preset("paper"), mount=..., laser=False)``.
Colours are BGR in 8-bit digital numbers (DN) as they appear at the image centre.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np

from groundgazer.camera import CameraModel
from groundgazer.errors import GroundGazerError
from groundgazer.floor import FloorMap
from groundgazer.rig import Mount

PRESET_NAMES = ("clean", "paper", "hard", "real", "real-layout")
PAPER_FPS = 25.0 / 3.0  # 8.33 frames/s, dt = 0.12 s


class SimConfigError(GroundGazerError):
    """A simulator setting or request that cannot be honoured (unknown preset, no frames, bad size)."""


def default_camera() -> CameraModel:
    """The paper-like camera: 1920x1200 OpenCV fisheye, about 190 deg horizontal field of view."""
    return CameraModel(
        model="fisheye",
        width=1920,
        height=1200,
        K=np.array([[570.0, 0.0, 959.5], [0.0, 570.0, 599.5], [0.0, 0.0, 1.0]]),
        D=np.array([0.03, -0.01, 0.002, -0.0005]),
    )


def default_mount() -> Mount:
    """Low mount behind the crosshair, tilted forward: the crosshair lands near the image centre at ~0.55 mm/px."""
    return Mount(position_robot_m=(-0.17, 0.0, 0.22), tilt_deg=33.0)


def pinhole_rig() -> dict:
    """The other lens the tests and benches drive every preset with: ``SimConfig`` overrides
    for a 1920x1200 pinhole camera (~108 deg horizontal field of view, mild barrel distortion)
    mounted 0.25 m up and tilted 25 deg, whose view of the floor is smaller than the fisheye's."""
    camera = CameraModel(
        model="pinhole",
        width=1920,
        height=1200,
        K=np.array([[700.0, 0.0, 959.5], [0.0, 700.0, 599.5], [0.0, 0.0, 1.0]]),
        D=np.array([-0.05, 0.01, 0.0, 0.0, 0.0]),
    )
    return dict(camera=camera, mount=Mount(position_robot_m=(-0.12, 0.0, 0.25), tilt_deg=25.0))


@dataclass(frozen=True, eq=False)
class SimConfig:
    """All simulator parameters.  Lengths in metres, angles in degrees, times in seconds, colours BGR DN."""

    name: str = "custom"
    fps: float = PAPER_FPS

    # --- scene and rig
    camera: CameraModel = field(default_factory=default_camera)
    mount: Mount = field(default_factory=default_mount)
    floor: FloorMap | None = None  # None: default_floor()
    image_size: tuple[int, int] | None = None  # (width, height); None: the camera's own size
    laser: bool = True  # False: no laser drawn, the rig's crosshair is 'virtual'
    crosshair_search_radius_px: float = 150.0

    # --- the drive (a smooth closed loop, heading = direction of travel)
    speed_max_mps: float = 0.30
    speed_min_mps: float = 0.08
    turn_rate_max_dps: float = 30.0
    accel_max_mps2: float = 0.5
    edge_margin_m: float = 1.0  # the crosshair stays this far from the floor's edges

    # --- rendering
    # S: S*S samples per pixel (n-rooks pattern), each at its own time inside the exposure
    supersampling: int = 4
    # motion blur: the robot moves during this time, centred on the frame time
    exposure_s: float = 0.0

    # --- surfaces (appearance at the image centre, before the gain field falls off)
    blue_bgr: tuple[float, float, float] = (170.0, 95.0, 40.0)
    white_bgr: tuple[float, float, float] = (225.0, 225.0, 225.0)
    ink_bgr: tuple[float, float, float] = (38.0, 36.0, 36.0)  # printed marker modules
    # beyond the floor map and above the horizon
    background_bgr: tuple[float, float, float] = (48.0, 48.0, 48.0)
    object_bgr: tuple[float, float, float] = (34.0, 38.0, 46.0)  # shoes and boxes on the floor

    # --- laser crosshair (two lines on the floor along robot x and y through the robot origin)
    laser_sigma_white_m: float = 0.0013  # Gaussian cross-section on white (paper scatters: wider)
    laser_sigma_blue_m: float = 0.0010
    laser_arm_m: float = 0.15  # arm length each side of the centre, fade included
    laser_fade_m: float = 0.05  # the last part of each arm fades out smoothly
    # DN added at a line's core: on white G saturates and the core turns whitish green;
    # on blue the line is darker and shifted to cyan.
    laser_white_bgr: tuple[float, float, float] = (45.0, 170.0, 25.0)
    laser_blue_bgr: tuple[float, float, float] = (25.0, 115.0, 6.0)
    laser_ink_bgr: tuple[float, float, float] = (10.0, 30.0, 4.0)
    speckle_contrast: float = 0.0  # std of the multiplicative speckle along the lines

    # --- sensor and optics
    read_noise_dn: float = 0.0  # std per channel (per photosite with ``bayer``)
    # shot noise: variance = read_noise_dn^2 + shot_noise_dn * signal (DN)
    shot_noise_dn: float = 0.0
    vignetting: float = 0.0  # relative fall-off of the gain at 90 deg off the optical axis
    light_unevenness: float = 0.0  # amplitude of the smooth illumination field (0.1 = +-10 %)
    light_drift_hz: float = 0.05  # how fast the illumination field changes
    jpeg_quality: int | None = None  # None: no JPEG round trip
    lens_blur_px: float = 0.0  # sigma of the lens' Gaussian point spread (px)
    bayer: bool = False  # an RGGB colour filter array, noise per photosite, OpenCV demosaicing

    # --- camera vibration (per frame, camera mount only; the laser is rigid on the body)
    vibration_pitch_deg: float = 0.0  # std of the rotation about robot y
    vibration_roll_deg: float = 0.0  # std of the rotation about robot x
    vibration_height_m: float = 0.0  # std of the camera height change

    # --- occlusion
    floor_objects_per_m: float = 0.0  # dark shoes/boxes lying beside the path, per metre of path
    floor_object_offset_m: tuple[float, float] = (0.3, 0.7)  # their distance from the path
    intruders_per_s: float = 0.0  # dark objects entering from the image border, per second
    intruder_duration_s: tuple[float, float] = (0.8, 2.0)
    # how far intruders reach into the image, as a fraction of its height
    intruder_reach: tuple[float, float] = (0.08, 0.3)
    intruder_deep_fraction: float = 0.0  # fraction of intruders that reach the crosshair

    # --- markers as a lab lays them (layout.py); floor.yaml keeps each nominal square and up_deg
    # None: the floor's own markers; "every_third": one in every third square both ways (blue ones
    # on a white sheet); "white_region": every white square of the floor's middle third
    marker_layout: str | None = None
    marker_layout_size: float = 0.7  # printed edge of the layout's markers (fraction of a square)
    marker_size_range: tuple[float, float] | None = None  # per-marker edge, uniform (fraction)
    marker_turn_deg: float = 0.0  # each sheet turned uniformly in +-this, not in the map
    marker_offset: float = (
        0.0  # sheet centre off by uniform +-this per axis (fraction), not in the map
    )

    # --- the drive: "loop" (a smooth seeded loop) or "features" (waypoints.py: over and beside
    # markers, through lattice corners, along edges; a frame exactly at every waypoint)
    drive: str = "loop"
    feature_spacing_m: float = 0.35  # distance along the loop between two waypoints

    # --- a mat that is not flat (mat.py): three waves that lift it at most this much, a fold
    mat_wave_amplitude_m: float = 0.0
    mat_wavelength_m: tuple[float, float] = (0.3, 0.6)
    mat_fold_height_m: float = 0.0  # a ridge the drive crosses (2 s in), Gaussian profile
    mat_fold_width_m: float = 0.015  # its sigma

    # --- print errors of the mat (printing.py); the map keeps the nominal edges
    print_bleed_m: float = 0.0  # the blue grows by this on every edge
    print_edge_error_m: float = 0.0  # std of each square edge's own offset (clipped at 2.5 std)
    print_edge_rag_m: float = 0.0  # std of the ragged edge's noise along it
    print_edge_rag_length_m: float = 0.0005  # its correlation length
    print_scale_error: float = (
        0.0  # the print is (1 + this) times the map's size (truth in map units)
    )

    # --- laser faults (laser.py); the crosshair centre stays the robot origin
    laser_arm_deg: tuple[float, float] = (0.0, 90.0)  # directions of the x and y arms in R (deg)
    laser_sagitta_m: tuple[float, float] = (0.0, 0.0)  # bow of each arm over laser_sagitta_chord_m
    laser_sagitta_chord_m: float = 0.3  # the chord (centred on the crosshair) the sagitta is over
    laser_arm_gain: tuple[float, float] = (1.0, 1.0)  # brightness of each arm
    laser_gain_gradient: tuple[float, float] = (0.0, 0.0)  # brightness change along each arm

    # --- glare of ceiling lamps on a glossy mat, the robot's shadow (lighting.py)
    glare_peak_dn: float = 0.0  # DN added at the centre of a lamp's reflection; 0: no glare
    glare_lobe_deg: float = 4.0  # angular sigma of the mat's glossy lobe
    lamp_spacing_m: float = 3.0
    lamp_height_m: float = 2.7
    shadow_depth: float = 0.0  # share of the room light the robot's body takes away; 0: none
    shadow_box_robot_m: tuple[float, float, float, float] = (-0.6, -0.05, -0.4, 0.08)  # x0 x1 y0 y1
    shadow_penumbra_m: float = 0.04  # width of its soft edge

    # --- dust and debris fixed on the floor (debris.py)
    dust_per_m2: float = 0.0

    def __post_init__(self) -> None:
        if not self.fps > 0:
            raise SimConfigError(f"fps: expected a positive number, got {self.fps!r}")
        if not isinstance(self.supersampling, int) or not 1 <= self.supersampling <= 6:
            raise SimConfigError(
                f"supersampling: expected an integer 1..6, got {self.supersampling!r}"
            )
        if self.exposure_s < 0 or self.exposure_s >= 1.0 / self.fps:
            raise SimConfigError(
                f"exposure_s: expected 0 <= exposure < 1/fps, got {self.exposure_s!r}"
            )
        if not 0 < self.speed_min_mps <= self.speed_max_mps:
            raise SimConfigError(
                f"speed_min_mps/speed_max_mps: expected 0 < min <= max, got {self.speed_min_mps}, {self.speed_max_mps}"
            )
        if self.jpeg_quality is not None and not 1 <= self.jpeg_quality <= 100:
            raise SimConfigError(
                f"jpeg_quality: expected 1..100 or None, got {self.jpeg_quality!r}"
            )
        if self.image_size is not None and (len(self.image_size) != 2 or min(self.image_size) <= 0):
            raise SimConfigError(
                f"image_size: expected (width, height) positive, got {self.image_size!r}"
            )
        if self.lens_blur_px < 0:
            raise SimConfigError(f"lens_blur_px: expected >= 0, got {self.lens_blur_px!r}")
        if self.laser_arm_m <= self.laser_fade_m or self.laser_fade_m < 0:
            raise SimConfigError("laser_arm_m/laser_fade_m: expected arm > fade >= 0")
        self._check_faults()

    def _check_faults(self) -> None:
        from groundgazer.sim.layout import MARKER_LAYOUTS

        if self.marker_layout is not None and self.marker_layout not in MARKER_LAYOUTS:
            raise SimConfigError(
                f"marker_layout: expected None or one of {', '.join(MARKER_LAYOUTS)}, got {self.marker_layout!r}"
            )
        if not 0 < self.marker_layout_size <= 1:
            raise SimConfigError(
                f"marker_layout_size: expected a fraction of a square in (0, 1], got {self.marker_layout_size!r}"
            )
        if self.marker_size_range is not None and not (
            0 < self.marker_size_range[0] <= self.marker_size_range[1] <= 1
        ):
            raise SimConfigError(
                f"marker_size_range: expected 0 < low <= high <= 1 (fractions of a square), got {self.marker_size_range!r}"
            )
        if not 0 <= self.marker_offset < 0.5 or not 0 <= self.marker_turn_deg <= 45:
            raise SimConfigError(
                "marker_offset/marker_turn_deg: expected 0 <= offset < 0.5 squares, 0 <= turn <= 45 deg, "
                f"got {self.marker_offset!r}, {self.marker_turn_deg!r}"
            )
        if self.drive not in ("loop", "features"):
            raise SimConfigError(f"drive: expected loop or features, got {self.drive!r}")
        if not self.feature_spacing_m > 0:
            raise SimConfigError(
                f"feature_spacing_m: expected a positive length, got {self.feature_spacing_m!r}"
            )
        lengths = (self.mat_wave_amplitude_m, self.mat_fold_height_m, self.print_bleed_m)
        if min(lengths) < 0 or self.print_edge_error_m < 0 or self.print_edge_rag_m < 0:
            raise SimConfigError("mat and print magnitudes: expected lengths >= 0")
        if not 0 < self.mat_wavelength_m[0] <= self.mat_wavelength_m[1]:
            raise SimConfigError(
                f"mat_wavelength_m: expected 0 < low <= high, got {self.mat_wavelength_m!r}"
            )
        if self.mat_fold_width_m <= 0 or self.print_edge_rag_length_m <= 0:
            raise SimConfigError("mat_fold_width_m/print_edge_rag_length_m: expected > 0")
        if not -0.05 < self.print_scale_error < 0.05:
            raise SimConfigError(
                f"print_scale_error: expected a small fraction (|e| < 0.05), got {self.print_scale_error!r}"
            )
        if self.laser_sagitta_chord_m <= 0 or min(self.laser_arm_gain) < 0:
            raise SimConfigError(
                "laser_sagitta_chord_m: expected > 0; laser_arm_gain: expected >= 0"
            )
        if max(abs(g) for g in self.laser_gain_gradient) >= 1:
            raise SimConfigError(
                f"laser_gain_gradient: expected |g| < 1 (the arm's brightness stays positive), got {self.laser_gain_gradient!r}"
            )
        if not 0 <= self.shadow_depth < 1 or self.glare_peak_dn < 0 or self.dust_per_m2 < 0:
            raise SimConfigError(
                "shadow_depth: expected 0 <= depth < 1; glare_peak_dn, dust_per_m2: expected >= 0"
            )
        if self.glare_lobe_deg <= 0 or self.lamp_spacing_m <= 0 or self.lamp_height_m <= 0:
            raise SimConfigError("glare_lobe_deg/lamp_spacing_m/lamp_height_m: expected > 0")

    @property
    def laser_curvature_per_m(self) -> tuple[float, float]:
        """Each arm's curvature (1/m) from its sagitta over the chord: 8 S / L^2."""
        chord = self.laser_sagitta_chord_m
        return (
            8.0 * self.laser_sagitta_m[0] / chord**2,
            8.0 * self.laser_sagitta_m[1] / chord**2,
        )


_PRESETS: dict[str, dict] = {
    "clean": dict(supersampling=4),
    "paper": dict(
        supersampling=3,
        exposure_s=0.004,
        read_noise_dn=1.5,
        shot_noise_dn=0.04,
        vignetting=0.25,
        light_unevenness=0.06,
        jpeg_quality=88,
        lens_blur_px=0.5,
        bayer=True,
        speckle_contrast=0.3,
        vibration_pitch_deg=0.12,
        vibration_roll_deg=0.12,
        vibration_height_m=0.001,
        floor_objects_per_m=0.25,
        floor_object_offset_m=(0.3, 0.7),
        intruders_per_s=0.05,
        intruder_reach=(0.06, 0.22),
    ),
    "hard": dict(
        supersampling=4,
        exposure_s=0.010,
        speed_max_mps=0.66,  # 0.95 x half a square per frame at 8.33 frames/s
        speed_min_mps=0.15,
        turn_rate_max_dps=60.0,
        accel_max_mps2=1.0,
        read_noise_dn=3.0,
        shot_noise_dn=0.12,
        vignetting=0.4,
        light_unevenness=0.18,
        light_drift_hz=0.1,
        jpeg_quality=80,
        lens_blur_px=0.8,
        bayer=True,
        speckle_contrast=0.5,
        vibration_pitch_deg=0.35,
        vibration_roll_deg=0.35,
        vibration_height_m=0.0025,
        floor_objects_per_m=1.0,
        floor_object_offset_m=(0.12, 0.5),
        intruders_per_s=0.3,
        intruder_reach=(0.1, 0.42),
        intruder_deep_fraction=0.08,
    ),
}
# What a lab's floor and rig are like (docs/simulator.md gives the reasons for each number).
_REAL_LAYOUT = dict(
    marker_layout="every_third",
    marker_size_range=(0.6, 1.0),
    marker_turn_deg=3.0,
    marker_offset=0.1,
    drive="features",
    turn_rate_max_dps=90.0,
)
_REAL_FAULTS = dict(
    mat_wave_amplitude_m=0.0015,
    mat_wavelength_m=(0.3, 0.6),
    mat_fold_height_m=0.0015,
    mat_fold_width_m=0.015,
    print_bleed_m=0.00015,
    print_edge_error_m=0.00005,
    print_edge_rag_m=0.0001,
    print_edge_rag_length_m=0.0005,
    print_scale_error=0.001,
    laser_arm_deg=(0.2, 90.7),
    laser_sagitta_m=(0.00035, 0.0003),
    laser_sagitta_chord_m=0.3,
    laser_arm_gain=(1.0, 0.6),
    laser_gain_gradient=(0.25, -0.2),
    glare_peak_dn=320.0,
    glare_lobe_deg=4.0,
    shadow_depth=0.4,
    dust_per_m2=4.0,
)
_PRESETS["real"] = {**_PRESETS["paper"], **_REAL_LAYOUT, **_REAL_FAULTS}
_PRESETS["real-layout"] = {**_PRESETS["clean"], **_REAL_LAYOUT}


def preset(name: str) -> SimConfig:
    """The named preset (``PRESET_NAMES``); SimConfigError naming the valid ones otherwise."""
    if name not in _PRESETS:
        raise SimConfigError(f"unknown preset {name!r}; expected one of {', '.join(PRESET_NAMES)}")
    return SimConfig(name=name, **_PRESETS[name])


def resolved_camera(cfg: SimConfig) -> CameraModel:
    """The camera at ``cfg.image_size`` (scaled from ``cfg.camera``, same lens)."""
    camera = cfg.camera
    if cfg.image_size is None or tuple(cfg.image_size) == camera.size:
        return camera
    width, height = (int(v) for v in cfg.image_size)
    factor = width / camera.width
    if abs(camera.height * factor - height) > 0.5:
        raise SimConfigError(
            f"image_size: {width}x{height} does not have the camera's aspect ratio ({camera.width}x{camera.height})"
        )
    return camera.scaled(factor)


def with_overrides(cfg: SimConfig, **changes) -> SimConfig:
    """``dataclasses.replace`` with a one-line error for unknown field names."""
    known = {f.name for f in dataclasses.fields(SimConfig)}
    unknown = sorted(set(changes) - known)
    if unknown:
        raise SimConfigError(f"unknown SimConfig field(s): {', '.join(unknown)}")
    return dataclasses.replace(cfg, **changes)
