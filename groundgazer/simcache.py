"""``SimFrameCache``: a simulated drive's frames rendered once, by another process, into JPEG files.

A full 1920x1200 ``paper`` frame costs ~0.4 s of CPU; a live demo wants a frame every 0.12 s.
The frames are rendered by a worker process (so the rendering runs on another core than the
localizer and holds no lock of the server's interpreter) into ``folder/000123.jpg``, written
atomically, so several processes may share a folder.  With ``drafts`` the worker first renders
every missing frame as a draft (``groundgazer.sim.draft``: half the resolution, ~4x cheaper)
into ``folder/draft/000123.jpg``, then the full frames, at a lower CPU priority; ``get(k)``
gives the full frame when there is one, else the draft, and waits while there is neither.  A
later run on the same folder finds the full frames and never sees a draft.
"""

from __future__ import annotations

import concurrent.futures
import logging
import multiprocessing
import os
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import cv2

from groundgazer.errors import SourceError
from groundgazer.tuning import tune_process

if TYPE_CHECKING:
    from groundgazer.sim import SimConfig, Simulator

log = logging.getLogger(__name__)

# Full frames are rendered after the drafts, while the drafts play: below the server's
# priority, so the localizer of the live run keeps its core.
FULL_RENDER_NICENESS = 5


@dataclass(frozen=True)
class CachedFrame:
    """One cached frame: JPEG ``data``; ``draft``: a half-size draft (``sim.draft.enlarged`` it)."""

    data: bytes = field(repr=False)
    draft: bool


class SimFrameCache:
    """A drive's frames, rendered once in the background into ``folder`` (see the module docstring).

    The renderer works while at least one source uses the cache (``acquire``/``release``) and
    resumes where it stopped.  A cached full frame has one more JPEG round trip (quality
    ``quality``) than ``Simulator.render(k)``.
    """

    _registry: dict[Path, SimFrameCache] = {}
    _registry_lock = threading.Lock()

    def __init__(
        self, simulator: Simulator, folder: Path, *, quality: int = 95, drafts: bool = False
    ):
        self.simulator = simulator
        self.folder = Path(folder)
        self.quality = quality
        self.drafts = drafts
        self.folder.mkdir(parents=True, exist_ok=True)
        if drafts:
            self._draft_folder.mkdir(exist_ok=True)
        self.count = len(simulator)
        self._have = {k for k in range(self.count) if self._path(k).is_file()}
        self._drafted = (
            {k for k in range(self.count) if self._draft_path(k).is_file()} if drafts else set()
        )
        self._cond = threading.Condition()
        self._users = 0
        self._thread: threading.Thread | None = None
        self.error: str | None = None
        # per rendered frame, for the demo's numbers: wall seconds, and the worker's CPU seconds
        self.render_s: list[float] = []
        self.cpu_s: list[float] = []
        self.draft_cpu_s: list[float] = []

    @classmethod
    def shared(
        cls, simulator: Simulator, folder: Path, *, quality: int = 95, drafts: bool = False
    ) -> SimFrameCache:
        """The one cache object of ``folder`` in this process, acquired for the caller."""
        folder = Path(folder).resolve()
        with cls._registry_lock:
            cache = cls._registry.get(folder)
            if cache is None:
                cache = cls._registry[folder] = cls(
                    simulator, folder, quality=quality, drafts=drafts
                )
        cache.acquire()
        return cache

    @property
    def _draft_folder(self) -> Path:
        return self.folder / "draft"

    def _path(self, k: int) -> Path:
        return self.folder / f"{k:06d}.jpg"

    def _draft_path(self, k: int) -> Path:
        return self._draft_folder / f"{k:06d}.jpg"

    @property
    def complete(self) -> bool:
        """Every full frame is rendered."""
        with self._cond:
            return len(self._have) == self.count

    @property
    def rendered(self) -> int:
        """Full frames rendered."""
        with self._cond:
            return len(self._have)

    def acquire(self) -> None:
        with self._cond:
            self._users += 1
            if len(self._have) < self.count and (
                self._thread is None or not self._thread.is_alive()
            ):
                self._thread = threading.Thread(
                    target=self._render_missing, name="gg-sim-cache", daemon=True
                )
                self._thread.start()

    def release(self) -> None:
        with self._cond:
            self._users = max(0, self._users - 1)
            self._cond.notify_all()

    def _render_missing(self) -> None:
        """Drafts of the frames without a full one (with ``drafts``), then the full frames."""
        if self.drafts:
            missing = [k for k in range(self.count) if k not in self._have | self._drafted]
            if missing and not self._render_pass(missing, draft=True):
                return
        self._render_pass(list(range(self.count)), draft=False)

    def _render_pass(self, frames: list[int], *, draft: bool) -> bool:
        """Render ``frames`` in one worker process; False when stopped (no user) or failed."""
        sim = self.simulator
        context = multiprocessing.get_context("spawn")  # no fork of a threaded server
        niceness = 0 if draft or not self.drafts else FULL_RENDER_NICENESS
        with concurrent.futures.ProcessPoolExecutor(
            max_workers=1,
            mp_context=context,
            initializer=_start_worker,
            initargs=(sim.cfg, sim.seed, len(sim), draft, niceness),
        ) as pool:
            for k in frames:
                with self._cond:
                    if self._users == 0:
                        return False
                    if k in self._have:
                        continue
                path = self._draft_path(k) if draft else self._path(k)
                try:
                    started = time.perf_counter()
                    cpu_s = pool.submit(_render_into, k, str(path), self.quality).result()
                    self.render_s.append(time.perf_counter() - started)
                    (self.draft_cpu_s if draft else self.cpu_s).append(cpu_s)
                except Exception as exc:  # the simulator failed: tell the waiting readers
                    log.error("simulator frame %d failed: %s", k, exc)
                    with self._cond:
                        self.error = f"simulator failed on frame {k}: {exc}"
                        self._cond.notify_all()
                    return False
                with self._cond:
                    (self._drafted if draft else self._have).add(k)
                    self._cond.notify_all()
        return True

    def get(self, k: int, *, stop: threading.Event | None = None) -> CachedFrame | None:
        """Frame ``k`` (the full one if rendered, else its draft), waiting for the renderer;
        None if ``stop`` was set meanwhile."""
        with self._cond:
            while k not in self._have and k not in self._drafted:
                if self.error:
                    raise SourceError(self.error)
                if stop is not None and stop.is_set():
                    return None
                self._cond.wait(0.2)
            full = k in self._have
        if full:
            return CachedFrame(self._path(k).read_bytes(), draft=False)
        return CachedFrame(self._draft_path(k).read_bytes(), draft=True)


# ------------------------------------------------------------------ the worker process
_worker_simulator: Simulator | None = None


def _start_worker(cfg: SimConfig, seed: int, frames: int, draft: bool, niceness: int) -> None:
    """Build the worker's simulator (its draft with ``draft``) once per process."""
    global _worker_simulator
    from groundgazer.sim import Simulator
    from groundgazer.sim.draft import draft_config

    threading.Thread(
        target=_exit_with_parent, args=(os.getppid(),), name="gg-parent-watch", daemon=True
    ).start()
    if niceness:
        os.nice(niceness)
    cv2.setNumThreads(1)  # one core: the other is the localizer's
    tune_process()
    _worker_simulator = Simulator(draft_config(cfg) if draft else cfg, seed=seed, frames=frames)


def _exit_with_parent(parent_pid: int) -> None:
    """End the worker once its parent is gone (killed, or exited while a frame was rendering):
    a spawned worker would otherwise render on, an orphan holding the parent's stdout open."""
    while os.getppid() == parent_pid:
        time.sleep(0.5)
    os._exit(0)


def _render_into(k: int, path: str, quality: int) -> float:
    """Render frame ``k`` as JPEG into ``path`` (atomically); returns the CPU seconds it took."""
    if _worker_simulator is None:  # pragma: no cover - the initializer always runs first
        raise SourceError("the simulator worker was not started")
    started = time.process_time()
    image = _worker_simulator.render(k)
    ok, buffer = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, quality])
    if not ok:
        raise SourceError("cannot encode a simulated frame as JPEG")
    target = Path(path)
    tmp = target.with_name(f".{target.stem}.{os.getpid()}.tmp")
    tmp.write_bytes(buffer.tobytes())
    tmp.replace(target)
    return time.process_time() - started
