"""``Localizer``: the stateful part — tracking, square identity, anchoring, failures.

Per frame: ``measure_frame`` (lattice, corners, homography, crosshair; no
prior) gives the crosshair and heading in the frame's own lattice; this class
turns that into a world pose by choosing the grid symmetry (``GridAlignment``)
from a marker or from the constant-velocity prediction, checks it with the
colour of the crosshair's square, and falls back to prediction when a frame
shows nothing usable.

Before the first marker, poses are in a start frame: the first frame's lattice
(origin at a corner of the crosshair's first square, x along the grid
direction nearest the robot's heading), ``anchored=False``.  The first marker
gives ``T_world_start`` (a grid symmetry: quarter turns and whole squares),
exposed once in ``FrameResult.anchor_correction`` and applied to the earlier
poses by ``revised_poses()``.
"""

from __future__ import annotations

import logging
import time
from collections import deque
from collections.abc import Iterable

import numpy as np

from groundgazer.floor import FloorMap
from groundgazer.geometry import SE2, apply_homography, wrap_deg
from groundgazer.localize.config import LocalizerConfig
from groundgazer.localize.identity import (
    GridAlignment,
    align_to_marker,
    align_to_prediction,
    parity_alternatives,
    vote_alignment,
)
from groundgazer.localize.markers import MarkerDetection, detect_markers
from groundgazer.localize.measure import FrameMeasurement, RigRegions, measure_frame
from groundgazer.localize.result import FrameResult
from groundgazer.poses import Pose, PoseStatus
from groundgazer.rig import Rig

log = logging.getLogger(__name__)

DEFAULT_FPS = 25.0 / 3.0
START = GridAlignment(0, (0, 0))


class Localizer:
    """Localize a sequence of frames from one rig on one floor.

    ``Localizer(rig, floor)`` raises RigError if the rig has no top-down
    calibration.  Call ``process`` once per frame, in order.
    """

    def __init__(self, rig: Rig, floor: FloorMap, *, config: LocalizerConfig | None = None):
        rig.require_topdown()
        self.rig = rig
        self.floor = floor
        self.config = config or LocalizerConfig()
        self.regions = RigRegions.build(rig, floor, self.config)
        self._poses: list[Pose] = []
        self._track: deque[tuple[float, float, float, float]] = deque(
            maxlen=2
        )  # (t, x, y, theta) measured
        self._recent_px: deque[np.ndarray] = deque(maxlen=self.config.recent_crosshair_frames)
        self._anchored = False
        self._T_world_start: SE2 | None = None
        self._start_origin_dark: bool | None = None  # colour rule of the start frame's squares
        self._frames_since_marker = 10**9
        self._predicted_run = 0
        self._doubtful = False
        self._warned_size = False

    # ------------------------------------------------------------------ public
    @property
    def anchored(self) -> bool:
        return self._anchored

    @property
    def anchor_correction(self) -> SE2 | None:
        """T_world_start once anchored (apply to poses reported with ``anchored=False``)."""
        return self._T_world_start

    def process(
        self, image: np.ndarray | None, *, t: float | None = None, frame: int | None = None
    ) -> FrameResult:
        """Localize one frame (BGR uint8 HxWx3, or None for an unreadable frame)."""
        total_start = time.perf_counter()
        frame = len(self._poses) if frame is None else int(frame)
        t = frame / DEFAULT_FPS if t is None else float(t)
        if not _usable_image(image, self.rig):
            if image is not None and not self._warned_size:
                self._warned_size = True
                shape = getattr(image, "shape", None)
                log.warning(
                    "frame %d: image %s is not a %dx%d BGR uint8 frame of this rig's camera; "
                    "such frames are reported unreadable",
                    frame,
                    shape,
                    self.rig.camera.width,
                    self.rig.camera.height,
                )
            pose = Pose(frame, t, None, None, None, PoseStatus.UNREADABLE, self._anchored, None)
            return self._finish(FrameResult(pose=pose), total_start)
        assert image is not None
        recent = np.mean(self._recent_px, axis=0) if self._recent_px else None
        m = measure_frame(
            image,
            self.rig,
            self.regions,
            self.config,
            square_m=self.floor.square_size_m,
            fallback_crosshair_px=recent,
        )
        timings = dict(m.timings_ms)
        if m.centre_lattice is None or m.heading_lattice_deg is None or m.homography is None:
            return self._finish(self._fallback(frame, t, m, timings), total_start)

        start = time.perf_counter()
        alignment, doubtful = self._track_alignment(m, t)
        timings["identity"] = (time.perf_counter() - start) * 1000
        markers: tuple[MarkerDetection, ...] = ()
        correction = None
        from_marker = False
        if not self._anchored or doubtful or self._frames_since_marker >= self.config.marker_every:
            start = time.perf_counter()
            markers, marker_alignment = self._marker_alignment(image, m)
            timings["markers"] = (time.perf_counter() - start) * 1000
            self._frames_since_marker = 0
            if marker_alignment is not None:
                if not self._anchored:
                    correction = self._anchor(alignment or START, marker_alignment)
                elif alignment is not None and alignment != marker_alignment:
                    log.warning(
                        "frame %d: marker disagrees with tracking (%s vs %s); re-anchoring",
                        frame,
                        marker_alignment,
                        alignment,
                    )
                alignment, doubtful, from_marker = marker_alignment, False, True
        self._frames_since_marker += 1
        if alignment is None:
            return self._finish(self._fallback(frame, t, m, timings, markers=markers), total_start)
        if (
            not self._poses_have_reference()
            and not self._anchored
            and self._start_origin_dark is None
        ):
            self._start_origin_dark = self._measured_dark(m, alignment)
        self._doubtful = doubtful
        result = self._result(
            frame,
            t,
            m,
            alignment,
            timings,
            markers=markers,
            correction=correction,
            status=PoseStatus.MEASURED if from_marker else PoseStatus.TRACKED,
        )
        return self._finish(result, total_start)

    def revised_poses(self) -> list[Pose]:
        """All poses so far, the unanchored ones moved into the world by the anchor correction (offline use)."""
        if self._T_world_start is None:
            return list(self._poses)
        return [self._to_world(p) if not p.anchored else p for p in self._poses]

    # --------------------------------------------------------------- tracking
    def _poses_have_reference(self) -> bool:
        return bool(self._track)

    def _predict(self, t: float) -> tuple[np.ndarray, float] | None:
        """Constant-velocity (x, y, theta) at ``t`` from the last two measured poses (current frame of reference)."""
        if not self._track:
            return None
        t1, x1, y1, th1 = self._track[-1]
        if len(self._track) < 2:
            return np.array([x1, y1]), th1
        t0, x0, y0, th0 = self._track[0]
        dt = t1 - t0
        if dt <= 0 or dt > 1.0 or t - t1 > 2.0:
            return np.array([x1, y1]), th1
        k = (t - t1) / dt
        omega = float(wrap_deg(th1 - th0))
        return np.array([x1 + k * (x1 - x0), y1 + k * (y1 - y0)]), float(wrap_deg(th1 + k * omega))

    def _track_alignment(self, m: FrameMeasurement, t: float) -> tuple[GridAlignment | None, bool]:
        """The alignment nearest the prediction (corrected by square colour), and whether it is doubtful."""
        assert m.centre_lattice is not None and m.heading_lattice_deg is not None
        prediction = self._predict(t)
        if prediction is None:
            # First frame: it defines the start frame (or nothing, once anchored and then lost).
            return (None, True) if self._anchored else (START, False)
        predicted_m, predicted_deg = prediction
        s = self.floor.square_size_m
        match = align_to_prediction(
            m.centre_lattice,
            m.heading_lattice_deg,
            predicted_m=predicted_m,
            predicted_deg=predicted_deg,
            square_m=s,
        )
        doubtful = (
            self._doubtful
            or match.residual_squares > self.config.track_max_residual_squares
            or abs(match.residual_deg) > 20.0
        )
        alignment = match.alignment
        if self.config.use_parity and not self._parity_ok(m, alignment):
            doubtful = True
            for _, alternative in parity_alternatives(
                match, m.centre_lattice, predicted_m=predicted_m, square_m=s
            ):
                if self._parity_ok(m, alternative):
                    log.info(
                        "square colour contradicts the tracked square; taking the nearest square of the right colour"
                    )
                    alignment = alternative
                    break
        return alignment, doubtful

    def _dark_square(self, square: tuple[int, int]) -> bool | None:
        """Is this square (in the current frame of reference) blue?"""
        if self._anchored:
            return self.floor.square_color(*square) == "blue"
        if self._start_origin_dark is None:
            return None
        return self._start_origin_dark == ((square[0] + square[1]) % 2 == 0)

    def _measured_dark(self, m: FrameMeasurement, alignment: GridAlignment) -> bool | None:
        """Colour of the start frame's square (0, 0) implied by this frame's measurement."""
        if m.origin_dark is None or m.centre_lattice is None:
            return None
        cell = np.floor(m.centre_lattice).astype(int)
        cell_dark = m.origin_dark == ((cell[0] + cell[1]) % 2 == 0)
        square = self._square_of(alignment, m.centre_lattice)
        return cell_dark == ((square[0] + square[1]) % 2 == 0)

    def _parity_ok(self, m: FrameMeasurement, alignment: GridAlignment) -> bool:
        if m.origin_dark is None or m.centre_lattice is None:
            return True
        expected = self._dark_square(self._square_of(alignment, m.centre_lattice))
        if expected is None:
            return True
        cell = np.floor(m.centre_lattice).astype(int)
        measured = m.origin_dark == ((cell[0] + cell[1]) % 2 == 0)
        return measured == expected

    def _square_of(self, alignment: GridAlignment, centre_lattice: np.ndarray) -> tuple[int, int]:
        world = alignment.world_from_lattice(
            np.asarray(centre_lattice)[None], self.floor.square_size_m
        )[0]
        return self.floor.square_of(world)

    # ---------------------------------------------------------------- markers
    def _marker_alignment(
        self, image: np.ndarray, m: FrameMeasurement
    ) -> tuple[tuple[MarkerDetection, ...], GridAlignment | None]:
        assert m.homography is not None
        detections = tuple(
            detect_markers(image, floor=self.floor, rig=self.rig, window=self.regions.markers)
        )
        alignments = []
        for detection in detections:
            alignment = align_to_marker(
                detection,
                H_lattice_normalized=m.homography.H_lattice_normalized,
                camera=self.rig.camera,
                floor=self.floor,
            )
            if alignment is None:
                continue
            if m.centre_lattice is not None and m.origin_dark is not None:
                square = self._square_of(alignment, m.centre_lattice)
                cell = np.floor(m.centre_lattice).astype(int)
                measured = m.origin_dark == ((cell[0] + cell[1]) % 2 == 0)
                if measured != (self.floor.square_color(*square) == "blue"):
                    continue  # the marker's association contradicts the colours seen
            alignments.append(alignment)
        best, votes, dissent = vote_alignment(alignments)
        if best is not None and dissent >= votes:
            log.info("markers disagree (%d vs %d); ignoring them this frame", votes, dissent)
            best = None
        return detections, best

    def _anchor(self, tracked: GridAlignment, world: GridAlignment) -> SE2:
        """First marker: T_world_start, applied to the track so that prediction continues in the world."""
        correction = tracked.correction_to(world, self.floor.square_size_m)
        self._T_world_start = correction
        self._anchored = True
        self._track = deque(
            (
                (
                    t,
                    *correction.apply(np.array([[x, y]]))[0],
                    float(wrap_deg(th + correction.angle_deg)),
                )
                for t, x, y, th in self._track
            ),
            maxlen=2,
        )
        log.info("anchored: T_world_start = %s", correction)
        return correction

    # ----------------------------------------------------------------- output
    def _result(
        self,
        frame: int,
        t: float,
        m: FrameMeasurement,
        alignment: GridAlignment,
        timings: dict[str, float],
        *,
        markers: tuple[MarkerDetection, ...],
        correction: SE2 | None,
        status: PoseStatus,
    ) -> FrameResult:
        assert (
            m.centre_lattice is not None
            and m.heading_lattice_deg is not None
            and m.homography is not None
        )
        assert m.corners is not None
        s = self.floor.square_size_m
        x, y = alignment.world_from_lattice(m.centre_lattice[None], s)[0]
        theta = alignment.heading_deg(m.heading_lattice_deg)
        square = self.floor.square_of(np.array([x, y]))
        pose = Pose(
            frame,
            t,
            float(x),
            float(y),
            theta,
            status,
            self._anchored,
            square if self._anchored else None,
        )
        self._track.append((t, float(x), float(y), theta))
        self._predicted_run = 0
        camera = self.rig.camera
        H = m.homography.H_normalized_lattice
        crosshair_px = camera.distort_normalized(apply_homography(H, m.centre_lattice[None]))[0]
        if m.crosshair_source == "laser" and np.isfinite(crosshair_px).all():
            self._recent_px.append(crosshair_px)
        square_lattice = alignment.lattice_from_world(self.floor.square_corners_m(*square), s)
        square_px = camera.distort_normalized(apply_homography(H, square_lattice))
        arms: tuple[np.ndarray, ...] = ()
        if m.crosshair is not None:
            reach = self.config.arm_range_m[1] / s
            steps = np.linspace(-reach, reach, 25)[:, None]
            arms = tuple(
                camera.distort_normalized(
                    apply_homography(H, m.centre_lattice + steps * arm.direction)
                )
                for arm in (m.crosshair.arm_x, m.crosshair.arm_y)
            )
        return FrameResult(
            pose=pose,
            crosshair_px=crosshair_px if np.isfinite(crosshair_px).all() else None,
            corners_px=m.corners.px,
            corners_world_m=alignment.world_from_lattice(m.corners.lattice, s),
            square_corners_px=square_px if np.isfinite(square_px).all() else None,
            markers=markers,
            anchor_correction=correction,
            crosshair_arms_px=arms,
            crosshair_source=m.crosshair_source,
            residual_px=m.homography.residual_px,
            timings_ms=timings,
        )

    def _fallback(
        self,
        frame: int,
        t: float,
        m: FrameMeasurement,
        timings: dict[str, float],
        *,
        markers: tuple[MarkerDetection, ...] = (),
    ) -> FrameResult:
        """Nothing usable: constant-velocity prediction for a bounded number of frames, then lost."""
        prediction = self._predict(t)
        corners_px = m.corners.px if m.corners is not None else np.zeros((0, 2))
        if prediction is not None and self._predicted_run < self.config.max_predicted_frames:
            self._predicted_run += 1
            (x, y), theta = prediction
            square = self.floor.square_of(np.array([x, y])) if self._anchored else None
            pose = Pose(
                frame,
                t,
                float(x),
                float(y),
                float(theta),
                PoseStatus.PREDICTED,
                self._anchored,
                square,
            )
        else:
            self._doubtful = True
            pose = Pose(frame, t, None, None, None, PoseStatus.LOST, self._anchored, None)
        # corners without a world fit are not reported (corners_world_m would be meaningless)
        del corners_px
        return FrameResult(pose=pose, markers=markers, timings_ms=timings)

    def _finish(self, result: FrameResult, total_start: float) -> FrameResult:
        result.timings_ms["total"] = (time.perf_counter() - total_start) * 1000
        self._poses.append(result.pose)
        return result

    def _to_world(self, pose: Pose) -> Pose:
        correction = self._T_world_start
        assert correction is not None
        if not pose.has_pose:
            return Pose(pose.frame, pose.t, None, None, None, pose.status, True, None)
        xy = correction.apply(np.array([[pose.x_m, pose.y_m]]))[0]
        theta = float(wrap_deg((pose.theta_deg or 0.0) + correction.angle_deg))
        return Pose(
            pose.frame,
            pose.t,
            float(xy[0]),
            float(xy[1]),
            theta,
            pose.status,
            True,
            self.floor.square_of(xy),
        )


def _usable_image(image: np.ndarray | None, rig: Rig) -> bool:
    if image is None or not isinstance(image, np.ndarray) or image.dtype != np.uint8:
        return False
    if image.ndim != 3 or image.shape[2] != 3:
        return False
    return image.shape[1] == rig.camera.width and image.shape[0] == rig.camera.height


def localize_frames(
    frames: Iterable[tuple[int, float, np.ndarray | None]],
    rig: Rig,
    floor: FloorMap,
    *,
    config: LocalizerConfig | None = None,
    progress: bool = False,
    total: int | None = None,
) -> list[Pose]:
    """Localize ``(frame, t, image_or_None)`` tuples offline; returns one pose per frame, revised after anchoring."""
    localizer = Localizer(rig, floor, config=config)
    iterator = frames
    if progress:
        from tqdm import tqdm

        iterator = tqdm(frames, total=total, desc="localize", unit="frame")
    for frame, t, image in iterator:
        localizer.process(image, t=t, frame=frame)
    return localizer.revised_poses()
