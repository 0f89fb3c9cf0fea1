"""Frames pushed by a robot into a run started with source ``push``.

``POST /api/push/{run_id}/frames``: the body is one JPEG/PNG (raw, any content type)
or multipart with the image as its first file; ``?t=`` gives the frame time in
seconds (default: arrival time).  ``WS /ws/push/{run_id}``: every binary message is
one frame; problems come back as ``{"type": "error", "detail": ...}`` text messages.
Both need the API token when one is configured (WebSocket: header or ``?token=``);
frames over ``GG_MAX_UPLOAD_BYTES`` get 413, non-images 400 "not a JPEG/PNG image".
"""

from __future__ import annotations

import asyncio
import json

from fastapi import APIRouter, HTTPException, Request, WebSocket, WebSocketDisconnect, status
from starlette.datastructures import UploadFile

from groundgazer.sources import decode_image
from server.deps import ManagerDep, SettingsDep
from server.errors import error_responses
from server.params import FrameTime, RunId
from server.security import (
    RequireToken,
    check_image_bytes,
    image_kind,
    read_limited_body,
    too_large,
    websocket_token_error,
)

router = APIRouter(tags=["push"])

NOT_AN_IMAGE = "not a JPEG/PNG image"


async def _body_image(request: Request, limit: int) -> bytes:
    content_type = request.headers.get("content-type", "")
    if content_type.startswith("multipart/form-data"):
        declared = request.headers.get("content-length")
        if declared is not None and declared.isdigit() and int(declared) > limit + 64 * 1024:
            raise too_large(limit)
        form = await request.form(max_files=1, max_fields=8, max_part_size=limit)
        upload = next((v for v in form.values() if isinstance(v, UploadFile)), None)
        if upload is None:
            raise HTTPException(
                status.HTTP_400_BAD_REQUEST, detail="multipart body without a file part"
            )
        data = await upload.read(limit + 1)
        if len(data) > limit:
            raise too_large(limit)
        return data
    return await read_limited_body(request, limit=limit)


@router.post(
    "/api/push/{run_id}/frames",
    status_code=status.HTTP_202_ACCEPTED,
    dependencies=[RequireToken],
    responses=error_responses(400, 413),
)
async def push_frame(
    run_id: RunId,
    request: Request,
    settings: SettingsDep,
    manager: ManagerDep,
    t: FrameTime = None,
) -> dict:
    """Queue one frame for the run's localizer: ``{"frame": index, "dropped": frames dropped so far}``."""
    data = await _body_image(request, settings.max_upload_bytes)
    check_image_bytes(data)
    image = await asyncio.to_thread(decode_image, data)
    if image is None:
        raise HTTPException(
            status.HTTP_400_BAD_REQUEST, detail=f"{NOT_AN_IMAGE} (it does not decode)"
        )
    frame = await asyncio.to_thread(manager.push_frame, run_id, data, t=t, image=image)
    active = manager.active(run_id)
    return {"frame": frame.index, "dropped": active.dropped if active is not None else 0}


@router.websocket("/ws/push/{run_id}")
async def push_stream(
    websocket: WebSocket, run_id: RunId, settings: SettingsDep, manager: ManagerDep
) -> None:
    """Binary messages are frames for run ``run_id`` (source ``push``)."""
    reason = websocket_token_error(websocket, settings)
    if reason is None and manager.active(run_id) is None:
        reason = f"run {run_id} is not running"
    if reason is not None:
        await websocket.close(code=status.WS_1008_POLICY_VIOLATION, reason=reason)
        return
    await websocket.accept()
    limit = settings.max_upload_bytes
    try:
        while True:
            message = await websocket.receive()
            if message["type"] == "websocket.disconnect":
                return
            data = message.get("bytes")
            if data is None:
                await _send_error(websocket, "send frames as binary messages (JPEG or PNG bytes)")
                continue
            if len(data) > limit:
                await _send_error(websocket, f"frame larger than the limit of {limit} bytes")
                continue
            image = await asyncio.to_thread(decode_image, data) if image_kind(data) else None
            if image is None:
                await _send_error(websocket, NOT_AN_IMAGE)
                continue
            try:
                await asyncio.to_thread(manager.push_frame, run_id, data, image=image)
            except Exception as exc:  # the run ended: tell the robot and stop
                await _send_error(websocket, str(exc))
                await websocket.close(code=status.WS_1008_POLICY_VIOLATION, reason=str(exc)[:120])
                return
    except WebSocketDisconnect:
        return


async def _send_error(websocket: WebSocket, detail: str) -> None:
    await websocket.send_text(json.dumps({"type": "error", "detail": detail}))
