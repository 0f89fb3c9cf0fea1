"""The ``real`` preset: markers as a lab lays them, a drive through the hard places, every fault on.

The old presets must not change by a bit (the bench cache and the accuracy
numbers depend on them); the new faults are each a field that is off by
default.  Fault-by-fault checks of the image are in ``test_sim_faults.py``.
"""

from __future__ import annotations

import dataclasses
import hashlib
from pathlib import Path

import cv2
import numpy as np
import pytest

from groundgazer.floor import default_floor, load_floor
from groundgazer.geometry import wrap_deg
from groundgazer.localize.markers import detect_markers
from groundgazer.localize.regions import square_window
from groundgazer.rig import load_rig
from groundgazer.sim import (
    PRESET_NAMES,
    SimConfig,
    SimConfigError,
    Simulator,
    preset,
    write_dataset,
)
from groundgazer.sim.layout import layout_floor
from groundgazer.sim.presets import _REAL_FAULTS, _REAL_LAYOUT

SMALL = (480, 300)


def small(name: str, **changes) -> SimConfig:
    return dataclasses.replace(preset(name), image_size=SMALL, **changes)


# ------------------------------------------------------------------ the old presets
# sha256[:16] of frames 0 and 11 and of the 40 truth poses (x, y, theta as float64 bytes), seed 3,
# 480x300, made before the faults existed:
#   sim = Simulator(dataclasses.replace(preset(name), image_size=(480, 300)), seed=3, frames=40)
#   hashlib.sha256(sim.render(k).tobytes()).hexdigest()[:16]
# They hold for this numpy/OpenCV (2.4 / 5.1): a new JPEG or resize implementation changes them,
# and then the bench cache and benchmark numbers change too -- regenerate and say so.
GOLDEN = {
    "clean": ("f199965ef0ca07f8", "f4049b1ba9cf73d0", "857246736f70c4dc"),
    "paper": ("34031d1f28204bfe", "3d7febe08a66a156", "857246736f70c4dc"),
    "hard": ("22d0a4daeb551f43", "e698cf67a99f15d2", "fd0677a66f8a5df5"),
}


@pytest.mark.parametrize("name", sorted(GOLDEN))
def test_old_presets_render_bit_identical_frames(name: str) -> None:
    sim = Simulator(small(name), seed=3, frames=40)
    frames = tuple(hashlib.sha256(sim.render(k).tobytes()).hexdigest()[:16] for k in (0, 11))
    poses = np.array([[p.x_m, p.y_m, p.theta_deg] for p in (sim.truth(k) for k in range(40))])
    assert (*frames, hashlib.sha256(poses.tobytes()).hexdigest()[:16]) == GOLDEN[name]
    assert sim.floor == default_floor() and sim.marker_prints is None and sim.mat is None
    assert set(sim.rig.extra) == {"motion"}  # what the drive asks of the robot, nothing more


# Fields that shape a fault without switching it on (the same default in every preset).
SHAPE_FIELDS = {
    "mat_wavelength_m",
    "mat_fold_width_m",
    "print_edge_rag_length_m",
    "laser_sagitta_chord_m",
    "glare_lobe_deg",
}


def test_every_fault_is_off_by_default_and_on_in_real() -> None:
    assert PRESET_NAMES == ("clean", "paper", "hard", "real", "real-layout")
    default, real, layout_only = SimConfig(), preset("real"), preset("real-layout")
    for name, value in {**_REAL_LAYOUT, **_REAL_FAULTS}.items():
        assert getattr(real, name) == value
        if name not in SHAPE_FIELDS:
            assert getattr(default, name) != value, name  # a magnitude: off by default
    for name in _REAL_FAULTS:
        assert getattr(layout_only, name) == getattr(default, name), name
    # real keeps paper's camera: noise, Bayer, JPEG, blur, vibration, vignetting, light field
    paper = preset("paper")
    for name in ("read_noise_dn", "bayer", "jpeg_quality", "exposure_s", "lens_blur_px"):
        assert getattr(real, name) == getattr(paper, name)
    for name in ("vibration_pitch_deg", "vignetting", "light_unevenness", "speckle_contrast"):
        assert getattr(real, name) == getattr(paper, name)
    assert layout_only.read_noise_dn == 0 and layout_only.jpeg_quality is None


@pytest.mark.parametrize(
    "changes, field",
    [
        ({"marker_layout": "spiral"}, "marker_layout"),
        ({"marker_size_range": (0.5, 1.2)}, "marker_size_range"),
        ({"drive": "random"}, "drive"),
        ({"laser_gain_gradient": (1.0, 0.0)}, "laser_gain_gradient"),
        ({"shadow_depth": 1.0}, "shadow_depth"),
        ({"print_scale_error": 0.2}, "print_scale_error"),
    ],
)
def test_bad_fault_settings_are_one_line_errors(changes: dict, field: str) -> None:
    with pytest.raises(SimConfigError, match=field):
        dataclasses.replace(preset("real"), **changes)


def test_a_real_drive_renders_with_every_fault_on() -> None:
    sim = Simulator(small("real"), seed=2, frames=12)
    shader = sim._renderer.shader
    assert sim.marker_prints is not None and shader.printing is not None and sim.mat is not None
    assert sim._laser is not None and not sim._laser.ideal
    assert sim.lamps is not None and sim.shadow is not None and len(sim.debris) > 20
    assert type(sim.trajectory).__name__ == "WaypointTrajectory"
    frames = [sim.render(k) for k in (0, 5)]
    assert all(f.shape == (300, 480, 3) and f.dtype == np.uint8 for f in frames)
    assert np.array_equal(frames[1], Simulator(small("real"), seed=2, frames=12).render(5))
    assert not np.array_equal(frames[1], Simulator(small("real"), seed=3, frames=12).render(5))


def test_one_lookup_shortcuts_change_nothing_with_every_fault_on() -> None:
    """Pixels shaded with one lookup equal full sampling also with hand-placed sheets reaching into
    the next squares and the print's edge errors (the shortcut must leave those pixels alone)."""
    from groundgazer.sim.render import FloorRenderer

    sim = Simulator(dataclasses.replace(preset("real"), image_size=(960, 600)), seed=2, frames=40)
    renderer = sim._renderer
    exact = FloorRenderer(renderer.camera, renderer.shader, renderer.samples, shortcuts=False)
    for frame in (7, 21):
        view = sim.floor_view(sim.render_truth(frame))
        fast = renderer.render(view, laser=sim._laser, objects=sim.objects, jitter_offset=0.25)
        slow = exact.render(view, laser=sim._laser, objects=sim.objects, jitter_offset=0.25)
        assert np.array_equal(fast.code_sums, slow.code_sums)


# ------------------------------------------------------------------ markers
def test_every_third_layout_puts_markers_on_both_colours() -> None:
    floor = layout_floor(default_floor(), "every_third", size=0.7)
    squares = {m.square for m in floor.markers}
    assert squares == {(i, j) for i in range(1, 24, 3) for j in range(1, 18, 3)}
    colours = {floor.square_color(*m.square) for m in floor.markers}
    assert colours == {"blue", "white"}
    assert all(m.size_m == pytest.approx(0.7 * floor.square_size_m) for m in floor.markers)
    assert all(m.payload == f"GG:{m.square[0]},{m.square[1]}" for m in floor.markers)


def test_white_region_layout_fills_the_middle_with_markers() -> None:
    base = default_floor()
    floor = layout_floor(base, "white_region", size=0.7)
    middle = [
        (i, j) for i in range(8, 16) for j in range(6, 12) if base.square_color(i, j) == "white"
    ]
    squares = {m.square for m in floor.markers}
    assert set(middle) <= squares
    assert any(m.square[0] < 7 for m in floor.markers)  # the floor's own markers stay outside


def test_hand_printed_sheets_keep_the_map_nominal() -> None:
    sim = Simulator(preset("real-layout"), seed=4, frames=2)
    assert sim.marker_prints is not None
    sizes = np.array([sim.floor.marker_size_m(m) for m in sim.floor.markers])
    s = sim.floor.square_size_m
    assert sizes.min() >= 0.59 * s and sizes.max() <= 1.0 * s and np.ptp(sizes) > 0.2 * s
    assert all(m.up_deg == 90.0 for m in sim.floor.markers)  # the map keeps up_deg ...
    turns = np.array([p.turn_deg for p in sim.marker_prints])
    offsets = np.array([p.offset_squares for p in sim.marker_prints])
    assert np.abs(turns).max() <= 3.0 and np.abs(turns).max() > 2.0  # ... the print is turned
    assert np.abs(offsets).max() <= 0.1 and np.abs(offsets).max() > 0.05  # ... and off-centre


def _marker_case() -> tuple[Simulator, int]:
    """A clean frame of one big, turned, off-centre sheet on a BLUE square, seen from above."""
    base = dataclasses.replace(preset("clean"), laser=False)
    probe = Simulator(base, seed=2, frames=1)
    i, j = probe.truth(0).square
    truth = probe.render_truth(0)
    blue = [
        (i + di, j + dj)
        for di, dj in ((0, 0), (1, 0), (-1, 0), (0, 1), (0, -1))
        if probe.floor.square_color(i + di, j + dj) == "blue"
    ]
    s = probe.floor.square_size_m

    def in_view(square: tuple[int, int]) -> bool:  # the square grown by a fifth, well inside
        corners = (
            np.array(square) + 0.5 + 0.6 * np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]])
        ) * s
        px = truth.project_world(corners)
        return bool(np.all((px > 20) & (px < np.array(probe.camera.size) - 20)))

    square = next(square for square in blue if in_view(square))
    floor = dataclasses.replace(
        default_floor(), markers=(dataclasses.replace(default_floor().markers[0], square=square),)
    )
    cfg = dataclasses.replace(
        base, floor=floor, marker_size_range=(0.9, 0.9), marker_turn_deg=3.0, marker_offset=0.1
    )
    return Simulator(cfg, seed=2, frames=1), 0


def test_a_hand_printed_sheet_lies_where_its_true_corners_say() -> None:
    sim, index = _marker_case()
    placed = sim.marker_prints[index]
    assert abs(placed.turn_deg) > 0.5 and np.abs(placed.offset_squares).max() > 0.02
    truth = sim.render_truth(0)
    red = sim.render(0)[..., 2].astype(float)
    corners = sim.marker_corners_m(index)
    marker = sim.floor.markers[index]
    centre = corners.mean(axis=0)
    # Off its map place (the map keeps the square's centre and up_deg) by millimetres.
    assert np.hypot(*(centre - marker.center_m(sim.floor.square_size_m))) > 0.003
    assert marker.up_deg == default_floor().markers[0].up_deg
    t = np.linspace(0.1, 0.9, 9)[:, None]
    blue_outside = checked = 0
    for a, b in zip(corners, np.roll(corners, -1, axis=0), strict=True):
        edge = a + t * (b - a)
        outward = centre - (a + b) / 2
        outward = -outward / np.linalg.norm(outward)
        # 1.5 mm inside: the sheet's white quiet zone; 1.5 mm outside: the chessboard there.
        for offset_m in (-0.0015, 0.0015):
            points = edge + offset_m * outward
            px = truth.project_world(points)
            values = cv2.remap(
                red.astype(np.float32),
                px[:, 0].astype(np.float32).reshape(1, -1),
                px[:, 1].astype(np.float32).reshape(1, -1),
                cv2.INTER_LINEAR,
            )[0]
            white, blue = sim.cfg.white_bgr[2], sim.cfg.blue_bgr[2]
            if offset_m < 0:
                expected = np.full(len(points), white)
            else:
                expected = np.array(
                    [
                        blue if sim.floor.square_color(*sim.floor.square_of(p)) == "blue" else white
                        for p in points
                    ]
                )
            grid = points / sim.floor.square_size_m
            clear = np.all(np.abs(grid - np.rint(grid)) * sim.floor.square_size_m > 0.002, axis=1)
            checked += int(clear.sum())
            assert np.all(np.abs(values - expected)[clear] < 25), (offset_m, values, expected)
            if offset_m > 0:
                blue_outside += int(np.sum(expected[clear] == blue))
    assert checked >= 40 and blue_outside >= 10  # the white sheet on its blue square


def _sheets_in_view(sim: Simulator, frame: int, window) -> list[str]:
    """Payloads of sheets lying whole (with 1 cm to spare) in the image and within 0.3 m of the robot
    origin along both robot axes (farther out, a 960x600 camera resolves modules too coarsely)."""
    pose = sim.truth(frame)
    truth = sim.render_truth(frame)
    theta = np.radians(pose.theta_deg)
    R_robot_world = np.array([[np.cos(theta), np.sin(theta)], [-np.sin(theta), np.cos(theta)]])
    half = min(0.3, window.shape[0] * 0.0015 / 2 - 0.01)
    width, height = sim.camera.size
    inside = []
    for index, marker in enumerate(sim.floor.markers):
        corners = sim.marker_corners_m(index)
        grown = corners + 0.01 * np.sign(corners - corners.mean(axis=0))
        robot = (grown - [pose.x_m, pose.y_m]) @ R_robot_world.T
        px = truth.project_world(grown)
        seen = np.all(np.isfinite(px)) and np.all((px > 5) & (px < [width - 5, height - 5]))
        if np.all(np.abs(robot) < half) and seen:
            inside.append(marker.payload)
    return inside


def test_the_localizers_marker_reader_decodes_the_rendered_sheets() -> None:
    """``detect_markers`` in the localizer's own top-down window reads every whole sheet in it:
    turned, off-centre, 0.6-1.0 of a square, on blue squares as on white ones (clean, no laser)."""
    cfg = dataclasses.replace(preset("real-layout"), image_size=(960, 600), laser=False)
    sim = Simulator(cfg, seed=0, frames=90)
    window = square_window(sim.rig, side_m=0.9, m_per_px=0.0015, top_down=True)
    expected_total, colours = 0, set()
    for frame in range(0, 90, 5):
        expected = _sheets_in_view(sim, frame, window)
        found = detect_markers(sim.render(frame), floor=sim.floor, rig=sim.rig, window=window)
        assert set(expected) <= {d.payload for d in found}, frame
        expected_total += len(expected)
        by_payload = sim.floor.marker_by_payload()
        colours |= {sim.floor.square_color(*by_payload[p].square) for p in expected}
    assert expected_total >= 10 and colours == {"blue", "white"}


# ------------------------------------------------------------------ the drive
def _feature_drive(frames: int = 400) -> Simulator:
    return Simulator(preset("real-layout"), seed=0, frames=frames)


def test_the_feature_drive_passes_over_and_beside_markers_and_through_corners() -> None:
    sim = _feature_drive()
    s = sim.floor.square_size_m
    marker_squares = {m.square for m in sim.floor.markers}
    on_corner = on_edge = over = beside = 0
    sheets = [sim.marker_corners_m(k) for k in range(len(sim.floor.markers))]
    for k in range(400):
        pose = sim.truth(k)
        xy = np.array([pose.x_m, pose.y_m]) / s
        offset = np.abs(xy - np.rint(xy))
        on_corner += bool(np.all(offset < 1e-9))
        on_edge += bool(np.sum(offset < 1e-9) == 1)
        i, j = pose.square
        beside += any(
            (i + di, j + dj) in marker_squares for di, dj in ((1, 0), (-1, 0), (0, 1), (0, -1))
        )
        point = np.array([pose.x_m, pose.y_m])
        over += any(
            cv2.pointPolygonTest(c.astype(np.float32), tuple(point), False) > 0 for c in sheets
        )
    # A frame exactly on a lattice corner (the waypoints are reached at frame times), on edges, ...
    assert on_corner >= 5 and on_edge >= 5, (on_corner, on_edge)
    assert over >= 15 and beside >= 80, (over, beside)


def test_the_feature_drive_stays_on_the_floor_within_the_limits() -> None:
    sim = _feature_drive(1200)
    cfg = sim.cfg
    poses = [sim.truth(k) for k in range(1200)]
    xy = np.array([[p.x_m, p.y_m] for p in poses])
    width, height = sim.floor.size_m
    assert xy.min() > 0.5 and xy[:, 0].max() < width - 0.5 and xy[:, 1].max() < height - 0.5
    speed = np.linalg.norm(np.diff(xy, axis=0), axis=1) * cfg.fps
    assert speed.max() <= cfg.speed_max_mps * 1.01
    heading = np.array([p.theta_deg for p in poses])
    turn = np.abs(wrap_deg(np.diff(heading))) * cfg.fps
    assert 60.0 < turn.max() <= cfg.turn_rate_max_dps * 1.1  # it does turn at up to 90 deg/s
    travel = np.degrees(np.arctan2(np.diff(xy[:, 1]), np.diff(xy[:, 0])))
    mid_heading = heading[:-1] + wrap_deg(np.diff(heading)) / 2
    assert np.abs(wrap_deg(travel - mid_heading)).max() < 3.0  # forward, like the loop
    # Seeded and exact: the pose at time t does not depend on how many frames are asked for.
    assert Simulator(preset("real-layout"), seed=0, frames=5).truth(4) == poses[4]
    assert Simulator(preset("real-layout"), seed=1, frames=5).truth(4) != poses[4]


# ------------------------------------------------------------------ on disk
def test_simulate_real_writes_a_nominal_map_and_the_true_rig(tmp_path: Path) -> None:
    out = write_dataset(tmp_path / "real", small("real"), frames=2, seed=5, progress=False)
    sim = Simulator(small("real"), seed=5, frames=2)
    floor = load_floor(out / "floor.yaml")
    assert floor == sim.floor
    assert {m.square for m in floor.markers} == {
        m.square for m in layout_floor(default_floor(), "every_third", size=0.7).markers
    }
    assert all(m.up_deg == 90.0 for m in floor.markers)
    rig = load_rig(out / "rig.yaml")
    bows = preset("real").laser_curvature_per_m
    assert rig.extra["laser"] == {
        "x_arm_deg": 0.2,
        "y_arm_deg": 90.7,
        "x_arm_curvature_per_m": pytest.approx(bows[0]),
        "y_arm_curvature_per_m": pytest.approx(bows[1]),
    }
    assert rig.mount == preset("real").mount  # physical, whatever the print's scale
    assert np.array_equal(cv2.imread(str(out / "frames" / "000001.png")), sim.render(1))


def test_simulate_cli_knows_the_real_presets(tmp_path: Path, capsys) -> None:
    from groundgazer.cli import main

    assert main(["simulate", "-o", str(tmp_path / "x"), "--preset", "nope", "--frames", "1"]) != 0
    assert "real, real-layout" in capsys.readouterr().err


def test_bench_names_unknown_presets_before_rendering_anything(tmp_path: Path, capsys) -> None:
    from groundgazer.cli import main

    assert main(["bench", "--presets", "real,foggy", "--cache", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("groundgazer bench: error: --presets: unknown foggy")
    assert "real-layout" in err and len(err.splitlines()) == 1
    assert not any(tmp_path.iterdir())  # nothing was rendered
