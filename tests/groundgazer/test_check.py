"""The check view: the composed figure shows the found corners, square, crosshair and markers in every view,
and its text says why a frame fails."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from groundgazer.camera import CameraModel
from groundgazer.check import CROSSHAIR_COLOR, SQUARE_COLOR, CheckRenderer, describe, render_check
from groundgazer.cli import main
from groundgazer.floor import default_floor, save_floor
from groundgazer.localize.corners import LatticeHomography
from groundgazer.localize.identity import GridAlignment
from groundgazer.localize.lattice import LatticeEstimate
from groundgazer.localize.markers import MarkerDetection
from groundgazer.localize.measure import FrameMeasurement
from groundgazer.localize.overlay import overlay_geometry
from groundgazer.localize.result import FrameResult
from groundgazer.poses import Pose, PoseReason, PoseStatus
from groundgazer.rig import Crosshair, Mount, Rig, save_rig, topdown_from_mount
from groundgazer.sim import Simulator, preset

CAMERA = CameraModel(
    "fisheye",
    640,
    400,
    np.array([[200.0, 0.0, 319.5], [0.0, 200.0, 199.5], [0.0, 0.0, 1.0]]),
    np.array([0.03, -0.01, 0.002, -0.0005]),
)
MOUNT = Mount(position_robot_m=(-0.17, 0.0, 0.22), tilt_deg=30.0)
FLOOR = default_floor()
ROBOT_IN_WORLD = np.array([1.0 + 0.3 / 6, 1.0 + 0.55 / 6])  # heading 90 deg: robot x = world +y


def _rig(*, with_topdown: bool = True) -> Rig:
    normalized = MOUNT.H_normalized_robot() @ np.array([0.0, 0.0, 1.0])
    origin_px = CAMERA.distort_normalized((normalized[:2] / normalized[2]).reshape(1, 2))[0]
    return Rig(
        camera=CAMERA,
        topdown=topdown_from_mount(MOUNT, px_per_m=1800.0, size_px=(600, 600))
        if with_topdown
        else None,
        crosshair=Crosshair(
            mode="laser",
            expected_px=(float(origin_px[0]), float(origin_px[1])),
            search_radius_px=60.0,
        ),
        mount=MOUNT,
    )


def _world_from_robot(points_robot: np.ndarray) -> np.ndarray:
    # heading 90 deg: robot x -> world +y, robot y -> world -x
    return ROBOT_IN_WORLD + np.column_stack([-points_robot[:, 1], points_robot[:, 0]])


def _robot_from_world(points_world: np.ndarray) -> np.ndarray:
    d = np.asarray(points_world, dtype=np.float64).reshape(-1, 2) - ROBOT_IN_WORLD
    return np.column_stack([d[:, 1], -d[:, 0]])


def _frame(rig: Rig) -> np.ndarray:
    """The blue/white floor seen by the rig at heading 90 deg (no markers, no laser; enough to check drawing)."""
    w, h = CAMERA.size
    u, v = np.meshgrid(np.arange(w), np.arange(h))
    rays = CAMERA.pixel_rays(np.column_stack([u.ravel(), v.ravel()])) @ MOUNT.R_robot_camera().T
    lam = -MOUNT.position_robot_m[2] / rays[:, 2]
    hits = np.asarray(MOUNT.position_robot_m)[:2] + lam[:, None] * rays[:, :2]
    world = _world_from_robot(hits)
    parity = (
        np.floor(world[:, 0] / FLOOR.square_size_m) + np.floor(world[:, 1] / FLOOR.square_size_m)
    ) % 2
    image = np.where(parity[:, None] == 0, np.array([170, 95, 40]), np.array([225, 225, 225]))
    image[lam <= 0] = (40, 40, 40)
    return image.reshape(h, w, 3).astype(np.uint8)


def _result(rig: Rig, *, found: bool = True) -> FrameResult:
    s = FLOOR.square_size_m
    i, j = FLOOR.square_of(ROBOT_IN_WORLD)
    if not found:
        return FrameResult(
            pose=Pose(
                frame=3,
                t=0.36,
                x_m=None,
                y_m=None,
                theta_deg=None,
                status=PoseStatus.LOST,
                anchored=False,
            )
        )
    grid = (
        np.array(
            [[a, b] for a in range(i - 1, i + 3) for b in range(j - 1, j + 3)], dtype=np.float64
        )
        * s
    )
    corners_px = rig.pixels_from_robot(_robot_from_world(grid))
    marker_centre = FLOOR.markers[0].center_m(s)
    marker = MarkerDetection(
        payload="GG:99,99",
        kind="qr",
        corners_px=rig.pixels_from_robot(
            _robot_from_world(marker_centre + np.array([[-1, 1], [1, 1], [1, -1], [-1, -1]]) * 0.05)
        ),
        square=None,
    )
    return FrameResult(
        pose=Pose(
            frame=3,
            t=0.36,
            x_m=float(ROBOT_IN_WORLD[0]),
            y_m=float(ROBOT_IN_WORLD[1]),
            theta_deg=90.0,
            status=PoseStatus.MEASURED,
            square=(i, j),
        ),
        crosshair_px=np.asarray(rig.crosshair.expected_px),
        corners_px=corners_px,
        corners_world_m=grid,
        markers=(marker,),
        measurement=_measurement(rig, (i, j)),
        alignment=GridAlignment(0, (i, j)),
        timings_ms={"lattice": 1.2, "total": 9.5},
    )


def _measurement(rig: Rig, square: tuple[int, int]) -> FrameMeasurement:
    """A measurement whose lattice square (0, 0) is world square ``square`` (alignment: no turn)."""
    s = FLOOR.square_size_m
    # lattice -> world (metres) -> robot (heading 90 deg) -> normalized camera coordinates
    T_world_lattice = np.array([[s, 0, square[0] * s], [0, s, square[1] * s], [0, 0, 1]])
    x0, y0 = ROBOT_IN_WORLD
    T_robot_world = np.array([[0, 1, -y0], [-1, 0, x0], [0, 0, 1]])
    H = MOUNT.H_normalized_robot() @ T_robot_world @ T_world_lattice
    lattice = LatticeEstimate(0.0, np.zeros(2), s, 1.0, (1.0, 1.0))
    centre = (ROBOT_IN_WORLD / s) - square
    return FrameMeasurement(
        lattice=lattice,
        homography=LatticeHomography(H / H[2, 2], np.ones(4, bool), 0.1),
        centre_lattice=centre,
        heading_lattice_deg=90.0,
    )


def _panel_pixels(
    figure: np.ndarray, panel: int, renderer: CheckRenderer, view_points: np.ndarray, view_size
) -> np.ndarray:
    """View pixels -> figure pixels for panel 0..3 (2 x 2), as ``CheckRenderer._fit`` places them."""
    width, height = renderer.panel_size
    scale = min(width / view_size[0], height / view_size[1])
    x0 = (width - round(view_size[0] * scale)) // 2 + (panel % 2) * width
    y0 = (height - round(view_size[1] * scale)) // 2 + (panel // 2) * height
    return np.asarray(view_points) * scale + (x0, y0)


def test_figure_has_four_panels_and_marks_the_crosshair_in_the_topdown_view():
    rig = _rig()
    renderer = CheckRenderer(rig)
    figure = renderer.render(_frame(rig), _result(rig))
    assert figure.shape == (1200, 1920, 3) and figure.dtype == np.uint8
    # the expected crosshair (robot origin) is at the centre of the top-down view; the cross is drawn there
    centre_view = renderer.topdown.from_raw(np.asarray(rig.crosshair.expected_px).reshape(1, 2))
    assert np.allclose(centre_view, [[299.5, 299.5]], atol=0.05)
    u, v = np.round(_panel_pixels(figure, 2, renderer, centre_view, rig.topdown.size_px)[0]).astype(
        int
    )
    patch = figure[v - 6 : v + 7, u - 6 : u + 7].reshape(-1, 3).astype(int)
    assert np.any(np.all(np.abs(patch - CROSSHAIR_COLOR) < 60, axis=1))


def test_topdown_panel_shows_the_square_as_a_square():
    """With a correct rig the crosshair's square is an axis-aligned square of side s * px_per_m in the top-down view."""
    rig = _rig()
    renderer = CheckRenderer(rig)
    result = _result(rig)
    square_px = overlay_geometry(result, rig).square_corners_px
    assert square_px is not None
    assert np.allclose(
        square_px,
        rig.pixels_from_robot(_robot_from_world(FLOOR.square_corners_m(*result.pose.square))),
        atol=1e-6,
    )
    square_view = renderer.topdown.from_raw(square_px)
    sides = np.linalg.norm(np.roll(square_view, -1, axis=0) - square_view, axis=1)
    assert np.allclose(sides, FLOOR.square_size_m * rig.topdown.px_per_m, rtol=1e-6)
    figure = renderer.render(_frame(rig), result)
    corners_fig = np.round(
        _panel_pixels(figure, 2, renderer, square_view, rig.topdown.size_px)
    ).astype(int)
    for u, v in corners_fig:
        patch = figure[v - 3 : v + 4, u - 3 : u + 4].reshape(-1, 3).astype(int)
        assert np.any(np.all(np.abs(patch - SQUARE_COLOR) < 80, axis=1)), (u, v)


def test_text_says_why_a_frame_fails():
    rig = _rig()
    lines, problems = describe(_result(rig, found=False), rig)
    assert "status: lost" in lines[0]
    text = " ".join(problems)
    assert "no chessboard corners" in text
    assert "no laser crosshair" in text
    assert "not anchored" in text
    lines, problems = describe(_result(rig), rig)
    assert any("x  " in line and "mm" in line for line in lines)
    assert any("GG:99,99" in line for line in lines)
    assert any("not in the floor map" in p for p in problems)


def test_text_names_the_reason_a_pose_gives():
    rig = _rig()
    relative = Pose(3, 0.36, 0.1, 0.2, 5.0, PoseStatus.TRACKED, False, None, 0.05, 0.04, 0.01,
                    PoseReason.AMBIGUOUS)  # fmt: skip
    lines, problems = describe(FrameResult(pose=relative), rig)
    assert "reason: ambiguous" in lines[0]
    assert any("one sigma: x 0.050 mm" in line for line in lines)
    assert any("several squares" in p for p in problems)
    assert not any("no marker seen yet" in p for p in problems)  # the reason says it better
    blind = Pose(4, 0.48, None, None, None, PoseStatus.LOST, True, reason=PoseReason.NO_LASER)
    _, problems = describe(FrameResult(pose=blind), rig)
    assert sum("laser" in p for p in problems) == 1


def test_rig_without_topdown_and_no_result_still_renders():
    rig = _rig()
    bare = Rig(camera=rig.camera, crosshair=rig.crosshair)
    figure = render_check(_frame(rig), None, bare)
    assert figure.shape == (1200, 1920, 3)
    assert render_check(_frame(rig), None, bare).shape == figure.shape  # cached renderer reused


def test_wrong_image_size_is_an_error():
    rig = _rig()
    with pytest.raises(ValueError, match="rig's camera is 640x400"):
        render_check(np.zeros((100, 100, 3), np.uint8), None, rig)


def test_cli_bad_input_is_one_line_error(tmp_path, capsys):
    rig_path, floor_path = tmp_path / "rig.yaml", tmp_path / "floor.yaml"
    save_rig(_rig(), rig_path)
    save_floor(FLOOR, floor_path)
    (tmp_path / "small.png").write_bytes(
        cv2.imencode(".png", np.zeros((50, 50, 3), np.uint8))[1].tobytes()
    )
    (tmp_path / "junk.png").write_bytes(b"not an image")
    for image, message in (
        ("missing.png", "file not found"),
        ("junk.png", "not a decodable image"),
        ("small.png", "50x50"),
    ):
        code = main(
            [
                "check",
                str(tmp_path / image),
                "--rig",
                str(rig_path),
                "--floor",
                str(floor_path),
                "-o",
                str(tmp_path / "out.png"),
            ]
        )
        err = capsys.readouterr().err.strip()
        assert code == 2 and message in err and len(err.splitlines()) == 1


def test_cli_on_a_simulated_frame(tmp_path, capsys):
    sim = Simulator(preset("paper"), seed=1, frames=2)
    rig_path, floor_path, image_path = (
        tmp_path / "rig.yaml",
        tmp_path / "floor.yaml",
        tmp_path / "frame.png",
    )
    save_rig(sim.rig, rig_path)
    save_floor(sim.floor, floor_path)
    cv2.imwrite(str(image_path), sim.render(0))
    out = tmp_path / "check.png"
    assert (
        main(
            [
                "check",
                str(image_path),
                "--rig",
                str(rig_path),
                "--floor",
                str(floor_path),
                "-o",
                str(out),
            ]
        )
        == 0
    )
    figure = cv2.imread(str(out))
    assert figure.shape == (1200, 1920, 3)
    printed = capsys.readouterr().out
    assert "status:" in printed and f"wrote {out}" in printed
