"""Label geometry on simulated frames with exact truth (no rendering: truth is projection only)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from groundgazer.geometry import rotation_2d, wrap_deg
from groundgazer.sim import Simulator, preset
from groundgazer.views import ViewMap
from labeler import LabelRejected, click_uncertainty, label_jacobian, label_pose
from labeler.synthetic import Clicks, true_clicks

FRAMES = range(0, 60, 6)


@pytest.fixture(scope="module")
def sim() -> Simulator:
    return Simulator(preset("clean"), seed=3, frames=60)


def rough_estimate(pose, *, dx=0.02, dy=-0.015, dtheta=8.0):
    """What a localizer might say: a few cm and degrees off (only its square and heading class may be used)."""
    return replace(
        pose,
        x_m=pose.x_m + dx,
        y_m=pose.y_m + dy,
        theta_deg=float(wrap_deg(pose.theta_deg + dtheta)),
    )


def through_view(points_raw: np.ndarray, view: ViewMap) -> np.ndarray:
    """Raw pixels -> the view the browser shows -> back to raw, as the server converts a click."""
    in_view = view.from_raw(points_raw)
    width, height = view.size
    assert np.all((in_view >= -0.5) & (in_view <= [width - 0.5, height - 0.5])), (
        "the point is not visible in this view"
    )
    return view.to_raw(in_view)


@pytest.mark.parametrize("view_name", ["raw", "undistorted", "topdown"])
@pytest.mark.parametrize(("p1_corner", "p2_along"), [(0, "x"), (1, "x"), (2, "y"), (3, "x")])
def test_true_clicks_give_the_true_pose_in_every_view(sim, view_name, p1_corner, p2_along):
    view = ViewMap(view_name, sim.rig)
    for k in FRAMES:
        truth = sim.render_truth(k)
        clicks = true_clicks(truth, floor=sim.floor, p1_corner=p1_corner, p2_along=p2_along)
        crosshair_px = through_view(clicks.crosshair_px[None], view)[0]
        corners_px = through_view(clicks.corners_px, view)
        label = label_pose(
            crosshair_px,
            corners_px,
            rig=sim.rig,
            floor=sim.floor,
            estimate=rough_estimate(truth.pose),
        )
        assert abs(label.x_m - truth.pose.x_m) < 0.05e-3, f"frame {k}"
        assert abs(label.y_m - truth.pose.y_m) < 0.05e-3, f"frame {k}"
        assert abs(wrap_deg(label.theta_deg - truth.pose.theta_deg)) < 0.02, f"frame {k}"
        assert label.square == truth.pose.square
        assert label.p2_along == p2_along
        assert label.residual_mm < 1e-3
        assert np.allclose(label.corners_world_m, clicks.corners_world_m)


def test_a_perfect_annotator_under_camera_vibration_stays_well_inside_the_papers_errors():
    """The nominal top-down calibration does not know a frame's vibration: the label inherits a small error."""
    sim = Simulator(preset("paper"), seed=3, frames=60)
    errors = []
    for k in FRAMES:
        truth = sim.render_truth(k)
        clicks = true_clicks(truth, floor=sim.floor)
        label = label_pose(
            clicks.crosshair_px,
            clicks.corners_px,
            rig=sim.rig,
            floor=sim.floor,
            estimate=truth.pose,
        )
        errors.append(
            (
                label.x_m - truth.pose.x_m,
                label.y_m - truth.pose.y_m,
                wrap_deg(label.theta_deg - truth.pose.theta_deg),
            )
        )
    errors = np.abs(np.array(errors))
    assert errors[:, :2].max() < 1.0e-3  # paper Table I: MAE 0.92 / 0.69 mm
    assert errors[:, 2].max() < 0.3  # paper: MAE 0.36 deg


def test_half_pixel_click_errors_move_the_label_as_the_first_order_propagation_predicts(sim):
    rng = np.random.default_rng(7)
    for k in FRAMES:
        truth = sim.render_truth(k)
        clicks = true_clicks(truth, floor=sim.floor)
        base = label_pose(
            clicks.crosshair_px,
            clicks.corners_px,
            rig=sim.rig,
            floor=sim.floor,
            estimate=truth.pose,
        )
        J = label_jacobian(
            clicks.crosshair_px,
            clicks.corners_px,
            rig=sim.rig,
            floor=sim.floor,
            corners_world_m=base.corners_world_m,
        )
        delta = rng.choice(
            [-0.5, 0.5], size=8
        )  # every coordinate of every click off by half a pixel
        moved_px = np.vstack([clicks.crosshair_px[None], clicks.corners_px]) + delta.reshape(4, 2)
        moved = label_pose(
            moved_px[0], moved_px[1:], rig=sim.rig, floor=sim.floor, estimate=truth.pose
        )
        actual = np.array(
            [moved.x_m - base.x_m, moved.y_m - base.y_m, wrap_deg(moved.theta_deg - base.theta_deg)]
        )
        predicted = J @ delta
        # second-order terms are small against the size of the individual first-order contributions
        # (their sum may nearly cancel: a common shift of all clicks barely moves the label)
        scale = np.abs(J) @ np.abs(delta)
        assert np.all(np.abs(actual - predicted) < 0.01 * scale), (
            f"frame {k}: {actual} vs {predicted}"
        )
        for column in range(8):  # and one coordinate of one click at a time
            single = np.zeros(8)
            single[column] = 0.5
            moved_px = np.vstack([clicks.crosshair_px[None], clicks.corners_px]) + single.reshape(
                4, 2
            )
            moved = label_pose(
                moved_px[0], moved_px[1:], rig=sim.rig, floor=sim.floor, estimate=truth.pose
            )
            actual = np.array(
                [
                    moved.x_m - base.x_m,
                    moved.y_m - base.y_m,
                    wrap_deg(moved.theta_deg - base.theta_deg),
                ]
            )
            assert np.allclose(actual, J @ single, rtol=0.01, atol=[1e-7, 1e-7, 1e-5]), (
                f"frame {k}, click coordinate {column}"
            )


def test_the_jacobian_has_the_structure_the_geometry_implies(sim):
    truth = sim.render_truth(12)
    clicks = true_clicks(truth, floor=sim.floor)
    label = label_pose(
        clicks.crosshair_px, clicks.corners_px, rig=sim.rig, floor=sim.floor, estimate=truth.pose
    )
    J = label_jacobian(
        clicks.crosshair_px,
        clicks.corners_px,
        rig=sim.rig,
        floor=sim.floor,
        corners_world_m=label.corners_world_m,
    )
    # Moving P5 moves the position by the floor displacement under it, turned into W by the heading
    # (the clicked square's affine frame is a rigid one when the clicks are exact).
    step = 1e-3
    floor_jacobian = np.column_stack(
        [
            (
                sim.rig.robot_from_pixels(clicks.crosshair_px[None] + d)
                - sim.rig.robot_from_pixels(clicks.crosshair_px[None] - d)
            )[0]
            / (2 * step)
            for d in (np.array([[step, 0.0]]), np.array([[0.0, step]]))
        ]
    )
    assert np.allclose(
        J[:2, 0:2], rotation_2d(truth.pose.theta_deg) @ floor_jacobian, rtol=1e-4, atol=1e-9
    )
    # The heading is the edge P1->P2 alone: P5 and P3 do not change it; P2 turns it about P1.
    assert np.allclose(J[2, [0, 1, 6, 7]], 0.0, atol=1e-9)
    q1, q2 = sim.rig.robot_from_pixels(clicks.corners_px[:2])
    edge = q2 - q1
    dq2 = np.column_stack(
        [
            (
                sim.rig.robot_from_pixels(clicks.corners_px[1:2] + d)
                - sim.rig.robot_from_pixels(clicks.corners_px[1:2] - d)
            )[0]
            / (2 * step)
            for d in (np.array([[step, 0.0]]), np.array([[0.0, step]]))
        ]
    )
    expected = -np.degrees((edge[0] * dq2[1] - edge[1] * dq2[0]) / (edge @ edge))
    assert np.allclose(J[2, 4:6], expected, rtol=1e-4)
    sx, sy, st = click_uncertainty(J, sigma_px=1.0)
    assert (
        0.3 < sx < 1.5 and 0.3 < sy < 1.5 and 0.05 < st < 0.5
    )  # ~0.56 mm per pixel, as in the paper


def _clicks(sim, k=6, **kwargs) -> tuple[Clicks, object]:
    truth = sim.render_truth(k)
    return true_clicks(truth, floor=sim.floor, **kwargs), truth


def _floor_to_px(sim, points_robot_m):
    return sim.rig.pixels_from_robot(np.asarray(points_robot_m, dtype=np.float64))


def test_clicks_outside_the_image_are_refused_with_the_reason(sim):
    clicks, truth = _clicks(sim)
    with pytest.raises(
        LabelRejected, match=r"P5 \(1950.0, 300.0\) is outside the 1920x1200 image"
    ) as info:
        label_pose(
            [1950.0, 300.0], clicks.corners_px, rig=sim.rig, floor=sim.floor, estimate=truth.pose
        )
    assert info.value.field == "crosshair_px"
    corners = clicks.corners_px.copy()
    corners[2] = [np.nan, 10.0]
    with pytest.raises(LabelRejected, match="P3 is not a finite pixel"):
        label_pose(clicks.crosshair_px, corners, rig=sim.rig, floor=sim.floor, estimate=truth.pose)
    corners[2] = [959.5, 0.0]  # the top of the frame looks above the horizon
    with pytest.raises(LabelRejected, match="P3 does not look at the floor"):
        label_pose(clicks.crosshair_px, corners, rig=sim.rig, floor=sim.floor, estimate=truth.pose)


@pytest.mark.parametrize(
    ("mistake", "reason"),
    [
        ("diagonal", r"P1-P2 is 23.57 cm on the floor, but a square side is 16.67 cm"),
        ("two_squares", r"P1-P3 is 33.33 cm on the floor"),
        ("skewed", r"the corner angle at P1 is 7\d.\d deg, expected 90"),
        ("uneven", r"the sides P1-P2 and P1-P3 differ"),
        ("far_square", r"the crosshair is at .* far outside it"),
    ],
)
def test_clicks_that_do_not_form_the_crosshairs_square_are_refused(sim, mistake, reason):
    clicks, truth = _clicks(sim)
    q1, q2, q3 = sim.rig.robot_from_pixels(clicks.corners_px)
    e12, e13 = q2 - q1, q3 - q1
    corners_robot = {
        "diagonal": [q1, q2 + e13, q3],
        "two_squares": [q1, q2, q1 + 2 * e13],
        "skewed": [
            q1,
            q2,
            q1 + rotation_2d(-15.0 * np.sign(e12[0] * e13[1] - e12[1] * e13[0])) @ e13,
        ],
        "uneven": [q1, q1 + 1.1 * e12, q1 + 0.95 * e13],
        "far_square": [q1 + 3 * e12, q2 + 3 * e12, q3 + 3 * e12],
    }[mistake]
    with pytest.raises(LabelRejected, match=reason):
        label_pose(
            clicks.crosshair_px,
            _floor_to_px(sim, corners_robot),
            rig=sim.rig,
            floor=sim.floor,
            corners_world_m=clicks.corners_world_m,
        )


def test_the_estimate_names_the_corners_but_never_moves_the_label(sim):
    clicks, truth = _clicks(sim, k=18, p1_corner=2)
    for estimate in (truth.pose, rough_estimate(truth.pose, dx=0.03, dy=0.025, dtheta=-25.0)):
        label = label_pose(
            clicks.crosshair_px, clicks.corners_px, rig=sim.rig, floor=sim.floor, estimate=estimate
        )
        assert label.identity == "estimate"
        assert label.x_m == pytest.approx(truth.pose.x_m, abs=1e-9)
        assert label.y_m == pytest.approx(truth.pose.y_m, abs=1e-9)
    with pytest.raises(LabelRejected, match="too far to tell which corner P1 is") as info:
        label_pose(
            clicks.crosshair_px,
            clicks.corners_px,
            rig=sim.rig,
            floor=sim.floor,
            estimate=rough_estimate(truth.pose, dtheta=40.0),
        )
    assert info.value.field == "estimate"
    with pytest.raises(LabelRejected, match="too far to tell which square"):
        far = rough_estimate(
            truth.pose, dx=0.07, dy=0.0, dtheta=0.0
        )  # 7 cm: 9.7 cm from the next square
        label_pose(
            clicks.crosshair_px, clicks.corners_px, rig=sim.rig, floor=sim.floor, estimate=far
        )


def test_an_estimate_just_across_a_square_border_still_labels_the_clicked_square(sim):
    s = sim.floor.square_size_m

    def distance_to_border(k):
        x = sim.truth(k).x_m
        return min(x - np.floor(x / s) * s, np.ceil(x / s) * s - x)

    k = min(range(len(sim)), key=distance_to_border)
    assert distance_to_border(k) < 0.05, "no frame of the drive passes near a square border"
    clicks, truth = _clicks(sim, k=k)
    i = truth.pose.square[0]
    # an estimate 2 mm inside the neighbouring square (and reporting that square)
    near_right = truth.pose.x_m - i * s > s / 2
    border_x = (i + 1) * s + 0.002 if near_right else i * s - 0.002
    estimate = replace(
        truth.pose, x_m=border_x, square=sim.floor.square_of(np.array([border_x, truth.pose.y_m]))
    )
    assert estimate.square != truth.pose.square
    label = label_pose(
        clicks.crosshair_px, clicks.corners_px, rig=sim.rig, floor=sim.floor, estimate=estimate
    )
    assert label.square == truth.pose.square
    assert label.x_m == pytest.approx(truth.pose.x_m, abs=1e-9)


def test_explicit_square_or_corners_name_the_corners_without_a_position_estimate(sim):
    clicks, truth = _clicks(sim, k=30, p1_corner=1)
    heading_only = replace(truth.pose, x_m=None, y_m=None, square=None)
    by_square = label_pose(
        clicks.crosshair_px,
        clicks.corners_px,
        rig=sim.rig,
        floor=sim.floor,
        estimate=heading_only,
        square=list(truth.pose.square),
    )
    by_corners = label_pose(
        clicks.crosshair_px,
        clicks.corners_px,
        rig=sim.rig,
        floor=sim.floor,
        corners_world_m=clicks.corners_world_m.round(5),
    )
    for label, mode in ((by_square, "square"), (by_corners, "corners")):
        assert label.identity == mode
        assert label.x_m == pytest.approx(truth.pose.x_m, abs=1e-9)
        assert label.theta_deg == pytest.approx(truth.pose.theta_deg, abs=1e-7)
    mirrored = clicks.corners_world_m[[0, 2, 1]]
    with pytest.raises(LabelRejected, match="mirror image"):
        label_pose(
            clicks.crosshair_px,
            clicks.corners_px,
            rig=sim.rig,
            floor=sim.floor,
            corners_world_m=mirrored,
        )
    with pytest.raises(LabelRejected, match="not chessboard corners"):
        label_pose(
            clicks.crosshair_px,
            clicks.corners_px,
            rig=sim.rig,
            floor=sim.floor,
            corners_world_m=clicks.corners_world_m + 0.01,
        )


@pytest.mark.parametrize(
    ("estimate", "reason"),
    [
        (None, "the frame has no estimate"),
        ("unanchored", "not anchored to a marker yet"),
    ],
)
def test_without_a_usable_estimate_the_person_must_name_the_square(sim, estimate, reason):
    clicks, truth = _clicks(sim)
    if estimate == "unanchored":
        estimate = replace(truth.pose, anchored=False)
    with pytest.raises(LabelRejected, match=reason) as info:
        label_pose(
            clicks.crosshair_px, clicks.corners_px, rig=sim.rig, floor=sim.floor, estimate=estimate
        )
    assert "give square or corners_world_m" in str(info.value)


def test_a_label_becomes_a_truth_pose_and_json(sim):
    clicks, truth = _clicks(sim)
    label = label_pose(
        clicks.crosshair_px, clicks.corners_px, rig=sim.rig, floor=sim.floor, estimate=truth.pose
    )
    pose = label.to_pose(6, truth.pose.t, floor=sim.floor)
    assert pose.has_pose and pose.square == truth.pose.square and pose.frame == 6
    data = label.to_json()
    assert data["square"] == list(truth.pose.square)
    assert len(data["corners_world_m"]) == 3 and data["identity"] == "estimate"
