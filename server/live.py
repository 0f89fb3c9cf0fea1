"""The live stream hub: fan-out of JSON messages from worker threads to WebSocket clients.

Worker threads call ``LiveHub.publish(message)`` (thread-safe, never blocks: the
message is JSON-encoded once in the caller's thread and handed to the event
loop with ``loop.call_soon_threadsafe``).  On the loop, every subscriber whose
filter accepts the message gets it in its own bounded queue; a full queue drops
its OLDEST message and counts it, so a slow client never slows the localizer
or the other clients.  Each WebSocket's sender coroutine drains its queue.

Message types (all carry ``type`` and ``run_id``):

- ``pose``      the CSV fields ``frame,t,x_m,y_m,theta_deg,status,anchored,square_i,square_j``.
- ``run``       a run's status changed (``status``, counts, ``error``).
- ``reanchor``  the run was anchored at ``frame``: the stored earlier unanchored poses were
                revised by ``translation_m`` / ``angle_deg`` (T_world_start; apply
                ``p_W = R(angle) p + translation`` and ``theta += angle`` to poses you kept).
- ``event``     something happened (``kind``, ``message``), e.g. a camera disconnect.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
from collections import deque
from collections.abc import Callable

log = logging.getLogger(__name__)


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

    def publish(self, message: dict) -> None:
        """Send ``message`` (a dict with ``type`` and ``run_id``) to every interested client; any thread."""
        loop = self._loop
        if loop is None or loop.is_closed():
            return
        text = json.dumps(message, separators=(",", ":"))
        # RuntimeError: the loop closed between the check and the call (shutdown).
        with contextlib.suppress(RuntimeError):
            loop.call_soon_threadsafe(self._fan_out, message.get("run_id"), text)

    def _fan_out(self, run_id: int | None, text: str) -> None:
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
