"""Markers rendered on the simulated floor decode to their payloads in a top-down view."""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np
import pytest
import zxingcpp

from groundgazer.floor import default_floor
from groundgazer.sim import Simulator, preset

FRAME = 4
VIEW_PX_PER_M = 1800.0
VIEW_SIZE = 1200  # a 0.67 m square around the robot, forward up


def _top_down(sim: Simulator, image: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Warp a clean frame to a robot-centred top-down view; returns (view, H_view_robot)."""
    half = (VIEW_SIZE - 1) / 2
    H_view_robot = np.array(
        [[0.0, -VIEW_PX_PER_M, half], [-VIEW_PX_PER_M, 0.0, half], [0.0, 0.0, 1.0]]
    )
    uu, vv = np.meshgrid(
        np.arange(VIEW_SIZE, dtype=np.float64), np.arange(VIEW_SIZE, dtype=np.float64)
    )
    robot = np.stack(
        [(half - vv.ravel()) / VIEW_PX_PER_M, (half - uu.ravel()) / VIEW_PX_PER_M], axis=1
    )
    pixels = sim.rig.pixels_from_robot(robot).reshape(VIEW_SIZE, VIEW_SIZE, 2).astype(np.float32)
    view = cv2.remap(image, pixels[..., 0], pixels[..., 1], cv2.INTER_LINEAR, borderValue=(0, 0, 0))
    return view, H_view_robot


def _markers_inside_view(
    sim: Simulator, frame: int, H_view_robot: np.ndarray, margin_px: float = 40.0
):
    """Markers of the floor whose whole printed square lies in the view."""
    pose = sim.truth(frame)
    theta = np.radians(pose.theta_deg)
    R_robot_world = np.array([[np.cos(theta), np.sin(theta)], [-np.sin(theta), np.cos(theta)]])
    found = []
    for marker in sim.floor.markers:
        half = sim.floor.marker_size_m(marker) / 2
        centre = marker.center_m(sim.floor.square_size_m)
        corners = centre + np.array([[-half, -half], [half, -half], [half, half], [-half, half]])
        robot = (corners - [pose.x_m, pose.y_m]) @ R_robot_world.T
        view = np.hstack([robot, np.ones((4, 1))]) @ H_view_robot.T
        view = view[:, :2] / view[:, 2:]
        if np.all((view > margin_px) & (view < VIEW_SIZE - margin_px)):
            found.append(marker)
    return found


def test_qr_codes_on_the_floor_decode_in_the_top_down_view() -> None:
    sim = Simulator(preset("clean"), seed=2, frames=10)
    view, H_view_robot = _top_down(sim, sim.render(FRAME))
    expected = {m.payload for m in _markers_inside_view(sim, FRAME, H_view_robot)}
    assert expected, "the test pose should have at least one QR code in view"
    decoded = {b.text for b in zxingcpp.read_barcodes(cv2.cvtColor(view, cv2.COLOR_BGR2GRAY))}
    assert expected <= decoded


def test_aruco_markers_on_the_floor_detect_in_the_top_down_view() -> None:
    floor = default_floor(kind="aruco")
    sim = Simulator(dataclasses.replace(preset("clean"), floor=floor), seed=2, frames=10)
    view, H_view_robot = _top_down(sim, sim.render(FRAME))
    expected = {int(m.payload) for m in _markers_inside_view(sim, FRAME, H_view_robot)}
    assert expected
    dictionary = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_4X4_250)
    detector = cv2.aruco.ArucoDetector(dictionary, cv2.aruco.DetectorParameters())
    _, ids, _ = detector.detectMarkers(cv2.cvtColor(view, cv2.COLOR_BGR2GRAY))
    assert ids is not None
    assert expected <= set(np.asarray(ids).reshape(-1).tolist())


@pytest.mark.parametrize("up_deg", [0.0, 90.0, 180.0, -90.0, 33.0])
def test_marker_top_edge_faces_up_deg(up_deg: float) -> None:
    """Seen from above with x right and y up, a QR code with up_deg = 90 reads upright."""
    clean = dataclasses.replace(preset("clean"), laser=False)
    base = default_floor()
    square = (
        Simulator(clean, seed=2, frames=1).truth(0).square
    )  # the trajectory ignores the markers
    marker = dataclasses.replace(base.markers[0], square=square, up_deg=up_deg)
    sim = Simulator(
        dataclasses.replace(clean, floor=dataclasses.replace(base, markers=(marker,))),
        seed=2,
        frames=1,
    )
    truth = sim.render_truth(0)
    size, px_per_m = 500, 3000.0
    offsets = np.arange(size) - (size - 1) / 2
    uu, vv = np.meshgrid(offsets, offsets)
    centre = marker.center_m(sim.floor.square_size_m)
    world = np.stack([centre[0] + uu.ravel() / px_per_m, centre[1] - vv.ravel() / px_per_m], axis=1)
    pixels = truth.project_world(world).reshape(size, size, 2).astype(np.float32)
    view = cv2.remap(sim.render(0), pixels[..., 0], pixels[..., 1], cv2.INTER_LINEAR)
    results = zxingcpp.read_barcodes(cv2.cvtColor(view, cv2.COLOR_BGR2GRAY))
    assert [b.text for b in results] == [marker.payload]
    # zxing reports how far the code is turned clockwise in the image; upright is 0.
    turned = results[0].orientation
    assert abs((turned - (90.0 - up_deg) + 180.0) % 360.0 - 180.0) < 3.0, turned
