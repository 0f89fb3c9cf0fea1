"""Floor markers (QR via zxing-cpp, ArUco via cv2.aruco) -> payload, raw-pixel corners, square.

QR codes seen through a strong fisheye rarely decode in the raw image; they
do in a top-down view (the paper undistorts first, section "QR code detection
and masking").  Pass a ``FloorWindow`` built with ``top_down=True`` (see
``regions.square_window``) to search a precomputed view around the
crosshair; corners come back in raw pixels either way.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from functools import lru_cache

import cv2
import numpy as np
import zxingcpp

from groundgazer.cvcompat import ids1, quads
from groundgazer.floor import FloorMap, Marker
from groundgazer.localize.regions import FloorWindow
from groundgazer.rig import Rig

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class MarkerDetection:
    """One decoded marker.

    ``corners_px`` (4,2): raw pixels of the marker's top-left, top-right,
    bottom-right, bottom-left corners in the marker's own orientation (its top
    edge is the one facing ``marker.up_deg`` on the floor).  ``square`` is the
    floor square the payload names (None if the floor map does not know it).
    """

    payload: str
    kind: str
    corners_px: np.ndarray
    square: tuple[int, int] | None
    marker: Marker | None = None

    def __post_init__(self) -> None:
        corners = np.asarray(self.corners_px, dtype=np.float64)
        if corners.shape != (4, 2):
            raise ValueError(f"MarkerDetection.corners_px: expected (4,2), got {corners.shape}")
        object.__setattr__(self, "corners_px", corners)

    @property
    def centre_px(self) -> np.ndarray:
        return self.corners_px.mean(axis=0)


def detect_markers(
    image: np.ndarray, *, floor: FloorMap, rig: Rig | None = None, window: FloorWindow | None = None
) -> list[MarkerDetection]:
    """Decode the floor's markers in ``image`` (BGR or gray).

    With ``window`` (and ``rig``), the raw ``image`` is first sampled into that
    top-down window and corners are mapped back to raw pixels; without, the
    image is searched as given and corners are in its own pixels.
    """
    if window is not None and rig is None:
        raise ValueError("detect_markers: a window needs the rig that built it")
    gray = _gray(image)
    view = window.sample(gray) if window is not None else gray
    kinds = {m.kind for m in floor.markers}
    found: list[tuple[str, str, np.ndarray]] = []
    if "qr" in kinds or not kinds:
        found += [(payload, "qr", corners) for payload, corners in decode_qr(view)]
    for dictionary in sorted(
        {m.dictionary or "DICT_4X4_250" for m in floor.markers if m.kind == "aruco"}
    ):
        found += _decode_aruco(view, dictionary)
    by_payload = floor.marker_by_payload()
    detections = []
    for payload, kind, corners_view in found:
        if window is not None and rig is not None:
            corners_px = rig.pixels_from_robot(window.robot_from_window(corners_view))
        else:
            corners_px = corners_view
        if not np.isfinite(corners_px).all():
            continue
        marker = by_payload.get(payload)
        if marker is not None and marker.kind != kind:
            marker = None
        detections.append(
            MarkerDetection(payload, kind, corners_px, marker.square if marker else None, marker)
        )
    return detections


def _gray(image: np.ndarray) -> np.ndarray:
    if image.ndim == 2:
        return image
    # Red: the least touched by the green laser, and QR ink vs white paper is as strong as in gray.
    return cv2.extractChannel(image, 2)


def decode_qr(image: np.ndarray) -> list[tuple[str, np.ndarray]]:
    """Decode every QR code in ``image`` (BGR or gray uint8) with the localizer's zxing-cpp settings.

    Returns ``(payload, corners_px)`` per valid code; ``corners_px`` (4,2) are
    the image's own pixels of the code's top-left, top-right, bottom-right and
    bottom-left corners in the code's orientation.  A BGR image is read in its
    red channel (the localizer's choice: least touched by the green laser).
    QR only, rotations tried, no downscale or invert passes (they cost time and
    a floor's codes are dark on light at a known scale).  This is the decoder
    ``detect_markers`` uses.
    """
    view = _gray(np.asarray(image))
    results = zxingcpp.read_barcodes(
        view,
        formats=zxingcpp.BarcodeFormats(zxingcpp.BarcodeFormat.QRCode),
        try_rotate=True,
        try_downscale=False,
        try_invert=False,
    )
    out = []
    for result in results:
        if not result.valid:
            continue
        p = result.position
        corners = np.array(
            [
                [p.top_left.x, p.top_left.y],
                [p.top_right.x, p.top_right.y],
                [p.bottom_right.x, p.bottom_right.y],
                [p.bottom_left.x, p.bottom_left.y],
            ],
            dtype=np.float64,
        )
        out.append((result.text, corners))
    return out


@lru_cache(maxsize=8)
def _aruco_detector(dictionary: str) -> cv2.aruco.ArucoDetector:
    code = getattr(cv2.aruco, dictionary, None)
    if code is None:
        raise ValueError(f"unknown ArUco dictionary {dictionary!r}")
    params = cv2.aruco.DetectorParameters()
    params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
    return cv2.aruco.ArucoDetector(cv2.aruco.getPredefinedDictionary(code), params)


def _decode_aruco(view: np.ndarray, dictionary: str) -> list[tuple[str, str, np.ndarray]]:
    corners, ids, _rejected = _aruco_detector(dictionary).detectMarkers(view)
    # ArUco corners are clockwise from the marker's own top-left, like QR's.
    return [(str(int(i)), "aruco", c) for i, c in zip(ids1(ids), quads(list(corners)), strict=True)]
