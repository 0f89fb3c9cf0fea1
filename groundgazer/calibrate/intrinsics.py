"""Intrinsic camera calibration from photos (or a video) of a printed chessboard.

The board is given as inner corners ``(cols, rows)`` (OpenCV's convention: the
points where four squares meet, so a board of 10x7 squares is 9x6).  Corners
are found with ``cv2.findChessboardCornersSB`` (fallback: the classic
``findChessboardCorners`` + ``cornerSubPix``) in ``groundgazer.calibrate.boards``;
this module turns the found boards into a ``CameraModel`` with
``cv2.calibrateCamera`` (pinhole, k1 k2 p1 p2 k3) or ``cv2.fisheye.calibrate``
(fisheye, k1..k4), reports the reprojection error per image, drops outliers
and ill-conditioned views and re-runs, and warns when the corners cover the
image poorly.  ``update_rig_camera`` writes the result into ``rig.yaml``
without ever replacing a better calibration unless asked.
"""

from __future__ import annotations

import datetime as _dt
import logging
import re
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path

import cv2
import numpy as np

from groundgazer.calibrate.boards import (
    BoardView,
    Coverage,
    ImageSource,
    board_object_points,
    corner_coverage,
    detect_views,
)
from groundgazer.camera import CAMERA_MODELS, CameraModel
from groundgazer.errors import CalibrationError
from groundgazer.rig import Crosshair, Rig, load_rig, save_rig

log = logging.getLogger(__name__)

MIN_IMAGES = 3
MAX_ROUNDS = 4  # solves: the first, then re-runs without outliers
RECOMMENDED_IMAGES = 15
INTRINSICS_SECTION = "intrinsics"


@dataclass(frozen=True)
class ImageReport:
    """What happened to one input image (or video frame) in the calibration.

    ``error_px`` is the RMS reprojection error of its corners (px) in the final
    solution when used, or in the solution it was rejected from (outliers).
    """

    name: str
    used: bool
    reason: str | None = None
    error_px: float | None = None
    edge_width_px: float | None = None


@dataclass(frozen=True)
class IntrinsicsResult:
    """A calibrated camera and the evidence for it.

    ``rms_px``: RMS reprojection error over all corners of the used images (px).
    ``images``: one report per input image or picked video frame, in input order.
    """

    camera: CameraModel
    rms_px: float
    board: tuple[int, int]
    square_m: float
    images: tuple[ImageReport, ...]
    coverage: Coverage
    warnings: tuple[str, ...] = field(default_factory=tuple)

    def __post_init__(self) -> None:
        if not np.isfinite(self.rms_px) or self.rms_px < 0:
            raise ValueError(f"rms_px: expected a non-negative number, got {self.rms_px!r}")

    @property
    def used(self) -> tuple[ImageReport, ...]:
        return tuple(r for r in self.images if r.used)

    @property
    def rejected(self) -> tuple[ImageReport, ...]:
        return tuple(r for r in self.images if not r.used)

    @property
    def per_image_error_px(self) -> dict[str, float]:
        return {r.name: float(r.error_px) for r in self.used if r.error_px is not None}

    def report_section(self, *, date: str | None = None) -> dict:
        """The ``intrinsics`` section stored in rig.yaml beside ``camera``."""
        return {
            "rms_px": round(float(self.rms_px), 5),
            "images_used": len(self.used),
            "images_rejected": len(self.rejected),
            "board": f"{self.board[0]}x{self.board[1]}",
            "square_m": float(self.square_m),
            "model": self.camera.model,
            "coverage": round(float(self.coverage.fraction), 3),
            "date": date or _dt.date.today().isoformat(),
        }


def calibrate_intrinsics(
    images: Sequence[ImageSource],
    *,
    board: tuple[int, int],
    square_m: float,
    model: str,
    names: Sequence[str] | None = None,
    max_edge_width_px: float = 5.0,
    video_max_frames: int = 40,
    outlier_factor: float = 3.0,
    outlier_min_px: float = 0.3,
    progress: bool = False,
) -> IntrinsicsResult:
    """Calibrate a camera from chessboard photos.

    ``images``: image arrays (gray or BGR), image file paths or video file paths
    (a video contributes up to ``video_max_frames`` sharp, distinct frames).
    ``board``: inner corners (cols, rows); ``square_m``: printed square edge (m).
    An image is rejected when the board is not found, when its edges are wider
    than ``max_edge_width_px`` (blur), or when its reprojection error exceeds
    both ``outlier_factor`` times the median and ``outlier_min_px``.

    Raises CalibrationError (one line) when images differ in size, no board is
    found anywhere, or fewer than 3 usable images remain.
    """
    _check_arguments(board=board, square_m=square_m, model=model)
    views = detect_views(
        images,
        board=board,
        names=names,
        max_edge_width_px=max_edge_width_px,
        video_max_frames=video_max_frames,
        progress=progress,
    )
    return calibrate_views(
        views,
        board=board,
        square_m=square_m,
        model=model,
        outlier_factor=outlier_factor,
        outlier_min_px=outlier_min_px,
    )


def calibrate_views(
    views: Sequence[BoardView],
    *,
    board: tuple[int, int],
    square_m: float,
    model: str,
    outlier_factor: float = 3.0,
    outlier_min_px: float = 0.3,
) -> IntrinsicsResult:
    """Calibrate from already detected boards (see ``calibrate_intrinsics``)."""
    _check_arguments(board=board, square_m=square_m, model=model)
    if not views:
        raise CalibrationError("no images given")
    if len({v.name for v in views}) != len(views):
        raise ValueError("views: names must be unique")
    size = _common_size(views)
    found = [v for v in views if v.corners_px is not None]
    if not found:
        raise CalibrationError(
            f"no {board[0]}x{board[1]} chessboard found in any of the {len(views)} images "
            "(--board counts inner corners, where four squares meet: a board of 10x7 squares is 9x6)"
        )
    candidates = [v for v in found if v.reason is None]
    rejected: dict[str, str] = {v.name: v.reason for v in views if v.reason is not None}
    if len(candidates) < MIN_IMAGES:
        raise CalibrationError(
            f"only {len(candidates)} usable image(s) of {len(views)} (need at least {MIN_IMAGES}, "
            f"{RECOMMENDED_IMAGES}-30 recommended); rejected: {_summary(rejected)}"
        )
    object_points = board_object_points(board, square_m)
    solve = _solve_fisheye if model == "fisheye" else _solve_pinhole
    errors: dict[str, float] = {}
    for round_index in range(MAX_ROUNDS):
        camera, poses, ill_conditioned = solve(candidates, object_points, size)
        for name in ill_conditioned:
            rejected[name] = "ill-conditioned view (fisheye CALIB_CHECK_COND); re-ran without it"
        candidates = [v for v in candidates if v.name not in ill_conditioned]
        residuals = {
            v.name: _residuals_px(camera, v, poses[v.name], object_points) for v in candidates
        }
        errors.update({name: _rms(r) for name, r in residuals.items()})
        current = {v.name: errors[v.name] for v in candidates}
        outliers = _outliers(current, factor=outlier_factor, min_px=outlier_min_px)
        outliers = outliers[: max(0, len(candidates) - MIN_IMAGES)]
        if not outliers or round_index == MAX_ROUNDS - 1:
            break
        median = float(np.median(list(current.values())))
        for name in outliers:
            rejected[name] = (
                f"outlier (error {errors[name]:.2f} px, median {median:.2f} px); re-ran without it"
            )
            log.info("%s: %s", name, rejected[name])
        candidates = [v for v in candidates if v.name not in outliers]
    used = {v.name for v in candidates}
    rms_px = _rms(np.concatenate(list(residuals.values())))
    coverage = corner_coverage([v.found_corners_px for v in candidates], size)
    reports = tuple(
        ImageReport(
            name=v.name,
            used=v.name in used,
            reason=None if v.name in used else rejected.get(v.name, "not used"),
            error_px=errors.get(v.name),
            edge_width_px=v.edge_width_px,
        )
        for v in views
    )
    warnings = _warnings(coverage, model=model, n_used=len(candidates), camera=camera)
    for message in warnings:
        log.debug("%s", message)
    return IntrinsicsResult(
        camera=camera,
        rms_px=rms_px,
        board=(int(board[0]), int(board[1])),
        square_m=float(square_m),
        images=reports,
        coverage=coverage,
        warnings=warnings,
    )


# --------------------------------------------------------------------------- solvers
# A solver returns the camera, the solved board pose (rvec, tvec) of each view
# by name, and the names of views it had to drop as ill-conditioned.
Poses = dict[str, tuple[np.ndarray, np.ndarray]]


def _solve_pinhole(
    views: Sequence[BoardView], object_points: np.ndarray, size: tuple[int, int]
) -> tuple[CameraModel, Poses, list[str]]:
    """cv2.calibrateCamera with the default model k1 k2 p1 p2 k3."""
    obj = [object_points.astype(np.float32)] * len(views)
    img = [v.found_corners_px.astype(np.float32).reshape(-1, 1, 2) for v in views]
    criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-12)
    _rms, K, D, rvecs, tvecs = cv2.calibrateCamera(
        obj, img, size, None, None, flags=0, criteria=criteria
    )
    camera = CameraModel("pinhole", size[0], size[1], K, np.asarray(D).reshape(-1)[:5])
    return camera, _poses(views, rvecs, tvecs), []


_ILL_CONDITIONED = re.compile(r"CALIB_CHECK_COND.*?input array\s+(\d+)", re.IGNORECASE | re.DOTALL)


def _solve_fisheye(
    views: Sequence[BoardView], object_points: np.ndarray, size: tuple[int, int]
) -> tuple[CameraModel, Poses, list[str]]:
    """cv2.fisheye.calibrate; a view OpenCV calls ill-conditioned (CALIB_CHECK_COND) is dropped and the solve retried."""
    flags = (
        cv2.fisheye.CALIB_RECOMPUTE_EXTRINSIC
        | cv2.fisheye.CALIB_CHECK_COND
        | cv2.fisheye.CALIB_FIX_SKEW
    )
    criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 200, 1e-12)
    remaining = list(views)
    dropped: list[str] = []
    obj_single = object_points.reshape(-1, 1, 3).astype(np.float64)
    while len(remaining) >= MIN_IMAGES:
        obj = [obj_single] * len(remaining)
        img = [v.found_corners_px.reshape(-1, 1, 2).astype(np.float64) for v in remaining]
        try:
            _rms, K, D, rvecs, tvecs = cv2.fisheye.calibrate(
                obj, img, size, np.eye(3), np.zeros(4), flags=flags, criteria=criteria
            )
        except cv2.error as exc:
            match = _ILL_CONDITIONED.search(str(exc))
            if match is None or int(match.group(1)) >= len(remaining):
                raise CalibrationError(f"fisheye calibration failed ({_first_line(exc)})") from None
            bad = remaining.pop(int(match.group(1)))
            log.info("%s: ill-conditioned view; retrying without it", bad.name)
            dropped.append(bad.name)
            continue
        camera = CameraModel("fisheye", size[0], size[1], K, np.asarray(D).reshape(-1))
        return camera, _poses(remaining, rvecs, tvecs), dropped
    raise CalibrationError(
        f"fisheye calibration is ill-conditioned with every subset of the images "
        f"({len(dropped)} views dropped); take more photos with the board at different angles"
    )


def _poses(views: Sequence[BoardView], rvecs, tvecs) -> Poses:
    return {
        v.name: (
            np.asarray(r, dtype=np.float64).reshape(3),
            np.asarray(t, dtype=np.float64).reshape(3),
        )
        for v, r, t in zip(views, rvecs, tvecs, strict=True)
    }


def _residuals_px(
    camera: CameraModel,
    view: BoardView,
    pose: tuple[np.ndarray, np.ndarray],
    object_points: np.ndarray,
) -> np.ndarray:
    """Projected minus detected corners, ``(N,2)`` px, for the view's solved board pose."""
    R, _ = cv2.Rodrigues(pose[0])
    points_camera = object_points @ R.T + pose[1]
    return camera.project(points_camera) - view.found_corners_px


def _rms(residuals: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.sum(residuals**2, axis=1))))


def _outliers(errors: dict[str, float], *, factor: float, min_px: float) -> list[str]:
    """Names whose error is far above the median (both ``factor`` x median and ``min_px``), worst first."""
    if len(errors) < MIN_IMAGES + 1:
        return []
    median = float(np.median(list(errors.values())))
    limit = max(factor * median, min_px)
    return sorted((n for n, e in errors.items() if e > limit), key=lambda n: -errors[n])


# --------------------------------------------------------------------------- warnings
def _warnings(
    coverage: Coverage, *, model: str, n_used: int, camera: CameraModel
) -> tuple[str, ...]:
    warnings = []
    if n_used < RECOMMENDED_IMAGES:
        warnings.append(
            f"only {n_used} images used; {RECOMMENDED_IMAGES}-30 sharp photos from varied angles give a more reliable calibration"
        )
    cols, rows = coverage.cells
    if coverage.fraction < 0.7:
        warnings.append(
            f"board corners cover only {coverage.fraction:.0%} of the image ({cols}x{rows} cells); "
            "add photos with the board near the edges and corners of the image"
        )
    if model == "fisheye" and coverage.border_fraction < 0.6:
        warnings.append(
            f"board corners reach only {coverage.border_fraction:.0%} of the image border; a fisheye's distortion "
            "is strongest there, so add photos with the board at the edges"
        )
    if coverage.missing_corners:
        warnings.append(
            f"no board corners in the {', '.join(coverage.missing_corners)} corner(s) of the image"
        )
    if abs(camera.K[0, 0] / camera.K[1, 1] - 1.0) > 0.05:
        warnings.append(
            f"fx/fy = {camera.K[0, 0] / camera.K[1, 1]:.3f} differs from 1 by more than 5 %; check the photos"
        )
    return tuple(warnings)


# --------------------------------------------------------------------------- rig file
def update_rig_camera(result: IntrinsicsResult, path: str | Path, *, force: bool = False) -> Rig:
    """Write ``result.camera`` (and the ``intrinsics`` report section) into the rig file at ``path``.

    A new file gets a rig with only the camera and the default crosshair.  An
    existing file keeps all its other sections.  If the file already records a
    better calibration, CalibrationError is raised unless ``force``: one with a
    lower RMS error, or one from more images that covered more of the frame
    (RMS alone is not comparable across photo sets: fewer views fit more
    tightly).  Returns the rig as written.
    """
    path = Path(path)
    section = result.report_section()
    if not path.exists():
        rig = Rig(
            camera=result.camera,
            crosshair=Crosshair(),
            extra={INTRINSICS_SECTION: section},
            source=str(path),
        )
        save_rig(rig, path)
        return rig
    rig = load_rig(path)
    previous = rig.extra.get(INTRINSICS_SECTION)
    reason = _better_previous(previous, section) if isinstance(previous, dict) else None
    if reason is not None and not force:
        raise CalibrationError(
            f"{path} already holds a better calibration ({reason}); not overwritten (use --force to replace it)"
        )
    if rig.topdown is not None and not np.allclose(rig.camera.K, result.camera.K, rtol=1e-6):
        log.warning(
            "%s: topdown was calibrated with the previous intrinsics; run 'groundgazer calibrate topdown' again",
            path,
        )
    extra = dict(rig.extra)
    extra[INTRINSICS_SECTION] = section
    updated = replace(rig.with_camera(result.camera), extra=extra)
    save_rig(updated, path)
    return updated


# --------------------------------------------------------------------------- helpers
def _better_previous(previous: dict, new: dict) -> str | None:
    """Why the stored calibration beats the new one, or None."""

    def number(section: dict, key: str) -> float | None:
        value = section.get(key)
        return (
            float(value) if isinstance(value, int | float) and not isinstance(value, bool) else None
        )

    old_rms, new_rms = number(previous, "rms_px"), number(new, "rms_px")
    if old_rms is not None and new_rms is not None and old_rms < new_rms:
        return f"RMS {old_rms:.3f} px < {new_rms:.3f} px"
    old_n, new_n = number(previous, "images_used"), number(new, "images_used")
    old_cov, new_cov = number(previous, "coverage"), number(new, "coverage")
    if None not in (old_n, new_n, old_cov, new_cov) and old_n > new_n and old_cov > new_cov:  # type: ignore[operator]
        return f"{old_n:.0f} images covering {old_cov:.0%} of the frame vs {new_n:.0f} covering {new_cov:.0%}"
    return None


def _check_arguments(*, board: tuple[int, int], square_m: float, model: str) -> None:
    if model not in CAMERA_MODELS:
        raise CalibrationError(f"model: expected fisheye or pinhole, got {model!r}")
    if len(board) != 2 or min(board) < 2:
        raise CalibrationError(
            f"board: expected inner corners COLSxROWS, each at least 2, got {board!r}"
        )
    if not square_m > 0:
        raise CalibrationError(f"square size: expected a positive length, got {square_m!r}")


def _common_size(views: Sequence[BoardView]) -> tuple[int, int]:
    first = views[0]
    for view in views[1:]:
        if view.image_size != first.image_size:
            raise CalibrationError(
                f"images differ in size: {first.name} is {first.image_size[0]}x{first.image_size[1]}, "
                f"{view.name} is {view.image_size[0]}x{view.image_size[1]} (calibrate one camera at one resolution)"
            )
    return first.image_size


def _summary(rejected: dict[str, str]) -> str:
    if not rejected:
        return "none"
    reasons: dict[str, int] = {}
    for reason in rejected.values():
        key = reason.split(" (")[0]
        reasons[key] = reasons.get(key, 0) + 1
    return ", ".join(f"{count} {reason}" for reason, count in reasons.items())


def _first_line(exc: Exception) -> str:
    text = str(exc).strip().splitlines()
    return text[-1].strip() if text else type(exc).__name__
