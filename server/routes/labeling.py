"""The labelling session: the next frame to offer, one frame's facts, click refinement, frames
that cannot be labelled, and view <-> raw pixel conversion for clicks made in other views.

Included in the labels router (``server/routes/labels.py``), prefix ``/api``.  Refinement is
``labeler.refine`` on the kept frame as recorded (raw pixels); its "nothing refinable here"
is a 422 with the reason, so the page keeps the raw click.
"""

from __future__ import annotations

import logging
from typing import Annotated

import numpy as np
from fastapi import APIRouter, HTTPException, Query, Request, status
from pydantic import Field, field_validator
from sqlmodel import Session

from groundgazer.rig import Rig
from groundgazer.views import VIEW_NAMES, ViewMap
from labeler import next_frame
from labeler.refine import POINT_KIND, POINT_KINDS, refine_point
from server.deps import ManagerDep, SessionDep, SettingsDep
from server.errors import error_responses
from server.label_models import (
    FrameMarkCreate,
    active_marks,
    kept_frames,
    label_records,
    list_labels,
    mark_unlabelable,
    public_labels,
    unlabelable_counts,
    withdraw_marks,
)
from server.params import FrameNumber, PixelCoordinate, RequestModel, RunId
from server.routes.label_common import (
    estimate_of,
    frame_image,
    kept_frame_or_404,
    rig_and_floor_or_409,
    unprocessable,
)
from server.routes.runs import get_run_or_404
from server.security import RequireToken

log = logging.getLogger(__name__)

router = APIRouter()

# A new frame opens on the crosshair's neighbourhood: every corner of the square that holds the
# crosshair lies within sqrt(2) squares of it, whatever the heading; 1.6 squares leaves a margin.
FOCUS_RADIUS_SQUARES = 1.6


# --- which frame next -------------------------------------------------------------------------------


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
    run_id: RunId,
    session: SessionDep,
    manager: ManagerDep,
    annotator: Annotated[str, Query(max_length=100)] = "",
    skip: str = "",
):
    """The frame to offer ``annotator`` next (unlabelled frames spread over the run first, then the largest
    disagreements; never a frame marked as impossible to label), with progress counts, the views it can be
    shown in and where its crosshair is expected.  ``frame`` is null when done."""
    get_run_or_404(session, run_id)
    records = label_records(session, run_id=run_id)
    labeled = sorted({r.frame for r in records})
    estimates = {f: p for f in labeled if (p := estimate_of(session, run_id, f)) is not None}
    offer = next_frame(
        kept_frames(session, run_id=run_id),
        records,
        annotator=annotator.strip(),
        skip=_parse_skip(skip),
        unlabelable={mark.frame for mark in active_marks(session, run_id=run_id)},
        estimates=estimates,
    )
    return {
        "run_id": run_id,
        **offer.to_json(),
        **_frame_info(session, manager, run_id, offer.frame),
    }


@router.get("/runs/{run_id}/labeling/frames/{frame}")
def labeling_frame(run_id: RunId, frame: FrameNumber, session: SessionDep, manager: ManagerDep):
    """One kept frame for the labeler: time, image URL, views and sizes, focus, its active labels and marks."""
    get_run_or_404(session, run_id)
    record = kept_frame_or_404(session, run_id, frame)
    return {
        "run_id": run_id,
        "frame": frame,
        "t": record.t,
        **_frame_info(session, manager, run_id, frame),
    }


def view_sizes(rig: Rig) -> dict[str, list[int]]:
    sizes = {}
    for name in VIEW_NAMES:
        if name == "topdown" and rig.topdown is None:
            continue
        sizes[name] = list(ViewMap(name, rig).size)
    return sizes


def focus_boxes(rig: Rig, square_size_m: float) -> dict[str, dict[str, list[float]]]:
    """Per view, ``{"box": [u0, v0, u1, v1], "crosshair": [u, v]}``: the pixel box around the
    expected crosshair that holds its whole square, and the crosshair's expected pixel.

    From the rig alone (the floor disc of FOCUS_RADIUS_SQUARES squares around the robot
    origin, i.e. the crosshair by calibration, through the camera model): never from the
    frame's estimate, which blind mode keeps from the person."""
    if rig.topdown is None:
        return {}
    angles = np.linspace(0.0, 2.0 * np.pi, 48, endpoint=False)
    radius = FOCUS_RADIUS_SQUARES * square_size_m
    disc = np.vstack([[0.0, 0.0], radius * np.stack([np.cos(angles), np.sin(angles)], axis=1)])
    raw = rig.pixels_from_robot(disc)
    if rig.crosshair.expected_px is not None:  # the calibrated crosshair pixel wins
        raw = raw + (np.asarray(rig.crosshair.expected_px) - raw[0])
    boxes = {}
    for name, (width, height) in view_sizes(rig).items():
        points = raw if name == "raw" else ViewMap(name, rig).from_raw(raw)
        points = points[np.all(np.isfinite(points), axis=1)]
        if len(points) < 3:
            continue
        u0, v0 = np.maximum(points.min(axis=0), [-0.5, -0.5])
        u1, v1 = np.minimum(points.max(axis=0), [width - 0.5, height - 0.5])
        center = (
            points[0]
            if np.all(np.isfinite(points[0]))
            else (points.min(axis=0) + points.max(axis=0)) / 2
        )
        boxes[name] = {
            "box": [round(float(v), 2) for v in (u0, v0, u1, v1)],
            "crosshair": [round(float(v), 2) for v in center],
        }
    return boxes


def _frame_info(session: Session, manager, run_id: int, frame: int | None) -> dict:
    if frame is None:
        return {"image_url": None, "views": {}, "focus": {}, "labels": [], "unlabelable": []}
    loaded = manager.rig_and_floor(run_id)
    return {
        "image_url": f"/api/runs/{run_id}/frames/{frame}.jpg",
        "views": {} if loaded is None else view_sizes(loaded[0]),
        "focus": {} if loaded is None else focus_boxes(loaded[0], loaded[1].square_size_m),
        "square_size_m": None if loaded is None else loaded[1].square_size_m,
        "labels": [
            label.model_dump(mode="json")
            for label in public_labels(session, list_labels(session, run_id=run_id, frame=frame))
        ],
        "unlabelable": [m.to_json() for m in active_marks(session, run_id=run_id, frame=frame)],
    }


# --- click refinement -----------------------------------------------------------------------------


class RefineIn(RequestModel):
    """Body of ``POST /api/runs/{id}/frames/{frame}/refine``: ``point`` is ``crosshair`` or
    ``corner`` (or a point's name, P5 / P1 / P2 / P3); ``px`` the click in ``view`` pixels."""

    point: str = Field(max_length=10)
    px: Annotated[list[PixelCoordinate], Field(min_length=2, max_length=2)]
    view: str = Field(default="raw", max_length=20)
    search_px: float | None = Field(default=None, gt=0, le=30)

    @field_validator("point")
    @classmethod
    def _kind(cls, value: str) -> str:
        kind = POINT_KIND.get(value, value)
        if kind not in POINT_KINDS:
            raise ValueError(
                f"point: expected crosshair, corner or one of {', '.join(POINT_KIND)}, got {value!r}"
            )
        return kind


@router.post(
    "/runs/{run_id}/frames/{frame}/refine",
    dependencies=[RequireToken],
    responses=error_responses(404, 409),
)
def refine_click(
    run_id: RunId,
    frame: FrameNumber,
    body: RefineIn,
    request: Request,
    session: SessionDep,
    settings: SettingsDep,
    manager: ManagerDep,
):
    """Refine one click to the feature it meant, in the raw frame: an X-corner's saddle point, or the
    crossing of the two laser lines.  200 with the refined point (raw and in ``view``), the shift and the
    expected error from the fit's residuals; 422 with the reason when there is nothing to refine there."""
    get_run_or_404(session, run_id)
    record = kept_frame_or_404(session, run_id, frame)
    if body.view not in VIEW_NAMES:
        return unprocessable(
            f"view: expected one of {', '.join(VIEW_NAMES)}, got {body.view!r}", "view"
        )
    rig, _ = rig_and_floor_or_409(manager, run_id)
    view_map = None if body.view == "raw" else ViewMap(body.view, rig)
    click = np.asarray(body.px, dtype=np.float64)
    raw = click if view_map is None else view_map.to_raw(click[None])[0]
    if not np.all(np.isfinite(raw)):
        return unprocessable("the click is outside what the camera sees", "px")
    image = frame_image(request, settings, record)
    if image is None:
        raise HTTPException(
            status.HTTP_404_NOT_FOUND, detail=f"frame {frame} of run {run_id}: file missing"
        )
    result = refine_point(image, body.point, raw, rig=rig, search_px=body.search_px)
    if not result.ok:
        return unprocessable(result.reason or "nothing to refine here", "px")
    assert result.refined_px is not None
    refined_view = (
        result.refined_px if view_map is None else view_map.from_raw(result.refined_px[None])[0]
    )
    return {
        **result.to_json(),
        "view": body.view,
        "click_view_px": [float(v) for v in click],
        "refined_view_px": [float(v) for v in refined_view],
    }


# --- frames that cannot be labelled -----------------------------------------------------------------


@router.post(
    "/runs/{run_id}/frames/{frame}/unlabelable",
    status_code=201,
    dependencies=[RequireToken],
    responses=error_responses(404),
)
def mark_frame_unlabelable(
    run_id: RunId, frame: FrameNumber, body: FrameMarkCreate, session: SessionDep
):
    """Mark a kept frame as impossible to label (reason: laser_invisible | blurred | occluded | other):
    no annotator is offered it again; the score counts it.  201 with the mark and the run's count."""
    get_run_or_404(session, run_id)
    kept_frame_or_404(session, run_id, frame)
    if not body.annotator:
        return unprocessable(
            "annotator: give your name (it is remembered in this browser)", "annotator"
        )
    mark = mark_unlabelable(session, run_id=run_id, frame=frame, body=body)
    log.info(
        "run %s frame %s: marked unlabelable (%s) by %s", run_id, frame, mark.reason, mark.annotator
    )
    return {
        "mark": mark.to_json(),
        "counts": unlabelable_counts(active_marks(session, run_id=run_id)),
    }


@router.delete("/runs/{run_id}/frames/{frame}/unlabelable", dependencies=[RequireToken])
def unmark_frame(run_id: RunId, frame: FrameNumber, session: SessionDep):
    """Withdraw a frame's marks (it is offered again); the marks stay in the database as withdrawn."""
    get_run_or_404(session, run_id)
    kept_frame_or_404(session, run_id, frame)
    withdrawn = withdraw_marks(session, run_id=run_id, frame=frame)
    if not withdrawn:
        raise HTTPException(status.HTTP_404_NOT_FOUND, detail=f"frame {frame} has no active mark")
    return {"withdrawn": [m.to_json() for m in withdrawn]}


@router.get("/runs/{run_id}/unlabelable")
def run_unlabelable(run_id: RunId, session: SessionDep):
    """The run's active marks and their counts per reason."""
    get_run_or_404(session, run_id)
    marks = active_marks(session, run_id=run_id)
    return {
        "data": [m.to_json() for m in marks],
        "count": len(marks),
        **unlabelable_counts(marks),
    }


# --- view <-> raw pixels --------------------------------------------------------------------------------


class PointsIn(RequestModel):
    points: Annotated[
        list[Annotated[list[PixelCoordinate], Field(min_length=2, max_length=2)]],
        Field(max_length=10000),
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
def view_to_raw(run_id: RunId, view: str, body: PointsIn, session: SessionDep, manager: ManagerDep):
    """View pixels -> raw-frame pixels (exact, through the run's rig); null where the view shows no camera pixel."""
    return _convert(run_id, view, body, session, manager, to_raw=True)


@router.post("/runs/{run_id}/views/{view}/from-raw", dependencies=[RequireToken])
def view_from_raw(
    run_id: RunId, view: str, body: PointsIn, session: SessionDep, manager: ManagerDep
):
    """Raw-frame pixels -> view pixels (to draw stored clicks over another view)."""
    return _convert(run_id, view, body, session, manager, to_raw=False)
