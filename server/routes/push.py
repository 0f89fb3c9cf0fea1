"""Frames pushed by a robot into a run started with source ``push``.

``POST /api/push/{run_id}/frames``: the body is one JPEG/PNG (raw, any content type)
or multipart with the image as its first file; ``?t=`` gives the frame time in
seconds (default: arrival time).  ``WS /ws/push/{run_id}``: every binary message is
one frame; problems come back as ``{"type": "error", "detail": ...}`` text messages.
Both need the API token when one is configured (WebSocket: header or ``?token=``);
frames over ``GG_MAX_UPLOAD_BYTES`` get 413, non-images and images cut off in transfer 400
"not a JPEG/PNG image".
"""

from __future__ import annotations

import json
import time

from fastapi import APIRouter, HTTPException, Request, WebSocket, WebSocketDisconnect, status
from starlette.datastructures import UploadFile

from groundgazer.errors import ImageTooLarge
from groundgazer.sources import PushSource, check_image_pixels, image_is_whole
from server.deps import ManagerDep, SettingsDep
from server.errors import error_responses, refuse_websocket, ws_reason
from server.params import FrameTime, RunId
from server.security import (
    InputError,
    RequireToken,
    image_kind,
    origin_error,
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


PUSH_BODY = {
    "description": "one JPEG or PNG frame: the raw bytes, or multipart with the image as its file",
    "required": True,
    "content": {
        "image/jpeg": {"schema": {"type": "string", "format": "binary"}},
        "image/png": {"schema": {"type": "string", "format": "binary"}},
        "multipart/form-data": {
            "schema": {
                "type": "object",
                "properties": {"frame": {"type": "string", "format": "binary"}},
            }
        },
    },
}


class FrameRefused(Exception):
    """A pushed frame the run does not take: HTTP ``status`` (400 or 413) and the reason."""

    def __init__(self, status_code: int, detail: str):
        super().__init__(detail)
        self.status_code, self.detail = status_code, detail


def check_pushed(data: bytes, source: PushSource) -> tuple[int, int]:
    """The (width, height) the pushed bytes' header declares: FrameRefused unless they are a
    JPEG/PNG whose declared size is within the run's limit (``source.max_pixels``: a few times
    its camera's pixels, never over GG_MAX_FRAME_PIXELS), so a small file declaring a huge
    image (a decompression bomb) is never decoded, and that end as a whole image (a frame cut
    off in transfer is refused, so the robot can send it again).  Only the header and the
    last bytes are read (microseconds): the frame is decoded in the run's localizer process,
    and bytes that arrived whole but whose data does not decode are stored there as an
    unreadable frame, with a run event."""
    if image_kind(data) is None:
        raise FrameRefused(status.HTTP_400_BAD_REQUEST, NOT_AN_IMAGE)
    try:
        size = check_image_pixels(data, max_pixels=source.max_pixels)
    except ImageTooLarge as exc:
        raise FrameRefused(
            status.HTTP_413_CONTENT_TOO_LARGE, f"{exc} for this run's camera"
        ) from None
    if size is None:
        raise FrameRefused(status.HTTP_400_BAD_REQUEST, f"{NOT_AN_IMAGE} (no readable header)")
    if not image_is_whole(data):
        raise FrameRefused(
            status.HTTP_400_BAD_REQUEST,
            f"{NOT_AN_IMAGE} (cut off: it has no end-of-image marker; was the upload interrupted?)",
        )
    return size


@router.post(
    "/api/push/{run_id}/frames",
    status_code=status.HTTP_202_ACCEPTED,
    dependencies=[RequireToken],
    responses=error_responses(400, 413),
    openapi_extra={"requestBody": PUSH_BODY},
)
async def push_frame(
    run_id: RunId,
    request: Request,
    settings: SettingsDep,
    manager: ManagerDep,
    t: FrameTime = None,
) -> dict:
    """Queue one frame for the run's localizer: ``{"frame": index, "dropped": frames dropped so far}``."""
    arrived = time.monotonic()  # the live latency (LiveStats.arrival_to_broadcast_*) starts here
    source = manager.push_source(run_id)
    data = await _body_image(request, settings.max_upload_bytes)
    try:
        check_pushed(data, source)
    except FrameRefused as exc:
        raise HTTPException(exc.status_code, detail=exc.detail) from None
    # No decode here and nothing that blocks (the frame is queued, or the oldest dropped): on
    # the event loop, without a hop to a thread
    frame = manager.push_frame(run_id, data, t=t, arrived=arrived)
    active = manager.active(run_id)
    return {"frame": frame.index, "dropped": active.dropped if active is not None else 0}


@router.websocket("/ws/push/{run_id}")
async def push_stream(
    websocket: WebSocket, run_id: RunId, settings: SettingsDep, manager: ManagerDep
) -> None:
    """Binary messages are frames for run ``run_id`` (source ``push``).  A refused connection
    is accepted and closed with 1008 and the reason (a bare HTTP 403 tells a client nothing)."""
    reason = websocket_token_error(websocket, settings)
    if reason is None:
        reason = origin_error(websocket, settings)
    source = None
    if reason is None:
        try:
            source = manager.push_source(run_id)
        except InputError as exc:
            reason = str(exc)
    if reason is not None or source is None:
        await refuse_websocket(websocket, reason or "refused")
        return
    await websocket.accept()
    limit = settings.max_upload_bytes
    try:
        while True:
            message = await websocket.receive()
            arrived = time.monotonic()
            if message["type"] == "websocket.disconnect":
                return
            data = message.get("bytes")
            if data is None:
                await _send_error(websocket, "send frames as binary messages (JPEG or PNG bytes)")
                continue
            if len(data) > limit:
                await _send_error(websocket, f"frame larger than the limit of {limit} bytes")
                continue
            try:
                check_pushed(data, source)
            except FrameRefused as exc:
                await _send_error(websocket, exc.detail)
                continue
            try:
                manager.push_frame(run_id, data, arrived=arrived)
            except Exception as exc:  # the run ended: tell the robot and stop
                await _send_error(websocket, str(exc))
                await websocket.close(
                    code=status.WS_1008_POLICY_VIOLATION, reason=ws_reason(str(exc))
                )
                return
    except WebSocketDisconnect:
        return


async def _send_error(websocket: WebSocket, detail: str) -> None:
    await websocket.send_text(json.dumps({"type": "error", "detail": detail}))
