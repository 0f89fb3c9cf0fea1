"""GroundGazer's QR decoding and square detection on real photographs (../shared/data/real).

QR photos: zxing-cpp test samples (github zxing-cpp/zxing-cpp, commit 549752a4,
Apache-2.0).  Floor mat: surround-view-system-introduction (github
neozhaoliang, commit fb11f21a, MIT).  See ../shared/data/real/README.md.
"""

from __future__ import annotations

from functools import cache
from pathlib import Path

import cv2
import numpy as np
import pytest

from groundgazer.geometry import apply_homography
from groundgazer.markers.qr import decode_qr
from tests.groundgazer.squares import SquareGrid, detect_squares

pytestmark = pytest.mark.real

QR_FOLDERS = ("qrcode-1", "qrcode-3", "qrcode-4", "qrcode-5")
SURROUND_SIZES = {
    "front": (1200, 550),
    "back": (1200, 550),
    "left": (1600, 500),
    "right": (1600, 500),
}


def _payload(text: str) -> str:
    return text.replace("\r\n", "\n").strip()


def _qr_photos(root: Path) -> list[tuple[Path, str]]:
    """(photo, expected payload) pairs.  A multi-line txt file is ONE payload with newlines
    (vCards, a book chapter), as zxing-cpp's own test harness reads them."""
    photos = []
    for folder in QR_FOLDERS:
        for image in sorted((root / "qr-photos" / folder).iterdir()):
            if image.suffix.lower() in (".png", ".jpg"):
                photos.append((image, _payload(image.with_suffix(".txt").read_text("utf-8"))))
    return photos


def test_qr_decoding_on_real_photos_beats_opencv_and_is_never_wrong(real_data: Path) -> None:
    photos = _qr_photos(real_data)
    assert len(photos) >= 70
    ours = opencv = 0
    wrong: list[str] = []
    missed_by_us_only: list[str] = []
    for image_path, truth in photos:
        image = cv2.imread(str(image_path))
        assert image is not None, image_path
        decoded = decode_qr(image)
        texts = [_payload(text) for text, _ in decoded]
        wrong += [f"{image_path.name}: {t[:40]!r}" for t in texts if t != truth]
        for _, corners_px in decoded:
            assert corners_px.shape == (4, 2)
            assert np.isfinite(corners_px).all()
        got = truth in texts
        text_cv, _, _ = cv2.QRCodeDetector().detectAndDecode(image)
        got_cv = _payload(text_cv) == truth
        ours += got
        opencv += got_cv
        if got_cv and not got:
            missed_by_us_only.append(image_path.name)
    print(
        f"\nQR on {len(photos)} real photos: GroundGazer (zxing-cpp) {ours}, cv2.QRCodeDetector {opencv}"
    )
    assert not wrong, f"wrong payloads: {wrong}"
    assert ours >= opencv, f"decoded {ours} < OpenCV's {opencv}; OpenCV only: {missed_by_us_only}"
    assert ours >= 0.85 * len(photos)  # measured 68 of 76


# --------------------------------------------------------------- surround-view floor mat


@cache
def _topdown(root: Path, name: str) -> tuple[np.ndarray, np.ndarray]:
    """Gray top-down view of one surround-view photo and its (rows, cols) bool valid mask."""
    fs = cv2.FileStorage(
        str(root / "surround-view-floor" / "yaml" / f"{name}.yaml"), cv2.FILE_STORAGE_READ
    )
    K = fs.getNode("camera_matrix").mat()
    D = fs.getNode("dist_coeffs").mat()
    P = fs.getNode("project_matrix").mat()
    scale = fs.getNode("scale_xy").mat().ravel()
    shift = fs.getNode("shift_xy").mat().ravel()
    fs.release()
    K_new = K.copy()
    K_new[0, 0] *= scale[0]
    K_new[1, 1] *= scale[1]
    K_new[0, 2] += shift[0]
    K_new[1, 2] += shift[1]
    map1, map2 = cv2.fisheye.initUndistortRectifyMap(
        K, D, np.eye(3), K_new, (960, 640), cv2.CV_16SC2
    )
    image = cv2.imread(str(root / "surround-view-floor" / "images" / f"{name}.png"))
    assert image is not None and image.shape[:2] == (640, 960)
    size = SURROUND_SIZES[name]
    undistorted = cv2.remap(image, map1, map2, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)
    gray = cv2.cvtColor(cv2.warpPerspective(undistorted, P, size), cv2.COLOR_BGR2GRAY)
    ones = cv2.remap(np.full((640, 960), 255, np.uint8), map1, map2, cv2.INTER_NEAREST)
    valid = cv2.warpPerspective(ones, P, size, flags=cv2.INTER_NEAREST) > 0
    return gray, valid


@cache
def _grid(root: Path, name: str) -> SquareGrid | None:
    gray, valid = _topdown(root, name)
    return detect_squares(gray, valid=valid)


def _local_rms_px(grid: SquareGrid) -> float:
    """Median over corners of the RMS of an affine fit to the corners within 2 squares of it:
    how regular the grid is locally, free of the top-down view's large-scale warp."""
    rms = []
    lattice = grid.lattice.astype(np.float64)
    for centre in lattice:
        near = np.max(np.abs(lattice - centre), axis=1) <= 2
        if near.sum() < 6:
            continue
        A = np.column_stack([lattice[near], np.ones(near.sum())])
        coef, *_ = np.linalg.lstsq(A, grid.corners_px[near], rcond=None)
        residual = A @ coef - grid.corners_px[near]
        rms.append(np.sqrt(np.mean(np.sum(residual**2, axis=1))))
    return float(np.median(rms)) if rms else float("inf")


@pytest.mark.parametrize("name", list(SURROUND_SIZES))
def test_mat_squares_found_in_surround_view_topdown(real_data: Path, name: str) -> None:
    grid = _grid(real_data, name)
    assert grid is not None, f"{name}: no grid found on the mat"
    local = _local_rms_px(grid)
    print(
        f"\n{name}: angle {grid.angle_deg:+.2f} deg, pitch {grid.pitch_px[0]:.2f} x {grid.pitch_px[1]:.2f} px, "
        f"{len(grid.lattice)} corners, homography RMS {grid.residual_px:.2f} px, local affine RMS {local:.2f} px"
    )
    # the README's ~40 px squares, without a hint
    assert 36.0 <= grid.pitch_px[0] <= 43.0 and 36.0 <= grid.pitch_px[1] <= 43.0
    assert (
        len(grid.lattice) >= 25
    )  # grown through the whole mat in view (14-29 before grow_corners)
    # the mat lies roughly along the top-down view's axes (seen in the images)
    assert abs(grid.angle_deg) < 3.0
    # the coarse angle agrees with the refined corners' own p direction
    p_axis = apply_homography(
        grid.H_px_lattice, np.array([[0.0, 0.0], [1.0, 0.0]]) + grid.lattice.mean(axis=0)
    )
    fine_deg = np.rad2deg(np.arctan2(*(p_axis[1] - p_axis[0])[::-1]))
    fine_deg = (fine_deg + 45.0) % 90.0 - 45.0
    assert abs(fine_deg - grid.angle_deg) < 1.0
    # A regular grid, to the mat's own accuracy: zoomed in, the corners sit on the printed
    # corners, but the hand-made mat's squares are uneven and creased by ~1 px at 40 px/square
    # (measured local affine RMS 0.6-1.6 px, homography RMS 0.8-2.7 px over 27-39 corners: the
    # right camera sees the creased part of the mat; any cornerSubPix window).
    assert local < 1.7
    assert grid.residual_px < 3.0
    # every corner lies on the mat, inside the view
    gray, valid = _topdown(real_data, name)
    ij = np.round(grid.corners_px).astype(int)
    assert valid[ij[:, 1], ij[:, 0]].all()


def test_mat_pitch_consistent_across_the_four_cameras(real_data: Path) -> None:
    grids = [_grid(real_data, name) for name in SURROUND_SIZES]
    assert all(g is not None for g in grids)
    pitches = np.array([g.mean_pitch_px for g in grids if g is not None])
    print(f"\nmean pitch per camera (px): {np.round(pitches, 2)}")
    assert pitches.max() / pitches.min() < 1.06


@pytest.mark.parametrize("hint", [None, 40.0])
def test_no_grid_reported_on_paving_without_the_mat(real_data: Path, hint: float | None) -> None:
    gray, valid = _topdown(real_data, "front")
    paving = np.ascontiguousarray(gray[140:280, 650:1150])  # diamond-patterned paving above the mat
    assert valid[140:280, 650:1150].all()
    assert detect_squares(paving, square_px_hint=hint) is None
