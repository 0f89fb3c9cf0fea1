"""Runs: list, start, inspect, stop, delete; live stats and events."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Body, HTTPException, Query, Response, status

from server import crud
from server.deps import ManagerDep, SessionDep
from server.errors import error_responses
from server.models import (
    LiveStats,
    Run,
    RunCreate,
    RunEventPublic,
    RunEventsPublic,
    RunPublic,
    RunsPublic,
    RunStatus,
)
from server.params import Offset, RunId, limit_query
from server.recorder import NOT_STORED
from server.runner import RunLimitReached, RunManager
from server.security import RequireToken

router = APIRouter(prefix="/api/runs", tags=["runs"])


def run_public(run: Run, manager: RunManager, *, not_stored: int = 0) -> RunPublic:
    """The stored run, with live counts and stats while it is active in this server."""
    public = RunPublic.model_validate(run, from_attributes=True)
    public.not_stored = not_stored
    active = manager.active(public.id)
    if active is not None:
        for key, value in active.counts().items():
            setattr(public, key, value)
        live = manager.stats(public.id)
        if live is not None:
            public.dropped = live.dropped  # one reading, so the two never disagree mid-run
        public.live = live
    return public


def get_run_or_404(session, run_id: int) -> Run:
    run = crud.get_run(session, run_id=run_id)
    if run is None:
        raise HTTPException(status.HTTP_404_NOT_FOUND, detail=f"no run {run_id}")
    return run


@router.get("", response_model=RunsPublic)
def list_runs(
    session: SessionDep,
    manager: ManagerDep,
    status_: Annotated[RunStatus | None, Query(alias="status")] = None,
    limit: Annotated[int, limit_query(1000)] = 100,
    offset: Offset = 0,
) -> RunsPublic:
    """Runs, newest first."""
    runs, count = crud.list_runs(session, status=status_, limit=limit, offset=offset)
    lost = not_stored_counts(session, [run.id for run in runs if run.id is not None])
    return RunsPublic(
        data=[run_public(run, manager, not_stored=lost.get(run.id or 0, 0)) for run in runs],
        count=count,
    )


def not_stored_counts(session, run_ids: list[int]) -> dict[int, int]:
    """Rows each run could not store (its ``not_stored`` events)."""
    return crud.count_events(session, run_ids=run_ids, kind=NOT_STORED)


@router.post(
    "",
    response_model=RunPublic,
    status_code=status.HTTP_201_CREATED,
    dependencies=[RequireToken],
    responses=error_responses(400, 429),
)
def start_run(
    request: Annotated[
        RunCreate,
        Body(
            openapi_examples={
                "sim": {"summary": "a simulated drive", "value": {"source": "sim"}},
                "folder": {
                    "summary": "an image folder",
                    "value": {
                        "source": "/data/drive1",
                        "rig": "/data/rig.yaml",
                        "floor": "/data/floor.yaml",
                    },
                },
            }
        ),
    ],
    manager: ManagerDep,
) -> RunPublic:
    """Start a run on ``source`` (sim | sim:PRESET | camera:N | push | video file | image folder).
    400 with the reason when the source, rig or floor cannot be used; 429 when
    ``GG_MAX_ACTIVE_RUNS`` runs are active."""
    try:
        run = manager.start_run(request)
    except RunLimitReached as exc:
        raise HTTPException(
            status.HTTP_429_TOO_MANY_REQUESTS, detail=str(exc), headers={"Retry-After": "10"}
        ) from None
    return run_public(run, manager)


@router.get("/{run_id}", response_model=RunPublic)
def get_run(run_id: RunId, session: SessionDep, manager: ManagerDep) -> RunPublic:
    """One run; ``live`` holds frames/s, localizer latency and drops while it runs."""
    run = get_run_or_404(session, run_id)
    return run_public(run, manager, not_stored=not_stored_counts(session, [run_id]).get(run_id, 0))


@router.get("/{run_id}/stats", response_model=LiveStats)
def get_stats(run_id: RunId, session: SessionDep, manager: ManagerDep) -> LiveStats:
    """Live stats of an active run (404 when it is not running here)."""
    get_run_or_404(session, run_id)
    stats = manager.stats(run_id)
    if stats is None:
        raise HTTPException(status.HTTP_404_NOT_FOUND, detail=f"run {run_id} is not running")
    return stats


@router.post("/{run_id}/stop", response_model=RunPublic, dependencies=[RequireToken])
def stop_run(run_id: RunId, session: SessionDep, manager: ManagerDep) -> RunPublic:
    """Stop a run; returns once its last poses are stored.  Stopping an ended run changes nothing."""
    get_run_or_404(session, run_id)
    run = manager.stop_run(run_id)
    if run is None:  # deleted meanwhile
        raise HTTPException(status.HTTP_404_NOT_FOUND, detail=f"no run {run_id}")
    return run_public(run, manager, not_stored=not_stored_counts(session, [run_id]).get(run_id, 0))


@router.delete("/{run_id}", status_code=status.HTTP_204_NO_CONTENT, dependencies=[RequireToken])
def delete_run(run_id: RunId, session: SessionDep, manager: ManagerDep) -> Response:
    """Stop the run if needed, delete its poses, frames, events, labels and files."""
    get_run_or_404(session, run_id)
    session.close()
    manager.delete_run(run_id)
    return Response(status_code=status.HTTP_204_NO_CONTENT)


@router.get("/{run_id}/events", response_model=RunEventsPublic)
def list_events(
    run_id: RunId,
    session: SessionDep,
    limit: Annotated[int, limit_query(10000)] = 1000,
    offset: Offset = 0,
) -> RunEventsPublic:
    """What happened to a run: started, camera disconnects, re-anchoring, its end."""
    get_run_or_404(session, run_id)
    events, count = crud.list_events(session, run_id=run_id, limit=limit, offset=offset)
    return RunEventsPublic(
        data=[RunEventPublic.model_validate(e, from_attributes=True) for e in events], count=count
    )
