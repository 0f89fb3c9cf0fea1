"""Pure helpers of the viser 3D view: colours, floor and marker meshes, the camera footprint.

Frames: W is the floor frame (metres; x along columns, y along rows, z up),
R the robot frame (origin at the crosshair centre, x forward).  No viser
calls here; every function takes arrays or floor/rig objects and returns arrays.
"""

from __future__ import annotations

import math

import numpy as np

from groundgazer.floor import FloorMap
from groundgazer.poses import PoseStatus
from groundgazer.rig import Rig, topdown_from_mount

# Colours (RGB 0-255); the dashboard's CSS uses the same ones (static/dashboard.css).
FLOOR_RGB = {"blue": (35, 75, 175), "white": (244, 246, 250)}  # lit, the blue shows lighter
STATUS_RGB = {
    "measured": (34, 197, 94),
    "tracked": (15, 118, 110),
    "predicted": (245, 158, 11),
    "lost": (220, 38, 38),
    "unreadable": (100, 116, 139),
}
UNLABELED_RGB = (148, 163, 184)
MARKER_RGB = (30, 41, 59)
MARKER_TOP_RGB = (239, 68, 68)
LABEL_RGB = (217, 70, 239)
FOOTPRINT_RGB = (236, 72, 153)
STATUS_ORDER: tuple[str, ...] = tuple(str(s) for s in PoseStatus)


# --------------------------------------------------------------------------- pure geometry
def floor_meshes(floor: FloorMap, *, z_m: float = 0.0) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """The chessboard as one mesh per colour: ``{colour: (vertices (V,3) m in W, faces (F,3))}``.

    Two triangles per square, counter-clockwise seen from +z (front face up).
    """
    s = floor.square_size_m
    grid_i, grid_j = np.meshgrid(np.arange(floor.columns), np.arange(floor.rows), indexing="ij")
    ii, jj = grid_i.ravel(), grid_j.ravel()
    even = (ii + jj) % 2 == 0
    meshes: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    for colour, mask in ((floor.even_color, even), (floor.odd_color, ~even)):
        i, j = ii[mask], jj[mask]
        corners = np.stack(
            [np.stack(c, axis=-1) for c in ((i, j), (i + 1, j), (i + 1, j + 1), (i, j + 1))], axis=1
        )
        xy = corners.reshape(-1, 2).astype(np.float64) * s
        vertices = np.hstack([xy, np.full((len(xy), 1), z_m)])
        base = np.arange(len(i)) * 4
        faces = np.vstack(
            [np.stack([base, base + 1, base + 2], -1), np.stack([base, base + 2, base + 3], -1)]
        )
        meshes[colour] = (vertices, faces.astype(np.uint32))
    return meshes


def marker_geometry(
    floor: FloorMap, *, z_m: float = 0.001
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Marker outlines on the floor: ``(vertices (4M,3), faces (2M,3), top_edges (M,2,3))`` in W, metres.

    Each marker is a square of its printed size centred in its square, turned so
    that its top edge faces ``up_deg``; ``top_edges`` is that edge (for an
    orientation tick).
    """
    vertices, faces, top_edges = [], [], []
    for index, marker in enumerate(floor.markers):
        half = floor.marker_size_m(marker) / 2
        centre = marker.center_m(floor.square_size_m)
        a = math.radians(marker.up_deg - 90.0)  # up_deg 90: top edge faces +y, marker axis-aligned
        R = np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])
        local = np.array([[-half, -half], [half, -half], [half, half], [-half, half]])
        corners = local @ R.T + centre
        vertices.append(np.hstack([corners, np.full((4, 1), z_m)]))
        b = 4 * index
        faces += [[b, b + 1, b + 2], [b, b + 2, b + 3]]
        top_edges.append([[*corners[3], z_m + 0.001], [*corners[2], z_m + 0.001]])
    if not vertices:
        return np.zeros((0, 3)), np.zeros((0, 3), dtype=np.uint32), np.zeros((0, 2, 3))
    return (
        np.vstack(vertices),
        np.asarray(faces, dtype=np.uint32),
        np.asarray(top_edges, dtype=np.float64),
    )


def camera_footprint_robot_m(
    rig: Rig, *, samples_per_edge: int = 16, steps: int = 40, max_range_m: float = 1.0
) -> np.ndarray | None:
    """The floor region the camera sees, as a closed polygon in R (metres), shape ``(B,2)``.

    The image border is projected through the camera model and the top-down
    homography (``topdown.H_robot_normalized``, or the mount's exact one) to
    the floor.  Along each ray from the principal point to a border sample the
    farthest point that is still on the floor (same side of the horizon as the
    image centre) and within ``max_range_m`` is kept, so strong fisheyes that
    see the horizon give a clipped footprint instead of a flipped one.  None
    when the rig has neither a top-down calibration nor a mount.
    """
    topdown = (
        rig.topdown
        if rig.topdown is not None
        else (topdown_from_mount(rig.mount) if rig.mount else None)
    )
    if topdown is None:
        return None
    camera = rig.camera
    w, h = camera.width - 1.0, camera.height - 1.0
    t = np.linspace(0.0, 1.0, samples_per_edge, endpoint=False)
    border = np.vstack(
        [
            np.stack([t * w, np.zeros_like(t)], -1),
            np.stack([np.full_like(t, w), t * h], -1),
            np.stack([w - t * w, np.full_like(t, h)], -1),
            np.stack([np.zeros_like(t), h - t * h], -1),
        ]
    )
    centre_px = np.array([camera.K[0, 2], camera.K[1, 2]])
    fractions = np.linspace(0.0, 1.0, steps)[1:]
    pixels = centre_px + fractions[None, :, None] * (border[:, None, :] - centre_px)
    H = topdown.H_robot_normalized
    normalized = camera.undistort_normalized(np.vstack([centre_px[None], pixels.reshape(-1, 2)]))
    homogeneous = np.hstack([normalized, np.ones((len(normalized), 1))]) @ H.T
    w_centre = homogeneous[0, 2]
    if not np.isfinite(w_centre) or abs(w_centre) < 1e-12:
        return None
    with np.errstate(invalid="ignore", divide="ignore"):
        floor_m = homogeneous[:, :2] / homogeneous[:, 2:3]
        valid = (
            np.all(np.isfinite(homogeneous), axis=1)
            & (np.sign(homogeneous[:, 2]) == np.sign(w_centre))
            & (np.hypot(floor_m[:, 0], floor_m[:, 1]) <= max_range_m)
        )
    centre_m, ray_m, ray_valid = (
        floor_m[0],
        floor_m[1:].reshape(len(border), -1, 2),
        valid[1:].reshape(len(border), -1),
    )
    first_bad = np.where(ray_valid.all(axis=1), ray_valid.shape[1], np.argmin(ray_valid, axis=1))
    polygon = np.array([ray_m[b, k - 1] if k > 0 else centre_m for b, k in enumerate(first_bad)])
    return polygon


def yaw_wxyz(theta_deg: float) -> tuple[float, float, float, float]:
    """Quaternion (w, x, y, z) of a rotation by ``theta_deg`` about +z."""
    half = math.radians(theta_deg) / 2
    return (math.cos(half), 0.0, 0.0, math.sin(half))


def error_rgb(error_mm: np.ndarray) -> np.ndarray:
    """Colour ramp for position errors: 0 mm green, 1 mm amber, >= 3 mm red; NaN grey. ``(N,) -> (N,3)`` uint8."""
    e = np.asarray(error_mm, dtype=np.float64)
    stops_mm = np.array([0.0, 1.0, 3.0])
    stops_rgb = np.array(
        [STATUS_RGB["measured"], STATUS_RGB["predicted"], STATUS_RGB["lost"]], dtype=np.float64
    )
    clipped = np.clip(np.nan_to_num(e, nan=0.0), 0.0, stops_mm[-1])
    rgb = np.stack([np.interp(clipped, stops_mm, stops_rgb[:, c]) for c in range(3)], axis=-1)
    rgb[~np.isfinite(e)] = UNLABELED_RGB
    return rgb.astype(np.uint8)
