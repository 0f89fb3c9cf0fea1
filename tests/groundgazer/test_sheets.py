"""Printable marker sheets: every printed marker decodes to its payload where the layout says, at exact scale."""

from __future__ import annotations

import re

import cv2
import numpy as np
import pytest
import zxingcpp
from PIL import Image

from groundgazer.cvcompat import ids1, quads
from groundgazer.errors import FloorMapError
from groundgazer.floor import FloorMap
from groundgazer.floormaker import make_floor
from groundgazer.markers import marker_modules
from groundgazer.markers.aruco import aruco_dictionary
from groundgazer.sheets import MM_PER_INCH, direction_text, layout_sheets, write_sheets


def _px(mm: float, dpi: int) -> float:
    return mm * dpi / MM_PER_INCH


@pytest.fixture(scope="module")
def qr_sheets(tmp_path_factory):
    floor = make_floor(columns=8, rows=4, square_m=0.1, marker_size_m=0.06)  # 8 QR markers
    return floor, write_sheets(floor, tmp_path_factory.mktemp("qr-sheets"), dpi=300)


@pytest.fixture(scope="module")
def aruco_sheets(tmp_path_factory):
    floor = make_floor(columns=6, rows=4, square_m=0.1, marker_size_m=0.05, kind="aruco")
    return floor, write_sheets(floor, tmp_path_factory.mktemp("aruco-sheets"), dpi=150)


def _pages(sheets) -> dict[int, np.ndarray]:
    return {
        page: cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
        for page, path in enumerate(sheets.png_paths, start=1)
    }


def test_every_qr_marker_decodes_at_its_place(qr_sheets):
    floor, sheets = qr_sheets
    pages = _pages(sheets)
    assert len(sheets.placements) == len(floor.markers) == 8
    for page, image in pages.items():
        expected = {p.marker.payload: p for p in sheets.placements if p.page == page}
        found = zxingcpp.read_barcodes(image, formats=zxingcpp.BarcodeFormat.QRCode)
        assert {r.text for r in found} == set(expected), f"page {page}"
        for result in found:
            placement = expected[result.text]
            x, y, size = placement.box_px(sheets.dpi)
            position = result.position
            corners = np.array(
                [
                    [p.x, p.y]
                    for p in (
                        position.top_left,
                        position.top_right,
                        position.bottom_right,
                        position.bottom_left,
                    )
                ],
                dtype=float,
            )
            assert np.allclose(
                corners.mean(axis=0), (x + size / 2, y + size / 2), atol=_px(1.0, sheets.dpi)
            )
            # the code's top-left corner is printed top-left: the marker is upright on the sheet
            assert corners[0, 0] < x + size / 2 and corners[0, 1] < y + size / 2
            # printed at its true size: the symbol spans n - 4 of the n modules (2-module quiet zone each side)
            n = marker_modules(placement.marker).shape[0]
            symbol_px = np.linalg.norm(corners[1] - corners[0])
            assert symbol_px == pytest.approx(size * (n - 4) / n, abs=2)


def test_every_aruco_marker_decodes_at_its_place(aruco_sheets):
    floor, sheets = aruco_sheets
    detector = cv2.aruco.ArucoDetector(
        aruco_dictionary("DICT_4X4_250"), cv2.aruco.DetectorParameters()
    )
    for page, image in _pages(sheets).items():
        expected = {int(p.marker.payload): p for p in sheets.placements if p.page == page}
        corners, ids, _rejected = detector.detectMarkers(image)
        corners, ids = quads(corners), ids1(ids)
        assert set(ids.tolist()) == set(expected), f"page {page}"
        for marker_id, quad in zip(ids, corners, strict=True):
            x, y, size = expected[int(marker_id)].box_px(sheets.dpi)
            # ArUco grid: 4 bits + 1-module black border + 1-module white quiet zone each side = 8 modules
            inset = size / 8
            box = np.array(
                [
                    [x + inset, y + inset],
                    [x + size - inset, y + inset],
                    [x + size - inset, y + size - inset],
                    [x + inset, y + size - inset],
                ]
            )
            assert np.abs(quad - box).max() < 2.5, f"marker {marker_id}: corners {quad} vs {box}"


def test_scale_bar_is_100_mm_at_the_stated_dpi(qr_sheets, aruco_sheets):
    for _floor, sheets in (qr_sheets, aruco_sheets):
        x_mm, y_mm, length_mm = sheets.scale_bar_mm
        assert length_mm == 100.0
        for page, image in _pages(sheets).items():
            if page == 1:
                continue  # the floor plan
            row = image[int(round(_px(y_mm + 1.0, sheets.dpi)))] < 128
            runs = np.diff(np.flatnonzero(np.diff(np.concatenate([[0], row.astype(int), [0]]))))[
                ::2
            ]
            assert runs.max() == pytest.approx(_px(100.0, sheets.dpi), abs=2), f"page {page}"


def test_png_pages_are_a4_and_carry_their_dpi(qr_sheets):
    _floor, sheets = qr_sheets
    for path in sheets.png_paths:
        with Image.open(path) as image:
            assert image.size[0] == pytest.approx(_px(210, 300), abs=1)
            assert image.size[1] == pytest.approx(_px(297, 300), abs=1)
            assert image.info["dpi"] == pytest.approx((300, 300), abs=0.1)


def test_pdf_has_every_page_with_markers_unresampled(qr_sheets):
    floor, sheets = qr_sheets
    data = sheets.pdf_path.read_bytes()
    assert len(re.findall(rb"/Type /Page\b(?!s)", data)) == len(sheets.png_paths)
    # each marker is embedded as its module grid (25x25 for these version-1 codes), not a resampled bitmap
    assert len(re.findall(rb"/Subtype /Image /Width 25 /Height 25", data)) == len(floor.markers)


def test_layout_keeps_markers_on_the_page_without_overlap():
    floor = make_floor(
        columns=24, rows=18, square_m=1 / 6
    )  # the paper's floor: 108 markers of 100 mm
    placements = layout_sheets(floor)
    assert len(placements) == 108
    pages = {p.page for p in placements}
    assert min(pages) == 2 and len(pages) == max(pages) - 1
    for page in pages:
        boxes = [(p.x_mm, p.y_mm, p.size_mm) for p in placements if p.page == page]
        for x, y, size in boxes:
            assert x >= 12 and x + size <= 198 and y >= 12 and y + size <= 297 - 12 - 16
        for a in range(len(boxes)):
            for b in range(a + 1, len(boxes)):
                (xa, ya, sa), (xb, yb, sb) = boxes[a], boxes[b]
                assert xa + sa <= xb or xb + sb <= xa or ya + sa <= yb or yb + sb <= ya


def test_marker_too_large_for_the_page_is_one_line_error():
    floor = make_floor(columns=2, rows=2, square_m=0.4, marker_size_m=0.3)
    with pytest.raises(FloorMapError, match="does not fit on a 210x297 mm page") as excinfo:
        layout_sheets(floor)
    assert "\n" not in str(excinfo.value)


def test_floor_without_markers_has_nothing_to_print(tmp_path):
    with pytest.raises(FloorMapError, match="no markers"):
        write_sheets(FloorMap(square_size_m=0.1, columns=2, rows=2), tmp_path)


@pytest.mark.parametrize(
    ("up_deg", "text"),
    [(90, "+y"), (0, "+x"), (180, "-x"), (270, "-y"), (-90, "-y"), (45, "45 deg from +x")],
)
def test_direction_text(up_deg, text):
    assert direction_text(up_deg) == text
