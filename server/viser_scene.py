"""The viser 3D view of a run: the chessboard floor, its markers, the robot and the trajectory.

viser's world frame is GroundGazer's floor frame W (metres; x along columns,
y along rows, z up), so pose positions go into the scene as they are.  The
robot node ``/robot`` is the robot frame R (origin at the crosshair centre,
x forward); its children (heading arrow, camera footprint) are drawn in R.

Started by the app's lifespan: ``start_viser(settings, manager) -> ViserHandle``
(``.stop()``, ``.url``, ``.port``).  One follower thread owns every scene
update and ticks at most ``1 / tick_s`` times a second (10 Hz): new poses are
appended as one batch per tick, so the message rate to browsers is bounded
whatever the localizer's frame rate.  The trajectory is split into chunks of
``CHUNK_SEGMENTS`` line segments; only the chunk that changed is re-sent, so
an update costs at most one chunk however long the run is.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np
import viser

from groundgazer.floor import FloorMap
from groundgazer.poses import Pose, PoseStatus
from groundgazer.rig import Rig, topdown_from_mount

log = logging.getLogger(__name__)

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
TRAJECTORY_Z_M = 0.003  # lift lines above the floor mesh so they never z-fight with it
CHUNK_SEGMENTS = 4096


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


# --------------------------------------------------------------------------- trajectory storage
class Track:
    """A run's poses as growable columns (NaN where a frame has no pose); one entry per frame row."""

    def __init__(self) -> None:
        self.frame = np.zeros(0, dtype=np.int64)
        self.t = np.zeros(0)
        self.x_m = np.zeros(0)
        self.y_m = np.zeros(0)
        self.theta_deg = np.zeros(0)
        self.status = np.zeros(0, dtype=np.int8)  # index into STATUS_ORDER

    def __len__(self) -> int:
        return len(self.frame)

    def extend(self, poses: Sequence[Pose]) -> None:
        if not poses:
            return

        def col(values: list[float | None]) -> np.ndarray:
            return np.array([np.nan if v is None else v for v in values], dtype=np.float64)

        self.frame = np.concatenate(
            [self.frame, np.array([p.frame for p in poses], dtype=np.int64)]
        )
        self.t = np.concatenate([self.t, np.array([p.t for p in poses], dtype=np.float64)])
        self.x_m = np.concatenate([self.x_m, col([p.x_m for p in poses])])
        self.y_m = np.concatenate([self.y_m, col([p.y_m for p in poses])])
        self.theta_deg = np.concatenate([self.theta_deg, col([p.theta_deg for p in poses])])
        codes = [STATUS_ORDER.index(str(p.status)) for p in poses]
        self.status = np.concatenate([self.status, np.array(codes, dtype=np.int8)])

    @property
    def last_frame(self) -> int:
        return int(self.frame[-1]) if len(self) else -1

    def last_pose_index(self, upto: int) -> int | None:
        """Index of the last row before ``upto`` that has a position, or None."""
        has = np.isfinite(self.x_m[:upto])
        hits = np.flatnonzero(has)
        return int(hits[-1]) if len(hits) else None


@dataclass
class _Chunk:
    handle: Any | None = None
    sent: int = 0  # segments of this chunk's range currently drawn
    visible: bool = True


# --------------------------------------------------------------------------- scene nodes
class TrajectoryScene:
    """The scene nodes of one viser server: floor, markers, robot, trajectory, labels.

    Not thread-safe: call it from one thread (the follower's).
    """

    def __init__(self, server: viser.ViserServer, *, chunk_segments: int = CHUNK_SEGMENTS) -> None:
        if chunk_segments < 1:
            raise ValueError(f"chunk_segments must be >= 1, got {chunk_segments}")
        self.server = server
        self.chunk_segments = chunk_segments
        self.track = Track()
        self.colour_by = "status"
        self.nodes: dict[str, Any] = {}
        self._chunks: list[_Chunk] = []
        self._errors_mm: np.ndarray | None = None  # per track row, NaN where unknown
        self._error_frames: np.ndarray | None = None
        self._error_values_mm: np.ndarray | None = None
        self.floor: FloorMap | None = None
        server.scene.set_up_direction("+z")

    # ---- floor and markers
    def show_floor(self, floor: FloorMap) -> None:
        """Draw the chessboard (two meshes) and the markers with their payloads; replaces an earlier floor."""
        if floor == self.floor:
            return
        self._remove_prefix("/floor")
        scene = self.server.scene
        for colour, (vertices, faces) in floor_meshes(floor).items():
            self.nodes[f"/floor/{colour}"] = scene.add_mesh_simple(
                f"/floor/{colour}",
                vertices,
                faces,
                color=FLOOR_RGB[colour],
                flat_shading=True,
                side="double",
                cast_shadow=False,
                receive_shadow=False,
            )
        vertices, faces, top_edges = marker_geometry(floor)
        if len(faces):
            self.nodes["/floor/markers"] = scene.add_mesh_simple(
                "/floor/markers",
                vertices,
                faces,
                color=MARKER_RGB,
                flat_shading=True,
                side="double",
                cast_shadow=False,
                receive_shadow=False,
            )
            self.nodes["/floor/marker_tops"] = scene.add_line_segments(
                "/floor/marker_tops",
                top_edges,
                MARKER_TOP_RGB,
                thickness=2.0,
                thickness_units="screen",
            )
        for index, marker in enumerate(floor.markers):
            cx, cy = marker.center_m(floor.square_size_m)
            below_m = (
                0.5 * floor.marker_size_m(marker) + 0.005
            )  # under the marker, which stays visible
            name = f"/floor/payloads/{index}"
            self.nodes[name] = scene.add_label(
                name,
                marker.payload,
                position=(cx, cy - below_m, 0.01),
                font_size_mode="scene",
                font_scene_height=0.025,
                anchor="top-center",
            )
        self.nodes["/floor/origin"] = scene.add_frame(
            "/floor/origin", axes_length=0.2, axes_radius=0.004
        )
        width_m, height_m = floor.size_m
        # From behind the floor's near edge, looking down at about 55 degrees: the whole board fills the view.
        self.server.initial_camera.look_at = (width_m / 2, 0.45 * height_m, 0.0)
        self.server.initial_camera.position = (
            width_m / 2,
            -0.15 * height_m,
            0.65 * max(width_m, height_m),
        )
        self.floor = floor

    # ---- robot
    def show_rig(self, rig: Rig | None) -> None:
        """Draw the robot frame with its heading arrow and the camera footprint (if the rig allows)."""
        scene = self.server.scene
        if "/robot" not in self.nodes:
            self.nodes["/robot"] = scene.add_frame(
                "/robot", axes_length=0.08, axes_radius=0.004, visible=False
            )
            self.nodes["/robot/heading"] = scene.add_arrows(
                "/robot/heading",
                np.array([[[0.0, 0.0, 0.01], [0.25, 0.0, 0.01]]]),
                (220, 38, 38),
                shaft_radius=0.006,
                head_radius=0.018,
                head_length=0.05,
            )
        if "/robot/footprint" in self.nodes:
            self.nodes.pop("/robot/footprint").remove()
        footprint = camera_footprint_robot_m(rig) if rig is not None else None
        if footprint is not None and len(footprint) >= 3:
            loop = np.hstack([footprint, np.full((len(footprint), 1), 0.005)])
            segments = np.stack([loop, np.roll(loop, -1, axis=0)], axis=1)
            self.nodes["/robot/footprint"] = scene.add_line_segments(
                "/robot/footprint", segments, FOOTPRINT_RGB, thickness=2.0, thickness_units="screen"
            )

    def show_robot(self, pose: Pose | None) -> None:
        """Move the robot to a pose (hidden when None)."""
        robot = self.nodes.get("/robot")
        if robot is None:
            self.show_rig(None)
            robot = self.nodes["/robot"]
        if pose is None or not pose.has_pose:
            robot.visible = False
            return
        with self.server.atomic():
            robot.position = (pose.x_m, pose.y_m, 0.0)
            robot.wxyz = yaw_wxyz(pose.theta_deg or 0.0)
            robot.visible = True

    def robot_pose_at(self, upto: int) -> Pose | None:
        """The last pose with a position among the first ``upto`` track rows."""
        k = self.track.last_pose_index(upto)
        if k is None:
            return None
        tr = self.track
        return Pose(
            int(tr.frame[k]),
            float(tr.t[k]),
            float(tr.x_m[k]),
            float(tr.y_m[k]),
            float(tr.theta_deg[k]),
            PoseStatus(STATUS_ORDER[tr.status[k]]),
        )

    # ---- trajectory
    def clear_trajectory(self) -> None:
        for chunk in self._chunks:
            if chunk.handle is not None:
                chunk.handle.remove()
        self._chunks = []
        self.track = Track()
        self._errors_mm = None
        self._remove_prefix("/labels")

    def append_poses(self, poses: Sequence[Pose]) -> None:
        """Add poses (ordered by frame) to the track; call ``render_trajectory`` to send them."""
        self.track.extend(poses)
        if self._error_frames is not None:
            self._errors_mm = self._interpolated_errors()

    def set_colour_mode(self, mode: str) -> None:
        """``status`` or ``error`` (error needs ``set_errors`` first; rows without an error are grey)."""
        if mode not in ("status", "error"):
            raise ValueError(f"colour mode must be status or error, got {mode!r}")
        if mode != self.colour_by:
            self.colour_by = mode
            for chunk in self._chunks:
                chunk.sent = -1  # stale: resend on the next render

    def set_errors(self, frames: np.ndarray, error_mm: np.ndarray) -> None:
        """Position errors (mm) at labelled frames; between labelled frames they are interpolated linearly
        in frame number for colouring, outside the labelled range rows stay grey."""
        order = np.argsort(frames)
        self._error_frames = np.asarray(frames, dtype=np.float64)[order]
        self._error_values_mm = np.asarray(error_mm, dtype=np.float64)[order]
        self._errors_mm = self._interpolated_errors()
        if self.colour_by == "error":
            for chunk in self._chunks:
                chunk.sent = -1

    def _interpolated_errors(self) -> np.ndarray | None:
        if (
            self._error_frames is None
            or self._error_values_mm is None
            or not len(self._error_frames)
        ):
            return None
        f = self.track.frame.astype(np.float64)
        e = np.interp(f, self._error_frames, self._error_values_mm)
        e[(f < self._error_frames[0]) | (f > self._error_frames[-1])] = np.nan
        return e

    def render_trajectory(self, upto: int | None = None) -> int:
        """Draw the segments between the first ``upto`` track rows (all when None); returns chunks sent.

        Segment k joins rows k and k+1 when both have a position; its colour is
        row k+1's status (or error).  Unchanged chunks are not re-sent.
        """
        n_rows = len(self.track) if upto is None else max(0, min(upto, len(self.track)))
        n_segments = max(0, n_rows - 1)
        needed = math.ceil(n_segments / self.chunk_segments)
        while len(self._chunks) < needed:
            self._chunks.append(_Chunk())
        sent = 0
        for k, chunk in enumerate(self._chunks):
            want = min(max(n_segments - k * self.chunk_segments, 0), self.chunk_segments)
            if want == 0:
                if chunk.handle is not None and chunk.visible:
                    chunk.handle.visible = False
                    chunk.visible = False
                continue
            if want != chunk.sent:
                self._send_chunk(k, want)
                sent += 1
            elif chunk.handle is not None and not chunk.visible:
                chunk.handle.visible = True
                chunk.visible = True
        return sent

    def _send_chunk(self, k: int, count: int) -> None:
        chunk = self._chunks[k]
        start = k * self.chunk_segments
        rows = np.arange(start, start + count)
        tr = self.track
        ok = np.isfinite(tr.x_m[rows]) & np.isfinite(tr.x_m[rows + 1])
        a, b = rows[ok], rows[ok] + 1
        name = f"/trajectory/{k:05d}"
        if len(a) == 0:
            if chunk.handle is not None:
                chunk.handle.remove()
            chunk.handle, chunk.sent, chunk.visible = None, count, True
            return
        z = np.full(len(a), TRAJECTORY_Z_M)
        points = np.stack(
            [np.stack([tr.x_m[a], tr.y_m[a], z], -1), np.stack([tr.x_m[b], tr.y_m[b], z], -1)],
            axis=1,
        )
        if self.colour_by == "error" and self._errors_mm is not None:
            rgb = error_rgb(self._errors_mm[b])
        else:
            palette = np.array([STATUS_RGB[s] for s in STATUS_ORDER], dtype=np.uint8)
            rgb = palette[tr.status[b]]
        colours = np.repeat(rgb[:, None, :], 2, axis=1)
        # Re-adding under the same name replaces the node in one message.
        chunk.handle = self.server.scene.add_line_segments(
            name, points, colours, thickness=4.0, thickness_units="screen"
        )
        chunk.sent, chunk.visible = count, True

    @property
    def segment_count(self) -> int:
        """Line segments currently drawn (all chunks)."""
        return sum(len(c.handle.points) for c in self._chunks if c.handle is not None and c.visible)

    # ---- labels
    def show_labels(self, labels: Sequence[LabelMark]) -> None:
        """Labelled positions as points, each joined to the estimate of its frame by a short line."""
        self._remove_prefix("/labels")
        if not labels:
            return
        z = TRAJECTORY_Z_M + 0.002
        label_xyz = np.array([[m.x_m, m.y_m, z] for m in labels])
        self.nodes["/labels/points"] = self.server.scene.add_point_cloud(
            "/labels/points",
            label_xyz,
            LABEL_RGB,
            point_size=0.012,
            point_shape="circle",
            precision="float32",
        )
        index = {int(f): k for k, f in enumerate(self.track.frame)}
        pairs = []
        for mark in labels:
            k = index.get(mark.frame)
            if k is not None and np.isfinite(self.track.x_m[k]):
                pairs.append([[mark.x_m, mark.y_m, z], [self.track.x_m[k], self.track.y_m[k], z]])
        if pairs:
            self.nodes["/labels/offsets"] = self.server.scene.add_line_segments(
                "/labels/offsets",
                np.asarray(pairs),
                LABEL_RGB,
                thickness=2.0,
                thickness_units="screen",
            )

    def label_errors_mm(self, labels: Sequence[LabelMark]) -> tuple[np.ndarray, np.ndarray]:
        """Position error |estimate - label| (mm) of each labelled frame the track has a pose for:
        ``(frames (K,), errors (K,))``; a mark's own ``error_mm`` wins when given."""
        index = {int(f): k for k, f in enumerate(self.track.frame)}
        frames, errors = [], []
        for mark in labels:
            k = index.get(mark.frame)
            if mark.error_mm is not None:
                frames.append(mark.frame)
                errors.append(mark.error_mm)
            elif k is not None and np.isfinite(self.track.x_m[k]):
                frames.append(mark.frame)
                errors.append(
                    1000.0 * math.hypot(self.track.x_m[k] - mark.x_m, self.track.y_m[k] - mark.y_m)
                )
        return np.asarray(frames, dtype=np.int64), np.asarray(errors, dtype=np.float64)

    def _remove_prefix(self, prefix: str) -> None:
        for name in [n for n in self.nodes if n == prefix or n.startswith(prefix + "/")]:
            self.nodes.pop(name).remove()


@dataclass(frozen=True)
class LabelMark:
    """A person's label of one frame: the labelled position in W (m) and, if known, the estimate's error (mm)."""

    frame: int
    x_m: float
    y_m: float
    theta_deg: float | None = None
    error_mm: float | None = None


# --------------------------------------------------------------------------- where runs come from
@dataclass(frozen=True)
class RunSummary:
    """What the follower needs to know about a run."""

    id: int
    name: str
    status: str
    source: str = ""
    anchored_at_frame: int | None = None

    @property
    def running(self) -> bool:
        return self.status == "running"

    @property
    def title(self) -> str:
        return f"#{self.id} {self.name or self.source}".strip()


class RunData(Protocol):
    """The follower's view of the server's runs (``DatabaseRunData`` reads the SQLite database)."""

    def list_runs(self) -> list[RunSummary]:
        """Runs, newest first."""
        ...

    def poses(self, run_id: int, *, after_frame: int, limit: int) -> list[Pose]:
        """Up to ``limit`` pose rows with ``frame > after_frame``, in frame order."""
        ...

    def floor(self, run_id: int) -> FloorMap | None: ...

    def rig(self, run_id: int) -> Rig | None: ...

    def labels(self, run_id: int) -> list[LabelMark]:
        """The run's active labels (empty when there are none or the labeler is not installed)."""
        ...

    def revision(self, run_id: int) -> int:
        """Bumps whenever the run's stored history was revised (re-anchoring)."""
        ...


# --------------------------------------------------------------------------- the follower
AUTO_CHOICE = "Newest running run"


@dataclass
class _FollowState:
    run: RunSummary | None = None
    replay_t_s: float | None = None  # slider value applied last (seconds from the run's first pose)
    reload_at: float | None = (
        None  # monotonic time at which to reload the whole history (re-anchoring)
    )
    revision: int = 0  # the data's revision of the run when it was loaded
    labels_at: float = 0.0
    runs_at: float = -1e9
    runs: list[RunSummary] = field(default_factory=list)
    labels: list[LabelMark] = field(default_factory=list)


class RunFollower:
    """Keeps a ``TrajectoryScene`` in step with one run: the GUI's choice, by default the newest running run.

    A live run's new poses are appended once per tick (``tick_s``, default 0.1 s:
    at most 10 updates a second); a finished run is loaded whole and replayed
    with the time slider.  ``tick()`` does one step (tests call it directly);
    ``start()`` runs it on a daemon thread until ``stop()``.
    """

    def __init__(
        self,
        server: viser.ViserServer,
        data: RunData,
        *,
        tick_s: float = 0.1,
        runs_refresh_s: float = 2.0,
        labels_refresh_s: float = 10.0,
        page_size: int = 20_000,
        reload_delay_s: float = 1.0,
    ) -> None:
        self.server = server
        self.data = data
        self.scene = TrajectoryScene(server)
        self.tick_s = tick_s
        self.runs_refresh_s = runs_refresh_s
        self.labels_refresh_s = labels_refresh_s
        self.page_size = page_size
        self.reload_delay_s = (
            reload_delay_s  # > the recorder's flush interval: the revision is on disk by then
        )
        self.state = _FollowState()
        self._lock = threading.Lock()
        self._chosen: str = AUTO_CHOICE  # the GUI's run choice (an option string)
        self._colour_choice = "status"
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._option_ids: dict[str, int] = {}
        self._build_gui()

    # ---- GUI
    def _build_gui(self) -> None:
        gui = self.server.gui
        # Docked to the right edge (not floating over the floor); no share button (labs are offline).
        gui.configure_theme(
            show_share_button=False, brand_color=(37, 99, 235), control_width="medium"
        )
        gui.main_panel.dock_right()
        gui.add_markdown("**GroundGazer** · trajectory on the floor grid")
        self.run_dropdown = gui.add_dropdown("Run", (AUTO_CHOICE,), initial_value=AUTO_CHOICE)
        self.colour_dropdown = gui.add_dropdown(
            "Colour by",
            ("status", "error"),
            initial_value="status",
            hint="error: needs labels for this run",
        )
        self.time_slider = gui.add_slider(
            "Time (s)",
            min=0.0,
            max=1.0,
            step=0.1,
            initial_value=1.0,
            disabled=True,
            hint="replay a finished run",
        )
        self.info = gui.add_markdown("Waiting for a run…")
        swatches = "".join(
            f'<span style="display:inline-flex;align-items:center;margin-right:10px">'
            f'<span style="width:10px;height:10px;border-radius:2px;margin-right:4px;background:rgb{rgb}"></span>{name}</span>'
            for name, rgb in STATUS_RGB.items()
        )
        gui.add_html(f'<div style="font-size:12px;line-height:1.8">{swatches}</div>')

        @self.run_dropdown.on_update
        def _(event: Any) -> None:
            if event.client is not None:  # a person chose; programmatic updates have no client
                with self._lock:
                    self._chosen = self.run_dropdown.value

        @self.colour_dropdown.on_update
        def _(event: Any) -> None:
            if event.client is not None:
                with self._lock:
                    self._colour_choice = self.colour_dropdown.value

    def _option(self, run: RunSummary) -> str:
        return f"{run.title} · {run.status}"

    def _update_run_options(self, runs: list[RunSummary]) -> None:
        options = [AUTO_CHOICE] + [self._option(r) for r in runs]
        with self._lock:
            chosen_id = self._option_ids.get(self._chosen)
            self._option_ids = {self._option(r): r.id for r in runs}
            if chosen_id is not None:  # keep the person's choice when its status text changes
                self._chosen = next(
                    (o for o, i in self._option_ids.items() if i == chosen_id), AUTO_CHOICE
                )
            chosen = self._chosen
        if tuple(options) != tuple(self.run_dropdown.options):
            self.run_dropdown.options = options
        if self.run_dropdown.value != chosen:
            self.run_dropdown.value = chosen  # type: ignore[misc]  # viser types the setter on a generic base

    # ---- lifecycle
    def start(self) -> None:
        self._thread = threading.Thread(target=self._loop, name="viser-follower", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)

    def _loop(self) -> None:
        while not self._stop.is_set():
            began = time.monotonic()
            try:
                self.tick()
            except Exception:  # the view must survive a bad row or a database hiccup
                log.exception("viser follower: update failed")
            self._stop.wait(max(0.0, self.tick_s - (time.monotonic() - began)))

    # ---- one step
    def choose(self, choice: str | int | None) -> None:
        """Follow a run by id (None: the newest running run), as if chosen in the GUI."""
        with self._lock:
            if choice is None:
                self._chosen = AUTO_CHOICE
            elif isinstance(choice, int):
                self._chosen = next(
                    (o for o, i in self._option_ids.items() if i == choice), f"#{choice}"
                )
                self._option_ids.setdefault(self._chosen, choice)
            else:
                self._chosen = choice

    def tick(self) -> None:
        now = time.monotonic()
        state = self.state
        if now - state.runs_at >= self.runs_refresh_s:
            state.runs = self.data.list_runs()
            state.runs_at = now
            self._update_run_options(state.runs)
        target = self._target_run(state.runs)
        if target is None:
            return
        current = state.run
        if current is None or target.id != current.id:
            self._load(target)
        elif state.reload_at is None and (
            self.data.revision(target.id) != state.revision
            or target.anchored_at_frame != current.anchored_at_frame
        ):
            # The stored history was revised (re-anchored): reload it once the recorder has flushed.
            state.reload_at = now + self.reload_delay_s
        if state.reload_at is not None and now >= state.reload_at:
            self._load(target)
        state.run = target
        self._apply_colour_choice()
        if now - state.labels_at >= self.labels_refresh_s:
            state.labels_at = now
            self._refresh_labels(target.id)
        if target.running:
            self._follow_live(target)
        else:
            self._replay(target)

    def _target_run(self, runs: list[RunSummary]) -> RunSummary | None:
        with self._lock:
            chosen = self._chosen
            chosen_id = self._option_ids.get(chosen)
        if chosen != AUTO_CHOICE and chosen_id is not None:
            found = next((r for r in runs if r.id == chosen_id), None)
            if found is not None:
                return found
        running = [r for r in runs if r.running]
        if running:
            return running[0]
        # Nothing is running: keep showing the run we have (e.g. the one that just finished), else the newest.
        if self.state.run is not None:
            return next((r for r in runs if r.id == self.state.run.id), runs[0] if runs else None)
        return runs[0] if runs else None

    def _load(self, run: RunSummary) -> None:
        state = self.state
        state.reload_at = None
        state.revision = self.data.revision(run.id)
        state.labels = []
        state.replay_t_s = None
        state.labels_at = 0.0
        floor = self.data.floor(run.id)
        if floor is not None:
            self.scene.show_floor(floor)
        self.scene.show_rig(self.data.rig(run.id))
        self.scene.clear_trajectory()
        while True:
            page = self.data.poses(
                run.id, after_frame=self.scene.track.last_frame, limit=self.page_size
            )
            self.scene.append_poses(page)
            if len(page) < self.page_size:
                break
        self.scene.render_trajectory()
        self.scene.show_robot(self.scene.robot_pose_at(len(self.scene.track)))
        log.info("viser: showing run %s (%d poses)", run.id, len(self.scene.track))

    def _follow_live(self, run: RunSummary) -> None:
        new = self.data.poses(run.id, after_frame=self.scene.track.last_frame, limit=self.page_size)
        if new:
            self.scene.append_poses(new)
            self.scene.render_trajectory()
            self.scene.show_robot(self.scene.robot_pose_at(len(self.scene.track)))
        self.time_slider.disabled = True
        duration = self._duration_s()
        if duration - self.time_slider.max > 1.0 or self.time_slider.max > duration + 1e-9:
            self._set_slider(duration)
        self._show_info(run, len(self.scene.track))

    def _replay(self, run: RunSummary) -> None:
        duration = self._duration_s()
        if self.time_slider.disabled or abs(self.time_slider.max - duration) > 1e-6:
            self.time_slider.disabled = False
            self._set_slider(duration)
            self.state.replay_t_s = None
        value = float(self.time_slider.value)
        if self.state.replay_t_s is not None and value == self.state.replay_t_s:
            return
        self.state.replay_t_s = value
        track = self.scene.track
        upto = (
            int(np.searchsorted(track.t, track.t[0] + value + 1e-9, side="right"))
            if len(track)
            else 0
        )
        self.scene.render_trajectory(upto)
        self.scene.show_robot(self.scene.robot_pose_at(upto))
        self._show_info(run, upto)

    def _set_slider(self, duration: float) -> None:
        top = max(duration, 0.1)
        self.time_slider.step = 0.1 if top > 1.0 else 0.01
        self.time_slider.max = top
        self.time_slider.value = top  # type: ignore[misc]  # viser types the setter on a generic base

    def _duration_s(self) -> float:
        t = self.scene.track.t
        return float(t[-1] - t[0]) if len(t) else 0.0

    def _apply_colour_choice(self) -> None:
        with self._lock:
            mode = self._colour_choice
        if mode != self.scene.colour_by:
            self.scene.set_colour_mode(mode)

    def _refresh_labels(self, run_id: int) -> None:
        marks = self.data.labels(run_id)
        if marks == self.state.labels:
            return
        self.state.labels = marks
        self.scene.show_labels(marks)
        frames, errors = self.scene.label_errors_mm(marks)
        if len(frames):
            self.scene.set_errors(frames, errors)

    def _show_info(self, run: RunSummary, upto: int) -> None:
        pose = self.scene.robot_pose_at(upto)
        if pose is None or not pose.has_pose:
            where = "no pose yet"
        else:
            x_mm, y_mm = 1000 * (pose.x_m or 0.0), 1000 * (pose.y_m or 0.0)
            where = f"x {x_mm:.1f} mm · y {y_mm:.1f} mm · θ {pose.theta_deg or 0.0:.2f}°"
        status = STATUS_ORDER[self.scene.track.status[upto - 1]] if upto else "—"
        mode = "live" if run.running else "replay"
        text = f"**{run.title}** ({mode}, {run.status})  \n{upto} frames · last {status}  \n{where}"
        if self.info.content != text:
            self.info.content = text


# --------------------------------------------------------------------------- the server's database
class LiveBuffer:
    """The newest poses of each run, fed by the run manager's listener (``manager.add_listener``).

    The recorder writes poses to the database every ``pose_flush_interval_s``;
    this buffer bridges that lag so the 3D view moves with the live stream.
    ``revision(run_id)`` counts re-anchorings (the stored history changed).
    """

    def __init__(self, *, per_run: int = 4000) -> None:
        self._lock = threading.Lock()
        self._poses: dict[int, deque[Pose]] = {}
        self._revisions: dict[int, int] = {}
        self.per_run = per_run

    def __call__(self, message: dict) -> None:
        """The listener: called from a run's worker thread; quick and never raises for a bad message."""
        kind, run_id = message.get("type"), message.get("run_id")
        if not isinstance(run_id, int):
            return
        if kind == "pose":
            try:
                pose = _pose_from_message(message)
            except (KeyError, TypeError, ValueError):
                return
            with self._lock:
                self._poses.setdefault(run_id, deque(maxlen=self.per_run)).append(pose)
        elif kind == "reanchor":
            frame = int(message.get("frame", 0))
            with self._lock:
                kept = [
                    p for p in self._poses.get(run_id, ()) if p.frame >= frame
                ]  # earlier ones were revised
                self._poses[run_id] = deque(kept, maxlen=self.per_run)
                self._revisions[run_id] = self._revisions.get(run_id, 0) + 1

    def since(self, run_id: int, after_frame: int) -> tuple[list[Pose], bool]:
        """Buffered poses with ``frame > after_frame``, and whether the buffer reaches back that far."""
        with self._lock:
            poses = list(self._poses.get(run_id, ()))
        if not poses:
            return [], False
        complete = poses[0].frame <= after_frame + 1
        return [p for p in poses if p.frame > after_frame], complete

    def revision(self, run_id: int) -> int:
        with self._lock:
            return self._revisions.get(run_id, 0)


def _pose_from_message(message: dict) -> Pose:
    si, sj = message.get("square_i"), message.get("square_j")
    return Pose(
        int(message["frame"]),
        float(message["t"]),
        message.get("x_m"),
        message.get("y_m"),
        message.get("theta_deg"),
        PoseStatus(message["status"]),
        bool(message.get("anchored", True)),
        None if si is None or sj is None else (int(si), int(sj)),
    )


class DatabaseRunData:
    """``RunData`` over the server's SQLite database plus the manager's live messages.

    Uses the manager's engine (or opens one on ``settings.db_path``), its
    ``add_listener`` for live poses (see ``LiveBuffer``) and ``rig_and_floor``;
    without a manager it reads the database only (a live run then shows up
    ``pose_flush_interval_s`` late).
    """

    def __init__(self, settings: Any, manager: Any = None) -> None:
        from server.db import create_db_engine

        self.settings = settings
        self.manager = manager
        engine = getattr(manager, "engine", None)
        self._own_engine = engine is None
        self.engine = engine if engine is not None else create_db_engine(settings.db_path)
        self.live = LiveBuffer()
        add_listener = getattr(manager, "add_listener", None)
        self._remove_listener = add_listener(self.live) if add_listener is not None else None
        self._files: dict[int, tuple[Rig | None, FloorMap | None]] = {}

    def close(self) -> None:
        if self._remove_listener is not None:
            self._remove_listener()
        if self._own_engine:
            self.engine.dispose()

    def list_runs(self) -> list[RunSummary]:
        from sqlmodel import Session

        from server import crud

        with Session(self.engine) as session:
            runs, _ = crud.list_runs(session, limit=200)
            return [
                RunSummary(int(r.id), r.name, str(r.status), r.source, r.anchored_at_frame)
                for r in runs
                if r.id is not None
            ]

    def poses(self, run_id: int, *, after_frame: int, limit: int) -> list[Pose]:
        buffered, complete = self.live.since(run_id, after_frame)
        if complete:
            return buffered[:limit]
        stored = self._stored_poses(run_id, after_frame=after_frame, limit=limit)
        last = stored[-1].frame if stored else after_frame
        if len(stored) < limit:
            stored += [p for p in buffered if p.frame > last][: limit - len(stored)]
        return stored

    def _stored_poses(self, run_id: int, *, after_frame: int, limit: int) -> list[Pose]:
        from sqlmodel import Session, col, select

        from server import crud
        from server.models import PoseRow

        with Session(self.engine) as session:
            rows = session.exec(
                select(PoseRow)
                .where(PoseRow.run_id == run_id, col(PoseRow.frame) > after_frame)
                .order_by(col(PoseRow.frame))
                .limit(limit)
            ).all()
            return [crud.pose_from_row(row) for row in rows]

    def revision(self, run_id: int) -> int:
        return self.live.revision(run_id)

    def _rig_and_floor(self, run_id: int) -> tuple[Rig | None, FloorMap | None]:
        """The run's rig and floor from its folder (cached once found; a run just started may not have them yet)."""
        if run_id in self._files:
            return self._files[run_id]
        from groundgazer.errors import GroundGazerError
        from groundgazer.floor import load_floor
        from groundgazer.rig import load_rig

        found: tuple[Rig | None, FloorMap | None] = (None, None)
        try:
            pair = self.manager.rig_and_floor(run_id) if self.manager is not None else None
            if pair is not None:
                found = pair
            else:
                run_dir = self.settings.run_dir(run_id)
                rig_path, floor_path = run_dir / "rig.yaml", run_dir / "floor.yaml"
                found = (
                    load_rig(rig_path) if rig_path.is_file() else None,
                    load_floor(floor_path) if floor_path.is_file() else None,
                )
        except (GroundGazerError, OSError) as exc:
            log.warning("viser: run %s: cannot load its rig/floor: %s", run_id, exc)
        if found[1] is not None:
            self._files[run_id] = found
        return found

    def floor(self, run_id: int) -> FloorMap | None:
        return self._rig_and_floor(run_id)[1]

    def rig(self, run_id: int) -> Rig | None:
        return self._rig_and_floor(run_id)[0]

    def labels(self, run_id: int) -> list[LabelMark]:
        """The consensus label of each labelled frame (the labeler's rule, as ``/score`` uses it)."""
        try:
            from labeler import consensus_poses
            from server.label_models import label_records
        except ImportError:
            return []
        from sqlmodel import Session

        with Session(self.engine) as session:
            records = label_records(session, run_id=run_id)
        return [
            LabelMark(p.frame, p.x_m, p.y_m, p.theta_deg)
            for p in consensus_poses(records)
            if p.x_m is not None and p.y_m is not None
        ]


# --------------------------------------------------------------------------- start / stop
@dataclass
class ViserHandle:
    """What ``start_viser`` returns; the app keeps it (``app.state.viser``) and calls ``stop()`` at shutdown."""

    server: viser.ViserServer
    follower: RunFollower
    data: Any
    host: str
    port: int

    @property
    def url(self) -> str:
        host = "127.0.0.1" if self.host in ("0.0.0.0", "::", "") else self.host
        return f"http://{host}:{self.port}"

    def stop(self) -> None:
        self.follower.stop()
        self.server.stop()
        close = getattr(self.data, "close", None)
        if close is not None:
            close()


def start_viser(settings: Any, manager: Any = None, *, data: RunData | None = None) -> ViserHandle:
    """Start the viser server on ``settings.host:settings.viser_port`` and the follower thread.

    ``manager`` is the app's ``server.runner.RunManager``: its engine, its
    ``add_listener`` (live poses) and ``rig_and_floor`` are used (see
    ``DatabaseRunData``).  ``data`` replaces all of that (tests).
    """
    if data is None:
        data = DatabaseRunData(settings, manager)
    server = viser.ViserServer(
        host=settings.host, port=settings.viser_port, label="GroundGazer", verbose=False
    )
    follower = RunFollower(server, data)
    follower.start()
    port = server.get_port()
    log.info("viser 3D view on http://%s:%d", settings.host, port)
    return ViserHandle(server=server, follower=follower, data=data, host=settings.host, port=port)
