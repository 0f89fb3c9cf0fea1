"""Pose history: pages with time ranges, streamed CSV / TUM exports, and a ROS 2 bag (MCAP).

Rows are read as plain column tuples (``crud.query_pose_rows`` / ``crud.iter_pose_rows``) for the
``PoseQuery`` the request's parameters make, and rendered by ``server.pose_text``: no ORM
object, ``Pose`` or pydantic model per row.  Exports are streamed in batches of
``EXPORT_BATCH_ROWS`` (keyset pagination by frame).  The bag is written with
``groundgazer.rosbag`` into a temporary folder, served, then deleted.
"""

from __future__ import annotations

import shutil
import tempfile
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Annotated

from fastapi import APIRouter, Depends, HTTPException, Request, Response, status
from fastapi.responses import FileResponse, StreamingResponse
from sqlalchemy import Engine
from sqlmodel import Session
from starlette.background import BackgroundTask

from groundgazer.rosbag import bag_storage_file, write_pose_bag
from server import crud
from server.crud import PoseQuery
from server.deps import SessionDep
from server.errors import error_responses, file_responses
from server.models import PosesPublic
from server.params import Offset, RunId, TimeBound, limit_query
from server.pose_text import CSV_HEADER, TUM_HEADER, csv_lines, poses_json, tum_text
from server.routes.runs import get_run_or_404

router = APIRouter(prefix="/api/runs", tags=["poses"])

StartQuery = TimeBound  # first t (seconds), inclusive
EndQuery = TimeBound  # last t (seconds), inclusive


def _query_or_400(**fields) -> PoseQuery:
    try:
        return PoseQuery(**fields)
    except ValueError as exc:
        raise HTTPException(status.HTTP_400_BAD_REQUEST, detail=str(exc)) from None


def pose_page(
    run_id: RunId,
    start: StartQuery = None,
    end: EndQuery = None,
    limit: Annotated[int, limit_query(crud.MAX_POSE_LIMIT, minimum=0)] = 1000,
    offset: Offset = 0,
) -> PoseQuery:
    """The ``PoseQuery`` of a page request (400 for an unusable time range)."""
    return _query_or_400(run_id=run_id, start=start, end=end, limit=limit, offset=offset)


def pose_range(run_id: RunId, start: StartQuery = None, end: EndQuery = None) -> PoseQuery:
    """The ``PoseQuery`` of an export request: a time range, no page."""
    return _query_or_400(run_id=run_id, start=start, end=end)


PageDep = Annotated[PoseQuery, Depends(pose_page)]
RangeDep = Annotated[PoseQuery, Depends(pose_range)]


@router.get("/{run_id}/poses", response_model=PosesPublic, responses=error_responses(400))
def list_poses(run_id: RunId, query: PageDep, session: SessionDep) -> Response:
    """Poses with ``start <= t <= end`` in time order (one per frame, also frames without a pose);
    ``count`` is the number of matching poses in all."""
    get_run_or_404(session, run_id)
    rows, count = crud.query_pose_rows(session, query)
    return Response(poses_json(rows, count), media_type="application/json")


EXPORT_BATCH_ROWS = 5000  # rows per database batch and per streamed chunk


def export_chunks(
    engine: Engine,
    query: PoseQuery,
    *,
    header: str,
    render: Callable[[Sequence[Sequence]], str],
) -> Iterator[str]:
    """``header``, then ``render(batch)`` per batch of column tuples (``crud.iter_pose_rows``).
    Iterated by StreamingResponse in the thread pool, after the handler returned: hence a
    session of its own."""
    yield header
    with Session(engine) as session:
        for rows in crud.iter_pose_rows(session, query, batch=EXPORT_BATCH_ROWS):
            yield render(rows)


@router.get(
    "/{run_id}/poses.csv", response_class=Response, responses=file_responses("text/csv", 400)
)
def export_csv(
    run_id: RunId, query: RangeDep, request: Request, session: SessionDep
) -> StreamingResponse:
    """The run's poses in the groundgazer CSV format (one row per frame), streamed."""
    get_run_or_404(session, run_id)
    return StreamingResponse(
        export_chunks(request.app.state.engine, query, header=CSV_HEADER, render=csv_lines),
        media_type="text/csv",
        headers={"Content-Disposition": f'attachment; filename="run-{run_id}-poses.csv"'},
    )


@router.get(
    "/{run_id}/poses.tum", response_class=Response, responses=file_responses("text/plain", 400)
)
def export_tum(
    run_id: RunId, query: RangeDep, request: Request, session: SessionDep
) -> StreamingResponse:
    """The run's poses as a TUM trajectory (``t x y z qx qy qz qw``; frames with a pose only), streamed."""
    get_run_or_404(session, run_id)
    return StreamingResponse(
        export_chunks(request.app.state.engine, query, header=TUM_HEADER, render=tum_text),
        media_type="text/plain",
        headers={"Content-Disposition": f'attachment; filename="run-{run_id}-poses.tum"'},
    )


@router.get(
    "/{run_id}/poses.mcap",
    response_class=FileResponse,
    responses=file_responses("application/x-mcap", 400),
)
def export_mcap(run_id: RunId, query: RangeDep, session: SessionDep) -> FileResponse:
    """The run's poses as the MCAP file of a ROS 2 bag (rosbag2): ``/groundgazer/pose``
    (PoseStamped, frame ``floor``), ``/groundgazer/pose_with_covariance`` (the sigmas) and
    ``/groundgazer/status`` (DiagnosticArray, every frame), stamped with the pose's t.  Opens in
    Foxglove and ``ros2 bag``; evo reads the rosbag2 folder ``groundgazer export RUN --format
    mcap`` writes around the same file (docs/server.md, "Exports")."""
    get_run_or_404(session, run_id)
    folder = Path(tempfile.mkdtemp(prefix="gg-bag-"))
    try:
        bag = folder / f"run-{run_id}-poses"
        write_pose_bag(crud.iter_poses(session, query), bag)
    except BaseException:
        shutil.rmtree(folder, ignore_errors=True)
        raise
    return FileResponse(
        bag_storage_file(bag),
        media_type="application/x-mcap",
        filename=bag_storage_file(bag).name,
        background=BackgroundTask(shutil.rmtree, folder, ignore_errors=True),
    )
