"""Marker module grids and images: what the printed sheets and the simulator both draw."""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np
import pytest
import zxingcpp

from groundgazer.cli import main
from groundgazer.errors import FloorMapError
from groundgazer.floor import Marker, default_floor, floor_from_dict, floor_to_dict, load_floor
from groundgazer.localize import LocalizerConfig, detect_markers
from groundgazer.localize.measure import RigRegions
from groundgazer.markers import DEFAULT_KIND, KINDS, marker_image, marker_kind, marker_modules
from groundgazer.markers.aruco import ArucoKind
from groundgazer.sim import Simulator, preset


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


# --------------------------------------------------------------------------- the kind contract, for every kind
SQUARES = [(1, 0), (3, 0), (0, 1)]


@pytest.mark.parametrize("name", sorted(KINDS))
def test_every_kind_lays_out_valid_markers_with_distinct_payloads(name: str) -> None:
    kind = marker_kind(name)
    markers = kind.lay_out(SQUARES, size_m=0.1)
    assert [m.square for m in markers] == SQUARES
    assert all(m.kind == name and m.up_deg == 90.0 and m.size_m == 0.1 for m in markers)
    assert all(kind.check(m) is None for m in markers)
    assert len({m.payload for m in markers}) == len(SQUARES)


@pytest.mark.parametrize("name", sorted(KINDS))
@pytest.mark.parametrize("quarter_turns", [0, 1, 2, 3])
def test_every_kind_detects_its_printed_marker_with_corners_in_marker_order(
    name: str, quarter_turns: int
) -> None:
    kind = marker_kind(name)
    markers = kind.lay_out(SQUARES)
    marker = markers[1]
    grid = marker_modules(marker)
    assert grid.dtype == bool and grid.shape[0] == grid.shape[1]
    assert not (grid[0].any() or grid[-1].any() or grid[:, 0].any() or grid[:, -1].any())
    image = np.ascontiguousarray(
        np.rot90(_pad(marker_image(marker, px_per_module=12), 60), quarter_turns)
    )
    found = kind.detect(image, markers)
    assert [f.payload for f in found] == [marker.payload]
    corners = found[0].corners_px
    assert corners.shape == (4, 2)
    centre = (np.array(image.shape[::-1], dtype=np.float64) - 1) / 2
    # upright, the marker's top-left corner is up-left of the centre (image y down); np.rot90 turns
    # the image a quarter counter-clockwise per step, so that corner moves to bottom-left, ...
    expected = [(-1, -1), (-1, 1), (1, 1), (1, -1)][quarter_turns]
    assert tuple(np.sign(corners[0] - centre).astype(int)) == expected
    # the corners go clockwise on the image (top-left, top-right, bottom-right, bottom-left)
    edge1, edge2 = corners[1] - corners[0], corners[3] - corners[0]
    assert edge1[0] * edge2[1] - edge1[1] * edge2[0] > 0


def test_unknown_kind_is_a_one_line_error() -> None:
    with pytest.raises(FloorMapError, match="kind: expected one of qr, aruco, got 'apriltag'"):
        marker_modules(Marker(payload="1", kind="apriltag", square=(0, 0)))


def test_default_kind_is_registered() -> None:
    assert DEFAULT_KIND in KINDS


# --------------------------------------------------------------------------- a new kind is one class + one registry entry
class AprilTagKind(ArucoKind):
    """What a new kind's file holds: here AprilTag 36h11 through cv2.aruco, ids as payloads."""

    name = "apriltag"
    payload_help = "AprilTag payloads are the ids 0, 1, ..."
    default_dictionary = "DICT_APRILTAG_36h11"


@pytest.fixture
def apriltag(monkeypatch):
    monkeypatch.setitem(KINDS, AprilTagKind.name, AprilTagKind())  # the one registry line


def test_a_registered_kind_is_a_floor_make_choice_and_a_floor_map_kind(apriltag, tmp_path, capsys):
    floor_path = tmp_path / "floor.yaml"
    argv = ["floor", "make", "--kind", "apriltag", "--columns", "6", "--rows", "4"]
    assert main([*argv, "--square-mm", "100", "-o", str(floor_path)]) == 0
    assert "6 apriltag markers" in capsys.readouterr().out
    floor = load_floor(floor_path)
    assert {(m.kind, m.dictionary) for m in floor.markers} == {("apriltag", "DICT_APRILTAG_36h11")}
    assert marker_modules(floor.markers[0]).shape == (10, 10)  # 6x6 bits + border + quiet zone
    data = floor_to_dict(floor)
    data["markers"][0]["payload"] = "587"  # 36h11 holds ids 0..586
    with pytest.raises(FloorMapError, match=r"markers\[0\].payload: id out of range"):
        floor_from_dict(data)


def test_a_registered_kind_is_drawn_by_the_simulator_and_found_by_the_localizer(apriltag):
    floor = default_floor(kind="apriltag")
    sim = Simulator(dataclasses.replace(preset("clean"), floor=floor), seed=2, frames=10)
    regions = RigRegions.build(sim.rig, sim.floor, LocalizerConfig())
    detections = detect_markers(sim.render(4), floor=floor, rig=sim.rig, window=regions.markers)
    assert detections and all(d.kind == "apriltag" for d in detections)
    by_payload = floor.marker_by_payload()
    assert all(d.square == by_payload[d.payload].square for d in detections)
