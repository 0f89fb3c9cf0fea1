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

Assisted labels (``labeler.refine``) add, in their own tables so that rows and
databases from before stay valid as they are:

- ``label_point``: per label and point (P5, P1, P2, P3) the click, the refined
  point (or why there is none), its covariance, which of the two the label
  uses, and the zoom and view the point was placed at;
- ``label_uncertainty``: per label the expected error of the label as stored
  (the points' covariances through the label geometry) and what 1 px clicks
  would give.  A label without these rows used its clicks, zoom = ``label.zoom``.

``frame_mark``: a kept frame someone marked as impossible to label (laser
invisible, blurred, occluded, other): no annotator is offered it again, the
score counts it; withdrawing a mark keeps its row.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from datetime import datetime
from enum import StrEnum
from typing import Annotated, cast

import numpy as np
from pydantic import field_validator
from sqlalchemy import CursorResult, ForeignKeyConstraint, Index, text
from sqlalchemy.exc import IntegrityError
from sqlmodel import Field, Session, SQLModel, col, func, select, update

from labeler.geometry import POINT_NAMES, LabelPose
from labeler.records import LabelRecord
from server.models import FrameRecord, utc_now
from server.ownership import ANNOTATOR_MAX, ANNOTATOR_PATTERN
from server.params import (
    MAX_DB_INT,
    BoundedInt,
    PixelCoordinate,
    RequestModel,
    WorldCoordinate,
)

POINT_USES = ("refined", "click")
UNLABELABLE_REASONS = ("laser_invisible", "blurred", "occluded", "other")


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

# Bounded, finite numbers (server.params): a click or a world point beyond them is a 422.
Pixel = Annotated[list[PixelCoordinate], Field(min_length=2, max_length=2)]
WorldPoint = Annotated[list[WorldCoordinate], Field(min_length=2, max_length=2)]


class PointPlacement(RequestModel):
    """How one point was placed: ``use`` the refined point (default) or the raw click, the
    ``zoom`` (screen px per image px) and ``view`` it was placed at."""

    use: str = Field(default="refined", max_length=10)
    zoom: float | None = Field(default=None, gt=0, le=1e6)
    view: str | None = Field(default=None, max_length=20)

    @field_validator("use")
    @classmethod
    def _known_use(cls, value: str) -> str:
        if value not in POINT_USES:
            raise ValueError(f"use: expected one of {', '.join(POINT_USES)}, got {value!r}")
        return value


class LabelCreate(RequestModel):
    """Body of ``POST /api/runs/{id}/frames/{frame}/labels`` (and of ``PUT /api/labels/{id}``).

    ``crosshair_px`` P5 and ``corners_px`` P1, P2, P3 in raw-frame pixels.
    ``square`` / ``corners_world_m`` name the clicked corners explicitly
    (otherwise the frame's estimate does).  ``expected_version``: the version
    of the annotator's current label on this frame that this submit replaces
    (or the ``If-Match`` header); without it a second label of the same
    annotator on the frame is a 409.  ``points``: per point P5, P1, P2, P3 how it
    was placed (``PointPlacement``); without it every point uses its click, as
    before assisted labelling.
    """

    crosshair_px: Pixel
    corners_px: Annotated[list[Pixel], Field(min_length=3, max_length=3)]
    annotator: str = Field(min_length=1, max_length=ANNOTATOR_MAX, regex=ANNOTATOR_PATTERN)
    view: str = Field(default="raw", max_length=20)
    zoom: float | None = Field(default=None, gt=0, le=1e6)
    square: Annotated[list[BoundedInt], Field(min_length=2, max_length=2)] | None = None
    corners_world_m: Annotated[list[WorldPoint], Field(min_length=3, max_length=3)] | None = None
    expected_version: int | None = Field(default=None, ge=1, le=MAX_DB_INT)
    points: Annotated[list[PointPlacement], Field(min_length=4, max_length=4)] | None = None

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
    points: list[dict] | None = None  # LabelPoint.to_json() per point; None for labels from before
    expected: dict | None = None  # LabelUncertainty.to_json(); None for labels from before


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

    def to_public(
        self,
        points: Sequence[LabelPoint] = (),
        uncertainty: LabelUncertainty | None = None,
    ) -> LabelPublic:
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
            points=[p.to_json() for p in sorted(points, key=lambda p: POINT_NAMES.index(p.point))]
            or None,
            expected=None if uncertainty is None else uncertainty.to_json(),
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


class LabelPoint(SQLModel, table=True):
    """One point of an assisted label: the click, the refined point, and which one the label used.

    Raw-frame pixels.  ``refined_*`` are NULL where nothing was refinable
    (``refine_reason`` says why); ``cov_*`` its covariance (px^2);
    ``zoom`` / ``view``: where the person placed the point.
    """

    __tablename__ = "label_point"
    __table_args__ = (Index("ix_label_point_label", "label_id"),)

    id: int | None = Field(default=None, primary_key=True)
    label_id: int = Field(foreign_key="label.id")
    run_id: int = Field(foreign_key="run.id")  # so the run's rows go with it
    point: str = Field(max_length=4)  # P5 | P1 | P2 | P3
    kind: str = Field(max_length=10)  # crosshair | corner
    click_u: float
    click_v: float
    refined_u: float | None = None
    refined_v: float | None = None
    cov_uu: float | None = None
    cov_uv: float | None = None
    cov_vv: float | None = None
    residual_px: float | None = None
    refine_reason: str | None = Field(default=None, max_length=300)
    used: str = Field(default="click", max_length=10)  # refined | click
    zoom: float | None = None
    view: str = Field(default="raw", max_length=20)

    @property
    def used_px(self) -> list[float]:
        if self.used == "refined" and self.refined_u is not None and self.refined_v is not None:
            return [self.refined_u, self.refined_v]
        return [self.click_u, self.click_v]

    def to_json(self) -> dict:
        refined = (
            None
            if self.refined_u is None or self.refined_v is None
            else [self.refined_u, self.refined_v]
        )
        shift = (
            None
            if refined is None
            else round(float(np.hypot(refined[0] - self.click_u, refined[1] - self.click_v)), 4)
        )
        sigma = (
            None
            if self.cov_uu is None or self.cov_vv is None
            else round(float(np.sqrt(max(self.cov_uu + self.cov_vv, 0.0) / 2.0)), 5)
        )
        return {
            "point": self.point,
            "kind": self.kind,
            "click_px": [self.click_u, self.click_v],
            "refined_px": refined,
            "used": self.used,
            "used_px": self.used_px,
            "shift_px": shift,
            "sigma_px": sigma,
            "residual_px": self.residual_px,
            "refine_reason": self.refine_reason,
            "zoom": self.zoom,
            "view": self.view,
        }


class LabelUncertainty(SQLModel, table=True):
    """Expected error (one sigma) of an assisted label: ``x_mm, y_mm, theta_deg`` from the points
    the label used (refined: their covariances; clicks: ``click_sigma_px``), and what clicks of
    ``click_sigma_px`` at every point would give (``click_*``), both through the label geometry."""

    __tablename__ = "label_uncertainty"

    label_id: int = Field(foreign_key="label.id", primary_key=True)
    run_id: int = Field(foreign_key="run.id")
    x_mm: float
    y_mm: float
    theta_deg: float
    click_sigma_px: float = 1.0
    click_x_mm: float | None = None
    click_y_mm: float | None = None
    click_theta_deg: float | None = None

    def to_json(self) -> dict:
        return {
            "x_mm": round(self.x_mm, 4),
            "y_mm": round(self.y_mm, 4),
            "theta_deg": round(self.theta_deg, 5),
            "click_sigma_px": self.click_sigma_px,
            "click_x_mm": None if self.click_x_mm is None else round(self.click_x_mm, 4),
            "click_y_mm": None if self.click_y_mm is None else round(self.click_y_mm, 4),
            "click_theta_deg": None
            if self.click_theta_deg is None
            else round(self.click_theta_deg, 5),
        }


class FrameMarkStatus(StrEnum):
    ACTIVE = "active"
    WITHDRAWN = "withdrawn"


class FrameMark(SQLModel, table=True):
    """A kept frame marked as impossible to label, with the reason.  One active mark per
    (run, frame, annotator); any active mark keeps the frame from every annotator."""

    __tablename__ = "frame_mark"
    __table_args__ = (
        ForeignKeyConstraint(["run_id", "frame"], ["frame_record.run_id", "frame_record.frame"]),
        Index("ix_frame_mark_run_frame", "run_id", "frame"),
        Index(
            "ux_frame_mark_active_annotator",
            "run_id",
            "frame",
            "annotator",
            unique=True,
            sqlite_where=text("status = 'active'"),
            postgresql_where=text("status = 'active'"),
        ),
    )

    id: int | None = Field(default=None, primary_key=True)
    run_id: int = Field(foreign_key="run.id")
    frame: int
    annotator: str = Field(max_length=ANNOTATOR_MAX)
    reason: str = Field(max_length=20)  # one of UNLABELABLE_REASONS
    note: str = Field(default="", max_length=500)
    status: str = Field(default=FrameMarkStatus.ACTIVE, max_length=10)
    created_at: datetime = Field(default_factory=utc_now)
    ended_at: datetime | None = None

    def to_json(self) -> dict:
        return {
            "id": self.id,
            "run_id": self.run_id,
            "frame": self.frame,
            "annotator": self.annotator,
            "reason": self.reason,
            "note": self.note,
            "status": self.status,
            "created_at": self.created_at.isoformat(),
            "ended_at": None if self.ended_at is None else self.ended_at.isoformat(),
        }


class FrameMarkCreate(RequestModel):
    """Body of ``POST /api/runs/{id}/frames/{frame}/unlabelable``."""

    reason: str = Field(max_length=20)
    annotator: str = Field(default="", max_length=ANNOTATOR_MAX)
    note: str = Field(default="", max_length=500)

    @field_validator("reason")
    @classmethod
    def _known_reason(cls, value: str) -> str:
        if value not in UNLABELABLE_REASONS:
            raise ValueError(
                f"reason: expected one of {', '.join(UNLABELABLE_REASONS)}, got {value!r}"
            )
        return value

    @field_validator("annotator", "note")
    @classmethod
    def _strip(cls, value: str) -> str:
        return value.strip()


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
    points: Sequence[LabelPoint] = (),
    uncertainty: LabelUncertainty | None = None,
) -> Label:
    """Store a label of ``body.annotator`` on ``frame`` (with its ``points`` and ``uncertainty``
    rows, whose label_id is filled in); supersede their current one if ``expected_version``
    names it.  Raises VersionConflict otherwise (and when another request won a race: the
    partial unique index refuses a second active row)."""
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
        assert label.id is not None
        for row in [*points, *([uncertainty] if uncertainty is not None else [])]:
            row.label_id = label.id
            row.run_id = run_id
            session.add(row)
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


def label_extras(
    session: Session, labels: Sequence[Label]
) -> tuple[dict[int, list[LabelPoint]], dict[int, LabelUncertainty]]:
    """The ``label_point`` rows (by label id) and ``label_uncertainty`` rows of ``labels``."""
    ids = [label.id for label in labels if label.id is not None]
    points: dict[int, list[LabelPoint]] = {}
    uncertainty: dict[int, LabelUncertainty] = {}
    for start in range(0, len(ids), 500):  # SQLite's bound-parameter limit
        chunk = ids[start : start + 500]
        for row in session.exec(select(LabelPoint).where(col(LabelPoint.label_id).in_(chunk))):
            points.setdefault(row.label_id, []).append(row)
        for extra in session.exec(
            select(LabelUncertainty).where(col(LabelUncertainty.label_id).in_(chunk))
        ):
            uncertainty[extra.label_id] = extra
    return points, uncertainty


def public_labels(session: Session, labels: Sequence[Label]) -> list[LabelPublic]:
    """``labels`` as API models, with their points and expected error where they have them."""
    points, uncertainty = label_extras(session, labels)
    return [
        label.to_public(points.get(label.id or -1, ()), uncertainty.get(label.id or -1))
        for label in labels
    ]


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


# --- frames that cannot be labelled -----------------------------------------------------------------


def active_marks(session: Session, *, run_id: int, frame: int | None = None) -> list[FrameMark]:
    """The run's active "cannot be labelled" marks (of one frame), in (frame, id) order."""
    query = select(FrameMark).where(
        FrameMark.run_id == run_id, FrameMark.status == FrameMarkStatus.ACTIVE
    )
    if frame is not None:
        query = query.where(FrameMark.frame == frame)
    return list(session.exec(query.order_by(col(FrameMark.frame), col(FrameMark.id))).all())


def mark_unlabelable(
    session: Session, *, run_id: int, frame: int, body: FrameMarkCreate
) -> FrameMark:
    """Mark a kept frame as impossible to label; a second mark by the same annotator replaces
    their first (the old row is withdrawn, kept)."""
    now = utc_now()
    for old in active_marks(session, run_id=run_id, frame=frame):
        if old.annotator == body.annotator:
            old.status = FrameMarkStatus.WITHDRAWN
            old.ended_at = now
            session.add(old)
    session.flush()
    mark = FrameMark(
        run_id=run_id,
        frame=frame,
        annotator=body.annotator,
        reason=body.reason,
        note=body.note,
        created_at=now,
    )
    session.add(mark)
    session.commit()
    session.refresh(mark)
    return mark


def withdraw_marks(
    session: Session, *, run_id: int, frame: int, annotator: str | None = None
) -> list[FrameMark]:
    """Withdraw the active marks of a frame (``annotator``'s only, if given); the rows stay."""
    marks = [
        m
        for m in active_marks(session, run_id=run_id, frame=frame)
        if annotator is None or m.annotator == annotator
    ]
    now = utc_now()
    for mark in marks:
        mark.status = FrameMarkStatus.WITHDRAWN
        mark.ended_at = now
        session.add(mark)
    session.commit()
    return marks


def unlabelable_counts(marks: Sequence[FrameMark]) -> dict:
    """Frames marked (each counted once, by its first mark's reason) and per reason."""
    first: dict[int, str] = {}
    for mark in marks:
        first.setdefault(mark.frame, mark.reason)
    by_reason = {reason: 0 for reason in UNLABELABLE_REASONS}
    for reason in first.values():
        by_reason[reason] += 1
    return {"frames": len(first), "by_reason": by_reason}


CSV_COLUMNS = (
    "id", "frame", "t", "annotator", "version", "x_m", "y_m", "theta_deg", "square_i", "square_j", "identity",
    "residual_mm", "view", "zoom", "crosshair_u", "crosshair_v", "p1_u", "p1_v", "p2_u", "p2_v", "p3_u", "p3_v", "created_at",
)  # fmt: skip
# Assisted labels (empty for labels from before): the expected error, and per point the raw-pixel
# position the label used and whether it is the refined one.
CSV_EXTRA_COLUMNS = (
    "expected_x_mm", "expected_y_mm", "expected_theta_deg",
    "used_p5_u", "used_p5_v", "used_p1_u", "used_p1_v", "used_p2_u", "used_p2_v", "used_p3_u", "used_p3_v",
    "refined_points",
)  # fmt: skip


def labels_csv_lines(
    labels: Sequence[Label],
    points: dict[int, list[LabelPoint]] | None = None,
    uncertainty: dict[int, LabelUncertainty] | None = None,
) -> list[str]:
    """Labels as CSV (header first), metres and degrees like the pose CSV, clicks in raw pixels;
    the assisted columns from ``label_extras``."""
    lines = [",".join(CSV_COLUMNS + CSV_EXTRA_COLUMNS) + "\n"]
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
        values += _csv_extra_values(
            (points or {}).get(label.id or -1, []), (uncertainty or {}).get(label.id or -1)
        )
        lines.append(",".join(values) + "\n")
    return lines


def _csv_extra_values(points: list[LabelPoint], uncertainty: LabelUncertainty | None) -> list[str]:
    expected = (
        ["", "", ""]
        if uncertainty is None
        else [f"{uncertainty.x_mm:.4f}", f"{uncertainty.y_mm:.4f}", f"{uncertainty.theta_deg:.5f}"]
    )
    by_name = {p.point: p for p in points}
    used: list[str] = []
    for name in POINT_NAMES:
        point = by_name.get(name)
        used += ["", ""] if point is None else [f"{v:.4f}" for v in point.used_px]
    refined = " ".join(n for n in POINT_NAMES if n in by_name and by_name[n].used == "refined")
    return [*expected, *used, refined]
