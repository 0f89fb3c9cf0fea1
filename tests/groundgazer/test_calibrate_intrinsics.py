"""Intrinsic calibration: real pinhole photos, simulated fisheye photos, the real fisheye target, bad input.

Real photos: ``../shared/data/real/calibration-pinhole-opencv`` (OpenCV's
left01..14.jpg via mvtb-data 1.6.1, MIT) and ``fisheye-target`` (mvtb-data, MIT).
"""

from __future__ import annotations

import cv2
import numpy as np
import pytest
import yaml

from groundgazer.calibrate.boards import (
    BoardView,
    board_object_points,
    detect_views,
    find_board,
    pick_video_frames,
)
from groundgazer.calibrate.intrinsics import (
    calibrate_intrinsics,
    calibrate_views,
    update_rig_camera,
)
from groundgazer.camera import CameraModel
from groundgazer.cli import main
from groundgazer.errors import CalibrationError
from groundgazer.rig import Mount, load_rig, save_rig, topdown_from_mount

BOARD = (9, 6)


# --------------------------------------------------------------------------- real pinhole photos
@pytest.fixture(scope="module")
def pinhole_paths(real_data):
    paths = sorted((real_data / "calibration-pinhole-opencv").glob("left*.jpg"))
    assert len(paths) == 14
    return paths


@pytest.fixture(scope="module")
def pinhole_views(pinhole_paths):
    return detect_views(pinhole_paths, board=BOARD)


@pytest.fixture(scope="module")
def pinhole_result(pinhole_views):
    return calibrate_views(pinhole_views, board=BOARD, square_m=0.025, model="pinhole")


def test_real_pinhole_agrees_with_plain_opencv(pinhole_views, pinhole_result):
    corners = [v.corners_px for v in pinhole_views]
    assert all(c is not None for c in corners), "every one of the 14 photos shows the board"
    obj = [board_object_points(BOARD, 0.025).astype(np.float32)] * len(corners)
    img = [c.astype(np.float32).reshape(-1, 1, 2) for c in corners]
    rms_plain, K_plain, _D, _r, _t = cv2.calibrateCamera(obj, img, (640, 480), None, None)
    K = pinhole_result.camera.K
    assert abs(K[0, 0] / K_plain[0, 0] - 1) < 0.01
    assert abs(K[1, 1] / K_plain[1, 1] - 1) < 0.01
    assert np.hypot(K[0, 2] - K_plain[0, 2], K[1, 2] - K_plain[1, 2]) < 3.0
    assert pinhole_result.rms_px < 0.5
    assert abs(pinhole_result.rms_px - rms_plain) < 0.05


def test_real_pinhole_reports_every_image(pinhole_result):
    assert len(pinhole_result.images) == 14
    assert len(pinhole_result.used) >= 12
    for report in pinhole_result.used:
        assert 0 < report.error_px < 1.0
        assert report.edge_width_px < 5.0
    assert pinhole_result.camera.size == (640, 480)
    # 14 photos that never reach the image corners: the user is told so
    assert any("corner" in w for w in pinhole_result.warnings)


def test_blurred_photo_is_rejected_with_reason(pinhole_paths, pinhole_views):
    blurred = cv2.GaussianBlur(cv2.imread(str(pinhole_paths[0])), (0, 0), 3.0)
    blurred_view = detect_views([blurred], board=BOARD, names=["blurred.png"])[0]
    assert blurred_view.corners_px is not None, "the board is still found, but too blurred to trust"
    result = calibrate_views(
        list(pinhole_views[:5]) + [blurred_view], board=BOARD, square_m=0.025, model="pinhole"
    )
    report = result.images[-1]
    assert not report.used
    assert report.reason.startswith("blurred")
    assert all(r.used for r in result.images[:5])


def test_outlier_view_is_dropped_and_rerun(pinhole_views):
    views = list(pinhole_views[:8])
    rng = np.random.default_rng(3)
    bad = views[2]
    views[2] = BoardView(
        bad.name, bad.image_size, bad.corners_px + rng.normal(0, 3.0, bad.corners_px.shape)
    )
    result = calibrate_views(views, board=BOARD, square_m=0.025, model="pinhole")
    report = result.images[2]
    assert not report.used and report.reason.startswith("outlier")
    assert result.rms_px < 0.5


# --------------------------------------------------------------------------- simulated fisheye photos
FISHEYE = CameraModel(
    "fisheye",
    960,
    600,
    np.array([[300.0, 0.0, 479.5], [0.0, 300.0, 299.5], [0.0, 0.0, 1.0]]),
    np.array([0.03, -0.01, 0.002, -0.0005]),
)
SQUARE_M = 0.03
SUPERSAMPLE = 3


def _rotation(axis, angle_deg: float) -> np.ndarray:
    axis = np.asarray(axis, dtype=np.float64)
    R, _ = cv2.Rodrigues(axis / np.linalg.norm(axis) * np.deg2rad(angle_deg))
    return R


class BoardRenderer:
    """A printed chessboard (black squares, white paper margin of one square) seen through a camera model.

    Every pixel averages SUPERSAMPLE^2 rays from ``camera.pixel_rays`` hitting the board plane
    (anti-aliasing), so corner positions are exact to well below 0.05 px.
    """

    def __init__(self, camera: CameraModel, board: tuple[int, int], square_m: float):
        self.camera, self.board, self.square_m = camera, board, square_m
        w, h = camera.size
        offsets = (np.arange(SUPERSAMPLE) + 0.5) / SUPERSAMPLE - 0.5
        du, dv = np.meshgrid(offsets, offsets)
        u, v = np.meshgrid(np.arange(w), np.arange(h))
        pixels = np.stack(
            [(u[..., None] + du.ravel()).ravel(), (v[..., None] + dv.ravel()).ravel()], axis=1
        )
        self.rays = camera.pixel_rays(pixels).astype(np.float32).reshape(h, w, SUPERSAMPLE**2, 3)

    def corners_camera(self, R: np.ndarray, t: np.ndarray) -> np.ndarray:
        return board_object_points(self.board, self.square_m) @ R.T + t

    def render(self, R: np.ndarray, t: np.ndarray) -> np.ndarray:
        cols, rows = self.board
        s = self.square_m
        w, h = self.camera.size
        # Only the board's bounding box needs rays (the paper margin reaches 2 squares out).
        outline = (
            np.array(
                [[-2, -2], [cols + 1, -2], [cols + 1, rows + 1], [-2, rows + 1]], dtype=np.float64
            )
            * s
        )
        edge = np.linspace(0, 1, 20)[:, None]
        loop = np.vstack(
            [outline[k] + edge * (outline[(k + 1) % 4] - outline[k]) for k in range(4)]
        )
        box_px = self.camera.project(np.column_stack([loop, np.zeros(len(loop))]) @ R.T + t)
        u0, v0 = np.clip(np.floor(np.nanmin(box_px, axis=0)).astype(int) - 2, 0, None)
        u1, v1 = np.minimum(np.ceil(np.nanmax(box_px, axis=0)).astype(int) + 3, (w, h))
        rays = self.rays[v0:v1, u0:u1]
        origin = -R.T @ t  # camera centre in the board frame
        d = rays @ R.astype(np.float32)  # ray directions in the board frame
        lam = -origin[2] / d[..., 2]
        X = origin[0] + lam * d[..., 0]
        Y = origin[1] + lam * d[..., 1]
        gi, gj = np.floor(X / s), np.floor(Y / s)
        on_squares = (gi >= -1) & (gi <= cols - 1) & (gj >= -1) & (gj <= rows - 1)
        # paper: from -2 s to (cols + 1) s along x, likewise along y
        on_paper = (np.abs(X - (cols - 1) * s / 2) < (cols + 3) * s / 2) & (
            np.abs(Y - (rows - 1) * s / 2) < (rows + 3) * s / 2
        )
        on_paper &= lam > 0
        value = np.where(on_paper, 235.0, 60.0)
        value = np.where(on_squares & on_paper & ((gi + gj) % 2 == 0), 20.0, value)
        image = np.full((h, w), 60.0, dtype=np.float32)
        image[v0:v1, u0:u1] = value.mean(axis=2)
        return np.clip(image + 0.5, 0, 255).astype(np.uint8)


def _board_centre(board, square_m) -> np.ndarray:
    return np.array([(board[0] - 1) * square_m / 2, (board[1] - 1) * square_m / 2, 0.0])


def _random_poses(
    camera: CameraModel, count: int, seed: int
) -> list[tuple[np.ndarray, np.ndarray]]:
    """Board poses spread over the field of view (up to 65 deg off axis), fully inside the image."""
    rng = np.random.default_rng(seed)
    poses = []
    centre = _board_centre(BOARD, SQUARE_M)
    corners = board_object_points(BOARD, SQUARE_M)
    w, h = camera.size
    while len(poses) < count:
        off_axis, azimuth = rng.uniform(0, 65), rng.uniform(0, 360)
        direction = (
            _rotation([0, 0, 1], azimuth) @ _rotation([1, 0, 0], off_axis) @ np.array([0, 0, 1.0])
        )
        distance = rng.uniform(0.22, 0.4)
        R = (
            _rotation([0, 0, 1], azimuth)
            @ _rotation([1, 0, 0], off_axis * rng.uniform(0.3, 1.0))
            @ _rotation(rng.normal(size=3), rng.uniform(0, 30))
            @ _rotation([0, 0, 1], rng.uniform(0, 360))
        )
        t = distance * direction - R @ centre
        px = camera.project(corners @ R.T + t)
        if (
            not np.all(np.isfinite(px))
            or px.min() < 15
            or px[:, 0].max() > w - 15
            or px[:, 1].max() > h - 15
        ):
            continue
        if abs(R[:, 2] @ direction) < 0.35:  # too oblique to print-and-photograph sensibly
            continue
        poses.append((R, t))
    return poses


@pytest.fixture(scope="module")
def fisheye_renderer():
    return BoardRenderer(FISHEYE, BOARD, SQUARE_M)


@pytest.fixture(scope="module")
def fisheye_result(fisheye_renderer):
    images = [fisheye_renderer.render(R, t) for R, t in _random_poses(FISHEYE, 15, seed=0)]
    return calibrate_intrinsics(images, board=BOARD, square_m=SQUARE_M, model="fisheye")


def _row_straightness_px(
    camera_true: CameraModel, camera_est: CameraModel | None, R, t, samples: int = 60
) -> float:
    """Largest distance (px) of board-row points from their fitted line: undistorted with ``camera_est``
    (px at its focal length), or the raw image points when ``camera_est`` is None."""
    cols, rows = BOARD
    worst = 0.0
    for j in range(rows):
        x = np.linspace(0, (cols - 1) * SQUARE_M, samples)
        row_camera = (
            np.column_stack([x, np.full(samples, j * SQUARE_M), np.zeros(samples)]) @ R.T + t
        )
        points = camera_true.project(row_camera)
        if camera_est is not None:
            points = camera_est.undistort_normalized(points) * camera_est.K[0, 0]
        centred = points - points.mean(axis=0)
        normal = np.linalg.svd(centred)[2][1]
        worst = max(worst, float(np.abs(centred @ normal).max()))
    return worst


def test_fisheye_recovers_focal_length_and_principal_point(fisheye_result):
    K = fisheye_result.camera.K
    assert fisheye_result.camera.model == "fisheye"
    assert abs(K[0, 0] / 300.0 - 1) < 0.005
    assert abs(K[1, 1] / 300.0 - 1) < 0.005
    assert np.hypot(K[0, 2] - 479.5, K[1, 2] - 299.5) < 0.5
    assert fisheye_result.rms_px < 0.2
    assert len(fisheye_result.used) >= 12


def test_fisheye_undistorted_rows_are_straight(fisheye_result):
    """Rows of held-out boards (centre to 60 deg off axis) stay straight after undistortion with the estimate."""
    centre = _board_centre(BOARD, SQUARE_M)
    for off_axis in (0, 30, 50, 60):
        direction = (
            _rotation([0, 0, 1], 40) @ _rotation([1, 0, 0], off_axis) @ np.array([0, 0, 1.0])
        )
        R = _rotation([0, 0, 1], 40) @ _rotation([1, 0, 0], off_axis / 2)
        t = 0.3 * direction - R @ centre
        raw_bend = _row_straightness_px(FISHEYE, None, R, t)
        straight_true = _row_straightness_px(FISHEYE, FISHEYE, R, t)
        straight_est = _row_straightness_px(FISHEYE, fisheye_result.camera, R, t)
        assert raw_bend > 1.0, "the raw fisheye rows are visibly curved"
        assert straight_true < 1e-6
        assert straight_est < 0.1, f"{off_axis} deg off axis: rows bend by {straight_est:.3f} px"


# --------------------------------------------------------------------------- the real fisheye target
def test_real_fisheye_target_is_detected_but_one_photo_cannot_calibrate(real_data):
    """A single ~180 deg photo: the board (a 12x8 inner-corner part of it) is found, calibration refuses in one line."""
    path = real_data / "fisheye-target" / "fisheye_target.png"
    gray = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
    corners = find_board(gray, (12, 8))
    assert corners is not None and corners.shape == (96, 2)
    spread = corners.max(axis=0) - corners.min(axis=0)
    assert spread[0] > 200 and spread[1] > 350  # spans a large part of the circular image
    with pytest.raises(CalibrationError, match="only 1 usable image") as excinfo:
        calibrate_intrinsics([path], board=(12, 8), square_m=0.1, model="fisheye")
    assert "\n" not in str(excinfo.value)


# --------------------------------------------------------------------------- bad input
def test_no_board_in_any_image_is_one_line_error():
    blank = [np.full((240, 320), 128, np.uint8) for _ in range(4)]
    with pytest.raises(
        CalibrationError, match="no 9x6 chessboard found in any of the 4 images"
    ) as excinfo:
        calibrate_intrinsics(blank, board=BOARD, square_m=0.025, model="pinhole")
    assert "\n" not in str(excinfo.value)


def test_images_of_different_sizes_is_one_line_error(pinhole_paths):
    a = cv2.imread(str(pinhole_paths[0]))
    b = cv2.resize(cv2.imread(str(pinhole_paths[1])), (800, 600))
    with pytest.raises(CalibrationError, match="differ in size") as excinfo:
        calibrate_intrinsics([a, b], board=BOARD, square_m=0.025, model="pinhole")
    assert "640x480" in str(excinfo.value) and "800x600" in str(excinfo.value)


def test_unopenable_video_is_one_line_error(tmp_path):
    video = tmp_path / "calibration.mp4"
    video.write_bytes(b"this is not a video" * 100)
    with pytest.raises(CalibrationError, match="calibration.mp4") as excinfo:
        calibrate_intrinsics([video], board=BOARD, square_m=0.025, model="pinhole")
    assert "\n" not in str(excinfo.value)


def test_video_frames_are_picked_without_duplicates(tmp_path, pinhole_paths):
    video = tmp_path / "board.avi"
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"MJPG"), 10, (640, 480))
    assert writer.isOpened()
    for path in pinhole_paths[:4]:
        frame = cv2.imread(str(path))
        for _ in range(3):  # the board held still for three frames: near-duplicates
            writer.write(frame)
    writer.release()
    views = pick_video_frames(video, board=BOARD, max_frames=40)
    assert 3 <= len(views) <= 4
    assert len({v.name for v in views}) == len(views)
    assert all(v.name.startswith("board.avi@frame") for v in views)


def test_existing_better_rig_is_not_overwritten(tmp_path, pinhole_result):
    rig_path = tmp_path / "rig.yaml"
    rig = update_rig_camera(pinhole_result, rig_path)
    assert load_rig(rig_path).camera.K[0, 0] == pytest.approx(pinhole_result.camera.K[0, 0])
    # Add a top-down section (as calibrate topdown would) and pretend the stored calibration was better.
    mount = Mount(position_robot_m=(-0.17, 0.0, 0.22), tilt_deg=30.0)
    save_rig(rig.with_topdown(topdown_from_mount(mount)), rig_path)
    data = yaml.safe_load(rig_path.read_text())
    data["intrinsics"]["rms_px"] = 0.05
    data["camera"]["K"][0][0] = 999.0
    rig_path.write_text(yaml.safe_dump(data))

    with pytest.raises(CalibrationError, match="better calibration") as excinfo:
        update_rig_camera(pinhole_result, rig_path)
    assert "--force" in str(excinfo.value)
    assert load_rig(rig_path).camera.K[0, 0] == 999.0

    update_rig_camera(pinhole_result, rig_path, force=True)
    updated = load_rig(rig_path)
    assert updated.camera.K[0, 0] == pytest.approx(pinhole_result.camera.K[0, 0])
    assert updated.topdown is not None, "other sections are kept"
    assert updated.extra["intrinsics"]["rms_px"] == pytest.approx(pinhole_result.rms_px, abs=1e-4)
    assert updated.extra["intrinsics"]["board"] == "9x6"


def test_a_lower_rms_from_fewer_images_does_not_replace_a_broader_calibration(
    tmp_path, pinhole_result
):
    # A 4-photo calibration fits tighter (lower RMS) than a 14-photo one; it is not better for that.
    rig_path = tmp_path / "rig.yaml"
    update_rig_camera(pinhole_result, rig_path)
    data = yaml.safe_load(rig_path.read_text())
    data["intrinsics"].update(rms_px=pinhole_result.rms_px + 0.05, images_used=40, coverage=0.99)
    rig_path.write_text(yaml.safe_dump(data))
    with pytest.raises(CalibrationError, match="40 images covering 99%"):
        update_rig_camera(pinhole_result, rig_path)
    update_rig_camera(pinhole_result, rig_path, force=True)
    assert load_rig(rig_path).extra["intrinsics"]["images_used"] == len(pinhole_result.used)


def test_cli_writes_a_new_rig(tmp_path, pinhole_paths, capsys):
    rig_path = tmp_path / "rig.yaml"
    code = main(
        [
            "calibrate",
            "intrinsics",
            *[str(p) for p in pinhole_paths[:5]],
            "--board",
            "9x6",
            "--square-mm",
            "25",
            "--model",
            "pinhole",
            "-o",
            str(rig_path),
        ]
    )
    assert code == 0
    out = capsys.readouterr().out
    assert "RMS reprojection error" in out and "left05.jpg" in out and "5 of 5 images used" in out
    rig = load_rig(rig_path)
    assert rig.camera.model == "pinhole" and rig.camera.size == (640, 480)
    assert rig.topdown is None and rig.crosshair.mode == "laser"


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--board", "9by6"], "COLSxROWS"),
        (["--board", "9x6", "--square-mm", "-3"], "--square-mm"),
    ],
)
def test_cli_bad_arguments_are_one_line_errors(tmp_path, pinhole_paths, capsys, args, message):
    base = {"--board": "9x6", "--square-mm": "25"}
    argv = [
        "calibrate",
        "intrinsics",
        str(pinhole_paths[0]),
        "--model",
        "pinhole",
        "-o",
        str(tmp_path / "r.yaml"),
    ]
    merged = dict(base)
    merged.update(dict(zip(args[::2], args[1::2], strict=True)))
    for key, value in merged.items():
        argv += [key, value]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1
