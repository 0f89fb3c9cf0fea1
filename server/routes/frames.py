"""Kept frames of a run: the list and the JPEGs in raw, undistorted or top-down view.

Frames are looked up by number in the database (``frame_record``), never by a
client-given path; the file path stored there is relative to the data dir.
"""

from __future__ import annotations

import threading
from collections import OrderedDict
from typing import Annotated, Literal

import cv2
import numpy as np
from fastapi import APIRouter, HTTPException, Request, status
from fastapi.responses import FileResponse, Response

from groundgazer.errors import RigError
from groundgazer.rig import Rig
from groundgazer.views import ViewMap
from server import crud
from server.deps import ManagerDep, SessionDep, SettingsDep
from server.errors import file_responses
from server.models import FrameRecordPublic, FramesPublic
from server.params import FrameNumber, Offset, RunId, limit_query
from server.routes.runs import get_run_or_404

router = APIRouter(prefix="/api/runs", tags=["frames"])

View = Literal["raw", "undistorted", "topdown"]
VIEW_CACHE_SIZE = 6  # remap tables of a 1920x1200 view are ~14 MB


class ViewCache:
    """ViewMaps (with their remap tables) per (run, view), least recently used dropped."""

    def __init__(self, size: int = VIEW_CACHE_SIZE):
        self.size = size
        self._maps: OrderedDict[tuple[int, str], ViewMap] = OrderedDict()
        self._lock = threading.Lock()

    def get(self, run_id: int, view: str, rig: Rig) -> ViewMap:
        key = (run_id, view)
        with self._lock:
            if key in self._maps:
                self._maps.move_to_end(key)
                return self._maps[key]
        view_map = ViewMap(view, rig)
        view_map.remap_tables()  # the slow part, outside the lock
        with self._lock:
            self._maps[key] = view_map
            while len(self._maps) > self.size:
                self._maps.popitem(last=False)
        return view_map


def view_cache(request: Request) -> ViewCache:
    state = request.app.state
    if getattr(state, "view_cache", None) is None:
        state.view_cache = ViewCache()
    return state.view_cache


def frame_url(run_id: int, frame: int) -> str:
    return f"/api/runs/{run_id}/frames/{frame}.jpg"


@router.get("/{run_id}/frames", response_model=FramesPublic)
def list_frames(
    run_id: RunId,
    session: SessionDep,
    limit: Annotated[int, limit_query(100_000)] = 1000,
    offset: Offset = 0,
) -> FramesPublic:
    """The run's kept frames (first, every Nth, the anchoring frame, the first of each lost streak)."""
    get_run_or_404(session, run_id)
    records, count = crud.list_frame_records(session, run_id=run_id, limit=limit, offset=offset)
    data = [
        FrameRecordPublic(
            frame=r.frame,
            t=r.t,
            width=r.width,
            height=r.height,
            reason=r.reason,
            url=frame_url(run_id, r.frame),
        )
        for r in records
    ]
    return FramesPublic(data=data, count=count)


@router.get(
    "/{run_id}/frames/{frame}.jpg",
    response_class=Response,
    responses=file_responses("image/jpeg", 400),
)
def get_frame(
    run_id: RunId,
    frame: FrameNumber,
    request: Request,
    session: SessionDep,
    settings: SettingsDep,
    manager: ManagerDep,
    view: View = "raw",
) -> Response:
    """A kept frame as JPEG: ``raw`` as recorded, ``undistorted`` or ``topdown`` through the run's rig."""
    get_run_or_404(session, run_id)
    record = crud.get_frame_record(session, run_id=run_id, frame=frame)
    if record is None:
        raise HTTPException(
            status.HTTP_404_NOT_FOUND,
            detail=f"frame {frame} of run {run_id} was not kept (see /api/runs/{run_id}/frames)",
        )
    path = (settings.data_dir / record.path).resolve()
    if not path.is_relative_to(settings.data_dir.resolve()) or not path.is_file():
        raise HTTPException(
            status.HTTP_404_NOT_FOUND, detail=f"frame {frame} of run {run_id}: file missing"
        )
    headers = {"Cache-Control": "public, max-age=3600"}
    if view == "raw":
        return FileResponse(path, media_type="image/jpeg", headers=headers)
    rig_floor = manager.rig_and_floor(run_id)
    if rig_floor is None:
        raise HTTPException(
            status.HTTP_404_NOT_FOUND, detail=f"run {run_id} has no rig.yaml; only view=raw"
        )
    image = cv2.imdecode(np.fromfile(path, dtype=np.uint8), cv2.IMREAD_COLOR)
    if image is None:  # damaged on disk: as good as missing (the raw view still serves the bytes)
        raise HTTPException(
            status.HTTP_404_NOT_FOUND,
            detail=f"frame {frame} of run {run_id}: its stored file does not decode",
        )
    try:
        view_map = view_cache(request).get(run_id, view, rig_floor[0])
    except RigError as exc:
        raise HTTPException(status.HTTP_400_BAD_REQUEST, detail=str(exc)) from exc
    ok, buffer = cv2.imencode(".jpg", view_map.render(image), [cv2.IMWRITE_JPEG_QUALITY, 92])
    if not ok:
        raise HTTPException(status.HTTP_500_INTERNAL_SERVER_ERROR, detail="cannot encode the view")
    return Response(buffer.tobytes(), media_type="image/jpeg", headers=headers)
