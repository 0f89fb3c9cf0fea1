"""Database tables and API models (SQLModel), one family per entity.

Tables (names fixed; the labeler's tables in ``server/label_models.py``
reference ``run.id`` and ``pose``'s primary key ``(run_id, frame)``):

- ``run``          one drive: source, rig and floor (copies in the run's folder), status, counts.
- ``pose``         one row for EVERY input frame of a run, also frames without a pose
                   (x/y/theta NULL, ``status`` says why); primary key (run_id, frame),
                   index (run_id, t, frame).  Units as in the CSV: seconds, metres in W, degrees.
- ``frame_record`` kept frames (JPEG files under the data dir, path relative to it).
- ``run_event``    things that happened to a run (camera disconnects, re-anchoring, errors).

Times in ``started_at`` / ``stopped_at`` / ``at`` are UTC (SQLModel's ``UTCDateTime``: aware
datetimes from either database).  The schema is made and changed by the migrations in
``server/migrations`` (``server.db.init_db``), not by ``create_all``.
"""

from __future__ import annotations

from datetime import UTC, datetime
from enum import StrEnum

from sqlalchemy import Index
from sqlmodel import Field, SQLModel

from server.params import RequestModel


def utc_now() -> datetime:
    return datetime.now(UTC)


class RunStatus(StrEnum):
    RUNNING = "running"  # the localizer is working on the source
    STOPPED = "stopped"  # stopped by a person (or the server shut down cleanly)
    FINISHED = (
        "finished"  # a recorded source (folder, video, non-looping sim) was processed to the end
    )
    FAILED = "failed"  # the source or the localizer raised; ``error`` says what
    INTERRUPTED = "interrupted"  # was running when the server died; found at the next start


# --- runs ---------------------------------------------------------------------------------------

RUN_NAME_MAX = 200  # VARCHAR(200): PostgreSQL refuses a longer name where SQLite would keep it
SOURCE_MAX = 2000


class RunBase(SQLModel):
    name: str = Field(default="", max_length=RUN_NAME_MAX)
    source: str = Field(max_length=SOURCE_MAX)


class RunCreate(RequestModel):
    """Body of ``POST /api/runs``.  ``source``: ``sim`` | ``sim:PRESET`` | ``camera:N`` | ``push`` |
    a video file | an image folder.  ``rig`` / ``floor``: paths on the server (not needed for sim)."""

    source: str = Field(min_length=1, max_length=SOURCE_MAX)
    rig: str | None = Field(default=None, max_length=2000)
    floor: str | None = Field(default=None, max_length=2000)
    name: str | None = Field(default=None, max_length=RUN_NAME_MAX)


class RunCounts(SQLModel):
    frames: int = 0  # input frames handled (one pose row each)
    poses: int = 0  # frames that got a pose (measured, tracked or predicted)
    dropped: int = 0  # live frames skipped because the localizer was busy
    unreadable: int = 0  # frames that could not be decoded
    kept_frames: int = 0  # JPEGs kept in the run's folder


class Run(RunBase, RunCounts, table=True):
    __tablename__ = "run"
    __table_args__ = {"sqlite_autoincrement": True}  # ids are never reused after a delete

    id: int | None = Field(default=None, primary_key=True)
    description: str = ""  # the opened source, e.g. "folder /x (120 images)"
    rig_path: str | None = None  # relative to the data dir
    floor_path: str | None = None
    status: str = Field(default=RunStatus.RUNNING, index=True)
    started_at: datetime = Field(default_factory=utc_now)
    stopped_at: datetime | None = None
    source_fps: float | None = None
    anchored_at_frame: int | None = None  # the frame whose marker first fixed the square identity
    error: str | None = None


class LiveStats(SQLModel):
    """Measured over the last few seconds of an active run."""

    frames_per_s: float  # frames the localizer finished per second
    latency_ms: float  # mean localizer time per frame (``process`` alone), over the last 30 frames
    latency_p95_ms: float
    # A frame's arrival (push request in, or the source produced it) to its pose's broadcast,
    # over the last 300 frames (server.latency); None before the first frame.
    arrival_to_broadcast_p50_ms: float | None = None
    arrival_to_broadcast_p95_ms: float | None = None
    arrival_to_broadcast_p99_ms: float | None = None
    dropped: int
    last_frame: int | None
    last_status: str | None
    ws_clients: int  # WebSocket clients following this run


class RunPublic(RunBase, RunCounts):
    id: int
    description: str
    status: str
    started_at: datetime
    stopped_at: datetime | None
    source_fps: float | None
    anchored_at_frame: int | None
    error: str | None
    not_stored: int = 0  # poses and records the database did not take (each a not_stored event)
    live: LiveStats | None = None  # only while the run is active in this server


class RunsPublic(SQLModel):
    data: list[RunPublic]
    count: int


# --- poses --------------------------------------------------------------------------------------


class PoseBase(SQLModel):
    """Fields as in the pose CSV (``groundgazer.poses.POSE_FIELDS``)."""

    frame: int
    t: float
    x_m: float | None = None
    y_m: float | None = None
    theta_deg: float | None = None
    status: str
    anchored: bool = True
    square_i: int | None = None
    square_j: int | None = None
    sigma_x_mm: float | None = None
    sigma_y_mm: float | None = None
    sigma_theta_deg: float | None = None
    # also the database's default: rows stored before the column existed (revision 0002) have ''
    reason: str = Field(default="", sa_column_kwargs={"server_default": ""})


class PoseRow(PoseBase, table=True):
    __tablename__ = "pose"
    # (run_id, t, frame): time windows in time order straight from the index (no sort step)
    __table_args__ = (Index("ix_pose_run_t", "run_id", "t", "frame"),)

    run_id: int = Field(foreign_key="run.id", primary_key=True)
    frame: int = Field(primary_key=True)  # primary key (run_id, frame) is the (run_id, frame) index


class PosePublic(PoseBase):
    pass


class PosesPublic(SQLModel):
    data: list[PosePublic]
    count: int  # all poses matching the query, not just this page


# --- kept frames --------------------------------------------------------------------------------


class FrameRecordBase(SQLModel):
    frame: int
    t: float
    width: int
    height: int
    reason: str = ""  # why it was kept: first, every_n, anchor, lost


class FrameRecord(FrameRecordBase, table=True):
    __tablename__ = "frame_record"

    run_id: int = Field(foreign_key="run.id", primary_key=True)
    frame: int = Field(primary_key=True)
    path: str  # relative to the data dir; never taken from a client


class FrameRecordPublic(FrameRecordBase):
    url: str  # GET this for the JPEG (add ?view=undistorted|topdown)


class FramesPublic(SQLModel):
    data: list[FrameRecordPublic]
    count: int


# --- events -------------------------------------------------------------------------------------


class RunEventBase(SQLModel):
    kind: str  # started, disconnected, reconnected, reanchored, stopped, finished, failed, interrupted
    message: str = ""
    frame: int | None = None


class RunEvent(RunEventBase, table=True):
    __tablename__ = "run_event"

    id: int | None = Field(default=None, primary_key=True)
    run_id: int = Field(foreign_key="run.id", index=True)
    at: datetime = Field(default_factory=utc_now)


class RunEventPublic(RunEventBase):
    id: int
    at: datetime


class RunEventsPublic(SQLModel):
    data: list[RunEventPublic]
    count: int
