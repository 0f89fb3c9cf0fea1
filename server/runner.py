"""The run manager: starts, tracks, stops and deletes runs; owns the recorder.

``RunManager`` is the one object routes (``ManagerDep``), the CLI and the viser
scene talk to:

- ``start_run(RunCreate(...)) -> Run``: checks the source / rig / floor (raises
  ``InputError`` or another ``GroundGazerError`` with the reason, storing nothing),
  copies rig and floor into ``runs/<id>/``, starts the run's threads.
- ``stop_run(id)``, ``delete_run(id)``, ``wait_run(id, timeout)``.
- live state: ``active_ids()``, ``newest_running_id()``, ``stats(id)``,
  ``live_jpeg(id)``, ``push_frame(id, data)``.
- ``add_listener(fn) -> remove``: ``fn(message)`` is called from the run's worker
  thread with every live message (``server.messages``: ``PoseMessage``,
  ``RunMessage``, ``ReanchorMessage``, ``EventMessage``, each with ``run_id``).  Keep it
  quick (hand the message to your own queue); an exception removes the listener.
- ``rig_and_floor(id)``: the run's rig and floor (from its folder, cached).

Everything runs off the event loop; methods may be called from any thread.
"""

from __future__ import annotations

import contextlib
import logging
import re
import shutil
import threading
from collections.abc import Callable, Iterator
from pathlib import Path

import cv2
import numpy as np
from sqlalchemy import Engine
from sqlmodel import Session

from groundgazer.errors import GroundGazerError, SourceError
from groundgazer.floor import FloorMap, load_floor, save_floor
from groundgazer.localize import Localizer
from groundgazer.localize.overlay import draw_overlay
from groundgazer.poses import write_poses_csv
from groundgazer.rig import Rig, load_rig, save_rig
from groundgazer.sources import FrameSource, PushSource, SourceFrame, open_source
from server import crud
from server.active_run import ActiveRun, finish_fields
from server.keeper import FrameKeeper
from server.live import Broadcaster, Listener, LiveHub
from server.localizer_process import (
    FrameLocalizer,
    LocalizerLike,
    LocalizerProcess,
    frame_localizer,
    warm_up,
)
from server.messages import RunMessage
from server.models import RUN_NAME_MAX, LiveStats, Run, RunCreate, RunStatus
from server.recorder import Recorder
from server.security import InputError, checked_path
from server.settings import Settings

log = logging.getLogger(__name__)

# (rig, floor) -> the run's localizer: a LocalizerProcess (the default), or any LocalizerLike,
# which then runs in the run's worker thread (the tests' fakes)
LocalizerFactory = Callable[[Rig, FloorMap], LocalizerLike | FrameLocalizer]
SourceFactory = Callable[..., FrameSource]

SPECIAL_SOURCES = ("sim", "camera:", "push")
# "sim", "push", "camera:0", "sim:hard", ...: not a path (other schemes are left to the source factory)
_SCHEME = re.compile(r"^(sim|push|[a-z][a-z0-9_]*:.*)$")


def is_path_spec(spec: str) -> bool:
    """True if a source spec names a file or folder (anything but sim, push, scheme:...)."""
    return _SCHEME.match(spec) is None


def process_localizer_factory(
    make: Callable[[Rig, FloorMap], LocalizerLike] = Localizer,
) -> LocalizerFactory:
    """A factory whose runs each get ``make(rig, floor)`` in a localizer process of their own
    (what ``make`` builds must pickle)."""

    def factory(rig: Rig, floor: FloorMap) -> FrameLocalizer:
        return LocalizerProcess(make(rig, floor), rig)

    return factory


def default_localizer_factory(rig: Rig, floor: FloorMap) -> FrameLocalizer:
    """The real localizer in the run's own process.  It is built here, so a rig without a
    top-down calibration is refused (RigError, the request's 400) before a process starts."""
    return LocalizerProcess(Localizer(rig, floor), rig)


FRAME_PIXELS_OVER_CAMERA = 4  # a frame may have at most this many times the camera's pixels


def frame_pixel_limit(rig: Rig, settings: Settings) -> int:
    """The most pixels a frame of a run with ``rig`` may declare before it is decoded: a few
    times the camera's (the localizer takes the camera's size only) and never over the hard cap
    ``GG_MAX_FRAME_PIXELS``."""
    camera = rig.camera.width * rig.camera.height
    return min(settings.max_frame_pixels, FRAME_PIXELS_OVER_CAMERA * camera)


class RunLimitReached(Exception):
    """``Settings.max_active_runs`` runs are active: a new one must wait (HTTP 429)."""


class RunManager:
    """All runs of one server; see the module docstring."""

    def __init__(
        self,
        settings: Settings,
        engine: Engine,
        hub: LiveHub,
        *,
        localizer_factory: LocalizerFactory | None = None,
        source_factory: SourceFactory | None = None,
    ):
        self.settings = settings
        self.engine = engine
        self.hub = hub
        self.localizer_factory = localizer_factory or default_localizer_factory
        self.source_factory = source_factory or open_source
        self.recorder = Recorder(engine, flush_interval_s=settings.pose_flush_interval_s)
        self._lock = threading.RLock()
        self._active: dict[int, ActiveRun] = {}
        self._starting = 0  # runs being started (they count against max_active_runs)
        self.broadcaster = Broadcaster(hub)
        hub.newest_run = self.newest_running_id
        self._rig_floor_cache: dict[int, tuple[Rig, FloorMap]] = {}

    # --- lifecycle ------------------------------------------------------------------------------

    def start(self) -> None:
        self.recorder.start()
        if self.localizer_factory is default_localizer_factory:
            warm_up()  # the fork server imports the localizer while nothing waits for it

    def shutdown(self, *, timeout_s: float = 10.0) -> None:
        """Stop every active run (status 'stopped'), write everything, stop the recorder."""
        with self._lock:
            runs = list(self._active.values())
        for run in runs:
            run.request_stop()
        for run in runs:
            if not run.join(timeout_s):
                log.warning("run %d did not stop within %.0f s", run.run_id, timeout_s)
            run.close_localizer()  # (a worker that did not stop leaves no process behind)
        self.recorder.stop()

    # --- listeners ------------------------------------------------------------------------------

    def add_listener(self, listener: Listener) -> Callable[[], None]:
        """Call ``listener(message)`` for every live message of every run; returns the remover."""
        return self.broadcaster.add_listener(listener)

    # --- starting -------------------------------------------------------------------------------

    def start_run(self, request: RunCreate) -> Run:
        """Check the inputs, open the source, store the run and start its threads.

        Raises InputError / SourceError / RigError / FloorMapError (GroundGazerError) with the
        reason when something is wrong, RunLimitReached when ``Settings.max_active_runs`` runs
        are active; nothing is stored then.
        """
        with self._run_slot():
            return self._start_run(request)

    @contextlib.contextmanager
    def _run_slot(self) -> Iterator[None]:
        """Hold one of ``max_active_runs`` places while a run starts (RunLimitReached if none)."""
        limit = self.settings.max_active_runs
        with self._lock:
            if len(self._active) + self._starting >= limit:
                raise RunLimitReached(
                    f"{len(self._active)} runs are active and the limit is {limit} "
                    "(GG_MAX_ACTIVE_RUNS): stop one first"
                )
            self._starting += 1
        try:
            yield
        finally:
            with self._lock:
                self._starting -= 1

    def _start_run(self, request: RunCreate) -> Run:
        spec = request.source.strip()
        source = self._open_source(spec)
        try:
            rig, floor, rig_file, floor_file = self._resolve_rig_and_floor(request, source)
            localizer = self._make_localizer(rig, floor)
        except BaseException:
            source.close()
            raise
        source.max_pixels = frame_pixel_limit(rig, self.settings)
        name = (request.name or "").strip() or self._default_name(spec)
        try:
            with Session(self.engine) as session:
                run = crud.create_run(
                    session,
                    source=spec,
                    name=name,
                    description=source.description,
                    source_fps=source.fps,
                )
                assert run.id is not None
                run_id = run.id
                rig_path, floor_path = self._save_run_inputs(
                    run_id, rig, floor, rig_file, floor_file, source
                )
                crud.add_event(
                    session, run_id=run_id, kind="started", message=source.description or spec
                )
                updated = crud.update_run(
                    session, run_id=run_id, rig_path=rig_path, floor_path=floor_path
                )
                assert updated is not None
                run = updated
        except BaseException:
            source.close()
            localizer.close()
            raise
        keeper = FrameKeeper(
            run_id=run_id,
            data_dir=self.settings.data_dir,
            every_n=self.settings.keep_every_n_frames,
            jpeg_quality=self.settings.kept_jpeg_quality,
        )
        active = ActiveRun(
            run_id=run_id,
            source=source,
            localizer=localizer,
            rig=rig,
            floor=floor,
            recorder=self.recorder,
            broadcaster=self.broadcaster,
            keeper=keeper,
            on_end=self._on_run_end,
            backlog_s=self.settings.live_backlog_s,
        )
        source.on_event = active.source_event  # (sources without events never call it)
        with self._lock:
            self._active[run_id] = active
        # Announce the run BEFORE its threads start: once they run, the worker's first pose can
        # be published before a message sent after start() (a loaded machine schedules it first),
        # and a client following "the next run" must get the run message first.
        self.broadcaster.publish(RunMessage.of_run(run))
        active.start()
        log.info("run %d started: %s", run_id, source.description or spec)
        return run

    def _make_localizer(self, rig: Rig, floor: FloorMap) -> FrameLocalizer:
        """The factory's localizer as a FrameLocalizer (started now: a process gets ready while
        the run is stored and its source starts)."""
        return frame_localizer(
            self.localizer_factory(rig, floor), lambda: self.localizer_factory(rig, floor)
        )

    def _open_source(self, spec: str) -> FrameSource:
        settings = self.settings
        if not spec:
            raise InputError(
                "source: empty; give sim, camera:N, push, a video file or an image folder"
            )
        if is_path_spec(spec):
            path = checked_path(spec, kind="any", what="source", settings=settings)
            spec = str(path)
        try:
            return self.source_factory(spec, **settings.sim_source_options())
        except GroundGazerError:
            raise
        except (ValueError, OSError, OverflowError, cv2.error) as exc:
            # whatever the spec was, opening it failed: the user's input, a 400 with the reason
            log.warning("source %r: cannot open: %s", spec[:200], exc)
            raise SourceError(f"{spec[:200]}: cannot open: {exc}") from exc

    def _resolve_rig_and_floor(
        self, request: RunCreate, source: FrameSource
    ) -> tuple[Rig, FloorMap, Path | None, Path | None]:
        settings = self.settings
        rig_text = request.rig or (str(settings.default_rig) if settings.default_rig else None)
        floor_text = request.floor or (
            str(settings.default_floor) if settings.default_floor else None
        )
        rig_file = (
            checked_path(rig_text, kind="file", what="rig", settings=settings) if rig_text else None
        )
        floor_file = (
            checked_path(floor_text, kind="file", what="floor", settings=settings)
            if floor_text
            else None
        )
        # Files given win; a source that knows its rig and floor (the simulator) needs none.
        if rig_file is None and source.rig is None:
            raise InputError(
                f"rig: needed for source {request.source!r} (the rig.yaml of the camera)"
            )
        if floor_file is None and source.floor is None:
            raise InputError(
                f"floor: needed for source {request.source!r} (the floor.yaml of the floor)"
            )
        rig = load_rig(rig_file) if rig_file is not None else source.rig
        floor = load_floor(floor_file) if floor_file is not None else source.floor
        assert rig is not None and floor is not None  # (checked above)
        return rig, floor, rig_file, floor_file

    def _save_run_inputs(
        self,
        run_id: int,
        rig: Rig,
        floor: FloorMap,
        rig_file: Path | None,
        floor_file: Path | None,
        source: FrameSource,
    ) -> tuple[str, str]:
        """Copy rig and floor into the run's folder (byte copies of given files); relative paths."""
        run_dir = self.settings.run_dir(run_id)
        run_dir.mkdir(parents=True, exist_ok=True)
        (run_dir / "frames").mkdir(exist_ok=True)
        if rig_file is not None:
            shutil.copyfile(rig_file, run_dir / "rig.yaml")
        else:
            save_rig(rig, run_dir / "rig.yaml")
        if floor_file is not None:
            shutil.copyfile(floor_file, run_dir / "floor.yaml")
        else:
            save_floor(floor, run_dir / "floor.yaml")
        simulator = source.simulator
        if simulator is not None:  # the drive's truth, for scoring the run
            try:
                write_poses_csv(
                    run_dir / "ground_truth.csv",
                    [simulator.truth(k) for k in range(len(simulator))],
                )
            except Exception:
                log.exception("run %d: cannot write the simulator's ground truth", run_id)
        relative = run_dir.relative_to(self.settings.data_dir)
        return (relative / "rig.yaml").as_posix(), (relative / "floor.yaml").as_posix()

    @staticmethod
    def _default_name(spec: str) -> str:
        name = spec if spec.startswith(SPECIAL_SOURCES) else Path(spec).name or spec
        return name[:RUN_NAME_MAX]

    # --- ending ---------------------------------------------------------------------------------

    def _on_run_end(self, active: ActiveRun, status: RunStatus, error: str | None) -> None:
        """Called by the run's worker thread as its last act."""
        run_id = active.run_id
        fields = finish_fields(status, error)
        self.recorder.update_run(run_id, **fields)
        self.recorder.add_event(run_id, str(status), error or "")
        self.recorder.flush()
        with self._lock:
            self._active.pop(run_id, None)
        self.broadcaster.publish(RunMessage(run_id, str(status), error, **active.counts()))
        log.info("run %d %s%s", run_id, status, f": {error}" if error else "")

    def stop_run(self, run_id: int, *, timeout_s: float = 15.0) -> Run | None:
        """Stop a run and wait for its last poses to be written; returns the stored run
        (None if there is no such run).  Stopping a run that is not active changes nothing."""
        with self._lock:
            active = self._active.get(run_id)
        if active is not None:
            active.request_stop()
            if not active.join(timeout_s):
                log.warning("run %d: worker still busy after %.0f s", run_id, timeout_s)
                active.close_localizer()
        self.recorder.flush()
        with Session(self.engine) as session:
            return crud.get_run(session, run_id=run_id)

    def wait_run(self, run_id: int, timeout_s: float | None = None) -> bool:
        """Wait until a run is no longer active (e.g. a recorded source finished); True if it ended."""
        with self._lock:
            active = self._active.get(run_id)
        if active is None:
            return True
        return active.join(timeout_s)

    def delete_run(self, run_id: int) -> bool:
        """Stop the run if needed, then delete its rows (poses, frames, events, labels) and files."""
        self.stop_run(run_id)
        self.recorder.discard_run(run_id)
        with Session(self.engine) as session:
            existed = crud.delete_run_rows(session, run_id=run_id)
        shutil.rmtree(self.settings.run_dir(run_id), ignore_errors=True)
        with self._lock:
            self._rig_floor_cache.pop(run_id, None)
        return existed

    # --- live state -----------------------------------------------------------------------------

    def active(self, run_id: int) -> ActiveRun | None:
        with self._lock:
            return self._active.get(run_id)

    def active_ids(self) -> list[int]:
        with self._lock:
            return sorted(self._active)

    def newest_running_id(self) -> int | None:
        with self._lock:
            return max(self._active) if self._active else None

    def stats(self, run_id: int) -> LiveStats | None:
        active = self.active(run_id)
        if active is None:
            return None
        return active.stats(ws_clients=self.hub.clients(run_id))

    def live_jpeg(self, run_id: int) -> bytes | None:
        """The newest frame of an active run with the overlay (rate-limited encoding), or None."""
        active = self.active(run_id)
        if active is None:
            return None
        return active.live_jpeg(
            max_hz=self.settings.live_jpeg_max_hz,
            width=self.settings.live_jpeg_width,
            draw=draw_overlay,
        )

    def push_source(self, run_id: int) -> PushSource:
        """The source of a running ``push`` run; InputError if the run takes no pushed frames."""
        active = self.active(run_id)
        if active is None:
            raise InputError(f"run {run_id} is not running")
        if not isinstance(active.source, PushSource):
            raise InputError(
                f"run {run_id} does not take pushed frames (its source is {active.source.description})"
            )
        return active.source

    def push_frame(
        self,
        run_id: int,
        data: bytes,
        *,
        t: float | None = None,
        image: np.ndarray | None = None,
        arrived: float | None = None,
    ) -> SourceFrame:
        """Hand an encoded frame to a running ``push`` run; raises InputError if the run takes none.
        ``arrived``: ``time.monotonic()`` when its request came in (the live latency's start).
        Without ``image`` the frame stays encoded (its header read, nothing decoded): the
        run's localizer process decodes it, so the server's process never does."""
        active = self.active(run_id)
        self.push_source(run_id)
        assert active is not None and isinstance(active.source, PushSource)
        try:
            return active.source.push(data, t=t, image=image, arrived=arrived, decode=False)
        except SourceError as exc:
            raise InputError(f"run {run_id}: {exc}") from exc

    def rig_and_floor(self, run_id: int) -> tuple[Rig, FloorMap] | None:
        """The rig and floor a run used (its folder's copies, loaded once), or None if it has none."""
        with self._lock:
            cached = self._rig_floor_cache.get(run_id)
        if cached is not None:
            return cached
        loaded = self._load_rig_and_floor(run_id)
        if loaded is not None:
            with self._lock:
                self._rig_floor_cache[run_id] = loaded
                while len(self._rig_floor_cache) > 32:
                    self._rig_floor_cache.pop(next(iter(self._rig_floor_cache)))
        return loaded

    def _load_rig_and_floor(self, run_id: int) -> tuple[Rig, FloorMap] | None:
        run_dir = self.settings.run_dir(run_id)
        rig_path, floor_path = run_dir / "rig.yaml", run_dir / "floor.yaml"
        if not rig_path.is_file() or not floor_path.is_file():
            return None
        return load_rig(rig_path), load_floor(floor_path)
