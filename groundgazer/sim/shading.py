"""What the floor looks like at a point: chessboard squares, marker modules, objects, background.

Points are given in *padded square units*: world metres divided by the square
size, plus ``PAD_SQUARES`` (so every coordinate the renderer produces is
positive and a lookup never leaves the table).  Each sample gets a *surface
code*; a pixel sums the codes of its samples, and because the codes are powers
of ``base = samples + 1`` the sum still tells how many samples fell on each
surface (``SurfaceCodes.decode_counts``); ``colour_table`` turns such sums into
colours with one lookup.

The shader's table has ``CELLS_PER_SQUARE`` cells along each square edge, so
that the cells which a marker can cover are told apart from plain floor: a
pixel whose samples all fall in one plain cell is shaded with one lookup.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from groundgazer.floor import FloorMap
from groundgazer.markers import marker_modules
from groundgazer.sim.occlusion import FloorObject

if TYPE_CHECKING:
    from groundgazer.sim.printing import PrintErrors

SURFACES = ("blue", "white", "ink", "background", "object")
PAD_SQUARES = (
    8  # background squares around the floor in the table; coordinates are clipped inside it
)
CELLS_PER_SQUARE = 5


@dataclass(frozen=True)
class SurfaceCodes:
    """Codes of the surfaces for ``samples`` samples per pixel (base = samples + 1); blue is 0."""

    samples: int

    @property
    def base(self) -> int:
        return self.samples + 1

    @property
    def blue(self) -> int:
        return 0

    @property
    def white(self) -> int:
        return 1

    @property
    def ink(self) -> int:
        return self.base

    @property
    def background(self) -> int:
        return self.base**2

    @property
    def object(self) -> int:
        return self.base**3

    @property
    def table_size(self) -> int:
        return self.base**4

    def decode_counts(self, sums: np.ndarray) -> dict[str, np.ndarray]:
        """Per-surface sample counts of summed codes (any integer-valued array): name -> int64 array."""
        sums = np.rint(np.asarray(sums, dtype=np.float64)).astype(np.int64)
        b = self.base
        counts = {
            "white": sums % b,
            "ink": (sums // b) % b,
            "background": (sums // b**2) % b,
            "object": sums // b**3,
        }
        counts["blue"] = (
            self.samples - counts["white"] - counts["ink"] - counts["background"] - counts["object"]
        )
        return counts

    def colour_table(self, colours_bgr: dict[str, tuple[float, float, float]]) -> np.ndarray:
        """float32 ``(base**4, 3)``: the mean BGR colour of a pixel for every code sum."""
        counts = self.decode_counts(np.arange(self.table_size))
        table = np.zeros((self.table_size, 3), dtype=np.float64)
        for name in SURFACES:
            table += np.clip(counts[name], 0, None)[:, None] * np.asarray(
                colours_bgr[name], dtype=np.float64
            )
        return (table / self.samples).astype(np.float32)


@dataclass(frozen=True)
class _AlikeMarkers:
    """The usual floor: every marker with the same turn, size, grid and background."""

    cos_up: float
    sin_up: float
    inv_size: float  # 1 / marker size in squares
    modules: int
    under: float  # code of the squares they lie on


@dataclass(frozen=True)
class MarkerPrint:
    """Where a marker's sheet really lies: its centre ``offset_squares`` (W axes, squares) from its
    square's centre, its top edge turned ``turn_deg`` from the map's ``up_deg`` (taped by hand)."""

    offset_squares: tuple[float, float] = (0.0, 0.0)
    turn_deg: float = 0.0


def sheet_cell_box(
    centre_squares: tuple[float, float], size_squares: float, angle_rad: float
) -> tuple[int, int, int, int]:
    """Cells (x0, x1, y0, y1; half-open, floor cell indices) that a sheet's bounding box touches.

    ``centre_squares``: the sheet centre in squares from the floor origin; ``size_squares``:
    its edge; ``angle_rad``: its turn.
    """
    C = CELLS_PER_SQUARE
    half = 0.5 * size_squares * (abs(math.cos(angle_rad)) + abs(math.sin(angle_rad)))
    cx, cy = centre_squares
    return (
        math.floor((cx - half) * C + 1e-9),
        math.ceil((cx + half) * C - 1e-9),
        math.floor((cy - half) * C + 1e-9),
        math.ceil((cy + half) * C - 1e-9),
    )


class FloorShader:
    """Surface codes of floor points: chessboard, markers (module lookup), background off the map.

    ``prints`` (one per marker, or None): markers as really laid, off their map place; a
    sheet may then reach into the squares around its own (each square is reached by at
    most one sheet).  ``printing``: edge errors of the mat's print (``printing.PrintErrors``).
    Built once per floor; it only reads afterwards, so one shader serves many threads.
    """

    def __init__(
        self,
        floor: FloorMap,
        codes: SurfaceCodes,
        *,
        prints: tuple[MarkerPrint, ...] | None = None,
        printing: PrintErrors | None = None,
    ) -> None:
        self.floor = floor
        self.surface = codes
        self.printing = printing
        P, C = PAD_SQUARES, CELLS_PER_SQUARE
        cols, rows = floor.columns, floor.rows
        self.size_squares = (cols + 2 * P, rows + 2 * P)
        self.stride = (cols + 2 * P) * C
        ii, jj = np.meshgrid(np.arange(cols), np.arange(rows))
        blue = ((ii + jj) % 2 == 0) == (floor.even_color == "blue")
        squares = np.full((rows + 2 * P, cols + 2 * P), codes.background, dtype=np.float32)
        squares[P:-P, P:-P] = np.where(blue, codes.blue, codes.white)
        cells = np.repeat(np.repeat(squares, C, axis=0), C, axis=1)
        if prints is not None and len(prints) != len(floor.markers):
            raise ValueError(f"prints: expected {len(floor.markers)}, got {len(prints)}")
        self._placed: np.ndarray | None = None  # per placed sheet: c, s, half, modules, centre x, y
        placed_sheets = prints is not None
        squares_flagged = squares.copy()
        atlas, offsets, modules_n, inv_size, ups, under, centres = [], [], [], [], [], [], []
        start = 0
        for index, marker in enumerate(floor.markers):
            i, j = marker.square
            size = floor.marker_size_m(marker) / floor.square_size_m
            up = math.radians(marker.up_deg)
            under.append(squares[j + P, i + P])
            if prints is None:
                # Flag the cells the marker can touch (its axis-aligned bounding box): -(index + 1).
                half = 0.5 * size * (abs(math.cos(up)) + abs(math.sin(up)))
                lo = max(0, math.floor((0.5 - half) * C + 1e-9))
                hi = min(C, math.ceil((0.5 + half) * C - 1e-9))
                cells[(j + P) * C + lo : (j + P) * C + hi, (i + P) * C + lo : (i + P) * C + hi] = -(
                    index + 1
                )
                squares_flagged[j + P, i + P] = -(index + 1)
            else:
                placed = prints[index]
                up += math.radians(placed.turn_deg)
                centre = (i + 0.5 + placed.offset_squares[0], j + 0.5 + placed.offset_squares[1])
                centres.append((centre[0] + P, centre[1] + P))
                self._flag_sheet(cells, squares_flagged, index, sheet_cell_box(centre, size, up))
            grid = marker_modules(marker)
            atlas.append(np.where(grid, codes.ink, codes.white).astype(np.float32).reshape(-1))
            offsets.append(start)
            start += grid.size
            modules_n.append(grid.shape[0])
            inv_size.append(1.0 / size)
            ups.append(up)
        self._cells = np.ascontiguousarray(cells.reshape(-1))
        # The same table at one entry per square: marker squares hold -(index + 1) as a whole.
        self._squares = np.ascontiguousarray(squares_flagged.reshape(-1))
        self._plain_squares = np.ascontiguousarray(squares.reshape(-1))
        if placed_sheets:
            per_module = np.asarray(modules_n, dtype=np.float64) * np.asarray(inv_size)
            self._placed = np.column_stack(
                [
                    np.cos(ups) * per_module,
                    np.sin(ups) * per_module,
                    0.5 * np.asarray(modules_n, dtype=np.float64),
                    np.asarray(modules_n, dtype=np.float64),
                    np.asarray(centres).reshape(-1, 2),
                ]
            ).astype(np.float32)
        self._square_stride = cols + 2 * P
        # Flat cell indices stay exact in float32 below 2**24 (floors up to ~800 squares a side).
        self._float_index = cells.size < 2**24
        self.has_markers = bool(floor.markers)
        self._uniform: _AlikeMarkers | None = None
        if self.has_markers:
            self._atlas = np.concatenate(atlas)
            self._offsets = np.asarray(offsets, dtype=np.int64)
            self._modules = np.asarray(modules_n, dtype=np.int64)
            self._inv_size = np.asarray(inv_size, dtype=np.float32)
            self._cos_up = np.cos(ups).astype(np.float32)
            self._sin_up = np.sin(ups).astype(np.float32)
            self._under = np.asarray(under, dtype=np.float32)
            # The usual floor: every marker alike (same size, turn, grid, background) -> scalars, no gathers.
            columns = (self._cos_up, self._sin_up, self._inv_size, self._modules, self._under)
            if not placed_sheets and all(np.all(a == a[0]) for a in columns):
                self._uniform = _AlikeMarkers(
                    cos_up=float(self._cos_up[0]),
                    sin_up=float(self._sin_up[0]),
                    inv_size=float(self._inv_size[0]),
                    modules=int(self._modules[0]),
                    under=float(self._under[0]),
                )

    def _flag_sheet(
        self,
        cells: np.ndarray,
        squares: np.ndarray,
        index: int,
        box: tuple[int, int, int, int],
    ) -> None:
        """Flag a placed sheet's cells and every square they reach with -(index + 1)."""
        P, C = PAD_SQUARES, CELLS_PER_SQUARE
        x0, x1, y0, y1 = (v + P * C for v in box)
        x0, y0 = max(0, x0), max(0, y0)
        x1, y1 = min(cells.shape[1], x1), min(cells.shape[0], y1)
        sx0, sx1, sy0, sy1 = x0 // C, (x1 - 1) // C + 1, y0 // C, (y1 - 1) // C + 1
        taken = squares[sy0:sy1, sx0:sx1]
        if np.any(taken < 0):
            other = int(-taken[taken < 0][0]) - 1
            raise ValueError(
                f"marker {self.floor.markers[index].payload!r} reaches a square that marker "
                f"{self.floor.markers[other].payload!r} reaches too; move or shrink one"
            )
        squares[sy0:sy1, sx0:sx1] = -(index + 1)
        cells[y0:y1, x0:x1] = -(index + 1)

    @property
    def print_margin(self) -> float:
        """How far (squares) the print's edges may lie from the map's: pixels nearer are sampled."""
        return 0.0 if self.printing is None else self.printing.margin_squares

    @property
    def coordinate_range(self) -> tuple[tuple[float, float], tuple[float, float]]:
        """Where pixel-centre coordinates are clipped to: 4 squares of background inside the padding."""
        P = PAD_SQUARES
        return (
            (P - 4.0, self.size_squares[0] - P + 4.0),
            (P - 4.0, self.size_squares[1] - P + 4.0),
        )

    @property
    def floor_range(self) -> tuple[tuple[float, float], tuple[float, float]]:
        """The floor map's extent in padded square units: ((x0, x1), (y0, y1))."""
        P = PAD_SQUARES
        return ((float(P), float(P + self.floor.columns)), (float(P), float(P + self.floor.rows)))

    def cell_codes(self, cell_x: np.ndarray, cell_y: np.ndarray) -> np.ndarray:
        """Codes (float32) of whole cells given by integer cell indices; negative = a marker's cell."""
        index = cell_y * self.stride
        index += cell_x
        return self._cells.take(index, mode="wrap")

    def square_codes(self, square_x: np.ndarray, square_y: np.ndarray) -> np.ndarray:
        """Codes (float32) of whole squares (integer padded indices); negative = a marker's square."""
        index = square_y * self._square_stride
        index += square_x
        return self._squares.take(index, mode="wrap")

    def codes(
        self, xs: np.ndarray, ys: np.ndarray, near_print: np.ndarray | None = None
    ) -> np.ndarray:
        """Surface codes (float32) of points in padded square units (positive, inside the table).

        ``near_print``: indices of the only points the print's edge errors can reach (None: any).
        """
        C = np.float32(CELLS_PER_SQUARE)
        if self._float_index:
            # One float->int conversion instead of two: the flat index is exact in float32.
            flat = np.floor(ys * C)
            flat *= np.float32(self.stride)
            flat += np.floor(xs * C)
            code = self._cells.take(flat.astype(np.int64), mode="wrap")
        else:
            code = self.cell_codes((xs * C).astype(np.int64), (ys * C).astype(np.int64))
        if self.printing is not None:
            if near_print is None:
                self.printing.apply(code, xs, ys, self.surface)
            elif near_print.size:
                some = code.take(near_print)
                self.printing.apply(some, xs.take(near_print), ys.take(near_print), self.surface)
                code[near_print] = some
        if self.has_markers:
            on_marker = np.flatnonzero(code < 0)
            if on_marker.size:
                x, y = xs.take(on_marker), ys.take(on_marker)
                index = (-code.take(on_marker)).astype(np.int64) - 1
                if self._placed is not None:
                    code[on_marker] = self._placed_marker_codes(x, y, index)
                else:
                    code[on_marker] = self._marker_codes(
                        x - np.floor(x) - np.float32(0.5), y - np.floor(y) - np.float32(0.5), index
                    )
        return code

    def _marker_frame(self, index: np.ndarray) -> tuple:
        """Per-marker constants for ``index`` (scalars when all markers are alike).

        (c, s, half, modules): module coordinates of a point (u, v) relative to its square's
        centre (square units) are column = u s - v c + half, row = half - u c - v s.
        """
        alike = self._uniform
        if alike is not None:
            scale = alike.inv_size * alike.modules
            return (
                np.float32(alike.cos_up * scale),
                np.float32(alike.sin_up * scale),
                np.float32(0.5 * alike.modules),
                alike.modules,
            )
        modules = self._modules.take(index)
        per_square = self._inv_size.take(index) * modules.astype(np.float32)
        c, s = self._cos_up.take(index) * per_square, self._sin_up.take(index) * per_square
        return c, s, (np.float32(0.5) * modules).astype(np.float32), modules

    def _module_lookup(
        self,
        column: np.ndarray,
        row: np.ndarray,
        index: np.ndarray,
        modules,
        under: np.ndarray | None = None,
    ) -> np.ndarray:
        """Codes at integer-valued module coordinates (float arrays) of markers ``index``.

        ``under``: the codes beside the sheet (default: the colour of the marker's square).
        """
        inside = (column >= 0) & (column < modules) & (row >= 0) & (row < modules)
        if under is not None:
            out = under
        elif self._uniform is not None:
            out = np.full(column.shape, self._uniform.under, dtype=np.float32)
        else:
            out = self._under.take(index)
        hit = np.flatnonzero(inside)
        n = modules if np.isscalar(modules) else modules.take(hit)
        lookup = (row.take(hit) * n + column.take(hit)).astype(np.int64)
        lookup += self._offsets.take(index.take(hit))
        out[hit] = self._atlas.take(lookup)
        return out

    def _marker_codes(self, u: np.ndarray, v: np.ndarray, index: np.ndarray) -> np.ndarray:
        """Codes of points (u, v) relative to the centre of marker ``index``'s square (square units)."""
        c, s, half, modules = self._marker_frame(index)
        column = np.floor(u * s - v * c + half)
        row = np.floor(half - u * c - v * s)
        return self._module_lookup(column, row, index, modules)

    def _placed_frame(self, X: np.ndarray, Y: np.ndarray, index: np.ndarray):
        """(u s - v c + half, half - u c - v s, modules) of points relative to placed sheets:
        their module coordinates (float32, before flooring) and the sheets' module counts."""
        if self._placed is None:
            raise ValueError("the floor has no placed sheets")
        frame = self._placed.take(index, axis=0)  # (N, 6): c, s, half, modules, centre x, y
        u = X - frame[:, 4]
        v = Y - frame[:, 5]
        c, s, half = frame[:, 0], frame[:, 1], frame[:, 2]
        return u * s - v * c + half, half - u * c - v * s, frame[:, 3]

    def _placed_marker_codes(self, X: np.ndarray, Y: np.ndarray, index: np.ndarray) -> np.ndarray:
        """Codes of points (padded square units) in the bounding boxes of placed sheets ``index``."""
        column, row, modules = self._placed_frame(X, Y, index)
        np.floor(column, out=column)
        np.floor(row, out=row)
        inside = (column >= 0) & (column < modules) & (row >= 0) & (row < modules)
        out = np.empty(X.shape, dtype=np.float32)
        hit, miss = np.flatnonzero(inside), np.flatnonzero(~inside)
        lookup = (row.take(hit) * modules.take(hit) + column.take(hit)).astype(np.int64)
        lookup += self._offsets.take(index.take(hit))
        out[hit] = self._atlas.take(lookup)
        out[miss] = self._chessboard(X.take(miss), Y.take(miss))
        return out

    def _chessboard(self, X: np.ndarray, Y: np.ndarray) -> np.ndarray:
        """The plain chessboard's codes (no markers) at points in padded square units."""
        index = np.floor(Y).astype(np.int64) * self._square_stride
        index += np.floor(X).astype(np.int64)
        return self._plain_squares.take(index, mode="wrap")

    def marker_pixel_codes(
        self, X: np.ndarray, Y: np.ndarray, ex: np.ndarray, ey: np.ndarray, square_code: np.ndarray
    ) -> np.ndarray:
        """Codes of pixels whose samples all fall in one module of a marker, -1 for the others.

        ``X``, ``Y``: the pixels' floor points (padded square units), ``ex``, ``ey``: half extents
        of their sample clouds, ``square_code``: -(marker index + 1) of the square they lie in.
        """
        index = (-square_code).astype(np.int64) - 1
        if self._placed is not None:
            column, row, _ = self._placed_frame(X, Y, index)
            frame = self._placed.take(index, axis=0)
            c, s, modules = frame[:, 0], frame[:, 1], frame[:, 3]
        else:
            c, s, half, modules = self._marker_frame(index)
            u = X - np.floor(X) - np.float32(0.5)
            v = Y - np.floor(Y) - np.float32(0.5)
            column, row = u * s - v * c + half, half - u * c - v * s
        reach_column = ex * np.abs(s) + ey * np.abs(c)
        reach_row = ex * np.abs(c) + ey * np.abs(s)
        first_column, first_row = np.floor(column - reach_column), np.floor(row - reach_row)
        single = (first_column == np.floor(column + reach_column)) & (
            first_row == np.floor(row + reach_row)
        )
        under = self._chessboard(X, Y) if self._placed is not None else None
        out = self._module_lookup(first_column, first_row, index, modules, under)
        out[~single] = -1.0
        return out


def apply_objects(
    codes: np.ndarray,
    xs: np.ndarray,
    ys: np.ndarray,
    placed: list[tuple[FloorObject, np.ndarray]],
    *,
    square_size_m: float,
    object_code: float,
) -> None:
    """Overwrite (in place) the codes of samples that land on a floor object.

    ``placed``: (object in W metres, indices of the samples that may touch it); samples in
    padded square units.
    """
    for item, index in placed:
        if index.size == 0:
            continue
        x_m = (xs.take(index).astype(np.float64) - PAD_SQUARES) * square_size_m
        y_m = (ys.take(index).astype(np.float64) - PAD_SQUARES) * square_size_m
        codes[index[item.contains(x_m, y_m)]] = object_code
