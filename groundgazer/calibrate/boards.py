"""Finding a printed chessboard in calibration photos and picking frames from a calibration video.

Board sizes are inner corners ``(cols, rows)`` (OpenCV's convention).  Corners
come back ``(cols*rows, 2)`` in raw pixels, row by row as OpenCV orders them,
always through ``groundgazer.cvcompat.points2``.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
from tqdm import tqdm

from groundgazer.cvcompat import as_cv_points, points2
from groundgazer.errors import CalibrationError
from groundgazer.sources import VIDEO_SUFFIXES

log = logging.getLogger(__name__)

ImageSource = np.ndarray | str | Path

# A view whose corners move less than this fraction of the image diagonal on
# average from an already kept view adds almost nothing to a calibration.
DUPLICATE_FRACTION = 0.03


@dataclass(frozen=True)
class BoardView:
    """One image (or video frame) searched for the board.

    ``image_size``: (width, height) px.  ``corners_px``: ``(cols*rows, 2)`` or
    None when the board was not found.  ``edge_width_px``: blur measure (see
    ``edge_width_px``).  ``reason``: why the view cannot be used, None if usable.
    """

    name: str
    image_size: tuple[int, int]
    corners_px: np.ndarray | None
    edge_width_px: float | None = None
    reason: str | None = None

    def __post_init__(self) -> None:
        if self.corners_px is not None:
            corners = np.asarray(self.corners_px, dtype=np.float64)
            if corners.ndim != 2 or corners.shape[1] != 2:
                raise ValueError(f"corners_px: expected shape (N, 2), got {corners.shape}")
            object.__setattr__(self, "corners_px", corners)

    @property
    def found_corners_px(self) -> np.ndarray:
        """``corners_px`` of a view whose board was found (ValueError otherwise)."""
        if self.corners_px is None:
            raise ValueError(f"{self.name}: board not found")
        return self.corners_px


@dataclass(frozen=True)
class Coverage:
    """How well the used corners cover the image, on a grid of ``cells`` = (columns, rows) cells.

    ``fraction``: covered cells / all cells; ``border_fraction``: covered cells of
    the outer ring; ``missing_corners``: image corners (``top-left``, ...) whose
    cell holds no board corner.  ``hits`` is the ``(rows, columns)`` count of
    board corners per cell.
    """

    cells: tuple[int, int]
    hits: np.ndarray
    fraction: float
    border_fraction: float
    missing_corners: tuple[str, ...]

    def __post_init__(self) -> None:
        hits = np.asarray(self.hits)
        if hits.shape != (self.cells[1], self.cells[0]):
            raise ValueError(
                f"hits: expected shape {(self.cells[1], self.cells[0])}, got {hits.shape}"
            )


def board_object_points(board: tuple[int, int], square_m: float) -> np.ndarray:
    """Board corners in the board frame (m, z = 0), ``(cols*rows, 3)``, in OpenCV's corner order."""
    cols, rows = board
    i, j = np.meshgrid(np.arange(cols), np.arange(rows))
    return np.column_stack([i.ravel() * square_m, j.ravel() * square_m, np.zeros(cols * rows)])


def find_board(
    gray: np.ndarray, board: tuple[int, int], *, thorough: bool = True
) -> np.ndarray | None:
    """Inner corners of a ``board`` = (cols, rows) chessboard in a gray image, ``(cols*rows, 2)`` px, or None.

    ``findChessboardCornersSB`` first (accurate, copes with strong distortion);
    ``thorough`` adds its exhaustive search and then the classic detector with
    ``cornerSubPix`` refinement.
    """
    attempts = [cv2.CALIB_CB_NORMALIZE_IMAGE | cv2.CALIB_CB_ACCURACY]
    if thorough:
        attempts.append(
            cv2.CALIB_CB_NORMALIZE_IMAGE | cv2.CALIB_CB_EXHAUSTIVE | cv2.CALIB_CB_ACCURACY
        )
    for flags in attempts:
        ok, corners = cv2.findChessboardCornersSB(gray, board, flags=flags)
        if ok:
            return points2(corners)
    if not thorough:
        return None
    ok, corners = cv2.findChessboardCorners(
        gray, board, flags=cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE
    )
    if not ok:
        return None
    corners = points2(corners)
    spacing = _median_spacing_px(corners, board)
    half = int(np.clip(round(spacing / 4), 2, 11))
    criteria = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 50, 1e-3)
    refined = cv2.cornerSubPix(
        gray, as_cv_points(corners).astype(np.float32), (half, half), (-1, -1), criteria
    )
    return points2(refined)


def edge_width_px(gray: np.ndarray, corners_px: np.ndarray, board: tuple[int, int]) -> float:
    """Width (px) of the board's square edges: contrast / steepest slope across each edge.

    Profiles are sampled across the middle of every edge between neighbouring
    corners; the median is taken per edge direction and the worse direction is
    returned, so motion blur along one axis is caught too.  A sharp edge
    measures about 1-2 px; a Gaussian blur of sigma s adds about 2.5 s.
    """
    cols, rows = board
    grid = points2(corners_px).reshape(rows, cols, 2)
    image = gray.astype(np.float32)
    widths = []
    for start, end in ((grid[:, :-1], grid[:, 1:]), (grid[:-1, :], grid[1:, :])):
        a, b = start.reshape(-1, 2), end.reshape(-1, 2)
        length = np.linalg.norm(b - a, axis=1)
        tangent = (b - a) / np.maximum(length, 1e-9)[:, None]
        normal = np.column_stack([-tangent[:, 1], tangent[:, 0]])
        offsets = np.linspace(-0.35, 0.35, 29)[None, :] * length[:, None]  # (M, K) px
        samples = (a + b)[:, None, :] / 2 + offsets[..., None] * normal[:, None, :]
        profile = cv2.remap(
            image,
            samples[..., 0].astype(np.float32),
            samples[..., 1].astype(np.float32),
            cv2.INTER_LINEAR,
            borderMode=cv2.BORDER_REPLICATE,
        )
        step = offsets[:, 1] - offsets[:, 0]
        slope = np.abs(np.diff(profile, axis=1)).max(axis=1) / np.maximum(step, 1e-9)
        contrast = np.abs(profile[:, -4:].mean(axis=1) - profile[:, :4].mean(axis=1))
        valid = (slope > 1e-6) & (contrast > 10)
        if np.any(valid):
            widths.append(float(np.median(contrast[valid] / slope[valid])))
    return max(widths) if widths else float("inf")


def detect_views(
    images: Sequence[ImageSource],
    *,
    board: tuple[int, int],
    names: Sequence[str] | None = None,
    max_edge_width_px: float = 5.0,
    video_max_frames: int = 40,
    progress: bool = False,
) -> list[BoardView]:
    """Search every image (array or file) for the board; a video file expands to its picked frames.

    ``progress`` shows a tqdm bar.  Raises CalibrationError for a missing file or
    a video that cannot be opened.
    """
    if names is not None and len(names) != len(images):
        raise ValueError(f"names: expected {len(images)} names, got {len(names)}")
    views: list[BoardView] = []
    items = tqdm(images, desc="finding the board", unit="image", disable=not progress, leave=False)
    for index, item in enumerate(items):
        if isinstance(item, np.ndarray):
            name = names[index] if names is not None else f"image {index}"
            views.append(_view_of(name, _gray(item), board, max_edge_width_px))
            continue
        path = Path(item)
        name = names[index] if names is not None else str(path)
        if not path.is_file():
            raise CalibrationError(f"{path}: file not found")
        if path.suffix.lower() in VIDEO_SUFFIXES:
            views.extend(
                pick_video_frames(
                    path,
                    board=board,
                    max_frames=video_max_frames,
                    max_edge_width_px=max_edge_width_px,
                )
            )
            continue
        image = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
        if image is None:
            views.append(
                BoardView(name, (0, 0), None, reason="unreadable (not an image OpenCV can decode)")
            )
            continue
        views.append(_view_of(name, image, board, max_edge_width_px))
        log.debug("%s: %s", name, views[-1].reason or "board found")
    readable = [v for v in views if v.image_size != (0, 0)]
    if not readable and views:
        raise CalibrationError(f"none of the {len(views)} images could be read")
    return [
        v
        if v.image_size != (0, 0)
        else BoardView(v.name, readable[0].image_size, None, reason=v.reason)
        for v in views
    ]


def pick_video_frames(
    path: str | Path,
    *,
    board: tuple[int, int],
    max_frames: int = 40,
    max_edge_width_px: float = 5.0,
    candidates_per_frame: int = 3,
) -> list[BoardView]:
    """Sharp, distinct board views from a video: every k-th frame is examined (at most
    ``candidates_per_frame * max_frames`` frames), blurred frames and near-duplicate
    board poses are skipped (of two near-duplicates the sharper is kept).
    """
    path = Path(path)
    capture = cv2.VideoCapture(str(path))
    if not capture.isOpened():
        raise CalibrationError(f"{path}: cannot open as a video")
    try:
        count = int(capture.get(cv2.CAP_PROP_FRAME_COUNT) or 0)
        stride = max(1, count // (candidates_per_frame * max_frames)) if count > 0 else 5
        kept: list[tuple[int, BoardView]] = []
        examined = blurred = missing = duplicates = 0
        index = -1
        while True:
            ok = capture.grab()
            index += 1
            if not ok:
                break
            if index % stride:
                continue
            ok, frame = capture.retrieve()
            if not ok or frame is None:
                continue
            examined += 1
            gray = _gray(frame)
            view = _view_of(
                f"{path.name}@frame{index}", gray, board, max_edge_width_px, thorough=False
            )
            if view.corners_px is None:
                missing += 1
                continue
            if view.reason is not None:
                blurred += 1
                continue
            twin = _near_duplicate(view, [v for _, v in kept])
            if twin is None:
                kept.append((index, view))
            else:
                duplicates += 1
                if (view.edge_width_px or 0.0) < (kept[twin][1].edge_width_px or 0.0):
                    kept[twin] = (index, view)
    finally:
        capture.release()
    if examined == 0:
        raise CalibrationError(f"{path}: no readable frame in this video")
    log.info(
        "%s: examined %d frames (every %d-th): %d kept, %d without the board, %d blurred, %d near-duplicates",
        path.name,
        examined,
        stride,
        len(kept),
        missing,
        blurred,
        duplicates,
    )
    if len(kept) > max_frames:
        chosen = np.linspace(0, len(kept) - 1, max_frames).round().astype(int)
        kept = [kept[i] for i in sorted(set(chosen.tolist()))]
    return [view for _, view in kept]


def corner_coverage(
    corner_sets: Sequence[np.ndarray], size: tuple[int, int], *, columns: int = 8
) -> Coverage:
    """Count board corners per cell of a grid over the image (``columns`` across, rows by aspect ratio)."""
    width, height = size
    rows = max(3, round(columns * height / width))
    hits = np.zeros((rows, columns), dtype=np.int64)
    for corners in corner_sets:
        pts = np.asarray(corners, dtype=np.float64).reshape(-1, 2)
        cx = np.clip((pts[:, 0] + 0.5) * columns / width, 0, columns - 1e-9).astype(int)
        cy = np.clip((pts[:, 1] + 0.5) * rows / height, 0, rows - 1e-9).astype(int)
        np.add.at(hits, (cy, cx), 1)
    covered = hits > 0
    border = np.ones_like(covered)
    border[1:-1, 1:-1] = False
    corner_cells = {
        "top-left": (0, 0),
        "top-right": (0, columns - 1),
        "bottom-left": (rows - 1, 0),
        "bottom-right": (rows - 1, columns - 1),
    }
    missing = tuple(name for name, cell in corner_cells.items() if not covered[cell])
    return Coverage(
        cells=(columns, rows),
        hits=hits,
        fraction=float(covered.mean()),
        border_fraction=float(covered[border].mean()),
        missing_corners=missing,
    )


def _view_of(
    name: str,
    gray: np.ndarray,
    board: tuple[int, int],
    max_edge_width_px: float,
    *,
    thorough: bool = True,
) -> BoardView:
    size = (int(gray.shape[1]), int(gray.shape[0]))
    corners = find_board(gray, board, thorough=thorough)
    if corners is None:
        return BoardView(name, size, None, reason="board not found")
    width = edge_width_px(gray, corners, board)
    reason = None
    if width > max_edge_width_px:
        reason = f"blurred (edge width {width:.1f} px > {max_edge_width_px:.1f} px)"
    return BoardView(name, size, corners, edge_width_px=width, reason=reason)


def _near_duplicate(view: BoardView, kept: Sequence[BoardView]) -> int | None:
    diagonal = float(np.hypot(*view.image_size))
    for index, other in enumerate(kept):
        mine, theirs = view.found_corners_px, other.found_corners_px
        shift = np.linalg.norm(mine - theirs, axis=1).mean()
        flipped = np.linalg.norm(mine - theirs[::-1], axis=1).mean()
        if min(shift, flipped) < DUPLICATE_FRACTION * diagonal:
            return index
    return None


def _median_spacing_px(corners: np.ndarray, board: tuple[int, int]) -> float:
    cols, rows = board
    grid = corners.reshape(rows, cols, 2)
    return float(np.median(np.linalg.norm(np.diff(grid, axis=1), axis=2)))


def _gray(image: np.ndarray) -> np.ndarray:
    image = np.asarray(image)
    if image.ndim == 3:
        image = cv2.cvtColor(
            image, cv2.COLOR_BGR2GRAY if image.shape[2] == 3 else cv2.COLOR_BGRA2GRAY
        )
    if image.dtype != np.uint8:
        raise ValueError(f"images must be uint8, got {image.dtype}")
    return image
