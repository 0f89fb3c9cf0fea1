"""Delivering live messages (``server.messages``): ``Broadcaster`` and the WebSocket ``LiveHub``.

Worker threads call ``Broadcaster.publish(message)``: the message goes to the hub and to
every in-process listener (e.g. the viser scene), all of them sharing the message object
and its one JSON text.  ``LiveHub.publish`` is thread-safe and never blocks: the text is
handed to the event loop with ``loop.call_soon_threadsafe``.  On the loop, every subscriber
whose filter accepts the message gets it in its own bounded queue; a full queue drops its
OLDEST message and counts it, so a slow client never slows the localizer or the other
clients.  Each WebSocket's sender coroutine drains its queue.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import threading
from collections import deque
from collections.abc import Callable

from server.messages import LiveMessage

log = logging.getLogger(__name__)

Listener = Callable[[LiveMessage], None]


class Subscriber:
    """One client's bounded queue of encoded messages (touched only on the event loop)."""

    def __init__(self, *, run_id: int | None, maxsize: int):
        self.run_id = run_id  # None: follow the newest running run
        self.maxsize = maxsize
        self.queue: deque[str] = deque()
        self.dropped = 0  # messages dropped because this client fell behind
        self.delivered = 0
        self._ready = asyncio.Event()

    def put(self, text: str) -> None:
        if len(self.queue) >= self.maxsize:
            self.queue.popleft()
            self.dropped += 1
        self.queue.append(text)
        self._ready.set()

    async def get(self) -> str:
        """The oldest queued message, waiting for one."""
        while not self.queue:
            self._ready.clear()
            await self._ready.wait()
        self.delivered += 1
        return self.queue.popleft()


class LiveHub:
    """Thread-safe publish, loop-side fan-out to bounded per-client queues."""

    def __init__(
        self, *, queue_size: int = 256, newest_run: Callable[[], int | None] | None = None
    ):
        self.queue_size = queue_size
        self.newest_run = newest_run or (lambda: None)
        self._loop: asyncio.AbstractEventLoop | None = None
        self._subscribers: set[Subscriber] = set()
        self.published = 0

    def bind(self, loop: asyncio.AbstractEventLoop) -> None:
        """Attach to the server's event loop (the lifespan does this)."""
        self._loop = loop

    def publish(self, message: LiveMessage) -> None:
        """Send ``message.text`` to every client interested in ``message.run_id``; any thread."""
        loop = self._loop
        if loop is None or loop.is_closed():
            return
        text = message.text  # encoded in the caller's thread, once for all clients
        # RuntimeError: the loop closed between the check and the call (shutdown).
        with contextlib.suppress(RuntimeError):
            loop.call_soon_threadsafe(self._fan_out, message.run_id, text)

    def _fan_out(self, run_id: int, text: str) -> None:
        self.published += 1
        newest: int | None = None
        newest_known = False
        for subscriber in self._subscribers:
            target = subscriber.run_id
            if target is None:
                if not newest_known:
                    newest, newest_known = self.newest_run(), True
                target = newest
            if target is None or target == run_id:
                subscriber.put(text)

    def subscribe(self, *, run_id: int | None) -> Subscriber:
        """A new client queue (call on the event loop); ``run_id`` None follows the newest running run."""
        subscriber = Subscriber(run_id=run_id, maxsize=self.queue_size)
        self._subscribers.add(subscriber)
        return subscriber

    def unsubscribe(self, subscriber: Subscriber) -> None:
        self._subscribers.discard(subscriber)
        if subscriber.dropped:
            log.info("live client dropped %d messages (too slow)", subscriber.dropped)

    def clients(self, run_id: int | None = None) -> int:
        """How many clients follow ``run_id`` (all clients when None)."""
        if run_id is None:
            return len(self._subscribers)
        return sum(1 for s in self._subscribers if s.run_id == run_id)


class Broadcaster:
    """The one way out for live messages: the WebSocket hub, then every listener.

    Listeners are called in the publishing (worker) thread with the message object; keep them
    quick (hand the message to your own queue).  A listener that raises is logged and removed.
    Thread-safe: listeners may come and go while runs publish.
    """

    def __init__(self, hub: LiveHub) -> None:
        self.hub = hub
        self._lock = threading.Lock()
        self._listeners: tuple[
            Listener, ...
        ] = ()  # replaced, never mutated: publish reads it unlocked

    def add_listener(self, listener: Listener) -> Callable[[], None]:
        """Call ``listener(message)`` for every message from now on; returns the remover."""
        with self._lock:
            self._listeners = (*self._listeners, listener)
        return lambda: self._remove(listener)

    def _remove(self, listener: Listener) -> None:
        with self._lock:
            self._listeners = tuple(x for x in self._listeners if x is not listener)

    def publish(self, message: LiveMessage) -> None:
        self.hub.publish(message)
        for listener in self._listeners:
            try:
                listener(message)
            except Exception:
                log.exception("run %d: a live listener failed; removing it", message.run_id)
                self._remove(listener)
