"""Query functions over the server's tables: keyword-only, no HTTP (tests call them directly).

Functions return table objects or plain values and raise nothing HTTP-ish;
"not found" is ``None``.  Pose rows hold ``groundgazer.poses.Pose.to_values`` (the pose codec's
field order, after ``run_id``) and read back through ``Pose.from_values``.  Pose history is read
as plain column tuples through SQLAlchemy Core (``query_pose_rows``, ``iter_pose_rows``) for the
pages a ``PoseQuery`` selects: building ORM objects or pydantic models per row costs several
times what the query itself does.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass
from datetime import datetime

import sqlalchemy as sa
from sqlalchemy import Row, delete, func, update
from sqlmodel import Session, SQLModel, col, select

from groundgazer.floor import FloorMap
from groundgazer.geometry import SE2
from groundgazer.poses import POSE_FIELD_NAMES, Pose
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


@dataclass(frozen=True)
class PoseQuery:
    """Which of a run's poses: those with ``start <= t <= end`` (seconds, either bound optional),
    and of them the page ``offset`` .. ``offset + limit`` in time order (``limit`` None: all,
    up to ``MAX_POSE_LIMIT`` a page).  Further filters (e.g. status) belong here too, applied
    by ``_pose_conditions``.  Raises ValueError (with the reason) for an unusable range or page.
    """

    run_id: int
    start: float | None = None
    end: float | None = None
    limit: int | None = None
    offset: int = 0

    def __post_init__(self) -> None:
        for name, value in (("start", self.start), ("end", self.end)):
            if value is not None and not math.isfinite(value):
                raise ValueError(f"{name}: must be a finite number of seconds")
        if self.start is not None and self.end is not None and self.start > self.end:
            raise ValueError(f"start ({self.start}) is after end ({self.end})")
        if (self.limit is not None and self.limit < 0) or self.offset < 0:
            raise ValueError(
                f"limit and offset must be >= 0, got limit={self.limit}, offset={self.offset}"
            )

    @property
    def page_limit(self) -> int:
        """Rows in one page: ``limit`` capped at ``MAX_POSE_LIMIT``."""
        return MAX_POSE_LIMIT if self.limit is None else min(self.limit, MAX_POSE_LIMIT)


def pose_from_row(row: PoseRow) -> Pose:
    """The ``Pose`` of a pose table object."""
    return Pose.from_values(tuple(getattr(row, name) for name in POSE_FIELD_NAMES))


_POSE_TABLE = SQLModel.metadata.tables[PoseRow.__tablename__]  # the Core table (bulk paths)
POSE_COLUMNS = ("run_id", *POSE_FIELD_NAMES)  # an inserted row: run_id, then Pose.to_values()
_POSE_FIELD_COLUMNS = tuple(_POSE_TABLE.c[name] for name in POSE_FIELD_NAMES)
_KEY_COLUMNS = ("run_id", "frame")  # the primary key


def insert_poses(
    session: Session, *, run_id: int, poses: Sequence[Pose], commit: bool = True
) -> int:
    """Bulk-insert pose rows in the session's transaction; returns how many.

    Each database's fastest path, both through the driver of the session's connection: COPY on
    PostgreSQL (3-4x its executemany), one executemany of SQLAlchemy's compiled INSERT on SQLite
    (the ORM's bulk path is 2-3x slower).  docs/benchmarks.md has the rates.
    """
    if not poses:
        return 0
    key = (run_id,)
    rows = [key + pose.to_values() for pose in poses]
    connection = session.connection()
    if connection.dialect.name == "postgresql":
        _copy_rows(connection, rows)
    else:
        connection.exec_driver_sql(_positional_insert(connection.dialect), rows)
    if commit:
        session.commit()
    return len(rows)


def _copy_rows(connection: sa.Connection, rows: list[tuple]) -> None:
    """``COPY pose (POSE_COLUMNS) FROM STDIN`` of ``rows`` (psycopg 3 formats every value)."""
    quote = connection.dialect.identifier_preparer.quote
    statement = f"COPY {quote(_POSE_TABLE.name)} ({', '.join(map(quote, POSE_COLUMNS))}) FROM STDIN"
    driver_connection = connection.connection.driver_connection
    assert driver_connection is not None
    with driver_connection.cursor() as cursor, cursor.copy(statement) as copy:
        for row in rows:
            copy.write_row(row)


# The pose table as an INSERT sees it: the columns in ``POSE_COLUMNS`` order, as rows are built.
_POSE_INSERT_TABLE = sa.table(_POSE_TABLE.name, *(sa.column(name) for name in POSE_COLUMNS))
_POSITIONAL_INSERTS: dict[str, str] = {}


def _positional_insert(dialect: sa.Dialect) -> str:
    """The pose INSERT compiled for ``dialect`` with positional parameters in ``POSE_COLUMNS``
    order (as SQLite's driver takes them: rows go in as they are)."""
    if dialect.name not in _POSITIONAL_INSERTS:
        compiled = sa.insert(_POSE_INSERT_TABLE).compile(dialect=dialect)
        if not compiled.positional or list(compiled.positiontup or ()) != list(POSE_COLUMNS):
            raise ValueError(f"{dialect.name}: no positional parameters for the pose insert")
        _POSITIONAL_INSERTS[dialect.name] = str(compiled)
    return _POSITIONAL_INSERTS[dialect.name]


def revise_unanchored_poses(
    session: Session,
    *,
    run_id: int,
    T_world_start: SE2,
    before_frame: int,
    floor: FloorMap,
    from_frame: int | None = None,
    commit: bool = True,
) -> int:
    """Apply the anchor correction (``Pose.anchored_by``) to the run's stored unanchored poses
    of frames ``from_frame`` (None: any) up to ``before_frame`` (the localizer's relative
    segment that the frame anchored); returns how many rows changed."""
    columns = _POSE_TABLE.c
    conditions = [
        columns.run_id == run_id,
        columns.frame < before_frame,
        columns.anchored.is_(False),
    ]
    if from_frame is not None:
        conditions.append(columns.frame >= from_frame)
    rows = session.execute(sa.select(*_POSE_FIELD_COLUMNS).where(*conditions)).all()
    names = [name for name in POSE_FIELD_NAMES if name not in _KEY_COLUMNS]
    changes = []
    for row in rows:
        revised = Pose.from_values(row).anchored_by(T_world_start, floor)
        values = dict(zip(POSE_FIELD_NAMES, revised.to_values(), strict=True))
        changes.append(
            {"b_run_id": run_id, "b_frame": revised.frame, **{n: values[n] for n in names}}
        )
    if changes:
        statement = (
            update(_POSE_TABLE)
            .where(
                columns.run_id == sa.bindparam("b_run_id"),
                columns.frame == sa.bindparam("b_frame"),
            )
            .values({name: sa.bindparam(name) for name in names})
        )
        session.connection().execute(statement, changes)
    if commit:
        session.commit()
    return len(changes)


def _pose_conditions(query: PoseQuery) -> list:
    """WHERE terms of the poses ``query`` selects (before paging)."""
    columns = _POSE_TABLE.c
    conditions = [columns.run_id == query.run_id]
    if query.start is not None:
        conditions.append(columns.t >= query.start)
    if query.end is not None:
        conditions.append(columns.t <= query.end)
    return conditions


def query_pose_rows(session: Session, query: PoseQuery) -> tuple[list[Row], int]:
    """The page of poses ``query`` selects in time order (then frame), as plain column tuples in
    ``POSE_FIELD_NAMES`` order (``anchored`` a bool; NULL -> None), and how many match in all.

    SQLAlchemy Core on the table, no ORM objects: the index (run_id, t, frame) answers the page
    and the count, so a window of a million-pose run costs what the window holds.
    """
    limit = query.page_limit
    conditions = _pose_conditions(query)
    columns = _POSE_TABLE.c
    rows = list(
        session.execute(
            sa.select(*_POSE_FIELD_COLUMNS)
            .where(*conditions)
            .order_by(columns.t, columns.frame)
            .limit(limit)
            .offset(query.offset)
        ).all()
    )
    if query.offset == 0 and len(rows) < limit:  # the page holds every match: no need to count
        return rows, len(rows)
    count = session.execute(
        sa.select(func.count()).select_from(_POSE_TABLE).where(*conditions)
    ).scalar_one()
    return rows, int(count)


def query_pose_dicts(session: Session, query: PoseQuery) -> tuple[list[dict], int]:
    """``query_pose_rows`` as dicts keyed by ``POSE_FIELD_NAMES`` (the JSON shape of a pose)."""
    rows, count = query_pose_rows(session, query)
    return [dict(zip(POSE_FIELD_NAMES, row, strict=True)) for row in rows], count


def query_poses(session: Session, query: PoseQuery) -> tuple[list[PosePublic], int]:
    """``query_pose_rows`` as ``PosePublic`` models."""
    rows, count = query_pose_dicts(session, query)
    return [PosePublic.model_construct(**row) for row in rows], count


def iter_pose_rows(session: Session, query: PoseQuery, *, batch: int = 5000) -> Iterator[list[Row]]:
    """All poses ``query`` selects, in frame order, as batches of at most ``batch`` column tuples
    (``POSE_FIELD_NAMES`` order), for streaming exports.  A query with a page (``limit`` or
    ``offset``) is refused: exports stream whole ranges.

    Keyset pagination on the primary key (``frame > last frame of the previous batch``), never
    OFFSET, so every batch costs the same.  With a time range the frames matching it are bounded
    first through the (run_id, t, frame) index, so a window of a long run scans only that window
    (t need not grow with the frame: the time condition is applied to every batch too).
    Each batch is its own query and snapshot (pysqlite starts no transaction for SELECTs;
    PostgreSQL's READ COMMITTED takes one per statement): rows written meanwhile after the last
    batch read are included, like a live run's newest poses.
    """
    if batch < 1:
        raise ValueError(f"batch must be >= 1, got {batch}")
    if query.limit is not None or query.offset:
        raise ValueError(
            f"iter_pose_rows streams whole ranges; got limit={query.limit}, offset={query.offset}"
        )
    columns = _POSE_TABLE.c
    conditions = _pose_conditions(query)
    after: int | None = None  # frames > after remain (None: from the first frame)
    if query.start is not None or query.end is not None:
        first, last = session.execute(
            sa.select(func.min(columns.frame), func.max(columns.frame)).where(*conditions)
        ).one()
        if first is None:
            return
        conditions.append(columns.frame <= last)
        after = first - 1
    select_batch = (
        sa.select(*_POSE_FIELD_COLUMNS).where(*conditions).order_by(columns.frame).limit(batch)
    )
    while True:
        page = select_batch if after is None else select_batch.where(columns.frame > after)
        rows = list(session.execute(page).all())
        if rows:
            yield rows
        if len(rows) < batch:
            return
        after = rows[-1][0]


def iter_poses(session: Session, query: PoseQuery, *, batch: int = 5000) -> Iterator[Pose]:
    """``iter_pose_rows`` as ``Pose`` objects, one at a time."""
    for rows in iter_pose_rows(session, query, batch=batch):
        for row in rows:
            yield Pose.from_values(row)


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


def count_events(session: Session, *, run_ids: Sequence[int], kind: str) -> dict[int, int]:
    """How many events of ``kind`` each of ``run_ids`` has (runs without any are left out)."""
    if not run_ids:
        return {}
    rows = session.exec(
        select(RunEvent.run_id, func.count())
        .where(col(RunEvent.run_id).in_(list(run_ids)), RunEvent.kind == kind)
        .group_by(col(RunEvent.run_id))
    ).all()
    return {int(run_id): int(count) for run_id, count in rows}
