"""Query functions over the server's tables: keyword-only, no HTTP (tests call them directly).

Functions return table objects or plain values and raise nothing HTTP-ish;
"not found" is ``None``.  Pose rows convert to and from ``groundgazer.poses.Pose``
(``pose_from_row`` / ``pose_from_values`` / ``pose_values``).  Pose history is read as plain
column tuples through SQLAlchemy Core (``query_pose_rows``, ``iter_pose_rows``): building
ORM objects or pydantic models per row costs several times what the query itself does.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator, Sequence
from datetime import datetime

import numpy as np
import sqlalchemy as sa
from sqlalchemy import Row, delete, func, update
from sqlmodel import Session, SQLModel, col, select

from groundgazer.floor import FloorMap
from groundgazer.geometry import SE2, wrap_deg
from groundgazer.poses import CSV_COLUMNS, Pose, PoseStatus
from server.models import (
    FrameRecord,
    PosePublic,
    PoseRow,
    Run,
    RunEvent,
    RunStatus,
    utc_now,
)

MAX_POSE_LIMIT = 100_000

# --- runs ---------------------------------------------------------------------------------------


def create_run(
    session: Session,
    *,
    source: str,
    name: str = "",
    description: str = "",
    source_fps: float | None = None,
    status: RunStatus = RunStatus.RUNNING,
) -> Run:
    """Insert a new run (status running by default) and return it with its id."""
    run = Run(
        source=source, name=name, description=description, source_fps=source_fps, status=status
    )
    session.add(run)
    session.commit()
    session.refresh(run)
    return run


def get_run(session: Session, *, run_id: int) -> Run | None:
    return session.get(Run, run_id)


def list_runs(
    session: Session, *, status: str | None = None, limit: int = 100, offset: int = 0
) -> tuple[list[Run], int]:
    """Runs newest first, and how many match in all."""
    query = select(Run)
    count_query = select(func.count()).select_from(Run)
    if status is not None:
        query = query.where(Run.status == status)
        count_query = count_query.where(Run.status == status)
    runs = session.exec(query.order_by(col(Run.id).desc()).offset(offset).limit(limit)).all()
    return list(runs), int(session.exec(count_query).one())


def update_run(session: Session, *, run_id: int, **fields) -> Run | None:
    """Set the given columns of one run; returns the updated run (None if it does not exist)."""
    run = session.get(Run, run_id)
    if run is None:
        return None
    for key, value in fields.items():
        if key not in Run.model_fields:
            raise ValueError(f"run has no field {key!r}")
        setattr(run, key, value)
    session.add(run)
    session.commit()
    session.refresh(run)
    return run


def mark_interrupted_runs(
    session: Session, *, message: str = "the server stopped while this run was running"
) -> list[int]:
    """Runs left 'running' by a crash become 'interrupted' (with an event each); returns their ids."""
    ids = [
        i
        for i in session.exec(select(Run.id).where(Run.status == RunStatus.RUNNING)).all()
        if i is not None
    ]
    now = utc_now()
    for run_id in ids:
        run = session.get(Run, run_id)
        assert run is not None
        run.status = RunStatus.INTERRUPTED
        run.stopped_at = now
        run.error = message
        session.add(run)
        session.add(RunEvent(run_id=run_id, kind="interrupted", message=message, at=now))
    session.commit()
    return [int(i) for i in ids]


def delete_run_rows(session: Session, *, run_id: int) -> bool:
    """Delete a run and every row that references it (any table with a ``run_id`` column, so the
    labeler's tables too).  Returns False if the run did not exist."""
    if session.get(Run, run_id) is None:
        return False
    for table in reversed(SQLModel.metadata.sorted_tables):
        if table.name != Run.__tablename__ and "run_id" in table.columns:
            session.execute(delete(table).where(table.columns["run_id"] == run_id))
    session.execute(delete(Run).where(col(Run.id) == run_id))
    session.commit()
    return True


# --- poses --------------------------------------------------------------------------------------


def pose_values(run_id: int, pose: Pose) -> dict:
    """Column values of one pose row."""
    return {
        "run_id": run_id,
        "frame": pose.frame,
        "t": pose.t,
        "x_m": pose.x_m,
        "y_m": pose.y_m,
        "theta_deg": pose.theta_deg,
        "status": str(pose.status),
        "anchored": pose.anchored,
        "square_i": None if pose.square is None else pose.square[0],
        "square_j": None if pose.square is None else pose.square[1],
    }


def pose_from_row(row: PoseRow) -> Pose:
    square = None if row.square_i is None or row.square_j is None else (row.square_i, row.square_j)
    return Pose(
        row.frame,
        row.t,
        row.x_m,
        row.y_m,
        row.theta_deg,
        PoseStatus(row.status),
        bool(row.anchored),
        square,
    )


def pose_from_values(values: Sequence) -> Pose:
    """A ``Pose`` from one column tuple in ``POSE_FIELDS`` order (``query_pose_rows``)."""
    frame, t, x_m, y_m, theta_deg, status, anchored, square_i, square_j = values
    square = None if square_i is None or square_j is None else (square_i, square_j)
    return Pose(frame, t, x_m, y_m, theta_deg, PoseStatus(status), bool(anchored), square)


_POSE_TABLE = SQLModel.metadata.tables[PoseRow.__tablename__]  # the Core table (bulk paths)
POSE_COLUMNS = (
    "run_id",
    "frame",
    "t",
    "x_m",
    "y_m",
    "theta_deg",
    "status",
    "anchored",
    "square_i",
    "square_j",
)
POSE_FIELDS = CSV_COLUMNS  # a pose's public fields (JSON keys, CSV columns), in this order
_POSE_FIELD_COLUMNS = tuple(_POSE_TABLE.c[name] for name in POSE_FIELDS)
_INSERT_POSES_SQL = (
    f"INSERT INTO pose ({', '.join(POSE_COLUMNS)}) VALUES ({', '.join('?' * len(POSE_COLUMNS))})"
)


def insert_poses(
    session: Session, *, run_id: int, poses: Sequence[Pose], commit: bool = True
) -> int:
    """Bulk-insert pose rows (one driver-level executemany: the ORM's bulk path is 2-3x slower);
    returns how many."""
    if not poses:
        return 0
    rows = [
        (
            run_id,
            pose.frame,
            pose.t,
            pose.x_m,
            pose.y_m,
            pose.theta_deg,
            str(pose.status),
            bool(pose.anchored),
            None if pose.square is None else pose.square[0],
            None if pose.square is None else pose.square[1],
        )
        for pose in poses
    ]
    session.connection().exec_driver_sql(_INSERT_POSES_SQL, rows)
    if commit:
        session.commit()
    return len(rows)


def revise_unanchored_poses(
    session: Session,
    *,
    run_id: int,
    T_world_start: SE2,
    before_frame: int,
    floor: FloorMap | None = None,
    commit: bool = True,
) -> int:
    """Apply the anchor correction to the run's stored unanchored poses before ``before_frame``.

    Positions map start frame -> W (``T_world_start.apply``), headings turn by its angle, the rows
    become anchored and get their square from the floor map.  Returns how many rows changed.
    """
    rows = session.exec(
        select(PoseRow).where(
            PoseRow.run_id == run_id,
            col(PoseRow.frame) < before_frame,
            col(PoseRow.anchored).is_(False),
        )
    ).all()
    changes = []
    for row in rows:
        values: dict = {"b_run_id": run_id, "b_frame": row.frame, "anchored": True}
        if row.x_m is not None and row.y_m is not None:
            x_m, y_m = T_world_start.apply(np.array([[row.x_m, row.y_m]]))[0]
            values["x_m"], values["y_m"] = float(x_m), float(y_m)
            square = None
            if floor is not None:
                i, j = floor.square_of(np.array([x_m, y_m]))
                square = (i, j) if floor.contains_square(i, j) else None
            values["square_i"], values["square_j"] = (None, None) if square is None else square
        else:
            values.update(x_m=row.x_m, y_m=row.y_m, square_i=row.square_i, square_j=row.square_j)
        values["theta_deg"] = (
            None
            if row.theta_deg is None
            else float(wrap_deg(row.theta_deg + T_world_start.angle_deg))
        )
        changes.append(values)
    if changes:
        from sqlalchemy import bindparam

        statement = (
            update(_POSE_TABLE)
            .where(
                _POSE_TABLE.c.run_id == bindparam("b_run_id"),
                _POSE_TABLE.c.frame == bindparam("b_frame"),
            )
            .values(
                x_m=bindparam("x_m"),
                y_m=bindparam("y_m"),
                theta_deg=bindparam("theta_deg"),
                anchored=bindparam("anchored"),
                square_i=bindparam("square_i"),
                square_j=bindparam("square_j"),
            )
        )
        session.connection().execute(statement, changes)
    if commit:
        session.commit()
    return len(changes)


def _pose_conditions(*, run_id: int, start: float | None, end: float | None) -> list:
    """WHERE terms of a run's poses with ``start <= t <= end`` (either bound optional)."""
    columns = _POSE_TABLE.c
    conditions = [columns.run_id == run_id]
    if start is not None:
        conditions.append(columns.t >= start)
    if end is not None:
        conditions.append(columns.t <= end)
    return conditions


def query_pose_rows(
    session: Session,
    *,
    run_id: int,
    start: float | None = None,
    end: float | None = None,
    limit: int = 1000,
    offset: int = 0,
) -> tuple[list[Row], int]:
    """One page of a run's poses with ``start <= t <= end`` in time order (then frame), as plain
    column tuples in ``POSE_FIELDS`` order (``anchored`` a bool; NULL -> None), and how many match
    in all.  ``limit`` is capped at ``MAX_POSE_LIMIT``.

    SQLAlchemy Core on the table, no ORM objects: the index (run_id, t, frame) answers the page
    and the count, so a window of a million-pose run costs what the window holds.
    """
    if limit < 0 or offset < 0:
        raise ValueError(f"limit and offset must be >= 0, got limit={limit}, offset={offset}")
    limit = min(limit, MAX_POSE_LIMIT)
    conditions = _pose_conditions(run_id=run_id, start=start, end=end)
    columns = _POSE_TABLE.c
    rows = list(
        session.execute(
            sa.select(*_POSE_FIELD_COLUMNS)
            .where(*conditions)
            .order_by(columns.t, columns.frame)
            .limit(limit)
            .offset(offset)
        ).all()
    )
    if offset == 0 and len(rows) < limit:  # the page holds every match: no need to count
        return rows, len(rows)
    count = session.execute(
        sa.select(func.count()).select_from(_POSE_TABLE).where(*conditions)
    ).scalar_one()
    return rows, int(count)


def query_pose_dicts(
    session: Session,
    *,
    run_id: int,
    start: float | None = None,
    end: float | None = None,
    limit: int = 1000,
    offset: int = 0,
) -> tuple[list[dict], int]:
    """``query_pose_rows`` as dicts keyed by ``POSE_FIELDS`` (the JSON shape of a pose)."""
    rows, count = query_pose_rows(
        session, run_id=run_id, start=start, end=end, limit=limit, offset=offset
    )
    return [dict(zip(POSE_FIELDS, row, strict=True)) for row in rows], count


def query_poses(
    session: Session,
    *,
    run_id: int,
    start: float | None = None,
    end: float | None = None,
    limit: int = 1000,
    offset: int = 0,
) -> tuple[list[PosePublic], int]:
    """One page of a run's poses with ``start <= t <= end`` (seconds, either bound optional), in time
    order, and how many match in all.  ``limit`` is capped at ``MAX_POSE_LIMIT``."""
    rows, count = query_pose_dicts(
        session, run_id=run_id, start=start, end=end, limit=limit, offset=offset
    )
    return [PosePublic.model_construct(**row) for row in rows], count


def iter_pose_rows(
    session: Session,
    *,
    run_id: int,
    start: float | None = None,
    end: float | None = None,
    batch: int = 5000,
) -> Iterator[list[Row]]:
    """All of a run's poses with ``start <= t <= end`` in frame order, as batches of at most
    ``batch`` column tuples (``POSE_FIELDS`` order), for streaming exports.

    Keyset pagination on the primary key (``frame > last frame of the previous batch``), never
    OFFSET, so every batch costs the same.  With a time range the frames matching it are bounded
    first through the (run_id, t, frame) index, so a window of a long run scans only that window
    (t need not grow with the frame: the time condition is applied to every batch too).
    Each batch is its own query (pysqlite starts no transaction for SELECTs): rows written
    meanwhile after the last batch read are included, like a live run's newest poses.
    """
    if batch < 1:
        raise ValueError(f"batch must be >= 1, got {batch}")
    columns = _POSE_TABLE.c
    conditions = _pose_conditions(run_id=run_id, start=start, end=end)
    after: int | None = None  # frames > after remain (None: from the first frame)
    if start is not None or end is not None:
        first, last = session.execute(
            sa.select(func.min(columns.frame), func.max(columns.frame)).where(*conditions)
        ).one()
        if first is None:
            return
        conditions.append(columns.frame <= last)
        after = first - 1
    query = sa.select(*_POSE_FIELD_COLUMNS).where(*conditions).order_by(columns.frame).limit(batch)
    while True:
        page = query if after is None else query.where(columns.frame > after)
        rows = list(session.execute(page).all())
        if rows:
            yield rows
        if len(rows) < batch:
            return
        after = rows[-1][0]


def iter_poses(
    session: Session,
    *,
    run_id: int,
    start: float | None = None,
    end: float | None = None,
    batch: int = 5000,
) -> Iterator[Pose]:
    """``iter_pose_rows`` as ``Pose`` objects, one at a time."""
    for rows in iter_pose_rows(session, run_id=run_id, start=start, end=end, batch=batch):
        for row in rows:
            yield pose_from_values(row)


def count_poses(session: Session, *, run_id: int) -> int:
    return int(
        session.exec(
            select(func.count()).select_from(PoseRow).where(PoseRow.run_id == run_id)
        ).one()
    )


# --- kept frames --------------------------------------------------------------------------------


def add_frame_records(
    session: Session, *, records: Iterable[FrameRecord], commit: bool = True
) -> None:
    for record in records:
        session.add(record)
    if commit:
        session.commit()


def get_frame_record(session: Session, *, run_id: int, frame: int) -> FrameRecord | None:
    return session.get(FrameRecord, (run_id, frame))


def list_frame_records(
    session: Session, *, run_id: int, limit: int = 1000, offset: int = 0
) -> tuple[list[FrameRecord], int]:
    return _page_of_run(
        session, FrameRecord, FrameRecord.frame, run_id=run_id, limit=limit, offset=offset
    )


def _page_of_run(
    session: Session, model, order_by, *, run_id: int, limit: int, offset: int
) -> tuple[list, int]:
    """One page of a run's rows of ``model`` in ``order_by`` order, and how many there are in all."""
    rows = session.exec(
        select(model)
        .where(model.run_id == run_id)
        .order_by(col(order_by))
        .offset(offset)
        .limit(limit)
    ).all()
    count = session.exec(
        select(func.count()).select_from(model).where(model.run_id == run_id)
    ).one()
    return list(rows), int(count)


# --- events -------------------------------------------------------------------------------------


def add_event(
    session: Session,
    *,
    run_id: int,
    kind: str,
    message: str = "",
    frame: int | None = None,
    at: datetime | None = None,
    commit: bool = True,
) -> RunEvent:
    event = RunEvent(run_id=run_id, kind=kind, message=message, frame=frame, at=at or utc_now())
    session.add(event)
    if commit:
        session.commit()
        session.refresh(event)
    return event


def list_events(
    session: Session, *, run_id: int, limit: int = 1000, offset: int = 0
) -> tuple[list[RunEvent], int]:
    return _page_of_run(session, RunEvent, RunEvent.id, run_id=run_id, limit=limit, offset=offset)
