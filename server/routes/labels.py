"""Labels: submit, edit, delete (with history), list, export, agreement.  The labelling session
(next frame, click refinement, unlabelable frames, view conversion) is ``server/routes/labeling.py``,
included here.

Geometry lives in ``labeler`` (no HTTP there); this module turns its results
and refusals into HTTP: 201 with the computed pose, 422 with the geometry's
reason (``{"detail": reason, "field": input}``), 404 for an unknown run or a
frame that is not a kept frame of the run, 409 for a stale edit (the body
carries the current label).  State-changing routes need the API token
(``RequireToken``) when one is configured.

Assisted labels (the body's ``points``): every click is refined in the raw
frame (``labeler.refine``); a point whose placement says ``use: refined`` enters
the geometry refined, the others as clicked.  Both, with the zoom and view of
each point, are stored (``label_point``), and the label's expected error from
the refinement's residuals (``label_uncertainty``) is reported beside the
1 px figure.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Annotated

import numpy as np
from fastapi import APIRouter, Header, HTTPException, Query, Request, status
from fastapi.responses import Response, StreamingResponse
from sqlmodel import Session

from groundgazer.floor import FloorMap
from groundgazer.geometry import wrap_deg
from groundgazer.poses import Pose
from groundgazer.rig import Rig
from groundgazer.views import VIEW_NAMES
from labeler import (
    LabelRejected,
    agreement,
    click_uncertainty,
    label_jacobian,
    label_pose,
)
from labeler.geometry import POINT_NAMES, LabelPose
from labeler.label import propagate_uncertainty
from labeler.refine import POINT_KIND, Refinement, refine_point
from server.deps import ManagerDep, SessionDep, SettingsDep
from server.errors import SafeJSONResponse as JSONResponse  # non-finite floats -> null, never a 500
from server.errors import error_responses, file_responses
from server.label_models import (
    Label,
    LabelCreate,
    LabelPoint,
    LabelPublic,
    LabelsPublic,
    LabelStatus,
    LabelUncertainty,
    PointPlacement,
    VersionConflict,
    delete_label,
    label_extras,
    label_records,
    labels_csv_lines,
    list_labels,
    public_labels,
    save_label,
)
from server.models import FrameRecord
from server.ownership import AnnotatorQuery, require_label_owner
from server.params import FrameNumber, LabelId, RunId
from server.routes import labeling
from server.routes.label_common import (
    estimate_of,
    frame_image,
    kept_frame_or_404,
    parse_if_match,
    rejected,
    rig_and_floor_or_409,
    unprocessable,
)
from server.routes.runs import get_run_or_404
from server.security import RequireToken
from server.settings import Settings

log = logging.getLogger(__name__)

router = APIRouter(prefix="/api", tags=["labels"])
router.include_router(labeling.router)

CLICK_SIGMA_PX = (
    1.0  # the click noise the reported uncertainty assumes (the paper: "pixel accuracy")
)


# --- helpers ----------------------------------------------------------------------------------------


def public(session: Session, label: Label) -> LabelPublic:
    return public_labels(session, [label])[0]


def conflict(session: Session, exc: VersionConflict) -> JSONResponse:
    current = None if exc.current is None else public(session, exc.current).model_dump(mode="json")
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


@dataclass(frozen=True)
class Computed:
    """A label's pose from the points it uses, with its points' rows and both error figures."""

    pose: LabelPose
    points: list[LabelPoint]
    uncertainty: LabelUncertainty

    def response_points(self) -> list[dict]:
        return [point.to_json() for point in self.points]


def _placements(body: LabelCreate) -> list[PointPlacement]:
    if body.points is not None:
        return list(body.points)
    return [PointPlacement(use="click", zoom=body.zoom, view=body.view)] * 4


def _refinements(
    body: LabelCreate, clicks: np.ndarray, image: np.ndarray | None, rig: Rig
) -> list[Refinement | None]:
    """Each click refined in the raw frame (None for a label without ``points``: the page from
    before assisted labelling, or a script)."""
    if body.points is None:
        return [None] * 4
    results: list[Refinement | None] = []
    for name, click in zip(POINT_NAMES, clicks, strict=True):
        if image is None:
            results.append(None)
        else:
            results.append(refine_point(image, POINT_KIND[name], click, rig=rig))
    return results


def _compute(
    body: LabelCreate,
    *,
    rig: Rig,
    floor: FloorMap,
    estimate: Pose | None,
    image: np.ndarray | None,
) -> Computed:
    """The label from the points it uses; raises LabelRejected (the geometry's reason, or a point
    that should use its refined position but has none)."""
    clicks = np.vstack([np.asarray(body.crosshair_px)[None], np.asarray(body.corners_px)])
    placements = _placements(body)
    refinements = _refinements(body, clicks, image, rig)
    used = clicks.copy()
    covariances = []
    rows = []
    for k, (name, placement, refined) in enumerate(
        zip(POINT_NAMES, placements, refinements, strict=True)
    ):
        where = "crosshair_px" if name == "P5" else "corners_px"
        if placement.use == "refined":
            if refined is None or not refined.ok:
                reason = "the frame's image is missing" if refined is None else refined.reason
                raise LabelRejected(
                    f"{name} cannot be refined: {reason}; place it again, or keep the raw click (K)",
                    field=where,
                )
            assert refined.refined_px is not None and refined.covariance_px2 is not None
            used[k] = refined.refined_px
            covariances.append(refined.covariance_px2)
        else:
            covariances.append(np.eye(2) * CLICK_SIGMA_PX**2)
        if body.points is not None:
            rows.append(_point_row(name, clicks[k], placement, refined, body.view))
    pose = label_pose(
        used[0],
        used[1:],
        rig=rig,
        floor=floor,
        estimate=estimate,
        square=body.square,
        corners_world_m=body.corners_world_m,
    )
    jacobian = label_jacobian(
        used[0], used[1:], rig=rig, floor=floor, corners_world_m=pose.corners_world_m
    )
    click_x, click_y, click_theta = click_uncertainty(jacobian, sigma_px=CLICK_SIGMA_PX)
    x_mm, y_mm, theta_deg = propagate_uncertainty(jacobian, covariances)
    uncertainty = LabelUncertainty(
        label_id=0,
        run_id=0,
        x_mm=x_mm,
        y_mm=y_mm,
        theta_deg=theta_deg,
        click_sigma_px=CLICK_SIGMA_PX,
        click_x_mm=click_x,
        click_y_mm=click_y,
        click_theta_deg=click_theta,
    )
    return Computed(pose, rows, uncertainty)


def _point_row(
    name: str, click: np.ndarray, placement: PointPlacement, refined: Refinement | None, view: str
) -> LabelPoint:
    ok = refined is not None and refined.ok
    cov = refined.covariance_px2 if ok and refined is not None else None
    return LabelPoint(
        label_id=0,
        run_id=0,
        point=name,
        kind=POINT_KIND[name],
        click_u=float(click[0]),
        click_v=float(click[1]),
        refined_u=None
        if not ok or refined is None or refined.refined_px is None
        else float(refined.refined_px[0]),
        refined_v=None
        if not ok or refined is None or refined.refined_px is None
        else float(refined.refined_px[1]),
        cov_uu=None if cov is None else float(cov[0, 0]),
        cov_uv=None if cov is None else float(cov[0, 1]),
        cov_vv=None if cov is None else float(cov[1, 1]),
        residual_px=None if not ok or refined is None else refined.residual_px,
        refine_reason=None
        if ok
        else ("the frame's image is missing" if refined is None else refined.reason),
        used=placement.use,
        zoom=placement.zoom,
        view=placement.view or view,
    )


def _uncertainty_json(uncertainty: LabelUncertainty) -> tuple[dict, dict]:
    """(the 1 px figure as before, the expected error of the label as stored)."""
    click = {
        "sigma_px": uncertainty.click_sigma_px,
        "x_mm": round(uncertainty.click_x_mm or 0.0, 4),
        "y_mm": round(uncertainty.click_y_mm or 0.0, 4),
        "theta_deg": round(uncertainty.click_theta_deg or 0.0, 4),
    }
    expected = {
        "x_mm": round(uncertainty.x_mm, 4),
        "y_mm": round(uncertainty.y_mm, 4),
        "theta_deg": round(uncertainty.theta_deg, 5),
        "basis": "refined points: their fits' residuals; clicked points: "
        f"{uncertainty.click_sigma_px:g} px",
    }
    return click, expected


def _label_response(
    session: Session, label: Label, computed: Computed, estimate: Pose | None, *, created: bool
) -> JSONResponse:
    click, expected = _uncertainty_json(computed.uncertainty)
    content = {
        "label": public(session, label).model_dump(mode="json"),
        "pose": computed.pose.to_json(),
        "uncertainty": click,
        "expected": expected,
        "points": computed.response_points(),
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
    request: Request,
    settings: Settings,
    *,
    run_id: int,
    record: FrameRecord,
    body: LabelCreate,
    expected: int | None,
    created: bool,
):
    if not body.annotator:
        return unprocessable(
            "annotator: give your name (it is remembered in this browser)", "annotator"
        )
    for view in [body.view, *(p.view for p in body.points or () if p.view is not None)]:
        if view not in VIEW_NAMES:
            return unprocessable(
                f"view: expected one of {', '.join(VIEW_NAMES)}, got {view!r}", "view"
            )
    rig, floor = rig_and_floor_or_409(manager, run_id)
    estimate = estimate_of(session, run_id, record.frame)
    image = frame_image(request, settings, record) if body.points is not None else None
    try:
        computed = _compute(body, rig=rig, floor=floor, estimate=estimate, image=image)
    except LabelRejected as exc:
        return rejected(exc)
    try:
        label = save_label(
            session,
            run_id=run_id,
            frame=record,
            body=body,
            pose=computed.pose,
            expected_version=expected,
            points=computed.points,
            uncertainty=computed.uncertainty,
        )
    except VersionConflict as exc:
        return conflict(session, exc)
    log.info(
        "run %s frame %s: label %s by %s (v%s)",
        run_id,
        record.frame,
        label.id,
        label.annotator,
        label.version,
    )
    return _label_response(session, label, computed, estimate, created=created)


# --- labels ---------------------------------------------------------------------------------------


@router.post(
    "/runs/{run_id}/frames/{frame}/labels",
    status_code=201,
    dependencies=[RequireToken],
    responses=error_responses(400, 409),
)
def create_label(
    run_id: RunId,
    frame: FrameNumber,
    body: LabelCreate,
    request: Request,
    session: SessionDep,
    settings: SettingsDep,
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
        session,
        manager,
        request,
        settings,
        run_id=run_id,
        record=record,
        body=body,
        expected=expected,
        created=True,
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
def read_label(label_id: LabelId, session: SessionDep):
    return public(session, get_label_or_404(session, label_id))


@router.get("/labels/{label_id}/history", response_model=LabelsPublic)
def label_history(label_id: LabelId, session: SessionDep):
    """Every version of this label's annotator on its frame, oldest first (superseded and deleted too)."""
    label = get_label_or_404(session, label_id)
    rows = list_labels(
        session, run_id=label.run_id, frame=label.frame, annotator=label.annotator, history=True
    )
    return LabelsPublic(data=public_labels(session, rows), count=len(rows))


@router.put(
    "/labels/{label_id}", dependencies=[RequireToken], responses=error_responses(400, 403, 409)
)
def edit_label(
    label_id: LabelId,
    body: LabelCreate,
    request: Request,
    session: SessionDep,
    settings: SettingsDep,
    manager: ManagerDep,
    if_match: Annotated[str | None, Header()] = None,
):
    """Replace an active label with new clicks: a new row supersedes it (200); only its annotator
    may (``annotator`` in the body, 403 otherwise); a stale id or version is a 409."""
    label = get_label_or_404(session, label_id)
    require_label_owner(label, body.annotator)
    require_active(label)
    expected = (
        body.expected_version if body.expected_version is not None else parse_if_match(if_match)
    )
    if expected is not None and expected != label.version:
        raise HTTPException(
            status.HTTP_409_CONFLICT,
            detail=f"label {label.id} is version {label.version}, not {expected}: reload",
        )
    record = kept_frame_or_404(session, label.run_id, label.frame)
    return _store(
        session,
        manager,
        request,
        settings,
        run_id=label.run_id,
        record=record,
        body=body,
        expected=label.version,
        created=False,
    )


@router.delete(
    "/labels/{label_id}",
    response_model=LabelPublic,
    dependencies=[RequireToken],
    responses=error_responses(400, 403, 409),
)
def remove_label(
    label_id: LabelId,
    annotator: AnnotatorQuery,
    session: SessionDep,
    if_match: Annotated[str | None, Header()] = None,
):
    """Mark a label deleted (it stays in the history); only its annotator may (``?annotator=``,
    403 otherwise); a stale version is a 409."""
    label = get_label_or_404(session, label_id)
    require_label_owner(label, annotator)
    require_active(label)
    expected = parse_if_match(if_match)
    if expected is not None and expected != label.version:
        raise HTTPException(
            status.HTTP_409_CONFLICT,
            detail=f"label {label.id} is version {label.version}, not {expected}: reload",
        )
    try:
        return public(session, delete_label(session, label=label))
    except VersionConflict as exc:
        return conflict(session, exc)


@router.get("/runs/{run_id}/labels", response_model=LabelsPublic)
def run_labels(
    run_id: RunId,
    session: SessionDep,
    annotator: str | None = None,
    history: Annotated[bool, Query(description="include superseded and deleted labels")] = False,
):
    get_run_or_404(session, run_id)
    rows = list_labels(session, run_id=run_id, annotator=annotator, history=history)
    return LabelsPublic(data=public_labels(session, rows), count=len(rows))


@router.get("/runs/{run_id}/frames/{frame}/labels", response_model=LabelsPublic)
def frame_labels(run_id: RunId, frame: FrameNumber, session: SessionDep, history: bool = False):
    get_run_or_404(session, run_id)
    rows = list_labels(session, run_id=run_id, frame=frame, history=history)
    return LabelsPublic(data=public_labels(session, rows), count=len(rows))


@router.get(
    "/runs/{run_id}/labels.csv", response_class=Response, responses=file_responses("text/csv")
)
def run_labels_csv(run_id: RunId, session: SessionDep, history: bool = False):
    """Active labels (``history=true``: every version) as CSV: metres, degrees, clicks in raw pixels."""
    get_run_or_404(session, run_id)
    labels = list_labels(session, run_id=run_id, history=history)
    lines = labels_csv_lines(labels, *label_extras(session, labels))
    return StreamingResponse(
        iter(lines),
        media_type="text/csv",
        headers={"Content-Disposition": f'attachment; filename="run{run_id}-labels.csv"'},
    )


@router.get("/runs/{run_id}/agreement")
def run_agreement(
    run_id: RunId, session: SessionDep, worst: Annotated[int, Query(ge=0, le=10000)] = 50
):
    """Agreement between annotators: pairwise differences (mean, 95th, max) and the frames that differ most."""
    get_run_or_404(session, run_id)
    return {
        "run_id": run_id,
        **agreement(label_records(session, run_id=run_id)).to_json(worst=worst),
    }
