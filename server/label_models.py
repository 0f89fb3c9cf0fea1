"""Labels in SQLite: the ``label`` table, its API models, and keyword-only queries (no HTTP).

One row per submitted label.  Several annotators may label the same frame;
each annotator has at most one ACTIVE label per frame (a partial unique index
makes the database refuse a second one, so two tabs racing cannot both win).
Nothing is ever hard-deleted:

- edit (``PUT /api/labels/{id}`` or a re-submit with ``expected_version``): a
  new row with ``version + 1`` and ``supersedes_id`` -> the old row, which
  becomes ``superseded`` (``superseded_by_id``, ``ended_at``);
- delete: the row becomes ``deleted`` (``ended_at``); a later label of the
  same annotator on that frame continues the version count.

Clicks are stored in raw-frame pixels (float, OpenCV convention) whatever view
the person used (``view``, ``zoom`` record what they used); the pose columns
are the geometry's result at submit time (``labeler.label_pose``).
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from datetime import datetime
from enum import StrEnum
from typing import Annotated, cast

from pydantic import field_validator
from sqlalchemy import CursorResult, ForeignKeyConstraint, Index, text
from sqlalchemy.exc import IntegrityError
from sqlmodel import Field, Session, SQLModel, col, func, select, update

from labeler.geometry import LabelPose
from labeler.records import LabelRecord
from server.models import FrameRecord, utc_now

ANNOTATOR_MAX = 100


class LabelStatus(StrEnum):
    ACTIVE = "active"
    SUPERSEDED = "superseded"  # replaced by an edit (superseded_by_id)
    DELETED = "deleted"


class VersionConflict(Exception):
    """The caller's expected version is not the annotator's current label on the frame."""

    def __init__(self, message: str, *, current: Label | None) -> None:
        super().__init__(message)
        self.current = current


# --- API models -----------------------------------------------------------------------------------

Pixel = Annotated[list[float], Field(min_length=2, max_length=2)]
WorldPoint = Annotated[list[float], Field(min_length=2, max_length=2)]


class LabelCreate(SQLModel):
    """Body of ``POST /api/runs/{id}/frames/{frame}/labels`` (and of ``PUT /api/labels/{id}``).

    ``crosshair_px`` P5 and ``corners_px`` P1, P2, P3 in raw-frame pixels.
    ``square`` / ``corners_world_m`` name the clicked corners explicitly
    (otherwise the frame's estimate does).  ``expected_version``: the version
    of the annotator's current label on this frame that this submit replaces
    (or the ``If-Match`` header); without it a second label of the same
    annotator on the frame is a 409.
    """

    crosshair_px: Pixel
    corners_px: Annotated[list[Pixel], Field(min_length=3, max_length=3)]
    annotator: str = Field(default="", max_length=ANNOTATOR_MAX)
    view: str = Field(default="raw", max_length=20)
    zoom: float | None = None
    square: Annotated[list[int], Field(min_length=2, max_length=2)] | None = None
    corners_world_m: Annotated[list[WorldPoint], Field(min_length=3, max_length=3)] | None = None
    expected_version: int | None = None

    @field_validator("annotator")
    @classmethod
    def _strip(cls, value: str) -> str:
        return value.strip()


class LabelPublic(SQLModel):
    id: int
    run_id: int
    frame: int
    t: float
    annotator: str
    version: int
    status: str
    created_at: datetime
    ended_at: datetime | None
    supersedes_id: int | None
    superseded_by_id: int | None
    view: str
    zoom: float | None
    crosshair_px: list[float]
    corners_px: list[list[float]]
    x_m: float
    y_m: float
    theta_deg: float
    square_i: int
    square_j: int
    corners_world_m: list[list[float]]
    identity: str
    residual_mm: float


class LabelsPublic(SQLModel):
    data: list[LabelPublic]
    count: int


# --- table ----------------------------------------------------------------------------------------


class Label(SQLModel, table=True):
    __tablename__ = "label"
    __table_args__ = (
        ForeignKeyConstraint(["run_id", "frame"], ["frame_record.run_id", "frame_record.frame"]),
        Index("ix_label_run_frame", "run_id", "frame"),
        Index(
            "ux_label_active_annotator",
            "run_id",
            "frame",
            "annotator",
            unique=True,
            sqlite_where=text("status = 'active'"),
            postgresql_where=text("status = 'active'"),  # without it: one row per annotator ever
        ),
    )

    id: int | None = Field(default=None, primary_key=True)
    run_id: int = Field(foreign_key="run.id")
    frame: int
    t: float
    annotator: str = Field(max_length=ANNOTATOR_MAX)
    version: int = 1  # per (run, frame, annotator), counting every edit and re-label
    status: str = Field(default=LabelStatus.ACTIVE)
    created_at: datetime = Field(default_factory=utc_now)
    ended_at: datetime | None = None
    supersedes_id: int | None = None
    superseded_by_id: int | None = None
    view: str = "raw"
    zoom: float | None = None
    # clicks, raw-frame pixels
    crosshair_u: float
    crosshair_v: float
    p1_u: float
    p1_v: float
    p2_u: float
    p2_v: float
    p3_u: float
    p3_v: float
    # the geometry's result
    x_m: float
    y_m: float
    theta_deg: float
    square_i: int
    square_j: int
    corners_world_json: str  # [[x, y]] x 3, metres: the world corners of P1, P2, P3
    identity: str  # estimate | square | corners
    residual_mm: float

    def to_public(self) -> LabelPublic:
        assert self.id is not None
        return LabelPublic(
            id=self.id,
            run_id=self.run_id,
            frame=self.frame,
            t=self.t,
            annotator=self.annotator,
            version=self.version,
            status=self.status,
            created_at=self.created_at,
            ended_at=self.ended_at,
            supersedes_id=self.supersedes_id,
            superseded_by_id=self.superseded_by_id,
            view=self.view,
            zoom=self.zoom,
            crosshair_px=[self.crosshair_u, self.crosshair_v],
            corners_px=[[self.p1_u, self.p1_v], [self.p2_u, self.p2_v], [self.p3_u, self.p3_v]],
            x_m=self.x_m,
            y_m=self.y_m,
            theta_deg=self.theta_deg,
            square_i=self.square_i,
            square_j=self.square_j,
            corners_world_m=json.loads(self.corners_world_json),
            identity=self.identity,
            residual_mm=self.residual_mm,
        )

    def to_record(self) -> LabelRecord:
        return LabelRecord(
            frame=self.frame,
            annotator=self.annotator,
            x_m=self.x_m,
            y_m=self.y_m,
            theta_deg=self.theta_deg,
            t=self.t,
            label_id=self.id,
        )


# --- queries --------------------------------------------------------------------------------------


def _row_values(body: LabelCreate, pose: LabelPose) -> dict:
    (p1u, p1v), (p2u, p2v), (p3u, p3v) = body.corners_px
    return {
        "view": body.view,
        "zoom": body.zoom,
        "crosshair_u": body.crosshair_px[0],
        "crosshair_v": body.crosshair_px[1],
        "p1_u": p1u,
        "p1_v": p1v,
        "p2_u": p2u,
        "p2_v": p2v,
        "p3_u": p3u,
        "p3_v": p3v,
        "x_m": pose.x_m,
        "y_m": pose.y_m,
        "theta_deg": pose.theta_deg,
        "square_i": pose.square[0],
        "square_j": pose.square[1],
        "corners_world_json": json.dumps([[float(v) for v in row] for row in pose.corners_world_m]),
        "identity": pose.identity,
        "residual_mm": pose.residual_mm,
    }


def active_label(session: Session, *, run_id: int, frame: int, annotator: str) -> Label | None:
    return session.exec(
        select(Label).where(
            Label.run_id == run_id,
            Label.frame == frame,
            Label.annotator == annotator,
            Label.status == LabelStatus.ACTIVE,
        )
    ).first()


def _last_version(session: Session, *, run_id: int, frame: int, annotator: str) -> int:
    value = session.exec(
        select(func.max(Label.version)).where(
            Label.run_id == run_id, Label.frame == frame, Label.annotator == annotator
        )
    ).one()
    return int(value or 0)


def save_label(
    session: Session,
    *,
    run_id: int,
    frame: FrameRecord,
    body: LabelCreate,
    pose: LabelPose,
    expected_version: int | None,
) -> Label:
    """Store a label of ``body.annotator`` on ``frame``; supersede their current one if
    ``expected_version`` names it.  Raises VersionConflict otherwise (and when another
    request won a race: the partial unique index refuses a second active row)."""
    current = active_label(session, run_id=run_id, frame=frame.frame, annotator=body.annotator)
    if current is not None and expected_version != current.version:
        raise VersionConflict(
            f"{body.annotator!r} already has label version {current.version} on frame {frame.frame}"
            + (
                ""
                if expected_version is None
                else f" (this page expected version {expected_version})"
            )
            + ": reload it, or send expected_version to replace it",
            current=current,
        )
    if current is None and expected_version is not None:
        raise VersionConflict(
            f"expected version {expected_version}, but {body.annotator!r} has no active label on frame {frame.frame} "
            "(it was deleted): reload",
            current=None,
        )
    now = utc_now()
    label = Label(
        run_id=run_id,
        frame=frame.frame,
        t=frame.t,
        annotator=body.annotator,
        version=_last_version(session, run_id=run_id, frame=frame.frame, annotator=body.annotator)
        + 1,
        created_at=now,
        supersedes_id=None if current is None else current.id,
        **_row_values(body, pose),
    )
    raced = VersionConflict(
        f"another request stored or removed a label of {body.annotator!r} on frame {frame.frame} "
        "at the same time: reload",
        current=None,
    )
    try:
        # the old row leaves the unique 'active' index before the new one enters
        if current is not None and not _end_if_active(
            session, current, LabelStatus.SUPERSEDED, at=now
        ):
            raise raced
        session.add(label)
        session.flush()
        if current is not None:
            current.superseded_by_id = label.id
            session.add(current)
        session.commit()
    except (IntegrityError, VersionConflict):
        session.rollback()
        raced.current = active_label(
            session, run_id=run_id, frame=frame.frame, annotator=body.annotator
        )
        raise raced from None
    session.refresh(label)
    return label


def _end_if_active(session: Session, label: Label, status: LabelStatus, *, at: datetime) -> bool:
    """Mark ``label`` superseded or deleted, in one conditional UPDATE (``WHERE status =
    'active'``); False if another request ended it since it was read.  Of two requests racing
    to end one label exactly one wins, on SQLite (one writer at a time) and on PostgreSQL (the
    second UPDATE waits for the first's row lock, then re-checks its condition)."""
    ended = session.execute(
        update(Label)
        .where(col(Label.id) == label.id, col(Label.status) == LabelStatus.ACTIVE)
        .values(status=status, ended_at=at)
    )
    return cast(CursorResult, ended).rowcount == 1


def delete_label(session: Session, *, label: Label) -> Label:
    """Mark an active label deleted (kept in the history).  Raises VersionConflict when another
    request superseded or deleted it since it was read."""
    if not _end_if_active(session, label, LabelStatus.DELETED, at=utc_now()):
        session.rollback()
        raise VersionConflict(
            f"label {label.id} was replaced or deleted by another request meanwhile: reload",
            current=active_label(
                session, run_id=label.run_id, frame=label.frame, annotator=label.annotator
            ),
        )
    session.commit()
    session.refresh(label)
    return label


def list_labels(
    session: Session,
    *,
    run_id: int,
    frame: int | None = None,
    annotator: str | None = None,
    history: bool = False,
) -> list[Label]:
    """A run's labels in (frame, annotator, version) order; active only unless ``history``."""
    query = select(Label).where(Label.run_id == run_id)
    if not history:
        query = query.where(Label.status == LabelStatus.ACTIVE)
    if frame is not None:
        query = query.where(Label.frame == frame)
    if annotator is not None:
        query = query.where(Label.annotator == annotator)
    return list(
        session.exec(
            query.order_by(col(Label.frame), col(Label.annotator), col(Label.version))
        ).all()
    )


def label_records(session: Session, *, run_id: int) -> list[LabelRecord]:
    """The run's active labels as plain records for offering, agreement and scoring."""
    return [label.to_record() for label in list_labels(session, run_id=run_id)]


def kept_frames(session: Session, *, run_id: int) -> list[tuple[int, float]]:
    """(frame, t) of every kept frame of the run, in frame order."""
    rows = session.exec(
        select(FrameRecord.frame, FrameRecord.t)
        .where(FrameRecord.run_id == run_id)
        .order_by(col(FrameRecord.frame))
    ).all()
    return [(int(f), float(t)) for f, t in rows]


def labeled_frames(session: Session, *, run_id: int) -> Sequence[int]:
    return list(
        session.exec(
            select(Label.frame)
            .where(Label.run_id == run_id, Label.status == LabelStatus.ACTIVE)
            .distinct()
            .order_by(col(Label.frame))
        ).all()
    )


CSV_COLUMNS = (
    "id", "frame", "t", "annotator", "version", "x_m", "y_m", "theta_deg", "square_i", "square_j", "identity",
    "residual_mm", "view", "zoom", "crosshair_u", "crosshair_v", "p1_u", "p1_v", "p2_u", "p2_v", "p3_u", "p3_v", "created_at",
)  # fmt: skip


def labels_csv_lines(labels: Sequence[Label]) -> list[str]:
    """Labels as CSV (header first), metres and degrees like the pose CSV, clicks in raw pixels."""
    lines = [",".join(CSV_COLUMNS) + "\n"]
    for label in labels:
        values = []
        for name in CSV_COLUMNS:
            value = getattr(label, name)
            if value is None:
                values.append("")
            elif name in ("x_m", "y_m"):
                values.append(f"{value:.7f}")
            elif name == "theta_deg":
                values.append(f"{value:.5f}")
            elif name == "created_at":
                values.append(value.isoformat())
            elif name == "annotator":
                values.append(
                    '"' + str(value).replace('"', '""') + '"'
                    if any(c in value for c in ',"\n')
                    else value
                )
            else:
                values.append(str(value))
        lines.append(",".join(values) + "\n")
    return lines
