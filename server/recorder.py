"""The recorder: batched database writes for all active runs, from one thread.

Worker threads hand over poses, kept-frame records, events, re-anchoring and
run-row updates; the recorder writes them in order, in one transaction per
flush, every ``flush_interval_s`` (and on ``flush()``, e.g. when a run stops).
A clean shutdown loses nothing; a crash loses at most the last interval.
One writer thread also means SQLite never sees competing writers from runs.
"""

from __future__ import annotations

import logging
import threading
from dataclasses import dataclass
from typing import Any

from sqlalchemy import Engine
from sqlmodel import Session

from groundgazer.floor import FloorMap
from groundgazer.geometry import SE2
from groundgazer.poses import Pose
from server import crud
from server.models import FrameRecord, Run

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class _Revision:
    run_id: int
    T_world_start: SE2
    before_frame: int
    floor: FloorMap
    from_frame: int | None = None


class Recorder:
    """Queue of pending writes plus the thread that flushes them."""

    def __init__(self, engine: Engine, *, flush_interval_s: float = 0.5):
        self.engine = engine
        self.flush_interval_s = flush_interval_s
        self._lock = threading.Lock()  # guards the pending lists
        self._flush_lock = threading.Lock()  # one flush at a time keeps writes in order
        self._ops: list[tuple[str, Any]] = []
        self._run_updates: dict[int, dict[str, Any]] = {}
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.rows_written = 0
        self.failed_flushes = 0

    # --- producer side (any thread) -------------------------------------------------------------

    def add_pose(self, run_id: int, pose: Pose) -> None:
        with self._lock:
            if self._ops and self._ops[-1][0] == "poses" and self._ops[-1][1][0] == run_id:
                self._ops[-1][1][1].append(pose)
            else:
                self._ops.append(("poses", (run_id, [pose])))

    def revise(
        self,
        run_id: int,
        T_world_start: SE2,
        *,
        before_frame: int,
        floor: FloorMap,
        from_frame: int | None = None,
    ) -> None:
        """Apply the anchor correction ``T_world_start`` (``Pose.anchored_by``) to the run's
        unanchored poses of frames ``from_frame`` (None: the first) up to ``before_frame``
        (in order): the poses of the relative segment the frame anchored."""
        with self._lock:
            self._ops.append(
                ("revise", _Revision(run_id, T_world_start, before_frame, floor, from_frame))
            )

    def add_frame_record(self, record: FrameRecord) -> None:
        with self._lock:
            self._ops.append(("frame", record))

    def add_event(
        self, run_id: int, kind: str, message: str = "", *, frame: int | None = None
    ) -> None:
        with self._lock:
            self._ops.append(
                ("event", dict(run_id=run_id, kind=kind, message=message, frame=frame))
            )

    def update_run(self, run_id: int, **fields: Any) -> None:
        """Set run columns (counts, status...) at the next flush; later values win."""
        for key in fields:
            if key not in Run.model_fields:
                raise ValueError(f"run has no field {key!r}")
        with self._lock:
            self._run_updates.setdefault(run_id, {}).update(fields)

    # --- writer side ----------------------------------------------------------------------------

    def flush(self) -> int:
        """Write everything pending now (blocks until written); returns the number of ops written."""
        with self._flush_lock:
            with self._lock:
                ops, self._ops = self._ops, []
                run_updates, self._run_updates = self._run_updates, {}
            if not ops and not run_updates:
                return 0
            try:
                self._write(ops, run_updates)
            except Exception:
                self.failed_flushes += 1
                log.exception("recorder: writing %d operations failed; they are lost", len(ops))
                return 0
            return len(ops)

    def _write(self, ops: list[tuple[str, Any]], run_updates: dict[int, dict[str, Any]]) -> None:
        with Session(self.engine) as session:
            for kind, payload in ops:
                if kind == "poses":
                    run_id, poses = payload
                    self.rows_written += crud.insert_poses(
                        session, run_id=run_id, poses=poses, commit=False
                    )
                elif kind == "revise":
                    crud.revise_unanchored_poses(
                        session,
                        run_id=payload.run_id,
                        T_world_start=payload.T_world_start,
                        before_frame=payload.before_frame,
                        from_frame=payload.from_frame,
                        floor=payload.floor,
                        commit=False,
                    )
                elif kind == "frame":
                    session.merge(payload)
                elif kind == "event":
                    crud.add_event(session, commit=False, **payload)
            session.flush()
            for run_id, fields in run_updates.items():
                run = session.get(Run, run_id)
                if run is None:  # deleted meanwhile
                    continue
                for key, value in fields.items():
                    setattr(run, key, value)
                session.add(run)
            session.commit()

    def discard_run(self, run_id: int) -> None:
        """Forget pending writes of a run that is being deleted."""
        with self._lock:
            self._ops = [op for op in self._ops if _op_run_id(op) != run_id]
            self._run_updates.pop(run_id, None)

    # --- thread ---------------------------------------------------------------------------------

    def start(self) -> None:
        if self._thread is not None:
            return
        self._stop.clear()
        self._thread = threading.Thread(target=self._loop, name="gg-recorder", daemon=True)
        self._thread.start()

    def _loop(self) -> None:
        while not self._stop.wait(self.flush_interval_s):
            self.flush()

    def stop(self) -> None:
        """Stop the thread and write what is pending."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=10)
            self._thread = None
        self.flush()


def _op_run_id(op: tuple[str, Any]) -> int | None:
    kind, payload = op
    if kind == "poses":
        return payload[0]
    if kind == "revise":
        return payload.run_id
    if kind == "frame":
        return payload.run_id
    if kind == "event":
        return payload["run_id"]
    return None
