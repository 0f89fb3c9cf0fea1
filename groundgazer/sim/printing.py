"""Errors of the mat's print: ink bleed, ragged edges, edges a little off their place.

Every chessboard edge (between two squares of the floor) is displaced, per point
along it, by

    delta(edge, t) = bleed + edge_error(edge) + rag(edge, t)

towards its white side (delta > 0: the blue grows):

- ``bleed`` (``print_bleed_m``): the blue ink spreads by this much on every edge;
  the white squares shrink by it on all four sides, so at a corner the two blue
  squares join by a bridge 2 x bleed wide.  By symmetry the X-corner's saddle
  stays in place;
- ``edge_error`` (``print_edge_error_m``): each edge of each square off by a
  normal error of this std (clipped at 2.5 std): squares a little too big or too
  small, corners a little off the lattice;
- ``rag`` (``print_edge_rag_m``, ``print_edge_rag_length_m``): a ragged edge,
  1D noise along the edge with this std and correlation length (linear
  interpolation of normal values, clipped at 3 std, at that spacing).

The map keeps the nominal edges: the truth is the robot pose in map
coordinates, and the print deviates from the map by at most ``margin``.  Only
the floor's chessboard is affected (not marker sheets, not the background).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from groundgazer.floor import FloorMap

_RAG_TABLE = 1 << 16
_GOLDEN = 0.6180339887498949
_EDGE_CLIP = 2.5
_RAG_CLIP = 3.0
_RAG_NORM = np.sqrt(2.0 / 3.0)  # std of linearly interpolated unit normals, averaged over a step


@dataclass(frozen=True, eq=False)
class PrintErrors:
    """The print's edge displacements in padded square units (see the module docstring).

    ``edge_error`` float32 (vertical edges, then horizontal ones); ``rag_table`` float32
    (65536,) unit values; ``pad``: the padding of the shader's coordinates.
    """

    columns: int
    rows: int
    pad: int
    bleed: float
    edge_error: np.ndarray
    rag: float
    inv_rag_length: float
    rag_table: np.ndarray

    @classmethod
    def random(
        cls,
        floor: FloorMap,
        *,
        bleed_m: float,
        edge_error_m: float,
        rag_m: float,
        rag_length_m: float,
        pad: int,
        seed: int,
    ) -> PrintErrors:
        """A seeded print of ``floor`` with these magnitudes (metres)."""
        rng = np.random.default_rng([int(seed), 0x9121])
        s = floor.square_size_m
        edges = (floor.columns + 1) * floor.rows + (floor.rows + 1) * floor.columns
        errors = np.clip(rng.standard_normal(edges), -_EDGE_CLIP, _EDGE_CLIP) * (edge_error_m / s)
        table = np.clip(rng.standard_normal(_RAG_TABLE), -_RAG_CLIP, _RAG_CLIP) / _RAG_NORM
        return cls(
            columns=floor.columns,
            rows=floor.rows,
            pad=pad,
            bleed=bleed_m / s,
            edge_error=errors.astype(np.float32),
            rag=rag_m / s,
            inv_rag_length=s / rag_length_m,
            rag_table=table.astype(np.float32),
        )

    @property
    def margin_squares(self) -> float:
        """An upper bound of |delta| (squares)."""
        edge = float(np.abs(self.edge_error).max()) if self.edge_error.size else 0.0
        return abs(self.bleed) + edge + self.rag * _RAG_CLIP / _RAG_NORM + 1e-6

    def delta(self, vertical: bool, i: np.ndarray, j: np.ndarray, along: np.ndarray) -> np.ndarray:
        """Displacement (squares, towards white) of edges at floor indices (i, j), at ``along``.

        A vertical edge (i, j) is the line x = i between y = j and j + 1; a horizontal edge
        (i, j) the line y = j between x = i and i + 1.  ``along``: the coordinate along it.
        """
        if vertical:
            edge = i * self.rows + j
        else:
            edge = (self.columns + 1) * self.rows + j * self.columns + i
        out = self.edge_error.take(edge) + np.float32(self.bleed)
        if self.rag > 0:
            position = along * np.float32(self.inv_rag_length)
            position += (edge * _GOLDEN % 1.0 * _RAG_TABLE).astype(np.float32)
            first = np.floor(position)
            fraction = position - first
            k = first.astype(np.int64) & (_RAG_TABLE - 1)
            a, b = self.rag_table.take(k), self.rag_table.take((k + 1) & (_RAG_TABLE - 1))
            out += (a + (b - a) * fraction) * np.float32(self.rag)
        return out

    def apply(
        self,
        code: np.ndarray,
        xs: np.ndarray,
        ys: np.ndarray,
        surface,
        printable: np.ndarray | None = None,
    ) -> None:
        """Turn the codes of plain blue/white samples (padded units) that the print's edges move across.

        Only the nearest vertical and the nearest horizontal grid line can be within the margin of
        a point; a white point turns blue where the blue side reaches it (distance < delta), a
        blue point white where the white side does (distance < -delta).
        """
        margin = np.float32(self.margin_squares)
        off_x, off_y = xs - np.rint(xs), ys - np.rint(ys)  # signed offsets from the nearest lines
        near_lines = (np.abs(off_x) < margin) | (np.abs(off_y) < margin)
        if printable is not None:
            near_lines &= printable
        near = np.flatnonzero(near_lines)
        if near.size == 0:
            return
        near_code = code.take(near)
        plain = (near_code == surface.white) | (near_code == surface.blue)
        near, near_code = near[plain], near_code[plain]
        X, Y = xs.take(near), ys.take(near)
        flip = np.zeros(near.size, dtype=bool)
        white = near_code == surface.white
        # (offset from the line, the line's index, the index of the row/column along it, along)
        for vertical, offset, line, across, along, count, span in (
            (True, off_x.take(near), X, Y, Y, self.columns, self.rows),
            (False, off_y.take(near), Y, X, X, self.rows, self.columns),
        ):
            e = np.rint(line).astype(np.int64) - self.pad
            k = np.floor(across).astype(np.int64) - self.pad
            # Lines between two floor squares only (not the floor's outer edge).
            candidates = np.flatnonzero(
                (np.abs(offset) < margin) & (e > 0) & (e < count) & (k >= 0) & (k < span)
            )
            if candidates.size == 0:
                continue
            if vertical:
                delta = self.delta(
                    True,
                    e.take(candidates),
                    k.take(candidates),
                    along.take(candidates) - np.float32(self.pad),
                )
            else:
                delta = self.delta(
                    False,
                    k.take(candidates),
                    e.take(candidates),
                    along.take(candidates) - np.float32(self.pad),
                )
            d = np.abs(offset.take(candidates))
            crossed = np.where(white.take(candidates), d < delta, d < -delta)
            flip[candidates[crossed]] = True
        turned = near[flip]
        code[turned] = np.where(
            code.take(turned) == surface.white, np.float32(surface.blue), np.float32(surface.white)
        )
