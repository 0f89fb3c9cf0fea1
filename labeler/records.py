"""Stored labels as plain values (no database here), and the per-frame truth made from them.

``LabelRecord`` is what the offering and agreement code needs of a stored
label; the server turns its table rows into these.  For scoring, the labels
of one frame become ONE truth pose: the mean of the annotators' positions and
the circular mean of their headings (``consensus_poses``).  Averaging, rather
than scoring each annotator separately, keeps every frame's weight equal and
makes the truth less noisy; the annotators' spread is reported beside the
table (``labeler.agreement``) as the labels' own uncertainty.
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np

from groundgazer.floor import FloorMap
from groundgazer.geometry import wrap_deg
from groundgazer.poses import Pose, PoseStatus


@dataclass(frozen=True)
class LabelRecord:
    """One annotator's active label of one frame: metres in W, degrees CCW from +x."""

    frame: int
    annotator: str
    x_m: float
    y_m: float
    theta_deg: float
    t: float = 0.0
    label_id: int | None = None


def by_frame(records: Iterable[LabelRecord]) -> dict[int, list[LabelRecord]]:
    """Group labels by frame number (frames in ascending order)."""
    groups: dict[int, list[LabelRecord]] = defaultdict(list)
    for record in records:
        groups[record.frame].append(record)
    return dict(sorted(groups.items()))


def mean_heading_deg(headings_deg: Sequence[float]) -> float:
    """Circular mean of headings (degrees), wrapped to (-180, 180]."""
    angles = np.radians(np.asarray(headings_deg, dtype=np.float64))
    return float(wrap_deg(np.degrees(np.arctan2(np.mean(np.sin(angles)), np.mean(np.cos(angles))))))


def consensus_poses(records: Iterable[LabelRecord], *, floor: FloorMap | None = None) -> list[Pose]:
    """One truth Pose per labelled frame: mean position and circular-mean heading of its annotators."""
    poses = []
    for frame, group in by_frame(records).items():
        x = float(np.mean([r.x_m for r in group]))
        y = float(np.mean([r.y_m for r in group]))
        theta = mean_heading_deg([r.theta_deg for r in group])
        square = floor.square_of(np.array([x, y])) if floor is not None else None
        poses.append(Pose(frame, group[0].t, x, y, theta, PoseStatus.MEASURED, True, square))
    return poses
