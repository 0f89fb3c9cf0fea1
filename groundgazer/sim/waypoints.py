"""Waypoints for a drive through the hard places: over marker sheets, beside them, through
lattice corners and along edges (``drive="features"``).

Candidate places, each a point in W:

- ``marker``: the centre of a marker's printed sheet (the crosshair crosses the code);
- ``corner``: a lattice corner, in half the cases exactly, else up to 15 mm off it
  (the laser arms then cover the corners nearest the crosshair);
- ``beside``: the centre of a square next to a marker's square (a marker in the
  square beside the crosshair's);
- ``edge``: three points on a grid line, 0.3 squares apart, the middle one at an
  edge's midpoint (the crosshair drives along the edge).

The seeded base loop (``trajectory.make_trajectory``) is walked; every
``spacing_m`` along it the next kind in the cycle marker, corner, beside, edge
is taken -- its candidate closest to that point of the loop, within a corridor
of 0.25 m (0.12 m for corners and edges) and ahead of the last waypoint (the
order along the loop is kept, so the drive never turns back); where no
candidate of any kind is near, the loop's own point is taken.  Every waypoint
is reached exactly at a frame time (``make_waypoint_trajectory``).
"""

from __future__ import annotations

import numpy as np

from groundgazer.floor import FloorMap
from groundgazer.sim.trajectory import Loop

KINDS = ("marker", "corner", "beside", "edge")
_CORRIDOR_M = {"marker": 0.25, "corner": 0.12, "beside": 0.25, "edge": 0.12}
_EDGE_STEP = 0.3  # squares between the three points of an edge pass
_CORNER_JITTER_M = 0.015


def feature_waypoints(
    floor: FloorMap,
    base: Loop,
    *,
    sheet_centres_m: np.ndarray,
    spacing_m: float,
    seed: int,
) -> np.ndarray:
    """Waypoints (N, 2) in driving order; ``sheet_centres_m`` (M, 2): where the markers really lie."""
    rng = np.random.default_rng([int(seed), 0x3A9])
    phi = base.phi_table[::10]
    path = base.point(phi)
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(path, axis=0), axis=1))])
    length = float(arc[-1])
    candidates = _candidates(floor, sheet_centres_m, rng)
    projected = {kind: _project(points, path, arc) for kind, (points, _) in candidates.items()}
    waypoints: list[np.ndarray] = []
    last = 0.0
    turn = 0
    while last + 1.5 * spacing_m < length:
        target = last + spacing_m
        chosen = None
        for attempt in range(len(KINDS)):
            kind = KINDS[(turn + attempt) % len(KINDS)]
            along, distance = projected[kind]
            ok = (
                (along > last + 0.5 * spacing_m)
                & (along < last + 1.5 * spacing_m)
                & (distance < _CORRIDOR_M[kind])
            )
            if np.any(ok):
                index = np.flatnonzero(ok)
                best = index[np.argmin(np.abs(along[index] - target) + distance[index])]
                chosen = (kind, best)
                break
        turn += 1
        if chosen is None:
            waypoints.append(
                np.array([np.interp(target, arc, path[:, 0]), np.interp(target, arc, path[:, 1])])
            )
            last = target
            continue
        kind, best = chosen
        points, directions = candidates[kind]
        if kind == "edge":
            step = _EDGE_STEP * floor.square_size_m * directions[best]
            # Drive along the edge the way the loop goes there.
            at = int(np.searchsorted(arc, projected[kind][0][best]))
            heading = path[min(at + 1, len(path) - 1)] - path[max(at - 1, 0)]
            if step @ heading < 0:
                step = -step
            waypoints.extend([points[best] - step, points[best], points[best] + step])
        else:
            waypoints.append(points[best])
        last = float(projected[kind][0][best])
    return np.asarray(waypoints)


def _candidates(
    floor: FloorMap, sheet_centres_m: np.ndarray, rng: np.random.Generator
) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """kind -> (points (K, 2) m, directions (K, 2): along the edge for ``edge``, else zeros)."""
    s = floor.square_size_m
    cols, rows = floor.columns, floor.rows
    marker_squares = {m.square for m in floor.markers}
    corners = np.array([(i, j) for i in range(1, cols) for j in range(1, rows)], dtype=float) * s
    jitter = rng.uniform(-_CORNER_JITTER_M, _CORNER_JITTER_M, corners.shape)
    jitter[rng.uniform(size=len(corners)) < 0.5] = 0.0  # half of them exactly on the corner
    corners = corners + jitter
    beside = sorted(
        {
            (i + di, j + dj)
            for i, j in marker_squares
            for di, dj in ((1, 0), (-1, 0), (0, 1), (0, -1))
            if floor.contains_square(i + di, j + dj) and (i + di, j + dj) not in marker_squares
        }
    )
    edges, directions = [], []
    for i in range(1, cols):
        for j in range(1, rows - 1):
            if (i - 1, j) not in marker_squares and (i, j) not in marker_squares:
                edges.append((i * s, (j + 0.5) * s))
                directions.append((0.0, 1.0))
    for j in range(1, rows):
        for i in range(1, cols - 1):
            if (i, j - 1) not in marker_squares and (i, j) not in marker_squares:
                edges.append(((i + 0.5) * s, j * s))
                directions.append((1.0, 0.0))

    def plain(points) -> tuple[np.ndarray, np.ndarray]:
        points = np.asarray(points, dtype=float).reshape(-1, 2)
        return points, np.zeros_like(points)

    return {
        "marker": plain(sheet_centres_m),
        "corner": plain(corners),
        "beside": plain((np.asarray(beside, dtype=float).reshape(-1, 2) + 0.5) * s),
        "edge": (
            np.asarray(edges, dtype=float).reshape(-1, 2),
            np.asarray(directions).reshape(-1, 2),
        ),
    }


def _project(
    points: np.ndarray, path: np.ndarray, arc: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """(arc length of the nearest path point, distance to it) of each point, (K,) each."""
    along = np.empty(len(points))
    distance = np.empty(len(points))
    for start in range(0, len(points), 256):
        chunk = points[start : start + 256]
        d2 = ((chunk[:, None, :] - path[None, :, :]) ** 2).sum(axis=2)
        nearest = np.argmin(d2, axis=1)
        along[start : start + 256] = arc[nearest]
        distance[start : start + 256] = np.sqrt(d2[np.arange(len(chunk)), nearest])
    return along, distance
