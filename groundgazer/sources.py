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

import contextlib
import hashlib
import logging
import queue
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import cv2
import numpy as np

from groundgazer.errors import ImageTooLarge, SourceError, SourceGone
from groundgazer.jpeg import DecodedRegion, PixelBox, decode_jpeg_region, is_jpeg
from groundgazer.poses import rounded_time
from groundgazer.simcache import SimFrameCache

if TYPE_CHECKING:
    from groundgazer.floor import FloorMap
    from groundgazer.rig import Rig
    from groundgazer.sim import Simulator

log = logging.getLogger(__name__)

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".webp")
VIDEO_SUFFIXES = (".mp4", ".avi", ".mkv", ".mov", ".webm", ".mjpeg", ".mjpg", ".m4v")
DEFAULT_FOLDER_FPS = 25.0 / 3.0  # the paper's camera: 8.33 frames/s


@dataclass(frozen=True)
class SourceFrame:
    """One input frame.  ``image`` is HxWx3 uint8 BGR, or None: unreadable (``error`` says why),
    or, with ``encoded`` set and no ``error``, left encoded for its consumer to decode
    (``decoded``: only what the localizer reads; pushed frames, decoded in the run's localizer
    process).

    ``encoded``: the frame's original JPEG/PNG bytes when the source had them (pushed
    frames, the simulator's frame cache), so a consumer can store them without re-encoding.
    ``restart``: the scene jumped before this frame (a looping drive started over), so motion
    from earlier frames does not continue into it; a tracker should start afresh.
    ``arrived``: ``time.monotonic()`` when the frame reached us (the push request came in, the
    camera read returned, the source yielded it); the live latency is measured from it.
    """

    index: int
    t: float
    image: np.ndarray | None
    error: str | None = None
    encoded: bytes | None = field(default=None, repr=False)
    restart: bool = False
    arrived: float = field(default_factory=time.monotonic, compare=False, repr=False)

    def __post_init__(self) -> None:
        # frame / fps is 10.319999999999999 in binary: keep the microsecond every file writes
        object.__setattr__(self, "t", rounded_time(float(self.t)))

    @property
    def left_encoded(self) -> bool:
        """The frame has only its bytes, not yet decoded (not unreadable, so far)."""
        return self.image is None and self.encoded is not None and self.error is None

    @property
    def size(self) -> tuple[int, int] | None:
        """(width, height): the image's, or, for a frame left encoded, what its header declares
        (read without decoding it); None when it has neither."""
        if self.image is not None:
            return self.image.shape[1], self.image.shape[0]
        return image_size(self.encoded) if self.encoded is not None else None

    def decoded(self, region: PixelBox | None) -> DecodedRegion | np.ndarray | None:
        """What ``Localizer.process`` takes for ``region`` (``Localizer.wanted_region()``): the
        decoded image when there is one, else the region decoded from the JPEG bytes (None:
        unreadable)."""
        if self.image is not None:
            return self.image
        if self.encoded is None:
            return None
        if not is_jpeg(self.encoded):  # PNG and the rest: no region decode, the whole image
            return decode_image(self.encoded)
        size = image_size(self.encoded)
        if size is None:
            return None
        return decode_jpeg_region(self.encoded, region, frame_size=size)


# A decoded frame is width x height x 3 bytes: 50 Mpx is 150 MB, eight times a 1920x1200
# camera frame.  A 250 KB PNG can declare 16000 x 16000 px (768 MB decoded): such bytes are
# refused from their header, before anything is decoded.
MAX_FRAME_PIXELS = 50_000_000
_PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
# JPEG start-of-frame markers (SOF0..SOF15 but DHT C4, JPG C8 and DAC CC): they carry the size
_JPEG_SOF = frozenset(range(0xC0, 0xD0)) - {0xC4, 0xC8, 0xCC}


def image_size(data: bytes) -> tuple[int, int] | None:
    """(width, height) an encoded image declares in its header, read without decoding it; None
    when the header cannot be read.  PNG and JPEG are read here (their headers are a few bytes);
    other formats (BMP, TIFF, WebP, ...) through Pillow's lazy ``Image.open``."""
    if data.startswith(_PNG_MAGIC):
        if len(data) < 24 or data[12:16] != b"IHDR":
            return None
        return int.from_bytes(data[16:20], "big"), int.from_bytes(data[20:24], "big")
    if data.startswith(b"\xff\xd8"):
        return _jpeg_size(data)
    return _pillow_size(data)


def image_is_whole(data: bytes) -> bool:
    """Whether encoded bytes end as a whole image does: a JPEG with its end-of-image marker, a
    PNG with its IEND chunk (trailing zero padding allowed); other formats are not checked.
    Read without decoding: a frame cut off in transfer (a camera or robot link that dropped
    mid-frame) is told from one that arrived whole, whose data may still not decode."""
    end = data.rstrip(b"\0")
    if data.startswith(_PNG_MAGIC):
        return end.endswith(b"IEND\xaeB`\x82")
    if data.startswith(b"\xff\xd8"):
        return end.endswith(b"\xff\xd9")
    return True


def _jpeg_size(data: bytes) -> tuple[int, int] | None:
    """Walk the JPEG marker segments to the first start-of-frame (ITU T.81, B.2.2)."""
    at = 2
    while at + 4 <= len(data):
        if data[at] != 0xFF:
            return None
        marker = data[at + 1]
        if marker == 0xFF:  # fill byte
            at += 1
            continue
        if marker in (0x01, *range(0xD0, 0xD8)):  # markers without a length
            at += 2
            continue
        length = int.from_bytes(data[at + 2 : at + 4], "big")
        if length < 2:
            return None
        if marker in _JPEG_SOF:
            if at + 9 > len(data):
                return None
            height = int.from_bytes(data[at + 5 : at + 7], "big")
            width = int.from_bytes(data[at + 7 : at + 9], "big")
            return width, height
        if marker == 0xDA:  # start of scan before any frame header: not a JPEG we can use
            return None
        at += 2 + length
    return None


def _pillow_size(data: bytes) -> tuple[int, int] | None:
    import io

    from PIL import Image, UnidentifiedImageError

    try:
        with Image.open(io.BytesIO(data)) as image:  # lazy: reads the header only
            return image.size
    except (UnidentifiedImageError, OSError, ValueError, Image.DecompressionBombError):
        return None


def check_image_pixels(
    data: bytes, *, max_pixels: int = MAX_FRAME_PIXELS
) -> tuple[int, int] | None:
    """The header's (width, height) (None when unreadable); ImageTooLarge when it declares more
    than ``max_pixels`` pixels."""
    size = image_size(data)
    if size is not None and size[0] * size[1] > max_pixels:
        raise ImageTooLarge(
            f"the image declares {size[0]}x{size[1]} px, more than the {max_pixels} px allowed"
        )
    return size


def decode_image(data: bytes, *, max_pixels: int = MAX_FRAME_PIXELS) -> np.ndarray | None:
    """Decode encoded image bytes (JPEG, PNG, ...) to BGR uint8, or None if they are not an image.

    The header is read first (``check_image_pixels``): an image declaring more than
    ``max_pixels`` pixels raises ImageTooLarge, one without a readable header is None; neither
    is decoded."""
    if not data:
        return None
    if check_image_pixels(data, max_pixels=max_pixels) is None:
        return None  # no header to read the size from: not decoded either
    buffer = np.frombuffer(data, dtype=np.uint8)
    image = cv2.imdecode(buffer, cv2.IMREAD_COLOR)
    if image is None or image.ndim != 3 or image.shape[2] != 3:
        return None
    return image


EventCallback = Callable[[str, str], None]  # (kind, message), e.g. ("disconnected", "camera:0 ...")


class FrameSource:
    """Base class; iterate ``frames()``, call ``close()`` (or use ``with``).

    What a consumer (the server) may read of any source:
    ``live``: frames come at the source's own pace (camera, push, paced simulator), so a slow
    consumer must drop some; ``fps`` and ``description``; ``dropped``: frames the source itself
    discarded because its consumer fell behind; ``rig`` / ``floor``: the rig and floor map the
    frames were made with, when the source knows them (the simulator), else None;
    ``simulator``: the simulated drive behind the frames (its ground truth), else None;
    ``on_event``: set it to be told of the source's events (kind, message), e.g. a camera
    disconnecting and reconnecting.
    """

    live: bool = False
    fps: float | None = None
    description: str = ""
    dropped: int = 0
    rig: Rig | None = None
    floor: FloorMap | None = None
    simulator: Simulator | None = None
    on_event: EventCallback | None = None
    # The most pixels a frame may declare before it is decoded; a consumer that knows the camera
    # (the server, from the run's rig) lowers it.  Larger frames are yielded unreadable.
    max_pixels: int = MAX_FRAME_PIXELS

    def frames(self) -> Iterator[SourceFrame]:
        raise NotImplementedError

    def close(self) -> None:
        """Release the device or file; safe to call twice and from another thread."""

    def discard_pending(self) -> int:
        """Frames received but not yet yielded, thrown away (a run stopped before taking them):
        counted in ``dropped``; returns how many."""
        return 0

    def __len__(self) -> int:
        raise TypeError(f"{type(self).__name__} has no fixed length")

    def __enter__(self) -> FrameSource:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class ImageFolderSource(FrameSource):
    """The images in a folder, sorted by file name; t = index / fps.

    An image that cannot be read is an unreadable frame; when the folder itself is gone, or
    ``MISSING_IN_A_ROW`` images in a row were deleted, the source ends with SourceGone.
    """

    MISSING_IN_A_ROW = 3

    def __init__(self, folder: str | Path, *, fps: float | None = None):
        folder = Path(folder)
        if not folder.is_dir():
            raise SourceError(f"{folder}: not a folder")
        self.paths = sorted(
            p for p in folder.iterdir() if p.is_file() and p.suffix.lower() in IMAGE_SUFFIXES
        )
        if not self.paths:
            raise SourceError(f"{folder}: no images ({', '.join(IMAGE_SUFFIXES)}) in this folder")
        self.folder = folder
        self.fps = fps or DEFAULT_FOLDER_FPS
        self.description = f"folder {folder} ({len(self.paths)} images)"

    def __len__(self) -> int:
        return len(self.paths)

    def frames(self) -> Iterator[SourceFrame]:
        assert self.fps is not None
        missing = 0
        for index, path in enumerate(self.paths):
            t = index / self.fps
            try:
                image = decode_image(path.read_bytes(), max_pixels=self.max_pixels)
            except ImageTooLarge as exc:
                yield SourceFrame(index, t, None, f"{path.name}: {exc}")
                continue
            except OSError as exc:
                missing = missing + 1 if isinstance(exc, FileNotFoundError) else 0
                if missing >= self.MISSING_IN_A_ROW or not self.folder.is_dir():
                    what = (
                        "the folder is gone"
                        if not self.folder.is_dir()
                        else f"{missing} images in a row are gone"
                    )
                    raise SourceGone(
                        f"{self.folder}: {what} (at {path.name}, frame {index} of {len(self.paths)})"
                    ) from None
                yield SourceFrame(
                    index, t, None, f"{path.name}: cannot read ({exc.strerror or exc})"
                )
                continue
            missing = 0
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
        width = int(self._capture.get(cv2.CAP_PROP_FRAME_WIDTH) or 0)
        height = int(self._capture.get(cv2.CAP_PROP_FRAME_HEIGHT) or 0)
        if width * height > MAX_FRAME_PIXELS:  # read from the container, before any decoding
            self._capture.release()
            raise ImageTooLarge(
                f"{path}: its frames are {width}x{height} px, more than {MAX_FRAME_PIXELS} px"
            )
        self.frame_size = (width, height)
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
        self._closed = False

    def __len__(self) -> int:
        if self._count is None:
            raise TypeError("video length unknown")
        return self._count

    def frames(self) -> Iterator[SourceFrame]:
        """Every frame; SourceGone when the file is deleted or ends before its declared length
        (a recording cut short), so a consumer can tell that from reaching the end."""
        assert self.fps is not None
        index = 0
        while True:
            with self._lock:
                if not self._capture.isOpened():
                    return
                ok, image = self._capture.read()
            if not ok:
                if not self._closed:
                    self._check_complete(index)
                return
            if image.shape[0] * image.shape[1] > self.max_pixels:
                yield SourceFrame(index, index / self.fps, None, f"frame {index}: too large")
            else:
                yield SourceFrame(index, index / self.fps, image)
            index += 1

    def _check_complete(self, frames_read: int) -> None:
        if not self.path.is_file():
            raise SourceGone(f"{self.path}: the video file is gone (after frame {frames_read})")
        # (the container's frame count is an estimate for some formats: a little slack)
        if self._count is not None and frames_read + 2 < 0.98 * self._count:
            raise SourceGone(
                f"{self.path}: the video ended after {frames_read} of its {self._count} frames "
                "(cut short or damaged)"
            )

    def close(self) -> None:
        self._closed = True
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
        on_event: EventCallback | None = None,
        open_capture: Callable[[int], cv2.VideoCapture] | None = None,
    ):
        self.index = index
        self.reconnect_interval_s = reconnect_interval_s
        self.on_event = on_event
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
            self._report("disconnected", f"camera:{self.index} stopped delivering frames")
            log.warning("camera:%d dropped; reconnecting", self.index)
            self._capture.release()
            while not self._stop.wait(self.reconnect_interval_s):
                self._capture = self._open_capture(self.index)
                if self._capture.isOpened():
                    self._report("reconnected", f"camera:{self.index} is back")
                    break

    def _report(self, kind: str, message: str) -> None:
        if self.on_event is not None:
            self.on_event(kind, message)

    def close(self) -> None:
        self._stop.set()
        self._capture.release()


class SimulatorSource(FrameSource):
    """The simulator as a camera: frames of a drive, optionally paced in real time, looping.

    With ``cache_dir`` the frames are rendered once, by another process, into a
    ``SimFrameCache`` under it (keyed by preset, seed, frame count and configuration) and
    then replayed at the simulator's fps; until the cache is complete, frames come at render
    speed.  ``drafts`` (with ``cache_dir``, cameras of 1 Mpx or more): the first lap plays
    half-resolution drafts, enlarged (``groundgazer.sim.draft``, ~4x cheaper: camera rate on
    a free core), while the full frames are rendered behind them; a draft frame has no
    ``encoded`` bytes.
    Without a cache every frame is rendered when it is due (render speed, ~2 frames/s).
    ``t`` is the drive's clock (index / fps), also while rendering is slower than that.
    """

    simulator: Simulator
    rig: Rig
    floor: FloorMap

    def __init__(
        self,
        *,
        preset: str = "paper",
        seed: int = 0,
        frames: int = 400,
        realtime: bool = True,
        loop: bool = True,
        speedup: float = 1.0,
        cache_dir: str | Path | None = None,
        jpeg_quality: int = 95,
        drafts: bool = False,
        overrides: dict | None = None,
    ):
        from groundgazer.sim import Simulator
        from groundgazer.sim import preset as sim_preset
        from groundgazer.sim.presets import with_overrides

        if frames <= 0:
            raise SourceError(f"sim: frames must be > 0, got {frames}")
        config = sim_preset(preset)
        if overrides:
            config = with_overrides(config, **overrides)
        self.simulator = Simulator(config, seed=seed, frames=frames)
        self.rig, self.floor = self.simulator.rig, self.simulator.floor
        self.fps = self.simulator.fps
        self.live = realtime
        self.loop = loop
        self.speedup = speedup
        self.description = (
            f"simulator ({preset}, seed {seed}, {frames} frames{', looping' if loop else ''})"
        )
        self._stop = threading.Event()
        self.cache: SimFrameCache | None = None
        if drafts:
            from groundgazer.sim.draft import worth_drafting

            drafts = worth_drafting(config)
        if cache_dir is not None:
            digest = hashlib.sha1(repr((config, seed, frames, jpeg_quality)).encode()).hexdigest()[
                :12
            ]
            folder = Path(cache_dir) / f"{preset}-seed{seed}-{frames}f-{digest}"
            self.cache = SimFrameCache.shared(
                self.simulator, folder, quality=jpeg_quality, drafts=drafts
            )
            self.description += ", cached, drafts first" if drafts else ", cached"

    def __len__(self) -> int:
        if self.loop:
            raise TypeError("a looping simulator has no length")
        return len(self.simulator)

    def frames(self) -> Iterator[SourceFrame]:
        from groundgazer.sim.draft import enlarged

        assert self.fps is not None
        n = len(self.simulator)
        period = 1.0 / (self.fps * self.speedup)
        due = time.monotonic()
        index = 0
        while not self._stop.is_set():
            if index >= n and not self.loop:
                return
            k = index % n
            encoded = None
            if self.cache is not None:
                cached = self.cache.get(k, stop=self._stop)
                if cached is None:
                    return
                image = decode_image(cached.data)
                if cached.draft:
                    if image is not None:
                        image = enlarged(image, self.simulator.camera.size)
                else:
                    encoded = cached.data
            else:
                image = self.simulator.render(k)
            if self.live:
                now = time.monotonic()
                if due > now and self._stop.wait(due - now):
                    return
                # Late frames (still rendering) go out at once; the schedule never bursts to catch up.
                due = max(due, now) + period
            error = (
                None if image is not None else f"simulated frame {k}: cached JPEG does not decode"
            )
            yield SourceFrame(
                index, index / self.fps, image, error, encoded, restart=index > 0 and k == 0
            )
            index += 1

    def truth(self, index: int):
        """Ground truth of the ``index``-th yielded frame (looping drives repeat the same poses)."""
        return self.simulator.truth(index % len(self.simulator))

    def close(self) -> None:
        if not self._stop.is_set():
            self._stop.set()
            if self.cache is not None:
                self.cache.release()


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

    def push(
        self,
        data: bytes,
        *,
        t: float | None = None,
        image: np.ndarray | None = None,
        arrived: float | None = None,
        decode: bool = True,
    ) -> SourceFrame:
        """Queue one encoded frame; returns the frame as queued (image None if it did not decode).

        ``image``: the already decoded ``data`` (saves decoding it again).  ``decode`` False:
        only the header is read here (its size within ``max_pixels``) and the frame is queued
        with its bytes alone, for the consumer to decode (``SourceFrame.decoded``, e.g. in the
        run's localizer process); bytes that then do not decode are the consumer's unreadable
        frame.  ``arrived``: the ``time.monotonic()`` at which the frame's request came in
        (default: now)."""
        error = None
        if image is None and decode:
            try:
                image = decode_image(data, max_pixels=self.max_pixels)
            except ImageTooLarge:
                image = None
            if image is None:
                error = "pushed data is not a decodable image"
        elif image is None:
            try:
                readable = check_image_pixels(data, max_pixels=self.max_pixels) is not None
            except ImageTooLarge as exc:
                readable, error = False, f"pushed data: {exc}"
            if not readable:
                error = error or "pushed data has no readable JPEG/PNG header"
        encoded = data if error is None else None
        with self._lock:
            if self._closed:
                raise SourceError("push source is closed")
            index = self._next_index
            self._next_index += 1
            frame = SourceFrame(
                index,
                t if t is not None else time.monotonic() - self._start,
                image,
                error,
                encoded,
                arrived=arrived if arrived is not None else time.monotonic(),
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
        """Queued frames as they come; ends once closed and drained."""
        while True:
            try:
                frame = self._queue.get(timeout=0.1)
            except queue.Empty:
                if self._closed:
                    return
                continue
            if frame is None:
                return
            yield frame

    def discard_pending(self) -> int:
        discarded = 0
        while True:
            try:
                frame = self._queue.get_nowait()
            except queue.Empty:
                break
            if frame is None:  # the end marker of close(): keep it for frames()
                with contextlib.suppress(queue.Full):
                    self._queue.put_nowait(None)
                break
            discarded += 1
        with self._lock:
            self.dropped += discarded
        return discarded

    def close(self) -> None:
        """No more pushes; frames already queued are still delivered (none is dropped)."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
        with contextlib.suppress(queue.Full):
            self._queue.put_nowait(None)


MAX_CAMERA_INDEX = 9999  # OpenCV's device numbers are small; a larger one overflows its int


def camera_index(spec: str) -> int:
    """N of ``camera:N`` (0 <= N <= MAX_CAMERA_INDEX); SourceError with the reason otherwise."""
    number = spec.partition(":")[2].strip()
    if not (number.isascii() and number.isdecimal()) or len(number) > 4:
        raise SourceError(
            f"{spec[:40]}: expected camera:N with N a camera number (0..{MAX_CAMERA_INDEX})"
        )
    return int(number)


def open_source(
    spec: str,
    *,
    fps: float | None = None,
    sim_preset: str = "paper",
    sim_seed: int = 0,
    sim_frames: int = 400,
    realtime: bool = True,
    sim_loop: bool = True,
    sim_cache_dir: str | Path | None = None,
    sim_drafts: bool = False,
    sim_overrides: dict | None = None,
    on_event: EventCallback | None = None,
) -> FrameSource:
    """Open ``sim`` | ``sim:PRESET`` | ``camera:N`` | ``push`` | an image folder | a video file.

    ``sim_cache_dir``: render the simulated drive once into a frame cache there (see SimFrameCache),
    ``sim_drafts``: its first lap as drafts (see SimulatorSource);
    ``sim_overrides``: SimConfig fields to change (e.g. ``{"image_size": (640, 400)}``).
    """
    spec = spec.strip()
    if spec == "sim" or spec.startswith("sim:"):
        preset = spec.partition(":")[2] or sim_preset
        return SimulatorSource(
            preset=preset,
            seed=sim_seed,
            frames=sim_frames,
            realtime=realtime,
            loop=sim_loop,
            cache_dir=sim_cache_dir,
            drafts=sim_drafts,
            overrides=sim_overrides,
        )
    if spec.startswith("camera:"):
        return CameraSource(camera_index(spec), on_event=on_event)
    if spec == "push":
        return PushSource()
    path = Path(spec).expanduser()
    if path.is_dir():
        return ImageFolderSource(path, fps=fps)
    if path.is_file():
        if path.suffix.lower() in IMAGE_SUFFIXES:
            raise SourceError(
                f"{path}: a single image is not a source; give the folder that holds the frames"
            )
        return VideoFileSource(path, fps=fps)
    raise SourceError(
        f"{spec}: no such folder or file (sources: sim, camera:N, push, an image folder, a video file)"
    )
