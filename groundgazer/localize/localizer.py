"""``Localizer``: one frame after another -- measurement, square identity, failures.

Per frame: ``measure_frame`` (lattice, corners, homography, crosshair; no
prior) gives the crosshair and heading in the frame's own lattice, modulo one
square and a quarter turn, with their one-sigma errors.  The ``Tracker``
(``tracking.py``) supplies the grid symmetry from a marker or from motion, and
never guesses it: where the motion since the last pose allows several squares
and no marker is in view, the pose starts a new relative segment
(``anchored=False``) until a marker anchors it.  A frame that cannot be
measured gets a bounded constant-twist prediction (status ``predicted``, with
its one-sigma error) or none (``lost``); the pose's reason says what failed.

Before the first marker, poses are in the first segment's frame: the first
frame's lattice (origin at a corner of the crosshair's square, x along the grid
direction nearest the robot's heading).  ``FrameResult.anchor_correction`` is
set on the frame that anchors a segment; ``revised_poses()`` applies it to the
segment's earlier poses (offline output), the server to the stored ones.
"""

from __future__ import annotations

import logging
import time
from collections import deque
from collections.abc import Iterable

import numpy as np

from groundgazer.floor import FloorMap
from groundgazer.geometry import apply_homography
from groundgazer.jpeg import DecodedRegion, PixelBox
from groundgazer.localize.config import LocalizerConfig
from groundgazer.localize.identity import (
    ColourRule,
    GridAlignment,
    Observation,
    align_to_marker,
    colour_matches,
    vote_alignment,
)
from groundgazer.localize.markers import MarkerDetection, detect_markers
from groundgazer.localize.measure import (
    FrameMeasurement,
    RigRegions,
    measure_frame,
    uses_laser_heading,
)
from groundgazer.localize.motion import MotionLimits
from groundgazer.localize.regions import OutsideRegion
from groundgazer.localize.result import FrameResult
from groundgazer.localize.tracking import Tracker
from groundgazer.localize.uncertainty import SurfaceMemory
from groundgazer.poses import Pose, PoseReason, PoseStatus, rounded_time
from groundgazer.rig import Rig

log = logging.getLogger(__name__)

DEFAULT_FPS = 25.0 / 3.0
SIGMA_MM_DECIMALS, SIGMA_DEG_DECIMALS = 4, 5  # 0.1 um, 0.01 millidegree: no float noise in JSON
# Corner patches reach beyond the lattice window: a cornerSubPix patch is up to 20 + 20 + 5 px
# from its corner and the quadrant test points 0.21 squares; a region decode adds this much
# around the windows (a patch beyond it makes the frame decode whole, never read stale pixels)
CORNER_MARGIN_PX = 64
SURFACE_FRAMES = 20  # measured frames an uneven floor seen nearby is remembered for


class Localizer:
    """Localize a sequence of frames from one rig on one floor.

    ``Localizer(rig, floor)`` raises RigError if the rig has no top-down
    calibration (ValueError for a bad ``motion`` section).  Call ``process``
    once per frame, in time order; ``t`` (seconds) should be the frame's true
    time stamp, since the motion bound depends on it.
    """

    def __init__(self, rig: Rig, floor: FloorMap, *, config: LocalizerConfig | None = None):
        rig.require_topdown()
        self.rig = rig
        self.floor = floor
        self.config = config or LocalizerConfig()
        self.limits = MotionLimits.from_rig(rig, self.config.motion)
        self.regions = RigRegions.build(rig, floor, self.config)
        self.tracker = Tracker(
            floor,
            self.limits,
            marker_every=self.config.marker_every,
            use_parity=self.config.use_parity,
        )
        self._poses: list[Pose] = []
        self._pose_segments: list[int] = []
        self._surface = SurfaceMemory(reach_m=self.config.surface_reach_m, frames=SURFACE_FRAMES)
        self._recent_px: deque[np.ndarray] = deque(maxlen=self.config.recent_crosshair_frames)
        self._warned_size = False
        self._last_t: float | None = None
        self._warned_time = False
        # what a region decode must hold (wanted_region); the canvas regions are pasted into
        size = rig.camera.size
        windows = self.regions.windows_box
        self._tracking_box = (
            None
            if windows is None
            else PixelBox(
                windows.x0 - CORNER_MARGIN_PX,
                windows.y0 - CORNER_MARGIN_PX,
                windows.x1 + CORNER_MARGIN_PX,
                windows.y1 + CORNER_MARGIN_PX,
            ).clipped(size)
        )
        markers = self.regions.markers.pixel_box()
        self._marker_box = markers.clipped(size) if markers is not None else None
        self._last_measured = False
        self._canvas: np.ndarray | None = None

    # ------------------------------------------------------------------ public
    @property
    def anchored(self) -> bool:
        """The current frame of reference is the world."""
        return self.tracker.anchored

    def wanted_region(self) -> PixelBox | None:
        """The raw pixels the next frame's measurement reads, if tracking goes on: the lattice
        window, the arm strips and the corner patches around them, with the marker view when
        the next frame searches for a marker anyway.  None (the whole frame) for the first
        frame and after a frame without a measurement.  A decoder may return more (whole
        MCUs); a frame that turns out to need more is decoded whole (``DecodedRegion.full``)."""
        if not self._last_measured or self._tracking_box is None:
            return None
        if not self.tracker.searches_next():
            return self._tracking_box
        if self._marker_box is None:
            return None
        return self._tracking_box.union(self._marker_box)

    def process(
        self,
        image: np.ndarray | DecodedRegion | None,
        *,
        t: float | None = None,
        frame: int | None = None,
    ) -> FrameResult:
        """Localize one frame: BGR uint8 HxWx3, a ``DecodedRegion`` of one (best: of the box
        ``wanted_region()`` named), or None for an unreadable frame."""
        total_start = time.perf_counter()
        frame = len(self._poses) if frame is None else int(frame)
        t = rounded_time(frame / DEFAULT_FPS if t is None else float(t))
        self._check_time(frame, t)
        pixels = self._frame_pixels(image)
        self._last_measured = False
        if pixels is None:
            self._warn_unusable(image.image if isinstance(image, DecodedRegion) else image, frame)
            pose = Pose(frame, t, None, None, None, PoseStatus.UNREADABLE, self.anchored, None)
            return self._finish(FrameResult(pose=pose), total_start)
        recent = np.mean(self._recent_px, axis=0) if self._recent_px else None
        timings: dict[str, float] = {}
        try:
            m = self._measure(pixels, recent)
        except OutsideRegion:
            if pixels.whole(timings) is None:  # the region decoded, the rest of the scan not
                pose = Pose(frame, t, None, None, None, PoseStatus.UNREADABLE, self.anchored, None)
                return self._finish(FrameResult(pose=pose, timings_ms=timings), total_start)
            m = self._measure(pixels, recent)
        timings.update(m.timings_ms)
        self._last_measured = m.measured
        if not m.measured:
            return self._finish(self._unmeasured(pixels, frame, t, m, timings), total_start)
        return self._finish(self._measured(pixels, frame, t, m, timings), total_start)

    def _measure(self, pixels: _FramePixels, recent: np.ndarray | None) -> FrameMeasurement:
        return measure_frame(
            pixels.image,
            self.rig,
            self.regions,
            self.config,
            square_m=self.floor.square_size_m,
            fallback_crosshair_px=recent,
            readable=pixels.readable,
        )

    def _frame_pixels(self, image: np.ndarray | DecodedRegion | None) -> _FramePixels | None:
        """A whole frame as it is; a region pasted into this localizer's frame-sized canvas (the
        stages index raw pixels), whose pixels outside the region are never read."""
        if not isinstance(image, DecodedRegion):
            if image is None or not _usable_image(image, self.rig):
                return None
            return _FramePixels(image, None, None)
        if tuple(image.frame_size) != self.rig.camera.size:
            return None
        if image.is_whole:
            return (
                _FramePixels(image.image, None, None)
                if _usable_image(image.image, self.rig)
                else None
            )
        w, h = self.rig.camera.size
        if self._canvas is None:
            self._canvas = np.zeros((h, w, 3), dtype=np.uint8)
        self._canvas[image.box.slices] = image.image
        return _FramePixels(self._canvas, image.box, image)

    def revised_poses(self) -> list[Pose]:
        """All poses so far, those of anchored segments moved into the world (offline use)."""
        out = []
        for pose, index in zip(self._poses, self._pose_segments, strict=True):
            correction = self.tracker.segments[index].T_world_segment if index >= 0 else None
            out.append(pose.anchored_by(correction, self.floor) if correction is not None else pose)
        return out

    # ---------------------------------------------------------- measured frame
    def _measured(
        self,
        pixels: _FramePixels,
        frame: int,
        t: float,
        m: FrameMeasurement,
        timings: dict[str, float],
    ) -> FrameResult:
        assert m.centre_lattice is not None and m.heading_lattice_deg is not None
        assert m.homography is not None and m.corners is not None
        s = self.floor.square_size_m
        observation = Observation(m.centre_lattice, m.heading_lattice_deg, m.origin_dark)
        cov, sigma_deg = self._lattice_sigma(m)
        found: list[tuple[MarkerDetection, ...]] = []

        decoded_before = timings.get("whole_decode", 0.0)  # a whole decode is not a stage's time

        def find_marker() -> GridAlignment | None:
            start = time.perf_counter()
            detections, alignment = self._marker_alignment(pixels, m, observation, timings)
            decoding = timings.get("whole_decode", 0.0) - decoded_before
            timings["markers"] = (time.perf_counter() - start) * 1000 - decoding
            found.append(detections)
            return alignment

        start = time.perf_counter()
        placed = self.tracker.update(
            frame,
            t,
            observation,
            sigma_m=float(np.sqrt(np.linalg.eigvalsh(cov).max())) * s,
            sigma_deg=sigma_deg,
            find_marker=find_marker,
        )
        timings["identity"] = (
            (time.perf_counter() - start) * 1000
            - timings.get("markers", 0.0)
            - (timings.get("whole_decode", 0.0) - decoded_before)
        )
        x, y = placed.xy_m
        extra2 = self._surface.extra(
            (self.tracker.segment_index, placed.anchored), placed.xy_m, m.surface.excess2
        )
        if extra2 > 0:  # recent frames nearby saw a less even floor than this one's corners
            cov = cov + m.surface.covariance(extra2)
            if not uses_laser_heading(self.config, m.crosshair):
                sigma_deg = float(np.hypot(sigma_deg, np.rad2deg(m.surface.turn_rad(extra2))))
        R = placed.alignment.rotation
        cov_world_mm2 = R @ cov @ R.T * (1000 * s) ** 2
        pose = Pose(
            frame,
            t,
            float(x),
            float(y),
            placed.theta_deg,
            placed.status,
            placed.anchored,
            self.floor.square_of(placed.xy_m) if placed.anchored else None,
            round(float(np.sqrt(cov_world_mm2[0, 0])), SIGMA_MM_DECIMALS),
            round(float(np.sqrt(cov_world_mm2[1, 1])), SIGMA_MM_DECIMALS),
            round(sigma_deg, SIGMA_DEG_DECIMALS),
            placed.reason,
        )
        crosshair_px = self.rig.camera.distort_normalized(
            apply_homography(m.homography.H_normalized_lattice, m.centre_lattice[None])
        )[0]
        finite = bool(np.isfinite(crosshair_px).all())
        if m.crosshair_source == "laser" and finite:
            self._recent_px.append(crosshair_px)
        return FrameResult(
            pose=pose,
            crosshair_px=crosshair_px if finite else None,
            corners_px=m.corners.px,
            corners_world_m=placed.alignment.world_from_lattice(m.corners.lattice, s),
            markers=found[0] if found else (),
            anchor_correction=placed.correction,
            anchor_from_frame=placed.from_frame,
            measurement=m,
            alignment=placed.alignment,
            events=placed.events,
            timings_ms=timings,
        )

    @staticmethod
    def _lattice_sigma(m: FrameMeasurement) -> tuple[np.ndarray, float]:
        assert m.cov_lattice is not None and m.sigma_heading_deg is not None
        return m.cov_lattice, float(m.sigma_heading_deg)

    # ---------------------------------------------------------------- markers
    def _marker_alignment(
        self,
        pixels: _FramePixels,
        m: FrameMeasurement,
        obs: Observation,
        timings: dict[str, float],
    ) -> tuple[tuple[MarkerDetection, ...], GridAlignment | None]:
        assert m.homography is not None
        s = self.floor.square_size_m
        detections = self._detect_markers(pixels, timings)
        world = ColourRule(floor=self.floor)
        alignments = []
        for detection in detections:
            alignment = align_to_marker(
                detection,
                H_lattice_normalized=m.homography.H_lattice_normalized,
                camera=self.rig.camera,
                floor=self.floor,
            )
            if alignment is None or not colour_matches(obs, alignment, world, s):
                continue  # not in one lattice square, or its square's colour contradicts the corners
            alignments.append(alignment)
        best, votes, dissent = vote_alignment(alignments)
        if best is not None and dissent >= votes:
            log.info("markers disagree (%d vs %d); ignoring them this frame", votes, dissent)
            best = None
        return detections, best

    def _detect_markers(
        self, pixels: _FramePixels, timings: dict[str, float]
    ) -> tuple[MarkerDetection, ...]:
        """The markers in the marker view; the whole frame is decoded first if the region
        does not hold the view (none found if even that fails)."""
        if not pixels.holds(self._marker_box) and pixels.whole(timings) is None:
            return ()
        return tuple(
            detect_markers(
                pixels.image, floor=self.floor, rig=self.rig, window=self.regions.markers
            )
        )

    # --------------------------------------------------------- unmeasured frame
    def _unmeasured(
        self,
        pixels: _FramePixels,
        frame: int,
        t: float,
        m: FrameMeasurement,
        timings: dict[str, float],
    ) -> FrameResult:
        """No lattice or no crosshair: a bounded prediction, or nothing."""
        reason = m.failure
        decoded_before = timings.get("whole_decode", 0.0)  # a whole decode is not a stage's time
        start = time.perf_counter()
        markers = self._detect_markers(pixels, timings)
        decoding = timings.get("whole_decode", 0.0) - decoded_before
        timings["markers"] = (time.perf_counter() - start) * 1000 - decoding
        if any(d.marker is not None for d in markers):
            reason = PoseReason.MARKER_ONLY
        anchored = self.anchored
        prediction = self.tracker.predict(t)
        if (
            prediction is not None
            and prediction.velocity_known
            and prediction.since_s <= self.config.max_predict_s
            and prediction.sigma_m <= self.config.max_predicted_sigma_m
        ):
            x, y = prediction.xy_m
            pose = Pose(
                frame,
                t,
                float(x),
                float(y),
                prediction.theta_deg,
                PoseStatus.PREDICTED,
                anchored,
                self.floor.square_of(prediction.xy_m) if anchored else None,
                round(1000 * prediction.sigma_m, SIGMA_MM_DECIMALS),
                round(1000 * prediction.sigma_m, SIGMA_MM_DECIMALS),
                round(prediction.sigma_deg, SIGMA_DEG_DECIMALS),
                reason,
            )
            return FrameResult(pose=pose, markers=markers, measurement=m, timings_ms=timings)
        pose = Pose(frame, t, None, None, None, PoseStatus.LOST, anchored, None, reason=reason)
        return FrameResult(pose=pose, markers=markers, measurement=m, timings_ms=timings)

    # ----------------------------------------------------------------- output
    def _finish(self, result: FrameResult, total_start: float) -> FrameResult:
        result.timings_ms["total"] = (time.perf_counter() - total_start) * 1000
        self._poses.append(result.pose)
        self._pose_segments.append(self.tracker.segment_index)
        return result

    def _check_time(self, frame: int, t: float) -> None:
        """Tracking bounds the motion by the time between frames: say so once when time stamps
        do not increase (every such frame then starts tracking anew)."""
        if self._last_t is not None and t <= self._last_t and not self._warned_time:
            self._warned_time = True
            log.warning(
                "frame %d: time stamp %.6f s is not after the previous frame's (%.6f s); "
                "tracking restarts at such frames: pass each frame's true capture time",
                frame,
                t,
                self._last_t,
            )
        self._last_t = t

    def _warn_unusable(self, image: np.ndarray | None, frame: int) -> None:
        if image is None or self._warned_size:
            return
        self._warned_size = True
        log.warning(
            "frame %d: image %s is not a %dx%d BGR uint8 frame of this rig's camera; "
            "such frames are reported unreadable",
            frame,
            getattr(image, "shape", None),
            self.rig.camera.width,
            self.rig.camera.height,
        )


class _FramePixels:
    """One frame's pixels while it is processed: ``image`` frame-sized BGR, of which only
    ``readable`` was decoded (None: all); ``whole()`` decodes the rest when a stage needs it."""

    def __init__(
        self, image: np.ndarray, readable: PixelBox | None, region: DecodedRegion | None
    ) -> None:
        self.image = image
        self.readable = readable
        self.region = region

    def holds(self, box: PixelBox | None) -> bool:
        return self.readable is None or (box is not None and self.readable.contains(box))

    def whole(self, timings: dict[str, float]) -> np.ndarray | None:
        """Decode the whole frame (timed as ``whole_decode``); None if it does not decode."""
        if self.readable is None:
            return self.image
        assert self.region is not None
        start = time.perf_counter()
        image = self.region.full()
        timings["whole_decode"] = (time.perf_counter() - start) * 1000  # once a frame at most
        if image is None or image.shape != self.image.shape or image.dtype != np.uint8:
            return None
        self.image, self.readable = image, None
        return image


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
