"""The viser 3D view of a run: the chessboard floor, its markers, the robot and the trajectory.

viser's world frame is GroundGazer's floor frame W (metres; x along columns,
y along rows, z up), so pose positions go into the scene as they are.  The
robot node ``/robot`` is the robot frame R (origin at the crosshair centre,
x forward); its children (heading arrow, camera footprint) are drawn in R.

Started by the app's lifespan: ``start_viser(settings, manager) -> ViserHandle``
(``.stop()``, ``.url``, ``.port``).  Every browser that connects gets its own
follower (its own Run, Colour by and Time controls and its own scene: two
browsers can follow two runs); one thread owns every scene update and ticks at
most ``1 / tick_s`` times a second (10 Hz): new poses are appended as one batch
per tick, so the message rate to browsers is bounded whatever the localizer's
frame rate.  The trajectory is split into chunks of
``CHUNK_SEGMENTS`` line segments; only the chunk that changed is re-sent, so
an update costs at most one chunk however long the run is.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import viser

from server.viser.data import (
    DatabaseRunData,
    LabelMark,
    LiveBuffer,
    RunData,
    RunSummary,
)
from server.viser.follower import AUTO_CHOICE, ClientFollowers, RunFollower
from server.viser.geometry import (
    FLOOR_RGB,
    FOOTPRINT_RGB,
    LABEL_RGB,
    MARKER_RGB,
    MARKER_TOP_RGB,
    STATUS_ORDER,
    STATUS_RGB,
    UNLABELED_RGB,
    camera_footprint_robot_m,
    error_rgb,
    floor_meshes,
    marker_geometry,
    yaw_wxyz,
)
from server.viser.scene import CHUNK_SEGMENTS, TRAJECTORY_Z_M, Track, TrajectoryScene

if TYPE_CHECKING:
    from server.runner import RunManager
    from server.settings import Settings

__all__ = [
    "AUTO_CHOICE",
    "CHUNK_SEGMENTS",
    "ClientFollowers",
    "FLOOR_RGB",
    "FOOTPRINT_RGB",
    "LABEL_RGB",
    "MARKER_RGB",
    "MARKER_TOP_RGB",
    "STATUS_ORDER",
    "STATUS_RGB",
    "TRAJECTORY_Z_M",
    "UNLABELED_RGB",
    "DatabaseRunData",
    "LabelMark",
    "LiveBuffer",
    "RunData",
    "RunFollower",
    "RunSummary",
    "Track",
    "TrajectoryScene",
    "ViserHandle",
    "camera_footprint_robot_m",
    "error_rgb",
    "floor_meshes",
    "marker_geometry",
    "start_viser",
    "yaw_wxyz",
]

log = logging.getLogger(__name__)


# --------------------------------------------------------------------------- start / stop
@dataclass
class ViserHandle:
    """What ``start_viser`` returns; the app keeps it (``app.state.viser``) and calls ``stop()`` at shutdown."""

    server: viser.ViserServer
    followers: ClientFollowers
    data: Any
    host: str
    port: int

    @property
    def follower(self) -> RunFollower | None:
        """The follower of the client that connected last (None before any has)."""
        followers = self.followers.followers
        return followers[-1] if followers else None

    @property
    def url(self) -> str:
        host = "127.0.0.1" if self.host in ("0.0.0.0", "::", "") else self.host
        return f"http://{host}:{self.port}"

    def stop(self) -> None:
        self.followers.stop()
        self.server.stop()
        close = getattr(self.data, "close", None)
        if close is not None:
            close()


def start_viser(
    settings: Settings, manager: RunManager | None = None, *, data: RunData | None = None
) -> ViserHandle:
    """Start the viser server on ``settings.host:settings.viser_port`` and the follower thread.

    ``manager`` is the app's ``server.runner.RunManager``: its engine, its
    ``add_listener`` (live poses) and ``rig_and_floor`` are used (see
    ``DatabaseRunData``).  ``data`` replaces all of that (tests).
    """
    if data is None:
        data = DatabaseRunData(settings, manager)
    server = viser.ViserServer(
        host=settings.host, port=settings.viser_port, label="GroundGazer", verbose=False
    )
    followers = ClientFollowers(server, data)
    followers.start()
    port = server.get_port()
    log.info("viser 3D view on http://%s:%d", settings.host, port)
    return ViserHandle(server=server, followers=followers, data=data, host=settings.host, port=port)
