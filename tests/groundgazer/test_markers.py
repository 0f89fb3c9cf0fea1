"""Marker module grids and images: what the printed sheets and the simulator both draw."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
import zxingcpp

from groundgazer.errors import FloorMapError
from groundgazer.floor import Marker
from groundgazer.markers import marker_image, marker_modules


def _pad(image: np.ndarray, px: int) -> np.ndarray:
    return cv2.copyMakeBorder(image, px, px, px, px, cv2.BORDER_CONSTANT, value=255)


@pytest.mark.parametrize("payload", ["GG:0,1", "GG:23,17", "GG:1,10"])
def test_qr_grid_has_quiet_zone_and_decodes(payload: str) -> None:
    marker = Marker(payload=payload, kind="qr", square=(1, 0))
    grid = marker_modules(marker)
    assert grid.dtype == bool and grid.shape == (
        25,
        25,
    )  # version 1 (21 modules) + 2 quiet modules each side
    assert (
        not grid[:2].any()
        and not grid[-2:].any()
        and not grid[:, :2].any()
        and not grid[:, -2:].any()
    )
    assert grid[2, 2:9].all()  # top-left finder pattern starts right inside the quiet zone
    image = marker_image(marker, px_per_module=6)
    assert image.shape == (150, 150) and image.dtype == np.uint8
    assert set(np.unique(image)) == {0, 255}
    decoded = zxingcpp.read_barcodes(_pad(image, 30))
    assert [b.text for b in decoded] == [payload]


def _finder(block: np.ndarray) -> bool:
    ring = np.ones((7, 7), bool)
    ring[1:-1, 1:-1] = False
    ring[2:-2, 2:-2] = True
    return bool(np.array_equal(block, ring))


def test_qr_top_edge_is_row_zero() -> None:
    # The three finder patterns sit top-left, top-right and bottom-left in an upright QR code.
    grid = marker_modules(Marker(payload="GG:3,4", kind="qr", square=(3, 4)))
    n = grid.shape[0]
    assert (
        _finder(grid[2:9, 2:9])
        and _finder(grid[2:9, n - 9 : n - 2])
        and _finder(grid[n - 9 : n - 2, 2:9])
    )
    assert not _finder(grid[n - 9 : n - 2, n - 9 : n - 2])


@pytest.mark.parametrize("marker_id", [0, 7, 249])
def test_aruco_grid_and_image_detect(marker_id: int) -> None:
    marker = Marker(payload=str(marker_id), kind="aruco", square=(0, 0), dictionary="DICT_4X4_250")
    grid = marker_modules(marker)
    assert grid.shape == (8, 8)  # 4x4 bits + black border + 1 white module each side
    assert (
        not grid[0].any() and not grid[-1].any() and not grid[:, 0].any() and not grid[:, -1].any()
    )
    assert (
        grid[1, 1:-1].all()
        and grid[-2, 1:-1].all()
        and grid[1:-1, 1].all()
        and grid[1:-1, -2].all()
    )
    image = _pad(marker_image(marker, px_per_module=20), 40)
    dictionary = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_4X4_250)
    _, ids, _ = cv2.aruco.ArucoDetector(dictionary, cv2.aruco.DetectorParameters()).detectMarkers(
        image
    )
    assert ids is not None and np.asarray(ids).reshape(-1).tolist() == [marker_id]


def test_aruco_default_dictionary_is_4x4_250() -> None:
    grid = marker_modules(Marker(payload="3", kind="aruco", square=(0, 0)))
    assert grid.shape == (8, 8)


@pytest.mark.parametrize(
    ("marker", "message"),
    [
        (
            Marker(payload="250", kind="aruco", square=(0, 0), dictionary="DICT_4X4_250"),
            "out of range",
        ),
        (Marker(payload="1", kind="aruco", square=(0, 0), dictionary="DICT_NOPE"), "unknown name"),
        (Marker(payload="x" * 3000, kind="qr", square=(0, 0)), "too long"),
    ],
)
def test_bad_markers_raise_one_line_floor_errors(marker: Marker, message: str) -> None:
    with pytest.raises(FloorMapError, match=message) as info:
        marker_modules(marker)
    assert "\n" not in str(info.value)


def test_marker_image_rejects_bad_scale() -> None:
    with pytest.raises(ValueError, match="px_per_module"):
        marker_image(Marker(payload="GG:0,1", kind="qr", square=(0, 1)), px_per_module=0)


def test_grids_are_copies() -> None:
    marker = Marker(payload="GG:5,5", kind="qr", square=(5, 5))
    grid = marker_modules(marker)
    grid[:] = True
    assert not marker_modules(marker)[0, 0]
