"""Markers as a lab lays them: denser layouts, and sheets printed and taped by hand.

Layouts (``marker_layout``), replacing the floor's own markers:

- ``every_third``: a marker in every third square in both directions, squares
  (1 + 3a, 1 + 3b), blue squares included (a white sheet with the code on it);
- ``white_region``: every white square of the floor's middle third (in both
  directions), the floor's own markers elsewhere.

Hand printing (``hand_printed``), per marker and seeded:

- the printed edge, quiet zone included, uniform in ``size_range`` (fraction of a
  square, up to the whole square).  It is written to floor.yaml's ``size_m``: a
  lab knows what it printed;
- the sheet turned by up to +-``turn_deg`` and its centre off the square's by
  up to +-``offset`` (fraction of a square, per axis).  These are NOT in the map:
  floor.yaml keeps each marker's nominal square and ``up_deg``, so a marker's
  corners are only known to the map within the offset and turn.

A sheet may reach into the squares next to its own, but never into another
marker's square, and no square is reached by two sheets: where it would, its
offset is halved (up to four times, then dropped), and a sheet that still
collides is shrunk until it fits in its own square.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from groundgazer.floor import FloorMap, Marker
from groundgazer.markers import DEFAULT_KIND, marker_kind
from groundgazer.sim.shading import CELLS_PER_SQUARE, MarkerPrint, sheet_cell_box

MARKER_LAYOUTS = ("every_third", "white_region")


def layout_floor(floor: FloorMap, layout: str, *, size: float) -> FloorMap:
    """``floor`` with its markers replaced by ``layout``'s, each ``size`` of a square (edge)."""
    if layout not in MARKER_LAYOUTS:
        raise ValueError(
            f"marker_layout: expected one of {', '.join(MARKER_LAYOUTS)}, got {layout!r}"
        )
    kind = floor.markers[0].kind if floor.markers else DEFAULT_KIND
    dictionary = floor.markers[0].dictionary if floor.markers else None
    cols, rows = floor.columns, floor.rows
    if layout == "every_third":
        squares = [(i, j) for j in range(1, rows, 3) for i in range(1, cols, 3)]
        kept: list[Marker] = []
    else:
        region_i, region_j = range(cols // 3, cols - cols // 3), range(rows // 3, rows - rows // 3)
        squares = [
            (i, j) for j in region_j for i in region_i if floor.square_color(i, j) == "white"
        ]
        inside = set(squares)
        # The floor's own markers outside the region (and not touching it) stay.
        kept = [
            m
            for m in floor.markers
            if not any(
                (m.square[0] + di, m.square[1] + dj) in inside
                for di in (-1, 0, 1)
                for dj in (-1, 0, 1)
            )
        ]
    new = marker_kind(kind).lay_out(
        squares, dictionary=dictionary, size_m=size * floor.square_size_m
    )
    markers = [*kept, *new]
    if kind == "aruco":
        markers = [dataclasses.replace(m, payload=str(n)) for n, m in enumerate(markers)]
    return dataclasses.replace(floor, markers=tuple(markers))


def hand_printed(
    floor: FloorMap,
    *,
    size_range: tuple[float, float] | None,
    turn_deg: float,
    offset: float,
    seed: int,
) -> tuple[FloorMap, tuple[MarkerPrint, ...]]:
    """(the map with the printed sizes, where each sheet really lies); see the module docstring."""
    rng = np.random.default_rng([int(seed), 0x4A4D])
    s = floor.square_size_m
    markers, prints = [], []
    # Every marker's own square is its own from the start: no other sheet may reach into it.
    reached = {marker.square: index for index, marker in enumerate(floor.markers)}
    for index, marker in enumerate(floor.markers):
        size = floor.marker_size_m(marker) / s
        if size_range is not None:
            size = float(rng.uniform(*size_range))
        turn = float(rng.uniform(-turn_deg, turn_deg)) if turn_deg > 0 else 0.0
        shift = rng.uniform(-offset, offset, 2) if offset > 0 else np.zeros(2)
        angle = math.radians(marker.up_deg + turn)
        for attempt in range(6):
            squares = _squares_reached(marker.square, shift, size, angle)
            if all(reached.get(square, index) == index for square in squares):
                break
            shift = shift * 0.5 if attempt < 4 else np.zeros(2)
        else:
            # Still colliding: shrink the sheet into its own square.
            size = min(size, 0.999 / (abs(math.cos(angle)) + abs(math.sin(angle))))
            squares = _squares_reached(marker.square, shift, size, angle)
        for square in squares:
            reached[square] = index
        markers.append(dataclasses.replace(marker, size_m=size * s))
        prints.append(MarkerPrint(offset_squares=(float(shift[0]), float(shift[1])), turn_deg=turn))
    return dataclasses.replace(floor, markers=tuple(markers)), tuple(prints)


def printed_corners_m(floor: FloorMap, marker: Marker, placed: MarkerPrint) -> np.ndarray:
    """The printed sheet's corners in W (m), ``(4, 2)``: top-left, top-right, bottom-right, bottom-left
    in the marker's own orientation (its top edge faces ``up_deg + turn_deg``)."""
    s = floor.square_size_m
    centre = (np.asarray(marker.square, dtype=np.float64) + 0.5 + placed.offset_squares) * s
    half = floor.marker_size_m(marker) / 2
    angle = math.radians(marker.up_deg + placed.turn_deg)
    up = np.array([math.cos(angle), math.sin(angle)])
    right = np.array([up[1], -up[0]])  # the top edge runs left to right seen with up on top
    return centre + half * np.array([up - right, up + right, -up + right, -up - right])


def _squares_reached(
    square: tuple[int, int], shift: np.ndarray, size: float, angle: float
) -> set[tuple[int, int]]:
    C = CELLS_PER_SQUARE
    centre = (square[0] + 0.5 + float(shift[0]), square[1] + 0.5 + float(shift[1]))
    x0, x1, y0, y1 = sheet_cell_box(centre, size, angle)
    return {
        (i, j)
        for i in range(math.floor(x0 / C), (x1 - 1) // C + 1)
        for j in range(math.floor(y0 / C), (y1 - 1) // C + 1)
    }
