"""The simulator's ground truth is exact: rendered features sit where the true camera model projects them.

Three rigs: the default fisheye, a pinhole camera mounted higher and less
tilted, and a fisheye mounted low and steep.  Checks on ``clean`` frames:
chessboard edges (area of each pixel row/column across an edge, no bias, RMS
of single rows well below 0.1 px), X-corners refined by cv2.cornerSubPix, and
the laser crosshair centre from a fit of the two rendered lines.
"""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np
import pytest

from groundgazer.camera import CameraModel
from groundgazer.rig import Mount
from groundgazer.sim import FrameTruth, Simulator, preset

PINHOLE = CameraModel(
    model="pinhole",
    width=1280,
    height=800,
    K=np.array([[700.0, 0.0, 639.5], [0.0, 700.0, 399.5], [0.0, 0.0, 1.0]]),
    D=np.array([-0.05, 0.01, 0.0, 0.0, 0.0]),
)
RIGS = {
    "fisheye": {},
    "pinhole-high": {"camera": PINHOLE, "mount": Mount((-0.12, 0.0, 0.30), tilt_deg=15.0)},
    "fisheye-low-steep": {"mount": Mount((-0.10, 0.0, 0.12), tilt_deg=40.0)},
}
FRAME = 7


@pytest.fixture(scope="module", params=sorted(RIGS))
def rig_case(request) -> tuple[str, Simulator, np.ndarray, np.ndarray, FrameTruth]:
    """(name, simulator, frame without laser, frame with a faint non-saturating laser, truth)."""
    overrides = RIGS[request.param]
    dark = dataclasses.replace(preset("clean"), laser=False, **overrides)
    # A faint laser that never saturates, with one width on every surface: a pure geometry probe.
    faint = dataclasses.replace(
        preset("clean"),
        laser_white_bgr=(0.0, 60.0, 0.0),
        laser_blue_bgr=(0.0, 60.0, 0.0),
        laser_ink_bgr=(0.0, 60.0, 0.0),
        laser_sigma_blue_m=0.0013,
        **overrides,
    )
    sim_dark = Simulator(dark, seed=3, frames=20)
    sim_lit = Simulator(faint, seed=3, frames=20)
    return (
        request.param,
        sim_dark,
        sim_dark.render(FRAME),
        sim_lit.render(FRAME),
        sim_dark.render_truth(FRAME),
    )


def _grid_lines_near(sim: Simulator, truth: FrameTruth, *, radius_px: float):
    """Projections (N, 2) of grid-line pieces near the crosshair (3 cm clear of the corners)."""
    s = sim.floor.square_size_m
    i0, j0 = sim.floor.square_of(np.array([truth.pose.x_m, truth.pose.y_m]))
    t = np.linspace(0.03, s - 0.03, 1500)
    for i in range(i0 - 1, i0 + 3):
        for j in range(j0 - 1, j0 + 2):
            for along_y in (True, False):
                if along_y:
                    points = np.stack([np.full_like(t, i * s), j * s + t], axis=1)
                else:
                    points = np.stack([i * s + t, np.full_like(t, j * s)], axis=1)
                px = truth.project_world(points)
                if (
                    np.all(np.isfinite(px))
                    and np.hypot(*(px.mean(axis=0) - truth.crosshair_px)) < radius_px
                ):
                    yield px


def _measure_edge(
    sim: Simulator, image: np.ndarray, curve_px: np.ndarray
) -> list[tuple[bool, float, float, float]]:
    """Where a rendered blue/white edge crosses each pixel row (steep edges) or column (flat ones).

    Returns (scan_rows, line, measured, projected) per scan line: the coverage of the
    pixels across the edge adds up to the length of the first colour along the line
    (exact for a box-filtered straight edge).  Scan lines whose window holds anything
    but the two colours (a marker, another edge) are skipped.
    """
    channel = 2  # red: blue squares 40, white squares 225
    plane = image[..., channel].astype(np.float64)
    white, blue = sim.cfg.white_bgr[channel], sim.cfg.blue_bgr[channel]
    step = np.diff(curve_px, axis=0).mean(axis=0)
    scan_rows = bool(abs(step[0]) < abs(step[1]))
    along, across = (1, 0) if scan_rows else (0, 1)
    order = np.argsort(curve_px[:, along])
    found = []
    for line in np.arange(
        np.ceil(curve_px[:, along].min()) + 1, np.floor(curve_px[:, along].max()) - 1
    ):
        projected = float(np.interp(line, curve_px[order, along], curve_px[order, across]))
        lo = int(np.floor(projected)) - 8
        if lo < 0 or lo + 18 > plane.shape[1 if scan_rows else 0]:
            continue
        profile = plane[int(line), lo : lo + 18] if scan_rows else plane[lo : lo + 18, int(line)]
        if abs(profile[0] - white) < 3 and abs(profile[-1] - blue) < 3:
            first, last = white, blue
        elif abs(profile[0] - blue) < 3 and abs(profile[-1] - white) < 3:
            first, last = blue, white
        else:
            continue
        measured = lo - 0.5 + float(np.sum((profile - last) / (first - last)))
        found.append((scan_rows, float(line), measured, projected))
    return found


def _edge_errors(sim: Simulator, image: np.ndarray, truth: FrameTruth) -> np.ndarray:
    """Measured minus projected edge position (px) on every pixel row/column crossing a grid edge."""
    errors = []
    for px in _grid_lines_near(sim, truth, radius_px=350):
        errors.extend(
            measured - projected for _, _, measured, projected in _measure_edge(sim, image, px)
        )
    return np.asarray(errors)


def test_chessboard_edges_have_no_bias(rig_case) -> None:
    name, sim, dark, _, truth = rig_case
    errors = _edge_errors(sim, dark, truth)
    assert errors.size > 300, name
    assert abs(errors.mean()) < 0.01, f"{name}: edge bias {errors.mean():.4f} px"
    assert np.sqrt(np.mean(errors**2)) < 0.07, (
        f"{name}: single-row edge RMS {np.sqrt(np.mean(errors**2)):.4f} px"
    )
    assert np.abs(errors).max() < 0.25, name


def _corners_near_crosshair(
    sim: Simulator, truth: FrameTruth, count: int
) -> tuple[np.ndarray, np.ndarray]:
    """The ``count`` grid corners nearest the crosshair: world (N, 2) and projected pixels (N, 2)."""
    s = sim.floor.square_size_m
    i0, j0 = sim.floor.square_of(np.array([truth.pose.x_m, truth.pose.y_m]))
    corners_m = np.array(
        [((i0 + di) * s, (j0 + dj) * s) for di in range(-1, 3) for dj in range(-1, 3)]
    )
    corners_px = truth.project_world(corners_m)
    margin = 20
    inside = np.all(np.isfinite(corners_px), axis=1) & np.all(
        (corners_px > margin) & (corners_px < np.array(sim.camera.size) - margin), axis=1
    )
    corners_m, corners_px = corners_m[inside], corners_px[inside]
    nearest = np.argsort(np.hypot(*(corners_px - truth.crosshair_px).T))[:count]
    return corners_m[nearest], corners_px[nearest]


def test_corners_refined_by_cornersubpix_match_projection(rig_case) -> None:
    # cv2.cornerSubPix itself errs by up to ~0.09 px on ideal anti-aliased X-corners (measured on
    # corners rendered analytically with 256 samples per pixel), so the bar is on the median.
    name, sim, dark, _, truth = rig_case
    _, corners_px = _corners_near_crosshair(sim, truth, 8)
    gray = cv2.cvtColor(dark, cv2.COLOR_BGR2GRAY).astype(np.float32)
    criteria = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 100, 1e-5)
    refined = cv2.cornerSubPix(
        gray, corners_px.astype(np.float32).reshape(-1, 1, 2), (9, 9), (-1, -1), criteria
    )
    errors = np.linalg.norm(refined.reshape(-1, 2) - corners_px, axis=1)
    assert np.median(errors) < 0.1 and errors.max() < 0.2, (
        f"{name}: corner errors {np.round(errors, 3)}"
    )


def test_corners_from_fitted_edges_match_projection(rig_case) -> None:
    """The sharper check: both grid lines through a corner, fitted to measured edge points, meet at its projection."""
    name, sim, dark, _, truth = rig_case
    t = np.concatenate([np.linspace(-0.05, -0.006, 400), np.linspace(0.006, 0.05, 400)])
    worst = 0.0
    for corner_m, corner_px in zip(*_corners_near_crosshair(sim, truth, 4), strict=True):
        fits = []
        for direction in ((0.0, 1.0), (1.0, 0.0)):  # the grid line x = i s, then y = j s
            curve = truth.project_world(corner_m + t[:, None] * np.array(direction))
            points = []
            for arm in (curve[:400], curve[400:]):
                for scan_rows, line, measured, _ in _measure_edge(sim, dark, arm):
                    points.append((measured, line) if scan_rows else (line, measured))
            points = np.asarray(points)  # (u, v) of measured edge points
            assert len(points) > 20, name
            steep = np.ptp(points[:, 1]) > np.ptp(points[:, 0])
            if steep:
                fits.append((True, np.polyfit(points[:, 1], points[:, 0], 2)))
            else:
                fits.append((False, np.polyfit(points[:, 0], points[:, 1], 2)))
        u, v = corner_px
        for _ in range(50):
            for steep, coefficients in fits:
                if steep:
                    u = np.polyval(coefficients, v)
                else:
                    v = np.polyval(coefficients, u)
        worst = max(worst, float(np.hypot(u - corner_px[0], v - corner_px[1])))
    assert worst < 0.05, f"{name}: corner from edge fits off by {worst:.3f} px"


def _line_fit(
    signal: np.ndarray, curve_px: np.ndarray, centre_px: np.ndarray, *, steep: bool
) -> np.ndarray:
    """Quadratic fit (coefficients of across(along)) of a rendered line's intensity centroids."""
    along, across = (1, 0) if steep else (0, 1)
    order = np.argsort(curve_px[:, along])
    samples, centroids = [], []
    for line in range(int(centre_px[along]) - 120, int(centre_px[along]) + 121):
        if abs(line - centre_px[along]) < 15:
            continue  # the crossing: both lines add up there
        predicted = np.interp(line, curve_px[order, along], curve_px[order, across])
        lo = int(round(predicted)) - 12
        window = np.arange(lo, lo + 25)
        profile = signal[line, window] if steep else signal[window, line]
        if profile.sum() < 20:
            continue
        samples.append(line)
        centroids.append(np.sum(window * profile) / profile.sum())
    return np.polyfit(samples, centroids, 2)


def test_laser_centre_fit_matches_projected_robot_origin(rig_case) -> None:
    name, sim, dark, lit, truth = rig_case
    signal = lit[..., 1].astype(np.float64) - dark[..., 1].astype(np.float64)
    assert signal.max() > 40, name
    t = np.linspace(-0.08, 0.08, 400)
    theta = np.radians(truth.pose.theta_deg)
    forward = np.array([np.cos(theta), np.sin(theta)])
    left = np.array([-np.sin(theta), np.cos(theta)])
    origin = np.array([truth.pose.x_m, truth.pose.y_m])
    x_line_px = truth.project_world(
        origin + t[:, None] * forward
    )  # robot x axis: runs up the image
    y_line_px = truth.project_world(
        origin + t[:, None] * left
    )  # robot y axis: runs across the image
    u_of_v = _line_fit(signal, x_line_px, truth.crosshair_px, steep=True)
    v_of_u = _line_fit(signal, y_line_px, truth.crosshair_px, steep=False)
    u, v = truth.crosshair_px
    for _ in range(20):
        u = np.polyval(u_of_v, v)
        v = np.polyval(v_of_u, u)
    error = np.hypot(u - truth.crosshair_px[0], v - truth.crosshair_px[1])
    assert error < 0.1, f"{name}: laser centre off by {error:.3f} px"


def test_crosshair_truth_is_the_projected_robot_origin(rig_case) -> None:
    name, sim, _, _, truth = rig_case
    origin = np.array([[truth.pose.x_m, truth.pose.y_m]])
    assert np.allclose(truth.project_world(origin)[0], truth.crosshair_px, atol=1e-9)
    # clean has no vibration: the rig's expected crosshair pixel is the truth in every frame
    assert np.allclose(sim.rig.crosshair.expected_px, truth.crosshair_px, atol=1e-6), name


def test_lens_bayer_and_jpeg_blur_edges_but_do_not_move_them() -> None:
    """The optics and the camera pipeline of the realistic presets keep edges in place (gray, no noise)."""
    paper = preset("paper")
    cfg = dataclasses.replace(
        preset("clean"),
        laser=False,
        lens_blur_px=paper.lens_blur_px,
        bayer=True,
        jpeg_quality=paper.jpeg_quality,
    )
    sim = Simulator(cfg, seed=3, frames=20)
    weights = np.array([0.114, 0.587, 0.299])  # BGR -> gray, as cv2.cvtColor
    segment_means = []
    for frame in (3, 12):
        image, truth = sim.render(frame), sim.render_truth(frame)
        gray = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
        probe = _GrayProbe(white=float(weights @ cfg.white_bgr), blue=float(weights @ cfg.blue_bgr))
        for px in _grid_lines_near(sim, truth, radius_px=350):
            found = _measure_edge(probe, np.repeat(gray[..., None], 3, axis=2), px)
            if len(found) > 30:
                segment_means.append(
                    np.mean([measured - projected for _, _, measured, projected in found])
                )
    segment_means = np.asarray(segment_means)
    assert len(segment_means) > 10
    assert abs(segment_means.mean()) < 0.01
    assert np.abs(segment_means).max() < 0.1


@dataclasses.dataclass
class _GrayProbe:
    """Stands in for a Simulator in ``_measure_edge`` when the image is gray."""

    white: float
    blue: float

    @property
    def cfg(self):
        return dataclasses.replace(
            preset("clean"), white_bgr=(self.white,) * 3, blue_bgr=(self.blue,) * 3
        )


@pytest.mark.parametrize("name", ["clean", "hard"])
def test_one_lookup_shortcuts_change_nothing(name: str) -> None:
    """Pixels shaded with one lookup (one square, cell or module under all samples) equal full sampling."""
    from groundgazer.sim.render import FloorRenderer

    sim = Simulator(dataclasses.replace(preset(name), image_size=(960, 600)), seed=2, frames=40)
    renderer = sim._renderer
    exact = FloorRenderer(renderer.camera, renderer.shader, renderer.samples, shortcuts=False)
    truth = sim.render_truth(33)
    view = sim.floor_view(truth)
    fast = renderer.render(view, laser=sim._laser, objects=sim.objects, jitter_offset=0.25)
    slow = exact.render(view, laser=sim._laser, objects=sim.objects, jitter_offset=0.25)
    assert np.array_equal(fast.code_sums, slow.code_sums)
    lit = dict(zip(slow.laser_index.tolist(), slow.laser_light, strict=True))
    assert all(
        np.allclose(lit[i], light)
        for i, light in zip(fast.laser_index.tolist(), fast.laser_light, strict=True)
    )
