"""Poses and pose files (CSV ``frame,t,x_m,y_m,theta_deg,status,...`` and TUM).

A pose is (t, x, y, theta): seconds; metres in W, the crosshair centre;
degrees CCW from +x, wrapped to (-180, 180].  Every input frame has a row,
also frames without a pose (empty values; ``status`` says why).
"""

from __future__ import annotations

import csv
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, replace
from enum import StrEnum
from pathlib import Path

import numpy as np

from groundgazer.errors import PoseFileError


class PoseStatus(StrEnum):
    """Why a frame's pose is what it is."""

    MEASURED = (
        "measured"  # crosshair and squares detected; square identity from a marker in this frame
    )
    TRACKED = "tracked"  # detected; square identity carried over from earlier frames
    PREDICTED = "predicted"  # detection failed; constant-velocity prediction
    LOST = "lost"  # no pose
    UNREADABLE = "unreadable"  # the frame could not be read or decoded

    @property
    def has_pose(self) -> bool:
        return self in (PoseStatus.MEASURED, PoseStatus.TRACKED, PoseStatus.PREDICTED)


CSV_COLUMNS = (
    "frame",
    "t",
    "x_m",
    "y_m",
    "theta_deg",
    "status",
    "anchored",
    "square_i",
    "square_j",
)


@dataclass(frozen=True)
class Pose:
    """One frame's pose.  ``anchored`` is False until a marker has fixed the square identity
    (before that the pose is relative to the start, which is taken as [0, 0, 0])."""

    frame: int
    t: float
    x_m: float | None
    y_m: float | None
    theta_deg: float | None
    status: PoseStatus
    anchored: bool = True
    square: tuple[int, int] | None = None

    @property
    def has_pose(self) -> bool:
        return self.x_m is not None and self.y_m is not None and self.theta_deg is not None

    def with_status(self, status: PoseStatus) -> Pose:
        return replace(self, status=status)

    def to_row(self) -> dict[str, str]:
        def num(v: float | None, fmt: str) -> str:
            return "" if v is None or not math.isfinite(v) else format(v, fmt)

        return {
            "frame": str(self.frame),
            "t": format(self.t, ".6f"),
            "x_m": num(self.x_m, ".7f"),
            "y_m": num(self.y_m, ".7f"),
            "theta_deg": num(self.theta_deg, ".5f"),
            "status": str(self.status),
            "anchored": "1" if self.anchored else "0",
            "square_i": "" if self.square is None else str(self.square[0]),
            "square_j": "" if self.square is None else str(self.square[1]),
        }

    def to_json(self) -> dict:
        return {
            "frame": self.frame,
            "t": self.t,
            "x_m": self.x_m,
            "y_m": self.y_m,
            "theta_deg": self.theta_deg,
            "status": str(self.status),
            "anchored": self.anchored,
            "square_i": None if self.square is None else self.square[0],
            "square_j": None if self.square is None else self.square[1],
        }


def write_poses_csv(path: str | Path, poses: Iterable[Pose]) -> None:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    with tmp.open("w", newline="", encoding="utf-8") as handle:
        writer = csv.DictWriter(handle, fieldnames=list(CSV_COLUMNS))
        writer.writeheader()
        for pose in poses:
            writer.writerow(pose.to_row())
    tmp.replace(path)


def tum_lines(poses: Iterable[Pose]) -> Iterable[str]:
    """TUM trajectory lines ``t x y z qx qy qz qw`` (z = 0, yaw-only quaternion), frames with a pose only."""
    for pose in poses:
        if not pose.has_pose:
            continue
        half = math.radians(pose.theta_deg or 0.0) / 2
        yield f"{pose.t:.6f} {pose.x_m:.7f} {pose.y_m:.7f} 0 0 0 {math.sin(half):.9f} {math.cos(half):.9f}\n"


def write_poses_tum(path: str | Path, poses: Iterable[Pose]) -> None:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w", encoding="utf-8") as handle:
        handle.write("# timestamp x y z qx qy qz qw\n")
        handle.writelines(tum_lines(poses))


def read_poses_csv(path: str | Path) -> list[Pose]:
    """Read a pose or ground-truth CSV (only the first five columns are required)."""
    path = Path(path)
    if not path.is_file():
        raise PoseFileError(f"{path}: file not found")
    try:
        with path.open(newline="", encoding="utf-8") as handle:
            reader = csv.DictReader(handle)
            missing = [c for c in CSV_COLUMNS[:5] if c not in (reader.fieldnames or [])]
            if missing:
                raise PoseFileError(
                    f"{path}: missing column(s) {', '.join(missing)}; expected header {','.join(CSV_COLUMNS[:6])}"
                )
            return [_pose_from_row(row, path, line) for line, row in enumerate(reader, start=2)]
    except UnicodeDecodeError as exc:
        raise PoseFileError(f"{path}: not a text CSV file") from exc


def _pose_from_row(row: dict[str, str], path: Path, line: int) -> Pose:
    def num(key: str) -> float | None:
        value = (row.get(key) or "").strip()
        if value == "":
            return None
        try:
            return float(value)
        except ValueError:
            raise PoseFileError(f"{path}:{line}: {key}: not a number: {value!r}") from None

    try:
        frame = int(row["frame"])
    except (TypeError, ValueError):
        raise PoseFileError(f"{path}:{line}: frame: not an integer: {row.get('frame')!r}") from None
    t = num("t")
    x, y, theta = num("x_m"), num("y_m"), num("theta_deg")
    status_text = (row.get("status") or "").strip()
    if status_text:
        try:
            status = PoseStatus(status_text)
        except ValueError:
            raise PoseFileError(f"{path}:{line}: status: unknown value {status_text!r}") from None
    else:
        status = PoseStatus.MEASURED if x is not None else PoseStatus.LOST
    si, sj = (row.get("square_i") or "").strip(), (row.get("square_j") or "").strip()
    square = (int(si), int(sj)) if si and sj else None
    anchored = (row.get("anchored") or "1").strip() not in ("0", "false", "False")
    return Pose(frame, t if t is not None else 0.0, x, y, theta, status, anchored, square)


def poses_to_arrays(poses: Sequence[Pose]) -> dict[str, np.ndarray]:
    """Columns as arrays (NaN where a frame has no pose): frame, t, x_m, y_m, theta_deg."""

    def col(get) -> np.ndarray:
        return np.array([np.nan if get(p) is None else get(p) for p in poses], dtype=np.float64)

    return {
        "frame": np.array([p.frame for p in poses], dtype=np.int64),
        "t": col(lambda p: p.t),
        "x_m": col(lambda p: p.x_m),
        "y_m": col(lambda p: p.y_m),
        "theta_deg": col(lambda p: p.theta_deg),
    }
