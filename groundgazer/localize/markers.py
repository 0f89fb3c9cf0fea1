"""The localizer's view of the floor markers: payload, raw-pixel corners, square.

The marker kinds (``groundgazer.markers``: QR via zxing-cpp, ArUco via
cv2.aruco) find markers in one gray image; this adapter builds that image
(the frame's red channel, or a top-down window of it) and maps what they find
back to raw pixels and to the floor's squares.

QR codes seen through a strong fisheye rarely decode in the raw image; they
do in a top-down view (the paper undistorts first, section "QR code detection
and masking").  Pass a ``FloorWindow`` built with ``top_down=True`` (see
``regions.square_window``) to search a precomputed view around the
crosshair; corners come back in raw pixels either way.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from groundgazer.floor import FloorMap, Marker
from groundgazer.localize.regions import FloorWindow
from groundgazer.markers import DEFAULT_KIND, KINDS, marker_gray
from groundgazer.rig import Rig

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class MarkerDetection:
    """One decoded marker.

    ``corners_px`` (4,2): raw pixels of the marker's top-left, top-right,
    bottom-right, bottom-left corners in the marker's own orientation (its top
    edge is the one facing ``marker.up_deg`` on the floor).  ``square`` is the
    floor square the payload names (None if the floor map does not know it).
    ``corners_normalized`` (4,2): the same corners in undistorted normalized camera
    coordinates, when they were found in a top-down window (exact there: no undistortion
    needed); None otherwise.
    """

    payload: str
    kind: str
    corners_px: np.ndarray
    square: tuple[int, int] | None
    marker: Marker | None = None
    corners_normalized: np.ndarray | None = None

    def __post_init__(self) -> None:
        corners = np.asarray(self.corners_px, dtype=np.float64)
        if corners.shape != (4, 2):
            raise ValueError(f"MarkerDetection.corners_px: expected (4,2), got {corners.shape}")
        object.__setattr__(self, "corners_px", corners)
        if self.corners_normalized is not None:
            normalized = np.asarray(self.corners_normalized, dtype=np.float64).reshape(4, 2)
            object.__setattr__(self, "corners_normalized", normalized)

    @property
    def centre_px(self) -> np.ndarray:
        return self.corners_px.mean(axis=0)


def detect_markers(
    image: np.ndarray, *, floor: FloorMap, rig: Rig | None = None, window: FloorWindow | None = None
) -> list[MarkerDetection]:
    """Decode the floor's markers in ``image`` (BGR or gray).

    Every kind the floor holds is searched (the default kind on a floor
    without markers), in the registry's order.  With ``window`` (and ``rig``),
    the raw ``image`` is first sampled into that top-down window and corners
    are mapped back to raw pixels; without, the image is searched as given and
    corners are in its own pixels.
    """
    if window is not None and rig is None:
        raise ValueError("detect_markers: a window needs the rig that built it")
    gray = marker_gray(image)
    view = window.sample(gray) if window is not None else gray
    present = {m.kind for m in floor.markers} or {DEFAULT_KIND}
    found = [
        (name, payload, np.asarray(corners_view, dtype=np.float64).reshape(4, 2))
        for name, kind in KINDS.items()
        if name in present
        for payload, corners_view in kind.detect(view, [m for m in floor.markers if m.kind == name])
    ]
    if not found:
        return []
    views = np.concatenate([corners for _, _, corners in found])
    normalized: np.ndarray | None = None
    if window is not None and rig is not None:  # every marker's corners mapped at once
        normalized = rig.require_topdown().normalized_from_robot(window.robot_from_window(views))
        pixels = rig.camera.distort_normalized(normalized)
    else:
        pixels = views
    by_payload = floor.marker_by_payload()
    detections = []
    for k, (name, payload, _) in enumerate(found):
        corners_px = pixels[4 * k : 4 * k + 4]
        if not np.isfinite(corners_px).all():
            continue
        marker = by_payload.get(payload)
        if marker is not None and marker.kind != name:
            marker = None
        detections.append(
            MarkerDetection(
                payload,
                name,
                corners_px,
                marker.square if marker else None,
                marker,
                None if normalized is None else normalized[4 * k : 4 * k + 4],
            )
        )
    return detections
