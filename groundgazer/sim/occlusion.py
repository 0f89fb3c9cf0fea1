"""Things that hide the floor: dark objects lying beside the path, and intruders from the image border.

Floor objects (``FloorObject``) are flat shapes in W that the renderer shades
like the floor (so they move with the floor and take the motion blur).
Intruders (``Intruder``) are dark shapes in image space that slide in from a
border for a while (a foot, a cable, the edge of a box held close to the lens);
they cover the laser too.  Both are drawn from the simulator's seed, so a frame
always shows the same occlusion whatever order frames are rendered in.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from groundgazer.sim.trajectory import Loop

OBJECT_KINDS = ("shoe", "box")


@dataclass(frozen=True)
class FloorObject:
    """A flat dark object on the floor: centre in W (m), long axis at ``angle_deg``, half extents (m)."""

    kind: str
    centre_m: tuple[float, float]
    angle_deg: float
    half_length_m: float
    half_width_m: float

    @property
    def radius_m(self) -> float:
        return math.hypot(self.half_length_m, self.half_width_m)

    def contains(self, x_m: np.ndarray, y_m: np.ndarray) -> np.ndarray:
        """Which world points (metres, any equal shapes) lie on the object; bool, same shape."""
        c, s = math.cos(math.radians(self.angle_deg)), math.sin(math.radians(self.angle_deg))
        dx = x_m - self.centre_m[0]
        dy = y_m - self.centre_m[1]
        along = (dx * c + dy * s) / self.half_length_m
        across = (dy * c - dx * s) / self.half_width_m
        if self.kind == "box":
            return (np.abs(along) < 1.0) & (np.abs(across) < 1.0)
        # A shoe sole: a super-ellipse, wider at the toe (along > 0) than at the heel.
        width = 0.78 + 0.22 * np.clip(along, -1.0, 1.0)
        return np.abs(along) ** 2.4 + np.abs(across / width) ** 2.4 < 1.0


def floor_objects_along(
    trajectory: Loop,
    *,
    per_m: float,
    offset_m: tuple[float, float],
    seed: int,
) -> tuple[FloorObject, ...]:
    """Objects beside one loop of the path: ``per_m`` per metre of path on average, ``offset_m`` from it."""
    if per_m <= 0:
        return ()
    rng = np.random.default_rng([int(seed), 0x0B1EC7])
    phi = trajectory.phi_table
    points = trajectory.point(phi[::50])
    length = float(np.sum(np.linalg.norm(np.diff(points, axis=0), axis=1)))
    count = max(1, round(per_m * length))
    objects = []
    for index in range(count):
        # Stratified along the loop: evenly spread, randomly placed within each stretch.
        at = phi[0] + (phi[-1] - phi[0]) * (index + rng.uniform()) / count
        point = trajectory.point(at)
        tangent = trajectory.tangent(at)
        normal = np.array([-tangent[1], tangent[0]]) / max(np.linalg.norm(tangent), 1e-12)
        kind = OBJECT_KINDS[int(rng.integers(len(OBJECT_KINDS)))]
        if kind == "shoe":
            half_length, half_width = rng.uniform(0.13, 0.15), rng.uniform(0.045, 0.055)
        else:
            half_length, half_width = rng.uniform(0.06, 0.2), rng.uniform(0.05, 0.15)
        distance = rng.uniform(*offset_m) + half_width
        centre = point + normal * distance * (1 if rng.uniform() < 0.5 else -1)
        objects.append(
            FloorObject(
                kind=kind,
                centre_m=(float(centre[0]), float(centre[1])),
                angle_deg=float(rng.uniform(-180, 180)),
                half_length_m=float(half_length),
                half_width_m=float(half_width),
            )
        )
    return tuple(objects)


@dataclass(frozen=True)
class Intruder:
    """A dark shape sliding in from an image border during [start_s, start_s + duration_s].

    ``side`` 0..3 = top, right, bottom, left; ``along`` where on that border
    (0..1); ``reach`` the deepest point, as a fraction of the image height;
    ``width_px`` its width; ``tilt_deg`` its lean from the border normal;
    ``shade`` its brightness relative to a dark grey (0.7..1.3).
    """

    start_s: float
    duration_s: float
    side: int
    along: float
    reach: float
    width_px: float
    tilt_deg: float
    shade: float = 1.0

    def depth_at(self, t: float) -> float:
        """How far in (fraction of image height) at time t: rises, stays, withdraws (0 outside)."""
        x = (t - self.start_s) / self.duration_s
        if not 0.0 < x < 1.0:
            return 0.0
        return self.reach * min(1.0, 4 * x, 4 * (1 - x))


def intruders_for(
    duration_s: float,
    *,
    per_s: float,
    duration_range_s: tuple[float, float],
    reach: tuple[float, float],
    deep_fraction: float,
    seed: int,
) -> tuple[Intruder, ...]:
    """A seeded list of intruder events over ``duration_s`` seconds (a Poisson process)."""
    if per_s <= 0 or duration_s <= 0:
        return ()
    rng = np.random.default_rng([int(seed), 0x1A7D])
    events = []
    t = float(rng.exponential(1.0 / per_s))
    while t < duration_s:
        deep = rng.uniform() < deep_fraction
        events.append(
            Intruder(
                start_s=t,
                duration_s=float(rng.uniform(*duration_range_s)),
                side=int(rng.integers(4)),
                along=float(rng.uniform(0.15, 0.85)),
                reach=float(rng.uniform(0.45, 0.55) if deep else rng.uniform(*reach)),
                width_px=float(rng.uniform(160, 420)),
                tilt_deg=float(rng.uniform(-25, 25)),
                shade=float(rng.uniform(0.7, 1.3)),
            )
        )
        t += float(rng.exponential(1.0 / per_s))
    return tuple(events)


def intruder_coverage(
    intruders: tuple[Intruder, ...], t: float, size: tuple[int, int]
) -> tuple[np.ndarray, float] | None:
    """Anti-aliased coverage (float32 ``(H, W)``, 0..1) of the intruders active at time t, and the
    shade of the first of them; None if none is active."""
    width, height = size
    active = [(item, item.depth_at(t)) for item in intruders]
    active = [(item, depth) for item, depth in active if depth > 0]
    if not active:
        return None
    mask = np.zeros((height, width), dtype=np.uint8)
    shift = 4  # sub-pixel vertex precision for cv2.fillPoly
    for item, depth in active:
        polygon = _intruder_polygon(item, depth * height, width, height)
        cv2.fillPoly(
            mask, [np.round(polygon * (1 << shift)).astype(np.int32)], 255, cv2.LINE_AA, shift
        )
    return mask.astype(np.float32) / 255.0, active[0][0].shade


def _intruder_polygon(item: Intruder, depth_px: float, width: int, height: int) -> np.ndarray:
    """A rounded tongue entering from the border: (N, 2) pixel vertices."""
    # Work in a frame where the border is y = 0 and the inside is +y; then map to the side.
    border_length = width if item.side in (0, 2) else height
    centre = item.along * border_length
    half = item.width_px / 2
    tilt = math.radians(item.tilt_deg)
    outside = -40.0
    tip = max(depth_px - half, 1.0)
    arc = np.linspace(0, np.pi, 16)
    direction = np.array([math.sin(tilt), math.cos(tilt)])  # into the image
    normal = np.array([math.cos(tilt), -math.sin(tilt)])
    tip_centre = np.array([centre, 0.0]) + direction * tip
    cap = tip_centre + half * (np.cos(arc)[:, None] * normal + np.sin(arc)[:, None] * direction)
    left_foot = [centre - half, outside]
    right_foot = [centre + half, outside]
    local = np.vstack([[right_foot], cap, [left_foot]])
    u, v = local[:, 0], local[:, 1]
    if item.side == 0:  # top
        return np.stack([u, v], axis=1)
    if item.side == 2:  # bottom
        return np.stack([u, height - 1 - v], axis=1)
    if item.side == 1:  # right
        return np.stack([width - 1 - v, u], axis=1)
    return np.stack([v, u], axis=1)  # left
