"""Presets, the drive, determinism and the realism effects of the simulator."""

from __future__ import annotations

import dataclasses
import threading

import cv2
import numpy as np
import pytest

from groundgazer.errors import GroundGazerError
from groundgazer.geometry import wrap_deg
from groundgazer.poses import PoseStatus
from groundgazer.sim import PRESET_NAMES, SimConfig, SimConfigError, Simulator, preset

SMALL = (480, 300)  # a quarter of the default camera's size: same lens, 16x fewer pixels


def small(name: str, **changes) -> SimConfig:
    return dataclasses.replace(preset(name), image_size=SMALL, **changes)


# ------------------------------------------------------------------ presets
def test_presets_by_name_and_unknown_names() -> None:
    assert PRESET_NAMES == ("clean", "paper", "hard", "real", "real-layout")
    for name in PRESET_NAMES:
        assert preset(name).name == name
    with pytest.raises(SimConfigError, match="clean, paper, hard, real, real-layout") as info:
        preset("foggy")
    assert isinstance(info.value, GroundGazerError)


def test_presets_differ_as_claimed() -> None:
    clean, paper, hard = (preset(n) for n in ("clean", "paper", "hard"))
    assert clean.supersampling == 4 and clean.exposure_s == 0 and clean.jpeg_quality is None
    assert clean.read_noise_dn == clean.shot_noise_dn == clean.vibration_pitch_deg == 0
    assert clean.floor_objects_per_m == clean.intruders_per_s == 0
    assert paper.fps == pytest.approx(25 / 3) and paper.exposure_s == pytest.approx(0.004)
    assert 0 < paper.exposure_s < hard.exposure_s
    assert (
        0 < paper.read_noise_dn < hard.read_noise_dn
        and 0 < paper.shot_noise_dn < hard.shot_noise_dn
    )
    assert 0 < paper.vibration_pitch_deg < hard.vibration_pitch_deg <= 0.5
    assert 0 < paper.intruders_per_s < hard.intruders_per_s
    assert 80 <= hard.jpeg_quality <= paper.jpeg_quality <= 90
    assert hard.speed_max_mps == pytest.approx(0.66)


def test_bad_settings_are_one_line_errors() -> None:
    with pytest.raises(SimConfigError, match="supersampling"):
        dataclasses.replace(preset("clean"), supersampling=0)
    with pytest.raises(SimConfigError, match="exposure_s"):
        dataclasses.replace(preset("clean"), exposure_s=0.2)
    with pytest.raises(SimConfigError, match="aspect ratio"):
        Simulator(dataclasses.replace(preset("clean"), image_size=(500, 500)), frames=1)
    with pytest.raises(SimConfigError, match="frames"):
        Simulator(preset("clean"), frames=0)


# ------------------------------------------------------------------ the drive
@pytest.mark.parametrize("name", ["paper", "hard"])
def test_drive_stays_inside_and_respects_the_limits(name: str) -> None:
    cfg = preset(name)
    sim = Simulator(cfg, seed=11, frames=3000)
    poses = [sim.truth(k) for k in range(3000)]
    xy = np.array([[p.x_m, p.y_m] for p in poses])
    width, height = sim.floor.size_m
    assert xy[:, 0].min() >= 1.0 - 1e-6 and xy[:, 0].max() <= width - 1.0 + 1e-6
    assert xy[:, 1].min() >= 1.0 - 1e-6 and xy[:, 1].max() <= height - 1.0 + 1e-6
    step = np.linalg.norm(np.diff(xy, axis=0), axis=1)
    speed = step * cfg.fps
    assert speed.max() <= cfg.speed_max_mps * 1.01
    assert speed.max() >= 0.8 * cfg.speed_max_mps  # it does reach its top speed
    heading = np.array([p.theta_deg for p in poses])
    turn = np.abs(wrap_deg(np.diff(heading))) * cfg.fps
    assert turn.max() <= cfg.turn_rate_max_dps * 1.1
    # Heading is the direction of travel: the robot drives forward.
    travel = np.degrees(np.arctan2(np.diff(xy[:, 1]), np.diff(xy[:, 0])))
    mid_heading = heading[:-1] + wrap_deg(np.diff(heading)) / 2
    assert np.abs(wrap_deg(travel - mid_heading)).max() < 2.0


def test_hard_drives_near_the_sampling_limit() -> None:
    sim = Simulator(preset("hard"), seed=4, frames=2000)
    xy = np.array([[sim.truth(k).x_m, sim.truth(k).y_m] for k in range(2000)])
    per_frame_squares = np.linalg.norm(np.diff(xy, axis=0), axis=1) / sim.floor.square_size_m
    assert 0.4 < per_frame_squares.max() < 0.5


def test_truth_fields() -> None:
    sim = Simulator(preset("paper"), seed=0, frames=20)
    assert len(sim) == 20 and sim.fps == pytest.approx(25 / 3)
    pose = sim.truth(9)
    assert (
        pose.frame == 9 and pose.t == pytest.approx(9 * 0.12) and pose.status is PoseStatus.MEASURED
    )
    assert pose.square == sim.floor.square_of(np.array([pose.x_m, pose.y_m]))
    assert -180 < pose.theta_deg <= 180
    with pytest.raises(IndexError):
        sim.truth(20)
    truth_pose, crosshair_px, T_world_camera, camera = sim.render_truth(9)
    assert truth_pose == pose and crosshair_px.shape == (2,) and T_world_camera.shape == (4, 4)
    assert camera.size == (1920, 1200)


def test_trajectory_does_not_depend_on_the_number_of_frames() -> None:
    a, b = (
        Simulator(preset("paper"), seed=3, frames=10),
        Simulator(preset("paper"), seed=3, frames=500),
    )
    assert a.truth(7) == b.truth(7)
    assert a.truth(7) != Simulator(preset("paper"), seed=4, frames=10).truth(7)


# ------------------------------------------------------------------ frames
def test_frames_are_deterministic_and_order_free() -> None:
    cfg = small("paper")
    first = Simulator(cfg, seed=5, frames=10)
    later = first.render(6)
    again = Simulator(cfg, seed=5, frames=10)
    assert np.array_equal(first.render(3), again.render(3))
    assert np.array_equal(later, again.render(6))
    assert not np.array_equal(first.render(3), Simulator(cfg, seed=6, frames=10).render(3))


def test_render_from_threads_matches_sequential() -> None:
    sim = Simulator(small("hard"), seed=1, frames=6)
    expected = [sim.render(k) for k in range(4)]
    got: dict[int, np.ndarray] = {}

    def work(k: int) -> None:
        got[k] = sim.render(k)

    threads = [threading.Thread(target=work, args=(k,)) for k in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    for k in range(4):
        assert np.array_equal(got[k], expected[k])


def test_image_size_override() -> None:
    sim = Simulator(small("clean"), seed=0, frames=2)
    image = sim.render(1)
    assert image.shape == (300, 480, 3) and image.dtype == np.uint8
    assert sim.rig.camera.size == SMALL
    u, v = sim.rig.crosshair.expected_px
    assert 0 < u < SMALL[0] and 0 < v < SMALL[1]


def _gradient_energy(image: np.ndarray, centre: np.ndarray, half: int = 120) -> float:
    u, v = np.round(centre).astype(int)
    gray = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)[v - half : v + half, u - half : u + half].astype(
        np.float64
    )
    gx, gy = np.diff(gray, axis=1)[:-1], np.diff(gray, axis=0)[:, :-1]
    return float(np.mean(gx**2 + gy**2))


def test_exposure_blurs_the_floor_but_not_the_laser() -> None:
    sharp_cfg = dataclasses.replace(preset("clean"), laser=False, speed_min_mps=0.3)
    blurred_cfg = dataclasses.replace(sharp_cfg, exposure_s=preset("hard").exposure_s)
    sharp_sim, blurred_sim = (
        Simulator(sharp_cfg, seed=8, frames=10),
        Simulator(blurred_cfg, seed=8, frames=10),
    )
    centre = sharp_sim.render_truth(5).crosshair_px
    sharp, blurred = sharp_sim.render(5), blurred_sim.render(5)
    assert _gradient_energy(blurred, centre) < 0.8 * _gradient_energy(sharp, centre)
    # The laser rides with the camera: its lines stay as sharp as without motion.
    lit_sharp = Simulator(dataclasses.replace(sharp_cfg, laser=True), seed=8, frames=10).render(5)
    lit_blurred = Simulator(dataclasses.replace(blurred_cfg, laser=True), seed=8, frames=10).render(
        5
    )
    laser_sharp = lit_sharp[..., 1].astype(int) - sharp[..., 1]
    laser_blurred = lit_blurred[..., 1].astype(int) - blurred[..., 1]
    u, v = np.round(centre).astype(int)
    # Profile across the robot-x line (which runs up the image) a little above the centre.
    row_sharp, row_blurred = (
        laser_sharp[v - 40, u - 15 : u + 16],
        laser_blurred[v - 40, u - 15 : u + 16],
    )
    assert abs(int(np.argmax(row_sharp)) - int(np.argmax(row_blurred))) <= 1
    assert row_blurred.max() > 0.7 * row_sharp.max()


def test_sensor_noise_has_the_configured_strength() -> None:
    cfg = small("clean", laser=False)
    noisy_cfg = dataclasses.replace(cfg, read_noise_dn=2.0, shot_noise_dn=0.05)
    clean_image = Simulator(cfg, seed=2, frames=3).render(1).astype(np.float64)
    noisy_image = Simulator(noisy_cfg, seed=2, frames=3).render(1).astype(np.float64)
    for channel in range(3):
        signal = clean_image[..., channel]
        expected = np.sqrt(np.mean(2.0**2 + 0.05 * signal))
        measured = np.std(noisy_image[..., channel] - signal)
        assert measured == pytest.approx(expected, rel=0.1)


def test_vibration_moves_the_camera_only_in_realistic_presets() -> None:
    clean, paper = (
        Simulator(preset("clean"), seed=0, frames=30),
        Simulator(preset("paper"), seed=0, frames=30),
    )
    expected = np.array(paper.rig.crosshair.expected_px)
    assert all(np.allclose(clean.render_truth(k).crosshair_px, expected) for k in range(0, 30, 5))
    offsets = np.array(
        [np.linalg.norm(paper.render_truth(k).crosshair_px - expected) for k in range(30)]
    )
    assert 0.2 < offsets.max() < 15.0  # tenths of a degree: pixels, not tens of pixels
    heights = [paper.render_truth(k).T_world_camera[2, 3] for k in range(30)]
    assert 0.0005 < np.std(heights) < 0.003


def test_laser_off_means_a_virtual_crosshair_and_no_green_line() -> None:
    on = Simulator(small("clean"), seed=0, frames=2)
    off = Simulator(small("clean", laser=False), seed=0, frames=2)
    assert on.rig.crosshair.mode == "laser" and off.rig.crosshair.mode == "virtual"
    assert off.rig.crosshair.expected_px == on.rig.crosshair.expected_px
    green_on = on.render(0)[..., 1].astype(int) - off.render(0)[..., 1]
    assert green_on.max() > 60
    u, v = np.round(on.render_truth(0).crosshair_px).astype(int)
    assert green_on[v - 3 : v + 4, u - 3 : u + 4].max() == green_on.max()  # brightest at the centre


def test_laser_is_darker_and_cyan_on_blue_and_whitish_on_white() -> None:
    sim = Simulator(preset("clean"), seed=0, frames=3)
    on = sim.render(1).astype(float)
    off = (
        Simulator(dataclasses.replace(preset("clean"), laser=False), seed=0, frames=3)
        .render(1)
        .astype(float)
    )
    green = on[..., 1] - off[..., 1]
    u, v = sim.render_truth(1).crosshair_px
    vv, uu = np.mgrid[0 : on.shape[0], 0 : on.shape[1]]
    arms = np.hypot(uu - u, vv - v) > 20  # single lines, not the crossing
    blue, white = off[..., 2] < 100, off[..., 2] > 200  # the surface under each pixel (red channel)
    on_blue = arms & blue & (green > 0.8 * green[arms & blue].max())  # line cores
    on_white = arms & white & (on[..., 1] >= 254)  # green saturates on white
    assert on_blue.sum() > 30 and on_white.sum() > 30
    blue_core, white_core = on[on_blue].mean(axis=0), on[on_white].mean(axis=0)  # BGR
    assert blue_core.sum() < white_core.sum() - 150  # darker on blue
    assert blue_core[1] > blue_core[0] > blue_core[2] + 100  # cyan-green: hardly any red
    assert (
        white_core.min() > 228 and white_core[1] >= white_core[0] >= white_core[2]
    )  # whitish green


def test_hard_preset_has_occlusions() -> None:
    sim = Simulator(small("hard"), seed=0, frames=200)
    assert len(sim.objects) > 0 and len(sim.intruders) > 0
    event = sim.intruders[0]
    frame = int(np.ceil((event.start_s + event.duration_s / 2) * sim.fps))
    image = sim.render(frame)
    without = Simulator(small("hard", intruders_per_s=0.0), seed=0, frames=200).render(frame)
    darker = cv2.cvtColor(without, cv2.COLOR_BGR2GRAY).astype(int) - cv2.cvtColor(
        image, cv2.COLOR_BGR2GRAY
    )
    assert np.mean(darker > 60) > 0.01  # a dark intruder covers part of the view


def test_with_overrides_names_unknown_fields() -> None:
    from groundgazer.sim.presets import with_overrides

    assert with_overrides(preset("paper"), jpeg_quality=None).jpeg_quality is None
    with pytest.raises(SimConfigError, match="jpeg_qualty"):
        with_overrides(preset("paper"), jpeg_qualty=80)
