"""Each localizer stage on small synthetic inputs with known truth (no simulator)."""

from __future__ import annotations

import numpy as np
import pytest

from groundgazer.camera import CameraModel
from groundgazer.floor import Marker, default_floor
from groundgazer.geometry import apply_homography
from groundgazer.localize.crosshair import (
    DEFAULT_FLOOR_BGR,
    ArmSamples,
    arm_curvature,
    fit_crosshair,
    fit_line,
    laser_coefficients,
    line_centres,
)
from groundgazer.localize.identity import (
    ColourRule,
    GridAlignment,
    Observation,
    align_to_marker,
    candidate_alignments,
    vote_alignment,
)
from groundgazer.localize.lattice import estimate_lattice
from groundgazer.localize.markers import MarkerDetection
from groundgazer.localize.regions import FloorWindow

SQUARE = 1.0 / 6.0
BLUE, WHITE = DEFAULT_FLOOR_BGR


def _window(n: int, m_per_px: float) -> FloorWindow:
    half = (n - 1) / 2 * m_per_px
    dummy = np.zeros((n, n), np.float32)
    return FloorWindow(
        np.array([-half, -half]),
        np.array([m_per_px, 0.0]),
        np.array([0.0, m_per_px]),
        (n, n),
        dummy,
        dummy,
        np.ones((n, n), bool),
    )


def _chessboard_window(
    window: FloorWindow, *, angle_deg: float, corner_m: np.ndarray, supersample: int = 4
) -> np.ndarray:
    """Red channel of a rotated chessboard (one grid corner at ``corner_m``), area-sampled."""
    rows, cols = window.shape
    a = np.deg2rad(angle_deg)
    axis_p, axis_q = np.array([np.cos(a), np.sin(a)]), np.array([-np.sin(a), np.cos(a)])
    acc = np.zeros((rows, cols))
    offsets = (np.arange(supersample) + 0.5) / supersample - 0.5
    c, r = np.meshgrid(np.arange(cols, dtype=np.float64), np.arange(rows, dtype=np.float64))
    for dy in offsets:
        for dx in offsets:
            pts = (
                window.robot_from_window(np.column_stack([(c + dx).ravel(), (r + dy).ravel()]))
                - corner_m
            )
            p, q = np.floor(pts @ axis_p / SQUARE), np.floor(pts @ axis_q / SQUARE)
            acc += np.where((p + q) % 2 == 0, BLUE[2], WHITE[2]).reshape(rows, cols)
    return (acc / supersample**2).astype(np.float32)


@pytest.mark.parametrize("angle_deg", [-37.0, -8.5, 0.0, 12.0, 44.0])
def test_lattice_angle_and_phase_from_a_chessboard(angle_deg: float) -> None:
    window = _window(167, 0.004)
    corner = np.array([0.031, -0.047])
    image = _chessboard_window(window, angle_deg=angle_deg, corner_m=corner)
    est = estimate_lattice(image, window, square_m=SQUARE)
    assert est is not None
    assert abs(((est.angle_deg - angle_deg + 45) % 90) - 45) < 0.3
    # the estimated origin is a grid corner: in the true grid's coordinates it is (nearly) integer
    a = np.deg2rad(angle_deg)
    R = np.array([[np.cos(a), np.sin(a)], [-np.sin(a), np.cos(a)]])
    in_grid = R @ (est.origin_m - corner) / SQUARE
    assert np.abs(in_grid - np.round(in_grid)).max() * SQUARE < 0.002
    # the crosshair (robot origin) lies in lattice square (0, 0)
    centre = est.lattice_from_robot(np.zeros((1, 2)))[0]
    assert np.all((centre >= 0) & (centre < 1))


def test_lattice_none_on_a_blank_window() -> None:
    window = _window(64, 0.004)
    rng = np.random.default_rng(0)
    assert (
        estimate_lattice(rng.normal(128, 2, (64, 64)).astype(np.float32), window, square_m=SQUARE)
        is None
    )


def test_laser_signal_is_zero_on_both_floor_colours_and_their_mixes() -> None:
    a, b = laser_coefficients(BLUE, WHITE)
    for colour in (BLUE, WHITE, 0.5 * BLUE + 0.5 * WHITE, 0.7 * WHITE):
        assert abs(colour[1] - a * colour[2] - b * colour[0]) < 1e-9
    green = np.array([40.0, 180.0, 30.0])
    assert green[1] - a * green[2] - b * green[0] > 100


def _laser_strip(
    rows: int,
    cols: int,
    *,
    step: float,
    centre_m: np.ndarray,
    sigma: float,
    edge_col: int,
    noise: float,
    seed: int,
) -> np.ndarray:
    """Profiles across a laser line on a floor that switches from blue to white at column ``edge_col``."""
    across = -((cols - 1) / 2) * step + np.arange(cols) * step
    floor = np.where(np.arange(cols)[None, :, None] < edge_col, BLUE, WHITE) * np.ones((rows, 1, 1))
    line = np.exp(-0.5 * ((across[None, :] - centre_m[:, None]) / sigma) ** 2)[..., None]
    image = floor + line * np.array([60.0, 160.0, 20.0])
    image += np.random.default_rng(seed).normal(0, noise, image.shape)
    return np.clip(image, 0, 255).astype(np.uint8)


def test_line_centres_are_subpixel_on_blue_on_saturated_white_and_near_an_edge() -> None:
    rows, cols, step = 160, 107, 0.0003
    half = (cols - 1) / 2 * step
    truth = np.linspace(-0.009, 0.006, rows)
    edge_col = 40  # the floor turns from blue to white 3.9 mm left of the nominal line
    strip = _laser_strip(
        rows, cols, step=step, centre_m=truth, sigma=0.0012, edge_col=edge_col, noise=1.5, seed=1
    )
    across, weights, on_ink = line_centres(
        strip,
        np.ones((rows, cols), bool),
        floor_bgr=(BLUE, WHITE),
        across_step_m=step,
        across_half_m=half,
        laser_sigma_m=0.0012,
        min_snr=4.0,
    )
    found = np.isfinite(across)
    assert found.mean() > 0.95
    assert not on_ink.any()
    edge_m = -half + edge_col * step
    away = found & (np.abs(truth - edge_m) > 0.003)  # the line core is clear of the edge
    on_white = away & (truth > edge_m)  # the core saturates on white (G clips at 255)
    on_blue = away & (truth < edge_m)
    assert on_white.sum() > 50 and on_blue.sum() > 15
    assert np.median(np.abs(across[on_white] - truth[on_white])) < 0.00005  # 0.05 mm
    assert np.median(np.abs(across[on_blue] - truth[on_blue])) < 0.00005
    assert np.all(weights[found] > 0)


def test_fit_line_ignores_outliers() -> None:
    rng = np.random.default_rng(2)
    t = np.linspace(-1, 1, 200)
    pts = np.column_stack([t, 0.3 * t + 0.1 + rng.normal(0, 0.001, t.size)])
    pts[::10, 1] += 0.2  # 10 % gross outliers
    fit = fit_line(pts, np.ones(len(t)), t, min_points=20)
    assert fit is not None
    assert abs(fit.angle_deg - np.rad2deg(np.arctan(0.3))) < 0.05
    assert abs(fit.point[1] - (0.3 * fit.point[0] + 0.1)) < 0.001


def test_fit_crosshair_intersects_the_arms_in_lattice_coordinates() -> None:
    # lattice = robot turned by 20 deg, in squares, shifted: the crosshair is at robot (0, 0)
    a = np.deg2rad(20.0)
    H_lattice_robot = np.array(
        [
            [np.cos(a) / SQUARE, -np.sin(a) / SQUARE, 0.4],
            [np.sin(a) / SQUARE, np.cos(a) / SQUARE, 0.7],
            [0, 0, 1],
        ]
    )
    rng = np.random.default_rng(3)
    stations = np.concatenate([-np.linspace(0.15, 0.012, 90), np.linspace(0.012, 0.15, 90)])
    arm_x = ArmSamples(
        np.column_stack([stations, rng.normal(0, 1e-4, stations.size)]),
        np.ones(stations.size),
        stations,
    )
    arm_y = ArmSamples(
        np.column_stack([rng.normal(0, 1e-4, stations.size), stations]),
        np.ones(stations.size),
        stations,
    )
    fit = fit_crosshair(arm_x, arm_y, H_lattice_robot, min_stations=25, max_sigma=0.01)
    assert fit is not None
    assert np.linalg.norm(fit.centre_lattice - [0.4, 0.7]) * SQUARE < 0.00005
    assert abs(fit.heading_lattice_deg - 20.0) < 0.05


@pytest.mark.parametrize("curvature_per_m", [0.0, 0.031, -0.045])
def test_arm_curvature_of_a_bowed_arm(curvature_per_m: float) -> None:
    """A bow as a real laser's optics make it (0.031 /m: a 0.35 mm sagitta over the arms'
    300 mm), measured from noisy line centres, with a standard error that covers the error."""
    rng = np.random.default_rng(5)
    stations = np.concatenate([-np.linspace(0.15, 0.012, 90), np.linspace(0.012, 0.15, 90)])
    across = 0.0004 + 0.002 * stations + 0.5 * curvature_per_m * stations**2
    across += rng.normal(0, 2e-5, stations.size)
    across[::17] += 0.003  # a few profiles on ink or a glint
    found = arm_curvature(stations, across, np.ones(stations.size))
    assert found is not None
    curvature, sigma = found
    assert abs(curvature - curvature_per_m) < max(3 * sigma, 1e-3)
    assert sigma < 0.005


def test_candidates_follow_square_jumps_and_quarter_turns() -> None:
    centre = np.array([0.95, 0.40])  # crosshair near the far edge of lattice square (0, 0)
    # robot heading ~100 deg in the world, lattice heading ~10 deg: one quarter turn
    truth = GridAlignment(1, (7, 3))
    world = truth.world_from_lattice(centre[None], SQUARE)[0]
    predicted = world + np.array([0.03, -0.02])  # prediction a few cm off
    (only,) = candidate_alignments(
        Observation(centre, 10.0),
        predicted_m=predicted,
        predicted_deg=97.0,
        reach_m=0.05,
        reach_deg=5.0,
        square_m=SQUARE,
        rule=ColourRule(),
    )
    assert only.alignment == truth
    assert only.distance_m == pytest.approx(np.hypot(0.03, 0.02))
    assert only.turn_error_deg == pytest.approx(3.0)


def test_square_colour_halves_the_candidates() -> None:
    """A prediction 0.6 squares off, with a bound of 0.7 squares: two squares fit the motion,
    only one of them has the colour the corners measured."""
    floor = default_floor()
    centre = np.array([0.5, 0.5])
    truth = GridAlignment(0, (4, 4))
    world = truth.world_from_lattice(centre[None], SQUARE)[0]
    predicted = world + np.array([0.6 * SQUARE, 0.0])
    dark = floor.square_color(4, 4) == "blue"
    kwargs = dict(predicted_m=predicted, predicted_deg=0.0, reach_m=0.7 * SQUARE, reach_deg=5.0)
    blind = candidate_alignments(
        Observation(centre, 0.0, dark), square_m=SQUARE, rule=ColourRule(), **kwargs
    )
    assert [c.alignment for c in blind] == [GridAlignment(0, (5, 4)), truth]
    seen = candidate_alignments(
        Observation(centre, 0.0, dark), square_m=SQUARE, rule=ColourRule(floor=floor), **kwargs
    )
    assert [c.alignment for c in seen] == [truth]
    # in the world, squares off the floor map are not candidates
    edge = GridAlignment(0, (-1, 4))
    off = candidate_alignments(
        Observation(centre, 0.0, floor.square_color(0, 4) == "blue"),
        predicted_m=edge.world_from_lattice(centre[None], SQUARE)[0] + (0.6 * SQUARE, 0.0),
        predicted_deg=0.0,
        reach_m=0.7 * SQUARE,
        reach_deg=5.0,
        square_m=SQUARE,
        rule=ColourRule(),
        floor=floor,
    )
    assert [c.alignment for c in off] == [GridAlignment(0, (0, 4))]


def test_grid_alignment_round_trip_and_correction() -> None:
    a, b = GridAlignment(3, (2, -1)), GridAlignment(1, (10, 6))
    lattice = np.array([[0.3, 0.8], [-1.0, 2.0]])
    world_a = a.world_from_lattice(lattice, SQUARE)
    assert np.allclose(a.lattice_from_world(world_a, SQUARE), lattice)
    T_b_a = a.correction_to(b, SQUARE)
    assert np.allclose(T_b_a.apply(world_a), b.world_from_lattice(lattice, SQUARE))
    assert a.heading_deg(10.0) == pytest.approx(-80.0)


def test_marker_gives_square_and_quarter_turns() -> None:
    camera = CameraModel(
        "pinhole",
        640,
        480,
        np.array([[500.0, 0, 319.5], [0, 500.0, 239.5], [0, 0, 1]]),
        np.zeros(0),
    )
    floor = default_floor()
    marker = next(m for m in floor.markers if m.square == (5, 4))
    truth = GridAlignment(2, (9, 6))
    # lattice -> normalized: a plain scaling (a camera looking straight down)
    H_normalized_lattice = np.array([[0.3, 0, -0.1], [0, -0.3, 0.1], [0, 0, 1]])
    # the marker's corners (TL, TR, BR, BL as printed, top edge facing up_deg) in world, then lattice, then pixels
    centre = (np.array(marker.square) + 0.5) * floor.square_size_m
    half = 0.5 * floor.marker_size_m(marker)
    up = np.array([np.cos(np.deg2rad(marker.up_deg)), np.sin(np.deg2rad(marker.up_deg))])
    right = np.array([up[1], -up[0]])
    world = centre + half * np.array([up - right, up + right, -up + right, -up - right])
    lattice = truth.lattice_from_world(world, floor.square_size_m)
    px = camera.distort_normalized(apply_homography(H_normalized_lattice, lattice))
    detection = MarkerDetection(marker.payload, "qr", px, marker.square, marker)
    found = align_to_marker(
        detection,
        H_lattice_normalized=np.linalg.inv(H_normalized_lattice),
        camera=camera,
        floor=floor,
    )
    assert found == truth


def test_marker_unknown_to_the_floor_gives_nothing() -> None:
    camera = CameraModel(
        "pinhole",
        640,
        480,
        np.array([[500.0, 0, 319.5], [0, 500.0, 239.5], [0, 0, 1]]),
        np.zeros(0),
    )
    detection = MarkerDetection(
        "not on this floor", "qr", np.array([[1, 1], [2, 1], [2, 2], [1, 2]]), None, None
    )
    assert (
        align_to_marker(
            detection, H_lattice_normalized=np.eye(3), camera=camera, floor=default_floor()
        )
        is None
    )
    stray = Marker("GG:1,0", "qr", (1, 0))
    assert stray.square == (1, 0)


def test_vote_alignment_majority() -> None:
    a, b = GridAlignment(0, (1, 1)), GridAlignment(1, (1, 1))
    assert vote_alignment([a, b, a]) == (a, 2, 1)
    assert vote_alignment([]) == (None, 0, 0)
