"""Making a floor map: a blue/white chessboard with markers on its white squares.

``make_floor`` lays markers out the way ``groundgazer.floor.default_floor``
does (with the default arguments it returns exactly the default floor): in
every ``marker_every``-th row, on the white square of every
``marker_every``-th column pair, top edge facing +y (``up_deg`` 90).  QR
payloads are ``GG:i,j``; ArUco payloads are the marker ids 0, 1, 2, ... in
layout order.  Printable sheets are made by ``groundgazer.sheets``.
"""

from __future__ import annotations

from groundgazer.errors import FloorMapError
from groundgazer.floor import COLORS, MARKER_KINDS, FloorMap, Marker
from groundgazer.markers import DEFAULT_ARUCO_DICTIONARY, aruco_dictionary, marker_modules


def make_floor(
    *,
    columns: int,
    rows: int,
    square_m: float,
    marker_every: int = 2,
    kind: str = "qr",
    dictionary: str = DEFAULT_ARUCO_DICTIONARY,
    marker_size_m: float | None = None,
    even_color: str = "blue",
) -> FloorMap:
    """A validated floor map; FloorMapError (one line) for sizes or settings that cannot work.

    ``square_m``: square edge (m).  ``marker_size_m``: printed marker edge,
    quiet zone included (default 0.6 of a square); it must fit inside a square.
    ``dictionary`` is used for ``kind="aruco"`` only.
    """
    _check(
        columns=columns,
        rows=rows,
        square_m=square_m,
        marker_every=marker_every,
        kind=kind,
        even_color=even_color,
    )
    if marker_size_m is not None and not 0 < marker_size_m <= square_m:
        raise FloorMapError(
            f"marker size: {marker_size_m * 1000:.1f} mm must be positive and fit in a {square_m * 1000:.1f} mm square"
        )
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
    if kind == "aruco":
        capacity = aruco_dictionary(dictionary).bytesList.shape[0]
        if len(squares) > capacity:
            raise FloorMapError(
                f"{len(squares)} markers need ids 0..{len(squares) - 1} but {dictionary} holds only {capacity} "
                "(use a larger dictionary, e.g. DICT_4X4_1000, or a larger --marker-every)"
            )
    markers = []
    for index, (i, j) in enumerate(squares):
        markers.append(
            Marker(
                payload=f"GG:{i},{j}" if kind == "qr" else str(index),
                kind=kind,
                square=(i, j),
                up_deg=90.0,
                size_m=marker_size_m,
                dictionary=dictionary if kind == "aruco" else None,
            )
        )
    floor = FloorMap(
        square_size_m=square_m,
        columns=columns,
        rows=rows,
        even_color=even_color,
        markers=tuple(markers),
    )
    if markers:
        marker_modules(markers[0])  # fails early (one line) if the payload cannot be encoded
    return floor


def _check(
    *, columns: int, rows: int, square_m: float, marker_every: int, kind: str, even_color: str
) -> None:
    if columns < 1 or rows < 1:
        raise FloorMapError(
            f"columns/rows: expected positive numbers of squares, got {columns}x{rows}"
        )
    if not square_m > 0:
        raise FloorMapError(f"square size: expected a positive length, got {square_m * 1000:g} mm")
    if marker_every < 1:
        raise FloorMapError(
            f"marker every: expected a positive number of squares, got {marker_every}"
        )
    if kind not in MARKER_KINDS:
        raise FloorMapError(f"kind: expected one of {', '.join(MARKER_KINDS)}, got {kind!r}")
    if even_color not in COLORS:
        raise FloorMapError(f"even color: expected one of {', '.join(COLORS)}, got {even_color!r}")
