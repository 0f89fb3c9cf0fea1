"""Labels: submit, edit, delete (with history), list, export, agreement, the next frame to label,
and view <-> raw pixel conversion for clicks made in the undistorted or top-down view.

Geometry lives in ``labeler`` (no HTTP there); this module turns its results
and refusals into HTTP: 201 with the computed pose, 422 with the geometry's
reason (``{"detail": reason, "field": input}``), 404 for an unknown run or a
frame that is not a kept frame of the run, 409 for a stale edit (the body
carries the current label).  State-changing routes need the API token
(``RequireToken``) when one is configured.
"""

from __future__ import annotations

import logging
from typing import Annotated

import numpy as np
from fastapi import APIRouter, Header, HTTPException, Query, status
from fastapi.responses import JSONResponse, StreamingResponse
from pydantic import Field
from sqlmodel import Session, SQLModel

from groundgazer.floor import FloorMap
from groundgazer.geometry import wrap_deg
from groundgazer.poses import Pose
from groundgazer.rig import Rig
from groundgazer.views import VIEW_NAMES, ViewMap
from labeler import (
    LabelRejected,
    agreement,
    click_uncertainty,
    label_jacobian,
    label_pose,
    next_frame,
)
from server import crud
from server.deps import ManagerDep, SessionDep
from server.label_models import (
    Label,
    LabelCreate,
    LabelPublic,
    LabelsPublic,
    LabelStatus,
    VersionConflict,
    delete_label,
    kept_frames,
    label_records,
    labels_csv_lines,
    list_labels,
    save_label,
)
from server.models import FrameRecord, PoseRow
from server.routes.runs import get_run_or_404
from server.security import RequireToken

log = logging.getLogger(__name__)

router = APIRouter(prefix="/api", tags=["labels"])

CLICK_SIGMA_PX = (
    1.0  # the click noise the reported uncertainty assumes (the paper: "pixel accuracy")
)


# --- helpers ----------------------------------------------------------------------------------------


def rig_and_floor_or_409(manager, run_id: int) -> tuple[Rig, FloorMap]:
    loaded = manager.rig_and_floor(run_id)
    if loaded is None:
        raise HTTPException(
            status.HTTP_409_CONFLICT,
            detail=f"run {run_id} has no rig.yaml / floor.yaml in its folder",
        )
    return loaded


def kept_frame_or_404(session: Session, run_id: int, frame: int) -> FrameRecord:
    record = crud.get_frame_record(session, run_id=run_id, frame=frame)
    if record is None:
        raise HTTPException(
            status.HTTP_404_NOT_FOUND,
            detail=f"frame {frame} is not a kept frame of run {run_id}: only kept frames can be labelled "
            f"(GET /api/runs/{run_id}/frames lists them)",
        )
    return record


def estimate_of(session: Session, run_id: int, frame: int) -> Pose | None:
    row = session.get(PoseRow, (run_id, frame))
    return None if row is None else crud.pose_from_row(row)


def parse_if_match(value: str | None) -> int | None:
    """``If-Match: "3"`` (or W/"3", or 3) -> 3; None when absent."""
    if value is None:
        return None
    text = value.strip().removeprefix("W/").strip('"')
    if not text.isdigit():
        raise HTTPException(
            status.HTTP_400_BAD_REQUEST,
            detail=f'If-Match: expected a label version like "3", got {value!r}',
        )
    return int(text)


def rejected(exc: LabelRejected) -> JSONResponse:
    return JSONResponse(
        status_code=status.HTTP_422_UNPROCESSABLE_CONTENT,
        content={"detail": str(exc), "field": exc.field},
    )


def conflict(exc: VersionConflict) -> JSONResponse:
    current = None if exc.current is None else exc.current.to_public().model_dump(mode="json")
    return JSONResponse(
        status_code=status.HTTP_409_CONFLICT, content={"detail": str(exc), "current": current}
    )


def difference(estimate: Pose | None, label: Label) -> dict | None:
    """Estimate minus label (the error the score will count), mm and degrees."""
    if (
        estimate is None
        or estimate.x_m is None
        or estimate.y_m is None
        or estimate.theta_deg is None
    ):
        return None
    dx, dy = (estimate.x_m - label.x_m) * 1000.0, (estimate.y_m - label.y_m) * 1000.0
    return {
        "dx_mm": round(dx, 4),
        "dy_mm": round(dy, 4),
        "distance_mm": round(float(np.hypot(dx, dy)), 4),
        "dtheta_deg": round(float(wrap_deg(estimate.theta_deg - label.theta_deg)), 4),
    }


def view_sizes(rig: Rig) -> dict[str, list[int]]:
    sizes = {}
    for name in VIEW_NAMES:
        if name == "topdown" and rig.topdown is None:
            continue
        sizes[name] = list(ViewMap(name, rig).size)
    return sizes


def _compute(body: LabelCreate, *, rig: Rig, floor: FloorMap, estimate: Pose | None):
    pose = label_pose(
        body.crosshair_px,
        body.corners_px,
        rig=rig,
        floor=floor,
        estimate=estimate,
        square=body.square,
        corners_world_m=body.corners_world_m,
    )
    jacobian = label_jacobian(
        body.crosshair_px,
        body.corners_px,
        rig=rig,
        floor=floor,
        corners_world_m=pose.corners_world_m,
    )
    sx, sy, st = click_uncertainty(jacobian, sigma_px=CLICK_SIGMA_PX)
    uncertainty = {
        "sigma_px": CLICK_SIGMA_PX,
        "x_mm": round(sx, 4),
        "y_mm": round(sy, 4),
        "theta_deg": round(st, 4),
    }
    return pose, uncertainty


def _label_response(
    label: Label, pose, uncertainty: dict, estimate: Pose | None, *, created: bool
) -> JSONResponse:
    content = {
        "label": label.to_public().model_dump(mode="json"),
        "pose": pose.to_json(),
        "uncertainty": uncertainty,
        "estimate": None if estimate is None else estimate.to_json(),
        "difference": difference(estimate, label),
    }
    return JSONResponse(
        status_code=status.HTTP_201_CREATED if created else status.HTTP_200_OK,
        content=content,
        headers={"ETag": f'"{label.version}"', "Location": f"/api/labels/{label.id}"},
    )


def _store(
    session: Session,
    manager,
    *,
    run_id: int,
    record: FrameRecord,
    body: LabelCreate,
    expected: int | None,
    created: bool,
):
    if not body.annotator:
        return JSONResponse(
            status_code=422,
            content={
                "detail": "annotator: give your name (it is remembered in this browser)",
                "field": "annotator",
            },
        )
    if body.view not in VIEW_NAMES:
        return JSONResponse(
            status_code=422,
            content={
                "detail": f"view: expected one of {', '.join(VIEW_NAMES)}, got {body.view!r}",
                "field": "view",
            },
        )
    rig, floor = rig_and_floor_or_409(manager, run_id)
    estimate = estimate_of(session, run_id, record.frame)
    try:
        pose, uncertainty = _compute(body, rig=rig, floor=floor, estimate=estimate)
    except LabelRejected as exc:
        return rejected(exc)
    try:
        label = save_label(
            session, run_id=run_id, frame=record, body=body, pose=pose, expected_version=expected
        )
    except VersionConflict as exc:
        return conflict(exc)
    log.info(
        "run %s frame %s: label %s by %s (v%s)",
        run_id,
        record.frame,
        label.id,
        label.annotator,
        label.version,
    )
    return _label_response(label, pose, uncertainty, estimate, created=created)


# --- labels ---------------------------------------------------------------------------------------


@router.post("/runs/{run_id}/frames/{frame}/labels", status_code=201, dependencies=[RequireToken])
def create_label(
    run_id: int,
    frame: int,
    body: LabelCreate,
    session: SessionDep,
    manager: ManagerDep,
    if_match: Annotated[str | None, Header()] = None,
):
    """Label one kept frame: clicks in raw pixels -> the label pose (201), or the reason it cannot be (422)."""
    get_run_or_404(session, run_id)
    record = kept_frame_or_404(session, run_id, frame)
    expected = (
        body.expected_version if body.expected_version is not None else parse_if_match(if_match)
    )
    return _store(
        session, manager, run_id=run_id, record=record, body=body, expected=expected, created=True
    )


def get_label_or_404(session: Session, label_id: int) -> Label:
    label = session.get(Label, label_id)
    if label is None:
        raise HTTPException(status.HTTP_404_NOT_FOUND, detail=f"label {label_id} not found")
    return label


def require_active(label: Label) -> None:
    if label.status == LabelStatus.SUPERSEDED:
        raise HTTPException(
            status.HTTP_409_CONFLICT,
            detail=f"label {label.id} was replaced by label {label.superseded_by_id}: reload",
        )
    if label.status == LabelStatus.DELETED:
        raise HTTPException(
            status.HTTP_409_CONFLICT, detail=f"label {label.id} was deleted: reload"
        )


@router.get("/labels/{label_id}", response_model=LabelPublic)
def read_label(label_id: int, session: SessionDep):
    return get_label_or_404(session, label_id).to_public()


@router.get("/labels/{label_id}/history", response_model=LabelsPublic)
def label_history(label_id: int, session: SessionDep):
    """Every version of this label's annotator on its frame, oldest first (superseded and deleted too)."""
    label = get_label_or_404(session, label_id)
    rows = list_labels(
        session, run_id=label.run_id, frame=label.frame, annotator=label.annotator, history=True
    )
    return LabelsPublic(data=[r.to_public() for r in rows], count=len(rows))


@router.put("/labels/{label_id}", dependencies=[RequireToken])
def edit_label(
    label_id: int,
    body: LabelCreate,
    session: SessionDep,
    manager: ManagerDep,
    if_match: Annotated[str | None, Header()] = None,
):
    """Replace an active label with new clicks: a new row supersedes it (200); a stale id or version is a 409."""
    label = get_label_or_404(session, label_id)
    require_active(label)
    expected = (
        body.expected_version if body.expected_version is not None else parse_if_match(if_match)
    )
    if expected is not None and expected != label.version:
        raise HTTPException(
            status.HTTP_409_CONFLICT,
            detail=f"label {label.id} is version {label.version}, not {expected}: reload",
        )
    if body.annotator and body.annotator != label.annotator:
        raise HTTPException(
            status.HTTP_403_FORBIDDEN,
            detail=f"label {label.id} is {label.annotator!r}'s: submit your own label instead",
        )
    body = body.model_copy(update={"annotator": label.annotator})
    record = kept_frame_or_404(session, label.run_id, label.frame)
    return _store(
        session,
        manager,
        run_id=label.run_id,
        record=record,
        body=body,
        expected=label.version,
        created=False,
    )


@router.delete("/labels/{label_id}", response_model=LabelPublic, dependencies=[RequireToken])
def remove_label(
    label_id: int, session: SessionDep, if_match: Annotated[str | None, Header()] = None
):
    """Mark a label deleted (it stays in the history); a stale version is a 409."""
    label = get_label_or_404(session, label_id)
    require_active(label)
    expected = parse_if_match(if_match)
    if expected is not None and expected != label.version:
        raise HTTPException(
            status.HTTP_409_CONFLICT,
            detail=f"label {label.id} is version {label.version}, not {expected}: reload",
        )
    try:
        return delete_label(session, label=label).to_public()
    except VersionConflict as exc:
        return conflict(exc)


@router.get("/runs/{run_id}/labels", response_model=LabelsPublic)
def run_labels(
    run_id: int,
    session: SessionDep,
    annotator: str | None = None,
    history: Annotated[bool, Query(description="include superseded and deleted labels")] = False,
):
    get_run_or_404(session, run_id)
    rows = list_labels(session, run_id=run_id, annotator=annotator, history=history)
    return LabelsPublic(data=[r.to_public() for r in rows], count=len(rows))


@router.get("/runs/{run_id}/frames/{frame}/labels", response_model=LabelsPublic)
def frame_labels(run_id: int, frame: int, session: SessionDep, history: bool = False):
    get_run_or_404(session, run_id)
    rows = list_labels(session, run_id=run_id, frame=frame, history=history)
    return LabelsPublic(data=[r.to_public() for r in rows], count=len(rows))


@router.get("/runs/{run_id}/labels.csv")
def run_labels_csv(run_id: int, session: SessionDep, history: bool = False):
    """Active labels (``history=true``: every version) as CSV: metres, degrees, clicks in raw pixels."""
    get_run_or_404(session, run_id)
    lines = labels_csv_lines(list_labels(session, run_id=run_id, history=history))
    return StreamingResponse(
        iter(lines),
        media_type="text/csv",
        headers={"Content-Disposition": f'attachment; filename="run{run_id}-labels.csv"'},
    )


@router.get("/runs/{run_id}/agreement")
def run_agreement(
    run_id: int, session: SessionDep, worst: Annotated[int, Query(ge=0, le=10000)] = 50
):
    """Agreement between annotators: pairwise differences (mean, 95th, max) and the frames that differ most."""
    get_run_or_404(session, run_id)
    return {
        "run_id": run_id,
        **agreement(label_records(session, run_id=run_id)).to_json(worst=worst),
    }


# --- labeling session ---------------------------------------------------------------------------------


def _parse_skip(skip: str) -> set[int]:
    try:
        return {int(part) for part in skip.split(",") if part.strip()}
    except ValueError:
        raise HTTPException(
            status.HTTP_422_UNPROCESSABLE_CONTENT,
            detail=f"skip: expected frame numbers separated by commas, got {skip!r}",
        ) from None


@router.get("/runs/{run_id}/labeling/next")
def labeling_next(
    run_id: int,
    session: SessionDep,
    manager: ManagerDep,
    annotator: Annotated[str, Query(max_length=100)] = "",
    skip: str = "",
):
    """The frame to offer ``annotator`` next (unlabelled frames spread over the run first, then the largest
    disagreements), with progress counts and the views it can be shown in.  ``frame`` is null when done."""
    get_run_or_404(session, run_id)
    records = label_records(session, run_id=run_id)
    labeled = sorted({r.frame for r in records})
    estimates = {f: p for f in labeled if (p := estimate_of(session, run_id, f)) is not None}
    offer = next_frame(
        kept_frames(session, run_id=run_id),
        records,
        annotator=annotator.strip(),
        skip=_parse_skip(skip),
        estimates=estimates,
    )
    return {
        "run_id": run_id,
        **offer.to_json(),
        **_frame_info(session, manager, run_id, offer.frame),
    }


@router.get("/runs/{run_id}/labeling/frames/{frame}")
def labeling_frame(run_id: int, frame: int, session: SessionDep, manager: ManagerDep):
    """One kept frame for the labeler: time, image URL, views and sizes, its active labels."""
    get_run_or_404(session, run_id)
    record = kept_frame_or_404(session, run_id, frame)
    return {
        "run_id": run_id,
        "frame": frame,
        "t": record.t,
        **_frame_info(session, manager, run_id, frame),
    }


def _frame_info(session: Session, manager, run_id: int, frame: int | None) -> dict:
    if frame is None:
        return {"image_url": None, "views": {}, "labels": []}
    loaded = manager.rig_and_floor(run_id)
    return {
        "image_url": f"/api/runs/{run_id}/frames/{frame}.jpg",
        "views": {} if loaded is None else view_sizes(loaded[0]),
        "square_size_m": None if loaded is None else loaded[1].square_size_m,
        "labels": [
            r.to_public().model_dump(mode="json")
            for r in list_labels(session, run_id=run_id, frame=frame)
        ],
    }


# --- view <-> raw pixels --------------------------------------------------------------------------------


class PointsIn(SQLModel):
    points: Annotated[
        list[Annotated[list[float], Field(min_length=2, max_length=2)]], Field(max_length=10000)
    ]


def _convert(
    run_id: int, view: str, body: PointsIn, session: Session, manager, *, to_raw: bool
) -> dict:
    get_run_or_404(session, run_id)
    if view not in VIEW_NAMES:
        raise HTTPException(
            status.HTTP_404_NOT_FOUND,
            detail=f"view {view!r}: expected one of {', '.join(VIEW_NAMES)}",
        )
    rig, _ = rig_and_floor_or_409(manager, run_id)
    try:
        view_map = ViewMap(view, rig)
    except Exception as exc:  # a rig without a top-down section has no topdown view
        raise HTTPException(status.HTTP_409_CONFLICT, detail=str(exc)) from None
    points = np.asarray(body.points, dtype=np.float64).reshape(-1, 2)
    mapped = view_map.to_raw(points) if to_raw else view_map.from_raw(points)
    return {
        "view": view,
        "points": [
            [float(u), float(v)] if np.all(np.isfinite([u, v])) else None for u, v in mapped
        ],
    }


@router.post("/runs/{run_id}/views/{view}/to-raw", dependencies=[RequireToken])
def view_to_raw(run_id: int, view: str, body: PointsIn, session: SessionDep, manager: ManagerDep):
    """View pixels -> raw-frame pixels (exact, through the run's rig); null where the view shows no camera pixel."""
    return _convert(run_id, view, body, session, manager, to_raw=True)


@router.post("/runs/{run_id}/views/{view}/from-raw", dependencies=[RequireToken])
def view_from_raw(run_id: int, view: str, body: PointsIn, session: SessionDep, manager: ManagerDep):
    """Raw-frame pixels -> view pixels (to draw stored clicks over another view)."""
    return _convert(run_id, view, body, session, manager, to_raw=False)
