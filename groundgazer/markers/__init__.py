"""Floor markers: one module per marker kind, behind this registry.

A ``MarkerKind`` (``base``) is all GroundGazer knows about one kind of marker:
the payloads ``floor make`` gives (``lay_out``), what a valid marker of the
kind is in a floor map (``check``), its printed module grid (``modules``: what
the sheets print and the simulator draws), and how to find it in an image
(``detect``: what the localizer runs).  The kinds are ``qr``
(``groundgazer.markers.qr``) and ``aruco`` (``groundgazer.markers.aruco``).

Adding a kind: write ``groundgazer/markers/<kind>.py`` with a ``MarkerKind``
subclass and add it to ``KINDS`` below; floor.yaml validation, ``floor make
--kind``, the sheets, the simulator and the localizer then know it.
"""

from __future__ import annotations

import numpy as np

from groundgazer.errors import FloorMapError
from groundgazer.markers.aruco import ArucoKind
from groundgazer.markers.base import FoundMarker, Marker, MarkerKind, MarkerProblem, marker_gray
from groundgazer.markers.qr import QrKind

# The registry, in the order kinds are searched in a frame.
KINDS: dict[str, MarkerKind] = {kind.name: kind for kind in (QrKind(), ArucoKind())}
DEFAULT_KIND = "qr"

__all__ = [
    "DEFAULT_KIND",
    "KINDS",
    "FoundMarker",
    "Marker",
    "MarkerKind",
    "MarkerProblem",
    "marker_gray",
    "marker_image",
    "marker_kind",
    "marker_modules",
]


def marker_kind(name: str) -> MarkerKind:
    """The registered kind called ``name``; FloorMapError (one line) for an unknown name."""
    kind = KINDS.get(name)
    if kind is None:
        raise FloorMapError(f"kind: expected one of {', '.join(KINDS)}, got {name!r}")
    return kind


def marker_modules(marker: Marker) -> np.ndarray:
    """The marker's module grid, quiet zone included: bool ``(n, n)``, True = dark module, row 0 = top edge.

    Raises FloorMapError if the marker cannot be drawn (an unknown kind, an
    ArUco id outside its dictionary or an unknown dictionary, text too long
    for a QR code).  The grid is the caller's own copy.
    """
    try:
        kind = marker_kind(marker.kind)
    except FloorMapError as exc:
        raise FloorMapError(f"marker {marker.payload!r}: {exc}") from None
    return kind.modules(marker).copy()


def marker_image(marker: Marker, *, px_per_module: int) -> np.ndarray:
    """The marker as a gray image, uint8 ``(n * px_per_module, n * px_per_module)``; 255 = white paper, 0 = ink.

    Row 0 is the marker's top edge (the edge that faces ``marker.up_deg`` on the floor).
    """
    if not isinstance(px_per_module, int | np.integer) or px_per_module < 1:
        raise ValueError(f"px_per_module: expected a positive integer, got {px_per_module!r}")
    modules = marker_modules(marker)
    block = np.ones((px_per_module, px_per_module), dtype=np.uint8)
    return np.where(np.kron(modules, block).astype(bool), 0, 255).astype(np.uint8)
