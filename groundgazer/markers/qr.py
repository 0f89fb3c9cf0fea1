"""QR codes (``kind: qr``): payload ``GG:i,j``, printed with segno, found with zxing-cpp.

Printed grid: ``segno``, error correction level M (not boosted), the smallest
version that holds the payload, plus a quiet zone of ``QUIET_MODULES``.
Any text is a valid QR payload in a floor map (a code printed elsewhere, at
another error level, may hold more than ours): only drawing one can fail.
"""

from __future__ import annotations

from collections.abc import Sequence
from functools import lru_cache

import numpy as np
import segno
import zxingcpp

from groundgazer.errors import FloorMapError
from groundgazer.markers.base import FoundMarker, Marker, MarkerKind, MarkerProblem, marker_gray

QUIET_MODULES = 2


class QrKind(MarkerKind):
    name = "qr"
    payload_help = "QR payloads are GG:i,j (the square)"

    def lay_out(
        self,
        squares: Sequence[tuple[int, int]],
        *,
        dictionary: str | None = None,
        size_m: float | None = None,
    ) -> tuple[Marker, ...]:
        return tuple(
            Marker(payload=f"GG:{i},{j}", kind=self.name, square=(i, j), size_m=size_m)
            for i, j in squares
        )

    def check(self, marker: Marker) -> MarkerProblem | None:
        return None

    def modules(self, marker: Marker) -> np.ndarray:
        grid = _qr_modules(marker.payload)
        if grid is None:
            raise FloorMapError(
                f"marker {marker.payload!r}: too long for a QR code at error level M"
            )
        return grid

    def detect(self, gray: np.ndarray, markers: Sequence[Marker]) -> list[FoundMarker]:
        return decode_qr(gray)


@lru_cache(maxsize=4096)
def _qr_modules(payload: str) -> np.ndarray | None:
    try:
        code = segno.make_qr(payload, error="m", boost_error=False)
    except segno.DataOverflowError:
        return None
    rows = [list(row) for row in code.matrix_iter(scale=1, border=QUIET_MODULES)]
    grid = np.array(rows, dtype=bool)
    grid.flags.writeable = False
    return grid


def decode_qr(image: np.ndarray) -> list[FoundMarker]:
    """Decode every QR code in ``image`` (BGR or gray uint8) with the localizer's zxing-cpp settings.

    Returns a ``FoundMarker`` (payload, corners_px) per valid code.  A BGR
    image is read in its red channel (``marker_gray``).  QR only, rotations
    tried, no downscale or invert passes (they cost time and a floor's codes
    are dark on light at a known scale).
    """
    results = zxingcpp.read_barcodes(
        marker_gray(np.asarray(image)),
        formats=zxingcpp.BarcodeFormats(zxingcpp.BarcodeFormat.QRCode),
        try_rotate=True,
        try_downscale=False,
        try_invert=False,
    )
    found = []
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
        found.append(FoundMarker(result.text, corners))
    return found
