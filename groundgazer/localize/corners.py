"""Sub-pixel chessboard corners in the RAW image and the local lattice homography.

Corners are refined with ``cv2.cornerSubPix`` on small red-channel patches of
the raw frame (no resampling loss; red has the best blue/white contrast and
is least touched by the green laser), checked to be X-corners (the four
quadrants alternate dark/bright), and fitted with one homography from integer
lattice indices to undistorted normalized coordinates.  The floor is a plane,
so that homography is exact for any camera pose: it absorbs camera vibration
(pitch, roll, height jitter) that the nominal calibration cannot.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import cv2
import numpy as np

from groundgazer.camera import CameraModel
from groundgazer.cvcompat import as_cv_points, points2
from groundgazer.geometry import apply_homography
from groundgazer.jpeg import PixelBox
from groundgazer.localize.regions import require_inside

_SUBPIX_CRITERIA = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 30, 0.005)
QUADRANT_OFFSET = 0.15  # quadrant test points at +-0.15 squares along both lattice axes
_QUADRANT_STEPS = (
    np.array([[0, 0], [1, 1], [-1, 1], [-1, -1], [1, -1]], dtype=np.float64) * QUADRANT_OFFSET
)


def corner_and_quadrant_points(
    lattice_idx: np.ndarray, offsets: np.ndarray | None = None
) -> np.ndarray:
    """Lattice points ``(N*5,2)``: each corner followed by its four quadrant test points
    (++, -+, --, +-), the layout ``candidates_from_quadrants`` takes once mapped to pixels.
    ``offsets`` ``(N,)``: each corner's test points at +-offset squares along both axes
    (default ``QUADRANT_OFFSET``; closer for a corner next to a marker's sheet)."""
    idx = np.asarray(lattice_idx, dtype=np.float64).reshape(-1, 2)
    steps = _QUADRANT_STEPS[None] / QUADRANT_OFFSET
    scale = QUADRANT_OFFSET if offsets is None else np.asarray(offsets, dtype=np.float64)
    return (idx[:, None, :] + steps * np.reshape(scale, (-1, 1, 1))).reshape(-1, 2)


@dataclass(frozen=True)
class CornerCandidates:
    """Corners to refine: lattice indices ``(N,2)``, predicted raw pixels ``(N,2)``,
    quadrant test points ``(N,4,2)`` (order ++, -+, --, +- in lattice axes), and
    cornerSubPix half windows ``(N,)`` px."""

    lattice: np.ndarray
    predicted_px: np.ndarray
    quadrants_px: np.ndarray
    half_window_px: np.ndarray

    def __post_init__(self) -> None:
        n = len(self.lattice)
        if self.lattice.shape != (n, 2) or self.predicted_px.shape != (n, 2):
            raise ValueError(
                f"lattice and predicted_px must be (N,2), got {self.lattice.shape}, {self.predicted_px.shape}"
            )
        if self.quadrants_px.shape != (n, 4, 2) or self.half_window_px.shape != (n,):
            raise ValueError(
                f"quadrants_px must be (N,4,2) and half_window_px (N,), got {self.quadrants_px.shape}, {self.half_window_px.shape}"
            )

    def subset(self, keep: np.ndarray) -> CornerCandidates:
        return CornerCandidates(
            self.lattice[keep],
            self.predicted_px[keep],
            self.quadrants_px[keep],
            self.half_window_px[keep],
        )


@dataclass(frozen=True)
class RefinedCorners:
    """Accepted corners: lattice indices ``(N,2)`` int, raw pixels ``(N,2)``, undistorted
    normalized coordinates ``(N,2)``, the colour vote (+1 where lattice square (0, 0)
    looked dark = blue, -1 bright), and the mean BGR of the dark and of the bright
    quadrants ``(N,3)`` each (the floor's two colours as this frame shows them)."""

    lattice: np.ndarray
    px: np.ndarray
    normalized: np.ndarray
    dark_vote: np.ndarray
    dark_bgr: np.ndarray
    bright_bgr: np.ndarray

    def __post_init__(self) -> None:
        n = len(self.lattice)
        if (
            self.lattice.shape != (n, 2)
            or self.px.shape != (n, 2)
            or self.normalized.shape != (n, 2)
        ):
            raise ValueError("RefinedCorners: lattice, px and normalized must be (N,2)")
        if (
            self.dark_vote.shape != (n,)
            or self.dark_bgr.shape != (n, 3)
            or self.bright_bgr.shape != (n, 3)
        ):
            raise ValueError(
                "RefinedCorners: dark_vote must be (N,), dark_bgr and bright_bgr (N,3)"
            )

    @classmethod
    def empty(cls) -> RefinedCorners:
        z2, z3 = np.zeros((0, 2)), np.zeros((0, 3))
        return cls(np.zeros((0, 2), dtype=np.int64), z2, z2, np.zeros(0), z3, z3)

    def subset_where(self, keep: np.ndarray) -> RefinedCorners:
        return RefinedCorners(
            self.lattice[keep],
            self.px[keep],
            self.normalized[keep],
            self.dark_vote[keep],
            self.dark_bgr[keep],
            self.bright_bgr[keep],
        )

    def concat(self, other: RefinedCorners) -> RefinedCorners:
        return RefinedCorners(
            np.vstack([self.lattice, other.lattice]).astype(np.int64),
            np.vstack([self.px, other.px]),
            np.vstack([self.normalized, other.normalized]),
            np.concatenate([self.dark_vote, other.dark_vote]),
            np.vstack([self.dark_bgr, other.dark_bgr]),
            np.vstack([self.bright_bgr, other.bright_bgr]),
        )


def candidates_from_quadrants(
    lattice: np.ndarray,
    corner_and_quadrants_px: np.ndarray,
    *,
    window_frac: float,
    window_px: tuple[int, int],
    offsets: np.ndarray | None = None,
) -> CornerCandidates:
    """Build candidates from ``(N,5,2)`` pixels: each corner followed by its four quadrant points.

    The half window follows the local square size in pixels (quadrant points lie
    ``offsets`` squares, default 0.15, from the corner along both axes).
    """
    pts = np.asarray(corner_and_quadrants_px, dtype=np.float64).reshape(-1, 5, 2)
    corner = pts[:, 0]
    quads = pts[:, 1:]
    ok = np.isfinite(pts).all(axis=(1, 2))
    spread = np.linalg.norm(quads - corner[:, None, :], axis=2)
    offset = QUADRANT_OFFSET if offsets is None else np.asarray(offsets, dtype=np.float64)
    square_px = np.where(ok, spread.min(axis=1) / (offset * np.sqrt(2)), 0.0)
    half = np.clip(np.round(window_frac * square_px), window_px[0], window_px[1])
    keep = ok & (window_frac * square_px >= window_px[0])
    return CornerCandidates(
        np.asarray(lattice, dtype=np.int64).reshape(-1, 2)[keep],
        corner[keep],
        quads[keep],
        half[keep].astype(np.float64),
    )


def refine_corners(
    image_bgr: np.ndarray,
    candidates: CornerCandidates,
    camera: CameraModel,
    *,
    max_shift_frac: float,
    min_contrast: float,
    readable: PixelBox | None = None,
) -> tuple[RefinedCorners, np.ndarray]:
    """cornerSubPix each candidate on a red-channel patch; keep X-corners that did not wander.

    Returns the accepted corners and the ``(N,)`` bool acceptance mask over the candidates.
    ``readable``: the only pixels of ``image_bgr`` that were decoded (None: all of them); a
    patch or quadrant point outside it raises ``OutsideRegion``.
    """
    h, w = image_bgr.shape[:2]
    n = len(candidates.lattice)
    refined = np.full((n, 2), np.nan)
    for k in range(n):
        half = int(candidates.half_window_px[k])
        u, v = candidates.predicted_px[k]
        margin = half + int(np.ceil(max_shift_frac * half)) + 3
        x0, y0 = int(np.floor(u)) - margin, int(np.floor(v)) - margin
        x1, y1 = int(np.floor(u)) + margin + 2, int(np.floor(v)) + margin + 2
        if x0 < 0 or y0 < 0 or x1 > w or y1 > h:
            continue
        require_inside(readable, PixelBox(x0, y0, x1, y1))
        patch = np.ascontiguousarray(image_bgr[y0:y1, x0:x1, 2])
        start = np.array([[[u - x0, v - y0]]], dtype=np.float32)
        out = cv2.cornerSubPix(patch, start.copy(), (half, half), (-1, -1), _SUBPIX_CRITERIA)
        if np.array_equal(out, start):
            continue  # cornerSubPix hands back the start point when it wandered off (OpenCV resets it)
        refined[k] = points2(out)[0] + (x0, y0)
    shift = np.linalg.norm(refined - candidates.predicted_px, axis=1)
    accepted = np.isfinite(shift) & (shift <= max_shift_frac * candidates.half_window_px)
    if not accepted.any():
        return RefinedCorners.empty(), accepted
    delta = refined[accepted] - candidates.predicted_px[accepted]
    quads = candidates.quadrants_px[accepted] + delta[:, None, :]
    require_inside(readable, PixelBox.covering(np.round(quads), margin=0, size=(w, h)))
    bgr = _sample_bgr(image_bgr, quads.reshape(-1, 2)).reshape(-1, 4, 3)
    saddle, dark_vote, dark_bgr, bright_bgr = _saddle_test(
        bgr, candidates.lattice[accepted], min_contrast=min_contrast
    )
    rows = np.flatnonzero(accepted)
    accepted[rows[~saddle]] = False
    px = refined[accepted]
    corners = RefinedCorners(
        candidates.lattice[accepted],
        px,
        camera.undistort_normalized(px),
        dark_vote[saddle],
        dark_bgr[saddle],
        bright_bgr[saddle],
    )
    return corners, accepted


def _sample_bgr(image_bgr: np.ndarray, px: np.ndarray) -> np.ndarray:
    """Nearest-pixel BGR values ``(N,3)`` float at ``(N,2)`` pixels (NaN outside the image)."""
    h, w = image_bgr.shape[:2]
    ij = np.round(px).astype(np.int64)
    inside = (ij[:, 0] >= 0) & (ij[:, 1] >= 0) & (ij[:, 0] < w) & (ij[:, 1] < h)
    out = np.full((len(px), 3), np.nan)
    out[inside] = image_bgr[ij[inside, 1], ij[inside, 0]]
    return out


def _saddle_test(
    bgr: np.ndarray, lattice: np.ndarray, *, min_contrast: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """X-corner test on quadrant colours ``(N,4,3)`` BGR (order ++, -+, --, +-).

    ++ and -- are one colour, -+ and +- the other; in red, the classes must
    differ by ``min_contrast`` and each class must be consistent.  Also returns
    the vote for the colour of lattice square (0, 0) (quadrant ++ of corner
    (a, b) is square (a, b), whose colour equals that of (0, 0) when a + b is
    even) and the mean BGR of the dark and the bright class.
    """
    red = bgr[..., 2]
    a = red[:, [0, 2]]
    b = red[:, [1, 3]]
    diff = a.mean(axis=1) - b.mean(axis=1)
    spread = np.maximum(np.abs(a[:, 0] - a[:, 1]), np.abs(b[:, 0] - b[:, 1]))
    with np.errstate(invalid="ignore"):
        ok = np.isfinite(diff) & (np.abs(diff) >= min_contrast) & (spread <= 0.5 * np.abs(diff))
    plusplus_dark = diff < 0
    same_as_origin = (lattice.sum(axis=1) % 2) == 0
    origin_dark = plusplus_dark == same_as_origin
    class_a = bgr[:, [0, 2]].mean(axis=1)
    class_b = bgr[:, [1, 3]].mean(axis=1)
    dark_bgr = np.where(plusplus_dark[:, None], class_a, class_b)
    bright_bgr = np.where(plusplus_dark[:, None], class_b, class_a)
    return ok, np.where(origin_dark, 1.0, -1.0), dark_bgr, bright_bgr


@dataclass(frozen=True)
class LatticeHomography:
    """``H_normalized_lattice``: lattice coordinates (squares) -> undistorted normalized camera coordinates.

    ``residual_px``: RMS reprojection error of the inlier corners in raw pixels.
    """

    H_normalized_lattice: np.ndarray
    inliers: np.ndarray  # (N,) bool over the fitted corners
    residual_px: float

    @property
    def H_lattice_normalized(self) -> np.ndarray:
        return np.linalg.inv(self.H_normalized_lattice)


def fit_lattice_homography(
    corners: RefinedCorners, camera: CameraModel, *, min_corners: int, outlier_px: float
) -> LatticeHomography | None:
    """Least-squares homography from lattice indices to normalized corners, with outlier rejection.

    Residuals are measured in raw pixels (through the camera model); a corner
    is an outlier above max(``outlier_px``, 3.5 robust sigma).  Returns None with
    fewer than ``min_corners`` inliers or a degenerate layout.
    """
    n = len(corners.lattice)
    if n < min_corners or not _spans_two_dimensions(corners.lattice):
        return None
    finite = np.isfinite(corners.normalized).all(axis=1)
    inliers = finite.copy()
    src = corners.lattice.astype(np.float64)
    H = None
    residual = np.full(n, np.inf)
    for _ in range(3):
        if inliers.sum() < min_corners or not _spans_two_dimensions(corners.lattice[inliers]):
            return None
        H, _ = cv2.findHomography(
            as_cv_points(src[inliers]), as_cv_points(corners.normalized[inliers]), 0
        )
        if H is None:
            return None
        reprojected = camera.distort_normalized(apply_homography(H, src))
        residual = np.where(finite, np.linalg.norm(reprojected - corners.px, axis=1), np.inf)
        sigma = 1.4826 * np.median(residual[inliers])
        new_inliers = residual <= max(outlier_px, 3.5 * sigma)
        if np.array_equal(new_inliers, inliers):
            break
        inliers = new_inliers
    if H is None or inliers.sum() < min_corners:
        return None
    rms = float(np.sqrt(np.mean(residual[inliers] ** 2)))
    return LatticeHomography(H / H[2, 2], inliers, rms)


def weighted_homography(src: np.ndarray, dst: np.ndarray, weights: np.ndarray) -> np.ndarray | None:
    """The homography ``dst ~ H src`` minimising the weighted algebraic error (Hartley-normalised
    DLT, each point's two equations scaled by the square root of its weight); None if degenerate.
    ``src``, ``dst`` ``(N,2)``, ``weights`` ``(N,)`` >= 0."""
    src = np.asarray(src, dtype=np.float64)
    dst = np.asarray(dst, dtype=np.float64)
    w = np.sqrt(np.asarray(weights, dtype=np.float64))
    if int((w > 0).sum()) < 4:
        return None

    def normaliser(points: np.ndarray) -> np.ndarray:
        centre = points.mean(axis=0)
        scale = np.sqrt(2.0) / max(float(np.mean(np.linalg.norm(points - centre, axis=1))), 1e-12)
        return np.array([[scale, 0, -scale * centre[0]], [0, scale, -scale * centre[1]], [0, 0, 1]])

    Ts, Td = normaliser(src), normaliser(dst)
    s = apply_homography(Ts, src)
    d = apply_homography(Td, dst)
    x, y, u, v = s[:, 0], s[:, 1], d[:, 0], d[:, 1]
    one, zero = np.ones_like(x), np.zeros_like(x)
    rows_u = np.column_stack([x, y, one, zero, zero, zero, -u * x, -u * y, -u])
    rows_v = np.column_stack([zero, zero, zero, x, y, one, -v * x, -v * y, -v])
    A = np.vstack([rows_u * w[:, None], rows_v * w[:, None]])
    try:
        _, singular, vt = np.linalg.svd(A)
    except np.linalg.LinAlgError:
        return None
    if singular[-2] < 1e-12:
        return None
    H = np.linalg.inv(Td) @ vt[-1].reshape(3, 3) @ Ts
    return H / H[2, 2] if abs(H[2, 2]) > 1e-15 else None


def _spans_two_dimensions(lattice: np.ndarray) -> bool:
    """At least two distinct rows and columns and not all on one line."""
    if len(lattice) < 4:
        return False
    centred = lattice - lattice.mean(axis=0)
    s = np.linalg.svd(centred.astype(np.float64), compute_uv=False)
    return bool(s[-1] > 0.5)


RefineFn = Callable[[np.ndarray, np.ndarray, float, np.ndarray | None], RefinedCorners]


def refiner(
    image_bgr: np.ndarray,
    camera: CameraModel,
    *,
    window_frac: float,
    window_px: tuple[int, int],
    min_contrast: float,
    readable: PixelBox | None = None,
) -> RefineFn:
    """``refine(idx, px5, max_shift_frac, offsets)`` for ``grow_corners``: candidates from each
    corner and its quadrant points ``(N,5,2)`` px (test points ``offsets`` squares out, None:
    the default), refined in ``image_bgr``; the accepted corners."""

    def refine(
        lattice_idx: np.ndarray,
        px5: np.ndarray,
        max_shift_frac: float,
        offsets: np.ndarray | None,
    ) -> RefinedCorners:
        candidates = candidates_from_quadrants(
            lattice_idx, px5, window_frac=window_frac, window_px=window_px, offsets=offsets
        )
        refined, _ = refine_corners(
            image_bgr,
            candidates,
            camera,
            max_shift_frac=max_shift_frac,
            min_contrast=min_contrast,
            readable=readable,
        )
        return refined

    return refine


def grow_corners(
    lattice_idx: np.ndarray,
    first_px: np.ndarray,
    refine: RefineFn,
    camera: CameraModel,
    *,
    min_corners: int,
    outlier_px: float,
    first_shift_frac: float = 1.0,
    later_shift_frac: float = 0.5,
    rounds: int = 4,
    offsets: np.ndarray | None = None,
) -> tuple[RefinedCorners, LatticeHomography | None]:
    """Every corner of ``lattice_idx`` that can be found, grown through the local homography.

    ``first_px`` ``(N,5,2)``: first guesses of each corner and its quadrant points (from a
    coarse lattice, or from a homography of a few known corners; the points ``offsets`` (N,)
    squares out, None: the default); ``refine(idx, px5, max_shift_frac, offsets)`` refines
    candidates (cornerSubPix + X-corner test) and returns the accepted ones.  All corners are tried at their first guesses (a corner may wander up to
    ``first_shift_frac`` of its window), the accepted ones fit a homography, which predicts
    the others better; they are tried again (``later_shift_frac``) until no corner is added.
    A first guess that is poor far from the crosshair (fisheye, vibration) thus costs no
    corner, and no single group of corners (the nearest ones, say) has to be found first.
    Returns the inliers of the final fit (``min_corners`` at least) and the fit, or the
    corners found and None.
    """
    idx = np.asarray(lattice_idx, dtype=np.int64).reshape(-1, 2)
    points = corner_and_quadrant_points(idx, offsets)
    found = refine(
        idx, np.asarray(first_px, dtype=np.float64).reshape(-1, 5, 2), first_shift_frac, offsets
    )
    homography = None
    for _ in range(rounds):
        homography = fit_lattice_homography(
            found, camera, min_corners=min(min_corners, 5), outlier_px=outlier_px
        )
        if homography is None:
            return found, None
        found = found.subset_where(homography.inliers)
        known = {tuple(ij) for ij in found.lattice}
        todo = np.array([tuple(ij) not in known for ij in idx], dtype=bool)
        if not todo.any():
            break
        predicted = camera.distort_normalized(
            apply_homography(homography.H_normalized_lattice, points)
        ).reshape(-1, 5, 2)
        added = refine(
            idx[todo], predicted[todo], later_shift_frac, None if offsets is None else offsets[todo]
        )
        if len(added.lattice) == 0:
            break
        found = found.concat(added)
    final = fit_lattice_homography(found, camera, min_corners=min_corners, outlier_px=outlier_px)
    if final is None:
        return found, None
    kept = found.subset_where(final.inliers)
    return kept, LatticeHomography(
        final.H_normalized_lattice, np.ones(len(kept.lattice), dtype=bool), final.residual_px
    )
