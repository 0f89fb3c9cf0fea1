"""Assisted sub-pixel labelling: clicks refined to X-corners and to the laser lines' crossing.

Synthetic images with a known sub-pixel truth (drawn here) for the exact behaviour, and
frames of the simulator's ``paper`` preset (noise, blur, Bayer, JPEG, speckle) for the
accuracy a person gets.  The labeler must never lean on the localizer: an ``ast`` scan of
``labeler/`` checks that nothing there imports ``groundgazer.localize``.
"""

from __future__ import annotations

import ast
from functools import cache
from pathlib import Path

import cv2
import numpy as np
import pytest

from groundgazer.geometry import wrap_deg
from groundgazer.sim import Simulator, preset
from groundgazer.sim.presets import with_overrides
from labeler import label_jacobian, label_pose
from labeler.label import propagate_uncertainty
from labeler.refine import refine_corner, refine_crosshair, refine_point
from labeler.synthetic import noisy_clicks, true_clicks

PROJECT_ROOT = Path(__file__).resolve().parents[2]
BLUE, WHITE = (190, 92, 47), (230, 230, 230)  # BGR, like the simulator's floor


def chessboard_corner(center: tuple[float, float], *, angle_deg: float = 20.0, size: int = 64):
    """A BGR image of an X-corner (blue/white quadrants) at sub-pixel ``center``, area-sampled
    (8x supersampling), slightly blurred and noisy."""
    factor = 8
    big = size * factor
    ys, xs = np.mgrid[0:big, 0:big]
    # pixel (u, v) covers [u - 0.5, u + 0.5]: supersample centres
    u = (xs + 0.5) / factor - 0.5 - center[0]
    v = (ys + 0.5) / factor - 0.5 - center[1]
    a = np.deg2rad(angle_deg)
    along, across = u * np.cos(a) + v * np.sin(a), -u * np.sin(a) + v * np.cos(a)
    white = (along > 0) == (across > 0)
    image = np.where(white[..., None], np.array(WHITE, float), np.array(BLUE, float))
    image = cv2.resize(image, (size, size), interpolation=cv2.INTER_AREA)
    image = cv2.GaussianBlur(image, (0, 0), 0.7)
    image += np.random.default_rng(1).normal(0.0, 2.0, image.shape)
    return np.clip(image, 0, 255).astype(np.uint8)


def laser_cross(
    center: tuple[float, float], *, angle_deg: float = 8.0, size: int = 160, lines: int = 2
):
    """A BGR image of a green laser cross (two Gaussian lines, sigma 1.5 px) on blue at ``center``
    (``lines=1``: only the first line)."""
    ys, xs = np.mgrid[0:size, 0:size].astype(np.float64)
    u, v = xs - center[0], ys - center[1]
    a = np.deg2rad(angle_deg)
    along, across = u * np.cos(a) + v * np.sin(a), -u * np.sin(a) + v * np.cos(a)
    light = np.exp(-(across**2) / (2 * 1.5**2)) + (lines > 1) * np.exp(-(along**2) / (2 * 1.5**2))
    image = np.array(BLUE, float) + np.minimum(light, 1.2)[..., None] * np.array(
        [40.0, 140.0, 20.0]
    )
    image += np.random.default_rng(2).normal(0.0, 2.0, image.shape)
    return np.clip(image, 0, 255).astype(np.uint8)


@pytest.mark.parametrize("center", [(31.0, 32.0), (31.37, 32.81), (32.5, 30.25)])
def test_a_click_near_an_x_corner_lands_on_its_saddle_point(center):
    image = chessboard_corner(center)
    result = refine_corner(image, np.array(center) + [2.2, -1.7])
    assert result.ok, result.reason
    assert np.hypot(*(result.refined_px - center)) < 0.05
    assert result.shift_px == pytest.approx(np.hypot(2.2, 1.7), abs=0.1)
    assert 0 < result.sigma_px < 0.2
    again = refine_corner(image, np.array(center) + [-1.0, 2.5])  # another click, same corner
    assert np.hypot(*(again.refined_px - result.refined_px)) < 1e-3


def test_an_edge_a_flat_area_and_a_far_click_are_not_corners():
    edge = np.full((64, 64, 3), BLUE, np.uint8)
    edge[:, 32:] = WHITE
    assert not refine_corner(edge, (31.5, 32.0)).ok
    flat = np.full((64, 64, 3), WHITE, np.uint8)
    refused = refine_corner(flat, (32.0, 32.0))
    assert not refused.ok and "no chessboard" in refused.reason
    far = refine_corner(chessboard_corner((20.0, 20.0)), (34.0, 34.0))
    assert not far.ok and "within 6 px" in far.reason
    outside = refine_corner(flat, (80.0, 10.0))
    assert not outside.ok and "outside the frame" in outside.reason


@pytest.mark.parametrize("center", [(80.0, 80.0), (79.3, 81.6)])
def test_a_click_near_the_crosshair_lands_on_the_crossing_of_the_laser_lines(center):
    image = laser_cross(center)
    result = refine_crosshair(image, np.array(center) + [3.0, 2.0])
    assert result.ok, result.reason
    assert np.hypot(*(result.refined_px - center)) < 0.05
    assert result.details["angle_deg"] == pytest.approx(90.0, abs=0.5)
    assert 0 < result.sigma_px < 0.2


def laser_cross_beside_a_step(center: tuple[float, float], *, step_px: float, size: int = 160):
    """Like ``laser_cross``, with the floor white left of x = center[0] + step_px and blue right
    of it: the vertical line runs along a blue/white edge.  The laser adds more on white (the
    simulator's colours) and saturates there, as on the simulator's frames."""
    ys, xs = np.mgrid[0:size, 0:size].astype(np.float64)
    u, v = xs - center[0], ys - center[1]
    light = np.exp(-(u**2) / (2 * 1.5**2)) + np.exp(-(v**2) / (2 * 1.5**2))
    white = (xs < center[0] + step_px)[..., None]
    surface = np.where(white, np.array(WHITE, float), np.array(BLUE, float))
    added = np.where(white, np.array([45.0, 170.0, 25.0]), np.array([40.0, 140.0, 20.0]))
    image = cv2.GaussianBlur(surface + np.minimum(light, 1.2)[..., None] * added, (0, 0), 0.7)
    image += np.random.default_rng(2).normal(0.0, 2.0, image.shape)
    return np.clip(image, 0, 255).astype(np.uint8)


@pytest.mark.parametrize(
    ("step_px", "within_px"),
    # measured: 0.003, 0.04, 0.73, 0.001 px; with the step just beside the line's core
    # (0-1.5 px, on its blue side) the light that is left is lopsided and 0.7-0.84 px remain
    [(-3.0, 0.05), (-1.5, 0.1), (1.5, 1.0), (3.0, 0.05)],
)
def test_a_laser_line_along_a_blue_white_step_is_refined_with_an_honest_sigma(step_px, within_px):
    center = (80.3, 79.6)
    result = refine_crosshair(laser_cross_beside_a_step(center, step_px=step_px), (82.3, 81.1))
    assert result.ok, result.reason
    assert any(result.details["along_step"])
    error = result.refined_px - center
    assert np.hypot(*error) < within_px
    assert abs(error[0]) < 3.0 * np.sqrt(result.covariance_px2[0, 0])


def test_no_crosshair_without_two_laser_lines():
    blue = np.full((160, 160, 3), BLUE, np.uint8)
    refused = refine_crosshair(blue, (80.0, 80.0))
    assert not refused.ok and "laser" in refused.reason
    one_line = refine_crosshair(laser_cross((80.0, 80.0), lines=1), (80.0, 80.0))
    assert not one_line.ok and "only one laser line" in one_line.reason
    grey = cv2.cvtColor(laser_cross((80.0, 80.0)), cv2.COLOR_BGR2GRAY)
    assert "colour frame" in refine_crosshair(grey, (80.0, 80.0)).reason


@cache
def _paper_frames() -> tuple[Simulator, tuple]:
    """Three `paper` frames without mount vibration (so the rig's nominal calibration is the truth
    and every error left is the click's or the refinement's)."""
    cfg = with_overrides(
        preset("paper"), vibration_pitch_deg=0.0, vibration_roll_deg=0.0, vibration_height_m=0.0
    )
    sim = Simulator(cfg, seed=21, frames=200)
    return sim, tuple((k, sim.render(k)) for k in (8, 120, 152))


def test_refined_noisy_clicks_give_labels_a_tenth_of_a_millimetre_from_the_truth():
    sim, frames = _paper_frames()
    raw_errors, refined_errors = [], []
    for k, image in frames:
        exact = true_clicks(sim.render_truth(k), floor=sim.floor)
        truth = sim.truth(k)
        for seed in range(2):
            clicks = noisy_clicks(exact, sigma_px=1.5, seed=100 * k + seed)
            points = [clicks.crosshair_px, *clicks.corners_px]
            kinds = ["crosshair", "corner", "corner", "corner"]
            refined = [
                refine_point(image, kind, p, rig=sim.rig)
                for kind, p in zip(kinds, points, strict=True)
            ]
            assert all(r.ok for r in refined), [r.reason for r in refined]
            for source, errors in (
                (points, raw_errors),
                ([r.refined_px for r in refined], refined_errors),
            ):
                label = label_pose(
                    source[0],
                    source[1:],
                    rig=sim.rig,
                    floor=sim.floor,
                    corners_world_m=exact.corners_world_m,
                )
                errors.append(
                    (
                        (label.x_m - truth.x_m) * 1000.0,
                        (label.y_m - truth.y_m) * 1000.0,
                        float(wrap_deg(label.theta_deg - truth.theta_deg)),
                    )
                )
    raw, refined = np.abs(raw_errors), np.abs(refined_errors)
    # measured: raw clicks about 0.9 mm / 0.35 deg MAE, refined 0.05 mm / 0.01 deg here
    assert np.all(refined.mean(axis=0) < [0.15, 0.15, 0.03])
    assert np.all(refined.max(axis=0) < [0.5, 0.5, 0.08])
    assert np.all(raw.mean(axis=0) > 3 * refined.mean(axis=0))


def test_the_expected_error_of_a_refined_label_is_of_the_size_of_its_error():
    sim, frames = _paper_frames()
    k, image = frames[0]
    exact = true_clicks(sim.render_truth(k), floor=sim.floor)
    points = [exact.crosshair_px + [1.2, -0.8], *(exact.corners_px + [-1.0, 1.1])]
    kinds = ["crosshair", "corner", "corner", "corner"]
    refined = [
        refine_point(image, kind, p, rig=sim.rig) for kind, p in zip(kinds, points, strict=True)
    ]
    used = [r.refined_px for r in refined]
    J = label_jacobian(
        used[0], used[1:], rig=sim.rig, floor=sim.floor, corners_world_m=exact.corners_world_m
    )
    sigma = propagate_uncertainty(J, [r.covariance_px2 for r in refined])
    one_px = propagate_uncertainty(J, [np.eye(2)] * 4)
    assert 0.005 < sigma[0] < 0.3 and 0.005 < sigma[1] < 0.3 and 0.0005 < sigma[2] < 0.1
    assert sigma[0] < one_px[0] / 3 and sigma[2] < one_px[2] / 3


@cache
def _drive_frames(seed: int, frames: tuple[int, ...]) -> tuple[Simulator, tuple]:
    """Frames of the labelling benchmark's drive (``paper`` without mount vibration, 200 frames)."""
    cfg = with_overrides(
        preset("paper"), vibration_pitch_deg=0.0, vibration_roll_deg=0.0, vibration_height_m=0.0
    )
    sim = Simulator(cfg, seed=seed, frames=200)
    return sim, tuple((k, sim.render(k)) for k in frames)


@pytest.mark.parametrize("k", [5, 10, 185])
def test_a_laser_line_running_along_a_square_edge_is_refined_not_refused(k):
    # seed 3 drives along the grid: in these frames one laser line runs within a few px of a
    # blue/white edge (frame 5: on the blue side, 10: on white, 185: on blue, a corner ahead),
    # which pulled the light's centroid 1-6 px and was refused before; measured: 0.08, 0.25,
    # 0.07 px from the truth
    sim, frames = _drive_frames(3, (5, 10, 185))
    image = dict(frames)[k]
    truth_px = true_clicks(sim.render_truth(k), floor=sim.floor).crosshair_px
    result = refine_crosshair(image, truth_px + [1.5, -1.0], rig=sim.rig)
    assert result.ok, result.reason
    assert any(result.details["along_step"])
    error = float(np.hypot(*(result.refined_px - truth_px)))
    assert error < 0.4
    assert error < 3.0 * result.sigma_px  # the expected error covers it


def test_a_crosshair_on_a_qr_code_is_refused_rather_than_refined_onto_the_print():
    # seed 21 frame 105: the crosshair lies on a QR code; one of these clicks used to be
    # "refined" 7 px off the truth.  Every click is now refused or lands within 1.5 px,
    # with an expected error that covers the error.
    sim, frames = _drive_frames(21, (5, 105))
    image = dict(frames)[105]
    exact = true_clicks(sim.render_truth(105), floor=sim.floor)
    reasons = []
    for r in range(3):
        click = noisy_clicks(exact, sigma_px=1.5, seed=21 * 100_000 + 105 * 100 + r).crosshair_px
        result = refine_crosshair(image, click, rig=sim.rig)
        if not result.ok:
            reasons.append(result.reason)
            continue
        error = float(np.hypot(*(result.refined_px - exact.crosshair_px)))
        assert error < 1.5 and error < 3.0 * result.sigma_px, (r, error, result.sigma_px)
    assert reasons, "the print should make at least one click unrefinable"


def test_a_corner_whose_grid_lines_cross_off_the_saddle_is_not_taken_as_sure():
    # seed 21 frame 5, P1: the grid lines' crossing lands 0.5 px from the truth, the saddle
    # 0.1 px; the crossing's own residuals said 0.03 px.  The expected error now covers it.
    sim, frames = _drive_frames(21, (5, 105))
    exact = true_clicks(sim.render_truth(5), floor=sim.floor)
    result = refine_corner(
        dict(frames)[5], exact.corners_px[0] + [0.8, -0.6], camera=sim.rig.camera
    )
    assert result.ok, result.reason
    error = float(np.hypot(*(result.refined_px - exact.corners_px[0])))
    assert error < 3.0 * result.sigma_px, (error, result.sigma_px)


def test_the_labeler_never_imports_the_localizer():
    offenders = []
    for path in sorted((PROJECT_ROOT / "labeler").rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            names = (
                [alias.name for alias in node.names]
                if isinstance(node, ast.Import)
                else [node.module or ""]
                if isinstance(node, ast.ImportFrom)
                else []
            )
            offenders += [
                f"{path.name}: {n}" for n in names if n.startswith("groundgazer.localize")
            ]
    assert not offenders, offenders
