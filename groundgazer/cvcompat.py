"""The one place where OpenCV's output shapes are normalised.

OpenCV 5 returns flatter arrays than 4.x for some functions (HoughLinesP
``(N,4)`` instead of ``(N,1,4)``, chessboard corners ``(N,2)`` instead of
``(N,1,2)``, aruco ids ``(N,)`` instead of ``(N,1)``).  Every raw OpenCV result
that the library keeps passes through one of these adapters.
"""

from __future__ import annotations

import numpy as np


def points2(points: np.ndarray | None) -> np.ndarray:
    """Any OpenCV point array (``(N,2)``, ``(N,1,2)``, ``(1,N,2)``, None) -> float64 ``(N,2)``."""
    if points is None:
        return np.zeros((0, 2), dtype=np.float64)
    return np.asarray(points, dtype=np.float64).reshape(-1, 2)


def ids1(ids: np.ndarray | None) -> np.ndarray:
    """Marker ids (``(N,)`` or ``(N,1)`` or None) -> int64 ``(N,)``."""
    if ids is None:
        return np.zeros((0,), dtype=np.int64)
    return np.asarray(ids, dtype=np.int64).reshape(-1)


def quads(corners: np.ndarray | list | tuple | None) -> np.ndarray:
    """Marker corner sets (list of ``(1,4,2)``, ``(N,4,2)``, ``(N,1,4,2)``, None) -> float64 ``(N,4,2)``."""
    if corners is None:
        return np.zeros((0, 4, 2), dtype=np.float64)
    if isinstance(corners, list | tuple):
        if len(corners) == 0:
            return np.zeros((0, 4, 2), dtype=np.float64)
        corners = np.stack([np.asarray(c, dtype=np.float64).reshape(4, 2) for c in corners])
    return np.asarray(corners, dtype=np.float64).reshape(-1, 4, 2)


def as_cv_points(points: np.ndarray) -> np.ndarray:
    """float64/32 ``(N,2)`` -> contiguous float64 ``(N,1,2)``, the shape every OpenCV point function accepts."""
    return np.ascontiguousarray(np.asarray(points, dtype=np.float64).reshape(-1, 1, 2))
