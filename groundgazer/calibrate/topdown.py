"""Top-down calibration: the robot frame's place in the image, from frames taken at heading 90 deg.

Writes ``topdown.H_robot_normalized`` (undistorted normalized camera coordinates
-> robot floor metres; robot origin = the crosshair centre, robot +x = world +y
at heading 90 deg, robot +y = world -x), ``crosshair.expected_px`` and, for a
laser rig, the measured directions of the laser arms in the robot frame
(section ``laser``: ``x_arm_deg``, ``y_arm_deg``; ideally 0 and 90).

How (the paper maps the four corners of the crosshair's square by hand,
section "Image transformation"; here the frame itself is enough):

1. laser mode: find the crosshair roughly (the laser signal of
   ``localize.crosshair`` over the whole frame, two RANSAC lines near its
   centre); virtual mode: the given pixel;
2. find the crosshair's square: chessboard saddle points (Hessian determinant at
   a scale where QR modules blur away), the smallest valid quadrilateral of
   them that contains the crosshair; or the four corners given by hand (steps 1
   and 2: ``crosshair_square``);
3. grow: a homography from those four corners predicts the neighbours, which are
   refined with cornerSubPix and refitted (two rings: ~25 corners);
4. provisional robot frame (origin at the rough crosshair, x along the grid
   direction that points forward: a decoded marker's top edge -- markers face
   world +y = forward at heading 90 -- or else image up), then the localizer's
   own measurement gives the precise crosshair; the final frame puts the origin
   there.  Step 4 runs twice.
5. every quantity measured gets a one-sigma uncertainty (``measure_topdown``), and
   ``topdown_frames.combine_frames`` writes what is certain enough: of one frame
   (``calibrate_topdown``) or of several at different spots, combined, frames that
   disagree left out (``calibrate_topdown_frames``).
"""

from __future__ import annotations

import logging
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace

import cv2
import numpy as np

from groundgazer.calibrate.crosshair_square import (
    clipped_glare,
    find_crosshair_square,
    find_laser_seed,
    order_square,
    refine_given_corners,
    square_contains,
)
from groundgazer.calibrate.laser_arms import FreeArms, fit_free_arms
from groundgazer.calibrate.topdown_frames import (
    Measured,
    camera_bearing_deg,
    camera_over_floor,
    combine_frames,
    floor_sigmas,
    jackknife_sigma,
)
from groundgazer.camera import CameraModel
from groundgazer.errors import CalibrationError
from groundgazer.floor import FloorMap
from groundgazer.geometry import apply_homography
from groundgazer.localize.config import LocalizerConfig
from groundgazer.localize.corners import corner_and_quadrant_points, grow_corners, refiner
from groundgazer.localize.crosshair import CrosshairFit
from groundgazer.localize.identity import align_to_marker
from groundgazer.localize.markers import detect_markers
from groundgazer.localize.masking import ink_pixels
from groundgazer.localize.measure import FrameMeasurement, RigRegions, measure_frame
from groundgazer.rig import Crosshair, Rig, TopDown

log = logging.getLogger(__name__)


class _CameraOverFloor:
    """The written rig's camera height (m) and tilt (deg) over the floor."""

    rig: Rig

    @property
    def camera_height_m(self) -> float:
        return camera_over_floor(self.rig.require_topdown().H_robot_normalized)[0]

    @property
    def camera_tilt_deg(self) -> float:
        return camera_over_floor(self.rig.require_topdown().H_robot_normalized)[1]


@dataclass(frozen=True)
class TopDownCalibration(_CameraOverFloor):
    """The result: the updated rig, and what was found (raw pixels) for reports and overlays."""

    rig: Rig
    crosshair_px: np.ndarray  # (2,)
    square_corners_px: np.ndarray  # (4,2) the crosshair square as found (or given)
    corners_px: np.ndarray  # (N,2) all corners in the final fit
    residual_px: float
    forward_from: str  # "marker" or "image-up"
    notes: tuple[str, ...] = ()  # what the frame could not measure and the rig keeps as it was
    # what the frame measured, each with its one-sigma uncertainty (``topdown_frames``)
    measured: Mapping[str, Measured] = field(default_factory=dict)


def calibrate_topdown(
    image: np.ndarray,
    rig: Rig,
    floor: FloorMap,
    *,
    corners_px: np.ndarray | None = None,
    virtual_px: tuple[float, float] | None = None,
) -> TopDownCalibration:
    """Calibrate ``rig``'s top-down mapping from one BGR frame at heading 90 deg (see module docstring).

    ``corners_px`` (4,2): the crosshair square's corners in raw pixels, in any
    order (they are sorted around their centre).  ``virtual_px``: use a virtual
    crosshair at this raw pixel instead of the laser.  Raises CalibrationError
    with a one-line reason when the frame does not show what is needed.  A quantity
    the frame measures less certainly than its threshold (``topdown_frames.MAX_SIGMA``)
    is not written: the rig keeps what it had and ``notes`` says so.
    """
    frame = measure_topdown(image, rig, floor, corners_px=corners_px, virtual_px=virtual_px)
    combined = combine_frames([frame], rig, names=["the frame"])
    return replace(frame, rig=combined.rig, notes=combined.notes, measured=combined.measured)


@dataclass(frozen=True)
class TopDownFrames(_CameraOverFloor):
    """``calibrate_topdown_frames``'s result: the rig to write, the combined quantities with
    their sigmas, per frame (in the order given) its name, its measurement (None: refused)
    and whether it was used, and one-line notes (frames refused or left out, and why;
    quantities not written)."""

    rig: Rig
    measured: Mapping[str, Measured]
    names: tuple[str, ...]
    frames: tuple[TopDownCalibration | None, ...]
    used: tuple[bool, ...]
    notes: tuple[str, ...]


def calibrate_topdown_frames(
    images: Sequence[np.ndarray],
    rig: Rig,
    floor: FloorMap,
    *,
    names: Sequence[str],
    virtual_px: tuple[float, float] | None = None,
) -> TopDownFrames:
    """Calibrate from several BGR frames, each at heading 90 deg at another spot: each is
    measured (``measure_topdown``); a frame refused is named in ``notes`` and left out, the
    rest combined (``topdown_frames.combine_frames``: frames that disagree beyond their
    uncertainties named and left out, each quantity weighted by its uncertainty, one too
    uncertain still not written).  Raises CalibrationError (one line) when no frame can be
    used or the frames disagree with no majority."""
    if len(names) != len(images):
        raise ValueError(f"expected one name per image ({len(images)}), got {len(names)}")
    frames: list[TopDownCalibration | None] = []
    notes: list[str] = []
    for image, name in zip(images, names, strict=True):
        try:
            frames.append(measure_topdown(image, rig, floor, virtual_px=virtual_px))
        except CalibrationError as error:
            frames.append(None)
            notes.append(f"{name} left out: {error}")
    measured = [(name, f) for name, f in zip(names, frames, strict=True) if f is not None]
    if not measured:
        raise CalibrationError(
            f"none of the {len(images)} frames could be used ({notes[0]}"
            + (f", and {len(notes) - 1} more" if len(notes) > 1 else "")
            + ")"
        )
    combined = combine_frames([f for _, f in measured], rig, names=[name for name, _ in measured])
    used = iter(combined.used)
    return TopDownFrames(
        combined.rig,
        combined.measured,
        tuple(names),
        tuple(frames),
        tuple(f is not None and next(used) for f in frames),
        tuple(notes) + combined.notes,
    )


def measure_topdown(
    image: np.ndarray,
    rig: Rig,
    floor: FloorMap,
    *,
    corners_px: np.ndarray | None = None,
    virtual_px: tuple[float, float] | None = None,
) -> TopDownCalibration:
    """What one frame measures (``calibrate_topdown``'s arguments): the rig as this frame alone
    gives it, every quantity written whatever its uncertainty, and ``measured``, each
    quantity with its one-sigma uncertainty.  Raises CalibrationError where the frame does
    not show what is needed."""
    if image is None or image.ndim != 3 or image.shape[2] != 3:
        raise CalibrationError("expected a colour (BGR) image")
    camera = rig.camera
    if (image.shape[1], image.shape[0]) != camera.size:
        raise CalibrationError(
            f"image is {image.shape[1]}x{image.shape[0]} but the rig's camera is {camera.width}x{camera.height}"
        )
    if virtual_px is not None:
        seed = np.asarray(virtual_px, dtype=np.float64)
        mode = "virtual"
    else:
        seed = find_laser_seed(image)
        mode = "laser"
    if corners_px is not None:
        square = refine_given_corners(image, np.asarray(corners_px, dtype=np.float64).reshape(4, 2))
        if not square_contains(square, seed):
            raise CalibrationError("the crosshair centre is not inside the square's four corners")
    else:
        square = find_crosshair_square(image, seed, camera)
    square = order_square(square, camera)
    H_normalized_lattice = _grow_lattice(image, camera, square)
    seed_lattice = apply_homography(
        np.linalg.inv(H_normalized_lattice), camera.undistort_normalized(seed[None])
    )[0]
    forward, forward_from = _forward_axis(
        image, rig, floor, H_normalized_lattice, seed_lattice, mode
    )
    s = floor.square_size_m
    current = _rig_with(
        rig,
        H_normalized_lattice,
        seed_lattice,
        forward,
        s,
        mode=mode,
        expected_px=seed if mode == "virtual" else None,
    )
    config = LocalizerConfig()
    result_rig, crosshair_px, corners, residual = current, seed, np.zeros((0, 2)), float("nan")
    arms: FreeArms | None = None
    H, centre = H_normalized_lattice, seed_lattice
    for _ in range(3):
        regions = RigRegions.build(current, floor, config)
        m = measure_frame(image, current, regions, config, square_m=s)
        if m.homography is None or m.corners is None:
            raise CalibrationError(
                "too few chessboard corners around the crosshair"
                + _spoilt_corners(image, camera, H, centre)
            )
        if m.centre_lattice is None:
            raise CalibrationError("the laser crosshair was not found near its rough position")
        # the measurement's lattice axis p is within 45 deg of the current robot +x (= forward)
        heading = m.heading_chessboard_deg if m.heading_chessboard_deg is not None else 0.0
        turns = int(np.round(heading / 90.0)) % 4
        forward = np.round([np.cos(np.deg2rad(90 * turns)), np.sin(np.deg2rad(90 * turns))])
        H = m.homography.H_normalized_lattice
        centre = m.centre_lattice
        laser = None
        if mode == "laser" and m.crosshair is not None:
            arms = fit_free_arms(
                m.crosshair,
                m.homography.H_lattice_normalized @ current.require_topdown().H_normalized_robot,
                known_curvatures_per_m=_known_bows(current),
                origin_lattice=m.centre_lattice,
                forward_lattice=forward,
                square_m=s,
                clear=_unclipped_samples(image, current, m.crosshair),
                max_bow_se_per_m=MAX_BOW_SE_PER_M,
            )
            if arms is None:
                raise CalibrationError(
                    "a laser arm has too few clear line centres (glare or markers over it); "
                    "take the frame at another spot"
                )
            centre = arms.centre_lattice
            laser = {
                "x_arm_deg": round(float(arms.x.angle_deg), 4),
                "y_arm_deg": round(float(90.0 + arms.y.angle_deg), 4),
                "x_arm_curvature_per_m": round(float(arms.x.curvature_per_m), 4),
                "y_arm_curvature_per_m": round(float(arms.y.curvature_per_m), 4),
            }
        current = _rig_with(
            rig,
            H,
            centre,
            forward,
            s,
            mode=mode,
            expected_px=seed if mode == "virtual" else None,
            laser=laser,
        )
        crosshair_px = camera.distort_normalized(apply_homography(H, centre[None]))[0]
        corners, residual = m.corners.px, m.homography.residual_px
        result_rig = current
    _check_result(corners, residual, arms, crosshair_px, camera)
    measured = _frame_uncertainties(m, result_rig, arms)
    return TopDownCalibration(
        result_rig, crosshair_px, square, corners, residual, forward_from, measured=measured
    )


def _frame_uncertainties(
    m: FrameMeasurement, rig: Rig, arms: FreeArms | None
) -> dict[str, Measured]:
    """Each quantity of ``rig`` (the last pass's, measured by ``m``) with its one-sigma
    uncertainty: camera height, tilt and bearing from a delete-one jackknife over the corners (the
    homography refitted without each; corners a wavy mat or a ragged print edge moved make
    it spread), the arms' directions and bows from their fits (``FreeArm.angle_sigma_deg``);
    a bow the frame did not measure has an infinite sigma.  Each with what a floor that is
    not flat adds, which no fit residual shows (``topdown_frames.floor_sigmas``)."""
    assert m.corners is not None and m.homography is not None  # measured above
    H_robot_normalized = rig.require_topdown().H_robot_normalized
    H_robot_lattice = H_robot_normalized @ m.homography.H_normalized_lattice
    inliers = m.homography.inliers
    lattice = m.corners.lattice[inliers].astype(np.float64)
    normalized = m.corners.normalized[inliers]

    def pose(H_robot_normalized: np.ndarray) -> tuple[float, float, float]:
        height_m, tilt_deg = camera_over_floor(H_robot_normalized)
        return 1000.0 * height_m, tilt_deg, camera_bearing_deg(H_robot_normalized)

    values = dict(
        zip(("height_mm", "tilt_deg", "bearing_deg"), pose(H_robot_normalized), strict=True)
    )
    leave_one_out = []
    for k in range(len(lattice)):
        keep = np.arange(len(lattice)) != k
        H, _ = cv2.findHomography(lattice[keep], normalized[keep], 0)
        if H is not None:
            leave_one_out.append(pose(H_robot_lattice @ np.linalg.inv(H)))
    loo = np.array(leave_one_out).reshape(-1, 3)
    loo[:, 2] = values["bearing_deg"] + (loo[:, 2] - values["bearing_deg"] + 180.0) % 360.0 - 180.0
    spread = jackknife_sigma(loo)
    fit = {
        "height_mm": float(spread[0]),
        "tilt_deg": float(spread[1]),
        "bearing_deg": float(spread[2]),
    }
    if arms is not None:
        laser = rig.extra["laser"]
        for name, arm in (("x", arms.x), ("y", arms.y)):
            values[f"{name}_arm_deg"] = laser[f"{name}_arm_deg"]
            fit[f"{name}_arm_deg"] = arm.angle_sigma_deg
            values[f"{name}_bow_per_m"] = arm.curvature_per_m
            fit[f"{name}_bow_per_m"] = (
                arm.curvature_sigma_per_m if arm.bow_measured else float("inf")
            )
    # how far the corners miss the fitted plane, on the floor: a wavy mat's doing
    miss = apply_homography(H_robot_normalized, normalized) - apply_homography(
        H_robot_lattice, lattice
    )
    floor = floor_sigmas(H_robot_normalized, float(np.sqrt(np.mean(np.sum(miss**2, axis=1)))))
    return {q: Measured(values[q], float(np.hypot(fit[q], floor[q]))) for q in values}


MAX_RESIDUAL_PX = (
    2.0  # corner fit RMS above this: not a flat chessboard (mat folded, wrong lattice)
)
MIN_CORNERS = 8
MAX_ARM_SIGMA_M = 0.0004  # an arm's line centres scattered more than this: not a clean laser line
MAX_BOW_SE_PER_M = (
    0.012  # an arm's bow less certain than this: refused (a wrong bow biases every frame)
)
MAX_ARM_TURN_DEG = 5.0  # arms further than this from 0 / 90 deg: not a crosshair at heading 90
GLARE_HALO_PX = 60  # line centres this close to clipped glare are not used for the arms


def _spoilt_corners(
    image: np.ndarray, camera: CameraModel, H_normalized_lattice: np.ndarray, centre: np.ndarray
) -> str:
    """Why the corners around the crosshair were not found, as a clause of the error message:
    how many of the 16 nearest are clipped by glare or lie on marker ink (empty when none)."""
    base = np.floor(centre)
    idx = np.array([(i, j) for i in range(-1, 3) for j in range(-1, 3)], dtype=np.float64) + base
    px = camera.distort_normalized(apply_homography(H_normalized_lattice, idx))
    h, w = image.shape[:2]
    clipped = ink = 0
    for u, v in px[np.isfinite(px).all(axis=1)]:
        x0, y0 = int(u) - 6, int(v) - 6
        if x0 < 0 or y0 < 0 or x0 + 13 > w or y0 + 13 > h:
            continue
        patch = image[y0 : y0 + 13, x0 : x0 + 13]
        if clipped_glare(patch).any():
            clipped += 1
        elif ink_pixels(patch, local_max_px=13).any():
            ink += 1
    parts = [f"{clipped} clipped by glare"] if clipped else []
    parts += [f"{ink} on marker ink"] if ink else []
    if not parts:
        return ""
    return (
        f" (of the 16 nearest, {' and '.join(parts)}); take the frame at another spot "
        "or give the square's corners with --corners"
    )


def _unclipped_samples(
    image: np.ndarray, rig: Rig, fit: CrosshairFit
) -> tuple[np.ndarray, np.ndarray] | None:
    """Per arm, ``(N,)`` bool: the line centre's pixel is at least 4 px from clipped glare
    (the laser's profile is cut flat there, and its centroid pulled towards the glare)."""
    if fit.samples is None:
        return None
    # the glare's soft halo adds to every channel, which the laser signal G - a R - b B does
    # not cancel (a + b != 1): a halo across an arm pulls its centroid, so keep well away
    core = cv2.resize(
        clipped_glare(image).astype(np.uint8), None, fx=0.25, fy=0.25, interpolation=cv2.INTER_AREA
    )
    halo = cv2.dilate(
        (core > 0).astype(np.uint8),
        cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * GLARE_HALO_PX // 4 + 1,) * 2),
    )
    clipped = cv2.resize(halo, (image.shape[1], image.shape[0]), interpolation=cv2.INTER_NEAREST)
    h, w = clipped.shape
    H = rig.require_topdown().H_normalized_robot
    out = []
    for samples in fit.samples:
        px = rig.camera.distort_normalized(apply_homography(H, samples.points_m))
        ok = np.isfinite(px).all(axis=1)
        ij = np.round(np.where(ok[:, None], px, 0.0)).astype(np.int64)
        ok &= (ij[:, 0] >= 0) & (ij[:, 1] >= 0) & (ij[:, 0] < w) & (ij[:, 1] < h)
        clear = ok.copy()
        clear[ok] = clipped[ij[ok, 1], ij[ok, 0]] == 0
        out.append(clear)
    return out[0], out[1]


def _known_bows(rig: Rig) -> tuple[float, float]:
    section = rig.extra.get("laser")
    current = section if isinstance(section, dict) else {}
    return (
        float(current.get("x_arm_curvature_per_m", 0.0)),
        float(current.get("y_arm_curvature_per_m", 0.0)),
    )


def _check_result(
    corners_px: np.ndarray,
    residual_px: float,
    arms: FreeArms | None,
    crosshair_px: np.ndarray,
    camera: CameraModel,
) -> None:
    """Refuse a calibration its own numbers do not support (CalibrationError, one line)."""
    if len(corners_px) < MIN_CORNERS:
        raise CalibrationError(
            f"only {len(corners_px)} chessboard corners fitted (need {MIN_CORNERS}); "
            "take the frame at another spot or give the square's corners with --corners"
        )
    if not residual_px <= MAX_RESIDUAL_PX:
        raise CalibrationError(
            f"the chessboard corners fit a plane only to {residual_px:.2f} px RMS "
            f"(at most {MAX_RESIDUAL_PX}); is the mat folded there? take the frame at another spot"
        )
    spread = corners_px - crosshair_px
    if not (np.any(spread[:, 0] < 0) and np.any(spread[:, 0] > 0)) or not (
        np.any(spread[:, 1] < 0) and np.any(spread[:, 1] > 0)
    ):
        raise CalibrationError(
            "the corners fitted lie to one side of the crosshair only; "
            "take the frame at another spot or give the square's corners with --corners"
        )
    if arms is None:
        return
    for name, arm, nominal in (("x", arms.x, 0.0), ("y", arms.y, 0.0)):
        if arm.sigma_m > MAX_ARM_SIGMA_M:
            raise CalibrationError(
                f"the laser's {name} arm is scattered by {arm.sigma_m * 1000:.2f} mm "
                f"(at most {MAX_ARM_SIGMA_M * 1000:.1f}); glare or shadow over it? "
                "take the frame at another spot"
            )
        if abs(arm.angle_deg - nominal) > MAX_ARM_TURN_DEG:
            raise CalibrationError(
                f"the laser's {name} arm is {arm.angle_deg:+.1f} deg off the lattice; "
                "take the frame with the robot at heading 90 deg (along the grid)"
            )


def _grow_lattice(
    image: np.ndarray, camera: CameraModel, square_px: np.ndarray, *, rings: int = 2
) -> np.ndarray:
    """H_normalized_lattice from the crosshair square's corners, grown (``corners.grow_corners``,
    the localizer's own routine) to ``rings`` rings of neighbours."""
    lattice4 = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], dtype=np.float64)
    H, _ = cv2.findHomography(lattice4, camera.undistort_normalized(square_px), 0)
    if H is None:
        raise CalibrationError("the square's four corners do not define a homography")
    config = LocalizerConfig()
    idx = np.array(
        [(p, q) for p in range(-rings, rings + 2) for q in range(-rings, rings + 2)], dtype=np.int64
    )
    first_px = camera.distort_normalized(
        apply_homography(H, corner_and_quadrant_points(idx))
    ).reshape(-1, 5, 2)

    refine = refiner(
        image,
        camera,
        window_frac=config.corner_window_frac,
        window_px=config.corner_window_px,
        min_contrast=config.saddle_min_contrast,
    )
    _, fit = grow_corners(
        idx, first_px, refine, camera, min_corners=6, outlier_px=1.0, first_shift_frac=0.6
    )
    if fit is None:
        raise CalibrationError(
            "the chessboard around the crosshair could not be followed (too few corners)"
            + (
                _spoilt_corners(image, camera, H, np.array([0.5, 0.5]))
                or "; take the frame at another spot or give the square's corners with --corners"
            )
        )
    return fit.H_normalized_lattice


def _forward_axis(
    image: np.ndarray,
    rig: Rig,
    floor: FloorMap,
    H_normalized_lattice: np.ndarray,
    seed_lattice: np.ndarray,
    mode: str,
) -> tuple[np.ndarray, str]:
    """Lattice unit vector of robot +x (= world +y at heading 90 deg): from a marker, else image up."""
    camera = rig.camera
    directions = np.array([[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0], [0.0, -1.0]])
    base = camera.distort_normalized(apply_homography(H_normalized_lattice, seed_lattice[None]))[0]
    tips = camera.distort_normalized(
        apply_homography(H_normalized_lattice, seed_lattice + 0.2 * directions)
    )
    ups = [float(-(tip - base)[1] / max(np.linalg.norm(tip - base), 1e-9)) for tip in tips]
    image_up = directions[int(np.argmax(ups))]
    provisional = _rig_with(
        rig,
        H_normalized_lattice,
        seed_lattice,
        image_up,
        floor.square_size_m,
        mode=mode,
        expected_px=None,
    )
    regions = RigRegions.build(provisional, floor, LocalizerConfig())
    H_lattice_normalized = np.linalg.inv(H_normalized_lattice)
    for detection in detect_markers(image, floor=floor, rig=provisional, window=regions.markers):
        alignment = align_to_marker(
            detection, H_lattice_normalized=H_lattice_normalized, camera=camera, floor=floor
        )
        if alignment is None:
            continue
        # world = R lattice  =>  lattice direction of world +y = R^T (0, 1)
        forward = alignment.rotation.T @ np.array([0.0, 1.0])
        if not np.allclose(forward, image_up):
            log.warning(
                "marker %s says forward is lattice %s, image up says %s; trusting the marker",
                detection.payload,
                forward.tolist(),
                image_up.tolist(),
            )
        return forward, "marker"
    return image_up, "image-up"


def _rig_with(
    rig: Rig,
    H_normalized_lattice: np.ndarray,
    origin_lattice: np.ndarray,
    forward: np.ndarray,
    square_m: float,
    *,
    mode: str,
    expected_px: np.ndarray | None,
    laser: dict | None = None,
) -> Rig:
    """The rig with robot origin at ``origin_lattice`` and robot +x along lattice ``forward``."""
    f = np.asarray(forward, dtype=np.float64)
    f = f / np.linalg.norm(f)
    left = np.array([-f[1], f[0]])
    M = square_m * np.vstack([f, left])  # robot = M (lattice - origin)
    H_robot_lattice = np.eye(3)
    H_robot_lattice[:2, :2] = M
    H_robot_lattice[:2, 2] = -M @ np.asarray(origin_lattice, dtype=np.float64)
    H_robot_normalized = H_robot_lattice @ np.linalg.inv(H_normalized_lattice)
    H_robot_normalized = H_robot_normalized / H_robot_normalized[2, 2]
    old = rig.topdown
    topdown = (
        TopDown(H_robot_normalized, px_per_m=old.px_per_m, size_px=old.size_px)
        if old
        else TopDown(H_robot_normalized)
    )
    origin_px = rig.camera.distort_normalized(
        apply_homography(np.linalg.inv(H_robot_normalized), np.zeros((1, 2)))
    )[0]
    expected = expected_px if expected_px is not None else origin_px
    crosshair = Crosshair(
        mode=mode,
        expected_px=(float(expected[0]), float(expected[1])),
        search_radius_px=rig.crosshair.search_radius_px,
    )
    extra = dict(rig.extra)
    if laser is not None:
        extra["laser"] = laser
    elif mode == "virtual":
        extra.pop("laser", None)
    return Rig(
        camera=rig.camera,
        topdown=topdown,
        crosshair=crosshair,
        mount=rig.mount,
        extra=extra,
        source=rig.source,
    )


__all__ = [
    "TopDownCalibration",
    "TopDownFrames",
    "calibrate_topdown",
    "calibrate_topdown_frames",
    "camera_over_floor",
    "measure_topdown",
]
