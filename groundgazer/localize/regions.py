"""Fixed regions of the raw image, precomputed once per rig.

The laser is rigid on the robot, so the crosshair and the squares around it
always appear in the same part of the image.  A ``FloorWindow`` is a regular
grid of robot-frame floor points (nominal calibration) with fixed-point remap
tables to the raw pixels they appear at: sampling it costs one small
``cv2.remap`` and never touches the rest of the frame.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from groundgazer.jpeg import PixelBox
from groundgazer.rig import Rig


class OutsideRegion(Exception):
    """A stage needs pixels outside the frame's decoded region: the frame must be decoded whole.

    Control flow inside ``Localizer.process``, never seen by its callers."""


def require_inside(readable: PixelBox | None, box: PixelBox | None) -> None:
    """OutsideRegion unless ``readable`` (None: the whole frame) holds ``box`` (None: nothing)."""
    if readable is not None and box is not None and not readable.contains(box):
        raise OutsideRegion(f"{box} is not inside the decoded {readable}")


@dataclass(frozen=True)
class FloorWindow:
    """Window pixel (c, r) shows robot point ``origin_m + c * step_col_m + r * step_row_m``.

    ``map1``/``map2``: fixed-point remap tables (``cv2.convertMaps``) into the raw
    image; ``valid`` (rows, cols) bool: the point is in front of the camera and
    inside the raw image.
    """

    origin_m: np.ndarray  # (2,) robot metres of window pixel (0, 0)
    step_col_m: np.ndarray  # (2,) robot metres per column
    step_row_m: np.ndarray  # (2,) robot metres per row
    shape: tuple[int, int]  # (rows, cols)
    map1: np.ndarray
    map2: np.ndarray
    valid: np.ndarray

    @classmethod
    def build(
        cls,
        rig: Rig,
        *,
        origin_m: np.ndarray,
        step_col_m: np.ndarray,
        step_row_m: np.ndarray,
        shape: tuple[int, int],
    ) -> FloorWindow:
        origin = np.asarray(origin_m, dtype=np.float64)
        col = np.asarray(step_col_m, dtype=np.float64)
        row = np.asarray(step_row_m, dtype=np.float64)
        rows, cols = shape
        c, r = np.meshgrid(np.arange(cols, dtype=np.float64), np.arange(rows, dtype=np.float64))
        robot = origin + c.reshape(-1, 1) * col + r.reshape(-1, 1) * row
        map1, map2, valid = _remap_tables(rig, robot, rows, cols)
        return cls(origin, col, row, (rows, cols), map1, map2, valid)

    def sample(self, image: np.ndarray) -> np.ndarray:
        """The window's view of a raw image (any channel count), bilinear, outside -> 0."""
        return cv2.remap(
            image,
            self.map1,
            self.map2,
            cv2.INTER_LINEAR,
            borderMode=cv2.BORDER_CONSTANT,
            borderValue=0,
        )

    def pixel_box(self) -> PixelBox | None:
        """The raw pixels ``sample`` reads (bilinear: each valid point's pixel and the next
        ones right and down, which may be one past the frame's edge); None when no point is
        valid."""
        xy = self.map1[self.valid].astype(np.int64)  # integer parts of the fixed-point map
        if not len(xy):
            return None
        lo, hi = xy.min(axis=0), xy.max(axis=0) + 2
        return PixelBox(int(lo[0]), int(lo[1]), int(hi[0]), int(hi[1]))

    def robot_from_window(self, points_px: np.ndarray) -> np.ndarray:
        """``(N,2)`` window pixels (c, r) -> ``(N,2)`` robot metres."""
        pts = np.asarray(points_px, dtype=np.float64).reshape(-1, 2)
        return self.origin_m + pts[:, :1] * self.step_col_m + pts[:, 1:2] * self.step_row_m

    def window_from_robot(self, points_m: np.ndarray) -> np.ndarray:
        """``(N,2)`` robot metres -> ``(N,2)`` window pixels (c, r)."""
        A = np.column_stack([self.step_col_m, self.step_row_m])
        pts = np.asarray(points_m, dtype=np.float64).reshape(-1, 2) - self.origin_m
        return np.linalg.solve(A, pts.T).T


def square_window(rig: Rig, *, side_m: float, m_per_px: float, top_down: bool) -> FloorWindow:
    """A square window centred on the crosshair.

    ``top_down`` False: columns along robot +x, rows along +y (for statistics in
    robot coordinates).  True: a picture as seen from above, forward up and left
    left (``TopDown`` convention; markers read the right way round).
    """
    n = max(8, int(round(side_m / m_per_px)))
    half = (n - 1) / 2 * m_per_px
    if top_down:
        return FloorWindow.build(
            rig,
            origin_m=np.array([half, half]),
            step_col_m=np.array([0.0, -m_per_px]),
            step_row_m=np.array([-m_per_px, 0.0]),
            shape=(n, n),
        )
    return FloorWindow.build(
        rig,
        origin_m=np.array([-half, -half]),
        step_col_m=np.array([m_per_px, 0.0]),
        step_row_m=np.array([0.0, m_per_px]),
        shape=(n, n),
    )


def arm_strip(
    rig: Rig,
    *,
    axis: int,
    arm_range_m: tuple[float, float],
    station_step_m: float,
    across_half_m: float,
    across_step_m: float,
) -> tuple[FloorWindow, np.ndarray]:
    """Profiles across one laser arm (robot ``axis`` 0 = x arm, 1 = y arm).

    Row k is a profile across the arm at station ``stations_m[k]`` along it
    (both sides of the centre, the central gap left out); column j is at
    ``-across_half_m + j * across_step_m`` across.  Returns the window and the
    stations ``(rows,)`` in metres.
    """
    inner, outer = arm_range_m
    n_side = int(np.floor((outer - inner) / station_step_m)) + 1
    side = inner + np.arange(n_side) * station_step_m
    stations = np.concatenate([-side[::-1], side])
    n_across = int(round(2 * across_half_m / across_step_m)) + 1
    along = np.zeros(2)
    along[axis] = 1.0
    across = np.zeros(2)
    across[1 - axis] = 1.0
    rows, cols = len(stations), n_across
    c, r = np.meshgrid(np.arange(cols, dtype=np.float64), np.arange(rows, dtype=np.float64))
    robot = (
        stations[r.astype(int).ravel()][:, None] * along
        + (-across_half_m + c.ravel() * across_step_m)[:, None] * across
    )
    map1, map2, valid = _remap_tables(rig, robot, rows, cols)
    # The window's own (origin, steps) describe only the across direction exactly
    # when stations are evenly spaced; keep them for completeness.
    window = FloorWindow(
        origin_m=stations[0] * along - across_half_m * across,
        step_col_m=across_step_m * across,
        step_row_m=station_step_m * along,
        shape=(rows, cols),
        map1=map1,
        map2=map2,
        valid=valid,
    )
    return window, stations


def stack_windows(first: FloorWindow, second: FloorWindow) -> FloorWindow:
    """One window whose rows are ``first``'s then ``second``'s (same column count): one remap for both.

    Only the remap tables and ``valid`` are meaningful in the result; its
    geometry fields are ``first``'s.
    """
    if first.shape[1] != second.shape[1]:
        raise ValueError(
            f"stack_windows: column counts differ ({first.shape[1]} vs {second.shape[1]})"
        )
    return FloorWindow(
        origin_m=first.origin_m,
        step_col_m=first.step_col_m,
        step_row_m=first.step_row_m,
        shape=(first.shape[0] + second.shape[0], first.shape[1]),
        map1=np.vstack([first.map1, second.map1]),
        map2=np.vstack([first.map2, second.map2]),
        valid=np.vstack([first.valid, second.valid]),
    )


def _remap_tables(
    rig: Rig, points_robot_m: np.ndarray, rows: int, cols: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Fixed-point remap tables sampling the raw frame at robot floor points laid out ``rows x cols``.

    Returns (map1, map2, valid) with ``valid`` (rows, cols) True where the point falls inside the frame.
    """
    px = rig.pixels_from_robot(points_robot_m)
    w, h = rig.camera.size
    with np.errstate(invalid="ignore"):
        valid = (
            np.isfinite(px).all(axis=1)
            & (px[:, 0] >= 0)
            & (px[:, 0] <= w - 1)
            & (px[:, 1] >= 0)
            & (px[:, 1] <= h - 1)
        )
    px = np.where(valid[:, None], px, -10.0).astype(np.float32)
    map1, map2 = cv2.convertMaps(
        np.ascontiguousarray(px[:, 0].reshape(rows, cols)),
        np.ascontiguousarray(px[:, 1].reshape(rows, cols)),
        cv2.CV_16SC2,
    )
    return map1, map2, valid.reshape(rows, cols)
