"""The live messages a run sends: to WebSocket clients (``WS /ws/poses``) and in-process listeners.

Every message is a frozen dataclass with ``run_id``; ``to_dict()`` is its JSON object
(``type`` first, then ``run_id``) and ``text`` its JSON text, made once on first use and
shared by every WebSocket client and listener (compact separators, ASCII).

- ``PoseMessage``      one frame's pose: the pose CSV fields (``groundgazer.poses.POSE_FIELDS``).
- ``RunMessage``       a run's status and counts (when it starts, when it ends, and the first
                       message a client following a known run gets).
- ``ReanchorMessage``  the run was anchored at ``frame``: the stored unanchored poses of frames
                       ``from_frame`` (null: any) up to it (the localizer's relative segment)
                       were revised by ``translation_m`` / ``angle_deg`` (T_world_start; apply
                       ``p_W = R(angle) p + translation`` and ``theta += angle`` to poses you kept;
                       at +-90 deg ``sigma_x_mm`` and ``sigma_y_mm`` swap).
- ``EventMessage``     something happened (``kind``, ``message``), e.g. a camera disconnect.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from functools import cached_property
from typing import TYPE_CHECKING, ClassVar

from groundgazer.geometry import SE2
from groundgazer.poses import Pose

if TYPE_CHECKING:
    from server.models import Run


class _Message:
    """What every live message has: ``type``, ``run_id``, ``to_dict()`` and its ``text``."""

    type: ClassVar[str]
    run_id: int

    def to_dict(self) -> dict:
        raise NotImplementedError

    @cached_property
    def text(self) -> str:
        """The JSON text (compact), made once."""
        return json.dumps(self.to_dict(), separators=(",", ":"))


@dataclass(frozen=True)
class PoseMessage(_Message):
    type: ClassVar[str] = "pose"
    run_id: int
    pose: Pose

    def to_dict(self) -> dict:
        return {"type": self.type, "run_id": self.run_id, **self.pose.to_json()}


@dataclass(frozen=True)
class RunMessage(_Message):
    type: ClassVar[str] = "run"
    run_id: int
    status: str
    error: str | None
    frames: int = 0
    poses: int = 0
    dropped: int = 0
    unreadable: int = 0
    kept_frames: int = 0

    @classmethod
    def of_run(cls, run: Run) -> RunMessage:
        """The message describing a run's stored state."""
        if run.id is None:
            raise ValueError("a run message needs a stored run (id None)")
        return cls(
            run.id,
            str(run.status),
            run.error,
            frames=run.frames,
            poses=run.poses,
            dropped=run.dropped,
            unreadable=run.unreadable,
            kept_frames=run.kept_frames,
        )

    def to_dict(self) -> dict:
        return {
            "type": self.type,
            "run_id": self.run_id,
            "status": self.status,
            "error": self.error,
            "frames": self.frames,
            "poses": self.poses,
            "dropped": self.dropped,
            "unreadable": self.unreadable,
            "kept_frames": self.kept_frames,
        }


@dataclass(frozen=True)
class ReanchorMessage(_Message):
    type: ClassVar[str] = "reanchor"
    run_id: int
    frame: int
    T_world_start: SE2
    from_frame: int | None = None  # the first frame of the revised segment (None: any earlier)

    def to_dict(self) -> dict:
        tx, ty = self.T_world_start.translation_m
        return {
            "type": self.type,
            "run_id": self.run_id,
            "frame": self.frame,
            "translation_m": [float(tx), float(ty)],
            "angle_deg": float(self.T_world_start.angle_deg),
            "from_frame": self.from_frame,
        }


@dataclass(frozen=True)
class EventMessage(_Message):
    type: ClassVar[str] = "event"
    run_id: int
    kind: str
    message: str
    frame: int | None

    def to_dict(self) -> dict:
        return {
            "type": self.type,
            "run_id": self.run_id,
            "kind": self.kind,
            "message": self.message,
            "frame": self.frame,
        }


LiveMessage = PoseMessage | RunMessage | ReanchorMessage | EventMessage
