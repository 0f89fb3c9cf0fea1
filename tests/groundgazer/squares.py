"""Chessboard squares in an arbitrary (roughly top-down) image, with the localizer's own stages.

A test helper: it runs the localizer's lattice and corner stages on the real floor-mat
photographs (``test_real_photos.py``), which a rig's windows cannot frame.

The localizer runs its lattice and corner stages in windows of a rig (robot
metres, raw fisheye pixels).  ``detect_squares`` runs the same stages on any
gray image in which the squares look roughly square (a top-down view, a
scan, a pinhole photo from above):

1. grid angle, coherence and phase: ``lattice.estimate_lattice`` on the whole
   image, seen as a window whose "robot metres" are pixels;
2. pitch: unless hinted, the period of the edge positions along both grid
   axes (a 1-D periodogram of the gradient energy ``estimate_lattice`` weighs
   its phase with), the largest period that explains the edges;
3. corners: ``corners.candidates_from_quadrants`` + ``corners.refine_corners``
   (cornerSubPix + X-corner test) from the coarse lattice, then grown through
   ``corners.fit_lattice_homography`` (lattice indices -> pixels, outliers
   dropped) until no corner is added.

Pixels follow OpenCV (centre of the top-left pixel at (0, 0)); x = column,
y = row.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass

import cv2
import numpy as np

from groundgazer.camera import CameraModel
from groundgazer.geometry import apply_homography
from groundgazer.localize.corners import (
    RefinedCorners,
    candidates_from_quadrants,
    corner_and_quadrant_points,
    grow_corners,
    refine_corners,
)
from groundgazer.localize.lattice import estimate_lattice, lattice_mask
from groundgazer.localize.regions import FloorWindow

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class SquareGrid:
    """A chessboard found in an image.

    ``angle_deg``: direction of lattice axis p from image +x (columns), mod 90
    deg, in (-45, 45] (image y points down, so positive is clockwise on screen).
    ``pitch_px``: side of one square in pixels along p and q, measured by the
    homography at the corners' centroid.  ``lattice`` (N,2) int: lattice
    indices of the accepted corners; ``corners_px`` (N,2): their sub-pixel
    positions.  ``H_px_lattice``: lattice indices -> pixels, fitted to all of
    them; ``residual_px``: RMS distance of the corners from it.
    ``coherence`` in [0, 1]: how grid-like the image's gradients are.
    """

    angle_deg: float
    pitch_px: tuple[float, float]
    lattice: np.ndarray
    corners_px: np.ndarray
    H_px_lattice: np.ndarray
    residual_px: float
    coherence: float

    def __post_init__(self) -> None:
        lattice = np.asarray(self.lattice, dtype=np.int64)
        corners = np.asarray(self.corners_px, dtype=np.float64)
        n = len(lattice)
        if lattice.shape != (n, 2) or corners.shape != (n, 2):
            raise ValueError(
                f"SquareGrid: lattice and corners_px must be (N,2), got {lattice.shape}, {corners.shape}"
            )
        H = np.asarray(self.H_px_lattice, dtype=np.float64)
        if H.shape != (3, 3):
            raise ValueError(f"SquareGrid.H_px_lattice: expected (3,3), got {H.shape}")
        object.__setattr__(self, "lattice", lattice)
        object.__setattr__(self, "corners_px", corners)
        object.__setattr__(self, "H_px_lattice", H)

    @property
    def mean_pitch_px(self) -> float:
        return float(np.sqrt(self.pitch_px[0] * self.pitch_px[1]))


def detect_squares(
    gray: np.ndarray,
    *,
    square_px_hint: float | None = None,
    valid: np.ndarray | None = None,
    pitch_range_px: tuple[float, float] = (12.0, 160.0),
    min_corners: int = 12,
    min_coherence: float = 0.15,
    min_contrast: float = 25.0,
    relative_contrast: float = 0.4,
    corner_window_frac: float = 0.12,
    outlier_px: float = 0.8,
) -> SquareGrid | None:
    """Find a chessboard's squares in a gray uint8 image ``(rows, cols)``.

    ``square_px_hint``: the square side in px if known (skips the pitch
    search, which scans ``pitch_range_px``).  ``valid`` (rows, cols) bool:
    the pixels that show the scene (e.g. False outside a warped view); their
    border's gradients are ignored and no corner is sought there.  A corner
    counts only if it is an X-corner whose quadrant classes differ by
    ``min_contrast`` DN and by ``relative_contrast`` times the median of
    the first corners found (one board's corners share their contrast; saddles
    of floor texture are much fainter).  Returns None when the image shows no grid: gradient
    coherence below ``min_coherence`` or fewer than ``min_corners`` corners on
    one homography (RMS-robust, ``outlier_px`` floor).
    """
    if gray.ndim != 2:
        raise ValueError(
            f"detect_squares: expected a gray (rows, cols) image, got shape {gray.shape}"
        )
    if valid is not None and valid.shape != gray.shape:
        raise ValueError(
            f"detect_squares: valid {valid.shape} does not match the image {gray.shape}"
        )
    if square_px_hint is not None and not square_px_hint > 0:
        raise ValueError(f"detect_squares: square_px_hint must be positive, got {square_px_hint}")
    window = _image_window(gray.shape, valid)
    mask = lattice_mask(window)
    channel = gray.astype(np.float32)
    # The angle does not depend on the square size; the phase does.
    first = estimate_lattice(
        channel, window, square_m=square_px_hint or 32.0, mask=mask, min_coherence=min_coherence
    )
    if first is None:
        log.debug("detect_squares: no grid (coherence below %.2f)", min_coherence)
        return None
    pitch = square_px_hint or _pitch_from_edges(channel, first.angle_deg, mask, pitch_range_px)
    if pitch is None:
        return None
    estimate = estimate_lattice(channel, window, square_m=pitch, mask=mask, min_coherence=0.0)
    if estimate is None:
        return None

    bgr = cv2.merge([gray, gray, gray])  # the corner stage reads the red channel
    camera = CameraModel("pinhole", gray.shape[1], gray.shape[0], np.eye(3), np.zeros(0))
    inside = cv2.erode(
        window.valid.astype(np.uint8), np.ones((3, 3), np.uint8), iterations=int(0.3 * pitch) + 1
    ).astype(bool)
    lattice_idx = _lattice_indices_covering(estimate.lattice_from_robot, gray.shape)
    points = corner_and_quadrant_points(lattice_idx)

    def refine(
        px5: np.ndarray, idx: np.ndarray, max_shift_frac: float, contrast_dn: float
    ) -> RefinedCorners:
        ij = np.round(px5.reshape(-1, 2)).astype(np.int64)
        h, w = gray.shape
        ok = (ij[:, 0] >= 0) & (ij[:, 1] >= 0) & (ij[:, 0] < w) & (ij[:, 1] < h)
        ok[ok] = inside[ij[ok, 1], ij[ok, 0]]
        keep = ok.reshape(-1, 5).all(axis=1)
        candidates = candidates_from_quadrants(
            idx[keep], px5[keep], window_frac=corner_window_frac, window_px=(4, 20)
        )
        corners, _ = refine_corners(
            bgr, candidates, camera, max_shift_frac=max_shift_frac, min_contrast=contrast_dn
        )
        return corners.subset_where(_contrast(corners) >= contrast_dn)

    coarse = estimate.robot_from_lattice(points).reshape(-1, 5, 2)  # "robot metres" are pixels here
    first = refine(coarse, lattice_idx, 1.0, min_contrast)
    # One board's corners share their contrast; texture saddles (paving, gravel) are much fainter.
    if len(first.lattice):
        min_contrast = max(min_contrast, relative_contrast * float(np.median(_contrast(first))))
    corners, homography = grow_corners(
        lattice_idx,
        coarse,
        lambda idx, px5, shift, _offsets: refine(px5, idx, shift, min_contrast),
        camera,
        min_corners=min_corners,
        outlier_px=outlier_px,
    )
    if homography is None:
        log.debug("detect_squares: %d corners, no consistent grid", len(corners.lattice))
        return None
    kept_corners = corners
    H = homography.H_normalized_lattice
    return SquareGrid(
        angle_deg=estimate.angle_deg,
        pitch_px=_pitch_at(H, kept_corners.lattice.mean(axis=0)),
        lattice=kept_corners.lattice,
        corners_px=kept_corners.px,
        H_px_lattice=H,
        residual_px=homography.residual_px,
        coherence=estimate.coherence,
    )


def _contrast(corners: RefinedCorners) -> np.ndarray:
    """(N,) DN between the bright and the dark quadrant class (the corner stage's red channel)."""
    return corners.bright_bgr[:, 2] - corners.dark_bgr[:, 2]


def _image_window(shape: tuple[int, ...], valid: np.ndarray | None) -> FloorWindow:
    """The image itself as a ``FloorWindow`` whose robot metres are pixels (identity maps)."""
    rows, cols = int(shape[0]), int(shape[1])
    x, y = np.meshgrid(np.arange(cols, dtype=np.float32), np.arange(rows, dtype=np.float32))
    map1, map2 = cv2.convertMaps(x, y, cv2.CV_16SC2)
    return FloorWindow(
        origin_m=np.zeros(2),
        step_col_m=np.array([1.0, 0.0]),
        step_row_m=np.array([0.0, 1.0]),
        shape=(rows, cols),
        map1=map1,
        map2=map2,
        valid=np.ones((rows, cols), bool) if valid is None else valid.astype(bool),
    )


def _pitch_from_edges(
    channel: np.ndarray,
    angle_deg: float,
    mask: np.ndarray | None,
    pitch_range_px: tuple[float, float],
) -> float | None:
    """Square side in px: period of the edge positions along the grid axes.

    Gradient energy pointing along axis u (within 30 deg, weighted as in
    ``estimate_lattice``) is histogrammed over u = x cos a + y sin a, likewise
    for v; the periodogram |sum h(u) e^{2 pi i u / s}| / sum h of both is
    scanned over s.  Edges at a pitch s also line up at s/2, s/3, ...; the
    strongest period is followed up to twice or three times itself while that is
    still half as strong (periods above s that are not multiples of it cancel).
    """
    img = cv2.GaussianBlur(channel, (0, 0), 1.0)
    gx = cv2.Scharr(img, cv2.CV_32F, 1, 0)
    gy = cv2.Scharr(img, cv2.CV_32F, 0, 1)
    if mask is not None:
        gx *= mask
        gy *= mask
    a = np.deg2rad(angle_deg)
    ca, sa = float(np.cos(a)), float(np.sin(a))
    gu = gx * ca + gy * sa
    gv = gy * ca - gx * sa
    wu = np.maximum(gu * gu - 3 * gv * gv, 0.0).ravel()
    wv = np.maximum(gv * gv - 3 * gu * gu, 0.0).ravel()
    rows, cols = channel.shape
    x, y = np.meshgrid(np.arange(cols, dtype=np.float64), np.arange(rows, dtype=np.float64))
    u = (x * ca + y * sa).ravel()
    v = (y * ca - x * sa).ravel()
    lo, hi = pitch_range_px
    periods = np.geomspace(lo, hi, int(np.ceil(np.log(hi / lo) / np.log(1.005))) + 1)
    strength = np.ones_like(periods)
    for coord, weight in ((u, wu), (v, wv)):
        base = np.floor(coord.min())
        hist = np.bincount((coord - base).astype(np.int64), weights=weight)
        total = hist.sum()
        if total <= 0:
            return None
        pos = np.arange(len(hist)) + 0.5 + base
        phasors = np.exp(2j * np.pi * pos[None, :] / periods[:, None])
        strength *= np.abs(phasors @ hist) / total
    strength = np.sqrt(strength)  # geometric mean of both axes
    best = float(strength.max())
    if best <= 0:
        return None
    k = int(np.argmax(strength))
    while True:  # the strongest period may be a sub-multiple s/2, s/3 of the square
        multiples = [
            np.flatnonzero((periods >= 0.93 * m * periods[k]) & (periods <= 1.07 * m * periods[k]))
            for m in (2, 3)
        ]
        strong = [r[np.argmax(strength[r])] for r in multiples if len(r)]
        strong = [r for r in strong if strength[r] >= 0.5 * best]
        if not strong:
            break
        k = int(max(strong))
    return float(periods[k])


def _lattice_indices_covering(
    lattice_from_px: Callable[[np.ndarray], np.ndarray], shape: tuple[int, ...]
) -> np.ndarray:
    """Integer lattice indices (N,2) of every corner that can lie inside the image."""
    rows, cols = int(shape[0]), int(shape[1])
    box = np.array([[0, 0], [cols - 1, 0], [0, rows - 1], [cols - 1, rows - 1]], dtype=np.float64)
    pq = lattice_from_px(box)
    lo = np.floor(pq.min(axis=0)).astype(int)
    hi = np.ceil(pq.max(axis=0)).astype(int)
    P, Q = np.meshgrid(np.arange(lo[0], hi[0] + 1), np.arange(lo[1], hi[1] + 1))
    return np.column_stack([P.ravel(), Q.ravel()]).astype(np.int64)


def _pitch_at(H_px_lattice: np.ndarray, lattice: np.ndarray) -> tuple[float, float]:
    """Pixel length of one square along lattice p and q at lattice point ``lattice`` (2,)."""
    c = np.asarray(lattice, dtype=np.float64).reshape(2)
    pts = apply_homography(H_px_lattice, np.array([c, c + (1.0, 0.0), c + (0.0, 1.0)]))
    return (float(np.linalg.norm(pts[1] - pts[0])), float(np.linalg.norm(pts[2] - pts[0])))
