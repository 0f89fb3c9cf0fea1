"""Pose history: pages with time ranges, and streamed CSV / TUM exports.

Rows are read as plain column tuples (``crud.query_pose_rows`` / ``crud.iter_pose_rows``) and
turned into JSON / CSV / TUM text directly: no ORM object, ``Pose`` or pydantic model per row.
Exports are streamed in batches of ``EXPORT_BATCH_ROWS`` (keyset pagination by frame).
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Iterator, Sequence
from typing import Annotated

from fastapi import APIRouter, HTTPException, Query, Request, Response, status
from fastapi.responses import StreamingResponse
from sqlalchemy import Engine
from sqlmodel import Session

from groundgazer.poses import CSV_COLUMNS, PoseStatus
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
) -> Response:
    """Poses with ``start <= t <= end`` in time order (one per frame, also frames without a pose);
    ``count`` is the number of matching poses in all."""
    check_range(start, end)
    get_run_or_404(session, run_id)
    rows, count = crud.query_pose_rows(
        session, run_id=run_id, start=start, end=end, limit=limit, offset=offset
    )
    return Response(poses_json(rows, count), media_type="application/json")


_STATUS_JSON = {str(s): json.dumps(str(s)) for s in PoseStatus}


def poses_json(rows: Sequence[Sequence], count: int) -> str:
    """The ``PosesPublic`` JSON text ``{"data": [pose...], "count": count}`` of column tuples in
    ``crud.POSE_FIELDS`` order: byte for byte what ``json.dumps`` (compact separators) writes for
    the dicts, about 1.5x as fast (no dict per row; floats as ``repr``, as ``json`` does).

    A non-finite number (SQLite keeps inf; NaN is stored as NULL) would come out as bare
    inf / nan, which is not JSON: then ``json.dumps`` refuses the page with a ValueError, as
    JSONResponse always did.
    """
    status_json = _STATUS_JSON
    parts = []
    for frame, t, x_m, y_m, theta_deg, status_, anchored, square_i, square_j in rows:
        parts.append(
            f'{{"frame":{frame},"t":{t!r},'
            f'"x_m":{"null" if x_m is None else repr(x_m)},'
            f'"y_m":{"null" if y_m is None else repr(y_m)},'
            f'"theta_deg":{"null" if theta_deg is None else repr(theta_deg)},'
            f'"status":{status_json.get(status_) or json.dumps(status_)},'
            f'"anchored":{"true" if anchored else "false"},'
            f'"square_i":{"null" if square_i is None else square_i},'
            f'"square_j":{"null" if square_j is None else square_j}}}'
        )
    text = f'{{"data":[{",".join(parts)}],"count":{count}}}'
    if "inf" in text or "nan" in text:  # a non-finite float (or an odd status): json.dumps decides
        data = [dict(zip(crud.POSE_FIELDS, row, strict=True)) for row in rows]
        text = json.dumps({"data": data, "count": count}, allow_nan=False, separators=(",", ":"))
    return text


EXPORT_BATCH_ROWS = 5000  # rows per database batch and per streamed chunk
CSV_HEADER = ",".join(CSV_COLUMNS) + "\n"
TUM_HEADER = "# timestamp x y z qx qy qz qw\n"


def export_chunks(
    engine: Engine,
    run_id: int,
    start: float | None,
    end: float | None,
    *,
    header: str,
    render: Callable[[Sequence[Sequence]], str],
) -> Iterator[str]:
    """``header``, then ``render(batch)`` per batch of column tuples (``crud.POSE_FIELDS`` order).
    Iterated by StreamingResponse in the thread pool, after the handler returned: hence a
    session of its own."""
    yield header
    with Session(engine) as session:
        for rows in crud.iter_pose_rows(
            session, run_id=run_id, start=start, end=end, batch=EXPORT_BATCH_ROWS
        ):
            yield render(rows)


def csv_lines(rows: Sequence[Sequence]) -> str:
    """Pose CSV lines ("\\n" line ends) of column tuples in ``crud.POSE_FIELDS`` order, formatted
    as ``groundgazer.poses.Pose.to_row``: empty cells for NULL values and for non-finite numbers."""
    lines = []
    for frame, t, x_m, y_m, theta_deg, status_, anchored, square_i, square_j in rows:
        no_square = square_i is None or square_j is None
        lines.append(
            f"{frame},{t:.6f},{'' if x_m is None else format(x_m, '.7f')},"
            f"{'' if y_m is None else format(y_m, '.7f')},"
            f"{'' if theta_deg is None else format(theta_deg, '.5f')},"
            f"{status_},{'1' if anchored else '0'},"
            f"{'' if no_square else square_i},{'' if no_square else square_j}\n"
        )
    text = "".join(lines)
    if "inf" in text or "nan" in text:  # rare: a non-finite number, whose cell Pose.to_row empties
        text = "".join(
            ",".join(crud.pose_from_values(row).to_row().values()) + "\n" for row in rows
        )
    return text


def tum_text(rows: Sequence[Sequence]) -> str:
    """TUM lines (``groundgazer.poses.tum_lines`` formatting) of column tuples in
    ``crud.POSE_FIELDS`` order; rows without x, y and theta have no line."""
    sin, cos, radians = math.sin, math.cos, math.radians
    lines = []
    for _frame, t, x_m, y_m, theta_deg, *_ in rows:
        if x_m is None or y_m is None or theta_deg is None:
            continue
        half = radians(theta_deg or 0.0) / 2  # as tum_lines: -0.0 gives qz = +0
        lines.append(f"{t:.6f} {x_m:.7f} {y_m:.7f} 0 0 0 {sin(half):.9f} {cos(half):.9f}\n")
    return "".join(lines)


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
        export_chunks(
            request.app.state.engine, run_id, start, end, header=CSV_HEADER, render=csv_lines
        ),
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
        export_chunks(
            request.app.state.engine, run_id, start, end, header=TUM_HEADER, render=tum_text
        ),
        media_type="text/plain",
        headers={"Content-Disposition": f'attachment; filename="run-{run_id}-poses.tum"'},
    )
