"""One running run: the reader and worker threads around a source and a localizer.

Data flow: source -> (live sources: reader thread -> ``FrameBacklog``, where a frame
waits at most ``GG_LIVE_BACKLOG_S`` and the ones dropped are counted) -> worker thread
(``localizer.localize``: by default in the run's own localizer process,
server/localizer_process.py; never on the event loop) -> recorder
(database, batched), broadcaster (typed live messages to WebSocket clients and listeners
such as the viser scene), frame keeper (JPEGs on disk), live view (latest frame + result
for ``live.jpg``).

Recorded sources (folder, video, non-paced simulator) are iterated by the worker
directly: every frame is processed, and the run finishes at the end.
"""

from __future__ import annotations

import logging
import threading
import time
from collections import deque
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field, replace

import cv2
import numpy as np

from groundgazer.floor import FloorMap
from groundgazer.geometry import SE2
from groundgazer.localize.result import FrameResult
from groundgazer.poses import Pose, PoseStatus
from groundgazer.rig import Rig
from groundgazer.sources import FrameSource, SourceFrame, decode_image
from server.keeper import FrameKeeper
from server.latency import LatencyWindow
from server.live import Broadcaster
from server.localizer_process import (
    BACKLOG_FRAMES,
    FrameLocalizer,
    LocalizerDied,
    LocalizerLike,
)
from server.messages import EventMessage, PoseMessage, ReanchorMessage
from server.models import LiveStats, RunStatus, utc_now
from server.recorder import Recorder

log = logging.getLogger(__name__)

MAX_CONSECUTIVE_LOCALIZER_ERRORS = 10
MAX_LOCALIZER_DEATHS = 3  # a run whose localizer process dies this often fails
STARTUP_GRACE_S = 1.0  # a live run's first second: its first frames are caught up on (FrameBacklog)

__all__ = ["ActiveRun", "FrameBacklog", "LocalizerLike", "finish_fields"]


OverlayDrawer = Callable[[np.ndarray, FrameResult, Rig], np.ndarray]  # draw_overlay's signature


class FrameBacklog:
    """The frames between a live source's reader thread and the worker, oldest first.

    A frame waits at most ``max_wait_s`` while a newer one is waiting too, and at most
    ``max_frames`` wait at once; older ones are dropped (counted in ``dropped``), so memory
    and latency stay bounded.  A short stall of the localizer (a marker read, the machine busy
    for a moment) therefore loses no frame: it is caught up on, in order, which also keeps
    tracking on consecutive frames.  Under a load the localizer cannot keep up with, it takes
    the oldest frame younger than ``max_wait_s``, so the live view lags by at most that much
    more.  ``max_wait_s`` 0 is a one-slot mailbox: always the newest frame.

    The first ``grace_s`` after the first frame arrives (and after ``restart_grace``: a new
    localizer process) frames are dropped only beyond ``max_frames``, and a frame that
    arrives then counts its wait from the grace's end.  A localizer's first frames cost two to
    four times its usual ones (no prior to search from: corners grown from scratch, markers
    read; with two runs starting at once, 120-210 ms for the first frame, 20-50 ms for the
    next, against 0.1 s of wait), so the frames of a run's first moment are caught up on
    instead of lost."""

    def __init__(
        self,
        *,
        max_wait_s: float = 0.1,
        max_frames: int = BACKLOG_FRAMES,
        grace_s: float = STARTUP_GRACE_S,
    ) -> None:
        if max_wait_s < 0 or max_frames < 1 or grace_s < 0:
            raise ValueError(
                "FrameBacklog: max_wait_s >= 0, max_frames >= 1, grace_s >= 0, got "
                f"{max_wait_s}, {max_frames}, {grace_s}"
            )
        self.max_wait_s = max_wait_s
        self.max_frames = max_frames
        self.grace_s = grace_s if max_wait_s > 0 else 0.0  # a mailbox keeps only the newest
        self._grace_until: float | None = None  # set by the first frame
        self._cond = threading.Condition()
        self._frames: deque[SourceFrame] = deque()
        self._closed = False
        self.error: BaseException | None = None
        self.dropped = 0

    def stale_at(self, frame: SourceFrame) -> float:
        """When ``frame`` (arrived, or arriving now) will have waited too long, while a newer
        one waits (``time.monotonic()``)."""
        grace_until = self._grace_until
        if grace_until is None:
            grace_until = frame.arrived + self.grace_s
        return max(frame.arrived, grace_until) + self.max_wait_s

    def restart_grace(self) -> None:
        """A moment of slow frames is coming (a new localizer process): from now, as at the
        start."""
        with self._cond:
            self._grace_until = time.monotonic() + self.grace_s

    def put(self, frame: SourceFrame) -> None:
        with self._cond:
            if self._grace_until is None:
                self._grace_until = frame.arrived + self.grace_s
            self._frames.append(frame)
            while len(self._frames) > self.max_frames:
                self._frames.popleft()
                self.dropped += 1
            self._cond.notify()

    def discard(self) -> None:
        """Throw away the waiting frames (counted in ``dropped``)."""
        with self._cond:
            self.dropped += len(self._frames)
            self._frames.clear()

    def close(self, error: BaseException | None = None) -> None:
        with self._cond:
            self._closed = True
            self.error = self.error or error
            self._cond.notify_all()

    def get(self) -> SourceFrame | None:
        """The oldest frame that has not waited too long, waiting for one; None once closed
        and empty."""
        with self._cond:
            while not self._frames and not self._closed:
                self._cond.wait()
            if not self._frames:
                return None
            now = time.monotonic()
            while len(self._frames) > 1 and self.stale_at(self._frames[0]) < now:
                self._frames.popleft()
                self.dropped += 1
            return self._frames.popleft()


@dataclass
class RunCounters:
    frames: int = 0
    poses: int = 0
    unreadable: int = 0
    errors: int = 0
    latencies_ms: deque = field(default_factory=lambda: deque(maxlen=100))  # localizer time
    arrival_to_broadcast: LatencyWindow = field(default_factory=LatencyWindow)  # server.latency
    finished_at: deque = field(
        default_factory=lambda: deque(maxlen=100)
    )  # time.monotonic() per frame
    last_frame: int | None = None
    last_status: str | None = None


class ActiveRun:
    """Threads and live state of one run.  Created and stopped by ``RunManager``."""

    def __init__(
        self,
        *,
        run_id: int,
        source: FrameSource,
        localizer: FrameLocalizer,
        rig: Rig,
        floor: FloorMap,
        recorder: Recorder,
        broadcaster: Broadcaster,
        keeper: FrameKeeper,
        on_end: Callable[[ActiveRun, RunStatus, str | None], None],
        backlog_s: float = 0.1,
    ):
        self.run_id = run_id
        self.source = source
        self.localizer = localizer
        self.localizer_deaths = 0
        self.rig = rig
        self.floor = floor
        self.recorder = recorder
        self.broadcaster = broadcaster
        self.keeper = keeper
        self.on_end = on_end
        self.counters = RunCounters()
        self.backlog = FrameBacklog(max_wait_s=backlog_s) if source.live else None
        self.anchored_at_frame: int | None = None
        self._wrong_size_reported = False
        self._undecodable_reported = False
        self._stop = threading.Event()
        self._latest_lock = threading.Lock()
        self._latest: tuple[SourceFrame, FrameResult] | None = None  # the newest readable one
        self._latest_seq = 0
        self._jpeg: tuple[int, float, bytes] | None = None  # (seq, monotonic time, bytes)
        self._jpeg_lock = threading.Lock()
        self._reader: threading.Thread | None = None
        self._worker = threading.Thread(target=self._work, name=f"gg-run-{run_id}", daemon=True)
        self.started_monotonic = time.monotonic()

    # --- control --------------------------------------------------------------------------------

    def start(self) -> None:
        if self.backlog is not None:
            self._reader = threading.Thread(
                target=self._read, name=f"gg-read-{self.run_id}", daemon=True
            )
            self._reader.start()
        self._worker.start()

    def request_stop(self) -> None:
        """Ask the threads to end after the current frame (the source is closed to unblock reads)."""
        self._stop.set()
        try:
            self.source.close()
        except Exception:  # closing must not fail the stop
            log.exception("run %d: closing the source failed", self.run_id)
        if self.backlog is not None:
            self.backlog.close()

    def join(self, timeout: float | None = None) -> bool:
        """Wait for the worker to end (it reports the run's end itself); True if it did."""
        self._worker.join(timeout)
        if self._reader is not None:
            self._reader.join(0 if self._worker.is_alive() else timeout)
        return not self._worker.is_alive()

    def close_localizer(self) -> None:
        """End the localizer (its process, if it has one); safe to call twice, from any thread."""
        try:
            self.localizer.close()
        except Exception:
            log.exception("run %d: closing the localizer failed", self.run_id)

    @property
    def alive(self) -> bool:
        return self._worker.is_alive()

    # --- threads --------------------------------------------------------------------------------

    def _read(self) -> None:
        assert self.backlog is not None
        try:
            for frame in self.source.frames():
                # (a frame left encoded: its decode starts now)
                self.localizer.prefetch(frame, wait_s=self.backlog.stale_at(frame) - frame.arrived)
                self.backlog.put(frame)
                if self._stop.is_set():
                    break
        except BaseException as exc:
            log.exception("run %d: the source failed", self.run_id)
            self.backlog.close(exc)
            return
        self.backlog.close()

    def _frames(self) -> Iterator[SourceFrame]:
        if self.backlog is None:
            yield from self.source.frames()
            return
        while (frame := self.backlog.get()) is not None:
            yield frame
        if self.backlog.error is not None and not self._stop.is_set():
            raise self.backlog.error

    def _work(self) -> None:
        status, error = RunStatus.FINISHED, None
        try:
            for frame in self._frames():
                if self._stop.is_set():
                    break
                self._process(frame)
            if self._stop.is_set():
                status = RunStatus.STOPPED
                self._discard_pending()
        except Exception as exc:
            log.exception("run %d failed", self.run_id)
            status, error = RunStatus.FAILED, f"{type(exc).__name__}: {exc}"
        finally:
            try:
                self.source.close()
            except Exception:
                log.exception("run %d: closing the source failed", self.run_id)
            self.close_localizer()
            self._update_counts()
            self.on_end(self, status, error)

    def _discard_pending(self) -> None:
        """A stopped run takes no more frames: those already received count as dropped."""
        if self.backlog is not None:
            self.backlog.discard()
        self.source.discard_pending()

    def _process(self, frame: SourceFrame) -> None:
        counters = self.counters
        if frame.restart:  # the drive started over: tracking from the previous frame would mislead
            self.localizer.reset()
        frame = self._sized(frame)
        started = time.perf_counter()
        result: FrameResult | None
        try:
            result = self.localizer.localize(frame)
            pose = result.pose
            counters.errors = 0
        except LocalizerDied as exc:
            if self._stop.is_set():
                return  # closed by a stop or shutdown: the frame was never localized
            self._localizer_died(exc, frame.index)
            result = None
            pose = Pose(frame.index, frame.t, None, None, None, PoseStatus.LOST, anchored=False)
        except Exception as exc:
            counters.errors += 1
            log.exception("run %d: localizer failed on frame %d", self.run_id, frame.index)
            if counters.errors == 1:
                self._event(
                    "localizer_error",
                    f"frame {frame.index}: {type(exc).__name__}: {exc}",
                    frame.index,
                )
            if counters.errors >= MAX_CONSECUTIVE_LOCALIZER_ERRORS:
                raise
            result = None
            pose = Pose(frame.index, frame.t, None, None, None, PoseStatus.LOST, anchored=False)
        latency_ms = (time.perf_counter() - started) * 1000
        readable = frame.image is not None or frame.left_encoded
        if not readable or pose.status == PoseStatus.UNREADABLE:
            if frame.left_encoded:  # its bytes passed their header check, not the decode
                self._undecodable(frame)
            pose = Pose(
                frame.index, frame.t, None, None, None, PoseStatus.UNREADABLE, pose.anchored
            )
            counters.unreadable += 1
        counters.frames += 1
        counters.poses += pose.has_pose
        counters.latencies_ms.append(latency_ms)
        counters.finished_at.append(time.monotonic())
        counters.last_frame, counters.last_status = pose.frame, str(pose.status)

        self.recorder.add_pose(self.run_id, pose)
        correction = result.anchor_correction if result is not None else None
        anchored_now = correction is not None
        if correction is not None:
            assert result is not None
            self._reanchor(pose.frame, correction, result.anchor_from_frame)
        reason = self.keeper.reason(frame, pose, anchored_now=anchored_now)
        if reason is not None:
            record = self.keeper.keep(frame, reason=reason)
            if record is not None:
                self.recorder.add_frame_record(record)
        if result is not None and pose.status != PoseStatus.UNREADABLE:
            with self._latest_lock:  # (a frame left encoded is decoded by live_jpeg if asked)
                self._latest = (frame, result)
                self._latest_seq += 1
        self.broadcaster.publish(PoseMessage(self.run_id, pose))
        counters.arrival_to_broadcast.add((time.monotonic() - frame.arrived) * 1000)
        self._update_counts()

    def _localizer_died(self, exc: LocalizerDied, frame: int) -> None:
        """The localizer's process ended: an event, then a new process (tracking starts afresh),
        or, the ``MAX_LOCALIZER_DEATHS``-th time, the run fails with the reason."""
        self.localizer_deaths += 1
        log.error("run %d: frame %d: %s", self.run_id, frame, exc)
        if self.localizer_deaths >= MAX_LOCALIZER_DEATHS:
            self._event(
                "localizer_died",
                f"frame {frame}: {exc}; {self.localizer_deaths} times in this run: the run ends",
                frame,
            )
            raise exc
        self._event(
            "localizer_died",
            f"frame {frame}: {exc}; a new localizer process starts (tracking starts afresh)",
            frame,
        )
        self.localizer.reset()
        if self.backlog is not None:
            self.backlog.restart_grace()  # the new process's first frames are slow again

    def _undecodable(self, frame: SourceFrame) -> None:
        """A frame left encoded (pushed) whose header was fine but whose data the localizer's
        decode could not read: an ``unreadable`` event the first time (counted every time)."""
        if self._undecodable_reported:
            return
        self._undecodable_reported = True
        self._event(
            "unreadable",
            f"frame {frame.index}: its image data does not decode (the header is fine: corrupt "
            "or cut off); such frames are stored unreadable",
            frame.index,
        )

    def _sized(self, frame: SourceFrame) -> SourceFrame:
        """``frame``, or it as unreadable when its image (or, left encoded, its header) is not
        the rig's camera size (the localizer cannot use it; counted in ``unreadable``, an
        event the first time)."""
        size, camera = frame.size, self.rig.camera
        if size is None or size == (camera.width, camera.height):
            return frame
        error = (
            f"frame {frame.index} is {size[0]}x{size[1]} px, "
            f"the rig's camera {camera.width}x{camera.height}"
        )
        if not self._wrong_size_reported:
            self._wrong_size_reported = True
            self._event("wrong_size", f"{error}: such frames are unreadable", frame.index)
        return replace(frame, image=None, error=error, encoded=None)

    def _reanchor(self, frame: int, correction: SE2, from_frame: int | None) -> None:
        """The localizer anchored at ``frame`` the relative segment that began at ``from_frame``:
        revise that segment's stored poses and announce it."""
        self.recorder.revise(
            self.run_id, correction, before_frame=frame, floor=self.floor, from_frame=from_frame
        )
        if self.anchored_at_frame is None:
            self.anchored_at_frame = frame
            self.recorder.update_run(self.run_id, anchored_at_frame=frame)
        tx, ty = correction.translation_m
        message = (
            f"anchored to a marker at frame {frame}; unanchored poses before it corrected by "
            f"({tx:.4f}, {ty:.4f}) m, {correction.angle_deg:.2f} deg"
        )
        self._event("reanchored", message, frame)
        self.broadcaster.publish(ReanchorMessage(self.run_id, frame, correction, from_frame))

    def source_event(self, kind: str, message: str) -> None:
        """Called by the source (e.g. camera disconnected / reconnected), from its thread."""
        self._event(kind, message, self.counters.last_frame)

    def _event(self, kind: str, message: str, frame: int | None) -> None:
        self.recorder.add_event(self.run_id, kind, message, frame=frame)
        self.broadcaster.publish(EventMessage(self.run_id, kind, message, frame))

    def _update_counts(self) -> None:
        self.recorder.update_run(self.run_id, **self.counts())

    # --- live state -----------------------------------------------------------------------------

    @property
    def dropped(self) -> int:
        return (self.backlog.dropped if self.backlog is not None else 0) + self.source.dropped

    def counts(self) -> dict[str, int]:
        c = self.counters
        return {
            "frames": c.frames,
            "poses": c.poses,
            "dropped": self.dropped,
            "unreadable": c.unreadable,
            "kept_frames": self.keeper.kept,
        }

    def stats(self, *, ws_clients: int = 0, window_s: float = 30.0, frames: int = 20) -> LiveStats:
        """Frames/s over the last ``frames`` frames finished within ``window_s``; localizer latency
        over the last 30; arrival-to-broadcast percentiles over the last ``WINDOW_FRAMES``."""
        c = self.counters
        now = time.monotonic()
        recent = [t for t in list(c.finished_at)[-frames:] if now - t <= window_s]
        fps = (
            (len(recent) - 1) / (recent[-1] - recent[0])
            if len(recent) >= 2 and recent[-1] > recent[0]
            else 0.0
        )
        latencies = np.array(list(c.latencies_ms)[-30:], dtype=np.float64)
        path = c.arrival_to_broadcast.percentiles()
        return LiveStats(
            frames_per_s=round(fps, 3),
            latency_ms=round(float(latencies.mean()), 3) if latencies.size else 0.0,
            latency_p95_ms=round(float(np.percentile(latencies, 95)), 3) if latencies.size else 0.0,
            arrival_to_broadcast_p50_ms=path.p50_ms if path else None,
            arrival_to_broadcast_p95_ms=path.p95_ms if path else None,
            arrival_to_broadcast_p99_ms=path.p99_ms if path else None,
            dropped=self.dropped,
            last_frame=c.last_frame,
            last_status=c.last_status,
            ws_clients=ws_clients,
        )

    def live_jpeg(self, *, max_hz: float, width: int, draw: OverlayDrawer | None) -> bytes | None:
        """The newest frame with the detection overlay as JPEG; re-encoded at most ``max_hz`` times
        per second (otherwise the cached bytes).  None before the first frame."""
        with self._jpeg_lock:
            now = time.monotonic()
            with self._latest_lock:
                latest, seq = self._latest, self._latest_seq
            if self._jpeg is not None and (
                self._jpeg[0] == seq or now - self._jpeg[1] < 1.0 / max_hz
            ):
                return self._jpeg[2]
            if latest is None:
                return None
            frame, result = latest
            image = frame.image if frame.image is not None else decode_image(frame.encoded or b"")
            if image is None:
                return None
            if draw is not None:
                try:
                    image = draw(image, result, self.rig)
                except Exception:
                    log.exception("run %d: drawing the overlay failed", self.run_id)
            if width and image.shape[1] > width:
                height = round(image.shape[0] * width / image.shape[1])
                image = cv2.resize(image, (width, height), interpolation=cv2.INTER_AREA)
            ok, buffer = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, 80])
            if not ok:
                return None
            self._jpeg = (seq, now, buffer.tobytes())
            return self._jpeg[2]


def finish_fields(status: RunStatus, error: str | None) -> dict:
    return {"status": str(status), "stopped_at": utc_now(), "error": error}
