"""Where the crosshair and its square are, in a frame nothing is calibrated for yet.

The first two steps of ``calibrate topdown`` (``groundgazer.calibrate.topdown``): the laser
crosshair found roughly over the whole frame (``find_laser_seed``), and the four raw-pixel
corners of one chessboard square beside it (``find_crosshair_square``: chessboard saddles,
the lattice hypothesis most of them agree with), or the four corners a person gave, refined
(``refine_given_corners``).  Glare and marker ink are kept out of both, and a failure names
them.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import cv2
import numpy as np

from groundgazer.camera import CameraModel
from groundgazer.errors import CalibrationError
from groundgazer.geometry import apply_homography
from groundgazer.localize.crosshair import DEFAULT_FLOOR_BGR, laser_coefficients
from groundgazer.localize.masking import ink_pixels


def find_laser_seed(image: np.ndarray, *, min_pixels: int = 200) -> np.ndarray:
    """Rough raw pixel of the laser crosshair centre: laser-signal mask, two RANSAC lines, intersection."""
    small = cv2.resize(image, None, fx=0.5, fy=0.5, interpolation=cv2.INTER_AREA).astype(np.float32)
    a, b = laser_coefficients(*DEFAULT_FLOOR_BGR)
    signal = small[..., 1] - a * small[..., 2] - b * small[..., 0]
    clipped = clipped_glare(small)
    signal[clipped] = 0.0  # glare is white, not green: it would swamp the threshold
    threshold = max(12.0, float(np.percentile(signal, 99.5)) * 0.5)
    v, u = np.nonzero(signal > threshold)
    if len(u) < min_pixels // 4:
        if clipped.mean() > 0.05:
            raise CalibrationError(
                f"no laser crosshair found, and {100 * clipped.mean():.0f} % of the frame is "
                "clipped by glare; take the frame at another spot (or dim the lamps)"
            )
        raise CalibrationError(
            "no laser crosshair in the image (nothing green enough); use --virtual for a rig without laser"
        )
    points = np.column_stack([u, v]).astype(np.float64)
    centre = np.median(points, axis=0)
    rng = np.random.default_rng(0)
    lines = []
    remaining = points[np.linalg.norm(points - centre, axis=1) < 200]
    for _ in range(2):
        line = _ransac_line(remaining, rng, tolerance=3.0)
        if line is None:
            raise CalibrationError("the laser crosshair's two lines were not found")
        point, direction, inliers = line
        lines.append((point, direction))
        remaining = remaining[~inliers]
    (p1, d1), (p2, d2) = lines
    A = np.column_stack([d1, -d2])
    if abs(np.linalg.det(A)) < 0.3:
        raise CalibrationError(
            "the laser lines found are nearly parallel; is the crosshair in view?"
        )
    t = np.linalg.solve(A, p2 - p1)
    seed_small = p1 + t[0] * d1
    # half-resolution pixel -> full-resolution pixel (OpenCV pixel centres)
    return seed_small * 2.0 + 0.5


def _ransac_line(
    points: np.ndarray, rng: np.random.Generator, *, tolerance: float, trials: int = 300
) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    if len(points) < 20:
        return None
    best = None
    best_count = 0
    for _ in range(trials):
        i, j = rng.choice(len(points), 2, replace=False)
        d = points[j] - points[i]
        n = np.linalg.norm(d)
        if n < 10:
            continue
        d /= n
        normal = np.array([-d[1], d[0]])
        inliers = np.abs((points - points[i]) @ normal) < tolerance
        count = int(inliers.sum())
        if count > best_count:
            best, best_count = (points[i], d, inliers), count
    if best is None or best_count < 20:
        return None
    point, _, inliers = best
    sel = points[inliers]
    centre = sel.mean(axis=0)
    _, _, vt = np.linalg.svd(sel - centre)
    direction = vt[0]
    normal = np.array([-direction[1], direction[0]])
    inliers = np.abs((points - centre) @ normal) < tolerance
    return centre, direction, inliers


# ---------------------------------------------------------------- the square
SATURATED_DN = 250  # a pixel at or above this in blue and red is clipped (glare): nothing to fit
HIT_LATTICE = (
    0.12  # a saddle within this many squares of a hypothesis' lattice point agrees with it
)
HYPOTHESIS_REACH = 4.5  # squares from the hypothesis' square within which agreeing saddles count
NEAREST_SADDLES = 12  # hypotheses are squares of four of the saddles nearest the crosshair
MIN_AGREEING = 8  # fewer agreeing saddles than this: no lattice is trusted


def clipped_glare(bgr: np.ndarray) -> np.ndarray:
    """``(rows, cols)`` bool: clipped by glare.  Glare adds to every channel, so blue and red
    clip together; the green laser line alone clips only green, and is no glare."""
    return np.minimum(bgr[..., 0], bgr[..., 2]) >= SATURATED_DN


@dataclass(frozen=True)
class Saddles:
    """Chessboard X-corner candidates: raw pixels ``(N,2)``, and where nothing can be found:
    ``clipped_px`` / ``ink_px`` ``(M,2)``, quarter-scale sample points (raw pixels) that are
    saturated by glare or lie on marker ink (for naming the cause of a failure)."""

    px: np.ndarray
    clipped_px: np.ndarray
    ink_px: np.ndarray


def find_crosshair_square(
    image: np.ndarray,
    seed_px: np.ndarray,
    camera: CameraModel,
    *,
    radius_px: int = 600,
) -> np.ndarray:
    """Four raw-pixel corners of one chessboard square near ``seed_px`` (unordered), the square
    of the lattice hypothesis most saddles agree with.

    Every convex quadrilateral of four of the saddles nearest ``seed_px`` is a hypothesis: a
    homography from the unit square to it (in undistorted normalized coordinates) predicts
    the whole lattice, and the saddles that land near its integer points agree.  Saddles on
    glare and on marker ink are not candidates at all (``chessboard_saddles``).  A quad of
    two squares or a sheared one (unit area, other lattice vectors) is followed by fewer
    saddles or by as many; of those within 15 % of the best, the smallest perimeter is the
    square (a shear's is longer).  The crosshair's own square need not be seen: glare or a
    marker beside it costs only its corners.
    """
    saddles = chessboard_saddles(image, seed_px, radius_px=radius_px)
    normalized = camera.undistort_normalized(saddles.px) if len(saddles.px) else saddles.px
    finite = np.isfinite(normalized).all(axis=1) if len(normalized) else np.zeros(0, bool)
    px, normalized = saddles.px[finite], normalized[finite]
    if len(px) < 4:
        raise CalibrationError(_few_corners_reason(len(px), saddles))
    # nearest on the floor, roughly: a fisheye crowds the far rows together in pixels
    seed_normalized = camera.undistort_normalized(np.asarray(seed_px, dtype=np.float64)[None])[0]
    order = np.argsort(np.linalg.norm(normalized - seed_normalized, axis=1))[:NEAREST_SADDLES]
    unit = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], dtype=np.float32)
    hypotheses: list[tuple[int, float, np.ndarray]] = []
    for quad in itertools.combinations(order, 4):
        ring = np.array(quad)[_around(px[list(quad)])]
        corners = px[ring]
        if not _convex(corners):
            continue
        sides = np.linalg.norm(corners - np.roll(corners, -1, axis=0), axis=1)
        if sides.min() < 8 or sides.max() > 3.0 * sides.min():
            continue
        quad_normalized = normalized[ring]
        H = cv2.getPerspectiveTransform(unit, quad_normalized.astype(np.float32))
        try:
            lattice = apply_homography(np.linalg.inv(H), normalized)
        except np.linalg.LinAlgError:
            continue
        nearest = np.round(lattice)
        off = np.abs(lattice - nearest).max(axis=1)
        near = np.abs(lattice - 0.5).max(axis=1) <= HYPOTHESIS_REACH
        # distinct lattice points: a hypothesis of huge squares puts every saddle near (0, 0)
        hits = len({tuple(ij) for ij in nearest[(off < HIT_LATTICE) & near]})
        perimeter = float(
            np.linalg.norm(quad_normalized - np.roll(quad_normalized, -1, axis=0), axis=1).sum()
        )
        hypotheses.append((hits, perimeter, corners))
    best_hits = max((h for h, _, _ in hypotheses), default=0)
    if best_hits < MIN_AGREEING:
        raise CalibrationError(_few_corners_reason(best_hits, saddles))
    close = [h for h in hypotheses if h[0] >= 0.85 * best_hits]
    _, _, corners = min(close, key=lambda h: h[1])
    return corners


def _few_corners_reason(found: int, saddles: Saddles) -> str:
    clipped, ink = len(saddles.clipped_px), len(saddles.ink_px)
    cause = []
    if clipped:
        cause.append(f"{clipped} of the nearby floor samples saturated by glare")
    if ink:
        cause.append(f"{ink} on marker ink")
    why = f" ({'; '.join(cause)})" if cause else ""
    return (
        f"only {found} chessboard corners agree on a lattice near the crosshair{why}; "
        "take the frame at another spot or give the square's corners with --corners"
    )


def chessboard_saddles(image: np.ndarray, centre_px: np.ndarray, *, radius_px: int) -> Saddles:
    """Chessboard X-corners within ``radius_px`` of ``centre_px`` (Hessian saddles at 1/4
    scale, refined at full scale), none on saturated glare or marker ink."""
    h, w = image.shape[:2]
    x0, y0 = max(0, int(centre_px[0]) - radius_px), max(0, int(centre_px[1]) - radius_px)
    x1, y1 = min(w, int(centre_px[0]) + radius_px), min(h, int(centre_px[1]) + radius_px)
    crop = np.ascontiguousarray(image[y0:y1, x0:x1])
    small_bgr = cv2.resize(crop, None, fx=0.25, fy=0.25, interpolation=cv2.INTER_AREA)
    small = small_bgr[..., 2].astype(np.float32)
    # glare: any clipped pixel in a quarter-scale cell spoils a corner there (and a few cells on)
    clipped_full = clipped_glare(crop).astype(np.uint8)
    clipped_small = cv2.resize(
        clipped_full, (small.shape[1], small.shape[0]), interpolation=cv2.INTER_AREA
    )
    clipped = clipped_small > 0
    # marker ink: about 25 mm of floor is ~10 quarter-scale pixels at this camera's scale
    ink = ink_pixels(small_bgr, local_max_px=11)
    blocked = cv2.dilate(
        (clipped | ink).astype(np.uint8), cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (7, 7))
    ).astype(bool)
    smooth = cv2.GaussianBlur(small, (0, 0), 2.0)
    dxx = cv2.Sobel(smooth, cv2.CV_32F, 2, 0, ksize=3)
    dyy = cv2.Sobel(smooth, cv2.CV_32F, 0, 2, ksize=3)
    dxy = cv2.Sobel(smooth, cv2.CV_32F, 1, 1, ksize=3)
    strength = -(dxx * dyy - dxy * dxy)
    strength[blocked] = 0.0
    peak = cv2.dilate(strength, np.ones((7, 7), np.uint8))
    top = float(strength.max())

    def raw(ys: np.ndarray, xs: np.ndarray) -> np.ndarray:
        return np.column_stack([xs, ys]).astype(np.float64) * 4.0 + 1.5 + np.array([x0, y0])

    clipped_px, ink_px = raw(*np.nonzero(clipped)), raw(*np.nonzero(ink & ~clipped))
    if top <= 0:
        return Saddles(np.zeros((0, 2)), clipped_px, ink_px)
    ys, xs = np.nonzero((strength >= peak) & (strength > 0.15 * top))
    return Saddles(refine_given_corners(image, raw(ys, xs), drop_failed=True), clipped_px, ink_px)


def refine_given_corners(
    image: np.ndarray, corners_px: np.ndarray, *, drop_failed: bool = False
) -> np.ndarray:
    red = np.ascontiguousarray(image[..., 2])
    out = []
    spacing = _typical_spacing(corners_px) if len(corners_px) >= 2 else 100.0
    half = int(np.clip(0.07 * spacing, 4, 14))
    h, w = red.shape
    criteria = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 40, 0.01)
    for p in corners_px:
        if not (half + 2 <= p[0] < w - half - 2 and half + 2 <= p[1] < h - half - 2):
            if drop_failed:
                continue
            raise CalibrationError(f"corner {p.round(1).tolist()} is too close to the image border")
        q = cv2.cornerSubPix(
            red, p.reshape(1, 1, 2).astype(np.float32), (half, half), (-1, -1), criteria
        )
        q = q.reshape(2).astype(np.float64)
        if drop_failed and np.linalg.norm(q - p) > 2 * half:
            continue
        out.append(q)
    return np.array(out).reshape(-1, 2)


def _typical_spacing(points: np.ndarray) -> float:
    if len(points) < 2:
        return 100.0
    d = np.linalg.norm(points[:, None] - points[None], axis=2)
    d[d == 0] = np.inf
    return float(np.median(d.min(axis=1)))


def _sort_around(points: np.ndarray) -> np.ndarray:
    return points[_around(points)]


def _around(points: np.ndarray) -> np.ndarray:
    """Indices that sort ``points`` (N,2) by angle around their centre."""
    c = points.mean(axis=0)
    return np.argsort(np.arctan2(points[:, 1] - c[1], points[:, 0] - c[0]))


def _area(poly: np.ndarray) -> float:
    x, y = poly[:, 0], poly[:, 1]
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))


def _convex(poly: np.ndarray) -> bool:
    d = np.roll(poly, -1, axis=0) - poly
    cross = d[:, 0] * np.roll(d, -1, axis=0)[:, 1] - d[:, 1] * np.roll(d, -1, axis=0)[:, 0]
    return bool(np.all(cross > 0) or np.all(cross < 0))


def square_contains(square: np.ndarray, point: np.ndarray) -> bool:
    """``point`` lies inside the quadrilateral of the four ``square`` corners (any order)."""
    poly = _sort_around(square)
    return (
        cv2.pointPolygonTest(
            poly.astype(np.float32).reshape(-1, 1, 2), (float(point[0]), float(point[1])), False
        )
        > 0
    )


def order_square(square: np.ndarray, camera: CameraModel) -> np.ndarray:
    """Sort the four corners so that lattice (0,0), (1,0), (1,1), (0,1) run counter-clockwise on the floor.

    A camera seeing the floor from above mirrors it in (x/z, y/z) (image y points
    down), so counter-clockwise on the floor is a negative shoelace area there.
    """
    ordered = _sort_around(square)
    normalized = camera.undistort_normalized(ordered)
    if not np.isfinite(normalized).all():
        raise CalibrationError("a corner of the square is outside the camera model's valid range")
    if _area(normalized) > 0:
        ordered = ordered[::-1]
    return ordered


__all__ = [
    "Saddles",
    "chessboard_saddles",
    "clipped_glare",
    "find_crosshair_square",
    "find_laser_seed",
    "order_square",
    "refine_given_corners",
    "square_contains",
]
