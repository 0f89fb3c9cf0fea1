"""Pose history: pages with time ranges, and streamed CSV / TUM exports."""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Iterator
from typing import Annotated

from fastapi import APIRouter, HTTPException, Query, Request, status
from fastapi.responses import JSONResponse, StreamingResponse
from sqlmodel import Session

from groundgazer.poses import CSV_COLUMNS, tum_lines
from server import crud
from server.deps import SessionDep
from server.models import PosesPublic
from server.routes.runs import get_run_or_404

router = APIRouter(prefix="/api/runs", tags=["poses"])

StartQuery = Annotated[float | None, Query(description="first t (seconds), inclusive")]
EndQuery = Annotated[float | None, Query(description="last t (seconds), inclusive")]


def check_range(start: float | None, end: float | None) -> None:
    for name, value in (("start", start), ("end", end)):
        if value is not None and not math.isfinite(value):
            raise HTTPException(
                status.HTTP_400_BAD_REQUEST, detail=f"{name}: must be a finite number of seconds"
            )
    if start is not None and end is not None and start > end:
        raise HTTPException(
            status.HTTP_400_BAD_REQUEST, detail=f"start ({start}) is after end ({end})"
        )


@router.get("/{run_id}/poses", response_model=PosesPublic)
def list_poses(
    run_id: int,
    session: SessionDep,
    start: StartQuery = None,
    end: EndQuery = None,
    limit: Annotated[int, Query(ge=0, le=crud.MAX_POSE_LIMIT)] = 1000,
    offset: Annotated[int, Query(ge=0)] = 0,
) -> JSONResponse:
    """Poses with ``start <= t <= end`` in time order (one per frame, also frames without a pose);
    ``count`` is the number of matching poses in all."""
    check_range(start, end)
    get_run_or_404(session, run_id)
    rows, count = crud.query_pose_dicts(
        session, run_id=run_id, start=start, end=end, limit=limit, offset=offset
    )
    # The rows already have the documented shape: skip re-validating up to 100 000 of them.
    return JSONResponse({"data": rows, "count": count})


def _stream(request: Request, run_id: int, start, end, render) -> Iterator[str]:
    engine = request.app.state.engine
    with Session(engine) as session:
        yield from render(crud.iter_poses(session, run_id=run_id, start=start, end=end))


def _csv_chunks(poses, *, rows_per_chunk: int = 2000) -> Iterator[str]:
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=list(CSV_COLUMNS), lineterminator="\n")
    writer.writeheader()
    for n, pose in enumerate(poses, start=1):
        writer.writerow(pose.to_row())
        if n % rows_per_chunk == 0:
            yield buffer.getvalue()
            buffer.seek(0)
            buffer.truncate()
    yield buffer.getvalue()


def _tum_chunks(poses, *, lines_per_chunk: int = 2000) -> Iterator[str]:
    lines = ["# timestamp x y z qx qy qz qw\n"]
    for line in tum_lines(poses):
        lines.append(line)
        if len(lines) >= lines_per_chunk:
            yield "".join(lines)
            lines = []
    yield "".join(lines)


@router.get("/{run_id}/poses.csv")
def export_csv(
    run_id: int,
    request: Request,
    session: SessionDep,
    start: StartQuery = None,
    end: EndQuery = None,
) -> StreamingResponse:
    """The run's poses in the groundgazer CSV format (one row per frame), streamed."""
    check_range(start, end)
    get_run_or_404(session, run_id)
    return StreamingResponse(
        _stream(request, run_id, start, end, _csv_chunks),
        media_type="text/csv",
        headers={"Content-Disposition": f'attachment; filename="run-{run_id}-poses.csv"'},
    )


@router.get("/{run_id}/poses.tum")
def export_tum(
    run_id: int,
    request: Request,
    session: SessionDep,
    start: StartQuery = None,
    end: EndQuery = None,
) -> StreamingResponse:
    """The run's poses as a TUM trajectory (``t x y z qx qy qz qw``; frames with a pose only), streamed."""
    check_range(start, end)
    get_run_or_404(session, run_id)
    return StreamingResponse(
        _stream(request, run_id, start, end, _tum_chunks),
        media_type="text/plain",
        headers={"Content-Disposition": f'attachment; filename="run-{run_id}-poses.tum"'},
    )
