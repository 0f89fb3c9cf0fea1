"""Which frame to offer a person next.

Order (each person sees every kept frame at most once, skipped frames not again):
1. frames nobody has labelled yet, spread over the run: the frame farthest
   (in position along the run's kept frames) from every labelled frame and
   from both ends, ties to the earlier frame — the middle first, then the
   quarters, and so on, so a short session still covers the whole drive;
2. then frames others have labelled, largest disagreement first: between
   annotators, or between a label and the frame's estimate.  A disagreement
   is scored in millimetres: max(position difference, heading difference x
   ``mm_per_deg``) (the default 2.5 mm per degree is the ratio of the paper's
   position and heading MAE).
Never a frame marked as impossible to label (``unlabelable``: laser invisible,
blurred, occluded; marked by anyone), whoever asks.  When none is left the offer
has ``frame`` None and reason ``done``.
"""

from __future__ import annotations

from collections.abc import Collection, Iterable, Mapping, Sequence
from dataclasses import dataclass
from itertools import combinations

import numpy as np

from groundgazer.geometry import wrap_deg
from groundgazer.poses import Pose
from labeler.records import LabelRecord, by_frame

MM_PER_DEG = 2.5


@dataclass(frozen=True)
class OfferCounts:
    kept: int  # frames that can be labelled (kept frames of the run)
    labeled: int  # frames with at least one active label
    labeled_by_annotator: int
    skipped: int
    remaining: int  # frames this annotator could still be offered
    unlabelable: int = 0  # frames marked as impossible to label (by anyone)

    def to_json(self) -> dict:
        return {
            "kept": self.kept,
            "labeled": self.labeled,
            "labeled_by_annotator": self.labeled_by_annotator,
            "skipped": self.skipped,
            "remaining": self.remaining,
            "unlabelable": self.unlabelable,
        }


@dataclass(frozen=True)
class FrameOffer:
    """The next frame for ``annotator`` (``frame`` None when done); ``disagreement_mm`` for reason ``disagreement``."""

    frame: int | None
    t: float | None
    reason: str  # unlabeled | disagreement | done
    disagreement_mm: float | None
    counts: OfferCounts

    def to_json(self) -> dict:
        return {
            "frame": self.frame,
            "t": self.t,
            "reason": self.reason,
            "disagreement_mm": None
            if self.disagreement_mm is None
            else round(self.disagreement_mm, 4),
            "counts": self.counts.to_json(),
        }


def disagreement_mm(
    a: Pose | LabelRecord, b: Pose | LabelRecord, *, mm_per_deg: float = MM_PER_DEG
) -> float:
    """max(position difference in mm, |heading difference| in deg x mm_per_deg)."""
    if (
        a.x_m is None
        or b.x_m is None
        or a.y_m is None
        or b.y_m is None
        or a.theta_deg is None
        or b.theta_deg is None
    ):
        return 0.0
    distance = float(np.hypot(a.x_m - b.x_m, a.y_m - b.y_m)) * 1000.0
    return max(distance, abs(float(wrap_deg(a.theta_deg - b.theta_deg))) * mm_per_deg)


def frame_disagreement_mm(
    labels: Sequence[LabelRecord], estimate: Pose | None, *, mm_per_deg: float = MM_PER_DEG
) -> float:
    """Largest disagreement among a frame's labels and between each label and the estimate."""
    worst = 0.0
    for a, b in combinations(labels, 2):
        worst = max(worst, disagreement_mm(a, b, mm_per_deg=mm_per_deg))
    if estimate is not None and estimate.has_pose:
        for label in labels:
            worst = max(worst, disagreement_mm(label, estimate, mm_per_deg=mm_per_deg))
    return worst


def spread_order(count: int, labeled_indices: Collection[int]) -> list[int]:
    """Indices 0..count-1 that are not labelled, farthest from the labelled ones (and both ends) first."""
    anchors = sorted({-1, count, *labeled_indices})
    free = [i for i in range(count) if i not in set(labeled_indices)]
    if not free:
        return []
    positions = np.asarray(free)
    order: list[int] = []
    nearest = _distance_to_anchors(positions, np.asarray(anchors))
    remaining = np.ones(len(free), dtype=bool)
    for _ in range(len(free)):
        candidates = np.where(remaining, nearest, -1)
        pick = int(
            np.argmax(candidates)
        )  # argmax returns the first maximum: ties go to the earlier frame
        order.append(free[pick])
        remaining[pick] = False
        nearest = np.minimum(nearest, np.abs(positions - free[pick]))
    return order


def _distance_to_anchors(positions: np.ndarray, anchors: np.ndarray) -> np.ndarray:
    right = np.searchsorted(anchors, positions)
    left = np.clip(right - 1, 0, len(anchors) - 1)
    right = np.clip(right, 0, len(anchors) - 1)
    return np.minimum(np.abs(positions - anchors[left]), np.abs(anchors[right] - positions))


def next_frame(
    kept: Sequence[tuple[int, float]],
    records: Iterable[LabelRecord],
    *,
    annotator: str,
    skip: Collection[int] = (),
    unlabelable: Collection[int] = (),
    estimates: Mapping[int, Pose] | None = None,
    mm_per_deg: float = MM_PER_DEG,
) -> FrameOffer:
    """The frame to offer ``annotator`` next among ``kept`` (frame, t) pairs in run order;
    never one in ``skip`` (this annotator's session) or ``unlabelable`` (anyone's mark)."""
    groups = by_frame(records)
    marked = set(unlabelable)
    skip_set = set(skip) - marked
    frames = [frame for frame, _ in kept]
    times = dict(kept)
    mine = {
        frame for frame, group in groups.items() if any(r.annotator == annotator for r in group)
    }
    labeled_indices = [index for index, frame in enumerate(frames) if frame in groups]
    eligible = [f for f in frames if f not in mine and f not in skip_set and f not in marked]
    counts = OfferCounts(
        kept=len(frames),
        labeled=sum(1 for f in frames if f in groups),
        labeled_by_annotator=sum(1 for f in frames if f in mine),
        skipped=sum(1 for f in frames if f in skip_set),
        remaining=len(eligible),
        unlabelable=sum(1 for f in frames if f in marked),
    )
    for index in spread_order(len(frames), labeled_indices):
        frame = frames[index]
        if frame not in skip_set and frame not in marked:
            return FrameOffer(frame, times[frame], "unlabeled", None, counts)
    scored = [
        (frame_disagreement_mm(groups[f], (estimates or {}).get(f), mm_per_deg=mm_per_deg), f)
        for f in eligible
        if f in groups
    ]
    if scored:
        score, frame = max(scored, key=lambda item: (item[0], -item[1]))
        return FrameOffer(frame, times[frame], "disagreement", score, counts)
    return FrameOffer(None, None, "done", None, counts)
