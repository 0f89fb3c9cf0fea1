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

import math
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
    """The print's edge displacements, tabulated over the shader's padded grid (squares).

    Edges are indexed in padded square units: the vertical edge (e, k) is the line x = e
    between y = k and k + 1, at ``e * padded_rows + k``; the horizontal edge (e, k) the line
    y = e between x = k and k + 1, at ``vertical_count + e * padded_columns + k``.  Per edge:
    ``base`` (bleed + its own error), ``rag`` (the rag's std) and ``phase`` (where along the
    noise table it starts); all zero on edges that do not lie between two floor squares.
    ``noise``: unit values at the rag's spacing, long enough that no lookup wraps.
    """

    columns: int
    rows: int
    pad: int
    base: np.ndarray
    rag: np.ndarray
    phase: np.ndarray
    inv_rag_length: float
    noise: np.ndarray
    margin_squares: float
    inner: np.ndarray  # bool: the edge lies between two floor squares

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
        cols, rows = floor.columns, floor.rows
        width, height = cols + 2 * pad, rows + 2 * pad
        # Inner edges: x = 1 .. cols - 1 between two rows, y = 1 .. rows - 1 between two columns.
        vertical = np.zeros((width + 1, height), dtype=bool)
        horizontal = np.zeros((height + 1, width), dtype=bool)
        vertical[pad + 1 : pad + cols, pad : pad + rows] = True
        horizontal[pad + 1 : pad + rows, pad : pad + cols] = True
        inner = np.concatenate([vertical.ravel(), horizontal.ravel()])
        errors = np.clip(rng.standard_normal(int(inner.sum())), -_EDGE_CLIP, _EDGE_CLIP)
        base = np.zeros(inner.size)
        base[inner] = (bleed_m + edge_error_m * errors) / s
        rag = np.where(inner, rag_m / s, 0.0)
        phase = (np.arange(base.size) * _GOLDEN % 1.0) * _RAG_TABLE
        inv_length = s / rag_length_m
        # Longest lookup: the far end of the padded grid plus the largest phase.
        span = int(math.ceil(max(width, height) * inv_length)) + _RAG_TABLE + 2
        unit = np.clip(rng.standard_normal(_RAG_TABLE), -_RAG_CLIP, _RAG_CLIP) / _RAG_NORM
        noise = np.resize(unit, span)  # repeats the table: a lookup never needs to wrap
        margin = float(np.abs(base).max() + np.abs(rag).max() * _RAG_CLIP / _RAG_NORM) + 1e-6
        return cls(
            columns=cols,
            rows=rows,
            pad=pad,
            base=base.astype(np.float32),
            rag=rag.astype(np.float32),
            phase=phase.astype(np.float32),
            inv_rag_length=float(inv_length),
            noise=noise.astype(np.float32),
            margin_squares=margin,
            inner=inner,
        )

    def _edge_index(self, vertical: bool, line: np.ndarray, across: np.ndarray) -> np.ndarray:
        """Flat edge indices (int64) from padded line numbers and the square index along them."""
        width, height = self.columns + 2 * self.pad, self.rows + 2 * self.pad
        if vertical:
            return (line * np.float32(height) + across).astype(np.int64)
        offset = np.float32((width + 1) * height)
        return (line * np.float32(width) + across + offset).astype(np.int64)

    def _delta_at(self, edge: np.ndarray, along: np.ndarray) -> np.ndarray:
        """Displacement (squares, towards white) of ``edge`` at padded coordinate ``along``."""
        out = self.base.take(edge)
        rag = self.rag.take(edge)
        if np.any(rag):
            position = along * np.float32(self.inv_rag_length)
            position += self.phase.take(edge)
            first = np.floor(position)
            fraction = position - first
            k = first.astype(np.int64)
            a, b = self.noise.take(k), self.noise.take(k + 1)
            b -= a
            b *= fraction
            b += a
            b *= rag
            out += b
        return out

    def delta(self, vertical: bool, i: np.ndarray, j: np.ndarray, along: np.ndarray) -> np.ndarray:
        """Displacement (squares, towards white) of edges at floor indices (i, j), at ``along``
        (floor squares along the edge).  A vertical edge (i, j) is the line x = i between
        y = j and j + 1; a horizontal edge (i, j) the line y = j between x = i and i + 1."""
        p = np.float32(self.pad)
        i32, j32 = np.asarray(i, np.float32) + p, np.asarray(j, np.float32) + p
        edge = (
            self._edge_index(vertical, i32, j32) if vertical else self._edge_index(False, j32, i32)
        )
        return self._delta_at(edge, np.asarray(along, np.float32) + p)

    def apply(self, code: np.ndarray, xs: np.ndarray, ys: np.ndarray, surface) -> None:
        """Turn the codes of plain blue/white samples (padded units) that the print's edges move across.

        Only the nearest vertical and the nearest horizontal grid line can be within the margin of
        a point; a white point turns blue where the blue side reaches it (distance < delta), a
        blue point white where the white side does (distance < -delta).
        """
        margin = np.float32(self.margin_squares)
        line_x, line_y = np.rint(xs), np.rint(ys)
        off_x, off_y = xs - line_x, ys - line_y  # signed offsets from the nearest lines
        np.abs(off_x, out=off_x)
        np.abs(off_y, out=off_y)
        near_x, near_y = off_x < margin, off_y < margin
        near = np.flatnonzero(near_x | near_y)
        if near.size == 0:
            return
        near_code = code.take(near)
        plain = (near_code == surface.white) | (near_code == surface.blue)
        near, near_code = near[plain], near_code[plain]
        white = near_code == surface.white
        flip = np.zeros(near.size, dtype=bool)
        for vertical, close, line, distance, along in (
            (True, near_x, line_x, off_x, ys),
            (False, near_y, line_y, off_y, xs),
        ):
            candidates = np.flatnonzero(close.take(near))
            if candidates.size == 0:
                continue
            at = near.take(candidates)
            position = along.take(at)
            edge = self._edge_index(vertical, line.take(at), np.floor(position))
            delta = self._delta_at(edge, position)
            d = distance.take(at)
            # White: the blue side reaches it if d < delta; blue: the white side if d < -delta.
            crossed = np.where(white.take(candidates), d < delta, d < -delta)
            flip[candidates[crossed]] = True
        turned = near[flip]
        code[turned] = np.where(
            code.take(turned) == surface.white, np.float32(surface.blue), np.float32(surface.white)
        )
