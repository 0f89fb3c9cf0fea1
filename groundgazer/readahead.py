"""Reading ahead: a source's frames read and decoded in a thread while the caller localizes.

``cv2.imdecode`` and ``VideoCapture.read`` release the interpreter lock, so on a machine
with two cores a recording is read and decoded on one while the localizer works on the
other.  The queue between them is bounded (``depth`` frames), so memory stays a few frames
however slow the consumer is; frames come out in the order the source gives them, so the
poses are the same as reading in the caller's thread.
"""

from __future__ import annotations

import queue
import threading
from collections.abc import Iterator

from groundgazer.sources import SourceFrame

_END = object()


class _Failure:
    def __init__(self, error: BaseException):
        self.error = error


def read_ahead(frames: Iterator[SourceFrame], *, depth: int = 4) -> Iterator[SourceFrame]:
    """``frames`` as they are, read up to ``depth`` ahead in a thread.  An exception of the
    source is raised here, after the frames before it; closing this generator early stops
    the thread (and closes ``frames`` in it)."""
    if depth < 1:
        raise ValueError(f"depth: expected at least 1, got {depth}")
    pending: queue.Queue[object] = queue.Queue(maxsize=depth)
    stop = threading.Event()

    def put(item: object) -> bool:
        while not stop.is_set():
            try:
                pending.put(item, timeout=0.1)
                return True
            except queue.Full:
                continue
        return False

    def read() -> None:
        try:
            for frame in frames:
                if not put(frame):
                    break
        except BaseException as exc:
            put(_Failure(exc))
            return
        finally:
            close = getattr(frames, "close", None)
            if close is not None:
                close()
        put(_END)

    reader = threading.Thread(target=read, name="gg-read-ahead", daemon=True)
    reader.start()
    try:
        while True:
            item = pending.get()
            if item is _END:
                return
            if isinstance(item, _Failure):
                raise item.error
            assert isinstance(item, SourceFrame)
            yield item
    finally:
        stop.set()
        reader.join()
