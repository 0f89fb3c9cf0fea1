"""The floor map: a blue/white chessboard with markers that name squares (``floor.yaml``).

World frame W: origin at a chessboard corner, x along columns, y along rows,
z up.  Square (i, j) covers [i*s, (i+1)*s] x [j*s, (j+1)*s].
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from groundgazer.errors import FloorMapError
from groundgazer.markers import DEFAULT_KIND, KINDS, Marker, marker_kind
from groundgazer.yamlio import FieldReader, read_yaml_mapping, write_yaml

COLORS = ("blue", "white")


@dataclass(frozen=True)
class FloorMap:
    square_size_m: float
    columns: int
    rows: int
    even_color: str = "blue"
    markers: tuple[Marker, ...] = field(default_factory=tuple)

    def __post_init__(self) -> None:
        validate_floor(self, where="floor")

    @property
    def odd_color(self) -> str:
        return "white" if self.even_color == "blue" else "blue"

    @property
    def size_m(self) -> tuple[float, float]:
        return (self.columns * self.square_size_m, self.rows * self.square_size_m)

    def square_color(self, i: int, j: int) -> str:
        """Colour of square (i, j): ``even_color`` when i + j is even."""
        return self.even_color if (i + j) % 2 == 0 else self.odd_color

    def contains_square(self, i: int, j: int) -> bool:
        return 0 <= i < self.columns and 0 <= j < self.rows

    def square_corners_m(self, i: int, j: int) -> np.ndarray:
        """Corners of square (i, j) in W, counter-clockwise from (i*s, j*s); shape (4, 2)."""
        s = self.square_size_m
        return np.array([[i, j], [i + 1, j], [i + 1, j + 1], [i, j + 1]], dtype=np.float64) * s

    def square_of(self, point_m: np.ndarray) -> tuple[int, int]:
        """The square (i, j) that contains a world point (may be outside the grid)."""
        i, j = np.floor(np.asarray(point_m, dtype=np.float64) / self.square_size_m).astype(int)
        return int(i), int(j)

    def marker_size_m(self, marker: Marker) -> float:
        return marker.size_m if marker.size_m is not None else 0.6 * self.square_size_m

    def marker_by_payload(self) -> dict[str, Marker]:
        return {m.payload: m for m in self.markers}


def validate_floor(floor: FloorMap, *, where: str) -> None:
    """Raise FloorMapError (one line naming the field) if the floor is inconsistent."""
    if not floor.square_size_m > 0:
        raise FloorMapError(
            f"{where}: square_size_m: expected a positive number, got {floor.square_size_m!r}"
        )
    if floor.columns <= 0 or floor.rows <= 0:
        raise FloorMapError(
            f"{where}: columns/rows: expected positive integers, got {floor.columns}x{floor.rows}"
        )
    if floor.even_color not in COLORS:
        raise FloorMapError(
            f"{where}: even_color: expected blue or white, got {floor.even_color!r}"
        )
    seen_payloads: dict[str, int] = {}
    seen_squares: dict[tuple[int, int], int] = {}
    for index, marker in enumerate(floor.markers):
        field_name = f"markers[{index}]"
        kind = KINDS.get(marker.kind)
        if kind is None:
            raise FloorMapError(
                f"{where}: {field_name}.kind: expected one of {', '.join(KINDS)}, got {marker.kind!r}"
            )
        if not floor.contains_square(*marker.square):
            raise FloorMapError(
                f"{where}: {field_name}.square: {list(marker.square)} is off the {floor.columns}x{floor.rows} grid"
            )
        if marker.payload in seen_payloads:
            raise FloorMapError(
                f"{where}: {field_name}.payload: {marker.payload!r} is also used by markers[{seen_payloads[marker.payload]}]"
            )
        if marker.square in seen_squares:
            raise FloorMapError(
                f"{where}: {field_name}.square: {list(marker.square)} already holds markers[{seen_squares[marker.square]}] (markers overlap)"
            )
        size = marker.size_m if marker.size_m is not None else 0.6 * floor.square_size_m
        if not 0 < size <= floor.square_size_m:
            raise FloorMapError(
                f"{where}: {field_name}.size_m: must be in (0, square_size_m], got {size!r}"
            )
        problem = kind.check(marker)
        if problem is not None:
            raise FloorMapError(f"{where}: {field_name}.{problem.field}: {problem.reason}")
        seen_payloads[marker.payload] = index
        seen_squares[marker.square] = index


def floor_from_dict(data: dict, *, where: str = "floor.yaml") -> FloorMap:
    reader = FieldReader(data, where, FloorMapError)
    markers_raw = reader.get("markers", [])
    if not isinstance(markers_raw, list):
        raise reader.fail("markers", f"expected a list, got {type(markers_raw).__name__}")
    markers = []
    for index, raw in enumerate(markers_raw):
        if not isinstance(raw, dict):
            raise reader.fail(f"markers[{index}]", f"expected a mapping, got {raw!r}")
        m = FieldReader(raw, f"{where}: markers[{index}]", FloorMapError)
        square = m.get("square")
        if (
            not isinstance(square, list | tuple)
            or len(square) != 2
            or not all(isinstance(v, int) and not isinstance(v, bool) for v in square)
        ):
            raise m.fail("square", f"expected [column, row] integers, got {square!r}")
        payload = m.get("payload")
        if isinstance(payload, int) and not isinstance(payload, bool):
            payload = str(payload)
        if not isinstance(payload, str) or not payload:
            raise m.fail("payload", f"expected non-empty text, got {payload!r}")
        markers.append(
            Marker(
                payload=payload,
                kind=m.string("kind", DEFAULT_KIND),
                square=(int(square[0]), int(square[1])),
                up_deg=m.number("up_deg", 90.0),
                size_m=m.number("size_m", None, positive=True) if m.has("size_m") else None,
                dictionary=m.string("dictionary", None) if m.has("dictionary") else None,
            )
        )
    return _checked_floor(
        where,
        square_size_m=reader.number("square_size_m", positive=True),
        columns=reader.integer("columns", positive=True),
        rows=reader.integer("rows", positive=True),
        even_color=reader.string("even_color", "blue", choices=COLORS),
        markers=tuple(markers),
    )


def _checked_floor(where: str, **fields) -> FloorMap:
    # Validate with the file's name in the message, then build (which validates again, cheaply).
    draft = object.__new__(FloorMap)
    for key, value in fields.items():
        object.__setattr__(draft, key, value)
    validate_floor(draft, where=where)
    return FloorMap(**fields)


def floor_to_dict(floor: FloorMap) -> dict:
    markers = []
    for marker in floor.markers:
        entry: dict = {
            "payload": marker.payload,
            "kind": marker.kind,
            "square": [int(marker.square[0]), int(marker.square[1])],
            "up_deg": float(marker.up_deg),
        }
        if marker.size_m is not None:
            entry["size_m"] = float(marker.size_m)
        if marker.dictionary is not None:
            entry["dictionary"] = marker.dictionary
        markers.append(entry)
    return {
        "square_size_m": float(floor.square_size_m),
        "columns": int(floor.columns),
        "rows": int(floor.rows),
        "even_color": floor.even_color,
        "markers": markers,
    }


def load_floor(path: str | Path) -> FloorMap:
    """Load and validate ``floor.yaml``; raises FloorMapError with a one-line reason."""
    return floor_from_dict(read_yaml_mapping(path, FloorMapError), where=str(path))


def save_floor(floor: FloorMap, path: str | Path) -> None:
    write_yaml(path, floor_to_dict(floor))


def default_floor(
    *,
    columns: int = 24,
    rows: int = 18,
    square_size_m: float = 1.0 / 6.0,
    marker_every: int = 2,
    kind: str = DEFAULT_KIND,
    dictionary: str | None = None,
    marker_size_m: float | None = None,
    even_color: str = "blue",
) -> FloorMap:
    """The floor ``groundgazer floor make`` lays out (``groundgazer.floormaker.make_floor`` checks its settings).

    Markers lie in every ``marker_every``-th row, on the white square of every
    ``marker_every``-th column pair, top edge facing +y (``up_deg`` 90), with
    the payloads their kind gives (``MarkerKind.lay_out``: QR ``GG:i,j``,
    ArUco the ids 0, 1, 2, ... in layout order from ``dictionary``).  With the
    default arguments: the paper-like floor, 24 x 18 squares of 16.67 cm, 108
    QR codes of 10 cm.
    """
    white_parity = 1 if even_color == "blue" else 0
    squares: list[tuple[int, int]] = []
    taken: set[tuple[int, int]] = set()
    for j in range(0, rows, marker_every):
        for i in range(0, columns, marker_every):
            column = i if (i + j) % 2 == white_parity else i + 1
            if (
                column < columns and (column, j) not in taken
            ):  # marker_every 1: every white square once
                squares.append((column, j))
                taken.add((column, j))
    markers = marker_kind(kind).lay_out(squares, dictionary=dictionary, size_m=marker_size_m)
    return FloorMap(
        square_size_m=square_size_m,
        columns=columns,
        rows=rows,
        even_color=even_color,
        markers=markers,
    )
