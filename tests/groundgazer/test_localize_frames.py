"""The localizer on simulated frames with exact truth: corners, crosshair, markers, pose."""

from __future__ import annotations

from dataclasses import replace
from functools import lru_cache

import numpy as np
import pytest

from groundgazer.geometry import wrap_deg
from groundgazer.localize import Localizer, LocalizerConfig, detect_markers
from groundgazer.localize.identity import align_to_marker
from groundgazer.localize.measure import RigRegions, measure_frame
from groundgazer.localize.overlay import overlay_geometry
from groundgazer.poses import PoseStatus
from groundgazer.sim import Simulator, preset


@lru_cache(maxsize=1)
def clean() -> Simulator:
    return Simulator(preset("clean"), seed=3, frames=60)


@lru_cache(maxsize=8)
def clean_frame(k: int) -> np.ndarray:
    return clean().render(k)


@pytest.mark.parametrize("k", [0, 41])
def test_clean_frame_corners_crosshair_and_pose_are_exact(k: int) -> None:
    sim = clean()
    truth = sim.render_truth(k)
    result = Localizer(sim.rig, sim.floor).process(clean_frame(k), t=truth.pose.t, frame=k)
    pose = result.pose
    assert pose.status == PoseStatus.MEASURED and pose.anchored
    # corners: cornerSubPix on the raw image agrees with the projection of their world positions
    assert len(result.corners_px) >= 10
    corner_error = np.linalg.norm(
        result.corners_px - truth.project_world(result.corners_world_m), axis=1
    )
    assert np.median(corner_error) < 0.08
    assert corner_error.max() < 0.25
    # crosshair: the laser centre lands on the true pixel of the robot origin (frame 0 is a hard
    # case: the x arm runs along a chessboard edge, where the laser looks different on either side)
    assert result.crosshair_px is not None
    assert np.linalg.norm(result.crosshair_px - truth.crosshair_px) < 0.2
    # pose
    assert abs(pose.x_m - truth.pose.x_m) < 1e-4 and abs(pose.y_m - truth.pose.y_m) < 1e-4
    assert abs(wrap_deg(pose.theta_deg - truth.pose.theta_deg)) < 0.01
    assert pose.square == truth.pose.square
    # the crosshair's square, counter-clockwise from its (i*s, j*s) corner
    i, j = pose.square
    assert np.allclose(
        overlay_geometry(result, sim.rig).square_corners_px,
        truth.project_world(sim.floor.square_corners_m(i, j)),
        atol=0.2,
    )


def test_crosshair_centre_in_lattice_coordinates_without_a_prior() -> None:
    sim = clean()
    config = LocalizerConfig()
    regions = RigRegions.build(sim.rig, sim.floor, config)
    truth = sim.render_truth(0)
    m = measure_frame(clean_frame(0), sim.rig, regions, config, square_m=sim.floor.square_size_m)
    assert (
        m.homography is not None and m.centre_lattice is not None and m.crosshair_source == "laser"
    )
    # the true crosshair pixel, taken into the same lattice frame by the fitted homography
    camera = sim.rig.camera
    normalized = camera.undistort_normalized(truth.crosshair_px[None])
    from groundgazer.geometry import apply_homography

    true_lattice = apply_homography(m.homography.H_lattice_normalized, normalized)[0]
    # 0.1 mm: the crosshair of this frame lies on a chessboard edge (the worst case for the line fit)
    assert np.linalg.norm(m.centre_lattice - true_lattice) * sim.floor.square_size_m < 1e-4
    # the crosshair is in lattice square (0, 0) by construction of the coarse lattice
    assert np.all(np.floor(m.centre_lattice) >= -1) and np.all(np.floor(m.centre_lattice) <= 1)


def test_markers_decode_to_their_square_and_orientation() -> None:
    sim = clean()
    config = LocalizerConfig()
    regions = RigRegions.build(sim.rig, sim.floor, config)
    truth = sim.render_truth(0)
    image = clean_frame(0)
    detections = detect_markers(image, floor=sim.floor, rig=sim.rig, window=regions.markers)
    assert len(detections) >= 2
    m = measure_frame(image, sim.rig, regions, config, square_m=sim.floor.square_size_m)
    assert m.homography is not None and m.centre_lattice is not None
    for detection in detections:
        assert detection.square == sim.floor.marker_by_payload()[detection.payload].square
        # the marker's raw-pixel corners are where its printed corners project
        alignment = align_to_marker(
            detection,
            H_lattice_normalized=m.homography.H_lattice_normalized,
            camera=sim.rig.camera,
            floor=sim.floor,
        )
        assert alignment is not None
        # found in the top-down window, a marker's corners come in normalized coordinates too,
        # so aligning needs no undistortion; they are the raw pixels' own, and align alike
        assert detection.corners_normalized is not None
        assert np.allclose(
            detection.corners_normalized,
            sim.rig.camera.undistort_normalized(detection.corners_px),
            atol=1e-7,
        )
        from_pixels = replace(detection, corners_normalized=None)
        assert alignment == align_to_marker(
            from_pixels,
            H_lattice_normalized=m.homography.H_lattice_normalized,
            camera=sim.rig.camera,
            floor=sim.floor,
        )
        world = alignment.world_from_lattice(m.centre_lattice[None], sim.floor.square_size_m)[0]
        assert np.linalg.norm(world - [truth.pose.x_m, truth.pose.y_m]) < 1e-4
        heading = alignment.heading_deg(m.heading_lattice_deg)
        assert abs(wrap_deg(heading - truth.pose.theta_deg)) < 0.05


def test_detect_markers_on_a_plain_image_returns_nothing() -> None:
    sim = clean()
    blank = np.full((200, 200), 200, np.uint8)
    assert detect_markers(blank, floor=sim.floor) == []


def test_a_few_paper_frames_meet_the_accuracy_bar() -> None:
    """Six consecutive frames of the realistic preset (noise, blur, JPEG, vibration)."""
    sim = Simulator(preset("paper"), seed=5, frames=40)
    localizer = Localizer(sim.rig, sim.floor)
    for k in range(6):
        localizer.process(sim.render(k), t=k / sim.fps, frame=k)
    poses = localizer.revised_poses()
    errors = []
    for pose in poses:
        truth = sim.truth(pose.frame)
        assert pose.has_pose and pose.anchored
        errors.append(
            [
                (pose.x_m - truth.x_m) * 1000,
                (pose.y_m - truth.y_m) * 1000,
                wrap_deg(pose.theta_deg - truth.theta_deg),
            ]
        )
    e = np.abs(np.array(errors))
    assert e[:, 0].mean() < 0.3 and e[:, 1].mean() < 0.3  # mm
    assert e[:, 2].mean() < 0.1  # deg
    assert e[:, :2].max() < 1.5


def test_overlay_draws_on_a_copy() -> None:
    from groundgazer.localize.overlay import draw_overlay, overlay_geometry

    sim = clean()
    image = clean_frame(0)
    before = image.copy()
    result = Localizer(sim.rig, sim.floor).process(image, t=0.0, frame=0)
    drawn = draw_overlay(image, result, sim.rig)
    assert drawn.shape == image.shape and drawn.dtype == np.uint8
    assert np.array_equal(image, before)
    # the crosshair square's outline is drawn in red where the square is
    square_px = overlay_geometry(result, sim.rig).square_corners_px
    assert square_px is not None
    corner = np.round(square_px[0]).astype(int)
    patch = drawn[corner[1] - 3 : corner[1] + 4, corner[0] - 3 : corner[0] + 4]
    assert (patch[..., 2] > 200).any() and (patch[..., 0] < 60).any()
    # an unreadable frame still gets a text line
    empty = Localizer(sim.rig, sim.floor).process(None, t=0.0, frame=0)
    assert not np.array_equal(draw_overlay(image, empty, sim.rig), image)
