"""What every marker kind provides (``MarkerKind``), and the marker record of the floor map (``Marker``).

A marker as printed is a square of ``FloorMap.marker_size_m(marker)`` metres,
quiet zone included, centred in its square and turned so that its top edge
(row 0 of its module grid) faces the world direction ``marker.up_deg``.
Module grids are indexed ``[row, column]``, row 0 at the top, as an image is.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Sequence
from dataclasses import dataclass
from typing import ClassVar, NamedTuple

import cv2
import numpy as np


@dataclass(frozen=True)
class Marker:
    """A global reference lying in one square, as ``floor.yaml`` records it.

    ``kind`` names its ``MarkerKind`` (``qr``, ``aruco``); ``payload`` is the
    exact text it decodes to; ``up_deg`` the world direction (CCW from +x) its
    top edge faces; ``size_m`` the printed edge length (default: 0.6 of a
    square); ``dictionary`` the family of codes within the kind, for kinds that
    have one (ArUco: the OpenCV dictionary, and the payload is the id as digits).
    """

    payload: str
    kind: str
    square: tuple[int, int]
    up_deg: float = 90.0
    size_m: float | None = None
    dictionary: str | None = None

    def center_m(self, square_size_m: float) -> np.ndarray:
        """Marker centre in W (the centre of its square), metres, shape (2,)."""
        return (np.asarray(self.square, dtype=np.float64) + 0.5) * square_size_m


class MarkerProblem(NamedTuple):
    """Why a marker cannot be in a floor map: the ``field`` of the marker at fault and a one-line ``reason``."""

    field: str
    reason: str


class FoundMarker(NamedTuple):
    """One marker found in an image: its ``payload`` and ``corners_px`` (4,2).

    The corners are the searched image's own pixels of the marker's top-left,
    top-right, bottom-right and bottom-left corners in the marker's orientation
    (its top edge is the one facing ``up_deg`` on the floor).
    """

    payload: str
    corners_px: np.ndarray


class MarkerKind(ABC):
    """One kind of floor marker: its payloads, its floor-map rules, its printed grid, its detector.

    A kind is stateless; the registry (``groundgazer.markers.KINDS``) holds one
    instance per kind under its ``name``.
    """

    name: ClassVar[str]
    """The ``kind`` in floor.yaml and the ``--kind`` choice of ``floor make``."""
    payload_help: ClassVar[str]
    """One phrase for ``floor make --help``: which payloads ``lay_out`` gives."""
    default_dictionary: ClassVar[str | None] = None
    """The dictionary a marker without one uses, for kinds that have dictionaries."""

    @abstractmethod
    def lay_out(
        self,
        squares: Sequence[tuple[int, int]],
        *,
        dictionary: str | None = None,
        size_m: float | None = None,
    ) -> tuple[Marker, ...]:
        """One marker of this kind per square, in order, top edge facing +y, with ``floor make``'s payloads.

        ``dictionary`` is ignored by kinds without dictionaries.  Raises
        FloorMapError (one line) if the kind cannot name that many squares.
        """

    @abstractmethod
    def check(self, marker: Marker) -> MarkerProblem | None:
        """Why ``marker`` cannot exist as this kind (e.g. an ArUco id outside its dictionary), or None."""

    @abstractmethod
    def modules(self, marker: Marker) -> np.ndarray:
        """The printed module grid, quiet zone included: bool ``(n, n)``, True = dark module, row 0 = top edge.

        The grid may be shared (read-only); ``groundgazer.markers.marker_modules``
        returns a copy.  Raises FloorMapError if the marker cannot be drawn.
        """

    @abstractmethod
    def detect(self, gray: np.ndarray, markers: Sequence[Marker]) -> list[FoundMarker]:
        """Every marker of this kind in the gray uint8 image ``gray``.

        ``markers`` are the floor's markers of this kind (a kind with
        dictionaries searches theirs; empty: its default).  Payloads of markers
        that the floor does not hold are returned too.
        """


def marker_gray(image: np.ndarray) -> np.ndarray:
    """The gray image markers are searched in: a gray ``image`` as it is, a BGR one's red channel.

    Red is the channel least touched by the green laser, and ink against white
    paper is as strong in it as in gray.
    """
    if image.ndim == 2:
        return image
    return cv2.extractChannel(image, 2)
