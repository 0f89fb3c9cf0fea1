"""The scene nodes of one viser server: floor, markers, robot, trajectory and labels.

viser's world frame is GroundGazer's floor frame W, so pose positions go into
the scene as they are.  The robot node ``/robot`` is the robot frame R; its
children (heading arrow, camera footprint) are drawn in R.  The trajectory is
split into chunks of ``CHUNK_SEGMENTS`` line segments; only the chunk that
changed is re-sent, so an update costs at most one chunk however long the run is.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from groundgazer.floor import FloorMap
from groundgazer.poses import Pose, PoseStatus
from groundgazer.rig import Rig
from server.viser.data import LabelMark
from server.viser.geometry import (
    FLOOR_RGB,
    FOOTPRINT_RGB,
    LABEL_RGB,
    MARKER_RGB,
    MARKER_TOP_RGB,
    STATUS_ORDER,
    STATUS_RGB,
    camera_footprint_robot_m,
    error_rgb,
    floor_meshes,
    marker_geometry,
    yaw_wxyz,
)

TRAJECTORY_Z_M = 0.003  # lift lines above the floor mesh so they never z-fight with it
CHUNK_SEGMENTS = 4096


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
    """The scene nodes of one viser server, or of one connected client (``target``: a
    ``ViserServer`` or a ``ClientHandle``, both have ``.scene`` and ``.atomic()``): floor,
    markers, robot, trajectory, labels.

    Not thread-safe: call it from one thread (the follower's).
    """

    def __init__(self, server: Any, *, chunk_segments: int = CHUNK_SEGMENTS) -> None:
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
        # (A server sets the camera new clients start with; a client its own camera.)
        camera = getattr(self.server, "initial_camera", None) or self.server.camera
        camera.look_at = (width_m / 2, 0.45 * height_m, 0.0)
        camera.position = (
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
