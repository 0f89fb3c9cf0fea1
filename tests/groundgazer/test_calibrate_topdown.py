"""Top-down calibration from one simulated frame at heading 90 deg."""

from __future__ import annotations

from dataclasses import replace
from functools import lru_cache
from pathlib import Path

import cv2
import numpy as np
import pytest

from groundgazer.calibrate.topdown import calibrate_topdown, calibrate_topdown_frames
from groundgazer.calibrate.topdown_frames import MAX_SIGMA, camera_over_floor
from groundgazer.cli import main
from groundgazer.errors import CalibrationError
from groundgazer.floor import save_floor
from groundgazer.geometry import apply_homography, wrap_deg
from groundgazer.localize import Localizer
from groundgazer.rig import Rig, load_rig, save_rig
from groundgazer.sim import Simulator, StandStill, pinhole_rig, preset


@lru_cache(maxsize=4)
def standing(x: float = 1.43, y: float = 1.27, laser: bool = True) -> Simulator:
    sim = Simulator(replace(preset("clean"), laser=laser), seed=0, frames=1)
    sim.trajectory = StandStill(x, y, 90.0)
    return sim


@lru_cache(maxsize=4)
def standing_frame(x: float = 1.43, y: float = 1.27, laser: bool = True) -> np.ndarray:
    return standing(x, y, laser).render(0)


def window_error_mm(calibrated: Rig, true: Rig, *, half_m: float = 0.33) -> float:
    """Max distance (mm) between where both rigs put robot points over a +-2 square window."""
    g = np.linspace(-half_m, half_m, 9)
    robot = np.array([(a, b) for a in g for b in g])
    normalized = apply_homography(true.topdown.H_normalized_robot, robot)
    back = apply_homography(calibrated.topdown.H_robot_normalized, normalized)
    return float(np.abs(back - robot).max() * 1000)


def test_calibrated_homography_matches_the_true_one() -> None:
    sim = standing()
    result = calibrate_topdown(standing_frame(), Rig(camera=sim.rig.camera), sim.floor)
    assert window_error_mm(result.rig, sim.rig) < 0.2
    assert (
        np.linalg.norm(np.asarray(result.rig.crosshair.expected_px) - sim.rig.crosshair.expected_px)
        < 0.1
    )
    assert result.rig.crosshair.mode == "laser"
    assert result.forward_from == "marker"
    arms = result.rig.extra["laser"]
    assert abs(arms["x_arm_deg"]) < 0.05 and abs(arms["y_arm_deg"] - 90) < 0.05
    assert len(result.corners_px) >= 10


def test_hand_given_corners_work_too() -> None:
    sim = standing()
    truth = sim.render_truth(0)
    i, j = sim.floor.square_of(np.array([1.43, 1.27]))
    corners = truth.project_world(sim.floor.square_corners_m(i, j)) + np.array(
        [[2.0, -1.5], [-1.0, 2.5], [1.5, 1.0], [-2.0, -2.0]]
    )
    result = calibrate_topdown(
        standing_frame(), Rig(camera=sim.rig.camera), sim.floor, corners_px=corners[::-1]
    )
    assert window_error_mm(result.rig, sim.rig) < 0.2


def test_virtual_crosshair_calibration() -> None:
    sim = standing(laser=False)
    point = sim.rig.crosshair.expected_px
    result = calibrate_topdown(
        standing_frame(laser=False), Rig(camera=sim.rig.camera), sim.floor, virtual_px=point
    )
    assert result.rig.crosshair.mode == "virtual"
    assert tuple(result.rig.crosshair.expected_px) == pytest.approx(point)
    assert window_error_mm(result.rig, sim.rig) < 0.2


def test_localizing_with_the_calibrated_rig_is_as_accurate_as_with_the_true_rig() -> None:
    calibrated = calibrate_topdown(
        standing_frame(), Rig(camera=standing().rig.camera), standing().floor
    ).rig
    sim = Simulator(replace(preset("paper"), supersampling=2), seed=6, frames=20)
    errors = {}
    for name, rig in (("true", sim.rig), ("calibrated", calibrated)):
        localizer = Localizer(rig, sim.floor)
        for k in range(4):
            localizer.process(sim.render(k), t=k / sim.fps, frame=k)
        e = []
        for pose in localizer.revised_poses():
            truth = sim.truth(pose.frame)
            e.append(
                [
                    np.hypot(pose.x_m - truth.x_m, pose.y_m - truth.y_m) * 1000,
                    abs(wrap_deg(pose.theta_deg - truth.theta_deg)),
                ]
            )
        errors[name] = np.array(e)
    assert errors["calibrated"][:, 0].mean() < 0.3 and errors["calibrated"][:, 1].mean() < 0.1
    assert errors["calibrated"][:, 0].mean() < errors["true"][:, 0].mean() + 0.05
    assert errors["calibrated"][:, 1].mean() < errors["true"][:, 1].mean() + 0.02


def test_no_laser_in_view_is_a_one_line_error() -> None:
    sim = standing(laser=False)
    with pytest.raises(CalibrationError, match="--virtual"):
        calibrate_topdown(standing_frame(laser=False), Rig(camera=sim.rig.camera), sim.floor)


def test_calibrate_topdown_command_keeps_other_sections(
    tmp_path: Path, capsys: pytest.CaptureFixture
) -> None:
    sim = standing()
    image = tmp_path / "heading90.png"
    cv2.imwrite(str(image), standing_frame())
    rig_path, floor_path = tmp_path / "rig.yaml", tmp_path / "floor.yaml"
    save_rig(Rig(camera=sim.rig.camera, extra={"lever_arms": {"uwb": [0.1, 0.0, 0.2]}}), rig_path)
    save_floor(sim.floor, floor_path)
    out = tmp_path / "calibrated.yaml"
    assert (
        main(
            [
                "calibrate",
                "topdown",
                str(image),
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
    assert "wrote" in capsys.readouterr().out
    written = load_rig(out)
    assert written.extra["lever_arms"] == {"uwb": [0.1, 0.0, 0.2]}
    assert window_error_mm(written, sim.rig) < 0.2
    code = main(
        [
            "calibrate",
            "topdown",
            str(image),
            "--rig",
            str(rig_path),
            "--floor",
            str(floor_path),
            "-o",
            str(out),
            "--corners",
            "1,2,3",
        ]
    )
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1 and "--corners" in err


def test_a_bowed_laser_is_measured_and_taken_out_of_every_frame() -> None:
    """A laser whose arms bow (0.35 / 0.30 mm sagitta over 300 mm, as lab lasers do): calibrate
    topdown measures each arm's bow, and the localizer then measures the crosshair as exactly as
    with a straight laser; without the bow it is off by about a third of the sagitta."""
    bowed = replace(preset("clean"), laser_sagitta_m=(0.00035, -0.0003))
    sim = Simulator(bowed, seed=0, frames=1)
    sim.trajectory = StandStill(1.43, 1.27, 90.0)
    frame = sim.render(0)
    true_bows = bowed.laser_curvature_per_m
    result = calibrate_topdown(frame, Rig(camera=sim.rig.camera), sim.floor)
    laser = result.rig.extra["laser"]
    assert abs(laser["x_arm_curvature_per_m"] - true_bows[0]) < 0.008
    assert abs(laser["y_arm_curvature_per_m"] - true_bows[1]) < 0.008

    truth = sim.truth(0)

    def error_mm(rig: Rig) -> float:
        pose = Localizer(rig, sim.floor).process(frame, t=0.0, frame=0).pose
        return float(np.hypot(pose.x_m - truth.x_m, pose.y_m - truth.y_m) * 1000)

    straight = replace(
        sim.rig,
        extra={**sim.rig.extra, "laser": {"x_arm_deg": 0.0, "y_arm_deg": 90.0}},
    )
    assert error_mm(sim.rig) < 0.03
    assert error_mm(straight) > 0.06


# ------------------------------------------------------------------ the `real` preset
REAL_RIGS = {
    "fisheye": {},
    "pinhole": pinhole_rig(),
}


@lru_cache(maxsize=2)
def real_standing(lens: str) -> tuple[Simulator, np.ndarray]:
    """A still frame of the `real` preset (glare beside the crosshair, the robot's shadow
    behind it, markers, wavy mat, print errors, bowed and skewed laser) at heading 90 deg."""
    sim = Simulator(replace(preset("real"), **REAL_RIGS[lens]), seed=0, frames=1)
    sim.trajectory = StandStill(2.8772, 2.2430, 90.0)
    return sim, sim.render(0)


@pytest.mark.parametrize("lens", list(REAL_RIGS))
def test_real_preset_still_frame_calibrates(lens: str) -> None:
    sim, frame = real_standing(lens)
    result = calibrate_topdown(frame, Rig(camera=sim.rig.camera), sim.floor)
    height_m, tilt_deg = sim.render_truth(0).camera_over_robot()
    assert abs(result.camera_height_m - height_m) < 0.002
    assert abs(result.camera_tilt_deg - tilt_deg) < 0.3
    truth = sim.render_truth(0).crosshair_px
    assert np.linalg.norm(np.asarray(result.rig.crosshair.expected_px) - truth) < 0.5
    laser, true_laser = result.rig.extra["laser"], sim.rig.extra["laser"]
    assert abs(laser["x_arm_deg"] - true_laser["x_arm_deg"]) < 0.1
    # the y arm, seen across a wavy mat from behind, is off by up to 0.6 deg at some spots
    # and no fit residual shows it: one frame does not write it, and says so
    # and no fit residual shows it: one frame writes it (the rig had none) with a note
    y_arm = result.measured["y_arm_deg"]
    assert abs(laser["y_arm_deg"] - true_laser["y_arm_deg"]) < 3 * y_arm.sigma
    if y_arm.sigma > MAX_SIGMA["y_arm_deg"]:
        assert any("y arm direction is uncertain" in n and "more frames" in n for n in result.notes)
    for q, m in result.measured.items():
        assert m.sigma > 0, q


@lru_cache(maxsize=8)
def real_still(
    lens: str, x: float, y: float, x_arm_deg: float = 0.2, heading_deg: float = 90.0
) -> tuple[Simulator, np.ndarray]:
    """A still frame of `real` at (x, y), heading 90 deg unless told; ``x_arm_deg``: the
    laser's x arm (0.2 is `real`'s own; another value is another rig's laser)."""
    config = replace(preset("real"), **REAL_RIGS[lens], laser_arm_deg=(x_arm_deg, 90.7))
    sim = Simulator(config, seed=0, frames=1)
    sim.trajectory = StandStill(x, y, heading_deg)
    return sim, sim.render(0)


# three spots of bench/topdown_spots.py (numpy.random.default_rng(0)) where one frame each
# calibrates; their y arm errors are -0.12, -0.02 and +0.16 deg
SPOTS = ((2.3826, 1.0856), (0.7154, 0.6302), (2.8772, 2.2430))


def test_several_real_frames_combine_within_their_uncertainties() -> None:
    stills = [real_still("fisheye", x, y) for x, y in SPOTS]
    sim = stills[0][0]
    result = calibrate_topdown_frames(
        [frame for _, frame in stills],
        Rig(camera=sim.rig.camera),
        sim.floor,
        names=["a.png", "b.png", "c.png"],
    )
    assert result.used == (True, True, True)
    height_m, tilt_deg = camera_over_floor(sim.rig.require_topdown().H_robot_normalized)
    assert abs(result.camera_height_m - height_m) < 0.001
    assert abs(result.camera_tilt_deg - tilt_deg) < 0.3
    laser, true_laser = result.rig.extra["laser"], sim.rig.extra["laser"]
    assert abs(laser["x_arm_deg"] - true_laser["x_arm_deg"]) < 0.05
    assert abs(laser["x_arm_curvature_per_m"] - true_laser["x_arm_curvature_per_m"]) < 0.012
    # each frame's homography is ~5-6 mm off the mount's at +-0.33 m (vibration, the mat)
    singles_mm = [window_error_mm(f.rig, sim.rig) for f in result.frames if f is not None]
    assert window_error_mm(result.rig, sim.rig) <= max(singles_mm)
    truth = {
        "height_mm": 1000 * height_m,
        "tilt_deg": tilt_deg,
        "x_arm_deg": true_laser["x_arm_deg"],
        "y_arm_deg": true_laser["y_arm_deg"],
    }
    for q, value in truth.items():  # what is combined is within 3 sigma of the truth
        m = result.measured[q]
        assert abs(m.value - value) < 3 * m.sigma, q
    # combining shrinks the x arm's uncertainty below every single frame's
    singles = [f.measured["x_arm_deg"].sigma for f in result.frames if f is not None]
    assert result.measured["x_arm_deg"].sigma < min(singles)


def test_a_frame_of_another_rig_is_named_and_left_out() -> None:
    stills = [real_still("fisheye", x, y) for x, y in SPOTS]
    _, other = real_still("fisheye", 2.1224, 2.2829, x_arm_deg=1.2)  # the x arm 1 deg turned
    sim = stills[0][0]
    result = calibrate_topdown_frames(
        [stills[0][1], other, stills[1][1], stills[2][1]],
        Rig(camera=sim.rig.camera),
        sim.floor,
        names=["a.png", "other.png", "b.png", "c.png"],
    )
    assert result.used == (True, False, True, True)
    (note,) = [n for n in result.notes if "left out" in n]
    assert note.startswith("other.png left out") and "x arm direction" in note
    assert abs(result.rig.extra["laser"]["x_arm_deg"] - 0.2) < 0.05


def test_a_frame_not_at_heading_90_is_named_and_left_out() -> None:
    stills = [real_still("pinhole", x, y) for x, y in ((2.3826, 1.0856), (2.8772, 2.2430))]
    stills.append(real_still("pinhole", 2.1224, 2.2829))
    _, turned = real_still("pinhole", 2.8772, 2.2430, heading_deg=91.5)
    sim = stills[0][0]
    result = calibrate_topdown_frames(
        [turned, *(frame for _, frame in stills)],
        Rig(camera=sim.rig.camera),
        sim.floor,
        names=["turned.png", "a.png", "b.png", "c.png"],
    )
    assert result.used == (False, True, True, True)
    (note,) = [n for n in result.notes if "left out" in n]
    assert note.startswith("turned.png left out") and "heading 90" in note


def test_two_frames_that_disagree_are_refused() -> None:
    sim, good = real_still("fisheye", *SPOTS[0])
    _, other = real_still("fisheye", 2.1224, 2.2829, x_arm_deg=1.2)
    with pytest.raises(CalibrationError) as info:
        calibrate_topdown_frames(
            [good, other], Rig(camera=sim.rig.camera), sim.floor, names=["a.png", "other.png"]
        )
    message = str(info.value)
    assert len(message.splitlines()) == 1
    assert "a.png and other.png disagree" in message and "third frame" in message


def test_a_floor_clipped_by_glare_is_refused_with_the_cause() -> None:
    sim = standing()
    frame = standing_frame().copy()
    h, w = frame.shape[:2]
    # a lamp's reflection over the middle of the view: the floor clips, the laser still shows
    bgr = frame.astype(np.int32)
    floor = bgr[..., 1] - np.maximum(bgr[..., 0], bgr[..., 2]) < 30
    middle = np.zeros(floor.shape, dtype=bool)
    middle[h // 4 : 3 * h // 4, w // 4 : 3 * w // 4] = True
    frame[floor & middle] = 255
    with pytest.raises(CalibrationError) as info:
        calibrate_topdown(frame, Rig(camera=sim.rig.camera), sim.floor)
    message = str(info.value)
    assert len(message.splitlines()) == 1
    assert "glare" in message and "another spot" in message


@pytest.mark.slow
@pytest.mark.parametrize("lens", list(REAL_RIGS))
def test_a_real_drive_scores_with_the_calibrated_rig_as_with_the_true_one(lens: str) -> None:
    """The `real` drive (40 frames) localized with the rig calibrated from a still frame of
    the same preset scores within 0.05 mm MAE of the sim's true rig, with no more wrong
    squares (the drive's ``motion`` section, which calibration does not write, is the sim's)."""
    still, frame = real_standing(lens)
    calibrated = calibrate_topdown(frame, Rig(camera=still.rig.camera), still.floor).rig
    sim = Simulator(replace(preset("real"), **REAL_RIGS[lens]), seed=0, frames=40)
    frames = [sim.render(k) for k in range(40)]
    rigs = {
        "true": sim.rig,
        "calibrated": replace(
            calibrated, extra={**calibrated.extra, "motion": sim.rig.extra["motion"]}
        ),
    }
    score = {}
    for name, rig in rigs.items():
        localizer = Localizer(rig, sim.floor)
        for k, image in enumerate(frames):
            localizer.process(image, t=k / sim.fps, frame=k)
        errors, wrong = [], 0
        for pose in localizer.revised_poses():
            if not pose.has_pose:
                continue
            truth = sim.truth(pose.frame)
            errors.append(np.hypot(pose.x_m - truth.x_m, pose.y_m - truth.y_m) * 1000)
            wrong += pose.square != truth.square
        score[name] = (float(np.mean(errors)), len(errors), wrong)
    assert score["calibrated"][1] >= score["true"][1]
    assert score["calibrated"][0] < score["true"][0] + 0.05
    assert score["calibrated"][2] <= score["true"][2]


def _cli_files(tmp_path: Path) -> tuple[Path, Path, list[Path]]:
    """rig.yaml (intrinsics only), floor.yaml and two clean frames at heading 90 deg."""
    sim = standing()
    rig_path, floor_path = tmp_path / "rig.yaml", tmp_path / "floor.yaml"
    save_rig(Rig(camera=sim.rig.camera), rig_path)
    save_floor(sim.floor, floor_path)
    images = []
    for name, (x, y) in (("a.png", (1.43, 1.27)), ("b.png", (2.11, 1.61))):
        path = tmp_path / name
        cv2.imwrite(str(path), standing_frame(x, y))
        images.append(path)
    return rig_path, floor_path, images


def _topdown(*args: object) -> int:
    return main(["calibrate", "topdown", *(str(a) for a in args)])


def test_calibrate_topdown_command_with_several_frames(
    tmp_path: Path, capsys: pytest.CaptureFixture
) -> None:
    rig_path, floor_path, images = _cli_files(tmp_path)
    out = tmp_path / "calibrated.yaml"
    assert _topdown(*images, "--rig", rig_path, "--floor", floor_path, "-o", out) == 0
    printed = capsys.readouterr().out
    assert printed.startswith(f"wrote {out}: from 2 of 2 frames")
    assert "+-" in printed.splitlines()[0]
    assert window_error_mm(load_rig(out), standing().rig) < 0.3
    # the single-frame form prints as it always did
    assert _topdown(images[0], "--rig", rig_path, "--floor", floor_path, "-o", out) == 0
    first = capsys.readouterr().out.splitlines()[0]
    assert first.startswith(f"wrote {out}: crosshair at (") and "forward from marker" in first


@pytest.mark.parametrize("bad", ["missing", "garbage"])
def test_bad_image_among_several_is_a_one_line_error(
    tmp_path: Path, capsys: pytest.CaptureFixture, bad: str
) -> None:
    rig_path, floor_path, images = _cli_files(tmp_path)
    broken = tmp_path / f"{bad}.png"
    if bad == "garbage":
        broken.write_bytes(b"not an image at all")
    out = tmp_path / "calibrated.yaml"
    code = _topdown(
        images[0], broken, images[1], "--rig", rig_path, "--floor", floor_path, "-o", out
    )
    err = capsys.readouterr().err.strip()
    assert code != 0 and len(err.splitlines()) == 1
    assert str(broken) in err
    assert not out.exists()


def test_corners_with_several_frames_is_refused(
    tmp_path: Path, capsys: pytest.CaptureFixture
) -> None:
    rig_path, floor_path, images = _cli_files(tmp_path)
    corners = ",".join(["1"] * 8)
    code = _topdown(
        *images,
        "--rig",
        rig_path,
        "--floor",
        floor_path,
        "-o",
        tmp_path / "o.yaml",
        "--corners",
        corners,
    )
    err = capsys.readouterr().err.strip()
    assert code != 0 and len(err.splitlines()) == 1 and "--corners" in err
