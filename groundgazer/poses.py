"""Poses and pose files (CSV ``frame,t,x_m,y_m,theta_deg,status,...`` and TUM): the pose codec.

A pose is (t, x, y, theta): seconds; metres in W, the crosshair centre;
degrees CCW from +x, wrapped to (-180, 180].  Every input frame has a row,
also frames without a pose (empty values; ``status`` says why).

``POSE_FIELDS`` is the one list of a pose's fields: the CSV header, the order of the
server's database columns and the JSON keys all come from it.  ``Pose.to_values`` /
``Pose.from_values`` convert to and from those values (a tuple in field order, as a
database row holds it), ``Pose.to_row`` gives the CSV cells, ``Pose.to_json`` the JSON
pose, ``tum_line`` a TUM line; ``Pose.anchored_by`` applies the anchor correction.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, replace
from enum import StrEnum
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from groundgazer.errors import PoseFileError
from groundgazer.geometry import wrap_deg

if TYPE_CHECKING:
    from groundgazer.floor import FloorMap
    from groundgazer.geometry import SE2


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


class FieldKind(StrEnum):
    """How a pose field's value is stored and written."""

    INT = "int"  # an integer; CSV and JSON as digits
    FLOAT = "float"  # a float; CSV with the field's ``csv_format``, JSON as ``repr``
    STATUS = "status"  # a ``PoseStatus`` value, stored as its text
    BOOL = "bool"  # CSV 1 / 0, JSON true / false


@dataclass(frozen=True)
class PoseField:
    """One field of a pose: a column of the pose CSV and of the ``pose`` table, a key of the
    JSON pose.  ``nullable``: the value may be missing (an empty cell, NULL, null); a nullable
    float that is not finite is written as missing in the CSV too.  ``part_of``: the ``Pose``
    attribute the field is one component of (``square`` = (square_i, square_j)); a component
    without its partner is no value."""

    name: str
    kind: FieldKind
    nullable: bool = False
    csv_format: str = ""  # format spec of a FLOAT cell, e.g. ".7f"
    part_of: str | None = None


# The one list of a pose's fields, in the order of the CSV header, the database columns and the
# JSON keys.  Fields that landed stay in place (scripts read the CSV by position); new ones go at
# the end, together with ``Pose``'s attribute and its place in ``to_values`` / ``from_values``.
POSE_FIELDS = (
    PoseField("frame", FieldKind.INT),
    PoseField("t", FieldKind.FLOAT, csv_format=".6f"),
    PoseField("x_m", FieldKind.FLOAT, nullable=True, csv_format=".7f"),
    PoseField("y_m", FieldKind.FLOAT, nullable=True, csv_format=".7f"),
    PoseField("theta_deg", FieldKind.FLOAT, nullable=True, csv_format=".5f"),
    PoseField("status", FieldKind.STATUS),
    PoseField("anchored", FieldKind.BOOL),
    PoseField("square_i", FieldKind.INT, nullable=True, part_of="square"),
    PoseField("square_j", FieldKind.INT, nullable=True, part_of="square"),
)
POSE_FIELD_NAMES = tuple(field.name for field in POSE_FIELDS)
CSV_COLUMNS = POSE_FIELD_NAMES  # the CSV header
TUM_HEADER = "# timestamp x y z qx qy qz qw\n"

# One pose's values in ``POSE_FIELDS`` order (what a database row holds).
PoseValues = tuple[
    int, float, float | None, float | None, float | None, str, bool, int | None, int | None
]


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

    def to_values(self) -> PoseValues:
        """The values in ``POSE_FIELDS`` order (``status`` as text), as a database row holds them."""
        square = self.square
        return (
            self.frame,
            self.t,
            self.x_m,
            self.y_m,
            self.theta_deg,
            str(self.status),
            bool(self.anchored),
            None if square is None else square[0],
            None if square is None else square[1],
        )

    @classmethod
    def from_values(cls, values: Sequence) -> Pose:
        """The pose of values in ``POSE_FIELDS`` order (a database row; ``status`` as text).
        Raises ValueError for an unknown status."""
        frame, t, x_m, y_m, theta_deg, status, anchored, square_i, square_j = values
        square = None if square_i is None or square_j is None else (square_i, square_j)
        return cls(frame, t, x_m, y_m, theta_deg, PoseStatus(status), bool(anchored), square)

    def to_row(self) -> dict[str, str]:
        """The CSV cells, keyed by ``CSV_COLUMNS``."""
        return dict(zip(POSE_FIELD_NAMES, csv_cells(self.to_values()), strict=True))

    def to_json(self) -> dict:
        """The JSON pose: the values keyed by ``POSE_FIELD_NAMES`` (None -> null)."""
        return dict(zip(POSE_FIELD_NAMES, self.to_values(), strict=True))

    def anchored_by(self, T_world_start: SE2, floor: FloorMap) -> Pose:
        """This pose in the world frame W once the run is anchored: ``T_world_start`` maps the
        start frame (the frame of reference of unanchored poses) to W.

        An anchored pose comes back unchanged.  An unanchored one with a pose gets
        ``p_W = T_world_start.apply(p)``, ``theta + T_world_start.angle_deg`` (wrapped to
        (-180, 180]), ``anchored`` True and the square its new position lies in,
        ``floor.square_of(p_W)``.  That square is on the floor's unbounded lattice, also when it
        is off the mapped grid: the localizer's anchored poses, the simulator's truth and the
        metrics' wrong-square check name squares so, and the revised pose must equal the pose the
        localizer would have given had it been anchored then (the CSV of ``groundgazer localize``
        and the server's revised rows agree).  An unanchored pose without a pose (lost,
        unreadable) only becomes anchored: no values, no square.
        """
        if self.anchored:
            return self
        if self.x_m is None or self.y_m is None or self.theta_deg is None:
            return Pose(self.frame, self.t, None, None, None, self.status, True, None)
        xy = T_world_start.apply(np.array([[self.x_m, self.y_m]]))[0]
        theta = float(wrap_deg(self.theta_deg + T_world_start.angle_deg))
        square = floor.square_of(xy)
        return Pose(
            self.frame, self.t, float(xy[0]), float(xy[1]), theta, self.status, True, square
        )


def csv_cells(values: Sequence) -> list[str]:
    """The CSV cells of one pose's values (``POSE_FIELDS`` order, as ``Pose.to_values``): empty
    for a missing value and for a nullable float that is not finite."""
    cells = []
    for field, value in zip(POSE_FIELDS, values, strict=True):
        if value is None:
            cells.append("")
        elif field.kind is FieldKind.FLOAT:
            if field.nullable and not math.isfinite(value):
                cells.append("")
            else:
                cells.append(format(value, field.csv_format))
        elif field.kind is FieldKind.BOOL:
            cells.append("1" if value else "0")
        else:
            cells.append(str(value))
    return cells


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


def tum_line(t: float, x_m: float, y_m: float, theta_deg: float) -> str:
    """One TUM trajectory line ``t x y z qx qy qz qw`` (z = 0, yaw-only quaternion)."""
    half = math.radians(theta_deg or 0.0) / 2  # ``or``: -0.0 turns into +0.0, so qz is never -0
    return f"{t:.6f} {x_m:.7f} {y_m:.7f} 0 0 0 {math.sin(half):.9f} {math.cos(half):.9f}\n"


def tum_lines(poses: Iterable[Pose]) -> Iterable[str]:
    """TUM trajectory lines (``tum_line``) of the frames with a pose."""
    for pose in poses:
        if pose.x_m is not None and pose.y_m is not None and pose.theta_deg is not None:
            yield tum_line(pose.t, pose.x_m, pose.y_m, pose.theta_deg)


def write_poses_tum(path: str | Path, poses: Iterable[Pose]) -> None:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w", encoding="utf-8") as handle:
        handle.write(TUM_HEADER)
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
