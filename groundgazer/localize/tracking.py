"""``Tracker``: square identity over a drive, from markers and from motion, never guessed.

The lattice measures the crosshair modulo one square and the heading modulo a
quarter turn.  The tracker supplies the grid symmetry (``GridAlignment``):

- **from motion** only when the robot's motion since the last measured pose
  allows exactly one symmetry (``identity.candidate_alignments`` inside the
  bound of ``motion.MotionHistory.predict``: top speed, acceleration and turn
  rate of the rig, the time since the last pose, the colour of the crosshair's
  square and, in the world, the floor map's extent);
- **from a marker**, searched while not anchored, whenever motion leaves the
  square open (several candidates: a long gap, dropped frames) or contradicts
  the measurement (none), and every ``marker_every`` frames;
- otherwise the pose starts a new **relative segment**: measured exactly, but
  relative to this frame (``anchored=False``, reason ``ambiguous`` or
  ``inconsistent``) until a marker anchors the segment.  Anchoring yields the
  correction ``T_world_segment`` for the segment's earlier poses.

A velocity is never computed across a re-anchoring: a marker that contradicts
the track restarts the motion history and is reported as an event.  The
tracker sees no pixels: ``Observation`` in, world pose out, so every gap
pattern can be tested without rendering a frame.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from groundgazer.floor import FloorMap
from groundgazer.geometry import SE2
from groundgazer.localize.identity import (
    Candidate,
    ColourRule,
    GridAlignment,
    Observation,
    candidate_alignments,
    origin_dark_of,
)
from groundgazer.localize.motion import MotionHistory, MotionLimits, Prediction, TrackPoint
from groundgazer.poses import PoseReason, PoseStatus

log = logging.getLogger(__name__)

START = GridAlignment(0, (0, 0))
# The measurement's own error inside the motion bound (a few sigma of a bad frame).
MEASUREMENT_MARGIN_M = 0.003
MEASUREMENT_MARGIN_DEG = 2.0

AMBIGUOUS, INCONSISTENT = PoseReason.AMBIGUOUS, PoseReason.INCONSISTENT

MarkerLookup = Callable[[], GridAlignment | None]


@dataclass
class Segment:
    """A run of poses in one frame of reference; ``T_world_segment`` once anchored."""

    start_frame: int
    rule: ColourRule
    T_world_segment: SE2 | None = None

    @property
    def anchored(self) -> bool:
        return self.T_world_segment is not None


@dataclass(frozen=True)
class TrackedPose:
    """What the tracker made of one measured frame.

    ``xy_m`` (2,), ``theta_deg``: the pose in the current frame of reference (the world
    when ``anchored``); ``alignment``: the symmetry used; ``status`` measured (a marker in
    this frame) or tracked; ``reason``: why the pose is relative (``AMBIGUOUS``,
    ``INCONSISTENT``) or ""; ``correction`` / ``from_frame``: set when this frame anchored a
    segment (T_world_segment for the poses of frames ``from_frame`` up to this one);
    ``searched_markers``: the marker lookup ran; ``events``: messages for the user.
    """

    xy_m: np.ndarray
    theta_deg: float
    alignment: GridAlignment
    status: PoseStatus
    anchored: bool
    reason: PoseReason = PoseReason.NONE
    correction: SE2 | None = None
    from_frame: int | None = None
    searched_markers: bool = False
    events: tuple[str, ...] = ()


class Tracker:
    """Square identity over a drive (see the module docstring).  Call ``update`` once per
    measured frame and ``predict`` for frames without a measurement, in time order."""

    def __init__(
        self,
        floor: FloorMap,
        limits: MotionLimits,
        *,
        marker_every: int = 10,
        use_parity: bool = True,
    ) -> None:
        self.floor = floor
        self.limits = limits
        self.marker_every = marker_every
        self.use_parity = use_parity
        self.segments: list[Segment] = []
        self._history = MotionHistory(limits)
        self._frames_since_marker = 10**9

    @property
    def anchored(self) -> bool:
        """The current frame of reference is the world."""
        return bool(self.segments) and self.segments[-1].anchored

    @property
    def segment_index(self) -> int:
        """Index of the current segment in ``segments`` (-1 before the first pose)."""
        return len(self.segments) - 1

    def searches_next(self) -> bool:
        """The next measured frame looks for a marker whatever it shows (no segment yet, an
        unanchored one, or ``marker_every`` frames since the last search); a frame whose
        square the motion leaves open searches too, which only its measurement tells."""
        segment = self.segments[-1] if self.segments else None
        return (
            segment is None
            or not segment.anchored
            or self._frames_since_marker >= self.marker_every
        )

    def predict(self, t: float) -> Prediction | None:
        """The motion model's pose at ``t`` in the current frame of reference."""
        return self._history.predict(t) if self.segments else None

    def update(
        self,
        frame: int,
        t: float,
        observation: Observation,
        *,
        sigma_m: float,
        sigma_deg: float,
        find_marker: MarkerLookup,
    ) -> TrackedPose:
        """Place one measured frame: ``observation`` in its own lattice, its one-sigma errors
        (``sigma_m`` position, ``sigma_deg`` heading); ``find_marker()`` returns the alignment a
        marker in this frame gives (or None) and is called only when it is needed."""
        s = self.floor.square_size_m
        segment = self.segments[-1] if self.segments else None
        prediction = self.predict(t)
        candidates = self._candidates(observation, prediction, segment)
        tracked = (
            candidates[0].alignment if candidates is not None and len(candidates) == 1 else None
        )

        marker = None
        searched = self.searches_next() or tracked is None
        if searched:
            marker = find_marker()
            self._frames_since_marker = 0
        self._frames_since_marker += 1

        events: list[str] = []
        reason = PoseReason.NONE
        if tracked is not None:
            alignment = tracked
        elif segment is not None and segment.anchored and marker is not None:
            alignment = marker  # the marker settles what the motion left open
            if candidates is not None and all(c.alignment != marker for c in candidates):
                since = prediction.since_s if prediction is not None else 0.0
                events.append(
                    f"frame {frame}: a marker puts the robot where it cannot have driven in the "
                    f"{since:.2f} s since the last pose; restarting the motion history"
                )
                self._history.clear()
        else:
            if segment is not None:  # no prediction (time went back), or several / no squares fit
                reason = INCONSISTENT if candidates == [] else AMBIGUOUS
            # after a gap the robot's own twist still holds; not after a contradiction
            segment = self._new_segment(frame, observation, keep_twist=reason == AMBIGUOUS)
            alignment = START
        assert segment is not None  # a tracked alignment comes from the current segment

        correction = from_frame = None
        status = PoseStatus.TRACKED
        if marker is not None:
            status, reason = PoseStatus.MEASURED, PoseReason.NONE
            if not segment.anchored:
                correction = alignment.correction_to(marker, s)
                segment.T_world_segment = correction
                segment.rule = ColourRule(floor=self.floor)
                from_frame = segment.start_frame
                self._history.transform(correction)
                log.info(
                    "frame %d: anchored the segment from frame %d: %s",
                    frame,
                    from_frame,
                    correction,
                )
            elif alignment != marker:
                events.append(
                    f"frame {frame}: marker disagrees with tracking ({marker} vs {alignment}); "
                    "re-anchoring and restarting the motion history"
                )
                self._history.clear()
            alignment = marker
        for message in events:
            log.warning("%s", message)

        xy = alignment.world_from_lattice(observation.centre_lattice[None], s)[0]
        theta = alignment.heading_deg(observation.heading_lattice_deg)
        self._history.add(TrackPoint(t, xy, theta, sigma_m, sigma_deg))
        return TrackedPose(
            xy,
            theta,
            alignment,
            status,
            segment.anchored,
            reason,
            correction,
            from_frame,
            searched,
            tuple(events),
        )

    def _candidates(
        self, observation: Observation, prediction: Prediction | None, segment: Segment | None
    ) -> list[Candidate] | None:
        if prediction is None or segment is None:
            return None
        rule = segment.rule if self.use_parity else ColourRule()
        return candidate_alignments(
            observation,
            predicted_m=prediction.xy_m,
            predicted_deg=prediction.theta_deg,
            reach_m=prediction.reach_m + MEASUREMENT_MARGIN_M,
            reach_deg=prediction.reach_deg + MEASUREMENT_MARGIN_DEG,
            square_m=self.floor.square_size_m,
            rule=rule,
            floor=self.floor if segment.anchored else None,
        )

    def _new_segment(self, frame: int, observation: Observation, *, keep_twist: bool) -> Segment:
        """Start a relative frame of reference at this frame (the lattice of ``observation``)."""
        rule = ColourRule(origin_dark=origin_dark_of(observation, START, self.floor.square_size_m))
        segment = Segment(frame, rule)
        self.segments.append(segment)
        self._history.restart(keep_twist=keep_twist)
        return segment
