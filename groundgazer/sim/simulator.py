"""``Simulator``: frames of a seeded drive over the floor, with exact ground truth.

Frame k is taken at t = k / fps (the centre of its exposure).  Its truth is the
robot pose T_world_robot at that time; the camera sits on the robot through the
mount, jittered per frame by vibration (camera only: the laser is rigid on the
body).  ``render(k)`` is a pure function of (config, seed, k): frames can be
rendered in any order and from several threads at once.

Everything is rendered in map units (W, the floor map's metres).  A print
``print_scale_error`` too large is, seen in map units, a camera that much closer
to the floor: the mount's position (and the laser's widths, the mat's heights)
are divided by 1 + error, which gives exactly the image of the larger print (a
scene scaled about any point projects to the same image), so the truth stays
the pose in map coordinates, which is what a localizer on that print measures.
rig.yaml keeps the physical mount.
"""

from __future__ import annotations

import logging
import math
import threading
from dataclasses import dataclass

import numpy as np

from groundgazer.camera import CameraModel
from groundgazer.floor import FloorMap
from groundgazer.poses import Pose, PoseStatus
from groundgazer.rig import Crosshair, Mount, Rig, topdown_from_mount
from groundgazer.sim import effects, scene
from groundgazer.sim.debris import draw_debris, scatter_debris
from groundgazer.sim.layout import printed_corners_m
from groundgazer.sim.lighting import CoarseRays
from groundgazer.sim.mat import MatSurface, PaddedHeights
from groundgazer.sim.occlusion import floor_objects_along, intruder_coverage, intruders_for
from groundgazer.sim.presets import SimConfig, SimConfigError, resolved_camera
from groundgazer.sim.rays import ExposureSamples
from groundgazer.sim.render import FloorRender, FloorRenderer, FloorView
from groundgazer.sim.shading import PAD_SQUARES, FloorShader, MarkerPrint, SurfaceCodes
from groundgazer.sim.trajectory import Loop

log = logging.getLogger(__name__)


@dataclass(frozen=True, eq=False)
class FrameTruth:
    """Everything true about one frame.

    ``pose``: the robot pose (crosshair centre, heading); ``crosshair_px`` (2,):
    the raw pixel where the laser centre (robot origin) appears; ``T_world_camera``
    (4, 4): camera -> world with this frame's vibration; ``camera``: the intrinsics.
    Unpacks as ``pose, crosshair_px, T_world_camera, camera``.
    """

    pose: Pose
    crosshair_px: np.ndarray
    T_world_camera: np.ndarray
    camera: CameraModel
    mat: MatSurface | None = None  # None: the floor is the plane z = 0

    def __post_init__(self) -> None:
        crosshair = np.asarray(self.crosshair_px, dtype=np.float64)
        T = np.asarray(self.T_world_camera, dtype=np.float64)
        if crosshair.shape != (2,):
            raise ValueError(f"crosshair_px: expected shape (2,), got {crosshair.shape}")
        if T.shape != (4, 4):
            raise ValueError(f"T_world_camera: expected shape (4, 4), got {T.shape}")
        object.__setattr__(self, "crosshair_px", crosshair)
        object.__setattr__(self, "T_world_camera", T)

    def __iter__(self):
        return iter((self.pose, self.crosshair_px, self.T_world_camera, self.camera))

    def camera_over_robot(self) -> tuple[float, float]:
        """This frame's camera height above the robot's floor point (m) and its tilt from
        straight down (deg), vibration and body tilt included (the rig's mount has neither)."""
        pose = self.pose
        assert pose.theta_deg is not None and pose.x_m is not None and pose.y_m is not None
        a = np.deg2rad(pose.theta_deg)
        T_world_robot = np.eye(4)
        T_world_robot[:2, :2] = [[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]]
        T_world_robot[:2, 3] = (pose.x_m, pose.y_m)
        T_robot_camera = np.linalg.inv(T_world_robot) @ self.T_world_camera
        return float(T_robot_camera[2, 3]), float(np.rad2deg(np.arccos(-T_robot_camera[2, 2])))

    def project_world(self, points_world_m: np.ndarray) -> np.ndarray:
        """World points ``(N, 3)`` (or floor points ``(N, 2)``, on the mat: z = its height, 0 when
        flat) -> raw pixels ``(N, 2)`` in this frame."""
        points = np.asarray(points_world_m, dtype=np.float64)
        if points.ndim == 1:
            points = points[None]
        if points.shape[1] == 2:
            if self.mat is not None:
                points = self.mat.floor_points(points)
            else:
                points = np.hstack([points, np.zeros((len(points), 1))])
        R, c = self.T_world_camera[:3, :3], self.T_world_camera[:3, 3]
        return self.camera.project((points - c) @ R)


class Simulator:
    """A simulated drive of ``frames`` frames; see the module docstring.

    Construction is cheap (the camera's rays are computed on the first render
    and shared between simulators with the same camera).
    """

    def __init__(self, cfg: SimConfig, *, seed: int = 0, frames: int = 200) -> None:
        if not isinstance(frames, int | np.integer) or frames <= 0:
            raise SimConfigError(f"frames: expected a positive integer, got {frames!r}")
        if not isinstance(seed, int | np.integer) or seed < 0:
            raise SimConfigError(f"seed: expected a non-negative integer, got {seed!r}")
        self.cfg = cfg
        self.seed = int(seed)
        self.frames = int(frames)
        self.floor: FloorMap
        self.marker_prints: tuple[MarkerPrint, ...] | None
        self.floor, self.marker_prints = scene.laid_floor(cfg, seed=self.seed)
        self.camera: CameraModel = resolved_camera(cfg)
        self.mount: Mount = cfg.mount
        self.fps = float(cfg.fps)
        # Map units per physical metre: a print (1 + e) too large brings the camera closer.
        self._map_per_m = 1.0 / (1.0 + cfg.print_scale_error)
        self.trajectory: Loop = scene.drive(
            cfg, self.floor, sheet_centres_m=self.marker_sheet_centres_m(), seed=self.seed
        )
        self.mat = scene.mat(cfg, self.floor, self.trajectory, self._map_per_m, seed=self.seed)
        self.objects = floor_objects_along(
            self.trajectory,
            per_m=cfg.floor_objects_per_m,
            offset_m=cfg.floor_object_offset_m,
            seed=self.seed,
        )
        self.intruders = intruders_for(
            self.frames / self.fps,
            per_s=cfg.intruders_per_s,
            duration_range_s=cfg.intruder_duration_s,
            reach=cfg.intruder_reach,
            deep_fraction=cfg.intruder_deep_fraction,
            seed=self.seed,
        )
        surface = SurfaceCodes(cfg.supersampling**2)
        self._samples = ExposureSamples.stratified(cfg.supersampling, cfg.exposure_s)
        printing = scene.print_errors(cfg, self.floor, seed=self.seed)
        shader = FloorShader(self.floor, surface, prints=self.marker_prints, printing=printing)
        self._renderer = FloorRenderer(self.camera, shader, self._samples)
        self._colour_table = surface.colour_table(
            {
                "blue": cfg.blue_bgr,
                "white": cfg.white_bgr,
                "ink": cfg.ink_bgr,
                "background": cfg.background_bgr,
                "object": cfg.object_bgr,
            }
        )
        self._laser_colours = effects.laser_colours(cfg)
        self._laser = scene.laser(cfg, self._map_per_m)
        self.lamps = scene.lamps(cfg, self.floor, seed=self.seed)
        self.shadow = scene.shadow(cfg)
        self.debris = scatter_debris(self.floor, per_m2=cfg.dust_per_m2, seed=self.seed)
        self._vignetting: np.ndarray | None = None
        self._coarse_rays: CoarseRays | None = None
        self._padded_heights: PaddedHeights | None = None
        self._lock = threading.Lock()
        self.rig = self._true_rig()

    # --------------------------------------------------------------- the floor as laid
    def marker_corners_m(self, index: int) -> np.ndarray:
        """Where marker ``index``'s printed sheet really lies: its corners in W (4, 2), top-left first."""
        marker = self.floor.markers[index]
        placed = self.marker_prints[index] if self.marker_prints is not None else MarkerPrint()
        return printed_corners_m(self.floor, marker, placed)

    def marker_sheet_centres_m(self) -> np.ndarray:
        """The centres of the printed sheets in W, (M, 2)."""
        return np.array(
            [self.marker_corners_m(k).mean(axis=0) for k in range(len(self.floor.markers))]
        ).reshape(-1, 2)

    # --------------------------------------------------------------- truth
    def __len__(self) -> int:
        return self.frames

    def _check(self, k: int) -> int:
        if not isinstance(k, int | np.integer) or not 0 <= k < self.frames:
            raise IndexError(f"frame {k!r} out of range 0..{self.frames - 1}")
        return int(k)

    def truth(self, k: int) -> Pose:
        """Ground truth of frame k: the robot pose at t = k / fps, status MEASURED."""
        k = self._check(k)
        t = k / self.fps
        x, y, theta = self.trajectory.pose(t)
        return Pose(
            frame=k,
            t=t,
            x_m=x,
            y_m=y,
            theta_deg=theta,
            status=PoseStatus.MEASURED,
            anchored=True,
            square=self.floor.square_of(np.array([x, y])),
        )

    def render_truth(self, k: int) -> FrameTruth:
        """Pose, true crosshair pixel and camera pose (with vibration) of frame k."""
        pose = self.truth(k)
        T_world_camera = _T_world_robot(*self.trajectory.pose(pose.t)) @ self._T_robot_camera(
            pose.frame
        )
        R, c = T_world_camera[:3, :3], T_world_camera[:3, 3]
        # The crosshair centre: the vertical laser planes meet the mat above the robot origin.
        origin = np.array([[pose.x_m, pose.y_m, 0.0]])
        if self.mat is not None:
            origin = self.mat.floor_points(origin[:, :2])
        crosshair = self.camera.project((origin - c) @ R)[0]
        return FrameTruth(
            pose=pose,
            crosshair_px=crosshair,
            T_world_camera=T_world_camera,
            camera=self.camera,
            mat=self.mat,
        )

    def _T_robot_camera(self, k: int) -> np.ndarray:
        """The mount with frame k's vibration: pitch about robot y, roll about robot x, height change."""
        T = self.mount.T_robot_camera()
        cfg = self.cfg
        if (
            cfg.vibration_pitch_deg <= 0
            and cfg.vibration_roll_deg <= 0
            and cfg.vibration_height_m <= 0
        ):
            T[:3, 3] *= self._map_per_m
            return T
        rng = np.random.default_rng([self.seed, int(k), 0x51B])
        pitch, roll, dz = np.clip(rng.standard_normal(3), -2.5, 2.5) * [
            cfg.vibration_pitch_deg,
            cfg.vibration_roll_deg,
            cfg.vibration_height_m,
        ]
        T = T.copy()
        T[:3, :3] = _rot_x(roll) @ _rot_y(pitch) @ T[:3, :3]
        T[2, 3] += dz
        if self._map_per_m != 1.0:
            T[:3, 3] *= self._map_per_m
        return T

    def _true_rig(self) -> Rig:
        R, c = (
            self.mount.R_robot_camera(),
            np.asarray(self.mount.position_robot_m, dtype=np.float64),
        )
        expected = self.camera.project(((np.zeros(3) - c) @ R)[None])[0]
        width, height = self.camera.size
        in_view = (
            np.all(np.isfinite(expected)) and 0 <= expected[0] < width and 0 <= expected[1] < height
        )
        if not in_view:
            raise SimConfigError(
                "mount: the robot origin (crosshair centre) is not in the camera's view "
                f"(it projects to {np.round(expected, 1).tolist()} in a {width}x{height} image)"
            )
        crosshair = Crosshair(
            mode="laser" if self.cfg.laser else "virtual",
            expected_px=(float(expected[0]), float(expected[1])),
            search_radius_px=self.cfg.crosshair_search_radius_px,
        )
        extra: dict = {"motion": self._declared_motion()}
        bows = self.cfg.laser_curvature_per_m
        if self.cfg.laser and (tuple(self.cfg.laser_arm_deg) != (0.0, 90.0) or any(bows)):
            # What ``calibrate topdown`` measures on this rig: the arms' directions in R, their bows.
            extra["laser"] = {
                "x_arm_deg": float(self.cfg.laser_arm_deg[0]),
                "y_arm_deg": float(self.cfg.laser_arm_deg[1]),
                "x_arm_curvature_per_m": float(bows[0]),
                "y_arm_curvature_per_m": float(bows[1]),
            }
        return Rig(
            camera=self.camera,
            topdown=topdown_from_mount(self.mount),
            crosshair=crosshair,
            mount=self.mount,
            extra=extra,
            source="simulator",
        )

    def _declared_motion(self) -> dict[str, float]:
        """The simulated robot's ``motion`` section (what the localizer may assume it can do):
        the drive's own maxima over a loop, with a margin (25 %; 50 % for the turn acceleration,
        a second derivative of the path table)."""
        step = 0.02
        t = np.arange(0.0, self.trajectory.loop_time_s, step)
        poses = np.array([self.trajectory.pose(float(x)) for x in t])
        velocity = np.gradient(poses[:, :2], step, axis=0)
        accel = np.gradient(velocity, step, axis=0)
        omega = np.gradient(np.rad2deg(np.unwrap(np.deg2rad(poses[:, 2]))), step)
        alpha = np.gradient(omega, step)
        return {
            "max_speed_mps": round(1.25 * float(np.hypot(*velocity.T).max()) + 0.01, 3),
            "max_accel_mps2": round(1.25 * float(np.hypot(*accel.T).max()) + 0.05, 3),
            "max_turn_rate_dps": round(1.25 * float(np.abs(omega).max()) + 1.0, 1),
            "max_turn_accel_dps2": round(1.5 * float(np.abs(alpha).max()) + 5.0, 1),
        }

    # --------------------------------------------------------------- frames
    def render(self, k: int) -> np.ndarray:
        """Frame k: ``(H, W, 3)`` uint8 BGR with all of the preset's effects (JPEG round trip included)."""
        truth = self.render_truth(k)
        rng = np.random.default_rng([self.seed, truth.pose.frame, 0xF7A])
        floor = self._renderer.render(
            self.floor_view(truth),
            laser=self._laser,
            objects=self.objects,
            jitter_offset=float(rng.uniform()),
        )
        image = self._light_at_the_sensor(floor, truth, rng)
        return self._camera_pipeline(image, rng)

    def _light_at_the_sensor(
        self, floor: FloorRender, truth: FrameTruth, rng: np.random.Generator
    ) -> np.ndarray:
        """Surface colours (and dust) under the room light and the robot's shadow, plus glare,
        laser and intruders, through the lens: float BGR."""
        cfg = self.cfg
        size = self.camera.size
        t = truth.pose.t
        image = self._colour_table.take(floor.code_sums.astype(np.int64), axis=0)  # (H, W, 3)
        if self.debris:
            draw_debris(
                image,
                self.debris,
                truth.project_world,
                near_m=np.array([truth.pose.x_m, truth.pose.y_m]),
            )
        light = effects.illumination_field(
            size, amplitude=cfg.light_unevenness, drift_hz=cfg.light_drift_hz, t=t, seed=self.seed
        )
        vignetting = self._vignetting_field()
        # Room light and lens fall-off act on the floor; the laser only sees the lens.
        if light is not None and vignetting is not None:
            gain = light * vignetting
        else:
            gain = light if light is not None else vignetting
        shade = self._shadow(truth)
        if shade is not None:
            gain = shade if gain is None else gain * shade
        if gain is not None:
            image *= gain[..., None]
        glare = self._glare(truth)
        if glare is not None:
            if vignetting is not None:
                glare *= vignetting
            image += glare[..., None]
        if floor.laser_index.size:
            speckle = effects.speckle_factors(floor.laser_index, size, cfg.speckle_contrast, rng)
            if vignetting is not None:
                speckle *= vignetting.reshape(-1)[floor.laser_index]
            added = (floor.laser_light @ self._laser_colours) * speckle[:, None]
            image.reshape(-1, 3)[floor.laser_index] += added
        intruding = intruder_coverage(self.intruders, t, size)
        if intruding is not None:
            effects.blend_intruders(image, intruding[0], gain, shade=intruding[1])
        return effects.lens_blur(image, cfg.lens_blur_px)

    def _camera_pipeline(self, image: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Sensor (colour filter array, noise), demosaicing, 8 bits and JPEG: uint8 BGR."""
        cfg = self.cfg
        if cfg.bayer:
            raw = effects.mosaic_rggb(image)
            effects.add_sensor_noise(
                raw, read_dn=cfg.read_noise_dn, shot_dn=cfg.shot_noise_dn, rng=rng
            )
            frame = effects.demosaic(effects.to_uint8(raw))
        else:
            effects.add_sensor_noise(
                image, read_dn=cfg.read_noise_dn, shot_dn=cfg.shot_noise_dn, rng=rng
            )
            frame = effects.to_uint8(image)
        if cfg.jpeg_quality is not None:
            frame = effects.jpeg_round_trip(frame, cfg.jpeg_quality)
        return frame

    def floor_view(self, truth: FrameTruth) -> FloorView:
        """The geometry the renderer needs for a frame: camera pose, robot pose and velocity."""
        x, y, theta_deg = self.trajectory.pose(truth.pose.t)
        vx, vy, omega_dps = self.trajectory.velocity(truth.pose.t)
        return FloorView(
            R_world_camera=truth.T_world_camera[:3, :3],
            camera_position_m=truth.T_world_camera[:3, 3],
            robot_xy_m=np.array([x, y]),
            theta_rad=math.radians(theta_deg),
            velocity=(vx, vy, math.radians(omega_dps)),
            square_size_m=self.floor.square_size_m,
            mat=self._mat_reader(),
        )

    def _mat_reader(self) -> PaddedHeights | None:
        if self.mat is None:
            return None
        with self._lock:
            if self._padded_heights is None:
                self._padded_heights = self.mat.padded_reader(self.floor.square_size_m, PAD_SQUARES)
        return self._padded_heights

    def _coarse(self) -> CoarseRays:
        with self._lock:
            if self._coarse_rays is None:
                self._coarse_rays = CoarseRays.of(self.camera)
        return self._coarse_rays

    def _shadow(self, truth: FrameTruth) -> np.ndarray | None:
        if self.shadow is None:
            return None
        x, y, theta_deg = self.trajectory.pose(truth.pose.t)
        return self.shadow.factor(
            self._coarse(),
            truth.T_world_camera[:3, :3],
            truth.T_world_camera[:3, 3],
            np.array([x, y]),
            math.radians(theta_deg),
        )

    def _glare(self, truth: FrameTruth) -> np.ndarray | None:
        if self.lamps is None:
            return None
        return self.lamps.glare(
            self._coarse(),
            truth.T_world_camera[:3, :3],
            truth.T_world_camera[:3, 3],
            self.mat.shape if self.mat is not None else None,
        )

    def _vignetting_field(self) -> np.ndarray | None:
        if self.cfg.vignetting <= 0:
            return None
        with self._lock:
            if self._vignetting is None:
                self._vignetting = effects.vignetting_field(
                    self._renderer.rays.cos_off_axis, self.cfg.vignetting
                )
        return self._vignetting


def _T_world_robot(x_m: float, y_m: float, theta_deg: float) -> np.ndarray:
    T = np.eye(4)
    a = math.radians(theta_deg)
    T[:2, :2] = [[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]]
    T[0, 3], T[1, 3] = x_m, y_m
    return T


def _rot_x(angle_deg: float) -> np.ndarray:
    a = math.radians(angle_deg)
    c, s = math.cos(a), math.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def _rot_y(angle_deg: float) -> np.ndarray:
    a = math.radians(angle_deg)
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])
