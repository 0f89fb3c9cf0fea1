"""Where the viser view's runs come from: ``RunData`` and its database/live implementation.

``RunSummary`` and ``LabelMark`` are what the follower and the scene need to
know about a run and its labels; ``DatabaseRunData`` reads the server's SQLite
database, bridged by ``LiveBuffer`` (the run manager's live pose messages).
"""

from __future__ import annotations

import logging
import threading
from collections import deque
from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol

from sqlmodel import Session, col, select

from groundgazer.errors import GroundGazerError
from groundgazer.floor import FloorMap, load_floor
from groundgazer.poses import Pose
from groundgazer.rig import Rig, load_rig
from labeler import consensus_poses
from server import crud
from server.db import create_db_engine
from server.label_models import label_records
from server.messages import LiveMessage, PoseMessage, ReanchorMessage
from server.models import PoseRow

if TYPE_CHECKING:
    from server.runner import RunManager
    from server.settings import Settings

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class LabelMark:
    """A person's label of one frame: the labelled position in W (m) and, if known, the estimate's error (mm)."""

    frame: int
    x_m: float
    y_m: float
    theta_deg: float | None = None
    error_mm: float | None = None


# --------------------------------------------------------------------------- where runs come from
@dataclass(frozen=True)
class RunSummary:
    """What the follower needs to know about a run."""

    id: int
    name: str
    status: str
    source: str = ""
    anchored_at_frame: int | None = None

    @property
    def running(self) -> bool:
        return self.status == "running"

    @property
    def title(self) -> str:
        return f"#{self.id} {self.name or self.source}".strip()


class RunData(Protocol):
    """The follower's view of the server's runs (``DatabaseRunData`` reads the SQLite database)."""

    def list_runs(self) -> list[RunSummary]:
        """Runs, newest first."""
        ...

    def poses(self, run_id: int, *, after_frame: int, limit: int) -> list[Pose]:
        """Up to ``limit`` pose rows with ``frame > after_frame``, in frame order."""
        ...

    def floor(self, run_id: int) -> FloorMap | None: ...

    def rig(self, run_id: int) -> Rig | None: ...

    def labels(self, run_id: int) -> list[LabelMark]:
        """The run's active labels (empty when there are none or the labeler is not installed)."""
        ...

    def revision(self, run_id: int) -> int:
        """Bumps whenever the run's stored history was revised (re-anchoring)."""
        ...


# --------------------------------------------------------------------------- the server's database
class LiveBuffer:
    """The newest poses of each run, fed by the run manager's listener (``manager.add_listener``).

    The recorder writes poses to the database every ``pose_flush_interval_s``;
    this buffer bridges that lag so the 3D view moves with the live stream.
    ``revision(run_id)`` counts re-anchorings (the stored history changed).
    """

    def __init__(self, *, per_run: int = 4000) -> None:
        self._lock = threading.Lock()
        self._poses: dict[int, deque[Pose]] = {}
        self._revisions: dict[int, int] = {}
        self.per_run = per_run

    def __call__(self, message: LiveMessage) -> None:
        """The listener: called from a run's worker thread; quick."""
        run_id = message.run_id
        if isinstance(message, PoseMessage):
            with self._lock:
                self._poses.setdefault(run_id, deque(maxlen=self.per_run)).append(message.pose)
        elif isinstance(message, ReanchorMessage):
            with self._lock:
                kept = [
                    p for p in self._poses.get(run_id, ()) if p.frame >= message.frame
                ]  # earlier ones were revised
                self._poses[run_id] = deque(kept, maxlen=self.per_run)
                self._revisions[run_id] = self._revisions.get(run_id, 0) + 1

    def since(self, run_id: int, after_frame: int) -> tuple[list[Pose], bool]:
        """Buffered poses with ``frame > after_frame``, and whether the buffer reaches back that far."""
        with self._lock:
            poses = list(self._poses.get(run_id, ()))
        if not poses:
            return [], False
        complete = poses[0].frame <= after_frame + 1
        return [p for p in poses if p.frame > after_frame], complete

    def revision(self, run_id: int) -> int:
        with self._lock:
            return self._revisions.get(run_id, 0)


class DatabaseRunData:
    """``RunData`` over the server's database plus the manager's live messages.

    Uses the manager's engine (or opens one on ``settings.db_url``), its
    ``add_listener`` for live poses (see ``LiveBuffer``) and ``rig_and_floor``;
    without a manager it reads the database only (a live run then shows up
    ``pose_flush_interval_s`` late).
    """

    def __init__(self, settings: Settings, manager: RunManager | None = None) -> None:
        self.settings = settings
        self.manager = manager
        self._own_engine = manager is None
        self.engine = create_db_engine(settings.db_url) if manager is None else manager.engine
        self.live = LiveBuffer()
        self._remove_listener = manager.add_listener(self.live) if manager is not None else None
        self._files: dict[int, tuple[Rig | None, FloorMap | None]] = {}

    def close(self) -> None:
        if self._remove_listener is not None:
            self._remove_listener()
        if self._own_engine:
            self.engine.dispose()

    def list_runs(self) -> list[RunSummary]:
        with Session(self.engine) as session:
            runs, _ = crud.list_runs(session, limit=200)
            return [
                RunSummary(int(r.id), r.name, str(r.status), r.source, r.anchored_at_frame)
                for r in runs
                if r.id is not None
            ]

    def poses(self, run_id: int, *, after_frame: int, limit: int) -> list[Pose]:
        buffered, complete = self.live.since(run_id, after_frame)
        if complete:
            return buffered[:limit]
        stored = self._stored_poses(run_id, after_frame=after_frame, limit=limit)
        last = stored[-1].frame if stored else after_frame
        if len(stored) < limit:
            stored += [p for p in buffered if p.frame > last][: limit - len(stored)]
        return stored

    def _stored_poses(self, run_id: int, *, after_frame: int, limit: int) -> list[Pose]:
        with Session(self.engine) as session:
            rows = session.exec(
                select(PoseRow)
                .where(PoseRow.run_id == run_id, col(PoseRow.frame) > after_frame)
                .order_by(col(PoseRow.frame))
                .limit(limit)
            ).all()
            return [crud.pose_from_row(row) for row in rows]

    def revision(self, run_id: int) -> int:
        return self.live.revision(run_id)

    def _rig_and_floor(self, run_id: int) -> tuple[Rig | None, FloorMap | None]:
        """The run's rig and floor from its folder (cached once found; a run just started may not have them yet)."""
        if run_id in self._files:
            return self._files[run_id]
        found: tuple[Rig | None, FloorMap | None] = (None, None)
        try:
            pair = self.manager.rig_and_floor(run_id) if self.manager is not None else None
            if pair is not None:
                found = pair
            else:
                run_dir = self.settings.run_dir(run_id)
                rig_path, floor_path = run_dir / "rig.yaml", run_dir / "floor.yaml"
                found = (
                    load_rig(rig_path) if rig_path.is_file() else None,
                    load_floor(floor_path) if floor_path.is_file() else None,
                )
        except (GroundGazerError, OSError) as exc:
            log.warning("viser: run %s: cannot load its rig/floor: %s", run_id, exc)
        if found[1] is not None:
            self._files[run_id] = found
        return found

    def floor(self, run_id: int) -> FloorMap | None:
        return self._rig_and_floor(run_id)[1]

    def rig(self, run_id: int) -> Rig | None:
        return self._rig_and_floor(run_id)[0]

    def labels(self, run_id: int) -> list[LabelMark]:
        """The consensus label of each labelled frame (the labeler's rule, as ``/score`` uses it)."""
        with Session(self.engine) as session:
            records = label_records(session, run_id=run_id)
        return [
            LabelMark(p.frame, p.x_m, p.y_m, p.theta_deg)
            for p in consensus_poses(records)
            if p.x_m is not None and p.y_m is not None
        ]
