"""Frame sources: image folders, video files, cameras, the simulator, and pushed JPEGs.

Every source yields ``SourceFrame``s.  A frame that cannot be read is still
yielded (``image`` None, ``error`` says why) so that the pose file keeps one
row per input frame.  Opening a source that cannot work raises SourceError
with a one-line reason.

Live sources (camera, push, paced simulator) produce frames at their own pace;
the consumer decides what to drop (see ``server.runner``).  Recorded sources
(folder, video) are read as fast as the consumer asks.
"""

from __future__ import annotations

import logging
import queue
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from groundgazer.errors import SourceError

log = logging.getLogger(__name__)

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".webp")
VIDEO_SUFFIXES = (".mp4", ".avi", ".mkv", ".mov", ".webm", ".mjpeg", ".mjpg", ".m4v")
DEFAULT_FOLDER_FPS = 25.0 / 3.0  # the paper's camera: 8.33 frames/s


@dataclass(frozen=True)
class SourceFrame:
    """One input frame.  ``image`` is HxWx3 uint8 BGR, or None when unreadable (``error`` says why)."""

    index: int
    t: float
    image: np.ndarray | None
    error: str | None = None


def decode_image(data: bytes) -> np.ndarray | None:
    """Decode encoded image bytes (JPEG, PNG, ...) to BGR uint8, or None if they are not an image."""
    if not data:
        return None
    buffer = np.frombuffer(data, dtype=np.uint8)
    image = cv2.imdecode(buffer, cv2.IMREAD_COLOR)
    if image is None or image.ndim != 3 or image.shape[2] != 3:
        return None
    return image


class FrameSource:
    """Base class; iterate ``frames()``, call ``close()`` (or use ``with``)."""

    live: bool = False
    fps: float | None = None
    description: str = ""

    def frames(self) -> Iterator[SourceFrame]:
        raise NotImplementedError

    def close(self) -> None:
        """Release the device or file; safe to call twice and from another thread."""

    def __len__(self) -> int:
        raise TypeError(f"{type(self).__name__} has no fixed length")

    def __enter__(self) -> FrameSource:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class ImageFolderSource(FrameSource):
    """The images in a folder, sorted by file name; t = index / fps."""

    def __init__(self, folder: str | Path, *, fps: float | None = None):
        folder = Path(folder)
        if not folder.is_dir():
            raise SourceError(f"{folder}: not a folder")
        self.paths = sorted(p for p in folder.iterdir() if p.is_file() and p.suffix.lower() in IMAGE_SUFFIXES)
        if not self.paths:
            raise SourceError(f"{folder}: no images ({', '.join(IMAGE_SUFFIXES)}) in this folder")
        self.fps = fps or DEFAULT_FOLDER_FPS
        self.description = f"folder {folder} ({len(self.paths)} images)"

    def __len__(self) -> int:
        return len(self.paths)

    def frames(self) -> Iterator[SourceFrame]:
        assert self.fps is not None
        for index, path in enumerate(self.paths):
            t = index / self.fps
            try:
                image = decode_image(path.read_bytes())
            except OSError as exc:
                yield SourceFrame(index, t, None, f"{path.name}: cannot read ({exc.strerror or exc})")
                continue
            if image is None:
                yield SourceFrame(index, t, None, f"{path.name}: not a decodable image")
            else:
                yield SourceFrame(index, t, image)


class VideoFileSource(FrameSource):
    """A video file read with OpenCV; t = index / fps (the file's fps unless given)."""

    def __init__(self, path: str | Path, *, fps: float | None = None):
        path = Path(path)
        if not path.is_file():
            raise SourceError(f"{path}: file not found")
        self.path = path
        self._capture = cv2.VideoCapture(str(path))
        if not self._capture.isOpened():
            raise SourceError(f"{path}: cannot open as a video")
        ok, _ = self._capture.read()
        if not ok:
            self._capture.release()
            raise SourceError(f"{path}: no readable frame in this video")
        self._capture.set(cv2.CAP_PROP_POS_FRAMES, 0)
        file_fps = self._capture.get(cv2.CAP_PROP_FPS)
        self.fps = fps or (file_fps if file_fps and file_fps > 0 else DEFAULT_FOLDER_FPS)
        count = int(self._capture.get(cv2.CAP_PROP_FRAME_COUNT) or 0)
        self._count = count if count > 0 else None
        self.description = f"video {path}"
        self._lock = threading.Lock()

    def __len__(self) -> int:
        if self._count is None:
            raise TypeError("video length unknown")
        return self._count

    def frames(self) -> Iterator[SourceFrame]:
        assert self.fps is not None
        index = 0
        while True:
            with self._lock:
                if not self._capture.isOpened():
                    return
                ok, image = self._capture.read()
            if not ok:
                return
            yield SourceFrame(index, index / self.fps, image)
            index += 1

    def close(self) -> None:
        with self._lock:
            self._capture.release()


class CameraSource(FrameSource):
    """A camera through OpenCV (``camera:N``); reconnects when it drops and reports each drop.

    ``on_event(kind, message)`` is called with kind ``disconnected`` or ``reconnected``.
    """

    live = True

    def __init__(
        self,
        index: int,
        *,
        reconnect_interval_s: float = 1.0,
        on_event: Callable[[str, str], None] | None = None,
        open_capture: Callable[[int], cv2.VideoCapture] | None = None,
    ):
        self.index = index
        self.reconnect_interval_s = reconnect_interval_s
        self.on_event = on_event or (lambda kind, message: None)
        self._open_capture = open_capture or (lambda i: cv2.VideoCapture(i))
        self._stop = threading.Event()
        self._capture = self._open_capture(index)
        if not self._capture.isOpened():
            raise SourceError(f"camera:{index}: cannot open the camera")
        fps = self._capture.get(cv2.CAP_PROP_FPS)
        self.fps = fps if fps and fps > 0 else None
        self.description = f"camera {index}"
        self.drops = 0

    def frames(self) -> Iterator[SourceFrame]:
        start = time.monotonic()
        index = 0
        while not self._stop.is_set():
            ok, image = self._capture.read()
            if ok and image is not None:
                yield SourceFrame(index, time.monotonic() - start, image)
                index += 1
                continue
            self.drops += 1
            self.on_event("disconnected", f"camera:{self.index} stopped delivering frames")
            log.warning("camera:%d dropped; reconnecting", self.index)
            self._capture.release()
            while not self._stop.wait(self.reconnect_interval_s):
                self._capture = self._open_capture(self.index)
                if self._capture.isOpened():
                    self.on_event("reconnected", f"camera:{self.index} is back")
                    break

    def close(self) -> None:
        self._stop.set()
        self._capture.release()


class SimulatorSource(FrameSource):
    """The simulator as a camera: renders frames of a drive, optionally paced in real time, looping."""

    def __init__(
        self,
        *,
        preset: str = "paper",
        seed: int = 0,
        frames: int = 400,
        realtime: bool = True,
        loop: bool = True,
        speedup: float = 1.0,
    ):
        from groundgazer.sim import Simulator, preset as sim_preset

        self.simulator = Simulator(sim_preset(preset), seed=seed, frames=frames)
        self.fps = self.simulator.fps
        self.live = realtime
        self.loop = loop
        self.speedup = speedup
        self.description = f"simulator ({preset}, seed {seed}, {frames} frames{', looping' if loop else ''})"
        self._stop = threading.Event()

    @property
    def rig(self):
        return self.simulator.rig

    @property
    def floor(self):
        return self.simulator.floor

    def __len__(self) -> int:
        if self.loop:
            raise TypeError("a looping simulator has no length")
        return len(self.simulator)

    def frames(self) -> Iterator[SourceFrame]:
        assert self.fps is not None
        n = len(self.simulator)
        period = 1.0 / (self.fps * self.speedup)
        start = time.monotonic()
        index = 0
        while not self._stop.is_set():
            k = index % n
            if index >= n and not self.loop:
                return
            image = self.simulator.render(k)
            if self.live:
                delay = start + index * period - time.monotonic()
                if delay > 0 and self._stop.wait(delay):
                    return
            yield SourceFrame(index, index / self.fps, image)
            index += 1

    def truth(self, index: int):
        """Ground truth of the ``index``-th yielded frame (looping drives repeat the same poses)."""
        return self.simulator.truth(index % len(self.simulator))

    def close(self) -> None:
        self._stop.set()


class PushSource(FrameSource):
    """Frames pushed in by a robot (encoded JPEG/PNG bytes), e.g. over HTTP or a WebSocket.

    The queue is bounded: when the consumer falls behind, the oldest frame is
    dropped and counted, so memory never grows without bound.
    """

    live = True

    def __init__(self, *, max_queue: int = 4):
        self._queue: queue.Queue[SourceFrame | None] = queue.Queue(maxsize=max_queue)
        self._lock = threading.Lock()
        self._next_index = 0
        self._start = time.monotonic()
        self.dropped = 0
        self.description = "pushed frames"
        self._closed = False

    def push(self, data: bytes, *, t: float | None = None) -> SourceFrame:
        """Queue one encoded frame; returns the frame as queued (image None if it did not decode)."""
        image = decode_image(data)
        with self._lock:
            if self._closed:
                raise SourceError("push source is closed")
            index = self._next_index
            self._next_index += 1
            frame = SourceFrame(
                index,
                t if t is not None else time.monotonic() - self._start,
                image,
                None if image is not None else "pushed data is not a decodable image",
            )
            while True:
                try:
                    self._queue.put_nowait(frame)
                    break
                except queue.Full:
                    try:
                        self._queue.get_nowait()
                        self.dropped += 1
                    except queue.Empty:
                        pass
        return frame

    def frames(self) -> Iterator[SourceFrame]:
        while True:
            frame = self._queue.get()
            if frame is None:
                return
            yield frame

    def close(self) -> None:
        with self._lock:
            if self._closed:
                return
            self._closed = True
        while True:
            try:
                self._queue.put_nowait(None)
                return
            except queue.Full:
                try:
                    self._queue.get_nowait()
                except queue.Empty:
                    pass


def open_source(
    spec: str,
    *,
    fps: float | None = None,
    sim_preset: str = "paper",
    sim_seed: int = 0,
    sim_frames: int = 400,
    realtime: bool = True,
    on_event: Callable[[str, str], None] | None = None,
) -> FrameSource:
    """Open ``sim`` | ``sim:PRESET`` | ``camera:N`` | ``push`` | an image folder | a video file."""
    spec = spec.strip()
    if spec == "sim" or spec.startswith("sim:"):
        preset = spec.partition(":")[2] or sim_preset
        return SimulatorSource(preset=preset, seed=sim_seed, frames=sim_frames, realtime=realtime)
    if spec.startswith("camera:"):
        number = spec.partition(":")[2]
        if not number.isdigit():
            raise SourceError(f"{spec}: expected camera:N with N a camera number")
        return CameraSource(int(number), on_event=on_event)
    if spec == "push":
        return PushSource()
    path = Path(spec).expanduser()
    if path.is_dir():
        return ImageFolderSource(path, fps=fps)
    if path.is_file():
        if path.suffix.lower() in IMAGE_SUFFIXES:
            raise SourceError(f"{path}: a single image is not a source; give the folder that holds the frames")
        return VideoFileSource(path, fps=fps)
    raise SourceError(f"{spec}: no such folder or file (sources: sim, camera:N, push, an image folder, a video file)")
