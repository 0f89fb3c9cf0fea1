"""The tracker never guesses a square: drives with dropped frames, gaps, restarts and markers.

The tracker sees no pixels, so these tests feed it what a perfect measurement of the true pose
gives (the crosshair in its own lattice, modulo one square and a quarter turn, plus noise) and
a marker lookup that answers with the true alignment where a marker is in view.  Thousands of
gap patterns then take well under a second; ``test_localize_tracking.py`` runs the same
situations on rendered frames.
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np
import pytest

from groundgazer.floor import FloorMap, default_floor
from groundgazer.geometry import wrap_deg
from groundgazer.localize.identity import GridAlignment, Observation
from groundgazer.localize.motion import MotionHistory, MotionLimits, TrackPoint
from groundgazer.localize.tracking import AMBIGUOUS, Tracker
from groundgazer.poses import PoseStatus
from groundgazer.sim import Simulator, preset

FLOOR = default_floor()
S = FLOOR.square_size_m
QUARTER = np.array([[[1, 0], [0, 1]], [[0, -1], [1, 0]], [[-1, 0], [0, -1]], [[0, 1], [-1, 0]]])
DEMO_LAP = [0, 11, 13, 15, 16, 18, 19, 21, 22, 23, 24, 25, 26, 27, 28, 29, 31, 32, 33, 34, 36, 37,
            38, 39, 40, 42, 44, 45, 46, 47, 48, 49, 51, 52, 53, 55, 56, 57, 58, 59, 60]  # fmt: skip


def observe(
    x: float, y: float, theta: float, floor: FloorMap, rng: np.random.Generator, noise_m: float
) -> tuple[Observation, GridAlignment]:
    """What the lattice stage measures of a true pose, and the alignment that is right for it."""
    turns = int(np.round(theta / 90.0)) % 4
    R = QUARTER[turns]
    raw = R.T @ (np.array([x, y]) / floor.square_size_m)
    cell = np.floor(raw)
    centre = raw - cell + rng.normal(0.0, noise_m / floor.square_size_m, 2)
    i, j = floor.square_of(np.array([x, y]))
    observation = Observation(
        centre,
        float(wrap_deg(theta - 90.0 * turns)) + rng.normal(0.0, 0.005),
        floor.square_color(i, j) == "blue",
    )
    offset = R @ cell
    return observation, GridAlignment(turns, (int(offset[0]), int(offset[1])))


def run(
    poses: list[tuple[float, float, float, float]],
    *,
    marker_visible,
    limits: MotionLimits | None = None,
    seed: int = 0,
    noise_m: float = 0.00005,
) -> list[dict]:
    """Feed (t, x, y, theta) poses to a fresh tracker; returns one record per pose."""
    rng = np.random.default_rng(seed)
    tracker = Tracker(FLOOR, limits or MotionLimits(), marker_every=10)
    out = []
    for k, (t, x, y, theta) in enumerate(poses):
        observation, truth = observe(x, y, theta, FLOOR, rng, noise_m)
        placed = tracker.update(
            k,
            t,
            observation,
            sigma_m=noise_m,
            sigma_deg=0.01,
            find_marker=lambda truth=truth, k=k: truth if marker_visible(k) else None,
        )
        out.append(
            {
                "placed": placed,
                "error_m": float(np.hypot(*(placed.xy_m - (x, y)))),
                "theta_error": abs(float(wrap_deg(placed.theta_deg - theta))),
            }
        )
    return out


def assert_never_confidently_wrong(records: list[dict]) -> None:
    for k, r in enumerate(records):
        if r["placed"].anchored:
            assert r["error_m"] < 0.002 and r["theta_error"] < 0.5, (k, r)


def sim_drive(name: str, seed: int, frames: int) -> list[tuple[float, float, float, float]]:
    sim = Simulator(preset(name), seed=seed, frames=frames)
    return [(p.t, p.x_m, p.y_m, p.theta_deg) for p in (sim.truth(k) for k in range(frames))]


@lru_cache(maxsize=8)
def sim_limits(name: str, seed: int) -> MotionLimits:
    """What the simulated robot declares in its rig (its drive's maxima with a margin)."""
    return MotionLimits.from_rig(Simulator(preset(name), seed=seed, frames=1).rig)


def test_the_demo_lap_with_its_dropped_frames_stays_on_the_floor() -> None:
    """The issue's reproduction: the frames the demo's second lap processed on a busy machine."""
    drive = sim_drive("paper", 0, 61)
    poses = [drive[k] for k in DEMO_LAP]
    # markers in view on every second frame (the paper floor has one every two squares)
    for limits in (sim_limits("paper", 0), MotionLimits()):
        records = run(poses, marker_visible=lambda k: k % 2 == 0, limits=limits)
        assert_never_confidently_wrong(records)
        assert sum(r["placed"].anchored for r in records) >= 0.9 * len(records)


@pytest.mark.parametrize("name", ["paper", "hard"])
def test_random_gaps_up_to_1_5_s_never_give_a_wrong_anchored_pose(name: str) -> None:
    drive = sim_drive(name, 3, 1200)
    rng = np.random.default_rng(7)
    for trial in range(12):
        keep, k = [], int(rng.integers(0, 50))
        while k < len(drive):
            keep.append(k)
            k += int(rng.integers(1, 13))  # gaps of 0 to 11 dropped frames: up to 1.44 s
        poses = [drive[i] for i in keep]
        seen = rng.uniform(0.0, 0.6)  # markers in view in 0-60 % of the frames
        visible = set(np.flatnonzero(rng.uniform(size=len(poses)) < seen).tolist())
        limits = sim_limits(name, 3) if trial % 2 else MotionLimits()
        records = run(poses, marker_visible=visible.__contains__, seed=trial, limits=limits)
        assert_never_confidently_wrong(records)


def test_without_markers_a_gap_starts_a_relative_segment_instead_of_guessing() -> None:
    drive = sim_drive("hard", 1, 200)
    poses = drive[:20] + drive[32:60]  # 1.44 s gap at 0.15-0.66 m/s
    records = run(poses, marker_visible=lambda k: k == 0)
    assert all(r["placed"].anchored for r in records[:20])
    after = records[20]["placed"]
    assert not after.anchored and after.reason == AMBIGUOUS
    # the relative segment is tracked exactly: its poses keep their distances
    rel = np.array([r["placed"].xy_m for r in records[20:]])
    true = np.array([p[1:3] for p in poses[20:]])
    assert np.allclose(
        np.linalg.norm(rel - rel[0], axis=1), np.linalg.norm(true - true[0], axis=1), atol=5e-4
    )
    assert not any(r["placed"].anchored for r in records[20:])


def test_a_marker_anchors_the_relative_segment_with_the_correction_for_its_poses() -> None:
    drive = sim_drive("paper", 2, 120)
    poses = drive[:10] + drive[25:60]
    records = run(poses, marker_visible=lambda k: k == 0 or k == 20)
    first_relative = records[10]["placed"]
    assert not first_relative.anchored
    anchoring = records[20]["placed"]
    assert anchoring.status == PoseStatus.MEASURED and anchoring.anchored
    assert anchoring.from_frame == 10 and anchoring.correction is not None
    # the correction moves the earlier relative poses onto the truth
    for r, (_, x, y, _) in zip(records[10:20], poses[10:20], strict=True):
        world = anchoring.correction.apply(r["placed"].xy_m[None])[0]
        assert np.hypot(world[0] - x, world[1] - y) < 0.001
    assert_never_confidently_wrong(records)


def test_a_restart_followed_by_a_long_gap() -> None:
    """A new localizer (the drive looped) that sees one frame, then nothing for 1.3 s."""
    drive = sim_drive("paper", 0, 240)
    poses = [drive[0]] + drive[11:40]
    records = run(poses, marker_visible=lambda k: k >= 3 and k % 5 == 0)
    assert_never_confidently_wrong(records)
    assert records[-1]["placed"].anchored


def test_a_marker_contradicting_the_track_restarts_the_motion_history() -> None:
    """A marker correction mid-drive must not feed a velocity computed across the jump."""
    drive = sim_drive("paper", 4, 80)
    rng = np.random.default_rng(1)
    tracker = Tracker(FLOOR, MotionLimits(), marker_every=1)  # the lookup runs every frame
    for k, (t, x, y, theta) in enumerate(drive):
        observation, truth = observe(x, y, theta, FLOOR, rng, 5e-5)
        marker = None
        if k == 0 or k == 30:
            marker = truth
        elif k == 12:  # a marker that names a square two columns off (same colour) ...
            marker = GridAlignment(truth.quarter_turns, (truth.offset[0] + 2, truth.offset[1]))
        placed = tracker.update(
            k, t, observation, sigma_m=5e-5, sigma_deg=0.01, find_marker=lambda m=marker: m
        )
        error = np.hypot(placed.xy_m[0] - x, placed.xy_m[1] - y)
        if k in (12, 30):
            assert placed.events, "a marker that contradicts the track is reported"
        if 12 <= k < 30:  # ... is believed (the track follows it consistently) ...
            assert placed.anchored and abs(error - 2 * S) < 0.001
        if k >= 30:  # ... until the right one: no velocity across the correction
            assert placed.anchored and error < 0.001, k


def bang_bang_drive(limits: MotionLimits, seed: int, seconds: float, fps: float):
    """A drive that uses the whole envelope: acceleration and turn acceleration switch between
    +-limit every few tenths of a second (the worst case the bound must hold for); near the
    floor's edges it turns towards the centre, as hard as it may."""
    rng = np.random.default_rng(seed)
    dt = 1.0 / 500.0
    width, height = FLOOR.size_m
    x, y = width / 2, height / 2
    theta, speed, omega = float(rng.uniform(-180, 180)), 0.3, 0.0
    a = alpha = 0.0
    out, next_switch, next_frame, t = [], 0.0, 0.0, 0.0
    while t < seconds:
        if t >= next_switch:
            a = float(rng.choice([-1, 1])) * limits.max_accel_mps2
            alpha = float(rng.choice([-1, 1])) * limits.max_turn_accel_dps2
            next_switch = t + rng.uniform(0.1, 0.5)
        if not (1.0 < x < width - 1.0 and 0.9 < y < height - 0.9):
            home = math.degrees(math.atan2(height / 2 - y, width / 2 - x))
            wanted = np.sign(wrap_deg(home - theta)) * limits.max_turn_rate_dps
            alpha = float(np.sign(wanted - omega)) * limits.max_turn_accel_dps2
            a = -limits.max_accel_mps2 if speed > 0.4 else 0.0
        if t >= next_frame:
            out.append((t, x, y, float(wrap_deg(theta))))
            next_frame += 1.0 / fps
        speed = float(np.clip(speed + a * dt, 0.05, limits.max_speed_mps))
        omega = float(
            np.clip(omega + alpha * dt, -limits.max_turn_rate_dps, limits.max_turn_rate_dps)
        )
        theta += omega * dt
        x += speed * math.cos(math.radians(theta)) * dt
        y += speed * math.sin(math.radians(theta)) * dt
        t += dt
    return [p for p in out if 0.2 < p[1] < width - 0.2 and 0.2 < p[2] < height - 0.2]


@pytest.mark.parametrize("seed", range(6))
def test_the_bound_holds_for_a_robot_at_its_limits(seed: int) -> None:
    """Dropped frames on a drive at full acceleration and turn acceleration: never a wrong square."""
    limits = MotionLimits(
        max_speed_mps=1.0, max_accel_mps2=1.5, max_turn_rate_dps=120.0, max_turn_accel_dps2=300.0
    )
    drive = bang_bang_drive(limits, seed, 40.0, 8.33)
    rng = np.random.default_rng(seed)
    poses = [p for p in drive if rng.uniform() > 0.3]
    records = run(poses, marker_visible=lambda k: k % 17 == 0, limits=limits, seed=seed)
    assert_never_confidently_wrong(records)


def test_prediction_bound_and_sigma_from_a_constant_twist() -> None:
    """A robot on a circle at constant speed: the twist model predicts it exactly."""
    history = MotionHistory(MotionLimits())
    radius, omega = 0.5, 60.0  # m, deg/s

    def pose(t: float) -> tuple[np.ndarray, float]:
        a = math.radians(omega * t)
        return np.array([radius * math.sin(a), radius * (1 - math.cos(a))]), omega * t

    for t in (0.0, 0.12):
        xy, theta = pose(t)
        history.add(TrackPoint(t, xy, theta, 5e-5, 0.01))
    prediction = history.predict(0.6)
    assert prediction is not None and prediction.velocity_known
    xy, theta = pose(0.6)
    assert np.hypot(*(prediction.xy_m - xy)) < 1e-4
    assert abs(prediction.theta_deg - theta) < 0.05
    assert prediction.sigma_m < prediction.reach_m
    # without a velocity, the bound is top speed times the time since the last pose
    single = MotionHistory(MotionLimits(max_speed_mps=1.0))
    single.add(TrackPoint(0.0, np.zeros(2), 0.0, 5e-5, 0.01))
    alone = single.predict(0.5)
    assert alone is not None and not alone.velocity_known
    assert alone.reach_m == pytest.approx(0.5, abs=1e-3)


def test_motion_limits_from_the_rig_section() -> None:
    sim = Simulator(preset("clean"), seed=0, frames=1)
    rig = sim.rig
    rig.extra["motion"] = {"max_speed_mps": 0.5}
    limits = MotionLimits.from_rig(rig)
    assert limits.max_speed_mps == 0.5 and limits.max_accel_mps2 == MotionLimits().max_accel_mps2
    rig.extra["motion"] = {"max_sped_mps": 0.5}
    with pytest.raises(ValueError, match="max_sped_mps"):
        MotionLimits.from_rig(rig)
    rig.extra["motion"] = {"max_speed_mps": -1}
    with pytest.raises(ValueError, match="positive"):
        MotionLimits.from_rig(rig)
