"""Scoring estimates against truth (simulator ground truth or hand labels), as the paper's Table I.

Errors (DESIGN.md): e_x = x_est - x_true, e_y likewise, e_theta =
wrap(theta_est - theta_true).  Per axis: bias = mean(e), MAE = mean|e|, 95th
and 99th percentile of |e|, max |e|; x and y reported in millimetres, theta
in degrees.  Coverage = frames with a pose / frames.  Frames are matched by
frame number; a truth frame without an estimate counts as a frame without a
pose.

A *wrong square* is an identity error: the estimate names another square than
the truth AND is off by more than ``WRONG_SQUARE_MIN_ERROR_M`` (10 mm).  A
crosshair a fraction of a millimetre from a square's edge may be estimated
just across it; that is a position error, already in the table, not a wrong
square (an identity error is off by a whole square, about 167 mm).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from groundgazer.floor import FloorMap
from groundgazer.geometry import wrap_deg
from groundgazer.poses import Pose, PoseStatus

# Table I of the paper (real robot, hand labels): bias, MAE, 95th, 99th, max.
PAPER_TABLE_I = {
    "x": (-0.03, 0.92, 2.62, 5.03, 6.44),
    "y": (0.02, 0.69, 1.89, 3.02, 3.70),
    "theta": (-0.05, 0.36, 0.87, 1.30, 1.39),
}
STAT_NAMES = ("bias", "mae", "p95", "p99", "max")
WRONG_SQUARE_MIN_ERROR_M = 0.01


@dataclass(frozen=True)
class FrameErrors:
    """Per-frame errors of one estimate against one truth, over the truth's frames.

    Arrays have shape (N,); errors are NaN where the estimate has no pose.
    ``e_x_m``/``e_y_m`` in metres, ``e_theta_deg`` in degrees.
    """

    frame: np.ndarray
    t: np.ndarray
    e_x_m: np.ndarray
    e_y_m: np.ndarray
    e_theta_deg: np.ndarray
    wrong_square: np.ndarray
    status: tuple[str, ...]
    # the estimate's one-sigma errors (NaN where it gives none): metres, degrees
    sigma_x_m: np.ndarray
    sigma_y_m: np.ndarray
    sigma_theta_deg: np.ndarray

    def __post_init__(self) -> None:
        n = len(self.frame)
        for name in (
            "t",
            "e_x_m",
            "e_y_m",
            "e_theta_deg",
            "wrong_square",
            "sigma_x_m",
            "sigma_y_m",
            "sigma_theta_deg",
        ):
            if getattr(self, name).shape != (n,):
                raise ValueError(
                    f"FrameErrors.{name}: expected shape ({n},), got {getattr(self, name).shape}"
                )
        if len(self.status) != n:
            raise ValueError(f"FrameErrors.status: expected {n} entries, got {len(self.status)}")

    @property
    def has_pose(self) -> np.ndarray:
        return np.isfinite(self.e_x_m) & np.isfinite(self.e_y_m) & np.isfinite(self.e_theta_deg)

    @property
    def position_error_m(self) -> np.ndarray:
        return np.hypot(self.e_x_m, self.e_y_m)

    def worst(self, count: int = 10) -> list[dict]:
        """The frames with the largest position error (then heading), as dicts for reports."""
        order = np.argsort(-np.nan_to_num(self.position_error_m, nan=-1.0), kind="stable")
        rows = []
        for index in order[:count]:
            if not self.has_pose[index]:
                continue
            rows.append(
                {
                    "frame": int(self.frame[index]),
                    "t": float(self.t[index]),
                    "e_x_mm": float(self.e_x_m[index] * 1000),
                    "e_y_mm": float(self.e_y_m[index] * 1000),
                    "e_theta_deg": float(self.e_theta_deg[index]),
                    "wrong_square": bool(self.wrong_square[index]),
                    "status": self.status[index],
                }
            )
        return rows


@dataclass(frozen=True)
class AxisStats:
    """bias, MAE, 95th and 99th percentile of |e|, max |e| for one axis (mm or deg); NaN when empty."""

    bias: float
    mae: float
    p95: float
    p99: float
    max: float

    @classmethod
    def of(cls, errors: np.ndarray) -> AxisStats:
        e = errors[np.isfinite(errors)]
        if e.size == 0:
            return cls(*(float("nan"),) * 5)
        a = np.abs(e)
        return cls(
            float(np.mean(e)),
            float(np.mean(a)),
            float(np.percentile(a, 95)),
            float(np.percentile(a, 99)),
            float(np.max(a)),
        )

    def values(self) -> tuple[float, float, float, float, float]:
        return (self.bias, self.mae, self.p95, self.p99, self.max)


@dataclass(frozen=True)
class SigmaCoverage:
    """How honest an estimate's one-sigma errors are, per axis (x, y, theta).

    ``within_2sigma``: the share of poses with a sigma whose |error| <= 2 sigma (90-99 % is
    honest; 95 % for a normal error); ``poses``: how many poses gave a sigma.
    ``predicted_covered``: of the predicted poses with a sigma, the share whose sigma is at
    least their |error| (a prediction should rarely claim less than it misses by);
    ``predicted``: how many.  NaN where there are none.
    """

    within_2sigma: tuple[float, float, float]
    poses: int
    predicted_covered: tuple[float, float, float]
    predicted: int

    @classmethod
    def of(cls, errors: FrameErrors) -> SigmaCoverage | None:
        """None when the estimate gives no sigmas at all."""
        axes = (
            (errors.e_x_m, errors.sigma_x_m),
            (errors.e_y_m, errors.sigma_y_m),
            (errors.e_theta_deg, errors.sigma_theta_deg),
        )
        given = np.isfinite(errors.sigma_x_m) & errors.has_pose
        if not given.any():
            return None
        predicted = given & (np.asarray(errors.status) == str(PoseStatus.PREDICTED))

        def share(mask: np.ndarray, factor: float) -> tuple[float, float, float]:
            if not mask.any():
                return (float("nan"),) * 3
            shares = [float(np.mean(np.abs(e[mask]) <= factor * s[mask])) for e, s in axes]
            return (shares[0], shares[1], shares[2])

        return cls(share(given, 2.0), int(given.sum()), share(predicted, 1.0), int(predicted.sum()))

    def format(self) -> str:
        x, y, th = (v * 100 for v in self.within_2sigma)
        text = f"sigma: |e| <= 2 sigma for x {x:.1f}%, y {y:.1f}%, theta {th:.1f}% of {self.poses} poses"
        if self.predicted:
            px, py, pth = (v * 100 for v in self.predicted_covered)
            text += (
                f"; predicted poses with sigma >= |e|: x {px:.1f}%, y {py:.1f}%, theta {pth:.1f}%"
                f" of {self.predicted}"
            )
        return text

    def to_json(self) -> dict:
        def clean(v: float) -> float | None:
            return None if not np.isfinite(v) else round(float(v), 4)

        names = ("x", "y", "theta")
        return {
            "within_2sigma": dict(zip(names, map(clean, self.within_2sigma), strict=True)),
            "poses": self.poses,
            "predicted_covered": dict(zip(names, map(clean, self.predicted_covered), strict=True)),
            "predicted": self.predicted,
        }


@dataclass(frozen=True)
class ErrorTable:
    """The paper's Table I for one estimate: x, y in millimetres, theta in degrees; with the
    honesty of its sigmas where it gives them."""

    x_mm: AxisStats
    y_mm: AxisStats
    theta_deg: AxisStats
    n_frames: int
    n_with_pose: int
    wrong_squares: int
    sigma: SigmaCoverage | None = None

    @property
    def coverage(self) -> float:
        return self.n_with_pose / self.n_frames if self.n_frames else float("nan")

    def rows(self) -> dict[str, AxisStats]:
        return {"x": self.x_mm, "y": self.y_mm, "theta": self.theta_deg}

    def to_json(self) -> dict:
        def clean(v: float) -> float | None:
            return None if not np.isfinite(v) else round(float(v), 6)

        return {
            "units": {"x": "mm", "y": "mm", "theta": "deg"},
            "rows": {
                name: {k: clean(v) for k, v in zip(STAT_NAMES, s.values(), strict=True)}
                for name, s in self.rows().items()
            },
            "n_frames": self.n_frames,
            "n_with_pose": self.n_with_pose,
            "coverage": clean(self.coverage),
            "wrong_squares": self.wrong_squares,
            "sigma": None if self.sigma is None else self.sigma.to_json(),
        }

    def format(self, *, compare_paper: bool = False, title: str | None = None) -> str:
        """The table as text in the paper's layout; optionally with Table I beside each row."""
        header = f"{'':8}{'Bias':>8}{'MAE':>8}{'95th':>8}{'99th':>8}{'Max':>8}"
        if compare_paper:
            header += "   | paper:" + f"{'Bias':>7}{'MAE':>7}{'95th':>7}{'99th':>7}{'Max':>7}"
        lines = [title] if title else []
        lines += ["Errors: x and y in mm, theta in degrees", header, "-" * len(header)]
        for name, stats in self.rows().items():
            label = {"x": "x", "y": "y", "theta": "theta"}[name]
            line = f"{label:8}" + "".join(
                f"{v:8.2f}" if name != "theta" else f"{v:8.3f}" for v in stats.values()
            )
            if compare_paper:
                line += "   |       " + "".join(f"{v:7.2f}" for v in PAPER_TABLE_I[name])
            lines.append(line)
        lines.append(
            f"coverage {self.coverage * 100:.1f}% ({self.n_with_pose}/{self.n_frames} frames with a pose), "
            f"wrong square: {self.wrong_squares} frame(s)"
        )
        if self.sigma is not None:
            lines.append(self.sigma.format())
        return "\n".join(lines)


def _square_of(pose: Pose, floor: FloorMap | None) -> tuple[int, int] | None:
    if pose.square is not None:
        return pose.square
    if floor is not None and pose.has_pose:
        return floor.square_of(np.array([pose.x_m, pose.y_m]))
    return None


def compute_errors(
    truth: Sequence[Pose], estimate: Sequence[Pose], *, floor: FloorMap | None = None
) -> FrameErrors:
    """Match estimates to truth by frame number and compute per-frame errors.

    Truth frames without a true pose are left out.  ``floor`` lets squares be
    derived from positions where a pose row has no square columns.
    """
    by_frame = {pose.frame: pose for pose in estimate}
    frames: list[int] = []
    times: list[float] = []
    ex: list[float] = []
    ey: list[float] = []
    et: list[float] = []
    wrong: list[bool] = []
    status: list[str] = []
    sigmas: list[tuple[float, float, float]] = []
    for true in truth:
        if not true.has_pose:
            continue
        est = by_frame.get(true.frame)
        frames.append(true.frame)
        times.append(true.t)
        sigmas.append(_sigmas_of(est))
        if est is None or not est.has_pose:
            ex.append(np.nan)
            ey.append(np.nan)
            et.append(np.nan)
            wrong.append(False)
            status.append(str(est.status) if est is not None else "missing")
            continue
        ex.append(float(est.x_m) - float(true.x_m))  # type: ignore[arg-type]  # has_pose checked above
        ey.append(float(est.y_m) - float(true.y_m))  # type: ignore[arg-type]
        et.append(float(wrap_deg(float(est.theta_deg) - float(true.theta_deg))))  # type: ignore[arg-type]
        true_square, est_square = _square_of(true, floor), _square_of(est, floor)
        squares_differ = (
            true_square is not None and est_square is not None and true_square != est_square
        )
        wrong.append(squares_differ and float(np.hypot(ex[-1], ey[-1])) > WRONG_SQUARE_MIN_ERROR_M)
        status.append(str(est.status))
    return FrameErrors(
        frame=np.asarray(frames, dtype=np.int64),
        t=np.asarray(times, dtype=np.float64),
        e_x_m=np.asarray(ex, dtype=np.float64),
        e_y_m=np.asarray(ey, dtype=np.float64),
        e_theta_deg=np.asarray(et, dtype=np.float64),
        wrong_square=np.asarray(wrong, dtype=bool),
        status=tuple(status),
        sigma_x_m=np.asarray([s[0] for s in sigmas], dtype=np.float64),
        sigma_y_m=np.asarray([s[1] for s in sigmas], dtype=np.float64),
        sigma_theta_deg=np.asarray([s[2] for s in sigmas], dtype=np.float64),
    )


def _sigmas_of(pose: Pose | None) -> tuple[float, float, float]:
    """(sigma x m, sigma y m, sigma theta deg), NaN where not given."""
    if pose is None or pose.sigma_x_mm is None or pose.sigma_y_mm is None:
        return (np.nan, np.nan, np.nan)
    theta = pose.sigma_theta_deg if pose.sigma_theta_deg is not None else np.nan
    return (pose.sigma_x_mm / 1000.0, pose.sigma_y_mm / 1000.0, theta)


def table_from_errors(errors: FrameErrors) -> ErrorTable:
    return ErrorTable(
        x_mm=AxisStats.of(errors.e_x_m * 1000.0),
        y_mm=AxisStats.of(errors.e_y_m * 1000.0),
        theta_deg=AxisStats.of(errors.e_theta_deg),
        n_frames=len(errors.frame),
        n_with_pose=int(np.count_nonzero(errors.has_pose)),
        wrong_squares=int(np.count_nonzero(errors.wrong_square)),
        sigma=SigmaCoverage.of(errors),
    )


def error_table(
    truth: Sequence[Pose], estimate: Sequence[Pose], *, floor: FloorMap | None = None
) -> ErrorTable:
    """The paper's Table I for ``estimate`` against ``truth``."""
    return table_from_errors(compute_errors(truth, estimate, floor=floor))


def errors_csv_lines(errors: FrameErrors) -> list[str]:
    """Per-frame errors as CSV lines (header first): frame,t,e_x_mm,e_y_mm,e_theta_deg,wrong_square,status."""
    lines = ["frame,t,e_x_mm,e_y_mm,e_theta_deg,wrong_square,status\n"]
    for i in range(len(errors.frame)):

        def num(v: float, fmt: str) -> str:
            return "" if not np.isfinite(v) else format(v, fmt)

        lines.append(
            f"{errors.frame[i]},{errors.t[i]:.6f},{num(errors.e_x_m[i] * 1000, '.4f')},{num(errors.e_y_m[i] * 1000, '.4f')},"
            f"{num(errors.e_theta_deg[i], '.5f')},{int(errors.wrong_square[i])},{errors.status[i]}\n"
        )
    return lines
