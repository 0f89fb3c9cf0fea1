"""Each fault of the ``real`` preset, switched on alone over ``clean``: it changes the image where and
how it should, and the truth stays exact (features land where ``FrameTruth`` projects them).

Magnitudes are exaggerated where that makes the check sharper (a 3 mm wave, a 0.3 mm bleed).
"""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np
import pytest

from groundgazer.sim import FrameTruth, SimConfig, Simulator, preset
from groundgazer.sim.shading import PAD_SQUARES
from tests.groundgazer.test_sim_geometry import _line_fit, _measure_edge

HALF = (960, 600)
FRAME = 7
# A faint laser that never saturates, one colour and width on every surface: a geometry probe.
FAINT_LASER = dict(
    laser_white_bgr=(0.0, 60.0, 0.0),
    laser_blue_bgr=(0.0, 60.0, 0.0),
    laser_ink_bgr=(0.0, 60.0, 0.0),
    laser_sigma_blue_m=0.0013,
)


# A floor dim enough that the faint laser adds to it without saturating anywhere (G: 150 + 60).
DIM_FLOOR = dict(white_bgr=(150.0, 150.0, 150.0), blue_bgr=(120.0, 60.0, 30.0))


def clean(size=HALF, **changes) -> SimConfig:
    return dataclasses.replace(preset("clean"), image_size=size, **changes)


def _sample(image: np.ndarray, pixels: np.ndarray) -> np.ndarray:
    """Bilinear samples of a float image (H, W) at pixels (N, 2)."""
    px = np.asarray(pixels, dtype=np.float32).reshape(1, -1, 2)
    return cv2.remap(image.astype(np.float32), px[..., 0], px[..., 1], cv2.INTER_LINEAR)[0]


def _corner_errors(sim: Simulator, image: np.ndarray, truth: FrameTruth, *, flat: bool = False):
    """cv2.cornerSubPix on the 12 grid corners nearest the crosshair: px distance to their projection
    (on the mat, or on z = 0 with ``flat``)."""
    s = sim.floor.square_size_m
    i0, j0 = truth.pose.square
    corners = np.array([((i0 + a) * s, (j0 + b) * s) for a in range(-1, 3) for b in range(-1, 3)])
    predicted = truth.project_world(corners)
    if flat:
        predicted = truth.project_world(np.hstack([corners, np.zeros((len(corners), 1))]))
    nominal = truth.project_world(corners)
    keep = np.argsort(np.hypot(*(nominal - truth.crosshair_px).T))[:12]
    gray = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY).astype(np.float32)
    criteria = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 100, 1e-5)
    refined = cv2.cornerSubPix(
        gray, nominal[keep].astype(np.float32).reshape(-1, 1, 2), (7, 7), (-1, -1), criteria
    ).reshape(-1, 2)
    return np.linalg.norm(refined - predicted[keep], axis=1)


# ------------------------------------------------------------------ the mat
WAVY = dict(mat_wave_amplitude_m=0.003, mat_fold_height_m=0.002)


def test_the_renderer_cuts_every_ray_with_the_mat_to_micrometres() -> None:
    sim = Simulator(clean(size=(480, 300), **WAVY), seed=1, frames=10)
    truth = sim.render_truth(3)
    view = sim.floor_view(truth)
    renderer = sim._renderer
    s = sim.floor.square_size_m
    R, c = truth.T_world_camera[:3, :3], truth.T_world_camera[:3, 3]
    rays = renderer.rays
    pixels = renderer._tile_pixels(rays, view.homography().astype(np.float32), view, 0, 300, 0.0)
    directions = (R @ rays.rays.reshape(3, -1).astype(np.float64)).T
    down = directions[:, 2] < -0.05
    exact = sim.mat.intersect_exact(c, directions[down])
    got = (np.column_stack([pixels.X, pixels.Y]).astype(np.float64)[down] - PAD_SQUARES) * s
    error_m = np.hypot(*(got - exact[:, :2]).T)
    near = np.hypot(exact[:, 0] - truth.pose.x_m, exact[:, 1] - truth.pose.y_m) < 0.5
    assert near.sum() > 10000
    # Micrometres (3 mm waves and a 2 mm fold here: 3.5 um; 1.8 um at the real preset's) ...
    assert error_m[near].max() < 6e-6 and np.median(error_m[near]) < 1e-6
    # ... of a mat that moves the floor points by millimetres:
    flat = c[:2] + c[2] * directions[down][:, :2] / -directions[down][:, 2:3]
    assert np.hypot(*(flat - exact[:, :2]).T)[near].max() > 0.002
    # ... and the exact solve really lies on the mat.
    assert np.allclose(sim.mat.height(exact[:, 0], exact[:, 1]), exact[:, 2], atol=1e-10)


def _arms_crossing_px(signal: np.ndarray, truth: FrameTruth) -> np.ndarray:
    """Where the laser's two arms cross in the image: a line fitted to each arm's light
    (``signal``, the laser's own light) over +-8 cm of floor along the truth's robot axes."""
    theta = np.radians(truth.pose.theta_deg)
    origin = np.array([truth.pose.x_m, truth.pose.y_m])
    t = np.linspace(-0.08, 0.08, 400)[:, None]
    forward = np.array([np.cos(theta), np.sin(theta)])
    left = np.array([-np.sin(theta), np.cos(theta)])
    u_of_v = _line_fit(
        signal, truth.project_world(origin + t * forward), truth.crosshair_px, steep=True
    )
    v_of_u = _line_fit(
        signal, truth.project_world(origin + t * left), truth.crosshair_px, steep=False
    )
    u, v = truth.crosshair_px
    for _ in range(20):
        u, v = np.polyval(u_of_v, v), np.polyval(v_of_u, u)
    return np.array([u, v])


def test_corners_and_the_laser_centre_follow_the_mat() -> None:
    # Waves only: a line fit cannot follow a laser line bent over a sharp fold (the ray cuts
    # there are checked above).
    waves = dict(mat_wave_amplitude_m=0.003)
    dark = Simulator(clean(laser=False, **waves), seed=3, frames=40)
    lit = Simulator(clean(**FAINT_LASER, **waves), seed=3, frames=40)
    # The frame where the mat lifts (or lowers) the crosshair most.
    heights = [abs(float(dark.mat.height(p.x_m, p.y_m))) for p in map(dark.truth, range(40))]
    frame = int(np.argmax(heights))
    assert heights[frame] > 0.0008
    truth = dark.render_truth(frame)
    image = dark.render(frame)
    on_mat = _corner_errors(dark, image, truth)
    assert np.median(on_mat) < 0.08 and on_mat.max() < 0.2, on_mat
    assert np.median(_corner_errors(dark, image, truth, flat=True)) > 0.4  # the mat shows
    # The laser planes are vertical: the crosshair centre is the mat point above the robot origin.
    signal = lit.render(frame)[..., 1].astype(np.float64) - image[..., 1]
    origin = np.array([truth.pose.x_m, truth.pose.y_m])
    assert np.hypot(*(_arms_crossing_px(signal, truth) - truth.crosshair_px)) < 0.1
    flat_origin = truth.project_world(np.array([[*origin, 0.0]]))[0]
    assert np.hypot(*(flat_origin - truth.crosshair_px)) > 1.0


# ------------------------------------------------------------------ print errors
def _edge_offsets_mm(sim: Simulator, image: np.ndarray, truth: FrameTruth):
    """Per scan line across a grid edge near the crosshair: how far (mm) the printed edge lies
    from the map's edge towards the edge's white side; and the index of the edge it belongs to."""
    s = sim.floor.square_size_m
    i0, j0 = truth.pose.square
    t = np.linspace(0.03, s - 0.03, 1500)
    offsets, edges = [], []
    for i in range(i0 - 1, i0 + 3):
        for j in range(j0 - 1, j0 + 2):
            for vertical in (True, False):
                if vertical:
                    points = np.stack([np.full_like(t, i * s), j * s + t], axis=1)
                    towards_white = np.array([1.0, 0.0]) * (
                        1 if sim.floor.square_color(i, j) == "white" else -1
                    )
                else:
                    points = np.stack([i * s + t, np.full_like(t, j * s)], axis=1)
                    towards_white = np.array([0.0, 1.0]) * (
                        1 if sim.floor.square_color(i, j) == "white" else -1
                    )
                if any(m.square in ((i, j), (i - 1, j), (i, j - 1)) for m in sim.floor.markers):
                    continue
                px = truth.project_world(points)
                moved = truth.project_world(points + 0.001 * towards_white)
                if np.hypot(*(px.mean(axis=0) - truth.crosshair_px)) > 300:
                    continue
                for scan_rows, line, measured, projected in _measure_edge(sim, image, px):
                    along, across = (1, 0) if scan_rows else (0, 1)
                    order = np.argsort(moved[:, along])
                    shifted = np.interp(line, moved[order, along], moved[order, across])
                    offsets.append((measured - projected) / (shifted - projected))
                    edges.append((i, j, vertical))
    return np.asarray(offsets), edges


def test_ink_bleed_grows_the_blue_but_leaves_the_corners() -> None:
    bleed_mm = 0.3
    base = Simulator(clean(laser=False), seed=3, frames=20)
    bled = Simulator(clean(laser=False, print_bleed_m=bleed_mm / 1000), seed=3, frames=20)
    truth = bled.render_truth(FRAME)
    plain_offsets, _ = _edge_offsets_mm(base, base.render(FRAME), truth)
    offsets, _ = _edge_offsets_mm(bled, bled.render(FRAME), truth)
    assert len(offsets) > 150
    assert abs(np.mean(plain_offsets)) < 0.01
    assert np.mean(offsets) == pytest.approx(bleed_mm, abs=0.02)  # every edge, towards white
    errors = _corner_errors(bled, bled.render(FRAME), truth)
    assert np.median(errors) < 0.08  # the saddle of an X-corner stays in place


def test_ragged_edges_scatter_without_bias() -> None:
    plain = Simulator(clean(laser=False), seed=3, frames=20)
    ragged = Simulator(clean(laser=False, print_edge_rag_m=0.0003), seed=3, frames=20)
    truth = ragged.render_truth(FRAME)
    base_offsets, _ = _edge_offsets_mm(plain, plain.render(FRAME), truth)
    offsets, _ = _edge_offsets_mm(ragged, ragged.render(FRAME), truth)
    assert abs(np.mean(offsets)) < 0.05
    assert np.std(offsets) > 2.5 * np.std(base_offsets)


def test_each_printed_edge_is_off_by_its_own_error() -> None:
    sim = Simulator(clean(laser=False, print_edge_error_m=0.0002), seed=3, frames=20)
    truth = sim.render_truth(FRAME)
    offsets, edges = _edge_offsets_mm(sim, sim.render(FRAME), truth)
    printing = sim._renderer.shader.printing
    s = sim.floor.square_size_m
    for edge in set(edges):
        i, j, vertical = edge
        delta = printing.delta(vertical, np.array([i]), np.array([j]), np.zeros(1, np.float32))
        expected_mm = float(delta[0]) * s * 1000
        measured_mm = np.mean(offsets[[e == edge for e in edges]])
        assert measured_mm == pytest.approx(expected_mm, abs=0.03), edge
    assert np.std(printing.base[printing.inner]) * s * 1000 == pytest.approx(0.2, rel=0.1)


def test_a_print_scale_error_keeps_the_truth_in_map_units() -> None:
    nominal = Simulator(clean(laser=False), seed=3, frames=20)
    scaled = Simulator(clean(laser=False, print_scale_error=0.01), seed=3, frames=20)
    truth = scaled.render_truth(FRAME)
    assert truth.pose == nominal.truth(FRAME)  # the pose in map coordinates: the same drive
    image = scaled.render(FRAME)
    errors = _corner_errors(scaled, image, truth)
    assert np.median(errors) < 0.08 and errors.max() < 0.2
    # The print is larger: away from the crosshair its corners are not where the nominal camera sees them.
    assert np.max(_corner_errors(scaled, image, nominal.render_truth(FRAME))) > 0.5
    # The crosshair is where the physical rig expects it (a scaled scene gives the same image).
    assert np.allclose(truth.crosshair_px, scaled.rig.crosshair.expected_px, atol=1e-6)
    assert scaled.rig.mount == nominal.rig.mount


# ------------------------------------------------------------------ the laser
def _across_centroid_m(signal: np.ndarray, truth: FrameTruth, along_m: float, axis: int):
    """Where the laser light crosses the robot axis-normal line at ``along_m`` on robot axis
    ``axis`` (0: x, 1: y): centroid (m, across) and the integrated signal (DN m)."""
    across = np.linspace(-0.012, 0.012, 481)
    robot = np.zeros((len(across), 2))
    robot[:, axis] = along_m
    robot[:, 1 - axis] = across
    theta = np.radians(truth.pose.theta_deg)
    R = np.array([[np.cos(theta), -np.sin(theta)], [np.sin(theta), np.cos(theta)]])
    world = robot @ R.T + [truth.pose.x_m, truth.pose.y_m]
    values = np.clip(_sample(signal, truth.project_world(world)), 0.0, None)
    step = across[1] - across[0]
    return float(np.sum(across * values) / np.sum(values)), float(np.sum(values) * step)


def test_a_skewed_bowed_laser_still_crosses_at_the_robot_origin() -> None:
    faults = dict(laser_arm_deg=(0.5, 91.0), laser_sagitta_m=(0.002, -0.0015))
    dark = Simulator(clean(laser=False, **DIM_FLOOR), seed=3, frames=20)
    lit = Simulator(clean(**FAINT_LASER, **DIM_FLOOR, **faults), seed=3, frames=20)
    truth = lit.render_truth(FRAME)
    signal = lit.render(FRAME)[..., 1].astype(np.float64) - dark.render(FRAME)[..., 1]
    laser = lit._laser
    for axis in (0, 1):
        angle = np.radians(laser.arm_deg[axis])
        direction, normal = (
            np.array([np.cos(angle), np.sin(angle)]),
            np.array([-np.sin(angle), np.cos(angle)]),
        )
        k = laser.curvature_per_m[axis]
        for along in (-0.09, -0.05, 0.05, 0.09):
            # The arm's point above robot coordinate ``along`` on its own axis.
            t = np.linspace(-0.2, 0.2, 40001)
            curve = t[:, None] * direction + 0.5 * k * (t**2)[:, None] * normal
            at = np.argmin(np.abs(curve[:, axis] - along))
            expected = curve[at, 1 - axis]
            measured, _ = _across_centroid_m(signal, truth, along, axis)
            assert measured == pytest.approx(expected, abs=5e-5), (axis, along)  # 0.05 mm
    # The two bowed lines still cross at the truth's crosshair pixel ...
    assert np.hypot(*(_arms_crossing_px(signal, truth) - truth.crosshair_px)) < 0.1
    # ... while far from the centre the arms are millimetres off the robot axes ...
    assert abs(_across_centroid_m(signal, truth, 0.09, 0)[0]) > 0.0015
    # ... and the rig says which way they point and bow, as ``calibrate topdown`` measures it.
    bows = lit.cfg.laser_curvature_per_m
    assert lit.rig.extra["laser"] == {
        "x_arm_deg": 0.5,
        "y_arm_deg": 91.0,
        "x_arm_curvature_per_m": bows[0],
        "y_arm_curvature_per_m": bows[1],
    }
    assert truth.crosshair_px == pytest.approx(lit.rig.crosshair.expected_px)


def test_uneven_laser_arms() -> None:
    faults = dict(laser_arm_gain=(1.0, 0.6), laser_gain_gradient=(0.3, 0.0))
    dark = Simulator(clean(laser=False, **DIM_FLOOR), seed=3, frames=20)
    lit = Simulator(clean(**FAINT_LASER, **DIM_FLOOR, **faults), seed=3, frames=20)
    truth = lit.render_truth(FRAME)
    signal = lit.render(FRAME)[..., 1].astype(np.float64) - dark.render(FRAME)[..., 1]
    x_ahead = _across_centroid_m(signal, truth, 0.06, 0)[1]
    x_behind = _across_centroid_m(signal, truth, -0.06, 0)[1]
    y_left = _across_centroid_m(signal, truth, 0.06, 1)[1]
    y_right = _across_centroid_m(signal, truth, -0.06, 1)[1]
    gradient = (1 + 0.3 * 0.06 / 0.15) / (1 - 0.3 * 0.06 / 0.15)
    assert x_ahead / x_behind == pytest.approx(gradient, rel=0.05)
    assert y_left / y_right == pytest.approx(1.0, rel=0.05)
    assert (y_left + y_right) / (x_ahead + x_behind) == pytest.approx(0.6, rel=0.05)


# ------------------------------------------------------------------ glare and shadow
def _mirror_points_m(sim: Simulator, truth: FrameTruth) -> np.ndarray:
    """Where a mirror floor shows each lamp (N, 2): the floor point on the line to its mirror image."""
    c = truth.T_world_camera[:3, 3]
    mirrored = sim.lamps.positions_m * [1.0, 1.0, -1.0]
    t = c[2] / (c[2] - mirrored[:, 2])
    return c[:2] + t[:, None] * (mirrored[:, :2] - c[:2])


def _mirror_points_px(sim: Simulator, truth: FrameTruth) -> np.ndarray:
    return truth.project_world(_mirror_points_m(sim, truth))


def test_glare_patches_lie_where_the_lamps_mirror_and_move_with_the_robot() -> None:
    base = Simulator(clean(size=(480, 300), laser=False), seed=3, frames=40)
    glossy = Simulator(clean(size=(480, 300), laser=False, glare_peak_dn=25.0), seed=3, frames=40)
    found = 0
    patches = []
    for frame in (5, 25):
        truth = glossy.render_truth(frame)
        glare = glossy.render(frame).astype(float).mean(axis=2) - base.render(frame).astype(
            float
        ).mean(axis=2)
        assert glare.min() > -1.0 and glare.max() > 15.0
        expected = _mirror_points_px(glossy, truth)
        inside = np.all((expected > 40) & (expected < [440, 260]), axis=1)
        for u, v in expected[inside]:
            window = glare[int(v) - 25 : int(v) + 26, int(u) - 25 : int(u) + 26]
            dv, du = np.unravel_index(np.argmax(window), window.shape)
            assert np.hypot(du - 25 + (u - int(u)), dv - 25 + (v - int(v))) < 4.0
            found += 1
        patches.append(_mirror_points_m(glossy, truth))
    assert found >= 2
    # A patch lies between camera and lamp, close to the camera: it travels over the floor with
    # the robot (0.9 of its way), not with the lamp.
    moved = np.linalg.norm(patches[1] - patches[0], axis=1)
    way = np.hypot(
        glossy.truth(25).x_m - glossy.truth(5).x_m, glossy.truth(25).y_m - glossy.truth(5).y_m
    )
    assert way > 0.15 and np.all(moved > 0.85 * way)
    saturating = Simulator(
        clean(size=(480, 300), laser=False, glare_peak_dn=320.0), seed=3, frames=40
    )
    assert np.any(saturating.render(5).min(axis=2) == 255)  # a saturated core


def _floor_points_robot(sim: Simulator, truth: FrameTruth, pixels: np.ndarray) -> np.ndarray:
    rays = sim.camera.pixel_rays(pixels)
    R, c = truth.T_world_camera[:3, :3], truth.T_world_camera[:3, 3]
    d = rays @ R.T
    world = c[:2] + (c[2] / -d[:, 2])[:, None] * d[:, :2]
    theta = np.radians(truth.pose.theta_deg)
    R_robot_world = np.array([[np.cos(theta), np.sin(theta)], [-np.sin(theta), np.cos(theta)]])
    return (world - [truth.pose.x_m, truth.pose.y_m]) @ R_robot_world.T


def test_the_robots_shadow_darkens_the_room_light_but_not_the_laser() -> None:
    base = Simulator(clean(size=(480, 300)), seed=3, frames=20)
    shaded = Simulator(clean(size=(480, 300), shadow_depth=0.4), seed=3, frames=20)
    truth = shaded.render_truth(FRAME)
    lit, dark = base.render(FRAME).astype(float), shaded.render(FRAME).astype(float)
    vv, uu = np.mgrid[0:300:3, 0:480:3]
    pixels = np.stack([uu.ravel(), vv.ravel()], axis=1).astype(float)
    robot = _floor_points_robot(shaded, truth, pixels)
    x0, x1, y0, y1 = shaded.cfg.shadow_box_robot_m
    pen = shaded.cfg.shadow_penumbra_m
    deep = (
        (robot[:, 0] > x0 + pen)
        & (robot[:, 0] < x1 - pen)
        & (robot[:, 1] > y0 + pen)
        & (robot[:, 1] < y1 - pen)
    )
    clear = (robot[:, 0] > x1 + pen) | (robot[:, 1] > y1 + pen)
    red_lit = lit[pixels[:, 1].astype(int), pixels[:, 0].astype(int), 2]
    red_dark = dark[pixels[:, 1].astype(int), pixels[:, 0].astype(int), 2]
    ratio = red_dark / np.maximum(red_lit, 1.0)
    assert deep.sum() > 50 and clear.sum() > 50
    assert np.median(ratio[deep]) == pytest.approx(0.6, abs=0.02)
    assert np.all(np.abs(ratio[clear & (red_lit > 30)] - 1.0) < 0.03)
    # The laser is its own light: the x arm behind the crosshair lies in the shadow, as bright.
    no_laser = Simulator(clean(size=(480, 300), laser=False, shadow_depth=0.4), seed=3, frames=20)
    behind = truth.project_world(
        np.array([truth.pose.x_m, truth.pose.y_m])
        - 0.1
        * np.array(
            [np.cos(np.radians(truth.pose.theta_deg)), np.sin(np.radians(truth.pose.theta_deg))]
        )
    )[0]
    u, v = np.round(behind).astype(int)
    added_shaded = (
        dark[v - 2 : v + 3, u - 2 : u + 3, 1].max()
        - no_laser.render(FRAME)[v - 2 : v + 3, u - 2 : u + 3, 1].astype(float).max()
    )
    assert added_shaded > 40


# ------------------------------------------------------------------ dust
def test_dust_speckles_the_floor_only_where_the_particles_lie() -> None:
    base = Simulator(clean(size=HALF, laser=False), seed=3, frames=20)
    dusty = Simulator(clean(size=HALF, laser=False, dust_per_m2=150.0), seed=3, frames=20)
    assert dusty.render_truth(FRAME).pose == base.truth(FRAME)
    truth = dusty.render_truth(FRAME)
    diff = dusty.render(FRAME).astype(float).mean(axis=2) - base.render(FRAME).astype(float).mean(
        axis=2
    )
    changed = np.abs(diff) > 3
    assert 0 < changed.mean() < 0.01
    assert (diff < -3).sum() > 5 and (diff > 3).sum() > 5  # dark grit and light lint
    near = np.zeros_like(changed)
    for particle in dusty.debris:
        px = truth.project_world(particle.outline_m)
        for u, v in px[np.all(np.isfinite(px), axis=1)]:
            if 0 <= u < HALF[0] and 0 <= v < HALF[1]:
                near[max(0, int(v) - 3) : int(v) + 4, max(0, int(u) - 3) : int(u) + 4] = True
    assert not np.any(changed & ~near)
