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


class PoseReason(StrEnum):
    """Why a pose is less than a normal measurement ("" when it is one).  Words of [a-z_]
    only (the CSV cell needs no quoting)."""

    NONE = ""
    AMBIGUOUS = "ambiguous"  # measured, but the motion allows several squares and no marker
    # was in view: relative to this frame (anchored 0) until a marker anchors it
    INCONSISTENT = "inconsistent"  # measured, but no square fits the robot's motion: relative
    NO_FLOOR = "no_floor"  # nothing like a chessboard in view (covered, dark, off the mat)
    NO_LATTICE = "no_lattice"  # a chessboard, but too few corners for the local fit
    NO_LASER = "no_laser"  # the lattice, but no crosshair (laser off, faint, occluded)
    MARKER_ONLY = "marker_only"  # no lattice measurement, a marker was read


class FieldKind(StrEnum):
    """How a pose field's value is stored and written."""

    INT = "int"  # an integer; CSV and JSON as digits
    FLOAT = "float"  # a float; CSV with the field's ``csv_format``, JSON as ``repr``
    STATUS = "status"  # a ``PoseStatus`` value, stored as its text
    BOOL = "bool"  # CSV 1 / 0, JSON true / false
    REASON = "reason"  # a ``PoseReason`` value, stored as its text ("" for none)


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
    # one-sigma errors (docs/localizer.md, "Uncertainty"); empty without a pose
    PoseField("sigma_x_mm", FieldKind.FLOAT, nullable=True, csv_format=".4f"),
    PoseField("sigma_y_mm", FieldKind.FLOAT, nullable=True, csv_format=".4f"),
    PoseField("sigma_theta_deg", FieldKind.FLOAT, nullable=True, csv_format=".5f"),
    PoseField("reason", FieldKind.REASON),
)
POSE_FIELD_NAMES = tuple(field.name for field in POSE_FIELDS)
CSV_COLUMNS = POSE_FIELD_NAMES  # the CSV header
TUM_HEADER = "# timestamp x y z qx qy qz qw\n"

# One pose's values in ``POSE_FIELDS`` order (what a database row holds).
PoseValues = tuple[
    int,
    float,
    float | None,
    float | None,
    float | None,
    str,
    bool,
    int | None,
    int | None,
    float | None,
    float | None,
    float | None,
    str,
]
# Where times and sigmas are made they are rounded (``rounded_time``; the localizer's sigmas to
# 0.1 um and 0.01 millidegree): frame / fps is 10.319999999999999 in binary, and JSON writes repr.
T_DECIMALS = 6


@dataclass(frozen=True)
class Pose:
    """One frame's pose.  ``anchored`` is False until a marker has fixed the square identity
    (before that the pose is relative to the start, which is taken as [0, 0, 0]).
    ``sigma_*``: its one-sigma errors (None: not estimated); ``reason``: why it is less than a
    normal measurement."""

    frame: int
    t: float
    x_m: float | None
    y_m: float | None
    theta_deg: float | None
    status: PoseStatus
    anchored: bool = True
    square: tuple[int, int] | None = None
    sigma_x_mm: float | None = None
    sigma_y_mm: float | None = None
    sigma_theta_deg: float | None = None
    reason: PoseReason = PoseReason.NONE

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
            self.sigma_x_mm,
            self.sigma_y_mm,
            self.sigma_theta_deg,
            str(self.reason),
        )

    @classmethod
    def from_values(cls, values: Sequence) -> Pose:
        """The pose of values in ``POSE_FIELDS`` order (a database row; ``status`` as text).
        Raises ValueError for an unknown status."""
        (frame, t, x_m, y_m, theta_deg, status, anchored, square_i, square_j) = values[:9]
        sigma_x, sigma_y, sigma_theta, reason = values[9:]
        square = None if square_i is None or square_j is None else (square_i, square_j)
        return cls(
            frame,
            t,
            x_m,
            y_m,
            theta_deg,
            PoseStatus(status),
            bool(anchored),
            square,
            sigma_x,
            sigma_y,
            sigma_theta,
            PoseReason(reason or ""),
        )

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
            return replace(self, anchored=True, square=None)
        xy = T_world_start.apply(np.array([[self.x_m, self.y_m]]))[0]
        theta = float(wrap_deg(self.theta_deg + T_world_start.angle_deg))
        sigma_x, sigma_y = _turned_sigmas(self.sigma_x_mm, self.sigma_y_mm, T_world_start.angle_deg)
        return replace(
            self,
            x_m=float(xy[0]),
            y_m=float(xy[1]),
            theta_deg=theta,
            anchored=True,
            square=floor.square_of(xy),
            sigma_x_mm=sigma_x,
            sigma_y_mm=sigma_y,
        )


def rounded_time(t: float) -> float:
    """A time stamp rounded to the microsecond (as the CSV writes it), so JSON shows 10.32,
    not 10.319999999999999."""
    return round(t, T_DECIMALS) if math.isfinite(t) else t


def _turned_sigmas(
    sigma_x: float | None, sigma_y: float | None, angle_deg: float
) -> tuple[float | None, float | None]:
    """The axes' sigmas in a frame turned by ``angle_deg`` (exact for quarter turns, where the
    axes swap; the anchor correction is one)."""
    if sigma_x is None or sigma_y is None:
        return sigma_x, sigma_y
    c, s = abs(math.cos(math.radians(angle_deg))), abs(math.sin(math.radians(angle_deg)))
    return math.hypot(c * sigma_x, s * sigma_y), math.hypot(s * sigma_x, c * sigma_y)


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
    reason_text = (row.get("reason") or "").strip()
    try:
        reason = PoseReason(reason_text)
    except ValueError:
        raise PoseFileError(f"{path}:{line}: reason: unknown value {reason_text!r}") from None
    return Pose(
        frame,
        t if t is not None else 0.0,
        x,
        y,
        theta,
        status,
        anchored,
        square,
        num("sigma_x_mm"),
        num("sigma_y_mm"),
        num("sigma_theta_deg"),
        reason,
    )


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
