"""A clicked crosshair centre -> the intersection of the two laser lines fitted near the click.

Written for the labeler on its own (nothing from ``groundgazer.localize``):

1. **Laser light** (``laser_light``): the light a ridge adds over its
   surroundings, kept where it is the laser's (green on blue, saturating on
   white); grey print and QR codes vanish.
2. **Coarse lines**: a weighted Hough vote over lines passing within
   ``search_px`` of the click: the pair of strong lines, at least
   ``min_angle_deg`` apart, that cross within ``search_px`` of the click.
3. **Fit** (``labeler.refine.lines``): sub-pixel centres on cross-sections
   along both arms of each line (the centroid of the light's peak), each
   line the plane of its centres' viewing rays (a straight floor line through
   any lens), the crosshair where the planes meet; from there again.  Centres
   beside a blue/white step (the robot driving along the grid) are measured
   from green with the step taken out through red (``lines.edge_free_centre``);
   centres beside print (a QR code) are flagged.
4. **How sure**: from the centres' residuals about their lines, plus
   ``edge_sigma_px`` for a line that runs along a blue/white step.

A line running beside print loses its light into the print's edges and its centre moves
1-8 px: where the other line is clean, the print line takes its direction from it
(perpendicular on the floor, through the rig) and its offset from its clean stretch; where
that cannot be done the click is refused with the reason, so the person places P5 by eye.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np

from groundgazer.camera import CameraModel
from groundgazer.rig import Rig
from labeler.refine.lines import Crossing, FittedLine, LineFit, RayGeometry, Surface, fit_crossing
from labeler.refine.patch import Patch, cut_patch
from labeler.refine.result import Refinement, refused


@dataclass(frozen=True)
class CrosshairConfig:
    """Sizes in raw-frame pixels; light in the units of ``laser_light`` (0-100 per channel share)."""

    search_px: float = 8.0  # the lines must cross within this distance of the click
    ridge_px: int = 15  # top-hat size: wider than the laser line
    min_angle_deg: float = 30.0  # between the two lines
    # a refinement no surer than a careful click (one sigma, px) is no help: refused, so a
    # crossing that locked onto print or a wrong feature does not replace the click
    max_sigma_px: float = 1.5
    lines: LineFit = field(default_factory=LineFit)


def laser_light(patch: np.ndarray, *, ridge_px: int) -> tuple[np.ndarray, Surface]:
    """(h, w) float32 >= 0: the laser light of each pixel of a BGR patch, and its smoothed
    channels (``Surface``: red, which the green laser hardly changes, tells where a line runs
    along a blue/white edge and lets ``edge_free_centre`` take the step out of green; blue
    tells a blue square from black print).

    The light a ridge adds over its surroundings (white top-hat of each channel, summed), kept
    where the ridge is the laser's: green rather than grey ((dG - dR) / dG from 0.2 to 0.5:
    on blue the laser adds mostly green, dG 135 and dR 23 grey levels in the simulator's
    frames), or brighter than any print (green at 235-250 of 255: on white the laser saturates
    green and adds red and blue, a whitish ridge brighter than the paper).  Print and QR codes
    add grey ridges no brighter than the paper and vanish."""
    kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (ridge_px, ridge_px))
    smooth = [cv2.GaussianBlur(patch[..., c], (0, 0), 0.8) for c in range(3)]
    background = [cv2.morphologyEx(c, cv2.MORPH_OPEN, kernel) for c in smooth]
    green, red = smooth[1] - background[1], smooth[2] - background[2]
    greenness = (green - red) / np.maximum(green, 4.0)
    gate = np.maximum(
        np.clip((greenness - 0.2) / 0.3, 0.0, 1.0), np.clip((smooth[1] - 235.0) / 15.0, 0.0, 1.0)
    )
    # as a share of the headroom above the surface: the laser saturates on white (+35 to 255)
    # and adds +135 on blue; in shares (1.0 and 0.82) a line along a blue/white edge stays
    # nearly symmetric, so its centre is not pulled onto the blue side
    share = green / np.maximum(255.0 - background[1], 20.0)
    return (100.0 * share * gate).astype(np.float32), Surface(
        blue=smooth[0], green=smooth[1], red=smooth[2]
    )


def _hough_lines(
    light: np.ndarray, center: np.ndarray, config: CrosshairConfig
) -> list[tuple[float, float, float]]:
    """The two (angle_rad, rho_px, votes) lines of the light that best make a crosshair at the
    click: among the strongest lines passing within ``search_px + 3`` of ``center`` (patch px),
    the pair at least ``min_angle_deg`` apart, crossing within ``search_px`` of the click, whose
    weaker line is strongest.  Fewer than two when there is no such pair."""
    ys, xs = np.nonzero(light > config.lines.min_peak / 2.0)
    offsets = np.stack([xs, ys], axis=1) - center
    distance = np.hypot(offsets[:, 0], offsets[:, 1])
    keep = (distance >= config.lines.inner_px) & (distance <= config.lines.reach_px)
    # capped votes: a few bright blobs (the laser on black print) must not outvote faint arms
    weights = np.minimum(light[ys[keep], xs[keep]].astype(np.float64), 3.0 * config.lines.min_peak)
    offsets = offsets[keep]
    if len(weights) < config.lines.min_stations:
        return []
    angles = np.deg2rad(np.arange(0.0, 180.0, 1.0))
    limit = int(np.ceil(config.search_px + 3))
    rho = offsets @ np.stack([np.cos(angles), np.sin(angles)])  # (N, 180)
    bins = np.round(rho).astype(int) + limit
    inside = (bins >= 0) & (bins <= 2 * limit)
    width = 2 * limit + 1
    cells = (np.arange(len(angles))[None, :] * width + bins)[inside]
    counts = np.bincount(
        cells,
        weights=np.broadcast_to(weights[:, None], bins.shape)[inside],
        minlength=len(angles) * width,
    ).reshape(len(angles), width)
    votes = cv2.GaussianBlur(counts, (0, 0), 1.0)  # a line is a few px wide and a degree or two
    peaks = (votes == cv2.dilate(votes, np.ones((5, 5)))) & (votes > 0)
    order = np.argsort(votes[peaks])[::-1][:10]
    peak_rows, peak_cols = np.nonzero(peaks)
    lines = [
        (
            float(angles[peak_rows[i]]),
            float(peak_cols[i] - limit),
            float(votes[peak_rows[i], peak_cols[i]]),
        )
        for i in order
    ]
    best: tuple[float, list[tuple[float, float, float]]] = (0.0, lines[:1])
    for i, first in enumerate(lines):
        for second in lines[i + 1 :]:
            apart = abs((np.rad2deg(first[0] - second[0]) + 90.0) % 180.0 - 90.0)
            if apart < config.min_angle_deg:
                continue
            crossing = _intersect_2d([first[:2], second[:2]])
            if crossing is None or np.hypot(*crossing) > config.search_px + 1.0:
                continue
            score = min(first[2], second[2])
            if score > best[0]:
                best = (score, [first, second])
    return best[1]


def _intersect_2d(lines) -> np.ndarray | None:
    """Point where two (angle, rho) lines (x cos + y sin = rho) cross."""
    A = np.array([[np.cos(a), np.sin(a)] for a, _ in lines])
    if abs(np.linalg.det(A)) < 1e-6:
        return None
    return np.linalg.solve(A, np.array([r for _, r in lines]))


def _line_is_weak(line: FittedLine, config: CrosshairConfig) -> bool:
    """A line whose direction its clean centres hardly fix: mostly beside an edge, or its clean
    centres cover less than a quarter of the two arms' length."""
    clean = line.stations[line.clean]
    span = float(np.ptp(clean)) if len(clean) > 1 else 0.0
    return line.along_edge or span < 0.5 * config.lines.reach_px


def _perpendicular_rescue(
    crossing: Crossing, rig: Rig, patch: Patch, config: CrosshairConfig
) -> tuple[np.ndarray, np.ndarray] | None:
    """Where one laser line is weak (``_line_is_weak``) and the other is not: the weak line's
    direction from the strong one's, perpendicular on the floor (the laser projects a right-angled
    cross, along the robot's axes; through the rig's nominal calibration), its offset from its clean
    centres (median), and the crosshair where it meets the strong line.  The new centre (patch px)
    and covariance (px^2), or None when the prior does not apply."""
    weak = [_line_is_weak(line, config) for line in crossing.lines]
    if weak.count(True) != 1:
        return None
    strong_line, weak_line = (
        (crossing.lines[1], crossing.lines[0])
        if weak[0]
        else (crossing.lines[0], crossing.lines[1])
    )
    clean = weak_line.centres[weak_line.clean]
    if len(clean) < config.lines.min_clean_stations:
        return None
    center = patch.to_frame(crossing.center)
    on_strong = center + 20.0 * strong_line.direction
    floor = rig.robot_from_pixels(np.vstack([center, on_strong]))
    along = floor[1] - floor[0]
    across = np.array([-along[1], along[0]]) / max(float(np.hypot(*along)), 1e-12)
    toward = rig.pixels_from_robot(floor[:1] + 0.02 * across)[0] - center  # 2 cm on the floor
    if not np.all(np.isfinite(toward)) or np.hypot(*toward) < 1e-6:
        return None
    direction = toward / np.hypot(*toward)
    normal = np.array([-direction[1], direction[0]])
    offsets = (clean - crossing.center) @ normal
    offset = float(np.median(offsets))
    # weak line: x = c + offset n + t d; strong line: x = c + u e (locally straight)
    A = np.column_stack([direction, -strong_line.direction])
    if abs(np.linalg.det(A)) < 1e-6:
        return None
    t, _ = np.linalg.solve(A, -offset * normal)
    new_center = crossing.center + offset * normal + t * direction
    # the weak line's offset: the median's variance, and the prior's angle (0.3 deg) over the
    # distance from its clean centres to the crossing
    spread = 1.4826 * float(np.median(np.abs(offsets - offset))) + config.lines.sigma_floor_px
    lever = float(np.mean(np.abs((clean - new_center) @ direction)))
    weak_variance = (
        1.57
        * spread**2
        / max(len(clean) * config.lines.station_step_px / config.lines.correlation_px, 1.0)
    ) + (np.tan(np.radians(0.3)) * lever) ** 2
    strong_variance = float(strong_line.normal @ crossing.covariance_px2 @ strong_line.normal)
    normals = np.array([strong_line.normal, normal])
    inverse = np.linalg.inv(normals)
    covariance = inverse @ np.diag([strong_variance, weak_variance]) @ inverse.T
    return new_center, covariance


def refine_crosshair(
    image: np.ndarray,
    click_px,
    *,
    camera: CameraModel | None = None,
    rig: Rig | None = None,
    config: CrosshairConfig | None = None,
) -> Refinement:
    """The laser crosshair's centre nearest the click (raw-frame pixels), or the reason there is
    none.  ``image``: the raw frame, BGR uint8 (h, w, 3); ``camera``: the camera model, so lines
    are fitted where they are straight (recommended for a fisheye); ``rig`` (its camera is then
    used): also lets a line that an edge hides take its direction from the other one,
    perpendicular on the floor."""
    config = config or CrosshairConfig()
    if rig is not None:
        camera = rig.camera
    click = np.asarray(click_px, dtype=np.float64).reshape(2)
    if image.ndim != 3 or image.shape[2] != 3:
        return refused(
            "crosshair", click, "the crosshair needs a colour frame (the laser is green)"
        )
    radius = int(
        np.ceil(config.lines.reach_px + config.lines.profile_half_px + config.search_px + 4)
    )
    patch = cut_patch(image, click, radius)
    if patch is None:
        return refused("crosshair", click, "the click is outside the frame")
    light, surface = laser_light(patch.pixels, ridge_px=config.ridge_px)
    local = patch.to_patch(click)
    coarse = _hough_lines(light, local, config)
    if len(coarse) < 2:
        what = "no laser line" if not coarse else "only one laser line"
        return refused(
            "crosshair", click, f"{what} near the click: is the laser visible in this frame?"
        )
    center = _intersect_2d([(a, r) for a, r, _ in coarse])
    if center is None:
        return refused("crosshair", click, "the two laser lines near the click are parallel")
    center = center + local
    directions = [np.array([-np.sin(a), np.cos(a)]) for a, _, _ in coarse]
    crossing = fit_crossing(
        (light, light), surface, center, directions, RayGeometry(camera, patch), config.lines
    )
    if isinstance(crossing, str):
        if crossing == "parallel":
            return refused("crosshair", click, "the two laser lines near the click are parallel")
        return refused("crosshair", click, f"a laser line near the click is {crossing}")
    covariance = crossing.covariance_px2
    rescued = None
    if rig is not None and rig.topdown is not None:
        rescued = _perpendicular_rescue(crossing, rig, patch, config)
        if rescued is not None:
            center, covariance = rescued
        else:
            center = crossing.center
    else:
        center = crossing.center
    if rescued is None and any(line.along_edge for line in crossing.lines):
        # beside print (a QR code's modules) the light's centroid is pulled 1-8 px (simulator,
        # seed 21): better no refinement
        return refused(
            "crosshair",
            click,
            "a laser line runs along printed edges here (a marker), which hide its centre: zoom in "
            "and place P5 by eye (K keeps your click)",
            along_edge=[line.along_edge for line in crossing.lines],
        )
    shift = float(np.hypot(*(center - local)))
    if shift > config.search_px + 1.0:
        return refused(
            "crosshair",
            click,
            f"the laser lines cross {shift:.1f} px from the click, more than {config.search_px:g} px: click nearer the centre",
        )
    if crossing.angle_deg < config.min_angle_deg:
        return refused(
            "crosshair",
            click,
            f"the two laser lines near the click are only {crossing.angle_deg:.0f} deg apart",
        )
    sigma_px = float(np.sqrt(max(np.trace(covariance), 0.0) / 2.0))
    if sigma_px > config.max_sigma_px:
        return refused(
            "crosshair",
            click,
            f"the laser lines here are too unsure to refine (+-{sigma_px:.1f} px: their arms "
            "disagree, print or a wrong feature?): zoom in and place P5 by eye (K keeps your click)",
            arm_gaps_px=[round(g, 3) for g in crossing.arm_gaps_px],
        )
    return Refinement(
        "crosshair",
        click,
        patch.to_frame(center),
        covariance,
        crossing.residual_px,
        details={
            "centres": [int(len(line.centres)) for line in crossing.lines],
            "along_edge": [line.along_edge for line in crossing.lines],
            "along_step": [line.along_step for line in crossing.lines],
            "angle_deg": round(crossing.angle_deg, 2),
            "arm_gaps_px": [round(g, 3) for g in crossing.arm_gaps_px],
            "camera": camera is not None,
            "perpendicular_prior": rescued is not None,
        },
    )
