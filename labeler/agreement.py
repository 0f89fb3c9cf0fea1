"""Agreement between annotators: how well people reproduce each other's labels.

Per frame with two or more annotators: the spread (max - min) of x, y (mm)
and theta (deg) across them.  Per run: the mean, 95th percentile and max of
the pairwise absolute differences over every pair of annotators on every
frame — the label's own uncertainty, to read beside the error table (an
estimate cannot be scored more finely than people agree).  The difference of
two independent labels has sqrt(2) times one label's noise.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from itertools import combinations

import numpy as np

from groundgazer.geometry import wrap_deg
from labeler.records import LabelRecord, by_frame, mean_heading_deg


@dataclass(frozen=True)
class FrameAgreement:
    """Spread of one frame's labels across annotators: x, y in mm, theta in degrees."""

    frame: int
    annotators: tuple[str, ...]
    spread_x_mm: float
    spread_y_mm: float
    spread_theta_deg: float
    max_distance_mm: float  # largest distance between two annotators' positions

    def to_json(self) -> dict:
        return {
            "frame": self.frame,
            "annotators": list(self.annotators),
            "spread_x_mm": round(self.spread_x_mm, 4),
            "spread_y_mm": round(self.spread_y_mm, 4),
            "spread_theta_deg": round(self.spread_theta_deg, 4),
            "max_distance_mm": round(self.max_distance_mm, 4),
        }


@dataclass(frozen=True)
class PairStats:
    """mean, 95th percentile and max of absolute pairwise differences (NaN when there are no pairs)."""

    mean: float
    p95: float
    max: float

    @classmethod
    def of(cls, values: list[float]) -> PairStats:
        if not values:
            return cls(float("nan"), float("nan"), float("nan"))
        a = np.abs(np.asarray(values, dtype=np.float64))
        return cls(float(np.mean(a)), float(np.percentile(a, 95)), float(np.max(a)))

    def to_json(self) -> dict:
        return {
            k: (None if not np.isfinite(v) else round(v, 4))
            for k, v in (("mean", self.mean), ("p95", self.p95), ("max", self.max))
        }


@dataclass(frozen=True)
class RunAgreement:
    """Agreement over a run: per-frame spreads and pairwise statistics (x, y, distance in mm; theta in deg)."""

    frames: tuple[FrameAgreement, ...]
    n_labeled_frames: int
    n_pairs: int
    x_mm: PairStats
    y_mm: PairStats
    theta_deg: PairStats
    distance_mm: PairStats
    annotators: tuple[str, ...]

    @property
    def n_multi_frames(self) -> int:
        return len(self.frames)

    def to_json(self, *, worst: int | None = None) -> dict:
        frames = sorted(self.frames, key=lambda f: -f.max_distance_mm)
        if worst is not None:
            frames = frames[:worst]
        return {
            "annotators": list(self.annotators),
            "n_labeled_frames": self.n_labeled_frames,
            "n_multi_frames": self.n_multi_frames,
            "n_pairs": self.n_pairs,
            "pairwise": {
                "x_mm": self.x_mm.to_json(),
                "y_mm": self.y_mm.to_json(),
                "theta_deg": self.theta_deg.to_json(),
                "distance_mm": self.distance_mm.to_json(),
            },
            "frames": [f.to_json() for f in frames],
        }


def frame_agreement(frame: int, records: list[LabelRecord]) -> FrameAgreement:
    """Spread of ``records`` (one frame, any number of annotators)."""
    xs = np.array([r.x_m for r in records]) * 1000.0
    ys = np.array([r.y_m for r in records]) * 1000.0
    mean_theta = mean_heading_deg([r.theta_deg for r in records])
    thetas = np.array([wrap_deg(r.theta_deg - mean_theta) for r in records])
    distances = [
        float(np.hypot(a.x_m - b.x_m, a.y_m - b.y_m)) * 1000.0 for a, b in combinations(records, 2)
    ]
    return FrameAgreement(
        frame=frame,
        annotators=tuple(r.annotator for r in records),
        spread_x_mm=float(np.ptp(xs)),
        spread_y_mm=float(np.ptp(ys)),
        spread_theta_deg=float(np.ptp(thetas)),
        max_distance_mm=max(distances, default=0.0),
    )


def agreement(records: Iterable[LabelRecord]) -> RunAgreement:
    """Agreement of the active labels of one run (one label per annotator per frame)."""
    groups = by_frame(records)
    frames, dx, dy, dtheta, distance = [], [], [], [], []
    annotators: set[str] = set()
    for frame, group in groups.items():
        annotators.update(r.annotator for r in group)
        if len(group) < 2:
            continue
        frames.append(frame_agreement(frame, group))
        for a, b in combinations(group, 2):
            dx.append((a.x_m - b.x_m) * 1000.0)
            dy.append((a.y_m - b.y_m) * 1000.0)
            dtheta.append(float(wrap_deg(a.theta_deg - b.theta_deg)))
            distance.append(float(np.hypot(a.x_m - b.x_m, a.y_m - b.y_m)) * 1000.0)
    return RunAgreement(
        frames=tuple(frames),
        n_labeled_frames=len(groups),
        n_pairs=len(dx),
        x_mm=PairStats.of(dx),
        y_mm=PairStats.of(dy),
        theta_deg=PairStats.of(dtheta),
        distance_mm=PairStats.of(distance),
        annotators=tuple(sorted(annotators)),
    )
