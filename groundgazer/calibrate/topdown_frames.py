"""Several frames for ``calibrate topdown``: what each measured, with its uncertainty, combined.

Every frame (``topdown.measure_topdown``) measures the quantities of ``QUANTITIES``, each
with a one-sigma uncertainty: the camera's height over the floor, its tilt and the bearing
of the crosshair from it, and the laser arms' directions and bows.  Here

1. frames that disagree are named and left out: a frame whose value of a quantity is more
   than ``DISAGREE_Z`` combined sigmas (its own and theirs) from the weighted mean of the
   other frames is left out altogether (a frame from another rig, or taken
   at another heading, is wrong in more than the one quantity that shows it), worst first;
   two frames that disagree, or more than half of them left out, refuse the run;
2. the rest are combined, each quantity weighted by the inverse of its variance, and the
   top-down homography as the weighted mean of where each frame's homography puts a grid
   of robot floor points (``H_mean``);
3. a quantity whose combined sigma is above its threshold (``MAX_SIGMA``) is not written:
   the rig keeps what it had (for camera height and tilt: its whole top-down section) and a
   one-line note says why and that more frames help.  Where the rig had nothing, a bow
   stays straight, while an arm direction, camera height and tilt are written all the same
   (with the note): the nominal 0 / 90 deg is further off than an uncertain measurement.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Protocol

import cv2
import numpy as np

from groundgazer.errors import CalibrationError
from groundgazer.geometry import apply_homography
from groundgazer.localize.vibration import PlanePose
from groundgazer.rig import Rig, TopDown


@dataclass(frozen=True)
class Measured:
    """One quantity and its one-sigma uncertainty, in the quantity's unit (``QUANTITIES``);
    ``sigma`` infinite: not measured."""

    value: float
    sigma: float

    @property
    def known(self) -> bool:
        return bool(np.isfinite(self.sigma))


# name -> (what it is, unit, the rig.yaml key in section ``laser`` or None)
QUANTITIES: dict[str, tuple[str, str, str | None]] = {
    "height_mm": ("camera's height over the floor", "mm", None),
    "tilt_deg": ("camera's tilt", "deg", None),
    # not written on its own (it is part of the homography): frames that disagree on it were
    # taken at another heading, with the forward axis taken wrongly, or with another mount
    "bearing_deg": ("bearing of the crosshair from the camera", "deg", None),
    "x_arm_deg": ("laser's x arm direction", "deg", "x_arm_deg"),
    "y_arm_deg": ("laser's y arm direction", "deg", "y_arm_deg"),
    "x_bow_per_m": ("laser's x arm bow", "/m", "x_arm_curvature_per_m"),
    "y_bow_per_m": ("laser's y arm bow", "/m", "y_arm_curvature_per_m"),
}
# above these the quantity is not written; arm directions as the localizer's heading needs
# them (0.1 deg), a bow to 0.012 /m (0.13 mm sagitta over 300 mm, 0.04 mm of crosshair bias);
# height and tilt loosely: the localizer refits the lattice homography in every frame, the
# top-down one only places the search window and the top-down view
MAX_SIGMA: dict[str, float] = {
    "height_mm": 5.0,
    "tilt_deg": 1.0,
    "bearing_deg": float("inf"),
    "x_arm_deg": 0.1,
    "y_arm_deg": 0.1,
    "x_bow_per_m": 0.012,
    "y_bow_per_m": 0.012,
}
# What one frame cannot see of a floor that is not flat, added to each frame's sigma;
# frames at other spots see other waves, so these average out over frames.  The corners'
# plane is the mat's local plane, not the floor under the wheels (camera height and tilt),
# and the camera, looking at a line on the mat from behind the crosshair, sees it shifted
# across by the mat's height times ``parallax`` (the camera's horizontal offset across the
# arm over its height): the mat's slope along an arm turns it, its curvature bends it.
# The values are for a mat like the `real` preset's (1.5 mm waves over 0.3-0.6 m, a fold),
# whose corners miss the fitted plane by ``FLOOR_RESIDUAL_M`` RMS, and scale with this
# frame's own corner residual (a flat floor's corners fit the plane to noise).  Sized on
# the spot survey (bench/topdown_spots.py, docs/rig.md).
FLOOR_RESIDUAL_M = 0.0005
FLOOR_SIGMA: dict[str, float] = {"height_mm": 1.0, "tilt_deg": 0.2}
FLOOR_SLOPE = 0.005  # effective mat slope along an arm's fitted length (rad)
FLOOR_ARM_DEG = 0.02  # an arm's direction whatever the parallax (print and mat residue)
FLOOR_CURVATURE_PER_M = 0.05  # effective mat curvature along an arm (1/m)
DISAGREE_Z = 3.0
MIN_BOW_PER_M = 0.01  # a bow below this is written as 0 (0.11 mm sagitta over 300 mm, 0.04 mm bias)
LASER_DEFAULTS = {
    "x_arm_deg": 0.0,
    "y_arm_deg": 90.0,
    "x_arm_curvature_per_m": 0.0,
    "y_arm_curvature_per_m": 0.0,
}
GRID_HALF_M = 0.25  # H_mean: robot floor points within this of the crosshair (the top-down view)


class FrameResult(Protocol):
    """What ``combine_frames`` needs of one frame (``topdown.TopDownCalibration``)."""

    @property
    def rig(self) -> Rig: ...

    @property
    def measured(self) -> Mapping[str, Measured]: ...


@dataclass(frozen=True)
class CombinedTopDown:
    """The rig to write, the combined quantities, which frames were used, and one-line
    notes: frames left out and quantities not written (or written though uncertain)."""

    rig: Rig
    measured: dict[str, Measured]
    used: tuple[bool, ...]
    notes: tuple[str, ...]


def _plane_pose(H_robot_normalized: np.ndarray) -> PlanePose:
    pose = PlanePose.from_homography(np.linalg.inv(np.asarray(H_robot_normalized, dtype=float)))
    if pose is None:
        raise CalibrationError("the top-down homography does not describe a camera over a floor")
    return pose


def camera_over_floor(H_robot_normalized: np.ndarray) -> tuple[float, float]:
    """The camera's height over the floor (m) and the tilt of its optical axis from straight
    down (deg), from the top-down homography: H_normalized_robot = lambda [r1 r2 t] for the
    floor plane z = 0 (Zhang's plane-based calibration, with K already undone; ``PlanePose``)."""
    pose = _plane_pose(H_robot_normalized)
    tilt = float(np.rad2deg(np.arccos(min(1.0, abs(float(pose.R_camera_floor[2, 2]))))))
    return pose.height_m, tilt


def camera_position_robot(H_robot_normalized: np.ndarray) -> np.ndarray:
    """``(3,)`` the camera centre in the robot frame (m; z its height over the floor), from
    the top-down homography (as ``camera_over_floor``)."""
    pose = _plane_pose(H_robot_normalized)
    return -pose.R_camera_floor.T @ pose.t_camera


def camera_bearing_deg(H_robot_normalized: np.ndarray) -> float:
    """The direction (deg, CCW from robot +x) from the camera's foot point to the crosshair
    (the robot origin): 0 for a camera behind the crosshair looking forward."""
    x, y, _ = camera_position_robot(H_robot_normalized)
    return float(np.rad2deg(np.arctan2(-y, -x)))


def floor_sigmas(H_robot_normalized: np.ndarray, corner_residual_m: float) -> dict[str, float]:
    """Per quantity, what a floor that is not flat adds to one frame's sigma (``FLOOR_SIGMA``,
    ``FLOOR_SLOPE``, ``FLOOR_ARM_DEG``, ``FLOOR_CURVATURE_PER_M``) for a camera at this
    homography's place, scaled by the frame's RMS corner residual on the floor (m) over
    ``FLOOR_RESIDUAL_M``."""
    x, y, height = camera_position_robot(H_robot_normalized)
    parallax = {"x": abs(y) / max(height, 1e-6), "y": abs(x) / max(height, 1e-6)}
    scale = corner_residual_m / FLOOR_RESIDUAL_M
    out = {q: scale * v for q, v in FLOOR_SIGMA.items()}
    # a mat tilted under the view moves the camera's foot point by its height times the tilt
    out["bearing_deg"] = out["tilt_deg"] * height / max(float(np.hypot(x, y)), 1e-3)
    for arm, factor in parallax.items():
        turn_deg = float(np.hypot(FLOOR_ARM_DEG, np.rad2deg(FLOOR_SLOPE * factor)))
        out[f"{arm}_arm_deg"] = scale * turn_deg
        out[f"{arm}_bow_per_m"] = scale * FLOOR_CURVATURE_PER_M * factor
    return out


def jackknife_sigma(leave_one_out: np.ndarray) -> np.ndarray:
    """``(K,)`` delete-one jackknife standard errors from ``(N,K)`` estimates, each made
    without one of N observations: sqrt((N-1)/N sum (e_i - mean)^2) (Efron & Tibshirani,
    "An Introduction to the Bootstrap", ch. 11); infinite with fewer than 3."""
    values = np.asarray(leave_one_out, dtype=np.float64)
    n = len(values)
    if n < 3:
        return np.full(values.shape[1] if values.ndim == 2 else 1, np.inf)
    return np.sqrt((n - 1) / n * ((values - values.mean(axis=0)) ** 2).sum(axis=0))


def combine_frames(
    frames: Sequence[FrameResult], prior: Rig, *, names: Sequence[str]
) -> CombinedTopDown:
    """The rig from ``frames`` (each measured with ``prior`` as its rig), see the module
    docstring.  Raises CalibrationError (one line) when the frames disagree with no
    majority."""
    if not frames:
        raise CalibrationError("no frame to calibrate from")
    frames = _bearings_unwrapped(frames)
    used, notes = _leave_out_disagreeing(frames, names)
    kept = [f for f, u in zip(frames, used, strict=True) if u]
    measured: dict[str, Measured] = {}
    for q in QUANTITIES:
        mean = _weighted_mean([f.measured[q] for f in kept if q in f.measured])
        if mean is not None:
            measured[q] = mean
    many = len(frames) > 1
    where = f"over the {len(kept)} frames used" if many else "in this frame"
    more = "more frames help (give several IMAGEs, taken at other spots)"

    def uncertain(q: str) -> bool:
        return q in measured and not measured[q].sigma <= MAX_SIGMA[q]

    def why(q: str, outcome: str) -> str:
        what, unit, _ = QUANTITIES[q]
        m = measured[q]
        if not m.known:  # an arm seen on one side only: slope and bow fit it alike
            return (
                f"the {what} could not be measured {where} ({outcome}); {more}, "
                "or one with both sides of that arm clear"
            )
        return (
            f"the {what} is uncertain by {m.sigma:.3g} {unit} {where} (at most {MAX_SIGMA[q]:g}; "
            f"{outcome}); {more}"
        )

    base = kept[0].rig
    topdown, crosshair = _mean_topdown(kept), base.crosshair
    if crosshair.mode == "laser" and len(kept) > 1:
        crosshair = dataclasses.replace(crosshair, expected_px=_origin_px(base, topdown))
    for q in ("height_mm", "tilt_deg"):
        if not uncertain(q):
            continue
        if prior.topdown is None:  # nothing better to keep
            notes.append(why(q, "written all the same: the rig had no top-down section"))
        else:
            notes.append(why(q, "kept the rig's top-down section"))
    if prior.topdown is not None and (uncertain("height_mm") or uncertain("tilt_deg")):
        topdown, crosshair = prior.topdown, prior.crosshair
    extra = dict(base.extra)
    if "laser" in base.extra:
        section = prior.extra.get("laser")
        had = section if isinstance(section, dict) else {}
        known = {**LASER_DEFAULTS, **had}
        laser = {key: known[key] for key in LASER_DEFAULTS}
        for q, (_, unit, key) in QUANTITIES.items():
            if key is None or q not in measured:
                continue
            bow = q.endswith("_bow_per_m")
            if uncertain(q) and (bow or key in had or not measured[q].known):
                # a bow kept straight unless measured: a wrong bow biases every frame
                notes.append(why(q, f"kept at {laser[key]:g} {unit}"))
            elif uncertain(q):
                # no direction known before: the measurement, however uncertain, is
                # nearer than the nominal 0 / 90 deg (a laser's arms are off by up to a degree)
                notes.append(why(q, "written all the same: the rig had none"))
                laser[key] = round(measured[q].value, 4)
            elif bow:
                value = measured[q].value
                laser[key] = round(value, 4) if abs(value) >= MIN_BOW_PER_M else 0.0
            else:
                laser[key] = round(measured[q].value, 4)
        extra["laser"] = laser
    rig = dataclasses.replace(base, topdown=topdown, crosshair=crosshair, extra=extra)
    return CombinedTopDown(rig, measured, tuple(used), tuple(notes))


@dataclass(frozen=True)
class _Frame:
    rig: Rig
    measured: Mapping[str, Measured]


def _bearings_unwrapped(frames: Sequence[FrameResult]) -> list[FrameResult]:
    """The frames with each bearing within 180 deg of the first frame's (a camera looking
    backwards has bearings around +-180 deg, which a mean would split)."""
    if not frames or "bearing_deg" not in frames[0].measured:
        return list(frames)
    ref = frames[0].measured["bearing_deg"].value
    out: list[FrameResult] = []
    for f in frames:
        measured = dict(f.measured)
        if "bearing_deg" in measured:
            b = measured["bearing_deg"]
            measured["bearing_deg"] = Measured(
                ref + (b.value - ref + 180.0) % 360.0 - 180.0, b.sigma
            )
        out.append(_Frame(f.rig, measured))
    return out


def _weighted_mean(values: Sequence[Measured]) -> Measured | None:
    """Inverse-variance weighted mean of the known ``values``; not measured (infinite sigma)
    when none is known, None when none is given."""
    if not values:
        return None
    known = [m for m in values if m.known]
    if not known:
        return Measured(values[0].value, float("inf"))
    v = np.array([m.value for m in known])
    w = 1.0 / np.array([m.sigma for m in known]) ** 2
    return Measured(float(w @ v / w.sum()), float(np.sqrt(1.0 / w.sum())))


def _leave_out_disagreeing(
    frames: Sequence[FrameResult], names: Sequence[str]
) -> tuple[list[bool], list[str]]:
    """Which frames to use, and a note per frame left out (worst disagreement first)."""
    used = [True] * len(frames)
    notes: list[str] = []
    while True:
        worst = _worst_disagreement(frames, used)
        if worst is None or abs(worst[2]) <= DISAGREE_Z:
            return used, notes
        i, q, z, others = worst
        what, unit, _ = QUANTITIES[q]
        value = frames[i].measured[q]
        if sum(used) <= 2:
            j = next(k for k, u in enumerate(used) if u and k != i)
            raise CalibrationError(
                f"{names[i]} and {names[j]} disagree on the {what} "
                f"({value.value:.3f} +- {value.sigma:.3f} against "
                f"{frames[j].measured[q].value:.3f} +- {frames[j].measured[q].sigma:.3f} {unit}); "
                "give a third frame to tell which one is off"
            )
        used[i] = False
        notes.append(
            f"{names[i]} left out: its {what} {value.value:.3f} +- {value.sigma:.3f} {unit} "
            f"disagrees with the other frames' {others.value:.3f} +- {others.sigma:.3f} "
            f"({z:+.1f} sigma); another rig, or not at heading 90 deg?"
        )
        if 2 * sum(used) < len(frames):
            raise CalibrationError(
                f"the frames disagree ({'; '.join(notes)}), and more than half are left out; "
                "take them again with the robot at heading 90 deg"
            )


def _worst_disagreement(
    frames: Sequence[FrameResult], used: Sequence[bool]
) -> tuple[int, str, float, Measured] | None:
    """(frame, quantity, z, the other frames' combined value) with the largest |z|."""
    worst: tuple[int, str, float, Measured] | None = None
    for q in QUANTITIES:
        idx = [
            k for k, f in enumerate(frames) if used[k] and q in f.measured and f.measured[q].known
        ]
        if len(idx) < 2:
            continue
        for i in idx:
            others = _weighted_mean([frames[k].measured[q] for k in idx if k != i])
            assert others is not None
            own = frames[i].measured[q]
            spread = float(np.hypot(own.sigma, others.sigma))
            z = float((own.value - others.value) / max(spread, 1e-12))
            if worst is None or abs(z) > abs(worst[2]):
                worst = (i, q, z, others)
    return worst


def _mean_topdown(frames: Sequence[FrameResult]) -> TopDown:
    """The frames' top-down sections combined: one frame's as it is; several, ``H_mean``
    weighted by how certain each frame's camera height and tilt are (each in units of its
    threshold)."""
    first = frames[0].rig.require_topdown()
    if len(frames) == 1:
        return first
    weights = []
    for f in frames:
        terms = [
            f.measured[q].sigma ** 2 / MAX_SIGMA[q] ** 2
            for q in ("height_mm", "tilt_deg")
            if q in f.measured
        ]
        weights.append(1.0 / sum(terms) if terms else 1.0)
    H = H_mean([f.rig.require_topdown().H_robot_normalized for f in frames], np.array(weights))
    return dataclasses.replace(first, H_robot_normalized=H)


def H_mean(homographies: Sequence[np.ndarray], weights: np.ndarray) -> np.ndarray:
    """The homography (normalized -> robot m) that puts a 9 x 9 grid of robot floor points
    (within ``GRID_HALF_M`` of the origin) where the ``homographies`` put them on weighted
    average in normalized coordinates (an average of the mappings, not of their matrices,
    whose scale and parametrisation are arbitrary)."""
    g = np.linspace(-GRID_HALF_M, GRID_HALF_M, 9)
    robot = np.array([(a, b) for a in g for b in g])
    w = np.asarray(weights, dtype=np.float64)
    points = np.array([apply_homography(np.linalg.inv(H), robot) for H in homographies])
    mean = np.tensordot(w / w.sum(), points, axes=1)
    H, _ = cv2.findHomography(mean, robot, 0)
    if H is None:
        raise CalibrationError("the frames' top-down mappings do not combine into one homography")
    return H / H[2, 2]


def _origin_px(rig: Rig, topdown: TopDown) -> tuple[float, float]:
    """Raw pixel of the robot origin (the crosshair centre) under ``topdown``."""
    px = rig.camera.distort_normalized(
        apply_homography(np.linalg.inv(topdown.H_robot_normalized), np.zeros((1, 2)))
    )[0]
    return (float(px[0]), float(px[1]))


__all__ = [
    "MAX_SIGMA",
    "QUANTITIES",
    "FLOOR_SIGMA",
    "CombinedTopDown",
    "Measured",
    "H_mean",
    "camera_bearing_deg",
    "camera_over_floor",
    "camera_position_robot",
    "floor_sigmas",
    "combine_frames",
    "jackknife_sigma",
]
