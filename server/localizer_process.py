"""A run's localizer behind one object, in the server's process or in a child process of its own.

``FrameLocalizer`` is what a run's worker talks to: ``localize(frame: SourceFrame) ->
FrameResult``, ``reset()`` (fresh tracking: a looping drive started over; after a death, a
new process), ``close()`` and ``pid``.  Two kinds:

- ``InProcessLocalizer`` wraps any ``LocalizerLike`` (``process(image, t=, frame=)``), as the
  tests' fake localizers are; it runs in the worker's thread.
- ``LocalizerProcess`` owns a child process that localizes the frames it is sent, so runs
  use the machine's cores and never share one interpreter lock.  The localizer is built in
  the server, as before (a bad rig is still the request's error), and sent pickled (3 MB,
  milliseconds); the child keeps those bytes, so ``reset()`` is a fresh copy, not a rebuild.
  Children come from multiprocessing's "forkserver": a plain fork of the server would copy
  its threads' locks with no one to release them, and a "spawn" child imports OpenCV, numpy
  and the localizer afresh (0.65 s of CPU, 3.5 s at a load average of 13) before its first
  pose.  The fork server is one single-threaded process that imported those once
  (``warm_up()``, called when the server starts); each run's process is a fork of it, ready
  in tens of milliseconds.

How a frame crosses (one frame in flight at a time, the worker waits for its result):

- a decoded image (today's sources decode before the run sees the frame) is copied into one
  of a small ring of ``multiprocessing.shared_memory`` buffers of the camera's size, and only
  the buffer's number and the shape go through the pipe: one ~7 MB memcpy, no pickling;
- a frame that has only its encoded bytes (``image`` None, ``encoded`` set: every pushed
  frame) is sent as the bytes (one pickled copy, ~350 kB) and decoded in the child, only
  what the localizer reads (``localizer_input``), so the server's process decodes nothing;
- an unreadable frame is sent as nothing.

The ``FrameResult`` comes back pickled, without ``measurement.marker_mask`` (the marker
sheets' window maps, ~335 kB a frame, which only ``groundgazer check`` draws): ~12 kB.

A child that dies (kill -9, a segfault, the OOM killer) is noticed within ``POLL_S``: the
call raises ``LocalizerDied`` with the exit code or signal; ``reset()`` then starts a new
one.  A child whose parent dies reads the end of its pipe and exits, so a killed server
leaves no localizer behind.
"""

from __future__ import annotations

import contextlib
import logging
import multiprocessing
import os
import pickle
import signal
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import replace
from multiprocessing.connection import Connection
from multiprocessing.shared_memory import SharedMemory
from typing import Any, Protocol

import numpy as np

from groundgazer.jpeg import DecodedRegion
from groundgazer.localize.result import FrameResult
from groundgazer.rig import Rig
from groundgazer.sources import SourceFrame, decode_image
from groundgazer.tuning import tune_process

log = logging.getLogger(__name__)

POLL_S = 0.1  # how often a waiting worker checks that its child is alive
START_TIMEOUT_S = 120.0  # spawn + imports + building the localizer, on a very loaded machine
RING_SIZE = 2  # shared-memory frame buffers per run
BACKLOG_FRAMES = 8  # frames of a live run that may wait for its localizer (active_run.FrameBacklog)
# What the fork server imports once, so that no run's process pays for it
PRELOAD = ["groundgazer.localize", "groundgazer.sources", "server.localizer_process"]
_CONTEXT = multiprocessing.get_context("forkserver")


def warm_up() -> None:
    """Start the fork server now (it imports ``PRELOAD`` in the background), so the first
    run's localizer process does not wait for it."""
    from multiprocessing import forkserver

    _CONTEXT.set_forkserver_preload(PRELOAD)
    forkserver.ensure_running()


class LocalizerLike(Protocol):
    """What a run needs of ``groundgazer.localize.Localizer``."""

    def process(
        self, image: np.ndarray | DecodedRegion | None, *, t: float, frame: int
    ) -> FrameResult: ...


def localizer_input(
    frame: SourceFrame, localizer: LocalizerLike
) -> np.ndarray | DecodedRegion | None:
    """What ``localizer.process`` takes for ``frame``: its image, or, when the source left it
    encoded, the region the localizer asks for (``Localizer.wanted_region``) decoded from its
    bytes (``SourceFrame.decoded``); a localizer that names no region (the tests' fakes) gets
    the whole frame as an array.  None: the bytes do not decode (an unreadable frame)."""
    wanted = getattr(localizer, "wanted_region", None)
    if wanted is None:
        if frame.image is not None or frame.encoded is None:
            return frame.image
        return decode_image(frame.encoded)
    return frame.decoded(wanted())


class FrameLocalizer(Protocol):
    """A run's localizer as its worker sees it (see the module docstring)."""

    @property
    def pid(self) -> int | None: ...

    def localize(self, frame: SourceFrame) -> FrameResult: ...

    def prefetch(self, frame: SourceFrame, *, wait_s: float = 0.0) -> None: ...

    def reset(self) -> None: ...

    def close(self) -> None: ...


class LocalizerDied(RuntimeError):
    """The localizer's process ended while the run needed it (killed, crashed, out of memory)."""


class InProcessLocalizer:
    """A ``LocalizerLike`` in the caller's thread; ``reset()`` builds a new one with ``make``."""

    def __init__(self, localizer: LocalizerLike, make: Callable[[], LocalizerLike]):
        self.localizer = localizer
        self.make = make

    @property
    def pid(self) -> int | None:
        return os.getpid()

    def localize(self, frame: SourceFrame) -> FrameResult:
        return self.localizer.process(
            localizer_input(frame, self.localizer), t=frame.t, frame=frame.index
        )

    def prefetch(self, frame: SourceFrame, *, wait_s: float = 0.0) -> None:
        pass  # (decoded when localized, in the caller's thread)

    def reset(self) -> None:
        self.localizer = self.make()

    def close(self) -> None:
        pass


def frame_localizer(
    made: LocalizerLike | FrameLocalizer, make: Callable[[], LocalizerLike | FrameLocalizer]
) -> FrameLocalizer:
    """What a ``localizer_factory`` made, as a ``FrameLocalizer`` (plain localizers wrapped)."""
    if isinstance(made, LocalizerProcess | InProcessLocalizer):
        return made
    return InProcessLocalizer(made, make)  # type: ignore[arg-type]


class LocalizerProcess:
    """``localizer`` (built, picklable, for frames of ``rig``'s camera) in a child process;
    see the module docstring.  The process starts here and gets ready in the background; the
    first ``localize`` waits for it.  Not for concurrent ``localize`` calls; ``close()`` may
    be called from any thread.
    """

    def __init__(self, localizer: LocalizerLike, rig: Rig, *, ring_size: int = RING_SIZE):
        self._blueprint = pickle.dumps(localizer, protocol=pickle.HIGHEST_PROTOCOL)
        self.frame_shape = (rig.camera.height, rig.camera.width, 3)
        size = int(np.prod(self.frame_shape))
        self._ring = [SharedMemory(create=True, size=size) for _ in range(ring_size)]
        self._next_slot = 0
        self._lock = threading.Lock()  # sending and closing
        self._closed = False
        _CONTEXT.set_forkserver_preload(PRELOAD)  # (no-op once the fork server runs)
        self._context = _CONTEXT
        self._process: Any = None
        self._conn: Connection | None = None
        self._ahead: Connection | None = None  # frames to decode ahead (see prefetch)
        self._ahead_lock = threading.Lock()
        self._ready = False
        self.started = 0  # processes started (1 + restarts)
        self._start()

    # --- process ---------------------------------------------------------------------------------

    def _start(self) -> None:
        parent_end, child_end = self._context.Pipe(duplex=True)
        ahead_reader, ahead_writer = self._context.Pipe(duplex=False)
        process = self._context.Process(
            target=_child_main,
            args=(
                child_end,
                self._blueprint,
                self.frame_shape,
                [s.name for s in self._ring],
                ahead_reader,
            ),
            name="gg-localizer",
            daemon=True,  # ended by multiprocessing when the server exits normally
        )
        process.start()
        child_end.close()  # only the child holds it now: its death is our end of file
        ahead_reader.close()
        self._process, self._conn, self._ready = process, parent_end, False
        self._ahead = ahead_writer
        self.started += 1
        log.info("localizer process %d started", process.pid)

    @property
    def pid(self) -> int | None:
        return self._process.pid if self._process is not None else None

    @property
    def alive(self) -> bool:
        return self._process is not None and self._process.is_alive()

    def reset(self) -> None:
        """Fresh tracking: the child builds a new localizer; a dead child is replaced."""
        with self._lock:
            if self._closed:
                return
            if self.alive:
                assert self._conn is not None
                with contextlib.suppress(OSError, ValueError):
                    self._conn.send(("reset",))
                    return
            self._end_process()
            self._start()

    def close(self) -> None:
        """End the child (its pipe closed, then SIGTERM, then SIGKILL) and free the buffers."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
            self._end_process()
            for shm in self._ring:
                with contextlib.suppress(BufferError, OSError):
                    shm.close()
                with contextlib.suppress(FileNotFoundError):
                    shm.unlink()

    def _end_process(self) -> None:
        process, conn = self._process, self._conn
        with self._ahead_lock:
            if self._ahead is not None:
                with contextlib.suppress(OSError):
                    self._ahead.close()
                self._ahead = None
        if conn is not None:
            with contextlib.suppress(OSError):
                conn.close()  # an idle child reads end of file and exits by itself
        if process is None:
            return
        process.join(1.0)
        if process.is_alive():
            process.terminate()
            process.join(2.0)
        if process.is_alive():
            process.kill()
            process.join(2.0)
        with contextlib.suppress(ValueError):
            process.close()
        self._process = None

    # --- frames ----------------------------------------------------------------------------------

    def localize(self, frame: SourceFrame) -> FrameResult:
        """The localizer's result for ``frame``; LocalizerDied if the child ended meanwhile,
        the localizer's own exception if it raised one."""
        if not self._ready:
            self._expect("ready")
        with self._lock:
            if self._closed or self._conn is None:
                raise LocalizerDied("the localizer process was closed")
            message = self._frame_message(frame)
            try:
                self._conn.send(message)
            except (OSError, ValueError) as exc:
                raise self._died() from exc
        kind, payload = self._expect("result", "error")
        if kind == "error":
            raise payload
        return payload

    def prefetch(self, frame: SourceFrame, *, wait_s: float = 0.0) -> None:
        """Start decoding ``frame`` (left encoded) in the child now, on a thread of its own, so
        that its decode overlaps the localization of the frames before it; ``localize(frame)``
        then takes the decoded frame instead of decoding it.  Call it as the frame arrives (the
        run's reader thread), in order; ``wait_s``: how long the frame may wait for the
        localizer while newer ones wait (the run's backlog; later it is dropped, so it is not
        decoded either).  A frame the child had no time for is decoded when localized, as
        without this.  Frames with pixels need no decode: nothing is sent."""
        if not frame.left_encoded or not self._ready:
            return
        with self._ahead_lock:
            if self._ahead is None:
                return
            with contextlib.suppress(OSError, ValueError):  # a dead child: localize says so
                self._ahead.send((frame.index, frame.arrived + wait_s, frame.encoded))

    def _frame_message(self, frame: SourceFrame) -> tuple:
        image = frame.image
        if image is None:
            if frame.encoded is not None:
                return ("frame", frame.index, frame.t, "encoded", frame.encoded)
            return ("frame", frame.index, frame.t, "none", None)
        if image.shape == self.frame_shape and image.dtype == np.uint8:
            slot = self._next_slot
            self._next_slot = (slot + 1) % len(self._ring)
            view = np.ndarray(self.frame_shape, dtype=np.uint8, buffer=self._ring[slot].buf)
            view[...] = image
            del view  # no view may outlive the buffer (close() would refuse to free it)
            return ("frame", frame.index, frame.t, "shm", slot)
        return ("frame", frame.index, frame.t, "array", image)  # (another size: pickled)

    def _expect(self, *kinds: str) -> tuple[str, Any]:
        """The child's next message, of one of ``kinds``; LocalizerDied if it ends first."""
        deadline = time.monotonic() + START_TIMEOUT_S if not self._ready else None
        while True:
            conn = self._conn
            if conn is None:
                raise LocalizerDied("the localizer process was closed")
            try:
                if conn.poll(POLL_S):
                    kind, payload = conn.recv()
                    break
            except (EOFError, OSError, ValueError) as exc:
                raise self._died() from exc
            if not self.alive:
                raise self._died()
            if deadline is not None and time.monotonic() > deadline:
                raise LocalizerDied(
                    f"the localizer process {self.pid} was not ready after {START_TIMEOUT_S:.0f} s"
                )
        if kind == "ready":
            self._ready = True
            if "ready" not in kinds:
                return self._expect(*kinds)
        elif kind == "failed":
            raise LocalizerDied(f"the localizer could not start: {payload}")
        if kind not in kinds:
            raise LocalizerDied(f"the localizer process sent {kind!r}, expected {kinds}")
        return kind, payload

    def _died(self) -> LocalizerDied:
        pid, process = self.pid, self._process
        if self._closed:
            return LocalizerDied("the localizer process was closed")
        code = None
        if process is not None:
            process.join(1.0)
            code = process.exitcode
        return LocalizerDied(f"the localizer process {pid} {describe_exit(code)}")


def describe_exit(code: int | None) -> str:
    """'was killed by SIGKILL', 'exited with code 3', ... for a ``Process.exitcode``."""
    if code is None:
        return "stopped answering"
    if code < 0:
        try:
            name = signal.Signals(-code).name
        except ValueError:
            name = f"signal {-code}"
        hint = " (kill -9 or the out-of-memory killer)" if -code == signal.SIGKILL else ""
        return f"was killed by {name}{hint}"
    return f"exited with code {code}"


# --- the child ------------------------------------------------------------------------------------


class _DecodedAhead:
    """The child's frames decoded ahead (``LocalizerProcess.prefetch``): a thread reads the
    ahead pipe as frames arrive and decodes them in order, as the run's backlog hands them
    to the localizer (``server.active_run.FrameBacklog``), at most ``KEEP`` ahead of the one
    localized.  It skips what the backlog will have dropped by the time the localizer gets to
    it (a frame past its wait by then, while a newer one waits; the localizer's time per frame
    is followed as it goes), all but the newest ``WAITING``, and frames the localizer has
    passed, so that a localizer that cannot keep up spends no decode on a frame it drops.
    ``take(index)`` waits for that frame's decode if it was started, ``finished()`` says the
    frame is done.  The whole frame is decoded (the region the localizer will ask for is its
    main thread's state); its pixels are those of any region decode (``groundgazer.jpeg``)."""

    KEEP = 2  # decoded frames held at once (7 MB each)
    WAITING = BACKLOG_FRAMES  # encoded frames held, as many as the run's backlog
    POLL_S = 0.02  # how often a thread with frames waiting but no room looks for new ones

    def __init__(self, conn: Connection, *, takes_regions: bool):
        self._conn = conn
        self._takes_regions = takes_regions  # a DecodedRegion, or (the tests' fakes) an array
        self._cond = threading.Condition()
        self._frames: dict[int, tuple[bool, Any]] = {}  # index -> (done, decoded or None)
        self._taken = -1  # the last frame index localized
        self._started = 0.0  # time.monotonic() when the localizer took it
        self._busy = False
        self._frame_s = 0.0  # the localizer's time per frame, smoothed
        threading.Thread(target=self._run, name="gg-decode-ahead", daemon=True).start()

    def _room(self) -> bool:
        with self._cond:
            return len(self._frames) < self.KEEP

    def _run(self) -> None:
        waiting: deque[tuple[int, float, bytes]] = deque()  # (index, wait until, bytes)
        while True:
            try:  # read what arrived; block only when there is nothing to decode
                if not waiting:
                    waiting.append(self._conn.recv())
                elif not self._room():
                    self._conn.poll(self.POLL_S)
                while self._conn.poll(0):
                    waiting.append(self._conn.recv())
            except (EOFError, OSError):
                return
            while len(waiting) > self.WAITING:
                waiting.popleft()
            with self._cond:
                # when the localizer takes the next frame decoded here
                free = self._started + self._frame_s if self._busy else time.monotonic()
                taken_at = free + self._frame_s * len(self._frames)
                while waiting and (
                    waiting[0][0] <= self._taken or (len(waiting) > 1 and waiting[0][1] < taken_at)
                ):
                    waiting.popleft()
                if not waiting or len(self._frames) >= self.KEEP:
                    continue
                index, _, data = waiting.popleft()
                self._frames[index] = (False, None)
            decoded: Any
            try:
                frame = SourceFrame(index, 0.0, None, encoded=data)
                decoded = frame.decoded(None) if self._takes_regions else decode_image(data)
            except Exception:  # decoded again when localized, where a failure is reported
                log.exception("decoding frame %d ahead failed", index)
                decoded = _NOT_DECODED
            with self._cond:
                if index in self._frames:
                    self._frames[index] = (True, decoded)
                self._cond.notify_all()

    def take(self, index: int) -> Any:
        """Frame ``index`` decoded (None: it does not decode), or ``_NOT_DECODED``."""
        with self._cond:
            self._taken = max(self._taken, index)
            self._started, self._busy = time.monotonic(), True
            while index in self._frames and not self._frames[index][0]:
                self._cond.wait()
            entry = self._frames.pop(index, None)
            for older in [k for k in self._frames if k < index]:
                del self._frames[older]  # frames before this one will not be localized
        return _NOT_DECODED if entry is None else entry[1]

    def finished(self) -> None:
        """The frame last taken is localized."""
        with self._cond:
            if self._busy:
                spent = time.monotonic() - self._started
                self._frame_s = spent if not self._frame_s else 0.8 * self._frame_s + 0.2 * spent
            self._busy = False


_NOT_DECODED = object()


def _child_main(
    conn: Connection,
    blueprint: bytes,
    shape: tuple[int, int, int],
    ring_names: list[str],
    ahead_conn: Connection,
) -> None:
    """The localizer process: unpickle, say ready, then answer frames until the pipe ends."""
    # Ctrl+C in a terminal reaches the whole process group: the server ends its children itself.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    tune_process()  # one BLAS thread, frame buffers reused (groundgazer/tuning.py)
    try:
        ring = [SharedMemory(name=name) for name in ring_names]
        localizer = pickle.loads(blueprint)
    except Exception as exc:
        conn.send(("failed", f"{type(exc).__name__}: {exc}"))
        return
    ahead = _DecodedAhead(ahead_conn, takes_regions=hasattr(localizer, "wanted_region"))
    conn.send(("ready", os.getpid()))
    while True:
        try:
            message = conn.recv()
        except (EOFError, OSError):
            break  # the server closed the pipe, or died
        if message[0] == "reset":
            localizer = pickle.loads(blueprint)  # as built: no tracking carried over
            continue
        _, index, t, kind, payload = message
        try:
            image: np.ndarray | DecodedRegion | None
            if kind == "shm":
                image = np.ndarray(shape, dtype=np.uint8, buffer=ring[payload].buf)
            elif kind == "encoded":
                decoded = ahead.take(index)
                image = (
                    localizer_input(SourceFrame(index, t, None, encoded=payload), localizer)
                    if decoded is _NOT_DECODED
                    else decoded
                )
            else:
                image = payload
            result = localizer.process(image, t=t, frame=index)
            if kind == "encoded":
                ahead.finished()
            del image
            reply: tuple[str, Any] = ("result", _lean(result))
        except Exception as exc:
            reply = ("error", exc)
        try:
            conn.send(reply)
        except (EOFError, OSError):
            break
        except Exception as exc:  # an exception or result that does not pickle
            conn.send(("error", RuntimeError(f"{type(exc).__name__}: {exc}")))
    for shm in ring:
        with contextlib.suppress(BufferError, OSError):
            shm.close()


def _lean(result: FrameResult) -> FrameResult:
    """``result`` without what no server-side consumer reads and costs most to send."""
    measurement = result.measurement
    if measurement is None or getattr(measurement, "marker_mask", None) is None:
        return result
    return replace(result, measurement=replace(measurement, marker_mask=None))
