"""The live latency of a run: per frame, from its arrival to the broadcast of its pose.

A frame *arrives* when its push request comes in (``POST /api/push/{id}/frames``, a binary
message on ``WS /ws/push/{id}``) or when a live source produced it (``SourceFrame.arrived``);
its pose is *broadcast* when the worker hands the pose message to the WebSocket hub and the
listeners.  The difference covers the request's decode, the wait in the source's queue, the
localizer and the storage hand-off: what a robot's frame waits before a browser can see its pose,
less the last network hop.  ``LatencyWindow`` keeps the newest few hundred and gives their
percentiles for ``LiveStats``.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np

WINDOW_FRAMES = 300  # 10 s at 30 frames/s: enough frames for a p99 that means something


@dataclass(frozen=True)
class LatencyPercentiles:
    """Milliseconds (numpy's linear interpolation between the nearest samples)."""

    p50_ms: float
    p95_ms: float
    p99_ms: float
    frames: int  # how many latencies they were taken over


class LatencyWindow:
    """The newest ``size`` latencies in milliseconds.

    One thread adds (the run's worker), others read: ``deque.append`` and ``list(deque)`` are
    atomic under the interpreter lock, so no lock is needed.
    """

    def __init__(self, size: int = WINDOW_FRAMES) -> None:
        if size < 1:
            raise ValueError(f"size: expected at least 1 latency, got {size}")
        self._ms: deque[float] = deque(maxlen=size)

    def add(self, latency_ms: float) -> None:
        self._ms.append(float(latency_ms))

    def __len__(self) -> int:
        return len(self._ms)

    def percentiles(self) -> LatencyPercentiles | None:
        """p50, p95 and p99 of the window; None while it is empty."""
        values = np.array(list(self._ms), dtype=np.float64)
        if values.size == 0:
            return None
        p50, p95, p99 = np.percentile(values, [50, 95, 99])
        return LatencyPercentiles(
            round(float(p50), 3), round(float(p95), 3), round(float(p99), 3), int(values.size)
        )
