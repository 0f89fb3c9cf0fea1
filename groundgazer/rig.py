"""The camera on the robot (``rig.yaml``): intrinsics, mount, top-down mapping, crosshair.

Robot frame R: origin at the crosshair centre on the floor (the point whose
position GroundGazer reports), x forward, y left, z up.  The heading theta of
a pose is the angle of R's x axis in W.

Sections (``docs/rig.md`` documents them for users):

``camera``      fixed by DESIGN.md (model, width, height, K, D).
``topdown``     ``H_robot_normalized``: 3x3 homography from undistorted
                normalized camera coordinates (x/z, y/z) to robot floor
                coordinates in metres, written by ``calibrate topdown`` (or
                by the simulator from the true mount); ``px_per_m`` and
                ``size_px`` of the top-down view image (forward is up).
``crosshair``   ``mode`` laser|virtual; ``expected_px``, the raw pixel where
                the crosshair centre appears (search centre; in virtual mode
                the fixed point that is the position); ``search_radius_px``.
``mount``       optional: the camera's place on the robot (the simulator
                writes the truth; calibration does not need it).
Any other section is kept untouched when a command rewrites the file.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from groundgazer.camera import CAMERA_MODELS, CameraModel
from groundgazer.errors import RigError
from groundgazer.geometry import apply_homography
from groundgazer.yamlio import FieldReader, read_yaml_mapping, write_yaml

CROSSHAIR_MODES = ("laser", "virtual")


@dataclass(frozen=True)
class Mount:
    """Camera placement on the robot.

    ``position_robot_m``: camera centre in R.  With all angles zero the optical
    axis points straight down and the image top faces forward; ``tilt_deg``
    turns the axis towards forward, ``yaw_deg`` about R's z, ``roll_deg`` about
    the optical axis.
    """

    position_robot_m: tuple[float, float, float]
    tilt_deg: float = 0.0
    yaw_deg: float = 0.0
    roll_deg: float = 0.0

    def R_robot_camera(self) -> np.ndarray:
        """3x3 rotation taking camera-frame vectors to robot-frame vectors."""
        # Camera axes at zero angles: x_c = -y_r (image right = robot right), y_c = -x_r, z_c = -z_r.
        R0 = np.array([[0.0, -1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
        return _rot_z(self.yaw_deg) @ _rot_y(-self.tilt_deg) @ R0 @ _rot_z(self.roll_deg)

    def T_robot_camera(self) -> np.ndarray:
        """4x4 rigid transform camera -> robot."""
        T = np.eye(4)
        T[:3, :3] = self.R_robot_camera()
        T[:3, 3] = self.position_robot_m
        return T

    def H_normalized_robot(self) -> np.ndarray:
        """Homography from robot floor points (x, y, z=0) to normalized camera coordinates."""
        R_camera_robot = self.R_robot_camera().T
        t = -R_camera_robot @ np.asarray(self.position_robot_m, dtype=np.float64)
        H = np.column_stack([R_camera_robot[:, 0], R_camera_robot[:, 1], t])
        return H / H[2, 2] if abs(H[2, 2]) > 1e-12 else H


def _rot_z(angle_deg: float) -> np.ndarray:
    a = np.deg2rad(angle_deg)
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _rot_y(angle_deg: float) -> np.ndarray:
    a = np.deg2rad(angle_deg)
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


@dataclass(frozen=True)
class TopDown:
    """The calibrated mapping between the undistorted image and the robot's floor frame."""

    H_robot_normalized: np.ndarray
    px_per_m: float = 1800.0
    size_px: tuple[int, int] = (900, 900)

    def __post_init__(self) -> None:
        H = np.asarray(self.H_robot_normalized, dtype=np.float64)
        if H.shape != (3, 3) or not np.all(np.isfinite(H)) or abs(np.linalg.det(H)) < 1e-15:
            raise RigError("topdown.H_robot_normalized: expected an invertible 3x3 matrix")
        object.__setattr__(self, "H_robot_normalized", H)

    @property
    def H_normalized_robot(self) -> np.ndarray:
        return np.linalg.inv(self.H_robot_normalized)

    @property
    def H_topdown_robot(self) -> np.ndarray:
        """Robot floor metres -> top-down view pixels (robot origin at the centre, forward up, left left)."""
        w, h = self.size_px
        s = self.px_per_m
        return np.array([[0.0, -s, (w - 1) / 2], [-s, 0.0, (h - 1) / 2], [0.0, 0.0, 1.0]])

    def robot_from_normalized(self, normalized: np.ndarray) -> np.ndarray:
        return apply_homography(self.H_robot_normalized, normalized)

    def normalized_from_robot(self, points_robot_m: np.ndarray) -> np.ndarray:
        return apply_homography(self.H_normalized_robot, points_robot_m)


@dataclass(frozen=True)
class Crosshair:
    mode: str = "laser"
    expected_px: tuple[float, float] | None = None
    search_radius_px: float = 150.0

    def __post_init__(self) -> None:
        if self.mode not in CROSSHAIR_MODES:
            raise RigError(f"crosshair.mode: expected laser or virtual, got {self.mode!r}")


@dataclass(frozen=True)
class Rig:
    camera: CameraModel
    topdown: TopDown | None = None
    crosshair: Crosshair = field(default_factory=Crosshair)
    mount: Mount | None = None
    extra: dict[str, Any] = field(
        default_factory=dict
    )  # sections this version does not know, kept as is
    source: str = "rig"  # file name for messages

    def require_topdown(self) -> TopDown:
        if self.topdown is None:
            raise RigError(
                f"{self.source}: topdown: missing; run 'groundgazer calibrate topdown' first"
            )
        return self.topdown

    def with_topdown(self, topdown: TopDown) -> Rig:
        return replace(self, topdown=topdown)

    def with_camera(self, camera: CameraModel) -> Rig:
        return replace(self, camera=camera)

    def robot_from_pixels(self, pixels: np.ndarray) -> np.ndarray:
        """Raw pixels -> robot floor coordinates (m) through the nominal calibration, ``(N,2)``."""
        return self.require_topdown().robot_from_normalized(
            self.camera.undistort_normalized(pixels)
        )

    def pixels_from_robot(self, points_robot_m: np.ndarray) -> np.ndarray:
        """Robot floor coordinates (m) -> raw pixels through the nominal calibration, ``(N,2)``."""
        return self.camera.distort_normalized(
            self.require_topdown().normalized_from_robot(points_robot_m)
        )


def rig_from_dict(data: dict, *, where: str = "rig.yaml") -> Rig:
    reader = FieldReader(data, where, RigError)
    cam = reader.section("camera")
    model = cam.string("model", choices=CAMERA_MODELS)
    D = cam.get("D", [])
    if not isinstance(D, list) or not all(
        isinstance(v, int | float) and not isinstance(v, bool) for v in D
    ):
        raise cam.fail("D", f"expected a list of numbers, got {D!r}")
    try:
        camera = CameraModel(
            model=model,
            width=cam.integer("width", positive=True),
            height=cam.integer("height", positive=True),
            K=cam.matrix("K", (3, 3)),
            D=np.asarray(D, dtype=np.float64),
        )
    except RigError as exc:
        raise RigError(f"{where}: {exc}") from None
    topdown = None
    if reader.has("topdown"):
        td = reader.section("topdown")
        size = td.get("size_px", [900, 900])
        if not (
            isinstance(size, list)
            and len(size) == 2
            and all(isinstance(v, int) and v > 0 for v in size)
        ):
            raise td.fail("size_px", f"expected [width, height] positive integers, got {size!r}")
        try:
            topdown = TopDown(
                H_robot_normalized=td.matrix("H_robot_normalized", (3, 3)),
                px_per_m=td.number("px_per_m", 1800.0, positive=True),
                size_px=(int(size[0]), int(size[1])),
            )
        except RigError as exc:
            raise RigError(f"{where}: {exc}") from None
    crosshair = Crosshair()
    if reader.has("crosshair"):
        ch = reader.section("crosshair")
        expected = ch.get("expected_px", None)
        if expected is not None and not (
            isinstance(expected, list)
            and len(expected) == 2
            and all(isinstance(v, int | float) for v in expected)
        ):
            raise ch.fail("expected_px", f"expected [u, v] pixels, got {expected!r}")
        crosshair = Crosshair(
            mode=ch.string("mode", "laser", choices=CROSSHAIR_MODES),
            expected_px=(float(expected[0]), float(expected[1])) if expected is not None else None,
            search_radius_px=ch.number("search_radius_px", 150.0, positive=True),
        )
    mount = None
    if reader.has("mount"):
        mt = reader.section("mount")
        position = mt.matrix("position_robot_m", (3,))
        mount = Mount(
            position_robot_m=(float(position[0]), float(position[1]), float(position[2])),
            tilt_deg=mt.number("tilt_deg", 0.0),
            yaw_deg=mt.number("yaw_deg", 0.0),
            roll_deg=mt.number("roll_deg", 0.0),
        )
    known = {"camera", "topdown", "crosshair", "mount"}
    extra = {k: v for k, v in data.items() if k not in known}
    return Rig(
        camera=camera, topdown=topdown, crosshair=crosshair, mount=mount, extra=extra, source=where
    )


def rig_to_dict(rig: Rig) -> dict:
    data: dict[str, Any] = {"camera": rig.camera.to_dict()}
    if rig.topdown is not None:
        data["topdown"] = {
            "H_robot_normalized": [
                [float(v) for v in row] for row in rig.topdown.H_robot_normalized
            ],
            "px_per_m": float(rig.topdown.px_per_m),
            "size_px": [int(v) for v in rig.topdown.size_px],
        }
    crosshair: dict[str, Any] = {
        "mode": rig.crosshair.mode,
        "search_radius_px": float(rig.crosshair.search_radius_px),
    }
    if rig.crosshair.expected_px is not None:
        crosshair["expected_px"] = [float(v) for v in rig.crosshair.expected_px]
    data["crosshair"] = crosshair
    if rig.mount is not None:
        data["mount"] = {
            "position_robot_m": [float(v) for v in rig.mount.position_robot_m],
            "tilt_deg": float(rig.mount.tilt_deg),
            "yaw_deg": float(rig.mount.yaw_deg),
            "roll_deg": float(rig.mount.roll_deg),
        }
    data.update(rig.extra)
    return data


def load_rig(path: str | Path) -> Rig:
    """Load and validate ``rig.yaml``; raises RigError with a one-line reason naming the field."""
    return rig_from_dict(read_yaml_mapping(path, RigError), where=str(path))


def save_rig(rig: Rig, path: str | Path) -> None:
    write_yaml(path, rig_to_dict(rig))


def topdown_from_mount(
    mount: Mount, *, px_per_m: float = 1800.0, size_px: tuple[int, int] = (900, 900)
) -> TopDown:
    """The exact top-down mapping of a camera whose mount is known (the simulator's truth)."""
    return TopDown(
        H_robot_normalized=np.linalg.inv(mount.H_normalized_robot()),
        px_per_m=px_per_m,
        size_px=size_px,
    )
