"""ArUco markers (``kind: aruco``): payload = the id as digits, in an OpenCV dictionary, found with cv2.aruco.

Printed grid: ``cv2.aruco`` dictionary ``marker.dictionary`` (default
``DEFAULT_DICTIONARY``), id = the payload digits; the black border of one
module is part of the marker, plus a white border (quiet zone) of
``QUIET_MODULES``.  In a floor map the id must exist in the dictionary.
"""

from __future__ import annotations

from collections.abc import Sequence
from functools import lru_cache
from typing import ClassVar

import cv2
import numpy as np

from groundgazer.cvcompat import ids1, quads
from groundgazer.errors import FloorMapError
from groundgazer.markers.base import FoundMarker, Marker, MarkerKind, MarkerProblem

DEFAULT_DICTIONARY = "DICT_4X4_250"
QUIET_MODULES = 1


class ArucoKind(MarkerKind):
    """Markers from ``cv2.aruco``'s predefined dictionaries (also AprilTag's: ``DICT_APRILTAG_36h11``, ...)."""

    name = "aruco"
    payload_help = "ArUco payloads are the ids 0, 1, ..."
    default_dictionary: ClassVar[str] = DEFAULT_DICTIONARY

    def lay_out(
        self,
        squares: Sequence[tuple[int, int]],
        *,
        dictionary: str | None = None,
        size_m: float | None = None,
    ) -> tuple[Marker, ...]:
        name = dictionary or self.default_dictionary
        capacity = _id_count(aruco_dictionary(name))
        if len(squares) > capacity:
            raise FloorMapError(
                f"{len(squares)} markers need ids 0..{len(squares) - 1} but {name} holds only {capacity} "
                "(use a larger dictionary, e.g. DICT_4X4_1000, or a larger --marker-every)"
            )
        return tuple(
            Marker(
                payload=str(index), kind=self.name, square=square, size_m=size_m, dictionary=name
            )
            for index, square in enumerate(squares)
        )

    def check(self, marker: Marker) -> MarkerProblem | None:
        if not (marker.payload.isascii() and marker.payload.isdigit()):
            return MarkerProblem(
                "payload", f"an aruco payload is the marker id as digits, got {marker.payload!r}"
            )
        name = self.dictionary_of(marker)
        try:
            count = _id_count(aruco_dictionary(name))
        except FloorMapError:
            return MarkerProblem(
                "dictionary", f"unknown name {name!r} (expected e.g. {self.default_dictionary})"
            )
        if not int(marker.payload) < count:
            return MarkerProblem("payload", f"id out of range for {name} (0..{count - 1})")
        return None

    def modules(self, marker: Marker) -> np.ndarray:
        problem = self.check(marker)
        if problem is not None:
            raise FloorMapError(f"marker {marker.payload!r}: {problem.field}: {problem.reason}")
        return _aruco_modules(int(marker.payload), self.dictionary_of(marker))

    def detect(self, gray: np.ndarray, markers: Sequence[Marker]) -> list[FoundMarker]:
        found = []
        for name in sorted({self.dictionary_of(m) for m in markers} or {self.default_dictionary}):
            corners, ids, _rejected = _detector(name).detectMarkers(gray)
            # ArUco corners are clockwise from the marker's own top-left, like QR's.
            found += [
                FoundMarker(str(int(i)), c)
                for i, c in zip(ids1(ids), quads(list(corners)), strict=True)
            ]
        return found

    def dictionary_of(self, marker: Marker) -> str:
        """The dictionary ``marker`` is drawn from: its own, else the kind's default."""
        return marker.dictionary or self.default_dictionary


@lru_cache(maxsize=32)
def aruco_dictionary(name: str) -> cv2.aruco.Dictionary:
    """The predefined OpenCV dictionary named like ``DICT_4X4_250``; FloorMapError for unknown names."""
    code = getattr(cv2.aruco, name, None) if name.startswith("DICT_") else None
    if not isinstance(code, int):
        raise FloorMapError(
            f"aruco dictionary: unknown name {name!r} (expected e.g. {DEFAULT_DICTIONARY})"
        )
    return cv2.aruco.getPredefinedDictionary(code)


def _id_count(dictionary: cv2.aruco.Dictionary) -> int:
    return int(dictionary.bytesList.shape[0])


@lru_cache(maxsize=4096)
def _aruco_modules(marker_id: int, name: str) -> np.ndarray:
    dictionary = aruco_dictionary(name)
    bits = dictionary.markerSize
    # generateImageMarker at one pixel per module: the bits plus a one-module black border.
    image = cv2.aruco.generateImageMarker(dictionary, marker_id, bits + 2, borderBits=1)
    grid = np.zeros((bits + 2 + 2 * QUIET_MODULES,) * 2, dtype=bool)
    q = QUIET_MODULES
    grid[q:-q, q:-q] = np.asarray(image) < 128
    grid.flags.writeable = False
    return grid


@lru_cache(maxsize=8)
def _detector(name: str) -> cv2.aruco.ArucoDetector:
    params = cv2.aruco.DetectorParameters()
    params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
    return cv2.aruco.ArucoDetector(aruco_dictionary(name), params)
