"""Making a floor map for ``groundgazer floor make``: its settings checked, in the command line's terms.

The layout is ``groundgazer.floor.default_floor``'s (with the default
arguments ``make_floor`` returns exactly the default floor); the payloads come
from the marker kind (``groundgazer.markers``).  Printable sheets are made by
``groundgazer.sheets``.
"""

from __future__ import annotations

from groundgazer.errors import FloorMapError
from groundgazer.floor import COLORS, FloorMap, default_floor
from groundgazer.markers import DEFAULT_KIND, marker_kind


def make_floor(
    *,
    columns: int,
    rows: int,
    square_m: float,
    marker_every: int = 2,
    kind: str = DEFAULT_KIND,
    dictionary: str | None = None,
    marker_size_m: float | None = None,
    even_color: str = "blue",
) -> FloorMap:
    """A validated floor map; FloorMapError (one line) for sizes or settings that cannot work.

    ``square_m``: square edge (m).  ``marker_size_m``: printed marker edge,
    quiet zone included (default 0.6 of a square); it must fit inside a square.
    ``dictionary`` is used by kinds that have dictionaries (ArUco; None: the
    kind's default).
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
    floor = default_floor(
        columns=columns,
        rows=rows,
        square_size_m=square_m,
        marker_every=marker_every,
        kind=kind,
        dictionary=dictionary,
        marker_size_m=marker_size_m,
        even_color=even_color,
    )
    if floor.markers:
        marker_kind(kind).modules(
            floor.markers[0]
        )  # fails early (one line) if it cannot be printed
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
    marker_kind(kind)  # FloorMapError "kind: expected one of ..." for an unknown kind
    if even_color not in COLORS:
        raise FloorMapError(f"even color: expected one of {', '.join(COLORS)}, got {even_color!r}")
