"""The viser 3D view: floor, markers, robot footprint and trajectory, built without a browser."""

from __future__ import annotations

import numpy as np
import pytest
import viser

from groundgazer.camera import CameraModel
from groundgazer.floor import FloorMap, Marker, default_floor
from groundgazer.poses import Pose, PoseStatus
from groundgazer.rig import Mount, Rig
from server.testing import fake_app, free_port, wait_until
from server.viser import (
    FLOOR_RGB,
    STATUS_RGB,
    LabelMark,
    RunFollower,
    RunSummary,
    TrajectoryScene,
    camera_footprint_robot_m,
    floor_meshes,
    marker_geometry,
)

pytestmark = pytest.mark.usefixtures("database")  # SQLite and PostgreSQL: tests/server/conftest.py


@pytest.fixture
def viser_server():
    server = viser.ViserServer(host="127.0.0.1", port=free_port(), verbose=False)
    yield server
    server.stop()


def small_floor() -> FloorMap:
    return FloorMap(
        square_size_m=0.2,
        columns=4,
        rows=3,
        even_color="blue",
        markers=(Marker("GG:1,0", "qr", (1, 0)), Marker("GG:3,2", "qr", (3, 2), up_deg=0.0)),
    )


def downward_rig() -> Rig:
    """A pinhole camera 0.25 m above the floor, looking straight down, 5 cm behind the crosshair."""
    camera = CameraModel(
        "pinhole",
        640,
        480,
        np.array([[400.0, 0, 319.5], [0, 400.0, 239.5], [0, 0, 1]]),
        np.zeros(0),
    )
    return Rig(camera=camera, mount=Mount(position_robot_m=(-0.05, 0.0, 0.25)))


def drive(n: int, *, lost: tuple[int, ...] = (), t0: float = 0.0) -> list[Pose]:
    poses = []
    for k in range(n):
        if k in lost:
            poses.append(Pose(k, t0 + k * 0.1, None, None, None, PoseStatus.LOST))
        else:
            status = PoseStatus.MEASURED if k % 5 == 0 else PoseStatus.TRACKED
            poses.append(Pose(k, t0 + k * 0.1, 0.1 + 0.01 * k, 0.3, 0.0, status))
    return poses


def test_floor_mesh_is_the_chessboard_at_true_size():
    meshes = floor_meshes(small_floor())
    (blue_v, blue_f), (white_v, white_f) = meshes["blue"], meshes["white"]
    assert len(blue_f) == len(white_f) == 12  # 6 squares of each colour, two triangles each
    all_v = np.vstack([blue_v, white_v])
    assert np.allclose(all_v.min(axis=0), [0, 0, 0]) and np.allclose(
        all_v.max(axis=0), [0.8, 0.6, 0]
    )
    # square (0, 0) is even, so blue: its corner (0, 0) is a blue vertex and the (1, 0) square is white
    assert np.any(np.all(np.isclose(blue_v[:, :2], [0.0, 0.0]), axis=1))
    white_centres = white_v[:, :2].reshape(-1, 4, 2).mean(axis=1)
    assert np.any(np.all(np.isclose(white_centres, [0.3, 0.1]), axis=1))


def test_markers_are_centred_in_their_squares_and_turned_by_up_deg():
    vertices, faces, top_edges = marker_geometry(small_floor())
    quads = vertices[:, :2].reshape(-1, 4, 2)
    assert np.allclose(quads.mean(axis=1), [[0.3, 0.1], [0.7, 0.5]])
    assert np.isclose(np.ptp(quads[0][:, 0]), 0.12)  # default size: 0.6 of a square
    # up_deg 90: the top edge is the +y side; up_deg 0: the top edge is the +x side
    assert np.allclose(top_edges[0][:, 1], 0.1 + 0.06)
    assert np.allclose(top_edges[1][:, 0], 0.7 + 0.06)


def test_camera_footprint_of_a_downward_camera_is_its_floor_rectangle():
    footprint = camera_footprint_robot_m(downward_rig())
    assert footprint is not None
    # 640x480 px at f = 400 px from 0.25 m: 0.4 m wide (robot y), 0.3 m deep (robot x), centred under the camera
    assert np.allclose(footprint[:, 0].min(), -0.05 - 0.15, atol=2e-3)
    assert np.allclose(footprint[:, 0].max(), -0.05 + 0.15, atol=2e-3)
    assert np.allclose(footprint[:, 1].min(), -0.2, atol=2e-3) and np.allclose(
        footprint[:, 1].max(), 0.2, atol=2e-3
    )


def test_footprint_is_clipped_where_a_tilted_camera_sees_the_horizon():
    rig = downward_rig()
    tilted = Rig(camera=rig.camera, mount=Mount(position_robot_m=(0.0, 0.0, 0.25), tilt_deg=70.0))
    footprint = camera_footprint_robot_m(tilted, max_range_m=1.0)
    assert footprint is not None
    assert np.all(np.hypot(footprint[:, 0], footprint[:, 1]) <= 1.0 + 1e-9)
    assert footprint[:, 0].max() > 0.5  # it still reaches far ahead, not flipped behind the robot


def test_scene_shows_floor_markers_and_robot(viser_server):
    scene = TrajectoryScene(viser_server)
    floor = default_floor(columns=6, rows=4)
    scene.show_floor(floor)
    scene.show_rig(downward_rig())
    blue, white = scene.nodes["/floor/blue"], scene.nodes["/floor/white"]
    assert len(blue.faces) + len(white.faces) == 2 * 6 * 4
    assert tuple(blue.color) == FLOOR_RGB["blue"] and tuple(white.color) == FLOOR_RGB["white"]
    payloads = sorted(h.text for n, h in scene.nodes.items() if n.startswith("/floor/payloads/"))
    assert payloads == sorted(m.payload for m in floor.markers)
    assert "/robot/footprint" in scene.nodes
    scene.show_robot(Pose(0, 0.0, 0.5, 0.25, 90.0, PoseStatus.MEASURED))
    robot = scene.nodes["/robot"]
    assert robot.visible and np.allclose(robot.position, [0.5, 0.25, 0.0])
    assert np.allclose(robot.wxyz, [np.cos(np.pi / 4), 0, 0, np.sin(np.pi / 4)])


def test_trajectory_segments_are_coloured_by_status_and_break_at_lost_frames(viser_server):
    scene = TrajectoryScene(viser_server)
    scene.append_poses(drive(10, lost=(3,)))
    scene.render_trajectory()
    # 9 joins between 10 rows, minus the two that touch the lost frame
    assert scene.segment_count == 7
    chunk = scene._chunks[0].handle
    end_colours = {tuple(c) for c in chunk.colors[:, 1]}
    assert end_colours == {STATUS_RGB["measured"], STATUS_RGB["tracked"]}
    assert np.all(chunk.points[:, :, 2] > 0)  # above the floor


def test_appending_resends_only_the_last_chunk(viser_server):
    scene = TrajectoryScene(viser_server, chunk_segments=8)
    poses = drive(40)
    scene.append_poses(poses[:30])
    assert scene.render_trajectory() == 4  # 29 segments in chunks of 8
    scene.append_poses(poses[30:33])
    assert scene.render_trajectory() == 1  # the fourth chunk grew from 5 to 8 segments
    scene.append_poses(poses[33:])
    assert scene.render_trajectory() == 1  # a fifth chunk starts
    assert scene.segment_count == 39
    # replay: show the first 10 rows only; later chunks are hidden, not deleted
    scene.render_trajectory(10)
    assert scene.segment_count == 9


def test_error_colouring_uses_labelled_frames(viser_server):
    scene = TrajectoryScene(viser_server)
    scene.append_poses(drive(10))
    scene.set_errors(np.array([2, 6]), np.array([0.0, 5.0]))
    scene.set_colour_mode("error")
    scene.render_trajectory()
    colours = scene._chunks[0].handle.colors[:, 1]
    assert tuple(colours[1]) == STATUS_RGB["measured"]  # the segment ending at frame 2: 0 mm
    assert tuple(colours[5]) == STATUS_RGB["lost"]  # ending at frame 6: 5 mm, red
    assert tuple(colours[8]) == (148, 163, 184)  # beyond the last label: unknown, grey
    scene.show_labels([LabelMark(2, 0.121, 0.301), LabelMark(6, 0.16, 0.305)])
    assert len(scene.nodes["/labels/points"].points) == 2
    assert len(scene.nodes["/labels/offsets"].points) == 2


class FakeRunData:
    """Two runs: #1 finished (20 poses), #2 running (grows when ``grow`` is called)."""

    def __init__(self) -> None:
        self.finished = drive(20)
        self.live = drive(5, t0=100.0)
        self.status2 = "running"

    def grow(self, n: int) -> None:
        start = len(self.live)
        self.live += [
            Pose(k, 100.0 + k * 0.1, 0.2, 0.1 + 0.01 * k, 90.0, PoseStatus.TRACKED)
            for k in range(start, start + n)
        ]

    def list_runs(self) -> list[RunSummary]:
        return [
            RunSummary(2, "live drive", self.status2, "sim"),
            RunSummary(1, "first", "finished", "sim"),
        ]

    def poses(self, run_id: int, *, after_frame: int, limit: int) -> list[Pose]:
        poses = self.finished if run_id == 1 else self.live
        return [p for p in poses if p.frame > after_frame][:limit]

    def floor(self, run_id: int) -> FloorMap | None:
        return small_floor()

    def rig(self, run_id: int):
        return downward_rig()

    def labels(self, run_id: int) -> list[LabelMark]:
        return []

    def revision(self, run_id: int) -> int:
        return 0


def test_follower_follows_the_newest_running_run_then_replays_a_finished_one(viser_server):
    data = FakeRunData()
    follower = RunFollower(viser_server, data, runs_refresh_s=0.0)
    follower.tick()
    assert follower.state.run.id == 2 and len(follower.scene.track) == 5
    assert follower.time_slider.disabled  # live: the slider follows the run
    data.grow(7)
    follower.tick()
    assert len(follower.scene.track) == 12 and follower.scene.segment_count == 11
    assert np.allclose(follower.scene.nodes["/robot"].position, [0.2, 0.21, 0.0])
    assert "#1 first · finished" in follower.run_dropdown.options

    follower.choose(1)
    follower.tick()
    assert follower.state.run.id == 1 and len(follower.scene.track) == 20
    assert not follower.time_slider.disabled and follower.time_slider.max == pytest.approx(1.9)
    assert follower.scene.segment_count == 19
    follower.time_slider.value = 0.5  # seconds from the first pose: rows 0..5
    follower.tick()
    assert follower.scene.segment_count == 5
    assert np.allclose(follower.scene.nodes["/robot"].position[:2], [0.15, 0.3])

    follower.choose(None)  # back to the newest running run
    follower.tick()
    assert follower.state.run.id == 2 and follower.time_slider.disabled
    data.status2 = "finished"  # when it ends, the view stays on it and the slider replays it
    follower.tick()
    assert follower.state.run.id == 2 and not follower.time_slider.disabled
    assert follower.time_slider.max == pytest.approx(1.1)


def test_the_apps_viser_view_follows_a_live_run_and_its_re_anchored_history(tmp_path, rig_floor):
    from fastapi.testclient import TestClient

    rig, floor = rig_floor
    app = fake_app(tmp_path / "data", anchor_at=5, viser_enabled=True, viser_port=free_port())
    settings = app.state.settings
    with TestClient(app) as client:
        handle = app.state.viser
        assert handle is not None and handle.port == settings.viser_port
        assert handle.follower is None  # no browser yet: nothing to draw for
        # a follower on the server's own scene (what every client sees), ticked by the app's thread
        follower = handle.followers.add(handle.server)
        follower.reload_delay_s = 0.3
        run_id = client.post(
            "/api/runs", json={"source": "fakelive:40:40", "rig": rig, "floor": floor}
        ).json()["id"]
        scene = follower.scene
        wait_until(
            lambda: follower.state.run is not None and follower.state.run.id == run_id,
            what="the run",
        )
        assert scene.floor is not None and scene.floor.columns == 24  # the run's floor map
        wait_until(
            lambda: client.get(f"/api/runs/{run_id}").json()["status"] == "finished",
            what="the run to end",
        )
        stored = client.get(f"/api/runs/{run_id}/poses?limit=100").json()["data"]
        # the view ends up with the stored (re-anchored) history, every frame once
        wait_until(
            lambda: (
                len(scene.track) == len(stored)
                and scene.track.x_m[0] == pytest.approx(stored[0]["x_m"])
            ),
            what="the re-anchored history in the scene",
        )
        assert list(scene.track.frame) == [p["frame"] for p in stored]
        assert np.allclose(scene.track.x_m, [p["x_m"] for p in stored])
        assert scene.segment_count == len(stored) - 1
