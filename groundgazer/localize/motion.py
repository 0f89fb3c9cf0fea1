"""The robot's motion between frames: what it can do (limits) and where it is likely to be.

Square identity between markers comes from tracking: the lattice gives the
position modulo one square, the motion model says which square.  That is only
safe while the model can *bound* where the robot may be: a wrong square is a
confident error of a whole square (167 mm), so the bound must hold for any
drive the robot is able to do, not only for typical ones.

``MotionHistory`` keeps the last measured poses of one frame of reference (the
world once anchored, else a relative segment).  ``predict(t)`` extrapolates a
constant twist -- constant speed and turn rate, the velocity vector turning
with the heading (exact for any point of a rigid body that moves on a circle,
the crosshair included, wherever the centre of rotation is) -- and gives

- ``reach_m`` / ``reach_deg``: a hard bound of the prediction error from the
  robot's limits (``MotionLimits``: top speed, acceleration, turn rate and
  turn acceleration), used to decide whether the nearest square is the only
  one possible;
- ``sigma_m`` / ``sigma_deg``: the one-sigma error a predicted pose reports,
  from a typical acceleration (half the limit) rather than the worst case.

Without a velocity (one pose since the last reset, or the last two too far
apart in time) the bound is what top speed and turn rate allow in the time
since the last pose.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from groundgazer.geometry import SE2, wrap_deg
from groundgazer.rig import Rig

# Velocity from two poses further apart than this is not trusted (a gap: the robot may have
# stopped, turned back, ...); the bound then falls back to top speed.
MAX_VELOCITY_BASELINE_S = 1.0


@dataclass(frozen=True)
class MotionLimits:
    """What the robot can do.  The defaults suit the small lab robots this camera works for
    (it blurs beyond ~1 m/s); a rig declares its own robot's in its ``motion`` section
    (docs/rig.md): the tighter they are, the longer a gap tracking bridges without a marker."""

    max_speed_mps: float = 1.0
    max_accel_mps2: float = 1.0
    max_turn_rate_dps: float = 180.0
    max_turn_accel_dps2: float = 360.0

    def __post_init__(self) -> None:
        for name in ("max_speed_mps", "max_accel_mps2", "max_turn_rate_dps", "max_turn_accel_dps2"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
                raise ValueError(f"motion.{name}: expected a positive number, got {value!r}")

    @classmethod
    def from_rig(cls, rig: Rig, default: MotionLimits | None = None) -> MotionLimits:
        """The rig's ``motion`` section over ``default`` (unknown keys are refused)."""
        base = default or cls()
        section = rig.extra.get("motion")
        if section is None:
            return base
        if not isinstance(section, dict):
            raise ValueError(f"motion: expected a mapping, got {type(section).__name__}")
        known = {f for f in cls.__dataclass_fields__}
        unknown = sorted(set(section) - known)
        if unknown:
            raise ValueError(
                f"motion: unknown key(s) {', '.join(unknown)}; expected {', '.join(sorted(known))}"
            )
        values = {f: float(section.get(f, getattr(base, f))) for f in known}
        return cls(**values)


@dataclass(frozen=True)
class TrackPoint:
    """A measured pose in the history's frame of reference (metres, degrees, seconds)."""

    t: float
    xy_m: np.ndarray  # (2,)
    theta_deg: float
    sigma_m: float  # one-sigma position error (the larger axis)
    sigma_deg: float


@dataclass(frozen=True)
class Prediction:
    """Where the robot is expected at ``t``: ``xy_m`` (2,), ``theta_deg``; ``reach_m`` /
    ``reach_deg`` bound the error (the robot cannot be further off), ``sigma_m`` /
    ``sigma_deg`` are its one-sigma error; ``velocity_known``: False when only the
    last position is known (then the bound comes from top speed and turn rate)."""

    t: float
    xy_m: np.ndarray
    theta_deg: float
    reach_m: float
    reach_deg: float
    sigma_m: float
    sigma_deg: float
    velocity_known: bool
    since_s: float  # time since the last measured pose


@dataclass(frozen=True)
class _Twist:
    """The robot's motion at the last pose: velocity (2,) m/s in the history's frame, turn rate,
    the time over which the robot may have changed it since it was measured (half the baseline
    of its two poses, plus its age when carried over a restart), and its noise."""

    velocity_mps: np.ndarray
    omega_dps: float
    spread_s: float
    sigma_v: float
    sigma_omega: float  # rad/s


@dataclass(frozen=True)
class _CarriedTwist:
    """A twist kept over a restart of the history, in the robot's own frame (frame-free)."""

    t: float
    velocity_body_mps: np.ndarray
    omega_dps: float
    spread_s: float
    sigma_v: float
    sigma_omega: float


class MotionHistory:
    """The last measured poses of one frame of reference; ``predict`` extrapolates them.

    ``restart(keep_twist=True)`` starts a new frame of reference (a relative segment after a
    gap) but keeps the robot's twist in its own frame, which does not depend on the frame of
    reference: the first pose of the new frame then still has a velocity, with the
    uncertainty of its age.
    """

    def __init__(self, limits: MotionLimits, *, size: int = 3) -> None:
        self.limits = limits
        self._points: deque[TrackPoint] = deque(maxlen=size)
        self._carried: _CarriedTwist | None = None

    def __len__(self) -> int:
        return len(self._points)

    @property
    def last(self) -> TrackPoint | None:
        return self._points[-1] if self._points else None

    def clear(self) -> None:
        """Forget everything (the poses contradicted a marker, or time went back)."""
        self._points.clear()
        self._carried = None

    def restart(self, *, keep_twist: bool) -> None:
        """Start a new frame of reference; with ``keep_twist`` the robot's twist carries over."""
        if not keep_twist:
            self.clear()
            return
        twist, last = self._twist(), self.last
        if twist is not None and last is not None:
            self._carried = _CarriedTwist(
                last.t,
                _rotate(twist.velocity_mps, -last.theta_deg),
                twist.omega_dps,
                twist.spread_s,
                twist.sigma_v,
                twist.sigma_omega,
            )
        self._points.clear()

    def add(self, point: TrackPoint) -> None:
        """Append a measured pose; a pose earlier than the last one starts the history anew."""
        if self._points and point.t <= self._points[-1].t:
            self.clear()
        self._points.append(point)

    def transform(self, T: SE2) -> None:
        """Move the history rigidly into another frame (anchoring a segment keeps its velocity)."""
        moved = [
            TrackPoint(
                p.t,
                T.apply(p.xy_m[None])[0],
                float(wrap_deg(p.theta_deg + T.angle_deg)),
                p.sigma_m,
                p.sigma_deg,
            )
            for p in self._points
        ]
        self._points.clear()
        self._points.extend(moved)

    def predict(self, t: float) -> Prediction | None:
        """The pose at ``t`` (None without history, or for a time before the last pose)."""
        if not self._points:
            return None
        last = self._points[-1]
        dt = float(t) - last.t
        if not math.isfinite(dt) or dt < 0:
            return None
        lim = self.limits
        twist = self._twist()
        if twist is None:
            reach_m = lim.max_speed_mps * dt + 3.0 * last.sigma_m
            reach_deg = min(180.0, lim.max_turn_rate_dps * dt + 3.0 * last.sigma_deg)
            return Prediction(
                float(t),
                last.xy_m.copy(),
                last.theta_deg,
                reach_m,
                reach_deg,
                reach_m / 2.0,
                reach_deg / 2.0,
                velocity_known=False,
                since_s=dt,
            )
        xy = last.xy_m + _arc(twist.velocity_mps, math.radians(twist.omega_dps), dt)
        theta = float(wrap_deg(last.theta_deg + twist.omega_dps * dt))
        speed = float(np.hypot(*twist.velocity_mps))
        a, alpha = lim.max_accel_mps2, math.radians(lim.max_turn_accel_dps2)
        # Worst case: the twist is off by what the limits allow over its spread, then the robot
        # accelerates as hard as it can for dt.  A heading error makes a lateral error of
        # speed * heading error, integrated over dt.
        dv = 3.0 * twist.sigma_v + a * twist.spread_s
        domega = 3.0 * twist.sigma_omega + alpha * twist.spread_s
        reach_m = (
            3.0 * last.sigma_m
            + dv * dt
            + 0.5 * a * dt * dt
            + speed * (0.5 * domega * dt * dt + alpha * dt**3 / 6.0)
        )
        reach_deg = min(
            180.0, 3.0 * last.sigma_deg + math.degrees(domega * dt + 0.5 * alpha * dt * dt)
        )
        # One sigma: a typical acceleration of half the limit, the same propagation.
        a_typ, alpha_typ = 0.5 * a, 0.5 * alpha
        sv = math.hypot(twist.sigma_v, a_typ * twist.spread_s)
        so = math.hypot(twist.sigma_omega, alpha_typ * twist.spread_s)
        sigma_m = math.sqrt(
            last.sigma_m**2
            + (sv * dt) ** 2
            + (0.5 * a_typ * dt * dt) ** 2
            + (speed * (0.5 * so * dt * dt + alpha_typ * dt**3 / 6.0)) ** 2
        )
        sigma_deg = math.sqrt(
            last.sigma_deg**2 + math.degrees(so * dt + 0.5 * alpha_typ * dt * dt) ** 2
        )
        return Prediction(
            float(t),
            xy,
            theta,
            reach_m,
            reach_deg,
            sigma_m,
            sigma_deg,
            velocity_known=True,
            since_s=dt,
        )

    def _twist(self) -> _Twist | None:
        """The twist at the last pose: from the last two poses, else one carried over a restart."""
        last = self.last
        if last is None:
            return None
        if len(self._points) >= 2:
            measured = self._twist_from(self._points[-2], last)
            if measured is not None:
                return measured
        carried = self._carried
        if carried is None or len(self._points) != 1 or last.t < carried.t:
            return None
        age = last.t - carried.t
        if age > MAX_VELOCITY_BASELINE_S:
            return None
        return _Twist(
            _rotate(carried.velocity_body_mps, last.theta_deg),
            carried.omega_dps,
            carried.spread_s + age,
            carried.sigma_v,
            carried.sigma_omega,
        )

    def _twist_from(self, p0: TrackPoint, p1: TrackPoint) -> _Twist | None:
        """The twist at ``p1`` of a constant-twist motion through both poses (None if implausible)."""
        baseline = p1.t - p0.t
        if not 0 < baseline <= MAX_VELOCITY_BASELINE_S:
            return None
        omega_dps = float(wrap_deg(p1.theta_deg - p0.theta_deg)) / baseline
        # chord = arc(v0, omega, baseline); the velocity turns with the heading: v1 = R(omega b) v0
        v0 = np.linalg.solve(_arc_matrix(math.radians(omega_dps), baseline), p1.xy_m - p0.xy_m)
        v1 = _rotate(v0, omega_dps * baseline)
        lim = self.limits
        if np.hypot(*v1) > 1.2 * lim.max_speed_mps or abs(omega_dps) > 1.2 * lim.max_turn_rate_dps:
            return None  # faster than the robot can go: the two poses do not belong together
        sigma_v = math.sqrt(p0.sigma_m**2 + p1.sigma_m**2) / baseline
        sigma_omega = math.radians(math.sqrt(p0.sigma_deg**2 + p1.sigma_deg**2)) / baseline
        return _Twist(v1, omega_dps, 0.5 * baseline, sigma_v, sigma_omega)


def _rotate(v: np.ndarray, angle_deg: float) -> np.ndarray:
    a = math.radians(angle_deg)
    c, s = math.cos(a), math.sin(a)
    return np.array([c * v[0] - s * v[1], s * v[0] + c * v[1]])


def _arc_matrix(omega_rad_s: float, dt: float) -> np.ndarray:
    """M with displacement = M @ v0 for a velocity v0 turning at omega for dt."""
    turn = omega_rad_s * dt
    if abs(turn) < 1e-6:
        return np.array([[dt, -0.5 * turn * dt], [0.5 * turn * dt, dt]])
    s, c = math.sin(turn), math.cos(turn)
    return np.array([[s, -(1.0 - c)], [1.0 - c, s]]) / omega_rad_s


def _arc(v: np.ndarray, omega_rad_s: float, dt: float) -> np.ndarray:
    return _arc_matrix(omega_rad_s, dt) @ v
