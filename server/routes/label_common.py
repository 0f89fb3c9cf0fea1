"""What the label routes share: the run's rig and floor, kept frames, the frame's estimate and
raw image, ``If-Match`` versions, and geometry refusals as HTTP 422."""

from __future__ import annotations

import numpy as np
from fastapi import HTTPException, Request, status
from sqlmodel import Session

from groundgazer.floor import FloorMap
from groundgazer.poses import Pose
from groundgazer.rig import Rig
from labeler import LabelRejected
from server import crud
from server.errors import SafeJSONResponse as JSONResponse  # non-finite floats -> null
from server.frame_images import FrameImageCache
from server.models import FrameRecord, PoseRow
from server.settings import Settings


def rig_and_floor_or_409(manager, run_id: int) -> tuple[Rig, FloorMap]:
    loaded = manager.rig_and_floor(run_id)
    if loaded is None:
        raise HTTPException(
            status.HTTP_409_CONFLICT,
            detail=f"run {run_id} has no rig.yaml / floor.yaml in its folder",
        )
    return loaded


def kept_frame_or_404(session: Session, run_id: int, frame: int) -> FrameRecord:
    record = crud.get_frame_record(session, run_id=run_id, frame=frame)
    if record is None:
        raise HTTPException(
            status.HTTP_404_NOT_FOUND,
            detail=f"frame {frame} is not a kept frame of run {run_id}: only kept frames can be labelled "
            f"(GET /api/runs/{run_id}/frames lists them)",
        )
    return record


def estimate_of(session: Session, run_id: int, frame: int) -> Pose | None:
    row = session.get(PoseRow, (run_id, frame))
    return None if row is None else crud.pose_from_row(row)


def frame_image(request: Request, settings: Settings, record: FrameRecord) -> np.ndarray | None:
    """The kept frame's raw BGR image (decoded once, cached), or None if its file is missing."""
    state = request.app.state
    if getattr(state, "frame_images", None) is None:
        state.frame_images = FrameImageCache()
    path = (settings.data_dir / record.path).resolve()
    if not path.is_relative_to(settings.data_dir.resolve()):
        return None
    return state.frame_images.get(path)


def parse_if_match(value: str | None) -> int | None:
    """``If-Match: "3"`` (or W/"3", or 3) -> 3; None when absent."""
    if value is None:
        return None
    text = value.strip().removeprefix("W/").strip('"')
    if not text.isdigit():
        raise HTTPException(
            status.HTTP_400_BAD_REQUEST,
            detail=f'If-Match: expected a label version like "3", got {value!r}',
        )
    return int(text)


def rejected(exc: LabelRejected) -> JSONResponse:
    return JSONResponse(
        status_code=status.HTTP_422_UNPROCESSABLE_CONTENT,
        content={"detail": str(exc), "field": exc.field},
    )


def unprocessable(detail: str, field: str) -> JSONResponse:
    return JSONResponse(
        status_code=status.HTTP_422_UNPROCESSABLE_CONTENT,
        content={"detail": detail, "field": field},
    )
