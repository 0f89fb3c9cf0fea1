"""Simulator settings: ``SimConfig`` (every parameter in one frozen dataclass) and the presets.

``preset("clean")`` is exact geometry without any realism (tests of exactness),
``preset("paper")`` a drive like the paper's (8.33 frames/s, up to 0.3 m/s,
moderate noise, slight blur, JPEG, mild vibration, occasional occlusion),
``preset("hard")`` close to the sampling limit (half a square per frame) with
strong blur, vibration, noise, uneven light and frequent occlusion.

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

PRESET_NAMES = ("clean", "paper", "hard")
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


def preset(name: str) -> SimConfig:
    """The named preset (``clean``, ``paper`` or ``hard``); SimConfigError naming the valid ones otherwise."""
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
