"""The live stream: ``WS /ws/poses?run=ID`` and ``GET /api/runs/{id}/live.jpg``."""

from __future__ import annotations

import asyncio
import contextlib
import json
from typing import Annotated

from fastapi import APIRouter, HTTPException, Query, WebSocket, WebSocketDisconnect, status
from fastapi.responses import FileResponse, Response
from sqlmodel import Session

from server import crud
from server.deps import ManagerDep, SessionDep, SettingsDep
from server.errors import file_responses, refuse_websocket
from server.messages import RunMessage
from server.params import MAX_DB_INT, RunId
from server.routes.runs import get_run_or_404
from server.security import origin_error

router = APIRouter(tags=["live"])


@router.websocket("/ws/poses")
async def pose_stream(
    websocket: WebSocket, run: Annotated[int | None, Query(ge=1, le=MAX_DB_INT)] = None
) -> None:
    """One JSON message per pose (the CSV fields + ``run_id``, ``type`` 'pose'), plus 'run',
    'reanchor' and 'event' messages (see ``server.messages``).  Without ``run``: the newest running run.
    The first message is the run's current state (type 'run') when the run is known."""
    app = websocket.app
    manager, hub = app.state.manager, app.state.hub
    refused = origin_error(websocket, app.state.settings)
    if refused is not None:
        await refuse_websocket(websocket, refused)
        return
    target = run if run is not None else manager.newest_running_id()
    first = None
    if target is not None:
        stored = await asyncio.to_thread(_load_run, app.state.engine, target)
        if stored is None:
            await refuse_websocket(websocket, f"no run {target}")
            return
        first = RunMessage.of_run(stored)
    await websocket.accept()
    subscriber = hub.subscribe(run_id=run)
    receiver = asyncio.create_task(_drain_incoming(websocket))
    try:
        if first is not None:  # (default separators: this message always had them, unlike the rest)
            await websocket.send_text(json.dumps(first.to_dict()))
        while True:
            getter = asyncio.ensure_future(subscriber.get())
            done, _ = await asyncio.wait({getter, receiver}, return_when=asyncio.FIRST_COMPLETED)
            if receiver in done:
                getter.cancel()
                break
            await websocket.send_text(getter.result())
    except (WebSocketDisconnect, RuntimeError, OSError):
        pass
    finally:
        hub.unsubscribe(subscriber)
        receiver.cancel()
        with contextlib.suppress(BaseException):
            await receiver


def _load_run(engine, run_id: int):
    with Session(engine) as session:
        return crud.get_run(session, run_id=run_id)


async def _drain_incoming(websocket: WebSocket) -> None:
    """Read (and ignore) what the client sends, returning when it disconnects."""
    while True:
        message = await websocket.receive()
        if message["type"] == "websocket.disconnect":
            return


@router.get(
    "/api/runs/{run_id}/live.jpg",
    response_class=Response,
    responses=file_responses("image/jpeg"),
)
def live_jpeg(
    run_id: RunId, session: SessionDep, settings: SettingsDep, manager: ManagerDep
) -> Response:
    """The newest frame with the detection overlay (encoded at most ``GG_LIVE_JPEG_MAX_HZ`` times a second).
    For a run that is not active: its newest kept frame."""
    get_run_or_404(session, run_id)
    headers = {"Cache-Control": "no-store"}
    data = manager.live_jpeg(run_id)
    if data is not None:
        return Response(data, media_type="image/jpeg", headers=headers)
    records, count = crud.list_frame_records(session, run_id=run_id, limit=1, offset=0)
    if count:
        last, _ = crud.list_frame_records(session, run_id=run_id, limit=1, offset=count - 1)
        path = (settings.data_dir / last[0].path).resolve()
        if path.is_file():
            return FileResponse(path, media_type="image/jpeg", headers=headers)
    raise HTTPException(status.HTTP_404_NOT_FOUND, detail=f"run {run_id} has no frame yet")
