from __future__ import annotations

import cv2
import numpy as np
import pytest
import yaml

from groundgazer.camera import CameraModel
from groundgazer.errors import RigError
from groundgazer.rig import Crosshair, Mount, Rig, load_rig, save_rig, topdown_from_mount
from groundgazer.views import VIEW_NAMES, ViewMap

K = np.array([[600.0, 0.0, 959.5], [0.0, 600.0, 599.5], [0.0, 0.0, 1.0]])


def fisheye() -> CameraModel:
    return CameraModel("fisheye", 1920, 1200, K, np.array([0.03, -0.01, 0.002, -0.0005]))


def points_in_front(n: int = 500, spread: float = 1.5) -> np.ndarray:
    rng = np.random.default_rng(1)
    points = rng.normal(size=(n, 3))
    points[:, :2] *= spread
    points[:, 2] = np.abs(points[:, 2]) + 0.5
    return points


def test_fisheye_projection_matches_opencv():
    camera = fisheye()
    points = points_in_front()
    ours = camera.project(points)
    theirs = cv2.fisheye.projectPoints(
        points.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), K, camera.D
    )[0].reshape(-1, 2)
    assert np.abs(ours - theirs).max() < 1e-6


def test_fisheye_rays_invert_projection_beyond_90_degrees():
    camera = fisheye()
    directions = np.array(
        [[np.sin(a), 0.0, np.cos(a)] for a in np.deg2rad([0, 30, 60, 89, 95, 100])]
    )
    rays = camera.pixel_rays(camera.project(directions))
    assert np.abs(rays - directions).max() < 1e-9


def test_pinhole_projection_and_rays_match_opencv():
    D = np.array([-0.28, 0.09, 0.001, 0.0005, -0.015])
    camera = CameraModel("pinhole", 1920, 1200, K, D)
    points = points_in_front(spread=0.3)
    points = points[
        np.hypot(points[:, 0] / points[:, 2], points[:, 1] / points[:, 2]) < 0.8
    ]  # where the lens model is monotonic
    ours = camera.project(points)
    theirs = cv2.projectPoints(points.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), K, D)[0].reshape(
        -1, 2
    )
    assert np.abs(ours - theirs).max() < 1e-5
    unit = points / np.linalg.norm(points, axis=1, keepdims=True)
    assert np.abs(camera.pixel_rays(ours) - unit).max() < 1e-9


def test_mount_homography_maps_floor_points_to_their_pixels():
    mount = Mount((-0.17, 0.0, 0.22), tilt_deg=30.0, roll_deg=1.0)
    rig = Rig(fisheye(), topdown_from_mount(mount), Crosshair(), mount)
    floor_robot = np.array([[0.0, 0.0], [0.1, 0.05], [-0.05, -0.1]])
    T = mount.T_robot_camera()
    in_camera = (np.hstack([floor_robot, np.zeros((3, 1))]) - T[:3, 3]) @ T[:3, :3]
    assert np.abs(rig.pixels_from_robot(floor_robot) - rig.camera.project(in_camera)).max() < 1e-9
    assert (
        np.abs(rig.robot_from_pixels(rig.pixels_from_robot(floor_robot)) - floor_robot).max()
        < 1e-12
    )
    # forward is up in the image, left is left
    origin, forward, left = rig.pixels_from_robot(np.array([[0, 0], [0.05, 0], [0, 0.05]]))
    assert forward[1] < origin[1] and left[0] < origin[0]


def test_rig_round_trip_keeps_unknown_sections(tmp_path):
    mount = Mount((-0.17, 0.0, 0.22), tilt_deg=30.0)
    rig = Rig(
        fisheye(),
        topdown_from_mount(mount),
        Crosshair("laser", (959.5, 530.0)),
        mount,
        extra={"notes": {"by": "me"}},
    )
    save_rig(rig, tmp_path / "rig.yaml")
    loaded = load_rig(tmp_path / "rig.yaml")
    assert loaded.extra == {"notes": {"by": "me"}}
    assert np.allclose(loaded.topdown.H_robot_normalized, rig.topdown.H_robot_normalized)
    assert loaded.crosshair.expected_px == (959.5, 530.0)


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (lambda d: d.pop("camera"), "camera: missing"),
        (
            lambda d: d["camera"].update(model="spherical"),
            "camera: model: expected one of fisheye, pinhole",
        ),
        (lambda d: d["camera"].update(K=[[1, 0], [0, 1]]), "camera: K: expected shape (3, 3)"),
        (lambda d: d["camera"].update(D=[0.1, 0.2]), "a fisheye camera needs 4 coefficients"),
        (lambda d: d["camera"].update(width=0), "camera: width: expected a positive integer"),
        (lambda d: d["crosshair"].update(mode="sonar"), "crosshair: mode"),
    ],
)
def test_bad_rig_is_one_line_naming_the_field(tmp_path, change, message):
    data = {"camera": fisheye().to_dict(), "crosshair": {"mode": "laser"}}
    change(data)
    path = tmp_path / "rig.yaml"
    path.write_text(yaml.safe_dump(data))
    with pytest.raises(RigError) as info:
        load_rig(path)
    assert (
        message in str(info.value) and str(path) in str(info.value) and "\n" not in str(info.value)
    )


def test_rig_without_topdown_says_what_to_run(tmp_path):
    rig = Rig(fisheye())
    with pytest.raises(RigError, match="calibrate topdown"):
        rig.require_topdown()


@pytest.mark.parametrize("name", VIEW_NAMES)
def test_views_map_points_both_ways_exactly(name):
    mount = Mount((-0.17, 0.0, 0.22), tilt_deg=30.0)
    rig = Rig(fisheye(), topdown_from_mount(mount), Crosshair(), mount)
    view = ViewMap(name, rig)
    raw = rig.pixels_from_robot(np.array([[0.0, 0.0], [0.08, -0.08], [-0.1, 0.1]]))
    assert np.abs(view.to_raw(view.from_raw(raw)) - raw).max() < 1e-8
    image = np.full((1200, 1920, 3), 200, np.uint8)
    assert view.render(image).shape[:2] == (view.size[1], view.size[0])
