"""Poses as a ROS 2 bag (rosbag2, MCAP storage), written with the ``rosbags`` library.

Topics (docs/server.md, "Exports"), all stamped with the pose's sensor time:

- ``/groundgazer/pose`` (``geometry_msgs/msg/PoseStamped``): every frame with a pose; the
  position (x, y, 0) in metres and the yaw-only orientation, in frame ``floor`` (the world
  frame W: x along the grid columns, y along the rows, z up).  What evo reads
  (``evo_traj bag2 BAG /groundgazer/pose``) and Foxglove draws; the same poses as the TUM
  export.
- ``/groundgazer/pose_with_covariance`` (``geometry_msgs/msg/PoseWithCovarianceStamped``): the
  frames with a pose and all three sigmas; covariance diagonal (sigma_x_mm / 1000)^2,
  (sigma_y_mm / 1000)^2 (m^2) and (sigma_theta_deg in rad)^2, zero elsewhere (z, roll and
  pitch are fixed by the floor plane, as AMCL reports them).  Foxglove draws it as an ellipse.
- ``/groundgazer/status`` (``diagnostic_msgs/msg/DiagnosticArray``, one ``DiagnosticStatus``):
  EVERY input frame, also those without a pose: level OK (measured, no reason), WARN (tracked,
  predicted, unanchored or with a reason), ERROR (lost, unreadable); message the status (and
  reason); values the pose CSV's cells keyed by its column names, so nothing the CSV says is
  lost.  Foxglove's diagnostics panels read DiagnosticArray (a bare DiagnosticStatus has no
  header, so no stamp of its own).

Time: the pose's ``t`` (seconds, the source's clock: for recorded sources from the start of
the recording) becomes the ROS time ``t`` seconds after the epoch, ``sec = floor(t)``,
``nanosec`` the rest rounded to the nanosecond, in the header stamps and as the messages'
log time, so the bag's time stamps are the TUM file's first column.  Negative or non-finite
``t`` cannot be a ROS time: ``BagError``.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from rosbags.rosbag2 import CompressionFormat, CompressionMode, StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

from groundgazer.errors import GroundGazerError
from groundgazer.poses import POSE_FIELD_NAMES, Pose, PoseStatus, csv_cells

POSE_TOPIC = "/groundgazer/pose"
COVARIANCE_TOPIC = "/groundgazer/pose_with_covariance"
STATUS_TOPIC = "/groundgazer/status"
FRAME_ID = "floor"
STATUS_NAME = "groundgazer: pose"
BAG_VERSION: Literal[8] = 8  # rosbag2 metadata version 8 (ROS 2 Jazzy); the oldest rosbags writes
# DiagnosticStatus levels (its constants OK, WARN, ERROR)
LEVEL_OK, LEVEL_WARN, LEVEL_ERROR = 0, 1, 2
TYPESTORE = get_typestore(Stores.ROS2_JAZZY)

_types: dict[str, Any] = TYPESTORE.types  # message classes, made at run time by rosbags
Time = _types["builtin_interfaces/msg/Time"]
Header = _types["std_msgs/msg/Header"]
Point = _types["geometry_msgs/msg/Point"]
Quaternion = _types["geometry_msgs/msg/Quaternion"]
RosPose = _types["geometry_msgs/msg/Pose"]
PoseStamped = _types["geometry_msgs/msg/PoseStamped"]
PoseWithCovariance = _types["geometry_msgs/msg/PoseWithCovariance"]
PoseWithCovarianceStamped = _types["geometry_msgs/msg/PoseWithCovarianceStamped"]
DiagnosticArray = _types["diagnostic_msgs/msg/DiagnosticArray"]
DiagnosticStatus = _types["diagnostic_msgs/msg/DiagnosticStatus"]
KeyValue = _types["diagnostic_msgs/msg/KeyValue"]

_NO_POSE = (PoseStatus.LOST, PoseStatus.UNREADABLE)


class BagError(GroundGazerError):
    """Poses that cannot be written as a bag (a time stamp before the epoch, a path in use)."""


@dataclass
class BagSummary:
    """What a bag holds: messages per topic, the first and last log time (ns)."""

    messages: dict[str, int] = field(default_factory=dict)
    start_ns: int | None = None
    end_ns: int | None = None


def ros_time_ns(t: float) -> int:
    """``t`` seconds as integer nanoseconds since the epoch (rounded); BagError if impossible."""
    if not math.isfinite(t) or t < 0:
        raise BagError(f"t = {t} s cannot be a ROS time (expected a finite t >= 0)")
    return round(t * 1e9)


def _header(stamp_ns: int) -> Any:
    sec, nanosec = divmod(stamp_ns, 1_000_000_000)
    return Header(stamp=Time(sec=sec, nanosec=nanosec), frame_id=FRAME_ID)


def _ros_pose(pose: Pose) -> Any:
    assert pose.x_m is not None and pose.y_m is not None and pose.theta_deg is not None
    half = math.radians(pose.theta_deg) / 2  # yaw about z, as the TUM export's quaternion
    return RosPose(
        position=Point(x=pose.x_m, y=pose.y_m, z=0.0),
        orientation=Quaternion(x=0.0, y=0.0, z=math.sin(half), w=math.cos(half)),
    )


def covariance(pose: Pose) -> list[float] | None:
    """The 6x6 row-major covariance (x, y, z, roll, pitch, yaw; m^2 and rad^2) of a pose with
    all three sigmas, else None."""
    if pose.sigma_x_mm is None or pose.sigma_y_mm is None or pose.sigma_theta_deg is None:
        return None
    values = [0.0] * 36
    values[0] = (pose.sigma_x_mm / 1000.0) ** 2
    values[7] = (pose.sigma_y_mm / 1000.0) ** 2
    values[35] = math.radians(pose.sigma_theta_deg) ** 2
    return values


def status_level(pose: Pose) -> int:
    if pose.status in _NO_POSE or not pose.has_pose:
        return LEVEL_ERROR
    if pose.status == PoseStatus.MEASURED and pose.anchored and not pose.reason:
        return LEVEL_OK
    return LEVEL_WARN


def _status(pose: Pose, stamp_ns: int) -> Any:
    cells = csv_cells(pose.to_values())
    message = str(pose.status) + (f": {pose.reason}" if pose.reason else "")
    return DiagnosticArray(
        header=_header(stamp_ns),
        status=[
            DiagnosticStatus(
                level=status_level(pose),
                name=STATUS_NAME,
                message=message,
                hardware_id="",
                values=[
                    KeyValue(key=name, value=cell)
                    for name, cell in zip(POSE_FIELD_NAMES, cells, strict=True)
                ],
            )
        ],
    )


def write_pose_bag(poses: Iterable[Pose], path: str | Path) -> BagSummary:
    """Write ``poses`` (in time order) as the rosbag2 folder ``path`` (``metadata.yaml`` and
    ``<name>.mcap``; the folder must not exist).  Returns what it holds.  On an error the
    half-written bag is removed."""
    import numpy as np

    path = Path(path)
    if path.exists():
        raise BagError(f"{path} exists already: a bag is written into a new folder")
    summary = BagSummary({POSE_TOPIC: 0, COVARIANCE_TOPIC: 0, STATUS_TOPIC: 0})
    writer = Writer(path, version=BAG_VERSION, storage_plugin=StoragePlugin.MCAP)
    # zstd chunks, as ROS 2 writes them: the status topic's CSV cells shrink about 10x
    writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
    writer.open()
    try:
        connections = {
            POSE_TOPIC: writer.add_connection(
                POSE_TOPIC, PoseStamped.__msgtype__, typestore=TYPESTORE
            ),
            COVARIANCE_TOPIC: writer.add_connection(
                COVARIANCE_TOPIC, PoseWithCovarianceStamped.__msgtype__, typestore=TYPESTORE
            ),
            STATUS_TOPIC: writer.add_connection(
                STATUS_TOPIC, DiagnosticArray.__msgtype__, typestore=TYPESTORE
            ),
        }

        def write(topic: str, message, stamp_ns: int) -> None:
            data = TYPESTORE.serialize_cdr(message, message.__msgtype__)
            writer.write(connections[topic], stamp_ns, data)
            summary.messages[topic] += 1

        for pose in poses:
            stamp_ns = ros_time_ns(pose.t)
            if summary.start_ns is None:
                summary.start_ns = stamp_ns
            summary.end_ns = stamp_ns
            if pose.has_pose:
                ros_pose = _ros_pose(pose)
                write(POSE_TOPIC, PoseStamped(header=_header(stamp_ns), pose=ros_pose), stamp_ns)
                if (values := covariance(pose)) is not None:
                    with_covariance = PoseWithCovariance(
                        pose=ros_pose, covariance=np.array(values, dtype=np.float64)
                    )
                    write(
                        COVARIANCE_TOPIC,
                        PoseWithCovarianceStamped(header=_header(stamp_ns), pose=with_covariance),
                        stamp_ns,
                    )
            write(STATUS_TOPIC, _status(pose, stamp_ns), stamp_ns)
    except BaseException:
        writer.abort()
        import shutil

        shutil.rmtree(path, ignore_errors=True)
        raise
    writer.close()
    return summary


def bag_storage_file(path: str | Path) -> Path:
    """The MCAP file inside the rosbag2 folder ``path`` (what ``GET .../poses.mcap`` serves)."""
    (storage,) = Path(path).glob("*.mcap")
    return storage
