"""The recorder: batched database writes for all active runs, from one thread.

Worker threads hand over poses, kept-frame records, events, re-anchoring and
run-row updates; the recorder writes them in order, in one transaction per
flush, every ``flush_interval_s`` (and on ``flush()``, e.g. when a run stops).
A clean shutdown loses nothing; a crash loses at most the last interval.
One writer thread also means SQLite never sees competing writers from runs.

One bad row never costs other rows: a pose the database cannot take (a time that is not a
finite number of seconds) is refused when it is handed over, and a non-finite optional value
(x, y, theta, a sigma) is stored as missing; if a flush fails all the same, it is written
again one operation (and one pose) at a time, each in its own transaction, so only what
really fails is lost.  Every pose or record that could not be stored becomes a run event
``not_stored`` (frame, reason), counted as the run's ``not_stored``
(``not_stored_counts``), and is logged.
"""

from __future__ import annotations

import logging
import math
import threading
from dataclasses import dataclass, replace
from typing import Any

from sqlalchemy import Engine
from sqlmodel import Session

from groundgazer.floor import FloorMap
from groundgazer.geometry import SE2
from groundgazer.poses import POSE_FIELDS, FieldKind, Pose
from server import crud
from server.models import FrameRecord, Run
from server.params import MAX_FRAME, MAX_TIME_S

log = logging.getLogger(__name__)

NOT_STORED = "not_stored"  # the event kind of a row the database did not take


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
        self.not_stored: dict[int, int] = {}  # run id -> rows refused or lost since the start

    # --- producer side (any thread) -------------------------------------------------------------

    def add_pose(self, run_id: int, pose: Pose) -> None:
        """Queue one pose row; a pose the database cannot take is refused here (an event)."""
        try:
            pose = storable(pose)
        except ValueError as exc:
            self._refused(run_id, pose.frame, str(exc))
            return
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
            except Exception as exc:
                self.failed_flushes += 1
                log.warning(
                    "recorder: writing %d operations at once failed (%s: %s); writing them one by one",
                    len(ops),
                    type(exc).__name__,
                    exc,
                )
                return self._write_isolated(ops, run_updates)
            return len(ops)

    def _write_isolated(
        self, ops: list[tuple[str, Any]], run_updates: dict[int, dict[str, Any]]
    ) -> int:
        """Write ``ops`` one at a time (poses one row at a time), each in its own transaction,
        so a failing one costs nothing else; what fails becomes a ``not_stored`` event."""
        written = 0
        failures: list[tuple[int, int | None, str]] = []  # (run_id, frame, reason)
        for op in ops:
            kind, payload = op
            if kind == "poses":
                run_id, poses = payload
                for pose in poses:
                    error = self._try_write([("poses", (run_id, [pose]))], {})
                    if error is None:
                        written += 1
                    else:
                        failures.append((run_id, pose.frame, f"pose: {error}"))
                continue
            error = self._try_write([op], {})
            if error is None:
                written += 1
            else:
                failures.append((_op_run_id(op) or 0, _op_frame(op), f"{kind}: {error}"))
        for run_id, fields in run_updates.items():
            error = self._try_write([], {run_id: fields})
            if error is not None:
                log.error("recorder: run %d: its counts could not be stored: %s", run_id, error)
        events = [
            self._not_stored_event(run_id, frame, reason) for run_id, frame, reason in failures
        ]
        if events and self._try_write(events, {}) is not None:
            log.error("recorder: the %d not_stored events could not be stored either", len(events))
        return written

    def _try_write(
        self, ops: list[tuple[str, Any]], run_updates: dict[int, dict[str, Any]]
    ) -> str | None:
        """Write in one transaction; the reason it failed, or None."""
        try:
            self._write(ops, run_updates)
        except Exception as exc:
            return f"{type(exc).__name__}: {str(exc).splitlines()[0][:200] if str(exc) else ''}"
        return None

    def _refused(self, run_id: int, frame: int | None, reason: str) -> None:
        """A pose refused before queuing: counted, and its event written at the next flush."""
        event = self._not_stored_event(run_id, frame, reason)
        with self._lock:
            self._ops.append(event)

    def _not_stored_event(self, run_id: int, frame: int | None, reason: str) -> tuple[str, Any]:
        """Count a row that is not stored and make its ``not_stored`` event."""
        log.error("recorder: run %d frame %s not stored: %s", run_id, frame, reason)
        with self._lock:
            self.not_stored[run_id] = self.not_stored.get(run_id, 0) + 1
        where = f"frame {frame}" if frame is not None else "a record"
        message = f"{where} could not be stored: {reason}"
        return ("event", dict(run_id=run_id, kind=NOT_STORED, message=message, frame=frame))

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


def _op_frame(op: tuple[str, Any]) -> int | None:
    kind, payload = op
    if kind == "frame":
        return payload.frame
    if kind == "revise":
        return payload.before_frame
    if kind == "event":
        return payload["frame"]
    return None


# the pose's optional numbers (x, y, theta, the sigmas): from the one list of its fields
OPTIONAL_FLOATS = tuple(f.name for f in POSE_FIELDS if f.kind is FieldKind.FLOAT and f.nullable)


def storable(pose: Pose) -> Pose:
    """``pose`` as the database can hold it: ValueError if its frame or time cannot be stored
    (NOT NULL columns), non-finite optional values (x, y, theta, sigmas) as missing."""
    if not 0 <= pose.frame <= MAX_FRAME:
        raise ValueError(f"frame {pose.frame} is outside 0..{MAX_FRAME}")
    if not (isinstance(pose.t, float | int) and math.isfinite(pose.t)):
        raise ValueError(f"t = {pose.t!r} is not a finite number of seconds")
    if not -MAX_TIME_S <= pose.t <= MAX_TIME_S:
        raise ValueError(f"t = {pose.t!r} is outside +-{MAX_TIME_S:g} s")
    optional: dict[str, Any] = {
        name: None
        for name in OPTIONAL_FLOATS
        if (value := getattr(pose, name)) is not None and not math.isfinite(value)
    }
    if not optional:
        return pose
    if {"x_m", "y_m", "theta_deg"} & optional.keys():  # a pose without its position is none
        optional.update(x_m=None, y_m=None, theta_deg=None, square=None)
    return replace(pose, **optional)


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
