"""Which frames a run keeps as JPEG files (for labeling and review), and writing them."""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path

import cv2

from groundgazer.poses import Pose, PoseStatus
from groundgazer.sources import SourceFrame, decode_image
from server.models import FrameRecord

log = logging.getLogger(__name__)


@dataclass
class FrameKeeper:
    """Which frames a run keeps as JPEG files (for labeling and review), and writing them.

    Kept: the first frame, every ``every_n``-th frame, the frame that first anchored,
    and the first frame of every lost streak (status lost or predicted after a pose).
    Unreadable frames have no image and are never kept.
    """

    run_id: int
    data_dir: Path
    every_n: int = 10
    jpeg_quality: int = 92
    kept: int = 0
    _previous_status: PoseStatus | None = None

    def reason(self, frame: SourceFrame, pose: Pose, *, anchored_now: bool) -> str | None:
        previous, self._previous_status = self._previous_status, pose.status
        if pose.status == PoseStatus.UNREADABLE or (frame.image is None and frame.encoded is None):
            return None
        if frame.index == 0:
            return "first"
        if anchored_now:
            return "anchor"
        if pose.status in (PoseStatus.LOST, PoseStatus.PREDICTED) and previous not in (
            PoseStatus.LOST,
            PoseStatus.PREDICTED,
        ):
            return str(pose.status)
        if frame.index % self.every_n == 0:
            return "every_n"
        return None

    def keep(self, frame: SourceFrame, *, reason: str) -> FrameRecord | None:
        """Write the frame's JPEG (the source's own bytes when it had a JPEG) and return its record."""
        relative = Path("runs") / str(self.run_id) / "frames" / f"{frame.index:06d}.jpg"
        path = self.data_dir / relative
        size = frame.size
        data = (
            frame.encoded
            if frame.encoded is not None and frame.encoded[:3] == b"\xff\xd8\xff"
            else None
        )
        if data is None:
            data = self._encoded(frame)
        if data is None or size is None:
            log.warning("run %d: frame %d could not be encoded; not kept", self.run_id, frame.index)
            return None
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_bytes(data)
        except OSError as exc:
            log.warning("run %d: cannot keep frame %d: %s", self.run_id, frame.index, exc)
            return None
        self.kept += 1
        width, height = size
        return FrameRecord(
            run_id=self.run_id,
            frame=frame.index,
            t=frame.t,
            path=relative.as_posix(),
            width=width,
            height=height,
            reason=reason,
        )

    def _encoded(self, frame: SourceFrame) -> bytes | None:
        """The frame as a JPEG of ``jpeg_quality`` (a frame left encoded in another format, a
        pushed PNG, is decoded first); None when it cannot be."""
        image = frame.image
        if image is None and frame.encoded is not None:
            image = decode_image(frame.encoded)
        if image is None:
            return None
        ok, buffer = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, self.jpeg_quality])
        return buffer.tobytes() if ok else None
