"""Marker images: the module grids of the QR codes and ArUco markers that name floor squares.

A marker as printed is a square of ``FloorMap.marker_size_m(marker)`` metres,
quiet zone included, centred in its square and turned so that its top edge
(row 0 of the grids below) faces the world direction ``marker.up_deg``.

Grids are indexed ``[row, column]``, row 0 at the top, as an image is:

- QR (``kind: qr``): ``segno``, error correction level M (not boosted), the
  smallest version that holds the payload, plus a quiet zone of 2 modules.
- ArUco (``kind: aruco``): ``cv2.aruco`` dictionary ``marker.dictionary``
  (default ``DICT_4X4_250``), id = the payload digits; the black border of one
  module is part of the marker, plus a white border (quiet zone) of 1 module.

The simulator samples ``marker_modules`` directly; the printable sheets use
``marker_image``.
"""

from __future__ import annotations

from functools import lru_cache

import cv2
import numpy as np
import segno

from groundgazer.errors import FloorMapError
from groundgazer.floor import Marker

QR_QUIET_MODULES = 2
ARUCO_QUIET_MODULES = 1
DEFAULT_ARUCO_DICTIONARY = "DICT_4X4_250"


def marker_modules(marker: Marker) -> np.ndarray:
    """The marker's module grid, quiet zone included: bool ``(n, n)``, True = dark module.

    Raises FloorMapError if the payload does not fit the marker kind (an ArUco id
    outside its dictionary, an unknown dictionary name, text too long for a QR code).
    """
    if marker.kind == "qr":
        grid = _qr_modules(marker.payload)
    elif marker.kind == "aruco":
        grid = _aruco_modules(marker.payload, marker.dictionary or DEFAULT_ARUCO_DICTIONARY)
    else:
        raise FloorMapError(
            f"marker {marker.payload!r}: kind: expected qr or aruco, got {marker.kind!r}"
        )
    return grid.copy()  # the cached grid stays untouched by callers


def marker_image(marker: Marker, *, px_per_module: int) -> np.ndarray:
    """The marker as a gray image, uint8 ``(n * px_per_module, n * px_per_module)``; 255 = white paper, 0 = ink.

    Row 0 is the marker's top edge (the edge that faces ``marker.up_deg`` on the floor).
    """
    if not isinstance(px_per_module, int | np.integer) or px_per_module < 1:
        raise ValueError(f"px_per_module: expected a positive integer, got {px_per_module!r}")
    modules = marker_modules(marker)
    block = np.ones((px_per_module, px_per_module), dtype=np.uint8)
    return np.where(np.kron(modules, block).astype(bool), 0, 255).astype(np.uint8)


@lru_cache(maxsize=4096)
def _qr_modules(payload: str) -> np.ndarray:
    try:
        code = segno.make_qr(payload, error="m", boost_error=False)
    except segno.DataOverflowError as exc:
        raise FloorMapError(f"marker {payload!r}: too long for a QR code at error level M") from exc
    rows = [list(row) for row in code.matrix_iter(scale=1, border=QR_QUIET_MODULES)]
    grid = np.array(rows, dtype=bool)
    grid.flags.writeable = False
    return grid


@lru_cache(maxsize=4096)
def _aruco_modules(payload: str, dictionary_name: str) -> np.ndarray:
    dictionary = aruco_dictionary(dictionary_name)
    marker_id = int(payload)
    count = dictionary.bytesList.shape[0]
    if not 0 <= marker_id < count:
        raise FloorMapError(
            f"marker {payload!r}: id out of range for {dictionary_name} (0..{count - 1})"
        )
    bits = dictionary.markerSize
    # generateImageMarker at one pixel per module: the bits plus a one-module black border.
    image = cv2.aruco.generateImageMarker(dictionary, marker_id, bits + 2, borderBits=1)
    grid = np.zeros((bits + 2 + 2 * ARUCO_QUIET_MODULES,) * 2, dtype=bool)
    q = ARUCO_QUIET_MODULES
    grid[q:-q, q:-q] = np.asarray(image) < 128
    grid.flags.writeable = False
    return grid


def aruco_dictionary(name: str) -> cv2.aruco.Dictionary:
    """The predefined OpenCV dictionary named like ``DICT_4X4_250``; FloorMapError for unknown names."""
    code = getattr(cv2.aruco, name, None) if name.startswith("DICT_") else None
    if not isinstance(code, int):
        raise FloorMapError(f"aruco dictionary: unknown name {name!r} (expected e.g. DICT_4X4_250)")
    return cv2.aruco.getPredefinedDictionary(code)
